#include "core/json_util.h"

#include <fmt/format.h>

namespace fvv {

std::string describe_json_value(const nlohmann::json& v) {
  using json = nlohmann::json;
  switch (v.type()) {
    case json::value_t::null:
      return "null";
    case json::value_t::boolean:
      return v.get<bool>() ? "true" : "false";
    case json::value_t::string:
      return "the string " + v.dump();
    case json::value_t::number_integer:
    case json::value_t::number_unsigned:
    case json::value_t::number_float:
      return "the number " + v.dump();
    case json::value_t::object:
      return "an object";
    case json::value_t::array:
      return fmt::format("an array of {}", v.size());
    default:
      return "an unsupported value";
  }
}

}  // namespace fvv
