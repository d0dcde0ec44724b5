#include "core/daemon_config.h"

#include <arpa/inet.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <set>

#include "core/atomic_file.h"
#include "core/config.h"
#include "core/frame_log.h"

namespace fvv {

std::string_view to_string(TriggerBackend backend) {
  switch (backend) {
    case TriggerBackend::kGpiod:
      return "gpiod";
    case TriggerBackend::kUsb:
      return "usb";
    case TriggerBackend::kSim:
      return "sim";
  }
  return "unknown";
}

std::string_view to_string(TriggerRole role) {
  switch (role) {
    case TriggerRole::kGenerator:
      return "generator";
    case TriggerRole::kListener:
      return "listener";
  }
  return "unknown";
}

std::string_view to_string(CameraBackend backend) {
  switch (backend) {
    case CameraBackend::kAravis:
      return "aravis";
    case CameraBackend::kV4l2:
      return "v4l2";
    case CameraBackend::kSim:
      return "sim";
  }
  return "unknown";
}

bool is_ip_address(std::string_view text) {
  const std::string s(text);
  unsigned char buffer[16];
  return ::inet_pton(AF_INET, s.c_str(), buffer) == 1 ||
         ::inet_pton(AF_INET6, s.c_str(), buffer) == 1;
}

bool is_loopback_address(std::string_view text) {
  const std::string s(text);
  unsigned char v4[4];
  if (::inet_pton(AF_INET, s.c_str(), v4) == 1) return v4[0] == 127;
  unsigned char v6[16];
  if (::inet_pton(AF_INET6, s.c_str(), v6) == 1) {
    for (int i = 0; i < 15; ++i) {
      if (v6[i] != 0) return false;
    }
    return v6[15] == 1;
  }
  return false;
}

bool is_hostname(std::string_view text) {
  if (text.empty() || text.size() > 253) return false;
  std::size_t start = 0;
  while (start <= text.size()) {
    const std::size_t dot = text.find('.', start);
    const std::string_view label =
        text.substr(start, dot == std::string_view::npos ? std::string_view::npos : dot - start);
    if (label.empty() || label.size() > 63 || label.front() == '-' || label.back() == '-') {
      return false;
    }
    for (char c : label) {
      if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-') return false;
    }
    if (dot == std::string_view::npos) break;
    start = dot + 1;
  }
  return true;
}

const DaemonConfig::Camera* DaemonConfig::find_camera(std::string_view id) const {
  for (const Camera& c : cameras) {
    if (c.id == id) return &c;
  }
  return nullptr;
}

namespace {

bool is_hex(std::string_view s) {
  for (char c : s) {
    if (!std::isxdigit(static_cast<unsigned char>(c))) return false;
  }
  return !s.empty();
}

bool is_decimal(std::string_view s) {
  for (char c : s) {
    if (!std::isdigit(static_cast<unsigned char>(c))) return false;
  }
  return !s.empty();
}

// "VVVV:PPPP" or "VVVV:PPPP:SERIAL" with 4 hex digits each and a non-empty serial; "BBB:DDD"
// (decimal bus and device number, 1..3 digits each); or "serial:SERIAL" (printable).
bool is_usb_device(std::string_view s) {
  if (const auto colon = s.find(':'); colon != std::string_view::npos && colon <= 3 &&
                                      s.size() - colon - 1 <= 3 && is_decimal(s.substr(0, colon)) &&
                                      is_decimal(s.substr(colon + 1))) {
    return true;
  }
  if (s.rfind("serial:", 0) == 0 && s.size() > 7) {
    for (char c : s.substr(7)) {
      if (!std::isgraph(static_cast<unsigned char>(c))) return false;
    }
    return true;
  }
  if (s.size() < 9 || s[4] != ':' || !is_hex(s.substr(0, 4)) || !is_hex(s.substr(5, 4))) {
    return false;
  }
  if (s.size() == 9) return true;
  if (s[9] != ':' || s.size() == 10) return false;
  for (char c : s.substr(10)) {
    if (!std::isgraph(static_cast<unsigned char>(c))) return false;
  }
  return true;
}

// "Line0".."Line99", "Software" (GenICam TriggerSource names the daemon may set) or "Off"
// (free-running, no trigger).
bool is_trigger_source(std::string_view s) {
  if (s == "Software" || s == "Off") return true;
  if (s.size() < 5 || s.size() > 6 || s.substr(0, 4) != "Line") return false;
  for (char c : s.substr(4)) {
    if (!std::isdigit(static_cast<unsigned char>(c))) return false;
  }
  return true;
}

Result<DaemonConfig::Api> read_api(const ConfigTable& root) {
  DaemonConfig::Api api;
  FVV_ASSIGN_OR_RETURN(const auto table, root.find_table("api"));
  if (!table) return api;
  FVV_TRY(table->check_keys({"bind", "port", "token_file"}));
  FVV_ASSIGN_OR_RETURN(api.bind, table->get_string_or("bind", api.bind));
  if (!is_ip_address(api.bind)) {
    return table->error("bind", fmt::format("expected an IPv4 or IPv6 address to listen on (e.g. "
                                            "\"127.0.0.1\", \"0.0.0.0\", \"::\"), got \"{}\"",
                                            api.bind));
  }
  FVV_ASSIGN_OR_RETURN(const std::int64_t port, table->get_int_or("port", api.port, 1, 65535));
  api.port = static_cast<int>(port);
  FVV_ASSIGN_OR_RETURN(const auto token, table->get_optional_path("token_file"));
  if (token) api.token_file = *token;
  if (api.token_file.empty() && !is_loopback_address(api.bind)) {
    return table->error("token_file",
                        fmt::format("required when the API listens beyond loopback (bind = "
                                    "\"{}\"): anyone on the network could start and stop takes",
                                    api.bind),
                        ErrorCode::kNotFound);
  }
  return api;
}

Result<DaemonConfig::Trigger> read_trigger(const ConfigTable& root) {
  DaemonConfig::Trigger trigger;
  FVV_ASSIGN_OR_RETURN(const ConfigTable table, root.get_table("trigger"));
  FVV_TRY(table.check_keys({"backend", "role", "rate_hz", "chip", "line", "device"}));
  FVV_ASSIGN_OR_RETURN(const std::string backend,
                       table.get_choice("backend", {"gpiod", "usb", "sim"}));
  FVV_ASSIGN_OR_RETURN(const std::string role, table.get_choice("role", {"generator", "listener"}));
  trigger.role = role == "generator" ? TriggerRole::kGenerator : TriggerRole::kListener;
  if (trigger.role == TriggerRole::kListener && backend != "gpiod") {
    return table.error("role", fmt::format("backend \"{}\" only generates the trigger: a listener "
                                           "needs backend \"gpiod\" (a GPIO line wired to the "
                                           "generating host's output)", backend));
  }
  FVV_ASSIGN_OR_RETURN(trigger.rate_hz, table.get_positive_double("rate_hz", 1000.0));
  if (backend == "gpiod") {
    trigger.backend = TriggerBackend::kGpiod;
    FVV_ASSIGN_OR_RETURN(trigger.chip, table.get_string("chip"));
    if (trigger.chip.empty()) {
      return table.error("chip", "expected a GPIO chip name, path or number (e.g. \"gpiochip0\")");
    }
    FVV_ASSIGN_OR_RETURN(const std::int64_t line, table.get_int("line", 0, 1023));
    trigger.line = static_cast<int>(line);
    FVV_TRY(
        table.reject_key("device", "only valid with backend \"usb\" (gpiod uses chip and line)"));
  } else if (backend == "usb") {
    trigger.backend = TriggerBackend::kUsb;
    FVV_ASSIGN_OR_RETURN(trigger.device, table.get_string("device"));
    if (!is_usb_device(trigger.device)) {
      return table.error("device",
                         fmt::format("expected \"VVVV:PPPP\" or \"VVVV:PPPP:SERIAL\" (hex USB "
                                     "vendor and product ids), \"serial:SERIAL\" (the FTDI "
                                     "bridge's serial number) or \"BBB:DDD\" (bus and device number from "
                                     "lsusb), got \"{}\"",
                                     trigger.device));
    }
    FVV_ASSIGN_OR_RETURN(const std::int64_t line, table.get_int_or("line", 0, 0, 7));
    trigger.line = static_cast<int>(line);
    FVV_TRY(table.reject_key("chip", "only valid with backend \"gpiod\""));
  } else {
    trigger.backend = TriggerBackend::kSim;
    for (const char* key : {"chip", "line", "device"}) {
      FVV_TRY(table.reject_key(key, "not used by backend \"sim\" (a software trigger)"));
    }
  }
  return trigger;
}

Result<DaemonConfig::Recording> read_recording(const ConfigTable& root) {
  DaemonConfig::Recording recording;
  FVV_ASSIGN_OR_RETURN(const auto table, root.find_table("recording"));
  if (!table) return recording;
  FVV_TRY(table->check_keys({"buffer_pool_mb", "o_direct", "writer_threads"}));
  FVV_ASSIGN_OR_RETURN(const std::int64_t mb,
                       table->get_int_or("buffer_pool_mb", recording.buffer_pool_mb, 16, 65536));
  recording.buffer_pool_mb = static_cast<int>(mb);
  FVV_ASSIGN_OR_RETURN(recording.o_direct, table->get_bool_or("o_direct", recording.o_direct));
  FVV_ASSIGN_OR_RETURN(const std::int64_t threads,
                       table->get_int_or("writer_threads", recording.writer_threads, 1, 16));
  recording.writer_threads = static_cast<int>(threads);
  return recording;
}

Result<DaemonConfig::Camera> read_camera(const ConfigTable& t) {
  DaemonConfig::Camera camera;
  FVV_TRY(t.check_keys({"id", "backend", "serial", "address", "device", "trigger_source",
                        "packet_size", "stream_buffers", "io", "capture_format", "session",
                        "pixel_format", "width", "height", "fps", "exposure_us", "gain_db"}));
  FVV_ASSIGN_OR_RETURN(camera.id, t.get_identifier("id", "camera id"));
  FVV_ASSIGN_OR_RETURN(const std::string backend,
                       t.get_choice("backend", {"aravis", "v4l2", "sim"}));
  if (backend == "aravis") {
    camera.backend = CameraBackend::kAravis;
    const bool has_serial = t.has("serial"), has_address = t.has("address");
    if (has_serial == has_address) {
      return t.error(has_serial ? "address" : "serial",
                     "an aravis camera needs exactly one of 'serial' (its serial number) or "
                     "'address' (the IPv4 address of a GigE camera)",
                     has_serial ? ErrorCode::kInvalidArgument : ErrorCode::kNotFound);
    }
    if (has_serial) {
      FVV_ASSIGN_OR_RETURN(camera.serial, t.get_string("serial"));
      if (camera.serial.empty()) return t.error("serial", "expected a serial number, got \"\"");
    } else {
      FVV_ASSIGN_OR_RETURN(camera.address, t.get_string("address"));
      unsigned char v4[4];
      if (::inet_pton(AF_INET, camera.address.c_str(), v4) != 1) {
        return t.error("address",
                       fmt::format("expected an IPv4 address, got \"{}\"", camera.address));
      }
    }
    FVV_ASSIGN_OR_RETURN(camera.trigger_source, t.get_string_or("trigger_source", "Line0"));
    if (!is_trigger_source(camera.trigger_source)) {
      return t.error("trigger_source",
                     fmt::format("expected \"Line0\"..\"Line99\", \"Software\" or \"Off\", got "
                                 "\"{}\"",
                                 camera.trigger_source));
    }
    FVV_ASSIGN_OR_RETURN(const std::int64_t packet, t.get_int_or("packet_size", 0, 0, 16384));
    if (packet != 0 && packet < 576) {
      return t.error("packet_size",
                     fmt::format("expected 0 (negotiate) or 576..16384 bytes, got {}", packet),
                     ErrorCode::kOutOfRange);
    }
    camera.packet_size = static_cast<int>(packet);
    FVV_ASSIGN_OR_RETURN(const std::int64_t buffers, t.get_int_or("stream_buffers", 16, 2, 1024));
    camera.stream_buffers = static_cast<int>(buffers);
    FVV_TRY(t.reject_key("device", "only valid with backend \"v4l2\""));
    FVV_TRY(t.reject_key("session", "only valid with backend \"sim\""));
    for (const char* key : {"io", "capture_format"}) {
      FVV_TRY(t.reject_key(key, "only valid with backend \"v4l2\""));
    }
  } else if (backend == "v4l2") {
    camera.backend = CameraBackend::kV4l2;
    FVV_ASSIGN_OR_RETURN(camera.device, t.get_string("device"));
    const bool by_name = (camera.device.rfind("card:", 0) == 0 && camera.device.size() > 5) ||
                         (camera.device.rfind("bus:", 0) == 0 && camera.device.size() > 4);
    if (!by_name && (camera.device.rfind("/dev/", 0) != 0 || camera.device.size() <= 5)) {
      return t.error("device", fmt::format("expected a device node under /dev (e.g. "
                                           "\"/dev/video0\"), \"card:NAME\" or \"bus:INFO\" "
                                           "(v4l2-ctl --list-devices), got \"{}\"",
                                           camera.device));
    }
    FVV_ASSIGN_OR_RETURN(camera.io, t.get_string_or("io", "auto"));
    if (camera.io != "auto" && camera.io != "mmap" && camera.io != "userptr") {
      return t.error("io", fmt::format("expected one of auto, mmap, userptr, got \"{}\"", camera.io));
    }
    FVV_ASSIGN_OR_RETURN(camera.capture_format, t.get_string_or("capture_format", "auto"));
    if (camera.capture_format != "auto" && camera.capture_format != "grey" &&
        camera.capture_format != "yuyv" && camera.capture_format != "mjpeg") {
      return t.error("capture_format", fmt::format("expected one of auto, grey, yuyv, mjpeg, got "
                                                   "\"{}\"",
                                                   camera.capture_format));
    }
    FVV_ASSIGN_OR_RETURN(const std::int64_t buffers, t.get_int_or("stream_buffers", 4, 2, 32));
    camera.stream_buffers = static_cast<int>(buffers);
    FVV_TRY(t.reject_key("session", "only valid with backend \"sim\""));
    for (const char* key : {"serial", "address", "trigger_source", "packet_size"}) {
      FVV_TRY(t.reject_key(key, "only valid with backend \"aravis\""));
    }
  } else {
    camera.backend = CameraBackend::kSim;
    for (const char* key : {"serial", "address", "trigger_source", "packet_size", "stream_buffers",
                            "device", "io", "capture_format"}) {
      FVV_TRY(t.reject_key(key, "not used by backend \"sim\" (a simulated camera)"));
    }
    FVV_ASSIGN_OR_RETURN(const auto session, t.get_optional_path("session"));
    if (session) camera.sim_session = *session;
  }
  FVV_ASSIGN_OR_RETURN(const std::string format, t.get_string("pixel_format"));
  auto pixel_format = parse_pixel_format(format);
  if (!pixel_format.ok()) return t.error("pixel_format", pixel_format.error().message);
  camera.pixel_format = *pixel_format;
  FVV_ASSIGN_OR_RETURN(const std::int64_t width, t.get_int("width", 1, 65535));
  FVV_ASSIGN_OR_RETURN(const std::int64_t height, t.get_int("height", 1, 65535));
  camera.width = static_cast<int>(width);
  camera.height = static_cast<int>(height);
  if (is_bayer(camera.pixel_format) && (camera.width % 2 != 0 || camera.height % 2 != 0)) {
    return t.error("width", fmt::format("a Bayer image needs an even width and height, got {}x{}",
                                        camera.width, camera.height));
  }
  FVV_ASSIGN_OR_RETURN(camera.fps, t.get_positive_double("fps", 1000.0));
  FVV_ASSIGN_OR_RETURN(camera.exposure_us, t.get_positive_double("exposure_us", 10e6));
  const double period_us = 1e6 / camera.fps;
  if (camera.exposure_us > period_us) {
    return t.error("exposure_us",
                   fmt::format("{} us is longer than a frame at {} fps ({:.0f} us)",
                               camera.exposure_us, camera.fps, period_us),
                   ErrorCode::kOutOfRange);
  }
  FVV_ASSIGN_OR_RETURN(camera.gain_db, t.get_double_or("gain_db", 0.0, 0.0, 48.0));
  return camera;
}

Result<DaemonConfig> read_daemon_config(const ConfigFile& file, std::filesystem::path source) {
  const ConfigTable root = file.root();
  FVV_TRY(root.check_keys({"daemon", "api", "trigger", "recording", "cameras"}));
  DaemonConfig config;
  config.source = std::move(source);

  FVV_ASSIGN_OR_RETURN(const ConfigTable daemon, root.get_table("daemon"));
  FVV_TRY(daemon.check_keys({"name", "recording_root"}));
  FVV_ASSIGN_OR_RETURN(config.name, daemon.get_identifier("name", "daemon name"));
  FVV_ASSIGN_OR_RETURN(config.recording_root, daemon.get_path("recording_root"));
  FVV_ASSIGN_OR_RETURN(config.api, read_api(root));
  FVV_ASSIGN_OR_RETURN(config.trigger, read_trigger(root));
  FVV_ASSIGN_OR_RETURN(config.recording, read_recording(root));

  FVV_ASSIGN_OR_RETURN(const std::vector<ConfigTable> cameras,
                       root.get_table_array("cameras", true));
  if (cameras.empty()) {
    return root.error("cameras", "expected at least one [[cameras]] table", ErrorCode::kNotFound);
  }
  std::set<std::string> ids, devices;
  for (const ConfigTable& t : cameras) {
    FVV_ASSIGN_OR_RETURN(DaemonConfig::Camera camera, read_camera(t));
    if (!ids.insert(camera.id).second) {
      return t.error("id", fmt::format("camera id \"{}\" is used twice in this daemon", camera.id));
    }
    // One physical camera opened twice would fail at start-up, or worse, record twice.
    const std::string device = fmt::format("{}:{}{}{}", to_string(camera.backend), camera.serial,
                                           camera.address, camera.device);
    if (camera.backend != CameraBackend::kSim && !devices.insert(device).second) {
      const char* key = !camera.serial.empty()    ? "serial"
                        : !camera.address.empty() ? "address"
                                                  : "device";
      return t.error(key, "names the same camera as an earlier [[cameras]] entry");
    }
    if (camera.fps < config.trigger.rate_hz) {
      return t.error("fps",
                     fmt::format("{} fps is slower than the trigger ({} Hz): the camera would "
                                 "miss pulses",
                                 camera.fps, config.trigger.rate_hz),
                     ErrorCode::kOutOfRange);
    }
    config.cameras.push_back(std::move(camera));
  }
  // The recorder's pool holds whole frames of the largest camera, at least two per camera
  // (daemon/recorder.cpp): checked here, so that --check (the unit's ExecStartPre) refuses a
  // pool every take would fail with. And at most 3/4 of this PC's memory: a pool is only
  // touched when the disk falls behind, so one larger than memory meets the OOM killer then.
  std::uint64_t largest = 0;
  for (const auto& c : config.cameras) {
    largest = std::max(largest, frame_bytes(to_frame_format(c.pixel_format), c.width, c.height));
  }
  const std::uint64_t pool = static_cast<std::uint64_t>(config.recording.buffer_pool_mb) << 20;
  const std::uint64_t needed = 2 * config.cameras.size() * largest;
  const std::uint64_t memory = static_cast<std::uint64_t>(::sysconf(_SC_PHYS_PAGES)) *
                               static_cast<std::uint64_t>(::sysconf(_SC_PAGESIZE));
  const auto pool_error = [&](const std::string& message) -> Error {
    const auto table = root.find_table("recording");
    if (table.ok() && *table) return (*table)->error("buffer_pool_mb", message, ErrorCode::kOutOfRange);
    return root.error("recording", message + " (the default; set recording.buffer_pool_mb)",
                      ErrorCode::kOutOfRange);
  };
  if (pool < needed) {
    return pool_error(fmt::format("{} MiB holds {} frames of the largest camera ({} bytes); at "
                                  "least 2 per camera are needed: {} MiB", pool >> 20,
                                  pool / largest, largest, (needed + (1 << 20) - 1) >> 20));
  }
  if (memory > 0 && pool > memory / 4 * 3) {
    return pool_error(fmt::format("{} MiB is more than 3/4 of this PC's {} MiB of memory",
                                  pool >> 20, memory >> 20));
  }
  return config;
}

}  // namespace

Result<DaemonConfig> load_daemon_config(const std::filesystem::path& path) {
  FVV_ASSIGN_OR_RETURN(const ConfigFile file, ConfigFile::load(path));
  return read_daemon_config(file, path);
}

Result<DaemonConfig> parse_daemon_config(std::string_view toml_text, std::string source_name) {
  FVV_ASSIGN_OR_RETURN(const ConfigFile file, ConfigFile::parse(toml_text, source_name));
  return read_daemon_config(file, source_name);
}

namespace {

Error root_error(const std::filesystem::path& root, const std::string& what) {
  return make_error(ErrorCode::kIo,
                    "daemon.recording_root {}: {} (the daemon's user must be able to write there; "
                    "under fvv-captured.service only ReadWritePaths= is writable)",
                    root.string(), what);
}

}  // namespace

Status prepare_recording_root(const std::filesystem::path& root) {
  std::error_code ec;
  std::filesystem::create_directories(root, ec);
  if (ec && !std::filesystem::is_directory(root)) return root_error(root, "cannot create: " + ec.message());
  if (!std::filesystem::is_directory(root, ec)) return root_error(root, "not a folder");
  if (::access(root.c_str(), W_OK | X_OK) != 0) return root_error(root, std::strerror(errno));
  return {};
}

Status check_daemon_environment(const DaemonConfig& config) {
  std::error_code ec;
  std::filesystem::path existing = std::filesystem::absolute(config.recording_root, ec);
  while (!existing.empty() && !std::filesystem::exists(existing, ec) && existing != existing.root_path()) {
    existing = existing.parent_path();
  }
  if (!std::filesystem::is_directory(existing, ec)) {
    return root_error(config.recording_root, existing.string() + " is not a folder");
  }
  if (::access(existing.c_str(), W_OK | X_OK) != 0) {
    return root_error(config.recording_root,
                      existing == config.recording_root
                          ? std::string(std::strerror(errno))
                          : fmt::format("cannot be created in {}: {}", existing.string(), std::strerror(errno)));
  }
  if (!config.api.token_file.empty()) {
    FVV_TRY(read_secret_file(config.api.token_file, "api.token_file"));
  }
  for (const auto& c : config.cameras) {
    if (!c.sim_session.empty() && !std::filesystem::is_regular_file(c.sim_session / "session.json", ec)) {
      return make_error(ErrorCode::kNotFound,
                        "cameras '{}': session {}: no session.json there (make one with `fvv sim "
                        "render --out {}`)",
                        c.id, c.sim_session.string(), c.sim_session.string());
    }
  }
  return {};
}

}  // namespace fvv
