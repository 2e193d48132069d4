# ibpt-daemon: the coordinator (libuv, h2o on the same loop, libarchive
# for scene bundles, SQLite for jobs).
add_executable(ibpt-daemon main.c jobs.c assignments.c scheduler.c workers.c http.c images.c submit.c auth.c store.c bundle.c)
target_compile_definitions(ibpt-daemon PRIVATE IBPT_VERSION="${PROJECT_VERSION}" H2O_USE_LIBUV=1)
target_link_libraries(ibpt-daemon PRIVATE ibpt_scene ibpt_image ibpt_protocol ibpt_kernel_types
  PkgConfig::H2O PkgConfig::LIBUV PkgConfig::ARCHIVE PkgConfig::SQLITE OpenSSL::SSL OpenSSL::Crypto
  PkgConfig::CJSON m)
install(TARGETS ibpt-daemon RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
