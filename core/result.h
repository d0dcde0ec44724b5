// Result<T>: expected failures as values (a camera that vanished, a malformed file, a full disk).
// Shaped like C++23 std::expected so that it can be swapped for it later. Broken invariants are
// not Results: they are FVV_CHECK failures that abort (a daemon is then restarted by systemd).
#pragma once

#include <cstdio>
#include <cstdlib>
#include <cstddef>
#include <string>
#include <string_view>
#include <utility>
#include <variant>

#include <fmt/format.h>

namespace fvv {

enum class ErrorCode {
  kInvalidArgument,  // the caller passed something malformed (bad flag, bad identifier)
  kNotFound,         // a file, camera, device or key does not exist
  kIo,               // reading or writing failed (errno text in the message)
  kParse,            // a file's contents are malformed (message names file and line)
  kCorrupt,          // a binary file failed a checksum or structural check
  kUnsupported,      // valid input that this build cannot handle
  kOutOfRange,       // a value outside its documented range
  kBusy,             // a resource is in use (device opened elsewhere, take running)
  kTimeout,          // a peer or device did not answer in time
  kNoSpace,          // disk full
  kInternal,         // an unexpected library failure (OpenCV, GL) reported as a value
};

const char* to_string(ErrorCode code);

// An error: a code a program can branch on and a message a person can act on. Messages say what
// went wrong and what to do, e.g. "calibration.json: line 3: missing key 'K'; re-run fvv calibrate".
struct Error {
  ErrorCode code = ErrorCode::kInternal;
  std::string message;

  // Returns a copy with "context: " put in front of the message.
  Error with_context(const std::string& context) const {
    return Error{code, context + ": " + message};
  }
};

template <typename... Args>
Error make_error(ErrorCode code, fmt::format_string<Args...> format, Args&&... args) {
  return Error{code, fmt::format(format, std::forward<Args>(args)...)};
}

// Text from a file or a command line made safe to put inside a one-line error message: in single
// quotes, at most `max_chars` characters ("..." after), non-printable bytes (a byte-order mark,
// a carriage return, binary) shown as '?'.
std::string quote(std::string_view text, std::size_t max_chars = 40);

// Wraps an Error so that `return unexpected(err)` reads as in std::expected.
struct Unexpected {
  Error error;
};
inline Unexpected unexpected(Error e) { return Unexpected{std::move(e)}; }

template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::in_place_index<0>, std::move(value)) {}   // NOLINT: implicit
  Result(Error error) : v_(std::in_place_index<1>, std::move(error)) {}  // NOLINT: implicit
  Result(Unexpected u) : v_(std::in_place_index<1>, std::move(u.error)) {}  // NOLINT

  bool ok() const { return v_.index() == 0; }
  explicit operator bool() const { return ok(); }

  // Accessing the value of a failed Result is a bug: it aborts with the error's message.
  T& value() & { check(); return std::get<0>(v_); }
  const T& value() const& { check(); return std::get<0>(v_); }
  T&& value() && { check(); return std::get<0>(std::move(v_)); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T value_or(T fallback) const { return ok() ? std::get<0>(v_) : std::move(fallback); }

  const Error& error() const {
    if (ok()) {
      std::fprintf(stderr, "fvv: Result::error() called on a value\n");
      std::abort();
    }
    return std::get<1>(v_);
  }

 private:
  void check() const {
    if (!ok()) {
      std::fprintf(stderr, "fvv: unchecked error: %s\n", std::get<1>(v_).message.c_str());
      std::abort();
    }
  }
  std::variant<T, Error> v_;
};

template <>
class [[nodiscard]] Result<void> {
 public:
  Result() = default;
  Result(Error error) : error_(std::move(error)), ok_(false) {}      // NOLINT: implicit
  Result(Unexpected u) : error_(std::move(u.error)), ok_(false) {}  // NOLINT: implicit
  bool ok() const { return ok_; }
  explicit operator bool() const { return ok_; }
  const Error& error() const { return error_; }

 private:
  Error error_;
  bool ok_ = true;
};

using Status = Result<void>;

}  // namespace fvv

// Returns the error of a failed Result from the enclosing function.
#define FVV_TRY(expr)                                  \
  do {                                                 \
    auto&& fvv_try_result_ = (expr);                   \
    if (!fvv_try_result_.ok()) return fvv_try_result_.error(); \
  } while (0)

#define FVV_CONCAT_INNER_(a, b) a##b
#define FVV_CONCAT_(a, b) FVV_CONCAT_INNER_(a, b)
// FVV_ASSIGN_OR_RETURN(auto x, f()); declares x from a Result's value or returns its error.
#define FVV_ASSIGN_OR_RETURN(decl, expr) \
  FVV_ASSIGN_OR_RETURN_IMPL_(FVV_CONCAT_(fvv_aor_, __LINE__), decl, expr)
#define FVV_ASSIGN_OR_RETURN_IMPL_(tmp, decl, expr) \
  auto tmp = (expr);                                \
  if (!tmp.ok()) return tmp.error();                \
  decl = std::move(tmp).value()

// A broken invariant (a bug, never bad input): print where and abort.
#define FVV_CHECK(cond)                                                                  \
  do {                                                                                   \
    if (!(cond)) {                                                                       \
      std::fprintf(stderr, "fvv: check failed at %s:%d: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                      \
    }                                                                                    \
  } while (0)
