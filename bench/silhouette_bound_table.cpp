// What the simulated cameras' pixels allow a silhouette to reach against the simulator's true
// masks, printed as a table (docs/silhouettes.md, bench/silhouettes_table.py --bound).
//
// The true masks (truth/masks/) are point-sampled: a pixel is the actor's when its centre is.
// A camera pixel integrates over its area (the simulator: 2x2 samples, box-filtered), so a
// pixel the outline crosses tells at best how much of it the actor covers, not on which side its
// centre lies. The bound: the same take rendered at twice the size with one sample per pixel
// (`fvv sim render --size 640x480 --supersample 1`, the same seed) has exactly the samples
// behind every pixel of the 320x240 take (the rig scales K with the size and the principal point
// by the pixel-centre convention; checked here); their mean is each pixel's coverage, and a mask
// of the pixels more than half covered is the best any per-pixel decision from the sensor's own
// samples can do, even knowing them exactly. Also reported when SESSION has silhouettes/: fvv's
// masks against the truth, with their errors split into pixels the outline crosses (coverage
// 1/4..3/4, partly the actor's) and pixels wholly inside or outside the actor (coverage 0 or 1:
// shadows, soles, colours like the studio's — errors a better method could remove).
//
// Usage: silhouette_bound_table SESSION SESSION_2X [--json]
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include <opencv2/imgproc.hpp>

#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/mask.h"

namespace {

using namespace fvv;
namespace fs = std::filesystem;

// Whether `hi` is `lo` at twice the size: same pose, K doubled about the pixel-centre convention
// (c_hi = 2 c_lo + 0.5), the same lens.
bool doubled(const Camera& lo, const Camera& hi) {
  const Intrinsics& a = lo.intrinsics();
  const Intrinsics& b = hi.intrinsics();
  return hi.width() == 2 * lo.width() && hi.height() == 2 * lo.height() &&
         std::abs(b.fx - 2 * a.fx) < 1e-6 && std::abs(b.fy - 2 * a.fy) < 1e-6 &&
         std::abs(b.cx - (2 * a.cx + 0.5)) < 1e-6 && std::abs(b.cy - (2 * a.cy + 0.5)) < 1e-6 &&
         (lo.rotation() - hi.rotation()).norm() < 1e-9 && (lo.translation() - hi.translation()).norm() < 1e-9;
}

struct Counts {
  double inter = 0, uni = 0;
  void add(const cv::Mat& a, const cv::Mat& b) {
    inter += cv::countNonZero(a & b);
    uni += cv::countNonZero(a | b);
  }
  double iou() const { return uni > 0 ? inter / uni : 1.0; }
};

}  // namespace

int main(int argc, char** argv) {
  const bool json = argc == 4 && std::string(argv[3]) == "--json";
  if (argc != 3 && !json) {
    std::fprintf(stderr, "usage: silhouette_bound_table SESSION SESSION_2X [--json]\n"
                         "  SESSION_2X: the same take rendered with --size twice as large and --supersample 1\n");
    return 2;
  }
  const fs::path lo = argv[1], hi = argv[2];
  auto rig_lo = read_calibration(lo / "truth" / "calibration.json");
  auto rig_hi = read_calibration(hi / "truth" / "calibration.json");
  if (!rig_lo.ok() || !rig_hi.ok()) {
    std::fprintf(stderr, "silhouette_bound_table: %s\n",
                 (!rig_lo.ok() ? rig_lo.error() : rig_hi.error()).message.c_str());
    return 1;
  }
  Counts oracle, ours;
  double err_partial = 0, err_whole = 0, frames = 0;
  for (const Camera& c : rig_lo->cameras) {
    const Camera* h = rig_hi->find(c.id());
    if (!h || !doubled(c, *h)) {
      std::fprintf(stderr, "silhouette_bound_table: %s in %s is not %s's camera at twice the size "
                   "(render it with the same seed, --size %dx%d and --supersample 1)\n", c.id().c_str(),
                   hi.string().c_str(), lo.string().c_str(), 2 * c.width(), 2 * c.height());
      return 1;
    }
    auto truth = FrameLogReader::open(lo / "truth" / "masks" / (c.id() + ".frames"));
    auto samples = FrameLogReader::open(hi / "truth" / "masks" / (c.id() + ".frames"));
    if (!truth.ok() || !samples.ok()) {
      std::fprintf(stderr, "silhouette_bound_table: %s\n",
                   (!truth.ok() ? truth.error() : samples.error()).message.c_str());
      return 1;
    }
    std::unique_ptr<FrameLogReader> sil;
    if (fs::exists(lo / "silhouettes" / (c.id() + ".frames"))) {
      auto s = FrameLogReader::open(lo / "silhouettes" / (c.id() + ".frames"));
      if (s.ok()) sil = std::move(*s);
    }
    for (std::size_t i = 0; i < (*truth)->frame_count(); ++i) {
      const std::uint64_t trigger = (*truth)->meta(i).trigger_index;
      const auto j = (*samples)->find_by_trigger(trigger);
      if (!j) continue;
      auto t = (*truth)->read_mask(i);
      auto s = (*samples)->read_mask(*j);
      if (!t.ok() || !s.ok()) {
        std::fprintf(stderr, "silhouette_bound_table: %s\n", (!t.ok() ? t.error() : s.error()).message.c_str());
        return 1;
      }
      const cv::Mat T = t->to_mat();
      cv::Mat coverage;  // 0, 64, 128, 191 or 255: 0..4 of the pixel's 4 samples
      cv::resize(s->to_mat(), coverage, T.size(), 0, 0, cv::INTER_AREA);
      const cv::Mat best = coverage > 128;
      oracle.add(best, T);
      ++frames;
      if (!sil) continue;
      const auto k = sil->find_by_trigger(trigger);
      if (!k) continue;
      auto m = sil->read_mask(*k);
      if (!m.ok()) continue;
      const cv::Mat M = m->to_mat();
      ours.add(M, T);
      const cv::Mat wrong = M ^ T, partial = (coverage > 0) & (coverage < 255);
      err_partial += cv::countNonZero(wrong & partial);
      err_whole += cv::countNonZero(wrong & ~partial);
    }
  }
  if (json) {
    std::printf("{\"frames\": %.0f, \"bound_iou\": %.4f, \"fvv_iou\": %.4f, \"fvv_outline_errors_per_frame\": %.2f, "
                "\"fvv_whole_pixel_errors_per_frame\": %.2f}\n", frames, oracle.iou(), ours.uni > 0 ? ours.iou() : -1.0,
                frames > 0 ? err_partial / frames : 0.0, frames > 0 ? err_whole / frames : 0.0);
    return 0;
  }
  std::printf("| session | frames x cams | bound: pixels > 1/2 covered | fvv | fvv errors per frame: outline / whole pixels |\n");
  std::printf("|---|---|---|---|---|\n");
  std::printf("| %s | %.0f | %.3f | ", lo.filename().string().c_str(), frames, oracle.iou());
  if (ours.uni > 0) {
    std::printf("%.3f | %.1f / %.1f |\n", ours.iou(), err_partial / frames, err_whole / frames);
  } else {
    std::printf("(no silhouettes/) | |\n");
  }
  return 0;
}
