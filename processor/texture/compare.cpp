#include "processor/texture/compare.h"

#include <cmath>
#include <limits>

#include <opencv2/imgproc.hpp>

namespace fvv::texture {

double masked_psnr(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  CV_Assert(a.type() == CV_8UC3 && b.type() == CV_8UC3 && a.size() == b.size() &&
            mask.type() == CV_8UC1 && mask.size() == a.size());
  double se = 0;
  std::size_t n = 0;
  for (int y = 0; y < a.rows; ++y) {
    const auto* pa = a.ptr<cv::Vec3b>(y);
    const auto* pb = b.ptr<cv::Vec3b>(y);
    const auto* m = mask.ptr<std::uint8_t>(y);
    for (int x = 0; x < a.cols; ++x) {
      if (!m[x]) continue;
      for (int c = 0; c < 3; ++c) {
        const double d = static_cast<double>(pa[x][c]) - pb[x][c];
        se += d * d;
      }
      n += 3;
    }
  }
  if (n == 0) return std::numeric_limits<double>::quiet_NaN();
  if (se == 0) return std::numeric_limits<double>::infinity();
  return 10.0 * std::log10(255.0 * 255.0 / (se / static_cast<double>(n)));
}

double masked_ssim(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  CV_Assert(a.type() == CV_8UC3 && b.type() == CV_8UC3 && a.size() == b.size());
  cv::Mat ga, gb;
  cv::cvtColor(a, ga, cv::COLOR_RGB2GRAY);
  cv::cvtColor(b, gb, cv::COLOR_RGB2GRAY);
  ga.convertTo(ga, CV_64F);
  gb.convertTo(gb, CV_64F);
  const double c1 = (0.01 * 255) * (0.01 * 255), c2 = (0.03 * 255) * (0.03 * 255);
  const cv::Size win(11, 11);
  cv::Mat mu_a, mu_b, saa, sbb, sab;
  cv::GaussianBlur(ga, mu_a, win, 1.5);
  cv::GaussianBlur(gb, mu_b, win, 1.5);
  cv::GaussianBlur(ga.mul(ga), saa, win, 1.5);
  cv::GaussianBlur(gb.mul(gb), sbb, win, 1.5);
  cv::GaussianBlur(ga.mul(gb), sab, win, 1.5);
  double sum = 0;
  std::size_t n = 0;
  for (int y = 0; y < a.rows; ++y) {
    const auto* m = mask.ptr<std::uint8_t>(y);
    for (int x = 0; x < a.cols; ++x) {
      if (!m[x]) continue;
      const double ma = mu_a.at<double>(y, x), mb = mu_b.at<double>(y, x);
      const double va = saa.at<double>(y, x) - ma * ma, vb = sbb.at<double>(y, x) - mb * mb;
      const double cov = sab.at<double>(y, x) - ma * mb;
      sum += ((2 * ma * mb + c1) * (2 * cov + c2)) / ((ma * ma + mb * mb + c1) * (va + vb + c2));
      ++n;
    }
  }
  return n ? sum / static_cast<double>(n) : std::numeric_limits<double>::quiet_NaN();
}

}  // namespace fvv::texture
