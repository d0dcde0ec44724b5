# fvv-captured: camera backends, the recorder, the daemon.
file(GLOB FVV_DAEMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_DAEMON_SOURCES EXCLUDE REGEX "(_test|_main)\\.cpp$")
add_library(fvv_daemon STATIC ${FVV_DAEMON_SOURCES})
target_link_libraries(fvv_daemon PUBLIC fvv_core fvv_trigger PRIVATE fvv_warnings Threads::Threads)

add_executable(fvv-captured captured_main.cpp)
target_link_libraries(fvv-captured PRIVATE fvv_daemon fvv_warnings CLI11::CLI11 nlohmann_json::nlohmann_json)

file(GLOB FVV_DAEMON_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_BUILD_TESTS AND FVV_DAEMON_TESTS)
  add_executable(daemon_tests ${FVV_DAEMON_TESTS})
  target_link_libraries(daemon_tests PRIVATE fvv_daemon fvv_warnings GTest::gtest_main)
  gtest_discover_tests(daemon_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit TIMEOUT 120)
endif()
