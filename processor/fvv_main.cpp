// fvv: free-viewpoint video of human actors. One executable, git-style subcommands.
#include <algorithm>
#include <cstdio>
#include <exception>
#include <iostream>

#include <CLI/CLI.hpp>

#include "core/log.h"
#include "processor/commands.h"

int main(int argc, char** argv) {
  CLI::App app{"fvv: free-viewpoint video of human actors (capture, tracking, rendering)", "fvv"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "fvv 0.1.0");
  int verbosity = 0;
  app.add_flag("-v,--verbose", verbosity, "More log output (repeat for trace)");
  bool quiet = false;
  app.add_flag("-q,--quiet", quiet, "Only warnings and errors on stderr");
  app.parse_complete_callback([&] { fvv::init_logging(quiet ? -1 : verbosity); });

  int exit_code = 0;
  auto commands = fvv::cli::command_registry();
  std::sort(commands.begin(), commands.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  for (const auto& [order, add] : commands) add(app, &exit_code);

  // An unknown first word is a typo of a command: say so instead of "a subcommand is required".
  if (argc > 1 && argv[1][0] != '-') {
    bool known = false;
    for (const CLI::App* sub : app.get_subcommands({})) known = known || sub->get_name() == argv[1];
    if (!known) {
      std::fprintf(stderr, "fvv: error: unknown command '%s' (see 'fvv --help' for the commands)\n",
                   argv[1]);
      return 2;
    }
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    std::cout << app.help();
    return 0;
  } catch (const CLI::CallForAllHelp&) {
    std::cout << app.help("", CLI::AppFormatMode::All);
    return 0;
  } catch (const CLI::CallForVersion&) {
    std::cout << app.version() << std::endl;
    return 0;
  } catch (const CLI::ParseError& e) {
    // A subcommand's --help throws CallForHelp from inside; CLI11 reports it via exit code 0.
    if (e.get_exit_code() == 0) return app.exit(e);
    // The help of the (sub)command being parsed, where its options are: 'fvv sim render --help'.
    std::string command = "fvv";
    for (const CLI::App* cur = &app;;) {
      const std::vector<CLI::App*> parsed = cur->get_subcommands();
      if (parsed.empty()) break;
      cur = parsed.front();
      command += " " + cur->get_name();
    }
    std::fprintf(stderr, "fvv: error: %s (see '%s --help')\n", e.what(), command.c_str());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fvv: error: %s\n", e.what());
    return 1;
  }
  return exit_code;
}
