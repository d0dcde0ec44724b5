#include "daemon/host.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/resource.h>
#include <sys/statfs.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <set>
#include <thread>

#include "core/clock.h"
#include "core/frame_log.h"
#include "core/identifier.h"
#include "core/log.h"
#include "core/session_recover.h"

namespace fvv::daemon {
namespace {

// The largest file the recorder can write under `root`: the file system's (FAT, the one
// file system for recording disks that caps files low: 4 GiB less a byte; glibc's pathconf
// _PC_FILESIZEBITS says 32 for every type it does not know, tmpfs, exFAT, NFS and ZFS among
// them, so it cannot tell) and this process's RLIMIT_FSIZE, in bytes (infinity: neither).
struct LargestFile {
  double bytes = std::numeric_limits<double>::infinity();
  bool by_rlimit = false;  // the process's limit is the lower
};
LargestFile largest_file(const std::filesystem::path& root) {
  LargestFile out;
  struct statfs fs {};
  constexpr long kMsdosSuperMagic = 0x4d44;  // linux/magic.h MSDOS_SUPER_MAGIC (vfat, msdos)
  if (::statfs(root.c_str(), &fs) == 0 && static_cast<long>(fs.f_type) == kMsdosSuperMagic) {
    out.bytes = 4294967295.0;
  }
  rlimit fsize{};
  if (::getrlimit(RLIMIT_FSIZE, &fsize) == 0 && fsize.rlim_cur != RLIM_INFINITY &&
      static_cast<double>(fsize.rlim_cur) < out.bytes) {
    out.bytes = static_cast<double>(fsize.rlim_cur);
    out.by_rlimit = true;
  }
  return out;
}
// What caps the file and what to do about it, for messages.
std::string largest_file_what(const LargestFile& l, const std::filesystem::path& root) {
  return l.by_rlimit ? "the daemon's largest file (RLIMIT_FSIZE)"
                     : "the largest file on " + root.string() + " (a FAT disk)";
}
const char* largest_file_remedy(const LargestFile& l) {
  return l.by_rlimit ? "raise it (systemd LimitFSIZE=infinity, ulimit -f unlimited)" : "record to ext4 or xfs";
}

// A camera log's bytes besides its records: the header and slack (1 MiB); per frame its index
// entry (24 bytes); per second, with O_DIRECT, the padding of every flush and sync (64 KiB).
constexpr double kLogFixedBytes = 1u << 20, kLogIndexEntryBytes = 24, kLogPaddingPerSecond = 64u << 10;
// A camera's log bytes per second of take: its records, their index entries and the padding.
double log_bytes_per_second(double frame_bytes, double fps) {
  return (frame_bytes + kFrameRecordMinBytes + kLogIndexEntryBytes) * fps + kLogPaddingPerSecond;
}

// Free bytes on the file system that holds `path` (or would: the nearest folder that exists).
std::uint64_t free_bytes(std::filesystem::path path) {
  std::error_code ec;
  while (!path.empty() && !std::filesystem::exists(path, ec) && path.has_parent_path() &&
         path.parent_path() != path) {
    path = path.parent_path();
  }
  struct statvfs s{};
  if (statvfs(path.c_str(), &s) != 0) return 0;
  return static_cast<std::uint64_t>(s.f_bavail) * s.f_frsize;
}

// The space held back during a take (fvv recover deletes a leftover one).
constexpr char kReserveName[] = ".fvv-reserve";
Status make_reserve(const std::filesystem::path& path, std::size_t bytes) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) {
    return make_error(ErrorCode::kIo, "{}: cannot create: {}", path.string(), std::strerror(errno));
  }
  const int err = posix_fallocate(fd, 0, static_cast<off_t>(bytes));
  ::close(fd);
  if (err != 0) {
    return make_error(err == ENOSPC ? ErrorCode::kNoSpace : ErrorCode::kIo,
                      "{}: cannot reserve {} MiB: {}", path.string(), bytes >> 20,
                      std::strerror(err));
  }
  return {};
}

std::vector<std::uint64_t> missing_indices(const std::vector<std::uint64_t>& recorded,
                                           std::uint64_t first, std::uint64_t last) {
  std::vector<std::uint64_t> missing;
  const std::set<std::uint64_t> have(recorded.begin(), recorded.end());
  for (std::uint64_t k = first; k <= last; ++k) {
    if (!have.count(k)) missing.push_back(k);
  }
  return missing;
}

}  // namespace

struct CaptureHost::Take {
  std::optional<Session> session;
  std::unique_ptr<Recorder> recorder;
  std::filesystem::path reserve;
  std::uint64_t min_free = 0;
  // The largest file (FAT, RLIMIT_FSIZE) and, per camera, its frame's bytes and its log's bytes
  // per second: a take that would pass it ends before, its logs closed whole.
  LargestFile largest;
  std::vector<double> frame_bytes, log_bytes_per_s;
  std::chrono::steady_clock::time_point started;
};

Result<std::unique_ptr<CaptureHost>> CaptureHost::create(const DaemonConfig& config,
                                                         const HostOptions& options) {
  std::unique_ptr<CaptureHost> h(new CaptureHost());
  h->started_ns_ = monotonic_ns();
  h->config_ = config;
  trigger::TriggerOptions to;
  to.role = config.trigger.role;
  to.rate_hz = config.trigger.rate_hz;
  to.chip = config.trigger.chip;
  to.line = config.trigger.line;
  to.device = config.trigger.device;
  to.missing = options.sim_missing_pulses;
  auto trig = trigger::create_trigger(to_string(config.trigger.backend), to);
  if (!trig.ok()) return trig.error().with_context("[trigger]");
  h->trigger_ = std::move(*trig);
  for (const auto& c : config.cameras) {
    FVV_ASSIGN_OR_RETURN(auto cam, create_camera(c, h->trigger_.get()));
    h->cameras_.push_back(std::move(cam));
    h->previews_.push_back(std::make_unique<Preview>());
  }
  // One daemon per recording root (two would write each other's sessions, and the recovery
  // below would cut a live take of the other's); held until the daemon exits.
  FVV_TRY(prepare_recording_root(config.recording_root));
  const std::filesystem::path lock_path = config.recording_root / ".fvv-captured.lock";
  h->root_lock_ = UniqueFd(::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644));
  if (!h->root_lock_.valid()) {
    return make_error(ErrorCode::kIo, "{}: cannot open: {}", lock_path.string(), std::strerror(errno));
  }
  if (::flock(h->root_lock_.get(), LOCK_EX | LOCK_NB) != 0) {
    return make_error(ErrorCode::kBusy,
                      "another fvv-captured records into {} (it holds {}): give each daemon its own "
                      "daemon.recording_root",
                      config.recording_root.string(), lock_path.string());
  }
  // Takes a crash left "recording" (kill -9, a power cut: systemd has restarted us), to be made
  // whole as `fvv recover` would (recover_left_sessions), so that they can be collected.
  h->left_recording_ = sessions_left_recording(config.recording_root);
  // By folder name: what the API's URLs name.
  for (const Session& s : h->left_recording_) h->recovering_.push_back(s.folder().filename().string());
  return h;
}

void CaptureHost::recover_left_sessions(bool background) {
  auto work = [this] {
    for (Session& s : left_recording_) {
      if (stop_recovery_) break;  // the daemon stops: the next start goes on with the rest
      const std::string folder = s.folder().string();
      const std::string id = s.folder().filename().string();
      spdlog::info("session {}: left recording by a crash (killed mid-take?): recovering it", folder);
      auto r = recover_session(s);
      std::lock_guard lock(mutex_);
      std::erase(recovering_, id);
      if (!r.ok() || r->failures > 0) {
        spdlog::error("session {}: recovering it failed: {} (it stays \"recording\"; run `fvv "
                      "recover {}` to see why)", folder,
                      r.ok() ? fmt::format("{} logs could not be recovered", r->failures) : r.error().message,
                      folder);
        continue;
      }
      std::size_t repaired = 0;
      for (const auto& l : r->logs) repaired += l.changed;
      spdlog::warn("session {}: left recording by a crash: recovered, {} of {} logs repaired",
                   folder, repaired, r->logs.size());
      recovered_at_start_.push_back(id);
    }
  };
  if (left_recording_.empty() || recovery_.joinable()) return;
  if (background) {
    recovery_ = std::thread(work);
  } else {
    work();
  }
}

bool CaptureHost::recovering(const std::string& session_id) const {
  std::lock_guard lock(mutex_);
  return std::find(recovering_.begin(), recovering_.end(), session_id) != recovering_.end();
}

CaptureHost::~CaptureHost() {
  stop_recovery_ = true;  // waits for the session being recovered only
  if (recovery_.joinable()) recovery_.join();
  if (recording()) (void)stop_take();
}

bool CaptureHost::recording() const {
  std::lock_guard lock(mutex_);
  return take_ != nullptr;
}

std::string CaptureHost::session_id() const {
  std::lock_guard lock(mutex_);
  return last_session_;
}

void CaptureHost::on_frame(int camera, const FrameRecordMeta& meta,
                           std::span<const std::uint8_t> pixels) {
  // Twice a second, a copy for the preview (camera thread; only the preview's own lock).
  Preview& p = *previews_[camera];
  const std::int64_t now = meta.host_monotonic_ns;
  std::unique_lock lock(p.mutex, std::try_to_lock);
  if (!lock.owns_lock() || now - p.taken_ns < 500'000'000) return;
  const auto& c = cameras_[camera]->config();
  if (p.image.width != c.width || p.image.height != c.height) {
    auto img = Image::create(c.width, c.height, c.pixel_format);
    if (!img.ok()) return;
    p.image = std::move(*img);
  }
  if (p.image.data.size() >= pixels.size()) std::memcpy(p.image.data.data(), pixels.data(), pixels.size());
  p.taken_ns = now;
}

Status CaptureHost::preflight(double seconds, nlohmann::ordered_json* report) {
  *report = nlohmann::ordered_json::object();
  // The checks take about 3 s (disk, then the cameras on the trigger): they run without the
  // host's lock, so status, metrics and the watchdog go on; a take or a second preflight is
  // refused meanwhile (kBusy), which is what keeps the cameras and trigger this thread's.
  {
    std::lock_guard lock(mutex_);
    if (take_) return make_error(ErrorCode::kBusy, "preflight: a take is running ('{}')", last_session_);
    if (preflight_running_) return make_error(ErrorCode::kBusy, "preflight: another preflight is running");
    preflight_running_ = true;
  }
  struct Running {
    CaptureHost* host;
    ~Running() {
      std::lock_guard lock(host->mutex_);
      host->preflight_running_ = false;
    }
  } running{this};
  Status first_failure;
  auto verdict = [&](const char* name, bool ok, nlohmann::ordered_json detail, Status failure) {
    detail["ok"] = ok;
    (*report)[name] = std::move(detail);
    if (!ok && first_failure.ok()) first_failure = std::move(failure);
  };
  // 1. Free space. (Per camera: its frame bytes and frames per second, for 1b too.)
  double bytes_per_s = 0;
  std::vector<std::pair<double, double>> frame_rates;  // camera i: frame bytes, frames per second
  for (const auto& cam : cameras_) {
    const auto& c = cam->config();
    frame_rates.emplace_back(static_cast<double>(frame_bytes(to_frame_format(c.pixel_format), c.width, c.height)),
                             std::max(c.fps, config_.trigger.rate_hz));
    bytes_per_s += frame_rates.back().first * frame_rates.back().second;
  }
  std::error_code ec;
  std::filesystem::create_directories(config_.recording_root, ec);
  const double need = bytes_per_s * seconds + 2.0 * cameras_.size() * (4u << 20) + (16u << 20);
  const double have = static_cast<double>(free_bytes(config_.recording_root));
  verdict("disk_space", have >= need,
          {{"need_bytes", need}, {"free_bytes", have}, {"seconds", seconds}, {"rate_bytes_per_s", bytes_per_s}},
          make_error(ErrorCode::kNoSpace, "preflight: {} s at {:.1f} MB/s need {:.0f} MB on {}, {:.0f} MB are free",
                     seconds, bytes_per_s / 1e6, need / 1e6, config_.recording_root.string(), have / 1e6));
  // 1b. The largest file: a camera's take is one log, and a FAT disk's largest file or this
  // process's limit (RLIMIT_FSIZE, systemd's LimitFSIZE) would stop the take half way with
  // "File too large".
  const LargestFile largest = largest_file(config_.recording_root);
  {
    // A log: its fixed bytes, then per second its records, their index entries and padding.
    std::string biggest_id;
    double per_second = 0;
    for (std::size_t i = 0; i < cameras_.size(); ++i) {
      const double s = log_bytes_per_second(frame_rates[i].first, frame_rates[i].second);
      if (s > per_second) {
        per_second = s;
        biggest_id = cameras_[i]->config().id;
      }
    }
    // (And a second more: the take's own guard ends it a second of frames before the limit.)
    const double biggest = kLogFixedBytes + per_second * (seconds + 1);
    nlohmann::ordered_json detail = {{"largest_log_bytes", biggest}, {"camera", biggest_id}};
    if (!std::isinf(largest.bytes)) detail["largest_file_bytes"] = largest.bytes;
    const double longest_s =
        std::max(std::floor((largest.bytes - kLogFixedBytes) / std::max(per_second, 1.0)) - 1, 0.0);
    verdict("file_size", biggest <= largest.bytes, std::move(detail),
            make_error(ErrorCode::kOutOfRange,
                       "preflight: camera '{}' would write a log of {:.0f} MiB in {} s, but {} is {:.0f} "
                       "MiB: {}, or takes of at most {:.0f} s",
                       biggest_id, biggest / (1u << 20), seconds,
                       largest_file_what(largest, config_.recording_root), largest.bytes / (1u << 20),
                       largest_file_remedy(largest), longest_s));
  }
  // 2. Write speed.
  {
    const std::filesystem::path probe = config_.recording_root / ".fvv-preflight";
    const std::size_t block = 4u << 20;
    // (The probe is one file too: it stays under the largest file.)
    const double probe_max = std::min({have / 4, largest.bytes - (1u << 20), 256.0 * (1u << 20)});
    const std::size_t limit = static_cast<std::size_t>(std::max(probe_max, 0.0));
    int flags = O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC;
    if (config_.recording.o_direct) flags |= O_DIRECT;
    const int fd = ::open(probe.c_str(), flags, 0600);
    double mb_s = 0;
    std::string problem;
    if (fd < 0) {
      problem = fmt::format("cannot write {}: {}", probe.string(), std::strerror(errno));
    } else {
      void* buf = nullptr;
      if (posix_memalign(&buf, 4096, block) == 0) {
        std::memset(buf, 0x5a, block);
        std::size_t written = 0;
        const auto t0 = std::chrono::steady_clock::now();
        while (written + block <= limit &&
               std::chrono::steady_clock::now() - t0 < std::chrono::seconds(2)) {
          if (::write(fd, buf, block) != static_cast<ssize_t>(block)) {
            problem = fmt::format("writing {}: {}", probe.string(), std::strerror(errno));
            break;
          }
          written += block;
        }
        ::fdatasync(fd);
        const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        mb_s = s > 0 ? written / 1e6 / s : 0;
        std::free(buf);
      }
      ::close(fd);
    }
    std::filesystem::remove(probe, ec);
    const double need_mb_s = 1.5 * bytes_per_s / 1e6;
    verdict("write_speed", problem.empty() && mb_s >= need_mb_s,
            {{"measured_mb_s", mb_s}, {"need_mb_s", need_mb_s}, {"o_direct", config_.recording.o_direct}},
            make_error(ErrorCode::kUnsupported, "preflight: {}",
                       problem.empty() ? fmt::format("the disk writes {:.0f} MB/s, the cameras need {:.0f} "
                                                     "(1.5x their {:.0f} MB/s)",
                                                     mb_s, need_mb_s, bytes_per_s / 1e6)
                                       : problem));
  }
  // 3. Every camera streaming on the trigger for a second.
  {
    std::vector<std::atomic<std::uint64_t>> counts(cameras_.size());
    double window_s = 1.0;
    bool started = true;
    std::string problem;
    for (std::size_t i = 0; i < cameras_.size() && started; ++i) {
      auto* count = &counts[i];
      auto st = cameras_[i]->start([count](const FrameRecordMeta&, std::span<const std::uint8_t>) { ++*count; });
      if (!st.ok()) {
        problem = st.error().message;
        for (std::size_t k = 0; k < i; ++k) cameras_[k]->stop();
        started = false;
      }
    }
    if (started) {
      if (auto st = trigger_->start(); !st.ok()) {
        problem = st.error().message;
      } else {
        // The schedule starts on the next whole 100 ms: count from the first pulse.
        const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(1);
        while (trigger_->stats().pulses == 0 && std::chrono::steady_clock::now() < give_up) {
          std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
        // The pulses are judged against the window this thread really slept (a loaded
        // machine oversleeps a second by a tenth and more), from the first pulse to the stop.
        const auto counting_from = std::chrono::steady_clock::now();
        std::this_thread::sleep_for(std::chrono::milliseconds(1000));
        window_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - counting_from).count();
        trigger_->stop();
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      for (auto& cam : cameras_) cam->stop();
    }
    const std::uint64_t pulses = trigger_->stats().pulses;  // counted from this start()
    const double expected = std::round(config_.trigger.rate_hz * window_s) + 1;
    nlohmann::ordered_json cams = nlohmann::ordered_json::object();
    std::string silent;
    for (std::size_t i = 0; i < cameras_.size(); ++i) {
      const std::uint64_t n = counts[i];
      cams[cameras_[i]->config().id] = n;
      if (n < 0.8 * pulses || n == 0) silent += (silent.empty() ? "" : ", ") + cameras_[i]->config().id;
    }
    const bool trigger_ok = problem.empty() && std::abs(static_cast<double>(pulses) - expected) <= 0.1 * expected + 1;
    verdict("trigger", trigger_ok, {{"pulses", pulses}, {"expected", expected}},
            make_error(ErrorCode::kTimeout, "preflight: {}",
                       problem.empty() ? fmt::format("the trigger gave {} pulses in {:.2f} s, expected {:.0f}",
                                                     pulses, window_s, expected)
                                       : problem));
    verdict("cameras", problem.empty() && silent.empty(), {{"frames", cams}},
            make_error(ErrorCode::kTimeout, "preflight: {}",
                       problem.empty() ? fmt::format("no frames (or under 80 % of the pulses) from {}", silent)
                                       : problem));
  }
  (*report)["ok"] = first_failure.ok();
  return first_failure;
}

Status CaptureHost::start_take(const std::string& session_id, std::int64_t trigger_start_realtime_ns) {
  std::lock_guard lock(mutex_);
  if (take_) {
    return make_error(ErrorCode::kBusy, "a take is running (session '{}'): stop it first",
                      last_session_);
  }
  if (preflight_running_) {
    return make_error(ErrorCode::kBusy, "a preflight is running (about 3 s): start the take after it");
  }
  FVV_TRY(check_identifier("session id", session_id));
  auto t = std::make_unique<Take>();
  SessionInfo info;
  info.id = session_id;
  info.rig = config_.name;
  SessionHost host;
  host.name = config_.name;
  std::vector<FrameLogHeader> headers;
  for (const auto& cam : cameras_) {
    const auto& c = cam->config();
    host.cameras.push_back(c.id);
    info.cameras.push_back({c.id, cam->serial(), std::string(to_string(c.backend)), c.width,
                            c.height, c.pixel_format, c.fps});
    info.counts.cameras[c.id] = {0, 0};
    headers.push_back({c.id, to_frame_format(c.pixel_format), c.width, c.height});
    const double fb = static_cast<double>(headers.back().frame_bytes());
    t->frame_bytes.push_back(fb);
    t->log_bytes_per_s.push_back(log_bytes_per_second(fb, std::max(c.fps, config_.trigger.rate_hz)));
  }
  t->largest = largest_file(config_.recording_root);
  info.hosts.push_back(host);
  info.trigger = {std::string(to_string(config_.trigger.backend)), trigger_->device(),
                  config_.trigger.rate_hz};
  FVV_TRY(prepare_recording_root(config_.recording_root));
  RecorderOptions ro;
  ro.pool_bytes = static_cast<std::size_t>(config_.recording.buffer_pool_mb) << 20;
  ro.o_direct = config_.recording.o_direct;
  ro.writer_threads = static_cast<std::size_t>(config_.recording.writer_threads);
  // Stop before the disk is full: room for every log's write buffer twice, and some.
  t->min_free = 2 * headers.size() * ro.write_buffer_bytes + (8u << 20);
  if (free_bytes(config_.recording_root) < t->min_free) {  // before a session folder exists
    return make_error(ErrorCode::kNoSpace, "{}: only {} MiB free, a take needs at least {} MiB",
                      config_.recording_root.string(), free_bytes(config_.recording_root) >> 20,
                      t->min_free >> 20);
  }
  std::error_code exists_ec;
  const bool folder_was_there = std::filesystem::exists(config_.recording_root / session_id, exists_ec);
  FVV_ASSIGN_OR_RETURN(Session session, Session::create(config_.recording_root / session_id, info));
  t->session.emplace(std::move(session));
  t->reserve = t->session->folder() / kReserveName;
  // A take that never started recorded nothing: its folder goes (an empty "aborted" session
  // per refused start was left behind, which fvv inspect then refused).
  auto abandon = [&](const Error& e) -> Status {
    std::uint64_t frames = 0;
    if (t->recorder) {
      for (const auto& c : t->recorder->stats().cameras) frames += c.frames;
    }
    if (frames == 0 && !folder_was_there) {
      std::error_code ec;
      std::filesystem::remove_all(t->session->folder(), ec);
    } else {  // frames of a listener's line came in meanwhile: kept, the session marked aborted
      std::error_code ec;
      std::filesystem::remove(t->reserve, ec);
      SessionInfo aborted = t->session->info();
      aborted.state = SessionState::kAborted;
      (void)t->session->update(aborted);
    }
    return e;
  };
  if (auto st = make_reserve(t->reserve, 1u << 20); !st.ok()) return abandon(st.error());
  auto recorder = Recorder::create(*t->session, headers, ro);
  if (!recorder.ok()) return abandon(recorder.error());
  t->recorder = std::move(*recorder);
  for (std::size_t i = 0; i < cameras_.size(); ++i) {
    Recorder* rec = t->recorder.get();
    const int index = static_cast<int>(i);
    auto st = cameras_[i]->start([this, rec, index](const FrameRecordMeta& m,
                                                    std::span<const std::uint8_t> px) {
      rec->submit(index, m, px);
      on_frame(index, m, px);
    });
    if (!st.ok()) {
      for (std::size_t k = 0; k < i; ++k) cameras_[k]->stop();
      (void)t->recorder->finish();
      return abandon(st.error());
    }
  }
  if (auto st = trigger_->start(trigger_start_realtime_ns); !st.ok()) {
    for (auto& cam : cameras_) cam->stop();
    (void)t->recorder->finish();
    return abandon(st.error().with_context("[trigger]"));
  }
  t->started = std::chrono::steady_clock::now();
  take_ = std::move(t);
  last_session_ = session_id;
  pending_report_.reset();
  spdlog::info("recording {}: {} cameras, {} trigger at {} Hz", take_->session->folder().string(),
               cameras_.size(), std::string(to_string(config_.trigger.backend)), config_.trigger.rate_hz);
  return {};
}

Status CaptureHost::poll() {
  std::lock_guard lock(mutex_);
  return poll_locked();
}

std::optional<CaptureHost::Polled> CaptureHost::try_poll(double* busy_s) {
  std::unique_lock lock(mutex_, std::try_to_lock);
  const auto now = std::chrono::steady_clock::now();
  if (!lock.owns_lock()) {
    if (!held_since_) held_since_ = now;
    if (busy_s) *busy_s = std::chrono::duration<double>(now - *held_since_).count();
    return std::nullopt;
  }
  held_since_.reset();
  if (busy_s) *busy_s = 0;
  Polled p;
  p.status = poll_locked();
  p.recording = take_ != nullptr;
  p.session_id = last_session_;
  return p;
}

Status CaptureHost::poll_locked() {
  if (!take_) return {};
  Status failure = take_->recorder->status();
  if (failure.ok()) {
    if (const std::uint64_t left = free_bytes(take_->session->folder()); left < take_->min_free) {
      failure = make_error(ErrorCode::kNoSpace,
                           "the disk is full: {} MiB free on {} (the take needs {} MiB in hand)",
                           left >> 20, config_.recording_root.string(), take_->min_free >> 20);
    }
  }
  if (failure.ok()) failure = check_largest_file_locked();
  if (failure.ok()) return {};
  pending_report_ = end_take_locked(failure);
  return failure;
}

Status CaptureHost::check_largest_file_locked() const {
  const Take& t = *take_;
  if (std::isinf(t.largest.bytes)) return {};
  const std::vector<RecorderLogProgress> logs = t.recorder->progress();
  for (std::size_t i = 0; i < logs.size() && i < t.frame_bytes.size(); ++i) {
    const RecorderLogProgress& c = logs[i];
    // The log if the take ended now: what it holds (its write buffer too), the index of its
    // frames, the footer and the last flush's padding, its frames still waiting in the pool,
    // and a second more of frames (the next check, the cameras' stop).
    const double at_end = static_cast<double>(c.log_bytes) +
                          static_cast<double>(c.frames) * kLogIndexEntryBytes + (64u << 10) +
                          static_cast<double>(c.behind) * t.frame_bytes[i] + t.log_bytes_per_s[i];
    if (at_end >= t.largest.bytes) {
      return make_error(ErrorCode::kOutOfRange,
                        "camera '{}': its log is at {:.0f} MiB and {} is {:.0f} MiB: the take was ended "
                        "before it, every log closed whole; {}",
                        cameras_[i]->config().id, static_cast<double>(c.log_bytes) / (1u << 20),
                        largest_file_what(t.largest, config_.recording_root), t.largest.bytes / (1u << 20),
                        largest_file_remedy(t.largest));
    }
  }
  return {};
}

Result<nlohmann::ordered_json> CaptureHost::stop_take() {
  std::lock_guard lock(mutex_);
  if (!take_) {
    if (pending_report_) {
      auto r = std::move(*pending_report_);
      pending_report_.reset();
      return r;
    }
    return make_error(ErrorCode::kNotFound, "no take is running");
  }
  return end_take_locked(Status{});
}

nlohmann::ordered_json CaptureHost::end_take_locked(const Status& given_failure) {
  Take& t = *take_;
  Status failure = given_failure;
  trigger_->stop();
  // The frames of the last pulses are still on their way (exposure, readout, transfer): wait
  // until every camera has delivered the last pulse, or for at most a second (delivered: handed
  // to the recorder; the writers may be behind, and finish() writes what is queued).
  if (failure.ok()) {
    const std::uint64_t last_pulse = trigger_->stats().last_index;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(1);
    while (std::chrono::steady_clock::now() < deadline) {
      const RecorderStats rs = t.recorder->stats();
      bool all = true;
      for (const auto& c : rs.cameras) {
        all &= c.last_submitted && *c.last_submitted >= last_pulse;
      }
      if (all) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  for (auto& cam : cameras_) cam->stop();
  // The logs are closed (their buffers flushed, their indexes written) before the reserve goes:
  // on a disk another writer filled, the flushes used the freed MiB and session.json could not
  // be written (it stayed "recording", with zero counts, while the report said "aborted").
  Status closed = t.recorder->finish();
  std::vector<std::string> problems;  // every failure at the end, not only the first
  if (!closed.ok()) problems.push_back(closed.error().message);
  if (failure.ok() && !closed.ok()) failure = closed;

  const trigger::TriggerStats ts = trigger_->stats();
  const RecorderStats rs = t.recorder->stats();
  SessionInfo info = t.session->info();
  info.state = failure.ok() ? SessionState::kComplete : SessionState::kAborted;
  // What is on disk per camera: the trigger indices its log holds (a write error loses frames
  // the recorder had accepted into the write buffer), else the recorder's count.
  std::vector<std::vector<std::uint64_t>> on_disk_indices(rs.cameras.size());
  for (std::size_t i = 0; i < rs.cameras.size(); ++i) {
    on_disk_indices[i] = rs.cameras[i].trigger_indices;
    if (auto path = t.session->log_path(rs.cameras[i].id, LogKind::kTake); path.ok()) {
      // The index and the record headers only: reading back and checking every payload of a
      // long take here held the host (and the watchdog) for seconds per GB.
      FrameLogReaderOptions ro;
      ro.verify_payloads = false;
      if (auto log = FrameLogReader::open(*path, ro); log.ok()) {
        on_disk_indices[i].clear();
        for (std::size_t f = 0; f < (*log)->frame_count(); ++f) {
          on_disk_indices[i].push_back((*log)->meta(f).trigger_index);
        }
      }
    }
  }
  // The take's pulses: from the trigger's schedule (its first and last, delivered or missing),
  // widened by any camera frame outside it, so pulses no camera recorded count too.
  std::uint64_t first = UINT64_MAX, last = 0;
  if (ts.pulses > 0 || !ts.missing.empty()) {
    first = ts.first_index;
    last = ts.last_index;
    for (std::uint64_t k : ts.missing) last = std::max(last, k);
  }
  for (const auto& c : rs.cameras) {
    if (!c.trigger_indices.empty()) {
      first = std::min(first, *std::min_element(c.trigger_indices.begin(), c.trigger_indices.end()));
      last = std::max(last, *std::max_element(c.trigger_indices.begin(), c.trigger_indices.end()));
    }
  }
  info.counts.triggers = first == UINT64_MAX ? 0 : last - first + 1;
  nlohmann::ordered_json report;
  report["session"] = t.session->folder().string();
  report["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t.started).count();
  report["triggers"] = info.counts.triggers;
  report["trigger_missing"] = ts.missing;
  report["trigger_jitter_mean_us"] = ts.jitter_mean_us;
  report["trigger_jitter_max_us"] = ts.jitter_max_us;
  report["trigger_disconnects"] = ts.disconnects;
  report["trigger_realtime"] = ts.realtime;
  if (!ts.warning.empty()) report["trigger_warning"] = ts.warning;
  report["max_queued"] = rs.max_queued;
  report["buffers"] = rs.buffers;
  report["cameras"] = nlohmann::ordered_json::object();
  for (std::size_t i = 0; i < rs.cameras.size(); ++i) {
    const auto& c = rs.cameras[i];
    const CameraStats cst = cameras_[i]->stats();
    const std::uint64_t on_disk = on_disk_indices[i].size();
    const std::uint64_t submitted = c.frames + c.dropped;
    info.counts.cameras[c.id] = {on_disk, submitted - std::min(submitted, on_disk) + cst.lost};
    report["cameras"][c.id] = {
        {"frames", on_disk},
        {"dropped", info.counts.cameras[c.id].dropped},
        {"lost_by_camera", cst.lost},
        {"disconnects", cst.disconnects},
        {"missing_pulses", first == UINT64_MAX ? std::vector<std::uint64_t>{}
                                               : missing_indices(on_disk_indices[i], first, last)},
        {"bytes", c.bytes},
        {"syncs", c.syncs}};
  }
  std::error_code ec;
  std::filesystem::remove(t.reserve, ec);  // the room session.json is written into
  const Status written = t.session->update(info);
  if (!written.ok()) {
    problems.push_back(written.error().message + " (session.json still says \"recording\": run "
                       "`fvv recover " + t.session->folder().string() + "`)");
    if (failure.ok()) failure = written;
  }
  report["state"] = written.ok() ? std::string(to_string(info.state)) : "recording";
  if (!failure.ok()) {
    std::string message = failure.error().message;
    for (const auto& p : problems) {
      if (p != message) message += "; then: " + p;
    }
    report["error"] = message;
  }
  take_.reset();
  return report;
}

nlohmann::ordered_json CaptureHost::status() const {
  std::lock_guard lock(mutex_);
  nlohmann::ordered_json s;
  s["host"] = config_.name;
  s["state"] = take_ ? "recording" : "idle";
  s["preflight_running"] = preflight_running_;
  s["recovered_at_start"] = recovered_at_start_;
  s["recovering"] = recovering_;
  s["session"] = last_session_;
  s["uptime_s"] = (monotonic_ns() - started_ns_) / 1e9;
  s["realtime_ns"] = realtime_ns();  // for the coordinator's clock-offset estimate
  s["disk_free_bytes"] = free_bytes(config_.recording_root);
  s["recording_root"] = config_.recording_root.string();
  const trigger::TriggerStats ts = trigger_->stats();
  s["trigger"] = {{"backend", std::string(to_string(config_.trigger.backend))},
                  {"role", std::string(to_string(config_.trigger.role))},
                  {"rate_hz", config_.trigger.rate_hz},
                  {"pulses", ts.pulses},
                  {"missing", ts.missing.size()},
                  {"jitter_mean_us", ts.jitter_mean_us},
                  {"jitter_max_us", ts.jitter_max_us},
                  {"disconnects", ts.disconnects},
                  {"realtime", ts.realtime},
                  {"warning", ts.warning}};
  const double seconds =
      take_ ? std::chrono::duration<double>(std::chrono::steady_clock::now() - take_->started).count() : 0;
  s["take_seconds"] = seconds;
  std::optional<RecorderStats> rs;
  if (take_) rs = take_->recorder->stats();
  s["recorder"] = {{"queued", rs ? rs->queued : 0}, {"max_queued", rs ? rs->max_queued : 0},
                   {"buffers", rs ? rs->buffers : 0}};
  s["cameras"] = nlohmann::ordered_json::array();
  for (std::size_t i = 0; i < cameras_.size(); ++i) {
    const auto& c = cameras_[i]->config();
    const CameraStats cst = cameras_[i]->stats();
    const std::uint64_t frames = rs ? rs->cameras[i].frames : 0;
    s["cameras"].push_back({{"id", c.id},
                            {"backend", std::string(to_string(c.backend))},
                            {"serial", cameras_[i]->serial()},
                            {"width", c.width},
                            {"height", c.height},
                            {"pixel_format", std::string(to_string(c.pixel_format))},
                            {"fps", c.fps},
                            {"frames", frames},
                            {"dropped", rs ? rs->cameras[i].dropped : 0},
                            {"lost", cst.lost},
                            {"disconnects", cst.disconnects},
                            {"rate_fps", seconds > 0.5 ? frames / seconds : 0.0},
                            {"bytes", rs ? rs->cameras[i].bytes : 0},
                            {"syncs", rs ? rs->cameras[i].syncs : 0},
                            {"synced_frames", rs ? rs->cameras[i].synced_frames : 0}});
  }
  return s;
}

std::string CaptureHost::metrics() const {
  const nlohmann::ordered_json s = status();
  std::string out;
  auto metric = [&](const char* name, const char* type, const char* help) {
    out += fmt::format("# HELP {} {}\n# TYPE {} {}\n", name, help, name, type);
  };
  const std::string host = s["host"].get<std::string>();
  metric("fvv_recording", "gauge", "1 while a take is being recorded");
  out += fmt::format("fvv_recording{{host=\"{}\"}} {}\n", host, s["state"] == "recording" ? 1 : 0);
  metric("fvv_disk_free_bytes", "gauge", "Free bytes on the recording root's file system");
  out += fmt::format("fvv_disk_free_bytes{{host=\"{}\"}} {}\n", host, s["disk_free_bytes"].get<std::uint64_t>());
  metric("fvv_trigger_pulses_total", "counter", "Trigger pulses of the current or last take");
  out += fmt::format("fvv_trigger_pulses_total{{host=\"{}\"}} {}\n", host, s["trigger"]["pulses"].get<std::uint64_t>());
  metric("fvv_recorder_queue_depth", "gauge", "Frames waiting for the disk writer");
  out += fmt::format("fvv_recorder_queue_depth{{host=\"{}\"}} {}\n", host, s["recorder"]["queued"].get<std::size_t>());
  const char* per_camera[][3] = {{"frames", "fvv_camera_frames_total", "Frames recorded in the current take"},
                                 {"dropped", "fvv_camera_dropped_total", "Frames dropped by the recorder (no buffer or a write error)"},
                                 {"lost", "fvv_camera_lost_total", "Frames the camera or its link lost"},
                                 {"bytes", "fvv_camera_bytes_total", "Payload bytes recorded in the current take"},
                                 {"syncs", "fvv_camera_syncs_total", "fdatasyncs of the camera's log in the current take"},
                                 {"synced_frames", "fvv_camera_synced_frames_total",
                                  "Frames of the current take on the disk as of its log's last fdatasync (a power cut loses at most the rest)"}};
  for (const auto& m : per_camera) {
    metric(m[1], "counter", m[2]);
    for (const auto& c : s["cameras"]) {
      out += fmt::format("{}{{host=\"{}\",camera=\"{}\"}} {}\n", m[1], host, c["id"].get<std::string>(),
                         c[m[0]].get<std::uint64_t>());
    }
  }
  return out;
}

Result<Image> CaptureHost::preview(const std::string& camera_id) const {
  for (std::size_t i = 0; i < cameras_.size(); ++i) {
    if (cameras_[i]->config().id != camera_id) continue;
    std::lock_guard lock(previews_[i]->mutex);
    if (previews_[i]->taken_ns == 0) {
      return make_error(ErrorCode::kNotFound, "camera '{}': no frame yet", camera_id);
    }
    return previews_[i]->image;
  }
  return make_error(ErrorCode::kNotFound, "no camera '{}' on this host", camera_id);
}

}  // namespace fvv::daemon
