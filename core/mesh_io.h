// Export of the body model: Wavefront OBJ, glTF 2.0 (binary .glb or .gltf, animated), and a
// quick orthographic preview picture for a person to look at.
#pragma once

#include <array>
#include <filesystem>
#include <span>

#include <opencv2/core.hpp>

#include "core/body_model.h"
#include "core/result.h"

namespace fvv::body {

// Writes a posed mesh as OBJ: one `g <segment>` group per segment when vertex_segment is set,
// vertex normals, metres, +Z up (Blender: import with "Z up, Y forward").
Status write_obj(const Mesh& mesh, const std::filesystem::path& path);

// Writes the model as glTF 2.0: one node per segment in the skeleton's hierarchy, each carrying
// its rigid segment mesh, under a root node that turns fvv's +Z-up world into glTF's +Y up.
// With more than one pose the poses become an animation at `fps` (node rotations, pelvis
// translation). Binary when the path ends in .glb, JSON with an embedded buffer for .gltf (either
// case; gltf_is_binary); written atomically (write_file_atomically).
// With `vertex_colors` (linear RGB per model vertex, segment meshes one after the other, e.g.
// baked from a free-viewpoint package) each mesh carries them as COLOR_0 under a white material;
// otherwise every segment has its display colour. kInvalidArgument when the count differs from
// the model's vertices.
Status write_gltf(const BodyModel& model, std::span<const Pose> poses, double fps,
                  const std::filesystem::path& path,
                  std::span<const std::array<float, 3>> vertex_colors = {});

// true for a .glb path, false for .gltf (the extension in any case); kInvalidArgument naming
// both for any other name, so that a command can refuse it before its work.
Result<bool> gltf_is_binary(const std::filesystem::path& path);

// A display colour per segment (linear RGB in [0, 1]): skin, shirt, trousers, shoes.
std::array<float, 3> segment_color(int segment);

// Renders front and side orthographic views of the posed model, flat shaded, side by side on a
// light background (width x height pixels, BGR 8-bit). For looking, not for measuring.
// With `vertex_colors` (linear RGB per model vertex, as write_gltf takes them) the triangles
// carry those instead of the segments' display colours.
cv::Mat render_preview(const BodyModel& model, const Pose& pose, int width, int height,
                       std::span<const std::array<float, 3>> vertex_colors = {});

}  // namespace fvv::body
