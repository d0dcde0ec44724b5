// fvv export SESSION --camera ID --format png|ppm|mkv --out DIR: one picture file per frame of a
// camera's frame log, named by frame number, or one lossless video.
#include <fmt/format.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <system_error>
#include <vector>
#include <sys/wait.h>

#include "core/frame_log.h"
#include "core/image.h"
#include "core/session.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/subprocess.h"

namespace fvv::cli {
namespace {

namespace fs = std::filesystem;

struct ExportArgs {
  std::string session;
  std::string camera;
  std::string format;
  std::string out;
  std::string log = "take";
  std::uint64_t first = 0;
  std::int64_t count = -1;  // -1: to the end
  bool overwrite = false;   // png/ppm: into a folder that holds pictures already
};

// png: Bayer demosaiced to RGB, mono8 grey, rgb8 colour, masks 0/255 grey (8-bit PNG).
Status write_png(const fs::path& path, const FrameLogReader& log, std::size_t i) {
  cv::Mat out;
  if (log.header().format == FrameFormat::kMask1) {
    FVV_ASSIGN_OR_RETURN(const BitMask mask, log.read_mask(i));
    out = mask.to_mat();
  } else {
    FVV_ASSIGN_OR_RETURN(Image image, log.read(i));
    if (is_bayer(image.format)) {
      FVV_ASSIGN_OR_RETURN(image, demosaic(image));
    }
    if (image.format == PixelFormat::kRgb8) {
      cv::cvtColor(as_mat(image), out, cv::COLOR_RGB2BGR);  // imwrite wants B, G, R
    } else {
      out = as_mat(image).clone();
    }
  }
  return write_picture(path, out);
}

// ppm: the stored bytes as binary Netpbm, nothing converted: rgb8 as P6 (.ppm); mono8 and the
// Bayer mosaics as P5 (.pgm, one sample per pixel as the sensor gave it); masks as P5 0/255.
Status write_netpbm(const fs::path& path, const FrameLogReader& log, std::size_t i) {
  const FrameLogHeader& h = log.header();
  std::vector<std::uint8_t> bytes;
  if (h.format == FrameFormat::kMask1) {
    FVV_ASSIGN_OR_RETURN(const BitMask mask, log.read_mask(i));
    const cv::Mat m = mask.to_mat();
    bytes.assign(m.datastart, m.dataend);
  } else {
    FVV_TRY(log.read_bytes(i, &bytes));
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  const char* magic = h.format == FrameFormat::kRgb8 ? "P6" : "P5";
  out << magic << "\n" << h.width << " " << h.height << "\n255\n";
  out.write(reinterpret_cast<const char*>(bytes.data()),
            static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) return make_error(ErrorCode::kIo, "{}: cannot write the file", path.string());
  return {};
}

// mkv: every selected frame, lossless, into OUT/<camera>-<log>.mkv through the `ffmpeg` program
// (FFV1 level 3, the stored samples unchanged: rgb8 as rgb24, mono8, raw Bayer mosaics and masks
// as 8-bit grey), at the camera's frame rate, plus OUT/<camera>-<log>.csv with each frame's
// number, trigger index and timestamps (the container keeps none of them).
Status write_mkv(const fs::path& out, const std::string& stem, const FrameLogReader& log,
                 const std::vector<std::size_t>& selected, double fps, bool progress) {
  const FrameLogHeader& h = log.header();
  const fs::path mkv = out / (stem + ".mkv"), csv = out / (stem + ".csv");
  const char* pix = h.format == FrameFormat::kRgb8 ? "rgb24" : "gray";
  FVV_ASSIGN_OR_RETURN(
      auto ffmpeg,
      start_ffmpeg(pix, h.width, h.height, fps > 0 ? fps : 25.0,
                   {"-c:v", "ffv1", "-level", "3", "-g", "1", "-metadata:s:v:0",
                    fmt::format("fvv_format={}", to_string(h.format)), mkv.string()},
                   "--format mkv"));
  std::ofstream table(csv, std::ios::trunc);
  table << "frame,trigger,device_timestamp_ns,host_monotonic_ns,host_realtime_ns,exposure_us,gain_db\n";
  std::vector<std::uint8_t> bytes;
  Status failure;
  for (std::size_t k = 0; k < selected.size() && failure.ok(); ++k) {
    const std::size_t i = selected[k];
    if (h.format == FrameFormat::kMask1) {
      auto mask = log.read_mask(i);
      if (!mask.ok()) {
        failure = mask.error();
        break;
      }
      const cv::Mat m = mask->to_mat();
      bytes.assign(m.datastart, m.dataend);
    } else if (auto st = log.read_bytes(i, &bytes); !st.ok()) {
      failure = st;
      break;
    }
    if (auto st = ffmpeg->write(bytes.data(), bytes.size()); !st.ok()) failure = st;
    const FrameRecordMeta& m = log.meta(i);
    table << log.info(i).frame_number << ',' << m.trigger_index << ',' << m.device_timestamp_ns
          << ',' << m.host_monotonic_ns << ',' << m.host_realtime_ns << ',' << m.exposure_us << ','
          << m.gain_db << '\n';
    if (progress) {
      fmt::print(stderr, "\rencoding {}: {}/{} frames", mkv.filename().string(), k + 1, selected.size());
      std::fflush(stderr);
    }
  }
  if (progress) std::fputc('\n', stderr);
  const int rc = ffmpeg->finish();
  if (!failure.ok()) {
    return make_error(failure.error().code, "{} (exit status {}) writing {}", failure.error().message, rc,
                      mkv.string());
  }
  if (rc != 0) {
    return make_error(ErrorCode::kUnsupported, "ffmpeg failed (exit status {}) writing {}", rc, mkv.string());
  }
  table.close();
  if (!table) return make_error(ErrorCode::kIo, "{}: cannot write the table", csv.string());
  return {};
}

Status prepare_folder(const fs::path& dir) {
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_directory(dir, ec)) {
    return make_error(ErrorCode::kInvalidArgument, "--out {}: exists and is not a folder",
                      dir.string());
  }
  fs::create_directories(dir, ec);
  if (ec) {
    return make_error(ErrorCode::kIo, "--out {}: cannot create the folder: {}", dir.string(),
                      ec.message());
  }
  if (::access(dir.c_str(), W_OK | X_OK) != 0) {
    return make_error(ErrorCode::kIo, "--out {}: the folder is not writable: {}; choose another",
                      dir.string(), std::strerror(errno));
  }
  return {};
}

// Pictures are named by frame number alone (000042.png): a folder that already holds such
// pictures (another camera's, another log's, an earlier export's) is refused unless --overwrite
// says so. A script exporting every camera into one --out kept the last camera's frames only,
// over the others', without a word.
Status check_picture_folder(const fs::path& dir, bool overwrite) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (is_numbered_picture(name, {".png", ".ppm", ".pgm"})) {
      if (overwrite) return {};
      return make_error(ErrorCode::kInvalidArgument,
                        "--out {}: holds pictures already ({}, ...): they would be mixed with or "
                        "replaced by these (pictures are named by frame number alone): name a new "
                        "folder per camera and log, or pass --overwrite",
                        dir.string(), name);
    }
  }
  return {};
}

// `--log`'s choices: every log kind's name.
std::vector<std::string> log_kind_names() {
  std::vector<std::string> names;
  for (LogKind k : kLogKinds) names.emplace_back(to_string(k));
  return names;
}

int run_export(const ExportArgs& args) {
  auto session = Session::open(args.session);
  if (!session.ok()) return report_error(session.error());
  auto kind = parse_log_kind(args.log);
  if (!kind.ok()) return report_error(kind.error().with_context("--log"));
  if (session->info().find_camera(args.camera) == nullptr) {
    return report_error(make_error(ErrorCode::kInvalidArgument,
                                   "--camera {}: no such camera in {} (cameras: {})", args.camera,
                                   args.session, session->info().camera_ids()));
  }
  auto log = session->open_log(args.camera, *kind);
  if (!log.ok()) return report_error(log.error());
  const FrameLogReader& r = **log;
  if (const std::size_t bad = r.report().bad_records.size(); bad > 0) {
    fmt::print(stderr, "fvv export: warning: {} damaged record{} in {}: skipped (those frames are missing "
               "from the export; `fvv inspect {}` names them)\n",
               bad, bad == 1 ? "" : "s", r.path().string(), args.session);
  }

  // Frames with frame number >= --first, at most --count of them.
  std::vector<std::size_t> selected;
  for (std::size_t i = 0; i < r.frame_count(); ++i) {
    if (r.info(i).frame_number < args.first) continue;
    if (args.count >= 0 && selected.size() >= static_cast<std::size_t>(args.count)) break;
    selected.push_back(i);
  }
  if (selected.empty()) {
    if (r.frame_count() == 0) {
      return report_error(
          make_error(ErrorCode::kNotFound, "{}: the log has no frames", r.path().string()));
    }
    return report_error(make_error(ErrorCode::kOutOfRange,
                                   "{}: no frames from --first {} on (frame numbers {}..{})",
                                   r.path().string(), args.first, r.info(0).frame_number,
                                   r.info(r.frame_count() - 1).frame_number));
  }
  if (auto st = prepare_folder(args.out); !st.ok()) return report_error(st.error());

  if (args.format == "mkv") {
    const std::string stem = args.camera + "-" + args.log;
    const auto* cam = session->info().find_camera(args.camera);
    if (auto st = write_mkv(args.out, stem, r, selected, cam->fps, ::isatty(STDERR_FILENO) == 1); !st.ok()) {
      return report_error(st.error());
    }
    fmt::print(stderr, "wrote {} frame{} of camera {} ({} log) to {}/{}.mkv (FFV1, lossless) and {}.csv\n",
               selected.size(), selected.size() == 1 ? "" : "s", args.camera, args.log, args.out, stem, stem);
    return 0;
  }
  if (auto st = check_picture_folder(args.out, args.overwrite); !st.ok()) return report_error(st.error());
  const bool png = args.format == "png";
  const char* extension =
      png ? ".png" : (r.header().format == FrameFormat::kRgb8 ? ".ppm" : ".pgm");
  const bool progress = ::isatty(STDERR_FILENO) == 1;
  auto last_print = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  for (std::size_t k = 0; k < selected.size(); ++k) {
    const std::size_t i = selected[k];
    const fs::path file =
        fs::path(args.out) / fmt::format("{:06d}{}", r.info(i).frame_number, extension);
    const Status st = png ? write_png(file, r, i) : write_netpbm(file, r, i);
    if (!st.ok()) {
      if (progress) std::fputc('\n', stderr);
      return report_error(st.error());
    }
    const auto now = std::chrono::steady_clock::now();
    if (progress &&
        (now - last_print > std::chrono::milliseconds(100) || k + 1 == selected.size())) {
      fmt::print(stderr, "\rexporting {} {}: {}/{} frames", args.camera, args.log, k + 1,
                 selected.size());
      std::fflush(stderr);
      last_print = now;
    }
  }
  if (progress) std::fputc('\n', stderr);
  fmt::print(stderr, "wrote {} frame{} of camera {} ({} log) to {}: {:06d}{} .. {:06d}{}\n",
             selected.size(), selected.size() == 1 ? "" : "s", args.camera, args.log, args.out,
             r.info(selected.front()).frame_number, extension, r.info(selected.back()).frame_number,
             extension);
  return 0;
}

void add_export_command(CLI::App& app, int* exit_code) {
  auto args = std::make_shared<ExportArgs>();
  CLI::App* exp = app.add_subcommand(
      "export",
      "Write a camera's frames as pictures named by frame number (000042.png). png: Bayer "
      "demosaiced to RGB, mono8 grey, masks 0/255. ppm: the stored samples as binary Netpbm, "
      "nothing converted (rgb8 as .ppm, mono8 and raw Bayer mosaics as .pgm). mkv: one lossless "
      "FFV1 video of the stored samples through ffmpeg, with a .csv of each frame's trigger "
      "index and timestamps");
  exp->add_option("SESSION", args->session, "The session folder")->required();
  exp->add_option("--camera", args->camera, "Camera id (as in session.json)")->required();
  exp->add_option("--format", args->format, "png, ppm or mkv")
      ->required()
      ->check(CLI::IsMember({"png", "ppm", "mkv"}));
  exp->add_option("--out", args->out, "Output folder (created if missing)")->required();
  exp->add_flag("--overwrite", args->overwrite,
                "png/ppm: write into a folder that holds pictures already (same-numbered ones are "
                "replaced, the others stay)");
  exp->add_option("--first", args->first, "First frame number to export (default 0)")
      ->check(kNonNegative);
  exp->add_option("--count", args->count, "How many frames (default: all from --first on)")
      ->check(kPositive);
  exp->add_option("--log", args->log,
                  "Which log: take (default), background, calibration, silhouettes or "
                  "truth-masks (a simulated session's true masks)")
      ->check(CLI::IsMember(log_kind_names()));
  exp->callback([args, exit_code] { *exit_code = run_export(*args); });
}

}  // namespace
FVV_REGISTER_COMMAND(121, add_export_command);
}  // namespace fvv::cli
