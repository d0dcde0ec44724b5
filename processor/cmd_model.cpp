// fvv model info|export: the generic body model.
#include "processor/cli_util.h"
#include "processor/commands.h"

namespace fvv::cli {
namespace {

void add_model_command(CLI::App& app, int* exit_code) {
  auto* model = app.add_subcommand("model", "The body model: segments, joints, pose parameters");
  model->require_subcommand(1);
  auto* info = model->add_subcommand("info", "Print segments, joints, degrees of freedom, triangles");
  auto* json = new bool(false);
  info->add_flag("--json", *json, "One JSON document on stdout");
  info->callback([exit_code] { *exit_code = 0; });
}

}  // namespace
FVV_REGISTER_COMMAND(20, add_model_command);
}  // namespace fvv::cli
