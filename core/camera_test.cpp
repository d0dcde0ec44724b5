#include "core/camera.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <random>
#include <sstream>
#include <vector>

namespace fvv {
namespace {

Eigen::Matrix3d rotation_from_axis_angle(const Eigen::Vector3d& axis_angle) {
  const double angle = axis_angle.norm();
  if (angle == 0.0) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(angle, axis_angle / angle).toRotationMatrix();
}

// A camera at `center` looking at the world origin, +Z up in the world (the studio layout).
Camera look_at_origin(const std::string& id, const Eigen::Vector3d& center, int width, int height,
                      const Intrinsics& intrinsics, const Distortion& distortion) {
  const Eigen::Vector3d z = (-center).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d r;
  r.row(0) = x.transpose();
  r.row(1) = y.transpose();
  r.row(2) = z.transpose();
  auto camera = Camera::create(id, width, height, intrinsics, distortion, r, -r * center);
  EXPECT_TRUE(camera.ok()) << camera.error().message;
  return std::move(camera).value();
}

Distortion opencv(double k1, double k2, double p1, double p2, double k3) {
  return Distortion::opencv({k1, k2, p1, p2, k3}).value();
}

// cv::projectPoints as the peer: world points through (R, t), K and OpenCV's coefficients.
std::vector<cv::Point2d> cv_project(const Camera& camera, const std::vector<cv::Point3d>& points) {
  cv::Mat r, rvec, k, d;
  cv::eigen2cv(camera.rotation(), r);
  cv::Rodrigues(r, rvec);
  const cv::Mat tvec = (cv::Mat_<double>(3, 1) << camera.translation().x(),
                        camera.translation().y(), camera.translation().z());
  cv::eigen2cv(camera.K(), k);
  const auto& c = camera.distortion().opencv_coeffs();
  d = (cv::Mat_<double>(1, 5) << c[0], c[1], c[2], c[3], c[4]);
  std::vector<cv::Point2d> out;
  cv::projectPoints(points, rvec, tvec, k, d, out);
  return out;
}

// Distortion sets: none, mild barrel, the strong barrel of a wide lens with tangential terms,
// pincushion, and the published 9x6 OpenCV left*.jpg calibration.
std::vector<Distortion> distortion_sets() {
  return {Distortion::none(), opencv(-0.1, 0.02, 0.0, 0.0, 0.0),
          opencv(-0.3, 0.08, 0.001, -0.0005, -0.01), opencv(0.2, 0.05, -0.002, 0.001, 0.0),
          opencv(-0.26509, -0.04674, 0.001833, -0.000315, 0.25232)};
}

// Catches: any deviation from OpenCV's distortion formula or pose convention (coefficient order
// k1 k2 p1 p2 k3, the sign or placement of the tangential terms, R vs R^T, pixel origin).
TEST(Camera, ProjectionMatchesCvProjectPoints) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Intrinsics intrinsics{535.0, 532.5, 322.3, 236.9};
  for (const Distortion& distortion : distortion_sets()) {
    const Camera camera =
        look_at_origin("cam0", {3.0, -2.0, 1.6}, 640, 480, intrinsics, distortion);
    std::vector<cv::Point3d> points;
    for (int i = 0; i < 500; ++i) points.emplace_back(u(rng), u(rng), 1.0 + u(rng));
    const auto expected = cv_project(camera, points);
    for (std::size_t i = 0; i < points.size(); ++i) {
      const auto pixel = camera.project({points[i].x, points[i].y, points[i].z});
      ASSERT_TRUE(pixel.has_value());
      EXPECT_NEAR(pixel->x(), expected[i].x, 1e-6);
      EXPECT_NEAR(pixel->y(), expected[i].y, 1e-6);
    }
  }
}

// Catches: Newton undistortion that stops early, diverges or lands on the wrong branch for
// strong distortion at the image corners. The peer is cv::projectPoints: re-distorting our
// undistorted point with OpenCV must give back the pixel to 1e-6 px, over the whole image.
TEST(Camera, UndistortRoundTripsThroughCvProjectPointsToTheCorners) {
  const Intrinsics intrinsics{300.0, 300.0, 159.5, 119.5};
  for (const Distortion& distortion :
       {opencv(-0.3, 0.0, 0.0, 0.0, 0.0), opencv(-0.3, 0.08, 0.001, -0.0005, -0.01),
        opencv(0.2, 0.05, -0.002, 0.001, 0.0),
        opencv(-0.26509, -0.04674, 0.001833, -0.000315, 0.25232)}) {
    auto camera = Camera::create("cam0", 320, 240, intrinsics, distortion,
                                 Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero())
                      .value();
    std::vector<cv::Point2d> pixels;
    for (double y = -0.5; y <= 239.5; y += 8.0) {
      for (double x = -0.5; x <= 319.5; x += 8.0) pixels.emplace_back(x, y);
    }
    for (const auto& corner : {cv::Point2d(-0.5, -0.5), cv::Point2d(319.5, -0.5),
                               cv::Point2d(-0.5, 239.5), cv::Point2d(319.5, 239.5)}) {
      pixels.push_back(corner);
    }
    std::vector<cv::Point3d> rays;
    for (const auto& p : pixels) {
      Eigen::Vector2d n;
      ASSERT_TRUE(camera.normalized_from_pixel({p.x, p.y}, &n)) << p;
      rays.emplace_back(n.x(), n.y(), 1.0);
    }
    const auto reprojected = cv_project(camera, rays);
    double worst = 0.0;
    for (std::size_t i = 0; i < pixels.size(); ++i) {
      worst = std::max(worst, cv::norm(reprojected[i] - pixels[i]));
    }
    EXPECT_LT(worst, 1e-6) << "k1=" << distortion.opencv_coeffs()[0];
  }
}

// Catches: disagreement with OpenCV's own inverse where OpenCV's fixed-point iteration converges
// (moderate distortion), i.e. a different definition of "undistorted" rather than a different
// solver. OpenCV's default 5 iterations are only approximate, so it runs with a criterion.
TEST(Camera, UndistortAgreesWithCvUndistortPointsWithTerminationCriteria) {
  const Intrinsics intrinsics{535.0, 532.5, 322.3, 236.9};
  const Distortion distortion = opencv(-0.12, 0.03, 0.0008, -0.0004, 0.0);
  auto camera = Camera::create("cam0", 640, 480, intrinsics, distortion,
                               Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero())
                    .value();
  std::vector<cv::Point2d> pixels;
  for (double y = 0; y < 480; y += 37) {
    for (double x = 0; x < 640; x += 41) pixels.emplace_back(x, y);
  }
  cv::Mat k, d;
  cv::eigen2cv(camera.K(), k);
  const auto& c = distortion.opencv_coeffs();
  d = (cv::Mat_<double>(1, 5) << c[0], c[1], c[2], c[3], c[4]);
  std::vector<cv::Point2d> undistorted;
  cv::undistortPoints(
      pixels, undistorted, k, d, cv::noArray(), k,
      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 1000, 1e-12));
  for (std::size_t i = 0; i < pixels.size(); ++i) {
    const auto ours = camera.undistort_pixel({pixels[i].x, pixels[i].y});
    ASSERT_TRUE(ours.has_value());
    EXPECT_NEAR(ours->x(), undistorted[i].x, 1e-6);
    EXPECT_NEAR(ours->y(), undistorted[i].y, 1e-6);
    const auto back = camera.distort_pixel(*ours);
    ASSERT_TRUE(back.has_value());
    EXPECT_NEAR(back->x(), pixels[i].x, 1e-6);
    EXPECT_NEAR(back->y(), pixels[i].y, 1e-6);
  }
}

// Catches: undistortion that claims success where the model folds over (no preimage on the
// central branch) or returns NaN there.
TEST(Camera, UndistortReportsFailureBeyondTheFold) {
  const Distortion d = opencv(-0.3, 0.0, 0.0, 0.0, 0.0);
  // r_d = r (1 - 0.3 r^2) peaks at r = 1/sqrt(0.9), r_d = 0.7027; nothing distorts beyond that.
  Eigen::Vector2d u;
  EXPECT_FALSE(d.undistort({0.75, 0.0}, &u));
  EXPECT_TRUE(u.allFinite());
  EXPECT_TRUE(d.undistort({0.70, 0.0}, &u));
  Eigen::Vector2d back;
  d.distort(u, &back);
  EXPECT_NEAR(back.x(), 0.70, 1e-13);
}

// Catches: a Tsai inverse that solves the wrong cubic or picks the wrong root, returns NaN where
// there is no root, or is not the exact inverse of x_u = x_d (1 + kappa1 r_d^2).
TEST(Camera, TsaiDistortionSolvesTheCubicAndClamps) {
  for (double kappa1 : {-0.4, -0.25, -0.05, 0.0, 0.05, 0.3, 2.0}) {
    const Distortion d = Distortion::tsai(kappa1, 1.02).value();
    for (double x = -1.2; x <= 1.2; x += 0.05) {
      for (double y = -0.9; y <= 0.9; y += 0.05) {
        const Eigen::Vector2d xu(x, y);
        Eigen::Vector2d xd;
        const bool ok = d.distort(xu, &xd);
        ASSERT_TRUE(xd.allFinite()) << kappa1 << " " << x << " " << y;
        if (!ok) {
          // No root: only possible for barrel distortion beyond r_u = 2 / (3 sqrt(-3 kappa1)).
          ASSERT_LT(kappa1, 0.0);
          EXPECT_GT(xu.norm(), 2.0 / (3.0 * std::sqrt(-3.0 * kappa1)) - 1e-12);
          EXPECT_NEAR(xd.norm(), d.tsai_fold_radius(), 1e-12);
          continue;
        }
        // The closed-form direction must give the input back.
        Eigen::Vector2d back;
        EXPECT_TRUE(d.undistort(xd, &back));
        EXPECT_NEAR(back.x(), x, 1e-12);
        EXPECT_NEAR(back.y(), y, 1e-12);
        // The root on the branch through the origin is never beyond the fold.
        EXPECT_LE(xd.norm(), d.tsai_fold_radius() + 1e-12);
      }
    }
  }
  // At the fold itself the double root must be found, not missed.
  const Distortion d = Distortion::tsai(-0.3, 1.0).value();
  const double fold = 1.0 / std::sqrt(0.9);
  Eigen::Vector2d xd;
  EXPECT_TRUE(d.distort({2.0 / 3.0 * fold, 0.0}, &xd));
  EXPECT_NEAR(xd.x(), fold, 1e-6);
  // Distorted points beyond the fold have no undistorted preimage on the central branch.
  Eigen::Vector2d xu;
  EXPECT_FALSE(d.undistort({fold * 1.01, 0.0}, &xu));
  EXPECT_TRUE(xu.allFinite());
}

// Catches: NaN or infinite input reported as a successful (un)distortion, e.g. a back-projected
// ray from a NaN pixel that a caller would trust.
TEST(Camera, NonFiniteInputIsReportedNotPropagatedAsSuccess) {
  const Eigen::Vector2d bad(std::nan(""), 0.1), inf(INFINITY, 0.0);
  for (const Distortion& d :
       {Distortion::none(), opencv(-0.3, 0.1, 0.0, 0.0, 0.0), Distortion::tsai(-0.1, 1.0).value(),
        Distortion::tsai(0.1, 1.0).value()}) {
    Eigen::Vector2d out;
    EXPECT_FALSE(d.distort(bad, &out)) << to_string(d.model());
    EXPECT_FALSE(d.undistort(bad, &out)) << to_string(d.model());
    EXPECT_FALSE(d.distort(inf, &out)) << to_string(d.model());
    EXPECT_FALSE(d.undistort(inf, &out)) << to_string(d.model());
  }
  auto camera =
      Camera::create("cam0", 320, 240, Intrinsics{300, 300, 159.5, 119.5}, Distortion::none(),
                     Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero())
          .value();
  EXPECT_FALSE(camera.back_project(bad).has_value());
  EXPECT_FALSE(camera.project({std::nan(""), 0.0, 1.0}).has_value());
}

// Catches: sx applied twice (it is already part of fx) or dropped from the stored model.
TEST(Camera, TsaiSxIsStoredButNotAppliedAgain) {
  const Intrinsics intrinsics{1.02 * 800.0, 800.0, 320.0, 240.0};
  const Distortion d = Distortion::tsai(0.0, 1.02).value();
  auto camera = Camera::create("tsai", 640, 480, intrinsics, d, Eigen::Matrix3d::Identity(),
                               Eigen::Vector3d::Zero())
                    .value();
  const auto pixel = camera.project({0.1, 0.05, 1.0});
  ASSERT_TRUE(pixel.has_value());
  EXPECT_NEAR(pixel->x(), 1.02 * 800.0 * 0.1 + 320.0, 1e-9);
  EXPECT_NEAR(pixel->y(), 800.0 * 0.05 + 240.0, 1e-9);
  EXPECT_EQ(camera.distortion().sx(), 1.02);
}

// Catches: a back-projected ray that does not pass through the point it came from (wrong
// centre, R instead of R^T, distortion not removed).
TEST(Camera, BackProjectionPassesThroughTheWorldPoint) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.8, 0.8);
  const Intrinsics intrinsics{800.0, 805.0, 640.2, 359.7};
  std::vector<Distortion> models = distortion_sets();
  models.push_back(Distortion::tsai(-0.08, 1.01).value());
  models.push_back(Distortion::tsai(0.1, 0.99).value());
  for (const Distortion& distortion : models) {
    const Camera camera =
        look_at_origin("cam1", {-2.5, 3.0, 2.0}, 1280, 720, intrinsics, distortion);
    EXPECT_NEAR((camera.center() - Eigen::Vector3d(-2.5, 3.0, 2.0)).norm(), 0.0, 1e-12);
    for (int i = 0; i < 200; ++i) {
      const Eigen::Vector3d x(u(rng), u(rng), 1.0 + u(rng));
      const auto pixel = camera.project(x);
      ASSERT_TRUE(pixel.has_value());
      const auto ray = camera.back_project(*pixel);
      ASSERT_TRUE(ray.has_value());
      EXPECT_NEAR(ray->direction.norm(), 1.0, 1e-12);
      const Eigen::Vector3d to_point = x - ray->origin;
      const double off_ray = (to_point - to_point.dot(ray->direction) * ray->direction).norm();
      EXPECT_LT(off_ray, 1e-9) << "model " << to_string(distortion.model());
      EXPECT_GT(to_point.dot(ray->direction), 0.0);
    }
  }
}

// Catches: points behind the camera projected through the pinhole as if in front (they flip
// to the opposite side of the image), and a batch path that disagrees with the exact one.
TEST(Camera, BatchMatchesExactPathAndFlagsPointsBehind) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  const Intrinsics intrinsics{535.0, 532.5, 322.3, 236.9};
  std::vector<Distortion> models = distortion_sets();
  models.push_back(Distortion::tsai(-0.1, 1.0).value());
  for (const Distortion& distortion : models) {
    const Camera camera = look_at_origin("cam0", {3.0, 0.5, 1.5}, 640, 480, intrinsics, distortion);
    std::vector<Eigen::Vector3f> points;
    for (int i = 0; i < 20000; ++i) points.emplace_back(u(rng), u(rng), 1.0f + u(rng));
    points.emplace_back(6.0f, 1.0f, 3.0f);  // behind: the camera looks from (3, .5, 1.5) to 0
    points.push_back(camera.center().cast<float>());  // on the camera plane
    std::vector<Eigen::Vector2f> pixels(points.size());
    std::vector<float> depths(points.size());
    const std::size_t in_front = camera.project_batch(points, pixels, depths);
    EXPECT_EQ(in_front, points.size() - 2);
    double worst = 0.0;
    for (std::size_t i = 0; i < points.size(); ++i) {
      const auto exact = camera.project(points[i].cast<double>());
      const double depth = camera.to_camera(points[i].cast<double>()).z();
      EXPECT_NEAR(depths[i], depth, 1e-5);
      if (!exact) {
        EXPECT_TRUE(std::isnan(pixels[i].x()) && std::isnan(pixels[i].y())) << i;
        continue;
      }
      worst = std::max(worst, (pixels[i].cast<double>() - *exact).norm());
    }
    EXPECT_LT(worst, 2e-3) << to_string(distortion.model());
    EXPECT_FALSE(camera.project({6.0, 1.0, 3.0}).has_value());
    // Partial blocks (the batch works in blocks of 16 points): every length near a multiple.
    for (std::size_t n : {0, 1, 15, 16, 17, 33}) {
      std::vector<Eigen::Vector2f> some(n, Eigen::Vector2f(-1, -1));
      EXPECT_EQ(camera.project_batch(std::span(points).first(n), some), n);
      for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(some[i], pixels[i]) << n << " " << i;
    }
  }
}

// Catches: a different projection convention from the Middlebury dino's published K[R t]
// matrices (real calibrated cameras): x_cam = R x + t, pixel = K x_cam / z, origin top-left.
// Also checks the cameras really ring the object: every view sees the bounding box centre.
TEST(Camera, MatchesMiddleburyDinoProjectionMatrices) {
  const std::filesystem::path par =
      std::filesystem::path(FVV_SHARED_DATA) / "multiview/middlebury-dino/dinoSR_par.txt";
  std::ifstream in(par);
  if (!in) GTEST_SKIP() << "no " << par << " (shared data absent)";
  int count = 0;
  in >> count;
  ASSERT_EQ(count, 16);
  const Eigen::Vector3d box_min(-0.061897, -0.018874, -0.057845);
  const Eigen::Vector3d box_max(0.010897, 0.068227, 0.015495);
  for (int v = 0; v < count; ++v) {
    std::string name;
    Eigen::Matrix3d k, r;
    Eigen::Vector3d t;
    in >> name;
    for (int i = 0; i < 9; ++i) in >> k(i / 3, i % 3);
    for (int i = 0; i < 9; ++i) in >> r(i / 3, i % 3);
    for (int i = 0; i < 3; ++i) in >> t(i);
    ASSERT_TRUE(in) << "malformed line " << v + 1;
    const auto intrinsics = Intrinsics::from_matrix(k);
    ASSERT_TRUE(intrinsics.ok()) << intrinsics.error().message;
    auto camera = Camera::create(fmt::format("dino{:02d}", v), 640, 480, *intrinsics,
                                 Distortion::none(), r, t);
    ASSERT_TRUE(camera.ok()) << camera.error().message;
    Eigen::Matrix<double, 3, 4> rt;
    rt << r, t;
    const Eigen::Matrix<double, 3, 4> p = k * rt;
    for (int corner = 0; corner < 9; ++corner) {
      const Eigen::Vector3d x = corner == 8
                                    ? Eigen::Vector3d(0.5 * (box_min + box_max))
                                    : Eigen::Vector3d(corner & 1 ? box_max.x() : box_min.x(),
                                                      corner & 2 ? box_max.y() : box_min.y(),
                                                      corner & 4 ? box_max.z() : box_min.z());
      const Eigen::Vector3d h = p * x.homogeneous();
      const auto pixel = camera->project(x);
      ASSERT_TRUE(pixel.has_value());
      EXPECT_NEAR(pixel->x(), h.x() / h.z(), 1e-9);
      EXPECT_NEAR(pixel->y(), h.y() / h.z(), 1e-9);
      if (corner == 8) {
        EXPECT_TRUE(camera->in_image(*pixel)) << name;
      }
    }
  }
}

// Catches: invalid calibrations accepted silently (a reflection, a scaled rotation, skew,
// bad ids or sizes) and error messages that do not name the camera.
TEST(Camera, CreateRejectsInvalidParameters) {
  const Intrinsics ok{500, 500, 320, 240};
  const Eigen::Matrix3d r = rotation_from_axis_angle({0.1, -0.2, 0.3});
  const Eigen::Vector3d t(0.1, 0.2, 3.0);
  EXPECT_TRUE(Camera::create("cam0", 640, 480, ok, Distortion::none(), r, t).ok());

  auto c = Camera::create("cam0", 640, 480, ok, Distortion::none(), 1.01 * r, t);
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("camera 'cam0'"), std::string::npos);
  EXPECT_NE(c.error().message.find("orthonormal"), std::string::npos);

  Eigen::Matrix3d reflection = r;
  reflection.row(2) *= -1.0;
  c = Camera::create("cam0", 640, 480, ok, Distortion::none(), reflection, t);
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("reflection"), std::string::npos);

  EXPECT_FALSE(Camera::create("cam 0", 640, 480, ok, Distortion::none(), r, t).ok());
  EXPECT_FALSE(Camera::create("cam0", 0, 480, ok, Distortion::none(), r, t).ok());
  EXPECT_FALSE(Camera::create("cam0", 640, 70000, ok, Distortion::none(), r, t).ok());
  EXPECT_FALSE(
      Camera::create("cam0", 640, 480, Intrinsics{-500, 500, 320, 240}, Distortion::none(), r, t)
          .ok());
  EXPECT_FALSE(
      Camera::create("cam0", 640, 480, Intrinsics{NAN, 500, 320, 240}, Distortion::none(), r, t)
          .ok());
  EXPECT_FALSE(
      Camera::create("cam0", 640, 480, ok, Distortion::none(), r, Eigen::Vector3d(0, INFINITY, 0))
          .ok());

  Eigen::Matrix3d skewed = ok.matrix();
  skewed(0, 1) = 0.5;
  const auto skew = Intrinsics::from_matrix(skewed);
  ASSERT_FALSE(skew.ok());
  EXPECT_NE(skew.error().message.find("skew"), std::string::npos);
  Eigen::Matrix3d bottom = ok.matrix();
  bottom(2, 2) = 2.0;
  EXPECT_FALSE(Intrinsics::from_matrix(bottom).ok());

  EXPECT_FALSE(Distortion::opencv({0, NAN, 0, 0, 0}).ok());
  // Catches: values no camera has accepted (the camera then silently saw nothing): a k1 of 1e6,
  // t of 1e300 m, the principal point 5000 px off a 640 px image.
  EXPECT_TRUE(Camera::create("cam0", 640, 480, ok, Distortion::opencv({-0.4, 0.2, 0.001, -0.001, -0.05}).value(), r, t).ok());
  c = Camera::create("cam0", 640, 480, ok, Distortion::opencv({1e6, 0, 0, 0, 0}).value(), r, t);
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("moves the image's corner by"), std::string::npos) << c.error().message;
  // A narrow lens's large, poorly determined k3 is a lens all the same (f 5000 px: r = 0.08).
  EXPECT_TRUE(Camera::create("cam0", 640, 480, Intrinsics{5000, 5000, 320, 240},
                             Distortion::opencv({0.5, -40, 0, 0, 2000}).value(), r, t).ok());
  c = Camera::create("cam0", 640, 480, ok, Distortion::none(), r, Eigen::Vector3d(0, 0, 1e300));
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("beyond 100000 m"), std::string::npos) << c.error().message;
  c = Camera::create("cam0", 640, 480, Intrinsics{500, 500, -5000, 240}, Distortion::none(), r, t);
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.error().message.find("principal point (-5000, 240)"), std::string::npos) << c.error().message;
  EXPECT_TRUE(Camera::create("cam0", 640, 480, Intrinsics{500, 500, -10, 500}, Distortion::none(), r, t).ok());
  EXPECT_FALSE(Distortion::tsai(0.1, 0.0).ok());
  EXPECT_FALSE(Distortion::tsai(INFINITY, 1.0).ok());
  EXPECT_FALSE(parse_distortion_model("fisheye").ok());
  EXPECT_EQ(parse_distortion_model("tsai").value(), DistortionModel::kTsai);

  auto camera = Camera::create("cam0", 640, 480, ok, Distortion::none(), r, t).value();
  EXPECT_FALSE(camera.set_color_gains({1.0, 0.0, 1.0}).ok());
  EXPECT_FALSE(camera.set_rms_px(-0.1).ok());
  EXPECT_FALSE(camera.set_pose(2.0 * r, t).ok());
  EXPECT_TRUE(camera.set_pose(r.transpose(), t).ok());
}

// Catches: an image extent off by half a pixel (pixel (0,0) is the centre of the top-left
// pixel, so the image spans [-0.5, w - 0.5)).
TEST(Camera, ImageExtentUsesPixelCentres) {
  auto camera =
      Camera::create("cam0", 320, 240, Intrinsics{300, 300, 159.5, 119.5}, Distortion::none(),
                     Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero())
          .value();
  EXPECT_TRUE(camera.in_image({-0.5, -0.5}));
  EXPECT_TRUE(camera.in_image({319.49, 239.49}));
  EXPECT_FALSE(camera.in_image({319.5, 100}));
  EXPECT_FALSE(camera.in_image({100, -0.51}));
  // The optical axis through the principal point hits the centre of a 320x240 image.
  EXPECT_NEAR(camera.project({0, 0, 2})->x(), 159.5, 1e-12);
}

}  // namespace
}  // namespace fvv
