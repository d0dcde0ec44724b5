#include "daemon/camera.h"

#include "core/registry.h"

namespace fvv::daemon {
namespace {

// Built-ins listed here (see trigger/trigger.cpp for why not by self-registering objects).
Registry<CameraFactory>& registry() {
  static Registry<CameraFactory> r({
      {"sim", detail::make_sim_camera},
#ifdef FVV_HAVE_ARAVIS
      {"aravis", detail::make_aravis_camera},
#endif
#ifdef FVV_HAVE_V4L2
      {"v4l2", detail::make_v4l2_camera},
#endif
  });
  return r;
}

}  // namespace

void register_camera(std::string name, CameraFactory factory) {
  registry().add(std::move(name), std::move(factory));
}

std::vector<std::string> camera_backends() { return registry().names(); }

Result<std::unique_ptr<Camera>> create_camera(const DaemonConfig::Camera& config,
                                              trigger::Trigger* trigger) {
  const std::string_view backend = to_string(config.backend);
  auto factory = registry().find(backend);
  if (!factory) {
    return make_error(ErrorCode::kNotFound,
                      "camera '{}': backend '{}' is not in this build (it has: {})", config.id,
                      backend, registry().joined_names());
  }
  return (*factory)(config, trigger);
}

}  // namespace fvv::daemon
