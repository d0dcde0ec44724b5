// For the tests of fvv-trigger (tool_test.cpp, trigger_gpiod_umockdev_test.cpp): one run of the
// tool with its stdout and stderr captured.
#pragma once

#include <atomic>
#include <cstdio>
#include <string>
#include <vector>

#include "trigger/tool.h"

namespace fvv::trigger::testing {

struct ToolRun {
  int code = 0;
  std::string out, err;
};

inline std::string read_all(std::FILE* f) {
  std::rewind(f);
  std::string s;
  char buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, f)) > 0;) s.append(buf, n);
  std::fclose(f);
  return s;
}

// `fvv-trigger ARGS...` (without the program's name).
inline ToolRun run_tool(std::vector<std::string> args, const std::atomic<bool>& stop) {
  args.insert(args.begin(), "fvv-trigger");
  std::FILE* out = std::tmpfile();
  std::FILE* err = std::tmpfile();
  ToolRun r;
  r.code = run_trigger_tool(args, stop, out, err);
  r.out = read_all(out);
  r.err = read_all(err);
  return r;
}

}  // namespace fvv::trigger::testing
