// fvv-captured: the capture daemon of one recording PC (docs/captured.md).
//
//   fvv-captured --config FILE                    the service: HTTP control API and status page
//   fvv-captured --config FILE --check            validate the config and exit
//   fvv-captured --config FILE --record SECONDS   record one take now, then exit
//
// As a systemd service (systemd/fvv-captured.service, Type=notify) it sends READY=1 once the
// cameras are open and the API listens, STATUS= lines as takes start and end, and WATCHDOG=1
// from its main loop. SIGINT/SIGTERM end a running take cleanly, then the daemon.
#include <signal.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <optional>
#include <thread>

#include "core/daemon_config.h"
#include "core/identifier.h"
#include "core/log.h"
#include "daemon/api.h"
#include "daemon/host.h"

namespace fvv::daemon {
namespace {

std::atomic<int> g_signal{0};
void on_signal(int sig) { g_signal = sig; }

int fail(const Error& e) {
  std::fprintf(stderr, "fvv-captured: error: %s\n", e.message.c_str());
  sd_notifyf(0, "STATUS=error: %s", e.message.c_str());
  return 1;
}

std::string list_indices(const nlohmann::ordered_json& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size() && i < 10; ++i) s += (i ? ", " : "") + v[i].dump();
  if (v.size() > 10) s += fmt::format(", ... ({} in all)", v.size());
  return s;
}

// The take's report on stderr (and as JSON on stdout with --json); the exit status.
int report_take(const nlohmann::ordered_json& rep, bool json) {
  for (const auto& [id, c] : rep["cameras"].items()) {
    const auto& missing = c["missing_pulses"];
    std::fprintf(stderr, "  %s: %llu frames, %llu dropped, %zu pulses missing%s%s%s\n", id.c_str(),
                 c["frames"].get<unsigned long long>(), c["dropped"].get<unsigned long long>(),
                 missing.size(), missing.empty() ? "" : ": ", list_indices(missing).c_str(),
                 c["disconnects"].get<int>() ? fmt::format(" ({} reconnections)", c["disconnects"].get<int>()).c_str() : "");
  }
  if (json) std::printf("%s\n", rep.dump(2).c_str());
  if (rep.contains("error")) {
    const std::string state = rep.value("state", "");
    std::fprintf(stderr, "fvv-captured: error: the take stopped: %s\n  the session is %s, %s\n",
                 rep["error"].get<std::string>().c_str(), rep["session"].get<std::string>().c_str(),
                 state == "aborted"
                     ? "marked aborted; every frame written before the error is in it"
                     : "left \"recording\": run `fvv recover` on it to keep every intact frame");
    return 1;
  }
  std::fprintf(stderr, "fvv-captured: take complete: %s (%llu pulses)\n",
               rep["session"].get<std::string>().c_str(), rep["triggers"].get<unsigned long long>());
  return 0;
}

// The preflight's checks, one line each; false when one failed.
bool print_preflight(const Status& st, const nlohmann::ordered_json& report) {
  for (const auto& [name, check] : report.items()) {
    if (!check.is_object()) continue;
    nlohmann::ordered_json detail = check;
    detail.erase("ok");
    std::fprintf(stderr, "  preflight %-12s %s  %s\n", name.c_str(), check["ok"].get<bool>() ? "ok  " : "FAIL",
                 detail.dump().c_str());
  }
  if (!st.ok()) {
    std::fprintf(stderr, "fvv-captured: error: refusing to record: %s\n", st.error().message.c_str());
    return false;
  }
  return true;
}

int record(CaptureHost& host, double seconds, std::string session_id, bool json, bool preflight) {
  if (session_id.empty()) session_id = default_take_id();
  // A bad argument, said before the cameras and the disk are checked (exit 2, as for any).
  if (auto st = check_identifier("--session", session_id); !st.ok()) {
    std::fprintf(stderr, "fvv-captured: error: %s\n", st.error().message.c_str());
    return 2;
  }
  if (preflight) {
    nlohmann::ordered_json report;
    const Status st = host.preflight(seconds, &report);
    if (!print_preflight(st, report)) return 1;
  }
  if (auto st = host.start_take(session_id); !st.ok()) return fail(st.error());
  const auto& config = host.config();
  std::fprintf(stderr, "fvv-captured: recording %s for %g s: %zu cameras, %s trigger at %.1f Hz\n",
               (config.recording_root / session_id).c_str(), seconds, config.cameras.size(),
               std::string(to_string(config.trigger.backend)).c_str(), config.trigger.rate_hz);
  const bool tty = isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  for (;;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (!host.poll().ok()) break;
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (g_signal != 0 || t >= seconds) break;
    if (tty) {
      const auto s = host.status();
      std::string line;
      for (const auto& c : s["cameras"]) {
        line += fmt::format("  {} {} frames {} dropped", c["id"].get<std::string>(),
                            c["frames"].get<std::uint64_t>(), c["dropped"].get<std::uint64_t>());
      }
      std::fprintf(stderr, "\r  %5.1f/%.0f s%s  queue %zu   ", t, seconds, line.c_str(),
                   s["recorder"]["queued"].get<std::size_t>());
      std::fflush(stderr);
    }
  }
  if (tty) std::fprintf(stderr, "\n");
  auto rep = host.stop_take();
  if (!rep.ok()) return fail(rep.error());
  return report_take(*rep, json);
}

// How long an API request may hold the host before the main loop takes it for hung.
constexpr double kMaxHostBusySeconds = 120;

int serve(CaptureHost& host) {
  auto api = ApiServer::create(&host, host.config().api);
  if (!api.ok()) return fail(api.error());
  (*api)->start();
  const auto& c = host.config();
  spdlog::info("fvv-captured '{}': {} cameras, {} trigger; API on http://{}:{}/ ({})", c.name,
               c.cameras.size(), std::string(to_string(c.trigger.backend)), c.api.bind, (*api)->port(),
               c.api.token_file.empty() ? "loopback, no token" : "bearer token required");
  sd_notifyf(0, "READY=1\nSTATUS=idle: %zu cameras open, API on %s:%d", c.cameras.size(),
             c.api.bind.c_str(), (*api)->port());
  // Sessions a crash left "recording" are recovered now, after READY, on a thread of their own:
  // a long take's scan would outlast systemd's start timeout.
  host.recover_left_sessions(/*background=*/true);
  std::uint64_t watchdog_us = 0;
  const bool watchdog = sd_watchdog_enabled(0, &watchdog_us) > 0;
  bool was_recording = false;
  while (g_signal == 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    // While an API request holds the host (a take's stop closes its logs: seconds on a slow
    // disk) the loop does not wait for it, and the watchdog goes on for up to kMaxHostBusy; a
    // host held longer than that is hung, and systemd restarts the daemon.
    double busy_s = 0;
    const auto polled = host.try_poll(&busy_s);
    if (polled) {
      const char* id = polled->session_id.c_str();
      if (!polled->status.ok()) {
        spdlog::error("the take '{}' stopped: {}", id, polled->status.error().message);
        sd_notifyf(0, "STATUS=take %s stopped: %s", id, polled->status.error().message.c_str());
      }
      if (polled->recording != was_recording) {
        sd_notifyf(0, "STATUS=%s%s", polled->recording ? "recording " : "idle, last take ", id);
        was_recording = polled->recording;
      }
    } else if (busy_s > kMaxHostBusySeconds) {
      spdlog::error("the host has been busy for {:.0f} s (a take's start or stop that does not end): "
                    "no more watchdog pings", busy_s);
    }
    if (watchdog && busy_s <= kMaxHostBusySeconds) sd_notify(0, "WATCHDOG=1");
  }
  sd_notify(0, "STOPPING=1\nSTATUS=stopping");
  if (host.recording()) {
    auto rep = host.stop_take();
    if (rep.ok()) (void)report_take(*rep, false);
  }
  (*api)->stop();
  return 0;
}

}  // namespace
}  // namespace fvv::daemon

int main(int argc, char** argv) {
  using namespace fvv;
  CLI::App app{"fvv-captured: the capture daemon of a recording PC (cameras, trigger, recorder, "
               "HTTP control API)"};
  std::string config_path, session;
  bool check = false, json = false, no_preflight = false;
  double seconds = 0;
  int verbose = 0;
  std::vector<std::uint64_t> sim_missing;
  app.add_option("--config", config_path, "Daemon config (TOML, see docs/config.md)")->required();
  app.add_flag("--check", check, "Validate the config and exit");
  app.add_option("--record", seconds, "Record one take of this many seconds now, then exit")
      ->check(CLI::Range(0.1, 86400.0));
  app.add_option("--session", session, "Session id of the --record take (default take-YYYYMMDD-HHMMSS)");
  app.add_option("--sim-missing-pulses", sim_missing,
                 "Test aid for the sim trigger: pulse indices the line does not carry");
  app.add_flag("--json", json, "Print the --record take's report as JSON on stdout");
  app.add_flag("--no-preflight", no_preflight,
               "Record without the preflight (disk space and speed, cameras and trigger live)");
  app.add_flag("-v,--verbose", verbose, "More log output (every API request)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  init_logging(verbose);
  auto config = load_daemon_config(config_path);
  if (!config.ok()) return daemon::fail(config.error());
  if (check) {
    if (auto st = check_daemon_environment(*config); !st.ok()) {
      return daemon::fail(st.error().with_context(config_path));
    }
    std::string ids;
    for (const auto& c : config->cameras) ids += (ids.empty() ? "" : ", ") + c.id;
    std::fprintf(stderr, "fvv-captured: %s: OK: host '%s', %zu cameras (%s), %s trigger (%s) at %.1f Hz\n",
                 config_path.c_str(), config->name.c_str(), config->cameras.size(), ids.c_str(),
                 std::string(to_string(config->trigger.backend)).c_str(),
                 std::string(to_string(config->trigger.role)).c_str(), config->trigger.rate_hz);
    return 0;
  }
  struct sigaction sa{};
  sa.sa_handler = daemon::on_signal;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);
  // A write past the process's largest file (systemd's LimitFSIZE, ulimit -f) fails with
  // EFBIG, as one past a FAT disk's 4 GiB does, and ends the take cleanly, its frames kept and
  // session.json written, instead of SIGXFSZ killing the daemon mid-take.
  signal(SIGXFSZ, SIG_IGN);
  daemon::HostOptions ho;
  ho.sim_missing_pulses = sim_missing;
  auto host = daemon::CaptureHost::create(*config, ho);
  if (!host.ok()) return daemon::fail(host.error());
  if (seconds > 0) {
    (*host)->recover_left_sessions(/*background=*/false);
    return daemon::record(**host, seconds, session, json, !no_preflight);
  }
  return daemon::serve(**host);
}
