#include "daemon/rig/coordinator.h"

#include <httplib.h>

#include <algorithm>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <thread>

#include "core/atomic_file.h"
#include "core/clock.h"
#include "core/identifier.h"
#include "core/session.h"
#include "core/session_inspect.h"

namespace fvv::rig {
namespace {

// What a technician checks for a request that got no HTTP answer (httplib's names, "Connection",
// say nothing of where to look).
std::string transport_error(httplib::Error e) {
  switch (e) {
    case httplib::Error::Connection:
      return "cannot connect: is fvv-captured running there (systemctl status fvv-captured), on the "
             "address and port the rig file names ([api] bind and port in its config)?";
    case httplib::Error::ConnectionTimeout:
      return "no connection within the timeout: the host is down or unreachable (cable, address, a firewall)";
    case httplib::Error::Read:
      return "no answer (the connection broke or the read timed out: the host busy or gone)";
    case httplib::Error::Write:
      return "the request could not be sent (the connection broke)";
    default:
      return httplib::to_string(e);
  }
}

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

// One host's control API.
class HostClient {
 public:
  HostClient(const RigConfig::Host& host, const Options& o) : host_(host), o_(o) {
    if (!host.token_file.empty()) {
      // The same rules as fvv-captured's api.token_file: mode 0600, not empty.
      auto t = read_secret_file(host.token_file, "token_file");
      if (t.ok()) {
        token_ = std::move(*t);
      } else {
        token_error_ = t.error().message;
        token_error_code_ = t.error().code;
      }
    }
  }

  const std::string& name() const { return host_.name; }

  Result<nlohmann::json> get(const std::string& path, int attempts = 0) const {
    return request("GET", path, "", attempts > 0 ? attempts : o_.attempts);
  }
  // Not retried: a take must not be started twice. An HTTP error's JSON body goes to
  // *error_body (a refused preflight's report of every check).
  Result<nlohmann::json> post(const std::string& path, const json& body, json* error_body = nullptr) const {
    return request("POST", path, body.dump(), 1, error_body);
  }

  // The file `remote` (a path in the session) into `local`, continuing a partial file, then
  // checked against `crc` and `size`.
  Status download(const std::string& session, const std::string& remote, const fs::path& local,
                  std::uint64_t size, std::uint32_t crc) const {
    std::error_code ec;
    fs::create_directories(local.parent_path(), ec);
    for (int attempt = 0; attempt < 2; ++attempt) {
      std::uint64_t have = fs::exists(local, ec) ? fs::file_size(local, ec) : 0;
      if (have > size) {
        fs::remove(local, ec);
        have = 0;
      }
      if (size == 0) {  // an empty file (a log a crash left before its header) is copied too
        std::ofstream touch(local, std::ios::binary | std::ios::trunc);
        if (!touch) {
          return make_error(ErrorCode::kIo, "{}: cannot create: {}", local.string(), std::strerror(errno));
        }
      }
      if (have < size) {
        auto c = client();
        std::ofstream out(local, std::ios::binary | std::ios::app);
        httplib::Headers headers;
        if (have > 0) headers.insert({"Range", fmt::format("bytes={}-", have)});
        std::uint64_t got = 0;
        int status = 0;
        std::string refusal;  // an error answer's body: its reason, never written into the file
        auto res = c->Get(("/v1/sessions/" + session + "/files/" + remote).c_str(), headers,
                          [&](const httplib::Response& r) {
                            status = r.status;
                            return true;
                          },
                          [&](const char* data, size_t n) {
                            if (status != 200 && status != 206) {
                              refusal.append(data, std::min<size_t>(n, 4096 - std::min<size_t>(refusal.size(), 4096)));
                              return true;
                            }
                            out.write(data, static_cast<std::streamsize>(n));
                            got += n;
                            return static_cast<bool>(out);
                          });
        out.close();
        if (!res) {
          return make_error(ErrorCode::kTimeout, "host '{}': {}: {} (run collect again to resume)",
                            host_.name, remote, transport_error(res.error()));
        }
        if (res->status != 200 && res->status != 206) {
          const auto doc = nlohmann::json::parse(refusal, nullptr, false);
          const std::string why = doc.is_object() && doc.contains("error") && doc["error"].is_string()
                                      ? doc["error"].get<std::string>()
                                      : refusal.substr(0, 200);
          return make_error(res->status == 409 ? ErrorCode::kBusy : ErrorCode::kIo,
                            "host '{}': {}: HTTP {}: {}", host_.name, remote, res->status, why);
        }
        if (res->status == 200 && have > 0) {
          // The host ignored the Range: the file was appended to itself; start over.
          fs::remove(local, ec);
          continue;
        }
      }
      FVV_ASSIGN_OR_RETURN(const std::uint32_t mine, file_crc32c(local));
      if (fs::file_size(local, ec) == size && mine == crc) return {};
      fs::remove(local, ec);  // damaged: once more from the start
    }
    return make_error(ErrorCode::kCorrupt, "host '{}': {}: the copy does not match the host's CRC-32C",
                      host_.name, remote);
  }

 private:
  std::unique_ptr<httplib::Client> client() const {
    auto c = std::make_unique<httplib::Client>(host_.address, host_.port);
    const auto secs = [](double s) { return std::chrono::microseconds(static_cast<long>(s * 1e6)); };
    c->set_connection_timeout(secs(o_.connect_timeout_s));
    c->set_read_timeout(secs(o_.read_timeout_s));
    c->set_write_timeout(secs(o_.read_timeout_s));
    if (!token_.empty()) c->set_bearer_token_auth(token_.c_str());
    return c;
  }

  Result<nlohmann::json> request(const char* method, const std::string& path, const std::string& body,
                                 int attempts, json* error_body = nullptr) const {
    if (!token_error_.empty()) {
      return make_error(token_error_code_, "host '{}': {}", host_.name, token_error_);
    }
    std::string last;
    for (int a = 0; a < attempts; ++a) {
      if (a > 0) std::this_thread::sleep_for(std::chrono::milliseconds(250 << (a - 1)));
      auto c = client();
      auto res = std::string(method) == "GET" ? c->Get(path.c_str())
                                              : c->Post(path.c_str(), body, "application/json");
      if (!res) {
        last = transport_error(res.error());
        continue;
      }
      nlohmann::json doc;
      try {
        doc = nlohmann::json::parse(res->body);
      } catch (const nlohmann::json::exception&) {
        doc = nlohmann::json::object();
      }
      if (res->status >= 400) {
        const std::string why = doc.is_object() && doc.contains("error") && doc["error"].is_string()
                                    ? doc["error"].get<std::string>()
                                    : res->body.substr(0, 200);
        if (error_body) *error_body = doc;
        return make_error(res->status == 412 ? ErrorCode::kUnsupported
                          : res->status == 409 ? ErrorCode::kBusy
                          : res->status == 404 ? ErrorCode::kNotFound
                                               : ErrorCode::kIo,
                          "host '{}' ({}:{}): {} {}: HTTP {}: {}", host_.name, host_.address,
                          host_.port, method, path, res->status, why);
      }
      return doc;
    }
    return make_error(ErrorCode::kTimeout, "host '{}' ({}:{}): {} {}: {} ({} tries)", host_.name,
                      host_.address, host_.port, method, path, last, attempts);
  }

  const RigConfig::Host& host_;
  const Options o_;
  std::string token_, token_error_;
  ErrorCode token_error_code_ = ErrorCode::kNotFound;
};

// Runs fn(host) for every host at once; results by host name, in the rig's order.
template <typename Fn>
std::vector<std::pair<std::string, json>> each_host(const RigConfig& rig, const Options& o, Fn fn) {
  std::vector<std::pair<std::string, json>> results(rig.hosts.size());
  std::vector<std::thread> threads;
  for (std::size_t i = 0; i < rig.hosts.size(); ++i) {
    threads.emplace_back([&, i] {
      HostClient c(rig.hosts[i], o);
      // A host's answer of the wrong shape (a field of another type, a listing without its
      // files) fails that host, not the command.
      json r;
      try {
        r = fn(c);
      } catch (const std::exception& e) {
        r = {{"ok", false},
             {"reachable", false},
             {"error", fmt::format("host '{}': an answer fvv cannot read: {}", c.name(), e.what())}};
      }
      results[i] = {rig.hosts[i].name, std::move(r)};
    });
  }
  for (auto& t : threads) t.join();
  return results;
}

json failure(const Error& e) { return {{"ok", false}, {"error", e.message}}; }

// False (with the error in *out) for a session id that is not an identifier.
bool valid_session(const std::string& session, json* out) {
  if (auto st = check_identifier("session id", session); !st.ok()) {
    (*out)["ok"] = false;
    (*out)["error"] = st.error().message;
    return false;
  }
  return true;
}

}  // namespace

json status(const RigConfig& rig, const Options& o) {
  json out;
  out["rig"] = rig.name;
  out["hosts"] = json::object();
  bool all = true;
  for (auto& [name, r] : each_host(rig, o, [&](const HostClient& c) -> json {
         const std::int64_t t0 = realtime_ns();
         auto s = c.get("/v1/status");
         const std::int64_t t1 = realtime_ns();
         if (!s.ok()) return {{"reachable", false}, {"error", s.error().message}};
         json j = *s;
         j["reachable"] = true;
         if (s->contains("realtime_ns")) {
           const double offset = ((*s)["realtime_ns"].get<std::int64_t>() - (t0 + t1) / 2) / 1e6;
           j["clock_offset_ms"] = offset;
           j["round_trip_ms"] = (t1 - t0) / 1e6;
           // The estimate is good to half the round trip; warn only beyond that.
           j["clock_warning"] = std::abs(offset) - (t1 - t0) / 2e6 > rig.clock_offset_warn_ms;
         }
         return j;
       })) {
    all &= r["reachable"].get<bool>();
    out["hosts"][name] = r;
  }
  out["all_reachable"] = all;
  return out;
}

json record(const RigConfig& rig, const std::string& session, double seconds, const Options& o,
            const std::function<void(const std::string&)>& progress) {
  auto say = [&](const std::string& s) {
    if (progress) progress(s);
  };
  json out;
  out["session"] = session;
  if (!valid_session(session, &out)) return out;
  // 1. Preflight everywhere; nothing is armed unless every host passes.
  say("preflight on " + std::to_string(rig.hosts.size()) + " hosts");
  std::vector<std::string> refused;
  json pre = json::object();
  for (auto& [name, r] : each_host(rig, o, [&](const HostClient& c) -> json {
         json refused_report;
         auto p = c.post("/v1/preflight", {{"seconds", seconds > 0 ? seconds : 600.0}}, &refused_report);
         if (!p.ok()) {
           json f = failure(p.error());
           // A host that ran the checks and refused: its report of every check, as a passing
           // host's (without the error, which is the host's "error" already).
           if (refused_report.is_object() && !refused_report.empty()) {
             refused_report.erase("error");
             if (!refused_report.empty()) f["checks"] = std::move(refused_report);
           }
           return f;
         }
         return {{"ok", true}, {"checks", *p}};
       })) {
    if (!r["ok"].get<bool>()) refused.push_back(name);
    pre[name] = r;
  }
  out["preflight"] = pre;
  if (!refused.empty()) {
    out["ok"] = false;
    out["stage"] = "preflight";
    std::string names;
    for (const auto& n : refused) names += (names.empty() ? "" : ", ") + n;
    out["error"] = "preflight failed on " + names + "; nothing was armed";
    return out;
  }
  // 2. Arm every host with one trigger start time, far enough ahead for all of them.
  const std::int64_t start = realtime_ns() + 1'500'000'000LL;
  say("arming every host; the first pulse is in 1.5 s");
  std::vector<std::string> failed;
  json armed = json::object();
  for (auto& [name, r] : each_host(rig, o, [&](const HostClient& c) -> json {
         auto t = c.post("/v1/takes", {{"session", session}, {"trigger_start_realtime_ns", start}});
         if (!t.ok()) return failure(t.error());
         return {{"ok", true}};
       })) {
    if (!r["ok"].get<bool>()) failed.push_back(name);
    armed[name] = r;
  }
  out["armed"] = armed;
  if (!failed.empty()) {
    // Unwind: a take with a host that never started is no take.
    (void)stop(rig, o);
    out["ok"] = false;
    out["stage"] = "arm";
    out["error"] = "arming failed on " + failed.front() + (failed.size() > 1 ? " and others" : "") +
                   "; the hosts that had started were stopped";
    return out;
  }
  if (seconds <= 0) {
    out["ok"] = true;
    out["recording"] = true;
    return out;
  }
  // 3. Watch: a host that stops answering is reported and left behind.
  Options quick = o;
  quick.connect_timeout_s = 1.0;
  quick.read_timeout_s = 2.0;
  quick.attempts = 1;
  std::map<std::string, int> misses;
  std::map<std::string, std::string> lost;
  const std::int64_t end = start + static_cast<std::int64_t>(seconds * 1e9);
  while (realtime_ns() < end) {
    std::this_thread::sleep_for(std::chrono::nanoseconds(std::clamp<std::int64_t>(end - realtime_ns(), 0, 1'000'000'000)));
    for (auto& [name, r] : each_host(rig, quick, [&](const HostClient& c) -> json {
           auto s = c.get("/v1/status", 1);
           if (!s.ok()) return failure(s.error());
           return {{"ok", true}, {"state", (*s)["state"]}};
         })) {
      if (lost.count(name)) continue;
      const bool fine = r["ok"].get<bool>() && r["state"] == "recording";
      misses[name] = fine ? 0 : misses[name] + 1;
      if (misses[name] >= 2) {
        lost[name] = r.contains("error") ? r["error"].get<std::string>() : "the host stopped recording";
        say("host " + name + " FAILED mid-take: " + lost[name]);
      }
    }
    say(fmt::format("recording {:.0f}/{:g} s, {} of {} hosts fine",
                    std::max(0.0, (realtime_ns() - start) / 1e9), seconds, rig.hosts.size() - lost.size(),
                    rig.hosts.size()));
  }
  json stopped = stop(rig, quick);
  out["hosts"] = stopped["hosts"];
  json failed_hosts = json::array();
  for (auto& [name, r] : out["hosts"].items()) {
    if (lost.count(name)) {
      r["ok"] = false;
      r["error"] = lost[name];
    }
    if (!r["ok"].get<bool>()) failed_hosts.push_back(name);
  }
  out["failed_hosts"] = failed_hosts;
  out["ok"] = failed_hosts.empty();
  return out;
}

json stop(const RigConfig& rig, const Options& o) {
  json out;
  out["hosts"] = json::object();
  bool all = true;
  for (auto& [name, r] : each_host(rig, o, [&](const HostClient& c) -> json {
         auto rep = c.post("/v1/takes/stop", json::object());
         if (!rep.ok()) return failure(rep.error());
         json j = {{"ok", (*rep).value("state", "") == "complete"}, {"report", *rep}};
         if (rep->contains("error")) j["error"] = (*rep)["error"];
         return j;
       })) {
    all &= r["ok"].get<bool>();
    out["hosts"][name] = r;
  }
  out["ok"] = all;
  return out;
}

json collect(const RigConfig& rig, const std::string& session, const fs::path& out_root,
             const Options& o, const std::function<void(const std::string&)>& progress) {
  json out;
  out["session"] = session;
  if (!valid_session(session, &out)) return out;
  const fs::path folder = out_root / session;
  std::error_code ec;
  fs::create_directories(folder / "hosts", ec);
  if (ec) {
    out["ok"] = false;
    out["error"] = fmt::format("{}: cannot create: {}", (folder / "hosts").string(), ec.message());
    return out;
  }
  std::mutex say_mutex;
  auto say = [&](const std::string& s) {
    std::lock_guard lock(say_mutex);
    if (progress) progress(s);
  };
  json hosts = json::object();
  // Which host delivers each file of the rig's session: two hosts listing the same file (two
  // hosts configured with one camera id) would overwrite each other's recording.
  std::map<std::string, std::string> owner;
  std::mutex owner_mutex;
  for (auto& [name, r] : each_host(rig, o, [&](const HostClient& c) -> json {
         auto listing = c.get("/v1/sessions/" + session + "?crc32c=1");
         if (!listing.ok()) return failure(listing.error());
         std::uint64_t bytes = 0;
         int files = 0;
         // A file that fails to download does not stop the others (one bad file must not leave
         // the host's intact logs behind); the first failure is the host's error.
         std::optional<Error> first_failure;
         int failed_files = 0;
         for (const auto& f : listing->at("files")) {
           const std::string path = f.at("path").get<std::string>();
           // A listed path is written below the rig's session folder: only paths the daemon
           // itself serves (identifiers, no "..", not absolute), and not the folder where the
           // hosts' own session.json files go.
           auto rel = session_relative_path(path);
           if (!rel.ok() || path.rfind("hosts/", 0) == 0) {
             return failure(make_error(ErrorCode::kCorrupt, "host '{}': lists a file '{}' that is not a session file{}; nothing of it was written",
                                       c.name(), path, rel.ok() ? "" : " (" + rel.error().message + ")"));
           }
           if (path != "session.json") {
             std::lock_guard lock(owner_mutex);
             auto [it, fresh] = owner.emplace(path, c.name());
             if (!fresh && it->second != c.name()) {
               return failure(make_error(ErrorCode::kInvalidArgument,
                                         "host '{}': lists {}, which host '{}' delivers too (one camera id on two hosts?); "
                                         "the second copy was not written",
                                         c.name(), path, it->second));
             }
           }
           const fs::path local = path == "session.json" ? folder / "hosts" / c.name() / "session.json"
                                                         : folder / *rel;
           if (!f.contains("crc32c")) return failure(make_error(ErrorCode::kIo, "host '{}': no checksum for {}", c.name(), path));
           auto st = c.download(session, path, local, f["bytes"].get<std::uint64_t>(), f["crc32c"].get<std::uint32_t>());
           if (!st.ok()) {
             if (!first_failure) first_failure = st.error();
             ++failed_files;
             say(fmt::format("{}: {} FAILED: {}", c.name(), path, st.error().message));
             if (st.error().code == ErrorCode::kTimeout) break;  // the host is gone: not one timeout per file
             continue;
           }
           bytes += f["bytes"].get<std::uint64_t>();
           ++files;
           say(fmt::format("{}: {} ({:.1f} MB)", c.name(), path, f["bytes"].get<double>() / 1e6));
         }
         if (first_failure) {
           return failure(failed_files == 1 ? *first_failure
                                            : first_failure->with_context(fmt::format("{} files failed, the first", failed_files)));
         }
         return {{"ok", true}, {"files", files}, {"bytes", bytes},
                 {"state", (*listing)["session"].value("state", "")}};
       })) {
    hosts[name] = r;
  }
  out["hosts"] = hosts;
  // One session.json for the rig, from the hosts' own.
  SessionInfo merged;
  merged.id = session;
  merged.rig = rig.name;
  merged.state = SessionState::kComplete;
  json failed_hosts = json::array();
  for (const auto& h : rig.hosts) {
    const json& r = hosts[h.name];
    auto host_session = Session::open(folder / "hosts" / h.name);
    if (!r["ok"].get<bool>() || !host_session.ok() || r["state"] != "complete") {
      failed_hosts.push_back(h.name);
      merged.state = SessionState::kAborted;
    }
    if (!host_session.ok()) {
      // Its cameras as the rig file names them, with nothing recorded.
      merged.hosts.push_back({h.name, h.cameras});
      continue;
    }
    const SessionInfo& hi = host_session->info();
    merged.hosts.push_back({h.name, hi.hosts.empty() ? h.cameras : hi.hosts.front().cameras});
    for (const auto& cam : hi.cameras) merged.cameras.push_back(cam);
    for (const auto& [id, counts] : hi.counts.cameras) merged.counts.cameras[id] = counts;
    merged.counts.triggers = std::max(merged.counts.triggers, hi.counts.triggers);
    if (h.name == rig.trigger_host || merged.trigger.backend.empty()) merged.trigger = hi.trigger;
  }
  // A host that delivered nothing has no cameras in the session (session.json lists only cameras
  // with a description); rig_report.json names it.
  for (auto& h : merged.hosts) {
    std::vector<std::string> known;
    for (const auto& id : h.cameras) {
      if (merged.find_camera(id)) known.push_back(id);
    }
    h.cameras = known;
  }
  std::erase_if(merged.hosts, [](const SessionHost& h) { return h.cameras.empty(); });
  out["failed_hosts"] = failed_hosts;
  json missing = json::object();
  if (!merged.cameras.empty()) {
    if (auto st = write_session_json(merged, folder / "session.json"); !st.ok()) {
      out["error"] = st.error().message;
    }
    auto opened = Session::open(folder);
    if (opened.ok()) {
      auto ins = inspect_session(*opened);
      if (ins.ok()) {
        for (const auto& g : ins->groups) {
          for (const auto& l : g.logs) {
            json ranges = json::array();
            for (const auto& m : l.missing) ranges.push_back({m.first, m.last});
            if (!l.present) {
              missing[l.camera_id] = "no log";
            } else if (!l.error.empty()) {  // collected, but unreadable: not a complete take
              missing[l.camera_id] = "unreadable: " + l.error;
            } else if (!ranges.empty()) {
              missing[l.camera_id] = ranges;
            }
          }
          break;  // the take logs
        }
      }
    }
  }
  out["missing"] = missing;
  out["folder"] = folder.string();
  out["state"] = std::string(to_string(merged.state));
  out["ok"] = failed_hosts.empty() && missing.empty();
  (void)write_file_atomically(folder / "rig_report.json", out.dump(2) + "\n");
  return out;
}

}  // namespace fvv::rig
