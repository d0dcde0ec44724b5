// The free-viewpoint renderer (fv_renderer.h; docs/rendering.md).
#include "viewer/fv_renderer.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>

#include "core/frame_log.h"
#include "core/gl/camera_projection.h"
#include "core/gl/context.h"
#include "core/gl/framebuffer.h"
#include "core/gl/mesh_renderer.h"
#include "core/gl/objects.h"
#include "core/gl/program.h"

namespace fvv::viewer {
namespace {

namespace fs = std::filesystem;
constexpr int kMaxCameras = 8;
constexpr GLuint kSourcesBinding = 1;

// The actor: world position, normal and eight camera weights per vertex; the camera blocks of
// the view (binding 0) and of the source cameras (binding 1).
constexpr std::string_view kActorVertex = R"(
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 4) in vec4 weights_a;
layout(location = 5) in vec4 weights_b;
layout(std140, binding = 1) uniform Sources { FvvCamera src[8]; };
uniform int source_count;
out vec2 uv[8];
out vec4 wa;
out vec4 wb;
out vec3 world_normal;
void main() {
  gl_Position = fvv_clip_from_world(fvv_camera, position);
  // Every camera is projected at every vertex, even where its weight is 0: a triangle whose
  // other vertices weigh that camera interpolates these coordinates too.
  for (int i = 0; i < 8; ++i) {
    if (i < source_count) {
      vec4 c = fvv_clip_from_world(src[i], position);
      uv[i] = (c.xy / c.w + 1.0) * 0.5;
    } else {
      uv[i] = vec2(0.0);
    }
  }
  wa = weights_a;
  wb = weights_b;
  world_normal = normal;
}
)";

constexpr std::string_view kActorFragment = R"(#version 450 core
in vec2 uv[8];
in vec4 wa;
in vec4 wb;
in vec3 world_normal;
uniform sampler2DArray textures;
uniform int source_count;
uniform int overlay_camera;
out vec4 color;
void main() {
  float w[8] = float[8](wa.x, wa.y, wa.z, wa.w, wb.x, wb.y, wb.z, wb.w);
  vec3 acc = vec3(0.0);
  float sum = 0.0;
  for (int i = 0; i < source_count; ++i) {
    if (w[i] > 0.002) {
      acc += w[i] * texture(textures, vec3(uv[i], float(i))).rgb;
      sum += w[i];
    }
  }
  vec3 rgb = sum > 0.0 ? acc / sum : vec3(0.45);
  if (overlay_camera >= 0) {
    float v = w[overlay_camera];
    rgb = mix(rgb, vec3(v, 0.2 * (1.0 - v), 1.0 - v), 0.7);
  }
  color = vec4(rgb, 1.0);
}
)";

// The floor: a plane at z = 0 with 0.5 m tiles, fading out with distance.
constexpr std::string_view kFloorVertex = R"(
layout(location = 0) in vec3 position;
out vec3 world;
void main() {
  world = position;
  gl_Position = fvv_clip_from_world(fvv_camera, position);
}
)";

constexpr std::string_view kFloorFragment = R"(#version 450 core
in vec3 world;
uniform vec3 background;
out vec4 color;
void main() {
  vec2 tile = floor(world.xy / 0.5);
  float checker = mod(tile.x + tile.y, 2.0);
  vec3 floor_color = mix(vec3(0.42, 0.42, 0.44), vec3(0.48, 0.48, 0.50), checker);
  float fade = clamp((length(world.xy) - 3.0) / 3.0, 0.0, 1.0);
  color = vec4(mix(floor_color, background, fade), 1.0);
}
)";

// The contact shadow: the actor flattened onto the floor along the light direction, drawn once
// per pixel (stencil) as a darkening.
constexpr std::string_view kShadowVertex = R"(
layout(location = 0) in vec3 position;
uniform vec3 light;
void main() {
  vec3 p = position - light * (position.z / light.z);
  p.z = 0.002;
  gl_Position = fvv_clip_from_world(fvv_camera, p);
}
)";

constexpr std::string_view kShadowFragment = R"(#version 450 core
out vec4 color;
void main() { color = vec4(0.0, 0.0, 0.0, 0.45); }
)";

constexpr std::string_view kPointVertex = R"(
layout(location = 0) in vec3 position;
void main() {
  gl_Position = fvv_clip_from_world(fvv_camera, position);
  gl_PointSize = 6.0;
}
)";

constexpr std::string_view kPointFragment = R"(#version 450 core
out vec4 color;
void main() { color = vec4(1.0, 0.85, 0.1, 1.0); }
)";

}  // namespace

struct FreeViewpointRenderer::Impl {
  FvPackage package;
  CameraRig rig;
  std::optional<body::BodyModel> model;
  // The contact shadow is drawn from a coarse copy of the model (same shape and pose): a shadow
  // on the floor shows no detail, and every triangle costs setup time on a software rasterizer.
  std::optional<body::BodyModel> shadow_model;
  std::vector<std::array<std::uint32_t, 3>> shadow_triangles;
  std::vector<Eigen::Vector3f> shadow_positions;
  gl::Buffer shadow_position_buffer, shadow_index_buffer;
  gl::VertexArray shadow_vao;
  std::vector<std::array<std::uint32_t, 3>> triangles;
  std::unique_ptr<FrameLogReader> weights;
  std::vector<std::unique_ptr<FrameLogReader>> textures;
  int frame = -1;
  Eigen::Vector3d root = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3f> positions, normals;
  std::vector<Eigen::Vector3f> joints;
  std::vector<std::uint8_t> weight_rows, weight_interleaved;

  std::unique_ptr<gl::Context> context;
  gl::Program actor, floor, shadow, points;
  gl::Buffer position_buffer, normal_buffer, weight_buffer, index_buffer;
  gl::Buffer floor_buffer, joint_buffer;
  gl::VertexArray actor_vao, floor_vao, joint_vao;
  gl::Buffer sources;
  std::optional<gl::CameraSet> view;
  gl::Texture2DArray texture_array;
  std::optional<gl::Framebuffer> target, resolved;
};

FreeViewpointRenderer::FreeViewpointRenderer() : impl_(std::make_unique<Impl>()) {}
FreeViewpointRenderer::~FreeViewpointRenderer() = default;

const FvPackage& FreeViewpointRenderer::package() const { return impl_->package; }
const CameraRig& FreeViewpointRenderer::cameras() const { return impl_->rig; }
int FreeViewpointRenderer::frame_count() const { return static_cast<int>(impl_->package.frames.size()); }
int FreeViewpointRenderer::frame() const { return impl_->frame; }
Eigen::Vector3d FreeViewpointRenderer::root() const { return impl_->root; }

Result<std::unique_ptr<FreeViewpointRenderer>> FreeViewpointRenderer::open(const fs::path& folder) {
  std::unique_ptr<FreeViewpointRenderer> r(new FreeViewpointRenderer());
  Impl& m = *r->impl_;
  FVV_ASSIGN_OR_RETURN(m.package, read_fv_package(folder));
  const int nc = static_cast<int>(m.package.cameras.size());
  if (nc > kMaxCameras) {
    return make_error(ErrorCode::kUnsupported, "{}: {} cameras; the renderer blends at most {}",
                      folder.string(), nc, kMaxCameras);
  }
  FVV_ASSIGN_OR_RETURN(m.rig, read_calibration(folder / "calibration.json"));
  std::vector<Camera> sources;
  for (const auto& id : m.package.cameras) {
    FVV_ASSIGN_OR_RETURN(const Camera* c, m.rig.get(id));
    sources.push_back(*c);
  }
  FVV_ASSIGN_OR_RETURN(m.weights, FrameLogReader::open(folder / "weights.frames"));
  if (m.weights->header().width != m.package.vertices || m.weights->header().height != nc) {
    return make_error(ErrorCode::kCorrupt, "{}: weights for {} vertices x {} cameras, the package "
                      "has {} x {}", (folder / "weights.frames").string(), m.weights->header().width,
                      m.weights->header().height, m.package.vertices, nc);
  }
  int tw = 0, th = 0;
  for (const auto& id : m.package.cameras) {
    FVV_ASSIGN_OR_RETURN(auto log, FrameLogReader::open(folder / (id + ".frames")));
    if (log->header().format != FrameFormat::kRgb8) {
      return make_error(ErrorCode::kCorrupt, "{}: textures must be rgb8", log->path().string());
    }
    if (tw == 0) {
      tw = log->header().width;
      th = log->header().height;
    } else if (log->header().width != tw || log->header().height != th) {
      return make_error(ErrorCode::kUnsupported, "{}: camera textures of different sizes ({}x{} "
                        "and {}x{})", folder.string(), tw, th, log->header().width, log->header().height);
    }
    m.textures.push_back(std::move(log));
  }
  m.model = m.package.model();
  const body::Mesh rest = m.model->posed_mesh(m.package.frames.front().params);
  m.triangles = rest.triangles;
  m.shadow_model = body::BodyModel::generic({0.35});
  m.shadow_model->set_shape(m.package.shape);
  m.shadow_triangles = m.shadow_model->posed_mesh(m.package.frames.front().params).triangles;

  FVV_ASSIGN_OR_RETURN(m.context, gl::Context::create());
  FVV_ASSIGN_OR_RETURN(m.actor, gl::Program::create("fv actor", gl::vertex_source_with_camera(kActorVertex),
                                                    kActorFragment));
  FVV_ASSIGN_OR_RETURN(m.floor, gl::Program::create("fv floor", gl::vertex_source_with_camera(kFloorVertex),
                                                    kFloorFragment));
  FVV_ASSIGN_OR_RETURN(m.shadow, gl::Program::create("fv shadow", gl::vertex_source_with_camera(kShadowVertex),
                                                     kShadowFragment));
  FVV_ASSIGN_OR_RETURN(m.points, gl::Program::create("fv joints", gl::vertex_source_with_camera(kPointVertex),
                                                     kPointFragment));
  const std::size_t nv = static_cast<std::size_t>(m.package.vertices);
  FVV_ASSIGN_OR_RETURN(m.position_buffer, gl::Buffer::create(nv * sizeof(Eigen::Vector3f)));
  FVV_ASSIGN_OR_RETURN(m.normal_buffer, gl::Buffer::create(nv * sizeof(Eigen::Vector3f)));
  FVV_ASSIGN_OR_RETURN(m.weight_buffer, gl::Buffer::create(nv * kMaxCameras));
  FVV_ASSIGN_OR_RETURN(m.index_buffer,
                       gl::Buffer::create(std::span<const std::array<std::uint32_t, 3>>(m.triangles)));
  FVV_ASSIGN_OR_RETURN(m.actor_vao, gl::VertexArray::create());
  m.actor_vao.attribute(0, m.position_buffer, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  m.actor_vao.attribute(1, m.normal_buffer, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  m.actor_vao.attribute(4, m.weight_buffer, 4, GL_UNSIGNED_BYTE, true, kMaxCameras, 0);
  m.actor_vao.attribute(5, m.weight_buffer, 4, GL_UNSIGNED_BYTE, true, kMaxCameras, 4);
  m.actor_vao.element_buffer(m.index_buffer);
  FVV_ASSIGN_OR_RETURN(m.shadow_position_buffer,
                       gl::Buffer::create(static_cast<std::size_t>(m.shadow_model->num_vertices()) *
                                          sizeof(Eigen::Vector3f)));
  FVV_ASSIGN_OR_RETURN(m.shadow_index_buffer,
                       gl::Buffer::create(std::span<const std::array<std::uint32_t, 3>>(m.shadow_triangles)));
  FVV_ASSIGN_OR_RETURN(m.shadow_vao, gl::VertexArray::create());
  m.shadow_vao.attribute(0, m.shadow_position_buffer, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  m.shadow_vao.element_buffer(m.shadow_index_buffer);

  const float s = 12.0f;
  const std::array<Eigen::Vector3f, 6> quad = {Eigen::Vector3f(-s, -s, 0), Eigen::Vector3f(s, -s, 0),
                                               Eigen::Vector3f(s, s, 0), Eigen::Vector3f(-s, -s, 0),
                                               Eigen::Vector3f(s, s, 0), Eigen::Vector3f(-s, s, 0)};
  FVV_ASSIGN_OR_RETURN(m.floor_buffer, gl::Buffer::create(std::span<const Eigen::Vector3f>(quad)));
  FVV_ASSIGN_OR_RETURN(m.floor_vao, gl::VertexArray::create());
  m.floor_vao.attribute(0, m.floor_buffer, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  FVV_ASSIGN_OR_RETURN(m.joint_buffer, gl::Buffer::create(body::kNumJoints * sizeof(Eigen::Vector3f)));
  FVV_ASSIGN_OR_RETURN(m.joint_vao, gl::VertexArray::create());
  m.joint_vao.attribute(0, m.joint_buffer, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));

  // The source cameras' blocks, one std140 array (176 bytes each).
  std::vector<gl::CameraBlock> blocks(kMaxCameras);
  for (int i = 0; i < nc; ++i) {
    FVV_ASSIGN_OR_RETURN(blocks[i], gl::camera_block(sources[i], 0.05, 50.0));
  }
  FVV_ASSIGN_OR_RETURN(m.sources, gl::Buffer::create(std::span<const gl::CameraBlock>(blocks)));
  gl::SamplerOptions sampler;
  FVV_ASSIGN_OR_RETURN(m.texture_array, gl::Texture2DArray::create(tw, th, nc, GL_RGBA8, 1, sampler));
  m.actor.set(m.actor.uniform_location("source_count"), nc);
  m.actor.set(m.actor.uniform_location("textures"), 0);
  FVV_TRY(r->set_frame(0));
  return r;
}

Status FreeViewpointRenderer::set_frame(int index) {
  Impl& m = *impl_;
  if (index < 0 || index >= frame_count()) {
    return make_error(ErrorCode::kOutOfRange, "frame {} of {}", index, frame_count());
  }
  if (index == m.frame) return {};
  FVV_TRY(m.context->make_current());
  const FvPackageFrame& f = m.package.frames[static_cast<std::size_t>(index)];
  body::SegmentTransforms transforms;
  m.model->segment_transforms(f.params, &transforms);
  m.model->posed_vertices(transforms, &m.positions);
  gl::compute_vertex_normals(m.positions, m.triangles, &m.normals);
  FVV_TRY(m.position_buffer.write(0, std::span<const Eigen::Vector3f>(m.positions)));
  FVV_TRY(m.normal_buffer.write(0, std::span<const Eigen::Vector3f>(m.normals)));
  body::SegmentTransforms shadow_transforms;
  m.shadow_model->segment_transforms(f.params, &shadow_transforms);
  m.shadow_model->posed_vertices(shadow_transforms, &m.shadow_positions);
  FVV_TRY(m.shadow_position_buffer.write(0, std::span<const Eigen::Vector3f>(m.shadow_positions)));
  body::JointPositions joints;
  m.model->joint_positions(transforms, &joints);
  m.root = joints[0];
  m.joints.clear();
  for (const auto& j : joints) m.joints.push_back(j.cast<float>());
  FVV_TRY(m.joint_buffer.write(0, std::span<const Eigen::Vector3f>(m.joints)));

  const int nc = static_cast<int>(m.package.cameras.size());
  const std::size_t nv = static_cast<std::size_t>(m.package.vertices);
  auto wi = m.weights->find_by_trigger(f.trigger);
  if (!wi) {
    return make_error(ErrorCode::kCorrupt, "{}: no weights for trigger {}", m.weights->path().string(),
                      f.trigger);
  }
  FVV_TRY(m.weights->read_bytes(*wi, &m.weight_rows));
  m.weight_interleaved.assign(nv * kMaxCameras, 0);
  for (int c = 0; c < nc; ++c) {
    for (std::size_t v = 0; v < nv; ++v) {
      m.weight_interleaved[v * kMaxCameras + c] = m.weight_rows[c * nv + v];
    }
  }
  FVV_TRY(m.weight_buffer.write(0, std::span<const std::uint8_t>(m.weight_interleaved)));
  for (int c = 0; c < nc; ++c) {
    auto ti = m.textures[c]->find_by_trigger(f.trigger);
    if (!ti) {
      return make_error(ErrorCode::kCorrupt, "{}: no texture for trigger {}",
                        m.textures[c]->path().string(), f.trigger);
    }
    FVV_ASSIGN_OR_RETURN(Image tex, m.textures[c]->read(*ti));
    FVV_TRY(m.texture_array.upload_layer(c, tex));
  }
  m.frame = index;
  return {};
}

Result<Image> FreeViewpointRenderer::render(const Camera& view, const RenderSettings& settings) {
  Impl& m = *impl_;
  FVV_TRY(m.context->make_current());
  if (!m.view) {
    FVV_ASSIGN_OR_RETURN(auto set, gl::CameraSet::create(std::span<const Camera>(&view, 1), 0.05, 50.0));
    m.view = std::move(set);
  } else {
    FVV_TRY(m.view->set(0, view));
  }
  const int w = view.width(), h = view.height();
  const int samples = std::max(1, settings.samples);
  if (!m.target || m.target->width() != w || m.target->height() != h || m.target->samples() != samples) {
    gl::FramebufferOptions fo;
    fo.width = w;
    fo.height = h;
    fo.samples = samples;
    FVV_ASSIGN_OR_RETURN(m.target, gl::Framebuffer::create(fo));
    m.resolved.reset();
    if (samples > 1) {
      gl::FramebufferOptions ro;
      ro.width = w;
      ro.height = h;
      ro.depth = gl::DepthFormat::kNone;
      FVV_ASSIGN_OR_RETURN(m.resolved, gl::Framebuffer::create(ro));
    }
  }
  m.target->bind();
  glViewport(0, 0, w, h);
  glDisable(GL_SCISSOR_TEST);
  m.target->clear_color(0, {settings.background.x(), settings.background.y(), settings.background.z(), 1.0f});
  m.target->clear_depth_stencil(1.0f, 0);
  m.view->bind(0);
  m.sources.bind_base(GL_UNIFORM_BUFFER, kSourcesBinding);
  glFrontFace(GL_CW);
  glDisable(GL_BLEND);
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LESS);
  glDepthMask(GL_TRUE);
  glDisable(GL_STENCIL_TEST);

  if (settings.floor) {
    glDisable(GL_CULL_FACE);
    m.floor.use();
    m.floor.set(m.floor.uniform_location("background"), settings.background);
    m.floor_vao.bind();
    glDrawArrays(GL_TRIANGLES, 0, 6);
    if (settings.shadow && settings.actor) {
      m.shadow.use();
      const Eigen::Vector3f light = Eigen::Vector3f(0.25f, 0.15f, 1.0f).normalized();
      m.shadow.set(m.shadow.uniform_location("light"), light);
      glEnable(GL_BLEND);
      glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
      glDepthMask(GL_FALSE);
      glEnable(GL_STENCIL_TEST);
      glStencilFunc(GL_EQUAL, 0, 0xff);
      glStencilOp(GL_KEEP, GL_KEEP, GL_INCR);
      m.shadow_vao.bind();
      glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(3 * m.shadow_triangles.size()), GL_UNSIGNED_INT,
                     nullptr);
      glDisable(GL_STENCIL_TEST);
      glDepthMask(GL_TRUE);
      glDisable(GL_BLEND);
    }
  }
  if (settings.actor) {
    glEnable(GL_CULL_FACE);
    glCullFace(GL_BACK);
    m.actor.use();
    m.actor.set(m.actor.uniform_location("overlay_camera"),
                settings.weight_overlay_camera < static_cast<int>(m.package.cameras.size())
                    ? settings.weight_overlay_camera : -1);
    m.texture_array.bind(0);
    m.actor_vao.bind();
    glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(3 * m.triangles.size()), GL_UNSIGNED_INT, nullptr);
  }
  if (settings.skeleton) {
    glDisable(GL_DEPTH_TEST);
    glEnable(GL_PROGRAM_POINT_SIZE);
    m.points.use();
    m.joint_vao.bind();
    glDrawArrays(GL_POINTS, 0, static_cast<GLsizei>(m.joints.size()));
  }
  FVV_TRY(gl::check_gl_error("free-viewpoint render"));
  if (m.resolved) {
    FVV_TRY(m.target->resolve_to(*m.resolved));
    return m.resolved->read_rgb8();
  }
  return m.target->read_rgb8();
}

void FreeViewpointRenderer::release_context() { impl_->context->release_current(); }

Result<Camera> look_at(const std::string& id, int width, int height, double vertical_fov_deg,
                       const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d d = target - eye;
  if (d.norm() < 1e-9) return make_error(ErrorCode::kInvalidArgument, "eye and target coincide");
  const Eigen::Vector3d z = d.normalized();
  const Eigen::Vector3d xr = z.cross(Eigen::Vector3d::UnitZ());
  if (xr.norm() < 1e-6) return make_error(ErrorCode::kInvalidArgument, "a vertical view has no up");
  const Eigen::Vector3d x = xr.normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x.transpose();
  R.row(1) = y.transpose();
  R.row(2) = z.transpose();
  const double f = 0.5 * height / std::tan(0.5 * vertical_fov_deg * M_PI / 180.0);
  return Camera::create(id, width, height, {f, f, 0.5 * (width - 1), 0.5 * (height - 1)},
                        Distortion::none(), R, -R * eye);
}

}  // namespace fvv::viewer
