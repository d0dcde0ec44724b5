// The life cycle the hardware camera backends (aravis, v4l2) share: a device opened and
// configured under device_mutex_, streaming started before the capture thread and stopped after
// it, the thread running the backend's run() while running_. The backend says how to open,
// start and stop its device and what a new take forgets (the pulses and frames of an earlier
// one, or of the preflight).
#pragma once

#include <atomic>
#include <mutex>
#include <thread>

#include "daemon/camera.h"

namespace fvv::daemon {

class StreamingCamera : public Camera {
 public:
  const DaemonConfig::Camera& config() const override { return config_; }
  // Opens and configures the device (the factories do, so that a wrong address, format or size
  // is an error before the take; also used to check a config before a take).
  Status open() {
    std::lock_guard lock(device_mutex_);
    if (is_open_locked()) close_locked();  // opened afresh, never twice over
    return open_locked();
  }
  // Opens the device if it is not open, starts streaming, forgets the last take
  // (begin_take), then runs run() on the capture thread. kInvalidArgument when started already.
  // A start that fails is tried again from a closed device, kStartAttempts in all (a GigE
  // camera's register write that times out on a busy network, a control channel the camera
  // dropped, a UVC STREAMON refused once): a take does not fail on one lost packet. A format,
  // size or setting the camera refuses (kUnsupported, kInvalidArgument, kOutOfRange) is not
  // tried again.
  Status start(FrameSink sink) override;
  static constexpr int kStartAttempts = 3;
  // Ends the capture thread (after its last sink call), then stops streaming; the device stays
  // open for the next take.
  void stop() override;

 protected:
  explicit StreamingCamera(const DaemonConfig::Camera& config) : config_(config) {}
  // A backend's destructor calls stop() (the thread runs the backend's run()).
  ~StreamingCamera() override = default;

  // Under device_mutex_.
  virtual bool is_open_locked() const = 0;
  virtual Status open_locked() = 0;
  virtual Status stream_on_locked() = 0;
  virtual void stream_off_locked() = 0;
  // Streaming off and the device closed (the next open_locked opens it afresh).
  virtual void close_locked() = 0;
  // Before the capture thread starts, outside device_mutex_.
  virtual void begin_take() = 0;
  // The capture thread: returns when running_ turns false.
  virtual void run() = 0;

  const DaemonConfig::Camera config_;
  mutable std::mutex device_mutex_;
  std::atomic<bool> running_{false};
  FrameSink sink_;

 private:
  std::thread thread_;
};

}  // namespace fvv::daemon
