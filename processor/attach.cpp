#include "processor/attach.h"

#include <fcntl.h>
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
#include "processor/process_state.h"

namespace fvv::cli {

namespace fs = std::filesystem;

namespace {

struct Planned {
  std::string camera;
  fs::path from;
  fs::path to;
  std::size_t frames = 0;
  std::uintmax_t bytes = 0;
};

// A log's name in SESSION/attached.json: "background/cam0.frames".
std::string manifest_key(LogKind kind, const fs::path& to) {
  return fmt::format("{}/{}", to_string(kind), to.filename().string());
}

// The take logs of `source` that become `take`'s logs of `kind`, checked (nothing written).
Result<std::vector<Planned>> plan(const Session& take, const fs::path& source, LogKind kind, const char* option,
                                  bool force, const nlohmann::ordered_json& attached) {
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
  // Only a whole recording: one still being recorded or collected, or cut short, would be shared
  // with the take while it changes (a resumed collect appends to it, `fvv recover` cuts its tail).
  if (src->info().state != SessionState::kComplete && src->info().state != SessionState::kRecovered) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{} {}: its state is {} (session.json), not complete: {}", option, source.string(),
                      to_string(src->info().state),
                      src->info().state == SessionState::kRecording
                          ? fmt::format("wait for its end, or `fvv recover {}` after a crash", source.string())
                          : std::string("record it again (it takes a minute)"));
  }
  std::vector<Planned> out;
  for (const SessionCamera& cam : take.info().cameras) {
    const SessionCamera* theirs = nullptr;
    for (const SessionCamera& c : src->info().cameras) {
      if (c.id == cam.id) theirs = &c;
    }
    if (theirs != nullptr && theirs->serial != cam.serial) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{} {}: camera '{}' is serial {} there but {} in the take: another camera (record the "
                        "studio again with the take's cameras)",
                        option, source.string(), cam.id, theirs->serial, cam.serial);
    }
    auto log = src->open_log(cam.id, LogKind::kTake, {.verify_payloads = false});
    if (!log.ok()) {
      return make_error(log.error().code, "{} {}: camera '{}' of the take: {}", option, source.string(), cam.id,
                        log.error().message);
    }
    if (!(*log)->report().index_used || (*log)->report().tail_garbage_bytes > 0) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{} {}: camera '{}''s log was not closed whole (its index rebuilt: {}); `fvv recover {}` "
                        "first, or record it again",
                        option, source.string(), cam.id, (*log)->report().index_problem, source.string());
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
    FVV_ASSIGN_OR_RETURN(fs::path named, src->log_path(cam.id, LogKind::kTake));
    // The file itself, not a symbolic link to it (a relative link would not resolve from the take).
    const fs::path from = fs::canonical(named, ec);
    if (ec) return make_error(ErrorCode::kIo, "{}: {}", named.string(), ec.message());
    FVV_ASSIGN_OR_RETURN(fs::path to, take.log_path(cam.id, kind));
    if (fs::exists(to, ec) && !fs::equivalent(from, to, ec)) {
      if (!force) {
        return make_error(ErrorCode::kInvalidArgument, "{}: exists (recorded or attached before); --force replaces it",
                          to.string());
      }
      // Never the only copy of a recording: one recorded into the take itself. A log is
      // replaceable when another name still holds it (a hard link), or when attach put it there
      // (SESSION/attached.json lists it, at its size: a copy from another file system).
      const bool shared = !fs::is_symlink(to, ec) && fs::hard_link_count(to, ec) >= 2;
      const std::string rel = manifest_key(kind, to);
      const bool ours = attached.contains("files") && attached["files"].contains(rel) &&
                        attached["files"][rel].value("bytes", std::uint64_t{0}) == fs::file_size(to, ec);
      if (!shared && !ours) {
        return make_error(ErrorCode::kInvalidArgument,
                          "{}: the only copy of a recording (not attached from another session): --force does not "
                          "delete recordings; move it away first if it is to go",
                          to.string());
      }
    }
    out.push_back({cam.id, from, std::move(to), (*log)->frame_count(), fs::file_size(from, ec)});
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
  if (ec == std::errc::cross_device_link || ec == std::errc::operation_not_permitted ||
      ec == std::errc::operation_not_supported) {
    // Another file system, one without hard links, or a link the kernel does not allow (another
    // user's file under fs.protected_hardlinks): a copy, on the disk before it is named.
    linked = false;
    ec.clear();
    fs::copy_file(from, tmp, fs::copy_options::overwrite_existing, ec);
    if (!ec) {
      const int fd = ::open(tmp.c_str(), O_RDONLY | O_CLOEXEC);
      if (fd < 0 || ::fsync(fd) != 0) ec = std::error_code(errno, std::generic_category());
      if (fd >= 0) ::close(fd);
    }
    if (ec) {
      const std::string why = ec.message();
      fs::remove(tmp, ec);
      return make_error(ErrorCode::kIo, "{}: cannot copy it to {}: {}", from.string(), tmp.string(), why);
    }
  } else if (ec) {
    return make_error(ErrorCode::kIo, "{}: cannot link it as {}: {}", from.string(), tmp.string(), ec.message());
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
  {
    std::error_code ec;
    if (!o.background.empty() && !o.calibration.empty() && fs::equivalent(o.background, o.calibration, ec)) {
      return make_error(ErrorCode::kInvalidArgument,
                        "--background and --calibration name the same session ({}): the empty studio and the "
                        "calibration targets are two recordings", o.background.string());
    }
  }
  // Not beside a `fvv process` or a stage run by hand, which read what this replaces.
  std::optional<ProcessLock> lock;
  if (o.lock) {
    lock.emplace(take.folder());
    if (lock->busy()) {
      return make_error(ErrorCode::kBusy, "`fvv process` or a stage run by hand is running on {}: wait for it to end "
                        "(`fvv inspect {}` shows the stages)", session.string(), session.string());
    }
  }
  // What attach put in the session before (SESSION/attached.json): those logs may be replaced.
  const fs::path manifest_path = take.folder() / kAttachedJsonName;
  nlohmann::ordered_json attached = nlohmann::ordered_json::object();
  if (auto text = read_file(manifest_path); text.ok()) {  // none yet, or unreadable: nothing attached before
    attached = nlohmann::ordered_json::parse(*text, nullptr, false);
    if (attached.is_discarded() || !attached.is_object()) attached = nlohmann::ordered_json::object();
  }
  std::vector<std::pair<LogKind, std::vector<Planned>>> plans;
  if (!o.background.empty()) {
    FVV_ASSIGN_OR_RETURN(auto p, plan(take, o.background, LogKind::kBackground, "--background", o.force, attached));
    plans.emplace_back(LogKind::kBackground, std::move(p));
  }
  if (!o.calibration.empty()) {
    FVV_ASSIGN_OR_RETURN(auto p, plan(take, o.calibration, LogKind::kCalibration, "--calibration", o.force, attached));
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
    // A take frame is numbered by the first camera's log (as `fvv export` and the tracker number
    // it); the tracker needs that pulse in every camera's log.
    const std::string& first = take.info().cameras.front().id;
    FVV_ASSIGN_OR_RETURN(auto log, take.open_log(first, LogKind::kTake, {.verify_payloads = false}));
    const std::size_t n = log->frame_count();
    const auto row = *o.init_frame < 0 ? std::nullopt : log->find_by_frame_number(static_cast<std::uint64_t>(*o.init_frame));
    if (!row) {
      return make_error(ErrorCode::kOutOfRange,
                        "--init-frame {}: camera '{}' holds take frames 0..{} (`fvv export {} --camera {} --first N "
                        "--count 1` shows one)",
                        *o.init_frame, first, n == 0 ? 0 : n - 1, session.string(), first);
    }
    const std::uint64_t trigger = log->meta(*row).trigger_index;
    for (const SessionCamera& cam : take.info().cameras) {
      FVV_ASSIGN_OR_RETURN(auto other, take.open_log(cam.id, LogKind::kTake, {.verify_payloads = false}));
      if (!other->find_by_trigger(trigger)) {
        return make_error(ErrorCode::kInvalidArgument,
                          "--init-frame {} (trigger {}): camera '{}' did not record that pulse (`fvv inspect {}` "
                          "shows its gaps): give a frame every camera recorded",
                          *o.init_frame, trigger, cam.id, session.string());
      }
    }
  }
  // Listed before they are placed, so that a run that fails part way can be run again.
  if (!plans.empty()) {
    for (const auto& [kind, planned] : plans) {
      for (const Planned& p : planned) {
        attached["files"][manifest_key(kind, p.to)] = {
            {"from", p.from.string()}, {"bytes", p.bytes}};
      }
    }
    FVV_TRY(write_file_atomically(manifest_path, attached.dump(2) + "\n"));
  }
  nlohmann::ordered_json report = nlohmann::ordered_json::object();
  std::string placed;  // what is in place so far, for an error part way
  auto part_way = [&](const Error& e) {
    return e.with_context(fmt::format("attached so far: {}; mend the cause and run it again with --force",
                                      placed.empty() ? "nothing" : placed));
  };
  for (const auto& [kind, planned] : plans) {
    std::error_code ec;
    fs::create_directories(take.log_folder(kind), ec);
    if (ec) {
      return part_way(make_error(ErrorCode::kIo, "{}: cannot create the folder: {}", take.log_folder(kind).string(),
                                 ec.message()));
    }
    bool all_linked = true;
    nlohmann::ordered_json frames = nlohmann::ordered_json::object();
    std::size_t done = 0;
    for (const Planned& p : planned) {
      auto linked = place(p.from, p.to);
      if (!linked.ok()) {
        if (done > 0) {
          placed += fmt::format("{}{}/ for {} of {} cameras", placed.empty() ? "" : ", ", to_string(kind), done,
                                planned.size());
        }
        return part_way(linked.error());
      }
      all_linked = all_linked && *linked;
      frames[p.camera] = p.frames;
      ++done;
    }
    placed += fmt::format("{}{}/", placed.empty() ? "" : ", ", to_string(kind));
    const fs::path from = kind == LogKind::kBackground ? o.background : o.calibration;
    report[std::string(to_string(kind))] = {{"from", fs::absolute(from).lexically_normal().string()},
                                            {"cameras", planned.size()},
                                            {"frames", frames},
                                            {"linked", all_linked}};
  }
  if (o.init_frame) {
    const nlohmann::ordered_json doc = {{"init_frame", *o.init_frame}};
    if (auto st = write_file_atomically(init_json, doc.dump(2) + "\n"); !st.ok()) return part_way(st.error());
    report["init_frame"] = *o.init_frame;
  }
  return report;
}

}  // namespace fvv::cli
