// fvv demo: the main job on its embedded default, no hardware and no data files needed.
// Today it records a take of the built-in motion in the simulated studio (8 cameras, the
// session layout the capture daemons write, with ground truth), writes a contact sheet of all
// cameras at one instant, and the generic body model's motion as an animated glTF; later stages
// extend it until it runs the whole flow.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/body_model.h"
#include "core/builtin_motion.h"
#include "core/mesh_io.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "sim/contact_sheet.h"
#include "sim/session_writer.h"
#include "sim/take.h"

namespace fvv::cli {
namespace {

struct DemoOptions {
  std::string out = "fvv-demo";
  double seconds = 6;
  double fps = 30;
  int take_frames = 30;  // simulated take: frames after the initialization pose, at 15 fps
};

int run_demo(const DemoOptions& o) {
  namespace fs = std::filesystem;
  const auto start = std::chrono::steady_clock::now();
  std::error_code ec;
  fs::create_directories(o.out, ec);
  if (ec) {
    return report_error(make_error(ErrorCode::kIo, "{}: cannot create the output folder: {}",
                                   o.out, ec.message()));
  }
  const body::BodyModel model = body::BodyModel::generic();
  const auto poses = body::builtin_walk(model, {o.fps, o.seconds, 1.0});
  std::fprintf(stderr, "fvv demo: generic body model (%d triangles), built-in walk of %zu frames "
               "at %.0f fps\n", model.num_triangles(), poses.size(), o.fps);

  const fs::path glb = fs::path(o.out) / "demo.glb";
  if (auto st = body::write_gltf(model, poses, o.fps, glb); !st.ok()) return report_error(st.error());

  // A picture of four instants of the clip, front and side views each.
  std::vector<cv::Mat> tiles;
  for (double f : {0.1, 0.35, 0.6, 0.9}) {
    const size_t k = std::min(poses.size() - 1, static_cast<size_t>(f * poses.size()));
    cv::Mat tile = body::render_preview(model, poses[k], 480, 360);
    cv::putText(tile, cv::format("t = %.2f s", k / o.fps), {10, tile.rows - 12}, cv::FONT_HERSHEY_SIMPLEX,
                0.6, {40, 40, 40}, 1, cv::LINE_AA);
    tiles.push_back(tile);
  }
  cv::Mat top, bottom, sheet;
  cv::hconcat(tiles[0], tiles[1], top);
  cv::hconcat(tiles[2], tiles[3], bottom);
  cv::vconcat(top, bottom, sheet);
  const fs::path png = fs::path(o.out) / "demo_frames.png";
  try {
    if (!cv::imwrite(png.string(), sheet)) {
      return report_error(make_error(ErrorCode::kIo, "{}: cannot write the picture", png.string()));
    }
  } catch (const cv::Exception& e) {
    return report_error(make_error(ErrorCode::kIo, "{}: {}", png.string(), e.what()));
  }
  std::fprintf(stderr, "  animated glTF: %s (opens in Blender, three.js)\n  frames:        %s\n",
               glb.c_str(), png.c_str());

  // A take in the simulated studio.
  sim::TakeOptions to;
  to.frames = o.take_frames;
  auto plan = sim::plan_builtin_take(to);
  if (!plan.ok()) return report_error(plan.error());
  const fs::path session_dir = fs::path(o.out) / "session";
  fs::remove_all(session_dir, ec);
  sim::SessionWriteOptions wo;
  // A progress line on a terminal; one line at the end in a log.
  const bool tty = isatty(STDERR_FILENO);
  wo.progress = [tty](int done, int total) {
    if (done == total || (tty && done % 5 == 0)) {
      std::fprintf(stderr, "%s  simulated studio: %d/%d instants%s", tty ? "\r" : "", done, total,
                   done == total ? "\n" : "");
    }
  };
  auto summary = sim::write_session(*plan, session_dir, wo);
  if (!summary.ok()) return report_error(summary.error());
  auto session = Session::open(session_dir);
  if (!session.ok()) return report_error(session.error());
  const int instant = plan->motion_first_frame + o.take_frames / 2;
  auto cameras_sheet =
      sim::contact_sheet(*session, LogKind::kTake, std::min<int>(instant, plan->poses.size() - 1));
  if (!cameras_sheet.ok()) return report_error(cameras_sheet.error());
  const fs::path sheet_png = fs::path(o.out) / "contact_sheet.png";
  if (!cv::imwrite(sheet_png.string(), *cameras_sheet)) {
    return report_error(make_error(ErrorCode::kIo, "{}: cannot write the picture", sheet_png.string()));
  }
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::fprintf(stderr, "  session:       %s (%d cameras, %d frames; fvv inspect %s)\n"
               "  contact sheet: %s\n  done in %.1f s\n", session_dir.c_str(), summary->cameras,
               summary->take_frames, session_dir.c_str(), sheet_png.c_str(), secs);
  return 0;
}

void add_demo_command(CLI::App& app, int* exit_code) {
  auto opts = std::make_shared<DemoOptions>();
  auto* demo = app.add_subcommand("demo", "Run the main job on the built-in default (no hardware)");
  demo->add_option("--out", opts->out, "Output folder")->capture_default_str();
  demo->add_option("--seconds", opts->seconds, "Length of the built-in motion")
      ->check(CLI::Range(0.1, 600.0))->capture_default_str();
  demo->add_option("--fps", opts->fps, "Frames per second")
      ->check(CLI::Range(1.0, 240.0))->capture_default_str();
  demo->add_option("--take-frames", opts->take_frames,
                   "Frames of the simulated take after the initialization pose")
      ->check(CLI::Range(1, 100000))->capture_default_str();
  demo->callback([opts, exit_code] { *exit_code = run_demo(*opts); });
}

}  // namespace
FVV_REGISTER_COMMAND(10, add_demo_command);
}  // namespace fvv::cli
