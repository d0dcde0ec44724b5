// fvv-trigger (tool.h) on the sim line: what it counts against what the schedule sent, and its
// errors. The gpiod watch against an emulated chip is in trigger_gpiod_umockdev_test.cpp.
#include "trigger/tool.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include <unistd.h>

#include "trigger/tool_test_util.h"

namespace fvv::trigger {
namespace {

using testing::ToolRun;

ToolRun run_tool(std::vector<std::string> args) {
  const std::atomic<bool> stop{false};
  return testing::run_tool(std::move(args), stop);
}

// Catches: a drive that ignores --rate or --seconds, a count that is not the pulses delivered
// (the summary's pulses against first..last index), and a measured rate off the schedule.
TEST(TriggerTool, DriveCountsThePulsesOfTheSchedule) {
  const ToolRun r = run_tool({"drive", "--backend", "sim", "--rate", "200", "--seconds", "1.2", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["mode"], "drive");
  const auto pulses = j["pulses"].get<std::uint64_t>();
  // The first pulse waits for the next whole 100 ms: 1.1 to 1.2 s of pulses at 200 Hz.
  EXPECT_GE(pulses, 200u);
  EXPECT_LE(pulses, 242u);
  EXPECT_EQ(j["last_index"].get<std::uint64_t>() - j["first_index"].get<std::uint64_t>() + 1, pulses);
  EXPECT_NEAR(j["measured_rate_hz"].get<double>(), 200.0, 5.0);  // delivery times, on a busy machine
  EXPECT_TRUE(j["missing"].empty());
  EXPECT_NE(r.err.find("pulses in"), std::string::npos) << r.err;
}

// The example daemon config (a sim generator at 25 Hz), with `replace` applied to its text, in a
// file of this test's own.
std::filesystem::path example_config(const std::string& name, const std::string& from = "", const std::string& to = "") {
  std::ifstream in(std::string(FVV_SOURCE_DIR) + "/examples/daemon-sim.toml");
  EXPECT_TRUE(in) << "examples/daemon-sim.toml";
  std::string text((std::istreambuf_iterator<char>(in)), {});
  if (!from.empty()) {
    const auto at = text.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    if (at != std::string::npos) text.replace(at, from.size(), to);
  }
  const auto path = std::filesystem::temp_directory_path() /
                    ("fvv_trigger_tool_test_" + std::to_string(::getpid()) + "_" + name + ".toml");
  std::ofstream(path) << text;
  return path;
}

// Catches: --config not read (its [trigger] names the sim line at 25 Hz), or read but
// overriding the flags given with it.
TEST(TriggerTool, TheLineComesFromTheDaemonsConfig) {
  const auto path = example_config("sim");
  ToolRun r = run_tool({"drive", "--config", path.string(), "--seconds", "0.6", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["backend"], "sim");
  EXPECT_EQ(j["rate_hz"].get<double>(), 25.0);
  r = run_tool({"drive", "--config", path.string(), "--rate", "50", "--seconds", "0.2", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["rate_hz"].get<double>(), 50.0);
  std::filesystem::remove(path);
}

// Catches: `drive --config` on a host that listens (its input driven as an output against the
// trigger host's on the same wire), and `watch` of a generator's own output line.
TEST(TriggerTool, TheConfigsRoleDecidesWhatMayBeDone) {
  const auto listener = example_config("listener", "backend = \"sim\"\nrole = \"generator\"",
                                       "backend = \"gpiod\"\nrole = \"listener\"\nchip = \"gpiochip9\"\nline = 3");
  ToolRun r = run_tool({"drive", "--config", listener.string(), "--seconds", "0.1"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("listens"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("gpiochip9"), std::string::npos) << "the chip was opened: " << r.err;
  const auto generator = example_config("generator");
  r = run_tool({"watch", "--config", generator.string(), "--seconds", "0.1"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("drives the trigger"), std::string::npos) << r.err;
  std::filesystem::remove(listener);
  std::filesystem::remove(generator);
}

// Catches: a run without a line, a gpiod line without its chip, a usb line without its device,
// or a watch of a line that cannot be watched that starts anyway (or crashes) instead of
// saying what to give; bad arguments with exit 2 like every fvv command.
TEST(TriggerTool, MissingOrWrongLinesAreClearErrors) {
  struct Case {
    std::vector<std::string> args;
    int code;
    std::vector<std::string> says;  // in stderr
  };
  const Case cases[] = {
      {{"drive", "--rate", "15"}, 1, {"--backend", "--config"}},
      {{"watch", "--backend", "gpiod", "--rate", "15"}, 1, {"--chip"}},
      // Not line 0 by default (on a Raspberry Pi GPIO0 is the HAT EEPROM's bus).
      {{"drive", "--backend", "gpiod", "--chip", "gpiochip0", "--rate", "15"}, 1, {"--line"}},
      {{"drive", "--backend", "usb", "--rate", "15"}, 1, {"--device"}},
      {{"drive", "--backend", "sim"}, 1, {"--rate"}},
      {{"watch", "--backend", "sim", "--rate", "15", "--seconds", "0.1"}, 1, {"generator"}},
      {{"drive", "--backend", "gpio", "--rate", "15"}, 2, {"gpiod"}},
  };
  ToolRun r;
  for (const Case& c : cases) {
    r = run_tool(c.args);
    EXPECT_EQ(r.code, c.code) << c.args[0] << " " << c.args[1] << ": " << r.err;
    for (const std::string& word : c.says) EXPECT_NE(r.err.find(word), std::string::npos) << r.err;
  }
  r = run_tool({"blink"});
  EXPECT_EQ(r.code, 2);
  r = run_tool({"drive", "--config", "/nonexistent/captured.toml"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("captured.toml"), std::string::npos) << r.err;
  r = run_tool({"list"});
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("sim\n"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace fvv::trigger
