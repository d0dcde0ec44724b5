// Silhouette extraction (silhouettes.h; the method and its numbers in docs/silhouettes.md).
#include "processor/silhouettes/silhouettes.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <thread>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/background_segm.hpp>

#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/image.h"
#include "core/srgb.h"

namespace fvv::silhouettes {
namespace {

// A frame of any 8-bit log format as CV_8UC3 (R, G, B): mono is replicated, Bayer demosaiced.
Result<cv::Mat> to_rgb(const Image& image) {
  if (image.format == PixelFormat::kRgb8) return as_mat(image).clone();
  auto rgb = convert(image, PixelFormat::kRgb8);
  if (!rgb.ok()) return rgb.error();
  return as_mat(*rgb).clone();
}

// Reads frame i of `log` as an RGB frame with the camera's colour gains applied.
Result<cv::Mat> read_rgb(const FrameLogReader& log, std::size_t i,
                         const std::array<std::array<std::uint8_t, 256>, 3>* tables) {
  auto image = log.read(i);
  if (!image.ok()) return image.error().with_context(log.path().string());
  auto rgb = to_rgb(*image);
  if (!rgb.ok()) return rgb.error().with_context(log.path().string());
  if (tables) apply_gain_tables(*tables, *rgb);
  return rgb;
}

cv::Mat ellipse(int radius) {
  return cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * radius + 1, 2 * radius + 1});
}

// The simulator's true masks of a camera, for the IoU and the contact sheet's colours: null in a
// session without them (a real take); an error when they are there but unreadable or not the
// camera's mask1 log.
Result<std::unique_ptr<FrameLogReader>> open_true_masks_if_any(const Session& session,
                                                                const std::string& camera_id) {
  if (!std::filesystem::exists(session.true_mask_path(camera_id))) {
    return std::unique_ptr<FrameLogReader>();
  }
  return session.open_log(camera_id, LogKind::kTrueMasks);
}

TruthComparison& add(TruthComparison& c, const BitMask& got, const BitMask& truth) {
  const double v = iou(got, truth);
  c.mean_iou += v;
  c.min_iou = std::min(c.min_iou, v);
  BitMask fp = got;
  fp ^= truth;
  const std::size_t differ = fp.count();
  const std::size_t missed = and_count(fp, truth);
  c.false_negative_px += missed;
  c.false_positive_px += differ - missed;
  ++c.frames;
  return c;
}

void finish(TruthComparison& c) {
  if (c.frames > 0) c.mean_iou /= static_cast<double>(c.frames);
}

}  // namespace

Status Options::check() const {
  if (!(lower > 0) || !(upper > lower)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "silhouette thresholds: need 0 < lower < upper (got lower {}, upper {})",
                      lower, upper);
  }
  if (!(min_sigma_dn > 0)) {
    return make_error(ErrorCode::kInvalidArgument, "min_sigma_dn must be > 0 (got {})",
                      min_sigma_dn);
  }
  if (!(shadow_angle_deg > 0 && shadow_angle_deg < 90)) {
    return make_error(ErrorCode::kInvalidArgument, "--shadow-angle must be in (0, 90) degrees (got {})",
                      shadow_angle_deg);
  }
  if (!(shadow_min_ratio > 0 && shadow_min_ratio < 1)) {
    return make_error(ErrorCode::kInvalidArgument, "--shadow-min-ratio must be in (0, 1) (got {})",
                      shadow_min_ratio);
  }
  if (open_radius < 0 || close_radius < 0 || open_radius > 20 || close_radius > 20) {
    return make_error(ErrorCode::kInvalidArgument,
                      "--open-radius and --close-radius must be in 0..20 (got {}, {})", open_radius,
                      close_radius);
  }
  if (!(matting_threshold > 0 && matting_threshold < 1)) {
    return make_error(ErrorCode::kInvalidArgument, "--matting-threshold must be in (0, 1) (got {})",
                      matting_threshold);
  }
  if (!(min_blob_fraction >= 0 && min_blob_fraction < 1) ||
      !(max_hole_fraction >= 0 && max_hole_fraction < 1)) {
    return make_error(ErrorCode::kInvalidArgument, "blob and hole fractions must be in [0, 1)");
  }
  return {};
}

std::array<std::array<std::uint8_t, 256>, 3> gain_tables(const std::array<double, 3>& gains) {
  std::array<std::array<std::uint8_t, 256>, 3> t{};
  for (int c = 0; c < 3; ++c) {
    for (int v = 0; v < 256; ++v) {
      const double lin = std::min(1.0, gains[c] * srgb_decode(v / 255.0));
      t[c][v] = static_cast<std::uint8_t>(std::lround(255.0 * srgb_encode(std::max(0.0, lin))));
    }
  }
  return t;
}

void apply_gain_tables(const std::array<std::array<std::uint8_t, 256>, 3>& tables, cv::Mat& rgb) {
  CV_Assert(rgb.type() == CV_8UC3);
  for (int y = 0; y < rgb.rows; ++y) {
    std::uint8_t* p = rgb.ptr<std::uint8_t>(y);
    for (int x = 0; x < rgb.cols; ++x, p += 3) {
      p[0] = tables[0][p[0]];
      p[1] = tables[1][p[1]];
      p[2] = tables[2][p[2]];
    }
  }
}

Result<BackgroundModel> BackgroundModel::fit(std::span<const cv::Mat> frames, double min_sigma_dn) {
  if (frames.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "background model: no background frames");
  }
  const cv::Size size = frames[0].size();
  cv::Mat sum(size, CV_64FC3, cv::Scalar::all(0)), sum2(size, CV_64FC3, cv::Scalar::all(0));
  for (const cv::Mat& f : frames) {
    if (f.type() != CV_8UC3 || f.size() != size) {
      return make_error(ErrorCode::kInvalidArgument,
                        "background model: frames must be 8-bit RGB of one size ({}x{})",
                        size.width, size.height);
    }
    cv::Mat d;
    f.convertTo(d, CV_64FC3);
    sum += d;
    sum2 += d.mul(d);
  }
  const double n = static_cast<double>(frames.size());
  BackgroundModel m;
  cv::Mat mean = sum / n;
  cv::Mat var = sum2 / n - mean.mul(mean);
  var = cv::max(var, 0.0);
  // With few frames the sample deviation underestimates the noise; n / (n - 1) corrects the bias.
  if (frames.size() > 1) var *= n / (n - 1);
  cv::Mat sigma;
  cv::sqrt(var, sigma);
  mean.convertTo(m.mean_, CV_32FC3);
  sigma.convertTo(m.sigma_, CV_32FC3);
  // The mean of the decoded frames (compositing is linear in light, not in sRGB values).
  const auto& lut = srgb_decode_table();
  cv::Mat lin_sum(size, CV_32FC3, cv::Scalar::all(0));
  for (const cv::Mat& f : frames) {
    for (int y = 0; y < size.height; ++y) {
      const std::uint8_t* p = f.ptr<std::uint8_t>(y);
      float* q = lin_sum.ptr<float>(y);
      for (int x = 0; x < 3 * size.width; ++x) q[x] += lut[p[x]];
    }
  }
  m.mean_linear_ = lin_sum / n;
  m.sigma_linear_.create(size, CV_32FC3);
  for (int y = 0; y < size.height; ++y) {
    const float* mu = m.mean_.ptr<float>(y);
    const float* sd = m.sigma_.ptr<float>(y);
    float* q = m.sigma_linear_.ptr<float>(y);
    for (int x = 0; x < 3 * size.width; ++x) {
      const double s = std::max<double>(sd[x], min_sigma_dn);
      q[x] = static_cast<float>(0.5 * (srgb_decode(std::min(255.0, mu[x] + s) / 255.0) -
                                       srgb_decode(std::max(0.0, mu[x] - s) / 255.0)));
    }
  }
  return m;
}

cv::Mat BackgroundModel::classify(const cv::Mat& rgb, const Options& o) const {
  CV_Assert(rgb.type() == CV_8UC3 && rgb.size() == mean_.size());
  cv::Mat out(rgb.size(), CV_8UC1);
  const float floor = static_cast<float>(o.min_sigma_dn);
  const float lower = static_cast<float>(o.lower), upper = static_cast<float>(o.upper);
  const float cos_max = static_cast<float>(std::cos(o.shadow_angle_deg * CV_PI / 180.0));
  const float cos2_max = cos_max * cos_max;
  const float min_ratio = static_cast<float>(o.shadow_min_ratio);
  for (int y = 0; y < rgb.rows; ++y) {
    const std::uint8_t* p = rgb.ptr<std::uint8_t>(y);
    const float* m = mean_.ptr<float>(y);
    const float* s = sigma_.ptr<float>(y);
    std::uint8_t* q = out.ptr<std::uint8_t>(y);
    for (int x = 0; x < rgb.cols; ++x, p += 3, m += 3, s += 3) {
      float d = 0;
      for (int c = 0; c < 3; ++c) {
        d = std::max(d, std::abs(static_cast<float>(p[c]) - m[c]) / std::max(s[c], floor));
      }
      std::uint8_t fg = 0;
      if (d >= lower) {
        fg = 255;
        if (o.shadows && (d <= upper || o.shadows_beyond_upper)) {
          // Brightness ratio alpha = (I . B) / |B|^2 and the angle between I and B.
          const float ib = p[0] * m[0] + p[1] * m[1] + p[2] * m[2];
          const float bb = m[0] * m[0] + m[1] * m[1] + m[2] * m[2];
          const float ii = static_cast<float>(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
          if (bb > 0 && ii > 0 && ib > 0) {
            const float alpha = ib / bb;
            if (alpha >= min_ratio && alpha < 1.0f && ib * ib >= cos2_max * ii * bb) fg = 0;
          }
        }
      }
      q[x] = fg;
    }
  }
  return out;
}

void clean_up(cv::Mat& mask, const Options& o) {
  if (o.open_radius > 0) cv::morphologyEx(mask, mask, cv::MORPH_OPEN, ellipse(o.open_radius));
  if (o.close_radius > 0) cv::morphologyEx(mask, mask, cv::MORPH_CLOSE, ellipse(o.close_radius));
  const double area = static_cast<double>(mask.total());
  cv::Mat labels, stats, centroids;
  if (o.min_blob_fraction > 0) {
    const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
    std::vector<std::uint8_t> keep(static_cast<std::size_t>(n), 0);
    bool drop_any = false;
    for (int i = 1; i < n; ++i) {
      keep[i] = stats.at<int>(i, cv::CC_STAT_AREA) >= o.min_blob_fraction * area;
      drop_any |= !keep[i];
    }
    if (drop_any) {
      for (int y = 0; y < mask.rows; ++y) {
        const int* l = labels.ptr<int>(y);
        std::uint8_t* q = mask.ptr<std::uint8_t>(y);
        for (int x = 0; x < mask.cols; ++x) {
          if (q[x] && !keep[l[x]]) q[x] = 0;
        }
      }
    }
  }
  if (o.max_hole_fraction > 0) {
    cv::Mat holes = 255 - mask;
    const int n = cv::connectedComponentsWithStats(holes, labels, stats, centroids, 4, CV_32S);
    std::vector<std::uint8_t> fill(static_cast<std::size_t>(n), 0);
    bool any = false;
    for (int i = 1; i < n; ++i) {
      const int x = stats.at<int>(i, cv::CC_STAT_LEFT), y = stats.at<int>(i, cv::CC_STAT_TOP);
      const int w = stats.at<int>(i, cv::CC_STAT_WIDTH), h = stats.at<int>(i, cv::CC_STAT_HEIGHT);
      const bool touches_border = x == 0 || y == 0 || x + w == mask.cols || y + h == mask.rows;
      fill[i] = !touches_border && stats.at<int>(i, cv::CC_STAT_AREA) < o.max_hole_fraction * area;
      any |= fill[i] != 0;
    }
    if (any) {
      for (int y = 0; y < mask.rows; ++y) {
        const int* l = labels.ptr<int>(y);
        std::uint8_t* q = mask.ptr<std::uint8_t>(y);
        for (int x = 0; x < mask.cols; ++x) {
          if (fill[l[x]]) q[x] = 255;
        }
      }
    }
  }
}

void refine_boundary(cv::Mat& mask, const cv::Mat& rgb, const BackgroundModel& model,
                     const Options& o) {
  CV_Assert(mask.type() == CV_8UC1 && rgb.type() == CV_8UC3 && mask.size() == rgb.size() &&
            mask.size() == model.mean_linear().size());
  if (cv::countNonZero(mask) == 0) return;
  // Everything below happens inside the mask's bounding box grown by the windows' reach.
  constexpr int kWindow = 7;  // F and the shadow scale: means over 7x7 neighbourhoods
  const int margin = kWindow / 2 + 3;
  const cv::Rect box = (cv::boundingRect(mask) + cv::Size(2 * margin, 2 * margin) -
                        cv::Point(margin, margin)) & cv::Rect(0, 0, mask.cols, mask.rows);
  const cv::Mat m = mask(box);
  const cv::Mat square = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
  cv::Mat interior, near, far;
  cv::erode(m, interior, square, {-1, -1}, 1, cv::BORDER_REPLICATE);
  cv::dilate(m, near, square, {-1, -1}, 1, cv::BORDER_REPLICATE);
  cv::dilate(m, far, square, {-1, -1}, 2, cv::BORDER_REPLICATE);  // pure background: outside this

  const auto& lut = srgb_decode_table();
  cv::Mat lin(box.size(), CV_32FC3), in_col(box.size(), CV_32FC3), in_n(box.size(), CV_32F);
  cv::Mat ratio(box.size(), CV_32FC3), out_n(box.size(), CV_32F);
  for (int y = 0; y < box.height; ++y) {
    const std::uint8_t* p = rgb.ptr<std::uint8_t>(y + box.y) + 3 * box.x;
    const float* b = model.mean_linear().ptr<float>(y + box.y) + 3 * box.x;
    const std::uint8_t* in = interior.ptr<std::uint8_t>(y);
    const std::uint8_t* fa = far.ptr<std::uint8_t>(y);
    float* l = lin.ptr<float>(y);
    float* ic = in_col.ptr<float>(y);
    float* r = ratio.ptr<float>(y);
    float* inn = in_n.ptr<float>(y);
    float* on = out_n.ptr<float>(y);
    for (int x = 0; x < box.width; ++x) {
      const bool is_in = in[x] != 0, is_out = fa[x] == 0;
      inn[x] = is_in ? 1.0f : 0.0f;
      on[x] = is_out ? 1.0f : 0.0f;
      for (int c = 0; c < 3; ++c) {
        const float v = lut[p[3 * x + c]];
        l[3 * x + c] = v;
        ic[3 * x + c] = is_in ? v : 0.0f;
        r[3 * x + c] = is_out && b[3 * x + c] > 1e-4f ? v / b[3 * x + c] : 0.0f;
      }
    }
  }
  // F from the nearest interior pixels (3x3, else 5x5: the shading changes towards a limb's
  // edge, so far interior pixels are brighter or darker than the edge's own colour); the shadow
  // scale from the 7x7 neighbourhood's pure-background pixels.
  cv::Mat in_col3, in_n3;
  cv::boxFilter(in_col, in_col3, -1, {3, 3}, {-1, -1}, false, cv::BORDER_CONSTANT);
  cv::boxFilter(in_n, in_n3, -1, {3, 3}, {-1, -1}, false, cv::BORDER_CONSTANT);
  cv::boxFilter(in_col, in_col, -1, {5, 5}, {-1, -1}, false, cv::BORDER_CONSTANT);
  cv::boxFilter(in_n, in_n, -1, {5, 5}, {-1, -1}, false, cv::BORDER_CONSTANT);
  for (int y = 0; y < box.height; ++y) {
    const float* n3 = in_n3.ptr<float>(y);
    const float* c3 = in_col3.ptr<float>(y);
    float* n5 = in_n.ptr<float>(y);
    float* c5 = in_col.ptr<float>(y);
    for (int x = 0; x < box.width; ++x) {
      if (n3[x] < 0.5f) continue;
      n5[x] = n3[x];
      for (int c = 0; c < 3; ++c) c5[3 * x + c] = c3[3 * x + c];
    }
  }
  const cv::Size win(kWindow, kWindow);
  cv::boxFilter(ratio, ratio, -1, win, {-1, -1}, false, cv::BORDER_CONSTANT);
  cv::boxFilter(out_n, out_n, -1, win, {-1, -1}, false, cv::BORDER_CONSTANT);

  const float threshold = static_cast<float>(o.matting_threshold);
  // F and B must differ by this many noise deviations along F - B, else alpha is mostly noise.
  constexpr float kMinContrast = 3.0f;
  for (int y = 0; y < box.height; ++y) {
    const std::uint8_t* ne = near.ptr<std::uint8_t>(y);
    const std::uint8_t* in = interior.ptr<std::uint8_t>(y);
    const float* l = lin.ptr<float>(y);
    const float* b = model.mean_linear().ptr<float>(y + box.y) + 3 * box.x;
    const float* sd = model.sigma_linear().ptr<float>(y + box.y) + 3 * box.x;
    const float* ic = in_col.ptr<float>(y);
    const float* r = ratio.ptr<float>(y);
    const float* inn = in_n.ptr<float>(y);
    const float* on = out_n.ptr<float>(y);
    std::uint8_t* q = mask.ptr<std::uint8_t>(y + box.y) + box.x;
    for (int x = 0; x < box.width; ++x) {
      if (!ne[x] || in[x] || inn[x] < 0.5f) continue;  // not in the band, or no interior near
      float ib = 0, ff = 0, noise = 0;
      for (int c = 0; c < 3; ++c) {
        const float f = ic[3 * x + c] / inn[x];
        const float bg = b[3 * x + c] * (on[x] >= 0.5f ? r[3 * x + c] / on[x] : 1.0f);
        ib += (l[3 * x + c] - bg) * (f - bg);
        ff += (f - bg) * (f - bg);
        noise += (f - bg) * (f - bg) * sd[3 * x + c] * sd[3 * x + c];
      }
      // The noise of I projected on F - B has variance noise / ff; contrast is |F - B|.
      if (ff * ff < kMinContrast * kMinContrast * noise) continue;
      q[x] = ib >= threshold * ff ? 255 : 0;
    }
  }
}

BitMask extract(const BackgroundModel& model, const cv::Mat& rgb, const Options& options) {
  cv::Mat raw = model.classify(rgb, options);
  clean_up(raw, options);
  if (options.boundary_matting) refine_boundary(raw, rgb, model, options);
  auto mask = BitMask::from_mat(raw);
  return std::move(*mask);  // a CV_8UC1 of a frame's size always converts
}

double iou(const BitMask& a, const BitMask& b) {
  const std::size_t both = and_count(a, b);
  const std::size_t either = both + xor_count(a, b);
  return either == 0 ? 1.0 : static_cast<double>(both) / static_cast<double>(either);
}

Result<std::vector<cv::Mat>> read_session_background(const Session& session,
                                                     const std::string& camera_id,
                                                     const std::array<double, 3>* gains) {
  std::optional<std::array<std::array<std::uint8_t, 256>, 3>> tables;
  if (gains) tables = gain_tables(*gains);
  auto bg_log = session.open_log(camera_id, LogKind::kBackground);
  if (!bg_log.ok()) {
    return bg_log.error().with_context(fmt::format(
        "camera '{}': no background frames (the background model needs SESSION/background/{}.frames)",
        camera_id, camera_id));
  }
  std::vector<cv::Mat> bg;
  for (std::size_t i = 0; i < (*bg_log)->frame_count(); ++i) {
    auto f = read_rgb(**bg_log, i, tables ? &*tables : nullptr);
    if (!f.ok()) return f.error();
    bg.push_back(std::move(*f));
  }
  if (bg.empty()) {
    return make_error(ErrorCode::kInvalidArgument,
                      "camera '{}': {} holds no intact frames: the background model needs at "
                      "least one", camera_id, (*bg_log)->path().string());
  }
  return bg;
}

namespace {

Result<BackgroundModel> fit_background_frames(std::span<const cv::Mat> frames,
                                              const std::string& camera_id, double min_sigma_dn) {
  auto model = BackgroundModel::fit(frames, min_sigma_dn);
  if (!model.ok()) return model.error().with_context("camera '" + camera_id + "'");
  return model;
}

}  // namespace

Result<BackgroundModel> fit_session_background(const Session& session, const std::string& camera_id,
                                               const std::array<double, 3>* gains,
                                               double min_sigma_dn) {
  FVV_ASSIGN_OR_RETURN(std::vector<cv::Mat> bg, read_session_background(session, camera_id, gains));
  return fit_background_frames(bg, camera_id, min_sigma_dn);
}

namespace {

struct CameraJob {
  const Session* session = nullptr;
  const SessionOptions* options = nullptr;
  std::string camera_id;
  std::array<double, 3> gains{1, 1, 1};
  bool have_gains = false;
};

Result<CameraResult> run_camera(const CameraJob& job, std::atomic<std::size_t>& done,
                                std::size_t total, std::mutex& progress_mutex) {
  namespace fs = std::filesystem;
  const Session& session = *job.session;
  const SessionOptions& so = *job.options;
  const auto tables = gain_tables(job.gains);
  const auto* t = job.have_gains ? &tables : nullptr;

  // Read once: the model is fitted to these frames, and MOG2 learns from the same ones.
  auto bg = read_session_background(session, job.camera_id, job.have_gains ? &job.gains : nullptr);
  if (!bg.ok()) return bg.error();
  auto model = fit_background_frames(*bg, job.camera_id, so.options.min_sigma_dn);
  if (!model.ok()) return model.error();

  auto take = session.open_log(job.camera_id, LogKind::kTake);
  if (!take.ok()) return take.error().with_context("camera '" + job.camera_id + "'");
  if ((*take)->header().width != model->width() || (*take)->header().height != model->height()) {
    return make_error(ErrorCode::kInvalidArgument, "camera '{}': background frames are {}x{}, "
                      "the take is {}x{}", job.camera_id, model->width(), model->height(),
                      (*take)->header().width, (*take)->header().height);
  }

  auto truth_log = open_true_masks_if_any(session, job.camera_id);
  if (!truth_log.ok()) return truth_log.error();
  const std::unique_ptr<FrameLogReader>& truth = *truth_log;

  cv::Ptr<cv::BackgroundSubtractorMOG2> mog2;
  if (so.mog2_baseline) {
    mog2 = cv::createBackgroundSubtractorMOG2(500, 16, true);
    cv::Mat fg;
    // A few passes over the empty studio, so that the mixture has seen every frame's noise.
    for (int pass = 0; pass < 10; ++pass) {
      for (const cv::Mat& f : *bg) mog2->apply(f, fg, -1);
    }
  }
  std::vector<cv::Mat>().swap(*bg);  // not needed past here (a take can be long, frames big)

  std::unique_ptr<FrameLogWriter> writer;
  fs::path final_path, temp_path;
  if (so.write) {
    auto header = session.log_header(job.camera_id, LogKind::kSilhouettes);
    if (!header.ok()) return header.error();
    auto p = session.log_path(job.camera_id, LogKind::kSilhouettes);
    if (!p.ok()) return p.error();
    final_path = *p;
    temp_path = final_path;
    temp_path += ".partial";
    std::error_code ec;
    fs::create_directories(final_path.parent_path(), ec);
    FrameLogWriterOptions wo;
    wo.overwrite = true;
    wo.buffer_bytes = 1 << 20;
    auto w = FrameLogWriter::create(temp_path, *header, wo);
    if (!w.ok()) return w.error();
    writer = std::move(*w);
  }

  CameraResult result;
  result.camera_id = job.camera_id;
  TruthComparison cmp, cmp_mog2;
  double fg_sum = 0;
  for (std::size_t i = 0; i < (*take)->frame_count(); ++i) {
    auto rgb = read_rgb(**take, i, t);
    if (!rgb.ok()) return rgb.error();
    BitMask mask = extract(*model, *rgb, so.options);
    const FrameRecordMeta& meta = (*take)->meta(i);
    if (writer) {
      if (auto st = writer->append(meta, mask); !st.ok()) return st.error();
    }
    fg_sum += static_cast<double>(mask.count()) / (static_cast<double>(mask.width()) * mask.height());
    std::optional<BitMask> true_mask;
    if (truth) {
      if (auto k = truth->find_by_trigger(meta.trigger_index)) {
        auto tm = truth->read_mask(*k);
        if (!tm.ok()) return tm.error();
        add(cmp, mask, *tm);
        true_mask = std::move(*tm);
      }
    }
    if (mog2) {
      cv::Mat fg;
      mog2->apply(*rgb, fg, 0);
      cv::Mat bin = fg > 200;  // 255 foreground, 127 shadow, 0 background
      clean_up(bin, so.options);
      if (true_mask) add(cmp_mog2, *BitMask::from_mat(bin), *true_mask);
    }
    ++result.frames;
    const std::size_t d = ++done;
    if (so.progress) {
      std::lock_guard lock(progress_mutex);
      so.progress(d, total);
    }
  }
  if (writer) {
    if (auto st = writer->close(); !st.ok()) return st.error();
    std::error_code ec;
    fs::rename(temp_path, final_path, ec);
    if (ec) {
      return make_error(ErrorCode::kIo, "{}: cannot rename to {}: {}", temp_path.string(),
                        final_path.string(), ec.message());
    }
  }
  result.foreground_fraction = result.frames ? fg_sum / static_cast<double>(result.frames) : 0;
  if (cmp.frames) {
    finish(cmp);
    result.truth = cmp;
  }
  if (cmp_mog2.frames) {
    finish(cmp_mog2);
    result.truth_mog2 = cmp_mog2;
  }
  return result;
}

}  // namespace

Result<SessionResult> extract_session(const Session& session, const SessionOptions& options) {
  if (auto st = options.options.check(); !st.ok()) return st.error();
  const auto start = std::chrono::steady_clock::now();
  const SessionInfo& info = session.info();
  if (info.cameras.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "{}: the session has no cameras",
                      session.session_json_path().string());
  }
  std::optional<CameraRig> rig;
  if (options.options.apply_color_gains && std::filesystem::exists(session.calibration_json_path())) {
    auto r = read_calibration(session.calibration_json_path());
    if (!r.ok()) return r.error();
    rig = std::move(*r);
  }
  std::vector<CameraJob> jobs;
  std::size_t total = 0;
  for (const auto& cam : info.cameras) {
    CameraJob job{&session, &options, cam.id, {1, 1, 1}, false};
    if (rig) {
      if (const Camera* c = rig->find(cam.id)) {
        job.gains = {c->color_gains()[0], c->color_gains()[1], c->color_gains()[2]};
        job.have_gains = true;
      }
    }
    jobs.push_back(job);
    auto take = session.open_log(cam.id, LogKind::kTake, {.verify_payloads = false});
    if (!take.ok()) return take.error().with_context("camera '" + cam.id + "'");
    total += (*take)->frame_count();
  }

  std::vector<std::optional<Result<CameraResult>>> results(jobs.size());
  std::atomic<std::size_t> next{0}, done{0};
  std::mutex progress_mutex;
  unsigned threads = options.threads > 0 ? static_cast<unsigned>(options.threads)
                                         : std::max(1u, std::thread::hardware_concurrency());
  threads = std::min<unsigned>(threads, static_cast<unsigned>(jobs.size()));
  auto worker = [&] {
    for (std::size_t j; (j = next++) < jobs.size();) {
      results[j] = run_camera(jobs[j], done, total, progress_mutex);
    }
  };
  std::vector<std::thread> pool;
  for (unsigned i = 1; i < threads; ++i) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();

  // A camera that failed keeps no log of an earlier run beside the others' new ones.
  for (std::size_t j = 0; j < jobs.size(); ++j) {
    if (results[j]->ok() || !options.write) continue;
    if (auto p = session.log_path(jobs[j].camera_id, LogKind::kSilhouettes); p.ok()) {
      std::error_code ec;
      std::filesystem::remove(*p, ec);
      std::filesystem::remove(p->string() + ".partial", ec);
    }
  }
  SessionResult out;
  for (auto& r : results) {
    if (!r->ok()) return r->error();
    out.frames += (*r)->frames;
    out.cameras.push_back(std::move(**r));
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
}

Result<cv::Mat> contact_sheet(const Session& session, int frames) {
  namespace fs = std::filesystem;
  const auto& cams = session.info().cameras;
  if (cams.empty() || frames < 1) {
    return make_error(ErrorCode::kInvalidArgument, "contact sheet: nothing to show");
  }
  std::vector<cv::Mat> rows;
  for (const auto& cam : cams) {
    auto take = session.open_log(cam.id, LogKind::kTake);
    if (!take.ok()) return take.error();
    auto sil = session.open_log(cam.id, LogKind::kSilhouettes);
    if (!sil.ok()) return sil.error();
    auto truth_log = open_true_masks_if_any(session, cam.id);
    if (!truth_log.ok()) return truth_log.error();
    const std::unique_ptr<FrameLogReader>& truth = *truth_log;
    std::vector<cv::Mat> tiles;
    const std::size_t n = (*sil)->frame_count();
    for (int k = 0; k < frames && n > 0; ++k) {
      const std::size_t i = std::min(n - 1, (n * (2 * k + 1)) / (2 * frames));
      const FrameRecordMeta& meta = (*sil)->meta(i);
      auto ti = (*take)->find_by_trigger(meta.trigger_index);
      if (!ti) continue;
      auto image = (*take)->read(*ti);
      if (!image.ok()) return image.error();
      auto rgb = to_rgb(*image);
      if (!rgb.ok()) return rgb.error();
      cv::Mat bgr;
      cv::cvtColor(*rgb, bgr, cv::COLOR_RGB2BGR);
      auto mask = (*sil)->read_mask(i);
      if (!mask.ok()) return mask.error();
      cv::Mat m = mask->to_mat();
      if (truth) {
        if (auto k2 = truth->find_by_trigger(meta.trigger_index)) {
          if (auto tm = truth->read_mask(*k2); tm.ok()) {
            cv::Mat t = tm->to_mat();
            bgr.setTo(cv::Scalar(255, 80, 0), t & ~m);  // missed: blue
            bgr.setTo(cv::Scalar(0, 0, 255), m & ~t);   // false detection: red
          }
        }
      }
      std::vector<std::vector<cv::Point>> contours;
      cv::findContours(m, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
      cv::drawContours(bgr, contours, -1, {0, 255, 0}, 1);
      cv::putText(bgr, fmt::format("{} trigger {}", cam.id, meta.trigger_index), {4, 14},
                  cv::FONT_HERSHEY_SIMPLEX, 0.4, {255, 255, 255}, 1, cv::LINE_AA);
      tiles.push_back(bgr);
    }
    if (tiles.empty()) continue;
    cv::Mat row;
    cv::hconcat(tiles, row);
    if (!rows.empty() && row.cols != rows[0].cols) cv::resize(row, row, {rows[0].cols, row.rows});
    rows.push_back(row);
  }
  if (rows.empty()) {
    return make_error(ErrorCode::kNotFound, "contact sheet: no silhouettes with take frames");
  }
  cv::Mat sheet;
  cv::vconcat(rows, sheet);
  return sheet;
}

}  // namespace fvv::silhouettes
