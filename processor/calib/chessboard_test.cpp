// The chessboard detector's check that a found grid is the board (chessboard.h).
#include "processor/calib/chessboard.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace fvv::calib {
namespace {

// A board of cols x rows squares of `square` pixels at (x0, y0), white around it.
cv::Mat board_image(int cols, int rows, int square, int x0, int y0) {
  cv::Mat img(y0 * 2 + rows * square, x0 * 2 + cols * square, CV_8UC1, cv::Scalar(230));
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      if ((r + c) % 2 == 0) img(cv::Rect(x0 + c * square, y0 + r * square, square, square)).setTo(25);
    }
  }
  cv::GaussianBlur(img, img, cv::Size(0, 0), 1.0);  // a camera's edges
  return img;
}

// Catches: a grid of the board's size accepted where its points are not the board's corners
// (at a grazing view the sector detector returned a lattice along the squares' diagonals,
// every other point a square's middle: the bundle adjustment then dropped half of that camera's
// corners and views), and a check that refuses the true corners (a board no longer found).
TEST(Chessboard, OnlyAGridOfCornersIsTheBoard) {
  const int sq = 24, x0 = 40, y0 = 32;
  const cv::Mat img = board_image(8, 6, sq, x0, y0);  // 7x5 inner corners
  const ChessboardPattern p{7, 5, 0.1};
  // Pixel centres: the corner between squares is at x0 + c * sq - 0.5.
  std::vector<cv::Point2f> corners;
  for (int j = 0; j < 5; ++j) {
    for (int i = 0; i < 7; ++i) corners.emplace_back(x0 + (i + 1) * sq - 0.5f, y0 + (j + 1) * sq - 0.5f);
  }
  EXPECT_TRUE(corners_are_saddles(img, p, corners));
  auto found = find_chessboard(img, p);
  ASSERT_TRUE(found) << "the detector finds the clean board";
  // The lattice along the diagonals, on a larger board (all of it on the squares): corners and
  // squares' middles alternating.
  const cv::Mat big = board_image(10, 9, sq, x0, y0);
  std::vector<cv::Point2f> diagonal;
  for (int j = 0; j < 5; ++j) {
    for (int i = 0; i < 7; ++i) {
      diagonal.emplace_back(x0 + 2 * sq - 0.5f + 0.5f * sq * (i + j), y0 + 4 * sq - 0.5f + 0.5f * sq * (i - j));
    }
  }
  for (const auto& q : diagonal) {
    ASSERT_TRUE(q.x > x0 + sq && q.x < x0 + 9 * sq && q.y > y0 + sq && q.y < y0 + 8 * sq) << q;
  }
  EXPECT_FALSE(corners_are_saddles(big, p, diagonal));
  // The same lattice's true corners alone pass on that board (the check is of the points, not of
  // the board's size).
  std::vector<cv::Point2f> on_big;
  for (int j = 0; j < 5; ++j) {
    for (int i = 0; i < 7; ++i) on_big.emplace_back(x0 + (i + 2) * sq - 0.5f, y0 + (j + 2) * sq - 0.5f);
  }
  EXPECT_TRUE(corners_are_saddles(big, p, on_big));
  // Nothing read outside a tiny image, or past a short list.
  EXPECT_FALSE(corners_are_saddles(cv::Mat(1, 1, CV_8UC1, cv::Scalar(0)), p, corners));
  EXPECT_FALSE(corners_are_saddles(img, p, std::vector<cv::Point2f>(corners.begin(), corners.begin() + 10)));
  // One point moved into a square's middle.
  auto one_off = corners;
  one_off[17] += cv::Point2f(0.5f * sq, 0.5f * sq);
  EXPECT_FALSE(corners_are_saddles(img, p, one_off));
}

}  // namespace
}  // namespace fvv::calib
