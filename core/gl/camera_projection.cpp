#include "core/gl/camera_projection.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/gl/context.h"

namespace fvv::gl {

const std::string_view kCameraGlsl = R"glsl(
// ---- fvv camera snippet (core/gl/camera_projection.h) ----
struct FvvCamera {
  mat4 clip_from_camera;   // OpenCV camera frame (x right, y down, z forward; m) -> GL clip
  mat4 camera_from_world;  // [R t; 0 1], world metres -> camera metres
  vec4 distortion0;        // opencv: k1 k2 p1 p2; tsai: kappa1, r_u fold (or -1), r_d fold, 0
  vec4 distortion1;        // opencv: k3, r2_limit, 0, 0
  vec4 info;               // model (0 none, 1 opencv, 2 tsai), width, height, 0
};

vec3 fvv_camera_from_world(FvvCamera c, vec3 x_world) {
  return (c.camera_from_world * vec4(x_world, 1.0)).xyz;
}

// OpenCV's 5-coefficient model, exactly core/camera.h's opencv_distort.
vec2 fvv_opencv_distort(vec4 k1k2p1p2, float k3, vec2 p) {
  float r2 = dot(p, p);
  float radial = 1.0 + r2 * (k1k2p1p2.x + r2 * (k1k2p1p2.y + r2 * k3));
  float xy2 = 2.0 * p.x * p.y;
  return vec2(p.x * radial + k1k2p1p2.z * xy2 + k1k2p1p2.w * (r2 + 2.0 * p.x * p.x),
              p.y * radial + k1k2p1p2.z * (r2 + 2.0 * p.y * p.y) + k1k2p1p2.w * xy2);
}

// Undistorted -> distorted normalized coordinates.
vec2 fvv_distort(FvvCamera c, vec2 p) {
  int model = int(c.info.x);
  if (model == 1) {
    float r2 = dot(p, p);
    float r2_limit = c.distortion1.y;
    if (r2 <= r2_limit) return fvv_opencv_distort(c.distortion0, c.distortion1.x, p);
    // Beyond the limit: the polynomial at the limit, continued linearly with the radial scale
    // there, so that the map stays finite and does not fold back.
    vec2 pc = p * sqrt(r2_limit / r2);
    float radial = 1.0 + r2_limit * (c.distortion0.x + r2_limit * (c.distortion0.y +
                                                                   r2_limit * c.distortion1.x));
    return fvv_opencv_distort(c.distortion0, c.distortion1.x, pc) + (p - pc) * radial;
  }
  if (model == 2) {
    // Tsai: solve kappa1 r^3 + r - r_u = 0 for the distorted radius r (Newton, monotone from
    // above for kappa1 > 0 and from below for kappa1 < 0), clamped at the fold.
    float k = c.distortion0.x;
    float ru = length(p);
    if (ru == 0.0 || k == 0.0) return p;
    if (c.distortion0.y > 0.0 && ru >= c.distortion0.y) return p * (c.distortion0.z / ru);
    float r = k > 0.0 ? min(ru, pow(ru / k, 1.0 / 3.0)) : ru;
    for (int i = 0; i < 12; ++i) {
      float f = (k * r * r + 1.0) * r - ru;
      r -= f / (3.0 * k * r * r + 1.0);
    }
    if (k < 0.0) r = min(r, c.distortion0.z);
    return p * (r / ru);
  }
  return p;
}

// Clip position of a camera-frame point, the lens distortion applied per vertex.
vec4 fvv_clip_from_camera(FvvCamera c, vec3 x_cam) {
  if (int(c.info.x) != 0 && x_cam.z > 0.0) {
    x_cam.xy = fvv_distort(c, x_cam.xy / x_cam.z) * x_cam.z;
  }
  return c.clip_from_camera * vec4(x_cam, 1.0);
}

vec4 fvv_clip_from_world(FvvCamera c, vec3 x_world) {
  return fvv_clip_from_camera(c, fvv_camera_from_world(c, x_world));
}
// ---- end of fvv camera snippet ----
)glsl";

namespace {

// The smallest r^2 > 0 where d/dr [r radial(r^2)] = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 <= 0,
// searched up to s_max; s_max when the radial map is increasing all the way.
double opencv_fold_r2(const std::array<double, 5>& k, double s_max) {
  auto slope = [&](double s) { return 1.0 + s * (3.0 * k[0] + s * (5.0 * k[1] + s * 7.0 * k[4])); };
  constexpr int kSteps = 1000;
  double prev = 0.0;
  for (int i = 1; i <= kSteps; ++i) {
    const double s = s_max * i / kSteps;
    if (slope(s) <= 0.0) {
      double lo = prev, hi = s;
      for (int j = 0; j < 60; ++j) {
        const double mid = 0.5 * (lo + hi);
        (slope(mid) > 0.0 ? lo : hi) = mid;
      }
      return lo;
    }
    prev = s;
  }
  return s_max;
}

// Largest undistorted normalized radius of the image's corners and edge midpoints (the
// distorted one where a point has no undistorted preimage).
double image_radius(const Camera& camera) {
  const double w = camera.width() - 0.5, h = camera.height() - 0.5;
  const double xs[] = {-0.5, 0.5 * (camera.width() - 1), w};
  const double ys[] = {-0.5, 0.5 * (camera.height() - 1), h};
  double r = 0.0;
  for (double x : xs) {
    for (double y : ys) {
      Eigen::Vector2d n;
      if (!camera.normalized_from_pixel({x, y}, &n)) {
        const Intrinsics& k = camera.intrinsics();
        n = {(x - k.cx) / k.fx, (y - k.cy) / k.fy};
      }
      r = std::max(r, n.norm());
    }
  }
  return r;
}

}  // namespace

Status check_depth_range(double near_m, double far_m) {
  if (!std::isfinite(near_m) || !std::isfinite(far_m) || near_m <= 0.0 || far_m <= near_m) {
    return make_error(ErrorCode::kInvalidArgument,
                      "depth range [{}, {}] m: need 0 < near < far, both finite", near_m, far_m);
  }
  return {};
}

Eigen::Matrix4d clip_from_camera(const Camera& camera, double near_m, double far_m) {
  FVV_CHECK(check_depth_range(near_m, far_m).ok());
  const Intrinsics& k = camera.intrinsics();
  const double w = camera.width(), h = camera.height();
  Eigen::Matrix4d p = Eigen::Matrix4d::Zero();
  p(0, 0) = 2.0 * k.fx / w;
  p(0, 2) = (2.0 * k.cx + 1.0 - w) / w;
  p(1, 1) = 2.0 * k.fy / h;
  p(1, 2) = (2.0 * k.cy + 1.0 - h) / h;
  p(2, 2) = (far_m + near_m) / (far_m - near_m);
  p(2, 3) = -2.0 * far_m * near_m / (far_m - near_m);
  p(3, 2) = 1.0;
  return p;
}

Eigen::Matrix4d clip_from_world(const Camera& camera, double near_m, double far_m) {
  Eigen::Matrix4d camera_from_world = Eigen::Matrix4d::Identity();
  camera_from_world.topLeftCorner<3, 3>() = camera.rotation();
  camera_from_world.topRightCorner<3, 1>() = camera.translation();
  return clip_from_camera(camera, near_m, far_m) * camera_from_world;
}

Eigen::Vector2d pixel_from_clip(const Eigen::Vector4d& clip, int width, int height) {
  return {(clip.x() / clip.w() + 1.0) * 0.5 * width - 0.5,
          (clip.y() / clip.w() + 1.0) * 0.5 * height - 0.5};
}

Result<CameraBlock> camera_block(const Camera& camera, double near_m, double far_m) {
  FVV_TRY(check_depth_range(near_m, far_m));
  CameraBlock b{};
  const Eigen::Matrix4f clip = clip_from_camera(camera, near_m, far_m).cast<float>();
  Eigen::Matrix4f camera_from_world = Eigen::Matrix4f::Identity();
  camera_from_world.topLeftCorner<3, 3>() = camera.rotation().cast<float>();
  camera_from_world.topRightCorner<3, 1>() = camera.translation().cast<float>();
  std::memcpy(b.clip_from_camera, clip.data(), sizeof(b.clip_from_camera));
  std::memcpy(b.camera_from_world, camera_from_world.data(), sizeof(b.camera_from_world));
  const Distortion& d = camera.distortion();
  int model = kGlslDistortionNone;
  switch (d.model()) {
    case DistortionModel::kNone:
      break;
    case DistortionModel::kOpenCv: {
      model = kGlslDistortionOpenCv;
      const auto& c = d.opencv_coeffs();
      const double r_image = image_radius(camera);
      const double r2_limit = opencv_fold_r2(c, 4.0 * r_image * r_image);
      b.distortion0[0] = static_cast<float>(c[0]);
      b.distortion0[1] = static_cast<float>(c[1]);
      b.distortion0[2] = static_cast<float>(c[2]);
      b.distortion0[3] = static_cast<float>(c[3]);
      b.distortion1[0] = static_cast<float>(c[4]);
      b.distortion1[1] = static_cast<float>(r2_limit);
      break;
    }
    case DistortionModel::kTsai: {
      model = kGlslDistortionTsai;
      b.distortion0[0] = static_cast<float>(d.kappa1());
      if (d.kappa1() < 0.0) {
        const double r_d_fold = d.tsai_fold_radius();
        b.distortion0[1] = static_cast<float>(2.0 / 3.0 * r_d_fold);
        b.distortion0[2] = static_cast<float>(r_d_fold);
      } else {
        b.distortion0[1] = -1.0f;
      }
      break;
    }
  }
  b.info[0] = static_cast<float>(model);
  b.info[1] = static_cast<float>(camera.width());
  b.info[2] = static_cast<float>(camera.height());
  return b;
}

Result<CameraSet> CameraSet::create(std::span<const Camera> cameras, double near_m, double far_m) {
  if (cameras.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "CameraSet::create: no cameras");
  }
  FVV_TRY(check_depth_range(near_m, far_m));
  GLint alignment = 0;
  glGetIntegerv(GL_UNIFORM_BUFFER_OFFSET_ALIGNMENT, &alignment);
  const std::size_t align = static_cast<std::size_t>(std::max(alignment, 16));
  CameraSet set;
  set.stride_ = (sizeof(CameraBlock) + align - 1) / align * align;
  set.near_m_ = near_m;
  set.far_m_ = far_m;
  set.cameras_.assign(cameras.begin(), cameras.end());
  std::vector<std::byte> bytes(set.stride_ * cameras.size());
  for (std::size_t i = 0; i < cameras.size(); ++i) {
    FVV_ASSIGN_OR_RETURN(CameraBlock b, camera_block(cameras[i], near_m, far_m));
    std::memcpy(bytes.data() + i * set.stride_, &b, sizeof(b));
  }
  FVV_ASSIGN_OR_RETURN(set.buffer_, Buffer::create(bytes.size(), bytes.data()));
  return set;
}

const Camera& CameraSet::camera(int i) const {
  FVV_CHECK(i >= 0 && i < size());
  return cameras_[static_cast<std::size_t>(i)];
}

Status CameraSet::set(int i, const Camera& camera) {
  if (i < 0 || i >= size()) {
    return make_error(ErrorCode::kOutOfRange, "CameraSet::set: camera {} not in 0..{}", i,
                      size() - 1);
  }
  FVV_ASSIGN_OR_RETURN(CameraBlock b, camera_block(camera, near_m_, far_m_));
  cameras_[static_cast<std::size_t>(i)] = camera;
  return buffer_.write(static_cast<std::size_t>(i) * stride_,
                       std::as_bytes(std::span<const CameraBlock>(&b, 1)));
}

void CameraSet::bind(int i, GLuint binding) const {
  FVV_CHECK(i >= 0 && i < size());
  buffer_.bind_range(GL_UNIFORM_BUFFER, binding, static_cast<std::size_t>(i) * stride_,
                     sizeof(CameraBlock));
}

std::string vertex_source_with_camera(std::string_view body) {
  std::string s = "#version 450 core\n";
  s += kCameraGlsl;
  s += "layout(std140, binding = 0) uniform FvvCameraBlock { FvvCamera fvv_camera; };\n";
  s += body;
  return s;
}

}  // namespace fvv::gl
