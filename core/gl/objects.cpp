#include "core/gl/objects.h"

#include "core/gl/context.h"

namespace fvv::gl {
namespace {

GLint get_integer(GLenum name) {
  GLint v = 0;
  glGetIntegerv(name, &v);
  return v;
}

Status check_size(const char* what, int width, int height, GLenum max_name) {
  const int max_size = get_integer(max_name);
  if (width < 1 || height < 1 || width > max_size || height > max_size) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{}: size {}x{} outside 1..{} (the driver's limit)", what, width, height,
                      max_size);
  }
  return {};
}

// The GL format and the unpack row length for an fvv::Image.
struct ImageUpload {
  GLenum format;
  int row_length;
};
ImageUpload image_upload(const Image& image) {
  const int bpp = bytes_per_pixel(image.format);
  return {bpp == 3 ? static_cast<GLenum>(GL_RGB) : static_cast<GLenum>(GL_RED), image.stride / bpp};
}

Status upload_image(GLuint texture, int layer, const Image& image, int width, int height,
                    const char* what) {
  FVV_TRY(image.check());
  if (image.width != width || image.height != height) {
    return make_error(ErrorCode::kInvalidArgument, "{}: image is {}x{}, texture is {}x{}", what,
                      image.width, image.height, width, height);
  }
  const int bpp = bytes_per_pixel(image.format);
  if (image.stride % bpp != 0) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{}: image stride {} is not a whole number of {}-byte pixels", what,
                      image.stride, bpp);
  }
  const ImageUpload up = image_upload(image);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glPixelStorei(GL_UNPACK_ROW_LENGTH, up.row_length);
  if (layer < 0) {
    glTextureSubImage2D(texture, 0, 0, 0, width, height, up.format, GL_UNSIGNED_BYTE,
                        image.data.data());
  } else {
    glTextureSubImage3D(texture, 0, 0, 0, layer, width, height, 1, up.format, GL_UNSIGNED_BYTE,
                        image.data.data());
  }
  glPixelStorei(GL_UNPACK_ROW_LENGTH, 0);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 4);
  return check_gl_error(what);
}

void apply_sampler(GLuint texture, const SamplerOptions& s) {
  glTextureParameteri(texture, GL_TEXTURE_MIN_FILTER, static_cast<GLint>(s.min_filter));
  glTextureParameteri(texture, GL_TEXTURE_MAG_FILTER, static_cast<GLint>(s.mag_filter));
  glTextureParameteri(texture, GL_TEXTURE_WRAP_S, static_cast<GLint>(s.wrap));
  glTextureParameteri(texture, GL_TEXTURE_WRAP_T, static_cast<GLint>(s.wrap));
}

}  // namespace

// --- Buffer ---------------------------------------------------------------------------------

Result<Buffer> Buffer::create(std::size_t size_bytes, const void* data, GLbitfield flags) {
  if (size_bytes == 0) {
    return make_error(ErrorCode::kInvalidArgument, "Buffer::create: size 0 (GL needs > 0)");
  }
  FVV_TRY(check_gl_error("an earlier GL call left an error (found before Buffer::create)"));
  GLuint id = 0;
  glCreateBuffers(1, &id);
  Buffer b;
  b.handle_ = detail::Handle<detail::BufferDeleter>(id);
  b.size_ = size_bytes;
  b.flags_ = flags;
  glNamedBufferStorage(id, static_cast<GLsizeiptr>(size_bytes), data, flags);
  FVV_TRY(check_gl_error(fmt::format("Buffer::create({} bytes)", size_bytes)));
  return b;
}

Status Buffer::write(std::size_t offset_bytes, std::span<const std::byte> bytes) {
  if (offset_bytes > size_ || bytes.size() > size_ - offset_bytes) {
    return make_error(ErrorCode::kOutOfRange,
                      "Buffer::write: bytes [{}, {}) outside the buffer's {} bytes", offset_bytes,
                      offset_bytes + bytes.size(), size_);
  }
  if ((flags_ & GL_DYNAMIC_STORAGE_BIT) == 0) {
    return make_error(ErrorCode::kInternal,
                      "Buffer::write: storage made without GL_DYNAMIC_STORAGE_BIT");
  }
  if (bytes.empty()) return {};
  glNamedBufferSubData(handle_.get(), static_cast<GLintptr>(offset_bytes),
                       static_cast<GLsizeiptr>(bytes.size()), bytes.data());
  return {};
}

Status Buffer::read(std::size_t offset_bytes, std::span<std::byte> out) const {
  if (offset_bytes > size_ || out.size() > size_ - offset_bytes) {
    return make_error(ErrorCode::kOutOfRange,
                      "Buffer::read: bytes [{}, {}) outside the buffer's {} bytes", offset_bytes,
                      offset_bytes + out.size(), size_);
  }
  if (out.empty()) return {};
  glGetNamedBufferSubData(handle_.get(), static_cast<GLintptr>(offset_bytes),
                          static_cast<GLsizeiptr>(out.size()), out.data());
  return check_gl_error("Buffer::read");
}

void Buffer::bind_base(GLenum target, GLuint index) const {
  glBindBufferBase(target, index, handle_.get());
}

void Buffer::bind_range(GLenum target, GLuint index, std::size_t offset_bytes,
                        std::size_t size_bytes) const {
  FVV_CHECK(offset_bytes <= size_ && size_bytes <= size_ - offset_bytes);
  glBindBufferRange(target, index, handle_.get(), static_cast<GLintptr>(offset_bytes),
                    static_cast<GLsizeiptr>(size_bytes));
}

// --- VertexArray ----------------------------------------------------------------------------

Result<VertexArray> VertexArray::create() {
  GLuint id = 0;
  glCreateVertexArrays(1, &id);
  VertexArray v;
  v.handle_ = detail::Handle<detail::VertexArrayDeleter>(id);
  FVV_TRY(check_gl_error("VertexArray::create"));
  return v;
}

void VertexArray::attribute(GLuint location, const Buffer& buffer, GLint components, GLenum type,
                            bool normalized, GLsizei stride_bytes, std::size_t offset_bytes) {
  const GLuint vao = handle_.get();
  glVertexArrayVertexBuffer(vao, location, buffer.id(), static_cast<GLintptr>(offset_bytes),
                            stride_bytes);
  glVertexArrayAttribFormat(vao, location, components, type, normalized ? GL_TRUE : GL_FALSE, 0);
  glVertexArrayAttribBinding(vao, location, location);
  glEnableVertexArrayAttrib(vao, location);
}

void VertexArray::disable(GLuint location) { glDisableVertexArrayAttrib(handle_.get(), location); }

void VertexArray::element_buffer(const Buffer& buffer) {
  glVertexArrayElementBuffer(handle_.get(), buffer.id());
}

// --- Texture2D ------------------------------------------------------------------------------

Result<Texture2D> Texture2D::create(int width, int height, GLenum internal_format, int levels,
                                    const SamplerOptions& sampler) {
  FVV_TRY(check_size("Texture2D::create", width, height, GL_MAX_TEXTURE_SIZE));
  if (levels < 1) {
    return make_error(ErrorCode::kInvalidArgument, "Texture2D::create: levels {} < 1", levels);
  }
  FVV_TRY(check_gl_error("an earlier GL call left an error (found before Texture2D::create)"));
  GLuint id = 0;
  glCreateTextures(GL_TEXTURE_2D, 1, &id);
  Texture2D t;
  t.handle_ = detail::Handle<detail::TextureDeleter>(id);
  t.width_ = width;
  t.height_ = height;
  t.internal_format_ = internal_format;
  glTextureStorage2D(id, levels, internal_format, width, height);
  apply_sampler(id, sampler);
  FVV_TRY(check_gl_error(
      fmt::format("Texture2D::create({}x{}, format {:#x})", width, height, internal_format)));
  return t;
}

Result<Texture2D> Texture2D::from_image(const Image& image, const SamplerOptions& sampler) {
  FVV_TRY(image.check());
  const GLenum format = bytes_per_pixel(image.format) == 3 ? GL_RGBA8 : GL_R8;
  FVV_ASSIGN_OR_RETURN(Texture2D t, create(image.width, image.height, format, 1, sampler));
  FVV_TRY(t.upload(image));
  return t;
}

Status Texture2D::upload(const Image& image) {
  return upload_image(handle_.get(), -1, image, width_, height_, "Texture2D::upload");
}

Status Texture2D::upload(GLenum format, GLenum type, const void* data, int row_length_pixels) {
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glPixelStorei(GL_UNPACK_ROW_LENGTH, row_length_pixels);
  glTextureSubImage2D(handle_.get(), 0, 0, 0, width_, height_, format, type, data);
  glPixelStorei(GL_UNPACK_ROW_LENGTH, 0);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 4);
  return check_gl_error("Texture2D::upload");
}

void Texture2D::set_sampler(const SamplerOptions& sampler) {
  apply_sampler(handle_.get(), sampler);
}

void Texture2D::generate_mipmaps() { glGenerateTextureMipmap(handle_.get()); }

// --- Texture2DArray -------------------------------------------------------------------------

Result<Texture2DArray> Texture2DArray::create(int width, int height, int layers,
                                              GLenum internal_format, int levels,
                                              const SamplerOptions& sampler) {
  FVV_TRY(check_size("Texture2DArray::create", width, height, GL_MAX_TEXTURE_SIZE));
  const int max_layers = get_integer(GL_MAX_ARRAY_TEXTURE_LAYERS);
  if (layers < 1 || layers > max_layers) {
    return make_error(ErrorCode::kInvalidArgument,
                      "Texture2DArray::create: {} layers outside 1..{}", layers, max_layers);
  }
  if (levels < 1) {
    return make_error(ErrorCode::kInvalidArgument, "Texture2DArray::create: levels {} < 1", levels);
  }
  FVV_TRY(check_gl_error("an earlier GL call left an error (found before Texture2DArray::create)"));
  GLuint id = 0;
  glCreateTextures(GL_TEXTURE_2D_ARRAY, 1, &id);
  Texture2DArray t;
  t.handle_ = detail::Handle<detail::TextureDeleter>(id);
  t.width_ = width;
  t.height_ = height;
  t.layers_ = layers;
  t.internal_format_ = internal_format;
  glTextureStorage3D(id, levels, internal_format, width, height, layers);
  apply_sampler(id, sampler);
  FVV_TRY(check_gl_error(fmt::format("Texture2DArray::create({}x{}x{}, format {:#x})", width,
                                     height, layers, internal_format)));
  return t;
}

Status Texture2DArray::upload_layer(int layer, const Image& image) {
  if (layer < 0 || layer >= layers_) {
    return make_error(ErrorCode::kOutOfRange, "Texture2DArray::upload_layer: layer {} not in 0..{}",
                      layer, layers_ - 1);
  }
  return upload_image(handle_.get(), layer, image, width_, height_, "Texture2DArray::upload_layer");
}

void Texture2DArray::set_sampler(const SamplerOptions& sampler) {
  apply_sampler(handle_.get(), sampler);
}

void Texture2DArray::generate_mipmaps() { glGenerateTextureMipmap(handle_.get()); }

// --- Renderbuffer ---------------------------------------------------------------------------

Result<Renderbuffer> Renderbuffer::create(int width, int height, GLenum internal_format,
                                          int samples) {
  FVV_TRY(check_size("Renderbuffer::create", width, height, GL_MAX_RENDERBUFFER_SIZE));
  FVV_TRY(check_gl_error("an earlier GL call left an error (found before Renderbuffer::create)"));
  GLint max_samples = 1;
  glGetIntegerv(GL_MAX_SAMPLES, &max_samples);
  if (samples < 1 || samples > max_samples) {
    return make_error(ErrorCode::kUnsupported,
                      "Renderbuffer::create: {} samples, the driver allows 1..{}", samples,
                      max_samples);
  }
  GLuint id = 0;
  glCreateRenderbuffers(1, &id);
  Renderbuffer r;
  r.handle_ = detail::Handle<detail::RenderbufferDeleter>(id);
  r.width_ = width;
  r.height_ = height;
  r.internal_format_ = internal_format;
  r.samples_ = samples;
  if (samples > 1) {
    glNamedRenderbufferStorageMultisample(id, samples, internal_format, width, height);
  } else {
    glNamedRenderbufferStorage(id, internal_format, width, height);
  }
  FVV_TRY(check_gl_error(fmt::format("Renderbuffer::create({}x{}, format {:#x}, {} samples)",
                                     width, height, internal_format, samples)));
  return r;
}

// --- Query ----------------------------------------------------------------------------------

Result<Query> Query::create(GLenum target) {
  FVV_TRY(check_gl_error("an earlier GL call left an error (found before Query::create)"));
  GLuint id = 0;
  glCreateQueries(target, 1, &id);
  Query q;
  q.handle_ = detail::Handle<detail::QueryDeleter>(id);
  q.target_ = target;
  FVV_TRY(check_gl_error(fmt::format("Query::create(target {:#x})", target)));
  return q;
}

Result<std::uint64_t> Query::result() const {
  GLuint64 value = 0;
  glGetQueryObjectui64v(handle_.get(), GL_QUERY_RESULT, &value);
  FVV_TRY(check_gl_error("Query::result"));
  return static_cast<std::uint64_t>(value);
}

}  // namespace fvv::gl
