#include "core/image.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

namespace fvv {
namespace {

constexpr PixelFormat kBayers[] = {PixelFormat::kBayerRggb8, PixelFormat::kBayerBggr8,
                                   PixelFormat::kBayerGrbg8, PixelFormat::kBayerGbrg8};

// Catches: names that drift from the ones configs and frame logs use.
TEST(Image, PixelFormatNamesRoundTrip) {
  for (PixelFormat f :
       {PixelFormat::kMono8, PixelFormat::kRgb8, PixelFormat::kBayerRggb8, PixelFormat::kBayerBggr8,
        PixelFormat::kBayerGrbg8, PixelFormat::kBayerGbrg8}) {
    EXPECT_EQ(parse_pixel_format(to_string(f)).value(), f);
  }
  EXPECT_EQ(to_string(PixelFormat::kBayerRggb8), "bayer_rggb8");
  EXPECT_EQ(to_string(PixelFormat::kMono8), "mono8");
  auto bad = parse_pixel_format("BayerRG8");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.error().message.find("bayer_rggb8"), std::string::npos);
  EXPECT_EQ(bytes_per_pixel(PixelFormat::kRgb8), 3);
  EXPECT_EQ(bytes_per_pixel(PixelFormat::kBayerGbrg8), 1);
  // The top-left tile, row by row, is what the name spells.
  EXPECT_EQ(bayer_channel(PixelFormat::kBayerRggb8, 0, 0), 0);
  EXPECT_EQ(bayer_channel(PixelFormat::kBayerRggb8, 1, 1), 2);
  EXPECT_EQ(bayer_channel(PixelFormat::kBayerGrbg8, 1, 0), 0);
  EXPECT_EQ(bayer_channel(PixelFormat::kBayerGbrg8, 0, 1), 0);
  EXPECT_EQ(bayer_channel(PixelFormat::kBayerBggr8, 2, 2), 2);
}

// Catches: strided input (a camera's padded rows) copied with the wrong stride, and short
// buffers read past their end.
TEST(Image, FromBytesHonoursStrideAndRejectsShortBuffers) {
  std::vector<std::uint8_t> bytes(3 * 8);
  for (std::size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<std::uint8_t>(i);
  auto image = Image::from_bytes(5, 3, PixelFormat::kMono8, bytes, 8);
  ASSERT_TRUE(image.ok()) << image.error().message;
  EXPECT_EQ(image->stride, 5);
  EXPECT_EQ(image->row(2)[4], 20);
  EXPECT_FALSE(Image::from_bytes(5, 4, PixelFormat::kMono8, bytes, 8).ok());
  EXPECT_FALSE(Image::from_bytes(5, 3, PixelFormat::kMono8, bytes, 4).ok());
  EXPECT_FALSE(Image::from_bytes(9, 3, PixelFormat::kRgb8, bytes).ok());
  EXPECT_FALSE(Image::create(0, 10, PixelFormat::kMono8).ok());
  EXPECT_FALSE(Image::create(65535, 65535, PixelFormat::kRgb8).ok());
  Image broken;
  EXPECT_FALSE(broken.check().ok());
  EXPECT_FALSE(convert(broken, PixelFormat::kRgb8).ok());
}

// Catches: as_mat copying (writes through it must reach the Image) or choosing the wrong type,
// and BGR/RGB confusion at the OpenCV boundary.
TEST(Image, WrapsAsMatWithoutCopyAndSwapsBgr) {
  Image image = Image::create(7, 5, PixelFormat::kRgb8).value();
  cv::Mat mat = as_mat(image);
  EXPECT_EQ(mat.type(), CV_8UC3);
  EXPECT_EQ(mat.data, image.data.data());
  mat.at<cv::Vec3b>(4, 6) = cv::Vec3b(10, 20, 30);
  EXPECT_EQ(image.row(4)[18], 10);
  EXPECT_EQ(image.row(4)[20], 30);

  cv::Mat bgr(2, 2, CV_8UC3, cv::Scalar(1, 2, 3));  // B=1 G=2 R=3
  auto rgb = image_from_mat(bgr, PixelFormat::kRgb8, ChannelOrder::kBgr);
  ASSERT_TRUE(rgb.ok());
  EXPECT_EQ(rgb->row(1)[3], 3);
  EXPECT_EQ(rgb->row(1)[5], 1);
  auto same = image_from_mat(bgr, PixelFormat::kRgb8);
  EXPECT_EQ(same->row(0)[0], 1);
  EXPECT_FALSE(image_from_mat(bgr, PixelFormat::kMono8).ok());
  EXPECT_FALSE(image_from_mat(cv::Mat(), PixelFormat::kMono8).ok());
  EXPECT_FALSE(image_from_mat(cv::Mat(3, 3, CV_16UC1), PixelFormat::kMono8).ok());
}

// Catches: OpenCV's notoriously confusing Bayer code names mapped to the wrong pattern: a flat
// colour mosaiced with a known pattern must demosaic back to that colour (channels swapped or a
// green/red mix-up would show), for all four patterns, at odd sizes.
TEST(Image, DemosaicRecoversAFlatColourForEveryPattern) {
  const std::uint8_t colour[3] = {200, 100, 30};
  Image rgb = Image::create(33, 17, PixelFormat::kRgb8).value();
  for (int y = 0; y < rgb.height; ++y) {
    for (int x = 0; x < rgb.width; ++x) {
      for (int c = 0; c < 3; ++c) rgb.row(y)[3 * x + c] = colour[c];
    }
  }
  for (PixelFormat pattern : kBayers) {
    auto mosaic = convert(rgb, pattern);
    ASSERT_TRUE(mosaic.ok()) << mosaic.error().message;
    // Each site holds its own channel.
    for (int y = 0; y < 2; ++y) {
      for (int x = 0; x < 2; ++x) {
        EXPECT_EQ(mosaic->row(y)[x], colour[bayer_channel(pattern, x, y)]);
      }
    }
    auto back = demosaic(*mosaic);
    ASSERT_TRUE(back.ok()) << back.error().message;
    EXPECT_EQ(back->format, PixelFormat::kRgb8);
    for (int y = 2; y < rgb.height - 2; ++y) {
      for (int x = 2; x < rgb.width - 2; ++x) {
        for (int c = 0; c < 3; ++c) {
          ASSERT_EQ(back->row(y)[3 * x + c], colour[c])
              << to_string(pattern) << " at " << x << "," << y << " channel " << c;
        }
      }
    }
    auto gray = convert(*mosaic, PixelFormat::kMono8);
    ASSERT_TRUE(gray.ok());
    // Y of (200, 100, 30) = 0.299*200 + 0.587*100 + 0.114*30 = 121.9
    EXPECT_NEAR(gray->row(8)[16], 122, 1);
  }
  EXPECT_FALSE(demosaic(rgb).ok());
  Image tiny = Image::create(1, 5, PixelFormat::kBayerRggb8).value();
  EXPECT_FALSE(demosaic(tiny).ok());
}

// Catches: wrong luminance weights or channel order in rgb8 -> mono8, and conversions that are
// not defined silently producing garbage.
TEST(Image, ConvertsRgbAndMono) {
  Image rgb = Image::create(2, 1, PixelFormat::kRgb8).value();
  rgb.row(0)[0] = 255;  // pure red
  rgb.row(0)[5] = 255;  // pure blue
  const Image mono = convert(rgb, PixelFormat::kMono8).value();
  EXPECT_EQ(mono.row(0)[0], 76);  // 0.299 * 255
  EXPECT_EQ(mono.row(0)[1], 29);  // 0.114 * 255
  const Image back = convert(mono, PixelFormat::kRgb8).value();
  EXPECT_EQ(back.row(0)[0], 76);
  EXPECT_EQ(back.row(0)[2], 76);
  const Image copy = convert(rgb, PixelFormat::kRgb8).value();
  EXPECT_EQ(copy.data, rgb.data);
  auto r = convert(mono, PixelFormat::kBayerRggb8);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, ErrorCode::kUnsupported);
  Image bayer = Image::create(4, 4, PixelFormat::kBayerRggb8).value();
  EXPECT_EQ(convert(bayer, PixelFormat::kBayerGbrg8).error().code, ErrorCode::kUnsupported);
}

}  // namespace
}  // namespace fvv
