#include "core/identifier.h"

#include <ctime>

#include <string>

namespace fvv {
namespace {

bool is_alnum(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9');
}
bool is_id_char(char c) { return is_alnum(c) || c == '.' || c == '_' || c == '-'; }

// The identifier as it may be shown in a message: printable ASCII kept, the rest as \xNN, and cut
// after 80 characters so that a megabyte of garbage does not become a megabyte of log.
std::string printable(std::string_view s) {
  std::string out;
  std::size_t shown = 0;
  for (char c : s) {
    if (++shown > 80) {
      out += "...";
      break;
    }
    const auto u = static_cast<unsigned char>(c);
    if (u >= 0x20 && u < 0x7f && c != '\\') {
      out += c;
    } else {
      out += fmt::format("\\x{:02x}", u);
    }
  }
  return out;
}

constexpr const char* kRule =
    "use letters, digits, '.', '_' or '-' (first character a letter or digit, at most 64 in all)";

}  // namespace

bool is_identifier(std::string_view id) {
  if (id.empty() || id.size() > kMaxIdentifierLength || !is_alnum(id.front())) return false;
  for (char c : id) {
    if (!is_id_char(c)) return false;
  }
  return true;
}

Status check_identifier(std::string_view what, std::string_view id) {
  if (id.empty()) {
    return make_error(ErrorCode::kInvalidArgument, "{} is empty; {}", what, kRule);
  }
  if (id.size() > kMaxIdentifierLength) {
    return make_error(ErrorCode::kInvalidArgument, "{} '{}' is {} characters long; {}", what,
                      printable(id), id.size(), kRule);
  }
  if (!is_alnum(id.front())) {
    return make_error(ErrorCode::kInvalidArgument, "{} '{}' must start with a letter or digit; {}",
                      what, printable(id), kRule);
  }
  for (std::size_t i = 0; i < id.size(); ++i) {
    if (!is_id_char(id[i])) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{} '{}': character '{}' at position {} is not allowed; {}", what,
                        printable(id), printable(id.substr(i, 1)), i + 1, kRule);
    }
  }
  return {};
}

Result<std::filesystem::path> session_relative_path(std::string_view text) {
  std::filesystem::path out;
  std::size_t start = 0;
  int depth = 0;
  while (start <= text.size()) {
    const std::size_t slash = text.find('/', start);
    const std::string_view part =
        text.substr(start, slash == std::string_view::npos ? std::string_view::npos : slash - start);
    FVV_TRY(check_identifier("file path component", part));
    out /= std::string(part);
    if (++depth > 4) {
      return make_error(ErrorCode::kInvalidArgument, "file path '{}': more than 4 folders deep",
                        printable(text));
    }
    if (slash == std::string_view::npos) break;
    start = slash + 1;
  }
  return out;
}

std::string default_take_id() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, "take-%Y%m%d-%H%M%S", &tm);
  return buf;
}

}  // namespace fvv
