// fvv inspect SESSION [--json]: what a session's frame logs hold (frames, trigger gaps, timing
// jitter, inter-camera skew, damage). The numbers come from core/session_inspect.h.
#include <fmt/format.h>

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <tuple>

#include "core/session.h"
#include "core/session_inspect.h"
#include "processor/attach.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/process_state.h"

namespace fvv::cli {
namespace {

struct InspectArgs {
  std::string session;
  bool json = false;
  bool quick = false;
};

// At most this many bad records per log in the JSON (the count is always complete).
constexpr std::size_t kMaxBadRecordsListed = 1000;

nlohmann::json interval_json(const IntervalStats& s) {
  if (s.intervals == 0) return nullptr;
  return {{"intervals", s.intervals},
          {"mean", s.mean_ms},
          {"std", s.std_ms},
          {"min", s.min_ms},
          {"max", s.max_ms}};
}

nlohmann::json log_json(const LogInspection& l) {
  nlohmann::json j;
  j["id"] = l.camera_id;
  j["path"] = l.path.string();
  j["present"] = l.present;
  j["error"] = l.error.empty() ? nlohmann::json(nullptr) : nlohmann::json(l.error);
  j["frames"] = l.frames;
  j["first_trigger"] = l.first_trigger ? nlohmann::json(*l.first_trigger) : nlohmann::json(nullptr);
  j["last_trigger"] = l.last_trigger ? nlohmann::json(*l.last_trigger) : nlohmann::json(nullptr);
  j["missing_count"] = l.missing_count;
  nlohmann::json missing = nlohmann::json::array();
  for (const TriggerRange& r : l.missing) missing.push_back({r.first, r.last});
  j["missing"] = std::move(missing);
  j["missing_truncated"] = l.missing_truncated;
  j["duplicate_triggers"] = l.duplicate_triggers;
  j["backwards_triggers"] = l.backwards_triggers;
  j["host_interval_ms"] = interval_json(l.host_interval);
  j["device_interval_ms"] = interval_json(l.device_interval);
  j["bad_record_count"] = l.report.bad_records.size();
  nlohmann::json bad = nlohmann::json::array();
  for (std::size_t i = 0; i < l.report.bad_records.size() && i < kMaxBadRecordsListed; ++i) {
    const BadRecord& b = l.report.bad_records[i];
    bad.push_back(
        {{"offset", b.offset},
         {"bytes", b.bytes},
         {"frame", b.frame_number ? nlohmann::json(*b.frame_number) : nlohmann::json(nullptr)},
         {"reason", b.reason}});
  }
  j["bad_records"] = std::move(bad);
  j["index"] = {{"used", l.report.index_used},
                {"rebuilt", l.report.index_rebuilt},
                {"problem", l.report.index_problem}};
  j["tail_garbage_bytes"] = l.report.tail_garbage_bytes;
  j["file_bytes"] = l.report.file_bytes;
  return j;
}

nlohmann::json inspection_json(const SessionInspection& s) {
  const SessionInfo& info = s.info;
  nlohmann::json doc;
  doc["session"] = s.folder.string();
  doc["id"] = info.id;
  doc["rig"] = info.rig;
  doc["state"] = std::string(to_string(info.state));
  doc["trigger"] = {{"backend", info.trigger.backend},
                    {"device", info.trigger.device},
                    {"fps", info.trigger.fps}};
  doc["hosts"] = nlohmann::json::array();
  for (const SessionHost& h : info.hosts) {
    doc["hosts"].push_back({{"name", h.name}, {"cameras", h.cameras}});
  }
  nlohmann::json counts;
  counts["triggers"] = info.counts.triggers;
  for (const auto& [id, c] : info.counts.cameras) {
    counts["cameras"][id] = {{"frames", c.frames}, {"dropped", c.dropped}};
  }
  doc["counts"] = std::move(counts);
  nlohmann::json logs = nlohmann::json::object();
  for (const LogGroupInspection& g : s.groups) {
    nlohmann::json gj;
    gj["trigger_range"] =
        g.trigger_range ? nlohmann::json::array({g.trigger_range->first, g.trigger_range->last})
                        : nlohmann::json(nullptr);
    gj["skew_ms"] = {{"clock", g.skew.clock},
                     {"triggers", g.skew.triggers_compared},
                     {"mean", g.skew.mean_ms},
                     {"max", g.skew.max_ms},
                     {"worst_trigger", g.skew.worst_trigger ? nlohmann::json(*g.skew.worst_trigger)
                                                            : nlohmann::json(nullptr)}};
    gj["cameras"] = nlohmann::json::array();
    for (const LogInspection& l : g.logs) gj["cameras"].push_back(log_json(l));
    logs[std::string(to_string(g.kind))] = std::move(gj);
  }
  doc["logs"] = std::move(logs);
  doc["unlisted_logs"] = nlohmann::json::array();
  for (const auto& p : s.unlisted_logs) doc["unlisted_logs"].push_back(p.string());
  return doc;
}

std::string ranges_text(const LogInspection& l) {
  if (l.missing_count == 0) return "-";
  std::string s = fmt::format("{}:", l.missing_count);
  std::size_t shown = 0;
  for (const TriggerRange& r : l.missing) {
    if (shown == 4) {
      s += " ...";
      break;
    }
    s += r.first == r.last ? fmt::format(" {}", r.first) : fmt::format(" {}-{}", r.first, r.last);
    ++shown;
  }
  return s;
}

std::string interval_text(const IntervalStats& s) {
  if (s.intervals == 0) return "-";
  return fmt::format("{:.3f}/{:.3f}/{:.3f}", s.mean_ms, s.std_ms, s.max_ms);
}

void print_table(const SessionInspection& s) {
  std::FILE* err = stderr;
  const SessionInfo& info = s.info;
  fmt::print(
      err, "session {}: id {}, rig {}, state {}{}\n", s.folder.string(), info.id, info.rig,
      to_string(info.state),
      info.state == SessionState::kRecording ? " (still recording, or its recorder died)" : "");
  fmt::print(err, "  {} camera{} on {} host{}; trigger {} {} at {} fps, {} pulses\n",
             info.cameras.size(), info.cameras.size() == 1 ? "" : "s", info.hosts.size(),
             info.hosts.size() == 1 ? "" : "s", info.trigger.backend,
             info.trigger.device.empty() ? "-" : info.trigger.device, info.trigger.fps,
             info.counts.triggers);
  for (const LogGroupInspection& g : s.groups) {
    fmt::print(err, "\n{} logs", to_string(g.kind));
    if (g.trigger_range) {
      fmt::print(err, " (trigger indices {}..{})", g.trigger_range->first, g.trigger_range->last);
    }
    fmt::print(err, ":\n  {:<12} {:>7} {:>13} {:<16} {:<23} {:<23} {:>4} {}\n", "camera", "frames",
               "triggers", "missing", "host dt ms mean/std/max", "device dt ms", "bad", "index");
    for (const LogInspection& l : g.logs) {
      if (!l.error.empty()) {
        fmt::print(err, "  {:<12} {}: {}\n", l.camera_id, l.present ? "unreadable" : "absent",
                   l.error);
        continue;
      }
      const std::string triggers =
          l.first_trigger ? fmt::format("{}..{}", *l.first_trigger, *l.last_trigger) : "-";
      std::string index = l.report.index_used ? "ok" : "rebuilt: " + l.report.index_problem;
      if (l.report.tail_garbage_bytes > 0) {
        index += fmt::format("; {} bytes of torn tail", l.report.tail_garbage_bytes);
      }
      fmt::print(err, "  {:<12} {:>7} {:>13} {:<16} {:<23} {:<23} {:>4} {}\n", l.camera_id,
                 l.frames, triggers, ranges_text(l), interval_text(l.host_interval),
                 interval_text(l.device_interval), l.report.bad_records.size(), index);
      for (std::size_t i = 0; i < l.report.bad_records.size() && i < 5; ++i) {
        const BadRecord& b = l.report.bad_records[i];
        fmt::print(err, "      bad: byte {} ({} bytes){}: {}\n", b.offset, b.bytes,
                   b.frame_number ? fmt::format(", frame {}", *b.frame_number) : "", b.reason);
      }
      if (l.duplicate_triggers + l.backwards_triggers > 0) {
        fmt::print(err, "      {} duplicate and {} backwards trigger indices\n",
                   l.duplicate_triggers, l.backwards_triggers);
      }
    }
    if (g.skew.triggers_compared > 0) {
      fmt::print(err,
                 "  skew across cameras ({}): mean {:.3f} ms, max {:.3f} ms at trigger {} ({} "
                 "triggers)\n",
                 g.skew.clock == "host_monotonic" ? "host CLOCK_MONOTONIC" : "host CLOCK_REALTIME",
                 g.skew.mean_ms, g.skew.max_ms, *g.skew.worst_trigger, g.skew.triggers_compared);
    }
  }
  for (const auto& p : s.unlisted_logs) {
    fmt::print(err, "\nnote: {} belongs to no camera of session.json\n", p.string());
  }
  // A rig records the studio's recordings as sessions of their own (docs/rig.md): a take
  // collected without them cannot be processed.
  for (const auto& [kind, stage, what, option] :
       {std::tuple{LogKind::kBackground, "fvv silhouettes", "the empty studio", "--background"},
        std::tuple{LogKind::kCalibration, "fvv calibrate rig", "the calibration targets", "--calibration"}}) {
    bool any = false;
    for (const LogGroupInspection& g : s.groups) {
      for (const LogInspection& l : g.logs) any = any || (g.kind == kind && l.present);
    }
    if (!any) {
      fmt::print(err, "\nnote: no {}/ logs, which {} needs: record {} as a session of its own and "
                 "`fvv attach {} {} SESSION` (docs/rig.md)\n", to_string(kind), stage, what, s.folder.string(), option);
    }
  }
  std::error_code ec;
  if (!std::filesystem::exists(s.folder / kInitJsonName, ec) &&
      !std::filesystem::exists(s.folder / "truth" / "actor.json", ec)) {
    fmt::print(err, "\nnote: no init.json: fvv track (and so fvv process) needs the frame where the actor holds the "
               "initialization pose: `fvv attach {} --init-frame N`\n", s.folder.string());
  }
}

int run_inspect(const InspectArgs& args) {
  auto session = Session::open(args.session);
  if (!session.ok()) return report_error(session.error());
  InspectOptions options;
  options.verify_payloads = !args.quick;
  auto inspection = inspect_session(*session, options);
  if (!inspection.ok()) return report_error(inspection.error());
  // The offline stages: what ran, and what `fvv process` would run again.
  const nlohmann::ordered_json processing = processing_status(session->folder());
  if (args.json) {
    auto doc = inspection_json(*inspection);
    doc["processing"] = nlohmann::json::parse(processing.dump());
    print_json(doc);
  } else {
    print_table(*inspection);
    std::fprintf(stderr, "\nprocessing (process.json; `fvv process %s` runs what is not done):\n", args.session.c_str());
    for (const auto& s : processing) {
      std::string line = s["state"].get<std::string>();
      if (s.contains("live")) {
        line = s["live"].get<bool>() ? fmt::format("running now (pid {})", s["pid"].get<long>())
                                     : "stopped before its end (killed or failed): it runs again";
      }
      if (const std::string cmd = hand_run_command(s); !cmd.empty()) line += ", by hand: " + cmd;
      if (s.contains("changed")) {
        line += "; but " + join_inputs(s["changed"].get<std::vector<std::string>>()) + " changed since: it runs again";
      }
      std::fprintf(stderr, "  %-12s %s\n", s["stage"].get<std::string>().c_str(), line.c_str());
    }
  }
  if (!inspection->all_take_logs_readable()) {
    std::fprintf(stderr,
                 "fvv: error: %s: some cameras' frame logs are missing or unreadable "
                 "(see above)\n",
                 args.session.c_str());
    return 1;
  }
  return 0;
}

void add_inspect_command(CLI::App& app, int* exit_code) {
  auto args = std::make_shared<InspectArgs>();
  CLI::App* inspect = app.add_subcommand(
      "inspect",
      "What a session's frame logs hold: per camera (take, background/, calibration/, "
      "silhouettes/) frames, first/last trigger index, missing trigger indices as ranges, "
      "frame-interval jitter (host and device clocks, ms), bad records, whether the index was "
      "rebuilt; across cameras, the skew of arrival times per trigger; which offline stages ran "
      "(process.json) and which are stale. A table on stderr, or one "
      "JSON document on stdout with --json. Exits 1 when a camera's take log is missing or "
      "unreadable");
  inspect->add_option("SESSION", args->session, "The session folder")->required();
  inspect->add_flag("--json", args->json, "One JSON document on stdout");
  inspect->add_flag("--quick", args->quick,
                    "Do not read every frame to check its CRC (index and record headers only)");
  inspect->callback([args, exit_code] { *exit_code = run_inspect(*args); });
}

}  // namespace
FVV_REGISTER_COMMAND(120, add_inspect_command);
}  // namespace fvv::cli
