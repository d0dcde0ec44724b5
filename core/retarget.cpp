#include "core/retarget.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <map>

namespace fvv::body {
namespace {

using motion::BvhMotion;
using L = JointMap::Landmark;

constexpr double kDeg = M_PI / 180.0;

constexpr std::array<const char*, JointMap::kCount> kLandmarkNames = {
    "l_hip",      "l_knee",  "l_ankle", "l_toe",      "r_hip",      "r_knee",
    "r_ankle",    "r_toe",   "l_shoulder", "l_elbow", "l_wrist",    "l_hand_end",
    "r_shoulder", "r_elbow", "r_wrist", "r_hand_end", "neck",       "head"};

// Landmarks that retargeting cannot do without (toes and hand ends only steer feet and hands).
bool required(int landmark) {
  return landmark != L::kLToe && landmark != L::kRToe && landmark != L::kLHandEnd &&
         landmark != L::kRHandEnd;
}

// The model joint a landmark is compared with (-1: none).
int model_joint(int landmark) {
  switch (landmark) {
    case L::kLHip: return joint::kLHip;
    case L::kLKnee: return joint::kLKnee;
    case L::kLAnkle: return joint::kLAnkle;
    case L::kRHip: return joint::kRHip;
    case L::kRKnee: return joint::kRKnee;
    case L::kRAnkle: return joint::kRAnkle;
    case L::kLShoulder: return joint::kLShoulder;
    case L::kLElbow: return joint::kLElbow;
    case L::kLWrist: return joint::kLWrist;
    case L::kRShoulder: return joint::kRShoulder;
    case L::kRElbow: return joint::kRElbow;
    case L::kRWrist: return joint::kRWrist;
    case L::kNeck: return joint::kNeck;
    case L::kHead: return joint::kHead;
    default: return -1;
  }
}

// ---- name matching --------------------------------------------------------------------------

enum class Side { kNone, kLeft, kRight };

struct NameParts {
  Side side = Side::kNone;
  std::string core;  // lower case, no side marker, no separators, no rig prefix
};

NameParts split_name(std::string_view raw) {
  std::string name(raw);
  if (auto colon = name.rfind(':'); colon != std::string::npos) name = name.substr(colon + 1);
  std::string lower;
  for (char c : name) lower += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  for (const char* prefix : {"cc_base_", "bip01_", "bip01 ", "bip001 ", "bip001_", "def-", "b_"}) {
    if (lower.rfind(prefix, 0) == 0) {
      lower = lower.substr(std::strlen(prefix));
      name = name.substr(std::strlen(prefix));
    }
  }
  NameParts parts;
  auto is_sep = [](char c) { return c == '_' || c == '.' || c == ' ' || c == '-'; };
  auto strip = [&](size_t from, size_t len) { lower.erase(from, len); };
  if (lower.rfind("left", 0) == 0) {
    parts.side = Side::kLeft;
    strip(0, 4);
  } else if (lower.rfind("right", 0) == 0) {
    parts.side = Side::kRight;
    strip(0, 5);
  } else if (lower.size() > 2 && (lower[0] == 'l' || lower[0] == 'r') && is_sep(lower[1])) {
    parts.side = lower[0] == 'l' ? Side::kLeft : Side::kRight;
    strip(0, 2);
  } else if (lower.size() > 2 && (lower.ends_with("left") || lower.ends_with("right"))) {
    parts.side = lower.ends_with("left") ? Side::kLeft : Side::kRight;
    strip(lower.size() - (parts.side == Side::kLeft ? 4 : 5), std::string::npos);
  } else if (lower.size() > 2 && (lower.back() == 'l' || lower.back() == 'r') &&
             is_sep(lower[lower.size() - 2])) {
    parts.side = lower.back() == 'l' ? Side::kLeft : Side::kRight;
    strip(lower.size() - 2, 2);
  } else if (name.size() > 2 && (name[0] == 'L' || name[0] == 'R') &&
             std::isupper(static_cast<unsigned char>(name[1]))) {
    // CamelCase with a one-letter side: "LThigh", "RHand".
    parts.side = name[0] == 'L' ? Side::kLeft : Side::kRight;
    strip(0, 1);
  }
  for (char c : lower) {
    if (!is_sep(c)) parts.core += c;
  }
  return parts;
}

bool any_of(const std::string& core, std::initializer_list<const char*> names) {
  return std::any_of(names.begin(), names.end(), [&](const char* n) { return core == n; });
}

// Classifies a side-less bone name core into a landmark of the left side (right = +offset).
int classify_limb(const std::string& core) {
  if (core.find("twist") != std::string::npos || core.find("share") != std::string::npos) return -1;
  if (any_of(core, {"upleg", "upperleg", "thigh", "hip", "femur", "uleg"})) return L::kLHip;
  if (any_of(core, {"leg", "lowerleg", "loleg", "calf", "shin", "shank", "knee", "tibia", "lleg"})) {
    return L::kLKnee;
  }
  if (any_of(core, {"foot", "ankle"})) return L::kLAnkle;
  if (any_of(core, {"toe", "toebase", "toes", "ball"})) return L::kLToe;
  if (any_of(core, {"arm", "upperarm", "uparm", "humerus", "uarm"})) return L::kLShoulder;
  if (any_of(core, {"forearm", "lowerarm", "loarm", "elbow", "farm", "larm"})) return L::kLElbow;
  if (any_of(core, {"hand", "wrist"})) return L::kLWrist;
  return -1;
}

std::optional<JointMap> match_names(const BvhMotion& motion) {
  JointMap map;
  map.name = "name-matched";
  std::array<int, JointMap::kCount> found;
  found.fill(-1);
  std::vector<int> shoulder_fallback(2, -1);
  bool exact_neck = false;
  const auto& joints = motion.joints();
  std::vector<int> depth(joints.size(), 0);
  for (size_t j = 0; j < joints.size(); ++j) {
    if (joints[j].parent >= 0) depth[j] = depth[joints[j].parent] + 1;
  }
  for (size_t j = 0; j < joints.size(); ++j) {
    if (joints[j].end_site) continue;
    const NameParts parts = split_name(joints[j].name);
    if (parts.side == Side::kNone) {
      // Prefer a joint called just "Neck" (the base of the neck); else the shallowest neck*.
      if (parts.core == "neck") {
        found[L::kNeck] = int(j);
        exact_neck = true;
      } else if (!exact_neck && parts.core.find("neck") != std::string::npos) {
        if (found[L::kNeck] < 0 || depth[j] < depth[found[L::kNeck]]) found[L::kNeck] = int(j);
      } else if (parts.core == "head" && found[L::kHead] < 0) {
        found[L::kHead] = int(j);
      }
      continue;
    }
    const int side_offset = parts.side == Side::kLeft ? 0 : 1;
    if (parts.core == "shoulder" || parts.core == "clavicle" || parts.core == "collar") {
      if (parts.core == "shoulder" && shoulder_fallback[side_offset] < 0) {
        shoulder_fallback[side_offset] = int(j);
      }
      continue;
    }
    int lm = classify_limb(parts.core);
    if (lm < 0) continue;
    if (side_offset) lm += 4;  // right-side landmarks follow the left ones
    if (found[lm] < 0) found[lm] = int(j);
  }
  // "LeftShoulder" is the shoulder joint only in rigs without an "Arm"/"UpperArm" bone.
  for (int side = 0; side < 2; ++side) {
    const int lm = side ? L::kRShoulder : L::kLShoulder;
    if (found[lm] < 0) found[lm] = shoulder_fallback[side];
  }
  // Hand ends: the first child of each wrist.
  for (const auto& [wrist, end] : {std::pair{L::kLWrist, L::kLHandEnd}, std::pair{L::kRWrist, L::kRHandEnd}}) {
    if (found[wrist] < 0) continue;
    for (size_t j = 0; j < joints.size(); ++j) {
      if (joints[j].parent == found[wrist]) {
        found[end] = int(j);
        break;
      }
    }
  }
  for (int lm = 0; lm < JointMap::kCount; ++lm) {
    if (found[lm] >= 0) map.joints[lm] = joints[found[lm]].name;
  }
  return map;
}

// ---- sampling a BVH motion --------------------------------------------------------------------

struct BvhSample {
  std::array<Eigen::Vector3d, JointMap::kCount> p;  // landmark positions (world, m)
  std::array<bool, JointMap::kCount> has{};
  Eigen::Matrix3d pelvis_R = Eigen::Matrix3d::Identity();  // BVH root rotation, world
  Eigen::Matrix3d head_R = Eigen::Matrix3d::Identity();
};

class Sampler {
 public:
  Sampler(const BvhMotion& m, const JointMap& map) : m_(m) {
    for (int lm = 0; lm < JointMap::kCount; ++lm) idx_[lm] = m.find_joint(map.joints[lm]);
    root_ = 0;
    // The pelvis rotation comes from the parent of the hips (the joint the legs hang from).
    const int hip = idx_[L::kLHip];
    if (hip >= 0) {
      int p = m.joints()[hip].parent;
      // Skip zero-length helper joints (CMU's LHipJoint) up to the first joint with both legs.
      while (p >= 0) {
        bool has_both = is_ancestor(p, idx_[L::kRHip]);
        if (has_both) break;
        p = m.joints()[p].parent;
      }
      if (p >= 0) root_ = p;
    }
  }

  bool is_ancestor(int a, int j) const {
    while (j >= 0) {
      if (j == a) return true;
      j = m_.joints()[j].parent;
    }
    return false;
  }

  BvhSample at_frame(int f) {
    m_.world_transforms(f, &tf_);
    return from_transforms(tf_);
  }

  BvhSample from_transforms(const std::vector<Eigen::Isometry3d>& tf) const {
    BvhSample s;
    for (int lm = 0; lm < JointMap::kCount; ++lm) {
      if (idx_[lm] < 0) continue;
      s.p[lm] = tf[idx_[lm]].translation();
      s.has[lm] = true;
    }
    s.pelvis_R = tf[root_].rotation();
    if (idx_[L::kHead] >= 0) s.head_R = tf[idx_[L::kHead]].rotation();
    return s;
  }

  // Linear interpolation of positions, nearest frame for rotations.
  BvhSample at_time(double t) {
    const double f = std::clamp(t * m_.fps(), 0.0, double(m_.frame_count() - 1));
    const int f0 = static_cast<int>(std::floor(f));
    const int f1 = std::min(f0 + 1, m_.frame_count() - 1);
    const double w = f - f0;
    BvhSample a = at_frame(f0);
    if (w <= 1e-9 || f1 == f0) return a;
    const BvhSample b = at_frame(f1);
    for (int lm = 0; lm < JointMap::kCount; ++lm) a.p[lm] = (1 - w) * a.p[lm] + w * b.p[lm];
    if (w > 0.5) {
      a.pelvis_R = b.pelvis_R;
      a.head_R = b.head_R;
    }
    return a;
  }

 private:
  const BvhMotion& m_;
  std::array<int, JointMap::kCount> idx_;
  int root_ = 0;
  std::vector<Eigen::Isometry3d> tf_;
};

// The rest pose of a motion's skeleton: rotations zero, every joint at its OFFSET (position
// channels 0 when they add to it; the OFFSET's component when they replace it, as in files
// that give every joint 6 channels repeating its OFFSET).
Result<BvhMotion> rest_motion(const BvhMotion& m) {
  std::vector<double> values;
  values.reserve(m.channel_count());
  const bool replace = m.convention().root_position == motion::RootPositionMode::kReplace;
  for (const auto& j : m.joints()) {
    for (motion::ChannelType c : j.channels) {
      values.push_back(replace && motion::is_position(c) ? j.offset[motion::channel_axis(c)] : 0.0);
    }
  }
  return BvhMotion::create(m.joints(), 1, m.frame_time_s(), std::move(values), m.convention());
}

Eigen::Matrix3d frame_from_x_and_up(const Eigen::Vector3d& x_hint, const Eigen::Vector3d& up_hint) {
  Eigen::Vector3d x = x_hint.normalized();
  Eigen::Vector3d z = up_hint - up_hint.dot(x) * x;
  if (z.norm() < 1e-9) z = x.unitOrthogonal();
  z.normalize();
  Eigen::Matrix3d R;
  R << x, z.cross(x), z;  // columns: right, forward, up
  return R;
}

Eigen::Matrix3d slerp(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b, double t) {
  return Eigen::Quaterniond(a).slerp(t, Eigen::Quaterniond(b)).toRotationMatrix();
}

// The smallest rotation taking unit vector `from` to unit vector `to` (a half turn if opposite).
Eigen::Matrix3d minimal_rotation(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  const Eigen::Vector3d axis = from.cross(to);
  const double s = axis.norm(), c = from.dot(to);
  if (s < 1e-12) {
    return c > 0 ? Eigen::Matrix3d::Identity()
                 : Eigen::AngleAxisd(M_PI, from.unitOrthogonal()).toRotationMatrix();
  }
  return Eigen::AngleAxisd(std::atan2(s, c), axis / s).toRotationMatrix();
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// The landmark of a limb's root joint (hip or shoulder); the middle joint and the tip follow it
// in the Landmark order (+1, +2).
int limb_root_landmark(int limb) {
  switch (limb) {
    case limb::kLArm: return L::kLShoulder;
    case limb::kRArm: return L::kRShoulder;
    case limb::kLLeg: return L::kLHip;
    default: return L::kRHip;
  }
}

void set_euler(Pose* pose, int offset, const Eigen::Matrix3d& R) {
  const Eigen::Vector3d e = euler_from_rotation(R);
  for (int k = 0; k < 3; ++k) (*pose)[offset + k] = e[k];
}

}  // namespace

const char* JointMap::landmark_name(int landmark) { return kLandmarkNames.at(landmark); }

const std::vector<JointMap>& builtin_joint_maps() {
  static const std::vector<JointMap> maps = {
      {"cmu",
       {"LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "RightHip", "RightKnee", "RightAnkle",
        "RightToe", "LeftShoulder", "LeftElbow", "LeftWrist", "lhand", "RightShoulder",
        "RightElbow", "RightWrist", "rhand", "Neck", "Head"}},
      {"cmu",
       {"LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot",
        "RightToeBase", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "RightArm",
        "RightForeArm", "RightHand", "RightFingerBase", "Neck", "Head"}},
      {"cc_base",
       {"CC_Base_L_Thigh", "CC_Base_L_Calf", "CC_Base_L_Foot", "CC_Base_L_ToeBase",
        "CC_Base_R_Thigh", "CC_Base_R_Calf", "CC_Base_R_Foot", "CC_Base_R_ToeBase",
        "CC_Base_L_Upperarm", "CC_Base_L_Forearm", "CC_Base_L_Hand", "CC_Base_L_Mid1",
        "CC_Base_R_Upperarm", "CC_Base_R_Forearm", "CC_Base_R_Hand", "CC_Base_R_Mid1",
        "CC_Base_NeckTwist01", "CC_Base_Head"}},
  };
  return maps;
}

Result<JointMap> find_joint_map(const BvhMotion& motion) {
  for (const JointMap& map : builtin_joint_maps()) {
    bool all = true;
    for (const auto& name : map.joints) all = all && motion.find_joint(name) >= 0;
    if (all) return map;
  }
  JointMap map = *match_names(motion);
  std::string missing;
  for (int lm = 0; lm < JointMap::kCount; ++lm) {
    if (required(lm) && map.joints[lm].empty()) {
      missing += (missing.empty() ? "" : ", ") + std::string(kLandmarkNames[lm]);
    }
  }
  if (!missing.empty()) {
    return make_error(ErrorCode::kNotFound,
                      "cannot map the BVH skeleton onto the body model: no joint found for {} "
                      "(joint names follow no known convention: CMU, CC_Base, Hips/LeftUpLeg/"
                      "LeftArm, UpperArm_L ...)",
                      missing);
  }
  return map;
}

Result<RetargetResult> retarget(const BvhMotion& motion, BodyModel* model,
                                const RetargetOptions& o) {
  if (motion.frame_count() < 1) {
    return make_error(ErrorCode::kInvalidArgument, "the motion has no frames to retarget");
  }
  if (!(o.fps >= 0) || o.fps > 1000 || o.first_frame < 0 || o.max_frames < 0) {
    return make_error(ErrorCode::kInvalidArgument,
                      "retarget options out of range (fps {}, first frame {}, max frames {})", o.fps,
                      o.first_frame, o.max_frames);
  }
  RetargetResult out;
  if (o.map) {
    for (int lm = 0; lm < JointMap::kCount; ++lm) {
      const std::string& name = o.map->joints[lm];
      if ((required(lm) || !name.empty()) && motion.find_joint(name) < 0) {
        return make_error(ErrorCode::kNotFound, "joint map '{}': the BVH has no joint '{}' for {}",
                          o.map->name, name, kLandmarkNames[lm]);
      }
    }
    out.map = *o.map;
  } else {
    FVV_ASSIGN_OR_RETURN(out.map, find_joint_map(motion));
  }
  out.fps = o.fps > 0 ? o.fps : motion.fps();
  Sampler sampler(motion, out.map);
  FVV_ASSIGN_OR_RETURN(const BvhMotion rest, rest_motion(motion));
  std::vector<Eigen::Isometry3d> rest_tf;
  rest.world_transforms(0, &rest_tf);
  const BvhSample rest_sample = sampler.from_transforms(rest_tf);

  // The model's frame at the BVH rest pose: right along the hip line, up +Z. A skeleton whose
  // hips coincide there (a file without OFFSETs) has no such frame: every number would be NaN.
  if ((rest_sample.p[L::kRHip] - rest_sample.p[L::kLHip]).norm() < 1e-3 ||
      (rest_sample.has[L::kHead] &&
       (rest_sample.p[L::kHead] - 0.5 * (rest_sample.p[L::kLHip] + rest_sample.p[L::kRHip])).norm() < 1e-3)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "the skeleton's rest pose has its hips, or its head and hips, at one point "
                      "(OFFSETs of zero?): there is no body to fit");
  }
  const Eigen::Matrix3d align = frame_from_x_and_up(
      rest_sample.p[L::kRHip] - rest_sample.p[L::kLHip], Eigen::Vector3d::UnitZ());
  double foot_rest_pitch[2] = {0, 0};
  for (int side = 0; side < 2; ++side) {
    const int ankle = side ? L::kRAnkle : L::kLAnkle, toe = side ? L::kRToe : L::kLToe;
    if (!rest_sample.has[toe]) continue;
    const Eigen::Vector3d d = align.transpose() * (rest_sample.p[toe] - rest_sample.p[ankle]);
    foot_rest_pitch[side] = std::atan2(d.z(), d.y());
  }

  // Output samples.
  // In doubles first: a long clip at a high rate overflowed the int, and a short file can claim
  // hours (Frame Time 3600 s, 10^7 frames with no channels) — 10^6 samples at most.
  const double total_d = std::max(1.0, std::floor(motion.duration_s() * out.fps + 1e-9));
  const double first_d = std::min<double>(o.first_frame, total_d - 1);
  const double count_d = o.max_frames > 0 ? std::min<double>(o.max_frames, total_d - first_d) : total_d - first_d;
  if (!(count_d <= kMaxRetargetSamples)) {
    return make_error(ErrorCode::kOutOfRange,
                      "the motion is {:.0f} s long: {:.0f} samples at {} fps, more than {}; take a "
                      "part (--frames) or a lower rate (--fps)",
                      motion.duration_s(), count_d, out.fps, kMaxRetargetSamples);
  }
  const int first = static_cast<int>(first_d);
  const int count = static_cast<int>(count_d);
  std::vector<BvhSample> samples(count);
  for (int k = 0; k < count; ++k) samples[k] = sampler.at_time((first + k) / out.fps);

  // Shape: bone lengths and widths from the median BVH distances.
  if (o.fit_shape) {
    auto dist = [&](int a, int b) {
      std::vector<double> d;
      for (size_t k = 0; k < samples.size(); k += std::max<size_t>(1, samples.size() / 200)) {
        d.push_back((samples[k].p[a] - samples[k].p[b]).norm());
      }
      return median(d);
    };
    Shape shape;
    BodyModel generic = *model;
    generic.set_shape(Shape());
    auto ratio = [](double measured, double generic_len, double lo, double hi) {
      return generic_len > 0 ? std::clamp(measured / generic_len, lo, hi) : 1.0;
    };
    for (int l = 0; l < kNumLimbs; ++l) {
      const int root = limb_root_landmark(l);
      const int upper = BodyModel::limb_upper_segment(l);
      shape.bone_scale[upper] =
          ratio(dist(root, root + 1), generic.limb_upper_length(l), 0.5, 1.6);
      shape.bone_scale[upper + 1] =
          ratio(dist(root + 1, root + 2), generic.limb_lower_length(l), 0.5, 1.6);
    }
    const double hip_w = ratio(dist(L::kLHip, L::kRHip),
                               (generic.joint_offset(joint::kRHip) - generic.joint_offset(joint::kLHip)).norm(),
                               0.7, 1.4);
    const double sh_w = ratio(dist(L::kLShoulder, L::kRShoulder),
                              (generic.joint_offset(joint::kRShoulder) -
                               generic.joint_offset(joint::kLShoulder)).norm(),
                              0.7, 1.4);
    shape.bezier[seg::kPelvis][0] = {hip_w, hip_w, hip_w, hip_w};
    shape.bezier[seg::kUpperTrunk][0] = {sh_w, sh_w, sh_w, sh_w};
    // Trunk height: hip centre to the middle of the shoulders (the arms hang from there).
    std::vector<double> trunk;
    for (size_t k = 0; k < samples.size(); k += std::max<size_t>(1, samples.size() / 200)) {
      const auto& s = samples[k];
      trunk.push_back((0.5 * (s.p[L::kLShoulder] + s.p[L::kRShoulder]) -
                       0.5 * (s.p[L::kLHip] + s.p[L::kRHip])).norm());
    }
    JointPositions gj;
    generic.joint_positions(generic.rest_pose(), &gj);
    const double generic_trunk = (0.5 * (gj[joint::kLShoulder] + gj[joint::kRShoulder]) -
                                  0.5 * (gj[joint::kLHip] + gj[joint::kRHip])).norm();
    const double t = ratio(median(trunk), generic_trunk, 0.6, 1.5);
    for (int s : {seg::kPelvis, seg::kLowerTrunk, seg::kUpperTrunk}) shape.bone_scale[s] = t;
    model->set_shape(shape);
  }
  out.shape = model->shape();
  const BodyModel& m = *model;

  const Eigen::Vector3d hip_centre_offset =
      0.5 * (m.joint_offset(joint::kLHip) + m.joint_offset(joint::kRHip));
  const Eigen::Matrix3d pelvis_rest_inv = rest_sample.pelvis_R.transpose();
  const Eigen::Matrix3d head_rest_inv = rest_sample.head_R.transpose();

  std::array<double, kNumJoints> err_sum{}, err_max{};
  std::array<int, kNumJoints> err_n{};
  // Solves one sample; head_reach gets the distance from the model neck to the BVH head.
  auto solve = [&](const BvhSample& s, double* head_reach_m) {
    Pose pose = m.rest_pose();
    const Eigen::Vector3d hip_c = 0.5 * (s.p[L::kLHip] + s.p[L::kRHip]);
    // Pelvis: the BVH root's tilt, turned so that its right axis lies on the hip line.
    const Eigen::Matrix3d pelvis_guess = s.pelvis_R * pelvis_rest_inv * align;
    const Eigen::Matrix3d R_pelvis =
        frame_from_x_and_up(s.p[L::kRHip] - s.p[L::kLHip], pelvis_guess.col(2));
    const Eigen::Vector3d root = hip_c - R_pelvis * hip_centre_offset;
    for (int k = 0; k < 3; ++k) pose[param::kRootTx + k] = root[k];
    set_euler(&pose, param::kRootRx, R_pelvis);

    // Trunk: upper trunk from the shoulder line and the neck, the bend shared with the lower trunk.
    const Eigen::Matrix3d R_upper =
        frame_from_x_and_up(s.p[L::kRShoulder] - s.p[L::kLShoulder], s.p[L::kNeck] - hip_c);
    Eigen::Matrix3d R_lower = slerp(R_pelvis, R_upper, 0.5);
    // Aim the chain at the BVH shoulders by turning the lower trunk about the lumbar joint.
    const Eigen::Vector3d lumbar = root + R_pelvis * m.joint_offset(joint::kLumbar);
    const Eigen::Vector3d shoulders_model =
        lumbar + R_lower * m.joint_offset(joint::kThorax) +
        R_upper * (0.5 * (m.joint_offset(joint::kLShoulder) + m.joint_offset(joint::kRShoulder)));
    const Eigen::Vector3d want = 0.5 * (s.p[L::kLShoulder] + s.p[L::kRShoulder]) - lumbar;
    const Eigen::Vector3d have = shoulders_model - lumbar;
    if (want.norm() > 1e-6 && have.norm() > 1e-6) {
      R_lower = minimal_rotation(have.normalized(), want.normalized()) * R_lower;
    }
    set_euler(&pose, param::kLowerTrunk, R_pelvis.transpose() * R_lower);
    set_euler(&pose, param::kUpperTrunk, R_lower.transpose() * R_upper);
    // Head: the BVH head's rotation relative to its rest pose for the twist, then turned
    // about the neck so the model's head joint points at the BVH head.
    Eigen::Matrix3d R_head = s.head_R * head_rest_inv * align;
    const Eigen::Vector3d neck_world = lumbar + R_lower * m.joint_offset(joint::kThorax) +
                                       R_upper * m.joint_offset(joint::kNeck);
    const Eigen::Vector3d head_have = R_head * m.joint_offset(joint::kHead);
    const Eigen::Vector3d head_want = s.p[L::kHead] - neck_world;
    if (head_want.norm() > 1e-6) {
      R_head = minimal_rotation(head_have.normalized(), head_want.normalized()) * R_head;
    }
    set_euler(&pose, param::kNeck, R_upper.transpose() * R_head);
    *head_reach_m = head_want.norm();

    // Limbs: the tip on the BVH wrist/ankle, the swivel towards the BVH elbow/knee.
    SegmentTransforms T;
    m.segment_transforms(pose, &T);
    for (int l = 0; l < kNumLimbs; ++l) {
      const int root_lm = limb_root_landmark(l);
      const LimbParams lp = m.limb_params_from_world(l, T[BodyModel::limb_parent_segment(l)],
                                                     s.p[root_lm + 2], s.p[root_lm + 1]);
      const int off = BodyModel::limb_param_offset(l);
      for (int k = 0; k < 3; ++k) pose[off + k] = lp.tip[k];
      pose[off + 3] = lp.swivel;
    }
    // Hands and feet: the hinge that points them at the BVH hand end / toe.
    m.segment_transforms(pose, &T);
    for (int side = 0; side < 2; ++side) {
      const int wrist = side ? L::kRWrist : L::kLWrist, hand_end = side ? L::kRHandEnd : L::kLHandEnd;
      if (s.has[hand_end]) {
        const Eigen::Vector3d d = T[side ? seg::kRForearm : seg::kLForearm].R.transpose() *
                                  (s.p[hand_end] - s.p[wrist]);
        pose[side ? param::kRHand : param::kLHand] =
            std::clamp(std::atan2(d.y(), -d.z()), -80 * kDeg, 80 * kDeg);
      }
      const int ankle = side ? L::kRAnkle : L::kLAnkle, toe = side ? L::kRToe : L::kLToe;
      if (s.has[toe]) {
        const Eigen::Vector3d d =
            T[side ? seg::kRShank : seg::kLShank].R.transpose() * (s.p[toe] - s.p[ankle]);
        pose[side ? param::kRFoot : param::kLFoot] =
            std::clamp(std::atan2(d.z(), d.y()) - foot_rest_pitch[side], -70 * kDeg, 70 * kDeg);
      }
    }
    return pose;
  };

  // The head joint sits at a fixed distance above the neck: fit the head length to the
  // BVH (a first pass over a subset of the samples), then solve every sample.
  if (o.fit_shape) {
    std::vector<double> reach;
    for (size_t k = 0; k < samples.size(); k += std::max<size_t>(1, samples.size() / 100)) {
      double r = 0;
      (void)solve(samples[k], &r);
      reach.push_back(r);
    }
    Shape shape = model->shape();
    const double generic_reach = (BodyModel::generic().joint_offset(joint::kHead)).norm();
    shape.bone_scale[seg::kHead] = std::clamp(median(reach) / generic_reach, 0.6, 1.4);
    model->set_shape(shape);
    out.shape = shape;
  }
  out.poses.reserve(samples.size());
  for (const BvhSample& s : samples) {
    double reach = 0;
    const Pose pose = solve(s, &reach);
    JointPositions jp;
    m.joint_positions(pose, &jp);
    for (int lm = 0; lm < JointMap::kCount; ++lm) {
      const int j = model_joint(lm);
      if (j < 0 || !s.has[lm]) continue;
      const double e = (jp[j] - s.p[lm]).norm();
      err_sum[j] += e;
      err_max[j] = std::max(err_max[j], e);
      ++err_n[j];
    }
    for (double v : pose) {
      if (!std::isfinite(v)) {
        return make_error(ErrorCode::kInvalidArgument,
                          "the fit of sample {} is not finite (a degenerate skeleton?)", out.poses.size());
      }
    }
    out.poses.push_back(pose);
  }
  double total_err = 0;
  int total_n = 0;
  for (int j = 0; j < kNumJoints; ++j) {
    if (!err_n[j]) continue;
    out.errors.push_back({std::string(joint_name(j)), err_sum[j] / err_n[j], err_max[j]});
    total_err += err_sum[j];
    total_n += err_n[j];
  }
  out.mean_error_m = total_n ? total_err / total_n : 0;
  return out;
}

Result<BvhMotion> model_motion_to_bvh(const BodyModel& model, std::span<const Pose> poses,
                                      double fps) {
  using motion::BvhJoint;
  using motion::ChannelType;
  if (!(fps > 0)) return make_error(ErrorCode::kInvalidArgument, "fps must be > 0, got {}", fps);
  std::vector<BvhJoint> joints;
  const std::vector<ChannelType> rot = {ChannelType::kZrotation, ChannelType::kYrotation,
                                        ChannelType::kXrotation};
  for (int s = 0; s < kNumSegments; ++s) {
    BvhJoint j;
    j.name = std::string(segment_name(s));
    j.parent = segment_parent(s);
    const int proximal = s < 4 ? s : s + 1;
    j.offset = s == seg::kPelvis ? Eigen::Vector3d::Zero() : model.joint_offset(proximal);
    j.channels = rot;
    if (s == seg::kPelvis) {
      j.channels.insert(j.channels.begin(), {ChannelType::kXposition, ChannelType::kYposition,
                                             ChannelType::kZposition});
    }
    joints.push_back(j);
  }
  // The base of the skull (the model's head joint), a joint without channels.
  {
    BvhJoint j;
    j.name = "skull";
    j.parent = seg::kHead;
    j.offset = model.joint_offset(joint::kHead);
    joints.push_back(j);
  }
  // End sites at the far end of the head, hands and feet (their bone axis times bone length).
  const std::array<std::pair<int, Eigen::Vector3d>, 5> ends = {{
      {kNumSegments, Eigen::Vector3d(0, 0, model.bone_length(seg::kHead)) -
                         model.joint_offset(joint::kHead)},  // top of the head, under "skull"
      {seg::kLHand, {0, 0, -model.bone_length(seg::kLHand)}},
      {seg::kRHand, {0, 0, -model.bone_length(seg::kRHand)}},
      {seg::kLFoot, {0, model.bone_length(seg::kLFoot), -0.06}},
      {seg::kRFoot, {0, model.bone_length(seg::kRFoot), -0.06}},
  }};
  for (const auto& [s, offset] : ends) {
    BvhJoint j;
    j.name = s == kNumSegments ? "head_End" : std::string(segment_name(s)) + "_End";
    j.parent = s;
    j.offset = offset;
    j.end_site = true;
    joints.push_back(j);
  }
  std::vector<double> values;
  values.reserve(poses.size() * (3 + 3 * kNumSegments));
  SegmentTransforms T;
  for (const Pose& pose : poses) {
    model.segment_transforms(pose, &T);
    for (int s = 0; s < kNumSegments; ++s) {
      const int p = segment_parent(s);
      const Eigen::Matrix3d R = p < 0 ? T[s].R : Eigen::Matrix3d(T[p].R.transpose() * T[s].R);
      if (p < 0) values.insert(values.end(), {T[s].t.x(), T[s].t.y(), T[s].t.z()});
      const Eigen::Vector3d e = euler_from_rotation(R) / kDeg;
      values.insert(values.end(), {e.z(), e.y(), e.x()});
    }
  }
  motion::BvhConvention convention;
  convention.metres_per_unit = 1.0;
  convention.up = motion::UpAxis::kZ;
  convention.root_position = motion::RootPositionMode::kAdd;
  return BvhMotion::create(std::move(joints), static_cast<int>(poses.size()), 1.0 / fps,
                           std::move(values), convention);
}

}  // namespace fvv::body
