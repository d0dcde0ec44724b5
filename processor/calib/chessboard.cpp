#include "processor/calib/chessboard.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <string>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace fvv::calib {

Result<ChessboardPattern> parse_pattern(std::string_view spec) {
  auto bad = [&](std::string_view why) {
    return make_error(ErrorCode::kInvalidArgument,
                      "'{}': {} (expected chessboard:COLSxROWS:SQUARE_MM with inner-corner "
                      "counts, e.g. chessboard:9x6:25)",
                      spec, why);
  };
  const auto c1 = spec.find(':');
  if (c1 == std::string_view::npos) return bad("missing ':'");
  const std::string_view kind = spec.substr(0, c1);
  if (kind == "charuco") {
    return bad("ChArUco boards are taken by fvv calibrate intrinsics only; use a chessboard here");
  }
  if (kind != "chessboard") return bad("unknown target type '" + std::string(kind) + "'");
  const auto c2 = spec.find(':', c1 + 1);
  if (c2 == std::string_view::npos) return bad("missing ':SQUARE_MM'");
  const std::string_view size = spec.substr(c1 + 1, c2 - c1 - 1);
  const auto x = size.find('x');
  if (x == std::string_view::npos) return bad("COLSxROWS needs an 'x'");
  ChessboardPattern p;
  if (!parse_spec_int(size.substr(0, x), &p.cols) || !parse_spec_int(size.substr(x + 1), &p.rows)) {
    return bad("COLS and ROWS must be integers");
  }
  if (p.cols < 3 || p.rows < 3 || p.cols > 100 || p.rows > 100) {
    return bad("COLS and ROWS must be 3..100 inner corners");
  }
  double mm = 0;
  if (!parse_spec_mm(spec.substr(c2 + 1), &mm)) return bad("SQUARE_MM must be a number of millimetres, more than 0 and at most 10000");
  p.square_m = mm / 1000.0;
  return p;
}

bool parse_spec_int(std::string_view s, int* value) {
  const auto r = std::from_chars(s.data(), s.data() + s.size(), *value);
  return !s.empty() && r.ec == std::errc() && r.ptr == s.data() + s.size();
}

bool parse_spec_mm(std::string_view s, double* mm) {
  const std::string str(s);
  char* end = nullptr;
  *mm = std::strtod(str.c_str(), &end);
  // Up to 10 m: a square of 1e30 mm is a typo, and would fit with an absurd RMS.
  return !str.empty() && *end == '\0' && *mm > 0 && *mm <= 1e4;
}

namespace {

double sample(const cv::Mat& grey, double x, double y) {
  const int x0 = std::clamp(static_cast<int>(std::floor(x)), 0, grey.cols - 2);
  const int y0 = std::clamp(static_cast<int>(std::floor(y)), 0, grey.rows - 2);
  const double fx = std::clamp(x - x0, 0.0, 1.0), fy = std::clamp(y - y0, 0.0, 1.0);
  auto at = [&](int xx, int yy) { return static_cast<double>(grey.at<std::uint8_t>(yy, xx)); };
  return (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x0 + 1, y0)) + fy * ((1 - fx) * at(x0, y0 + 1) + fx * at(x0 + 1, y0 + 1));
}

}  // namespace

bool corners_are_saddles(const cv::Mat& grey, const ChessboardPattern& pattern,
                         const std::vector<cv::Point2f>& corners) {
  const int cols = pattern.cols, rows = pattern.rows;
  if (cols < 2 || rows < 2 || corners.size() != static_cast<std::size_t>(cols * rows) || grey.type() != CV_8UC1 ||
      grey.cols < 2 || grey.rows < 2) {
    return false;
  }
  std::vector<double> strength(corners.size()), ranges(corners.size());
  double lo = 255, hi = 0;
  for (int j = 0; j < rows; ++j) {
    for (int i = 0; i < cols; ++i) {
      auto at = [&](int ii, int jj) { return corners[static_cast<std::size_t>(jj * cols + ii)]; };
      const cv::Point2f c = at(i, j);
      // One step along the row and the column, from the neighbours on both sides where there are
      // (so that a point off the grid does not carry its own error into its steps).
      const cv::Point2f u = i == 0 ? at(1, j) - c : i + 1 == cols ? c - at(i - 1, j) : (at(i + 1, j) - at(i - 1, j)) * 0.5f;
      const cv::Point2f v = j == 0 ? at(i, 1) - c : j + 1 == rows ? c - at(i, j - 1) : (at(i, j + 1) - at(i, j - 1)) * 0.5f;
      // The middles of the four squares that meet at the corner: the opposite ones alike, the
      // neighbouring ones not.
      double q[4];
      const cv::Point2f d[4] = {(u + v) * 0.5f, (u - v) * 0.5f, -(u + v) * 0.5f, -(u - v) * 0.5f};
      for (int k = 0; k < 4; ++k) {
        q[k] = sample(grey, c.x + d[k].x, c.y + d[k].y);
        lo = std::min(lo, q[k]);
        hi = std::max(hi, q[k]);
      }
      const double range = std::max({q[0], q[1], q[2], q[3]}) - std::min({q[0], q[1], q[2], q[3]});
      const double saddle = std::abs((q[0] + q[2]) - (q[1] + q[3])) / 2;
      strength[static_cast<std::size_t>(j * cols + i)] = saddle;
      ranges[static_cast<std::size_t>(j * cols + i)] = range;
    }
  }
  const double contrast = hi - lo;
  if (contrast < 10) return false;
  // Each corner: its squares differ (a range of at least a quarter of the board's contrast: not
  // four samples of one square, or of the lines between squares), as a saddle does (a quarter of
  // that range at least between the two opposite pairs; real lenses and perspective put an edge
  // corner's samples off their squares' middles, to about half). Local, so that light falling
  // off across the board is no matter.
  int bad = 0;
  for (std::size_t k = 0; k < strength.size(); ++k) {
    if (ranges[k] < 0.25 * contrast || strength[k] < 0.25 * ranges[k]) ++bad;
  }
  return bad == 0;
}

std::optional<std::vector<Eigen::Vector2d>> find_chessboard(const cv::Mat& grey,
                                                            const ChessboardPattern& pattern,
                                                            const DetectOptions& o) {
  const cv::Size size(pattern.cols, pattern.rows);
  std::vector<cv::Point2f> corners;
  bool found = false;
  // cornerSubPix with the given half window, or 0.35 of the smallest corner spacing along rows
  // and columns (a tilted board is foreshortened in one direction).
  auto refine = [&] {
    int half = o.subpix_half_window;
    if (half <= 0) {
      double spacing = 1e9;
      for (int j = 0; j < pattern.rows; ++j) {
        for (int i = 0; i < pattern.cols; ++i) {
          const auto& c = corners[j * pattern.cols + i];
          if (i + 1 < pattern.cols) {
            const auto d = corners[j * pattern.cols + i + 1] - c;
            spacing = std::min(spacing, static_cast<double>(std::hypot(d.x, d.y)));
          }
          if (j + 1 < pattern.rows) {
            const auto d = corners[(j + 1) * pattern.cols + i] - c;
            spacing = std::min(spacing, static_cast<double>(std::hypot(d.x, d.y)));
          }
        }
      }
      half = std::clamp(static_cast<int>(0.35 * spacing), 2, 11);
    }
    cv::cornerSubPix(grey, corners, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::MAX_ITER, 30, 0.001));
  };
  const int classic_flags = cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE;
  // A grid of the right size is not yet the board: at a grazing view the sector detector has
  // returned one along the squares' diagonals, every other point a square's middle (the rig
  // calibration's check picture showed it; the bundle adjustment then dropped most of that
  // camera's corners, and its centre was 11 mm off). Checked on the detector's own corners: what
  // the refinement does with them is judged by the calibration's RMS (--subpix-window).
  auto board = [&](bool ok) {
    return ok && corners.size() == static_cast<size_t>(pattern.cols * pattern.rows) &&
           corners_are_saddles(grey, pattern, corners);
  };
  try {
    if (o.sector_first) {
      found = board(cv::findChessboardCornersSB(grey, size, corners, 0));
      if (!found) found = board(cv::findChessboardCorners(grey, size, corners, classic_flags | cv::CALIB_CB_FAST_CHECK));
      if (found) refine();
    } else {
      found = board(cv::findChessboardCorners(grey, size, corners, classic_flags));
      if (found) {
        refine();
      } else if (o.sector_fallback) {
        found = board(cv::findChessboardCornersSB(grey, size, corners, cv::CALIB_CB_ACCURACY));
      }
    }
  } catch (const cv::Exception&) {
    return std::nullopt;  // OpenCV rejects the image (e.g. too small): not found
  }
  if (!found || corners.size() != static_cast<size_t>(pattern.cols * pattern.rows)) return std::nullopt;
  std::vector<Eigen::Vector2d> out;
  out.reserve(corners.size());
  for (const auto& c : corners) out.emplace_back(c.x, c.y);
  return out;
}

std::vector<Eigen::Vector3d> chessboard_object_points(const ChessboardPattern& p) {
  std::vector<Eigen::Vector3d> out;
  for (int j = 0; j < p.rows; ++j) {
    for (int i = 0; i < p.cols; ++i) out.emplace_back(i * p.square_m, j * p.square_m, 0.0);
  }
  return out;
}

}  // namespace fvv::calib
