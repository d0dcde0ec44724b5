#include "processor/calib/charuco.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <numeric>

#include <opencv2/aruco/charuco.hpp>
#include <opencv2/imgproc.hpp>

#include "processor/calib/chessboard.h"
#include "processor/calib/tsai.h"

namespace fvv::calib {
namespace {

// OpenCV 4.6's cv::aruco::PREDEFINED_DICTIONARY_NAME, in its order (the index is the value).
constexpr std::array<std::string_view, 21> kDictionaries = {
    "DICT_4X4_50",         "DICT_4X4_100",        "DICT_4X4_250",        "DICT_4X4_1000",
    "DICT_5X5_50",         "DICT_5X5_100",        "DICT_5X5_250",        "DICT_5X5_1000",
    "DICT_6X6_50",         "DICT_6X6_100",        "DICT_6X6_250",        "DICT_6X6_1000",
    "DICT_7X7_50",         "DICT_7X7_100",        "DICT_7X7_250",        "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5",  "DICT_APRILTAG_25h9",  "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11"};
constexpr std::string_view kDefaultDictionary = "DICT_5X5_100";

std::string upper(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return out;
}

int dictionary_index(std::string_view name) {
  std::string want = upper(name);
  if (want.rfind("DICT_", 0) != 0) want = "DICT_" + want;
  for (size_t i = 0; i < kDictionaries.size(); ++i) {
    if (upper(kDictionaries[i]) == want) return static_cast<int>(i);
  }
  return -1;
}

cv::Ptr<cv::aruco::CharucoBoard> make_board(const CharucoPattern& p) {
  return cv::aruco::CharucoBoard::create(p.squares_x, p.squares_y, static_cast<float>(p.square_m),
                                         static_cast<float>(p.marker_m),
                                         cv::aruco::getPredefinedDictionary(p.dictionary_id));
}

// cornerSubPix on every ChArUco corner, each with the largest square window that stays clear
// of the markers: a marker's corner is the nearest other feature, diagonally (s - m) / 2 away
// along each axis, so the half window is 0.8 of that axis distance (2..11 pixels). A corner that
// moves by more than its half window or leaves the image (the refinement ran off on clutter or
// the border) is dropped, with its id.
void refine_corners(const cv::Mat& grey, const std::vector<std::vector<cv::Point2f>>& markers,
                    std::vector<cv::Point2f>* corners, std::vector<int>* ids) {
  size_t keep = 0;
  for (size_t k = 0; k < corners->size(); ++k) {
    const cv::Point2f c = (*corners)[k];
    double nearest = 1e9;
    for (const auto& m : markers) {
      for (const auto& q : m) nearest = std::min(nearest, static_cast<double>(cv::norm(q - c)));
    }
    const int half = std::clamp(static_cast<int>(0.8 * nearest / std::sqrt(2.0)), 2, 11);
    std::vector<cv::Point2f> one = {c};
    cv::cornerSubPix(grey, one, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::MAX_ITER, 40, 0.001));
    const cv::Point2f r = one[0];
    if (!(cv::norm(r - c) <= half) || !(r.x >= -0.5f && r.y >= -0.5f && r.x < grey.cols - 0.5f &&
                                        r.y < grey.rows - 0.5f)) {
      continue;
    }
    (*corners)[keep] = r;
    (*ids)[keep] = (*ids)[k];
    ++keep;
  }
  corners->resize(keep);
  ids->resize(keep);
}

}  // namespace

Result<CharucoPattern> parse_charuco_pattern(std::string_view spec) {
  auto bad = [&](std::string_view why) {
    return make_error(ErrorCode::kInvalidArgument,
                      "'{}': {} (expected charuco:SQUARESxSQUARES:SQUARE_MM:MARKER_MM[:DICT] "
                      "counting squares, e.g. charuco:9x7:30:22 or charuco:9x7:30:22:DICT_4X4_50)",
                      spec, why);
  };
  std::vector<std::string_view> parts;
  for (size_t start = 0;;) {
    const size_t colon = spec.find(':', start);
    parts.push_back(spec.substr(start, colon == std::string_view::npos ? colon : colon - start));
    if (colon == std::string_view::npos) break;
    start = colon + 1;
  }
  if (parts[0] != "charuco") return bad("not a ChArUco spec");
  if (parts.size() < 4) return bad("missing fields");
  if (parts.size() > 5) return bad("too many ':' fields");
  CharucoPattern p;
  const std::string_view size = parts[1];
  const auto x = size.find('x');
  if (x == std::string_view::npos) return bad("SQUARESxSQUARES needs an 'x'");
  if (!parse_spec_int(size.substr(0, x), &p.squares_x) ||
      !parse_spec_int(size.substr(x + 1), &p.squares_y)) {
    return bad("the square counts must be integers");
  }
  if (p.squares_x < 3 || p.squares_y < 3 || p.squares_x > 100 || p.squares_y > 100) {
    return bad("the board must have 3..100 squares along each side");
  }
  if (p.inner_corners() < 6) {
    return bad(fmt::format("a {}x{}-square board has only {} inner corners (need at least 6)", p.squares_x,
                           p.squares_y, p.inner_corners()));
  }
  double square_mm = 0, marker_mm = 0;
  if (!parse_spec_mm(parts[2], &square_mm)) return bad("SQUARE_MM must be a number of millimetres, more than 0 and at most 10000");
  if (!parse_spec_mm(parts[3], &marker_mm)) return bad("MARKER_MM must be a positive number");
  if (!(marker_mm < square_mm)) {
    return bad(fmt::format("the marker ({} mm) must be smaller than its square ({} mm)", marker_mm,
                           square_mm));
  }
  p.square_m = square_mm / 1000.0;
  p.marker_m = marker_mm / 1000.0;
  const std::string_view dict = parts.size() == 5 ? parts[4] : kDefaultDictionary;
  p.dictionary_id = dictionary_index(dict);
  if (p.dictionary_id < 0) {
    std::string names;
    for (const auto& n : kDictionaries) names += (names.empty() ? "" : ", ") + std::string(n);
    return bad(fmt::format("unknown dictionary '{}' (OpenCV's predefined ones: {})", dict, names));
  }
  p.dictionary = kDictionaries[p.dictionary_id];
  // A marker in every white square: half the squares, rounded down (the top-left one is black).
  const int markers = p.squares_x * p.squares_y / 2;
  const int available = cv::aruco::getPredefinedDictionary(p.dictionary_id)->bytesList.rows;
  if (markers > available) {
    return bad(fmt::format("the board needs {} markers but {} has only {}; use a larger dictionary",
                           markers, p.dictionary, available));
  }
  return p;
}

CharucoDetection find_charuco(const cv::Mat& grey, const CharucoPattern& pattern) {
  CharucoDetection out;
  try {
    const auto board = make_board(pattern);
    std::vector<std::vector<cv::Point2f>> marker_corners, rejected;
    std::vector<int> marker_ids;
    const auto params = cv::aruco::DetectorParameters::create();
    cv::aruco::detectMarkers(grey, board->dictionary, marker_corners, marker_ids, params, rejected);
    // Markers of the dictionary that are not on this board (another board in the view, a false
    // detection) are dropped; the board's layout then finds markers the detector missed.
    const int n_board = static_cast<int>(board->ids.size());
    size_t keep = 0;
    for (size_t i = 0; i < marker_ids.size(); ++i) {
      if (marker_ids[i] >= 0 && marker_ids[i] < n_board) {
        marker_ids[keep] = marker_ids[i];
        marker_corners[keep] = marker_corners[i];
        ++keep;
      }
    }
    marker_ids.resize(keep);
    marker_corners.resize(keep);
    if (marker_ids.empty()) return out;
    cv::aruco::refineDetectedMarkers(grey, board, marker_corners, marker_ids, rejected);
    out.markers = static_cast<int>(marker_ids.size());
    std::vector<cv::Point2f> corners;
    std::vector<int> ids;
    // Local homographies between neighbouring markers (no camera model yet) and OpenCV's own
    // refinement, whose corners were 0.49 px off in both axes on the synthetic take of
    // charuco_test.cpp (RMS 0.70 px against the truth); refined again here to 0.067 px.
    cv::aruco::interpolateCornersCharuco(marker_corners, marker_ids, grey, board, corners, ids);
    refine_corners(grey, marker_corners, &corners, &ids);
    std::vector<size_t> order(ids.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return ids[a] < ids[b]; });
    for (size_t i : order) {
      out.ids.push_back(ids[i]);
      out.corners.emplace_back(corners[i].x, corners[i].y);
    }
  } catch (const cv::Exception&) {
    return CharucoDetection{};  // OpenCV rejects the image (e.g. empty or too small): not found
  }
  return out;
}

std::vector<Eigen::Vector3d> charuco_object_points(const CharucoPattern& p) {
  std::vector<Eigen::Vector3d> out;
  const int nx = p.squares_x - 1;
  out.reserve(p.inner_corners());
  // OpenCV's layout: corner id k at ((k % nx + 1) s, (k / nx + 1) s), row by row.
  for (int k = 0; k < p.inner_corners(); ++k) {
    out.emplace_back((k % nx + 1) * p.square_m, (k / nx + 1) * p.square_m, 0.0);
  }
  return out;
}

Result<PointView> charuco_point_view(const std::string& name, const CharucoDetection& d,
                                     const CharucoPattern& pattern) {
  if (d.markers == 0) return make_error(ErrorCode::kInvalidArgument, "ChArUco board not found (no marker)");
  if (d.ids.size() < 6) {
    return make_error(ErrorCode::kInvalidArgument, "{} ChArUco corner(s) from {} markers (need at least 6)",
                      d.ids.size(), d.markers);
  }
  const auto all = charuco_object_points(pattern);
  PointView v;
  v.name = name;
  for (size_t i = 0; i < d.ids.size(); ++i) {
    if (d.ids[i] < 0 || d.ids[i] >= static_cast<int>(all.size())) {
      return make_error(ErrorCode::kInternal, "ChArUco corner id {} outside the board", d.ids[i]);
    }
    v.object.push_back(all[d.ids[i]]);
    v.image.push_back(d.corners[i]);
  }
  if (!fit_plane_frame(v.object).ok()) {
    return make_error(ErrorCode::kInvalidArgument, "the {} ChArUco corners lie on one line of the board",
                      d.ids.size());
  }
  return v;
}

Result<cv::Mat> draw_charuco_board(const CharucoPattern& p, int px_per_square, int margin_px) {
  if (px_per_square < 8 || margin_px < 0) {
    return make_error(ErrorCode::kInvalidArgument,
                      "ChArUco board image: {} px per square (need >= 8), margin {} px (need >= 0)",
                      px_per_square, margin_px);
  }
  cv::Mat img;
  try {
    make_board(p)->draw(cv::Size(p.squares_x * px_per_square + 2 * margin_px,
                                 p.squares_y * px_per_square + 2 * margin_px),
                        img, margin_px, 1);
  } catch (const cv::Exception& e) {
    return make_error(ErrorCode::kInternal, "drawing the ChArUco board: {}", e.what());
  }
  return img;
}

}  // namespace fvv::calib
