#include "core/poses_io.h"

#include <cmath>
#include <fstream>

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"

namespace fvv {

void PoseRecord::compute_joints(const body::BodyModel& model) {
  body::JointPositions all;
  model.joint_positions(params, &all);
  const auto& eval = body::evaluation_joints();
  for (int i = 0; i < body::kNumEvaluationJoints; ++i) joints[i] = all[eval[i]];
}

std::string format_pose_record(const PoseRecord& r) {
  nlohmann::ordered_json j;
  j["frame"] = r.frame;
  j["trigger"] = r.trigger;
  j["time_s"] = r.time_s;
  j["params"] = r.params;
  nlohmann::ordered_json joints = nlohmann::ordered_json::object();
  const auto& eval = body::evaluation_joints();
  for (int i = 0; i < body::kNumEvaluationJoints; ++i) {
    joints[std::string(body::joint_name(eval[i]))] = {r.joints[i].x(), r.joints[i].y(),
                                                      r.joints[i].z()};
  }
  j["joints"] = joints;
  j["energy"] = r.energy ? nlohmann::ordered_json(*r.energy) : nlohmann::ordered_json(nullptr);
  return j.dump();
}

namespace {

// The first parameter or joint of `r` beyond the bounds (core/poses_io.h), as the reader names
// it ("key 'params[5]': ..."), or "" when there is none: one check for reader and writer.
std::string value_problem(const PoseRecord& r) {
  for (int p = 0; p < body::kNumPoseParams; ++p) {
    // Metres for the root's position (a studio is a few metres across), radians or metres
    // for the rest (a heading unwound over many turns stays far below the bound).
    const bool root = p <= body::param::kRootTz;
    const double bound = root ? kMaxPoseMetres : kMaxPoseAngle;
    if (!(std::abs(r.params[p]) <= bound)) {
      return fmt::format("key 'params[{}]': {} is beyond +-{} ({})", p, r.params[p], bound,
                         root ? "metres: the root's position" : "radians or metres");
    }
  }
  const auto& eval = body::evaluation_joints();
  for (int i = 0; i < body::kNumEvaluationJoints; ++i) {
    if (!(r.joints[i].cwiseAbs().maxCoeff() <= kMaxPoseMetres)) {
      return fmt::format("key 'joints.{}': beyond +-{} m", body::joint_name(eval[i]), kMaxPoseMetres);
    }
  }
  return {};
}

}  // namespace

Status write_poses_jsonl(std::span<const PoseRecord> records, const std::filesystem::path& path) {
  // What the reader refuses is not written (a file no later stage could read).
  for (std::size_t k = 0; k < records.size(); ++k) {
    const PoseRecord& r = records[k];
    auto bad = [&](const std::string& what) {
      return make_error(ErrorCode::kInvalidArgument, "{}: record {} (frame {}): {}", path.string(), k, r.frame, what);
    };
    if (r.frame < 0 || r.frame > kMaxPoseFrame) return bad(fmt::format("frame outside 0..{}", kMaxPoseFrame));
    if (k > 0 && r.frame <= records[k - 1].frame) {
      return bad(fmt::format("after frame {}: the frames must increase, each once", records[k - 1].frame));
    }
    if (const std::string problem = value_problem(r); !problem.empty()) return bad(problem);
  }
  std::string text;
  for (const auto& r : records) text += format_pose_record(r) + "\n";
  return write_file_atomically(path, text);
}

Result<std::vector<PoseRecord>> read_poses_jsonl(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) return make_error(ErrorCode::kNotFound, "{}: cannot open the poses file", path.string());
  std::vector<PoseRecord> out;
  std::string line;
  int line_no = 0, last_line = 0;
  const auto& eval = body::evaluation_joints();
  while (std::getline(in, line)) {
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    auto bad = [&](const std::string& what) {
      return make_error(ErrorCode::kParse, "{}:{}: {}", path.string(), line_no, what);
    };
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(line);
    } catch (const nlohmann::json::exception& e) {
      return bad(std::string("not valid JSON: ") + e.what());
    }
    if (!j.is_object()) return bad("expected a JSON object per line");
    PoseRecord r;
    try {
      if (!j.contains("frame") || !j["frame"].is_number_integer() || j["frame"].get<std::int64_t>() < 0 ||
          j["frame"].get<std::int64_t>() > kMaxPoseFrame) {
        return bad(fmt::format("key 'frame': expected an integer in 0..{}", kMaxPoseFrame));
      }
      r.frame = j["frame"].get<int>();
      if (j.contains("trigger")) {
        if (!j["trigger"].is_number_unsigned()) return bad("key 'trigger': expected a non-negative integer");
        r.trigger = j["trigger"].get<uint64_t>();
      }
      if (j.contains("time_s")) {
        if (!j["time_s"].is_number()) return bad("key 'time_s': expected a number");
        r.time_s = j["time_s"].get<double>();
      }
      if (!j.contains("params") || !j["params"].is_array() ||
          j["params"].size() != body::kNumPoseParams) {
        return bad("key 'params': expected an array of 35 numbers");
      }
      for (int p = 0; p < body::kNumPoseParams; ++p) {
        if (!j["params"][p].is_number()) return bad(fmt::format("key 'params[{}]': not a number", p));
        r.params[p] = j["params"][p].get<double>();
      }
      if (!j.contains("joints") || !j["joints"].is_object()) return bad("key 'joints': expected an object");
      for (int i = 0; i < body::kNumEvaluationJoints; ++i) {
        const std::string name(body::joint_name(eval[i]));
        const auto& v = j["joints"].contains(name) ? j["joints"][name] : nlohmann::json();
        if (!v.is_array() || v.size() != 3 || !v[0].is_number() || !v[1].is_number() ||
            !v[2].is_number()) {
          return bad("key 'joints." + name + "': expected [x, y, z]");
        }
        r.joints[i] = {v[0].get<double>(), v[1].get<double>(), v[2].get<double>()};
      }
      if (j.contains("energy") && !j["energy"].is_null()) {
        if (!j["energy"].is_number()) return bad("key 'energy': expected a number or null");
        r.energy = j["energy"].get<double>();
      }
    } catch (const nlohmann::json::exception& e) {
      return bad(e.what());
    }
    if (const std::string problem = value_problem(r); !problem.empty()) return bad(problem);
    // In time order, each frame once: a file played backwards, or frames repeated, is not a take.
    if (!out.empty() && r.frame <= out.back().frame) {
      return bad(fmt::format("frame {} after frame {} (line {}): the frames must increase, each once",
                             r.frame, out.back().frame, last_line));
    }
    last_line = line_no;
    out.push_back(r);
  }
  return out;
}

}  // namespace fvv
