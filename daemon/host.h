// The capture host: this PC's cameras and trigger line, created once when fvv-captured starts
// (so a missing camera or a bad trigger is an error at start), and the takes recorded with them
// one after another. Used by the one-shot `--record` mode and by the HTTP control API alike.
//
// A take: a session folder under the recording root (session.json "recording", a 1 MiB
// reserve file), the recorder, the cameras streaming into it, then the trigger. poll() (every
// 100 ms) watches the recorder and the free space and ends the take on an error. stop_take()
// stops the trigger, waits (up to 1 s) for the last pulse's frames, stops the cameras, closes the
// logs, deletes the reserve and writes session.json ("complete" or "aborted", with the counts of
// what is on disk). The report says, per camera, frames, drops, lost frames, disconnects and the
// pulse indices it lacks.
//
// Threads: every method may be called from any thread; they are serialised.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <atomic>
#include <chrono>
#include <vector>

#include "core/daemon_config.h"
#include "core/image.h"
#include "core/result.h"
#include "core/session.h"
#include "core/unique_fd.h"
#include "daemon/camera.h"
#include "daemon/recorder.h"
#include "trigger/trigger.h"

namespace fvv::daemon {

struct HostOptions {
  std::vector<std::uint64_t> sim_missing_pulses;  // test aid for the sim trigger
};

class CaptureHost {
 public:
  static Result<std::unique_ptr<CaptureHost>> create(const DaemonConfig& config,
                                                     const HostOptions& options = {});
  ~CaptureHost();

  const DaemonConfig& config() const { return config_; }

  // Before a take of `seconds`: free space for it (frames at the configured rates, plus the
  // write buffers), every camera's log within the largest file allowed (a FAT disk's 4 GiB,
  // RLIMIT_FSIZE; kOutOfRange), a write-speed test of the recording root against those rates (2 s or
  // 256 MiB of 4 MiB writes, O_DIRECT when configured; at least 1.5x the rate is needed), and
  // 1 s of every camera streaming on the trigger (every camera at least 80 % of the pulses, the
  // trigger at its rate within 10 %). The report lists each check with what it measured;
  // the status is the first failed check (kNoSpace, kUnsupported for a slow disk, kTimeout for a
  // silent camera or trigger), naming it. kBusy while a take or another preflight runs. The
  // host's lock is not held meanwhile (status and the watchdog go on); start_take is kBusy.
  Status preflight(double seconds, nlohmann::ordered_json* report);

  // kInvalidArgument for a bad session id, kBusy while a take runs (naming it); kNoSpace
  // when the disk cannot hold a take; camera and trigger errors as they come.
  // `trigger_start_realtime_ns`: when the take's first pulse is due (CLOCK_REALTIME; 0 = now):
  // the rig coordinator arms every host first, then all triggers start at this time.
  Status start_take(const std::string& session_id, std::int64_t trigger_start_realtime_ns = 0);
  // Ends the running take on a recorder error or a full disk; returns that error once (OK
  // otherwise, also when no take runs).
  Status poll();
  // Ends the take and returns its report (kNotFound when none runs). A take that ended on an
  // error in poll() is reported here too, with "state": "aborted" and "error".
  Result<nlohmann::ordered_json> stop_take();
  bool recording() const;
  std::string session_id() const;  // of the running or last take ("" before the first)
  // poll() unless another thread holds the host (a take starting or ending, its logs closing):
  // nullopt then, at once. The daemon's main loop uses it, so that the systemd watchdog goes on
  // while a long take's stop runs; `busy_s` says for how long the host has been held.
  // On success also the state recording() and session_id() would give, read under the same lock.
  struct Polled {
    Status status;
    bool recording = false;
    std::string session_id;
  };
  std::optional<Polled> try_poll(double* busy_s);

  // Recovers the sessions a crash left "recording" (found by create(), under the root's lock) as
  // `fvv recover` would: here and now, or with `background` on a thread of the host's own, so
  // that scanning a long take's logs does not hold up the daemon's start (systemd's start
  // timeout would kill it and the next start would begin again). Call once. Meanwhile the
  // status lists them under "recovering" (then "recovered_at_start") and recovering() is true.
  void recover_left_sessions(bool background);
  bool recovering(const std::string& session_id) const;

  // Everything a status page shows: host, state, session, per camera frames / drops / lost /
  // disconnects / measured rate, trigger pulses and jitter, recorder queue, free disk.
  nlohmann::ordered_json status() const;
  // The same as Prometheus text exposition format (docs/captured.md lists the metrics).
  std::string metrics() const;
  // The latest frame of a camera as RGB or mono (kept every 0.5 s while recording); kNotFound
  // for an unknown camera or before its first frame.
  Result<Image> preview(const std::string& camera_id) const;

 private:
  CaptureHost() = default;
  struct Take;
  void on_frame(int camera, const FrameRecordMeta& meta, std::span<const std::uint8_t> pixels);
  nlohmann::ordered_json end_take_locked(const Status& failure);
  Status poll_locked();
  // kOutOfRange when a camera's log would pass the largest file (FAT, RLIMIT_FSIZE) within the
  // next second or so.
  Status check_largest_file_locked() const;

  DaemonConfig config_;
  std::unique_ptr<trigger::Trigger> trigger_;
  std::vector<std::unique_ptr<Camera>> cameras_;
  mutable std::mutex mutex_;
  std::unique_ptr<Take> take_;
  bool preflight_running_ = false;  // under mutex_; no take starts meanwhile
  UniqueFd root_lock_;                       // flock on recording_root/.fvv-captured.lock
  std::vector<std::string> recovered_at_start_;  // sessions a crash had left recording
  std::vector<Session> left_recording_;          // found by create(), until recovered
  std::vector<std::string> recovering_;          // under mutex_: ids not yet recovered
  std::thread recovery_;
  std::atomic<bool> stop_recovery_{false};       // the destructor: no further session
  // When try_poll first found mutex_ held by another thread (its caller's thread only).
  std::optional<std::chrono::steady_clock::time_point> held_since_;
  std::string last_session_;
  std::optional<nlohmann::ordered_json> pending_report_;  // a take that ended in poll()
  struct Preview {
    std::mutex mutex;
    Image image;
    std::int64_t taken_ns = 0;
  };
  std::vector<std::unique_ptr<Preview>> previews_;
  std::int64_t started_ns_ = 0;
};

}  // namespace fvv::daemon
