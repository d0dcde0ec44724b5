// fvv process SESSION: the offline stages of a collected session in one go, in order:
//   calibrate rig -> silhouettes -> track -> texture
// each one run as its own `fvv` subcommand (the same executable), so that a stage that fails
// leaves the earlier stages' results in place and a second `fvv process` resumes after the last
// stage that finished. What ran, when and how it ended is kept in SESSION/process.json
// (rewritten atomically after every stage); the systemd unit systemd/fvv-process@.service and
// `fvv rig collect` (rig.toml `process`) start this command.
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "core/atomic_file.h"
#include "core/clock.h"
#include "core/fv_package.h"
#include "core/session.h"
#include "processor/attach.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/process_state.h"
#include "processor/subprocess.h"

namespace fvv::cli {
namespace {

struct Stage {
  const char* name;                // in process.json and --stages
  std::vector<std::string> words;  // the subcommand, before SESSION
  const char* what;
};

const std::vector<Stage>& stages() {
  static const std::vector<Stage> s = {
      {"calibrate", {"calibrate", "rig"}, "every camera into one world frame -> calibration.json"},
      {"silhouettes", {"silhouettes"}, "the actor's silhouettes -> silhouettes/"},
      {"track", {"track"}, "the body model fitted to every frame -> poses.jsonl, motion.bvh"},
      {"texture", {"texture"}, "per-vertex camera weights and textures -> texture/"},
  };
  return s;
}

struct ProcessArgs {
  std::string session;
  std::string only;  // comma-separated stage names
  bool force = false;
  bool json = false;
  std::string shape;  // for the track stage: an actor's shape fitted before
  int init_frame = -1;  // written to SESSION/init.json first (fvv attach --init-frame --force)
};

// The subcommand exists in this build (CLI11 throws for an unknown name).
bool available(CLI::App* root, const Stage& stage) {
  CLI::App* app = root;
  for (const std::string& w : stage.words) {
    try {
      app = app->get_subcommand(w);
    } catch (const CLI::OptionNotFound&) {
      return false;
    }
  }
  return true;
}

// Runs `fvv WORDS... SESSION EXTRA...`, its output going where ours goes. *start_errno: 0, or
// why it could not be started (then -1 is returned).
int run_child(const std::vector<std::string>& words, const std::string& session,
              const std::vector<std::string>& extra, int* start_errno) {
  std::vector<std::string> args = {self_executable().string()};
  args.insert(args.end(), words.begin(), words.end());
  args.push_back(session);
  args.insert(args.end(), extra.begin(), extra.end());
  const pid_t pid = spawn(args);
  *start_errno = pid < 0 ? errno : 0;
  return pid < 0 ? -1 : wait_child(pid);
}

int run_process(CLI::App* root, const ProcessArgs& a) {
  namespace fs = std::filesystem;
  auto session = Session::open(a.session);
  if (!session.ok()) return report_error(session.error().with_context("fvv process"));
  std::vector<std::string> track_extra;
  if (!a.shape.empty()) {
    // Checked before any stage runs (the track stage comes after minutes of calibration and
    // silhouettes); the child gets an absolute path.
    auto shape = read_shape_json(a.shape);
    if (!shape.ok()) return report_error(shape.error().with_context("fvv process: --shape"));
    track_extra = {"--shape", fs::weakly_canonical(fs::absolute(a.shape)).string()};
  }
  std::vector<const Stage*> chosen;
  if (a.only.empty()) {
    for (const Stage& s : stages()) chosen.push_back(&s);
  } else {
    std::stringstream ss(a.only);
    for (std::string name; std::getline(ss, name, ',');) {
      if (name.empty()) continue;  // "track," or "a,,b"
      const Stage* found = nullptr;
      for (const Stage& s : stages()) {
        if (name == s.name) found = &s;
      }
      if (!found) {
        return report_error(make_error(ErrorCode::kInvalidArgument,
                                       "--stages: unknown stage '{}' (stages: calibrate, "
                                       "silhouettes, track, texture)", name));
      }
      chosen.push_back(found);
    }
  }
  const bool tracks = std::any_of(chosen.begin(), chosen.end(),
                                  [](const Stage* s) { return std::string(s->name) == "track"; });
  if (!track_extra.empty() && !tracks) {
    return report_error(make_error(ErrorCode::kInvalidArgument,
                                   "--shape is for the track stage, which --stages leaves out"));
  }
  // One `fvv process` per session at a time (the unit, `rig collect --process exec` and a person
  // could start two): both would rewrite process.json and the stages' outputs under each other.
  const ProcessLock lock(session->folder());
  if (lock.busy()) {
    return report_error(make_error(ErrorCode::kBusy, "another `fvv process`, or a stage run by hand, is running "
                                   "on {}: wait for it to end (`fvv inspect {}` shows the stages)",
                                   a.session, a.session));
  }
  // The initialization frame, kept in the session (so that a resumed or later run tracks from
  // it too; a changed one makes the track stage run again: init.json is one of its inputs).
  if (a.init_frame >= 0) {
    AttachOptions o;
    o.init_frame = a.init_frame;
    o.force = true;
    o.lock = false;  // this run holds it
    if (auto r = attach_recordings(session->folder(), o); !r.ok()) return report_error(r.error());
  }
  // The stages it starts do not record themselves in process.json: it does.
  ::setenv(kProcessStageEnv, "1", 1);
  const fs::path state_path = session->folder() / "process.json";
  nlohmann::ordered_json state = read_process_state(state_path, "fvv process");
  state["session"] = session->info().id;
  auto save = [&] {
    if (auto st = write_file_atomically(state_path, state.dump(2) + "\n"); !st.ok()) {
      std::fprintf(stderr, "fvv process: warning: %s\n", st.error().message.c_str());
    }
  };
  std::fprintf(stderr, "fvv process: %s\n", a.session.c_str());
  if (session->info().state == SessionState::kRecording) {
    std::fprintf(stderr, "fvv process: warning: session.json says the take is still recording: if it "
                 "has ended (the recorder died), `fvv recover %s` first makes its logs whole\n",
                 a.session.c_str());
  }
  int failed = 0, missing = 0;
  for (const Stage* s : chosen) {
    auto& entry = state["stages"][s->name];
    const bool track = std::string(s->name) == "track";
    const nlohmann::ordered_json inputs = stage_fingerprint(session->folder(), s->name);
    const bool done = entry.is_object() && entry.value("state", "") == "done";
    const std::string stale = done ? join_inputs(changed_stage_inputs(entry, inputs)) : "";
    if (!stale.empty() && !a.force) {
      std::fprintf(stderr, "  %-12s done before, but %s changed since: it runs again\n", s->name, stale.c_str());
    }
    if (!a.force && stale.empty() && done) {
      // A person's own run of the stage is the result: say so, with what it was run with (a
      // quick preview with other settings is then visible, not shipped unnoticed).
      std::string how = hand_run_command(entry);
      if (!how.empty()) how = ", by hand: " + how;
      std::fprintf(stderr, "  %-12s done before%s (--force runs it again)\n", s->name, how.c_str());
      if (track && !track_extra.empty() &&
          entry.value("shape", "") != track_extra[1]) {
        std::fprintf(stderr, "fvv process: warning: the track stage finished before without the "
                     "shape %s: `fvv process %s --force --stages track,texture --shape %s` tracks "
                     "with it\n", track_extra[1].c_str(), a.session.c_str(), track_extra[1].c_str());
      }
      continue;
    }
    if (!available(root, *s)) {
      std::fprintf(stderr, "  %-12s not in this build of fvv: skipped\n", s->name);
      entry = {{"state", "unavailable"}};
      ++missing;
      save();
      continue;
    }
    std::fprintf(stderr, "  %-12s %s\n", s->name, s->what);
    entry = {{"state", "running"}, {"started_realtime_ns", realtime_ns()}, {"pid", static_cast<long>(::getpid())},
             {"inputs", inputs}, {"inputs_version", kInputsVersion}};
    if (track && !track_extra.empty()) entry["shape"] = track_extra[1];
    save();
    const auto t0 = std::chrono::steady_clock::now();
    int start_errno = 0;
    const int rc = run_child(s->words, a.session, track ? track_extra : std::vector<std::string>{}, &start_errno);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    entry["seconds"] = seconds;
    entry["exit_code"] = rc;
    entry["state"] = rc == 0 ? "done" : "failed";
    save();
    if (rc != 0) {
      const std::string why = start_errno != 0 ? fmt::format("could not start {}: {}", self_executable().string(),
                                                             std::strerror(start_errno))
                                                 : fmt::format("exit {}", rc);
      std::fprintf(stderr, "fvv process: stage %s failed (%s after %.1f s); the stages after "
                   "it need its output. Fix the cause above and run `fvv process %s%s%s` again: "
                   "it resumes here.\n", s->name, why.c_str(), seconds, a.session.c_str(),
                   track_extra.empty() ? "" : " --shape ",
                   track_extra.empty() ? "" : track_extra[1].c_str());
      ++failed;
      break;
    }
    std::fprintf(stderr, "  %-12s done in %.1f s\n", s->name, seconds);
  }
  state["complete"] = failed == 0 && missing == 0;
  save();
  if (a.json) print_json(state);
  if (failed == 0) {
    std::fprintf(stderr, "fvv process: %s%s\n", a.session.c_str(),
                 missing ? ": finished what this build can do" : ": every stage done");
  }
  return failed ? 1 : 0;
}

void add_process_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<ProcessArgs>();
  auto* cmd = app.add_subcommand(
      "process", "Run calibrate rig, silhouettes, track and texture on a session, resuming after "
                 "the last stage that finished (state in SESSION/process.json)");
  cmd->add_option("SESSION", a->session, "Session folder")->required();
  cmd->add_option("--stages", a->only, "Only these stages, comma-separated "
                                       "(calibrate,silhouettes,track,texture)")
      ->check([](const std::string& v) {
        // An empty variable in a script is not "every stage" (with --force that re-ran calibrate).
        return v.find_first_not_of(" ,") == std::string::npos
                   ? std::string("empty: name the stages (calibrate,silhouettes,track,texture), or leave --stages out for all")
                   : std::string();
      });
  cmd->add_flag("--force", a->force, "Run stages again even if they finished before");
  cmd->add_flag("--json", a->json, "Print process.json on stdout at the end");
  cmd->add_option("--shape", a->shape,
                  "The actor's shape fitted before (an earlier take's shape.json), for the track "
                  "stage (fvv track --shape)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--init-frame", a->init_frame,
                  "The take frame where the actor holds the initialization pose, kept in "
                  "SESSION/init.json (as fvv attach --init-frame) for the track stage")
      ->check(CLI::NonNegativeNumber);
  CLI::App* root = &app;
  cmd->callback([a, exit_code, root] { *exit_code = run_process(root, *a); });
}

}  // namespace

FVV_REGISTER_COMMAND(79, add_process_command);

}  // namespace fvv::cli
