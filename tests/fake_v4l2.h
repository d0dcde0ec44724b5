// Test helper: a fake UVC camera at /dev/video0 of an umockdev testbed (tests/umockdev_bed.h),
// answering the V4L2 ioctls as a driver would: QUERYCAP, ENUM_FMT, S_FMT/G_FMT (one native
// size; a driver adjusts what it cannot do), S_PARM, S_CTRL, REQBUFS/QUERYBUF (MMAP is
// granted, but mmap() of an emulated node fails, as on a driver without it), QBUF/DQBUF of
// USERPTR buffers (the frame is written into the client's own buffer), STREAMON/OFF.
//
// Frames come from push_frame() (e.g. on every pulse of a sim trigger: feed()); unplug() and
// replug() make it vanish and return. The node is a pseudo-terminal: one byte per ready frame makes poll() on it readable, and DQBUF reads that
// byte back through a second opening of the terminal.
#pragma once

#include <fcntl.h>
#include <linux/videodev2.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cstddef>
#include <cstring>
#include <deque>
#include <filesystem>
#include <functional>
#include <mutex>
#include <vector>

#include "tests/umockdev_bed.h"
#include "trigger/trigger.h"

namespace fvv::hwtest {

class FakeV4l2 {
 public:
  struct Options {
    std::vector<std::uint32_t> formats = {V4L2_PIX_FMT_GREY};
    int width = 320, height = 240;
  };

  // What the driver was asked (for tests to check).
  struct Record {
    std::vector<v4l2_memory> reqbufs;  // memory types of REQBUFS with count > 0
    std::uint32_t fourcc = 0;          // the format set by S_FMT
    v4l2_fract timeperframe{0, 0};
    std::vector<v4l2_control> controls;
    int qbuf_userptr = 0;   // USERPTR buffers queued
    int dqbuf = 0;          // frames handed out
  };

  FakeV4l2(UmockdevBed& bed, Options o) : o_(std::move(o)) {
    bed.add_from_string(
        "P: /devices/pci0000:00/usb1/1-3/1-3:1.0/video4linux/video0\n"
        "N: video0\n"
        "E: DEVNAME=/dev/video0\n"
        "E: SUBSYSTEM=video4linux\n"
        "A: dev=81:0\n"
        "A: name=FVV Fake UVC\n");
    bed.attach("/dev/video0", [this](Ioctl& io, int* err) { return ioctl(io, err); });
    master_ = umockdev_testbed_get_dev_fd(bed.get(), "/dev/video0");
    // A second opening of the terminal (the node links to /dev/pts/N): raw, so bytes written
    // by the master are single, readable characters.
    const std::string pts = std::filesystem::read_symlink(bed.root() + "/dev/video0").string();
    slave_ = ::open(pts.c_str(), O_RDWR | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    termios t{};
    if (slave_ >= 0 && tcgetattr(slave_, &t) == 0) {
      cfmakeraw(&t);
      tcsetattr(slave_, TCSANOW, &t);
    }
    EXPECT_GE(master_, 0);
    EXPECT_GE(slave_, 0) << pts;
  }
  ~FakeV4l2() {
    if (slave_ >= 0) ::close(slave_);
  }
  FakeV4l2(const FakeV4l2&) = delete;
  FakeV4l2& operator=(const FakeV4l2&) = delete;

  // The current format (after the client's S_FMT).
  std::uint32_t fourcc() {
    std::lock_guard lock(mutex_);
    return fourcc_;
  }

  // A frame that the camera captured at `timestamp_ns` (CLOCK_MONOTONIC); `skip` sequence
  // numbers are left out before it (frames the camera lost). Dropped when not streaming.
  void push_frame(std::int64_t timestamp_ns, std::vector<std::uint8_t> payload, std::uint32_t skip = 0) {
    std::lock_guard lock(mutex_);
    sequence_ += skip;
    if (!streaming_) return;
    ready_.push_back({timestamp_ns, sequence_++, std::move(payload)});
    const char c = 'f';
    if (::write(master_, &c, 1) != 1) ADD_FAILURE() << "fake v4l2: cannot signal a frame";
  }

  // Pushes make(pulse) as a frame stamped 1 ms after each pulse of `trigger`.
  void feed(trigger::Trigger& trigger, std::function<std::vector<std::uint8_t>(const trigger::Pulse&)> make) {
    trigger.subscribe([this, make = std::move(make)](const trigger::Pulse& p) {
      push_frame(p.monotonic_ns + 1'000'000, make(p));
    });
  }

  Record record() {
    std::lock_guard lock(mutex_);
    return record_;
  }

  // The camera is unplugged: streaming stops, every ioctl fails with ENODEV, and the node
  // turns readable (as poll() reports POLLERR on a vanished V4L2 device) so the client finds out.
  void unplug() {
    std::lock_guard lock(mutex_);
    unplugged_ = true;
    streaming_ = false;
    queued_.clear();
    ready_.clear();
    const char c = 'u';
    if (::write(master_, &c, 1) != 1) ADD_FAILURE() << "fake v4l2: cannot signal the unplug";
  }
  // The next `n` VIDIOC_STREAMONs fail with EIO (a driver refusing once, a camera busy).
  void fail_streamon(int n) {
    std::lock_guard lock(mutex_);
    streamon_failures_ = n;
  }
  int streamons() {
    std::lock_guard lock(mutex_);
    return streamons_;
  }
  // Plugged back in: answers again (the client must open and set it up anew).
  void replug() {
    std::lock_guard lock(mutex_);
    unplugged_ = false;
    drain_signals();
  }

 private:
  struct Frame {
    std::int64_t t_ns;
    std::uint32_t sequence;
    std::vector<std::uint8_t> payload;
  };
  struct Queued {
    std::uint32_t index;
    unsigned long userptr;
    std::uint32_t length;
  };

  void set_format(std::uint32_t f) {
    fourcc_ = f;
    bytesperline_ = f == V4L2_PIX_FMT_YUYV ? o_.width * 2 : (f == V4L2_PIX_FMT_MJPEG ? 0 : o_.width);
    sizeimage_ = static_cast<std::uint32_t>(o_.width * o_.height * (f == V4L2_PIX_FMT_GREY ? 1 : 2));
  }

  void drain_signals() {
    char c[64];
    while (::read(slave_, c, sizeof(c)) > 0) {
    }
  }

  long ioctl(Ioctl& io, int* err) {
    std::lock_guard lock(mutex_);
    if (unplugged_) return *err = ENODEV, -1L;
    auto fault = [&] { return *err = EFAULT, -1L; };
    auto invalid = [&] { return *err = EINVAL, -1L; };
    switch (io.request) {
      case VIDIOC_QUERYCAP: {
        auto* c = io.data<v4l2_capability>();
        if (!c) return fault();
        std::memset(c, 0, sizeof(*c));
        std::strcpy(reinterpret_cast<char*>(c->driver), "uvcvideo");
        std::strcpy(reinterpret_cast<char*>(c->card), "FVV Fake UVC");
        std::strcpy(reinterpret_cast<char*>(c->bus_info), "usb-0000:00:14.0-3");
        c->device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
        c->capabilities = c->device_caps | V4L2_CAP_DEVICE_CAPS;
        return 0;
      }
      case VIDIOC_ENUM_FMT: {
        auto* d = io.data<v4l2_fmtdesc>();
        if (!d) return fault();
        if (d->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || d->index >= o_.formats.size()) return invalid();
        d->pixelformat = o_.formats[d->index];
        d->flags = d->pixelformat == V4L2_PIX_FMT_MJPEG ? V4L2_FMT_FLAG_COMPRESSED : 0;
        return 0;
      }
      case VIDIOC_S_FMT:
      case VIDIOC_G_FMT:
      case VIDIOC_TRY_FMT: {
        auto* f = io.data<v4l2_format>();
        if (!f) return fault();
        if (f->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return invalid();
        if (io.request == VIDIOC_S_FMT) {
          if (streaming_) return *err = EBUSY, -1L;
          const std::uint32_t want = f->fmt.pix.pixelformat;
          const bool offered = std::find(o_.formats.begin(), o_.formats.end(), want) != o_.formats.end();
          set_format(offered ? want : o_.formats[0]);  // drivers adjust, they do not fail
          record_.fourcc = fourcc_;
        }
        if (fourcc_ == 0) set_format(o_.formats[0]);
        f->fmt.pix.width = static_cast<std::uint32_t>(o_.width);
        f->fmt.pix.height = static_cast<std::uint32_t>(o_.height);
        f->fmt.pix.pixelformat = fourcc_;
        f->fmt.pix.field = V4L2_FIELD_NONE;
        f->fmt.pix.bytesperline = bytesperline_;
        f->fmt.pix.sizeimage = sizeimage_;
        f->fmt.pix.colorspace = V4L2_COLORSPACE_SRGB;
        return 0;
      }
      case VIDIOC_S_PARM:
      case VIDIOC_G_PARM: {
        auto* p = io.data<v4l2_streamparm>();
        if (!p) return fault();
        if (io.request == VIDIOC_S_PARM) record_.timeperframe = p->parm.capture.timeperframe;
        p->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
        p->parm.capture.timeperframe = record_.timeperframe;
        return 0;
      }
      case VIDIOC_S_CTRL: {
        auto* c = io.data<v4l2_control>();
        if (!c) return fault();
        if (c->id != V4L2_CID_EXPOSURE_AUTO && c->id != V4L2_CID_EXPOSURE_ABSOLUTE) return invalid();
        record_.controls.push_back(*c);
        return 0;
      }
      case VIDIOC_REQBUFS: {
        auto* r = io.data<v4l2_requestbuffers>();
        if (!r) return fault();
        if (r->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return invalid();
        if (r->memory != V4L2_MEMORY_MMAP && r->memory != V4L2_MEMORY_USERPTR) return invalid();
        if (streaming_) return *err = EBUSY, -1L;
        queued_.clear();
        if (r->count > 0) record_.reqbufs.push_back(static_cast<v4l2_memory>(r->memory));
        r->count = std::min<std::uint32_t>(r->count, 8);
        memory_ = static_cast<v4l2_memory>(r->memory);
        count_ = r->count;
        return 0;
      }
      case VIDIOC_QUERYBUF: {
        auto* b = io.data<v4l2_buffer>();
        if (!b) return fault();
        if (b->index >= count_ || memory_ != V4L2_MEMORY_MMAP) return invalid();
        b->length = sizeimage_;
        b->m.offset = b->index * ((sizeimage_ + 4095) / 4096 * 4096);
        return 0;
      }
      case VIDIOC_QBUF: {
        auto* b = io.data<v4l2_buffer>();
        if (!b) return fault();
        if (b->index >= count_ || b->memory != memory_ || memory_ != V4L2_MEMORY_USERPTR) return invalid();
        if (b->m.userptr == 0 || b->length < sizeimage_) return invalid();
        queued_.push_back({b->index, b->m.userptr, b->length});
        ++record_.qbuf_userptr;
        return 0;
      }
      case VIDIOC_DQBUF: {
        auto* b = io.data<v4l2_buffer>();
        if (!b) return fault();
        if (!streaming_) return invalid();
        if (ready_.empty() || queued_.empty()) return *err = EAGAIN, -1L;
        Frame f = std::move(ready_.front());
        ready_.pop_front();
        const Queued q = queued_.front();
        queued_.pop_front();
        char c;
        if (::read(slave_, &c, 1) != 1) ADD_FAILURE() << "fake v4l2: frame signal missing";
        const std::size_t n = std::min<std::size_t>(f.payload.size(), q.length);
        b->index = q.index;
        b->memory = V4L2_MEMORY_USERPTR;
        b->m.userptr = q.userptr;
        b->length = q.length;
        b->bytesused = static_cast<std::uint32_t>(n);
        b->flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | V4L2_BUF_FLAG_TSTAMP_SRC_SOE;
        b->field = V4L2_FIELD_NONE;
        b->sequence = f.sequence;
        b->timestamp.tv_sec = f.t_ns / 1'000'000'000;
        b->timestamp.tv_usec = (f.t_ns % 1'000'000'000) / 1000;
        // The pixels go into the client's own buffer, as the driver's DMA would put them.
        std::uint8_t* dst = io.pointee(io.resolved(), offsetof(v4l2_buffer, m), n);
        if (!dst) return fault();
        std::memcpy(dst, f.payload.data(), n);
        ++record_.dqbuf;
        return 0;
      }
      case VIDIOC_STREAMON:
        if (count_ == 0) return invalid();
        ++streamons_;
        if (streamon_failures_ > 0) {
          --streamon_failures_;
          return *err = EIO, -1L;
        }
        streaming_ = true;
        return 0;
      case VIDIOC_STREAMOFF:
        streaming_ = false;
        queued_.clear();
        ready_.clear();
        drain_signals();
        return 0;
      default:
        return *err = ENOTTY, -1L;
    }
  }

  const Options o_;
  std::mutex mutex_;
  int master_ = -1, slave_ = -1;
  std::uint32_t fourcc_ = 0, bytesperline_ = 0, sizeimage_ = 0, count_ = 0;
  v4l2_memory memory_ = V4L2_MEMORY_MMAP;
  bool streaming_ = false, unplugged_ = false;
  int streamon_failures_ = 0, streamons_ = 0;
  std::uint32_t sequence_ = 0;
  std::deque<Frame> ready_;
  std::deque<Queued> queued_;
  Record record_;
};

}  // namespace fvv::hwtest
