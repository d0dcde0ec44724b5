// DaemonConfig: the configuration of one recording PC's capture daemon (fvv-captured --config),
// read from TOML. Every key, its type, default and meaning is in docs/config.md; commented
// examples are examples/daemon-*.toml.
//
//   [daemon]    name, recording_root
//   [api]       bind, port, token_file                       (optional table)
//   [trigger]   backend = gpiod|usb|sim, role = generator|listener, rate_hz,
//               chip + line (gpiod), device [+ line] (usb)
//   [recording] buffer_pool_mb, o_direct, writer_threads     (optional table)
//   [[cameras]] id, backend = aravis|v4l2|sim, serial | address (aravis), device (v4l2),
//               trigger_source, packet_size (aravis), stream_buffers (aravis, v4l2),
//               io, capture_format (v4l2), session (sim), pixel_format, width, height, fps,
//               exposure_us, gain_db
//
// Loading validates everything and rejects unknown keys, and keys that belong to another backend,
// naming file, line and key (see core/config.h). It reads only the config file itself: a token
// file or a recording root that does not exist is the daemon's error at start-up, not the
// config's.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/pixel_format.h"
#include "core/result.h"

namespace fvv {

// The HTTP control API port of fvv-captured unless a config says otherwise.
inline constexpr int kDefaultApiPort = 8700;

enum class TriggerBackend { kGpiod, kUsb, kSim };
enum class TriggerRole { kGenerator, kListener };
enum class CameraBackend { kAravis, kV4l2, kSim };

// The names configs use: "gpiod", "usb", "sim"; "generator", "listener"; "aravis", "v4l2", "sim".
std::string_view to_string(TriggerBackend backend);
std::string_view to_string(TriggerRole role);
std::string_view to_string(CameraBackend backend);

struct DaemonConfig {
  struct Api {
    std::string bind = "127.0.0.1";    // IPv4 or IPv6 literal to listen on
    int port = kDefaultApiPort;        // TCP port
    std::filesystem::path token_file;  // bearer token file; empty = no token (loopback only)
  };
  struct Trigger {
    TriggerBackend backend = TriggerBackend::kSim;
    TriggerRole role = TriggerRole::kListener;
    double rate_hz = 0.0;  // pulses per second (generated, or expected when listening)
    std::string chip;      // gpiod: chip name, path or number ("gpiochip0")
    int line = 0;          // gpiod: line offset on the chip; usb: the box's channel
    // usb: "VVVV:PPPP", "VVVV:PPPP:SERIAL" (hex vendor:product), "serial:SERIAL" (an FTDI
    // bridge's serial number) or "BBB:DDD" (decimal bus and device number, as lsusb prints them)
    std::string device;
  };
  struct Recording {
    int buffer_pool_mb = 256;  // frame buffer pool shared by all cameras, MiB
    bool o_direct = true;      // write frame logs with O_DIRECT
    int writer_threads = 2;    // threads writing the logs (camera i's on thread i mod N)
  };
  struct Camera {
    std::string id;  // camera id (an identifier; names the frame log)
    CameraBackend backend = CameraBackend::kSim;
    std::string serial;          // aravis: device serial number (or empty, then address)
    std::string address;         // aravis: IPv4 address of a GigE camera (or empty)
    // v4l2: a device node (/dev/video0, /dev/v4l/by-id/...), "card:NAME" (VIDIOC_QUERYCAP's
    // card name) or "bus:INFO" (its bus_info, e.g. "usb-0000:00:14.0-3"): the first
    // /dev/videoN that matches
    std::string device;
    std::string trigger_source;  // aravis: GenICam TriggerSource ("Line0".."Line99", "Software"),
                                 // or "Off" (free-running at fps)
    int packet_size = 0;         // aravis GigE: stream packet bytes; 0 = negotiate the largest
    int stream_buffers = 16;     // aravis: frame buffers queued to the stream; v4l2: 2..32
                                 // driver buffers (default 4)
    // v4l2: "auto" (MMAP, else USERPTR), "mmap" or "userptr": how frames come from the driver.
    std::string io = "auto";
    // v4l2: the format asked of the camera: "auto" (GREY for mono8, else YUYV, else MJPEG),
    // "grey", "yuyv" or "mjpeg"; converted (or decoded) to pixel_format.
    std::string capture_format = "auto";
    // sim: a session written by `fvv sim render` whose take frames of this camera id the camera
    // plays back (looping) on the trigger; empty: the moving test pattern.
    std::filesystem::path sim_session;
    PixelFormat pixel_format = PixelFormat::kMono8;
    int width = 0;             // pixels
    int height = 0;            // pixels
    double fps = 0.0;          // frames per second
    double exposure_us = 0.0;  // exposure time, microseconds
    double gain_db = 0.0;      // analogue gain, dB
  };

  std::filesystem::path source;          // the file it was read from
  std::string name;                      // [daemon] name: this host's name in the rig
  std::filesystem::path recording_root;  // sessions are created under it
  Api api;
  Trigger trigger;
  Recording recording;
  std::vector<Camera> cameras;  // at least one, ids unique

  // The camera with this id, or nullptr.
  const Camera* find_camera(std::string_view id) const;
};

// Reads and validates a daemon config (errors: see core/config.h).
Result<DaemonConfig> load_daemon_config(const std::filesystem::path& path);
// The same from text; relative paths are taken from the current folder.
Result<DaemonConfig> parse_daemon_config(std::string_view toml_text, std::string source_name);

// The recording root as a folder this process can write into, created when missing. The error
// names daemon.recording_root, the path and the cause (permission, a file in the way), and that
// under the shipped unit only ReadWritePaths= is writable.
Status prepare_recording_root(const std::filesystem::path& root);

// What `fvv-captured --check` can tell beyond the file, without changing anything: the recording
// root is a writable folder (or its nearest existing parent is, to create it in), the API's
// token file is readable and private (read_secret_file), and every sim camera's session exists.
// The first problem, naming the key.
Status check_daemon_environment(const DaemonConfig& config);

// Address checks shared by the configs: an IPv4 or IPv6 literal; a DNS host name (RFC 1123:
// dot-separated labels of letters, digits and '-', not starting or ending with '-', at most 253
// characters); loopback literals (127.0.0.0/8, ::1).
bool is_ip_address(std::string_view text);
bool is_hostname(std::string_view text);
bool is_loopback_address(std::string_view text);

}  // namespace fvv
