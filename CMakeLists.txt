cmake_minimum_required(VERSION 3.25)
project(fvv VERSION 0.1.0 LANGUAGES C CXX)

# fvv: free-viewpoint video of human actors. See README.md and docs/.
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

option(FVV_WERROR "Treat compiler warnings as errors (on in CI)" OFF)
option(FVV_NATIVE "Optimize for the build machine's CPU (-march=native); turn off for packages" ON)
option(FVV_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
option(FVV_BUILD_TESTS "Build the test suite" ON)
option(FVV_BUILD_BENCH "Build the benchmarks" ON)
option(FVV_FUZZ "Build libFuzzer targets (needs clang)" OFF)

# Warnings for our own targets only (third-party headers are SYSTEM includes).
add_library(fvv_warnings INTERFACE)
target_compile_options(fvv_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow
  -Wnon-virtual-dtor -Wcast-align -Woverloaded-virtual -Wimplicit-fallthrough)
if(FVV_WERROR)
  target_compile_options(fvv_warnings INTERFACE -Werror)
endif()
# GCC 12 at -O3 reports impossible memcpy overlaps inside std::string's operator+ (GCC bug
# 105651): -Wrestrict has no true positives in C++ strings, so it is off for that compiler.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  target_compile_options(fvv_warnings INTERFACE -Wno-restrict)
endif()
# Unity builds (the debug preset's: the sanitizer build compiles in about half the time) merge a
# target's files into a few; GCC then takes a file's pimpl struct with members of the file's
# anonymous-namespace types for a class defined in a header (-Wsubobject-linkage).
if(CMAKE_UNITY_BUILD AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_compile_options(fvv_warnings INTERFACE -Wno-subobject-linkage)
endif()
if(FVV_NATIVE)
  add_compile_options(-march=native)
endif()
if(FVV_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(PkgConfig REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(glm REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(TinyGLTF REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(Threads REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)

if(FVV_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()
if(FVV_BUILD_BENCH)
  find_package(benchmark REQUIRED)
endif()

# Where tests find ../shared/data (read in place; tests skip with code 77 when absent).
set(FVV_SHARED_DATA "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH "Public test data folder")

add_subdirectory(core)
add_subdirectory(sim)
add_subdirectory(trigger)
add_subdirectory(daemon)
add_subdirectory(viewer)

add_subdirectory(processor)
if(FVV_BUILD_TESTS)
  add_subdirectory(tests)
  # The executables of the tests labelled `unit`: the sanitizer build (scripts/test.sh) builds only
  # these. A new unit-test executable goes here too; scripts/test.sh fails when the release and
  # debug builds list different numbers of unit tests.
  add_custom_target(unit_tests)
  add_dependencies(unit_tests core_tests gl_tests sim_tests trigger_tests daemon_tests calib_tests
                   silhouettes_tests track_tests texture_tests)
endif()
if(FVV_BUILD_BENCH)
  add_subdirectory(bench)
endif()
# Unity builds (a target's files compiled in batches of 8) for the test executables and the `fvv`
# command's glue, whose files each spend most of their 7-16 s parsing and instantiating the same
# headers (CLI11, GoogleTest, OpenCV): about 2 minutes less for the release build on 2 cores. The
# libraries, where the algorithms live, stay one object per file (the benchmarks' code as it was
# measured). A target missing here only builds slower.
if(NOT CMAKE_UNITY_BUILD)
  foreach(target fvv fvv-captured cli_tests core_tests gl_tests sim_tests trigger_tests daemon_tests
                 camera_v4l2_umockdev_test calib_tests silhouettes_tests track_tests track_sim_tests
                 texture_tests)
    if(TARGET ${target})
      set_target_properties(${target} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 8)
      if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")  # as for the debug preset, above
        target_compile_options(${target} PRIVATE -Wno-subobject-linkage)
      endif()
    endif()
  endforeach()
endif()
if(FVV_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
