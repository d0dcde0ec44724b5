# fvv_silhouettes: background model, shadow test, morphology (section 3.1 of the paper).
add_library(fvv_silhouettes STATIC silhouettes.cpp)
target_link_libraries(fvv_silhouettes PUBLIC fvv_core opencv_core
                      PRIVATE fvv_warnings opencv_imgproc opencv_video)

if(FVV_BUILD_TESTS)
  add_executable(silhouettes_tests silhouettes_test.cpp)
  target_link_libraries(silhouettes_tests PRIVATE fvv_silhouettes fvv_warnings GTest::gtest_main
                        opencv_imgproc)
  gtest_discover_tests(silhouettes_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)
endif()
