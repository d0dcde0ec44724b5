// The calibration check picture's overlay (rig_picture.h): what it draws must be where the
// calibration projects it, distortion included, or the picture shows a good rig as bad (and a
// bad one as good).
#include "processor/calib/rig_picture.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <utility>

namespace fvv::calib {
namespace {

// A 320x240 camera at `eye` looking at `target`, +Z up, with strong barrel distortion.
Camera looking_at(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d forward = (target - eye).normalized();
  const Eigen::Vector3d right = forward.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d down = forward.cross(right);
  Eigen::Matrix3d R;
  R.row(0) = right;
  R.row(1) = down;
  R.row(2) = forward;
  Intrinsics k;
  k.fx = k.fy = 260;
  k.cx = 159.5;
  k.cy = 119.5;
  auto d = Distortion::opencv({-0.30, 0.05, 0, 0, 0});
  auto cam = Camera::create("cam0", 320, 240, k, *d, R, -R * eye);
  EXPECT_TRUE(cam.ok()) << cam.error().message;
  return *cam;
}

// The picture's pixel (scale 2) of a camera pixel; black outside the picture.
cv::Vec3b at(const cv::Mat& bgr, const Eigen::Vector2d& p) {
  const int y = static_cast<int>(std::lround((p.y() + 0.5) * 2 - 0.5));
  const int x = static_cast<int>(std::lround((p.x() + 0.5) * 2 - 0.5));
  if (x < 0 || y < 0 || x >= bgr.cols || y >= bgr.rows) {
    ADD_FAILURE() << "pixel (" << p.x() << ", " << p.y() << ") is outside the picture";
    return {0, 0, 0};
  }
  return bgr.at<cv::Vec3b>(y, x);
}
bool red(const cv::Vec3b& c) { return c[2] > 150 && c[1] < 120 && c[0] < 120; }
bool green(const cv::Vec3b& c) { return c[1] > 150 && c[2] < 120; }
bool blue(const cv::Vec3b& c) { return c[0] > 150 && c[2] < 120; }

// The pinhole pixel of a world point (no distortion).
Eigen::Vector2d pinhole(const Camera& cam, const Eigen::Vector3d& x) {
  const Eigen::Vector3d c = cam.to_camera(x);
  return (cam.K() * (c / c.z())).head<2>();
}

// Catches: crosses or axes drawn through the pinhole alone (off by pixels away from the image's
// centre on a real lens), axes in the wrong colours or directions, detected corners not drawn
// where they were found.
TEST(RigPicture, OverlayIsWhereTheCalibrationProjects) {
  const Camera cam = looking_at({0.4, -3.0, 1.6}, {0.4, 0, 0});
  // A floor corner towards the image's bottom right, where the distortion moves it by pixels
  // and the pinhole pixel is still on the image.
  const auto ray = cam.back_project({262.0, 192.0});
  ASSERT_TRUE(ray && ray->direction.z() < 0);
  const Eigen::Vector3d corner = ray->origin + ray->direction * ((0.001 - ray->origin.z()) / ray->direction.z());
  const auto p = cam.project(corner);
  const Eigen::Vector2d pin = pinhole(cam, corner);
  ASSERT_TRUE(p && cam.in_image(*p) && cam.in_image(pin));
  ASSERT_GT((pin - *p).norm(), 4.0) << "the test's corner is not where distortion matters";
  const Eigen::Vector2d found(60.0, 200.0);

  cv::Mat bgr(480, 640, CV_8UC3, cv::Scalar(0, 0, 0));
  draw_calibration_overlay(bgr, 2.0, cam, {found}, {corner});
  EXPECT_TRUE(red(at(bgr, *p))) << "the cross is at the distorted projection";
  EXPECT_FALSE(red(at(bgr, pin))) << "not at the pinhole's";
  // The ring around the found corner (radius 4 at scale 2): its right-hand point.
  bool ring = false;
  for (int dx = 3; dx <= 5; ++dx) {
    const cv::Vec3b v = bgr.at<cv::Vec3b>(static_cast<int>(found.y() * 2 + 0.5), static_cast<int>(found.x() * 2 + 0.5) + dx);
    ring = ring || green(v);
  }
  EXPECT_TRUE(ring) << "a ring where the corner was found";

  // The axes, seen by a camera that has the origin near its image's left edge (distortion
  // moves their midpoints by 4 to 7 pixels there): X red, Y green, Z blue.
  const Camera side = looking_at({1.2, -2.4, 1.5}, {1.2, 1.0, 0});
  cv::Mat axes(480, 640, CV_8UC3, cv::Scalar(0, 0, 0));
  draw_calibration_overlay(axes, 2.0, side, {}, {});
  for (const auto& [x, is] : {std::pair<Eigen::Vector3d, bool (*)(const cv::Vec3b&)>{{0.25, 0, 0}, red},
                              {{0, 0.25, 0}, green}, {{0, 0, 0.25}, blue}}) {
    const auto q = side.project(x);
    ASSERT_TRUE(q && side.in_image(*q));
    EXPECT_GT((pinhole(side, x) - *q).norm(), 3.0) << x.transpose();
    EXPECT_TRUE(is(at(axes, *q))) << "the axis through " << x.transpose();
  }
}

// Catches: a sheet that cannot hold its tiles (portrait cameras, or cameras of several sizes:
// the plan's slot was as wide as the tiles were high, and OpenCV threw after calibration.json
// was written, so the command failed).
TEST(RigPicture, SheetHoldsTilesOfAnyShape) {
  CameraRig rig;
  rig.cameras.push_back(looking_at({0, -3, 1.5}, {0, 0, 0}));
  std::vector<cv::Mat> portrait(7, cv::Mat(640, 480, CV_8UC3, cv::Scalar(10, 10, 10)));
  cv::Mat sheet = compose_calibration_sheet(portrait, rig, {});
  EXPECT_EQ(sheet.cols, 4 * 480);
  EXPECT_EQ(sheet.rows, 2 * 640);
  std::vector<cv::Mat> mixed = {cv::Mat(480, 640, CV_8UC3), cv::Mat(600, 300, CV_8UC3), cv::Mat(240, 320, CV_8UC3)};
  sheet = compose_calibration_sheet(mixed, rig, {});
  EXPECT_EQ(sheet.cols, 4 * 640);
  EXPECT_EQ(sheet.rows, 600);
}

// Catches: a plan that loses cameras off its edge (scaled for the nearest camera only).
TEST(RigPicture, PlanShowsEveryCamera) {
  CameraRig rig;
  rig.cameras.push_back(looking_at({-9.0, 0.5, 1.5}, {0, 0, 0}));
  rig.cameras.push_back(looking_at({0.5, 9.0, 1.5}, {0, 0, 0}));
  rig.cameras.push_back(looking_at({9.0, -0.5, 1.5}, {0, 0, 0}));
  const int size = 400;
  const cv::Mat plan = draw_rig_plan(rig, {}, size);
  ASSERT_EQ(plan.rows, size);
  int left = 0, top = 0, right = 0;
  for (int y = 0; y < size; ++y) {
    for (int x = 0; x < size; ++x) {
      const cv::Vec3b v = plan.at<cv::Vec3b>(y, x);
      if (!(v[2] > 200 && v[1] > 180 && v[0] < 80)) continue;  // the cameras' yellow
      left += x < size / 4;
      right += x >= 3 * size / 4;
      top += y < size / 4;
    }
  }
  EXPECT_GE(left, 30) << "the camera at x = -9 m";
  EXPECT_GE(right, 30) << "the camera at x = +9 m";
  EXPECT_GE(top, 30) << "the camera at y = +9 m";
}

}  // namespace
}  // namespace fvv::calib
