#include "core/builtin_motion.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace fvv::body {
namespace {

constexpr double kDeg = M_PI / 180.0;

void set_limb(const BodyModel& m, Pose* pose, int limb, const Eigen::Matrix3d& upper, double flex) {
  const LimbParams lp = m.limb_params(limb, {upper, flex});
  const int o = BodyModel::limb_param_offset(limb);
  for (int k = 0; k < 3; ++k) (*pose)[o + k] = lp.tip[k];
  (*pose)[o + 3] = lp.swivel;
}

void set_limb(const BodyModel& m, Pose* pose, int limb, double rx, double ry, double flex) {
  set_limb(m, pose, limb, rotation_from_euler(rx, ry, 0), flex);
}

}  // namespace

std::vector<Pose> builtin_walk(const BodyModel& m, const BuiltinMotionOptions& o) {
  const int n = std::max(1, static_cast<int>(std::lround(o.seconds * o.fps)));
  const double stride_s = 1.1;     // one full gait cycle (two steps)
  const double speed = 1.0;        // m/s along the circle
  const double wave_start = 0.65;  // fraction of the clip after which the right arm waves
  std::vector<Pose> poses;
  poses.reserve(n);
  for (int k = 0; k < n; ++k) {
    const double t = k / o.fps;
    const double phase = 2 * M_PI * t / stride_s;
    Pose p = m.rest_pose();
    // Root along the circle, facing the direction of travel (rest pose faces +Y).
    const double theta = speed * t / o.circle_radius;
    p[param::kRootTx] = o.circle_radius * std::cos(theta);
    p[param::kRootTy] = o.circle_radius * std::sin(theta);
    p[param::kRootRz] = theta;
    p[param::kRootRy] = 3 * kDeg * std::sin(phase);          // hips roll with the step
    p[param::kUpperTrunk + 2] = -6 * kDeg * std::sin(phase);  // counter-rotating chest
    p[param::kNeck + 2] = 4 * kDeg * std::sin(phase);
    // Legs: hip flexion, knee flexion in swing (one leg half a cycle behind the other).
    for (const auto& [limb, offset] : {std::pair{limb::kLLeg, 0.0}, std::pair{limb::kRLeg, M_PI}}) {
      const double ph = phase + offset;
      const double hip = 22 * kDeg * std::sin(ph);
      const double knee = 6 * kDeg + 45 * kDeg * std::pow(std::max(0.0, std::sin(ph + 0.9)), 2);
      set_limb(m, &p, limb, hip, 0, knee);
    }
    // Arms swing opposite to the legs; the right arm waves near the end.
    const bool waving = t > wave_start * o.seconds;
    set_limb(m, &p, limb::kLArm, -16 * kDeg * std::sin(phase), 8 * kDeg, 20 * kDeg);
    if (waving) {
      const double w = std::sin(2 * M_PI * 1.5 * t);
      // Upper arm out to the side and twisted about its own axis so the elbow bends upwards.
      const Eigen::Matrix3d upper = rotation_from_euler(0, -100 * kDeg, 0) *
                                    rotation_from_euler(0, 0, -90 * kDeg);
      set_limb(m, &p, limb::kRArm, upper, (70 + 25 * w) * kDeg);
    } else {
      set_limb(m, &p, limb::kRArm, 16 * kDeg * std::sin(phase), -8 * kDeg, 20 * kDeg);
    }
    // Feet flat on the ground: the ankle hinge undoes the shank's pitch relative to the pelvis.
    SegmentTransforms T;
    m.segment_transforms(p, &T);
    for (const auto& [shank, flex] : {std::pair{seg::kLShank, param::kLFoot},
                                      std::pair{seg::kRShank, param::kRFoot}}) {
      const Eigen::Matrix3d R = T[seg::kPelvis].R.transpose() * T[shank].R;
      p[flex] = std::clamp(std::atan2(-R(2, 1), R(2, 2)), -35 * kDeg, 35 * kDeg);
    }
    // Lowest sole on the floor.
    m.segment_transforms(p, &T);
    double zmin = std::numeric_limits<double>::max();
    for (int s : {seg::kLFoot, seg::kRFoot}) {
      for (const auto& v : m.segment_mesh(s).vertices) {
        zmin = std::min(zmin, (T[s] * v.cast<double>()).z());
      }
    }
    p[param::kRootTz] -= zmin;
    poses.push_back(p);
  }
  return poses;
}

}  // namespace fvv::body
