#include "core/gl/framebuffer.h"

#include "core/gl/context.h"

#include <opencv2/imgproc.hpp>

namespace fvv::gl {
namespace {

std::string status_name(GLenum status) {
  switch (status) {
    case GL_FRAMEBUFFER_COMPLETE:
      return "GL_FRAMEBUFFER_COMPLETE";
    case GL_FRAMEBUFFER_UNDEFINED:
      return "GL_FRAMEBUFFER_UNDEFINED";
    case GL_FRAMEBUFFER_INCOMPLETE_ATTACHMENT:
      return "GL_FRAMEBUFFER_INCOMPLETE_ATTACHMENT";
    case GL_FRAMEBUFFER_INCOMPLETE_MISSING_ATTACHMENT:
      return "GL_FRAMEBUFFER_INCOMPLETE_MISSING_ATTACHMENT";
    case GL_FRAMEBUFFER_UNSUPPORTED:
      return "GL_FRAMEBUFFER_UNSUPPORTED";
    case GL_FRAMEBUFFER_INCOMPLETE_MULTISAMPLE:
      return "GL_FRAMEBUFFER_INCOMPLETE_MULTISAMPLE";
    default:
      return fmt::format("{:#06x}", status);
  }
}

int bytes_per_pixel(GLenum format, GLenum type) {
  int channels = 1;
  switch (format) {
    case GL_RG:
      channels = 2;
      break;
    case GL_RGB:
      channels = 3;
      break;
    case GL_RGBA:
      channels = 4;
      break;
    default:
      channels = 1;
      break;
  }
  const int size = (type == GL_FLOAT || type == GL_UNSIGNED_INT || type == GL_INT) ? 4 : 1;
  return channels * size;
}

}  // namespace

GLenum gl_internal_format(ColorFormat format) {
  switch (format) {
    case ColorFormat::kRgba8:
      return GL_RGBA8;
    case ColorFormat::kR8:
      return GL_R8;
    case ColorFormat::kR32f:
      return GL_R32F;
  }
  return GL_RGBA8;
}

Result<Framebuffer> Framebuffer::create(const FramebufferOptions& options) {
  if (options.color.size() > 8) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::create: {} colour attachments, at most 8",
                      options.color.size());
  }
  Framebuffer fb;
  fb.width_ = options.width;
  fb.height_ = options.height;
  fb.color_formats_ = options.color;
  fb.depth_format_ = options.depth;
  fb.samples_ = options.samples;
  const SamplerOptions nearest{GL_NEAREST, GL_NEAREST, GL_CLAMP_TO_EDGE};
  for (ColorFormat format : options.color) {
    if (options.samples > 1) {
      FVV_ASSIGN_OR_RETURN(Renderbuffer b,
                           Renderbuffer::create(options.width, options.height,
                                                gl_internal_format(format), options.samples));
      fb.color_buffers_.push_back(std::move(b));
    } else {
      FVV_ASSIGN_OR_RETURN(Texture2D t, Texture2D::create(options.width, options.height,
                                                          gl_internal_format(format), 1, nearest));
      fb.colors_.push_back(std::move(t));
    }
  }
  if (options.depth != DepthFormat::kNone) {
    const GLenum format = options.depth == DepthFormat::kDepth24Stencil8 ? GL_DEPTH24_STENCIL8
                                                                         : GL_DEPTH_COMPONENT32F;
    FVV_ASSIGN_OR_RETURN(fb.depth_, Renderbuffer::create(options.width, options.height, format,
                                                         options.samples));
  }
  if (options.color.empty() && options.depth == DepthFormat::kNone) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::create: neither colour nor depth attachments");
  }
  GLuint id = 0;
  glCreateFramebuffers(1, &id);
  fb.handle_ = detail::Handle<detail::FramebufferDeleter>(id);
  std::vector<GLenum> draw_buffers;
  for (std::size_t i = 0; i < fb.colors_.size(); ++i) {
    const GLenum attachment = GL_COLOR_ATTACHMENT0 + static_cast<GLenum>(i);
    glNamedFramebufferTexture(id, attachment, fb.colors_[i].id(), 0);
    draw_buffers.push_back(attachment);
  }
  for (std::size_t i = 0; i < fb.color_buffers_.size(); ++i) {
    const GLenum attachment = GL_COLOR_ATTACHMENT0 + static_cast<GLenum>(i);
    glNamedFramebufferRenderbuffer(id, attachment, GL_RENDERBUFFER, fb.color_buffers_[i].id());
    draw_buffers.push_back(attachment);
  }
  if (options.depth == DepthFormat::kDepth24Stencil8) {
    glNamedFramebufferRenderbuffer(id, GL_DEPTH_STENCIL_ATTACHMENT, GL_RENDERBUFFER,
                                   fb.depth_.id());
  } else if (options.depth == DepthFormat::kDepth32f) {
    glNamedFramebufferRenderbuffer(id, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, fb.depth_.id());
  }
  if (draw_buffers.empty()) {
    glNamedFramebufferDrawBuffer(id, GL_NONE);
    glNamedFramebufferReadBuffer(id, GL_NONE);
  } else {
    glNamedFramebufferDrawBuffers(id, static_cast<GLsizei>(draw_buffers.size()),
                                  draw_buffers.data());
  }
  const GLenum status = glCheckNamedFramebufferStatus(id, GL_FRAMEBUFFER);
  if (status != GL_FRAMEBUFFER_COMPLETE) {
    return make_error(ErrorCode::kUnsupported,
                      "Framebuffer::create({}x{}, {} colour, depth {}): incomplete ({})",
                      options.width, options.height, options.color.size(),
                      static_cast<int>(options.depth), status_name(status));
  }
  FVV_TRY(check_gl_error("Framebuffer::create"));
  return fb;
}

ColorFormat Framebuffer::color_format(int attachment) const {
  FVV_CHECK(attachment >= 0 && attachment < color_count());
  return color_formats_[static_cast<std::size_t>(attachment)];
}

const Texture2D& Framebuffer::color_texture(int attachment) const {
  FVV_CHECK(attachment >= 0 && attachment < color_count() && samples_ == 1);
  return colors_[static_cast<std::size_t>(attachment)];
}

void Framebuffer::bind() const {
  glBindFramebuffer(GL_FRAMEBUFFER, handle_.get());
  glViewport(0, 0, width_, height_);
}

void Framebuffer::clear_color(int attachment, const Eigen::Vector4f& value) const {
  FVV_CHECK(attachment >= 0 && attachment < color_count());
  glClearNamedFramebufferfv(handle_.get(), GL_COLOR, attachment, value.data());
}

Status Framebuffer::resolve_to(const Framebuffer& target, int attachment,
                               int target_attachment) const {
  if (attachment < 0 || attachment >= color_count() || target_attachment < 0 ||
      target_attachment >= target.color_count()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::resolve_to: attachment {} -> {} out of range ({} and {} "
                      "attachments)",
                      attachment, target_attachment, color_count(), target.color_count());
  }
  if (target.width_ != width_ || target.height_ != height_ ||
      color_format(attachment) != target.color_format(target_attachment)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::resolve_to: {}x{} format {} into {}x{} format {}", width_,
                      height_, static_cast<int>(color_format(attachment)), target.width_,
                      target.height_, static_cast<int>(target.color_format(target_attachment)));
  }
  glNamedFramebufferReadBuffer(handle_.get(), GL_COLOR_ATTACHMENT0 + attachment);
  glNamedFramebufferDrawBuffer(target.id(), GL_COLOR_ATTACHMENT0 + target_attachment);
  glBlitNamedFramebuffer(handle_.get(), target.id(), 0, 0, width_, height_, 0, 0, width_,
                         height_, GL_COLOR_BUFFER_BIT, GL_NEAREST);
  // Restore drawing into every attachment of the target.
  std::vector<GLenum> draw_buffers;
  for (int i = 0; i < target.color_count(); ++i) draw_buffers.push_back(GL_COLOR_ATTACHMENT0 + i);
  glNamedFramebufferDrawBuffers(target.id(), static_cast<GLsizei>(draw_buffers.size()),
                                draw_buffers.data());
  return check_gl_error("Framebuffer::resolve_to");
}

void Framebuffer::clear_depth_stencil(float depth, int stencil) const {
  if (depth_format_ == DepthFormat::kDepth24Stencil8) {
    glClearNamedFramebufferfi(handle_.get(), GL_DEPTH_STENCIL, 0, depth, stencil);
  } else if (depth_format_ == DepthFormat::kDepth32f) {
    glClearNamedFramebufferfv(handle_.get(), GL_DEPTH, 0, &depth);
  }
}

Status Framebuffer::check_attachment(int attachment, const char* what) const {
  if (attachment < 0 || attachment >= color_count()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::{}: no colour attachment {} (it has {})", what, attachment,
                      color_count());
  }
  if (samples_ > 1) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::{}: a {}-sample framebuffer cannot be read back; resolve_to() "
                      "a single-sample one first",
                      what, samples_);
  }
  return {};
}

Status Framebuffer::read_pixels(int attachment, const PixelBox& box, GLenum format, GLenum type,
                                std::span<std::byte> out) const {
  if (samples_ > 1) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::read_pixels: a {}-sample framebuffer cannot be read back; "
                      "resolve_to() a single-sample one first",
                      samples_);
  }
  if (box.x0 < 0 || box.y0 < 0 || box.x1 > width_ || box.y1 > height_ || box.x0 > box.x1 ||
      box.y0 > box.y1) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::read_pixels: box [{}, {}) x [{}, {}) outside {}x{}", box.x0,
                      box.x1, box.y0, box.y1, width_, height_);
  }
  const std::size_t need = static_cast<std::size_t>(box.width()) *
                           static_cast<std::size_t>(box.height()) *
                           static_cast<std::size_t>(bytes_per_pixel(format, type));
  if (out.size() != need) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::read_pixels: buffer of {} bytes, the box needs {}", out.size(),
                      need);
  }
  if (format != GL_STENCIL_INDEX && format != GL_DEPTH_COMPONENT) {
    FVV_TRY(check_attachment(attachment, "read_pixels"));
    glNamedFramebufferReadBuffer(handle_.get(),
                                 GL_COLOR_ATTACHMENT0 + static_cast<GLenum>(attachment));
  }
  if (need == 0) return {};
  glBindFramebuffer(GL_READ_FRAMEBUFFER, handle_.get());
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  // Window row y is image row y (see the header), so GL's bottom-up row order is the image's
  // top-down one: no flip.
  glReadPixels(box.x0, box.y0, box.width(), box.height(), format, type, out.data());
  glPixelStorei(GL_PACK_ALIGNMENT, 4);
  return check_gl_error("Framebuffer::read_pixels");
}

Result<Image> Framebuffer::read_rgb8(int attachment) const {
  Image image;
  FVV_TRY(read_rgb8_into(&image, attachment));
  return image;
}

Status Framebuffer::read_rgb8_into(Image* out, int attachment) const {
  FVV_TRY(check_attachment(attachment, "read_rgb8"));
  if (color_format(attachment) != ColorFormat::kRgba8) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::read_rgb8: attachment {} is not RGBA8", attachment);
  }
  // RGBA is the driver's native layout (a plain copy); GL_RGB made Mesa's packer convert each
  // pixel, 7.4 ms for 1280x720 against 1 ms here with the channel drop done by OpenCV.
  thread_local std::vector<std::uint8_t> rgba;
  rgba.resize(static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_) * 4);
  FVV_TRY(read_pixels(attachment, {0, 0, width_, height_}, GL_RGBA, GL_UNSIGNED_BYTE,
                      std::as_writable_bytes(std::span(rgba))));
  if (out->width != width_ || out->height != height_ || out->format != PixelFormat::kRgb8 ||
      out->stride != 3 * width_ || out->data.size() != static_cast<std::size_t>(3 * width_) * height_) {
    FVV_ASSIGN_OR_RETURN(*out, Image::create(width_, height_, PixelFormat::kRgb8));
  }
  const cv::Mat src(height_, width_, CV_8UC4, rgba.data());
  cv::Mat dst = as_mat(*out);
  cv::cvtColor(src, dst, cv::COLOR_RGBA2RGB);
  return {};
}

Result<Image> Framebuffer::read_mono8(int attachment) const {
  FVV_TRY(check_attachment(attachment, "read_mono8"));
  if (color_format(attachment) != ColorFormat::kR8) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::read_mono8: attachment {} is not R8", attachment);
  }
  FVV_ASSIGN_OR_RETURN(Image image, Image::create(width_, height_, PixelFormat::kMono8));
  FVV_TRY(read_pixels(attachment, {0, 0, width_, height_}, GL_RED, GL_UNSIGNED_BYTE,
                      std::as_writable_bytes(std::span(image.data))));
  return image;
}

Result<cv::Mat> Framebuffer::read_mat(int attachment) const {
  FVV_TRY(check_attachment(attachment, "read_mat"));
  int type = CV_8UC4;
  GLenum format = GL_RGBA, gl_type = GL_UNSIGNED_BYTE;
  switch (color_format(attachment)) {
    case ColorFormat::kRgba8:
      break;
    case ColorFormat::kR8:
      type = CV_8UC1;
      format = GL_RED;
      break;
    case ColorFormat::kR32f:
      type = CV_32FC1;
      format = GL_RED;
      gl_type = GL_FLOAT;
      break;
  }
  cv::Mat mat(height_, width_, type);
  FVV_TRY(
      read_pixels(attachment, {0, 0, width_, height_}, format, gl_type,
                  std::span(reinterpret_cast<std::byte*>(mat.data), mat.total() * mat.elemSize())));
  return mat;
}

Status Framebuffer::read_mask(int attachment, BitMask* out) const {
  FVV_TRY(check_attachment(attachment, "read_mask"));
  if (color_format(attachment) == ColorFormat::kR32f) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::read_mask: attachment {} is R32F, not 8-bit", attachment);
  }
  scratch_.resize(static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_));
  FVV_TRY(read_pixels(attachment, {0, 0, width_, height_}, GL_RED, GL_UNSIGNED_BYTE,
                      std::as_writable_bytes(std::span(scratch_))));
  mask_from_bytes(scratch_.data(), width_, height_, static_cast<std::size_t>(width_), out);
  return {};
}

Status Framebuffer::read_stencil_mask(BitMask* out, std::uint8_t bits) const {
  if (depth_format_ != DepthFormat::kDepth24Stencil8) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Framebuffer::read_stencil_mask: the framebuffer has no stencil");
  }
  scratch_.resize(static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_));
  FVV_TRY(read_pixels(-1, {0, 0, width_, height_}, GL_STENCIL_INDEX, GL_UNSIGNED_BYTE,
                      std::as_writable_bytes(std::span(scratch_))));
  mask_from_bytes(scratch_.data(), width_, height_, static_cast<std::size_t>(width_), out, bits);
  return {};
}

void mask_from_bytes(const std::uint8_t* bytes, int width, int height, std::size_t stride,
                     BitMask* out, std::uint8_t bits) {
  if (out->width() != width || out->height() != height) *out = BitMask(width, height);
  const int full_words = width / 64;
  const int tail = width % 64;
  for (int y = 0; y < height; ++y) {
    const std::uint8_t* src = bytes + static_cast<std::size_t>(y) * stride;
    std::uint64_t* dst = out->row(y);
    for (int w = 0; w < full_words; ++w) {
      const std::uint8_t* p = src + 64 * w;
      std::uint64_t word = 0;
      // Branch-free so that the compiler vectorizes it (a compare and a mask move per 64 px).
      for (int b = 0; b < 64; ++b) word |= static_cast<std::uint64_t>((p[b] & bits) != 0) << b;
      dst[w] = word;
    }
    int w = full_words;
    if (tail != 0) {
      const std::uint8_t* p = src + 64 * full_words;
      std::uint64_t word = 0;
      for (int b = 0; b < tail; ++b) word |= static_cast<std::uint64_t>((p[b] & bits) != 0) << b;
      dst[w++] = word;
    }
    // Keep the padding invariant of BitMask.
    for (; w < out->words_per_row(); ++w) dst[w] = 0;
  }
}

}  // namespace fvv::gl
