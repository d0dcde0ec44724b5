#include "core/frame_log.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/uio.h>
#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <ctime>

#include "core/crc32c.h"
#include "core/identifier.h"

namespace fvv {

// ---- Formats -------------------------------------------------------------------------------

namespace {

constexpr FrameFormat kAllFormats[] = {
    FrameFormat::kMono8,      FrameFormat::kRgb8,       FrameFormat::kBayerRggb8,
    FrameFormat::kBayerBggr8, FrameFormat::kBayerGrbg8, FrameFormat::kBayerGbrg8,
    FrameFormat::kMask1,
};

bool is_known_format_code(std::uint8_t code) {
  for (FrameFormat f : kAllFormats) {
    if (static_cast<std::uint8_t>(f) == code) return true;
  }
  return false;
}

}  // namespace

std::string_view to_string(FrameFormat format) {
  switch (format) {
    case FrameFormat::kMono8:
      return "mono8";
    case FrameFormat::kRgb8:
      return "rgb8";
    case FrameFormat::kBayerRggb8:
      return "bayer_rggb8";
    case FrameFormat::kBayerBggr8:
      return "bayer_bggr8";
    case FrameFormat::kBayerGrbg8:
      return "bayer_grbg8";
    case FrameFormat::kBayerGbrg8:
      return "bayer_gbrg8";
    case FrameFormat::kMask1:
      return "mask1";
  }
  return "unknown";
}

Result<FrameFormat> parse_frame_format(std::string_view name) {
  for (FrameFormat f : kAllFormats) {
    if (to_string(f) == name) return f;
  }
  return make_error(ErrorCode::kInvalidArgument,
                    "unknown frame format '{}': use mono8, rgb8, bayer_rggb8, bayer_bggr8, "
                    "bayer_grbg8, bayer_gbrg8 or mask1",
                    name);
}

FrameFormat to_frame_format(PixelFormat format) {
  switch (format) {
    case PixelFormat::kMono8:
      return FrameFormat::kMono8;
    case PixelFormat::kRgb8:
      return FrameFormat::kRgb8;
    case PixelFormat::kBayerRggb8:
      return FrameFormat::kBayerRggb8;
    case PixelFormat::kBayerBggr8:
      return FrameFormat::kBayerBggr8;
    case PixelFormat::kBayerGrbg8:
      return FrameFormat::kBayerGrbg8;
    case PixelFormat::kBayerGbrg8:
      return FrameFormat::kBayerGbrg8;
  }
  FVV_CHECK(false && "unhandled PixelFormat");
  return FrameFormat::kMono8;
}

Result<PixelFormat> to_pixel_format(FrameFormat format) {
  switch (format) {
    case FrameFormat::kMono8:
      return PixelFormat::kMono8;
    case FrameFormat::kRgb8:
      return PixelFormat::kRgb8;
    case FrameFormat::kBayerRggb8:
      return PixelFormat::kBayerRggb8;
    case FrameFormat::kBayerBggr8:
      return PixelFormat::kBayerBggr8;
    case FrameFormat::kBayerGrbg8:
      return PixelFormat::kBayerGrbg8;
    case FrameFormat::kBayerGbrg8:
      return PixelFormat::kBayerGbrg8;
    case FrameFormat::kMask1:
      break;
  }
  return make_error(ErrorCode::kUnsupported,
                    "frame format '{}' is a bit-packed mask, not an image: read it as a mask",
                    to_string(format));
}

std::uint64_t frame_bytes(FrameFormat format, int width, int height) {
  FVV_CHECK(width >= 0 && height >= 0);
  const auto w = static_cast<std::uint64_t>(width);
  const auto h = static_cast<std::uint64_t>(height);
  switch (format) {
    case FrameFormat::kRgb8:
      return w * h * 3;
    case FrameFormat::kMask1:
      return (w + 7) / 8 * h;
    default:
      return w * h;
  }
}

std::string_view to_string(FrameCodec codec) {
  switch (codec) {
    case FrameCodec::kNone:
      return "none";
    case FrameCodec::kZstd:
      return "zstd";
  }
  return "unknown";
}

Result<FrameCodec> parse_frame_codec(std::string_view name) {
  if (name == "none") return FrameCodec::kNone;
  if (name == "zstd") return FrameCodec::kZstd;
  return make_error(ErrorCode::kInvalidArgument, "unknown frame codec '{}': use none or zstd",
                    name);
}

Status FrameLogHeader::check() const {
  FVV_TRY(check_identifier("camera id", camera_id));
  if (width < 1 || width > 65535 || height < 1 || height > 65535) {
    return make_error(ErrorCode::kInvalidArgument,
                      "frame size {}x{} is outside 1..65535 pixels per side", width, height);
  }
  if (frame_bytes() > kMaxFrameBytes) {
    return make_error(ErrorCode::kInvalidArgument,
                      "a {}x{} {} frame is {} bytes, more than the {} a frame log holds", width,
                      height, to_string(format), frame_bytes(), kMaxFrameBytes);
  }
  if (!is_known_format_code(static_cast<std::uint8_t>(format))) {
    return make_error(ErrorCode::kInvalidArgument, "unknown frame format code {}",
                      static_cast<int>(format));
  }
  return {};
}

// ---- Byte layout ---------------------------------------------------------------------------

namespace {

constexpr std::array<std::uint8_t, 8> kFileMagic = {'F', 'V', 'V', 'F', 'R', 'L', 'O', 'G'};
constexpr std::array<std::uint8_t, 4> kRecordMagic = {0xF7, 'F', 'R', 'M'};
constexpr std::array<std::uint8_t, 8> kFooterMagic = {'F', 'V', 'V', 'F', 'R', 'I', 'D', 'X'};

enum class RecordKind : std::uint8_t { kFrame = 1, kPadding = 2, kIndex = 3 };

void put_u16(std::uint8_t* p, std::uint16_t v) {
  p[0] = static_cast<std::uint8_t>(v);
  p[1] = static_cast<std::uint8_t>(v >> 8);
}
void put_u32(std::uint8_t* p, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_u64(std::uint8_t* p, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_i64(std::uint8_t* p, std::int64_t v) { put_u64(p, static_cast<std::uint64_t>(v)); }
void put_f64(std::uint8_t* p, double v) {
  std::uint64_t bits;
  std::memcpy(&bits, &v, 8);
  put_u64(p, bits);
}
std::uint16_t get_u16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
}
std::uint32_t get_u32(const std::uint8_t* p) {
  std::uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
std::uint64_t get_u64(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
std::int64_t get_i64(const std::uint8_t* p) { return static_cast<std::int64_t>(get_u64(p)); }
double get_f64(const std::uint8_t* p) {
  const std::uint64_t bits = get_u64(p);
  double v;
  std::memcpy(&v, &bits, 8);
  return v;
}

std::uint32_t crc_of(const std::uint8_t* p, std::size_t n) { return crc32c({p, n}); }

// File header offsets (docs/frame_log.md).
namespace fh {
constexpr std::size_t kMagic = 0, kVersion = 8, kHeaderBytes = 10, kFormat = 12, kIdLength = 13,
                      kWidth = 16, kHeight = 20, kCreated = 24, kCameraId = 32, kCrc = 124;
constexpr std::size_t kCameraIdBytes = 64;
}  // namespace fh

// Record header offsets.
namespace rh {
constexpr std::size_t kMagic = 0, kKind = 4, kCodec = 5, kHeaderBytes = 6, kRecordBytes = 8,
                      kFrameNumber = 16, kTrigger = 24, kDeviceNs = 32, kMonotonicNs = 40,
                      kRealtimeNs = 48, kPayloadBytes = 56, kRawBytes = 64, kExposureUs = 72,
                      kGainDb = 80, kFlags = 88, kHeaderCrc = 92;
}  // namespace rh

// Footer offsets.
namespace ft {
constexpr std::size_t kMagic = 0, kIndexOffset = 8, kEntryCount = 16, kCrc = 28;
}  // namespace ft

std::array<std::uint8_t, kFrameLogFileHeaderBytes> encode_file_header(const FrameLogHeader& h) {
  std::array<std::uint8_t, kFrameLogFileHeaderBytes> b{};
  std::memcpy(b.data() + fh::kMagic, kFileMagic.data(), kFileMagic.size());
  put_u16(b.data() + fh::kVersion, kFrameLogVersion);
  put_u16(b.data() + fh::kHeaderBytes, kFrameLogFileHeaderBytes);
  b[fh::kFormat] = static_cast<std::uint8_t>(h.format);
  b[fh::kIdLength] = static_cast<std::uint8_t>(h.camera_id.size());
  put_u32(b.data() + fh::kWidth, static_cast<std::uint32_t>(h.width));
  put_u32(b.data() + fh::kHeight, static_cast<std::uint32_t>(h.height));
  put_i64(b.data() + fh::kCreated, h.created_realtime_ns);
  std::memcpy(b.data() + fh::kCameraId, h.camera_id.data(), h.camera_id.size());
  put_u32(b.data() + fh::kCrc, crc_of(b.data(), fh::kCrc));
  return b;
}

Result<FrameLogHeader> decode_file_header(const std::uint8_t* b, std::uint64_t file_bytes,
                                          const std::filesystem::path& path) {
  const std::string name = path.string();
  if (file_bytes < kFrameLogFileHeaderBytes) {
    return make_error(ErrorCode::kCorrupt,
                      "{}: the file is {} bytes, shorter than the {}-byte frame log header: it "
                      "was cut while being created, or is not a frame log",
                      name, file_bytes, kFrameLogFileHeaderBytes);
  }
  if (std::memcmp(b + fh::kMagic, kFileMagic.data(), kFileMagic.size()) != 0) {
    return make_error(ErrorCode::kCorrupt,
                      "{}: not a frame log (the file does not start with \"FVVFRLOG\")", name);
  }
  const std::uint16_t version = get_u16(b + fh::kVersion);
  if (version > kFrameLogVersion) {
    return make_error(ErrorCode::kUnsupported,
                      "{}: frame log format version {} is newer than this fvv reads ({}): update "
                      "fvv",
                      name, version, kFrameLogVersion);
  }
  if (get_u32(b + fh::kCrc) != crc_of(b, fh::kCrc)) {
    return make_error(ErrorCode::kCorrupt,
                      "{}: the file header fails its CRC32C check: the header is damaged and the "
                      "frames cannot be interpreted without it",
                      name);
  }
  if (version == 0 || get_u16(b + fh::kHeaderBytes) != kFrameLogFileHeaderBytes) {
    return make_error(
        ErrorCode::kCorrupt, "{}: the file header has version {} and size {} (expected {} and {})",
        name, version, get_u16(b + fh::kHeaderBytes), kFrameLogVersion, kFrameLogFileHeaderBytes);
  }
  if (!is_known_format_code(b[fh::kFormat])) {
    return make_error(ErrorCode::kUnsupported,
                      "{}: unknown pixel format code {} (written by a newer fvv?): update fvv",
                      name, static_cast<int>(b[fh::kFormat]));
  }
  const std::size_t id_length = b[fh::kIdLength];
  if (id_length > fh::kCameraIdBytes) {
    return make_error(ErrorCode::kCorrupt, "{}: camera id length {} is over {}", name, id_length,
                      fh::kCameraIdBytes);
  }
  FrameLogHeader h;
  h.format = static_cast<FrameFormat>(b[fh::kFormat]);
  h.width = static_cast<int>(std::min<std::uint32_t>(get_u32(b + fh::kWidth), 0x7FFFFFFF));
  h.height = static_cast<int>(std::min<std::uint32_t>(get_u32(b + fh::kHeight), 0x7FFFFFFF));
  h.created_realtime_ns = get_i64(b + fh::kCreated);
  h.camera_id.assign(reinterpret_cast<const char*>(b + fh::kCameraId), id_length);
  if (auto st = h.check(); !st.ok()) {
    return make_error(ErrorCode::kCorrupt, "{}: the file header is invalid: {}", name,
                      st.error().message);
  }
  return h;
}

// A record header as stored.
struct RecordHeader {
  RecordKind kind = RecordKind::kFrame;
  FrameCodec codec = FrameCodec::kNone;
  std::uint64_t record_bytes = 0;
  std::uint64_t frame_number = 0;
  std::uint64_t payload_bytes = 0;
  std::uint64_t raw_bytes = 0;
  FrameRecordMeta meta;
};

void encode_record_header(const RecordHeader& r, std::uint8_t* b) {
  std::memset(b, 0, kFrameRecordHeaderBytes);
  std::memcpy(b + rh::kMagic, kRecordMagic.data(), kRecordMagic.size());
  b[rh::kKind] = static_cast<std::uint8_t>(r.kind);
  b[rh::kCodec] = static_cast<std::uint8_t>(r.codec);
  put_u16(b + rh::kHeaderBytes, kFrameRecordHeaderBytes);
  put_u64(b + rh::kRecordBytes, r.record_bytes);
  put_u64(b + rh::kFrameNumber, r.frame_number);
  put_u64(b + rh::kTrigger, r.meta.trigger_index);
  put_u64(b + rh::kDeviceNs, r.meta.device_timestamp_ns);
  put_i64(b + rh::kMonotonicNs, r.meta.host_monotonic_ns);
  put_i64(b + rh::kRealtimeNs, r.meta.host_realtime_ns);
  put_u64(b + rh::kPayloadBytes, r.payload_bytes);
  put_u64(b + rh::kRawBytes, r.raw_bytes);
  put_f64(b + rh::kExposureUs, r.meta.exposure_us);
  put_f64(b + rh::kGainDb, r.meta.gain_db);
  put_u32(b + rh::kFlags, r.meta.flags);
  put_u32(b + rh::kHeaderCrc, crc_of(b, rh::kHeaderCrc));
}

bool has_record_magic(const std::uint8_t* b) {
  return std::memcmp(b, kRecordMagic.data(), kRecordMagic.size()) == 0;
}

// Largest stored payload a frame record of this log may have.
std::uint64_t max_frame_payload(const FrameLogHeader& h) {
  const std::uint64_t raw = h.frame_bytes();
  return std::max<std::uint64_t>(raw, ZSTD_compressBound(static_cast<std::size_t>(raw)));
}

// Decodes and checks a record header: sync word, header CRC, field consistency, and lengths
// bounded by what this log can hold and by `available` (bytes from the record's start to the
// end of the data). Returns nullopt with `why` set when the header cannot be trusted.
std::optional<RecordHeader> decode_record_header(const std::uint8_t* b, const FrameLogHeader& log,
                                                 std::uint64_t available, const char** why) {
  if (!has_record_magic(b)) {
    *why = "no record sync word";
    return std::nullopt;
  }
  if (get_u32(b + rh::kHeaderCrc) != crc_of(b, rh::kHeaderCrc)) {
    *why = "record header CRC mismatch";
    return std::nullopt;
  }
  RecordHeader r;
  const std::uint8_t kind = b[rh::kKind];
  const std::uint8_t codec = b[rh::kCodec];
  if (get_u16(b + rh::kHeaderBytes) != kFrameRecordHeaderBytes || kind < 1 || kind > 3 ||
      codec > 1) {
    *why = "record header has an unknown kind, codec or size";
    return std::nullopt;
  }
  r.kind = static_cast<RecordKind>(kind);
  r.codec = static_cast<FrameCodec>(codec);
  r.record_bytes = get_u64(b + rh::kRecordBytes);
  r.frame_number = get_u64(b + rh::kFrameNumber);
  r.payload_bytes = get_u64(b + rh::kPayloadBytes);
  r.raw_bytes = get_u64(b + rh::kRawBytes);
  r.meta.trigger_index = get_u64(b + rh::kTrigger);
  r.meta.device_timestamp_ns = get_u64(b + rh::kDeviceNs);
  r.meta.host_monotonic_ns = get_i64(b + rh::kMonotonicNs);
  r.meta.host_realtime_ns = get_i64(b + rh::kRealtimeNs);
  r.meta.exposure_us = get_f64(b + rh::kExposureUs);
  r.meta.gain_db = get_f64(b + rh::kGainDb);
  r.meta.flags = get_u32(b + rh::kFlags);

  // Bound every length before any arithmetic on it can overflow.
  std::uint64_t max_payload = 0;
  switch (r.kind) {
    case RecordKind::kFrame:
      max_payload = max_frame_payload(log);
      if (r.raw_bytes != log.frame_bytes() ||
          (r.codec == FrameCodec::kNone && r.payload_bytes != r.raw_bytes) ||
          r.payload_bytes == 0) {
        *why = "frame record sizes do not match the file header's frame size";
        return std::nullopt;
      }
      break;
    case RecordKind::kPadding:
      max_payload = kMaxPaddingPayloadBytes;
      if (r.codec != FrameCodec::kNone) {
        *why = "padding record with a codec";
        return std::nullopt;
      }
      break;
    case RecordKind::kIndex:
      max_payload = available;
      if (r.codec != FrameCodec::kNone || r.payload_bytes % kFrameLogIndexEntryBytes != 0) {
        *why = "index record with a codec or a partial entry";
        return std::nullopt;
      }
      break;
  }
  if (r.payload_bytes > max_payload || r.payload_bytes > available ||
      r.record_bytes != r.payload_bytes + kFrameRecordMinBytes) {
    *why = "record length is inconsistent or larger than the log allows";
    return std::nullopt;
  }
  if (r.record_bytes > available) {
    *why = "record extends past the end of the file";
    return std::nullopt;
  }
  return r;
}

// True when the whole record at `b` (record_bytes long) has a matching CRC.
bool record_crc_ok(const std::uint8_t* b, std::uint64_t record_bytes) {
  const std::size_t covered = static_cast<std::size_t>(record_bytes) - kFrameRecordTrailerBytes;
  return get_u32(b + covered) == crc_of(b, covered);
}

std::array<std::uint8_t, kFrameLogFooterBytes> encode_footer(std::uint64_t index_offset,
                                                             std::uint64_t entries) {
  std::array<std::uint8_t, kFrameLogFooterBytes> b{};
  std::memcpy(b.data(), kFooterMagic.data(), kFooterMagic.size());
  put_u64(b.data() + ft::kIndexOffset, index_offset);
  put_u64(b.data() + ft::kEntryCount, entries);
  put_u32(b.data() + ft::kCrc, crc_of(b.data(), ft::kCrc));
  return b;
}

bool footer_ok(const std::uint8_t* b) {
  return std::memcmp(b, kFooterMagic.data(), kFooterMagic.size()) == 0 &&
         get_u32(b + ft::kCrc) == crc_of(b, ft::kCrc);
}

void write_padding(std::uint8_t* dst, std::size_t bytes) {
  FVV_CHECK(bytes >= kFrameRecordMinBytes &&
            bytes - kFrameRecordMinBytes <= kMaxPaddingPayloadBytes);
  RecordHeader r;
  r.kind = RecordKind::kPadding;
  r.record_bytes = bytes;
  r.payload_bytes = bytes - kFrameRecordMinBytes;
  r.raw_bytes = r.payload_bytes;
  encode_record_header(r, dst);
  std::memset(dst + kFrameRecordHeaderBytes, 0, static_cast<std::size_t>(r.payload_bytes));
  const std::size_t covered = bytes - kFrameRecordTrailerBytes;
  put_u32(dst + covered, crc_of(dst, covered));
}

Error errno_error(int err, const std::filesystem::path& path, std::string_view what) {
  const ErrorCode code = err == ENOSPC || err == EDQUOT ? ErrorCode::kNoSpace
                         : err == ENOENT                ? ErrorCode::kNotFound
                                                        : ErrorCode::kIo;
  std::string hint;
  if (code == ErrorCode::kNoSpace) hint = "; free disk space (the frames so far are kept)";
  if (err == EFBIG) {
    hint = "; the largest file is reached: a FAT disk's 4 GiB (record to ext4 or xfs) or this "
           "process's limit (raise it: systemd LimitFSIZE=infinity, ulimit -f unlimited); the "
           "frames so far are kept";
  }
  return make_error(code, "{}: {}: {}{}", path.string(), what, std::strerror(err), hint);
}

// Reads exactly n bytes at offset (retrying short reads). kCorrupt if the file ends first.
Status pread_exact(int fd, std::uint8_t* dst, std::size_t n, std::uint64_t offset,
                   const std::filesystem::path& path) {
  while (n > 0) {
    const ssize_t r = ::pread(fd, dst, n, static_cast<off_t>(offset));
    if (r < 0) {
      if (errno == EINTR) continue;
      return errno_error(errno, path, "read failed");
    }
    if (r == 0) {
      return make_error(ErrorCode::kCorrupt, "{}: the file ended at byte {} (it shrank?)",
                        path.string(), offset);
    }
    dst += r;
    n -= static_cast<std::size_t>(r);
    offset += static_cast<std::uint64_t>(r);
  }
  return {};
}

Result<std::uint64_t> file_size_of(int fd, const std::filesystem::path& path) {
  struct stat st {};
  if (::fstat(fd, &st) != 0) return errno_error(errno, path, "cannot stat");
  if (!S_ISREG(st.st_mode)) {
    return make_error(ErrorCode::kInvalidArgument, "{}: not a regular file", path.string());
  }
  return static_cast<std::uint64_t>(st.st_size);
}

Status sync_folder(const std::filesystem::path& file) {
  const std::filesystem::path folder =
      file.parent_path().empty() ? std::filesystem::path(".") : file.parent_path();
  UniqueFd dir(::open(folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC));
  if (!dir.valid()) return errno_error(errno, folder, "cannot open the folder to sync it");
  if (::fsync(dir.get()) != 0) return errno_error(errno, folder, "cannot sync the folder");
  return {};
}

std::int64_t realtime_now_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

// Mask payloads: bits past the width in each row's last byte must be 0.
bool mask_padding_clear(std::span<const std::uint8_t> bytes, int width, int height) {
  const int rem = width % 8;
  if (rem == 0) return true;
  const std::size_t row_bytes = (static_cast<std::size_t>(width) + 7) / 8;
  const auto pad_bits = static_cast<std::uint8_t>(0xFFu << rem);
  for (int y = 0; y < height; ++y) {
    if (bytes[static_cast<std::size_t>(y) * row_bytes + row_bytes - 1] & pad_bits) return false;
  }
  return true;
}

// A read window over a file for sequential scanning: large reads, bounded memory (the largest
// request, which callers bound by the file size and the log's record size, or `chunk`).
class FileWindow {
 public:
  FileWindow(int fd, std::uint64_t file_bytes, const std::filesystem::path& path)
      : fd_(fd), file_bytes_(file_bytes), path_(path) {}

  // Bytes [pos, pos + n) of the file; pos + n <= file size (a bug otherwise: aborts).
  Result<const std::uint8_t*> get(std::uint64_t pos, std::uint64_t n) {
    FVV_CHECK(pos <= file_bytes_ && n <= file_bytes_ - pos);
    if (pos >= start_ && pos + n <= start_ + length_) return data_.data() + (pos - start_);
    const std::uint64_t want = std::min(std::max(n, kChunk), file_bytes_ - pos);
    if (data_.size() < want) data_.resize(static_cast<std::size_t>(want));
    FVV_TRY(pread_exact(fd_, data_.data(), static_cast<std::size_t>(want), pos, path_));
    start_ = pos;
    length_ = want;
    return data_.data();
  }
  // Bytes available in the window from pos without another read (0 if pos is outside it).
  std::uint64_t available_at(std::uint64_t pos) const {
    return pos >= start_ && pos < start_ + length_ ? start_ + length_ - pos : 0;
  }

 private:
  static constexpr std::uint64_t kChunk = std::uint64_t{4} << 20;
  int fd_;
  std::uint64_t file_bytes_;
  const std::filesystem::path& path_;
  std::vector<std::uint8_t> data_;
  std::uint64_t start_ = 0;
  std::uint64_t length_ = 0;
};

}  // namespace

// ---- Masks ---------------------------------------------------------------------------------

std::vector<std::uint8_t> pack_mask(const BitMask& mask) {
  const std::size_t row_bytes = (static_cast<std::size_t>(mask.width()) + 7) / 8;
  std::vector<std::uint8_t> out(row_bytes * static_cast<std::size_t>(mask.height()));
  for (int y = 0; y < mask.height(); ++y) {
    const std::uint64_t* words = mask.row(y);
    std::uint8_t* dst = out.data() + static_cast<std::size_t>(y) * row_bytes;
    for (std::size_t j = 0; j < row_bytes; ++j) {
      dst[j] = static_cast<std::uint8_t>(words[j / 8] >> (8 * (j % 8)));
    }
  }
  return out;
}

Result<BitMask> unpack_mask(std::span<const std::uint8_t> bytes, int width, int height) {
  FVV_ASSIGN_OR_RETURN(BitMask mask, BitMask::create(width, height));
  const std::uint64_t expected = frame_bytes(FrameFormat::kMask1, width, height);
  if (bytes.size() != expected) {
    return make_error(ErrorCode::kInvalidArgument, "a {}x{} mask is {} bytes bit-packed, got {}",
                      width, height, expected, bytes.size());
  }
  if (!mask_padding_clear(bytes, width, height)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "mask bytes have bits set past the width of {} pixels", width);
  }
  const std::size_t row_bytes = (static_cast<std::size_t>(width) + 7) / 8;
  for (int y = 0; y < height; ++y) {
    std::uint64_t* words = mask.row(y);
    const std::uint8_t* src = bytes.data() + static_cast<std::size_t>(y) * row_bytes;
    for (std::size_t j = 0; j < row_bytes; ++j) {
      words[j / 8] |= static_cast<std::uint64_t>(src[j]) << (8 * (j % 8));
    }
  }
  return mask;
}

// ---- FrameRecordEncoder --------------------------------------------------------------------

struct FrameRecordEncoder::ZstdContext {
  ZSTD_CCtx* cctx = nullptr;
  ~ZstdContext() { ZSTD_freeCCtx(cctx); }
};

FrameRecordEncoder::FrameRecordEncoder(FrameLogHeader header, FrameCodec codec, int level)
    : header_(std::move(header)), codec_(codec), zstd_level_(level) {}
FrameRecordEncoder::FrameRecordEncoder(FrameRecordEncoder&&) noexcept = default;
FrameRecordEncoder& FrameRecordEncoder::operator=(FrameRecordEncoder&&) noexcept = default;
FrameRecordEncoder::~FrameRecordEncoder() = default;

Result<FrameRecordEncoder> FrameRecordEncoder::create(const FrameLogHeader& header,
                                                      FrameCodec codec, int zstd_level) {
  FVV_TRY(header.check());
  if (codec != FrameCodec::kNone && codec != FrameCodec::kZstd) {
    return make_error(ErrorCode::kInvalidArgument, "unknown frame codec {}",
                      static_cast<int>(codec));
  }
  if (codec == FrameCodec::kZstd && (zstd_level < 1 || zstd_level > 19)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "zstd level {} is outside 1..19 (1 is fastest, 19 smallest)", zstd_level);
  }
  FrameRecordEncoder encoder(header, codec, zstd_level);
  if (codec == FrameCodec::kZstd) {
    encoder.zstd_ = std::make_unique<ZstdContext>();
    encoder.zstd_->cctx = ZSTD_createCCtx();
    if (encoder.zstd_->cctx == nullptr) {
      return make_error(ErrorCode::kInternal, "cannot create a zstd compression context");
    }
  }
  return encoder;
}

Result<std::size_t> FrameRecordEncoder::encode(std::uint64_t frame_number,
                                               const FrameRecordMeta& meta,
                                               std::span<const std::uint8_t> payload,
                                               std::vector<std::uint8_t>* out) {
  const std::uint64_t raw = header_.frame_bytes();
  if (payload.size() != raw) {
    return make_error(ErrorCode::kInvalidArgument,
                      "camera '{}': a {}x{} {} frame is {} bytes, the payload has {}",
                      header_.camera_id, header_.width, header_.height, to_string(header_.format),
                      raw, payload.size());
  }
  if (header_.format == FrameFormat::kMask1 &&
      !mask_padding_clear(payload, header_.width, header_.height)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "camera '{}': mask payload has bits set past the width of {} pixels "
                      "(they must be 0)",
                      header_.camera_id, header_.width);
  }
  const std::size_t start = out->size();
  RecordHeader r;
  r.kind = RecordKind::kFrame;
  r.frame_number = frame_number;
  r.raw_bytes = raw;
  r.meta = meta;
  bool stored = false;
  if (codec_ == FrameCodec::kZstd) {
    const std::size_t bound = ZSTD_compressBound(payload.size());
    out->resize(start + kFrameRecordHeaderBytes + bound + kFrameRecordTrailerBytes);
    const std::size_t c =
        ZSTD_compressCCtx(zstd_->cctx, out->data() + start + kFrameRecordHeaderBytes, bound,
                          payload.data(), payload.size(), zstd_level_);
    if (ZSTD_isError(c)) {
      out->resize(start);
      return make_error(ErrorCode::kInternal, "zstd compression failed: {}", ZSTD_getErrorName(c));
    }
    if (c < payload.size()) {
      r.codec = FrameCodec::kZstd;
      r.payload_bytes = c;
      stored = true;
    }
  }
  if (!stored) {
    r.codec = FrameCodec::kNone;
    r.payload_bytes = raw;
    out->resize(start + kFrameRecordHeaderBytes + payload.size() + kFrameRecordTrailerBytes);
    std::memcpy(out->data() + start + kFrameRecordHeaderBytes, payload.data(), payload.size());
  }
  r.record_bytes = r.payload_bytes + kFrameRecordMinBytes;
  out->resize(start + static_cast<std::size_t>(r.record_bytes));
  std::uint8_t* b = out->data() + start;
  encode_record_header(r, b);
  const std::size_t covered = static_cast<std::size_t>(r.record_bytes) - kFrameRecordTrailerBytes;
  put_u32(b + covered, crc_of(b, covered));
  return static_cast<std::size_t>(r.record_bytes);
}

void FrameRecordEncoder::encode_padding(std::size_t bytes, std::vector<std::uint8_t>* out) {
  const std::size_t start = out->size();
  out->resize(start + bytes);
  write_padding(out->data() + start, bytes);
}

// ---- FrameLogWriter ------------------------------------------------------------------------

Status FrameLogWriterOptions::check() const {
  if (codec != FrameCodec::kNone && codec != FrameCodec::kZstd) {
    return make_error(ErrorCode::kInvalidArgument, "unknown frame codec {}",
                      static_cast<int>(codec));
  }
  if (codec == FrameCodec::kZstd && (zstd_level < 1 || zstd_level > 19)) {
    return make_error(ErrorCode::kInvalidArgument,
                      "zstd level {} is outside 1..19 (1 is fastest, 19 smallest)", zstd_level);
  }
  if (direct_io) {
    if (direct_alignment < 512 || (direct_alignment & (direct_alignment - 1)) != 0 ||
        direct_alignment > (std::size_t{1} << 20)) {
      return make_error(ErrorCode::kInvalidArgument,
                        "direct_alignment {} must be a power of two from 512 to 1 MiB",
                        direct_alignment);
    }
    if (buffer_bytes == 0 || buffer_bytes % direct_alignment != 0) {
      return make_error(ErrorCode::kInvalidArgument,
                        "direct I/O needs buffer_bytes to be a positive multiple of {} (got {})",
                        direct_alignment, buffer_bytes);
    }
  }
  if (buffer_bytes > (std::size_t{1} << 30)) {
    return make_error(ErrorCode::kInvalidArgument, "buffer_bytes {} is over 1 GiB", buffer_bytes);
  }
  return {};
}

void FrameLogWriter::AlignedFree::operator()(std::uint8_t* p) const { std::free(p); }

FrameLogWriter::FrameLogWriter(std::filesystem::path path, FrameLogHeader header,
                               FrameLogWriterOptions options, UniqueFd fd,
                               FrameRecordEncoder encoder)
    : path_(std::move(path)),
      header_(std::move(header)),
      options_(options),
      fd_(std::move(fd)),
      encoder_(std::move(encoder)) {}

FrameLogWriter::~FrameLogWriter() {
  if (!closed_) (void)close();
}

Result<std::unique_ptr<FrameLogWriter>> FrameLogWriter::create(
    const std::filesystem::path& path, const FrameLogHeader& header,
    const FrameLogWriterOptions& options) {
  if (auto st = header.check(); !st.ok()) return st.error().with_context(path.string());
  if (auto st = options.check(); !st.ok()) return st.error().with_context(path.string());
  FrameLogHeader h = header;
  if (h.created_realtime_ns == 0) h.created_realtime_ns = realtime_now_ns();
  FVV_ASSIGN_OR_RETURN(FrameRecordEncoder encoder,
                       FrameRecordEncoder::create(h, options.codec, options.zstd_level));

  const int flags = O_WRONLY | O_CREAT | O_CLOEXEC | (options.overwrite ? O_TRUNC : O_EXCL);
  UniqueFd fd(::open(path.c_str(), flags, 0644));
  if (!fd.valid()) {
    const int err = errno;
    if (err == EEXIST) {
      return make_error(ErrorCode::kInvalidArgument,
                        "{}: the file already exists; a frame log is never overwritten: record "
                        "into a new session, or remove the file first",
                        path.string());
    }
    if (err == ENOENT) {
      return make_error(ErrorCode::kNotFound, "{}: the folder does not exist; create it first",
                        path.string());
    }
    return errno_error(err, path, "cannot create the frame log");
  }
  if (options.direct_io) {
    const int fl = ::fcntl(fd.get(), F_GETFL);
    if (fl < 0 || ::fcntl(fd.get(), F_SETFL, fl | O_DIRECT) != 0) {
      const int err = errno;
      fd.reset();
      ::unlink(path.c_str());
      return make_error(ErrorCode::kUnsupported,
                        "{}: the file system does not support O_DIRECT ({}); record without "
                        "direct I/O",
                        path.string(), std::strerror(err));
    }
  }
  std::unique_ptr<FrameLogWriter> w(
      new FrameLogWriter(path, std::move(h), options, std::move(fd), std::move(encoder)));
  if (options.buffer_bytes > 0) {
    const std::size_t align = options.direct_io ? options.direct_alignment : 64;
    w->buffer_capacity_ = options.buffer_bytes + 2 * options.direct_alignment;
    const std::size_t alloc = (w->buffer_capacity_ + align - 1) / align * align;
    w->buffer_.reset(static_cast<std::uint8_t*>(std::aligned_alloc(align, alloc)));
    FVV_CHECK(w->buffer_ != nullptr);
  }
  const auto file_header = encode_file_header(w->header_);
  FVV_TRY(w->put(file_header));
  // The header goes to the kernel now (with O_DIRECT, padded to the first block), so that even
  // a log whose writer dies at once names its camera and format.
  FVV_TRY(w->flush_buffer(/*pad_to_block=*/true));
  // Make the new directory entry durable once, so that sync() alone protects the frames.
  if (auto st = sync_folder(path); !st.ok()) return st.error();
  return w;
}

Status FrameLogWriter::check_usable() const {
  if (closed_) {
    return make_error(ErrorCode::kInvalidArgument, "{}: the frame log is already closed",
                      path_.string());
  }
  if (failure_) return *failure_;
  return {};
}

Status FrameLogWriter::fail(Error error) {
  failure_ = error;
  return error;
}

Status FrameLogWriter::write_all(std::span<const std::uint8_t> bytes) {
  const std::uint8_t* p = bytes.data();
  std::size_t n = bytes.size();
  while (n > 0) {
    const ssize_t w = ::write(fd_.get(), p, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      return fail(errno_error(errno, path_, "write failed"));
    }
    p += w;
    n -= static_cast<std::size_t>(w);
  }
  return {};
}

Status FrameLogWriter::put(std::span<const std::uint8_t> bytes) {
  if (!buffer_) {
    FVV_TRY(write_all(bytes));
    file_offset_ += bytes.size();
    return {};
  }
  while (!bytes.empty()) {
    const std::size_t space = options_.buffer_bytes - buffered_;
    const std::size_t n = std::min(space, bytes.size());
    std::memcpy(buffer_.get() + buffered_, bytes.data(), n);
    buffered_ += n;
    file_offset_ += n;
    bytes = bytes.subspan(n);
    if (buffered_ == options_.buffer_bytes) {
      FVV_TRY(write_all({buffer_.get(), buffered_}));
      buffered_ = 0;
    }
  }
  return {};
}

Status FrameLogWriter::flush_buffer(bool pad_to_block) {
  if (!buffer_ || buffered_ == 0) return {};
  if (options_.direct_io) {
    const std::size_t align = options_.direct_alignment;
    if (pad_to_block) {
      if (buffered_ % align != 0) {
        std::size_t gap = align - buffered_ % align;
        if (gap < kFrameRecordMinBytes) gap += align;
        FVV_CHECK(buffered_ + gap <= buffer_capacity_);
        write_padding(buffer_.get() + buffered_, gap);
        buffered_ += gap;
        file_offset_ += gap;
      }
    } else if (buffered_ % align != 0) {
      // The unaligned tail (at close) goes out through the page cache.
      const int fl = ::fcntl(fd_.get(), F_GETFL);
      if (fl < 0 || ::fcntl(fd_.get(), F_SETFL, fl & ~O_DIRECT) != 0) {
        return fail(errno_error(errno, path_, "cannot switch off O_DIRECT for the last block"));
      }
    }
  }
  FVV_TRY(write_all({buffer_.get(), buffered_}));
  buffered_ = 0;
  return {};
}

Status FrameLogWriter::append(const FrameRecordMeta& meta, std::span<const std::uint8_t> payload) {
  FVV_TRY(check_usable());
  scratch_.clear();
  auto encoded = encoder_.encode(next_frame_number_, meta, payload, &scratch_);
  if (!encoded.ok()) return encoded.error().with_context(path_.string());
  const std::uint64_t offset = file_offset_;
  FVV_TRY(put(scratch_));
  index_.push_back({next_frame_number_, offset, meta.trigger_index});
  ++next_frame_number_;
  return {};
}

Status FrameLogWriter::append(const FrameRecordMeta& meta, const Image& image) {
  FVV_TRY(check_usable());
  if (auto st = image.check(); !st.ok()) return st.error().with_context(path_.string());
  if (to_frame_format(image.format) != header_.format || image.width != header_.width ||
      image.height != header_.height) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{}: the image is {}x{} {}, the log holds {}x{} {} frames", path_.string(),
                      image.width, image.height, to_string(image.format), header_.width,
                      header_.height, to_string(header_.format));
  }
  const std::size_t row = static_cast<std::size_t>(image.width) * bytes_per_pixel(image.format);
  if (static_cast<std::size_t>(image.stride) == row) {
    return append(meta, std::span<const std::uint8_t>(
                            image.data.data(), row * static_cast<std::size_t>(image.height)));
  }
  std::vector<std::uint8_t> tight(row * static_cast<std::size_t>(image.height));
  for (int y = 0; y < image.height; ++y) {
    std::memcpy(tight.data() + static_cast<std::size_t>(y) * row, image.row(y), row);
  }
  return append(meta, tight);
}

Status FrameLogWriter::append(const FrameRecordMeta& meta, const BitMask& mask) {
  FVV_TRY(check_usable());
  if (header_.format != FrameFormat::kMask1 || mask.width() != header_.width ||
      mask.height() != header_.height) {
    return make_error(ErrorCode::kInvalidArgument,
                      "{}: the mask is {}x{}, the log holds {}x{} {} frames", path_.string(),
                      mask.width(), mask.height(), header_.width, header_.height,
                      to_string(header_.format));
  }
  return append(meta, pack_mask(mask));
}

Status FrameLogWriter::append_encoded(std::span<const std::uint8_t> records) {
  FVV_TRY(check_usable());
  // Check every header first, so that nothing is written unless all of it is well formed.
  std::vector<IndexEntry> entries;
  std::uint64_t pos = 0;
  std::uint64_t number = next_frame_number_;
  while (pos < records.size()) {
    const std::uint64_t left = records.size() - pos;
    const char* why = "record is shorter than a record header";
    std::optional<RecordHeader> r;
    if (left >= kFrameRecordHeaderBytes) {
      r = decode_record_header(records.data() + pos, header_, left, &why);
    }
    if (!r || r->kind == RecordKind::kIndex ||
        (r->kind == RecordKind::kFrame && r->frame_number != number)) {
      const std::string reason =
          !r ? why
          : r->kind == RecordKind::kIndex
              ? "an index record (close() writes the index)"
              : fmt::format("frame number {} where {} is next", r->frame_number, number);
      return make_error(ErrorCode::kInvalidArgument,
                        "{}: encoded record at byte {} of the batch is not appendable: {}",
                        path_.string(), pos, reason);
    }
    if (r->kind == RecordKind::kFrame) {
      entries.push_back({number, file_offset_ + pos, r->meta.trigger_index});
      ++number;
    }
    pos += r->record_bytes;
  }
  FVV_TRY(put(records));
  index_.insert(index_.end(), entries.begin(), entries.end());
  next_frame_number_ = number;
  return {};
}

Status FrameLogWriter::flush() {
  FVV_TRY(check_usable());
  return flush_buffer(/*pad_to_block=*/true);
}

Status FrameLogWriter::sync() {
  FVV_TRY(flush());
  if (::fdatasync(fd_.get()) != 0) return fail(errno_error(errno, path_, "fdatasync failed"));
  return {};
}

Status FrameLogWriter::close() {
  if (closed_) return close_result_;
  closed_ = true;
  auto finish = [&]() -> Status {
    if (failure_) return *failure_;
    FVV_TRY(flush_buffer(/*pad_to_block=*/false));
    // The index: a record of kind 3 with one entry per frame, then the footer.
    const std::uint64_t index_offset = file_offset_;
    std::vector<std::uint8_t> block(
        kFrameRecordMinBytes + index_.size() * kFrameLogIndexEntryBytes + kFrameLogFooterBytes);
    RecordHeader r;
    r.kind = RecordKind::kIndex;
    r.payload_bytes = index_.size() * kFrameLogIndexEntryBytes;
    r.raw_bytes = r.payload_bytes;
    r.record_bytes = r.payload_bytes + kFrameRecordMinBytes;
    encode_record_header(r, block.data());
    std::uint8_t* e = block.data() + kFrameRecordHeaderBytes;
    for (const IndexEntry& entry : index_) {
      put_u64(e, entry.frame_number);
      put_u64(e + 8, entry.offset);
      put_u64(e + 16, entry.trigger_index);
      e += kFrameLogIndexEntryBytes;
    }
    const std::size_t covered = static_cast<std::size_t>(r.record_bytes) - kFrameRecordTrailerBytes;
    put_u32(block.data() + covered, crc_of(block.data(), covered));
    const auto footer = encode_footer(index_offset, index_.size());
    std::memcpy(block.data() + r.record_bytes, footer.data(), footer.size());
    if (buffer_ && options_.direct_io) {
      // flush_buffer(false) switched O_DIRECT off only if a partial block was left.
      const int fl = ::fcntl(fd_.get(), F_GETFL);
      if (fl < 0 || ::fcntl(fd_.get(), F_SETFL, fl & ~O_DIRECT) != 0) {
        return fail(errno_error(errno, path_, "cannot switch off O_DIRECT for the index"));
      }
    }
    FVV_TRY(write_all(block));
    file_offset_ += block.size();
    if (::fdatasync(fd_.get()) != 0) return fail(errno_error(errno, path_, "fdatasync failed"));
    return {};
  };
  Status st = finish();
  const int err = fd_.close();
  if (st.ok() && err != 0) st = errno_error(err, path_, "close failed");
  if (st.ok()) st = sync_folder(path_);
  close_result_ = st;
  return st;
}

// ---- FrameLogReader ------------------------------------------------------------------------

namespace {

Result<UniqueFd> open_for_reading(const std::filesystem::path& path) {
  UniqueFd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC));
  if (!fd.valid()) {
    const int err = errno;
    if (err == ENOENT) {
      return make_error(ErrorCode::kNotFound, "{}: no such frame log", path.string());
    }
    return errno_error(err, path, "cannot open the frame log");
  }
  return fd;
}

}  // namespace

Result<FrameLogHeader> read_frame_log_header(const std::filesystem::path& path) {
  FVV_ASSIGN_OR_RETURN(UniqueFd fd, open_for_reading(path));
  FVV_ASSIGN_OR_RETURN(const std::uint64_t size, file_size_of(fd.get(), path));
  std::array<std::uint8_t, kFrameLogFileHeaderBytes> b{};
  if (size >= b.size()) FVV_TRY(pread_exact(fd.get(), b.data(), b.size(), 0, path));
  return decode_file_header(b.data(), size, path);
}

Result<std::unique_ptr<FrameLogReader>> FrameLogReader::open(const std::filesystem::path& path,
                                                             const FrameLogReaderOptions& options) {
  std::unique_ptr<FrameLogReader> r(new FrameLogReader());
  r->path_ = path;
  r->options_ = options;
  FVV_ASSIGN_OR_RETURN(r->fd_, open_for_reading(path));
  FVV_ASSIGN_OR_RETURN(r->report_.file_bytes, file_size_of(r->fd_.get(), path));
  std::array<std::uint8_t, kFrameLogFileHeaderBytes> b{};
  if (r->report_.file_bytes >= b.size()) {
    FVV_TRY(pread_exact(r->fd_.get(), b.data(), b.size(), 0, path));
  }
  FVV_ASSIGN_OR_RETURN(r->header_, decode_file_header(b.data(), r->report_.file_bytes, path));

  bool indexed = false;
  if (options.use_index) {
    auto st = r->load_index();
    if (!st.ok() && st.error().code != ErrorCode::kCorrupt) return st.error();
    indexed = st.ok();
    if (!indexed) r->report_.index_problem = st.error().message;
  } else {
    r->report_.index_problem = "the index was not consulted (scan requested)";
  }
  if (indexed) {
    r->report_.index_used = true;
    if (options.verify_payloads) FVV_TRY(r->verify_all());
  } else {
    r->frames_.clear();
    r->report_.index_rebuilt = true;
    FVV_TRY(r->scan());
  }

  r->by_trigger_.reserve(r->frames_.size());
  for (std::size_t i = 0; i < r->frames_.size(); ++i) {
    r->by_trigger_.emplace_back(r->frames_[i].meta.trigger_index, i);
  }
  std::sort(r->by_trigger_.begin(), r->by_trigger_.end());
  return r;
}

// Uses the index at the end when it is present and consistent with the records it points to.
// kCorrupt (with what is wrong) when it cannot be used; other codes for I/O errors.
Status FrameLogReader::load_index() {
  const std::uint64_t size = report_.file_bytes;
  const int fd = fd_.get();
  const auto bad = [&](std::string_view what) {
    return make_error(ErrorCode::kCorrupt, "{}", what);
  };
  if (size < kFrameLogFileHeaderBytes + kFrameRecordMinBytes + kFrameLogFooterBytes) {
    return bad("no index (the file is too short for one)");
  }
  std::array<std::uint8_t, kFrameLogFooterBytes> footer{};
  FVV_TRY(pread_exact(fd, footer.data(), footer.size(), size - kFrameLogFooterBytes, path_));
  if (!footer_ok(footer.data())) {
    return bad("no index at the end (the writer did not close the log)");
  }
  const std::uint64_t index_offset = get_u64(footer.data() + ft::kIndexOffset);
  const std::uint64_t entries = get_u64(footer.data() + ft::kEntryCount);
  // Each frame record takes at least kFrameRecordMinBytes, so the entry count is bounded by the
  // file size before any multiplication.
  if (index_offset < kFrameLogFileHeaderBytes || index_offset > size ||
      entries > (index_offset - kFrameLogFileHeaderBytes) / kFrameRecordMinBytes ||
      index_offset + kFrameRecordMinBytes + entries * kFrameLogIndexEntryBytes +
              kFrameLogFooterBytes !=
          size) {
    return bad("the index footer points outside the file (stale or damaged index)");
  }
  const std::uint64_t record_bytes = kFrameRecordMinBytes + entries * kFrameLogIndexEntryBytes;
  std::vector<std::uint8_t> block(static_cast<std::size_t>(record_bytes));
  FVV_TRY(pread_exact(fd, block.data(), block.size(), index_offset, path_));
  const char* why = "";
  const auto ir = decode_record_header(block.data(), header_, record_bytes, &why);
  if (!ir || ir->kind != RecordKind::kIndex || ir->record_bytes != record_bytes ||
      !record_crc_ok(block.data(), record_bytes)) {
    return bad(fmt::format("the index record is damaged ({})", ir ? "CRC mismatch" : why));
  }
  frames_.clear();
  frames_.reserve(static_cast<std::size_t>(entries));
  std::array<std::uint8_t, kFrameRecordHeaderBytes> hb{};
  for (std::uint64_t k = 0; k < entries; ++k) {
    const std::uint8_t* e = block.data() + kFrameRecordHeaderBytes + k * kFrameLogIndexEntryBytes;
    const std::uint64_t number = get_u64(e);
    const std::uint64_t offset = get_u64(e + 8);
    const std::uint64_t trigger = get_u64(e + 16);
    const std::uint64_t floor = frames_.empty()
                                    ? kFrameLogFileHeaderBytes
                                    : frames_.back().offset + frames_.back().record_bytes;
    if (offset < floor || offset > index_offset - kFrameRecordMinBytes ||
        (!frames_.empty() && number <= frames_.back().frame_number)) {
      return bad(fmt::format("index entry {} is out of order or out of range (stale index)", k));
    }
    FVV_TRY(pread_exact(fd, hb.data(), hb.size(), offset, path_));
    const auto r = decode_record_header(hb.data(), header_, index_offset - offset, &why);
    if (!r || r->kind != RecordKind::kFrame || r->frame_number != number ||
        r->meta.trigger_index != trigger) {
      return bad(fmt::format("index entry {} (frame {}) does not match the record at byte {} ({})",
                             k, number, offset, r ? "different frame" : why));
    }
    frames_.push_back(
        FrameInfo{number, r->meta, offset, r->record_bytes, r->payload_bytes, r->codec});
  }
  report_.data_end = index_offset;
  return {};
}

// Checks every indexed record's CRC; moves bad ones from frames_ to the report.
Status FrameLogReader::verify_all() {
  FileWindow window(fd_.get(), report_.file_bytes, path_);
  std::vector<FrameInfo> good;
  good.reserve(frames_.size());
  for (const FrameInfo& f : frames_) {
    FVV_ASSIGN_OR_RETURN(const std::uint8_t* p, window.get(f.offset, f.record_bytes));
    if (record_crc_ok(p, f.record_bytes)) {
      good.push_back(f);
    } else {
      report_.bad_records.push_back(
          BadRecord{f.offset, f.record_bytes, f.frame_number, "record CRC mismatch"});
    }
  }
  frames_ = std::move(good);
  return {};
}

// Rebuilds the frame list by reading the file from the first record to the end.
Status FrameLogReader::scan() {
  const std::uint64_t end = report_.file_bytes;
  FileWindow window(fd_.get(), end, path_);
  std::uint64_t pos = kFrameLogFileHeaderBytes;
  constexpr std::uint64_t kNone = ~std::uint64_t{0};
  std::uint64_t damaged_since = kNone;  // start of the damaged range being skipped, or kNone
  std::uint64_t intact_end = pos;       // end of the last intact structure of any kind
  report_.data_end = pos;
  const auto close_damage = [&](std::uint64_t at) {
    if (damaged_since != kNone) {
      report_.bad_records.push_back(BadRecord{damaged_since, at - damaged_since, std::nullopt,
                                              "unreadable bytes (resynchronised on the next "
                                              "record)"});
      damaged_since = kNone;
    }
  };
  while (pos < end) {
    const std::uint64_t left = end - pos;
    std::optional<RecordHeader> r;
    const char* why = "";
    if (left >= kFrameRecordMinBytes) {
      FVV_ASSIGN_OR_RETURN(const std::uint8_t* hp, window.get(pos, kFrameRecordHeaderBytes));
      if (has_record_magic(hp)) r = decode_record_header(hp, header_, left, &why);
    }
    if (r) {
      FVV_ASSIGN_OR_RETURN(const std::uint8_t* p, window.get(pos, r->record_bytes));
      const bool crc_ok = record_crc_ok(p, r->record_bytes);
      close_damage(pos);
      if (!crc_ok) {
        report_.bad_records.push_back(BadRecord{
            pos, r->record_bytes,
            r->kind == RecordKind::kFrame ? std::optional<std::uint64_t>(r->frame_number)
                                          : std::nullopt,
            r->kind == RecordKind::kFrame ? "record CRC mismatch" : "damaged padding or index"});
      } else if (r->kind == RecordKind::kFrame) {
        frames_.push_back(
            FrameInfo{r->frame_number, r->meta, pos, r->record_bytes, r->payload_bytes, r->codec});
        report_.data_end = pos + r->record_bytes;
      } else if (r->kind == RecordKind::kPadding) {
        ++report_.padding_records;
        report_.data_end = pos + r->record_bytes;
      }
      pos += r->record_bytes;
      intact_end = pos;
      // An index record (stale here, or unusable) is normally followed by its footer.
      if (crc_ok && r->kind == RecordKind::kIndex && end - pos >= kFrameLogFooterBytes) {
        FVV_ASSIGN_OR_RETURN(const std::uint8_t* fp, window.get(pos, kFrameLogFooterBytes));
        if (footer_ok(fp)) {
          pos += kFrameLogFooterBytes;
          intact_end = pos;
        }
      }
      continue;
    }
    // Not a record here: skip to the next sync word.
    if (damaged_since == kNone) damaged_since = pos;
    std::uint64_t next = end;
    std::uint64_t from = pos + 1;
    while (from < end) {
      std::uint64_t avail = window.available_at(from);
      if (avail == 0) {
        FVV_TRY(window.get(from, std::min<std::uint64_t>(end - from, std::uint64_t{4} << 20)));
        avail = window.available_at(from);
      }
      FVV_ASSIGN_OR_RETURN(const std::uint8_t* p, window.get(from, avail));
      const void* hit = std::memchr(p, kRecordMagic[0], static_cast<std::size_t>(avail));
      if (hit == nullptr) {
        from += avail;
        continue;
      }
      const std::uint64_t at =
          from + static_cast<std::uint64_t>(static_cast<const std::uint8_t*>(hit) - p);
      if (end - at < kFrameRecordMinBytes) break;  // too close to the end to hold a record
      FVV_ASSIGN_OR_RETURN(const std::uint8_t* hp, window.get(at, kRecordMagic.size()));
      if (has_record_magic(hp)) {
        next = at;
        break;
      }
      from = at + 1;
    }
    pos = next;
  }
  if (damaged_since != kNone) {
    // Damage that runs to the end of the file is the torn tail.
    report_.tail_garbage_bytes = end - damaged_since;
  } else {
    report_.tail_garbage_bytes = end - intact_end;
  }
  return {};
}

const FrameInfo& FrameLogReader::info(std::size_t i) const {
  FVV_CHECK(i < frames_.size());
  return frames_[i];
}

std::optional<std::size_t> FrameLogReader::find_by_trigger(std::uint64_t trigger_index) const {
  const auto it = std::lower_bound(by_trigger_.begin(), by_trigger_.end(),
                                   std::pair<std::uint64_t, std::size_t>{trigger_index, 0});
  if (it == by_trigger_.end() || it->first != trigger_index) return std::nullopt;
  return it->second;
}

std::optional<std::size_t> FrameLogReader::find_by_frame_number(std::uint64_t frame_number) const {
  const auto it =
      std::lower_bound(frames_.begin(), frames_.end(), frame_number,
                       [](const FrameInfo& f, std::uint64_t n) { return f.frame_number < n; });
  if (it == frames_.end() || it->frame_number != frame_number) return std::nullopt;
  return static_cast<std::size_t>(it - frames_.begin());
}

namespace {

struct ZstdDctxDeleter {
  void operator()(ZSTD_DCtx* d) const { ZSTD_freeDCtx(d); }
};

}  // namespace

Status FrameLogReader::read_bytes(std::size_t i, std::vector<std::uint8_t>* out) const {
  if (i >= frames_.size()) {
    return make_error(ErrorCode::kOutOfRange,
                      "{}: frame position {} is out of range (the log has {})", path_.string(), i,
                      frames_.size());
  }
  const FrameInfo& f = frames_[i];
  const std::size_t raw = static_cast<std::size_t>(header_.frame_bytes());
  const std::size_t payload = static_cast<std::size_t>(f.payload_bytes);
  thread_local std::vector<std::uint8_t> compressed;
  std::array<std::uint8_t, kFrameRecordHeaderBytes> hb{};
  std::array<std::uint8_t, kFrameRecordTrailerBytes> tb{};
  std::uint8_t* payload_dst = nullptr;
  if (f.codec == FrameCodec::kNone) {
    out->resize(raw);
    payload_dst = out->data();
  } else {
    compressed.resize(payload);
    payload_dst = compressed.data();
  }
  // One positional read of header, payload and CRC, the payload straight into its destination.
  iovec iov[3] = {{hb.data(), hb.size()}, {payload_dst, payload}, {tb.data(), tb.size()}};
  std::uint64_t offset = f.offset;
  std::size_t total = hb.size() + payload + tb.size();
  int first = 0;
  while (total > 0) {
    const ssize_t r = ::preadv(fd_.get(), iov + first, 3 - first, static_cast<off_t>(offset));
    if (r < 0) {
      if (errno == EINTR) continue;
      return errno_error(errno, path_, "read failed");
    }
    if (r == 0) {
      return make_error(ErrorCode::kCorrupt, "{}: frame {} at byte {}: the file ended (it shrank?)",
                        path_.string(), f.frame_number, f.offset);
    }
    auto got = static_cast<std::size_t>(r);
    total -= got;
    offset += got;
    while (first < 3 && got >= iov[first].iov_len) {
      got -= iov[first].iov_len;
      ++first;
    }
    if (first < 3) {
      iov[first].iov_base = static_cast<std::uint8_t*>(iov[first].iov_base) + got;
      iov[first].iov_len -= got;
    }
  }
  const char* why = "";
  const auto r = decode_record_header(hb.data(), header_, f.record_bytes, &why);
  std::uint32_t crc = crc32c(hb);
  crc = crc32c_extend(crc, {payload_dst, payload});
  if (!r || r->frame_number != f.frame_number || r->payload_bytes != f.payload_bytes ||
      crc != get_u32(tb.data())) {
    return make_error(ErrorCode::kCorrupt,
                      "{}: frame {} at byte {} fails its CRC32C check (the payload is damaged): "
                      "skip this frame",
                      path_.string(), f.frame_number, f.offset);
  }
  if (f.codec == FrameCodec::kZstd) {
    thread_local std::unique_ptr<ZSTD_DCtx, ZstdDctxDeleter> dctx(ZSTD_createDCtx());
    if (!dctx)
      return make_error(ErrorCode::kInternal, "cannot create a zstd decompression context");
    out->resize(raw);
    const std::size_t n =
        ZSTD_decompressDCtx(dctx.get(), out->data(), raw, compressed.data(), payload);
    if (ZSTD_isError(n) || n != raw) {
      return make_error(ErrorCode::kCorrupt,
                        "{}: frame {} at byte {}: the zstd payload does not decode to one {}-byte "
                        "frame ({})",
                        path_.string(), f.frame_number, f.offset, raw,
                        ZSTD_isError(n) ? ZSTD_getErrorName(n) : "wrong size");
    }
  }
  return {};
}

Result<std::vector<std::uint8_t>> FrameLogReader::read_bytes(std::size_t i) const {
  std::vector<std::uint8_t> out;
  FVV_TRY(read_bytes(i, &out));
  return out;
}

Result<Image> FrameLogReader::read(std::size_t i) const {
  auto format = to_pixel_format(header_.format);
  if (!format.ok()) return format.error().with_context(path_.string());
  Image image;
  image.width = header_.width;
  image.height = header_.height;
  image.format = *format;
  image.stride = header_.width * bytes_per_pixel(*format);
  FVV_TRY(read_bytes(i, &image.data));
  return image;
}

Result<BitMask> FrameLogReader::read_mask(std::size_t i) const {
  if (header_.format != FrameFormat::kMask1) {
    return make_error(ErrorCode::kUnsupported, "{}: the log holds {} images, not masks",
                      path_.string(), to_string(header_.format));
  }
  FVV_ASSIGN_OR_RETURN(const std::vector<std::uint8_t> bytes, read_bytes(i));
  auto mask = unpack_mask(bytes, header_.width, header_.height);
  if (!mask.ok()) {
    return make_error(ErrorCode::kCorrupt, "{}: frame {}: {}", path_.string(),
                      frames_[i].frame_number, mask.error().message);
  }
  return mask;
}

// ---- recover -------------------------------------------------------------------------------

FrameLogRecovery counts_of(const FrameLogReader& reader) {
  FrameLogRecovery counts;
  counts.frames = reader.frame_count();
  if (counts.frames > 0) {
    counts.first_trigger = reader.meta(0).trigger_index;
    counts.last_trigger = reader.meta(reader.frame_count() - 1).trigger_index;
  }
  return counts;
}

Result<FrameLogRecovery> recover(const std::filesystem::path& path, bool verify_indexed_payloads) {
  FrameLogRecovery result;
  // One read: a log with a valid index is read through it (and left alone); without one, open
  // scans the whole file, verifying every record, which is the scan the recovery needs.
  FrameLogReaderOptions options;
  options.verify_payloads = verify_indexed_payloads;
  auto opened = FrameLogReader::open(path, options);
  if (!opened.ok() && verify_indexed_payloads) {
    // A closed log whose payloads cannot all be read (an I/O error): counted from its index, as
    // without the check (a recovery cannot mend it, and must not fail for it).
    options.verify_payloads = false;
    opened = FrameLogReader::open(path, options);
  }
  if (!opened.ok()) return opened.error();
  auto reader = std::move(*opened);
  const FrameLogScanReport& report = reader->report();
  result = counts_of(*reader);
  if (report.index_used) {  // a cleanly closed log
    result.bad_records = report.bad_records;
    return result;
  }
  const std::uint64_t cut = report.data_end;
  result.changed = true;
  result.truncated_bytes = report.file_bytes - cut;
  for (const BadRecord& b : report.bad_records) {
    if (b.offset < cut) result.bad_records.push_back(b);
  }

  UniqueFd fd(::open(path.c_str(), O_WRONLY | O_CLOEXEC));
  if (!fd.valid()) return errno_error(errno, path, "cannot open the frame log for recovery");
  if (::ftruncate(fd.get(), static_cast<off_t>(cut)) != 0) {
    return errno_error(errno, path, "cannot cut off the torn tail");
  }
  const std::size_t n = reader->frame_count();
  std::vector<std::uint8_t> block(kFrameRecordMinBytes + n * kFrameLogIndexEntryBytes +
                                  kFrameLogFooterBytes);
  RecordHeader r;
  r.kind = RecordKind::kIndex;
  r.payload_bytes = n * kFrameLogIndexEntryBytes;
  r.raw_bytes = r.payload_bytes;
  r.record_bytes = r.payload_bytes + kFrameRecordMinBytes;
  encode_record_header(r, block.data());
  for (std::size_t k = 0; k < n; ++k) {
    std::uint8_t* e = block.data() + kFrameRecordHeaderBytes + k * kFrameLogIndexEntryBytes;
    put_u64(e, reader->info(k).frame_number);
    put_u64(e + 8, reader->info(k).offset);
    put_u64(e + 16, reader->info(k).meta.trigger_index);
  }
  const std::size_t covered = static_cast<std::size_t>(r.record_bytes) - kFrameRecordTrailerBytes;
  put_u32(block.data() + covered, crc_of(block.data(), covered));
  const auto footer = encode_footer(cut, n);
  std::memcpy(block.data() + r.record_bytes, footer.data(), footer.size());
  std::size_t done = 0;
  while (done < block.size()) {
    const ssize_t w = ::pwrite(fd.get(), block.data() + done, block.size() - done,
                               static_cast<off_t>(cut + done));
    if (w < 0) {
      if (errno == EINTR) continue;
      return errno_error(errno, path, "cannot write the new index");
    }
    done += static_cast<std::size_t>(w);
  }
  if (::fdatasync(fd.get()) != 0) return errno_error(errno, path, "fdatasync failed");
  if (const int err = fd.close(); err != 0) return errno_error(err, path, "close failed");
  return result;
}

}  // namespace fvv
