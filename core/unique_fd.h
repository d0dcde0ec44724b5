// UniqueFd: a move-only owner of a POSIX file descriptor, closed when the owner goes away
// (CONVENTIONS.md rule 5; after libcamera's UniqueFD). -1 means "none".
#pragma once

#include <unistd.h>

#include <cerrno>
#include <utility>

namespace fvv {

class UniqueFd {
 public:
  UniqueFd() = default;
  // Takes ownership of `fd` (-1 for none).
  explicit UniqueFd(int fd) : fd_(fd) {}
  UniqueFd(const UniqueFd&) = delete;
  UniqueFd& operator=(const UniqueFd&) = delete;
  UniqueFd(UniqueFd&& other) noexcept : fd_(other.release()) {}
  UniqueFd& operator=(UniqueFd&& other) noexcept {
    if (this != &other) reset(other.release());
    return *this;
  }
  ~UniqueFd() { reset(); }

  int get() const { return fd_; }
  bool valid() const { return fd_ >= 0; }
  // Gives up ownership without closing; returns the descriptor.
  int release() { return std::exchange(fd_, -1); }
  // Closes the owned descriptor (errors ignored: use close() to see them) and takes `fd`.
  void reset(int fd = -1) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = fd;
  }
  // Closes the descriptor; returns 0 or the errno of close(2). The descriptor is released
  // either way (Linux closes it even when close fails).
  int close() {
    if (fd_ < 0) return 0;
    const int r = ::close(std::exchange(fd_, -1));
    return r == 0 ? 0 : errno;
  }

 private:
  int fd_ = -1;
};

}  // namespace fvv
