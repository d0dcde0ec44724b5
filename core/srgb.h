// The sRGB transfer function (IEC 61966-2-1). Camera frames and textures hold 8-bit sRGB-encoded
// values; colour gains, blending and compositing happen in linear light.
#pragma once

#include <array>
#include <cmath>

namespace fvv {

// Encoded value in [0, 1] -> linear light in [0, 1].
inline double srgb_decode(double v) {
  return v <= 0.04045 ? v / 12.92 : std::pow((v + 0.055) / 1.055, 2.4);
}

// Linear light in [0, 1] -> encoded value in [0, 1].
inline double srgb_encode(double v) {
  return v <= 0.0031308 ? 12.92 * v : 1.055 * std::pow(v, 1.0 / 2.4) - 0.055;
}

// srgb_decode(i / 255) for every 8-bit value i.
inline const std::array<float, 256>& srgb_decode_table() {
  static const std::array<float, 256> table = [] {
    std::array<float, 256> t{};
    for (int i = 0; i < 256; ++i) t[i] = static_cast<float>(srgb_decode(i / 255.0));
    return t;
  }();
  return table;
}

}  // namespace fvv
