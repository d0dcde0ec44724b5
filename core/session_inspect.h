// What a session's frame logs hold and how well the take went: per camera frames, trigger
// range, missing trigger indices, frame-interval jitter and damage found by the reader; across
// cameras, the spread of arrival times of one trigger pulse. `fvv inspect` prints it; the capture
// daemon's status page can use it too.
//
// Definitions (all times in milliseconds):
// - A group is the logs of one LogKind (take, background, calibration, silhouettes). Its trigger
//   range runs from the lowest first to the highest last trigger index over its logs.
// - missing: the trigger indices in the group's range that a log has no frame for.
// - Interval statistics use only pairs of successive frames whose trigger indices differ by one,
//   so that a missing frame does not count as jitter. std is the population standard deviation.
//   Device statistics are absent (intervals == 0) when the camera gives no timestamps (all 0).
// - Skew: for each trigger index that two or more logs of the group have, the largest minus the
//   smallest arrival time. Host CLOCK_MONOTONIC when every camera of the group is on one host,
//   CLOCK_REALTIME (which the hosts keep in sync) when they are on several.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/frame_log.h"
#include "core/result.h"
#include "core/session.h"

namespace fvv {

struct IntervalStats {
  std::uint64_t intervals = 0;  // pairs of successive frames used
  double mean_ms = 0.0;
  double std_ms = 0.0;
  double min_ms = 0.0;
  double max_ms = 0.0;
};

// Trigger indices first..last, inclusive.
struct TriggerRange {
  std::uint64_t first = 0;
  std::uint64_t last = 0;
  bool operator==(const TriggerRange&) const = default;
};

struct LogInspection {
  std::string camera_id;
  std::filesystem::path path;
  bool present = false;  // the file exists
  std::string error;     // why it could not be read ("" when it could)
  FrameLogScanReport report;
  std::uint64_t frames = 0;
  std::optional<std::uint64_t> first_trigger;
  std::optional<std::uint64_t> last_trigger;
  std::uint64_t missing_count = 0;
  // The missing indices as ranges, at most InspectOptions::max_missing_ranges of them (the
  // count is always complete).
  std::vector<TriggerRange> missing;
  bool missing_truncated = false;
  std::uint64_t duplicate_triggers = 0;  // frames whose trigger index appeared before
  std::uint64_t backwards_triggers = 0;  // frames whose trigger index is lower than the last one
  IntervalStats host_interval;           // from host_monotonic_ns
  IntervalStats device_interval;         // from device_timestamp_ns
};

struct SkewStats {
  std::string clock;                    // "host_monotonic" or "host_realtime"
  std::uint64_t triggers_compared = 0;  // trigger indices seen by two or more logs
  double mean_ms = 0.0;
  double max_ms = 0.0;
  std::optional<std::uint64_t> worst_trigger;  // where max_ms was seen
};

struct LogGroupInspection {
  LogKind kind = LogKind::kTake;
  std::optional<TriggerRange> trigger_range;
  std::vector<LogInspection> logs;  // one per camera of session.json, in its order
  SkewStats skew;
};

struct SessionInspection {
  std::filesystem::path folder;
  SessionInfo info;
  // The take group always; background, calibration and silhouettes when their folder exists.
  std::vector<LogGroupInspection> groups;
  // .frames files in a log folder that belong to no camera of session.json.
  std::vector<std::filesystem::path> unlisted_logs;

  // False when a camera's take log is missing or unreadable.
  bool all_take_logs_readable() const;
};

struct InspectOptions {
  // Check every record's CRC (reads every log completely); off: index and headers only.
  bool verify_payloads = true;
  std::size_t max_missing_ranges = 1000;
};

// Inspects every log of the session. A missing or unreadable log is reported in its
// LogInspection, not as an error; errors are kIo for a log folder that cannot be listed.
Result<SessionInspection> inspect_session(const Session& session,
                                          const InspectOptions& options = {});

}  // namespace fvv
