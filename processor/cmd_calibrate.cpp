// fvv calibrate intrinsics|points|rig: camera calibration (processor/calib, docs/calibration.md).
//   intrinsics: one camera from chessboard images (Zhang or Tsai);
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

#include <opencv2/imgcodecs.hpp>

#include "core/calibration_io.h"
#include "processor/calib/calibrate.h"
#include "processor/calib/chessboard.h"
// RIG_INCLUDE
#include "processor/cli_util.h"
#include "processor/commands.h"

namespace fvv::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

struct CalibArgs {
  std::string images, pattern, points, image_size, method = "zhang", out, id = "cam0";
  double reject_factor = 3.0;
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
  auto pattern = calib::parse_pattern(a.pattern);
  if (!pattern.ok()) return report_error(pattern.error());
  auto method = calib::parse_method(a.method);
  if (!method.ok()) return report_error(method.error().with_context("--method"));
  glob_t g{};
  const int rc = ::glob(a.images.c_str(), 0, nullptr, &g);
  std::vector<std::string> files;
  for (size_t i = 0; rc == 0 && i < g.gl_pathc; ++i) files.emplace_back(g.gl_pathv[i]);
  globfree(&g);
  std::sort(files.begin(), files.end());
  if (files.empty()) {
    return report_error(make_error(ErrorCode::kNotFound,
                                   "--images '{}': no file matches (quote the pattern so that the "
                                   "shell does not expand it)", a.images));
  }
  calib::DetectOptions detect;
  detect.subpix_half_window = a.subpix;
  std::vector<calib::PointView> views;
  std::vector<std::string> not_found;
  int width = 0, height = 0;
  const auto object = calib::chessboard_object_points(*pattern);
  for (const auto& f : files) {
    cv::Mat grey = cv::imread(f, cv::IMREAD_GRAYSCALE);
    if (grey.empty()) {
      return report_error(make_error(ErrorCode::kParse, "{}: not an image OpenCV can read", f));
    }
    if (width == 0) {
      width = grey.cols;
      height = grey.rows;
    } else if (grey.cols != width || grey.rows != height) {
      return report_error(make_error(ErrorCode::kInvalidArgument,
                                     "{}: image size {}x{} differs from {}x{} of {}: one camera, one size",
                                     f, grey.cols, grey.rows, width, height, files.front()));
    }
    auto corners = calib::find_chessboard(grey, *pattern, detect);
    if (!corners) {
      not_found.push_back(f);
      continue;
    }
    views.push_back({f, object, *corners});
  }
  if (views.empty()) {
    return report_error(make_error(
        ErrorCode::kNotFound,
        "the {}x{} chessboard was never found in {} images (COLSxROWS counts inner corners; check "
        "the pattern and the focus)", pattern->cols, pattern->rows, files.size()));
  }
  const size_t need = *method == calib::Method::kZhang ? 3 : 1;
  if (views.size() < need) {
    return report_error(make_error(ErrorCode::kInvalidArgument,
                                   "too few views: the chessboard was found in {} of {} images; {} needs "
                                   "at least {}", views.size(), files.size(), a.method, need));
  }
  calib::CalibrateOptions o;
  o.method = *method;
  o.width = width;
  o.height = height;
  o.camera_id = a.id;
  o.reject_factor = a.reject_factor;
  o.zhang_k3 = !a.no_k3;
  o.tsai_sx = a.sx;
  auto r = calib::calibrate_camera(views, o);
  if (r.ok()) {
    for (const auto& f : not_found) {
      r->views.push_back({f, 0, 0, 0, true, "chessboard not found", {}, {}});
    }
  }
  return finish_single(a, r);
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
  c->add_flag("--json", a->json, "Print the quality report as JSON on stdout");
}

void add_calibrate_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<CalibArgs>();
  auto* cal = app.add_subcommand("calibrate", "Camera calibration (Tsai or OpenCV/Zhang), one world frame");
  cal->require_subcommand(1);
  auto* intr = cal->add_subcommand("intrinsics", "One camera from chessboard images");
  intr->add_option("--images", a->images, "Image files, a glob pattern (quote it)")->required();
  intr->add_option("--pattern", a->pattern, "chessboard:COLSxROWS:SQUARE_MM (inner corners)")->required();
  intr->add_option("--reject-factor", a->reject_factor,
                   "Reject views with RMS above this many times the median (0: keep all)")
      ->capture_default_str();
  intr->add_option("--subpix-window", a->subpix,
                   "cornerSubPix half window in pixels (0: from the board's size in the image)")
      ->capture_default_str();
  add_common(intr, a.get());
  intr->callback([a, exit_code] { *exit_code = run_intrinsics(*a); });

  auto* pts = cal->add_subcommand("points", "One camera from 3-D/2-D correspondences (CSV X,Y,Z,u,v in mm, px)");
  pts->add_option("--points", a->points, "CSV file, one X,Y,Z,u,v per line, # comments")->required();
  pts->add_option("--image-size", a->image_size, "WIDTHxHEIGHT in pixels")->required();
  add_common(pts, a.get());
  pts->callback([a, exit_code] { *exit_code = run_points(*a); });

  // RIG_CMD
}

}  // namespace
FVV_REGISTER_COMMAND(70, add_calibrate_command);
}  // namespace fvv::cli
