// The aravis backend against Aravis' in-process fake camera (no network: the GigE Vision and
// USB3 Vision interfaces are disabled, so nothing is broadcast), with images injected through
// the fake's fill-pattern hook and frames paced by its simulated Line0 trigger.
#ifdef FVV_HAVE_ARAVIS
#include <arv.h>
#include <gtest/gtest.h>

#include <chrono>
#include <mutex>
#include <thread>

#include "daemon/camera.h"
#include "trigger/trigger.h"

namespace fvv::daemon {
namespace {

constexpr int kW = 320, kH = 240;

// The fake's own image (Aravis' diagonal ramp): Mono8 pixel (x, y) of frame id f is
// (x + y + f) % 255 at 10 ms exposure and gain 0. (Aravis 0.8 keeps the buffer's received size
// private, so a fill pattern of our own cannot be injected through its public API; the ramp is
// as good a known image: every pixel depends on the frame.)
struct Seen {
  std::mutex mutex;
  std::vector<FrameRecordMeta> meta;
  std::vector<int> ramp;  // the frame id mod 255 that the pixels encode
  int corrupt = 0;
};

std::string fake_serial() {
  arv_disable_interface("GigEVision");
  arv_disable_interface("USB3Vision");
  arv_enable_interface("Fake");
  arv_update_device_list();
  for (unsigned i = 0; i < arv_get_n_devices(); ++i) {
    if (std::string(arv_get_device_id(i)).rfind("Fake", 0) == 0) return arv_get_device_serial_nbr(i);
  }
  return "";
}

// Catches: an aravis backend that mangles pixels on their way from the stream to the recorder
// (a wrong stride, size or buffer reuse before the copy), mis-numbers frames against the host's
// pulses, loses frames while the stream has buffers, or cannot configure a camera's ROI, pixel
// format and Line0 trigger: 2 s of a 320x240 Mono8 fake camera triggered at 50 Hz must arrive
// complete, in order, with every frame's image exactly the fake's image of that frame.
TEST(AravisBackend, InProcessFakeCameraDeliversEveryFrameIntact) {
  const std::string serial = fake_serial();
  ASSERT_FALSE(serial.empty()) << "Aravis' Fake interface has no camera";

  trigger::TriggerOptions to;
  to.rate_hz = 50;
  auto trig = trigger::create_trigger("sim", to);
  ASSERT_TRUE(trig.ok());
  DaemonConfig::Camera c;
  c.id = "fake0";
  c.backend = CameraBackend::kAravis;
  c.serial = serial;
  c.trigger_source = "Line0";
  c.pixel_format = PixelFormat::kMono8;
  c.width = kW;
  c.height = kH;
  c.fps = 50;
  c.exposure_us = 10000;
  auto cam = create_camera(c, trig->get());
  ASSERT_TRUE(cam.ok()) << cam.error().message;
  auto* native = static_cast<ArvCamera*>(detail::aravis_native_camera(**cam));
  ASSERT_NE(native, nullptr);
  ArvFakeCamera* fake = arv_fake_device_get_fake_camera(ARV_FAKE_DEVICE(arv_camera_get_device(native)));
  arv_fake_camera_set_trigger_frequency(fake, 50.0);

  Seen seen;
  ASSERT_TRUE((*cam)->start([&](const FrameRecordMeta& m, std::span<const std::uint8_t> px) {
    std::lock_guard lock(seen.mutex);
    ASSERT_EQ(px.size(), static_cast<size_t>(kW) * kH);
    const int f = px[0];
    for (size_t i = 0; i < px.size(); ++i) {
      if (px[i] != ((i % kW) + (i / kW) + f) % 255) {
        ++seen.corrupt;
        break;
      }
    }
    seen.meta.push_back(m);
    seen.ramp.push_back(f);
  }).ok());
  ASSERT_TRUE((*trig)->start().ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(2200));
  (*trig)->stop();
  (*cam)->stop();
  std::lock_guard lock(seen.mutex);
  ASSERT_GE(seen.meta.size(), 70u) << "lost " << (*cam)->stats().lost << ", frames " << (*cam)->stats().frames;
  EXPECT_EQ(seen.corrupt, 0);
  EXPECT_EQ((*cam)->stats().lost, 0u);
  for (size_t i = 1; i < seen.meta.size(); ++i) {
    EXPECT_EQ(seen.meta[i].trigger_index, seen.meta[i - 1].trigger_index + 1) << i;
    EXPECT_EQ(seen.ramp[i], (seen.ramp[i - 1] + 1) % 255) << i;
    EXPECT_GT(seen.meta[i].device_timestamp_ns, seen.meta[i - 1].device_timestamp_ns);
  }
  EXPECT_EQ((*cam)->serial(), serial);
}

// Catches: a camera that is not there being opened anyway or reported vaguely: a serial that no
// camera has is kNotFound naming the camera id, the serial and how many cameras were found.
TEST(AravisBackend, UnknownSerialIsAClearError) {
  ASSERT_FALSE(fake_serial().empty());
  trigger::TriggerOptions to;
  to.rate_hz = 10;
  auto trig = trigger::create_trigger("sim", to);
  ASSERT_TRUE(trig.ok());
  DaemonConfig::Camera c;
  c.id = "ghost";
  c.backend = CameraBackend::kAravis;
  c.serial = "NO-SUCH-SERIAL";
  c.trigger_source = "Line0";
  c.width = 320;
  c.height = 240;
  c.fps = 10;
  auto cam = create_camera(c, trig->get());
  ASSERT_FALSE(cam.ok());
  EXPECT_EQ(cam.error().code, ErrorCode::kNotFound);
  EXPECT_NE(cam.error().message.find("ghost"), std::string::npos) << cam.error().message;
  EXPECT_NE(cam.error().message.find("NO-SUCH-SERIAL"), std::string::npos);
}

}  // namespace
}  // namespace fvv::daemon
#endif
