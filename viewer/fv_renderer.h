// The free-viewpoint renderer (section 6 of the paper): the tracked body model, posed per frame,
// textured from every camera at once by projective texturing (one texture array, each camera's
// texture coordinates computed per vertex through its calibrated lens model, kCameraGlsl),
// blended with the package's per-vertex weights, and placed on a floor with a contact shadow.
// It reads only the free-viewpoint package (core/fv_package.h): `fvv render`, `fvv view` and
// `fvv eval render` use it.
//
// Threads: one thread; it owns a GL context (headless EGL) and makes it current in open().
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/calibration_io.h"
#include "core/fv_package.h"
#include "core/image.h"
#include "core/result.h"

namespace fvv::viewer {

struct RenderSettings {
  bool floor = true;                 // the studio floor with the actor's contact shadow
  bool shadow = true;
  bool actor = true;
  int samples = 4;                   // MSAA samples (1: none)
  Eigen::Vector3f background{0.16f, 0.18f, 0.22f};  // linear-ish RGB in [0, 1]
  // Overlays: the weight of one camera as a heat map (-1: none), the skeleton's joints.
  int weight_overlay_camera = -1;
  bool skeleton = false;
};

// Where another package's actor stands in the scene (composite scenes, sections 1 and 8 of the
// paper): its world turned by heading_deg about +Z and moved by (x, y) metres on the floor.
struct Placement {
  double x = 0;
  double y = 0;
  double heading_deg = 0;
};

// A static mesh of the virtual environment: world metres, +Z up, counter-clockwise triangles
// from outside, one normal and one linear RGB albedo per vertex.
struct SceneMesh {
  std::vector<Eigen::Vector3f> positions, normals, colors;
  std::vector<std::array<std::uint32_t, 3>> triangles;
};

// Reads a Wavefront OBJ (triangulated on reading; material diffuse colours from its MTL files,
// grey without) into world coordinates: `y_up` turns the usual +Y-up OBJ into fvv's +Z up,
// `scale` converts its units to metres. kNotFound / kParse naming the file.
Result<SceneMesh> load_obj_scene(const std::filesystem::path& path, bool y_up = true, double scale = 1.0);

class FreeViewpointRenderer;

// Adds the actors of `add` ("SESSION[@X,Y[,HEADING_DEG]]", a session or its texture/ package and
// where its actor stands) and the OBJ `scene` (if not empty) to a renderer: the command line's
// `--add` and `--scene`. kInvalidArgument naming a malformed placement; errors of add_actor and
// load_obj_scene otherwise.
Status add_composite(FreeViewpointRenderer& renderer, const std::vector<std::string>& add,
                     const std::filesystem::path& scene, bool scene_z_up, double scene_scale);

class FreeViewpointRenderer {
 public:
  // Reads the package in `folder` (SESSION/texture), its calibration.json and weight and
  // texture logs, builds the model, creates a GL context and the GPU objects. kNotFound with a
  // hint when there is no package; kUnsupported for more than 8 cameras.
  static Result<std::unique_ptr<FreeViewpointRenderer>> open(const std::filesystem::path& folder);
  ~FreeViewpointRenderer();

  // Another free-viewpoint package in the same scene (its own weights, textures and model),
  // placed by `placement`; it plays in step with the first, looping through its own frames.
  // Errors as open().
  Status add_actor(const std::filesystem::path& folder, const Placement& placement);
  // A static environment mesh drawn with the actors (kInvalidArgument for a malformed mesh).
  Status add_scene(const SceneMesh& mesh);
  int actor_count() const;
  // Actor i's root (pelvis) in the scene in the current frame, metres.
  Eigen::Vector3d actor_root(int i) const;

  // The first package's (the one open() read).
  const FvPackage& package() const;
  const CameraRig& cameras() const;
  int frame_count() const;
  // Poses the model and loads the weights and camera textures of frame `index`
  // (0 <= index < frame_count(); kOutOfRange otherwise). Cached: the same index is free.
  Status set_frame(int index);
  int frame() const;
  // The actor's root (pelvis) position in the current frame, world metres.
  Eigen::Vector3d root() const;

  // Renders the current frame through `view` (any fvv::Camera; its distortion is applied per
  // vertex) at the view's size. rgb8, top row first.
  Result<Image> render(const Camera& view, const RenderSettings& settings);
  // The same into `out`, reusing its buffer when it has the view's size (for render loops).
  Status render_into(const Camera& view, const RenderSettings& settings, Image* out);
  // Releases the renderer's GL context from this thread (render() makes it current again), so
  // that a window's context can be made current in between (one current context per thread).
  void release_context();

 private:
  FreeViewpointRenderer();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A pinhole camera (no distortion) at `eye` looking at `target`, +Z up, with a vertical field
// of view in degrees. kInvalidArgument when eye and target coincide or the view is vertical.
Result<Camera> look_at(const std::string& id, int width, int height, double vertical_fov_deg,
                       const Eigen::Vector3d& eye, const Eigen::Vector3d& target);

}  // namespace fvv::viewer
