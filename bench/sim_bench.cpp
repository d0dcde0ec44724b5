// Simulated studio speed, 8 cameras at 320x240 and 640x480.
//
// BM_SimTake: what `fvv sim render` does, start to end: a whole session (5 background frames,
// the calibration targets, the white reference, the step into the initialization pose and 45
// frames of the built-in walk) rendered, exposed (sensor model on the writer thread) and written
// as frame logs with the true silhouettes. "x_real_time" is the take's duration at 15 fps over
// the wall time: above 1 the take renders faster than it plays.
// BM_SimInstant: the GL work of one trigger instant of the walk alone (the actor posed, the
// shadow map, all 8 camera images read back, the 8 true silhouettes), without the sensor model.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <filesystem>

#include "sim/renderer.h"
#include "sim/session_writer.h"
#include "sim/take.h"

namespace {

using namespace fvv;
namespace fs = std::filesystem;

sim::TakeOptions options(const benchmark::State& state, int frames) {
  sim::TakeOptions o;
  o.rig.width = static_cast<int>(state.range(0));
  o.rig.height = static_cast<int>(state.range(1));
  o.frames = frames;
  o.close_views = 0;  // the take as first measured (24 board views; docs/benchmarks.md)
  return o;
}

void BM_SimTake(benchmark::State& state) {
  auto plan = sim::plan_builtin_take(options(state, 45));
  if (!plan.ok()) {
    state.SkipWithError(plan.error().message.c_str());
    return;
  }
  sim::SessionWriteOptions wo;
  wo.supersample = static_cast<int>(state.range(2));
  wo.msaa = static_cast<int>(state.range(3));
  const fs::path out = fs::temp_directory_path() / ("fvv_sim_bench_" + std::to_string(getpid()));
  double played = 0, wall = 0, instants = 0;
  for (auto _ : state) {
    fs::remove_all(out);
    auto summary = sim::write_session(*plan, out, wo);
    if (!summary.ok()) {
      state.SkipWithError(summary.error().message.c_str());
      break;
    }
    played += summary->played_seconds;
    wall += summary->seconds;
    instants += summary->played_seconds * plan->options.fps;
  }
  fs::remove_all(out);
  state.counters["x_real_time"] = played / std::max(wall, 1e-9);
  state.counters["instants/s"] = instants / std::max(wall, 1e-9);
}

void BM_SimInstant(benchmark::State& state) {
  auto plan = sim::plan_builtin_take(options(state, 20));
  if (!plan.ok()) {
    state.SkipWithError(plan.error().message.c_str());
    return;
  }
  auto r = sim::StudioRenderer::create(plan->rig, plan->options.board_cols, plan->options.board_rows,
                                       {static_cast<int>(state.range(3)),
                                        static_cast<int>(state.range(2)), 1});
  if (!r.ok()) {
    state.SkipWithError(r.error().message.c_str());
    return;
  }
  // The actor as write_session builds it: the mesh resolution follows the image height.
  const double resolution = std::clamp(plan->rig.cameras[0].height() / 400.0, 0.6, 1.0);
  body::BodyModel model = body::BodyModel::generic({resolution});
  model.set_shape(plan->actor_shape);
  const sim::ActorMesh mesh = sim::body_model_actor_mesh(body::BodyModel::generic({resolution}));
  (void)(*r)->set_actor(mesh.segment, mesh.local, mesh.triangles, /*closed=*/true);
  (*r)->show_actor(true);
  std::vector<Eigen::Vector3f> world;
  std::vector<cv::Mat> images;
  std::vector<BitMask> masks;
  size_t k = plan->motion_first_frame;
  for (auto _ : state) {
    body::SegmentTransforms T;
    model.segment_transforms(plan->poses[k], &T);
    model.posed_vertices(T, &world);
    k = plan->motion_first_frame + (k + 1 - plan->motion_first_frame) % 20;
    (void)(*r)->update_actor(world);
    (void)(*r)->render_all(&images);
    (void)(*r)->render_actor_silhouettes(&masks);
    benchmark::DoNotOptimize(images[0].data);
  }
  state.counters["instants/s"] = benchmark::Counter(static_cast<double>(state.iterations()),
                                                    benchmark::Counter::kIsRate);
}

// Args: width, height, supersampling, MSAA samples. The default is 2x supersampling, no MSAA.
void Sizes(benchmark::internal::Benchmark* b) {
  b->ArgNames({"w", "h", "ss", "msaa"})
      ->Args({320, 240, 2, 1})
      ->Args({320, 240, 1, 4})
      ->Args({320, 240, 1, 1})
      ->Args({640, 480, 2, 1})
      ->Args({640, 480, 1, 4})
      ->Args({640, 480, 1, 1})
      ->Unit(benchmark::kMillisecond)
      ->UseRealTime();
}
BENCHMARK(BM_SimTake)->Apply(Sizes)->Iterations(2);
BENCHMARK(BM_SimInstant)->Apply(Sizes)->MinTime(2.0);

}  // namespace
