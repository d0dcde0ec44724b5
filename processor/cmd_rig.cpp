// fvv rig status|record|stop|collect --rig RIG.toml: the coordinator of a rig of recording PCs
// (daemon/rig/coordinator.h, docs/rig.md). Human output on stderr, --json documents on stdout; exit 1
// when any host failed.
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include "core/rig_config.h"
#include "core/identifier.h"
#include "processor/attach.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/subprocess.h"
#include "daemon/rig/coordinator.h"

namespace fvv::cli {
namespace {

struct RigArgs {
  std::string rig;
  std::string session;
  std::string out = ".";
  double seconds = 0;
  bool json = false;
  std::string process;  // collect: none | exec | systemd ("" = the rig file's `process`)
  std::string background;  // collect: sessions collected into --out before, attached to the take
  std::string calibration;
  int init_frame = -1;
};

// Hands a collected, complete session to the processor (rig.toml `process`, docs/rig.md).
// Returns what was done, for the report; a failure to start is reported, never fatal: the take
// is safe on disk and `fvv process` can be run by hand.
nlohmann::ordered_json hand_off(const std::string& mode, const std::filesystem::path& folder) {
  namespace fs = std::filesystem;
  const fs::path abs = fs::absolute(folder).lexically_normal();
  nlohmann::ordered_json out = {{"mode", mode}};
  const std::string manual = "fvv process " + abs.string();
  if (mode == "none") {
    std::fprintf(stderr, "  next: %s\n", manual.c_str());
    out["command"] = manual;
    return out;
  }
  if (mode == "exec") {
    const std::string log = (abs / "process.log").string();
    const int rc = spawn({self_executable().string(), "process", abs.string()},
                         SpawnOptions::detached(log)) > 0 ? 0 : -1;
    out["started"] = rc == 0;
    out["log"] = log;
    std::fprintf(stderr, rc == 0 ? "  processing started in the background: %s (log %s)\n"
                                 : "  could not start %s (log %s): run it by hand\n",
                 manual.c_str(), log.c_str());
    return out;
  }
  // systemd: the unit template processes /var/lib/fvv/sessions/<instance> (FVV_SESSIONS_ROOT
  // names another folder, for an installation whose unit has a drop-in that moves it).
  const char* env_root = std::getenv("FVV_SESSIONS_ROOT");
  const fs::path root = fs::path(env_root && *env_root ? env_root : "/var/lib/fvv/sessions").lexically_normal();
  const std::string unit = "fvv-process@" + abs.filename().string() + ".service";
  out["unit"] = unit;
  if (abs.parent_path() != root) {
    out["started"] = false;
    out["error"] = "the session is not in " + root.string() + ", where " + unit + " looks";
    std::fprintf(stderr, "  cannot start %s: the session was collected into %s, not %s; collect "
                 "with --out %s, or run: %s\n", unit.c_str(), abs.parent_path().c_str(),
                 root.c_str(), root.c_str(), manual.c_str());
    return out;
  }
  const int rc = run({"systemctl", "start", "--no-block", unit});
  out["started"] = rc == 0;
  if (rc != 0) out["error"] = fmt::format("systemctl exited with {}", rc);
  std::fprintf(stderr, rc == 0 ? "  processing queued: %s (journalctl -u %s)\n"
                               : "  systemctl start %s failed: run it by hand\n",
               unit.c_str(), unit.c_str());
  return out;
}

void say(const std::string& s) { std::fprintf(stderr, "  %s\n", s.c_str()); }

int finish(const nlohmann::ordered_json& doc, bool json, bool ok) {
  if (json) print_json(doc);
  return ok ? 0 : 1;
}

int run_status(const RigConfig& rig, const RigArgs& a) {
  const auto s = rig::status(rig);
  std::fprintf(stderr, "rig %s: %zu hosts\n", rig.name.c_str(), rig.hosts.size());
  std::fprintf(stderr, "  %-12s %-10s %-10s %-22s %10s %12s  %s\n", "host", "reachable", "state",
               "session", "disk free", "clock ms", "cameras (frames/dropped/rate)");
  for (const auto& [name, h] : s["hosts"].items()) {
    if (!h["reachable"].get<bool>()) {
      std::fprintf(stderr, "  %-12s %-10s %s\n", name.c_str(), "NO", h["error"].get<std::string>().c_str());
      continue;
    }
    try {
    std::string cams;
    for (const auto& c : h["cameras"]) {
      cams += fmt::format("{} {}/{}/{:.1f}  ", c["id"].get<std::string>(), c["frames"].get<std::uint64_t>(),
                          c["dropped"].get<std::uint64_t>(), c["rate_fps"].get<double>());
    }
    const double off = h.value("clock_offset_ms", 0.0);
    std::fprintf(stderr, "  %-12s %-10s %-10s %-22s %7.1f GB %9.2f%s  %s\n", name.c_str(), "yes",
                 h["state"].get<std::string>().c_str(), h["session"].get<std::string>().c_str(),
                 h["disk_free_bytes"].get<double>() / 1e9, off,
                 h.value("clock_warning", false) ? " !" : "  ", cams.c_str());
    } catch (const nlohmann::json::exception& e) {  // a host's status of another shape
      std::fprintf(stderr, "  %-12s %-10s a status fvv cannot read: %s\n", name.c_str(), "yes", e.what());
    }
  }
  return finish(s, a.json, s["all_reachable"].get<bool>());
}

int run_record(const RigConfig& rig, RigArgs a) {
  if (a.session.empty()) a.session = default_take_id();
  std::fprintf(stderr, "rig %s: take %s on %zu hosts%s\n", rig.name.c_str(), a.session.c_str(),
               rig.hosts.size(), a.seconds > 0 ? fmt::format(" for {:g} s", a.seconds).c_str() : "");
  const auto r = rig::record(rig, a.session, a.seconds, {}, say);
  if (!r["ok"].get<bool>()) {
    std::fprintf(stderr, "fvv rig record: %s\n",
                 r.contains("error") ? r["error"].get<std::string>().c_str() : "hosts failed");
    for (const char* stage : {"preflight", "armed", "hosts"}) {
      if (!r.contains(stage)) continue;
      for (const auto& [name, h] : r[stage].items()) {
        if (!h["ok"].get<bool>()) std::fprintf(stderr, "  %s: %s\n", name.c_str(), h.value("error", std::string("failed")).c_str());
      }
    }
  } else {
    std::fprintf(stderr, "fvv rig record: %s %s\n", a.session.c_str(),
                 a.seconds > 0 ? "complete on every host" : "recording on every host (fvv rig stop ends it)");
  }
  return finish(r, a.json, r["ok"].get<bool>());
}

int run_stop(const RigConfig& rig, const RigArgs& a) {
  const auto r = rig::stop(rig);
  for (const auto& [name, h] : r["hosts"].items()) {
    std::fprintf(stderr, "  %-12s %s\n", name.c_str(),
                 h["ok"].get<bool>() ? "stopped, complete" : h.value("error", std::string("failed")).c_str());
  }
  return finish(r, a.json, r["ok"].get<bool>());
}

int run_collect(const RigConfig& rig, const RigArgs& a) {
  if (a.session.empty()) {
    return report_error(make_error(ErrorCode::kInvalidArgument, "collect needs --session ID"));
  }
  if (auto st = check_identifier("--session", a.session); !st.ok()) return report_error(st.error());
  const auto r = rig::collect(rig, a.session, a.out, {}, say);
  if (!r.contains("hosts")) {  // nothing was asked of the hosts (the output folder)
    return report_error(make_error(ErrorCode::kIo, "fvv rig collect: {}", r.value("error", std::string("failed"))));
  }
  for (const auto& [name, h] : r["hosts"].items()) {
    std::fprintf(stderr, "  %-12s %s\n", name.c_str(),
                 h["ok"].get<bool>() ? fmt::format("{} files, {:.1f} MB, host state {}", h["files"].get<int>(),
                                                   h["bytes"].get<double>() / 1e6, h["state"].get<std::string>()).c_str()
                                     : h.value("error", std::string("failed")).c_str());
  }
  for (const auto& [cam, m] : r["missing"].items()) {
    std::fprintf(stderr, "  camera %s: missing pulses %s\n", cam.c_str(), m.dump().c_str());
  }
  std::fprintf(stderr, "fvv rig collect: %s (%s)%s\n", r["folder"].get<std::string>().c_str(),
               r["state"].get<std::string>().c_str(),
               r["failed_hosts"].empty() ? "" : fmt::format(", failed hosts: {}", r["failed_hosts"].dump()).c_str());
  // Only a complete take goes on to processing: an aborted one (a host failed) waits for a person.
  nlohmann::ordered_json doc = r;
  if (r["ok"].get<bool>() && r["state"] == "complete") {
    // The studio's recordings of the day (collected into --out before) and the initialization
    // frame: without them process stops at calibrate, silhouettes or track.
    if (!a.background.empty() || !a.calibration.empty() || a.init_frame >= 0) {
      const std::filesystem::path out(a.out);
      AttachOptions o;
      o.force = true;  // collecting the take again attaches again
      for (auto [id, path, option] : {std::tuple{&a.background, &o.background, "--background"},
                                      std::tuple{&a.calibration, &o.calibration, "--calibration"}}) {
        if (id->empty()) continue;
        *path = out / *id;
        if (!std::filesystem::is_directory(*path)) {
          const Error e = make_error(ErrorCode::kNotFound,
                                     "fvv rig collect: {} {}: no session {} in {}: collect it first (fvv rig collect "
                                     "--session {} --out {}); the take is collected, in {}",
                                     option, *id, *id, out.string(), *id, out.string(), r["folder"].get<std::string>());
          report_error(e);
          doc["attached"] = {{"error", e.message}};
          return finish(doc, a.json, false);
        }
      }
      if (a.init_frame >= 0) o.init_frame = a.init_frame;
      auto attached = attach_recordings(r["folder"].get<std::string>(), o);
      if (!attached.ok()) {
        const Error e = attached.error().with_context(fmt::format(
            "fvv rig collect: the take is collected, in {}, but not handed on: mend it and run fvv attach, then "
            "fvv process", r["folder"].get<std::string>()));
        report_error(e);
        doc["attached"] = {{"error", e.message}};
        return finish(doc, a.json, false);
      }
      doc["attached"] = *attached;
      std::fprintf(stderr, "  attached:%s%s%s\n", o.background.empty() ? "" : " the background",
                   o.calibration.empty() ? "" : " the calibration take",
                   o.init_frame ? fmt::format(" init frame {}", *o.init_frame).c_str() : "");
    }
    doc["process"] = hand_off(a.process.empty() ? rig.process : a.process,
                              r["folder"].get<std::string>());
  } else if (!a.background.empty() || !a.calibration.empty() || a.init_frame >= 0) {
    std::fprintf(stderr, "  nothing attached: the take is not complete (a person decides: fvv attach, then fvv "
                 "process, once it is looked at)\n");
  }
  return finish(doc, a.json, r["ok"].get<bool>());
}

void add_rig_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<RigArgs>();
  auto* rig = app.add_subcommand("rig", "Coordinate the recording PCs of a rig (fvv-captured on each)");
  rig->require_subcommand(1);
  auto add = [&](const char* name, const char* help, auto run) {
    auto* c = rig->add_subcommand(name, help);
    c->add_option("--rig", a->rig, "Rig file (TOML, docs/config.md)")->required();
    c->add_flag("--json", a->json, "One JSON document on stdout");
    c->callback([a, exit_code, run] {
      auto config = load_rig_config(a->rig);
      if (!config.ok()) {
        *exit_code = report_error(config.error());
        return;
      }
      *exit_code = run(*config, *a);
    });
    return c;
  };
  add("status", "Every host and camera at a glance: reachable, state, rates, drops, disk, clock offset",
      run_status);
  auto* rec = add("record", "Preflight every host, arm them all, start the trigger together", run_record);
  rec->add_option("--session", a->session, "Session id (default take-YYYYMMDD-HHMMSS)");
  rec->add_option("--seconds", a->seconds, "Record this long, then stop everywhere (default: until fvv rig stop)")
      ->check(CLI::Range(0.0, 86400.0));
  add("stop", "End the take on every host", run_stop);
  auto* col = add("collect", "Pull every host's part of a session into one folder, checksummed and resumable",
                  run_collect);
  col->add_option("--session", a->session, "Session id")->required();
  col->add_option("--out", a->out, "Folder to put SESSION/ in (default .)");
  col->add_option("--process", a->process,
                  "Then: none (print the command), exec (fvv process in the background), systemd "
                  "(fvv-process@SESSION.service); default: the rig file's process")
      ->check(CLI::IsMember({"none", "exec", "systemd"}));
  col->add_option("--background", a->background,
                  "A session of the empty studio, collected into --out before: attached to the take as its "
                  "background/ (fvv attach)");
  col->add_option("--calibration", a->calibration,
                  "A session of the calibration targets, collected into --out before: attached as the "
                  "take's calibration/");
  col->add_option("--init-frame", a->init_frame,
                  "The take frame where the actor holds the initialization pose (SESSION/init.json)")
      ->check(CLI::NonNegativeNumber);
}

}  // namespace
FVV_REGISTER_COMMAND(60, add_rig_command);
}  // namespace fvv::cli
