#include "sim/session_writer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <random>
#include <thread>

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/identifier.h"
#include "core/poses_io.h"
#include "core/session.h"
#include "sim/renderer.h"
#include "sim/textures.h"

namespace fvv::sim {
namespace {

namespace fs = std::filesystem;

nlohmann::json mat_json(const Eigen::Matrix3d& R) {
  return {{R(0, 0), R(0, 1), R(0, 2)}, {R(1, 0), R(1, 1), R(1, 2)}, {R(2, 0), R(2, 1), R(2, 2)}};
}

// The second stage of the pipeline: exposes rendered images (sensor model) and appends them and
// the true silhouettes to their frame logs on a worker thread, while the GL thread renders the
// next camera. Bounded: push() waits while `capacity` jobs are queued. The first error stops
// the worker; push() and finish() return it.
class ExposeAndWrite {
 public:
  struct Job {
    cv::Mat linear;  // shared with the background cache: read only
    SensorResponse response;
    uint64_t noise_seed = 0;
    FrameRecordMeta meta;
    FrameLogWriter* log = nullptr;
    FrameLogWriter* mask_log = nullptr;  // with `mask`, or null
    BitMask mask;
  };

  ExposeAndWrite(const SensorOptions& sensor, size_t capacity)
      : sensor_(sensor), capacity_(capacity), thread_([this] { run(); }) {}
  ~ExposeAndWrite() { (void)finish(); }

  Status push(Job job) {
    std::unique_lock lock(mutex_);
    space_.wait(lock, [&] { return jobs_.size() < capacity_ || !status_.ok(); });
    if (!status_.ok()) return status_;
    jobs_.push_back(std::move(job));
    ready_.notify_one();
    return {};
  }
  // Waits for every queued job, stops the worker, returns the first error.
  Status finish() {
    {
      std::lock_guard lock(mutex_);
      done_ = true;
      ready_.notify_one();
    }
    if (thread_.joinable()) thread_.join();
    return status_;
  }
  double expose_seconds() const { return expose_s_; }

 private:
  void run() {
    for (;;) {
      Job job;
      {
        std::unique_lock lock(mutex_);
        ready_.wait(lock, [&] { return !jobs_.empty() || done_; });
        if (jobs_.empty()) return;
        job = std::move(jobs_.front());
        jobs_.pop_front();
        space_.notify_one();
      }
      const auto t0 = std::chrono::steady_clock::now();
      const Image img = expose(job.linear, job.response, sensor_, job.noise_seed);
      expose_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      Status s = job.log->append(job.meta, img);
      if (s.ok() && job.mask_log) s = job.mask_log->append(job.meta, job.mask);
      if (!s.ok()) {
        std::lock_guard lock(mutex_);
        status_ = std::move(s);
        jobs_.clear();
        space_.notify_all();
        return;
      }
    }
  }

  const SensorOptions sensor_;
  const size_t capacity_;
  std::mutex mutex_;
  std::condition_variable ready_, space_;
  std::deque<Job> jobs_;
  bool done_ = false;
  Status status_;
  double expose_s_ = 0;  // worker thread only; read after finish()
  std::thread thread_;   // last: starts after everything above exists
};

}  // namespace

Result<SessionWriteSummary> write_session(const TakePlan& plan, const fs::path& out_arg,
                                          const SessionWriteOptions& o) {
  // "DIR/" (as tab completion writes it) names DIR.
  const fs::path out = out_arg.has_filename() ? out_arg : out_arg.parent_path();
  const auto start = std::chrono::steady_clock::now();
  const TakeOptions& to = plan.options;
  const std::string id = out.filename().string();
  FVV_TRY(check_identifier("session id (the --out folder's name)", id));
  const int n_cam = static_cast<int>(plan.rig.cameras.size());

  SessionInfo info;
  info.id = id;
  info.rig = "sim-studio";
  for (int h = 0; h < (n_cam + 1) / 2; ++h) {
    SessionHost host;
    host.name = fmt::format("host{}", h);
    for (int c = 2 * h; c < std::min(n_cam, 2 * h + 2); ++c) host.cameras.push_back(plan.rig.cameras[c].id());
    info.hosts.push_back(host);
  }
  for (int c = 0; c < n_cam; ++c) {
    const Camera& cam = plan.rig.cameras[c];
    SessionCamera sc;
    sc.id = cam.id();
    sc.serial = fmt::format("SIM-{}-{}", to.seed, c);
    sc.backend = "sim";
    sc.width = cam.width();
    sc.height = cam.height();
    sc.pixel_format = o.sensor.bayer ? PixelFormat::kBayerRggb8 : PixelFormat::kRgb8;
    sc.fps = to.fps;
    info.cameras.push_back(sc);
  }
  info.trigger = {"sim", "", to.fps};
  info.state = SessionState::kRecording;
  for (const auto& cam : plan.rig.cameras) info.counts.cameras[cam.id()] = {0, 0};
  FVV_ASSIGN_OR_RETURN(Session session, Session::create(out, info));
  FVV_TRY(write_calibration(plan.rig, session.calibration_json_path()));
  std::error_code ec;
  fs::create_directories(session.truth_folder(), ec);  // its masks/: Session::create_log
  if (ec) {
    return make_error(ErrorCode::kIo, "{}: cannot create: {}", session.truth_folder().string(),
                      ec.message());
  }
  // The same truth under truth/, so that `fvv calibrate rig` can replace calibration.json with
  // its estimate and still be compared with the truth.
  FVV_TRY(write_calibration(plan.rig, session.truth_folder() / "calibration.json"));

  // The actor's model (shape) and mesh.
  int max_height = 0;
  for (const Camera& cam : plan.rig.cameras) max_height = std::max(max_height, cam.height());
  const double resolution =
      o.actor_resolution > 0 ? o.actor_resolution : std::clamp(max_height / 400.0, 0.6, 1.0);
  body::BodyModel model = body::BodyModel::generic({resolution});
  if (o.makehuman) model = o.makehuman->model();
  model.set_shape(plan.actor_shape);
  FVV_ASSIGN_OR_RETURN(std::unique_ptr<StudioRenderer> renderer,
                       StudioRenderer::create(plan.rig, to.board_cols, to.board_rows,
                                              {o.msaa, o.supersample, to.seed}));
  std::vector<uint8_t> seg;
  std::vector<Eigen::Vector3f> local;
  std::vector<std::array<uint32_t, 3>> tris;
  if (o.makehuman) {
    seg = o.makehuman->dominant_segment();
    local = o.makehuman->segment_local_rest();
    tris = o.makehuman->triangles();
  } else {
    // Texture coordinates come from the generic (unshaped) segment meshes, so the clothes keep
    // their proportions on any shape; the vertex order is the same.
    ActorMesh mesh = body_model_actor_mesh(body::BodyModel::generic({resolution}));
    seg = std::move(mesh.segment);
    local = std::move(mesh.local);
    tris = std::move(mesh.triangles);
  }
  FVV_TRY(renderer->set_actor(seg, local, tris, /*closed=*/o.makehuman == nullptr));
  auto pose_actor = [&](const body::Pose& pose) -> Status {
    std::vector<Eigen::Vector3f> world;
    if (o.makehuman) {
      o.makehuman->posed_vertices(pose, &world);
    } else {
      body::SegmentTransforms T;
      model.segment_transforms(pose, &T);
      model.posed_vertices(T, &world);
    }
    return renderer->update_actor(world);
  };

  // Frame logs.
  struct CamLogs {
    std::unique_ptr<FrameLogWriter> take, background, calibration, mask;
  };
  std::vector<CamLogs> logs(n_cam);
  for (int c = 0; c < n_cam; ++c) {
    const std::string& cid = plan.rig.cameras[c].id();
    FVV_ASSIGN_OR_RETURN(logs[c].take, session.create_log(cid, LogKind::kTake));
    FVV_ASSIGN_OR_RETURN(logs[c].background, session.create_log(cid, LogKind::kBackground));
    FVV_ASSIGN_OR_RETURN(logs[c].calibration, session.create_log(cid, LogKind::kCalibration));
    FVV_ASSIGN_OR_RETURN(logs[c].mask, session.create_log(cid, LogKind::kTrueMasks));
  }

  // Timing: one trigger sequence through the whole take; per-camera clock offsets and latency.
  std::mt19937_64 rng(to.seed * 13 + 1);
  std::normal_distribution<double> jitter(0.0, 1.0);
  std::vector<int64_t> device_offset(n_cam);
  for (auto& d : device_offset) d = static_cast<int64_t>(1e9 * (100 + 50 * (jitter(rng) + 2)));
  const int64_t mono0 = 5'000'000'000'000LL;
  const int64_t real0 = 1'796'000'000'000'000'000LL;  // 2026-12
  uint64_t trigger = 0;
  std::vector<SensorResponse> response(n_cam);
  for (int c = 0; c < n_cam; ++c) response[c] = SensorResponse::from_seed(to.seed, c);

  const int total = to.background_frames + static_cast<int>(plan.boards.size()) + 1 +
                    static_cast<int>(plan.poses.size());
  int done = 0;
  long images = 0;
  double prof[2] = {0, 0};  // render, silhouettes (the GL thread)
  ExposeAndWrite sink(o.sensor, /*capacity=*/2 * static_cast<size_t>(n_cam));
  std::vector<BitMask> masks;
  std::vector<cv::Mat> rendered;
  // `cache`: when not null, the rendered images of an unchanging scene, filled on first use.
  auto instant = [&](std::unique_ptr<FrameLogWriter> CamLogs::*which, bool with_mask,
                     std::vector<cv::Mat>* cache = nullptr) -> Status {
    const double t = trigger / to.fps;
    std::vector<ExposeAndWrite::Job> jobs(n_cam);
    auto t0 = std::chrono::steady_clock::now();
    if (!cache || cache->empty()) {
      FVV_TRY(renderer->render_all(&rendered));
      if (cache) *cache = rendered;
    }
    prof[0] += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    for (int c = 0; c < n_cam; ++c) {
      ExposeAndWrite::Job& job = jobs[c];
      job.linear = cache ? (*cache)[c] : rendered[c];
      job.response = response[c];
      job.noise_seed = to.seed * 1'000'003ULL + trigger * 131ULL + static_cast<uint64_t>(c);
      FrameRecordMeta& meta = job.meta;
      meta.trigger_index = trigger;
      meta.device_timestamp_ns = static_cast<uint64_t>(device_offset[c] + static_cast<int64_t>(t * 1e9));
      const int64_t latency = static_cast<int64_t>(2e6 + 0.3e6 * std::abs(jitter(rng)));
      meta.host_monotonic_ns = mono0 + static_cast<int64_t>(t * 1e9) + latency;
      meta.host_realtime_ns = real0 + static_cast<int64_t>(t * 1e9) + latency;
      meta.exposure_us = 8000.0 * response[c].exposure;
      meta.gain_db = 0;
      job.log = (logs[c].*which).get();
      // Handed over at once: the sensor model runs while the next instant renders.
      if (!with_mask) FVV_TRY(sink.push(std::move(job)));
    }
    if (with_mask) {
      auto t3 = std::chrono::steady_clock::now();
      FVV_TRY(renderer->render_actor_silhouettes(&masks));
      prof[1] += std::chrono::duration<double>(std::chrono::steady_clock::now() - t3).count();
      for (int c = 0; c < n_cam; ++c) {
        jobs[c].mask = std::move(masks[c]);
        jobs[c].mask_log = logs[c].mask.get();
        FVV_TRY(sink.push(std::move(jobs[c])));
      }
    }
    images += n_cam;
    ++trigger;
    if (o.progress) o.progress(++done, total);
    return {};
  };
  // The empty studio: nothing moves, so each camera renders once and only the noise differs.
  renderer->show_actor(false);
  std::vector<cv::Mat> background_cache;
  for (int k = 0; k < to.background_frames; ++k) {
    FVV_TRY(instant(&CamLogs::background, false, &background_cache));
  }
  // Calibration targets.
  nlohmann::ordered_json targets;
  targets["board"] = {{"cols", to.board_cols - 1}, {"rows", to.board_rows - 1},
                      {"squares", {to.board_cols, to.board_rows}},
                      {"corner_convention",
                       "inner corner (i, j) at board (i * square_m, j * square_m, 0), i < cols, "
                       "j < rows; world = R * board + t"}};
  targets["frames"] = nlohmann::ordered_json::array();
  const uint64_t calib_first_trigger = trigger;
  for (size_t b = 0; b < plan.boards.size(); ++b) {
    renderer->show_board(plan.boards[b]);
    targets["frames"].push_back({{"frame", b}, {"trigger", calib_first_trigger + b},
                                 {"type", plan.boards[b].on_floor ? "chessboard_floor" : "chessboard"},
                                 {"square_m", plan.boards[b].square_m},
                                 {"R", mat_json(plan.boards[b].R)},
                                 {"t", {plan.boards[b].t.x(), plan.boards[b].t.y(), plan.boards[b].t.z()}}});
    FVV_TRY(instant(&CamLogs::calibration, false));
  }
  renderer->show_board(std::nullopt);
  renderer->show_white_reference(true);
  targets["frames"].push_back({{"frame", plan.white_frame}, {"trigger", trigger},
                               {"type", "white_column"}, {"radius_m", 0.2}, {"height_m", 1.6},
                               {"albedo", 0.83}});
  FVV_TRY(instant(&CamLogs::calibration, false));
  renderer->show_white_reference(false);
  // The take.
  renderer->show_actor(true);
  std::vector<PoseRecord> truth;
  const uint64_t take_first_trigger = trigger;
  for (size_t k = 0; k < plan.poses.size(); ++k) {
    FVV_TRY(pose_actor(plan.poses[k]));
    PoseRecord r;
    r.frame = static_cast<int>(k);
    r.trigger = trigger;
    r.time_s = (trigger - take_first_trigger) / to.fps;
    r.params = plan.poses[k];
    r.compute_joints(model);
    truth.push_back(r);
    FVV_TRY(instant(&CamLogs::take, true));
  }
  FVV_TRY(sink.finish());
  for (auto& l : logs) {
    FVV_TRY(l.take->close());
    FVV_TRY(l.background->close());
    FVV_TRY(l.calibration->close());
    FVV_TRY(l.mask->close());
  }
  FVV_TRY(write_poses_jsonl(truth, session.truth_folder() / "poses.jsonl"));
  FVV_TRY(write_file_atomically(session.truth_folder() / "calibration_targets.json", targets.dump(2) + "\n"));
  nlohmann::ordered_json actor;
  actor["mesh"] = o.makehuman ? "makehuman" : "fvv-body-model";
  if (!o.makehuman) actor["mesh_resolution"] = resolution;
  actor["motion"] = plan.motion_name;
  actor["joint_map"] = plan.joint_map;
  actor["init_frame"] = plan.init_frame;
  actor["motion_first_frame"] = plan.motion_first_frame;
  actor["path_extent_m"] = plan.path_extent_m;
  actor["bone_scale"] = plan.actor_shape.bone_scale;
  actor["bezier"] = plan.actor_shape.bezier;
  const ActorLook look = ActorLook::from_seed(to.seed);
  actor["shirt_number"] = look.number;
  actor["seed"] = to.seed;
  FVV_TRY(write_file_atomically(session.truth_folder() / "actor.json", actor.dump(2) + "\n"));

  SessionInfo final_info = session.info();
  final_info.state = SessionState::kComplete;
  final_info.counts.triggers = trigger;
  for (const auto& cam : plan.rig.cameras) {
    final_info.counts.cameras[cam.id()] = {static_cast<uint64_t>(plan.poses.size()), 0};
  }
  FVV_TRY(session.update(final_info));

  SessionWriteSummary s;
  s.render_s = prof[0];
  s.expose_s = sink.expose_seconds();
  s.silhouette_s = prof[1];
  s.cameras = n_cam;
  s.take_frames = static_cast<int>(plan.poses.size());
  s.background_frames = to.background_frames;
  s.calibration_frames = static_cast<int>(plan.boards.size()) + 1;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  s.images_per_second = images / std::max(s.seconds, 1e-9);
  s.played_seconds = static_cast<double>(trigger) / to.fps;
  s.gl_renderer = renderer->gl_renderer();
  return s;
}

}  // namespace fvv::sim
