# ibpt-daemon: the coordinator (libuv, h2o on the same loop, libarchive
# for scene bundles, SQLite for jobs).
# The state files' parsers, shared with test_state and the fuzz targets.
add_library(ibpt_daemon_state STATIC state_file.c)
target_include_directories(ibpt_daemon_state PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ibpt_daemon_state PUBLIC ibpt_base PRIVATE ibpt_scene_blob OpenSSL::Crypto m)
# The web page (daemon/web/*) embedded as C arrays, regenerated when a file changes.
file(GLOB IBPT_WEB_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/web/*)
add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/web_assets.c
  COMMAND ${CMAKE_COMMAND} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/web_assets.c -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/web
          -P ${CMAKE_SOURCE_DIR}/cmake/embed_web.cmake
  DEPENDS ${IBPT_WEB_FILES} ${CMAKE_SOURCE_DIR}/cmake/embed_web.cmake VERBATIM)
add_executable(ibpt-daemon main.c jobs.c continue.c frames.c assignments.c scheduler.c workers.c http.c images.c submit.c auth.c store.c bundle.c import.c ratelimit.c query.c
  recompile.c events.c web.c cookie.c jobinfo.c joblog.c ops.c ${CMAKE_CURRENT_BINARY_DIR}/web_assets.c)
target_include_directories(ibpt-daemon PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(ibpt-daemon PRIVATE IBPT_VERSION="${PROJECT_VERSION}" H2O_USE_LIBUV=1)
target_link_libraries(ibpt-daemon PRIVATE ibpt_daemon_state ibpt_scene ibpt_image ibpt_conn ibpt_protocol ibpt_kernel_types
  PkgConfig::H2O PkgConfig::LIBUV PkgConfig::ARCHIVE PkgConfig::SQLITE OpenSSL::SSL OpenSSL::Crypto
  PkgConfig::CJSON m)
install(TARGETS ibpt-daemon RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
