#include "daemon/frame_id.h"

#include <gtest/gtest.h>

namespace fvv::daemon {
namespace {

// Catches: a frame id seen twice taken as a 16-bit wrap (65,534 frames counted lost, every later
// index 65,535 pulses on), a wrap 65535 -> 1 counted as anything but one step, gaps not counted
// as lost, and a camera that restarts its count giving frames indices it already used.
TEST(FrameIdIndexer, DuplicatesWrapsGapsAndRestarts) {
  FrameIdIndexer ids;
  std::uint64_t lost = 0;
  EXPECT_EQ(ids.next(65533, 100, &lost), 100u);  // anchored on the latest pulse
  EXPECT_EQ(ids.next(65534, 101, &lost), 101u);
  EXPECT_EQ(ids.next(65534, 101, &lost), std::nullopt);  // delivered twice
  EXPECT_EQ(ids.next(65535, 102, &lost), 102u);
  EXPECT_EQ(ids.next(1, 103, &lost), 103u);  // the wrap: id 0 is never sent
  EXPECT_EQ(lost, 0u);
  EXPECT_EQ(ids.next(4, 106, &lost), 106u);  // ids 2 and 3 lost
  EXPECT_EQ(lost, 2u);
  EXPECT_EQ(ids.next(1, 104, &lost), 107u);  // restarted: never on or before 106
  EXPECT_EQ(ids.next(2, 108, &lost), 108u);
  EXPECT_EQ(lost, 2u);
  ids.restart();
  EXPECT_EQ(ids.next(65535, 150, &lost), 150u);
  EXPECT_EQ(ids.next(0, 151, &lost), 151u);  // a camera that does send id 0
  EXPECT_EQ(ids.next(1, 152, &lost), 152u);
  EXPECT_EQ(lost, 2u);
  ids.restart();  // a new stream anchors on the latest pulse again
  EXPECT_EQ(ids.next(7, 200, &lost), 200u);
  EXPECT_EQ(ids.next(8, 201, &lost), 201u);
}

}  // namespace
}  // namespace fvv::daemon
