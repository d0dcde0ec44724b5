# Integration and end-to-end tests: the `fvv` command line against ground truth and real data.
# Unit tests live beside their sources (core/*_test.cpp).
file(GLOB FVV_CLI_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cpp)
if(FVV_CLI_TESTS)
  add_executable(cli_tests ${FVV_CLI_TESTS})
  target_link_libraries(cli_tests PRIVATE fvv_core fvv_warnings GTest::gtest_main opencv_imgcodecs)
  target_compile_definitions(cli_tests PRIVATE FVV_SHARED_DATA="${FVV_SHARED_DATA}"
                             FVV_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                             FVV_BINARY="$<TARGET_FILE:fvv>")
  add_dependencies(cli_tests fvv)
  gtest_discover_tests(cli_tests DISCOVERY_TIMEOUT 60 PROPERTIES SKIP_RETURN_CODE 77)
endif()

# Script tests (python3, standard library only): tests/*_test.py get the fvv binary and data dir.
file(GLOB FVV_PY_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.py)
foreach(py ${FVV_PY_TESTS})
  get_filename_component(name ${py} NAME_WE)
  add_test(NAME py.${name} COMMAND python3 ${py} --fvv $<TARGET_FILE:fvv>
           --captured $<TARGET_FILE:fvv-captured> --data ${FVV_SHARED_DATA})
  set_tests_properties(py.${name} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)
endforeach()
# GigE Vision streams over UDP on loopback: with another heavy test beside them on a 2-core
# machine the kernel drops datagrams and whole frames go missing (the recorder counts them, and
# these tests demand zero). They run alone.
# The demo records a live take from four daemons: under a second heavy test its sim cameras can
# miss pulses, which the demo's test counts as a fault.
foreach(serial aravis_test rig_test demo_test)
  if(TEST py.${serial})
    set_tests_properties(py.${serial} PROPERTIES RUN_SERIAL TRUE)
  endif()
endforeach()
# The tracker's two evaluation threads hand work to each other every 50-300 us: beside another
# busy test on a 2-core machine each hand-over waits for a time slice (track_test took 187 s
# beside other tests, 84 s alone). They take both cores.
if(TEST py.track_test)
  set_tests_properties(py.track_test PROPERTIES PROCESSORS 2)
endif()

# The BVH fuzz target's regression corpus, replayed through the same target body with gcc (no
# libFuzzer needed), so that every input the fuzzer ever found stays fixed. See tests/fuzz/.
add_executable(bvh_fuzz_replay fuzz/bvh_fuzz.cpp fuzz/replay_main.cpp)
target_link_libraries(bvh_fuzz_replay PRIVATE fvv_core fvv_warnings)
add_test(NAME fuzz.bvh_corpus_replay
         COMMAND bvh_fuzz_replay ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus/bvh)
