# ibpt-daemon: the coordinator (libuv, h2o on the same loop, libarchive
# for scene bundles).
pkg_check_modules(LIBUV REQUIRED IMPORTED_TARGET libuv)
pkg_check_modules(H2O REQUIRED IMPORTED_TARGET libh2o)
pkg_check_modules(ARCHIVE_D REQUIRED IMPORTED_TARGET libarchive)
pkg_check_modules(SQLITE REQUIRED IMPORTED_TARGET sqlite3)
find_package(OpenSSL REQUIRED)
add_executable(ibpt-daemon main.c jobs.c scheduler.c workers.c http.c images.c submit.c auth.c store.c bundle.c fsutil.c)
target_compile_definitions(ibpt-daemon PRIVATE IBPT_VERSION="${PROJECT_VERSION}" H2O_USE_LIBUV=1)
target_include_directories(ibpt-daemon PRIVATE ${CJSON_INCLUDE})
target_link_libraries(ibpt-daemon PRIVATE ibpt_protocol PkgConfig::H2O PkgConfig::LIBUV
  PkgConfig::ARCHIVE_D PkgConfig::SQLITE OpenSSL::SSL OpenSSL::Crypto ${CJSON_LIB} m)
install(TARGETS ibpt-daemon RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
