// The interactive viewer (viewer_app.h).
#include "viewer/viewer_app.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <sstream>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/frame_log.h"
#include "core/image.h"
#include "viewer/fv_renderer.h"

#ifdef FVV_HAVE_GLFW
#include <GLFW/glfw3.h>
#endif

namespace fvv::viewer {

#ifndef FVV_HAVE_GLFW
bool viewer_available() { return false; }
Status run_viewer(const ViewerOptions&) {
  return make_error(ErrorCode::kUnsupported,
                    "this fvv was built without GLFW (install libglfw3-dev and rebuild); "
                    "`fvv render` makes fly-throughs without a window");
}
#else
bool viewer_available() { return true; }

namespace {

namespace fs = std::filesystem;

struct ScriptLine {
  int line = 0;
  std::vector<std::string> words;
};

Result<std::vector<ScriptLine>> read_script(const fs::path& path) {
  std::ifstream in(path);
  if (!in) return make_error(ErrorCode::kNotFound, "{}: cannot open the script", path.string());
  std::vector<ScriptLine> out;
  std::string text;
  for (int n = 1; std::getline(in, text); ++n) {
    if (auto h = text.find('#'); h != std::string::npos) text.resize(h);
    std::istringstream ss(text);
    ScriptLine l{n, {}};
    for (std::string w; ss >> w;) l.words.push_back(w);
    if (l.words.empty()) continue;
    const std::string& c = l.words[0];
    const std::size_t n_args = l.words.size() - 1;
    const bool ok = (c == "key" && n_args == 1) || (c == "drag" && (n_args == 2 || n_args == 3)) ||
                    (c == "scroll" && n_args == 1) || (c == "wait" && n_args == 1) ||
                    (c == "screenshot" && n_args == 1) || (c == "quit" && n_args == 0);
    if (!ok) {
      return make_error(ErrorCode::kParse, "{}:{}: expected key NAME | drag DX DY [right] | scroll N | "
                        "wait N | screenshot FILE | quit, got '{}'", path.string(), n, text);
    }
    out.push_back(std::move(l));
  }
  return out;
}

// What the person controls.
struct ViewState {
  Eigen::Vector3d target{0, 0, 0.95};
  double azimuth = -M_PI / 2;  // radians, around +Z
  double elevation = 0.18;     // radians above the horizon
  double distance = 3.4;       // metres
  double fov = 40;
  int camera = -1;             // -1: free camera, else a rig camera
  bool playing = true;
  bool freeze_rotate = false;
  double speed = 1.0;
  double frame = 0;
  int weight_overlay = -1;
  bool skeleton = false;
  bool floor = true;
  bool silhouettes = false;    // in a camera's view: the model against that camera's silhouette
  bool quit = false;
  bool screenshot = false;

  Eigen::Vector3d eye() const {
    return target + distance * Eigen::Vector3d(std::cos(elevation) * std::cos(azimuth),
                                               std::cos(elevation) * std::sin(azimuth),
                                               std::sin(elevation));
  }
  void orbit(double dx, double dy) {
    azimuth -= dx * 0.008;
    elevation = std::clamp(elevation + dy * 0.006, -0.3, 1.4);
    camera = -1;
  }
  void pan(double dx, double dy) {
    const Eigen::Vector3d right(-std::sin(azimuth), std::cos(azimuth), 0);
    target += distance * 0.0015 * (-dx * right + dy * Eigen::Vector3d::UnitZ());
    camera = -1;
  }
  void zoom(double steps) { distance = std::clamp(distance * std::pow(0.9, steps), 0.6, 20.0); }
};

struct App {
  FreeViewpointRenderer* renderer = nullptr;
  std::filesystem::path session;  // the package's session folder (its silhouettes/)
  std::vector<std::unique_ptr<FrameLogReader>> silhouette_logs;  // per rig camera, opened on use
  std::string overlay_note;       // what the silhouette overlay shows, for the readout
  // Reused from draw to draw (render_into): a fresh window-sized image per drawn frame cost an
  // allocation, a clear and its page faults.
  Image frame, actor_only;
  cv::Mat shown;                  // the frame at window size, with the readout
  ViewState s;
  int frames = 0;
  double fps = 15;
  bool dragging_left = false, dragging_right = false;
  double last_x = 0, last_y = 0;

  void key(const std::string& k) {
    if (k == "space") s.playing = !s.playing;
    else if (k == "right") { s.playing = false; s.frame = std::min<double>(frames - 1, std::floor(s.frame) + 1); }
    else if (k == "left") { s.playing = false; s.frame = std::max(0.0, std::floor(s.frame) - 1); }
    else if (k == "up") s.speed = std::min(16.0, s.speed * 2);
    else if (k == "down") s.speed = std::max(1.0 / 16, s.speed / 2);
    else if (k == "home") s.frame = 0;
    else if (k == "f") { s.freeze_rotate = !s.freeze_rotate; if (s.freeze_rotate) s.playing = false; }
    else if (k == "w") {
      const int n = static_cast<int>(renderer->package().cameras.size());
      s.weight_overlay = s.weight_overlay + 1 >= n ? -1 : s.weight_overlay + 1;
    }
    else if (k == "k") s.skeleton = !s.skeleton;
    else if (k == "o") s.silhouettes = !s.silhouettes;
    else if (k == "g") s.floor = !s.floor;
    else if (k == "s") s.screenshot = true;
    else if (k == "q" || k == "escape") s.quit = true;
    else if (k.size() == 1 && k[0] >= '0' && k[0] <= '9') {
      const int i = k[0] - '1';
      s.camera = (k[0] == '0' || i >= static_cast<int>(renderer->cameras().cameras.size())) ? -1 : i;
    }
  }
  // Time moves on by `dt` seconds of playback.
  void advance(double dt) {
    if (s.playing && frames > 1) {
      s.frame += dt * fps * s.speed;
      if (s.frame > frames - 1) s.frame = 0;  // loop
    }
    if (s.freeze_rotate) s.azimuth += dt * 2 * M_PI / 6;  // one turn in 6 s
  }
};

App* app_of(GLFWwindow* w) { return static_cast<App*>(glfwGetWindowUserPointer(w)); }

std::string key_name(int key) {
  switch (key) {
    case GLFW_KEY_SPACE: return "space";
    case GLFW_KEY_LEFT: return "left";
    case GLFW_KEY_RIGHT: return "right";
    case GLFW_KEY_UP: return "up";
    case GLFW_KEY_DOWN: return "down";
    case GLFW_KEY_HOME: return "home";
    case GLFW_KEY_ESCAPE: return "escape";
    default: break;
  }
  if (key >= GLFW_KEY_0 && key <= GLFW_KEY_9) return std::string(1, static_cast<char>('0' + key - GLFW_KEY_0));
  if (key >= GLFW_KEY_A && key <= GLFW_KEY_Z) return std::string(1, static_cast<char>('a' + key - GLFW_KEY_A));
  return "";
}

// The silhouette overlay of a camera view: pixels the model covers and the camera's silhouette
// does not are tinted red, silhouette pixels the model misses blue — the XOR the tracker
// minimizes, counted in the readout.
Status overlay_silhouette(App& a, const Camera& camera, int camera_index, const RenderSettings& rs,
                          Image* image) {
  namespace fs = std::filesystem;
  a.overlay_note.clear();
  if (a.silhouette_logs.size() != a.renderer->cameras().cameras.size()) {
    a.silhouette_logs.resize(a.renderer->cameras().cameras.size());
  }
  auto& log = a.silhouette_logs[static_cast<std::size_t>(camera_index)];
  if (!log) {
    const fs::path path = a.session / "silhouettes" / (camera.id() + ".frames");
    auto r = FrameLogReader::open(path);
    if (!r.ok()) {
      a.overlay_note = "no silhouettes (" + path.string() + ")";
      return {};
    }
    log = std::move(*r);
  }
  const auto& frame = a.renderer->package().frames[static_cast<std::size_t>(a.renderer->frame())];
  const auto i = log->find_by_trigger(frame.trigger);
  if (!i) {
    a.overlay_note = "no silhouette for this frame";
    return {};
  }
  FVV_ASSIGN_OR_RETURN(BitMask mask, log->read_mask(*i));
  if (mask.width() != image->width || mask.height() != image->height) {
    a.overlay_note = "silhouettes of another size";
    return {};
  }
  // The model's coverage: the same view with nothing but the actor, on a colour no texture has.
  RenderSettings only = rs;
  only.floor = false;
  only.skeleton = false;
  only.weight_overlay_camera = -1;
  only.background = {1.0f, 0.0f, 1.0f};
  FVV_TRY(a.renderer->render_into(camera, only, &a.actor_only));
  const Image& actor = a.actor_only;
  std::size_t extra = 0, missed = 0;
  for (int y = 0; y < image->height; ++y) {
    const std::uint8_t* m = actor.data.data() + static_cast<std::size_t>(y) * actor.stride;
    std::uint8_t* p = image->data.data() + static_cast<std::size_t>(y) * image->stride;
    for (int x = 0; x < image->width; ++x, m += 3, p += 3) {
      const bool model = !(m[0] == 255 && m[1] == 0 && m[2] == 255);
      const bool sil = mask.get(x, y);
      if (model == sil) continue;
      const std::uint8_t tint[3] = {static_cast<std::uint8_t>(model ? 255 : 40), 40,
                                    static_cast<std::uint8_t>(model ? 40 : 255)};
      for (int c = 0; c < 3; ++c) p[c] = static_cast<std::uint8_t>((p[c] + 2 * tint[c]) / 3);
      ++(model ? extra : missed);
    }
  }
  a.overlay_note = fmt::format("XOR {} px (model only {}, silhouette only {})", extra + missed,
                               extra, missed);
  return {};
}

// Draws the current view into a.frame.
Status draw(App& a, int w, int h) {
  FVV_TRY(a.renderer->set_frame(std::clamp(static_cast<int>(std::lround(a.s.frame)), 0, a.frames - 1)));
  RenderSettings rs;
  rs.floor = a.s.floor;
  rs.skeleton = a.s.skeleton;
  rs.weight_overlay_camera = a.s.weight_overlay;
  rs.samples = 1;
  a.overlay_note.clear();
  if (a.s.camera >= 0) {
    const Camera& c = a.renderer->cameras().cameras[static_cast<std::size_t>(a.s.camera)];
    FVV_TRY(a.renderer->render_into(c, rs, &a.frame));
    if (a.s.silhouettes) FVV_TRY(overlay_silhouette(a, c, a.s.camera, rs, &a.frame));
    return {};
  }
  if (a.s.silhouettes) a.overlay_note = "silhouettes: look through a camera (1-8)";
  FVV_ASSIGN_OR_RETURN(Camera view, look_at("view", w, h, a.s.fov, a.s.eye(), a.s.target));
  return a.renderer->render_into(view, rs, &a.frame);
}

}  // namespace

Status run_viewer(const ViewerOptions& o) {
  std::vector<ScriptLine> script;
  if (!o.script.empty()) {
    FVV_ASSIGN_OR_RETURN(script, read_script(o.script));
  }
  const char* display = std::getenv("DISPLAY");
  const char* wayland = std::getenv("WAYLAND_DISPLAY");
  if ((!display || !*display) && (!wayland || !*wayland)) {
    return make_error(ErrorCode::kUnsupported, "fvv view needs a display (DISPLAY and WAYLAND_DISPLAY "
                      "are unset); for headless output use `fvv render SESSION --out OUT.mp4`");
  }
  FVV_ASSIGN_OR_RETURN(auto renderer, FreeViewpointRenderer::open(o.package));
  FVV_TRY(add_composite(*renderer, o.add, o.scene, o.scene_z_up, o.scene_scale));
  renderer->release_context();  // GLFW makes its window's context current while creating it
  if (!glfwInit()) {
    return make_error(ErrorCode::kUnsupported, "cannot open the display {} (GLFW failed to start)",
                      display ? display : wayland);
  }
  struct Terminate { ~Terminate() { glfwTerminate(); } } terminate;
  GLFWwindow* window = glfwCreateWindow(o.width, o.height, ("fvv view - " + renderer->package().session).c_str(),
                                        nullptr, nullptr);
  if (!window) return make_error(ErrorCode::kUnsupported, "cannot create a window on this display");
  App a;
  a.renderer = renderer.get();
  a.session = o.package.parent_path();
  a.frames = renderer->frame_count();
  a.fps = renderer->package().fps;
  a.s.speed = o.speed;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const auto& f : renderer->package().frames) centre += Eigen::Vector3d(f.params[0], f.params[1], 0);
  centre /= a.frames;
  a.s.target = {centre.x(), centre.y(), 0.95};
  glfwSetWindowUserPointer(window, &a);
  glfwSetKeyCallback(window, [](GLFWwindow* w, int key, int, int action, int) {
    if (action == GLFW_PRESS || action == GLFW_REPEAT) app_of(w)->key(key_name(key));
  });
  glfwSetMouseButtonCallback(window, [](GLFWwindow* w, int button, int action, int mods) {
    App* p = app_of(w);
    const bool down = action == GLFW_PRESS;
    if (button == GLFW_MOUSE_BUTTON_LEFT && !(mods & GLFW_MOD_SHIFT)) p->dragging_left = down;
    else p->dragging_right = down;
    glfwGetCursorPos(w, &p->last_x, &p->last_y);
  });
  glfwSetCursorPosCallback(window, [](GLFWwindow* w, double x, double y) {
    App* p = app_of(w);
    if (p->dragging_left) p->s.orbit(x - p->last_x, y - p->last_y);
    if (p->dragging_right) p->s.pan(x - p->last_x, y - p->last_y);
    p->last_x = x;
    p->last_y = y;
  });
  glfwSetScrollCallback(window, [](GLFWwindow* w, double, double dy) { app_of(w)->s.zoom(dy); });
  if (script.empty()) {
    std::fprintf(stderr,
                 "fvv view: %s, %d frames at %.0f fps\n  left drag orbit, right drag pan, wheel zoom; "
                 "space play/pause, left/right step, up/down speed, 1-8 camera views, 0 free view, "
                 "f freeze-and-rotate, w weights, k skeleton, o silhouettes (camera views), g floor, "
                 "s screenshot, q quit\n",
                 renderer->package().session.c_str(), a.frames, a.fps);
  }

  std::size_t next = 0;
  int wait_frames = 0;
  auto last = std::chrono::steady_clock::now();
  double fps_smooth = 0;
  int shots = 0;
  std::string last_note;
  while (!a.s.quit && !glfwWindowShouldClose(window)) {
    std::string screenshot_path;
    if (!script.empty()) {
      // One script command per drawn frame; `wait N` draws N frames; playback advances by one
      // capture frame interval per drawn frame, so a script gives the same pictures every time.
      if (wait_frames > 0) {
        --wait_frames;
      } else if (next < script.size()) {
        const ScriptLine& l = script[next++];
        const std::string& c = l.words[0];
        // A finite number of a size a mouse gives (stod takes "nan" and "1e300", which reached
        // the view as a pose with a non-finite entry).
        const auto number = [](const std::string& w) {
          const double x = std::stod(w);
          if (!std::isfinite(x) || std::abs(x) > 1e6) throw std::out_of_range(w);
          return x;
        };
        try {
          if (c == "key") a.key(l.words[1]);
          else if (c == "drag") {
            const double dx = number(l.words[1]), dy = number(l.words[2]);
            if (l.words.size() == 4 && l.words[3] == "right") a.s.pan(dx, dy);
            else a.s.orbit(dx, dy);
          } else if (c == "scroll") a.s.zoom(number(l.words[1]));
          else if (c == "wait") wait_frames = std::max(0, std::stoi(l.words[1]) - 1);
          else if (c == "screenshot") screenshot_path = l.words[1];
          else if (c == "quit") a.s.quit = true;
        } catch (const std::exception&) {
          return make_error(ErrorCode::kParse, "{}:{}: not a number (a finite one up to 10^6)",
                            o.script.string(), l.line);
        }
      } else {
        a.s.quit = true;
      }
      a.advance(1.0 / a.fps);
    } else {
      glfwPollEvents();
      const auto now = std::chrono::steady_clock::now();
      a.advance(std::chrono::duration<double>(now - last).count());
    }
    const auto now = std::chrono::steady_clock::now();
    const double dt = std::chrono::duration<double>(now - last).count();
    last = now;
    if (dt > 0) fps_smooth = fps_smooth == 0 ? 1 / dt : 0.9 * fps_smooth + 0.1 / dt;

    int w = 0, h = 0;
    glfwGetFramebufferSize(window, &w, &h);
    if (w < 16 || h < 16) {
      glfwWaitEvents();
      continue;
    }
    FVV_TRY(draw(a, w - w % 2, h - h % 2));
    const Image& image = a.frame;
    if (a.s.screenshot || !screenshot_path.empty()) {
      if (screenshot_path.empty()) screenshot_path = fmt::format("fvv-view-{:03d}.png", shots++);
      cv::Mat bgr;
      cv::cvtColor(as_mat(image), bgr, cv::COLOR_RGB2BGR);
      FVV_TRY(write_picture(screenshot_path, bgr));
      if (script.empty()) std::fprintf(stderr, "  screenshot %s\n", screenshot_path.c_str());
      a.s.screenshot = false;
    }
    // The readout: frame, time, speed, the view, and the drawing rate.
    cv::Mat& shown = a.shown;
    if (image.width == w && image.height == h) as_mat(image).copyTo(shown);
    else cv::resize(as_mat(image), shown, {w, h}, 0, 0, cv::INTER_LINEAR);
    const int k = renderer->frame();
    const std::string text = fmt::format(
        "frame {}/{}  t {:.2f} s  {}x{}  {}  {}  {:.0f} fps", k + 1, a.frames,
        renderer->package().frames[static_cast<std::size_t>(k)].time_s, a.s.speed,
        a.s.playing ? "" : "", a.s.playing ? "playing" : "paused",
        a.s.camera >= 0 ? "view of " + renderer->cameras().cameras[static_cast<std::size_t>(a.s.camera)].id()
                        : std::string("free camera"),
        fps_smooth);
    cv::putText(shown, text, {10, 24}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {0, 0, 0}, 3, cv::LINE_AA);
    cv::putText(shown, text, {10, 24}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {255, 255, 255}, 1, cv::LINE_AA);
    if (!a.overlay_note.empty()) {
      cv::putText(shown, a.overlay_note, {10, 48}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {0, 0, 0}, 3, cv::LINE_AA);
      cv::putText(shown, a.overlay_note, {10, 48}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {255, 255, 255}, 1,
                  cv::LINE_AA);
    }
    if (!script.empty() && !a.overlay_note.empty() && a.overlay_note != last_note) {
      std::fprintf(stderr, "  %s\n", a.overlay_note.c_str());  // for scripts and their tests
      last_note = a.overlay_note;
    }
    renderer->release_context();
    glfwMakeContextCurrent(window);
    glViewport(0, 0, w, h);
    glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
    glRasterPos2f(-1.0f, 1.0f);
    glPixelZoom(1.0f, -1.0f);
    glDrawPixels(w, h, GL_RGB, GL_UNSIGNED_BYTE, shown.data);
    glfwSwapBuffers(window);
    glfwMakeContextCurrent(nullptr);
  }
  glfwDestroyWindow(window);
  return {};
}
#endif

}  // namespace fvv::viewer
