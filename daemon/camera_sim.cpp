// The "sim" camera backend: a test-pattern camera fed by the host's trigger (camera.h).
#include <time.h>

#include "core/clock.h"
#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>

#include "core/frame_log.h"
#include "core/pixel_format.h"
#include "core/session.h"
#include "daemon/camera.h"

namespace fvv::daemon {
namespace {

constexpr int kCodeBits = 64;


class SimCamera final : public Camera {
 public:
  SimCamera(const DaemonConfig::Camera& config, trigger::Trigger* trigger)
      : config_(config), trigger_(trigger), bpp_(fvv::bytes_per_pixel(config.pixel_format)) {
    const int w = config_.width, h = config_.height;
    base_.resize(static_cast<size_t>(w) * h * bpp_);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        for (int c = 0; c < bpp_; ++c) {
          base_[(static_cast<size_t>(y) * w + x) * bpp_ + c] =
              static_cast<std::uint8_t>((x * 255 / std::max(1, w - 1) + y * 128 / std::max(1, h - 1) + 40 * c) & 0xff);
        }
      }
    }
    // The device clock: its own epoch, like a camera's.
    device_offset_ns_ = 1'000'000'000LL * (1000 + static_cast<std::int64_t>(std::hash<std::string>{}(config_.id) % 1000));
    trigger_->subscribe([this](const trigger::Pulse& p) { on_pulse(p); });
  }
  ~SimCamera() override { stop(); }

  const DaemonConfig::Camera& config() const override { return config_; }
  std::string serial() const override { return "SIM-" + config_.id; }

  Status start(FrameSink sink) override {
    std::lock_guard lock(mutex_);
    if (running_) return make_error(ErrorCode::kInvalidArgument, "camera '{}': already started", config_.id);
    sink_ = std::move(sink);
    running_ = true;
    thread_ = std::thread([this] { run(); });
    return {};
  }

  void stop() override {
    {
      std::lock_guard lock(mutex_);
      if (!running_) return;
      running_ = false;
      ready_.notify_one();
    }
    if (thread_.joinable()) thread_.join();
  }

  CameraStats stats() const override {
    std::lock_guard lock(mutex_);
    return stats_;
  }

 private:
  void on_pulse(const trigger::Pulse& p) {
    std::lock_guard lock(mutex_);
    if (!running_) return;
    // A camera that cannot keep up loses frames, like a sensor whose trigger comes too soon:
    // once a quarter of a second of pulses (at least 8) waits, as a real camera's stream
    // buffers hold (aravis: 16). It was 4 pulses, 20 ms at 200 Hz: one scheduling stall of
    // a loaded test machine (under a sanitizer) lost a frame there.
    if (pending_.size() >= queue_pulses_) {
      ++stats_.lost;
      return;
    }
    pending_.push_back(p);
    ready_.notify_one();
  }

  void run() {
    std::vector<std::uint8_t> frame(base_.size());
    const int w = config_.width;
    const int bit_w = std::max(1, w / kCodeBits);
    for (;;) {
      trigger::Pulse p;
      {
        std::unique_lock lock(mutex_);
        ready_.wait(lock, [&] { return !pending_.empty() || !running_; });
        if (!running_) return;
        p = pending_.front();
        pending_.pop_front();
      }
      if (playback_) {
        // The simulated studio: this camera's take frames of the session, looping.
        Status st = playback_->read_bytes(p.index % playback_->frame_count(), &frame);
        if (!st.ok() || frame.size() != base_.size()) {
          std::lock_guard lock(mutex_);
          ++stats_.lost;
          continue;
        }
        deliver(p, frame);
        continue;
      }
      std::copy(base_.begin(), base_.end(), frame.begin());
      // A bright bar moving one column per pulse.
      const int bar = static_cast<int>(p.index % static_cast<std::uint64_t>(w));
      for (int y = 1; y < config_.height; ++y) {
        for (int c = 0; c < bpp_; ++c) frame[(static_cast<size_t>(y) * w + bar) * bpp_ + c] = 255;
      }
      // The pulse index as a bar code in row 0.
      for (int b = 0; b < kCodeBits; ++b) {
        const std::uint8_t v = ((p.index >> b) & 1) ? 255 : 0;
        for (int x = b * bit_w; x < std::min(w, (b + 1) * bit_w); ++x) {
          for (int c = 0; c < bpp_; ++c) frame[static_cast<size_t>(x) * bpp_ + c] = v;
        }
      }
      deliver(p, frame);
    }
  }

  void deliver(const trigger::Pulse& p, std::span<const std::uint8_t> frame) {
    FrameRecordMeta meta;
    meta.trigger_index = p.index;
    meta.device_timestamp_ns = static_cast<std::uint64_t>(p.monotonic_ns + device_offset_ns_);
    meta.host_monotonic_ns = monotonic_ns();
    meta.host_realtime_ns = realtime_ns();
    meta.exposure_us = config_.exposure_us;
    meta.gain_db = config_.gain_db;
    sink_(meta, frame);
    std::lock_guard lock(mutex_);
    ++stats_.frames;
  }

 public:
  // Plays back `session`'s take log of this camera instead of the pattern.
  Status open_playback(const std::filesystem::path& session) {
    FVV_ASSIGN_OR_RETURN(Session s, Session::open(session));
    FVV_ASSIGN_OR_RETURN(playback_, s.open_log(config_.id, LogKind::kTake));
    const FrameLogHeader& h = playback_->header();
    if (h.format != to_frame_format(config_.pixel_format) || h.width != config_.width ||
        h.height != config_.height) {
      return make_error(ErrorCode::kInvalidArgument,
                        "camera '{}': session {} has {} {}x{} frames for it, the config says {} {}x{}",
                        config_.id, session.string(), to_string(h.format), h.width, h.height,
                        to_string(config_.pixel_format), config_.width, config_.height);
    }
    if (playback_->frame_count() == 0) {
      return make_error(ErrorCode::kNotFound, "camera '{}': {} has no take frames for it", config_.id,
                        session.string());
    }
    return {};
  }

 private:
  std::unique_ptr<FrameLogReader> playback_;

  const DaemonConfig::Camera config_;
  trigger::Trigger* trigger_;
  const int bpp_;
  std::vector<std::uint8_t> base_;
  std::int64_t device_offset_ns_ = 0;
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<trigger::Pulse> pending_;
  const std::size_t queue_pulses_ =
      std::max<std::size_t>(8, static_cast<std::size_t>(std::ceil(0.25 * std::max(1.0, config_.fps))));
  bool running_ = false;
  FrameSink sink_;
  CameraStats stats_;
  std::thread thread_;
};

}  // namespace

namespace detail {
Result<std::unique_ptr<Camera>> make_sim_camera(const DaemonConfig::Camera& config,
                                                trigger::Trigger* trigger) {
  if (trigger == nullptr) {
    return make_error(ErrorCode::kInvalidArgument, "camera '{}': the sim camera needs a trigger",
                      config.id);
  }
  if (config.width < kCodeBits || config.height < 2) {
    return make_error(ErrorCode::kInvalidArgument,
                      "camera '{}': the sim camera needs at least {}x2 pixels, not {}x{}",
                      config.id, kCodeBits, config.width, config.height);
  }
  auto cam = std::make_unique<SimCamera>(config, trigger);
  if (!config.sim_session.empty()) FVV_TRY(cam->open_playback(config.sim_session));
  return std::unique_ptr<Camera>(std::move(cam));
}
}  // namespace detail

std::int64_t read_burnt_in_index(std::span<const std::uint8_t> frame, int width,
                                 int bytes_per_pixel) {
  const int bit_w = std::max(1, width / kCodeBits);
  if (width < kCodeBits || frame.size() < static_cast<size_t>(width) * bytes_per_pixel) return -1;
  std::uint64_t v = 0;
  for (int b = 0; b < kCodeBits; ++b) {
    const std::uint8_t px = frame[static_cast<size_t>(b * bit_w + bit_w / 2) * bytes_per_pixel];
    if (px != 0 && px != 255) return -1;
    if (px == 255) v |= std::uint64_t{1} << b;
  }
  return static_cast<std::int64_t>(v);
}

}  // namespace fvv::daemon
