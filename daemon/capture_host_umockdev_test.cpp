// fvv-captured's capture host from a TOML config with hardware backends only, on emulated
// hardware wired as in a studio: the trigger line's output (an emulated GPIO chip's line, or an
// emulated FTDI bridge's pin) exposes the emulated UVC camera, which frames on every rising
// edge it sees and writes the number of edges so far into every pixel. A take is recorded to
// disk (by the capture host in this process, and by the fvv-captured program in a child) and
// read back from the session's frame log. Part of camera_v4l2_umockdev_test (runs under
// umockdev-wrapper).
#include <gtest/gtest.h>

#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <thread>

#include "core/daemon_config.h"
#include "core/frame_log.h"
#include "core/session.h"
#include "core/test_temp_dir.h"
#include "core/test_wait.h"
#include "daemon/host.h"
#include "tests/fake_ftdi.h"
#include "tests/fake_gpio.h"
#include "tests/fake_v4l2.h"

namespace fvv::daemon {
namespace {

constexpr int kHostW = 64, kHostH = 48;

// The generators run at 10 Hz: a frame is matched to its pulse by host time within half a
// period, and a 2-core machine under full load can delay the pulse thread by tens of ms.
std::string config_text(const std::filesystem::path& root, const std::string& trigger,
                        double rate_hz = 10) {
  return fmt::format(R"([daemon]
name = "capture-hw"
recording_root = "{}"

[trigger]
{}
role = "generator"
rate_hz = {}

[recording]
buffer_pool_mb = 16
o_direct = false

[[cameras]]
id = "uvc0"
backend = "v4l2"
device = "card:FVV Fake UVC"
io = "userptr"
capture_format = "grey"
stream_buffers = 4
pixel_format = "mono8"
width = {}
height = {}
fps = 30.0
exposure_us = 10000
)",
                     root.string(), trigger, rate_hz, kHostW, kHostH);
}

// Checks a take end to end from its report and its session: every pulse the wire carried
// recorded (a pulse the generator woke too late for is reported missing by the trigger, and
// then has no edge and no frame), the frames on disk in pulse order with the camera's content
// (a frame shows the number of edges before it: nothing repeated, skipped or mismatched).
void check_take(const nlohmann::ordered_json& report, const std::filesystem::path& session_dir,
                double seconds) {
  SCOPED_TRACE(report.dump());
  EXPECT_EQ(report["state"], "complete");
  const std::vector<std::uint64_t> not_sent = report["trigger_missing"];
  const auto& cam = report["cameras"]["uvc0"];
  for (std::uint64_t m : cam["missing_pulses"].get<std::vector<std::uint64_t>>()) {
    EXPECT_NE(std::find(not_sent.begin(), not_sent.end(), m), not_sent.end()) << "the camera missed pulse " << m;
  }
  EXPECT_EQ(cam["lost_by_camera"], 0);
  const std::uint64_t frames = cam["frames"];
  EXPECT_GE(frames, static_cast<std::uint64_t>(seconds * 10 * 0.7));

  auto session = Session::open(session_dir);
  ASSERT_TRUE(session.ok()) << session.error().message;
  auto log = session->open_log("uvc0", LogKind::kTake);
  ASSERT_TRUE(log.ok()) << log.error().message;
  ASSERT_EQ((*log)->frame_count(), frames);
  std::vector<std::uint8_t> px;
  ASSERT_TRUE((*log)->read_bytes(0, &px).ok());
  const std::uint64_t first_index = (*log)->meta(0).trigger_index;
  const int first_edge = px[0];
  for (std::size_t i = 0; i < (*log)->frame_count(); ++i) {
    ASSERT_TRUE((*log)->read_bytes(i, &px).ok());
    ASSERT_EQ(px.size(), static_cast<std::size_t>(kHostW * kHostH));
    const std::uint64_t index = (*log)->meta(i).trigger_index;
    const auto skipped = std::count_if(not_sent.begin(), not_sent.end(), [&](std::uint64_t m) { return m < index; });
    const std::uint64_t edge = index - first_index - static_cast<std::uint64_t>(skipped);
    EXPECT_EQ(edge, i) << "frame " << i << " has pulse " << index;
    EXPECT_EQ(px[kHostW * kHostH / 2], static_cast<std::uint8_t>(first_edge + edge)) << "frame " << i << " is not pulse " << index;
  }
}

// Records `seconds` through the capture host (in this process) and checks the take.
void record_and_check(const std::string& toml, const std::filesystem::path& root, double seconds) {
  auto config = parse_daemon_config(toml, "capture-hw.toml");
  ASSERT_TRUE(config.ok()) << config.error().message;
  auto host = CaptureHost::create(*config);
  ASSERT_TRUE(host.ok()) << host.error().message;
  ASSERT_TRUE((*host)->start_take("hw-take").ok());
  std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
  auto report = (*host)->stop_take();
  ASSERT_TRUE(report.ok()) << report.error().message;
  check_take(*report, root / "hw-take", seconds);
}

class CaptureHostOnHardware : public ::testing::Test {
 protected:
  // The camera frames 1 ms after every rising edge of the trigger wire.
  void wire(int edge_value, std::int64_t t_ns) {
    if (edge_value == 0) return;
    const std::uint8_t n = static_cast<std::uint8_t>(edges_++);
    camera_.push_frame(t_ns + 1'000'000, std::vector<std::uint8_t>(kHostW * kHostH, n));
  }

  fvv::hwtest::UmockdevBed bed_;
  fvv::hwtest::FakeV4l2 camera_{bed_, {{V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_GREY}, kHostW, kHostH}};
  fvv::testing::TempDir root_{"fvv_hw_take"};
  int edges_ = 0;
};

// Catches: a [trigger] backend = "gpiod" or a [[cameras]] backend = "v4l2" config that does not
// reach the hardware, and a take whose frames on disk do not match the pulses that made them.
TEST_F(CaptureHostOnHardware, GpiodGeneratorAndV4l2CameraRecordATake) {
  fvv::hwtest::FakeGpioChip chip(bed_);
  chip.on_write = [this](int value, std::int64_t t) { wire(value, t); };
  record_and_check(config_text(root_.path(), "backend = \"gpiod\"\nchip = \"gpiochip0\"\nline = 4"),
                   root_.path(), 1.5);
}

// A listener: another host drives the wire, this one counts its rising edges on line 6 (the
// kernel's event timestamps) while its camera frames on the same edges; pulse 20 never comes.
// Catches: a [trigger] role = "listener" that records nothing or numbers the frames otherwise
// than the wire's pulses, and a lost pulse not reported by index by both the trigger and the
// camera.
TEST_F(CaptureHostOnHardware, GpiodListenerNumbersTheFramesByTheWiresPulses) {
  fvv::hwtest::FakeGpioChip chip(bed_);
  std::string toml = config_text(root_.path(), "backend = \"gpiod\"\nchip = \"gpiochip0\"\nline = 6", 30);
  toml.replace(toml.find("role = \"generator\""), 18, "role = \"listener\"");
  auto config = parse_daemon_config(toml, "capture-hw.toml");
  ASSERT_TRUE(config.ok()) << config.error().message;
  auto host = CaptureHost::create(*config);
  ASSERT_TRUE(host.ok()) << host.error().message;
  ASSERT_TRUE((*host)->start_take("hw-take").ok());
  const std::int64_t t0 = monotonic_ns() + 50'000'000;
  for (int k = 0; k < 45; ++k) {
    const std::int64_t t = t0 + k * 33'333'333LL;
    const timespec ts{static_cast<time_t>(t / 1'000'000'000), static_cast<long>(t % 1'000'000'000)};
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr);
    if (k == 20) continue;
    gpioevent_data ev{};
    ev.timestamp = static_cast<std::uint64_t>(t);
    ev.id = GPIOEVENT_EVENT_RISING_EDGE;
    ASSERT_EQ(::write(chip.event_write_fd, &ev, sizeof(ev)), static_cast<ssize_t>(sizeof(ev)));
    camera_.push_frame(t + 1'000'000, std::vector<std::uint8_t>(kHostW * kHostH, static_cast<std::uint8_t>(k)));
  }
  // The listener must have read the last edge and the camera its frame before the take stops
  // (stopping it ends the trigger first): waited for, not slept for (a loaded machine).
  fvv::testing::wait_until(
      [&] {
        const auto st = (*host)->status();
        return st["trigger"]["pulses"] >= 44 && st["cameras"][0]["frames"] >= 44;
      },
      std::chrono::seconds(10), std::chrono::milliseconds(10));
  auto report = (*host)->stop_take();
  ASSERT_TRUE(report.ok()) << report.error().message;
  SCOPED_TRACE(report->dump());
  EXPECT_EQ((*report)["trigger_missing"], nlohmann::ordered_json::array({20}));
  const auto& cam = (*report)["cameras"]["uvc0"];
  EXPECT_EQ(cam["missing_pulses"], nlohmann::ordered_json::array({20}));
  EXPECT_EQ(cam["frames"], 44);
  auto session = Session::open(root_.path() / "hw-take");
  ASSERT_TRUE(session.ok()) << session.error().message;
  auto log = session->open_log("uvc0", LogKind::kTake);
  ASSERT_TRUE(log.ok()) << log.error().message;
  std::vector<std::uint8_t> px;
  for (std::size_t i = 0; i < (*log)->frame_count(); ++i) {
    ASSERT_TRUE((*log)->read_bytes(i, &px).ok());
    EXPECT_EQ((*log)->meta(i).trigger_index, px[0]) << "frame " << i << " is the wire's pulse " << int(px[0]);
  }
}

// The same through a USB trigger box: an FTDI bridge's pin 0.
TEST_F(CaptureHostOnHardware, UsbGeneratorAndV4l2CameraRecordATake) {
  fvv::hwtest::FakeFtdi ftdi(bed_);
  ftdi.on_pins = [this](std::uint8_t pins, std::int64_t t) { wire(pins & 1, t); };
  record_and_check(config_text(root_.path(), "backend = \"usb\"\ndevice = \"0403:6001:FVVTRIG1\"\nline = 0"),
                   root_.path(), 1.5);
}

// The fvv-captured program itself, as a technician runs it: `--config FILE --record 2 --json`
// in a child process that inherits the testbed (its ioctls are answered here, over umockdev's
// socket), with the preflight. The gpiod chip cannot take part: its line handles are
// descriptors of this process.
// Catches: the program's config reading, preflight or one-shot take failing on these backends.
TEST_F(CaptureHostOnHardware, FvvCapturedRecordsFromTheCommandLine) {
  fvv::hwtest::FakeFtdi ftdi(bed_);
  ftdi.on_pins = [this](std::uint8_t pins, std::int64_t t) { wire(pins & 1, t); };
  const std::filesystem::path config = root_.path() / "captured.toml";
  {
    std::ofstream out(config);
    out << config_text(root_.path(), "backend = \"usb\"\ndevice = \"001:004\"\nline = 0");
  }
  const std::string cmd = fmt::format("'{}' --config '{}' --record 2 --session cli-take --json 2>'{}'",
                                      FVV_CAPTURED_BINARY, config.string(),
                                      (root_.path() / "stderr.txt").string());
  FILE* child = ::popen(cmd.c_str(), "r");
  ASSERT_NE(child, nullptr);
  std::string out;
  char buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof(buf), child)) > 0;) out.append(buf, n);
  const int status = ::pclose(child);
  std::ifstream err_in(root_.path() / "stderr.txt");
  const std::string err((std::istreambuf_iterator<char>(err_in)), std::istreambuf_iterator<char>());
  ASSERT_EQ(status, 0) << err;
  const auto report = nlohmann::ordered_json::parse(out, nullptr, false);
  ASSERT_FALSE(report.is_discarded()) << out << err;
  check_take(report, root_.path() / "cli-take", 2.0);
}

}  // namespace
}  // namespace fvv::daemon
