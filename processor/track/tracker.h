// Marker-free motion capture by silhouette fitting (sections 5.2 and 5.3 of the paper): the
// body model is initialized on the initialization pose (global position by grid search, then
// segment scales and widths alternating with the pose, shape then fixed) and tracked frame by
// frame from the previous pose through a hierarchy of small searches on the XOR energy:
//   1. root translation and rotation (pattern search, pyramid level 1 then 0),
//   2. lower trunk, upper trunk and head (pattern search),
//   3. each arm and leg: a grid over its 4 limb parameters (tip position, swivel) keeping only
//      valid poses (tip and middle joint inside every silhouette), then a downhill step,
//   4. hands and feet (1-D search),
// with search ranges adapted to the last two frames' motion. A frame whose energy jumps above
// `lost_factor` times the recent median is "lost": the hierarchy is re-run from the previous
// pose with ranges widened and a root grid search, and the better result kept. An arm whose elbow
// or wrist is still outside a silhouette is re-initialized by a grid over its whole reach.
//
// Parallelism: two evaluation threads, each with its own copy of the model and energies; the
// candidates of every search step are split between them and reduced in candidate order, so
// results do not depend on timing (deterministic for given input and options).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "core/body_model.h"
#include "core/camera.h"
#include "core/mask.h"
#include "core/result.h"

namespace fvv::track {

struct TrackOptions {
  double lod = 0.35;          // tracking mesh resolution (BodyModel resolution, 0.1..1)
  int threads = 2;            // 1 or 2 evaluation threads
  bool fit_shape = true;      // fit segment scales and widths at initialization
  // A shape fitted before (an earlier take of the same actor: shape.json, `fvv track --shape`):
  // the initialization finds the global position and pose with the generic shape as usual,
  // carries the pose over to this one and fits it shape_rounds times with it; no shape is
  // fitted (fit_shape and fit_pelvis_width do not apply).
  std::optional<body::Shape> shape;
  int shape_rounds = 3;       // alternations of shape and pose at initialization (with `shape`:
                              // the pose fits with it)
  double lost_factor = 1.3;   // energy above this times the recent median: lost frame
  // The shape search runs a second time with the pelvis width (the hip joints' lateral place)
  // in its length scan, and the fit with the lower energy is kept (twice the initialization
  // time; docs/tracking.md, "Initialization").
  bool fit_pelvis_width = true;
  // > 0: an arm whose twist exceeds this limit (arm_twist_valid) is invalid like one outside
  // the silhouettes (100: the limit measured on the mocap clips; 0: off). It fixes the walks'
  // backward elbows; in one causal pass it also blocks the paths by which the dance's wrong arms
  // come back, which the further passes of track_session (SessionTrackOptions::passes) make up
  // for (docs/tracking.md, "Passes").
  double elbow_twist_limit_deg = 100;
  // Every frame, each arm's whole reach is searched after the hierarchy (the search a lost arm
  // gets), kept where it lowers the energy: on the silhouette stage's masks of the four mocap
  // clips it takes the frames with a joint over 100 mm from 31 to 3, for about 1.5 times the
  // time (false: the faster search, with `passes` 1 and no bridge the real-time mode;
  // docs/tracking.md).
  bool arm_search = true;
  // Section 5.3's torso box in the validity test as well (inside_torso): a limb whose middle
  // joint or tip lies inside the trunk's core is invalid. Off by default: on the four mocap clips
  // it took the frames with a joint over 100 mm from 2 to 11 (the tracked joints never lie
  // there; it only changes which candidates the searches pass through; docs/tracking.md).
  bool torso_box = false;
  Status check() const;
};

struct FrameFit {
  body::Pose pose{};
  std::int64_t energy = 0;       // XOR pixels at full resolution, all cameras
  bool lost = false;             // the energy jumped: recovery ran
  std::int64_t evaluations = 0;  // energy evaluations spent on this frame
};

// An arm's twist about its own upper-arm bone (the humerus's rotation), in degrees, for limb
// body::limb::kLArm or kRArm of `pose` with `model`'s lengths: the upper arm's rotation in the
// upper trunk's frame split into a swing (the shortest rotation taking the rest bone direction,
// straight down, to the bone; its angle in `swing_deg`) and the twist left over, about the bone.
// 0 at rest; an arm whose elbow points the way no elbow bends (the swivel off by about pi, the
// forearm bent backwards) has a twist near 180.
double arm_twist_deg(const body::BodyModel& model, const body::Pose& pose, int limb,
                     double* swing_deg);
// The anatomical limit the tracker's validity test puts on arm_twist_deg with
// TrackOptions::elbow_twist_limit_deg: `limit_deg` either way while the arm is within 45 degrees
// of hanging down, opening linearly to no limit at 90 (an arm raised forward, sideways or up
// reaches the same place by swings that differ by up to 90 degrees of twist, so the
// decomposition cannot tell a valid twist there).
bool arm_twist_valid(const body::BodyModel& model, const body::Pose& pose, int limb,
                     double limit_deg = 100);

// Section 5.3's torso box: whether `point` (world) lies inside the core of the trunk of `model`
// posed at `transforms` -- for each of the pelvis, lower trunk and upper trunk, the bounding box
// of its mesh in its own frame with its width and depth halved about their centres (its length
// kept). The tracker's validity test refuses a limb whose middle joint or tip lies there: a
// forearm or shank inside the trunk is hidden in every silhouette, so the XOR energy cannot see
// it. Halved because the simulator's retargeted mocap clips put true elbows and wrists up to 60
// mm into the trunk's bounding boxes and up to 27 mm into the boxes inscribed in their
// elliptical cross-sections (a retargeted arm passes through the chest); none into the halved
// ones (docs/tracking.md).
bool inside_torso(const body::BodyModel& model, const body::SegmentTransforms& transforms,
                  const Eigen::Vector3d& point);

class Tracker {
 public:
  // kInvalidArgument for bad options or no cameras.
  static Result<std::unique_ptr<Tracker>> create(std::vector<Camera> cameras,
                                                 const TrackOptions& options);
  ~Tracker();

  // Fits the global position, then shape and pose, to the silhouettes of the initialization
  // frame, starting from `guess` (the generic initialization pose somewhere in the studio).
  Result<FrameFit> initialize(std::span<const BitMask> masks, const body::Pose& guess);
  // Fits the next frame (in either time direction) from the last fitted ones.
  Result<FrameFit> track(std::span<const BitMask> masks);
  // Fits a frame from `start` (not from the history's prediction), with search ranges from the
  // motion between `before` and `start`: the hierarchy and the arm search as in track(). The
  // motion history is left as it was.
  Result<FrameFit> fit_from(std::span<const BitMask> masks, const body::Pose& start,
                            const body::Pose& before);
  // Restarts the motion history at `fit` (to track the other way from the initialization frame).
  void reset_history(const body::Pose& pose);
  // The same, and the lost-frame test's reference restarted from `fit`'s energy alone, as after
  // initialize().
  void reset_history(const FrameFit& fit);
  // Replaces the newest fitted frame in the motion history with `fit` (a better fit of the same
  // frame found elsewhere, e.g. by an earlier pass in the other time direction).
  void replace_last(const FrameFit& fit);

  // The model with the fitted shape (joint positions for the output).
  const body::BodyModel& model() const;

 private:
  Tracker();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fvv::track
