#include "daemon/streaming_camera.h"

namespace fvv::daemon {

Status StreamingCamera::start(FrameSink sink) {
  if (running_) {
    return make_error(ErrorCode::kInvalidArgument, "camera '{}': already started", config_.id);
  }
  {
    std::lock_guard lock(device_mutex_);
    if (!is_open_locked()) FVV_TRY(open_locked());
    FVV_TRY(stream_on_locked());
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
