# fvv_track: the silhouette XOR energy (CPU and GL), initialization and tracking of the body
# model, and the evaluation against ground truth.
file(GLOB FVV_TRACK_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_TRACK_SOURCES EXCLUDE REGEX "_test\\.cpp$")
add_library(fvv_track STATIC ${FVV_TRACK_SOURCES})
target_link_libraries(fvv_track PUBLIC fvv_core fvv_gl PRIVATE fvv_warnings Threads::Threads
                      opencv_imgproc opencv_imgcodecs)

file(GLOB FVV_TRACK_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_BUILD_TESTS AND FVV_TRACK_TESTS)
  add_executable(track_tests ${FVV_TRACK_TESTS} ${PROJECT_SOURCE_DIR}/core/gl/gl_test_util.cpp)
  target_link_libraries(track_tests PRIVATE fvv_track fvv_sim fvv_warnings GTest::gtest_main)
  set(FVV_TRACK_TEST_ENV "")
  if(FVV_SANITIZE)
    set(FVV_TRACK_TEST_ENV ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")  # llvmpipe's JIT leaks
  endif()
  gtest_discover_tests(track_tests DISCOVERY_TIMEOUT 60 PROPERTIES SKIP_RETURN_CODE 77
                       LABELS unit TIMEOUT 300 ${FVV_TRACK_TEST_ENV})
endif()
