// The check picture of a rig calibration (`fvv calibrate rig` writes it beside calibration.json):
// every camera's view of the floor board with what the calibration says should be there drawn
// over it — the board's corners where the calibration projects them (red crosses) against where
// the camera found them (green rings), the world axes at the origin (X red, Y green, Z blue, half a
// metre) and the floor's 1 m grid — and a plan of the rig seen from above. A camera whose crosses
// sit off its rings, or whose grid does not lie on the floor, is off; a person sees it at once.
#pragma once

#include <opencv2/core.hpp>

#include "core/calibration_io.h"
#include "core/result.h"
#include "core/session.h"
#include "processor/calib/rig.h"

namespace fvv::calib {

// Draws the overlay into `bgr` (the camera's image, scaled by `scale` from its pixels):
// `detected` the floor board's corners as found (may be empty), `world` the same corners in the
// world (metres).
void draw_calibration_overlay(cv::Mat& bgr, double scale, const Camera& camera,
                              const std::vector<Eigen::Vector2d>& detected,
                              const std::vector<Eigen::Vector3d>& world);

// The plan: the floor seen from above (+Y up the picture), its 1 m grid, the floor board, each
// camera as a dot with its optical axis and id. `size` pixels square.
cv::Mat draw_rig_plan(const CameraRig& rig, const std::vector<Eigen::Vector3d>& floor_world, int size);

// The camera tiles (of any sizes) four to a row in slots of the largest, the plan last (a
// square in its slot, with the legend).
cv::Mat compose_calibration_sheet(const std::vector<cv::Mat>& camera_tiles, const CameraRig& rig,
                                  const std::vector<Eigen::Vector3d>& floor_world);

// The whole picture (BGR 8-bit): one tile per camera of the report (its calibration log's floor
// frame, by trigger index, scaled to about 640 pixels wide), then the plan. A camera whose view
// cannot be read (no log, no record of the floor frame, a damaged record) gets its tile with
// the reason written on it; kInternal only if OpenCV fails.
Result<cv::Mat> rig_calibration_picture(const Session& session, const RigCalibrationReport& report);

}  // namespace fvv::calib
