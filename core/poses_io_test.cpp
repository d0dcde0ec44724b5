#include "core/poses_io.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

namespace fvv {
namespace {

namespace fs = std::filesystem;

// Catches: poses.jsonl written and read back differently (lost precision, joint order or names
// mixed up, energy null/number confusion), and malformed lines accepted silently.
TEST(PosesJsonl, RoundTripAndErrors) {
  const body::BodyModel model = body::BodyModel::generic({0.2});
  std::vector<PoseRecord> recs(3);
  for (int k = 0; k < 3; ++k) {
    recs[k].frame = 10 + k;
    recs[k].trigger = 1000 + k;
    recs[k].time_s = k / 15.0;
    recs[k].params = model.initialization_pose();
    recs[k].params[body::param::kRootTx] = 0.1 * k + 1.0 / 3.0;
    recs[k].compute_joints(model);
  }
  recs[1].energy = 1234.5;
  const fs::path p = fs::temp_directory_path() / "fvv_poses_test.jsonl";
  ASSERT_TRUE(write_poses_jsonl(recs, p).ok());
  auto back = read_poses_jsonl(p);
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->size(), 3u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ((*back)[k].frame, recs[k].frame);
    EXPECT_EQ((*back)[k].trigger, recs[k].trigger);
    EXPECT_EQ((*back)[k].params, recs[k].params);  // bit-exact
    for (int i = 0; i < body::kNumEvaluationJoints; ++i) EXPECT_EQ((*back)[k].joints[i], recs[k].joints[i]);
  }
  EXPECT_FALSE((*back)[0].energy.has_value());
  EXPECT_EQ((*back)[1].energy.value_or(0), 1234.5);
  // The l_wrist of the written joints is the model's l_wrist.
  body::JointPositions j;
  model.joint_positions(recs[2].params, &j);
  EXPECT_EQ(recs[2].joints[5], j[body::joint::kLWrist]);

  std::ofstream(p) << format_pose_record(recs[0]) << "\n{\"frame\": 1, \"params\": [1, 2]}\n";
  auto bad = read_poses_jsonl(p);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find(":2: key 'params'"), std::string::npos) << bad.error().message;
  std::ofstream(p) << "not json\n";
  EXPECT_EQ(read_poses_jsonl(p).error().code, ErrorCode::kParse);
  fs::remove(p);
}

// Catches: a poses file that is not one take in time order, or holds absurd values, accepted
// (the reviewer's cases: played backwards, frames repeated, a frame number truncated by the
// reader, a root 1e12 m away, a rotation of 1e30 rad; texture and render took them all).
TEST(PosesJsonl, RefusesFilesThatAreNotATakeInOrder) {
  const body::BodyModel model = body::BodyModel::generic({0.2});
  PoseRecord r;
  r.params = model.initialization_pose();
  r.compute_joints(model);
  const fs::path p = fs::temp_directory_path() / "fvv_poses_order_test.jsonl";
  auto line = [&](int frame, int param = -1, double value = 0) {
    PoseRecord q = r;
    q.frame = frame;
    if (param >= 0) q.params[param] = value;
    return format_pose_record(q) + "\n";
  };
  auto error_of = [&](const std::string& text) {
    std::ofstream(p) << text;
    auto got = read_poses_jsonl(p);
    return got.ok() ? std::string("accepted") : got.error().message;
  };
  std::ofstream(p) << line(0) << line(1) << line(5);
  ASSERT_TRUE(read_poses_jsonl(p).ok());  // gaps are fine (pulses a camera lacked)
  EXPECT_NE(error_of(line(1) + line(0)).find(":2: frame 0 after frame 1 (line 1)"), std::string::npos)
      << error_of(line(1) + line(0));
  EXPECT_NE(error_of(line(0) + line(1) + line(1)).find(":3: frame 1 after frame 1"), std::string::npos);
  EXPECT_NE(error_of(line(0) + line(1, body::param::kRootTx, 1e12)).find(":2: key 'params[0]'"),
            std::string::npos);
  EXPECT_NE(error_of(line(0, body::param::kRootRz, 1e30)).find("key 'params[5]'"), std::string::npos);
  EXPECT_EQ(error_of(line(0, body::param::kRootRz, 200.0)), "accepted");  // 32 turns, unwound
  std::string huge = line(0);
  huge.replace(huge.find("\"frame\":0"), 9, "\"frame\":1000000000000");
  EXPECT_NE(error_of(huge).find("key 'frame'"), std::string::npos) << error_of(huge);
  // Nor is such a file written (a file no later stage could read).
  std::vector<PoseRecord> backwards(2, r);
  backwards[0].frame = 3;
  backwards[1].frame = 2;
  std::ofstream(p) << "kept\n";
  const Status written = write_poses_jsonl(backwards, p);
  EXPECT_NE(written.error().message.find("record 1 (frame 2): after frame 3"), std::string::npos) << written.error().message;
  std::string kept;
  std::getline(std::ifstream(p), kept);
  EXPECT_EQ(kept, "kept");  // the old file is as it was
  std::string negative = line(0);
  negative.replace(negative.find("\"frame\":0"), 9, "\"frame\":-4");
  EXPECT_NE(error_of(negative).find("key 'frame'"), std::string::npos);
  fs::remove(p);
}

}  // namespace
}  // namespace fvv
