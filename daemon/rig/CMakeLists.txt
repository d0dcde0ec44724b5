# fvv_rig: the rig coordinator behind `fvv rig ...` (talks to fvv-captured over HTTP).
add_library(fvv_rig STATIC coordinator.cpp)
pkg_check_modules(RIG_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
target_link_libraries(fvv_rig PUBLIC fvv_core nlohmann_json::nlohmann_json
                      PRIVATE fvv_warnings PkgConfig::RIG_HTTPLIB Threads::Threads)
