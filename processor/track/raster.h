// The tracker's rasterization rule and its three implementations: one triangle at a time
// (rasterize_triangle), a closed mesh by its silhouette edges only (SilhouetteRasterizer), and,
// in the GL energy, the GPU's rasterizer fed the very same 2-D vertices. All three set exactly
// the same pixels; the tests hold them to it.
//
// The rule (docs/tracking.md, "Energy"):
// - Vertices are projected on the CPU with the full camera model, distortion included
//   (Camera::project_batch), then snapped to fixed point: X = round(16 * u), Y = round(16 * v),
//   (u, v) in image pixels, pixel (0, 0) the centre of the top-left pixel (camera.h). 1/16 px is
//   exactly representable in every GPU's sub-pixel grid (8 bits on Mesa and NVIDIA), so the GPU
//   sees the same vertices bit for bit. At pyramid level L the image is 2^-L the size and
//   u_L = (u + 0.5) / 2^L - 0.5.
// - Coordinates are clamped to [-kGuardPx, size + kGuardPx] (GL would clip there and move
//   vertices); a vertex closer to the camera than kNearM is invalid and its triangles are dropped.
// - A triangle is drawn when it faces the camera: its signed area in image coordinates (v down)
//   is negative (body::Mesh is counter-clockwise seen from outside). Zero-area triangles are not.
// - Pixel (x, y) is inside when its centre (16x, 16y) is inside, ties by the top-left rule in
//   image coordinates: a centre on an edge belongs to the triangle on its right (the edge's
//   crossing X <= 16x) and a centre on a horizontal edge to the triangle below it (each edge
//   spans the half-open rows Y in [y_min, y_max)). This is what Mesa's llvmpipe does for fvv::gl
//   framebuffers (checked by GlEnergyTest); the test catches a driver that differs.
//
// Threads: everything here is a pure function of its arguments or owned state; one
// SilhouetteRasterizer per thread.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include <Eigen/Core>

#include "core/camera.h"
#include "core/mask.h"

namespace fvv::track {

inline constexpr int kSubpixelBits = 4;
inline constexpr int kSubpixel = 1 << kSubpixelBits;  // fixed-point units per pixel
inline constexpr int kGuardPx = 256;
inline constexpr double kNearM = 0.05;
inline constexpr std::int32_t kInvalid = INT32_MIN;  // Fixed2::x of an invalid vertex

// A projected vertex in fixed point (1/16 px), or x == kInvalid.
struct Fixed2 {
  std::int32_t x = kInvalid;
  std::int32_t y = kInvalid;
  bool valid() const { return x != kInvalid; }
  bool operator==(const Fixed2&) const = default;
};

using Triangle = std::array<std::uint32_t, 3>;

// Image size at pyramid level `level` (0 = full): ceil(size / 2^level), as BitMask::downsample2.
int level_size(int size, int level);

// Projects world points through `camera` and snaps them by the rule above for pyramid level
// `level` (0..4). `scratch_px`/`scratch_depth` are reused buffers. out.size() == points.size().
void project_fixed(const Camera& camera, int level, std::span<const Eigen::Vector3f> points,
                   std::vector<Eigen::Vector2f>* scratch_px, std::vector<float>* scratch_depth,
                   std::span<Fixed2> out);

// True when the triangle is drawn: all vertices valid and negative signed area.
inline bool front_facing(const Fixed2& a, const Fixed2& b, const Fixed2& c) {
  if (!a.valid() || !b.valid() || !c.valid()) return false;
  const std::int64_t area = std::int64_t{b.x - a.x} * (c.y - a.y) -
                            std::int64_t{b.y - a.y} * (c.x - a.x);
  return area < 0;
}

// Sets the pixels of one triangle (any orientation: the caller culls) in `mask`, growing `box`
// (pixels touched; start with an empty box {0,0,0,0} and the first span replaces it).
void rasterize_triangle(const Fixed2& a, const Fixed2& b, const Fixed2& c, BitMask* mask,
                        PixelBox* box);

// A closed triangle mesh rasterized through its silhouette edges: the number of front faces
// covering a pixel centre equals the winding number of the boundary between front and back
// faces (interior edges of two front faces cancel, and the tie rule above depends only on the
// undirected edge), so only edges with exactly one front-facing side are walked, and each row is
// filled between its crossings where the winding is not 0. The same pixels as rasterizing every
// front-facing triangle, at a fraction of the setup cost. Works for open meshes too (a boundary
// edge counts when its one triangle faces the camera).
class SilhouetteRasterizer {
 public:
  SilhouetteRasterizer() = default;
  // Builds the edge table of `triangles` (indices < vertex_count).
  SilhouetteRasterizer(std::span<const Triangle> triangles, int vertex_count);

  // Sets the mesh's pixels (projected vertices `v`) in `mask`, growing `box` as
  // rasterize_triangle does.
  void rasterize(std::span<const Fixed2> v, BitMask* mask, PixelBox* box);

  int triangle_count() const { return static_cast<int>(triangles_.size()); }

 private:
  // Edges as structure of arrays, so that the weights of all edges are one vectorizable loop:
  // weight = s0 * front[t0] + s1 * front[t1] (t = the sentinel index triangle_count() for a
  // missing side, whose front flag is always 0).
  std::vector<std::uint32_t> edge_a_, edge_b_;  // a < b
  std::vector<std::int32_t> edge_t0_, edge_t1_;
  std::vector<std::int8_t> edge_s0_, edge_s1_;
  std::vector<std::uint32_t> hits_;       // this call's silhouette edges
  std::vector<std::int8_t> hit_weights_;  // and their weights
  struct Crossing {
    std::int32_t x;  // first pixel whose centre is at or right of the edge
    std::int32_t w;  // winding weight
  };
  std::vector<Triangle> triangles_;
  std::vector<std::array<std::int32_t, 3>> extra_;  // edge index, triangle, sign (non-manifold)
  std::vector<std::int8_t> front_;  // per triangle, plus the sentinel
  std::vector<std::int32_t> row_count_;
  std::vector<std::int32_t> row_start_;
  struct EdgeWalk {  // an edge to walk, p above q, crossing rows [y_begin, y_end)
    Fixed2 p, q;
    std::int32_t w;
    std::int32_t y_begin, y_end;
  };
  std::vector<EdgeWalk> walks_;
  std::vector<Crossing> crossings_;
};

}  // namespace fvv::track
