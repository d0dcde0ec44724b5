// Camera paths for `fvv render`: where the virtual camera is and which take frame it shows at
// every output frame. Built in: an orbit (one turn around the actor while the take plays) and a
// freeze-and-rotate shot (the take plays to its middle, time stops while the camera turns once,
// then plays on). A path file has one keyframe per line, `#` comments:
//   time_s  frame  eye_x eye_y eye_z  target_x target_y target_z  [fov_deg]
// (seconds of output video; the take frame index shown, fractional values round; world metres);
// keyframes are interpolated linearly, times must increase. A frame that stays constant over
// two keyframes freezes time.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/result.h"

namespace fvv::viewer {

struct PathSample {
  int frame = 0;  // index into the package's frames
  Eigen::Vector3d eye = Eigen::Vector3d::Zero();
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  double fov_deg = 40;
};

struct Keyframe {
  double time_s = 0;
  double frame = 0;
  Eigen::Vector3d eye = Eigen::Vector3d::Zero();
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  double fov_deg = 40;
};

// The longest path a file may give (times within +-1 hour): a fly-through, not a day of video.
inline constexpr double kMaxPathSeconds = 3600;

// How far from the world origin an eye or target may be, in metres.
inline constexpr double kMaxPathMetres = 1e5;

// Parses a path file (see the top; a byte-order mark and CR LF line ends are accepted). kParse
// naming the line for a malformed line, fewer than two keyframes, times that do not increase or
// beyond kMaxPathSeconds, a frame beyond 10^7, a position beyond kMaxPathMetres, an eye on its
// target at a keyframe or (naming both lines) between two; kNotFound for a missing file,
// kInvalidArgument for a folder.
Result<std::vector<Keyframe>> read_path_file(const std::filesystem::path& path);

// Samples keyframes at `fps`, frames clamped to [0, frames - 1].
std::vector<PathSample> sample_path(const std::vector<Keyframe>& keys, double fps, int frames);

// One turn around `center` (radius, eye height, looking at `center` raised to target_z) over the
// take's `frames` frames played at `fps`.
std::vector<Keyframe> orbit_path(int frames, double fps, const Eigen::Vector3d& center,
                                 double radius = 3.2, double eye_z = 1.6, double target_z = 0.95);
// Plays to the middle frame, turns once around the frozen actor over `freeze_s`, plays on.
std::vector<Keyframe> freeze_rotate_path(int frames, double fps, const Eigen::Vector3d& center,
                                         double freeze_s = 4, double radius = 3.2,
                                         double eye_z = 1.6, double target_z = 0.95);

}  // namespace fvv::viewer
