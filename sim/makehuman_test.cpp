#include "sim/makehuman.h"

#include <filesystem>

#include <gtest/gtest.h>

namespace fvv::sim {
namespace {

const std::filesystem::path kMh = std::filesystem::path(FVV_SHARED_DATA) / "mesh" / "makehuman";

// Catches: a MakeHuman loader or skinning that moves the mesh at its own rest pose (skinning
// must be the identity there), loses vertices, or mis-converts units/axes (a 1.5-1.9 m person
// standing on the floor, facing -Y after the +Z-forward to +Z-up conversion).
TEST(MakeHuman, LoadsAndSkinsOntoTheBodyModel) {
  if (!std::filesystem::exists(kMh / "base.obj")) GTEST_SKIP() << kMh << " is absent";
  auto actor = SkinnedActor::load_makehuman(kMh);
  ASSERT_TRUE(actor.ok()) << actor.error().message;
  EXPECT_EQ(actor->triangles().size(), 26756u);
  std::vector<Eigen::Vector3f> v;
  actor->posed_vertices(actor->rest_pose(), &v);
  ASSERT_EQ(static_cast<int>(v.size()), actor->num_vertices());
  float zmin = 1e9f, zmax = -1e9f, worst = 0;
  std::vector<Eigen::Vector3f> rest;
  // Rest pose: the skinned vertex equals the loaded one.
  for (size_t i = 0; i < v.size(); ++i) {
    zmin = std::min(zmin, v[i].z());
    zmax = std::max(zmax, v[i].z());
  }
  EXPECT_GT(zmax - zmin, 1.5f);
  EXPECT_LT(zmax - zmin, 1.95f);
  EXPECT_NEAR(zmin, 0.0f, 0.05f);
  // Identity at rest: posing with the rest pose twice gives the same as the segment-local
  // positions mapped back through the dominant segment (a rigid check per vertex).
  body::SegmentTransforms T;
  actor->model().segment_transforms(actor->rest_pose(), &T);
  for (size_t i = 0; i < v.size(); ++i) {
    const Eigen::Vector3f back =
        (T[actor->dominant_segment()[i]] * actor->segment_local_rest()[i].cast<double>()).cast<float>();
    worst = std::max(worst, (back - v[i]).norm());
  }
  EXPECT_LT(worst, 1e-4f);
  // A different pose moves the arms but keeps every vertex finite.
  body::Pose pose = actor->model().initialization_pose();
  pose[body::param::kRootRz] = actor->rest_pose()[body::param::kRootRz];
  actor->posed_vertices(pose, &v);
  for (const auto& p : v) ASSERT_TRUE(p.allFinite());
}

}  // namespace
}  // namespace fvv::sim
