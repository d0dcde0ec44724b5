// ChArUco targets for `fvv calibrate intrinsics`: the pattern spec, detection, and the whole
// calibration (calibrate_intrinsics, the function the command runs) on synthetic images with a
// known camera. The images are rendered here, independently of the detector: OpenCV draws the
// board, and every output pixel (2x2 samples) is mapped back through the true lens (Tsai's
// radial model, closed form in that direction) and the true pose onto the board plane, where the
// board image is sampled (bilinear, then the samples averaged); then Gaussian grey noise.
// Fifteen poses, five of them partly out of the frame, so that a third of the views are subsets
// of the corners. FVV_CHARUCO_TAKE=DIR keeps the images (to run the command on them).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/test_temp_dir.h"
#include "processor/calib/charuco.h"
#include "processor/calib/target.h"

namespace fvv::calib {
namespace {

constexpr int kCharucoW = 640, kCharucoH = 480;
constexpr int kPxPerSquare = 80, kMargin = 40;  // the drawn board image
constexpr double kFx = 612.0, kFy = 600.0, kCx = 327.4, kCy = 233.8;  // sx = 1.02
constexpr double kKappa1 = 0.08;  // barrel: about 9 px at the image corners
constexpr double kNoiseGrey = 2.0;  // sigma, 8-bit grey levels

CharucoPattern board_pattern() { return parse_charuco_pattern("charuco:9x7:30:22").value(); }

// cam_from_board that puts the board's centre at (ox, oy, depth) metres in the camera frame,
// the board turned by rx, ry, rz degrees (about the camera's x, y, z axes) from facing it.
Camera true_camera(double rx, double ry, double rz, double ox, double oy, double depth) {
  const CharucoPattern p = board_pattern();
  const double deg = M_PI / 180.0;
  const Eigen::Matrix3d R = (Eigen::AngleAxisd(rx * deg, Eigen::Vector3d::UnitX()) *
                             Eigen::AngleAxisd(ry * deg, Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(rz * deg, Eigen::Vector3d::UnitZ()))
                                .toRotationMatrix();
  const Eigen::Vector3d centre(0.5 * p.squares_x * p.square_m, 0.5 * p.squares_y * p.square_m, 0.0);
  const Eigen::Vector3d t = Eigen::Vector3d(ox, oy, depth) - R * centre;
  return Camera::create("truth", kCharucoW, kCharucoH, {kFx, kFy, kCx, kCy}, Distortion::tsai(kKappa1, kFx / kFy).value(),
                        R, t)
      .value();
}

constexpr int kS = 2;  // samples per pixel along each axis

// The undistorted normalized coordinates (core/camera.h's Tsai model, closed form in this
// direction: x_u = x_d (1 + kappa1 r_d^2)) of every sample of the kS-times finer grid; sample
// (i, j) is at pixel ((i + 0.5) / kS - 0.5, (j + 0.5) / kS - 0.5), so kS x kS samples are centred
// on each pixel. Shared by all views (one lens); the per-view work is then OpenCV's.
cv::Mat undistorted_grid() {
  cv::Mat grid(kCharucoH * kS, kCharucoW * kS, CV_32FC2);
  for (int j = 0; j < grid.rows; ++j) {
    for (int i = 0; i < grid.cols; ++i) {
      const double xd = ((i + 0.5) / kS - 0.5 - kCx) / kFx, yd = ((j + 0.5) / kS - 0.5 - kCy) / kFy;
      const double scale = 1.0 + kKappa1 * (xd * xd + yd * yd);
      grid.at<cv::Vec2f>(j, i) = {static_cast<float>(xd * scale), static_cast<float>(yd * scale)};
    }
  }
  return grid;
}

// The view of the board through `cam` (pose cam_from_board, the lens of undistorted_grid()),
// 8-bit grey; background grey 110 where the ray misses the board image. Every pose of the test
// keeps the board's horizon outside the field of view, so each ray meets the board's plane in
// front of the camera and the plane-to-plane homography is the whole mapping.
cv::Mat render(const cv::Mat& board, const cv::Mat& grid, const Camera& cam) {
  const CharucoPattern p = board_pattern();
  // Board-image pixel from board metres (draw_charuco_board), times board from normalized
  // image coordinates (the inverse of [r1 r2 t]).
  const double to_px = kPxPerSquare / p.square_m;
  Eigen::Matrix3d A;
  A << to_px, 0, kMargin - 0.5, 0, to_px, kMargin - 0.5, 0, 0, 1;
  Eigen::Matrix3d H;
  H << cam.rotation().col(0), cam.rotation().col(1), cam.translation();
  const Eigen::Matrix3d M = A * H.inverse();
  cv::Mat m(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m.at<double>(r, c) = M(r, c);
  }
  cv::Mat map, fine, out;
  cv::perspectiveTransform(grid, map, m);
  cv::remap(board, fine, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(110));
  cv::resize(fine, out, cv::Size(kCharucoW, kCharucoH), 0, 0, cv::INTER_AREA);
  cv::Mat noise(kCharucoH, kCharucoW, CV_16S);
  cv::randn(noise, 0, kNoiseGrey);
  out.convertTo(out, CV_16S);
  out += noise;
  out.convertTo(out, CV_8U);
  return out;
}

struct Pose {
  double rx, ry, rz, ox, oy, depth;
};
// Tilts up to 40 degrees (focal length and principal point need them), distances 0.33..0.55 m;
// the last five put part of the board outside the frame (17-27 of the 48 corners stay in view).
const Pose kPoses[] = {
    {0, 0, 0, 0, 0, 0.50},          {30, 0, 5, 0, 0, 0.45},         {-30, 0, -5, 0, 0.01, 0.45},
    {0, 35, 10, 0.01, 0, 0.45},     {0, -35, -10, -0.01, 0, 0.45},  {25, 25, 20, 0, 0, 0.42},
    {-25, 25, -15, 0.02, 0, 0.42},  {25, -25, 30, -0.02, 0, 0.42},  {-20, -30, 0, 0, 0.01, 0.40},
    {10, 40, 0, 0, 0, 0.48},        {20, 10, 0, 0.17, 0, 0.40},     {-15, -10, 10, -0.17, 0.02, 0.38},
    {10, -20, -5, 0.02, 0.13, 0.36}, {-25, 15, 0, 0, -0.14, 0.36},  {15, 20, 45, 0.14, 0.10, 0.40},
};

// The rendered take, shared by the tests: 15 board views, one view with the board nearly out of
// the frame (too few corners), one without the board; PNG files as the command reads them.
class CharucoTake : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // FVV_CHARUCO_TAKE=DIR keeps the images there (to run `fvv calibrate intrinsics` on them).
    if (const char* keep = std::getenv("FVV_CHARUCO_TAKE")) {
      path_ = keep;
      std::filesystem::create_directories(path_);
    } else {
      dir_ = new testing::TempDir("fvv_charuco");
      path_ = dir_->path();
    }
    const cv::Mat board = draw_charuco_board(board_pattern(), kPxPerSquare, kMargin).value();
    cv::theRNG().state = 7;  // the noise
    const cv::Mat grid = undistorted_grid();
    auto write = [&](const std::string& name, const cv::Mat& img) {
      const std::string path = (path_ / name).string();
      EXPECT_TRUE(cv::imwrite(path, img)) << path;
      return path;
    };
    int k = 0;
    for (const Pose& p : kPoses) {
      char name[32];
      std::snprintf(name, sizeof name, "view%02d.png", k++);
      const Camera cam = true_camera(p.rx, p.ry, p.rz, p.ox, p.oy, p.depth);
      good_.push_back(write(name, render(board, grid, cam)));
      truth_.push_back(cam);
    }
    corner_ = write("corner.png", render(board, grid, true_camera(0, 0, 0, 0.30, 0.23, 0.45)));
    cv::Mat blank(kCharucoH, kCharucoW, CV_8U, cv::Scalar(110));
    cv::randn(blank, 110, kNoiseGrey);
    blank_ = write("blank.png", blank);
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }

  static std::vector<std::string> all_files() {
    std::vector<std::string> f = good_;
    f.push_back(corner_);
    f.push_back(blank_);
    return f;
  }

  // Calibrates the whole take with `method` and checks the recovery against the truth.
  static void check_recovery(Method method) {
    const auto target = parse_target("charuco:9x7:30:22").value();
    CalibrateOptions o;
    o.method = method;
    auto r = calibrate_intrinsics(all_files(), target, DetectOptions{}, o);
    ASSERT_TRUE(r.ok()) << r.error().message;
    const Intrinsics& K = r->camera->intrinsics();
    std::fprintf(stderr,
                 "  %s: fx %.3f (%+.3f %%) fy %.3f (%+.3f %%) cx %.3f (%+.3f px) cy %.3f (%+.3f px) "
                 "RMS %.4f px, %d points in %zu views\n",
                 std::string(to_string(method)).c_str(), K.fx, 100 * (K.fx / kFx - 1), K.fy,
                 100 * (K.fy / kFy - 1), K.cx, K.cx - kCx, K.cy, K.cy - kCy, r->rms_px, r->points,
                 r->views.size());
    // Focal lengths within 0.5 %, principal point within 1 px: corner ids mapped to the wrong
    // board points (ids off by one gave fx +143 %), fx and fy swapped (2 %), or a principal point
    // held at the image centre (7.9 px and 5.7 px off here) miss these. (A mirrored board frame
    // calibrates as well as the true one: DetectedCornersLieOnTheTrueProjectionOfTheirIds
    // catches that.)
    EXPECT_NEAR(K.fx / kFx, 1.0, 0.005);
    EXPECT_NEAR(K.fy / kFy, 1.0, 0.005);
    EXPECT_NEAR(K.cx, kCx, 1.0);
    EXPECT_NEAR(K.cy, kCy, 1.0);
    // Sub-pixel corners: ids mapped to the wrong object points, or the marker corners used in
    // place of the chessboard corners, give RMS of pixels.
    EXPECT_LT(r->rms_px, 0.3);
    // The lens: the displacement the calibrated model removes at each pixel of the central 90 %
    // of the image matches the true one (up to 9 px at the corners here); a distortion with the
    // wrong sign or a dropped term misses by pixels at the edges.
    double worst = 0;
    for (int v = 24; v < kCharucoH - 24; v += 16) {
      for (int u = 32; u < kCharucoW - 32; u += 16) {
        const auto fit = r->camera->undistort_pixel({u, v});
        const auto truth = truth_[0].undistort_pixel({u, v});
        ASSERT_TRUE(fit && truth);
        worst = std::max(worst, (*fit - *truth).norm());  // (fit - p) - (truth - p)
      }
    }
    std::fprintf(stderr, "  %s: lens displacement within %.3f px of the truth over the central 90 %%\n",
                 std::string(to_string(method)).c_str(), worst);
    EXPECT_LT(worst, 0.5);
    // Every board view is used (partial views dropped, or refused by the calibration, fail
    // here); the partial ones really are partial (else this test would not exercise per-view
    // subsets); the two unusable images are in the report with the reason.
    int partial = 0, kept = 0;
    for (const auto& v : r->views) {
      if (v.name == corner_) {
        EXPECT_TRUE(v.rejected);
        EXPECT_NE(v.reason.find("need at least 6"), std::string::npos) << v.reason;
      } else if (v.name == blank_) {
        EXPECT_TRUE(v.rejected);
        EXPECT_NE(v.reason.find("not found"), std::string::npos) << v.reason;
      } else {
        EXPECT_FALSE(v.rejected) << v.name << ": " << v.reason;
        kept += !v.rejected;
        partial += v.points < board_pattern().inner_corners();
      }
    }
    EXPECT_EQ(kept, 15);
    EXPECT_GE(partial, 5);
    EXPECT_EQ(r->views.size(), 17u);
  }

  static testing::TempDir* dir_;
  static std::filesystem::path path_;
  static std::vector<std::string> good_;
  static std::vector<Camera> truth_;
  static std::string corner_, blank_;
};
testing::TempDir* CharucoTake::dir_ = nullptr;
std::filesystem::path CharucoTake::path_;
std::vector<std::string> CharucoTake::good_;
std::vector<Camera> CharucoTake::truth_;
std::string CharucoTake::corner_, CharucoTake::blank_;

// Every detected corner lies on the true projection of the board point its id names. Catches a
// wrong id -> object point mapping (OpenCV 4.6's y-up board frame taken as y-down puts corners
// squares away), a board image drawn in another layout than the detector expects (no corners),
// and a detector that returns the markers' corners or unrefined corners (tenths of a pixel).
TEST_F(CharucoTake, DetectedCornersLieOnTheTrueProjectionOfTheirIds) {
  const CharucoPattern p = board_pattern();
  const auto object = charuco_object_points(p);
  double sum = 0, worst = 0;
  int n = 0;
  for (size_t k = 0; k < good_.size(); ++k) {
    const cv::Mat grey = cv::imread(good_[k], cv::IMREAD_GRAYSCALE);
    const CharucoDetection d = find_charuco(grey, p);
    ASSERT_GE(d.ids.size(), 10u) << good_[k];
    ASSERT_TRUE(std::is_sorted(d.ids.begin(), d.ids.end()));
    for (size_t i = 0; i < d.ids.size(); ++i) {
      const auto truth = truth_[k].project(object[d.ids[i]]);
      ASSERT_TRUE(truth.has_value());
      const double e = (*truth - d.corners[i]).norm();
      sum += e * e;
      worst = std::max(worst, e);
      ++n;
    }
  }
  const double rms = std::sqrt(sum / n);
  std::fprintf(stderr, "  detection vs truth: %d corners, RMS %.4f px, worst %.4f px\n", n, rms, worst);
  EXPECT_LT(rms, 0.15);
  EXPECT_LT(worst, 0.6);
  // The fronto-parallel view shows the whole board.
  EXPECT_EQ(find_charuco(cv::imread(good_[0], cv::IMREAD_GRAYSCALE), p).ids.size(),
            static_cast<size_t>(p.inner_corners()));
}

TEST_F(CharucoTake, ZhangRecoversTheTrueCamera) { check_recovery(Method::kZhang); }

TEST_F(CharucoTake, TsaiRecoversTheTrueCamera) { check_recovery(Method::kTsai); }

// The command's errors on ChArUco takes: a take without the board says "never found" and names
// the dictionary (not a calibration error); two usable views are too few for Zhang, and say so.
TEST_F(CharucoTake, TakesWithoutEnoughViewsFailClearly) {
  const auto target = parse_target("charuco:9x7:30:22").value();
  auto none = calibrate_intrinsics({blank_, blank_}, target, DetectOptions{}, CalibrateOptions{});
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.error().code, ErrorCode::kNotFound);
  EXPECT_NE(none.error().message.find("never found"), std::string::npos) << none.error().message;
  EXPECT_NE(none.error().message.find("DICT_5X5_100"), std::string::npos) << none.error().message;
  // Another dictionary than the printed one: no marker decodes, the same error.
  const auto other = parse_target("charuco:9x7:30:22:DICT_4X4_50").value();
  auto wrong = calibrate_intrinsics({good_[0]}, other, DetectOptions{}, CalibrateOptions{});
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.error().message.find("never found"), std::string::npos) << wrong.error().message;
  auto two = calibrate_intrinsics({good_[0], good_[1], corner_}, target, DetectOptions{}, CalibrateOptions{});
  ASSERT_FALSE(two.ok());
  EXPECT_NE(two.error().message.find("too few views"), std::string::npos) << two.error().message;
  EXPECT_NE(two.error().message.find("need at least 6"), std::string::npos) << two.error().message;
}

// Views the methods cannot use are refused with the reason, before calibration: fewer than 6
// corners, or corners on one line of the board (a row, a column, a diagonal), which give no
// homography (cv::calibrateCamera would throw, Tsai's linear stage has rank < 5).
TEST(CharucoPointView, RefusesTooFewAndCollinearCorners) {
  const CharucoPattern p = board_pattern();  // 8 x 6 inner corners
  auto detection = [](std::vector<int> ids) {
    CharucoDetection d;
    d.markers = 4;
    d.ids = ids;
    for (size_t i = 0; i < ids.size(); ++i) d.corners.emplace_back(100.0 + 10 * i, 100.0 + 3 * i);
    return d;
  };
  auto row = charuco_point_view("row", detection({8, 9, 10, 11, 12, 13, 14}), p);
  ASSERT_FALSE(row.ok());
  EXPECT_NE(row.error().message.find("one line"), std::string::npos) << row.error().message;
  auto column = charuco_point_view("column", detection({1, 9, 17, 25, 33, 41}), p);
  ASSERT_FALSE(column.ok());
  auto diagonal = charuco_point_view("diagonal", detection({0, 9, 18, 27, 36, 45}), p);
  ASSERT_FALSE(diagonal.ok());
  auto few = charuco_point_view("few", detection({0, 1, 8, 9, 10}), p);
  ASSERT_FALSE(few.ok());
  EXPECT_NE(few.error().message.find("5 ChArUco corner(s)"), std::string::npos) << few.error().message;
  CharucoDetection nothing;
  EXPECT_NE(charuco_point_view("none", nothing, p).error().message.find("not found"), std::string::npos);
  // Two rows are fine, and each id gets its own board point (x along the row, y down).
  auto ok = charuco_point_view("ok", detection({0, 1, 2, 8, 9, 10}), p);
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  EXPECT_EQ(ok->object.size(), 6u);
  EXPECT_NEAR((ok->object[1] - ok->object[0]).x(), 0.03, 1e-12);
  EXPECT_NEAR(std::abs((ok->object[3] - ok->object[0]).y()), 0.03, 1e-12);
}

// The spec: what it means, and an error naming the wrong part for every malformed form.
// Catches squares read as inner corners, millimetres as metres, a silently ignored dictionary,
// and a bad spec that reaches the detector (where it would only show as "never found").
TEST(CharucoPattern, ParsesTheSpecAndNamesWhatIsWrong) {
  auto p = parse_charuco_pattern("charuco:9x7:30:22");
  ASSERT_TRUE(p.ok()) << p.error().message;
  EXPECT_EQ(p->squares_x, 9);
  EXPECT_EQ(p->squares_y, 7);
  EXPECT_EQ(p->inner_corners(), 48);
  EXPECT_DOUBLE_EQ(p->square_m, 0.030);
  EXPECT_DOUBLE_EQ(p->marker_m, 0.022);
  EXPECT_EQ(p->dictionary, "DICT_5X5_100");
  auto d = parse_charuco_pattern("charuco:5x4:40:30:dict_4x4_50");
  ASSERT_TRUE(d.ok()) << d.error().message;
  EXPECT_EQ(d->dictionary, "DICT_4X4_50");
  EXPECT_EQ(d->dictionary_id, 0);
  EXPECT_EQ(parse_charuco_pattern("charuco:5x4:40:30:APRILTAG_36h11")->dictionary, "DICT_APRILTAG_36h11");
  struct Bad {
    const char* spec;
    const char* needle;
  };
  for (const Bad& b : {Bad{"charuco:9x7:30", "missing fields"}, Bad{"charuco:9x7:30:22:DICT_4X4_50:x", "too many"},
                       Bad{"charuco:97:30:22", "needs an 'x'"}, Bad{"charuco:9xa:30:22", "integers"},
                       Bad{"charuco:2x7:30:22", "3..100"}, Bad{"charuco:3x3:30:22", "only 4 inner corners"},
                       Bad{"charuco:9x7:0:22", "SQUARE_MM"}, Bad{"charuco:9x7:30:-2", "MARKER_MM"},
                       Bad{"charuco:9x7:30:30", "must be smaller than its square"},
                       Bad{"charuco:9x7:30:22:DICT_9X9_7", "unknown dictionary 'DICT_9X9_7'"},
                       Bad{"charuco:15x15:30:22:DICT_4X4_50", "needs 112 markers but DICT_4X4_50 has only 50"}}) {
    auto r = parse_charuco_pattern(b.spec);
    ASSERT_FALSE(r.ok()) << b.spec;
    EXPECT_EQ(r.error().code, ErrorCode::kInvalidArgument);
    EXPECT_NE(r.error().message.find(b.needle), std::string::npos) << b.spec << ": " << r.error().message;
    EXPECT_NE(r.error().message.find("charuco:SQUARESxSQUARES:SQUARE_MM:MARKER_MM"), std::string::npos);
  }
  EXPECT_NE(parse_charuco_pattern("charuco:9x7:30:22:X").error().message.find("DICT_APRILTAG_36h11"),
            std::string::npos);
  // parse_target dispatches on the type; the rig's chessboard-only parser says where ChArUco goes.
  EXPECT_EQ(parse_target("charuco:9x7:30:22")->kind, TargetPattern::Kind::kCharuco);
  EXPECT_EQ(parse_target("chessboard:9x6:25")->chessboard.cols, 9);
  EXPECT_NE(parse_target("aruco:9x7").error().message.find("unknown target type 'aruco'"), std::string::npos);
  EXPECT_NE(parse_pattern("charuco:9x7:30:22").error().message.find("fvv calibrate intrinsics"),
            std::string::npos);
}

}  // namespace
}  // namespace fvv::calib
