// Frame log benchmarks: append and read throughput for mono8 camera frames, raw and zstd level 1.
// Results and the machine they ran on are in docs/frame_log.md.
//
// Frames look like a camera's (two contents, see camera_frames); eight different frames are
// cycled. Files go to the temporary folder (TMPDIR, else /tmp) and are
// removed; a writer is replaced every 256 MiB so that the file stays bounded.
//
// Arguments: width, height, codec (0 raw, 1 zstd level 1), content (0 noisy gradient, 1 studio
// view), and for appends direct I/O (0 page cache, 1 O_DIRECT with a 4 MiB buffer). Appends to the
// page cache measure the writer's CPU cost (encode, CRC, copy, write(2)); O_DIRECT appends the
// disk. Reads are from the page cache (the log was just written): positional read, CRC check and
// zstd decoding.
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "core/frame_log.h"

namespace {

namespace fs = std::filesystem;
using fvv::FrameCodec;
using fvv::FrameFormat;
using fvv::FrameLogHeader;
using fvv::FrameLogReader;
using fvv::FrameLogWriter;
using fvv::FrameLogWriterOptions;
using fvv::FrameRecordMeta;

// content 0: a gradient over the whole range with +-2 levels of sensor noise (zstd level 1 cannot
// shrink it: no repeats, a flat histogram). content 1: a studio view, a grey backdrop (level
// 60 +-1) with a bright "actor" ellipse (level 150..200 +-2) over about a fifth of the frame.
std::vector<std::vector<std::uint8_t>> camera_frames(int width, int height, int content) {
  std::mt19937 rng(42);
  std::uniform_int_distribution<int> noise2(-2, 2);
  std::uniform_int_distribution<int> noise1(-1, 1);
  std::vector<std::vector<std::uint8_t>> frames(8);
  for (std::size_t f = 0; f < frames.size(); ++f) {
    auto& v = frames[f];
    v.resize(static_cast<std::size_t>(width) * static_cast<std::size_t>(height));
    const double cx = width * (0.4 + 0.02 * static_cast<double>(f));
    for (int y = 0; y < height; ++y) {
      for (int x = 0; x < width; ++x) {
        int level;
        if (content == 0) {
          level =
              (x * 160 / width + y * 80 / height + static_cast<int>(f) * 3) % 240 + 8 + noise2(rng);
        } else {
          const double dx = (x - cx) / (0.18 * width);
          const double dy = (y - 0.5 * height) / (0.4 * height);
          level =
              dx * dx + dy * dy < 1.0 ? 150 + (y * 50 / height) + noise2(rng) : 60 + noise1(rng);
        }
        v[static_cast<std::size_t>(y) * width + x] = static_cast<std::uint8_t>(level);
      }
    }
  }
  return frames;
}

FrameLogHeader header(int width, int height) {
  FrameLogHeader h;
  h.camera_id = "bench";
  h.format = FrameFormat::kMono8;
  h.width = width;
  h.height = height;
  return h;
}

fs::path temp_log(const char* name) {
  return fs::temp_directory_path() / (std::string("fvv_frame_log_bench_") + name + "_" +
                                      std::to_string(::getpid()) + ".frames");
}

void BM_Append(benchmark::State& state) {
  const int width = static_cast<int>(state.range(0));
  const int height = static_cast<int>(state.range(1));
  FrameLogWriterOptions options;
  options.codec = state.range(2) != 0 ? FrameCodec::kZstd : FrameCodec::kNone;
  options.zstd_level = 1;
  options.overwrite = true;
  if (state.range(4) != 0) {
    options.direct_io = true;
    options.buffer_bytes = std::size_t{4} << 20;
  }
  const auto frames = camera_frames(width, height, static_cast<int>(state.range(3)));
  const fs::path path = temp_log("append");
  auto writer = FrameLogWriter::create(path, header(width, height), options);
  if (!writer.ok()) {
    state.SkipWithError(writer.error().message.c_str());
    return;
  }
  std::unique_ptr<FrameLogWriter> w = std::move(writer).value();
  FrameRecordMeta meta;
  std::uint64_t stored = 0;
  for (auto _ : state) {
    meta.trigger_index++;
    if (!w->append(meta, frames[meta.trigger_index % frames.size()]).ok()) {
      state.SkipWithError("append failed");
      break;
    }
    if (w->bytes_written() > (std::uint64_t{256} << 20)) {
      state.PauseTiming();
      stored += w->bytes_written();
      (void)w->close();
      w = FrameLogWriter::create(path, header(width, height), options).value();
      state.ResumeTiming();
    }
  }
  // Closing (flush, index, fdatasync) is part of the cost of a take.
  if (!w->close().ok()) state.SkipWithError("close failed");
  stored += w->bytes_written();
  fs::remove(path);
  state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(frames[0].size()));
  state.counters["stored_ratio"] =
      static_cast<double>(stored) /
      static_cast<double>(state.iterations() * static_cast<std::int64_t>(frames[0].size()));
}
BENCHMARK(BM_Append)
    ->ArgNames({"w", "h", "zstd", "content", "direct"})
    ->Args({640, 480, 0, 1, 0})
    ->Args({640, 480, 1, 0, 0})
    ->Args({640, 480, 1, 1, 0})
    ->Args({1920, 1200, 0, 1, 0})
    ->Args({1920, 1200, 1, 0, 0})
    ->Args({1920, 1200, 1, 1, 0})
    ->Args({1920, 1200, 0, 1, 1})
    ->Unit(benchmark::kMicrosecond)
    ->UseRealTime();

void BM_Read(benchmark::State& state) {
  const int width = static_cast<int>(state.range(0));
  const int height = static_cast<int>(state.range(1));
  FrameLogWriterOptions options;
  options.codec = state.range(2) != 0 ? FrameCodec::kZstd : FrameCodec::kNone;
  options.overwrite = true;
  const auto frames = camera_frames(width, height, static_cast<int>(state.range(3)));
  const fs::path path = temp_log("read");
  constexpr int kFrames = 64;
  {
    auto w = FrameLogWriter::create(path, header(width, height), options).value();
    FrameRecordMeta meta;
    for (int i = 0; i < kFrames; ++i) {
      meta.trigger_index = static_cast<std::uint64_t>(i);
      if (!w->append(meta, frames[static_cast<std::size_t>(i) % frames.size()]).ok()) {
        state.SkipWithError("append failed");
        return;
      }
    }
    if (!w->close().ok()) state.SkipWithError("close failed");
  }
  fvv::FrameLogReaderOptions ro;
  ro.verify_payloads = false;
  auto reader = FrameLogReader::open(path, ro).value();
  std::vector<std::uint8_t> buffer;
  std::size_t i = 0;
  for (auto _ : state) {
    if (!reader->read_bytes(i++ % kFrames, &buffer).ok()) {
      state.SkipWithError("read failed");
      break;
    }
    benchmark::DoNotOptimize(buffer.data());
  }
  fs::remove(path);
  state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(frames[0].size()));
}
BENCHMARK(BM_Read)
    ->ArgNames({"w", "h", "zstd", "content"})
    ->Args({640, 480, 0, 1})
    ->Args({640, 480, 1, 1})
    ->Args({1920, 1200, 0, 1})
    ->Args({1920, 1200, 1, 1})
    ->Unit(benchmark::kMicrosecond);

// Opening a log without its index: scanning and checking every record (what recover() and a
// reader of a crashed take do). Bytes are the file's.
void BM_ScanWithoutIndex(benchmark::State& state) {
  const int width = 1920;
  const int height = 1200;
  const auto frames = camera_frames(width, height, 1);
  const fs::path path = temp_log("scan");
  FrameLogWriterOptions options;
  options.overwrite = true;
  std::uint64_t bytes = 0;
  {
    auto w = FrameLogWriter::create(path, header(width, height), options).value();
    FrameRecordMeta meta;
    for (int i = 0; i < 64; ++i) {
      if (!w->append(meta, frames[static_cast<std::size_t>(i) % frames.size()]).ok()) {
        state.SkipWithError("append failed");
        return;
      }
    }
    if (!w->close().ok()) state.SkipWithError("close failed");
    bytes = w->bytes_written();
  }
  fvv::FrameLogReaderOptions ro;
  ro.use_index = false;
  for (auto _ : state) {
    auto r = FrameLogReader::open(path, ro);
    if (!r.ok() || (*r)->frame_count() != 64) {
      state.SkipWithError("scan failed");
      break;
    }
  }
  fs::remove(path);
  state.SetBytesProcessed(state.iterations() * static_cast<std::int64_t>(bytes));
}
BENCHMARK(BM_ScanWithoutIndex)->Unit(benchmark::kMillisecond);

}  // namespace
