#include "core/config.h"

#include <toml++/toml.h>

#include <algorithm>

#include "core/atomic_file.h"
#include "core/identifier.h"

namespace fvv {
namespace detail {

struct ConfigDoc {
  toml::table table;
  std::string source_name;
  std::filesystem::path folder;  // relative paths in the file are taken from here
};

}  // namespace detail

namespace {

const toml::table& table_of(const void* p) { return *static_cast<const toml::table*>(p); }

// A string as it may appear in a message: quoted, escaped, cut after 60 characters.
std::string quote_for_message(std::string_view s) {
  std::string out = "\"";
  std::size_t shown = 0;
  for (char c : s) {
    if (++shown > 60) {
      out += "...";
      break;
    }
    const auto u = static_cast<unsigned char>(c);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (u < 0x20 || u == 0x7f) {
      out += fmt::format("\\x{:02x}", u);
    } else {
      out += c;
    }
  }
  return out + "\"";
}

std::string describe(const toml::node& n) {
  if (const auto* s = n.as_string()) return quote_for_message(s->get());
  if (const auto* i = n.as_integer()) return std::to_string(i->get());
  // "{:#}" keeps the point: "expected an integer, got 320" read as a contradiction for 320.0.
  if (const auto* f = n.as_floating_point()) return fmt::format("{:#}", f->get());
  if (const auto* b = n.as_boolean()) return b->get() ? "true" : "false";
  if (n.is_array()) return "an array";
  if (n.is_table()) return "a table";
  return "a date/time";
}

std::string location(const std::string& name, const toml::source_region& source) {
  return source.begin.line > 0 ? fmt::format("{}:{}", name, source.begin.line) : name;
}

std::size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = up;
    }
  }
  return row[b.size()];
}

std::string range_text(std::int64_t min, std::int64_t max) {
  if (min >= 0) return fmt::format("{}-{}", min, max);
  return fmt::format("from {} to {}", min, max);
}

}  // namespace

// ---- ConfigFile ----------------------------------------------------------------------------

namespace {

Result<std::shared_ptr<detail::ConfigDoc>> parse_doc(std::string_view text, std::string name,
                                                     std::filesystem::path folder) {
  auto doc = std::make_shared<detail::ConfigDoc>();
  doc->source_name = std::move(name);
  doc->folder = std::move(folder);
  try {
    doc->table = toml::parse(text, std::string_view(doc->source_name));
  } catch (const toml::parse_error& e) {
    const auto& begin = e.source().begin;
    return make_error(ErrorCode::kParse, "{}:{}:{}: TOML syntax error: {}", doc->source_name,
                      begin.line, begin.column, e.description());
  }
  return doc;
}

}  // namespace

Result<ConfigFile> ConfigFile::load(const std::filesystem::path& path) {
  FVV_ASSIGN_OR_RETURN(const std::string text, read_file(path, std::size_t{4} << 20));
  FVV_ASSIGN_OR_RETURN(auto doc, parse_doc(text, path.string(), path.parent_path()));
  return ConfigFile(std::move(doc));
}

Result<ConfigFile> ConfigFile::parse(std::string_view text, std::string source_name) {
  FVV_ASSIGN_OR_RETURN(auto doc, parse_doc(text, std::move(source_name), {}));
  return ConfigFile(std::move(doc));
}

ConfigTable ConfigFile::root() const { return ConfigTable(doc_, &doc_->table, ""); }

const std::string& ConfigFile::source_name() const { return doc_->source_name; }

// ---- ConfigTable: helpers -------------------------------------------------------------------

const std::string& ConfigTable::source_name() const { return doc_->source_name; }

std::string ConfigTable::location() const {
  return fvv::location(doc_->source_name, table_of(table_).source());
}

bool ConfigTable::has(std::string_view key) const { return table_of(table_).contains(key); }

std::string ConfigTable::key_path(std::string_view key) const {
  return path_.empty() ? std::string(key) : fmt::format("{}.{}", path_, key);
}

Error ConfigTable::error(std::string_view key, std::string_view message, ErrorCode code) const {
  const toml::node* node = table_of(table_).get(key);
  const std::string where = node ? fvv::location(doc_->source_name, node->source()) : location();
  return make_error(code, "{}: key '{}': {}", where, key_path(key), message);
}

namespace {

// The node for `key` or a kNotFound error naming the table.
Result<const toml::node*> require(const ConfigTable& t, const toml::table& table,
                                  std::string_view key) {
  const toml::node* node = table.get(key);
  if (node) return node;
  if (t.path().empty()) {
    return make_error(ErrorCode::kNotFound, "{}: missing key '{}'", t.location(), key);
  }
  return make_error(ErrorCode::kNotFound, "{}: missing key '{}' in [{}]", t.location(),
                    t.key_path(key), t.path());
}

}  // namespace

// ---- ConfigTable: required values ---------------------------------------------------------

Result<std::string> ConfigTable::get_string(std::string_view key) const {
  FVV_ASSIGN_OR_RETURN(const toml::node* node, require(*this, table_of(table_), key));
  const auto* s = node->as_string();
  if (!s) return error(key, "expected a string, got " + describe(*node), ErrorCode::kParse);
  return s->get();
}

Result<std::int64_t> ConfigTable::get_int(std::string_view key, std::int64_t min,
                                          std::int64_t max) const {
  FVV_ASSIGN_OR_RETURN(const toml::node* node, require(*this, table_of(table_), key));
  const auto* i = node->as_integer();
  const std::string expected = "expected an integer " + range_text(min, max);
  if (!i) return error(key, expected + ", got " + describe(*node), ErrorCode::kParse);
  if (i->get() < min || i->get() > max) {
    return error(key, expected + ", got " + describe(*node), ErrorCode::kOutOfRange);
  }
  return i->get();
}

namespace {

Result<double> number_in(const ConfigTable& t, const toml::node& node, std::string_view key,
                         double min, double max, bool min_exclusive) {
  const std::string expected = min_exclusive
                                   ? fmt::format("expected a number > {} and <= {}", min, max)
                                   : fmt::format("expected a number from {} to {}", min, max);
  double v = 0.0;
  if (const auto* f = node.as_floating_point()) {
    v = f->get();
  } else if (const auto* i = node.as_integer()) {
    v = static_cast<double>(i->get());
  } else {
    return t.error(key, expected + ", got " + describe(node), ErrorCode::kParse);
  }
  const bool above = min_exclusive ? v > min : v >= min;
  if (!(above && v <= max)) {
    return t.error(key, expected + ", got " + describe(node), ErrorCode::kOutOfRange);
  }
  return v;
}

}  // namespace

Result<double> ConfigTable::get_double(std::string_view key, double min, double max) const {
  FVV_ASSIGN_OR_RETURN(const toml::node* node, require(*this, table_of(table_), key));
  return number_in(*this, *node, key, min, max, false);
}

Result<double> ConfigTable::get_positive_double(std::string_view key, double max) const {
  FVV_ASSIGN_OR_RETURN(const toml::node* node, require(*this, table_of(table_), key));
  return number_in(*this, *node, key, 0.0, max, true);
}

Result<bool> ConfigTable::get_bool(std::string_view key) const {
  FVV_ASSIGN_OR_RETURN(const toml::node* node, require(*this, table_of(table_), key));
  const auto* b = node->as_boolean();
  if (!b) {
    return error(key, "expected true or false, got " + describe(*node), ErrorCode::kParse);
  }
  return b->get();
}

Result<std::vector<std::string>> ConfigTable::get_string_array(std::string_view key) const {
  FVV_ASSIGN_OR_RETURN(const toml::node* node, require(*this, table_of(table_), key));
  const auto* array = node->as_array();
  if (!array) {
    return error(key, "expected an array of strings, got " + describe(*node), ErrorCode::kParse);
  }
  std::vector<std::string> out;
  for (std::size_t i = 0; i < array->size(); ++i) {
    const toml::node& element = *array->get(i);
    const auto* s = element.as_string();
    if (!s) {
      return make_error(ErrorCode::kParse, "{}: key '{}[{}]': expected a string, got {}",
                        fvv::location(doc_->source_name, element.source()), key_path(key), i,
                        describe(element));
    }
    out.push_back(s->get());
  }
  return out;
}

Result<std::string> ConfigTable::get_choice(std::string_view key,
                                            std::initializer_list<std::string_view> choices) const {
  FVV_ASSIGN_OR_RETURN(std::string value, get_string(key));
  for (std::string_view c : choices) {
    if (value == c) return value;
  }
  std::string list;
  for (std::string_view c : choices) list += fmt::format("{}{}", list.empty() ? "" : ", ", c);
  return error(key, fmt::format("expected one of {}, got {}", list, quote_for_message(value)),
               ErrorCode::kInvalidArgument);
}

Result<std::string> ConfigTable::get_identifier(std::string_view key, std::string_view what) const {
  FVV_ASSIGN_OR_RETURN(std::string value, get_string(key));
  if (auto s = check_identifier(what, value); !s.ok()) return error(key, s.error().message);
  return value;
}

Result<std::filesystem::path> ConfigTable::get_path(std::string_view key) const {
  FVV_ASSIGN_OR_RETURN(const std::string value, get_string(key));
  if (value.empty()) return error(key, "expected a path, got an empty string");
  if (value.find('\0') != std::string::npos) return error(key, "path contains a NUL character");
  const std::filesystem::path p(value);
  return p.is_absolute() ? p : doc_->folder / p;
}

// ---- ConfigTable: optional values ---------------------------------------------------------

Result<std::string> ConfigTable::get_string_or(std::string_view key, std::string fallback) const {
  if (!has(key)) return fallback;
  return get_string(key);
}

Result<std::int64_t> ConfigTable::get_int_or(std::string_view key, std::int64_t fallback,
                                             std::int64_t min, std::int64_t max) const {
  if (!has(key)) return fallback;
  return get_int(key, min, max);
}

Result<double> ConfigTable::get_double_or(std::string_view key, double fallback, double min,
                                          double max) const {
  if (!has(key)) return fallback;
  return get_double(key, min, max);
}

Result<bool> ConfigTable::get_bool_or(std::string_view key, bool fallback) const {
  if (!has(key)) return fallback;
  return get_bool(key);
}

Result<std::optional<std::filesystem::path>> ConfigTable::get_optional_path(
    std::string_view key) const {
  if (!has(key)) return std::optional<std::filesystem::path>();
  FVV_ASSIGN_OR_RETURN(std::filesystem::path p, get_path(key));
  return std::optional<std::filesystem::path>(std::move(p));
}

// ---- ConfigTable: tables -------------------------------------------------------------------

Result<ConfigTable> ConfigTable::get_table(std::string_view key) const {
  FVV_ASSIGN_OR_RETURN(const toml::node* node, require(*this, table_of(table_), key));
  const auto* t = node->as_table();
  if (!t) {
    return error(key, "expected a table ([" + key_path(key) + "]), got " + describe(*node),
                 ErrorCode::kParse);
  }
  return ConfigTable(doc_, t, key_path(key));
}

Result<std::optional<ConfigTable>> ConfigTable::find_table(std::string_view key) const {
  if (!has(key)) return std::optional<ConfigTable>();
  FVV_ASSIGN_OR_RETURN(ConfigTable t, get_table(key));
  return std::optional<ConfigTable>(std::move(t));
}

Result<std::vector<ConfigTable>> ConfigTable::get_table_array(std::string_view key,
                                                              bool required) const {
  if (!has(key) && !required) return std::vector<ConfigTable>();
  FVV_ASSIGN_OR_RETURN(const toml::node* node, require(*this, table_of(table_), key));
  const auto* array = node->as_array();
  const std::string expected = "expected an array of tables ([[" + key_path(key) + "]])";
  if (!array) return error(key, expected + ", got " + describe(*node), ErrorCode::kParse);
  std::vector<ConfigTable> out;
  for (std::size_t i = 0; i < array->size(); ++i) {
    const toml::node& element = *array->get(i);
    const auto* t = element.as_table();
    if (!t) {
      return make_error(ErrorCode::kParse, "{}: key '{}[{}]': {}, got {}",
                        fvv::location(doc_->source_name, element.source()), key_path(key), i,
                        expected, describe(element));
    }
    out.push_back(ConfigTable(doc_, t, fmt::format("{}[{}]", key_path(key), i)));
  }
  return out;
}

Status ConfigTable::check_keys(std::initializer_list<std::string_view> allowed) const {
  for (const auto& [key, node] : table_of(table_)) {
    const std::string_view name = key.str();
    if (std::find(allowed.begin(), allowed.end(), name) != allowed.end()) continue;
    std::string list, suggestion;
    std::size_t best = 3;
    for (std::string_view a : allowed) {
      list += fmt::format("{}{}", list.empty() ? "" : ", ", a);
      const std::size_t d = edit_distance(name, a);
      if (d < best) {
        best = d;
        suggestion = fmt::format(" (did you mean '{}'?)", a);
      }
    }
    const toml::source_region& where = key.source().begin.line > 0 ? key.source() : node.source();
    return make_error(ErrorCode::kParse, "{}: unknown key '{}'{}; allowed here: {}",
                      fvv::location(doc_->source_name, where), key_path(name), suggestion,
                      list.empty() ? "none" : list);
  }
  return {};
}

Status ConfigTable::reject_key(std::string_view key, std::string_view why) const {
  if (!has(key)) return {};
  return error(key, why, ErrorCode::kParse);
}

}  // namespace fvv
