// Helpers shared by the subcommands: error reporting and JSON output conventions
// (ARCHITECTURE.md: --json is one document on stdout; human output goes to stderr).
#pragma once

#include <chrono>
#include <cstddef>
#include <initializer_list>
#include <string>
#include <string_view>
#include <utility>

#include <nlohmann/json.hpp>

#include "core/result.h"

namespace fvv::cli {

// Prints "fvv: error: <message>" as one line on stderr and returns the exit code for it
// (2 for invalid arguments, 1 for everything else).
int report_error(const Error& error);

// Writes one JSON document to stdout (pretty, newline-terminated).
void print_json(const nlohmann::json& doc);

// "WIDTHxHEIGHT" (e.g. 320x240); kInvalidArgument naming --size otherwise. The range is the
// caller's to check.
Result<std::pair<int, int>> parse_size(const std::string& s);
// A fly-through's --size (fvv render, fvv demo): parse_size, then even and 16..7680 x 16..4320.
Result<std::pair<int, int>> parse_render_size(const std::string& s);

// Whether `name` is a picture named by a 6-digit frame number with one of `extensions`
// ("000042.png"): what fvv render and fvv export write.
bool is_numbered_picture(std::string_view name, std::initializer_list<std::string_view> extensions);

// A progress bar on stderr for long work: "  LABEL 12/80 [#####     ] 34.1 UNIT/s, 2 s left"
// ("1 min 35 s left" past 90 s). On a terminal it redraws one line; elsewhere (a log, a pipe)
// it prints only the final line. `base`: items already done when it starts (the rate and the
// time left count only those after them).
class ProgressBar {
 public:
  ProgressBar(std::string label, std::string unit, std::size_t base = 0);
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;
  // finish(): ends a terminal line left open by a run stopped part way, so that an error
  // printed next starts on a line of its own (the destructor does it too).
  ~ProgressBar() { finish(); }
  void finish();
  // Redraws (at most every 100 ms, and always for the last item).
  void update(std::size_t done, std::size_t total);

 private:
  std::string label_;
  std::string unit_;
  std::size_t base_;
  bool tty_;
  bool open_ = false;  // a terminal line drawn and not yet ended
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_{};
};

}  // namespace fvv::cli
