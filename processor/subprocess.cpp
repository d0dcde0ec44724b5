#include "processor/subprocess.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include <fmt/format.h>

extern char** environ;

namespace fvv::cli {

std::filesystem::path self_executable() {
  std::error_code ec;
  auto p = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return std::filesystem::path("fvv");  // no /proc: found on PATH
  // Replaced since it started (an upgrade, a rebuild): the link reads "PATH (deleted)".
  std::string s = p.string();
  if (constexpr std::string_view kDeleted = " (deleted)"; s.ends_with(kDeleted)) s.resize(s.size() - kDeleted.size());
  return s;
}

pid_t spawn(std::vector<std::string> args, const SpawnOptions& options) {
  std::vector<char*> argv;
  for (auto& s : args) argv.push_back(s.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  if (options.stdin_fd >= 0) posix_spawn_file_actions_adddup2(&actions, options.stdin_fd, STDIN_FILENO);
  if (!options.log.empty()) {
    posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, options.log.c_str(),
                                     O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (options.out.empty()) posix_spawn_file_actions_adddup2(&actions, STDERR_FILENO, STDOUT_FILENO);
  } else if (options.quiet) {
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  }
  if (!options.out.empty()) {
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, options.out.c_str(),
                                     O_WRONLY | O_CREAT | O_TRUNC, 0644);
  }
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  if (options.new_session) posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSID);
  // This very program runs through /proc/self/exe: the path may name another binary by now (an
  // upgrade, a rebuild replaced it: the link reads "... (deleted)" and the stage could not start).
  const std::string me = self_executable().string();
  const bool self = me != "fvv" && args.front() == me;
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, self ? "/proc/self/exe" : argv[0], &actions, &attr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attr);
  if (rc != 0) {
    errno = rc;  // for the caller's message
    return -1;
  }
  return pid;
}

int wait_child(pid_t pid) {
  if (pid <= 0) return -1;
  int status = 0;
  while (waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) return -1;
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  return WIFSIGNALED(status) ? 128 + WTERMSIG(status) : -1;
}

int run(std::vector<std::string> argv, const SpawnOptions& options) {
  return wait_child(spawn(std::move(argv), options));
}

Result<std::unique_ptr<PipedChild>> PipedChild::start(std::vector<std::string> argv,
                                                      const std::string& what_to_install,
                                                      const SpawnOptions& options) {
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    return make_error(ErrorCode::kIo, "cannot create a pipe for {}: {}", argv.front(), std::strerror(errno));
  }
  SpawnOptions o = options;
  o.stdin_fd = fds[0];
  std::unique_ptr<PipedChild> c(new PipedChild());
  c->name_ = argv.front();
  c->previous_sigpipe_ = std::signal(SIGPIPE, SIG_IGN);
  c->pid_ = spawn(std::move(argv), o);
  ::close(fds[0]);
  c->fd_ = fds[1];
  if (c->pid_ < 0) {
    return make_error(ErrorCode::kUnsupported, "cannot start {} (is it installed? {})", c->name_,
                      what_to_install);
  }
  return c;
}

Status PipedChild::write(const void* data, std::size_t bytes) {
  const auto* p = static_cast<const char*>(data);
  while (bytes > 0) {
    const ssize_t n = ::write(fd_, p, bytes);
    if (n < 0) {
      if (errno == EINTR) continue;
      return make_error(ErrorCode::kIo, "{} stopped reading ({})", name_, std::strerror(errno));
    }
    p += n;
    bytes -= static_cast<std::size_t>(n);
  }
  return {};
}

int PipedChild::finish() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  const int rc = wait_child(pid_);
  pid_ = -1;
  std::signal(SIGPIPE, previous_sigpipe_);
  return rc;
}

Result<std::unique_ptr<PipedChild>> start_ffmpeg(const std::string& pix_fmt, int width, int height,
                                                 double fps, std::vector<std::string> output_args,
                                                 const std::string& what) {
  std::vector<std::string> argv = {"ffmpeg", "-hide_banner", "-loglevel", "error", "-y", "-f",
                                   "rawvideo", "-pix_fmt", pix_fmt, "-s",
                                   std::to_string(width) + "x" + std::to_string(height),
                                   "-framerate", fmt::format("{}", fps), "-i", "-"};
  argv.insert(argv.end(), output_args.begin(), output_args.end());
  return PipedChild::start(std::move(argv), what + " needs the ffmpeg program: apt-get install ffmpeg");
}

PipedChild::~PipedChild() {
  if (fd_ >= 0 || pid_ > 0) finish();
}

}  // namespace fvv::cli
