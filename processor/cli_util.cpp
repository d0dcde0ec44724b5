#include "processor/cli_util.h"

#include <cstdio>
#include <iostream>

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

}  // namespace fvv::cli

#include "processor/commands.h"

namespace fvv::cli {

std::vector<std::pair<int, CommandAdder>>& command_registry() {
  static std::vector<std::pair<int, CommandAdder>> registry;
  return registry;
}

}  // namespace fvv::cli
