# ibpt-render: renders a scene file on this machine's OpenCL devices.
add_executable(ibpt-render main.c)
target_compile_definitions(ibpt-render PRIVATE IBPT_VERSION="${PROJECT_VERSION}")
target_link_libraries(ibpt-render PRIVATE ibpt_device ibpt_scene ibpt_image m)
install(TARGETS ibpt-render RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
