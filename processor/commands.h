// Subcommands of `fvv`. Each cmd_*.cpp defines a function that adds its subcommand (and that
// subcommand's own subcommands) to the root app, and registers it with FVV_REGISTER_COMMAND.
// Callbacks store the process exit code in *exit_code. The cmd_*.cpp files are compiled into
// the executable itself, so the static registrations always run.
#pragma once

#include <utility>
#include <vector>

#include <CLI/CLI.hpp>

namespace fvv::cli {

// A check for counts and frame numbers: "--first: must be 0 or more, got -5" (CLI11's own
// NonNegativeNumber prints the range up to DBL_MAX).
inline CLI::Validator at_least(int min) {
  return CLI::Validator(
      [min](std::string& v) -> std::string {
        char* end = nullptr;
        const double x = std::strtod(v.c_str(), &end);
        if (end == v.c_str() || *end != '\0') return "expected a number, got " + v;
        return x < min ? "must be " + std::to_string(min) + " or more, got " + v : std::string();
      },
      min == 0 ? "NONNEGATIVE" : "POSITIVE");
}
inline const CLI::Validator kNonNegative = at_least(0);
inline const CLI::Validator kPositive = at_least(1);  // "--count: must be 1 or more, got 0"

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
