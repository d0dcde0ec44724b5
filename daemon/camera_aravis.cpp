// The "aravis" camera backend: GigE Vision (and USB3 Vision) cameras through Aravis 0.8.
//
// Opening by "address" talks to that address only. Opening by "serial" enumerates the cameras
// on every interface (a broadcast): run it only where that is allowed (tests do it inside their
// own network namespace).
//
// Frames and pulses: the camera is armed before the host's trigger starts, and frames that
// arrive before the first pulse are not part of the take. The first frame after the first pulse
// (and the first after a reconnection) takes the index of the latest pulse at or before its
// arrival; every later frame adds the difference of the device's frame ids (16-bit on most
// GigE cameras: unwrapped; GigE Vision never uses id 0, so a wrap skips it). A gap in the frame
// ids is frames the camera or the network lost: counted in stats().lost, and the pulse indices
// stay right. With trigger_source = "Software" the camera subscribes to the host's trigger and
// sends TriggerSoftware on every pulse.
//
// A camera that stops answering (Aravis' "control-lost", or no frame for 2 s while pulses come)
// is closed and reopened every second until it answers; recording of the other cameras goes on.
#include <arv.h>

#include <atomic>
#include <cmath>
#include <mutex>
#include <thread>

#include "core/clock.h"
#include "core/log.h"
#include "daemon/camera.h"
#include "daemon/frame_id.h"
#include "daemon/streaming_camera.h"

namespace fvv::daemon {
namespace {

struct GErrorPtr {
  GError* e = nullptr;
  ~GErrorPtr() {
    if (e) g_error_free(e);
  }
  GError** out() {
    if (e) g_error_free(e);
    e = nullptr;
    return &e;
  }
  std::string message() const { return e ? e->message : "unknown error"; }
  explicit operator bool() const { return e != nullptr; }
};

const char* genicam_format(PixelFormat f) {
  switch (f) {
    case PixelFormat::kMono8:
      return "Mono8";
    case PixelFormat::kRgb8:
      return "RGB8";
    case PixelFormat::kBayerRggb8:
      return "BayerRG8";
    case PixelFormat::kBayerBggr8:
      return "BayerBG8";
    case PixelFormat::kBayerGrbg8:
      return "BayerGR8";
    case PixelFormat::kBayerGbrg8:
      return "BayerGB8";
  }
  return "Mono8";
}

class AravisCamera final : public StreamingCamera {
 public:
  AravisCamera(const DaemonConfig::Camera& config, trigger::Trigger* trigger)
      : StreamingCamera(config) {
    if (trigger) trigger->subscribe([this](const trigger::Pulse& p) { on_pulse(p); });
  }
  ~AravisCamera() override {
    stop();
    close_device();
  }

  std::string serial() const override {
    std::lock_guard lock(mutex_);
    return serial_.empty() ? (config_.serial.empty() ? "unknown" : config_.serial) : serial_;
  }

  CameraStats stats() const override {
    std::lock_guard lock(mutex_);
    return stats_;
  }
  ArvCamera* native() const { return camera_; }

 private:
  Status fail(std::string_view what, const GErrorPtr& e) const {
    return make_error(ErrorCode::kIo, "camera '{}' ({}): {}: {}", config_.id, where(), what,
                      e.message());
  }
  std::string where() const {
    return config_.address.empty() ? "serial " + config_.serial : config_.address;
  }

  bool is_open_locked() const override { return camera_ != nullptr; }
  void begin_take() override {
    have_pulse_ = false;  // pulses of an earlier take (or the preflight) do not count
    // Streaming has just started: an outage an earlier take ended in is over (its next loss is
    // logged and counted again).
    reconnecting_ = false;
  }

  Status open_locked() override {
    GErrorPtr err;
    std::string name = config_.address;
    if (name.empty()) {
      arv_update_device_list();
      const unsigned n = arv_get_n_devices();
      for (unsigned i = 0; i < n; ++i) {
        const char* s = arv_get_device_serial_nbr(i);
        if (s && config_.serial == s) name = arv_get_device_id(i);
      }
      if (name.empty()) {
        return make_error(ErrorCode::kNotFound,
                          "camera '{}': no camera with serial '{}' among the {} found on the "
                          "network (check its cable and power, and arv-tool-0.8)",
                          config_.id, config_.serial, n);
      }
    }
    camera_ = arv_camera_new(name.c_str(), err.out());
    if (!camera_ || err) {
      camera_ = nullptr;
      return make_error(ErrorCode::kNotFound, "camera '{}': cannot open '{}': {}", config_.id, name,
                        err.message());
    }
    const char* serial = arv_camera_get_device_serial_number(camera_, err.out());
    {
      std::lock_guard lock(mutex_);
      if (serial) serial_ = serial;
    }
    arv_camera_set_pixel_format_from_string(camera_, genicam_format(config_.pixel_format), err.out());
    if (err) return fail(fmt::format("PixelFormat {}", genicam_format(config_.pixel_format)), err);
    arv_camera_set_region(camera_, 0, 0, config_.width, config_.height, err.out());
    if (err) return fail(fmt::format("region {}x{}", config_.width, config_.height), err);
    gint x = 0, y = 0, w = 0, h = 0;
    arv_camera_get_region(camera_, &x, &y, &w, &h, err.out());
    if (err || w != config_.width || h != config_.height) {
      return make_error(ErrorCode::kUnsupported, "camera '{}': asked for {}x{}, the camera gives {}x{}",
                        config_.id, config_.width, config_.height, w, h);
    }
    if (config_.exposure_us > 0) {
      arv_camera_set_exposure_time(camera_, config_.exposure_us, err.out());
      if (err) spdlog::warn("camera '{}': cannot set the exposure: {}", config_.id, err.message());
    }
    arv_camera_set_gain(camera_, config_.gain_db, err.out());
    if (err) spdlog::info("camera '{}': no gain control ({})", config_.id, err.message());
    arv_camera_set_acquisition_mode(camera_, ARV_ACQUISITION_MODE_CONTINUOUS, err.out());
    if (err) return fail("AcquisitionMode Continuous", err);
    if (config_.trigger_source == "Off") {
      arv_camera_clear_triggers(camera_, err.out());
      if (err) return fail("TriggerMode Off", err);
      arv_camera_set_frame_rate(camera_, config_.fps, err.out());
      if (err) return fail(fmt::format("AcquisitionFrameRate {}", config_.fps), err);
    } else {
      arv_camera_set_trigger(camera_, config_.trigger_source.c_str(), err.out());
      if (err) return fail("TriggerSource " + config_.trigger_source, err);
    }
    if (arv_camera_is_gv_device(camera_)) {
      if (config_.packet_size > 0) {
        arv_camera_gv_set_packet_size(camera_, config_.packet_size, err.out());
        if (err) return fail(fmt::format("packet size {}", config_.packet_size), err);
      } else {
        arv_camera_gv_auto_packet_size(camera_, err.out());
        if (err) spdlog::warn("camera '{}': packet size negotiation failed: {}", config_.id, err.message());
      }
    }
    payload_ = arv_camera_get_payload(camera_, err.out());
    if (err) return fail("PayloadSize", err);
    lost_ = false;
    g_signal_connect(arv_camera_get_device(camera_), "control-lost", G_CALLBACK(&AravisCamera::on_control_lost), this);
    return {};
  }

  Status stream_on_locked() override {
    GErrorPtr err;
    stream_ = arv_camera_create_stream(camera_, nullptr, nullptr, err.out());
    if (!stream_ || err) {
      stream_ = nullptr;
      return fail("create stream", err);
    }
    for (int i = 0; i < config_.stream_buffers; ++i) {
      arv_stream_push_buffer(stream_, arv_buffer_new(payload_, nullptr));
    }
    arv_camera_start_acquisition(camera_, err.out());
    if (err) return fail("AcquisitionStart", err);
    ids_.restart();
    last_frame_ns_ = monotonic_ns();
    return {};
  }

  void stream_off_locked() override {
    if (camera_ && stream_) {
      GErrorPtr err;
      arv_camera_stop_acquisition(camera_, err.out());
    }
    if (stream_) {
      g_object_unref(stream_);
      stream_ = nullptr;
    }
  }

  void close_device() {
    std::lock_guard lock(device_mutex_);
    close_device_locked();
  }

  void close_locked() override { close_device_locked(); }

  void close_device_locked() {
    stream_off_locked();
    if (camera_) {
      g_object_unref(camera_);
      camera_ = nullptr;
    }
  }

  static void on_control_lost(ArvGvDevice*, gpointer self) {
    static_cast<AravisCamera*>(self)->lost_ = true;
  }

  void on_pulse(const trigger::Pulse& p) {
    latest_pulse_index_ = p.index;
    latest_pulse_ns_ = p.monotonic_ns;
    have_pulse_ = true;
    if (config_.trigger_source == "Software" && running_ && !lost_) {
      std::lock_guard lock(device_mutex_);
      if (camera_) {
        GErrorPtr err;
        arv_camera_software_trigger(camera_, err.out());
      }
    }
  }

  void run() override {
    std::int64_t next_reopen_ns = 0;
    while (running_) {
      if (lost_ || (have_pulse_ && monotonic_ns() - last_frame_ns_ > 2'000'000'000LL)) {
        if (!reconnecting_) {
          spdlog::error("camera '{}' ({}) stopped answering; reconnecting every second", config_.id, where());
          reconnecting_ = true;
          std::lock_guard lock(mutex_);
          ++stats_.disconnects;
        }
        if (monotonic_ns() >= next_reopen_ns) {
          close_device();
          next_reopen_ns = monotonic_ns() + 1'000'000'000LL;
          std::lock_guard lock(device_mutex_);
          Status s = open_locked();
          if (s.ok()) s = stream_on_locked();
          if (s.ok()) {
            spdlog::warn("camera '{}' ({}) is back; recording again", config_.id, where());
            reconnecting_ = false;
          } else {
            close_device_locked();
            lost_ = true;
          }
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        continue;
      }
      ArvStream* stream = nullptr;
      {
        std::lock_guard lock(device_mutex_);
        stream = stream_;
        if (stream) g_object_ref(stream);
      }
      if (!stream) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
        continue;
      }
      ArvBuffer* buffer = arv_stream_timeout_pop_buffer(stream, 100'000);
      if (buffer) {
        handle(buffer);
        arv_stream_push_buffer(stream, buffer);
      }
      g_object_unref(stream);
    }
  }

  void handle(ArvBuffer* buffer) {
    const std::int64_t arrival_mono = monotonic_ns(), arrival_real = realtime_ns();
    if (arv_buffer_get_status(buffer) != ARV_BUFFER_STATUS_SUCCESS) {
      std::lock_guard lock(mutex_);
      ++stats_.lost;
      return;
    }
    last_frame_ns_ = arrival_mono;
    if (!have_pulse_) return;  // before the take's first pulse
    const std::uint64_t id = arv_buffer_get_frame_id(buffer);
    std::uint64_t lost = 0;
    const auto next = ids_.next(id, latest_pulse_index_, &lost);
    if (lost > 0) {
      std::lock_guard lock(mutex_);
      stats_.lost += lost;
    }
    if (!next) return;  // the same frame delivered again
    const std::uint64_t index = *next;
    // The image part (multipart-aware); the whole buffer for a plain image payload.
    size_t size = 0;
    const void* data = arv_buffer_get_image_data(buffer, &size);
    if (!data || size == 0) data = arv_buffer_get_data(buffer, &size);
    const std::size_t expected = static_cast<std::size_t>(config_.width) * config_.height *
                                 static_cast<std::size_t>(fvv::bytes_per_pixel(config_.pixel_format));
    if (!data || size < expected) {
      std::lock_guard lock(mutex_);
      ++stats_.lost;
      return;
    }
    FrameRecordMeta meta;
    meta.trigger_index = index;
    meta.device_timestamp_ns = arv_buffer_get_timestamp(buffer);
    meta.host_monotonic_ns = arrival_mono;
    meta.host_realtime_ns = arrival_real;
    meta.exposure_us = config_.exposure_us;
    meta.gain_db = config_.gain_db;
    sink_(meta, std::span(static_cast<const std::uint8_t*>(data), expected));
    std::lock_guard lock(mutex_);
    ++stats_.frames;
  }

  mutable std::mutex mutex_;  // serial_, stats_ (device_mutex_: camera_, stream_)
  ArvCamera* camera_ = nullptr;
  ArvStream* stream_ = nullptr;
  std::size_t payload_ = 0;
  std::string serial_;
  std::atomic<bool> lost_{false}, have_pulse_{false};
  bool reconnecting_ = false;
  std::atomic<std::uint64_t> latest_pulse_index_{0};
  std::atomic<std::int64_t> latest_pulse_ns_{0}, last_frame_ns_{0};
  FrameIdIndexer ids_;  // the handler thread's
  CameraStats stats_;
};

}  // namespace

namespace detail {
Result<std::unique_ptr<Camera>> make_aravis_camera(const DaemonConfig::Camera& config,
                                                   trigger::Trigger* trigger) {
  auto cam = std::make_unique<AravisCamera>(config, trigger);
  FVV_TRY(cam->open());
  return std::unique_ptr<Camera>(std::move(cam));
}

void* aravis_native_camera(Camera& camera) {
  auto* a = dynamic_cast<AravisCamera*>(&camera);
  return a ? a->native() : nullptr;
}
}  // namespace detail

}  // namespace fvv::daemon
