// A built-in motion for demos and tests that must run without any data file: the generic actor
// walks a circle, then waves. Generated procedurally from gait curves, feet kept on the floor.
#pragma once

#include <vector>

#include "core/body_model.h"

namespace fvv::body {

struct BuiltinMotionOptions {
  double fps = 30;           // samples per second
  double seconds = 6;        // length of the clip
  double circle_radius = 1;  // metres, centred on the world origin
};

// Poses of `model` at 1/fps intervals. Deterministic.
std::vector<Pose> builtin_walk(const BodyModel& model, const BuiltinMotionOptions& options = {});

}  // namespace fvv::body
