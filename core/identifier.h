// Identifiers that become file or folder names: session ids, camera ids, host names in a rig.
// ARCHITECTURE.md fixes their shape: [A-Za-z0-9][A-Za-z0-9._-]{0,63}. That excludes "", ".", "..",
// path separators, spaces and anything outside ASCII, so an identifier is always safe to append
// to a folder path and to print.
#pragma once

#include <filesystem>
#include <string_view>

#include "core/result.h"

namespace fvv {

// Longest identifier that check_identifier accepts, in characters.
inline constexpr std::size_t kMaxIdentifierLength = 64;

// True if `id` matches [A-Za-z0-9][A-Za-z0-9._-]{0,63}.
bool is_identifier(std::string_view id);

// Returns kInvalidArgument when `id` is not an identifier. `what` names the thing in the message
// ("camera id", "session id"): e.g. "camera id 'cam 0': character ' ' at position 3 is not allowed;
// use letters, digits, '.', '_' or '-' (first character a letter or digit, at most 64 in all)".
// Non-printable characters are shown as \xNN so that the message is always one printable line.
Status check_identifier(std::string_view what, std::string_view id);

// A file's path inside a session as the capture daemon's API names it ("cam0.frames",
// "background/cam0.frames"): '/'-separated identifiers (so no "..", no leading '/', no hidden
// files), at most 4 deep. kInvalidArgument otherwise. The daemon checks the paths it is asked
// for with it and the rig coordinator the paths a host lists, before writing them.
Result<std::filesystem::path> session_relative_path(std::string_view text);

// A session id for a take started now: "take-YYYYMMDD-HHMMSS" (UTC).
std::string default_take_id();

}  // namespace fvv
