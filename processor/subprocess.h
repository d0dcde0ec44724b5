// Child processes of the `fvv` command: later stages run as their own subcommands of this same
// executable (fvv process, fvv demo), daemons and helpers (fvv-captured, systemctl, ffmpeg) as
// programs. posix_spawn, no shell.
#pragma once

#include <sys/types.h>

#include <csignal>
#include <cstddef>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/result.h"

namespace fvv::cli {

// The running executable (/proc/self/exe), or "fvv" when that cannot be read.
std::filesystem::path self_executable();

struct SpawnOptions {
  std::string log;           // stderr (and stdout unless `out`) appended to this file ("" = inherited)
  std::string out;           // stdout written to this file (truncated) when not empty
  bool new_session = false;  // setsid: the child outlives this process's terminal and group
  bool quiet = false;        // stdout and stderr to /dev/null (when log is empty)
  int stdin_fd = -1;         // the child's stdin (-1 = inherited)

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

// A child that reads what this process writes into a pipe on its stdin (ffmpeg encoding raw
// frames). Started without a shell, so an output path with quotes or spaces reaches it as it is;
// while it runs SIGPIPE is ignored, so a write after the child stopped reading is an error
// (EPIPE), not a signal that kills fvv.
class PipedChild {
 public:
  // kUnsupported naming argv[0] when it cannot be started (not installed: `what_to_install`
  // says which package).
  static Result<std::unique_ptr<PipedChild>> start(std::vector<std::string> argv,
                                                   const std::string& what_to_install,
                                                   const SpawnOptions& options = {});
  ~PipedChild();  // closes the pipe and waits for the child
  PipedChild(const PipedChild&) = delete;
  PipedChild& operator=(const PipedChild&) = delete;

  // kIo when the child has stopped reading (it exited: see finish()).
  Status write(const void* data, std::size_t bytes);
  // Closes the pipe and waits: the exit status as wait_child.
  int finish();

 private:
  PipedChild() = default;
  std::string name_;
  pid_t pid_ = -1;
  int fd_ = -1;
  void (*previous_sigpipe_)(int) = SIG_DFL;
};

// ffmpeg reading raw frames (`pix_fmt` rgb24 or gray, `width` x `height`, `fps`) on its stdin,
// then `output_args` (codec options and the output path). kUnsupported when ffmpeg cannot be
// started, saying to install it (`what` names the fvv option that needs it).
Result<std::unique_ptr<PipedChild>> start_ffmpeg(const std::string& pix_fmt, int width, int height,
                                                 double fps, std::vector<std::string> output_args,
                                                 const std::string& what);

}  // namespace fvv::cli
