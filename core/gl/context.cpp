#include "core/gl/context.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cstring>
#include <map>

namespace fvv::gl {
namespace {

// EGL displays are process-wide singletons per (platform, native display): eglTerminate on one
// would pull the display from under every other Context using it. Count the users instead.
std::mutex g_display_mutex;
std::map<EGLDisplay, int>& display_users() {
  static std::map<EGLDisplay, int> users;
  return users;
}

void retain_display(EGLDisplay display) {
  std::lock_guard lock(g_display_mutex);
  ++display_users()[display];
}

void release_display(EGLDisplay display) {
  std::lock_guard lock(g_display_mutex);
  auto it = display_users().find(display);
  if (it == display_users().end()) return;
  if (--it->second == 0) {
    display_users().erase(it);
    eglTerminate(display);
  }
}

bool has_extension(const char* list, std::string_view name) {
  if (list == nullptr) return false;
  std::string_view rest(list);
  while (!rest.empty()) {
    const std::size_t space = rest.find(' ');
    if (rest.substr(0, space) == name) return true;
    if (space == std::string_view::npos) break;
    rest.remove_prefix(space + 1);
  }
  return false;
}

std::string egl_string(EGLDisplay display, EGLint name) {
  const char* s = eglQueryString(display, name);
  return s ? s : "";
}

std::string gl_string(GLenum name) {
  const GLubyte* s = glGetString(name);
  return s ? reinterpret_cast<const char*>(s) : "";
}

constexpr const char* kPackageHint =
    "install an EGL vendor library: Debian libegl1 libegl-mesa0 libgl1-mesa-dri (Mesa, software "
    "llvmpipe needs no GPU) and libopengl0, or a GPU driver's EGL (e.g. libnvidia-egl*); "
    "check with `eglinfo -B` (mesa-utils-bin)";

// Tries one display: returns it initialized, or EGL_NO_DISPLAY with `why` filled in.
EGLDisplay try_initialize(EGLenum platform, void* native, std::string* why) {
  EGLDisplay display = eglGetPlatformDisplay(platform, native, nullptr);
  if (display == EGL_NO_DISPLAY) {
    *why = fmt::format("eglGetPlatformDisplay returned EGL_NO_DISPLAY ({})",
                       egl_error_name(eglGetError()));
    return EGL_NO_DISPLAY;
  }
  EGLint major = 0, minor = 0;
  if (eglInitialize(display, &major, &minor) != EGL_TRUE) {
    *why = fmt::format("eglInitialize failed ({})", egl_error_name(eglGetError()));
    return EGL_NO_DISPLAY;
  }
  return display;
}

struct OpenedDisplay {
  EGLDisplay display = EGL_NO_DISPLAY;
  std::string platform;
};

Result<OpenedDisplay> open_display(const ContextOptions& options) {
  const char* client = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  std::vector<std::string> tried;
  if (client == nullptr) {
    return make_error(ErrorCode::kNotFound,
                      "no EGL display: libEGL has no client extensions ({}), so neither "
                      "EGL_PLATFORM_SURFACELESS_MESA nor EGL_EXT_platform_device can be used; {}",
                      egl_error_name(eglGetError()), kPackageHint);
  }
  const bool want_surfaceless =
      options.platform == Platform::kAuto || options.platform == Platform::kSurfaceless;
  const bool want_device =
      options.platform == Platform::kAuto || options.platform == Platform::kDevice;

  if (want_surfaceless) {
    if (!has_extension(client, "EGL_MESA_platform_surfaceless")) {
      tried.push_back("EGL_PLATFORM_SURFACELESS_MESA: not offered (no Mesa EGL vendor library)");
    } else {
      std::string why;
      EGLDisplay d = try_initialize(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, &why);
      if (d != EGL_NO_DISPLAY) return OpenedDisplay{d, "surfaceless"};
      tried.push_back("EGL_PLATFORM_SURFACELESS_MESA: " + why);
    }
  }
  if (want_device) {
    auto query_devices =
        reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(eglGetProcAddress("eglQueryDevicesEXT"));
    if (!has_extension(client, "EGL_EXT_platform_device") || query_devices == nullptr) {
      tried.push_back("EGL_EXT_platform_device: not offered");
    } else {
      EGLint count = 0;
      std::vector<EGLDeviceEXT> devices(16);
      if (query_devices(static_cast<EGLint>(devices.size()), devices.data(), &count) != EGL_TRUE) {
        tried.push_back(fmt::format("EGL_EXT_platform_device: eglQueryDevicesEXT failed ({})",
                                    egl_error_name(eglGetError())));
        count = 0;
      }
      devices.resize(static_cast<std::size_t>(std::max(count, 0)));
      if (options.device_index >= 0 && options.device_index >= count) {
        return make_error(ErrorCode::kInvalidArgument,
                          "EGL device index {} out of range: eglQueryDevicesEXT lists {} device(s)",
                          options.device_index, count);
      }
      if (count == 0) tried.push_back("EGL_EXT_platform_device: no devices listed");
      for (int i = 0; i < count; ++i) {
        if (options.device_index >= 0 && i != options.device_index) continue;
        std::string why;
        EGLDisplay d = try_initialize(EGL_PLATFORM_DEVICE_EXT, devices[i], &why);
        if (d != EGL_NO_DISPLAY) return OpenedDisplay{d, fmt::format("device {}", i)};
        tried.push_back(fmt::format("EGL_EXT_platform_device device {}: {}", i, why));
      }
    }
  }
  return make_error(ErrorCode::kNotFound, "no EGL display could be initialized (tried: {}); {}",
                    fmt::join(tried, "; "), kPackageHint);
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

}  // namespace

std::string_view to_string(Platform platform) {
  switch (platform) {
    case Platform::kAuto:
      return "auto";
    case Platform::kSurfaceless:
      return "surfaceless";
    case Platform::kDevice:
      return "device";
  }
  return "?";
}

std::string DebugMessage::to_string() const {
  const char* type_name = "other";
  switch (type) {
    case GL_DEBUG_TYPE_ERROR:
      type_name = "error";
      break;
    case GL_DEBUG_TYPE_DEPRECATED_BEHAVIOR:
      type_name = "deprecated";
      break;
    case GL_DEBUG_TYPE_UNDEFINED_BEHAVIOR:
      type_name = "undefined-behaviour";
      break;
    case GL_DEBUG_TYPE_PORTABILITY:
      type_name = "portability";
      break;
    case GL_DEBUG_TYPE_PERFORMANCE:
      type_name = "performance";
      break;
    case GL_DEBUG_TYPE_MARKER:
      type_name = "marker";
      break;
    default:
      break;
  }
  const char* severity_name = "notification";
  switch (severity) {
    case GL_DEBUG_SEVERITY_HIGH:
      severity_name = "high";
      break;
    case GL_DEBUG_SEVERITY_MEDIUM:
      severity_name = "medium";
      break;
    case GL_DEBUG_SEVERITY_LOW:
      severity_name = "low";
      break;
    default:
      break;
  }
  return fmt::format("{} {} (id {}): {}", type_name, severity_name, id, text);
}

Result<std::unique_ptr<Context>> Context::create(const ContextOptions& options) {
  FVV_ASSIGN_OR_RETURN(OpenedDisplay opened, open_display(options));
  // From here on the display is ours to release: the Context destructor does it.
  std::unique_ptr<Context> context(new Context());
  context->options_ = options;
  context->display_ = opened.display;
  retain_display(opened.display);
  ContextInfo& info = context->info_;
  info.platform = opened.platform;
  info.egl_vendor = egl_string(opened.display, EGL_VENDOR);
  info.egl_version = egl_string(opened.display, EGL_VERSION);

  const char* extensions = eglQueryString(opened.display, EGL_EXTENSIONS);
  if (!has_extension(extensions, "EGL_KHR_surfaceless_context")) {
    return make_error(ErrorCode::kUnsupported,
                      "EGL display '{}' ({}) lacks EGL_KHR_surfaceless_context, needed to render "
                      "into framebuffer objects with no surface",
                      info.platform, info.egl_vendor);
  }
  if (eglBindAPI(EGL_OPENGL_API) != EGL_TRUE) {
    return make_error(ErrorCode::kUnsupported,
                      "EGL display '{}' ({}) does not offer desktop OpenGL: eglBindAPI failed ({})",
                      info.platform, info.egl_vendor, egl_error_name(eglGetError()));
  }
  EGLConfig config = EGL_NO_CONFIG_KHR;
  if (!has_extension(extensions, "EGL_KHR_no_config_context")) {
    const EGLint config_attribs[] = {EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
    EGLint num = 0;
    if (eglChooseConfig(opened.display, config_attribs, &config, 1, &num) != EGL_TRUE || num < 1) {
      return make_error(ErrorCode::kUnsupported,
                        "EGL display '{}' ({}) has no config for desktop OpenGL ({})",
                        info.platform, info.egl_vendor, egl_error_name(eglGetError()));
    }
  }
  const EGLint context_attribs[] = {EGL_CONTEXT_MAJOR_VERSION,
                                    4,
                                    EGL_CONTEXT_MINOR_VERSION,
                                    5,
                                    EGL_CONTEXT_OPENGL_PROFILE_MASK,
                                    EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
                                    EGL_CONTEXT_OPENGL_DEBUG,
                                    options.debug ? EGL_TRUE : EGL_FALSE,
                                    EGL_NONE};
  context->context_ = eglCreateContext(opened.display, config, EGL_NO_CONTEXT, context_attribs);
  if (context->context_ == EGL_NO_CONTEXT) {
    return make_error(ErrorCode::kUnsupported,
                      "EGL display '{}' ({}) cannot create an OpenGL 4.5 core context: "
                      "eglCreateContext failed ({})",
                      info.platform, info.egl_vendor, egl_error_name(eglGetError()));
  }
  FVV_TRY(context->make_current());

  info.gl_vendor = gl_string(GL_VENDOR);
  info.gl_renderer = gl_string(GL_RENDERER);
  info.gl_version = gl_string(GL_VERSION);
  info.glsl_version = gl_string(GL_SHADING_LANGUAGE_VERSION);
  const std::string renderer = lower(info.gl_renderer);
  info.software = renderer.find("llvmpipe") != std::string::npos ||
                  renderer.find("softpipe") != std::string::npos ||
                  renderer.find("swrast") != std::string::npos;
  GLint major = 0, minor = 0, profile = 0;
  glGetIntegerv(GL_MAJOR_VERSION, &major);
  glGetIntegerv(GL_MINOR_VERSION, &minor);
  glGetIntegerv(GL_CONTEXT_PROFILE_MASK, &profile);
  if (major * 10 + minor < 45 || (profile & GL_CONTEXT_CORE_PROFILE_BIT) == 0) {
    return make_error(ErrorCode::kUnsupported,
                      "'{}' gave OpenGL '{}' (version {}.{}, profile mask {:#x}); fvv needs 4.5 "
                      "core",
                      info.gl_renderer, info.gl_version, major, minor, profile);
  }
  if (options.debug) {
    glEnable(GL_DEBUG_OUTPUT);
    // Synchronous: the callback runs inside the offending call, on this thread, so a debugger
    // breakpoint in debug_callback shows the culprit on the stack.
    glEnable(GL_DEBUG_OUTPUT_SYNCHRONOUS);
    glDebugMessageCallback(&Context::debug_callback, context.get());
    glDebugMessageControl(GL_DONT_CARE, GL_DONT_CARE, GL_DONT_CARE, 0, nullptr, GL_TRUE);
  }
  FVV_TRY(check_gl_error("Context::create"));
  return context;
}

Context::~Context() {
  if (context_ != EGL_NO_CONTEXT) {
    if (is_current()) {
      if (options_.debug) glDebugMessageCallback(nullptr, nullptr);
      eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    }
    eglDestroyContext(display_, context_);
  }
  if (display_ != EGL_NO_DISPLAY) release_display(display_);
}

Status Context::make_current() {
  if (eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, context_) != EGL_TRUE) {
    return make_error(ErrorCode::kInternal, "eglMakeCurrent failed ({})",
                      egl_error_name(eglGetError()));
  }
  return {};
}

void Context::release_current() {
  if (is_current()) eglMakeCurrent(display_, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
}

bool Context::is_current() const {
  return context_ != EGL_NO_CONTEXT && eglGetCurrentContext() == context_;
}

std::vector<DebugMessage> Context::take_debug_messages() {
  std::lock_guard lock(debug_mutex_);
  std::vector<DebugMessage> out;
  out.swap(debug_messages_);
  return out;
}

std::size_t Context::debug_message_count() const {
  std::lock_guard lock(debug_mutex_);
  return debug_messages_.size();
}

std::size_t Context::debug_error_count() const {
  std::lock_guard lock(debug_mutex_);
  return static_cast<std::size_t>(
      std::count_if(debug_messages_.begin(), debug_messages_.end(),
                    [](const DebugMessage& m) { return m.type == GL_DEBUG_TYPE_ERROR; }));
}

void APIENTRY Context::debug_callback(GLenum source, GLenum type, GLuint id, GLenum severity,
                                      GLsizei length, const GLchar* message, const void* user) {
  auto* self = static_cast<Context*>(const_cast<void*>(user));
  DebugMessage m{
      source, type, severity, id,
      length >= 0 ? std::string(message, static_cast<std::size_t>(length)) : std::string(message)};
  std::lock_guard lock(self->debug_mutex_);
  // Bounded, so a loop that errors every call cannot eat the memory.
  if (self->debug_messages_.size() < 10000) self->debug_messages_.push_back(std::move(m));
}

std::string gl_error_name(GLenum error) {
  switch (error) {
    case GL_NO_ERROR:
      return "GL_NO_ERROR";
    case GL_INVALID_ENUM:
      return "GL_INVALID_ENUM";
    case GL_INVALID_VALUE:
      return "GL_INVALID_VALUE";
    case GL_INVALID_OPERATION:
      return "GL_INVALID_OPERATION";
    case GL_INVALID_FRAMEBUFFER_OPERATION:
      return "GL_INVALID_FRAMEBUFFER_OPERATION";
    case GL_OUT_OF_MEMORY:
      return "GL_OUT_OF_MEMORY";
    case GL_STACK_UNDERFLOW:
      return "GL_STACK_UNDERFLOW";
    case GL_STACK_OVERFLOW:
      return "GL_STACK_OVERFLOW";
    case GL_CONTEXT_LOST:
      return "GL_CONTEXT_LOST";
    default:
      return fmt::format("{:#06x}", error);
  }
}

std::string egl_error_name(EGLint error) {
  switch (error) {
    case EGL_SUCCESS:
      return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED:
      return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS:
      return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC:
      return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE:
      return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG:
      return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT:
      return "EGL_BAD_CONTEXT";
    case EGL_BAD_CURRENT_SURFACE:
      return "EGL_BAD_CURRENT_SURFACE";
    case EGL_BAD_DISPLAY:
      return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH:
      return "EGL_BAD_MATCH";
    case EGL_BAD_NATIVE_PIXMAP:
      return "EGL_BAD_NATIVE_PIXMAP";
    case EGL_BAD_NATIVE_WINDOW:
      return "EGL_BAD_NATIVE_WINDOW";
    case EGL_BAD_PARAMETER:
      return "EGL_BAD_PARAMETER";
    case EGL_BAD_SURFACE:
      return "EGL_BAD_SURFACE";
    case EGL_CONTEXT_LOST:
      return "EGL_CONTEXT_LOST";
    case EGL_BAD_DEVICE_EXT:
      return "EGL_BAD_DEVICE_EXT";
    default:
      return fmt::format("{:#06x}", error);
  }
}

Status check_gl_error(std::string_view what) {
  std::vector<std::string> names;
  bool out_of_memory = false;
  // Bounded: a lost context may report the same error forever.
  for (int i = 0; i < 32; ++i) {
    const GLenum e = glGetError();
    if (e == GL_NO_ERROR) break;
    out_of_memory |= e == GL_OUT_OF_MEMORY;
    names.push_back(gl_error_name(e));
  }
  if (names.empty()) return {};
  return make_error(out_of_memory ? ErrorCode::kNoSpace : ErrorCode::kInternal, "{}: {}", what,
                    fmt::join(names, ", "));
}

}  // namespace fvv::gl
