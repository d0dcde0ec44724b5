// Silhouette extraction on synthetic scenes whose answer is known pixel by pixel.
#include "processor/silhouettes/silhouettes.h"

#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

namespace fvv::silhouettes {
namespace {

// A grey studio with a little noise: the frames the background model learns from.
std::vector<cv::Mat> noisy_backgrounds(cv::Size size, int n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, 1.5);
  std::vector<cv::Mat> out;
  for (int k = 0; k < n; ++k) {
    cv::Mat f(size, CV_8UC3);
    for (int y = 0; y < size.height; ++y) {
      for (int x = 0; x < size.width; ++x) {
        const double base[3] = {120.0 + x % 7, 118.0, 110.0 - y % 5};
        for (int c = 0; c < 3; ++c) {
          f.at<cv::Vec3b>(y, x)[c] = cv::saturate_cast<std::uint8_t>(base[c] + noise(rng));
        }
      }
    }
    out.push_back(f);
  }
  return out;
}

TEST(GainTables, UnitGainsAreTheIdentityAndGainsActInLinearLight) {
  // Catches gains applied to the encoded values (a gain of 2 would map 100 to 200, not 138).
  const auto id = gain_tables({1, 1, 1});
  for (int v = 0; v < 256; ++v) EXPECT_EQ(id[0][v], v);
  const auto t = gain_tables({2.0, 1.0, 0.5});
  EXPECT_EQ(t[0][100], 138);  // decode(100/255) = 0.1274, x2 = 0.2548, encode -> 0.5419 -> 138
  EXPECT_EQ(t[0][255], 255);  // clipped at white
  EXPECT_EQ(t[2][0], 0);
  for (int v = 1; v < 256; ++v) EXPECT_GE(t[2][v], t[2][v - 1]);  // monotonic
}

TEST(BackgroundModel, LearnsMeanAndDeviation) {
  // Two frames 118 and 122: mean 120, unbiased deviation sqrt(8) (catches n instead of n - 1).
  std::vector<cv::Mat> f = {cv::Mat(4, 4, CV_8UC3, cv::Scalar(118, 118, 118)),
                            cv::Mat(4, 4, CV_8UC3, cv::Scalar(122, 122, 122))};
  auto m = BackgroundModel::fit(f);
  ASSERT_TRUE(m.ok());
  EXPECT_FLOAT_EQ(m->mean().at<cv::Vec3f>(2, 2)[1], 120.0f);
  EXPECT_NEAR(m->sigma().at<cv::Vec3f>(2, 2)[1], std::sqrt(8.0), 1e-5);
  EXPECT_FALSE(BackgroundModel::fit(std::span<const cv::Mat>{}).ok());
  std::vector<cv::Mat> mixed = {f[0], cv::Mat(5, 4, CV_8UC3)};
  EXPECT_FALSE(BackgroundModel::fit(mixed).ok());
}

class Scene : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto bg = noisy_backgrounds({160, 120}, 5, 1);
    model = *BackgroundModel::fit(bg);
    frame = noisy_backgrounds({160, 120}, 1, 99)[0];
    // A red actor, a soft shadow of the floor (same colour, 55 % brightness), and a dark object
    // of another hue (as dark as the shadow, but blue-green: shoes, hair, denim).
    cv::rectangle(frame, {20, 20, 30, 60}, cv::Scalar(200, 60, 50), cv::FILLED);
    for (int y = 85; y < 110; ++y) {
      for (int x = 60; x < 120; ++x) {
        auto& p = frame.at<cv::Vec3b>(y, x);
        for (int c = 0; c < 3; ++c) p[c] = cv::saturate_cast<std::uint8_t>(p[c] * 0.55);
      }
    }
    cv::rectangle(frame, {125, 20, 20, 40}, cv::Scalar(40, 70, 80), cv::FILLED);
  }
  BackgroundModel model;
  cv::Mat frame;
};

TEST_F(Scene, ShadowsAreBackgroundAndDarkObjectsOfAnotherHueAreNot) {
  Options o;
  BitMask m = extract(model, frame, o);
  // The actor and the dark object are whole; the shadow and the studio are empty.
  for (int y = 22; y < 78; ++y) EXPECT_TRUE(m.get(35, y)) << y;
  for (int y = 22; y < 58; ++y) EXPECT_TRUE(m.get(135, y)) << y;  // catches "darker = shadow"
  std::size_t shadow_fg = 0, studio_fg = 0;
  for (int y = 0; y < 120; ++y) {
    for (int x = 0; x < 160; ++x) {
      const bool in_shadow = y >= 85 && y < 110 && x >= 60 && x < 120;
      const bool in_objects = (x >= 20 && x < 50 && y >= 20 && y < 80) ||
                              (x >= 125 && x < 145 && y >= 20 && y < 60);
      if (in_shadow) shadow_fg += m.get(x, y);
      else if (!in_objects) studio_fg += m.get(x, y);
    }
  }
  EXPECT_EQ(shadow_fg, 0u);
  EXPECT_EQ(studio_fg, 0u);  // catches a noise floor or threshold that lets noise through

  // Without the shadow test the shadow is foreground (the test is what removes it).
  o.shadows = false;
  BitMask no_shadow_test = extract(model, frame, o);
  EXPECT_TRUE(no_shadow_test.get(90, 97));
  // The paper's band alone keeps the core of a deep shadow (far above the upper threshold).
  o.shadows = true;
  o.shadows_beyond_upper = false;
  EXPECT_TRUE(extract(model, frame, o).get(90, 97));
}

// The outline of an anti-aliased disc: the camera integrates over each pixel (here 9x9 samples,
// composited in linear light and encoded to sRGB as the simulator does), the truth is whether the
// pixel centre is inside. Classification alone calls every partly covered pixel of enough contrast
// foreground (a ring too many); matting decides them by coverage.
TEST(BoundaryMatting, DecidesOutlinePixelsByCoverage) {
  const cv::Size size(160, 120);
  const auto bg = noisy_backgrounds(size, 5, 1);
  const BackgroundModel model = *BackgroundModel::fit(bg);
  cv::Mat frame = noisy_backgrounds(size, 1, 7)[0];
  const double cx = 80.37, cy = 60.81, r = 25.3;
  const double f_lin[3] = {0.50, 0.08, 0.05};  // a red shirt
  auto decode = [](double v) { return v <= 0.04045 ? v / 12.92 : std::pow((v + 0.055) / 1.055, 2.4); };
  auto encode = [](double v) { return v <= 0.0031308 ? 12.92 * v : 1.055 * std::pow(v, 1 / 2.4) - 0.055; };
  BitMask truth(size.width, size.height);
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      int inside = 0;
      for (int sy = 0; sy < 9; ++sy) {
        for (int sx = 0; sx < 9; ++sx) {
          const double u = x + (sx + 0.5) / 9 - 0.5 - cx, v = y + (sy + 0.5) / 9 - 0.5 - cy;
          inside += u * u + v * v < r * r;
        }
      }
      const double dx = x - cx, dy = y - cy;
      truth.set(x, y, dx * dx + dy * dy < r * r);
      const double a = inside / 81.0;
      auto& p = frame.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) {
        const double lin = a * f_lin[c] + (1 - a) * decode(p[c] / 255.0);
        p[c] = cv::saturate_cast<std::uint8_t>(255.0 * encode(lin));
      }
    }
  }
  Options o;
  o.matting_threshold = 0.5;
  o.boundary_matting = false;
  const std::size_t plain = xor_count(extract(model, frame, o), truth);
  o.boundary_matting = true;
  const std::size_t matted = xor_count(extract(model, frame, o), truth);
  // About 160 outline pixels; a ring of partly covered ones is ~80 wrong without matting.
  EXPECT_GT(plain, 40u);
  // Catches alpha blended in sRGB values (biased towards the brighter colour), F taken from the
  // background side, or a band that misses the ring outside the classified mask.
  EXPECT_LE(matted, 8u) << "plain " << plain;
}

TEST(CleanUp, RemovesSpecksFillsPinHolesKeepsRealHoles) {
  cv::Mat m(120, 160, CV_8UC1, cv::Scalar(0));
  cv::rectangle(m, {20, 20, 80, 80}, cv::Scalar(255), cv::FILLED);
  cv::rectangle(m, {40, 40, 3, 3}, cv::Scalar(0), cv::FILLED);     // pin hole: filled
  cv::rectangle(m, {60, 50, 25, 25}, cv::Scalar(0), cv::FILLED);   // gap between arm and body
  cv::rectangle(m, {130, 10, 2, 2}, cv::Scalar(255), cv::FILLED);  // speck: removed
  Options o;
  clean_up(m, o);
  EXPECT_EQ(m.at<std::uint8_t>(41, 41), 255);
  EXPECT_EQ(m.at<std::uint8_t>(62, 72), 0);
  EXPECT_EQ(m.at<std::uint8_t>(11, 131), 0);
  EXPECT_EQ(m.at<std::uint8_t>(30, 30), 255);
}

TEST(Iou, CountsIntersectionOverUnion) {
  BitMask a(64, 8), b(64, 8);
  a.set_span(0, 0, 30);
  b.set_span(0, 10, 40);
  EXPECT_DOUBLE_EQ(iou(a, b), 20.0 / 40.0);
  EXPECT_DOUBLE_EQ(iou(BitMask(8, 8), BitMask(8, 8)), 1.0);
}

TEST(Options, RejectsInconsistentThresholds) {
  Options o;
  o.lower = 10;
  o.upper = 5;
  auto st = o.check();
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.error().message.find("lower"), std::string::npos);
}

}  // namespace
}  // namespace fvv::silhouettes
