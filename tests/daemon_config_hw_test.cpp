// The daemon config keys of the hardware backends (v4l2 io / capture_format / stream_buffers /
// device by card or bus; the usb trigger's device forms and pin range), parsed from the shipped
// examples with one key changed.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "core/daemon_config.h"

namespace fvv {
namespace {

std::string example(const char* name) {
  std::ifstream in(std::string(FVV_SOURCE_DIR) + "/examples/" + name);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

// Catches: the v4l2 examples' keys not read (or read into the wrong camera), defaults that
// differ from docs/config.md, and bad values accepted instead of refused naming the key.
TEST(DaemonConfigHardware, V4l2KeysAreReadAndChecked) {
  const std::string uvc = example("daemon-uvc.toml");
  auto c = parse_daemon_config(uvc, "uvc.toml");
  ASSERT_TRUE(c.ok()) << c.error().message;
  EXPECT_EQ(c->cameras[0].io, "auto");
  EXPECT_EQ(c->cameras[0].capture_format, "grey");
  EXPECT_EQ(c->cameras[0].stream_buffers, 4);
  EXPECT_EQ(c->cameras[1].io, "userptr");
  EXPECT_EQ(c->cameras[1].capture_format, "auto");
  EXPECT_EQ(c->cameras[1].device, "/dev/video2");
  EXPECT_EQ(c->cameras[1].stream_buffers, 6);
  EXPECT_EQ(c->cameras[1].pixel_format, PixelFormat::kRgb8);
  struct Bad {
    std::string from, to, key;
  };
  const std::vector<Bad> cases = {
      {"io = \"userptr\"", "io = \"dma\"", "cameras[1].io"},
      {"capture_format = \"grey\"", "capture_format = \"nv12\"", "cameras[0].capture_format"},
      {"stream_buffers = 6", "stream_buffers = 64", "cameras[1].stream_buffers"},
      {"device = \"/dev/video2\"", "device = \"card:\"", "cameras[1].device"},
      {"device = \"/dev/video2\"", "device = \"video2\"", "cameras[1].device"},
      {"device = \"/dev/video2\"", "device = \"bus:\"", "cameras[1].device"},
  };
  for (const Bad& b : cases) {
    auto bad = parse_daemon_config(replaced(uvc, b.from, b.to), "uvc.toml");
    ASSERT_FALSE(bad.ok()) << b.to;
    EXPECT_NE(bad.error().message.find("key '" + b.key + "'"), std::string::npos) << bad.error().message;
  }
  for (const char* named : {"card:Example Colour Camera", "bus:usb-0000:00:14.0-3"}) {
    auto by_name = parse_daemon_config(
        replaced(uvc, "device = \"/dev/video2\"", std::string("device = \"") + named + "\""), "uvc.toml");
    ASSERT_TRUE(by_name.ok()) << by_name.error().message;
    EXPECT_EQ(by_name->cameras[1].device, named);
  }
  // v4l2 keys on another backend are refused, naming the backend they belong to.
  const std::string sim = example("daemon-sim.toml");
  auto io_on_sim = parse_daemon_config(
      replaced(sim, "id = \"cam0\"\nbackend = \"sim\"", "id = \"cam0\"\nbackend = \"sim\"\nio = \"mmap\""), "s.toml");
  ASSERT_FALSE(io_on_sim.ok());
  EXPECT_NE(io_on_sim.error().message.find("key 'cameras[0].io'"), std::string::npos) << io_on_sim.error().message;
}

// Catches: a usb trigger device form that the backend understands but the config refuses (or
// the reverse), and a pin beyond the FTDI's 8-bit bit-bang port accepted.
TEST(DaemonConfigHardware, UsbTriggerDeviceForms) {
  const std::string sim = example("daemon-sim.toml");
  auto with = [&](const std::string& device, int line) {
    return parse_daemon_config(replaced(sim, "backend = \"sim\"\nrole",
                                        "backend = \"usb\"\ndevice = \"" + device + "\"\nline = " +
                                            std::to_string(line) + "\nrole"),
                               "s.toml");
  };
  for (const char* ok : {"0403:6014", "0403:6001:A10K3XYZ", "serial:A10K3XYZ", "001:004", "3:12"}) {
    auto c = with(ok, 3);
    EXPECT_TRUE(c.ok()) << ok << ": " << c.error().message;
  }
  for (const char* bad : {"A10K3XYZ", "0403", "1234:5", "serial:", "0403:6014:"}) {
    auto c = with(bad, 3);
    ASSERT_FALSE(c.ok()) << bad;
    EXPECT_NE(c.error().message.find("key 'trigger.device'"), std::string::npos) << c.error().message;
  }
  auto pin = with("0403:6014", 8);
  ASSERT_FALSE(pin.ok());
  EXPECT_NE(pin.error().message.find("key 'trigger.line'"), std::string::npos) << pin.error().message;
}

}  // namespace
}  // namespace fvv
