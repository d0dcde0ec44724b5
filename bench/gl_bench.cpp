// GL toolkit benchmarks (fvv_gl): what the tracker and the simulated studio pay per render on
// the machine's GL driver (llvmpipe here: numbers scale with LP_NUM_THREADS and the CPU).
//   BM_GlSilhouettes8Views:   8 silhouettes of the posed body at 320x240, one atlas, readback
//                             into BitMasks (arg: mesh resolution x100).
//   BM_GlTrackerEnergy8Views: one tracker energy evaluation: pose the model, upload the
//                             positions, render the 8 silhouettes, XOR against observed masks.
//   BM_GlColor:               one Lambert-shaded colour image with readback (arg: width).
//   BM_GlDepth320x240:        one depth map with readback.
// Results and the machine they ran on: docs/gl.md.
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <random>
#include <vector>

#include "core/body_model.h"
#include "core/gl/camera_projection.h"
#include "core/gl/context.h"
#include "core/gl/mesh_renderer.h"

namespace {

using namespace fvv;
using namespace fvv::gl;

// One context for the whole run, on the benchmark thread; nullptr (and the reason printed once)
// when none can be had.
Context* shared_context() {
  static std::unique_ptr<Context> context = [] {
    auto made = Context::create();
    if (!made.ok()) {
      std::fprintf(stderr, "gl_bench: %s\n", made.error().message.c_str());
      return std::unique_ptr<Context>();
    }
    const ContextInfo& info = made.value()->info();
    std::fprintf(stderr, "gl_bench: GL_RENDERER %s, GL_VERSION %s, EGL %s\n",
                 info.gl_renderer.c_str(), info.gl_version.c_str(), info.platform.c_str());
    return std::move(made).value();
  }();
  return context.get();
}

Camera look_at(int i, int width, int height, double focal_px, const Eigen::Vector3d& center,
               const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - center).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x.transpose();
  R.row(1) = y.transpose();
  R.row(2) = z.transpose();
  const Intrinsics k{focal_px, focal_px, 0.5 * (width - 1), 0.5 * (height - 1)};
  return Camera::create("cam" + std::to_string(i), width, height, k,
                        *Distortion::opencv({-0.2, 0.05, 0.0, 0.0, 0.0}), R, -R * center)
      .value();
}

// A ring of n cameras at 3.2 m around the actor, the actor filling about 70 % of the height.
std::vector<Camera> ring(int n, int width, int height) {
  std::vector<Camera> cameras;
  for (int i = 0; i < n; ++i) {
    const double a = 2.0 * M_PI * i / n;
    cameras.push_back(look_at(i, width, height, 1.25 * height,
                              {3.2 * std::cos(a), 3.2 * std::sin(a), 1.2}, {0.0, 0.0, 0.9}));
  }
  return cameras;
}

std::vector<body::Pose> random_poses(const body::BodyModel& m, int n) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-0.3, 0.3);
  std::vector<body::Pose> poses(static_cast<std::size_t>(n), m.default_pose());
  for (auto& p : poses) {
    for (int i = body::param::kRootRz; i < body::param::kLArm; ++i) p[i] += u(rng);
    for (int l = 0; l < body::kNumLimbs; ++l) {
      const int o = body::BodyModel::limb_param_offset(l);
      for (int k = 0; k < 3; ++k) p[o + k] += u(rng) * 0.3;
    }
  }
  return poses;
}

struct Scene {
  body::BodyModel model = body::BodyModel::generic();
  body::Mesh mesh;
  GpuMesh gpu_mesh;
  CameraSet cameras;
  MeshRenderer renderer;
};

// Builds the scene or reports why not through `state` (nullptr then).
std::unique_ptr<Scene> make_scene(benchmark::State& state, double resolution,
                                  const std::vector<Camera>& cameras, bool normals) {
  if (shared_context() == nullptr) {
    state.SkipWithError("no GL context (see stderr)");
    return nullptr;
  }
  auto scene = std::make_unique<Scene>();
  scene->model = body::BodyModel::generic({resolution});
  scene->mesh = scene->model.posed_mesh(scene->model.default_pose());
  auto mesh = GpuMesh::from_body_mesh(scene->mesh, normals);
  auto set = CameraSet::create(cameras);
  auto renderer = MeshRenderer::create();
  if (!mesh.ok() || !set.ok() || !renderer.ok()) {
    state.SkipWithError("GL setup failed");
    return nullptr;
  }
  scene->gpu_mesh = std::move(mesh).value();
  scene->cameras = std::move(set).value();
  scene->renderer = std::move(renderer).value();
  return scene;
}

void BM_GlSilhouettes8Views(benchmark::State& state) {
  auto scene = make_scene(state, state.range(0) / 100.0, ring(8, 320, 240), false);
  if (!scene) return;
  std::vector<BitMask> masks;
  for (auto _ : state) {
    if (!scene->renderer.render_silhouettes(scene->gpu_mesh, scene->cameras, &masks).ok()) {
      state.SkipWithError("render failed");
      return;
    }
    benchmark::DoNotOptimize(masks.data());
  }
  state.SetItemsProcessed(state.iterations());  // 8-view renders
  state.counters["views_per_s"] = benchmark::Counter(8.0 * static_cast<double>(state.iterations()),
                                                     benchmark::Counter::kIsRate);
  state.counters["triangles"] = scene->gpu_mesh.triangle_count();
}
BENCHMARK(BM_GlSilhouettes8Views)->Arg(100)->Arg(35)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_GlTrackerEnergy8Views(benchmark::State& state) {
  auto scene = make_scene(state, state.range(0) / 100.0, ring(8, 320, 240), false);
  if (!scene) return;
  // "Observed" silhouettes: the default pose.
  std::vector<BitMask> observed, masks;
  if (!scene->renderer.render_silhouettes(scene->gpu_mesh, scene->cameras, &observed).ok()) {
    state.SkipWithError("render failed");
    return;
  }
  const auto poses = random_poses(scene->model, 64);
  body::SegmentTransforms transforms;
  std::vector<Eigen::Vector3f> vertices;
  std::size_t i = 0, energy = 0;
  for (auto _ : state) {
    scene->model.segment_transforms(poses[i++ & 63], &transforms);
    scene->model.posed_vertices(transforms, &vertices);
    if (!scene->gpu_mesh.update_positions(vertices).ok() ||
        !scene->renderer.render_silhouettes(scene->gpu_mesh, scene->cameras, &masks).ok()) {
      state.SkipWithError("render failed");
      return;
    }
    energy += xor_count_sum(std::span<const BitMask>(masks), std::span<const BitMask>(observed));
  }
  benchmark::DoNotOptimize(energy);
  state.SetItemsProcessed(state.iterations());  // energy evaluations
  state.counters["triangles"] = scene->gpu_mesh.triangle_count();
}
BENCHMARK(BM_GlTrackerEnergy8Views)
    ->Arg(100)
    ->Arg(35)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_GlColor(benchmark::State& state) {
  const int width = static_cast<int>(state.range(0));
  auto scene = make_scene(state, 1.0, ring(1, width, width * 3 / 4), true);
  if (!scene) return;
  const ShadingOptions shading;
  for (auto _ : state) {
    auto image = scene->renderer.render_color(scene->gpu_mesh, scene->cameras, 0, shading);
    if (!image.ok()) {
      state.SkipWithError("render failed");
      return;
    }
    benchmark::DoNotOptimize(image->data.data());
  }
  state.SetItemsProcessed(state.iterations());  // frames
  state.counters["triangles"] = scene->gpu_mesh.triangle_count();
}
BENCHMARK(BM_GlColor)->Arg(640)->Arg(1280)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_GlDepth320x240(benchmark::State& state) {
  auto scene = make_scene(state, 1.0, ring(1, 320, 240), false);
  if (!scene) return;
  for (auto _ : state) {
    auto depth = scene->renderer.render_depth(scene->gpu_mesh, scene->cameras, 0);
    if (!depth.ok()) {
      state.SkipWithError("render failed");
      return;
    }
    benchmark::DoNotOptimize(depth->data);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_GlDepth320x240)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
