// The CPU silhouette XOR energy against independent oracles: gl::testing::rasterize_reference
// (a per-pixel edge-function rasterizer with the top-left rule, written for the GL tests) for the
// two CPU rasterizers, and the naive full redraw for the incremental energy.
#include <gtest/gtest.h>

#include <random>

#include "core/gl/gl_test_util.h"
#include "processor/track/energy.h"
#include "processor/track/raster.h"
#include "processor/track/track_test_util.h"

namespace fvv::track {
namespace {

using gl::testing::ByteMask;
using gl::testing::rasterize_reference;

BitMask to_bits(const ByteMask& m) {
  BitMask b(m.width, m.height);
  for (int y = 0; y < m.height; ++y) {
    for (int x = 0; x < m.width; ++x) b.set(x, y, m.at(x, y) != 0);
  }
  return b;
}

std::vector<std::optional<Eigen::Vector2d>> as_pixels(std::span<const Fixed2> v) {
  std::vector<std::optional<Eigen::Vector2d>> out;
  for (const Fixed2& p : v) {
    if (p.valid()) {
      out.emplace_back(Eigen::Vector2d(p.x / double(kSubpixel), p.y / double(kSubpixel)));
    } else {
      out.emplace_back(std::nullopt);
    }
  }
  return out;
}

// Catches: a wrong tie rule (pixel centres exactly on an edge or vertex), an off-by-one in the
// first or last row, quotient/remainder drift in the exact edge walk, spans that set padding
// bits. Vertices on a coarse grid (whole and half pixels, partly outside the mask) make ties
// the common case.
TEST(RasterTest, TriangleEqualsPerPixelReference) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> coord(-6 * 2, 70 * 2);  // half-pixel grid, beyond the edges
  const int w = 64, h = 48;
  for (int trial = 0; trial < 3000; ++trial) {
    std::array<Fixed2, 3> v;
    for (Fixed2& p : v) p = {coord(rng) * kSubpixel / 2, coord(rng) * kSubpixel / 2};
    if (trial % 3 == 0) v[1].y = v[0].y;  // flat top or bottom edges
    BitMask mask(w, h);
    PixelBox box{};
    if (front_facing(v[0], v[1], v[2])) rasterize_triangle(v[0], v[1], v[2], &mask, &box);
    const std::vector<Triangle> tri{{0, 1, 2}};
    const BitMask ref = to_bits(rasterize_reference(as_pixels(v), tri, w, h));
    ASSERT_TRUE(mask == ref) << "trial " << trial;
    if (ref.count() > 0) {
      const PixelBox tight = *ref.bounding_box();
      EXPECT_EQ(box, tight) << "trial " << trial;
    }
  }
}

// Catches: a silhouette-edge fill that differs from drawing every front face: wrong edge
// adjacency or orientation, interior edges that do not cancel, winding accumulated with the
// wrong sign, crossings at equal x sorted badly. Body segments at random poses through a
// distorted camera, vertices snapped to whole pixel centres so that ties are everywhere.
TEST(RasterTest, SilhouetteEdgesEqualAllFrontFaces) {
  const body::BodyModel model = body::BodyModel::generic({0.35});
  const std::vector<Camera> cams = testing::ring_cameras(2);
  std::mt19937 rng(3);
  std::vector<Eigen::Vector2f> px;
  std::vector<float> depth;
  for (int trial = 0; trial < 40; ++trial) {
    const body::Pose pose = testing::random_pose(model, rng, 0.3);
    body::SegmentTransforms tf;
    model.segment_transforms(pose, &tf);
    const int snap = trial % 2 == 0 ? kSubpixel : 1;
    const int level = trial % 3 == 2 ? 1 : 0;
    for (int s = 0; s < body::kNumSegments; ++s) {
      const body::Mesh& mesh = model.segment_mesh(s);
      std::vector<Eigen::Vector3f> world;
      for (const auto& p : mesh.vertices) {
        world.push_back(tf[s].R.cast<float>() * p + tf[s].t.cast<float>());
      }
      std::vector<Fixed2> fixed(world.size());
      project_fixed(cams[trial % 2], level, world, &px, &depth, fixed);
      for (Fixed2& f : fixed) f = {f.x / snap * snap, f.y / snap * snap};
      const int w = level_size(320, level), h = level_size(240, level);
      SilhouetteRasterizer r(mesh.triangles, static_cast<int>(mesh.vertices.size()));
      BitMask mask(w, h);
      PixelBox box{};
      r.rasterize(fixed, &mask, &box);
      const BitMask ref = to_bits(rasterize_reference(as_pixels(fixed), mesh.triangles, w, h));
      ASSERT_TRUE(mask == ref) << "trial " << trial << " segment " << s << ": "
                               << xor_count(mask, ref) << " pixels differ";
      if (ref.count() > 0) {
        EXPECT_EQ(box, *ref.bounding_box());
      }
    }
  }
}


// Catches: stale state in the incremental energy (a plane not cleared over its old box, a union
// not rebuilt where a segment left, a bounding box that misses a row, a per-view count that
// drifts) after 300 random steps of one limb, the trunk or the whole body, against a full
// redraw at every step, at full resolution and on the pyramid's level 1.
TEST(CpuEnergyTest, IncrementalEqualsFullRedrawAfterRandomSteps) {
  const body::BodyModel model = body::BodyModel::generic({0.35});
  const std::vector<Camera> cams = testing::ring_cameras();
  std::mt19937 rng(11);
  const std::vector<BitMask> images =
      testing::silhouettes_of(model, cams, testing::random_pose(model, rng, 0.1));
  for (int level : {0, 1}) {
    CpuEnergy fast(&model, cams, level);
    NaiveEnergy naive(&model, cams, level);
    ASSERT_TRUE(fast.set_silhouettes(images).ok());
    ASSERT_TRUE(naive.set_silhouettes(images).ok());
    body::Pose pose = model.initialization_pose();
    std::uniform_real_distribution<double> u(-0.08, 0.08);
    std::uniform_int_distribution<int> pick(0, 8);
    std::int64_t min_energy = INT64_MAX, max_energy = 0;
    for (int step = 0; step < 300; ++step) {
      const int what = pick(rng);
      if (what < 4) {  // one limb's 4 parameters
        for (int k = 0; k < 4; ++k) pose[body::BodyModel::limb_param_offset(what) + k] += u(rng);
      } else if (what < 6) {
        pose[body::param::kLowerTrunk + 3 * (what - 4) + 1] += u(rng);
      } else if (what == 6) {
        pose[body::param::kRootTx] += u(rng);
        pose[body::param::kRootRz] += u(rng);
      } else {
        pose[body::param::kLHand + pick(rng) % 4] += 3 * u(rng);
      }
      const std::int64_t e = fast.evaluate(pose);
      ASSERT_EQ(e, naive.evaluate(pose)) << "level " << level << " step " << step;
      ASSERT_EQ(fast.view_energies(), naive.view_energies());
      min_energy = std::min(min_energy, e);
      max_energy = std::max(max_energy, e);
    }
    std::vector<BitMask> a, b;
    ASSERT_TRUE(fast.model_silhouettes(&a).ok());
    ASSERT_TRUE(naive.model_silhouettes(&b).ok());
    for (std::size_t v = 0; v < a.size(); ++v) EXPECT_TRUE(a[v] == b[v]) << "view " << v;
    EXPECT_LT(min_energy, max_energy);  // the steps really changed the silhouettes
  }
}

// Catches: an energy that is not a distance: the pose that made the silhouettes scores 0, and a
// 5 cm shift of the body scores more than a 1 cm one.
TEST(CpuEnergyTest, TruePoseScoresZeroAndErrorsGrow) {
  const body::BodyModel model = body::BodyModel::generic({0.35});
  const std::vector<Camera> cams = testing::ring_cameras();
  const body::Pose truth = model.initialization_pose();
  CpuEnergy e(&model, cams, 0);
  ASSERT_TRUE(e.set_silhouettes(testing::silhouettes_of(model, cams, truth)).ok());
  EXPECT_EQ(e.evaluate(truth), 0);
  body::Pose near = truth, far = truth;
  near[body::param::kRootTx] += 0.01;
  far[body::param::kRootTx] += 0.05;
  const std::int64_t e_near = e.evaluate(near), e_far = e.evaluate(far);
  EXPECT_GT(e_near, 0);
  EXPECT_GT(e_far, 2 * e_near);
}

// Catches: silhouettes of the wrong size or count accepted (they would be read out of bounds).
TEST(CpuEnergyTest, WrongSilhouettesAreAClearError) {
  const body::BodyModel model = body::BodyModel::generic({0.35});
  const std::vector<Camera> cams = testing::ring_cameras(2);
  CpuEnergy e(&model, cams, 0);
  std::vector<BitMask> one{BitMask(320, 240)};
  EXPECT_FALSE(e.set_silhouettes(one).ok());
  std::vector<BitMask> small{BitMask(320, 240), BitMask(160, 120)};
  const Status s = e.set_silhouettes(small);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("cam1"), std::string::npos) << s.error().message;
}

}  // namespace
}  // namespace fvv::track
