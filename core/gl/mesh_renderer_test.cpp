// Mesh rendering against CPU ground truth: silhouettes against a reference rasterizer that uses
// Camera::project(), depth against ray casting, shading against the Lambert formula.
#include "core/gl/mesh_renderer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <vector>

#include "core/body_model.h"
#include "core/gl/gl_test_util.h"

namespace fvv::gl {
namespace {

using testing::ByteMask;
using testing::compare_masks;
using testing::GlTest;
using testing::look_at;
using testing::MaskComparison;
using testing::rasterize_reference;

class MeshRendererTest : public GlTest {
 protected:
  void SetUp() override {
    GlTest::SetUp();
    if (IsSkipped() || HasFatalFailure()) return;
    auto r = MeshRenderer::create();
    ASSERT_TRUE(r.ok()) << r.error().message;
    renderer_.emplace(std::move(r).value());
  }
  void TearDown() override {
    renderer_.reset();
    GlTest::TearDown();
  }

  // The CPU reference: every vertex through Camera::project() (distortion included), then
  // rasterize_reference.
  static ByteMask reference_silhouette(const body::Mesh& mesh, const Camera& c) {
    std::vector<std::optional<Eigen::Vector2d>> pixels;
    for (const auto& v : mesh.vertices) pixels.push_back(c.project(v.cast<double>()));
    return rasterize_reference(pixels, mesh.triangles, c.width(), c.height());
  }

  static void expect_close(const MaskComparison& m, const char* what) {
    std::printf("%s: %zu of %zu reference pixels differ (%zu off the boundary), IoU %.5f\n", what,
                m.differing, m.reference_count, m.differing_off_boundary, m.iou);
    EXPECT_GT(m.reference_count, 1000u) << what << ": the actor is not in view";
    EXPECT_EQ(m.differing_off_boundary, 0u) << what;
    EXPECT_GT(m.iou, 0.995) << what;
  }

  std::optional<MeshRenderer> renderer_;
  body::BodyModel model_ = body::BodyModel::generic();
};

// Catches: any disagreement between the GPU silhouette and Camera::project() - a half-pixel
// offset, a flipped or transposed image, wrong culling of a closed mesh's front faces, a
// stale framebuffer. The generic body (about 21,000 triangles) in its default pose through a
// 320x240 camera, against the CPU rasterizer with the same pixel-centre rule. What may differ:
// pixels whose centre lies within float rounding (~1e-5 px) of a triangle edge, where the GPU's
// single-precision projection and the reference's double precision fall on different sides;
// so no difference may lie off the silhouette boundary and IoU must exceed 0.995 (the run
// prints the actual counts: typically 0 to a few pixels).
TEST_F(MeshRendererTest, SilhouetteMatchesTheCpuReferenceRasterizer) {
  const body::Mesh mesh = model_.posed_mesh(model_.default_pose());
  const Camera cameras[] = {look_at("front", 320, 240, 300.0, {0.4, 3.4, 1.2}, {0.0, 0.0, 0.9})};
  auto set = CameraSet::create(cameras);
  auto gpu_mesh = GpuMesh::from_body_mesh(mesh, false);
  ASSERT_TRUE(set.ok() && gpu_mesh.ok());
  EXPECT_GT(gpu_mesh->triangle_count(), 19000);
  BitMask mask;
  ASSERT_TRUE(renderer_->render_silhouette(*gpu_mesh, *set, 0, &mask).ok());
  ASSERT_EQ(mask.width(), 320);
  ASSERT_EQ(mask.height(), 240);
  const MaskComparison m = compare_masks(mask, reference_silhouette(mesh, cameras[0]));
  expect_close(m, "undistorted");
  EXPECT_LE(m.differing, 20u);
}

// Catches: the per-vertex distortion going wrong inside a render (uniform block not bound for
// the view, model or coefficients lost), against two references: (1) the same triangles with
// every vertex through Camera::project() with distortion (the same approximation, so only
// rounding may differ) and (2) the exact distorted silhouette: each pixel centre undistorted
// with Camera::undistort_pixel() and tested against the pinhole projection, so that the
// per-vertex approximation's error (straight edges between distorted vertices) is measured too.
TEST_F(MeshRendererTest, DistortedSilhouetteMatchesProjectPerVertexAndPerPixel) {
  const body::Mesh mesh = model_.posed_mesh(model_.default_pose());
  const Distortion lens = *Distortion::opencv({-0.28, 0.09, 1.2e-3, -8e-4, -0.012});
  const Camera distorted = look_at("d", 320, 240, 300.0, {0.4, 3.4, 1.2}, {0.0, 0.0, 0.9}, lens);
  const Camera pinhole = look_at("p", 320, 240, 300.0, {0.4, 3.4, 1.2}, {0.0, 0.0, 0.9});
  const Camera cameras[] = {distorted};
  auto set = CameraSet::create(cameras);
  auto gpu_mesh = GpuMesh::from_body_mesh(mesh, false);
  ASSERT_TRUE(set.ok() && gpu_mesh.ok());
  BitMask mask;
  ASSERT_TRUE(renderer_->render_silhouette(*gpu_mesh, *set, 0, &mask).ok());
  expect_close(compare_masks(mask, reference_silhouette(mesh, distorted)),
               "distorted, per-vertex reference");

  // (2): every pixel centre undistorted to the pinhole image and tested against the pinhole
  // projection of every front-facing triangle (exactly, in double precision).
  const ByteMask exact = testing::exact_distorted_silhouette(mesh, pinhole, distorted);
  expect_close(compare_masks(mask, exact), "distorted, exact per-pixel reference");
}

// Catches: atlas tiles bleeding into each other, a wrong tile offset or stride in the readback,
// a view bound with another view's camera, and mixed view sizes. Eight cameras around the actor
// (one smaller than the rest), all views in one call, against single-view renders and the CPU
// reference of each view.
TEST_F(MeshRendererTest, EightViewsInOneCallMatchSingleViewsAndTheReference) {
  const body::Mesh mesh = model_.posed_mesh(model_.initialization_pose());
  std::vector<Camera> cameras;
  for (int i = 0; i < 8; ++i) {
    const double a = 2.0 * M_PI * i / 8.0 + 0.3;
    const int w = i == 5 ? 200 : 320, h = i == 5 ? 150 : 240;
    cameras.push_back(look_at("cam" + std::to_string(i), w, h, 0.95 * w,
                              {3.2 * std::cos(a), 3.2 * std::sin(a), 1.0 + 0.2 * (i % 3)},
                              {0.0, 0.0, 0.9}));
  }
  auto set = CameraSet::create(cameras);
  auto gpu_mesh = GpuMesh::from_body_mesh(mesh, false);
  ASSERT_TRUE(set.ok() && gpu_mesh.ok());
  std::vector<BitMask> masks;
  ASSERT_TRUE(renderer_->render_silhouettes(*gpu_mesh, *set, &masks).ok());
  ASSERT_EQ(masks.size(), 8u);
  for (int i = 0; i < 8; ++i) {
    SCOPED_TRACE(i);
    ASSERT_EQ(masks[i].width(), cameras[i].width());
    ASSERT_EQ(masks[i].height(), cameras[i].height());
    BitMask single;
    ASSERT_TRUE(renderer_->render_silhouette(*gpu_mesh, *set, i, &single).ok());
    EXPECT_TRUE(single == masks[i]);
    const MaskComparison m = compare_masks(masks[i], reference_silhouette(mesh, cameras[i]));
    expect_close(m, ("view " + std::to_string(i)).c_str());
  }
}

// Catches: update_positions writing the wrong range or not reaching the draw (a stale pose),
// and the kRecompute path: after updating the default-pose mesh to another pose it must render
// exactly like a mesh uploaded in that pose.
TEST_F(MeshRendererTest, UpdatedPositionsRenderLikeAFreshUpload) {
  const body::Mesh first = model_.posed_mesh(model_.default_pose());
  const body::Mesh second = model_.posed_mesh(model_.initialization_pose());
  const Camera cameras[] = {look_at("c", 320, 240, 300.0, {-1.0, 3.0, 1.3}, {0.0, 0.0, 0.9})};
  auto set = CameraSet::create(cameras);
  auto updated = GpuMesh::from_body_mesh(first, true);
  auto fresh = GpuMesh::from_body_mesh(second, true);
  ASSERT_TRUE(set.ok() && updated.ok() && fresh.ok());
  BitMask before, after, expected;
  ASSERT_TRUE(renderer_->render_silhouette(*updated, *set, 0, &before).ok());
  ASSERT_TRUE(updated->update_positions(second.vertices, NormalUpdate::kRecompute).ok());
  ASSERT_TRUE(renderer_->render_silhouette(*updated, *set, 0, &after).ok());
  ASSERT_TRUE(renderer_->render_silhouette(*fresh, *set, 0, &expected).ok());
  EXPECT_FALSE(before == expected);
  EXPECT_TRUE(after == expected);
  ShadingOptions shading;
  auto colour_updated = renderer_->render_color(*updated, *set, 0, shading);
  auto colour_fresh = renderer_->render_color(*fresh, *set, 0, shading);
  ASSERT_TRUE(colour_updated.ok() && colour_fresh.ok());
  EXPECT_EQ(colour_updated->data, colour_fresh->data);

  std::vector<Eigen::Vector3f> too_few(10);
  EXPECT_EQ(updated->update_positions(too_few).error().code, ErrorCode::kInvalidArgument);
  auto no_normals = GpuMesh::from_body_mesh(first, false);
  EXPECT_FALSE(no_normals->update_positions(first.vertices, NormalUpdate::kRecompute).ok());
}

// Catches: depth in the wrong units or frame (window depth instead of metres along the optical
// axis, distance along the ray instead of z), front faces culled instead of back faces (the
// depth would be the far side of the body), no depth test. At pixels whose centre ray hits a
// triangle well inside (all barycentrics > 0.02, so both sides agree which triangle it is),
// the GPU depth must equal the ray-cast z to 1e-4 m; background pixels must be 0.
TEST_F(MeshRendererTest, DepthMatchesRayCasting) {
  const body::Mesh mesh = model_.posed_mesh(model_.initialization_pose());
  const Camera c = look_at("c", 320, 240, 300.0, {1.2, 2.2, 1.4}, {0.0, 0.0, 0.9});
  const Camera cameras[] = {c};
  auto set = CameraSet::create(cameras);
  auto gpu_mesh = GpuMesh::from_body_mesh(mesh, false);
  ASSERT_TRUE(set.ok() && gpu_mesh.ok());
  auto depth = renderer_->render_depth(*gpu_mesh, *set, 0);
  ASSERT_TRUE(depth.ok()) << depth.error().message;
  ASSERT_EQ(depth->type(), CV_32FC1);
  int checked = 0, background = 0;
  double worst = 0.0;
  // Every third pixel of the body's bounding box (plus a margin of background).
  const testing::TriangleBins bins(c, mesh.vertices, mesh.triangles);
  cv::Mat on_body = *depth > 0.0f;
  const cv::Rect box = cv::boundingRect(on_body);
  ASSERT_GT(box.area(), 1000);
  for (int y = std::max(0, box.y - 6); y < std::min(240, box.y + box.height + 6); y += 3) {
    for (int x = std::max(0, box.x - 6); x < std::min(320, box.x + box.width + 6); x += 3) {
      const auto ray = c.back_project({x, y});
      ASSERT_TRUE(ray);
      double min_bary = 0.0;
      const auto t =
          testing::ray_cast(*ray, mesh.vertices, mesh.triangles, bins.at(x, y), &min_bary);
      const float gpu = depth->at<float>(y, x);
      if (!t) {
        // Off the body: 0, unless the centre is within rounding of an edge.
        if (gpu != 0.0f) {
          ADD_FAILURE() << "pixel " << x << "," << y << " has depth " << gpu << " but no hit";
        }
        ++background;
        continue;
      }
      if (min_bary < 0.02) continue;
      const double z = c.to_camera(ray->at(*t)).z();
      worst = std::max(worst, std::abs(gpu - z));
      EXPECT_NEAR(gpu, z, 1e-4) << "pixel " << x << "," << y;
      ++checked;
    }
  }
  std::printf("depth: %d pixels checked, worst |gpu - ray cast| = %.2g m, %d background\n", checked,
              worst, background);
  EXPECT_GT(checked, 500);
  EXPECT_GT(background, 100);
}

// A square of side 2 m centred at `center` with outward normal `n`, CCW seen from outside.
struct Quad {
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::array<std::uint32_t, 3>> triangles = {{0, 1, 2}, {0, 2, 3}};
  std::vector<Eigen::Vector3f> normals;
  std::vector<std::array<std::uint8_t, 4>> colors;
  std::vector<Eigen::Vector2f> uvs;
};
Quad make_quad(const Eigen::Vector3f& center, const Eigen::Vector3f& n) {
  const Eigen::Vector3f a = n.unitOrthogonal(), b = n.cross(a);
  Quad q;
  q.positions = {center - a - b, center + a - b, center + a + b, center - a + b};
  q.normals.assign(4, n);
  q.colors = {{255, 0, 0, 255}, {255, 0, 0, 255}, {255, 0, 0, 255}, {255, 0, 0, 255}};
  q.uvs = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  return q;
}

// Catches: the Lambert term with the light in the wrong frame or sign, face normals from
// derivatives pointing inwards (the cross product order depends on the window convention), the
// ambient and diffuse terms mixed up, vertex colours ignored, and the unlit mode. A plane facing
// the camera, tilted 40 degrees, lit from a known direction: the centre pixel must be
// 255 * albedo * (ambient + diffuse * max(0, n . l)) to +-1.
TEST_F(MeshRendererTest, LambertShadingOfATiltedPlane) {
  const Camera c = look_at("c", 64, 48, 60.0, {0.0, 5.0, 1.0}, {0.0, 0.0, 1.0});
  const Camera cameras[] = {c};
  auto set = CameraSet::create(cameras);
  ASSERT_TRUE(set.ok());
  // Facing +Y (the camera), tilted about Z by 40 degrees.
  const float tilt = 40.0f * static_cast<float>(M_PI) / 180.0f;
  const Eigen::Vector3f n(std::sin(tilt), std::cos(tilt), 0.0f);
  Quad q = make_quad({0.0f, 0.0f, 1.0f}, n);
  MeshData data{q.positions, q.triangles, q.normals, q.colors, {}};
  auto quad = GpuMesh::create(data);
  ASSERT_TRUE(quad.ok()) << quad.error().message;
  ShadingOptions shading;
  shading.light_direction_world = Eigen::Vector3f(0.2f, 0.9f, 0.4f).normalized();
  shading.ambient = 0.2f;
  shading.diffuse = 0.6f;
  shading.base_color = {0.5f, 0.5f, 0.5f};
  const float lambert = std::max(0.0f, n.dot(shading.light_direction_world));
  const auto centre = c.project({0.0, 0.0, 1.0});
  ASSERT_TRUE(centre);
  const int cx = static_cast<int>(std::lround(centre->x()));
  const int cy = static_cast<int>(std::lround(centre->y()));

  for (bool faceted : {false, true}) {
    SCOPED_TRACE(faceted ? "faceted" : "vertex normals");
    shading.faceted = faceted;
    shading.use_vertex_colors = true;
    auto image = renderer_->render_color(*quad, *set, 0, shading);
    ASSERT_TRUE(image.ok()) << image.error().message;
    const std::uint8_t* p = image->row(cy) + 3 * cx;
    EXPECT_NEAR(p[0], 255.0f * (shading.ambient + shading.diffuse * lambert), 1.0);
    EXPECT_EQ(p[1], 0);
    EXPECT_EQ(p[2], 0);
    EXPECT_EQ(image->row(0)[0], 0);  // background
    shading.use_vertex_colors = false;
    image = renderer_->render_color(*quad, *set, 0, shading);
    ASSERT_TRUE(image.ok());
    p = image->row(cy) + 3 * cx;
    const float grey = 255.0f * 0.5f * (shading.ambient + shading.diffuse * lambert);
    EXPECT_NEAR(p[0], grey, 1.0);
    EXPECT_NEAR(p[1], grey, 1.0);
  }
  shading.mode = ShadingOptions::Mode::kUnlit;
  auto unlit = renderer_->render_color(*quad, *set, 0, shading);
  ASSERT_TRUE(unlit.ok());
  EXPECT_NEAR(unlit->row(cy)[3 * cx], 128, 1);
  shading.light_direction_world = {0.0f, 0.0f, 2.0f};
  EXPECT_EQ(renderer_->render_color(*quad, *set, 0, shading).error().code,
            ErrorCode::kInvalidArgument);
}

// Catches: UVs or texture rows flipped: texture row 0 is the image's top row and t = 0 must
// show it (fvv::gl's image-row convention), s = 0 its left column; and a texture accepted for a
// mesh without UVs. A plane facing the camera, its UVs set from where its corners appear in the
// image, textured with 2x2 texels (red, green / blue, white): each image quadrant of the plane
// must show its texel.
TEST_F(MeshRendererTest, TexturedPlaneShowsTheTextureTheRightWayUp) {
  const Camera c = look_at("c", 64, 48, 80.0, {0.0, 5.0, 1.0}, {0.0, 0.0, 1.0});
  const Camera cameras[] = {c};
  auto set = CameraSet::create(cameras);
  Quad q = make_quad({0.0f, 0.0f, 1.0f}, {0.0f, 1.0f, 0.0f});
  const auto centre = c.project({0.0, 0.0, 1.0});
  ASSERT_TRUE(centre);
  for (std::size_t i = 0; i < 4; ++i) {
    const auto pixel = c.project(q.positions[i].cast<double>());
    ASSERT_TRUE(pixel);
    q.uvs[i] = {pixel->x() < centre->x() ? 0.0f : 1.0f, pixel->y() < centre->y() ? 0.0f : 1.0f};
  }
  MeshData data{q.positions, q.triangles, q.normals, {}, q.uvs};
  auto quad = GpuMesh::create(data);
  ASSERT_TRUE(set.ok() && quad.ok());
  auto image = Image::create(2, 2, PixelFormat::kRgb8);
  const std::uint8_t texels[] = {255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255};
  std::copy(std::begin(texels), std::end(texels), image->data.begin());
  auto texture = Texture2D::from_image(*image, {GL_NEAREST, GL_NEAREST, GL_CLAMP_TO_EDGE});
  ASSERT_TRUE(texture.ok());
  ShadingOptions unlit;
  unlit.mode = ShadingOptions::Mode::kUnlit;
  auto render = renderer_->render_color(*quad, *set, 0, unlit, &*texture);
  ASSERT_TRUE(render.ok()) << render.error().message;
  auto at = [&](double dx, double dy) {
    const int x = static_cast<int>(std::lround(centre->x() + dx));
    const int y = static_cast<int>(std::lround(centre->y() + dy));
    const std::uint8_t* px = render->row(y) + 3 * x;
    return std::array<int, 3>{px[0], px[1], px[2]};
  };
  EXPECT_EQ(at(-8, -8), (std::array<int, 3>{255, 0, 0}));    // top left
  EXPECT_EQ(at(8, -8), (std::array<int, 3>{0, 255, 0}));     // top right
  EXPECT_EQ(at(-8, 8), (std::array<int, 3>{0, 0, 255}));     // bottom left
  EXPECT_EQ(at(8, 8), (std::array<int, 3>{255, 255, 255}));  // bottom right
  auto plain = GpuMesh::create({q.positions, q.triangles});
  EXPECT_EQ(renderer_->render_color(*plain, *set, 0, unlit, &*texture).error().code,
            ErrorCode::kInvalidArgument);
}

// Catches: the colour path drawing a different set of pixels than the silhouette path (another
// projection, culling or raster state): with a black background and ambient light, the
// non-black pixels of the shaded body are exactly its silhouette.
TEST_F(MeshRendererTest, ShadedBodyCoversExactlyItsSilhouette) {
  const body::Mesh mesh = model_.posed_mesh(model_.default_pose());
  const Camera cameras[] = {look_at("c", 640, 480, 600.0, {0.8, 3.3, 1.5}, {0.0, 0.0, 0.9},
                                    *Distortion::opencv({-0.1, 0.01, 0.0, 0.0, 0.0}))};
  auto set = CameraSet::create(cameras);
  auto gpu_mesh = GpuMesh::from_body_mesh(mesh, true);
  ASSERT_TRUE(set.ok() && gpu_mesh.ok());
  auto image = renderer_->render_color(*gpu_mesh, *set, 0, ShadingOptions{});
  ASSERT_TRUE(image.ok()) << image.error().message;
  BitMask silhouette;
  ASSERT_TRUE(renderer_->render_silhouette(*gpu_mesh, *set, 0, &silhouette).ok());
  BitMask lit(640, 480);
  for (int y = 0; y < 480; ++y) {
    for (int x = 0; x < 640; ++x) {
      const std::uint8_t* p = image->row(y) + 3 * x;
      lit.set(x, y, p[0] != 0 || p[1] != 0 || p[2] != 0);
    }
  }
  EXPECT_GT(silhouette.count(), 10000u);
  EXPECT_EQ(xor_count(lit, silhouette), 0u);
}

// Catches: meshes that would make the GPU read out of bounds accepted silently.
TEST_F(MeshRendererTest, MalformedMeshesAreRejected) {
  const std::vector<Eigen::Vector3f> positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  const std::vector<std::array<std::uint32_t, 3>> bad = {{0, 1, 3}};
  auto out_of_range = GpuMesh::create({positions, bad});
  ASSERT_FALSE(out_of_range.ok());
  EXPECT_NE(out_of_range.error().message.find("vertex 3"), std::string::npos);
  const std::vector<std::array<std::uint32_t, 3>> good = {{0, 1, 2}};
  const std::vector<Eigen::Vector3f> two_normals(2);
  EXPECT_FALSE(GpuMesh::create({positions, good, two_normals}).ok());
  EXPECT_FALSE(GpuMesh::create({{}, good}).ok());
  EXPECT_TRUE(GpuMesh::create({positions, good}).ok());
}

}  // namespace
}  // namespace fvv::gl
