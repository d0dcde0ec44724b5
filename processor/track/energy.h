// The silhouette XOR energy of section 5.1: the number of pixels where the body model's projected
// silhouette and the image silhouette differ, summed over all cameras. Lower is better; 0 is a
// perfect fit. Three implementations behind one interface, equal to the pixel on the same input
// (raster.h's rule; energy_test.cpp and gl_energy_test.cpp hold them to it):
//
// - CpuEnergy: the fast one. Per camera and segment a bit plane of that segment's silhouette
//   (rasterized through its silhouette edges) with its bounding box, and the union of all planes.
//   An evaluation re-projects and re-rasterizes only the segments whose world transform changed
//   since the previous evaluation (a limb step touches 3 of 16), rebuilds the union over the
//   changed boxes only, and updates the per-camera XOR counts by the difference inside them.
// - NaiveEnergy: every front-facing triangle into a cleared mask, every evaluation (the
//   benchmark's baseline and the tests' second opinion).
// - GlEnergy (gl_energy.h): the GPU's rasterizer and stencil, the paper's way.
//
// Pyramid: an energy is built for a level L (0 = full resolution); the image silhouettes are
// reduced by BitMask::downsample2 L times and the model is rasterized at that size, for the
// coarse steps of the search.
//
// The model: an energy borrows the BodyModel (it must outlive it) and reads its segment meshes
// and shape at every re-projection; after BodyModel::set_shape call invalidate().
// Threads: one energy per thread; evaluations on different objects run concurrently.
#pragma once

#include <bitset>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "core/body_model.h"
#include "core/camera.h"
#include "core/mask.h"
#include "core/result.h"
#include "processor/track/raster.h"

namespace fvv::track {

// The posed model projected into every camera, segment by segment, re-projecting only the
// segments whose world transform changed (shared by all implementations).
class ProjectedModel {
 public:
  ProjectedModel(const body::BodyModel* model, const std::vector<Camera>* cameras, int level);
  // Poses the model; returns the segments that moved (all after invalidate()).
  std::bitset<body::kNumSegments> update(const body::Pose& pose);
  void invalidate() { valid_.reset(); }
  // Snap vertices to multiples of `units` fixed-point units (1 = 1/16 px, the rule; tests use
  // 16 or 8 to put many vertices on pixel centres and exercise the tie rule). Invalidates.
  void set_snap(int units) { snap_ = units, valid_.reset(); }
  // Camera `view`'s projected vertices of `segment` (the segment mesh's vertex order).
  std::span<const Fixed2> vertices(int view, int segment) const;
  const body::SegmentTransforms& transforms() const { return transforms_; }

 private:
  const body::BodyModel* model_;
  const std::vector<Camera>* cameras_;
  int level_;
  int snap_ = 1;
  body::SegmentTransforms transforms_;
  std::bitset<body::kNumSegments> valid_;
  std::array<std::size_t, body::kNumSegments + 1> offset_{};  // vertex offsets per segment
  std::vector<std::vector<Fixed2>> fixed_;                     // per view, all segments
  std::vector<Eigen::Vector3f> world_;
  std::vector<Eigen::Vector2f> scratch_px_;
  std::vector<float> scratch_depth_;
};

class Energy {
 public:
  Energy(const Energy&) = delete;
  Energy& operator=(const Energy&) = delete;
  virtual ~Energy() = default;
  int level() const { return level_; }
  int views() const { return static_cast<int>(cameras_.size()); }
  const std::vector<Camera>& cameras() const { return cameras_; }

  // The image silhouettes of one instant at full resolution, one per camera in camera order.
  // kInvalidArgument for a wrong count or a mask whose size is not its camera's.
  virtual Status set_silhouettes(std::span<const BitMask> masks) = 0;
  // The energy of `pose` against the silhouettes last set (0 before the first set).
  virtual std::int64_t evaluate(const body::Pose& pose) = 0;
  // Per-camera XOR counts of the last evaluation.
  virtual std::vector<std::int64_t> view_energies() const = 0;
  // The model's silhouettes at this level from the last evaluation (for checks and pictures).
  virtual Status model_silhouettes(std::vector<BitMask>* out) = 0;
  // Forget every cached projection (after the model's shape changed).
  void invalidate() { projected_.invalidate(); }
  // See ProjectedModel::set_snap (tests only).
  void set_vertex_snap(int units) { projected_.set_snap(units); }

 protected:
  Energy(const body::BodyModel* model, std::vector<Camera> cameras, int level);
  // The image silhouettes reduced to this level (checks the input).
  Status reduce_silhouettes(std::span<const BitMask> masks, std::vector<BitMask>* out) const;

  const body::BodyModel* model_;
  std::vector<Camera> cameras_;
  int level_;
  ProjectedModel projected_;
};

struct CpuEnergyOptions {
  // Re-rasterize only the segments that moved (false: every segment every time, for the
  // benchmark's breakdown).
  bool incremental = true;
};

class CpuEnergy final : public Energy {
 public:
  CpuEnergy(const body::BodyModel* model, std::vector<Camera> cameras, int level,
            const CpuEnergyOptions& options = {});
  Status set_silhouettes(std::span<const BitMask> masks) override;
  std::int64_t evaluate(const body::Pose& pose) override;
  std::vector<std::int64_t> view_energies() const override { return view_energy_; }
  Status model_silhouettes(std::vector<BitMask>* out) override;

 private:
  struct View {
    BitMask image;
    BitMask model;  // union of the planes
    std::array<BitMask, body::kNumSegments> plane;
    std::array<PixelBox, body::kNumSegments> box;
  };
  void update_view(int v, std::bitset<body::kNumSegments> moved);

  CpuEnergyOptions options_;
  std::array<SilhouetteRasterizer, body::kNumSegments> rasterizers_;
  std::vector<View> views_;
  std::vector<std::int64_t> view_energy_;
};

class NaiveEnergy final : public Energy {
 public:
  NaiveEnergy(const body::BodyModel* model, std::vector<Camera> cameras, int level);
  Status set_silhouettes(std::span<const BitMask> masks) override;
  std::int64_t evaluate(const body::Pose& pose) override;
  std::vector<std::int64_t> view_energies() const override { return view_energy_; }
  Status model_silhouettes(std::vector<BitMask>* out) override;

 private:
  std::vector<BitMask> images_;
  std::vector<BitMask> models_;
  std::vector<std::int64_t> view_energy_;
};

}  // namespace fvv::track
