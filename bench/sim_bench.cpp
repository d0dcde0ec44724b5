// Simulated studio rendering speed: one camera image (render through the distorted camera,
// read back, sensor model) and the true silhouette, for 8 cameras at 320x240 and 640x480.
// "instants/s" is how many trigger instants of all 8 cameras the simulator produces per second;
// the take renders faster than it plays when it is above the capture rate (15 fps).
#include <benchmark/benchmark.h>

#include "sim/renderer.h"
#include "sim/sensor.h"
#include "sim/take.h"

namespace {

using namespace fvv;

void BM_SimInstant(benchmark::State& state) {
  sim::TakeOptions o;
  o.rig.width = static_cast<int>(state.range(0));
  o.rig.height = static_cast<int>(state.range(1));
  o.frames = 20;
  auto plan = sim::plan_builtin_take(o);
  if (!plan.ok()) {
    state.SkipWithError(plan.error().message.c_str());
    return;
  }
  auto r = sim::StudioRenderer::create(plan->rig, o.board_cols, o.board_rows,
                                       {static_cast<int>(state.range(2)), 1});
  if (!r.ok()) {
    state.SkipWithError(r.error().message.c_str());
    return;
  }
  body::BodyModel model = body::BodyModel::generic();
  model.set_shape(plan->actor_shape);
  const sim::ActorMesh mesh = sim::body_model_actor_mesh(body::BodyModel::generic());
  (void)(*r)->set_actor(mesh.segment, mesh.local, mesh.triangles, /*closed=*/true);
  (*r)->show_actor(true);
  std::vector<Eigen::Vector3f> world;
  BitMask mask(o.rig.width, o.rig.height);
  size_t k = plan->motion_first_frame;
  for (auto _ : state) {
    body::SegmentTransforms T;
    model.segment_transforms(plan->poses[k], &T);
    model.posed_vertices(T, &world);
    k = plan->motion_first_frame + (k + 1 - plan->motion_first_frame) % 20;
    (void)(*r)->update_actor(world);
    for (int c = 0; c < 8; ++c) {
      auto img = (*r)->render(c);
      benchmark::DoNotOptimize(sim::expose(*img, {}, {}, k * 8 + c).data.data());
      (void)(*r)->render_actor_silhouette(c, &mask);
    }
  }
  state.counters["instants/s"] = benchmark::Counter(static_cast<double>(state.iterations()),
                                                    benchmark::Counter::kIsRate);
  state.counters["images/s"] = benchmark::Counter(8.0 * state.iterations(), benchmark::Counter::kIsRate);
}
// Args: width, height, supersampling.
BENCHMARK(BM_SimInstant)->Args({320, 240, 2})->Args({320, 240, 1})->Args({640, 480, 2})
    ->Args({640, 480, 1})->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3.0);

}  // namespace
