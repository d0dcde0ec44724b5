// Child processes of the `fvv` command: later stages run as their own subcommands of this same
// executable (fvv process, fvv demo), daemons and helpers (fvv-captured, systemctl, ffmpeg) as
// programs. posix_spawn, no shell.
#pragma once

#include <sys/types.h>

#include <filesystem>
#include <string>
#include <vector>

namespace fvv::cli {

// The running executable (/proc/self/exe), or "fvv" when that cannot be read.
std::filesystem::path self_executable();

struct SpawnOptions {
  std::string log;           // stderr (and stdout unless `out`) appended to this file ("" = inherited)
  std::string out;           // stdout written to this file (truncated) when not empty
  bool new_session = false;  // setsid: the child outlives this process's terminal and group
  bool quiet = false;        // stdout and stderr to /dev/null (when log is empty)

  // Output to `log` (stdout to `out` when given).
  static SpawnOptions logged(std::string log, std::string out = {}) {
    SpawnOptions o;
    o.log = std::move(log);
    o.out = std::move(out);
    return o;
  }
  // Output to `log`, in a session of its own (it outlives this process).
  static SpawnOptions detached(std::string log) {
    SpawnOptions o = logged(std::move(log));
    o.new_session = true;
    return o;
  }
  static SpawnOptions silent() {
    SpawnOptions o;
    o.quiet = true;
    return o;
  }
};

// Starts argv (argv[0] searched on PATH when it has no slash). Returns the pid, -1 on failure.
pid_t spawn(std::vector<std::string> argv, const SpawnOptions& options = {});
// Waits for a child: its exit status, 128 + signal when killed, -1 on error.
int wait_child(pid_t pid);
// spawn + wait_child.
int run(std::vector<std::string> argv, const SpawnOptions& options = {});

}  // namespace fvv::cli
