// Per-vertex colours from the free-viewpoint package (bake.h).
#include "processor/texture/bake.h"

#include <algorithm>
#include <cmath>
#include <memory>

#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/image.h"
#include "core/srgb.h"
#include "processor/texture/texture.h"

namespace fvv::texture {
namespace {

// Bilinear sample of an RGB8 image at a pixel position ((0, 0) the centre of the top-left
// pixel), in linear light; false outside the image or where a tap is black (outside the
// prepared texture's foreground).
bool sample(const Image& img, const std::array<float, 256>& lut, double u, double v,
            std::array<float, 3>* out) {
  const int x0 = static_cast<int>(std::floor(u)), y0 = static_cast<int>(std::floor(v));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= img.width || y0 + 1 >= img.height) return false;
  const float fx = static_cast<float>(u - x0), fy = static_cast<float>(v - y0);
  std::array<float, 3> acc{0, 0, 0};
  for (int dy = 0; dy < 2; ++dy) {
    for (int dx = 0; dx < 2; ++dx) {
      const std::uint8_t* p = img.data.data() + static_cast<std::size_t>(y0 + dy) * img.stride +
                              static_cast<std::size_t>(x0 + dx) * 3;
      if (p[0] == 0 && p[1] == 0 && p[2] == 0) return false;
      const float w = (dx ? fx : 1 - fx) * (dy ? fy : 1 - fy);
      for (int c = 0; c < 3; ++c) acc[c] += w * lut[p[c]];
    }
  }
  *out = acc;
  return true;
}

}  // namespace

Result<BakeResult> bake_vertex_colors(const std::filesystem::path& folder, int max_frames,
                                      const std::function<void(int, int)>& progress) {
  FVV_ASSIGN_OR_RETURN(FvPackage package, read_fv_package(folder));
  FVV_ASSIGN_OR_RETURN(CameraRig rig, read_calibration(folder / "calibration.json"));
  const int nc = static_cast<int>(package.cameras.size());
  std::vector<const Camera*> cameras;
  std::vector<std::unique_ptr<FrameLogReader>> textures;
  for (const auto& id : package.cameras) {
    FVV_ASSIGN_OR_RETURN(const Camera* cam, rig.get(id));
    cameras.push_back(cam);
    FVV_ASSIGN_OR_RETURN(auto log, FrameLogReader::open(folder / (id + ".frames")));
    textures.push_back(std::move(log));
  }
  FVV_ASSIGN_OR_RETURN(auto weights, FrameLogReader::open(folder / "weights.frames"));
  if (package.frames.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "{}: the package has no frames",
                      (folder / "package.json").string());
  }
  const auto& lut = srgb_decode_table();

  const body::BodyModel model = package.model();
  const std::size_t nv = static_cast<std::size_t>(package.vertices);
  std::vector<std::array<double, 3>> sum(nv, {0, 0, 0});
  std::vector<double> weight_sum(nv, 0);
  const int total = static_cast<int>(package.frames.size());
  const int used = std::clamp(max_frames, 1, total);
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::uint8_t> rows;
  BakeResult out;
  for (int k = 0; k < used; ++k) {
    const FvPackageFrame& f = package.frames[static_cast<std::size_t>(
        used == total ? k : (static_cast<long>(k) * (total - 1)) / std::max(1, used - 1))];
    FVV_TRY(read_package_weights(*weights, f.trigger, nv * static_cast<std::size_t>(nc), &rows));
    body::SegmentTransforms transforms;
    model.segment_transforms(f.params, &transforms);
    model.posed_vertices(transforms, &positions);
    for (int c = 0; c < nc; ++c) {
      FVV_ASSIGN_OR_RETURN(Image tex, read_package_texture(*textures[c], f.trigger));
      const std::uint8_t* w = rows.data() + static_cast<std::size_t>(c) * nv;
      for (std::size_t v = 0; v < nv; ++v) {
        if (w[v] == 0) continue;
        auto px = cameras[c]->project(positions[v].cast<double>());
        std::array<float, 3> rgb;
        if (!px || !sample(tex, lut, px->x(), px->y(), &rgb)) continue;
        const double wt = w[v] / 255.0;
        for (int ch = 0; ch < 3; ++ch) sum[v][ch] += wt * rgb[ch];
        weight_sum[v] += wt;
      }
    }
    ++out.frames_used;
    if (progress) progress(k + 1, used);
  }

  // Unseen vertices (under an arm all take long, the soles): mean of seen neighbours, repeated
  // outward over the mesh's edges until none is left that touches a coloured one.
  std::vector<double> colors(nv * 3, 0.5);
  std::vector<std::uint8_t> known(nv, 0);
  for (std::size_t v = 0; v < nv; ++v) {
    if (weight_sum[v] <= 0) continue;
    for (int ch = 0; ch < 3; ++ch) colors[v * 3 + ch] = sum[v][ch] / weight_sum[v];
    known[v] = 1;
    ++out.vertices_seen;
  }
  const auto adjacency = vertex_adjacency(model.posed_mesh(package.frames[0].params));
  out.vertices_filled = fill_from_neighbours(adjacency, 3, static_cast<int>(nv), &colors, &known);
  out.colors.resize(nv);
  for (std::size_t v = 0; v < nv; ++v) {
    for (int ch = 0; ch < 3; ++ch) out.colors[v][ch] = static_cast<float>(colors[v * 3 + ch]);
  }
  return out;
}

}  // namespace fvv::texture
