# The protocol library: scene format, compiled scenes (BVH), image files.
# Everything that parses outside bytes lives here and works on buffers.
add_library(ibpt_protocol STATIC
  error.c
  scene_desc.c
  scene_parse.c
  scene_mesh.c
  scene_compile.c
  scene_validate.c
  bvh_build.c
  image_exr.c
  image_png.c
  token_file.c
  tls_buf.c
  wire.c
  messages.c
)
target_include_directories(ibpt_protocol PUBLIC
  ${CMAKE_CURRENT_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels)
target_include_directories(ibpt_protocol PRIVATE ${CJSON_INCLUDE} ${EXRCORE_INCLUDE})
target_link_libraries(ibpt_protocol PRIVATE ${CJSON_LIB} ${EXRCORE_LIB}
  PkgConfig::ASSIMP PkgConfig::PNG m)

# The wire protocol compresses payloads with zstd and hashes scenes with
# OpenSSL: SHA-256 and TLS over buffers.
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
find_package(OpenSSL REQUIRED)
target_link_libraries(ibpt_protocol PRIVATE PkgConfig::ZSTD OpenSSL::SSL OpenSSL::Crypto)
