#include "daemon/streaming_camera.h"

#include <chrono>

#include "core/log.h"

namespace fvv::daemon {

Status StreamingCamera::start(FrameSink sink) {
  if (running_) {
    return make_error(ErrorCode::kInvalidArgument, "camera '{}': already started", config_.id);
  }
  for (int attempt = 1;; ++attempt) {
    Status s;
    {
      std::lock_guard lock(device_mutex_);
      if (!is_open_locked()) s = open_locked();
      if (s.ok()) s = stream_on_locked();
      if (s.ok()) break;
      close_locked();
    }
    // A format, size or setting the camera refuses is refused the next time too.
    const ErrorCode code = s.error().code;
    if (code == ErrorCode::kUnsupported || code == ErrorCode::kInvalidArgument ||
        code == ErrorCode::kOutOfRange) {
      return s;
    }
    if (attempt == kStartAttempts) {
      return make_error(code, "{} ({} tries)", s.error().message, kStartAttempts);
    }
    spdlog::warn("camera '{}': {}; trying again ({} of {})", config_.id, s.error().message,
                 attempt + 1, kStartAttempts);
    std::this_thread::sleep_for(std::chrono::milliseconds(250 * attempt));
  }
  begin_take();
  sink_ = std::move(sink);
  running_ = true;
  thread_ = std::thread([this] { run(); });
  return {};
}

void StreamingCamera::stop() {
  running_ = false;
  if (thread_.joinable()) thread_.join();
  std::lock_guard lock(device_mutex_);
  stream_off_locked();
}

}  // namespace fvv::daemon
