// Tests of the BVH reader/writer against ground truth: hand-derived joint positions of the
// synthetic stick figure in tests/data/bvh (written by make_fixtures.py in five encodings that
// must agree), hand-multiplied rotation matrices for every channel order, line-numbered errors,
// and write/read round trips on the fixtures and the real CMU files in ../shared/data/mocap.
#include "core/bvh.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace fvv::motion {
namespace {

namespace fs = std::filesystem;

fs::path fixture(const std::string& name) {
  return fs::path(FVV_SOURCE_DIR) / "tests" / "data" / "bvh" / name;
}

fs::path mocap_dir() { return fs::path(FVV_SHARED_DATA) / "mocap"; }

// Real data is read in place; without it a test exits with CTest's skip code and says why.
void require_mocap() {
  if (!fs::is_directory(mocap_dir())) {
    std::fprintf(stderr, "SKIP: %s is absent (public mocap data, see ARCHITECTURE.md)\n",
                 mocap_dir().c_str());
    std::exit(77);
  }
}

std::vector<fs::path> real_files() {
  std::vector<fs::path> files;
  for (const auto& e : fs::recursive_directory_iterator(mocap_dir())) {
    if (e.path().extension() == ".bvh") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}

BvhMotion read_ok(const fs::path& p, const BvhReadOptions& o = {}) {
  auto r = read_bvh(p, o);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  if (!r.ok()) std::abort();
  return std::move(r).value();
}

BvhMotion parse_ok(const std::string& text, const BvhReadOptions& o = {}) {
  auto r = parse_bvh(text, "t.bvh", o);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  if (!r.ok()) std::abort();
  return std::move(r).value();
}

// Options that read a file's numbers as metres in fvv's frame (world = file): for tests of the
// kinematics on skeletons that are not human-sized.
BvhReadOptions raw(RootPositionMode mode = RootPositionMode::kAdd) {
  BvhReadOptions o;
  o.metres_per_unit = 1.0;
  o.up = UpAxis::kZ;
  o.root_position = mode;
  return o;
}

std::map<std::string, Eigen::Vector3d> positions_by_name(const BvhMotion& m, int frame) {
  std::vector<Eigen::Vector3d> p;
  m.joint_positions(frame, &p);
  std::map<std::string, Eigen::Vector3d> out;
  for (size_t i = 0; i < p.size(); ++i) out[m.joints()[i].name] = p[i];
  return out;
}

// Largest distance between same-named joints over all frames (both must have the same joints).
// Under AddressSanitizer (the unoptimized sanitizer build, where forward kinematics through
// Eigen costs a hundred times its release time) the frames are compared one in
// kSanitizerFrameStride: the files are still read and written whole under the sanitizer, and
// the release build compares every frame.
#ifdef __SANITIZE_ADDRESS__
constexpr int kSanitizerFrameStride = 8;
#else
constexpr int kSanitizerFrameStride = 1;
#endif

double max_position_difference(const BvhMotion& a, const BvhMotion& b) {
  EXPECT_EQ(a.frame_count(), b.frame_count());
  EXPECT_EQ(a.joint_count(), b.joint_count());
  // b's joint for each of a's, found once (by name; an end site, written as plain "End Site",
  // by its parent's name).
  std::vector<int> match(a.joints().size(), -1);
  for (size_t i = 0; i < a.joints().size(); ++i) {
    if (a.joints()[i].end_site) {
      const std::string parent = a.joints()[static_cast<size_t>(a.joints()[i].parent)].name;
      const int bp = b.find_joint(parent);
      for (int k = 0; k < b.joint_count(); ++k) {
        if (b.joints()[static_cast<size_t>(k)].end_site &&
            b.joints()[static_cast<size_t>(k)].parent == bp) {
          match[i] = k;
        }
      }
      EXPECT_GE(match[i], 0) << "end site of " << parent;
    } else {
      match[i] = b.find_joint(a.joints()[i].name);
      EXPECT_GE(match[i], 0) << a.joints()[i].name;
    }
  }
  double worst = 0.0;
  std::vector<Eigen::Vector3d> pa, pb;
  const auto compare = [&](int f) {
    a.joint_positions(f, &pa);
    b.joint_positions(f, &pb);
    for (size_t i = 0; i < pa.size(); ++i) {
      if (match[i] >= 0) worst = std::max(worst, (pa[i] - pb[static_cast<size_t>(match[i])]).norm());
    }
  };
  const int frames = std::min(a.frame_count(), b.frame_count());
  for (int f = 0; f < frames; f += kSanitizerFrameStride) compare(f);
  if (frames > 0 && (frames - 1) % kSanitizerFrameStride != 0) compare(frames - 1);  // the last
  return worst;
}

// Hand-written rotations (not Eigen's AngleAxis), degrees, right-handed.
Eigen::Matrix3d rot(char axis, double deg) {
  const double a = deg * M_PI / 180.0, c = std::cos(a), s = std::sin(a);
  Eigen::Matrix3d r;
  if (axis == 'X') r << 1, 0, 0, 0, c, -s, 0, s, c;
  if (axis == 'Y') r << c, 0, s, 0, 1, 0, -s, 0, c;
  if (axis == 'Z') r << c, -s, 0, s, c, 0, 0, 0, 1;
  return r;
}

// ---------------------------------------------------------------------------------------------
// The stick figure (tests/data/bvh/make_fixtures.py) in five encodings.

struct FixtureCase {
  const char* file;
  double metres_per_unit;
  UpAxis up;
  RootPositionMode mode;
};

// gtest (and so ctest's test names) prints the parameter with this.
void PrintTo(const FixtureCase& c, std::ostream* os) { *os << c.file; }

class StickFixture : public ::testing::TestWithParam<FixtureCase> {};

// Hand-derived world positions (metres, +Z up) of the stick figure; the file is cm Y-up, so a
// file point (x, y, z) cm is (x, -z, y) / 100 m. Frame 0: rest pose, toes on the floor. Frame 1:
// root moved (10, 2, -5) cm and turned +90 degrees about vertical (Ry(90): (x,y,z) -> (z,y,-x)).
// Frame 2: left hip flexed by Xrotation -90 ((x,y,z) -> (x,z,-y)), left forearm Yrotation 90.
const std::vector<std::tuple<int, const char*, Eigen::Vector3d>>& stick_truth() {
  static const std::vector<std::tuple<int, const char*, Eigen::Vector3d>> truth = {
      {0, "Hips", {0, 0, 0.95}},
      {0, "LeftToe_End", {0.10, -0.17, 0.0}},
      {0, "Head_End", {0, 0, 1.75}},
      {0, "LeftHand_End", {0.79, 0, 1.47}},
      {0, "RightHand_End", {-0.79, 0, 1.47}},
      {1, "Hips", {0.10, 0.05, 0.97}},
      {1, "LeftToe_End", {0.27, 0.15, 0.02}},
      {1, "Head_End", {0.10, 0.05, 1.77}},
      {1, "LeftHand_End", {0.10, 0.84, 1.49}},
      {2, "LeftFoot", {0.10, -0.84, 0.90}},
      {2, "LeftToe", {0.10, -0.90, 1.02}},
      {2, "LeftToe_End", {0.10, -0.90, 1.07}},
      {2, "LeftHand_End", {0.46, 0.33, 1.47}},
      {2, "RightToe_End", {-0.10, -0.17, 0.0}},
  };
  return truth;
}

// Catches: a wrong detected unit (cm/mm/in), up axis (Y/Z) or add-vs-replace choice; position
// channels mapped to the wrong axis; rotations composed in the wrong order or about the wrong
// axis; CRLF or unindented lines mis-read; 6-channel joints doubling their bones.
TEST_P(StickFixture, DetectsConventionAndMatchesHandDerivedPositions) {
  const FixtureCase& c = GetParam();
  const BvhMotion m = read_ok(fixture(c.file));
  EXPECT_NEAR(m.metres_per_unit(), c.metres_per_unit, 1e-12) << m.notes()[0];
  EXPECT_EQ(m.up(), c.up) << m.notes()[1];
  EXPECT_EQ(m.root_position(), c.mode) << m.notes()[2];
  EXPECT_EQ(m.joint_count(), 24);
  EXPECT_EQ(m.frame_count(), 4);
  EXPECT_NEAR(m.fps(), 30.0, 1e-3);
  for (const auto& [frame, name, expected] : stick_truth()) {
    const auto p = positions_by_name(m, frame);
    ASSERT_TRUE(p.count(name)) << name;
    EXPECT_LT((p.at(name) - expected).norm(), 1e-6)
        << c.file << " frame " << frame << " " << name << ": " << p.at(name).transpose();
  }
  // Frame 3 (every channel at a pseudo-random angle): every encoding agrees with the cm file.
  const BvhMotion reference = read_ok(fixture("stick_cm_add.bvh"));
  const auto a = positions_by_name(m, 3);
  const auto b = positions_by_name(reference, 3);
  for (const auto& [name, p] : b) EXPECT_LT((a.at(name) - p).norm(), 1e-6) << name;
}

INSTANTIATE_TEST_SUITE_P(
    Encodings, StickFixture,
    ::testing::Values(
        FixtureCase{"stick_cm_add.bvh", 0.01, UpAxis::kY, RootPositionMode::kAdd},
        FixtureCase{"stick_cm_replace.bvh", 0.01, UpAxis::kY, RootPositionMode::kReplace},
        FixtureCase{"stick_six_channels.bvh", 0.01, UpAxis::kY, RootPositionMode::kReplace},
        FixtureCase{"stick_in_zup.bvh", 0.0254, UpAxis::kZ, RootPositionMode::kAdd},
        FixtureCase{"stick_mm_crlf_noindent.bvh", 0.001, UpAxis::kY, RootPositionMode::kAdd}),
    [](const ::testing::TestParamInfo<FixtureCase>& param_info) {
      std::string n = param_info.param.file;
      return n.substr(0, n.find('.'));
    });

// Catches: detection overriding what the caller asked for, and notes that do not say so.
TEST(Bvh, OptionsOverrideDetection) {
  BvhReadOptions o;
  o.metres_per_unit = 0.0254;
  o.up = UpAxis::kZ;
  o.root_position = RootPositionMode::kReplace;
  const BvhMotion m = read_ok(fixture("stick_cm_add.bvh"), o);
  EXPECT_EQ(m.metres_per_unit(), 0.0254);
  EXPECT_EQ(m.up(), UpAxis::kZ);
  EXPECT_EQ(m.root_position(), RootPositionMode::kReplace);
  for (const std::string& note : m.notes()) {
    EXPECT_NE(note.find("given as an option"), std::string::npos) << note;
  }
  // Z up, replace, inches: the hips are at the root channels (0, 0, 0) -> (0, 0, 0).
  EXPECT_LT(positions_by_name(m, 0).at("Hips").norm(), 1e-12);
  // Head_End is 80 cm above the hips along file Y, which is horizontal when Z is up.
  EXPECT_LT((positions_by_name(m, 0).at("Head_End") - Eigen::Vector3d(0, 80 * 0.0254, 0)).norm(),
            1e-9);
}

// Catches: the add/replace note claiming a choice when the root OFFSET is zero (both agree).
TEST(Bvh, RootModeEquivalentWhenOffsetIsZero) {
  const BvhMotion m = parse_ok(
      "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
      "JOINT a\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n1 2 3\n");
  EXPECT_EQ(m.root_position(), RootPositionMode::kAdd);
  EXPECT_NE(m.notes()[2].find("read the same"), std::string::npos) << m.notes()[2];
}

// Catches: height measured over the wrong axis or including a helper root left on the floor.
TEST(Bvh, HeightOfRestPose) {
  const std::string text =
      "HIERARCHY\nROOT helper\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
      "JOINT hips\n{\nOFFSET 0 0 100\nJOINT head\n{\nOFFSET 0 0 70\n}\nJOINT foot\n{\n"
      "OFFSET 0 0 -90\n}\n}\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n500 0 0\n";
  const BvhMotion m = parse_ok(text);
  EXPECT_EQ(m.up(), UpAxis::kZ);                  // 160 along Z, 0 along Y
  EXPECT_NEAR(m.metres_per_unit(), 0.01, 1e-12);  // 160 units -> cm
  EXPECT_NEAR(m.height_m(), 1.60, 1e-12);
}

// ---------------------------------------------------------------------------------------------
// Channel orders and position channels.

class ChannelOrder : public ::testing::TestWithParam<std::string> {};

// Catches: composing rotation channels in reverse order (R3*R2*R1), rotating about the wrong
// axis, a wrong sign, or radians taken for degrees, for each of the six orders.
TEST_P(ChannelOrder, MatchesHandMultipliedMatrices) {
  const std::string order = GetParam();
  const std::map<char, double> angle = {{'X', 30.0}, {'Y', 45.0}, {'Z', 60.0}};
  std::string channels, values;
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  for (char a : order) {
    channels += std::string(" ") + a + "rotation";
    // (append, not " " + std::string: GCC 12 -O3 warns falsely about the latter, -Wrestrict)
    values += ' ';
    values += std::to_string(angle.at(a));
    r = r * rot(a, angle.at(a));
  }
  const BvhMotion m = parse_ok("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3" + channels +
                                   "\nJOINT c\n{\nOFFSET 1 2 3\n}\n}\nMOTION\nFrames: 1\n"
                                   "Frame Time: 0.1\n" +
                                   values + "\n",
                               raw());
  std::vector<Eigen::Isometry3d> poses;
  m.world_transforms(0, &poses);
  EXPECT_LT((poses[1].translation() - r * Eigen::Vector3d(1, 2, 3)).norm(), 1e-12);
  EXPECT_LT((poses[0].linear() - r).norm(), 1e-12);
}

INSTANTIATE_TEST_SUITE_P(AllSix, ChannelOrder,
                         ::testing::Values("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"));

// Catches: order reversal independently of any matrix code: Rz(90)Rx(90) and Rx(90)Rz(90) take
// (0, 1, 0) to (0, 0, 1) and (-1, 0, 0) respectively.
TEST(Bvh, TwoChannelOrdersByHand) {
  auto child = [](const std::string& channels) {
    const BvhMotion m = parse_ok("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 2 " + channels +
                                     "\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 1\n"
                                     "Frame Time: 0.1\n90 90\n",
                                 raw());
    return positions_by_name(m, 0).at("r_End");
  };
  EXPECT_LT((child("Zrotation Xrotation") - Eigen::Vector3d(0, 0, 1)).norm(), 1e-12);
  EXPECT_LT((child("Xrotation Zrotation") - Eigen::Vector3d(-1, 0, 0)).norm(), 1e-12);
}

// Catches: position channels on a non-root joint ignored, rotated by the joint's own rotation
// (they are in the parent's frame even when listed after the rotations), or combined with the
// OFFSET the wrong way for add and replace.
TEST(Bvh, SixChannelsOnNonRootJointPositionsAfterRotations) {
  const std::string text =
      "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nJOINT a\n{\nOFFSET 5 0 0\n"
      "CHANNELS 6 Zrotation Xrotation Yrotation Xposition Yposition Zposition\n"
      "JOINT b\n{\nOFFSET 1 0 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n90 0 0 1 2 3\n";
  const auto add = positions_by_name(parse_ok(text, raw(RootPositionMode::kAdd)), 0);
  EXPECT_LT((add.at("a") - Eigen::Vector3d(6, 2, 3)).norm(), 1e-12);
  EXPECT_LT((add.at("b") - Eigen::Vector3d(6, 3, 3)).norm(), 1e-12);
  const auto rep = positions_by_name(parse_ok(text, raw(RootPositionMode::kReplace)), 0);
  EXPECT_LT((rep.at("a") - Eigen::Vector3d(1, 2, 3)).norm(), 1e-12);
  EXPECT_LT((rep.at("b") - Eigen::Vector3d(1, 3, 3)).norm(), 1e-12);
}

// Catches: a partial set of position channels replacing (or zeroing) the axes it lacks.
TEST(Bvh, PartialPositionChannels) {
  const std::string text =
      "HIERARCHY\nROOT r\n{\nOFFSET 1 2 3\nCHANNELS 1 Yposition\n}\n"
      "MOTION\nFrames: 1\nFrame Time: 0.1\n10\n";
  EXPECT_LT((positions_by_name(parse_ok(text, raw(RootPositionMode::kAdd)), 0).at("r") -
             Eigen::Vector3d(1, 12, 3))
                .norm(),
            1e-12);
  EXPECT_LT((positions_by_name(parse_ok(text, raw(RootPositionMode::kReplace)), 0).at("r") -
             Eigen::Vector3d(1, 10, 3))
                .norm(),
            1e-12);
}

// Catches: the Y-up conversion being a reflection or the wrong rotation: (x, y, z) -> (x, -z, y),
// and world_from_joint rotations not proper (det +1) or not consistent with child positions.
TEST(Bvh, YUpConversionAndTransformConsistency) {
  BvhReadOptions o = raw();
  o.up = UpAxis::kY;
  o.metres_per_unit = 0.5;
  const BvhMotion m = parse_ok(
      "HIERARCHY\nROOT r\n{\nOFFSET 1 2 3\nCHANNELS 3 Yrotation Xrotation Zrotation\n"
      "JOINT a\n{\nOFFSET 0 4 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\n"
      "OFFSET 2 0 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0 0 0 0\n",
      o);
  const auto p = positions_by_name(m, 0);
  EXPECT_LT((p.at("r") - Eigen::Vector3d(0.5, -1.5, 1.0)).norm(), 1e-12);
  EXPECT_LT((p.at("a") - Eigen::Vector3d(0.5, -1.5, 3.0)).norm(), 1e-12);
  EXPECT_LT((p.at("a_End") - Eigen::Vector3d(1.5, -1.5, 3.0)).norm(), 1e-12);

  const BvhMotion real = read_ok(fixture("stick_cm_add.bvh"));
  std::vector<Eigen::Isometry3d> poses;
  real.world_transforms(3, &poses);
  for (int i = 0; i < real.joint_count(); ++i) {
    const BvhJoint& j = real.joints()[static_cast<size_t>(i)];
    EXPECT_NEAR(poses[static_cast<size_t>(i)].linear().determinant(), 1.0, 1e-12);
    if (j.parent < 0) continue;
    const Eigen::Vector3d predicted =
        poses[static_cast<size_t>(j.parent)] * (j.offset * real.metres_per_unit());
    EXPECT_LT((predicted - poses[static_cast<size_t>(i)].translation()).norm(), 1e-12) << j.name;
  }
}

// Catches: an out-of-range frame read past the data instead of stopping (documented precondition).
TEST(BvhDeathTest, FrameOutOfRangeAborts) {
  const BvhMotion m = read_ok(fixture("stick_cm_add.bvh"));
  std::vector<Eigen::Vector3d> p;
  EXPECT_DEATH(m.joint_positions(4, &p), "check failed");
  EXPECT_DEATH(m.joint_positions(-1, &p), "check failed");
}

// ---------------------------------------------------------------------------------------------
// Syntax that real files use.

// Catches: the reader depending on LF line ends, indentation, upper-case keywords, "Frames: N"
// with a space, braces on their own lines, names without spaces, a single ROOT, or no BOM.
TEST(Bvh, AcceptsSyntaxVariants) {
  const std::string lines[] = {
      "\xEF\xBB\xBFhierarchy",
      "root Hips {",
      "\t offset 0 0 0",
      "channels 3 xposition YPOSITION Zposition",
      "  joint Left Up Leg",
      "{ OFFSET +1 -2 .5 }",
      "end site tip",
      "{",
      "OFFSET 0 1 0",
      "}",
      "}",
      "ROOT Second",
      "{",
      "OFFSET 5 0 0",
      "CHANNELS 1 Zrotation",
      "End Site",
      "{ OFFSET 1 0 0 }",
      "}",
      "motion",
      "Frames:2",
      "Frame Time:0.5",
      "1 2 3 90",
      "",
      "4\t5  6 0  ",
      "",
  };
  for (const std::string eol : {"\n", "\r\n", "\r"}) {
    std::string text;
    for (const std::string& l : lines) text += l + eol;
    const BvhMotion m = parse_ok(text, raw());
    ASSERT_EQ(m.joint_count(), 5);
    EXPECT_EQ(m.joints()[1].name, "Left Up Leg");
    EXPECT_EQ(m.joints()[2].name, "tip");
    EXPECT_TRUE(m.joints()[2].end_site);
    EXPECT_EQ(m.joints()[2].parent, 0);
    EXPECT_EQ(m.joints()[3].parent, -1);
    EXPECT_EQ(m.joints()[4].name, "Second_End");
    EXPECT_EQ(m.frame_count(), 2);
    EXPECT_DOUBLE_EQ(m.fps(), 2.0);
    const auto p0 = positions_by_name(m, 0);
    EXPECT_LT((p0.at("Left Up Leg") - Eigen::Vector3d(2, 0, 3.5)).norm(), 1e-12);
    EXPECT_LT((p0.at("tip") - Eigen::Vector3d(1, 3, 3)).norm(), 1e-12);
    EXPECT_LT((p0.at("Second_End") - Eigen::Vector3d(5, 1, 0)).norm(), 1e-12);
    EXPECT_LT((positions_by_name(m, 1).at("Second_End") - Eigen::Vector3d(6, 0, 0)).norm(), 1e-12);
  }
}

// Catches: generated end-site names colliding with a real joint of that name (JSON keys and
// find_joint would then be ambiguous).
TEST(Bvh, EndSiteNamesAreUnique) {
  const BvhMotion m = parse_ok(
      "HIERARCHY\nROOT Head\n{\nOFFSET 0 0 0\nEnd Site\n{\nOFFSET 0 1 0\n}\nJOINT Head_End\n{\n"
      "OFFSET 1 0 0\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 1\n\n",
      raw());
  ASSERT_EQ(m.joint_count(), 4);
  EXPECT_EQ(m.joints()[1].name, "Head_End2");
  EXPECT_EQ(m.joints()[2].name, "Head_End");
  EXPECT_EQ(m.joints()[3].name, "Head_End_End");
  EXPECT_EQ(m.find_joint("Head_End"), 2);
  EXPECT_EQ(m.find_joint("nope"), -1);
}

// Catches: work that grows faster than the file: end-site naming quadratic in the number of end
// sites under one parent, or detection evaluating every declared frame of a file with no
// channels (both took over 2 s for these ~300 KB files before they were made linear). Judged by
// how the time grows, not by a time limit (a sanitizer build on a loaded machine is 20-50x
// slower): 4x the end sites must take under 10x the time (linear: about 4; quadratic: 16), and
// 10,000,000 declared frames under 4x the time of 1,000 (one evaluation per declared frame:
// thousands of times), each the best of 3 parses. (Not a speed test: a parser linear but slower
// passes; bench/ measures speed.)
TEST(Bvh, LargeSkeletonsStayCheap) {
  auto end_sites = [](int n) {
    std::string s = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n";
    for (int i = 0; i < n - 1; ++i) s += "End Site\n{\nOFFSET 0 0 0\n}\n";
    return s + "}\nMOTION\nFrames: 1\nFrame Time: 1\n";
  };
  auto declared_frames = [](long frames) {
    std::string s = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n";
    for (int i = 0; i < 9998; ++i) s += "JOINT j" + std::to_string(i) + "\n{\nOFFSET 0 1 0\n}\n";
    return s + "}\nMOTION\nFrames: " + std::to_string(frames) + "\nFrame Time: 1\n";
  };
  auto best_of_3 = [](const std::string& text, std::optional<BvhMotion>* out) {
    double best = 1e9;
    for (int k = 0; k < 3; ++k) {
      const auto start = std::chrono::steady_clock::now();
      out->reset();
      out->emplace(parse_ok(text));
      best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    }
    return best;
  };
  std::optional<BvhMotion> e_, f_, small;
  const double t_quarter = best_of_3(end_sites(2500), &small);
  const double t_ends = best_of_3(end_sites(10000), &e_);
  const double t_few = best_of_3(declared_frames(1000), &small);
  const double t_frames = best_of_3(declared_frames(10000000), &f_);
  std::printf("2,500 / 10,000 end sites %.4f / %.4f s; 1,000 / 10,000,000 declared frames %.4f / %.4f s\n",
              t_quarter, t_ends, t_few, t_frames);
  EXPECT_LT(t_ends, 10 * t_quarter);
  EXPECT_LT(t_frames, 4 * t_few);
  const BvhMotion& e = *e_;
  const BvhMotion& f = *f_;
  ASSERT_EQ(e.joint_count(), 10000);
  EXPECT_EQ(e.joints()[1].name, "r_End");
  EXPECT_EQ(e.joints()[2].name, "r_End2");
  EXPECT_EQ(e.joints()[9999].name, "r_End9999");
  EXPECT_EQ(f.frame_count(), 10000000);
  EXPECT_NEAR(f.height_m(), 0.0, 1e-12);
}

// ---------------------------------------------------------------------------------------------
// Malformed files: kParse, "t.bvh:LINE: ..." naming the right line, never a crash.

struct BadCase {
  const char* what;
  std::string text;
  int line;
  const char* says;  // a piece of the message
};

std::string skeleton(const std::string& motion) {
  // 10 lines of hierarchy; MOTION is line 11.
  return "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
         "End Site\n{\nOFFSET 0 1 0\n}\n}\n" +
         motion;
}

std::vector<BadCase> bad_cases() {
  std::vector<BadCase> c = {
      {"empty file", "", 1, "empty"},
      {"not a BVH file", "hello world\n", 1, "expected HIERARCHY"},
      {"no ROOT", "HIERARCHY\n\nMOTION\n", 3, "expected ROOT"},
      {"truncated MOTION section (fewer frames than declared)",
       skeleton("MOTION\nFrames: 3\nFrame Time: 0.1\n1 2 3\n4 5 6\n"), 15,
       "ends after 2 of the 3 frames"},
      {"file cut inside the hierarchy", "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n", 4, "missing '}'"},
      {"file ends after MOTION", skeleton("MOTION\n"), 11, "expected 'Frames: N'"},
      {"file ends after Frames", skeleton("MOTION\nFrames: 1\n"), 12, "Frame Time"},
      {"too few values in a frame", skeleton("MOTION\nFrames: 2\nFrame Time: 0.1\n1 2 3\n4 5\n"),
       15, "frame 1 has 2 values, expected 3"},
      {"too many values in a frame", skeleton("MOTION\nFrames: 1\nFrame Time: 0.1\n1 2 3 4\n"), 14,
       "has 4 values, expected 3"},
      {"bad number in a frame", skeleton("MOTION\nFrames: 1\nFrame Time: 0.1\n1 2.0.0 3\n"), 14,
       "('2.0.0') is not a number"},
      {"nan in a frame", skeleton("MOTION\nFrames: 1\nFrame Time: 0.1\n1 nan 3\n"), 14,
       "not a number"},
      {"absurd value in a frame", skeleton("MOTION\nFrames: 1\nFrame Time: 0.1\n1 1e300 3\n"), 14,
       "beyond"},
      {"more frames than declared", skeleton("MOTION\nFrames: 1\nFrame Time: 0.1\n1 2 3\n4 5 6\n"),
       15, "more frame lines"},
      {"bad number in OFFSET", "HIERARCHY\nROOT r\n{\nOFFSET 0 x 0\n}\n", 4, "'x' is not a number"},
      {"OFFSET with two numbers", "HIERARCHY\nROOT r\n{\nOFFSET 0 0\n}\n", 5, "needs 3 numbers"},
      {"missing brace: MOTION inside a joint",
       "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nJOINT a\n{\nOFFSET 0 1 0\n}\nMOTION\nFrames: 0\n", 9,
       "missing '}'"},
      {"missing opening brace", "HIERARCHY\nROOT r\nOFFSET 0 0 0\n}\n", 3, "expected '{'"},
      {"stray closing brace", "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n}\n}\nMOTION\n", 6,
       "expected ROOT or MOTION"},
      {"absurd frame count", skeleton("MOTION\nFrames: 99999999999\nFrame Time: 0.1\n"), 12,
       "count is corrupt"},
      {"frame count far beyond the data",
       skeleton("MOTION\nFrames: 5000000\nFrame Time: 0.1\n1 2 3\n"), 14,
       "ends after 1 of the 5000000 frames"},
      {"negative frame count", skeleton("MOTION\nFrames: -1\nFrame Time: 0.1\n"), 12,
       "whole number"},
      {"absurd channel count", "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 4294967302 X\n}\n", 5,
       "count from 0 to 6"},
      {"seven channels", "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 7\n}\n", 5,
       "count from 0 to 6"},
      {"fewer channel names than the count",
       "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation\nJOINT a\n", 6,
       "is the count right"},
      {"repeated channel", "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Xrotation\n",
       5, "Xrotation twice"},
      {"channels in an End Site",
       "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nEnd Site\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n", 8,
       "End Site has no channels"},
      {"joint inside an End Site",
       "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nEnd Site\n{\nOFFSET 0 0 0\nJOINT a\n", 8,
       "cannot have children"},
      {"joint without OFFSET", "HIERARCHY\nROOT r\n{\nCHANNELS 0\n}\n", 5, "has no OFFSET"},
      {"misspelt keyword", "HIERARCHY\nROOT r\n{\nOFSET 0 0 0\n}\n", 4, "unexpected 'OFSET'"},
      {"joint without a name", "HIERARCHY\nROOT\n{\n", 2, "without a name"},
      {"repeated joint name",
       "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nJOINT a\n{\nOFFSET 0 0 0\n}\nJOINT a\n", 9,
       "used again (first at line 5)"},
      {"control character in a name", std::string("HIERARCHY\nROOT a\x01 b\n{\n"), 2,
       "control character"},
      {"zero frame time", skeleton("MOTION\nFrames: 1\nFrame Time: 0\n1 2 3\n"), 13,
       "not a plausible frame time"},
      {"missing Frame Time", skeleton("MOTION\nFrames: 1\n1 2 3\n"), 13, "expected 'Frame Time"},
      {"text after MOTION", skeleton("MOTION Frames: 1\n"), 11, "after MOTION"},
      {"data for a skeleton without channels",
       "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n}\nMOTION\nFrames: 1\nFrame Time: 1\n5\n", 9,
       "no channels"},
  };
  // Nesting deeper than the limit: 300 JOINTs inside each other.
  std::string deep = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n";
  for (int i = 0; i < 300; ++i) deep += "JOINT j" + std::to_string(i) + "\n{\nOFFSET 0 1 0\n";
  // ROOT is depth 0 at line 2; JOINT i is at line 5 + 3 i; the one at depth 256 fails.
  c.push_back({"nesting too deep", deep, 5 + 3 * 255, "deeper than 256"});
  // More joints than the limit, all siblings: JOINT i at line 5 + 4 i.
  std::string wide = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n";
  for (int i = 0; i < 10001; ++i) wide += "JOINT j" + std::to_string(i) + "\n{\nOFFSET 0 1 0\n}\n";
  c.push_back({"too many joints", wide, 5 + 4 * 9999, "more than 10000 joints"});
  return c;
}

// Catches: malformed input crashing, being accepted, or producing an error that does not point
// at the offending line (each case names its fault in `what`).
TEST(Bvh, MalformedFilesGiveLineNumberedParseErrors) {
  for (const BadCase& c : bad_cases()) {
    auto r = parse_bvh(c.text, "t.bvh");
    ASSERT_FALSE(r.ok()) << c.what;
    EXPECT_EQ(r.error().code, ErrorCode::kParse) << c.what;
    const std::string prefix = "t.bvh:" + std::to_string(c.line) + ": ";
    EXPECT_EQ(r.error().message.rfind(prefix, 0), 0u) << c.what << ": " << r.error().message;
    EXPECT_NE(r.error().message.find(c.says), std::string::npos)
        << c.what << ": " << r.error().message;
    EXPECT_EQ(r.error().message.find('\n'), std::string::npos) << c.what;
  }
}

// Catches: line numbers drifting with CRLF or lone-CR line ends.
TEST(Bvh, ErrorLineNumbersWithCrlfAndCr) {
  for (const std::string eol : {"\r\n", "\r"}) {
    std::string text = "HIERARCHY" + eol + "ROOT r" + eol + "{" + eol + "OFFSET 0 0 0" + eol +
                       "CHANNELS 1 Xrotation" + eol + "}" + eol + "MOTION" + eol + "Frames: 2" +
                       eol + "Frame Time: 0.1" + eol + "1" + eol + "x" + eol;
    auto r = parse_bvh(text, "t.bvh");
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.error().message.rfind("t.bvh:11: ", 0), 0u) << r.error().message;
  }
}

// Catches: read_bvh failing without the file name, or with the wrong code.
TEST(Bvh, ReadErrors) {
  auto missing = read_bvh("/nonexistent/x.bvh");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
  EXPECT_NE(missing.error().message.find("/nonexistent/x.bvh"), std::string::npos);
  auto dir = read_bvh(FVV_SOURCE_DIR);
  ASSERT_FALSE(dir.ok());
  EXPECT_EQ(dir.error().code, ErrorCode::kIo);
  BvhReadOptions o;
  o.metres_per_unit = -1.0;
  auto bad = read_bvh(fixture("stick_cm_add.bvh"), o);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().code, ErrorCode::kInvalidArgument);
}

// Catches: unit, up and mode names accepted wrongly or mapped to the wrong value.
TEST(Bvh, ParseOptionStrings) {
  EXPECT_EQ(*parse_length_unit("cm"), 0.01);
  EXPECT_EQ(*parse_length_unit("MM"), 0.001);
  EXPECT_EQ(*parse_length_unit("in"), 0.0254);
  EXPECT_EQ(*parse_length_unit("cmu"), 0.056444);
  EXPECT_EQ(*parse_length_unit("m"), 1.0);
  EXPECT_EQ(*parse_length_unit("0.3048"), 0.3048);
  for (const char* bad : {"", "0", "-1", "furlong", "nan", "inf", "1e7"}) {
    EXPECT_FALSE(parse_length_unit(bad).ok()) << bad;
  }
  EXPECT_EQ(length_unit_name(0.056444), "cmu");
  EXPECT_EQ(length_unit_name(0.3048), "0.3048 m");
  EXPECT_EQ(*parse_up_axis("Y"), UpAxis::kY);
  EXPECT_EQ(*parse_up_axis("+z"), UpAxis::kZ);
  EXPECT_FALSE(parse_up_axis("x").ok());
  EXPECT_EQ(*parse_root_position_mode("replace"), RootPositionMode::kReplace);
  EXPECT_FALSE(parse_root_position_mode("both").ok());
}

// ---------------------------------------------------------------------------------------------
// Writing.

// Catches: the writer emitting values in a different order than the hierarchy, losing
// precision, a wrong canonical root OFFSET, or a conversion (units, Y up for Blender) that
// changes world positions; for every fixture encoding.
TEST_P(StickFixture, WriteReadRoundTrip) {
  const BvhMotion m = read_ok(fixture(GetParam().file));
  for (const BvhWriteOptions& w :
       {BvhWriteOptions{}, BvhWriteOptions{UpAxis::kY, std::nullopt},
        BvhWriteOptions{UpAxis::kZ, 1.0}, BvhWriteOptions{UpAxis::kY, 0.001}}) {
    const std::string text = format_bvh(m, w);
    const BvhMotion back = parse_ok(text);
    EXPECT_EQ(back.up(), w.up.value_or(m.up()));
    EXPECT_NEAR(back.metres_per_unit(), w.metres_per_unit.value_or(m.metres_per_unit()), 1e-12);
    EXPECT_LT(max_position_difference(m, back), 1e-6) << text.substr(0, 400);
  }
}

// Catches: write/read changing any joint of any frame of the real CMU files by more than
// 0.1 mm, in their own units and converted to metres Z up.
TEST(Bvh, RealFilesRoundTrip) {
  require_mocap();
  const fs::path tmp = fs::temp_directory_path() / "fvv_bvh_roundtrip_test.bvh";
  for (const fs::path& p : real_files()) {
    const BvhMotion m = read_ok(p);
    ASSERT_TRUE(write_bvh(m, tmp).ok());
    const BvhMotion back = read_ok(tmp);
    EXPECT_EQ(back.up(), m.up()) << p;
    EXPECT_EQ(back.metres_per_unit(), m.metres_per_unit()) << p;
    EXPECT_LT(max_position_difference(m, back), 1e-4) << p;
    const BvhMotion zup = parse_ok(format_bvh(m, BvhWriteOptions{UpAxis::kZ, 1.0}));
    EXPECT_EQ(zup.up(), UpAxis::kZ) << p;
    EXPECT_EQ(zup.metres_per_unit(), 1.0) << p;
    EXPECT_LT(max_position_difference(m, zup), 1e-4) << p;
  }
  fs::remove(tmp);
}

// The detections reported for the real files (SOURCE.txt of each folder states the truth).
// Catches: a detection rule that works on synthetic fixtures but not on real exporters' files.
TEST(Bvh, RealFilesDetection) {
  require_mocap();
  for (const fs::path& p : real_files()) {
    const BvhMotion m = read_ok(p);
    const std::string folder = p.parent_path().filename().string();
    const double expected_unit = folder == "cmu-131" ? 0.056444 : folder == "cmu-cc" ? 0.01 : 0.0;
    if (expected_unit == 0.0) continue;  // a file we have no stated truth for
    EXPECT_EQ(m.metres_per_unit(), expected_unit) << p << ": " << m.notes()[0];
    EXPECT_EQ(m.up(), UpAxis::kY) << p << ": " << m.notes()[1];
    EXPECT_EQ(m.root_position(), RootPositionMode::kAdd) << p << ": " << m.notes()[2];
    // The lowest joint over the clip is on the floor: CMU toe end sites within 3 cm, the CC
    // rig's toe joints (bone heads inside the foot) 4-7 cm above it; replace would put the
    // cmu-cc feet about 1 m underground.
    double lowest = 1e9;
    std::vector<Eigen::Vector3d> pos;
    for (int f = 0; f < m.frame_count(); f += kSanitizerFrameStride) {
      m.joint_positions(f, &pos);
      for (const auto& q : pos) lowest = std::min(lowest, q.z());
    }
    EXPECT_LT(std::abs(lowest), 0.10) << p;
  }
}

// Catches: a motion built in code (as the body-model exporter does) not surviving the writer,
// or the writer nesting joints that are not given in depth-first order wrongly.
TEST(Bvh, CreateWriteRead) {
  std::vector<BvhJoint> joints(5);
  joints[0] = {"pelvis",
               -1,
               {0, 0, 0},
               {ChannelType::kXposition, ChannelType::kYposition, ChannelType::kZposition,
                ChannelType::kZrotation, ChannelType::kXrotation, ChannelType::kYrotation},
               false};
  joints[1] = {"l_hip", 0, {0.1, 0, -0.05}, {ChannelType::kXrotation}, false};
  joints[2] = {"neck", 0, {0, 0, 0.5}, {ChannelType::kYrotation, ChannelType::kZrotation}, false};
  joints[3] = {"l_knee", 1, {0, 0, -0.42}, {ChannelType::kXrotation}, false};
  joints[4] = {"l_ankle", 3, {0, 0, -0.42}, {}, true};
  // Frame 0: pelvis at 0.9 m. Frame 1: pelvis turned 90 degrees about Z, l_hip flexed 90.
  std::vector<double> values = {0, 0, 0.9, 0,  0, 0, 0,  0,  0,  0,  //
                                1, 2, 0.9, 90, 0, 0, 90, 10, 20, 0};
  auto created = BvhMotion::create(joints, 2, 1.0 / 25.0, values,
                                   BvhConvention{1.0, UpAxis::kZ, RootPositionMode::kReplace});
  ASSERT_TRUE(created.ok()) << created.error().message;
  const BvhMotion& m = *created;
  EXPECT_EQ(m.channel_count(), 10);
  EXPECT_EQ(m.first_channel(3), 9);
  // Rz(90) Rx(90) (0, 0, -0.42) = Rz(90) (0, 0.42, 0) = (-0.42, 0, 0).
  const auto p1 = positions_by_name(m, 1);
  EXPECT_LT((p1.at("l_hip") - Eigen::Vector3d(1, 2.1, 0.85)).norm(), 1e-12);
  EXPECT_LT((p1.at("l_knee") - Eigen::Vector3d(0.58, 2.1, 0.85)).norm(), 1e-12);
  for (const BvhWriteOptions& w : {BvhWriteOptions{}, BvhWriteOptions{UpAxis::kY, 0.01}}) {
    const std::string text = format_bvh(m, w);
    const BvhMotion back = parse_ok(text);
    EXPECT_EQ(back.joints()[1].name, "l_hip");  // nested in tree order: l_hip, l_knee, neck
    EXPECT_EQ(back.joints()[2].name, "l_knee");
    EXPECT_EQ(back.joints()[4].name, "neck");
    EXPECT_LT(max_position_difference(m, back), 1e-6) << text;
  }
}

// Catches: create() accepting a motion that the writer or the kinematics cannot handle.
TEST(Bvh, CreateRejectsInvalidMotions) {
  const BvhConvention conv;
  auto make = [&](std::vector<BvhJoint> j, int frames, std::vector<double> v, double dt = 0.1) {
    return BvhMotion::create(std::move(j), frames, dt, std::move(v), conv);
  };
  const BvhJoint root{"r", -1, {0, 0, 0}, {ChannelType::kXrotation}, false};
  EXPECT_TRUE(make({root}, 1, {5}).ok());
  EXPECT_FALSE(make({}, 0, {}).ok());
  EXPECT_FALSE(make({root}, 2, {5}).ok());                          // too few values
  EXPECT_FALSE(make({root}, 1, {std::nan("")}).ok());               // not finite
  EXPECT_FALSE(make({root}, 1, {5}, 0.0).ok());                     // frame time
  EXPECT_FALSE(make({root, {"r", 0, {}, {}, false}}, 0, {}).ok());  // repeated name
  EXPECT_FALSE(make({root, {"a", 1, {}, {}, false}}, 0, {}).ok());  // parent not before
  EXPECT_FALSE(make({root, {"a b", 0, {}, {ChannelType::kXrotation}, true}}, 0, {}).ok());
  EXPECT_FALSE(make({root, {"a  b", 0, {}, {}, false}}, 0, {}).ok());  // double space
  EXPECT_FALSE(make({root, {"a\nb", 0, {}, {}, false}}, 0, {}).ok());  // control char
  EXPECT_FALSE(make({root, {"\xff", 0, {}, {}, false}}, 0, {}).ok());  // not UTF-8
  EXPECT_FALSE(
      make({{"r", -1, {}, {ChannelType::kXrotation, ChannelType::kXrotation}, false}}, 0, {}).ok());
  auto err = make({root}, 2, {5});
  EXPECT_EQ(err.error().code, ErrorCode::kInvalidArgument);
}

// Catches: the Euler decomposition used when changing a root's up axis being wrong for some
// channel order or at gimbal lock (the middle angle at +-90 degrees).
TEST(Bvh, ConvertedKeepsWorldPosesForEveryRootOrder) {
  for (const std::string order : {"XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"}) {
    for (const std::string angles : {"10 -20 30", "170 80 -100", "25 90 40", "-60 -90 15"}) {
      std::string ch;
      for (char a : order) ch += std::string(" ") + a + "rotation";
      const BvhMotion m = parse_ok(
          "HIERARCHY\nROOT r\n{\nOFFSET 1 2 3\nCHANNELS 6 Xposition Yposition Zposition" + ch +
              "\nJOINT a\n{\nOFFSET 0 4 1\nEnd Site\n{\nOFFSET 2 0 0\n}\n}\n}\nMOTION\nFrames: 1\n"
              "Frame Time: 0.1\n5 6 7 " +
              angles + "\n",
          raw());
      const BvhMotion c = m.converted(UpAxis::kY, 0.25);
      std::vector<Eigen::Isometry3d> a, b;
      m.world_transforms(0, &a);
      c.world_transforms(0, &b);
      for (size_t i = 0; i < a.size(); ++i) {
        EXPECT_LT((a[i].linear() - b[i].linear()).norm(), 1e-9) << order << " " << angles;
        EXPECT_LT((a[i].translation() - b[i].translation()).norm(), 1e-9) << order << " " << angles;
      }
    }
  }
}

}  // namespace
}  // namespace fvv::motion
