// The "gpiod" trigger: one GPIO line through libgpiod's v1 API (libgpiod 1.6, the kernel's GPIO
// character device /dev/gpiochipN).
//
// Generator: the line is requested as an output (low) and driven as a square pulse train by
// PulseGenerator (pulse_generator.h): high at every pulse's deadline, low half a period later.
//
// Listener: the line is requested for rising-edge events only; the kernel stamps each edge
// (CLOCK_MONOTONIC since Linux 5.7) and those stamps, not the time the event is read, time the
// pulses. The first rising edge after start() is pulse 0 (or the first at or after the start
// time given to start()); after that an interval of n periods (rounded; anything above 1.5
// periods) means the n - 1 pulses between were not seen: they are reported by index in
// stats().missing and the next edge takes index + n, so frames keep the right pulse number. An
// edge less than half a period after the previous one is a glitch (contact bounce, crosstalk)
// and is ignored.
#include <gpiod.h>
#include <time.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <memory>

#include "core/clock.h"
#include "trigger/pulse_generator.h"
#include "trigger/trigger.h"

namespace fvv::trigger {
namespace {

struct ChipCloser {
  void operator()(gpiod_chip* c) const { gpiod_chip_close(c); }
};
using ChipPtr = std::unique_ptr<gpiod_chip, ChipCloser>;

// A requested line: released (and so handed back to the kernel) with its owner.
class RequestedLine {
 public:
  RequestedLine() = default;
  RequestedLine(ChipPtr chip, gpiod_line* line) : chip_(std::move(chip)), line_(line) {}
  RequestedLine(RequestedLine&& o) noexcept : chip_(std::move(o.chip_)), line_(std::exchange(o.line_, nullptr)) {}
  RequestedLine& operator=(RequestedLine&& o) noexcept {
    reset();
    chip_ = std::move(o.chip_);
    line_ = std::exchange(o.line_, nullptr);
    return *this;
  }
  ~RequestedLine() { reset(); }
  void reset() {
    if (line_) gpiod_line_release(line_);
    line_ = nullptr;
    chip_.reset();
  }
  gpiod_line* get() const { return line_; }
  explicit operator bool() const { return line_ != nullptr; }

 private:
  ChipPtr chip_;
  gpiod_line* line_ = nullptr;
};

std::string describe(const TriggerOptions& o) { return fmt::format("{} line {}", o.chip, o.line); }

// Opens the chip and requests the line, as an output (low) or for rising edges.
Result<RequestedLine> request_line(const TriggerOptions& o) {
  ChipPtr chip(gpiod_chip_open_lookup(o.chip.c_str()));
  if (!chip) {
    return make_error(ErrorCode::kNotFound,
                      "gpiod trigger: cannot open GPIO chip '{}': {} (check `gpiodetect`, and that "
                      "the fvv user may open /dev/gpiochip*: systemd/70-fvv.rules)",
                      o.chip, std::strerror(errno));
  }
  const unsigned lines = gpiod_chip_num_lines(chip.get());
  if (o.line < 0 || static_cast<unsigned>(o.line) >= lines) {
    return make_error(ErrorCode::kOutOfRange,
                      "gpiod trigger: {} has lines 0..{}, not {} (check `gpioinfo {}`)", o.chip,
                      lines == 0 ? 0 : lines - 1, o.line, o.chip);
  }
  gpiod_line* line = gpiod_chip_get_line(chip.get(), static_cast<unsigned>(o.line));
  if (!line) {
    return make_error(ErrorCode::kIo, "gpiod trigger: {}: {}", describe(o), std::strerror(errno));
  }
  const int r = o.role == TriggerRole::kGenerator ? gpiod_line_request_output(line, o.consumer.c_str(), 0)
                                                  : gpiod_line_request_rising_edge_events(line, o.consumer.c_str());
  if (r != 0) {
    const int err = errno;
    return make_error(err == EBUSY ? ErrorCode::kBusy : ErrorCode::kIo,
                      "gpiod trigger: cannot request {} as {}: {}{}", describe(o),
                      o.role == TriggerRole::kGenerator ? "an output" : "an edge-event input",
                      std::strerror(err),
                      err == EBUSY ? " (another program holds it: `gpioinfo` names the consumer)" : "");
  }
  return RequestedLine(std::move(chip), line);
}

class GpiodGenerator final : public detail::PulseGenerator {
 public:
  using PulseGenerator::PulseGenerator;
  ~GpiodGenerator() override { stop(); }
  std::string_view backend() const override { return "gpiod"; }
  std::string device() const override { return describe(o_); }

  // Requests the line now, so that a wrong chip or a busy line is a config error before a take.
  Status open_output() override {
    if (line_) return {};
    FVV_ASSIGN_OR_RETURN(line_, request_line(o_));
    return {};
  }

 private:
  Level set_level(bool high) override {
    // A GPIO chip does not go away while its line is requested; a failed write is a broken
    // line (the chip's driver was unbound): report it like an unplugged USB device.
    return gpiod_line_set_value(line_.get(), high ? 1 : 0) == 0 ? Level::kOk : Level::kGone;
  }
  void close_output() override { line_.reset(); }

  RequestedLine line_;
};

class GpiodListener final : public detail::TriggerThread {
 public:
  explicit GpiodListener(TriggerOptions o) : o_(std::move(o)) {}
  ~GpiodListener() override { stop(); }

  std::string_view backend() const override { return "gpiod"; }
  std::string device() const override { return describe(o_); }

  Status open() {
    if (line_) return {};
    FVV_ASSIGN_OR_RETURN(line_, request_line(o_));
    return {};
  }

  Status start(std::int64_t start_realtime_ns) override {
    FVV_TRY(open());
    const std::int64_t start = start_realtime_ns != 0 ? start_realtime_ns : o_.start_realtime_ns;
    const std::int64_t not_before = start != 0 ? detail::monotonic_from_realtime(start) : 0;
    // Edges that waited in the kernel's queue from before this start are not of this take.
    const timespec zero{0, 0};
    gpiod_line_event ev{};
    while (gpiod_line_event_wait(line_.get(), &zero) == 1 && gpiod_line_event_read(line_.get(), &ev) == 0) {
    }
    return launch([this, not_before] { run(not_before); });
  }

 private:
  void run(std::int64_t not_before_ns) {
    const double period_ns = 1e9 / o_.rate_hz;
    const timespec slice{0, 100'000'000};  // so that stop() is prompt
    bool first = true;
    std::uint64_t index = 0;
    std::int64_t last_ns = 0;
    while (!stopping()) {
      const int w = gpiod_line_event_wait(line_.get(), &slice);
      if (w < 0) {
        const std::string why = fmt::format("waiting for edges on {} failed: {}", describe(o_), std::strerror(errno));
        update([&](TriggerStats& s) { s.warning = why; });
        return;
      }
      gpiod_line_event ev{};
      if (w == 0 || gpiod_line_event_read(line_.get(), &ev) != 0) continue;
      if (ev.event_type != GPIOD_LINE_EVENT_RISING_EDGE) continue;
      const std::int64_t t = static_cast<std::int64_t>(ev.ts.tv_sec) * 1'000'000'000 + ev.ts.tv_nsec;
      // With a scheduled start (the rig's), pulse k is due at start + k periods on the
      // generator's clock: edges are numbered by that schedule, within half a period, so a
      // listener whose clock lags the generator host's (by more than the edge latency, which
      // dropped pulse 0 and numbered every later one a pulse low) or a generator that started
      // late (pulse k first) keep the rig's numbering. Without a start the first edge is 0.
      if (not_before_ns != 0 && t < not_before_ns - static_cast<std::int64_t>(period_ns / 2)) continue;
      double jitter_us = -1;
      if (first && not_before_ns != 0) {
        const double k = std::round(static_cast<double>(t - not_before_ns) / period_ns);
        index = k > 0 ? static_cast<std::uint64_t>(k) : 0;
        record_missing_before(index);
      }
      if (!first) {
        const double periods = static_cast<double>(t - last_ns) / period_ns;
        if (periods < 0.5) {  // a glitch, not a pulse
          update([](TriggerStats& s) { ++s.glitches; });
          continue;
        }
        const auto n = static_cast<std::uint64_t>(std::max(1.0, std::round(periods)));
        for (std::uint64_t i = 1; periods > 1.5 && i < n; ++i) record_missing(index + i);
        index += n;
        jitter_us = std::abs(static_cast<double>(t - last_ns) - static_cast<double>(n) * period_ns) / 1e3;
      }
      first = false;
      last_ns = t;
      Pulse p;
      p.index = index;
      p.monotonic_ns = t;
      p.realtime_ns = t + (realtime_ns() - monotonic_ns());
      deliver(p, jitter_us);
    }
  }

  const TriggerOptions o_;
  RequestedLine line_;
};

}  // namespace

namespace detail {
Result<std::unique_ptr<Trigger>> make_gpiod_trigger(const TriggerOptions& options) {
  if (options.chip.empty()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "gpiod trigger: no chip (set chip = \"gpiochip0\", see `gpiodetect`)");
  }
  if (options.role == TriggerRole::kGenerator) {
    auto g = std::make_unique<GpiodGenerator>(options);
    FVV_TRY(g->open_output());
    return std::unique_ptr<Trigger>(std::move(g));
  }
  auto l = std::make_unique<GpiodListener>(options);
  FVV_TRY(l->open());
  return std::unique_ptr<Trigger>(std::move(l));
}
}  // namespace detail

}  // namespace fvv::trigger
