// The simulated studio's cameras: N calibrated cameras on a ring around the capture volume, at
// roughly equal angles and alternating heights, convergent on its centre, with realistic
// intrinsics and mild radial distortion. The result is the ground-truth calibration.json.
#pragma once

#include <cstdint>

#include "core/calibration_io.h"
#include "core/result.h"

namespace fvv::sim {

struct RigOptions {
  int cameras = 8;              // 1..64
  int width = 320;              // pixels
  int height = 240;             // pixels
  double radius_m = 3.6;        // distance of the cameras from the centre of the volume
  double low_height_m = 1.25;   // even cameras
  double high_height_m = 2.05;  // odd cameras
  double target_height_m = 0.9; // where the optical axes converge above the floor centre
  double vfov_deg = 50;         // vertical field of view
  double k1 = -0.12;            // mean radial distortion (OpenCV k1), varied per camera
  uint64_t seed = 1;            // per-camera variation of angle, radius, height, intrinsics
  Status check() const;
};

// Cameras "cam0".."camN-1"; cam0 looks along +Y (at the actor's front in the rest pose).
Result<CameraRig> make_ring_rig(const RigOptions& options);

}  // namespace fvv::sim
