#include "core/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <vector>

#include "core/crc32c.h"

namespace fvv {
namespace {

Error errno_error(int err, std::string_view what, const std::filesystem::path& path) {
  const ErrorCode code = err == ENOSPC || err == EDQUOT ? ErrorCode::kNoSpace
                         : err == ENOENT                ? ErrorCode::kNotFound
                                                        : ErrorCode::kIo;
  return make_error(code, "{}: {}: {}", path.string(), what, std::strerror(err));
}

// Closes the descriptor and removes the temporary file unless released.
class TempFile {
 public:
  TempFile(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;
  ~TempFile() {
    if (fd_ >= 0) ::close(fd_);
    if (!path_.empty()) ::unlink(path_.c_str());
  }
  int fd() const { return fd_; }
  // Closes the descriptor; returns errno on failure, 0 on success.
  int close() {
    const int r = ::close(fd_);
    fd_ = -1;
    return r == 0 ? 0 : errno;
  }
  void keep() { path_.clear(); }

 private:
  int fd_;
  std::string path_;
};

}  // namespace

StagedPath::~StagedPath() {
  std::error_code ec;
  if (!keep_ && !path_.empty()) std::filesystem::remove_all(path_, ec);
}

Status write_file_atomically(const std::filesystem::path& path, std::string_view contents,
                             bool durable) {
  if (path.filename().empty()) {
    return make_error(ErrorCode::kInvalidArgument, "'{}' names a folder, not a file",
                      path.string());
  }
  const std::filesystem::path folder =
      path.parent_path().empty() ? std::filesystem::path(".") : path.parent_path();
  std::string pattern = path.string() + ".tmp.XXXXXX";
  std::vector<char> name(pattern.begin(), pattern.end());
  name.push_back('\0');
  const int fd = ::mkstemp(name.data());
  if (fd < 0) return errno_error(errno, "cannot create a temporary file beside it", path);
  TempFile temp(fd, name.data());
  // mkstemp creates 0600; a calibration or session file should be readable like any other.
  const mode_t mask = ::umask(0);
  ::umask(mask);
  if (::fchmod(fd, 0644 & ~mask) != 0) return errno_error(errno, "fchmod", path);

  const char* p = contents.data();
  std::size_t left = contents.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      return errno_error(errno, "write", path);
    }
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  if (durable && ::fsync(fd) != 0) return errno_error(errno, "fsync", path);
  if (const int err = temp.close(); err != 0) return errno_error(err, "close", path);
  if (::rename(name.data(), path.c_str()) != 0) return errno_error(errno, "rename", path);
  temp.keep();
  if (!durable) return {};
  // Make the rename itself durable.
  const int dir = ::open(folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir >= 0) {
    const int r = ::fsync(dir);
    const int err = errno;
    ::close(dir);
    if (r != 0 && err != EINVAL) return errno_error(err, "fsync of the folder", path);
  }
  return {};
}

Result<std::string> read_secret_file(const std::filesystem::path& path, std::string_view key) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    return make_error(errno == ENOENT ? ErrorCode::kNotFound : ErrorCode::kIo, "{} {}: {}", key,
                      path.string(), std::strerror(errno));
  }
  if ((st.st_mode & 077) != 0) {
    return make_error(ErrorCode::kInvalidArgument, "{} {}: mode {:04o} lets others read it; chmod 600 {}",
                      key, path.string(), st.st_mode & 07777, path.string());
  }
  auto text = read_file(path, 64 << 10);
  if (!text.ok()) return text.error().with_context(std::string(key));
  const auto b = text->find_first_not_of(" \t\r\n"), e = text->find_last_not_of(" \t\r\n");
  if (b == std::string::npos) {
    return make_error(ErrorCode::kInvalidArgument, "{} {}: empty", key, path.string());
  }
  return text->substr(b, e - b + 1);
}

Result<std::string> read_file(const std::filesystem::path& path, std::size_t max_bytes) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    if (err == ENOENT) {
      return make_error(ErrorCode::kNotFound, "{}: no such file", path.string());
    }
    return errno_error(err, "cannot open", path);
  }
  struct stat st {};
  if (::fstat(fd, &st) != 0 || S_ISDIR(st.st_mode)) {
    const int err = S_ISDIR(st.st_mode) ? EISDIR : errno;
    ::close(fd);
    return errno_error(err, "cannot read", path);
  }
  std::string out;
  char buffer[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buffer, sizeof buffer);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      return errno_error(err, "read", path);
    }
    if (n == 0) break;
    if (out.size() + static_cast<std::size_t>(n) > max_bytes) {
      ::close(fd);
      return make_error(ErrorCode::kOutOfRange, "{}: larger than {} bytes; is this the right file?",
                        path.string(), max_bytes);
    }
    out.append(buffer, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return out;
}

Result<std::uint32_t> file_crc32c(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return make_error(ErrorCode::kIo, "{}: cannot open: {}", path.string(), std::strerror(errno));
  std::vector<std::uint8_t> buf(1 << 20);
  std::uint32_t crc = 0;
  while (in) {
    in.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(buf.size()));
    crc = crc32c_extend(crc, std::span(buf.data(), static_cast<std::size_t>(in.gcount())));
  }
  if (in.bad()) return make_error(ErrorCode::kIo, "{}: read error", path.string());
  return crc;
}

Status replace_folder(const std::filesystem::path& staged, const std::filesystem::path& target) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path old = target.parent_path() / ("." + target.filename().string() + ".old");
  fs::remove_all(old, ec);
  const bool had = fs::exists(target, ec);
  if (had) {
    fs::rename(target, old, ec);
    if (ec) {
      return make_error(ErrorCode::kIo, "{}: cannot move it aside for the new one ({}): {}",
                        target.string(), staged.string(), ec.message());
    }
  }
  fs::rename(staged, target, ec);
  if (ec) {
    const std::string why = ec.message();
    if (had) fs::rename(old, target, ec);
    return make_error(ErrorCode::kIo, "{}: cannot put {} in its place: {}", target.string(),
                      staged.string(), why);
  }
  fs::remove_all(old, ec);
  return {};
}

std::string lowercase_extension(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext;
}

}  // namespace fvv
