// fvv demo: the main job on its embedded default, no hardware and no data files needed. The
// whole flow on the simulated studio:
//   1. the simulated studio renders a take of the built-in motion (8 cameras, 320x240, 15 fps);
//   2. four capture daemons (fvv-captured, two sim cameras each, one sim trigger schedule) play
//      it back live, and the rig coordinator records it on all four and collects one session;
//   3. the studio's background and calibration recordings are added to it (a studio records
//      them as takes of their own), and the simulator's ground truth beside them;
//   4. calibrate rig -> silhouettes -> track -> texture, each the `fvv` subcommand a user runs;
//   5. an orbit fly-through MP4, a contact sheet of input views beside novel views, an animated
//      glTF of the tracked model, and the quality numbers against the truth.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/calibration_io.h"
#include "core/frame_log.h"
#include "core/image.h"
#include "core/session.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/subprocess.h"
#include "viewer/fv_renderer.h"

namespace fvv::cli {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

struct DemoOptions {
  std::string out = "fvv-demo";
  int frames = 45;  // take frames after the initialization pose
  std::string size = "960x540";
  bool json = false;
};

constexpr int kHosts = 4;
constexpr double kFps = 15;

// A free TCP port on 127.0.0.1 (the kernel's choice), for a daemon's API.
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(a);
  int port = -1;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0) {
    port = ntohs(a.sin_port);
  }
  ::close(fd);
  return port;
}

// fvv-captured beside this executable (installed), in the build tree, or on PATH.
std::string find_captured() {
  const fs::path self = self_executable().parent_path();
  for (const fs::path& p : {self / "fvv-captured", self / ".." / "daemon" / "fvv-captured"}) {
    if (fs::exists(p)) return p.lexically_normal().string();
  }
  return "fvv-captured";
}

Status write_text(const fs::path& path, const std::string& text) {
  std::ofstream f(path);
  f << text;
  if (!f) return make_error(ErrorCode::kIo, "{}: cannot write", path.string());
  return {};
}

Result<json> read_json_file(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  json j = json::parse(ss.str(), nullptr, false);
  if (j.is_discarded()) return make_error(ErrorCode::kParse, "{}: not JSON", path.string());
  return j;
}

// One step of the flow: `fvv ARGS... --json`, its report parsed, its log kept.
class Steps {
 public:
  explicit Steps(fs::path logs) : logs_(std::move(logs)) {}
  Result<json> fvv(const std::string& name, std::vector<std::string> args) {
    args.insert(args.begin(), self_executable().string());
    args.push_back("--json");
    const auto t0 = std::chrono::steady_clock::now();
    std::fprintf(stderr, "  %-34s", (name + " ...").c_str());
    std::fflush(stderr);
    std::string slug;
    for (char c : name) {
      if (std::isalnum(static_cast<unsigned char>(c))) slug += c;
      else if (!slug.empty() && slug.back() != '-') slug += '-';
    }
    const fs::path log = logs_ / (slug + ".log"), out = logs_ / (slug + ".json");
    const int rc = run(args, SpawnOptions::logged(log.string(), out.string()));
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    seconds[name] = s;
    if (rc != 0) {
      std::fprintf(stderr, " FAILED (exit %d)\n", rc);
      return make_error(ErrorCode::kInternal, "fvv demo: step '{}' failed (exit {}); its log: {}",
                        name, rc, log.string());
    }
    std::fprintf(stderr, " %6.1f s\n", s);
    auto j = read_json_file(out);
    if (!j.ok()) return j.error().with_context("fvv demo: step " + name);
    return j;
  }
  json seconds = json::object();

 private:
  fs::path logs_;
};

// Rewrites a frame log with each frame's trigger index set to its frame number: the simulator's
// truth for the take counts pulses from the start of its own recording (background, calibration,
// take), the rig's take from its first pulse, and frame k of the take is pulse k.
Status reindex_log(const fs::path& src, const fs::path& dst) {
  FVV_ASSIGN_OR_RETURN(auto in, FrameLogReader::open(src));
  FrameLogWriterOptions wo;
  wo.overwrite = true;
  wo.buffer_bytes = 1 << 20;
  FrameLogHeader h = in->header();
  FVV_ASSIGN_OR_RETURN(auto out, FrameLogWriter::create(dst, h, wo));
  std::vector<std::uint8_t> bytes;
  for (std::size_t i = 0; i < in->frame_count(); ++i) {
    FVV_TRY(in->read_bytes(i, &bytes));
    FrameRecordMeta m = in->meta(i);
    m.trigger_index = in->info(i).frame_number;
    FVV_TRY(out->append(m, bytes));
  }
  return out->close();
}

Status add_studio_recordings(const fs::path& studio, const fs::path& take) {
  std::error_code ec;
  for (const char* sub : {"background", "calibration"}) {
    fs::copy(studio / sub, take / sub, fs::copy_options::recursive | fs::copy_options::overwrite_existing, ec);
    if (ec) return make_error(ErrorCode::kIo, "copy {}: {}", (studio / sub).string(), ec.message());
  }
  fs::create_directories(take / "truth" / "masks", ec);
  for (const char* f : {"actor.json", "calibration_targets.json"}) {
    fs::copy_file(studio / "truth" / f, take / "truth" / f, fs::copy_options::overwrite_existing, ec);
    if (ec) return make_error(ErrorCode::kIo, "copy truth/{}: {}", f, ec.message());
  }
  // The true cameras go to truth/: calibration.json is what `fvv calibrate rig` finds.
  fs::copy_file(studio / "calibration.json", take / "truth" / "calibration.json",
                fs::copy_options::overwrite_existing, ec);
  if (ec) return make_error(ErrorCode::kIo, "copy calibration.json: {}", ec.message());
  for (const auto& e : fs::directory_iterator(studio / "truth" / "masks")) {
    FVV_TRY(reindex_log(e.path(), take / "truth" / "masks" / e.path().filename()));
  }
  std::ifstream in(studio / "truth" / "poses.jsonl");
  std::ofstream out(take / "truth" / "poses.jsonl");
  for (std::string line; std::getline(in, line);) {
    if (line.empty()) continue;
    json j = json::parse(line, nullptr, false);
    if (j.is_discarded()) return make_error(ErrorCode::kParse, "truth/poses.jsonl: bad line");
    j["trigger"] = j["frame"];
    out << j.dump() << "\n";
  }
  return {};
}

// Camera centre and rotation errors of a calibration against the truth (mm, degrees).
std::pair<double, double> calibration_error(const CameraRig& got, const CameraRig& truth) {
  double centre = 0, angle = 0;
  for (const Camera& t : truth.cameras) {
    const Camera* g = got.find(t.id());
    if (!g) continue;
    centre = std::max(centre, 1000 * (g->center() - t.center()).norm());
    const Eigen::Matrix3d d = g->rotation() * t.rotation().transpose();
    angle = std::max(angle, std::acos(std::clamp((d.trace() - 1) / 2, -1.0, 1.0)) * 180 / M_PI);
  }
  return {centre, angle};
}

// Input views (four real cameras) above novel views from between them, at one frame.
Status novel_view_sheet(const fs::path& take, const fs::path& png) {
  FVV_ASSIGN_OR_RETURN(auto r, viewer::FreeViewpointRenderer::open(take / "texture"));
  FVV_ASSIGN_OR_RETURN(Session session, Session::open(take));
  const int k = r->frame_count() * 2 / 3;
  FVV_TRY(r->set_frame(k));
  const auto trigger = r->package().frames[static_cast<std::size_t>(k)].trigger;
  const Eigen::Vector3d root = r->root();
  const Eigen::Vector3d target(root.x(), root.y(), 0.95);
  std::vector<cv::Mat> top, bottom;
  const auto& cams = r->cameras().cameras;
  for (std::size_t i = 0; i + 1 < cams.size() && top.size() < 4; i += 2) {
    FVV_ASSIGN_OR_RETURN(auto log, session.open_log(cams[i].id()));
    auto fi = log->find_by_trigger(trigger);
    if (!fi) return make_error(ErrorCode::kNotFound, "{}: no frame for trigger {}", cams[i].id(), trigger);
    FVV_ASSIGN_OR_RETURN(Image img, log->read(*fi));
    cv::Mat bgr;
    cv::cvtColor(as_mat(img), bgr, cv::COLOR_RGB2BGR);
    cv::resize(bgr, bgr, {480, 360}, 0, 0, cv::INTER_LINEAR);
    cv::putText(bgr, "input " + cams[i].id(), {8, 22}, cv::FONT_HERSHEY_SIMPLEX, 0.6, {255, 255, 255}, 1, cv::LINE_AA);
    top.push_back(bgr);
    // A novel viewpoint halfway (in angle) between this camera and the next, no camera's view.
    const Eigen::Vector3d a = cams[i].center() - target, b = cams[i + 1].center() - target;
    const double ang = 0.5 * (std::atan2(a.y(), a.x()) + std::atan2(b.y(), b.x())) +
                       (std::abs(std::atan2(a.y(), a.x()) - std::atan2(b.y(), b.x())) > M_PI ? M_PI : 0);
    const double radius = 0.5 * (a.head<2>().norm() + b.head<2>().norm());
    const Eigen::Vector3d eye(target.x() + radius * std::cos(ang), target.y() + radius * std::sin(ang), 1.4);
    FVV_ASSIGN_OR_RETURN(Camera view, viewer::look_at("novel", 480, 360, 42, eye, target));
    FVV_ASSIGN_OR_RETURN(Image novel, r->render(view, {}));
    cv::Mat nb;
    cv::cvtColor(as_mat(novel), nb, cv::COLOR_RGB2BGR);
    cv::putText(nb, fmt::format("novel view between {} and {}", cams[i].id(), cams[i + 1].id()), {8, 22},
                cv::FONT_HERSHEY_SIMPLEX, 0.6, {255, 255, 255}, 1, cv::LINE_AA);
    bottom.push_back(nb.clone());
  }
  cv::Mat t, b, sheet;
  cv::hconcat(top, t);
  cv::hconcat(bottom, b);
  cv::vconcat(t, b, sheet);
  FVV_TRY(write_picture(png, sheet));
  return {};
}

// In a folder fvv demo made: the next demo may empty it.
constexpr const char* kDemoMarker = ".fvv-demo";

int run_demo(const DemoOptions& o) {
  const auto start = std::chrono::steady_clock::now();
  const fs::path out = fs::absolute(o.out);
  const fs::path studio = out / "studio", rig_dir = out / "rig", logs = out / "logs";
  const fs::path take = out / "take";
  std::error_code ec;
  // The fly-through's size is checked now, not after minutes of work at the render step.
  if (auto size = parse_render_size(o.size); !size.ok()) return report_error(size.error());
  // A demo folder is made again from scratch, but only one that a demo made (its marker file):
  // an --out that already holds a person's files is refused, never emptied.
  const fs::path marker = out / kDemoMarker;
  // (A demo folder from before the marker: its summary.json and logs/.)
  const bool older_demo = fs::exists(out / "summary.json", ec) && fs::is_directory(logs, ec);
  if (fs::exists(out, ec) && !fs::is_empty(out, ec) && !fs::exists(marker, ec) && !older_demo) {
    return report_error(make_error(ErrorCode::kInvalidArgument,
                                   "{} exists and holds files that fvv demo did not write (no {}); "
                                   "nothing was removed: give a new or empty --out",
                                   out.string(), kDemoMarker));
  }
  for (const fs::path& p : {studio, rig_dir, take, logs}) fs::remove_all(p, ec);
  fs::create_directories(logs, ec);
  if (ec) return report_error(make_error(ErrorCode::kIo, "{}: cannot create: {}", logs.string(), ec.message()));
  std::ofstream(marker) << "written by fvv demo: its folders here are removed by the next fvv demo --out\n";
  std::fprintf(stderr, "fvv demo: the whole flow on the simulated studio, in %s\n", out.c_str());
  Steps steps(logs);

  // 1. The studio.
  auto sim = steps.fvv("1 simulated studio", {"sim", "render", "--motion", "builtin", "--out",
                                              studio.string(), "--frames", std::to_string(o.frames)});
  if (!sim.ok()) return report_error(sim.error());

  // 2. Four capture daemons and the coordinator.
  auto studio_session = Session::open(studio);
  if (!studio_session.ok()) return report_error(studio_session.error());
  const auto& cams = studio_session->info().cameras;
  if (cams.size() != 2 * kHosts) {
    return report_error(make_error(ErrorCode::kInternal, "the studio has {} cameras, not {}", cams.size(), 2 * kHosts));
  }
  std::string rig_toml = "[rig]\nname = \"demo-rig\"\ntrigger_host = \"host0\"\nclock_offset_warn_ms = 5.0\n";
  std::vector<pid_t> daemons;
  auto stop_daemons = [&daemons] {
    for (pid_t p : daemons) ::kill(p, SIGTERM);
    for (pid_t p : daemons) wait_child(p);
    daemons.clear();
  };
  const std::string captured = find_captured();
  for (int h = 0; h < kHosts; ++h) {
    const int port = free_port();
    std::string cfg = fmt::format(
        "[daemon]\nname = \"host{}\"\nrecording_root = \"{}\"\n[api]\nbind = \"127.0.0.1\"\nport = {}\n"
        "[trigger]\nbackend = \"sim\"\nrole = \"generator\"\nrate_hz = {}\n"
        "[recording]\nbuffer_pool_mb = 32\no_direct = false\n",
        h, (rig_dir / fmt::format("host{}", h)).string(), port, kFps);
    for (int c = 2 * h; c < 2 * h + 2; ++c) {
      cfg += fmt::format("[[cameras]]\nid = \"{}\"\nbackend = \"sim\"\nsession = \"{}\"\npixel_format = \"rgb8\"\n"
                         "width = {}\nheight = {}\nfps = {}\nexposure_us = 5000\n",
                         cams[c].id, studio.string(), cams[c].width, cams[c].height, kFps);
    }
    const fs::path cfg_path = rig_dir / fmt::format("host{}.toml", h);
    fs::create_directories(rig_dir / fmt::format("host{}", h), ec);
    if (auto st = write_text(cfg_path, cfg); !st.ok()) return report_error(st.error());
    rig_toml += fmt::format("[[hosts]]\nname = \"host{}\"\naddress = \"127.0.0.1\"\nport = {}\ncameras = [\"{}\", \"{}\"]\n",
                            h, port, cams[2 * h].id, cams[2 * h + 1].id);
    const pid_t pid = spawn({captured, "--config", cfg_path.string()},
                            SpawnOptions::logged((logs / fmt::format("host{}.log", h)).string()));
    if (pid <= 0) {
      stop_daemons();
      return report_error(make_error(ErrorCode::kNotFound, "cannot start {} (build it, or put it on PATH)", captured));
    }
    daemons.push_back(pid);
  }
  const fs::path rig_file = rig_dir / "rig.toml";
  if (auto st = write_text(rig_file, rig_toml); !st.ok()) {
    stop_daemons();
    return report_error(st.error());
  }
  // Wait for every daemon's API.
  bool up = false;
  for (int i = 0; i < 50 && !up; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    up = run({self_executable().string(), "rig", "status", "--rig", rig_file.string()}, SpawnOptions::silent()) == 0;
  }
  if (!up) {
    stop_daemons();
    return report_error(make_error(ErrorCode::kInternal, "the capture daemons did not come up; logs in {}", logs.string()));
  }
  std::fprintf(stderr, "  %d capture daemons up (%s), 2 sim cameras each\n", kHosts, rig_file.c_str());
  // Record a little less than the rendered take, so that no camera loops back to its start.
  auto take_log = studio_session->open_log(cams[0].id, LogKind::kTake);
  if (!take_log.ok()) {
    stop_daemons();
    return report_error(take_log.error());
  }
  const double seconds = ((*take_log)->frame_count() - 2) / kFps;
  auto rec = steps.fvv("2 rig record", {"rig", "record", "--rig", rig_file.string(), "--session", "take",
                                        "--seconds", fmt::format("{:.3f}", seconds)});
  if (!rec.ok()) {
    stop_daemons();
    return report_error(rec.error());
  }
  auto col = steps.fvv("  rig collect", {"rig", "collect", "--rig", rig_file.string(), "--session", "take",
                                         "--out", out.string(), "--process", "none"});
  stop_daemons();
  if (!col.ok()) return report_error(col.error());
  if (auto st = add_studio_recordings(studio, take); !st.ok()) return report_error(st.error());

  // 3. The processor, stage by stage.
  auto cal = steps.fvv("3 calibrate rig", {"calibrate", "rig", take.string()});
  if (!cal.ok()) return report_error(cal.error());
  auto sil = steps.fvv("4 silhouettes", {"silhouettes", take.string()});
  if (!sil.ok()) return report_error(sil.error());
  auto trk = steps.fvv("5 track", {"track", take.string()});
  if (!trk.ok()) return report_error(trk.error());
  auto tex = steps.fvv("6 texture", {"texture", take.string()});
  if (!tex.ok()) return report_error(tex.error());
  const fs::path mp4 = out / "orbit.mp4";
  auto ren = steps.fvv("7 render orbit", {"render", take.string(), "--path", "orbit", "--out", mp4.string(),
                                          "--size", o.size});
  if (!ren.ok()) return report_error(ren.error());
  auto evt = steps.fvv("8 eval track", {"eval", "track", take.string()});
  if (!evt.ok()) return report_error(evt.error());
  auto evr = steps.fvv("  eval render", {"eval", "render", take.string(), "--leave-out", cams[3].id});
  if (!evr.ok()) return report_error(evr.error());
  const fs::path sheet = out / "contact_sheet.png";
  if (auto st = novel_view_sheet(take, sheet); !st.ok()) return report_error(st.error());
  const fs::path glb = out / "demo.glb";
  // The tracked motion with colours baked from the package (glTF holds one colour per vertex).
  if (run({self_executable().string(), "model", "export", "--package", (take / "texture").string(),
           "--gltf", glb.string()},
          SpawnOptions::logged((logs / "gltf.log").string())) != 0) {
    return report_error(make_error(ErrorCode::kInternal, "glTF export failed; log {}", (logs / "gltf.log").string()));
  }

  // The numbers.
  json doc;
  doc["out"] = out.string();
  auto got = read_calibration(take / "calibration.json");
  auto truth = read_calibration(take / "truth" / "calibration.json");
  if (got.ok() && truth.ok()) {
    const auto [c_mm, r_deg] = calibration_error(*got, *truth);
    doc["calibration"] = {{"max_camera_centre_error_mm", c_mm}, {"max_rotation_error_deg", r_deg},
                          {"report", *cal}};
  }
  doc["silhouettes_mean_iou"] = sil->value("mean_iou", 0.0);
  doc["tracking"] = (*evt)["all"];
  doc["texture_bytes_per_frame"] = (*tex)["bytes_per_frame"];
  doc["leave_one_out"] = {{"camera", cams[3].id}, {"results", (*evr)["results"]}};
  doc["render_frames_per_second"] = (*ren)["render_frames_per_second"];
  doc["seconds"] = steps.seconds;
  doc["total_seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  doc["files"] = {{"fly_through", mp4.string()}, {"contact_sheet", sheet.string()}, {"gltf", glb.string()},
                  {"session", take.string()}, {"logs", logs.string()},
                  {"calibration_check", (take / "calibration_check.png").string()}};
  if (auto st = write_text(out / "summary.json", doc.dump(2) + "\n"); !st.ok()) return report_error(st.error());

  std::fprintf(stderr, "\nfvv demo: done in %.0f s\n", doc["total_seconds"].get<double>());
  std::fprintf(stderr, "  fly-through:    %s\n  contact sheet:  %s (input views above novel views)\n"
               "  animated glTF:  %s\n  session:        %s\n  summary:        %s\n", mp4.c_str(),
               sheet.c_str(), glb.c_str(), take.c_str(), (out / "summary.json").c_str());
  if (doc.contains("calibration")) {
    std::fprintf(stderr, "  calibration:    camera centres within %.1f mm, rotations within %.3f deg of the truth "
                 "(the check picture: %s)\n",
                 doc["calibration"]["max_camera_centre_error_mm"].get<double>(),
                 doc["calibration"]["max_rotation_error_deg"].get<double>(),
                 (take / "calibration_check.png").c_str());
  }
  std::fprintf(stderr, "  silhouettes:    mean IoU %.3f against the true masks\n", doc["silhouettes_mean_iou"].get<double>());
  std::fprintf(stderr, "  tracking:       joint error mean %.1f mm, 95th percentile %.1f mm\n",
               doc["tracking"].value("mean_mm", 0.0), doc["tracking"].value("p95_mm", 0.0));
  if ((*evr)["results"].contains("eq2")) {
    std::fprintf(stderr, "  novel view:     %s left out: PSNR %.1f dB, SSIM %.3f inside its silhouette\n",
                 cams[3].id.c_str(), (*evr)["results"]["eq2"]["psnr_db"].get<double>(),
                 (*evr)["results"]["eq2"]["ssim"].get<double>());
  }
  if (o.json) print_json(doc);
  return 0;
}

void add_demo_command(CLI::App& app, int* exit_code) {
  auto opts = std::make_shared<DemoOptions>();
  auto* demo = app.add_subcommand(
      "demo", "Run the main job on the built-in default (no hardware): simulated studio, 4 capture "
              "daemons, the rig coordinator, calibration, silhouettes, tracking, texture, a fly-through");
  demo->add_option("--out", opts->out, "Output folder")->capture_default_str();
  demo->add_option("--frames", opts->frames, "Take frames after the initialization pose (15 fps)")
      ->check(CLI::Range(5, 3000))->capture_default_str();
  demo->add_option("--size", opts->size, "Fly-through size WIDTHxHEIGHT")->capture_default_str();
  demo->add_flag("--json", opts->json, "Print the summary as JSON on stdout");
  demo->callback([opts, exit_code] { *exit_code = run_demo(*opts); });
}

}  // namespace
FVV_REGISTER_COMMAND(10, add_demo_command);
}  // namespace fvv::cli
