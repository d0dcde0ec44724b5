#include "processor/calib/rig.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/frame_log.h"
#include "core/log.h"
#include "core/image.h"
#include "core/srgb.h"
#include "processor/calib/calibrate.h"
#include "processor/calib/lm.h"

namespace fvv::calib {
namespace {

// A rigid transform a_from_b: x_a = R x_b + t.
struct Rigid {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  Rigid operator*(const Rigid& o) const { return {R * o.R, R * o.t + t}; }
  Rigid inverse() const { return {R.transpose(), -R.transpose() * t}; }
};

std::array<double, 6> to_params(const Rigid& T) {
  const Eigen::AngleAxisd aa(T.R);
  const Eigen::Vector3d a = aa.angle() * aa.axis();
  return {a.x(), a.y(), a.z(), T.t.x(), T.t.y(), T.t.z()};
}

Rigid from_params(const std::array<double, 6>& p) {
  const Eigen::Vector3d a(p[0], p[1], p[2]);
  Rigid T;
  T.R = a.norm() > 0 ? Eigen::AngleAxisd(a.norm(), a.normalized()).toRotationMatrix()
                     : Eigen::Matrix3d::Identity();
  T.t = {p[3], p[4], p[5]};
  return T;
}

// One camera's view of one board: corners in the consistent order (see rig.h, step 3).
struct Observation {
  int camera = 0;
  int frame = 0;  // calibration-log position (the same trigger across cameras)
  bool floor = false;
  std::vector<Eigen::Vector2d> corners;
  Rigid cam_from_board;  // from the camera's own calibration
  bool used = true;
  double rms_px = 0;
  // Per corner: left out as an outlier (step 5: of the adjustment, or for a held-out corner of
  // the triangulation check), and its reprojection error after the last adjustment.
  std::vector<char> corner_rejected;
  std::vector<double> residual_px;
  int corners_used = 0;  // in the adjustment (held-out and rejected corners excluded)
};

// Relabels the corners of a cols x rows board so that corner (i, j) becomes (cols-1-i, j)
// (mirror) or (cols-1-i, rows-1-j) (turn by 180 degrees), and the pose to match:
// board_from_relabelled maps the new board frame into the old.
void relabel(Observation* o, const ChessboardPattern& p, bool mirror) {
  std::vector<Eigen::Vector2d> c(o->corners.size());
  for (int j = 0; j < p.rows; ++j) {
    for (int i = 0; i < p.cols; ++i) {
      const int jj = mirror ? j : p.rows - 1 - j;
      c[j * p.cols + i] = o->corners[jj * p.cols + (p.cols - 1 - i)];
    }
  }
  o->corners = std::move(c);
  Rigid T;
  const double w = (p.cols - 1) * p.square_m, h = (p.rows - 1) * p.square_m;
  if (mirror) {
    T.R = Eigen::Vector3d(-1, 1, -1).asDiagonal();
    T.t = {w, 0, 0};
  } else {
    T.R = Eigen::Vector3d(-1, -1, 1).asDiagonal();
    T.t = {w, h, 0};
  }
  o->cam_from_board = o->cam_from_board * T;
}

double rotation_angle_deg(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B) {
  return Eigen::AngleAxisd(A.transpose() * B).angle() * 180.0 / M_PI;
}

// Reprojection of a corner through a camera: intrinsics {fx, fy, cx, cy}, OpenCV distortion
// {k1, k2, p1, p2, k3}, cam_from_world {angle-axis, t}.
template <typename T>
void project(const T* intr, const T* dist, const T* cam, const T* x_world, T* uv) {
  T xc[3];
  lm::angle_axis_rotate(cam, x_world, xc);
  for (int k = 0; k < 3; ++k) xc[k] += cam[3 + k];
  const T x = xc[0] / xc[2], y = xc[1] / xc[2];
  T xd, yd;
  opencv_distort(dist, x, y, &xd, &yd);
  uv[0] = intr[0] * xd + intr[2];
  uv[1] = intr[1] * yd + intr[3];
}

// A corner of a held board (pose world_from_board being adjusted).
struct BoardCornerResidual {
  Eigen::Vector3d p;
  Eigen::Vector2d uv;
  template <typename T>
  bool operator()(const T* intr, const T* dist, const T* cam, const T* board, T* r) const {
    const T pb[3] = {T(p.x()), T(p.y()), T(p.z())};
    T xw[3], out[2];
    lm::angle_axis_rotate(board, pb, xw);
    for (int k = 0; k < 3; ++k) xw[k] += board[3 + k];
    project(intr, dist, cam, xw, out);
    r[0] = out[0] - T(uv.x());
    r[1] = out[1] - T(uv.y());
    return true;
  }
};

// A corner at a known world position (the floor board).
struct WorldCornerResidual {
  Eigen::Vector3d x;
  Eigen::Vector2d uv;
  template <typename T>
  bool operator()(const T* intr, const T* dist, const T* cam, T* r) const {
    const T xw[3] = {T(x.x()), T(x.y()), T(x.z())};
    T out[2];
    project(intr, dist, cam, xw, out);
    r[0] = out[0] - T(uv.x());
    r[1] = out[1] - T(uv.y());
    return true;
  }
};

// A zero-mean Gaussian prior on the tangential terms p1, p2 (dist[2], dist[3]): residuals
// w p with w = (corner sd, px) / (prior sd), so that it weighs against the corners' squared pixel
// residuals as the MAP estimate does.
struct TangentialPrior {
  double w;
  template <typename T>
  bool operator()(const T* dist, T* r) const {
    r[0] = T(w) * dist[2];
    r[1] = T(w) * dist[3];
    return true;
  }
};

bool held_out(const RigCalibrationOptions& o, int i, int j) {
  return o.hold_out_every > 0 && (i + 2 * j) % o.hold_out_every == 0;
}

// Refines the detector's corners for the rig (docs/calibration.md, "Corner refinement"):
// cornerSubPix on the mean linear-light intensity of R, G and B (the sRGB curve makes an edge's
// profile lopsided, which moves the gradient-orthogonality fixed point), each corner in its own
// window, as large as it can be without reaching the grid lines through its neighbours (the
// window is axis-aligned and the grid is not: the distance that counts is along the square's
// diagonal), on a copy of the image blurred by up to 1 px where the window allows it (on sharp
// renders and sensors cornerSubPix snaps towards pixel centres; blur makes the edge profile smooth
// across pixels and moves no symmetric corner). On the simulator this takes the median corner
// error from 0.057 to 0.026 px and a foreshortened floor board's from 0.30 to 0.05 px RMS.
void refine_corners(const cv::Mat& rgb, const ChessboardPattern& pat, std::vector<Eigen::Vector2d>* corners) {
  static const std::array<float, 256> kLinear = [] {
    std::array<float, 256> t{};
    for (int i = 0; i < 256; ++i) t[i] = static_cast<float>(255.0 / 3 * srgb_decode(i / 255.0));
    return t;
  }();
  cv::Mat linear(rgb.size(), CV_32F);
  for (int y = 0; y < rgb.rows; ++y) {
    const uint8_t* p = rgb.ptr<uint8_t>(y);
    float* q = linear.ptr<float>(y);
    for (int x = 0; x < rgb.cols; ++x) q[x] = kLinear[p[3 * x]] + kLinear[p[3 * x + 1]] + kLinear[p[3 * x + 2]];
  }
  // Blur levels (Gaussian sigma, px) and the smallest window reach (px, see below) for each.
  constexpr std::array<double, 4> kSigma{0, 0.5, 0.7, 1.0};
  constexpr std::array<double, 4> kMinReach{0, 4, 6, 8};
  std::array<cv::Mat, 4> blurred;
  blurred[0] = linear;
  for (size_t k = 1; k < kSigma.size(); ++k) cv::GaussianBlur(linear, blurred[k], cv::Size(0, 0), kSigma[k]);
  const auto initial = *corners;
  const int cols = pat.cols, rows = pat.rows;
  for (int j = 0; j < rows; ++j) {
    for (int i = 0; i < cols; ++i) {
      const Eigen::Vector2d q = initial[j * cols + i];
      auto at = [&](int ii, int jj) { return initial[jj * cols + ii]; };
      // Steps to the neighbours along the row and the column (mirrored at the board's edge).
      const Eigen::Vector2d a = i + 1 < cols ? at(i + 1, j) - q : q - at(i - 1, j);
      const Eigen::Vector2d a_back = i > 0 ? q - at(i - 1, j) : a;
      const Eigen::Vector2d b = j + 1 < rows ? at(i, j + 1) - q : q - at(i, j - 1);
      const Eigen::Vector2d b_back = j > 0 ? q - at(i, j - 1) : b;
      // reach: the largest half window whose square stays off the four neighbouring grid lines.
      double reach = 1e9;
      auto line = [&](const Eigen::Vector2d& offset, const Eigen::Vector2d& direction) {
        const Eigen::Vector2d n = Eigen::Vector2d(-direction.y(), direction.x()).normalized();
        reach = std::min(reach, std::abs(n.dot(offset)) / (std::abs(n.x()) + std::abs(n.y())));
      };
      line(a, b);
      line(-a_back, b_back);
      line(b, a);
      line(-b_back, a_back);
      const int half = std::clamp(static_cast<int>(std::floor(0.8 * reach - 1.0)), 2, 20);
      size_t level = 0;
      while (level + 1 < kSigma.size() && reach >= kMinReach[level + 1]) ++level;
      std::vector<cv::Point2f> one{cv::Point2f(static_cast<float>(q.x()), static_cast<float>(q.y()))};
      cv::cornerSubPix(blurred[level], one, cv::Size(half, half), cv::Size(-1, -1),
                       cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::MAX_ITER, 100, 1e-5));
      (*corners)[j * cols + i] = {one[0].x, one[0].y};
    }
  }
}

}  // namespace

Status RigCalibrationOptions::check() const {
  if (!(floor_thickness_m >= 0 && floor_thickness_m < 0.1)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "the floor board's thickness (--floor-thickness-mm) {:g} mm: must be 0..100 mm",
                      1e3 * floor_thickness_m);
  }
  if (hold_out_every < 0 || hold_out_every == 1) {
    return make_error(ErrorCode::kInvalidArgument, "hold-out {}: must be 0 (none) or >= 2", hold_out_every);
  }
  if (!(tangential_sd >= 0) || !(corner_sd_px > 0)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "tangential prior sd {} and corner sd {} px: must be >= 0 and > 0", tangential_sd,
                      corner_sd_px);
  }
  if (!(huber_px > 0) || !(reject_factor >= 1) || !(reject_corner_factor >= 1) || !(reject_corner_min_px >= 0)) {
    return make_error(ErrorCode::kInvalidArgument, "Huber scale and reject factors must be positive (factors >= 1)");
  }
  return {};
}

Result<RigCalibrationReport> calibrate_rig(const Session& session, const RigCalibrationOptions& o,
                                           const std::function<void(int, int)>& progress) {
  const auto start = std::chrono::steady_clock::now();
  FVV_TRY(o.check());
  const auto& info = session.info();
  const int n_cam = static_cast<int>(info.cameras.size());
  if (n_cam == 0) return make_error(ErrorCode::kInvalidArgument, "the session has no cameras");
  RigCalibrationReport report;

  // 1. Detection.
  std::vector<std::unique_ptr<FrameLogReader>> logs;
  int total = 0;
  for (const auto& cam : info.cameras) {
    FVV_ASSIGN_OR_RETURN(auto log, session.open_log(cam.id, LogKind::kCalibration));
    total += static_cast<int>(log->frame_count());
    logs.push_back(std::move(log));
  }
  std::vector<std::map<int, std::vector<Eigen::Vector2d>>> found(n_cam);  // camera -> frame -> corners
  DetectOptions detect;
  detect.subpix_half_window = 0;
  detect.sector_first = true;
  // Frames are matched by trigger index, never by position: frame k is the k-th pulse any
  // camera recorded, and record_of[c][k] camera c's record of it (-1: none; a frame lost in one
  // camera, a damaged record its reader skipped, shifts every later position of that log).
  std::vector<std::uint64_t> pulses;
  for (const auto& log : logs) {
    for (std::size_t f = 0; f < log->frame_count(); ++f) pulses.push_back(log->meta(f).trigger_index);
  }
  std::sort(pulses.begin(), pulses.end());
  pulses.erase(std::unique(pulses.begin(), pulses.end()), pulses.end());
  const int n_frames = static_cast<int>(pulses.size());
  std::vector<std::vector<int>> record_of(n_cam, std::vector<int>(pulses.size(), -1));
  std::vector<std::vector<int>> frame_of(n_cam);  // camera -> record -> frame
  for (int c = 0; c < n_cam; ++c) {
    for (std::size_t f = 0; f < logs[c]->frame_count(); ++f) {
      const auto k = std::lower_bound(pulses.begin(), pulses.end(), logs[c]->meta(f).trigger_index) - pulses.begin();
      if (record_of[c][static_cast<std::size_t>(k)] >= 0) {
        return make_error(ErrorCode::kCorrupt,
                          "calibration/{}.frames: trigger {} twice (records {} and {}): the log is "
                          "not one take of the targets (re-record them)",
                          info.cameras[c].id, pulses[static_cast<std::size_t>(k)],
                          record_of[c][static_cast<std::size_t>(k)], f);
      }
      record_of[c][static_cast<std::size_t>(k)] = static_cast<int>(f);
      frame_of[c].push_back(static_cast<int>(k));
    }
  }
  int last_found = -1;
  for (const auto& [name, frame] : {std::pair{"--floor-frame", o.floor_frame}, std::pair{"--white-frame", o.white_frame}}) {
    if (frame < -1 || frame >= n_frames) {
      return make_error(ErrorCode::kOutOfRange,
                        "{} {}: the calibration logs hold frames 0..{} (-1: the default)", name,
                        frame, n_frames - 1);
    }
  }
  // The white column's frame shows no board (the board was taken away first): a board in it
  // would be fitted as the white surface (gains of about 0.5 everywhere). Checked before the
  // whole detection, on that frame alone.
  for (int c = 0; c < n_cam && o.white_frame >= 0; ++c) {
    const int record = record_of[c][static_cast<std::size_t>(o.white_frame)];
    if (record < 0) continue;
    FVV_ASSIGN_OR_RETURN(Image img, logs[c]->read(static_cast<std::size_t>(record)));
    FVV_ASSIGN_OR_RETURN(Image grey, convert(img, PixelFormat::kMono8));
    if (find_chessboard(as_mat(grey), o.board, detect)) {
      return make_error(ErrorCode::kInvalidArgument,
                        "--white-frame {}: camera '{}' sees the board there; the white column's "
                        "frame is one without the board (by default the frame after the floor "
                        "board's)",
                        o.white_frame, info.cameras[c].id);
    }
  }
  // Cameras in parallel (FrameLogReader's const methods may run concurrently).
  std::mutex mutex;
  int done = 0;
  std::vector<Status> status(n_cam);
  auto detect_camera = [&](int c) {
    for (size_t f = 0; f < logs[c]->frame_count(); ++f) {
      auto img = logs[c]->read(f);
      if (!img.ok()) {
        status[c] = img.error();
        return;
      }
      auto grey = convert(*img, PixelFormat::kMono8);
      if (!grey.ok()) {
        status[c] = grey.error();
        return;
      }
      // The floor board has larger squares but the same corner count: one detector for both.
      auto corners = find_chessboard(as_mat(*grey), o.board, detect);
      if (corners) {
        auto rgb = convert(*img, PixelFormat::kRgb8);
        if (!rgb.ok()) {
          status[c] = rgb.error();
          return;
        }
        refine_corners(as_mat(*rgb), o.board, &*corners);
      }
      std::lock_guard lock(mutex);
      if (corners) {
        const int k = frame_of[c][f];
        found[c][k] = std::move(*corners);
        last_found = std::max(last_found, k);
      }
      if (progress) progress(++done, total);
    }
  };
  {
    const int n_threads = std::clamp(static_cast<int>(std::thread::hardware_concurrency()), 1, n_cam);
    std::vector<std::thread> threads;
    for (int t = 0; t < n_threads; ++t) {
      threads.emplace_back([&, t] {
        for (int c = t; c < n_cam; c += n_threads) detect_camera(c);
      });
    }
    for (auto& t : threads) t.join();
  }
  for (const auto& st : status) FVV_TRY(st);
  report.detect_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (last_found < 0) {
    return make_error(ErrorCode::kNotFound,
                      "the {}x{} chessboard was never found in any of the {} calibration frames of {} "
                      "cameras (check --board: inner corners)",
                      o.board.cols, o.board.rows, total, n_cam);
  }
  report.floor_frame = o.floor_frame >= 0 ? o.floor_frame : last_found;
  report.white_frame = o.white_frame >= 0 ? o.white_frame
                       : report.floor_frame + 1 < n_frames ? report.floor_frame + 1 : -1;
  for (int c = 0; c < n_cam; ++c) {
    const int missing = n_frames - static_cast<int>(logs[c]->frame_count());
    if (missing > 0) {
      spdlog::warn("calibration/{}.frames lacks {} of the {} calibration frames (matched by trigger "
                   "index; `fvv inspect` names them)",
                   info.cameras[c].id, missing, n_frames);
    }
  }

  // 2. Per-camera intrinsics (Zhang) from the camera's own views.
  const auto board_obj = chessboard_object_points(o.board);
  const auto floor_obj = chessboard_object_points(o.floor_board);
  std::vector<Observation> obs;
  std::vector<std::optional<Camera>> cams(n_cam);
  report.cameras.resize(n_cam);
  for (int c = 0; c < n_cam; ++c) {
    RigCameraReport& cr = report.cameras[c];
    cr.id = info.cameras[c].id;
    std::vector<PointView> views;
    std::vector<int> frames;
    for (const auto& [f, corners] : found[c]) {
      views.push_back({fmt::format("frame {}", f), f == report.floor_frame ? floor_obj : board_obj, corners});
      frames.push_back(f);
    }
    cr.views_found = static_cast<int>(views.size());
    if (views.size() < 3) {
      return make_error(ErrorCode::kInvalidArgument,
                        "camera '{}': too few views: the board was found in {} of its {} calibration "
                        "frames (need at least 3; move the board where this camera sees it whole)",
                        cr.id, views.size(), logs[c]->frame_count());
    }
    CalibrateOptions co;
    co.method = Method::kZhang;
    co.width = info.cameras[c].width;
    co.height = info.cameras[c].height;
    co.camera_id = cr.id;
    co.zhang_k3 = o.k3;
    co.zhang_tangential = o.tangential;
    co.reject_factor = 3.0;
    co.reject_min_px = 1.0;
    co.max_rms_px = 0;  // the bundle adjustment and the held-out corners judge the rig
    FVV_ASSIGN_OR_RETURN(CalibrationReport r, calibrate_camera(views, co));
    FVV_ASSIGN_OR_RETURN(Camera cam, Camera::create(cr.id, co.width, co.height, r.camera->intrinsics(),
                                                    r.camera->distortion(), Eigen::Matrix3d::Identity(),
                                                    Eigen::Vector3d::Zero()));
    cams[c] = cam;
    cr.zhang_rms_px = r.rms_px;
    for (size_t k = 0; k < views.size(); ++k) {
      if (r.views[k].rejected) {
        cr.rejected.push_back({frames[k], "single-camera calibration: " + r.views[k].reason});
        continue;
      }
      Observation ob;
      ob.camera = c;
      ob.frame = frames[k];
      ob.floor = frames[k] == report.floor_frame;
      ob.corners = views[k].image;
      ob.corner_rejected.assign(ob.corners.size(), 0);
      ob.cam_from_board = {r.views[k].R, r.views[k].t};
      // 3. Printed face towards the camera (the camera on the board's +z side) ...
      const ChessboardPattern& pat = ob.floor ? o.floor_board : o.board;
      if ((ob.cam_from_board.inverse().t).z() < 0) relabel(&ob, pat, /*mirror=*/true);
      // ... and for the held board, rows running up the image (corner row 0 lowest).
      if (!ob.floor) {
        double v0 = 0, v1 = 0;
        for (int i = 0; i < pat.cols; ++i) {
          v0 += ob.corners[i].y();
          v1 += ob.corners[(pat.rows - 1) * pat.cols + i].y();
        }
        if (v0 < v1) relabel(&ob, pat, /*mirror=*/false);
      }
      obs.push_back(std::move(ob));
    }
  }

  // 4. The view graph: cameras and held boards, breadth first from the first camera.
  std::map<int, std::vector<int>> by_frame;  // held-board frame -> observations
  for (size_t k = 0; k < obs.size(); ++k) {
    if (!obs[k].floor) by_frame[obs[k].frame].push_back(static_cast<int>(k));
  }
  std::vector<std::optional<Rigid>> rig_from_cam(n_cam);
  std::map<int, Rigid> rig_from_board;
  rig_from_cam[0] = Rigid{};
  std::deque<int> queue{0};
  while (!queue.empty()) {
    const int c = queue.front();
    queue.pop_front();
    for (const auto& ob : obs) {
      if (ob.camera != c || ob.floor || rig_from_board.count(ob.frame)) continue;
      rig_from_board[ob.frame] = *rig_from_cam[c] * ob.cam_from_board;
      for (int k : by_frame[ob.frame]) {
        const Observation& other = obs[k];
        if (rig_from_cam[other.camera]) continue;
        rig_from_cam[other.camera] = rig_from_board[ob.frame] * other.cam_from_board.inverse();
        queue.push_back(other.camera);
      }
    }
  }
  {
    std::string placed, missing;
    for (int c = 0; c < n_cam; ++c) {
      std::string& s = rig_from_cam[c] ? placed : missing;
      s += (s.empty() ? "" : ", ") + info.cameras[c].id;
    }
    if (!missing.empty()) {
      return make_error(ErrorCode::kInvalidArgument,
                        "cameras not connected by any shared view: no board view is shared between "
                        "{} and {} (hold the board where cameras of both groups see it at once)",
                        missing, placed);
    }
  }

  // The floor board: its corner order turned so that all cameras agree, then the world frame.
  std::vector<int> floor_obs;
  for (size_t k = 0; k < obs.size(); ++k) {
    if (obs[k].floor) floor_obs.push_back(static_cast<int>(k));
  }
  if (floor_obs.empty()) {
    return make_error(ErrorCode::kNotFound,
                      "the floor board (calibration frame {}) was found by no camera; lay it flat at "
                      "the origin where the cameras see it, or name its frame with --floor-frame",
                      report.floor_frame);
  }
  auto rig_from_floor = [&](const Observation& ob) { return *rig_from_cam[ob.camera] * ob.cam_from_board; };
  const Rigid floor_ref = rig_from_floor(obs[floor_obs[0]]);
  for (int k : floor_obs) {
    Observation turned = obs[k];
    relabel(&turned, o.floor_board, /*mirror=*/false);
    if (rotation_angle_deg(floor_ref.R, rig_from_floor(turned).R) <
        rotation_angle_deg(floor_ref.R, rig_from_floor(obs[k]).R)) {
      obs[k] = std::move(turned);
    }
  }
  // The two boards' square sizes must agree with each other: the held boards scale the chain of
  // camera poses, the floor board each camera's own view of it. Between two cameras that see the
  // floor board, the baseline through the floor board over the baseline through the chain is
  // the ratio of the two scales (1 when both sizes are right; a --board or --floor-board typo
  // gave a calibration metres off with a healthy-looking RMS).
  {
    std::vector<double> ratios;
    for (std::size_t x = 0; x < floor_obs.size(); ++x) {
      for (std::size_t y = x + 1; y < floor_obs.size(); ++y) {
        const Observation& a = obs[floor_obs[x]];
        const Observation& b = obs[floor_obs[y]];
        if (a.camera == b.camera) continue;
        const double by_floor = (a.cam_from_board * b.cam_from_board.inverse()).t.norm();
        const double by_chain = (rig_from_cam[a.camera]->inverse() * *rig_from_cam[b.camera]).t.norm();
        if (by_chain > 0.1) ratios.push_back(by_floor / by_chain);
      }
    }
    if (!ratios.empty()) {
      std::nth_element(ratios.begin(), ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2), ratios.end());
      const double ratio = ratios[ratios.size() / 2];
      report.board_scale_ratio = ratio;
      if (std::abs(ratio - 1) > o.max_board_scale_disagreement) {
        return make_error(ErrorCode::kInvalidArgument,
                          "the held board and the floor board disagree on the scale by {:.0f} %: with "
                          "the held board's squares at {:.1f} mm the floor board's measure {:.1f} mm "
                          "(given: {:.1f} mm), or with the floor board's at {:.1f} mm the held board's "
                          "measure {:.1f} mm (given: {:.1f} mm); measure the printed squares and give "
                          "them with --board and --floor-board",
                          100 * std::abs(ratio - 1), 1e3 * o.board.square_m,
                          1e3 * o.floor_board.square_m / ratio, 1e3 * o.floor_board.square_m,
                          1e3 * o.floor_board.square_m, 1e3 * o.board.square_m * ratio,
                          1e3 * o.board.square_m);
      }
    }
  }
  const double fw = (o.floor_board.cols - 1) * o.floor_board.square_m;
  const double fh = (o.floor_board.rows - 1) * o.floor_board.square_m;
  const Rigid world_from_floor{Eigen::Matrix3d::Identity(),
                               Eigen::Vector3d(-0.5 * fw, -0.5 * fh, o.floor_thickness_m)};
  // Average the floor board's pose over the cameras that saw it (rotation by the chordal mean).
  auto floor_in_rig = [&] {
    Eigen::Matrix3d Rsum = Eigen::Matrix3d::Zero();
    Eigen::Vector3d tsum = Eigen::Vector3d::Zero();
    for (int k : floor_obs) {
      const Rigid T = rig_from_floor(obs[k]);
      Rsum += T.R;
      tsum += T.t;
    }
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(Rsum, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Rigid T;
    T.R = svd.matrixU() * svd.matrixV().transpose();
    T.t = tsum / static_cast<double>(floor_obs.size());
    return T;
  };
  Rigid world_from_rig = world_from_floor * floor_in_rig().inverse();
  // The pattern's symmetry: world +Y points towards the first camera.
  if ((world_from_rig * *rig_from_cam[0]).t.y() < 0) {
    for (int k : floor_obs) relabel(&obs[k], o.floor_board, /*mirror=*/false);
    world_from_rig = world_from_floor * floor_in_rig().inverse();
  }

  // 5. Bundle adjustment.
  struct CamParams {
    std::array<double, 4> intr;
    std::array<double, 5> dist;
    std::array<double, 6> pose;  // cam_from_world
  };
  std::vector<CamParams> cp(n_cam);
  for (int c = 0; c < n_cam; ++c) {
    const auto& K = cams[c]->intrinsics();
    cp[c].intr = {K.fx, K.fy, K.cx, K.cy};
    const auto& d = cams[c]->distortion().opencv_coeffs();
    cp[c].dist = {d[0], d[1], d[2], d[3], d[4]};
    cp[c].pose = to_params((world_from_rig * *rig_from_cam[c]).inverse());
  }
  std::map<int, std::array<double, 6>> bp;  // world_from_board per held frame
  for (const auto& [f, T] : rig_from_board) bp[f] = to_params(world_from_rig * T);

  // Builds and solves the adjustment over the used observations and corners; returns the solved
  // problem (its blocks are cp and bp) and sets report.boards_used.
  auto build_and_solve = [&](lm::Summary* summary) {
    auto owned = std::make_unique<lm::Problem>();
    lm::Problem& problem = *owned;
    for (auto& c : cp) {
      problem.add_block(c.intr.data(), 4);
      problem.add_block(c.dist.data(), 5);
      problem.add_block(c.pose.data(), 6);
      if (!o.k3) problem.set_constant_entries(c.dist.data(), {4});
      if (!o.tangential) {
        if (o.tangential_sd > 0) {
          problem.add_term(std::make_unique<lm::AutoDiffTerm<TangentialPrior, 2, 5>>(
                               TangentialPrior{o.corner_sd_px / o.tangential_sd}),
                           {c.dist.data()});
        } else {
          problem.set_constant_entries(c.dist.data(), {2, 3});
        }
      }
    }
    std::set<int> boards;
    for (const auto& ob : obs) {
      if (ob.used && !ob.floor) boards.insert(ob.frame);
    }
    for (int f : boards) problem.add_block(bp[f].data(), 6);
    for (const auto& ob : obs) {
      if (!ob.used) continue;
      CamParams& c = cp[ob.camera];
      const ChessboardPattern& pat = ob.floor ? o.floor_board : o.board;
      for (int j = 0; j < pat.rows; ++j) {
        for (int i = 0; i < pat.cols; ++i) {
          const Eigen::Vector2d& uv = ob.corners[j * pat.cols + i];
          const Eigen::Vector3d p(i * pat.square_m, j * pat.square_m, 0);
          if (ob.corner_rejected[j * pat.cols + i]) continue;
          if (ob.floor) {
            const Eigen::Vector3d xw = world_from_floor.R * p + world_from_floor.t;
            problem.add_term(std::make_unique<lm::AutoDiffTerm<WorldCornerResidual, 2, 4, 5, 6>>(
                                 WorldCornerResidual{xw, uv}),
                             {c.intr.data(), c.dist.data(), c.pose.data()});
          } else if (!held_out(o, i, j)) {
            problem.add_term(std::make_unique<lm::AutoDiffTerm<BoardCornerResidual, 2, 4, 5, 6, 6>>(
                                 BoardCornerResidual{p, uv}),
                             {c.intr.data(), c.dist.data(), c.pose.data(), bp[ob.frame].data()});
          }
        }
      }
    }
    lm::Options lo;
    lo.max_iterations = 100;
    lo.huber_px = o.huber_px;
    *summary = problem.solve(lo);
    report.boards_used = static_cast<int>(boards.size());
    return owned;
  };
  // Uncertainties of intrinsics and poses from the final adjustment (one decomposition for all).
  auto uncertainties = [&](const lm::Problem& problem) {
    std::vector<std::pair<double*, int>> e;
    for (int c = 0; c < n_cam; ++c) {
      for (int k = 0; k < 4; ++k) e.push_back({cp[c].intr.data(), k});
      for (int k = 0; k < 6; ++k) e.push_back({cp[c].pose.data(), k});
    }
    const Eigen::MatrixXd C = problem.covariance(e);
    for (int c = 0; c < n_cam; ++c) {
      auto v = [&](int k) { return std::max(0.0, C(10 * c + k, 10 * c + k)); };
      RigCameraReport& cr = report.cameras[c];
      cr.sd_fx = std::sqrt(v(0));
      cr.sd_fy = std::sqrt(v(1));
      cr.sd_cx = std::sqrt(v(2));
      cr.sd_cy = std::sqrt(v(3));
      cr.sd_rotation_deg = std::sqrt(v(4) + v(5) + v(6)) * 180 / M_PI;
      // The centre -R^T t: its covariance is R^T C_t R (plus the rotation's share, small).
      cr.sd_translation_mm = 1e3 * std::sqrt(v(7) + v(8) + v(9));
    }
  };
  // Per-observation reprojection (used corners only) through the current parameters.
  auto score = [&]() {
    for (auto& ob : obs) {
      const CamParams& c = cp[ob.camera];
      const ChessboardPattern& pat = ob.floor ? o.floor_board : o.board;
      double sum = 0;
      int n = 0;
      ob.residual_px.assign(ob.corners.size(), 0.0);
      for (int j = 0; j < pat.rows; ++j) {
        for (int i = 0; i < pat.cols; ++i) {
          const bool hold = !ob.floor && held_out(o, i, j);  // scored, but not in the RMS
          const Eigen::Vector3d p(i * pat.square_m, j * pat.square_m, 0);
          double r[2];
          if (ob.floor) {
            const Eigen::Vector3d xw = world_from_floor.R * p + world_from_floor.t;
            WorldCornerResidual{xw, ob.corners[j * pat.cols + i]}(c.intr.data(), c.dist.data(),
                                                                  c.pose.data(), r);
          } else {
            BoardCornerResidual{p, ob.corners[j * pat.cols + i]}(c.intr.data(), c.dist.data(),
                                                                 c.pose.data(), bp[ob.frame].data(), r);
          }
          ob.residual_px[j * pat.cols + i] = std::hypot(r[0], r[1]);
          if (hold || ob.corner_rejected[j * pat.cols + i]) continue;
          sum += r[0] * r[0] + r[1] * r[1];
          ++n;
        }
      }
      ob.rms_px = std::sqrt(sum / std::max(n, 1));
      ob.corners_used = n;
    }
  };
  lm::Summary summary;
  std::unique_ptr<lm::Problem> solved = build_and_solve(&summary);
  report.iterations = summary.iterations;
  score();
  {
    std::vector<double> rms;
    for (const auto& ob : obs) rms.push_back(ob.rms_px);
    std::nth_element(rms.begin(), rms.begin() + rms.size() / 2, rms.end());
    const double median = rms[rms.size() / 2];
    const double limit = std::max(o.reject_factor * median, o.reject_min_px);
    bool any = false;
    for (auto& ob : obs) {
      if (ob.rms_px > limit && !ob.floor) {
        ob.used = false;
        any = true;
        report.cameras[ob.camera].rejected.push_back(
            {ob.frame, fmt::format("bundle adjustment: RMS {:.3f} px > {:.3f} px ({} x the median {:.3f} px)",
                                   ob.rms_px, limit, o.reject_factor, median)});
      }
    }
    if (any) {
      solved = build_and_solve(&summary);
      report.iterations += summary.iterations;
      score();
    }
  }
  // Single corners far off (a board partly hidden, a corner the detector misplaced) are left out
  // and the adjustment repeated once: with Huber's loss alone they still pull at the cameras.
  {
    std::vector<double> res;
    for (const auto& ob : obs) {
      if (!ob.used) continue;
      const ChessboardPattern& pat = ob.floor ? o.floor_board : o.board;
      for (size_t k = 0; k < ob.corners.size(); ++k) {
        const bool hold = !ob.floor && held_out(o, static_cast<int>(k) % pat.cols, static_cast<int>(k) / pat.cols);
        if (!hold && !ob.corner_rejected[k]) res.push_back(ob.residual_px[k]);
      }
    }
    if (!res.empty()) {
      std::nth_element(res.begin(), res.begin() + res.size() / 2, res.end());
      const double limit = std::max(o.reject_corner_factor * res[res.size() / 2], o.reject_corner_min_px);
      bool any = false;
      for (auto& ob : obs) {
        if (!ob.used) continue;
        const ChessboardPattern& pat = ob.floor ? o.floor_board : o.board;
        for (size_t k = 0; k < ob.corners.size(); ++k) {
          if (ob.corner_rejected[k] || ob.residual_px[k] <= limit) continue;
          ob.corner_rejected[k] = 1;  // a held-out corner: left out of the triangulation (step 6)
          if (!ob.floor && held_out(o, static_cast<int>(k) % pat.cols, static_cast<int>(k) / pat.cols)) continue;
          ++report.cameras[ob.camera].corners_rejected;
          any = true;
        }
      }
      if (any) {
        solved = build_and_solve(&summary);
        report.iterations += summary.iterations;
        score();
      }
    }
  }
  uncertainties(*solved);

  // The cameras.
  double all_sum = 0;
  int all_n = 0;
  for (int c = 0; c < n_cam; ++c) {
    RigCameraReport& cr = report.cameras[c];
    double sum = 0, mx = 0;
    int n = 0;
    for (const auto& ob : obs) {
      if (ob.camera != c || !ob.used) continue;
      ++cr.views_used;
      const int corners = ob.corners_used;
      sum += ob.rms_px * ob.rms_px * corners;
      n += corners;
      mx = std::max(mx, ob.rms_px);
    }
    cr.corners = n;
    cr.rms_px = std::sqrt(sum / std::max(n, 1));
    cr.max_px = mx;  // the worst view's RMS
    all_sum += sum;
    all_n += n;
    const Rigid pose = from_params(cp[c].pose);
    FVV_ASSIGN_OR_RETURN(Distortion dist, Distortion::opencv({cp[c].dist[0], cp[c].dist[1], cp[c].dist[2],
                                                              cp[c].dist[3], cp[c].dist[4]}));
    FVV_ASSIGN_OR_RETURN(Camera cam, Camera::create(cr.id, info.cameras[c].width, info.cameras[c].height,
                                                    {cp[c].intr[0], cp[c].intr[1], cp[c].intr[2], cp[c].intr[3]},
                                                    dist, pose.R, pose.t));
    FVV_TRY(cam.set_rms_px(cr.rms_px));
    report.rig.cameras.push_back(std::move(cam));
  }
  report.rms_px = std::sqrt(all_sum / std::max(all_n, 1));

  // 6. Held-out corners, triangulated from every camera that used the board.
  if (o.hold_out_every > 0) {
    double sum = 0;
    for (const auto& [f, ks] : by_frame) {
      std::vector<const Observation*> seen;
      for (int k : ks) {
        if (obs[k].used) seen.push_back(&obs[k]);
      }
      if (seen.size() < 2 || !bp.count(f)) continue;
      const Rigid board = from_params(bp[f]);
      for (int j = 0; j < o.board.rows; ++j) {
        for (int i = 0; i < o.board.cols; ++i) {
          if (!held_out(o, i, j)) continue;
          Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
          Eigen::Vector3d b = Eigen::Vector3d::Zero();
          int n = 0;
          for (const Observation* ob : seen) {
            if (ob->corner_rejected[j * o.board.cols + i]) continue;
            const auto ray = report.rig.cameras[ob->camera].back_project(ob->corners[j * o.board.cols + i]);
            if (!ray) continue;
            const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - ray->direction * ray->direction.transpose();
            A += P;
            b += P * ray->origin;
            ++n;
          }
          if (n < 2) continue;
          HeldOutCorner h;
          h.frame = f;
          h.i = i;
          h.j = j;
          h.cameras = n;
          h.triangulated = A.ldlt().solve(b);
          h.on_board = board.R * Eigen::Vector3d(i * o.board.square_m, j * o.board.square_m, 0) + board.t;
          h.error_mm = 1e3 * (h.triangulated - h.on_board).norm();
          sum += h.error_mm * h.error_mm;
          report.held_out_max_mm = std::max(report.held_out_max_mm, h.error_mm);
          report.held_out.push_back(h);
        }
      }
    }
    if (!report.held_out.empty()) report.held_out_rms_mm = std::sqrt(sum / report.held_out.size());
  }

  // 7. Colour gains from the white column (radius 0.2 m, 1.6 m high, at the origin). It is
  // matte, so a patch of its surface has the same radiance in every camera that sees it, however
  // it is lit: patches (5 degrees of azimuth x 10 cm) seen by several cameras tie their gains
  // together around the ring. Per channel, log m_c(patch) = log L(patch) - log g_c, solved by
  // alternating means; then scaled so that the column comes out grey (R = G = B) at the rig's
  // mean green level.
  if (report.white_frame >= 0) {
    constexpr int kAz = 72, kZ = 11;  // patches: 5 degrees, 0.25..1.35 m
    std::vector<std::vector<Eigen::Vector3d>> m(n_cam, std::vector<Eigen::Vector3d>(kAz * kZ, Eigen::Vector3d::Zero()));
    std::vector<std::vector<bool>> seen(n_cam, std::vector<bool>(kAz * kZ, false));
    for (int c = 0; c < n_cam; ++c) {
      const int record = record_of[c][static_cast<std::size_t>(report.white_frame)];
      if (record < 0) continue;
      FVV_ASSIGN_OR_RETURN(Image img, logs[c]->read(static_cast<std::size_t>(record)));
      FVV_ASSIGN_OR_RETURN(Image rgb, convert(img, PixelFormat::kRgb8));
      const Camera& cam = report.rig.cameras[c];
      for (int ia = 0; ia < kAz; ++ia) {
        const double a = (ia + 0.5) * 2 * M_PI / kAz;
        const Eigen::Vector3d normal(std::cos(a), std::sin(a), 0);
        for (int iz = 0; iz < kZ; ++iz) {
          const Eigen::Vector3d x = 0.2 * normal + Eigen::Vector3d(0, 0, 0.25 + 0.1 * iz);
          // Facing the camera clearly (not at the silhouette, where pixels mix with the room).
          if ((cam.center() - x).normalized().dot(normal) < 0.5) continue;
          const auto px = cam.project(x);
          if (!px) continue;
          const int u = static_cast<int>(std::lround(px->x())), v = static_cast<int>(std::lround(px->y()));
          if (u < 2 || v < 2 || u >= rgb.width - 2 || v >= rgb.height - 2) continue;
          Eigen::Vector3d sum = Eigen::Vector3d::Zero();
          bool clipped = false;
          for (int dv = -1; dv <= 1; ++dv) {
            for (int du = -1; du <= 1; ++du) {
              const uint8_t* p = rgb.row(v + dv) + 3 * (u + du);
              clipped |= std::max({p[0], p[1], p[2]}) >= 250 || std::min({p[0], p[1], p[2]}) <= 5;
              sum += Eigen::Vector3d(srgb_decode(p[0] / 255.0), srgb_decode(p[1] / 255.0), srgb_decode(p[2] / 255.0));
            }
          }
          if (clipped) continue;
          m[c][ia * kZ + iz] = (sum / 9).array().log().matrix();
          seen[c][ia * kZ + iz] = true;
          ++report.cameras[c].white_samples;
        }
      }
    }
    // A camera that saw too little of the column (its log cut before the white frame, the
    // column out of its view) keeps gain 1 and is named; the others are solved without it.
    constexpr int kMinWhiteSamples = 10;
    for (int c = 0; c < n_cam; ++c) {
      if (report.cameras[c].white_samples < kMinWhiteSamples) {
        std::fill(seen[c].begin(), seen[c].end(), false);
        report.cameras[c].white_samples = 0;
      }
    }
    std::vector<Eigen::Vector3d> log_gain(n_cam, Eigen::Vector3d::Zero());
    std::vector<Eigen::Vector3d> log_l(kAz * kZ, Eigen::Vector3d::Zero());
    for (int iter = 0; iter < 200; ++iter) {
      for (int p = 0; p < kAz * kZ; ++p) {
        Eigen::Vector3d s = Eigen::Vector3d::Zero();
        int n = 0;
        for (int c = 0; c < n_cam; ++c) {
          if (seen[c][p]) {
            s += m[c][p] + log_gain[c];
            ++n;
          }
        }
        if (n) log_l[p] = s / n;
      }
      for (int c = 0; c < n_cam; ++c) {
        Eigen::Vector3d s = Eigen::Vector3d::Zero();
        int n = 0;
        for (int p = 0; p < kAz * kZ; ++p) {
          if (seen[c][p]) {
            s += log_l[p] - m[c][p];
            ++n;
          }
        }
        if (n) log_gain[c] = s / n;
      }
    }
    // Grey at the rig's mean green: the corrected column's mean log radiance per channel equal to
    // the cameras' mean measured green.
    Eigen::Vector3d mean_l = Eigen::Vector3d::Zero();
    double mean_g = 0;
    int np = 0, nm = 0;
    for (int p = 0; p < kAz * kZ; ++p) {
      bool any = false;
      for (int c = 0; c < n_cam; ++c) {
        if (!seen[c][p]) continue;
        any = true;
        mean_g += m[c][p].y();
        ++nm;
      }
      if (any) {
        mean_l += log_l[p];
        ++np;
      }
    }
    int with_gains = 0;
    for (int c = 0; c < n_cam; ++c) with_gains += report.cameras[c].white_samples > 0;
    if (np > 0 && with_gains >= 2) {
      const Eigen::Vector3d shift = Eigen::Vector3d::Constant(mean_g / nm) - mean_l / np;
      for (int c = 0; c < n_cam; ++c) {
        if (report.cameras[c].white_samples == 0) continue;  // gain 1, named in the report
        const Eigen::Vector3d g = (log_gain[c] + shift).array().exp().matrix();
        report.cameras[c].white_linear_rgb = g.cwiseInverse() * std::exp(mean_g / nm);
        FVV_TRY(report.rig.cameras[c].set_color_gains(g));
      }
    } else {
      report.white_frame = -1;  // gains stay at 1; the report says there was no usable column
    }
  }
  // What the check picture draws: the floor board where the calibration puts it, and where each
  // camera found it.
  report.floor_trigger = pulses[static_cast<std::size_t>(report.floor_frame)];
  for (int j = 0; j < o.floor_board.rows; ++j) {
    for (int i = 0; i < o.floor_board.cols; ++i) {
      const Eigen::Vector3d p(i * o.floor_board.square_m, j * o.floor_board.square_m, 0);
      report.floor_corners_world.push_back(world_from_floor.R * p + world_from_floor.t);
    }
  }
  for (const auto& ob : obs) {
    if (ob.floor && ob.used) report.cameras[static_cast<std::size_t>(ob.camera)].floor_corners = ob.corners;
  }
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

}  // namespace fvv::calib
