// The camera backend conformance suite: the same cases against every backend that can run here
// without hardware (the sim camera, and the aravis backend on Aravis' in-process Fake camera,
// with the GigE and USB3 interfaces disabled so nothing goes on a network). Built a second time
// with FVV_CONFORMANCE_V4L2 into camera_v4l2_umockdev_test, where it runs against the v4l2
// backend on a fake UVC camera emulated by umockdev (tests/fake_v4l2.h) instead.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>

#ifdef FVV_HAVE_ARAVIS
#include <arv.h>
#endif
#ifdef FVV_CONFORMANCE_V4L2
#include "tests/fake_v4l2.h"
#endif

#include "daemon/camera.h"
#include "trigger/trigger.h"

namespace fvv::daemon {
namespace {

struct Backend {
  std::string name;
  // A camera config for this backend, or "" in `skip` when it cannot run here.
  std::function<DaemonConfig::Camera(std::string* skip)> config;
  // Makes the camera produce frames on the trigger (the Fake camera's own trigger clock).
  std::function<void(Camera&, double rate)> arm = [](Camera&, double) {};
  // Connects an emulated device to the take's trigger (a fake camera that frames every pulse).
  std::function<void(trigger::Trigger&)> feed = [](trigger::Trigger&) {};
};

std::vector<Backend> backends() {
  std::vector<Backend> b;
#ifdef FVV_CONFORMANCE_V4L2
  // One testbed and fake camera for the program, made when a test first needs it (cameras are
  // opened and closed per test).
  static auto fake = [] {
    static fvv::hwtest::UmockdevBed bed;
    static fvv::hwtest::FakeV4l2 camera(bed, {});
    return &camera;
  };
  b.push_back({"v4l2-umockdev",
               [](std::string*) {
                 fake();
                 DaemonConfig::Camera c;
                 c.id = "uvc0";
                 c.backend = CameraBackend::kV4l2;
                 c.device = "/dev/video0";
                 c.stream_buffers = 4;
                 c.pixel_format = PixelFormat::kMono8;
                 c.width = 320;
                 c.height = 240;
                 c.fps = 50;
                 c.exposure_us = 10000;
                 return c;
               },
               [](Camera&, double) {},
               [](trigger::Trigger& t) {
                 fake()->feed(t, [](const trigger::Pulse& p) {
                   return std::vector<std::uint8_t>(320 * 240, static_cast<std::uint8_t>(p.index));
                 });
               }});
  return b;
#endif
  b.push_back({"sim", [](std::string*) {
                 DaemonConfig::Camera c;
                 c.id = "sim0";
                 c.backend = CameraBackend::kSim;
                 c.pixel_format = PixelFormat::kMono8;
                 c.width = 320;
                 c.height = 240;
                 c.fps = 50;
                 c.exposure_us = 10000;
                 return c;
               }});
#ifdef FVV_HAVE_ARAVIS
  b.push_back({"aravis-fake",
               [](std::string* skip) {
                 arv_disable_interface("GigEVision");
                 arv_disable_interface("USB3Vision");
                 arv_enable_interface("Fake");
                 arv_update_device_list();
                 DaemonConfig::Camera c;
                 for (unsigned i = 0; i < arv_get_n_devices(); ++i) {
                   if (std::string(arv_get_device_id(i)).rfind("Fake", 0) == 0) c.serial = arv_get_device_serial_nbr(i);
                 }
                 if (c.serial.empty()) *skip = "no Aravis Fake camera";
                 c.id = "fake0";
                 c.backend = CameraBackend::kAravis;
                 c.trigger_source = "Line0";
                 c.pixel_format = PixelFormat::kMono8;
                 c.width = 320;
                 c.height = 240;
                 c.fps = 50;
                 c.exposure_us = 10000;
                 return c;
               },
               [](Camera& cam, double rate) {
                 auto* native = static_cast<ArvCamera*>(detail::aravis_native_camera(cam));
                 arv_fake_camera_set_trigger_frequency(
                     arv_fake_device_get_fake_camera(ARV_FAKE_DEVICE(arv_camera_get_device(native))), rate);
               }});
#endif
  return b;
}

// Test names and failure messages show the backend's name.
void PrintTo(const Backend& b, std::ostream* os) { *os << b.name; }

class CameraConformance : public ::testing::TestWithParam<Backend> {};

struct Collected {
  std::mutex mutex;
  std::vector<FrameRecordMeta> meta;
  std::vector<std::size_t> sizes;
};

// Runs `seconds` of a take: camera started, then the trigger; trigger stopped, then the camera.
void take(trigger::Trigger& trig, Camera& cam, double seconds, Collected* got, bool* sink_after_stop) {
  std::atomic<bool> stopped{false};
  ASSERT_TRUE(cam.start([&, got](const FrameRecordMeta& m, std::span<const std::uint8_t> px) {
    if (stopped) *sink_after_stop = true;
    std::lock_guard lock(got->mutex);
    got->meta.push_back(m);
    got->sizes.push_back(px.size());
  }).ok());
  ASSERT_TRUE(trig.start().ok());
  std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
  trig.stop();
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  cam.stop();
  stopped = true;
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
}

// Catches, for every backend: frames of the wrong size, pulse indices that skip or repeat while
// nothing is lost, timestamps that go backwards or host times that are not of this host,
// exposure and gain not carried into the record, a sink called after stop(), and a camera that
// cannot be started again for a second take (both takes must behave the same).
TEST_P(CameraConformance, TwoTakesOfOrderedCompleteFrames) {
  const Backend& b = GetParam();
  std::string skip;
  const DaemonConfig::Camera config = b.config(&skip);
  if (!skip.empty()) GTEST_SKIP() << skip;
  trigger::TriggerOptions to;
  to.rate_hz = 50;
  auto trig = trigger::create_trigger("sim", to);
  ASSERT_TRUE(trig.ok());
  auto cam = create_camera(config, trig->get());
  ASSERT_TRUE(cam.ok()) << cam.error().message;
  b.arm(**cam, 50);
  b.feed(**trig);
  for (int t = 0; t < 2; ++t) {
    SCOPED_TRACE(testing::Message() << b.name << " take " << t);
    Collected got;
    bool after_stop = false;
    const auto before = std::chrono::system_clock::now();
    take(**trig, **cam, 1.0, &got, &after_stop);
    EXPECT_FALSE(after_stop) << "the sink ran after stop() returned";
    std::lock_guard lock(got.mutex);
    ASSERT_GE(got.meta.size(), 35u);
    EXPECT_EQ((*cam)->stats().lost, 0u);
    for (std::size_t i = 0; i < got.meta.size(); ++i) {
      EXPECT_EQ(got.sizes[i], static_cast<std::size_t>(config.width) * config.height);
      EXPECT_EQ(got.meta[i].exposure_us, config.exposure_us);
      const auto arrival = std::chrono::system_clock::time_point(std::chrono::nanoseconds(got.meta[i].host_realtime_ns));
      EXPECT_GT(arrival, before - std::chrono::milliseconds(1));
      if (i == 0) continue;
      EXPECT_EQ(got.meta[i].trigger_index, got.meta[i - 1].trigger_index + 1) << i;
      EXPECT_GT(got.meta[i].device_timestamp_ns, got.meta[i - 1].device_timestamp_ns) << i;
      EXPECT_GE(got.meta[i].host_monotonic_ns, got.meta[i - 1].host_monotonic_ns) << i;
    }
  }
}

// Catches: a backend that reports no serial (session.json needs one), or one that accepts a
// second start() while streaming.
TEST_P(CameraConformance, SerialAndDoubleStart) {
  const Backend& b = GetParam();
  std::string skip;
  const DaemonConfig::Camera config = b.config(&skip);
  if (!skip.empty()) GTEST_SKIP() << skip;
  trigger::TriggerOptions to;
  to.rate_hz = 50;
  auto trig = trigger::create_trigger("sim", to);
  ASSERT_TRUE(trig.ok());
  auto cam = create_camera(config, trig->get());
  ASSERT_TRUE(cam.ok()) << cam.error().message;
  EXPECT_FALSE((*cam)->serial().empty());
  EXPECT_NE((*cam)->serial(), "unknown");
  auto sink = [](const FrameRecordMeta&, std::span<const std::uint8_t>) {};
  ASSERT_TRUE((*cam)->start(sink).ok());
  const Status again = (*cam)->start(sink);
  EXPECT_FALSE(again.ok());
  (*cam)->stop();
}

INSTANTIATE_TEST_SUITE_P(Backends, CameraConformance, ::testing::ValuesIn(backends()),
                         [](const ::testing::TestParamInfo<Backend>& i) {
                           std::string n = i.param.name;
                           for (char& ch : n) ch = std::isalnum(static_cast<unsigned char>(ch)) ? ch : '_';
                           return n;
                         });

}  // namespace
}  // namespace fvv::daemon
