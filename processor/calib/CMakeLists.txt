# fvv_calib: camera calibration (issue 5). Tsai's method (implemented here) and OpenCV's Zhang
# calibration behind one interface and one quality report, chessboard detection, the points CSV,
# and the rig calibration of a session (view graph, floor board, bundle adjustment with Ceres,
# colour gains from the white reference).
# Only Ceres' header-only Jet (automatic differentiation) is used: see lm.h for why the solver is
# fvv's own.
find_package(Ceres 2.0 REQUIRED)
# ChArUco targets (charuco.h): OpenCV contrib's aruco module (Debian libopencv-contrib-dev).
find_package(OpenCV 4 REQUIRED COMPONENTS aruco)
file(GLOB FVV_CALIB_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_CALIB_SOURCES EXCLUDE REGEX "_test\\.cpp$")
add_library(fvv_calib STATIC ${FVV_CALIB_SOURCES})
target_link_libraries(fvv_calib PUBLIC fvv_core PRIVATE fvv_warnings opencv_calib3d
                      opencv_imgproc opencv_imgcodecs opencv_aruco)
# GCC 12 with -march=native reports maybe-uninitialized inside its own AVX-512 intrinsics when
# Eigen vectorizes Ceres' Jet types (a false positive in avx512fintrin.h, not in this code).
target_include_directories(fvv_calib SYSTEM PRIVATE
                           $<TARGET_PROPERTY:Ceres::ceres,INTERFACE_INCLUDE_DIRECTORIES>)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  target_compile_options(fvv_calib PRIVATE -Wno-maybe-uninitialized)
endif()

file(GLOB FVV_CALIB_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_BUILD_TESTS AND FVV_CALIB_TESTS)
  add_executable(calib_tests ${FVV_CALIB_TESTS})
  target_link_libraries(calib_tests PRIVATE fvv_calib fvv_core fvv_warnings GTest::gtest_main
                        opencv_imgcodecs opencv_imgproc)
  gtest_discover_tests(calib_tests DISCOVERY_TIMEOUT 60 PROPERTIES SKIP_RETURN_CODE 77 LABELS unit)
endif()

