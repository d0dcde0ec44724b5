// The tracker's anatomical elbow limit (arm_twist_valid) and torso box (inside_torso) against
// poses that real limbs take: the built-in walk's ground-truth motion and the model's own rest,
// default and initialization poses.
#include <gtest/gtest.h>

#include <cmath>

#include "core/body_model.h"
#include "core/builtin_motion.h"
#include "processor/track/tracker.h"

namespace fvv::track {
namespace {

using body::BodyModel;
using body::Pose;

Pose with_swivel_turned(Pose pose, int limb) {
  pose[BodyModel::limb_param_offset(limb) + 3] += M_PI;
  return pose;
}

// Catches: a limit that rejects arms as they really are (the tracker would freeze such an arm:
// every candidate around it invalid), and a twist that cannot see an elbow bent backwards (the
// swivel turned by pi with the wrist in place, which the silhouettes of a nearly straight arm
// barely tell apart: 007_01's right elbow, 118-138 mm off for frames 55-59).
TEST(ArmTwistTest, TrueArmsPassAndBackwardElbowsFail) {
  const BodyModel model = BodyModel::generic();
  for (int limb : {body::limb::kLArm, body::limb::kRArm}) {
    double swing = 0;
    EXPECT_NEAR(arm_twist_deg(model, model.rest_pose(), limb, &swing), 0.0, 1e-6);
    EXPECT_TRUE(arm_twist_valid(model, model.rest_pose(), limb));
    EXPECT_TRUE(arm_twist_valid(model, model.initialization_pose(), limb));
  }
  body::BuiltinMotionOptions o;
  o.fps = 15;
  o.seconds = 4;
  const std::vector<Pose> walk = body::builtin_walk(model, o);
  ASSERT_GT(walk.size(), 50u);
  int flipped_tested = 0;
  for (std::size_t k = 0; k < walk.size(); ++k) {
    for (int limb : {body::limb::kLArm, body::limb::kRArm}) {
      double swing = 0;
      const double twist = arm_twist_deg(model, walk[k], limb, &swing);
      EXPECT_TRUE(arm_twist_valid(model, walk[k], limb))
          << "frame " << k << " limb " << limb << ": twist " << twist << ", swing " << swing;
      // Turned by pi about the shoulder-wrist axis, the arm's twist is about 180 degrees off.
      const Pose turned = with_swivel_turned(walk[k], limb);
      double turned_swing = 0;
      const double turned_twist = arm_twist_deg(model, turned, limb, &turned_swing);
      if (turned_swing < 45) {
        ++flipped_tested;
        EXPECT_FALSE(arm_twist_valid(model, turned, limb))
            << "frame " << k << " limb " << limb << ": twist " << turned_twist;
        EXPECT_GT(std::abs(std::remainder(turned_twist - twist, 360.0)), 150.0);
      }
    }
  }
  // The walk's arms hang: most flipped arms are within 45 degrees of hanging down and tested.
  EXPECT_GT(flipped_tested, static_cast<int>(walk.size()));
}

// Catches: a torso box that refuses limbs where real ones go (the full bounding box of the trunk
// takes arms folded against the chest and hands on the hips: the mocap clips' true wrists lie up
// to 60 mm inside it), one that does not see a wrist put through the chest, and a box left in
// the segment's rest place instead of following the trunk's pose.
TEST(TorsoBoxTest, TrueLimbsOutsideAndAWristThroughTheChestInside) {
  const BodyModel model = BodyModel::generic({0.35});
  body::BuiltinMotionOptions o;
  o.fps = 15;
  o.seconds = 4;
  std::vector<Pose> poses = body::builtin_walk(model, o);
  poses.push_back(model.rest_pose());
  poses.push_back(model.default_pose());
  poses.push_back(model.initialization_pose());
  const int limb_joints[] = {body::joint::kLElbow, body::joint::kLWrist, body::joint::kRElbow,
                             body::joint::kRWrist, body::joint::kLKnee,  body::joint::kLAnkle,
                             body::joint::kRKnee,  body::joint::kRAnkle};
  for (std::size_t k = 0; k < poses.size(); ++k) {
    body::SegmentTransforms t;
    model.segment_transforms(poses[k], &t);
    body::JointPositions j;
    model.joint_positions(t, &j);
    for (int joint : limb_joints) {
      EXPECT_FALSE(inside_torso(model, t, j[joint])) << "pose " << k << " joint " << joint;
    }
  }
  // A walk pose turned and moved, the chest turned on the hips. Each trunk segment's box centre
  // is inside (a box left out of the three is missed), and so are points 0.4 of its half width
  // to either side and 0.9 of the chest's half length up (a length halved too); 0.6 of the half
  // width is not
  // (the width halved), nor points beside the chest's elliptical cross-section but inside its
  // bounding box (a hand against the side of the chest, a forearm across it: the full bounding
  // box takes them), nor 6 cm in front of or behind the chest.
  ASSERT_GT(poses.size(), 13u);
  Pose pose = poses[10];
  pose[body::param::kRootTx] += 0.7;
  pose[body::param::kRootRz] += 1.2;
  pose[body::param::kUpperTrunk] += 0.3;
  body::SegmentTransforms t;
  model.segment_transforms(pose, &t);
  auto mesh_box = [&](int segment) {
    Eigen::Vector3f lo = model.segment_mesh(segment).vertices.front(), hi = lo;
    for (const Eigen::Vector3f& v : model.segment_mesh(segment).vertices) {
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
    return std::pair<Eigen::Vector3d, Eigen::Vector3d>{(0.5f * (lo + hi)).cast<double>(),
                                                      (0.5f * (hi - lo)).cast<double>()};
  };
  for (int segment : {body::seg::kPelvis, body::seg::kLowerTrunk, body::seg::kUpperTrunk}) {
    const auto [c, h] = mesh_box(segment);
    const body::RigidTransform& T = t[static_cast<std::size_t>(segment)];
    EXPECT_TRUE(inside_torso(model, t, T * c)) << "segment " << segment;
    for (double sx : {-0.4, 0.4}) {
      EXPECT_TRUE(inside_torso(model, t, T * (c + Eigen::Vector3d(sx * h.x(), 0, 0))))
          << "segment " << segment << " at " << sx << " of the half width";
    }
  }
  const body::RigidTransform& chest = t[body::seg::kUpperTrunk];
  const auto [centre, half] = mesh_box(body::seg::kUpperTrunk);
  EXPECT_TRUE(inside_torso(model, t, chest * (centre + Eigen::Vector3d(0, 0, 0.9 * half.z()))));
  for (double sx : {-0.6, 0.6}) {
    EXPECT_FALSE(inside_torso(model, t, chest * (centre + Eigen::Vector3d(sx * half.x(), 0, 0))))
        << sx << " of the half width";
  }
  const Eigen::Vector3d front = centre + Eigen::Vector3d(0, half.y() + 0.06, 0);
  const Eigen::Vector3d back = centre - Eigen::Vector3d(0, half.y() + 0.06, 0);
  EXPECT_FALSE(inside_torso(model, t, chest * front));
  EXPECT_FALSE(inside_torso(model, t, chest * back));
  for (double sx : {-0.8, 0.8}) {
    for (double sy : {-0.8, 0.8}) {
      const Eigen::Vector3d corner = centre + Eigen::Vector3d(sx * half.x(), sy * half.y(), 0);
      EXPECT_FALSE(inside_torso(model, t, chest * corner)) << sx << " " << sy;
    }
  }
  // The boxes are the pose's: the posed chest's centre is 0.7 m from the rest pose's boxes.
  body::SegmentTransforms rest;
  model.segment_transforms(model.rest_pose(), &rest);
  EXPECT_FALSE(inside_torso(model, rest, chest * centre));
  // A wrist put through the chest by the limb parameters.
  const auto p = model.limb_params_from_world(body::limb::kLArm, chest, chest * centre,
                                              chest * front);
  const int p0 = BodyModel::limb_param_offset(body::limb::kLArm);
  for (int c = 0; c < 3; ++c) pose[p0 + c] = p.tip[c];
  pose[p0 + 3] = p.swivel;
  model.segment_transforms(pose, &t);
  body::JointPositions j;
  model.joint_positions(t, &j);
  EXPECT_LT((j[body::joint::kLWrist] - chest * centre).norm(), 0.01);
  EXPECT_TRUE(inside_torso(model, t, j[body::joint::kLWrist]));
}

}  // namespace
}  // namespace fvv::track
