// BVH (Biovision hierarchy) motion files: a reader that copes with what real exporters write, a
// writer, and forward kinematics into fvv's world frame. Format notes, detection rules and the
// coordinate conversion are in docs/bvh.md.
//
// Frames and units:
//  - "file units" are whatever the file's numbers are in (cm, inches, CMU units...);
//    metres_per_unit() converts them to metres.
//  - "file frame" is the file's own axes (Y up or Z up); fvv's world frame is metres,
//    right-handed, +Z up. A Y-up file converts by (x, y, z) -> (x, -z, y), a rotation of +90
//    degrees about X; a Z-up file keeps its axes.
//  - Rotation channels are in degrees. A joint's local transform is
//      T(translation) * R(channel 1) * R(channel 2) * ... (rotation channels in the order listed,
//      applied to column vectors), with translation = OFFSET, plus or replaced by the position
//      channels (RootPositionMode), always expressed in the parent's frame whatever the position
//      channels' place in the list.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"

namespace fvv::motion {

// The axis that points up in a BVH file (the file's own frame). Always the positive direction.
enum class UpAxis { kY, kZ };

// How a joint's position channels combine with its OFFSET. One choice per file, applied to every
// joint that has position channels (usually only the root, hence the name):
//  kAdd:     translation = OFFSET + channels (Biovision's definition; e.g. the cmu-cc files,
//            whose root OFFSET is the standing hip height);
//  kReplace: on each axis that has a position channel the channel value replaces the OFFSET
//            component (exporters that write the full position in the channels, some of which
//            give every joint 6 channels repeating its OFFSET).
enum class RootPositionMode { kAdd, kReplace };

enum class ChannelType { kXposition, kYposition, kZposition, kXrotation, kYrotation, kZrotation };

const char* to_string(UpAxis up);              // "y" | "z"
const char* to_string(RootPositionMode mode);  // "add" | "replace"
const char* to_string(ChannelType type);       // "Xposition", ... as written in BVH files
bool is_position(ChannelType type);
int channel_axis(ChannelType type);  // 0 = X, 1 = Y, 2 = Z

// Parses "y"/"z" (any case, optional leading '+'). kInvalidArgument otherwise.
Result<UpAxis> parse_up_axis(std::string_view text);
// Parses "add" | "replace". kInvalidArgument otherwise.
Result<RootPositionMode> parse_root_position_mode(std::string_view text);
// Parses a length unit into metres per unit: "m", "cm", "mm", "in" (0.0254), "cmu" (0.056444, the
// CMU mocap database's unit), or a positive number of metres per unit ("0.01"). kInvalidArgument
// otherwise (zero, negative, not finite, above 1e6).
Result<double> parse_length_unit(std::string_view text);
// The name of a known unit ("m", "cm", "mm", "in", "cmu") or the number as text ("0.3048 m").
std::string length_unit_name(double metres_per_unit);

// Overrides for what the reader detects. Unset fields are detected (docs/bvh.md):
//  metres_per_unit: from the skeleton's height (m, cm, mm, in, cmu);
//  up: the axis (Y or Z) along which the skeleton is tallest in most frames;
//  root_position: the reading that puts the lowest joint over the clip closest to the floor.
struct BvhReadOptions {
  std::optional<double> metres_per_unit;
  std::optional<UpAxis> up;
  std::optional<RootPositionMode> root_position;
};

class BvhMotion;

// Parses BVH text. `source_name` (usually the file name) starts every error message:
// kParse "NAME:LINE: what is wrong; what to do" for malformed text (never a crash, memory bounded
// by the text's size); kInvalidArgument for bad options. Accepts any channel order, 0-6 channels
// on any joint, several ROOTs, CRLF/LF/CR line ends, tabs, no indentation, keywords in any case,
// "Frames:N" without a space, a UTF-8 byte-order mark.
Result<BvhMotion> parse_bvh(std::string_view text, std::string_view source_name,
                            const BvhReadOptions& options = {});

// One joint of the skeleton. End sites are joints too (end_site = true, no channels, no children),
// named "<parent>_End" unless the file names them ("End Site tip" -> "tip"); a generated name
// that would repeat another joint's gets a number ("Head_End2").
struct BvhJoint {
  std::string name;
  int parent = -1;  // index into the joint list, < own index; -1: root
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // file units, in the parent's frame
  std::vector<ChannelType> channels;  // file order; each type at most once; 0..6 of them
  bool end_site = false;
};

// How a motion's numbers are to be read. Part of every BvhMotion.
struct BvhConvention {
  double metres_per_unit = 1.0;  // > 0
  UpAxis up = UpAxis::kZ;
  RootPositionMode root_position = RootPositionMode::kAdd;
};

// A skeleton and its animation, as stored in a BVH file, plus how to interpret it. Immutable after
// construction; copyable. Thread-compatible (const methods may run concurrently).
class BvhMotion {
 public:
  // Builds a motion in code (for writing with write_bvh, e.g. the tracked body model).
  // `joints` lists parents before children (any such order; the writer nests them);
  // `channel_values` holds frame_count frames of channel_count() values each, frame-major, each
  // frame's values joint by joint in `joints` order and within a joint in its channel order.
  // Rotations in degrees, positions and offsets in file units. kInvalidArgument (saying which
  // joint or value) when: no joints or more than kMaxJoints; a parent index that does not precede
  // its child; an end site with channels or children; a name that is empty, repeated, longer than
  // 256 bytes, not UTF-8, or with control characters, leading/trailing or double spaces; a channel
  // type repeated on a joint; a value or offset not finite or beyond +-kMaxValue; a frame time not
  // in [1e-6, 3600] s; a wrong number of values; frame_count outside [0, kMaxFrames];
  // metres_per_unit not positive and finite.
  static Result<BvhMotion> create(std::vector<BvhJoint> joints, int frame_count,
                                  double frame_time_s, std::vector<double> channel_values,
                                  const BvhConvention& convention);

  static constexpr int kMaxJoints = 10000;  // end sites included
  static constexpr int kMaxDepth = 256;     // nesting levels
  static constexpr int kMaxFrames = 10'000'000;
  static constexpr double kMaxValue = 1e9;  // |offset| and |channel value| limit

  const std::vector<BvhJoint>& joints() const { return joints_; }
  int joint_count() const { return static_cast<int>(joints_.size()); }
  // Index of the first joint with this exact name, or -1 if there is none.
  int find_joint(std::string_view name) const;
  // Index of `joint`'s first value within a frame (its channels follow in order).
  int first_channel(int joint) const { return first_channel_[static_cast<size_t>(joint)]; }

  int frame_count() const { return frame_count_; }
  double frame_time_s() const { return frame_time_s_; }
  double fps() const { return 1.0 / frame_time_s_; }
  double duration_s() const { return frame_count_ * frame_time_s_; }
  int channel_count() const { return channel_count_; }  // values per frame
  // The raw values of one frame (file units, degrees); frame in [0, frame_count()) (checked).
  std::span<const double> frame_values(int frame) const;
  // All frames, frame-major: frame_count() * channel_count() values.
  const std::vector<double>& channel_data() const { return data_; }

  const BvhConvention& convention() const { return convention_; }
  double metres_per_unit() const { return convention_.metres_per_unit; }
  UpAxis up() const { return convention_.up; }
  RootPositionMode root_position() const { return convention_.root_position; }
  // What the reader detected and why, one sentence each, starting "unit: ", "up: ",
  // "root position: " (and others where a file needed a remark). Empty for motions from create().
  const std::vector<std::string>& notes() const { return notes_; }

  // Every joint's pose at `frame` (0-based; a frame outside [0, frame_count()) is a bug and
  // aborts): out->at(j) is world_from_joint for joint j in fvv's world frame, translation in
  // metres. Its rotation takes directions in the joint's own BVH frame to the world, so
  // world_from_joint * (child OFFSET * metres_per_unit()) is the child's position. Resizes *out.
  void world_transforms(int frame, std::vector<Eigen::Isometry3d>* out) const;
  // Every joint's (end sites included) world position in metres, +Z up, at `frame` (same
  // precondition). Resizes *out.
  void joint_positions(int frame, std::vector<Eigen::Vector3d>* out) const;

  // Height of the skeleton in metres: over the clip (up to 4000 evenly spaced frames, fewer for
  // skeletons of over 1000 joints; the rest pose when there are no frames or channels), the
  // largest difference between the highest and the lowest joint, roots that have children left
  // out (they are often helpers on the floor).
  double height_m() const;

  // The same motion (identical world positions) stored with other units and/or up axis: offsets
  // and position channels rescaled, and for a change of up axis the roots' channels re-expressed
  // (roots then get all six channels if they lacked any). Notes are kept.
  BvhMotion converted(UpAxis up, double metres_per_unit) const;

 private:
  friend Result<BvhMotion> parse_bvh(std::string_view, std::string_view, const BvhReadOptions&);
  BvhMotion() = default;
  // Evaluates every joint in file units and the file frame. values: channel_count() values, or
  // nullptr for the rest pose (all channels zero).
  void file_transforms(const double* values, RootPositionMode mode,
                       std::vector<Eigen::Isometry3d>* out) const;

  std::vector<BvhJoint> joints_;
  std::vector<int> first_channel_;
  int channel_count_ = 0;
  int frame_count_ = 0;
  double frame_time_s_ = 1.0 / 30.0;
  std::vector<double> data_;
  BvhConvention convention_;
  std::vector<std::string> notes_;
};

// Reads a BVH file. kNotFound if it does not exist, kIo if it cannot be read, kUnsupported above
// 1 GiB, otherwise as parse_bvh.
Result<BvhMotion> read_bvh(const std::filesystem::path& path, const BvhReadOptions& options = {});

// How to write: by default in the motion's own units and up axis. Set `up` = kY for tools that
// expect Y up (Blender's importer default, MotionBuilder).
struct BvhWriteOptions {
  std::optional<UpAxis> up;
  std::optional<double> metres_per_unit;
};

// Formats a motion as BVH text: tab-indented, LF line ends, joints nested in their tree order,
// numbers with up to 6 decimals (frame time exact). Roots with all three position channels are
// written with OFFSET 0 0 0 and the full position in the channels, so the file reads the same
// whether a tool adds or replaces (the other joints are written as stored). End sites are written
// as plain "End Site" (their names are not kept). Reading the text back gives the same joint
// positions to well under 1e-4 m.
std::string format_bvh(const BvhMotion& motion, const BvhWriteOptions& options = {});

// Writes format_bvh's text to `path` (through a temporary file in the same folder, renamed when
// complete). kIo (with the OS's reason) or kNoSpace on failure.
Status write_bvh(const BvhMotion& motion, const std::filesystem::path& path,
                 const BvhWriteOptions& options = {});

}  // namespace fvv::motion
