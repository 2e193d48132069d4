# ibpt-worker: serves a daemon with this machine's OpenCL devices.
add_executable(ibpt-worker main.c farm.c metrics.c)
target_link_libraries(ibpt-worker PRIVATE ibpt_device ibpt_conn ibpt_protocol ibpt_scene_blob
  PkgConfig::LIBUV Threads::Threads)
target_compile_definitions(ibpt-worker PRIVATE IBPT_VERSION="${PROJECT_VERSION}")
install(TARGETS ibpt-worker RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
