// The studio renderer's fast path against its reference: images that start from the cached
// empty studio and re-shade only the studio around the casters' shadows must equal images that
// render the whole studio every time.
#include "sim/renderer.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "sim/take.h"

namespace fvv::sim {
namespace {

struct Renderers {
  TakePlan plan;
  std::unique_ptr<StudioRenderer> fast, reference;
};

std::unique_ptr<Renderers> make_renderers(int supersample, int msaa) {
  TakeOptions o;
  o.rig.cameras = 4;
  o.rig.width = 160;
  o.rig.height = 120;
  o.frames = 4;
  auto plan = plan_builtin_take(o);
  if (!plan.ok()) {
    ADD_FAILURE() << plan.error().message;
    return nullptr;
  }
  auto r = std::make_unique<Renderers>();
  r->plan = std::move(*plan);
  RenderOptions ro;
  ro.supersample = supersample;
  ro.msaa = msaa;
  auto fast = StudioRenderer::create(r->plan.rig, o.board_cols, o.board_rows, ro);
  if (!fast.ok()) {
    std::fprintf(stderr, "no renderer: %s\n", fast.error().message.c_str());
    return nullptr;
  }
  ro.reuse_studio = false;
  auto reference = StudioRenderer::create(r->plan.rig, o.board_cols, o.board_rows, ro);
  if (!reference.ok()) {
    ADD_FAILURE() << reference.error().message;
    return nullptr;
  }
  r->fast = std::move(*fast);
  r->reference = std::move(*reference);
  const body::BodyModel generic = body::BodyModel::generic({0.4});
  const ActorMesh mesh = body_model_actor_mesh(generic);
  body::BodyModel model = generic;
  model.set_shape(r->plan.actor_shape);
  for (StudioRenderer* s : {r->fast.get(), r->reference.get()}) {
    EXPECT_TRUE(s->set_actor(mesh.segment, mesh.local, mesh.triangles, true).ok());
  }
  return r;
}

// Largest per-channel difference between two sets of linear images, and how many samples of
// `with` differ from `without` by more than 0.02 (what the casters changed).
void compare(const std::vector<cv::Mat>& a, const std::vector<cv::Mat>& b, double* max_diff) {
  ASSERT_EQ(a.size(), b.size());
  *max_diff = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].size(), b[i].size());
    *max_diff = std::max(*max_diff, cv::norm(a[i], b[i], cv::NORM_INF));
  }
}

int changed_samples(const std::vector<cv::Mat>& with, const std::vector<cv::Mat>& without) {
  int n = 0;
  for (size_t i = 0; i < with.size(); ++i) {
    cv::Mat d;
    cv::absdiff(with[i], without[i], d);
    n += cv::countNonZero(d.reshape(1) > 0.02);
  }
  return n;
}

// Catches: a cached-studio path that differs from a full render: a stale front-face winding
// that flips the studio's normals in one of the passes, a shadow pass whose re-drawn studio
// fails the depth test against the cached depth (streaks of unshadowed floor), a shadow pass
// that misses part of the shadow (the receivers chosen too narrowly), a blit that shifts tiles.
// Compared with the actor standing (soft shadow on the floor), with the board held up and laid
// on the floor (its shadow), and with the empty studio, for 2x supersampling and 4x MSAA.
TEST(StudioRenderer, CachedStudioEqualsFullRender) {
  for (auto [ss, msaa] : {std::pair{2, 1}, std::pair{1, 4}}) {
    SCOPED_TRACE(testing::Message() << "supersample " << ss << ", msaa " << msaa);
    auto r = make_renderers(ss, msaa);
    if (!r) GTEST_SKIP() << "no OpenGL through EGL here";
    std::vector<cv::Mat> empty, fast, reference;
    ASSERT_TRUE(r->fast->render_all(&empty).ok());
    ASSERT_TRUE(r->reference->render_all(&reference).ok());
    double diff = 0;
    compare(empty, reference, &diff);
    EXPECT_LE(diff, 1.0 / 255 + 1e-6) << "empty studio";

    body::BodyModel model = body::BodyModel::generic({0.4});
    model.set_shape(r->plan.actor_shape);
    std::vector<Eigen::Vector3f> world;
    body::SegmentTransforms T;
    model.segment_transforms(r->plan.poses[r->plan.init_frame], &T);
    model.posed_vertices(T, &world);
    for (StudioRenderer* s : {r->fast.get(), r->reference.get()}) {
      ASSERT_TRUE(s->update_actor(world).ok());
      s->show_actor(true);
    }
    ASSERT_TRUE(r->fast->render_all(&fast).ok());
    ASSERT_TRUE(r->reference->render_all(&reference).ok());
    compare(fast, reference, &diff);
    EXPECT_LE(diff, 1.0 / 255 + 1e-6) << "actor and its shadow";
    EXPECT_GT(changed_samples(fast, empty), 500) << "the actor must be in the pictures";

    for (StudioRenderer* s : {r->fast.get(), r->reference.get()}) s->show_actor(false);
    for (size_t b : {size_t{0}, r->plan.boards.size() - 1}) {
      for (StudioRenderer* s : {r->fast.get(), r->reference.get()}) s->show_board(r->plan.boards[b]);
      ASSERT_TRUE(r->fast->render_all(&fast).ok());
      ASSERT_TRUE(r->reference->render_all(&reference).ok());
      compare(fast, reference, &diff);
      EXPECT_LE(diff, 1.0 / 255 + 1e-6) << "board " << b;
      EXPECT_GT(changed_samples(fast, empty), 200) << "board " << b;
    }
  }
}

}  // namespace
}  // namespace fvv::sim
