// The tracker and its energy against the simulator's ground truth: a small simulated take (the
// built-in walk, 8 cameras at 320x240, rendered once for all tests here).
#include <unistd.h>

#include <filesystem>

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/calibration_io.h"
#include "core/poses_io.h"
#include "processor/track/energy.h"
#include "processor/track/evaluate.h"
#include "processor/track/track_session.h"
#include "sim/session_writer.h"
#include "sim/take.h"

namespace fvv::track {
namespace {

namespace fs = std::filesystem;

struct Take {
  sim::TakePlan plan;
  fs::path folder;
};

sim::TakeOptions small_take() {
  sim::TakeOptions o;
  o.frames = 8;
  o.background_frames = 1;
  o.board_views = 1;
  o.close_views = 0;
  o.stand_s = 0.2;
  o.step_s = 0.4;
  o.hold_s = 0.2;
  o.blend_s = 0.4;
  return o;
}

// Renders `plan` into a temporary session folder named `name` (removed at exit); false without
// a headless GL context.
bool render(const sim::TakePlan& plan, const std::string& name, std::optional<Take>* out) {
  const fs::path folder = fs::temp_directory_path() / (name + "_" + std::to_string(getpid()));
  fs::remove_all(folder);
  if (!sim::write_session(plan, folder, {}).ok()) return false;
  *out = Take{plan, folder};
  return true;
}

const Take* take() {
  static std::optional<Take> t;
  static bool tried = false;
  if (tried) return t ? &*t : nullptr;
  tried = true;
  auto plan = sim::plan_builtin_take(small_take());
  if (!plan.ok() || !render(*plan, "fvv_track_test", &t)) return nullptr;
  std::atexit([] { std::error_code ec; fs::remove_all(t->folder, ec); });
  return &*t;
}

#define REQUIRE_TAKE(t)         \
  const Take* t = take();       \
  if (!t) GTEST_SKIP() << "no headless GL context to render the simulated take"

// The take's true masks, through the loader `fvv track --masks truth` uses.
Result<SilhouetteSource> true_masks(const Take& t, const std::vector<Camera>& cameras) {
  FVV_ASSIGN_OR_RETURN(Session session, Session::open(t.folder));
  return SilhouetteSource::open(session, cameras, MaskSource::kTruth);
}

// A tracker initialized on the take's initialization frame (true masks) with the actor's true
// shape given (TrackOptions::shape, `fvv track --shape`): the tests that use it are about
// tracking, not the shape. Catches, on the way: a given shape not used as given or fitted again
// (the model's shape must be it exactly), and an initialization that does not find the actor
// with it (its joints must lie within 40 mm of the truth on average; 2.2 mm today). (That the
// pose found with the generic shape must be carried over to the given one is caught by
// tests/track_test.py: on these true masks even the initialization without it came within
// 3.3 mm, on the walk's extracted silhouettes it lost the arms.)
struct Initialized {
  std::unique_ptr<Tracker> tracker;
  std::optional<SilhouetteSource> source;
  FrameFit init;
  std::vector<BitMask> masks;  // scratch for the test's frames
  int f = 0;                   // the initialization frame
};
void initialize_on_true_masks(const Take& t, Initialized* out) {
  auto rig = read_calibration(t.folder / "calibration.json");
  ASSERT_TRUE(rig.ok());
  auto source = true_masks(t, rig->cameras);
  ASSERT_TRUE(source.ok()) << source.error().message;
  TrackOptions o;
  o.shape = t.plan.actor_shape;
  auto tracker = Tracker::create(rig->cameras, o);
  ASSERT_TRUE(tracker.ok());
  std::vector<BitMask> masks;
  ASSERT_TRUE(source->read(static_cast<std::size_t>(t.plan.init_frame), &masks).ok());
  const body::BodyModel generic = body::BodyModel::generic({o.lod});
  auto init = (*tracker)->initialize(masks, generic.initialization_pose());
  ASSERT_TRUE(init.ok()) << init.error().message;
  const body::Shape& shape = (*tracker)->model().shape();
  ASSERT_EQ(shape.bone_scale, t.plan.actor_shape.bone_scale);
  ASSERT_EQ(shape.bezier, t.plan.actor_shape.bezier);
  body::BodyModel actor = body::BodyModel::generic({o.lod});
  actor.set_shape(t.plan.actor_shape);
  body::JointPositions truth, fitted;
  actor.joint_positions(t.plan.poses[static_cast<std::size_t>(t.plan.init_frame)], &truth);
  (*tracker)->model().joint_positions(init->pose, &fitted);
  double mean = 0;
  for (int j : body::evaluation_joints()) mean += (fitted[j] - truth[j]).norm() / body::kNumEvaluationJoints;
  std::printf("initialized with the true shape: joints %.1f mm off the truth on average\n", 1000 * mean);
  ASSERT_LT(mean, 0.040);
  out->tracker = std::move(*tracker);
  out->source = std::move(*source);
  out->init = *init;
  out->f = t.plan.init_frame;
}

// Catches: a projection convention that differs from the simulator's (half-pixel shift, a
// distortion applied the wrong way, rows flipped): at the true pose and shape the energy is only
// the 1-px disagreement along the silhouette boundary (the simulator's mesh is finer than the
// tracking level of detail), far below that of a 3 cm shift.
TEST(TrackerTest, TruePoseFitsTheTrueMasks) {
  REQUIRE_TAKE(t);
  auto rig = read_calibration(t->folder / "calibration.json");
  ASSERT_TRUE(rig.ok());
  auto source = true_masks(*t, rig->cameras);
  ASSERT_TRUE(source.ok()) << source.error().message;
  body::BodyModel model = body::BodyModel::generic({0.35});
  model.set_shape(t->plan.actor_shape);
  CpuEnergy e(&model, rig->cameras, 0);
  std::vector<BitMask> masks;
  std::int64_t silhouette = 0;
  const int f = t->plan.init_frame;
  ASSERT_TRUE(source->read(static_cast<std::size_t>(f), &masks).ok());
  for (const BitMask& m : masks) silhouette += static_cast<std::int64_t>(m.count());
  ASSERT_TRUE(e.set_silhouettes(masks).ok());
  const std::int64_t at_truth = e.evaluate(t->plan.poses[f]);
  body::Pose shifted = t->plan.poses[f];
  shifted[body::param::kRootTx] += 0.03;
  const std::int64_t off = e.evaluate(shifted);
  std::printf("silhouette pixels %lld, energy at the truth %lld, 3 cm off %lld\n",
              static_cast<long long>(silhouette), static_cast<long long>(at_truth),
              static_cast<long long>(off));
  EXPECT_LT(at_truth, silhouette / 8);
  EXPECT_LT(3 * at_truth, off);
}

// Catches: a tracker that does not find the actor or loses it: initialization from the generic
// model anywhere in the studio, then every frame of the take, against truth/poses.jsonl. Also
// that poses.jsonl and motion.bvh are written and that eval reads them.
TEST(TrackerTest, TracksTheSimulatedTake) {
  REQUIRE_TAKE(t);
  SessionTrackOptions o;
  o.track.shape_rounds = 1;  // the test's budget; the default 3 fits the shape a little better
  auto s = track_session(t->folder, o);
  ASSERT_TRUE(s.ok()) << s.error().message;
  EXPECT_EQ(s->frames, static_cast<int>(t->plan.poses.size()));
  EXPECT_TRUE(fs::exists(t->folder / "motion.bvh"));
  auto e = evaluate_track(t->folder, t->folder / "err.png");
  ASSERT_TRUE(e.ok()) << e.error().message;
  std::printf("%d frames: mean %.1f mm, p95 %.1f mm, max %.1f mm; %.3f s per frame\n", e->frames,
              e->all.mean_mm, e->all.p95_mm, e->all.max_mm, s->seconds_per_frame);
  for (int j = 0; j < body::kNumEvaluationJoints; ++j) {
    std::printf("  %s %.1f\n", std::string(body::joint_name(body::evaluation_joints()[j])).c_str(),
                e->per_joint[j].mean_mm);
  }
  // What the tracker reaches here today (docs/tracking.md): mean 28 mm, 95th percentile 43 mm;
  // one arm is lost for a few frames while stepping into the initialization pose, so the
  // maximum is reported but not bounded. A tracker that loses the actor scores over 300 mm.
  EXPECT_LT(e->all.mean_mm, 40.0);
  EXPECT_LT(e->all.p95_mm, 80.0);
  EXPECT_TRUE(fs::exists(t->folder / "err.png"));
}

// Catches: a limb that has left the silhouettes staying there. Every limb-grid and compass step
// around such a limb is invalid too (its elbow or wrist outside a silhouette), so only the
// unchanged pose passes: before the reach search (Tracker::track's re-initialization of lost
// limbs) a lost arm stayed frozen for the rest of the take. Here the tracker is initialized on
// the initialization frame, its right arm then put straight out to the side, away from the body,
// and the next frame must bring the wrist back to the truth.
TEST(TrackerTest, LostArmIsReinitialized) {
  REQUIRE_TAKE(t);
  Initialized i;
  ASSERT_NO_FATAL_FAILURE(initialize_on_true_masks(*t, &i));
  auto& [tracker, source, init, masks, f] = i;
  const body::BodyModel& model = tracker->model();
  const int arm = body::limb::kRArm, p0 = body::BodyModel::limb_param_offset(arm);
  body::Pose lost = init.pose;
  lost[p0] = 0.9 * (model.limb_upper_length(arm) + model.limb_lower_length(arm));  // +x: right
  lost[p0 + 1] = 0;
  lost[p0 + 2] = 0;
  tracker->reset_history(lost);
  ASSERT_TRUE(source->read(static_cast<std::size_t>(f + 1), &masks).ok());
  auto next = tracker->track(masks);
  ASSERT_TRUE(next.ok()) << next.error().message;
  body::BodyModel actor = body::BodyModel::generic({TrackOptions{}.lod});
  actor.set_shape(t->plan.actor_shape);
  body::JointPositions truth, before, after;
  actor.joint_positions(t->plan.poses[static_cast<std::size_t>(f + 1)], &truth);
  model.joint_positions(lost, &before);
  model.joint_positions(next->pose, &after);
  const int w = body::joint::kRWrist;
  std::printf("right wrist off the truth: %.0f mm put out, %.0f mm after the next frame\n",
              1000 * (before[w] - truth[w]).norm(), 1000 * (after[w] - truth[w]).norm());
  EXPECT_GT((before[w] - truth[w]).norm(), 0.3);  // the arm was really lost
  EXPECT_LT((after[w] - truth[w]).norm(), 0.06);
}

// Catches: Tracker::fit_from (the bridge's refit of a frame from between its neighbours)
// disturbing the motion history the next track() predicts from — the bridge runs between
// passes' results and must not change what tracking would do — or keeping a start it cannot
// improve worse than where it began. Initialized on the initialization frame, frame f + 1 is
// tracked; then, from the same history, fit_from refits f + 1 starting at that fit (it may only
// descend) and at a pose with the right arm put out (the arm search brings it back), and
// tracking f + 1 again gives the very same pose.
TEST(TrackerTest, FitFromLeavesTheHistoryAlone) {
  REQUIRE_TAKE(t);
  Initialized i;
  ASSERT_NO_FATAL_FAILURE(initialize_on_true_masks(*t, &i));
  auto& [tracker, source, init, masks, f] = i;
  ASSERT_TRUE(source->read(static_cast<std::size_t>(f + 1), &masks).ok());
  auto tracked = tracker->track(masks);
  ASSERT_TRUE(tracked.ok()) << tracked.error().message;

  tracker->reset_history(init);
  auto again = tracker->fit_from(masks, tracked->pose, init.pose);
  ASSERT_TRUE(again.ok()) << again.error().message;
  EXPECT_LE(again->energy, tracked->energy);
  const body::BodyModel& model = tracker->model();
  const int arm = body::limb::kRArm, p0 = body::BodyModel::limb_param_offset(arm);
  body::Pose out = tracked->pose;
  out[p0] = 0.9 * (model.limb_upper_length(arm) + model.limb_lower_length(arm));
  out[p0 + 1] = out[p0 + 2] = 0;
  auto back = tracker->fit_from(masks, out, init.pose);
  ASSERT_TRUE(back.ok()) << back.error().message;
  body::JointPositions a, b;
  model.joint_positions(tracked->pose, &a);
  model.joint_positions(back->pose, &b);
  const int w = body::joint::kRWrist;
  EXPECT_LT((a[w] - b[w]).norm(), 0.06) << "the arm put out was not brought back";
  EXPECT_LT(back->energy, 2 * tracked->energy);

  auto retracked = tracker->track(masks);
  ASSERT_TRUE(retracked.ok()) << retracked.error().message;
  EXPECT_EQ(retracked->pose, tracked->pose) << "fit_from changed the motion history";
  EXPECT_EQ(retracked->energy, tracked->energy);
}

// Catches: a session without an initialization frame crashing or guessing silently.
// Catches: the hip joints left where the generic pelvis puts them. The pelvis's cross-section
// width carries the hips (a joint's offset is shaped with its parent segment); the shape
// search's pattern step hardly moved it (1.02-1.08 on actors of 1.21) and the thighs' widths
// made up for it, 30-80 mm off at the hips. The actor here has a pelvis 25 % wider than its
// seed gave it; initialized with and without the second shape search (fit_pelvis_width), the
// hips must come out closer with it by 15 mm (today, 2 shape rounds: 81.9 mm without, 53.1 with;
// the rest is the one frame's pose and lengths).
TEST(TrackerTest, PelvisWidthIsFitted) {
  auto plan = sim::plan_builtin_take(small_take());
  ASSERT_TRUE(plan.ok());
  for (double& c : plan->actor_shape.bezier[body::seg::kPelvis][0]) c *= 1.25;
  std::optional<Take> t;
  if (!render(*plan, "fvv_track_pelvis_test", &t)) GTEST_SKIP() << "no headless GL context";
  auto rig = read_calibration(t->folder / "calibration.json");
  ASSERT_TRUE(rig.ok());
  auto source = true_masks(*t, rig->cameras);
  ASSERT_TRUE(source.ok()) << source.error().message;
  std::vector<BitMask> masks;
  const int f = t->plan.init_frame;
  ASSERT_TRUE(source->read(static_cast<std::size_t>(f), &masks).ok());
  body::BodyModel actor = body::BodyModel::generic({0.35});
  actor.set_shape(t->plan.actor_shape);
  body::JointPositions truth;
  actor.joint_positions(t->plan.poses[static_cast<std::size_t>(f)], &truth);
  double hip_error[2] = {0, 0};
  for (int with = 0; with < 2; ++with) {
    TrackOptions o;
    o.shape_rounds = 2;  // the test's budget (3 by default: 51.5 mm with the search)
    o.fit_pelvis_width = with == 1;
    auto tracker = Tracker::create(rig->cameras, o);
    ASSERT_TRUE(tracker.ok());
    auto init = (*tracker)->initialize(masks, body::BodyModel::generic({o.lod}).initialization_pose());
    ASSERT_TRUE(init.ok()) << init.error().message;
    body::JointPositions fitted;
    (*tracker)->model().joint_positions(init->pose, &fitted);
    for (int j : {body::joint::kLHip, body::joint::kRHip}) {
      hip_error[with] += 0.5 * (fitted[j] - truth[j]).norm();
    }
  }
  std::printf("hips off the truth at the initialization frame: %.1f mm without the pelvis width, "
              "%.1f mm with it\n", 1000 * hip_error[0], 1000 * hip_error[1]);
  EXPECT_LT(hip_error[1], hip_error[0] - 0.015);
  EXPECT_LT(hip_error[1], 0.065);
  std::error_code ec;
  fs::remove_all(t->folder, ec);
}

TEST(TrackerTest, MissingInitializationFrameIsAClearError) {
  REQUIRE_TAKE(t);
  const fs::path copy = t->folder.string() + "_noinit";
  fs::remove_all(copy);
  fs::copy(t->folder, copy, fs::copy_options::recursive);
  fs::remove(copy / "truth" / "actor.json");
  auto s = track_session(copy, {});
  fs::remove_all(copy);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("--init-frame"), std::string::npos) << s.error().message;
}

}  // namespace
}  // namespace fvv::track
