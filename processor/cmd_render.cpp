// fvv render SESSION --path orbit|freeze|FILE --out OUT.mp4|DIR: a fly-through of the
// free-viewpoint package (viewer/fv_renderer.h) rendered headless, written as an H.264 MP4
// through ffmpeg or as numbered PNGs.
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/image.h"
#include "core/session.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/subprocess.h"
#include "viewer/camera_path.h"
#include "viewer/fv_renderer.h"

namespace fvv::cli {
namespace {

namespace fs = std::filesystem;

struct RenderArgs {
  std::string session;
  std::string path = "orbit";
  std::string out;
  std::string size = "1280x720";
  double fps = 0;  // 0: the capture rate
  int samples = 4;
  bool no_floor = false;
  bool skeleton = false;
  bool json = false;
  std::vector<std::string> add;  // more sessions: SESSION[@X,Y[,HEADING]]
  std::string scene;             // an OBJ scene
  bool scene_z_up = false;
  double scene_scale = 1.0;
};

// An ffmpeg process reading raw RGB frames on stdin and writing an H.264 MP4.
class VideoPipe {
 public:
  static Result<std::unique_ptr<VideoPipe>> open(const fs::path& out, int w, int h, double fps) {
    FVV_ASSIGN_OR_RETURN(auto child,
                         start_ffmpeg("rgb24", w, h, fps,
                                      {"-c:v", "libx264", "-preset", "veryfast", "-crf", "18", "-pix_fmt",
                                       "yuv420p", "-movflags", "+faststart", out.string()},
                                      "fvv render --out OUT.mp4"));
    auto v = std::make_unique<VideoPipe>();
    v->child_ = std::move(child);
    v->out_ = out;
    return v;
  }
  Status write(const Image& image) {
    const std::size_t row = static_cast<std::size_t>(image.width) * 3;
    for (int y = 0; y < image.height; ++y) {
      if (auto st = child_->write(image.row(y), row); !st.ok()) {
        return make_error(ErrorCode::kIo, "{} (exit status {}) writing {}", st.error().message,
                          child_->finish(), out_.string());
      }
    }
    return {};
  }
  Status close() {
    const int rc = child_->finish();
    if (rc != 0) {
      return make_error(ErrorCode::kIo, "ffmpeg failed (exit status {}) writing {}", rc, out_.string());
    }
    return {};
  }

 private:
  std::unique_ptr<PipedChild> child_;
  fs::path out_;
};

int run_render(const RenderArgs& a) {
  auto size = parse_render_size(a.size);
  if (!size.ok()) return report_error(size.error());
  const std::string ext = lowercase_extension(fs::path(a.out));
  // An --out that names another video kind would otherwise become a folder of PNG frames.
  for (const char* video : {".mkv", ".avi", ".mov", ".webm", ".m4v", ".gif", ".png", ".jpg", ".jpeg", ".ppm"}) {
    if (ext == video) {
      return report_error(make_error(ErrorCode::kInvalidArgument,
                                     "--out {}: fvv render writes .mp4 videos (H.264) or a folder "
                                     "of PNG frames; {} is neither",
                                     a.out, ext));
    }
  }
  fs::path package = a.session;
  if (std::error_code dir_ec; !fs::is_directory(package, dir_ec)) {
    return report_error(make_error(ErrorCode::kNotFound, "fvv render: {}: no such session or package folder",
                                   a.session));
  }
  if (!fs::exists(package / "package.json")) package = package / "texture";
  auto r = viewer::FreeViewpointRenderer::open(package);
  if (!r.ok()) return report_error(r.error().with_context("fvv render"));
  auto& renderer = **r;
  if (auto st = viewer::add_composite(renderer, a.add, a.scene, a.scene_z_up, a.scene_scale); !st.ok()) {
    return report_error(st.error().with_context("fvv render"));
  }
  const double fps = a.fps > 0 ? a.fps : renderer.package().fps;
  const int frames = renderer.frame_count();
  // The orbit centre: the actor's mean root position over the take.
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  for (int i = 0; i < frames; ++i) {
    const auto& p = renderer.package().frames[static_cast<std::size_t>(i)].params;
    center += Eigen::Vector3d(p[0], p[1], 0);
  }
  center /= frames;
  double radius = 3.2;
  if (renderer.actor_count() > 1) {
    // A composite: turn around all the actors, far enough out to see them all.
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (int i = 0; i < renderer.actor_count(); ++i) sum += renderer.actor_root(i);
    const Eigen::Vector3d mid = sum / renderer.actor_count();
    double spread = 0;
    for (int i = 0; i < renderer.actor_count(); ++i) {
      spread = std::max(spread, (renderer.actor_root(i) - mid).head<2>().norm());
    }
    center = {mid.x(), mid.y(), 0};
    radius += 1.5 * spread;
  }
  std::vector<viewer::Keyframe> keys;
  if (a.path == "orbit") {
    keys = viewer::orbit_path(frames, renderer.package().fps, center, radius);
  } else if (a.path == "freeze") {
    keys = viewer::freeze_rotate_path(frames, renderer.package().fps, center, 4, radius);
  } else {
    auto k = viewer::read_path_file(a.path);
    if (!k.ok()) return report_error(k.error().with_context("--path (orbit, freeze or a camera path file)"));
    keys = *k;
  }
  if (const double last = std::max_element(keys.begin(), keys.end(), [](const auto& x, const auto& y) {
        return x.frame < y.frame;
      })->frame; std::lround(last) > frames - 1) {
    std::fprintf(stderr, "fvv render: warning: --path %s shows take frames up to %ld but the take "
                 "has %d (0..%d): the later ones show its last frame\n", a.path.c_str(),
                 std::lround(last), frames, frames - 1);
  }
  const auto samples = viewer::sample_path(keys, fps, frames);
  // Every view is checked before anything is written (the path file's own check covers the
  // built-in paths too), and the first frame is rendered before the output is opened: a render
  // that fails must not have replaced a good video or folder of frames.
  std::vector<Camera> views;
  views.reserve(samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const auto& s = samples[i];
    auto view = viewer::look_at("view", size->first, size->second, s.fov_deg, s.eye, s.target);
    if (!view.ok()) {
      return report_error(view.error().with_context(
          fmt::format("--path {}: output frame {} ({:.3f} s)", a.path, i, static_cast<double>(i) / fps)));
    }
    views.push_back(std::move(*view));
  }
  if (samples.empty()) {
    return report_error(make_error(ErrorCode::kInvalidArgument, "--path {}: no output frame", a.path));
  }
  const bool mp4 = ext == ".mp4";
  std::error_code ec;
  // The output as it is meant: "frames/" and "." are folders; a link to a video or a folder is
  // that video or folder (renaming over the link would replace the link).
  fs::path out = fs::absolute(a.out).lexically_normal();
  if (out.filename().empty()) out = out.parent_path();
  if (fs::exists(out, ec)) out = fs::canonical(out, ec);
  if (out.filename().empty() || out == out.root_path()) {
    return report_error(make_error(ErrorCode::kInvalidArgument, "--out {}: name a video or a folder", a.out));
  }
  // The output is written beside its name under a hidden one and put in its place when it is
  // complete (a video once ffmpeg has finished, a folder of frames once the last is written): a
  // render that fails leaves the earlier output as it was (not a mix of old and new frames). A
  // folder that cannot be renamed whole — a mount point, one whose parent is not writable, the
  // working directory — gets its frames staged inside it and moved in one by one at the end.
  bool inside = false;
  if (!mp4 && fs::is_directory(out, ec)) {
    struct stat st_out {}, st_parent {};
    const bool same_fs = ::stat(out.c_str(), &st_out) == 0 && ::stat(out.parent_path().c_str(), &st_parent) == 0 &&
                         st_out.st_dev == st_parent.st_dev;
    const bool parent_writable = ::access(out.parent_path().c_str(), W_OK | X_OK) == 0;
    std::error_code cwd_ec;
    const bool cwd = fs::equivalent(out, fs::current_path(cwd_ec), cwd_ec);
    inside = !same_fs || !parent_writable || cwd;
  }
  const fs::path staged = inside ? out / ".partial"
                                 : out.parent_path() / ("." + out.filename().string() + (mp4 ? ".partial.mp4" : ".partial"));
  const auto is_frame = [](const fs::path& p) { return is_numbered_picture(p.filename().string(), {".png"}); };
  if (mp4) {
    if (fs::is_directory(out, ec)) {
      return report_error(make_error(ErrorCode::kInvalidArgument, "--out {} is a folder, not a video", a.out));
    }
  } else if (fs::exists(out, ec)) {
    if (!fs::is_directory(out, ec)) {
      return report_error(make_error(ErrorCode::kInvalidArgument,
                                     "--out {} is a file: name a folder for the PNG frames, or OUT.mp4",
                                     a.out));
    }
    // The folder is replaced whole: so only a folder of frames fvv render wrote (a user's other
    // files are not touched).
    for (const auto& e : fs::directory_iterator(out, ec)) {
      if (!is_frame(e.path()) && e.path() != staged) {
        return report_error(make_error(ErrorCode::kInvalidArgument,
                                       "--out {} holds {}, which is not a rendered frame: name a new "
                                       "folder, or one of fvv render's frames only",
                                       a.out, e.path().filename().string()));
      }
    }
  }
  fs::remove_all(staged, ec);  // a failed run's
  StagedPath staging(staged);
  viewer::RenderSettings settings;
  settings.floor = !a.no_floor;
  settings.samples = a.samples;
  settings.skeleton = a.skeleton;
  std::fprintf(stderr, "fvv render: %s, %zu frames at %dx%d, %.0f fps, path %s\n", package.c_str(),
               samples.size(), size->first, size->second, fps, a.path.c_str());
  ProgressBar bar("render", "frames");
  const auto t0 = std::chrono::steady_clock::now();
  double render_s = 0, render_cpu_s = 0;
  // CPU time of the whole process (llvmpipe's threads included) spent in the render calls: on a
  // software renderer it says what a frame costs even when other jobs share the machine.
  auto cpu_now = [] {
    timespec t{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
  };
  Image image;  // reused: the loop allocates nothing per frame
  cv::Mat bgr;
  std::unique_ptr<VideoPipe> video;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const auto& s = samples[i];
    const auto r0 = std::chrono::steady_clock::now();
    const double c0 = cpu_now();
    if (auto st = renderer.set_frame(s.frame); !st.ok()) return report_error(st.error());
    const Status rendered = renderer.render_into(views[i], settings, &image);
    render_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - r0).count();
    render_cpu_s += cpu_now() - c0;
    if (!rendered.ok()) return report_error(rendered.error());
    if (i == 0) {  // the first frame rendered: open the output
      if (mp4) {
        auto v = VideoPipe::open(staged, size->first, size->second, fps);
        if (!v.ok()) return report_error(v.error());
        video = std::move(*v);
      } else {
        fs::create_directories(staged, ec);
        if (ec) return report_error(make_error(ErrorCode::kIo, "{}: cannot create: {}", staged.string(), ec.message()));
      }
    }
    if (video) {
      if (auto st = video->write(image); !st.ok()) return report_error(st.error());
    } else {
      cv::cvtColor(as_mat(image), bgr, cv::COLOR_RGB2BGR);
      const fs::path p = staged / fmt::format("{:06d}.png", i);
      if (auto st = write_picture(p, bgr); !st.ok()) return report_error(st.error());
    }
    bar.update(i + 1, samples.size());
  }
  if (video) {
    if (auto st = video->close(); !st.ok()) return report_error(st.error());
    fs::rename(staged, out, ec);
    if (ec) {
      return report_error(make_error(ErrorCode::kIo, "cannot rename {} to {}: {}", staged.string(),
                                     out.string(), ec.message()));
    }
    staging.keep();
  } else {
    if (!inside) {
      if (auto st = replace_folder(staged, out); !st.ok()) return report_error(st.error());
    } else {
      for (const auto& e : fs::directory_iterator(out, ec)) {  // the earlier render's
        if (is_frame(e.path())) fs::remove(e.path(), ec);
      }
      for (const auto& e : fs::directory_iterator(staged, ec)) {
        fs::rename(e.path(), out / e.path().filename(), ec);
        if (ec) {
          return report_error(make_error(ErrorCode::kIo, "cannot move {} into {}: {}", e.path().string(),
                                         out.string(), ec.message()));
        }
      }
      fs::remove(staged, ec);
    }
    staging.keep();
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::fprintf(stderr, "  wrote %s: %zu frames in %.1f s (rendering %.1f frames/s)\n", a.out.c_str(),
               samples.size(), total, samples.size() / std::max(render_s, 1e-9));
  if (a.json) {
    print_json({{"out", a.out}, {"frames", samples.size()}, {"width", size->first},
                {"height", size->second}, {"fps", fps}, {"seconds", total},
                {"render_frames_per_second", samples.size() / std::max(render_s, 1e-9)},
                {"render_cpu_ms_per_frame", 1e3 * render_cpu_s / std::max<double>(1, samples.size())}});
  }
  return 0;
}

void add_render_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<RenderArgs>();
  auto* cmd = app.add_subcommand(
      "render", "Render a fly-through of the free-viewpoint video (headless) to an MP4 or PNG frames");
  cmd->add_option("SESSION", a->session, "Session folder (or its texture/ package)")->required();
  cmd->add_option("--path", a->path, "orbit, freeze (freeze-and-rotate) or a camera path file "
                                     "(docs/rendering.md)")->capture_default_str();
  cmd->add_option("--out", a->out, "OUT.mp4 (H.264 through ffmpeg) or a folder for PNG frames")->required();
  cmd->add_option("--size", a->size, "Output size WIDTHxHEIGHT")->capture_default_str();
  cmd->add_option("--fps", a->fps, "Output frame rate (default: the capture rate)")->check(CLI::Range(1.0, 240.0));
  cmd->add_option("--samples", a->samples, "Multisampling (1: none)")->check(CLI::Range(1, 16))->capture_default_str();
  cmd->add_flag("--no-floor", a->no_floor, "The actor alone on the background");
  cmd->add_flag("--skeleton", a->skeleton, "Draw the tracked joints over the actor");
  cmd->add_option("--add", a->add, "Another session's actor in the same scene: SESSION@X,Y[,HEADING_DEG] "
                                   "(repeatable; composite scenes)")
      ->allow_extra_args(false);  // one value per --add: a SESSION after it stays the session
  cmd->add_option("--scene", a->scene, "A virtual environment from a Wavefront OBJ (with its MTL colours)");
  cmd->add_flag("--scene-z-up", a->scene_z_up, "The OBJ is +Z up already (default: +Y up, as most tools write)");
  cmd->add_option("--scene-scale", a->scene_scale, "Metres per OBJ unit")->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_flag("--json", a->json, "Print a summary as JSON on stdout");
  cmd->callback([a, exit_code] { *exit_code = run_render(*a); });
}

}  // namespace

FVV_REGISTER_COMMAND(90, add_render_command);

}  // namespace fvv::cli
