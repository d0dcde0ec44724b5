// fvv calibrate intrinsics|points|rig: camera calibration (processor/calib, docs/calibration.md).
//   intrinsics: one camera from chessboard or ChArUco images (Zhang or Tsai);
//   points:     one camera from 3-D/2-D correspondences in a CSV (Tsai or Zhang);
//   rig:        every camera of a session in one world frame from its calibration/ views.
// The camera(s) go to a calibration.json file; the quality report is a table on stderr and, with
// --json, one JSON document on stdout.
#include <glob.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/calibration_io.h"
#include "core/image.h"
#include "core/session.h"
#include "processor/calib/calibrate.h"
#include "processor/calib/chessboard.h"
#include "processor/calib/rig.h"
#include "processor/calib/rig_picture.h"
#include "processor/calib/target.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/process_state.h"

namespace fvv::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

struct CalibArgs {
  std::vector<std::string> images;  // files or glob patterns (the shell's expansion, or fvv's)
  std::string pattern, points, image_size, method = "zhang", out, id = "cam0";
  double reject_factor = 3.0;
  double max_rms = 5.0;
  int subpix = 11;
  bool no_k3 = false;
  double sx = 1.0;
  bool json = false;
};

Result<std::pair<int, int>> parse_image_size(const std::string& s) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(s.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X') ||
      w < 1 || h < 1 || w > 65535 || h > 65535) {
    return make_error(ErrorCode::kInvalidArgument,
                      "--image-size '{}': expected WIDTHxHEIGHT in pixels, e.g. 768x576", s);
  }
  return std::pair{w, h};
}

ordered_json report_json(const calib::CalibrationReport& r) {
  ordered_json j;
  j["method"] = std::string(calib::to_string(r.method));
  j["coplanar"] = r.coplanar;
  j["rms_px"] = r.rms_px;
  j["points"] = r.points;
  const Camera& cam = *r.camera;
  j["width"] = cam.width();
  j["height"] = cam.height();
  j["K"] = {{cam.intrinsics().fx, 0.0, cam.intrinsics().cx},
            {0.0, cam.intrinsics().fy, cam.intrinsics().cy},
            {0.0, 0.0, 1.0}};
  if (cam.distortion().model() == DistortionModel::kTsai) {
    j["distortion"] = {{"model", "tsai"}, {"kappa1", cam.distortion().kappa1()},
                       {"sx", cam.distortion().sx()}};
  } else {
    j["distortion"] = {{"model", "opencv"}, {"coeffs", cam.distortion().opencv_coeffs()}};
  }
  for (const auto& p : r.parameters) {
    j["parameters"].push_back({{"name", p.name}, {"value", p.value}, {"stddev", p.stddev}});
  }
  for (const auto& s : r.stages) j["stages"].push_back({{"name", s.name}, {"rms_px", s.rms_px}});
  j["views"] = ordered_json::array();
  for (const auto& v : r.views) {
    ordered_json e = {{"name", v.name}, {"points", v.points}, {"rms_px", v.rms_px},
                      {"max_px", v.max_px}, {"rejected", v.rejected}};
    if (v.rejected) e["reason"] = v.reason;
    j["views"].push_back(e);
  }
  j["seconds"] = r.seconds;
  return j;
}

void print_report(const calib::CalibrationReport& r) {
  const Camera& cam = *r.camera;
  std::fprintf(stderr, "  method %s (%s target), %d points in %zu views: RMS %.4f px (%.3f s)\n",
               std::string(calib::to_string(r.method)).c_str(), r.coplanar ? "planar" : "3-D",
               r.points, r.views.size(), r.rms_px, r.seconds);
  for (const auto& s : r.stages) std::fprintf(stderr, "    stage %-48s RMS %.4f px\n", s.name.c_str(), s.rms_px);
  std::fprintf(stderr, "  %-10s %16s %12s\n", "parameter", "value", "std. dev.");
  for (const auto& p : r.parameters) {
    std::fprintf(stderr, "  %-10s %16.8g %12.4g\n", p.name.c_str(), p.value, p.stddev);
  }
  std::fprintf(stderr, "  %-32s %7s %9s %9s  %s\n", "view", "points", "RMS px", "max px", "");
  for (const auto& v : r.views) {
    std::fprintf(stderr, "  %-32s %7d %9.4f %9.4f  %s\n", fs::path(v.name).filename().c_str(), v.points,
                 v.rms_px, v.max_px, v.rejected ? ("REJECTED: " + v.reason).c_str() : "");
  }
  (void)cam;
}

int finish_single(const CalibArgs& a, const Result<calib::CalibrationReport>& r) {
  if (!r.ok()) return report_error(r.error().with_context("fvv calibrate"));
  CameraRig rig;
  rig.cameras.push_back(*r->camera);
  if (auto st = write_calibration(rig, a.out); !st.ok()) return report_error(st.error());
  print_report(*r);
  std::fprintf(stderr, "  wrote %s\n", a.out.c_str());
  if (a.json) print_json(report_json(*r));
  return 0;
}

int run_intrinsics(const CalibArgs& a) {
  auto pattern = calib::parse_target(a.pattern);
  if (!pattern.ok()) return report_error(pattern.error().with_context("--pattern"));
  auto method = calib::parse_method(a.method);
  if (!method.ok()) return report_error(method.error().with_context("--method"));
  std::vector<std::string> files;
  for (const std::string& pattern_or_file : a.images) {
    std::error_code ec;
    if (std::filesystem::is_regular_file(pattern_or_file, ec)) {  // as named ("img[1].png" too)
      files.push_back(pattern_or_file);
      continue;
    }
    glob_t g{};
    const int rc = ::glob(pattern_or_file.c_str(), 0, nullptr, &g);
    std::size_t matched = 0;
    for (size_t i = 0; rc == 0 && i < g.gl_pathc; ++i, ++matched) files.emplace_back(g.gl_pathv[i]);
    globfree(&g);
    if (matched == 0) {
      return report_error(make_error(ErrorCode::kNotFound, "--images '{}': no file matches", pattern_or_file));
    }
  }
  std::sort(files.begin(), files.end());
  files.erase(std::unique(files.begin(), files.end()), files.end());
  calib::DetectOptions detect;
  detect.subpix_half_window = a.subpix;
  calib::CalibrateOptions o;
  o.method = *method;
  o.camera_id = a.id;
  o.reject_factor = a.reject_factor;
  o.max_rms_px = a.max_rms;
  o.zhang_k3 = !a.no_k3;
  o.tsai_sx = a.sx;
  return finish_single(a, calib::calibrate_intrinsics(files, *pattern, detect, o));
}

int run_points(const CalibArgs& a) {
  auto size = parse_image_size(a.image_size);
  if (!size.ok()) return report_error(size.error());
  auto method = calib::parse_method(a.method);
  if (!method.ok()) return report_error(method.error().with_context("--method"));
  auto view = calib::read_points_csv(a.points);
  if (!view.ok()) return report_error(view.error());
  calib::CalibrateOptions o;
  o.method = *method;
  o.width = size->first;
  o.height = size->second;
  o.camera_id = a.id;
  o.reject_factor = 0;  // one view: nothing to reject
  o.max_rms_px = a.max_rms;
  o.zhang_k3 = !a.no_k3;
  o.tsai_sx = a.sx;
  return finish_single(a, calib::calibrate_camera({*view}, o));
}

void add_common(CLI::App* c, CalibArgs* a) {
  c->add_option("--method", a->method, "zhang (OpenCV) or tsai")
      ->check(CLI::IsMember({"zhang", "tsai"}))->capture_default_str();
  c->add_option("--out", a->out, "calibration.json to write (one camera)")->required();
  c->add_option("--id", a->id, "Camera id in the file")->capture_default_str();
  c->add_flag("--no-k3", a->no_k3, "Zhang: fix k3 = 0");
  c->add_option("--sx", a->sx, "Tsai: horizontal scale factor where one planar view cannot determine it")
      ->capture_default_str();
  c->add_option("--max-rms", a->max_rms,
                "Refuse a fit whose RMS reprojection error is above this many pixels (0: accept any)")
      ->check(kNonNegative)->capture_default_str();
  c->add_flag("--json", a->json, "Print the quality report as JSON on stdout");
}

struct RigArgs {
  std::string session, out, board = "chessboard:7x5:130", floor_board = "chessboard:7x5:250";
  double floor_thickness_mm = 1.0;
  int floor_frame = -1, white_frame = -1, hold_out = 5;
  bool k3 = false, json = false, no_picture = false;
};

ordered_json rig_report_json(const calib::RigCalibrationReport& r, const std::string& out) {
  ordered_json j;
  j["calibration"] = out;
  j["rms_px"] = r.rms_px;
  j["floor_frame"] = r.floor_frame;
  j["white_frame"] = r.white_frame;
  j["boards_used"] = r.boards_used;
  j["board_scale_ratio"] = r.board_scale_ratio;
  j["iterations"] = r.iterations;
  j["detect_seconds"] = r.detect_seconds;
  j["seconds"] = r.seconds;
  for (size_t c = 0; c < r.cameras.size(); ++c) {
    const auto& cr = r.cameras[c];
    const Camera& cam = r.rig.cameras[c];
    ordered_json e = {{"id", cr.id},
                      {"views_found", cr.views_found},
                      {"views_used", cr.views_used},
                      {"corners", cr.corners},
                      {"rms_px", cr.rms_px},
                      {"worst_view_rms_px", cr.max_px},
                      {"zhang_rms_px", cr.zhang_rms_px},
                      {"center", {cam.center().x(), cam.center().y(), cam.center().z()}},
                      {"sd", {{"fx", cr.sd_fx}, {"fy", cr.sd_fy}, {"cx", cr.sd_cx}, {"cy", cr.sd_cy},
                              {"rotation_deg", cr.sd_rotation_deg}, {"translation_mm", cr.sd_translation_mm}}},
                      {"white_linear_rgb", {cr.white_linear_rgb.x(), cr.white_linear_rgb.y(), cr.white_linear_rgb.z()}},
                      {"white_samples", cr.white_samples},
                      {"color_gains", {cam.color_gains().x(), cam.color_gains().y(), cam.color_gains().z()}}};
    e["rejected"] = ordered_json::array();
    for (const auto& x : cr.rejected) e["rejected"].push_back({{"frame", x.frame}, {"reason", x.reason}});
    j["cameras"].push_back(e);
  }
  j["held_out"] = {{"corners", r.held_out.size()}, {"rms_mm", r.held_out_rms_mm}, {"max_mm", r.held_out_max_mm}};
  j["held_out"]["points"] = ordered_json::array();
  for (const auto& h : r.held_out) {
    j["held_out"]["points"].push_back({{"frame", h.frame}, {"i", h.i}, {"j", h.j}, {"cameras", h.cameras},
                                       {"xyz", {h.triangulated.x(), h.triangulated.y(), h.triangulated.z()}},
                                       {"error_mm", h.error_mm}});
  }
  return j;
}

int run_rig(const RigArgs& a) {
  calib::RigCalibrationOptions o;
  auto board = calib::parse_pattern(a.board);
  if (!board.ok()) return report_error(board.error().with_context("--board"));
  auto floor = calib::parse_pattern(a.floor_board);
  if (!floor.ok()) return report_error(floor.error().with_context("--floor-board"));
  if (floor->cols != board->cols || floor->rows != board->rows) {
    return report_error(make_error(ErrorCode::kInvalidArgument,
                                   "--floor-board {}x{} and --board {}x{}: the floor board must have "
                                   "the held board's pattern (one detector finds both)",
                                   floor->cols, floor->rows, board->cols, board->rows));
  }
  o.board = *board;
  o.floor_board = *floor;
  o.floor_thickness_m = a.floor_thickness_mm / 1000.0;
  o.floor_frame = a.floor_frame;
  o.white_frame = a.white_frame;
  o.hold_out_every = a.hold_out;
  o.k3 = a.k3;
  auto session = Session::open(a.session);
  if (!session.ok()) return report_error(session.error().with_context("fvv calibrate rig"));
  const fs::path out = a.out.empty() ? session->calibration_json_path() : fs::path(a.out);
  // The same file however it is named (also before it exists).
  std::error_code same_ec;
  const bool own = a.out.empty() || fs::weakly_canonical(fs::absolute(out), same_ec) ==
                                        fs::weakly_canonical(fs::absolute(session->calibration_json_path()), same_ec);
  const HandRunRecord record(session->folder(), "calibrate", "fvv calibrate rig",
                             own ? HandRun::kRecord : HandRun::kElsewhere);
  if (record.busy()) return report_error(record.busy_error());
  ProgressBar bar("detecting the board", "frames");
  auto r = calib::calibrate_rig(*session, o, [&](int done, int total) {
    bar.update(static_cast<std::size_t>(done), static_cast<std::size_t>(total));
  });
  bar.finish();
  if (!r.ok()) return report_error(r.error().with_context("fvv calibrate rig"));
  // A simulated session's calibration.json is the ground truth: keep a copy in truth/ before
  // it is replaced (the simulator writes truth/calibration.json itself since this command exists).
  const fs::path truth_copy = session->truth_folder() / "calibration.json";
  std::error_code ec;
  if (out == session->calibration_json_path() && fs::is_directory(session->truth_folder()) &&
      !fs::exists(truth_copy) && fs::exists(out)) {
    fs::copy_file(out, truth_copy, ec);
    if (ec) {
      return report_error(make_error(ErrorCode::kIo, "{}: cannot keep the simulator's truth: {}",
                                     truth_copy.string(), ec.message()));
    }
    std::fprintf(stderr, "  kept the simulator's true calibration as %s\n", truth_copy.c_str());
  }
  // The calibration it replaces is kept beside it (one typo in --board, a take of the targets
  // gone wrong: the studio's last good calibration is not lost).
  if (fs::is_regular_file(out, ec)) {
    const fs::path prev = out.string() + ".prev";
    fs::copy_file(out, prev, fs::copy_options::overwrite_existing, ec);
    if (ec) {
      return report_error(make_error(ErrorCode::kIo, "{}: cannot keep the calibration it replaces: {}",
                                     prev.string(), ec.message()));
    }
    std::fprintf(stderr, "  kept the calibration it replaces as %s\n", prev.c_str());
  }
  if (auto st = write_calibration(r->rig, out); !st.ok()) return report_error(st.error());
  std::fprintf(stderr, "  %d cameras, %d held-board frames + the floor board (frame %d), %d iterations: "
               "RMS %.3f px (detection %.1f s, total %.1f s)\n",
               static_cast<int>(r->cameras.size()), r->boards_used, r->floor_frame, r->iterations,
               r->rms_px, r->detect_seconds, r->seconds);
  std::fprintf(stderr, "  %-8s %5s %5s %8s %8s %9s %9s %8s  %-22s %s\n", "camera", "found", "used",
               "RMS px", "worst", "sd fx px", "sd t mm", "sd R deg", "colour gains", "rejected");
  for (size_t c = 0; c < r->cameras.size(); ++c) {
    const auto& cr = r->cameras[c];
    const auto& g = r->rig.cameras[c].color_gains();
    std::string rej;
    for (const auto& x : cr.rejected) rej += fmt::format("{}frame {}: {}", rej.empty() ? "" : "; ", x.frame, x.reason);
    std::fprintf(stderr, "  %-8s %5d %5d %8.3f %8.3f %9.3f %9.2f %8.4f  %6.3f %6.3f %6.3f   %s\n", cr.id.c_str(),
                 cr.views_found, cr.views_used, cr.rms_px, cr.max_px, cr.sd_fx, cr.sd_translation_mm,
                 cr.sd_rotation_deg, g.x(), g.y(), g.z(), rej.c_str());
  }
  std::fprintf(stderr, "  held-out corners: %zu, triangulation error RMS %.2f mm, max %.2f mm\n",
               r->held_out.size(), r->held_out_rms_mm, r->held_out_max_mm);
  if (r->board_scale_ratio > 0) {
    std::fprintf(stderr, "  the held and floor boards agree on the scale within %.2f %%\n",
                 100 * std::abs(r->board_scale_ratio - 1));
  }
  if (r->white_frame < 0) {
    std::fprintf(stderr, "  warning: no usable view of the white column: every camera's colour gains "
                 "left at 1 (--white-frame picks the frame)\n");
  } else {
    std::string without;
    for (const auto& cr : r->cameras) {
      if (cr.white_samples == 0) without += (without.empty() ? "" : ", ") + cr.id;
    }
    if (!without.empty()) {
      std::fprintf(stderr, "  warning: %s saw too little of the white column in frame %d: colour gains "
                   "left at 1 there (the other cameras' are fitted)\n", without.c_str(), r->white_frame);
    }
  }
  std::fprintf(stderr, "  wrote %s\n", out.c_str());
  // The check picture beside it: calibration.json -> calibration_check.png, rig.json ->
  // rig_check.png. A failure to draw it does not undo the calibration.
  const fs::path picture = out.parent_path() / (out.stem().string() + "_check.png");
  bool pictured = false;
  if (!a.no_picture) {
    auto sheet = calib::rig_calibration_picture(*session, *r);
    const Status st = sheet.ok() ? write_picture(picture, *sheet) : Status(sheet.error());
    if (st.ok()) {
      pictured = true;
      std::fprintf(stderr, "  wrote %s (look at it: the red crosses on the green rings, the grid on the floor)\n",
                   picture.c_str());
    } else {
      std::fprintf(stderr, "fvv calibrate rig: warning: no check picture: %s\n", st.error().message.c_str());
    }
  }
  if (!pictured) {
    std::error_code rm_ec;
    fs::remove(picture, rm_ec);  // the one there would show the calibration before this one
  }
  if (a.json) {
    auto doc = rig_report_json(*r, out.string());
    if (pictured) doc["picture"] = picture.string();
    print_json(doc);
  }
  record.done();
  return 0;
}

void add_calibrate_rig_command(CLI::App* cal, int* exit_code) {
  auto a = std::make_shared<RigArgs>();
  auto* rig = cal->add_subcommand("rig", "Every camera of a session in one world frame -> calibration.json");
  rig->add_option("SESSION", a->session, "Session folder")->required();
  rig->add_option("--out", a->out, "File to write (default SESSION/calibration.json)");
  rig->add_option("--board", a->board, "The held board, chessboard:COLSxROWS:SQUARE_MM (inner corners)")
      ->capture_default_str();
  rig->add_option("--floor-board", a->floor_board, "The floor board (same pattern, larger squares)")
      ->capture_default_str();
  rig->add_option("--floor-thickness-mm", a->floor_thickness_mm, "The floor board's face above the floor")
      ->capture_default_str();
  rig->add_option("--floor-frame", a->floor_frame,
                  "Calibration frame of the floor board (default: the last one with a board)");
  rig->add_option("--white-frame", a->white_frame,
                  "Calibration frame of the white column (default: the frame after the floor board)");
  rig->add_option("--hold-out", a->hold_out, "Hold out every n-th corner for the triangulation check (0: none)")
      ->capture_default_str();
  rig->add_flag("--k3", a->k3, "Estimate k3 too (default: fixed at 0)");
  rig->add_flag("--json", a->json, "Print the report as JSON on stdout");
  rig->add_flag("--no-picture", a->no_picture,
                "Do not write the check picture (OUT without .json + _check.png: SESSION/calibration_check.png)");
  rig->callback([a, exit_code] { *exit_code = run_rig(*a); });
}

void add_calibrate_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<CalibArgs>();
  auto* cal = app.add_subcommand("calibrate", "Camera calibration (Tsai or OpenCV/Zhang), one world frame");
  cal->require_subcommand(1);
  auto* intr = cal->add_subcommand("intrinsics", "One camera from chessboard or ChArUco images");
  intr->add_option("--images", a->images, "Image files or glob patterns ('imgs/*.png', quoted or not)")->required();
  intr->add_option("--pattern", a->pattern,
                   "chessboard:COLSxROWS:SQUARE_MM (inner corners) or "
                   "charuco:SQUARESxSQUARES:SQUARE_MM:MARKER_MM[:DICT] (squares; DICT an OpenCV "
                   "predefined dictionary, default DICT_5X5_100)")
      ->required();
  intr->add_option("--reject-factor", a->reject_factor,
                   "Reject views with RMS above this many times the median (0: keep all)")
      ->capture_default_str();
  intr->add_option("--subpix-window", a->subpix,
                   "Chessboard: cornerSubPix half window in pixels (0: from the board's size in the image; "
                   "ChArUco corners always size their windows from the markers; at most 50: one "
                   "wider than the corner spacing pulls corners onto their neighbours, which "
                   "--max-rms then refuses)")
      ->check(CLI::Range(0, 50))->capture_default_str();
  add_common(intr, a.get());
  intr->callback([a, exit_code] { *exit_code = run_intrinsics(*a); });

  auto* pts = cal->add_subcommand("points", "One camera from 3-D/2-D correspondences (CSV X,Y,Z,u,v in mm, px)");
  pts->add_option("--points", a->points, "CSV file, one X,Y,Z,u,v per line, # comments")->required();
  pts->add_option("--image-size", a->image_size, "WIDTHxHEIGHT in pixels")->required();
  add_common(pts, a.get());
  pts->callback([a, exit_code] { *exit_code = run_points(*a); });

  add_calibrate_rig_command(cal, exit_code);
}

}  // namespace
FVV_REGISTER_COMMAND(70, add_calibrate_command);
}  // namespace fvv::cli
