// Tsai's camera calibration (R. Y. Tsai, "A versatile camera calibration technique for
// high-accuracy 3D machine vision metrology using off-the-shelf TV cameras and lenses", IEEE J.
// Robotics and Automation RA-3(4), 1987), implemented here:
//
//  1. The radial alignment constraint (RAC): radial distortion moves an image point along the
//     ray from the principal point, so the distorted image vector (Xd, Yd) is parallel to
//     (x_cam, y_cam). With the principal point at the image centre this is linear in
//       coplanar (Z = 0):  (r1, r2, Tx, r4, r5, Ty)                  up to scale,
//       non-coplanar:      (sx r1, sx r2, sx r3, sx Tx, r4, r5, r6, Ty) up to scale,
//     solved here as a homogeneous least-squares problem (SVD), which also works when Ty is near
//     0 (Tsai's division by Ty does not). The scale comes from the orthonormality of R (for the
//     coplanar case Tsai's closed form for Ty^2), the sign from a point far from the centre, the
//     third row of R from the cross product.
//  2. f and Tz from the projection equations, linear once R, Tx, Ty are known (distortion
//     ignored); f < 0 in the coplanar case flips the signs of r3, r6 (and r7, r8).
//  3. Non-linear refinement (Ceres, Levenberg-Marquardt) of the distorted-pixel reprojection
//     error: first f, Tz and kappa1 with the rest fixed (Tsai's own third stage), then all
//     parameters, the principal point and sx included where the data determine them (a
//     non-coplanar target, or several views of a planar one).
//
// The model is core/camera.h's `tsai`: fx = sx f, fy = f (pixels), and in normalized coordinates
// x_u = x_d (1 + kappa1 r_d^2). Object points in metres, image points in pixels.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "core/result.h"
#include "processor/calib/calibrate.h"

namespace fvv::calib {

struct TsaiPose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // cam_from_target
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // metres
};

struct TsaiResult {
  double f = 0;       // pixels (fy)
  double sx = 1;
  double cx = 0, cy = 0;
  double kappa1 = 0;  // normalized coordinates (core/camera.h)
  std::vector<TsaiPose> poses;  // one per view, cam_from_target
  bool coplanar = false;
  std::vector<StageReport> stages;
  // Standard deviations of f, sx, cx, cy, kappa1 (0 for what was held fixed).
  double sd_f = 0, sd_sx = 0, sd_cx = 0, sd_cy = 0, sd_kappa1 = 0, sd_fx = 0;
};

// The linear stages (1 and 2) for one view, principal point (cx, cy) and, for a coplanar
// target, sx given. kInvalidArgument for a degenerate point set (fewer than 5 coplanar / 7
// non-coplanar points, points on a line, a rank-deficient RAC system, f or Tz not positive).
Result<TsaiResult> tsai_linear(const PointView& view, double cx, double cy, double sx);

// The whole method on one or more views sharing the intrinsics (stage 1-2 on every view, then
// refinement). `sx` is used as given when it cannot be estimated (one view of a planar target).
Result<TsaiResult> tsai_calibrate(const std::vector<PointView>& views, int width, int height,
                                  double sx);

// Whether the object points of a view lie in one plane, and the plane's frame: a rotation and
// origin with target = R_plane * p + origin for plane points p = (x, y, 0).
// kInvalidArgument when the points are (nearly) collinear or fewer than 3.
struct PlaneFrame {
  bool coplanar = false;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
};
Result<PlaneFrame> fit_plane_frame(const std::vector<Eigen::Vector3d>& points);

}  // namespace fvv::calib
