// The MakeHuman base mesh (CC0) as the simulated actor: a realistic body whose shape differs
// from fvv's generic tracking model, the way a real person's does, skinned onto the body model.
//
// Loading (files of ../shared/data/mesh/makehuman): base.obj's "body" group (quads split into
// triangles; decimetres, +Y up, facing +Z, converted to metres, +Z up), default.mhskel's joints
// (each the mean of its listed vertices) and default_weights.mhw's skinning weights. The 163
// MakeHuman bones are merged into the model's 16 segments by name (upperleg* -> thigh,
// spine04/03 -> lower trunk, neck*, face bones -> head, ...), so every vertex carries up to four
// segment weights.
//
// Skinning: the body model's shape is fitted to the MakeHuman skeleton and its pose matched to
// the mesh's rest pose by retargeting (core/retarget.h); a vertex then follows
// v(pose) = sum_s w_s T_s(pose) T_s(rest)^-1 v_rest (linear blend skinning over the segments).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include <Eigen/Core>

#include "core/body_model.h"
#include "core/result.h"

namespace fvv::sim {

class SkinnedActor {
 public:
  // Loads the three files from `folder`. kNotFound / kParse naming the file and what is wrong.
  static Result<SkinnedActor> load_makehuman(const std::filesystem::path& folder);

  // The body model with the shape fitted to the mesh's skeleton, and the mesh's rest pose in it.
  const body::BodyModel& model() const { return model_; }
  const body::Pose& rest_pose() const { return rest_pose_; }

  int num_vertices() const { return static_cast<int>(rest_.size()); }
  const std::vector<std::array<uint32_t, 3>>& triangles() const { return triangles_; }
  // Each vertex's dominant segment and its rest position in that segment's frame (for the
  // segment-cylindrical texture lookup the renderer shares with the body model).
  const std::vector<uint8_t>& dominant_segment() const { return dominant_; }
  const std::vector<Eigen::Vector3f>& segment_local_rest() const { return local_rest_; }

  // Vertex positions in the world for a pose of model() (metres, +Z up).
  void posed_vertices(const body::Pose& pose, std::vector<Eigen::Vector3f>* out) const;

 private:
  body::BodyModel model_ = body::BodyModel::generic({0.1});
  body::Pose rest_pose_{};
  body::SegmentTransforms rest_inv_;  // segment_from_world at the rest pose
  std::vector<Eigen::Vector3f> rest_;
  std::vector<std::array<uint32_t, 3>> triangles_;
  std::vector<std::array<uint8_t, 4>> weight_segment_;
  std::vector<std::array<float, 4>> weight_;
  std::vector<uint8_t> dominant_;
  std::vector<Eigen::Vector3f> local_rest_;
};

}  // namespace fvv::sim
