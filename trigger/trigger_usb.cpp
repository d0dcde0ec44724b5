// The "usb" trigger: a pulse generator on one pin of an FTDI USB-serial bridge (FT232R, FT232H,
// FT2232H, FT230X: vendor 0x0403) in asynchronous bit-bang mode, through libusb-1.0. The FTDI
// vendor requests are written here (no libftdi): reset (0x00), baud rate (0x03: the bit-bang
// sampling clock, 16x the baud rate on the R/X series), bit mode (0x0B, value mode << 8 | mask:
// only the trigger pin is an output). Each edge is one byte on bulk OUT endpoint 0x02: the pin's
// bit set (high) or clear (low); PulseGenerator (pulse_generator.h) times them.
//
// The bridge is chosen by `device`: "VVVV:PPPP" (the first such), "VVVV:PPPP:SERIAL",
// "serial:SERIAL" (any FTDI bridge with that serial number) or "BBB:DDD" (bus and device
// number). The kernel's ftdi_sio driver is detached from the interface while fvv holds it.
//
// Hot-plug: a transfer that fails because the device is gone (unplugged, or its hub lost
// power) marks it gone; the generator logs it, counts the pulses it could not send as missing
// (by index), and re-opens the bridge every 500 ms by polling the bus until it is back (polling
// works with and without libusb's hot-plug support, and on every kernel).
#include <libusb-1.0/libusb.h>

#include <algorithm>
#include <array>
#include <cstdlib>
#include <cstring>
#include <memory>

#include "trigger/pulse_generator.h"
#include "trigger/trigger.h"

namespace fvv::trigger {
namespace {

constexpr std::uint16_t kFtdiVendor = 0x0403;
constexpr std::array<std::uint16_t, 5> kFtdiProducts = {0x6001, 0x6014, 0x6010, 0x6011, 0x6015};
constexpr std::uint8_t kVendorOut = 0x40;  // host-to-device, vendor, to the device
constexpr std::uint8_t kSioReset = 0x00, kSioSetBaudRate = 0x03, kSioSetBitMode = 0x0B;
constexpr std::uint8_t kBitModeAsyncBitbang = 0x01;
constexpr std::uint8_t kEndpointOut = 0x02;
constexpr unsigned kTimeoutMs = 200;
// The bit-bang clock: 9600 baud (x16 on FT232R) writes a byte in about 6.5 us, far below any
// trigger period; what the pin shows is timed by the host's writes.
constexpr int kBaud = 9600;

struct ContextCloser {
  void operator()(libusb_context* c) const { libusb_exit(c); }
};
struct HandleCloser {
  void operator()(libusb_device_handle* h) const { libusb_close(h); }
};

// What `device` asks for (see the file comment).
struct Selector {
  int vendor = -1, product = -1;  // -1: any FTDI product
  std::string serial;
  int bus = -1, address = -1;
};

Result<Selector> parse_selector(const std::string& s) {
  Selector sel;
  const auto colon = s.find(':');
  auto number = [](const std::string& t, int base, int* out) {
    char* end = nullptr;
    const long v = std::strtol(t.c_str(), &end, base);
    if (t.empty() || *end != '\0' || v < 0 || v > 0xffff) return false;
    *out = static_cast<int>(v);
    return true;
  };
  if (s.rfind("serial:", 0) == 0 && s.size() > 7) {
    sel.serial = s.substr(7);
  } else if (colon != std::string::npos && colon <= 3 && number(s.substr(0, colon), 10, &sel.bus) &&
             number(s.substr(colon + 1), 10, &sel.address)) {
  } else if (colon == 4 && number(s.substr(0, 4), 16, &sel.vendor) &&
             number(s.substr(5, 4), 16, &sel.product) && (s.size() == 9 || s[9] == ':')) {
    if (s.size() > 10) sel.serial = s.substr(10);
  } else {
    return make_error(ErrorCode::kInvalidArgument,
                      "usb trigger: device \"{}\": expected \"VVVV:PPPP[:SERIAL]\", \"serial:SERIAL\" "
                      "or \"BBB:DDD\"",
                      s);
  }
  return sel;
}

// The FTDI baud-rate divisor encoding (3 MHz base clock, eighths as a 3-bit code).
void baud_divisor(int baud, std::uint16_t* value, std::uint16_t* index) {
  static const std::uint8_t frac_code[8] = {0, 3, 2, 4, 1, 5, 6, 7};
  const int eighths = static_cast<int>((3'000'000LL * 8 + baud / 2) / baud);
  const int whole = eighths / 8, code = frac_code[eighths % 8];
  *value = static_cast<std::uint16_t>((whole & 0x3fff) | ((code & 3) << 14));
  *index = static_cast<std::uint16_t>(code >> 2);
}

class UsbTrigger final : public detail::PulseGenerator {
 public:
  UsbTrigger(TriggerOptions o, Selector sel) : PulseGenerator(std::move(o)), sel_(std::move(sel)) {}
  ~UsbTrigger() override {
    stop();
    handle_.reset();
  }

  std::string_view backend() const override { return "usb"; }
  std::string device() const override { return fmt::format("FTDI {} pin {}", o_.device, o_.line); }

  Status init() {
    libusb_context* ctx = nullptr;
    if (const int r = libusb_init(&ctx); r != 0) {
      return make_error(ErrorCode::kIo, "usb trigger: libusb_init: {}", libusb_strerror(r));
    }
    ctx_.reset(ctx);
    return open_output();
  }

  Status open_output() override {
    if (handle_) return {};
    FVV_ASSIGN_OR_RETURN(libusb_device_handle* h, find_and_open());
    std::unique_ptr<libusb_device_handle, HandleCloser> handle(h);
    libusb_set_auto_detach_kernel_driver(h, 1);  // ftdi_sio gives the interface up while we hold it
    if (const int r = libusb_claim_interface(h, 0); r != 0) {
      return make_error(r == LIBUSB_ERROR_BUSY ? ErrorCode::kBusy : ErrorCode::kIo,
                        "usb trigger: cannot claim {}: {} (another program uses it?)", o_.device,
                        libusb_strerror(r));
    }
    std::uint16_t value = 0, index = 0;
    baud_divisor(kBaud, &value, &index);
    const std::uint16_t mask = static_cast<std::uint16_t>(1u << o_.line);
    struct Request {
      std::uint8_t request;
      std::uint16_t value, index;
      const char* what;
    };
    // The index names the interface (1 = A) except in the FT232R/FT230X baud request, whose
    // index is the divisor's high bits alone (the H series shifts them and adds the interface).
    const bool single = product_ == 0x6001 || product_ == 0x6015;
    const Request setup[] = {{kSioReset, 0, 1, "reset"},
                             {kSioSetBaudRate, value, static_cast<std::uint16_t>(single ? index : (index << 8 | 1)),
                              "set baud rate"},
                             {kSioSetBitMode, static_cast<std::uint16_t>(kBitModeAsyncBitbang << 8 | mask), 1,
                              "set bit-bang mode"}};
    for (const Request& q : setup) {
      const int r = libusb_control_transfer(h, kVendorOut, q.request, q.value, q.index, nullptr, 0, kTimeoutMs);
      if (r < 0) {
        return make_error(ErrorCode::kIo, "usb trigger: {}: {} failed: {}", o_.device, q.what, libusb_strerror(r));
      }
    }
    handle_ = std::move(handle);
    if (set_level(false) != Level::kOk) {
      handle_.reset();
      return make_error(ErrorCode::kIo, "usb trigger: {}: the first write to the pins failed", o_.device);
    }
    return {};
  }

 private:
  Result<libusb_device_handle*> find_and_open() {
    libusb_device** list = nullptr;
    const ssize_t n = libusb_get_device_list(ctx_.get(), &list);
    if (n < 0) return make_error(ErrorCode::kIo, "usb trigger: listing USB devices: {}", libusb_strerror(static_cast<int>(n)));
    std::unique_ptr<libusb_device*, void (*)(libusb_device**)> guard(list, [](libusb_device** l) { libusb_free_device_list(l, 1); });
    std::string seen;
    int last_error = 0;
    for (ssize_t i = 0; i < n; ++i) {
      libusb_device_descriptor d{};
      if (libusb_get_device_descriptor(list[i], &d) != 0 || d.idVendor != kFtdiVendor) continue;
      const bool known = std::find(kFtdiProducts.begin(), kFtdiProducts.end(), d.idProduct) != kFtdiProducts.end();
      if (sel_.vendor >= 0 ? (d.idVendor != sel_.vendor || d.idProduct != sel_.product) : !known) continue;
      if (sel_.bus >= 0 && (libusb_get_bus_number(list[i]) != sel_.bus || libusb_get_device_address(list[i]) != sel_.address)) {
        continue;
      }
      libusb_device_handle* h = nullptr;
      if (const int r = libusb_open(list[i], &h); r != 0) {
        last_error = r;
        continue;
      }
      char serial[128] = "";
      if (d.iSerialNumber != 0) {
        libusb_get_string_descriptor_ascii(h, d.iSerialNumber, reinterpret_cast<unsigned char*>(serial), sizeof(serial));
      }
      if (!sel_.serial.empty() && sel_.serial != serial) {
        seen += fmt::format("{}{:04x}:{:04x} serial \"{}\"", seen.empty() ? "" : ", ", d.idVendor, d.idProduct, serial);
        libusb_close(h);
        continue;
      }
      product_ = d.idProduct;
      return h;
    }
    return make_error(last_error == LIBUSB_ERROR_ACCESS ? ErrorCode::kIo : ErrorCode::kNotFound,
                      "usb trigger: no FTDI bridge matches \"{}\"{}{} (check `lsusb -d 0403:`{})", o_.device,
                      seen.empty() ? "" : "; found ", seen,
                      last_error == LIBUSB_ERROR_ACCESS ? ", and that the fvv user may open it: systemd/70-fvv.rules" : "");
  }

  Level set_level(bool high) override {
    if (!handle_) return Level::kGone;
    std::uint8_t byte = high ? static_cast<std::uint8_t>(1u << o_.line) : 0;
    int sent = 0;
    const int r = libusb_bulk_transfer(handle_.get(), kEndpointOut, &byte, 1, &sent, kTimeoutMs);
    return r == 0 && sent == 1 ? Level::kOk : Level::kGone;
  }

  void close_output() override {
    if (handle_) libusb_release_interface(handle_.get(), 0);
    handle_.reset();
  }

  const Selector sel_;
  std::uint16_t product_ = 0;
  std::unique_ptr<libusb_context, ContextCloser> ctx_;
  std::unique_ptr<libusb_device_handle, HandleCloser> handle_;
};

}  // namespace

namespace detail {
Result<std::unique_ptr<Trigger>> make_usb_trigger(const TriggerOptions& options) {
  if (options.role != TriggerRole::kGenerator) {
    return make_error(ErrorCode::kUnsupported,
                      "usb trigger: only role = \"generator\" (an FTDI bridge drives the trigger "
                      "line; listen with a gpiod line or the cameras' own input)");
  }
  if (options.line < 0 || options.line > 7) {
    return make_error(ErrorCode::kOutOfRange, "usb trigger: line {} is not an FTDI bit-bang pin (0..7)", options.line);
  }
  FVV_ASSIGN_OR_RETURN(Selector sel, parse_selector(options.device));
  auto t = std::make_unique<UsbTrigger>(options, std::move(sel));
  FVV_TRY(t->init());
  return std::unique_ptr<Trigger>(std::move(t));
}
}  // namespace detail

}  // namespace fvv::trigger
