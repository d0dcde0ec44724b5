#include "processor/track/tracker.h"

#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <thread>
#include <unordered_map>

#include <opencv2/imgproc.hpp>

#include "processor/track/energy.h"

namespace fvv::track {
namespace {

using body::BodyModel;
using body::Pose;
namespace param = body::param;
namespace seg = body::seg;

// Runs two functions at once: the first on the calling thread, the second on one persistent
// worker thread (woken through std::atomic::wait after a short spin, no thread start per call).
class PairRunner {
 public:
  PairRunner() : thread_([this] { loop(); }) {}
  ~PairRunner() {
    job_ = nullptr;
    stop_ = true;
    request_.fetch_add(1);
    request_.notify_one();
    thread_.join();
  }
  void run(const std::function<void()>& first, const std::function<void()>& second) {
    job_ = &second;
    const std::uint32_t r = request_.fetch_add(1) + 1;
    request_.notify_one();
    first();
    if (spin_until([&] { return done_.load(std::memory_order_acquire) == r; })) return;
    for (std::uint32_t d = done_.load(); d != r; d = done_.load()) done_.wait(d);
  }

 private:
  void loop() {
    std::uint32_t seen = 0;
    for (;;) {
      // The calls come in quick succession (a compass step every 50-300 us): spin briefly
      // before sleeping, since a futex wake-up costs about as much as an evaluation.
      if (!spin_until([&] { return request_.load(std::memory_order_acquire) != seen; })) {
        request_.wait(seen);
      }
      seen = request_.load();
      if (stop_) return;
      (*job_)();
      done_.store(seen);
      done_.notify_one();
    }
  }
  // Polls `ready` for up to kSpinNs; true when it became true.
  template <typename F>
  static bool spin_until(F&& ready) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::nanoseconds(kSpinNs);
    for (;;) {
      for (int i = 0; i < 32; ++i) {
        if (ready()) return true;
#if defined(__x86_64__) || defined(__i386__)
        __builtin_ia32_pause();
#endif
      }
      if (std::chrono::steady_clock::now() >= deadline) return ready();
    }
  }
  // Long enough for the gaps between a search's steps, short enough not to matter when idle.
  static constexpr std::int64_t kSpinNs = 100'000;
  const std::function<void()>* job_ = nullptr;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint32_t> request_{0}, done_{0};
  std::thread thread_;
};

// Shape parameters searched at initialization: multipliers of the generic shape.
struct ShapeParam {
  std::vector<int> segments;
  int kind;  // 0: bone scale, 1: width across (Bezier axis 0), 2: width front-back (axis 1)
  std::vector<int> inverse = {};  // kind 0 only: segments scaled by 1 / factor at the same time
  // A width that carries joints: scanned by scan_shape with TrackOptions::fit_pelvis_width.
  bool joints = false;
};
const std::vector<ShapeParam>& shape_params() {
  static const std::vector<ShapeParam> p = [] {
    std::vector<ShapeParam> v;
    const std::vector<std::vector<int>> lengths = {
        {seg::kPelvis, seg::kLowerTrunk, seg::kUpperTrunk}, {seg::kHead},
        {seg::kLUpperArm, seg::kRUpperArm}, {seg::kLForearm, seg::kRForearm},
        {seg::kLThigh, seg::kRThigh}, {seg::kLShank, seg::kRShank}};
    for (const auto& s : lengths) v.push_back({s, 0});
    // Legs against trunk at about the same height: the valley a coordinate search cannot
    // follow one length at a time (a longer leg alone lifts the whole upper body).
    v.push_back({{seg::kLThigh, seg::kRThigh, seg::kLShank, seg::kRShank},
                 0,
                 {seg::kPelvis, seg::kLowerTrunk, seg::kUpperTrunk}});
    v.push_back({{seg::kLThigh, seg::kRThigh}, 0, {seg::kPelvis, seg::kLowerTrunk, seg::kUpperTrunk}});
    const std::vector<std::vector<int>> widths = {
        {seg::kPelvis}, {seg::kLowerTrunk}, {seg::kUpperTrunk}, {seg::kHead},
        {seg::kLUpperArm, seg::kRUpperArm}, {seg::kLForearm, seg::kRForearm},
        {seg::kLThigh, seg::kRThigh}, {seg::kLShank, seg::kRShank}};
    for (const auto& s : widths) {
      // The pelvis's width across carries the hip joints (BodyModel shapes a joint's offset with
      // its parent segment): a wider pelvis moves both legs out, which the silhouettes accept
      // only with the leg angles re-fitted; with the angles carried over, the thighs' width
      // compensates instead and the hips stay where they were.
      v.push_back({s, 1, {}, s.front() == seg::kPelvis});
      v.push_back({s, 2});
    }
    return v;
  }();
  return p;
}

body::Shape make_shape(std::span<const double> factors) {
  body::Shape shape;
  const auto& params = shape_params();
  for (std::size_t i = 0; i < params.size(); ++i) {
    for (int s : params[i].segments) {
      if (params[i].kind == 0) {
        shape.bone_scale[s] *= factors[i];
      } else {
        for (double& c : shape.bezier[s][params[i].kind - 1]) c *= factors[i];
      }
    }
    for (int t : params[i].inverse) shape.bone_scale[t] /= factors[i];
  }
  return shape;
}

// Minimum search steps per parameter (m for translations and limb tips, rad otherwise).
double min_step(int p) {
  if (p < 3) return 0.01;
  if (p < param::kLArm) return 0.03;
  if (p < param::kLHand) return (p - param::kLArm) % 4 == 3 ? 0.1 : 0.015;
  return 0.1;
}
double max_step(int p) {
  if (p < 3) return 0.15;
  if (p < param::kLArm) return 0.4;
  if (p < param::kLHand) return (p - param::kLArm) % 4 == 3 ? 0.8 : 0.15;
  return 0.5;
}

}  // namespace

double arm_twist_deg(const BodyModel& model, const Pose& pose, int limb, double* swing_deg) {
  const int p0 = BodyModel::limb_param_offset(limb);
  body::LimbParams lp;
  lp.tip = Eigen::Vector3d(pose[p0], pose[p0 + 1], pose[p0 + 2]);
  lp.swivel = pose[p0 + 3];
  const Eigen::Matrix3d R = model.limb_angles(limb, lp).upper_in_parent;
  const Eigen::Vector3d down(0, 0, -1);
  const Eigen::Vector3d bone = R * down;
  const double c = std::clamp(bone.dot(down), -1.0, 1.0);
  *swing_deg = std::acos(c) * 180 / M_PI;
  if (c < -0.999) return 0;  // straight up: the swing's axis is undefined (and no limit there)
  // The swing by Rodrigues' formula, K the cross-product matrix of down x bone.
  const Eigen::Vector3d k = down.cross(bone);
  Eigen::Matrix3d K;
  K << 0, -k.z(), k.y(), k.z(), 0, -k.x(), -k.y(), k.x(), 0;
  const Eigen::Matrix3d swing = Eigen::Matrix3d::Identity() + K + K * K / (1 + c);
  const Eigen::Vector3d x = swing.transpose() * R * Eigen::Vector3d::UnitX();  // about down
  return std::atan2(x.y(), x.x()) * 180 / M_PI;
}

// The four mocap clips' true poses stay at least 15 degrees inside the limit (at most 75 degrees
// of twist below 60 degrees of swing); the tracker's wrong elbows in 007_01 (frames 53-63) and
// 131_01 (108-113) lay outside it (128-176 degrees).
bool arm_twist_valid(const BodyModel& model, const Pose& pose, int limb, double limit_deg) {
  double swing = 0;
  const double twist = std::abs(arm_twist_deg(model, pose, limb, &swing));
  const double limit =
      limit_deg + std::clamp((swing - 45.0) / 45.0, 0.0, 1.0) * (180.0 - limit_deg);
  return twist <= limit;
}

bool inside_torso(const BodyModel& model, const body::SegmentTransforms& transforms,
                  const Eigen::Vector3d& point) {
  for (int segment : {body::seg::kPelvis, body::seg::kLowerTrunk, body::seg::kUpperTrunk}) {
    const auto& vertices = model.segment_mesh(segment).vertices;
    if (vertices.empty()) continue;
    Eigen::Vector3f lo = vertices.front(), hi = vertices.front();
    for (const Eigen::Vector3f& v : vertices) {
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
    }
    const body::RigidTransform& t = transforms[static_cast<std::size_t>(segment)];
    const Eigen::Vector3f q = (t.R.transpose() * (point - t.t)).cast<float>();
    const Eigen::Vector3f centre = 0.5f * (lo + hi), half = 0.5f * (hi - lo);
    if (std::abs(q.x() - centre.x()) < 0.5f * half.x() &&
        std::abs(q.y() - centre.y()) < 0.5f * half.y() && q.z() > lo.z() && q.z() < hi.z()) {
      return true;
    }
  }
  return false;
}

Status TrackOptions::check() const {
  if (!(lod >= 0.1 && lod <= 1.0)) {
    return make_error(ErrorCode::kInvalidArgument, "track: lod {} outside [0.1, 1]", lod);
  }
  if (threads != 1 && threads != 2) {
    return make_error(ErrorCode::kInvalidArgument, "track: threads must be 1 or 2, not {}",
                      threads);
  }
  if (!(lost_factor > 1.0)) {
    return make_error(ErrorCode::kInvalidArgument, "track: lost_factor {} must be above 1",
                      lost_factor);
  }
  if (shape_rounds < 0 || shape_rounds > 10) {
    return make_error(ErrorCode::kInvalidArgument, "track: shape_rounds {} outside 0..10",
                      shape_rounds);
  }
  if (elbow_twist_limit_deg != 0 &&
      !(elbow_twist_limit_deg >= 30 && elbow_twist_limit_deg <= 180)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "track: the elbow twist limit (--elbow-twist-limit) {} must be 0 (off) "
                      "or 30..180 degrees",
                      elbow_twist_limit_deg);
  }
  return {};
}

struct Tracker::Impl {
  static constexpr std::size_t kReachKeep = 3;  // reach_search: candidates refined
  struct Worker {
    std::unique_ptr<BodyModel> model;
    std::array<std::unique_ptr<CpuEnergy>, 3> energy;  // pyramid levels 0, 1, 2
  };
  TrackOptions options;
  std::vector<Camera> cameras;
  std::vector<Worker> workers;
  std::unique_ptr<PairRunner> runner;
  std::vector<BitMask> valid_masks;  // the silhouettes dilated by 2 px, for the validity test
  std::vector<Pose> history;         // last fitted poses, newest last (at most 2)
  std::vector<std::int64_t> recent;  // recent frame energies
  std::int64_t evaluations = 0;
  bool scan_pelvis_width = false;    // scan_shape takes the pelvis width (initialize's second run)

  Status set_masks(std::span<const BitMask> masks) {
    forget_scores();
    for (Worker& w : workers) {
      for (auto& e : w.energy) FVV_TRY(e->set_silhouettes(masks));
    }
    valid_masks.clear();
    const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_ELLIPSE, {5, 5});
    for (const BitMask& m : masks) {
      cv::Mat d;
      cv::dilate(m.to_mat(), d, kernel);
      FVV_ASSIGN_OR_RETURN(BitMask b, BitMask::from_mat(d));
      valid_masks.push_back(std::move(b));
    }
    return {};
  }

  // Energies already computed for this frame's silhouettes and this shape, per pyramid level:
  // a compass search comes back to poses it has scored (the step back after every accepted
  // step), and the energy of a pose is exact whatever state the incremental energy is in.
  struct PoseHash {
    std::size_t operator()(const Pose& p) const {
      std::uint64_t h = 1469598103934665603ull;  // FNV-1a over the parameters' bits
      for (double x : p) {
        h ^= std::bit_cast<std::uint64_t>(x);
        h *= 1099511628211ull;
      }
      return static_cast<std::size_t>(h ^ (h >> 29));
    }
  };
  struct PoseEqual {  // bitwise, like the hash (0.0 and -0.0 differ: only a missed hit)
    bool operator()(const Pose& a, const Pose& b) const {
      return std::memcmp(a.data(), b.data(), sizeof(Pose)) == 0;
    }
  };
  std::array<std::unordered_map<Pose, std::int64_t, PoseHash, PoseEqual>, 3> scored;
  void forget_scores() {
    for (auto& m : scored) m.clear();
  }

  // Energies of `poses` at `level`, split between the threads in two contiguous halves; poses
  // scored before (`scored`) are not evaluated again.
  // With `only` >= 0 everything runs on that worker (inside a job that already runs on it, whose
  // model may have a shape of its own: no cache).
  std::vector<std::int64_t> evaluate(std::span<const Pose> poses, int level, int only = -1) {
    std::vector<std::int64_t> out(poses.size());
    if (only >= 0) {
      for (std::size_t i = 0; i < poses.size(); ++i) {
        out[i] = workers[only].energy[level]->evaluate(poses[i]);
      }
      return out;
    }
    auto& known = scored[static_cast<std::size_t>(level)];
    std::vector<std::size_t> todo;
    todo.reserve(poses.size());
    for (std::size_t i = 0; i < poses.size(); ++i) {
      if (auto it = known.find(poses[i]); it != known.end()) {
        out[i] = it->second;
      } else {
        todo.push_back(i);
      }
    }
    evaluations += static_cast<std::int64_t>(todo.size());
    auto range = [&](int w, std::size_t a, std::size_t b) {
      for (std::size_t k = a; k < b; ++k) {
        out[todo[k]] = workers[w].energy[level]->evaluate(poses[todo[k]]);
      }
    };
    if (workers.size() == 1 || todo.size() < 2) {
      range(0, 0, todo.size());
    } else {
      const std::size_t half = (todo.size() + 1) / 2;
      runner->run([&] { range(0, 0, half); }, [&] { range(1, half, todo.size()); });
    }
    for (std::size_t i : todo) known.emplace(poses[i], out[i]);
    return out;
  }
  std::int64_t evaluate(const Pose& pose, int level, int only = -1) {
    return evaluate(std::span<const Pose>(&pose, 1), level, only)[0];
  }

  // Compass search over `params` with initial `steps`: try +step and -step of each parameter
  // (in parallel), keep the better if it lowers the energy; halve all steps after a sweep that
  // found nothing, `halvings` times.
  // Limb tips beyond reach are clamped by the kinematics, so the energy is flat there and a
  // search would wander off: keep every tip on the reachable shell of its limb.
  // `worker`: whose model's limb lengths (inside fit_shape each worker holds a shape of its own).
  void clamp_reach(Pose* p, int worker = 0) const {
    const BodyModel& m = *workers[static_cast<std::size_t>(worker)].model;
    for (int limb = 0; limb < body::kNumLimbs; ++limb) {
      const int p0 = BodyModel::limb_param_offset(limb);
      Eigen::Vector3d tip((*p)[p0], (*p)[p0 + 1], (*p)[p0 + 2]);
      const double a = m.limb_upper_length(limb), b = m.limb_lower_length(limb);
      const double r = tip.norm(), hi = 0.995 * (a + b), lo = std::abs(a - b) + 0.02;
      if (r > hi || (r < lo && r > 1e-9)) {
        tip *= std::clamp(r, lo, hi) / r;
        for (int k = 0; k < 3; ++k) (*p)[p0 + k] = tip[k];
      }
    }
  }

  // With `limb` >= 0, candidates that put that limb in an invalid pose (valid_limb) are skipped.
  std::int64_t pattern(Pose* pose, std::span<const int> params, std::vector<double> steps,
                       int level, int halvings = 3, int max_sweeps = 30, int only = -1,
                       int limb = -1) {
    std::int64_t best = evaluate(*pose, level, only);
    int halved = 0;
    for (int sweep = 0; sweep < max_sweeps && halved <= halvings; ++sweep) {
      bool improved = false;
      for (std::size_t i = 0; i < params.size(); ++i) {
        std::array<Pose, 2> c{*pose, *pose};
        c[0][params[i]] += steps[i];
        c[1][params[i]] -= steps[i];
        clamp_reach(&c[0], std::max(only, 0));
        clamp_reach(&c[1], std::max(only, 0));
        // An invalid candidate is never taken, so it is not evaluated either (the same result
        // as evaluating it and discarding the energy, without the rasterization).
        const bool ok0 = limb < 0 || valid_limb(c[0], limb), ok1 = limb < 0 || valid_limb(c[1], limb);
        std::array<std::int64_t, 2> e{std::numeric_limits<std::int64_t>::max(),
                                      std::numeric_limits<std::int64_t>::max()};
        if (ok0 && ok1) {
          const auto both = evaluate(c, level, only);
          e = {both[0], both[1]};
        } else if (ok0 || ok1) {
          e[ok0 ? 0 : 1] = evaluate(c[ok0 ? 0 : 1], level, only);
        }
        const int k = e[1] < e[0] ? 1 : 0;
        if (e[k] < best) {
          best = e[k];
          *pose = c[k];
          improved = true;
        }
      }
      if (!improved) {
        for (double& s : steps) s *= 0.5;
        ++halved;
      }
    }
    return best;
  }

  // Section 5.3's validity: the limb's middle joint and tip project inside (2 px of) every
  // silhouette that sees them (with TrackOptions::torso_box, and lie outside the torso box).
  bool valid_limb(const Pose& pose, int limb) const {
    const bool arm = limb == body::limb::kLArm || limb == body::limb::kRArm;
    if (arm && options.elbow_twist_limit_deg > 0 &&
        !arm_twist_valid(*workers[0].model, pose, limb, options.elbow_twist_limit_deg)) {
      return false;
    }
    body::SegmentTransforms t;
    workers[0].model->segment_transforms(pose, &t);
    body::JointPositions j;
    workers[0].model->joint_positions(t, &j);
    const int root = BodyModel::limb_root_joint(limb);
    if (options.torso_box && (inside_torso(*workers[0].model, t, j[root + 1]) ||
                              inside_torso(*workers[0].model, t, j[root + 2]))) {
      return false;
    }
    for (int joint : {root + 1, root + 2}) {
      for (std::size_t v = 0; v < cameras.size(); ++v) {
        const auto px = cameras[v].project(j[joint]);
        if (!px || !cameras[v].in_image(*px)) continue;
        if (!valid_masks[v].get(static_cast<int>(std::lround(px->x())),
                                static_cast<int>(std::lround(px->y())))) {
          return false;
        }
      }
    }
    return true;
  }

  // Coarse to fine grids of 3 values per limb parameter (81 poses each) at level 1, valid poses
  // only: the first at least `tip` m / `swivel` rad wide (a limb can move far in one frame, and
  // after a restart there is no motion history), each next one half as wide around the best so
  // far; then a downhill pattern search at full resolution. Arms move faster than legs, and a
  // wide leg grid lets a leg jump onto the other leg's silhouette where they cross in a walk.
  std::int64_t fit_limb(Pose* pose, int limb, std::span<const double> range) {
    const bool arm = limb == body::limb::kLArm || limb == body::limb::kRArm;
    const double tip = arm ? 0.12 : 0.08, swivel = arm ? 0.6 : 0.5;
    const int rounds = arm ? 4 : 3;
    const int p0 = BodyModel::limb_param_offset(limb);
    std::array<double, 4> r{std::max(range[0], tip), std::max(range[1], tip),
                            std::max(range[2], tip), std::max(range[3], swivel)};
    for (int round = 0; round < rounds; ++round) {
      std::vector<Pose> grid;
      for (int a = -1; a <= 1; ++a) {
        for (int b = -1; b <= 1; ++b) {
          for (int c = -1; c <= 1; ++c) {
            for (int d = -1; d <= 1; ++d) {
              Pose q = *pose;
              q[p0] += a * r[0];
              q[p0 + 1] += b * r[1];
              q[p0 + 2] += c * r[2];
              q[p0 + 3] += d * r[3];
              clamp_reach(&q);
              if ((a | b | c | d) == 0 || valid_limb(q, limb)) grid.push_back(q);
            }
          }
        }
      }
      const auto e = evaluate(grid, 1);
      *pose = grid[static_cast<std::size_t>(std::min_element(e.begin(), e.end()) - e.begin())];
      for (double& x : r) x *= 0.5;
    }
    const std::array<int, 4> params{p0, p0 + 1, p0 + 2, p0 + 3};
    return pattern(pose, params, {r[0], r[1], r[2], r[3]}, 0, 2, 8, -1, limb);
  }

  // Re-initializes a lost limb (one whose middle joint or tip has left the silhouettes, where
  // every grid candidate near it is invalid too, so that fit_limb cannot move it): a grid over
  // the limb's whole reach at level 1 -- tip directions spread evenly over the sphere, three
  // distances, six swivels -- valid poses only, then fit_limb from the best few. Keeps the
  // result only if it lowers the full-resolution energy; returns whether it did.
  bool reach_search(Pose* pose, int limb) {
    const BodyModel& m = *workers[0].model;
    const int p0 = BodyModel::limb_param_offset(limb);
    const double a = m.limb_upper_length(limb), b = m.limb_lower_length(limb);
    const double lo = std::abs(a - b) + 0.03, hi = 0.99 * (a + b);
    constexpr int kDirections = 64;
    const double golden = M_PI * (3.0 - std::sqrt(5.0));
    std::vector<Pose> grid;
    for (int i = 0; i < kDirections; ++i) {
      const double z = 1.0 - (2.0 * i + 1.0) / kDirections, rho = std::sqrt(1.0 - z * z);
      const Eigen::Vector3d dir(rho * std::cos(golden * i), rho * std::sin(golden * i), z);
      for (double f : {0.3, 0.65, 1.0}) {
        for (int k = 0; k < 6; ++k) {
          Pose q = *pose;
          const Eigen::Vector3d tip = (lo + f * (hi - lo)) * dir;
          for (int c = 0; c < 3; ++c) q[p0 + c] = tip[c];
          q[p0 + 3] = -M_PI + k * M_PI / 3;
          if (valid_limb(q, limb)) grid.push_back(q);
        }
      }
    }
    if (grid.empty()) return false;
    const auto e = evaluate(grid, 1);
    std::vector<std::size_t> order(grid.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    const std::size_t keep = std::min<std::size_t>(kReachKeep, order.size());
    std::partial_sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(keep),
                      order.end(), [&](std::size_t x, std::size_t y) {
                        return e[x] < e[y] || (e[x] == e[y] && x < y);
                      });
    std::vector<double> small(4);
    for (int k = 0; k < 4; ++k) small[k] = min_step(p0 + k);
    std::int64_t best = evaluate(*pose, 0);
    bool improved = false;
    for (std::size_t i = 0; i < keep; ++i) {
      Pose q = grid[order[i]];
      const std::int64_t eq = fit_limb(&q, limb, small);
      if (eq < best) {
        best = eq;
        *pose = q;
        improved = true;
      }
    }
    return improved;
  }

  // The whole hierarchy from `start`, search ranges `range` (per parameter).
  std::int64_t fit(Pose* pose, std::span<const double> range) {
    auto steps_of = [&](std::span<const int> ps, double f) {
      std::vector<double> s;
      for (int p : ps) s.push_back(range[p] * f);
      return s;
    };
    const std::array<int, 6> root{0, 1, 2, 3, 4, 5};
    pattern(pose, root, steps_of(root, 1.0), 1, 2);
    pattern(pose, root, steps_of(root, 0.5), 0, 2);
    std::array<int, 9> trunk;
    for (int i = 0; i < 9; ++i) trunk[i] = param::kLowerTrunk + i;
    pattern(pose, trunk, steps_of(trunk, 1.0), 0, 2);
    for (int limb = 0; limb < body::kNumLimbs; ++limb) {
      const int p0 = BodyModel::limb_param_offset(limb);
      fit_limb(pose, limb, range.subspan(static_cast<std::size_t>(p0), 4));
    }
    const std::array<int, 4> ends{param::kLHand, param::kRHand, param::kLFoot, param::kRFoot};
    pattern(pose, ends, steps_of(ends, 1.0), 0, 2);
    return refine_root_trunk(pose, range);
  }

  // A last pass over root and trunk with the limbs in place; the energy at level 0.
  std::int64_t refine_root_trunk(Pose* pose, std::span<const double> range) {
    std::vector<double> steps;
    for (int p = 0; p < 6; ++p) steps.push_back(0.25 * range[p]);
    const std::array<int, 6> root{0, 1, 2, 3, 4, 5};
    pattern(pose, root, steps, 0, 1);
    std::array<int, 9> trunk;
    steps.clear();
    for (int i = 0; i < 9; ++i) {
      trunk[i] = param::kLowerTrunk + i;
      steps.push_back(0.25 * range[trunk[i]]);
    }
    return pattern(pose, trunk, steps, 0, 1);
  }

  std::vector<double> ranges(double scale) const {
    std::vector<double> r(body::kNumPoseParams);
    for (int p = 0; p < body::kNumPoseParams; ++p) {
      double motion = 0;
      if (history.size() >= 2) motion = std::abs(history[1][p] - history[0][p]);
      r[p] = std::clamp(1.5 * motion * scale, min_step(p) * scale, max_step(p));
    }
    return r;
  }

  void set_shape_all(const body::Shape& shape) {
    forget_scores();
    for (Worker& w : workers) {
      w.model->set_shape(shape);
      for (auto& e : w.energy) e->invalidate();
    }
  }

  // `pose` (fitted with `ref`'s shape) re-expressed for `model`'s shape: the same joint angles
  // in every limb (a longer shank moves the ankle instead of bending the knee at a fixed tip),
  // the root raised or lowered so that the ankles keep their height above the floor.
  static Pose carry_pose(const BodyModel& ref, const BodyModel& model, const Pose& pose) {
    Pose out = pose;
    for (int limb = 0; limb < body::kNumLimbs; ++limb) {
      const int p0 = BodyModel::limb_param_offset(limb);
      body::LimbParams lp;
      lp.tip = Eigen::Vector3d(pose[p0], pose[p0 + 1], pose[p0 + 2]);
      lp.swivel = pose[p0 + 3];
      const body::LimbParams carried = model.limb_params(limb, ref.limb_angles(limb, lp));
      for (int k = 0; k < 3; ++k) out[p0 + k] = carried.tip[k];
      out[p0 + 3] = carried.swivel;
    }
    body::JointPositions a, b;
    ref.joint_positions(pose, &a);
    model.joint_positions(out, &b);
    const int la = body::joint::kLAnkle, ra = body::joint::kRAnkle;
    out[param::kRootTz] += 0.5 * ((a[la].z() - b[la].z()) + (a[ra].z() - b[ra].z()));
    return out;
  }

  // Pattern search over the shape multipliers, both threads evaluating their own candidate on
  // their own model copy; the pose is carried along (carry_pose) with every candidate.
  void fit_shape(Pose* pose, std::vector<double>* factors) {
    BodyModel ref = *workers[0].model;  // the accepted shape
    std::array<Pose, 2> carried;
    bool length = false;
    auto eval_shapes = [&](const std::array<std::vector<double>, 2>& f) {
      std::array<std::int64_t, 2> e{};
      auto one = [&](int w, int k) {
        workers[w].model->set_shape(make_shape(f[k]));
        for (auto& energy : workers[w].energy) energy->invalidate();
        carried[k] = carry_pose(ref, *workers[w].model, *pose);
        if (length) {
          // A length moves everything above or below it: let the root follow before judging.
          static constexpr std::array<int, 6> kRoot{0, 1, 2, 3, 4, 5};
          pattern(&carried[k], kRoot, {0.02, 0.02, 0.02, 0.03, 0.03, 0.05}, 1, 1, 4, w);
        }
        e[k] = workers[w].energy[0]->evaluate(carried[k]);
      };
      evaluations += 2;
      if (workers.size() == 1) {
        one(0, 0);
        one(0, 1);
      } else {
        runner->run([&] { one(0, 0); }, [&] { one(1, 1); });
      }
      return e;
    };
    set_shape_all(make_shape(*factors));
    std::int64_t best = workers[0].energy[0]->evaluate(*pose);
    auto try_pair = [&](std::size_t i, double a, double b) {
      std::array<std::vector<double>, 2> c{*factors, *factors};
      length = shape_params()[i].kind == 0;
      c[0][i] = std::clamp(a, 0.6, 1.6);
      c[1][i] = std::clamp(b, 0.6, 1.6);
      const auto e = eval_shapes(c);
      const int k = e[1] < e[0] ? 1 : 0;
      if (e[k] >= best) return false;
      best = e[k];
      *factors = c[k];
      *pose = carried[k];
      ref.set_shape(make_shape(*factors));
      return true;
    };
    double step = 0.08;
    for (int halving = 0; halving < 3; ++halving, step *= 0.5) {
      for (int sweep = 0; sweep < 6; ++sweep) {
        bool improved = false;
        for (std::size_t i = 0; i < factors->size(); ++i) {
          const double f = (*factors)[i];
          if (try_pair(i, f + step, f - step)) improved = true;
        }
        if (!improved) break;
      }
    }
    set_shape_all(make_shape(*factors));
  }

  // Segment lengths (and the widths that carry joints) by a scan in which every candidate gets
  // the whole pose hierarchy re-fitted: a wrong length is a narrow valley (the pose compensates
  // for it, so that changing one length at the fitted pose only climbs), which only a joint move
  // of shape and pose gets out of.
  void scan_shape(Pose* pose, std::vector<double>* factors) {
    std::vector<double> small(body::kNumPoseParams);
    for (int p = 0; p < body::kNumPoseParams; ++p) small[p] = min_step(p);
    std::int64_t best = evaluate(*pose, 0);
    for (std::size_t i = 0; i < factors->size(); ++i) {
      const ShapeParam& sp = shape_params()[i];
      if (sp.kind != 0 && !(sp.joints && scan_pelvis_width)) continue;
      for (double d : {0.06, -0.06, 0.12, -0.12, 0.2, -0.2}) {
        std::vector<double> candidate = *factors;
        candidate[i] = std::clamp(candidate[i] * (1 + d), 0.6, 1.6);
        const BodyModel ref = *workers[0].model;
        set_shape_all(make_shape(candidate));
        Pose p = carry_pose(ref, *workers[0].model, *pose);
        const std::int64_t e = fit(&p, small);
        if (e < best) {
          best = e;
          *factors = candidate;
          *pose = p;
          break;  // the next length from here
        }
        set_shape_all(make_shape(*factors));
      }
    }
    set_shape_all(make_shape(*factors));
  }

  // The arms' reach search of a fitted frame (Tracker::track), then root and trunk around them.
  void search_arms(FrameFit* fit) {
    bool moved = false;
    for (int limb : {body::limb::kLArm, body::limb::kRArm}) {
      if (options.arm_search || !valid_limb(fit->pose, limb)) {
        moved = reach_search(&fit->pose, limb) || moved;
      }
    }
    if (moved) fit->energy = refine_root_trunk(&fit->pose, ranges(1.0));
  }

  void push_history(const Pose& p) {
    history.push_back(p);
    if (history.size() > 2) history.erase(history.begin());
  }
};

Tracker::Tracker() : impl_(std::make_unique<Impl>()) {}
Tracker::~Tracker() = default;

Result<std::unique_ptr<Tracker>> Tracker::create(std::vector<Camera> cameras,
                                                 const TrackOptions& options) {
  FVV_TRY(options.check());
  if (cameras.empty()) return make_error(ErrorCode::kInvalidArgument, "track: no cameras");
  std::unique_ptr<Tracker> t(new Tracker());
  Impl& m = *t->impl_;
  m.options = options;
  m.cameras = std::move(cameras);
  m.workers.resize(static_cast<std::size_t>(options.threads));
  for (Impl::Worker& w : m.workers) {
    w.model = std::make_unique<BodyModel>(BodyModel::generic({options.lod}));
    for (int level = 0; level < 3; ++level) {
      w.energy[level] = std::make_unique<CpuEnergy>(w.model.get(), m.cameras, level);
    }
  }
  if (options.threads == 2) m.runner = std::make_unique<PairRunner>();
  return t;
}

const BodyModel& Tracker::model() const { return *impl_->workers[0].model; }

void Tracker::reset_history(const Pose& pose) {
  impl_->history = {pose};
}

void Tracker::reset_history(const FrameFit& fit) {
  impl_->history = {fit.pose};
  impl_->recent = {fit.energy};
}

void Tracker::replace_last(const FrameFit& fit) {
  Impl& m = *impl_;
  if (m.history.empty()) {
    m.history = {fit.pose};
  } else {
    m.history.back() = fit.pose;
  }
  if (m.recent.empty()) {
    m.recent = {fit.energy};
  } else {
    m.recent.back() = fit.energy;
  }
}

Result<FrameFit> Tracker::initialize(std::span<const BitMask> masks, const Pose& guess) {
  Impl& m = *impl_;
  const std::int64_t evals_before = m.evaluations;
  FVV_TRY(m.set_masks(masks));
  // With a given shape the search below starts from the generic one, as on a fresh tracker
  // (a second initialize() would otherwise begin with the given shape already set).
  if (m.options.shape) m.set_shape_all(body::Shape{});
  // Global position and heading: a grid over the floor at the coarsest level.
  std::vector<Pose> grid;
  for (int ix = -10; ix <= 10; ++ix) {
    for (int iy = -10; iy <= 10; ++iy) {
      for (int ir = 0; ir < 12; ++ir) {
        Pose p = guess;
        p[param::kRootTx] = 0.2 * ix;
        p[param::kRootTy] = 0.2 * iy;
        p[param::kRootRz] = guess[param::kRootRz] + ir * M_PI / 6;
        grid.push_back(p);
      }
    }
  }
  const auto e = m.evaluate(grid, 2);
  Pose pose = grid[static_cast<std::size_t>(std::min_element(e.begin(), e.end()) - e.begin())];
  const std::array<int, 6> root{0, 1, 2, 3, 4, 5};
  m.pattern(&pose, root, {0.1, 0.1, 0.05, 0.1, 0.1, 0.25}, 1, 3);
  // Shape and pose, alternating; then the shape stays.
  std::vector<double> factors(shape_params().size(), 1.0);
  std::vector<double> wide(body::kNumPoseParams);
  for (int p = 0; p < body::kNumPoseParams; ++p) wide[p] = 2 * min_step(p);
  // The initialization pose seen from behind has nearly the same silhouettes: fit both headings
  // and keep the better.
  Pose turned = pose;
  turned[param::kRootRz] += M_PI;
  m.pattern(&turned, root, {0.05, 0.05, 0.03, 0.05, 0.05, 0.1}, 1, 2);
  const std::int64_t e_pose = m.fit(&pose, wide), e_turned = m.fit(&turned, wide);
  if (e_turned < e_pose) pose = turned;
  if (m.options.shape) {
    // The pose found with the generic shape carried over to the given one (the same joint
    // angles: the generic initialization pose's tips would bend a longer limb), then fitted
    // as often as the shape search alternates. (The given shape set from the start, fitted
    // once: the walk of tests/track_test.py lost its arms, 7,430 XOR pixels a frame and
    // 97.6 mm mean joint error in one pass, against 1,577 and 30.0 with the shape fitted.)
    const BodyModel generic = *m.workers[0].model;
    m.set_shape_all(*m.options.shape);
    pose = Impl::carry_pose(generic, *m.workers[0].model, pose);
    for (int round = 0; round < std::max(1, m.options.shape_rounds); ++round) m.fit(&pose, wide);
  } else if (m.options.fit_shape) {
    auto search = [&](Pose* p, std::vector<double>* f, bool pelvis_width) {
      m.scan_pelvis_width = pelvis_width;
      m.set_shape_all(make_shape(*f));
      for (int round = 0; round < m.options.shape_rounds; ++round) {
        m.scan_shape(p, f);
        m.fit_shape(p, f);
        m.fit(p, wide);
      }
      return m.evaluate(*p, 0);
    };
    Pose with_width = pose;
    std::vector<double> width_factors = factors;
    const std::int64_t e_lengths = search(&pose, &factors, false);
    // The scan is greedy: with the pelvis width in it, it ends lower on some actors and in a
    // worse valley on others (131_03: 1,004 XOR pixels against 733), so both run. The width's
    // fit is kept only for a clear win: where it helped it was 13-25 % lower; on the silhouette
    // stage's masks of the 131 clips it was 1.2-1.3 % lower and the take lost a leg (131_01:
    // 35.9 -> 88.1 mm).
    constexpr double kClearWin = 0.95;
    if (m.options.fit_pelvis_width &&
        static_cast<double>(search(&with_width, &width_factors, true)) <
            kClearWin * static_cast<double>(e_lengths)) {
      pose = with_width;
      factors = width_factors;
    }
    m.set_shape_all(make_shape(factors));
  }
  FrameFit fit;
  fit.pose = pose;
  fit.energy = m.evaluate(pose, 0);
  fit.evaluations = m.evaluations - evals_before;
  m.history = {pose};
  m.recent = {fit.energy};
  return fit;
}

Result<FrameFit> Tracker::track(std::span<const BitMask> masks) {
  Impl& m = *impl_;
  if (m.history.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "track: initialize() first");
  }
  const std::int64_t evals_before = m.evaluations;
  FVV_TRY(m.set_masks(masks));
  const Pose& last = m.history.back();
  Pose predicted = last;
  if (m.history.size() == 2) {
    // Half the last motion, damped against noise; the heading with all of it (a pirouette
    // turns at a steady rate, 20 degrees a frame at 15 fps).
    for (int p = 0; p < body::kNumPoseParams; ++p) {
      const double gain = p == param::kRootRz ? 1.0 : 0.5;
      predicted[p] += gain * (last[p] - m.history[0][p]);
    }
  }
  m.clamp_reach(&predicted);
  FrameFit fit;
  fit.pose = predicted;
  std::vector<double> r = m.ranges(1.0);
  fit.energy = m.fit(&fit.pose, r);
  std::vector<std::int64_t> sorted = m.recent;
  std::sort(sorted.begin(), sorted.end());
  const double median = static_cast<double>(sorted[sorted.size() / 2]);
  if (static_cast<double>(fit.energy) > m.options.lost_factor * median) {
    // Lost: from the last pose (not the prediction), wider ranges, twice through.
    fit.lost = true;
    Pose retry = last;
    std::vector<double> wide = m.ranges(3.0);
    m.fit(&retry, wide);
    const std::int64_t e_retry = m.fit(&retry, m.ranges(1.0));
    if (e_retry < fit.energy) {
      fit.pose = retry;
      fit.energy = e_retry;
    }
  }
  // A limb whose middle joint or tip lies outside a silhouette is lost: no valid step leads out
  // of there, so search its whole reach, then let root and trunk settle around it. With
  // TrackOptions::arm_search every frame's arms get that search: a forearm folded in front of
  // the trunk sits in a valley the local search does not leave (131_03's wrists, 120-150 mm off
  // with the elbow in place and the swivel 80 degrees off, at a higher energy than the truth's
  // valley; docs/tracking.md).
  // Arms only: a leg outside a silhouette is mostly the silhouette stage's doing (feet and
  // shadows are where its masks fail), and a leg re-initialized there folds up into the thigh's
  // silhouette and never unfolds; a frozen leg comes back when the foot reappears.
  m.search_arms(&fit);
  fit.evaluations = m.evaluations - evals_before;
  m.push_history(fit.pose);
  m.recent.push_back(fit.energy);
  if (m.recent.size() > 9) m.recent.erase(m.recent.begin());
  return fit;
}

Result<FrameFit> Tracker::fit_from(std::span<const BitMask> masks, const Pose& start,
                                   const Pose& before) {
  Impl& m = *impl_;
  const std::int64_t evals_before = m.evaluations;
  FVV_TRY(m.set_masks(masks));
  const std::vector<Pose> history = m.history;
  m.history = {before, start};  // the search ranges from the motion between them
  FrameFit fit;
  fit.pose = start;
  m.clamp_reach(&fit.pose);
  fit.energy = m.fit(&fit.pose, m.ranges(1.0));
  m.search_arms(&fit);
  fit.evaluations = m.evaluations - evals_before;
  m.history = history;
  return fit;
}

}  // namespace fvv::track
