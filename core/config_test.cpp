#include "core/config.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "core/atomic_file.h"
#include "core/daemon_config.h"
#include "core/rig_config.h"

namespace fvv {
namespace {

namespace fs = std::filesystem;

const fs::path kExamples = fs::path(FVV_SOURCE_DIR) / "examples";

std::string read_text(const fs::path& p) { return read_file(p).value(); }

// Replaces the first occurrence of `from` (which must exist) in `text`.
std::string replaced(std::string text, std::string_view from, std::string_view to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << "test bug: '" << from << "' not in the text";
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

void expect_contains(const std::string& message, std::string_view part) {
  EXPECT_NE(message.find(part), std::string::npos) << "'" << part << "' not in: " << message;
}

// Catches: a bearer-token file that group or others can read being accepted (fvv-captured's
// api.token_file and the rig's hosts' token_file share read_secret_file), the token keeping its
// trailing newline (every request would then be refused), or an empty token passing as "no
// token". The mode is checked on the file, so the test sets it explicitly.
TEST(Config, SecretFilesMustBePrivateAndNotEmpty) {
  const fs::path dir = fs::temp_directory_path() / ("fvv_secret_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path token = dir / "token";
  ASSERT_TRUE(write_file_atomically(token, "  s3cret-token\n").ok());
  fs::permissions(token, fs::perms::owner_read | fs::perms::owner_write);
  auto ok = read_secret_file(token, "api.token_file");
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  EXPECT_EQ(*ok, "s3cret-token");

  fs::permissions(token, fs::perms::group_read, fs::perm_options::add);
  auto shared = read_secret_file(token, "token_file");
  ASSERT_FALSE(shared.ok());
  EXPECT_EQ(shared.error().code, ErrorCode::kInvalidArgument);
  expect_contains(shared.error().message, "token_file");
  expect_contains(shared.error().message, "chmod 600");

  ASSERT_TRUE(write_file_atomically(token, " \n").ok());
  fs::permissions(token, fs::perms::owner_read | fs::perms::owner_write);
  auto empty = read_secret_file(token, "api.token_file");
  ASSERT_FALSE(empty.ok());
  expect_contains(empty.error().message, "empty");

  auto missing = read_secret_file(dir / "nope", "api.token_file");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
  fs::remove_all(dir);
}

// Catches: accessor errors that do not give FILE:LINE and the dotted KEY path (with the array
// index) in the form technicians grep for, or that mislabel the offending value.
TEST(Config, TypedAccessorErrorsNameFileLineAndKey) {
  const std::string text =
      "[rig]\n"               // 1
      "name = \"r\"\n"        // 2
      "\n"                    // 3
      "[[hosts]]\n"           // 4
      "port = 1\n"            // 5
      "\n"                    // 6
      "[[hosts]]\n"           // 7
      "port = 2\n"            // 8
      "\n"                    // 9
      "[[hosts]]\n"           // 10
      "name = \"c\"\n"        // 11
      "port = \"abc\"\n"      // 12
      "ratio = 1.5\n"         // 13
      "on = true\n"           // 14
      "list = [\"a\", 3]\n";  // 15
  auto file = ConfigFile::parse(text, "rig.toml");
  ASSERT_TRUE(file.ok()) << file.error().message;
  auto hosts = file->root().get_table_array("hosts", true);
  ASSERT_TRUE(hosts.ok());
  ASSERT_EQ(hosts->size(), 3u);
  const ConfigTable& h = (*hosts)[2];
  EXPECT_EQ(h.path(), "hosts[2]");

  auto port = h.get_int("port", 1, 65535);
  ASSERT_FALSE(port.ok());
  EXPECT_EQ(port.error().message,
            "rig.toml:12: key 'hosts[2].port': expected an integer 1-65535, got \"abc\"");
  EXPECT_EQ(port.error().code, ErrorCode::kParse);

  auto range = (*hosts)[0].get_int("port", 1024, 65535);
  ASSERT_FALSE(range.ok());
  EXPECT_EQ(range.error().message,
            "rig.toml:5: key 'hosts[0].port': expected an integer 1024-65535, got 1");
  EXPECT_EQ(range.error().code, ErrorCode::kOutOfRange);

  EXPECT_EQ(h.get_double("ratio", 0.0, 2.0).value(), 1.5);
  EXPECT_EQ((*hosts)[1].get_double("port", 0.0, 5.0).value(), 2.0);  // integers are numbers
  expect_contains(h.get_positive_double("ratio", 1.0).error().message,
                  "rig.toml:13: key 'hosts[2].ratio': expected a number > 0 and <= 1, got 1.5");
  expect_contains(h.get_int("ratio", 0, 5).error().message, "got 1.5");
  EXPECT_TRUE(h.get_bool("on").value());
  expect_contains(h.get_string("on").error().message,
                  "rig.toml:14: key 'hosts[2].on': expected a string, got true");
  expect_contains(h.get_string_array("list").error().message,
                  "rig.toml:15: key 'hosts[2].list[1]': expected a string, got 3");

  auto missing = h.get_string("address");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().code, ErrorCode::kNotFound);
  EXPECT_EQ(missing.error().message, "rig.toml:10: missing key 'hosts[2].address' in [hosts[2]]");

  EXPECT_EQ(h.get_string_or("address", "localhost").value(), "localhost");
  EXPECT_EQ(h.get_int_or("timeout", 7, 0, 10).value(), 7);
  EXPECT_FALSE(h.get_int_or("port", 7, 0, 10).ok());  // present but wrong is still an error

  auto choice = file->root().get_table("rig")->get_choice("name", {"gpiod", "usb", "sim"});
  ASSERT_FALSE(choice.ok());
  EXPECT_EQ(choice.error().message,
            "rig.toml:2: key 'rig.name': expected one of gpiod, usb, sim, got \"r\"");
  expect_contains(file->root().get_table("nope").error().message, "missing key 'nope'");
  expect_contains(file->root().get_table_array("rig", true).error().message,
                  "expected an array of tables");
}

// Catches: typos accepted silently (a misspelt key would fall back to its default), and errors
// without the line of the misspelt key.
TEST(Config, UnknownKeysAreRejectedWithSuggestion) {
  auto file = ConfigFile::parse("[api]\nbind = \"127.0.0.1\"\nprot = 8700\n", "daemon.toml");
  ASSERT_TRUE(file.ok());
  auto s = file->root().get_table("api")->check_keys({"bind", "port", "token_file"});
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().code, ErrorCode::kParse);
  EXPECT_EQ(s.error().message,
            "daemon.toml:3: unknown key 'api.prot' (did you mean 'port'?); allowed here: bind, "
            "port, token_file");
  auto far = ConfigFile::parse("zzz = 1\n", "x.toml")->root().check_keys({"daemon"});
  ASSERT_FALSE(far.ok());
  EXPECT_EQ(far.error().message, "x.toml:1: unknown key 'zzz'; allowed here: daemon");
}

// Catches: toml++ parse errors reported without file:line:column, or thrown through the API.
TEST(Config, SyntaxErrorsHaveLineAndColumn) {
  auto file = ConfigFile::parse("[daemon]\nname = \"a\"\nport 8700\n", "daemon.toml");
  ASSERT_FALSE(file.ok());
  EXPECT_EQ(file.error().code, ErrorCode::kParse);
  expect_contains(file.error().message, "daemon.toml:3:");
  expect_contains(file.error().message, "TOML syntax error");
  // Duplicate keys are a syntax error in TOML.
  auto dup = ConfigFile::parse("a = 1\na = 2\n", "d.toml");
  ASSERT_FALSE(dup.ok());
  expect_contains(dup.error().message, "d.toml:2:");
  auto none = ConfigFile::load("/nonexistent-fvv/daemon.toml");
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.error().code, ErrorCode::kNotFound);
}

// Catches: example files that drift from the parser (a shipped example that does not load is
// the first thing a technician copies), and values read into the wrong fields.
TEST(Config, ShippedExamplesLoad) {
  auto sim = load_daemon_config(kExamples / "daemon-sim.toml");
  ASSERT_TRUE(sim.ok()) << sim.error().message;
  EXPECT_EQ(sim->name, "sim-a");
  EXPECT_EQ(sim->trigger.backend, TriggerBackend::kSim);
  EXPECT_EQ(sim->trigger.role, TriggerRole::kGenerator);
  ASSERT_EQ(sim->cameras.size(), 2u);
  EXPECT_EQ(sim->cameras[1].pixel_format, PixelFormat::kBayerRggb8);
  EXPECT_EQ(sim->cameras[1].gain_db, 0.0);  // default
  EXPECT_FALSE(sim->recording.o_direct);
  EXPECT_EQ(sim->api.port, 8701);

  auto aravis = load_daemon_config(kExamples / "daemon-aravis.toml");
  ASSERT_TRUE(aravis.ok()) << aravis.error().message;
  EXPECT_EQ(aravis->trigger.backend, TriggerBackend::kGpiod);
  EXPECT_EQ(aravis->trigger.chip, "gpiochip0");
  EXPECT_EQ(aravis->trigger.line, 17);
  EXPECT_EQ(aravis->trigger.rate_hz, 30.0);
  ASSERT_EQ(aravis->cameras.size(), 2u);
  EXPECT_EQ(aravis->cameras[0].backend, CameraBackend::kAravis);
  EXPECT_EQ(aravis->cameras[0].serial, "FVV-0001");
  EXPECT_EQ(aravis->cameras[1].address, "192.168.10.12");
  EXPECT_EQ(aravis->cameras[1].trigger_source, "Line0");
  EXPECT_EQ(aravis->cameras[1].gain_db, 2.5);
  EXPECT_EQ(aravis->api.token_file, fs::path("/etc/fvv/api-token"));
  EXPECT_EQ(aravis->find_camera("cam1")->width, 1920);
  EXPECT_EQ(aravis->find_camera("cam9"), nullptr);

  auto uvc = load_daemon_config(kExamples / "daemon-uvc.toml");
  ASSERT_TRUE(uvc.ok()) << uvc.error().message;
  EXPECT_EQ(uvc->cameras[0].backend, CameraBackend::kV4l2);
  EXPECT_EQ(uvc->cameras[1].device, "/dev/video2");
  EXPECT_EQ(uvc->cameras[0].pixel_format, PixelFormat::kMono8);

  auto rig = load_rig_config(kExamples / "rig-sim.toml");
  ASSERT_TRUE(rig.ok()) << rig.error().message;
  EXPECT_EQ(rig->name, "sim-studio");
  ASSERT_EQ(rig->hosts.size(), 4u);
  EXPECT_EQ(rig->trigger_host, "sim-a");
  EXPECT_EQ(rig->clock_offset_warn_ms, 2.0);
  EXPECT_EQ(rig->host_of_camera("cam5")->name, "sim-c");
  EXPECT_EQ(rig->find_host("sim-d")->port, 8704);
  // The sim daemon example is the rig example's first host.
  EXPECT_EQ(rig->find_host(sim->name)->port, sim->api.port);
}

struct BadDaemon {
  const char* from;
  const char* to;
  std::vector<const char*> expected;
};

// Catches: invalid daemon configs accepted (they fail later, mid-take, or record from the wrong
// device) and errors that do not point at the file, line and key.
TEST(DaemonConfig, RejectsInvalidConfigsNamingFileLineAndKey) {
  const std::string good = read_text(kExamples / "daemon-aravis.toml");
  ASSERT_TRUE(parse_daemon_config(good, "d.toml").ok());
  const std::vector<BadDaemon> cases = {
      {"name = \"capture-a\"", "name = \"capture a\"", {"key 'daemon.name'", "daemon name"}},
      {"name = \"capture-a\"", "nmae = \"capture-a\"", {"unknown key 'daemon.nmae'", "'name'"}},
      {"port = 8700", "port = 70000", {"key 'api.port'", "1-65535, got 70000"}},
      {"port = 8700", "port = \"abc\"", {"key 'api.port'", "got \"abc\""}},
      {"bind = \"0.0.0.0\"", "bind = \"studio.local\"", {"key 'api.bind'", "IPv4 or IPv6"}},
      {"token_file = \"/etc/fvv/api-token\"\n", "", {"key 'api.token_file'", "beyond loopback"}},
      {"backend = \"gpiod\"", "backend = \"gpio\"", {"key 'trigger.backend'", "gpiod, usb, sim"}},
      {"role = \"generator\"", "role = \"master\"", {"key 'trigger.role'"}},
      {"chip = \"gpiochip0\"\n", "", {"missing key 'trigger.chip' in [trigger]"}},
      {"line = 17", "line = -1", {"key 'trigger.line'"}},
      {"line = 17", "line = 17\ndevice = \"16c0:05dc\"", {"key 'trigger.device'", "usb"}},
      {"rate_hz = 30.0", "rate_hz = 0", {"key 'trigger.rate_hz'", "> 0"}},
      {"buffer_pool_mb = 1024", "buffer_pool_mb = 1024.5", {"key 'recording.buffer_pool_mb'"}},
      {"o_direct = true", "o_direct = \"yes\"", {"key 'recording.o_direct'", "true or false"}},
      {"writer_threads = 2", "writer_threads = 0", {"key 'recording.writer_threads'", "1-16"}},
      {"id = \"cam0\"", "id = \"cam/0\"", {"key 'cameras[0].id'", "camera id"}},
      {"id = \"cam1\"", "id = \"cam0\"", {"key 'cameras[1].id'", "used twice"}},
      {"backend = \"aravis\"", "backend = \"gige\"", {"key 'cameras[0].backend'"}},
      {"serial = \"FVV-0001\"\n", "", {"key 'cameras[0].serial'", "exactly one of"}},
      {"serial = \"FVV-0001\"",
       "serial = \"FVV-0001\"\naddress = \"10.0.0.1\"",
       {"key 'cameras[0].address'", "exactly one of"}},
      {"address = \"192.168.10.12\"", "address = \"192.168.10\"", {"key 'cameras[1].address'"}},
      {"address = \"192.168.10.12\"",
       "serial = \"FVV-0001\"",
       {"cameras[1].serial", "same camera"}},
      {"trigger_source = \"Line0\"",
       "trigger_source = \"Lin0\"",
       {"key 'cameras[0].trigger_source'"}},
      {"serial = \"FVV-0001\"",
       "serial = \"FVV-0001\"\ndevice = \"/dev/video0\"",
       {"key 'cameras[0].device'", "v4l2"}},
      {"pixel_format = \"bayer_rggb8\"",
       "pixel_format = \"BayerRG8\"",
       {"key 'cameras[0].pixel_format'", "bayer_rggb8"}},
      {"width = 1920", "width = 1921", {"key 'cameras[0].width'", "even"}},
      {"height = 1080", "height = 0", {"key 'cameras[0].height'"}},
      {"fps = 30.0", "fps = 15.0", {"key 'cameras[0].fps'", "slower than the trigger"}},
      {"exposure_us = 8000", "exposure_us = 40000", {"key 'cameras[0].exposure_us'", "longer"}},
      {"gain_db = 0.0", "gain_db = -3", {"key 'cameras[0].gain_db'"}},
      {"gain_db = 0.0", "gain_dB = 0.0", {"unknown key 'cameras[0].gain_dB'", "'gain_db'"}},
      {"[recording]", "[recordings]", {"unknown key 'recordings'", "'recording'"}},
  };
  for (const BadDaemon& c : cases) {
    auto config = parse_daemon_config(replaced(good, c.from, c.to), "d.toml");
    ASSERT_FALSE(config.ok()) << c.to;
    EXPECT_EQ(config.error().message.rfind("d.toml:", 0), 0u) << config.error().message;
    for (const char* part : c.expected) expect_contains(config.error().message, part);
  }
  // The line is the one of the offending key.
  auto config = parse_daemon_config(replaced(good, "fps = 30.0", "fps = \"fast\""), "d.toml");
  ASSERT_FALSE(config.ok());
  const std::size_t line =
      1 + std::count(good.begin(), good.begin() + good.find("fps = 30.0"), '\n');
  expect_contains(config.error().message, fmt::format("d.toml:{}: key 'cameras[0].fps'", line));
}

// Catches: backend-specific keys validated for the wrong backend (a sim camera with a serial, a
// usb trigger with a malformed device id).
TEST(DaemonConfig, BackendSpecificKeys) {
  const std::string sim = read_text(kExamples / "daemon-sim.toml");
  expect_contains(
      parse_daemon_config(
          replaced(sim, "backend = \"sim\"\nrole", "backend = \"sim\"\nline = 3\nrole"), "s.toml")
          .error()
          .message,
      "key 'trigger.line'");
  const std::string usb_ok = replaced(sim, "backend = \"sim\"\nrole",
                                      "backend = \"usb\"\ndevice = \"16c0:05DC:box1\"\nrole");
  auto usb = parse_daemon_config(usb_ok, "s.toml");
  ASSERT_TRUE(usb.ok()) << usb.error().message;
  EXPECT_EQ(usb->trigger.device, "16c0:05DC:box1");
  EXPECT_EQ(usb->trigger.line, 0);
  expect_contains(parse_daemon_config(replaced(usb_ok, "16c0:05DC:box1", "16c0-05dc"), "s.toml")
                      .error()
                      .message,
                  "key 'trigger.device'");
  expect_contains(parse_daemon_config(replaced(sim, "id = \"cam1\"\nbackend = \"sim\"",
                                               "id = \"cam1\"\nbackend = \"sim\"\nserial = \"x\""),
                                      "s.toml")
                      .error()
                      .message,
                  "key 'cameras[1].serial'");
  expect_contains(
      parse_daemon_config(replaced(sim, "[[cameras]]\nid = \"cam0\"", "[[camera]]\nid = \"cam0\""),
                          "s.toml")
          .error()
          .message,
      "unknown key 'camera' (did you mean 'cameras'?)");
}

// Catches: relative paths resolved against the working directory instead of the config file's
// folder (a daemon started by systemd runs in /).
TEST(DaemonConfig, RelativePathsAreTakenFromTheConfigFolder) {
  char pattern[] = "/tmp/fvv_config_test.XXXXXX";
  const fs::path dir = ::mkdtemp(pattern);
  std::string text = read_text(kExamples / "daemon-sim.toml");
  text = replaced(text, "recording_root = \"/tmp/fvv/recordings\"", "recording_root = \"rec\"");
  text = replaced(text, "port = 8701", "port = 8701\ntoken_file = \"secret/token\"");
  ASSERT_TRUE(write_file_atomically(dir / "d.toml", text).ok());
  auto config = load_daemon_config(dir / "d.toml");
  ASSERT_TRUE(config.ok()) << config.error().message;
  EXPECT_EQ(config->recording_root, dir / "rec");
  EXPECT_EQ(config->api.token_file, dir / "secret/token");
  EXPECT_EQ(config->source, dir / "d.toml");
  fs::remove_all(dir);
}

// Catches: rig configs whose cross-host invariants are broken (a camera recorded twice, two
// hosts on one endpoint, a trigger host that does not exist) accepted silently.
TEST(RigConfig, RejectsInvalidRigs) {
  const std::string good = read_text(kExamples / "rig-sim.toml");
  const std::vector<BadDaemon> cases = {
      {"trigger_host = \"sim-a\"",
       "trigger_host = \"sim-x\"",
       {"key 'rig.trigger_host'", "not one of the hosts (sim-a, sim-b, sim-c, sim-d)"}},
      {"name = \"sim-b\"", "name = \"sim-a\"", {"key 'hosts[1].name'", "used twice"}},
      {"cameras = [\"cam2\", \"cam3\"]",
       "cameras = [\"cam2\", \"cam1\"]",
       {"key 'hosts[1].cameras'", "already recorded by host \"sim-a\""}},
      {"cameras = [\"cam2\", \"cam3\"]", "cameras = []", {"key 'hosts[1].cameras'", "at least"}},
      {"cameras = [\"cam2\", \"cam3\"]", "cameras = [\"cam 2\"]", {"key 'hosts[1].cameras'"}},
      {"port = 8702", "port = 8701", {"key 'hosts[1].port'", "127.0.0.1 port 8701"}},
      {"port = 8702", "port = 0", {"key 'hosts[1].port'", "1-65535, got 0"}},
      {"address = \"localhost\"", "address = \"bad host\"", {"key 'hosts[2].address'"}},
      {"address = \"localhost\"",
       "adress = \"localhost\"",
       {"unknown key 'hosts[2].adress' (did you mean 'address'?)"}},
      {"clock_offset_warn_ms = 2.0",
       "clock_offset_warn_ms = -1",
       {"key 'rig.clock_offset_warn_ms'"}},
      {"clock_offset_warn_ms = 2.0",
       "process = \"later\"",
       {"key 'rig.process'", "none, exec, systemd"}},
      {"name = \"sim-studio\"", "name = \"\"", {"key 'rig.name'", "empty"}},
  };
  for (const BadDaemon& c : cases) {
    auto config = parse_rig_config(replaced(good, c.from, c.to), "rig.toml");
    ASSERT_FALSE(config.ok()) << c.to;
    EXPECT_EQ(config.error().message.rfind("rig.toml:", 0), 0u) << config.error().message;
    for (const char* part : c.expected) expect_contains(config.error().message, part);
  }
  expect_contains(
      parse_rig_config("[rig]\nname = \"r\"\ntrigger_host = \"a\"\n", "r.toml").error().message,
      "missing key 'hosts'");
}

// Catches: address checks that accept garbage or reject real addresses.
TEST(DaemonConfig, AddressChecks) {
  for (const char* ok : {"127.0.0.1", "0.0.0.0", "::", "::1", "fe80::1", "10.1.2.3"}) {
    EXPECT_TRUE(is_ip_address(ok)) << ok;
  }
  for (const char* bad : {"", "1.2.3", "1.2.3.256", "localhost", "::g"}) {
    EXPECT_FALSE(is_ip_address(bad)) << bad;
  }
  for (const char* ok : {"localhost", "capture-a", "cap1.studio.example.org", "a"}) {
    EXPECT_TRUE(is_hostname(ok)) << ok;
  }
  for (const char* bad : {"", "-a", "a-", "a..b", "a b", "a_b", ".a"}) {
    EXPECT_FALSE(is_hostname(bad)) << bad;
  }
  EXPECT_TRUE(is_loopback_address("127.0.0.1"));
  EXPECT_TRUE(is_loopback_address("127.8.9.1"));
  EXPECT_TRUE(is_loopback_address("::1"));
  EXPECT_FALSE(is_loopback_address("0.0.0.0"));
  EXPECT_FALSE(is_loopback_address("::"));
}

}  // namespace
}  // namespace fvv

namespace fvv {
namespace {

// Catches: a crash, hang or exception escaping on malformed input: thousands of random byte
// edits of the shipped examples must each give a config or an error, nothing else.
TEST(Config, RandomlyCorruptedFilesNeverCrash) {
  std::mt19937 rng(12);
  const char* files[] = {"daemon-sim.toml", "daemon-aravis.toml", "daemon-uvc.toml",
                         "rig-sim.toml"};
  const char alphabet[] = "=[]{}\"'.,#\n 0123456789-+_abcxyz\\\t\x01\xff";
  int errors = 0;
  for (const char* name : files) {
    const std::string good = read_text(kExamples / name);
    std::uniform_int_distribution<std::size_t> pos(0, good.size() - 1);
    std::uniform_int_distribution<std::size_t> pick(0, sizeof alphabet - 2);
    for (int trial = 0; trial < 500; ++trial) {
      std::string text = good;
      for (int edit = 0; edit < 1 + trial % 4; ++edit) {
        const std::size_t at = pos(rng) % text.size();
        switch (rng() % 3) {
          case 0:
            text[at] = alphabet[pick(rng)];
            break;
          case 1:
            text.erase(at, 1 + rng() % 8);
            break;
          default:
            text.insert(at, 1, alphabet[pick(rng)]);
            break;
        }
      }
      const bool ok = std::string_view(name).starts_with("rig")
                          ? parse_rig_config(text, name).ok()
                          : parse_daemon_config(text, name).ok();
      errors += ok ? 0 : 1;
    }
  }
  EXPECT_GT(errors, 1000);  // most edits must be caught
}

}  // namespace
}  // namespace fvv
