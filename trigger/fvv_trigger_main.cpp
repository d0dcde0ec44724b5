// fvv-trigger: see trigger/tool.h.
#include <signal.h>

#include <atomic>
#include <cstdio>
#include <string>
#include <vector>

#include "trigger/tool.h"

namespace {
std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }
}  // namespace

int main(int argc, char** argv) {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  // The ssh session dropped: end cleanly, the line left low (unless started under nohup, which
  // ignores it: then it runs on).
  struct sigaction old {};
  sigaction(SIGHUP, nullptr, &old);
  if (old.sa_handler != SIG_IGN) sigaction(SIGHUP, &sa, nullptr);
  signal(SIGPIPE, SIG_IGN);  // a closed pipe on stdout/stderr: the writes fail, the line is stopped
  std::vector<std::string> args(argv, argv + argc);
  return fvv::trigger::run_trigger_tool(args, g_stop, stdout, stderr);
}
