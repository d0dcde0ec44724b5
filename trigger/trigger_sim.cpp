// The "sim" trigger: a pulse schedule on CLOCK_REALTIME from a shared start time (pulse k at
// start + k / rate), delivered by a thread that sleeps to absolute deadlines. Several daemons on
// one machine given the same start see the same pulse indices, like cameras on one wire.
#include <time.h>

#include "core/clock.h"
#include <algorithm>
#include <atomic>
#include <cmath>
#include <mutex>
#include <set>
#include <thread>

#include "trigger/trigger.h"

namespace fvv::trigger {
namespace {

class SimTrigger final : public Trigger {
 public:
  explicit SimTrigger(TriggerOptions o) : o_(std::move(o)), missing_(o_.missing.begin(), o_.missing.end()) {}
  ~SimTrigger() override { stop(); }

  std::string_view backend() const override { return "sim"; }
  std::string device() const override { return ""; }
  void subscribe(PulseCallback callback) override { callbacks_.push_back(std::move(callback)); }

  Status start(std::int64_t start_realtime_ns) override {
    if (thread_.joinable()) return make_error(ErrorCode::kInvalidArgument, "sim trigger: already started");
    {
      std::lock_guard lock(mutex_);
      stats_ = {};  // every start is a new take
    }
    start_ns_ = start_realtime_ns != 0 ? start_realtime_ns : o_.start_realtime_ns;
    if (start_ns_ == 0) {
      const std::int64_t step = 100'000'000;
      start_ns_ = (realtime_ns() / step + 1) * step;
    }
    stop_ = false;
    thread_ = std::thread([this] { run(); });
    return {};
  }

  void stop() override {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }

  TriggerStats stats() const override {
    std::lock_guard lock(mutex_);
    return stats_;
  }

 private:
  void run() {
    const double period_ns = 1e9 / o_.rate_hz;
    // A schedule that started before now (a daemon joining late) continues at the next pulse.
    std::uint64_t k = 0;
    const std::int64_t now = realtime_ns();
    if (now > start_ns_) k = static_cast<std::uint64_t>(std::ceil((now - start_ns_) / period_ns));
    double jitter_sum = 0;
    while (!stop_) {
      const std::int64_t due = start_ns_ + static_cast<std::int64_t>(std::llround(k * period_ns));
      timespec ts{static_cast<time_t>(due / 1'000'000'000), static_cast<long>(due % 1'000'000'000)};
      // Short sleeps so stop() is prompt even at low rates.
      const std::int64_t left = due - realtime_ns();
      if (left > 50'000'000) {
        timespec nap{0, 50'000'000};
        clock_nanosleep(CLOCK_MONOTONIC, 0, &nap, nullptr);
        continue;
      }
      while (clock_nanosleep(CLOCK_REALTIME, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
      }
      if (stop_) break;
      Pulse p;
      p.index = k;
      p.realtime_ns = realtime_ns();
      p.monotonic_ns = monotonic_ns();
      const bool carried = missing_.count(k) == 0;
      if (carried) {
        for (const auto& cb : callbacks_) cb(p);
      }
      {
        std::lock_guard lock(mutex_);
        if (carried) {
          const double jitter_us = std::abs(static_cast<double>(p.realtime_ns - due)) / 1e3;
          ++stats_.pulses;
          stats_.last_index = k;
          jitter_sum += jitter_us;
          stats_.jitter_mean_us = jitter_sum / static_cast<double>(stats_.pulses);
          stats_.jitter_max_us = std::max(stats_.jitter_max_us, jitter_us);
        } else {
          stats_.missing.push_back(k);
        }
      }
      ++k;
    }
  }

  const TriggerOptions o_;
  const std::set<std::uint64_t> missing_;
  std::vector<PulseCallback> callbacks_;
  std::int64_t start_ns_ = 0;
  std::atomic<bool> stop_{false};
  mutable std::mutex mutex_;
  TriggerStats stats_;
  std::thread thread_;
};

}  // namespace

namespace detail {
Result<std::unique_ptr<Trigger>> make_sim_trigger(const TriggerOptions& options) {
  if (options.role != TriggerRole::kGenerator) {
    return make_error(ErrorCode::kUnsupported,
                      "sim trigger: only role = \"generator\" (the schedule is the line; there "
                      "is nothing to listen to)");
  }
  return std::unique_ptr<Trigger>(new SimTrigger(options));
}
}  // namespace detail

}  // namespace fvv::trigger
