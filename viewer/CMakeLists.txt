# fvv_viewer: the free-viewpoint renderer (headless EGL) and camera paths. Reads the
# free-viewpoint package (core/fv_package.h), never processor internals.
add_library(fvv_viewer STATIC fv_renderer.cpp camera_path.cpp)
target_link_libraries(fvv_viewer PUBLIC fvv_core PRIVATE fvv_gl fvv_warnings)
