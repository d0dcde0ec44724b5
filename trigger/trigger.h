// Trigger lines: the pulse that exposes every camera of a rig at once (section 3 of the paper:
// an external trigger for all cameras). One interface for every backend, chosen by name from a
// registry ("sim"; "gpiod" and "usb" for hardware, built when libgpiod / libusb are found), so
// that tests pick "sim" exactly the way a technician picks "gpiod".
//
// A trigger delivers pulses to its subscribers: the pulse index (0 for the first pulse of the
// schedule, counting every pulse the line carried, so a lost pulse leaves a gap), and when it
// happened on this host (CLOCK_MONOTONIC and CLOCK_REALTIME, ns).
//
// Threads: subscribe() before start(); callbacks run on the trigger's own thread, one pulse at a
// time, and must return quickly (queue the work). stop() returns after the last callback.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/daemon_config.h"
#include "core/result.h"

namespace fvv::trigger {

struct Pulse {
  std::uint64_t index = 0;
  std::int64_t monotonic_ns = 0;
  std::int64_t realtime_ns = 0;
};
using PulseCallback = std::function<void(const Pulse&)>;

struct TriggerOptions {
  TriggerRole role = TriggerRole::kGenerator;
  double rate_hz = 0;      // pulses per second, > 0
  std::string chip;        // gpiod: chip name, path, number or label ("gpiochip0")
  int line = 0;            // gpiod: line offset; usb: the FTDI pin (bit 0..7 of the bit-bang port)
  // usb: "VVVV:PPPP", "VVVV:PPPP:SERIAL", "serial:SERIAL" (any FTDI bridge with it) or "BBB:DDD" (bus
  // and device number as lsusb prints them).
  std::string device;
  // sim: pulse k happens at start_realtime_ns + k / rate_hz on CLOCK_REALTIME, so daemons on one
  // machine given the same start see the same indices. 0: the next whole 100 ms after start().
  std::int64_t start_realtime_ns = 0;
  // sim: pulses the line does not carry (for tests of missing-pulse reporting).
  std::vector<std::uint64_t> missing;
  // gpiod: who holds the line, as `gpioinfo` shows it.
  std::string consumer = "fvv-captured";
};

struct TriggerStats {
  std::uint64_t pulses = 0;            // pulses delivered
  std::uint64_t last_index = 0;        // index of the last pulse delivered
  // The lowest index of the take's schedule seen, delivered or missing (0 until either is).
  std::uint64_t first_index = 0;
  std::vector<std::uint64_t> missing;  // indices of the schedule the line did not carry
  // Generators: |edge written - schedule|; listeners: |interval - whole periods|; microseconds.
  double jitter_mean_us = 0;
  double jitter_max_us = 0;
  std::uint64_t disconnects = 0;  // times the device disappeared mid-take (usb hot-plug)
  // Listeners: rising edges within half a period of the one before, not counted as pulses
  // (contact bounce, crosstalk, or a line pulsing faster than rate_hz).
  std::uint64_t glitches = 0;
  bool realtime = false;          // hardware generators: the pulse thread got SCHED_FIFO
  std::string warning;            // why not (or another condition a technician should know)
};

class Trigger {
 public:
  virtual ~Trigger() = default;
  virtual std::string_view backend() const = 0;
  // A line or device description for session.json ("" when there is none).
  virtual std::string device() const = 0;
  virtual void subscribe(PulseCallback callback) = 0;
  // Starts pulsing (generator) or listening (listener); stats() start again from zero. May be
  // called again after stop(). kUnsupported for a role the backend does not offer; device
  // errors name the device.
  // `start_realtime_ns` (CLOCK_REALTIME): when the first pulse is due, so that daemons armed by
  // one coordinator start together (0: the options' start, else the next whole 100 ms).
  virtual Status start(std::int64_t start_realtime_ns = 0) = 0;
  virtual void stop() = 0;
  virtual TriggerStats stats() const = 0;
};

using TriggerFactory = std::function<Result<std::unique_ptr<Trigger>>(const TriggerOptions&)>;

// The registry: the built-in backends, and any registered later (tests may add fakes).
void register_trigger(std::string name, TriggerFactory factory);
// kNotFound naming the backends there are.
Result<std::unique_ptr<Trigger>> create_trigger(std::string_view backend,
                                                const TriggerOptions& options);
std::vector<std::string> trigger_backends();

namespace detail {
Result<std::unique_ptr<Trigger>> make_sim_trigger(const TriggerOptions& options);
#ifdef FVV_HAVE_GPIOD
// trigger_gpiod.cpp: a GPIO line through libgpiod (v1 API).
Result<std::unique_ptr<Trigger>> make_gpiod_trigger(const TriggerOptions& options);
#endif
#ifdef FVV_HAVE_LIBUSB
// trigger_usb.cpp: an FTDI FT232R/FT232H/FT2232H/FT4232H/FT230X pin in bit-bang mode through libusb.
Result<std::unique_ptr<Trigger>> make_usb_trigger(const TriggerOptions& options);
#endif
}  // namespace detail

}  // namespace fvv::trigger
