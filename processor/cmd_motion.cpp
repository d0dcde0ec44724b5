// fvv motion inspect: a BVH file's skeleton, how it was read, and joint world positions.
#include "processor/cmd_motion.h"

#include <fmt/format.h>

#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include "core/bvh.h"
#include "processor/cli_util.h"
#include "processor/commands.h"

namespace fvv::cli {

CLI::App* motion_command(CLI::App& app) {
  auto existing =
      app.get_subcommands([](const CLI::App* sub) { return sub->get_name() == "motion"; });
  if (!existing.empty()) return existing.front();
  CLI::App* motion = app.add_subcommand("motion", "BVH motion files (skeleton and animation)");
  motion->require_subcommand(1);
  return motion;
}

namespace {

struct MotionInspectArgs {
  std::string file;
  int frame = 0;
  std::string unit;           // empty: detect
  std::string up;             // empty: detect
  std::string root_position;  // empty: detect
  bool json = false;
};

std::string channel_summary(const motion::BvhJoint& joint) {
  if (joint.end_site) return "(end site)";
  std::string s;
  for (motion::ChannelType c : joint.channels) {
    if (!s.empty()) s += ' ';
    const char* name = motion::to_string(c);
    s += name[0];
    s += motion::is_position(c) ? 'p' : 'r';
  }
  return s.empty() ? "-" : s;
}

// Returns the exit code.
int run_motion_inspect(const MotionInspectArgs& args) {
  motion::BvhReadOptions options;
  if (!args.unit.empty()) {
    auto unit = motion::parse_length_unit(args.unit);
    if (!unit.ok()) return report_error(unit.error().with_context("--unit"));
    options.metres_per_unit = *unit;
  }
  if (!args.up.empty()) {
    auto up = motion::parse_up_axis(args.up);
    if (!up.ok()) return report_error(up.error().with_context("--up"));
    options.up = *up;
  }
  if (!args.root_position.empty()) {
    auto mode = motion::parse_root_position_mode(args.root_position);
    if (!mode.ok()) return report_error(mode.error().with_context("--root-position"));
    options.root_position = *mode;
  }
  auto read = motion::read_bvh(args.file, options);
  if (!read.ok()) return report_error(read.error());
  const motion::BvhMotion& m = *read;
  if (m.frame_count() == 0) {
    return report_error(make_error(ErrorCode::kOutOfRange,
                                   "{}: the file has no frames, so there is no pose at --frame {}",
                                   args.file, args.frame));
  }
  if (args.frame < 0 || args.frame >= m.frame_count()) {
    return report_error(make_error(
        ErrorCode::kOutOfRange, "{}: --frame {} is out of range: the file has {} frames (0 to {})",
        args.file, args.frame, m.frame_count(), m.frame_count() - 1));
  }
  std::vector<Eigen::Vector3d> positions;
  m.joint_positions(args.frame, &positions);
  const auto& joints = m.joints();

  if (args.json) {
    nlohmann::json doc;
    doc["file"] = args.file;
    doc["fps"] = m.fps();
    doc["frames"] = m.frame_count();
    doc["frame"] = args.frame;
    doc["frame_time_s"] = m.frame_time_s();
    doc["unit"] = motion::length_unit_name(m.metres_per_unit());
    doc["metres_per_unit"] = m.metres_per_unit();
    doc["up"] = motion::to_string(m.up());
    doc["root_position"] = motion::to_string(m.root_position());
    doc["height_m"] = m.height_m();
    doc["notes"] = m.notes();
    nlohmann::json joint_doc = nlohmann::json::object();
    nlohmann::json end_sites = nlohmann::json::array();
    for (size_t i = 0; i < joints.size(); ++i) {
      const Eigen::Vector3d& p = positions[i];
      joint_doc[joints[i].name] = {p.x(), p.y(), p.z()};
      if (joints[i].end_site) end_sites.push_back(joints[i].name);
    }
    doc["joints"] = std::move(joint_doc);
    doc["end_sites"] = std::move(end_sites);
    print_json(doc);
    return 0;
  }

  int end_sites = 0;
  for (const auto& j : joints) end_sites += j.end_site ? 1 : 0;
  std::FILE* err = stderr;
  fmt::print(err, "{}\n", args.file);
  fmt::print(err, "  joints:    {} ({} end sites, named <parent>_End)\n",
             joints.size() - static_cast<size_t>(end_sites), end_sites);
  fmt::print(err, "  channels:  {} per frame\n", m.channel_count());
  fmt::print(err, "  frames:    {} at {:.3f} fps ({:.3f} s)\n", m.frame_count(), m.fps(),
             m.duration_s());
  fmt::print(err, "  unit:      {} ({} m per unit)\n",
             motion::length_unit_name(m.metres_per_unit()), m.metres_per_unit());
  fmt::print(err, "  up:        {}\n", motion::to_string(m.up()));
  fmt::print(err, "  root pos:  {}\n", motion::to_string(m.root_position()));
  fmt::print(err, "  height:    {:.3f} m (highest minus lowest joint, largest over the clip)\n",
             m.height_m());
  for (const std::string& note : m.notes()) fmt::print(err, "  - {}\n", note);
  fmt::print(err, "\n  world positions at frame {} (metres, +Z up):\n", args.frame);
  fmt::print(err, "  {:>4}  {:<32} {:<24} {:<18} {:>9} {:>9} {:>9}\n", "#", "joint", "parent",
             "channels", "x", "y", "z");
  for (size_t i = 0; i < joints.size(); ++i) {
    const auto& j = joints[i];
    const std::string parent = j.parent < 0 ? "-" : joints[static_cast<size_t>(j.parent)].name;
    fmt::print(err, "  {:>4}  {:<32} {:<24} {:<18} {:>9.4f} {:>9.4f} {:>9.4f}\n", i, j.name, parent,
               channel_summary(j), positions[i].x(), positions[i].y(), positions[i].z());
  }
  return 0;
}

void add_motion_inspect(CLI::App& app, int* exit_code) {
  CLI::App* inspect = motion_command(app)->add_subcommand(
      "inspect", "A BVH file's skeleton, how it was read, and joint world positions at a frame");
  inspect->footer(
      "Positions are metres in fvv's world frame (+Z up). --json prints one document:\n"
      "  {\"fps\": F, \"frames\": N, \"frame\": K, \"joints\": {NAME: [x, y, z], ...},\n"
      "   \"end_sites\": [...], \"unit\", \"metres_per_unit\", \"up\", \"root_position\",\n"
      "   \"height_m\", \"notes\": [...]}\n"
      "End sites are included, named <parent>_End. Detection and overrides: docs/bvh.md.");
  auto args = std::make_shared<MotionInspectArgs>();
  inspect->add_option("file", args->file, "The BVH file")->required();
  inspect->add_option("--frame", args->frame, "Frame to report, 0-based (default 0)");
  inspect->add_option("--unit", args->unit,
                      "File unit: m, cm, mm, in, cmu (0.056444 m) or metres per unit "
                      "(default: detected from the skeleton's height)");
  inspect->add_option("--up", args->up, "The file's up axis: y or z (default: detected)");
  inspect->add_option("--root-position", args->root_position,
                      "Position channels add to OFFSET (add) or replace it (replace) "
                      "(default: the reading that puts the feet on the floor)");
  inspect->add_flag("--json", args->json, "One JSON document on stdout");
  inspect->callback([args, exit_code] { *exit_code = run_motion_inspect(*args); });
}

}  // namespace
FVV_REGISTER_COMMAND(30, add_motion_inspect);
}  // namespace fvv::cli
