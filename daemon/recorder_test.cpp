// The recorder and the sim camera together: what fvv-captured records is what the cameras saw.
#include "daemon/recorder.h"

#include <gtest/gtest.h>

#include <signal.h>
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <optional>
#include <thread>

#include "core/test_temp_dir.h"
#include "core/test_wait.h"
#include "daemon/camera.h"
#include "trigger/trigger.h"

namespace fvv::daemon {
namespace {

// A session of mono8 cameras, camera i of size sizes[i] (all the size of sizes[0] if shorter).
Result<Session> make_session(const std::filesystem::path& folder, const std::vector<std::string>& ids,
                             std::vector<std::pair<int, int>> sizes) {
  SessionInfo info;
  info.id = folder.filename().string();
  info.rig = "test";
  SessionHost host{"host0", ids};
  info.hosts.push_back(host);
  sizes.resize(ids.size(), sizes.front());
  for (std::size_t i = 0; i < ids.size(); ++i) {
    info.cameras.push_back({ids[i], "SIM-" + ids[i], "sim", sizes[i].first, sizes[i].second,
                            PixelFormat::kMono8, 200.0});
    info.counts.cameras[ids[i]] = {0, 0};
  }
  info.trigger = {"sim", "", 200.0};
  return Session::create(folder, info);
}

using fvv::testing::wait_until;

// `n` frames of camera 0 (pulses 0..n-1, every pixel 7), `gap` apart: a slow camera.
void submit_slowly(Recorder& rec, std::uint64_t n, std::chrono::milliseconds gap, int w, int h) {
  const std::vector<std::uint8_t> px(static_cast<std::size_t>(w) * h, 7);
  for (std::uint64_t i = 0; i < n; ++i) {
    FrameRecordMeta m;
    m.trigger_index = i;
    rec.submit(0, m, px);
    std::this_thread::sleep_for(gap);
  }
}

// Catches: frames written under the wrong camera or pulse index, lost or duplicated frames when
// three camera threads submit at once to two writer threads (cam0 and cam2 share one), pixels
// corrupted on the way through the buffer pool (each frame's burnt-in pulse index must read
// back), and logs that are not closed properly.
TEST(Recorder, RecordsEveryPulseOfThreeSimCamerasOnTwoWriters) {
  testing::TempDir dir("fvv_recorder");
  auto session = make_session(dir.path() / "take1", {"cam0", "cam1", "cam2"}, {{320, 240}});
  ASSERT_TRUE(session.ok()) << session.error().message;
  trigger::TriggerOptions to;
  to.rate_hz = 200;
  auto trig = trigger::create_trigger("sim", to);
  ASSERT_TRUE(trig.ok());
  std::vector<std::unique_ptr<Camera>> cams;
  std::vector<FrameLogHeader> headers;
  for (const char* id : {"cam0", "cam1", "cam2"}) {
    DaemonConfig::Camera c;
    c.id = id;
    c.width = 320;
    c.height = 240;
    c.fps = 200;
    auto cam = create_camera(c, trig->get());
    ASSERT_TRUE(cam.ok()) << cam.error().message;
    cams.push_back(std::move(*cam));
    headers.push_back({id, FrameFormat::kMono8, 320, 240});
  }
  RecorderOptions ro;
  ro.pool_bytes = 64u << 20;  // the whole take's frames (873 buffers), should a sync stall a writer
  ro.writer_threads = 2;
  auto rec = Recorder::create(*session, headers, ro);
  ASSERT_TRUE(rec.ok()) << rec.error().message;
  for (int i = 0; i < 3; ++i) {
    Recorder* r = rec->get();
    ASSERT_TRUE(cams[i]->start([r, i](const FrameRecordMeta& m, std::span<const std::uint8_t> px) {
      r->submit(i, m, px);
    }).ok());
  }
  ASSERT_TRUE((*trig)->start().ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(1200));
  (*trig)->stop();
  // As the take's end does (CaptureHost::end_take_locked): the last pulse's frames are still on
  // their way when the trigger stops (under a sanitizer, on a loaded machine, for milliseconds);
  // stopping the cameras at once would drop them before the recorder saw them.
  const std::uint64_t last_pulse = (*trig)->stats().last_index;
  wait_until([&] {
    for (const auto& c : (*rec)->stats().cameras) {
      if (!c.last_submitted || *c.last_submitted < last_pulse) return false;
    }
    return true;
  });
  for (auto& c : cams) c->stop();
  ASSERT_TRUE((*rec)->finish().ok());
  const RecorderStats stats = (*rec)->stats();
  const std::uint64_t pulses = (*trig)->stats().pulses;
  ASSERT_GE(pulses, 150u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(stats.cameras[i].dropped, 0u);
    EXPECT_EQ(stats.cameras[i].frames, pulses) << headers[i].camera_id;
    auto log = FrameLogReader::open(*session->log_path(headers[i].camera_id, LogKind::kTake));
    ASSERT_TRUE(log.ok()) << log.error().message;
    EXPECT_FALSE((*log)->report().index_rebuilt);
    ASSERT_EQ((*log)->frame_count(), pulses);
    for (std::size_t f = 0; f < (*log)->frame_count(); ++f) {
      auto bytes = (*log)->read_bytes(f);
      ASSERT_TRUE(bytes.ok());
      EXPECT_EQ((*log)->meta(f).trigger_index, f);
      EXPECT_EQ(read_burnt_in_index(*bytes, 320, 1), static_cast<std::int64_t>(f));
    }
  }
}

// Catches: frames of a slow camera held in the log's write buffer (4 MiB: minutes of a small
// camera's take) that a daemon killed mid-take would lose although the API counted them: 10
// small frames, and with the take still open every one reaches the file (read as `fvv recover`
// would, the index rebuilt from the records) within 5 s (flush_after 100 ms: about 0.2 s).
TEST(Recorder, FramesReachTheFileWithinFlushAfter) {
  testing::TempDir dir("fvv_recorder");
  auto session = make_session(dir.path() / "take1", {"cam0"}, {{64, 48}});
  ASSERT_TRUE(session.ok()) << session.error().message;
  RecorderOptions ro;
  ro.pool_bytes = 1u << 20;
  ro.flush_after = std::chrono::milliseconds(100);
  ro.sync_after = std::chrono::milliseconds(0);  // a sync flushes too: only flush_after may here
  auto rec = Recorder::create(*session, {{"cam0", FrameFormat::kMono8, 64, 48}}, ro);
  ASSERT_TRUE(rec.ok()) << rec.error().message;
  submit_slowly(**rec, 10, std::chrono::milliseconds(10), 64, 48);
  std::size_t in_file = 0;
  bool rebuilt = false;
  wait_until([&] {
    auto log = FrameLogReader::open(*session->log_path("cam0", LogKind::kTake));
    if (!log.ok()) return false;
    in_file = (*log)->frame_count();
    rebuilt = (*log)->report().index_rebuilt;
    return in_file == 10;
  });
  EXPECT_TRUE(rebuilt) << "the take is still open: no index yet";
  EXPECT_EQ(in_file, 10u);
  ASSERT_TRUE((*rec)->finish().ok());
}

// Catches: a recorder that leaves a take's frames to the kernel's writeback (about 30 s of
// them in the page cache, and the log's new size in the journal, for a power cut to lose):
// with sync_after 100 ms, frames coming for 1.2 s get the log fdatasync'ed every 0.1-0.2 s,
// the last one synced soon after (within 5 s here), then no sync while no frame comes; with 0,
// never during the take.
TEST(Recorder, LogsAreSyncedWithinSyncAfter) {
  for (const int sync_ms : {100, 0}) {
    SCOPED_TRACE("sync_after " + std::to_string(sync_ms) + " ms");
    testing::TempDir dir("fvv_recorder");
    auto session = make_session(dir.path() / "take1", {"cam0"}, {{64, 48}});
    ASSERT_TRUE(session.ok()) << session.error().message;
    RecorderOptions ro;
    ro.pool_bytes = 1u << 20;
    ro.flush_after = std::chrono::milliseconds(50);
    ro.sync_after = std::chrono::milliseconds(sync_ms);
    auto rec = Recorder::create(*session, {{"cam0", FrameFormat::kMono8, 64, 48}}, ro);
    ASSERT_TRUE(rec.ok()) << rec.error().message;
    const auto t0 = std::chrono::steady_clock::now();
    submit_slowly(**rec, 40, std::chrono::milliseconds(30), 64, 48);
    const std::uint64_t during = (*rec)->stats().cameras[0].syncs;
    // On a busy machine the sleeps stretch: at most one sync per sync_after of it, and one more.
    const double elapsed_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (sync_ms == 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(400));
    } else {
      EXPECT_TRUE(wait_until([&] { return (*rec)->stats().cameras[0].synced_frames == 40; }))
          << "the last frames were never synced";
    }
    const RecorderCameraStats after = (*rec)->stats().cameras[0];
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const RecorderCameraStats later = (*rec)->stats().cameras[0];
    ASSERT_TRUE((*rec)->finish().ok());
    EXPECT_EQ(after.last_submitted, 39u);  // what the take's end waits for
    if (sync_ms == 0) {
      EXPECT_EQ(later.syncs, 0u);
      EXPECT_EQ(later.synced_frames, 0u);
    } else {
      EXPECT_GE(during, 2u);  // 1.2 s of frames: a sync at most 0.1 s + a poll after the oldest
      EXPECT_LE(static_cast<double>(during), elapsed_ms / sync_ms + 1) << "not one per frame";
      EXPECT_LE(after.syncs, during + 2);  // the last frames'
      EXPECT_EQ(later.syncs, after.syncs) << "synced while no frame came";
      EXPECT_EQ(later.synced_frames, 40u);
    }
  }
}

// Catches: a write error on one writer thread (cam0's log reaches the largest file allowed:
// RLIMIT_FSIZE at 3 MiB, as a FAT disk's 4 GiB would) that crashes or hangs the recorder, goes
// unreported, loses what the other writer had appended before the take stopped (cam1's must
// all be in its log, closed with its index), or miscounts: the error names cam0's log and the
// largest file, every frame is counted appended or dropped, cam0's log holds the 10 frames
// below the limit, intact and in order.
TEST(Recorder, AWriteErrorOnOneWriterStopsTheTakeAndKeepsWhatWasWritten) {
  testing::TempDir dir("fvv_recorder");
  auto session = make_session(dir.path() / "limit", {"cam0", "cam1"}, {{640, 480}, {64, 48}});
  ASSERT_TRUE(session.ok()) << session.error().message;
  RecorderOptions ro;
  ro.pool_bytes = 16u << 20;
  ro.writer_threads = 2;
  ro.write_buffer_bytes = 1u << 20;
  ro.flush_after = std::chrono::milliseconds(20);
  auto rec = Recorder::create(*session, {{"cam0", FrameFormat::kMono8, 640, 480},
                                         {"cam1", FrameFormat::kMono8, 64, 48}}, ro);
  ASSERT_TRUE(rec.ok()) << rec.error().message;
  // The limit and SIGXFSZ ignored (a write past the limit then fails with EFBIG) for this test
  // only, whatever way it ends (gtest may run the other tests in this process).
  struct FileSizeLimit {
    rlimit before{};
    void (*old_handler)(int) = SIG_DFL;
    bool set = false;
    explicit FileSizeLimit(rlim_t bytes) {
      if (getrlimit(RLIMIT_FSIZE, &before) != 0) return;
      rlimit limited = before;
      limited.rlim_cur = bytes;
      old_handler = signal(SIGXFSZ, SIG_IGN);
      set = setrlimit(RLIMIT_FSIZE, &limited) == 0;
    }
    ~FileSizeLimit() {
      setrlimit(RLIMIT_FSIZE, &before);
      signal(SIGXFSZ, old_handler);
    }
  };
  std::optional<FileSizeLimit> limit(std::in_place, 3u << 20);
  ASSERT_TRUE(limit->set);
  std::vector<std::uint8_t> big(640 * 480), small(64 * 48);
  constexpr std::uint64_t kFrames = 60;  // cam0: 18 MiB, far past the limit; cam1: 180 KiB
  for (std::uint64_t i = 0; i < kFrames; ++i) {
    FrameRecordMeta m;
    m.trigger_index = i;
    std::fill(big.begin(), big.end(), static_cast<std::uint8_t>(i));
    std::fill(small.begin(), small.end(), static_cast<std::uint8_t>(i));
    (*rec)->submit(0, m, big);
    (*rec)->submit(1, m, small);
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const bool stopped = wait_until([&] { return !(*rec)->status().ok(); });
  const Status finished = (*rec)->finish();
  limit.reset();
  ASSERT_TRUE(stopped) << "no write error reported";
  ASSERT_FALSE(finished.ok());
  EXPECT_NE(finished.error().message.find("cam0"), std::string::npos) << finished.error().message;
  EXPECT_NE(finished.error().message.find("largest file"), std::string::npos) << finished.error().message;
  const RecorderStats stats = (*rec)->stats();
  for (int c = 0; c < 2; ++c) {
    EXPECT_EQ(stats.cameras[c].frames + stats.cameras[c].dropped, kFrames) << "camera " << c;
  }
  EXPECT_GT(stats.cameras[0].dropped, 0u);
  std::printf("cam0 %llu frames appended, %llu dropped; cam1 %llu, %llu\n",
              static_cast<unsigned long long>(stats.cameras[0].frames),
              static_cast<unsigned long long>(stats.cameras[0].dropped),
              static_cast<unsigned long long>(stats.cameras[1].frames),
              static_cast<unsigned long long>(stats.cameras[1].dropped));
  const char* ids[] = {"cam0", "cam1"};
  for (int c = 0; c < 2; ++c) {
    SCOPED_TRACE(ids[c]);
    auto log = FrameLogReader::open(*session->log_path(ids[c], LogKind::kTake));
    ASSERT_TRUE(log.ok()) << log.error().message;
    if (c == 1) {
      EXPECT_FALSE((*log)->report().index_rebuilt) << "cam1's log was closed properly";
      EXPECT_EQ((*log)->frame_count(), stats.cameras[1].frames);
    } else {
      // A write is cut exactly at the limit: the 10 frames wholly below 3 MiB are kept (a
      // writer that threw away its partly written buffer on the error would keep fewer).
      EXPECT_EQ((*log)->frame_count(), 10u);
      EXPECT_LE((*log)->frame_count(), stats.cameras[0].frames);
    }
    const auto& appended = stats.cameras[c].trigger_indices;  // in order, as appended
    for (std::size_t f = 0; f < (*log)->frame_count() && f < appended.size(); ++f) {
      auto bytes = (*log)->read_bytes(f);
      ASSERT_TRUE(bytes.ok()) << bytes.error().message;
      const std::uint64_t k = appended[f];
      EXPECT_EQ((*log)->meta(f).trigger_index, k);
      EXPECT_EQ((*bytes)[0], static_cast<std::uint8_t>(k));
      EXPECT_EQ(bytes->back(), static_cast<std::uint8_t>(k));
    }
  }
}

// Catches: a recorder that blocks the camera thread when the disk is slow (submit must return
// at once), or that loses frames without counting them: with a pool of only 4 buffers and a
// burst of 2,000 frames from one thread, frames written + frames dropped = frames submitted,
// drops are counted, and every written frame is intact and in order.
TEST(Recorder, APoolThatRunsOutCountsEveryDrop) {
  testing::TempDir dir("fvv_recorder");
  auto session = make_session(dir.path() / "burst", {"cam0"}, {{640, 480}});
  ASSERT_TRUE(session.ok());
  RecorderOptions ro;
  ro.pool_bytes = 4 * 640 * 480;
  auto rec = Recorder::create(*session, {{"cam0", FrameFormat::kMono8, 640, 480}}, ro);
  ASSERT_TRUE(rec.ok()) << rec.error().message;
  std::vector<std::uint8_t> frame(640 * 480);
  const auto t0 = std::chrono::steady_clock::now();
  for (std::uint64_t k = 0; k < 2000; ++k) {
    frame[0] = static_cast<std::uint8_t>(k);
    FrameRecordMeta m;
    m.trigger_index = k;
    (*rec)->submit(0, m, frame);
  }
  const double submit_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE((*rec)->finish().ok());
  const auto s = (*rec)->stats().cameras[0];
  EXPECT_EQ(s.frames + s.dropped, 2000u);
  EXPECT_GT(s.dropped, 0u);
  EXPECT_LT(submit_s, 5.0);  // not a timing assertion: a blocked submit would take far longer
  auto log = FrameLogReader::open(*session->log_path("cam0", LogKind::kTake));
  ASSERT_TRUE(log.ok());
  ASSERT_EQ((*log)->frame_count(), s.frames);
  std::uint64_t last = 0;
  for (std::size_t f = 0; f < (*log)->frame_count(); ++f) {
    const std::uint64_t k = (*log)->meta(f).trigger_index;
    if (f > 0) {
      EXPECT_GT(k, last);
    }
    last = k;
    auto bytes = (*log)->read_bytes(f);
    ASSERT_TRUE(bytes.ok());
    EXPECT_EQ((*bytes)[0], static_cast<std::uint8_t>(k));
  }
  // Too small a pool is refused up front.
  ro.pool_bytes = 640 * 480;
  auto tiny = Recorder::create(*session, {{"cam1", FrameFormat::kMono8, 640, 480}}, ro);
  ASSERT_FALSE(tiny.ok());
  EXPECT_NE(tiny.error().message.find("buffer_pool_mb"), std::string::npos);
}

}  // namespace
}  // namespace fvv::daemon
