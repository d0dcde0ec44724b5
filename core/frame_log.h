// The frame log: one append-only, lossless file of frames per camera (`<camera-id>.frames` in a
// session folder, and the same format under background/, calibration/ and silhouettes/). The
// simulator and the capture daemon write it; every offline stage reads it. docs/frame_log.md
// fixes the byte layout; in short (all integers little-endian):
//
//   file header   128 bytes: magic "FVVFRLOG", version 1, pixel format, width, height,
//                 creation time, camera id, CRC32C
//   records       one per frame: a 96-byte header (sync word F7 46 52 4D, kind, codec, lengths,
//                 frame number, trigger index, device/host timestamps, exposure, gain, flags,
//                 header CRC32C), the payload (raw or zstd-compressed image bytes), and a CRC32C
//                 over header and payload. Padding records (kind 2) may sit between frames: an
//                 O_DIRECT writer uses them to end a write on a block boundary.
//   index         written by close() and recover(): an index record (kind 3; per frame: frame
//                 number, file offset, trigger index) and a 32-byte footer at the very end.
//
// Crash safety: a file cut at any byte keeps every record that was complete before the cut.
// A reader uses the index when it is present and consistent, and otherwise rebuilds it by
// scanning from the start, resynchronising on the sync word after damaged bytes. It never
// trusts a length field: every length is bounded by the file size and by the frame size of the
// file header (plus zstd's worst-case expansion) before anything is allocated or read.
//
// Threads: a FrameLogWriter is used by one thread at a time (the daemon's writer thread); a
// FrameRecordEncoder likewise (one per compression thread). A FrameLogReader's const methods may
// run concurrently (positional reads, no shared file offset).
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/image.h"
#include "core/mask.h"
#include "core/result.h"
#include "core/unique_fd.h"

namespace fvv {

// ---- Formats and constants -------------------------------------------------------------------

// What a log's payloads are. The values are the on-disk codes (docs/frame_log.md): never change
// or reuse one.
enum class FrameFormat : std::uint8_t {
  kMono8 = 1,
  kRgb8 = 2,
  kBayerRggb8 = 3,
  kBayerBggr8 = 4,
  kBayerGrbg8 = 5,
  kBayerGbrg8 = 6,
  // A bit-packed binary mask (silhouettes): rows of ceil(width / 8) bytes, top row first; pixel x
  // is bit (x % 8) of byte (x / 8), bit 0 the least significant; bits past the width are 0.
  kMask1 = 16,
};

// "mono8", "rgb8", "bayer_rggb8", "bayer_bggr8", "bayer_grbg8", "bayer_gbrg8", "mask1".
std::string_view to_string(FrameFormat format);
// kInvalidArgument for another name; the message lists the valid ones.
Result<FrameFormat> parse_frame_format(std::string_view name);
FrameFormat to_frame_format(PixelFormat format);
// kUnsupported for kMask1 (a mask is not an Image: use read_mask / BitMask).
Result<PixelFormat> to_pixel_format(FrameFormat format);
// Bytes of one uncompressed frame: width * height * bytes per pixel, or ceil(width / 8) * height
// for kMask1. Sizes must be >= 0.
std::uint64_t frame_bytes(FrameFormat format, int width, int height);

// How a record's payload is stored.
enum class FrameCodec : std::uint8_t {
  kNone = 0,  // the frame's bytes as they are
  kZstd = 1,  // one zstd frame holding the frame's bytes (lossless)
};
// "none", "zstd".
std::string_view to_string(FrameCodec codec);
Result<FrameCodec> parse_frame_codec(std::string_view name);

// Byte sizes of the fixed structures (docs/frame_log.md).
inline constexpr std::size_t kFrameLogFileHeaderBytes = 128;
inline constexpr std::size_t kFrameRecordHeaderBytes = 96;
inline constexpr std::size_t kFrameRecordTrailerBytes = 4;  // the record CRC32C
inline constexpr std::size_t kFrameRecordMinBytes =
    kFrameRecordHeaderBytes + kFrameRecordTrailerBytes;
inline constexpr std::size_t kFrameLogFooterBytes = 32;
inline constexpr std::size_t kFrameLogIndexEntryBytes = 24;
// Largest payload of a padding record that a reader accepts (bytes).
inline constexpr std::uint64_t kMaxPaddingPayloadBytes = std::uint64_t{16} << 20;
// Largest uncompressed frame (bytes), Image's limit.
inline constexpr std::uint64_t kMaxFrameBytes = 0x7FFFFFFF;
// Current (and only) format version.
inline constexpr std::uint16_t kFrameLogVersion = 1;

// Record flags (FrameRecordMeta::flags). Writers set the bits that apply and leave the others 0;
// readers keep unknown bits as they are.
// The trigger index was inferred (the camera has no hardware trigger counter).
inline constexpr std::uint32_t kFrameFlagTriggerEstimated = 1u << 0;
// device_timestamp_ns is 0 because the camera has no clock.
inline constexpr std::uint32_t kFrameFlagNoDeviceTimestamp = 1u << 1;
// The camera delivered a partial frame (lost packets, zero-filled).
inline constexpr std::uint32_t kFrameFlagIncomplete = 1u << 2;

// ---- Header and metadata ---------------------------------------------------------------------

// The file header: what every frame of the log is.
struct FrameLogHeader {
  std::string camera_id;  // an identifier (check_identifier), at most 64 characters
  FrameFormat format = FrameFormat::kMono8;
  int width = 0;   // pixels, 1..65535
  int height = 0;  // pixels, 1..65535
  // When the log was created, CLOCK_REALTIME in ns since the Unix epoch; 0 in create() means
  // "now".
  std::int64_t created_realtime_ns = 0;

  // Bytes of one uncompressed frame.
  std::uint64_t frame_bytes() const { return fvv::frame_bytes(format, width, height); }
  // kInvalidArgument naming the bad field: camera id, a size outside 1..65535, or a frame larger
  // than kMaxFrameBytes.
  Status check() const;
  bool operator==(const FrameLogHeader&) const = default;
};

// Per-frame metadata, stored verbatim in the record header (ARCHITECTURE.md, "Time").
struct FrameRecordMeta {
  std::uint64_t trigger_index = 0;        // pulse index of the trigger line that exposed the frame
  std::uint64_t device_timestamp_ns = 0;  // the camera's own clock (ns; its epoch is the camera's)
  std::int64_t host_monotonic_ns = 0;     // CLOCK_MONOTONIC of the capture host at arrival (ns)
  std::int64_t host_realtime_ns = 0;      // CLOCK_REALTIME of the capture host at arrival (ns)
  double exposure_us = 0.0;               // exposure time (microseconds)
  double gain_db = 0.0;                   // analogue gain (decibels)
  std::uint32_t flags = 0;                // kFrameFlag* bits
  bool operator==(const FrameRecordMeta&) const = default;
};

// A frame as the reader found it in the file.
struct FrameInfo {
  std::uint64_t frame_number = 0;  // dense 0, 1, 2, ... in the order the writer appended
  FrameRecordMeta meta;
  std::uint64_t offset = 0;         // byte offset of the record in the file
  std::uint64_t record_bytes = 0;   // header + payload + CRC
  std::uint64_t payload_bytes = 0;  // stored (possibly compressed) payload
  FrameCodec codec = FrameCodec::kNone;
};

// ---- Writing ---------------------------------------------------------------------------------

// Encodes records into a caller's buffer, so that a thread other than the writer can compress,
// and a writer thread can batch many records into one large write (FrameLogWriter::
// append_encoded). Holds a zstd context: one encoder per thread.
class FrameRecordEncoder {
 public:
  // kInvalidArgument for a header that fails check() or a zstd level outside 1..19.
  static Result<FrameRecordEncoder> create(const FrameLogHeader& header,
                                           FrameCodec codec = FrameCodec::kNone,
                                           int zstd_level = 1);
  FrameRecordEncoder(FrameRecordEncoder&&) noexcept;
  FrameRecordEncoder& operator=(FrameRecordEncoder&&) noexcept;
  ~FrameRecordEncoder();

  // Appends one frame record to *out (grown as needed) and returns its size in bytes.
  // `payload` is one uncompressed frame: exactly header.frame_bytes() bytes (for kMask1 with the
  // bits past the width 0). With kZstd, a frame that does not get smaller is stored raw (the
  // record's codec says which). kInvalidArgument for a wrong payload size or mask padding bits
  // set, kInternal if zstd fails.
  Result<std::size_t> encode(std::uint64_t frame_number, const FrameRecordMeta& meta,
                             std::span<const std::uint8_t> payload, std::vector<std::uint8_t>* out);

  // Appends a padding record of exactly `bytes` bytes (>= kFrameRecordMinBytes and
  // <= kFrameRecordMinBytes + kMaxPaddingPayloadBytes; a bug otherwise: aborts). Readers skip it.
  static void encode_padding(std::size_t bytes, std::vector<std::uint8_t>* out);

  const FrameLogHeader& header() const { return header_; }
  FrameCodec codec() const { return codec_; }

 private:
  struct ZstdContext;
  FrameRecordEncoder(FrameLogHeader header, FrameCodec codec, int level);

  FrameLogHeader header_;
  FrameCodec codec_ = FrameCodec::kNone;
  int zstd_level_ = 1;
  std::unique_ptr<ZstdContext> zstd_;  // null for kNone
};

struct FrameLogWriterOptions {
  FrameCodec codec = FrameCodec::kNone;
  int zstd_level = 1;  // 1 (fast) .. 19 (small)
  // 0: every append() is one write(2) of the whole record, so a record is in the kernel (and
  // survives a crash of the process) when append returns. > 0: records gather in a buffer of
  // this many bytes that is written whenever it is full, and on flush(), sync() and close().
  std::size_t buffer_bytes = 0;
  // Open with O_DIRECT (bypassing the page cache). Needs buffer_bytes > 0 and a multiple of
  // direct_alignment. Every write is then a multiple of direct_alignment bytes at an aligned
  // offset; flush() ends a partial block with a padding record.
  bool direct_io = false;
  std::size_t direct_alignment = 4096;  // bytes, a power of two >= 512
  // Replace an existing file; otherwise create() refuses to touch one.
  bool overwrite = false;

  // kInvalidArgument naming the bad option.
  Status check() const;
};

// Appends frames to a new log. Create, append from one thread, close. If the process dies
// without close(), the file has no index but every record written so far is readable, and
// recover() makes it whole again.
class FrameLogWriter {
 public:
  // Creates the file and writes its header (with O_DIRECT, the header and a padding record up to
  // the first block boundary), so that even an empty log names its camera and format.
  // Errors: kInvalidArgument for a bad header or options, or a file that exists (without
  // overwrite); kNotFound when the folder does not exist; kUnsupported when the file system
  // refuses O_DIRECT; kNoSpace; kIo. Messages name the path.
  static Result<std::unique_ptr<FrameLogWriter>> create(const std::filesystem::path& path,
                                                        const FrameLogHeader& header,
                                                        const FrameLogWriterOptions& options = {});
  FrameLogWriter(const FrameLogWriter&) = delete;
  FrameLogWriter& operator=(const FrameLogWriter&) = delete;
  // Closes the log if close() was not called (errors are lost then: call close()).
  ~FrameLogWriter();

  // Appends one frame as frame number next_frame_number(). `payload` as in
  // FrameRecordEncoder::encode. After a failed write (kNoSpace, kIo) the writer is broken: every
  // later call returns that error again, and the file keeps what was complete (recover()).
  Status append(const FrameRecordMeta& meta, std::span<const std::uint8_t> payload);
  // The same from an Image of the log's format and size (any stride); kInvalidArgument otherwise.
  Status append(const FrameRecordMeta& meta, const Image& image);
  // The same from a mask of the log's size; the log's format must be kMask1.
  Status append(const FrameRecordMeta& meta, const BitMask& mask);

  // Appends records that a FrameRecordEncoder made for this log's header: frame records numbered
  // next_frame_number(), +1, ... and padding records, back to back. Each header is checked
  // (sync word, header CRC, lengths, frame number) before anything is written; kInvalidArgument
  // names the first bad one. The bytes go out in as few writes as the buffer allows.
  Status append_encoded(std::span<const std::uint8_t> records);

  // Writes buffered bytes to the kernel (with O_DIRECT, padded to a block boundary).
  Status flush();
  // flush() and fdatasync(2): what was appended is on the disk.
  Status sync();
  // Writes the index and footer, syncs the file and its folder, and closes it. Once closed,
  // every other call returns kInvalidArgument. Calling close() again returns the first result.
  Status close();

  std::uint64_t next_frame_number() const { return next_frame_number_; }
  std::uint64_t frames_written() const { return index_.size(); }
  // Bytes of the file so far, buffered bytes included.
  std::uint64_t bytes_written() const { return file_offset_; }
  const FrameLogHeader& header() const { return header_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  struct IndexEntry {
    std::uint64_t frame_number;
    std::uint64_t offset;
    std::uint64_t trigger_index;
  };
  struct AlignedFree {
    void operator()(std::uint8_t* p) const;
  };

  FrameLogWriter(std::filesystem::path path, FrameLogHeader header, FrameLogWriterOptions options,
                 UniqueFd fd, FrameRecordEncoder encoder);
  Status check_usable() const;
  // Queues bytes (buffered) or writes them (unbuffered); keeps file_offset_.
  Status put(std::span<const std::uint8_t> bytes);
  Status write_all(std::span<const std::uint8_t> bytes);
  Status flush_buffer(bool pad_to_block);
  Status fail(Error error);

  std::filesystem::path path_;
  FrameLogHeader header_;
  FrameLogWriterOptions options_;
  UniqueFd fd_;
  FrameRecordEncoder encoder_;
  std::vector<std::uint8_t> scratch_;                    // the record being encoded
  std::unique_ptr<std::uint8_t[], AlignedFree> buffer_;  // buffer_bytes + 2 blocks, aligned
  std::size_t buffer_capacity_ = 0;
  std::size_t buffered_ = 0;
  std::uint64_t file_offset_ = 0;
  std::uint64_t next_frame_number_ = 0;
  std::vector<IndexEntry> index_;
  std::optional<Error> failure_;  // sticky write error
  bool closed_ = false;
  Status close_result_;
};

// ---- Reading ---------------------------------------------------------------------------------

// A byte range the reader could not use.
struct BadRecord {
  std::uint64_t offset = 0;  // where it starts in the file
  std::uint64_t bytes = 0;   // how long it is
  // The frame number, when the record header was intact (a payload CRC mismatch).
  std::optional<std::uint64_t> frame_number;
  std::string reason;  // e.g. "record CRC mismatch", "unreadable bytes (resynchronised)"
};

// How the reader found the frames.
struct FrameLogScanReport {
  std::uint64_t file_bytes = 0;
  bool index_used = false;     // the index at the end was present and consistent
  bool index_rebuilt = false;  // the frames were found by scanning the file
  std::string index_problem;   // why the index was not used ("" when it was)
  // Bytes after the last intact structure (a record being written when the writer died, a torn
  // index): what recover() cuts off.
  std::uint64_t tail_garbage_bytes = 0;
  // Records with an intact header but a bad CRC, and damaged byte ranges in the middle (skipped;
  // their frames are not returned).
  std::vector<BadRecord> bad_records;
  std::uint64_t padding_records = 0;
  // Offset just past the last intact frame or padding record (or the file header).
  std::uint64_t data_end = 0;
};

struct FrameLogReaderOptions {
  // Read every record at open and check its CRC, so that frame_count() holds only intact
  // frames and bad ones are in the report. Off: with a valid index, open reads only the index
  // and the record headers (fast random access); a damaged payload then shows as kCorrupt from
  // read(). Without a valid index, open scans (and verifies) regardless.
  bool verify_payloads = true;
  // Off: ignore the index and scan (what recover() does).
  bool use_index = true;
};

class FrameLogReader {
 public:
  // Opens and indexes a log. Errors: kNotFound, kIo; kCorrupt when the file header is damaged or
  // the file is shorter than it (nothing in it can be interpreted); kUnsupported for a newer
  // format version. A damaged or cut body is not an error: see report().
  static Result<std::unique_ptr<FrameLogReader>> open(const std::filesystem::path& path,
                                                      const FrameLogReaderOptions& options = {});
  FrameLogReader(const FrameLogReader&) = delete;
  FrameLogReader& operator=(const FrameLogReader&) = delete;
  ~FrameLogReader() = default;

  const FrameLogHeader& header() const { return header_; }
  const std::filesystem::path& path() const { return path_; }
  const FrameLogScanReport& report() const { return report_; }

  // Intact frames, in file order (frame numbers increasing).
  std::size_t frame_count() const { return frames_.size(); }
  // i < frame_count() (a bug otherwise: aborts).
  const FrameInfo& info(std::size_t i) const;
  const FrameRecordMeta& meta(std::size_t i) const { return info(i).meta; }
  // Position of the first frame with this trigger index / frame number; nullopt when none.
  std::optional<std::size_t> find_by_trigger(std::uint64_t trigger_index) const;
  std::optional<std::size_t> find_by_frame_number(std::uint64_t frame_number) const;

  // The uncompressed bytes of frame i (frame_bytes() of them) into *out (resized; reuse it
  // across calls to avoid allocations). Re-checks the record CRC: kCorrupt if the file changed
  // or a payload is damaged (with verify_payloads off), or zstd data does not decode to exactly
  // one frame; kIo for a read error; kOutOfRange for i >= frame_count().
  Status read_bytes(std::size_t i, std::vector<std::uint8_t>* out) const;
  Result<std::vector<std::uint8_t>> read_bytes(std::size_t i) const;
  // Frame i as a tight Image; kUnsupported for a kMask1 log.
  Result<Image> read(std::size_t i) const;
  // Frame i of a kMask1 log; kUnsupported for another format.
  Result<BitMask> read_mask(std::size_t i) const;

 private:
  FrameLogReader() = default;
  Status load_index();
  Status scan();
  Status verify_all();

  std::filesystem::path path_;
  UniqueFd fd_;
  FrameLogHeader header_;
  FrameLogReaderOptions options_;
  FrameLogScanReport report_;
  std::vector<FrameInfo> frames_;
  std::vector<std::pair<std::uint64_t, std::size_t>> by_trigger_;  // sorted (trigger, position)
};

// Reads the file header only (for listing logs). Errors as FrameLogReader::open.
Result<FrameLogHeader> read_frame_log_header(const std::filesystem::path& path);

// What recover() did.
struct FrameLogRecovery {
  bool changed = false;                // false: the log was closed cleanly, nothing to do
  // Intact frames, all in the new index; of a closed log (changed false), the frames its index
  // lists, or with verify_indexed_payloads those of them whose records are intact.
  std::uint64_t frames = 0;
  std::uint64_t truncated_bytes = 0;   // torn tail (and stale index) bytes removed
  // Damaged ranges left in place and not in the new index; of a closed log (with
  // verify_indexed_payloads), its damaged records, which its index still lists.
  std::vector<BadRecord> bad_records;
  // The trigger indices of the first and last intact frame (none when there is no frame).
  std::optional<std::uint64_t> first_trigger, last_trigger;
};

// The counts of a log as `reader` finds it (frames, first and last trigger; nothing changed,
// no damaged record named): what recover() reports, and recover_session for a log it could
// only read.
FrameLogRecovery counts_of(const FrameLogReader& reader);

// Makes a log whose writer died whole again: scans it (ignoring any index), cuts the file after
// the last intact frame or padding record, appends a fresh index and footer, and syncs. Nothing
// that was complete on disk is lost; damaged records in the middle stay where they are and are
// left out of the index. A log with a valid index is left untouched (changed == false).
// Errors: as FrameLogReader::open (a damaged file header cannot be recovered: kCorrupt), and
// kIo / kNoSpace when truncating or writing fails (the file is then still scannable, and
// recover() can be run again). With `verify_indexed_payloads` a cleanly closed log is read
// whole too, so that `frames` counts its intact frames only and `bad_records` names damaged
// ones (a log without a valid index is always read whole: the scan verifies every record).
Result<FrameLogRecovery> recover(const std::filesystem::path& path, bool verify_indexed_payloads = false);

// Bit-packs a mask into a kMask1 payload (ceil(width / 8) bytes per row) and back.
std::vector<std::uint8_t> pack_mask(const BitMask& mask);
// kInvalidArgument when `bytes` is not frame_bytes(kMask1, width, height) long.
Result<BitMask> unpack_mask(std::span<const std::uint8_t> bytes, int width, int height);

}  // namespace fvv
