// Body model benchmarks: forward kinematics of joints, and posing every vertex of the model.
#include <random>

#include <benchmark/benchmark.h>

#include "core/body_model.h"
#include "core/camera.h"

namespace {

using namespace fvv::body;

std::vector<Pose> random_poses(const BodyModel& m, int n) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-0.4, 0.4);
  std::vector<Pose> poses(n, m.default_pose());
  for (auto& p : poses) {
    for (int i = param::kRootRx; i < param::kLArm; ++i) p[i] = u(rng);
    for (int l = 0; l < kNumLimbs; ++l) {
      const int o = BodyModel::limb_param_offset(l);
      for (int k = 0; k < 3; ++k) p[o + k] += u(rng) * 0.3;
      p[o + 3] = u(rng);
    }
  }
  return poses;
}

// Joint positions of all 17 joints from the 35 parameters (analytic limbs included).
void BM_JointForwardKinematics(benchmark::State& state) {
  const BodyModel m = BodyModel::generic();
  const auto poses = random_poses(m, 256);
  JointPositions j;
  size_t i = 0;
  for (auto _ : state) {
    m.joint_positions(poses[i++ & 255], &j);
    benchmark::DoNotOptimize(j);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_JointForwardKinematics);

// Every vertex of the model posed into the world (arg: mesh resolution x100).
void BM_PoseAllVertices(benchmark::State& state) {
  const BodyModel m = BodyModel::generic({state.range(0) / 100.0});
  const auto poses = random_poses(m, 64);
  std::vector<Eigen::Vector3f> v;
  SegmentTransforms T;
  size_t i = 0;
  for (auto _ : state) {
    m.segment_transforms(poses[i++ & 63], &T);
    m.posed_vertices(T, &v);
    benchmark::DoNotOptimize(v.data());
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["vertices"] = m.num_vertices();
  state.counters["triangles"] = m.num_triangles();
}
BENCHMARK(BM_PoseAllVertices)->Arg(100)->Arg(35);

// The whole posed model (every vertex) projected into one 320x240 camera with mild OpenCV
// distortion, 3.5 m away: the tracker's per-view projection cost.
void BM_ProjectModelIntoOneView(benchmark::State& state) {
  const BodyModel m = BodyModel::generic({state.range(0) / 100.0});
  std::vector<Eigen::Vector3f> v;
  SegmentTransforms T;
  m.segment_transforms(m.default_pose(), &T);
  m.posed_vertices(T, &v);
  fvv::Intrinsics K{300, 300, 159.5, 119.5};
  auto dist = fvv::Distortion::opencv({-0.12, 0.05, 0.0005, -0.0003, 0.0});
  // Camera at (0, -3.5, 1.2) looking along +Y (x right, y down, z forward).
  Eigen::Matrix3d R;
  R << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  const Eigen::Vector3d t = -R * Eigen::Vector3d(0, -3.5, 1.2);
  auto cam = fvv::Camera::create("cam0", 320, 240, K, *dist, R, t);
  if (!cam.ok()) {
    state.SkipWithError(cam.error().message.c_str());
    return;
  }
  std::vector<Eigen::Vector2f> px(v.size());
  for (auto _ : state) {
    benchmark::DoNotOptimize(cam->project_batch(v, px));
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(v.size()));
  state.counters["vertices"] = static_cast<double>(v.size());
}
BENCHMARK(BM_ProjectModelIntoOneView)->Arg(100)->Arg(35)->Unit(benchmark::kMicrosecond);

}  // namespace
