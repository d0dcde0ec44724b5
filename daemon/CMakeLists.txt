# fvv-captured: camera backends, the recorder, the daemon.
file(GLOB FVV_DAEMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_DAEMON_SOURCES EXCLUDE REGEX "(_test|_main|_aravis)\\.cpp$")
# Aravis (GigE Vision / USB3 Vision cameras): scripts/deps.sh installs it; a build without it
# has no "aravis" backend and says so when a config names it.
pkg_check_modules(ARAVIS IMPORTED_TARGET aravis-0.8)
if(ARAVIS_FOUND)
  list(APPEND FVV_DAEMON_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/camera_aravis.cpp)
endif()
add_library(fvv_daemon STATIC ${FVV_DAEMON_SOURCES})
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
target_link_libraries(fvv_daemon PUBLIC fvv_core fvv_trigger nlohmann_json::nlohmann_json
                      PRIVATE fvv_warnings Threads::Threads PkgConfig::HTTPLIB opencv_imgcodecs
                              opencv_imgproc)
if(ARAVIS_FOUND)
  target_link_libraries(fvv_daemon PRIVATE PkgConfig::ARAVIS)
  target_compile_definitions(fvv_daemon PRIVATE FVV_HAVE_ARAVIS=1)
endif()

add_executable(fvv-captured captured_main.cpp)
target_link_libraries(fvv-captured PRIVATE fvv_daemon fvv_warnings CLI11::CLI11 PkgConfig::SYSTEMD)

file(GLOB FVV_DAEMON_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_BUILD_TESTS AND FVV_DAEMON_TESTS)
  add_executable(daemon_tests ${FVV_DAEMON_TESTS})
  target_link_libraries(daemon_tests PRIVATE fvv_daemon fvv_warnings GTest::gtest_main
                        PkgConfig::HTTPLIB)
  if(ARAVIS_FOUND)
    target_link_libraries(daemon_tests PRIVATE PkgConfig::ARAVIS)
    target_compile_definitions(daemon_tests PRIVATE FVV_HAVE_ARAVIS=1)
  endif()
  set(FVV_DAEMON_TEST_ENV "")
  if(FVV_SANITIZE)
    set(FVV_DAEMON_TEST_ENV ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp")
  endif()
  gtest_discover_tests(daemon_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit TIMEOUT 120
                       ${FVV_DAEMON_TEST_ENV})
endif()
add_subdirectory(rig)
