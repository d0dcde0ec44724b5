// PulseGenerator: what the hardware generators ("gpiod" output line, "usb" FTDI bit-bang pin)
// share: a square pulse train at rate_hz from a thread that sleeps to absolute CLOCK_MONOTONIC
// deadlines (clock_nanosleep TIMER_ABSTIME, so the schedule never drifts), SCHED_FIFO when the
// process may have it, jitter measured, pulses the line did not carry reported by index.
//
// Pulse k rises at start + k / rate and falls half a period later (50 % duty). The start is the
// CLOCK_REALTIME time given to start() (or the options'), converted once to CLOCK_MONOTONIC, else
// the next whole 100 ms of CLOCK_REALTIME, as for the sim trigger, so that daemons armed together
// number their pulses alike. Subscribers get every pulse that reached the line, stamped with the
// host time midway through the write that raised it; jitter is that stamp's distance from the
// deadline.
//
// A subclass owns the device: open_output() before the first pulse, set_level() for each edge,
// close_output() after the last. When set_level() reports the device gone, the pulse is counted
// missing, and reopen() is tried every 500 ms between pulses (hot-plug) until it succeeds.
#pragma once

#include <atomic>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "trigger/trigger.h"

namespace fvv::trigger::detail {

// Asks for SCHED_FIFO at `priority` for the calling thread. "" on success, else why it was
// refused (no CAP_SYS_NICE / RLIMIT_RTPRIO: systemd's LimitRTPRIO= or the unit's user).
std::string request_realtime_priority(int priority);

// The CLOCK_MONOTONIC time of the CLOCK_REALTIME instant `realtime_ns` (both ns).
std::int64_t monotonic_from_realtime(std::int64_t realtime_ns);

// Without a given start: when a schedule's first pulse is due (CLOCK_REALTIME), the next whole
// 100 ms that is at least 50 ms away.
std::int64_t default_start_realtime_ns();

// What every backend's pulse thread shares: subscribers, the stats under a mutex, the thread.
// A subclass's destructor must call stop() first (its device goes before this base).
class TriggerThread : public Trigger {
 public:
  void subscribe(PulseCallback callback) final { callbacks_.push_back(std::move(callback)); }
  void stop() override;
  TriggerStats stats() const final;

 protected:
  // Starts `body` on the pulse thread with fresh stats (every start is a new take).
  Status launch(std::function<void()> body);
  bool stopping() const { return stop_; }
  // Delivers pulse `p` to the subscribers and counts it; `jitter_us` < 0: not measured.
  void deliver(const Pulse& p, double jitter_us);
  void record_missing(std::uint64_t index);
  // Pulses 0..k-1 of the schedule missing (a generator started late, a listener's first edge at
  // pulse k); at most 100,000 are listed, with a warning beyond.
  void record_missing_before(std::uint64_t k);
  void update(const std::function<void(TriggerStats&)>& fn);

 private:
  void note_index(std::uint64_t index);  // first_index; mutex_ held
  std::vector<PulseCallback> callbacks_;
  std::atomic<bool> stop_{false};
  mutable std::mutex mutex_;
  TriggerStats stats_;
  double jitter_sum_ = 0;
  std::uint64_t jitter_count_ = 0;
  std::thread thread_;
};

class PulseGenerator : public TriggerThread {
 public:
  explicit PulseGenerator(TriggerOptions options) : o_(std::move(options)) {}

  Status start(std::int64_t start_realtime_ns) final;
  void stop() final;

 protected:
  enum class Level { kOk, kGone };
  // Opens (or re-opens) the device and drives the line low. Errors name the device.
  virtual Status open_output() = 0;
  // Drives the line high or low; kGone when the device has disappeared (unplugged).
  virtual Level set_level(bool high) = 0;
  virtual void close_output() = 0;

  const TriggerOptions o_;

 private:
  void run(std::int64_t start_monotonic_ns);

  bool opened_ = false;
};

}  // namespace fvv::trigger::detail
