// Test helper: the kernel side of an 8-line GPIO chip at /dev/gpiochip0 of an umockdev testbed
// (tests/umockdev_bed.h), GPIO character device uAPI v1 as libgpiod 1.6 uses it: chip and line
// info, a line handle whose value writes are recorded with their time, and an edge-event request
// whose events a test writes into event_write_fd itself, with kernel timestamps it chooses.
#pragma once

#include <fcntl.h>
#include <linux/gpio.h>
#include <unistd.h>

#include <cstring>
#include <deque>
#include <filesystem>
#include <functional>
#include <mutex>
#include <set>
#include <vector>

#include "core/clock.h"
#include "tests/umockdev_bed.h"

namespace fvv::hwtest {

class FakeGpioChip {
 public:
  explicit FakeGpioChip(UmockdevBed& bed) {
    bed.add_from_string(
        "P: /devices/platform/fvv-gpio/gpiochip0\n"
        "N: gpiochip0\n"
        "E: DEVNAME=/dev/gpiochip0\n"
        "E: SUBSYSTEM=gpio\n"
        "A: dev=254:0\n");
    // libgpiod checks that /sys/bus/gpio/devices/<chip>/subsystem resolves to /sys/bus/gpio
    // and that the chip's dev attribute (with the kernel's trailing newline) has the node's
    // numbers; umockdev links a device's subsystem to /sys/class/<subsystem>, so point it at
    // the bus as the kernel does.
    umockdev_testbed_set_attribute(bed.get(), "/sys/devices/platform/fvv-gpio/gpiochip0", "dev",
                                   "254:0\n");
    const std::filesystem::path sys = bed.sys();
    const std::filesystem::path dev = sys / "devices/platform/fvv-gpio/gpiochip0";
    std::filesystem::create_directories(sys / "bus/gpio/devices");
    std::filesystem::remove(dev / "subsystem");
    std::filesystem::create_directory_symlink("../../../../bus/gpio", dev / "subsystem");
    if (!std::filesystem::exists(sys / "bus/gpio/devices/gpiochip0")) {
      std::filesystem::create_directory_symlink("../../../devices/platform/fvv-gpio/gpiochip0",
                                                sys / "bus/gpio/devices/gpiochip0");
    }
    bed.attach("/dev/gpiochip0", [this](Ioctl& io, int* err) { return ioctl(io, err); });
    int p[2];
    EXPECT_EQ(pipe2(p, O_CLOEXEC), 0);
    event_read_fd = p[0];  // closed by libgpiod when the line is released
    event_write_fd = p[1];
    // Line handles are further opens of the emulated chip, so that their ioctls reach us too
    // (this works in the tested process only: the descriptors are this process's).
    for (int i = 0; i < 3; ++i) {
      const int fd = ::open("/dev/gpiochip0", O_RDWR | O_CLOEXEC);
      EXPECT_GE(fd, 0) << std::strerror(errno);
      handle_fds.push_back(fd);
    }
  }
  ~FakeGpioChip() {
    if (event_write_fd >= 0) ::close(event_write_fd);
    for (int fd : handle_fds) ::close(fd);
  }
  FakeGpioChip(const FakeGpioChip&) = delete;
  FakeGpioChip& operator=(const FakeGpioChip&) = delete;

  // Called (on the bed's thread, under `mutex`) for every value the client writes: the wire.
  std::function<void(int value, std::int64_t t_ns)> on_write;

  std::mutex mutex;
  std::deque<int> handle_fds;  // descriptors handed out as line handles (opens of the chip)
  int event_read_fd = -1, event_write_fd = -1;
  std::vector<gpiohandle_request> handle_requests;
  std::vector<gpioevent_request> event_requests;
  struct Write {
    int value;
    std::int64_t t_ns;
  };
  std::vector<Write> writes;
  std::set<unsigned> requested;

  long ioctl(Ioctl& io, int* err) {
    std::lock_guard lock(mutex);
    switch (io.request) {
      case GPIO_GET_CHIPINFO_IOCTL: {
        auto* info = io.data<gpiochip_info>();
        if (!info) return *err = EFAULT, -1;
        std::memset(info, 0, sizeof(*info));
        std::strcpy(info->name, "gpiochip0");
        std::strcpy(info->label, "fvv-test-gpio");
        info->lines = 8;
        return 0;
      }
      case GPIO_GET_LINEINFO_IOCTL: {
        auto* info = io.data<gpioline_info>();
        if (!info) return *err = EFAULT, -1;
        if (info->line_offset >= 8) return *err = EINVAL, -1;
        const unsigned off = info->line_offset;
        std::memset(info, 0, sizeof(*info));
        info->line_offset = off;
        std::snprintf(info->name, sizeof(info->name), "TRIG%u", off);
        if (requested.count(off)) {
          info->flags = GPIOLINE_FLAG_KERNEL;
          std::strcpy(info->consumer, "fvv-captured");
        }
        return 0;
      }
      case GPIO_GET_LINEHANDLE_IOCTL: {
        auto* req = io.data<gpiohandle_request>();
        if (!req) return *err = EFAULT, -1;
        if (handle_fds.empty() || req->lines != 1) return *err = EBUSY, -1;
        handle_requests.push_back(*req);
        requested.insert(req->lineoffsets[0]);
        req->fd = handle_fds.front();
        handle_fds.pop_front();
        return 0;
      }
      case GPIO_GET_LINEEVENT_IOCTL: {
        auto* req = io.data<gpioevent_request>();
        if (!req) return *err = EFAULT, -1;
        event_requests.push_back(*req);
        requested.insert(req->lineoffset);
        req->fd = event_read_fd;
        return 0;
      }
      case GPIOHANDLE_SET_LINE_VALUES_IOCTL: {
        auto* d = io.data<gpiohandle_data>();
        if (!d) return *err = EFAULT, -1;
        writes.push_back({d->values[0], monotonic_ns()});
        if (on_write) on_write(d->values[0], writes.back().t_ns);
        return 0;
      }
      case GPIOHANDLE_GET_LINE_VALUES_IOCTL: {
        auto* d = io.data<gpiohandle_data>();
        if (!d) return *err = EFAULT, -1;
        std::memset(d, 0, sizeof(*d));
        d->values[0] = writes.empty() ? 0 : static_cast<std::uint8_t>(writes.back().value);
        return 0;
      }
      default:
        return *err = ENOTTY, -1;
    }
  }
};

}  // namespace fvv::hwtest
