// Chessboard targets: the pattern spec of the command line, detection (OpenCV's
// findChessboardCorners + cornerSubPix), and the board's object points.
//
// COLSxROWS counts INNER corners (OpenCV's patternSize): a board of 8 x 6 squares is 7x5.
// Corner (i, j), i < cols along a row, j < rows, sits at (i s, j s, 0) in the board frame and is
// element j * cols + i of every corner list here.
#pragma once

#include <optional>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "core/result.h"

namespace fvv::calib {

struct ChessboardPattern {
  int cols = 0, rows = 0;   // inner corners
  double square_m = 0;      // edge of one square, metres
};

// "chessboard:COLSxROWS:SQUARE_MM", e.g. "chessboard:9x6:25". kInvalidArgument naming the part
// that is wrong (a ChArUco spec too: the message says where ChArUco boards are taken; target.h
// parses both kinds).
Result<ChessboardPattern> parse_pattern(std::string_view spec);

// Pieces of the target specs (chessboard and ChArUco): a whole-string integer, and a whole-string
// positive, finite number (millimetres). False for anything else, the empty string included.
bool parse_spec_int(std::string_view s, int* value);
bool parse_spec_mm(std::string_view s, double* mm);

struct DetectOptions {
  // cornerSubPix half window (pixels); 0 picks one from the board's size in the image (0.35 of
  // the smallest corner spacing, 2..11).
  int subpix_half_window = 11;
  // Try OpenCV's sector-based detector (findChessboardCornersSB) when the classic one fails.
  bool sector_fallback = true;
  // Run the sector-based detector first (without its slow ACCURACY upsampling; the corners are
  // refined by cornerSubPix as above), the classic one with FAST_CHECK only where it fails: about
  // 6x faster on views where the board is mostly absent (the rig's calibration frames).
  bool sector_first = false;
};

// Whether every one of a detected grid's points is a corner where four squares meet: the middles
// of the four squares around it (a step along the row and the column away) differ by at least a
// quarter of the board's contrast, and as a saddle's do (the opposite two alike). A grid with a
// point in a square's middle, or along the lines between squares, is not the board.
bool corners_are_saddles(const cv::Mat& grey, const ChessboardPattern& pattern,
                         const std::vector<cv::Point2f>& corners);

// The inner corners of the board in an 8-bit grey image, in pixels ((0, 0) the centre of the
// top-left pixel, as OpenCV's), in OpenCV's order; nullopt when the board is not found.
std::optional<std::vector<Eigen::Vector2d>> find_chessboard(const cv::Mat& grey,
                                                            const ChessboardPattern& pattern,
                                                            const DetectOptions& options = {});

// (i s, j s, 0) for corner j * cols + i, metres.
std::vector<Eigen::Vector3d> chessboard_object_points(const ChessboardPattern& pattern);

}  // namespace fvv::calib
