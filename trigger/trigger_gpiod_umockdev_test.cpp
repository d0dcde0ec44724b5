// The gpiod trigger against an emulated GPIO chip: real libgpiod opens /dev/gpiochip0 of an
// umockdev testbed, whose ioctls this test answers as the kernel's GPIO character device (uAPI
// v1) would: chip and line info, a line handle whose value writes are recorded with their time,
// and an edge-event request whose events the test writes itself, with kernel timestamps it
// chooses. Runs under umockdev-wrapper (main() re-executes itself), skips (77) without umockdev.
#include <fcntl.h>
#include <linux/gpio.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <filesystem>
#include <functional>
#include <mutex>
#include <set>
#include <thread>

#include <nlohmann/json.hpp>

#include "core/clock.h"
#include "tests/fake_gpio.h"
#include "trigger/tool_test_util.h"
#include "trigger/trigger.h"

namespace fvv::trigger {
namespace {

// A listener on line 5 of the fake chip at 100 Hz.
TriggerOptions listener_options() {
  TriggerOptions o;
  o.role = TriggerRole::kListener;
  o.rate_hz = 100;
  o.chip = "/dev/gpiochip0";
  o.line = 5;
  return o;
}

class GpiodTrigger : public ::testing::Test {
 protected:
  fvv::hwtest::UmockdevBed bed_;
  fvv::hwtest::FakeGpioChip chip_{bed_};
};

// Catches: a generator on the wrong line or with the wrong direction / initial level, edges
// that do not alternate high-low (a stuck line, or pulses of zero width), a schedule that
// drifts (relative sleeps), a pulse count that disagrees with what reached the line, pulse
// indices that skip or repeat, and jitter that is not measured.
TEST_F(GpiodTrigger, GeneratorDrivesASquarePulseTrainOnTheLine) {
  TriggerOptions o;
  o.role = TriggerRole::kGenerator;
  o.rate_hz = 100;
  o.chip = "gpiochip0";
  o.line = 3;
  auto trig = create_trigger("gpiod", o);
  ASSERT_TRUE(trig.ok()) << trig.error().message;
  EXPECT_EQ((*trig)->device(), "gpiochip0 line 3");
  std::mutex m;
  std::vector<Pulse> got;
  (*trig)->subscribe([&](const Pulse& p) {
    std::lock_guard l(m);
    got.push_back(p);
  });
  ASSERT_TRUE((*trig)->start(realtime_ns() + 200'000'000).ok());  // room for a late thread start
  std::this_thread::sleep_for(std::chrono::milliseconds(200 + 2000));
  (*trig)->stop();
  const TriggerStats s = (*trig)->stats();

  std::lock_guard lock(chip_.mutex);
  ASSERT_EQ(chip_.handle_requests.size(), 1u);
  const gpiohandle_request& req = chip_.handle_requests[0];
  EXPECT_EQ(req.lineoffsets[0], 3u);
  EXPECT_TRUE(req.flags & GPIOHANDLE_REQUEST_OUTPUT);
  EXPECT_EQ(req.default_values[0], 0);
  EXPECT_STREQ(req.consumer_label, "fvv-captured");

  ASSERT_GE(got.size(), 150u);
  EXPECT_EQ(s.pulses, got.size());
  for (std::size_t i = 1; i < got.size(); ++i) EXPECT_GT(got[i].index, got[i - 1].index);
  // (Pulses before the first delivered one are missing if the thread started late.)
  const auto missing_inside = static_cast<std::size_t>(std::count_if(
      s.missing.begin(), s.missing.end(), [&](std::uint64_t i) { return i >= got.front().index; }));
  EXPECT_EQ(got.back().index - got.front().index + 1, got.size() + missing_inside);
  // The line: high, low, high, low, ... one high per delivered pulse, low at the end.
  std::vector<std::int64_t> rises;
  std::int64_t high_ns = 0;
  for (std::size_t i = 0; i < chip_.writes.size(); ++i) {
    EXPECT_EQ(chip_.writes[i].value, i % 2 == 0 ? 1 : 0) << "write " << i;
    if (chip_.writes[i].value == 1) rises.push_back(chip_.writes[i].t_ns);
    if (chip_.writes[i].value == 0 && i > 0) high_ns += chip_.writes[i].t_ns - chip_.writes[i - 1].t_ns;
  }
  ASSERT_EQ(rises.size(), got.size());
  EXPECT_EQ(chip_.writes.back().value, 0);
  // On schedule: rise k at start + index_k * 10 ms with no accumulated drift. A late wake-up
  // (a loaded machine) only adds to single offsets; drift (relative sleeps) raises them all, so
  // compare the earliest offsets of the first and the last ten pulses.
  auto earliest_offset_ms = [&](std::size_t from, std::size_t to) {
    double best = 1e9;
    for (std::size_t i = from; i < to; ++i) {
      best = std::min(best, (rises[i] - rises[0]) / 1e6 - (got[i].index - got[0].index) * 10.0);
    }
    return best;
  };
  // (3 ms: the stamps are taken by the bed's normal-priority thread; relative sleeps of 10 ms,
  // drifting by 50 us or more a period, move 9 ms over these 190 periods.)
  EXPECT_LT(std::abs(earliest_offset_ms(rises.size() - 10, rises.size()) - earliest_offset_ms(0, 10)), 3.0);
  const double mean_high_ms = high_ns / 1e6 / static_cast<double>(rises.size());
  EXPECT_NEAR(mean_high_ms, 5.0, 2.0) << "50 % duty at 100 Hz";
  EXPECT_GT(s.jitter_mean_us, 0.0);
  EXPECT_GE(s.jitter_max_us, s.jitter_mean_us);
  EXPECT_EQ(s.realtime, s.warning.empty()) << s.warning;
  // CTest runs this case again with SCHED_FIFO impossible (no CAP_SYS_NICE, RLIMIT_RTPRIO 0):
  // the generator must still pulse, and say why it is not real-time.
  if (const char* expect = std::getenv("FVV_EXPECT_REALTIME"); expect && expect[0] == '0') {
    EXPECT_FALSE(s.realtime);
    EXPECT_NE(s.warning.find("SCHED_FIFO"), std::string::npos) << s.warning;
  }
}

// Catches: counting falling edges as pulses (or asking for both edges), a bounce counted as a
// pulse, timing pulses by read time instead of the kernel's timestamp, missing pulses that are
// not reported by index (or that shift every later index), and a listener on the wrong line.
TEST_F(GpiodTrigger, ListenerCountsRisingEdgesByKernelTimestamp) {
  auto trig = create_trigger("gpiod", listener_options());
  ASSERT_TRUE(trig.ok()) << trig.error().message;
  std::mutex m;
  std::vector<Pulse> got;
  (*trig)->subscribe([&](const Pulse& p) {
    std::lock_guard l(m);
    got.push_back(p);
  });
  ASSERT_TRUE((*trig)->start().ok());
  std::uint32_t flags = 0;
  {
    std::lock_guard lock(chip_.mutex);
    ASSERT_EQ(chip_.event_requests.size(), 1u);
    EXPECT_EQ(chip_.event_requests[0].lineoffset, 5u);
    EXPECT_TRUE(chip_.event_requests[0].handleflags & GPIOHANDLE_REQUEST_INPUT);
    flags = chip_.event_requests[0].eventflags;
  }
  // The wire: 40 pulses at 100 Hz, 6 ms wide; 5, 17 and 18 never arrive; pulse 30 bounces.
  const std::set<std::uint64_t> lost = {5, 17, 18};
  const std::int64_t t0 = monotonic_ns() - 2'000'000'000;  // in the past: read time differs
  std::vector<std::int64_t> truth;
  auto edge = [&](std::int64_t t, std::uint32_t id) {
    if (!(flags & (id == GPIOEVENT_EVENT_RISING_EDGE ? GPIOEVENT_REQUEST_RISING_EDGE
                                                     : GPIOEVENT_REQUEST_FALLING_EDGE))) {
      return;
    }
    gpioevent_data ev{};
    ev.timestamp = static_cast<std::uint64_t>(t);
    ev.id = id;
    ASSERT_EQ(::write(chip_.event_write_fd, &ev, sizeof(ev)), static_cast<ssize_t>(sizeof(ev)));
  };
  for (std::uint64_t k = 0; k < 40; ++k) {
    if (lost.count(k)) continue;
    const std::int64_t rise = t0 + static_cast<std::int64_t>(k) * 10'000'000 + (k % 3) * 40'000;
    truth.push_back(rise);
    edge(rise, GPIOEVENT_EVENT_RISING_EDGE);
    if (k == 30) {
      edge(rise + 500'000, GPIOEVENT_EVENT_FALLING_EDGE);
      edge(rise + 900'000, GPIOEVENT_EVENT_RISING_EDGE);
    }
    // 60 % duty: a falling edge counted as a pulse would not pass for a bounce.
    edge(rise + 6'000'000, GPIOEVENT_EVENT_FALLING_EDGE);
  }
  for (int i = 0; i < 100; ++i) {
    if ((*trig)->stats().pulses >= truth.size()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  (*trig)->stop();
  const TriggerStats s = (*trig)->stats();
  std::lock_guard l(m);
  ASSERT_EQ(got.size(), truth.size());
  std::size_t j = 0;
  for (std::uint64_t k = 0; k < 40; ++k) {
    if (lost.count(k)) continue;
    EXPECT_EQ(got[j].index, k);
    EXPECT_EQ(got[j].monotonic_ns, truth[j]) << "pulse " << k << ": not the kernel's timestamp";
    ++j;
  }
  EXPECT_EQ(s.missing, (std::vector<std::uint64_t>{5, 17, 18}));
  EXPECT_EQ(s.pulses, truth.size());
  EXPECT_EQ(s.last_index, 39u);
  EXPECT_NEAR(s.jitter_max_us, 80.0, 1.0);  // the 0/40/80 us offsets written above
}

// Catches: a listener armed for the rig's scheduled start that numbers pulses by arrival, not
// by the schedule: with its clock 2 ms behind the generator host's, pulse 0's edge comes
// "before" the start (it was dropped and every later pulse numbered one low); and a generator
// that starts 3 periods late (its first pulse is 3: pulses 0-2 are missing, not renumbered).
void scheduled_listener(fvv::hwtest::FakeGpioChip& chip_, std::int64_t offset_ns, std::uint64_t first_pulse) {
  auto trig = create_trigger("gpiod", listener_options());
  ASSERT_TRUE(trig.ok()) << trig.error().message;
  std::mutex m;
  std::vector<std::uint64_t> got;
  (*trig)->subscribe([&](const Pulse& p) {
    std::lock_guard l(m);
    got.push_back(p.index);
  });
  const std::int64_t start_mono = monotonic_ns() + 50'000'000;
  const std::int64_t start_real = start_mono + (realtime_ns() - monotonic_ns());
  ASSERT_TRUE((*trig)->start(start_real).ok());
  {
    std::lock_guard lock(chip_.mutex);
    ASSERT_FALSE(chip_.event_requests.empty());
  }
  for (std::uint64_t k = first_pulse; k < 10; ++k) {
    gpioevent_data ev{};
    ev.timestamp = static_cast<std::uint64_t>(start_mono + static_cast<std::int64_t>(k) * 10'000'000 + offset_ns);
    ev.id = GPIOEVENT_EVENT_RISING_EDGE;
    ASSERT_EQ(::write(chip_.event_write_fd, &ev, sizeof(ev)), static_cast<ssize_t>(sizeof(ev)));
  }
  for (int i = 0; i < 100 && (*trig)->stats().pulses < 10 - first_pulse; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  (*trig)->stop();
  const TriggerStats st = (*trig)->stats();
  std::vector<std::uint64_t> want, missing;
  for (std::uint64_t k = 0; k < 10; ++k) (k < first_pulse ? missing : want).push_back(k);
  std::lock_guard l(m);
  EXPECT_EQ(got, want) << "clock offset " << offset_ns << " ns, first pulse " << first_pulse;
  EXPECT_EQ(st.missing, missing);
  EXPECT_EQ(st.first_index, 0u);
}

TEST_F(GpiodTrigger, ScheduledListenerWithALaggingClock) { scheduled_listener(chip_, -2'000'000, 0); }
TEST_F(GpiodTrigger, ScheduledListenerOfALateGenerator) { scheduled_listener(chip_, +1'000'000, 3); }

// Catches: a chip that does not exist or a line beyond the chip accepted until the take, and
// errors that do not say what to check.
TEST_F(GpiodTrigger, WrongChipOrLineIsAClearError) {
  TriggerOptions o;
  o.role = TriggerRole::kGenerator;
  o.rate_hz = 30;
  o.chip = "gpiochip7";
  auto missing = create_trigger("gpiod", o);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
  EXPECT_NE(missing.error().message.find("gpiochip7"), std::string::npos) << missing.error().message;
  o.chip = "gpiochip0";
  o.line = 8;
  auto beyond = create_trigger("gpiod", o);
  ASSERT_FALSE(beyond.ok());
  EXPECT_EQ(beyond.error().code, ErrorCode::kOutOfRange);
  EXPECT_NE(beyond.error().message.find("0..7"), std::string::npos) << beyond.error().message;
}

// fvv-trigger watch (tool.h) on the emulated line: what a technician reads off the wire.
// Runs `fvv-trigger watch` on line 5 at 100 Hz for `seconds` while `wire` writes the edges.
testing::ToolRun watch_line(fvv::hwtest::FakeGpioChip& chip, const std::string& seconds,
                   const std::function<void(std::uint32_t flags)>& wire) {
  const std::atomic<bool> stop{false};
  testing::ToolRun r;
  std::thread tool([&] {
    r = testing::run_tool({"watch", "--backend", "gpiod", "--chip", "/dev/gpiochip0", "--line", "5", "--rate",
                           "100", "--seconds", seconds, "--json"},
                          stop);
  });
  std::uint32_t flags = 0;
  for (int i = 0; i < 200 && flags == 0; ++i) {
    {
      std::lock_guard lock(chip.mutex);
      if (!chip.event_requests.empty()) flags = chip.event_requests[0].eventflags;
    }
    if (flags == 0) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  // The tool drains the edges queued before its start() (not of this run), right after it
  // requests the line: the wire's edges come after that.
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  if (flags != 0) wire(flags);
  tool.join();
  EXPECT_NE(flags, 0u) << "the tool requested no edge events: " << r.err;
  return r;
}

// Writes rising edges at `period_ns` for pulses 0..n-1 except `lost`, and a bounce 0.9 ms after
// pulse `bounce` (none when -1).
void write_edges(fvv::hwtest::FakeGpioChip& chip, std::uint32_t flags, int n, std::int64_t period_ns,
                 const std::set<std::uint64_t>& lost, int bounce) {
  ASSERT_TRUE(flags & GPIOEVENT_REQUEST_RISING_EDGE);
  const std::int64_t t0 = monotonic_ns();
  auto edge = [&](std::int64_t t) {
    gpioevent_data ev{};
    ev.timestamp = static_cast<std::uint64_t>(t);
    ev.id = GPIOEVENT_EVENT_RISING_EDGE;
    ASSERT_EQ(::write(chip.event_write_fd, &ev, sizeof(ev)), static_cast<ssize_t>(sizeof(ev)));
  };
  for (int k = 0; k < n; ++k) {
    if (lost.count(static_cast<std::uint64_t>(k))) continue;
    edge(t0 + k * period_ns);
    if (k == bounce) edge(t0 + k * period_ns + 900'000);
  }
}

// Catches: a watch that counts the pulses but does not say which are missing (a loose contact
// on one PC's input looks like a good line), exits 0 with pulses missing, miscounts the rate
// between the first and the last pulse, or drops a bounce silently (a camera may take a frame
// on it).
TEST_F(GpiodTrigger, ToolWatchNamesTheMissingPulses) {
  const testing::ToolRun r = watch_line(chip_, "1.0", [&](std::uint32_t flags) {
    write_edges(chip_, flags, 40, 10'000'000, {5, 17, 18}, 30);
  });
  EXPECT_EQ(r.code, 1) << r.err;
  const auto j = nlohmann::json::parse(r.out, nullptr, false);
  ASSERT_TRUE(j.is_object()) << r.out;
  EXPECT_EQ(j["pulses"].get<int>(), 37);
  EXPECT_EQ(j["missing"].get<std::vector<std::uint64_t>>(), (std::vector<std::uint64_t>{5, 17, 18}));
  EXPECT_NEAR(j["measured_rate_hz"].get<double>(), 100.0, 0.01);
  EXPECT_NE(r.err.find("3 of 40 pulses missing"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("5, 17, 18"), std::string::npos) << r.err;
  EXPECT_EQ(j["glitches"].get<int>(), 1);
  EXPECT_NE(r.err.find("1 edges came within half a period"), std::string::npos) << r.err;
}

// Catches: a watch that passes a line pulsing at another rate than the rig's (95 Hz watched as
// 100 Hz: every interval rounds to one period, nothing is missing) with exit 0. (Judged over a
// second of pulses at least: 120 at 95 Hz.)
TEST_F(GpiodTrigger, ToolWatchOfALineAtAnotherRateFails) {
  const testing::ToolRun r = watch_line(chip_, "1.0", [&](std::uint32_t flags) {
    write_edges(chip_, flags, 120, 1'000'000'000 / 95, {}, -1);
  });
  EXPECT_EQ(r.code, 1) << r.err;
  const auto j = nlohmann::json::parse(r.out, nullptr, false);
  ASSERT_TRUE(j.is_object()) << r.out;
  EXPECT_TRUE(j["missing"].empty());
  EXPECT_NEAR(j["measured_rate_hz"].get<double>(), 95.0, 0.1);
  EXPECT_NE(r.err.find("not the 100 Hz expected"), std::string::npos) << r.err;
}

// Catches: a watch of a dead line (nothing wired, the generator not running) that ends with
// exit 0 and "0 missing".
TEST_F(GpiodTrigger, ToolWatchOfADeadLineFails) {
  const testing::ToolRun r = watch_line(chip_, "0.3", [](std::uint32_t) {});
  EXPECT_EQ(r.code, 1) << r.err;
  EXPECT_NE(r.err.find("no pulse in"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("wiring"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace fvv::trigger

int main(int argc, char** argv) {
  fvv::hwtest::ensure_umockdev_preload(argc, argv);
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
