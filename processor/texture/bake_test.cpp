// Baked vertex colours on a package whose answer is known per vertex.
#include "processor/texture/bake.h"

#include <cmath>
#include <filesystem>

#include <unistd.h>

#include <gtest/gtest.h>

#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/image.h"

namespace fvv::texture {
namespace {

namespace fs = std::filesystem;

float linear(int v) {
  const float s = v / 255.0f;
  return s <= 0.04045f ? s / 12.92f : std::pow((s + 0.055f) / 1.055f, 2.4f);
}

// Two cameras, front and back of the actor, each of whose textures is one flat colour (red and
// green); every even vertex weighs only camera 0 and every odd vertex only camera 1, except
// vertex 5, which no camera sees. Two frames, the second with the colours swapped, so each
// vertex's bake is the mean of red and green in linear light... unless the frames are mixed up.
class BakeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = fs::temp_directory_path() / ("fvv_bake_test_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    FvPackage p;
    p.session = "bake";
    p.fps = 15;
    p.weighting = "eq2";
    p.alpha = 5;
    p.model_resolution = 0.3;
    const body::BodyModel generic = body::BodyModel::generic({0.3});
    p.shape = generic.shape();
    p.vertices = generic.num_vertices();
    p.cameras = {"front", "back"};
    for (int f = 0; f < 2; ++f) p.frames.push_back({f, static_cast<std::uint64_t>(10 + f), f / 15.0,
                                                    generic.default_pose()});
    ASSERT_TRUE(write_fv_package(p, dir).ok());
    nv = static_cast<std::size_t>(p.vertices);

    CameraRig rig;
    const Intrinsics K{150, 150, 159.5, 119.5};
    for (int c = 0; c < 2; ++c) {
      // Looking at the actor's middle from 4 m along -y (front) or +y (back), +z up in the image.
      const double s = c == 0 ? 1 : -1;
      Eigen::Matrix3d R;
      R << s, 0, 0,  0, 0, -1,  0, s, 0;  // rows: camera x, y (down), z (towards the actor)
      const Eigen::Vector3d centre(0, -4 * s, 1.0);
      auto cam = Camera::create(p.cameras[c], 320, 240, K, Distortion::none(), R, -R * centre);
      ASSERT_TRUE(cam.ok()) << cam.error().message;
      rig.cameras.push_back(*cam);
    }
    ASSERT_TRUE(write_calibration(rig, dir / "calibration.json").ok());

    FrameLogWriterOptions wo;
    FrameLogHeader wh;
    wh.camera_id = "weights";
    wh.format = FrameFormat::kMono8;
    wh.width = p.vertices;
    wh.height = 2;
    auto weights = FrameLogWriter::create(dir / "weights.frames", wh, wo);
    ASSERT_TRUE(weights.ok());
    std::vector<std::unique_ptr<FrameLogWriter>> tex;
    for (int c = 0; c < 2; ++c) {
      FrameLogHeader th;
      th.camera_id = p.cameras[c];
      th.format = FrameFormat::kRgb8;
      th.width = 320;
      th.height = 240;
      auto w = FrameLogWriter::create(dir / (p.cameras[c] + ".frames"), th, wo);
      ASSERT_TRUE(w.ok());
      tex.push_back(std::move(*w));
    }
    for (int f = 0; f < 2; ++f) {
      FrameRecordMeta meta;
      meta.trigger_index = 10 + f;
      std::vector<std::uint8_t> rows(nv * 2, 0);
      for (std::size_t v = 0; v < nv; ++v) {
        if (v == 5) continue;
        rows[(v % 2) * nv + v] = 255;
      }
      ASSERT_TRUE((*weights)->append(meta, rows).ok());
      for (int c = 0; c < 2; ++c) {
        Image img = *Image::create(320, 240, PixelFormat::kRgb8);
        const bool red = (c == 0) == (f == 0);
        for (std::size_t i = 0; i < img.data.size(); i += 3) {
          img.data[i] = red ? 200 : 40;
          img.data[i + 1] = red ? 40 : 200;
          img.data[i + 2] = 40;
        }
        ASSERT_TRUE(tex[c]->append(meta, img).ok());
      }
    }
    ASSERT_TRUE((*weights)->close().ok());
    for (auto& t : tex) ASSERT_TRUE(t->close().ok());
  }
  void TearDown() override { fs::remove_all(dir); }
  fs::path dir;
  std::size_t nv = 0;
};

TEST_F(BakeTest, AveragesTheBlendOverFramesInLinearLight) {
  auto r = bake_vertex_colors(dir);
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_EQ(r->colors.size(), nv);
  EXPECT_EQ(r->frames_used, 2);
  // Catches sRGB values averaged (0.47 instead of 0.31), weight rows read as the wrong camera or
  // vertex (every vertex sees its camera's own flat colour: the same answer either way for the
  // mean, so the one-frame bake below checks the rows), frames not all used.
  const float mean_r = 0.5f * (linear(200) + linear(40)), mean_b = linear(40);
  std::size_t checked = 0;
  for (std::size_t v = 0; v < nv; ++v) {
    if (v == 5) continue;
    ASSERT_NEAR(r->colors[v][0], mean_r, 1e-4) << v;
    ASSERT_NEAR(r->colors[v][1], mean_r, 1e-4) << v;
    ASSERT_NEAR(r->colors[v][2], mean_b, 1e-4) << v;
    ++checked;
  }
  EXPECT_EQ(checked, nv - 1);
  // The unseen vertex is coloured from its neighbours, not left black or mid-grey.
  EXPECT_EQ(r->vertices_filled, 1u);
  EXPECT_NEAR(r->colors[5][0], mean_r, 1e-4);

  // One frame: even vertices (camera 0, red in frame 0) red, odd ones (camera 1) green.
  auto one = bake_vertex_colors(dir, 1);
  ASSERT_TRUE(one.ok());
  EXPECT_NEAR(one->colors[0][0], linear(200), 1e-4);
  EXPECT_NEAR(one->colors[0][1], linear(40), 1e-4);
  EXPECT_NEAR(one->colors[1][0], linear(40), 1e-4);
  EXPECT_NEAR(one->colors[1][1], linear(200), 1e-4);
}

TEST_F(BakeTest, AMissingLogIsNamed) {
  fs::remove(dir / "back.frames");
  auto r = bake_vertex_colors(dir);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("back.frames"), std::string::npos) << r.error().message;
}

}  // namespace
}  // namespace fvv::texture
