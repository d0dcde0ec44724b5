#include "sim/rig.h"

#include <cmath>
#include <random>

#include <Eigen/Geometry>
#include <fmt/format.h>

namespace fvv::sim {

Status RigOptions::check() const {
  if (cameras < 1 || cameras > 64) {
    return make_error(ErrorCode::kOutOfRange, "--cameras {}: must be 1 to 64", cameras);
  }
  if (width < 16 || height < 16 || width > 8192 || height > 8192) {
    return make_error(ErrorCode::kOutOfRange, "--size {}x{}: each side must be 16 to 8192 pixels",
                      width, height);
  }
  if (!(radius_m > 0.5) || !(vfov_deg > 5 && vfov_deg < 150)) {
    return make_error(ErrorCode::kOutOfRange, "camera ring radius {} m or field of view {} deg "
                      "out of range", radius_m, vfov_deg);
  }
  return {};
}

Result<CameraRig> make_ring_rig(const RigOptions& o) {
  FVV_TRY(o.check());
  std::mt19937_64 rng(o.seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  CameraRig rig;
  for (int i = 0; i < o.cameras; ++i) {
    // Position on the ring, counter-clockwise from +Y: cam0 faces an actor in the rest pose.
    const double angle = M_PI / 2 + 2 * M_PI * i / o.cameras + 0.04 * n01(rng);
    const double r = o.radius_m * (1 + 0.03 * n01(rng));
    const double h = (i % 2 ? o.high_height_m : o.low_height_m) + 0.04 * n01(rng);
    const Eigen::Vector3d centre(r * std::cos(angle), r * std::sin(angle), h);
    const Eigen::Vector3d target(0.05 * n01(rng), 0.05 * n01(rng), o.target_height_m);
    // Camera axes in the world: z forward to the target, x right, y down (OpenCV).
    const Eigen::Vector3d z = (target - centre).normalized();
    Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ());
    x.normalize();
    const Eigen::Vector3d y = z.cross(x);
    // A slight roll, as a camera on a real mount has.
    const double roll = 0.01 * n01(rng);
    const Eigen::Vector3d xr = std::cos(roll) * x + std::sin(roll) * y;
    const Eigen::Vector3d yr = z.cross(xr);
    Eigen::Matrix3d R;  // cam_from_world: rows are the camera axes in world coordinates
    R.row(0) = xr.transpose();
    R.row(1) = yr.transpose();
    R.row(2) = z.transpose();
    const Eigen::Vector3d t = -R * centre;

    const double f = 0.5 * o.height / std::tan(0.5 * o.vfov_deg * M_PI / 180) * (1 + 0.02 * n01(rng));
    Intrinsics K{f * (1 + 0.002 * n01(rng)), f, 0.5 * (o.width - 1) + 0.01 * o.width * n01(rng),
                 0.5 * (o.height - 1) + 0.01 * o.height * n01(rng)};
    auto dist = Distortion::opencv({o.k1 * (1 + 0.15 * n01(rng)), 0.04 * (1 + 0.3 * n01(rng)),
                                    2e-4 * n01(rng), 2e-4 * n01(rng), 0.0});
    FVV_TRY(dist);
    FVV_ASSIGN_OR_RETURN(Camera cam,
                         Camera::create(fmt::format("cam{}", i), o.width, o.height, K, *dist, R, t));
    rig.cameras.push_back(std::move(cam));
  }
  return rig;
}

}  // namespace fvv::sim
