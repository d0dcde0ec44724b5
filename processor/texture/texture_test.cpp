// Texture generation pieces on inputs whose answer is known.
#include "processor/texture/texture.h"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

namespace fvv::texture {
namespace {

TEST(BlendWeights, Equation2SharpensEquation1AndNearestPicksOne) {
  // Catches a wrong sign or a missing max in equation (2), and cameras that do not see the
  // vertex getting weight.
  const std::vector<double> theta = {0.2, 0.4, -1};
  std::vector<double> w(3);
  blend_weights(theta, Weighting::kEq1, 1, w);
  EXPECT_NEAR(w[0], 5.0 / 7.5, 1e-12);
  EXPECT_NEAR(w[1], 2.5 / 7.5, 1e-12);
  EXPECT_EQ(w[2], 0);
  blend_weights(theta, Weighting::kEq2, 1, w);  // 1 / (1 + 5 - 5) = 1, 1 / (1 + 5 - 2.5) = 2/7
  EXPECT_NEAR(w[0], 1.0 / (1.0 + 2.0 / 7.0), 1e-12);
  EXPECT_NEAR(w[1], (2.0 / 7.0) / (1.0 + 2.0 / 7.0), 1e-12);
  blend_weights(theta, Weighting::kEq2, 8, w);
  EXPECT_GT(w[0], 0.9999);  // a large alpha leaves the best camera alone
  blend_weights(theta, Weighting::kNearest, 1, w);
  EXPECT_EQ(w[0], 1);
  EXPECT_EQ(w[1], 0);
  const std::vector<double> none = {-1, -1};
  std::vector<double> w2(2);
  blend_weights(none, Weighting::kEq2, 2, w2);
  EXPECT_EQ(w2[0] + w2[1], 0);
}

TEST(QuantizeWeights, SumsToExactly255) {
  std::vector<double> w = {1.0 / 3, 1.0 / 3, 1.0 / 3};
  std::vector<std::uint8_t> q(3);
  quantize_weights(w, q);
  EXPECT_EQ(q[0] + q[1] + q[2], 255);
  std::vector<double> zero = {0, 0, 0};
  quantize_weights(zero, q);
  EXPECT_EQ(q[0] + q[1] + q[2], 0);
}

TEST(PrepareTexture, RemovesTheBoundaryAndGrowsForegroundColoursOutward) {
  // The actor is red inside the mask; the boundary pixels of the mask are a red/green blend
  // (anti-aliasing), the background green. Catches textures that sample the background near the
  // silhouette (green in the grown band) or keep the blended boundary.
  cv::Mat rgb(40, 40, CV_8UC3, cv::Scalar(0, 200, 0));
  cv::rectangle(rgb, {10, 10, 20, 20}, cv::Scalar(200, 0, 0), cv::FILLED);
  cv::rectangle(rgb, {10, 10, 20, 20}, cv::Scalar(100, 100, 0), 1);
  cv::Mat mask(40, 40, CV_8UC1, cv::Scalar(0));
  cv::rectangle(mask, {10, 10, 20, 20}, cv::Scalar(255), cv::FILLED);
  cv::Mat t = prepare_texture(rgb, mask, 1, 3);
  EXPECT_EQ(t.at<cv::Vec3b>(20, 20), cv::Vec3b(200, 0, 0));  // interior kept
  EXPECT_EQ(t.at<cv::Vec3b>(10, 20), cv::Vec3b(200, 0, 0));  // boundary replaced by interior colour
  EXPECT_EQ(t.at<cv::Vec3b>(8, 20), cv::Vec3b(200, 0, 0));   // grown outward (3 px from the eroded edge at y = 11)
  EXPECT_EQ(t.at<cv::Vec3b>(7, 20), cv::Vec3b(0, 0, 0));     // beyond the growth: black
}

TEST(Visibility, OccludedAndNearOcclusionEdgesAreNotVisible) {
  // A camera at the origin looking down +z (world = camera frame), 100x100, f = 100.
  auto cam = Camera::create("c", 100, 100, {100, 100, 49.5, 49.5}, Distortion::none(),
                            Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero());
  ASSERT_TRUE(cam.ok());
  cv::Mat depth(100, 100, CV_32FC1, cv::Scalar(2.0f));
  depth(cv::Rect(60, 0, 40, 100)).setTo(1.0f);  // an occluder nearer than 2 m on the right
  // Three points at 2 m facing the camera: at pixel 20 (clear), at pixel 59 (one pixel from the
  // occluder's edge: a displaced view sees it covered), at pixel 80 (behind the occluder).
  std::vector<Eigen::Vector3f> pos = {{-0.295f * 2, 0, 2}, {0.095f * 2, 0, 2}, {0.305f * 2, 0, 2}};
  std::vector<Eigen::Vector3f> nrm(3, Eigen::Vector3f(0, 0, -1));
  std::vector<std::uint8_t> vis;
  visibility(*cam, depth, pos, nrm, 1.5, 0.03, &vis);
  EXPECT_EQ(vis, (std::vector<std::uint8_t>{1, 0, 0}));
  visibility(*cam, depth, pos, nrm, 0, 0.03, &vis);  // without displaced views the edge vertex counts
  EXPECT_EQ(vis, (std::vector<std::uint8_t>{1, 1, 0}));
  std::vector<Eigen::Vector3f> away(3, Eigen::Vector3f(0, 0, 1));  // back faces
  visibility(*cam, depth, pos, away, 1.5, 0.03, &vis);
  EXPECT_EQ(vis, (std::vector<std::uint8_t>{0, 0, 0}));
}

}  // namespace
}  // namespace fvv::texture

#include "processor/texture/compare.h"

namespace fvv::texture {
namespace {

TEST(MaskedCompare, PsnrAndSsimCountOnlyTheMask) {
  // Catches a PSNR over the whole image (the background difference must not count) and a wrong
  // MSE normalization: an offset of 5 levels everywhere inside is 10 log10(255^2 / 25) dB.
  cv::Mat a(40, 40, CV_8UC3, cv::Scalar(100, 120, 140));
  cv::Mat b = a.clone();
  cv::Mat mask(40, 40, CV_8UC1, cv::Scalar(0));
  cv::rectangle(mask, {10, 10, 20, 20}, cv::Scalar(255), cv::FILLED);
  b.setTo(cv::Scalar(0, 0, 0), ~mask);  // differs outside only
  EXPECT_TRUE(std::isinf(masked_psnr(a, b, mask)));
  b = a + cv::Scalar(5, 5, 5);
  EXPECT_NEAR(masked_psnr(a, b, mask), 10 * std::log10(255.0 * 255.0 / 25.0), 1e-9);
  EXPECT_NEAR(masked_ssim(a, a, mask), 1.0, 1e-12);
  cv::Mat noisy = a.clone();
  cv::randn(noisy, cv::Scalar::all(120), cv::Scalar::all(40));
  EXPECT_LT(masked_ssim(a, noisy, mask), 0.5);
  EXPECT_TRUE(std::isnan(masked_psnr(a, b, cv::Mat(40, 40, CV_8UC1, cv::Scalar(0)))));
}

}  // namespace
}  // namespace fvv::texture
