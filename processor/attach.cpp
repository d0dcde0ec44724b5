#include "processor/attach.h"

#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "core/atomic_file.h"
#include "core/frame_log.h"
#include "core/session.h"

namespace fvv::cli {

namespace fs = std::filesystem;

namespace {

struct Planned {
  std::string camera;
  fs::path from;
  fs::path to;
  std::size_t frames = 0;
};

// The take logs of `source` that become `take`'s logs of `kind`, checked (nothing written).
Result<std::vector<Planned>> plan(const Session& take, const fs::path& source, LogKind kind, const char* option,
                                  bool force) {
  std::error_code ec;
  if (fs::exists(source, ec) && fs::equivalent(source, take.folder(), ec)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{} {}: that is the take itself; name the session recorded of the {} (`fvv rig record "
                      "--session ID` with the {})",
                      option, source.string(), kind == LogKind::kBackground ? "empty studio" : "calibration targets",
                      kind == LogKind::kBackground ? "studio empty" : "boards held up");
  }
  auto src = Session::open(source);
  if (!src.ok()) return src.error().with_context(option);
  if (src->info().state == SessionState::kRecording) {
    return make_error(ErrorCode::kBusy,
                      "{} {}: still recording (session.json's state); wait for its end, or `fvv recover {}` "
                      "after a crash",
                      option, source.string(), source.string());
  }
  std::vector<Planned> out;
  for (const SessionCamera& cam : take.info().cameras) {
    auto log = src->open_log(cam.id, LogKind::kTake, {.verify_payloads = false});
    if (!log.ok()) {
      return make_error(log.error().code, "{} {}: camera '{}' of the take: {}", option, source.string(), cam.id,
                        log.error().message);
    }
    FVV_ASSIGN_OR_RETURN(const FrameLogHeader want, take.log_header(cam.id, kind));
    const FrameLogHeader& got = (*log)->header();
    if (got.format != want.format || got.width != want.width || got.height != want.height) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{} {}: camera '{}' recorded {}x{} {} there but {}x{} {} in the take: the two were "
                        "not recorded with the same camera settings",
                        option, source.string(), cam.id, got.width, got.height, to_string(got.format), want.width,
                        want.height, to_string(want.format));
    }
    if ((*log)->frame_count() == 0) {
      return make_error(ErrorCode::kInvalidArgument, "{} {}: camera '{}' recorded no frame there", option,
                        source.string(), cam.id);
    }
    FVV_ASSIGN_OR_RETURN(fs::path from, src->log_path(cam.id, LogKind::kTake));
    FVV_ASSIGN_OR_RETURN(fs::path to, take.log_path(cam.id, kind));
    if (fs::exists(to, ec) && !force) {
      return make_error(ErrorCode::kInvalidArgument, "{}: exists (recorded or attached before); --force replaces it",
                        to.string());
    }
    out.push_back({cam.id, std::move(from), std::move(to), (*log)->frame_count()});
  }
  return out;
}

// `from` at `to`: a hard link, else (another file system) a copy; under a temporary name first,
// so that `to` is either the old log or the new one, never a part.
Result<bool> place(const fs::path& from, const fs::path& to) {
  std::error_code ec;
  // Attached before from the same log (a second collect): nothing to do. rename() of one hard
  // link onto another of the same file does nothing, which would leave the temporary behind.
  if (fs::exists(to, ec) && fs::equivalent(from, to, ec)) return true;
  const fs::path tmp = to.parent_path() / ("." + to.filename().string() + ".attach");
  fs::remove(tmp, ec);
  bool linked = true;
  fs::create_hard_link(from, tmp, ec);
  if (ec) {
    linked = false;
    ec.clear();
    fs::copy_file(from, tmp, fs::copy_options::overwrite_existing, ec);
    if (ec) {
      fs::remove(tmp, ec);
      return make_error(ErrorCode::kIo, "{}: cannot copy it to {}: {}", from.string(), tmp.string(), ec.message());
    }
  }
  fs::rename(tmp, to, ec);
  if (ec) {
    fs::remove(tmp, ec);
    return make_error(ErrorCode::kIo, "{}: cannot put it in place: {}", to.string(), ec.message());
  }
  return linked;
}

}  // namespace

Result<nlohmann::ordered_json> attach_recordings(const fs::path& session, const AttachOptions& o) {
  FVV_ASSIGN_OR_RETURN(Session take, Session::open(session));
  if (o.background.empty() && o.calibration.empty() && !o.init_frame) {
    return make_error(ErrorCode::kInvalidArgument,
                      "nothing to attach: name --background SESSION, --calibration SESSION or --init-frame N");
  }
  std::vector<std::pair<LogKind, std::vector<Planned>>> plans;
  if (!o.background.empty()) {
    FVV_ASSIGN_OR_RETURN(auto p, plan(take, o.background, LogKind::kBackground, "--background", o.force));
    plans.emplace_back(LogKind::kBackground, std::move(p));
  }
  if (!o.calibration.empty()) {
    FVV_ASSIGN_OR_RETURN(auto p, plan(take, o.calibration, LogKind::kCalibration, "--calibration", o.force));
    plans.emplace_back(LogKind::kCalibration, std::move(p));
  }
  const fs::path init_json = take.folder() / kInitJsonName;
  if (o.init_frame) {
    std::error_code ec;
    if (fs::exists(init_json, ec) && !o.force) {
      return make_error(ErrorCode::kInvalidArgument, "{}: exists (an initialization frame given before); --force "
                        "replaces it", init_json.string());
    }
    if (take.info().cameras.empty()) return make_error(ErrorCode::kInvalidArgument, "{}: no cameras", session.string());
    FVV_ASSIGN_OR_RETURN(auto log, take.open_log(take.info().cameras.front().id, LogKind::kTake,
                                                 {.verify_payloads = false}));
    const std::size_t n = log->frame_count();
    if (*o.init_frame < 0 || !log->find_by_frame_number(static_cast<std::uint64_t>(*o.init_frame))) {
      return make_error(ErrorCode::kOutOfRange,
                        "--init-frame {}: camera '{}' holds take frames 0..{} (`fvv export {} --camera {} --first N "
                        "--count 1` shows one)",
                        *o.init_frame, take.info().cameras.front().id, n == 0 ? 0 : n - 1, session.string(),
                        take.info().cameras.front().id);
    }
  }
  nlohmann::ordered_json report = nlohmann::ordered_json::object();
  for (const auto& [kind, planned] : plans) {
    std::error_code ec;
    fs::create_directories(take.log_folder(kind), ec);
    if (ec) {
      return make_error(ErrorCode::kIo, "{}: cannot create the folder: {}", take.log_folder(kind).string(),
                        ec.message());
    }
    bool all_linked = true;
    nlohmann::ordered_json frames = nlohmann::ordered_json::object();
    for (const Planned& p : planned) {
      FVV_ASSIGN_OR_RETURN(const bool linked, place(p.from, p.to));
      all_linked = all_linked && linked;
      frames[p.camera] = p.frames;
    }
    const fs::path from = kind == LogKind::kBackground ? o.background : o.calibration;
    report[std::string(to_string(kind))] = {{"from", fs::absolute(from).lexically_normal().string()},
                                            {"cameras", planned.size()},
                                            {"frames", frames},
                                            {"linked", all_linked}};
  }
  if (o.init_frame) {
    const nlohmann::ordered_json doc = {{"init_frame", *o.init_frame}};
    FVV_TRY(write_file_atomically(init_json, doc.dump(2) + "\n"));
    report["init_frame"] = *o.init_frame;
  }
  return report;
}

}  // namespace fvv::cli
