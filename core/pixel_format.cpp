#include "core/pixel_format.h"

namespace fvv {
namespace {

constexpr PixelFormat kAllFormats[] = {PixelFormat::kMono8,      PixelFormat::kRgb8,
                                       PixelFormat::kBayerRggb8, PixelFormat::kBayerBggr8,
                                       PixelFormat::kBayerGrbg8, PixelFormat::kBayerGbrg8};

}  // namespace

std::string_view to_string(PixelFormat format) {
  switch (format) {
    case PixelFormat::kMono8:
      return "mono8";
    case PixelFormat::kRgb8:
      return "rgb8";
    case PixelFormat::kBayerRggb8:
      return "bayer_rggb8";
    case PixelFormat::kBayerBggr8:
      return "bayer_bggr8";
    case PixelFormat::kBayerGrbg8:
      return "bayer_grbg8";
    case PixelFormat::kBayerGbrg8:
      return "bayer_gbrg8";
  }
  return "unknown";
}

Result<PixelFormat> parse_pixel_format(std::string_view name) {
  for (PixelFormat f : kAllFormats) {
    if (to_string(f) == name) return f;
  }
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown pixel format '{}'; expected one of: mono8, rgb8, bayer_rggb8, "
                    "bayer_bggr8, bayer_grbg8, bayer_gbrg8",
                    name);
}

int bytes_per_pixel(PixelFormat format) { return format == PixelFormat::kRgb8 ? 3 : 1; }

bool is_bayer(PixelFormat format) {
  return format != PixelFormat::kMono8 && format != PixelFormat::kRgb8;
}

int bayer_channel(PixelFormat format, int x, int y) {
  // [row][column] of the top-left 2x2 tile; 0 = R, 1 = G, 2 = B.
  static constexpr int kTiles[4][2][2] = {
      {{0, 1}, {1, 2}},  // RGGB
      {{2, 1}, {1, 0}},  // BGGR
      {{1, 0}, {2, 1}},  // GRBG
      {{1, 2}, {0, 1}},  // GBRG
  };
  FVV_CHECK(is_bayer(format));
  const int index = static_cast<int>(format) - static_cast<int>(PixelFormat::kBayerRggb8);
  return kTiles[index][y & 1][x & 1];
}

}  // namespace fvv
