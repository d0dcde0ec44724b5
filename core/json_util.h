// Small helpers for reading JSON files with messages a person can act on.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace fvv {

// What a JSON value is, for "expected X, got Y" messages: "null", "true", "the string \"a\"",
// "the number 3", "an object", "an array of 2".
std::string describe_json_value(const nlohmann::json& value);

}  // namespace fvv
