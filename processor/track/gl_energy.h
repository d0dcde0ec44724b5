// The silhouette XOR energy on the GPU (OpenGL 4.5 through fvv::gl), the paper's stencil method:
// the image silhouettes sit in stencil bit 1 of an atlas (one tile per camera, loaded once per
// instant); an evaluation clears bit 0, draws the model's front-facing triangles into it
// (REPLACE), and counts the pixels whose two bits differ with one occlusion query per camera
// (two full-tile passes, stencil == 1 and stencil == 2). No pixel is read back.
//
// Exactness: the vertices are the CPU's (ProjectedModel: the camera model with distortion,
// snapped to 1/16 px, clamped to the guard band, culled on the CPU), handed to GL as clip
// coordinates chosen so that the viewport transform reproduces them exactly (a power-of-two
// viewport, tiles inside it with a kGuardPx margin, so nothing is ever clipped), so the GPU
// rasterizes the same triangles by its own fill rule. On Mesa's llvmpipe that rule equals
// raster.h's (GlEnergyTest.EqualsCpuOnRandomPoses); a driver with another rule would fail there.
//
// Threads: the caller's gl::Context must be current on the calling thread for create() and every
// call, and must outlive the object.
#pragma once

#include <memory>
#include <optional>

#include "core/gl/framebuffer.h"
#include "core/gl/objects.h"
#include "core/gl/program.h"
#include "processor/track/energy.h"

namespace fvv::track {

class GlEnergy final : public Energy {
 public:
  // kInvalidArgument when the atlas would exceed the driver's limits; GL and shader errors.
  static Result<std::unique_ptr<GlEnergy>> create(const body::BodyModel* model,
                                                  std::vector<Camera> cameras, int level);
  Status set_silhouettes(std::span<const BitMask> masks) override;
  std::int64_t evaluate(const body::Pose& pose) override;
  std::vector<std::int64_t> view_energies() const override { return view_energy_; }
  Status model_silhouettes(std::vector<BitMask>* out) override;
  // The error of the last evaluate(), which returns -1 on failure.
  const Status& last_status() const { return last_status_; }

 private:
  GlEnergy(const body::BodyModel* model, std::vector<Camera> cameras, int level);
  Status init();
  PixelBox tile(int view) const;  // the image region of a view in the atlas

  int tile_w_ = 0, tile_h_ = 0, columns_ = 0;
  int viewport_w_ = 0, viewport_h_ = 0;
  std::optional<gl::Framebuffer> fb_;
  gl::Texture2D images_;
  gl::Program model_program_, load_program_, count_program_;
  gl::Buffer vertices_;
  gl::VertexArray model_vao_, empty_vao_;
  std::vector<gl::Query> queries_;
  std::vector<float> staging_;
  std::vector<int> first_, count_;  // per view: vertex range in staging_
  std::vector<std::int64_t> view_energy_;
  Status last_status_;
};

}  // namespace fvv::track
