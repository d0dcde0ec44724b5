// Calibrated fvv::Camera -> OpenGL: the projection matrix, the per-vertex lens distortion in
// GLSL, and a uniform buffer of cameras for the renderers.
//
// The convention (derivation in docs/gl.md, "Projection"). Camera::project() puts a point at
// pixel (u, v), pixel (0, 0) being the centre of the top-left pixel, v down. fvv::gl draws that
// point at GL window coordinates (u + 0.5, v + 0.5): window row y holds image row y, so
// framebuffers and textures hold images top row first and nothing is flipped on readback. With
// camera-frame coordinates (x, y, z) (OpenCV: x right, y down, z forward, metres), image size
// W x H and depth range [n, f] (metres along the optical axis):
//
//                      | 2 fx / W     0       (2 cx + 1 - W) / W        0        |
//   clip_from_camera = |    0      2 fy / H   (2 cy + 1 - H) / H        0        |
//                      |    0         0       (f + n) / (f - n)   -2 f n / (f - n) |
//                      |    0         0              1                  0        |
//
// so that w_clip = z (the depth along the optical axis), NDC x = (2 u + 1) / W - 1,
// NDC y = (2 v + 1) / H - 1 and NDC z runs from -1 at z = n to +1 at z = f (GL's default depth
// range, no glClipControl). Because image y points down and window y now points "down" too,
// a triangle that is counter-clockwise seen from outside (body::Mesh's winding) is CLOCKWISE in
// window coordinates when it faces the camera: renderers set glFrontFace(GL_CW) and cull
// GL_BACK. Shaders that use gl_FragCoord see (u + 0.5, v + 0.5).
//
// Threads: the free functions are pure; CameraSet is a GL object (objects.h).
#pragma once

#include <Eigen/Core>
#include <span>
#include <string_view>
#include <vector>

#include "core/camera.h"
#include "core/gl/objects.h"

namespace fvv::gl {

// 0 < near_m < far_m, both finite (kInvalidArgument otherwise).
Status check_depth_range(double near_m, double far_m);

// The matrix above. Preconditions (a bug otherwise: aborts): check_depth_range passes.
// Ignores the camera's distortion (see kCameraGlsl for that).
Eigen::Matrix4d clip_from_camera(const Camera& camera, double near_m, double far_m);
// clip_from_camera * [R t; 0 1]: world (metres) -> clip.
Eigen::Matrix4d clip_from_world(const Camera& camera, double near_m, double far_m);
// The inverse of the viewport mapping, for checks: the image pixel (u, v) of a clip-space
// point of a width x height view, u = (x / w + 1) W / 2 - 0.5, v likewise. w must be > 0.
Eigen::Vector2d pixel_from_clip(const Eigen::Vector4d& clip, int width, int height);

// Distortion models as kCameraGlsl numbers them.
inline constexpr int kGlslDistortionNone = 0;
inline constexpr int kGlslDistortionOpenCv = 1;
inline constexpr int kGlslDistortionTsai = 2;

// The CPU image of GLSL `struct FvvCamera` in a std140 uniform block (176 bytes). Matrices are
// column-major floats.
struct CameraBlock {
  float clip_from_camera[16];
  float camera_from_world[16];  // [R t; 0 1]
  // opencv: (k1, k2, p1, p2); tsai: (kappa1, r_u at the fold or -1 when none, r_d at the fold,
  // 0); none: 0.
  float distortion0[4];
  // opencv: (k3, r2_limit, 0, 0) where r2_limit is the squared undistorted radius beyond which
  // the distortion is continued linearly (see kCameraGlsl); others 0.
  float distortion1[4];
  // (model, width, height, 0): model is kGlslDistortion*.
  float info[4];
};
static_assert(sizeof(CameraBlock) == 176);

// The block for a camera. kInvalidArgument from check_depth_range.
Result<CameraBlock> camera_block(const Camera& camera, double near_m, double far_m);

// The GLSL 4.50 snippet (no #version line): paste it after #version into a vertex shader.
// It declares
//   struct FvvCamera { ... };                         // as CameraBlock
//   vec3 fvv_camera_from_world(FvvCamera c, vec3 x_world);   // metres, OpenCV camera frame
//   vec2 fvv_distort(FvvCamera c, vec2 x_undistorted);       // normalized coordinates
//   vec4 fvv_clip_from_camera(FvvCamera c, vec3 x_cam);      // with per-vertex distortion
//   vec4 fvv_clip_from_world(FvvCamera c, vec3 x_world);
// and nothing else (declare the uniform block yourself, e.g.
//   layout(std140, binding = 0) uniform FvvCameraBlock { FvvCamera fvv_camera; };).
//
// Per-vertex distortion: each vertex in front of the camera (z > 0) is moved to where the lens
// puts it, exactly Camera::project()'s formulas in single precision (OpenCV closed form; Tsai
// by Newton iterations on kappa1 r^3 + r - r_u = 0, clamped at the fold like
// Distortion::distort). Vertices land on the pixel Camera::project() gives (to about 1e-3 px),
// but the rasterizer joins them with straight edges where the true image of an edge is a curve:
// the error is the sagitta of that curve, about |d2 distortion| * edge_length^2 / 8. For the
// 21,000-triangle generic body at 320x240 (edges of 1 to 3 px) and k1 = -0.28 it is at most
// 0.0015 px (DistortionChordTest), and the rendered silhouette equals the exact per-pixel
// distorted one (MeshRendererTest); coarse meshes need edges short against the image. Vertices
// behind the camera (z <= 0) are left undistorted (they are clipped away by the near plane; the
// clipped edge is then an interpolation). For the OpenCV model the polynomial is evaluated at
// min(r^2, r2_limit) and continued linearly beyond, so far-off vertices (even at z just above 0)
// stay finite and do not fold back into the image; r2_limit is the smaller of the fold of the
// radial polynomial and twice the image's undistorted corner radius (squared), so everything that
// lands in the image is exact.
extern const std::string_view kCameraGlsl;

// A complete vertex shader source: "#version 450 core", kCameraGlsl, the FvvCameraBlock uniform
// block at CameraSet::kBinding (as `fvv_camera`), then `body` (which must not start with #version).
std::string vertex_source_with_camera(std::string_view body);

// The cameras of a rig in one uniform buffer, one CameraBlock per camera at an offset aligned to
// GL_UNIFORM_BUFFER_OFFSET_ALIGNMENT, with the depth range shared by all.
class CameraSet {
 public:
  // The binding point the fvv::gl renderers read `FvvCameraBlock` from.
  static constexpr GLuint kBinding = 0;

  // kInvalidArgument for an empty list or a bad depth range; GL errors as Buffer::create.
  static Result<CameraSet> create(std::span<const Camera> cameras, double near_m = 0.05,
                                  double far_m = 100.0);

  CameraSet() = default;
  int size() const { return static_cast<int>(cameras_.size()); }
  const Camera& camera(int i) const;  // 0 <= i < size() (a bug otherwise: aborts)
  double near_m() const { return near_m_; }
  double far_m() const { return far_m_; }
  const Buffer& buffer() const { return buffer_; }
  std::size_t stride_bytes() const { return stride_; }

  // Replaces camera i (the viewer's moving virtual camera). kOutOfRange for a bad index.
  Status set(int i, const Camera& camera);
  // glBindBufferRange(GL_UNIFORM_BUFFER, binding, ...) of camera i's block.
  void bind(int i, GLuint binding = kBinding) const;

 private:
  std::vector<Camera> cameras_;
  Buffer buffer_;
  std::size_t stride_ = 0;
  double near_m_ = 0.0;
  double far_m_ = 0.0;
};

}  // namespace fvv::gl
