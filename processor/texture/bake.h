// Baking the free-viewpoint package into per-vertex colours, for exporters whose formats cannot
// carry view-dependent, time-varying texture (glTF 2.0: one colour per vertex, COLOR_0).
#pragma once

#include <array>
#include <filesystem>
#include <functional>
#include <vector>

#include "core/fv_package.h"
#include "core/result.h"

namespace fvv::texture {

struct BakeResult {
  // Linear RGB in [0, 1] per model vertex (the package's vertex order: segment meshes one after
  // the other); the colour of a vertex no camera ever saw is the mean of its seen neighbours
  // (or mid-grey when none).
  std::vector<std::array<float, 3>> colors;
  int frames_used = 0;
  std::size_t vertices_seen = 0;   // by at least one camera in at least one frame used
  std::size_t vertices_filled = 0; // coloured from neighbours
};

// For each frame used (every frame when there are at most `max_frames`, else evenly spread), each
// vertex's colour as the viewer blends it — the cameras' prepared textures at the vertex's
// projection, weighted by its blend weights — averaged over the frames in linear light, each
// frame weighted by how much camera weight the vertex had there. `package_folder` is
// SESSION/texture (package.json, calibration.json, weights.frames, <camera>.frames). Errors
// name the file (kNotFound with the command that makes the package).
Result<BakeResult> bake_vertex_colors(const std::filesystem::path& package_folder, int max_frames = 60,
                                      const std::function<void(int done, int total)>& progress = {});

}  // namespace fvv::texture
