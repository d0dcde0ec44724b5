// Single-camera calibration from 3-D/2-D correspondences: Tsai's method (tsai.h, implemented
// here) and OpenCV's Zhang calibration (cv::calibrateCamera) behind one interface, with one
// quality report for both.
//
// Units and frames: object points are in metres in the target's own frame (a chessboard's
// corners at (i s, j s, 0); a calibration object's points as measured); image points are
// distorted pixels, (0, 0) the centre of the top-left pixel (core/camera.h). Each view's pose is
// cam_from_target. The camera that comes back carries the pose of the first accepted view.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/result.h"

namespace fvv::calib {

enum class Method { kZhang, kTsai };
// "zhang", "tsai".
std::string_view to_string(Method method);
// kInvalidArgument for another name (the message lists both).
Result<Method> parse_method(std::string_view name);

// The correspondences of one image of the target.
struct PointView {
  std::string name;                     // e.g. the image file name; used in reports
  std::vector<Eigen::Vector3d> object;  // metres, target frame
  std::vector<Eigen::Vector2d> image;   // distorted pixels, same length as `object`
};

struct CalibrateOptions {
  Method method = Method::kZhang;
  int width = 0, height = 0;  // image size, pixels (1..65535)
  std::string camera_id = "cam0";
  // Views whose RMS reprojection error exceeds reject_factor x the median view RMS (and
  // reject_min_px) are dropped and the calibration is run again once; 0 disables rejection.
  double reject_factor = 3.0;
  double reject_min_px = 0.5;
  // Zhang: estimate k3 too (OpenCV's default); off fixes k3 = 0.
  bool zhang_k3 = true;
  // Zhang: estimate the tangential terms p1, p2 (OpenCV's default); off fixes them at 0, which
  // decouples the principal point from them when the views are few.
  bool zhang_tangential = true;
  // Tsai, coplanar targets seen in one view only: the horizontal scale factor sx, which one
  // planar view cannot determine (Tsai 1987, section IV); with several views or a non-coplanar
  // target it is estimated.
  double tsai_sx = 1.0;
  // A fit whose RMS over the kept views is above this (pixels) is an error, not a calibration:
  // points that do not belong together (a wrong pattern, a mirrored target frame). 0: any.
  double max_rms_px = 5.0;
  Status check() const;
};

// Reprojection of one view after calibration.
struct ViewQuality {
  std::string name;
  int points = 0;
  double rms_px = 0;   // RMS over the view's points of |projected - measured|, pixels
  double max_px = 0;
  int behind = 0;      // points the fit puts behind the camera
  bool rejected = false;
  std::string reason;  // why it was rejected ("" when kept)
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // cam_from_target (kept views)
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // metres
};

// A calibrated parameter with its standard deviation (1 sigma from the Jacobian at the optimum,
// scaled by the residual variance; for Zhang OpenCV's stdDeviationsIntrinsics). Pixels for
// fx, fy, f, cx, cy; dimensionless for distortion and sx.
struct ParameterEstimate {
  std::string name;
  double value = 0;
  double stddev = 0;
};

// One stage of an iterative method and the RMS it reached (Tsai: linear RAC stage, f/Tz/kappa1,
// all parameters).
struct StageReport {
  std::string name;
  double rms_px = 0;
};

struct CalibrationReport {
  Method method = Method::kZhang;
  bool coplanar = false;       // the target points lie in one plane
  // Intrinsics, distortion, the pose of the first kept view, rms_px (always set on success).
  std::optional<Camera> camera;
  double rms_px = 0;           // over all points of the kept views
  int points = 0;              // in the kept views
  std::vector<ViewQuality> views;  // every view, in input order (rejected ones included)
  std::vector<ParameterEstimate> parameters;
  std::vector<StageReport> stages;
  double seconds = 0;
};

// Calibrates one camera from the views. Errors (kInvalidArgument, naming the view): fewer views
// than the method needs (1 for Tsai, or 1 non-coplanar view for Zhang, otherwise 2 planar views),
// fewer than 6 points in a view, mismatched lengths, non-finite values, points outside the image,
// a degenerate point set (all points on a line, or a configuration the linear stage cannot
// solve); kInternal when OpenCV throws.
Result<CalibrationReport> calibrate_camera(const std::vector<PointView>& views,
                                           const CalibrateOptions& options);

// RMS and max reprojection error of one view through `camera` with the view pose
// (cam_from_target). Points that do not project (behind the camera) count as 1e3 px, and are
// counted in *behind when given.
void view_reprojection(const Camera& camera, const Eigen::Matrix3d& R, const Eigen::Vector3d& t,
                       const PointView& view, double* rms_px, double* max_px, int* behind = nullptr);

// The points CSV of `fvv calibrate points`: `X,Y,Z,u,v` per line (millimetres, pixels), `#`
// starts a comment, blank lines are skipped. Returns one view named after the file, object
// points converted to metres. kParse naming the file and line for a malformed line; kNotFound /
// kIo for the file.
Result<PointView> read_points_csv(const std::string& path);

}  // namespace fvv::calib
