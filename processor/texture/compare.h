// Image quality inside a mask, for `fvv eval render`: a rendered view against the real camera
// image it should reproduce.
#pragma once

#include <opencv2/core.hpp>

namespace fvv::texture {

// PSNR (dB, peak 255) over the RGB values of the pixels where `mask` (CV_8UC1) is set; both
// images CV_8UC3 of one size. +inf for identical pixels, NaN for an empty mask.
double masked_psnr(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask);

// SSIM (Wang et al. 2004: 11x11 Gaussian window, sigma 1.5, K1 0.01, K2 0.03) of the luma
// (Y = 0.299 R + 0.587 G + 0.114 B), averaged over the masked pixels. NaN for an empty mask.
double masked_ssim(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask);

}  // namespace fvv::texture
