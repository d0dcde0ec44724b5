// The chessboard detector's check that a found grid is the board (chessboard.h).
#include "processor/calib/chessboard.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace fvv::calib {
namespace {

// A 7x5-corner board (8x6 squares of `square` pixels) at (x0, y0), white around it.
cv::Mat board_image(int square, int x0, int y0) {
  cv::Mat img(y0 * 2 + 6 * square, x0 * 2 + 8 * square, CV_8UC1, cv::Scalar(230));
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 8; ++c) {
      if ((r + c) % 2 == 0) img(cv::Rect(x0 + c * square, y0 + r * square, square, square)).setTo(25);
    }
  }
  return img;
}

// Catches: a grid of the board's size accepted where its points are not the board's corners
// (at a grazing view the sector detector returned a lattice along the squares' diagonals,
// every other point a square's middle: the bundle adjustment then dropped half of that camera's
// corners and views), and a check that refuses the true corners (a board no longer found).
TEST(Chessboard, OnlyAGridOfCornersIsTheBoard) {
  const int sq = 24, x0 = 40, y0 = 32;
  cv::Mat img = board_image(sq, x0, y0);
  cv::GaussianBlur(img, img, cv::Size(0, 0), 1.0);  // a camera's edges
  const ChessboardPattern p{7, 5, 0.1};
  // Pixel centres: the corner between squares is at x0 + c * sq - 0.5.
  std::vector<cv::Point2f> corners;
  for (int j = 0; j < 5; ++j) {
    for (int i = 0; i < 7; ++i) corners.emplace_back(x0 + (i + 1) * sq - 0.5f, y0 + (j + 1) * sq - 0.5f);
  }
  EXPECT_TRUE(corners_are_saddles(img, p, corners));
  auto found = find_chessboard(img, p);
  ASSERT_TRUE(found) << "the detector finds the clean board";
  // The lattice along the diagonals: corners and squares' middles alternating.
  std::vector<cv::Point2f> diagonal;
  for (int j = 0; j < 5; ++j) {
    for (int i = 0; i < 7; ++i) {
      diagonal.emplace_back(x0 + sq - 0.5f + 0.5f * sq * (i + j), y0 + 2 * sq - 0.5f + 0.5f * sq * (i - j) + 2 * sq);
    }
  }
  EXPECT_FALSE(corners_are_saddles(img, p, diagonal));
  // One point moved into a square's middle.
  auto one_off = corners;
  one_off[17] += cv::Point2f(0.5f * sq, 0.5f * sq);
  EXPECT_FALSE(corners_are_saddles(img, p, one_off));
}

}  // namespace
}  // namespace fvv::calib
