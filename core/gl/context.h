// A headless OpenGL 4.5 core context through EGL, with no window system, no X server and no
// /dev/dri needed (Mesa llvmpipe), or on a GPU when its EGL driver is installed.
//
// Display selection (ContextOptions::platform):
// - kSurfaceless: eglGetPlatformDisplay(EGL_PLATFORM_SURFACELESS_MESA) (Mesa's libegl-mesa0).
// - kDevice: EGL_EXT_platform_device, the devices eglQueryDevicesEXT lists, in order (Mesa's
//   software device, NVIDIA GPUs with their EGL driver).
// - kAuto (default): kSurfaceless, then kDevice. The default display (eglGetDisplay) is never
//   used: with no window system it fails to initialize here.
// The context is configless (EGL_KHR_no_config_context) and surfaceless
// (EGL_KHR_surfaceless_context): everything renders into framebuffer objects.
//
// Threads: a GL context is current on at most one thread at a time and every GL call (and every
// fvv::gl object's constructor and destructor) must be made on the thread where it is current.
// create() makes it current on the calling thread; make_current() moves it to another thread
// after release_current() on the old one. Several Contexts may exist at once, one per thread
// (e.g. two tracker threads evaluating independently); they share nothing.
//
// Lifetime: destroy every GL object of a Context before the Context (they delete their names on
// the current context). A Context releases and destroys itself in its destructor; the EGL display
// is terminated when its last Context goes (displays are process-wide in EGL).
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "core/gl/gl_api.h"
#include "core/result.h"

namespace fvv::gl {

enum class Platform { kAuto, kSurfaceless, kDevice };
// "auto", "surfaceless", "device".
std::string_view to_string(Platform platform);

struct ContextOptions {
  Platform platform = Platform::kAuto;
  // kDevice only: the index into eglQueryDevicesEXT's list; -1 takes the first that initializes.
  int device_index = -1;
  // Creates a debug context (EGL_CONTEXT_OPENGL_DEBUG) and installs a synchronous
  // glDebugMessageCallback that appends every message (errors, performance warnings, shader
  // compiler notes) to a list read with take_debug_messages(). Costs a little per call; off in
  // production paths, on in tests and when hunting a GL error.
  bool debug = false;
};

// What the driver says about itself (glGetString / eglQueryString).
struct ContextInfo {
  std::string platform;      // "surfaceless" or "device N"
  std::string egl_vendor;    // e.g. "Mesa Project"
  std::string egl_version;   // e.g. "1.5"
  std::string gl_vendor;     // e.g. "Mesa"
  std::string gl_renderer;   // e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  std::string gl_version;    // e.g. "4.5 (Core Profile) Mesa 22.3.6"
  std::string glsl_version;  // e.g. "4.50"
  bool software = false;     // llvmpipe / softpipe / swrast: a CPU rasterizer
};

// One message of the GL debug output (KHR_debug), as the driver sent it.
struct DebugMessage {
  GLenum source = 0;    // GL_DEBUG_SOURCE_*
  GLenum type = 0;      // GL_DEBUG_TYPE_* (GL_DEBUG_TYPE_ERROR for GL errors)
  GLenum severity = 0;  // GL_DEBUG_SEVERITY_*
  GLuint id = 0;
  std::string text;
  // "error high: GL_INVALID_ENUM in glEnable(...)" style, for logs.
  std::string to_string() const;
};

class Context {
 public:
  // Creates the context and makes it current on the calling thread. Errors:
  // - kNotFound: no EGL display could be initialized; the message lists every platform tried
  //   with its EGL error and names the Debian packages that provide one.
  // - kUnsupported: a display was found but it cannot give an OpenGL 4.5 core context, or lacks
  //   EGL_KHR_surfaceless_context (the message says which).
  // - kInvalidArgument: device_index out of range for the devices listed.
  // Never aborts or crashes when EGL or a driver is missing.
  static Result<std::unique_ptr<Context>> create(const ContextOptions& options = {});

  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;
  ~Context();

  const ContextInfo& info() const { return info_; }
  const ContextOptions& options() const { return options_; }

  // Makes this context current on the calling thread (kInternal with the EGL error on failure,
  // e.g. EGL_BAD_ACCESS when it is current on another thread).
  Status make_current();
  // Releases it from the calling thread (if current there).
  void release_current();
  bool is_current() const;

  // Debug output (ContextOptions::debug): returns the messages collected since the last call and
  // clears the list. Empty when debug is off. Thread-safe.
  std::vector<DebugMessage> take_debug_messages();
  // Number of messages waiting, and of those the GL_DEBUG_TYPE_ERROR ones.
  std::size_t debug_message_count() const;
  std::size_t debug_error_count() const;

  EGLDisplay egl_display() const { return display_; }
  EGLContext egl_context() const { return context_; }

 private:
  Context() = default;
  static void APIENTRY debug_callback(GLenum source, GLenum type, GLuint id, GLenum severity,
                                      GLsizei length, const GLchar* message, const void* user);

  ContextOptions options_;
  ContextInfo info_;
  EGLDisplay display_ = EGL_NO_DISPLAY;
  EGLContext context_ = EGL_NO_CONTEXT;
  mutable std::mutex debug_mutex_;
  std::vector<DebugMessage> debug_messages_;  // guarded by debug_mutex_
};

// Drains glGetError() on the current context. OK when there was no error; otherwise
// "what: GL_INVALID_OPERATION, GL_OUT_OF_MEMORY" (every queued error, oldest first) as kNoSpace
// when one of them is GL_OUT_OF_MEMORY and kInternal otherwise.
Status check_gl_error(std::string_view what);

// "GL_INVALID_ENUM" etc. for a glGetError() value; "0x...." for unknown ones.
std::string gl_error_name(GLenum error);
// "EGL_BAD_MATCH" etc. for an eglGetError() value.
std::string egl_error_name(EGLint error);

}  // namespace fvv::gl
