// fvv-captured: the capture daemon of one recording PC (docs/captured.md).
//
//   fvv-captured --config FILE --check            validate the config and exit
//   fvv-captured --config FILE --record SECONDS   record one take now, then exit
//
// A take: the cameras start streaming into the recorder, then the trigger starts, so every
// camera's first frame is a pulse of this take; at the end the trigger stops first, then the
// cameras, then the recorder writes what is queued and closes the logs. session.json says
// "complete", or "aborted" when the take ended on an error (a full disk), with the counts.
// SIGINT/SIGTERM end a take early and cleanly.
#include <fcntl.h>
#include <signal.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "core/daemon_config.h"
#include "core/identifier.h"
#include "core/log.h"
#include "core/session.h"
#include "daemon/camera.h"
#include "daemon/recorder.h"
#include "trigger/trigger.h"

namespace fvv::daemon {
namespace {

std::atomic<int> g_signal{0};
void on_signal(int sig) { g_signal = sig; }

int fail(const Error& e) {
  std::fprintf(stderr, "fvv-captured: error: %s\n", e.message.c_str());
  return 1;
}

std::string default_session_id() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, "take-%Y%m%d-%H%M%S", &tm);
  return buf;
}

// Pulse indices from `first` to `last` that `recorded` lacks (sorted input).
std::vector<std::uint64_t> missing_indices(const std::vector<std::uint64_t>& recorded,
                                           std::uint64_t first, std::uint64_t last) {
  std::vector<std::uint64_t> missing;
  std::set<std::uint64_t> have(recorded.begin(), recorded.end());
  for (std::uint64_t k = first; k <= last; ++k) {
    if (!have.count(k)) missing.push_back(k);
  }
  return missing;
}

// Free bytes on the file system of `path` (0 when it cannot be asked).
std::uint64_t free_bytes(const std::filesystem::path& path) {
  struct statvfs s{};
  if (statvfs(path.c_str(), &s) != 0) return 0;
  return static_cast<std::uint64_t>(s.f_bavail) * s.f_frsize;
}

// A file of `bytes` allocated at the start of a take and deleted at its end, so that closing
// the logs and rewriting session.json find room even when something else filled the disk.
constexpr char kReserveName[] = ".fvv-reserve";
Status make_reserve(const std::filesystem::path& path, std::size_t bytes) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) return make_error(ErrorCode::kIo, "{}: cannot create: {}", path.string(), std::strerror(errno));
  const int err = posix_fallocate(fd, 0, static_cast<off_t>(bytes));
  ::close(fd);
  if (err != 0) {
    return make_error(err == ENOSPC ? ErrorCode::kNoSpace : ErrorCode::kIo,
                      "{}: cannot reserve {} MiB: {}", path.string(), bytes >> 20, std::strerror(err));
  }
  return {};
}

std::string list_indices(const std::vector<std::uint64_t>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size() && i < 10; ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  if (v.size() > 10) s += fmt::format(", ... ({} in all)", v.size());
  return s;
}

int record(const DaemonConfig& config, double seconds, std::string session_id, bool json,
           const std::vector<std::uint64_t>& sim_missing) {
  if (session_id.empty()) session_id = default_session_id();
  if (auto st = check_identifier("--session", session_id); !st.ok()) return fail(st.error());
  trigger::TriggerOptions to;
  to.role = config.trigger.role;
  to.rate_hz = config.trigger.rate_hz;
  to.chip = config.trigger.chip;
  to.line = config.trigger.line;
  to.device = config.trigger.device;
  to.missing = sim_missing;
  auto trig = trigger::create_trigger(to_string(config.trigger.backend), to);
  if (!trig.ok()) return fail(trig.error().with_context("[trigger]"));
  std::vector<std::unique_ptr<Camera>> cameras;
  for (const auto& c : config.cameras) {
    auto cam = create_camera(c, trig->get());
    if (!cam.ok()) return fail(cam.error());
    cameras.push_back(std::move(*cam));
  }

  SessionInfo info;
  info.id = session_id;
  info.rig = config.name;
  SessionHost host;
  host.name = config.name;
  std::vector<FrameLogHeader> headers;
  for (const auto& cam : cameras) {
    const auto& c = cam->config();
    host.cameras.push_back(c.id);
    SessionCamera sc;
    sc.id = c.id;
    sc.serial = cam->serial();
    sc.backend = std::string(to_string(c.backend));
    sc.width = c.width;
    sc.height = c.height;
    sc.pixel_format = c.pixel_format;
    sc.fps = c.fps;
    info.cameras.push_back(sc);
    info.counts.cameras[c.id] = {0, 0};
    FrameLogHeader h;
    h.camera_id = c.id;
    h.format = to_frame_format(c.pixel_format);
    h.width = c.width;
    h.height = c.height;
    headers.push_back(h);
  }
  info.hosts.push_back(host);
  info.trigger = {std::string(to_string(config.trigger.backend)), (*trig)->device(),
                  config.trigger.rate_hz};
  std::error_code ec;
  std::filesystem::create_directories(config.recording_root, ec);
  auto session = Session::create(config.recording_root / session_id, info);
  if (!session.ok()) return fail(session.error());
  RecorderOptions ro;
  ro.pool_bytes = static_cast<std::size_t>(config.recording.buffer_pool_mb) << 20;
  ro.o_direct = config.recording.o_direct;
  // Stop before the disk is full: room for every log's write buffer twice, and some.
  const std::uint64_t min_free = 2 * headers.size() * ro.write_buffer_bytes + (8u << 20);
  const std::filesystem::path reserve = session->folder() / kReserveName;
  if (auto st = make_reserve(reserve, 1u << 20); !st.ok()) return fail(st.error());
  if (free_bytes(session->folder()) < min_free) {
    std::filesystem::remove(reserve, ec);
    return fail(make_error(ErrorCode::kNoSpace, "{}: only {} MiB free, a take needs at least {} MiB",
                           config.recording_root.string(), free_bytes(session->folder()) >> 20,
                           min_free >> 20));
  }
  auto recorder = Recorder::create(*session, headers, ro);
  if (!recorder.ok()) return fail(recorder.error());

  for (std::size_t i = 0; i < cameras.size(); ++i) {
    Recorder* rec = recorder->get();
    const int index = static_cast<int>(i);
    auto st = cameras[i]->start([rec, index](const FrameRecordMeta& m, std::span<const std::uint8_t> px) {
      rec->submit(index, m, px);
    });
    if (!st.ok()) return fail(st.error());
  }
  if (auto st = (*trig)->start(); !st.ok()) return fail(st.error());
  std::fprintf(stderr, "fvv-captured: recording %s for %.0f s: %zu cameras, %s trigger at %.1f Hz\n",
               session->folder().c_str(), seconds, cameras.size(),
               std::string(to_string(config.trigger.backend)).c_str(), config.trigger.rate_hz);
  const bool tty = isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  Status failure;
  for (;;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (auto st = (*recorder)->status(); !st.ok()) {
      failure = st;
      break;
    }
    if (const std::uint64_t left = free_bytes(session->folder()); left < min_free) {
      failure = make_error(ErrorCode::kNoSpace,
                           "the disk is full: {} MiB free on {} (the take needs {} MiB in hand)",
                           left >> 20, config.recording_root.string(), min_free >> 20);
      break;
    }
    if (g_signal != 0 || t >= seconds) break;
    if (tty) {
      const RecorderStats rs = (*recorder)->stats();
      std::string line;
      for (const auto& c : rs.cameras) line += fmt::format("  {} {} frames {} dropped", c.id, c.frames, c.dropped);
      std::fprintf(stderr, "\r  %5.1f/%.0f s%s  queue %zu   ", t, seconds, line.c_str(), rs.queued);
      std::fflush(stderr);
    }
  }
  (*trig)->stop();
  // The frames of the last pulses are still on their way (exposure, readout, transfer): wait
  // until every camera has delivered the last pulse, or for at most a second.
  if (failure.ok()) {
    const std::uint64_t last_pulse = (*trig)->stats().last_index;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(1);
    while (std::chrono::steady_clock::now() < deadline) {
      const RecorderStats rs = (*recorder)->stats();
      bool all = true;
      for (const auto& c : rs.cameras) {
        all &= !c.trigger_indices.empty() && c.trigger_indices.back() >= last_pulse;
      }
      if (all) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  for (auto& cam : cameras) cam->stop();
  std::filesystem::remove(reserve, ec);
  Status closed = (*recorder)->finish();
  if (failure.ok() && !closed.ok()) failure = closed;
  if (tty) std::fprintf(stderr, "\n");

  const trigger::TriggerStats ts = (*trig)->stats();
  const RecorderStats rs = (*recorder)->stats();
  SessionInfo final_info = session->info();
  final_info.state = failure.ok() ? SessionState::kComplete : SessionState::kAborted;
  std::uint64_t first = UINT64_MAX, last = 0;
  for (const auto& c : rs.cameras) {
    if (!c.trigger_indices.empty()) {
      first = std::min(first, c.trigger_indices.front());
      last = std::max(last, c.trigger_indices.back());
    }
  }
  if (ts.pulses > 0) last = std::max(last, ts.last_index);
  final_info.counts.triggers = first == UINT64_MAX ? 0 : last - first + 1;
  nlohmann::ordered_json report;
  report["session"] = session->folder().string();
  report["state"] = std::string(to_string(final_info.state));
  report["triggers"] = final_info.counts.triggers;
  report["trigger_missing"] = ts.missing;
  report["trigger_jitter_mean_us"] = ts.jitter_mean_us;
  report["trigger_jitter_max_us"] = ts.jitter_max_us;
  report["max_queued"] = rs.max_queued;
  report["buffers"] = rs.buffers;
  for (std::size_t i = 0; i < rs.cameras.size(); ++i) {
    const auto& c = rs.cameras[i];
    const CameraStats cst = cameras[i]->stats();
    // What is on disk: a write error can lose frames the recorder had buffered.
    std::uint64_t on_disk = c.frames;
    if (auto path = session->log_path(c.id, LogKind::kTake); path.ok()) {
      if (auto log = FrameLogReader::open(*path); log.ok()) on_disk = (*log)->frame_count();
    }
    const std::uint64_t submitted = c.frames + c.dropped;
    final_info.counts.cameras[c.id] = {on_disk, submitted - std::min(submitted, on_disk) + cst.lost};
    const auto missing = first == UINT64_MAX ? std::vector<std::uint64_t>{}
                                             : missing_indices(c.trigger_indices, first, last);
    report["cameras"][c.id] = {{"frames", on_disk}, {"dropped", final_info.counts.cameras[c.id].dropped},
                               {"lost_by_camera", cst.lost}, {"disconnects", cst.disconnects},
                               {"missing_pulses", missing},
                               {"bytes", c.bytes}};
    std::fprintf(stderr, "  %s: %llu frames, %llu dropped, %zu pulses missing%s%s\n", c.id.c_str(),
                 static_cast<unsigned long long>(on_disk),
                 static_cast<unsigned long long>(final_info.counts.cameras[c.id].dropped), missing.size(),
                 missing.empty() ? "" : ": ", list_indices(missing).c_str());
  }
  if (auto st = session->update(final_info); !st.ok()) return fail(st.error());
  if (!failure.ok()) report["error"] = failure.error().message;
  if (json) std::printf("%s\n", report.dump(2).c_str());
  if (!failure.ok()) {
    std::fprintf(stderr,
                 "fvv-captured: error: the take stopped: %s\n  the session is %s, marked aborted; "
                 "every frame written before the error is in it\n",
                 failure.error().message.c_str(), session->folder().c_str());
    return 1;
  }
  std::fprintf(stderr, "fvv-captured: take complete: %s (%llu pulses)\n", session->folder().c_str(),
               static_cast<unsigned long long>(final_info.counts.triggers));
  return 0;
}

}  // namespace
}  // namespace fvv::daemon

int main(int argc, char** argv) {
  using namespace fvv;
  CLI::App app{"fvv-captured: the capture daemon of a recording PC (cameras, trigger, recorder)"};
  std::string config_path, session;
  bool check = false, json = false;
  double seconds = 0;
  std::vector<std::uint64_t> sim_missing;
  app.add_option("--config", config_path, "Daemon config (TOML, see docs/config.md)")->required();
  app.add_flag("--check", check, "Validate the config and exit");
  app.add_option("--record", seconds, "Record one take of this many seconds now, then exit")
      ->check(CLI::Range(0.1, 86400.0));
  app.add_option("--session", session, "Session id of the take (default take-YYYYMMDD-HHMMSS)");
  app.add_option("--sim-missing-pulses", sim_missing,
                 "Test aid for the sim trigger: pulse indices the line does not carry");
  app.add_flag("--json", json, "Print the take's report as JSON on stdout");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  init_logging();
  auto config = load_daemon_config(config_path);
  if (!config.ok()) {
    std::fprintf(stderr, "fvv-captured: error: %s\n", config.error().message.c_str());
    return 1;
  }
  if (check) {
    std::string ids;
    for (const auto& c : config->cameras) ids += (ids.empty() ? "" : ", ") + c.id;
    std::fprintf(stderr, "fvv-captured: %s: OK: host '%s', %zu cameras (%s), %s trigger (%s) at %.1f Hz\n",
                 config_path.c_str(), config->name.c_str(), config->cameras.size(), ids.c_str(),
                 std::string(to_string(config->trigger.backend)).c_str(),
                 std::string(to_string(config->trigger.role)).c_str(), config->trigger.rate_hz);
    return 0;
  }
  if (seconds <= 0) {
    std::fprintf(stderr,
                 "fvv-captured: error: this build records one take at a time: give --record "
                 "SECONDS (the HTTP control API for the rig coordinator is not built yet)\n");
    return 2;
  }
  struct sigaction sa{};
  sa.sa_handler = daemon::on_signal;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  return daemon::record(*config, seconds, session, json, sim_missing);
}
