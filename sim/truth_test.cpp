// Ground-truth self-consistency of simulated sessions (issue 3): the truth that every later stage
// is measured against must agree with itself.
#include <unistd.h>

#include <cstdlib>
#include <filesystem>

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/image.h"
#include "core/gl/gl_test_util.h"
#include "core/poses_io.h"
#include "core/session.h"
#include "sim/session_writer.h"
#include "sim/take.h"

namespace fvv::sim {
namespace {

namespace fs = std::filesystem;

struct SmallTake {
  TakePlan plan;
  fs::path folder;
};

// One small session for all tests in this file: 4 cameras, 160x120, the built-in walk.
const SmallTake* small_take() {
  static std::optional<SmallTake> take;
  static bool tried = false;
  if (tried) return take ? &*take : nullptr;
  tried = true;
  TakeOptions o;
  o.rig.cameras = 4;
  o.rig.width = 160;
  o.rig.height = 120;
  o.frames = 6;
  o.background_frames = 1;
  o.board_views = 2;
  o.close_views = 0;
  o.stand_s = 0.2;
  o.step_s = 0.2;
  o.hold_s = 0.2;
  auto plan = plan_builtin_take(o);
  if (!plan.ok()) {
    ADD_FAILURE() << plan.error().message;
    return nullptr;
  }
  const fs::path folder = fs::temp_directory_path() / ("fvv_truth_test_" + std::to_string(getpid()));
  fs::remove_all(folder);
  SessionWriteOptions wo;
  auto summary = write_session(*plan, folder, wo);
  if (!summary.ok()) {
    std::fprintf(stderr, "cannot render: %s\n", summary.error().message.c_str());
    return nullptr;
  }
  take = SmallTake{*plan, folder};
  std::atexit([] { std::error_code ec; fs::remove_all(take->folder, ec); });
  return &*take;
}

#define REQUIRE_TAKE(t)                                                   \
  const SmallTake* t = small_take();                                      \
  if (!t) GTEST_SKIP() << "no headless GL context here (EGL/llvmpipe)"

// Catches: poses, joints and silhouettes that disagree (a frame offset between poses.jsonl and
// the logs, wrong calibration in calibration.json, joints computed with another shape): every
// evaluation joint of every frame must project inside or within 2 px of the true silhouette in
// every camera that sees it.
TEST(SimTruth, JointsProjectIntoTheTrueSilhouettes) {
  REQUIRE_TAKE(t);
  auto rig = read_calibration(t->folder / "calibration.json");
  ASSERT_TRUE(rig.ok()) << rig.error().message;
  auto poses = read_poses_jsonl(t->folder / "truth" / "poses.jsonl");
  ASSERT_TRUE(poses.ok()) << poses.error().message;
  ASSERT_EQ(poses->size(), t->plan.poses.size());
  int checked = 0;
  for (const Camera& cam : rig->cameras) {
    auto masks = FrameLogReader::open(t->folder / "truth" / "masks" / (cam.id() + ".frames"));
    ASSERT_TRUE(masks.ok()) << masks.error().message;
    ASSERT_EQ((*masks)->frame_count(), poses->size());
    for (const PoseRecord& r : *poses) {
      auto mask = (*masks)->read_mask(static_cast<size_t>(r.frame));
      ASSERT_TRUE(mask.ok()) << mask.error().message;
      EXPECT_EQ((*masks)->meta(static_cast<size_t>(r.frame)).trigger_index, r.trigger);
      for (int j = 0; j < body::kNumEvaluationJoints; ++j) {
        const auto px = cam.project(r.joints[j]);
        if (!px || !cam.in_image(*px)) continue;
        const int x = static_cast<int>(std::lround(px->x())), y = static_cast<int>(std::lround(px->y()));
        bool near = false;
        for (int dy = -2; dy <= 2 && !near; ++dy) {
          for (int dx = -2; dx <= 2 && !near; ++dx) near = mask->get(x + dx, y + dy);
        }
        EXPECT_TRUE(near) << cam.id() << " frame " << r.frame << " joint " << j;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 300);
}

// Catches: true masks that are not the silhouette of the posed mesh through the calibrated,
// distorted camera (a wrong projection convention, half-pixel shift or distortion sign): the
// rendered masks must equal an exact CPU rasterization except on the 1-px boundary.
TEST(SimTruth, RenderedSilhouettesEqualProjectedMesh) {
  REQUIRE_TAKE(t);
  auto rig = read_calibration(t->folder / "calibration.json");
  ASSERT_TRUE(rig.ok());
  // The actor's mesh resolution is chosen from the image size and recorded in actor.json.
  auto actor = read_file(t->folder / "truth" / "actor.json");
  ASSERT_TRUE(actor.ok());
  const double resolution = nlohmann::json::parse(*actor).at("mesh_resolution").get<double>();
  body::BodyModel model = body::BodyModel::generic({resolution});
  model.set_shape(t->plan.actor_shape);
  for (const Camera& cam : rig->cameras) {
    auto masks = FrameLogReader::open(t->folder / "truth" / "masks" / (cam.id() + ".frames"));
    ASSERT_TRUE(masks.ok());
    auto pinhole = Camera::create(cam.id(), cam.width(), cam.height(), cam.intrinsics(),
                                  Distortion::none(), cam.rotation(), cam.translation());
    ASSERT_TRUE(pinhole.ok());
    for (size_t f = 0; f < t->plan.poses.size(); f += 3) {
      auto mask = (*masks)->read_mask(f);
      ASSERT_TRUE(mask.ok());
      const body::Mesh mesh = model.posed_mesh(t->plan.poses[f]);
      const auto ref = gl::testing::exact_distorted_silhouette(mesh, *pinhole, cam);
      const auto cmp = gl::testing::compare_masks(*mask, ref);
      EXPECT_EQ(cmp.differing_off_boundary, 0u) << cam.id() << " frame " << f;
      EXPECT_GT(cmp.iou, 0.97) << cam.id() << " frame " << f;
      EXPECT_GT(cmp.reference_count, 100u);
    }
  }
}

// Catches: background frames that do not show the studio the take shows (the silhouette stage
// subtracts them): a camera response (exposure, white balance, vignetting) that changes between
// the two, background frames rendered with other options or lighting, a take whose first frame
// is not in the take log. Away from the actor and its shadow the two may differ only by noise.
// (That the renderer's cached studio equals a full render is renderer_test.cpp's job.)
TEST(SimTruth, BackgroundFramesShowTheTakesStudio) {
  REQUIRE_TAKE(t);
  auto session = Session::open(t->folder);
  ASSERT_TRUE(session.ok()) << session.error().message;
  for (const auto& cam : session->info().cameras) {
    auto bg = FrameLogReader::open(*session->log_path(cam.id, LogKind::kBackground));
    auto take = FrameLogReader::open(*session->log_path(cam.id, LogKind::kTake));
    auto masks = FrameLogReader::open(t->folder / "truth" / "masks" / (cam.id + ".frames"));
    ASSERT_TRUE(bg.ok() && take.ok() && masks.ok());
    auto b = (*bg)->read(0);
    auto f = (*take)->read(0);
    auto m = (*masks)->read_mask(0);
    ASSERT_TRUE(b.ok() && f.ok() && m.ok());
    // Pixels more than a quarter of the image width from the actor: clear of its shadow too.
    cv::Mat actor(m->height(), m->width(), CV_8UC1);
    for (int y = 0; y < m->height(); ++y) {
      for (int x = 0; x < m->width(); ++x) actor.at<uint8_t>(y, x) = m->get(x, y) ? 0 : 255;
    }
    cv::Mat distance;
    cv::distanceTransform(actor, distance, cv::DIST_L2, 3);
    const cv::Mat bm = as_mat(*b), fm = as_mat(*f);
    double sum = 0;
    long count = 0;
    for (int y = 0; y < bm.rows; ++y) {
      for (int x = 0; x < bm.cols; ++x) {
        if (distance.at<float>(y, x) < bm.cols / 4.0f) continue;
        for (int c = 0; c < 3; ++c) {
          sum += std::abs(int(bm.at<cv::Vec3b>(y, x)[c]) - int(fm.at<cv::Vec3b>(y, x)[c]));
        }
        count += 3;
      }
    }
    ASSERT_GT(count, bm.total()) << cam.id;  // over a third of the pixels
    std::printf("%s: mean |background - take| %.2f DN over %ld samples\n", cam.id.c_str(),
                sum / count, count);
    EXPECT_LT(sum / count, 3.0) << cam.id << ": mean |background - take| in DN away from the actor";
  }
}

// Catches: a session that the rest of fvv cannot read as a recording: session.json, every
// camera's take, background and calibration log with the counts and formats it promises.
TEST(SimTruth, SessionIsACompleteRecording) {
  REQUIRE_TAKE(t);
  auto session = Session::open(t->folder);
  ASSERT_TRUE(session.ok()) << session.error().message;
  EXPECT_EQ(session->info().state, SessionState::kComplete);
  ASSERT_EQ(session->info().cameras.size(), 4u);
  uint64_t last_trigger = 0;
  for (const auto& cam : session->info().cameras) {
    for (auto [kind, frames] : {std::pair{LogKind::kTake, t->plan.poses.size()},
                                std::pair{LogKind::kBackground, size_t{1}},
                                std::pair{LogKind::kCalibration, t->plan.boards.size() + 1}}) {
      auto path = session->log_path(cam.id, kind);
      ASSERT_TRUE(path.ok());
      auto log = FrameLogReader::open(*path);
      ASSERT_TRUE(log.ok()) << log.error().message;
      EXPECT_EQ((*log)->frame_count(), frames) << cam.id << " " << to_string(kind);
      EXPECT_FALSE((*log)->report().index_rebuilt);
      auto img = (*log)->read(0);
      ASSERT_TRUE(img.ok());
      EXPECT_EQ(img->width, 160);
      if (kind == LogKind::kTake) last_trigger = (*log)->meta((*log)->frame_count() - 1).trigger_index;
    }
  }
  EXPECT_EQ(session->info().counts.triggers, last_trigger + 1);
}

}  // namespace
}  // namespace fvv::sim
