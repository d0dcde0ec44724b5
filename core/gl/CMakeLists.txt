# fvv_gl: the EGL/OpenGL 4.5 core toolkit (headless context, RAII GL objects, camera projection,
# mesh, silhouette and depth rendering). The only target in core/ that links GL.
#
# GL entry points come straight from GLVND's libOpenGL.so.0 (OpenGL::OpenGL), which exports every
# core function and dispatches to the current context's vendor: no loader library needed.
find_package(OpenGL REQUIRED COMPONENTS EGL OpenGL)

file(GLOB FVV_GL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER FVV_GL_SOURCES EXCLUDE REGEX "(_test|gl_test_main|gl_test_util)\\.cpp$")
add_library(fvv_gl STATIC ${FVV_GL_SOURCES})
target_link_libraries(fvv_gl PUBLIC fvv_core OpenGL::EGL OpenGL::OpenGL PRIVATE fvv_warnings)

file(GLOB FVV_GL_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_BUILD_TESTS AND FVV_GL_TESTS)
  # gl_test_main.cpp exits 77 (CTest's skip code) when every test it ran was skipped, which is
  # what happens when no EGL display can be opened.
  add_executable(gl_tests ${FVV_GL_TESTS} gl_test_main.cpp gl_test_util.cpp)
  target_link_libraries(gl_tests PRIVATE fvv_gl fvv_warnings GTest::gtest)
  set(FVV_GL_TEST_ENV "")
  if(FVV_SANITIZE)
    # Mesa llvmpipe leaks a few 56-byte blocks per JIT-compiled shader; their allocation stacks
    # end in anonymous JIT pages, which no LSan suppression can name. Leak checking is therefore
    # off for gl_tests only; AddressSanitizer's memory-error checks stay on.
    set(FVV_GL_TEST_ENV ENVIRONMENT "ASAN_OPTIONS=detect_leaks=0")
  endif()
  gtest_discover_tests(gl_tests DISCOVERY_TIMEOUT 60
                       PROPERTIES SKIP_RETURN_CODE 77 LABELS unit ${FVV_GL_TEST_ENV})
endif()
