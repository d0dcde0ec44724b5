// fvv eval render SESSION --leave-out CAM: leave-one-out quality of the free-viewpoint video.
// The session is textured without camera CAM (no weight, no texture from it), the result is
// rendered from CAM's own calibrated viewpoint and compared with CAM's real image inside the
// actor's silhouette: PSNR and SSIM per frame, for the paper's equation (2), equation (1) and
// nearest-camera texturing in the same run, with a side-by-side picture.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/image.h"
#include "core/poses_io.h"
#include "core/session.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/silhouettes/silhouettes.h"
#include "processor/texture/compare.h"
#include "processor/texture/texture.h"
#include "viewer/fv_renderer.h"

namespace fvv::cli {
namespace {

namespace fs = std::filesystem;

struct EvalRenderArgs {
  std::string session;
  std::string leave_out;
  std::string weightings = "eq2,eq1,nearest";
  std::string poses;
  std::string masks = "silhouettes";
  std::string picture;
  double alpha = 5.0;
  int frames = 8;
  bool json = false;
  bool no_reclaim = false;
};

struct Scores {
  std::vector<double> psnr, ssim;
  cv::Mat picture_row;
};

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / static_cast<double>(v.size());
}

int run_eval_render(const EvalRenderArgs& a) {
  // The weightings, checked before the work (it takes minutes).
  std::vector<std::string> names;
  {
    std::stringstream ss(a.weightings);
    for (std::string w; std::getline(ss, w, ',');) {
      auto weighting = texture::parse_weighting(w);
      if (w.empty() || !weighting.ok()) {
        return report_error(make_error(ErrorCode::kInvalidArgument,
                                       "--weightings {}: {} (a comma-separated list of eq2, eq1, nearest)",
                                       quote(a.weightings), w.empty() ? "an empty name" : weighting.error().message));
      }
      names.push_back(w);
    }
    if (names.empty()) {
      return report_error(make_error(ErrorCode::kInvalidArgument,
                                     "--weightings is empty: name at least one of eq2, eq1, nearest"));
    }
  }
  auto session = Session::open(a.session);
  if (!session.ok()) return report_error(session.error().with_context("fvv eval render"));
  if (!session->info().find_camera(a.leave_out)) {
    return report_error(make_error(ErrorCode::kInvalidArgument, "--leave-out {}: no such camera "
                                   "(cameras: {})", a.leave_out, session->info().camera_ids()));
  }
  if (a.frames < 1) return report_error(make_error(ErrorCode::kInvalidArgument, "--frames must be >= 1"));
  const fs::path poses_path = a.poses.empty() ? session->folder() / "poses.jsonl" : fs::path(a.poses);
  auto poses = read_poses_jsonl(poses_path);
  if (!poses.ok()) {
    return report_error(poses.error().with_context("fvv eval render (run `fvv track` first, or --poses)"));
  }
  if (poses->empty()) return report_error(make_error(ErrorCode::kInvalidArgument, "{}: no poses", poses_path.string()));
  // Evenly spaced frames of the take, written as a poses file for the texture stage.
  const fs::path work = session->folder() / "eval" / ("render-" + a.leave_out);
  std::error_code ec;
  fs::create_directories(work, ec);
  if (ec) return report_error(make_error(ErrorCode::kIo, "{}: cannot create: {}", work.string(), ec.message()));
  const int n = std::min<int>(a.frames, static_cast<int>(poses->size()));
  {
    // From the parsed records (a blank or whitespace line in the file shifted raw lines).
    std::vector<PoseRecord> picked;
    const std::size_t m = poses->size();
    for (int i = 0; i < n; ++i) {
      picked.push_back((*poses)[static_cast<std::size_t>(i) * (m - 1) / std::max(1, n - 1 + (n == 1))]);
    }
    if (auto st = write_poses_jsonl(picked, work / "poses.jsonl"); !st.ok()) return report_error(st.error());
  }
  auto rig = read_calibration(session->calibration_json_path());
  if (!rig.ok()) return report_error(rig.error());
  auto cam = rig->get(a.leave_out);
  if (!cam.ok()) return report_error(cam.error());
  const Camera& view = **cam;
  const auto& g = view.color_gains();
  const auto gains = silhouettes::gain_tables({g[0], g[1], g[2]});
  auto take = session->open_log(a.leave_out, LogKind::kTake);
  if (!take.ok()) return report_error(take.error());
  // The left-out camera's silhouette to compare inside: the simulator's true mask when the
  // session has one (the actor's exact outline), else its extracted silhouette.
  std::unique_ptr<FrameLogReader> masks;
  const bool compare_truth =
      fs::exists(session->true_mask_path(a.leave_out));
  {
    auto m = texture::open_mask_log(*session, a.leave_out, compare_truth ? "truth" : "silhouettes");
    if (!m.ok()) return report_error(m.error().with_context("the left-out camera's silhouettes"));
    masks = std::move(*m);
  }
  for (const FrameLogReader* log : {take->get(), masks.get()}) {
    if (auto st = check_log_size(*log, view); !st.ok()) return report_error(st.error());
  }
  auto sub_poses = read_poses_jsonl(work / "poses.jsonl");
  if (!sub_poses.ok()) return report_error(sub_poses.error());

  nlohmann::ordered_json doc = {{"session", a.session}, {"left_out", a.leave_out}, {"frames", n},
                                {"alpha", a.alpha}, {"texture_masks", a.masks},
                                {"compared_inside", compare_truth ? "true silhouette" : "extracted silhouette"}};
  std::vector<cv::Mat> rows;
  std::fprintf(stderr, "fvv eval render: %s without %s, %d frames\n", a.session.c_str(),
               a.leave_out.c_str(), n);
  for (const std::string& name : names) {
    auto weighting = texture::parse_weighting(name);
    if (!weighting.ok()) return report_error(weighting.error());
    texture::Options o;
    o.weighting = *weighting;
    o.alpha = a.alpha;
    o.leave_out = a.leave_out;
    o.masks = a.masks;
    o.model_reclaims_shadow = !a.no_reclaim;
    o.poses = work / "poses.jsonl";
    o.shape = session->folder() / "shape.json";
    o.out = work / name;
    auto t = texture::texture_session(*session, o);
    if (!t.ok()) return report_error(t.error().with_context("fvv eval render"));
    auto r = viewer::FreeViewpointRenderer::open(o.out);
    if (!r.ok()) return report_error(r.error());
    viewer::RenderSettings settings;
    settings.floor = false;
    settings.samples = 1;  // the camera's own pixel grid, like the real image
    settings.background = {0, 0, 0};
    Scores s;
    for (int i = 0; i < n; ++i) {
      const PoseRecord& pr = (*sub_poses)[static_cast<std::size_t>(i)];
      if (auto st = (*r)->set_frame(i); !st.ok()) return report_error(st.error());
      auto rendered = (*r)->render(view, settings);
      if (!rendered.ok()) return report_error(rendered.error());
      auto ti = (*take)->find_by_trigger(pr.trigger);
      auto mi = masks->find_by_trigger(pr.trigger);
      if (!ti || !mi) {
        return report_error(make_error(ErrorCode::kNotFound, "camera {}: no frame or silhouette for "
                                       "trigger {}", a.leave_out, pr.trigger));
      }
      auto real_image = (*take)->read(*ti);
      if (!real_image.ok()) return report_error(real_image.error());
      Image rgb_image = *real_image;
      if (rgb_image.format != PixelFormat::kRgb8) {
        auto c = convert(rgb_image, PixelFormat::kRgb8);
        if (!c.ok()) return report_error(c.error());
        rgb_image = std::move(*c);
      }
      cv::Mat real = as_mat(rgb_image).clone();
      silhouettes::apply_gain_tables(gains, real);
      auto mask = masks->read_mask(*mi);
      if (!mask.ok()) return report_error(mask.error());
      cv::Mat m = mask->to_mat();
      cv::Mat ren = as_mat(*rendered).clone();
      // The silhouette's interior: its one-pixel boundary is a blend of actor and studio in the
      // real image, which no texture of the actor alone can reproduce. Both images are compared
      // with the studio blacked out, so SSIM's window sees the same thing at the edges.
      cv::Mat inner;
      cv::erode(m, inner, cv::getStructuringElement(cv::MORPH_RECT, {3, 3}));
      cv::Mat real_in = cv::Mat::zeros(real.size(), real.type()), ren_in = real_in.clone();
      real.copyTo(real_in, inner);
      ren.copyTo(ren_in, inner);
      s.psnr.push_back(texture::masked_psnr(real_in, ren_in, inner));
      s.ssim.push_back(texture::masked_ssim(real_in, ren_in, inner));
      if (i == n / 2) {
        // real | rendered | |difference| x 4, cropped around the actor.
        cv::Rect box = cv::boundingRect(m);
        box.x = std::max(0, box.x - 12);
        box.y = std::max(0, box.y - 12);
        box.width = std::min(m.cols - box.x, box.width + 24);
        box.height = std::min(m.rows - box.y, box.height + 24);
        cv::Mat masked_ren = cv::Mat::zeros(ren.size(), ren.type());
        ren.copyTo(masked_ren, m);
        cv::Mat diff;
        cv::absdiff(real, masked_ren, diff);
        diff.setTo(cv::Scalar::all(0), ~m);
        diff *= 4;
        std::vector<cv::Mat> tiles = {real(box).clone(), masked_ren(box).clone(), diff(box).clone()};
        cv::Mat row;
        cv::hconcat(tiles, row);
        cv::resize(row, row, {}, 3, 3, cv::INTER_NEAREST);
        cv::cvtColor(row, row, cv::COLOR_RGB2BGR);
        cv::putText(row, fmt::format("{}: real | rendered without {} | difference x4", name, a.leave_out),
                    {6, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {255, 255, 255}, 1, cv::LINE_AA);
        rows.push_back(row);
      }
    }
    std::fprintf(stderr, "  %-8s PSNR %6.2f dB (min %6.2f)  SSIM %.4f\n", name.c_str(), mean(s.psnr),
                 *std::min_element(s.psnr.begin(), s.psnr.end()), mean(s.ssim));
    doc["results"][name] = {{"psnr_db", mean(s.psnr)},
                            {"psnr_min_db", *std::min_element(s.psnr.begin(), s.psnr.end())},
                            {"ssim", mean(s.ssim)}, {"psnr_per_frame", s.psnr}, {"ssim_per_frame", s.ssim}};
  }
  if (!rows.empty()) {
    int w = 0;
    for (auto& r : rows) w = std::max(w, r.cols);
    for (auto& r : rows) {
      if (r.cols < w) cv::copyMakeBorder(r, r, 0, 0, 0, w - r.cols, cv::BORDER_CONSTANT);
    }
    cv::Mat pic;
    cv::vconcat(rows, pic);
    const std::string out = a.picture.empty() ? (work / "side_by_side.png").string() : a.picture;
    if (auto st = write_picture(out, pic); !st.ok()) return report_error(st.error());
    doc["picture"] = out;
    std::fprintf(stderr, "  side by side: %s\n", out.c_str());
  }
  if (a.json) print_json(doc);
  return 0;
}

void add_eval_render_command(CLI::App& app, int* exit_code) {
  CLI::App* eval = nullptr;
  try {
    eval = app.get_subcommand("eval");
  } catch (const CLI::OptionNotFound&) {
    eval = app.add_subcommand("eval", "Compare a stage's results with the simulator's truth/");
    eval->require_subcommand(1);
  }
  auto a = std::make_shared<EvalRenderArgs>();
  auto* cmd = eval->add_subcommand(
      "render", "Leave-one-out: texture without a camera, render from its viewpoint, compare with "
                "its real image inside the silhouette (PSNR, SSIM; eq. 2, eq. 1, nearest camera)");
  cmd->add_option("SESSION", a->session, "Session folder")->required();
  cmd->add_option("--leave-out", a->leave_out, "The camera left out of texturing")->required();
  cmd->add_option("--frames", a->frames, "Frames evaluated, evenly spaced over the take")
      ->capture_default_str();
  cmd->add_option("--weightings", a->weightings, "Weightings compared (eq2, eq1, nearest)")
      ->capture_default_str();
  cmd->add_option("--alpha", a->alpha, "Equation (2)'s exponent")->capture_default_str();
  cmd->add_option("--poses", a->poses, "Poses file (default SESSION/poses.jsonl)");
  cmd->add_flag("--no-reclaim", a->no_reclaim,
                "Texture with the silhouettes as they are (see fvv texture --no-reclaim)");
  cmd->add_option("--masks", a->masks, "Silhouettes the textures are cut with: silhouettes or truth "
                                       "(simulated sessions); the comparison is always inside the "
                                       "true silhouette when the session has one")->capture_default_str();
  cmd->add_option("--picture", a->picture, "Side-by-side PNG (default SESSION/eval/render-CAM/side_by_side.png)");
  cmd->add_flag("--json", a->json, "One JSON document on stdout");
  cmd->callback([a, exit_code] { *exit_code = run_eval_render(*a); });
}

}  // namespace

FVV_REGISTER_COMMAND(111, add_eval_render_command);

}  // namespace fvv::cli
