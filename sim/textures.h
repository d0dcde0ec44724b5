// Procedural textures of the simulated studio: the actor's clothes, skin and face, the floor, the
// walls, and the calibration targets. Detail on purpose (stripes, a printed number front and back,
// a face, fabric grain) so that texture blending can later be judged by eye and by PSNR.
//
// Actor textures are one RGB image per body segment, addressed by the segment's cylindrical
// coordinates: u = (angle about the bone, from the actor's right towards the front) / 2pi in
// [0, 1), v = position along the bone / bone length (0 at the proximal joint; may leave [0, 1] on
// the rounded ends, the renderer clamps). Row 0 of each image is v = 1.
#pragma once

#include <array>
#include <cstdint>

#include <opencv2/core.hpp>

#include "core/body_model.h"

namespace fvv::sim {

// The actor's outfit, drawn from a seed.
struct ActorLook {
  cv::Vec3b skin{196, 148, 118};     // RGB
  cv::Vec3b shirt{40, 92, 170};
  cv::Vec3b shirt_stripe{235, 235, 230};
  cv::Vec3b trousers{52, 56, 70};
  cv::Vec3b shoes{90, 56, 32};
  cv::Vec3b hair{48, 32, 22};
  int number = 23;  // printed on the shirt, front and back
  static ActorLook from_seed(uint64_t seed);
};

// RGB (not BGR) 8-bit textures, one per segment, 512x256 (trunk, head) or 256x256.
std::array<cv::Mat, body::kNumSegments> make_actor_textures(const ActorLook& look, uint64_t seed);

// A 1024x1024 RGB floor texture (grey vinyl with seams and scuffs), tiled once per `tile_m`.
cv::Mat make_floor_texture(uint64_t seed);
// A 1024x512 RGB wall texture (a matte backdrop cloth with folds).
cv::Mat make_wall_texture(uint64_t seed);
// A chessboard with `cols` x `rows` squares (inner corners (cols-1) x (rows-1)) and a white margin
// of one square, `px_per_square` pixels per square; RGB.
cv::Mat make_chessboard_texture(int cols, int rows, int px_per_square);

}  // namespace fvv::sim
