// Silhouette extraction (section 3.1 of the paper): per-pixel background statistics from the
// empty studio, a two-threshold test against them, a shadow test for the band between the
// thresholds, and morphological clean-up. `fvv silhouettes SESSION` runs it over a session.
//
// Per pixel and channel the model keeps the mean and standard deviation of the background
// frames. A frame pixel's distance in each channel is |I - mean| / max(sigma, min_sigma_dn):
//   - above `upper` in any channel: foreground;
//   - below `lower` in every channel: background;
//   - in between: shadow (background) when it is darker than the background by at most
//     `shadow_min_ratio` in brightness and its colour direction differs from the background's
//     by less than `shadow_angle_deg` (a shadow lowers intensity but keeps the hue), else
//     foreground.
// `shadows_beyond_upper` (on by default) also applies the shadow test to darker pixels above
// the upper threshold: a soft contact shadow under the actor darkens the floor far more than the
// noise, and the paper's band alone leaves its core in the silhouette (docs/silhouettes.md has
// the numbers with and without).
// Colour gains from calibration.json are applied to every frame first (in linear light, through
// a lookup table per camera and channel), so thresholds mean the same in every camera.
// Clean-up: an opening (removes noise specks), a closing (fills pin holes), then connected
// components smaller than `min_blob_fraction` of the image are dropped and holes smaller than
// `max_hole_fraction` filled.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/mask.h"
#include "core/result.h"
#include "core/session.h"

namespace fvv::silhouettes {

struct Options {
  double upper = 9.0;             // foreground above this many sigmas (any channel)
  double lower = 4.0;             // background below this many sigmas (all channels)
  double min_sigma_dn = 2.0;      // noise floor for sigma (8-bit levels)
  bool shadows = true;            // the shadow test (off: the whole band is foreground)
  bool shadows_beyond_upper = true;
  double shadow_angle_deg = 2.0;  // largest colour-direction difference of a shadow
  double shadow_min_ratio = 0.35; // darkest shadow: brightness / background brightness
  int open_radius = 1;            // pixels (0: none)
  int close_radius = 1;           // pixels (0: none)
  double min_blob_fraction = 4e-4;  // of the image area
  double max_hole_fraction = 6e-4;  // of the image area
  bool apply_color_gains = true;
  // Boundary matting (beyond the paper): after clean-up, every pixel within one pixel of the
  // outline is decided again by how much of it the actor covers (see refine_boundary).
  bool boundary_matting = true;
  double matting_threshold = 0.4;  // foreground at alpha >= this (docs/silhouettes.md: 0.5 is
                                   // the geometry; edge shading biases F, 0.4 measured best)

  // kInvalidArgument naming the option (e.g. lower >= upper, a negative radius).
  Status check() const;
};

// Per-channel 256-entry lookup tables that apply colour gains to sRGB-encoded 8-bit values in
// linear light: out = encode(min(1, gain * decode(in))). Gains of 1 give the identity.
std::array<std::array<std::uint8_t, 256>, 3> gain_tables(const std::array<double, 3>& gains);
// Applies the tables to an RGB (CV_8UC3, R G B order) image in place.
void apply_gain_tables(const std::array<std::array<std::uint8_t, 256>, 3>& tables, cv::Mat& rgb);

// Mean and standard deviation per pixel and channel of an empty scene.
class BackgroundModel {
 public:
  // From one or more CV_8UC3 frames of one size. kInvalidArgument for none, a wrong type or
  // sizes that differ.
  static Result<BackgroundModel> fit(std::span<const cv::Mat> frames, double min_sigma_dn = 2.0);

  int width() const { return mean_.cols; }
  int height() const { return mean_.rows; }
  const cv::Mat& mean() const { return mean_; }    // CV_32FC3
  const cv::Mat& sigma() const { return sigma_; }  // CV_32FC3, before the noise floor
  const cv::Mat& mean_linear() const { return mean_linear_; }  // CV_32FC3, linear light 0..1
  // The deviation in linear light (through the sRGB curve's slope at the mean), with the noise
  // floor `min_sigma_dn` of fit()'s caller applied: CV_32FC3.
  const cv::Mat& sigma_linear() const { return sigma_linear_; }

  // The raw per-pixel classification of one CV_8UC3 frame (255 foreground, 0 background) before
  // clean-up. The frame must have the model's size and type (a bug otherwise: aborts).
  cv::Mat classify(const cv::Mat& rgb, const Options& options) const;

 private:
  cv::Mat mean_;
  cv::Mat sigma_;
  cv::Mat mean_linear_;
  cv::Mat sigma_linear_;
};

// The background frames of one camera of a session: SESSION/background/<id>.frames with the
// camera's colour gains applied (none when `gains` is null). Errors name the camera and file: no
// background log (record the empty studio before the take), a log without intact frames.
Result<std::vector<cv::Mat>> read_session_background(const Session& session,
                                                     const std::string& camera_id,
                                                     const std::array<double, 3>* gains);

// The background model of one camera of a session, fitted to read_session_background's frames
// (the same errors).
Result<BackgroundModel> fit_session_background(const Session& session, const std::string& camera_id,
                                               const std::array<double, 3>* gains,
                                               double min_sigma_dn = 2.0);

// Opening, closing, small blobs and holes (see the top of this header). In place, CV_8UC1.
void clean_up(cv::Mat& mask, const Options& options);

// Boundary matting. The outline's pixels are part actor, part studio: the camera integrates over
// the pixel, so I = alpha F + (1 - alpha) B in linear light. With B the background model's mean
// (scaled by the brightness of the neighbouring pure-background pixels, so that a shadow beside
// the actor is part of B) and F the mean colour of the nearby interior pixels, alpha is the
// projection of I - B onto F - B; a pixel of the band (the outline and the ring outside it) is
// foreground when alpha >= `matting_threshold` (for a straight edge: when the pixel centre is
// covered, the rasterization convention of the tracker's energy). Pixels without an interior
// neighbourhood (a limb under 3 pixels wide) or where F and B are too alike keep their
// classification. `mask` is CV_8UC1 (0/255) after clean_up, `rgb` the frame it came from.
void refine_boundary(cv::Mat& mask, const cv::Mat& rgb, const BackgroundModel& model,
                     const Options& options);

// classify + clean_up (+ refine_boundary) into a bit mask.
BitMask extract(const BackgroundModel& model, const cv::Mat& rgb, const Options& options);

// Intersection over union of two masks of one size (1 when both are empty).
double iou(const BitMask& a, const BitMask& b);

// How one camera's silhouettes compare with the simulator's true masks.
struct TruthComparison {
  std::size_t frames = 0;
  double mean_iou = 0;
  double min_iou = 1;
  std::size_t false_positive_px = 0;  // set here, not in the truth (summed over frames)
  std::size_t false_negative_px = 0;  // in the truth, not set here
};

struct CameraResult {
  std::string camera_id;
  std::size_t frames = 0;
  double foreground_fraction = 0;             // mean over frames
  std::optional<TruthComparison> truth;       // when SESSION/truth/masks/<id>.frames exists
  std::optional<TruthComparison> truth_mog2;  // the OpenCV MOG2 baseline (when asked for)
};

struct SessionOptions {
  Options options;
  // Also run OpenCV's MOG2 (detectShadows, trained on the background frames, frozen during the
  // take, the same clean-up) and compare it with the truth.
  bool mog2_baseline = false;
  // Write SESSION/silhouettes/<id>.frames (off: compare only, for benchmarks).
  bool write = true;
  int threads = 0;  // cameras processed in parallel (0: hardware threads)
  // Called after each frame of each camera (from worker threads, serialized), for progress.
  std::function<void(std::size_t done, std::size_t total)> progress;
};

struct SessionResult {
  std::vector<CameraResult> cameras;
  std::size_t frames = 0;  // over all cameras
  double seconds = 0;      // wall time of the extraction
};

// Extracts the silhouettes of every camera of a session: background model from
// SESSION/background/<id>.frames, colour gains from SESSION/calibration.json (when present and
// enabled), one mask1 log per camera in SESSION/silhouettes/ with the take frames' metadata
// (written to a temporary name and renamed when complete, so a failed run leaves no half log).
// Errors name the camera and file: kNotFound for a missing background log, kInvalidArgument for
// a background log without frames or of another size, frame-log errors otherwise.
Result<SessionResult> extract_session(const Session& session, const SessionOptions& options);

// A picture for a person: for `frames` instants spread over the take, every camera's frame with
// its silhouette outlined; with truth masks, misses tinted blue and false detections red.
// BGR 8-bit.
Result<cv::Mat> contact_sheet(const Session& session, int frames = 3);

}  // namespace fvv::silhouettes
