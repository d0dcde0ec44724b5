#include "core/mask.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <random>
#include <vector>

namespace fvv {
namespace {

// The obviously-correct reference: one byte per pixel.
struct ByteMask {
  int width = 0, height = 0;
  std::vector<std::uint8_t> v;
  ByteMask(int w, int h) : width(w), height(h), v(static_cast<std::size_t>(w) * h, 0) {}
  std::uint8_t& at(int x, int y) { return v[static_cast<std::size_t>(y) * width + x]; }
  std::uint8_t at(int x, int y) const { return v[static_cast<std::size_t>(y) * width + x]; }
};

std::size_t naive_xor(const ByteMask& a, const ByteMask& b) {
  std::size_t n = 0;
  for (std::size_t i = 0; i < a.v.size(); ++i) n += (a.v[i] != 0) != (b.v[i] != 0);
  return n;
}

// A random mask built the way the rasterizer builds them: random spans, some sticking out of
// the image, plus single pixels, plus some clearing, mirrored into the byte reference.
void random_fill(std::mt19937& rng, BitMask* bits, ByteMask* bytes) {
  const int w = bits->width(), h = bits->height();
  std::uniform_int_distribution<int> x_dist(-70, w + 70), y_dist(-3, h + 2);
  std::uniform_int_distribution<int> span_count(0, 3 * h);
  for (int s = span_count(rng); s > 0; --s) {
    const int y = y_dist(rng);
    int x0 = x_dist(rng), x1 = x_dist(rng);
    if (x0 > x1 && (s & 1)) std::swap(x0, x1);  // sometimes an empty (reversed) span
    bits->set_span(y, x0, x1);
    if (y < 0 || y >= h) continue;
    for (int x = std::max(x0, 0); x < std::min(x1, w); ++x) bytes->at(x, y) = 1;
  }
  std::uniform_int_distribution<int> px(-1, w), py(-1, h);
  for (int i = 0; i < w * h / 8 + 1; ++i) {
    const int x = px(rng), y = py(rng);
    const bool value = (i % 3) != 0;
    bits->set(x, y, value);
    if (x >= 0 && x < w && y >= 0 && y < h) bytes->at(x, y) = value;
  }
}

// Padding bits (x >= width) must stay 0, or count/xor_count would see phantom pixels.
void expect_padding_clear(const BitMask& m) {
  for (int y = 0; y < m.height(); ++y) {
    for (int x = m.width(); x < m.words_per_row() * 64; ++x) {
      ASSERT_FALSE((m.row(y)[x >> 6] >> (x & 63)) & 1u) << "padding bit " << x << " row " << y;
    }
  }
}

void expect_equal(const BitMask& bits, const ByteMask& bytes) {
  ASSERT_EQ(bits.width(), bytes.width);
  ASSERT_EQ(bits.height(), bytes.height);
  for (int y = 0; y < bytes.height; ++y) {
    for (int x = 0; x < bytes.width; ++x) {
      ASSERT_EQ(bits.get(x, y), bytes.at(x, y) != 0) << x << "," << y;
    }
  }
  expect_padding_clear(bits);
}

const std::pair<int, int> kSizes[] = {{317, 241}, {1, 1},   {64, 1},    {65, 3},  {127, 5},
                                      {511, 9},   {513, 7}, {320, 240}, {2, 333}, {1000, 3}};

// Catches: wrong bit order or row stride, off-by-one span ends, spans not clamped (writing into
// padding or the next row), and a set()/get() that touch memory outside the mask.
TEST(BitMask, SpansAndPixelsMatchByteMask) {
  std::mt19937 rng(1);
  for (auto [w, h] : kSizes) {
    BitMask bits(w, h);
    ByteMask bytes(w, h);
    random_fill(rng, &bits, &bytes);
    expect_equal(bits, bytes);
    EXPECT_FALSE(bits.get(-1, 0));
    EXPECT_FALSE(bits.get(w, h - 1));
    EXPECT_EQ(reinterpret_cast<std::uintptr_t>(bits.data()) % 64, 0u);
    EXPECT_EQ(bits.words_per_row() % 8, 0);
    EXPECT_GE(bits.words_per_row() * 64, w);
  }
}

// Catches: popcount kernels that miss the last block, count padding, or mis-vectorize (the
// vectorized xor_count against the naive byte XOR on random masks of odd sizes).
TEST(BitMask, CountsMatchNaiveByteMask) {
  std::mt19937 rng(2);
  for (auto [w, h] : kSizes) {
    BitMask a(w, h), b(w, h);
    ByteMask ra(w, h), rb(w, h);
    random_fill(rng, &a, &ra);
    random_fill(rng, &b, &rb);
    std::size_t count = 0, both = 0;
    for (std::size_t i = 0; i < ra.v.size(); ++i) {
      count += ra.v[i] != 0;
      both += ra.v[i] && rb.v[i];
    }
    EXPECT_EQ(a.count(), count) << w << "x" << h;
    EXPECT_EQ(xor_count(a, b), naive_xor(ra, rb)) << w << "x" << h;
    EXPECT_EQ(and_count(a, b), both) << w << "x" << h;
    // Rows [y0, y1) only.
    const int y0 = h / 3, y1 = h - h / 4;
    std::size_t rows = 0;
    for (int y = y0; y < y1; ++y) {
      for (int x = 0; x < w; ++x) rows += (ra.at(x, y) != 0) != (rb.at(x, y) != 0);
    }
    EXPECT_EQ(xor_count_rows(a, b, y0, y1), rows);
    EXPECT_EQ(xor_count_rows(a, b, -5, h + 5), naive_xor(ra, rb));
    EXPECT_EQ(xor_count_rows(a, b, y1, y0), 0u);
  }
}

// Catches: a multi-view sum that skips or double-counts a view.
TEST(BitMask, MultiViewXorSumMatchesNaive) {
  std::mt19937 rng(3);
  std::vector<BitMask> model, silhouette;
  std::vector<ByteMask> model_ref, silhouette_ref;
  std::size_t expected = 0;
  for (int v = 0; v < 8; ++v) {
    model.emplace_back(317, 241);
    silhouette.emplace_back(317, 241);
    model_ref.emplace_back(317, 241);
    silhouette_ref.emplace_back(317, 241);
    random_fill(rng, &model.back(), &model_ref.back());
    random_fill(rng, &silhouette.back(), &silhouette_ref.back());
    expected += naive_xor(model_ref.back(), silhouette_ref.back());
  }
  EXPECT_EQ(xor_count_sum(model, silhouette), expected);
  std::vector<const BitMask*> pa, pb;
  for (int v = 0; v < 8; ++v) {
    pa.push_back(&model[v]);
    pb.push_back(&silhouette[v]);
  }
  EXPECT_EQ(xor_count_sum(pa, pb), expected);
}

// Catches: boolean operations that break the padding invariant or operate on the wrong words.
TEST(BitMask, InPlaceOperationsMatchByteMask) {
  std::mt19937 rng(4);
  for (auto [w, h] : kSizes) {
    BitMask a(w, h), b(w, h);
    ByteMask ra(w, h), rb(w, h);
    random_fill(rng, &a, &ra);
    random_fill(rng, &b, &rb);
    BitMask o = a, n = a, x = a;
    o |= b;
    n &= b;
    x ^= b;
    ByteMask ro(w, h), rn(w, h), rx(w, h);
    for (std::size_t i = 0; i < ra.v.size(); ++i) {
      ro.v[i] = ra.v[i] | rb.v[i];
      rn.v[i] = ra.v[i] & rb.v[i];
      rx.v[i] = ra.v[i] ^ rb.v[i];
    }
    expect_equal(o, ro);
    expect_equal(n, rn);
    expect_equal(x, rx);
    EXPECT_EQ(x.count(), xor_count(a, b));
    EXPECT_TRUE(a == a);
    EXPECT_FALSE(o == BitMask(w + 1, h));
    x ^= x;
    EXPECT_EQ(x.count(), 0u);
    a.fill();
    EXPECT_EQ(a.count(), static_cast<std::size_t>(w) * h);
    expect_padding_clear(a);
    a.clear();
    EXPECT_EQ(a.count(), 0u);
  }
}

// Catches: a bounding box off by one at either end, or wrong for masks whose pixels sit in the
// last partial word.
TEST(BitMask, BoundingBoxMatchesNaive) {
  std::mt19937 rng(5);
  for (auto [w, h] : kSizes) {
    BitMask bits(w, h);
    EXPECT_FALSE(bits.bounding_box().has_value());
    std::uniform_int_distribution<int> px(0, w - 1), py(0, h - 1);
    ByteMask ref(w, h);
    for (int i = 0; i < 3; ++i) {
      const int x = px(rng), y = py(rng);
      bits.set(x, y);
      ref.at(x, y) = 1;
    }
    PixelBox expected{w, h, -1, -1};
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        if (!ref.at(x, y)) continue;
        expected.x0 = std::min(expected.x0, x);
        expected.y0 = std::min(expected.y0, y);
        expected.x1 = std::max(expected.x1, x + 1);
        expected.y1 = std::max(expected.y1, y + 1);
      }
    }
    const auto box = bits.bounding_box();
    ASSERT_TRUE(box.has_value());
    EXPECT_EQ(*box, expected) << w << "x" << h;
  }
  BitMask m(317, 241);
  m.set(316, 240);
  m.set(0, 0);
  EXPECT_EQ(m.bounding_box().value(), (PixelBox{0, 0, 317, 241}));
}

// Catches: a pyramid level that drops the odd last column/row, takes one pixel of the block
// instead of the OR, or mixes bits from neighbouring words.
TEST(BitMask, Downsample2IsOrOf2x2Blocks) {
  std::mt19937 rng(6);
  for (auto [w, h] : kSizes) {
    BitMask bits(w, h);
    ByteMask ref(w, h);
    random_fill(rng, &bits, &ref);
    const BitMask half = bits.downsample2();
    ByteMask expected((w + 1) / 2, (h + 1) / 2);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) expected.at(x / 2, y / 2) |= ref.at(x, y);
    }
    expect_equal(half, expected);
  }
  // Sparse: single pixels are not lost.
  BitMask one(317, 241);
  one.set(316, 240);
  const BitMask half = one.downsample2();
  EXPECT_EQ(half.width(), 159);
  EXPECT_EQ(half.height(), 121);
  EXPECT_TRUE(half.get(158, 120));
  EXPECT_EQ(half.count(), 1u);
}

// Catches: threshold other than > 0 (a silhouette written with value 1 must count), broken
// round trips, and wrong-type images accepted.
TEST(BitMask, ConvertsToAndFromMat) {
  cv::Mat image(241, 317, CV_8UC1);
  cv::randu(image, 0, 4);  // 0 background, 1..3 foreground
  auto mask = BitMask::from_mat(image);
  ASSERT_TRUE(mask.ok());
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols; ++x) {
      ASSERT_EQ(mask->get(x, y), image.at<std::uint8_t>(y, x) > 0);
    }
  }
  expect_padding_clear(*mask);
  const cv::Mat back = mask->to_mat();
  EXPECT_EQ(cv::countNonZero(back != (image > 0)), 0);
  // A region of interest (non-contiguous rows) works too.
  const cv::Mat roi = image(cv::Rect(3, 5, 130, 40));
  auto sub = BitMask::from_mat(roi);
  ASSERT_TRUE(sub.ok());
  EXPECT_EQ(sub->count(), static_cast<std::size_t>(cv::countNonZero(roi)));

  EXPECT_FALSE(BitMask::from_mat(cv::Mat(4, 4, CV_8UC3)).ok());
  EXPECT_FALSE(BitMask::from_mat(cv::Mat(4, 4, CV_16UC1)).ok());
  EXPECT_FALSE(BitMask::from_mat(cv::Mat()).ok());
  EXPECT_FALSE(BitMask::create(-1, 4).ok());
  EXPECT_FALSE(BitMask::create(70000, 4).ok());
  EXPECT_TRUE(BitMask::create(0, 0).ok());
}

// Catches: copies that share storage, and moved-from masks left pointing at freed memory.
TEST(BitMask, CopyAndMoveAreDeep) {
  BitMask a(100, 10);
  a.set_span(3, 10, 90);
  BitMask b = a;
  b.set(0, 0);
  EXPECT_EQ(a.count(), 80u);
  EXPECT_EQ(b.count(), 81u);
  BitMask c = std::move(b);
  EXPECT_EQ(c.count(), 81u);
  EXPECT_EQ(b.width(), 0);  // NOLINT(bugprone-use-after-move): moved-from is 0x0 by contract
  EXPECT_EQ(b.count(), 0u);
  b = a;
  EXPECT_TRUE(b == a);
  BitMask d(5, 5);
  d = c;
  EXPECT_TRUE(d == c);
}

// Catches: operations on masks of different sizes silently reading past the smaller one.
TEST(BitMaskDeathTest, SizeMismatchAborts) {
  BitMask a(10, 10), b(10, 11);
  EXPECT_DEATH((void)xor_count(a, b), "size mismatch");
  EXPECT_DEATH(a |= b, "size mismatch");
}

}  // namespace
}  // namespace fvv
