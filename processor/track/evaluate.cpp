#include "processor/track/evaluate.h"

#include <algorithm>
#include <map>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/fv_package.h"
#include "core/image.h"
#include "core/poses_io.h"

namespace fvv::track {
namespace fs = std::filesystem;
namespace {

ErrorStats stats_of(std::vector<double> v) {
  ErrorStats s;
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  double sum = 0;
  for (double x : v) sum += x;
  s.mean_mm = sum / static_cast<double>(v.size());
  s.p95_mm = v[std::min(v.size() - 1, static_cast<std::size_t>(0.95 * static_cast<double>(v.size())))];
  s.max_mm = v.back();
  return s;
}

Status write_plot(const TrackEvaluation& e, const fs::path& path) {
  const int w = 900, h = 420, left = 60, right = 20, top = 30, bottom = 40;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  double y_max = 120;
  for (const auto& f : e.per_frame) y_max = std::max(y_max, f.max_mm * 1.05);
  const int n = static_cast<int>(e.per_frame.size());
  auto px = [&](int i) { return left + (n > 1 ? i * (w - left - right) / (n - 1) : 0); };
  auto py = [&](double mm) { return top + static_cast<int>((1.0 - mm / y_max) * (h - top - bottom)); };
  cv::rectangle(img, {left, top}, {w - right, h - bottom}, cv::Scalar(0, 0, 0), 1);
  for (double ref : {30.0, 100.0}) {
    cv::line(img, {left, py(ref)}, {w - right, py(ref)}, cv::Scalar(160, 160, 160), 1);
    cv::putText(img, cv::format("%.0f mm", ref), {5, py(ref) + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(80, 80, 80), 1);
  }
  for (int i = 1; i < n; ++i) {
    cv::line(img, {px(i - 1), py(e.per_frame[i - 1].max_mm)}, {px(i), py(e.per_frame[i].max_mm)},
             cv::Scalar(40, 40, 220), 1, cv::LINE_AA);
    cv::line(img, {px(i - 1), py(e.per_frame[i - 1].mean_mm)},
             {px(i), py(e.per_frame[i].mean_mm)}, cv::Scalar(200, 90, 20), 2, cv::LINE_AA);
  }
  cv::putText(img,
              cv::format("joint error per frame: mean (blue) %.1f mm, max (red); worst frame %d",
                         e.all.mean_mm, e.worst_frame),
              {left, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  if (n > 0) {
    cv::putText(img, cv::format("frame %d", e.per_frame.front().frame), {left, h - 15},
                cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
    cv::putText(img, cv::format("frame %d", e.per_frame.back().frame), {w - right - 70, h - 15},
                cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  }
  return write_picture(path, img);
}

}  // namespace

Result<TrackEvaluation> evaluate_track(const fs::path& session, const fs::path& plot) {
  const fs::path tracked = session / "poses.jsonl", truth = session / "truth" / "poses.jsonl";
  if (std::error_code ec; !fs::is_directory(session, ec)) {
    return make_error(ErrorCode::kNotFound, "{}: no such session folder", session.string());
  }
  if (!fs::exists(tracked)) {
    return make_error(ErrorCode::kNotFound, "{} is missing: run `fvv track {}` first",
                      tracked.string(), session.string());
  }
  if (!fs::exists(truth)) {
    return make_error(ErrorCode::kNotFound,
                      "{} is missing: only simulated sessions (fvv sim render) have ground truth",
                      truth.string());
  }
  FVV_ASSIGN_OR_RETURN(const std::vector<PoseRecord> a, read_poses_jsonl(tracked));
  FVV_ASSIGN_OR_RETURN(const std::vector<PoseRecord> b, read_poses_jsonl(truth));
  // The joints are what is scored, the parameters what texture and render pose the model with:
  // with the session's shape they must agree (a hand-edited file, or one mixed from two runs,
  // scored one pose and showed another).
  if (const fs::path shape_path = session / "shape.json"; fs::exists(shape_path)) {
    FVV_ASSIGN_OR_RETURN(const body::Shape shape, read_shape_json(shape_path));
    body::BodyModel model = body::BodyModel::generic();
    model.set_shape(shape);
    for (const PoseRecord& r : a) {
      PoseRecord again = r;
      again.compute_joints(model);
      double worst_m = 0;
      for (int j = 0; j < body::kNumEvaluationJoints; ++j) {
        worst_m = std::max(worst_m, (again.joints[j] - r.joints[j]).norm());
      }
      if (worst_m > 1e-3) {
        return make_error(ErrorCode::kInvalidArgument,
                          "{}: frame {}: its joints lie up to {:.0f} mm from where its params put "
                          "them (with {}): the file was edited or mixed from two runs; re-run `fvv "
                          "track {}`",
                          tracked.string(), r.frame, 1e3 * worst_m, shape_path.string(), session.string());
      }
    }
  }
  // Matched by trigger index, the pulse both were recorded on: a tracked frame number counts
  // only the pulses every camera recorded (track_session.h, SilhouetteSource).
  std::map<std::uint64_t, const PoseRecord*> by_trigger;
  for (const PoseRecord& r : b) by_trigger[r.trigger] = &r;
  TrackEvaluation e;
  std::vector<double> all;
  std::array<std::vector<double>, body::kNumEvaluationJoints> joints;
  double worst = -1;
  for (const PoseRecord& r : a) {
    const auto it = by_trigger.find(r.trigger);
    if (it == by_trigger.end()) continue;
    TrackEvaluation::Frame f;
    f.frame = it->second->frame;  // the take's frame number
    for (int j = 0; j < body::kNumEvaluationJoints; ++j) {
      const double mm = 1000.0 * (r.joints[j] - it->second->joints[j]).norm();
      all.push_back(mm);
      joints[j].push_back(mm);
      f.mean_mm += mm / body::kNumEvaluationJoints;
      f.max_mm = std::max(f.max_mm, mm);
    }
    if (f.max_mm > worst) worst = f.max_mm, e.worst_frame = f.frame;
    e.per_frame.push_back(f);
  }
  if (e.per_frame.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "{} and {} share no frame", tracked.string(),
                      truth.string());
  }
  e.frames = static_cast<int>(e.per_frame.size());
  e.truth_frames = static_cast<int>(b.size());
  e.all = stats_of(all);
  for (int j = 0; j < body::kNumEvaluationJoints; ++j) e.per_joint[j] = stats_of(joints[j]);
  e.plot = plot;
  FVV_TRY(write_plot(e, plot));
  return e;
}

nlohmann::json to_json(const TrackEvaluation& e) {
  auto stats = [](const ErrorStats& s) {
    return nlohmann::json{{"mean_mm", s.mean_mm}, {"p95_mm", s.p95_mm}, {"max_mm", s.max_mm}};
  };
  nlohmann::json doc;
  doc["frames"] = e.frames;
  doc["truth_frames"] = e.truth_frames;
  doc["all"] = stats(e.all);
  doc["worst_frame"] = e.worst_frame;
  doc["plot"] = e.plot.string();
  for (int j = 0; j < body::kNumEvaluationJoints; ++j) {
    doc["per_joint"][std::string(body::joint_name(body::evaluation_joints()[j]))] =
        stats(e.per_joint[j]);
  }
  doc["per_frame"] = nlohmann::json::array();
  for (const auto& f : e.per_frame) {
    doc["per_frame"].push_back({{"frame", f.frame}, {"mean_mm", f.mean_mm}, {"max_mm", f.max_mm}});
  }
  return doc;
}

}  // namespace fvv::track
