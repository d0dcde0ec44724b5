// BitMask: a bit-packed binary image, the tracker's hot path. Model silhouettes are rasterized
// into it span by span (set_span) and compared with the camera silhouettes by XOR + popcount,
// 8 views per energy evaluation, thousands of evaluations per frame.
//
// Memory layout (also in docs/formats.md):
// - Pixel (x, y) is bit (x % 64) of 64-bit word (x / 64) of row y; bit 0 is the least
//   significant, so pixel x = 0 is bit 0 of the row's first word.
// - Each row is padded to a multiple of 64 bytes (8 words: one cache line, one AVX-512 register);
//   rows follow each other without gaps, top row first: word_count() = words_per_row() * height.
// - The storage is 64-byte aligned.
// - Invariant: padding bits (x >= width) are always 0. Every operation here keeps it, so that
//   count, xor_count and and_count can run over whole rows (and whole images) with no edge mask.
//   Code that writes words through row() must keep it too.
//
// Sizes: 320x240 is 8 words per row, 15 KiB; 1920x1080 is 32 words per row, 270 KiB.
// Threads: const methods may run concurrently; writers need exclusive access.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <opencv2/core/mat.hpp>
#include <optional>
#include <span>

#include "core/result.h"

namespace fvv {

// An axis-aligned pixel rectangle [x0, x1) x [y0, y1).
struct PixelBox {
  int x0 = 0;
  int y0 = 0;
  int x1 = 0;
  int y1 = 0;
  int width() const { return x1 - x0; }
  int height() const { return y1 - y0; }
  bool operator==(const PixelBox&) const = default;
};

class BitMask {
 public:
  static constexpr int kRowAlignmentBytes = 64;
  static constexpr int kWordsPerBlock = kRowAlignmentBytes / 8;
  static constexpr int kMaxSide = 65535;

  // 0x0.
  BitMask() = default;
  // All pixels clear. For sizes chosen by code: 0 <= width, height <= 65535 (a bug otherwise:
  // aborts). Sizes that come from input go through create().
  BitMask(int width, int height);
  // kInvalidArgument for a size outside 0..65535.
  static Result<BitMask> create(int width, int height);

  BitMask(const BitMask& other);
  BitMask& operator=(const BitMask& other);
  BitMask(BitMask&& other) noexcept;
  BitMask& operator=(BitMask&& other) noexcept;
  ~BitMask() = default;

  int width() const { return width_; }
  int height() const { return height_; }
  bool empty() const { return width_ == 0 || height_ == 0; }
  // 64-bit words per row, a multiple of kWordsPerBlock.
  int words_per_row() const { return words_per_row_; }
  std::size_t word_count() const {
    return static_cast<std::size_t>(words_per_row_) * static_cast<std::size_t>(height_);
  }
  // The words of row y (0 <= y < height; unchecked). Writers must keep padding bits 0.
  std::uint64_t* row(int y) { return bits_.get() + static_cast<std::size_t>(y) * words_per_row_; }
  const std::uint64_t* row(int y) const {
    return bits_.get() + static_cast<std::size_t>(y) * words_per_row_;
  }
  // All word_count() words, 64-byte aligned (nullptr when empty).
  const std::uint64_t* data() const { return bits_.get(); }

  // Pixel (x, y); false outside the mask.
  bool get(int x, int y) const {
    if (x < 0 || y < 0 || x >= width_ || y >= height_) return false;
    return (row(y)[x >> 6] >> (x & 63)) & 1u;
  }
  // Sets or clears pixel (x, y); does nothing outside the mask.
  void set(int x, int y, bool value = true) {
    if (x < 0 || y < 0 || x >= width_ || y >= height_) return;
    const std::uint64_t bit = std::uint64_t{1} << (x & 63);
    std::uint64_t& word = row(y)[x >> 6];
    word = value ? (word | bit) : (word & ~bit);
  }
  // Sets pixels [x0, x1) of row y, clamped to [0, width); nothing if y is outside the mask or the
  // clamped span is empty. The scanline rasterizer's primitive.
  void set_span(int y, int x0, int x1);

  // Clears every pixel.
  void clear();
  // Sets every pixel (padding stays 0).
  void fill();
  // Number of set pixels.
  std::size_t count() const;
  // Smallest box holding every set pixel; nullopt when none is set.
  std::optional<PixelBox> bounding_box() const;
  // Half resolution for an image pyramid: ceil(width / 2) x ceil(height / 2), each output pixel
  // the OR of its 2x2 block (blocks cut by an odd edge OR what they have).
  BitMask downsample2() const;

  // In-place boolean operations with a mask of the same size (a bug otherwise: aborts).
  BitMask& operator|=(const BitMask& other);
  BitMask& operator&=(const BitMask& other);
  BitMask& operator^=(const BitMask& other);
  // Same size and same pixels.
  bool operator==(const BitMask& other) const;

  // From an 8-bit single-channel image: a pixel is set where the value is > 0.
  // kInvalidArgument for another type or a size over 65535.
  static Result<BitMask> from_mat(const cv::Mat& mat);
  // CV_8UC1, 255 where set, 0 elsewhere.
  cv::Mat to_mat() const;

 private:
  struct FreeDeleter {
    void operator()(std::uint64_t* p) const;
  };

  int width_ = 0;
  int height_ = 0;
  int words_per_row_ = 0;
  std::unique_ptr<std::uint64_t[], FreeDeleter> bits_;
};

// Number of pixels set in exactly one of a and b (the silhouette XOR energy of one view), and in
// both. a and b must have the same size (a bug otherwise: aborts). Vectorized: with AVX-512
// VPOPCNTDQ (-march=native on a CPU that has it) one 64-byte block per instruction.
std::size_t xor_count(const BitMask& a, const BitMask& b);
std::size_t and_count(const BitMask& a, const BitMask& b);
// xor_count over rows [y0, y1) only (clamped to the mask).
std::size_t xor_count_rows(const BitMask& a, const BitMask& b, int y0, int y1);

// The multi-view energy: sum over i of xor_count(a[i], b[i]). a and b must have the same length
// and pairwise the same sizes (a bug otherwise: aborts).
std::size_t xor_count_sum(std::span<const BitMask> a, std::span<const BitMask> b);
std::size_t xor_count_sum(std::span<const BitMask* const> a, std::span<const BitMask* const> b);

}  // namespace fvv
