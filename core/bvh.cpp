// BVH reader, writer and forward kinematics. See core/bvh.h for the contract and docs/bvh.md for
// the detection rules.
#include "core/bvh.h"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <numbers>
#include <system_error>
#include <unordered_map>
#include <unordered_set>

namespace fvv::motion {
namespace {

constexpr double kCmuMetresPerUnit = 0.056444;
constexpr std::uintmax_t kMaxFileBytes = std::uintmax_t{1} << 30;
constexpr size_t kMaxNameBytes = 256;
constexpr int kMaxDetectionSamples = 4000;
// Detection evaluates at most this many joint poses per reading, however many frames a (small)
// file declares: a few hundred ms at worst.
constexpr int64_t kMaxDetectionJointPoses = 4'000'000;
// A standing adult's joints span about 1.5-1.8 m from toe to head (more with raised arms); the
// unit whose reading of the measured height is nearest to this (in log scale) wins.
constexpr double kNominalHeightM = 1.6;

struct KnownUnit {
  const char* name;
  double metres_per_unit;
};
constexpr std::array<KnownUnit, 5> kKnownUnits = {
    {{"m", 1.0}, {"cm", 0.01}, {"mm", 0.001}, {"in", 0.0254}, {"cmu", kCmuMetresPerUnit}}};

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    unsigned char x = static_cast<unsigned char>(a[i]);
    unsigned char y = static_cast<unsigned char>(b[i]);
    if (std::tolower(x) != std::tolower(y)) return false;
  }
  return true;
}

bool istarts_with(std::string_view s, std::string_view prefix) {
  return s.size() >= prefix.size() && iequals(s.substr(0, prefix.size()), prefix);
}

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\v' || c == '\f';
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_space(s.back())) s.remove_suffix(1);
  return s;
}

// Parses a whole token as a finite double ("+1.5", ".25", "-3e2"; not "nan", "inf", "1,5").
std::optional<double> parse_double(std::string_view t) {
  if (!t.empty() && t[0] == '+') {
    t.remove_prefix(1);
    if (!t.empty() && (t[0] == '+' || t[0] == '-')) return std::nullopt;
  }
  if (t.empty()) return std::nullopt;
  double v = 0.0;
  auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  if (ec != std::errc() || end != t.data() + t.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

std::optional<int64_t> parse_int(std::string_view t) {
  if (!t.empty() && t[0] == '+') t.remove_prefix(1);
  if (t.empty() || t[0] == '-' || t[0] == '+') return std::nullopt;
  int64_t v = 0;
  auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
  if (ec != std::errc() || end != t.data() + t.size()) return std::nullopt;
  return v;
}

// Why a name is unusable, or empty if it is fine. Names must survive a write/read round trip and
// go into JSON: UTF-8, printable, single spaces only, no leading/trailing space.
std::string name_problem(std::string_view name) {
  if (name.empty()) return "it is empty";
  if (name.size() > kMaxNameBytes) return fmt::format("it is longer than {} bytes", kMaxNameBytes);
  if (name.front() == ' ' || name.back() == ' ') return "it starts or ends with a space";
  if (name.find("  ") != std::string_view::npos) return "it has two spaces in a row";
  if (name == "{" || name.ends_with(" {") || name == "}") return "it is or ends with a brace";
  size_t i = 0;
  while (i < name.size()) {
    unsigned char c = static_cast<unsigned char>(name[i]);
    if (c < 0x20 || c == 0x7f) return "it contains a control character";
    int len = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xe ? 3 : (c >> 3) == 0x1e ? 4 : 0;
    if (len == 0 || i + static_cast<size_t>(len) > name.size()) return "it is not valid UTF-8";
    uint32_t cp = len == 1 ? c : len == 2 ? (c & 0x1fu) : len == 3 ? (c & 0x0fu) : (c & 0x07u);
    for (int k = 1; k < len; ++k) {
      unsigned char cc = static_cast<unsigned char>(name[i + static_cast<size_t>(k)]);
      if ((cc >> 6) != 0x2) return "it is not valid UTF-8";
      cp = (cp << 6) | (cc & 0x3fu);
    }
    const uint32_t min_cp[] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < min_cp[len] || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) {
      return "it is not valid UTF-8";
    }
    i += static_cast<size_t>(len);
  }
  return {};
}

std::optional<ChannelType> channel_from_name(std::string_view s) {
  static constexpr std::array<ChannelType, 6> kAll = {
      ChannelType::kXposition, ChannelType::kYposition, ChannelType::kZposition,
      ChannelType::kXrotation, ChannelType::kYrotation, ChannelType::kZrotation};
  for (ChannelType t : kAll) {
    if (iequals(s, to_string(t))) return t;
  }
  return std::nullopt;
}

// Rotation by `degrees` about axis 0/1/2 (right-handed, column vectors).
Eigen::Matrix3d axis_rotation(int axis, double degrees) {
  const double a = degrees * (std::numbers::pi / 180.0);
  const double c = std::cos(a);
  const double s = std::sin(a);
  Eigen::Matrix3d r;
  switch (axis) {
    case 0:
      r << 1, 0, 0, 0, c, -s, 0, s, c;
      break;
    case 1:
      r << c, 0, s, 0, 1, 0, -s, 0, c;
      break;
    default:
      r << c, -s, 0, s, c, 0, 0, 0, 1;
      break;
  }
  return r;
}

// world_from_file for a file's up axis: Y-up maps (x, y, z) -> (x, -z, y) (+90 degrees about X).
Eigen::Matrix3d world_from_file(UpAxis up) {
  Eigen::Matrix3d c = Eigen::Matrix3d::Identity();
  if (up == UpAxis::kY) c << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  return c;
}

// Decomposes r = R_a0(t0) * R_a1(t1) * R_a2(t2) (distinct axes a0, a1, a2) into degrees.
std::array<double, 3> euler_degrees(const Eigen::Matrix3d& r, const std::array<int, 3>& axes) {
  const int i = axes[0];
  const int j = axes[1];
  const int k = axes[2];
  const double s = ((j - i + 3) % 3 == 1) ? 1.0 : -1.0;  // +1 for cyclic orders (XYZ, YZX, ZXY)
  const double sin_b = std::clamp(s * r(i, k), -1.0, 1.0);
  const double cos_b = std::hypot(r(i, i), r(i, j));
  double a0 = 0.0;
  double a2 = 0.0;
  const double b = std::atan2(sin_b, cos_b);
  if (cos_b > 1e-9) {
    a0 = std::atan2(-s * r(j, k), r(k, k));
    a2 = std::atan2(-s * r(i, j), r(i, i));
  } else {
    // Gimbal lock: only a0 + a2 (or a0 - a2) is defined; put it all in a0.
    a0 = std::atan2(s * r(k, j), r(j, j));
  }
  constexpr double kDeg = 180.0 / std::numbers::pi;
  return {a0 * kDeg, b * kDeg, a2 * kDeg};
}

// The value equal to `angle` modulo 360 nearest to `previous` (keeps curves continuous).
double unwrap_degrees(double angle, double previous) {
  return angle + 360.0 * std::round((previous - angle) / 360.0);
}

// Formats a value with at most 6 decimals, trailing zeros dropped ("5.23", "-0.5", "0").
void append_number(std::string* out, double v) {
  char buf[64];
  auto res = std::to_chars(buf, buf + sizeof(buf), v, std::chars_format::fixed, 6);
  FVV_CHECK(res.ec == std::errc());
  std::string_view s(buf, static_cast<size_t>(res.ptr - buf));
  if (s.find('.') != std::string_view::npos) {
    while (s.back() == '0') s.remove_suffix(1);
    if (s.back() == '.') s.remove_suffix(1);
  }
  if (s == "-0") s = "0";
  out->append(s);
}

template <typename... Args>
Error bad(fmt::format_string<Args...> format, Args&&... args) {
  return Error{ErrorCode::kInvalidArgument,
               "BvhMotion::create: " + fmt::format(format, std::forward<Args>(args)...)};
}

Error parse_error(std::string_view source, int line, const std::string& what) {
  return Error{ErrorCode::kParse, fmt::format("{}:{}: {}", source, line, what)};
}

// Splits BVH text into whitespace-separated tokens, counting lines (LF, CRLF and lone CR all end
// a line). Tokens are views into the text.
class Lexer {
 public:
  struct Token {
    std::string_view text;  // empty at the end of the text
    int line = 0;
  };

  explicit Lexer(std::string_view text) : text_(text) {
    if (text_.starts_with("\xEF\xBB\xBF")) pos_ = 3;  // UTF-8 byte-order mark
  }

  // At the end of the text the token is empty and its line is that of the last token (so that
  // "the file ends" errors name the last line with content).
  Token next() {
    skip_space(/*newlines=*/true);
    if (pos_ >= text_.size()) return Token{{}, last_line_};
    Token t{{}, line_};
    size_t start = pos_;
    while (pos_ < text_.size() && !is_space(text_[pos_])) ++pos_;
    t.text = text_.substr(start, pos_ - start);
    last_line_ = line_;
    return t;
  }

  Token peek() {
    Lexer copy = *this;
    return copy.next();
  }

  // Tokens left on the current line, stopping before a "{" token or the line end.
  std::vector<Token> rest_of_line() {
    std::vector<Token> out;
    for (;;) {
      skip_space(/*newlines=*/false);
      if (pos_ >= text_.size() || text_[pos_] == '\n' || text_[pos_] == '\r') break;
      Lexer copy = *this;
      Token t = copy.next();
      if (t.text == "{") break;
      *this = copy;
      out.push_back(t);
    }
    return out;
  }

  // The rest of the current line (after the last token) and the following lines, one per call,
  // without line ends. Returns false at the end of the text.
  bool next_line(std::string_view* line, int* line_no) {
    if (pos_ >= text_.size()) return false;
    size_t start = pos_;
    while (pos_ < text_.size() && text_[pos_] != '\n' && text_[pos_] != '\r') ++pos_;
    *line = text_.substr(start, pos_ - start);
    *line_no = line_;
    if (!trim(*line).empty()) last_line_ = line_;
    if (pos_ < text_.size()) {
      if (text_[pos_] == '\r' && pos_ + 1 < text_.size() && text_[pos_ + 1] == '\n') ++pos_;
      ++pos_;
      ++line_;
    }
    return true;
  }

  size_t remaining_bytes() const { return text_.size() - pos_; }
  // The last line that had a token or non-blank text on it (1 before any).
  int last_line() const { return last_line_; }

 private:
  void skip_space(bool newlines) {
    while (pos_ < text_.size() && is_space(text_[pos_])) {
      char c = text_[pos_];
      if (c == '\n' || c == '\r') {
        if (!newlines) return;
        if (c == '\r' && pos_ + 1 < text_.size() && text_[pos_ + 1] == '\n') ++pos_;
        ++line_;
      }
      ++pos_;
    }
  }

  std::string_view text_;
  size_t pos_ = 0;
  int line_ = 1;
  int last_line_ = 1;
};

std::string join_tokens(const std::vector<Lexer::Token>& tokens, size_t first) {
  std::string s;
  for (size_t i = first; i < tokens.size(); ++i) {
    if (!s.empty()) s += ' ';
    s.append(tokens[i].text);
  }
  return s;
}

// What one reading (a root-position mode) of a skeleton looks like over the clip, in file units.
struct Measurement {
  UpAxis up = UpAxis::kY;
  double median_extent_y = 0.0;  // median over sampled frames of the body's extent along Y
  double median_extent_z = 0.0;
  double lowest = 0.0;  // lowest body joint over the sampled frames, along `up`
  double height = 0.0;  // largest extent along `up` over the sampled frames
};

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

const char* to_string(UpAxis up) { return up == UpAxis::kY ? "y" : "z"; }

const char* to_string(RootPositionMode mode) {
  return mode == RootPositionMode::kAdd ? "add" : "replace";
}

const char* to_string(ChannelType type) {
  switch (type) {
    case ChannelType::kXposition:
      return "Xposition";
    case ChannelType::kYposition:
      return "Yposition";
    case ChannelType::kZposition:
      return "Zposition";
    case ChannelType::kXrotation:
      return "Xrotation";
    case ChannelType::kYrotation:
      return "Yrotation";
    case ChannelType::kZrotation:
      return "Zrotation";
  }
  return "?";
}

bool is_position(ChannelType type) {
  return type == ChannelType::kXposition || type == ChannelType::kYposition ||
         type == ChannelType::kZposition;
}

int channel_axis(ChannelType type) {
  switch (type) {
    case ChannelType::kXposition:
    case ChannelType::kXrotation:
      return 0;
    case ChannelType::kYposition:
    case ChannelType::kYrotation:
      return 1;
    case ChannelType::kZposition:
    case ChannelType::kZrotation:
      return 2;
  }
  return 0;
}

Result<UpAxis> parse_up_axis(std::string_view text) {
  std::string_view t = trim(text);
  if (t.starts_with('+')) t.remove_prefix(1);
  if (iequals(t, "y")) return UpAxis::kY;
  if (iequals(t, "z")) return UpAxis::kZ;
  return make_error(ErrorCode::kInvalidArgument, "up axis {} is not 'y' or 'z'", quote(text));
}

Result<RootPositionMode> parse_root_position_mode(std::string_view text) {
  std::string_view t = trim(text);
  if (iequals(t, "add")) return RootPositionMode::kAdd;
  if (iequals(t, "replace")) return RootPositionMode::kReplace;
  return make_error(ErrorCode::kInvalidArgument, "root position mode {} is not 'add' or 'replace'",
                    quote(text));
}

Result<double> parse_length_unit(std::string_view text) {
  std::string_view t = trim(text);
  for (const KnownUnit& u : kKnownUnits) {
    if (iequals(t, u.name)) return u.metres_per_unit;
  }
  if (iequals(t, "inch") || iequals(t, "inches")) return 0.0254;
  std::optional<double> v = parse_double(t);
  if (!v || *v <= 0.0 || *v > 1e6) {
    return make_error(ErrorCode::kInvalidArgument,
                      "unit {} is not m, cm, mm, in, cmu or a positive number of metres per unit",
                      quote(text));
  }
  return *v;
}

std::string length_unit_name(double metres_per_unit) {
  for (const KnownUnit& u : kKnownUnits) {
    if (std::abs(metres_per_unit - u.metres_per_unit) <= 1e-9 * u.metres_per_unit) return u.name;
  }
  return fmt::format("{:g} m", metres_per_unit);
}

// ---------------------------------------------------------------------------------------------
// BvhMotion

Result<BvhMotion> BvhMotion::create(std::vector<BvhJoint> joints, int frame_count,
                                    double frame_time_s, std::vector<double> channel_values,
                                    const BvhConvention& convention) {
  if (joints.empty()) return bad("the skeleton has no joints");
  if (joints.size() > static_cast<size_t>(kMaxJoints)) {
    return bad("{} joints is more than the limit of {}", joints.size(), kMaxJoints);
  }
  if (!(std::isfinite(convention.metres_per_unit) && convention.metres_per_unit > 0.0)) {
    return bad("metres_per_unit {} must be positive and finite", convention.metres_per_unit);
  }
  if (!(frame_time_s >= 1e-6 && frame_time_s <= 3600.0)) {
    return bad("frame time {} s is outside [1e-6, 3600] s", frame_time_s);
  }
  if (frame_count < 0 || frame_count > kMaxFrames) {
    return bad("frame count {} is outside [0, {}]", frame_count, kMaxFrames);
  }
  std::unordered_set<std::string_view> names;
  std::vector<int> depth(joints.size(), 0);
  std::vector<bool> has_child(joints.size(), false);
  int channels = 0;
  for (size_t i = 0; i < joints.size(); ++i) {
    const BvhJoint& j = joints[i];
    std::string problem = name_problem(j.name);
    if (!problem.empty())
      return bad("joint {}: name {} is unusable: {}", i, quote(j.name), problem);
    if (!names.insert(j.name).second) return bad("joint name '{}' is used twice", j.name);
    if (j.parent >= static_cast<int>(i) || j.parent < -1) {
      return bad("joint '{}' has parent {}; parents must come before their children", j.name,
                 j.parent);
    }
    if (j.parent >= 0) {
      const size_t p = static_cast<size_t>(j.parent);
      if (joints[p].end_site) return bad("end site '{}' has a child '{}'", joints[p].name, j.name);
      has_child[p] = true;
      depth[i] = depth[p] + 1;
      if (depth[i] >= kMaxDepth)
        return bad("joint '{}' is nested deeper than {}", j.name, kMaxDepth);
    }
    if (j.end_site && !j.channels.empty()) return bad("end site '{}' has channels", j.name);
    if (j.channels.size() > 6) return bad("joint '{}' has more than 6 channels", j.name);
    unsigned seen = 0;
    for (ChannelType c : j.channels) {
      unsigned bit = 1u << static_cast<unsigned>(c);
      if (seen & bit) return bad("joint '{}' lists {} twice", j.name, to_string(c));
      seen |= bit;
    }
    for (int a = 0; a < 3; ++a) {
      if (!(std::abs(j.offset[a]) <= kMaxValue)) {
        return bad("joint '{}' has OFFSET component {} beyond +-{}", j.name, j.offset[a],
                   kMaxValue);
      }
    }
    channels += static_cast<int>(j.channels.size());
  }
  if (channel_values.size() != static_cast<size_t>(frame_count) * static_cast<size_t>(channels)) {
    return bad("{} values given for {} frames of {} channels", channel_values.size(), frame_count,
               channels);
  }
  for (size_t i = 0; i < channel_values.size(); ++i) {
    if (!(std::abs(channel_values[i]) <= kMaxValue)) {
      return bad("value {} (frame {}) is {}, not finite or beyond +-{}", i,
                 channels ? i / static_cast<size_t>(channels) : 0, channel_values[i], kMaxValue);
    }
  }
  BvhMotion m;
  m.joints_ = std::move(joints);
  m.first_channel_.resize(m.joints_.size());
  int next = 0;
  for (size_t i = 0; i < m.joints_.size(); ++i) {
    m.first_channel_[i] = next;
    next += static_cast<int>(m.joints_[i].channels.size());
  }
  m.channel_count_ = channels;
  m.frame_count_ = frame_count;
  m.frame_time_s_ = frame_time_s;
  m.data_ = std::move(channel_values);
  m.convention_ = convention;
  return m;
}

int BvhMotion::find_joint(std::string_view name) const {
  for (size_t i = 0; i < joints_.size(); ++i) {
    if (joints_[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

std::span<const double> BvhMotion::frame_values(int frame) const {
  FVV_CHECK(frame >= 0 && frame < frame_count_);
  return std::span<const double>(data_).subspan(
      static_cast<size_t>(frame) * static_cast<size_t>(channel_count_),
      static_cast<size_t>(channel_count_));
}

void BvhMotion::file_transforms(const double* values, RootPositionMode mode,
                                std::vector<Eigen::Isometry3d>* out) const {
  out->resize(joints_.size());
  for (size_t i = 0; i < joints_.size(); ++i) {
    const BvhJoint& j = joints_[i];
    Eigen::Vector3d t = j.offset;
    Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
    const double* v = values ? values + first_channel_[i] : nullptr;
    for (size_t c = 0; c < j.channels.size(); ++c) {
      const double x = v ? v[c] : 0.0;
      const int axis = channel_axis(j.channels[c]);
      if (is_position(j.channels[c])) {
        t[axis] = mode == RootPositionMode::kReplace ? x : t[axis] + x;
      } else {
        r = r * axis_rotation(axis, x);
      }
    }
    Eigen::Isometry3d local = Eigen::Isometry3d::Identity();
    local.linear() = r;
    local.translation() = t;
    (*out)[i] = j.parent < 0 ? local : (*out)[static_cast<size_t>(j.parent)] * local;
  }
}

void BvhMotion::world_transforms(int frame, std::vector<Eigen::Isometry3d>* out) const {
  FVV_CHECK(frame >= 0 && frame < frame_count_);
  file_transforms(data_.data() + static_cast<size_t>(frame) * static_cast<size_t>(channel_count_),
                  convention_.root_position, out);
  const Eigen::Matrix3d c = world_from_file(convention_.up);
  const double s = convention_.metres_per_unit;
  for (Eigen::Isometry3d& t : *out) {
    t.linear() = c * t.linear();
    t.translation() = s * (c * t.translation());
  }
}

void BvhMotion::joint_positions(int frame, std::vector<Eigen::Vector3d>* out) const {
  std::vector<Eigen::Isometry3d> poses;
  world_transforms(frame, &poses);
  out->resize(poses.size());
  for (size_t i = 0; i < poses.size(); ++i) (*out)[i] = poses[i].translation();
}

namespace {

// Measures a motion under one root-position reading over up to kMaxDetectionSamples frames (the
// rest pose if it has none). `up`: the axis to use, or nullopt to detect it.
Measurement measure(const BvhMotion& m, RootPositionMode mode, std::optional<UpAxis> up,
                    const std::function<void(const double*, RootPositionMode,
                                             std::vector<Eigen::Isometry3d>*)>& evaluate) {
  const auto& joints = m.joints();
  std::vector<bool> has_child(joints.size(), false);
  for (const BvhJoint& j : joints) {
    if (j.parent >= 0) has_child[static_cast<size_t>(j.parent)] = true;
  }
  // Body joints: all but roots with children (those are often helpers left on the floor while
  // the body walks away). A skeleton of lone roots keeps them all.
  std::vector<size_t> body;
  for (size_t i = 0; i < joints.size(); ++i) {
    if (!(joints[i].parent < 0 && has_child[i])) body.push_back(i);
  }
  if (body.empty()) {
    for (size_t i = 0; i < joints.size(); ++i) body.push_back(i);
  }
  std::vector<int> frames;
  if (m.frame_count() > 0 && m.channel_count() == 0) {
    frames.push_back(0);  // without channels every frame is the rest pose
  } else if (m.frame_count() > 0) {
    const int samples = static_cast<int>(std::clamp<int64_t>(
        kMaxDetectionJointPoses / std::max(1, m.joint_count()), 1, kMaxDetectionSamples));
    const int stride = std::max(1, (m.frame_count() + samples - 1) / samples);
    for (int f = 0; f < m.frame_count(); f += stride) frames.push_back(f);
    if (frames.back() != m.frame_count() - 1) frames.push_back(m.frame_count() - 1);
  } else {
    frames.push_back(-1);
  }
  std::vector<double> ext_y, ext_z, low_y, low_z;
  std::vector<Eigen::Isometry3d> poses;
  const double* data = m.channel_data().data();
  for (int f : frames) {
    const double* values =
        f < 0 ? nullptr : data + static_cast<size_t>(f) * static_cast<size_t>(m.channel_count());
    evaluate(values, mode, &poses);
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
    Eigen::Vector3d hi = -lo;
    for (size_t i : body) {
      lo = lo.cwiseMin(poses[i].translation());
      hi = hi.cwiseMax(poses[i].translation());
    }
    ext_y.push_back(hi.y() - lo.y());
    ext_z.push_back(hi.z() - lo.z());
    low_y.push_back(lo.y());
    low_z.push_back(lo.z());
  }
  Measurement r;
  r.median_extent_y = median(ext_y);
  r.median_extent_z = median(ext_z);
  r.up = up ? *up : (r.median_extent_z > r.median_extent_y ? UpAxis::kZ : UpAxis::kY);
  const auto& low = r.up == UpAxis::kY ? low_y : low_z;
  const auto& ext = r.up == UpAxis::kY ? ext_y : ext_z;
  r.lowest = *std::min_element(low.begin(), low.end());
  r.height = *std::max_element(ext.begin(), ext.end());
  return r;
}

std::string metres(double v) { return fmt::format("{:.3f} m", v); }

}  // namespace

double BvhMotion::height_m() const {
  auto eval = [this](const double* v, RootPositionMode mode, std::vector<Eigen::Isometry3d>* o) {
    file_transforms(v, mode, o);
  };
  return measure(*this, convention_.root_position, convention_.up, eval).height *
         convention_.metres_per_unit;
}

BvhMotion BvhMotion::converted(UpAxis up, double metres_per_unit) const {
  FVV_CHECK(std::isfinite(metres_per_unit) && metres_per_unit > 0.0);
  BvhMotion out = *this;
  out.notes_ = {fmt::format(
      "converted from {}, {} up to {}, {} up", length_unit_name(convention_.metres_per_unit),
      to_string(convention_.up), length_unit_name(metres_per_unit), to_string(up))};
  out.convention_.up = up;
  out.convention_.metres_per_unit = metres_per_unit;
  const double k = convention_.metres_per_unit / metres_per_unit;
  // new_file_from_old_file = world_from_new^T * world_from_old (both proper rotations).
  const Eigen::Matrix3d m = world_from_file(up).transpose() * world_from_file(convention_.up);
  const bool rotate = up != convention_.up;
  const RootPositionMode mode = convention_.root_position;

  for (BvhJoint& j : out.joints_) {
    j.offset *= k;
    if (rotate && j.parent < 0) {
      j.offset = m * j.offset;
      int npos = 0, nrot = 0;
      for (ChannelType c : j.channels) (is_position(c) ? npos : nrot)++;
      if (npos != 3 || nrot != 3) {
        std::vector<ChannelType> rot;
        for (ChannelType c : j.channels) {
          if (!is_position(c)) rot.push_back(c);
        }
        for (ChannelType c :
             {ChannelType::kZrotation, ChannelType::kXrotation, ChannelType::kYrotation}) {
          if (std::find(rot.begin(), rot.end(), c) == rot.end()) rot.push_back(c);
        }
        j.channels = {ChannelType::kXposition, ChannelType::kYposition, ChannelType::kZposition};
        j.channels.insert(j.channels.end(), rot.begin(), rot.end());
      }
    }
  }
  int next = 0;
  for (size_t i = 0; i < out.joints_.size(); ++i) {
    out.first_channel_[i] = next;
    next += static_cast<int>(out.joints_[i].channels.size());
  }
  out.channel_count_ = next;
  out.data_.assign(static_cast<size_t>(frame_count_) * static_cast<size_t>(next), 0.0);

  std::vector<std::array<double, 3>> previous_angles(joints_.size(), {0.0, 0.0, 0.0});
  for (int f = 0; f < frame_count_; ++f) {
    const double* src = data_.data() + static_cast<size_t>(f) * static_cast<size_t>(channel_count_);
    double* dst = out.data_.data() + static_cast<size_t>(f) * static_cast<size_t>(next);
    for (size_t i = 0; i < joints_.size(); ++i) {
      const BvhJoint& old_joint = joints_[i];
      const BvhJoint& new_joint = out.joints_[i];
      const double* v = src + first_channel_[i];
      double* w = dst + out.first_channel_[i];
      if (!(rotate && old_joint.parent < 0)) {
        for (size_t c = 0; c < old_joint.channels.size(); ++c) {
          w[c] = is_position(old_joint.channels[c]) ? v[c] * k : v[c];
        }
        continue;
      }
      // A root under a change of up axis: new local = (m * R, k * m * t).
      Eigen::Vector3d t = old_joint.offset;
      Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
      for (size_t c = 0; c < old_joint.channels.size(); ++c) {
        const int axis = channel_axis(old_joint.channels[c]);
        if (is_position(old_joint.channels[c])) {
          t[axis] = mode == RootPositionMode::kReplace ? v[c] : t[axis] + v[c];
        } else {
          r = r * axis_rotation(axis, v[c]);
        }
      }
      const Eigen::Vector3d t_new = k * (m * t);
      const Eigen::Matrix3d r_new = m * r;
      std::array<int, 3> axes{};
      int n = 0;
      for (ChannelType c : new_joint.channels) {
        if (!is_position(c)) axes[static_cast<size_t>(n++)] = channel_axis(c);
      }
      std::array<double, 3> angles = euler_degrees(r_new, axes);
      for (size_t a = 0; a < 3; ++a) {
        if (f > 0) angles[a] = unwrap_degrees(angles[a], previous_angles[i][a]);
      }
      previous_angles[i] = angles;
      n = 0;
      for (size_t c = 0; c < new_joint.channels.size(); ++c) {
        const int axis = channel_axis(new_joint.channels[c]);
        if (is_position(new_joint.channels[c])) {
          w[c] = mode == RootPositionMode::kReplace ? t_new[axis]
                                                    : t_new[axis] - new_joint.offset[axis];
        } else {
          w[c] = angles[static_cast<size_t>(n++)];
        }
      }
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Reading

Result<BvhMotion> read_bvh(const std::filesystem::path& path, const BvhReadOptions& options) {
  const std::string name = path.string();
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) {
    return make_error(ErrorCode::kNotFound, "{}: no such file; check the path", name);
  }
  if (std::filesystem::is_directory(status)) {
    return make_error(ErrorCode::kIo, "{}: is a folder, not a BVH file", name);
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return make_error(ErrorCode::kIo, "{}: cannot open: {}", name, std::strerror(errno));
  }
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  in.seekg(0, std::ios::beg);
  if (size < 0) return make_error(ErrorCode::kIo, "{}: cannot tell its size", name);
  if (static_cast<std::uintmax_t>(size) > kMaxFileBytes) {
    return make_error(ErrorCode::kUnsupported, "{}: {} bytes is larger than the 1 GiB a BVH may be",
                      name, size);
  }
  std::string text(static_cast<size_t>(size), '\0');
  if (size > 0 && !in.read(text.data(), size)) {
    return make_error(ErrorCode::kIo, "{}: read failed: {}", name, std::strerror(errno));
  }
  return parse_bvh(text, name, options);
}

Result<BvhMotion> parse_bvh(std::string_view text, std::string_view source,
                            const BvhReadOptions& options) {
  if (options.metres_per_unit &&
      !(std::isfinite(*options.metres_per_unit) && *options.metres_per_unit > 0.0)) {
    return make_error(ErrorCode::kInvalidArgument, "{}: metres per unit {} must be positive",
                      source, *options.metres_per_unit);
  }
  Lexer lex(text);
  auto fail = [&](int line, const std::string& what) { return parse_error(source, line, what); };

  Lexer::Token tok = lex.next();
  if (!iequals(tok.text, "HIERARCHY")) {
    return fail(tok.line, tok.text.empty()
                              ? "the file is empty; expected a BVH file starting with HIERARCHY"
                              : fmt::format("expected HIERARCHY at the start, found {}; is this a "
                                            "BVH file?",
                                            quote(tok.text)));
  }

  struct ParsedJoint {
    BvhJoint joint;
    int line = 0;  // of its ROOT/JOINT/End line
    bool has_offset = false;
    bool has_channels = false;
    std::string end_name;  // an end site's name as given in the file ("" = generate)
  };
  std::vector<ParsedJoint> parsed;
  std::vector<size_t> open;                        // stack of joints whose '}' is pending
  std::unordered_map<std::string, int> name_line;  // ROOT/JOINT names -> line
  int total_channels = 0;

  // Reads "NAME {" after ROOT/JOINT/End and opens the joint.
  auto open_joint = [&](const Lexer::Token& keyword, bool end_site) -> Status {
    if (parsed.size() >= static_cast<size_t>(BvhMotion::kMaxJoints)) {
      return fail(keyword.line, fmt::format("more than {} joints; this is not a skeleton a reader "
                                            "accepts (is the file corrupt?)",
                                            BvhMotion::kMaxJoints));
    }
    if (open.size() >= static_cast<size_t>(BvhMotion::kMaxDepth)) {
      return fail(keyword.line, fmt::format("joints nested deeper than {} levels; is the file "
                                            "corrupt?",
                                            BvhMotion::kMaxDepth));
    }
    std::vector<Lexer::Token> words = lex.rest_of_line();
    ParsedJoint pj;
    pj.line = keyword.line;
    pj.joint.parent = open.empty() ? -1 : static_cast<int>(open.back());
    pj.joint.end_site = end_site;
    std::string name;
    if (end_site) {
      size_t first = (!words.empty() && iequals(words[0].text, "Site")) ? 1 : 0;
      pj.end_name = join_tokens(words, first);
      name = pj.end_name;
    } else {
      name = join_tokens(words, 0);
      if (name.empty()) {
        return fail(keyword.line,
                    fmt::format("{} without a name; write '{} NAME'", std::string(keyword.text),
                                std::string(keyword.text)));
      }
    }
    if (!name.empty()) {
      std::string problem = name_problem(name);
      if (!problem.empty()) {
        return fail(keyword.line, fmt::format("joint name {} is unusable: {}; rename the joint",
                                              quote(name), problem));
      }
    }
    if (!end_site) {
      auto [it, inserted] = name_line.emplace(name, keyword.line);
      if (!inserted) {
        return fail(keyword.line, fmt::format("joint name '{}' is used again (first at line {}); "
                                              "joint names must be unique: rename one",
                                              name, it->second));
      }
      pj.joint.name = name;
    }
    Lexer::Token brace = lex.next();
    if (brace.text != "{") {
      return fail(brace.line, brace.text.empty()
                                  ? fmt::format("the file ends after {} at line {}; expected '{{'",
                                                std::string(keyword.text), keyword.line)
                                  : fmt::format("expected '{{' to open {} '{}' (line {}), found {}",
                                                std::string(keyword.text), name, keyword.line,
                                                quote(brace.text)));
    }
    parsed.push_back(std::move(pj));
    open.push_back(parsed.size() - 1);
    return {};
  };

  auto joint_label = [&](size_t i) {
    const ParsedJoint& pj = parsed[i];
    if (!pj.joint.end_site) return fmt::format("joint '{}' (line {})", pj.joint.name, pj.line);
    return fmt::format("the End Site of '{}' (line {})",
                       parsed[static_cast<size_t>(pj.joint.parent)].joint.name, pj.line);
  };

  Lexer::Token motion_token;
  for (;;) {
    tok = lex.next();
    if (open.empty()) {
      if (iequals(tok.text, "ROOT")) {
        FVV_TRY(open_joint(tok, false));
        continue;
      }
      if (iequals(tok.text, "MOTION") && !parsed.empty()) {
        motion_token = tok;
        break;
      }
      if (tok.text.empty()) {
        return fail(tok.line, parsed.empty() ? "the file ends before any ROOT joint"
                                             : "the file ends without a MOTION section; the file "
                                               "is cut short or has no motion data");
      }
      return fail(tok.line,
                  fmt::format("expected {} here, found {}",
                              parsed.empty() ? "ROOT" : "ROOT or MOTION", quote(tok.text)));
    }
    const size_t cur = open.back();
    ParsedJoint& pj = parsed[cur];
    if (iequals(tok.text, "OFFSET")) {
      if (pj.has_offset) {
        return fail(tok.line, fmt::format("second OFFSET in {}", joint_label(cur)));
      }
      for (int a = 0; a < 3; ++a) {
        Lexer::Token n = lex.next();
        std::optional<double> v = parse_double(n.text);
        if (!v) {
          return fail(
              n.line,
              fmt::format("OFFSET of {} needs 3 numbers; {} is not a number", joint_label(cur),
                          n.text.empty() ? std::string("the end of the file") : quote(n.text)));
        }
        if (std::abs(*v) > BvhMotion::kMaxValue) {
          return fail(n.line, fmt::format("OFFSET value {} is beyond +-{:g}; is the file corrupt?",
                                          quote(n.text), BvhMotion::kMaxValue));
        }
        pj.joint.offset[a] = *v;
      }
      pj.has_offset = true;
    } else if (iequals(tok.text, "CHANNELS")) {
      if (pj.joint.end_site) {
        return fail(tok.line,
                    fmt::format("CHANNELS in {}; an End Site has no channels", joint_label(cur)));
      }
      if (pj.has_channels) {
        return fail(tok.line, fmt::format("second CHANNELS in {}", joint_label(cur)));
      }
      Lexer::Token n = lex.next();
      std::optional<int64_t> count = parse_int(n.text);
      if (!count || *count > 6) {
        return fail(n.line, fmt::format("CHANNELS must be followed by a count from 0 to 6, found "
                                        "{}",
                                        quote(n.text)));
      }
      unsigned seen = 0;
      for (int64_t c = 0; c < *count; ++c) {
        Lexer::Token ct = lex.next();
        std::optional<ChannelType> type = channel_from_name(ct.text);
        if (!type) {
          return fail(
              ct.line,
              fmt::format("CHANNELS {} of {} lists {} where a channel name (Xposition, "
                          "Yposition, Zposition, Xrotation, Yrotation, Zrotation) should "
                          "be; is the count right?",
                          *count, joint_label(cur),
                          ct.text.empty() ? std::string("the end of the file") : quote(ct.text)));
        }
        unsigned bit = 1u << static_cast<unsigned>(*type);
        if (seen & bit) {
          return fail(ct.line, fmt::format("CHANNELS of {} lists {} twice", joint_label(cur),
                                           to_string(*type)));
        }
        seen |= bit;
        pj.joint.channels.push_back(*type);
      }
      total_channels += static_cast<int>(*count);
      pj.has_channels = true;
    } else if (iequals(tok.text, "JOINT") || iequals(tok.text, "End")) {
      const bool end = iequals(tok.text, "End");
      if (pj.joint.end_site) {
        return fail(tok.line, fmt::format("{} inside {}; an End Site cannot have children (missing "
                                          "'}}' before line {}?)",
                                          end ? "End Site" : "JOINT", joint_label(cur), tok.line));
      }
      FVV_TRY(open_joint(tok, end));
    } else if (tok.text == "}") {
      if (!pj.has_offset) {
        return fail(tok.line,
                    fmt::format("{} has no OFFSET; add 'OFFSET x y z'", joint_label(cur)));
      }
      open.pop_back();
    } else if (tok.text.empty()) {
      return fail(tok.line, fmt::format("the file ends inside {}: missing '}}' (the file is cut "
                                        "short?)",
                                        joint_label(cur)));
    } else if (iequals(tok.text, "MOTION") || iequals(tok.text, "ROOT")) {
      return fail(tok.line, fmt::format("{} before {} is closed: missing '}}'",
                                        std::string(tok.text), joint_label(cur)));
    } else {
      return fail(tok.line,
                  fmt::format("unexpected {} in {}; expected OFFSET, CHANNELS, JOINT, End "
                              "Site or '}}'",
                              quote(tok.text), joint_label(cur)));
    }
  }

  // End-site names: as given, or "<parent>_End"; numbered where that would repeat a name.
  std::unordered_set<std::string> used;
  for (const auto& [n, line] : name_line) used.insert(n);
  std::unordered_map<std::string, int> next_suffix;  // per base name: keeps this O(joints)
  for (ParsedJoint& pj : parsed) {
    if (!pj.joint.end_site) continue;
    std::string base = pj.end_name.empty()
                           ? parsed[static_cast<size_t>(pj.joint.parent)].joint.name + "_End"
                           : pj.end_name;
    // Keep room for a number; cut at a byte that leaves a valid name (whole UTF-8 characters).
    while (!base.empty() && (base.size() > kMaxNameBytes - 8 || !name_problem(base).empty())) {
      base.pop_back();
    }
    if (base.empty()) base = "End";
    std::string name = base;
    int& k = next_suffix.try_emplace(base, 2).first->second;
    while (used.count(name)) name = base + std::to_string(k++);
    used.insert(name);
    pj.joint.name = name;
  }

  // MOTION section: line by line.
  std::string_view line;
  int line_no = 0;
  if (lex.next_line(&line, &line_no) && !trim(line).empty()) {
    return fail(line_no, fmt::format("unexpected {} after MOTION; 'Frames: N' goes on the next "
                                     "line",
                                     quote(trim(line))));
  }
  auto next_nonblank = [&](std::string_view* out, int* out_line) {
    while (lex.next_line(out, out_line)) {
      if (!trim(*out).empty()) {
        *out = trim(*out);
        return true;
      }
    }
    *out_line = lex.last_line();
    return false;
  };
  // "Frames: N" (also "Frames:N", "frames N").
  if (!next_nonblank(&line, &line_no)) {
    return fail(line_no, "the file ends after MOTION; expected 'Frames: N'");
  }
  if (!istarts_with(line, "Frames")) {
    return fail(line_no, fmt::format("expected 'Frames: N' after MOTION, found {}", quote(line)));
  }
  const int frames_line = line_no;
  std::string_view rest = trim(line.substr(6));
  if (rest.starts_with(':')) rest = trim(rest.substr(1));
  std::optional<int64_t> frames = parse_int(rest);
  if (!frames) {
    return fail(line_no,
                fmt::format("'Frames:' must be followed by a whole number, found {}", quote(rest)));
  }
  if (*frames > BvhMotion::kMaxFrames) {
    return fail(line_no, fmt::format("Frames: {} is more than the {} frames a reader accepts; the "
                                     "count is corrupt",
                                     *frames, BvhMotion::kMaxFrames));
  }
  // "Frame Time: T" (seconds).
  if (!next_nonblank(&line, &line_no)) {
    return fail(line_no, fmt::format("the file ends after 'Frames:' (line {}); expected 'Frame "
                                     "Time: SECONDS'",
                                     frames_line));
  }
  rest = istarts_with(line, "Frame") ? trim(line.substr(5)) : std::string_view();
  if (!istarts_with(rest, "Time")) {
    return fail(line_no, fmt::format("expected 'Frame Time: SECONDS' after 'Frames:' (line {}), "
                                     "found {}",
                                     frames_line, quote(line)));
  }
  rest = trim(rest.substr(4));
  if (rest.starts_with(':')) rest = trim(rest.substr(1));
  std::optional<double> frame_time = parse_double(rest);
  if (!frame_time) {
    return fail(line_no, fmt::format("'Frame Time:' must be followed by a number of seconds, found "
                                     "{}",
                                     quote(rest)));
  }
  if (!(*frame_time >= 1e-6 && *frame_time <= 3600.0)) {
    return fail(line_no, fmt::format("Frame Time {} s is not a plausible frame time (1 us to 1 h)",
                                     quote(rest)));
  }

  const int64_t frame_count = *frames;
  const size_t channels = static_cast<size_t>(total_channels);
  std::vector<double> data;
  // Never trust the count for the allocation: every value takes at least 2 bytes of text.
  data.reserve(
      std::min(static_cast<size_t>(frame_count) * channels, lex.remaining_bytes() / 2 + 1));
  if (channels > 0) {
    for (int64_t f = 0; f < frame_count; ++f) {
      if (!next_nonblank(&line, &line_no)) {
        return fail(line_no,
                    fmt::format("the file ends after {} of the {} frames that 'Frames:' (line {}) "
                                "declares; the file is cut short: re-export it, or set Frames to "
                                "{} to keep what is there",
                                f, frame_count, frames_line, f));
      }
      size_t count = 0;
      size_t pos = 0;
      while (pos < line.size()) {
        while (pos < line.size() && is_space(line[pos])) ++pos;
        if (pos >= line.size()) break;
        size_t start = pos;
        while (pos < line.size() && !is_space(line[pos])) ++pos;
        std::string_view token = line.substr(start, pos - start);
        ++count;
        if (count > channels) continue;  // counted for the message below
        std::optional<double> v = parse_double(token);
        if (!v) {
          return fail(line_no, fmt::format("frame {}: value {} ({}) is not a number", f, count,
                                           quote(token)));
        }
        if (std::abs(*v) > BvhMotion::kMaxValue) {
          return fail(line_no, fmt::format("frame {}: value {} ({}) is beyond +-{:g}; is the file "
                                           "corrupt?",
                                           f, count, quote(token), BvhMotion::kMaxValue));
        }
        data.push_back(*v);
      }
      if (count != channels) {
        return fail(line_no, fmt::format("frame {} has {} values, expected {} (one per channel "
                                         "declared in the HIERARCHY); the line is cut or the "
                                         "file is corrupt",
                                         f, count, channels));
      }
    }
  }
  if (next_nonblank(&line, &line_no)) {
    return fail(line_no,
                channels == 0
                    ? fmt::format("frame data {} but the skeleton has no channels", quote(line))
                    : fmt::format("more frame lines than the {} that 'Frames:' (line {}) "
                                  "declares; fix the count or remove the extra lines",
                                  frame_count, frames_line));
  }

  std::vector<BvhJoint> joints;
  joints.reserve(parsed.size());
  for (ParsedJoint& pj : parsed) joints.push_back(std::move(pj.joint));
  BvhConvention convention;
  convention.metres_per_unit = options.metres_per_unit.value_or(1.0);
  Result<BvhMotion> built = BvhMotion::create(std::move(joints), static_cast<int>(frame_count),
                                              *frame_time, std::move(data), convention);
  if (!built.ok()) {
    // The checks above cover create()'s; reaching this is a reader bug, still reported as a value.
    return Error{ErrorCode::kParse, fmt::format("{}: {}", source, built.error().message)};
  }
  BvhMotion m = std::move(built).value();

  // --- Interpretation: root-position mode, up axis, unit (docs/bvh.md).
  auto eval = [&m](const double* v, RootPositionMode mode, std::vector<Eigen::Isometry3d>* o) {
    m.file_transforms(v, mode, o);
  };
  bool equivalent = true;  // both modes give the same result
  for (const BvhJoint& j : m.joints()) {
    for (ChannelType c : j.channels) {
      if (is_position(c) && j.offset[channel_axis(c)] != 0.0) equivalent = false;
    }
  }
  RootPositionMode mode = RootPositionMode::kAdd;
  Measurement chosen;
  std::optional<Measurement> other;  // the rejected reading, when the choice was made by the floor
  if (options.root_position) {
    mode = *options.root_position;
    chosen = measure(m, mode, options.up, eval);
  } else if (equivalent) {
    chosen = measure(m, mode, options.up, eval);
  } else {
    Measurement add = measure(m, RootPositionMode::kAdd, options.up, eval);
    Measurement replace = measure(m, RootPositionMode::kReplace, options.up, eval);
    if (std::abs(replace.lowest) < std::abs(add.lowest)) {
      mode = RootPositionMode::kReplace;
      chosen = replace;
      other = add;
    } else {
      chosen = add;
      other = replace;
    }
  }

  double mpu = 0.01;
  std::string unit_note;
  const double h = chosen.height;
  if (options.metres_per_unit) {
    mpu = *options.metres_per_unit;
    unit_note = fmt::format("unit: {} (given as an option); the skeleton is {:.4g} units = {} tall",
                            length_unit_name(mpu), h, metres(h * mpu));
  } else if (!(h > 0.0)) {
    unit_note =
        "unit: cm assumed: the skeleton has no height to detect a unit from; pass the "
        "unit as an option if that is wrong";
  } else {
    std::array<std::pair<double, size_t>, kKnownUnits.size()> scores{};
    for (size_t i = 0; i < kKnownUnits.size(); ++i) {
      scores[i] = {std::abs(std::log(h * kKnownUnits[i].metres_per_unit / kNominalHeightM)), i};
    }
    std::sort(scores.begin(), scores.end());
    const KnownUnit& best = kKnownUnits[scores[0].second];
    const KnownUnit& second = kKnownUnits[scores[1].second];
    mpu = best.metres_per_unit;
    const double h_best = h * best.metres_per_unit;
    const double h_second = h * second.metres_per_unit;
    unit_note = fmt::format(
        "unit: {} (detected: the skeleton is {:.4g} units tall: {} if the "
        "unit is {}, {} if {}, the next best guess)",
        best.name, h, metres(h_best), best.name, metres(h_second), second.name);
    if (h_best < 0.5 || h_best > 3.0) {
      unit_note += "; no unit gives a human height, pass the unit as an option";
    } else if (h_second >= 1.0 && h_second <= 2.4) {
      unit_note += "; both are plausible, pass the unit as an option if this is wrong";
    }
  }

  std::string up_note;
  if (options.up) {
    up_note = fmt::format("up: {} (given as an option)", to_string(chosen.up));
  } else {
    up_note = fmt::format(
        "up: {} (detected: in most frames the skeleton spans {} along Y and {} "
        "along Z)",
        to_string(chosen.up), metres(chosen.median_extent_y * mpu),
        metres(chosen.median_extent_z * mpu));
  }

  std::string mode_note;
  if (options.root_position) {
    mode_note = fmt::format("root position: {} (given as an option)", to_string(mode));
  } else if (equivalent) {
    mode_note =
        "root position: add and replace read the same (no joint with position channels "
        "has a non-zero OFFSET on those axes)";
  } else {
    mode_note = fmt::format(
        "root position: {} ({}: the lowest joint over the clip is {} from the "
        "floor, against {} with {})",
        to_string(mode),
        mode == RootPositionMode::kAdd ? "OFFSET plus channels" : "channels replace OFFSET",
        metres(chosen.lowest * mpu), metres(other->lowest * mpu),
        to_string(mode == RootPositionMode::kAdd ? RootPositionMode::kReplace
                                                 : RootPositionMode::kAdd));
    const double tolerance = 0.25 * std::max(chosen.height, other->height);
    if (std::abs(chosen.lowest) > tolerance) {
      mode_note +=
          "; neither reading puts the feet on the floor, pass the mode as an option if "
          "this is wrong";
    }
  }

  m.convention_ = BvhConvention{mpu, chosen.up, mode};
  m.notes_ = {unit_note, up_note, mode_note};
  if (frame_count == 0) m.notes_.push_back("frames: none; detection used the rest pose");
  return m;
}

// ---------------------------------------------------------------------------------------------
// Writing

std::string format_bvh(const BvhMotion& motion, const BvhWriteOptions& options) {
  const UpAxis up = options.up.value_or(motion.up());
  const double mpu = options.metres_per_unit.value_or(motion.metres_per_unit());
  const bool convert = up != motion.up() || mpu != motion.metres_per_unit();
  const BvhMotion converted_motion = convert ? motion.converted(up, mpu) : BvhMotion(motion);
  const BvhMotion& m = converted_motion;
  const auto& joints = m.joints();
  const size_t n = joints.size();
  const bool replace = m.root_position() == RootPositionMode::kReplace;

  // Roots with all three position channels: write OFFSET 0 and the full position (docs/bvh.md).
  std::vector<bool> canonical_root(n, false);
  for (size_t i = 0; i < n; ++i) {
    if (joints[i].parent >= 0) continue;
    int npos = 0;
    for (ChannelType c : joints[i].channels) npos += is_position(c) ? 1 : 0;
    canonical_root[i] = npos == 3;
  }

  std::vector<std::vector<size_t>> children(n);
  for (size_t i = 0; i < n; ++i) {
    if (joints[i].parent >= 0) children[static_cast<size_t>(joints[i].parent)].push_back(i);
  }
  // Depth-first pre-order, children in index order: the order of the blocks and of the values.
  std::vector<size_t> order;
  order.reserve(n);
  std::string out = "HIERARCHY\n";
  // Work items: a joint to open, or the '}' that closes it.
  struct Item {
    size_t joint;
    bool close;
  };
  std::vector<Item> work;
  for (size_t r = n; r-- > 0;) {
    if (joints[r].parent < 0) work.push_back({r, false});
  }
  int depth = 0;
  auto indent = [&out](int d) { out.append(static_cast<size_t>(d), '\t'); };
  while (!work.empty()) {
    Item item = work.back();
    work.pop_back();
    const BvhJoint& j = joints[item.joint];
    if (item.close) {
      --depth;
      indent(depth);
      out += "}\n";
      continue;
    }
    order.push_back(item.joint);
    indent(depth);
    if (j.end_site) {
      out += "End Site\n";
    } else {
      out += j.parent < 0 ? "ROOT " : "JOINT ";
      out += j.name;
      out += '\n';
    }
    indent(depth);
    out += "{\n";
    ++depth;
    indent(depth);
    out += "OFFSET";
    const Eigen::Vector3d offset = canonical_root[item.joint] ? Eigen::Vector3d::Zero() : j.offset;
    for (int a = 0; a < 3; ++a) {
      out += ' ';
      append_number(&out, offset[a]);
    }
    out += '\n';
    if (!j.channels.empty()) {
      indent(depth);
      out += fmt::format("CHANNELS {}", j.channels.size());
      for (ChannelType c : j.channels) {
        out += ' ';
        out += to_string(c);
      }
      out += '\n';
    }
    work.push_back({item.joint, true});
    const auto& kids = children[item.joint];
    for (size_t k = kids.size(); k-- > 0;) work.push_back({kids[k], false});
  }

  out += "MOTION\n";
  out += fmt::format("Frames: {}\n", m.frame_count());
  char buf[64];
  auto res = std::to_chars(buf, buf + sizeof(buf), m.frame_time_s(), std::chars_format::fixed);
  FVV_CHECK(res.ec == std::errc());
  out += "Frame Time: ";
  out.append(buf, static_cast<size_t>(res.ptr - buf));
  out += '\n';
  for (int f = 0; f < m.frame_count(); ++f) {
    std::span<const double> v = m.frame_values(f);
    bool first = true;
    for (size_t i : order) {
      const BvhJoint& j = joints[i];
      const size_t base = static_cast<size_t>(m.first_channel(static_cast<int>(i)));
      for (size_t c = 0; c < j.channels.size(); ++c) {
        double x = v[base + c];
        if (canonical_root[i] && is_position(j.channels[c]) && !replace) {
          x += j.offset[channel_axis(j.channels[c])];
        }
        if (!first) out += ' ';
        first = false;
        append_number(&out, x);
      }
    }
    out += '\n';
  }
  return out;
}

Status write_bvh(const BvhMotion& motion, const std::filesystem::path& path,
                 const BvhWriteOptions& options) {
  const std::string text = format_bvh(motion, options);
  const std::filesystem::path tmp = path.string() + ".tmp";
  auto os_error = [&](const char* what, int err) {
    return Error{err == ENOSPC ? ErrorCode::kNoSpace : ErrorCode::kIo,
                 fmt::format("{}: {}: {}", path.string(), what, std::strerror(err))};
  };
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) return os_error("cannot create", errno);
  const size_t written = std::fwrite(text.data(), 1, text.size(), f);
  int err = written == text.size() ? 0 : errno;
  if (std::fflush(f) != 0 && err == 0) err = errno;
  if (std::fclose(f) != 0 && err == 0) err = errno;
  if (err != 0) {
    std::remove(tmp.c_str());
    return os_error("write failed", err);
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    return Error{ErrorCode::kIo, fmt::format("{}: cannot rename the temporary file into place: {}",
                                             path.string(), ec.message())};
  }
  return {};
}

}  // namespace fvv::motion
