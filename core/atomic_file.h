// Whole-file reads and atomic whole-file writes for small text files (calibration.json,
// session.json, exported YAML).
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>
#include <utility>

#include "core/result.h"

namespace fvv {

// Writes `contents` to `path` so that a reader sees either the old file or the complete new one,
// never a torn one, even if the process dies or the machine loses power: the bytes go to a
// temporary file in the same folder ("<name>.tmp.XXXXXX", created 0644 minus umask), which is
// fsync'ed and renamed over `path`; then the folder is fsync'ed. The temporary file is removed on
// failure. Errors: kNotFound when the folder does not exist, kNoSpace when the disk is full, kIo
// otherwise; messages name the path and carry the errno text. With `durable` false the two
// fsyncs are left out (a picture among hundreds: still never torn, but a power cut may lose it).
Status write_file_atomically(const std::filesystem::path& path, std::string_view contents,
                             bool durable = true);

// Puts the folder `staged` (complete, written beside `target`: same parent) in place of the
// folder `target`, so that a failed run that wrote `staged` never touches `target`: `target`
// (when present) is renamed aside to ".<name>.old", `staged` renamed to `target`, the old one
// removed; if the second rename fails the old folder is renamed back. kIo naming the paths.
Status replace_folder(const std::filesystem::path& staged, const std::filesystem::path& target);

// A file or folder being written under a temporary name: removed (recursively) when this goes
// out of scope unless keep() was called once it is complete and in place, so that a command
// that fails half way leaves nothing behind.
class StagedPath {
 public:
  explicit StagedPath(std::filesystem::path path) : path_(std::move(path)) {}
  StagedPath(const StagedPath&) = delete;
  StagedPath& operator=(const StagedPath&) = delete;
  ~StagedPath();
  void keep() { keep_ = true; }

 private:
  std::filesystem::path path_;
  bool keep_ = false;
};

// Reads a whole file. kNotFound when it does not exist, kIo when it cannot be read, kOutOfRange
// when it is larger than `max_bytes` (so that a wrong path to a huge file fails fast).
Result<std::string> read_file(const std::filesystem::path& path,
                              std::size_t max_bytes = std::size_t{64} << 20);

// Reads a secret (a bearer token) from `path`, surrounding whitespace removed. `key` names the
// setting in the errors ("api.token_file"). kInvalidArgument when the file is readable or
// writable by group or others (the message says to chmod 600) or empty; kNotFound / kIo.
Result<std::string> read_secret_file(const std::filesystem::path& path, std::string_view key);

// CRC-32C (core/crc32c.h) of a whole file, read in 1 MiB pieces (any size, little memory).
// kIo naming the path when it cannot be read.
Result<std::uint32_t> file_crc32c(const std::filesystem::path& path);

// The file name's extension with its dot, in lower case (".png" for "Frame.PNG", "" for none):
// how the writers decide a file's kind from the name a user gave it.
std::string lowercase_extension(const std::filesystem::path& path);

}  // namespace fvv
