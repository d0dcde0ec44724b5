#include "core/camera.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>

#include "core/identifier.h"

namespace fvv {
namespace {

bool all_finite(const Eigen::MatrixXd& m) { return m.allFinite(); }

// Jacobian of opencv_distort with respect to (x, y).
Eigen::Matrix2d opencv_jacobian(const std::array<double, 5>& c, const Eigen::Vector2d& p) {
  const double x = p.x(), y = p.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (c[0] + r2 * (c[1] + r2 * c[4]));
  // d(radial)/d(r2)
  const double dradial = c[0] + r2 * (2.0 * c[1] + 3.0 * r2 * c[4]);
  Eigen::Matrix2d j;
  j(0, 0) = radial + 2.0 * x * x * dradial + 2.0 * c[2] * y + 6.0 * c[3] * x;
  j(0, 1) = 2.0 * x * y * dradial + 2.0 * c[2] * x + 2.0 * c[3] * y;
  j(1, 0) = j(0, 1);
  j(1, 1) = radial + 2.0 * y * y * dradial + 6.0 * c[2] * y + 2.0 * c[3] * x;
  return j;
}

Eigen::Vector2d opencv_apply(const std::array<double, 5>& c, const Eigen::Vector2d& p) {
  Eigen::Vector2d d;
  opencv_distort(c.data(), p.x(), p.y(), &d.x(), &d.y());
  return d;
}

// Inverts OpenCV's distortion by damped Newton. Steps are accepted only where the residual
// shrinks and the Jacobian determinant stays positive, so the iteration cannot cross a fold of
// the model onto a spurious second preimage.
bool opencv_undistort(const std::array<double, 5>& c, const Eigen::Vector2d& distorted,
                      Eigen::Vector2d* undistorted) {
  const double tol = 1e-13 * std::max(1.0, distorted.lpNorm<Eigen::Infinity>());
  Eigen::Vector2d x = distorted;
  Eigen::Vector2d residual = opencv_apply(c, x) - distorted;
  double norm = residual.lpNorm<Eigen::Infinity>();
  for (int iteration = 0; iteration < 100 && norm > tol; ++iteration) {
    const Eigen::Matrix2d j = opencv_jacobian(c, x);
    const double det = j.determinant();
    if (!(std::abs(det) > 1e-300)) break;
    const Eigen::Vector2d step = j.inverse() * residual;
    bool accepted = false;
    double lambda = 1.0;
    for (int halving = 0; halving < 60; ++halving, lambda *= 0.5) {
      const Eigen::Vector2d candidate = x - lambda * step;
      const Eigen::Vector2d candidate_residual = opencv_apply(c, candidate) - distorted;
      const double candidate_norm = candidate_residual.lpNorm<Eigen::Infinity>();
      if (candidate_norm < norm && opencv_jacobian(c, candidate).determinant() > 0.0) {
        x = candidate;
        residual = candidate_residual;
        norm = candidate_norm;
        accepted = true;
        break;
      }
    }
    if (!accepted) break;
  }
  const bool finite = x.allFinite();
  *undistorted = finite ? x : distorted;
  return finite && norm <= tol && opencv_jacobian(c, x).determinant() > 0.0;
}

// The distorted radius r_d >= 0 with kappa1 r_d^3 + r_d = r_u on the branch through the origin.
// Safeguarded Newton inside a bracket on which f(r) = kappa1 r^3 + r - r_u is monotonic: Newton
// converges monotonically there (f is convex for kappa1 > 0 and approached from above, concave
// for kappa1 < 0 and approached from below) and bisection takes over if it ever leaves the
// bracket. Returns false with r_d = fold radius where there is no root.
bool tsai_distorted_radius(double kappa1, double fold_radius, double r_u, double* r_d) {
  if (kappa1 == 0.0 || r_u == 0.0) {
    *r_d = r_u;
    return true;
  }
  double lo, hi, r;
  if (kappa1 > 0.0) {
    lo = 0.0;
    hi = r_u;  // f(r_u) = kappa1 r_u^3 > 0
    r = hi;
  } else {
    if (r_u > (2.0 / 3.0) * fold_radius) {  // beyond the maximum of r (1 + kappa1 r^2)
      *r_d = fold_radius;
      return false;
    }
    lo = r_u;  // f(r_u) = kappa1 r_u^3 < 0
    hi = fold_radius;
    r = lo;
  }
  for (int iteration = 0; iteration < 200; ++iteration) {
    const double f = kappa1 * r * r * r + r - r_u;
    if (f == 0.0) break;
    if (f < 0.0) {
      lo = r;
    } else {
      hi = r;
    }
    const double df = 3.0 * kappa1 * r * r + 1.0;
    double next = df > 0.0 ? r - f / df : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    if (std::abs(next - r) <= 4e-16 * hi) {
      r = next;
      break;
    }
    r = next;
  }
  *r_d = r;
  return true;
}

constexpr const char* kIntrinsicsHint = "expected K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]";

}  // namespace

// ---- Intrinsics ----------------------------------------------------------------------------

Eigen::Matrix3d Intrinsics::matrix() const {
  Eigen::Matrix3d k;
  k << fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0;
  return k;
}

Result<Intrinsics> Intrinsics::from_matrix(const Eigen::Matrix3d& K) {
  if (!all_finite(K)) {
    return make_error(ErrorCode::kInvalidArgument, "K has a non-finite entry; {}", kIntrinsicsHint);
  }
  if (K(0, 1) != 0.0) {
    return make_error(ErrorCode::kInvalidArgument,
                      "K has skew K[0][1] = {}; fvv's camera model has zero skew; {}", K(0, 1),
                      kIntrinsicsHint);
  }
  if (K(1, 0) != 0.0 || K(2, 0) != 0.0 || K(2, 1) != 0.0 || K(2, 2) != 1.0) {
    return make_error(ErrorCode::kInvalidArgument,
                      "K must have K[1][0] = 0 and bottom row (0, 0, 1), got K[1][0] = {} and "
                      "({}, {}, {}); {}",
                      K(1, 0), K(2, 0), K(2, 1), K(2, 2), kIntrinsicsHint);
  }
  Intrinsics in{K(0, 0), K(1, 1), K(0, 2), K(1, 2)};
  FVV_TRY(in.check());
  return in;
}

Status Intrinsics::check() const {
  if (!std::isfinite(fx) || !std::isfinite(fy) || !std::isfinite(cx) || !std::isfinite(cy)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "intrinsics must be finite, got fx={} fy={} cx={} cy={}", fx, fy, cx, cy);
  }
  if (!(fx > 0.0) || !(fy > 0.0)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "focal lengths must be positive (pixels), got fx={} fy={}", fx, fy);
  }
  return {};
}

// ---- Distortion ----------------------------------------------------------------------------

std::string_view to_string(DistortionModel model) {
  switch (model) {
    case DistortionModel::kNone:
      return "none";
    case DistortionModel::kOpenCv:
      return "opencv";
    case DistortionModel::kTsai:
      return "tsai";
  }
  return "unknown";
}

Result<DistortionModel> parse_distortion_model(std::string_view name) {
  if (name == "none") return DistortionModel::kNone;
  if (name == "opencv") return DistortionModel::kOpenCv;
  if (name == "tsai") return DistortionModel::kTsai;
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown distortion model '{}'; expected one of: none, opencv, tsai", name);
}

Result<Distortion> Distortion::opencv(const std::array<double, 5>& coeffs) {
  static constexpr const char* kNames[5] = {"k1", "k2", "p1", "p2", "k3"};
  for (int i = 0; i < 5; ++i) {
    if (!std::isfinite(coeffs[i])) {
      return make_error(ErrorCode::kInvalidArgument,
                        "opencv distortion coefficient {} is not finite ({})", kNames[i],
                        coeffs[i]);
    }
  }
  Distortion d;
  d.model_ = DistortionModel::kOpenCv;
  d.coeffs_ = coeffs;
  return d;
}

Result<Distortion> Distortion::tsai(double kappa1, double sx) {
  if (!std::isfinite(kappa1)) {
    return make_error(ErrorCode::kInvalidArgument, "tsai kappa1 is not finite ({})", kappa1);
  }
  if (!std::isfinite(sx) || !(sx > 0.0)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "tsai sx (horizontal scale factor) must be positive and finite, got {}", sx);
  }
  Distortion d;
  d.model_ = DistortionModel::kTsai;
  d.kappa1_ = kappa1;
  d.sx_ = sx;
  d.tsai_fold_radius_ =
      kappa1 < 0.0 ? 1.0 / std::sqrt(-3.0 * kappa1) : std::numeric_limits<double>::infinity();
  return d;
}

bool Distortion::distort(const Eigen::Vector2d& undistorted, Eigen::Vector2d* distorted) const {
  if (!undistorted.allFinite()) {
    *distorted = undistorted;
    return false;
  }
  switch (model_) {
    case DistortionModel::kNone:
      *distorted = undistorted;
      return true;
    case DistortionModel::kOpenCv:
      *distorted = opencv_apply(coeffs_, undistorted);
      return true;
    case DistortionModel::kTsai: {
      const double r_u = undistorted.norm();
      double r_d = 0.0;
      const bool ok = tsai_distorted_radius(kappa1_, tsai_fold_radius_, r_u, &r_d);
      *distorted = r_u > 0.0 ? Eigen::Vector2d(undistorted * (r_d / r_u)) : undistorted;
      return ok;
    }
  }
  *distorted = undistorted;  // unreachable: every model is handled above
  return false;
}

bool Distortion::undistort(const Eigen::Vector2d& distorted, Eigen::Vector2d* undistorted) const {
  if (!distorted.allFinite()) {
    *undistorted = distorted;
    return false;
  }
  switch (model_) {
    case DistortionModel::kNone:
      *undistorted = distorted;
      return true;
    case DistortionModel::kOpenCv:
      return opencv_undistort(coeffs_, distorted, undistorted);
    case DistortionModel::kTsai:
      tsai_undistort(kappa1_, distorted.x(), distorted.y(), &undistorted->x(), &undistorted->y());
      return distorted.norm() <= tsai_fold_radius_;
  }
  *undistorted = distorted;  // unreachable: every model is handled above
  return false;
}

// ---- Camera --------------------------------------------------------------------------------

namespace {

// How far R^T R may be from I. Real calibration files print rotations with 6 to 8 digits (the
// Middlebury dino's are off by 1.4e-6), so 1e-6 would reject them; 1e-5 still bounds the scale
// error of a projection to 1e-5 (0.01 px at 1000 px). R is used as given, not re-orthonormalized,
// so that projections match the file's K[R t] exactly.
constexpr double kRotationTolerance = 1e-5;

Status check_pose(const Eigen::Matrix3d& r, const Eigen::Vector3d& t) {
  if (!r.allFinite() || !t.allFinite()) {
    return make_error(ErrorCode::kInvalidArgument, "pose (R, t) has a non-finite entry");
  }
  const double off = (r.transpose() * r - Eigen::Matrix3d::Identity()).lpNorm<Eigen::Infinity>();
  if (off > kRotationTolerance) {
    return make_error(ErrorCode::kInvalidArgument,
                      "R is not orthonormal: max |R^T R - I| = {:.3g} (tolerance {:g})", off,
                      kRotationTolerance);
  }
  const double det = r.determinant();
  if (det < 0.0) {
    return make_error(ErrorCode::kInvalidArgument,
                      "R is a reflection (determinant {:.6g}); a rotation has determinant +1", det);
  }
  if (!(t.norm() <= kMaxCameraDistanceM)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "translation t is {:g} m long, beyond {:g} m (t is in metres: check its unit)",
                      t.norm(), kMaxCameraDistanceM);
  }
  return {};
}

}  // namespace

Result<Camera> Camera::create(std::string id, int width, int height, const Intrinsics& intrinsics,
                              const Distortion& distortion,
                              const Eigen::Matrix3d& cam_from_world_rotation,
                              const Eigen::Vector3d& cam_from_world_translation) {
  FVV_TRY(check_identifier("camera id", id));
  const std::string context = fmt::format("camera '{}'", id);
  if (width < 1 || width > 65535 || height < 1 || height > 65535) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{}: image size {}x{} is outside 1..65535 pixels", context, width, height);
  }
  if (auto s = intrinsics.check(); !s.ok()) return s.error().with_context(context);
  // The principal point near the image (within one image size of it: a real lens's is inside).
  if (intrinsics.cx < -width || intrinsics.cx > 2.0 * width || intrinsics.cy < -height ||
      intrinsics.cy > 2.0 * height) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{}: principal point ({:g}, {:g}) is far outside the {}x{} image (a real "
                      "camera's lies inside it): check K's cx and cy",
                      context, intrinsics.cx, intrinsics.cy, width, height);
  }
  if (auto s = check_pose(cam_from_world_rotation, cam_from_world_translation); !s.ok()) {
    return s.error().with_context(context);
  }
  // How much the opencv model moves a point at the image's farthest corner: a real lens moves
  // it by a fraction of its radius (k1 of 1e6 folded a camera's image over itself and it silently
  // saw nothing). Bounded at the corner's radius, not per coefficient: a narrow lens's k2, k3 may
  // be large and poorly determined (k3 of 2000 at r = 0.06 moves a point by 1e-4).
  if (distortion.model() == DistortionModel::kOpenCv) {
    double r2 = 0;
    for (double u : {-0.5, width - 0.5}) {
      for (double v : {-0.5, height - 0.5}) {
        const double x = (u - intrinsics.cx) / intrinsics.fx, y = (v - intrinsics.cy) / intrinsics.fy;
        r2 = std::max(r2, x * x + y * y);
      }
    }
    const auto& k = distortion.opencv_coeffs();
    const double radial = std::abs(k[0]) * r2 + std::abs(k[1]) * r2 * r2 + std::abs(k[4]) * r2 * r2 * r2;
    const double tangential = 3 * (std::abs(k[2]) + std::abs(k[3])) * std::sqrt(r2);
    if (!(radial <= kMaxDistortionAtCorner && tangential <= kMaxDistortionAtCorner)) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{}: the opencv distortion (k1 {:g}, k2 {:g}, p1 {:g}, p2 {:g}, k3 {:g}) "
                        "moves the image's corner by {:g} times its radius (a real lens: a "
                        "fraction): not a calibration of a lens",
                        context, k[0], k[1], k[2], k[3], k[4], std::max(radial, tangential));
    }
  }
  Camera camera;
  camera.id_ = std::move(id);
  camera.width_ = width;
  camera.height_ = height;
  camera.intrinsics_ = intrinsics;
  camera.distortion_ = distortion;
  camera.rotation_ = cam_from_world_rotation;
  camera.translation_ = cam_from_world_translation;
  camera.update_cache();
  return camera;
}

void Camera::update_cache() {
  rotation_f_ = rotation_.cast<float>();
  translation_f_ = translation_.cast<float>();
  for (int i = 0; i < 5; ++i) coeffs_f_[i] = static_cast<float>(distortion_.opencv_coeffs()[i]);
}

Eigen::Vector3d Camera::center() const { return -rotation_.transpose() * translation_; }

Eigen::Vector3d Camera::optical_axis() const { return rotation_.row(2).transpose(); }

Status Camera::set_color_gains(const Eigen::Vector3d& gains) {
  if (!gains.allFinite() || !(gains.minCoeff() > 0.0)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "camera '{}': color gains must be positive and finite, got ({}, {}, {})", id_,
                      gains.x(), gains.y(), gains.z());
  }
  color_gains_ = gains;
  return {};
}

Status Camera::set_rms_px(double rms_px) {
  if (!std::isfinite(rms_px) || rms_px < 0.0) {
    return make_error(ErrorCode::kInvalidArgument,
                      "camera '{}': rms_px must be finite and >= 0, got {}", id_, rms_px);
  }
  rms_px_ = rms_px;
  return {};
}

Status Camera::set_pose(const Eigen::Matrix3d& cam_from_world_rotation,
                        const Eigen::Vector3d& cam_from_world_translation) {
  if (auto s = check_pose(cam_from_world_rotation, cam_from_world_translation); !s.ok()) {
    return s.error().with_context(fmt::format("camera '{}'", id_));
  }
  rotation_ = cam_from_world_rotation;
  translation_ = cam_from_world_translation;
  update_cache();
  return {};
}

bool Camera::in_image(const Eigen::Vector2d& pixel) const {
  return pixel.x() >= -0.5 && pixel.x() < width_ - 0.5 && pixel.y() >= -0.5 &&
         pixel.y() < height_ - 0.5;
}

Eigen::Vector3d Camera::to_camera(const Eigen::Vector3d& x_world) const {
  return rotation_ * x_world + translation_;
}

std::optional<Eigen::Vector2d> Camera::project(const Eigen::Vector3d& x_world) const {
  const Eigen::Vector3d x_cam = to_camera(x_world);
  if (!(x_cam.z() >= kMinDepth) || !x_cam.allFinite()) return std::nullopt;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
  pixel_from_normalized(x_cam.head<2>() / x_cam.z(), &pixel);
  return pixel;
}

bool Camera::pixel_from_normalized(const Eigen::Vector2d& undistorted,
                                   Eigen::Vector2d* pixel) const {
  Eigen::Vector2d d = undistorted;
  const bool ok = distortion_.distort(undistorted, &d);
  *pixel = Eigen::Vector2d(intrinsics_.fx * d.x() + intrinsics_.cx,
                           intrinsics_.fy * d.y() + intrinsics_.cy);
  return ok;
}

bool Camera::normalized_from_pixel(const Eigen::Vector2d& pixel,
                                   Eigen::Vector2d* undistorted) const {
  const Eigen::Vector2d d((pixel.x() - intrinsics_.cx) / intrinsics_.fx,
                          (pixel.y() - intrinsics_.cy) / intrinsics_.fy);
  return distortion_.undistort(d, undistorted);
}

std::optional<Eigen::Vector2d> Camera::undistort_pixel(const Eigen::Vector2d& pixel) const {
  Eigen::Vector2d u = Eigen::Vector2d::Zero();
  if (!normalized_from_pixel(pixel, &u)) return std::nullopt;
  return Eigen::Vector2d(intrinsics_.fx * u.x() + intrinsics_.cx,
                         intrinsics_.fy * u.y() + intrinsics_.cy);
}

std::optional<Eigen::Vector2d> Camera::distort_pixel(const Eigen::Vector2d& ideal_pixel) const {
  const Eigen::Vector2d u((ideal_pixel.x() - intrinsics_.cx) / intrinsics_.fx,
                          (ideal_pixel.y() - intrinsics_.cy) / intrinsics_.fy);
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
  if (!pixel_from_normalized(u, &pixel)) return std::nullopt;
  return pixel;
}

std::optional<Ray> Camera::back_project(const Eigen::Vector2d& pixel) const {
  Eigen::Vector2d u = Eigen::Vector2d::Zero();
  if (!normalized_from_pixel(pixel, &u)) return std::nullopt;
  Ray ray;
  ray.origin = center();
  ray.direction = (rotation_.transpose() * Eigen::Vector3d(u.x(), u.y(), 1.0)).normalized();
  return ray;
}

namespace {

// Single-precision projection parameters, copied once per project_batch call.
struct BatchParams {
  float r[9];
  float t[3];
  float fx, fy, cx, cy;
  float coeffs[5];
};

struct NoDistortion {
  void operator()(const float*, float x, float y, float* x_d, float* y_d) const {
    *x_d = x;
    *y_d = y;
  }
};

struct OpenCvDistortion {
  [[gnu::always_inline]] void operator()(const float* c, float x, float y, float* x_d,
                                         float* y_d) const {
    opencv_distort(c, x, y, x_d, y_d);
  }
};

// Projects points in blocks of 16: the block is copied into local structure-of-arrays, computed
// with fixed-length inner loops and written back. Fixed trip counts over local arrays are what
// GCC's vectorizer accepts even at -O2 (RelWithDebInfo), giving one AVX-512 register per 16
// points; a plain per-point loop over the 12-byte Vector3f array is only vectorized at -O3. The
// body is branch-free: points behind the camera are computed like the others and replaced by NaN
// with a select. The tail (n % 16 points) runs through the same code on a partial block.
constexpr int kBlock = 16;

// One block: camera-frame transform, division, distortion and pixel mapping of kBlock points in
// structure-of-arrays form.
template <typename Distort>
[[gnu::always_inline]] inline void project_block(const BatchParams& p, const float* x,
                                                 const float* y, const float* z, float* u, float* v,
                                                 float* depth, int* front, Distort distort) {
  const float min_depth = static_cast<float>(Camera::kMinDepth);
  const float nan = std::numeric_limits<float>::quiet_NaN();
#pragma GCC unroll 1
  for (int j = 0; j < kBlock; ++j) {
    const float xc = p.r[0] * x[j] + p.r[1] * y[j] + p.r[2] * z[j] + p.t[0];
    const float yc = p.r[3] * x[j] + p.r[4] * y[j] + p.r[5] * z[j] + p.t[1];
    const float zc = p.r[6] * x[j] + p.r[7] * y[j] + p.r[8] * z[j] + p.t[2];
    const bool is_front = zc >= min_depth;
    const float inv_z = is_front ? 1.0f / zc : nan;
    float xd, yd;
    distort(p.coeffs, xc * inv_z, yc * inv_z, &xd, &yd);
    u[j] = p.fx * xd + p.cx;
    v[j] = p.fy * yd + p.cy;
    depth[j] = zc;
    front[j] = is_front ? 1 : 0;
  }
}

// Projects points in blocks of 16: each block is copied into local structure-of-arrays,
// computed with fixed-length inner loops and written back with fixed-length loops. Fixed trip
// counts over local arrays are what GCC's vectorizer accepts even at -O2 (RelWithDebInfo): one
// AVX-512 register holds 16 points. A plain per-point loop over the 12-byte Vector3f array is
// only vectorized at -O3. `#pragma GCC unroll 1` keeps -O3 from fully unrolling the 16-trip
// loops before the vectorizer sees them (which made -O3 1.7x slower than -O2). The body is
// branch-free: points behind the camera are computed like the others and replaced by NaN with a
// select. The last n % 16 points go through the same block code, padded with zeros.
template <typename Distort>
std::size_t project_blocks(const BatchParams& p, const Eigen::Vector3f* in, Eigen::Vector2f* out,
                           float* depth_out, std::size_t n, Distort distort) {
  std::size_t in_front = 0;
  float x[kBlock], y[kBlock], z[kBlock], u[kBlock], v[kBlock], depth[kBlock];
  int front[kBlock];
  std::size_t i = 0;
  for (; i + kBlock <= n; i += kBlock) {
    const float* f = in[i].data();  // Vector3f is 3 packed floats, so a block is 48 floats
#pragma GCC unroll 1
    for (int j = 0; j < kBlock; ++j) {
      x[j] = f[3 * j];
      y[j] = f[3 * j + 1];
      z[j] = f[3 * j + 2];
    }
    project_block(p, x, y, z, u, v, depth, front, distort);
    float* o = out[i].data();
#pragma GCC unroll 1
    for (int j = 0; j < kBlock; ++j) {
      o[2 * j] = u[j];
      o[2 * j + 1] = v[j];
    }
    if (depth_out) {
#pragma GCC unroll 1
      for (int j = 0; j < kBlock; ++j) depth_out[i + j] = depth[j];
    }
    int count = 0;
#pragma GCC unroll 1
    for (int j = 0; j < kBlock; ++j) count += front[j];
    in_front += static_cast<std::size_t>(count);
  }
  if (i < n) {
    const int m = static_cast<int>(n - i);
#pragma GCC unroll 1
    for (int j = 0; j < kBlock; ++j) {
      x[j] = j < m ? in[i + j].x() : 0.0f;
      y[j] = j < m ? in[i + j].y() : 0.0f;
      z[j] = j < m ? in[i + j].z() : 0.0f;
    }
    project_block(p, x, y, z, u, v, depth, front, distort);
    for (int j = 0; j < m; ++j) {
      out[i + j] = Eigen::Vector2f(u[j], v[j]);
      if (depth_out) depth_out[i + j] = depth[j];
      in_front += static_cast<std::size_t>(front[j]);
    }
  }
  return in_front;
}

}  // namespace

std::size_t Camera::project_batch(std::span<const Eigen::Vector3f> points_in_world,
                                  std::span<Eigen::Vector2f> pixels,
                                  std::span<float> depths) const {
  const std::size_t n = points_in_world.size();
  FVV_CHECK(pixels.size() >= n);
  FVV_CHECK(depths.empty() || depths.size() >= n);
  const Eigen::Vector3f* in = points_in_world.data();
  Eigen::Vector2f* out = pixels.data();
  float* depth_out = depths.empty() ? nullptr : depths.data();

  if (distortion_.model() == DistortionModel::kTsai) {
    // Tsai's forward direction is an iterative cubic solve; it runs in double precision per
    // point (Tsai calibrations are not used on the tracker's hot path).
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::size_t in_front = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const Eigen::Vector3d x_cam = to_camera(in[i].cast<double>());
      const bool front = x_cam.z() >= kMinDepth;
      if (front) {
        Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
        pixel_from_normalized(x_cam.head<2>() / x_cam.z(), &pixel);
        out[i] = pixel.cast<float>();
      } else {
        out[i] = Eigen::Vector2f(nan, nan);
      }
      if (depth_out) depth_out[i] = static_cast<float>(x_cam.z());
      in_front += front ? 1 : 0;
    }
    return in_front;
  }

  BatchParams p;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) p.r[3 * r + c] = rotation_f_(r, c);
    p.t[r] = translation_f_(r);
  }
  p.fx = static_cast<float>(intrinsics_.fx);
  p.fy = static_cast<float>(intrinsics_.fy);
  p.cx = static_cast<float>(intrinsics_.cx);
  p.cy = static_cast<float>(intrinsics_.cy);
  for (int i = 0; i < 5; ++i) p.coeffs[i] = coeffs_f_[i];
  if (distortion_.model() == DistortionModel::kOpenCv) {
    return project_blocks(p, in, out, depth_out, n, OpenCvDistortion{});
  }
  return project_blocks(p, in, out, depth_out, n, NoDistortion{});
}

}  // namespace fvv
