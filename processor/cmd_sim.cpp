// fvv sim render: a complete simulated session (the simulated studio, sim/).

#include <cstdio>

#include <opencv2/imgcodecs.hpp>
#include <filesystem>
#include <memory>
#include <string>

#include "core/bvh.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "sim/contact_sheet.h"
#include "sim/makehuman.h"
#include "sim/session_writer.h"
#include "sim/take.h"

namespace fvv::cli {
namespace {

struct SimArgs {
  std::string motion = "builtin";
  std::string out;
  int cameras = 8;
  std::string size = "320x240";
  double fps = 15;
  int frames = 0;
  uint64_t seed = 1;
  std::string actor = "model";
  std::string makehuman_dir;
  bool bayer = false;
  int msaa = 1;
  int supersample = 2;
  bool json = false;
  std::string contact_sheet;
  int board_views = sim::TakeOptions{}.board_views;
  int close_views = sim::TakeOptions{}.close_views;
};

int run_sim_render(const SimArgs& a) {
  namespace fs = std::filesystem;
  auto size = parse_size(a.size);
  if (!size.ok()) return report_error(size.error());
  sim::TakeOptions to;
  to.rig.cameras = a.cameras;
  to.rig.width = size->first;
  to.rig.height = size->second;
  to.fps = a.fps;
  to.frames = a.frames;
  to.seed = a.seed;
  to.board_views = a.board_views;
  to.close_views = a.close_views;
  if (auto st = to.check(); !st.ok()) {
    // Every one of them is a flag's value: exit 2 like a value CLI11 refuses (--size abc).
    Error e = st.error();
    e.code = ErrorCode::kInvalidArgument;
    return report_error(e);
  }

  std::optional<sim::SkinnedActor> mh;
  if (a.actor == "makehuman") {
    const fs::path dir = a.makehuman_dir.empty() ? fs::path("../shared/data/mesh/makehuman")
                                                 : fs::path(a.makehuman_dir);
    auto loaded = sim::SkinnedActor::load_makehuman(dir);
    if (!loaded.ok()) {
      return report_error(loaded.error().with_context("--actor makehuman (set --makehuman-dir)"));
    }
    mh.emplace(std::move(*loaded));
  }
  const body::BodyModel* given = mh ? &mh->model() : nullptr;
  Result<sim::TakePlan> plan = make_error(ErrorCode::kInternal, "no plan");
  if (a.motion == "builtin") {
    plan = sim::plan_builtin_take(to, given);
  } else {
    auto motion = motion::read_bvh(a.motion);
    if (!motion.ok()) return report_error(motion.error());
    plan = sim::plan_take(*motion, fs::path(a.motion).stem().string(), to, given);
  }
  if (!plan.ok()) return report_error(plan.error());

  sim::SessionWriteOptions wo;
  wo.sensor.bayer = a.bayer;
  wo.msaa = a.msaa;
  wo.supersample = a.supersample;
  wo.makehuman = mh ? &*mh : nullptr;
  ProgressBar bar("rendering", "instants");
  wo.progress = [&bar](int done, int total) {
    bar.update(static_cast<std::size_t>(done), static_cast<std::size_t>(total));
  };
  std::fprintf(stderr, "fvv sim render: %s, %d cameras %dx%d at %.0f fps, %zu take frames "
               "(initialization pose at frame %d, motion from frame %d), actor %s\n",
               plan->motion_name.c_str(), a.cameras, size->first, size->second, a.fps,
               plan->poses.size(), plan->init_frame, plan->motion_first_frame, a.actor.c_str());
  auto summary = sim::write_session(*plan, a.out, wo);
  bar.finish();
  if (!summary.ok()) return report_error(summary.error());
  if (!a.contact_sheet.empty()) {
    auto session = Session::open(a.out);
    if (!session.ok()) return report_error(session.error());
    auto sheet = sim::contact_sheet(*session, LogKind::kTake, plan->init_frame);
    if (!sheet.ok()) return report_error(sheet.error());
    if (auto st = write_picture(a.contact_sheet, *sheet); !st.ok()) return report_error(st.error());
    std::fprintf(stderr, "  contact sheet of frame %d: %s\n", plan->init_frame, a.contact_sheet.c_str());
  }
  if (a.json) {
    print_json({{"session", a.out}, {"cameras", summary->cameras},
                {"take_frames", summary->take_frames},
                {"background_frames", summary->background_frames},
                {"calibration_frames", summary->calibration_frames},
                {"init_frame", plan->init_frame}, {"seconds", summary->seconds},
                {"played_seconds", summary->played_seconds},
                {"real_time_factor", summary->played_seconds / std::max(summary->seconds, 1e-9)},
                {"images_per_second", summary->images_per_second},
                {"gl_renderer", summary->gl_renderer}, {"render_s", summary->render_s},
                {"expose_s", summary->expose_s}, {"silhouette_s", summary->silhouette_s}});
  }
  std::fprintf(stderr, "  wrote %s in %.1f s: a %.1f s take, %.2fx real time (%.0f camera "
               "images/s, %s; rendering %.1f s, true silhouettes %.1f s, sensor model %.1f s "
               "alongside)\n", a.out.c_str(), summary->seconds, summary->played_seconds,
               summary->played_seconds / std::max(summary->seconds, 1e-9),
               summary->images_per_second, summary->gl_renderer.c_str(), summary->render_s,
               summary->silhouette_s, summary->expose_s);
  return 0;
}

void add_sim_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<SimArgs>();
  auto* sim = app.add_subcommand("sim", "The simulated studio (no hardware)");
  sim->require_subcommand(1);
  auto* render = sim->add_subcommand(
      "render", "Render a complete simulated session: frame logs, calibration.json and truth/");
  render->add_option("--motion", a->motion, "BVH file driving the actor, or 'builtin' (a walk)")
      ->capture_default_str();
  render->add_option("--out", a->out, "Session folder to create (its name is the session id)")
      ->required();
  render->add_option("--cameras", a->cameras, "Number of cameras on the ring")
      ->check(CLI::Range(1, 64))->capture_default_str();
  render->add_option("--size", a->size, "Image size WIDTHxHEIGHT")->capture_default_str();
  render->add_option("--fps", a->fps, "Capture rate")->check(CLI::Range(1.0, 240.0))->capture_default_str();
  render->add_option("--frames", a->frames,
                     "Frames after the initialization pose (0: the whole motion)")
      ->check(kNonNegative)->capture_default_str();
  render->add_option("--board-views", a->board_views,
                     "Calibration board poses in the middle of the volume (shared by cameras)")
      ->check(CLI::Range(0, 1000))->capture_default_str();
  render->add_option("--close-views", a->close_views,
                     "Calibration board poses close to each camera in turn (0 for sessions that "
                     "will not be calibrated: faster)")
      ->check(CLI::Range(0, 1000))->capture_default_str();
  render->add_option("--seed", a->seed, "Actor shape and look, camera variation, noise")
      ->capture_default_str();
  render->add_option("--actor", a->actor, "model (fvv's body model mesh) or makehuman (skinned CC0 mesh)")
      ->check(CLI::IsMember({"model", "makehuman"}))->capture_default_str();
  render->add_option("--makehuman-dir", a->makehuman_dir,
                     "Folder with base.obj, default.mhskel, default_weights.mhw "
                     "(default ../shared/data/mesh/makehuman, from the working directory: the "
                     "repository's root)");
  render->add_flag("--bayer", a->bayer, "Write Bayer RGGB frames instead of RGB");
  render->add_option("--msaa", a->msaa,
                     "Multisample anti-aliasing, samples per pixel (1 = off; slow on llvmpipe)")
      ->check(CLI::IsMember({1, 2, 4}))->capture_default_str();
  render->add_option("--supersample", a->supersample,
                     "Render at this many times the image size and box-filter down (anti-aliasing)")
      ->check(CLI::Range(1, 4))->capture_default_str();
  render->add_flag("--json", a->json, "Print a JSON summary on stdout");
  render->add_option("--contact-sheet", a->contact_sheet,
                     "Also write a PNG of every camera at the initialization pose");
  render->callback([a, exit_code] { *exit_code = run_sim_render(*a); });
}

}  // namespace
FVV_REGISTER_COMMAND(40, add_sim_command);
}  // namespace fvv::cli
