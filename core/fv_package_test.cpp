// The package's per-frame lookups (read_package_weights, read_package_texture) that the bake and
// the renderer share: a frame found by trigger index, and a corrupt package named, not read past.
#include "core/fv_package.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <vector>

#include "core/frame_log.h"
#include "core/test_temp_dir.h"

namespace fvv {
namespace {

namespace fs = std::filesystem;

// A closed log of `format` frames `w` x `h`, one per trigger index, frame k filled with k + 1.
void write_log(const fs::path& path, FrameFormat format, PixelFormat pixels, int w, int h,
               std::vector<std::uint64_t> triggers) {
  FrameLogHeader hd;
  hd.camera_id = "weights";
  hd.format = format;
  hd.width = w;
  hd.height = h;
  auto writer = FrameLogWriter::create(path, hd);
  ASSERT_TRUE(writer.ok()) << writer.error().message;
  for (std::size_t k = 0; k < triggers.size(); ++k) {
    auto image = Image::create(w, h, pixels);
    ASSERT_TRUE(image.ok());
    for (auto& b : image->data) b = static_cast<std::uint8_t>(k + 1);
    FrameRecordMeta meta;
    meta.trigger_index = triggers[k];
    ASSERT_TRUE((*writer)->append(meta, *image).ok());
  }
  ASSERT_TRUE((*writer)->close().ok());
}

// Catches: a lookup that takes the frame number for the trigger index, and a short weights record
// read past its end (the renderer used to index rows without a size check).
TEST(FvPackageFrames, WeightsAreFoundByTriggerAndCheckedForSize) {
  testing::TempDir dir;
  const fs::path p = dir.path() / "weights.frames";
  write_log(p, FrameFormat::kMono8, PixelFormat::kMono8, 6, 2, {40, 41, 43});
  auto log = FrameLogReader::open(p);
  ASSERT_TRUE(log.ok());
  std::vector<std::uint8_t> rows;
  ASSERT_TRUE(read_package_weights(**log, 43, 12, &rows).ok());
  EXPECT_EQ(rows, std::vector<std::uint8_t>(12, 3));
  const Status missing = read_package_weights(**log, 42, 12, &rows);
  EXPECT_EQ(missing.error().code, ErrorCode::kCorrupt);
  EXPECT_NE(missing.error().message.find("no weights for trigger 42"), std::string::npos)
      << missing.error().message;
  const Status short_rows = read_package_weights(**log, 40, 13, &rows);
  EXPECT_EQ(short_rows.error().code, ErrorCode::kCorrupt);
  EXPECT_NE(short_rows.error().message.find("hold 12 bytes, expected 13"), std::string::npos)
      << short_rows.error().message;
}

// Catches: a texture of another pixel format uploaded as if it were rgb8.
TEST(FvPackageFrames, TexturesAreFoundByTriggerAndMustBeRgb) {
  testing::TempDir dir;
  const fs::path rgb = dir.path() / "cam0.frames", mono = dir.path() / "cam1.frames";
  write_log(rgb, FrameFormat::kRgb8, PixelFormat::kRgb8, 4, 3, {7, 9});
  write_log(mono, FrameFormat::kMono8, PixelFormat::kMono8, 4, 3, {7, 9});
  auto a = FrameLogReader::open(rgb);
  auto b = FrameLogReader::open(mono);
  ASSERT_TRUE(a.ok() && b.ok());
  auto tex = read_package_texture(**a, 9);
  ASSERT_TRUE(tex.ok()) << tex.error().message;
  EXPECT_EQ(tex->width, 4);
  EXPECT_EQ(tex->data[0], 2);
  EXPECT_EQ(read_package_texture(**a, 8).error().code, ErrorCode::kCorrupt);
  auto wrong = read_package_texture(**b, 7);
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.error().message.find("must be rgb8"), std::string::npos);
}

}  // namespace
}  // namespace fvv
