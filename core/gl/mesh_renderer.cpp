#include "core/gl/mesh_renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>

#include "core/gl/context.h"

namespace fvv::gl {
namespace {


constexpr std::string_view kSilhouetteVertex = R"glsl(
layout(location = 0) in vec3 position;
void main() { gl_Position = fvv_clip_from_world(fvv_camera, position); }
)glsl";

constexpr std::string_view kSilhouetteFragment = R"glsl(#version 450 core
layout(location = 0) out float mask;
void main() { mask = 1.0; }
)glsl";

constexpr std::string_view kDepthVertex = R"glsl(
layout(location = 0) in vec3 position;
out float z_cam;
void main() {
  vec3 x_cam = fvv_camera_from_world(fvv_camera, position);
  z_cam = x_cam.z;
  gl_Position = fvv_clip_from_camera(fvv_camera, x_cam);
}
)glsl";

// z_cam is affine in the world position, so perspective-correct interpolation gives the exact
// depth of the triangle's plane at the pixel centre.
constexpr std::string_view kDepthFragment = R"glsl(#version 450 core
in float z_cam;
layout(location = 0) out float depth;
void main() { depth = z_cam; }
)glsl";

constexpr std::string_view kColorVertex = R"glsl(
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec4 color;
layout(location = 3) in vec2 uv;
out vec3 v_world;
out vec3 v_normal;
out vec4 v_color;
out vec2 v_uv;
void main() {
  v_world = position;
  v_normal = normal;
  v_color = color;
  v_uv = uv;
  gl_Position = fvv_clip_from_world(fvv_camera, position);
}
)glsl";

constexpr std::string_view kColorFragment = R"glsl(#version 450 core
in vec3 v_world;
in vec3 v_normal;
in vec4 v_color;
in vec2 v_uv;
uniform int u_mode;         // 0 unlit, 1 Lambert
uniform vec3 u_light;       // unit, towards the light, world
uniform float u_ambient;
uniform float u_diffuse;
uniform int u_faceted;
uniform vec3 u_base_color;
uniform int u_use_colors;
uniform int u_use_texture;
layout(binding = 0) uniform sampler2D u_texture;
layout(location = 0) out vec4 out_color;
void main() {
  vec3 albedo = u_use_texture != 0 ? texture(u_texture, v_uv).rgb
                                   : (u_use_colors != 0 ? v_color.rgb : u_base_color);
  if (u_mode == 0) {
    out_color = vec4(albedo, 1.0);
    return;
  }
  // Window x and y run along the camera's x (right) and y (down), so on a face turned to the
  // camera cross(dFdx, dFdy) points away from it: the outward normal is the reverse.
  vec3 n = u_faceted != 0 ? normalize(cross(dFdy(v_world), dFdx(v_world))) : normalize(v_normal);
  float lambert = max(dot(n, u_light), 0.0);
  out_color = vec4(albedo * (u_ambient + u_diffuse * lambert), 1.0);
}
)glsl";

Status check_unit_color(const Eigen::Vector3f& c, const char* what) {
  for (int i = 0; i < 3; ++i) {
    if (!(c[i] >= 0.0f && c[i] <= 1.0f)) {
      return make_error(ErrorCode::kInvalidArgument,
                        "ShadingOptions: {} ({}, {}, {}) outside [0, 1]", what, c[0], c[1], c[2]);
    }
  }
  return {};
}

// Raster state shared by all renders: front faces are clockwise in fvv::gl's window
// convention (camera_projection.h), back faces culled, no blending.
void common_state() {
  glFrontFace(GL_CW);
  glEnable(GL_CULL_FACE);
  glCullFace(GL_BACK);
  glDisable(GL_BLEND);
  glDisable(GL_STENCIL_TEST);
  glDisable(GL_SCISSOR_TEST);
  glColorMask(GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
  glDepthMask(GL_TRUE);
}

}  // namespace

// --- normals, GpuMesh -----------------------------------------------------------------------

void compute_vertex_normals(std::span<const Eigen::Vector3f> positions,
                            std::span<const std::array<std::uint32_t, 3>> triangles,
                            std::vector<Eigen::Vector3f>* normals) {
  normals->assign(positions.size(), Eigen::Vector3f::Zero());
  for (const auto& t : triangles) {
    FVV_CHECK(t[0] < positions.size() && t[1] < positions.size() && t[2] < positions.size());
    const Eigen::Vector3f& a = positions[t[0]];
    // The cross product's length is twice the area: area weighting for free.
    const Eigen::Vector3f n = (positions[t[1]] - a).cross(positions[t[2]] - a);
    for (int k = 0; k < 3; ++k) (*normals)[t[k]] += n;
  }
  for (auto& n : *normals) {
    const float len = n.norm();
    n = len > 0.0f ? Eigen::Vector3f(n / len) : Eigen::Vector3f::UnitZ();
  }
}

Result<GpuMesh> GpuMesh::create(const MeshData& data) {
  const std::size_t n = data.positions.size();
  if (n == 0 || data.triangles.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "GpuMesh::create: {} vertices, {} triangles", n,
                      data.triangles.size());
  }
  if (n > static_cast<std::size_t>(std::numeric_limits<int>::max())) {
    return make_error(ErrorCode::kInvalidArgument, "GpuMesh::create: {} vertices is too many", n);
  }
  auto check_length = [&](std::size_t size, const char* what) -> Status {
    if (size != 0 && size != n) {
      return make_error(ErrorCode::kInvalidArgument,
                        "GpuMesh::create: {} {} for {} vertices (need none or one each)", size,
                        what, n);
    }
    return {};
  };
  FVV_TRY(check_length(data.normals.size(), "normals"));
  FVV_TRY(check_length(data.colors.size(), "colours"));
  FVV_TRY(check_length(data.uvs.size(), "uvs"));
  for (std::size_t i = 0; i < data.triangles.size(); ++i) {
    for (std::uint32_t index : data.triangles[i]) {
      if (index >= n) {
        return make_error(ErrorCode::kInvalidArgument,
                          "GpuMesh::create: triangle {} uses vertex {}, the mesh has {}", i, index,
                          n);
      }
    }
  }
  static_assert(sizeof(Eigen::Vector3f) == 12 && sizeof(Eigen::Vector2f) == 8);
  GpuMesh mesh;
  mesh.vertex_count_ = static_cast<int>(n);
  mesh.triangles_.assign(data.triangles.begin(), data.triangles.end());
  FVV_ASSIGN_OR_RETURN(mesh.vao_, VertexArray::create());
  FVV_ASSIGN_OR_RETURN(mesh.positions_, Buffer::create(data.positions));
  mesh.vao_.attribute(kPositionLocation, mesh.positions_, 3, GL_FLOAT, false, 12);
  if (!data.normals.empty()) {
    FVV_ASSIGN_OR_RETURN(mesh.normals_, Buffer::create(data.normals));
    mesh.vao_.attribute(kNormalLocation, mesh.normals_, 3, GL_FLOAT, false, 12);
  }
  if (!data.colors.empty()) {
    FVV_ASSIGN_OR_RETURN(mesh.colors_, Buffer::create(data.colors));
    mesh.vao_.attribute(kColorLocation, mesh.colors_, 4, GL_UNSIGNED_BYTE, true, 4);
  }
  if (!data.uvs.empty()) {
    FVV_ASSIGN_OR_RETURN(mesh.uvs_, Buffer::create(data.uvs));
    mesh.vao_.attribute(kUvLocation, mesh.uvs_, 2, GL_FLOAT, false, 8);
  }
  FVV_ASSIGN_OR_RETURN(mesh.indices_, Buffer::create(data.triangles, 0));
  mesh.vao_.element_buffer(mesh.indices_);
  FVV_TRY(check_gl_error("GpuMesh::create"));
  return mesh;
}

Result<GpuMesh> GpuMesh::from_body_mesh(const body::Mesh& mesh, bool with_normals) {
  std::vector<Eigen::Vector3f> normals;
  if (with_normals) compute_vertex_normals(mesh.vertices, mesh.triangles, &normals);
  MeshData data;
  data.positions = mesh.vertices;
  data.triangles = mesh.triangles;
  data.normals = normals;
  return create(data);
}

Status GpuMesh::update_positions(std::span<const Eigen::Vector3f> positions, NormalUpdate normals) {
  if (positions.size() != static_cast<std::size_t>(vertex_count_)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "GpuMesh::update_positions: {} positions for {} vertices", positions.size(),
                      vertex_count_);
  }
  if (normals == NormalUpdate::kRecompute && !has_normals()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "GpuMesh::update_positions: kRecompute on a mesh made without normals");
  }
  FVV_TRY(positions_.write(0, positions));
  if (normals == NormalUpdate::kRecompute) {
    compute_vertex_normals(positions, triangles_, &normal_scratch_);
    FVV_TRY(normals_.write(0, std::span<const Eigen::Vector3f>(normal_scratch_)));
  }
  return {};
}

Status GpuMesh::update_normals(std::span<const Eigen::Vector3f> normals) {
  if (!has_normals() || normals.size() != static_cast<std::size_t>(vertex_count_)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "GpuMesh::update_normals: {} normals for {} vertices{}", normals.size(),
                      vertex_count_, has_normals() ? "" : " (the mesh was made without normals)");
  }
  return normals_.write(0, normals);
}

void GpuMesh::draw(int first_triangle, int count) const {
  FVV_CHECK(first_triangle >= 0 && count >= 0 && first_triangle + count <= triangle_count());
  vao_.bind();
  // Attributes the mesh lacks read these constants.
  if (!has_normals()) glVertexAttrib3f(kNormalLocation, 0.0f, 0.0f, 1.0f);
  if (!has_colors()) glVertexAttrib4f(kColorLocation, 1.0f, 1.0f, 1.0f, 1.0f);
  if (!has_uvs()) glVertexAttrib2f(kUvLocation, 0.0f, 0.0f);
  glDrawElements(GL_TRIANGLES, 3 * count, GL_UNSIGNED_INT,
                 reinterpret_cast<const void*>(static_cast<std::uintptr_t>(first_triangle) * 12u));
}

// --- ShadingOptions -------------------------------------------------------------------------

Status ShadingOptions::check() const {
  const float len = light_direction_world.norm();
  if (!std::isfinite(len) || std::abs(len - 1.0f) > 1e-3f) {
    return make_error(ErrorCode::kInvalidArgument,
                      "ShadingOptions: light_direction_world has length {}, need a unit vector",
                      len);
  }
  if (!(ambient >= 0.0f && std::isfinite(ambient)) ||
      !(diffuse >= 0.0f && std::isfinite(diffuse))) {
    return make_error(ErrorCode::kInvalidArgument,
                      "ShadingOptions: ambient {} and diffuse {} must be finite and >= 0", ambient,
                      diffuse);
  }
  FVV_TRY(check_unit_color(base_color, "base_color"));
  FVV_TRY(check_unit_color(background.head<3>(), "background"));
  return {};
}

// --- MeshRenderer ---------------------------------------------------------------------------

Result<MeshRenderer> MeshRenderer::create() {
  MeshRenderer r;
  FVV_ASSIGN_OR_RETURN(
      r.silhouette_program_,
      Program::create("silhouette", vertex_source_with_camera(kSilhouetteVertex), kSilhouetteFragment));
  FVV_ASSIGN_OR_RETURN(r.depth_program_,
                       Program::create("depth", vertex_source_with_camera(kDepthVertex), kDepthFragment));
  FVV_ASSIGN_OR_RETURN(r.color_program_,
                       Program::create("color", vertex_source_with_camera(kColorVertex), kColorFragment));
  const Program& p = r.color_program_;
  FVV_ASSIGN_OR_RETURN(r.color_uniforms_.mode, p.require_uniform("u_mode"));
  FVV_ASSIGN_OR_RETURN(r.color_uniforms_.light, p.require_uniform("u_light"));
  FVV_ASSIGN_OR_RETURN(r.color_uniforms_.ambient, p.require_uniform("u_ambient"));
  FVV_ASSIGN_OR_RETURN(r.color_uniforms_.diffuse, p.require_uniform("u_diffuse"));
  FVV_ASSIGN_OR_RETURN(r.color_uniforms_.faceted, p.require_uniform("u_faceted"));
  FVV_ASSIGN_OR_RETURN(r.color_uniforms_.base_color, p.require_uniform("u_base_color"));
  FVV_ASSIGN_OR_RETURN(r.color_uniforms_.use_colors, p.require_uniform("u_use_colors"));
  FVV_ASSIGN_OR_RETURN(r.color_uniforms_.use_texture, p.require_uniform("u_use_texture"));
  return r;
}

Status MeshRenderer::begin_view(const CameraSet& cameras, int view, std::optional<Framebuffer>* fb,
                                const FramebufferOptions& options) {
  if (view < 0 || view >= cameras.size()) {
    return make_error(ErrorCode::kOutOfRange, "MeshRenderer: view {} not in 0..{}", view,
                      cameras.size() - 1);
  }
  if (!*fb || (*fb)->width() != options.width || (*fb)->height() != options.height) {
    fb->reset();
    FVV_ASSIGN_OR_RETURN(Framebuffer made, Framebuffer::create(options));
    fb->emplace(std::move(made));
  }
  (*fb)->bind();
  cameras.bind(view, CameraSet::kBinding);
  common_state();
  return {};
}

Status MeshRenderer::silhouettes(const GpuMesh& mesh, const CameraSet& cameras,
                                 std::span<const int> views, std::optional<Framebuffer>* fb,
                                 std::span<BitMask> out) {
  FVV_CHECK(views.size() == out.size());
  int cell_width = 0, cell_height = 0;
  for (int v : views) {
    if (v < 0 || v >= cameras.size()) {
      return make_error(ErrorCode::kOutOfRange, "MeshRenderer: view {} not in 0..{}", v,
                        cameras.size() - 1);
    }
    cell_width = std::max(cell_width, cameras.camera(v).width());
    cell_height = std::max(cell_height, cameras.camera(v).height());
  }
  // Tiles side by side up to 4096 pixels a row, then further rows.
  const int count = static_cast<int>(views.size());
  const int columns = std::clamp(4096 / cell_width, 1, count);
  const int rows = (count + columns - 1) / columns;
  GLint max_width = 0, max_height = 0;
  glGetIntegerv(GL_MAX_FRAMEBUFFER_WIDTH, &max_width);
  glGetIntegerv(GL_MAX_FRAMEBUFFER_HEIGHT, &max_height);
  const int atlas_width = columns * cell_width, atlas_height = rows * cell_height;
  if (atlas_width > max_width || atlas_height > max_height) {
    return make_error(ErrorCode::kInvalidArgument,
                      "MeshRenderer: {} silhouettes of {}x{} need a {}x{} atlas, the driver "
                      "allows {}x{}; render fewer views per call",
                      count, cell_width, cell_height, atlas_width, atlas_height, max_width,
                      max_height);
  }
  FramebufferOptions options;
  options.width = atlas_width;
  options.height = atlas_height;
  options.color = {ColorFormat::kR8};
  options.depth = DepthFormat::kNone;
  FVV_TRY(begin_view(cameras, views[0], fb, options));
  (*fb)->clear_color(0, Eigen::Vector4f::Zero());
  glDisable(GL_DEPTH_TEST);
  glEnable(GL_SCISSOR_TEST);
  silhouette_program_.use();
  for (int k = 0; k < count; ++k) {
    const Camera& camera = cameras.camera(views[k]);
    const int x0 = (k % columns) * cell_width, y0 = (k / columns) * cell_height;
    // The scissor keeps every triangle in its tile whatever the driver's guard band does.
    glViewport(x0, y0, camera.width(), camera.height());
    glScissor(x0, y0, camera.width(), camera.height());
    cameras.bind(views[k], CameraSet::kBinding);
    mesh.draw();
  }
  glDisable(GL_SCISSOR_TEST);
  scratch_.resize(static_cast<std::size_t>(atlas_width) * static_cast<std::size_t>(atlas_height));
  FVV_TRY((*fb)->read_pixels(0, {0, 0, atlas_width, atlas_height}, GL_RED, GL_UNSIGNED_BYTE,
                             std::as_writable_bytes(std::span(scratch_))));
  for (int k = 0; k < count; ++k) {
    const Camera& camera = cameras.camera(views[k]);
    const std::size_t x0 = static_cast<std::size_t>((k % columns) * cell_width);
    const std::size_t y0 = static_cast<std::size_t>((k / columns) * cell_height);
    mask_from_bytes(scratch_.data() + y0 * static_cast<std::size_t>(atlas_width) + x0,
                    camera.width(), camera.height(), static_cast<std::size_t>(atlas_width),
                    &out[static_cast<std::size_t>(k)]);
  }
  return {};
}

Status MeshRenderer::render_silhouettes(const GpuMesh& mesh, const CameraSet& cameras,
                                        std::vector<BitMask>* out) {
  std::vector<int> views(static_cast<std::size_t>(cameras.size()));
  std::iota(views.begin(), views.end(), 0);
  out->resize(views.size());
  return silhouettes(mesh, cameras, views, &silhouette_fb_, *out);
}

Status MeshRenderer::render_silhouette(const GpuMesh& mesh, const CameraSet& cameras, int view,
                                       BitMask* out) {
  const int views[] = {view};
  return silhouettes(mesh, cameras, views, &single_silhouette_fb_, std::span<BitMask>(out, 1));
}

Result<cv::Mat> MeshRenderer::render_depth(const GpuMesh& mesh, const CameraSet& cameras,
                                           int view) {
  if (view < 0 || view >= cameras.size()) {
    return make_error(ErrorCode::kOutOfRange, "MeshRenderer: view {} not in 0..{}", view,
                      cameras.size() - 1);
  }
  FramebufferOptions options;
  options.width = cameras.camera(view).width();
  options.height = cameras.camera(view).height();
  options.color = {ColorFormat::kR32f};
  options.depth = DepthFormat::kDepth32f;
  FVV_TRY(begin_view(cameras, view, &depth_fb_, options));
  depth_fb_->clear_color(0, Eigen::Vector4f::Zero());
  depth_fb_->clear_depth_stencil(1.0f);
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LESS);
  depth_program_.use();
  mesh.draw();
  return depth_fb_->read_mat(0);
}

Result<Image> MeshRenderer::render_color(const GpuMesh& mesh, const CameraSet& cameras, int view,
                                         const ShadingOptions& shading, const Texture2D* texture) {
  FVV_TRY(shading.check());
  if (texture != nullptr && !mesh.has_uvs()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "MeshRenderer::render_color: a texture needs a mesh with UVs");
  }
  if (view < 0 || view >= cameras.size()) {
    return make_error(ErrorCode::kOutOfRange, "MeshRenderer: view {} not in 0..{}", view,
                      cameras.size() - 1);
  }
  FramebufferOptions options;
  options.width = cameras.camera(view).width();
  options.height = cameras.camera(view).height();
  options.color = {ColorFormat::kRgba8};
  options.depth = DepthFormat::kDepth24Stencil8;
  FVV_TRY(begin_view(cameras, view, &color_fb_, options));
  color_fb_->clear_color(0, shading.background);
  color_fb_->clear_depth_stencil(1.0f, 0);
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LESS);
  const Program& p = color_program_;
  const ColorUniforms& u = color_uniforms_;
  p.set(u.mode, shading.mode == ShadingOptions::Mode::kLambert ? 1 : 0);
  p.set(u.light, shading.light_direction_world);
  p.set(u.ambient, shading.ambient);
  p.set(u.diffuse, shading.diffuse);
  p.set(u.faceted, shading.faceted || !mesh.has_normals() ? 1 : 0);
  p.set(u.base_color, shading.base_color);
  p.set(u.use_colors, shading.use_vertex_colors && mesh.has_colors() ? 1 : 0);
  p.set(u.use_texture, texture != nullptr ? 1 : 0);
  if (texture != nullptr) texture->bind(0);
  p.use();
  mesh.draw();
  return color_fb_->read_rgb8(0);
}

}  // namespace fvv::gl
