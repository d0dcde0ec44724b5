#include "trigger/trigger.h"

#include "core/registry.h"

namespace fvv::trigger {
namespace {

// The built-in backends are listed here (a static library's self-registering objects would be
// dropped by the linker when nothing else refers to them).
Registry<TriggerFactory>& registry() {
  static Registry<TriggerFactory> r({
      {"sim", detail::make_sim_trigger},
#ifdef FVV_HAVE_GPIOD
      {"gpiod", detail::make_gpiod_trigger},
#endif
#ifdef FVV_HAVE_LIBUSB
      {"usb", detail::make_usb_trigger},
#endif
  });
  return r;
}

}  // namespace

void register_trigger(std::string name, TriggerFactory factory) {
  registry().add(std::move(name), std::move(factory));
}

std::vector<std::string> trigger_backends() { return registry().names(); }

Result<std::unique_ptr<Trigger>> create_trigger(std::string_view backend,
                                                const TriggerOptions& options) {
  auto factory = registry().find(backend);
  if (!factory) {
    return make_error(ErrorCode::kNotFound,
                      "trigger backend '{}' is not in this build (it has: {})", backend,
                      registry().joined_names());
  }
  if (!(options.rate_hz > 0) || options.rate_hz > 10000) {
    return make_error(ErrorCode::kInvalidArgument, "trigger rate {} Hz: expected 0 < rate <= 10000",
                      options.rate_hz);
  }
  return (*factory)(options);
}

}  // namespace fvv::trigger
