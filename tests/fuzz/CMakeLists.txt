# libFuzzer targets (configure with the `fuzz` preset: clang-14, FVV_FUZZ=ON; run scripts/fuzz.sh).
# The target compiles the parser's sources itself so that they get the fuzzer's coverage
# instrumentation and sanitizers; the rest of the tree is not needed. The gcc replay of the
# regression corpus is in tests/CMakeLists.txt (bvh_fuzz_replay).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "FVV_FUZZ needs clang (libFuzzer); configure with: cmake --preset fuzz")
endif()

set(FVV_FUZZ_FLAGS -fsanitize=fuzzer,address,undefined -fno-omit-frame-pointer
    -fno-sanitize-recover=undefined)
add_executable(bvh_fuzz bvh_fuzz.cpp ${PROJECT_SOURCE_DIR}/core/bvh.cpp
               ${PROJECT_SOURCE_DIR}/core/result.cpp)
target_include_directories(bvh_fuzz PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_options(bvh_fuzz PRIVATE ${FVV_FUZZ_FLAGS})
target_link_options(bvh_fuzz PRIVATE ${FVV_FUZZ_FLAGS})
target_link_libraries(bvh_fuzz PRIVATE Eigen3::Eigen fmt::fmt fvv_warnings)
