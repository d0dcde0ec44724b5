#include "core/gl/context.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <string>
#include <thread>

#include "core/gl/framebuffer.h"
#include "core/gl/gl_test_util.h"

namespace fvv::gl {
namespace {

using testing::GlTest;

class ContextTest : public GlTest {};

// Catches: a compatibility or ES context, a version below 4.5, empty driver strings (what
// docs/gl.md and the benchmarks report).
TEST_F(ContextTest, IsOpenGl45CoreAndReportsTheRenderer) {
  const ContextInfo& info = context().info();
  EXPECT_FALSE(info.gl_renderer.empty());
  EXPECT_FALSE(info.gl_version.empty());
  EXPECT_FALSE(info.egl_vendor.empty());
  GLint major = 0, minor = 0, profile = 0;
  glGetIntegerv(GL_MAJOR_VERSION, &major);
  glGetIntegerv(GL_MINOR_VERSION, &minor);
  glGetIntegerv(GL_CONTEXT_PROFILE_MASK, &profile);
  EXPECT_GE(major * 10 + minor, 45);
  EXPECT_TRUE(profile & GL_CONTEXT_CORE_PROFILE_BIT);
  EXPECT_TRUE(context().is_current());
  std::printf("GL_RENDERER: %s\nGL_VERSION: %s\nEGL: %s %s via %s\n", info.gl_renderer.c_str(),
              info.gl_version.c_str(), info.egl_vendor.c_str(), info.egl_version.c_str(),
              info.platform.c_str());
}

// Catches: the EGL_EXT_platform_device fallback being broken (it is what a GPU machine without
// Mesa uses), and a second Context's destructor terminating the display under the first.
TEST_F(ContextTest, DevicePlatformWorksBesideTheFirstContext) {
  {
    ContextOptions options;
    options.platform = Platform::kDevice;
    auto device = Context::create(options);
    ASSERT_TRUE(device.ok()) << device.error().message;
    EXPECT_EQ(device.value()->info().platform.rfind("device", 0), 0u);
    EXPECT_TRUE(device.value()->is_current());
    EXPECT_FALSE(context().is_current());
  }
  ASSERT_TRUE(context().make_current().ok());
  auto fb = Framebuffer::create({4, 4, {ColorFormat::kR8}, DepthFormat::kNone});
  ASSERT_TRUE(fb.ok()) << fb.error().message;
}

// Catches: an out-of-range device index silently picking another GPU.
TEST_F(ContextTest, BadDeviceIndexIsAnError) {
  ContextOptions options;
  options.platform = Platform::kDevice;
  options.device_index = 99;
  auto device = Context::create(options);
  ASSERT_FALSE(device.ok());
  EXPECT_EQ(device.error().code, ErrorCode::kInvalidArgument) << device.error().message;
  EXPECT_NE(device.error().message.find("99"), std::string::npos);
  ASSERT_TRUE(context().make_current().ok());
}

// Catches: the debug callback not installed (GL errors vanish), messages not cleared by take,
// check_gl_error not draining or naming errors.
TEST_F(ContextTest, DebugOutputCollectsGlErrors) {
  glEnable(0xdead);  // GL_INVALID_ENUM
  EXPECT_GE(context().debug_error_count(), 1u);
  const auto messages = context().take_debug_messages();
  ASSERT_FALSE(messages.empty());
  EXPECT_EQ(messages[0].type, static_cast<GLenum>(GL_DEBUG_TYPE_ERROR));
  EXPECT_NE(messages[0].to_string().find("error"), std::string::npos) << messages[0].to_string();
  EXPECT_EQ(context().debug_message_count(), 0u);
  const Status s = check_gl_error("glEnable(0xdead)");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().code, ErrorCode::kInternal);
  EXPECT_EQ(s.error().message, "glEnable(0xdead): GL_INVALID_ENUM");
  EXPECT_TRUE(check_gl_error("again").ok());
}

// Catches: contexts that cannot live on two threads at once (the tracker runs independent
// evaluations on two threads, each with its own context).
TEST_F(ContextTest, ContextsOnTwoThreadsRenderIndependently) {
  std::string thread_error;
  std::array<std::uint8_t, 4> thread_pixel{};
  std::thread worker([&] {
    auto other = Context::create();
    if (!other.ok()) {
      thread_error = other.error().message;
      return;
    }
    auto fb = Framebuffer::create({2, 2, {ColorFormat::kRgba8}, DepthFormat::kNone});
    if (!fb.ok()) {
      thread_error = fb.error().message;
      return;
    }
    fb->clear_color(0, {1.0f, 0.0f, 0.0f, 1.0f});
    auto image = fb->read_rgb8();
    if (!image.ok()) {
      thread_error = image.error().message;
      return;
    }
    std::copy_n(image->data.begin(), 3, thread_pixel.begin());
  });
  auto fb = Framebuffer::create({2, 2, {ColorFormat::kRgba8}, DepthFormat::kNone});
  ASSERT_TRUE(fb.ok()) << fb.error().message;
  fb->clear_color(0, {0.0f, 0.0f, 1.0f, 1.0f});
  worker.join();
  ASSERT_TRUE(thread_error.empty()) << thread_error;
  EXPECT_EQ(thread_pixel[0], 255);
  EXPECT_EQ(thread_pixel[2], 0);
  EXPECT_TRUE(context().is_current());
  auto image = fb->read_rgb8();
  ASSERT_TRUE(image.ok()) << image.error().message;
  EXPECT_EQ(image->data[0], 0);
  EXPECT_EQ(image->data[2], 255);
}

// Catches: a crash, an abort or a vague message when no EGL driver is installed. A child
// process (this binary in --probe-context mode) runs with GLVND pointed at no vendor library,
// as on a machine without libegl-mesa0; it must fail with kNotFound naming what it tried and
// which packages to install.
TEST(ContextNoDriverTest, MissingEglDriverIsAClearError) {
  char self[4096] = {};
  ASSERT_GT(readlink("/proc/self/exe", self, sizeof(self) - 1), 0);
  const std::string command = std::string(
                                  "__EGL_VENDOR_LIBRARY_FILENAMES=/nonexistent/fvv_no_vendor.json "
                                  "__EGL_VENDOR_LIBRARY_DIRS=/nonexistent '") +
                              self + "' --probe-context 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string output;
  char buffer[512];
  while (std::fgets(buffer, sizeof(buffer), pipe) != nullptr) output += buffer;
  const int status = pclose(pipe);
  ASSERT_TRUE(WIFEXITED(status)) << "the child crashed: " << output;
  EXPECT_EQ(WEXITSTATUS(status), 0) << output;
  EXPECT_NE(output.find("error not found:"), std::string::npos) << output;
  EXPECT_NE(output.find("EGL_PLATFORM_SURFACELESS_MESA"), std::string::npos) << output;
  EXPECT_NE(output.find("EGL_EXT_platform_device"), std::string::npos) << output;
  EXPECT_NE(output.find("libegl-mesa0"), std::string::npos) << output;
}

}  // namespace
}  // namespace fvv::gl
