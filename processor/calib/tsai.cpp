#include "processor/calib/tsai.h"

#include <algorithm>
#include <cmath>
#include <memory>

#include <Eigen/Geometry>
#include <Eigen/SVD>

#include "processor/calib/lm.h"

namespace fvv::calib {
namespace {

// The distorted-pixel reprojection residual of Tsai's model. Parameter blocks: intrinsics
// {f, sx, cx, cy, kappa1}, rotation (angle-axis, cam_from_target), (Tx, Ty), (Tz).
struct TsaiResidual {
  TsaiResidual(const Eigen::Vector3d& X, const Eigen::Vector2d& uv) : X_(X), uv_(uv) {}

  template <typename T>
  bool operator()(const T* intr, const T* aa, const T* txy, const T* tz, T* residual) const {
    const T p[3] = {T(X_.x()), T(X_.y()), T(X_.z())};
    T xc[3];
    lm::angle_axis_rotate(aa, p, xc);
    xc[0] += txy[0];
    xc[1] += txy[1];
    xc[2] += tz[0];
    const T xu = xc[0] / xc[2], yu = xc[1] / xc[2];
    // Undistorted -> distorted: x_d = s x_u with kappa1 r_u^2 s^3 + s - 1 = 0 (the cubic of
    // core/camera.h divided by r_u), solved by Newton from s = 1; the derivative is clamped so
    // that a point beyond the fold of a negative kappa1 stays finite.
    const T c = intr[4] * (xu * xu + yu * yu);
    T s(1.0);
    for (int k = 0; k < 8; ++k) {
      const T g = c * s * s * s + s - T(1.0);
      T dg = T(3.0) * c * s * s + T(1.0);
      if (dg < T(0.1)) dg = T(0.1);
      s -= g / dg;
    }
    residual[0] = intr[1] * intr[0] * s * xu + intr[2] - T(uv_.x());
    residual[1] = intr[0] * s * yu + intr[3] - T(uv_.y());
    return true;
  }

 private:
  Eigen::Vector3d X_;
  Eigen::Vector2d uv_;
};

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& M) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0) {
    Eigen::Matrix3d U = svd.matrixU();
    U.col(2) *= -1;
    R = U * svd.matrixV().transpose();
  }
  return R;
}

// f and Tz from x_cam = f-free projection: Xd (w + Tz) = f x, Yd (w + Tz) = f y, with
// (x, y, w) = rows of R applied to the point plus (Tx, Ty, 0). Least squares over both axes.
bool solve_f_tz(const PointView& v, const std::vector<Eigen::Vector2d>& d, const Eigen::Matrix3d& R,
                const Eigen::Vector2d& txy, double* f, double* tz) {
  const int n = static_cast<int>(v.object.size());
  Eigen::MatrixXd A(2 * n, 2);
  Eigen::VectorXd b(2 * n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d q = R * v.object[i];
    A(2 * i, 0) = q.x() + txy.x();
    A(2 * i, 1) = -d[i].x();
    b(2 * i) = d[i].x() * q.z();
    A(2 * i + 1, 0) = q.y() + txy.y();
    A(2 * i + 1, 1) = -d[i].y();
    b(2 * i + 1) = d[i].y() * q.z();
  }
  const Eigen::Vector2d sol = A.colPivHouseholderQr().solve(b);
  if (!sol.allFinite()) return false;
  *f = sol.x();
  *tz = sol.y();
  return true;
}

double rms_of(const lm::Problem& problem) {
  int n = 0;
  const double cost = problem.cost(&n);
  return n > 0 ? std::sqrt(2 * cost / (n / 2)) : 0.0;
}

// The linear stages' result; the pose is cam_from_target = cam_from_plane * plane_from_target.
TsaiResult linear_result(double f, double sx, double cx, double cy, bool coplanar,
                         const Eigen::Matrix3d& R, const Eigen::Vector2d& txy, double tz,
                         const PlaneFrame& plane) {
  TsaiResult out;
  out.f = f;
  out.sx = sx;
  out.cx = cx;
  out.cy = cy;
  out.coplanar = coplanar;
  out.poses.push_back({R * plane.R.transpose(),
                       Eigen::Vector3d(txy.x(), txy.y(), tz) - R * plane.R.transpose() * plane.origin});
  return out;
}

}  // namespace

Result<PlaneFrame> fit_plane_frame(const std::vector<Eigen::Vector3d>& points) {
  if (points.size() < 3) {
    return make_error(ErrorCode::kInvalidArgument, "degenerate point set: {} points (need at least 3)",
                      points.size());
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : points) mean += p;
  mean /= static_cast<double>(points.size());
  Eigen::Matrix3d C = Eigen::Matrix3d::Zero();
  for (const auto& p : points) C += (p - mean) * (p - mean).transpose();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(C, Eigen::ComputeFullU);
  const Eigen::Vector3d s = svd.singularValues().cwiseSqrt();
  if (!(s(1) > 1e-6 * s(0)) || !(s(0) > 0)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "degenerate point set: the {} points lie on one line", points.size());
  }
  PlaneFrame out;
  out.coplanar = s(2) <= 1e-6 * s(0);
  if (!out.coplanar) return out;
  // Already in the z = 0 plane of the target frame (chessboards): keep the target frame.
  double max_z = 0;
  for (const auto& p : points) max_z = std::max(max_z, std::abs(p.z()));
  if (max_z <= 1e-9 * std::max(1.0, s(0))) return out;
  Eigen::Matrix3d R = svd.matrixU();
  if (R.determinant() < 0) R.col(2) *= -1;
  out.R = R;
  out.origin = mean;
  return out;
}

Result<TsaiResult> tsai_linear(const PointView& view, double cx, double cy, double sx) {
  FVV_ASSIGN_OR_RETURN(PlaneFrame plane, fit_plane_frame(view.object));
  const int n = static_cast<int>(view.object.size());
  // Points in the plane frame (coplanar) or as they are.
  PointView v = view;
  for (auto& p : v.object) p = plane.R.transpose() * (p - plane.origin);
  if (plane.coplanar && n < 5) {
    return make_error(ErrorCode::kInvalidArgument,
                      "view '{}': degenerate point set: {} coplanar points (Tsai needs at least 5)",
                      view.name, n);
  }
  if (!plane.coplanar && n < 7) {
    return make_error(ErrorCode::kInvalidArgument,
                      "view '{}': degenerate point set: {} points (Tsai needs at least 7)", view.name, n);
  }
  Eigen::Matrix3d R;
  Eigen::Vector2d txy;
  std::vector<Eigen::Vector2d> d(n);  // (Xd, Yd): pixels from the principal point, x divided by sx
  // The point farthest from the centre decides the sign.
  int far = 0;
  for (int i = 0; i < n; ++i) {
    if ((view.image[i] - Eigen::Vector2d(cx, cy)).squaredNorm() >
        (view.image[far] - Eigen::Vector2d(cx, cy)).squaredNorm()) {
      far = i;
    }
  }
  if (plane.coplanar) {
    Eigen::MatrixXd A(n, 6);
    for (int i = 0; i < n; ++i) {
      d[i] = {(view.image[i].x() - cx) / sx, view.image[i].y() - cy};
      const double X = v.object[i].x(), Y = v.object[i].y();
      A.row(i) << -d[i].y() * X, -d[i].y() * Y, -d[i].y(), d[i].x() * X, d[i].x() * Y, d[i].x();
    }
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
    const Eigen::VectorXd sv = svd.singularValues();
    if (!(sv(4) > 1e-10 * sv(0))) {
      return make_error(ErrorCode::kInvalidArgument,
                        "view '{}': degenerate point set: the radial alignment system has rank < 5",
                        view.name);
    }
    const Eigen::VectorXd a = svd.matrixV().col(5);
    // Tsai's closed form for Ty^2 given (r1, r2, r4, r5) / Ty, here applied to the unscaled
    // null vector: it returns the square of the factor that makes the rows of R unit vectors.
    const double a1 = a(0), a2 = a(1), a4 = a(3), a5 = a(4);
    const double sr = a1 * a1 + a2 * a2 + a4 * a4 + a5 * a5;
    const double det = a1 * a5 - a4 * a2;
    double k2;
    if (std::abs(det) > 1e-12 * sr) {
      k2 = (sr - std::sqrt(std::max(0.0, sr * sr - 4 * det * det))) / (2 * det * det);
    } else {
      k2 = 1.0 / std::max(a1 * a1 + a2 * a2, a4 * a4 + a5 * a5);
    }
    double k = std::sqrt(k2);
    auto cam_xy = [&](double kk, int i) {
      const double X = v.object[i].x(), Y = v.object[i].y();
      return Eigen::Vector2d(kk * (a(0) * X + a(1) * Y + a(2)), kk * (a(3) * X + a(4) * Y + a(5)));
    };
    const Eigen::Vector2d q = cam_xy(k, far);
    if (q.x() * d[far].x() < 0 || q.y() * d[far].y() < 0) k = -k;
    const double r1 = k * a1, r2 = k * a2, r4 = k * a4, r5 = k * a5;
    const double r3 = std::sqrt(std::max(0.0, 1 - r1 * r1 - r2 * r2));
    double r6 = std::sqrt(std::max(0.0, 1 - r4 * r4 - r5 * r5));
    if (r1 * r4 + r2 * r5 > 0) r6 = -r6;
    txy = {k * a(2), k * a(5)};
    auto rotation = [&](double s3, double s6) {
      Eigen::Matrix3d M;
      const Eigen::Vector3d row0(r1, r2, s3), row1(r4, r5, s6);
      M.row(0) = row0.transpose();
      M.row(1) = row1.transpose();
      M.row(2) = row0.cross(row1).transpose();
      return nearest_rotation(M);
    };
    R = rotation(r3, r6);
    double f = 0, tz = 0;
    if (!solve_f_tz(v, d, R, txy, &f, &tz)) {
      return make_error(ErrorCode::kInvalidArgument, "view '{}': degenerate point set (f, Tz)", view.name);
    }
    if (f < 0) {  // Tsai: the wrong sign of r3 and r6
      R = rotation(-r3, -r6);
      if (!solve_f_tz(v, d, R, txy, &f, &tz)) {
        return make_error(ErrorCode::kInvalidArgument, "view '{}': degenerate point set (f, Tz)",
                          view.name);
      }
    }
    TsaiResult out = linear_result(f, sx, cx, cy, true, R, txy, tz, plane);
    if (!(f > 0) || !(tz > 0)) {
      return make_error(ErrorCode::kInvalidArgument,
                        "view '{}': degenerate point set: the linear stage found f = {:.4g}, Tz = {:.4g} "
                        "(the target is probably parallel to the image plane or too small in the view)",
                        view.name, f, tz);
    }
    return out;
  }

  // Non-coplanar: 8 unknowns up to scale, sx among them.
  Eigen::MatrixXd A(n, 8);
  for (int i = 0; i < n; ++i) {
    const double xd = view.image[i].x() - cx, yd = view.image[i].y() - cy;
    const Eigen::Vector3d& P = v.object[i];
    A.row(i) << -yd * P.x(), -yd * P.y(), -yd * P.z(), -yd, xd * P.x(), xd * P.y(), xd * P.z(), xd;
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::VectorXd sv = svd.singularValues();
  if (!(sv(6) > 1e-10 * sv(0))) {
    return make_error(ErrorCode::kInvalidArgument,
                      "view '{}': degenerate point set: the radial alignment system has rank < 7",
                      view.name);
  }
  Eigen::VectorXd a = svd.matrixV().col(7);
  const double lam = a.segment<3>(4).norm();
  const double sx_est = a.segment<3>(0).norm() / lam;
  Eigen::Vector3d row0 = a.segment<3>(0) / (lam * sx_est), row1 = a.segment<3>(4) / lam;
  double tx = a(3) / (lam * sx_est), ty = a(7) / lam;
  for (int i = 0; i < n; ++i) d[i] = {(view.image[i].x() - cx) / sx_est, view.image[i].y() - cy};
  const double qx = row0.dot(v.object[far]) + tx, qy = row1.dot(v.object[far]) + ty;
  if (qx * d[far].x() < 0 || qy * d[far].y() < 0) {
    row0 = -row0;
    row1 = -row1;
    tx = -tx;
    ty = -ty;
  }
  Eigen::Matrix3d M;
  M.row(0) = row0.transpose();
  M.row(1) = row1.transpose();
  M.row(2) = row0.cross(row1).transpose();
  R = nearest_rotation(M);
  txy = {tx, ty};
  double f = 0, tz = 0;
  if (!solve_f_tz(v, d, R, txy, &f, &tz) || !(f > 0) || !(tz > 0)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "view '{}': degenerate point set: the linear stage found f = {:.4g}, Tz = {:.4g} "
                      "(is the target frame left-handed?)",
                      view.name, f, tz);
  }
  return linear_result(f, sx_est, cx, cy, false, R, txy, tz, plane);
}

Result<TsaiResult> tsai_calibrate(const std::vector<PointView>& views, int width, int height,
                                  double sx) {
  if (views.empty()) return make_error(ErrorCode::kInvalidArgument, "too few views: none");
  const double cx0 = 0.5 * (width - 1), cy0 = 0.5 * (height - 1);
  std::vector<TsaiResult> linear;
  bool coplanar = true;
  for (const auto& v : views) {
    FVV_ASSIGN_OR_RETURN(TsaiResult r, tsai_linear(v, cx0, cy0, sx));
    coplanar &= r.coplanar;
    linear.push_back(std::move(r));
  }
  // Shared intrinsics start from the median of the views' linear estimates.
  std::vector<double> fs, sxs;
  for (const auto& r : linear) {
    fs.push_back(r.f);
    sxs.push_back(r.sx);
  }
  std::nth_element(fs.begin(), fs.begin() + fs.size() / 2, fs.end());
  std::nth_element(sxs.begin(), sxs.begin() + sxs.size() / 2, sxs.end());
  double intr[5] = {fs[fs.size() / 2], coplanar ? sx : sxs[sxs.size() / 2], cx0, cy0, 0.0};
  const size_t nv = views.size();
  std::vector<std::array<double, 3>> aa(nv);
  std::vector<std::array<double, 2>> txy(nv);
  std::vector<double> tz(nv);
  for (size_t i = 0; i < nv; ++i) {
    const Eigen::AngleAxisd rot(linear[i].poses[0].R);
    const Eigen::Vector3d a = rot.angle() * rot.axis();
    aa[i] = {a.x(), a.y(), a.z()};
    txy[i] = {linear[i].poses[0].t.x(), linear[i].poses[0].t.y()};
    tz[i] = linear[i].poses[0].t.z();
  }

  lm::Problem problem;
  problem.add_block(intr, 5);
  for (size_t i = 0; i < nv; ++i) {
    problem.add_block(aa[i].data(), 3);
    problem.add_block(txy[i].data(), 2);
    problem.add_block(&tz[i], 1);
    for (size_t k = 0; k < views[i].object.size(); ++k) {
      problem.add_term(std::make_unique<lm::AutoDiffTerm<TsaiResidual, 2, 5, 3, 2, 1>>(
                           TsaiResidual(views[i].object[k], views[i].image[k])),
                       {intr, aa[i].data(), txy[i].data(), &tz[i]});
    }
  }
  TsaiResult out;
  out.coplanar = coplanar;
  out.stages.push_back({"linear (radial alignment, f, Tz)", rms_of(problem)});

  lm::Options so;
  so.max_iterations = 200;
  // Stage 3 of Tsai: f, Tz and kappa1; R, Tx, Ty, sx and the principal point fixed.
  problem.set_constant_entries(intr, {1, 2, 3});
  for (size_t i = 0; i < nv; ++i) {
    problem.set_constant(aa[i].data());
    problem.set_constant(txy[i].data());
  }
  problem.solve(so);
  out.stages.push_back({"non-linear: f, Tz, kappa1", rms_of(problem)});

  // Everything the data determine: one planar view cannot separate sx and the principal point
  // from the pose (they stay at their given values).
  const bool single_planar = coplanar && nv == 1;
  if (!single_planar) problem.set_variable(intr);
  for (size_t i = 0; i < nv; ++i) {
    problem.set_variable(aa[i].data());
    problem.set_variable(txy[i].data());
  }
  problem.solve(so);
  out.stages.push_back({single_planar ? "non-linear: all but sx, cx, cy (one planar view)"
                                      : "non-linear: all parameters",
                        rms_of(problem)});
  if (!(intr[0] > 0) || !(intr[1] > 0) || !std::isfinite(intr[4])) {
    return make_error(ErrorCode::kInvalidArgument,
                      "degenerate point set: the refinement diverged (f = {:.4g}, sx = {:.4g})", intr[0],
                      intr[1]);
  }
  out.f = intr[0];
  out.sx = intr[1];
  out.cx = intr[2];
  out.cy = intr[3];
  out.kappa1 = intr[4];
  for (size_t i = 0; i < nv; ++i) {
    const Eigen::Vector3d a(aa[i][0], aa[i][1], aa[i][2]);
    TsaiPose p;
    p.R = a.norm() > 0 ? Eigen::AngleAxisd(a.norm(), a.normalized()).toRotationMatrix()
                       : Eigen::Matrix3d::Identity();
    p.t = {txy[i][0], txy[i][1], tz[i]};
    out.poses.push_back(p);
  }

  // Uncertainties: covariance of the intrinsics from the Jacobian at the optimum, scaled by the
  // residual variance.
  const Eigen::MatrixXd C = problem.covariance({{intr, 0}, {intr, 1}, {intr, 2}, {intr, 3}, {intr, 4}});
  auto sd = [&](int k) { return std::sqrt(std::max(0.0, C(k, k))); };
  out.sd_f = sd(0);
  out.sd_sx = sd(1);
  out.sd_cx = sd(2);
  out.sd_cy = sd(3);
  out.sd_kappa1 = sd(4);
  // fx = sx f: first-order propagation.
  const double j0 = intr[1], j1 = intr[0];
  out.sd_fx = std::sqrt(std::max(0.0, j0 * j0 * C(0, 0) + 2 * j0 * j1 * C(0, 1) + j1 * j1 * C(1, 1)));
  return out;
}

}  // namespace fvv::calib
