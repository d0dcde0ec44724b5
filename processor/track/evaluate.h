// `fvv eval track SESSION`: the tracker's poses.jsonl against the simulator's truth/poses.jsonl,
// joint by joint (the 15 evaluation joints, world metres), reported in millimetres: mean and
// 95th percentile per joint and overall, mean and maximum per frame, and a PNG plot of the
// per-frame mean and maximum error over time.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/body_model.h"
#include "core/result.h"

namespace fvv::track {

struct ErrorStats {
  double mean_mm = 0, p95_mm = 0, max_mm = 0;
};

struct TrackEvaluation {
  int frames = 0;        // frames present in both files
  int truth_frames = 0;  // frames of truth/poses.jsonl
  ErrorStats all;  // over every joint of every frame
  std::array<ErrorStats, body::kNumEvaluationJoints> per_joint;
  struct Frame {
    int frame = 0;
    double mean_mm = 0, max_mm = 0;
  };
  std::vector<Frame> per_frame;
  int worst_frame = 0;  // the frame with the largest joint error
  std::filesystem::path plot;
};

// Errors: kNotFound naming the missing file (poses.jsonl: run `fvv track` first; truth/: only
// simulated sessions have ground truth), kParse from the readers, kInvalidArgument when no frame
// is in both. Writes the plot to `plot` (kIo when it cannot be written).
Result<TrackEvaluation> evaluate_track(const std::filesystem::path& session,
                                       const std::filesystem::path& plot);

nlohmann::json to_json(const TrackEvaluation& evaluation);

}  // namespace fvv::track
