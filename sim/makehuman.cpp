#include "sim/makehuman.h"

#include <algorithm>
#include <charconv>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "core/bvh.h"
#include "core/retarget.h"

namespace fvv::sim {
namespace {

namespace fs = std::filesystem;
using body::seg::kHead;
using body::seg::kLowerTrunk;
using body::seg::kPelvis;
using body::seg::kUpperTrunk;

// Metres, +Z up from MakeHuman's decimetres, +Y up: (x, y, z) -> 0.1 (x, -z, y).
Eigen::Vector3f to_world(float x, float y, float z) { return 0.1f * Eigen::Vector3f(x, -z, y); }

Result<std::string> slurp(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return make_error(ErrorCode::kNotFound, "{}: cannot open the file", path.string());
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Result<nlohmann::json> read_json(const fs::path& path) {
  FVV_ASSIGN_OR_RETURN(std::string text, slurp(path));
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    return make_error(ErrorCode::kParse, "{}: not valid JSON: {}", path.string(), e.what());
  }
}

// The model segment a MakeHuman bone moves with (-1: ignore the bone).
int segment_of_bone(const std::string& b) {
  auto side = [&](int left) {
    if (b.ends_with(".L")) return left;
    if (b.ends_with(".R")) return left + 3;
    return -1;
  };
  auto starts = [&](const char* p) { return b.rfind(p, 0) == 0; };
  if (b == "root" || starts("pelvis") || b == "spine05") return kPelvis;
  if (b == "spine04" || b == "spine03") return kLowerTrunk;
  if (b == "spine02" || b == "spine01" || starts("clavicle") || starts("shoulder01") ||
      starts("breast")) {
    return kUpperTrunk;
  }
  if (starts("upperarm")) return side(body::seg::kLUpperArm);
  if (starts("lowerarm")) return side(body::seg::kLForearm);
  if (starts("wrist") || starts("metacarpal") || starts("finger")) return side(body::seg::kLHand);
  if (starts("upperleg")) return side(body::seg::kLThigh);
  if (starts("lowerleg")) return side(body::seg::kLShank);
  if (starts("foot") || starts("toe")) return side(body::seg::kLFoot);
  // Neck and every face bone (jaw, eyes, tongue, lips, brows) move with the head.
  return kHead;
}

}  // namespace

Result<SkinnedActor> SkinnedActor::load_makehuman(const fs::path& folder) {
  SkinnedActor a;
  // --- mesh: the "body" group only.
  const fs::path obj_path = folder / "base.obj";
  FVV_ASSIGN_OR_RETURN(std::string obj, slurp(obj_path));
  std::vector<Eigen::Vector3f> all;
  std::istringstream in(obj);
  std::string line, group;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.rfind("v ", 0) == 0) {
      float x, y, z;
      if (std::sscanf(line.c_str() + 2, "%f %f %f", &x, &y, &z) != 3) {
        return make_error(ErrorCode::kParse, "{}:{}: bad vertex line", obj_path.string(), line_no);
      }
      all.push_back(to_world(x, y, z));
    } else if (line.rfind("g ", 0) == 0) {
      group = line.substr(2);
      while (!group.empty() && (group.back() == '\r' || group.back() == ' ')) group.pop_back();
    } else if (line.rfind("f ", 0) == 0 && group == "body") {
      std::istringstream fs_line(line.substr(2));
      std::vector<uint32_t> idx;
      std::string tok;
      while (fs_line >> tok) {
        uint32_t v = 0;
        auto [p, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), v);
        if (ec != std::errc() || v == 0) {
          return make_error(ErrorCode::kParse, "{}:{}: bad face index '{}'", obj_path.string(),
                            line_no, tok);
        }
        idx.push_back(v - 1);
      }
      for (size_t k = 2; k < idx.size(); ++k) a.triangles_.push_back({idx[0], idx[k - 1], idx[k]});
    }
  }
  if (a.triangles_.empty()) {
    return make_error(ErrorCode::kParse, "{}: no faces in group 'body'", obj_path.string());
  }
  uint32_t max_index = 0;
  for (const auto& t : a.triangles_) max_index = std::max({max_index, t[0], t[1], t[2]});
  if (max_index >= all.size()) {
    return make_error(ErrorCode::kParse, "{}: face index {} beyond the {} vertices",
                      obj_path.string(), max_index + 1, all.size());
  }
  // Stand the mesh on the floor (MakeHuman's origin is mid-body).
  float sole = std::numeric_limits<float>::max();
  for (uint32_t i = 0; i <= max_index; ++i) sole = std::min(sole, all[i].z());
  for (auto& p : all) p.z() -= sole;
  a.rest_.assign(all.begin(), all.begin() + max_index + 1);

  // --- skeleton: joint positions are the means of their helper vertices (all of base.obj).
  const fs::path skel_path = folder / "default.mhskel";
  FVV_ASSIGN_OR_RETURN(nlohmann::json skel, read_json(skel_path));
  std::map<std::string, Eigen::Vector3d> joint_pos;
  try {
    for (const auto& [name, verts] : skel.at("joints").items()) {
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      int n = 0;
      for (const auto& v : verts) {
        const size_t i = v.get<size_t>();
        if (i >= all.size()) {
          return make_error(ErrorCode::kParse, "{}: joint '{}' lists vertex {} of {}",
                            skel_path.string(), name, i, all.size());
        }
        sum += all[i].cast<double>();
        ++n;
      }
      if (n) joint_pos[name] = sum / n;
    }
  } catch (const nlohmann::json::exception& e) {
    return make_error(ErrorCode::kParse, "{}: unexpected structure: {}", skel_path.string(), e.what());
  }

  // The skeleton as a one-frame BVH (bone heads, zero rotations) for the retargeter.
  std::vector<motion::BvhJoint> joints;
  std::map<std::string, int> index;
  std::map<std::string, std::string> parent_of;
  try {
    const auto& bones = skel.at("bones");
    // Parents before children: repeat passes until every bone is placed.
    std::vector<std::string> pending;
    for (const auto& [name, b] : bones.items()) pending.push_back(name);
    for (int pass = 0; !pending.empty() && pass < 200; ++pass) {
      std::vector<std::string> later;
      for (const auto& name : pending) {
        const auto& b = bones.at(name);
        const std::string parent = b.at("parent").is_null() ? "" : b.at("parent").get<std::string>();
        if (!parent.empty() && !index.count(parent)) {
          later.push_back(name);
          continue;
        }
        const std::string head = b.at("head").get<std::string>();
        if (!joint_pos.count(head)) {
          return make_error(ErrorCode::kParse, "{}: bone '{}' has no joint '{}'", skel_path.string(),
                            name, head);
        }
        motion::BvhJoint j;
        j.name = name;
        j.parent = parent.empty() ? -1 : index[parent];
        const Eigen::Vector3d p = joint_pos[head];
        j.offset = parent.empty() ? p : Eigen::Vector3d(p - joint_pos[bones.at(parent).at("head").get<std::string>()]);
        j.channels = {motion::ChannelType::kZrotation, motion::ChannelType::kYrotation,
                      motion::ChannelType::kXrotation};
        index[name] = static_cast<int>(joints.size());
        joints.push_back(j);
      }
      pending = std::move(later);
    }
    if (!pending.empty()) {
      return make_error(ErrorCode::kParse, "{}: bone '{}' has a missing or cyclic parent",
                        skel_path.string(), pending.front());
    }
  } catch (const nlohmann::json::exception& e) {
    return make_error(ErrorCode::kParse, "{}: unexpected structure: {}", skel_path.string(), e.what());
  }
  const int channels = static_cast<int>(joints.size()) * 3;
  motion::BvhConvention conv;
  FVV_ASSIGN_OR_RETURN(motion::BvhMotion bvh,
                       motion::BvhMotion::create(joints, 1, 1.0 / 30, std::vector<double>(channels, 0.0), conv));
  body::JointMap map;
  map.name = "makehuman";
  map.joints = {"upperleg01.L", "lowerleg01.L", "foot.L", "toe3-1.L", "upperleg01.R",
                "lowerleg01.R", "foot.R", "toe3-1.R", "upperarm01.L", "lowerarm01.L",
                "wrist.L", "finger3-1.L", "upperarm01.R", "lowerarm01.R", "wrist.R",
                "finger3-1.R", "neck01", "head"};
  body::RetargetOptions ro;
  ro.map = map;
  FVV_ASSIGN_OR_RETURN(body::RetargetResult fit, body::retarget(bvh, &a.model_, ro));
  a.rest_pose_ = fit.poses.front();
  body::SegmentTransforms T;
  a.model_.segment_transforms(a.rest_pose_, &T);
  for (int s = 0; s < body::kNumSegments; ++s) {
    a.rest_inv_[s] = {T[s].R.transpose(), -T[s].R.transpose() * T[s].t};
  }

  // --- weights, merged per segment.
  const fs::path w_path = folder / "default_weights.mhw";
  FVV_ASSIGN_OR_RETURN(nlohmann::json wj, read_json(w_path));
  std::vector<std::array<float, body::kNumSegments>> acc(a.rest_.size());
  for (auto& x : acc) x.fill(0.0f);
  try {
    for (const auto& [bone, list] : wj.at("weights").items()) {
      const int s = segment_of_bone(bone);
      if (s < 0) continue;
      for (const auto& pair : list) {
        const size_t v = pair.at(0).get<size_t>();
        if (v < acc.size()) acc[v][s] += pair.at(1).get<float>();
      }
    }
  } catch (const nlohmann::json::exception& e) {
    return make_error(ErrorCode::kParse, "{}: unexpected structure: {}", w_path.string(), e.what());
  }
  a.weight_segment_.resize(a.rest_.size());
  a.weight_.resize(a.rest_.size());
  a.dominant_.resize(a.rest_.size());
  a.local_rest_.resize(a.rest_.size());
  for (size_t v = 0; v < a.rest_.size(); ++v) {
    std::array<int, body::kNumSegments> order;
    for (int s = 0; s < body::kNumSegments; ++s) order[s] = s;
    std::partial_sort(order.begin(), order.begin() + 4, order.end(),
                      [&](int x, int y) { return acc[v][x] > acc[v][y]; });
    float total = 0;
    for (int k = 0; k < 4; ++k) total += acc[v][order[k]];
    for (int k = 0; k < 4; ++k) {
      a.weight_segment_[v][k] = static_cast<uint8_t>(order[k]);
      // A vertex without weights (there should be none) follows the pelvis rigidly.
      a.weight_[v][k] = total > 0 ? acc[v][order[k]] / total : (k == 0 ? 1.0f : 0.0f);
    }
    if (total <= 0) a.weight_segment_[v][0] = kPelvis;
    a.dominant_[v] = a.weight_segment_[v][0];
    a.local_rest_[v] = (a.rest_inv_[a.dominant_[v]] * a.rest_[v].cast<double>()).cast<float>();
  }
  return a;
}

void SkinnedActor::posed_vertices(const body::Pose& pose, std::vector<Eigen::Vector3f>* out) const {
  body::SegmentTransforms T;
  model_.segment_transforms(pose, &T);
  std::array<Eigen::Matrix3f, body::kNumSegments> R;
  std::array<Eigen::Vector3f, body::kNumSegments> t;
  for (int s = 0; s < body::kNumSegments; ++s) {
    const body::RigidTransform M = T[s] * rest_inv_[s];
    R[s] = M.R.cast<float>();
    t[s] = M.t.cast<float>();
  }
  out->resize(rest_.size());
  for (size_t v = 0; v < rest_.size(); ++v) {
    Eigen::Vector3f p = Eigen::Vector3f::Zero();
    for (int k = 0; k < 4; ++k) {
      const float w = weight_[v][k];
      if (w == 0) continue;
      const int s = weight_segment_[v][k];
      p += w * (R[s] * rest_[v] + t[s]);
    }
    (*out)[v] = p;
  }
}

}  // namespace fvv::sim
