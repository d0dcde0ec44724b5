// Pixel formats of 8-bit camera frames and their names in configs, session.json and frame logs.
// No OpenCV here: the daemon and the trigger tools use these names without linking image code.
//
// A Bayer format names the colours of the 2x2 tile at the image's top-left corner, row by row:
// bayer_rggb8 has R at (0,0), G at (1,0) and (0,1), B at (1,1), the same naming as GenICam's
// BayerRG8 and V4L2's SRGGB8. rgb8 stores 3 bytes per pixel in the order R, G, B.
#pragma once

#include <cstdint>
#include <string_view>

#include "core/result.h"

namespace fvv {

enum class PixelFormat : std::uint8_t {
  kMono8,
  kRgb8,
  kBayerRggb8,
  kBayerBggr8,
  kBayerGrbg8,
  kBayerGbrg8,
};

// "mono8", "rgb8", "bayer_rggb8", "bayer_bggr8", "bayer_grbg8", "bayer_gbrg8".
std::string_view to_string(PixelFormat format);
// kInvalidArgument for any other name; the message lists the valid ones.
Result<PixelFormat> parse_pixel_format(std::string_view name);
// 1 for mono8 and the Bayer formats, 3 for rgb8.
int bytes_per_pixel(PixelFormat format);
bool is_bayer(PixelFormat format);
// The colour channel (0 = R, 1 = G, 2 = B) sampled at pixel (x, y) of a Bayer format; x, y >= 0.
// Must only be called with a Bayer format (a bug otherwise: aborts).
int bayer_channel(PixelFormat format, int x, int y);

}  // namespace fvv
