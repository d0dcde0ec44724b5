#include "core/identifier.h"

#include <gtest/gtest.h>

#include <string>

namespace fvv {
namespace {

// Catches: a rule looser than ARCHITECTURE.md's [A-Za-z0-9][A-Za-z0-9._-]{0,63}, which would let
// "..", "a/b" or an empty id escape a session folder, or a rule stricter than it.
TEST(Identifier, MatchesTheArchitectureRule) {
  for (const char* ok : {"cam0", "A", "0", "cam-0_left.v2", "9..", "x-"}) {
    EXPECT_TRUE(is_identifier(ok)) << ok;
    EXPECT_TRUE(check_identifier("camera id", ok).ok()) << ok;
  }
  EXPECT_TRUE(is_identifier(std::string(64, 'a')));
  for (const char* bad : {"", ".", "..", "-a", "_a", ".hidden", "a/b", "a b", "a\\b", "caméra",
                          "a\nb", "a:b", "a*"}) {
    EXPECT_FALSE(is_identifier(bad)) << bad;
    EXPECT_FALSE(check_identifier("camera id", bad).ok()) << bad;
  }
  EXPECT_FALSE(is_identifier(std::string(65, 'a')));
}

// Catches: messages that do not say which thing or which character is wrong, and control
// characters leaking raw into a log line.
TEST(Identifier, ErrorsNameTheThingAndTheCharacter) {
  auto s = check_identifier("camera id", "cam 0");
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.error().code, ErrorCode::kInvalidArgument);
  EXPECT_NE(s.error().message.find("camera id 'cam 0'"), std::string::npos) << s.error().message;
  EXPECT_NE(s.error().message.find("position 4"), std::string::npos) << s.error().message;

  s = check_identifier("session id", "a\nb");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("a\\x0ab"), std::string::npos) << s.error().message;
  EXPECT_EQ(s.error().message.find('\n'), std::string::npos);

  s = check_identifier("session id", "");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("session id is empty"), std::string::npos);

  s = check_identifier("host name", std::string(65, 'h'));
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("65 characters"), std::string::npos);
}

// Catches: a session file path that escapes the session folder (the daemon serves and the rig
// coordinator writes what passes): absolute paths, "..", empty components, hidden files, too deep.
TEST(Identifier, SessionRelativePathsStayInside) {
  EXPECT_EQ(session_relative_path("cam0.frames").value(), std::filesystem::path("cam0.frames"));
  EXPECT_EQ(session_relative_path("background/cam0.frames").value(),
            std::filesystem::path("background") / "cam0.frames");
  for (const char* bad : {"", "/etc/passwd", "../x", "a/../b", "a//b", "a/", ".reserve",
                          "a/b/c/d/e", "a\\b", "a b"}) {
    EXPECT_FALSE(session_relative_path(bad).ok()) << bad;
  }
  EXPECT_TRUE(session_relative_path("a/b/c/d").ok());
}

}  // namespace
}  // namespace fvv
