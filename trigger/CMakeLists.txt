# fvv_trigger: trigger-line backends behind one interface (trigger.h).
# The hardware backends are built when their libraries are found (scripts/deps.sh installs
# them); a build without one has no such backend and says so when a config names it.
file(GLOB FVV_TRIGGER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_TRIGGER_SOURCES EXCLUDE REGEX "(_test|_gpiod|_usb|_main)\\.cpp$")
pkg_check_modules(GPIOD IMPORTED_TARGET libgpiod)
pkg_check_modules(LIBUSB IMPORTED_TARGET libusb-1.0)
if(GPIOD_FOUND)
  list(APPEND FVV_TRIGGER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/trigger_gpiod.cpp)
endif()
if(LIBUSB_FOUND)
  list(APPEND FVV_TRIGGER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/trigger_usb.cpp)
endif()
add_library(fvv_trigger STATIC ${FVV_TRIGGER_SOURCES})
target_link_libraries(fvv_trigger PUBLIC fvv_core PRIVATE fvv_warnings Threads::Threads)
if(GPIOD_FOUND)
  target_link_libraries(fvv_trigger PRIVATE PkgConfig::GPIOD)
  target_compile_definitions(fvv_trigger PUBLIC FVV_HAVE_GPIOD=1)
endif()
if(LIBUSB_FOUND)
  target_link_libraries(fvv_trigger PRIVATE PkgConfig::LIBUSB)
  target_compile_definitions(fvv_trigger PUBLIC FVV_HAVE_LIBUSB=1)
endif()
target_link_libraries(fvv_trigger PRIVATE CLI11::CLI11)

# fvv-trigger: drive or watch a line by hand (tool.h), installed beside fvv-captured (docs/install.md).
add_executable(fvv-trigger fvv_trigger_main.cpp)
target_link_libraries(fvv-trigger PRIVATE fvv_trigger fvv_warnings)

file(GLOB FVV_TRIGGER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
list(FILTER FVV_TRIGGER_TESTS EXCLUDE REGEX "_umockdev_test\\.cpp$")
if(FVV_BUILD_TESTS AND FVV_TRIGGER_TESTS)
  add_executable(trigger_tests ${FVV_TRIGGER_TESTS})
  target_link_libraries(trigger_tests PRIVATE fvv_trigger fvv_warnings GTest::gtest_main)
  target_compile_definitions(trigger_tests PRIVATE FVV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(trigger_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit TIMEOUT 120)
endif()

# The hardware backends against devices emulated by umockdev (tests/umockdev_bed.h). The test
# programs re-execute themselves under umockdev-wrapper (its preload library cannot sit beside
# ASan's runtime, so they are not `unit` tests) and exit 77 without umockdev.
pkg_check_modules(UMOCKDEV IMPORTED_TARGET umockdev-1.0)
set(FVV_TRIGGER_HW_TESTS "")
if(GPIOD_FOUND)
  list(APPEND FVV_TRIGGER_HW_TESTS ${CMAKE_CURRENT_SOURCE_DIR}/trigger_gpiod_umockdev_test.cpp)
endif()
if(LIBUSB_FOUND AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/trigger_usb_umockdev_test.cpp)
  list(APPEND FVV_TRIGGER_HW_TESTS ${CMAKE_CURRENT_SOURCE_DIR}/trigger_usb_umockdev_test.cpp)
endif()
if(FVV_BUILD_TESTS AND UMOCKDEV_FOUND AND FVV_TRIGGER_HW_TESTS)
  foreach(src ${FVV_TRIGGER_HW_TESTS})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE fvv_trigger fvv_warnings GTest::gtest PkgConfig::UMOCKDEV)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
                         PROPERTIES LABELS hw SKIP_RETURN_CODE 77 TIMEOUT 120)
  endforeach()
  # The generator once more where SCHED_FIFO is refused: it must fall back and say so.
  find_program(FVV_SETPRIV setpriv)
  find_program(FVV_PRLIMIT prlimit)
  if(GPIOD_FOUND AND FVV_SETPRIV AND FVV_PRLIMIT)
    add_test(NAME GpiodTrigger.GeneratorWithoutRealtimePriority
             COMMAND ${FVV_PRLIMIT} --rtprio=0:0 ${FVV_SETPRIV} --bounding-set=-sys_nice
                     --inh-caps=-sys_nice $<TARGET_FILE:trigger_gpiod_umockdev_test>
                     --gtest_filter=GpiodTrigger.GeneratorDrivesASquarePulseTrainOnTheLine)
    set_tests_properties(GpiodTrigger.GeneratorWithoutRealtimePriority PROPERTIES
                         LABELS hw SKIP_RETURN_CODE 77 TIMEOUT 120
                         ENVIRONMENT FVV_EXPECT_REALTIME=0)
  endif()
endif()
