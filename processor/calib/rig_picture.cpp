#include "processor/calib/rig_picture.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "core/image.h"

namespace fvv::calib {
namespace {

const cv::Scalar kRed{40, 40, 255}, kGreen{60, 220, 60}, kBlue{255, 120, 40}, kGrid{200, 200, 200};
const cv::Scalar kWhite{255, 255, 255}, kYellow{0, 220, 255};

cv::Point2d to_cv(const Eigen::Vector2d& p, double scale) {
  // Pixel (0, 0) is the centre of the top-left pixel (core/camera.h); a picture scaled by s has
  // that centre at (s - 1) / 2.
  return {(p.x() + 0.5) * scale - 0.5, (p.y() + 0.5) * scale - 0.5};
}

// A world point's pixel when it projects onto the image. Judged by where the point lies in the
// undistorted (pinhole) image against the image's own outline there: polynomial distortion folds
// points far outside the field of view back into the image, which would draw lines across the
// picture, while barrel distortion shows points in the corners whose pinhole pixel is outside.
class Projector {
 public:
  explicit Projector(const Camera& camera) : camera_(camera) {
    const double w = camera.width() - 1, h = camera.height() - 1;
    for (const Eigen::Vector2d& q : {Eigen::Vector2d(0, 0), Eigen::Vector2d(w / 2, 0), Eigen::Vector2d(w, 0),
                                     Eigen::Vector2d(w, h / 2), Eigen::Vector2d(w, h), Eigen::Vector2d(w / 2, h),
                                     Eigen::Vector2d(0, h), Eigen::Vector2d(0, h / 2)}) {
      Eigen::Vector2d n;
      if (!camera.normalized_from_pixel(q, &n)) {
        const Intrinsics& k = camera.intrinsics();
        n = {(q.x() - k.cx) / k.fx, (q.y() - k.cy) / k.fy};
      }
      lo_ = lo_.cwiseMin(n);
      hi_ = hi_.cwiseMax(n);
    }
    const Eigen::Vector2d margin = 0.03 * (hi_ - lo_);
    lo_ -= margin;
    hi_ += margin;
  }
  std::optional<Eigen::Vector2d> operator()(const Eigen::Vector3d& x) const {
    const Eigen::Vector3d c = camera_.to_camera(x);
    if (!(c.z() > 0.05)) return std::nullopt;
    const Eigen::Vector2d n = c.head<2>() / c.z();
    if (n.x() < lo_.x() || n.y() < lo_.y() || n.x() > hi_.x() || n.y() > hi_.y()) return std::nullopt;
    return camera_.project(x);
  }

 private:
  const Camera& camera_;
  Eigen::Vector2d lo_ = Eigen::Vector2d::Constant(1e9), hi_ = Eigen::Vector2d::Constant(-1e9);
};

// A world segment drawn through the camera in pieces, so that distortion bends it as it should.
void draw_world_segment(cv::Mat& bgr, double scale, const Projector& project, const Eigen::Vector3d& a,
                        const Eigen::Vector3d& b, const cv::Scalar& colour, int thickness, int pieces) {
  std::optional<Eigen::Vector2d> prev = project(a);
  for (int k = 1; k <= pieces; ++k) {
    const Eigen::Vector3d x = a + (b - a) * (static_cast<double>(k) / pieces);
    const std::optional<Eigen::Vector2d> next = project(x);
    if (prev && next) {
      cv::line(bgr, to_cv(*prev, scale), to_cv(*next, scale), colour, thickness, cv::LINE_AA);
    }
    prev = next;
  }
}

}  // namespace

void draw_calibration_overlay(cv::Mat& bgr, double scale, const Camera& camera,
                              const std::vector<Eigen::Vector2d>& detected,
                              const std::vector<Eigen::Vector3d>& world) {
  const Projector project(camera);
  // The floor's 1 m grid, 4 m around the origin.
  for (int k = -4; k <= 4; ++k) {
    draw_world_segment(bgr, scale, project, {k * 1.0, -4.0, 0}, {k * 1.0, 4.0, 0}, kGrid, 1, 64);
    draw_world_segment(bgr, scale, project, {-4.0, k * 1.0, 0}, {4.0, k * 1.0, 0}, kGrid, 1, 64);
  }
  // Where the camera found the floor board's corners, then where the calibration puts them.
  const int r = std::max(3, static_cast<int>(std::lround(1.5 * scale)));
  for (const Eigen::Vector2d& p : detected) cv::circle(bgr, to_cv(p, scale), r + 1, kGreen, 1, cv::LINE_AA);
  for (const Eigen::Vector3d& x : world) {
    if (auto p = project(x)) {
      const cv::Point2d c = to_cv(*p, scale);
      cv::line(bgr, c - cv::Point2d(r, 0), c + cv::Point2d(r, 0), kRed, 1, cv::LINE_AA);
      cv::line(bgr, c - cv::Point2d(0, r), c + cv::Point2d(0, r), kRed, 1, cv::LINE_AA);
    }
  }
  // The world axes at the origin, on the floor.
  const Eigen::Vector3d o = Eigen::Vector3d::Zero();
  const int w = std::max(1, static_cast<int>(std::lround(scale)));
  draw_world_segment(bgr, scale, project, o, {0.5, 0, 0}, kRed, w + 1, 16);
  draw_world_segment(bgr, scale, project, o, {0, 0.5, 0}, kGreen, w + 1, 16);
  draw_world_segment(bgr, scale, project, o, {0, 0, 0.5}, kBlue, w + 1, 16);
}

cv::Mat draw_rig_plan(const CameraRig& rig, const std::vector<Eigen::Vector3d>& floor_world, int size) {
  cv::Mat plan(size, size, CV_8UC3, cv::Scalar(40, 40, 40));
  double reach = 1.0;
  for (const Camera& c : rig.cameras) {
    reach = std::max({reach, std::abs(c.center().x()), std::abs(c.center().y())});
  }
  reach = std::ceil(reach + 0.5);
  const double ppm = (size / 2.0 - 16) / reach;  // pixels per metre
  auto px = [&](double x, double y) { return cv::Point2d(size / 2.0 + x * ppm, size / 2.0 - y * ppm); };
  for (int k = -static_cast<int>(reach); k <= static_cast<int>(reach); ++k) {
    cv::line(plan, px(k, -reach), px(k, reach), cv::Scalar(90, 90, 90), 1, cv::LINE_AA);
    cv::line(plan, px(-reach, k), px(reach, k), cv::Scalar(90, 90, 90), 1, cv::LINE_AA);
  }
  if (!floor_world.empty()) {
    double x0 = 1e9, x1 = -1e9, y0 = 1e9, y1 = -1e9;
    for (const auto& p : floor_world) {
      x0 = std::min(x0, p.x());
      x1 = std::max(x1, p.x());
      y0 = std::min(y0, p.y());
      y1 = std::max(y1, p.y());
    }
    cv::rectangle(plan, px(x0, y1), px(x1, y0), kWhite, 1, cv::LINE_AA);
  }
  cv::arrowedLine(plan, px(0, 0), px(0.5, 0), kRed, 2, cv::LINE_AA, 0, 0.2);
  cv::arrowedLine(plan, px(0, 0), px(0, 0.5), kGreen, 2, cv::LINE_AA, 0, 0.2);
  for (const Camera& c : rig.cameras) {
    const Eigen::Vector3d p = c.center();
    Eigen::Vector3d a = c.optical_axis();
    a.z() = 0;
    const cv::Point2d at = px(p.x(), p.y());
    if (a.norm() > 1e-6) {
      a = a.normalized() * 0.6;
      cv::line(plan, at, px(p.x() + a.x(), p.y() + a.y()), kYellow, 1, cv::LINE_AA);
    }
    cv::circle(plan, at, 4, kYellow, cv::FILLED, cv::LINE_AA);
    const std::string label = fmt::format("{} {:.1f} m", c.id(), p.z());
    int baseline = 0;
    const cv::Size text = cv::getTextSize(label, cv::FONT_HERSHEY_SIMPLEX, 0.4, 1, &baseline);
    const bool left = at.x + 6 + text.width > size - 4;  // a camera at the right edge: label on its left
    cv::putText(plan, label, at + cv::Point2d(left ? -6 - text.width : 6, -6), cv::FONT_HERSHEY_SIMPLEX, 0.4,
                kWhite, 1, cv::LINE_AA);
  }
  cv::putText(plan, fmt::format("from above, 1 m grid; X red, Y green; camera heights"), {6, size - 8},
              cv::FONT_HERSHEY_SIMPLEX, 0.4, kWhite, 1, cv::LINE_AA);
  return plan;
}

cv::Mat compose_calibration_sheet(const std::vector<cv::Mat>& camera_tiles, const CameraRig& rig,
                                  const std::vector<Eigen::Vector3d>& floor_world) {
  int tile_w = 320, tile_h = 240;
  for (const cv::Mat& t : camera_tiles) {
    tile_w = std::max(tile_w, t.cols);
    tile_h = std::max(tile_h, t.rows);
  }
  // The plan: a square as large as the slot allows, in the middle of it.
  cv::Mat plan_slot(tile_h, tile_w, CV_8UC3, cv::Scalar(40, 40, 40));
  const int side = std::min(tile_w, tile_h);
  draw_rig_plan(rig, floor_world, side).copyTo(plan_slot(cv::Rect((tile_w - side) / 2, (tile_h - side) / 2, side, side)));
  const char* legend[] = {"floor board: green rings where each camera found its corners,",
                          "red crosses where the calibration puts them;",
                          "axes at the origin X red, Y green, Z blue (0.5 m); floor grid 1 m"};
  for (int i = 0; i < 3; ++i) {
    cv::putText(plan_slot, legend[i], {6, 16 + 16 * i}, cv::FONT_HERSHEY_SIMPLEX, 0.4, kWhite, 1, cv::LINE_AA);
  }
  std::vector<const cv::Mat*> tiles;
  for (const cv::Mat& t : camera_tiles) tiles.push_back(&t);
  tiles.push_back(&plan_slot);
  const int columns = std::min<int>(4, static_cast<int>(tiles.size()));
  const int rows = (static_cast<int>(tiles.size()) + columns - 1) / columns;
  cv::Mat sheet(rows * tile_h, columns * tile_w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (std::size_t i = 0; i < tiles.size(); ++i) {
    const int x = static_cast<int>(i % columns) * tile_w, y = static_cast<int>(i / columns) * tile_h;
    tiles[i]->copyTo(sheet(cv::Rect(x, y, tiles[i]->cols, tiles[i]->rows)));
  }
  return sheet;
}

Result<cv::Mat> rig_calibration_picture(const Session& session, const RigCalibrationReport& report) {
  try {
    std::vector<cv::Mat> tiles;
    for (std::size_t c = 0; c < report.cameras.size() && c < report.rig.cameras.size(); ++c) {
      const Camera& camera = report.rig.cameras[c];
      const RigCameraReport& cr = report.cameras[c];
      // About 640 pixels wide whatever the camera's size: 320x240 at twice its size, 2448x2048 at a
      // quarter (marks and text stay readable on the whole sheet).
      const double scale = std::clamp(std::round(640.0 / camera.width() * 4) / 4, 0.1, 4.0);
      cv::Mat bgr(std::max(1, static_cast<int>(camera.height() * scale)), std::max(1, static_cast<int>(camera.width() * scale)),
                  CV_8UC3, cv::Scalar(0, 0, 0));
      // A camera whose view cannot be shown is a note on its tile, not a failure of the picture.
      std::string note;
      auto view = [&]() -> Status {
        FVV_ASSIGN_OR_RETURN(auto log, session.open_log(camera.id(), LogKind::kCalibration));
        const auto record = log->find_by_trigger(report.floor_trigger);
        if (!record) return make_error(ErrorCode::kNotFound, "no record of the floor frame");
        FVV_ASSIGN_OR_RETURN(const Image img, log->read(*record));
        FVV_ASSIGN_OR_RETURN(Image rgb, convert(img, PixelFormat::kRgb8));
        cv::Mat v;
        cv::cvtColor(as_mat(rgb), v, cv::COLOR_RGB2BGR);
        cv::resize(v, bgr, bgr.size(), 0, 0, scale >= 1 ? cv::INTER_NEAREST : cv::INTER_AREA);
        return {};
      }();
      if (!view.ok()) note = "  (" + view.error().message + ")";
      draw_calibration_overlay(bgr, scale, camera, cr.floor_corners, report.floor_corners_world);
      cv::putText(bgr, fmt::format("{}  RMS {:.2f} px, {} views{}", camera.id(), cr.rms_px, cr.views_used,
                                   cr.floor_corners.empty() ? ", floor board not found" : ""),
                  {6, 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45, kWhite, 1, cv::LINE_AA);
      if (!note.empty()) {
        cv::putText(bgr, note.substr(0, 90), {6, 34}, cv::FONT_HERSHEY_SIMPLEX, 0.4, kYellow, 1, cv::LINE_AA);
      }
      tiles.push_back(bgr);
    }
    if (tiles.empty()) return make_error(ErrorCode::kInvalidArgument, "calibration picture: no cameras");
    return compose_calibration_sheet(tiles, report.rig, report.floor_corners_world);
  } catch (const cv::Exception& e) {
    return make_error(ErrorCode::kInternal, "calibration picture: {}", e.what());
  }
}

}  // namespace fvv::calib
