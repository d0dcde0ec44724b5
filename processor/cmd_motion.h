// The `fvv motion` command group: BVH motion files. `inspect` lives in cmd_motion.cpp.
//
// Adding a subcommand in its own file, as `fvv motion retarget` does in
// processor/cmd_motion_retarget.cpp:
//
//   void add_motion_retarget(CLI::App& app, int* exit_code) {
//     CLI::App* retarget = motion_command(app)->add_subcommand("retarget", "...");
//     ...
//   }
//   FVV_REGISTER_COMMAND(31, add_motion_retarget);
//
// motion_command() creates the group on first use, so registration order does not matter.
#pragma once

#include <CLI/CLI.hpp>

namespace fvv::cli {

// The `motion` subcommand of the root app (created on the first call, then the same pointer;
// owned by `app`). It requires exactly one of its own subcommands.
CLI::App* motion_command(CLI::App& app);

}  // namespace fvv::cli
