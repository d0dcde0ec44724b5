// ChArUco targets (OpenCV 4.6 contrib's aruco module): the pattern spec of the command line,
// detection (detectMarkers + interpolateCornersCharuco), the board's object points, and the
// board image for printing and for tests.
//
// A ChArUco board is a chessboard of SQUARES_X x SQUARES_Y squares with an ArUco marker in every
// white square. Its inner corners are identified by the markers around them, so a view that
// shows only part of the board still gives correspondences: a view is a subset of the corners
// with their ids. Corner id k (0 <= k < (SQUARES_X - 1) (SQUARES_Y - 1)) is OpenCV's
// charucoIds value.
//
// Board frame (OpenCV's, and like the chessboard's in chessboard.h): metres, origin at the
// outer top-left corner of the board as draw_charuco_board() draws it (a black square there),
// x along the rows (to the right), y down the columns, z into the board. Corner id k sits at
// ((k % (SQUARES_X - 1) + 1) s, (k / (SQUARES_X - 1) + 1) s, 0) for square edge s.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "core/result.h"
#include "processor/calib/calibrate.h"

namespace fvv::calib {

struct CharucoPattern {
  int squares_x = 0, squares_y = 0;  // squares (not inner corners) along a row / a column
  double square_m = 0;               // edge of one chessboard square, metres
  double marker_m = 0;               // edge of one marker (its black border included), metres
  std::string dictionary;            // OpenCV's name, e.g. "DICT_5X5_100"
  int dictionary_id = 0;             // cv::aruco::PREDEFINED_DICTIONARY_NAME
  int inner_corners() const { return (squares_x - 1) * (squares_y - 1); }
};

// "charuco:SQUARESxSQUARES:SQUARE_MM:MARKER_MM[:DICT]", e.g. "charuco:9x7:30:22" or
// "charuco:9x7:30:22:DICT_4X4_50". DICT defaults to DICT_5X5_100; any of OpenCV 4.6's predefined
// dictionary names is accepted (case-insensitive, the "DICT_" prefix optional).
// kInvalidArgument naming the part that is wrong: a malformed spec, squares outside 3..100 or
// fewer than 6 inner corners, a marker not smaller than its square, an unknown dictionary (the
// message lists the names), a dictionary with fewer markers than the board needs.
Result<CharucoPattern> parse_charuco_pattern(std::string_view spec);

// The ChArUco corners found in one 8-bit grey image: ids ascending, pixel positions ((0, 0) the
// centre of the top-left pixel, as OpenCV's), refined to sub-pixel accuracy (docs/calibration.md,
// "ChArUco boards"); a corner whose refinement runs away is left out.
struct CharucoDetection {
  int markers = 0;                        // board markers detected (0: the board is not there)
  std::vector<int> ids;                   // corner ids
  std::vector<Eigen::Vector2d> corners;   // same length as ids
};
// Never fails: an image without the board gives markers = 0 and no corners (an image OpenCV
// rejects, e.g. an empty one, likewise).
CharucoDetection find_charuco(const cv::Mat& grey, const CharucoPattern& pattern);

// The board-frame position (metres, see above) of every corner id, indexed by id.
std::vector<Eigen::Vector3d> charuco_object_points(const CharucoPattern& pattern);

// The correspondences of one detection, or why the view cannot be used (kInvalidArgument with a
// reason for the quality report): no marker found, fewer than 6 corners, all corners on one line
// of the board (a row, a column or a diagonal: no homography, so neither method can use it).
Result<PointView> charuco_point_view(const std::string& name, const CharucoDetection& detection,
                                     const CharucoPattern& pattern);

// The board as OpenCV 4.6 draws it (white background, 1-bit marker borders), px_per_square
// pixels per square plus margin_px of white on every side: 8-bit grey,
// (squares_x px_per_square + 2 margin_px) x (squares_y px_per_square + 2 margin_px). Board point
// (x, y) metres is at pixel (margin_px + x / square_m * px_per_square - 0.5, same for y) with
// (0, 0) the centre of the top-left pixel. kInternal when OpenCV throws.
Result<cv::Mat> draw_charuco_board(const CharucoPattern& pattern, int px_per_square, int margin_px);

}  // namespace fvv::calib
