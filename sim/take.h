// The plan of a simulated take: who stands where at every frame, before anything is rendered.
//
// A take has three parts, each recorded by every camera into its own frame log:
//  - background/: the empty studio (for the background model);
//  - calibration/: a chessboard moved through the volume (facing the cameras in turn, tilted),
//    then laid flat on the floor at the origin (it fixes the world frame), then a white reference
//    column for colour calibration;
//  - the camera logs proper: the actor stands relaxed, steps into the initialization pose of
//    section 5.2 (arms and legs bent) and holds it, then blends into the BVH motion (retargeted
//    onto the actor), sampled at the capture rate. `frames` counts the frames after the held
//    initialization pose; frame numbers are those of the camera logs and of truth/poses.jsonl.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/body_model.h"
#include "core/bvh.h"
#include "core/calibration_io.h"
#include "core/result.h"
#include "sim/rig.h"

namespace fvv::sim {

struct TakeOptions {
  RigOptions rig;
  double fps = 15;             // capture rate
  int frames = 0;              // frames after the initialization pose; 0 = the whole motion
  uint64_t seed = 1;           // actor shape and look, camera variation, noise
  int background_frames = 5;
  // Chessboard poses (plus one on the floor): board_views in the middle of the volume, facing
  // the cameras in turn (seen by several at once: the rig's extrinsics), and close_views close
  // to each camera in turn, strongly tilted and off-centre so that they fill its image
  // (intrinsics: focal length, principal point and distortion are only pinned down by such views).
  int board_views = 24;
  int close_views = 144;
  int board_cols = 8, board_rows = 6;  // squares; inner corners (cols-1) x (rows-1)
  double board_square_m = 0.13;        // the hand-held board
  double floor_square_m = 0.25;        // the same pattern, printed large, laid on the floor
  double stand_s = 0.6;        // relaxed standing before stepping into the initialization pose
  double step_s = 1.0;         // blend from standing into the initialization pose
  double hold_s = 0.6;         // the held initialization pose
  double blend_s = 1.0;        // blend from the initialization pose into the motion
  Status check() const;
};

// A rigid board pose: world_from_board, board frame x right along the columns, y along the rows,
// z out of the printed face; the first inner corner at the origin.
struct BoardPose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double square_m = 0.13;
  bool on_floor = false;
};

struct TakePlan {
  TakeOptions options;
  CameraRig rig;                       // ground truth calibration (colour gains included)
  body::Shape actor_shape;             // the actor's true shape (differs from the generic model)
  std::vector<body::Pose> poses;       // one per camera-log frame
  int init_frame = 0;                  // a frame of the held initialization pose
  int motion_first_frame = 0;          // first frame after the held initialization pose
  std::vector<BoardPose> boards;       // calibration/ frames 0..boards.size()-1
  int white_frame = 0;                 // calibration/ frame index of the white reference column
  std::string motion_name;             // the BVH file's stem
  std::string joint_map;               // the retargeting table used
  double path_extent_m = 0;            // diagonal of the actor's path (centred on the origin)
};

// Plans a take of `motion` (read already) with the options. The actor's shape: bone lengths
// fitted to the BVH skeleton by retargeting, then limb widths and proportions varied by the seed
// within human ranges.
// With `actor` given (e.g. the model fitted to a loaded mesh), the motion is retargeted onto that
// model's shape as it is, and the shape is not varied.
Result<TakePlan> plan_take(const motion::BvhMotion& motion, const std::string& motion_name,
                           const TakeOptions& options, const body::BodyModel* actor = nullptr);
// The same with fvv's built-in walk (no data file needed).
Result<TakePlan> plan_builtin_take(const TakeOptions& options,
                                   const body::BodyModel* actor = nullptr);

}  // namespace fvv::sim
