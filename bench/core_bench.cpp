// Benchmarks of the core hot paths: the silhouette XOR energy over 8 views and the projection of
// a 20,000-vertex mesh. Results and the command that produced them: docs/benchmarks.md.
#include <benchmark/benchmark.h>

#include <Eigen/Geometry>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <random>
#include <vector>

#include "core/camera.h"
#include "core/mask.h"

namespace {

constexpr int kViews = 8;
constexpr int kPoints = 20000;

// A filled ellipse, the rough shape of a person's silhouette, rasterized span by span.
template <typename SetSpan>
void ellipse(int height, double cx, double cy, double rx, double ry, SetSpan set_span) {
  for (int y = 0; y < height; ++y) {
    const double dy = (y - cy) / ry;
    if (std::abs(dy) >= 1.0) continue;
    const double half = rx * std::sqrt(1.0 - dy * dy);
    set_span(y, static_cast<int>(std::lround(cx - half)), static_cast<int>(std::lround(cx + half)));
  }
}

// Camera silhouettes and a model silhouette slightly off from them, as in mid-optimization.
struct Views {
  std::vector<fvv::BitMask> model, silhouette;
  std::vector<std::vector<std::uint8_t>> model_bytes, silhouette_bytes;
};

Views make_views(int width, int height) {
  Views v;
  for (int i = 0; i < kViews; ++i) {
    v.model.emplace_back(width, height);
    v.silhouette.emplace_back(width, height);
    v.model_bytes.emplace_back(static_cast<std::size_t>(width) * height, 0);
    v.silhouette_bytes.emplace_back(static_cast<std::size_t>(width) * height, 0);
    auto bytes_span = [&](std::vector<std::uint8_t>& b) {
      return [&b, width](int y, int x0, int x1) {
        for (int x = std::max(x0, 0); x < std::min(x1, width); ++x) b[y * width + x] = 1;
      };
    };
    const double cx = width * (0.45 + 0.01 * i), cy = height * 0.5;
    ellipse(height, cx, cy, width * 0.12, height * 0.4,
            [&](int y, int a, int b) { v.silhouette[i].set_span(y, a, b); });
    ellipse(height, cx, cy, width * 0.12, height * 0.4, bytes_span(v.silhouette_bytes[i]));
    ellipse(height, cx + 3, cy - 2, width * 0.11, height * 0.41,
            [&](int y, int a, int b) { v.model[i].set_span(y, a, b); });
    ellipse(height, cx + 3, cy - 2, width * 0.11, height * 0.41, bytes_span(v.model_bytes[i]));
  }
  return v;
}

// One 8-view silhouette XOR energy on bit-packed masks (what the tracker evaluates).
void BM_BitMaskXor8Views(benchmark::State& state) {
  const Views v = make_views(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  std::size_t energy = 0;
  for (auto _ : state) {
    energy = fvv::xor_count_sum(v.model, v.silhouette);
    benchmark::DoNotOptimize(energy);
    benchmark::ClobberMemory();
  }
  state.counters["energy_px"] = static_cast<double>(energy);
  state.counters["evals/s"] =
      benchmark::Counter(1.0, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_BitMaskXor8Views)->Args({320, 240})->Args({1920, 1080});

// The same bit-packed energy with vectorization switched off for this loop: scalar POPCNT per
// 64-bit word, to show what the vectorized kernel gains.
__attribute__((optimize("no-tree-vectorize", "no-tree-slp-vectorize"))) std::size_t
scalar_xor_count(const std::uint64_t* a, const std::uint64_t* b, std::size_t n) {
  std::size_t sum = 0;
  for (std::size_t i = 0; i < n; ++i) sum += static_cast<std::size_t>(std::popcount(a[i] ^ b[i]));
  return sum;
}

void BM_BitMaskXor8ViewsScalar(benchmark::State& state) {
  const Views v = make_views(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  std::size_t energy = 0;
  for (auto _ : state) {
    energy = 0;
    for (int i = 0; i < kViews; ++i) {
      energy +=
          scalar_xor_count(v.model[i].data(), v.silhouette[i].data(), v.model[i].word_count());
    }
    benchmark::DoNotOptimize(energy);
    benchmark::ClobberMemory();
  }
  state.counters["energy_px"] = static_cast<double>(energy);
  state.counters["evals/s"] =
      benchmark::Counter(1.0, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_BitMaskXor8ViewsScalar)->Args({320, 240})->Args({1920, 1080});

// One view, masks hot in L1 (2 x 15 KiB at 320x240): the kernel's speed without the L2 traffic
// of 8 views.
void BM_BitMaskXor1View(benchmark::State& state) {
  const Views v = make_views(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  std::size_t energy = 0;
  for (auto _ : state) {
    energy = fvv::xor_count(v.model[0], v.silhouette[0]);
    benchmark::DoNotOptimize(energy);
    benchmark::ClobberMemory();
  }
  state.counters["energy_px"] = static_cast<double>(energy);
}
BENCHMARK(BM_BitMaskXor1View)->Args({320, 240});

// The same energy on one-byte-per-pixel masks, the naive reference, compiled with the same flags.
void BM_ByteMaskXor8Views(benchmark::State& state) {
  const Views v = make_views(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  std::size_t energy = 0;
  for (auto _ : state) {
    energy = 0;
    for (int i = 0; i < kViews; ++i) {
      const std::uint8_t* a = v.model_bytes[i].data();
      const std::uint8_t* b = v.silhouette_bytes[i].data();
      const std::size_t n = v.model_bytes[i].size();
      for (std::size_t j = 0; j < n; ++j) energy += a[j] != b[j];
    }
    benchmark::DoNotOptimize(energy);
    benchmark::ClobberMemory();
  }
  state.counters["energy_px"] = static_cast<double>(energy);
  state.counters["evals/s"] =
      benchmark::Counter(1.0, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_ByteMaskXor8Views)->Args({320, 240})->Args({1920, 1080});

// A studio camera 3 m from the volume and 20,000 points in a 2 m tall body-sized box.
fvv::Camera studio_camera(bool distorted) {
  const Eigen::Vector3d center(3.0, -1.0, 1.2);
  const Eigen::Vector3d z = (Eigen::Vector3d(0, 0, 1.0) - center).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d r;
  r.row(0) = x.transpose();
  r.row(1) = y.transpose();
  r.row(2) = z.transpose();
  const fvv::Distortion d =
      distorted ? fvv::Distortion::opencv({-0.28, 0.09, 0.001, -0.0005, -0.01}).value()
                : fvv::Distortion::none();
  return fvv::Camera::create("cam0", 1920, 1080, fvv::Intrinsics{1400, 1400, 959.5, 539.5}, d, r,
                             -r * center)
      .value();
}

std::vector<Eigen::Vector3f> body_points() {
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> xy(-0.3f, 0.3f), z(0.0f, 2.0f);
  std::vector<Eigen::Vector3f> points(kPoints);
  for (auto& p : points) p = Eigen::Vector3f(xy(rng), xy(rng), z(rng));
  return points;
}

// Camera::project_batch (single precision, the tracker's path).
void BM_ProjectBatch(benchmark::State& state) {
  const fvv::Camera camera = studio_camera(state.range(0) != 0);
  const auto points = body_points();
  std::vector<Eigen::Vector2f> pixels(points.size());
  for (auto _ : state) {
    benchmark::DoNotOptimize(camera.project_batch(points, pixels));
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * kPoints);
}
BENCHMARK(BM_ProjectBatch)->ArgName("opencv_distortion")->Arg(0)->Arg(1);

// Camera::project one point at a time (double precision, std::optional per point).
void BM_ProjectExact(benchmark::State& state) {
  const fvv::Camera camera = studio_camera(state.range(0) != 0);
  const auto points = body_points();
  std::vector<Eigen::Vector2d> pixels(points.size());
  for (auto _ : state) {
    for (std::size_t i = 0; i < points.size(); ++i) {
      pixels[i] = camera.project(points[i].cast<double>()).value_or(Eigen::Vector2d::Zero());
    }
    benchmark::DoNotOptimize(pixels.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * kPoints);
}
BENCHMARK(BM_ProjectExact)->ArgName("opencv_distortion")->Arg(0)->Arg(1);

// The peer: cv::projectPoints on the same points (float in, float out), with the same
// coefficients (all zero for arg 0).
void BM_CvProjectPoints(benchmark::State& state) {
  const fvv::Camera camera = studio_camera(state.range(0) != 0);
  const auto points = body_points();
  std::vector<cv::Point3f> cv_points;
  for (const auto& p : points) cv_points.emplace_back(p.x(), p.y(), p.z());
  cv::Mat r, rvec, k;
  cv::eigen2cv(camera.rotation(), r);
  cv::Rodrigues(r, rvec);
  const cv::Mat tvec = (cv::Mat_<double>(3, 1) << camera.translation().x(),
                        camera.translation().y(), camera.translation().z());
  cv::eigen2cv(camera.K(), k);
  const auto& c = camera.distortion().opencv_coeffs();
  const cv::Mat d = (cv::Mat_<double>(1, 5) << c[0], c[1], c[2], c[3], c[4]);
  std::vector<cv::Point2f> pixels;
  for (auto _ : state) {
    cv::projectPoints(cv_points, rvec, tvec, k, d, pixels);
    benchmark::DoNotOptimize(pixels.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * kPoints);
}
BENCHMARK(BM_CvProjectPoints)->ArgName("opencv_distortion")->Arg(0)->Arg(1);

}  // namespace
