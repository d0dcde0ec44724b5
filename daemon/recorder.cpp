#include "daemon/recorder.h"

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <mutex>
#include <new>
#include <thread>

#include "core/log.h"

namespace fvv::daemon {

struct Recorder::Impl {
  struct Buffer {
    // Not zero-filled: a pool of hundreds of MiB would otherwise cost a second at start-up.
    std::unique_ptr<std::uint8_t[]> data;
    int camera = 0;
    FrameRecordMeta meta;
  };
  std::vector<std::unique_ptr<FrameLogWriter>> logs;
  std::vector<FrameLogHeader> headers;
  std::vector<Buffer> buffers;
  std::vector<std::size_t> free_list;
  // A writer thread and the logs it alone writes (camera % lanes): a thread's CRC and copy for
  // one log overlap another's write to the disk.
  struct Lane {
    std::deque<std::size_t> queue;
    std::condition_variable ready;
    std::vector<int> cameras;
    std::thread thread;
  };
  std::vector<std::unique_ptr<Lane>> lanes;
  std::size_t queued = 0;  // in all lanes
  mutable std::mutex mutex;
  bool done = false, finished = false;
  Status status, finish_status;
  RecorderStats stats;
  std::chrono::steady_clock::time_point last_drop_report{};
  std::uint64_t drops_since_report = 0;
  std::chrono::milliseconds flush_after{0}, sync_after{0};
  // Per log, written by its lane's thread only: when it got its first frame not yet handed to
  // the kernel, and its first frame not yet synced to the disk.
  using Clock = std::chrono::steady_clock;
  std::vector<Clock::time_point> unflushed_since, unsynced_since;

  // How long the writer waits for a frame before it looks at the deadlines (none: for ever).
  std::chrono::milliseconds poll_interval() const {
    std::chrono::milliseconds p{0};
    for (auto d : {flush_after, sync_after}) {
      if (d.count() > 0 && (p.count() == 0 || d / 2 < p)) p = std::max(d / 2, std::chrono::milliseconds(1));
    }
    return p;
  }

  // A write error stops the recording (later frames are dropped and counted).
  void fail(int camera, const Status& s) {
    if (status.ok()) {
      status = s;
      spdlog::error("recorder: writing camera '{}' failed, recording stops: {}",
                    stats.cameras[camera].id, s.error().message);
    }
  }

  // Hands every log's frames older than flush_after to the kernel (the lane's thread).
  void flush_old(const Lane& lane, Clock::time_point now) {
    for (const int c : lane.cameras) {
      if (unflushed_since[c] == Clock::time_point{} || now - unflushed_since[c] < flush_after) continue;
      unflushed_since[c] = {};
      Status s = logs[c]->flush();
      if (!s.ok()) {
        std::lock_guard lock(mutex);
        fail(c, s);
      }
    }
  }

  // Syncs every log whose oldest unsynced frame is sync_after old (the lane's thread): its bytes
  // go to the kernel first, so the flush deadline is met too.
  void sync_old(const Lane& lane, Clock::time_point now) {
    for (const int c : lane.cameras) {
      if (unsynced_since[c] == Clock::time_point{} || now - unsynced_since[c] < sync_after) continue;
      unsynced_since[c] = {};
      unflushed_since[c] = {};
      std::uint64_t appended = 0;
      {
        std::lock_guard lock(mutex);
        appended = stats.cameras[c].frames;  // this thread's appends: all of them are in the sync
      }
      Status s = logs[c]->sync();
      std::lock_guard lock(mutex);
      if (s.ok()) {
        ++stats.cameras[c].syncs;
        stats.cameras[c].synced_frames = appended;
      } else {
        fail(c, s);
      }
    }
  }

  void on_deadlines(const Lane& lane, Clock::time_point now) {
    if (sync_after.count() > 0) sync_old(lane, now);
    if (flush_after.count() > 0) flush_old(lane, now);
  }

  void run(Lane& lane) {
    const std::chrono::milliseconds poll = poll_interval();
    for (;;) {
      std::size_t b = 0;
      Status stopped;
      {
        std::unique_lock lock(mutex);
        if (poll.count() > 0) {
          lane.ready.wait_for(lock, poll, [&] { return !lane.queue.empty() || done; });
        } else {
          lane.ready.wait(lock, [&] { return !lane.queue.empty() || done; });
        }
        if (lane.queue.empty() && done) return;
        if (lane.queue.empty()) {
          lock.unlock();
          on_deadlines(lane, Clock::now());
          continue;
        }
        b = lane.queue.front();
        lane.queue.pop_front();
        stats.queued = --queued;
        stopped = status;
      }
      Buffer& buf = buffers[b];
      const int camera = buf.camera;
      const std::size_t bytes = headers[camera].frame_bytes();
      Status s = stopped.ok() ? logs[camera]->append(buf.meta, std::span<const std::uint8_t>(buf.data.get(), bytes))
                              : stopped;
      const auto now = Clock::now();
      if (s.ok()) {
        if (unflushed_since[camera] == Clock::time_point{}) unflushed_since[camera] = now;
        if (unsynced_since[camera] == Clock::time_point{}) unsynced_since[camera] = now;
      }
      {
        std::lock_guard lock(mutex);
        RecorderCameraStats& cs = stats.cameras[camera];
        if (s.ok()) {
          ++cs.frames;
          cs.bytes += bytes;
          cs.log_bytes = logs[camera]->bytes_written();
          cs.trigger_indices.push_back(buf.meta.trigger_index);
        } else {
          ++cs.dropped;
          fail(camera, s);
        }
        free_list.push_back(b);  // back in the pool before a flush or sync can take time
      }
      if (poll.count() > 0) on_deadlines(lane, now);
    }
  }
};

Recorder::Recorder() : impl_(std::make_unique<Impl>()) {}

Recorder::~Recorder() { (void)finish(); }

Result<std::unique_ptr<Recorder>> Recorder::create(const Session& session,
                                                   const std::vector<FrameLogHeader>& cameras,
                                                   const RecorderOptions& o) {
  std::unique_ptr<Recorder> r(new Recorder());
  Impl& m = *r->impl_;
  std::size_t largest = 0;
  for (const FrameLogHeader& h : cameras) largest = std::max(largest, h.frame_bytes());
  const std::size_t count = largest == 0 ? 0 : o.pool_bytes / largest;
  if (cameras.empty() || count < 2 * cameras.size()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "recording.buffer_pool_mb: {} MiB holds {} frames of {} bytes; at least 2 "
                      "per camera ({}) are needed",
                      o.pool_bytes >> 20, count, largest, 2 * cameras.size());
  }
  FrameLogWriterOptions wo;
  wo.buffer_bytes = o.write_buffer_bytes;
  wo.direct_io = o.o_direct;
  for (const FrameLogHeader& h : cameras) {
    FVV_ASSIGN_OR_RETURN(auto log, session.create_log(h.camera_id, LogKind::kTake, wo));
    m.logs.push_back(std::move(log));
    m.headers.push_back(h);
    RecorderCameraStats cs;
    cs.id = h.camera_id;
    m.stats.cameras.push_back(std::move(cs));
  }
  try {
    m.buffers.resize(count);
    for (std::size_t i = 0; i < count; ++i) {
      m.buffers[i].data = std::make_unique_for_overwrite<std::uint8_t[]>(largest);
      m.free_list.push_back(count - 1 - i);
    }
  } catch (const std::bad_alloc&) {
    return make_error(ErrorCode::kNoSpace,
                      "recording.buffer_pool_mb: cannot allocate {} MiB for the frame buffers "
                      "(this process's memory limit, or the PC's memory): a smaller pool",
                      (count * largest) >> 20);
  }
  m.stats.buffers = count;
  m.flush_after = o.flush_after;
  m.sync_after = o.sync_after;
  m.unflushed_since.assign(m.logs.size(), Impl::Clock::time_point{});
  m.unsynced_since.assign(m.logs.size(), Impl::Clock::time_point{});
  const std::size_t lanes = std::clamp<std::size_t>(o.writer_threads, 1, m.logs.size());
  for (std::size_t l = 0; l < lanes; ++l) m.lanes.push_back(std::make_unique<Impl::Lane>());
  for (std::size_t c = 0; c < m.logs.size(); ++c) m.lanes[c % lanes]->cameras.push_back(static_cast<int>(c));
  for (auto& lane : m.lanes) lane->thread = std::thread([&m, l = lane.get()] { m.run(*l); });
  return r;
}

void Recorder::submit(int camera, const FrameRecordMeta& meta, std::span<const std::uint8_t> pixels) {
  Impl& m = *impl_;
  std::unique_lock lock(m.mutex);
  if (camera < 0 || camera >= static_cast<int>(m.logs.size())) return;
  RecorderCameraStats& cs = m.stats.cameras[camera];
  cs.last_submitted = meta.trigger_index;
  if (m.free_list.empty() || !m.status.ok() || m.done ||
      pixels.size() != m.headers[camera].frame_bytes()) {
    ++cs.dropped;
    ++m.drops_since_report;
    const auto now = std::chrono::steady_clock::now();
    if (now - m.last_drop_report > std::chrono::seconds(1)) {
      spdlog::warn("recorder: DROPPING FRAMES: {} in the last second (camera '{}' at trigger {}): {}",
                   m.drops_since_report, cs.id, meta.trigger_index,
                   !m.status.ok() ? "the recording stopped after a write error"
                   : pixels.size() != m.headers[camera].frame_bytes()
                       ? "the frame has the wrong size"
                       : "the disk is not keeping up and the buffer pool is full");
      m.last_drop_report = now;
      m.drops_since_report = 0;
    }
    return;
  }
  const std::size_t b = m.free_list.back();
  m.free_list.pop_back();
  lock.unlock();
  // The copy happens outside the lock: the buffer belongs to this thread until it is queued.
  Impl::Buffer& buf = m.buffers[b];
  std::memcpy(buf.data.get(), pixels.data(), pixels.size());
  buf.camera = camera;
  buf.meta = meta;
  lock.lock();
  if (m.done) {  // finish() began during the copy: its writers may have gone
    ++cs.dropped;
    m.free_list.push_back(b);
    return;
  }
  Impl::Lane& lane = *m.lanes[static_cast<std::size_t>(camera) % m.lanes.size()];
  lane.queue.push_back(b);
  m.stats.queued = ++m.queued;
  m.stats.max_queued = std::max(m.stats.max_queued, m.queued);
  lane.ready.notify_one();
}

Status Recorder::status() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->status;
}

Status Recorder::finish() {
  Impl& m = *impl_;
  {
    std::lock_guard lock(m.mutex);
    if (m.finished) return m.finish_status;
    m.done = true;
    for (auto& lane : m.lanes) lane->ready.notify_one();
  }
  for (auto& lane : m.lanes) {
    if (lane->thread.joinable()) lane->thread.join();
  }
  Status first = m.status;
  for (auto& log : m.logs) {
    Status s = log->close();
    if (first.ok() && !s.ok()) first = s;
  }
  std::lock_guard lock(m.mutex);
  m.finished = true;
  m.finish_status = first;
  return first;
}

RecorderStats Recorder::stats() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->stats;
}

std::vector<RecorderLogProgress> Recorder::progress() const {
  std::lock_guard lock(impl_->mutex);
  std::vector<RecorderLogProgress> out;
  out.reserve(impl_->stats.cameras.size());
  for (const RecorderCameraStats& c : impl_->stats.cameras) {
    RecorderLogProgress p;
    p.log_bytes = c.log_bytes;
    p.frames = c.frames;
    if (c.last_submitted && !c.trigger_indices.empty() && *c.last_submitted > c.trigger_indices.back()) {
      p.behind = *c.last_submitted - c.trigger_indices.back();
    }
    out.push_back(p);
  }
  return out;
}

}  // namespace fvv::daemon
