// The GL energy against the CPU energy: the same numbers and the same silhouettes, pixel for
// pixel, on the same input.
#include <gtest/gtest.h>

#include <random>

#include "core/gl/gl_test_util.h"
#include "processor/track/energy.h"
#include "processor/track/gl_energy.h"
#include "processor/track/track_test_util.h"

namespace fvv::track {
namespace {

class GlEnergyTest : public gl::testing::GlTest {};


// Catches: a GPU rasterization rule that differs from raster.h's (pixel-centre offset, fill rule
// on ties, sub-pixel snapping, clipping that moves vertices), a stencil count that includes
// pixels outside a tile or misses the image-only ones, silhouettes loaded into the wrong tile.
// Random poses through the distorted ring rig, at full resolution and level 1; every other pose
// with vertices snapped to whole pixel centres, so that the fill rule decides many pixels.
TEST_F(GlEnergyTest, EqualsCpuOnRandomPoses) {
  const body::BodyModel model = body::BodyModel::generic({0.35});
  const std::vector<Camera> cams = testing::ring_cameras();
  std::mt19937 rng(5);
  for (int level : {0, 1}) {
    // The "image": the silhouettes of another pose, at full resolution.
    const std::vector<BitMask> images =
        testing::silhouettes_of(model, cams, testing::random_pose(model, rng, 0.1));
    auto gpu = GlEnergy::create(&model, cams, level);
    ASSERT_TRUE(gpu.ok()) << gpu.error().message;
    CpuEnergy cpu(&model, cams, level);
    ASSERT_TRUE((*gpu)->set_silhouettes(images).ok());
    ASSERT_TRUE(cpu.set_silhouettes(images).ok());
    std::size_t tie_pixels_checked = 0;
    for (int trial = 0; trial < 16; ++trial) {
      const int snap = trial % 2 == 1 ? kSubpixel : 1;
      (*gpu)->set_vertex_snap(snap);
      cpu.set_vertex_snap(snap);
      const body::Pose pose = testing::random_pose(model, rng, 0.25);
      const std::int64_t e_gpu = (*gpu)->evaluate(pose);
      ASSERT_TRUE((*gpu)->last_status().ok()) << (*gpu)->last_status().error().message;
      const std::int64_t e_cpu = cpu.evaluate(pose);
      std::vector<BitMask> a, b;
      ASSERT_TRUE((*gpu)->model_silhouettes(&a).ok());
      ASSERT_TRUE(cpu.model_silhouettes(&b).ok());
      for (std::size_t v = 0; v < a.size(); ++v) {
        ASSERT_EQ(xor_count(a[v], b[v]), 0u) << "level " << level << " trial " << trial
                                             << " view " << v;
        tie_pixels_checked += snap > 1 ? b[v].count() : 0;
      }
      EXPECT_EQ(e_gpu, e_cpu) << "level " << level << " trial " << trial;
      EXPECT_EQ((*gpu)->view_energies(), cpu.view_energies());
      EXPECT_GT(e_cpu, 0);
    }
    EXPECT_GT(tie_pixels_checked, 1000u);
  }
}

}  // namespace
}  // namespace fvv::track
