// fvv model info|export: the generic body model.
#include <cstdio>
#include <filesystem>
#include <array>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/body_model.h"
#include "core/mesh_io.h"
#include "core/builtin_motion.h"
#include "core/fv_package.h"
#include "core/poses_io.h"
#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/texture/bake.h"

namespace fvv::cli {
namespace {

using body::BodyModel;

struct ModelOptions {
  bool json = false;
  double resolution = 1.0;
  std::string pose = "default";
  std::string obj, gltf, preview;
  std::string animate;  // "builtin" or a poses.jsonl file: an animated glTF
  std::string shape;    // shape.json (fvv track writes one) for the model
  std::string package;  // SESSION/texture: colours (and, unless given, shape, poses, fps)
  int bake_frames = 60;
  double fps = 15;
};

Result<body::Pose> named_pose(const BodyModel& model, const std::string& name) {
  if (name == "rest") return model.rest_pose();
  if (name == "default") return model.default_pose();
  if (name == "init") return model.initialization_pose();
  return make_error(ErrorCode::kInvalidArgument, "unknown pose '{}': use rest, default or init",
                    name);
}

int run_info(const ModelOptions& o) {
  const BodyModel model = BodyModel::generic({o.resolution});
  if (o.json) {
    nlohmann::json doc;
    doc["segments"] = nlohmann::json::array();
    for (int s = 0; s < body::kNumSegments; ++s) doc["segments"].push_back(body::segment_name(s));
    doc["joints"] = nlohmann::json::array();
    for (int j = 0; j < body::kNumJoints; ++j) doc["joints"].push_back(body::joint_name(j));
    doc["dof"] = body::kNumPoseParams;
    doc["params"] = nlohmann::json::array();
    for (int p = 0; p < body::kNumPoseParams; ++p) doc["params"].push_back(body::param_name(p));
    doc["triangles"] = model.num_triangles();
    doc["vertices"] = model.num_vertices();
    doc["evaluation_joints"] = nlohmann::json::array();
    for (int j : body::evaluation_joints()) doc["evaluation_joints"].push_back(body::joint_name(j));
    print_json(doc);
    return 0;
  }
  std::fprintf(stderr, "fvv body model (generic, resolution %.2f): %d segments, %d joints, "
               "%d pose parameters, %d triangles, %d vertices\n\n",
               o.resolution, body::kNumSegments, body::kNumJoints, body::kNumPoseParams,
               model.num_triangles(), model.num_vertices());
  std::fprintf(stderr, "  %-12s %-12s %-11s %9s %9s\n", "segment", "parent", "joint",
               "bone (m)", "triangles");
  for (int s = 0; s < body::kNumSegments; ++s) {
    const int p = body::segment_parent(s);
    const int j = s < 4 ? s : s + 1;
    std::fprintf(stderr, "  %-12s %-12s %-11s %9.3f %9zu\n",
                 std::string(body::segment_name(s)).c_str(),
                 p < 0 ? "-" : std::string(body::segment_name(p)).c_str(),
                 std::string(body::joint_name(j)).c_str(), model.bone_length(s),
                 model.segment_mesh(s).triangles.size());
  }
  std::fprintf(stderr, "\n  pose parameters:\n");
  for (int p = 0; p < body::kNumPoseParams; ++p) {
    std::fprintf(stderr, "    %2d %-16s%s", p, std::string(body::param_name(p)).c_str(),
                 p % 4 == 3 ? "\n" : "");
  }
  std::fprintf(stderr, "\n");
  return 0;
}

int run_export(const ModelOptions& o) {
  if (o.obj.empty() && o.gltf.empty() && o.preview.empty()) {
    return report_error(make_error(ErrorCode::kInvalidArgument,
                                   "nothing to export: give --obj, --gltf and/or --preview"));
  }
  if (!o.gltf.empty()) {  // before the work: a misnamed output is refused now, not after it
    if (auto b = body::gltf_is_binary(o.gltf); !b.ok()) return report_error(b.error().with_context("--gltf"));
  }
  {  // one file named for two outputs: the second would silently replace the first
    const std::vector<std::pair<const char*, std::string>> outs = {{"--obj", o.obj}, {"--gltf", o.gltf}, {"--preview", o.preview}};
    for (std::size_t i = 0; i < outs.size(); ++i) {
      for (std::size_t k = i + 1; k < outs.size(); ++k) {
        if (!outs[i].second.empty() && !outs[k].second.empty() &&
            std::filesystem::absolute(outs[i].second).lexically_normal() ==
                std::filesystem::absolute(outs[k].second).lexically_normal()) {
          return report_error(make_error(ErrorCode::kInvalidArgument, "{} and {} name the same file {}: give each its own",
                                         outs[i].first, outs[k].first, outs[i].second));
        }
      }
    }
  }
  if (!o.animate.empty() && o.gltf.empty()) {
    return report_error(make_error(ErrorCode::kInvalidArgument,
                                   "--animate makes an animated glTF: give --gltf (OBJ and the preview are one pose)"));
  }
  BodyModel model = BodyModel::generic({o.resolution});
  std::optional<FvPackage> package;
  std::vector<std::array<float, 3>> colors;
  if (!o.package.empty()) {
    if (o.gltf.empty() && o.preview.empty()) {
      return report_error(make_error(ErrorCode::kInvalidArgument,
                                     "--package colours a glTF or a preview: give --gltf OUT.glb "
                                     "and/or --preview OUT.png"));
    }
    auto p = read_fv_package(o.package);
    if (!p.ok()) return report_error(p.error().with_context("--package"));
    package = std::move(*p);
    model = package->model();
    ProgressBar bar("baking colours", "frames");
    auto baked = texture::bake_vertex_colors(o.package, o.bake_frames,
                                             [&bar](int done, int total) { bar.update(done, total); });
    if (!baked.ok()) return report_error(baked.error().with_context("--package"));
    colors = std::move(baked->colors);
    std::fprintf(stderr, "baked vertex colours from %d frames of %s: %zu of %zu vertices seen, "
                 "%zu filled from neighbours\n", baked->frames_used, o.package.c_str(),
                 baked->vertices_seen, colors.size(), baked->vertices_filled);
  }
  if (!o.shape.empty()) {
    auto shape = read_shape_json(o.shape);
    if (!shape.ok()) return report_error(shape.error());
    model.set_shape(*shape);
  }
  auto pose = named_pose(model, o.pose);
  if (!pose.ok()) return report_error(pose.error());
  if (!o.obj.empty()) {
    if (auto st = body::write_obj(model.posed_mesh(*pose), o.obj); !st.ok()) {
      return report_error(st.error());
    }
    std::fprintf(stderr, "wrote %s\n", o.obj.c_str());
  }
  if (!o.gltf.empty()) {
    std::vector<body::Pose> poses = {*pose};
    double fps = 0;
    if (o.animate == "builtin") {
      poses = body::builtin_walk(model, {o.fps, 6.0, 1.0});
      fps = o.fps;
    } else if (!o.animate.empty()) {
      auto records = read_poses_jsonl(o.animate);
      if (!records.ok()) return report_error(records.error());
      if (records->empty()) {
        return report_error(make_error(ErrorCode::kInvalidArgument, "{}: no poses", o.animate));
      }
      poses.clear();
      for (const auto& r : *records) poses.push_back(r.params);
      fps = o.fps;
    } else if (package) {  // the package's own motion at its capture rate
      poses.clear();
      for (const auto& f : package->frames) poses.push_back(f.params);
      fps = package->fps > 0 ? package->fps : o.fps;
    }
    if (auto st = body::write_gltf(model, poses, fps, o.gltf, colors); !st.ok()) {
      return report_error(st.error());
    }
    std::fprintf(stderr, "wrote %s (%zu frame%s)\n", o.gltf.c_str(), poses.size(),
                 poses.size() == 1 ? "" : "s");
  }
  if (!o.preview.empty()) {
    const cv::Mat img = body::render_preview(model, *pose, 800, 600, colors);
    if (auto st = write_picture(o.preview, img); !st.ok()) return report_error(st.error());
    std::fprintf(stderr, "wrote %s\n", o.preview.c_str());
  }
  return 0;
}

void add_model_command(CLI::App& app, int* exit_code) {
  auto opts = std::make_shared<ModelOptions>();
  auto* model = app.add_subcommand("model", "The body model: segments, joints, pose parameters");
  model->require_subcommand(1);

  auto* info = model->add_subcommand("info", "Print segments, joints, degrees of freedom, triangles");
  info->add_flag("--json", opts->json, "One JSON document on stdout");
  info->add_option("--resolution", opts->resolution, "Mesh resolution factor (1 = ~20k triangles)")
      ->check(CLI::Range(0.1, 4.0))->capture_default_str();
  info->callback([opts, exit_code] { *exit_code = run_info(*opts); });

  auto* exp = model->add_subcommand("export", "Write the posed generic model as OBJ, glTF or a picture");
  exp->add_option("--obj", opts->obj, "Wavefront OBJ output (metres, +Z up)");
  exp->add_option("--gltf", opts->gltf, "glTF 2.0 output (.glb binary or .gltf)");
  exp->add_option("--preview", opts->preview, "PNG picture of front and side views");
  exp->add_option("--pose", opts->pose, "rest, default or init (section 5.2 initialization pose)")
      ->check(CLI::IsMember({"rest", "default", "init"}))->capture_default_str();
  exp->add_option("--resolution", opts->resolution, "Mesh resolution factor (1 = ~20k triangles)")
      ->check(CLI::Range(0.1, 4.0))->capture_default_str();
  exp->add_option("--animate", opts->animate,
                  "An animated glTF: 'builtin' (the built-in walk) or a poses.jsonl (fvv track's)");
  exp->add_option("--shape", opts->shape, "The model's shape from a shape.json (fvv track's)");
  exp->add_option("--package", opts->package,
                  "Colour the glTF from a free-viewpoint package (SESSION/texture, fvv texture's): "
                  "per-vertex colours baked from its camera textures and weights; its shape, and its "
                  "poses at its rate as the animation unless --animate is given");
  exp->add_option("--bake-frames", opts->bake_frames,
                  "Package frames averaged into the colours (spread over the take)")
      ->check(CLI::Range(1, 100000))
      ->capture_default_str();
  exp->add_option("--fps", opts->fps, "Frame rate of the animation")->check(CLI::Range(1.0, 240.0))
      ->capture_default_str();
  exp->callback([opts, exit_code] { *exit_code = run_export(*opts); });
}

}  // namespace
FVV_REGISTER_COMMAND(20, add_model_command);
}  // namespace fvv::cli
