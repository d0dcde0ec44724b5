// Helpers shared by the subcommands: error reporting and JSON output conventions
// (ARCHITECTURE.md: --json is one document on stdout; human output goes to stderr).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "core/result.h"

namespace fvv::cli {

// Prints "fvv: error: <message>" as one line on stderr and returns the exit code for it
// (2 for invalid arguments, 1 for everything else).
int report_error(const Error& error);

// Writes one JSON document to stdout (pretty, newline-terminated).
void print_json(const nlohmann::json& doc);

}  // namespace fvv::cli
