// fvv recover SESSION: after a crash (a recorder killed mid-take, a power cut), makes every frame
// log of the session whole again (core/frame_log.h recover(): scan, cut the torn tail, write a
// fresh index) and marks the session "recovered" with the counts of what is on disk. Nothing
// that reached the disk intact is lost; running it again changes nothing.
#include <cstdio>
#include <filesystem>
#include <string>

#include "core/frame_log.h"
#include "core/session.h"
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
  SessionInfo info = session->info();
  nlohmann::ordered_json report;
  report["session"] = a.session;
  report["state_before"] = std::string(to_string(info.state));
  bool changed = false;
  std::uint64_t first = UINT64_MAX, last = 0;
  int failures = 0;
  for (const auto& cam : info.cameras) {
    for (LogKind kind : kSessionLogKinds) {
      auto path = session->log_path(cam.id, kind);
      if (!path.ok() || !std::filesystem::exists(*path)) continue;
      auto r = recover(*path);
      nlohmann::ordered_json entry = {{"camera", cam.id}, {"log", std::string(to_string(kind))},
                                      {"path", path->string()}};
      if (!r.ok()) {
        ++failures;
        entry["error"] = r.error().message;
        std::fprintf(stderr, "  %s: cannot recover: %s\n", path->c_str(), r.error().message.c_str());
        report["logs"].push_back(entry);
        continue;
      }
      changed |= r->changed;
      entry["changed"] = r->changed;
      entry["frames"] = r->frames;
      entry["truncated_bytes"] = r->truncated_bytes;
      entry["bad_records"] = r->bad_records.size();
      report["logs"].push_back(entry);
      std::fprintf(stderr, "  %-40s %s: %llu frames%s\n", path->c_str(),
                   r->changed ? "repaired" : "intact",
                   static_cast<unsigned long long>(r->frames),
                   r->changed ? fmt::format(", {} torn bytes cut, {} damaged records left out",
                                            r->truncated_bytes, r->bad_records.size()).c_str()
                              : "");
      if (kind == LogKind::kTake) {
        auto log = FrameLogReader::open(*path);
        if (log.ok()) {
          info.counts.cameras[cam.id].frames = (*log)->frame_count();
          if ((*log)->frame_count() > 0) {
            first = std::min(first, (*log)->meta(0).trigger_index);
            last = std::max(last, (*log)->meta((*log)->frame_count() - 1).trigger_index);
          }
        }
      }
    }
  }
  // The space fvv-captured holds back during a take (daemon/captured_main.cpp).
  std::error_code ec;
  std::filesystem::remove(session->folder() / ".fvv-reserve", ec);
  const bool was_recording = info.state == SessionState::kRecording;
  if (changed || was_recording) {
    info.state = SessionState::kRecovered;
    if (first != UINT64_MAX) info.counts.triggers = std::max(info.counts.triggers, last - first + 1);
    if (auto st = session->update(info); !st.ok()) return report_error(st.error());
  }
  report["state"] = std::string(to_string(info.state));
  report["changed"] = changed;
  if (a.json) print_json(report);
  std::fprintf(stderr, "fvv recover: %s: %s (state %s)\n", a.session.c_str(),
               changed ? "repaired" : (was_recording ? "logs intact, marked recovered" : "nothing to do"),
               std::string(to_string(info.state)).c_str());
  return failures == 0 ? 0 : 1;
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
