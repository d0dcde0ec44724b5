// Test helper: an FTDI FT232R (0403:6001, serial FVVTRIG1) on bus 1 as device 4 of an umockdev
// testbed (tests/umockdev_bed.h): real libusb finds it in sysfs (descriptors included) and talks
// usbdevfs to /dev/bus/usb/001/004, whose ioctls this answers as the kernel would: URBs are
// completed at once, control requests and bulk OUT bytes recorded with their time, string
// descriptors answered, and `unplugged` makes every ioctl fail with ENODEV, as after a real
// unplug, until it is cleared (plugged back).
#pragma once

#include <linux/usbdevice_fs.h>
#include <sys/ioctl.h>

#include <algorithm>
#include <cstring>
#include <deque>
#include <functional>
#include <mutex>
#include <vector>

#include "core/clock.h"
#include "tests/umockdev_bed.h"

namespace fvv::hwtest {

class FakeFtdi {
 public:
  explicit FakeFtdi(UmockdevBed& bed) {
    bed.add_from_string(
        "P: /devices/pci0000:00/0000:00:14.0/usb1/1-4\n"
        "N: bus/usb/001/004\n"
        "E: DEVNAME=/dev/bus/usb/001/004\n"
        "E: DEVTYPE=usb_device\n"
        "E: DRIVER=usb\n"
        "E: PRODUCT=403/6001/600\n"
        "E: BUSNUM=001\n"
        "E: DEVNUM=004\n"
        "E: SUBSYSTEM=usb\n"
        "A: busnum=1\n"
        "A: devnum=4\n"
        "A: speed=12\n"
        "A: idVendor=0403\n"
        "A: idProduct=6001\n"
        "A: bConfigurationValue=1\n"
        "A: bNumConfigurations=1\n"
        "A: serial=FVVTRIG1\n"
        "A: dev=189:3\n"
        // Device, configuration, interface (vendor class) and bulk endpoints 0x81 / 0x02.
        "H: descriptors=120100020000000803040160000601020301"
        "09022000010100A02D0904000002FFFFFF020705810240000007050202400000\n");
    bed.attach("/dev/bus/usb/001/004", [this](Ioctl& io, int* err) { return ioctl(io, err); });
  }


  // Called (on the bed's thread, under `mutex`) for every byte written to the pins: the wire.
  std::function<void(std::uint8_t pins, std::int64_t t_ns)> on_pins;

  struct Control {
    std::uint8_t type, request;
    std::uint16_t value, index;
  };
  struct Byte {
    std::uint8_t value;
    std::int64_t t_ns;
  };
  std::mutex mutex;
  bool unplugged = false;
  std::vector<Control> controls;
  std::vector<Byte> bulk_out;
  std::deque<unsigned long> done;  // client addresses of completed URBs

  static std::vector<std::uint8_t> string_descriptor(std::uint16_t value) {
    const std::uint8_t index = value & 0xff;
    if (index == 0) return {4, 3, 0x09, 0x04};  // language: en-US
    const char* s = index == 1 ? "FTDI" : index == 2 ? "FT232R USB UART" : "FVVTRIG1";
    std::vector<std::uint8_t> d{static_cast<std::uint8_t>(2 + 2 * std::strlen(s)), 3};
    for (const char* c = s; *c; ++c) d.insert(d.end(), {static_cast<std::uint8_t>(*c), 0});
    return d;
  }

  long ioctl(Ioctl& io, int* err) {
    std::lock_guard lock(mutex);
    // After an unplug the kernel still hands out URBs that had completed (usbdevfs
    // proc_reapurbnonblock), and answers everything else with ENODEV.
    const bool reap = io.request == USBDEVFS_REAPURB || io.request == USBDEVFS_REAPURBNDELAY;
    if (unplugged && !(reap && !done.empty())) return *err = ENODEV, -1;
    switch (io.request) {
      case USBDEVFS_GET_CAPABILITIES: {
        auto* caps = io.data<std::uint32_t>();
        if (!caps) return *err = EFAULT, -1;
        *caps = 0;
        return 0;
      }
      case USBDEVFS_SUBMITURB: {
        auto* urb = io.data<usbdevfs_urb>();
        if (!urb) return *err = EFAULT, -1;
        const auto len = static_cast<std::size_t>(urb->buffer_length);
        std::uint8_t* buf = len ? io.pointee(io.resolved(), offsetof(usbdevfs_urb, buffer), len) : nullptr;
        urb->status = 0;
        urb->actual_length = 0;
        if (urb->type == USBDEVFS_URB_TYPE_CONTROL && buf && len >= 8) {
          const std::uint16_t value = static_cast<std::uint16_t>(buf[2] | buf[3] << 8);
          const std::uint16_t index = static_cast<std::uint16_t>(buf[4] | buf[5] << 8);
          const std::uint16_t length = static_cast<std::uint16_t>(buf[6] | buf[7] << 8);
          if (buf[0] == 0x80 && buf[1] == 6 && (value >> 8) == 3) {  // GET_DESCRIPTOR (string)
            const std::vector<std::uint8_t> d = string_descriptor(value);
            const std::size_t n = std::min<std::size_t>({d.size(), length, len - 8});
            std::memcpy(buf + 8, d.data(), n);
            urb->actual_length = static_cast<int>(n);
          } else {
            controls.push_back({buf[0], buf[1], value, index});
          }
        } else if (urb->type == USBDEVFS_URB_TYPE_BULK && urb->endpoint == 0x02 && buf) {
          for (std::size_t i = 0; i < len; ++i) {
            bulk_out.push_back({buf[i], monotonic_ns()});
            if (on_pins) on_pins(buf[i], bulk_out.back().t_ns);
          }
          urb->actual_length = static_cast<int>(len);
        } else {
          return *err = EINVAL, -1;
        }
        done.push_back(io.resolved()->client_addr);
        return 0;
      }
      case USBDEVFS_REAPURB:
      case USBDEVFS_REAPURBNDELAY: {
        if (done.empty()) return *err = EAGAIN, -1;
        auto* slot = io.data<unsigned long>();
        if (!slot) return *err = EFAULT, -1;
        *slot = done.front();
        done.pop_front();
        return 0;
      }
      case USBDEVFS_DISCARDURB:
        return *err = EINVAL, -1;  // everything completed at once
      case USBDEVFS_CLAIMINTERFACE:
      case USBDEVFS_RELEASEINTERFACE:
      case USBDEVFS_DISCONNECT_CLAIM:
      case USBDEVFS_IOCTL:
        return 0;
      default:
        return *err = ENOTTY, -1;
    }
  }
};

}  // namespace fvv::hwtest
