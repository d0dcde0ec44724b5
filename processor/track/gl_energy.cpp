#include "processor/track/gl_energy.h"

#include <algorithm>
#include <bit>

#include "core/gl/context.h"

namespace fvv::track {
namespace {

constexpr std::string_view kModelVertex = R"glsl(#version 450 core
layout(location = 0) in vec2 position;  // clip x, y (w = 1)
void main() { gl_Position = vec4(position, 0.0, 1.0); }
)glsl";

// No colour attachment: only the stencil is written.
constexpr std::string_view kEmptyFragment = R"glsl(#version 450 core
void main() {}
)glsl";

// One triangle that covers the whole viewport (scissored to a tile).
constexpr std::string_view kFullscreenVertex = R"glsl(#version 450 core
void main() {
  vec2 p = vec2(float((gl_VertexID & 1) * 4 - 1), float((gl_VertexID & 2) * 2 - 1));
  gl_Position = vec4(p, 0.0, 1.0);
}
)glsl";

// Keeps the fragments where the atlas of image silhouettes is set.
constexpr std::string_view kLoadFragment = R"glsl(#version 450 core
layout(binding = 0) uniform sampler2D images;
void main() {
  if (texelFetch(images, ivec2(gl_FragCoord.xy), 0).r == 0.0) discard;
}
)glsl";

constexpr int kMaxColumns = 4;
// Tile margin: the guard band plus rounding room, so no vertex ever leaves the viewport.
constexpr int kMargin = kGuardPx + 2;

}  // namespace

GlEnergy::GlEnergy(const body::BodyModel* model, std::vector<Camera> cameras, int level)
    : Energy(model, std::move(cameras), level),
      view_energy_(cameras_.size(), 0) {}

Result<std::unique_ptr<GlEnergy>> GlEnergy::create(const body::BodyModel* model,
                                                    std::vector<Camera> cameras, int level) {
  std::unique_ptr<GlEnergy> e(new GlEnergy(model, std::move(cameras), level));
  FVV_TRY(e->init());
  return e;
}

PixelBox GlEnergy::tile(int view) const {
  const int col = view % columns_, row = view / columns_;
  const int x0 = kMargin + col * tile_w_, y0 = kMargin + row * tile_h_;
  return {x0, y0, x0 + level_size(cameras_[static_cast<std::size_t>(view)].width(), level_),
          y0 + level_size(cameras_[static_cast<std::size_t>(view)].height(), level_)};
}

Status GlEnergy::init() {
  int max_w = 0, max_h = 0;
  for (const Camera& c : cameras_) {
    max_w = std::max(max_w, level_size(c.width(), level_));
    max_h = std::max(max_h, level_size(c.height(), level_));
  }
  tile_w_ = max_w + 2 * kMargin;
  tile_h_ = max_h + 2 * kMargin;
  columns_ = std::min(kMaxColumns, views());
  const int rows = (views() + columns_ - 1) / columns_;
  const int fb_w = columns_ * tile_w_, fb_h = rows * tile_h_;
  viewport_w_ = static_cast<int>(std::bit_ceil(static_cast<unsigned>(fb_w)));
  viewport_h_ = static_cast<int>(std::bit_ceil(static_cast<unsigned>(fb_h)));
  GLint dims[2] = {0, 0};
  glGetIntegerv(GL_MAX_VIEWPORT_DIMS, dims);
  if (viewport_w_ > dims[0] || viewport_h_ > dims[1]) {
    return make_error(ErrorCode::kInvalidArgument,
                      "GL energy: a {}x{} viewport for {} cameras exceeds the driver's {}x{}",
                      viewport_w_, viewport_h_, views(), dims[0], dims[1]);
  }
  gl::FramebufferOptions fo;
  fo.width = fb_w;
  fo.height = fb_h;
  fo.color = {};
  fo.depth = gl::DepthFormat::kDepth24Stencil8;
  FVV_ASSIGN_OR_RETURN(gl::Framebuffer fb, gl::Framebuffer::create(fo));
  fb_ = std::move(fb);
  gl::SamplerOptions nearest{GL_NEAREST, GL_NEAREST, GL_CLAMP_TO_EDGE};
  FVV_ASSIGN_OR_RETURN(images_, gl::Texture2D::create(fb_w, fb_h, GL_R8, 1, nearest));
  FVV_ASSIGN_OR_RETURN(model_program_,
                       gl::Program::create("energy model", kModelVertex, kEmptyFragment));
  FVV_ASSIGN_OR_RETURN(load_program_,
                       gl::Program::create("energy load", kFullscreenVertex, kLoadFragment));
  FVV_ASSIGN_OR_RETURN(count_program_,
                       gl::Program::create("energy count", kFullscreenVertex, kEmptyFragment));
  std::size_t max_vertices = 0;
  for (int s = 0; s < body::kNumSegments; ++s) {
    max_vertices += 3 * model_->segment_mesh(s).triangles.size();
  }
  max_vertices *= cameras_.size();
  FVV_ASSIGN_OR_RETURN(vertices_, gl::Buffer::create(max_vertices * 2 * sizeof(float)));
  FVV_ASSIGN_OR_RETURN(model_vao_, gl::VertexArray::create());
  model_vao_.attribute(0, vertices_, 2, GL_FLOAT, false, 2 * sizeof(float));
  FVV_ASSIGN_OR_RETURN(empty_vao_, gl::VertexArray::create());
  for (int v = 0; v < views(); ++v) {
    FVV_ASSIGN_OR_RETURN(gl::Query q, gl::Query::create(GL_SAMPLES_PASSED));
    queries_.push_back(std::move(q));
  }
  return gl::check_gl_error("GL energy: init");
}

Status GlEnergy::set_silhouettes(std::span<const BitMask> masks) {
  std::vector<BitMask> reduced;
  FVV_TRY(reduce_silhouettes(masks, &reduced));
  std::vector<std::uint8_t> bytes;
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glPixelStorei(GL_UNPACK_ROW_LENGTH, 0);
  for (int v = 0; v < views(); ++v) {
    const BitMask& m = reduced[static_cast<std::size_t>(v)];
    bytes.assign(static_cast<std::size_t>(m.width()) * m.height(), 0);
    for (int y = 0; y < m.height(); ++y) {
      for (int x = 0; x < m.width(); ++x) {
        if (m.get(x, y)) bytes[static_cast<std::size_t>(y) * m.width() + x] = 255;
      }
    }
    const PixelBox t = tile(v);
    glTextureSubImage2D(images_.id(), 0, t.x0, t.y0, m.width(), m.height(), GL_RED,
                        GL_UNSIGNED_BYTE, bytes.data());
  }
  // Stencil: everything 0, then bit 1 where the image silhouette is set.
  fb_->bind();
  glViewport(0, 0, fb_->width(), fb_->height());
  glDisable(GL_SCISSOR_TEST);
  glDisable(GL_DEPTH_TEST);
  glDisable(GL_CULL_FACE);
  glDisable(GL_BLEND);
  glStencilMask(0xff);
  glClearStencil(0);
  glClear(GL_STENCIL_BUFFER_BIT);
  glEnable(GL_STENCIL_TEST);
  glStencilFunc(GL_ALWAYS, 2, 0xff);
  glStencilOp(GL_KEEP, GL_KEEP, GL_REPLACE);
  glStencilMask(2);
  load_program_.use();
  images_.bind(0);
  empty_vao_.bind();
  glDrawArrays(GL_TRIANGLES, 0, 3);
  projected_.invalidate();
  return gl::check_gl_error("GL energy: loading the silhouettes");
}

std::int64_t GlEnergy::evaluate(const body::Pose& pose) {
  projected_.update(pose);
  // Front-facing triangles of every view as clip coordinates: window x = tile x0 + X / 16 + 0.5
  // is k / 16 for an integer k, and clip x = 2 k / (16 W) - 1 with W a power of two is exact in
  // float, as is the viewport's (x + 1) W / 2.
  staging_.clear();
  first_.assign(cameras_.size(), 0);
  count_.assign(cameras_.size(), 0);
  const float sx = 2.0f / static_cast<float>(kSubpixel * viewport_w_);
  const float sy = 2.0f / static_cast<float>(kSubpixel * viewport_h_);
  for (int v = 0; v < views(); ++v) {
    const PixelBox t = tile(v);
    const std::int32_t ox = kSubpixel * t.x0 + kSubpixel / 2, oy = kSubpixel * t.y0 + kSubpixel / 2;
    first_[static_cast<std::size_t>(v)] = static_cast<int>(staging_.size() / 2);
    for (int s = 0; s < body::kNumSegments; ++s) {
      const std::span<const Fixed2> p = projected_.vertices(v, s);
      for (const Triangle& tri : model_->segment_mesh(s).triangles) {
        if (!front_facing(p[tri[0]], p[tri[1]], p[tri[2]])) continue;
        for (std::uint32_t i : tri) {
          staging_.push_back(static_cast<float>(ox + p[i].x) * sx - 1.0f);
          staging_.push_back(static_cast<float>(oy + p[i].y) * sy - 1.0f);
        }
      }
    }
    count_[static_cast<std::size_t>(v)] =
        static_cast<int>(staging_.size() / 2) - first_[static_cast<std::size_t>(v)];
  }
  last_status_ = vertices_.write(0, std::span<const float>(staging_));
  if (!last_status_.ok()) return -1;
  fb_->bind();
  glViewport(0, 0, viewport_w_, viewport_h_);
  glEnable(GL_SCISSOR_TEST);
  glEnable(GL_STENCIL_TEST);
  // Bit 0 := 0 in every tile (the clear honours the stencil write mask), then the model.
  glStencilMask(1);
  glClearStencil(0);
  for (int v = 0; v < views(); ++v) {
    const PixelBox t = tile(v);
    glScissor(t.x0, t.y0, t.width(), t.height());
    glClear(GL_STENCIL_BUFFER_BIT);
  }
  glStencilFunc(GL_ALWAYS, 1, 0xff);
  glStencilOp(GL_KEEP, GL_KEEP, GL_REPLACE);
  model_program_.use();
  model_vao_.bind();
  for (int v = 0; v < views(); ++v) {
    if (count_[static_cast<std::size_t>(v)] == 0) continue;
    const PixelBox t = tile(v);
    glScissor(t.x0, t.y0, t.width(), t.height());
    glDrawArrays(GL_TRIANGLES, first_[static_cast<std::size_t>(v)],
                 count_[static_cast<std::size_t>(v)]);
  }
  // Count stencil == 1 (model only) and stencil == 2 (image only) per tile.
  glStencilMask(0);
  glStencilOp(GL_KEEP, GL_KEEP, GL_KEEP);
  count_program_.use();
  empty_vao_.bind();
  for (int v = 0; v < views(); ++v) {
    const PixelBox t = tile(v);
    glScissor(t.x0, t.y0, t.width(), t.height());
    queries_[static_cast<std::size_t>(v)].begin();
    glStencilFunc(GL_EQUAL, 1, 3);
    glDrawArrays(GL_TRIANGLES, 0, 3);
    glStencilFunc(GL_EQUAL, 2, 3);
    glDrawArrays(GL_TRIANGLES, 0, 3);
    queries_[static_cast<std::size_t>(v)].end();
  }
  std::int64_t sum = 0;
  for (int v = 0; v < views(); ++v) {
    auto n = queries_[static_cast<std::size_t>(v)].result();
    if (!n.ok()) {
      last_status_ = n.error();
      return -1;
    }
    view_energy_[static_cast<std::size_t>(v)] = static_cast<std::int64_t>(*n);
    sum += static_cast<std::int64_t>(*n);
  }
  last_status_ = gl::check_gl_error("GL energy: evaluate");
  return last_status_.ok() ? sum : -1;
}

Status GlEnergy::model_silhouettes(std::vector<BitMask>* out) {
  out->resize(cameras_.size());
  std::vector<std::byte> bytes;
  for (int v = 0; v < views(); ++v) {
    const PixelBox t = tile(v);
    bytes.resize(static_cast<std::size_t>(t.width()) * t.height());
    FVV_TRY(fb_->read_pixels(-1, t, GL_STENCIL_INDEX, GL_UNSIGNED_BYTE, bytes));
    gl::mask_from_bytes(reinterpret_cast<const std::uint8_t*>(bytes.data()), t.width(),
                        t.height(), static_cast<std::size_t>(t.width()),
                        &(*out)[static_cast<std::size_t>(v)], 1);
  }
  return {};
}

}  // namespace fvv::track
