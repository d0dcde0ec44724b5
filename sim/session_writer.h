// Renders a planned take into a complete session folder, in the same layout and frame-log format
// the capture daemon writes (ARCHITECTURE.md), plus the ground truth:
//
//   SESSION/session.json, calibration.json (the true cameras, colour gains included)
//   SESSION/<cam>.frames, background/<cam>.frames, calibration/<cam>.frames
//   SESSION/truth/poses.jsonl     35 parameters and evaluation joints per camera-log frame
//   SESSION/truth/masks/<cam>.frames  the actor's true silhouette per frame (mask1)
//   SESSION/truth/actor.json      the actor's true shape, look, timeline (initialization frame)
//   SESSION/truth/calibration_targets.json  board poses per calibration frame, the white frame
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <string>

#include "core/result.h"
#include "sim/makehuman.h"
#include "sim/sensor.h"
#include "sim/take.h"

namespace fvv::sim {

struct SessionWriteOptions {
  SensorOptions sensor;
  int supersample = 2;
  // The MakeHuman mesh as the actor (skinned on plan's model); null: the body model's own mesh.
  const SkinnedActor* makehuman = nullptr;
  // Called after every rendered instant (all cameras): done, total.
  std::function<void(int, int)> progress;
};

struct SessionWriteSummary {
  int cameras = 0;
  int take_frames = 0, background_frames = 0, calibration_frames = 0;
  double seconds = 0;          // wall time
  double images_per_second = 0;  // camera images rendered, exposed and written per second
  std::string gl_renderer;
  double render_s = 0, expose_s = 0, silhouette_s = 0;  // where the time went
};

// `out` must not exist or be empty; its last component is the session id (an identifier).
Result<SessionWriteSummary> write_session(const TakePlan& plan, const std::filesystem::path& out,
                                          const SessionWriteOptions& options);

}  // namespace fvv::sim
