// Off-screen render targets and their readback into fvv::Image, cv::Mat and BitMask.
//
// Rows: framebuffer row y (GL window y, glReadPixels' y) is image row y, top row first. The
// projection of camera_projection.h draws image pixel (u, v) at window (u + 0.5, v + 0.5), so
// reading rows in GL's order already gives the image top row first: nothing is flipped, here or
// anywhere in fvv::gl. (Presenting on a window, which shows window row 0 at the bottom, is the
// one place that needs a flip: glBlitNamedFramebuffer(src, 0, 0, 0, w, h, 0, h, w, 0, ...).)
//
// Threads and lifetime: as every fvv::gl object (objects.h).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core/mat.hpp>
#include <span>
#include <vector>

#include "core/gl/objects.h"
#include "core/image.h"
#include "core/mask.h"

namespace fvv::gl {

enum class ColorFormat {
  kRgba8,  // GL_RGBA8: colour images
  kR8,     // GL_R8: silhouettes, masks (0 or 255)
  kR32f,   // GL_R32F: depth in metres, any float quantity
};
enum class DepthFormat {
  kNone,
  kDepth24Stencil8,  // GL_DEPTH24_STENCIL8: depth test plus an 8-bit stencil
  kDepth32f,         // GL_DEPTH_COMPONENT32F: depth test only
};
GLenum gl_internal_format(ColorFormat format);

struct FramebufferOptions {
  int width = 0;   // pixels
  int height = 0;  // pixels
  // Colour attachments, GL_COLOR_ATTACHMENT0 + i in this order (each a Texture2D that shaders
  // can sample); at most 8, possibly none (depth/stencil only).
  std::vector<ColorFormat> color = {ColorFormat::kRgba8};
  DepthFormat depth = DepthFormat::kDepth24Stencil8;  // a Renderbuffer
  // Samples per pixel. Above 1 (MSAA: coverage and depth per sample, the fragment shader once
  // per pixel and triangle) the colour attachments are multisample renderbuffers, not textures:
  // color_texture() and the readbacks are not available; resolve_to() a single-sample
  // framebuffer of the same size first.
  int samples = 1;
};

class Framebuffer {
 public:
  // Errors: kInvalidArgument for a size outside the driver's limits or more than 8 colour
  // attachments; kUnsupported when the driver reports the combination incomplete (the message
  // names the glCheckFramebufferStatus value); kNoSpace on GL_OUT_OF_MEMORY.
  static Result<Framebuffer> create(const FramebufferOptions& options);

  Framebuffer() = default;
  GLuint id() const { return handle_.get(); }
  int width() const { return width_; }
  int height() const { return height_; }
  int color_count() const { return static_cast<int>(color_formats_.size()); }
  ColorFormat color_format(int attachment) const;
  DepthFormat depth_format() const { return depth_format_; }
  int samples() const { return samples_; }
  // The texture behind colour attachment i (0 <= i < color_count() and samples() == 1; a bug
  // otherwise: aborts).
  const Texture2D& color_texture(int attachment) const;

  // Binds as GL_FRAMEBUFFER (draw and read), draws into every colour attachment, and sets the
  // viewport to the whole framebuffer.
  void bind() const;
  // glClearNamedFramebuffer of one colour attachment with a float value (for kR8/kRgba8,
  // components in [0, 1]).
  void clear_color(int attachment, const Eigen::Vector4f& value) const;
  // Depth to `depth` (window depth in [0, 1]) and stencil to `stencil`; only what exists.
  void clear_depth_stencil(float depth = 1.0f, int stencil = 0) const;

  // Averages the samples of colour attachment `attachment` into attachment `target_attachment`
  // of `target` (glBlitNamedFramebuffer). kInvalidArgument unless both exist, the sizes are
  // equal and the formats match.
  Status resolve_to(const Framebuffer& target, int attachment = 0, int target_attachment = 0) const;

  // Readback of whole attachments (glReadPixels, waits for rendering). The size is always the
  // framebuffer's; errors are kInvalidArgument for a wrong attachment index or format.
  //   read_rgb8:  kRgba8 attachment -> rgb8 Image (alpha dropped).
  //   read_mono8: kR8 attachment -> mono8 Image.
  //   read_mat:   kRgba8 -> CV_8UC4 (R, G, B, A order), kR8 -> CV_8UC1, kR32f -> CV_32FC1.
  //   read_mask:  kR8 or kRgba8 attachment -> BitMask, set where the red channel is not 0.
  //   read_stencil_mask: the stencil -> BitMask, set where stencil & `bits` is not 0
  //                      (kInvalidArgument unless depth is kDepth24Stencil8).
  // read_mask/read_stencil_mask reuse `out`'s storage when it already has the right size.
  Result<Image> read_rgb8(int attachment = 0) const;
  // The same into `out`, whose buffer is reused when it already is an rgb8 image of this size
  // (a render loop then allocates nothing per frame: a fresh 1280x720 image cost a 2.7 MB memset
  // and its page faults every frame).
  Status read_rgb8_into(Image* out, int attachment = 0) const;
  Result<Image> read_mono8(int attachment = 0) const;
  Result<cv::Mat> read_mat(int attachment = 0) const;
  Status read_mask(int attachment, BitMask* out) const;
  Status read_stencil_mask(BitMask* out, std::uint8_t bits = 0xff) const;

  // The general case: rectangle `box` (image pixel coordinates, inside the framebuffer) of
  // attachment `attachment` (or the stencil, attachment -1 with format GL_STENCIL_INDEX) in
  // `format`/`type` into `out`, rows tight (pack alignment 1), top row first.
  // kInvalidArgument when `box` is outside the framebuffer or `out` has not exactly
  // box.width() * box.height() * bytes-per-pixel bytes.
  Status read_pixels(int attachment, const PixelBox& box, GLenum format, GLenum type,
                     std::span<std::byte> out) const;

 private:
  Status check_attachment(int attachment, const char* what) const;

  detail::Handle<detail::FramebufferDeleter> handle_;
  int width_ = 0;
  int height_ = 0;
  std::vector<Texture2D> colors_;           // samples_ == 1
  std::vector<Renderbuffer> color_buffers_;  // samples_ > 1
  std::vector<ColorFormat> color_formats_;
  int samples_ = 1;
  Renderbuffer depth_;
  DepthFormat depth_format_ = DepthFormat::kNone;
  mutable std::vector<std::uint8_t> scratch_;  // readback staging for the masks
};

// Packs 8-bit pixels into `out` (resized to width x height if needed): pixel set where the byte
// is not 0 (after `& bits`). Rows of `bytes` are `stride` bytes apart, top row first.
void mask_from_bytes(const std::uint8_t* bytes, int width, int height, std::size_t stride,
                     BitMask* out, std::uint8_t bits = 0xff);

}  // namespace fvv::gl
