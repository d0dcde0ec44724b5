// Rig calibration (`fvv calibrate rig SESSION`): every camera of a session in one world frame
// from the calibration-target views in SESSION/calibration/<cam>.frames (docs/calibration.md).
//
// The take it expects (what sim/take.cpp records and what a technician does): a chessboard held
// up and moved through the volume, several cameras seeing it at once; then the same pattern
// printed large, laid flat on the floor centred on the studio's origin (it fixes the world
// frame: +Z up out of its face, X along its rows of corners, origin at its centre, on the floor
// under the board's thickness); then a white reference column (a matte white cylinder standing at
// the origin) for colour. Steps:
//  1. detect the board in every frame of every camera (frames matched by trigger index), the
//     corners refined on linear light in per-corner windows (docs/calibration.md);
//  2. per camera, Zhang's calibration from its own views (processor/calib/calibrate.h);
//  3. the corner order of each view made consistent (the 8x6-square pattern looks the same
//     turned by 180 degrees): printed face towards the camera, rows running up the image for the
//     held board; for the floor board the turn that agrees across cameras, and world +Y towards
//     the first camera of session.json (the convention that fixes the pattern's symmetry);
//  4. relative poses chained over the view graph (cameras and boards, breadth first), then the
//     floor board fixing the world frame;
//  5. a joint bundle adjustment (lm.h, Huber loss) of every camera's intrinsics, distortion and
//     pose and every held board's pose, the floor board fixed; views that stay far off are
//     rejected with the reason and the adjustment repeated once, then single corners far off
//     (a hidden or misplaced corner) are left out and it is repeated once more;
//  6. held-out corners (not used in step 5) triangulated from every camera that saw them and
//     compared with the adjusted board: the triangulation error in millimetres;
//  7. colour gains from the white column: the mean linear RGB of its lit front in each camera,
//     gains that map it onto the rig's mean grey (R = G = B = mean green of all cameras).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/calibration_io.h"
#include "core/result.h"
#include "core/session.h"
#include "processor/calib/chessboard.h"

namespace fvv::calib {

struct RigCalibrationOptions {
  ChessboardPattern board{7, 5, 0.13};        // the held board (inner corners, metres)
  ChessboardPattern floor_board{7, 5, 0.25};  // the floor board
  double floor_thickness_m = 0.001;  // the floor board's printed face above the floor
  // Calibration frames (0-based: the k-th pulse any camera recorded, matched by trigger index)
  // of the floor board and the white column; -1: the floor board is the last frame in which any
  // camera finds the pattern, the white column the frame after it (absent if there is none).
  int floor_frame = -1;
  int white_frame = -1;
  int hold_out_every = 5;   // every n-th corner (by (i + 2 j) mod n == 0) is held out; 0: none
  double huber_px = 1.0;
  // An observation (one camera's view of one board) is rejected when its RMS after the bundle
  // adjustment exceeds reject_factor x the median observation RMS and reject_min_px.
  double reject_factor = 5.0;
  double reject_min_px = 1.0;
  // A single corner is left out when its reprojection error after the adjustment exceeds
  // reject_corner_factor x the median corner error and reject_corner_min_px.
  double reject_corner_factor = 6.0;
  double reject_corner_min_px = 0.25;
  bool k3 = false;  // estimate k3 (off: fixed at 0)
  // The tangential terms p1, p2 trade off against the principal point and so against the
  // camera's rotation: fixed at 0 on lenses that have them (the simulator's, |p| ~ 2e-4) they
  // tilt the cameras by up to 0.14 degrees, estimated freely they scatter them as much. By
  // default they are estimated in the bundle adjustment under a zero-mean prior of standard
  // deviation tangential_sd (normalized units: 3e-4 is at most ~0.1 px at a 320x240 image's
  // corner, the decentering of a good machine-vision lens); 0 fixes them at 0. `tangential`
  // estimates them freely from the single-camera calibration on.
  bool tangential = false;
  double tangential_sd = 3e-4;
  // The corners' measurement error (px, per axis) that weighs the prior against them: what the
  // refinement reaches on the simulator's renders (docs/calibration.md).
  double corner_sd_px = 0.025;
  // The largest relative disagreement of the two boards' scales (a square size given wrong)
  // that is accepted (measured: 0.06 % on the simulator's rig; a print scaled to fit the page is
  // off by 2-6 %).
  double max_board_scale_disagreement = 0.015;
  Status check() const;
};

struct RigObservationIssue {
  int frame = 0;       // calibration frame
  std::string reason;  // why the view was left out
};

struct RigCameraReport {
  std::string id;
  int views_found = 0;  // calibration frames in which the board was found
  int views_used = 0;   // of those, used in the bundle adjustment
  int corners = 0;      // corner observations in the adjustment
  int corners_rejected = 0;  // single corners left out as outliers (see reject_corner_factor)
  double rms_px = 0;    // reprojection RMS in the adjustment (held-out corners excluded)
  double max_px = 0;
  double zhang_rms_px = 0;  // of the single-camera calibration (step 2)
  // Standard deviations from the adjustment: fx, fy, cx, cy (px), rotation (degrees, norm of the
  // angle-axis sigma) and centre (mm, norm).
  double sd_fx = 0, sd_fy = 0, sd_cx = 0, sd_cy = 0, sd_rotation_deg = 0, sd_translation_mm = 0;
  Eigen::Vector3d white_linear_rgb = Eigen::Vector3d::Zero();  // mean of the white column
  int white_samples = 0;  // 0: too few patches of the white column seen; gains left at 1
  std::vector<RigObservationIssue> rejected;
  // The floor board's corners as detected in this camera's view of it, in the order of
  // RigCalibrationReport::floor_corners_world (empty: the camera did not see it, or the view was
  // rejected); for the check picture (rig_picture.h).
  std::vector<Eigen::Vector2d> floor_corners;
};

struct HeldOutCorner {
  int frame = 0;  // calibration frame of the held board (the k-th pulse any camera recorded)
  int i = 0, j = 0;
  int cameras = 0;  // that saw it
  Eigen::Vector3d triangulated = Eigen::Vector3d::Zero();  // world, metres
  Eigen::Vector3d on_board = Eigen::Vector3d::Zero();      // the adjusted board's corner, metres
  double error_mm = 0;
};

struct RigCalibrationReport {
  CameraRig rig;
  std::vector<RigCameraReport> cameras;  // session order
  int floor_frame = 0;
  std::uint64_t floor_trigger = 0;  // the floor frame's trigger index in the calibration logs
  std::vector<Eigen::Vector3d> floor_corners_world;  // the floor board's corners, world metres
  int white_frame = -1;  // -1: none (colour gains left at 1)
  int boards_used = 0;   // held-board frames in the adjustment
  // Baselines between cameras through their floor-board views over those through the held
  // boards (median over camera pairs): 1 when both boards' square sizes are right; 0 when fewer
  // than two cameras saw the floor board.
  double board_scale_ratio = 0;
  double rms_px = 0;     // all cameras
  int iterations = 0;
  std::vector<HeldOutCorner> held_out;
  double held_out_rms_mm = 0, held_out_max_mm = 0;
  double detect_seconds = 0, seconds = 0;
};

// Calibrates the session's rig. `progress` (optional) is called with (done, total) frames while
// detecting, from the detection threads, one call at a time. Errors name the camera or frame and what to do: too few views of a camera (fewer
// than 3 frames with the board), the board never found by any camera, the floor board not
// found, cameras not connected to the others by any shared view (naming both groups), a log
// that does not match session.json (kCorrupt), a log missing (kNotFound).
Result<RigCalibrationReport> calibrate_rig(const Session& session, const RigCalibrationOptions& options,
                                           const std::function<void(int, int)>& progress = {});

}  // namespace fvv::calib
