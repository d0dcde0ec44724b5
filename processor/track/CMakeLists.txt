# fvv_track: the silhouette XOR energy (CPU and GL), initialization and tracking of the body
# model, and the evaluation against ground truth.
file(GLOB FVV_TRACK_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_TRACK_SOURCES EXCLUDE REGEX "_test\\.cpp$")
add_library(fvv_track STATIC ${FVV_TRACK_SOURCES})
target_link_libraries(fvv_track PUBLIC fvv_core fvv_gl PRIVATE fvv_warnings Threads::Threads
                      opencv_imgproc opencv_imgcodecs)

if(FVV_BUILD_TESTS)
  set(FVV_TRACK_TEST_ENV "")
  if(FVV_SANITIZE)
    set(FVV_TRACK_TEST_ENV ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")  # llvmpipe's JIT leaks
  endif()
  # Unit tests (fast, also run under the sanitizers): rasterizers, CPU and GL energies, the
  # tracker's elbow limit.
  add_executable(track_tests energy_test.cpp gl_energy_test.cpp arm_twist_test.cpp
                 ${PROJECT_SOURCE_DIR}/core/gl/gl_test_util.cpp)
  target_link_libraries(track_tests PRIVATE fvv_track fvv_sim fvv_warnings GTest::gtest_main)
  gtest_discover_tests(track_tests DISCOVERY_TIMEOUT 60 PROPERTIES SKIP_RETURN_CODE 77
                       LABELS unit TIMEOUT 300 ${FVV_TRACK_TEST_ENV})
  # The tracker on a rendered simulated take (about 25 s in release; not a unit test). Its two
  # evaluation threads hand work to each other every 50-300 us: beside another busy test on a
  # 2-core machine each hand-over waits for a time slice, so they take both cores (PROCESSORS).
  add_executable(track_sim_tests tracker_test.cpp)
  target_link_libraries(track_sim_tests PRIVATE fvv_track fvv_sim fvv_warnings GTest::gtest_main)
  gtest_discover_tests(track_sim_tests DISCOVERY_TIMEOUT 60 PROPERTIES SKIP_RETURN_CODE 77
                       TIMEOUT 600 PROCESSORS 2 ${FVV_TRACK_TEST_ENV})
endif()
