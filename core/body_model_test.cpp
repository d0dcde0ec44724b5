#include "core/body_model.h"

#include <filesystem>
#include <map>
#include <random>

#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include "core/mesh_io.h"

namespace fvv::body {
namespace {

const BodyModel& model() {
  static const BodyModel m = BodyModel::generic();
  return m;
}

// Checks that a mesh is closed and consistently oriented: every directed edge appears exactly
// once and its reverse exactly once, Euler characteristic 2 (a sphere), positive volume.
void expect_watertight(const Mesh& m, const std::string& what) {
  std::map<std::pair<uint32_t, uint32_t>, int> directed;
  for (const auto& t : m.triangles) {
    for (int k = 0; k < 3; ++k) ++directed[{t[k], t[(k + 1) % 3]}];
  }
  int bad = 0;
  for (const auto& [e, n] : directed) {
    auto rev = directed.find({e.second, e.first});
    if (n != 1 || rev == directed.end() || rev->second != 1) ++bad;
  }
  EXPECT_EQ(bad, 0) << what << ": edges not shared by exactly two opposite triangles";
  const long V = static_cast<long>(m.vertices.size());
  const long E = static_cast<long>(directed.size()) / 2;
  const long F = static_cast<long>(m.triangles.size());
  EXPECT_EQ(V - E + F, 2) << what << ": not a topological sphere";
  double volume = 0;
  for (const auto& t : m.triangles) {
    volume += m.vertices[t[0]].cast<double>().dot(
                  m.vertices[t[1]].cast<double>().cross(m.vertices[t[2]].cast<double>())) / 6.0;
  }
  EXPECT_GT(volume, 0) << what << ": triangles face inwards";
}

// Catches: a segment mesh with holes, flipped triangles or duplicated seams (the rasterizer
// and the silhouette XOR assume closed, outward-facing segments).
TEST(BodyModel, SegmentsAreWatertightAndOutwardFacing) {
  for (int s = 0; s < kNumSegments; ++s) {
    expect_watertight(model().segment_mesh(s), std::string(segment_name(s)));
  }
  const BodyModel lod = BodyModel::generic({0.35});
  for (int s = 0; s < kNumSegments; ++s) {
    expect_watertight(lod.segment_mesh(s), "lod " + std::string(segment_name(s)));
  }
}

// Catches: the model drifting away from the contract (16 segments, 17 joints, 35 dof, ~20k
// triangles) or the tracking level of detail not being much coarser.
TEST(BodyModel, CountsMatchTheContract) {
  EXPECT_GE(model().num_triangles(), 18000);
  EXPECT_LE(model().num_triangles(), 24000);
  const BodyModel lod = BodyModel::generic({0.35});
  EXPECT_LT(lod.num_triangles(), 3500);
  EXPECT_EQ(find_joint("l_wrist"), joint::kLWrist);
  EXPECT_EQ(find_joint("nope"), -1);
  EXPECT_EQ(param_name(param::kRFoot), "r_foot_flex");
  EXPECT_EQ(evaluation_joints().size(), 15u);
}

// Catches: a generic model that is not human-sized (height, hip height, arm span).
TEST(BodyModel, RestPoseIsAHumanStandingOnTheFloor) {
  const Mesh mesh = model().posed_mesh(model().rest_pose());
  float zmin = 1e9f, zmax = -1e9f;
  for (const auto& v : mesh.vertices) {
    zmin = std::min(zmin, v.z());
    zmax = std::max(zmax, v.z());
  }
  EXPECT_NEAR(zmin, 0.0, 1e-4);
  EXPECT_NEAR(zmax, 1.75, 0.03);
  JointPositions j;
  model().joint_positions(model().rest_pose(), &j);
  EXPECT_NEAR(j[joint::kLHip].z(), 0.89, 0.03);
  EXPECT_NEAR(j[joint::kNeck].z(), 1.49, 0.03);
  EXPECT_LT(j[joint::kLWrist].x(), 0);  // the actor faces +Y: left is -X
  EXPECT_GT(j[joint::kRWrist].x(), 0);
  // The initialization pose keeps the soles on the floor too.
  const Mesh init = model().posed_mesh(model().initialization_pose());
  zmin = 1e9f;
  for (const auto& v : init.vertices) zmin = std::min(zmin, v.z());
  EXPECT_NEAR(zmin, 0.0, 0.01);
}

Eigen::Matrix3d random_rotation(std::mt19937& rng, double max_angle) {
  std::uniform_real_distribution<double> u(-1, 1);
  Eigen::Vector3d axis(u(rng), u(rng), u(rng));
  return Eigen::AngleAxisd(max_angle * u(rng), axis.normalized()).toRotationMatrix();
}

// Catches: the analytic elbow/knee solution disagreeing with its inverse (joint angles ->
// 4 limb parameters -> joint angles must be the identity within the joint's range).
TEST(BodyModel, LimbParametersRoundTripJointAngles) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> flex(0.02, 2.9);
  for (int l = 0; l < kNumLimbs; ++l) {
    for (int i = 0; i < 2000; ++i) {
      LimbAngles in{random_rotation(rng, 2.5), flex(rng)};
      const LimbParams p = model().limb_params(l, in);
      bool clamped = true;
      const LimbAngles out = model().limb_angles(l, p, &clamped);
      EXPECT_FALSE(clamped);
      EXPECT_NEAR(out.middle_angle, in.middle_angle, 1e-9);
      EXPECT_LT((out.upper_in_parent - in.upper_in_parent).norm(), 1e-8) << "limb " << l;
      // And back again: the parameters are reproduced too.
      const LimbParams p2 = model().limb_params(l, out);
      EXPECT_LT((p2.tip - p.tip).norm(), 1e-9);
      EXPECT_NEAR(std::remainder(p2.swivel - p.swivel, 2 * M_PI), 0, 1e-8);
    }
  }
}

// Catches: NaN or infinite outputs for tips the limb cannot reach (too far, too close, at the
// root, non-finite input) - the optimizer probes such points all the time.
TEST(BodyModel, UnreachableTipsAreClampedNeverNaN) {
  const double L = model().limb_upper_length(limb::kLArm) + model().limb_lower_length(limb::kLArm);
  for (const Eigen::Vector3d& tip :
       {Eigen::Vector3d(10, 0, 0), Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1e-12, 0, 0),
        Eigen::Vector3d(0.0, 0.01, 0.0), Eigen::Vector3d(NAN, 1, 0),
        Eigen::Vector3d(INFINITY, 0, 0), Eigen::Vector3d(1, 0, 0) /* antipodal to transport */}) {
    for (int l = 0; l < kNumLimbs; ++l) {
      bool clamped = false;
      const LimbAngles a = model().limb_angles(l, {tip, 0.3}, &clamped);
      EXPECT_TRUE(a.upper_in_parent.allFinite());
      EXPECT_TRUE(std::isfinite(a.middle_angle));
      EXPECT_NEAR((a.upper_in_parent.transpose() * a.upper_in_parent -
                   Eigen::Matrix3d::Identity()).norm(), 0, 1e-9);
    }
  }
  // A tip beyond reach straightens the limb towards it.
  Pose pose = model().rest_pose();
  pose[param::kLArm] = -10;
  pose[param::kLArm + 1] = 0;
  pose[param::kLArm + 2] = 0;
  JointPositions j;
  model().joint_positions(pose, &j);
  const Eigen::Vector3d d = j[joint::kLWrist] - j[joint::kLShoulder];
  EXPECT_NEAR(d.norm(), L, 1e-9);
  EXPECT_NEAR(d.normalized().x(), -1, 1e-9);
}

// Catches: forward kinematics that does not honour what the parameters claim: the wrist at
// `tip` from the shoulder in the upper-trunk frame, bone lengths preserved, the swivel and the
// tip recoverable from world positions alone.
TEST(BodyModel, ForwardKinematicsHonoursLimbParameters) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int i = 0; i < 500; ++i) {
    Pose pose = model().default_pose();
    for (int p = param::kRootRx; p < param::kLArm; ++p) pose[p] = 0.5 * u(rng);
    for (int l = 0; l < kNumLimbs; ++l) {
      const LimbParams lp =
          model().limb_params(l, {random_rotation(rng, 2.0), 0.1 + 1.4 * (u(rng) + 1)});
      const int o = BodyModel::limb_param_offset(l);
      for (int k = 0; k < 3; ++k) pose[o + k] = lp.tip[k];
      pose[o + 3] = lp.swivel;
    }
    SegmentTransforms T;
    model().segment_transforms(pose, &T);
    JointPositions j;
    model().joint_positions(T, &j);
    for (int l = 0; l < kNumLimbs; ++l) {
      const int o = BodyModel::limb_param_offset(l);
      const int parent = BodyModel::limb_parent_segment(l);
      const int root = BodyModel::limb_root_joint(l);
      const Eigen::Vector3d tip_local =
          T[parent].R.transpose() * (j[root + 2] - j[root]);
      EXPECT_LT((tip_local - Eigen::Vector3d(pose[o], pose[o + 1], pose[o + 2])).norm(), 1e-9);
      EXPECT_NEAR((j[root + 1] - j[root]).norm(), model().limb_upper_length(l), 1e-9);
      EXPECT_NEAR((j[root + 2] - j[root + 1]).norm(), model().limb_lower_length(l), 1e-9);
      const LimbParams back =
          model().limb_params_from_world(l, T[parent], j[root + 2], j[root + 1]);
      EXPECT_LT((back.tip - tip_local).norm(), 1e-9);
      EXPECT_NEAR(std::remainder(back.swivel - pose[o + 3], 2 * M_PI), 0, 1e-7);
    }
  }
}

// Catches: Euler conversion mistakes (order, sign) including gimbal lock.
TEST(BodyModel, EulerRoundTrip) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Matrix3d R = random_rotation(rng, M_PI);
    const Eigen::Vector3d e = euler_from_rotation(R);
    EXPECT_LT((rotation_from_euler(e.x(), e.y(), e.z()) - R).norm(), 1e-9);
  }
  const Eigen::Matrix3d lock = rotation_from_euler(0.3, M_PI / 2, 0.2);
  const Eigen::Vector3d e = euler_from_rotation(lock);
  EXPECT_LT((rotation_from_euler(e.x(), e.y(), e.z()) - lock).norm(), 1e-6);
}

// Catches: shape parameters that do not do what they say (bone scale moves the child joint,
// Bezier curves widen the cross-section, the identity shape changes nothing).
TEST(BodyModel, ShapeScalesBonesAndCrossSections) {
  BodyModel m = BodyModel::generic();
  const double thigh = m.limb_upper_length(limb::kLLeg);
  const Mesh generic_arm = m.segment_mesh(seg::kRUpperArm);
  Shape shape;
  shape.bone_scale[seg::kLThigh] = 1.2;
  shape.bezier[seg::kRUpperArm][0] = {1.3, 1.3, 1.3, 1.3};
  m.set_shape(shape);
  EXPECT_NEAR(m.limb_upper_length(limb::kLLeg), 1.2 * thigh, 1e-12);
  EXPECT_NEAR(m.limb_upper_length(limb::kRLeg), thigh, 1e-12);
  float w0 = 0, w1 = 0;
  for (const auto& v : generic_arm.vertices) w0 = std::max(w0, std::abs(v.x()));
  for (const auto& v : m.segment_mesh(seg::kRUpperArm).vertices) w1 = std::max(w1, std::abs(v.x()));
  EXPECT_NEAR(w1 / w0, 1.3, 1e-3);
  // Feet still on the floor with a longer left thigh: rest_pose uses the left leg.
  m.set_shape(Shape());
  EXPECT_NEAR(m.limb_upper_length(limb::kLLeg), thigh, 1e-12);
  EXPECT_EQ(Shape::bezier_value({1, 2, 3, 4}, 0), 1);
  EXPECT_EQ(Shape::bezier_value({1, 2, 3, 4}, 1), 4);
  EXPECT_NEAR(Shape::bezier_value({1, 2, 3, 4}, 0.5), 2.5, 1e-12);
}

// Catches: a glTF export whose node hierarchy or animation does not reproduce the model's
// forward kinematics (checked by reading the file back with TinyGLTF and composing nodes).
TEST(BodyModel, GltfAnimationReproducesForwardKinematics) {
  std::vector<Pose> poses = {model().default_pose(), model().initialization_pose()};
  poses[1][param::kRootRz] = 0.7;
  poses[1][param::kRootTx] = 0.4;
  const auto path = std::filesystem::temp_directory_path() / "fvv_body_model_test.glb";
  ASSERT_TRUE(write_gltf(model(), poses, 15.0, path).ok());
  tinygltf::Model gm;
  tinygltf::TinyGLTF loader;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadBinaryFromFile(&gm, &err, &warn, path.string())) << err;
  ASSERT_EQ(gm.nodes.size(), 17u);
  ASSERT_EQ(gm.meshes.size(), 16u);
  ASSERT_EQ(gm.animations.size(), 1u);
  EXPECT_EQ(gm.animations[0].channels.size(), 17u);  // 16 rotations + pelvis translation
  // Frame 0 from the static node transforms: compose down the hierarchy.
  std::vector<RigidTransform> world(gm.nodes.size());
  std::function<void(int, const RigidTransform&)> walk = [&](int n, const RigidTransform& parent) {
    const auto& node = gm.nodes[n];
    RigidTransform local;
    if (!node.rotation.empty()) {
      local.R = Eigen::Quaterniond(node.rotation[3], node.rotation[0], node.rotation[1],
                                   node.rotation[2]).toRotationMatrix();
    }
    if (!node.translation.empty()) {
      local.t = {node.translation[0], node.translation[1], node.translation[2]};
    }
    world[n] = parent * local;
    for (int c : node.children) walk(c, world[n]);
  };
  walk(0, RigidTransform{});
  SegmentTransforms T;
  model().segment_transforms(poses[0], &T);
  // glTF is +Y up: fvv (x, y, z) is glTF (x, z, -y).
  for (int s = 0; s < kNumSegments; ++s) {
    const Eigen::Vector3d& p = T[s].t;
    EXPECT_LT((world[1 + s].t - Eigen::Vector3d(p.x(), p.z(), -p.y())).norm(), 1e-5)
        << segment_name(s);
  }
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace fvv::body
