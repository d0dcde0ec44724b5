// The camera model: pinhole intrinsics, lens distortion, and the pose in the world.
//
// Frames and conventions (ARCHITECTURE.md):
// - World: metres, right-handed, +Z up.
// - Camera: OpenCV's, x right, y down, z forward (along the optical axis), metres.
//   x_cam = R * x_world + t, i.e. R and t are cam_from_world.
// - Normalized image coordinates: (x_cam / z_cam, y_cam / z_cam), dimensionless. "Undistorted"
//   normalized coordinates are those of the ideal pinhole; "distorted" are where the lens puts
//   the point, still divided by the focal length.
// - Pixels: u = fx * x_d + cx, v = fy * y_d + cy with (x_d, y_d) distorted normalized
//   coordinates; pixel (0, 0) is the centre of the top-left pixel, so the image covers
//   [-0.5, width - 0.5) x [-0.5, height - 0.5).
//
// Distortion models (the exact formulas are also in docs/formats.md):
// - none:   x_d = x_u.
// - opencv: OpenCV's 5-coefficient model (k1, k2, p1, p2, k3), exactly cv::projectPoints':
//             r2 = x_u^2 + y_u^2,  radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
//             x_d = x_u radial + 2 p1 x_u y_u + p2 (r2 + 2 x_u^2)
//             y_d = y_u radial + p1 (r2 + 2 y_u^2) + 2 p2 x_u y_u
//           It maps undistorted to distorted in closed form; the inverse is solved by Newton.
// - tsai:   Tsai's (1987) one-coefficient radial model, defined the other way round: it maps
//           distorted to undistorted in closed form, in normalized coordinates,
//             r_d2 = x_d^2 + y_d^2,  x_u = x_d (1 + kappa1 r_d2),  y_u = y_d (1 + kappa1 r_d2).
//           kappa1 is dimensionless here. Tsai's paper uses sensor millimetres
//           (X_u = X_d (1 + k1 r^2), r in mm); the two relate by kappa1 = k1_mm * f_mm^2.
//           The inverse (undistorted -> distorted) is the root of the cubic
//           kappa1 r_d^3 + r_d - r_u = 0 on the branch through the origin; for kappa1 < 0 it has
//           no root beyond r_u = 2 / (3 sqrt(-3 kappa1)), where r_d is clamped to the fold radius
//           1 / sqrt(-3 kappa1) and the call reports failure (never NaN).
//           `sx` is Tsai's horizontal scale factor (the unknown ratio between the frame grabber's
//           and the sensor's horizontal pixel pitch). It is already folded into K:
//           fx = sx * f / d'x, fy = f / dy. It is stored only so that a Tsai calibration can be
//           reported and re-fitted; it is never applied a second time.
//
// Threads: a Camera is immutable after construction except through its setters; const methods
// may be called from any number of threads at once.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <string_view>

#include "core/result.h"

namespace fvv {

// Bounds of a camera that can exist: how far the opencv distortion moves the image's farthest
// corner, in units of its distance from the principal point, and the length of t (metres; a
// studio is tens of metres across, a unit error is a factor of 1000).
inline constexpr double kMaxDistortionAtCorner = 10;
inline constexpr double kMaxCameraDistanceM = 1e5;

// Pinhole intrinsics in pixels; skew is always 0.
struct Intrinsics {
  double fx = 0.0;  // focal length along x, pixels (for Tsai: sx * f / d'x)
  double fy = 0.0;  // focal length along y, pixels
  double cx = 0.0;  // principal point x, pixels ((0, 0) is the centre of the top-left pixel)
  double cy = 0.0;  // principal point y, pixels

  // K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]].
  Eigen::Matrix3d matrix() const;

  // Reads K. kInvalidArgument when the skew or K(1,0) is not 0, the bottom row is not (0 0 1),
  // fx or fy is not positive, or an entry is not finite.
  static Result<Intrinsics> from_matrix(const Eigen::Matrix3d& K);

  // kInvalidArgument unless fx, fy > 0 and all four values are finite.
  Status check() const;
};

enum class DistortionModel { kNone, kOpenCv, kTsai };

// "none", "opencv", "tsai" (the names calibration.json uses).
std::string_view to_string(DistortionModel model);
// kInvalidArgument for any other name; the message lists the valid ones.
Result<DistortionModel> parse_distortion_model(std::string_view name);

// OpenCV's distortion of undistorted normalized coordinates (x, y) with coeffs (k1, k2, p1, p2,
// k3); a template so that Ceres' automatic differentiation can use it.
template <typename T>
inline void opencv_distort(const T* coeffs, const T& x, const T& y, T* x_d, T* y_d) {
  const T r2 = x * x + y * y;
  const T radial = T(1) + r2 * (coeffs[0] + r2 * (coeffs[1] + r2 * coeffs[4]));
  const T xy2 = T(2) * x * y;
  *x_d = x * radial + coeffs[2] * xy2 + coeffs[3] * (r2 + T(2) * x * x);
  *y_d = y * radial + coeffs[2] * (r2 + T(2) * y * y) + coeffs[3] * xy2;
}

// Tsai's undistortion of distorted normalized coordinates (closed form, see above).
template <typename T>
inline void tsai_undistort(const T& kappa1, const T& x_d, const T& y_d, T* x_u, T* y_u) {
  const T scale = T(1) + kappa1 * (x_d * x_d + y_d * y_d);
  *x_u = x_d * scale;
  *y_u = y_d * scale;
}

// A lens distortion model with its parameters. Invariant: every parameter is finite and sx > 0.
class Distortion {
 public:
  // No distortion (the default).
  Distortion() = default;
  static Distortion none() { return Distortion(); }
  // (k1, k2, p1, p2, k3) in OpenCV's order. kInvalidArgument if one is not finite.
  static Result<Distortion> opencv(const std::array<double, 5>& coeffs);
  // kInvalidArgument unless kappa1 is finite and sx is finite and positive.
  static Result<Distortion> tsai(double kappa1, double sx);

  DistortionModel model() const { return model_; }
  // (k1, k2, p1, p2, k3); all 0 unless the model is kOpenCv.
  const std::array<double, 5>& opencv_coeffs() const { return coeffs_; }
  // Tsai's kappa1 (dimensionless, normalized coordinates) and sx; 0 and 1 unless kTsai.
  double kappa1() const { return kappa1_; }
  double sx() const { return sx_; }

  // Undistorted -> distorted normalized coordinates. Closed form for none and opencv (always
  // true). For tsai, the root of the cubic; returns false where there is none (kappa1 < 0 and
  // r_u beyond the fold) after writing the clamped, finite point at the fold radius. A
  // non-finite input is copied through and returns false.
  bool distort(const Eigen::Vector2d& undistorted, Eigen::Vector2d* distorted) const;

  // Distorted -> undistorted normalized coordinates. Closed form for none and tsai; for opencv a
  // damped Newton iteration started at the distorted point, converged to |residual| <= 1e-13.
  // Returns false (and writes the best finite estimate) when the point has no preimage on the
  // branch of the model that contains the image centre: for opencv, Newton did not converge or
  // converged where the distortion folds over (Jacobian determinant <= 0); for tsai, r_d is
  // beyond the fold radius. A non-finite input is copied through and returns false.
  bool undistort(const Eigen::Vector2d& distorted, Eigen::Vector2d* undistorted) const;

  // Tsai only: the largest distorted radius on the branch through the origin, 1/sqrt(-3 kappa1)
  // for kappa1 < 0, +infinity otherwise (and for the other models).
  double tsai_fold_radius() const { return tsai_fold_radius_; }

  bool operator==(const Distortion& other) const = default;

 private:
  DistortionModel model_ = DistortionModel::kNone;
  std::array<double, 5> coeffs_{};
  double kappa1_ = 0.0;
  double sx_ = 1.0;
  double tsai_fold_radius_ = std::numeric_limits<double>::infinity();
};

// A ray in the world: origin (metres) and unit direction.
struct Ray {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d at(double s) const { return origin + s * direction; }
};

// A calibrated camera: id, image size, intrinsics, distortion, cam_from_world pose, plus what
// calibration.json stores beside them (colour gains, RMS reprojection error).
class Camera {
 public:
  // Points closer to the camera plane than this (z_cam in metres) are "not in front".
  static constexpr double kMinDepth = 1e-6;

  // Validates everything; errors name the camera id and the bad value: id must pass
  // check_identifier, width and height must be 1..65535, intrinsics must pass check(), the
  // rotation must be orthonormal with determinant +1 (max |R^T R - I| <= 1e-5; R is used as
  // given, not re-orthonormalized, so projections match the file's K[R t]), the translation
  // finite.
  static Result<Camera> create(std::string id, int width, int height, const Intrinsics& intrinsics,
                               const Distortion& distortion,
                               const Eigen::Matrix3d& cam_from_world_rotation,
                               const Eigen::Vector3d& cam_from_world_translation);

  const std::string& id() const { return id_; }
  int width() const { return width_; }    // pixels
  int height() const { return height_; }  // pixels
  const Intrinsics& intrinsics() const { return intrinsics_; }
  Eigen::Matrix3d K() const { return intrinsics_.matrix(); }
  const Distortion& distortion() const { return distortion_; }
  // cam_from_world: x_cam = rotation() * x_world + translation().
  const Eigen::Matrix3d& rotation() const { return rotation_; }
  const Eigen::Vector3d& translation() const { return translation_; }
  // The centre of projection in the world, metres: -R^T t.
  Eigen::Vector3d center() const;
  // The optical axis (+z of the camera) in the world, unit length.
  Eigen::Vector3d optical_axis() const;

  // Multiplicative per-channel gains (r, g, b) that map this camera's colours onto the rig's
  // reference; (1, 1, 1) by default. kInvalidArgument unless all are finite and positive.
  const Eigen::Vector3d& color_gains() const { return color_gains_; }
  Status set_color_gains(const Eigen::Vector3d& gains);
  // RMS reprojection error of the calibration, pixels; 0 for exact (simulated) cameras, the
  // default. kInvalidArgument unless finite and >= 0.
  double rms_px() const { return rms_px_; }
  Status set_rms_px(double rms_px);
  // Same checks as create().
  Status set_pose(const Eigen::Matrix3d& cam_from_world_rotation,
                  const Eigen::Vector3d& cam_from_world_translation);

  // True if the pixel lies on the image: [-0.5, width - 0.5) x [-0.5, height - 0.5).
  bool in_image(const Eigen::Vector2d& pixel) const;

  // World point (metres) -> camera frame (metres).
  Eigen::Vector3d to_camera(const Eigen::Vector3d& x_world) const;

  // World point (metres) -> distorted pixel. nullopt when the point is not in front of the camera
  // (z_cam < kMinDepth) or not finite. Matches cv::projectPoints for opencv distortion. For tsai, a
  // point beyond the fold is clamped to it (see Distortion::distort).
  std::optional<Eigen::Vector2d> project(const Eigen::Vector3d& x_world) const;

  // Undistorted normalized coordinates -> distorted pixel (see Distortion::distort for the
  // return value).
  bool pixel_from_normalized(const Eigen::Vector2d& undistorted, Eigen::Vector2d* pixel) const;
  // Distorted pixel -> undistorted normalized coordinates (see Distortion::undistort).
  bool normalized_from_pixel(const Eigen::Vector2d& pixel, Eigen::Vector2d* undistorted) const;

  // Distorted pixel -> the pixel an ideal pinhole with the same K would see, and back. nullopt
  // where the distortion has no inverse (see Distortion::undistort / distort).
  std::optional<Eigen::Vector2d> undistort_pixel(const Eigen::Vector2d& pixel) const;
  std::optional<Eigen::Vector2d> distort_pixel(const Eigen::Vector2d& ideal_pixel) const;

  // The world ray through a (distorted) pixel: origin at center(), unit direction. nullopt where
  // the pixel has no undistorted preimage.
  std::optional<Ray> back_project(const Eigen::Vector2d& pixel) const;

  // The batch path used by the tracker for whole meshes: projects points_in_world[i] (metres)
  // into pixels[i] in single precision (within 2e-3 px of project() in the tests), vectorized in
  // blocks of 16 points (about 0.5 ns per point with opencv distortion, docs/benchmarks.md).
  // Writes depths[i] = z_cam (metres) when `depths` is not empty. Points not in front
  // (z_cam < kMinDepth) and non-finite points get NaN pixels, so a caller that ignores the depth
  // sees them. Returns the number of points with z_cam >= kMinDepth. Tsai cameras take a slower
  // per-point double-precision path (the cubic solve).
  // pixels (and depths, if given) must be as long as points_in_world: a shorter span is a bug
  // and aborts.
  std::size_t project_batch(std::span<const Eigen::Vector3f> points_in_world,
                            std::span<Eigen::Vector2f> pixels, std::span<float> depths = {}) const;

 private:
  Camera() = default;
  void update_cache();

  std::string id_;
  int width_ = 0;
  int height_ = 0;
  Intrinsics intrinsics_;
  Distortion distortion_;
  Eigen::Matrix3d rotation_ = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation_ = Eigen::Vector3d::Zero();
  Eigen::Vector3d color_gains_ = Eigen::Vector3d::Ones();
  double rms_px_ = 0.0;

  // Single-precision copies for project_batch.
  Eigen::Matrix3f rotation_f_ = Eigen::Matrix3f::Identity();
  Eigen::Vector3f translation_f_ = Eigen::Vector3f::Zero();
  std::array<float, 5> coeffs_f_{};
};

}  // namespace fvv
