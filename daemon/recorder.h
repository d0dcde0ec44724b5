// The recorder: frames from the camera threads into the session's frame logs, without ever
// blocking a camera thread. Each submitted frame is copied into a buffer of a bounded pool
// (sized from the config) and queued; writer threads (two by default, each with its own logs)
// append the frames, which gather them into large (optionally O_DIRECT, block-aligned) writes. When the pool is empty
// because the disk cannot keep up, the frame is dropped, counted per camera and reported
// loudly, and recording goes on. A write error (a full disk) stops the recording: status()
// returns it, later frames are counted as dropped (a frame another writer thread is writing at
// that moment is still written), and every frame written before it stays readable.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/frame_log.h"
#include "core/result.h"
#include "core/session.h"

namespace fvv::daemon {

struct RecorderOptions {
  std::size_t pool_bytes = 256u << 20;         // all frame buffers together
  bool o_direct = false;                       // frame logs opened with O_DIRECT
  std::size_t write_buffer_bytes = 4u << 20;   // per log: bytes gathered into one write
  // A log's gathered bytes go to the kernel at the latest this long after its first unwritten
  // frame, full buffer or not: a daemon killed (SIGKILL, a crash) loses at most this much of a
  // slow camera's take, which `fvv recover` cannot bring back. 0: only when the buffer is full
  // (or a sync, below, is due).
  std::chrono::milliseconds flush_after{200};
  // A log with frames the kernel holds but the disk may not (page cache, the inode's new size,
  // the drive's write cache) is fdatasync'ed at the latest this long after the first of them: a
  // power cut loses at most this much more of the take than a kill does (without it: through
  // the page cache, the kernel's writeback delay, about 30 s; with O_DIRECT, the file's new
  // length until the file system's next journal commit). 0: leave it to the kernel (and close()).
  std::chrono::milliseconds sync_after{1000};
  // Writer threads, each appending to its own logs (camera i to thread i % N; at most one per
  // camera): one thread's copying and CRC overlap another's writes.
  std::size_t writer_threads = 2;
};

struct RecorderCameraStats {
  std::string id;
  std::uint64_t frames = 0;   // appended to the log
  std::uint64_t dropped = 0;  // lost: no free buffer, or after a write error
  std::uint64_t bytes = 0;    // payload bytes appended
  std::uint64_t log_bytes = 0;  // the log file's length so far (header, records, padding; buffered bytes too)
  std::uint64_t syncs = 0;    // fdatasyncs of the log during the take (sync_after)
  std::uint64_t synced_frames = 0;  // frames on the disk as of the last of them
  std::vector<std::uint64_t> trigger_indices;  // of the frames appended, in order
  // The trigger index of the last frame the camera handed in (queued or dropped): what it has
  // delivered, whether or not the disk has it yet.
  std::optional<std::uint64_t> last_submitted;
};

// A log's progress, without stats()' lists of every frame (cheap enough to ask every 100 ms).
struct RecorderLogProgress {
  std::uint64_t log_bytes = 0;  // as RecorderCameraStats
  std::uint64_t frames = 0;
  // Pulses the camera has handed in past the log's last frame: at most that many frames still
  // to be written (queued; fewer where pulses were missed or frames dropped).
  std::uint64_t behind = 0;
};

struct RecorderStats {
  std::vector<RecorderCameraStats> cameras;
  std::size_t queued = 0;       // frames waiting for the writer now
  std::size_t max_queued = 0;   // the most that ever waited
  std::size_t buffers = 0;      // frame buffers in the pool
};

class Recorder {
 public:
  // One take log per entry of `cameras` (their headers give id, format and size) in `session`.
  // kInvalidArgument when the pool cannot hold two frames per camera.
  static Result<std::unique_ptr<Recorder>> create(const Session& session,
                                                  const std::vector<FrameLogHeader>& cameras,
                                                  const RecorderOptions& options);
  ~Recorder();

  // From a camera thread: copies the frame (exactly its header's frame_bytes()) into a free
  // buffer and queues it, or counts a drop. Never waits for the disk.
  void submit(int camera, const FrameRecordMeta& meta, std::span<const std::uint8_t> pixels);

  // The first write error (kNoSpace for a full disk), or OK.
  Status status() const;
  // Writes everything queued, closes the logs (index and footer), stops the writer. Returns the
  // first error. Idempotent.
  Status finish();
  RecorderStats stats() const;
  std::vector<RecorderLogProgress> progress() const;

 private:
  Recorder();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fvv::daemon
