#include "processor/calib/calibrate.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <sstream>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>

#include "core/identifier.h"
#include "processor/calib/tsai.h"

namespace fvv::calib {
namespace {

Eigen::Matrix3d rotation_from_rvec(const cv::Mat& rvec) {
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix3d out;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out(r, c) = R.at<double>(r, c);
  }
  return out;
}

// The direct linear transform: P (3x4) from >= 6 non-coplanar correspondences, decomposed into
// K. The initial guess OpenCV's calibrateCamera needs for a non-planar target.
Result<cv::Mat> dlt_camera_matrix(const PointView& v) {
  const int n = static_cast<int>(v.object.size());
  Eigen::MatrixXd A(2 * n, 12);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector4d X(v.object[i].x(), v.object[i].y(), v.object[i].z(), 1.0);
    const double u = v.image[i].x(), w = v.image[i].y();
    A.row(2 * i) << X.transpose(), Eigen::RowVector4d::Zero(), -u * X.transpose();
    A.row(2 * i + 1) << Eigen::RowVector4d::Zero(), X.transpose(), -w * X.transpose();
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::VectorXd p = svd.matrixV().col(11);
  cv::Mat P(3, 4, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) P.at<double>(r, c) = p(4 * r + c);
  }
  cv::Mat K, R, t;
  try {
    cv::decomposeProjectionMatrix(P, K, R, t);
  } catch (const cv::Exception& e) {
    return make_error(ErrorCode::kInternal, "view '{}': DLT: {}", v.name, e.what());
  }
  K /= K.at<double>(2, 2);
  if (K.at<double>(0, 0) < 0) K.col(0) *= -1;
  if (K.at<double>(1, 1) < 0) K.col(1) *= -1;
  K.at<double>(0, 1) = 0;
  return K;
}

struct ZhangOut {
  Intrinsics K;
  std::array<double, 5> dist{};
  std::vector<Eigen::Matrix3d> R;
  std::vector<Eigen::Vector3d> t;
  std::vector<ParameterEstimate> params;
};

Result<ZhangOut> zhang(const std::vector<PointView>& views, const CalibrateOptions& o,
                       bool coplanar) {
  std::vector<std::vector<cv::Point3f>> obj(views.size());
  std::vector<std::vector<cv::Point2f>> img(views.size());
  std::vector<PlaneFrame> planes(views.size());
  for (size_t i = 0; i < views.size(); ++i) {
    // Planar views go to their plane's z = 0 frame (OpenCV's initialization needs that).
    if (coplanar) {
      FVV_ASSIGN_OR_RETURN(planes[i], fit_plane_frame(views[i].object));
    }
    for (size_t k = 0; k < views[i].object.size(); ++k) {
      const Eigen::Vector3d p = planes[i].R.transpose() * (views[i].object[k] - planes[i].origin);
      obj[i].emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()),
                          static_cast<float>(coplanar ? 0.0 : p.z()));
      img[i].emplace_back(static_cast<float>(views[i].image[k].x()),
                          static_cast<float>(views[i].image[k].y()));
    }
  }
  int flags = (o.zhang_k3 ? 0 : cv::CALIB_FIX_K3) | (o.zhang_tangential ? 0 : cv::CALIB_ZERO_TANGENT_DIST);
  cv::Mat K = cv::Mat::eye(3, 3, CV_64F);
  if (!coplanar) {
    FVV_ASSIGN_OR_RETURN(K, dlt_camera_matrix(views[0]));
    flags |= cv::CALIB_USE_INTRINSIC_GUESS;
  }
  cv::Mat dist, sd_intr, sd_extr, per_view;
  std::vector<cv::Mat> rvecs, tvecs;
  try {
    cv::calibrateCamera(obj, img, cv::Size(o.width, o.height), K, dist, rvecs, tvecs, sd_intr,
                        sd_extr, per_view, flags);
  } catch (const cv::Exception& e) {
    return make_error(ErrorCode::kInternal, "cv::calibrateCamera: {}", e.what());
  }
  ZhangOut out;
  out.K = {K.at<double>(0, 0), K.at<double>(1, 1), K.at<double>(0, 2), K.at<double>(1, 2)};
  for (int k = 0; k < 5; ++k) out.dist[k] = dist.at<double>(k);
  for (size_t i = 0; i < views.size(); ++i) {
    const Eigen::Matrix3d Rp = rotation_from_rvec(rvecs[i]);
    const Eigen::Vector3d tp(tvecs[i].at<double>(0), tvecs[i].at<double>(1), tvecs[i].at<double>(2));
    // cam_from_target = cam_from_plane * plane_from_target.
    out.R.push_back(Rp * planes[i].R.transpose());
    out.t.push_back(tp - Rp * planes[i].R.transpose() * planes[i].origin);
  }
  const char* names[] = {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"};
  const double values[] = {out.K.fx, out.K.fy, out.K.cx, out.K.cy, out.dist[0],
                           out.dist[1], out.dist[2], out.dist[3], out.dist[4]};
  for (int k = 0; k < 9; ++k) {
    out.params.push_back({names[k], values[k], sd_intr.empty() ? 0.0 : sd_intr.at<double>(k)});
  }
  return out;
}

struct Fit {
  std::optional<Camera> camera;
  std::vector<Eigen::Matrix3d> R;
  std::vector<Eigen::Vector3d> t;
  std::vector<ParameterEstimate> params;
  std::vector<StageReport> stages;
};

Result<Fit> fit(const std::vector<PointView>& views, const CalibrateOptions& o, bool coplanar) {
  Fit out;
  Intrinsics K;
  Distortion dist;
  if (o.method == Method::kZhang) {
    FVV_ASSIGN_OR_RETURN(ZhangOut z, zhang(views, o, coplanar));
    K = z.K;
    FVV_ASSIGN_OR_RETURN(dist, Distortion::opencv(z.dist));
    out.R = std::move(z.R);
    out.t = std::move(z.t);
    out.params = std::move(z.params);
  } else {
    FVV_ASSIGN_OR_RETURN(TsaiResult r, tsai_calibrate(views, o.width, o.height, o.tsai_sx));
    K = {r.sx * r.f, r.f, r.cx, r.cy};
    FVV_ASSIGN_OR_RETURN(dist, Distortion::tsai(r.kappa1, r.sx));
    for (const auto& p : r.poses) {
      out.R.push_back(p.R);
      out.t.push_back(p.t);
    }
    out.params = {{"f", r.f, r.sd_f},   {"fx", K.fx, r.sd_fx}, {"fy", K.fy, r.sd_f},
                  {"sx", r.sx, r.sd_sx}, {"cx", r.cx, r.sd_cx}, {"cy", r.cy, r.sd_cy},
                  {"kappa1", r.kappa1, r.sd_kappa1}};
    out.stages = std::move(r.stages);
  }
  auto camera = Camera::create(o.camera_id, o.width, o.height, K, dist, out.R[0], out.t[0]);
  if (!camera.ok()) {  // a fit no lens gives (e.g. points of mixed-up views)
    return make_error(ErrorCode::kOutOfRange,
                      "the fit is no camera that can exist ({}): the points do not fit one camera (a "
                      "wrong pattern size, mixed-up or mirrored coordinates)",
                      camera.error().message);
  }
  out.camera = std::move(*camera);
  return out;
}

}  // namespace

std::string_view to_string(Method method) { return method == Method::kZhang ? "zhang" : "tsai"; }

Result<Method> parse_method(std::string_view name) {
  if (name == "zhang") return Method::kZhang;
  if (name == "tsai") return Method::kTsai;
  return make_error(ErrorCode::kInvalidArgument, "unknown method '{}' (use zhang or tsai)", name);
}

Status CalibrateOptions::check() const {
  if (width < 1 || width > 65535 || height < 1 || height > 65535) {
    return make_error(ErrorCode::kInvalidArgument, "image size {}x{}: must be 1..65535 each", width,
                      height);
  }
  FVV_TRY(check_identifier("camera id", camera_id));
  if (!(reject_factor == 0 || reject_factor >= 1) || !(reject_min_px >= 0)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "reject factor {} / minimum {} px: the factor must be 0 (off) or >= 1",
                      reject_factor, reject_min_px);
  }
  if (!(tsai_sx > 0) || !std::isfinite(tsai_sx)) {
    return make_error(ErrorCode::kInvalidArgument, "sx {}: must be positive", tsai_sx);
  }
  return {};
}

void view_reprojection(const Camera& camera, const Eigen::Matrix3d& R, const Eigen::Vector3d& t,
                       const PointView& view, double* rms_px, double* max_px, int* behind) {
  auto posed = camera;
  double sum = 0, mx = 0;
  if (behind) *behind = 0;
  if (!posed.set_pose(R, t).ok()) {
    *rms_px = *max_px = 1e3;
    if (behind) *behind = static_cast<int>(view.object.size());
    return;
  }
  for (size_t k = 0; k < view.object.size(); ++k) {
    const auto p = posed.project(view.object[k]);
    if (!p && behind) ++*behind;
    const double e = p ? (*p - view.image[k]).norm() : 1e3;
    sum += e * e;
    mx = std::max(mx, e);
  }
  *rms_px = view.object.empty() ? 0.0 : std::sqrt(sum / view.object.size());
  *max_px = mx;
}

Result<CalibrationReport> calibrate_camera(const std::vector<PointView>& views,
                                           const CalibrateOptions& o) {
  const auto start = std::chrono::steady_clock::now();
  FVV_TRY(o.check());
  if (views.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "too few views: none (need at least 1)");
  }
  bool coplanar = true;
  for (const auto& v : views) {
    if (v.object.size() != v.image.size()) {
      return make_error(ErrorCode::kInvalidArgument, "view '{}': {} object points but {} image points",
                        v.name, v.object.size(), v.image.size());
    }
    if (v.object.size() < 6) {
      return make_error(ErrorCode::kInvalidArgument,
                        "view '{}': degenerate point set: {} points (need at least 6)", v.name,
                        v.object.size());
    }
    for (size_t k = 0; k < v.object.size(); ++k) {
      if (!v.object[k].allFinite() || !v.image[k].allFinite()) {
        return make_error(ErrorCode::kInvalidArgument, "view '{}': point {} is not finite", v.name, k);
      }
      const auto& p = v.image[k];
      if (p.x() < -0.5 || p.y() < -0.5 || p.x() >= o.width - 0.5 || p.y() >= o.height - 0.5) {
        return make_error(ErrorCode::kInvalidArgument,
                          "view '{}': point {} at ({:.2f}, {:.2f}) px lies outside the {}x{} image "
                          "(wrong --image-size?)",
                          v.name, k, p.x(), p.y(), o.width, o.height);
      }
    }
    FVV_ASSIGN_OR_RETURN(PlaneFrame plane, fit_plane_frame(v.object));
    coplanar &= plane.coplanar;
  }
  if (o.method == Method::kZhang && coplanar && views.size() < 2) {
    return make_error(ErrorCode::kInvalidArgument,
                      "too few views: Zhang's method needs at least 2 views of a planar target (got 1); "
                      "use --method tsai or add views");
  }
  CalibrationReport report;
  report.method = o.method;
  report.coplanar = coplanar;
  report.views.resize(views.size());
  for (size_t i = 0; i < views.size(); ++i) {
    report.views[i].name = views[i].name;
    report.views[i].points = static_cast<int>(views[i].object.size());
  }

  // Tsai with several views: a view whose linear stage fails (a board parallel to the image
  // plane) is rejected with the reason rather than failing the whole calibration.
  std::vector<size_t> kept;
  for (size_t i = 0; i < views.size(); ++i) {
    if (o.method == Method::kTsai && views.size() > 1) {
      auto lin = tsai_linear(views[i], 0.5 * (o.width - 1), 0.5 * (o.height - 1), o.tsai_sx);
      if (!lin.ok()) {
        report.views[i].rejected = true;
        report.views[i].reason = "linear stage failed: " + lin.error().message;
        continue;
      }
    }
    kept.push_back(i);
  }
  if (kept.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "too few views: the linear stage failed on every view");
  }

  auto run = [&](const std::vector<size_t>& use) -> Result<Fit> {
    std::vector<PointView> sub;
    for (size_t i : use) sub.push_back(views[i]);
    return fit(sub, o, coplanar);
  };
  FVV_ASSIGN_OR_RETURN(Fit result, run(kept));
  auto score = [&](const Fit& r, const std::vector<size_t>& use) {
    for (size_t k = 0; k < use.size(); ++k) {
      ViewQuality& q = report.views[use[k]];
      view_reprojection(*r.camera, r.R[k], r.t[k], views[use[k]], &q.rms_px, &q.max_px, &q.behind);
      q.R = r.R[k];
      q.t = r.t[k];
    }
  };
  score(result, kept);
  const size_t min_views = (o.method == Method::kZhang && coplanar) ? 2 : 1;
  if (o.reject_factor > 0 && kept.size() > min_views) {
    std::vector<double> rms;
    for (size_t i : kept) rms.push_back(report.views[i].rms_px);
    std::nth_element(rms.begin(), rms.begin() + rms.size() / 2, rms.end());
    const double median = rms[rms.size() / 2];
    const double limit = std::max(o.reject_factor * median, o.reject_min_px);
    std::vector<size_t> good;
    for (size_t i : kept) {
      if (report.views[i].rms_px > limit) {
        report.views[i].rejected = true;
        report.views[i].reason = fmt::format("outlier: RMS {:.3f} px > {:.3f} px ({} x the median {:.3f} px)",
                                             report.views[i].rms_px, limit, o.reject_factor, median);
      } else {
        good.push_back(i);
      }
    }
    if (good.size() < kept.size() && good.size() >= min_views) {
      FVV_ASSIGN_OR_RETURN(result, run(good));
      kept = good;
      score(result, kept);
    } else {
      for (size_t i : kept) {
        report.views[i].rejected = false;
        report.views[i].reason.clear();
      }
    }
  }
  double sum = 0;
  int n = 0;
  for (size_t i : kept) {
    sum += report.views[i].rms_px * report.views[i].rms_px * report.views[i].points;
    n += report.views[i].points;
  }
  report.rms_px = std::sqrt(sum / std::max(n, 1));
  report.points = n;
  for (size_t i : kept) {
    if (report.views[i].behind > 0) {
      return make_error(ErrorCode::kInvalidArgument,
                        "view '{}': the fit puts {} target points behind the camera (RMS {:.1f} px): "
                        "they do not fit one camera; is the target frame left-handed (X and Y "
                        "swapped), or are points mixed up?",
                        report.views[i].name, report.views[i].behind, report.views[i].rms_px);
    }
  }
  if (o.max_rms_px > 0 && report.rms_px > o.max_rms_px) {
    return make_error(ErrorCode::kOutOfRange,
                      "the fit's RMS reprojection error is {:.2f} px, more than {} px: the points "
                      "do not fit one camera (a wrong pattern size, mixed-up or mirrored "
                      "coordinates, a corner window wider than the squares); --max-rms to accept it",
                      report.rms_px, o.max_rms_px);
  }
  report.camera = result.camera;
  FVV_TRY(report.camera->set_rms_px(report.rms_px));
  report.parameters = std::move(result.params);
  report.stages = std::move(result.stages);
  report.stages.push_back({"final (kept views)", report.rms_px});
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

Result<PointView> read_points_csv(const std::string& path) {
  std::ifstream in(path);
  if (!in) {
    return make_error(ErrorCode::kNotFound, "{}: cannot open the points file", path);
  }
  PointView view;
  view.name = path;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    std::istringstream fields(line);
    double v[5];
    int k = 0;
    std::string tok;
    while (fields >> tok) {
      if (k == 5) {
        k = 6;
        break;
      }
      char* end = nullptr;
      v[k] = std::strtod(tok.c_str(), &end);
      if (end == tok.c_str() || *end != '\0' || !std::isfinite(v[k])) {
        return make_error(ErrorCode::kParse, "{}:{}: {} is not a number (expected a text CSV of "
                          "X,Y,Z,u,v in mm and px)", path, line_no, quote(tok));
      }
      ++k;
    }
    if (k != 5) {
      return make_error(ErrorCode::kParse, "{}:{}: expected 5 values X,Y,Z,u,v (mm, px), found {}", path,
                        line_no, k == 6 ? "more" : std::to_string(k));
    }
    view.object.emplace_back(v[0] / 1000.0, v[1] / 1000.0, v[2] / 1000.0);
    view.image.emplace_back(v[3], v[4]);
  }
  if (in.bad()) return make_error(ErrorCode::kIo, "{}: read error", path);
  if (view.object.empty()) {
    return make_error(ErrorCode::kParse, "{}: no points (expected lines X,Y,Z,u,v in mm and px)", path);
  }
  return view;
}

}  // namespace fvv::calib
