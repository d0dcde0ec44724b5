#include "trigger/tool.h"

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "core/daemon_config.h"
#include "trigger/trigger.h"

namespace fvv::trigger {
namespace {

struct ToolArgs {
  std::string config;
  std::string backend;
  std::string chip;
  int line = -1;  // -1: not given
  std::string device;
  double rate_hz = 0;
  double seconds = 0;  // 0: until SIGINT/SIGTERM
  bool json = false;
};

// The line to use: --config's [trigger] first, then every flag given on top of it.
Result<std::pair<std::string, TriggerOptions>> line_of(const ToolArgs& a, TriggerRole role) {
  bool line_given = a.line >= 0;
  TriggerOptions o;
  o.consumer = "fvv-trigger";  // what `gpioinfo` shows while it holds the line
  std::string backend;
  if (!a.config.empty()) {
    auto c = load_daemon_config(a.config);
    if (!c.ok()) return c.error().with_context("--config");
    // The host's part on the wire: a listener's input must never be driven (two outputs on one
    // wire fight, and can burn a GPIO or the line driver), and a generator's line is its output.
    if (c->trigger.role != role) {
      if (role == TriggerRole::kGenerator) {
        return make_error(ErrorCode::kInvalidArgument,
                          "--config {}: this host listens to the trigger (role = \"listener\"): driving its "
                          "line would fight the trigger host's output on the wire; run `fvv-trigger drive` on "
                          "the trigger host, and `fvv-trigger watch` here",
                          a.config);
      }
      return make_error(ErrorCode::kInvalidArgument,
                        "--config {}: this host drives the trigger (role = \"generator\"): its line is an "
                        "output; run `fvv-trigger drive` here and `fvv-trigger watch` on the listening hosts",
                        a.config);
    }
    backend = std::string(to_string(c->trigger.backend));
    o.rate_hz = c->trigger.rate_hz;
    // Another backend than the config's: its chip, line and device are not of that one.
    if (a.backend.empty() || a.backend == backend) {
      o.chip = c->trigger.chip;
      o.line = c->trigger.line;
      o.device = c->trigger.device;
      line_given = true;
    }
  }
  if (!a.backend.empty()) backend = a.backend;
  if (!a.chip.empty()) o.chip = a.chip;
  if (a.line >= 0) o.line = a.line;
  if (!a.device.empty()) o.device = a.device;
  if (a.rate_hz > 0) o.rate_hz = a.rate_hz;
  o.role = role;
  if (backend.empty()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "no line named: --backend gpiod|usb|sim with its --chip/--line or --device, "
                      "or --config the capture daemon's config (its [trigger])");
  }
  if (backend == "gpiod" && (o.chip.empty() || !line_given)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "--backend gpiod needs --chip (`gpiodetect` lists the chips) and --line (`gpioinfo CHIP`)");
  }
  if (backend == "usb" && o.device.empty()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "--backend usb needs --device (\"0403:6014\", \"serial:SERIAL\" or \"BUS:DEV\" as lsusb prints them)");
  }
  if (!(o.rate_hz > 0)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "--rate: the pulses per second to {} (the rig's rate_hz, e.g. 15)",
                      role == TriggerRole::kGenerator ? "drive" : "expect");
  }
  return std::make_pair(backend, o);
}

std::string first_indices(const std::vector<std::uint64_t>& v) {
  std::string s;
  for (std::size_t i = 0; i < v.size() && i < 10; ++i) s += fmt::format("{}{}", i ? ", " : "", v[i]);
  if (v.size() > 10) s += fmt::format(", ... ({} in all)", v.size());
  return s;
}

int run(const ToolArgs& a, TriggerRole role, const std::atomic<bool>& stop, std::FILE* out, std::FILE* err) {
  const bool watch = role == TriggerRole::kListener;
  const char* mode = watch ? "watch" : "drive";
  auto fail = [&](const Error& e) {
    std::fprintf(err, "fvv-trigger: error: %s\n", e.message.c_str());
    return 1;
  };
  auto line = line_of(a, role);
  if (!line.ok()) return fail(line.error());
  const auto& [backend, options] = *line;
  auto trig = create_trigger(backend, options);
  if (!trig.ok()) {
    Error e = trig.error();
    if (e.code == ErrorCode::kBusy) e.message += "; if it is fvv-captured, stop it first (`systemctl stop fvv-captured`)";
    return fail(e);
  }
  std::atomic<std::uint64_t> pulses{0};
  std::atomic<std::int64_t> first_ns{0}, last_ns{0};
  (*trig)->subscribe([&](const Pulse& p) {
    if (pulses.fetch_add(1) == 0) first_ns = p.monotonic_ns;
    last_ns = p.monotonic_ns;
  });
  if (auto st = (*trig)->start(); !st.ok()) return fail(st.error());
  const std::string device = (*trig)->device().empty() ? "the simulated line" : (*trig)->device();
  std::fprintf(err, "fvv-trigger: %s %s (%s) at %g Hz%s; Ctrl-C ends it\n", mode, device.c_str(),
               backend.c_str(), options.rate_hz,
               a.seconds > 0 ? fmt::format(" for {:g} s", a.seconds).c_str() : "");
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  double next_line = 1.0;
  while (!stop && !(a.seconds > 0 && elapsed() >= a.seconds)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (elapsed() >= next_line) {
      const TriggerStats s = (*trig)->stats();
      std::fprintf(err, "  %6.1f s  %8llu pulses  %zu missing  jitter mean %.0f us, max %.0f us%s%s\n", elapsed(),
                   static_cast<unsigned long long>(s.pulses), s.missing.size(), s.jitter_mean_us, s.jitter_max_us,
                   s.disconnects ? fmt::format("  {} reconnections", s.disconnects).c_str() : "",
                   s.glitches ? fmt::format("  {} glitches", s.glitches).c_str() : "");
      next_line += 1.0;
    }
  }
  (*trig)->stop();
  const double seconds = elapsed();
  const TriggerStats s = (*trig)->stats();
  const std::uint64_t n = pulses.load();
  // Measured between the first and the last pulse seen (the take's first period is the wait).
  const double measured = n >= 2 ? (n - 1 + static_cast<double>(s.missing.size())) /
                                       (static_cast<double>(last_ns - first_ns) / 1e9)
                                 : 0.0;
  std::fprintf(err, "fvv-trigger: %s: %llu pulses in %.1f s (%.3f Hz between the first and the last; %g asked), "
               "%zu missing%s%s, jitter mean %.0f us, max %.0f us%s%s\n", mode,
               static_cast<unsigned long long>(n), seconds, measured, options.rate_hz, s.missing.size(),
               s.missing.empty() ? "" : ": ", first_indices(s.missing).c_str(), s.jitter_mean_us,
               s.jitter_max_us, s.disconnects ? fmt::format(", {} reconnections", s.disconnects).c_str() : "",
               watch ? fmt::format(", {} glitches", s.glitches).c_str() : "");
  if (!watch && !s.realtime && backend != "sim") {
    std::fprintf(err, "fvv-trigger: warning: %s\n",
                 s.warning.empty() ? "the pulse thread ran without real-time priority" : s.warning.c_str());
  }
  if (a.json) {
    nlohmann::ordered_json j = {{"mode", mode},
                                {"backend", backend},
                                {"device", (*trig)->device()},
                                {"rate_hz", options.rate_hz},
                                {"seconds", seconds},
                                {"pulses", n},
                                {"first_index", s.first_index},
                                {"last_index", s.last_index},
                                {"measured_rate_hz", measured},
                                {"missing", s.missing},
                                {"jitter_mean_us", s.jitter_mean_us},
                                {"jitter_max_us", s.jitter_max_us},
                                {"disconnects", s.disconnects},
                                {"glitches", s.glitches},
                                {"realtime", s.realtime}};
    if (!s.warning.empty()) j["warning"] = s.warning;
    std::fprintf(out, "%s\n", j.dump(2).c_str());
  }
  if (watch && n == 0) {
    std::fprintf(err, "fvv-trigger: error: no pulse in %.1f s on %s: check the wiring, and that the trigger "
                 "host drives the line (`fvv-trigger drive` there, or its fvv-captured in a take)\n",
                 seconds, device.c_str());
    return 1;
  }
  int code = 0;
  if (watch && !s.missing.empty()) {
    std::fprintf(err, "fvv-trigger: error: %zu of %llu pulses missing on %s: a loose contact, a slow edge, "
                 "or a generator at another rate than %g Hz\n", s.missing.size(),
                 static_cast<unsigned long long>(n + s.missing.size()), device.c_str(), options.rate_hz);
    code = 1;
  }
  if (watch && s.glitches > 0) {
    std::fprintf(err, "fvv-trigger: error: %llu edges came within half a period of the one before on %s: contact "
                 "bounce, crosstalk, or a generator faster than %g Hz (a camera may take a frame on each)\n",
                 static_cast<unsigned long long>(s.glitches), device.c_str(), options.rate_hz);
    code = 1;
  }
  // Over a second of pulses at least: the first and the last edge's times then set the rate to
  // well within the 1 %.
  if (watch && n >= 2 && last_ns - first_ns >= 1'000'000'000 &&
      std::abs(measured - options.rate_hz) > 0.01 * options.rate_hz) {
    std::fprintf(err, "fvv-trigger: error: the line pulses at %.3f Hz, not the %g Hz expected (the generator's "
                 "rate_hz and this host's differ)\n", measured, options.rate_hz);
    code = 1;
  }
  return code;
}

void add_line_options(CLI::App* c, ToolArgs* a) {
  c->add_option("--config", a->config, "fvv-captured's config: the line of its [trigger] (flags override it)")
      ->check(CLI::ExistingFile);
  c->add_option("--backend", a->backend, "gpiod, usb or sim")->check(CLI::IsMember({"gpiod", "usb", "sim"}));
  c->add_option("--chip", a->chip, "gpiod: the GPIO chip (name, path, label or number; `gpiodetect`)");
  c->add_option("--line", a->line, "gpiod: the line offset (`gpioinfo`); usb: the FTDI pin 0..7")
      ->check(CLI::Range(0, 1023));
  c->add_option("--device", a->device, "usb: the FTDI bridge, VVVV:PPPP[:SERIAL], serial:SERIAL or BUS:DEV");
  c->add_option("--rate", a->rate_hz, "Pulses per second (the rig's rate_hz)")->check(CLI::Range(0.001, 1000.0));
  c->add_option("--seconds", a->seconds, "Stop after this long (default: at Ctrl-C)")->check(CLI::Range(0.0, 1e7));
  c->add_flag("--json", a->json, "The summary as one JSON document on stdout");
}

}  // namespace

int run_trigger_tool(const std::vector<std::string>& args, const std::atomic<bool>& stop, std::FILE* out,
                     std::FILE* err) {
  CLI::App app("Drive or watch a trigger line by hand, without the capture daemon: the pulses, their "
               "rate, any missing, the jitter (docs/captured.md)",
               "fvv-trigger");
  app.require_subcommand(1);
  ToolArgs a;
  int code = 0;
  auto* drive = app.add_subcommand("drive", "Generate the pulse train on a line (as the trigger host's daemon would)");
  add_line_options(drive, &a);
  drive->callback([&] { code = run(a, TriggerRole::kGenerator, stop, out, err); });
  auto* watch = app.add_subcommand("watch", "Count a line's rising edges against the expected rate (a gpiod listener's line)");
  add_line_options(watch, &a);
  watch->callback([&] { code = run(a, TriggerRole::kListener, stop, out, err); });
  app.add_subcommand("list", "The trigger backends in this build")->callback([&] {
    for (const std::string& b : trigger_backends()) std::fprintf(out, "%s\n", b.c_str());
  });
  std::vector<std::string> rev(args.rbegin(), args.rend());  // CLI11 takes them last first
  if (!rev.empty()) rev.pop_back();                             // the program's name
  try {
    app.parse(rev);
  } catch (const CLI::CallForHelp&) {
    std::fprintf(out, "%s", app.help().c_str());  // the subcommand's, when one was named
    return 0;
  } catch (const CLI::ParseError& e) {
    std::fprintf(err, "fvv-trigger: error: %s (see 'fvv-trigger --help')\n", e.what());
    return 2;
  }
  return code;
}

}  // namespace fvv::trigger
