# The client library (HTTP wrapper, scene bundles, the commands) and the
# `ibpt` command line on top of it. It parses the scene JSON only to find
# the files to bundle; the daemon reads and checks the scene.
add_library(ibpt_client STATIC
  args.c
  bundle.c
  commands.c
  format.c
  http.c
  sse.c
)
target_include_directories(ibpt_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(ibpt_client PRIVATE IBPT_VERSION="${PROJECT_VERSION}")
# ibpt_kernel_types: scene.h's caps are read as constants; nothing of the
# scene library is linked.
target_link_libraries(ibpt_client PUBLIC ibpt_base
  PRIVATE ibpt_protocol ibpt_kernel_types CURL::libcurl PkgConfig::CJSON PkgConfig::ARCHIVE m)

add_executable(ibpt main.c)
target_link_libraries(ibpt PRIVATE ibpt_client)
install(TARGETS ibpt RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
