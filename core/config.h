// TOML configuration files (toml++ underneath, not exposed): a parsed file and typed accessors
// whose errors say where the technician has to look, in the compiler's file:line form:
//
//   rig.toml:12: key 'hosts[2].port': expected an integer 1-65535, got "abc"
//   rig.toml:3:9: TOML syntax error: expected '=' after a key
//   daemon.toml:7: unknown key 'api.prot' (did you mean 'port'?); allowed: bind, port, token_file
//   daemon.toml:4: missing key 'trigger.backend' in [trigger]
//
// Key paths are dotted from the root, with 0-based indices into arrays of tables
// ("cameras[0].fps"). Errors are kParse (syntax, wrong type, unknown key), kNotFound (missing
// key, missing file), kOutOfRange (a number outside its range) or kInvalidArgument (a value that
// is well-typed but not acceptable, e.g. a bad identifier).
//
// Threads: a ConfigFile and its tables are immutable; they may be read from any thread.
#pragma once

#include <cstdint>
#include <filesystem>
#include <initializer_list>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"

namespace fvv {

namespace detail {
struct ConfigDoc;  // the parsed toml::table and the file's name (config.cpp)
}

// A table inside a ConfigFile: the root, a [section], or one entry of an [[array]]. Cheap to copy;
// it keeps its file alive.
class ConfigTable {
 public:
  // Dotted path of this table from the root ("api", "cameras[1]"); "" for the root.
  const std::string& path() const { return path_; }
  // The file's name as given to ConfigFile::load / parse.
  const std::string& source_name() const;
  // "file:line" of this table's header (just "file" when toml++ does not know the line).
  std::string location() const;
  bool has(std::string_view key) const;
  // "api.port" for key "port" in table "api".
  std::string key_path(std::string_view key) const;

  // Required values. Numbers are range-checked, inclusive; get_double also accepts integers.
  Result<std::string> get_string(std::string_view key) const;
  Result<std::int64_t> get_int(std::string_view key, std::int64_t min, std::int64_t max) const;
  Result<double> get_double(std::string_view key, double min, double max) const;
  // A number > min (exclusive) and <= max, for quantities that must be positive.
  Result<double> get_positive_double(std::string_view key, double max) const;
  Result<bool> get_bool(std::string_view key) const;
  Result<std::vector<std::string>> get_string_array(std::string_view key) const;
  // A string that must be one of `choices`: "expected one of gpiod, usb, sim, got \"gpio\"".
  Result<std::string> get_choice(std::string_view key,
                                 std::initializer_list<std::string_view> choices) const;
  // A string that must pass check_identifier(what, ...).
  Result<std::string> get_identifier(std::string_view key, std::string_view what) const;
  // A path; a relative one is taken relative to the folder of the config file (for parsed text,
  // relative to the current folder). Must not be empty.
  Result<std::filesystem::path> get_path(std::string_view key) const;

  // Optional values: `fallback` when the key is absent, the errors above when present but wrong.
  Result<std::string> get_string_or(std::string_view key, std::string fallback) const;
  Result<std::int64_t> get_int_or(std::string_view key, std::int64_t fallback, std::int64_t min,
                                  std::int64_t max) const;
  Result<double> get_double_or(std::string_view key, double fallback, double min, double max) const;
  Result<bool> get_bool_or(std::string_view key, bool fallback) const;
  Result<std::optional<std::filesystem::path>> get_optional_path(std::string_view key) const;

  // Sub-tables: [key] (kNotFound if absent) or nullopt if absent; [[key]] arrays of tables
  // (an empty vector if absent when `required` is false).
  Result<ConfigTable> get_table(std::string_view key) const;
  Result<std::optional<ConfigTable>> find_table(std::string_view key) const;
  Result<std::vector<ConfigTable>> get_table_array(std::string_view key, bool required) const;

  // kParse naming the first key of this table that is not in `allowed`, with a suggestion when
  // one of the allowed keys is within two edits of it (typos matter in a studio).
  Status check_keys(std::initializer_list<std::string_view> allowed) const;
  // kParse naming the key when it is present: for keys valid only in some configurations
  // ("key 'trigger.chip' is only valid with backend \"gpiod\"").
  Status reject_key(std::string_view key, std::string_view why) const;

  // An error about a key's value, located like the accessors' errors:
  // "file:line: key 'path.key': message". Uses the table's line when the key is absent.
  Error error(std::string_view key, std::string_view message,
              ErrorCode code = ErrorCode::kInvalidArgument) const;

 private:
  friend class ConfigFile;
  ConfigTable(std::shared_ptr<const detail::ConfigDoc> doc, const void* table, std::string path)
      : doc_(std::move(doc)), table_(table), path_(std::move(path)) {}

  std::shared_ptr<const detail::ConfigDoc> doc_;
  const void* table_ = nullptr;  // a const toml::table* owned by doc_
  std::string path_;
};

// One parsed TOML file.
class ConfigFile {
 public:
  // kNotFound / kIo for the file, kParse with file:line:column for TOML syntax errors.
  static Result<ConfigFile> load(const std::filesystem::path& path);
  // The same from text; `source_name` stands for the file name in messages.
  static Result<ConfigFile> parse(std::string_view text, std::string source_name);

  ConfigTable root() const;
  const std::string& source_name() const;

 private:
  explicit ConfigFile(std::shared_ptr<const detail::ConfigDoc> doc) : doc_(std::move(doc)) {}
  std::shared_ptr<const detail::ConfigDoc> doc_;
};

}  // namespace fvv
