// Subcommands of `fvv`. Each cmd_*.cpp defines a function that adds its subcommand (and that
// subcommand's own subcommands) to the root app, and registers it with FVV_REGISTER_COMMAND.
// Callbacks store the process exit code in *exit_code. The cmd_*.cpp files are compiled into
// the executable itself, so the static registrations always run.
#pragma once

#include <utility>
#include <vector>

#include <CLI/CLI.hpp>

namespace fvv::cli {

using CommandAdder = void (*)(CLI::App& app, int* exit_code);

// Registered subcommands with their position in `fvv --help` (ARCHITECTURE.md's order).
std::vector<std::pair<int, CommandAdder>>& command_registry();

struct CommandRegistration {
  CommandRegistration(int order, CommandAdder adder) {
    command_registry().emplace_back(order, adder);
  }
};

}  // namespace fvv::cli

#define FVV_REGISTER_COMMAND(order, adder) \
  static const ::fvv::cli::CommandRegistration fvv_command_registration_##adder(order, adder)
