// Shared fixtures of the fvv_track tests: the simulated studio's 8-camera ring rig and poses.
#pragma once

#include <random>
#include <vector>

#include "core/body_model.h"
#include "core/camera.h"
#include "processor/track/energy.h"
#include "sim/rig.h"

namespace fvv::track::testing {

inline std::vector<Camera> ring_cameras(int n = 8, int width = 320, int height = 240) {
  sim::RigOptions o;
  o.cameras = n;
  o.width = width;
  o.height = height;
  return sim::make_ring_rig(o).value().cameras;
}

// A plausible pose near the initialization pose: every parameter moved by up to `scale` (metres
// for translations and limb tips, radians for angles).
inline body::Pose random_pose(const body::BodyModel& model, std::mt19937& rng, double scale) {
  std::uniform_real_distribution<double> u(-scale, scale);
  body::Pose p = model.initialization_pose();
  for (double& x : p) x += u(rng);
  p[body::param::kRootRz] += 4 * u(rng);  // any heading
  return p;
}

// The silhouettes of `pose` drawn by the naive energy (the "image" the tests compare against).
inline std::vector<BitMask> silhouettes_of(const body::BodyModel& model,
                                           const std::vector<Camera>& cams,
                                           const body::Pose& pose) {
  NaiveEnergy naive(&model, cams, 0);
  std::vector<BitMask> empty;
  for (const Camera& c : cams) empty.emplace_back(c.width(), c.height());
  if (!naive.set_silhouettes(empty).ok()) return {};
  naive.evaluate(pose);
  std::vector<BitMask> out;
  if (!naive.model_silhouettes(&out).ok()) return {};
  return out;
}

}  // namespace fvv::track::testing
