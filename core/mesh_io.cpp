#include "core/mesh_io.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <numeric>
#include <sstream>

#include <opencv2/imgproc.hpp>

// TinyGLTF is built as a library by Debian (libtinygltf.so); no implementation macros here.
#include <tiny_gltf.h>

#include "core/atomic_file.h"
#include "core/srgb.h"

namespace fvv::body {
namespace {

std::vector<Eigen::Vector3f> vertex_normals(const std::vector<Eigen::Vector3f>& v,
                                            const std::vector<std::array<uint32_t, 3>>& tris) {
  std::vector<Eigen::Vector3f> n(v.size(), Eigen::Vector3f::Zero());
  for (const auto& t : tris) {
    // Area-weighted face normal.
    const Eigen::Vector3f fn = (v[t[1]] - v[t[0]]).cross(v[t[2]] - v[t[0]]);
    for (uint32_t i : t) n[i] += fn;
  }
  for (auto& x : n) {
    const float len = x.norm();
    x = len > 0 ? Eigen::Vector3f(x / len) : Eigen::Vector3f::UnitZ();
  }
  return n;
}

Status io_error(const std::filesystem::path& path, const char* what) {
  return make_error(ErrorCode::kIo, "{}: cannot {}: {}", path.string(), what,
                    std::strerror(errno));
}

// Appends raw bytes to the single glTF buffer, 4-byte aligned, and returns a buffer view index.
int add_view(tinygltf::Model* m, const void* data, size_t bytes, int target) {
  auto& buf = m->buffers[0].data;
  while (buf.size() % 4) buf.push_back(0);
  const size_t offset = buf.size();
  const auto* p = static_cast<const unsigned char*>(data);
  buf.insert(buf.end(), p, p + bytes);
  tinygltf::BufferView view;
  view.buffer = 0;
  view.byteOffset = offset;
  view.byteLength = bytes;
  if (target) view.target = target;
  m->bufferViews.push_back(view);
  return static_cast<int>(m->bufferViews.size()) - 1;
}

int add_accessor(tinygltf::Model* m, int view, int component, size_t count, int type,
                 std::vector<double> min = {}, std::vector<double> max = {}) {
  tinygltf::Accessor a;
  a.bufferView = view;
  a.componentType = component;
  a.count = count;
  a.type = type;
  a.minValues = std::move(min);
  a.maxValues = std::move(max);
  m->accessors.push_back(a);
  return static_cast<int>(m->accessors.size()) - 1;
}

std::vector<double> quat_xyzw(const Eigen::Matrix3d& R) {
  Eigen::Quaterniond q(R);
  q.normalize();
  return {q.x(), q.y(), q.z(), q.w()};
}

}  // namespace

std::array<float, 3> segment_color(int s) {
  constexpr std::array<float, 3> skin = {0.80f, 0.58f, 0.46f};
  constexpr std::array<float, 3> shirt = {0.20f, 0.36f, 0.62f};
  constexpr std::array<float, 3> trousers = {0.22f, 0.22f, 0.25f};
  constexpr std::array<float, 3> shoes = {0.45f, 0.28f, 0.16f};
  switch (s) {
    case seg::kHead: case seg::kLForearm: case seg::kRForearm: case seg::kLHand:
    case seg::kRHand:
      return skin;
    case seg::kLowerTrunk: case seg::kUpperTrunk: case seg::kLUpperArm: case seg::kRUpperArm:
      return shirt;
    case seg::kLFoot: case seg::kRFoot:
      return shoes;
    default:
      return trousers;
  }
}

Status write_obj(const Mesh& mesh, const std::filesystem::path& path) {
  std::ofstream out(path);
  if (!out) return io_error(path, "open for writing");
  out << "# fvv body model, metres, +Z up\n";
  const auto normals = vertex_normals(mesh.vertices, mesh.triangles);
  char line[128];
  for (const auto& v : mesh.vertices) {
    std::snprintf(line, sizeof line, "v %.6f %.6f %.6f\n", v.x(), v.y(), v.z());
    out << line;
  }
  for (const auto& n : normals) {
    std::snprintf(line, sizeof line, "vn %.5f %.5f %.5f\n", n.x(), n.y(), n.z());
    out << line;
  }
  int group = -1;
  for (const auto& t : mesh.triangles) {
    if (!mesh.vertex_segment.empty() && mesh.vertex_segment[t[0]] != group) {
      group = mesh.vertex_segment[t[0]];
      out << "g " << segment_name(group) << "\n";
    }
    out << "f " << t[0] + 1 << "//" << t[0] + 1 << ' ' << t[1] + 1 << "//" << t[1] + 1 << ' '
        << t[2] + 1 << "//" << t[2] + 1 << '\n';
  }
  out.flush();
  if (!out) return io_error(path, "write");
  return {};
}

Result<bool> gltf_is_binary(const std::filesystem::path& path) {
  const std::string ext = lowercase_extension(path);
  if (ext == ".glb") return true;
  if (ext == ".gltf") return false;
  return make_error(ErrorCode::kInvalidArgument,
                    "{}: a glTF file is named .glb (binary) or .gltf (JSON with the buffer inside)",
                    path.string());
}

Status write_gltf(const BodyModel& model, std::span<const Pose> poses, double fps,
                  const std::filesystem::path& path,
                  std::span<const std::array<float, 3>> vertex_colors) {
  if (poses.empty()) return make_error(ErrorCode::kInvalidArgument, "no poses to write");
  FVV_ASSIGN_OR_RETURN(const bool binary, gltf_is_binary(path));
  if (!vertex_colors.empty() &&
      vertex_colors.size() != static_cast<std::size_t>(model.num_vertices())) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{} vertex colours for a model of {} vertices (a package of another model?)",
                      vertex_colors.size(), model.num_vertices());
  }
  if (poses.size() > 1 && !(fps > 0)) {
    return make_error(ErrorCode::kInvalidArgument, "animation needs fps > 0, got {}", fps);
  }
  tinygltf::Model m;
  m.asset.version = "2.0";
  m.asset.generator = "fvv";
  m.buffers.resize(1);

  std::vector<SegmentTransforms> transforms(poses.size());
  for (size_t k = 0; k < poses.size(); ++k) model.segment_transforms(poses[k], &transforms[k]);
  // Local transform of segment s in its parent's frame at frame k.
  auto local = [&](size_t k, int s) {
    const RigidTransform& T = transforms[k][s];
    const int p = segment_parent(s);
    if (p < 0) return T;
    const RigidTransform& P = transforms[k][p];
    return RigidTransform{P.R.transpose() * T.R, P.R.transpose() * (T.t - P.t)};
  };

  // Root node: fvv world (+Z up) into glTF (+Y up): -90 degrees about X.
  tinygltf::Node root;
  root.name = "fvv_world";
  root.rotation = {-std::sqrt(0.5), 0, 0, std::sqrt(0.5)};
  m.nodes.push_back(root);
  const int node_base = 1;

  std::size_t vertex_base = 0;
  for (int s = 0; s < kNumSegments; ++s) {
    const Mesh& mesh = model.segment_mesh(s);
    const auto normals = vertex_normals(mesh.vertices, mesh.triangles);
    int colors = -1;
    if (!vertex_colors.empty()) {
      const auto* first = vertex_colors.data() + vertex_base;
      const int view = add_view(&m, first, mesh.vertices.size() * 12, TINYGLTF_TARGET_ARRAY_BUFFER);
      colors = add_accessor(&m, view, TINYGLTF_COMPONENT_TYPE_FLOAT, mesh.vertices.size(),
                            TINYGLTF_TYPE_VEC3);
    }
    vertex_base += mesh.vertices.size();
    std::vector<double> lo(3, 1e30), hi(3, -1e30);
    for (const auto& v : mesh.vertices) {
      for (int i = 0; i < 3; ++i) {
        lo[i] = std::min<double>(lo[i], v[i]);
        hi[i] = std::max<double>(hi[i], v[i]);
      }
    }
    const int pos_view = add_view(&m, mesh.vertices.data(), mesh.vertices.size() * 12,
                                  TINYGLTF_TARGET_ARRAY_BUFFER);
    const int pos = add_accessor(&m, pos_view, TINYGLTF_COMPONENT_TYPE_FLOAT,
                                 mesh.vertices.size(), TINYGLTF_TYPE_VEC3, lo, hi);
    const int nrm_view =
        add_view(&m, normals.data(), normals.size() * 12, TINYGLTF_TARGET_ARRAY_BUFFER);
    const int nrm = add_accessor(&m, nrm_view, TINYGLTF_COMPONENT_TYPE_FLOAT, normals.size(),
                                 TINYGLTF_TYPE_VEC3);
    const int idx_view = add_view(&m, mesh.triangles.data(), mesh.triangles.size() * 12,
                                  TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER);
    const int idx = add_accessor(&m, idx_view, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT,
                                 mesh.triangles.size() * 3, TINYGLTF_TYPE_SCALAR);

    tinygltf::Material mat;
    mat.name = std::string(segment_name(s));
    const auto c = colors >= 0 ? std::array<float, 3>{1, 1, 1} : segment_color(s);
    mat.pbrMetallicRoughness.baseColorFactor = {c[0], c[1], c[2], 1.0};
    mat.pbrMetallicRoughness.metallicFactor = 0.0;
    mat.pbrMetallicRoughness.roughnessFactor = 0.8;
    m.materials.push_back(mat);

    tinygltf::Primitive prim;
    prim.attributes["POSITION"] = pos;
    prim.attributes["NORMAL"] = nrm;
    if (colors >= 0) prim.attributes["COLOR_0"] = colors;
    prim.indices = idx;
    prim.material = s;
    prim.mode = TINYGLTF_MODE_TRIANGLES;
    tinygltf::Mesh gm;
    gm.name = std::string(segment_name(s));
    gm.primitives.push_back(prim);
    m.meshes.push_back(gm);

    tinygltf::Node node;
    node.name = std::string(segment_name(s));
    node.mesh = s;
    const RigidTransform L = local(0, s);
    node.translation = {L.t.x(), L.t.y(), L.t.z()};
    node.rotation = quat_xyzw(L.R);
    m.nodes.push_back(node);
  }
  for (int s = 0; s < kNumSegments; ++s) {
    const int p = segment_parent(s);
    m.nodes[p < 0 ? 0 : node_base + p].children.push_back(node_base + s);
  }
  tinygltf::Scene scene;
  scene.name = "fvv";
  scene.nodes = {0};
  m.scenes.push_back(scene);
  m.defaultScene = 0;

  if (poses.size() > 1) {
    tinygltf::Animation anim;
    anim.name = "motion";
    std::vector<float> times(poses.size());
    for (size_t k = 0; k < poses.size(); ++k) times[k] = static_cast<float>(k / fps);
    const int time_view = add_view(&m, times.data(), times.size() * 4, 0);
    const int time_acc = add_accessor(&m, time_view, TINYGLTF_COMPONENT_TYPE_FLOAT, times.size(),
                                      TINYGLTF_TYPE_SCALAR, {times.front()}, {times.back()});
    auto add_channel = [&](int s, const std::vector<float>& values, int type, const char* target) {
      const int view = add_view(&m, values.data(), values.size() * 4, 0);
      const int acc = add_accessor(&m, view, TINYGLTF_COMPONENT_TYPE_FLOAT, poses.size(), type);
      tinygltf::AnimationSampler sampler;
      sampler.input = time_acc;
      sampler.output = acc;
      sampler.interpolation = "LINEAR";
      anim.samplers.push_back(sampler);
      tinygltf::AnimationChannel ch;
      ch.sampler = static_cast<int>(anim.samplers.size()) - 1;
      ch.target_node = node_base + s;
      ch.target_path = target;
      anim.channels.push_back(ch);
    };
    for (int s = 0; s < kNumSegments; ++s) {
      std::vector<float> rot, trans;
      Eigen::Quaterniond prev(1, 0, 0, 0);
      for (size_t k = 0; k < poses.size(); ++k) {
        const RigidTransform L = local(k, s);
        Eigen::Quaterniond q(L.R);
        q.normalize();
        if (q.dot(prev) < 0) q.coeffs() = -q.coeffs();  // shortest-path interpolation
        prev = q;
        rot.insert(rot.end(), {float(q.x()), float(q.y()), float(q.z()), float(q.w())});
        trans.insert(trans.end(), {float(L.t.x()), float(L.t.y()), float(L.t.z())});
      }
      add_channel(s, rot, TINYGLTF_TYPE_VEC4, "rotation");
      if (s == seg::kPelvis) add_channel(s, trans, TINYGLTF_TYPE_VEC3, "translation");
    }
    m.animations.push_back(anim);
  }

  // Serialized into memory and written through write_file_atomically: tinygltf's own file
  // writer reports success for a .glb it could not open or write (its stream writes are not
  // checked), and a failed write must not leave half a file where a good one was.
  tinygltf::TinyGLTF writer;
  std::ostringstream bytes;
  if (!writer.WriteGltfSceneToStream(&m, bytes, /*prettyPrint=*/!binary, binary)) {
    return make_error(ErrorCode::kInternal, "{}: tinygltf could not serialize the model",
                      path.string());
  }
  return write_file_atomically(path, bytes.view());
}

cv::Mat render_preview(const BodyModel& model, const Pose& pose, int width, int height,
                       std::span<const std::array<float, 3>> vertex_colors) {
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(236, 236, 236));
  const Mesh mesh = model.posed_mesh(pose);
  const Eigen::Vector3f light = Eigen::Vector3f(0.3f, -0.6f, 0.75f).normalized();
  // Two views: front (looking along +Y at the actor's front, i.e. camera at -Y... the actor
  // faces +Y so the camera stands at +Y looking back) and side (camera at +X).
  struct View {
    Eigen::Vector3f right, up, toward_camera;
    int x0;
  };
  const int half = width / 2;
  const std::array<View, 2> views = {{{{-1, 0, 0}, {0, 0, 1}, {0, 1, 0}, 0},
                                      {{0, 1, 0}, {0, 0, 1}, {1, 0, 0}, half}}};
  float zmin = 1e9f, zmax = -1e9f;
  for (const auto& v : mesh.vertices) {
    zmin = std::min(zmin, v.z());
    zmax = std::max(zmax, v.z());
  }
  const float scale = 0.9f * height / std::max(zmax - zmin, 1e-3f);
  const Eigen::Vector3f centre(static_cast<float>(pose[param::kRootTx]),
                               static_cast<float>(pose[param::kRootTy]), 0.5f * (zmin + zmax));
  for (const View& view : views) {
    std::vector<std::pair<float, size_t>> order;
    order.reserve(mesh.triangles.size());
    for (size_t i = 0; i < mesh.triangles.size(); ++i) {
      const auto& t = mesh.triangles[i];
      const Eigen::Vector3f n =
          (mesh.vertices[t[1]] - mesh.vertices[t[0]]).cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
      if (n.dot(view.toward_camera) <= 0) continue;  // back face
      const float depth = (mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]])
                              .dot(view.toward_camera);
      order.emplace_back(depth, i);
    }
    std::sort(order.begin(), order.end());  // far to near (painter's algorithm)
    for (const auto& [depth, i] : order) {
      const auto& t = mesh.triangles[i];
      cv::Point pts[3];
      for (int k = 0; k < 3; ++k) {
        const Eigen::Vector3f p = mesh.vertices[t[k]] - centre;
        pts[k] = cv::Point(static_cast<int>(std::lround(view.x0 + half / 2 + scale * p.dot(view.right))),
                           static_cast<int>(std::lround(height / 2 - scale * p.dot(view.up))));
      }
      const Eigen::Vector3f n = (mesh.vertices[t[1]] - mesh.vertices[t[0]])
                                    .cross(mesh.vertices[t[2]] - mesh.vertices[t[0]])
                                    .normalized();
      const float shade = 0.35f + 0.65f * std::max(0.0f, n.dot(light));
      cv::Scalar bgr;
      if (vertex_colors.size() == mesh.vertices.size()) {
        // Linear light in, sRGB out (the display's encoding).
        auto encode = [](float v) { return 255.0 * srgb_encode(std::clamp(v, 0.0f, 1.0f)); };
        std::array<float, 3> c{0, 0, 0};
        for (int k = 0; k < 3; ++k) {
          for (int ch = 0; ch < 3; ++ch) c[ch] += vertex_colors[t[k]][ch] / 3.0f;
        }
        bgr = cv::Scalar(encode(c[2] * shade), encode(c[1] * shade), encode(c[0] * shade));
      } else {
        const auto c = segment_color(mesh.vertex_segment[t[0]]);
        bgr = cv::Scalar(255 * c[2] * shade, 255 * c[1] * shade, 255 * c[0] * shade);
      }
      cv::fillConvexPoly(img, pts, 3, bgr, cv::LINE_AA);
    }
  }
  return img;
}

}  // namespace fvv::body
