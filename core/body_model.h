// The body model of section 4 of the paper: 16 rigid segments on a 17-joint skeleton, 35 pose
// parameters, and shape parameters (per-segment bone scale and 1-D Bezier cross-section scaling
// curves) that are fitted once at initialization and then held fixed.
//
// Frames and units: metres, world +Z up. In the rest pose every segment frame is parallel to the
// world axes and the actor faces +Y, so the actor's right is +X and the left limbs are at -X.
// Rotations of 3-DOF joints are Euler angles in radians, R = Rz(rz) * Ry(ry) * Rx(rx), in the
// parent segment's frame.
//
// Skinning: each segment's mesh is rigidly attached to its segment frame; segments are separate
// closed meshes whose rounded ends overlap at the joints, so a bent joint stays closed without
// blending weights (and the tracker can re-rasterize only the segments a step moves).
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace fvv::body {

inline constexpr int kNumSegments = 16;
inline constexpr int kNumJoints = 17;
inline constexpr int kNumPoseParams = 35;
inline constexpr int kNumLimbs = 4;
inline constexpr int kNumEvaluationJoints = 15;

// Segment indices.
namespace seg {
enum : int {
  kPelvis, kLowerTrunk, kUpperTrunk, kHead,
  kLUpperArm, kLForearm, kLHand, kRUpperArm, kRForearm, kRHand,
  kLThigh, kLShank, kLFoot, kRThigh, kRShank, kRFoot,
};
}  // namespace seg

// Joint indices. Every joint except kHead is the proximal joint of the segment with the same
// position in the list above; kHead is the base of the skull, a point on the head segment.
namespace joint {
enum : int {
  kPelvis, kLumbar, kThorax, kNeck, kHead,
  kLShoulder, kLElbow, kLWrist, kRShoulder, kRElbow, kRWrist,
  kLHip, kLKnee, kLAnkle, kRHip, kRKnee, kRAnkle,
};
}  // namespace joint

// Limb indices and the layout of the 35 pose parameters.
namespace limb {
enum : int { kLArm, kRArm, kLLeg, kRLeg };
}  // namespace limb
namespace param {
enum : int {
  kRootTx = 0, kRootTy = 1, kRootTz = 2,        // pelvis joint position in the world (m)
  kRootRx = 3, kRootRy = 4, kRootRz = 5,        // pelvis orientation in the world (rad)
  kLowerTrunk = 6,                              // 3 Euler angles at the lumbar joint
  kUpperTrunk = 9,                              // 3 Euler angles at the thorax joint
  kNeck = 12,                                   // 3 Euler angles of the head at the neck joint
  kLArm = 15, kRArm = 19, kLLeg = 23, kRLeg = 27,  // tip x, y, z (m), swivel (rad): see LimbParams
  kLHand = 31, kRHand = 32, kLFoot = 33, kRFoot = 34,  // hinge angles (rad) about the local x axis
};
}  // namespace param

using Pose = std::array<double, kNumPoseParams>;

// Names, exactly as they appear in files and on the command line.
std::string_view segment_name(int segment);
std::string_view joint_name(int joint);
std::string_view param_name(int param);
// Whether a pose parameter is an angle (radians: the root's and trunk's rotations, the neck, the
// limbs' swivels, hands and feet) rather than a length (the root's position, the limb tips).
bool is_angle_param(int param);
// The pose a fraction w of the way from a to b: lengths linearly, angles along the shorter way
// round.
Pose blend_poses(const Pose& a, const Pose& b, double w);
// The joints reported in every poses file (ARCHITECTURE.md), in that order, as joint indices.
const std::array<int, kNumEvaluationJoints>& evaluation_joints();
int find_joint(std::string_view name);  // -1 if unknown
int segment_parent(int segment);        // -1 for the pelvis
int segment_of_joint(int joint);        // the segment whose frame the joint is fixed in

// Limb parameters (the paper's parameterization): the tip (wrist or ankle) position relative to
// the limb's root joint (shoulder or hip), in the parent segment's frame (upper trunk or pelvis),
// in metres, and the swivel angle of the middle joint (elbow or knee) about the root-tip axis.
// Swivel 0 puts the elbow behind / the knee in front of the root-tip axis when the limb hangs
// down; the reference direction is carried along the sphere of axes by the minimal rotation
// from a fixed axis (lateral for arms, down for legs), which is singular only for an arm
// pointing straight across the chest or a leg pointing straight up.
struct LimbParams {
  Eigen::Vector3d tip = Eigen::Vector3d::Zero();
  double swivel = 0;
};

// The same limb as joint angles: the upper segment's rotation in the parent frame and the
// middle joint's flexion in [0, pi) about the hinge axis (local +x for arms, -x for legs).
struct LimbAngles {
  Eigen::Matrix3d upper_in_parent = Eigen::Matrix3d::Identity();
  double middle_angle = 0;
};

// Shape: fitted once per actor. bone_scale stretches a segment along its bone (and moves its
// child joints); bezier[s][axis] are the 4 control values of a cubic Bezier curve over the
// segment's bone, t in [0, 1], that scales its cross-section along its two local cross axes
// (axis 0: the actor's right-left, axis 1: front-back). All ones is the generic model.
struct Shape {
  std::array<double, kNumSegments> bone_scale;
  std::array<std::array<std::array<double, 4>, 2>, kNumSegments> bezier;
  Shape();
  static double bezier_value(const std::array<double, 4>& control, double t);
};

// A rigid transform world_from_segment (or parent_from_child): x_out = R * x_in + t.
struct RigidTransform {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  Eigen::Vector3d operator*(const Eigen::Vector3d& x) const { return R * x + t; }
  RigidTransform operator*(const RigidTransform& o) const { return {R * o.R, R * o.t + t}; }
};
using SegmentTransforms = std::array<RigidTransform, kNumSegments>;
using JointPositions = std::array<Eigen::Vector3d, kNumJoints>;

// A triangle mesh: positions (m), counter-clockwise triangles seen from outside.
struct Mesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<std::array<uint32_t, 3>> triangles;
  std::vector<uint8_t> vertex_segment;  // segment index of each vertex (posed meshes only)
};

struct GenericModelOptions {
  // Multiplies the number of rings and of vertices per ring of every segment. 1.0 gives about
  // 20,000 triangles; 0.35 gives a tracking level of detail of about 2,500. Range [0.1, 4].
  double resolution = 1.0;
};

// Euler helpers (R = Rz * Ry * Rx). euler_from_rotation returns ry in [-pi/2, pi/2].
Eigen::Matrix3d rotation_from_euler(double rx, double ry, double rz);
Eigen::Vector3d euler_from_rotation(const Eigen::Matrix3d& R);

class BodyModel {
 public:
  // The generic model, generated by code: an adult of 1.75 m.
  static BodyModel generic(const GenericModelOptions& options = {});

  // Shape. set_shape() recomputes bone lengths, joint offsets and shaped vertices.
  void set_shape(const Shape& shape);
  const Shape& shape() const { return shape_; }

  // Rest-pose geometry (with the current shape). Offsets are joint positions relative to the
  // origin of the segment they are fixed in, in that segment's frame.
  const Eigen::Vector3d& joint_offset(int joint) const { return offsets_[joint]; }
  double bone_length(int segment) const { return bone_length_[segment]; }
  // The limb's upper and lower lengths (root to middle joint, middle joint to tip).
  double limb_upper_length(int limb) const;
  double limb_lower_length(int limb) const;
  // Segment meshes in their segment frames, with the current shape.
  const Mesh& segment_mesh(int segment) const { return shaped_meshes_[segment]; }
  int num_triangles() const;
  int num_vertices() const;

  // Poses. rest_pose(): standing straight, arms hanging. default_pose(): relaxed standing.
  // initialization_pose(): section 5.2's pose, arms and legs bent so every segment is distinct.
  Pose rest_pose() const;
  Pose default_pose() const;
  Pose initialization_pose() const;

  // Forward kinematics. Non-finite parameters are treated as 0; unreachable limb tips are
  // clamped to the reachable shell, so outputs are always finite.
  void segment_transforms(const Pose& pose, SegmentTransforms* out) const;
  void joint_positions(const Pose& pose, JointPositions* out) const;
  void joint_positions(const SegmentTransforms& transforms, JointPositions* out) const;
  // All vertices of all segments in segment order, posed into the world.
  void posed_vertices(const SegmentTransforms& transforms, std::vector<Eigen::Vector3f>* out) const;
  Mesh posed_mesh(const Pose& pose) const;  // one mesh, segments concatenated

  // Limb parameterization, both ways (in the parent segment's frame).
  LimbAngles limb_angles(int limb, const LimbParams& params, bool* clamped = nullptr) const;
  LimbParams limb_params(int limb, const LimbAngles& angles) const;
  // The limb parameters that put the tip at `tip_world` with the middle joint as near as
  // possible to `middle_world`, for a pose whose parent segment is at `parent_world`.
  LimbParams limb_params_from_world(int limb, const RigidTransform& parent_world,
                                    const Eigen::Vector3d& tip_world,
                                    const Eigen::Vector3d& middle_world) const;

  // Static description of the limbs.
  static int limb_parent_segment(int limb);  // upper trunk or pelvis
  static int limb_upper_segment(int limb);
  static int limb_root_joint(int limb);
  static int limb_param_offset(int limb);

 private:
  BodyModel() = default;
  void rebuild_shape();
  Eigen::Vector3d shape_point(int segment, const Eigen::Vector3d& p) const;

  Shape shape_;
  // Generic (unshaped) geometry.
  std::array<Eigen::Vector3d, kNumJoints> generic_offsets_;
  std::array<double, kNumSegments> generic_bone_length_;
  std::array<Eigen::Vector3d, kNumSegments> bone_axis_;   // unit, in the segment frame
  std::array<Eigen::Vector3d, kNumSegments> cross_axis0_;  // actor's right-left
  std::array<Eigen::Vector3d, kNumSegments> cross_axis1_;  // front-back
  std::array<Mesh, kNumSegments> generic_meshes_;
  // Shaped geometry.
  std::array<Eigen::Vector3d, kNumJoints> offsets_;
  std::array<double, kNumSegments> bone_length_;
  std::array<Mesh, kNumSegments> shaped_meshes_;
};

}  // namespace fvv::body
