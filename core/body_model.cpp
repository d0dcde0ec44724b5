// Kinematics of the body model: names, forward kinematics, the limb parameterization.
#include "core/body_model.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace fvv::body {
namespace {

constexpr std::array<std::string_view, kNumSegments> kSegmentNames = {
    "pelvis",      "lower_trunk", "upper_trunk", "head",    "l_upper_arm", "l_forearm",
    "l_hand",      "r_upper_arm", "r_forearm",   "r_hand",  "l_thigh",     "l_shank",
    "l_foot",      "r_thigh",     "r_shank",     "r_foot"};

constexpr std::array<std::string_view, kNumJoints> kJointNames = {
    "pelvis",  "lumbar",     "thorax",  "neck",    "head",  "l_shoulder",
    "l_elbow", "l_wrist",    "r_shoulder", "r_elbow", "r_wrist", "l_hip",
    "l_knee",  "l_ankle",    "r_hip",   "r_knee",  "r_ankle"};

constexpr std::array<std::string_view, kNumPoseParams> kParamNames = {
    "root_tx",         "root_ty",         "root_tz",         "root_rx",
    "root_ry",         "root_rz",         "lower_trunk_rx",  "lower_trunk_ry",
    "lower_trunk_rz",  "upper_trunk_rx",  "upper_trunk_ry",  "upper_trunk_rz",
    "neck_rx",         "neck_ry",         "neck_rz",         "l_arm_tip_x",
    "l_arm_tip_y",     "l_arm_tip_z",     "l_arm_swivel",    "r_arm_tip_x",
    "r_arm_tip_y",     "r_arm_tip_z",     "r_arm_swivel",    "l_leg_tip_x",
    "l_leg_tip_y",     "l_leg_tip_z",     "l_leg_swivel",    "r_leg_tip_x",
    "r_leg_tip_y",     "r_leg_tip_z",     "r_leg_swivel",    "l_hand_flex",
    "r_hand_flex",     "l_foot_flex",     "r_foot_flex"};

constexpr std::array<int, kNumSegments> kSegmentParent = {-1, 0, 1, 2, 2, 4, 5, 2,
                                                         7,  8, 0, 10, 11, 0, 13, 14};

constexpr std::array<int, kNumEvaluationJoints> kEvaluationJoints = {
    joint::kPelvis,  joint::kNeck,   joint::kHead,      joint::kLShoulder, joint::kLElbow,
    joint::kLWrist,  joint::kRShoulder, joint::kRElbow, joint::kRWrist,    joint::kLHip,
    joint::kLKnee,   joint::kLAnkle, joint::kRHip,      joint::kRKnee,     joint::kRAnkle};

// The segment whose origin a joint is (the head point belongs to the head segment).
constexpr int proximal_joint(int segment) { return segment < 4 ? segment : segment + 1; }

struct LimbInfo {
  int parent, upper, lower, end, root_joint, middle_joint, tip_joint, param;
  double hinge_sign;           // hinge axis h0 = hinge_sign * x
  Eigen::Vector3d transport0;  // the fixed axis the swivel reference is carried from
  Eigen::Vector3d reference0;  // the swivel reference at transport0 (perpendicular to it)
};

const std::array<LimbInfo, kNumLimbs>& limb_info() {
  static const std::array<LimbInfo, kNumLimbs> info = {{
      {seg::kUpperTrunk, seg::kLUpperArm, seg::kLForearm, seg::kLHand, joint::kLShoulder,
       joint::kLElbow, joint::kLWrist, param::kLArm, 1.0, {-1, 0, 0}, {0, -1, 0}},
      {seg::kUpperTrunk, seg::kRUpperArm, seg::kRForearm, seg::kRHand, joint::kRShoulder,
       joint::kRElbow, joint::kRWrist, param::kRArm, 1.0, {1, 0, 0}, {0, -1, 0}},
      {seg::kPelvis, seg::kLThigh, seg::kLShank, seg::kLFoot, joint::kLHip, joint::kLKnee,
       joint::kLAnkle, param::kLLeg, -1.0, {0, 0, -1}, {0, 1, 0}},
      {seg::kPelvis, seg::kRThigh, seg::kRShank, seg::kRFoot, joint::kRHip, joint::kRKnee,
       joint::kRAnkle, param::kRLeg, -1.0, {0, 0, -1}, {0, 1, 0}},
  }};
  return info;
}

// Largest flexion of an elbow or knee; tips closer to the root than this allows are clamped.
constexpr double kMaxMiddleAngle = 170.0 * M_PI / 180.0;
const Eigen::Vector3d kBoneDown(0, 0, -1);  // rest bone direction of every limb segment

double finite_or_zero(double v) { return std::isfinite(v) ? v : 0.0; }

Eigen::Matrix3d axis_angle(const Eigen::Vector3d& axis, double angle) {
  return Eigen::AngleAxisd(angle, axis).toRotationMatrix();
}

// The minimal rotation taking unit vector `from` to unit vector `to`, applied to `v`.
Eigen::Vector3d transport(const Eigen::Vector3d& from, const Eigen::Vector3d& to,
                          const Eigen::Vector3d& v) {
  const double c = from.dot(to);
  const Eigen::Vector3d k = from.cross(to);
  if (c < -1.0 + 1e-12) {
    // Antipodal: any half-turn about an axis perpendicular to `from` will do.
    Eigen::Vector3d axis = from.unitOrthogonal();
    return axis_angle(axis, M_PI) * v;
  }
  // Rodrigues with the half-angle form: R v = v + k x v + k x (k x v) / (1 + c).
  return v + k.cross(v) + k.cross(k.cross(v)) / (1.0 + c);
}

// The swivel reference frame (u, v) of a limb axis a.
void swivel_frame(const LimbInfo& info, const Eigen::Vector3d& a, Eigen::Vector3d* u,
                  Eigen::Vector3d* v) {
  Eigen::Vector3d uu = transport(info.transport0, a, info.reference0);
  uu = (uu - uu.dot(a) * a).normalized();  // remove rounding drift
  *u = uu;
  *v = a.cross(uu);
}

// Rotation R with R*h0 = h and R*b0 = b (both pairs orthonormal).
Eigen::Matrix3d frame_rotation(const Eigen::Vector3d& h0, const Eigen::Vector3d& b0,
                               const Eigen::Vector3d& h, const Eigen::Vector3d& b) {
  Eigen::Matrix3d F0, F;
  F0 << h0, b0, h0.cross(b0);
  F << h, b, h.cross(b);
  return F * F0.transpose();
}

}  // namespace

std::string_view segment_name(int segment) { return kSegmentNames.at(segment); }
std::string_view joint_name(int joint) { return kJointNames.at(joint); }
std::string_view param_name(int param) { return kParamNames.at(param); }

bool is_angle_param(int p) {
  using namespace param;
  if (p >= kRootRx && p < kLArm) return true;
  if (p >= kLArm && p < kLHand) return (p - kLArm) % 4 == 3;  // swivels
  return p >= kLHand;
}

Pose blend_poses(const Pose& a, const Pose& b, double w) {
  Pose out;
  for (int p = 0; p < kNumPoseParams; ++p) {
    double d = b[p] - a[p];
    if (is_angle_param(p)) d = std::remainder(d, 2 * M_PI);
    out[p] = a[p] + w * d;
  }
  return out;
}
const std::array<int, kNumEvaluationJoints>& evaluation_joints() { return kEvaluationJoints; }
int segment_parent(int segment) { return kSegmentParent.at(segment); }

int find_joint(std::string_view name) {
  for (int j = 0; j < kNumJoints; ++j) {
    if (kJointNames[j] == name) return j;
  }
  return -1;
}

int segment_of_joint(int joint) {
  if (joint == joint::kHead) return seg::kHead;
  return joint < 4 ? joint : joint - 1;
}

Shape::Shape() {
  bone_scale.fill(1.0);
  for (auto& s : bezier) {
    for (auto& axis : s) axis.fill(1.0);
  }
}

double Shape::bezier_value(const std::array<double, 4>& c, double t) {
  t = std::clamp(t, 0.0, 1.0);
  const double s = 1.0 - t;
  return s * s * s * c[0] + 3 * s * s * t * c[1] + 3 * s * t * t * c[2] + t * t * t * c[3];
}

Eigen::Matrix3d rotation_from_euler(double rx, double ry, double rz) {
  return (Eigen::AngleAxisd(rz, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(ry, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(rx, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

Eigen::Vector3d euler_from_rotation(const Eigen::Matrix3d& R) {
  const double sy = std::clamp(-R(2, 0), -1.0, 1.0);
  const double ry = std::asin(sy);
  if (std::abs(sy) > 1.0 - 1e-12) {
    // Gimbal lock: rz and rx turn about the same axis; put it all into rx.
    return {std::atan2(-R(1, 2), R(1, 1)), ry, 0.0};
  }
  return {std::atan2(R(2, 1), R(2, 2)), ry, std::atan2(R(1, 0), R(0, 0))};
}

int BodyModel::limb_parent_segment(int limb) { return limb_info().at(limb).parent; }
int BodyModel::limb_upper_segment(int limb) { return limb_info().at(limb).upper; }
int BodyModel::limb_root_joint(int limb) { return limb_info().at(limb).root_joint; }
int BodyModel::limb_param_offset(int limb) { return limb_info().at(limb).param; }

double BodyModel::limb_upper_length(int limb) const {
  return offsets_[limb_info().at(limb).middle_joint].norm();
}
double BodyModel::limb_lower_length(int limb) const {
  return offsets_[limb_info().at(limb).tip_joint].norm();
}

int BodyModel::num_triangles() const {
  int n = 0;
  for (const auto& m : shaped_meshes_) n += static_cast<int>(m.triangles.size());
  return n;
}

int BodyModel::num_vertices() const {
  int n = 0;
  for (const auto& m : shaped_meshes_) n += static_cast<int>(m.vertices.size());
  return n;
}

void BodyModel::set_shape(const Shape& shape) {
  shape_ = shape;
  rebuild_shape();
}

Eigen::Vector3d BodyModel::shape_point(int s, const Eigen::Vector3d& p) const {
  const double L = generic_bone_length_[s];
  const double z = p.dot(bone_axis_[s]);
  const double c0 = p.dot(cross_axis0_[s]);
  const double c1 = p.dot(cross_axis1_[s]);
  const double t = L > 0 ? z / L : 0.0;
  const double scale = shape_.bone_scale[s];
  // Along the bone only [0, L] stretches; the rounded ends keep their shape.
  const double z2 = z < 0 ? z : (z > L ? L * scale + (z - L) : z * scale);
  const double c0s = c0 * Shape::bezier_value(shape_.bezier[s][0], t);
  const double c1s = c1 * Shape::bezier_value(shape_.bezier[s][1], t);
  return z2 * bone_axis_[s] + c0s * cross_axis0_[s] + c1s * cross_axis1_[s];
}

void BodyModel::rebuild_shape() {
  for (int j = 0; j < kNumJoints; ++j) {
    if (j == joint::kPelvis) {
      offsets_[j] = generic_offsets_[j];
      continue;
    }
    const int parent = j == joint::kHead ? seg::kHead : segment_parent(segment_of_joint(j));
    offsets_[j] = shape_point(parent, generic_offsets_[j]);
  }
  for (int s = 0; s < kNumSegments; ++s) {
    bone_length_[s] = generic_bone_length_[s] * shape_.bone_scale[s];
    Mesh& m = shaped_meshes_[s];
    m = generic_meshes_[s];
    for (auto& v : m.vertices) v = shape_point(s, v.cast<double>()).cast<float>();
  }
}

LimbAngles BodyModel::limb_angles(int limb, const LimbParams& params, bool* clamped) const {
  const LimbInfo& info = limb_info().at(limb);
  const double L1 = limb_upper_length(limb);
  const double L2 = limb_lower_length(limb);
  const double d_max = L1 + L2;
  const double d_min =
      std::sqrt(L1 * L1 + L2 * L2 + 2 * L1 * L2 * std::cos(kMaxMiddleAngle));
  Eigen::Vector3d p(finite_or_zero(params.tip.x()), finite_or_zero(params.tip.y()),
                    finite_or_zero(params.tip.z()));
  const double swivel = finite_or_zero(params.swivel);
  double d = p.norm();
  Eigen::Vector3d a = d > 1e-9 ? Eigen::Vector3d(p / d) : kBoneDown;
  const double d_clamped = std::clamp(d, d_min, d_max);
  if (clamped) *clamped = d_clamped != d;
  d = d_clamped;

  // The middle joint lies on a circle about the root-tip axis.
  const double x = std::clamp((d * d + L1 * L1 - L2 * L2) / (2 * d), -L1, L1);
  const double rho = std::sqrt(std::max(L1 * L1 - x * x, 0.0));
  Eigen::Vector3d u, v;
  swivel_frame(info, a, &u, &v);
  const Eigen::Vector3d w = std::cos(swivel) * u + std::sin(swivel) * v;
  const Eigen::Vector3d middle = x * a + rho * w;
  const Eigen::Vector3d b = middle / L1;
  const Eigen::Vector3d f = (d * a - middle) / L2;
  // The hinge axis is normal to the plane (a, w); it is defined even for a straight limb.
  const Eigen::Vector3d h = w.cross(a).normalized();
  const Eigen::Vector3d h0 = info.hinge_sign * Eigen::Vector3d::UnitX();

  LimbAngles out;
  out.upper_in_parent = frame_rotation(h0, kBoneDown, h, b);
  out.middle_angle = std::atan2(b.cross(f).dot(h), std::clamp(b.dot(f), -1.0, 1.0));
  out.middle_angle = std::clamp(out.middle_angle, 0.0, kMaxMiddleAngle);
  return out;
}

LimbParams BodyModel::limb_params(int limb, const LimbAngles& angles) const {
  const LimbInfo& info = limb_info().at(limb);
  const double L1 = limb_upper_length(limb);
  const double L2 = limb_lower_length(limb);
  const Eigen::Vector3d h0 = info.hinge_sign * Eigen::Vector3d::UnitX();
  const Eigen::Matrix3d& R = angles.upper_in_parent;
  const Eigen::Vector3d b = R * kBoneDown;
  const Eigen::Vector3d h = R * h0;
  const Eigen::Vector3d f = R * axis_angle(h0, angles.middle_angle) * kBoneDown;
  const Eigen::Vector3d tip = L1 * b + L2 * f;
  const Eigen::Vector3d a = tip.normalized();
  const Eigen::Vector3d w = a.cross(h).normalized();
  Eigen::Vector3d u, v;
  swivel_frame(info, a, &u, &v);
  return {tip, std::atan2(w.dot(v), w.dot(u))};
}

LimbParams BodyModel::limb_params_from_world(int limb, const RigidTransform& parent_world,
                                             const Eigen::Vector3d& tip_world,
                                             const Eigen::Vector3d& middle_world) const {
  const LimbInfo& info = limb_info().at(limb);
  const Eigen::Vector3d root_world = parent_world * offsets_[info.root_joint];
  const Eigen::Matrix3d Rt = parent_world.R.transpose();
  const Eigen::Vector3d tip = Rt * (tip_world - root_world);
  const Eigen::Vector3d mid = Rt * (middle_world - root_world);
  const double d = tip.norm();
  const Eigen::Vector3d a = d > 1e-9 ? Eigen::Vector3d(tip / d) : kBoneDown;
  Eigen::Vector3d u, v;
  swivel_frame(info, a, &u, &v);
  const Eigen::Vector3d off_axis = mid - mid.dot(a) * a;
  double swivel = 0;
  if (off_axis.norm() > 1e-9) swivel = std::atan2(off_axis.dot(v), off_axis.dot(u));
  return {tip, swivel};
}

void BodyModel::segment_transforms(const Pose& pose, SegmentTransforms* out) const {
  auto P = [&](int i) { return finite_or_zero(pose[i]); };
  auto euler = [&](int i) { return rotation_from_euler(P(i), P(i + 1), P(i + 2)); };
  SegmentTransforms& T = *out;
  T[seg::kPelvis] = {euler(param::kRootRx), {P(param::kRootTx), P(param::kRootTy), P(param::kRootTz)}};
  auto child = [&](int s, const Eigen::Matrix3d& R_local) {
    const RigidTransform& parent = T[segment_parent(s)];
    T[s] = parent * RigidTransform{R_local, offsets_[proximal_joint(s)]};
  };
  child(seg::kLowerTrunk, euler(param::kLowerTrunk));
  child(seg::kUpperTrunk, euler(param::kUpperTrunk));
  child(seg::kHead, euler(param::kNeck));
  static constexpr std::array<int, kNumLimbs> kEndParam = {param::kLHand, param::kRHand,
                                                           param::kLFoot, param::kRFoot};
  for (int l = 0; l < kNumLimbs; ++l) {
    const LimbInfo& info = limb_info()[l];
    LimbParams lp{{P(info.param), P(info.param + 1), P(info.param + 2)}, P(info.param + 3)};
    const LimbAngles angles = limb_angles(l, lp);
    const Eigen::Vector3d h0 = info.hinge_sign * Eigen::Vector3d::UnitX();
    child(info.upper, angles.upper_in_parent);
    child(info.lower, axis_angle(h0, angles.middle_angle));
    child(info.end, axis_angle(Eigen::Vector3d::UnitX(), P(kEndParam[l])));
  }
}

void BodyModel::joint_positions(const SegmentTransforms& T, JointPositions* out) const {
  for (int s = 0; s < kNumSegments; ++s) (*out)[proximal_joint(s)] = T[s].t;
  (*out)[joint::kHead] = T[seg::kHead] * offsets_[joint::kHead];
}

void BodyModel::joint_positions(const Pose& pose, JointPositions* out) const {
  SegmentTransforms T;
  segment_transforms(pose, &T);
  joint_positions(T, out);
}

void BodyModel::posed_vertices(const SegmentTransforms& T,
                               std::vector<Eigen::Vector3f>* out) const {
  out->resize(num_vertices());
  size_t k = 0;
  for (int s = 0; s < kNumSegments; ++s) {
    const Eigen::Matrix3f R = T[s].R.cast<float>();
    const Eigen::Vector3f t = T[s].t.cast<float>();
    for (const auto& v : shaped_meshes_[s].vertices) (*out)[k++] = R * v + t;
  }
}

Mesh BodyModel::posed_mesh(const Pose& pose) const {
  SegmentTransforms T;
  segment_transforms(pose, &T);
  Mesh mesh;
  posed_vertices(T, &mesh.vertices);
  mesh.vertex_segment.reserve(mesh.vertices.size());
  uint32_t base = 0;
  for (int s = 0; s < kNumSegments; ++s) {
    const Mesh& m = shaped_meshes_[s];
    for (const auto& tri : m.triangles) {
      mesh.triangles.push_back({tri[0] + base, tri[1] + base, tri[2] + base});
    }
    mesh.vertex_segment.insert(mesh.vertex_segment.end(), m.vertices.size(),
                               static_cast<uint8_t>(s));
    base += static_cast<uint32_t>(m.vertices.size());
  }
  return mesh;
}

namespace {

// Limb parameters for a limb given as an upper-segment rotation (Euler, parent frame) and flexion.
LimbParams limb_from_euler(const BodyModel& m, int limb, double rx, double ry, double rz,
                           double flex) {
  return m.limb_params(limb, {rotation_from_euler(rx, ry, rz), flex});
}

void set_limb(Pose* pose, int limb, const LimbParams& lp) {
  const int o = BodyModel::limb_param_offset(limb);
  (*pose)[o] = lp.tip.x();
  (*pose)[o + 1] = lp.tip.y();
  (*pose)[o + 2] = lp.tip.z();
  (*pose)[o + 3] = lp.swivel;
}

}  // namespace

Pose BodyModel::rest_pose() const {
  Pose pose{};
  for (int l = 0; l < kNumLimbs; ++l) set_limb(&pose, l, limb_params(l, {}));
  // Stand on the floor: the hips' height above the soles.
  const Mesh& foot = shaped_meshes_[seg::kLFoot];
  float sole = 0;
  for (const auto& v : foot.vertices) sole = std::min(sole, v.z());
  pose[param::kRootTz] = -offsets_[joint::kLHip].z() + offsets_[joint::kLKnee].norm() +
                         offsets_[joint::kLAnkle].norm() - sole;
  return pose;
}

Pose BodyModel::default_pose() const {
  Pose pose = rest_pose();
  const double deg = M_PI / 180.0;
  // Arms hang a little away from the body (roll about the forward axis), elbows slightly bent.
  set_limb(&pose, limb::kLArm, limb_from_euler(*this, limb::kLArm, 0, 10 * deg, 0, 12 * deg));
  set_limb(&pose, limb::kRArm, limb_from_euler(*this, limb::kRArm, 0, -10 * deg, 0, 12 * deg));
  return pose;
}

Pose BodyModel::initialization_pose() const {
  Pose pose = rest_pose();
  const double deg = M_PI / 180.0;
  // Section 5.2: arms raised sideways with bent elbows, legs apart with bent knees, so that
  // every segment is separately visible in the silhouettes.
  set_limb(&pose, limb::kLArm, limb_from_euler(*this, limb::kLArm, 0, 55 * deg, 0, 70 * deg));
  set_limb(&pose, limb::kRArm, limb_from_euler(*this, limb::kRArm, 0, -55 * deg, 0, 70 * deg));
  set_limb(&pose, limb::kLLeg, limb_from_euler(*this, limb::kLLeg, 12 * deg, 10 * deg, 0, 25 * deg));
  set_limb(&pose, limb::kRLeg, limb_from_euler(*this, limb::kRLeg, 12 * deg, -10 * deg, 0, 25 * deg));
  // Feet flat (the ankle hinge undoes the shank's pitch), then the soles down onto the floor.
  SegmentTransforms T;
  segment_transforms(pose, &T);
  for (const auto& [shank, flex] : {std::pair{seg::kLShank, param::kLFoot},
                                    std::pair{seg::kRShank, param::kRFoot}}) {
    const Eigen::Matrix3d& R = T[shank].R;
    pose[flex] = std::atan2(-R(2, 1), R(2, 2));
  }
  const Mesh mesh = posed_mesh(pose);
  float zmin = std::numeric_limits<float>::max();
  for (const auto& v : mesh.vertices) zmin = std::min(zmin, v.z());
  pose[param::kRootTz] -= zmin;
  return pose;
}

}  // namespace fvv::body
