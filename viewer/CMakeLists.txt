# fvv_viewer: the free-viewpoint renderer (headless EGL), camera paths and the interactive viewer
# (a GLFW window, when GLFW is installed). Reads the free-viewpoint package
# (core/fv_package.h), never processor internals.
add_library(fvv_viewer STATIC fv_renderer.cpp camera_path.cpp viewer_app.cpp)
find_package(tinyobjloader REQUIRED)  # OBJ scenes (libtinyobjloader-dev)
target_link_libraries(fvv_viewer PUBLIC fvv_core
                      PRIVATE fvv_gl fvv_warnings opencv_imgproc opencv_imgcodecs tinyobjloader::tinyobjloader)
find_package(glfw3 3.3 QUIET)
if(glfw3_FOUND)
  target_compile_definitions(fvv_viewer PRIVATE FVV_HAVE_GLFW)
  target_link_libraries(fvv_viewer PRIVATE glfw)
else()
  message(STATUS "GLFW not found: fvv view will say it needs GLFW (apt-get install libglfw3-dev)")
endif()
