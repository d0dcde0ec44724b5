// fvv track SESSION: the body model fitted to every frame's silhouettes (processor/track).

#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include "core/fv_package.h"
#include "core/session.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/process_state.h"
#include "processor/track/track_session.h"

namespace fvv::cli {
namespace {

struct TrackArgs {
  std::string session;
  std::string masks = "auto";
  int init_frame = -1;
  int max_frames = 0;
  int threads = 2;
  int passes = 6;
  int bridge = 1;
  double lod = 0.35;
  bool no_shape = false;
  std::string shape;  // a shape.json fitted before
  bool no_pelvis_width = false;
  double elbow_twist_limit_deg = 100;
  bool no_arm_search = false;
  bool torso_box = false;
  bool json = false;
};

int run_track(const TrackArgs& a) {
  auto source = track::parse_mask_source(a.masks);
  if (!source.ok()) return report_error(source.error());
  track::SessionTrackOptions o;
  o.masks = *source;
  o.init_frame = a.init_frame;
  o.max_frames = a.max_frames;
  o.passes = a.passes;
  o.bridge = a.bridge;
  o.track.threads = a.threads;
  o.track.lod = a.lod;
  o.track.fit_shape = !a.no_shape;
  o.track.fit_pelvis_width = !a.no_pelvis_width;
  o.track.elbow_twist_limit_deg = a.elbow_twist_limit_deg;
  o.track.arm_search = !a.no_arm_search;
  o.track.torso_box = a.torso_box;
  if (!a.shape.empty()) {
    auto shape = read_shape_json(a.shape);
    if (!shape.ok()) return report_error(shape.error().with_context("--shape"));
    o.track.shape = *shape;
  }
  // Every pass's frames and the bridge's: the bar starts after the initialization (its first
  // call), so that its rate and time left are the tracking's.
  std::optional<ProgressBar> bar;
  auto progress = [&bar](int done, int total, double) {
    if (!bar) bar.emplace("tracking (all passes)", "frames", static_cast<std::size_t>(done));
    bar->update(static_cast<std::size_t>(done), static_cast<std::size_t>(total));
  };
  std::fprintf(stderr, "fvv track: %s\n", a.session.c_str());
  // A folder that is no session is said as such, and gets no process.json.
  if (auto session = Session::open(a.session); !session.ok()) return report_error(session.error());
  // It always writes SESSION/poses.jsonl: recorded done when it was what `fvv process` runs (the
  // silhouette stage's masks, every frame; which masks `auto` took is known at the end).
  const HandRunRecord record(a.session, "track", "fvv track",
                             a.masks != "truth" && a.max_frames == 0 ? HandRun::kRecord : HandRun::kInvalidate);
  if (record.busy()) return report_error(record.busy_error());
  auto s = track::track_session(a.session, o, progress);
  if (bar) bar->finish();
  if (!s.ok()) return report_error(s.error());
  if (a.json) {
    print_json({{"frames", s->frames},
                {"init_frame", s->init_frame},
                {"silhouettes", s->masks},
                {"init_seconds", s->init_seconds},
                {"track_seconds", s->track_seconds},
                {"seconds_per_frame", s->seconds_per_frame},
                {"passes", s->passes},
                {"arm_search", o.track.arm_search},
                {"torso_box", o.track.torso_box},
                {"shape", a.shape.empty() ? (a.no_shape ? "generic" : "fitted") : "given"},
                {"improved_per_pass", s->improved_per_pass},
                {"bridge", o.bridge},
                {"bridged", s->bridged},
                {"bridge_seconds", s->bridge_seconds},
                {"first_pass_seconds_per_frame", s->first_pass_seconds_per_frame},
                {"frames_per_second", s->frames_per_second},
                {"evaluations", s->evaluations},
                {"evaluations_per_second", s->evaluations_per_second},
                {"lost_frames", s->lost_frames},
                {"mean_energy", s->mean_energy},
                {"poses", s->poses.string()},
                {"bvh", s->bvh.string()}});
  }
  std::fprintf(stderr,
               "fvv track: %d frames from %s (initialization at frame %d: %.1f s), %d passes, "
               "%d frames bridged, %.3f s per frame (%.2f frames/s; the first pass %.3f s), "
               "%lld energy evaluations (%.0f/s), %d lost frames, mean energy %.0f px\n"
               "  wrote %s and %s\n",
               s->frames, s->masks.c_str(), s->init_frame, s->init_seconds, s->passes, s->bridged,
               s->seconds_per_frame, s->frames_per_second, s->first_pass_seconds_per_frame,
               static_cast<long long>(s->evaluations), s->evaluations_per_second, s->lost_frames,
               s->mean_energy, s->poses.c_str(), s->bvh.c_str());
  nlohmann::ordered_json extra = nlohmann::ordered_json::object();
  if (!a.shape.empty()) extra["shape"] = std::filesystem::weakly_canonical(std::filesystem::absolute(a.shape)).string();
  if (s->masks == "silhouettes") record.done(extra);  // else left `running`: process tracks again
  return 0;
}

void add_track_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<TrackArgs>();
  auto* cmd = app.add_subcommand(
      "track", "Fit the 35-DOF body model to every frame's silhouettes -> poses.jsonl, motion.bvh");
  cmd->add_option("SESSION", a->session, "Session folder")->required();
  cmd->add_option("--silhouettes", a->masks,
                  "auto (silhouettes/ if present, else truth/masks), silhouettes or truth")
      ->check(CLI::IsMember({"auto", "silhouettes", "truth"}))->capture_default_str();
  cmd->add_option("--init-frame", a->init_frame,
                  "Take frame with the initialization pose (default: SESSION/init.json, written by "
                  "fvv attach --init-frame; else a simulated session's truth/actor.json)")
      ->check(kNonNegative);
  cmd->add_option("--frames", a->max_frames,
                  "Track at most this many frames after the initialization frame (0: all); the "
                  "frames before it are tracked too")
      ->check(kNonNegative);
  cmd->add_option("--passes", a->passes,
                  "Tracking passes, alternately backward and forward over the take, each frame "
                  "keeping the lower-energy fit (1: one causal pass, real time; docs/tracking.md)")
      ->capture_default_str()
      ->check(CLI::Range(1, track::kMaxPasses));
  cmd->add_option("--bridge", a->bridge,
                  "After the passes, fit every frame again from between its neighbours' fits, for "
                  "stretches of up to N wrong frames (0: off; 1 costs 1.1-1.2x the time; "
                  "docs/tracking.md)")
      ->capture_default_str()
      ->check(CLI::Range(0, track::kMaxBridge));
  cmd->add_option("--threads", a->threads, "Evaluation threads (1 or 2)")->check(CLI::Range(1, 2))->capture_default_str();
  cmd->add_option("--lod", a->lod, "Tracking mesh resolution (0.35: ~2,300 triangles)")
      ->check(CLI::Range(0.1, 1.0))->capture_default_str();
  auto* no_shape = cmd->add_flag("--no-shape", a->no_shape, "Keep the generic shape (no shape fitting)");
  auto* no_width = cmd->add_flag(
      "--no-pelvis-width", a->no_pelvis_width,
      "Skip the second shape search with the pelvis width (halves the initialization)");
  cmd->add_option("--shape", a->shape,
                  "Track with this actor's shape, fitted before (an earlier take's shape.json): "
                  "no shape fitting (the initialization takes a second instead of about 18)")
      ->check(CLI::ExistingFile)
      ->excludes(no_shape)
      ->excludes(no_width);
  cmd->add_option("--elbow-twist-limit", a->elbow_twist_limit_deg,
                  "Degrees of upper-arm twist beyond which an arm hanging down is invalid, like one "
                  "outside the silhouettes (0: off; 100 measured on the mocap clips, "
                  "docs/tracking.md)")
      ->capture_default_str();  // the range: TrackOptions::check
  cmd->add_flag("--no-arm-search", a->no_arm_search,
                "Skip the search of each arm's whole reach in every frame (1.5x faster, more "
                "wrists lost; with --passes 1 --bridge 0 the real-time mode; docs/tracking.md)");
  cmd->add_flag("--torso-box", a->torso_box,
                "Also refuse limb poses with the elbow, wrist, knee or ankle inside the trunk's core "
                "(the paper's torso box; off by default: more frames over 100 mm off on the mocap "
                "clips, 2 -> 11, docs/tracking.md)");
  cmd->add_flag("--json", a->json, "One JSON summary on stdout");
  cmd->callback([a, exit_code] { *exit_code = run_track(*a); });
}

}  // namespace
FVV_REGISTER_COMMAND(74, add_track_command);
}  // namespace fvv::cli
