#include "core/session_inspect.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <system_error>

namespace fvv {

bool SessionInspection::all_take_logs_readable() const {
  for (const LogGroupInspection& g : groups) {
    if (g.kind != LogKind::kTake) continue;
    for (const LogInspection& l : g.logs) {
      if (!l.present || !l.error.empty()) return false;
    }
  }
  return true;
}

namespace {

// Arrival times of one frame (ns).
struct Stamp {
  std::uint64_t trigger = 0;
  std::int64_t host_monotonic = 0;
  std::int64_t host_realtime = 0;
  std::uint64_t device = 0;
};

// Interval statistics over successive frames one trigger apart; `time` picks the clock (ns).
template <typename Time>
IntervalStats intervals(const std::vector<Stamp>& stamps, Time time) {
  IntervalStats s;
  double sum = 0.0;
  for (std::size_t k = 1; k < stamps.size(); ++k) {
    if (stamps[k].trigger != stamps[k - 1].trigger + 1) continue;
    const double ms = static_cast<double>(time(stamps[k]) - time(stamps[k - 1])) * 1e-6;
    if (s.intervals == 0) {
      s.min_ms = ms;
      s.max_ms = ms;
    }
    s.min_ms = std::min(s.min_ms, ms);
    s.max_ms = std::max(s.max_ms, ms);
    sum += ms;
    ++s.intervals;
  }
  if (s.intervals > 0) {
    const double n = static_cast<double>(s.intervals);
    s.mean_ms = sum / n;
    // Centred second pass: the one-pass formula loses precision for long takes.
    double var = 0.0;
    for (std::size_t k = 1; k < stamps.size(); ++k) {
      if (stamps[k].trigger != stamps[k - 1].trigger + 1) continue;
      const double d =
          static_cast<double>(time(stamps[k]) - time(stamps[k - 1])) * 1e-6 - s.mean_ms;
      var += d * d;
    }
    s.std_ms = std::sqrt(var / n);
  }
  return s;
}

struct OpenedLog {
  LogInspection inspection;
  std::vector<Stamp> stamps;
  std::vector<std::uint64_t> sorted_triggers;  // unique, increasing
};

OpenedLog inspect_log(const Session& session, const SessionCamera& camera, LogKind kind,
                      const InspectOptions& options) {
  OpenedLog out;
  LogInspection& l = out.inspection;
  l.camera_id = camera.id;
  l.path = session.log_path(camera.id, kind).value();
  std::error_code ec;
  l.present = std::filesystem::exists(l.path, ec);
  if (!l.present) {
    l.error = "no frame log";
    return out;
  }
  FrameLogReaderOptions ro;
  ro.verify_payloads = options.verify_payloads;
  auto reader = session.open_log(camera.id, kind, ro);
  if (!reader.ok()) {
    l.error = reader.error().message;
    return out;
  }
  const FrameLogReader& r = **reader;
  l.report = r.report();
  l.frames = r.frame_count();
  out.stamps.reserve(r.frame_count());
  std::set<std::uint64_t> seen;
  for (std::size_t i = 0; i < r.frame_count(); ++i) {
    const FrameRecordMeta& m = r.meta(i);
    if (!out.stamps.empty() && m.trigger_index < out.stamps.back().trigger) ++l.backwards_triggers;
    if (!seen.insert(m.trigger_index).second) ++l.duplicate_triggers;
    out.stamps.push_back(
        {m.trigger_index, m.host_monotonic_ns, m.host_realtime_ns, m.device_timestamp_ns});
  }
  out.sorted_triggers.assign(seen.begin(), seen.end());
  if (!out.sorted_triggers.empty()) {
    l.first_trigger = out.sorted_triggers.front();
    l.last_trigger = out.sorted_triggers.back();
  }
  l.host_interval = intervals(out.stamps, [](const Stamp& s) { return s.host_monotonic; });
  const bool has_device = std::any_of(out.stamps.begin(), out.stamps.end(),
                                      [](const Stamp& s) { return s.device != 0; });
  if (has_device) {
    l.device_interval =
        intervals(out.stamps, [](const Stamp& s) { return static_cast<std::int64_t>(s.device); });
  }
  return out;
}

void find_missing(OpenedLog& log, const TriggerRange& range, std::size_t max_ranges) {
  LogInspection& l = log.inspection;
  const auto add = [&](std::uint64_t first, std::uint64_t last) {
    l.missing_count += last - first + 1;
    if (l.missing.size() < max_ranges) {
      l.missing.push_back({first, last});
    } else {
      l.missing_truncated = true;
    }
  };
  if (log.sorted_triggers.empty()) {
    if (l.present && l.error.empty()) add(range.first, range.last);
    return;
  }
  std::uint64_t expect = range.first;
  for (std::uint64_t t : log.sorted_triggers) {
    if (t > expect) add(expect, t - 1);
    expect = t + 1;
  }
  if (log.sorted_triggers.back() < range.last) add(log.sorted_triggers.back() + 1, range.last);
}

SkewStats skew(const std::vector<OpenedLog>& logs, bool one_host) {
  SkewStats s;
  s.clock = one_host ? "host_monotonic" : "host_realtime";
  // trigger -> (min, max) arrival time and how many logs saw it.
  struct Span {
    std::int64_t lo = 0;
    std::int64_t hi = 0;
    int logs = 0;
  };
  std::map<std::uint64_t, Span> spans;
  for (const OpenedLog& log : logs) {
    std::set<std::uint64_t> used;  // the first frame of a duplicated trigger only
    for (const Stamp& st : log.stamps) {
      if (!used.insert(st.trigger).second) continue;
      const std::int64_t t = one_host ? st.host_monotonic : st.host_realtime;
      Span& sp = spans[st.trigger];
      if (sp.logs == 0) {
        sp.lo = sp.hi = t;
      } else {
        sp.lo = std::min(sp.lo, t);
        sp.hi = std::max(sp.hi, t);
      }
      ++sp.logs;
    }
  }
  double sum = 0.0;
  for (const auto& [trigger, sp] : spans) {
    if (sp.logs < 2) continue;
    const double ms = static_cast<double>(sp.hi - sp.lo) * 1e-6;
    sum += ms;
    if (!s.worst_trigger || ms > s.max_ms) {
      s.max_ms = ms;
      s.worst_trigger = trigger;
    }
    ++s.triggers_compared;
  }
  if (s.triggers_compared > 0) s.mean_ms = sum / static_cast<double>(s.triggers_compared);
  return s;
}

}  // namespace

Result<SessionInspection> inspect_session(const Session& session, const InspectOptions& options) {
  SessionInspection out;
  out.folder = session.folder();
  out.info = session.info();
  const SessionInfo& info = session.info();
  std::set<std::string> host_names;
  for (const SessionCamera& c : info.cameras) {
    if (const SessionHost* h = info.host_of(c.id)) host_names.insert(h->name);
  }
  const bool one_host = host_names.size() <= 1;

  for (LogKind kind : kSessionLogKinds) {
    const std::filesystem::path folder = session.log_folder(kind);
    std::error_code ec;
    if (kind != LogKind::kTake && !std::filesystem::is_directory(folder, ec)) continue;
    // Logs in the folder that no camera owns.
    std::filesystem::directory_iterator it(folder, ec);
    if (ec) {
      return make_error(ErrorCode::kIo, "{}: cannot list the folder: {}", folder.string(),
                        ec.message());
    }
    for (const auto& entry : it) {
      const std::filesystem::path& p = entry.path();
      if (p.extension() == ".frames" && info.find_camera(p.stem().string()) == nullptr) {
        out.unlisted_logs.push_back(p);
      }
    }
    std::vector<OpenedLog> logs;
    for (const SessionCamera& c : info.cameras)
      logs.push_back(inspect_log(session, c, kind, options));

    LogGroupInspection g;
    g.kind = kind;
    for (const OpenedLog& l : logs) {
      if (!l.inspection.first_trigger) continue;
      if (!g.trigger_range) {
        g.trigger_range = TriggerRange{*l.inspection.first_trigger, *l.inspection.last_trigger};
      } else {
        g.trigger_range->first = std::min(g.trigger_range->first, *l.inspection.first_trigger);
        g.trigger_range->last = std::max(g.trigger_range->last, *l.inspection.last_trigger);
      }
    }
    if (g.trigger_range) {
      for (OpenedLog& l : logs) find_missing(l, *g.trigger_range, options.max_missing_ranges);
    }
    g.skew = skew(logs, one_host);
    for (OpenedLog& l : logs) g.logs.push_back(std::move(l.inspection));
    out.groups.push_back(std::move(g));
  }
  std::sort(out.unlisted_logs.begin(), out.unlisted_logs.end());
  return out;
}

}  // namespace fvv
