// Host clocks in nanoseconds (ARCHITECTURE.md, "Time": every frame carries CLOCK_MONOTONIC and
// CLOCK_REALTIME at arrival).
#pragma once

#include <time.h>

#include <cstdint>

namespace fvv {

inline std::int64_t clock_ns(clockid_t clock) {
  timespec ts{};
  ::clock_gettime(clock, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}
inline std::int64_t monotonic_ns() { return clock_ns(CLOCK_MONOTONIC); }
inline std::int64_t realtime_ns() { return clock_ns(CLOCK_REALTIME); }

}  // namespace fvv
