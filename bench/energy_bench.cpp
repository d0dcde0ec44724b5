// The tracker's silhouette XOR energy (processor/track, section 5.1): evaluations per second for
// 8 cameras at 320x240 (the simulated studio's distorted ring rig), against image silhouettes of
// a nearby pose. Arg 0: mesh resolution x100 (100 = the full ~21,000-triangle model, 35 = the
// tracking level of detail, ~2,600 triangles). Google Benchmark's ->Threads(2) runs two
// independent energies at once (as the tracker does: one per thread), items/s is the total.
//   BM_Naive:        every front-facing triangle into cleared masks, every evaluation.
//   BM_CpuFull:      the CPU energy redrawing every segment (silhouette edges), no increments.
//   BM_CpuLimbStep:  the CPU energy as a limb grid search uses it: each evaluation moves one
//                    limb's 4 parameters (3 of 16 segments re-rasterized). Arg 1: pyramid level.
//   BM_CpuRootStep:  each evaluation moves the root (every segment re-rasterized).
//   BM_GlLimbStep / BM_GlRootStep: the GL energy (stencil XOR + occlusion queries) likewise.
// Results: docs/benchmarks.md ("Tracker energy") and docs/tracking.md.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <map>
#include <mutex>
#include <memory>
#include <random>
#include <vector>

#include "core/gl/context.h"
#include "processor/track/energy.h"
#include "processor/track/gl_energy.h"
#include "sim/rig.h"

namespace {

using namespace fvv;
using namespace fvv::track;

struct Scene {
  std::unique_ptr<body::BodyModel> model;
  std::vector<Camera> cameras;
  std::vector<BitMask> images;
};

// One scene per resolution, built once (thread-safe static init per resolution slot).
const Scene& scene(int resolution_x100) {
  static std::mutex mutex;
  static std::map<int, std::unique_ptr<Scene>> scenes;
  std::lock_guard lock(mutex);
  auto& s = scenes[resolution_x100];
  if (s) return *s;
  s = std::make_unique<Scene>();
  s->model = std::make_unique<body::BodyModel>(body::BodyModel::generic({resolution_x100 / 100.0}));
  sim::RigOptions o;
  s->cameras = sim::make_ring_rig(o).value().cameras;
  body::Pose other = s->model->initialization_pose();
  other[body::param::kRootTx] += 0.03;
  other[body::param::kLArm + 1] += 0.05;
  other[body::param::kRLeg] -= 0.04;
  NaiveEnergy naive(s->model.get(), s->cameras, 0);
  std::vector<BitMask> empty;
  for (const Camera& c : s->cameras) empty.emplace_back(c.width(), c.height());
  (void)naive.set_silhouettes(empty);
  naive.evaluate(other);
  (void)naive.model_silhouettes(&s->images);
  return *s;
}

// Pre-drawn steps so that the loop measures the energy, not the random generator.
struct Steps {
  std::vector<std::array<double, 4>> delta;
  explicit Steps(unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-0.04, 0.04);
    delta.resize(1024);
    for (auto& d : delta) d = {u(rng), u(rng), u(rng), u(rng)};
  }
};

// Runs the benchmark loop; `step(pose, start, delta, i)` changes the pose before evaluation i.
template <typename Step>
void run_steps(benchmark::State& state, Energy& energy, const body::BodyModel& model, Step step) {
  const Steps steps(static_cast<unsigned>(state.thread_index() + 1));
  const body::Pose start = model.initialization_pose();
  body::Pose pose = start;
  std::size_t i = 0;
  std::int64_t sink = 0;
  for (auto _ : state) {
    step(pose, start, steps.delta[i % steps.delta.size()], i);
    sink += energy.evaluate(pose);
    ++i;
  }
  benchmark::DoNotOptimize(sink);
  state.SetItemsProcessed(state.iterations());
  state.counters["triangles"] = model.num_triangles();
}

// As a limb grid search: 8 candidates of one limb's 4 parameters, then the next limb.
void limb_steps(benchmark::State& state, Energy& energy, const body::BodyModel& model) {
  run_steps(state, energy, model,
            [](body::Pose& pose, const body::Pose& start, const std::array<double, 4>& d,
               std::size_t i) {
              const int p = body::BodyModel::limb_param_offset(static_cast<int>(i / 8 % 4));
              for (int k = 0; k < 4; ++k) pose[p + k] = start[p + k] + d[k];
            });
}

// As the root search: the whole body moves.
void root_steps(benchmark::State& state, Energy& energy, const body::BodyModel& model) {
  run_steps(state, energy, model,
            [](body::Pose& pose, const body::Pose& start, const std::array<double, 4>& d,
               std::size_t) {
              pose[body::param::kRootTx] = start[body::param::kRootTx] + d[0];
              pose[body::param::kRootTy] = start[body::param::kRootTy] + d[1];
              pose[body::param::kRootRz] = start[body::param::kRootRz] + d[2];
            });
}

void BM_Naive(benchmark::State& state) {
  const Scene& s = scene(static_cast<int>(state.range(0)));
  NaiveEnergy e(s.model.get(), s.cameras, 0);
  (void)e.set_silhouettes(s.images);
  root_steps(state, e, *s.model);
}
BENCHMARK(BM_Naive)->Arg(100)->Arg(35)->ThreadRange(1, 2)->UseRealTime();

void BM_CpuFull(benchmark::State& state) {
  const Scene& s = scene(static_cast<int>(state.range(0)));
  CpuEnergy e(s.model.get(), s.cameras, 0, CpuEnergyOptions{.incremental = false});
  (void)e.set_silhouettes(s.images);
  limb_steps(state, e, *s.model);
}
BENCHMARK(BM_CpuFull)->Arg(100)->Arg(35)->ThreadRange(1, 2)->UseRealTime();

void BM_CpuLimbStep(benchmark::State& state) {
  const Scene& s = scene(static_cast<int>(state.range(0)));
  CpuEnergy e(s.model.get(), s.cameras, static_cast<int>(state.range(1)));
  (void)e.set_silhouettes(s.images);
  limb_steps(state, e, *s.model);
}
BENCHMARK(BM_CpuLimbStep)
    ->Args({100, 0})->Args({35, 0})->Args({35, 1})->Args({35, 2})
    ->ThreadRange(1, 2)->UseRealTime();

void BM_CpuRootStep(benchmark::State& state) {
  const Scene& s = scene(static_cast<int>(state.range(0)));
  CpuEnergy e(s.model.get(), s.cameras, static_cast<int>(state.range(1)));
  (void)e.set_silhouettes(s.images);
  root_steps(state, e, *s.model);
}
BENCHMARK(BM_CpuRootStep)->Args({100, 0})->Args({35, 0})->Args({35, 1})->ThreadRange(1, 2)
    ->UseRealTime();

gl::Context* context() {
  static std::unique_ptr<gl::Context> c = [] {
    auto made = gl::Context::create();
    if (!made.ok()) {
      std::fprintf(stderr, "energy_bench: no GL: %s\n", made.error().message.c_str());
      return std::unique_ptr<gl::Context>();
    }
    std::fprintf(stderr, "energy_bench: GL_RENDERER %s\n", made.value()->info().gl_renderer.c_str());
    return std::move(made).value();
  }();
  return c.get();
}

template <bool kLimb>
void BM_Gl(benchmark::State& state) {
  if (!context()) {
    state.SkipWithError("no GL context");
    return;
  }
  const Scene& s = scene(static_cast<int>(state.range(0)));
  auto e = GlEnergy::create(s.model.get(), s.cameras, 0);
  if (!e.ok()) {
    state.SkipWithError(e.error().message.c_str());
    return;
  }
  (void)(*e)->set_silhouettes(s.images);
  if (kLimb) {
    limb_steps(state, **e, *s.model);
  } else {
    root_steps(state, **e, *s.model);
  }
}
void BM_GlLimbStep(benchmark::State& state) { BM_Gl<true>(state); }
void BM_GlRootStep(benchmark::State& state) { BM_Gl<false>(state); }
BENCHMARK(BM_GlLimbStep)->Arg(100)->Arg(35)->UseRealTime();
BENCHMARK(BM_GlRootStep)->Arg(100)->Arg(35)->UseRealTime();

}  // namespace
