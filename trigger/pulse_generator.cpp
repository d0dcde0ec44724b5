#include "trigger/pulse_generator.h"

#include <pthread.h>
#include <sched.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>

#include "core/clock.h"
#include "core/log.h"

namespace fvv::trigger::detail {
namespace {

void sleep_until_monotonic(std::int64_t t_ns) {
  const timespec ts{static_cast<time_t>(t_ns / 1'000'000'000), static_cast<long>(t_ns % 1'000'000'000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

constexpr std::int64_t kReopenEveryNs = 500'000'000;

}  // namespace

std::string request_realtime_priority(int priority) {
  sched_param param{};
  param.sched_priority = priority;
  const int err = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param);
  if (err == 0) return "";
  return fmt::format("SCHED_FIFO priority {} refused ({}); the pulse thread runs at normal "
                     "priority and its jitter may grow under load (give the service "
                     "LimitRTPRIO=50 or CAP_SYS_NICE)",
                     priority, std::strerror(err));
}

std::int64_t monotonic_from_realtime(std::int64_t realtime) {
  // The offset between the clocks, read as a bracketed pair so a preemption does not skew it.
  const std::int64_t m0 = monotonic_ns();
  const std::int64_t r = realtime_ns();
  const std::int64_t m1 = monotonic_ns();
  return realtime - r + (m0 + m1) / 2;
}

void TriggerThread::stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

TriggerStats TriggerThread::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

Status TriggerThread::launch(std::function<void()> body) {
  if (thread_.joinable()) {
    return make_error(ErrorCode::kInvalidArgument, "{} trigger: already started", backend());
  }
  {
    std::lock_guard lock(mutex_);
    stats_ = {};
    jitter_sum_ = 0;
    jitter_count_ = 0;
  }
  stop_ = false;
  thread_ = std::thread(std::move(body));
  return {};
}

void TriggerThread::deliver(const Pulse& p, double jitter_us) {
  for (const auto& cb : callbacks_) cb(p);
  std::lock_guard lock(mutex_);
  note_index(p.index);
  ++stats_.pulses;
  stats_.last_index = p.index;
  if (jitter_us >= 0) {
    jitter_sum_ += jitter_us;
    ++jitter_count_;
    stats_.jitter_mean_us = jitter_sum_ / static_cast<double>(jitter_count_);
    stats_.jitter_max_us = std::max(stats_.jitter_max_us, jitter_us);
  }
}

std::int64_t default_start_realtime_ns() {
  // The next whole 100 ms at least 50 ms from now: the pulse thread is running by then.
  const std::int64_t step = 100'000'000;
  return ((realtime_ns() + 50'000'000) / step + 1) * step;
}

void TriggerThread::note_index(std::uint64_t index) {
  const bool first = stats_.pulses == 0 && stats_.missing.empty();
  stats_.first_index = first ? index : std::min(stats_.first_index, index);
}

void TriggerThread::record_missing(std::uint64_t index) {
  std::lock_guard lock(mutex_);
  note_index(index);
  stats_.missing.push_back(index);
}

void TriggerThread::record_missing_before(std::uint64_t k) {
  constexpr std::uint64_t kMostListed = 100'000;  // an hour at 30 Hz
  for (std::uint64_t i = 0; i < std::min(k, kMostListed); ++i) record_missing(i);
  if (k > kMostListed) {
    update([&](TriggerStats& st) {
      st.warning = fmt::format("the first pulse came {} pulses after the scheduled start; only "
                               "the first {} are listed missing", k, kMostListed);
    });
  }
}

void TriggerThread::update(const std::function<void(TriggerStats&)>& fn) {
  std::lock_guard lock(mutex_);
  fn(stats_);
}

Status PulseGenerator::start(std::int64_t start_realtime_ns) {
  FVV_TRY(open_output());
  std::int64_t start = start_realtime_ns != 0 ? start_realtime_ns : o_.start_realtime_ns;
  if (start == 0) start = detail::default_start_realtime_ns();
  const std::int64_t start_mono = monotonic_from_realtime(start);
  FVV_TRY(launch([this, start_mono] { run(start_mono); }));
  opened_ = true;
  return {};
}

void PulseGenerator::stop() {
  TriggerThread::stop();
  if (opened_) close_output();
  opened_ = false;
}

void PulseGenerator::run(std::int64_t start_ns) {
  const std::string refused = request_realtime_priority(50);
  update([&](TriggerStats& s) {
    s.realtime = refused.empty();
    s.warning = refused;
  });
  if (!refused.empty()) spdlog::warn("{} trigger ({}): {}", backend(), device(), refused);

  const double period_ns = 1e9 / o_.rate_hz;
  auto rise_due = [&](std::uint64_t k) {
    return start_ns + static_cast<std::int64_t>(std::llround(static_cast<double>(k) * period_ns));
  };
  // A schedule that started before now (a daemon armed late) continues at the next pulse; the
  // pulses it was too late for are the take's too: missing.
  std::uint64_t k = 0;
  if (const std::int64_t now = monotonic_ns(); now > start_ns) {
    k = static_cast<std::uint64_t>(std::ceil(static_cast<double>(now - start_ns) / period_ns));
  }
  record_missing_before(k);
  bool gone = false;
  std::int64_t next_reopen_ns = 0;
  auto try_reopen = [&](std::uint64_t k_next) {
    if (!gone || monotonic_ns() < next_reopen_ns) return;
    next_reopen_ns = monotonic_ns() + kReopenEveryNs;
    if (open_output().ok()) {
      gone = false;
      spdlog::warn("{} trigger ({}): the device is back; pulsing again from pulse {}", backend(),
                   device(), k_next);
    }
  };
  auto lost_device = [&](std::uint64_t at) {
    gone = true;
    next_reopen_ns = monotonic_ns() + kReopenEveryNs;
    spdlog::error("{} trigger ({}): the device disappeared at pulse {}; counting pulses as "
                  "missing and re-opening it every {} ms",
                  backend(), device(), at, kReopenEveryNs / 1'000'000);
    close_output();
    update([](TriggerStats& s) { ++s.disconnects; });
  };
  while (!stopping()) {
    const std::int64_t due = rise_due(k);
    // Sleep in slices of at most 50 ms so that stop() is prompt at low rates; a lost device
    // is re-opened in the slack before a deadline.
    if (const std::int64_t now = monotonic_ns(); due - now > 50'000'000) {
      try_reopen(k);
      sleep_until_monotonic(std::min(due - 40'000'000, now + 50'000'000));
      continue;
    }
    try_reopen(k);
    sleep_until_monotonic(due);
    if (stopping()) break;
    const std::int64_t before_ns = monotonic_ns();
    if (!gone && set_level(true) == Level::kGone) lost_device(k);
    if (gone) {
      record_missing(k);
      ++k;
      continue;
    }
    Pulse p;
    p.index = k;
    // The edge happened during the write: stamp the middle of it (a USB write takes ~0.1-1 ms).
    const std::int64_t after_ns = monotonic_ns();
    p.monotonic_ns = before_ns + (after_ns - before_ns) / 2;
    p.realtime_ns = realtime_ns() - (after_ns - p.monotonic_ns);
    deliver(p, std::abs(static_cast<double>(p.monotonic_ns - due)) / 1e3);
    sleep_until_monotonic(due + static_cast<std::int64_t>(period_ns / 2));
    if (set_level(false) == Level::kGone) lost_device(k);
    ++k;
    // Woken so late that whole periods went by: those pulses never reached the line.
    while (!stopping() && monotonic_ns() > rise_due(k) + static_cast<std::int64_t>(period_ns / 2)) {
      record_missing(k);
      ++k;
    }
  }
  // The loop ends between pulses: the line is already low.
}

}  // namespace fvv::trigger::detail
