# The `fvv` command: one executable with git-style subcommands. Each cmd_*.cpp adds its
# subcommands (see commands.h) and calls into the libraries; no algorithm lives here.
file(GLOB FVV_CMD_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
add_executable(fvv fvv_main.cpp cli_util.cpp ${FVV_CMD_SOURCES})
target_link_libraries(fvv PRIVATE fvv_sim fvv_rig fvv_core fvv_warnings CLI11::CLI11 opencv_imgcodecs)
