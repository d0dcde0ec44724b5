// Texture generation (texture.h; the method and its numbers in docs/rendering.md).
#include "processor/texture/texture.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>

#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/fv_package.h"
#include "core/frame_log.h"
#include "core/gl/context.h"
#include "core/gl/mesh_renderer.h"
#include "core/image.h"
#include "core/poses_io.h"
#include "processor/silhouettes/silhouettes.h"

namespace fvv::texture {
namespace fs = std::filesystem;

Result<std::unique_ptr<FrameLogReader>> open_mask_log(const Session& session, const std::string& id,
                                                      const std::string& masks) {
  if (masks == "truth") {
    auto r = session.open_log(id, LogKind::kTrueMasks);
    if (!r.ok()) return r.error().with_context("true masks (a simulated session only)");
    return r;
  }
  auto r = session.open_log(id, LogKind::kSilhouettes);
  if (!r.ok()) {
    return r.error().with_context(fmt::format("camera '{}': silhouettes (run `fvv silhouettes {}` "
                                              "first)", id, session.folder().string()));
  }
  return r;
}

std::vector<std::vector<std::uint32_t>> vertex_adjacency(const body::Mesh& mesh) {
  std::vector<std::vector<std::uint32_t>> adj(mesh.vertices.size());
  for (const auto& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      adj[t[k]].push_back(t[(k + 1) % 3]);
      adj[t[k]].push_back(t[(k + 2) % 3]);
    }
  }
  for (auto& a : adj) {
    std::sort(a.begin(), a.end());
    a.erase(std::unique(a.begin(), a.end()), a.end());
  }
  return adj;
}

std::size_t fill_from_neighbours(const std::vector<std::vector<std::uint32_t>>& adj, int stride,
                                 int rounds, std::vector<double>* w, std::vector<std::uint8_t>* known) {
  const std::size_t n = adj.size(), st = static_cast<std::size_t>(stride);
  std::vector<std::uint8_t>& seen = *known;
  std::size_t filled = 0;
  std::vector<double> acc(st);
  for (int r = 0; r < rounds; ++r) {
    std::vector<std::uint32_t> newly;
    for (std::size_t v = 0; v < n; ++v) {
      if (seen[v]) continue;
      int k = 0;
      std::fill(acc.begin(), acc.end(), 0.0);
      for (std::uint32_t u : adj[v]) {
        if (!seen[u]) continue;
        for (std::size_t c = 0; c < st; ++c) acc[c] += (*w)[u * st + c];
        ++k;
      }
      if (k == 0) continue;
      for (std::size_t c = 0; c < st; ++c) (*w)[v * st + c] = acc[c] / k;
      newly.push_back(static_cast<std::uint32_t>(v));
    }
    if (newly.empty()) break;
    for (auto v : newly) seen[v] = 1;
    filled += newly.size();
  }
  return filled;
}

std::string_view to_string(Weighting w) {
  switch (w) {
    case Weighting::kEq2: return "eq2";
    case Weighting::kEq1: return "eq1";
    case Weighting::kNearest: return "nearest";
  }
  return "eq2";
}

Result<Weighting> parse_weighting(std::string_view name) {
  if (name == "eq2") return Weighting::kEq2;
  if (name == "eq1") return Weighting::kEq1;
  if (name == "nearest") return Weighting::kNearest;
  return make_error(ErrorCode::kInvalidArgument,
                    "weighting '{}': expected eq2 (the paper's equation 2), eq1 or nearest", name);
}

Status Options::check() const {
  if (!(alpha > 0 && alpha <= 1000)) {
    return make_error(ErrorCode::kInvalidArgument, "alpha must be in (0, 1000] (got {})", alpha);
  }
  if (erode_px < 0 || erode_px > 10) {
    return make_error(ErrorCode::kInvalidArgument, "the boundary erosion must be in 0..10 pixels (got {})", erode_px);
  }
  if (grow_px < 0 || grow_px > 50) {
    return make_error(ErrorCode::kInvalidArgument, "--grow must be in 0..50 pixels (got {})", grow_px);
  }
  if (!(displacement_px >= 0 && displacement_px <= 10)) {
    return make_error(ErrorCode::kInvalidArgument, "--displacement must be in 0..10 pixels");
  }
  if (!(depth_tolerance_m > 0 && depth_tolerance_m < 1)) {
    return make_error(ErrorCode::kInvalidArgument, "depth tolerance must be in (0, 1) m");
  }
  if (masks != "silhouettes" && masks != "truth") {
    return make_error(ErrorCode::kInvalidArgument, "masks '{}': expected silhouettes or truth", masks);
  }
  return {};
}

cv::Mat prepare_texture(const cv::Mat& rgb, const cv::Mat& mask, int erode_px, int grow_px) {
  CV_Assert(rgb.type() == CV_8UC3 && mask.type() == CV_8UC1 && rgb.size() == mask.size());
  cv::Mat inside = mask > 0;
  if (erode_px > 0) {
    cv::erode(inside, inside, cv::getStructuringElement(cv::MORPH_RECT, {3, 3}), {-1, -1}, erode_px);
  }
  cv::Mat colour;
  rgb.convertTo(colour, CV_32FC3);
  cv::Mat weight;
  inside.convertTo(weight, CV_32F, 1.0 / 255);
  cv::Mat col_w;
  cv::cvtColor(weight, col_w, cv::COLOR_GRAY2RGB);
  colour = colour.mul(col_w);
  for (int r = 0; r < grow_px; ++r) {
    cv::Mat sum, count;
    cv::boxFilter(colour, sum, -1, {3, 3}, {-1, -1}, false, cv::BORDER_CONSTANT);
    cv::boxFilter(weight, count, -1, {3, 3}, {-1, -1}, false, cv::BORDER_CONSTANT);
    for (int y = 0; y < colour.rows; ++y) {
      float* wrow = weight.ptr<float>(y);
      const float* crow = count.ptr<float>(y);
      cv::Vec3f* col = colour.ptr<cv::Vec3f>(y);
      const cv::Vec3f* srow = sum.ptr<cv::Vec3f>(y);
      for (int x = 0; x < colour.cols; ++x) {
        if (wrow[x] == 0 && crow[x] > 0) {
          col[x] = srow[x] / crow[x];
          wrow[x] = -1;  // new this round: counted from the next round on
        }
      }
    }
    weight = cv::abs(weight);
  }
  cv::Mat out;
  colour.convertTo(out, CV_8UC3);
  return out;
}

void visibility(const Camera& camera, const cv::Mat& depth, std::span<const Eigen::Vector3f> positions,
                std::span<const Eigen::Vector3f> normals, double displacement_px, double tolerance_m,
                std::vector<std::uint8_t>* visible) {
  CV_Assert(depth.type() == CV_32FC1 && depth.cols == camera.width() && depth.rows == camera.height());
  const std::size_t n = positions.size();
  visible->assign(n, 0);
  std::vector<Eigen::Vector2f> px(n);
  std::vector<float> z(n);
  camera.project_batch(positions, px, z);
  const Eigen::Vector3f center = camera.center().cast<float>();
  const float d = static_cast<float>(displacement_px);
  const float offsets[5][2] = {{0, 0}, {d, 0}, {-d, 0}, {0, d}, {0, -d}};
  const int samples = displacement_px > 0 ? 5 : 1;
  for (std::size_t v = 0; v < n; ++v) {
    if (!(z[v] > 0) || !std::isfinite(px[v].x())) continue;
    if ((center - positions[v]).dot(normals[v]) <= 0) continue;
    bool ok = true;
    bool any_inside = false;
    for (int s = 0; s < samples && ok; ++s) {
      const int x = static_cast<int>(std::lround(px[v].x() + offsets[s][0]));
      const int y = static_cast<int>(std::lround(px[v].y() + offsets[s][1]));
      if (x < 0 || y < 0 || x >= depth.cols || y >= depth.rows) {
        if (s == 0) ok = false;
        continue;
      }
      const float dm = depth.at<float>(y, x);
      if (dm > 0 && dm < z[v] - tolerance_m) ok = false;
      any_inside = true;
    }
    (*visible)[v] = ok && any_inside;
  }
}

void blend_weights(std::span<const double> theta, Weighting weighting, double alpha,
                   std::span<double> out) {
  constexpr double kMinTheta = 0.01;  // radians: 1/theta stays finite head-on
  double max_inv = 0;
  int best = -1;
  for (std::size_t i = 0; i < theta.size(); ++i) {
    out[i] = 0;
    if (theta[i] < 0) continue;
    const double inv = 1.0 / std::max(theta[i], kMinTheta);
    if (inv > max_inv) {
      max_inv = inv;
      best = static_cast<int>(i);
    }
  }
  if (best < 0) return;
  double sum = 0;
  for (std::size_t i = 0; i < theta.size(); ++i) {
    if (theta[i] < 0) continue;
    const double inv = 1.0 / std::max(theta[i], kMinTheta);
    switch (weighting) {
      case Weighting::kEq2: out[i] = 1.0 / std::pow(1.0 + max_inv - inv, alpha); break;
      case Weighting::kEq1: out[i] = inv; break;
      case Weighting::kNearest: out[i] = static_cast<int>(i) == best ? 1.0 : 0.0; break;
    }
    sum += out[i];
  }
  for (double& w : out) w /= sum;
}

void quantize_weights(std::span<const double> weights, std::span<std::uint8_t> out) {
  int total = 0, best = -1;
  double best_w = 0;
  for (std::size_t i = 0; i < weights.size(); ++i) {
    out[i] = static_cast<std::uint8_t>(std::clamp(std::lround(255.0 * weights[i]), 0L, 255L));
    total += out[i];
    if (weights[i] > best_w) {
      best_w = weights[i];
      best = static_cast<int>(i);
    }
  }
  if (best >= 0 && total != 255) out[best] = static_cast<std::uint8_t>(out[best] + 255 - total);
}

Result<Summary> texture_session(const Session& session, const Options& o) {
  if (auto st = o.check(); !st.ok()) return st.error();
  const auto start = std::chrono::steady_clock::now();
  const fs::path poses_path = o.poses.empty() ? session.folder() / "poses.jsonl" : o.poses;
  const fs::path shape_path = o.shape.empty() ? session.folder() / "shape.json" : o.shape;
  // The package is written beside its folder and put in place when complete: a run that fails
  // (a damaged log, a cut poses file) leaves the previous package as it was.
  fs::path final_out = fs::absolute(o.out.empty() ? session.folder() / "texture" : o.out).lexically_normal();
  if (final_out.filename().empty()) final_out = final_out.parent_path();
  const fs::path out = final_out.parent_path() / ("." + final_out.filename().string() + ".partial");
  {
    // The package replaces its folder whole: only a folder that holds a package (or nothing).
    std::error_code ec;
    if (fs::exists(final_out, ec) &&
        !(fs::is_directory(final_out, ec) && (fs::is_empty(final_out, ec) || fs::exists(final_out / "package.json", ec)))) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{} holds files that are not a free-viewpoint package (no package.json); "
                        "the package replaces its folder whole: give --out a new or empty folder",
                        final_out.string());
    }
  }
  if (!fs::exists(poses_path)) {
    if (!o.poses.empty()) {
      return make_error(ErrorCode::kNotFound, "--poses {}: no such file", poses_path.string());
    }
    return make_error(ErrorCode::kNotFound, "{}: no poses (run `fvv track {}` first)",
                      poses_path.string(), session.folder().string());
  }
  FVV_ASSIGN_OR_RETURN(auto poses, read_poses_jsonl(poses_path));
  if (poses.empty()) return make_error(ErrorCode::kInvalidArgument, "{}: no poses", poses_path.string());
  FVV_ASSIGN_OR_RETURN(const body::Shape shape, read_shape_json(shape_path));
  FVV_ASSIGN_OR_RETURN(const CameraRig rig, read_calibration(session.calibration_json_path()));

  // Cameras of the session that are calibrated, in session order.
  std::vector<Camera> cameras;
  std::vector<std::string> ids;
  bool leave_out_found = o.leave_out.empty();
  for (const auto& sc : session.info().cameras) {
    const Camera* c = rig.find(sc.id);
    if (!c) {
      return make_error(ErrorCode::kNotFound, "camera '{}' is not in {} (run `fvv calibrate rig`)",
                        sc.id, session.calibration_json_path().string());
    }
    cameras.push_back(*c);
    ids.push_back(sc.id);
    leave_out_found |= sc.id == o.leave_out;
  }
  if (!leave_out_found) {
    return make_error(ErrorCode::kInvalidArgument, "--leave-out {}: no such camera (cameras: {})",
                      o.leave_out, session.info().camera_ids());
  }
  const int nc = static_cast<int>(cameras.size());

  FvPackage package;
  package.session = session.info().id;
  package.fps = session.info().cameras.front().fps;
  package.weighting = std::string(to_string(o.weighting));
  package.alpha = o.alpha;
  package.model_resolution = 1.0;
  package.shape = shape;
  package.cameras = ids;
  const body::BodyModel model = package.model();
  package.vertices = model.num_vertices();
  if (package.vertices > 65535) {
    return make_error(ErrorCode::kUnsupported, "the model has {} vertices; the weight log holds at "
                      "most 65535", package.vertices);
  }

  FVV_ASSIGN_OR_RETURN(auto context, gl::Context::create());
  FVV_ASSIGN_OR_RETURN(auto renderer, gl::MeshRenderer::create());
  FVV_ASSIGN_OR_RETURN(auto camera_set, gl::CameraSet::create(cameras, 0.05, 50.0));
  body::Mesh mesh = model.posed_mesh(poses.front().params);
  FVV_ASSIGN_OR_RETURN(auto gpu, gl::GpuMesh::from_body_mesh(mesh, true));
  const auto adj = vertex_adjacency(mesh);

  std::error_code ec;
  fs::remove_all(out, ec);  // a failed run's
  fs::create_directories(out, ec);
  if (ec) return make_error(ErrorCode::kIo, "{}: cannot create: {}", out.string(), ec.message());
  StagedPath staging(out);  // removed on every way out but success
  FrameLogWriterOptions wo;
  wo.codec = FrameCodec::kZstd;
  wo.overwrite = true;
  wo.buffer_bytes = 1 << 20;
  FrameLogHeader wh;
  wh.camera_id = "weights";
  wh.format = FrameFormat::kMono8;
  wh.width = package.vertices;
  wh.height = nc;
  FVV_ASSIGN_OR_RETURN(auto weight_log, FrameLogWriter::create(out / "weights.frames", wh, wo));

  std::vector<std::unique_ptr<FrameLogReader>> takes, masks;
  std::vector<std::unique_ptr<FrameLogWriter>> tex_logs;
  std::vector<std::array<std::array<std::uint8_t, 256>, 3>> gains;
  for (int c = 0; c < nc; ++c) {
    FVV_ASSIGN_OR_RETURN(auto take, session.open_log(ids[c], LogKind::kTake));
    FVV_ASSIGN_OR_RETURN(auto m, open_mask_log(session, ids[c], o.masks));
    FVV_TRY(check_log_size(*take, cameras[c]));
    FVV_TRY(check_log_size(*m, cameras[c]));
    FrameLogHeader th = take->header();
    th.format = FrameFormat::kRgb8;
    th.created_realtime_ns = 0;
    FVV_ASSIGN_OR_RETURN(auto w, FrameLogWriter::create(out / (ids[c] + ".frames"), th, wo));
    const auto& g = cameras[c].color_gains();
    gains.push_back(silhouettes::gain_tables({g[0], g[1], g[2]}));
    takes.push_back(std::move(take));
    masks.push_back(std::move(m));
    tex_logs.push_back(std::move(w));
  }

  // Background models for reclaiming shadow-test pixels inside the model (see Options).
  std::vector<std::optional<silhouettes::BackgroundModel>> backgrounds(static_cast<std::size_t>(nc));
  silhouettes::Options no_shadow_test;
  no_shadow_test.shadows = false;
  if (o.model_reclaims_shadow && o.masks == "silhouettes") {
    for (int c = 0; c < nc; ++c) {
      const auto& g = cameras[c].color_gains();
      const std::array<double, 3> gain{g[0], g[1], g[2]};
      auto bg = silhouettes::fit_session_background(session, ids[c], &gain, no_shadow_test.min_sigma_dn);
      if (bg.ok()) backgrounds[c] = std::move(*bg);
    }
  }
  std::vector<cv::Mat> depths(static_cast<std::size_t>(nc));

  Summary summary;
  summary.vertices = package.vertices;
  summary.cameras = nc;
  summary.folder = final_out;
  std::vector<Eigen::Vector3f> normals;
  std::vector<std::vector<std::uint8_t>> visible(static_cast<std::size_t>(nc));
  std::vector<double> weights(static_cast<std::size_t>(package.vertices) * nc);
  std::vector<std::uint8_t> row_major(weights.size());
  std::vector<double> theta(static_cast<std::size_t>(nc)), w(static_cast<std::size_t>(nc));
  std::vector<std::uint8_t> q(static_cast<std::size_t>(nc));
  std::size_t unseen_total = 0;
  double raw_bytes = 0;
  for (std::size_t f = 0; f < poses.size(); ++f) {
    const PoseRecord& pr = poses[f];
    mesh = model.posed_mesh(pr.params);
    gl::compute_vertex_normals(mesh.vertices, mesh.triangles, &normals);
    FVV_TRY(gpu.update_positions(mesh.vertices));
    FVV_TRY(gpu.update_normals(normals));
    for (int c = 0; c < nc; ++c) {
      if (ids[c] == o.leave_out) {
        visible[c].assign(mesh.vertices.size(), 0);
        continue;
      }
      FVV_ASSIGN_OR_RETURN(cv::Mat depth, renderer.render_depth(gpu, camera_set, c));
      visibility(cameras[c], depth, mesh.vertices, normals, o.displacement_px, o.depth_tolerance_m,
                 &visible[c]);
      depths[c] = depth.clone();
    }
    for (int v = 0; v < package.vertices; ++v) {
      for (int c = 0; c < nc; ++c) {
        theta[c] = -1;
        if (!visible[c][v]) continue;
        const Eigen::Vector3f dir = (cameras[c].center().cast<float>() - mesh.vertices[v]).normalized();
        theta[c] = std::acos(std::clamp<double>(dir.dot(normals[v]), -1.0, 1.0));
      }
      blend_weights(theta, o.weighting, o.alpha, w);
      std::copy(w.begin(), w.end(), weights.begin() + static_cast<std::ptrdiff_t>(v) * nc);
      if (std::all_of(w.begin(), w.end(), [](double x) { return x == 0; })) ++unseen_total;
    }
    // A vertex no camera sees takes its seen neighbours' weights (up to 8 rings).
    std::vector<std::uint8_t> seen(mesh.vertices.size());
    for (std::size_t v = 0; v < seen.size(); ++v) {
      seen[v] = std::any_of(weights.begin() + static_cast<std::ptrdiff_t>(v) * nc,
                            weights.begin() + static_cast<std::ptrdiff_t>(v + 1) * nc,
                            [](double x) { return x > 0; });
    }
    fill_from_neighbours(adj, nc, 8, &weights, &seen);
    for (int v = 0; v < package.vertices; ++v) {
      quantize_weights(std::span(weights).subspan(static_cast<std::size_t>(v) * nc, nc), q);
      for (int c = 0; c < nc; ++c) row_major[static_cast<std::size_t>(c) * package.vertices + v] = q[c];
    }
    FrameRecordMeta meta;
    meta.trigger_index = pr.trigger;
    FVV_TRY(weight_log->append(meta, row_major));

    for (int c = 0; c < nc; ++c) {
      auto ti = takes[c]->find_by_trigger(pr.trigger);
      auto mi = masks[c]->find_by_trigger(pr.trigger);
      if (!ti || !mi) {
        return make_error(ErrorCode::kNotFound, "camera '{}': no {} for trigger {} (frame {})", ids[c],
                          !ti ? "take frame" : "silhouette", pr.trigger, pr.frame);
      }
      FVV_ASSIGN_OR_RETURN(Image image, takes[c]->read(*ti));
      raw_bytes += static_cast<double>(image.data.size());
      Image rgb_image = image;
      if (image.format != PixelFormat::kRgb8) {
        FVV_ASSIGN_OR_RETURN(rgb_image, convert(image, PixelFormat::kRgb8));
      }
      cv::Mat rgb = as_mat(rgb_image).clone();
      silhouettes::apply_gain_tables(gains[c], rgb);
      FVV_ASSIGN_OR_RETURN(BitMask mask, masks[c]->read_mask(*mi));
      cv::Mat cut = mask.to_mat();
      if (backgrounds[c] && !depths[c].empty() && backgrounds[c]->width() == rgb.cols &&
          backgrounds[c]->height() == rgb.rows) {
        cv::Mat model_mask = depths[c] > 0, changed = backgrounds[c]->classify(rgb, no_shadow_test);
        // Grown by the pixel prepare_texture erodes: a sole is a 2-3 pixel strip at the model's
        // edge (docs/rendering.md: eroded 26.8 dB, as is 27.7, grown 28.0 on the built-in walk).
        cv::dilate(model_mask, model_mask, cv::getStructuringElement(cv::MORPH_RECT, {3, 3}));
        cut |= model_mask & changed;
      }
      cv::Mat tex = prepare_texture(rgb, cut, o.erode_px, o.grow_px);
      FVV_ASSIGN_OR_RETURN(Image out_image, image_from_mat(tex, PixelFormat::kRgb8));
      FrameRecordMeta tm = takes[c]->meta(*ti);
      FVV_TRY(tex_logs[c]->append(tm, out_image));
    }
    package.frames.push_back({pr.frame, pr.trigger, pr.time_s, pr.params});
    ++summary.frames;
    if (o.progress) o.progress(f + 1, poses.size());
  }
  FVV_TRY(weight_log->close());
  double tex_bytes = 0;
  for (auto& l : tex_logs) {
    FVV_TRY(l->close());
    tex_bytes += static_cast<double>(l->bytes_written());
  }
  const double n = static_cast<double>(summary.frames);
  summary.weight_bytes_per_frame = static_cast<double>(weight_log->bytes_written()) / n;
  summary.texture_bytes_per_frame = tex_bytes / n;
  summary.raw_bytes_per_frame = raw_bytes / n;
  summary.unseen_vertex_fraction = static_cast<double>(unseen_total) / (n * package.vertices);
  package.weight_bytes_per_frame = summary.weight_bytes_per_frame;
  package.texture_bytes_per_frame = summary.texture_bytes_per_frame;
  package.raw_bytes_per_frame = summary.raw_bytes_per_frame;
  FVV_TRY(write_calibration(rig, out / "calibration.json"));
  FVV_TRY(write_fv_package(package, out));
  // Every log closed and package.json written: the complete package takes the old one's place.
  FVV_TRY(replace_folder(out, final_out));
  staging.keep();
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace fvv::texture
