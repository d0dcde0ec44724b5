# Benchmarks (Google Benchmark). Each *_bench.cpp is one executable; results go to docs/benchmarks.md.
file(GLOB FVV_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src ${FVV_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE fvv_core fvv_warnings benchmark::benchmark_main
                        opencv_calib3d)
  target_compile_definitions(${name} PRIVATE FVV_SHARED_DATA="${FVV_SHARED_DATA}")
  if(name MATCHES "^gl_")  # GL benchmarks need the GL toolkit
    target_link_libraries(${name} PRIVATE fvv_gl)
  endif()
  if(name MATCHES "^sim_")  # the simulated studio
    target_link_libraries(${name} PRIVATE fvv_sim)
  endif()
endforeach()

# Programs that print a table (no Google Benchmark): *_table.cpp.
add_executable(recorder_table recorder_table.cpp)
target_link_libraries(recorder_table PRIVATE fvv_daemon fvv_core fvv_warnings)

# The tracker's silhouette XOR energy (processor/track) on the simulated ring rig.
if(TARGET energy_bench)
  target_link_libraries(energy_bench PRIVATE fvv_track fvv_sim)
endif()

# The IoU the simulated cameras' pixels allow against the point-sampled true masks.
add_executable(silhouette_bound_table silhouette_bound_table.cpp)
target_link_libraries(silhouette_bound_table PRIVATE fvv_core fvv_warnings)
