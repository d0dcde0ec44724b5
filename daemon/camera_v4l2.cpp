// The "v4l2" camera backend: USB Video Class (and other V4L2 capture) cameras through the
// kernel's V4L2 API, without libv4l2 (its conversions hide the camera's real format and
// timestamps).
//
// Opening: `device` is a node (/dev/video0, /dev/v4l/by-id/...), or "card:NAME" / "bus:INFO",
// the first /dev/videoN whose VIDIOC_QUERYCAP card or bus_info matches. The camera must offer
// video capture with streaming I/O.
//
// Format: the configured width and height exactly, in the capture format asked for (or, with
// capture_format = "auto", GREY for mono8, else YUYV, else MJPEG, the first of those the camera
// lists in VIDIOC_ENUM_FMT); a camera that answers S_FMT with another size or format is an
// error before the take. Frames become the configured pixel_format: GREY copied (or replicated
// to rgb8), YUYV converted with OpenCV (BT.601, limited range: the UVC default; mono8 takes Y),
// MJPEG decoded with OpenCV's libjpeg-turbo (UVC MJPEG without Huffman tables is fine). The
// frame rate is asked with VIDIOC_S_PARM; exposure (in the driver's 100 us units, manual
// mode) is set when the camera has the control, otherwise logged.
//
// Streaming: MMAP, or USERPTR (page-aligned buffers of this process) when io = "userptr" or
// when MMAP fails with io = "auto"; stream_buffers driver buffers.
//
// Frames and pulses: UVC cameras have no trigger counter. A frame's time is its buffer
// timestamp when the driver stamps CLOCK_MONOTONIC (V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC, all UVC
// drivers since Linux 3.x), else its arrival; its pulse is the host trigger's pulse nearest to
// that time within half a period (a frame whose pulse has not been delivered yet: the previous
// frame's index plus the whole periods between them; frames before the take's first pulse are
// not recorded), never the index of an
// earlier frame (two frames on one pulse: the second takes the next index), and the record
// carries kFrameFlagTriggerEstimated. Without a host trigger, frames are numbered by the
// driver's sequence. Gaps in the sequence are frames the camera or the USB link lost
// (stats().lost). A camera that vanishes (ENODEV: unplugged) is reopened every second.
#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "core/clock.h"
#include "core/log.h"
#include "core/unique_fd.h"
#include "daemon/camera.h"
#include "daemon/streaming_camera.h"

namespace fvv::daemon {
namespace {

int xioctl(int fd, unsigned long request, void* arg) {
  int r = 0;
  do {
    r = ::ioctl(fd, request, arg);
  } while (r == -1 && errno == EINTR);
  return r;
}

std::string fourcc_name(std::uint32_t f) {
  std::string s(4, ' ');
  for (int i = 0; i < 4; ++i) s[i] = static_cast<char>((f >> (8 * i)) & 0xff);
  return s;
}

std::uint32_t fourcc_of(std::string_view capture_format) {
  if (capture_format == "grey") return V4L2_PIX_FMT_GREY;
  if (capture_format == "yuyv") return V4L2_PIX_FMT_YUYV;
  if (capture_format == "mjpeg") return V4L2_PIX_FMT_MJPEG;
  return 0;
}

// One driver buffer: mmap'ed from the driver, or allocated here for USERPTR.
struct Buffer {
  void* start = nullptr;
  std::size_t length = 0;
  bool mapped = false;
};

class V4l2Camera final : public StreamingCamera {
 public:
  V4l2Camera(const DaemonConfig::Camera& config, trigger::Trigger* trigger)
      : StreamingCamera(config), has_trigger_(trigger != nullptr) {
    if (trigger) trigger->subscribe([this](const trigger::Pulse& p) { on_pulse(p); });
  }
  ~V4l2Camera() override {
    stop();
    std::lock_guard lock(device_mutex_);
    close_locked();
  }

  std::string serial() const override {
    std::lock_guard lock(device_mutex_);
    return identity_;
  }

  CameraStats stats() const override {
    std::lock_guard lock(stats_mutex_);
    return stats_;
  }

 private:
  Status fail(std::string_view what) const {
    const int err = errno;
    return make_error(err == ENODEV ? ErrorCode::kNotFound : ErrorCode::kIo, "camera '{}' ({}): {}: {}",
                      config_.id, path_.empty() ? config_.device : path_, what, std::strerror(err));
  }

  // The node for config_.device ("card:..." and "bus:..." are looked up).
  Result<std::string> resolve_device() const {
    const bool by_card = config_.device.rfind("card:", 0) == 0;
    const bool by_bus = config_.device.rfind("bus:", 0) == 0;
    if (!by_card && !by_bus) return config_.device;
    const std::string want = config_.device.substr(by_card ? 5 : 4);
    std::string seen;
    for (int n = 0; n < 64; ++n) {
      const std::string node = "/dev/video" + std::to_string(n);
      if (::access(node.c_str(), F_OK) != 0) continue;  // (cheaper than failing opens)
      UniqueFd fd(::open(node.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC));
      if (!fd.valid()) continue;
      v4l2_capability cap{};
      if (xioctl(fd.get(), VIDIOC_QUERYCAP, &cap) != 0) continue;
      const std::string card(reinterpret_cast<const char*>(cap.card));
      const std::string bus(reinterpret_cast<const char*>(cap.bus_info));
      const std::uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
      if (!(caps & V4L2_CAP_VIDEO_CAPTURE)) continue;
      if ((by_card ? card : bus) == want) return node;
      seen += fmt::format("{}{}: card \"{}\", bus \"{}\"", seen.empty() ? "" : "; ", node, card, bus);
    }
    return make_error(ErrorCode::kNotFound, "camera '{}': no V4L2 capture device with {} \"{}\" ({})",
                      config_.id, by_card ? "card" : "bus_info", want,
                      seen.empty() ? "there are none: check the cable and `v4l2-ctl --list-devices`" : seen);
  }

  bool is_open_locked() const override { return fd_.valid(); }
  void begin_take() override {
    {
      std::lock_guard lock(pulse_mutex_);
      pulses_.clear();  // pulses of an earlier take (or the preflight) do not count
    }
    have_last_ = false;
    lost_device_ = false;  // streaming has just started: an earlier take's outage is over
  }

  Status open_locked() override {
    FVV_ASSIGN_OR_RETURN(path_, resolve_device());
    fd_.reset(::open(path_.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC));
    if (!fd_.valid()) {
      return make_error(errno == ENOENT ? ErrorCode::kNotFound : ErrorCode::kIo,
                        "camera '{}': cannot open {}: {} (is the camera plugged in, and may the "
                        "fvv user open it? see systemd/70-fvv.rules)",
                        config_.id, path_, std::strerror(errno));
    }
    v4l2_capability cap{};
    if (xioctl(fd_.get(), VIDIOC_QUERYCAP, &cap) != 0) return fail("VIDIOC_QUERYCAP (not a V4L2 device?)");
    const std::uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
    if (!(caps & V4L2_CAP_VIDEO_CAPTURE) || !(caps & V4L2_CAP_STREAMING)) {
      return make_error(ErrorCode::kUnsupported,
                        "camera '{}': {} ({}) is not a streaming video capture device (a UVC camera "
                        "has two nodes: use the one `v4l2-ctl --list-devices` lists first)",
                        config_.id, path_, reinterpret_cast<const char*>(cap.card));
    }
    identity_ = fmt::format("{} ({})", reinterpret_cast<const char*>(cap.card),
                            reinterpret_cast<const char*>(cap.bus_info));
    FVV_TRY(negotiate_format_locked());
    set_frame_rate_locked();
    set_controls_locked();
    return {};
  }

  Status negotiate_format_locked() {
    std::vector<std::uint32_t> offered;
    for (std::uint32_t i = 0;; ++i) {
      v4l2_fmtdesc d{};
      d.index = i;
      d.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      if (xioctl(fd_.get(), VIDIOC_ENUM_FMT, &d) != 0) break;
      offered.push_back(d.pixelformat);
    }
    std::vector<std::uint32_t> wanted;
    if (config_.capture_format != "auto") {
      wanted = {fourcc_of(config_.capture_format)};
    } else if (config_.pixel_format == PixelFormat::kMono8) {
      wanted = {V4L2_PIX_FMT_GREY, V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_MJPEG};
    } else {
      wanted = {V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_MJPEG, V4L2_PIX_FMT_GREY};
    }
    if (config_.pixel_format != PixelFormat::kMono8 && config_.pixel_format != PixelFormat::kRgb8) {
      return make_error(ErrorCode::kUnsupported,
                        "camera '{}': the v4l2 backend records mono8 or rgb8, not {} (set "
                        "pixel_format)",
                        config_.id, to_string(config_.pixel_format));
    }
    std::string offered_names;
    for (std::uint32_t f : offered) offered_names += (offered_names.empty() ? "" : ", ") + fourcc_name(f);
    std::uint32_t chosen = 0;
    for (std::uint32_t w : wanted) {
      if (std::find(offered.begin(), offered.end(), w) != offered.end()) {
        chosen = w;
        break;
      }
    }
    if (chosen == 0) {
      return make_error(ErrorCode::kUnsupported,
                        "camera '{}': {} offers {} but none of the formats fvv converts for {} "
                        "(capture_format = \"{}\"): GREY, YUYV or MJPG",
                        config_.id, path_, offered_names.empty() ? "no formats" : offered_names,
                        to_string(config_.pixel_format), config_.capture_format);
    }
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    fmt.fmt.pix.width = static_cast<std::uint32_t>(config_.width);
    fmt.fmt.pix.height = static_cast<std::uint32_t>(config_.height);
    fmt.fmt.pix.pixelformat = chosen;
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (xioctl(fd_.get(), VIDIOC_S_FMT, &fmt) != 0) {
      return fail(fmt::format("VIDIOC_S_FMT {} {}x{}", fourcc_name(chosen), config_.width, config_.height));
    }
    // Drivers adjust instead of failing: read back what they took.
    if (xioctl(fd_.get(), VIDIOC_G_FMT, &fmt) != 0) return fail("VIDIOC_G_FMT");
    if (fmt.fmt.pix.pixelformat != chosen || static_cast<int>(fmt.fmt.pix.width) != config_.width ||
        static_cast<int>(fmt.fmt.pix.height) != config_.height) {
      return make_error(ErrorCode::kUnsupported,
                        "camera '{}': asked {} for {} {}x{}, it gives {} {}x{} (`v4l2-ctl -d {} "
                        "--list-formats-ext` lists its sizes)",
                        config_.id, path_, fourcc_name(chosen), config_.width, config_.height,
                        fourcc_name(fmt.fmt.pix.pixelformat), fmt.fmt.pix.width, fmt.fmt.pix.height, path_);
    }
    fourcc_ = chosen;
    const std::uint32_t min_line = static_cast<std::uint32_t>(config_.width) * (chosen == V4L2_PIX_FMT_YUYV ? 2 : 1);
    bytesperline_ = chosen == V4L2_PIX_FMT_MJPEG ? 0 : std::max(fmt.fmt.pix.bytesperline, min_line);
    sizeimage_ = std::max<std::size_t>(fmt.fmt.pix.sizeimage, static_cast<std::size_t>(bytesperline_) * config_.height);
    return {};
  }

  void set_frame_rate_locked() {
    v4l2_streamparm parm{};
    parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    parm.parm.capture.timeperframe.numerator = 1000;
    parm.parm.capture.timeperframe.denominator = static_cast<std::uint32_t>(std::lround(config_.fps * 1000));
    if (xioctl(fd_.get(), VIDIOC_S_PARM, &parm) != 0 ||
        !(parm.parm.capture.capability & V4L2_CAP_TIMEPERFRAME)) {
      spdlog::warn("camera '{}' ({}): cannot set the frame rate to {} fps; it runs at its own rate",
                   config_.id, path_, config_.fps);
      return;
    }
    const auto& tpf = parm.parm.capture.timeperframe;
    if (tpf.numerator != 0) {
      const double got = static_cast<double>(tpf.denominator) / tpf.numerator;
      if (std::abs(got - config_.fps) > 0.01 * config_.fps) {
        spdlog::warn("camera '{}' ({}): asked {} fps, the camera runs at {:.3f} fps", config_.id,
                     path_, config_.fps, got);
      }
    }
  }

  void set_controls_locked() {
    v4l2_control manual{V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL};
    v4l2_control exposure{V4L2_CID_EXPOSURE_ABSOLUTE, static_cast<std::int32_t>(std::lround(config_.exposure_us / 100))};
    if (xioctl(fd_.get(), VIDIOC_S_CTRL, &manual) != 0 || xioctl(fd_.get(), VIDIOC_S_CTRL, &exposure) != 0) {
      spdlog::warn("camera '{}' ({}): no manual exposure control ({}); exposure_us is recorded "
                   "but not applied",
                   config_.id, path_, std::strerror(errno));
    }
  }

  // REQBUFS + buffers for `memory`; false (buffers released) when the driver refuses.
  bool setup_buffers_locked(v4l2_memory memory) {
    v4l2_requestbuffers req{};
    req.count = static_cast<std::uint32_t>(config_.stream_buffers);
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = memory;
    if (xioctl(fd_.get(), VIDIOC_REQBUFS, &req) != 0 || req.count < 2) return false;
    memory_ = memory;
    buffers_.assign(req.count, {});
    const long page = ::sysconf(_SC_PAGESIZE);
    for (std::uint32_t i = 0; i < req.count; ++i) {
      Buffer& b = buffers_[i];
      if (memory == V4L2_MEMORY_MMAP) {
        v4l2_buffer q{};
        q.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        q.memory = V4L2_MEMORY_MMAP;
        q.index = i;
        if (xioctl(fd_.get(), VIDIOC_QUERYBUF, &q) != 0) return release_buffers_locked(), false;
        void* p = ::mmap(nullptr, q.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_.get(), q.m.offset);
        if (p == MAP_FAILED) return release_buffers_locked(), false;
        b = {p, q.length, true};
      } else {
        const std::size_t len = (sizeimage_ + page - 1) / page * page;
        b = {std::aligned_alloc(static_cast<std::size_t>(page), len), len, false};
        if (!b.start) return release_buffers_locked(), false;
      }
    }
    return true;
  }

  void release_buffers_locked() {
    for (Buffer& b : buffers_) {
      if (b.mapped) {
        ::munmap(b.start, b.length);
      } else {
        std::free(b.start);
      }
    }
    buffers_.clear();
    if (fd_.valid()) {
      v4l2_requestbuffers req{};
      req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      req.memory = memory_;
      xioctl(fd_.get(), VIDIOC_REQBUFS, &req);  // count 0: free the driver's side
    }
  }

  bool queue_locked(std::uint32_t index) {
    v4l2_buffer q{};
    q.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    q.memory = memory_;
    q.index = index;
    if (memory_ == V4L2_MEMORY_USERPTR) {
      q.m.userptr = reinterpret_cast<unsigned long>(buffers_[index].start);
      q.length = static_cast<std::uint32_t>(buffers_[index].length);
    }
    return xioctl(fd_.get(), VIDIOC_QBUF, &q) == 0;
  }

  Status stream_on_locked() override {
    bool ok = false;
    if (config_.io != "userptr") {
      ok = setup_buffers_locked(V4L2_MEMORY_MMAP);
      if (!ok && config_.io == "mmap") return fail("MMAP streaming (io = \"mmap\"; try \"userptr\")");
    }
    if (!ok && !setup_buffers_locked(V4L2_MEMORY_USERPTR)) {
      return fail(config_.io == "userptr" ? "USERPTR streaming (io = \"userptr\"; try \"mmap\")"
                                          : "neither MMAP nor USERPTR streaming works");
    }
    for (std::uint32_t i = 0; i < buffers_.size(); ++i) {
      if (!queue_locked(i)) return fail("VIDIOC_QBUF");
    }
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_.get(), VIDIOC_STREAMON, &type) != 0) return fail("VIDIOC_STREAMON");
    streaming_ = true;
    return {};
  }

  void stream_off_locked() override {
    if (streaming_ && fd_.valid()) {
      int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      xioctl(fd_.get(), VIDIOC_STREAMOFF, &type);
    }
    streaming_ = false;
    if (!buffers_.empty()) release_buffers_locked();
  }

  void close_locked() override {
    stream_off_locked();
    fd_.reset();
  }

  void on_pulse(const trigger::Pulse& p) {
    if (!running_) return;
    std::lock_guard lock(pulse_mutex_);
    pulses_.push_back(p);
    if (pulses_.size() > 256) pulses_.pop_front();
  }

  // The pulse nearest to `t_ns` (CLOCK_MONOTONIC) within half a pulse period; false when there
  // is none. A frame can be dequeued before its pulse has reached the subscribers (the trigger
  // thread stamps a pulse after its write returns): when the newest pulse is older than that,
  // wait for the next one for up to 5 ms.
  // The pulse period: the mean over the host's recent pulses (by index, so a lost pulse or two
  // delivered in a burst by a late thread do not skew it), else the camera's frame period.
  std::int64_t pulse_period_locked() const {
    if (pulses_.size() >= 2 && pulses_.back().index > pulses_.front().index) {
      const std::int64_t span = pulses_.back().monotonic_ns - pulses_.front().monotonic_ns;
      const auto n = static_cast<std::int64_t>(pulses_.back().index - pulses_.front().index);
      if (span > 0) return span / n;
    }
    return static_cast<std::int64_t>(1e9 / config_.fps);
  }

  bool nearest_pulse(std::int64_t t_ns, std::uint64_t* index) {
    for (int attempt = 0;; ++attempt) {
      {
        std::lock_guard lock(pulse_mutex_);
        const std::int64_t period = pulse_period_locked();
        std::int64_t best = period / 2 + 1;
        for (auto it = pulses_.rbegin(); it != pulses_.rend(); ++it) {
          const std::int64_t d = std::abs(it->monotonic_ns - t_ns);
          if (d < best) {
            best = d;
            *index = it->index;
          }
          if (it->monotonic_ns < t_ns - period) break;
        }
        if (best <= period / 2) return true;
        const bool may_come = pulses_.empty() || pulses_.back().monotonic_ns < t_ns + period / 2;
        if (!may_come || attempt == 5 || !running_) return false;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }

  void run() override {
    std::int64_t next_reopen_ns = 0;
    while (running_) {
      if (lost_device_) {
        if (monotonic_ns() >= next_reopen_ns) {
          next_reopen_ns = monotonic_ns() + 1'000'000'000LL;
          std::lock_guard lock(device_mutex_);
          close_locked();
          Status s = open_locked();
          if (s.ok()) s = stream_on_locked();
          if (s.ok()) {
            spdlog::warn("camera '{}' ({}) is back; recording again", config_.id, path_);
            lost_device_ = false;
            have_last_ = false;
          }
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        continue;
      }
      pollfd pfd{fd_.get(), POLLIN, 0};
      const int r = ::poll(&pfd, 1, 100);
      if (r == 0 || (r < 0 && errno == EINTR)) continue;
      if (r < 0 || (pfd.revents & (POLLERR | POLLHUP | POLLNVAL))) {
        device_gone("poll");
        continue;
      }
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = memory_;
      {
        std::lock_guard lock(device_mutex_);
        if (xioctl(fd_.get(), VIDIOC_DQBUF, &b) != 0) {
          if (errno == EAGAIN) continue;
          if (errno == ENODEV || errno == EIO) {
            device_gone("VIDIOC_DQBUF");
            continue;
          }
          spdlog::warn("camera '{}' ({}): VIDIOC_DQBUF: {}", config_.id, path_, std::strerror(errno));
          continue;
        }
      }
      if (b.index < buffers_.size()) handle(b);
      std::lock_guard lock(device_mutex_);
      if (b.index < buffers_.size() && !queue_locked(b.index)) device_gone("VIDIOC_QBUF");
    }
  }

  void device_gone(const char* where) {
    spdlog::error("camera '{}' ({}) stopped answering ({}: {}); reopening every second", config_.id,
                  path_, where, std::strerror(errno));
    lost_device_ = true;
    std::lock_guard lock(stats_mutex_);
    ++stats_.disconnects;
  }

  void handle(const v4l2_buffer& b) {
    const std::int64_t arrival_mono = monotonic_ns(), arrival_real = realtime_ns();
    const bool mono_stamp = (b.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
    const std::int64_t stamp = static_cast<std::int64_t>(b.timestamp.tv_sec) * 1'000'000'000 +
                               static_cast<std::int64_t>(b.timestamp.tv_usec) * 1000;
    // Lost frames: the driver's sequence skipped.
    if (have_last_ && b.sequence > last_sequence_ + 1) {
      std::lock_guard lock(stats_mutex_);
      stats_.lost += b.sequence - last_sequence_ - 1;
    }
    std::uint64_t index = 0;
    const std::int64_t frame_t = mono_stamp ? stamp : arrival_mono;
    if (has_trigger_) {
      if (!nearest_pulse(frame_t, &index)) {
        if (!have_last_) return;  // before the take's first pulse
        // Its pulse has not reached this thread yet: count whole periods since the last frame.
        std::int64_t period = 0;
        {
          std::lock_guard lock(pulse_mutex_);
          period = std::max<std::int64_t>(1, pulse_period_locked());
        }
        index = last_index_ + static_cast<std::uint64_t>(std::max<std::int64_t>(
                                  1, (frame_t - last_frame_t_ + period / 2) / period));
      }
      if (have_last_ && index <= last_index_) index = last_index_ + 1;
    } else {
      index = have_last_ ? last_index_ + (b.sequence - last_sequence_) : 0;
    }
    have_last_ = true;
    last_frame_t_ = frame_t;
    last_sequence_ = b.sequence;
    last_index_ = index;

    FrameRecordMeta meta;
    meta.trigger_index = index;
    meta.device_timestamp_ns = static_cast<std::uint64_t>(stamp);
    meta.host_monotonic_ns = arrival_mono;
    meta.host_realtime_ns = arrival_real;
    meta.exposure_us = config_.exposure_us;
    meta.gain_db = config_.gain_db;
    meta.flags = kFrameFlagTriggerEstimated | (stamp == 0 ? kFrameFlagNoDeviceTimestamp : 0u) |
                 ((b.flags & V4L2_BUF_FLAG_ERROR) ? kFrameFlagIncomplete : 0u);
    const std::uint8_t* src = static_cast<const std::uint8_t*>(buffers_[b.index].start);
    const std::size_t used = std::min<std::size_t>(b.bytesused, buffers_[b.index].length);
    if (!convert(src, used)) {
      std::lock_guard lock(stats_mutex_);
      ++stats_.lost;
      return;
    }
    sink_(meta, frame_);
    std::lock_guard lock(stats_mutex_);
    ++stats_.frames;
  }

  // Converts one driver buffer into frame_ (the configured format, rows tight); false for a
  // short or undecodable buffer.
  bool convert(const std::uint8_t* src, std::size_t used) {
    const int w = config_.width, h = config_.height;
    const bool rgb = config_.pixel_format == PixelFormat::kRgb8;
    frame_.resize(static_cast<std::size_t>(w) * h * (rgb ? 3 : 1));
    cv::Mat out(h, w, rgb ? CV_8UC3 : CV_8UC1, frame_.data());
    try {
      if (fourcc_ == V4L2_PIX_FMT_MJPEG) {
        if (used == 0) return false;
        const cv::Mat jpeg(1, static_cast<int>(used), CV_8UC1, const_cast<std::uint8_t*>(src));
        cv::Mat decoded = cv::imdecode(jpeg, rgb ? cv::IMREAD_COLOR : cv::IMREAD_GRAYSCALE);
        if (decoded.empty() || decoded.cols != w || decoded.rows != h) return false;
        if (rgb) {
          cv::cvtColor(decoded, out, cv::COLOR_BGR2RGB);
        } else {
          decoded.copyTo(out);
        }
        return true;
      }
      if (used < static_cast<std::size_t>(bytesperline_) * (h - 1) + static_cast<std::size_t>(w) * (fourcc_ == V4L2_PIX_FMT_YUYV ? 2 : 1)) {
        return false;
      }
      if (fourcc_ == V4L2_PIX_FMT_YUYV) {
        const cv::Mat yuyv(h, w, CV_8UC2, const_cast<std::uint8_t*>(src), bytesperline_);
        cv::cvtColor(yuyv, out, rgb ? cv::COLOR_YUV2RGB_YUYV : cv::COLOR_YUV2GRAY_YUYV);
        return true;
      }
      const cv::Mat grey(h, w, CV_8UC1, const_cast<std::uint8_t*>(src), bytesperline_);
      if (rgb) {
        cv::cvtColor(grey, out, cv::COLOR_GRAY2RGB);
      } else {
        grey.copyTo(out);
      }
      return true;
    } catch (const cv::Exception& e) {
      spdlog::warn("camera '{}': cannot convert a {} frame: {}", config_.id, fourcc_name(fourcc_), e.what());
      return false;
    }
  }

  const bool has_trigger_;
  // device_mutex_ (StreamingCamera): fd_, buffers_, identity_, path_
  UniqueFd fd_;
  std::string path_, identity_;
  std::uint32_t fourcc_ = 0, bytesperline_ = 0;
  std::size_t sizeimage_ = 0;
  v4l2_memory memory_ = V4L2_MEMORY_MMAP;
  std::vector<Buffer> buffers_;
  bool streaming_ = false;
  std::atomic<bool> lost_device_{false};
  std::mutex pulse_mutex_;
  std::deque<trigger::Pulse> pulses_;
  bool have_last_ = false;
  std::int64_t last_frame_t_ = 0;
  std::uint32_t last_sequence_ = 0;
  std::uint64_t last_index_ = 0;
  std::vector<std::uint8_t> frame_;
  mutable std::mutex stats_mutex_;
  CameraStats stats_;
};

}  // namespace

namespace detail {
Result<std::unique_ptr<Camera>> make_v4l2_camera(const DaemonConfig::Camera& config,
                                                 trigger::Trigger* trigger) {
  auto cam = std::make_unique<V4l2Camera>(config, trigger);
  FVV_TRY(cam->open());
  return std::unique_ptr<Camera>(std::move(cam));
}
}  // namespace detail

}  // namespace fvv::daemon
