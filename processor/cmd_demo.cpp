// fvv demo: the main job on its embedded default, no hardware and no data files needed.
// Today it drives the generic body model through the built-in motion and writes an animated
// glTF plus a picture; later stages extend it until it runs the whole simulated rig.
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

namespace fvv::cli {
namespace {

struct DemoOptions {
  std::string out = "fvv-demo";
  double seconds = 6;
  double fps = 30;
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
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::fprintf(stderr, "  animated glTF: %s (opens in Blender, three.js)\n"
               "  frames:        %s\n  done in %.1f s\n", glb.c_str(), png.c_str(), secs);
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
  demo->callback([opts, exit_code] { *exit_code = run_demo(*opts); });
}

}  // namespace
FVV_REGISTER_COMMAND(10, add_demo_command);
}  // namespace fvv::cli
