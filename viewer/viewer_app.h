// `fvv view SESSION`: the interactive free-viewpoint viewer. A window (GLFW, on X11 or Wayland)
// shows FreeViewpointRenderer's image of the current frame from a virtual camera the user
// moves; time plays at the capture rate (or faster, slower, backwards one step at a time) and
// freezes while the camera keeps moving.
//
// Controls (also printed by --help and at start):
//   left drag: orbit   right drag (or shift + left): pan   wheel: zoom
//   space: play/pause   left/right: step one frame   up/down: speed x2 / /2   home: first frame
//   1..9: look through the first nine cameras   0: back to the free camera   f: freeze-and-rotate
//   w: weight overlay (cycles cameras)   k: skeleton   g: floor   s: screenshot   q, esc: quit
//   o: silhouettes — in a camera's view, the model against that camera's silhouette (SESSION/
//      silhouettes/): model-only pixels red, silhouette-only blue, the XOR count in the readout
//
// A script (--script FILE) drives the same controls without a person, for tests and recordings:
// one command per line, `#` comments:
//   key NAME            a key press (space, left, right, up, down, home, 0-9, f, w, k, o, g, s, q)
//   drag DX DY [right]  a mouse drag in pixels (left button, or right = pan)
//   scroll N            wheel steps (positive zooms in)
//   wait N              let N frames be drawn
//   screenshot FILE     write the window's image as PNG
//   quit
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "core/result.h"

namespace fvv::viewer {

struct ViewerOptions {
  std::filesystem::path package;  // SESSION/texture
  int width = 1280;
  int height = 720;
  std::filesystem::path script;   // empty: interactive
  double speed = 1.0;             // playback speed against the capture rate
  // A composite scene, as `fvv render --add / --scene` (add_composite in fv_renderer.h).
  std::vector<std::string> add;
  std::filesystem::path scene;
  bool scene_z_up = false;
  double scene_scale = 1.0;
};

// Whether this build has the window toolkit.
bool viewer_available();

// Runs until the user quits (or the script ends). kUnavailable-style errors: kUnsupported when
// there is no display (naming DISPLAY / WAYLAND_DISPLAY and `fvv render` for headless output),
// package errors as FreeViewpointRenderer::open, kParse naming the script line.
Status run_viewer(const ViewerOptions& options);

}  // namespace fvv::viewer
