# Every outside dependency, found once, as an imported target visible to
# the whole build (GLOBAL), so that each library links only the ones it
# names.
find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(CURL REQUIRED)
find_package(OpenCL REQUIRED)

pkg_check_modules(ASSIMP REQUIRED IMPORTED_TARGET GLOBAL assimp)
pkg_check_modules(PNG REQUIRED IMPORTED_TARGET GLOBAL libpng)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET GLOBAL libzstd)
pkg_check_modules(LIBUV REQUIRED IMPORTED_TARGET GLOBAL libuv)
pkg_check_modules(H2O REQUIRED IMPORTED_TARGET GLOBAL libh2o)
pkg_check_modules(ARCHIVE REQUIRED IMPORTED_TARGET GLOBAL libarchive)
pkg_check_modules(SQLITE REQUIRED IMPORTED_TARGET GLOBAL sqlite3)
pkg_check_modules(CJSON REQUIRED IMPORTED_TARGET GLOBAL libcjson)

find_library(EXRCORE_LIB OpenEXRCore REQUIRED)
find_path(EXRCORE_INCLUDE openexr.h PATH_SUFFIXES OpenEXR REQUIRED)
add_library(ibpt_dep_openexrcore INTERFACE)
target_link_libraries(ibpt_dep_openexrcore INTERFACE ${EXRCORE_LIB})
target_include_directories(ibpt_dep_openexrcore INTERFACE ${EXRCORE_INCLUDE})
add_library(OpenEXR::OpenEXRCore ALIAS ibpt_dep_openexrcore)

# The imported targets of find_package() are local to this directory;
# promote the ones other directories link.
foreach(t OpenSSL::SSL OpenSSL::Crypto CURL::libcurl OpenCL::OpenCL Threads::Threads)
  set_target_properties(${t} PROPERTIES IMPORTED_GLOBAL TRUE)
endforeach()
