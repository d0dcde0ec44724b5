#include "processor/process_state.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <optional>
#include <utility>

#include <fmt/format.h>

#include "core/atomic_file.h"
#include "core/clock.h"

namespace fvv::cli {

namespace fs = std::filesystem;

std::vector<std::string> stage_inputs(const std::string& stage) {
  // A `fvv track` by hand left the texture package of the poses before it, and process said
  // every stage was done; a calibration take shot again left the old calibration.json; a take
  // processed while still marked recording, then recovered, kept the results of its cut logs.
  if (stage == "calibrate") return {"calibration/"};
  if (stage == "silhouettes") return {"calibration.json", "background/", "*.frames"};
  if (stage == "track") return {"calibration.json", "silhouettes/", "init.json"};
  if (stage == "texture") return {"calibration.json", "silhouettes/", "poses.jsonl", "shape.json", "*.frames"};
  return {};
}

// FNV-1a (64 bits) of a file's bytes, as 16 hex digits. Not its CRC-32C: a frame log is a chain
// of blocks that each end with their own CRC-32C, and the CRC of such a chain depends only on the
// blocks' lengths (each block brings the register to the same residue), so two silhouette
// stages' logs of one take have the same CRC whatever their masks. FNV-1a is not linear.
std::optional<std::string> file_fnv1a64(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::vector<char> buf(1 << 20);
  std::uint64_t h = 14695981039346656037ull;
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    for (std::streamsize i = 0; i < in.gcount(); ++i) {
      h = (h ^ static_cast<unsigned char>(buf[static_cast<std::size_t>(i)])) * 1099511628211ull;
    }
  }
  if (in.bad()) return std::nullopt;
  return fmt::format("{:016x}", h);
}

nlohmann::ordered_json stage_fingerprint(const fs::path& session, const std::string& stage) {
  nlohmann::ordered_json out = nlohmann::ordered_json::object();
  auto add = [&](const fs::path& p, const std::string& name) {
    std::error_code ec;
    const auto size = fs::file_size(p, ec);
    if (ec) return;
    const auto t = fs::last_write_time(p, ec);
    if (ec) return;
    nlohmann::ordered_json f = {{"bytes", size}, {"mtime", t.time_since_epoch().count()}};
    if (size <= (16u << 20)) {
      if (auto hash = file_fnv1a64(p)) f["fnv1a64"] = *hash;
    }
    out[name] = std::move(f);
  };
  for (const std::string& input : stage_inputs(stage)) {
    if (input == "*.frames") {  // the take: the camera logs in the session's own folder
      std::vector<std::string> names;
      std::error_code ec;
      for (const auto& e : fs::directory_iterator(session, ec)) {
        const std::string n = e.path().filename().string();
        if (e.is_regular_file(ec) && n.ends_with(".frames") && !n.starts_with(".")) names.push_back(n);
      }
      std::sort(names.begin(), names.end());
      for (const auto& n : names) add(session / n, n);
    } else if (input.ends_with('/')) {
      std::vector<std::string> names;
      std::error_code ec;
      for (const auto& e : fs::directory_iterator(session / input, ec)) {
        // Not a temporary (".cam0.frames.attach" of an interrupted attach): no stage reads those.
        const std::string n = e.path().filename().string();
        if (e.is_regular_file(ec) && !n.starts_with(".")) names.push_back(n);
      }
      std::sort(names.begin(), names.end());
      for (const auto& n : names) add(session / input / n, input + n);
    } else {
      add(session / input, input);
    }
  }
  return out;
}

std::vector<std::string> changed_stage_inputs(const nlohmann::ordered_json& entry, const nlohmann::ordered_json& now) {
  if (!entry.contains("inputs") || !entry["inputs"].is_object()) return {};
  // An entry of fvv before 2026-12-25 (no "inputs_version") recorded fewer inputs (none for
  // calibrate, not the take for silhouettes and texture): only those it recorded are compared,
  // or every session it processed would run every stage again after an upgrade.
  const bool old = !entry.contains("inputs_version");
  std::vector<std::string> changed;
  auto note = [&](const std::string& name) {
    if (std::find(changed.begin(), changed.end(), name) == changed.end()) changed.push_back(name);
  };
  for (const auto& [name, was] : entry["inputs"].items()) {
    if (!now.contains(name) || !was.is_object()) {
      note(name);
      continue;
    }
    const auto& is = now[name];
    auto same_key = [&](const char* key) { return is.contains(key) && was.contains(key) && is[key] == was[key]; };
    // A touched but unchanged file (a copy that did not keep the times) is the same; an entry
    // of fvv before 2026-12-25 has a "crc32c" instead, which is not compared (see above).
    const bool same = same_key("bytes") && (same_key("mtime") || same_key("fnv1a64"));
    if (!same) note(name);
  }
  for (const auto& [name, is] : now.items()) {
    if (!old && !entry["inputs"].contains(name)) note(name);
  }
  // "silhouettes/ (8 files)" rather than every camera's log by name; the take's own logs too.
  auto group = [](const std::string& name) {
    const size_t slash = name.find('/');
    if (slash != std::string::npos) return name.substr(0, slash + 1);
    return name.ends_with(".frames") ? std::string("the take's logs") : std::string();
  };
  std::vector<std::string> out;
  for (size_t i = 0; i < changed.size(); ++i) {
    const std::string g = group(changed[i]);
    size_t n = 1;
    while (!g.empty() && i + n < changed.size() && group(changed[i + n]) == g) ++n;
    out.push_back(n > 2 ? fmt::format("{} ({} files)", g, n) : changed[i]);
    if (n > 2) {
      i += n - 1;
    } else {
      for (size_t k = 1; k < n; ++k) out.push_back(changed[i + k]);
      i += n - 1;
    }
  }
  return out;
}

std::string join_inputs(const std::vector<std::string>& changed) {
  std::string s;
  for (const auto& c : changed) s += (s.empty() ? "" : ", ") + c;
  return s;
}

nlohmann::ordered_json read_process_state(const fs::path& path, const char* who) {
  std::ifstream in(path);
  if (!in) return nlohmann::ordered_json::object();
  auto j = nlohmann::ordered_json::parse(in, nullptr, false);
  auto warn = [&](const std::string& what) {
    std::fprintf(stderr, "%s: warning: %s: %s; those stages run again\n", who, path.c_str(), what.c_str());
  };
  if (!j.is_object()) {
    warn("not a JSON object");
    return nlohmann::ordered_json::object();
  }
  if (j.contains("stages") && !j["stages"].is_object()) {
    warn("\"stages\" is not an object");
    j.erase("stages");
  } else if (j.contains("stages")) {
    std::vector<std::string> bad;
    for (const auto& [name, entry] : j["stages"].items()) {
      if (!entry.is_object() || !entry.contains("state") || !entry["state"].is_string()) bad.push_back(name);
    }
    for (const auto& name : bad) {
      warn(fmt::format("stage \"{}\" has no state", name));
      j["stages"].erase(name);
    }
  }
  return j;
}

std::string shell_quote(const std::string& word) {
  const bool plain = !word.empty() && std::all_of(word.begin(), word.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) || std::strchr("_@%+=:,./-", c) != nullptr;
  });
  if (plain) return word;
  std::string out = "'";
  for (char c : word) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

std::string hand_run_command(const nlohmann::ordered_json& entry) {
  if (!entry.contains("by_hand") || !entry.contains("args") || !entry["args"].is_array()) return {};
  std::string cmd = "fvv";
  for (const auto& w : entry["args"]) cmd += " " + shell_quote(w.is_string() ? w.get<std::string>() : w.dump());
  return cmd;
}

std::optional<long> session_lock_holder(const fs::path& session) {
  struct stat st {};
  if (::stat((session / kProcessLockName).c_str(), &st) != 0) return std::nullopt;
  // /proc/locks: "1: FLOCK  ADVISORY  WRITE 4242 08:01:1234567 0 EOF" (the device's major and
  // minor in hex). Read, never taken: a probe that took the lock for a moment could make a
  // `fvv process` starting just then refuse the session as busy.
  std::ifstream in("/proc/locks");
  for (std::string line; std::getline(in, line);) {
    char type[16] = {}, kind[16] = {}, mode[16] = {};
    long pid = 0;
    unsigned major = 0, minor = 0;
    unsigned long long inode = 0;
    if (std::sscanf(line.c_str(), "%*d: %15s %15s %15s %ld %x:%x:%llu", type, kind, mode, &pid, &major, &minor,
                    &inode) != 7) {
      continue;
    }
    // The inode alone: some file systems (btrfs) report another device there than stat() does.
    // Then the holder is asked whether it has the file open, where its fds can be read.
    if (std::strcmp(type, "FLOCK") != 0 || inode != st.st_ino) continue;
    if (major == ::major(st.st_dev) && minor == ::minor(st.st_dev)) return pid;
    std::error_code ec;
    const fs::path fds = fs::path("/proc") / std::to_string(pid) / "fd";
    bool readable = false;
    for (const auto& fd : fs::directory_iterator(fds, ec)) {
      readable = true;
      std::error_code lec;
      if (fs::equivalent(fs::read_symlink(fd.path(), lec), session / kProcessLockName, lec)) return pid;
    }
    if (!readable) return pid;  // cannot tell: the inode matched
  }
  return std::nullopt;
}

nlohmann::ordered_json processing_status(const fs::path& session) {
  const nlohmann::ordered_json state = read_process_state(session / "process.json", "fvv inspect");
  nlohmann::ordered_json out = nlohmann::ordered_json::array();
  for (const char* stage : {"calibrate", "silhouettes", "track", "texture"}) {
    nlohmann::ordered_json s = {{"stage", stage}, {"state", "not run"}};
    if (state.contains("stages") && state["stages"].contains(stage)) {
      const auto& entry = state["stages"][stage];
      s["state"] = entry["state"];
      for (const char* key : {"by_hand", "args"}) {
        if (entry.contains(key)) s[key] = entry[key];
      }
      // A run that was killed or failed half way stays `running` in process.json; the session's
      // lock (held by every run for its whole length) tells it from one running now.
      if (entry["state"] == "running") {
        // The run that wrote the entry (its pid, where recorded), not another one holding the lock now.
        const auto holder = session_lock_holder(session);
        const bool same = holder && (!entry.contains("pid") || !entry["pid"].is_number_integer() ||
                                     entry["pid"].get<long>() == *holder);
        s["live"] = same;
        if (same) s["pid"] = *holder;
      }
      if (entry["state"] == "done") {
        const auto changed = changed_stage_inputs(entry, stage_fingerprint(session, stage));
        if (!changed.empty()) s["changed"] = changed;
      }
    }
    out.push_back(std::move(s));
  }
  return out;
}

ProcessLock::ProcessLock(const fs::path& session) : path_(session / kProcessLockName) {
  // The holder removes the file at its end: a run that opened it just before and locks it after
  // would hold a removed file while the next one makes and locks a new one. So the lock counts
  // only when the file locked is still the one at the path; else it is tried again.
  for (int attempt = 0; attempt < 8; ++attempt) {
    fd_ = ::open(path_.c_str(), O_RDWR | O_CLOEXEC | O_CREAT, 0644);
    if (fd_ < 0) return;  // a session it cannot write (read-only): not busy
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      ::close(fd_);
      fd_ = -1;
      busy_ = true;
      return;
    }
    struct stat held {}, named {};
    if (::fstat(fd_, &held) == 0 && ::stat(path_.c_str(), &named) == 0 && held.st_ino == named.st_ino &&
        held.st_dev == named.st_dev) {
      return;
    }
    ::close(fd_);
    fd_ = -1;
  }
  busy_ = true;  // removed under it every time: other runs are starting and ending on it
}

ProcessLock::~ProcessLock() {
  if (fd_ < 0) return;
  // Removed while still held: no one waits for it (every holder takes it without waiting), and
  // a session is left as it was.
  std::error_code ec;
  fs::remove(path_, ec);
  ::close(fd_);
}

namespace {

// The command line this process was started with, without the program: ["track", "S", ...].
std::vector<std::string> own_arguments() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::vector<std::string> args;
  for (std::string a; std::getline(in, a, '\0');) args.push_back(a);
  if (!args.empty()) args.erase(args.begin());
  return args;
}

}  // namespace

HandRunRecord::HandRunRecord(fs::path session, std::string stage, std::string who, HandRun how)
    : session_(std::move(session)), stage_(std::move(stage)), who_(std::move(who)), how_(how) {
  // A stage that `fvv process` runs: process records it (and holds the lock).
  if (how_ == HandRun::kElsewhere || std::getenv(kProcessStageEnv) != nullptr) return;
  lock_ = std::make_unique<ProcessLock>(session_);
  if (lock_->busy()) return;
  inputs_ = stage_fingerprint(session_, stage_);
  started_realtime_ns_ = realtime_ns();
  t0_ = std::chrono::steady_clock::now();
  args_ = own_arguments();
  active_ = true;
  // Until it is done the stage is not: a run that dies half way (Ctrl-C, a camera that fails)
  // leaves outputs half rewritten, and the next `fvv process` must run the stage again; so must
  // it after a run that is not process's (kInvalidate) wrote the outputs.
  write({{"state", "running"}, {"started_realtime_ns", started_realtime_ns_}, {"pid", static_cast<long>(::getpid())},
         {"by_hand", who_}, {"args", args_}});
}

Error HandRunRecord::busy_error() const {
  return make_error(ErrorCode::kBusy, "{}: `fvv process` or another stage run by hand is running on {}: wait for it to end "
                    "(`fvv inspect {}` shows the stages), or write elsewhere with --out",
                    who_, session_.string(), session_.string());
}

void HandRunRecord::done(const nlohmann::ordered_json& extra) const {
  if (!active_ || how_ != HandRun::kRecord) return;
  nlohmann::ordered_json entry = {
      {"state", "done"},
      {"started_realtime_ns", started_realtime_ns_},
      {"inputs", inputs_},
      {"inputs_version", kInputsVersion},
      {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count()},
      {"exit_code", 0},
      {"by_hand", who_},
      {"args", args_}};
  for (const auto& [key, value] : extra.items()) entry[key] = value;
  write(entry);
}

void HandRunRecord::write(const nlohmann::ordered_json& entry) const {
  const fs::path path = session_ / "process.json";
  nlohmann::ordered_json state = read_process_state(path, who_.c_str());
  state["stages"][stage_] = entry;
  if (auto st = write_file_atomically(path, state.dump(2) + "\n"); !st.ok()) {
    std::fprintf(stderr, "%s: warning: %s (fvv process will run this stage again)\n", who_.c_str(),
                 st.error().message.c_str());
  }
}

}  // namespace fvv::cli
