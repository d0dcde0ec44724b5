#include "processor/track/track_session.h"

#include <algorithm>
#include <chrono>
#include <fstream>
#include <map>
#include <set>

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/bvh.h"
#include "core/calibration_io.h"
#include "core/fv_package.h"
#include "core/log.h"
#include "core/poses_io.h"
#include "core/retarget.h"
#include "core/session.h"

namespace fvv::track {
namespace fs = std::filesystem;

Result<MaskSource> parse_mask_source(std::string_view name) {
  if (name == "auto") return MaskSource::kAuto;
  if (name == "silhouettes") return MaskSource::kSilhouettes;
  if (name == "truth") return MaskSource::kTruth;
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown silhouette source '{}': use auto, silhouettes or truth", name);
}

Result<SilhouetteSource> SilhouetteSource::open(const Session& session,
                                                const std::vector<Camera>& cameras,
                                                MaskSource source) {
  const auto path_of = [&](MaskSource kind, const Camera& c) {
    return kind == MaskSource::kSilhouettes
               ? session.log_folder(LogKind::kSilhouettes) / (c.id() + ".frames")
               : session.true_mask_path(c.id());
  };
  if (source == MaskSource::kAuto) {
    source = MaskSource::kSilhouettes;
    for (const Camera& c : cameras) {
      if (!fs::exists(path_of(MaskSource::kSilhouettes, c))) source = MaskSource::kTruth;
    }
  }
  SilhouetteSource s;
  s.folder_name_ = source == MaskSource::kSilhouettes ? "silhouettes" : "truth/masks";
  for (const Camera& c : cameras) {
    const fs::path path = path_of(source, c);
    if (!fs::exists(path)) {
      return make_error(ErrorCode::kNotFound,
                        "no silhouettes for camera {}: {} is missing (run `fvv silhouettes {}` "
                        "first)",
                        c.id(), path.string(), session.folder().string());
    }
    FVV_ASSIGN_OR_RETURN(auto log, FrameLogReader::open(path));
    if (log->header().format != FrameFormat::kMask1) {
      return make_error(ErrorCode::kCorrupt, "{}: expected a mask1 log for camera {}",
                        path.string(), c.id());
    }
    FVV_TRY(check_log_size(*log, c));
    s.logs_.push_back(std::move(log));
  }
  // The frames are the pulses every camera's log holds, in trigger order: a log that lacks a
  // record (a damaged take record the silhouette stage skipped, a cut log) must not shift the
  // others' masks against it, which reading by position did. Per camera: (trigger, record),
  // sorted, one record per trigger (the first).
  std::vector<std::vector<std::pair<std::uint64_t, std::size_t>>> by_trigger(s.logs_.size());
  for (std::size_t c = 0; c < s.logs_.size(); ++c) {
    const FrameLogReader& log = *s.logs_[c];
    auto& t = by_trigger[c];
    for (std::size_t f = 0; f < log.frame_count(); ++f) t.push_back({log.meta(f).trigger_index, f});
    std::sort(t.begin(), t.end());
    t.erase(std::unique(t.begin(), t.end(), [](const auto& a, const auto& b) { return a.first == b.first; }),
            t.end());
  }
  if (!by_trigger.empty()) {
    for (const auto& [trigger, row] : by_trigger[0]) {
      std::vector<std::size_t> rows = {row};
      for (std::size_t c = 1; c < by_trigger.size(); ++c) {
        auto it = std::lower_bound(by_trigger[c].begin(), by_trigger[c].end(),
                                   std::pair<std::uint64_t, std::size_t>{trigger, 0});
        if (it == by_trigger[c].end() || it->first != trigger) break;
        rows.push_back(it->second);
      }
      if (rows.size() != by_trigger.size()) continue;
      s.triggers_.push_back(trigger);
      s.rows_.push_back(std::move(rows));
    }
  }
  s.frames_ = s.triggers_.size();
  std::set<std::uint64_t> any;
  for (const auto& t : by_trigger) {
    for (const auto& e : t) any.insert(e.first);
  }
  if (s.frames_ < any.size()) {
    std::string lacking;
    for (std::size_t c = 0; c < by_trigger.size(); ++c) {
      if (by_trigger[c].size() < any.size()) {
        lacking += fmt::format("{}{} lacks {}", lacking.empty() ? "" : ", ", cameras[c].id(),
                               any.size() - by_trigger[c].size());
      }
    }
    spdlog::warn("{}: the cameras' logs hold different pulses ({}): the {} pulses every camera has "
                 "are tracked, of {}",
                 s.folder_name_, lacking, s.frames_, any.size());
  }
  return s;
}

Status SilhouetteSource::read(std::size_t i, std::vector<BitMask>* out) const {
  if (i >= frames_) {
    return make_error(ErrorCode::kOutOfRange, "silhouette frame {} of {}", i, frames_);
  }
  out->resize(logs_.size());
  for (std::size_t c = 0; c < logs_.size(); ++c) {
    FVV_ASSIGN_OR_RETURN((*out)[c], logs_[c]->read_mask(rows_[i][c]));
  }
  return {};
}

std::uint64_t SilhouetteSource::trigger(std::size_t i) const { return triggers_[i]; }

std::optional<std::size_t> SilhouetteSource::frame_of_trigger(std::uint64_t trigger) const {
  auto it = std::lower_bound(triggers_.begin(), triggers_.end(), trigger);
  if (it == triggers_.end() || *it != trigger) return std::nullopt;
  return static_cast<std::size_t>(it - triggers_.begin());
}

namespace {

// --init-frame, else SESSION/init.json (`fvv attach --init-frame`: a recorded take), else the
// simulator's truth/actor.json.
Result<int> init_frame_of(const fs::path& session, int requested) {
  if (requested >= 0) return requested;
  fs::path file = session / "init.json";
  if (!fs::exists(file)) file = session / "truth" / "actor.json";
  if (!fs::exists(file)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{}: no initialization frame known (no init.json, no truth/actor.json): pass "
                      "--init-frame N, or record it in the session with `fvv attach {} --init-frame "
                      "N` (for fvv process): a take frame where the actor holds the initialization "
                      "pose",
                      session.string(), session.string());
  }
  FVV_ASSIGN_OR_RETURN(std::string text, read_file(file));
  std::string problem;
  try {
    const int frame = nlohmann::json::parse(text).at("init_frame").get<int>();
    if (frame >= 0) return frame;
    problem = fmt::format("{} is negative", frame);
  } catch (const nlohmann::json::exception& e) {
    problem = e.what();
  }
  return make_error(ErrorCode::kParse, "{}: key 'init_frame' (a take frame number, >= 0): {}; write it again "
                    "with `fvv attach {} --init-frame N --force`",
                    file.string(), problem, session.string());
}

}  // namespace

Result<SessionTrackSummary> track_session(const fs::path& session,
                                          const SessionTrackOptions& options,
                                          const std::function<void(int, int, double)>& progress) {
  FVV_TRY(options.track.check());
  if (options.passes < 1 || options.passes > kMaxPasses) {
    return make_error(ErrorCode::kInvalidArgument, "track: passes {} outside 1..{}",
                      options.passes, kMaxPasses);
  }
  if (options.bridge < 0 || options.bridge > kMaxBridge) {
    return make_error(ErrorCode::kInvalidArgument, "track: bridge {} outside 0..{}",
                      options.bridge, kMaxBridge);
  }
  FVV_ASSIGN_OR_RETURN(Session s, Session::open(session));
  // The outputs go into the session folder: found unwritable (read-only, full) before minutes of
  // tracking, not after.
  {
    const fs::path probe = session / ".fvv-track-probe";
    if (auto st = write_file_atomically(probe, "fvv track\n", false); !st.ok()) {
      return st.error().with_context(
          fmt::format("{}: the tracker cannot write its outputs (poses.jsonl, motion.bvh, shape.json) there",
                      session.string()));
    }
    std::error_code ec;
    fs::remove(probe, ec);
  }
  FVV_ASSIGN_OR_RETURN(CameraRig rig, read_calibration(s.calibration_json_path()));
  FVV_ASSIGN_OR_RETURN(SilhouetteSource source, SilhouetteSource::open(s, rig.cameras,
                                                                       options.masks));
  FVV_ASSIGN_OR_RETURN(const int take_init, init_frame_of(session, options.init_frame));
  const int total = static_cast<int>(source.frame_count());
  // The initialization frame is a take frame number (the first camera's take log's, as `fvv
  // export` numbers it); the tracked frames are the pulses every camera has, so it is found by
  // its trigger.
  int init = take_init;
  // Take frame number of each trigger (poses.jsonl's "frame", as the truth and `fvv export`
  // number the take).
  std::map<std::uint64_t, int> take_frame_of;
  if (!rig.cameras.empty()) {
    auto take = s.open_log(rig.cameras.front().id(), LogKind::kTake, {.verify_payloads = false});
    if (take.ok()) {
      for (std::size_t f = 0; f < (*take)->frame_count(); ++f) {
        take_frame_of.emplace((*take)->meta(f).trigger_index, static_cast<int>((*take)->info(f).frame_number));
      }
    }
    const auto init_row = take.ok() && take_init >= 0
                              ? (*take)->find_by_frame_number(static_cast<std::uint64_t>(take_init))
                              : std::nullopt;
    if (take.ok() && !init_row) {  // not a row number either: the take is numbered by this log
      return make_error(ErrorCode::kInvalidArgument,
                        "initialization frame {} is not in camera '{}''s take log (its frames 0..{}): pass "
                        "--init-frame with a frame of the take",
                        take_init, rig.cameras.front().id(),
                        (*take)->frame_count() == 0 ? 0 : (*take)->frame_count() - 1);
    }
    if (init_row) {
      const std::uint64_t trigger = (*take)->meta(*init_row).trigger_index;
      const auto f = source.frame_of_trigger(trigger);
      if (!f) {
        return make_error(ErrorCode::kInvalidArgument,
                          "initialization frame {} (trigger {}) is not in every camera's {}: pass "
                          "--init-frame with a frame every camera recorded",
                          take_init, trigger, source.folder_name());
      }
      init = static_cast<int>(*f);
    }
  }
  if (init < 0 || init >= total) {
    return make_error(ErrorCode::kInvalidArgument,
                      "initialization frame {} is not among the {} frames every camera's {} holds "
                      "(a camera's log ends early or lacks it: `fvv inspect` shows which): pass "
                      "--init-frame with a frame every camera recorded",
                      take_init, total, source.folder_name());
  }
  const int last = options.max_frames > 0 ? std::min(total - 1, init + options.max_frames) : total - 1;
  double fps = 15;
  if (!s.info().cameras.empty()) fps = s.info().cameras[0].fps;

  FVV_ASSIGN_OR_RETURN(auto tracker, Tracker::create(rig.cameras, options.track));
  SessionTrackSummary summary;
  summary.init_frame = init;
  summary.masks = source.folder_name();
  std::vector<FrameFit> fits(static_cast<std::size_t>(last + 1));
  std::vector<BitMask> masks;
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  FVV_TRY(source.read(static_cast<std::size_t>(init), &masks));
  const body::BodyModel generic = body::BodyModel::generic({options.track.lod});
  FVV_ASSIGN_OR_RETURN(fits[static_cast<std::size_t>(init)],
                       tracker->initialize(masks, generic.initialization_pose()));
  const auto t1 = Clock::now();
  summary.init_seconds = std::chrono::duration<double>(t1 - t0).count();
  const int frames = last + 1;
  int done = 1;
  int total_steps = frames;  // progress: every pass's frames
  for (int pass = 1; pass < options.passes && last > init + 1; ++pass) {
    total_steps += pass % 2 == 1 ? last - init - 1 : last - init;
  }
  if (options.bridge > 0 && last >= 2) {
    total_steps += last - 1 - (init >= 1 && init < last ? 1 : 0);  // the bridge's frames
  }
  auto report = [&](int steps_done) {
    if (!progress) return;
    const double dt = std::chrono::duration<double>(Clock::now() - t1).count();
    progress(steps_done, total_steps, dt > 0 ? (done - 1) / dt : 0.0);
  };
  // Frame f fitted from the tracker's history (the frames it fitted last).
  auto fit_next = [&](int f) -> Result<FrameFit> {
    FVV_TRY(source.read(static_cast<std::size_t>(f), &masks));
    FVV_ASSIGN_OR_RETURN(FrameFit fit, tracker->track(masks));
    report(++done);
    return fit;
  };
  for (int f = init + 1; f <= last; ++f) {
    FVV_ASSIGN_OR_RETURN(fits[static_cast<std::size_t>(f)], fit_next(f));
  }
  tracker->reset_history(fits[static_cast<std::size_t>(init)].pose);
  for (int f = init - 1; f >= 0; --f) {
    FVV_ASSIGN_OR_RETURN(fits[static_cast<std::size_t>(f)], fit_next(f));
  }
  summary.first_pass_seconds = std::chrono::duration<double>(Clock::now() - t1).count();
  summary.passes = 1;
  // Further passes over the frames after the initialization, alternately backward from the last
  // frame and forward from the initialization frame: each frame keeps the lower-energy fit, and
  // the pass goes on from the one kept, so a stretch the last pass lost (an arm, a leg) is
  // tracked again from the other side, where it was right.
  for (int pass = 1; pass < options.passes && last > init + 1; ++pass) {
    const bool backward = pass % 2 == 1;
    const int from = backward ? last : init, end = backward ? init : last + 1;
    const int dir = backward ? -1 : 1;
    // The lost-frame test's reference restarts from the start frame's energy alone, as after the
    // initialization (not the last pass's final frames, which lie at the other end of the take).
    tracker->reset_history(fits[static_cast<std::size_t>(from)]);
    int improved = 0;
    for (int f = from + dir; f != end; f += dir) {
      FVV_ASSIGN_OR_RETURN(FrameFit b, fit_next(f));
      FrameFit& kept = fits[static_cast<std::size_t>(f)];
      if (b.energy < kept.energy) {
        b.evaluations += kept.evaluations;
        kept = b;
        ++improved;
      } else {
        kept.evaluations += b.evaluations;
        tracker->replace_last(kept);
      }
    }
    summary.passes = pass + 1;
    summary.improved_per_pass.push_back(improved);
    if (improved == 0) break;  // the next pass would start from the same fits
  }
  // The bridge: every frame fitted again from between its neighbours' kept fits, keeping the
  // lower energy. A frame the passes got wrong from both sides — reached from a wrong neighbour
  // in either time direction — starts there from the poses around it instead. With bridge N,
  // frame f starts from each place it can take in a stretch of n = 1..N frames between two kept
  // fits (n = 1: halfway between f - 1 and f + 1).
  const auto bridge_start = Clock::now();
  const auto fit_of = [&](int i) -> FrameFit& { return fits[static_cast<std::size_t>(i)]; };
  for (int f = 1; f < last && options.bridge > 0; ++f) {
    if (f == init) continue;
    FVV_TRY(source.read(static_cast<std::size_t>(f), &masks));
    FrameFit& kept = fit_of(f);
    bool better = false;
    for (int n = 1; n <= options.bridge; ++n) {
      for (int k = 1; k <= n; ++k) {  // f is the k-th of the n frames between a and b
        const int a = f - k, b = f - k + n + 1;
        if (a < 0 || b > last) continue;
        const body::Pose start =
            body::blend_poses(fit_of(a).pose, fit_of(b).pose, static_cast<double>(k) / (n + 1));
        FVV_ASSIGN_OR_RETURN(FrameFit c, tracker->fit_from(masks, start, fit_of(f - 1).pose));
        if (c.energy < kept.energy) {
          c.evaluations += kept.evaluations;
          c.lost = kept.lost;
          kept = c;
          better = true;
        } else {
          kept.evaluations += c.evaluations;
        }
      }
    }
    summary.bridged += better ? 1 : 0;
    report(++done);
  }
  summary.bridge_seconds = std::chrono::duration<double>(Clock::now() - bridge_start).count();
  if (done < total_steps) report(total_steps);  // stopped early: the bar ends full
  summary.track_seconds = std::chrono::duration<double>(Clock::now() - t1).count();

  std::vector<PoseRecord> records;
  std::vector<body::Pose> poses;
  double energy_sum = 0;
  int left_out = 0;
  for (int f = 0; f < frames; ++f) {
    const FrameFit& fit = fits[static_cast<std::size_t>(f)];
    PoseRecord r;
    r.trigger = source.trigger(static_cast<std::size_t>(f));
    const auto take_frame = take_frame_of.find(r.trigger);
    if (take_frame != take_frame_of.end()) {
      r.frame = take_frame->second;
    } else {
      // A pulse the first camera's take log lacks (the masks have it: the simulator's true
      // ones): the frame after the last one written, when that number is still free; else it
      // has no take frame number to carry, and is left out (frames must increase, each once).
      const int next = records.empty() ? 0 : records.back().frame + 1;
      const auto later = take_frame_of.upper_bound(r.trigger);
      if (later != take_frame_of.end() && later->second <= next) {
        ++left_out;
        summary.evaluations += fit.evaluations;
        continue;
      }
      r.frame = next;
    }
    r.time_s = r.frame / fps;
    r.params = fit.pose;
    r.compute_joints(tracker->model());
    r.energy = static_cast<double>(fit.energy);
    records.push_back(r);
    poses.push_back(fit.pose);
    summary.evaluations += fit.evaluations;
    summary.lost_frames += fit.lost ? 1 : 0;
    energy_sum += static_cast<double>(fit.energy);
  }
  if (left_out > 0) {
    spdlog::warn("{} tracked pulses are not in {}'s take log and have no frame number of it: left "
                 "out of poses.jsonl",
                 left_out, rig.cameras.front().id());
  }
  summary.frames = frames;
  summary.mean_energy = energy_sum / frames;
  const double all_s = summary.init_seconds + summary.track_seconds;
  summary.seconds_per_frame = frames > 1 ? summary.track_seconds / (frames - 1) : 0.0;
  summary.first_pass_seconds_per_frame =
      frames > 1 ? summary.first_pass_seconds / (frames - 1) : 0.0;
  summary.frames_per_second = summary.seconds_per_frame > 0 ? 1.0 / summary.seconds_per_frame : 0;
  summary.evaluations_per_second = all_s > 0 ? summary.evaluations / all_s : 0;
  summary.poses = session / "poses.jsonl";
  summary.bvh = session / "motion.bvh";
  FVV_TRY(write_poses_jsonl(records, summary.poses));
  FVV_ASSIGN_OR_RETURN(motion::BvhMotion bvh,
                       body::model_motion_to_bvh(tracker->model(), poses, fps));
  FVV_TRY(motion::write_bvh(bvh, summary.bvh));
  // The fitted shape, fixed for the take: what `fvv texture` and the viewer build the model from.
  FVV_TRY(write_shape_json(tracker->model().shape(), session / "shape.json"));
  return summary;
}

}  // namespace fvv::track
