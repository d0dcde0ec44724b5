// A session after a crash (a recorder killed mid-take, a power cut): every frame log of the
// session made whole again (frame_log.h recover(): scan, cut the torn tail, write a fresh index)
// and the session marked "recovered" with the counts of what is on disk. Nothing that reached
// the disk intact is lost; running it again changes nothing. `fvv recover SESSION` runs it, and
// fvv-captured at start on every session it left in state "recording".
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/result.h"
#include "core/session.h"

namespace fvv {

struct LogRecovery {
  std::string camera_id;
  LogKind kind = LogKind::kTake;
  std::filesystem::path path;
  std::string error;  // "" when recovered
  bool changed = false;
  std::uint64_t frames = 0;
  std::uint64_t truncated_bytes = 0;
  std::size_t bad_records = 0;
};

struct SessionRecovery {
  SessionState state_before = SessionState::kRecording;
  SessionState state = SessionState::kRecording;  // after
  bool changed = false;  // a log was repaired
  std::vector<LogRecovery> logs;
  int failures = 0;  // logs that could not be recovered (named in logs)
};

// The session's own logs (kSessionLogKinds) recovered, the daemon's reserve file removed, and
// session.json updated when a log changed or the session was still "recording": the take logs'
// frame counts as a reader finds them (also for a log that could not be rewritten), the state
// "recovered" for a "recording" session whose logs all were (it stays "recording" otherwise)
// and for a "complete" one whose logs needed mending; "aborted" stays. Errors: writing
// session.json; a log that cannot be recovered is a failure in the result, not an error.
Result<SessionRecovery> recover_session(Session& session);

// The sessions directly under `root` whose session.json says "recording" (fvv-captured, at start,
// when no take of its own runs: each was left by a crash).
std::vector<Session> sessions_left_recording(const std::filesystem::path& root);

}  // namespace fvv
