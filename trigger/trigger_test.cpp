#include "trigger/trigger.h"

#include "core/clock.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <time.h>

#include <chrono>
#include <mutex>
#include <thread>

namespace fvv::trigger {
namespace {

struct Received {
  std::mutex mutex;
  std::vector<Pulse> pulses;
};

// Catches: a schedule that drifts (pulses timed by relative sleeps), indices that skip or repeat,
// missing pulses that are delivered anyway or not reported by index, and two daemons with the
// same start that disagree about which pulse is which (frames are matched by index across hosts).
// Timing judged as a loaded machine under a sanitizer allows (a thread may wake tens of ms
// late now and then): drift as the earliest lateness of the last 10 pulses against that of the
// first 10 (about 140 pulses apart: relative sleeps of 10 ms, drifting by 50 us or more a
// pulse, move 7 ms), the two triggers' agreement by the median difference of one index's times.
TEST(SimTrigger, TwoTriggersShareTheScheduleAndReportMissingPulses) {
  TriggerOptions o;
  o.rate_hz = 100;
  o.start_realtime_ns = realtime_ns() + 300'000'000;
  o.missing = {7, 20};
  auto a = create_trigger("sim", o);
  o.missing = {};
  auto b = create_trigger("sim", o);
  ASSERT_TRUE(a.ok() && b.ok());
  Received ra, rb;
  (*a)->subscribe([&](const Pulse& p) { std::lock_guard l(ra.mutex); ra.pulses.push_back(p); });
  (*b)->subscribe([&](const Pulse& p) { std::lock_guard l(rb.mutex); rb.pulses.push_back(p); });
  ASSERT_TRUE((*a)->start().ok());
  ASSERT_TRUE((*b)->start().ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(300 + 1500));
  (*a)->stop();
  (*b)->stop();
  ASSERT_GE(rb.pulses.size(), 100u);
  std::vector<double> late_ms;
  for (size_t i = 0; i < rb.pulses.size(); ++i) {
    EXPECT_EQ(rb.pulses[i].index, i);
    // On schedule: pulse k at start + 10 ms k, never early.
    late_ms.push_back((rb.pulses[i].realtime_ns - o.start_realtime_ns - 10'000'000.0 * i) / 1e6);
    EXPECT_GT(late_ms.back(), -0.1) << i;
    EXPECT_LT(late_ms.back(), 250) << i;
  }
  const double first = *std::min_element(late_ms.begin(), late_ms.begin() + 10);
  const double last = *std::min_element(late_ms.end() - 10, late_ms.end());
  EXPECT_LT(last - first, 2.0) << "the schedule drifts";
  for (const Pulse& p : ra.pulses) EXPECT_TRUE(p.index != 7 && p.index != 20) << p.index;
  EXPECT_EQ((*a)->stats().missing, (std::vector<std::uint64_t>{7, 20}));
  EXPECT_TRUE((*b)->stats().missing.empty());
  // The same index arrives at the same time on both.
  std::vector<std::int64_t> apart;
  for (const Pulse& p : ra.pulses) {
    if (p.index < rb.pulses.size()) apart.push_back(std::abs(p.realtime_ns - rb.pulses[p.index].realtime_ns));
  }
  ASSERT_GE(apart.size(), 20u);
  std::nth_element(apart.begin(), apart.begin() + apart.size() / 2, apart.end());
  EXPECT_LT(apart[apart.size() / 2], 5'000'000) << "median ns apart";
  EXPECT_EQ((*b)->stats().pulses, rb.pulses.size());
}

// Catches: a registry that accepts an unknown backend or a nonsense rate, or a sim "listener"
// that silently produces pulses nobody sent.
TEST(SimTrigger, BadOptionsAreClearErrors) {
  TriggerOptions o;
  o.rate_hz = 30;
  auto unknown = create_trigger("gpio", o);
  ASSERT_FALSE(unknown.ok());
  EXPECT_EQ(unknown.error().code, ErrorCode::kNotFound);
  EXPECT_NE(unknown.error().message.find("sim"), std::string::npos) << unknown.error().message;
  o.rate_hz = 0;
  EXPECT_EQ(create_trigger("sim", o).error().code, ErrorCode::kInvalidArgument);
  o.rate_hz = 30;
  o.role = TriggerRole::kListener;
  EXPECT_EQ(create_trigger("sim", o).error().code, ErrorCode::kUnsupported);
}

}  // namespace
}  // namespace fvv::trigger
