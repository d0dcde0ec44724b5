// Logging: spdlog to stderr (journald keeps a daemon's stderr). Only programs log; libraries
// return errors (CONVENTIONS.md, rule 4).
#pragma once

#include <spdlog/spdlog.h>

namespace fvv {

// Sets up the default logger: stderr, "[level] message", level from `verbosity`
// (0 = info, 1 = debug, 2+ = trace, -1 = warnings only). Safe to call more than once.
void init_logging(int verbosity = 0);

}  // namespace fvv
