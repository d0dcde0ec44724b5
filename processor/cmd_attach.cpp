// fvv attach SESSION [--background BG] [--calibration CAL] [--init-frame N]: gives a take the
// studio's recordings of the day (the empty studio, the calibration targets: sessions the same
// cameras recorded, whose take logs become SESSION/background/ and SESSION/calibration/) and the
// frame where the actor holds the initialization pose, so that `fvv process SESSION` can run
// every stage (processor/attach.h, docs/rig.md).
#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include "processor/attach.h"
#include "processor/cli_util.h"
#include "processor/commands.h"

namespace fvv::cli {
namespace {

struct AttachArgs {
  std::string session;
  std::string background;
  std::string calibration;
  int init_frame = -1;
  bool force = false;
  bool json = false;
};

int run_attach(const AttachArgs& a) {
  AttachOptions o;
  o.background = a.background;
  o.calibration = a.calibration;
  if (a.init_frame >= 0) o.init_frame = a.init_frame;
  o.force = a.force;
  auto r = attach_recordings(a.session, o);
  if (!r.ok()) return report_error(r.error().with_context("fvv attach"));
  for (const char* kind : {"background", "calibration"}) {
    if (!r->contains(kind)) continue;
    const auto& k = (*r)[kind];
    std::size_t frames = 0;
    for (const auto& [cam, n] : k["frames"].items()) frames = std::max<std::size_t>(frames, n.get<std::size_t>());
    std::fprintf(stderr, "  %-12s %zu cameras' take logs of %s (up to %zu frames each), %s\n", kind,
                 k["cameras"].get<std::size_t>(), k["from"].get<std::string>().c_str(), frames,
                 k["linked"].get<bool>() ? "hard-linked" : "copied (no hard link: another file system, or not permitted)");
  }
  if (r->contains("init_frame")) {
    std::fprintf(stderr, "  %-12s take frame %d (%s/%s)\n", "init frame", (*r)["init_frame"].get<int>(),
                 a.session.c_str(), kInitJsonName);
  }
  std::fprintf(stderr, "fvv attach: %s: next, fvv process %s\n", a.session.c_str(), a.session.c_str());
  if (a.json) print_json(*r);
  return 0;
}

void add_attach_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<AttachArgs>();
  auto* cmd = app.add_subcommand(
      "attach",
      "Give a recorded take the studio's recordings (the empty studio, the calibration targets: "
      "sessions of their own, recorded by the same cameras) and its initialization frame, for fvv process");
  cmd->add_option("SESSION", a->session, "The take's session folder")->required();
  cmd->add_option("--background", a->background,
                  "A session of the empty studio: its take logs become SESSION/background/")
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--calibration", a->calibration,
                  "A session of the calibration targets: its take logs become SESSION/calibration/")
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--init-frame", a->init_frame,
                  "The take frame where the actor holds the initialization pose (SESSION/init.json; "
                  "fvv track's default)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag("--force", a->force, "Replace logs or an init frame the session has already");
  cmd->add_flag("--json", a->json, "Print what was attached as JSON on stdout");
  cmd->callback([a, exit_code] { *exit_code = run_attach(*a); });
}

}  // namespace
FVV_REGISTER_COMMAND(78, add_attach_command);
}  // namespace fvv::cli
