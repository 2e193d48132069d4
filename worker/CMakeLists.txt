# The worker library (OpenCL devices, local multi-device rendering) and the
# ibpt-render command.
add_library(ibpt_worker STATIC device.c local_render.c)
target_include_directories(ibpt_worker PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ibpt_worker PUBLIC ibpt_protocol PRIVATE ibpt_kernels OpenCL::OpenCL
  Threads::Threads)

add_executable(ibpt-render render_main.c)
target_compile_definitions(ibpt-render PRIVATE IBPT_VERSION="${PROJECT_VERSION}")
target_link_libraries(ibpt-render PRIVATE ibpt_worker ibpt_protocol)
install(TARGETS ibpt-render RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

pkg_check_modules(LIBUV_W REQUIRED IMPORTED_TARGET libuv)
add_executable(ibpt-worker worker_main.c farm_worker.c)
target_link_libraries(ibpt-worker PRIVATE ibpt_worker ibpt_protocol PkgConfig::LIBUV_W Threads::Threads)
install(TARGETS ibpt-worker RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
