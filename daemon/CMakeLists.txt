# fvv-captured: camera backends, the recorder, the daemon.
file(GLOB FVV_DAEMON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_DAEMON_SOURCES EXCLUDE REGEX "(_test|_main|_aravis|_v4l2)\\.cpp$")
# Aravis (GigE Vision / USB3 Vision cameras): scripts/deps.sh installs it; a build without it
# has no "aravis" backend and says so when a config names it.
pkg_check_modules(ARAVIS IMPORTED_TARGET aravis-0.8)
if(ARAVIS_FOUND)
  list(APPEND FVV_DAEMON_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/camera_aravis.cpp)
endif()
# V4L2 (UVC cameras): needs only the kernel's header; the backend exists when it is there.
include(CheckIncludeFileCXX)
check_include_file_cxx(linux/videodev2.h FVV_HAVE_VIDEODEV2)
if(FVV_HAVE_VIDEODEV2)
  list(APPEND FVV_DAEMON_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/camera_v4l2.cpp)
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
if(FVV_HAVE_VIDEODEV2)
  target_compile_definitions(fvv_daemon PUBLIC FVV_HAVE_V4L2=1)
endif()

add_executable(fvv-captured captured_main.cpp)
target_link_libraries(fvv-captured PRIVATE fvv_daemon fvv_warnings CLI11::CLI11 PkgConfig::SYSTEMD)

file(GLOB FVV_DAEMON_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
list(FILTER FVV_DAEMON_TESTS EXCLUDE REGEX "_umockdev_test\\.cpp$")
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

# The v4l2 backend against a fake UVC camera emulated by umockdev (tests/fake_v4l2.h), with the
# conformance suite compiled in again for that backend, and takes recorded by the capture host
# from TOML with the gpiod / usb triggers wired to that camera (tests/fake_gpio.h, fake_ftdi.h). Re-executes itself under
# umockdev-wrapper (not a `unit` test: the preload cannot sit beside ASan); 77 without umockdev.
pkg_check_modules(UMOCKDEV IMPORTED_TARGET umockdev-1.0)
if(FVV_BUILD_TESTS AND UMOCKDEV_FOUND AND FVV_HAVE_VIDEODEV2)
  add_executable(camera_v4l2_umockdev_test camera_v4l2_umockdev_test.cpp
                 camera_conformance_test.cpp capture_host_umockdev_test.cpp)
  target_link_libraries(camera_v4l2_umockdev_test PRIVATE fvv_daemon fvv_warnings GTest::gtest
                        PkgConfig::UMOCKDEV opencv_imgcodecs opencv_imgproc)
  target_compile_definitions(camera_v4l2_umockdev_test PRIVATE FVV_CONFORMANCE_V4L2=1
                             FVV_CAPTURED_BINARY="$<TARGET_FILE:fvv-captured>")
  add_dependencies(camera_v4l2_umockdev_test fvv-captured)
  gtest_discover_tests(camera_v4l2_umockdev_test DISCOVERY_TIMEOUT 60
                       PROPERTIES LABELS hw SKIP_RETURN_CODE 77 TIMEOUT 120)
endif()
add_subdirectory(rig)
