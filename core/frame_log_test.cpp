#include "core/frame_log.h"

#include <gtest/gtest.h>

#include "core/test_temp_dir.h"
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include "core/crc32c.h"

namespace fvv {
namespace {

namespace fs = std::filesystem;
using Bytes = std::vector<std::uint8_t>;

using fvv::testing::TempDir;

Bytes read_all(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return Bytes(std::istreambuf_iterator<char>(in), {});
}

void write_all(const fs::path& p, std::span<const std::uint8_t> b) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
  ASSERT_TRUE(out.good());
}

void put_u32(Bytes& b, std::size_t at, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) b[at + i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_u64(Bytes& b, std::size_t at, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) b[at + i] = static_cast<std::uint8_t>(v >> (8 * i));
}
std::uint64_t get_u64(const Bytes& b, std::size_t at) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | b[at + i];
  return v;
}
// Recomputes the header CRC of the record at `at` (docs/frame_log.md: bytes 0..91, at 92).
void fix_record_header_crc(Bytes& b, std::size_t at) {
  put_u32(b, at + 92, crc32c({b.data() + at, 92}));
}

// One frame as written: the ground truth a reader must reproduce.
struct Written {
  FrameRecordMeta meta;
  Bytes payload;
  std::uint64_t offset = 0;  // where the writer put the record
  std::uint64_t end = 0;     // first byte after it
};

FrameRecordMeta random_meta(std::mt19937_64& rng, std::uint64_t trigger) {
  FrameRecordMeta m;
  m.trigger_index = trigger;
  m.device_timestamp_ns = rng();
  m.host_monotonic_ns = static_cast<std::int64_t>(rng() >> 1);
  m.host_realtime_ns = -static_cast<std::int64_t>(rng() >> 2);  // any bit pattern survives
  m.exposure_us = std::ldexp(static_cast<double>(rng() % 100000), -3);
  m.gain_db = -3.0 + static_cast<double>(rng() % 1000) / 77.0;
  m.flags = static_cast<std::uint32_t>(rng());
  return m;
}

// A frame payload: random bytes (incompressible) or a gradient (zstd shrinks it). Mask payloads
// keep the bits past the width 0.
Bytes make_payload(const FrameLogHeader& h, std::mt19937_64& rng, bool compressible) {
  Bytes p(static_cast<std::size_t>(h.frame_bytes()));
  for (std::size_t i = 0; i < p.size(); ++i) {
    p[i] = compressible ? static_cast<std::uint8_t>(i / 7 + (rng() % 2))
                        : static_cast<std::uint8_t>(rng());
  }
  if (h.format == FrameFormat::kMask1 && h.width % 8 != 0) {
    const std::size_t row = (static_cast<std::size_t>(h.width) + 7) / 8;
    for (int y = 0; y < h.height; ++y) {
      p[static_cast<std::size_t>(y) * row + row - 1] &=
          static_cast<std::uint8_t>(0xFF >> (8 - h.width % 8));
    }
  }
  return p;
}

FrameLogHeader small_header(FrameFormat format = FrameFormat::kMono8, int w = 16, int h = 8) {
  FrameLogHeader hd;
  hd.camera_id = "cam.0_A-1";
  hd.format = format;
  hd.width = w;
  hd.height = h;
  hd.created_realtime_ns = 1700000000123456789;
  return hd;
}

// Writes `n` frames (alternately compressible and random) and closes the log.
std::vector<Written> write_log(const fs::path& path, const FrameLogHeader& h, int n,
                               const FrameLogWriterOptions& options = {}, std::uint64_t seed = 7,
                               bool close = true) {
  std::mt19937_64 rng(seed);
  auto w = FrameLogWriter::create(path, h, options);
  EXPECT_TRUE(w.ok()) << w.error().message;
  std::vector<Written> out;
  for (int i = 0; i < n; ++i) {
    Written f;
    f.meta = random_meta(rng, 100 + 2 * static_cast<std::uint64_t>(i));
    f.payload = make_payload(h, rng, i % 2 == 0);
    f.offset = (*w)->bytes_written();
    const Status st = (*w)->append(f.meta, f.payload);
    EXPECT_TRUE(st.ok()) << st.error().message;
    f.end = (*w)->bytes_written();
    out.push_back(std::move(f));
  }
  if (close) {
    const Status st = (*w)->close();
    EXPECT_TRUE(st.ok()) << st.error().message;
  }
  return out;
}

std::unique_ptr<FrameLogReader> open_ok(const fs::path& path, FrameLogReaderOptions o = {}) {
  auto r = FrameLogReader::open(path, o);
  EXPECT_TRUE(r.ok()) << r.error().message;
  return r.ok() ? std::move(r).value() : nullptr;
}

// Every frame the reader returns is one that was written, byte-identical, with its metadata;
// `expected` lists the written frames (by position) it must return, in order.
void expect_frames(const FrameLogReader& r, const std::vector<Written>& written,
                   const std::vector<std::size_t>& expected) {
  ASSERT_EQ(r.frame_count(), expected.size());
  Bytes got;
  for (std::size_t k = 0; k < expected.size(); ++k) {
    const Written& w = written[expected[k]];
    EXPECT_EQ(r.info(k).frame_number, expected[k]);
    EXPECT_EQ(r.info(k).offset, w.offset);
    EXPECT_EQ(r.meta(k), w.meta);
    const Status st = r.read_bytes(k, &got);
    ASSERT_TRUE(st.ok()) << st.error().message;
    EXPECT_TRUE(got == w.payload) << "frame " << expected[k] << " differs";
  }
}

std::vector<std::size_t> all_of(std::size_t n) {
  std::vector<std::size_t> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = i;
  return v;
}

// Catches any loss of metadata or pixels between writer and reader, for every kind of payload:
// images of three formats and bit-packed masks (odd width: padding bits), raw and zstd (random
// frames are stored raw even with zstd, gradients compressed), and a wrong header read back.
TEST(FrameLog, RoundTripsFramesOfEveryFormatAndCodecByteIdentical) {
  TempDir dir;
  for (FrameFormat format :
       {FrameFormat::kMono8, FrameFormat::kRgb8, FrameFormat::kBayerGrbg8, FrameFormat::kMask1}) {
    for (FrameCodec codec : {FrameCodec::kNone, FrameCodec::kZstd}) {
      SCOPED_TRACE(std::string(to_string(format)) + "/" + std::string(to_string(codec)));
      const FrameLogHeader h = small_header(format, 37, 23);
      const fs::path path =
          dir.path() / (std::string(to_string(format)) + std::string(to_string(codec)) + ".frames");
      FrameLogWriterOptions o;
      o.codec = codec;
      const auto written = write_log(path, h, 12, o);
      auto r = open_ok(path);
      ASSERT_TRUE(r);
      EXPECT_EQ(r->header(), h);
      EXPECT_TRUE(r->report().index_used);
      EXPECT_FALSE(r->report().index_rebuilt);
      EXPECT_TRUE(r->report().bad_records.empty());
      EXPECT_EQ(r->report().tail_garbage_bytes, 0u);
      expect_frames(*r, written, all_of(written.size()));
      for (std::size_t i = 0; i < written.size(); ++i) {
        const bool compressed = codec == FrameCodec::kZstd && i % 2 == 0;
        EXPECT_EQ(r->info(i).codec, compressed ? FrameCodec::kZstd : FrameCodec::kNone) << i;
        if (compressed) {
          EXPECT_LT(r->info(i).payload_bytes, h.frame_bytes());
        }
        EXPECT_EQ(r->find_by_trigger(written[i].meta.trigger_index), i);
        EXPECT_EQ(r->find_by_frame_number(i), i);
        if (format == FrameFormat::kMask1) {
          auto mask = r->read_mask(i);
          ASSERT_TRUE(mask.ok()) << mask.error().message;
          EXPECT_EQ(pack_mask(*mask), written[i].payload);
          EXPECT_FALSE(r->read(i).ok());
        } else {
          auto image = r->read(i);
          ASSERT_TRUE(image.ok()) << image.error().message;
          EXPECT_EQ(image->width, 37);
          EXPECT_EQ(to_frame_format(image->format), format);
          EXPECT_EQ(image->data, written[i].payload);
        }
      }
      EXPECT_FALSE(r->find_by_trigger(101).has_value());
      // The scan path finds exactly what the index says.
      FrameLogReaderOptions scan;
      scan.use_index = false;
      auto s = open_ok(path, scan);
      ASSERT_TRUE(s);
      EXPECT_TRUE(s->report().index_rebuilt);
      EXPECT_EQ(s->report().tail_garbage_bytes, 0u);
      expect_frames(*s, written, all_of(written.size()));
    }
  }
}

// Catches a mask packer that disagrees with BitMask's layout (pixel x = bit x % 8 of byte x / 8)
// and an Image append that ignores the stride.
TEST(FrameLog, AppendsImagesWithStrideAndMasks) {
  TempDir dir;
  BitMask mask(70, 5);
  mask.set(0, 0);
  mask.set(69, 4);
  mask.set_span(2, 10, 60);
  const Bytes packed = pack_mask(mask);
  ASSERT_EQ(packed.size(), 9u * 5u);
  EXPECT_EQ(packed[0], 1u);                      // pixel (0, 0) is bit 0 of byte 0
  EXPECT_EQ(packed[4 * 9 + 8], 1u << (69 % 8));  // pixel (69, 4)
  auto unpacked = unpack_mask(packed, 70, 5);
  ASSERT_TRUE(unpacked.ok());
  EXPECT_TRUE(*unpacked == mask);

  auto mw =
      FrameLogWriter::create(dir.path() / "m.frames", small_header(FrameFormat::kMask1, 70, 5));
  ASSERT_TRUE(mw.ok());
  ASSERT_TRUE((*mw)->append(FrameRecordMeta{}, mask).ok());
  EXPECT_FALSE((*mw)->append(FrameRecordMeta{}, BitMask(71, 5)).ok());
  ASSERT_TRUE((*mw)->close().ok());
  auto mr = open_ok(dir.path() / "m.frames");
  ASSERT_TRUE(mr);
  auto back = mr->read_mask(0);
  ASSERT_TRUE(back.ok());
  EXPECT_TRUE(*back == mask);

  Image image = Image::create(5, 3, PixelFormat::kRgb8).value();
  Image strided;
  strided.width = 5;
  strided.height = 3;
  strided.format = PixelFormat::kRgb8;
  strided.stride = 20;
  strided.data.assign(60, 0xEE);
  for (int y = 0; y < 3; ++y) {
    for (int x = 0; x < 15; ++x) {
      image.row(y)[x] = static_cast<std::uint8_t>(y * 15 + x);
      strided.row(y)[x] = image.row(y)[x];
    }
  }
  auto iw = FrameLogWriter::create(dir.path() / "i.frames", small_header(FrameFormat::kRgb8, 5, 3));
  ASSERT_TRUE(iw.ok());
  ASSERT_TRUE((*iw)->append(FrameRecordMeta{}, strided).ok());
  EXPECT_FALSE(
      (*iw)->append(FrameRecordMeta{}, Image::create(5, 3, PixelFormat::kMono8).value()).ok());
  ASSERT_TRUE((*iw)->close().ok());
  auto ir = open_ok(dir.path() / "i.frames");
  ASSERT_TRUE(ir);
  auto img = ir->read(0);
  ASSERT_TRUE(img.ok());
  EXPECT_EQ(img->data, image.data);
}

// Catches a reader that returns a torn record, drops a complete one, misreads a frame after a
// cut, or reports the torn tail as a bad record: the log (raw and zstd frames, index at the end)
// is cut at 1,000 seeded random byte offsets plus every record boundary and its neighbours.
TEST(FrameLog, SurvivesACutAtAnyByte) {
  TempDir dir;
  const FrameLogHeader h = small_header(FrameFormat::kMono8, 16, 8);
  FrameLogWriterOptions o;
  o.codec = FrameCodec::kZstd;
  const fs::path full_path = dir.path() / "full.frames";
  const auto written = write_log(full_path, h, 20, o);
  const Bytes full = read_all(full_path);

  std::vector<std::uint64_t> cuts;
  std::mt19937_64 rng(2024);
  for (int i = 0; i < 1000; ++i) cuts.push_back(rng() % (full.size() + 1));
  for (const Written& w : written) {
    for (std::uint64_t c : {w.offset, w.offset + 1, w.end - 1, w.end, w.end + 1}) cuts.push_back(c);
  }
  for (std::uint64_t c : {0, 1, 127, 128, 129}) cuts.push_back(c);
  cuts.push_back(full.size() - 1);
  cuts.push_back(full.size());

  const fs::path cut_path = dir.path() / "cut.frames";
  for (std::uint64_t cut : cuts) {
    SCOPED_TRACE("cut at byte " + std::to_string(cut) + " of " + std::to_string(full.size()));
    write_all(cut_path, std::span<const std::uint8_t>(full).first(cut));
    auto r = FrameLogReader::open(cut_path);
    if (cut < kFrameLogFileHeaderBytes) {
      ASSERT_FALSE(r.ok());
      EXPECT_EQ(r.error().code, ErrorCode::kCorrupt);
      continue;
    }
    ASSERT_TRUE(r.ok()) << r.error().message;
    std::vector<std::size_t> complete;
    std::uint64_t last_end = kFrameLogFileHeaderBytes;
    for (std::size_t i = 0; i < written.size(); ++i) {
      if (written[i].end <= cut) {
        complete.push_back(i);
        last_end = written[i].end;
      }
    }
    expect_frames(**r, written, complete);
    EXPECT_TRUE((*r)->report().bad_records.empty());
    EXPECT_EQ((*r)->report().data_end, last_end);
    EXPECT_LE((*r)->report().tail_garbage_bytes, cut - last_end);
    EXPECT_EQ((*r)->report().index_used, cut == full.size());
  }
}

// Catches recover() losing a complete frame, leaving the torn tail, or writing an index that the
// reader then rejects; and catches it touching a log that was closed cleanly.
TEST(FrameLog, RecoverAfterACutKeepsEveryCompleteFrameAndWritesAnIndex) {
  TempDir dir;
  const FrameLogHeader h = small_header(FrameFormat::kBayerRggb8, 12, 6);
  const fs::path full_path = dir.path() / "full.frames";
  const auto written = write_log(full_path, h, 15);
  const Bytes full = read_all(full_path);

  auto clean = recover(full_path);
  ASSERT_TRUE(clean.ok()) << clean.error().message;
  EXPECT_FALSE(clean->changed);
  EXPECT_EQ(clean->frames, written.size());
  EXPECT_EQ(read_all(full_path), full);

  std::mt19937_64 rng(99);
  const fs::path cut_path = dir.path() / "cut.frames";
  for (int trial = 0; trial < 60; ++trial) {
    const std::uint64_t cut =
        kFrameLogFileHeaderBytes + rng() % (full.size() - kFrameLogFileHeaderBytes);
    SCOPED_TRACE("cut at byte " + std::to_string(cut));
    write_all(cut_path, std::span<const std::uint8_t>(full).first(cut));
    std::vector<std::size_t> complete;
    std::uint64_t last_end = kFrameLogFileHeaderBytes;
    for (std::size_t i = 0; i < written.size(); ++i) {
      if (written[i].end <= cut) {
        complete.push_back(i);
        last_end = written[i].end;
      }
    }
    auto rec = recover(cut_path);
    ASSERT_TRUE(rec.ok()) << rec.error().message;
    EXPECT_TRUE(rec->changed);
    EXPECT_EQ(rec->frames, complete.size());
    if (complete.empty()) {
      EXPECT_FALSE(rec->first_trigger || rec->last_trigger);
    } else {
      EXPECT_EQ(rec->first_trigger, written[complete.front()].meta.trigger_index);
      EXPECT_EQ(rec->last_trigger, written[complete.back()].meta.trigger_index);
    }
    EXPECT_EQ(rec->truncated_bytes, cut - last_end);
    EXPECT_EQ(fs::file_size(cut_path), last_end + kFrameRecordMinBytes +
                                           complete.size() * kFrameLogIndexEntryBytes +
                                           kFrameLogFooterBytes);
    auto r = open_ok(cut_path);
    ASSERT_TRUE(r);
    EXPECT_TRUE(r->report().index_used) << r->report().index_problem;
    EXPECT_EQ(r->report().tail_garbage_bytes, 0u);
    expect_frames(*r, written, complete);
  }
  // Catches the counts of a cleanly closed log taken from its index when payloads were to be
  // checked (what the session's recovery counts a take by): frame 4's payload is damaged.
  Bytes damaged = full;
  damaged[written[4].offset + kFrameRecordHeaderBytes + 3] ^= 0x40;
  write_all(cut_path, damaged);
  auto quick = recover(cut_path);
  ASSERT_TRUE(quick.ok()) << quick.error().message;
  EXPECT_EQ(quick->frames, written.size());  // the index alone
  auto verified = recover(cut_path, /*verify_indexed_payloads=*/true);
  ASSERT_TRUE(verified.ok()) << verified.error().message;
  EXPECT_FALSE(verified->changed);
  EXPECT_EQ(verified->frames, written.size() - 1);
  ASSERT_EQ(verified->bad_records.size(), 1u);
  EXPECT_EQ(verified->bad_records[0].offset, written[4].offset);
  EXPECT_EQ(verified->first_trigger, written.front().meta.trigger_index);
  EXPECT_EQ(verified->last_trigger, written.back().meta.trigger_index);
  EXPECT_EQ(read_all(cut_path), damaged);  // a closed log is left as it is

  write_all(cut_path, std::span<const std::uint8_t>(full).first(100));
  auto torn_header = recover(cut_path);
  ASSERT_FALSE(torn_header.ok());
  EXPECT_EQ(torn_header.error().code, ErrorCode::kCorrupt);
}

// Catches a reader that returns a frame whose payload or header was damaged, stops at the first
// damage, or does not say where it was: frame 5's payload and frame 9's header are corrupted.
TEST(FrameLog, SkipsAndReportsRecordsWithABadCrc) {
  TempDir dir;
  const FrameLogHeader h = small_header();
  const fs::path path = dir.path() / "log.frames";
  const auto written = write_log(path, h, 14);
  Bytes bytes = read_all(path);
  bytes[written[5].offset + kFrameRecordHeaderBytes + 40] ^= 0x10;  // payload of frame 5
  bytes[written[9].offset + 30] ^= 0x01;                            // trigger index of frame 9
  write_all(path, bytes);

  std::vector<std::size_t> good;
  for (std::size_t i = 0; i < written.size(); ++i) {
    if (i != 5 && i != 9) good.push_back(i);
  }
  for (bool use_index : {true, false}) {
    SCOPED_TRACE(use_index ? "index" : "scan");
    FrameLogReaderOptions o;
    o.use_index = use_index;
    auto r = open_ok(path, o);
    ASSERT_TRUE(r);
    // The damaged header of frame 9 makes the index inconsistent, so it is rebuilt.
    EXPECT_TRUE(r->report().index_rebuilt);
    expect_frames(*r, written, good);
    const auto& bad = r->report().bad_records;
    ASSERT_EQ(bad.size(), 2u);
    EXPECT_EQ(bad[0].offset, written[5].offset);
    EXPECT_EQ(bad[0].frame_number, 5u);
    EXPECT_EQ(bad[0].reason, "record CRC mismatch");
    EXPECT_EQ(bad[1].offset, written[9].offset);
    EXPECT_EQ(bad[1].bytes, written[9].end - written[9].offset);
    EXPECT_FALSE(bad[1].frame_number.has_value());
    EXPECT_EQ(r->report().tail_garbage_bytes, 0u);
  }
}

// Catches a fast (index-only) open that hands out a damaged payload: the index is intact, so
// frame 3 is listed, but reading it is kCorrupt; with verification it is skipped and reported.
TEST(FrameLog, IndexedOpenChecksPayloadsOnRead) {
  TempDir dir;
  const fs::path path = dir.path() / "log.frames";
  FrameLogWriterOptions zo;
  zo.codec = FrameCodec::kZstd;
  const auto written = write_log(path, small_header(), 6, zo);
  Bytes bytes = read_all(path);
  bytes[written[4].offset + kFrameRecordHeaderBytes + 3] ^= 0x80;  // inside a zstd payload
  bytes[written[3].offset + kFrameRecordHeaderBytes + 3] ^= 0x80;  // inside a raw payload
  write_all(path, bytes);
  FrameLogReaderOptions fast;
  fast.verify_payloads = false;
  auto r = open_ok(path, fast);
  ASSERT_TRUE(r);
  EXPECT_TRUE(r->report().index_used);
  ASSERT_EQ(r->frame_count(), 6u);
  for (std::size_t i : {3, 4}) {
    auto b = r->read_bytes(i);
    ASSERT_FALSE(b.ok());
    EXPECT_EQ(b.error().code, ErrorCode::kCorrupt);
    EXPECT_NE(b.error().message.find("CRC32C"), std::string::npos) << b.error().message;
  }
  EXPECT_EQ(r->read_bytes(6).error().code, ErrorCode::kOutOfRange);
  auto v = open_ok(path);
  ASSERT_TRUE(v);
  EXPECT_TRUE(v->report().index_used);
  expect_frames(*v, written, {0, 1, 2, 5});
  EXPECT_EQ(v->report().bad_records.size(), 2u);
}

// Catches a reader that gives up, or returns junk, when bytes that are not records follow the
// log or sit between records (a false sync word included): every frame comes back, and the
// garbage is measured exactly.
TEST(FrameLog, ResynchronisesAfterGarbageInTheMiddleAndAtTheEnd) {
  TempDir dir;
  const fs::path path = dir.path() / "log.frames";
  const auto written = write_log(path, small_header(), 10);
  const Bytes full = read_all(path);
  std::mt19937_64 rng(3);
  Bytes garbage(777);
  for (auto& b : garbage) b = static_cast<std::uint8_t>(rng());
  // A false sync word with a bad header CRC, and one near the end that cannot hold a record.
  const std::uint8_t sync[4] = {0xF7, 'F', 'R', 'M'};
  std::memcpy(garbage.data() + 100, sync, 4);
  std::memcpy(garbage.data() + garbage.size() - 50, sync, 4);

  // At the end, after the index and footer: the footer is no longer last, so the index is rebuilt.
  Bytes appended = full;
  appended.insert(appended.end(), garbage.begin(), garbage.end());
  write_all(path, appended);
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  EXPECT_TRUE(r->report().index_rebuilt);
  EXPECT_FALSE(r->report().index_problem.empty());
  EXPECT_EQ(r->report().tail_garbage_bytes, garbage.size());
  EXPECT_TRUE(r->report().bad_records.empty());
  expect_frames(*r, written, all_of(written.size()));

  // In the middle, between frames 3 and 4 (offsets after it shift by the garbage size).
  Bytes middle(full.begin(), full.begin() + static_cast<std::ptrdiff_t>(written[4].offset));
  middle.insert(middle.end(), garbage.begin(), garbage.end());
  middle.insert(middle.end(), full.begin() + static_cast<std::ptrdiff_t>(written[4].offset),
                full.begin() + static_cast<std::ptrdiff_t>(written.back().end));
  write_all(path, middle);
  auto m = open_ok(path);
  ASSERT_TRUE(m);
  ASSERT_EQ(m->frame_count(), written.size());
  ASSERT_EQ(m->report().bad_records.size(), 1u);
  EXPECT_EQ(m->report().bad_records[0].offset, written[4].offset);
  EXPECT_EQ(m->report().bad_records[0].bytes, garbage.size());
  EXPECT_EQ(m->report().tail_garbage_bytes, 0u);
  for (std::size_t i = 0; i < written.size(); ++i) {
    EXPECT_EQ(m->info(i).frame_number, i);
    EXPECT_EQ(m->read_bytes(i).value(), written[i].payload);
  }
}

// Catches a reader that trusts an index which does not describe the file: a missing index, an
// index entry pointing at the wrong record, and records appended after a closed log's index
// all lead to a rebuild that finds every frame (and skips the stale index record).
TEST(FrameLog, RebuildsAMissingOrStaleIndex) {
  TempDir dir;
  const FrameLogHeader h = small_header();
  const fs::path path = dir.path() / "log.frames";
  const auto written = write_log(path, h, 8);
  const Bytes full = read_all(path);
  const std::uint64_t index_offset = written.back().end;

  write_all(path, std::span<const std::uint8_t>(full).first(index_offset));
  auto missing = open_ok(path);
  ASSERT_TRUE(missing);
  EXPECT_TRUE(missing->report().index_rebuilt);
  EXPECT_NE(missing->report().index_problem.find("did not close"), std::string::npos);
  expect_frames(*missing, written, all_of(written.size()));

  // Entry 2 points at frame 3's record (index CRC recomputed, so only the cross-check sees it).
  Bytes stale = full;
  const std::size_t entry2 = index_offset + kFrameRecordHeaderBytes + 2 * kFrameLogIndexEntryBytes;
  put_u64(stale, entry2 + 8, written[3].offset);
  const std::size_t index_record = kFrameRecordMinBytes + written.size() * kFrameLogIndexEntryBytes;
  put_u32(stale, index_offset + index_record - 4,
          crc32c({stale.data() + index_offset, index_record - 4}));
  write_all(path, stale);
  auto wrong = open_ok(path);
  ASSERT_TRUE(wrong);
  EXPECT_TRUE(wrong->report().index_rebuilt);
  EXPECT_NE(wrong->report().index_problem.find("index entry 2"), std::string::npos)
      << wrong->report().index_problem;
  expect_frames(*wrong, written, all_of(written.size()));

  // One more frame after the footer, as a writer that reopened the log would leave it.
  auto encoder = FrameRecordEncoder::create(h);
  ASSERT_TRUE(encoder.ok());
  Written extra;
  extra.meta.trigger_index = 999;
  extra.payload.assign(static_cast<std::size_t>(h.frame_bytes()), 0x5A);
  Bytes grown = full;
  extra.offset = grown.size();
  ASSERT_TRUE(encoder->encode(written.size(), extra.meta, extra.payload, &grown).ok());
  extra.end = grown.size();
  write_all(path, grown);
  auto after = open_ok(path);
  ASSERT_TRUE(after);
  EXPECT_TRUE(after->report().index_rebuilt);
  EXPECT_EQ(after->report().tail_garbage_bytes, 0u);
  EXPECT_TRUE(after->report().bad_records.empty());
  auto all = written;
  all.push_back(extra);
  expect_frames(*after, all, all_of(all.size()));
}

// Catches a reader that believes a length field: a record whose (CRC-valid) length points past
// the end of the file or is absurdly large, in the middle and at the end, is skipped without a
// crash; the huge claims run in a child process whose address space may grow by 512 MiB only, so
// a reader that allocates what the field says (2 GiB and more) fails and the test with it.
TEST(FrameLog, NeverTrustsALengthField) {
  TempDir dir;
  // The largest frames a log may hold (65535 x 32767 mono8, 2 GiB), so that the frame-size bound
  // alone would allow a huge allocation; only the file-size bound stops it.
  FrameLogHeader h = small_header(FrameFormat::kMono8, 65535, 32767);
  const fs::path big_path = dir.path() / "big.frames";
  {
    auto w = FrameLogWriter::create(big_path, h);
    ASSERT_TRUE(w.ok()) << w.error().message;
    ASSERT_TRUE((*w)->close().ok());
  }
  Bytes big = read_all(big_path);
  big.resize(kFrameLogFileHeaderBytes);  // drop the empty index
  // A record header claiming a full 2 GiB frame (valid header CRC), then 1000 bytes of payload.
  Bytes rec(kFrameRecordHeaderBytes + 1000, 0);
  const std::uint8_t sync[4] = {0xF7, 'F', 'R', 'M'};
  std::memcpy(rec.data(), sync, 4);
  rec[4] = 1;   // kind: frame
  rec[6] = 96;  // header size
  const std::uint64_t frame = h.frame_bytes();
  put_u64(rec, 8, frame + kFrameRecordMinBytes);
  put_u64(rec, 56, frame);
  put_u64(rec, 64, frame);
  fix_record_header_crc(rec, 0);
  big.insert(big.end(), rec.begin(), rec.end());
  // And one claiming 2^62 bytes.
  put_u64(rec, 8, std::uint64_t{1} << 62);
  put_u64(rec, 56, (std::uint64_t{1} << 62) - kFrameRecordMinBytes);
  fix_record_header_crc(rec, 0);
  big.insert(big.end(), rec.begin(), rec.end());
  write_all(big_path, big);

  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
#if !defined(__SANITIZE_ADDRESS__)
    // 512 MiB more than the process maps already (shared libraries, the test's own data).
    std::ifstream statm("/proc/self/statm");
    std::uint64_t pages = 0;
    statm >> pages;
    const rlim_t cap =
        pages * static_cast<std::uint64_t>(::sysconf(_SC_PAGESIZE)) + (std::uint64_t{512} << 20);
    rlimit limit{cap, cap};
    ::setrlimit(RLIMIT_AS, &limit);
    // The cap works: a 1 GiB allocation fails under it.
    void* probe = std::malloc(std::size_t{1} << 30);
    if (probe != nullptr) ::_exit(2);
#endif
    auto r = FrameLogReader::open(big_path);
    const bool ok = r.ok() && (*r)->frame_count() == 0 && (*r)->report().bad_records.empty() &&
                    (*r)->report().tail_garbage_bytes == big.size() - kFrameLogFileHeaderBytes;
    ::_exit(ok ? 0 : 1);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "status " << status;

  // In the middle of a normal log: frame 3's length fields (CRC-valid) point past the end.
  const fs::path path = dir.path() / "log.frames";
  const auto written = write_log(path, small_header(), 8);
  Bytes bytes = read_all(path);
  const std::size_t at = written[3].offset;
  put_u64(bytes, at + 8, bytes.size() * 4);
  put_u64(bytes, at + 56, bytes.size() * 4 - kFrameRecordMinBytes);
  fix_record_header_crc(bytes, at);
  write_all(path, bytes);
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  expect_frames(*r, written, {0, 1, 2, 4, 5, 6, 7});
  ASSERT_EQ(r->report().bad_records.size(), 1u);
  EXPECT_EQ(r->report().bad_records[0].offset, at);
  // Without the index, the scan resynchronises on frame 4.
  bytes.resize(static_cast<std::size_t>(written.back().end));
  write_all(path, bytes);
  auto s = open_ok(path);
  ASSERT_TRUE(s);
  expect_frames(*s, written, {0, 1, 2, 4, 5, 6, 7});
  EXPECT_EQ(s->report().tail_garbage_bytes, 0u);
}

// Catches a reader that hands out a damaged frame, crashes or reads out of bounds on damage it
// was not written for: 400 seeded trials flip 1..8 random bytes anywhere in a closed log (file
// header excepted) and open it with and without the index. Every frame returned must be the
// frame written under its number, byte for byte, and frames whose bytes were untouched must all
// come back.
TEST(FrameLog, RandomDamageNeverYieldsAWrongFrame) {
  TempDir dir;
  const FrameLogHeader h = small_header(FrameFormat::kRgb8, 9, 5);
  FrameLogWriterOptions o;
  o.codec = FrameCodec::kZstd;
  const fs::path path = dir.path() / "log.frames";
  const auto written = write_log(path, h, 12, o);
  const Bytes full = read_all(path);
  std::mt19937_64 rng(77);
  for (int trial = 0; trial < 400; ++trial) {
    Bytes damaged = full;
    std::set<std::uint64_t> hit;
    const int flips = 1 + static_cast<int>(rng() % 8);
    for (int k = 0; k < flips; ++k) {
      const std::uint64_t at =
          kFrameLogFileHeaderBytes + rng() % (full.size() - kFrameLogFileHeaderBytes);
      damaged[at] ^= static_cast<std::uint8_t>(1 + rng() % 255);
      hit.insert(at);
    }
    write_all(path, damaged);
    for (bool use_index : {true, false}) {
      SCOPED_TRACE("trial " + std::to_string(trial) + (use_index ? " index" : " scan"));
      FrameLogReaderOptions ro;
      ro.use_index = use_index;
      auto r = FrameLogReader::open(path, ro);
      ASSERT_TRUE(r.ok()) << r.error().message;
      std::set<std::uint64_t> returned;
      for (std::size_t i = 0; i < (*r)->frame_count(); ++i) {
        const std::uint64_t n = (*r)->info(i).frame_number;
        ASSERT_LT(n, written.size());
        ASSERT_TRUE(returned.insert(n).second) << "frame " << n << " returned twice";
        EXPECT_EQ((*r)->meta(i), written[n].meta);
        EXPECT_EQ((*r)->read_bytes(i).value(), written[n].payload) << "frame " << n;
      }
      for (std::size_t n = 0; n < written.size(); ++n) {
        const auto first = hit.lower_bound(written[n].offset);
        const bool untouched = first == hit.end() || *first >= written[n].end;
        if (untouched) {
          EXPECT_TRUE(returned.count(n)) << "intact frame " << n << " lost";
        }
      }
    }
  }
}

// Catches a buffered or O_DIRECT writer that loses, reorders or misaligns records: records
// straddle buffer boundaries, flush() pads to a block with a padding record, every write is a
// whole number of blocks until close, and the reader skips padding.
TEST(FrameLog, BufferedAndDirectWritersProduceTheSameFrames) {
  TempDir dir;
  const FrameLogHeader h = small_header(FrameFormat::kMono8, 40, 30);  // 1,200-byte frames
  for (bool direct : {false, true}) {
    SCOPED_TRACE(direct ? "O_DIRECT" : "buffered");
    FrameLogWriterOptions o;
    o.buffer_bytes = 8192;
    o.direct_io = direct;
    o.codec = FrameCodec::kZstd;
    const fs::path path = dir.path() / (direct ? "direct.frames" : "buffered.frames");
    auto w = FrameLogWriter::create(path, h, o);
    if (!w.ok() && w.error().code == ErrorCode::kUnsupported) {
      GTEST_SKIP() << "no O_DIRECT on " << fs::temp_directory_path() << ": " << w.error().message;
    }
    ASSERT_TRUE(w.ok()) << w.error().message;
    std::mt19937_64 rng(5);
    std::vector<Written> written;
    for (int i = 0; i < 30; ++i) {
      Written f;
      f.meta = random_meta(rng, static_cast<std::uint64_t>(i));
      f.payload = make_payload(h, rng, i % 3 == 0);
      f.offset = (*w)->bytes_written();
      ASSERT_TRUE((*w)->append(f.meta, f.payload).ok());
      f.end = (*w)->bytes_written();
      written.push_back(std::move(f));
      if (i % 7 == 6) {
        ASSERT_TRUE((*w)->sync().ok());
        if (direct) {
          EXPECT_EQ((*w)->bytes_written() % 4096, 0u);
        }
        EXPECT_EQ(fs::file_size(path), (*w)->bytes_written());
      }
    }
    ASSERT_TRUE((*w)->close().ok());
    auto r = open_ok(path);
    ASSERT_TRUE(r);
    EXPECT_TRUE(r->report().index_used);
    expect_frames(*r, written, all_of(written.size()));
    FrameLogReaderOptions scan;
    scan.use_index = false;
    auto s = open_ok(path, scan);
    ASSERT_TRUE(s);
    expect_frames(*s, written, all_of(written.size()));
    EXPECT_TRUE(s->report().bad_records.empty());
    if (direct) {
      EXPECT_GE(s->report().padding_records, 5u);  // create + 4 syncs
    }
  }
}

// Catches a batch API that writes a malformed batch or numbers frames wrongly: records encoded
// on the side (with padding between) go out in one call, a batch with a wrong frame number is
// refused with nothing written.
TEST(FrameLog, AppendsRecordsEncodedIntoACallersBuffer) {
  TempDir dir;
  const FrameLogHeader h = small_header(FrameFormat::kRgb8, 8, 4);
  const fs::path path = dir.path() / "log.frames";
  auto w = FrameLogWriter::create(path, h);
  ASSERT_TRUE(w.ok());
  auto encoder = FrameRecordEncoder::create(h, FrameCodec::kZstd, 3);
  ASSERT_TRUE(encoder.ok());
  std::mt19937_64 rng(11);
  std::vector<Written> written;
  Bytes batch;
  for (int i = 0; i < 5; ++i) {
    Written f;
    f.meta = random_meta(rng, static_cast<std::uint64_t>(i) * 3);
    f.payload = make_payload(h, rng, i % 2 == 0);
    f.offset = kFrameLogFileHeaderBytes + batch.size();
    ASSERT_TRUE(encoder->encode(static_cast<std::uint64_t>(i), f.meta, f.payload, &batch).ok());
    f.end = kFrameLogFileHeaderBytes + batch.size();
    if (i == 2) FrameRecordEncoder::encode_padding(300, &batch);
    written.push_back(std::move(f));
  }
  Bytes wrong;
  ASSERT_TRUE(encoder->encode(7, FrameRecordMeta{}, written[0].payload, &wrong).ok());
  const Status refused = (*w)->append_encoded(wrong);
  EXPECT_EQ(refused.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(refused.error().message.find("frame number 7 where 0 is next"), std::string::npos)
      << refused.error().message;
  EXPECT_EQ((*w)->bytes_written(), kFrameLogFileHeaderBytes);
  ASSERT_TRUE((*w)->append_encoded(batch).ok());
  EXPECT_EQ((*w)->next_frame_number(), 5u);
  ASSERT_TRUE((*w)->close().ok());
  auto r = open_ok(path);
  ASSERT_TRUE(r);
  EXPECT_TRUE(r->report().index_used);
  expect_frames(*r, written, all_of(written.size()));
}

// Catches writer and reader errors that crash, pass silently, or do not say what to do.
TEST(FrameLog, RejectsBadInputWithClearErrors) {
  TempDir dir;
  const fs::path path = dir.path() / "log.frames";
  FrameLogHeader bad_id = small_header();
  bad_id.camera_id = "cam 0";
  auto e1 = FrameLogWriter::create(path, bad_id);
  ASSERT_FALSE(e1.ok());
  EXPECT_EQ(e1.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(e1.error().message.find("camera id 'cam 0'"), std::string::npos);
  FrameLogHeader zero = small_header();
  zero.width = 0;
  EXPECT_EQ(FrameLogWriter::create(path, zero).error().code, ErrorCode::kInvalidArgument);
  FrameLogWriterOptions direct_unbuffered;
  direct_unbuffered.direct_io = true;
  EXPECT_EQ(FrameLogWriter::create(path, small_header(), direct_unbuffered).error().code,
            ErrorCode::kInvalidArgument);
  FrameLogWriterOptions level;
  level.codec = FrameCodec::kZstd;
  level.zstd_level = 40;
  EXPECT_EQ(FrameLogWriter::create(path, small_header(), level).error().code,
            ErrorCode::kInvalidArgument);
  auto nofolder = FrameLogWriter::create(dir.path() / "missing" / "x.frames", small_header());
  EXPECT_EQ(nofolder.error().code, ErrorCode::kNotFound);
  EXPECT_FALSE(fs::exists(path));

  auto w = FrameLogWriter::create(path, small_header());
  ASSERT_TRUE(w.ok());
  auto again = FrameLogWriter::create(path, small_header());
  EXPECT_EQ(again.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(again.error().message.find("already exists"), std::string::npos);
  const Bytes short_payload(10);
  const Status wrong_size = (*w)->append(FrameRecordMeta{}, short_payload);
  EXPECT_EQ(wrong_size.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(wrong_size.error().message.find("is 128 bytes, the payload has 10"), std::string::npos)
      << wrong_size.error().message;
  EXPECT_EQ((*w)->next_frame_number(), 0u);
  ASSERT_TRUE((*w)->close().ok());
  EXPECT_EQ((*w)->append(FrameRecordMeta{}, Bytes(128)).error().code, ErrorCode::kInvalidArgument);
  EXPECT_TRUE((*w)->close().ok());

  auto m =
      FrameLogWriter::create(dir.path() / "m.frames", small_header(FrameFormat::kMask1, 10, 2));
  ASSERT_TRUE(m.ok());
  const Bytes padding_set = {0xFF, 0x07, 0x00, 0x00};  // bits 10..15 of row 0 set
  EXPECT_EQ((*m)->append(FrameRecordMeta{}, padding_set).error().code, ErrorCode::kInvalidArgument);
  EXPECT_TRUE((*m)->append(FrameRecordMeta{}, Bytes{0xFF, 0x03, 0x00, 0x01}).ok());

  // A disk that is full: kNoSpace, with the path.
  if (fs::exists("/dev/full")) {
    FrameLogWriterOptions over;
    over.overwrite = true;
    auto full = FrameLogWriter::create("/dev/full", small_header(), over);
    ASSERT_FALSE(full.ok());
    EXPECT_EQ(full.error().code, ErrorCode::kNoSpace) << full.error().message;
  }

  // Readers.
  EXPECT_EQ(FrameLogReader::open(dir.path() / "nope.frames").error().code, ErrorCode::kNotFound);
  const fs::path junk = dir.path() / "junk.frames";
  write_all(junk, Bytes(500, 'x'));
  auto not_log = FrameLogReader::open(junk);
  EXPECT_EQ(not_log.error().code, ErrorCode::kCorrupt);
  EXPECT_NE(not_log.error().message.find("not a frame log"), std::string::npos);
  Bytes log = read_all(path);
  log[40] ^= 1;  // inside the camera id: header CRC mismatch
  write_all(junk, log);
  auto damaged = FrameLogReader::open(junk);
  EXPECT_EQ(damaged.error().code, ErrorCode::kCorrupt);
  EXPECT_NE(damaged.error().message.find("CRC32C"), std::string::npos);
  log[40] ^= 1;
  log[8] = 2;  // format version 2, CRC recomputed
  put_u32(log, 124, crc32c({log.data(), 124}));
  write_all(junk, log);
  auto newer = FrameLogReader::open(junk);
  EXPECT_EQ(newer.error().code, ErrorCode::kUnsupported);
  EXPECT_NE(newer.error().message.find("update fvv"), std::string::npos);
  auto header = read_frame_log_header(path);
  ASSERT_TRUE(header.ok());
  EXPECT_EQ(*header, small_header());
}

// Catches on-disk codes that drift from docs/frame_log.md (they are part of the format).
TEST(FrameLog, FormatCodesAndNamesAreStable) {
  EXPECT_EQ(static_cast<int>(FrameFormat::kMono8), 1);
  EXPECT_EQ(static_cast<int>(FrameFormat::kRgb8), 2);
  EXPECT_EQ(static_cast<int>(FrameFormat::kBayerRggb8), 3);
  EXPECT_EQ(static_cast<int>(FrameFormat::kBayerGbrg8), 6);
  EXPECT_EQ(static_cast<int>(FrameFormat::kMask1), 16);
  for (FrameFormat f :
       {FrameFormat::kMono8, FrameFormat::kRgb8, FrameFormat::kBayerRggb8, FrameFormat::kBayerBggr8,
        FrameFormat::kBayerGrbg8, FrameFormat::kBayerGbrg8, FrameFormat::kMask1}) {
    EXPECT_EQ(parse_frame_format(to_string(f)).value(), f);
  }
  EXPECT_FALSE(parse_frame_format("mono16").ok());
  EXPECT_EQ(frame_bytes(FrameFormat::kMask1, 9, 3), 6u);
  EXPECT_EQ(frame_bytes(FrameFormat::kRgb8, 9, 3), 81u);
  EXPECT_EQ(to_pixel_format(FrameFormat::kBayerBggr8).value(), PixelFormat::kBayerBggr8);
  EXPECT_EQ(to_pixel_format(FrameFormat::kMask1).error().code, ErrorCode::kUnsupported);

  // The file header starts with the magic and version 1, little-endian.
  TempDir dir;
  const fs::path path = dir.path() / "x.frames";
  ASSERT_TRUE(FrameLogWriter::create(path, small_header())->get()->close().ok());
  const Bytes b = read_all(path);
  ASSERT_EQ(b.size(), kFrameLogFileHeaderBytes + kFrameRecordMinBytes + kFrameLogFooterBytes);
  EXPECT_EQ(std::string(b.begin(), b.begin() + 8), "FVVFRLOG");
  EXPECT_EQ(b[8], 1);
  EXPECT_EQ(b[12], 1);   // mono8
  EXPECT_EQ(b[16], 16);  // width
  EXPECT_EQ(get_u64(b, 24), 1700000000123456789u);
  EXPECT_EQ(std::string(b.end() - 32, b.end() - 24), "FVVFRIDX");
  EXPECT_EQ(get_u64(b, b.size() - 24), kFrameLogFileHeaderBytes);  // index offset
}

}  // namespace
}  // namespace fvv
