#include "sim/sensor.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <random>

#include "core/srgb.h"

namespace fvv::sim {

SensorResponse SensorResponse::from_seed(uint64_t seed, int camera_index) {
  std::mt19937_64 rng(seed * 1000003ULL + static_cast<uint64_t>(camera_index) * 7919ULL + 17);
  std::normal_distribution<double> n(0.0, 1.0);
  SensorResponse r;
  r.exposure = std::clamp(1.0 + 0.06 * n(rng), 0.85, 1.15);
  r.white_balance = {std::clamp(1.0 + 0.04 * n(rng), 0.9, 1.1), 1.0,
                     std::clamp(1.0 + 0.04 * n(rng), 0.9, 1.1)};
  return r;
}

Eigen::Vector3d SensorResponse::correction_gains() const {
  return (exposure * white_balance).cwiseInverse();
}

namespace {

// Linear light to 8-bit sRGB through a lookup table over [0, 1] in 4096 steps.
const std::array<float, 4097>& srgb_table() {
  static const std::array<float, 4097> table = [] {
    std::array<float, 4097> t{};
    for (int i = 0; i <= 4096; ++i) {
      t[i] = static_cast<float>(255.0 * srgb_encode(i / 4096.0));
    }
    return t;
  }();
  return table;
}

// Standard normal samples, drawn once; each frame reads them from a random start with a random
// odd stride, which is plenty for sensor noise and 20x cheaper than drawing per pixel.
const std::vector<float>& gaussian_table() {
  static const std::vector<float> table = [] {
    std::mt19937_64 rng(12345);
    std::normal_distribution<float> n(0.0f, 1.0f);
    std::vector<float> t(1 << 20);
    for (auto& x : t) x = n(rng);
    return t;
  }();
  return table;
}

}  // namespace

Image expose(const cv::Mat& linear_rgb, const SensorResponse& response,
             const SensorOptions& o, uint64_t noise_seed) {
  const int w = linear_rgb.cols, h = linear_rgb.rows;
  Image out = Image::create(w, h, o.bayer ? PixelFormat::kBayerRggb8 : PixelFormat::kRgb8).value();
  std::mt19937_64 rng(noise_seed);
  const auto& gauss = gaussian_table();
  const size_t mask = gauss.size() - 1;
  size_t k = rng() & mask;
  const size_t step = (rng() & 0xffff) * 2 + 1;
  const auto& lut = srgb_table();
  const float gain[3] = {static_cast<float>(response.exposure * response.white_balance[0]),
                         static_cast<float>(response.exposure * response.white_balance[1]),
                         static_cast<float>(response.exposure * response.white_balance[2])};
  const float cx = 0.5f * (w - 1), cy = 0.5f * (h - 1);
  const float rmax2 = cx * cx + cy * cy;
  const float read = static_cast<float>(o.read_noise_dn);
  // Shot noise: the signal in electrons is dn * full_well / 255, its standard deviation the square
  // root of that; in DN this is sqrt(dn * 255 / full_well). Applied after the sRGB encoding, a
  // simplification that keeps the noise level plausible in shadows and highlights alike.
  const float dn_per_electron = static_cast<float>(255.0 / o.full_well_dn);
  // The noise's standard deviation per table entry of the sRGB lookup.
  std::array<float, 4097> sigma_lut;
  for (size_t i = 0; i < sigma_lut.size(); ++i) {
    sigma_lut[i] = std::sqrt(read * read + std::max(lut[i], 0.0f) * dn_per_electron);
  }
  const float vignetting = static_cast<float>(o.vignetting);
  for (int y = 0; y < h; ++y) {
    const float* src = linear_rgb.ptr<float>(y);
    uint8_t* dst = out.row(y);
    const float dy2 = (y - cy) * (y - cy);
    for (int x = 0; x < w; ++x) {
      const float r2 = ((x - cx) * (x - cx) + dy2) / rmax2;
      const float vig = 1.0f - vignetting * r2;
      auto sample = [&](int c) {
        const float lin = std::clamp(src[3 * x + c] * gain[c] * vig, 0.0f, 1.0f);
        const int i = static_cast<int>(lin * 4096.0f + 0.5f);
        // Shot noise grows with the signal, read noise does not.
        const float dn = lut[i] + sigma_lut[i] * gauss[k];
        k = (k + step) & mask;
        return static_cast<uint8_t>(std::clamp(dn + 0.5f, 0.0f, 255.0f));
      };
      if (o.bayer) {
        dst[x] = sample(bayer_channel(PixelFormat::kBayerRggb8, x, y));
      } else {
        for (int c = 0; c < 3; ++c) dst[3 * x + c] = sample(c);
      }
    }
  }
  return out;
}

}  // namespace fvv::sim
