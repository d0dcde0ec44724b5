// The free-viewpoint package: what `fvv texture` writes into SESSION/texture/ and what the
// viewer (`fvv render`, `fvv view`) reads. Layout and byte counts in docs/formats.md
// ("Free-viewpoint package").
//
//   texture/package.json      version, session, fps, weighting and alpha, the model (generic
//                             model resolution + the fitted shape: the geometry, once), the
//                             camera ids (the order of weight rows and texture layers), and per
//                             frame: frame number, trigger index, time, the 35 pose parameters
//   texture/calibration.json  the cameras (calibration.json format), so the package stands alone
//   texture/weights.frames    a frame log (mono8, width = vertices, height = cameras): row c is
//                             camera c's blend weight of every vertex, quantized to 0..255; the
//                             weights of a vertex sum to 255 (or are all 0: seen by no camera)
//   texture/<camera>.frames   the prepared camera textures (rgb8, zstd): the take frame with one
//                             layer of silhouette boundary removed and the foreground colours
//                             grown a few pixels outward, black elsewhere
// Frames of all logs are matched by trigger index, like every frame log of a session.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include "core/body_model.h"
#include "core/image.h"
#include "core/result.h"

namespace fvv {

struct FvPackageFrame {
  int frame = 0;           // frame number of the take (as poses.jsonl)
  std::uint64_t trigger = 0;
  double time_s = 0;
  body::Pose params{};
};

struct FvPackage {
  static constexpr int kVersion = 1;
  std::string session;
  double fps = 0;
  std::string weighting;   // "eq2" (the paper's equation 2), "eq1" or "nearest"
  double alpha = 0;        // eq2's exponent
  double model_resolution = 1.0;  // body::GenericModelOptions::resolution
  body::Shape shape;
  int vertices = 0;        // of the model at that resolution (checked on read)
  std::vector<std::string> cameras;
  std::vector<FvPackageFrame> frames;
  // Bytes per frame of the stored weights and textures (mean), and of the raw camera frames they
  // came from, for the streaming budget.
  double weight_bytes_per_frame = 0;
  double texture_bytes_per_frame = 0;
  double raw_bytes_per_frame = 0;

  // The model the package describes (generic at model_resolution with the shape).
  body::BodyModel model() const;
};

// Writes package.json atomically.
Status write_fv_package(const FvPackage& package, const std::filesystem::path& folder);
// Reads and checks package.json (kNotFound with a hint to run `fvv texture`, kParse naming the
// key, kUnsupported for another version, kCorrupt when the model's vertex count differs).
Result<FvPackage> read_fv_package(const std::filesystem::path& folder);

class FrameLogReader;  // core/frame_log.h

// One frame of the package's logs, found by its trigger index (kCorrupt naming the log and the
// trigger when the log has no such frame): the weight rows of weights.frames, which must hold
// `bytes` (vertices x cameras) bytes, and a camera's prepared texture, which must be rgb8.
Status read_package_weights(const FrameLogReader& log, std::uint64_t trigger, std::size_t bytes,
                            std::vector<std::uint8_t>* rows);
Result<Image> read_package_texture(const FrameLogReader& log, std::uint64_t trigger);

// Shape files: SESSION/shape.json, written by the tracker at initialization
//   {"bone_scale": [16 numbers], "bezier": [16 x 2 x 4 numbers]}
Status write_shape_json(const body::Shape& shape, const std::filesystem::path& path);
Result<body::Shape> read_shape_json(const std::filesystem::path& path);

}  // namespace fvv
