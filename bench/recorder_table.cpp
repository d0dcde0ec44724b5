// Recorder throughput against the disk, printed as a table (docs/benchmarks.md):
//   1. `dd if=/dev/zero of=FILE bs=4M oflag=direct` on the same file system, the baseline;
//   2. the recorder (daemon/recorder.h) with O_DIRECT fed as fast as possible by 2 camera
//      threads of 1920x1200 Mono8 frames: MB/s, and CPU seconds per 100 MB/s; with its defaults
//      (2 writer threads, an fdatasync of every log each second), without the syncs, and with
//      one writer thread (what it had before 2026-12-24);
//   3. the highest frame rate that 2 and that 4 cameras of 1920x1200 Mono8 sustain for 4 s with
//      zero dropped frames, paced like a trigger.
// Usage: recorder_table [FOLDER] (default: the temporary folder). Writes and deletes up to 8 GB.
#include <sys/resource.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "core/session.h"
#include "daemon/recorder.h"

namespace {

using namespace fvv;
namespace fs = std::filesystem;
constexpr int kW = 1920, kH = 1200;
constexpr double kMB = 1e6;

double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_utime.tv_usec / 1e6 + u.ru_stime.tv_sec + u.ru_stime.tv_usec / 1e6;
}

double dd_mb_s(const fs::path& folder, int mib) {
  const fs::path file = folder / "dd.bin";
  const std::string cmd = "dd if=/dev/zero of='" + file.string() + "' bs=4M count=" +
                          std::to_string(mib / 4) + " oflag=direct conv=fdatasync 2>&1";
  const auto t0 = std::chrono::steady_clock::now();
  FILE* p = popen(cmd.c_str(), "r");
  char buf[512];
  while (p && fgets(buf, sizeof buf, p)) {
  }
  if (p) pclose(p);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  fs::remove(file);
  return mib * 1048576.0 / kMB / s;
}

Result<Session> session(const fs::path& folder, const std::string& id, int cams) {
  fs::remove_all(folder / id);
  SessionInfo info;
  info.id = id;
  info.rig = "bench";
  SessionHost host{"bench", {}};
  for (int c = 0; c < cams; ++c) {
    const std::string cid = "cam" + std::to_string(c);
    host.cameras.push_back(cid);
    info.cameras.push_back({cid, "BENCH-" + cid, "sim", kW, kH, PixelFormat::kMono8, 30.0});
    info.counts.cameras[cid] = {0, 0};
  }
  info.hosts.push_back(host);
  info.trigger = {"sim", "", 30.0};
  return Session::create(folder / id, info);
}

struct Run {
  double mb_s = 0, cpu_per_100 = 0;
  std::uint64_t frames = 0, dropped = 0;
};

// `cams` threads submit frames at `fps` each (0: as fast as the pool takes them) for `seconds`.
Run record(const fs::path& folder, int cams, double fps, double seconds,
           std::chrono::milliseconds sync_after = daemon::RecorderOptions{}.sync_after,
           std::size_t writer_threads = daemon::RecorderOptions{}.writer_threads) {
  Run run;
  auto s = session(folder, "bench", cams);
  if (!s.ok()) {
    std::fprintf(stderr, "%s\n", s.error().message.c_str());
    return run;
  }
  std::vector<FrameLogHeader> headers;
  for (int c = 0; c < cams; ++c) headers.push_back({"cam" + std::to_string(c), FrameFormat::kMono8, kW, kH});
  daemon::RecorderOptions o;
  o.pool_bytes = 512u << 20;
  o.o_direct = true;
  o.sync_after = sync_after;
  o.writer_threads = writer_threads;
  auto rec = daemon::Recorder::create(*s, headers, o);
  if (!rec.ok()) {
    std::fprintf(stderr, "%s\n", rec.error().message.c_str());
    return run;
  }
  const double cpu0 = cpu_seconds();
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::thread> threads;
  for (int c = 0; c < cams; ++c) {
    threads.emplace_back([&, c] {
      std::vector<std::uint8_t> frame(static_cast<std::size_t>(kW) * kH, static_cast<std::uint8_t>(c));
      for (std::uint64_t k = 0;; ++k) {
        const auto due = t0 + std::chrono::duration<double>(fps > 0 ? k / fps : 0.0);
        if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() >= seconds) break;
        if (fps > 0) {
          std::this_thread::sleep_until(due);
        } else {
          while ((*rec)->stats().queued > 100) std::this_thread::sleep_for(std::chrono::microseconds(200));
        }
        FrameRecordMeta m;
        m.trigger_index = k;
        frame[0] = static_cast<std::uint8_t>(k);
        (*rec)->submit(c, m, frame);
      }
    });
  }
  for (auto& t : threads) t.join();
  (void)(*rec)->finish();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = cpu_seconds() - cpu0;
  for (const auto& c : (*rec)->stats().cameras) {
    run.frames += c.frames;
    run.dropped += c.dropped;
  }
  run.mb_s = run.frames * static_cast<double>(kW) * kH / kMB / wall;
  run.cpu_per_100 = run.mb_s > 0 ? cpu / wall / (run.mb_s / 100.0) : 0;
  fs::remove_all(folder / "bench");
  return run;
}

}  // namespace

int main(int argc, char** argv) {
  const fs::path folder = argc > 1 ? fs::path(argv[1]) : fs::temp_directory_path() / "fvv_recorder_table";
  fs::create_directories(folder);
  std::printf("recorder_table: %s, 1920x1200 Mono8 frames (2.30 MB), O_DIRECT, %u CPUs\n\n",
              folder.c_str(), std::thread::hardware_concurrency());
  const double dd = dd_mb_s(folder, 4096);
  const Run fast = record(folder, 2, 0, 6.0);
  const Run unsynced = record(folder, 2, 0, 6.0, std::chrono::milliseconds(0));
  const Run one_writer = record(folder, 2, 0, 6.0, daemon::RecorderOptions{}.sync_after, 1);
  const double dd2 = dd_mb_s(folder, 4096);
  const double dd_mean = (dd + dd2) / 2;
  std::printf("| what | MB/s | vs dd | CPU s per s at 100 MB/s |\n|---|---|---|---|\n");
  std::printf("| dd bs=4M oflag=direct (before, after) | %.0f, %.0f | 1.00 | - |\n", dd, dd2);
  std::printf("| recorder, 2 cameras flat out (2 writer threads, each log synced every second) | %.0f | %.2f | %.3f |\n",
              fast.mb_s, fast.mb_s / dd_mean, fast.cpu_per_100);
  std::printf("| recorder, 2 cameras flat out, no sync during the take | %.0f | %.2f | %.3f |\n",
              unsynced.mb_s, unsynced.mb_s / dd_mean, unsynced.cpu_per_100);
  std::printf("| recorder, 2 cameras flat out, one writer thread | %.0f | %.2f | %.3f |\n\n",
              one_writer.mb_s, one_writer.mb_s / dd_mean, one_writer.cpu_per_100);
  std::printf("| cameras | highest fps with 0 drops over 4 s | MB/s |\n|---|---|---|\n");
  for (int cams : {2, 4}) {
    double best = 0, best_mb = 0;
    for (double fps : {15.0, 30.0, 60.0, 90.0, 120.0, 150.0, 200.0, 250.0, 300.0, 400.0, 500.0}) {
      const Run r = record(folder, cams, fps, 4.0);
      if (r.dropped > 0 || r.frames == 0) break;
      best = fps;
      best_mb = r.mb_s;
    }
    std::printf("| %d | %.0f | %.0f |\n", cams, best, best_mb);
  }
  fs::remove_all(folder);
  return 0;
}
