#include "core/session.h"

#include <cmath>
#include <nlohmann/json.hpp>
#include <set>
#include <system_error>

#include "core/atomic_file.h"
#include "core/json_util.h"
#include "core/identifier.h"

namespace fvv {

// ---- Names ---------------------------------------------------------------------------------

std::string_view to_string(SessionState state) {
  switch (state) {
    case SessionState::kRecording:
      return "recording";
    case SessionState::kComplete:
      return "complete";
    case SessionState::kAborted:
      return "aborted";
    case SessionState::kRecovered:
      return "recovered";
  }
  return "unknown";
}

Result<SessionState> parse_session_state(std::string_view name) {
  for (SessionState s : {SessionState::kRecording, SessionState::kComplete, SessionState::kAborted,
                         SessionState::kRecovered}) {
    if (to_string(s) == name) return s;
  }
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown session state '{}': use recording, complete, aborted or recovered",
                    name);
}

std::string_view to_string(LogKind kind) {
  switch (kind) {
    case LogKind::kTake:
      return "take";
    case LogKind::kBackground:
      return "background";
    case LogKind::kCalibration:
      return "calibration";
    case LogKind::kSilhouettes:
      return "silhouettes";
    case LogKind::kTrueMasks:
      return "truth-masks";
  }
  return "unknown";
}

Result<LogKind> parse_log_kind(std::string_view name) {
  for (LogKind k : kLogKinds) {
    if (to_string(k) == name) return k;
  }
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown log '{}': use take, background, calibration, silhouettes or "
                    "truth-masks",
                    name);
}

// ---- SessionInfo ---------------------------------------------------------------------------

const SessionCamera* SessionInfo::find_camera(std::string_view camera_id) const {
  for (const SessionCamera& c : cameras) {
    if (c.id == camera_id) return &c;
  }
  return nullptr;
}

const SessionHost* SessionInfo::host_of(std::string_view camera_id) const {
  for (const SessionHost& h : hosts) {
    for (const std::string& c : h.cameras) {
      if (c == camera_id) return &h;
    }
  }
  return nullptr;
}

std::string SessionInfo::camera_ids() const {
  std::string s;
  for (const SessionCamera& c : cameras) s += (s.empty() ? "" : ", ") + c.id;
  return s.empty() ? "none" : s;
}

namespace {

Error key_error(std::string_view key, std::string_view what) {
  return make_error(ErrorCode::kInvalidArgument, "key '{}': {}", key, what);
}

Status check_id(std::string_view key, std::string_view what, std::string_view value) {
  if (auto st = check_identifier(what, value); !st.ok()) return key_error(key, st.error().message);
  return {};
}

bool printable_ascii(std::string_view s) {
  for (char c : s) {
    if (c < 0x20 || c > 0x7E) return false;
  }
  return true;
}

Status check_rate(std::string_view key, double fps) {
  if (!std::isfinite(fps) || fps <= 0.0 || fps > 100000.0) {
    return key_error(key, fmt::format("expected a rate in (0, 100000] per second, got {}", fps));
  }
  return {};
}

}  // namespace

Status SessionInfo::check() const {
  FVV_TRY(check_id("id", "session id", id));
  FVV_TRY(check_id("rig", "rig name", rig));
  if (cameras.empty()) return key_error("cameras", "the session has no cameras");
  std::set<std::string_view> ids;
  for (std::size_t i = 0; i < cameras.size(); ++i) {
    const SessionCamera& c = cameras[i];
    const std::string k = fmt::format("cameras[{}]", i);
    FVV_TRY(check_id(k + ".id", "camera id", c.id));
    if (!ids.insert(c.id).second) {
      return key_error(k + ".id", fmt::format("camera id '{}' appears more than once", c.id));
    }
    if (c.serial.empty() || c.serial.size() > 128 || !printable_ascii(c.serial)) {
      return key_error(k + ".serial", "expected 1..128 printable ASCII characters");
    }
    FVV_TRY(check_id(k + ".backend", "camera backend", c.backend));
    if (c.width < 1 || c.width > 65535) {
      return key_error(k + ".width", fmt::format("{} is outside 1..65535 pixels", c.width));
    }
    if (c.height < 1 || c.height > 65535) {
      return key_error(k + ".height", fmt::format("{} is outside 1..65535 pixels", c.height));
    }
    FVV_TRY(check_rate(k + ".fps", c.fps));
  }
  if (hosts.empty()) return key_error("hosts", "the session has no hosts");
  std::set<std::string_view> host_names;
  std::map<std::string_view, std::string_view> camera_host;
  for (std::size_t i = 0; i < hosts.size(); ++i) {
    const SessionHost& h = hosts[i];
    const std::string k = fmt::format("hosts[{}]", i);
    FVV_TRY(check_id(k + ".name", "host name", h.name));
    if (!host_names.insert(h.name).second) {
      return key_error(k + ".name", fmt::format("host '{}' appears more than once", h.name));
    }
    for (std::size_t j = 0; j < h.cameras.size(); ++j) {
      const std::string kc = fmt::format("{}.cameras[{}]", k, j);
      if (!ids.count(h.cameras[j])) {
        return key_error(kc, fmt::format("camera '{}' is not in 'cameras' (cameras: {})",
                                         h.cameras[j], camera_ids()));
      }
      const auto [it, inserted] = camera_host.emplace(h.cameras[j], h.name);
      if (!inserted) {
        return key_error(
            kc, fmt::format("camera '{}' is on host '{}' already", h.cameras[j], it->second));
      }
    }
  }
  for (std::size_t i = 0; i < cameras.size(); ++i) {
    if (!camera_host.count(cameras[i].id)) {
      return key_error(
          fmt::format("cameras[{}].id", i),
          fmt::format("camera '{}' is on no host: list it in one host's 'cameras'", cameras[i].id));
    }
  }
  FVV_TRY(check_id("trigger.backend", "trigger backend", trigger.backend));
  if (trigger.device.size() > 256 || !printable_ascii(trigger.device)) {
    return key_error("trigger.device", "expected at most 256 printable ASCII characters");
  }
  FVV_TRY(check_rate("trigger.fps", trigger.fps));
  for (const auto& [camera, c] : counts.cameras) {
    if (!ids.count(camera)) {
      return key_error(
          fmt::format("counts.cameras.{}", camera),
          fmt::format("camera '{}' is not in 'cameras' (cameras: {})", camera, camera_ids()));
    }
  }
  for (const SessionCamera& c : cameras) {
    if (!counts.cameras.count(c.id)) {
      return key_error("counts.cameras", fmt::format("no counts for camera '{}'", c.id));
    }
  }
  return {};
}

// ---- JSON ----------------------------------------------------------------------------------

namespace {

using nlohmann::json;


// Parses one object's keys; every error names the file and the full key.
class Reader {
 public:
  explicit Reader(std::string_view source) : source_(source) {}

  Error error(std::string_view key, std::string_view what) const {
    return make_error(ErrorCode::kParse, "{}: key '{}': {}", source_, key, what);
  }
  Error error(std::string_view what) const {
    return make_error(ErrorCode::kParse, "{}: {}", source_, what);
  }

  // Checks that `object` is an object with exactly the `allowed` keys.
  Status keys(const json& object, std::string_view where,
              std::initializer_list<std::string_view> allowed) const {
    if (!object.is_object()) {
      return where.empty() ? error("expected a JSON object at the top, got " + describe_json_value(object))
                           : error(where, "expected an object, got " + describe_json_value(object));
    }
    const std::string prefix = where.empty() ? "" : std::string(where) + ".";
    for (const auto& item : object.items()) {
      bool known = false;
      for (std::string_view a : allowed) known = known || item.key() == a;
      if (!known) {
        std::string list;
        for (std::string_view a : allowed)
          list += fmt::format("{}'{}'", list.empty() ? "" : ", ", a);
        return error(prefix + item.key(), "unknown key (expected only " + list + ")");
      }
    }
    for (std::string_view a : allowed) {
      if (!object.contains(a)) return error(prefix + std::string(a), "missing key");
    }
    return {};
  }

  Result<std::string> string(const json& v, std::string_view key) const {
    if (!v.is_string()) return error(key, "expected a string, got " + describe_json_value(v));
    return v.get<std::string>();
  }
  Result<std::uint64_t> count(const json& v, std::string_view key) const {
    if (!v.is_number_unsigned() && !(v.is_number_integer() && v.get<std::int64_t>() >= 0)) {
      return error(key, "expected an integer >= 0, got " + describe_json_value(v));
    }
    return v.get<std::uint64_t>();
  }
  Result<int> size(const json& v, std::string_view key) const {
    if (!v.is_number_integer() || v.get<std::int64_t>() < 1 || v.get<std::int64_t>() > 65535) {
      return error(key, "expected an integer 1..65535 (pixels), got " + describe_json_value(v));
    }
    return static_cast<int>(v.get<std::int64_t>());
  }
  Result<double> number(const json& v, std::string_view key) const {
    if (!v.is_number()) return error(key, "expected a number, got " + describe_json_value(v));
    return v.get<double>();
  }
  Result<const json*> array(const json& v, std::string_view key) const {
    if (!v.is_array()) return error(key, "expected an array, got " + describe_json_value(v));
    return &v;
  }

 private:
  std::string source_;
};

Result<SessionInfo> parse(const json& doc, const Reader& r) {
  FVV_TRY(
      r.keys(doc, "", {"version", "id", "rig", "hosts", "cameras", "trigger", "state", "counts"}));
  const json& version = doc["version"];
  if (!version.is_number_integer() || version.get<std::int64_t>() < 1) {
    return r.error("version", "expected the integer 1, got " + describe_json_value(version));
  }
  if (version.get<std::int64_t>() > SessionInfo::kVersion) {
    return r.error("version", fmt::format("version {} is newer than this fvv reads ({}): update "
                                          "fvv",
                                          version.get<std::int64_t>(), SessionInfo::kVersion));
  }
  SessionInfo info;
  FVV_ASSIGN_OR_RETURN(info.id, r.string(doc["id"], "id"));
  FVV_ASSIGN_OR_RETURN(info.rig, r.string(doc["rig"], "rig"));

  FVV_ASSIGN_OR_RETURN(const json* cameras, r.array(doc["cameras"], "cameras"));
  for (std::size_t i = 0; i < cameras->size(); ++i) {
    const json& c = (*cameras)[i];
    const std::string k = fmt::format("cameras[{}]", i);
    FVV_TRY(r.keys(c, k, {"id", "serial", "backend", "width", "height", "pixel_format", "fps"}));
    SessionCamera cam;
    FVV_ASSIGN_OR_RETURN(cam.id, r.string(c["id"], k + ".id"));
    FVV_ASSIGN_OR_RETURN(cam.serial, r.string(c["serial"], k + ".serial"));
    FVV_ASSIGN_OR_RETURN(cam.backend, r.string(c["backend"], k + ".backend"));
    FVV_ASSIGN_OR_RETURN(cam.width, r.size(c["width"], k + ".width"));
    FVV_ASSIGN_OR_RETURN(cam.height, r.size(c["height"], k + ".height"));
    FVV_ASSIGN_OR_RETURN(const std::string format,
                         r.string(c["pixel_format"], k + ".pixel_format"));
    auto pf = parse_pixel_format(format);
    if (!pf.ok()) return r.error(k + ".pixel_format", pf.error().message);
    cam.pixel_format = *pf;
    FVV_ASSIGN_OR_RETURN(cam.fps, r.number(c["fps"], k + ".fps"));
    info.cameras.push_back(std::move(cam));
  }

  FVV_ASSIGN_OR_RETURN(const json* hosts, r.array(doc["hosts"], "hosts"));
  for (std::size_t i = 0; i < hosts->size(); ++i) {
    const json& h = (*hosts)[i];
    const std::string k = fmt::format("hosts[{}]", i);
    FVV_TRY(r.keys(h, k, {"name", "cameras"}));
    SessionHost host;
    FVV_ASSIGN_OR_RETURN(host.name, r.string(h["name"], k + ".name"));
    FVV_ASSIGN_OR_RETURN(const json* ids, r.array(h["cameras"], k + ".cameras"));
    for (std::size_t j = 0; j < ids->size(); ++j) {
      FVV_ASSIGN_OR_RETURN(std::string id,
                           r.string((*ids)[j], fmt::format("{}.cameras[{}]", k, j)));
      host.cameras.push_back(std::move(id));
    }
    info.hosts.push_back(std::move(host));
  }

  const json& t = doc["trigger"];
  FVV_TRY(r.keys(t, "trigger", {"backend", "device", "fps"}));
  FVV_ASSIGN_OR_RETURN(info.trigger.backend, r.string(t["backend"], "trigger.backend"));
  FVV_ASSIGN_OR_RETURN(info.trigger.device, r.string(t["device"], "trigger.device"));
  FVV_ASSIGN_OR_RETURN(info.trigger.fps, r.number(t["fps"], "trigger.fps"));

  FVV_ASSIGN_OR_RETURN(const std::string state, r.string(doc["state"], "state"));
  auto s = parse_session_state(state);
  if (!s.ok()) return r.error("state", s.error().message);
  info.state = *s;

  const json& counts = doc["counts"];
  FVV_TRY(r.keys(counts, "counts", {"triggers", "cameras"}));
  FVV_ASSIGN_OR_RETURN(info.counts.triggers, r.count(counts["triggers"], "counts.triggers"));
  const json& per_camera = counts["cameras"];
  if (!per_camera.is_object()) {
    return r.error("counts.cameras",
                   "expected an object keyed by camera id, got " + describe_json_value(per_camera));
  }
  for (const auto& item : per_camera.items()) {
    const std::string k = "counts.cameras." + item.key();
    FVV_TRY(r.keys(item.value(), k, {"frames", "dropped"}));
    CameraCounts c;
    FVV_ASSIGN_OR_RETURN(c.frames, r.count(item.value()["frames"], k + ".frames"));
    FVV_ASSIGN_OR_RETURN(c.dropped, r.count(item.value()["dropped"], k + ".dropped"));
    info.counts.cameras.emplace(item.key(), c);
  }

  if (auto st = info.check(); !st.ok()) return r.error(st.error().message);
  return info;
}

}  // namespace

Result<SessionInfo> parse_session_json(std::string_view json_text, std::string_view source_name) {
  const Reader r(source_name);
  json doc;
  try {
    doc = json::parse(json_text);
  } catch (const json::parse_error& e) {
    return r.error(fmt::format("not valid JSON: {}", e.what()));
  }
  return parse(doc, r);
}

Result<SessionInfo> read_session_json(const std::filesystem::path& path) {
  FVV_ASSIGN_OR_RETURN(const std::string text, read_file(path, std::size_t{16} << 20));
  return parse_session_json(text, path.string());
}

std::string format_session_json(const SessionInfo& info) {
  const Status st = info.check();
  if (!st.ok()) {
    std::fprintf(stderr, "fvv: format_session_json: %s\n", st.error().message.c_str());
  }
  FVV_CHECK(st.ok());
  nlohmann::ordered_json doc;
  doc["version"] = SessionInfo::kVersion;
  doc["id"] = info.id;
  doc["rig"] = info.rig;
  doc["hosts"] = nlohmann::ordered_json::array();
  for (const SessionHost& h : info.hosts) {
    doc["hosts"].push_back({{"name", h.name}, {"cameras", h.cameras}});
  }
  doc["cameras"] = nlohmann::ordered_json::array();
  for (const SessionCamera& c : info.cameras) {
    nlohmann::ordered_json cam;
    cam["id"] = c.id;
    cam["serial"] = c.serial;
    cam["backend"] = c.backend;
    cam["width"] = c.width;
    cam["height"] = c.height;
    cam["pixel_format"] = std::string(to_string(c.pixel_format));
    cam["fps"] = c.fps;
    doc["cameras"].push_back(std::move(cam));
  }
  doc["trigger"] = {{"backend", info.trigger.backend},
                    {"device", info.trigger.device},
                    {"fps", info.trigger.fps}};
  doc["state"] = std::string(to_string(info.state));
  nlohmann::ordered_json counts;
  counts["triggers"] = info.counts.triggers;
  counts["cameras"] = nlohmann::ordered_json::object();
  for (const SessionCamera& c : info.cameras) {
    const CameraCounts& n = info.counts.cameras.at(c.id);
    counts["cameras"][c.id] = {{"frames", n.frames}, {"dropped", n.dropped}};
  }
  doc["counts"] = std::move(counts);
  return doc.dump(2) + "\n";
}

Status write_session_json(const SessionInfo& info, const std::filesystem::path& path) {
  if (auto st = info.check(); !st.ok()) return st.error().with_context(path.string());
  return write_file_atomically(path, format_session_json(info));
}

// ---- Session -------------------------------------------------------------------------------

Result<Session> Session::open(const std::filesystem::path& folder) {
  std::error_code ec;
  if (!std::filesystem::is_directory(folder, ec)) {
    if (std::filesystem::exists(folder, ec)) {
      return make_error(ErrorCode::kNotFound, "{}: not a session folder (it is a file)",
                        folder.string());
    }
    return make_error(ErrorCode::kNotFound, "{}: no such session folder", folder.string());
  }
  const std::filesystem::path json_path = folder / "session.json";
  if (!std::filesystem::exists(json_path, ec)) {
    return make_error(ErrorCode::kNotFound,
                      "{}: no session.json in the folder: is this a session (a folder written by "
                      "fvv-captured or fvv sim render)?",
                      folder.string());
  }
  FVV_ASSIGN_OR_RETURN(SessionInfo info, read_session_json(json_path));
  return Session(folder, std::move(info));
}

Result<Session> Session::create(const std::filesystem::path& folder, const SessionInfo& info) {
  if (auto st = info.check(); !st.ok()) return st.error().with_context(folder.string());
  std::error_code ec;
  if (std::filesystem::exists(folder, ec)) {
    if (!std::filesystem::is_directory(folder, ec) || !std::filesystem::is_empty(folder, ec)) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{}: exists and is not an empty folder; a new session needs a new folder",
                        folder.string());
    }
  } else {
    const std::filesystem::path parent =
        folder.parent_path().empty() ? std::filesystem::path(".") : folder.parent_path();
    if (!std::filesystem::is_directory(parent, ec)) {
      return make_error(ErrorCode::kNotFound, "{}: the folder {} does not exist", folder.string(),
                        parent.string());
    }
    if (!std::filesystem::create_directory(folder, ec) || ec) {
      return make_error(ErrorCode::kIo, "{}: cannot create the session folder: {}", folder.string(),
                        ec.message());
    }
  }
  FVV_TRY(write_session_json(info, folder / "session.json"));
  return Session(folder, info);
}

Status Session::update(const SessionInfo& info) {
  if (info.id != info_.id) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{}: cannot change the session id from '{}' to '{}'", folder_.string(),
                      info_.id, info.id);
  }
  FVV_TRY(write_session_json(info, session_json_path()));
  info_ = info;
  return {};
}

std::filesystem::path Session::log_folder(LogKind kind) const {
  switch (kind) {
    case LogKind::kTake:
      return folder_;
    case LogKind::kBackground:
      return folder_ / "background";
    case LogKind::kCalibration:
      return folder_ / "calibration";
    case LogKind::kSilhouettes:
      return folder_ / "silhouettes";
    case LogKind::kTrueMasks:
      return truth_folder() / "masks";
  }
  return folder_;
}

Result<std::filesystem::path> Session::log_path(std::string_view camera_id, LogKind kind) const {
  if (info_.find_camera(camera_id) == nullptr) {
    return make_error(ErrorCode::kNotFound, "{}: no camera '{}' in the session (cameras: {})",
                      folder_.string(), camera_id, info_.camera_ids());
  }
  return log_folder(kind) / (std::string(camera_id) + ".frames");
}

Result<FrameLogHeader> Session::log_header(std::string_view camera_id, LogKind kind) const {
  const SessionCamera* c = info_.find_camera(camera_id);
  if (c == nullptr) {
    return make_error(ErrorCode::kNotFound, "{}: no camera '{}' in the session (cameras: {})",
                      folder_.string(), camera_id, info_.camera_ids());
  }
  FrameLogHeader h;
  h.camera_id = c->id;
  h.format = kind == LogKind::kSilhouettes || kind == LogKind::kTrueMasks
                 ? FrameFormat::kMask1
                 : to_frame_format(c->pixel_format);
  h.width = c->width;
  h.height = c->height;
  return h;
}

Result<std::unique_ptr<FrameLogReader>> Session::open_log(
    std::string_view camera_id, LogKind kind, const FrameLogReaderOptions& options) const {
  FVV_ASSIGN_OR_RETURN(const FrameLogHeader expected, log_header(camera_id, kind));
  FVV_ASSIGN_OR_RETURN(const std::filesystem::path path, log_path(camera_id, kind));
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) {
    // A rig records the empty studio and the calibration targets as sessions of their own.
    const std::string hint =
        kind == LogKind::kBackground
            ? fmt::format(": record the empty studio as a session of its own and `fvv attach {} --background BG`",
                          folder_.string())
        : kind == LogKind::kCalibration
            ? fmt::format(": record the calibration targets as a session of their own and `fvv attach {} "
                          "--calibration CAL`", folder_.string())
            : std::string();
    return make_error(ErrorCode::kNotFound, "{}: camera '{}' has no {} frame log (no {}){}",
                      folder_.string(), camera_id, to_string(kind), path.string(), hint);
  }
  FVV_ASSIGN_OR_RETURN(auto reader, FrameLogReader::open(path, options));
  const FrameLogHeader& h = reader->header();
  if (h.camera_id != expected.camera_id || h.format != expected.format ||
      h.width != expected.width || h.height != expected.height) {
    return make_error(ErrorCode::kCorrupt,
                      "{}: holds camera '{}' {}x{} {} frames, but session.json says camera '{}' "
                      "is {}x{} {}",
                      path.string(), h.camera_id, h.width, h.height, to_string(h.format),
                      expected.camera_id, expected.width, expected.height,
                      to_string(expected.format));
  }
  return reader;
}

Result<std::unique_ptr<FrameLogWriter>> Session::create_log(
    std::string_view camera_id, LogKind kind, const FrameLogWriterOptions& options) const {
  FVV_ASSIGN_OR_RETURN(const FrameLogHeader header, log_header(camera_id, kind));
  FVV_ASSIGN_OR_RETURN(const std::filesystem::path path, log_path(camera_id, kind));
  std::error_code ec;
  std::filesystem::create_directories(log_folder(kind), ec);
  if (ec) {
    return make_error(ErrorCode::kIo, "{}: cannot create the folder: {}", log_folder(kind).string(),
                      ec.message());
  }
  return FrameLogWriter::create(path, header, options);
}

}  // namespace fvv
