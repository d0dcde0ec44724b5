#include "core/crc32c.h"

#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <string_view>
#include <vector>

namespace fvv {
namespace {

std::span<const std::uint8_t> bytes_of(std::string_view s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

// Bit-at-a-time CRC-32C straight from the definition (reflected polynomial 0x82F63B78).
std::uint32_t reference_crc32c(std::span<const std::uint8_t> bytes) {
  std::uint32_t crc = 0xFFFFFFFFu;
  for (std::uint8_t b : bytes) {
    crc ^= b;
    for (int i = 0; i < 8; ++i) crc = (crc & 1u) ? (crc >> 1) ^ 0x82F63B78u : crc >> 1;
  }
  return ~crc;
}

// Catches a wrong polynomial, reflection, initial value or final XOR: the catalogued check value
// of CRC-32C (iSCSI) for "123456789" is 0xE3069283, in both implementations.
TEST(Crc32c, StandardCheckValue) {
  EXPECT_EQ(crc32c(bytes_of("123456789")), 0xE3069283u);
  EXPECT_EQ(crc32c_extend_portable(0, bytes_of("123456789")), 0xE3069283u);
  EXPECT_EQ(crc32c({}), 0u);
  // RFC 3720 B.4: 32 bytes of zeros.
  const std::vector<std::uint8_t> zeros(32, 0);
  EXPECT_EQ(crc32c(zeros), 0x8A9136AAu);
}

// Catches a slicing-by-8 table or SSE4.2 path that differs from the definition at some length
// or alignment (tails of 0..7 bytes, unaligned starts), and an extend() that does not chain.
TEST(Crc32c, MatchesBitwiseReferenceAtEveryLengthAndAlignment) {
  std::mt19937 rng(1);
  std::vector<std::uint8_t> data(2100);
  for (auto& b : data) b = static_cast<std::uint8_t>(rng());
  for (std::size_t start = 0; start < 9; ++start) {
    for (std::size_t n = 0; n < 300; n += (n < 40 ? 1 : 37)) {
      const std::span<const std::uint8_t> s(data.data() + start, n);
      const std::uint32_t want = reference_crc32c(s);
      ASSERT_EQ(crc32c(s), want) << "start " << start << " length " << n;
      ASSERT_EQ(crc32c_extend_portable(0, s), want) << "start " << start << " length " << n;
    }
  }
  const std::span<const std::uint8_t> all(data);
  for (std::size_t cut : {0, 1, 7, 8, 9, 1000, 2099, 2100}) {
    EXPECT_EQ(crc32c_extend(crc32c(all.first(cut)), all.subspan(cut)), reference_crc32c(all));
    EXPECT_EQ(crc32c_extend_portable(crc32c_extend_portable(0, all.first(cut)), all.subspan(cut)),
              reference_crc32c(all));
  }
}

}  // namespace
}  // namespace fvv
