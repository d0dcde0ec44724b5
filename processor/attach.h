// A take recorded by the rig holds only the take's logs: the empty studio (background/) and the
// calibration targets (calibration/) are recorded by the same cameras as sessions of their own
// (`fvv rig record --session studio-bg --seconds 2`), once for a day's takes. attach_recordings
// makes them the take's: every camera's take log of the background session becomes
// SESSION/background/<camera>.frames, the calibration session's SESSION/calibration/, hard-linked
// (no copy: only whole logs are taken, which nothing rewrites) or copied across file systems. And it
// records the frame where the actor holds the initialization pose (SESSION/init.json), which
// `fvv track` and so `fvv process` take when no --init-frame is given.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "core/result.h"

namespace fvv::cli {

// SESSION/init.json: {"init_frame": N}, a take frame number (as `fvv export` numbers the take).
inline constexpr const char* kInitJsonName = "init.json";
// SESSION/attached.json: {"files": {"background/cam0.frames": {"from": PATH, "bytes": N}, ...}},
// the logs attach put there (a copy among them may be replaced by a later attach; a log not
// listed, with no other name, is a recording of the take's own and never is).
inline constexpr const char* kAttachedJsonName = "attached.json";

struct AttachOptions {
  std::filesystem::path background;   // a session whose take logs are the empty studio ("": none)
  std::filesystem::path calibration;  // a session whose take logs are the calibration targets
  std::optional<int> init_frame;      // the initialization pose's take frame
  bool force = false;                 // replace logs (or an init.json) the session already has
  bool lock = true;                   // hold SESSION's process lock (not when the caller does)
};

// Checks everything before it writes anything: each source session has a take log of every one
// of SESSION's cameras, of the same size and pixel format, holding frames; none is SESSION
// itself; SESSION has no such logs yet (unless force); the init frame is one of the take's.
// Errors name the camera or file and what to do. Returns a report ({"background": {"from",
// "cameras", "frames", "linked"}, "calibration": ..., "init_frame": N}).
Result<nlohmann::ordered_json> attach_recordings(const std::filesystem::path& session, const AttachOptions& o);

}  // namespace fvv::cli
