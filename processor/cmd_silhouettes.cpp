// fvv silhouettes SESSION: the actor's silhouette in every take frame of every camera
// (processor/silhouettes/silhouettes.h), written to SESSION/silhouettes/<camera>.frames (mask1),
// with a contact sheet SESSION/silhouettes/contact_sheet.png to look at. On a simulated session
// it also compares with the true masks (mean IoU per camera), and with --mog2 runs OpenCV's
// MOG2 background subtractor beside it as the baseline.
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/process_state.h"
#include "processor/silhouettes/silhouettes.h"

namespace fvv::cli {
namespace {

struct SilhouetteArgs {
  std::string session;
  bool json = false;
  bool no_shadows = false;
  bool no_matting = false;
  bool mog2 = false;
  bool no_gains = false;
  bool no_contact_sheet = false;
  int threads = 0;
  silhouettes::Options options;
};

nlohmann::ordered_json to_json(const silhouettes::TruthComparison& c) {
  return {{"frames", c.frames}, {"mean_iou", c.mean_iou}, {"min_iou", c.min_iou},
          {"false_positive_px", c.false_positive_px}, {"false_negative_px", c.false_negative_px}};
}

int run_silhouettes(SilhouetteArgs a) {
  auto session = Session::open(a.session);
  if (!session.ok()) return report_error(session.error().with_context("fvv silhouettes"));
  const HandRunRecord record(session->folder(), "silhouettes", "fvv silhouettes");
  if (record.busy()) return report_error(record.busy_error());
  silhouettes::SessionOptions so;
  so.options = a.options;
  so.options.shadows = !a.no_shadows;
  so.options.boundary_matting = !a.no_matting;
  so.options.apply_color_gains = !a.no_gains;
  so.mog2_baseline = a.mog2;
  so.threads = a.threads;
  ProgressBar bar("silhouettes", "frames");
  so.progress = [&bar](std::size_t done, std::size_t total) { bar.update(done, total); };
  std::fprintf(stderr, "fvv silhouettes: %s, %zu cameras\n", a.session.c_str(),
               session->info().cameras.size());
  auto result = silhouettes::extract_session(*session, so);
  if (!result.ok()) return report_error(result.error().with_context("fvv silhouettes"));

  const std::filesystem::path sheet_path =
      session->log_folder(LogKind::kSilhouettes) / "contact_sheet.png";
  if (!a.no_contact_sheet) {
    auto sheet = silhouettes::contact_sheet(*session);
    if (!sheet.ok()) return report_error(sheet.error());
    if (auto st = write_picture(sheet_path, *sheet); !st.ok()) return report_error(st.error());
  }

  nlohmann::ordered_json doc;
  doc["session"] = a.session;
  doc["frames"] = result->frames;
  doc["seconds"] = result->seconds;
  doc["frames_per_second"] = result->seconds > 0 ? result->frames / result->seconds : 0.0;
  doc["shadow_test"] = so.options.shadows;
  doc["boundary_matting"] = so.options.boundary_matting;
  std::fprintf(stderr, "  %-10s %7s %8s %10s %10s %10s\n", "camera", "frames", "fg %",
               "IoU mean", "IoU min", "MOG2 IoU");
  double iou_sum = 0, mog2_sum = 0;
  int with_truth = 0, with_mog2 = 0;
  for (const auto& c : result->cameras) {
    nlohmann::ordered_json cj = {{"id", c.camera_id}, {"frames", c.frames},
                                 {"foreground_fraction", c.foreground_fraction}};
    std::string iou_mean = "-", iou_min = "-", mog2 = "-";
    if (c.truth) {
      cj["truth"] = to_json(*c.truth);
      iou_mean = fmt::format("{:.4f}", c.truth->mean_iou);
      iou_min = fmt::format("{:.4f}", c.truth->min_iou);
      iou_sum += c.truth->mean_iou;
      ++with_truth;
    }
    if (c.truth_mog2) {
      cj["truth_mog2"] = to_json(*c.truth_mog2);
      mog2 = fmt::format("{:.4f}", c.truth_mog2->mean_iou);
      mog2_sum += c.truth_mog2->mean_iou;
      ++with_mog2;
    }
    std::fprintf(stderr, "  %-10s %7zu %8.2f %10s %10s %10s\n", c.camera_id.c_str(), c.frames,
                 100 * c.foreground_fraction, iou_mean.c_str(), iou_min.c_str(), mog2.c_str());
    doc["cameras"].push_back(cj);
  }
  if (with_truth) doc["mean_iou"] = iou_sum / with_truth;
  if (with_mog2) doc["mean_iou_mog2"] = mog2_sum / with_mog2;
  if (!a.no_contact_sheet) doc["contact_sheet"] = sheet_path.string();
  std::fprintf(stderr, "  %zu frames in %.1f s (%.0f frames/s)%s; wrote %s\n", result->frames,
               result->seconds, result->seconds > 0 ? result->frames / result->seconds : 0.0,
               with_truth ? fmt::format(", mean IoU against the truth {:.4f}",
                                        iou_sum / with_truth).c_str() : "",
               session->log_folder(LogKind::kSilhouettes).c_str());
  if (a.json) print_json(doc);
  record.done();
  return 0;
}

void add_silhouettes_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<SilhouetteArgs>();
  auto* cmd = app.add_subcommand(
      "silhouettes",
      "Extract the actor's silhouettes: background statistics, shadow test, clean-up -> "
      "SESSION/silhouettes/<camera>.frames and contact_sheet.png");
  cmd->add_option("SESSION", a->session, "Session folder")->required();
  cmd->add_flag("--json", a->json, "Print the per-camera report as JSON on stdout");
  cmd->add_option("--upper", a->options.upper,
                  "Foreground above this many background deviations (any channel)")
      ->capture_default_str();
  cmd->add_option("--lower", a->options.lower,
                  "Background below this many deviations (all channels)")->capture_default_str();
  cmd->add_option("--shadow-angle", a->options.shadow_angle_deg,
                  "Largest colour-direction difference of a shadow (degrees)")
      ->capture_default_str();
  cmd->add_option("--shadow-min-ratio", a->options.shadow_min_ratio,
                  "Darkest shadow as a fraction of the background's brightness")
      ->capture_default_str();
  cmd->add_option("--open-radius", a->options.open_radius,
                  "Opening radius in pixels (removes specks; 0: none)")->capture_default_str();
  cmd->add_option("--close-radius", a->options.close_radius,
                  "Closing radius in pixels (fills pin holes; 0: none)")->capture_default_str();
  cmd->add_flag("--no-shadows", a->no_shadows, "Turn the shadow test off");
  cmd->add_flag("--no-matting", a->no_matting,
                "Keep the outline as classified (no boundary matting: alpha >= --matting-threshold)");
  cmd->add_option("--matting-threshold", a->options.matting_threshold,
                  "Boundary matting: an outline pixel is foreground when the actor covers this "
                  "fraction of it")
      ->capture_default_str();
  cmd->add_flag("--no-color-gains", a->no_gains, "Do not apply calibration.json's colour gains");
  cmd->add_flag("--mog2", a->mog2, "Also run OpenCV's MOG2 as a baseline (compared with truth/)");
  cmd->add_flag("--no-contact-sheet", a->no_contact_sheet, "Do not write contact_sheet.png");
  cmd->add_option("--threads", a->threads, "Cameras in parallel (0: one per CPU core)")
      ->check(CLI::Range(0, 256))->capture_default_str();
  cmd->callback([a, exit_code] { *exit_code = run_silhouettes(*a); });
}

}  // namespace

FVV_REGISTER_COMMAND(72, add_silhouettes_command);

}  // namespace fvv::cli
