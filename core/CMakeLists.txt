# fvv_core: geometry, camera model, calibration files, images and masks, config, errors,
# logging, the frame log and session formats, the body model, BVH motion I/O and retargeting.
# No GL here (that is fvv_gl).
file(GLOB FVV_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_CORE_SOURCES EXCLUDE REGEX "_test\\.cpp$")
add_library(fvv_core STATIC ${FVV_CORE_SOURCES})
target_include_directories(fvv_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fvv_core
  PUBLIC Eigen3::Eigen glm::glm nlohmann_json::nlohmann_json spdlog::spdlog
         opencv_core opencv_imgproc Threads::Threads
  PRIVATE fvv_warnings opencv_imgcodecs opencv_calib3d TinyGLTF::TinyGLTF tomlplusplus::tomlplusplus
          PkgConfig::ZSTD)

file(GLOB FVV_CORE_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_BUILD_TESTS AND FVV_CORE_TESTS)
  add_executable(core_tests ${FVV_CORE_TESTS})
  target_link_libraries(core_tests PRIVATE fvv_core fvv_warnings GTest::gtest_main
                        opencv_calib3d tomlplusplus::tomlplusplus)
  target_compile_definitions(core_tests PRIVATE FVV_SHARED_DATA="${FVV_SHARED_DATA}"
                             FVV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(core_tests DISCOVERY_TIMEOUT 60 PROPERTIES SKIP_RETURN_CODE 77 LABELS unit)
endif()

# The EGL/GL toolkit, its own target (fvv_gl).
add_subdirectory(gl)
