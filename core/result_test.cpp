#include "core/result.h"

#include <gtest/gtest.h>

namespace fvv {
namespace {

Result<int> parse_positive(int x) {
  if (x <= 0) return make_error(ErrorCode::kOutOfRange, "value {} is not positive", x);
  return x;
}

Result<int> doubled(int x) {
  FVV_ASSIGN_OR_RETURN(int v, parse_positive(x));
  return 2 * v;
}

Status check_positive(int x) {
  FVV_TRY(parse_positive(x));
  return {};
}

// Catches: FVV_ASSIGN_OR_RETURN / FVV_TRY swallowing or altering the error on the way up.
TEST(Result, PropagatesValueAndError) {
  EXPECT_EQ(doubled(4).value(), 8);
  auto r = doubled(-1);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().code, ErrorCode::kOutOfRange);
  EXPECT_EQ(r.error().message, "value -1 is not positive");
  EXPECT_TRUE(check_positive(3).ok());
  EXPECT_EQ(check_positive(0).error().code, ErrorCode::kOutOfRange);
  EXPECT_EQ(r.error().with_context("frame 3").message, "frame 3: value -1 is not positive");
}

// Catches: reading the value of a failed Result silently returning garbage instead of aborting.
TEST(ResultDeathTest, ValueOfErrorAborts) {
  auto r = parse_positive(-5);
  EXPECT_DEATH((void)r.value(), "value -5 is not positive");
}

}  // namespace
}  // namespace fvv
