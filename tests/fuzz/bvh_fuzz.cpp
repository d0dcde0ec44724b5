// libFuzzer target for the BVH reader (core/bvh.h). Built with clang -fsanitize=fuzzer,address,
// undefined by the `fuzz` preset (scripts/fuzz.sh), and with gcc into bvh_fuzz_replay, which
// replays tests/fuzz/corpus/bvh/ in the normal test suite.
//
// Beyond "no crash, no sanitizer report, bounded memory" it checks the reader's contract:
//  - a failure is kParse with a one-line "fuzz.bvh:LINE: ..." message;
//  - a success has finite joint positions at the first and last frame, three notes, and writes
//    text that reads back (with the same convention) to the same skeleton and frame count;
//  - converting its units and up axis keeps every joint's world position.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/bvh.h"

namespace {

using fvv::motion::BvhMotion;

bool finite(const std::vector<Eigen::Vector3d>& p) {
  for (const auto& q : p) {
    if (!q.allFinite()) return false;
  }
  return true;
}

double max_magnitude(const BvhMotion& m) {
  double v = 0.0;
  for (const auto& j : m.joints()) v = std::max(v, j.offset.cwiseAbs().maxCoeff());
  for (double x : m.channel_data()) v = std::max(v, std::abs(x));
  return v;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  auto parsed = fvv::motion::parse_bvh(text, "fuzz.bvh");
  if (!parsed.ok()) {
    const std::string& msg = parsed.error().message;
    FVV_CHECK(parsed.error().code == fvv::ErrorCode::kParse);
    FVV_CHECK(msg.rfind("fuzz.bvh:", 0) == 0);
    FVV_CHECK(msg.size() > 9 && msg[9] >= '1' && msg[9] <= '9');  // a line number
    FVV_CHECK(msg.find('\n') == std::string::npos && msg.find('\r') == std::string::npos);
    return 0;
  }
  const BvhMotion& m = *parsed;
  FVV_CHECK(m.joint_count() > 0);
  FVV_CHECK(m.notes().size() >= 3);
  FVV_CHECK(m.metres_per_unit() > 0.0);
  FVV_CHECK(std::isfinite(m.height_m()));
  std::vector<Eigen::Vector3d> first, last;
  if (m.frame_count() > 0) {
    m.joint_positions(0, &first);
    m.joint_positions(m.frame_count() - 1, &last);
    FVV_CHECK(first.size() == static_cast<size_t>(m.joint_count()));
    FVV_CHECK(finite(first) && finite(last));
  }

  // Keep each input cheap: the round trips below are O(frames x joints).
  if (static_cast<int64_t>(m.frame_count()) * m.joint_count() > 20000) return 0;
  // The writer's canonical root position (OFFSET + channels) may exceed the reader's value
  // limit only for values near it; those are not worth a round trip.
  if (max_magnitude(m) > 1e8) return 0;

  fvv::motion::BvhReadOptions same;
  same.metres_per_unit = m.metres_per_unit();
  same.up = m.up();
  same.root_position = m.root_position();
  const std::string written = fvv::motion::format_bvh(m);
  auto back = fvv::motion::parse_bvh(written, "written.bvh", same);
  if (!back.ok()) {
    std::fprintf(stderr, "fuzz: written text does not read back: %s\n",
                 back.error().message.c_str());
    std::abort();
  }
  FVV_CHECK(back->joint_count() == m.joint_count());
  FVV_CHECK(back->frame_count() == m.frame_count());
  FVV_CHECK(back->channel_count() == m.channel_count());
  for (int i = 0; i < m.joint_count(); ++i) {
    const auto& a = m.joints()[static_cast<size_t>(i)];
    const auto& b = back->joints()[static_cast<size_t>(i)];
    FVV_CHECK(a.end_site == b.end_site && a.parent == b.parent && a.channels == b.channels);
    FVV_CHECK(a.end_site || a.name == b.name);
  }

  if (m.frame_count() > 0 && max_magnitude(m) < 1e4) {
    const BvhMotion c = m.converted(
        m.up() == fvv::motion::UpAxis::kY ? fvv::motion::UpAxis::kZ : fvv::motion::UpAxis::kY,
        m.metres_per_unit() * 2.0);
    std::vector<Eigen::Vector3d> converted;
    c.joint_positions(m.frame_count() - 1, &converted);
    double scale = 1.0;
    for (const auto& q : last) scale = std::max(scale, q.norm());
    for (size_t i = 0; i < last.size(); ++i) {
      FVV_CHECK((converted[i] - last[i]).norm() <= 1e-6 * scale);
    }
  }
  return 0;
}
