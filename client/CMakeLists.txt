# The client library (HTTP wrapper, scene bundles, the commands) and the
# `ibpt` command line on top of it.
find_package(CURL REQUIRED)
pkg_check_modules(ARCHIVE REQUIRED IMPORTED_TARGET libarchive)

add_library(ibpt_client STATIC
  args.c
  bundle.c
  commands.c
  format.c
  http.c
)
target_include_directories(ibpt_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(ibpt_client PRIVATE ${CJSON_INCLUDE})
target_compile_definitions(ibpt_client PRIVATE IBPT_VERSION="${PROJECT_VERSION}")
target_link_libraries(ibpt_client PRIVATE ibpt_protocol CURL::libcurl ${CJSON_LIB}
  PkgConfig::ARCHIVE m)

add_executable(ibpt main.c)
target_link_libraries(ibpt PRIVATE ibpt_client ibpt_protocol CURL::libcurl ${CJSON_LIB}
  PkgConfig::ARCHIVE)
install(TARGETS ibpt RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
