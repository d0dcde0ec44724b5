# fvv_texture: prepared camera textures, visibility and blend weights (section 6.1 of the paper).
add_library(fvv_texture STATIC texture.cpp compare.cpp bake.cpp)
target_link_libraries(fvv_texture PUBLIC fvv_core PRIVATE fvv_gl fvv_silhouettes fvv_warnings
                      opencv_imgproc)

if(FVV_BUILD_TESTS)
  add_executable(texture_tests texture_test.cpp bake_test.cpp)
  target_link_libraries(texture_tests PRIVATE fvv_texture fvv_warnings GTest::gtest_main opencv_imgproc)
  gtest_discover_tests(texture_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)
endif()
