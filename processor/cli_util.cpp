#include "processor/cli_util.h"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <iostream>

#include <fmt/format.h>

namespace fvv::cli {

int report_error(const Error& error) {
  std::string msg = error.message;
  for (char& c : msg) {
    if (c == '\n') c = ' ';
  }
  std::fprintf(stderr, "fvv: error: %s\n", msg.c_str());
  return error.code == ErrorCode::kInvalidArgument ? 2 : 1;
}

void print_json(const nlohmann::json& doc) { std::cout << doc.dump(2) << std::endl; }

bool is_numbered_picture(std::string_view name, std::initializer_list<std::string_view> extensions) {
  if (name.size() < 7 || !std::all_of(name.begin(), name.begin() + 6, [](unsigned char c) { return std::isdigit(c); })) {
    return false;
  }
  const std::string_view rest = name.substr(6);
  return std::find(extensions.begin(), extensions.end(), rest) != extensions.end();
}

Result<std::pair<int, int>> parse_size(const std::string& s) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(s.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X')) {
    return make_error(ErrorCode::kInvalidArgument, "--size '{}': expected WIDTHxHEIGHT, e.g. 320x240", s);
  }
  return std::pair{w, h};
}

Result<std::pair<int, int>> parse_render_size(const std::string& s) {
  FVV_ASSIGN_OR_RETURN(const auto size, parse_size(s));
  if (size.first < 16 || size.second < 16 || size.first > 7680 || size.second > 4320 ||
      size.first % 2 || size.second % 2) {
    return make_error(ErrorCode::kInvalidArgument,
                      "--size {}: width and height must be even, 16..7680 x 16..4320", s);
  }
  return size;
}

ProgressBar::ProgressBar(std::string label, std::string unit, std::size_t base)
    : label_(std::move(label)), unit_(std::move(unit)), base_(base),
      tty_(::isatty(STDERR_FILENO) == 1), start_(std::chrono::steady_clock::now()) {}

void ProgressBar::finish() {
  if (open_) std::fputs("\n", stderr);
  open_ = false;
}

void ProgressBar::update(std::size_t done, std::size_t total) {
  const bool last = done >= total;
  if (!tty_ && !last) return;
  const auto now = std::chrono::steady_clock::now();
  if (!last && now - last_draw_ < std::chrono::milliseconds(100)) return;
  last_draw_ = now;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const std::size_t counted = done > base_ ? done - base_ : 0;
  const double rate = elapsed > 0 && counted > 0 ? static_cast<double>(counted) / elapsed : 0.0;
  const int width = 30;
  const int filled = total ? static_cast<int>(width * std::min(done, total) / total) : width;
  std::string bar(static_cast<std::size_t>(filled), '#');
  bar.resize(width, ' ');
  std::string eta;
  if (!last && rate > 0) {
    const auto left = static_cast<long long>(static_cast<double>(total - done) / rate + 0.5);
    eta = left < 90 ? fmt::format(", {} s left", left)
                    : fmt::format(", {} min {:02} s left", left / 60, left % 60);
  }
  // On a terminal the rest of the line is cleared (a shorter line leaves no tail of the last).
  std::fprintf(stderr, "%s  %s %zu/%zu [%s] %.1f %s/s%s%s%s", tty_ ? "\r" : "", label_.c_str(), done,
               total, bar.c_str(), rate, unit_.c_str(), eta.c_str(), tty_ ? "\033[K" : "",
               last ? "\n" : "");
  open_ = tty_ && !last;
  std::fflush(stderr);
}

}  // namespace fvv::cli

#include "processor/commands.h"

namespace fvv::cli {

std::vector<std::pair<int, CommandAdder>>& command_registry() {
  static std::vector<std::pair<int, CommandAdder>> registry;
  return registry;
}

}  // namespace fvv::cli
