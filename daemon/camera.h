// Camera backends of fvv-captured behind one interface, chosen by name from a registry ("sim"
// here; "aravis" and "v4l2" for hardware), so tests pick "sim" exactly the way a technician
// picks "aravis".
//
// A started camera delivers frames to one sink: the pixels (the configured format and size, rows
// tight) and the record's metadata (trigger pulse index, device timestamp, host arrival times,
// exposure, gain). The sink runs on the camera's own thread and must not block (the recorder
// copies into its buffer pool or counts a drop).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/daemon_config.h"
#include "core/frame_log.h"
#include "core/result.h"
#include "trigger/trigger.h"

namespace fvv::daemon {

using FrameSink = std::function<void(const FrameRecordMeta&, std::span<const std::uint8_t>)>;

struct CameraStats {
  std::uint64_t frames = 0;       // frames delivered to the sink
  std::uint64_t lost = 0;         // frames the camera or its transport lost (detected by frame id)
  std::uint64_t disconnects = 0;  // times the camera stopped answering (and was reopened)
};

class Camera {
 public:
  virtual ~Camera() = default;
  virtual const DaemonConfig::Camera& config() const = 0;
  virtual std::string serial() const = 0;
  // Starts streaming into `sink`. Device errors name the camera.
  virtual Status start(FrameSink sink) = 0;
  // Stops; returns after the last sink call.
  virtual void stop() = 0;
  virtual CameraStats stats() const = 0;
};

// A camera factory gets the camera's config and the host's trigger (for backends that are fed
// by it, like "sim"; hardware cameras see the pulse on their own input line).
using CameraFactory =
    std::function<Result<std::unique_ptr<Camera>>(const DaemonConfig::Camera&, trigger::Trigger*)>;

void register_camera(std::string name, CameraFactory factory);
// kNotFound naming the backends this build has.
Result<std::unique_ptr<Camera>> create_camera(const DaemonConfig::Camera& config,
                                              trigger::Trigger* trigger);
std::vector<std::string> camera_backends();

// The built-in "sim" camera: on every pulse of `trigger`, a moving test pattern (diagonal
// gradient, a bar that moves one column per frame) with the pulse index burnt in as a 64-bit
// bar code in the first row, so a reader can check each frame's identity. Mono8, RGB8 or Bayer.
namespace detail {
Result<std::unique_ptr<Camera>> make_sim_camera(const DaemonConfig::Camera& config,
                                                trigger::Trigger* trigger);
#ifdef FVV_HAVE_ARAVIS
// The built-in "aravis" camera (camera_aravis.cpp): opened and configured here, so a wrong
// address, format or size is an error before the take.
Result<std::unique_ptr<Camera>> make_aravis_camera(const DaemonConfig::Camera& config,
                                                   trigger::Trigger* trigger);
// The ArvCamera* behind an aravis camera (nullptr for another backend), for tests that drive
// Aravis' in-process fake camera.
void* aravis_native_camera(Camera& camera);
#endif
#ifdef FVV_HAVE_V4L2
// The built-in "v4l2" camera (camera_v4l2.cpp): opened and its format negotiated here.
Result<std::unique_ptr<Camera>> make_v4l2_camera(const DaemonConfig::Camera& config,
                                                 trigger::Trigger* trigger);
#endif
}  // namespace detail

// The pulse index that make_sim_camera burnt into row 0 of a frame of `width` pixels and
// `bytes_per_pixel` (1 or 3); -1 when the code is not there (a corrupt or foreign frame).
std::int64_t read_burnt_in_index(std::span<const std::uint8_t> frame, int width,
                                 int bytes_per_pixel);

}  // namespace fvv::daemon
