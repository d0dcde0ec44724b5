#include "processor/calib/target.h"

#include <opencv2/imgcodecs.hpp>

namespace fvv::calib {

std::string TargetPattern::describe() const {
  if (kind == Kind::kChessboard) return fmt::format("the {}x{} chessboard", chessboard.cols, chessboard.rows);
  return fmt::format("the {}x{}-square ChArUco board ({})", charuco.squares_x, charuco.squares_y,
                     charuco.dictionary);
}

Result<TargetPattern> parse_target(std::string_view spec) {
  TargetPattern t;
  const std::string_view kind = spec.substr(0, spec.find(':'));
  if (kind == "charuco") {
    t.kind = TargetPattern::Kind::kCharuco;
    FVV_ASSIGN_OR_RETURN(t.charuco, parse_charuco_pattern(spec));
    return t;
  }
  if (kind != "chessboard") {
    return make_error(ErrorCode::kInvalidArgument,
                      "'{}': unknown target type '{}' (expected chessboard:COLSxROWS:SQUARE_MM "
                      "or charuco:SQUARESxSQUARES:SQUARE_MM:MARKER_MM[:DICT])",
                      spec, kind);
  }
  FVV_ASSIGN_OR_RETURN(t.chessboard, parse_pattern(spec));
  return t;
}

TargetView detect_target(const std::string& name, const cv::Mat& grey, const TargetPattern& target,
                         const DetectOptions& detect) {
  TargetView out;
  if (target.kind == TargetPattern::Kind::kChessboard) {
    auto corners = find_chessboard(grey, target.chessboard, detect);
    if (!corners) {
      out.reason = "chessboard not found";
      return out;
    }
    out.target_seen = true;
    out.view = PointView{name, chessboard_object_points(target.chessboard), std::move(*corners)};
    return out;
  }
  const CharucoDetection d = find_charuco(grey, target.charuco);
  out.target_seen = d.markers > 0;
  auto v = charuco_point_view(name, d, target.charuco);
  if (!v.ok()) {
    out.reason = v.error().message;
    return out;
  }
  out.view = std::move(*v);
  return out;
}

Result<CalibrationReport> calibrate_intrinsics(const std::vector<std::string>& files,
                                               const TargetPattern& target, const DetectOptions& detect,
                                               CalibrateOptions options) {
  std::vector<PointView> views;
  std::vector<ViewQuality> unused;
  int width = 0, height = 0;
  bool seen = false;
  for (const auto& f : files) {
    cv::Mat grey;
    try {
      grey = cv::imread(f, cv::IMREAD_GRAYSCALE);
    } catch (const cv::Exception&) {
      grey.release();
    }
    if (grey.empty()) return make_error(ErrorCode::kParse, "{}: not an image OpenCV can read", f);
    if (width == 0) {
      width = grey.cols;
      height = grey.rows;
    } else if (grey.cols != width || grey.rows != height) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{}: image size {}x{} differs from {}x{} of {}: one camera, one size", f, grey.cols,
                        grey.rows, width, height, files.front());
    }
    TargetView tv = detect_target(f, grey, target, detect);
    seen |= tv.target_seen;
    if (tv.view) {
      views.push_back(std::move(*tv.view));
    } else {
      ViewQuality q;
      q.name = f;
      q.rejected = true;
      q.reason = std::move(tv.reason);
      unused.push_back(std::move(q));
    }
  }
  if (views.empty() && !seen) {
    if (target.kind == TargetPattern::Kind::kChessboard) {
      return make_error(ErrorCode::kNotFound,
                        "the {}x{} chessboard was never found in {} images (COLSxROWS counts inner corners; "
                        "check the pattern and the focus)",
                        target.chessboard.cols, target.chessboard.rows, files.size());
    }
    return make_error(ErrorCode::kNotFound,
                      "{} was never found in {} images: no marker of {} on the board was detected (check "
                      "the dictionary, SQUARESxSQUARES and the focus)",
                      target.describe(), files.size(), target.charuco.dictionary);
  }
  const size_t need = options.method == Method::kZhang ? 3 : 1;
  if (views.size() < need) {
    return make_error(ErrorCode::kInvalidArgument,
                      "too few views: {} was found with enough corners in {} of {} images{}; {} needs at "
                      "least {}",
                      target.describe(), views.size(), files.size(),
                      unused.empty() ? "" : " (" + unused.front().name + ": " + unused.front().reason + ")",
                      to_string(options.method), need);
  }
  options.width = width;
  options.height = height;
  FVV_ASSIGN_OR_RETURN(CalibrationReport report, calibrate_camera(views, options));
  for (auto& q : unused) report.views.push_back(std::move(q));
  return report;
}

}  // namespace fvv::calib
