#include "core/retarget.h"

#include <cstdio>
#include <filesystem>

#include <gtest/gtest.h>

#include "core/builtin_motion.h"

namespace fvv::body {
namespace {

namespace fs = std::filesystem;
using motion::BvhMotion;

const fs::path kMocap = fs::path(FVV_SHARED_DATA) / "mocap";

double joint_error(const RetargetResult& r, const std::string& joint) {
  for (const auto& e : r.errors) {
    if (e.joint == joint) return e.mean_m;
  }
  ADD_FAILURE() << "no error reported for " << joint;
  return 1e9;
}

JointMap model_skeleton_map() {
  JointMap map;
  map.name = "fvv model";
  map.joints = {"l_thigh",     "l_shank",   "l_foot",  "l_foot_End",  "r_thigh",     "r_shank",
                "r_foot",      "r_foot_End", "l_upper_arm", "l_forearm", "l_hand", "l_hand_End",
                "r_upper_arm", "r_forearm", "r_hand",  "r_hand_End",  "head",        "skull"};
  return map;
}

// Catches: a BVH writer or model-to-BVH conversion that loses or distorts joint positions
// (Blender would import a different motion than the one tracked). Ground truth: the model's FK.
TEST(ModelBvh, WrittenMotionReadsBackToTheSameJointPositions) {
  const BodyModel model = BodyModel::generic();
  const auto poses = builtin_walk(model, {15, 2, 1});
  auto bvh = model_motion_to_bvh(model, poses, 15);
  ASSERT_TRUE(bvh.ok()) << bvh.error().message;
  for (const auto up : {motion::UpAxis::kY, motion::UpAxis::kZ}) {
    motion::BvhWriteOptions wo;
    wo.up = up;
    wo.metres_per_unit = up == motion::UpAxis::kY ? 0.01 : 1.0;
    const std::string text = motion::format_bvh(*bvh, wo);
    motion::BvhReadOptions ro;
    ro.up = up;
    ro.metres_per_unit = wo.metres_per_unit;
    auto back = motion::parse_bvh(text, "model.bvh", ro);
    ASSERT_TRUE(back.ok()) << back.error().message;
    ASSERT_EQ(back->frame_count(), static_cast<int>(poses.size()));
    std::vector<Eigen::Vector3d> p;
    double worst = 0;
    for (size_t f = 0; f < poses.size(); ++f) {
      back->joint_positions(static_cast<int>(f), &p);
      JointPositions j;
      model.joint_positions(poses[f], &j);
      for (int s = 0; s < kNumSegments; ++s) {
        const int bj = back->find_joint(segment_name(s));
        ASSERT_GE(bj, 0);
        worst = std::max(worst, (p[bj] - j[s < 4 ? s : s + 1]).norm());
      }
      worst = std::max(worst, (p[back->find_joint("skull")] - j[joint::kHead]).norm());
    }
    EXPECT_LT(worst, 1e-4) << "up " << motion::to_string(up);
  }
}

// Catches: retargeting that does not reproduce a motion it could represent exactly. The source
// is the generic model's own skeleton (written as BVH), so bone fitting must find scale 1 and the
// limbs must land on their joints.
TEST(Retarget, ReproducesTheModelsOwnMotion) {
  BodyModel source = BodyModel::generic();
  const auto poses = builtin_walk(source, {15, 3, 1});
  auto bvh = model_motion_to_bvh(source, poses, 15);
  ASSERT_TRUE(bvh.ok()) << bvh.error().message;
  BodyModel target = BodyModel::generic();
  RetargetOptions options;
  options.map = model_skeleton_map();
  auto r = retarget(*bvh, &target, options);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(r->poses.size(), poses.size());
  for (int s = 0; s < kNumSegments; ++s) EXPECT_NEAR(r->shape.bone_scale[s], 1.0, 0.02) << s;
  for (const char* j : {"l_wrist", "r_wrist", "l_ankle", "r_ankle", "l_knee", "r_knee", "l_hip"}) {
    EXPECT_LT(joint_error(*r, j), 1e-3) << j;
  }
  for (const char* j : {"l_elbow", "r_elbow", "l_shoulder", "r_shoulder", "neck", "head"}) {
    EXPECT_LT(joint_error(*r, j), 0.015) << j;
  }
}

// Catches: the name-matching fallback missing common exporter conventions (Mixamo, Blender
// rigify-like ".L" suffixes), so that files from other tools would need a new table.
TEST(Retarget, NameMatchingFindsCommonConventions) {
  auto make = [](const std::vector<std::pair<std::string, int>>& names) {
    std::vector<motion::BvhJoint> joints;
    for (const auto& [name, parent] : names) {
      motion::BvhJoint j;
      j.name = name;
      j.parent = parent;
      j.offset = Eigen::Vector3d(0, parent < 0 ? 0 : 0.1, 0);
      j.channels = {motion::ChannelType::kZrotation, motion::ChannelType::kXrotation,
                    motion::ChannelType::kYrotation};
      joints.push_back(j);
    }
    auto m = BvhMotion::create(joints, 0, 1.0 / 30, {}, {});
    EXPECT_TRUE(m.ok()) << m.error().message;
    return *m;
  };
  const BvhMotion mixamo = make({{"mixamorig:Hips", -1},          {"mixamorig:LeftUpLeg", 0},
                                 {"mixamorig:LeftLeg", 1},        {"mixamorig:LeftFoot", 2},
                                 {"mixamorig:RightUpLeg", 0},     {"mixamorig:RightLeg", 4},
                                 {"mixamorig:RightFoot", 5},      {"mixamorig:Spine", 0},
                                 {"mixamorig:Neck", 7},           {"mixamorig:Head", 8},
                                 {"mixamorig:LeftShoulder", 7},   {"mixamorig:LeftArm", 10},
                                 {"mixamorig:LeftForeArm", 11},   {"mixamorig:LeftHand", 12},
                                 {"mixamorig:RightShoulder", 7},  {"mixamorig:RightArm", 14},
                                 {"mixamorig:RightForeArm", 15},  {"mixamorig:RightHand", 16}});
  auto map = find_joint_map(mixamo);
  ASSERT_TRUE(map.ok()) << map.error().message;
  EXPECT_EQ(map->name, "name-matched");
  EXPECT_EQ(map->joints[JointMap::kLShoulder], "mixamorig:LeftArm");  // not the clavicle
  EXPECT_EQ(map->joints[JointMap::kRKnee], "mixamorig:RightLeg");
  EXPECT_EQ(map->joints[JointMap::kNeck], "mixamorig:Neck");

  const BvhMotion blender = make({{"pelvis", -1},     {"thigh.L", 0},    {"shin.L", 1},
                                  {"foot.L", 2},      {"thigh.R", 0},    {"shin.R", 4},
                                  {"foot.R", 5},      {"spine", 0},      {"neck", 7},
                                  {"head", 8},        {"upper_arm.L", 7}, {"forearm.L", 10},
                                  {"hand.L", 11},     {"upper_arm.R", 7}, {"forearm.R", 13},
                                  {"hand.R", 14}});
  map = find_joint_map(blender);
  ASSERT_TRUE(map.ok()) << map.error().message;
  EXPECT_EQ(map->joints[JointMap::kLElbow], "forearm.L");
  EXPECT_EQ(map->joints[JointMap::kRHip], "thigh.R");

  // A skeleton without arms is reported with the missing landmarks named.
  const BvhMotion legs = make({{"Hips", -1}, {"LeftUpLeg", 0}, {"LeftLeg", 1}, {"LeftFoot", 2}});
  map = find_joint_map(legs);
  ASSERT_FALSE(map.ok());
  EXPECT_NE(map.error().message.find("r_hip"), std::string::npos) << map.error().message;
  EXPECT_NE(map.error().message.find("l_wrist"), std::string::npos);
}

// Catches: retargeting of real motion capture drifting from the source: after bone lengths are
// fitted, wrists, ankles, knees must land on the BVH joints and elbows and the head within a few
// centimetres (the model has no clavicles, so shoulders may differ by a few cm). Prints the
// per-clip numbers recorded in docs/body_model.md.
TEST(Retarget, RealMocapClipsFollowTheSource) {
  if (!fs::exists(kMocap)) GTEST_SKIP() << kMocap << " is absent";
  int clips = 0;
  for (const auto& entry : fs::recursive_directory_iterator(kMocap)) {
    if (entry.path().extension() != ".bvh") continue;
    ++clips;
    auto bvh = motion::read_bvh(entry.path());
    ASSERT_TRUE(bvh.ok()) << bvh.error().message;
    BodyModel model = BodyModel::generic();
    RetargetOptions options;
    options.fps = 15;
    auto r = retarget(*bvh, &model, options);
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_NE(r->map.name, "name-matched") << entry.path() << " should use a built-in table";
    std::printf("retarget %-12s map %-8s samples %4zu  mean %5.1f mm  wrists %4.1f/%4.1f "
                "elbows %4.1f/%4.1f knees %4.1f/%4.1f ankles %4.1f/%4.1f head %4.1f\n",
                entry.path().filename().c_str(), r->map.name.c_str(), r->poses.size(),
                1000 * r->mean_error_m, 1000 * joint_error(*r, "l_wrist"),
                1000 * joint_error(*r, "r_wrist"), 1000 * joint_error(*r, "l_elbow"),
                1000 * joint_error(*r, "r_elbow"), 1000 * joint_error(*r, "l_knee"),
                1000 * joint_error(*r, "r_knee"), 1000 * joint_error(*r, "l_ankle"),
                1000 * joint_error(*r, "r_ankle"), 1000 * joint_error(*r, "head"));
    for (const char* j : {"l_wrist", "r_wrist", "l_ankle", "r_ankle", "l_knee", "r_knee"}) {
      EXPECT_LT(joint_error(*r, j), 0.015) << entry.path() << " " << j;
    }
    for (const char* j : {"l_elbow", "r_elbow", "head"}) {
      EXPECT_LT(joint_error(*r, j), 0.05) << entry.path() << " " << j;
    }
    EXPECT_LT(r->mean_error_m, 0.03) << entry.path();
  }
  EXPECT_EQ(clips, 4);
}

}  // namespace
}  // namespace fvv::body
