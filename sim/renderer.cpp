#include "sim/renderer.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "core/gl/camera_projection.h"
#include "core/gl/context.h"
#include "core/gl/framebuffer.h"
#include "core/gl/mesh_renderer.h"
#include "core/gl/objects.h"
#include "core/gl/program.h"
#include "core/image.h"
#include "sim/textures.h"

namespace fvv::sim {
namespace {

// Texture array layers: 0..15 the actor's segments, then the studio and the targets.
constexpr int kFloorLayer = 16, kWallLayer = 17, kBoardLayer = 18, kWhiteLayer = 19,
              kBoardBackLayer = 20, kLayers = 21;
constexpr int kTexW = 1024, kTexH = 512;
constexpr int kShadowSize = 1024;
constexpr double kShadowHalfExtent = 2.5;  // metres around the origin covered by the shadow map

// Interleaved vertex of the scene: world position, normal, "local" (material coordinates), and
// the texture layer as a float.
struct Vertex {
  float p[3];
  float n[3];
  float l[3];
  float layer;
};

constexpr std::string_view kSceneVertex = R"glsl(
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec3 local;
layout(location = 3) in float layer;
out vec3 v_world;
out vec3 v_normal;
out vec3 v_local;
flat out int v_layer;
void main() {
  v_world = position;
  v_normal = normal;
  v_local = local;
  v_layer = int(layer + 0.5);
  gl_Position = fvv_clip_from_world(fvv_camera, position);
}
)glsl";

// Material coordinates by layer: actor segments map their segment-local position to cylindrical
// (u, v) with the segment's axes; studio surfaces and targets carry (u, v) in local.xy directly.
constexpr std::string_view kSceneFragment = R"glsl(#version 450 core
in vec3 v_world;
in vec3 v_normal;
in vec3 v_local;
flat in int v_layer;
layout(location = 0) out vec4 colour;
layout(binding = 0) uniform sampler2DArray u_textures;
layout(binding = 1) uniform sampler2D u_shadow;
uniform vec3 u_axis0[16];
uniform vec3 u_axis1[16];
uniform vec3 u_bone[16];
uniform float u_length[16];
uniform vec3 u_light;          // towards the key light
uniform mat4 u_light_from_world;
uniform float u_shadow_texel;
const float PI = 3.14159265358979;

uniform vec4 u_caster_box;      // light-space xy bounds of everything that casts a shadow
// The studio pass over a cached shadow-free studio image: only the pixels that a caster can
// shadow are shaded again, every other fragment keeps the cached colour.
uniform int u_shadow_only;

bool outside_casters(vec3 world) {
  vec4 q = u_light_from_world * vec4(world, 1.0);
  return any(lessThan(q.xy, u_caster_box.xy)) || any(greaterThan(q.xy, u_caster_box.zw));
}

float shadow_factor(vec3 world, vec3 n) {
  // A receiver outside the casters' footprint (seen along the light) cannot be in shadow:
  // most of the floor and all of the walls skip the filter taps.
  if (outside_casters(world)) return 1.0;
  vec4 q = u_light_from_world * vec4(world, 1.0);
  vec2 uv = q.xy * 0.5 + 0.5;
  if (any(lessThan(uv, vec2(0.0))) || any(greaterThan(uv, vec2(1.0)))) return 1.0;
  float d = q.z;
  float bias = 0.004 + 0.01 * (1.0 - max(dot(n, u_light), 0.0));
  // Soft shadow: percentage-closer filtering over a disc of about 3 cm.
  float lit = 0.0;
  for (int y = 0; y < 4; ++y) {
    for (int x = 0; x < 4; ++x) {
      vec2 o = (vec2(x, y) - 1.5) * u_shadow_texel * 2.5;
      float occluder = texture(u_shadow, uv + o).r;
      lit += (d - bias <= occluder) ? 1.0 : 0.0;
    }
  }
  return lit / 16.0;
}

void main() {
  if (u_shadow_only != 0 && outside_casters(v_world)) discard;
  vec3 uvw;
  if (v_layer < 16) {
    vec3 p = v_local;
    float a = atan(dot(p, u_axis1[v_layer]), dot(p, u_axis0[v_layer]));
    float u = fract(a / (2.0 * PI));
    float v = clamp(dot(p, u_bone[v_layer]) / u_length[v_layer], 0.0, 1.0);
    // Seamless across u = 0: choose the lod from the unwrapped derivatives.
    vec2 uv = vec2(u, 1.0 - v);
    vec2 dx = dFdx(uv), dy = dFdy(uv);
    if (dx.x > 0.5) dx.x -= 1.0; if (dx.x < -0.5) dx.x += 1.0;
    if (dy.x > 0.5) dy.x -= 1.0; if (dy.x < -0.5) dy.x += 1.0;
    vec3 albedo = textureGrad(u_textures, vec3(uv, v_layer), dx, dy).rgb;
    uvw = albedo;
  } else {
    uvw = texture(u_textures, vec3(v_local.xy, v_layer)).rgb;
  }
  vec3 n = normalize(v_normal);
  if (!gl_FrontFacing) n = -n;
  // Surfaces turned away from the key light get none of it and need no shadow lookup.
  float ndl = dot(n, u_light);
  float key = ndl > 0.0 ? ndl * shadow_factor(v_world, n) : 0.0;
  // Sky from above, bounce from the floor, a weak fill from everywhere.
  float sky = 0.5 + 0.5 * n.z;
  vec3 light = vec3(1.0, 0.98, 0.95) * (0.62 * key) + vec3(0.92, 0.95, 1.0) * (0.22 * sky) +
               vec3(0.10);
  colour = vec4(uvw * light, 1.0);
}
)glsl";

constexpr std::string_view kShadowVertex = R"glsl(#version 450 core
layout(location = 0) in vec3 position;
uniform mat4 u_light_from_world;
out float v_depth;
void main() {
  vec4 q = u_light_from_world * vec4(position, 1.0);
  v_depth = q.z;
  gl_Position = vec4(q.xy, q.z * 0.5, 1.0);
}
)glsl";

constexpr std::string_view kShadowFragment = R"glsl(#version 450 core
in float v_depth;
layout(location = 0) out float depth;
void main() { depth = v_depth; }
)glsl";


Vertex vert(const Eigen::Vector3f& p, const Eigen::Vector3f& n, const Eigen::Vector3f& l, int layer) {
  return {{p.x(), p.y(), p.z()}, {n.x(), n.y(), n.z()}, {l.x(), l.y(), l.z()}, float(layer)};
}

// A grid of quads from corner o along a and b, (nu x nv) cells, texture coordinates (0..su, 0..sv).
void add_grid(std::vector<Vertex>* v, std::vector<uint32_t>* idx, const Eigen::Vector3f& o,
              const Eigen::Vector3f& a, const Eigen::Vector3f& b, int nu, int nv, float su,
              float sv, int layer) {
  const Eigen::Vector3f n = a.cross(b).normalized();
  const auto base = static_cast<uint32_t>(v->size());
  for (int j = 0; j <= nv; ++j) {
    for (int i = 0; i <= nu; ++i) {
      const float s = float(i) / nu, t = float(j) / nv;
      v->push_back(vert(o + s * a + t * b, n, Eigen::Vector3f(s * su, t * sv, 0), layer));
    }
  }
  for (int j = 0; j < nv; ++j) {
    for (int i = 0; i < nu; ++i) {
      const uint32_t k = base + j * (nu + 1) + i;
      idx->insert(idx->end(), {k, k + 1, k + nu + 1, k + 1, k + nu + 2, k + nu + 1});
    }
  }
}

// The scene shaders' attribute locations 0-3 fed from an interleaved Vertex buffer.
void set_vertex_layout(gl::VertexArray& vao, const gl::Buffer& vbo) {
  vao.attribute(0, vbo, 3, GL_FLOAT, false, sizeof(Vertex), offsetof(Vertex, p));
  vao.attribute(1, vbo, 3, GL_FLOAT, false, sizeof(Vertex), offsetof(Vertex, n));
  vao.attribute(2, vbo, 3, GL_FLOAT, false, sizeof(Vertex), offsetof(Vertex, l));
  vao.attribute(3, vbo, 1, GL_FLOAT, false, sizeof(Vertex), offsetof(Vertex, layer));
}

cv::Mat to_layer(const cv::Mat& rgb) {
  cv::Mat out;
  cv::resize(rgb, out, {kTexW, kTexH}, 0, 0, cv::INTER_AREA);
  return out;
}

}  // namespace

struct StudioRenderer::Impl {
  std::unique_ptr<gl::Context> context;
  std::vector<Camera> cameras;  // native resolution
  std::optional<gl::CameraSet> native_set, super_set;
  int supersample = 2, msaa = 1;
  bool reuse_studio = true;
  gl::Program scene, shadow;
  gl::Texture2DArray textures;
  // Studio, board and white column in one static buffer; the board's vertices are rewritten.
  gl::Buffer studio_vbo, studio_ibo;
  gl::VertexArray studio_vao;
  std::vector<Vertex> studio_vertices;
  uint32_t studio_count = 0, board_first = 0, board_count = 0, white_first = 0, white_count = 0;
  uint32_t board_vertex_first = 0;
  std::vector<Vertex> board_template;  // board vertices in the board frame
  std::vector<Vertex> studio_vertices_board;  // the board's current world vertices
  // The actor.
  std::vector<Vertex> actor_vertices;
  std::vector<std::array<uint32_t, 3>> actor_triangles;
  std::vector<Eigen::Vector3f> actor_world, actor_normals;
  gl::Buffer actor_vbo, actor_ibo;
  gl::VertexArray actor_vao;
  std::optional<gl::GpuMesh> actor_gpu;
  std::optional<gl::MeshRenderer> mesh_renderer;
  std::optional<gl::Framebuffer> shadow_fb, main_fb, resolve_fb;  // resolve_fb: msaa > 1
  cv::Mat readback;  // CV_8UC4, the framebuffer's size
  bool actor_closed = false;
  bool actor_shown = false, board_shown = false, white_shown = false, shadow_dirty = true;
  Eigen::Vector3f light = Eigen::Vector3f(0.12f, -0.18f, 0.98f).normalized();
  Eigen::Matrix4f light_from_world;
  GLint u_light_from_world_scene = -1, u_light_from_world_shadow = -1;
  GLint u_caster_box = -1, u_shadow_only = -1;
  // The studio triangles' light-space xy bounds, and the ones that meet the casters' footprint
  // (the only studio triangles the shadow pass draws).
  std::vector<Eigen::Vector4f> studio_triangle_box;
  std::vector<uint32_t> studio_indices, patch_indices;
  gl::Buffer patch_ibo;
  gl::VertexArray patch_vao;
  Eigen::Vector4f current_caster_box = Eigen::Vector4f::Zero();


  // The actor, the board and the white column (what moves and casts shadows). The actor first:
  // it is in front of almost everything, so what is behind it fails the early depth test.
  void draw_casters(bool cull_actor) {
    if (actor_shown && !actor_triangles.empty()) {
      actor_vao.bind();
      if (cull_actor) {
        glEnable(GL_CULL_FACE);
        glCullFace(GL_BACK);
      }
      glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(actor_triangles.size() * 3),
                     GL_UNSIGNED_INT, nullptr);
      glDisable(GL_CULL_FACE);
    }
    studio_vao.bind();
    if (board_shown) {
      glDrawElements(GL_TRIANGLES, board_count, GL_UNSIGNED_INT,
                     reinterpret_cast<void*>(uintptr_t{board_first} * 4));
    }
    if (white_shown) {
      glDrawElements(GL_TRIANGLES, white_count, GL_UNSIGNED_INT,
                     reinterpret_cast<void*>(uintptr_t{white_first} * 4));
    }
  }
  // The floor, walls and ceiling (static; they cast no shadow: the ceiling would cover all).
  void draw_studio() {
    studio_vao.bind();
    glDrawElements(GL_TRIANGLES, studio_count, GL_UNSIGNED_INT, nullptr);
  }
  // The studio triangles in the casters' light-space footprint (render_shadow_map picks them).
  void draw_shadow_receivers() {
    if (patch_indices.empty()) return;
    patch_vao.bind();
    glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(patch_indices.size()), GL_UNSIGNED_INT,
                   nullptr);
  }

  // The light-space xy bounds of the casters (actor, board, white column), widened by the
  // filter radius, for the shader's early out.
  Eigen::Vector4f caster_box() const {
    Eigen::Vector2f lo(1e9f, 1e9f), hi(-1e9f, -1e9f);
    auto add = [&](const Eigen::Vector3f& p) {
      const Eigen::Vector4f q = light_from_world * Eigen::Vector4f(p.x(), p.y(), p.z(), 1.0f);
      lo = lo.cwiseMin(q.head<2>());
      hi = hi.cwiseMax(q.head<2>());
    };
    if (actor_shown) {
      for (const auto& p : actor_world) add(p);
    }
    if (board_shown) {
      for (const Vertex& v : studio_vertices_board) add({v.p[0], v.p[1], v.p[2]});
    }
    if (white_shown) {
      add({-0.2f, -0.2f, 0.0f});
      add({0.2f, 0.2f, 1.6f});
      add({-0.2f, 0.2f, 1.6f});
      add({0.2f, -0.2f, 0.0f});
    }
    const float margin = 8.0f * 2.0f / kShadowSize;  // the 4x4 taps at 2.5 texels, and then some
    return {lo.x() - margin, lo.y() - margin, hi.x() + margin, hi.y() + margin};
  }

  Status render_shadow_map() {
    if (!shadow_dirty) return {};
    current_caster_box = caster_box();
    const Eigen::Vector4f& b = current_caster_box;
    patch_indices.clear();
    for (size_t t = 0; t < studio_triangle_box.size(); ++t) {
      const Eigen::Vector4f& tb = studio_triangle_box[t];
      if (tb.x() <= b.z() && tb.z() >= b.x() && tb.y() <= b.w() && tb.w() >= b.y()) {
        patch_indices.insert(patch_indices.end(), studio_indices.begin() + 3 * t,
                             studio_indices.begin() + 3 * t + 3);
      }
    }
    FVV_TRY(patch_ibo.write(0, std::span<const uint32_t>(patch_indices)));
    shadow_fb->bind();
    const float far_depth = 1e9f;
    glClearNamedFramebufferfv(shadow_fb->id(), GL_COLOR, 0, &far_depth);
    glClear(GL_DEPTH_BUFFER_BIT);
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDisable(GL_CULL_FACE);
    shadow.use();
    draw_casters(/*cull_actor=*/false);
    shadow_dirty = false;
    return {};
  }

  // main_fb (and resolve_fb) at least width x height.
  Status ensure_target(int width, int height) {
    if (main_fb && main_fb->width() >= width && main_fb->height() >= height) return {};
    gl::FramebufferOptions o;
    o.width = std::max(width, main_fb ? main_fb->width() : 0);
    o.height = std::max(height, main_fb ? main_fb->height() : 0);
    o.depth = gl::DepthFormat::kDepth32f;
    o.samples = msaa;
    FVV_ASSIGN_OR_RETURN(gl::Framebuffer fb, gl::Framebuffer::create(o));
    main_fb.emplace(std::move(fb));
    if (msaa > 1) {
      o.samples = 1;
      o.depth = gl::DepthFormat::kNone;
      FVV_ASSIGN_OR_RETURN(gl::Framebuffer rfb, gl::Framebuffer::create(o));
      resolve_fb.emplace(std::move(rfb));
    }
    return {};
  }

  // The studio with nothing in it, in the same tiles as render_tiles() will draw (the same
  // viewports, so the studio's depth values there are bit-identical), rendered once per layout:
  // no caster, so no fragment looks up the shadow map.
  struct StudioAtlas {
    std::vector<int> views;
    int columns = 0, cell_w = 0, cell_h = 0;
    gl::Framebuffer fb;
  };
  std::vector<StudioAtlas> studio_atlases;

  void tile_origin(size_t k, int columns, int cell_w, int cell_h, int* x0, int* y0) const {
    *x0 = static_cast<int>(k % columns) * cell_w;
    *y0 = static_cast<int>(k / columns) * cell_h;
  }

  Result<const gl::Framebuffer*> studio_atlas(std::span<const int> views, int columns,
                                              int cell_w, int cell_h, int width, int height) {
    for (const StudioAtlas& a : studio_atlases) {
      if (std::equal(a.views.begin(), a.views.end(), views.begin(), views.end()) &&
          a.columns == columns && a.cell_w == cell_w && a.cell_h == cell_h) {
        return &a.fb;
      }
    }
    StudioAtlas a;
    a.views.assign(views.begin(), views.end());
    a.columns = columns;
    a.cell_w = cell_w;
    a.cell_h = cell_h;
    gl::FramebufferOptions co;
    co.width = width;
    co.height = height;
    co.depth = gl::DepthFormat::kDepth32f;
    co.samples = msaa;
    FVV_ASSIGN_OR_RETURN(a.fb, gl::Framebuffer::create(co));
    a.fb.bind();
    const float black[4] = {0, 0, 0, 1};
    glClearNamedFramebufferfv(a.fb.id(), GL_COLOR, 0, black);
    glClear(GL_DEPTH_BUFFER_BIT);
    begin_scene_pass();
    scene.set(u_caster_box, Eigen::Vector4f(1, 1, -1, -1));  // empty
    scene.set(u_shadow_only, 0);
    glDepthFunc(GL_LESS);
    for (size_t k = 0; k < views.size(); ++k) {
      set_tile(views[k], k, columns, cell_w, cell_h);
      draw_studio();
    }
    glDisable(GL_SCISSOR_TEST);
    studio_atlases.push_back(std::move(a));
    return &studio_atlases.back().fb;
  }

  // State shared by every pass of the scene program.
  void begin_scene_pass() {
    glEnable(GL_DEPTH_TEST);
    glDisable(GL_CULL_FACE);
    // Image rows are window rows in fvv::gl (docs/gl.md), so front faces are clockwise; the
    // shader flips the normals of back faces by gl_FrontFacing.
    glFrontFace(GL_CW);
    glEnable(GL_SCISSOR_TEST);
    textures.bind(0);
    shadow_fb->color_texture(0).bind(1);
    scene.use();
  }
  // Viewport, scissor and camera of tile k.
  void set_tile(int view, size_t k, int columns, int cell_w, int cell_h) {
    const Camera& sc = super_set->camera(view);
    int x0 = 0, y0 = 0;
    tile_origin(k, columns, cell_w, cell_h, &x0, &y0);
    // The scissor keeps every triangle in its tile whatever the driver's guard band does.
    glViewport(x0, y0, sc.width(), sc.height());
    glScissor(x0, y0, sc.width(), sc.height());
    super_set->bind(view, gl::CameraSet::kBinding);
  }

  // Views side by side in main_fb, `columns` a row, in cells of cell_w x cell_h. Each tile
  // starts as a copy of its camera's cached studio; the casters are drawn over it, then only
  // the studio pixels that the casters can shadow are shaded again (the same fragments at the
  // same depth, hence GL_LEQUAL). No readback in between, so llvmpipe bins one view while its
  // threads shade the previous one.
  Status render_tiles(std::span<const int> views, int columns, int cell_w, int cell_h,
                      int width, int height) {
    glDisable(GL_SCISSOR_TEST);
    if (reuse_studio) {
      FVV_ASSIGN_OR_RETURN(const gl::Framebuffer* studio,
                           studio_atlas(views, columns, cell_w, cell_h, width, height));
      glBlitNamedFramebuffer(studio->id(), main_fb->id(), 0, 0, width, height, 0, 0, width,
                             height, GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT, GL_NEAREST);
    } else {
      const float black[4] = {0, 0, 0, 1};
      glClearNamedFramebufferfv(main_fb->id(), GL_COLOR, 0, black);
      glClearNamedFramebufferfv(main_fb->id(), GL_DEPTH, 0, black + 3);
    }
    main_fb->bind();
    begin_scene_pass();
    scene.set(u_caster_box, current_caster_box);
    for (size_t k = 0; k < views.size(); ++k) {
      set_tile(views[k], k, columns, cell_w, cell_h);
      scene.set(u_shadow_only, 0);
      glDepthFunc(GL_LESS);
      draw_casters(actor_closed);
      if (reuse_studio) {
        scene.set(u_shadow_only, 1);
        glDepthFunc(GL_LEQUAL);
        draw_shadow_receivers();
      } else {
        draw_studio();
      }
    }
    glDepthFunc(GL_LESS);
    glDisable(GL_SCISSOR_TEST);
    return {};
  }

  // One readback of the tiles, then per view linear RGB at the camera's resolution.
  Status read_tiles(std::span<const int> views, int columns, int cell_w, int cell_h,
                    cv::Mat* out) {
    const int width = std::min(static_cast<int>(views.size()), columns) * cell_w;
    const int height = static_cast<int>((views.size() + columns - 1) / columns) * cell_h;
    const gl::Framebuffer* fb = &*main_fb;
    if (msaa > 1) {
      FVV_TRY(main_fb->resolve_to(*resolve_fb));
      fb = &*resolve_fb;
    }
    readback.create(height, width, CV_8UC4);
    FVV_TRY(fb->read_pixels(0, {0, 0, width, height}, GL_RGBA, GL_UNSIGNED_BYTE,
                            std::span(reinterpret_cast<std::byte*>(readback.data),
                                      readback.total() * readback.elemSize())));
    for (size_t k = 0; k < views.size(); ++k) {
      const Camera& sc = super_set->camera(views[k]);
      const int x0 = static_cast<int>(k % columns) * cell_w, y0 = static_cast<int>(k / columns) * cell_h;
      cv::Mat rgb8, rgb;
      cv::cvtColor(readback(cv::Rect(x0, y0, sc.width(), sc.height())), rgb8, cv::COLOR_RGBA2RGB);
      rgb8.convertTo(rgb, CV_32FC3, 1.0 / 255.0);
      if (supersample == 1) {
        out[k] = std::move(rgb);
      } else {
        cv::resize(rgb, out[k], {cameras[views[k]].width(), cameras[views[k]].height()}, 0, 0,
                   cv::INTER_AREA);
      }
    }
    return {};
  }
};

ActorMesh body_model_actor_mesh(const body::BodyModel& model) {
  ActorMesh a;
  uint32_t base = 0;
  for (int s = 0; s < body::kNumSegments; ++s) {
    const body::Mesh& m = model.segment_mesh(s);
    a.segment.insert(a.segment.end(), m.vertices.size(), static_cast<uint8_t>(s));
    a.local.insert(a.local.end(), m.vertices.begin(), m.vertices.end());
    for (const auto& t : m.triangles) a.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
    base += static_cast<uint32_t>(m.vertices.size());
  }
  return a;
}

StudioRenderer::StudioRenderer() : impl_(std::make_unique<Impl>()) {}
StudioRenderer::~StudioRenderer() {
  if (impl_ && impl_->context) impl_->context->make_current().ok();
}

const char* StudioRenderer::gl_renderer() const { return impl_->context->info().gl_renderer.c_str(); }

Result<std::unique_ptr<StudioRenderer>> StudioRenderer::create(const CameraRig& rig, int board_cols,
                                                               int board_rows,
                                                               const RenderOptions& o) {
  std::unique_ptr<StudioRenderer> r(new StudioRenderer());
  Impl& m = *r->impl_;
  FVV_ASSIGN_OR_RETURN(m.context, gl::Context::create());
  m.cameras = rig.cameras;
  m.supersample = std::clamp(o.supersample, 1, 4);
  m.msaa = std::max(o.msaa, 1);
  m.reuse_studio = o.reuse_studio;
  FVV_ASSIGN_OR_RETURN(gl::CameraSet native, gl::CameraSet::create(m.cameras, 0.05, 50.0));
  m.native_set.emplace(std::move(native));
  std::vector<Camera> super;
  for (const Camera& c : m.cameras) {
    const double s = m.supersample;
    // Pixel centres: native pixel u covers supersampled [s u, s u + s - 1], centre s u + (s-1)/2.
    Intrinsics K{c.intrinsics().fx * s, c.intrinsics().fy * s,
                 c.intrinsics().cx * s + 0.5 * (s - 1), c.intrinsics().cy * s + 0.5 * (s - 1)};
    FVV_ASSIGN_OR_RETURN(Camera sc, Camera::create(c.id(), c.width() * m.supersample,
                                                   c.height() * m.supersample, K, c.distortion(),
                                                   c.rotation(), c.translation()));
    super.push_back(std::move(sc));
  }
  FVV_ASSIGN_OR_RETURN(gl::CameraSet ss, gl::CameraSet::create(super, 0.05, 50.0));
  m.super_set.emplace(std::move(ss));

  FVV_ASSIGN_OR_RETURN(m.scene, gl::Program::create("sim scene", gl::vertex_source_with_camera(kSceneVertex),
                                                    kSceneFragment));
  FVV_ASSIGN_OR_RETURN(m.shadow, gl::Program::create("sim shadow", kShadowVertex, kShadowFragment));

  // Textures.
  gl::SamplerOptions sampler;
  sampler.min_filter = GL_LINEAR_MIPMAP_LINEAR;
  sampler.wrap = GL_REPEAT;
  FVV_ASSIGN_OR_RETURN(m.textures, gl::Texture2DArray::create(kTexW, kTexH, kLayers, GL_SRGB8_ALPHA8, 6, sampler));
  const ActorLook look = ActorLook::from_seed(o.seed);
  const auto actor_tex = make_actor_textures(look, o.seed);
  auto upload = [&](int layer, const cv::Mat& rgb) -> Status {
    FVV_ASSIGN_OR_RETURN(Image img, image_from_mat(to_layer(rgb), PixelFormat::kRgb8, ChannelOrder::kRgb));
    return m.textures.upload_layer(layer, img);
  };
  for (int s = 0; s < body::kNumSegments; ++s) FVV_TRY(upload(s, actor_tex[s]));
  FVV_TRY(upload(kFloorLayer, make_floor_texture(o.seed)));
  FVV_TRY(upload(kWallLayer, make_wall_texture(o.seed)));
  FVV_TRY(upload(kBoardLayer, make_chessboard_texture(board_cols, board_rows, 64)));
  FVV_TRY(upload(kWhiteLayer, cv::Mat(8, 8, CV_8UC3, cv::Scalar(235, 235, 235))));
  FVV_TRY(upload(kBoardBackLayer, cv::Mat(8, 8, CV_8UC3, cv::Scalar(90, 90, 95))));
  m.textures.generate_mipmaps();

  // Segment axes for the cylindrical lookup (generic model frames; the shape only scales).
  const body::BodyModel generic = body::BodyModel::generic({0.1});
  std::vector<Eigen::Vector3f> a0(16), a1(16), bone(16);
  std::vector<float> len(16);
  for (int s = 0; s < body::kNumSegments; ++s) {
    const bool foot = s == body::seg::kLFoot || s == body::seg::kRFoot;
    const bool up = s <= body::seg::kHead;
    a0[s] = Eigen::Vector3f::UnitX();
    a1[s] = foot ? Eigen::Vector3f::UnitZ() : Eigen::Vector3f::UnitY();
    bone[s] = foot ? Eigen::Vector3f::UnitY() : (up ? Eigen::Vector3f::UnitZ() : Eigen::Vector3f(-Eigen::Vector3f::UnitZ()));
    len[s] = static_cast<float>(generic.bone_length(s));
  }
  for (int s = 0; s < 16; ++s) {
    const std::string i = fmt::format("[{}]", s);
    m.scene.set(m.scene.uniform_location(("u_axis0" + i).c_str()), a0[s]);
    m.scene.set(m.scene.uniform_location(("u_axis1" + i).c_str()), a1[s]);
    m.scene.set(m.scene.uniform_location(("u_bone" + i).c_str()), bone[s]);
    m.scene.set(m.scene.uniform_location(("u_length" + i).c_str()), len[s]);
  }
  m.scene.set(m.scene.uniform_location("u_light"), m.light);
  m.u_caster_box = m.scene.uniform_location("u_caster_box");
  m.u_shadow_only = m.scene.uniform_location("u_shadow_only");

  m.scene.set(m.scene.uniform_location("u_shadow_texel"), 1.0f / kShadowSize);

  // Light: orthographic along -light, looking down at the volume.
  {
    const Eigen::Vector3f z = m.light;  // light-space z grows towards the light
    const Eigen::Vector3f x = Eigen::Vector3f::UnitY().cross(z).normalized();
    const Eigen::Vector3f y = z.cross(x);
    Eigen::Matrix4f L = Eigen::Matrix4f::Identity();
    const float h = static_cast<float>(kShadowHalfExtent);
    L.block<1, 3>(0, 0) = x.transpose() / h;
    L.block<1, 3>(1, 0) = y.transpose() / h;
    // Depth: distance below a plane 6 m up the light direction (larger = farther from the light).
    L.block<1, 3>(2, 0) = -z.transpose() / 10.0f;
    L(2, 3) = 0.6f;
    m.light_from_world = L;
  }
  m.scene.set(m.scene.uniform_location("u_light_from_world"), m.light_from_world);
  m.shadow.set(m.shadow.uniform_location("u_light_from_world"), m.light_from_world);

  // Studio geometry: floor, a ring of backdrop walls, the board and the white column.
  std::vector<uint32_t> idx;
  // Tessellation: fine enough for per-vertex lens distortion (cells of 0.25 m on the floor, under
  // 0.1 px of bending at 320x240) and for the shadow pass to re-shade little more than the
  // shadow; the studio is rendered once per camera, so its vertex work hardly counts.
  add_grid(&m.studio_vertices, &idx, {-6, -6, 0}, {12, 0, 0}, {0, 12, 0}, 48, 48, 12 / 2.0f,
           12 / 2.0f, kFloorLayer);
  const int walls = 16;
  const float wr = 5.5f, wh = 4.0f;
  for (int k = 0; k < walls; ++k) {
    const float a = 2 * float(M_PI) * k / walls, b = 2 * float(M_PI) * (k + 1) / walls;
    const Eigen::Vector3f p0(wr * std::cos(a), wr * std::sin(a), 0), p1(wr * std::cos(b), wr * std::sin(b), 0);
    // Inward-facing: from p1 to p0 along the wall, up.
    add_grid(&m.studio_vertices, &idx, p1, p0 - p1, {0, 0, wh}, 4, 8, 1.0f, 1.0f, kWallLayer);
  }
  // A dark ceiling grid at the top of the walls (lighting rig), facing down.
  add_grid(&m.studio_vertices, &idx, {-6, 6, wh}, {12, 0, 0}, {0, -12, 0}, 12, 12, 1.0f, 1.0f,
           kBoardBackLayer);
  m.studio_count = static_cast<uint32_t>(idx.size());
  for (uint32_t t = 0; t + 2 < m.studio_count; t += 3) {
    Eigen::Vector2f lo(1e9f, 1e9f), hi(-1e9f, -1e9f);
    for (int k = 0; k < 3; ++k) {
      const Vertex& v = m.studio_vertices[idx[t + k]];
      const Eigen::Vector4f q = m.light_from_world * Eigen::Vector4f(v.p[0], v.p[1], v.p[2], 1.0f);
      lo = lo.cwiseMin(q.head<2>());
      hi = hi.cwiseMax(q.head<2>());
    }
    m.studio_triangle_box.emplace_back(lo.x(), lo.y(), hi.x(), hi.y());
  }
  m.studio_indices.assign(idx.begin(), idx.end());
  // Board: the printed face (z+) and a grey back, in the board frame. Pattern inner corners at
  // (i sq, j sq); the texture has a one-square white margin around the squares.
  {
    m.board_first = static_cast<uint32_t>(idx.size());
    m.board_vertex_first = static_cast<uint32_t>(m.studio_vertices.size());
    const float sq = 1.0f;  // unit squares; scaled by the pose's square size at show time
    const Eigen::Vector3f corner(-2 * sq, -2 * sq, 0);
    const float w = (board_cols + 2) * sq, h = (board_rows + 2) * sq;
    std::vector<Vertex> bv;
    std::vector<uint32_t> bi;
    // Texture v runs down the image: board +y is image up. Four cells per square each way: the
    // lens distortion is applied per vertex, and inside a cell the pattern is interpolated
    // linearly, so coarse cells would move the corners off their true distorted positions
    // (about 0.2 px for one cell per square on a board that fills the image, 0.01 px here).
    add_grid(&bv, &bi, corner, {w, 0, 0}, {0, h, 0}, 4 * (board_cols + 2), 4 * (board_rows + 2),
             1.0f, 1.0f, kBoardLayer);
    for (auto& v : bv) v.l[1] = 1.0f - v.l[1];
    const auto back_base = static_cast<uint32_t>(bv.size());
    add_grid(&bv, &bi, corner + Eigen::Vector3f(0, h, -0.01f), {w, 0, 0}, {0, -h, 0}, 2, 2, 1.0f, 1.0f,
             kBoardBackLayer);
    (void)back_base;
    m.board_template = bv;
    for (auto i : bi) idx.push_back(i + m.board_vertex_first);
    m.studio_vertices.insert(m.studio_vertices.end(), bv.begin(), bv.end());
    m.board_count = static_cast<uint32_t>(bi.size());
  }
  {
    m.white_first = static_cast<uint32_t>(idx.size());
    const auto base = static_cast<uint32_t>(m.studio_vertices.size());
    const int sides = 48;
    const float rad = 0.2f, top = 1.6f;
    for (int k = 0; k <= sides; ++k) {
      const float a = 2 * float(M_PI) * k / sides;
      const Eigen::Vector3f n(std::cos(a), std::sin(a), 0);
      for (float z : {0.0f, top}) {
        m.studio_vertices.push_back(vert(rad * n + Eigen::Vector3f(0, 0, z), n, {0.5f, 0.5f, 0}, kWhiteLayer));
      }
    }
    for (int k = 0; k < sides; ++k) {
      const uint32_t a = base + 2 * k;
      idx.insert(idx.end(), {a, a + 2, a + 1, a + 1, a + 2, a + 3});
    }
    const auto cap = static_cast<uint32_t>(m.studio_vertices.size());
    m.studio_vertices.push_back(vert({0, 0, top}, {0, 0, 1}, {0.5f, 0.5f, 0}, kWhiteLayer));
    for (int k = 0; k < sides; ++k) {
      const float a = 2 * float(M_PI) * k / sides, b = 2 * float(M_PI) * (k + 1) / sides;
      const auto i0 = static_cast<uint32_t>(m.studio_vertices.size());
      m.studio_vertices.push_back(vert({rad * std::cos(a), rad * std::sin(a), top}, {0, 0, 1}, {0.5f, 0.5f, 0}, kWhiteLayer));
      m.studio_vertices.push_back(vert({rad * std::cos(b), rad * std::sin(b), top}, {0, 0, 1}, {0.5f, 0.5f, 0}, kWhiteLayer));
      idx.insert(idx.end(), {cap, i0, i0 + 1});
    }
    m.white_count = static_cast<uint32_t>(idx.size()) - m.white_first;
  }
  FVV_ASSIGN_OR_RETURN(m.studio_vbo, gl::Buffer::create(std::span<const Vertex>(m.studio_vertices)));
  FVV_ASSIGN_OR_RETURN(m.studio_ibo, gl::Buffer::create(std::span<const uint32_t>(idx)));
  FVV_ASSIGN_OR_RETURN(m.studio_vao, gl::VertexArray::create());
  set_vertex_layout(m.studio_vao, m.studio_vbo);
  m.studio_vao.element_buffer(m.studio_ibo);
  FVV_ASSIGN_OR_RETURN(m.patch_ibo, gl::Buffer::create(std::span<const uint32_t>(m.studio_indices)));
  FVV_ASSIGN_OR_RETURN(m.patch_vao, gl::VertexArray::create());
  set_vertex_layout(m.patch_vao, m.studio_vbo);
  m.patch_vao.element_buffer(m.patch_ibo);

  gl::FramebufferOptions so;
  so.width = so.height = kShadowSize;
  so.color = {gl::ColorFormat::kR32f};
  so.depth = gl::DepthFormat::kDepth32f;
  FVV_ASSIGN_OR_RETURN(gl::Framebuffer sfb, gl::Framebuffer::create(so));
  m.shadow_fb.emplace(std::move(sfb));
  FVV_ASSIGN_OR_RETURN(gl::MeshRenderer mr, gl::MeshRenderer::create());
  m.mesh_renderer.emplace(std::move(mr));
  return r;
}

Status StudioRenderer::set_actor(std::span<const uint8_t> segment,
                                 std::span<const Eigen::Vector3f> local,
                                 std::span<const std::array<uint32_t, 3>> triangles,
                                 bool closed) {
  Impl& m = *impl_;
  m.actor_closed = closed;
  if (segment.size() != local.size() || segment.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "set_actor: {} segments for {} vertices",
                      segment.size(), local.size());
  }
  m.actor_vertices.resize(local.size());
  for (size_t i = 0; i < local.size(); ++i) {
    m.actor_vertices[i] = vert(local[i], Eigen::Vector3f::UnitZ(), local[i], segment[i]);
  }
  m.actor_triangles.assign(triangles.begin(), triangles.end());
  FVV_ASSIGN_OR_RETURN(m.actor_vbo, gl::Buffer::create(std::span<const Vertex>(m.actor_vertices)));
  FVV_ASSIGN_OR_RETURN(m.actor_ibo, gl::Buffer::create(std::span<const std::array<uint32_t, 3>>(m.actor_triangles)));
  FVV_ASSIGN_OR_RETURN(m.actor_vao, gl::VertexArray::create());
  set_vertex_layout(m.actor_vao, m.actor_vbo);
  m.actor_vao.element_buffer(m.actor_ibo);
  gl::MeshData md;
  m.actor_world.assign(local.begin(), local.end());
  md.positions = m.actor_world;
  md.triangles = m.actor_triangles;
  FVV_ASSIGN_OR_RETURN(gl::GpuMesh g, gl::GpuMesh::create(md));
  m.actor_gpu.emplace(std::move(g));
  return {};
}

Status StudioRenderer::update_actor(std::span<const Eigen::Vector3f> world) {
  Impl& m = *impl_;
  if (world.size() != m.actor_vertices.size()) {
    return make_error(ErrorCode::kInvalidArgument, "update_actor: {} positions for {} vertices",
                      world.size(), m.actor_vertices.size());
  }
  m.actor_world.assign(world.begin(), world.end());
  gl::compute_vertex_normals(m.actor_world, m.actor_triangles, &m.actor_normals);
  for (size_t i = 0; i < world.size(); ++i) {
    std::copy(world[i].data(), world[i].data() + 3, m.actor_vertices[i].p);
    std::copy(m.actor_normals[i].data(), m.actor_normals[i].data() + 3, m.actor_vertices[i].n);
  }
  FVV_TRY(m.actor_vbo.write(0, std::as_bytes(std::span<const Vertex>(m.actor_vertices))));
  FVV_TRY(m.actor_gpu->update_positions(m.actor_world));
  m.shadow_dirty = true;
  return {};
}

void StudioRenderer::show_actor(bool shown) {
  impl_->shadow_dirty |= impl_->actor_shown != shown;
  impl_->actor_shown = shown;
}

void StudioRenderer::show_white_reference(bool shown) {
  impl_->shadow_dirty |= impl_->white_shown != shown;
  impl_->white_shown = shown;
}

void StudioRenderer::show_board(const std::optional<BoardPose>& board) {
  Impl& m = *impl_;
  m.shadow_dirty = true;
  m.board_shown = board.has_value();
  if (!board) return;
  std::vector<Vertex> v = m.board_template;
  const Eigen::Matrix3f R = board->R.cast<float>();
  const Eigen::Vector3f t = board->t.cast<float>();
  const float sq = static_cast<float>(board->square_m);
  for (auto& x : v) {
    const Eigen::Vector3f p = R * Eigen::Vector3f(sq * x.p[0], sq * x.p[1], x.p[2]) + t;
    const Eigen::Vector3f n = R * Eigen::Vector3f(x.n[0], x.n[1], x.n[2]);
    std::copy(p.data(), p.data() + 3, x.p);
    std::copy(n.data(), n.data() + 3, x.n);
  }
  (void)m.studio_vbo.write(m.board_vertex_first * sizeof(Vertex),
                           std::as_bytes(std::span<const Vertex>(v)));
  m.studio_vertices_board = std::move(v);
}

Result<cv::Mat> StudioRenderer::render(int camera) {
  const int views[] = {camera};
  std::vector<cv::Mat> out;
  FVV_TRY(render_views(views, &out));
  return std::move(out[0]);
}

Status StudioRenderer::render_all(std::vector<cv::Mat>* out) {
  std::vector<int> views(impl_->cameras.size());
  std::iota(views.begin(), views.end(), 0);
  return render_views(views, out);
}

Status StudioRenderer::render_views(std::span<const int> views, std::vector<cv::Mat>* out) {
  Impl& m = *impl_;
  out->assign(views.size(), cv::Mat());
  int cell_w = 1, cell_h = 1;
  for (int v : views) {
    if (v < 0 || v >= static_cast<int>(m.cameras.size())) {
      return make_error(ErrorCode::kOutOfRange, "camera {} not in 0..{}", v, m.cameras.size() - 1);
    }
    cell_w = std::max(cell_w, m.super_set->camera(v).width());
    cell_h = std::max(cell_h, m.super_set->camera(v).height());
  }
  FVV_TRY(m.render_shadow_map());
  GLint max_w = 0, max_h = 0;
  glGetIntegerv(GL_MAX_FRAMEBUFFER_WIDTH, &max_w);
  glGetIntegerv(GL_MAX_FRAMEBUFFER_HEIGHT, &max_h);
  const int n = static_cast<int>(views.size());
  const int columns = std::clamp(std::min(4096, static_cast<int>(max_w)) / cell_w, 1, n);
  const int per_batch = columns * std::max(1, std::min(4096, static_cast<int>(max_h)) / cell_h);
  for (int first = 0; first < n; first += per_batch) {
    const int count = std::min(per_batch, n - first);
    const int width = std::min(count, columns) * cell_w;
    const int height = ((count + columns - 1) / columns) * cell_h;
    FVV_TRY(m.ensure_target(width, height));
    FVV_TRY(m.render_tiles(views.subspan(first, count), columns, cell_w, cell_h, width, height));
    FVV_TRY(m.read_tiles(views.subspan(first, count), columns, cell_w, cell_h,
                         out->data() + first));
  }
  return {};
}

Status StudioRenderer::render_actor_silhouette(int camera, BitMask* out) {
  Impl& m = *impl_;
  if (!m.actor_gpu) return make_error(ErrorCode::kInvalidArgument, "no actor set");
  return m.mesh_renderer->render_silhouette(*m.actor_gpu, *m.native_set, camera, out);
}

Status StudioRenderer::render_actor_silhouettes(std::vector<BitMask>* out) {
  Impl& m = *impl_;
  if (!m.actor_gpu) return make_error(ErrorCode::kInvalidArgument, "no actor set");
  return m.mesh_renderer->render_silhouettes(*m.actor_gpu, *m.native_set, out);
}

}  // namespace fvv::sim
