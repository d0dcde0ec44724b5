// fvv motion retarget: a BVH motion onto the 35-DOF body model, with the fit reported.
#include <cstdio>
#include <memory>
#include <string>

#include "core/body_model.h"
#include "core/bvh.h"
#include "core/mesh_io.h"
#include "core/retarget.h"
#include "processor/cli_util.h"
#include "processor/cmd_motion.h"
#include "processor/commands.h"

namespace fvv::cli {
namespace {

struct RetargetArgs {
  std::string file;
  std::string unit, up;
  double fps = 0;
  int frames = 0;
  bool json = false;
  std::string gltf, bvh;
  std::string bvh_up = "y";
};

int run_retarget(const RetargetArgs& a) {
  motion::BvhReadOptions read_options;
  if (!a.unit.empty()) {
    auto unit = motion::parse_length_unit(a.unit);
    if (!unit.ok()) return report_error(unit.error().with_context("--unit"));
    read_options.metres_per_unit = *unit;
  }
  if (!a.up.empty()) {
    auto up = motion::parse_up_axis(a.up);
    if (!up.ok()) return report_error(up.error().with_context("--up"));
    read_options.up = *up;
  }
  auto bvh_up = motion::parse_up_axis(a.bvh_up);
  if (!bvh_up.ok()) return report_error(bvh_up.error().with_context("--bvh-up"));
  if (!a.gltf.empty()) {
    if (auto b = body::gltf_is_binary(a.gltf); !b.ok()) return report_error(b.error().with_context("--gltf"));
  }
  auto motion = motion::read_bvh(a.file, read_options);
  if (!motion.ok()) return report_error(motion.error());

  body::BodyModel model = body::BodyModel::generic();
  body::RetargetOptions options;
  options.fps = a.fps;
  options.max_frames = a.frames;
  auto result = body::retarget(*motion, &model, options);
  if (!result.ok()) return report_error(result.error().with_context(a.file));
  const body::RetargetResult& r = *result;

  if (!a.gltf.empty()) {
    if (auto st = body::write_gltf(model, r.poses, r.fps, a.gltf); !st.ok()) {
      return report_error(st.error());
    }
  }
  if (!a.bvh.empty()) {
    auto out = body::model_motion_to_bvh(model, r.poses, r.fps);
    if (!out.ok()) return report_error(out.error());
    motion::BvhWriteOptions wo;
    wo.up = *bvh_up;
    if (*bvh_up == motion::UpAxis::kY) wo.metres_per_unit = 0.01;  // Blender's usual: cm, Y up
    if (auto st = motion::write_bvh(*out, a.bvh, wo); !st.ok()) return report_error(st.error());
  }

  if (a.json) {
    nlohmann::json doc;
    doc["file"] = a.file;
    doc["map"] = r.map.name;
    doc["fps"] = r.fps;
    doc["frames"] = r.poses.size();
    doc["mean_error_m"] = r.mean_error_m;
    doc["joints"] = nlohmann::json::object();
    for (const auto& e : r.errors) doc["joints"][e.joint] = {{"mean_m", e.mean_m}, {"max_m", e.max_m}};
    doc["bone_scale"] = r.shape.bone_scale;
    print_json(doc);
    return 0;
  }
  std::fprintf(stderr, "%s: %zu samples at %.2f fps, skeleton mapped as '%s'\n", a.file.c_str(),
               r.poses.size(), r.fps, r.map.name.c_str());
  std::fprintf(stderr, "  %-12s %10s %10s\n", "joint", "mean (mm)", "max (mm)");
  for (const auto& e : r.errors) {
    std::fprintf(stderr, "  %-12s %10.1f %10.1f\n", e.joint.c_str(), 1000 * e.mean_m, 1000 * e.max_m);
  }
  std::fprintf(stderr, "  %-12s %10.1f\n", "all", 1000 * r.mean_error_m);
  if (!a.gltf.empty()) std::fprintf(stderr, "wrote %s\n", a.gltf.c_str());
  if (!a.bvh.empty()) std::fprintf(stderr, "wrote %s\n", a.bvh.c_str());
  return 0;
}

void add_motion_retarget(CLI::App& app, int* exit_code) {
  auto args = std::make_shared<RetargetArgs>();
  CLI::App* cmd = motion_command(app)->add_subcommand(
      "retarget", "Retarget a BVH motion onto the body model and report how closely it follows");
  cmd->add_option("file", args->file, "BVH file")->required();
  cmd->add_option("--unit", args->unit, "Override the length unit: m, cm, mm, in, cmu or metres per unit");
  cmd->add_option("--up", args->up, "Override the file's up axis: y or z");
  cmd->add_option("--fps", args->fps, "Output sample rate (default: the file's)")
      ->check(CLI::Range(0.0, 1000.0));
  cmd->add_option("--frames", args->frames, "Only the first N output samples (0 = all)")
      ->check(kNonNegative);
  cmd->add_option("--gltf", args->gltf, "Write the retargeted model as animated glTF (.glb)");
  cmd->add_option("--bvh", args->bvh, "Write the model's motion as BVH");
  cmd->add_option("--bvh-up", args->bvh_up, "Up axis of the written BVH: y (cm, Blender) or z (m)")
      ->check(CLI::IsMember({"y", "z"}));
  cmd->add_flag("--json", args->json, "One JSON document on stdout");
  cmd->callback([args, exit_code] { *exit_code = run_retarget(*args); });
}

}  // namespace
FVV_REGISTER_COMMAND(31, add_motion_retarget);
}  // namespace fvv::cli
