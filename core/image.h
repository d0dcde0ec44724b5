// 8-bit camera frames: monochrome, RGB and the four Bayer mosaics, as cameras deliver them and as
// frame logs store them, with conversion to and from cv::Mat and demosaicing through OpenCV.
//
// Layout: row-major, top row first, `stride` bytes from one row to the next (>= width times the
// bytes per pixel; images made here are tight, stride == width * bytes_per_pixel). RGB pixels
// are 3 bytes in the order R, G, B: NOT OpenCV's usual B, G, R (cv::imread, cv::imwrite) - use
// ChannelOrder::kBgr at that boundary. A Bayer format names the colours of the 2x2 tile at the
// top-left corner, row by row: bayer_rggb8 has R at (0,0), G at (1,0) and (0,1), B at (1,1), the
// same naming as GenICam's BayerRG8 and V4L2's SRGGB8.
#pragma once

#include <cstdint>
#include <filesystem>
#include <opencv2/core/mat.hpp>
#include <span>
#include <string_view>
#include <vector>

#include "core/pixel_format.h"
#include "core/result.h"

namespace fvv {

// Channel order of a 3-channel cv::Mat at the OpenCV boundary.
enum class ChannelOrder { kRgb, kBgr };

// One 8-bit frame. Invariant (check()): 1 <= width, height <= 65535,
// stride >= width * bytes_per_pixel(format), data.size() >= stride * height.
struct Image {
  int width = 0;   // pixels
  int height = 0;  // pixels
  PixelFormat format = PixelFormat::kMono8;
  int stride = 0;  // bytes from one row to the next
  std::vector<std::uint8_t> data;

  // A zero-filled, tight image. kInvalidArgument for a size outside 1..65535 or larger than
  // 2^31 - 1 bytes.
  static Result<Image> create(int width, int height, PixelFormat format);
  // Copies `bytes` (rows `stride` bytes apart; 0 means tight) into a tight image.
  // kInvalidArgument when `bytes` is too short for the size.
  static Result<Image> from_bytes(int width, int height, PixelFormat format,
                                  std::span<const std::uint8_t> bytes, int stride = 0);

  std::uint8_t* row(int y) { return data.data() + static_cast<std::size_t>(y) * stride; }
  const std::uint8_t* row(int y) const {
    return data.data() + static_cast<std::size_t>(y) * stride;
  }
  bool empty() const { return width == 0 || height == 0; }
  // kInvalidArgument naming the broken invariant.
  Status check() const;
};

// A cv::Mat header over the image's bytes, no copy: CV_8UC1 for mono8 and Bayer, CV_8UC3
// (R, G, B order) for rgb8. Valid while `image` lives and its data is not reallocated. The const
// overload returns a header that must not be written through (cv::Mat has no read-only view).
// The image must pass check() (a bug otherwise: aborts).
cv::Mat as_mat(Image& image);
cv::Mat as_mat(const Image& image);

// Copies a cv::Mat into a tight Image of `format`: CV_8UC1 for mono8 and the Bayer formats,
// CV_8UC3 for rgb8 (swapped into R, G, B when `order` is kBgr). kInvalidArgument for another
// type, an empty or non-2-D Mat, or a size outside Image's limits.
Result<Image> image_from_mat(const cv::Mat& mat, PixelFormat format,
                             ChannelOrder order = ChannelOrder::kRgb);

// Writes a picture for a person to look at (8-bit, 1 or 3 channels in B, G, R order, as OpenCV
// takes them) as PNG or JPEG by the extension (either case), atomically (write_file_atomically,
// not fsync'ed). kInvalidArgument naming the extensions for any other name, kIo / kNotFound /
// kNoSpace with the errno text when it cannot be written (cv::imwrite says neither).
Status write_picture(const std::filesystem::path& path, const cv::Mat& bgr);

// Converts between formats, always into a new tight image:
//   Bayer -> rgb8:  bilinear demosaicing (cv::cvtColor, COLOR_Bayer*2RGB); needs at least 2x2.
//   Bayer -> mono8: demosaiced luminance (COLOR_Bayer*2GRAY).
//   rgb8 -> mono8:  Y = 0.299 R + 0.587 G + 0.114 B (COLOR_RGB2GRAY), rounded.
//   mono8 -> rgb8:  R = G = B.
//   rgb8 -> Bayer:  mosaicing, keeping each pixel's channel of the pattern (what a sensor sees).
//   same format:    a tight copy.
// kUnsupported for the rest (mono8 -> Bayer, Bayer -> another Bayer), kInvalidArgument for an
// image that fails check(), kInternal if OpenCV throws.
Result<Image> convert(const Image& image, PixelFormat to);

// convert(bayer, kRgb8) with an error unless `bayer` is a Bayer image.
Result<Image> demosaic(const Image& bayer);

}  // namespace fvv
