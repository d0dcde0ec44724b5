// A session: one recorded take, a folder named by its id (ARCHITECTURE.md, "Files"):
//
//   SESSION/
//     session.json        this header's SessionInfo
//     <camera-id>.frames  the frame log of each camera (core/frame_log.h)
//     background/         <camera-id>.frames of the empty studio
//     calibration/        <camera-id>.frames of calibration-target views
//     calibration.json    core/calibration_io.h
//     truth/              simulator ground truth
//     silhouettes/        <camera-id>.frames, bit-packed masks (mask1)
//
// session.json (all keys required, no others; docs/frame_log.md describes each):
//
//   { "version": 1, "id": "take-001", "rig": "studio-a",
//     "hosts": [ {"name": "cap1", "cameras": ["cam0", "cam1"]} ],
//     "cameras": [ {"id": "cam0", "serial": "SN1234", "backend": "aravis",
//                   "width": 1920, "height": 1200, "pixel_format": "bayer_rggb8", "fps": 25} ],
//     "trigger": {"backend": "gpiod", "device": "/dev/gpiochip0:17", "fps": 25},
//     "state": "complete",
//     "counts": {"triggers": 1500, "cameras": {"cam0": {"frames": 1500, "dropped": 0}}} }
//
// Reading is strict: a missing, misspelt or extra key, a value of the wrong type or range, an
// identifier that is not one (check_identifier), a camera on no host or on two, a duplicate id,
// counts for a camera that is not listed: each is a kParse error that names the file and the key,
// e.g. "take/session.json: key 'cameras[1].width': expected an integer 1..65535 (pixels), got
// the string \"640\"". The folder's name is not required to equal the id (a copied session keeps
// its id).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/frame_log.h"
#include "core/image.h"
#include "core/result.h"

namespace fvv {

enum class SessionState {
  kRecording,  // a take is being written (or its recorder died: run fvv recover)
  kComplete,   // stopped cleanly; every log closed
  kAborted,    // stopped on an error; the logs hold what was recorded
  kRecovered,  // a recording whose logs were repaired by fvv recover
};
// "recording", "complete", "aborted", "recovered".
std::string_view to_string(SessionState state);
Result<SessionState> parse_session_state(std::string_view name);

struct SessionCamera {
  std::string id;       // identifier; also the frame log's file name
  std::string serial;   // the device's serial number (1..128 printable ASCII characters)
  std::string backend;  // camera backend name from the daemon's registry ("aravis", "v4l2", "sim")
  int width = 0;        // pixels, 1..65535
  int height = 0;       // pixels, 1..65535
  PixelFormat pixel_format = PixelFormat::kMono8;
  double fps = 0.0;  // configured frame rate (frames per second, > 0)
  bool operator==(const SessionCamera&) const = default;
};

struct SessionHost {
  std::string name;                  // identifier of the capture PC
  std::vector<std::string> cameras;  // ids of the cameras it records
  bool operator==(const SessionHost&) const = default;
};

struct SessionTrigger {
  std::string backend;  // trigger backend name ("gpiod", "usb", "sim")
  std::string device;   // backend-specific line or device ("" when there is none)
  double fps = 0.0;     // pulse rate (pulses per second, > 0)
  bool operator==(const SessionTrigger&) const = default;
};

struct CameraCounts {
  std::uint64_t frames = 0;   // frames in the camera's frame log
  std::uint64_t dropped = 0;  // frames the camera or the recorder lost
  bool operator==(const CameraCounts&) const = default;
};

struct SessionCounts {
  std::uint64_t triggers = 0;                   // trigger pulses sent during the take
  std::map<std::string, CameraCounts> cameras;  // one entry per camera id
  bool operator==(const SessionCounts&) const = default;
};

// The contents of session.json.
struct SessionInfo {
  static constexpr int kVersion = 1;

  std::string id;   // the session id, an identifier
  std::string rig;  // the rig's name, an identifier
  std::vector<SessionHost> hosts;
  std::vector<SessionCamera> cameras;
  SessionTrigger trigger;
  SessionState state = SessionState::kRecording;
  SessionCounts counts;

  // The camera with this id, or nullptr.
  const SessionCamera* find_camera(std::string_view camera_id) const;
  // The host that records this camera, or nullptr.
  const SessionHost* host_of(std::string_view camera_id) const;
  // "cam0, cam1, cam2" ("none" when empty), for messages.
  std::string camera_ids() const;
  // Every rule that reading enforces; kInvalidArgument whose message names the key
  // ("key 'hosts[0].cameras[1]': camera 'cam9' is not in 'cameras'").
  Status check() const;
  bool operator==(const SessionInfo&) const = default;
};

// Reads and validates session.json (errors: see the top of this header; kNotFound / kIo for the
// file itself).
Result<SessionInfo> read_session_json(const std::filesystem::path& path);
// The same from text; `source_name` stands for the file in messages.
Result<SessionInfo> parse_session_json(std::string_view json_text, std::string_view source_name);
// Pretty JSON with keys in the documented order. `info` must pass check() (a bug otherwise:
// aborts).
std::string format_session_json(const SessionInfo& info);
// Writes atomically (core/atomic_file.h). kInvalidArgument when `info` fails check().
Status write_session_json(const SessionInfo& info, const std::filesystem::path& path);

// Which frame log of a camera.
enum class LogKind {
  kTake,         // SESSION/<id>.frames
  kBackground,   // SESSION/background/<id>.frames
  kCalibration,  // SESSION/calibration/<id>.frames
  kSilhouettes,  // SESSION/silhouettes/<id>.frames (mask1)
  kTrueMasks,    // SESSION/truth/masks/<id>.frames (mask1; the simulator's, for evaluation)
};
// Every kind, in the order above.
inline constexpr std::array<LogKind, 5> kLogKinds = {LogKind::kTake, LogKind::kBackground,
                                                     LogKind::kCalibration, LogKind::kSilhouettes,
                                                     LogKind::kTrueMasks};
// The session's own logs: recorded by the daemons or written by the processor (what `fvv
// inspect` checks and `fvv recover` mends). The simulator's true masks are evaluation data.
inline constexpr std::array<LogKind, 4> kSessionLogKinds = {
    LogKind::kTake, LogKind::kBackground, LogKind::kCalibration, LogKind::kSilhouettes};
// "take", "background", "calibration", "silhouettes", "truth-masks".
std::string_view to_string(LogKind kind);
Result<LogKind> parse_log_kind(std::string_view name);

// A session folder and its session.json. Copyable; holds no open files. Not synchronized: one
// thread changes it at a time.
class Session {
 public:
  // Reads SESSION/session.json. kNotFound when the folder or its session.json is missing
  // (naming which), kParse for a bad session.json.
  static Result<Session> open(const std::filesystem::path& folder);
  // Makes a new session folder (its parent must exist; the folder must not exist, or be empty)
  // and writes session.json. kInvalidArgument for info that fails check() or a folder that is
  // not empty, kNotFound for a missing parent, kIo otherwise.
  static Result<Session> create(const std::filesystem::path& folder, const SessionInfo& info);

  const std::filesystem::path& folder() const { return folder_; }
  const SessionInfo& info() const { return info_; }
  // Replaces the info and rewrites session.json atomically (state changes, counts).
  // kInvalidArgument when `info` fails check() or changes the session id.
  Status update(const SessionInfo& info);

  std::filesystem::path session_json_path() const { return folder_ / "session.json"; }
  std::filesystem::path calibration_json_path() const { return folder_ / "calibration.json"; }
  std::filesystem::path truth_folder() const { return folder_ / "truth"; }
  // The simulator's true mask log of a camera, SESSION/truth/masks/<id>.frames (a simulated
  // session only: check that it exists).
  std::filesystem::path true_mask_path(std::string_view camera_id) const {
    return log_folder(LogKind::kTrueMasks) / (std::string(camera_id) + ".frames");
  }
  // The folder that holds the logs of one kind (the session folder itself for kTake).
  std::filesystem::path log_folder(LogKind kind) const;
  // The frame log of a camera. kNotFound for an id that is not in session.json (the message
  // lists the ids there are).
  Result<std::filesystem::path> log_path(std::string_view camera_id,
                                         LogKind kind = LogKind::kTake) const;
  // The frame format and size a camera's log of this kind holds: the camera's pixel format
  // (kMask1 for silhouettes) and size.
  Result<FrameLogHeader> log_header(std::string_view camera_id,
                                    LogKind kind = LogKind::kTake) const;

  // Opens a camera's log and checks that its header matches session.json (camera id, format,
  // size): kCorrupt naming the difference otherwise; kNotFound when the log does not exist.
  Result<std::unique_ptr<FrameLogReader>> open_log(std::string_view camera_id,
                                                   LogKind kind = LogKind::kTake,
                                                   const FrameLogReaderOptions& options = {}) const;
  // Creates a camera's log (and its kind's folder) with the header from log_header().
  Result<std::unique_ptr<FrameLogWriter>> create_log(
      std::string_view camera_id, LogKind kind = LogKind::kTake,
      const FrameLogWriterOptions& options = {}) const;

 private:
  Session(std::filesystem::path folder, SessionInfo info)
      : folder_(std::move(folder)), info_(std::move(info)) {}

  std::filesystem::path folder_;
  SessionInfo info_;
};

}  // namespace fvv
