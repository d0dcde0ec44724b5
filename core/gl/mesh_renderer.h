// Triangle meshes on the GPU and the three renders every user needs: a binary silhouette, a
// depth map and a shaded colour image, through calibrated cameras (camera_projection.h).
//
// Frames and units: vertex positions and normals are in the world frame (metres, +Z up), as
// body::BodyModel::posed_mesh() gives them; triangles are counter-clockwise seen from outside.
// Images come back top row first, pixel (0, 0) = the centre of the top-left pixel, exactly where
// Camera::project() puts a point (distortion per vertex, see kCameraGlsl).
//
// Rasterization rule: a pixel belongs to a triangle when its centre (u, v) is inside the
// triangle of the projected vertices (GL's sample-at-pixel-centre rule; ties on an edge are
// broken by the driver's fill rule, top-left on Mesa), so renders match a CPU scanline
// rasterizer that samples pixel centres up to pixels whose centre is within float rounding of
// an edge.
//
// Threads and lifetime: as every fvv::gl object (objects.h). The renderer changes GL state
// (framebuffer, program, VAO, viewport, scissor, depth, cull and blend state) and does not
// restore it.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include "core/body_model.h"
#include "core/gl/camera_projection.h"
#include "core/gl/framebuffer.h"
#include "core/gl/objects.h"
#include "core/gl/program.h"
#include "core/image.h"
#include "core/mask.h"

namespace fvv::gl {

// Vertex attribute locations of GpuMesh, for custom shaders.
inline constexpr GLuint kPositionLocation = 0;  // vec3, metres, world
inline constexpr GLuint kNormalLocation = 1;    // vec3, unit, world
inline constexpr GLuint kColorLocation = 2;     // vec4 from RGBA8, [0, 1]
inline constexpr GLuint kUvLocation = 3;        // vec2

// A mesh to upload; spans are borrowed for the call. positions and triangles are required;
// normals, colors and uvs are optional (empty) and otherwise must have one entry per vertex.
struct MeshData {
  std::span<const Eigen::Vector3f> positions = {};               // world, metres
  std::span<const std::array<std::uint32_t, 3>> triangles = {};  // CCW from outside
  std::span<const Eigen::Vector3f> normals = {};                 // unit, world
  std::span<const std::array<std::uint8_t, 4>> colors = {};      // RGBA8 albedo
  // Texture coordinates in the image-row convention of fvv::gl: texel (x, y) of a W x H texture
  // (y = 0 the top row) is at ((x + 0.5) / W, (y + 0.5) / H).
  std::span<const Eigen::Vector2f> uvs = {};
};

// Area-weighted vertex normals (unit; a vertex of only degenerate triangles gets +Z).
// Triangle indices must be < positions.size() (a bug otherwise: aborts).
void compute_vertex_normals(std::span<const Eigen::Vector3f> positions,
                            std::span<const std::array<std::uint32_t, 3>> triangles,
                            std::vector<Eigen::Vector3f>* normals);

enum class NormalUpdate {
  kKeep,       // leave the normals as they are
  kRecompute,  // recompute area-weighted normals from the new positions (needs has_normals())
};

// Vertex and index buffers plus their VAO. Positions and normals are separate buffers, so a
// pose update rewrites only them (glNamedBufferSubData), colours, UVs and indices stay.
class GpuMesh {
 public:
  // kInvalidArgument for an empty mesh, a wrong attribute length or a triangle index >= the
  // number of vertices (which would make the GPU read out of bounds); GL errors as Buffer.
  static Result<GpuMesh> create(const MeshData& data);
  // A posed body model mesh (one mesh, segments concatenated) with area-weighted normals when
  // `with_normals`.
  static Result<GpuMesh> from_body_mesh(const body::Mesh& mesh, bool with_normals = true);

  GpuMesh() = default;
  int vertex_count() const { return vertex_count_; }
  int triangle_count() const { return static_cast<int>(triangles_.size()); }
  bool has_normals() const { return normals_.id() != 0; }
  bool has_colors() const { return colors_.id() != 0; }
  bool has_uvs() const { return uvs_.id() != 0; }
  const VertexArray& vertex_array() const { return vao_; }

  // New positions for every vertex (world, metres), e.g. from BodyModel::posed_vertices() each
  // frame. kInvalidArgument unless positions.size() == vertex_count(), or for kRecompute on a
  // mesh without normals.
  Status update_positions(std::span<const Eigen::Vector3f> positions,
                          NormalUpdate normals = NormalUpdate::kKeep);
  // kInvalidArgument unless the mesh has normals and normals.size() == vertex_count().
  Status update_normals(std::span<const Eigen::Vector3f> normals);

  // Binds the VAO and draws triangles [first, first + count) (all by default) with the current
  // program. A range outside the mesh is a bug (aborts).
  void draw() const { draw(0, triangle_count()); }
  void draw(int first_triangle, int triangle_count) const;

 private:
  int vertex_count_ = 0;
  std::vector<std::array<std::uint32_t, 3>> triangles_;  // CPU copy, for kRecompute
  std::vector<Eigen::Vector3f> normal_scratch_;
  Buffer positions_;
  Buffer normals_;
  Buffer colors_;
  Buffer uvs_;
  Buffer indices_;
  VertexArray vao_;
};

struct ShadingOptions {
  enum class Mode {
    kUnlit,    // albedo only ("flat")
    kLambert,  // albedo * (ambient + diffuse * max(0, n . light))
  };
  Mode mode = Mode::kLambert;
  // Unit vector from the surface towards a directional light, world frame.
  Eigen::Vector3f light_direction_world = Eigen::Vector3f(0.3f, -0.5f, 0.81f).normalized();
  float ambient = 0.3f;  // >= 0
  float diffuse = 0.7f;  // >= 0
  // Face normals (from screen-space derivatives of the position) instead of the mesh's vertex
  // normals; always so for a mesh without normals.
  bool faceted = false;
  // Albedo (linear RGB in [0, 1]) when the mesh has no colours (or use_vertex_colors is false)
  // and no texture is given.
  Eigen::Vector3f base_color = Eigen::Vector3f(0.8f, 0.8f, 0.8f);
  bool use_vertex_colors = true;
  Eigen::Vector4f background = Eigen::Vector4f(0.0f, 0.0f, 0.0f, 1.0f);  // RGBA in [0, 1]

  // kInvalidArgument for a non-unit or non-finite light direction, negative or non-finite
  // ambient/diffuse, colours outside [0, 1].
  Status check() const;
};

class MeshRenderer {
 public:
  // Compiles the programs. Needs a current Context. kInvalidArgument with the compile log if a
  // driver rejects the shaders (a bug in them, or a driver below GLSL 4.50).
  static Result<MeshRenderer> create();

  // Silhouettes of `mesh` in every camera of `cameras`: (*out)[i] is cameras.camera(i)'s size,
  // set where a triangle of the mesh covers the pixel centre. All views go into one atlas
  // framebuffer (one view per tile, viewport and scissor per tile), then one glReadPixels and
  // bit-packing. Back faces are culled, no depth test. kInvalidArgument when the atlas would
  // exceed the driver's framebuffer size; GL errors as kInternal.
  Status render_silhouettes(const GpuMesh& mesh, const CameraSet& cameras,
                            std::vector<BitMask>* out);
  // One view into `out` (reusing its storage when the size matches).
  Status render_silhouette(const GpuMesh& mesh, const CameraSet& cameras, int view, BitMask* out);
  // Depth along the optical axis (z in the camera frame, metres) of the nearest surface at
  // every pixel centre, CV_32FC1, 0 where no surface covers the pixel. Back faces culled.
  Result<cv::Mat> render_depth(const GpuMesh& mesh, const CameraSet& cameras, int view);
  // Colour image (rgb8) with `shading`. `texture` (optional, borrowed) replaces the albedo by
  // texture(uv) and needs a mesh with UVs (kInvalidArgument otherwise).
  Result<Image> render_color(const GpuMesh& mesh, const CameraSet& cameras, int view,
                             const ShadingOptions& shading, const Texture2D* texture = nullptr);

  // The framebuffer of the last render_color / render_depth (e.g. to sample it as a texture
  // or read it with another format); nullptr before the first.
  const Framebuffer* color_framebuffer() const { return color_fb_ ? &*color_fb_ : nullptr; }
  const Framebuffer* depth_framebuffer() const { return depth_fb_ ? &*depth_fb_ : nullptr; }

 private:
  // Renders views[k] of `cameras` into tile k of `*fb` (created or resized as needed) and
  // reads them back into out[k].
  Status silhouettes(const GpuMesh& mesh, const CameraSet& cameras, std::span<const int> views,
                     std::optional<Framebuffer>* fb, std::span<BitMask> out);
  // Binds the view's camera, a framebuffer of its size and the common raster state.
  Status begin_view(const CameraSet& cameras, int view, std::optional<Framebuffer>* fb,
                    const FramebufferOptions& options);

  Program silhouette_program_;
  Program depth_program_;
  Program color_program_;
  // Uniform locations of color_program_.
  struct ColorUniforms {
    GLint mode, light, ambient, diffuse, faceted, base_color, use_colors, use_texture;
  } color_uniforms_{};
  std::optional<Framebuffer> silhouette_fb_;
  std::optional<Framebuffer> depth_fb_;
  std::optional<Framebuffer> color_fb_;
  std::optional<Framebuffer> single_silhouette_fb_;
  std::vector<std::uint8_t> scratch_;
};

}  // namespace fvv::gl
