// SESSION/process.json: which offline stage ran on which inputs. `fvv process` writes it around
// every stage it runs; a stage run by hand (`fvv calibrate rig`, `silhouettes`, `track`,
// `texture`) on the session's own inputs and into its own outputs records itself there too, so
// that the next `fvv process` neither runs it again nor leaves the stages after it stale.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/result.h"

namespace fvv::cli {

// The files a stage reads that earlier stages (or a person running one by hand, or `fvv
// recover`) write; a name ending in '/' is every file in that folder of the session, "*.frames"
// the take's camera logs.
std::vector<std::string> stage_inputs(const std::string& stage);

// Size, modification time and (up to 16 MiB) an FNV-1a hash of each of a stage's input files as
// they are now, by path in the session. The hash tells a copy that did not keep the times
// (cp -r) from a change.
nlohmann::ordered_json stage_fingerprint(const std::filesystem::path& session, const std::string& stage);

// The inputs that differ from those a stage's entry recorded when it ran (none when the entry
// recorded none), grouped: "silhouettes/ (8 files)", "the take's logs (8 files)"; join_inputs
// makes them one phrase. A name ending in '/' is every file in that
// folder, "*.frames" the take's camera logs in the session folder.
std::vector<std::string> changed_stage_inputs(const nlohmann::ordered_json& entry, const nlohmann::ordered_json& now);
std::string join_inputs(const std::vector<std::string>& changed);

// process.json as it is on disk. A file of another shape (edited by hand, cut off) is not
// trusted: what cannot be read is dropped with a warning from `who` naming the file, so those
// stages run again; nothing of it is an error.
nlohmann::ordered_json read_process_state(const std::filesystem::path& path, const char* who);

// "fvv track S --passes 1" for an entry (or a processing_status item) a person's run of the
// stage recorded, each word quoted for a POSIX shell where it needs it ('my take'); "" for one
// `fvv process` recorded.
std::string hand_run_command(const nlohmann::ordered_json& entry);
std::string shell_quote(const std::string& word);

// The process holding SESSION/.process.lock now (`fvv process`, or a stage run by hand), from
// /proc/locks without taking the lock; none when no one holds it.
std::optional<long> session_lock_holder(const std::filesystem::path& session);

// What process.json says of each offline stage, judged against the session as it is now (`fvv
// inspect`): per stage in order {"stage", "state" ("not run", "running", "done", "failed",
// "unavailable"), "by_hand" and "args" when a person ran it, "changed" (the inputs that changed
// since it ran, when done: `fvv process` runs it again), and when running "live" (whether a
// process holds the session's lock now: false for a run killed or failed half way) and that
// process's "pid"}.
nlohmann::ordered_json processing_status(const std::filesystem::path& session);

// Set in the environment of the stages `fvv process` runs: they do not record themselves.
inline constexpr const char* kProcessStageEnv = "FVV_PROCESS_STAGE";
// SESSION/.process.lock: held by `fvv process` and by a stage run by hand into the session for
// their whole run (a second one on the same session is refused).
inline constexpr const char* kProcessLockName = ".process.lock";
// "inputs_version" of the entries this fvv writes (see changed_stage_inputs).
inline constexpr int kInputsVersion = 2;

// flock(LOCK_EX | LOCK_NB) of SESSION/.process.lock (made if there is none), held until destroyed,
// when the file is removed again. busy(): another process holds it. A session that cannot hold
// the file (read-only) is not busy. Every holder takes it without waiting, so none blocks another.
class ProcessLock {
 public:
  explicit ProcessLock(const std::filesystem::path& session);
  ~ProcessLock();
  ProcessLock(const ProcessLock&) = delete;
  ProcessLock& operator=(const ProcessLock&) = delete;
  bool busy() const { return busy_; }

 private:
  std::filesystem::path path_;
  int fd_ = -1;
  bool busy_ = false;
};

// How a hand run of a stage touches the session.
enum class HandRun {
  kRecord,      // the session's own inputs into its own outputs: what `fvv process` would run
  kInvalidate,  // into the session's own outputs, but not as process would (other masks, fewer
                // frames): the stage is not done afterwards, process runs it again
  kElsewhere,   // into other files (--out): the session's record stays as it is
};

// A stage run by hand (not one `fvv process` runs: those have kProcessStageEnv). Unless
// kElsewhere it holds the session's lock for its whole run (busy(): a `fvv process` or another
// stage runs on the session, and the command refuses to start), and records the stage as
// `running` at once (a run that dies half way is not done), with the inputs as they are at its
// start and its command line (`args`); done() records it done for kRecord. A failure to write
// process.json is a warning (the stage's own output is whole; `fvv process` then runs it again).
class HandRunRecord {
 public:
  HandRunRecord(std::filesystem::path session, std::string stage, std::string who, HandRun how = HandRun::kRecord);
  bool busy() const { return lock_ && lock_->busy(); }
  // The error for a busy session, naming it.
  Error busy_error() const;
  void done(const nlohmann::ordered_json& extra = nlohmann::ordered_json::object()) const;

 private:
  void write(const nlohmann::ordered_json& entry) const;
  std::filesystem::path session_;
  std::string stage_;
  std::string who_;
  HandRun how_ = HandRun::kRecord;
  bool active_ = false;
  std::unique_ptr<ProcessLock> lock_;
  nlohmann::ordered_json inputs_;
  std::vector<std::string> args_;
  std::int64_t started_realtime_ns_ = 0;
  std::chrono::steady_clock::time_point t0_;
};

}  // namespace fvv::cli
