// fvv view SESSION: the interactive free-viewpoint viewer (viewer/viewer_app.h).
#include <memory>
#include <string>
#include <vector>

#include "processor/cli_util.h"
#include "processor/commands.h"
#include "viewer/viewer_app.h"

namespace fvv::cli {
namespace {

struct ViewArgs {
  std::string session;
  std::string size = "1280x720";
  std::string script;
  double speed = 1.0;
  std::vector<std::string> add;
  std::string scene;
  bool scene_z_up = false;
  double scene_scale = 1.0;
};

int run_view(const ViewArgs& a) {
  auto size = parse_size(a.size);
  if (!size.ok()) return report_error(size.error());
  if (size->first < 64 || size->second < 64 || size->first > 7680 || size->second > 4320) {
    return report_error(make_error(ErrorCode::kInvalidArgument, "--size {}: 64..7680 x 64..4320", a.size));
  }
  std::filesystem::path package = a.session;
  if (!std::filesystem::exists(package / "package.json")) package /= "texture";
  viewer::ViewerOptions o;
  o.package = package;
  o.width = size->first;
  o.height = size->second;
  o.script = a.script;
  o.speed = a.speed;
  o.add = a.add;
  o.scene = a.scene;
  o.scene_z_up = a.scene_z_up;
  o.scene_scale = a.scene_scale;
  if (auto st = viewer::run_viewer(o); !st.ok()) return report_error(st.error().with_context("fvv view"));
  return 0;
}

void add_view_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<ViewArgs>();
  auto* cmd = app.add_subcommand(
      "view",
      "Watch the free-viewpoint video in a window. Left drag orbit, right drag or shift+left drag "
      "pan, wheel zoom; space play/pause, left/right step, up/down speed, home first frame, 1-9 a "
      "camera's own view, 0 free view, f freeze-and-rotate, w weight overlay, o silhouette (XOR) "
      "overlay, k skeleton, g floor, s screenshot, q or escape quit");
  cmd->add_option("SESSION", a->session, "Session folder (or its texture/ package)")->required();
  cmd->add_option("--size", a->size, "Window size WIDTHxHEIGHT")->capture_default_str();
  cmd->add_option("--speed", a->speed, "Playback speed against the capture rate")
      ->check(CLI::Range(0.0625, 16.0))->capture_default_str();
  cmd->add_option("--script", a->script, "Drive the viewer from a script (docs/rendering.md)");
  cmd->add_option("--add", a->add, "Another session's actor in the same scene: SESSION@X,Y[,HEADING_DEG]")
      ->allow_extra_args(false);  // one value per --add: a SESSION after it stays the session
  cmd->add_option("--scene", a->scene, "A virtual environment from a Wavefront OBJ");
  cmd->add_flag("--scene-z-up", a->scene_z_up, "The OBJ is +Z up already (default: +Y up)");
  cmd->add_option("--scene-scale", a->scene_scale, "Metres per OBJ unit")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->callback([a, exit_code] { *exit_code = run_view(*a); });
}

}  // namespace

FVV_REGISTER_COMMAND(91, add_view_command);

}  // namespace fvv::cli
