// poses.jsonl: the tracker's output and the simulator's ground truth share it (ARCHITECTURE.md):
// one JSON object per line,
//   {"frame": k, "trigger": n, "time_s": t, "params": [35 numbers],
//    "joints": {"pelvis": [x, y, z], ...}, "energy": e}
// with the 15 evaluation joints in world metres. "energy" is null where there is none (ground
// truth). Extra keys are allowed and ignored by the reader.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/body_model.h"
#include "core/result.h"

namespace fvv {

struct PoseRecord {
  int frame = 0;              // frame number in the camera frame logs
  uint64_t trigger = 0;       // trigger pulse index
  double time_s = 0;          // seconds since the first frame of the take
  body::Pose params{};        // the 35 pose parameters
  // The evaluation joints (body::evaluation_joints() order), world metres.
  std::array<Eigen::Vector3d, body::kNumEvaluationJoints> joints;
  std::optional<double> energy;  // silhouette XOR energy of the fit (tracker output only)

  // Fills `joints` from `params` with the model's forward kinematics.
  void compute_joints(const body::BodyModel& model);
};

// What the reader accepts: frame numbers up to kMaxPoseFrame (a day at 1,000 fps), the root's
// position and every joint within kMaxPoseMetres of the origin, every other parameter (angles,
// limb tips relative to their joints) within kMaxPoseAngle.
inline constexpr std::int64_t kMaxPoseFrame = 86'400'000;
inline constexpr double kMaxPoseMetres = 100.0;
inline constexpr double kMaxPoseAngle = 1000.0;

// One JSON line (no newline).
std::string format_pose_record(const PoseRecord& record);
// Writes all records atomically (temporary file + rename); kInvalidArgument, writing nothing, for
// records the reader would refuse (frames not increasing, values beyond the bounds above).
Status write_poses_jsonl(std::span<const PoseRecord> records, const std::filesystem::path& path);
// Reads every line; kParse naming the file, the line and the key on malformed input, on a value
// beyond the bounds above, and on frames that do not increase (each frame once, in time order).
Result<std::vector<PoseRecord>> read_poses_jsonl(const std::filesystem::path& path);

}  // namespace fvv
