// The "sim" trigger: a pulse schedule on CLOCK_REALTIME from a shared start time (pulse k at
// start + k / rate), delivered by a thread that sleeps to absolute deadlines. Several daemons on
// one machine given the same start see the same pulse indices, like cameras on one wire.
#include <time.h>

#include "core/clock.h"
#include <algorithm>
#include <cmath>
#include <set>

#include "trigger/pulse_generator.h"
#include "trigger/trigger.h"

namespace fvv::trigger {
namespace {

class SimTrigger final : public detail::TriggerThread {
 public:
  explicit SimTrigger(TriggerOptions o) : o_(std::move(o)), missing_(o_.missing.begin(), o_.missing.end()) {}
  ~SimTrigger() override { stop(); }

  std::string_view backend() const override { return "sim"; }
  std::string device() const override { return ""; }

  Status start(std::int64_t start_realtime_ns) override {
    std::int64_t start = start_realtime_ns != 0 ? start_realtime_ns : o_.start_realtime_ns;
    if (start == 0) start = detail::default_start_realtime_ns();
    return launch([this, start] { run(start); });
  }

 private:
  void run(std::int64_t start_ns) {
    const double period_ns = 1e9 / o_.rate_hz;
    // A schedule that started before now (a daemon joining late) continues at the next pulse.
    std::uint64_t k = 0;
    const std::int64_t now = realtime_ns();
    if (now > start_ns) k = static_cast<std::uint64_t>(std::ceil((now - start_ns) / period_ns));
    record_missing_before(k);  // the take's, too late for
    while (!stopping()) {
      const std::int64_t due = start_ns + static_cast<std::int64_t>(std::llround(k * period_ns));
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
      if (stopping()) break;
      Pulse p;
      p.index = k;
      p.realtime_ns = realtime_ns();
      p.monotonic_ns = monotonic_ns();
      if (missing_.count(k) == 0) {
        deliver(p, std::abs(static_cast<double>(p.realtime_ns - due)) / 1e3);
      } else {
        record_missing(k);
      }
      ++k;
    }
  }

  const TriggerOptions o_;
  const std::set<std::uint64_t> missing_;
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
