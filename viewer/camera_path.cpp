#include "viewer/camera_path.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

namespace fvv::viewer {

Result<std::vector<Keyframe>> read_path_file(const std::filesystem::path& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{} is a folder: --path takes orbit, freeze or a camera path file",
                      path.string());
  }
  std::ifstream in(path);
  if (!in) return make_error(ErrorCode::kNotFound, "{}: cannot open the camera path file", path.string());
  std::vector<Keyframe> keys;
  std::vector<int> key_lines;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    // A file saved by a Windows editor: a byte-order mark before the first line, CR LF endings.
    if (n == 1 && line.starts_with("\xEF\xBB\xBF")) line.erase(0, 3);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (auto h = line.find('#'); h != std::string::npos) line.resize(h);
    std::istringstream ss(line);
    std::vector<double> v;
    for (double x; ss >> x;) v.push_back(x);
    if (!ss.eof()) {
      return make_error(ErrorCode::kParse, "{}:{}: not a number in {}", path.string(), n,
                        quote(line, 80));
    }
    if (v.empty()) continue;
    if (v.size() != 8 && v.size() != 9) {
      return make_error(ErrorCode::kParse, "{}:{}: expected 'time_s frame eye_x eye_y eye_z "
                        "target_x target_y target_z [fov_deg]', got {} numbers", path.string(), n,
                        v.size());
    }
    Keyframe k{v[0], v[1], {v[2], v[3], v[4]}, {v[5], v[6], v[7]}, v.size() == 9 ? v[8] : 40.0};
    for (double x : v) {
      if (!std::isfinite(x)) return make_error(ErrorCode::kParse, "{}:{}: not finite", path.string(), n);
    }
    if (k.frame < 0) return make_error(ErrorCode::kParse, "{}:{}: negative frame", path.string(), n);
    if (k.frame > 1e7) return make_error(ErrorCode::kParse, "{}:{}: frame {} is beyond any take", path.string(), n, k.frame);
    if (std::abs(k.time_s) > kMaxPathSeconds) {
      return make_error(ErrorCode::kParse, "{}:{}: time {} s: a path spans at most {} s (times in seconds)",
                        path.string(), n, k.time_s, kMaxPathSeconds);
    }
    if (!(k.fov_deg > 1 && k.fov_deg < 170)) {
      return make_error(ErrorCode::kParse, "{}:{}: fov_deg must be in (1, 170)", path.string(), n);
    }
    if (k.eye.cwiseAbs().maxCoeff() > kMaxPathMetres || k.target.cwiseAbs().maxCoeff() > kMaxPathMetres) {
      return make_error(ErrorCode::kParse, "{}:{}: eye and target lie within {} m of the origin "
                        "(world metres)", path.string(), n, kMaxPathMetres);
    }
    if ((k.eye - k.target).norm() < 1e-6) {
      return make_error(ErrorCode::kParse, "{}:{}: eye and target coincide", path.string(), n);
    }
    if (!keys.empty() && !(k.time_s > keys.back().time_s)) {
      return make_error(ErrorCode::kParse, "{}:{}: times must increase ({} after {})", path.string(),
                        n, k.time_s, keys.back().time_s);
    }
    if (!keys.empty()) {
      // Each keyframe has a view, but the eye, moving linearly, may pass through the moving
      // target between two of them: the closest approach of d(s) = d0 + s (d1 - d0), s in [0, 1].
      const Eigen::Vector3d d0 = keys.back().eye - keys.back().target, d1 = k.eye - k.target;
      const Eigen::Vector3d dd = d1 - d0;
      const double s = dd.squaredNorm() > 0 ? std::clamp(-d0.dot(dd) / dd.squaredNorm(), 0.0, 1.0) : 0.0;
      if ((d0 + s * dd).norm() < 1e-3) {
        return make_error(ErrorCode::kParse, "{}:{}-{}: between these keyframes the eye passes "
                          "through the target (at {:.3f} s): move one of them aside",
                          path.string(), key_lines.back(), n,
                          keys.back().time_s + s * (k.time_s - keys.back().time_s));
      }
    }
    keys.push_back(k);
    key_lines.push_back(n);
  }
  if (keys.size() < 2) {
    return make_error(ErrorCode::kParse, "{}: a path needs at least two keyframes (got {})",
                      path.string(), keys.size());
  }
  return keys;
}

std::vector<PathSample> sample_path(const std::vector<Keyframe>& keys, double fps, int frames) {
  std::vector<PathSample> out;
  if (keys.size() < 2 || fps <= 0 || frames <= 0) return out;
  const double t0 = keys.front().time_s, t1 = keys.back().time_s;
  const int n = std::max(1, static_cast<int>(std::floor((t1 - t0) * fps + 1e-9)) + 1);
  std::size_t k = 0;
  for (int i = 0; i < n; ++i) {
    const double t = t0 + i / fps;
    while (k + 2 < keys.size() && t > keys[k + 1].time_s) ++k;
    const Keyframe& a = keys[k];
    const Keyframe& b = keys[k + 1];
    const double s = std::clamp((t - a.time_s) / (b.time_s - a.time_s), 0.0, 1.0);
    PathSample p;
    p.frame = std::clamp(static_cast<int>(std::lround(a.frame + s * (b.frame - a.frame))), 0, frames - 1);
    p.eye = a.eye + s * (b.eye - a.eye);
    p.target = a.target + s * (b.target - a.target);
    p.fov_deg = a.fov_deg + s * (b.fov_deg - a.fov_deg);
    out.push_back(p);
  }
  return out;
}

namespace {

Eigen::Vector3d ring(const Eigen::Vector3d& c, double radius, double z, double angle) {
  return {c.x() + radius * std::cos(angle), c.y() + radius * std::sin(angle), z};
}

}  // namespace

std::vector<Keyframe> orbit_path(int frames, double fps, const Eigen::Vector3d& center, double radius,
                                 double eye_z, double target_z) {
  std::vector<Keyframe> keys;
  const double duration = std::max(1, frames - 1) / fps;
  const int steps = 72;
  const Eigen::Vector3d target(center.x(), center.y(), target_z);
  for (int i = 0; i <= steps; ++i) {
    const double s = static_cast<double>(i) / steps;
    keys.push_back({s * duration, s * (frames - 1), ring(center, radius, eye_z, 2 * M_PI * s - M_PI / 2),
                    target, 40});
  }
  return keys;
}

std::vector<Keyframe> freeze_rotate_path(int frames, double fps, const Eigen::Vector3d& center,
                                         double freeze_s, double radius, double eye_z, double target_z) {
  std::vector<Keyframe> keys;
  const double mid = (frames - 1) / 2.0;
  const double play = std::max(mid, 1.0) / fps;
  const Eigen::Vector3d target(center.x(), center.y(), target_z);
  const Eigen::Vector3d start = ring(center, radius, eye_z, -M_PI / 2);
  keys.push_back({0, 0, start, target, 40});
  const int steps = 72;
  for (int i = 0; i <= steps; ++i) {
    const double s = static_cast<double>(i) / steps;
    keys.push_back({play + s * freeze_s, mid, ring(center, radius, eye_z, 2 * M_PI * s - M_PI / 2),
                    target, 40});
  }
  keys.push_back({2 * play + freeze_s, static_cast<double>(frames - 1), start, target, 40});
  return keys;
}

}  // namespace fvv::viewer
