# Offline stages, one library each in its own folder (calib/, silhouettes/, track/, texture/),
# and the `fvv` command: one executable with git-style subcommands. Each cmd_*.cpp adds its
# subcommands (see commands.h) and calls into the libraries; no algorithm lives here.
set(FVV_STAGE_LIBRARIES)
foreach(stage calib silhouettes track texture)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${stage}/CMakeLists.txt)
    add_subdirectory(${stage})
    list(APPEND FVV_STAGE_LIBRARIES fvv_${stage})
  endif()
endforeach()

file(GLOB FVV_CMD_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
add_executable(fvv fvv_main.cpp attach.cpp cli_util.cpp process_state.cpp subprocess.cpp ${FVV_CMD_SOURCES})
target_link_libraries(fvv PRIVATE ${FVV_STAGE_LIBRARIES} fvv_viewer fvv_sim fvv_rig fvv_core fvv_warnings
                      CLI11::CLI11 opencv_imgcodecs)
