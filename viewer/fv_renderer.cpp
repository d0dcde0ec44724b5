// The free-viewpoint renderer (fv_renderer.h; docs/rendering.md).
#include "viewer/fv_renderer.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <utility>
#include <optional>

#include "core/frame_log.h"
#include "core/gl/camera_projection.h"
#include "core/gl/context.h"
#include "core/gl/framebuffer.h"
#include "core/gl/mesh_renderer.h"
#include "core/gl/objects.h"
#include "core/gl/program.h"

#include <tiny_obj_loader.h>

namespace fvv::viewer {
namespace {

namespace fs = std::filesystem;
constexpr int kMaxCameras = 8;

// The actor: world position, eight camera weights and eight cameras' texture coordinates per
// vertex; the camera block of the view (binding 0).
constexpr std::string_view kActorVertex = R"(
layout(location = 0) in vec3 position;
layout(location = 4) in vec4 weights_a;
layout(location = 5) in vec4 weights_b;
// Each source camera's texture coordinates at the vertex, two cameras per vec4, projected on the
// CPU once per take frame (Camera::project_batch, the lens model included): llvmpipe runs the
// vertex stage on one thread, and 8 distorted projections per vertex were most of it.
layout(location = 6) in vec4 source_uv01;
layout(location = 7) in vec4 source_uv23;
layout(location = 8) in vec4 source_uv45;
layout(location = 9) in vec4 source_uv67;
// Two cameras' texture coordinates per vec4: an interpolated output costs the rasterizer's setup
// and every fragment a whole vec4 slot (llvmpipe), so 8 vec2 outputs would cost 8 slots, not 4.
out vec4 uv01;
out vec4 uv23;
out vec4 uv45;
out vec4 uv67;
out vec4 wa;
out vec4 wb;
void main() {
  gl_Position = fvv_clip_from_world(fvv_camera, position);
  uv01 = source_uv01;
  uv23 = source_uv23;
  uv45 = source_uv45;
  uv67 = source_uv67;
  wa = weights_a;
  wb = weights_b;
}
)";

constexpr std::string_view kActorFragment = R"(#version 450 core
in vec4 uv01;
in vec4 uv23;
in vec4 uv45;
in vec4 uv67;
in vec4 wa;
in vec4 wb;
uniform sampler2DArray textures;
uniform int overlay_camera;
out vec4 color;
vec3 acc = vec3(0.0);
float sum = 0.0;
void add(float w, vec2 uv, float layer) {
  if (w > 0.002) {
    acc += w * texture(textures, vec3(uv, layer)).rgb;
    sum += w;
  }
}
void main() {
  // Weights of cameras beyond source_count are 0 (the weight buffer is zero-filled).
  add(wa.x, uv01.xy, 0.0);
  add(wa.y, uv01.zw, 1.0);
  add(wa.z, uv23.xy, 2.0);
  add(wa.w, uv23.zw, 3.0);
  add(wb.x, uv45.xy, 4.0);
  add(wb.y, uv45.zw, 5.0);
  add(wb.z, uv67.xy, 6.0);
  add(wb.w, uv67.zw, 7.0);
  vec3 rgb = sum > 0.0 ? acc / sum : vec3(0.45);
  if (overlay_camera >= 0) {
    float w[8] = float[8](wa.x, wa.y, wa.z, wa.w, wb.x, wb.y, wb.z, wb.w);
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

// Scene meshes: vertex colours, one directional light (two-sided) plus ambient.
constexpr std::string_view kSceneVertex = R"(
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec3 albedo;
out vec3 n;
out vec3 c;
void main() {
  gl_Position = fvv_clip_from_world(fvv_camera, position);
  n = normal;
  c = albedo;
}
)";

constexpr std::string_view kSceneFragment = R"(#version 450 core
in vec3 n;
in vec3 c;
out vec4 color;
void main() {
  vec3 light = normalize(vec3(0.25, 0.15, 1.0));
  color = vec4(c * (0.35 + 0.65 * abs(dot(normalize(n), light))), 1.0);
}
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

// One free-viewpoint package placed in the scene: its model, weights and camera textures, and
// its own GPU buffers. A placement moves the package's whole world (the model and the cameras
// that textured it) rigidly, so projective texturing needs no change.
struct Actor {
  FvPackage package;
  CameraRig rig;  // as placed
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
  Eigen::Matrix3d place_R = Eigen::Matrix3d::Identity();  // scene_from_package
  std::vector<Camera> source_cameras;  // the package's cameras in its order, placed
  Eigen::Vector3d place_t = Eigen::Vector3d::Zero();
  Eigen::Vector3d root = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3f> positions;
  std::vector<Eigen::Vector2f> pixels, uvs;  // uvs: 8 per vertex, vertex-major
  std::vector<Eigen::Vector3f> joints;
  std::vector<std::uint8_t> weight_rows, weight_interleaved;
  gl::Buffer position_buffer, uv_buffer, weight_buffer, index_buffer, joint_buffer;
  gl::VertexArray actor_vao, joint_vao;
  gl::Texture2DArray texture_array;

  void place(std::vector<Eigen::Vector3f>* points) const {
    const Eigen::Matrix3f R = place_R.cast<float>();
    const Eigen::Vector3f t = place_t.cast<float>();
    for (auto& p : *points) p = R * p + t;
  }
};

// A static mesh of the virtual environment (an OBJ scene), Lambert-shaded with vertex colours.
struct SceneObject {
  gl::Buffer positions, normals, colors, indices;
  gl::VertexArray vao;
  int triangles = 0;
};

struct FreeViewpointRenderer::Impl {
  std::vector<std::unique_ptr<Actor>> actors;  // actors[0]: the package opened first
  std::vector<SceneObject> scene;
  std::unique_ptr<gl::Context> context;
  gl::Program actor, floor, shadow, points, lambert;
  gl::Buffer floor_buffer;
  gl::VertexArray floor_vao;
  std::optional<gl::CameraSet> view;
  std::optional<gl::Framebuffer> target, resolved;
  int frame = -1;

  Status load_actor(const fs::path& folder, const Eigen::Matrix3d& R, const Eigen::Vector3d& t);
  Status pose_actor(Actor& a, int index);
};

FreeViewpointRenderer::FreeViewpointRenderer() : impl_(std::make_unique<Impl>()) {}
FreeViewpointRenderer::~FreeViewpointRenderer() = default;

const FvPackage& FreeViewpointRenderer::package() const { return impl_->actors[0]->package; }
const CameraRig& FreeViewpointRenderer::cameras() const { return impl_->actors[0]->rig; }
int FreeViewpointRenderer::frame_count() const {
  return static_cast<int>(impl_->actors[0]->package.frames.size());
}
int FreeViewpointRenderer::frame() const { return impl_->frame; }
Eigen::Vector3d FreeViewpointRenderer::root() const { return impl_->actors[0]->root; }
int FreeViewpointRenderer::actor_count() const { return static_cast<int>(impl_->actors.size()); }
Eigen::Vector3d FreeViewpointRenderer::actor_root(int i) const {
  return impl_->actors.at(static_cast<std::size_t>(i))->root;
}

Status FreeViewpointRenderer::Impl::load_actor(const fs::path& folder, const Eigen::Matrix3d& R,
                                               const Eigen::Vector3d& t) {
  auto actor_ptr = std::make_unique<Actor>();
  Actor& m = *actor_ptr;
  m.place_R = R;
  m.place_t = t;
  FVV_ASSIGN_OR_RETURN(m.package, read_fv_package(folder));
  const int nc = static_cast<int>(m.package.cameras.size());
  if (nc > kMaxCameras) {
    return make_error(ErrorCode::kUnsupported, "{}: {} cameras; the renderer blends at most {}",
                      folder.string(), nc, kMaxCameras);
  }
  FVV_ASSIGN_OR_RETURN(m.rig, read_calibration(folder / "calibration.json"));
  for (Camera& c : m.rig.cameras) {  // the cameras move with the placed package
    const Eigen::Matrix3d cam_R = c.rotation() * R.transpose();
    FVV_TRY(c.set_pose(cam_R, c.translation() - cam_R * t));
  }
  std::vector<Camera>& sources = m.source_cameras;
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

  FVV_TRY(context->make_current());
  const std::size_t nv = static_cast<std::size_t>(m.package.vertices);
  FVV_ASSIGN_OR_RETURN(m.position_buffer, gl::Buffer::create(nv * sizeof(Eigen::Vector3f)));
  FVV_ASSIGN_OR_RETURN(m.weight_buffer, gl::Buffer::create(nv * kMaxCameras));
  FVV_ASSIGN_OR_RETURN(m.index_buffer,
                       gl::Buffer::create(std::span<const std::array<std::uint32_t, 3>>(m.triangles)));
  FVV_ASSIGN_OR_RETURN(m.actor_vao, gl::VertexArray::create());
  m.actor_vao.attribute(0, m.position_buffer, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  FVV_ASSIGN_OR_RETURN(m.uv_buffer, gl::Buffer::create(nv * kMaxCameras * sizeof(Eigen::Vector2f)));
  for (int k = 0; k < kMaxCameras / 2; ++k) {
    m.actor_vao.attribute(6 + k, m.uv_buffer, 4, GL_FLOAT, false, kMaxCameras * sizeof(Eigen::Vector2f),
                          2 * k * sizeof(Eigen::Vector2f));
  }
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
  FVV_ASSIGN_OR_RETURN(m.joint_buffer, gl::Buffer::create(body::kNumJoints * sizeof(Eigen::Vector3f)));
  FVV_ASSIGN_OR_RETURN(m.joint_vao, gl::VertexArray::create());
  m.joint_vao.attribute(0, m.joint_buffer, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  gl::SamplerOptions sampler;
  FVV_ASSIGN_OR_RETURN(m.texture_array, gl::Texture2DArray::create(tw, th, nc, GL_RGBA8, 1, sampler));
  FVV_TRY(pose_actor(m, 0));
  actors.push_back(std::move(actor_ptr));
  return {};
}

Result<std::unique_ptr<FreeViewpointRenderer>> FreeViewpointRenderer::open(const fs::path& folder) {
  std::unique_ptr<FreeViewpointRenderer> r(new FreeViewpointRenderer());
  Impl& m = *r->impl_;
  FVV_ASSIGN_OR_RETURN(m.context, gl::Context::create());
  FVV_ASSIGN_OR_RETURN(m.actor, gl::Program::create("fv actor", gl::vertex_source_with_camera(kActorVertex),
                                                    kActorFragment));
  FVV_ASSIGN_OR_RETURN(m.floor, gl::Program::create("fv floor", gl::vertex_source_with_camera(kFloorVertex),
                                                    kFloorFragment));
  FVV_ASSIGN_OR_RETURN(m.shadow, gl::Program::create("fv shadow", gl::vertex_source_with_camera(kShadowVertex),
                                                     kShadowFragment));
  FVV_ASSIGN_OR_RETURN(m.points, gl::Program::create("fv joints", gl::vertex_source_with_camera(kPointVertex),
                                                     kPointFragment));
  FVV_ASSIGN_OR_RETURN(m.lambert, gl::Program::create("fv scene", gl::vertex_source_with_camera(kSceneVertex),
                                                      kSceneFragment));
  const float s = 12.0f;
  const std::array<Eigen::Vector3f, 6> quad = {Eigen::Vector3f(-s, -s, 0), Eigen::Vector3f(s, -s, 0),
                                               Eigen::Vector3f(s, s, 0), Eigen::Vector3f(-s, -s, 0),
                                               Eigen::Vector3f(s, s, 0), Eigen::Vector3f(-s, s, 0)};
  FVV_ASSIGN_OR_RETURN(m.floor_buffer, gl::Buffer::create(std::span<const Eigen::Vector3f>(quad)));
  FVV_ASSIGN_OR_RETURN(m.floor_vao, gl::VertexArray::create());
  m.floor_vao.attribute(0, m.floor_buffer, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  m.actor.set(m.actor.uniform_location("textures"), 0);
  FVV_TRY(m.load_actor(folder, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero()));
  m.frame = 0;
  return r;
}

Status FreeViewpointRenderer::add_actor(const fs::path& folder, const Placement& placement) {
  const double h = placement.heading_deg * M_PI / 180.0;
  const Eigen::Matrix3d R = Eigen::AngleAxisd(h, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Vector3d t(placement.x, placement.y, 0);
  FVV_TRY(impl_->load_actor(folder, R, t));
  if (impl_->frame >= 0) {
    Actor& a = *impl_->actors.back();
    FVV_TRY(impl_->pose_actor(a, impl_->frame % static_cast<int>(a.package.frames.size())));
  }
  return {};
}

Status FreeViewpointRenderer::add_scene(const SceneMesh& mesh) {
  if (mesh.positions.empty() || mesh.triangles.empty() || mesh.normals.size() != mesh.positions.size() ||
      mesh.colors.size() != mesh.positions.size()) {
    return make_error(ErrorCode::kInvalidArgument, "scene mesh: needs positions, one normal and one "
                      "colour per position, and triangles");
  }
  for (const auto& t : mesh.triangles) {
    for (auto i : t) {
      if (i >= mesh.positions.size()) {
        return make_error(ErrorCode::kInvalidArgument, "scene mesh: triangle index {} of {} vertices", i,
                          mesh.positions.size());
      }
    }
  }
  Impl& m = *impl_;
  FVV_TRY(m.context->make_current());
  SceneObject o;
  FVV_ASSIGN_OR_RETURN(o.positions, gl::Buffer::create(std::span<const Eigen::Vector3f>(mesh.positions)));
  FVV_ASSIGN_OR_RETURN(o.normals, gl::Buffer::create(std::span<const Eigen::Vector3f>(mesh.normals)));
  FVV_ASSIGN_OR_RETURN(o.colors, gl::Buffer::create(std::span<const Eigen::Vector3f>(mesh.colors)));
  FVV_ASSIGN_OR_RETURN(o.indices,
                       gl::Buffer::create(std::span<const std::array<std::uint32_t, 3>>(mesh.triangles)));
  FVV_ASSIGN_OR_RETURN(o.vao, gl::VertexArray::create());
  o.vao.attribute(0, o.positions, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  o.vao.attribute(1, o.normals, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  o.vao.attribute(2, o.colors, 3, GL_FLOAT, false, sizeof(Eigen::Vector3f));
  o.vao.element_buffer(o.indices);
  o.triangles = static_cast<int>(mesh.triangles.size());
  m.scene.push_back(std::move(o));
  return {};
}

Status FreeViewpointRenderer::set_frame(int index) {
  if (index < 0 || index >= frame_count()) {
    return make_error(ErrorCode::kOutOfRange, "frame {} of {}", index, frame_count());
  }
  if (index == impl_->frame) return {};
  FVV_TRY(impl_->context->make_current());
  for (auto& a : impl_->actors) {
    // Every other actor loops through its own take.
    FVV_TRY(impl_->pose_actor(*a, index % static_cast<int>(a->package.frames.size())));
  }
  impl_->frame = index;
  return {};
}

Status FreeViewpointRenderer::Impl::pose_actor(Actor& m, int index) {
  if (index == m.frame) return {};
  const FvPackageFrame& f = m.package.frames[static_cast<std::size_t>(index)];
  body::SegmentTransforms transforms;
  m.model->segment_transforms(f.params, &transforms);
  m.model->posed_vertices(transforms, &m.positions);
  m.place(&m.positions);
  FVV_TRY(m.position_buffer.write(0, std::span<const Eigen::Vector3f>(m.positions)));
  {
    // Texture coordinates of every vertex in every source camera: the pixel centre convention
    // of the camera's clip matrix, (u + 0.5) / width. A vertex behind a camera gets (-1, -1); it
    // has no weight there, and no visible triangle interpolates towards it.
    const std::size_t n = m.positions.size();
    m.uvs.assign(n * kMaxCameras, Eigen::Vector2f(-1, -1));
    m.pixels.resize(n);
    for (std::size_t c = 0; c < m.source_cameras.size(); ++c) {
      const Camera& cam = m.source_cameras[c];
      cam.project_batch(m.positions, m.pixels);
      const float sx = 1.0f / static_cast<float>(cam.width()), sy = 1.0f / static_cast<float>(cam.height());
      for (std::size_t v = 0; v < n; ++v) {
        const Eigen::Vector2f& p = m.pixels[v];
        if (std::isfinite(p.x()) && std::isfinite(p.y())) {
          m.uvs[v * kMaxCameras + c] = {(p.x() + 0.5f) * sx, (p.y() + 0.5f) * sy};
        }
      }
    }
    FVV_TRY(m.uv_buffer.write(0, std::span<const Eigen::Vector2f>(m.uvs)));
  }
  body::SegmentTransforms shadow_transforms;
  m.shadow_model->segment_transforms(f.params, &shadow_transforms);
  m.shadow_model->posed_vertices(shadow_transforms, &m.shadow_positions);
  m.place(&m.shadow_positions);
  FVV_TRY(m.shadow_position_buffer.write(0, std::span<const Eigen::Vector3f>(m.shadow_positions)));
  body::JointPositions joints;
  m.model->joint_positions(transforms, &joints);
  m.root = m.place_R * joints[0] + m.place_t;
  m.joints.clear();
  for (const auto& j : joints) m.joints.push_back(j.cast<float>());
  m.place(&m.joints);
  FVV_TRY(m.joint_buffer.write(0, std::span<const Eigen::Vector3f>(m.joints)));

  const int nc = static_cast<int>(m.package.cameras.size());
  const std::size_t nv = static_cast<std::size_t>(m.package.vertices);
  FVV_TRY(read_package_weights(*m.weights, f.trigger, nv * static_cast<std::size_t>(nc), &m.weight_rows));
  m.weight_interleaved.assign(nv * kMaxCameras, 0);
  for (int c = 0; c < nc; ++c) {
    for (std::size_t v = 0; v < nv; ++v) {
      m.weight_interleaved[v * kMaxCameras + c] = m.weight_rows[c * nv + v];
    }
  }
  FVV_TRY(m.weight_buffer.write(0, std::span<const std::uint8_t>(m.weight_interleaved)));
  for (int c = 0; c < nc; ++c) {
    FVV_ASSIGN_OR_RETURN(Image tex, read_package_texture(*m.textures[c], f.trigger));
    FVV_TRY(m.texture_array.upload_layer(c, tex));
  }
  m.frame = index;
  return {};
}

Result<Image> FreeViewpointRenderer::render(const Camera& view, const RenderSettings& settings) {
  Image image;
  FVV_TRY(render_into(view, settings, &image));
  return image;
}

Status FreeViewpointRenderer::render_into(const Camera& view, const RenderSettings& settings,
                                          Image* out) {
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
      for (const auto& a : m.actors) {
        a->shadow_vao.bind();
        glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(3 * a->shadow_triangles.size()), GL_UNSIGNED_INT,
                       nullptr);
      }
      glDisable(GL_STENCIL_TEST);
      glDepthMask(GL_TRUE);
      glDisable(GL_BLEND);
    }
  }
  if (!m.scene.empty()) {
    // Two-sided: OBJ files in the wild do not all wind their faces the same way.
    glDisable(GL_CULL_FACE);
    m.lambert.use();
    for (const SceneObject& o : m.scene) {
      o.vao.bind();
      glDrawElements(GL_TRIANGLES, 3 * o.triangles, GL_UNSIGNED_INT, nullptr);
    }
  }
  if (settings.actor) {
    glEnable(GL_CULL_FACE);
    glCullFace(GL_BACK);
    m.actor.use();
    for (const auto& a : m.actors) {
      const int nc = static_cast<int>(a->package.cameras.size());
      m.actor.set(m.actor.uniform_location("overlay_camera"),
                  settings.weight_overlay_camera < nc ? settings.weight_overlay_camera : -1);
      a->texture_array.bind(0);
      a->actor_vao.bind();
      glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(3 * a->triangles.size()), GL_UNSIGNED_INT, nullptr);
    }
  }
  if (settings.skeleton) {
    glDisable(GL_DEPTH_TEST);
    glEnable(GL_PROGRAM_POINT_SIZE);
    m.points.use();
    for (const auto& a : m.actors) {
      a->joint_vao.bind();
      glDrawArrays(GL_POINTS, 0, static_cast<GLsizei>(a->joints.size()));
    }
  }
  FVV_TRY(gl::check_gl_error("free-viewpoint render"));
  if (m.resolved) {
    FVV_TRY(m.target->resolve_to(*m.resolved));
    return m.resolved->read_rgb8_into(out);
  }
  return m.target->read_rgb8_into(out);
}

namespace {

// "SESSION[@X,Y[,HEADING_DEG]]": a package and where its actor stands.
Result<std::pair<fs::path, Placement>> parse_placed(const std::string& s) {
  Placement p;
  // A folder whose name holds an '@' is that folder, at the origin.
  std::error_code ec;
  const auto at = fs::is_directory(s, ec) ? std::string::npos : s.rfind('@');
  fs::path folder = s.substr(0, at);
  if (at != std::string::npos) {
    const std::string where = s.substr(at + 1);
    // Two or three finite numbers separated by commas, nothing else ("1,2x" is not 1,2).
    std::vector<double> v;
    bool whole = true;
    for (std::size_t start = 0; whole && start <= where.size();) {
      const std::size_t comma = std::min(where.find(',', start), where.size());
      const std::string part = where.substr(start, comma - start);
      char* end = nullptr;
      const double x = std::strtod(part.c_str(), &end);
      whole = !part.empty() && end == part.c_str() + part.size() && std::isfinite(x);
      v.push_back(x);
      start = comma + 1;
    }
    if (whole && (v.size() == 2 || v.size() == 3)) {
      p.x = v[0];
      p.y = v[1];
      if (v.size() == 3) p.heading_deg = v[2];
    }
    if (!whole || (v.size() != 2 && v.size() != 3)) {
      return make_error(ErrorCode::kInvalidArgument,
                        "--add {}: expected SESSION@X,Y or SESSION@X,Y,HEADING_DEG (metres, "
                        "degrees; for a folder whose name holds '@', add '@0,0')", s);
    }
  }
  if (!fs::exists(folder / "package.json")) folder /= "texture";
  return std::pair{folder, p};
}

}  // namespace

Status add_composite(FreeViewpointRenderer& renderer, const std::vector<std::string>& add,
                     const fs::path& scene, bool z_up, double scale) {
  for (const std::string& s : add) {
    FVV_ASSIGN_OR_RETURN(auto placed, parse_placed(s));
    FVV_TRY(renderer.add_actor(placed.first, placed.second));
  }
  if (!scene.empty()) {
    FVV_ASSIGN_OR_RETURN(SceneMesh mesh, load_obj_scene(scene, !z_up, scale));
    FVV_TRY(renderer.add_scene(mesh));
  }
  return {};
}

void FreeViewpointRenderer::release_context() { impl_->context->release_current(); }

Result<SceneMesh> load_obj_scene(const fs::path& path, bool y_up, double scale) {
  tinyobj::ObjReaderConfig config;
  config.triangulate = true;
  config.vertex_color = false;
  config.mtl_search_path = path.parent_path().string();
  tinyobj::ObjReader reader;
  if (!reader.ParseFromFile(path.string(), config)) {
    return make_error(reader.Error().empty() ? ErrorCode::kNotFound : ErrorCode::kParse, "{}: {}",
                      path.string(), reader.Error().empty() ? "cannot read the OBJ file" : reader.Error());
  }
  if (!(scale > 0 && std::isfinite(scale))) {
    return make_error(ErrorCode::kInvalidArgument, "scene scale must be > 0 (got {})", scale);
  }
  const auto& attrib = reader.GetAttrib();
  const auto& materials = reader.GetMaterials();
  SceneMesh out;
  auto to_world = [&](float x, float y, float z) {
    // OBJ files from most tools are +Y up; fvv's world is +Z up.
    return y_up ? Eigen::Vector3f(x, -z, y) : Eigen::Vector3f(x, y, z);
  };
  for (const auto& shape : reader.GetShapes()) {
    const auto& mesh = shape.mesh;
    std::size_t offset = 0;
    for (std::size_t f = 0; f < mesh.num_face_vertices.size(); ++f) {
      const int fv = mesh.num_face_vertices[f];
      if (fv != 3) {
        offset += static_cast<std::size_t>(fv);
        continue;
      }
      Eigen::Vector3f albedo(0.7f, 0.7f, 0.7f);
      const int mat = f < mesh.material_ids.size() ? mesh.material_ids[f] : -1;
      if (mat >= 0 && static_cast<std::size_t>(mat) < materials.size()) {
        albedo = {materials[mat].diffuse[0], materials[mat].diffuse[1], materials[mat].diffuse[2]};
      }
      std::array<Eigen::Vector3f, 3> p;
      for (int k = 0; k < 3; ++k) {
        const tinyobj::index_t idx = mesh.indices[offset + k];
        if (idx.vertex_index < 0 || 3 * static_cast<std::size_t>(idx.vertex_index) + 2 >= attrib.vertices.size()) {
          return make_error(ErrorCode::kParse, "{}: shape '{}': a vertex index out of range", path.string(),
                            shape.name);
        }
        const float* v = &attrib.vertices[3 * static_cast<std::size_t>(idx.vertex_index)];
        p[k] = static_cast<float>(scale) * to_world(v[0], v[1], v[2]);
      }
      // Flat normals from the geometry (counter-clockwise from outside, as OBJ files are).
      Eigen::Vector3f n = (p[1] - p[0]).cross(p[2] - p[0]);
      if (n.norm() < 1e-12f) {
        offset += 3;
        continue;
      }
      n.normalize();
      const auto base = static_cast<std::uint32_t>(out.positions.size());
      for (int k = 0; k < 3; ++k) {
        out.positions.push_back(p[k]);
        out.normals.push_back(n);
        out.colors.push_back(albedo);
      }
      out.triangles.push_back({base, base + 1, base + 2});
      offset += 3;
    }
  }
  if (out.triangles.empty()) {
    return make_error(ErrorCode::kParse, "{}: no triangles in the OBJ file", path.string());
  }
  return out;
}

Result<Camera> look_at(const std::string& id, int width, int height, double vertical_fov_deg,
                       const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d d = target - eye;
  if (d.norm() < 1e-9) return make_error(ErrorCode::kInvalidArgument, "eye and target coincide");
  const Eigen::Vector3d z = d.normalized();
  Eigen::Vector3d xr = z.cross(Eigen::Vector3d::UnitZ());
  // Straight down (or up) the world's up gives no image up: the world's +Y is up in the image
  // instead (a top view with +X to the right when looking down).
  if (xr.norm() < 1e-6) xr = z.cross(Eigen::Vector3d::UnitY());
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
