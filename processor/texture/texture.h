// Texture generation (section 6.1 of the paper): per camera and frame a prepared texture (one
// layer of silhouette boundary removed, foreground colours grown outward so that every projected
// triangle samples foreground), per-vertex visibility from depth maps of the posed model, also
// tested at image positions displaced by a pixel or two (Fig. 6), and per-vertex blend weights
// from the angle between the vertex normal and each camera's direction, sharpened by the paper's
// equation (2). `fvv texture SESSION` writes the free-viewpoint package (core/fv_package.h).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/body_model.h"
#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/result.h"
#include "core/session.h"

namespace fvv::texture {

enum class Weighting {
  kEq2,     // w_i = 1 / (1 + max_j(1/theta_j) - 1/theta_i)^alpha (the paper's equation 2)
  kEq1,     // w_i = 1 / theta_i (equation 1)
  kNearest  // the camera with the smallest angle only (view-independent nearest camera)
};
std::string_view to_string(Weighting w);
Result<Weighting> parse_weighting(std::string_view name);

struct Options {
  Weighting weighting = Weighting::kEq2;
  double alpha = 5.0;             // equation (2)'s exponent (docs/rendering.md: chosen by leave-one-out)
  int erode_px = 1;               // silhouette boundary layers removed from the textures
  int grow_px = 4;                // pixels the foreground colours are grown outward
  double displacement_px = 1.5;   // the displaced views of the visibility test (0: none)
  double depth_tolerance_m = 0.03;
  std::string leave_out;          // a camera that gets no weight (for fvv eval render)
  std::string masks = "silhouettes";  // "silhouettes" (SESSION/silhouettes/) or "truth"
  // With the silhouette stage's masks: pixels that differ from the background but that its
  // shadow test gave to the studio (a neutral sole in the contact shadow looks like one) are
  // the actor's where the posed model covers them (its projection grown by a pixel). Needs
  // SESSION/background/; without it the silhouettes are used as they are.
  bool model_reclaims_shadow = true;
  std::filesystem::path poses;    // default SESSION/poses.jsonl
  std::filesystem::path shape;    // default SESSION/shape.json
  std::filesystem::path out;      // default SESSION/texture
  std::function<void(std::size_t done, std::size_t total)> progress;

  Status check() const;
};

// One camera's texture: `rgb` (CV_8UC3) inside `mask` (CV_8UC1, 0/255) eroded by `erode_px`,
// the colours grown `grow_px` pixels outward (each new pixel the mean of its 8-neighbours already
// inside), black elsewhere.
cv::Mat prepare_texture(const cv::Mat& rgb, const cv::Mat& mask, int erode_px, int grow_px);

// Per-vertex visibility of a posed mesh in one camera: vertex v is visible when it projects into
// the image in front of the camera, faces it (normal . direction > 0), and at its pixel and at
// the four pixels displaced by +-displacement_px in x and y, the depth map (z along the optical
// axis, metres, 0 where no surface) shows nothing nearer than its own depth minus the tolerance.
void visibility(const Camera& camera, const cv::Mat& depth, std::span<const Eigen::Vector3f> positions,
                std::span<const Eigen::Vector3f> normals, double displacement_px,
                double tolerance_m, std::vector<std::uint8_t>* visible);

// Each vertex's neighbours over the mesh's triangle edges, sorted and unique.
std::vector<std::vector<std::uint32_t>> vertex_adjacency(const body::Mesh& mesh);

// Vertices not `known` (`stride` values each in `values`, vertex-major) take the mean of their
// known neighbours' values, ring by ring outward, for at most `rounds` rings; the filled vertices
// become known. Returns how many were filled. Occluded skin (an armpit) gets the weights or the
// colours around it, not nothing.
std::size_t fill_from_neighbours(const std::vector<std::vector<std::uint32_t>>& adjacency, int stride,
                                 int rounds, std::vector<double>* values,
                                 std::vector<std::uint8_t>* known);

// Blend weights of one vertex from the angles (radians) to the cameras that see it (others
// negative): normalized to sum 1, or all 0 when no camera sees it.
void blend_weights(std::span<const double> theta, Weighting weighting, double alpha,
                   std::span<double> out);

// Quantizes normalized weights to bytes that sum to exactly 255 (all 0 stays all 0).
void quantize_weights(std::span<const double> weights, std::span<std::uint8_t> out);

struct Summary {
  std::size_t frames = 0;
  int vertices = 0;
  int cameras = 0;
  double seconds = 0;
  double unseen_vertex_fraction = 0;  // vertices no camera saw (before filling from neighbours)
  double weight_bytes_per_frame = 0;
  double texture_bytes_per_frame = 0;
  double raw_bytes_per_frame = 0;
  std::filesystem::path folder;
};

// Writes the package for every frame of the poses file. Errors name the file: kNotFound for
// missing poses/shape/silhouettes/calibration (with the command that makes it), kInvalidArgument
// for a leave_out camera not in the session.
Result<Summary> texture_session(const Session& session, const Options& options);

// Camera `id`'s silhouettes: `masks` "truth" for the simulator's true masks (truth/masks/), else
// the silhouette stage's log; the error says which was missing and what makes it.
Result<std::unique_ptr<FrameLogReader>> open_mask_log(const Session& session, const std::string& id,
                                                      const std::string& masks);

}  // namespace fvv::texture
