// The simulated camera sensor: what happens between the light reaching the lens and the bytes in
// the frame log. Per camera a fixed exposure error and white balance (so that colour calibration
// has something to find), vignetting, photon shot noise and read noise, 8-bit quantization, and
// an optional Bayer mosaic. Deterministic for a given seed, camera and frame.
#pragma once

#include <cstdint>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/image.h"

namespace fvv::sim {

struct SensorOptions {
  double read_noise_dn = 1.2;        // standard deviation of the read noise, 8-bit digital numbers
  double full_well_dn = 255.0 * 40;  // electrons per DN scale for shot noise (higher = less noise)
  double vignetting = 0.18;          // fractional fall-off at the image corners
  bool bayer = false;                // output bayer_rggb8 instead of rgb8
};

// Per-camera response drawn from a seed: exposure gain around 1 and white-balance gains.
struct SensorResponse {
  double exposure = 1.0;
  Eigen::Vector3d white_balance = Eigen::Vector3d::Ones();  // multiplies linear R, G, B
  static SensorResponse from_seed(uint64_t seed, int camera_index);
  // The colour gains that undo this response (what colour calibration should recover).
  Eigen::Vector3d correction_gains() const;
};

// Turns a rendered linear-light RGB image (CV_32FC3, R G B order, 1.0 = white) into the camera's
// 8-bit output (rgb8 or bayer_rggb8), sRGB-encoded as cameras deliver video.
Image expose(const cv::Mat& linear_rgb, const SensorResponse& response,
             const SensorOptions& options, uint64_t noise_seed);

}  // namespace fvv::sim
