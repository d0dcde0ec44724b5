// fvv texture SESSION: the free-viewpoint package (processor/texture/texture.h,
// core/fv_package.h): prepared camera textures, per-vertex visibility and blend weights.
#include <cstdio>
#include <memory>
#include <string>

#include "processor/cli_util.h"
#include "processor/commands.h"
#include "processor/process_state.h"
#include "processor/texture/texture.h"

namespace fvv::cli {
namespace {

struct TextureArgs {
  std::string session;
  std::string weighting = "eq2";
  bool json = false;
  texture::Options options;
  std::string poses, shape, out;
};

int run_texture(TextureArgs a) {
  auto session = Session::open(a.session);
  if (!session.ok()) return report_error(session.error().with_context("fvv texture"));
  auto weighting = texture::parse_weighting(a.weighting);
  if (!weighting.ok()) return report_error(weighting.error());
  a.options.weighting = *weighting;
  a.options.poses = a.poses;
  a.options.shape = a.shape;
  a.options.out = a.out;
  // What `fvv process` would have run: the session's own poses, shape, masks and package; or
  // another package in the session's place (the stage then is not done).
  const bool as_process = a.poses.empty() && a.shape.empty() && a.options.masks == "silhouettes" &&
                          a.options.leave_out.empty();
  const HandRunRecord record(session->folder(), "texture", "fvv texture",
                             !a.out.empty() ? HandRun::kElsewhere : as_process ? HandRun::kRecord : HandRun::kInvalidate);
  if (record.busy()) return report_error(record.busy_error());
  ProgressBar bar("texture", "frames");
  a.options.progress = [&bar](std::size_t done, std::size_t total) { bar.update(done, total); };
  std::fprintf(stderr, "fvv texture: %s (%s weighting%s)\n", a.session.c_str(), a.weighting.c_str(),
               a.weighting == "eq2" ? fmt::format(", alpha {}", a.options.alpha).c_str() : "");
  auto s = texture::texture_session(*session, a.options);
  if (!s.ok()) return report_error(s.error().with_context("fvv texture"));
  std::fprintf(stderr, "  %zu frames, %d vertices x %d cameras in %.1f s; %.1f %% of vertices seen "
               "by no camera (filled from neighbours)\n", s->frames, s->vertices, s->cameras,
               s->seconds, 100 * s->unseen_vertex_fraction);
  std::fprintf(stderr, "  per frame: weights %.1f KB + textures %.1f KB = %.1f KB, against %.1f KB "
               "of raw camera frames (%.1f %%); wrote %s\n", s->weight_bytes_per_frame / 1e3,
               s->texture_bytes_per_frame / 1e3,
               (s->weight_bytes_per_frame + s->texture_bytes_per_frame) / 1e3,
               s->raw_bytes_per_frame / 1e3,
               100 * (s->weight_bytes_per_frame + s->texture_bytes_per_frame) / s->raw_bytes_per_frame,
               s->folder.c_str());
  if (a.json) {
    print_json({{"session", a.session}, {"folder", s->folder.string()}, {"frames", s->frames},
                {"vertices", s->vertices}, {"cameras", s->cameras}, {"seconds", s->seconds},
                {"unseen_vertex_fraction", s->unseen_vertex_fraction},
                {"bytes_per_frame", {{"weights", s->weight_bytes_per_frame},
                                     {"textures", s->texture_bytes_per_frame},
                                     {"raw_cameras", s->raw_bytes_per_frame}}}});
  }
  record.done();
  return 0;
}

void add_texture_command(CLI::App& app, int* exit_code) {
  auto a = std::make_shared<TextureArgs>();
  auto* cmd = app.add_subcommand(
      "texture", "Per-vertex camera blend weights and prepared camera textures -> SESSION/texture/ "
                 "(the free-viewpoint package)");
  cmd->add_option("SESSION", a->session, "Session folder")->required();
  cmd->add_option("--weighting", a->weighting, "eq2 (the paper's equation 2), eq1 or nearest")
      ->capture_default_str();
  cmd->add_option("--alpha", a->options.alpha, "Equation (2)'s exponent")->capture_default_str();
  cmd->add_option("--displacement", a->options.displacement_px,
                  "Displaced views of the visibility test, pixels (0: none)")->capture_default_str();
  cmd->add_option("--grow", a->options.grow_px, "Pixels the foreground colours grow outward")
      ->capture_default_str();
  cmd->add_option("--masks", a->options.masks, "silhouettes or truth (simulated sessions)")
      ->capture_default_str();
  cmd->add_option("--leave-out", a->options.leave_out, "A camera that gets no weight");
  cmd->add_flag("--no-reclaim", [a](std::int64_t) { a->options.model_reclaims_shadow = false; },
                "Cut the textures with the silhouettes as they are (by default pixels the shadow "
                "test gave to the studio are the actor's inside the posed model)");
  cmd->add_option("--poses", a->poses, "Poses file (default SESSION/poses.jsonl)");
  cmd->add_option("--shape", a->shape, "Shape file (default SESSION/shape.json)");
  cmd->add_option("--out", a->out, "Package folder (default SESSION/texture)");
  cmd->add_flag("--json", a->json, "Print a summary as JSON on stdout");
  cmd->callback([a, exit_code] { *exit_code = run_texture(*a); });
}

}  // namespace

FVV_REGISTER_COMMAND(76, add_texture_command);

}  // namespace fvv::cli
