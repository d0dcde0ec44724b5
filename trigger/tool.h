// fvv-trigger: drive or watch a trigger line by hand, without the capture daemon: a technician
// wiring a rig checks that the generator's pulses come out of the box at the rate it should, and
// that every recording PC's input sees each of them (docs/captured.md, "Checking the trigger").
//
//   fvv-trigger drive --backend gpiod --chip gpiochip0 --line 17 --rate 15 [--seconds S]
//   fvv-trigger watch --config /etc/fvv/captured.toml [--seconds S] [--json]
//   fvv-trigger list
//
// One line a second on stderr (pulses, rate, missing, jitter), a summary at the end, and with
// --json the summary as one JSON document on stdout. Exit status: 0; 1 for an error, and for a
// watch that saw no pulse or missed some; 2 for bad arguments.
#pragma once

#include <atomic>
#include <cstdio>
#include <string>
#include <vector>

namespace fvv::trigger {

// args[0] is the program name. `stop` (set from a signal handler) ends a run without --seconds
// early and cleanly; out gets the JSON, err everything for a person.
int run_trigger_tool(const std::vector<std::string>& args, const std::atomic<bool>& stop,
                     std::FILE* out, std::FILE* err);

}  // namespace fvv::trigger
