// Retargeting of BVH motion onto the 35-DOF body model, and the model's motion written as BVH.
//
// Retargeting works on joint positions, not on the file's joint rotations, so it is independent
// of each rig's rest pose and local axes: a mapping table says which BVH joint is the model's
// hip, knee, shoulder, ...; the model's bone lengths (shape) are fitted to the BVH skeleton; then
// every sample puts the pelvis on the hip line, turns the trunk to the shoulder line and neck,
// the head by the BVH head's rotation, and solves each limb analytically for the BVH wrist or
// ankle with the elbow or knee as the swivel hint.
#pragma once

#include <array>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/body_model.h"
#include "core/bvh.h"
#include "core/result.h"

namespace fvv::body {

// Landmarks the retargeter reads from a BVH skeleton (BVH joint names; "" = not mapped).
struct JointMap {
  enum Landmark : int {
    kLHip, kLKnee, kLAnkle, kLToe, kRHip, kRKnee, kRAnkle, kRToe,
    kLShoulder, kLElbow, kLWrist, kLHandEnd, kRShoulder, kRElbow, kRWrist, kRHandEnd,
    kNeck, kHead, kCount
  };
  std::string name;  // "cmu", "cc_base", "name-matched"
  std::array<std::string, kCount> joints;
  static const char* landmark_name(int landmark);
};

// The built-in tables (CMU 31-joint skeletons in both common namings, Reallusion CC_Base).
const std::vector<JointMap>& builtin_joint_maps();

// Picks the first built-in table whose joints all exist in `motion`; otherwise matches names by
// the common conventions (Hips/Spine/Chest/Neck/Head, LeftArm or UpperArm_L, LeftForeArm or
// LowerArm_L, LeftUpLeg or UpperLeg_L, mixamorig: prefixes, ...). Toes and hand ends are
// optional; kNotFound naming every missing landmark otherwise.
Result<JointMap> find_joint_map(const motion::BvhMotion& motion);

// The most output samples one retarget makes (18 h at 15 fps).
inline constexpr int kMaxRetargetSamples = 1'000'000;

struct RetargetOptions {
  // The joint map to use; unset: find_joint_map().
  std::optional<JointMap> map;
  // Output sample rate; 0 keeps the file's rate. Positions are interpolated linearly in time.
  double fps = 0;
  // Fit the model's bone lengths, hip and shoulder widths to the BVH skeleton (recommended).
  bool fit_shape = true;
  // Only samples [first_frame, first_frame + max_frames) of the output (max_frames 0 = all);
  // at most kMaxRetargetSamples of them (kOutOfRange naming the length otherwise).
  int first_frame = 0;
  int max_frames = 0;
};

// Distance between the model's joints and the BVH joints they map to, over all samples.
struct RetargetError {
  std::string joint;  // model joint name
  double mean_m = 0;
  double max_m = 0;
};

struct RetargetResult {
  JointMap map;
  Shape shape;              // fitted shape (also set on the model)
  std::vector<Pose> poses;  // one per output sample
  double fps = 0;
  std::vector<RetargetError> errors;  // per mapped joint
  double mean_error_m = 0;            // over all mapped joints and samples
};

// Retargets `motion` onto `model` (whose shape is replaced by the fitted one when
// options.fit_shape). kInvalidArgument for a motion with no frames or bad options; kNotFound
// when the skeleton cannot be mapped.
Result<RetargetResult> retarget(const motion::BvhMotion& motion, BodyModel* model,
                                const RetargetOptions& options = {});

// The model's motion as a BVH skeleton: one joint per segment (named as the segments, each at its
// proximal joint, so BVH "head" is the model's neck joint), the pelvis with 6 channels, the others
// with Zrotation Yrotation Xrotation (fvv's Euler order); a channel-less joint "skull" at the
// model's head joint (the base of the skull); end sites at the head top, finger tips and toe
// tips; metres, +Z up (write_bvh converts on request).
Result<motion::BvhMotion> model_motion_to_bvh(const BodyModel& model, std::span<const Pose> poses,
                                              double fps);

}  // namespace fvv::body
