// The camera convention: clip_from_world against Camera::project(), and the GLSL snippet's
// per-vertex distortion against the CPU model.
#include "core/gl/camera_projection.h"

#include <gtest/gtest.h>

#include <random>
#include <string>
#include <vector>

#include "core/body_model.h"
#include "core/gl/framebuffer.h"
#include "core/gl/gl_test_util.h"
#include "core/gl/program.h"

namespace fvv::gl {
namespace {

using testing::GlTest;
using testing::look_at;

// Random cameras: sizes, focal lengths, principal points off centre, poses all over.
std::vector<Camera> random_cameras(std::mt19937& rng, int n, const Distortion& distortion) {
  std::uniform_int_distribution<int> size(60, 2000);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::vector<Camera> cameras;
  for (int i = 0; i < n; ++i) {
    const int w = size(rng), h = size(rng);
    const double f = w * (0.6 + 0.45 * (1.0 + unit(rng)));  // 0.6 w .. 1.5 w
    const Eigen::Vector3d center(3.0 * unit(rng), 3.0 * unit(rng), 1.0 + unit(rng));
    const Eigen::Vector3d target(0.2 * unit(rng), 0.2 * unit(rng), 1.0 + 0.3 * unit(rng));
    Camera c = look_at("cam" + std::to_string(i), w, h, f, center, target, distortion);
    cameras.push_back(c);
  }
  return cameras;
}

// World points that project inside the image (with a margin), at depths 0.5..8 m.
std::vector<Eigen::Vector3d> points_in_view(std::mt19937& rng, const Camera& c, int n) {
  std::uniform_real_distribution<double> u(0.0, c.width() - 1.0), v(0.0, c.height() - 1.0);
  std::uniform_real_distribution<double> depth(0.5, 8.0);
  std::vector<Eigen::Vector3d> points;
  while (static_cast<int>(points.size()) < n) {
    const auto ray = c.back_project({u(rng), v(rng)});
    if (!ray) continue;
    const double z = depth(rng);
    points.push_back(ray->at(z / ray->direction.dot(c.optical_axis())));
  }
  return points;
}

// Catches: a wrong sign or half-pixel offset in the principal-point column, fx/fy or W/H swapped,
// a y flip, a transposed R (the convention everything else relies on). < 1e-3 px on random
// cameras and points; in double precision it is far below that.
TEST(ClipFromWorldTest, LandsOnTheProjectedPixel) {
  std::mt19937 rng(7);
  double worst = 0.0;
  for (const Camera& c : random_cameras(rng, 50, Distortion::none())) {
    const Eigen::Matrix4d m = clip_from_world(c, 0.1, 50.0);
    for (const Eigen::Vector3d& x : points_in_view(rng, c, 100)) {
      const Eigen::Vector4d clip = m * x.homogeneous();
      ASSERT_GT(clip.w(), 0.0);
      const Eigen::Vector2d gl_pixel = pixel_from_clip(clip, c.width(), c.height());
      const auto expected = c.project(x);
      ASSERT_TRUE(expected);
      worst = std::max(worst, (gl_pixel - *expected).norm());
      // w is the depth along the optical axis.
      EXPECT_NEAR(clip.w(), c.to_camera(x).z(), 1e-9);
    }
  }
  EXPECT_LT(worst, 1e-3);
  std::printf("worst |clip_from_world - project| = %.3g px\n", worst);
}

// Catches: a depth row that does not map near to NDC -1 and far to +1 (points then vanish
// behind the far plane or in front of the near one).
TEST(ClipFromWorldTest, NearAndFarMapToTheDepthRange) {
  std::mt19937 rng(3);
  const Camera c = random_cameras(rng, 1, Distortion::none())[0];
  const Eigen::Matrix4d m = clip_from_camera(c, 0.25, 40.0);
  const Eigen::Vector4d near_clip = m * Eigen::Vector4d(0.1, -0.05, 0.25, 1.0);
  const Eigen::Vector4d far_clip = m * Eigen::Vector4d(3.0, 2.0, 40.0, 1.0);
  EXPECT_NEAR(near_clip.z() / near_clip.w(), -1.0, 1e-12);
  EXPECT_NEAR(far_clip.z() / far_clip.w(), 1.0, 1e-12);
  EXPECT_FALSE(check_depth_range(0.0, 1.0).ok());
  EXPECT_FALSE(check_depth_range(2.0, 1.0).ok());
  EXPECT_FALSE(camera_block(c, -1.0, 1.0).ok());
}

class GlslProjectionTest : public GlTest {
 protected:
  // Runs the snippet's fvv_clip_from_world on `points` in a vertex shader for camera `c` and
  // captures the resulting pixel (through the viewport mapping) with transform feedback.
  std::vector<Eigen::Vector2d> gpu_pixels(const Camera& c,
                                          const std::vector<Eigen::Vector3d>& pts) {
    std::string vertex = "#version 450 core\n";
    vertex += kCameraGlsl;
    vertex += R"glsl(
layout(std140, binding = 0) uniform FvvCameraBlock { FvvCamera fvv_camera; };
layout(location = 0) in vec3 position;
out vec2 pixel;
void main() {
  vec4 clip = fvv_clip_from_world(fvv_camera, position);
  pixel = (clip.xy / clip.w + 1.0) * 0.5 * fvv_camera.info.yz - 0.5;
  gl_Position = clip;
}
)glsl";
    const ShaderSource sources[] = {{GL_VERTEX_SHADER, vertex}};
    const std::string varyings[] = {"pixel"};
    auto program = Program::create("feedback", sources, varyings);
    EXPECT_TRUE(program.ok()) << program.error().message;
    if (!program.ok()) return {};
    std::vector<Eigen::Vector3f> positions;
    for (const auto& p : pts) positions.push_back(p.cast<float>());
    auto input = Buffer::create(std::span<const Eigen::Vector3f>(positions));
    auto output = Buffer::create(pts.size() * sizeof(Eigen::Vector2f));
    auto vao = VertexArray::create();
    const Camera cameras[] = {c};
    auto set = CameraSet::create(cameras, 0.05, 100.0);
    EXPECT_TRUE(input.ok() && output.ok() && vao.ok() && set.ok());
    vao->attribute(0, *input, 3, GL_FLOAT, false, 12);
    vao->bind();
    // A surfaceless context has no default framebuffer: a draw needs a complete one, even
    // with the rasterizer off.
    auto fb = Framebuffer::create({1, 1, {ColorFormat::kR8}, DepthFormat::kNone});
    EXPECT_TRUE(fb.ok());
    fb->bind();
    set->bind(0);
    output->bind_base(GL_TRANSFORM_FEEDBACK_BUFFER, 0);
    program->use();
    glEnable(GL_RASTERIZER_DISCARD);
    glBeginTransformFeedback(GL_POINTS);
    glDrawArrays(GL_POINTS, 0, static_cast<GLsizei>(pts.size()));
    glEndTransformFeedback();
    glDisable(GL_RASTERIZER_DISCARD);
    std::vector<Eigen::Vector2f> pixels(pts.size());
    EXPECT_TRUE(output->read(0, std::as_writable_bytes(std::span(pixels))).ok());
    std::vector<Eigen::Vector2d> out;
    for (const auto& p : pixels) out.push_back(p.cast<double>());
    return out;
  }

  // The worst pixel error over random cameras of `distortion` and points in their images.
  double worst_error(const Distortion& distortion, int cameras, std::uint32_t seed) {
    std::mt19937 rng(seed);
    double worst = 0.0;
    for (const Camera& c : random_cameras(rng, cameras, distortion)) {
      const auto points = points_in_view(rng, c, 200);
      const auto gpu = gpu_pixels(c, points);
      if (gpu.size() != points.size()) return 1e9;
      for (std::size_t i = 0; i < points.size(); ++i) {
        const auto expected = c.project(points[i]);
        if (!expected) return 1e9;
        // Relative to the image size: float precision is ~1e-7 of the coordinates.
        worst =
            std::max(worst, (gpu[i] - *expected).norm() * 1000.0 / std::max(c.width(), c.height()));
      }
    }
    return worst;
  }
};

// Catches: the GLSL distortion formulas drifting from core/camera.h (coefficient order, the
// tangential terms, Tsai's inverse), the snippet's uniform block layout disagreeing with
// CameraBlock (std140 offsets), and the viewport mapping. Errors are per 1000 px of image size,
// float precision: under 2e-3 px.
TEST_F(GlslProjectionTest, SnippetMatchesCameraProjectWithDistortion) {
  const double none = worst_error(Distortion::none(), 5, 11);
  const double opencv =
      worst_error(*Distortion::opencv({-0.28, 0.09, 1.2e-3, -8e-4, -0.012}), 5, 12);
  const double pincushion = worst_error(*Distortion::opencv({0.12, 0.02, 0.0, 0.0, 0.0}), 5, 13);
  const double tsai_barrel = worst_error(*Distortion::tsai(-0.25, 1.0), 5, 14);
  const double tsai_pincushion = worst_error(*Distortion::tsai(0.3, 1.0), 5, 15);
  std::printf(
      "worst GPU vs project(), px per 1000 px: none %.2g, opencv %.2g / %.2g, tsai %.2g / "
      "%.2g\n",
      none, opencv, pincushion, tsai_barrel, tsai_pincushion);
  EXPECT_LT(none, 2e-3);
  EXPECT_LT(opencv, 2e-3);
  EXPECT_LT(pincushion, 2e-3);
  EXPECT_LT(tsai_barrel, 2e-3);
  EXPECT_LT(tsai_pincushion, 2e-3);
}

// Catches: the r2_limit continuation folding far-off vertices back into the image or making
// them non-finite (a triangle from a vertex just in front of the camera plane would smear across
// the whole view).
TEST_F(GlslProjectionTest, VerticesFarOutsideTheImageStayOutside) {
  const Camera c = look_at("c", 320, 240, 300.0, {0.0, 3.0, 1.0}, {0.0, 0.0, 1.0},
                           *Distortion::opencv({-0.35, 0.12, 0.0, 0.0, -0.02}));
  std::vector<Eigen::Vector3d> points;
  for (double lateral : {1.0, 3.0, 10.0, 100.0}) {
    for (double z : {1e-4, 0.01, 1.0}) {
      // In the camera frame: far to the right and below, at depth z.
      const Eigen::Vector3d x_cam(lateral, 0.7 * lateral, z);
      points.push_back(c.rotation().transpose() * (x_cam - c.translation()));
    }
  }
  const auto gpu = gpu_pixels(c, points);
  ASSERT_EQ(gpu.size(), points.size());
  for (std::size_t i = 0; i < gpu.size(); ++i) {
    ASSERT_TRUE(std::isfinite(gpu[i].x()) && std::isfinite(gpu[i].y())) << i;
    EXPECT_GT(gpu[i].x(), 320.0) << i;
    EXPECT_GT(gpu[i].y(), 240.0) << i;
  }
}

// Catches: an over-optimistic claim about the per-vertex approximation (docs, kCameraGlsl).
// For every edge of the generic body model seen by a strongly distorted 320x240 camera, the
// distance of the true image of the edge's midpoint from the straight chord the rasterizer draws
// between its distorted end points stays below 0.1 px (the measured value is printed).
TEST(DistortionChordTest, EdgesOfTheBodyModelBendLessThanATenthOfAPixel) {
  const body::BodyModel model = body::BodyModel::generic();
  const body::Mesh mesh = model.posed_mesh(model.default_pose());
  const Camera c = look_at("c", 320, 240, 300.0, {0.3, 3.2, 1.1}, {0.0, 0.0, 0.95},
                           *Distortion::opencv({-0.28, 0.09, 1.2e-3, -8e-4, -0.012}));
  double worst = 0.0;
  for (const auto& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d a = mesh.vertices[t[k]].cast<double>();
      const Eigen::Vector3d b = mesh.vertices[t[(k + 1) % 3]].cast<double>();
      const auto pa = c.project(a), pb = c.project(b), pm = c.project(0.5 * (a + b));
      if (!pa || !pb || !pm || !c.in_image(*pa)) continue;
      const Eigen::Vector2d d = *pb - *pa;
      const double len = d.norm();
      if (len < 1e-9) continue;
      const Eigen::Vector2d r = *pm - *pa;
      worst = std::max(worst, std::abs(d.x() * r.y() - d.y() * r.x()) / len);
    }
  }
  std::printf("worst chord error of a body-model edge: %.4f px\n", worst);
  EXPECT_LT(worst, 0.1);
}

}  // namespace
}  // namespace fvv::gl
