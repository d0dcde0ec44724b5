#include "core/session_recover.h"

#include <algorithm>
#include <optional>
#include <system_error>

#include "core/frame_log.h"

namespace fvv {

Result<SessionRecovery> recover_session(Session& session) {
  SessionInfo info = session.info();
  SessionRecovery out;
  out.state_before = info.state;
  std::uint64_t first = UINT64_MAX, last = 0;
  for (const auto& cam : info.cameras) {
    for (LogKind kind : kSessionLogKinds) {
      auto path = session.log_path(cam.id, kind);
      if (!path.ok() || !std::filesystem::exists(*path)) continue;
      LogRecovery l;
      l.camera_id = cam.id;
      l.kind = kind;
      l.path = *path;
      std::error_code size_ec;
      if (std::filesystem::file_size(*path, size_ec) == 0 && !size_ec) {
        // A log created but never written (a crash before its header): nothing to recover or
        // lose; it reads as no log.
        out.logs.push_back(std::move(l));
        continue;
      }
      // The take's counts are its intact frames as a reader finds them, every payload checked
      // (an indexed log's damaged record is not one): recover() reads a take log whole once.
      const bool take = kind == LogKind::kTake;
      auto r = recover(*path, /*verify_indexed_payloads=*/take);
      std::optional<FrameLogRecovery> counted;
      if (!r.ok()) {
        ++out.failures;
        l.error = r.error().message;
        if (take) {
          // A log recover() could not write (read-only) is still counted as a reader finds it
          // (it was counted 0 before).
          if (auto log = FrameLogReader::open(*path); log.ok()) counted = counts_of(**log);
        }
      } else {
        out.changed |= r->changed;
        l.changed = r->changed;
        l.frames = r->frames;
        l.truncated_bytes = r->truncated_bytes;
        l.bad_records = r->bad_records.size();
        if (take) counted = *r;
      }
      out.logs.push_back(std::move(l));
      if (counted) {
        info.counts.cameras[cam.id].frames = counted->frames;
        if (counted->first_trigger) first = std::min(first, *counted->first_trigger);
        if (counted->last_trigger) last = std::max(last, *counted->last_trigger);
      }
    }
  }
  // The space fvv-captured holds back during a take (daemon/host.cpp).
  std::error_code ec;
  std::filesystem::remove(session.folder() / ".fvv-reserve", ec);
  // A take a crash left "recording" is "recovered" once every log is; with a log that could not
  // be, it stays "recording" (the daemon tries again at its next start, `fvv recover` says which
  // log). An aborted take stays aborted: its cause is in its report. A complete take whose logs
  // needed mending is "recovered".
  const SessionState before = info.state;
  if (before == SessionState::kRecording && out.failures == 0) info.state = SessionState::kRecovered;
  if (before == SessionState::kComplete && out.changed) info.state = SessionState::kRecovered;
  if (out.changed || before == SessionState::kRecording) {
    if (first != UINT64_MAX) info.counts.triggers = std::max(info.counts.triggers, last - first + 1);
    FVV_TRY(session.update(info));
  }
  out.state = info.state;
  return out;
}

std::vector<Session> sessions_left_recording(const std::filesystem::path& root) {
  std::vector<Session> out;
  std::error_code ec;
  for (auto it = std::filesystem::directory_iterator(root, ec); !ec && it != std::filesystem::directory_iterator();
       it.increment(ec)) {
    if (!it->is_directory(ec) || !std::filesystem::exists(it->path() / "session.json", ec)) continue;
    auto s = Session::open(it->path());
    if (s.ok() && s->info().state == SessionState::kRecording) out.push_back(std::move(*s));
  }
  std::sort(out.begin(), out.end(), [](const Session& a, const Session& b) { return a.folder() < b.folder(); });
  return out;
}

}  // namespace fvv
