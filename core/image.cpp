#include "core/image.h"

#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"

namespace fvv {
namespace {

constexpr std::size_t kMaxImageBytes = 0x7fffffff;

Status check_size(int width, int height, PixelFormat format) {
  if (width < 1 || width > 65535 || height < 1 || height > 65535) {
    return make_error(ErrorCode::kInvalidArgument, "image size {}x{} is outside 1..65535 pixels",
                      width, height);
  }
  const std::size_t bytes = static_cast<std::size_t>(width) * static_cast<std::size_t>(height) *
                            static_cast<std::size_t>(bytes_per_pixel(format));
  if (bytes > kMaxImageBytes) {
    return make_error(ErrorCode::kInvalidArgument, "a {}x{} {} image needs {} bytes, over 2^31-1",
                      width, height, to_string(format), bytes);
  }
  return {};
}

// OpenCV's conversion codes for a Bayer format (OpenCV 4 also names them by the top-left tile,
// e.g. COLOR_BayerRGGB2RGB, which the demosaicing test checks against a known mosaic).
int bayer_to_rgb_code(PixelFormat f) {
  switch (f) {
    case PixelFormat::kBayerRggb8:
      return cv::COLOR_BayerRGGB2RGB;
    case PixelFormat::kBayerBggr8:
      return cv::COLOR_BayerBGGR2RGB;
    case PixelFormat::kBayerGrbg8:
      return cv::COLOR_BayerGRBG2RGB;
    case PixelFormat::kBayerGbrg8:
      return cv::COLOR_BayerGBRG2RGB;
    default:
      break;
  }
  FVV_CHECK(false);
  return -1;
}

int bayer_to_gray_code(PixelFormat f) {
  switch (f) {
    case PixelFormat::kBayerRggb8:
      return cv::COLOR_BayerRGGB2GRAY;
    case PixelFormat::kBayerBggr8:
      return cv::COLOR_BayerBGGR2GRAY;
    case PixelFormat::kBayerGrbg8:
      return cv::COLOR_BayerGRBG2GRAY;
    case PixelFormat::kBayerGbrg8:
      return cv::COLOR_BayerGBRG2GRAY;
    default:
      break;
  }
  FVV_CHECK(false);
  return -1;
}

}  // namespace

Result<Image> Image::create(int width, int height, PixelFormat format) {
  FVV_TRY(check_size(width, height, format));
  Image image;
  image.width = width;
  image.height = height;
  image.format = format;
  image.stride = width * bytes_per_pixel(format);
  image.data.assign(static_cast<std::size_t>(image.stride) * static_cast<std::size_t>(height), 0);
  return image;
}

Result<Image> Image::from_bytes(int width, int height, PixelFormat format,
                                std::span<const std::uint8_t> bytes, int stride) {
  FVV_ASSIGN_OR_RETURN(Image image, create(width, height, format));
  const int source_stride = stride == 0 ? image.stride : stride;
  if (source_stride < image.stride) {
    return make_error(ErrorCode::kInvalidArgument,
                      "stride {} is shorter than a {}-pixel {} row ({} bytes)", source_stride,
                      width, to_string(format), image.stride);
  }
  const std::size_t needed =
      static_cast<std::size_t>(source_stride) * static_cast<std::size_t>(height - 1) +
      static_cast<std::size_t>(image.stride);
  if (bytes.size() < needed) {
    return make_error(ErrorCode::kInvalidArgument,
                      "a {}x{} {} image with stride {} needs {} bytes, got {}", width, height,
                      to_string(format), source_stride, needed, bytes.size());
  }
  for (int y = 0; y < height; ++y) {
    std::memcpy(image.row(y), bytes.data() + static_cast<std::size_t>(y) * source_stride,
                static_cast<std::size_t>(image.stride));
  }
  return image;
}

Status Image::check() const {
  FVV_TRY(check_size(width, height, format));
  if (stride < width * bytes_per_pixel(format)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "image stride {} is shorter than a {}-pixel {} row", stride, width,
                      to_string(format));
  }
  if (data.size() < static_cast<std::size_t>(stride) * static_cast<std::size_t>(height)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "image data has {} bytes, a {}x{} image with stride {} needs {}", data.size(),
                      width, height, stride,
                      static_cast<std::size_t>(stride) * static_cast<std::size_t>(height));
  }
  return {};
}

cv::Mat as_mat(Image& image) {
  FVV_CHECK(image.check().ok());
  return cv::Mat(image.height, image.width, bytes_per_pixel(image.format) == 3 ? CV_8UC3 : CV_8UC1,
                 image.data.data(), static_cast<std::size_t>(image.stride));
}

cv::Mat as_mat(const Image& image) { return as_mat(const_cast<Image&>(image)); }

Result<Image> image_from_mat(const cv::Mat& mat, PixelFormat format, ChannelOrder order) {
  const int expected = bytes_per_pixel(format) == 3 ? CV_8UC3 : CV_8UC1;
  if (mat.dims != 2 || mat.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "cv::Mat is empty or not 2-D");
  }
  if (mat.type() != expected) {
    return make_error(ErrorCode::kInvalidArgument,
                      "a {} image needs a cv::Mat of type {}, got type {} ({} channels, depth {})",
                      to_string(format), expected == CV_8UC3 ? "CV_8UC3" : "CV_8UC1", mat.type(),
                      mat.channels(), mat.depth());
  }
  FVV_ASSIGN_OR_RETURN(Image image, Image::create(mat.cols, mat.rows, format));
  cv::Mat out = as_mat(image);
  if (expected == CV_8UC3 && order == ChannelOrder::kBgr) {
    cv::cvtColor(mat, out, cv::COLOR_BGR2RGB);
  } else {
    mat.copyTo(out);
  }
  FVV_CHECK(out.data == image.data.data());  // copyTo/cvtColor wrote into our buffer
  return image;
}

Result<Image> convert(const Image& image, PixelFormat to) {
  FVV_TRY(image.check());
  const PixelFormat from = image.format;
  FVV_ASSIGN_OR_RETURN(Image out, Image::create(image.width, image.height, to));
  const cv::Mat src = as_mat(image);
  cv::Mat dst = as_mat(out);
  try {
    if (from == to) {
      src.copyTo(dst);
    } else if (is_bayer(from) && (to == PixelFormat::kRgb8 || to == PixelFormat::kMono8)) {
      if (image.width < 2 || image.height < 2) {
        return make_error(ErrorCode::kInvalidArgument,
                          "cannot demosaic a {}x{} {} image: needs at least 2x2 pixels",
                          image.width, image.height, to_string(from));
      }
      cv::cvtColor(src, dst,
                   to == PixelFormat::kRgb8 ? bayer_to_rgb_code(from) : bayer_to_gray_code(from));
    } else if (from == PixelFormat::kRgb8 && to == PixelFormat::kMono8) {
      cv::cvtColor(src, dst, cv::COLOR_RGB2GRAY);
    } else if (from == PixelFormat::kMono8 && to == PixelFormat::kRgb8) {
      cv::cvtColor(src, dst, cv::COLOR_GRAY2RGB);
    } else if (from == PixelFormat::kRgb8 && is_bayer(to)) {
      for (int y = 0; y < image.height; ++y) {
        const std::uint8_t* in = image.row(y);
        std::uint8_t* o = out.row(y);
        const int c0 = bayer_channel(to, 0, y), c1 = bayer_channel(to, 1, y);
        for (int x = 0; x < image.width; ++x) o[x] = in[3 * x + ((x & 1) ? c1 : c0)];
      }
    } else {
      return make_error(ErrorCode::kUnsupported, "cannot convert {} to {}", to_string(from),
                        to_string(to));
    }
  } catch (const cv::Exception& e) {
    return make_error(ErrorCode::kInternal, "OpenCV failed to convert {} to {}: {}",
                      to_string(from), to_string(to), e.what());
  }
  // cvtColor must have written into our buffer, not reallocated dst.
  FVV_CHECK(dst.data == out.data.data());
  return out;
}

Result<Image> demosaic(const Image& bayer) {
  if (!is_bayer(bayer.format)) {
    return make_error(ErrorCode::kInvalidArgument, "demosaic needs a Bayer image, got {}",
                      to_string(bayer.format));
  }
  return convert(bayer, PixelFormat::kRgb8);
}

Status write_picture(const std::filesystem::path& path, const cv::Mat& bgr) {
  const std::string ext = lowercase_extension(path);
  if (ext != ".png" && ext != ".jpg" && ext != ".jpeg") {
    return make_error(ErrorCode::kInvalidArgument, "{}: a picture is named .png or .jpg",
                      path.string());
  }
  std::vector<std::uint8_t> bytes;
  try {
    if (!cv::imencode(ext, bgr, bytes)) {
      return make_error(ErrorCode::kInternal, "{}: OpenCV could not encode the picture",
                        path.string());
    }
  } catch (const cv::Exception& e) {
    return make_error(ErrorCode::kInternal, "{}: OpenCV could not encode the picture: {}",
                      path.string(), e.what());
  }
  return write_file_atomically(
      path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()),
      /*durable=*/false);
}

}  // namespace fvv
