// The simulated studio's renderer (headless OpenGL 4.5 through fvv::gl): a textured studio (vinyl
// floor, a backdrop cloth on a ring of walls), a key light from above with soft shadows (the
// actor's contact shadow on the floor, section 3.1 of the paper), sky and bounce light, the
// textured actor, and the calibration targets (chessboard, white reference column), seen through
// each calibrated camera with its lens distortion, supersampled (or multisampled) for
// anti-aliased edges. The empty studio is rendered once per camera and reused: each image starts
// as a copy of it, then only the actor, the targets and the studio around their shadows are drawn.
//
// Threads: create and use on one thread, which owns the GL context.
#pragma once

#include <array>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include <opencv2/core.hpp>

#include "core/body_model.h"
#include "core/calibration_io.h"
#include "core/mask.h"
#include "core/result.h"
#include "sim/take.h"

namespace fvv::sim {

struct RenderOptions {
  // Anti-aliasing: `msaa` coverage samples per pixel (1 = none; llvmpipe offers 4), and the image
  // rendered at `supersample` times the camera resolution, then box-filtered (1-4). On llvmpipe
  // 2x supersampling is both better (it also filters texture detail) and faster than 4x MSAA
  // (docs/benchmarks.md); on a hardware GPU MSAA is nearly free.
  int msaa = 1;
  int supersample = 2;
  uint64_t seed = 1;    // textures and the actor's look
  // Start every image from the cached empty studio (rendered once per camera) and shade again
  // only the studio around the casters' shadows; false renders the whole studio every time
  // (the reference the cached path is tested against).
  bool reuse_studio = true;
};

// The body model's segment meshes as an actor for StudioRenderer::set_actor: every vertex's
// segment and segment-local position, and the triangles of all segments concatenated (the
// vertex order of BodyModel::posed_vertices).
struct ActorMesh {
  std::vector<uint8_t> segment;
  std::vector<Eigen::Vector3f> local;
  std::vector<std::array<uint32_t, 3>> triangles;
};
ActorMesh body_model_actor_mesh(const body::BodyModel& model);

class StudioRenderer {
 public:
  // Creates the GL context, textures and studio geometry for `rig`'s cameras. The chessboard has
  // `board_cols` x `board_rows` squares. Errors: no EGL display (kUnsupported naming what was
  // tried), shader or GL failures (kInternal).
  static Result<std::unique_ptr<StudioRenderer>> create(const CameraRig& rig, int board_cols,
                                                        int board_rows, const RenderOptions& options);
  ~StudioRenderer();

  // The actor's topology: per vertex its dominant segment and position in that segment's frame
  // (for the cylindrical texture lookup), and the triangles. Called once. `closed`: every part is
  // a closed, outward-facing mesh (the body model), so its back faces are culled in camera views.
  Status set_actor(std::span<const uint8_t> segment, std::span<const Eigen::Vector3f> local,
                   std::span<const std::array<uint32_t, 3>> triangles, bool closed = false);
  // This frame's actor vertices in the world (metres); normals are recomputed.
  Status update_actor(std::span<const Eigen::Vector3f> world);

  // What is in the studio this frame.
  void show_actor(bool shown);
  void show_board(const std::optional<BoardPose>& board);
  void show_white_reference(bool shown);

  // Linear-light RGB (CV_32FC3, R G B, 1.0 = white paper under the key light) through camera i,
  // at the camera's resolution.
  Result<cv::Mat> render(int camera);
  // The same for every camera ((*out)[i] is camera i's), or for `views`: all views into one
  // framebuffer with a single readback, much faster than one render() per camera.
  Status render_all(std::vector<cv::Mat>* out);
  Status render_views(std::span<const int> views, std::vector<cv::Mat>* out);
  // The actor's silhouette in camera i (set where the actor covers the pixel centre).
  Status render_actor_silhouette(int camera, BitMask* out);
  // The actor's silhouette in every camera at once (one readback): (*out)[i] is camera i's.
  Status render_actor_silhouettes(std::vector<BitMask>* out);

  const char* gl_renderer() const;

 private:
  StudioRenderer();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fvv::sim
