#include "sim/take.h"

#include <algorithm>
#include <cmath>
#include <random>

#include <Eigen/Geometry>

#include "core/builtin_motion.h"
#include "core/retarget.h"
#include "sim/sensor.h"

namespace fvv::sim {
namespace {

using body::Pose;

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

// Varies the actor's widths within human ranges, symmetric left/right.
body::Shape vary_shape(body::Shape shape, uint64_t seed) {
  std::mt19937_64 rng(seed * 31 + 5);
  std::normal_distribution<double> n(0.0, 1.0);
  auto clampw = [](double v) { return std::clamp(v, 0.85, 1.18); };
  const double build = clampw(1.0 + 0.06 * n(rng));  // overall slim or stocky
  for (int s = 0; s < body::kNumSegments; ++s) {
    const int mirror = (s >= body::seg::kRUpperArm && s <= body::seg::kRHand) ||
                       (s >= body::seg::kRThigh && s <= body::seg::kRFoot);
    if (mirror) {
      shape.bezier[s] = shape.bezier[s - 3];
      continue;
    }
    for (int axis = 0; axis < 2; ++axis) {
      const double base = clampw(build * (1.0 + 0.04 * n(rng)));
      for (int k = 0; k < 4; ++k) {
        shape.bezier[s][axis][k] *= clampw(base * (1.0 + 0.03 * n(rng)));
      }
    }
  }
  return shape;
}

Result<TakePlan> plan(body::BodyModel actor, std::vector<Pose> motion_poses,
                      const TakeOptions& o, TakePlan out, bool vary) {
  FVV_TRY(o.check());
  if (motion_poses.empty()) return make_error(ErrorCode::kInvalidArgument, "the motion is empty");
  const int available = static_cast<int>(motion_poses.size());
  const int n_motion = o.frames > 0 ? o.frames : available;
  if (n_motion > available) {
    return make_error(ErrorCode::kOutOfRange,
                      "--frames {}: the motion '{}' has only {} frames at {} fps ({:.1f} s)",
                      o.frames, out.motion_name, available, o.fps, available / o.fps);
  }
  out.options = o;
  // Centre the used part of the motion's path on the capture volume.
  motion_poses.resize(n_motion);
  Eigen::Vector2d lo(1e9, 1e9), hi(-1e9, -1e9);
  for (const Pose& p : motion_poses) {
    const Eigen::Vector2d xy(p[body::param::kRootTx], p[body::param::kRootTy]);
    lo = lo.cwiseMin(xy);
    hi = hi.cwiseMax(xy);
  }
  const Eigen::Vector2d mid = 0.5 * (lo + hi);
  for (Pose& p : motion_poses) {
    p[body::param::kRootTx] -= mid.x();
    p[body::param::kRootTy] -= mid.y();
  }
  out.path_extent_m = (hi - lo).norm();
  out.actor_shape = vary ? vary_shape(actor.shape(), o.seed) : actor.shape();
  actor.set_shape(out.actor_shape);

  // Standing and the initialization pose, where and how the motion starts.
  const Pose& first = motion_poses.front();
  auto placed = [&](Pose p) {
    const double z_rest = p[body::param::kRootTz];
    p[body::param::kRootTx] = first[body::param::kRootTx];
    p[body::param::kRootTy] = first[body::param::kRootTy];
    p[body::param::kRootRz] = first[body::param::kRootRz];
    p[body::param::kRootTz] = z_rest;
    return p;
  };
  const Pose stand = placed(actor.default_pose());
  const Pose init = placed(actor.initialization_pose());
  const int n_stand = std::max(1, static_cast<int>(std::lround(o.stand_s * o.fps)));
  const int n_step = std::max(1, static_cast<int>(std::lround(o.step_s * o.fps)));
  const int n_hold = std::max(1, static_cast<int>(std::lround(o.hold_s * o.fps)));
  const int n_blend = static_cast<int>(std::lround(o.blend_s * o.fps));
  for (int k = 0; k < n_stand; ++k) out.poses.push_back(stand);
  for (int k = 1; k <= n_step; ++k) out.poses.push_back(body::blend_poses(stand, init, smoothstep(double(k) / n_step)));
  out.init_frame = static_cast<int>(out.poses.size()) + n_hold / 2;
  for (int k = 0; k < n_hold; ++k) out.poses.push_back(init);
  out.motion_first_frame = static_cast<int>(out.poses.size());
  for (int k = 0; k < n_motion; ++k) {
    const double w = n_blend > 0 ? smoothstep(double(k + 1) / n_blend) : 1.0;
    out.poses.push_back(w < 1.0 ? body::blend_poses(init, motion_poses[k], w) : motion_poses[k]);
  }

  // Ground-truth cameras with the colour gains that undo each camera's response.
  RigOptions rig_options = o.rig;
  rig_options.seed = o.seed;
  FVV_ASSIGN_OR_RETURN(out.rig, make_ring_rig(rig_options));
  for (size_t i = 0; i < out.rig.cameras.size(); ++i) {
    FVV_TRY(out.rig.cameras[i].set_color_gains(
        SensorResponse::from_seed(o.seed, static_cast<int>(i)).correction_gains()));
  }

  // Calibration: the board faces the cameras in turn, moved and tilted through the volume.
  std::mt19937_64 rng(o.seed * 7 + 3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double bw = (o.board_cols - 2) * o.board_square_m;  // inner-corner extent
  const double bh = (o.board_rows - 2) * o.board_square_m;
  for (int i = 0; i < o.board_views; ++i) {
    const Camera& cam = out.rig.cameras[i % out.rig.cameras.size()];
    const Eigen::Vector3d centre(0.45 * u(rng), 0.45 * u(rng), 1.1 + 0.35 * u(rng));
    // Board normal towards the camera, tilted up to 30 degrees about random axes.
    Eigen::Vector3d n = (cam.center() - centre).normalized();
    n = Eigen::AngleAxisd(0.5 * u(rng), Eigen::Vector3d::UnitZ()) * n;
    Eigen::Vector3d x = Eigen::Vector3d::UnitZ().cross(n).normalized();  // horizontal
    Eigen::Vector3d y = n.cross(x);                                         // down the board
    const Eigen::Matrix3d tilt =
        Eigen::AngleAxisd(0.35 * u(rng), x).toRotationMatrix() *
        Eigen::AngleAxisd(0.35 * u(rng), n).toRotationMatrix();
    Eigen::Matrix3d R;
    R << x, -y, n;  // board y runs up so that z = x cross y points at the camera
    R = tilt * R;
    BoardPose b;
    b.R = R;
    b.square_m = o.board_square_m;
    b.t = centre - R * Eigen::Vector3d(0.5 * bw, 0.5 * bh, 0);
    out.boards.push_back(b);
  }
  // Close views: the board 1.1-1.9 m in front of a camera, off its axis by up to 0.8 of the half
  // field of view, tilted up to 46 degrees about each in-plane axis, drawn again (up to 200 times)
  // until the whole pattern and half its white margin lie inside the image: every view is found,
  // and over its views the pattern reaches out to the image's corners at many angles (the
  // principal point, distortion and tangential terms are pinned down by such views).
  for (int i = 0; i < o.close_views; ++i) {
    const Camera& cam = out.rig.cameras[i % out.rig.cameras.size()];
    const Eigen::Vector3d axis = cam.optical_axis();
    const Eigen::Vector3d right = axis.cross(Eigen::Vector3d::UnitZ()).normalized();
    const Eigen::Vector3d up = right.cross(axis).normalized();
    const double half_w = std::atan(0.5 * cam.width() / cam.intrinsics().fx);
    const double half_h = std::atan(0.5 * cam.height() / cam.intrinsics().fy);
    BoardPose b;
    b.square_m = o.board_square_m;
    for (int attempt = 0; attempt < 200; ++attempt) {
      const double dist = 1.5 + 0.4 * u(rng);
      const Eigen::Vector3d centre = cam.center() + dist * axis +
                                     dist * std::tan(0.8 * half_w * u(rng)) * right +
                                     dist * std::tan(0.8 * half_h * u(rng)) * up;
      const Eigen::Vector3d n = (cam.center() - centre).normalized();
      const Eigen::Vector3d x = Eigen::Vector3d::UnitZ().cross(n).normalized();
      const Eigen::Vector3d y = n.cross(x);
      const Eigen::Matrix3d tilt = Eigen::AngleAxisd(0.8 * u(rng), x).toRotationMatrix() *
                                   Eigen::AngleAxisd(0.8 * u(rng), y).toRotationMatrix() *
                                   Eigen::AngleAxisd(0.5 * u(rng), n).toRotationMatrix();
      Eigen::Matrix3d R;
      R << x, -y, n;  // as the views in the middle of the volume
      b.R = tilt * R;
      b.t = centre - b.R * Eigen::Vector3d(0.5 * bw, 0.5 * bh, 0);
      // The pattern's outer squares and half the one-square margin, 2 px inside the image.
      bool inside = true;
      const double m = 1.5 * o.board_square_m;
      for (const double bx : {-m, bw + m}) {
        for (const double by : {-m, bh + m}) {
          const auto px = cam.project(b.R * Eigen::Vector3d(bx, by, 0) + b.t);
          inside = inside && px && px->x() > 2 && px->y() > 2 && px->x() < cam.width() - 3 &&
                   px->y() < cam.height() - 3;
        }
      }
      if (inside) break;
    }
    out.boards.push_back(b);
  }
  // The large board flat on the floor, centred on the origin, columns along +X.
  BoardPose floor;
  floor.on_floor = true;
  floor.square_m = o.floor_square_m;
  floor.t = Eigen::Vector3d(-0.5 * (o.board_cols - 2) * o.floor_square_m,
                            -0.5 * (o.board_rows - 2) * o.floor_square_m, 0.001);
  out.boards.push_back(floor);
  out.white_frame = static_cast<int>(out.boards.size());
  return out;
}

}  // namespace

Status TakeOptions::check() const {
  FVV_TRY(rig.check());
  if (!(fps >= 1 && fps <= 240)) {
    return make_error(ErrorCode::kOutOfRange, "--fps {}: must be 1 to 240", fps);
  }
  if (frames < 0) return make_error(ErrorCode::kOutOfRange, "--frames {}: must be >= 0", frames);
  if (background_frames < 1 || board_views < 0 || close_views < 0 || board_cols < 3 || board_rows < 3) {
    return make_error(ErrorCode::kOutOfRange, "take options out of range");
  }
  return {};
}

Result<TakePlan> plan_take(const motion::BvhMotion& motion, const std::string& motion_name,
                           const TakeOptions& o, const body::BodyModel* given) {
  FVV_TRY(o.check());
  body::BodyModel actor = given ? *given : body::BodyModel::generic();
  body::RetargetOptions ro;
  ro.fps = o.fps;
  ro.fit_shape = given == nullptr;
  auto retargeted = body::retarget(motion, &actor, ro);
  if (!retargeted.ok()) return retargeted.error().with_context("motion " + motion_name);
  body::RetargetResult r = std::move(*retargeted);
  TakePlan out;
  out.motion_name = motion_name;
  out.joint_map = r.map.name;
  return plan(std::move(actor), std::move(r.poses), o, std::move(out), given == nullptr);
}

Result<TakePlan> plan_builtin_take(const TakeOptions& o, const body::BodyModel* given) {
  FVV_TRY(o.check());
  body::BodyModel actor = given ? *given : body::BodyModel::generic();
  // A shorter, stockier actor than the generic model.
  body::Shape shape;
  for (int s : {body::seg::kLThigh, body::seg::kRThigh, body::seg::kLShank, body::seg::kRShank}) {
    shape.bone_scale[s] = 0.95;
  }
  for (int s : {body::seg::kLowerTrunk, body::seg::kUpperTrunk}) shape.bone_scale[s] = 1.04;
  if (!given) actor.set_shape(shape);
  body::BuiltinMotionOptions mo;
  mo.fps = o.fps;
  mo.seconds = o.frames > 0 ? o.frames / o.fps : 6.0;
  mo.circle_radius = 0.6;  // inside the volume every camera sees
  TakePlan out;
  out.motion_name = "builtin-walk";
  out.joint_map = "none";
  auto poses = body::builtin_walk(actor, mo);
  return plan(std::move(actor), std::move(poses), o, std::move(out), given == nullptr);
}

}  // namespace fvv::sim
