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
  // The body-model actor's mesh resolution (BodyModelOptions::resolution); 0: from the image
  // height, 0.6 (7,376 triangles) at 240 rows up to 1.0 (21,056) from 400 rows, about 1.5 px
  // per triangle edge. Ignored for the MakeHuman actor.
  double actor_resolution = 0;
  int msaa = 1;         // RenderOptions
  int supersample = 2;  // RenderOptions
  // The MakeHuman mesh as the actor (skinned on plan's model); null: the body model's own mesh.
  const SkinnedActor* makehuman = nullptr;
  // Called after every rendered instant (all cameras): done, total.
  std::function<void(int, int)> progress;
};

struct SessionWriteSummary {
  int cameras = 0;
  int take_frames = 0, background_frames = 0, calibration_frames = 0;
  double seconds = 0;          // wall time
  double played_seconds = 0;   // the take's duration when played back: instants / fps
  double images_per_second = 0;  // camera images rendered, exposed and written per second
  std::string gl_renderer;
  // Where the time went: rendering and true silhouettes on the GL thread, the sensor model on
  // the writer thread (in parallel with the next camera's rendering).
  double render_s = 0, expose_s = 0, silhouette_s = 0;
};

// `out` must not exist or be empty; its last component is the session id (an identifier).
Result<SessionWriteSummary> write_session(const TakePlan& plan, const std::filesystem::path& out,
                                          const SessionWriteOptions& options);

}  // namespace fvv::sim
