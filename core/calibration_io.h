// calibration.json: the calibrated cameras of a session, in one world frame (ARCHITECTURE.md,
// "Files"; every key is described in docs/formats.md), and its export to OpenCV's YAML.
//
//   { "world": {"units": "m", "up": "+z"},
//     "cameras": [ { "id": "cam0", "width": 320, "height": 240,
//                    "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
//                    "distortion": {"model": "opencv", "coeffs": [k1, k2, p1, p2, k3]}
//                               or {"model": "tsai", "kappa1": k, "sx": s}
//                               or {"model": "none"},
//                    "R": [[...], [...], [...]], "t": [tx, ty, tz],   (cam_from_world, metres)
//                    "color_gains": [gr, gg, gb], "rms_px": 0.12 } ] }
//
// Reading is strict: every key is required, unknown keys are rejected (a misspelt key would
// otherwise be silently ignored), and every value is checked as in Camera::create. Errors are
// kParse (kNotFound / kIo for the file itself) and name the file, the camera and the key, e.g.
// "session/calibration.json: camera 'cam2' (cameras[2]): key 'R': not orthonormal: ...".
#pragma once

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/camera.h"
#include "core/frame_log.h"
#include "core/result.h"

namespace fvv {

// The cameras of one rig, in one world frame. Ids are unique (check()).
struct CameraRig {
  std::vector<Camera> cameras;

  // The camera with this id, or nullptr.
  const Camera* find(std::string_view id) const;
  Camera* find(std::string_view id);
  // The camera with this id; kNotFound naming the id and the ids there are.
  Result<const Camera*> get(std::string_view id) const;

  // kInvalidArgument when the rig is empty or two cameras share an id.
  Status check() const;
};

// Reads and validates a calibration file (see the top of this header for errors).
Result<CameraRig> read_calibration(const std::filesystem::path& path);
// The same from text; `source_name` is used in messages in place of the file name.
Result<CameraRig> parse_calibration(std::string_view json_text, std::string_view source_name);

// The calibration as JSON text, one key per line and one matrix row per bracket, with every
// number printed so that it reads back bit-exactly. The rig must pass check() (a bug otherwise:
// aborts).
std::string format_calibration(const CameraRig& rig);

// Writes calibration.json atomically (temporary file, fsync, rename). kInvalidArgument when the
// rig fails check(); file errors as write_file_atomically.
Status write_calibration(const CameraRig& rig, const std::filesystem::path& path);

// Writes the rig as an OpenCV YAML file through cv::FileStorage (readable with
// cv::FileStorage(path, READ)), atomically:
//   world_units: "m", world_up: "+z", camera_count: N,
//   cameras: a sequence of maps, one per camera, with
//     id (string), image_width, image_height (int, pixels),
//     camera_matrix (3x3 double), distortion_model ("none" | "opencv" | "tsai"),
//     distortion_coefficients (1x5 double: k1 k2 p1 p2 k3; zeros for "none"; absent for "tsai",
//       which OpenCV cannot represent: it distorts the other way),
//     tsai_kappa1, tsai_sx (doubles, "tsai" only),
//     R (3x3 double, cam_from_world), t (3x1 double, metres),
//     rvec (3x1 double, Rodrigues vector of R, as cv::solvePnP returns it),
//     color_gains (1x3 double), rms_px (double).
// Errors: kInvalidArgument for a rig that fails check(), kInternal if OpenCV throws, file errors
// as write_file_atomically.
Status export_opencv_yaml(const CameraRig& rig, const std::filesystem::path& path);

// kInvalidArgument when `log`'s frames are not `camera`'s calibrated size (a calibration.json of
// another rig or resolution): the message names the camera, both sizes, the log and what to run.
Status check_log_size(const FrameLogReader& log, const Camera& camera);

}  // namespace fvv
