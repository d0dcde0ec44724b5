#include "core/mask.h"

#include <algorithm>
#include <bit>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <utility>

namespace fvv {
namespace {

int words_for(int width) {
  const int words = (width + 63) / 64;
  return (words + BitMask::kWordsPerBlock - 1) / BitMask::kWordsPerBlock * BitMask::kWordsPerBlock;
}

// The kernels. `n` is a multiple of kWordsPerBlock and both pointers are 64-byte aligned (every
// row starts on a block). Eight independent lanes per block are what lets GCC's SLP vectorizer
// turn the inner loop into one 512-bit XOR + VPOPCNTQ + add per block even at -O2 (a plain
// `sum += popcount(a[i] ^ b[i])` loop is only vectorized at -O3); without AVX-512 VPOPCNTDQ it
// compiles to 8 scalar POPCNTs per block.
std::size_t popcount_words(const std::uint64_t* __restrict a, std::size_t n) {
  a = static_cast<const std::uint64_t*>(__builtin_assume_aligned(a, 64));
  std::uint64_t lanes[BitMask::kWordsPerBlock] = {};
  for (std::size_t i = 0; i < n; i += BitMask::kWordsPerBlock) {
    for (int j = 0; j < BitMask::kWordsPerBlock; ++j) {
      lanes[j] += static_cast<std::uint64_t>(std::popcount(a[i + j]));
    }
  }
  std::uint64_t sum = 0;
  for (std::uint64_t lane : lanes) sum += lane;
  return sum;
}

std::size_t xor_popcount_words(const std::uint64_t* __restrict a, const std::uint64_t* __restrict b,
                               std::size_t n) {
  a = static_cast<const std::uint64_t*>(__builtin_assume_aligned(a, 64));
  b = static_cast<const std::uint64_t*>(__builtin_assume_aligned(b, 64));
  std::uint64_t lanes[BitMask::kWordsPerBlock] = {};
  for (std::size_t i = 0; i < n; i += BitMask::kWordsPerBlock) {
    for (int j = 0; j < BitMask::kWordsPerBlock; ++j) {
      lanes[j] += static_cast<std::uint64_t>(std::popcount(a[i + j] ^ b[i + j]));
    }
  }
  std::uint64_t sum = 0;
  for (std::uint64_t lane : lanes) sum += lane;
  return sum;
}

std::size_t and_popcount_words(const std::uint64_t* __restrict a, const std::uint64_t* __restrict b,
                               std::size_t n) {
  a = static_cast<const std::uint64_t*>(__builtin_assume_aligned(a, 64));
  b = static_cast<const std::uint64_t*>(__builtin_assume_aligned(b, 64));
  std::uint64_t lanes[BitMask::kWordsPerBlock] = {};
  for (std::size_t i = 0; i < n; i += BitMask::kWordsPerBlock) {
    for (int j = 0; j < BitMask::kWordsPerBlock; ++j) {
      lanes[j] += static_cast<std::uint64_t>(std::popcount(a[i + j] & b[i + j]));
    }
  }
  std::uint64_t sum = 0;
  for (std::uint64_t lane : lanes) sum += lane;
  return sum;
}

// The even bits of x OR-ed with their odd neighbours, packed into the low 32 bits:
// bit k of the result = bit 2k | bit 2k+1 of x.
std::uint64_t pair_or_compact(std::uint64_t x) {
  x = (x | (x >> 1)) & 0x5555555555555555ull;
  x = (x | (x >> 1)) & 0x3333333333333333ull;
  x = (x | (x >> 2)) & 0x0f0f0f0f0f0f0f0full;
  x = (x | (x >> 4)) & 0x00ff00ff00ff00ffull;
  x = (x | (x >> 8)) & 0x0000ffff0000ffffull;
  x = (x | (x >> 16)) & 0x00000000ffffffffull;
  return x;
}

void check_same_size(const BitMask& a, const BitMask& b) {
  if (a.width() != b.width() || a.height() != b.height()) {
    std::fprintf(stderr, "fvv: BitMask size mismatch: %dx%d vs %dx%d\n", a.width(), a.height(),
                 b.width(), b.height());
    std::abort();
  }
}

}  // namespace

void BitMask::FreeDeleter::operator()(std::uint64_t* p) const { std::free(p); }

BitMask::BitMask(int width, int height) {
  FVV_CHECK(width >= 0 && height >= 0 && width <= kMaxSide && height <= kMaxSide);
  width_ = width;
  height_ = height;
  words_per_row_ = words_for(width);
  const std::size_t bytes = word_count() * sizeof(std::uint64_t);  // a multiple of 64
  if (bytes == 0) return;
  auto* p = static_cast<std::uint64_t*>(std::aligned_alloc(kRowAlignmentBytes, bytes));
  if (p == nullptr) throw std::bad_alloc();
  std::memset(p, 0, bytes);
  bits_.reset(p);
}

Result<BitMask> BitMask::create(int width, int height) {
  if (width < 0 || height < 0 || width > kMaxSide || height > kMaxSide) {
    return make_error(ErrorCode::kInvalidArgument, "mask size {}x{} is outside 0..{} pixels", width,
                      height, kMaxSide);
  }
  return BitMask(width, height);
}

BitMask::BitMask(const BitMask& other) : BitMask(other.width_, other.height_) {
  if (word_count() > 0) {
    std::memcpy(bits_.get(), other.bits_.get(), word_count() * sizeof(std::uint64_t));
  }
}

BitMask& BitMask::operator=(const BitMask& other) {
  if (this != &other) {
    if (width_ != other.width_ || height_ != other.height_)
      *this = BitMask(other.width_, other.height_);
    if (word_count() > 0) {
      std::memcpy(bits_.get(), other.bits_.get(), word_count() * sizeof(std::uint64_t));
    }
  }
  return *this;
}

BitMask::BitMask(BitMask&& other) noexcept
    : width_(std::exchange(other.width_, 0)),
      height_(std::exchange(other.height_, 0)),
      words_per_row_(std::exchange(other.words_per_row_, 0)),
      bits_(std::move(other.bits_)) {}

BitMask& BitMask::operator=(BitMask&& other) noexcept {
  if (this != &other) {
    width_ = std::exchange(other.width_, 0);
    height_ = std::exchange(other.height_, 0);
    words_per_row_ = std::exchange(other.words_per_row_, 0);
    bits_ = std::move(other.bits_);
  }
  return *this;
}

void BitMask::set_span(int y, int x0, int x1) {
  if (y < 0 || y >= height_) return;
  x0 = std::max(x0, 0);
  x1 = std::min(x1, width_);
  if (x0 >= x1) return;
  std::uint64_t* r = row(y);
  const int first_word = x0 >> 6;
  const int last_word = (x1 - 1) >> 6;
  const std::uint64_t first = ~std::uint64_t{0} << (x0 & 63);
  const std::uint64_t last = ~std::uint64_t{0} >> (63 - ((x1 - 1) & 63));
  if (first_word == last_word) {
    r[first_word] |= first & last;
    return;
  }
  r[first_word] |= first;
  for (int i = first_word + 1; i < last_word; ++i) r[i] = ~std::uint64_t{0};
  r[last_word] |= last;
}

void BitMask::clear() {
  if (word_count() > 0) std::memset(bits_.get(), 0, word_count() * sizeof(std::uint64_t));
}

void BitMask::fill() {
  clear();
  for (int y = 0; y < height_; ++y) set_span(y, 0, width_);
}

std::size_t BitMask::count() const { return popcount_words(bits_.get(), word_count()); }

std::optional<PixelBox> BitMask::bounding_box() const {
  int min_x = width_, max_x = -1, min_y = -1, max_y = -1;
  for (int y = 0; y < height_; ++y) {
    const std::uint64_t* r = row(y);
    int first = -1, last = -1;
    for (int i = 0; i < words_per_row_; ++i) {
      if (r[i] != 0) {
        if (first < 0) first = i;
        last = i;
      }
    }
    if (first < 0) continue;
    if (min_y < 0) min_y = y;
    max_y = y;
    min_x = std::min(min_x, first * 64 + std::countr_zero(r[first]));
    max_x = std::max(max_x, last * 64 + 63 - std::countl_zero(r[last]));
  }
  if (min_y < 0) return std::nullopt;
  return PixelBox{min_x, min_y, max_x + 1, max_y + 1};
}

BitMask BitMask::downsample2() const {
  BitMask out((width_ + 1) / 2, (height_ + 1) / 2);
  const int out_words = (out.width_ + 63) / 64;  // words holding pixels; the rest is padding
  for (int y = 0; y < out.height_; ++y) {
    const std::uint64_t* r0 = row(2 * y);
    const std::uint64_t* r1 = 2 * y + 1 < height_ ? row(2 * y + 1) : nullptr;
    std::uint64_t* o = out.row(y);
    for (int j = 0; j < out_words; ++j) {
      const int lo_index = 2 * j, hi_index = 2 * j + 1;
      std::uint64_t lo = r0[lo_index] | (r1 ? r1[lo_index] : 0);
      std::uint64_t hi = 0;
      if (hi_index < words_per_row_) hi = r0[hi_index] | (r1 ? r1[hi_index] : 0);
      o[j] = pair_or_compact(lo) | (pair_or_compact(hi) << 32);
    }
  }
  return out;
}

BitMask& BitMask::operator|=(const BitMask& other) {
  check_same_size(*this, other);
  std::uint64_t* __restrict a = bits_.get();
  const std::uint64_t* __restrict b = other.bits_.get();
  for (std::size_t i = 0, n = word_count(); i < n; ++i) a[i] |= b[i];
  return *this;
}

BitMask& BitMask::operator&=(const BitMask& other) {
  check_same_size(*this, other);
  std::uint64_t* __restrict a = bits_.get();
  const std::uint64_t* __restrict b = other.bits_.get();
  for (std::size_t i = 0, n = word_count(); i < n; ++i) a[i] &= b[i];
  return *this;
}

BitMask& BitMask::operator^=(const BitMask& other) {
  check_same_size(*this, other);
  if (this == &other) {
    clear();
    return *this;
  }
  std::uint64_t* __restrict a = bits_.get();
  const std::uint64_t* __restrict b = other.bits_.get();
  for (std::size_t i = 0, n = word_count(); i < n; ++i) a[i] ^= b[i];
  return *this;
}

bool BitMask::operator==(const BitMask& other) const {
  if (width_ != other.width_ || height_ != other.height_) return false;
  return word_count() == 0 ||
         std::memcmp(bits_.get(), other.bits_.get(), word_count() * sizeof(std::uint64_t)) == 0;
}

Result<BitMask> BitMask::from_mat(const cv::Mat& mat) {
  if (mat.empty() || mat.dims != 2) {
    return make_error(ErrorCode::kInvalidArgument, "mask image is empty or not 2-D");
  }
  if (mat.type() != CV_8UC1) {
    return make_error(ErrorCode::kInvalidArgument,
                      "a mask needs an 8-bit single-channel image (CV_8UC1), got type {} with {} "
                      "channels",
                      mat.type(), mat.channels());
  }
  FVV_ASSIGN_OR_RETURN(BitMask mask, create(mat.cols, mat.rows));
  const int full_words = mat.cols / 64;
  const int tail = mat.cols % 64;
  for (int y = 0; y < mat.rows; ++y) {
    const std::uint8_t* p = mat.ptr<std::uint8_t>(y);
    std::uint64_t* r = mask.row(y);
    for (int i = 0; i < full_words; ++i) {
      const std::uint8_t* q = p + 64 * i;
      std::uint64_t word = 0;
      for (int b = 0; b < 64; ++b) word |= static_cast<std::uint64_t>(q[b] != 0) << b;
      r[i] = word;
    }
    if (tail > 0) {
      const std::uint8_t* q = p + 64 * full_words;
      std::uint64_t word = 0;
      for (int b = 0; b < tail; ++b) word |= static_cast<std::uint64_t>(q[b] != 0) << b;
      r[full_words] = word;
    }
  }
  return mask;
}

cv::Mat BitMask::to_mat() const {
  cv::Mat out(height_, width_, CV_8UC1);
  for (int y = 0; y < height_; ++y) {
    const std::uint64_t* r = row(y);
    std::uint8_t* p = out.ptr<std::uint8_t>(y);
    for (int x = 0; x < width_; ++x) p[x] = ((r[x >> 6] >> (x & 63)) & 1u) ? 255 : 0;
  }
  return out;
}

std::size_t xor_count(const BitMask& a, const BitMask& b) {
  check_same_size(a, b);
  return xor_popcount_words(a.data(), b.data(), a.word_count());
}

std::size_t and_count(const BitMask& a, const BitMask& b) {
  check_same_size(a, b);
  return and_popcount_words(a.data(), b.data(), a.word_count());
}

std::size_t xor_count_rows(const BitMask& a, const BitMask& b, int y0, int y1) {
  check_same_size(a, b);
  y0 = std::max(y0, 0);
  y1 = std::min(y1, a.height());
  if (y0 >= y1) return 0;
  const std::size_t offset = static_cast<std::size_t>(y0) * a.words_per_row();
  const std::size_t n = static_cast<std::size_t>(y1 - y0) * a.words_per_row();
  return xor_popcount_words(a.data() + offset, b.data() + offset, n);
}

std::size_t xor_count_sum(std::span<const BitMask> a, std::span<const BitMask> b) {
  FVV_CHECK(a.size() == b.size());
  std::size_t sum = 0;
  for (std::size_t i = 0; i < a.size(); ++i) sum += xor_count(a[i], b[i]);
  return sum;
}

std::size_t xor_count_sum(std::span<const BitMask* const> a, std::span<const BitMask* const> b) {
  FVV_CHECK(a.size() == b.size());
  std::size_t sum = 0;
  for (std::size_t i = 0; i < a.size(); ++i) sum += xor_count(*a[i], *b[i]);
  return sum;
}

}  // namespace fvv
