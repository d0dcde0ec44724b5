// `fvv track SESSION` as a library call: reads calibration.json and the silhouettes, initializes
// on the initialization frame, tracks forward to the last frame and backward to the first, then
// tracks the frames after the initialization frame again in further passes (options.passes), and
// writes SESSION/poses.jsonl (ARCHITECTURE.md schema, with the fit's energy) and
// SESSION/motion.bvh (body::model_motion_to_bvh of the fitted model, metres, +Z up), and the
// fitted shape as SESSION/shape.json (core/fv_package.h, docs/formats.md).
//
// Silhouettes (SilhouetteSource): SESSION/silhouettes/<cam>.frames, the output of `fvv
// silhouettes`, or the simulator's SESSION/truth/masks/<cam>.frames; both are mask1 frame logs
// with one frame per camera-log frame. kAuto takes silhouettes/ when every camera has it, else
// truth/masks.
//
// The initialization frame (section 5.2: the actor holds the initialization pose) comes from
// options.init_frame or, when that is -1, from truth/actor.json's "init_frame" (simulated
// sessions); with neither, kInvalidArgument says to pass --init-frame.
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/mask.h"
#include "core/result.h"
#include "core/session.h"
#include "processor/track/tracker.h"

namespace fvv::track {

enum class MaskSource { kAuto, kSilhouettes, kTruth };
// "auto", "silhouettes", "truth".
Result<MaskSource> parse_mask_source(std::string_view name);

// The per-camera silhouette logs of a session, frame by frame, in calibration.json's camera order.
class SilhouetteSource {
 public:
  // kNotFound naming the camera and file when a log is missing; kCorrupt when a log is not mask1
  // of the camera's size. The frames are the trigger indices that every camera's log holds, in
  // order (a warning names the cameras when the logs differ: only the common pulses are tracked).
  static Result<SilhouetteSource> open(const Session& session,
                                       const std::vector<Camera>& cameras, MaskSource source);
  std::size_t frame_count() const { return frames_; }
  // The masks of frame i, one per camera, all of one pulse. kOutOfRange past the end; read
  // errors as FrameLogReader.
  Status read(std::size_t i, std::vector<BitMask>* out) const;
  // Trigger index of frame i.
  std::uint64_t trigger(std::size_t i) const;
  // The frame that holds `trigger`, if every camera has it.
  std::optional<std::size_t> frame_of_trigger(std::uint64_t trigger) const;
  const std::string& folder_name() const { return folder_name_; }  // "silhouettes" or "truth/masks"

 private:
  std::vector<std::unique_ptr<FrameLogReader>> logs_;
  std::vector<std::uint64_t> triggers_;         // of each frame, increasing
  std::vector<std::vector<std::size_t>> rows_;  // [frame][camera]: the record in that log
  std::size_t frames_ = 0;
  std::string folder_name_;
};

inline constexpr int kMaxPasses = 20;  // SessionTrackOptions::passes
inline constexpr int kMaxBridge = 3;   // SessionTrackOptions::bridge

struct SessionTrackOptions {
  TrackOptions track;
  MaskSource masks = MaskSource::kAuto;
  int init_frame = -1;  // -1: truth/actor.json
  int max_frames = 0;   // 0: every frame; else at most this many after the initialization frame
  // Tracking passes over the frames after the initialization frame (1..kMaxPasses). The first goes
  // forward from the initialization frame (and then backward from it to frame 0), frame by frame
  // from the last fit: real time, but a limb lost in one frame stays lost until the silhouettes
  // lead it back. Each further pass tracks the same frames again in the other time direction,
  // from the other end, keeping for every frame the lower-energy fit and going on from it; they
  // stop early when a pass improves no frame. docs/tracking.md, "Passes".
  int passes = 6;
  // After the passes, every frame but the first, the last and the initialization frame is
  // fitted again from the poses interpolated between its neighbours' fits, the lower energy
  // kept: for bridge n, from each place it takes among the n frames between two kept fits (1, 2
  // and 3 frames for 3: 6 fits a frame). 0: off. docs/tracking.md, "Bridge".
  int bridge = 1;
};

struct SessionTrackSummary {
  int frames = 0;             // frames written to poses.jsonl
  int init_frame = 0;
  std::string masks;          // where the silhouettes came from
  double init_seconds = 0;    // initialization (shape and pose)
  double track_seconds = 0;   // every other frame, all passes
  double first_pass_seconds = 0;  // the first pass alone (what a live, causal tracker would take)
  double first_pass_seconds_per_frame = 0;
  int passes = 0;                 // passes run (fewer than asked when one improved nothing)
  std::vector<int> improved_per_pass;  // from the second pass on: frames whose fit it improved
  int bridged = 0;                // frames whose fit the bridge improved
  double bridge_seconds = 0;      // the bridge (part of track_seconds)
  double seconds_per_frame = 0;
  double frames_per_second = 0;
  std::int64_t evaluations = 0;
  double evaluations_per_second = 0;
  int lost_frames = 0;
  double mean_energy = 0;     // XOR pixels per frame, all cameras
  std::filesystem::path poses, bvh;
};

// `progress(done, total, frames_per_second)` after every frame.
Result<SessionTrackSummary> track_session(
    const std::filesystem::path& session, const SessionTrackOptions& options,
    const std::function<void(int, int, double)>& progress = {});

}  // namespace fvv::track
