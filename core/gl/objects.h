// Move-only RAII wrappers of OpenGL object names (CONVENTIONS.md rule 5; Magnum's GL/Buffer.h is
// the model): each owns one name, deletes it in its destructor, can be moved but not copied, and
// is made by a static create() that reports GL errors as values.
//
// All objects are created with the 4.5 direct-state-access entry points (glCreate*), so they are
// complete from birth and none of these calls disturbs the current bindings, except bind().
//
// Threads and lifetime: every method, the destructor included, must run on the thread where the
// Context that created the object is current, and the object must die before that Context.
// A moved-from object holds name 0 and its destructor does nothing.
//
// Rows: every image-like object of fvv::gl stores the image's top row first (row 0 = image
// y = 0), the way fvv::Image and cv::Mat do; camera_projection.h renders that way round, so
// nothing is ever flipped (docs/gl.md, "Rows").
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <utility>

#include "core/gl/gl_api.h"
#include "core/image.h"
#include "core/result.h"

namespace fvv::gl {

namespace detail {
// A GL name plus the function that deletes it. Deleter is a stateless type with
// `static void destroy(GLuint)`.
template <typename Deleter>
class Handle {
 public:
  Handle() = default;
  explicit Handle(GLuint id) : id_(id) {}
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& other) noexcept : id_(std::exchange(other.id_, 0)) {}
  Handle& operator=(Handle&& other) noexcept {
    if (this != &other) {
      reset();
      id_ = std::exchange(other.id_, 0);
    }
    return *this;
  }
  ~Handle() { reset(); }
  GLuint get() const { return id_; }
  // Gives up ownership: the caller deletes the name.
  GLuint release() { return std::exchange(id_, 0); }
  void reset() {
    if (id_ != 0) Deleter::destroy(std::exchange(id_, 0));
  }

 private:
  GLuint id_ = 0;
};
struct BufferDeleter {
  static void destroy(GLuint id) { glDeleteBuffers(1, &id); }
};
struct VertexArrayDeleter {
  static void destroy(GLuint id) { glDeleteVertexArrays(1, &id); }
};
struct TextureDeleter {
  static void destroy(GLuint id) { glDeleteTextures(1, &id); }
};
struct RenderbufferDeleter {
  static void destroy(GLuint id) { glDeleteRenderbuffers(1, &id); }
};
struct FramebufferDeleter {
  static void destroy(GLuint id) { glDeleteFramebuffers(1, &id); }
};
struct QueryDeleter {
  static void destroy(GLuint id) { glDeleteQueries(1, &id); }
};
struct ProgramDeleter {
  static void destroy(GLuint id) { glDeleteProgram(id); }
};
struct ShaderDeleter {
  static void destroy(GLuint id) { glDeleteShader(id); }
};
}  // namespace detail

// A buffer with immutable storage (glNamedBufferStorage) of a fixed size in bytes.
class Buffer {
 public:
  // GL_DYNAMIC_STORAGE_BIT is what write() needs; add GL_MAP_READ_BIT etc. as required.
  static constexpr GLbitfield kDefaultFlags = GL_DYNAMIC_STORAGE_BIT;

  // `size_bytes` > 0 (kInvalidArgument otherwise); `data` is copied when not null, else the
  // contents are undefined. kNoSpace on GL_OUT_OF_MEMORY.
  static Result<Buffer> create(std::size_t size_bytes, const void* data = nullptr,
                               GLbitfield flags = kDefaultFlags);
  template <typename T>
  static Result<Buffer> create(std::span<const T> data, GLbitfield flags = kDefaultFlags) {
    return create(data.size_bytes(), data.data(), flags);
  }

  Buffer() = default;  // name 0, size 0
  GLuint id() const { return handle_.get(); }
  std::size_t size() const { return size_; }  // bytes

  // glNamedBufferSubData. kOutOfRange when [offset, offset + bytes.size()) exceeds size();
  // kInternal when the storage was made without GL_DYNAMIC_STORAGE_BIT.
  Status write(std::size_t offset_bytes, std::span<const std::byte> bytes);
  template <typename T>
  Status write(std::size_t offset_bytes, std::span<const T> data) {
    return write(offset_bytes, std::as_bytes(data));
  }
  // glGetNamedBufferSubData (waits for the GPU). kOutOfRange like write().
  Status read(std::size_t offset_bytes, std::span<std::byte> out) const;

  // glBindBufferBase / glBindBufferRange on an indexed target (GL_UNIFORM_BUFFER,
  // GL_SHADER_STORAGE_BUFFER, GL_TRANSFORM_FEEDBACK_BUFFER). The range must lie inside the
  // buffer and offset must be a multiple of the target's alignment (a bug otherwise: aborts).
  void bind_base(GLenum target, GLuint index) const;
  void bind_range(GLenum target, GLuint index, std::size_t offset_bytes,
                  std::size_t size_bytes) const;

 private:
  detail::Handle<detail::BufferDeleter> handle_;
  std::size_t size_ = 0;
  GLbitfield flags_ = 0;
};

// A vertex array object. It refers to buffers by name and does not own them: keep the buffers
// alive while the VAO is drawn with.
class VertexArray {
 public:
  static Result<VertexArray> create();
  VertexArray() = default;
  GLuint id() const { return handle_.get(); }

  // Feeds attribute `location` from `buffer` with `components` values of `type` per vertex,
  // `stride` bytes apart starting at `offset`; integer types are normalized when `normalized`
  // (e.g. GL_UNSIGNED_BYTE colours -> [0, 1]). Uses binding index = location.
  void attribute(GLuint location, const Buffer& buffer, GLint components, GLenum type,
                 bool normalized, GLsizei stride_bytes, std::size_t offset_bytes = 0);
  // Disables an attribute's array: shaders then read the constant set by glVertexAttrib*.
  void disable(GLuint location);
  // The index buffer of glDrawElements.
  void element_buffer(const Buffer& buffer);
  void bind() const { glBindVertexArray(handle_.get()); }

 private:
  detail::Handle<detail::VertexArrayDeleter> handle_;
};

// Texture sampling state shared by Texture2D and Texture2DArray.
struct SamplerOptions {
  GLenum min_filter = GL_LINEAR;  // GL_NEAREST, GL_LINEAR, or a mipmap one if levels > 1
  GLenum mag_filter = GL_LINEAR;
  GLenum wrap = GL_CLAMP_TO_EDGE;  // both s and t
};

// A 2-D texture with immutable storage (glTextureStorage2D). Row 0 is the image's top row.
class Texture2D {
 public:
  // `internal_format`: a sized format (GL_RGBA8, GL_R8, GL_R32F, GL_DEPTH24_STENCIL8, ...).
  // kInvalidArgument for a size outside 1..GL_MAX_TEXTURE_SIZE or levels < 1; kNoSpace on
  // GL_OUT_OF_MEMORY; kInternal for a format the driver refuses.
  static Result<Texture2D> create(int width, int height, GLenum internal_format, int levels = 1,
                                  const SamplerOptions& sampler = {});
  // A texture of the image's size, GL_RGBA8 for rgb8 (alpha 1) or GL_R8 for mono8 and Bayer
  // (raw values), holding its pixels; kInvalidArgument for an image failing check().
  static Result<Texture2D> from_image(const Image& image, const SamplerOptions& sampler = {});

  Texture2D() = default;
  GLuint id() const { return handle_.get(); }
  int width() const { return width_; }
  int height() const { return height_; }
  GLenum internal_format() const { return internal_format_; }

  // Replaces level 0 with the image's pixels (rgb8 -> RGB, mono8/Bayer -> RED), any stride.
  // kInvalidArgument when the sizes differ or the image fails check().
  Status upload(const Image& image);
  // Raw glTextureSubImage2D of level 0: `row_length_pixels` 0 means tight rows; the data must
  // hold width x height pixels of `format`/`type` (the caller's responsibility).
  Status upload(GLenum format, GLenum type, const void* data, int row_length_pixels = 0);
  void set_sampler(const SamplerOptions& sampler);
  void generate_mipmaps();
  void bind(GLuint unit) const { glBindTextureUnit(unit, handle_.get()); }

 private:
  detail::Handle<detail::TextureDeleter> handle_;
  int width_ = 0;
  int height_ = 0;
  GLenum internal_format_ = 0;
};

// An array of equally sized 2-D layers (e.g. the viewer's 8 camera images, sampled as
// sampler2DArray with the camera index as the layer).
class Texture2DArray {
 public:
  // Errors as Texture2D::create; layers in 1..GL_MAX_ARRAY_TEXTURE_LAYERS.
  static Result<Texture2DArray> create(int width, int height, int layers, GLenum internal_format,
                                       int levels = 1, const SamplerOptions& sampler = {});
  Texture2DArray() = default;
  GLuint id() const { return handle_.get(); }
  int width() const { return width_; }
  int height() const { return height_; }
  int layers() const { return layers_; }
  GLenum internal_format() const { return internal_format_; }

  // Replaces layer `layer` of level 0 with the image (as Texture2D::upload). kOutOfRange for a
  // bad layer, kInvalidArgument for a size mismatch.
  Status upload_layer(int layer, const Image& image);
  void set_sampler(const SamplerOptions& sampler);
  void generate_mipmaps();
  void bind(GLuint unit) const { glBindTextureUnit(unit, handle_.get()); }

 private:
  detail::Handle<detail::TextureDeleter> handle_;
  int width_ = 0;
  int height_ = 0;
  int layers_ = 0;
  GLenum internal_format_ = 0;
};

// A renderbuffer (storage for a framebuffer attachment that is never sampled).
class Renderbuffer {
 public:
  // kInvalidArgument for a size outside 1..GL_MAX_RENDERBUFFER_SIZE, kNoSpace on
  // GL_OUT_OF_MEMORY. `samples` > 1 makes a multisample renderbuffer (kUnsupported above
  // GL_MAX_SAMPLES).
  static Result<Renderbuffer> create(int width, int height, GLenum internal_format,
                                     int samples = 1);
  Renderbuffer() = default;
  GLuint id() const { return handle_.get(); }
  int width() const { return width_; }
  int height() const { return height_; }
  GLenum internal_format() const { return internal_format_; }
  int samples() const { return samples_; }

 private:
  detail::Handle<detail::RenderbufferDeleter> handle_;
  int width_ = 0;
  int height_ = 0;
  GLenum internal_format_ = 0;
  int samples_ = 1;
};

// A query object: GL_TIME_ELAPSED (GPU time, ns), GL_SAMPLES_PASSED (fragments that passed the
// depth and stencil tests: an XOR energy can be counted this way), GL_PRIMITIVES_GENERATED, ...
// One begin()/end() at a time per target.
class Query {
 public:
  static Result<Query> create(GLenum target);
  Query() = default;
  GLuint id() const { return handle_.get(); }
  GLenum target() const { return target_; }
  void begin() { glBeginQuery(target_, handle_.get()); }
  void end() { glEndQuery(target_); }
  // Waits for the result (ns for GL_TIME_ELAPSED, a count otherwise). kInternal on a GL error,
  // e.g. when end() was not called.
  Result<std::uint64_t> result() const;

 private:
  detail::Handle<detail::QueryDeleter> handle_;
  GLenum target_ = 0;
};

}  // namespace fvv::gl
