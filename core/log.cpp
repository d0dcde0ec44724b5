#include "core/log.h"

#include <spdlog/sinks/stdout_color_sinks.h>

namespace fvv {

void init_logging(int verbosity) {
  static auto logger = [] {
    auto l = spdlog::stderr_color_mt("fvv");
    l->set_pattern("%^[%l]%$ %v");
    return l;
  }();
  spdlog::set_default_logger(logger);
  spdlog::level::level_enum level = spdlog::level::info;
  if (verbosity < 0) level = spdlog::level::warn;
  if (verbosity == 1) level = spdlog::level::debug;
  if (verbosity >= 2) level = spdlog::level::trace;
  spdlog::set_level(level);
}

}  // namespace fvv
