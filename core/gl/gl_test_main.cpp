// main() of gl_tests: GoogleTest, plus CTest's skip code when nothing could run.
//
// gtest_discover_tests runs one test per process; a test skipped because no EGL display could be
// opened must make the process exit 77 (SKIP_RETURN_CODE) so that CTest reports it as skipped,
// not passed. Also the child mode of the missing-EGL test (context_test.cpp).
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>

#include "core/gl/context.h"

int main(int argc, char** argv) {
  if (argc == 2 && std::strcmp(argv[1], "--probe-context") == 0) {
    // Prints the outcome of Context::create() and exits 0 when it failed cleanly, 1 when it
    // succeeded (the parent expected it to fail).
    auto context = fvv::gl::Context::create();
    if (context.ok()) {
      std::printf("context: %s\n", context.value()->info().gl_renderer.c_str());
      return 1;
    }
    std::printf("error %s: %s\n", fvv::to_string(context.error().code),
                context.error().message.c_str());
    return 0;
  }
  ::testing::InitGoogleTest(&argc, argv);
  const int rc = RUN_ALL_TESTS();
  const ::testing::UnitTest* unit = ::testing::UnitTest::GetInstance();
  if (rc == 0 && unit->test_to_run_count() > 0 &&
      unit->skipped_test_count() == unit->test_to_run_count()) {
    return 77;
  }
  return rc;
}
