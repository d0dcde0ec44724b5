// fvv recover SESSION: after a crash (a recorder killed mid-take, a power cut), makes every frame
// log of the session whole again (core/frame_log.h recover(): scan, cut the torn tail, write a
// fresh index) and marks the session "recovered" with the counts of what is on disk. Nothing
// that reached the disk intact is lost; running it again changes nothing.
#include <cstdio>
#include <filesystem>
#include <string>

#include "core/session.h"
#include "core/session_recover.h"
#include "processor/cli_util.h"
#include "processor/commands.h"

namespace fvv::cli {
namespace {

struct RecoverArgs {
  std::string session;
  bool json = false;
};

int run_recover(const RecoverArgs& a) {
  auto session = Session::open(a.session);
  if (!session.ok()) return report_error(session.error().with_context("fvv recover"));
  auto r = recover_session(*session);
  if (!r.ok()) return report_error(r.error());
  nlohmann::ordered_json report;
  report["session"] = a.session;
  report["state_before"] = std::string(to_string(r->state_before));
  for (const LogRecovery& l : r->logs) {
    nlohmann::ordered_json entry = {{"camera", l.camera_id}, {"log", std::string(to_string(l.kind))},
                                    {"path", l.path.string()}};
    if (!l.error.empty()) {
      entry["error"] = l.error;
      std::fprintf(stderr, "  %s: cannot recover: %s\n", l.path.c_str(), l.error.c_str());
    } else {
      entry["changed"] = l.changed;
      entry["frames"] = l.frames;
      entry["truncated_bytes"] = l.truncated_bytes;
      entry["bad_records"] = l.bad_records;
      std::string detail;
      if (l.changed) {
        detail = fmt::format(", {} torn bytes cut, {} damaged records left out", l.truncated_bytes,
                             l.bad_records);
      } else if (l.bad_records > 0) {
        detail = fmt::format(" ({} damaged records in it, left as they are: `fvv inspect` names them)",
                             l.bad_records);
      }
      std::fprintf(stderr, "  %-40s %s: %llu frames%s\n", l.path.c_str(), l.changed ? "repaired" : "intact",
                   static_cast<unsigned long long>(l.frames), detail.c_str());
    }
    report["logs"].push_back(entry);
  }
  report["state"] = std::string(to_string(r->state));
  report["changed"] = r->changed;
  if (a.json) print_json(report);
  const bool was_recording = r->state_before == SessionState::kRecording;
  if (r->failures > 0) {
    std::fprintf(stderr, "fvv recover: %s: %d log%s could not be recovered (above); the others %s "
                 "(state %s: run fvv recover again once the cause is mended)\n", a.session.c_str(),
                 r->failures, r->failures == 1 ? "" : "s", r->changed ? "repaired" : "intact",
                 std::string(to_string(r->state)).c_str());
  } else {
    std::fprintf(stderr, "fvv recover: %s: %s (state %s)\n", a.session.c_str(),
                 r->changed ? "repaired" : (was_recording ? "logs intact, marked recovered" : "nothing to do"),
                 std::string(to_string(r->state)).c_str());
  }
  return r->failures == 0 ? 0 : 1;
}

void add_recover_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<RecoverArgs>();
  auto* cmd = app.add_subcommand(
      "recover", "Repair a session after a crash: rebuild every frame log's index, keep every intact frame");
  cmd->add_option("SESSION", a->session, "Session folder")->required();
  cmd->add_flag("--json", a->json, "Print what was done as JSON on stdout");
  cmd->callback([a, exit_code] { *exit_code = run_recover(*a); });
}

}  // namespace
FVV_REGISTER_COMMAND(122, add_recover_command);
}  // namespace fvv::cli
