// fvv eval …: stage results against the simulator's ground truth. Each evaluated stage is one
// subcommand; this file creates `eval` (order 110, before the others) with `eval track`, and
// other files add theirs to it (cmd_eval_render.cpp: `eval render`, found by get_subcommand).
#include <cstdio>
#include <memory>
#include <string>

#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/track/evaluate.h"

namespace fvv::cli {
namespace {

struct EvalTrackArgs {
  std::string session;
  std::string plot;  // default SESSION/track_error.png
  bool json = false;
};

int run_eval_track(const EvalTrackArgs& a) {
  const std::string plot = a.plot.empty() ? a.session + "/track_error.png" : a.plot;
  auto e = track::evaluate_track(a.session, plot);
  if (!e.ok()) return report_error(e.error());
  if (a.json) {
    if (e->frames < e->truth_frames) {
      std::fprintf(stderr, "fvv eval track: warning: %d of the take's %d true frames were scored\n",
                   e->frames, e->truth_frames);
    }
    print_json(track::to_json(*e));
    return 0;
  }
  std::fprintf(stderr, "fvv eval track: %d frames, joint error mean %.1f mm, 95th percentile %.1f "
               "mm, max %.1f mm (frame %d)\n", e->frames, e->all.mean_mm, e->all.p95_mm,
               e->all.max_mm, e->worst_frame);
  std::fprintf(stderr, "  %-12s %9s %9s %9s\n", "joint", "mean mm", "p95 mm", "max mm");
  for (int j = 0; j < body::kNumEvaluationJoints; ++j) {
    const auto& s = e->per_joint[j];
    std::fprintf(stderr, "  %-12s %9.1f %9.1f %9.1f\n",
                 std::string(body::joint_name(body::evaluation_joints()[j])).c_str(), s.mean_mm,
                 s.p95_mm, s.max_mm);
  }
  std::fprintf(stderr, "  plot: %s\n", e->plot.c_str());
  if (e->frames < e->truth_frames) {
    std::fprintf(stderr, "  warning: %d of the take's %d true frames were scored (poses.jsonl holds "
                 "only these: fvv track --frames, or a camera without some frames)\n",
                 e->frames, e->truth_frames);
  }
  return 0;
}

void add_eval_command(CLI::App& app, int* exit_code) {
  auto* eval = app.add_subcommand("eval", "Compare a stage's results with the simulator's truth/");
  eval->require_subcommand(1);
  auto t = std::make_shared<EvalTrackArgs>();
  auto* track = eval->add_subcommand(
      "track", "Joint position error of poses.jsonl against truth/poses.jsonl (mm), with a plot");
  track->add_option("SESSION", t->session, "Session folder")->required();
  track->add_option("--plot", t->plot, "PNG of the error over time (default SESSION/track_error.png)");
  track->add_flag("--json", t->json, "One JSON document on stdout");
  track->callback([t, exit_code] { *exit_code = run_eval_track(*t); });
}

}  // namespace
FVV_REGISTER_COMMAND(110, add_eval_command);
}  // namespace fvv::cli
