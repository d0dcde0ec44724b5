// The v4l2 camera backend against a fake UVC camera emulated by umockdev (tests/fake_v4l2.h):
// format negotiation, the MMAP-to-USERPTR fallback, USERPTR streaming, conversion of YUYV,
// MJPEG and GREY frames against a reference image, lost-frame counting, pulse matching. The
// conformance suite (camera_conformance_test.cpp) is compiled into this program too, against
// the same backend. Runs under umockdev-wrapper (main() re-executes itself); skips (77) without
// umockdev. MMAP itself (mmap of a driver buffer) can only be tested on a real camera: see
// docs/captured.md, "Checking a UVC camera".
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "core/clock.h"
#include "daemon/camera.h"
#include "daemon/streaming_camera.h"
#include "tests/fake_v4l2.h"
#include "trigger/trigger.h"

namespace fvv::daemon {
namespace {

using fvv::hwtest::FakeV4l2;

constexpr int kW = 64, kH = 48;

// The scene: colour bars over a vertical ramp, constant over horizontal pixel pairs so that
// YUYV's shared chroma loses nothing (any error is the conversion's, not the subsampling's).
cv::Mat reference_rgb() {
  static const int bars[8][3] = {{235, 235, 235}, {235, 235, 16}, {16, 235, 235}, {16, 235, 16},
                                 {235, 16, 235},  {235, 16, 16},  {16, 16, 235},  {40, 90, 200}};
  cv::Mat m(kH, kW, CV_8UC3);
  for (int y = 0; y < kH; ++y) {
    for (int x = 0; x < kW; ++x) {
      const int* c = bars[(x / 2) * 8 / (kW / 2)];
      const double k = 0.55 + 0.45 * y / (kH - 1);
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<std::uint8_t>(c[0] * k), static_cast<std::uint8_t>(c[1] * k),
                                        static_cast<std::uint8_t>(c[2] * k));
    }
  }
  return m;
}

// ITU-R BT.601 studio range (Y 16..235, Cb/Cr 16..240), what UVC cameras send: the forward
// transform written out from the standard, independent of the converter under test.
std::vector<std::uint8_t> to_yuyv(const cv::Mat& rgb, std::vector<std::uint8_t>* luma) {
  std::vector<std::uint8_t> out;
  auto clamp = [](double v) { return static_cast<std::uint8_t>(std::lround(std::clamp(v, 0.0, 255.0))); };
  for (int y = 0; y < rgb.rows; ++y) {
    for (int x = 0; x < rgb.cols; x += 2) {
      std::uint8_t ys[2];
      double cb = 0, cr = 0;
      for (int i = 0; i < 2; ++i) {
        const cv::Vec3b p = rgb.at<cv::Vec3b>(y, x + i);
        const double r = p[0] / 255.0, g = p[1] / 255.0, b = p[2] / 255.0;
        ys[i] = clamp(16 + 65.481 * r + 128.553 * g + 24.966 * b);
        cb += (128 - 37.797 * r - 74.203 * g + 112.0 * b) / 2;
        cr += (128 + 112.0 * r - 93.786 * g - 18.214 * b) / 2;
        luma->push_back(ys[i]);
      }
      out.insert(out.end(), {ys[0], clamp(cb), ys[1], clamp(cr)});
    }
  }
  return out;
}

struct Take {
  std::mutex mutex;
  std::vector<FrameRecordMeta> meta;
  std::vector<std::vector<std::uint8_t>> frames;
};

DaemonConfig::Camera uvc_config(PixelFormat format) {
  DaemonConfig::Camera c;
  c.id = "uvc0";
  c.backend = CameraBackend::kV4l2;
  c.device = "/dev/video0";
  c.stream_buffers = 4;
  c.pixel_format = format;
  c.width = kW;
  c.height = kH;
  c.fps = 50;
  c.exposure_us = 12000;
  return c;
}

class V4l2Camera : public ::testing::Test {
 protected:
  // Records `seconds` from a camera fed `payload` on every pulse of a 50 Hz sim trigger.
  void record(const DaemonConfig::Camera& config, FakeV4l2& fake,
              std::function<std::vector<std::uint8_t>(const trigger::Pulse&)> payload, double seconds, Take* take,
              CameraStats* stats) {
    trigger::TriggerOptions to;
    to.rate_hz = 50;
    auto trig = trigger::create_trigger("sim", to);
    ASSERT_TRUE(trig.ok());
    auto cam = create_camera(config, trig->get());
    ASSERT_TRUE(cam.ok()) << cam.error().message;
    fake.feed(**trig, std::move(payload));
    ASSERT_TRUE((*cam)->start([take](const FrameRecordMeta& m, std::span<const std::uint8_t> px) {
      std::lock_guard lock(take->mutex);
      take->meta.push_back(m);
      take->frames.emplace_back(px.begin(), px.end());
    }).ok());
    ASSERT_TRUE((*trig)->start().ok());
    std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
    (*trig)->stop();
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    (*cam)->stop();
    *stats = (*cam)->stats();
    EXPECT_NE((*cam)->serial().find("FVV Fake UVC"), std::string::npos) << (*cam)->serial();
  }

  fvv::hwtest::UmockdevBed bed_;
};

// Catches: a YUYV converter with U and V swapped, R and B swapped, full-range instead of
// studio-range arithmetic, or a wrong stride; MMAP failure not falling back to USERPTR; mono8
// from YUYV that is not the camera's luma; frames whose pulse index skips while none is lost.
TEST_F(V4l2Camera, YuyvBecomesRgb8AndMono8LikeTheReference) {
  FakeV4l2 fake(bed_, {{V4L2_PIX_FMT_MJPEG, V4L2_PIX_FMT_YUYV}, kW, kH});
  const cv::Mat rgb = reference_rgb();
  std::vector<std::uint8_t> luma;
  const std::vector<std::uint8_t> yuyv = to_yuyv(rgb, &luma);
  for (PixelFormat format : {PixelFormat::kRgb8, PixelFormat::kMono8}) {
    SCOPED_TRACE(std::string(to_string(format)));
    Take take;
    CameraStats stats;
    record(uvc_config(format), fake, [&](const trigger::Pulse&) { return yuyv; }, 0.6, &take, &stats);
    EXPECT_EQ(fake.fourcc(), static_cast<std::uint32_t>(V4L2_PIX_FMT_YUYV)) << "auto prefers YUYV to MJPEG";
    std::lock_guard lock(take.mutex);
    ASSERT_GE(take.frames.size(), 15u);
    EXPECT_EQ(stats.frames, take.frames.size());
    EXPECT_EQ(stats.lost, 0u);
    for (std::size_t i = 1; i < take.meta.size(); ++i) {
      EXPECT_EQ(take.meta[i].trigger_index, take.meta[i - 1].trigger_index + 1) << i;
      EXPECT_TRUE(take.meta[i].flags & kFrameFlagTriggerEstimated);
    }
    const std::vector<std::uint8_t>& f = take.frames.back();
    if (format == PixelFormat::kMono8) {
      EXPECT_EQ(f, luma);
      continue;
    }
    ASSERT_EQ(f.size(), static_cast<std::size_t>(kW * kH * 3));
    int worst = 0;
    for (std::size_t i = 0; i < f.size(); ++i) worst = std::max(worst, std::abs(f[i] - rgb.data[i]));
    EXPECT_LE(worst, 3) << "YUYV -> RGB differs from the reference by up to " << worst;
  }
  const FakeV4l2::Record r = fake.record();
  ASSERT_GE(r.reqbufs.size(), 2u);
  EXPECT_EQ(r.reqbufs[0], V4L2_MEMORY_MMAP) << "io = auto tries MMAP first";
  EXPECT_EQ(r.reqbufs[1], V4L2_MEMORY_USERPTR) << "and falls back to USERPTR";
}

// Catches: MJPEG frames not decoded (or decoded as BGR into an rgb8 record), and the JPEG
// decoder not reached at all when the camera offers MJPEG only.
TEST_F(V4l2Camera, MjpegIsDecoded) {
  FakeV4l2 fake(bed_, {{V4L2_PIX_FMT_MJPEG}, kW, kH});
  const cv::Mat rgb = reference_rgb();
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<std::uint8_t> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 95}));
  Take take;
  CameraStats stats;
  record(uvc_config(PixelFormat::kRgb8), fake, [&](const trigger::Pulse&) { return jpeg; }, 0.4, &take, &stats);
  EXPECT_EQ(fake.fourcc(), static_cast<std::uint32_t>(V4L2_PIX_FMT_MJPEG));
  std::lock_guard lock(take.mutex);
  ASSERT_GE(take.frames.size(), 8u);
  const std::vector<std::uint8_t>& f = take.frames.back();
  ASSERT_EQ(f.size(), static_cast<std::size_t>(kW * kH * 3));
  double sum = 0;
  for (std::size_t i = 0; i < f.size(); ++i) sum += std::abs(f[i] - rgb.data[i]);
  // JPEG's 4:2:0 chroma blurs the bars' edges: a few levels on average; R and B swapped: ~60.
  EXPECT_LT(sum / f.size(), 9.0) << "mean error of the decoded JPEG";
}

// Catches: io = "userptr" still trying MMAP, frames the camera lost (a gap in the driver's
// sequence) not counted, pulse indices that do not follow the trigger across the gap, the
// frame rate and manual exposure not asked of the camera, GREY not copied as is.
TEST_F(V4l2Camera, UserptrGreyCountsLostFramesAndSetsRateAndExposure) {
  FakeV4l2 fake(bed_, {{V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_GREY}, kW, kH});
  DaemonConfig::Camera c = uvc_config(PixelFormat::kMono8);
  c.io = "userptr";
  Take take;
  CameraStats stats;
  // Pulses 10 and 11 expose frames the camera loses (their sequence numbers never arrive).
  trigger::TriggerOptions to;
  to.rate_hz = 50;
  auto trig = trigger::create_trigger("sim", to);
  ASSERT_TRUE(trig.ok());
  auto cam = create_camera(c, trig->get());
  ASSERT_TRUE(cam.ok()) << cam.error().message;
  std::int64_t first = -1;
  (*trig)->subscribe([&](const trigger::Pulse& p) {
    if (first < 0) first = static_cast<std::int64_t>(p.index);
    const std::uint64_t k = p.index - static_cast<std::uint64_t>(first);
    if (k == 10 || k == 11) return;
    std::vector<std::uint8_t> px(kW * kH);
    for (std::size_t i = 0; i < px.size(); ++i) px[i] = static_cast<std::uint8_t>(i * 7 + k);
    fake.push_frame(p.monotonic_ns + 2'000'000, std::move(px), k == 12 ? 2 : 0);
  });
  ASSERT_TRUE((*cam)->start([&](const FrameRecordMeta& m, std::span<const std::uint8_t> px) {
    std::lock_guard lock(take.mutex);
    take.meta.push_back(m);
    take.frames.emplace_back(px.begin(), px.end());
  }).ok());
  ASSERT_TRUE((*trig)->start().ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(800));
  (*trig)->stop();
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  (*cam)->stop();
  stats = (*cam)->stats();

  EXPECT_EQ(fake.fourcc(), static_cast<std::uint32_t>(V4L2_PIX_FMT_GREY));
  const FakeV4l2::Record r = fake.record();
  ASSERT_FALSE(r.reqbufs.empty());
  for (v4l2_memory m : r.reqbufs) EXPECT_EQ(m, V4L2_MEMORY_USERPTR);
  EXPECT_EQ(r.timeperframe.numerator * 50, r.timeperframe.denominator) << "1/50 s per frame";
  bool manual = false, exposure = false;
  for (const v4l2_control& ctl : r.controls) {
    manual |= ctl.id == V4L2_CID_EXPOSURE_AUTO && ctl.value == V4L2_EXPOSURE_MANUAL;
    exposure |= ctl.id == V4L2_CID_EXPOSURE_ABSOLUTE && ctl.value == 120;  // 12 ms in 100 us
  }
  EXPECT_TRUE(manual && exposure);

  std::lock_guard lock(take.mutex);
  ASSERT_GE(take.frames.size(), 20u);
  EXPECT_EQ(stats.lost, 2u);
  for (std::size_t i = 0; i < take.frames.size(); ++i) {
    const std::uint64_t k = take.meta[i].trigger_index - static_cast<std::uint64_t>(first);
    EXPECT_NE(k, 10u);
    EXPECT_NE(k, 11u);
    EXPECT_EQ(take.frames[i][1], static_cast<std::uint8_t>(7 + k)) << "frame " << i << " has pulse " << k;
    if (i > 0) {
      EXPECT_EQ(take.meta[i].trigger_index, take.meta[i - 1].trigger_index + (k == 12 ? 3 : 1));
    }
  }
}

// Catches: an unplugged camera that stops the recording thread (or spins on errors), an
// outage not counted as a disconnect, a camera not opened and set up again when it returns,
// and frames after the return that repeat pulse indices from before it.
TEST_F(V4l2Camera, UnpluggedCameraIsReopenedWhenItReturns) {
  FakeV4l2 fake(bed_, {{V4L2_PIX_FMT_GREY}, kW, kH});
  Take take;
  CameraStats stats;
  const std::vector<std::uint8_t> px(kW * kH, 7);
  std::thread plug([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    fake.unplug();
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    fake.replug();
  });
  record(uvc_config(PixelFormat::kMono8), fake, [&](const trigger::Pulse&) { return px; }, 2.2,
         &take, &stats);
  plug.join();
  EXPECT_EQ(stats.disconnects, 1u);
  const FakeV4l2::Record r = fake.record();
  EXPECT_GE(r.reqbufs.size(), 4u) << "set up again after the return (MMAP then USERPTR, twice)";
  std::lock_guard lock(take.mutex);
  ASSERT_GE(take.meta.size(), 30u);
  std::size_t after = 0;
  std::uint64_t gap = 0;
  for (std::size_t i = 1; i < take.meta.size(); ++i) {
    ASSERT_GT(take.meta[i].trigger_index, take.meta[i - 1].trigger_index) << i;
    gap = std::max(gap, take.meta[i].trigger_index - take.meta[i - 1].trigger_index);
    after += take.meta[i].host_monotonic_ns > take.meta[0].host_monotonic_ns + 1'500'000'000;
  }
  EXPECT_GE(gap, 20u) << "the outage's pulses have no frames";
  EXPECT_GE(after, 10u) << "recording again after the return";
}

// Catches: a take that fails on one refused start (a GigE register write lost on a busy
// network, a UVC STREAMON refused once): the start is tried again from a closed device, and a
// camera that keeps refusing fails after StreamingCamera::kStartAttempts tries, naming the ioctl.
TEST_F(V4l2Camera, AStartRefusedOnceIsTriedAgain) {
  FakeV4l2 fake(bed_, {{V4L2_PIX_FMT_GREY}, kW, kH});
  fake.fail_streamon(1);
  Take take;
  CameraStats stats;
  const std::vector<std::uint8_t> px(kW * kH, 9);
  record(uvc_config(PixelFormat::kMono8), fake, [&](const trigger::Pulse&) { return px; }, 0.8,
         &take, &stats);
  EXPECT_EQ(fake.streamons(), 2);
  {
    std::lock_guard lock(take.mutex);
    EXPECT_GE(take.meta.size(), 20u) << "frames after the second start";
  }
  trigger::TriggerOptions to;
  to.rate_hz = 50;
  auto trig = trigger::create_trigger("sim", to);
  ASSERT_TRUE(trig.ok());
  auto cam = create_camera(uvc_config(PixelFormat::kMono8), trig->get());
  ASSERT_TRUE(cam.ok()) << cam.error().message;
  fake.fail_streamon(100);
  const int before = fake.streamons();
  const Status st = (*cam)->start([](const FrameRecordMeta&, std::span<const std::uint8_t>) {});
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.error().message.find("VIDIOC_STREAMON"), std::string::npos) << st.error().message;
  EXPECT_NE(st.error().message.find("(3 tries)"), std::string::npos) << st.error().message;
  EXPECT_EQ(fake.streamons() - before, StreamingCamera::kStartAttempts);
  fake.fail_streamon(0);
}

// Catches: a format the camera lacks, or a size it adjusts, accepted until the take; a
// "card:" name that is not looked up; errors that do not say what the camera offers.
TEST_F(V4l2Camera, NegotiationErrorsNameWhatTheCameraOffers) {
  FakeV4l2 fake(bed_, {{V4L2_PIX_FMT_MJPEG}, kW, kH});
  trigger::TriggerOptions to;
  to.rate_hz = 50;
  auto trig = trigger::create_trigger("sim", to);
  ASSERT_TRUE(trig.ok());
  DaemonConfig::Camera c = uvc_config(PixelFormat::kMono8);
  c.capture_format = "grey";
  auto no_grey = create_camera(c, trig->get());
  ASSERT_FALSE(no_grey.ok());
  EXPECT_EQ(no_grey.error().code, ErrorCode::kUnsupported);
  EXPECT_NE(no_grey.error().message.find("MJPG"), std::string::npos) << no_grey.error().message;
  c.capture_format = "auto";
  c.width = 640;
  c.height = 480;
  auto size = create_camera(c, trig->get());
  ASSERT_FALSE(size.ok());
  EXPECT_NE(size.error().message.find("gives MJPG 64x48"), std::string::npos) << size.error().message;
  c.width = kW;
  c.height = kH;
  c.device = "card:FVV Fake UVC";
  auto by_card = create_camera(c, trig->get());
  EXPECT_TRUE(by_card.ok()) << by_card.error().message;
  c.device = "card:Other Camera";
  auto wrong_card = create_camera(c, trig->get());
  ASSERT_FALSE(wrong_card.ok());
  EXPECT_NE(wrong_card.error().message.find("/dev/video0: card \"FVV Fake UVC\""), std::string::npos)
      << wrong_card.error().message;
}

}  // namespace
}  // namespace fvv::daemon

int main(int argc, char** argv) {
  fvv::hwtest::ensure_umockdev_preload(argc, argv);
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
