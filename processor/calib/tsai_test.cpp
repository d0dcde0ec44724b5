// Tsai's method and the common calibration interface on synthetic correspondences with known
// parameters: noise-free points must give the parameters back to near machine precision, so a
// wrong sign in the radial alignment constraint, a dropped term, a wrong Ty^2 formula or a
// wrong sx / principal-point handling shows as a gross error, not as a slightly worse RMS.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "core/test_temp_dir.h"
#include "processor/calib/calibrate.h"
#include "processor/calib/tsai.h"

namespace fvv::calib {
namespace {

constexpr int kW = 768, kH = 576;

Camera make_camera(double f, double sx, double cx, double cy, double kappa1, const Eigen::Vector3d& aa,
                   const Eigen::Vector3d& t) {
  const Eigen::Matrix3d R = Eigen::AngleAxisd(aa.norm(), aa.normalized()).toRotationMatrix();
  return Camera::create("cam0", kW, kH, {sx * f, f, cx, cy}, *Distortion::tsai(kappa1, sx), R, t).value();
}

// The points projected through the true camera (core/camera.h's Tsai model).
PointView project_all(const Camera& cam, const std::vector<Eigen::Vector3d>& pts, const std::string& name) {
  PointView v;
  v.name = name;
  for (const auto& p : pts) {
    const auto px = cam.project(p);
    if (!px || !cam.in_image(*px)) continue;
    v.object.push_back(p);
    v.image.push_back(*px);
  }
  return v;
}

// Two perpendicular faces of a calibration object (like Heikkila's), metres.
std::vector<Eigen::Vector3d> two_faces() {
  std::vector<Eigen::Vector3d> pts;
  for (int i = 1; i <= 10; ++i) {
    for (int j = 1; j <= 10; ++j) {
      pts.emplace_back(0.02 * i, 0.02 * j, 0.0);
      pts.emplace_back(0.0, 0.02 * j, 0.02 * i);
    }
  }
  return pts;
}

std::vector<Eigen::Vector3d> grid(int cols, int rows, double s) {
  std::vector<Eigen::Vector3d> pts;
  for (int j = 0; j < rows; ++j) {
    for (int i = 0; i < cols; ++i) pts.emplace_back(i * s, j * s, 0.0);
  }
  return pts;
}

// Non-coplanar target, everything free: the RAC stage estimates sx, refinement the principal
// point and kappa1. Catches a wrong RAC sign (R, T flipped), a dropped sx, a wrong cubic.
TEST(Tsai, NonCoplanarNoiseFreeRecoversEveryParameter) {
  for (double kappa1 : {0.0, -0.12, 0.2}) {
    const Camera truth = make_camera(1000.0, 1.02, 371.3, 297.8, kappa1, {0.3, -0.6, 0.1}, {-0.08, 0.05, 0.55});
    const PointView v = project_all(truth, two_faces(), "faces");
    ASSERT_GE(v.object.size(), 120u);
    auto r = tsai_calibrate({v}, kW, kH, 1.0);
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_FALSE(r->coplanar);
    EXPECT_NEAR(r->f, 1000.0, 1e-4) << "kappa1 " << kappa1;
    EXPECT_NEAR(r->sx, 1.02, 1e-8);
    EXPECT_NEAR(r->cx, 371.3, 1e-4);
    EXPECT_NEAR(r->cy, 297.8, 1e-4);
    EXPECT_NEAR(r->kappa1, kappa1, 1e-8);
    EXPECT_LT((r->poses[0].R - truth.rotation()).norm(), 1e-8);
    EXPECT_LT((r->poses[0].t - truth.translation()).norm(), 1e-8);
    EXPECT_LT(r->stages.back().rms_px, 1e-6);
  }
}

// The linear stage alone, no distortion and the true principal point: exact R, T, f, sx. With
// the world origin in each quadrant of the image (Tx, Ty of either sign) the sign rule is tested
// on every branch.
TEST(Tsai, LinearStageIsExactWithoutDistortion) {
  for (const Eigen::Vector2d& txy : {Eigen::Vector2d(0.1, 0.08), Eigen::Vector2d(-0.1, 0.08),
                                    Eigen::Vector2d(0.1, -0.08), Eigen::Vector2d(-0.1, -0.08)}) {
    const Camera truth = make_camera(900.0, 0.98, 380.0, 290.0, 0.0, {2.5, 0.4, -0.3},
                                     {txy.x(), txy.y(), 0.6});
    const PointView v = project_all(truth, two_faces(), "faces");
    ASSERT_GE(v.object.size(), 40u);
    auto r = tsai_linear(v, 380.0, 290.0, 1.0);
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_NEAR(r->f, 900.0, 1e-6);
    EXPECT_NEAR(r->sx, 0.98, 1e-9);
    EXPECT_LT((r->poses[0].R - truth.rotation()).norm(), 1e-9);
    EXPECT_LT((r->poses[0].t - truth.translation()).norm(), 1e-9);
  }
}

// Coplanar target in one view: sx and the principal point are given (Tsai's coplanar case), f,
// kappa1 and the pose are recovered; also for a plane that is not z = 0 of the target frame.
TEST(Tsai, CoplanarSingleViewNoiseFree) {
  for (bool tilted_plane : {false, true}) {
    std::vector<Eigen::Vector3d> pts = grid(9, 7, 0.03);
    const Eigen::Matrix3d P = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
    if (tilted_plane) {
      for (auto& p : pts) p = P * p + Eigen::Vector3d(0.05, -0.02, 0.1);
    }
    const Camera truth = make_camera(820.0, 1.0, 0.5 * (kW - 1), 0.5 * (kH - 1), -0.15,
                                     tilted_plane ? Eigen::Vector3d(0.2, 0.3, 0.9) : Eigen::Vector3d(0.5, -0.4, 0.2),
                                     {-0.1, -0.08, 0.5});
    const PointView v = project_all(truth, pts, "grid");
    ASSERT_EQ(v.object.size(), 63u);
    auto r = tsai_calibrate({v}, kW, kH, 1.0);
    ASSERT_TRUE(r.ok()) << r.error().message;
    EXPECT_TRUE(r->coplanar);
    EXPECT_NEAR(r->f, 820.0, 1e-4);
    EXPECT_NEAR(r->kappa1, -0.15, 1e-8);
    EXPECT_LT((r->poses[0].R - truth.rotation()).norm(), 1e-8);
    EXPECT_LT((r->poses[0].t - truth.translation()).norm(), 1e-8);
  }
}

// Several views of a planar board share the intrinsics; then sx and the principal point are
// observable and must come back too.
TEST(Tsai, CoplanarSeveralViewsRecoverPrincipalPointAndSx) {
  const std::vector<Eigen::Vector3d> pts = grid(9, 6, 0.025);
  std::vector<PointView> views;
  const Eigen::Vector3d aas[] = {{0.4, 0.1, 0.05}, {-0.3, 0.4, 0.1}, {0.1, -0.5, -0.1}, {0.5, 0.5, 0.3}};
  Camera truth = make_camera(700.0, 1.01, 390.0, 280.0, 0.1, aas[0], {-0.1, -0.07, 0.45});
  for (const auto& aa : aas) {
    truth = make_camera(700.0, 1.01, 390.0, 280.0, 0.1, aa, {-0.1, -0.07, 0.45});
    views.push_back(project_all(truth, pts, "v"));
    ASSERT_EQ(views.back().object.size(), pts.size());
  }
  auto r = tsai_calibrate(views, kW, kH, 1.0);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_NEAR(r->f, 700.0, 1e-4);
  EXPECT_NEAR(r->sx, 1.01, 1e-8);
  EXPECT_NEAR(r->cx, 390.0, 1e-4);
  EXPECT_NEAR(r->cy, 280.0, 1e-4);
  EXPECT_NEAR(r->kappa1, 0.1, 1e-8);
}

// With noise: the reported standard deviations must be of the size of the actual errors
// (catches a covariance that is not scaled by the residual variance, or the wrong block).
TEST(Tsai, UncertaintiesMatchTheNoise) {
  const Camera truth = make_camera(1000.0, 1.0, 380.0, 290.0, -0.1, {0.3, -0.6, 0.1}, {-0.08, 0.05, 0.55});
  PointView v = project_all(truth, two_faces(), "faces");
  std::mt19937 rng(7);
  std::normal_distribution<double> n(0.0, 0.2);
  for (auto& p : v.image) p += Eigen::Vector2d(n(rng), n(rng));
  CalibrateOptions o;
  o.method = Method::kTsai;
  o.width = kW;
  o.height = kH;
  auto r = calibrate_camera({v}, o);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_NEAR(r->rms_px, 0.2 * std::sqrt(2.0), 0.06);
  for (const auto& p : r->parameters) {
    if (p.name == "f") {
      EXPECT_GT(p.stddev, 0.01);
      EXPECT_LT(std::abs(p.value - 1000.0), 5 * p.stddev);
    }
    if (p.name == "cx") {
      EXPECT_LT(std::abs(p.value - 380.0), 5 * p.stddev);
    }
  }
}

// Bad input is an error naming the problem, never a crash.
TEST(Tsai, DegeneratePointSetsAreErrors) {
  PointView line;
  line.name = "line";
  for (int i = 0; i < 10; ++i) {
    line.object.emplace_back(0.01 * i, 0.0, 0.0);
    line.image.emplace_back(100.0 + i, 100.0);
  }
  CalibrateOptions o;
  o.method = Method::kTsai;
  o.width = kW;
  o.height = kH;
  auto r = calibrate_camera({line}, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("degenerate"), std::string::npos) << r.error().message;
  PointView few = line;
  few.object.resize(4);
  few.image.resize(4);
  r = calibrate_camera({few}, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("need at least 6"), std::string::npos) << r.error().message;
  // A point outside the given image size: the wrong --image-size.
  const Camera truth = make_camera(1000.0, 1.0, 380.0, 290.0, 0.0, {0.3, -0.6, 0.1}, {-0.08, 0.05, 0.55});
  PointView v = project_all(truth, two_faces(), "faces");
  o.width = 320;
  o.height = 240;
  r = calibrate_camera({v}, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("outside the 320x240 image"), std::string::npos) << r.error().message;
  // Zhang cannot do one planar view.
  o.method = Method::kZhang;
  o.width = kW;
  o.height = kH;
  const Camera c2 = make_camera(800.0, 1.0, 383.5, 287.5, 0.0, {0.4, 0.2, 0.1}, {-0.1, -0.08, 0.5});
  r = calibrate_camera({project_all(c2, grid(8, 6, 0.03), "g")}, o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("too few views"), std::string::npos) << r.error().message;
}

// The points CSV: mm to metres, comments, and a malformed line named by its number.
TEST(PointsCsv, ReadsAndRejectsWithLineNumbers) {
  testing::TempDir dir("fvv_points_csv");
  const auto good = dir.path() / "good.csv";
  std::ofstream(good) << "# X,Y,Z,u,v\n\n15,30,0,400.5,32.25  # a comment\n1,2,3,4,5\n";
  auto v = read_points_csv(good.string());
  ASSERT_TRUE(v.ok()) << v.error().message;
  ASSERT_EQ(v->object.size(), 2u);
  EXPECT_DOUBLE_EQ(v->object[0].y(), 0.030);
  EXPECT_DOUBLE_EQ(v->image[0].x(), 400.5);
  const auto bad = dir.path() / "bad.csv";
  std::ofstream(bad) << "# header\n1,2,3,4,5\n1,2,x,4,5\n";
  v = read_points_csv(bad.string());
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.error().message.find("bad.csv:3:"), std::string::npos) << v.error().message;
  const auto short_line = dir.path() / "short.csv";
  std::ofstream(short_line) << "1,2,3,4\n";
  v = read_points_csv(short_line.string());
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.error().message.find("short.csv:1: expected 5 values"), std::string::npos) << v.error().message;
}

}  // namespace
}  // namespace fvv::calib
