# fvv_sim: the simulated studio (virtual actor, calibrated cameras, ground truth).
file(GLOB FVV_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_SIM_SOURCES EXCLUDE REGEX "_test\\.cpp$")
add_library(fvv_sim STATIC ${FVV_SIM_SOURCES})
target_link_libraries(fvv_sim PUBLIC fvv_core fvv_gl PRIVATE fvv_warnings opencv_imgproc)

file(GLOB FVV_SIM_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_BUILD_TESTS AND FVV_SIM_TESTS)
  add_executable(sim_tests ${FVV_SIM_TESTS} ${PROJECT_SOURCE_DIR}/core/gl/gl_test_util.cpp)
  target_link_libraries(sim_tests PRIVATE fvv_sim fvv_warnings GTest::gtest_main)
  target_compile_definitions(sim_tests PRIVATE FVV_SHARED_DATA="${FVV_SHARED_DATA}")
  # llvmpipe leaks small blocks from its JIT code (see core/gl/CMakeLists.txt): leak checking
  # is off for sim_tests under the sanitizers, the memory-error checks stay on.
  set(FVV_SIM_TEST_ENV "")
  if(FVV_SANITIZE)
    set(FVV_SIM_TEST_ENV ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")
  endif()
  gtest_discover_tests(sim_tests DISCOVERY_TIMEOUT 60 PROPERTIES SKIP_RETURN_CODE 77 LABELS unit
                       TIMEOUT 300 ${FVV_SIM_TEST_ENV})
endif()
