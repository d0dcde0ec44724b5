// The rig coordinator (`fvv rig status|record|stop|collect --rig RIG.toml`): many recording PCs
// made one instrument through their fvv-captured control APIs (docs/rig.md).
//
// Every operation talks to all hosts at once (a thread per host) with timeouts and retries, so
// an unreachable, slow or failing host is reported by name and never holds up the others.
#pragma once

#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/result.h"
#include "core/rig_config.h"

namespace fvv::rig {

struct Options {
  double connect_timeout_s = 2.0;
  double read_timeout_s = 10.0;
  int attempts = 3;  // tries of an idempotent request (backoff 0.25 s, 0.5 s, ...)
};

// Every host's /v1/status, with "reachable", "error" and the clock offset against this machine
// ("clock_offset_ms", "clock_warning" above the rig's clock_offset_warn_ms).
nlohmann::ordered_json status(const RigConfig& rig, const Options& o = {});

// A take on every host: the preflight everywhere (any failure: nothing is armed, the reasons are
// returned by host), then every host armed with one trigger start time, so that every camera's
// first frame is pulse 0. With seconds > 0 the take is watched and stopped after that long
// (a host that fails meanwhile is reported and the others go on), and the per-host reports are
// returned; with 0 it returns once every host records. kUnavailable-like errors are reported in
// the result ("ok": false) rather than returned.
nlohmann::ordered_json record(const RigConfig& rig, const std::string& session, double seconds,
                              const Options& o = {},
                              const std::function<void(const std::string&)>& progress = {});

// Stops the take on every host; their reports.
nlohmann::ordered_json stop(const RigConfig& rig, const Options& o = {});

// Pulls every host's part of `session` into `out_root`/SESSION (resumable: a partial file is
// continued with a Range request; every file checked against the host's CRC-32C), writes one
// session.json for the whole rig (state "aborted" when a host is missing or failed: see
// rig_report.json), and inspects it: every camera's missing pulse indices.
nlohmann::ordered_json collect(const RigConfig& rig, const std::string& session,
                               const std::filesystem::path& out_root, const Options& o = {},
                               const std::function<void(const std::string&)>& progress = {});

}  // namespace fvv::rig
