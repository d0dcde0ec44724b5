// Shared pieces of the fvv_gl tests: the per-process GL context fixture, look-at cameras and the
// CPU reference rasterizer and ray caster the GPU renders are checked against.
#pragma once

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/body_model.h"
#include "core/camera.h"
#include "core/gl/context.h"
#include "core/mask.h"

namespace fvv::gl::testing {

// One debug context per test process (gtest_discover_tests runs one test per process).
// SetUp skips the test, saying why, when no context can be made, unless FVV_REQUIRE_GL is set
// in the environment (CI on machines that must have GL), where it fails instead. TearDown fails
// a test that left GL debug errors behind.
class GlTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite();
  static void TearDownTestSuite();
  void SetUp() override;
  void TearDown() override;
  static Context& context() { return *context_; }

 private:
  static std::unique_ptr<Context> context_;
  static std::string error_;
};

// A camera at `center` (world, metres) looking at `target` with world +Z up in the image.
Camera look_at(const std::string& id, int width, int height, double focal_px,
               const Eigen::Vector3d& center, const Eigen::Vector3d& target,
               const Distortion& distortion = Distortion::none());

// One byte per pixel, the obviously-correct mask.
struct ByteMask {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> v;
  ByteMask(int w, int h) : width(w), height(h), v(static_cast<std::size_t>(w) * h, 0) {}
  std::uint8_t& at(int x, int y) { return v[static_cast<std::size_t>(y) * width + x]; }
  std::uint8_t at(int x, int y) const { return v[static_cast<std::size_t>(y) * width + x]; }
};

// Fills every triangle of `pixels` (projected vertices, image coordinates, v down) whose signed
// area in image coordinates is negative (facing the camera: the mesh is CCW from outside) and
// whose vertices are all valid. A pixel (x, y) is inside when its centre (x, y) is inside the
// triangle, with a top-left rule for centres exactly on an edge.
ByteMask rasterize_reference(std::span<const std::optional<Eigen::Vector2d>> pixels,
                             std::span<const std::array<std::uint32_t, 3>> triangles, int width,
                             int height);

// The exact silhouette of `mesh` through a distorted camera: pixel (x, y) is set when its centre,
// undistorted by `distorted` (Camera::undistort_pixel), lies inside a front-facing triangle of
// the mesh projected by `pinhole`, the same camera without distortion (a bin grid makes it fast).
ByteMask exact_distorted_silhouette(const body::Mesh& mesh, const Camera& pinhole,
                                    const Camera& distorted);

// The comparison of a GPU mask with a reference: how many pixels differ, how many of those have
// a reference 3x3 neighbourhood that is not uniform (i.e. lie within 1 px of the reference
// silhouette boundary), and the intersection over union.
struct MaskComparison {
  std::size_t differing = 0;
  std::size_t differing_off_boundary = 0;
  std::size_t reference_count = 0;
  double iou = 1.0;
};
MaskComparison compare_masks(const BitMask& gpu, const ByteMask& reference);

// Triangle indices binned by the bounding boxes of their projections in `camera` (bins of
// kBin x kBin pixels), so that a ray through a pixel is tested against the few triangles that can
// contain it. Triangles with a vertex behind the camera go into every bin.
class TriangleBins {
 public:
  static constexpr int kBin = 8;
  TriangleBins(const Camera& camera, std::span<const Eigen::Vector3f> vertices,
               std::span<const std::array<std::uint32_t, 3>> triangles);
  // The candidates for pixel (x, y) of the image.
  const std::vector<int>& at(int x, int y) const;

 private:
  int bins_x_ = 0;
  int bins_y_ = 0;
  std::vector<std::vector<int>> bins_;
};

// Nearest ray-triangle hit (Moller-Trumbore, both faces) among `candidates`, as the ray
// parameter; nullopt when none. `min_barycentric` is set to the hit's smallest barycentric
// coordinate (how far inside its triangle the hit lies).
std::optional<double> ray_cast(const Ray& ray, std::span<const Eigen::Vector3f> vertices,
                               std::span<const std::array<std::uint32_t, 3>> triangles,
                               std::span<const int> candidates, double* min_barycentric);

}  // namespace fvv::gl::testing
