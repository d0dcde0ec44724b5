// The usb trigger against an emulated FTDI FT232R: real libusb finds the bridge in an umockdev
// testbed's sysfs (descriptors included) and talks usbdevfs to /dev/bus/usb/001/004, whose ioctls
// this test answers as the kernel would: URBs are completed at once, control requests and bulk
// OUT bytes are recorded with their time, string descriptors answered, and the device can be
// "unplugged" (every ioctl fails with ENODEV, as after a real unplug) and plugged back. Runs
// under umockdev-wrapper (main() re-executes itself); skips (77) without umockdev.
#include <linux/usbdevice_fs.h>
#include <sys/ioctl.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <deque>
#include <mutex>
#include <set>
#include <thread>

#include "core/clock.h"
#include "tests/fake_ftdi.h"
#include "trigger/trigger.h"

namespace fvv::trigger {
namespace {

using fvv::hwtest::FakeFtdi;

class UsbTrigger : public ::testing::Test {
 protected:
  // Runs a 50 Hz generator on pin 2 for `ms`, calling `during(elapsed_ms)` about every 10 ms.
  TriggerStats run(const std::string& device, int ms, const std::function<void(int)>& during = {}) {
    TriggerOptions o;
    o.role = TriggerRole::kGenerator;
    o.rate_hz = 50;
    o.device = device;
    o.line = 2;
    auto trig = create_trigger("usb", o);
    EXPECT_TRUE(trig.ok()) << trig.error().message;
    if (!trig.ok()) return {};
    (*trig)->subscribe([this](const Pulse& p) {
      std::lock_guard l(pulses_mutex_);
      pulses_.push_back(p);
    });
    EXPECT_TRUE((*trig)->start().ok());
    const std::int64_t t0 = monotonic_ns();
    for (std::int64_t t = 0; t < ms; t = (monotonic_ns() - t0) / 1'000'000) {
      if (during) during(static_cast<int>(t));
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    (*trig)->stop();
    return (*trig)->stats();
  }

  fvv::hwtest::UmockdevBed bed_;
  fvv::hwtest::FakeFtdi ftdi_{bed_};
  std::mutex pulses_mutex_;
  std::vector<Pulse> pulses_;
};

// Catches: a wrong bit-bang mode or pin mask (the pulse on another pin, or every pin driven), a
// missing reset, a wrong baud divisor, pulses that are not one high and one low byte each, a
// pulse count that disagrees with what went over the wire, and a serial number not matched.
TEST_F(UsbTrigger, WritesTheBitbangSetupAndOneHighLowPairPerPulse) {
  const TriggerStats s = run("0403:6001:FVVTRIG1", 1000);
  std::lock_guard lock(ftdi_.mutex);
  ASSERT_EQ(ftdi_.controls.size(), 3u);
  EXPECT_EQ(ftdi_.controls[0].type, 0x40);
  EXPECT_EQ(ftdi_.controls[0].request, 0x00) << "reset first";
  EXPECT_EQ(ftdi_.controls[0].value, 0);
  EXPECT_EQ(ftdi_.controls[1].request, 0x03);
  EXPECT_EQ(ftdi_.controls[1].value, 0x4138) << "9600 baud on a 3 MHz base: 312.5";
  EXPECT_EQ(ftdi_.controls[1].index, 0);
  EXPECT_EQ(ftdi_.controls[2].request, 0x0B);
  EXPECT_EQ(ftdi_.controls[2].value, 0x0104) << "asynchronous bit-bang (1), pin 2 only (mask 0x04)";
  ASSERT_GE(ftdi_.bulk_out.size(), 31u);
  EXPECT_EQ(ftdi_.bulk_out[0].value, 0x00) << "the pin starts low";
  std::size_t highs = 0;
  for (std::size_t i = 1; i < ftdi_.bulk_out.size(); ++i) {
    EXPECT_EQ(ftdi_.bulk_out[i].value, i % 2 == 1 ? 0x04 : 0x00) << "byte " << i;
    highs += ftdi_.bulk_out[i].value == 0x04;
  }
  EXPECT_EQ(ftdi_.bulk_out.back().value, 0x00) << "the pin ends low";
  EXPECT_EQ(highs, s.pulses);
  std::lock_guard l(pulses_mutex_);
  EXPECT_EQ(pulses_.size(), s.pulses);
  // (A loaded machine may skip a pulse it woke too late for: then it is reported missing.)
  ASSERT_FALSE(pulses_.empty());
  const auto missing_inside = static_cast<std::size_t>(std::count_if(
      s.missing.begin(), s.missing.end(), [&](std::uint64_t i) { return i >= pulses_.front().index; }));
  EXPECT_EQ(s.pulses + missing_inside, s.last_index - pulses_.front().index + 1);
  EXPECT_EQ(s.disconnects, 0u);
}

// Catches: an unplugged bridge that stops the generator (or crashes it), pulses of the outage
// not reported missing by index (or indices that restart after it), a bridge that is not
// re-opened and set up again when it returns, and an outage not counted as a disconnect.
TEST_F(UsbTrigger, UnpluggedMidTakeCountsMissingPulsesAndReopens) {
  std::int64_t replug_ns = 0;
  const TriggerStats s = run("001:004", 2000, [&](int t) {
    std::lock_guard lock(ftdi_.mutex);
    if (t >= 400 && t < 900) ftdi_.unplugged = true;
    if (t >= 900 && replug_ns == 0) {
      ftdi_.unplugged = false;
      replug_ns = monotonic_ns();
    }
  });
  EXPECT_EQ(s.disconnects, 1u);
  std::lock_guard l(pulses_mutex_);
  ASSERT_GE(pulses_.size(), 20u);
  // Every index of the schedule is delivered or reported missing (a loaded machine may also
  // skip a late pulse or two elsewhere: those are missing too).
  EXPECT_EQ(pulses_.size() + s.missing.size(), pulses_.back().index - pulses_.front().index + 1);
  const std::set<std::uint64_t> missing(s.missing.begin(), s.missing.end());
  for (const Pulse& p : pulses_) EXPECT_EQ(missing.count(p.index), 0u) << p.index;
  // The outage: 0.5 s at 50 Hz, then re-opened within the 500 ms polling period (and some
  // slack for a loaded machine).
  std::uint64_t outage = 0;
  for (std::size_t i = 1; i < pulses_.size(); ++i) {
    outage = std::max(outage, pulses_[i].index - pulses_[i - 1].index - 1);
  }
  EXPECT_GE(outage, 20u);
  EXPECT_LE(outage, 80u);
  std::lock_guard lock(ftdi_.mutex);
  EXPECT_EQ(ftdi_.controls.size(), 6u) << "set up again after the re-plug";
  std::size_t highs_after = 0;
  for (const FakeFtdi::Byte& b : ftdi_.bulk_out) highs_after += b.value == 0x04 && b.t_ns > replug_ns;
  EXPECT_GE(highs_after, 5u) << "pulsing again after the re-plug";
}

// Catches: a serial number that does not match treated as a match (the wrong box pulses), and
// errors that do not list what is there.
TEST_F(UsbTrigger, SelectsByBusAddressAndSerialWithClearErrors) {
  TriggerOptions o;
  o.role = TriggerRole::kGenerator;
  o.rate_hz = 30;
  o.device = "0403:6001:OTHER";
  auto other = create_trigger("usb", o);
  ASSERT_FALSE(other.ok());
  EXPECT_EQ(other.error().code, ErrorCode::kNotFound);
  EXPECT_NE(other.error().message.find("serial \"FVVTRIG1\""), std::string::npos) << other.error().message;
  o.device = "001:009";
  EXPECT_EQ(create_trigger("usb", o).error().code, ErrorCode::kNotFound);
  o.device = "serial:FVVTRIG1";
  auto by_serial = create_trigger("usb", o);
  EXPECT_TRUE(by_serial.ok()) << by_serial.error().message;
  o.role = TriggerRole::kListener;
  EXPECT_EQ(create_trigger("usb", o).error().code, ErrorCode::kUnsupported);
}

}  // namespace
}  // namespace fvv::trigger

int main(int argc, char** argv) {
  fvv::hwtest::ensure_umockdev_preload(argc, argv);
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
