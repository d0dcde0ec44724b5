# fvv_trigger: trigger-line backends behind one interface (trigger.h).
file(GLOB FVV_TRIGGER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_TRIGGER_SOURCES EXCLUDE REGEX "_test\\.cpp$")
add_library(fvv_trigger STATIC ${FVV_TRIGGER_SOURCES})
target_link_libraries(fvv_trigger PUBLIC fvv_core PRIVATE fvv_warnings Threads::Threads)

file(GLOB FVV_TRIGGER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_BUILD_TESTS AND FVV_TRIGGER_TESTS)
  add_executable(trigger_tests ${FVV_TRIGGER_TESTS})
  target_link_libraries(trigger_tests PRIVATE fvv_trigger fvv_warnings GTest::gtest_main)
  gtest_discover_tests(trigger_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit TIMEOUT 120)
endif()
