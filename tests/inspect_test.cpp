// fvv inspect and fvv export against a session whose contents are known exactly: two cameras
// on one host, 20 trigger pulses, camera 2 misses pulses 5 and 9; host and device timestamps
// with known jitter and skew; a background log for camera 1 only.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include "core/test_temp_dir.h"
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "core/frame_log.h"
#include "core/image.h"
#include "core/session.h"

namespace fvv {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

using fvv::testing::TempDir;

struct CommandRun {
  int exit_code = -1;
  std::string out;  // stdout
  std::string err;  // stderr
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Runs `fvv ARGS`, capturing stdout and stderr.
CommandRun fvv(const std::string& args, const fs::path& scratch) {
  const fs::path err = scratch / "stderr.txt";
  const std::string cmd = std::string(FVV_BINARY) + " " + args + " 2>" + err.string();
  CommandRun r;
  std::FILE* pipe = ::popen(cmd.c_str(), "r");
  if (pipe == nullptr) return r;
  char buf[4096];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, pipe)) > 0) r.out.append(buf, n);
  const int status = ::pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.err = slurp(err);
  return r;
}

constexpr int kWidth = 24;
constexpr int kHeight = 16;
constexpr std::int64_t kPeriodNs = 40'000'000;  // 25 fps
constexpr std::int64_t kBaseNs = 5'000'000'000;

// The scene cam1 sees: a smooth colour ramp, so that demosaicing it is close to the truth.
Image scene() {
  Image rgb = Image::create(kWidth, kHeight, PixelFormat::kRgb8).value();
  for (int y = 0; y < kHeight; ++y) {
    for (int x = 0; x < kWidth; ++x) {
      std::uint8_t* p = rgb.row(y) + 3 * x;
      p[0] = static_cast<std::uint8_t>(60 + 4 * x);
      p[1] = static_cast<std::uint8_t>(100 + 3 * y);
      p[2] = static_cast<std::uint8_t>(200 - 2 * x - 2 * y);
    }
  }
  return rgb;
}

// cam2's frame for trigger t: a distinct pattern per frame.
std::vector<std::uint8_t> mono_frame(std::uint64_t t) {
  std::vector<std::uint8_t> v(kWidth * kHeight);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<std::uint8_t>(i * 7 + t * 13);
  return v;
}

SessionInfo two_cameras() {
  SessionInfo s;
  s.id = "take-7";
  s.rig = "bench";
  s.cameras = {{"cam1", "SIM-1", "sim", kWidth, kHeight, PixelFormat::kBayerRggb8, 25.0},
               {"cam2", "SIM-2", "sim", kWidth, kHeight, PixelFormat::kMono8, 25.0}};
  s.hosts = {{"cap1", {"cam1", "cam2"}}};
  s.trigger = {"sim", "", 25.0};
  s.state = SessionState::kComplete;
  s.counts.triggers = 20;
  s.counts.cameras = {{"cam1", {20, 0}}, {"cam2", {18, 2}}};
  return s;
}

// Writes the session. cam1: host arrival alternates +0 / +0.1 ms around the 40 ms grid; cam2
// arrives 0.5 ms after the grid, exactly. Device clocks tick exactly 40 ms.
void write_session(const fs::path& folder, Image* bayer_out) {
  auto session = Session::create(folder, two_cameras());
  ASSERT_TRUE(session.ok()) << session.error().message;
  const Image bayer = convert(scene(), PixelFormat::kBayerRggb8).value();
  *bayer_out = bayer;
  auto w1 = session->create_log("cam1");
  ASSERT_TRUE(w1.ok()) << w1.error().message;
  FrameLogWriterOptions zstd;
  zstd.codec = FrameCodec::kZstd;
  auto w2 = session->create_log("cam2", LogKind::kTake, zstd);
  ASSERT_TRUE(w2.ok()) << w2.error().message;
  for (std::uint64_t t = 0; t < 20; ++t) {
    const auto k = static_cast<std::int64_t>(t);
    FrameRecordMeta m;
    m.trigger_index = t;
    m.device_timestamp_ns = 1'000'000 + t * 40'000'000;
    m.host_monotonic_ns = kBaseNs + k * kPeriodNs + (t % 2 == 1 ? 100'000 : 0);
    m.host_realtime_ns = 1'700'000'000'000'000'000 + m.host_monotonic_ns;
    m.exposure_us = 5000;
    ASSERT_TRUE((*w1)->append(m, bayer).ok());
    if (t == 5 || t == 9) continue;
    m.host_monotonic_ns = kBaseNs + k * kPeriodNs + 500'000;
    m.host_realtime_ns = 1'700'000'000'000'000'000 + m.host_monotonic_ns;
    ASSERT_TRUE((*w2)->append(m, mono_frame(t)).ok());
  }
  ASSERT_TRUE((*w1)->close().ok());
  ASSERT_TRUE((*w2)->close().ok());
  auto bg = session->create_log("cam1", LogKind::kBackground);
  ASSERT_TRUE(bg.ok());
  for (std::uint64_t t = 100; t < 103; ++t) {
    FrameRecordMeta m;
    m.trigger_index = t;
    m.host_monotonic_ns = static_cast<std::int64_t>(t) * kPeriodNs;
    ASSERT_TRUE((*bg)->append(m, bayer).ok());
  }
  ASSERT_TRUE((*bg)->close().ok());
}

const json& camera(const json& group, const std::string& id) {
  for (const json& c : group["cameras"]) {
    if (c["id"] == id) return c;
  }
  static const json none;
  ADD_FAILURE() << "no camera " << id;
  return none;
}

// Catches wrong gap detection (camera 2's missing pulses 5 and 9 must be reported as ranges
// [5,5] and [9,9], camera 1 has none), jitter that counts a gap as an interval, skew computed on
// the wrong clock or frames, and a background log that is not inspected.
TEST(FvvInspect, ReportsGapsJitterSkewAndLogState) {
  TempDir dir;
  const fs::path folder = dir.path() / "take-7";
  Image bayer;
  write_session(folder, &bayer);
  const CommandRun r = fvv("inspect " + folder.string() + " --json", dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json doc = json::parse(r.out);
  EXPECT_EQ(doc["id"], "take-7");
  EXPECT_EQ(doc["state"], "complete");
  const json& take = doc["logs"]["take"];
  EXPECT_EQ(take["trigger_range"], json::array({0, 19}));

  const json& c1 = camera(take, "cam1");
  EXPECT_EQ(c1["frames"], 20);
  EXPECT_EQ(c1["first_trigger"], 0);
  EXPECT_EQ(c1["last_trigger"], 19);
  EXPECT_EQ(c1["missing_count"], 0);
  EXPECT_EQ(c1["missing"], json::array());
  EXPECT_EQ(c1["index"]["used"], true);
  EXPECT_EQ(c1["index"]["rebuilt"], false);
  EXPECT_EQ(c1["bad_record_count"], 0);
  // Intervals alternate 40.1 and 39.9 ms: mean 40 (19 intervals: 10 of 40.1, 9 of 39.9).
  const json& h1 = c1["host_interval_ms"];
  EXPECT_EQ(h1["intervals"], 19);
  const double mean1 = (10 * 40.1 + 9 * 39.9) / 19;
  EXPECT_NEAR(h1["mean"].get<double>(), mean1, 1e-9);
  const double var1 = (10 * std::pow(40.1 - mean1, 2) + 9 * std::pow(39.9 - mean1, 2)) / 19;
  EXPECT_NEAR(h1["std"].get<double>(), std::sqrt(var1), 1e-9);
  EXPECT_NEAR(h1["max"].get<double>(), 40.1, 1e-9);
  EXPECT_NEAR(h1["min"].get<double>(), 39.9, 1e-9);
  EXPECT_NEAR(c1["device_interval_ms"]["std"].get<double>(), 0.0, 1e-12);
  EXPECT_NEAR(c1["device_interval_ms"]["mean"].get<double>(), 40.0, 1e-12);

  const json& c2 = camera(take, "cam2");
  EXPECT_EQ(c2["frames"], 18);
  EXPECT_EQ(c2["first_trigger"], 0);
  EXPECT_EQ(c2["last_trigger"], 19);
  EXPECT_EQ(c2["missing_count"], 2);
  EXPECT_EQ(c2["missing"], json::parse("[[5, 5], [9, 9]]"));
  // Only pairs one trigger apart: 0-4 (4), 6-8 (2), 10-19 (9).
  EXPECT_EQ(c2["host_interval_ms"]["intervals"], 15);
  EXPECT_NEAR(c2["host_interval_ms"]["max"].get<double>(), 40.0, 1e-9);
  EXPECT_NEAR(c2["host_interval_ms"]["std"].get<double>(), 0.0, 1e-9);

  // Skew on one host uses CLOCK_MONOTONIC: 0.5 ms on even triggers, 0.4 ms on odd ones, over
  // the 18 triggers both cameras have (10 even, 8 odd).
  const json& skew = take["skew_ms"];
  EXPECT_EQ(skew["clock"], "host_monotonic");
  EXPECT_EQ(skew["triggers"], 18);
  EXPECT_NEAR(skew["mean"].get<double>(), (10 * 0.5 + 8 * 0.4) / 18, 1e-9);
  EXPECT_NEAR(skew["max"].get<double>(), 0.5, 1e-9);
  EXPECT_EQ(skew["worst_trigger"], 0);

  const json& bg = doc["logs"]["background"];
  EXPECT_EQ(camera(bg, "cam1")["frames"], 3);
  EXPECT_EQ(camera(bg, "cam1")["first_trigger"], 100);
  EXPECT_EQ(camera(bg, "cam2")["present"], false);
  EXPECT_FALSE(doc["logs"].contains("calibration"));

  // The human table names the gaps on stderr, and nothing goes to stdout.
  const CommandRun table = fvv("inspect " + folder.string(), dir.path());
  ASSERT_EQ(table.exit_code, 0) << table.err;
  EXPECT_TRUE(table.out.empty());
  EXPECT_NE(table.err.find("2: 5 9"), std::string::npos) << table.err;
  EXPECT_NE(table.err.find("skew across cameras (host CLOCK_MONOTONIC)"), std::string::npos)
      << table.err;
}

// Catches inspect hiding a crashed writer: camera 2's log cut in its last record (no index)
// must show as rebuilt with a torn tail and one frame fewer, and a flipped payload byte in
// camera 1 as one bad record at the right offset.
TEST(FvvInspect, ReportsARebuiltIndexTornTailAndBadRecords) {
  TempDir dir;
  const fs::path folder = dir.path() / "take-7";
  Image bayer;
  write_session(folder, &bayer);
  std::uint64_t last_offset = 0;
  std::uint64_t bad_offset = 0;
  {
    auto cam2 = FrameLogReader::open(folder / "cam2.frames");
    ASSERT_TRUE(cam2.ok());
    last_offset = (*cam2)->info(17).offset;
    auto cam1 = FrameLogReader::open(folder / "cam1.frames");
    ASSERT_TRUE(cam1.ok());
    bad_offset = (*cam1)->info(3).offset;
  }
  fs::resize_file(folder / "cam2.frames", last_offset + 50);
  {
    std::fstream f(folder / "cam1.frames", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(bad_offset + kFrameRecordHeaderBytes + 10));
    f.put('\x55');
  }
  const CommandRun r = fvv("inspect " + folder.string() + " --json", dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json doc = json::parse(r.out);
  const json& c2 = camera(doc["logs"]["take"], "cam2");
  EXPECT_EQ(c2["frames"], 17);
  EXPECT_EQ(c2["index"]["rebuilt"], true);
  EXPECT_EQ(c2["tail_garbage_bytes"], 50);
  EXPECT_EQ(c2["missing"], json::parse("[[5, 5], [9, 9], [19, 19]]"));
  const json& c1 = camera(doc["logs"]["take"], "cam1");
  EXPECT_EQ(c1["frames"], 19);
  EXPECT_EQ(c1["bad_record_count"], 1);
  EXPECT_EQ(c1["bad_records"][0]["offset"], bad_offset);
  EXPECT_EQ(c1["bad_records"][0]["frame"], 3);
  EXPECT_EQ(c1["missing"], json::parse("[[3, 3]]"));

  // A missing take log: reported, and the exit code says so.
  fs::remove(folder / "cam2.frames");
  const CommandRun missing = fvv("inspect " + folder.string() + " --json", dir.path());
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_EQ(camera(json::parse(missing.out)["logs"]["take"], "cam2")["present"], false);
  EXPECT_NE(missing.err.find("missing or unreadable"), std::string::npos);
}

// Catches export writing the wrong pixels, names or selection: cam1's PNGs must equal fvv's
// demosaicing of the recorded mosaic (and be close to the true scene), cam2's PGMs the recorded
// bytes, named by frame number (frame 5 of cam2 is trigger 6: pulse 5 was missed).
TEST(FvvExport, WritesDemosaicedPngAndRawNetpbmNamedByFrameNumber) {
  TempDir dir;
  const fs::path folder = dir.path() / "take-7";
  Image bayer;
  write_session(folder, &bayer);
  const fs::path png_dir = dir.path() / "png" / "cam1";
  const CommandRun r =
      fvv("export " + folder.string() + " --camera cam1 --format png --out " + png_dir.string(),
          dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("wrote 20 frames"), std::string::npos) << r.err;
  const Image expected = demosaic(bayer).value();
  const Image truth = scene();
  for (int f = 0; f < 20; ++f) {
    const fs::path file = png_dir / fmt::format("{:06d}.png", f);
    const cv::Mat bgr = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(bgr.empty()) << file;
    ASSERT_EQ(bgr.type(), CV_8UC3);
    ASSERT_EQ(bgr.cols, kWidth);
    const Image got = image_from_mat(bgr, PixelFormat::kRgb8, ChannelOrder::kBgr).value();
    ASSERT_EQ(got.data, expected.data) << file;
    if (f == 0) {
      // Away from the border, bilinear demosaicing of a ramp is within a few levels of the truth.
      for (int y = 2; y < kHeight - 2; ++y) {
        for (int x = 2; x < kWidth - 2; ++x) {
          for (int c = 0; c < 3; ++c) {
            EXPECT_NEAR(got.row(y)[3 * x + c], truth.row(y)[3 * x + c], 4)
                << "x " << x << " y " << y << " channel " << c;
          }
        }
      }
    }
  }
  EXPECT_FALSE(fs::exists(png_dir / "000020.png"));

  const fs::path pgm_dir = dir.path() / "pgm";
  const CommandRun p = fvv("export " + folder.string() +
                               " --camera cam2 --format ppm --first 4 --count 3 "
                               "--out " +
                               pgm_dir.string(),
                           dir.path());
  ASSERT_EQ(p.exit_code, 0) << p.err;
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(pgm_dir)) {
    (void)e;
    ++files;
  }
  EXPECT_EQ(files, 3u);
  const std::uint64_t trigger_of_frame[] = {4, 6, 7};  // frames 4, 5, 6 of cam2
  for (int k = 0; k < 3; ++k) {
    const std::string bytes = slurp(pgm_dir / fmt::format("{:06d}.pgm", 4 + k));
    const std::string header = fmt::format("P5\n{} {}\n255\n", kWidth, kHeight);
    ASSERT_EQ(bytes.substr(0, header.size()), header);
    const auto want = mono_frame(trigger_of_frame[k]);
    EXPECT_EQ(bytes.substr(header.size()), std::string(want.begin(), want.end())) << 4 + k;
  }
  // Catches: another camera's frames written over these (same names) without a word, as a
  // script exporting every camera into one folder did; --overwrite says it is meant.
  const CommandRun mixed = fvv("export " + folder.string() + " --camera cam1 --format ppm --count 2 --out " +
                                   pgm_dir.string(),
                               dir.path());
  EXPECT_EQ(mixed.exit_code, 2) << mixed.err;
  EXPECT_NE(mixed.err.find("holds pictures already (00000"), std::string::npos) << mixed.err;
  EXPECT_NE(mixed.err.find("--overwrite"), std::string::npos) << mixed.err;
  const auto kept = mono_frame(trigger_of_frame[0]);  // cam2's frame 4, not cam1's
  EXPECT_EQ(slurp(pgm_dir / "000004.pgm").substr(fmt::format("P5\n{} {}\n255\n", kWidth, kHeight).size()),
            std::string(kept.begin(), kept.end()));
  const CommandRun again = fvv("export " + folder.string() +
                                   " --camera cam2 --format ppm --first 4 --count 1 --overwrite --out " +
                                   pgm_dir.string(),
                               dir.path());
  EXPECT_EQ(again.exit_code, 0) << again.err;

  // ppm of the Bayer camera: the raw mosaic, not demosaiced.
  const CommandRun raw = fvv("export " + folder.string() +
                                 " --camera cam1 --format ppm --count 1 --log "
                                 "background --out " +
                                 (dir.path() / "raw").string(),
                             dir.path());
  ASSERT_EQ(raw.exit_code, 0) << raw.err;
  const std::string mosaic = slurp(dir.path() / "raw" / "000000.pgm");
  const std::string header = fmt::format("P5\n{} {}\n255\n", kWidth, kHeight);
  EXPECT_EQ(mosaic.substr(header.size()), std::string(bayer.data.begin(), bayer.data.end()));
}

// Catches export errors that do not help: an unknown camera (must list the ids), a missing
// session, an output path that cannot be a folder, a --first past the end.
TEST(FvvExport, ExplainsBadArguments) {
  TempDir dir;
  const fs::path folder = dir.path() / "take-7";
  Image bayer;
  write_session(folder, &bayer);
  const CommandRun unknown =
      fvv("export " + folder.string() + " --camera cam3 --format png --out " +
              (dir.path() / "x").string(),
          dir.path());
  EXPECT_EQ(unknown.exit_code, 2);
  EXPECT_NE(unknown.err.find("--camera cam3: no such camera"), std::string::npos) << unknown.err;
  EXPECT_NE(unknown.err.find("(cameras: cam1, cam2)"), std::string::npos) << unknown.err;
  EXPECT_FALSE(fs::exists(dir.path() / "x"));

  const CommandRun no_session =
      fvv("export " + (dir.path() / "nope").string() + " --camera cam1 --format png --out " +
              (dir.path() / "x").string(),
          dir.path());
  EXPECT_EQ(no_session.exit_code, 1);
  EXPECT_NE(no_session.err.find("no such session folder"), std::string::npos) << no_session.err;

  std::ofstream(dir.path() / "file").put('x');
  const CommandRun not_dir =
      fvv("export " + folder.string() + " --camera cam1 --format png --out " +
              (dir.path() / "file" / "sub").string(),
          dir.path());
  EXPECT_NE(not_dir.exit_code, 0);
  EXPECT_NE(not_dir.err.find("cannot create the folder"), std::string::npos) << not_dir.err;

  const CommandRun past = fvv("export " + folder.string() +
                                  " --camera cam2 --format ppm --first 50 "
                                  "--out " +
                                  (dir.path() / "y").string(),
                              dir.path());
  EXPECT_EQ(past.exit_code, 1);
  EXPECT_NE(past.err.find("no frames from --first 50 on (frame numbers 0..17)"), std::string::npos)
      << past.err;

  const CommandRun format = fvv("export " + folder.string() + " --camera cam1 --format avi --out " +
                                    (dir.path() / "z").string(),
                                dir.path());
  EXPECT_EQ(format.exit_code, 2);
  EXPECT_NE(format.err.find("--format"), std::string::npos) << format.err;
  const CommandRun no_inspect = fvv("inspect " + (dir.path() / "nope").string(), dir.path());
  EXPECT_EQ(no_inspect.exit_code, 1);
  EXPECT_NE(no_inspect.err.find("no such session folder"), std::string::npos);
}

}  // namespace
}  // namespace fvv
