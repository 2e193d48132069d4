# libFuzzer targets, built only with -DIBPT_FUZZ=ON and clang:
#   CC=clang cmake -S . -B build-fuzz -DIBPT_FUZZ=ON
#   cmake --build build-fuzz --target fuzz_scene
#   build-fuzz/tests/fuzz/fuzz_scene tests/fuzz/corpus/scene
if(NOT CMAKE_C_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "IBPT_FUZZ=ON needs clang (configure with CC=clang)")
endif()

set(IBPT_FUZZ_SANITIZERS address,undefined)
find_package(JPEG REQUIRED)

# One fuzz target: NAME's sources compiled once more with coverage
# instrumentation (fuzzer-no-link) into a library, so that libFuzzer sees
# inside them while the rest of the build stays as it is; the harness
# fuzz_NAME.c; and a CTest smoke run of 20 seconds over corpus/NAME. New
# inputs go to a folder in the build tree (the first corpus folder), never
# into the checked-in seeds; crash files land in the build tree too.
#   ibpt_fuzz_target(NAME SOURCES ... INCLUDES ... LIBS ... [DICT file] [DEFINES ...])
function(ibpt_fuzz_target name)
  cmake_parse_arguments(F "SEEDS_ONLY" "DICT" "SOURCES;INCLUDES;LIBS;DEFINES" ${ARGN})
  add_library(ibpt_${name}_fuzz STATIC ${F_SOURCES})
  target_include_directories(ibpt_${name}_fuzz PUBLIC ${F_INCLUDES} )
  target_compile_options(ibpt_${name}_fuzz PRIVATE
    -fsanitize=fuzzer-no-link,${IBPT_FUZZ_SANITIZERS}
    -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  target_link_libraries(ibpt_${name}_fuzz PRIVATE ${F_LIBS})
  add_executable(fuzz_${name} fuzz_${name}.c)
  target_compile_options(fuzz_${name} PRIVATE
    -fsanitize=fuzzer,${IBPT_FUZZ_SANITIZERS}
    -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer,${IBPT_FUZZ_SANITIZERS})
  target_compile_definitions(fuzz_${name} PRIVATE ${F_DEFINES})
  target_link_libraries(fuzz_${name} PRIVATE ibpt_${name}_fuzz)
  set(work ${CMAKE_CURRENT_BINARY_DIR}/corpus-${name})
  file(MAKE_DIRECTORY ${work})
  set(dict)
  if(F_DICT)
    set(dict -dict=${CMAKE_CURRENT_SOURCE_DIR}/${F_DICT})
  endif()
  set(mode -max_total_time=20)
  if(F_SEEDS_ONLY)
    # The checked-in seeds only, no mutation: see the target's comment.
    set(mode -runs=0)
    set(work)
  endif()
  add_test(NAME fuzz_${name}_smoke
    COMMAND fuzz_${name} ${mode} -timeout=10 -rss_limit_mb=4096 ${dict}
            -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/
            ${work} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  set_tests_properties(fuzz_${name}_smoke PROPERTIES LABELS slow TIMEOUT 120
    ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
endfunction()

# The compiled-scene blob validation, its output walked by the kernels'
# light code (host C).
ibpt_fuzz_target(blob
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/scene/validate.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared ${CMAKE_SOURCE_DIR}/kernels
  LIBS m)

# The scene reader.
ibpt_fuzz_target(scene
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/base/fs.c ${CMAKE_SOURCE_DIR}/scene/desc.c
          ${CMAKE_SOURCE_DIR}/scene/parse.c ${CMAKE_SOURCE_DIR}/scene/mesh.c ${CMAKE_SOURCE_DIR}/scene/gltf.c ${CMAKE_SOURCE_DIR}/scene/gltf_anim.c
          ${CMAKE_SOURCE_DIR}/scene/validate.c ${CMAKE_SOURCE_DIR}/image/exr.c ${CMAKE_SOURCE_DIR}/image/hdr.c
          ${CMAKE_SOURCE_DIR}/image/decode8.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared
  LIBS PkgConfig::CJSON PkgConfig::ASSIMP PkgConfig::PNG JPEG::JPEG OpenEXR::OpenEXRCore m
  DICT scene.dict
  DEFINES IBPT_FUZZ_DATA_DIR="${CMAKE_SOURCE_DIR}/tests/data")

# The wire protocol (frames, messages, zstd payloads); seeds are one valid
# frame of every type and two sessions (IBPT_WRITE_FRAME_CORPUS=... test_protocol).
ibpt_fuzz_target(frame
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/base/fs.c ${CMAKE_SOURCE_DIR}/base/hash.c
          ${CMAKE_SOURCE_DIR}/protocol/wire.c ${CMAKE_SOURCE_DIR}/protocol/messages.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared
  LIBS PkgConfig::CJSON PkgConfig::ZSTD OpenSSL::Crypto m
  DICT frame.dict)

# The daemon's bundle reader (libarchive).
ibpt_fuzz_target(bundle
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/base/fs.c ${CMAKE_SOURCE_DIR}/daemon/bundle.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/daemon
  LIBS PkgConfig::ARCHIVE)

# The EXR reader, as environment maps from outside reach it.
ibpt_fuzz_target(exr
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/image/exr.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared
  LIBS OpenEXR::OpenEXRCore m)

# The Radiance RGBE reader (environment maps ending in .hdr), from memory.
ibpt_fuzz_target(hdr
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/base/fs.c ${CMAKE_SOURCE_DIR}/image/hdr.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared
  LIBS m)

# The 8-bit texture decoders (PNG through libpng, JPEG through libjpeg),
# from memory, with the scene's texture cap.
ibpt_fuzz_target(png
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/image/decode8.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared
  LIBS PkgConfig::PNG JPEG::JPEG m)
ibpt_fuzz_target(jpeg
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/image/decode8.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared
  LIBS PkgConfig::PNG JPEG::JPEG m)

# Mesh import (OBJ and PLY through assimp), the code the daemon's import
# child runs on every mesh; the smoke run has the child's default memory cap.
ibpt_fuzz_target(mesh
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/base/fs.c ${CMAKE_SOURCE_DIR}/scene/desc.c
          ${CMAKE_SOURCE_DIR}/scene/mesh.c ${CMAKE_SOURCE_DIR}/scene/validate.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared ${CMAKE_SOURCE_DIR}/scene
  LIBS PkgConfig::ASSIMP m)
set_tests_properties(fuzz_mesh_smoke PROPERTIES ENVIRONMENT
  "ASAN_OPTIONS=detect_leaks=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1;LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan-assimp.supp")

# The daemon's query strings and the UTF-8 checks of what it echoes.
ibpt_fuzz_target(query
  SOURCES ${CMAKE_SOURCE_DIR}/daemon/query.c ${CMAKE_SOURCE_DIR}/base/utf8.c ${CMAKE_SOURCE_DIR}/base/frames.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/daemon)

# The daemon's state files (issue 9, item 2): its checkpoints and stored
# scenes, read back as outside bytes; seeds from
# IBPT_WRITE_STATE_CORPUS=tests/fuzz/corpus test_state.
set(IBPT_STATE_FUZZ_SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/base/fs.c
    ${CMAKE_SOURCE_DIR}/base/hash.c ${CMAKE_SOURCE_DIR}/daemon/state_file.c ${CMAKE_SOURCE_DIR}/scene/validate.c)
ibpt_fuzz_target(checkpoint
  SOURCES ${IBPT_STATE_FUZZ_SOURCES}
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/daemon ${CMAKE_SOURCE_DIR}/kernels/shared
  LIBS OpenSSL::Crypto m)
ibpt_fuzz_target(state_scene
  SOURCES ${IBPT_STATE_FUZZ_SOURCES}
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/daemon ${CMAKE_SOURCE_DIR}/kernels/shared
  LIBS OpenSSL::Crypto m)

# The job-log rows the daemon reads back from its database (issue 12).
ibpt_fuzz_target(joblog
  SOURCES ${CMAKE_SOURCE_DIR}/daemon/joblog.c ${CMAKE_SOURCE_DIR}/base/utf8.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/daemon
  LIBS m)

# The Cookie header the event stream reads its token from.
ibpt_fuzz_target(cookie
  SOURCES ${CMAKE_SOURCE_DIR}/daemon/cookie.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/daemon)

# The worker's request-head parser (its /healthz and /metrics listener).
ibpt_fuzz_target(httphead
  SOURCES ${CMAKE_SOURCE_DIR}/base/httphead.c ${CMAKE_SOURCE_DIR}/base/error.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include)

# The client's reader of the daemon's event stream.
ibpt_fuzz_target(sse
  SOURCES ${CMAKE_SOURCE_DIR}/client/sse.c
  INCLUDES ${CMAKE_SOURCE_DIR}/client ${CMAKE_SOURCE_DIR}/include
  LIBS PkgConfig::CJSON)

# glTF import (.glb, and .gltf with data: URIs) from memory: the JSON
# checks and assimp's glTF 2.0 reader, as the import child runs them.
# Mutated like the others: assimp reads only the model rewritten from the
# checked JSON (scene/gltf.c), which ended the segfaults inside Debian's
# assimp 5.2 reader that mutation found within seconds; the seeds hold
# each shape class it dereferenced (shape-*.gltf, from test_gltf).
ibpt_fuzz_target(gltf
  SOURCES ${CMAKE_SOURCE_DIR}/base/error.c ${CMAKE_SOURCE_DIR}/base/fs.c ${CMAKE_SOURCE_DIR}/scene/desc.c
          ${CMAKE_SOURCE_DIR}/scene/mesh.c ${CMAKE_SOURCE_DIR}/scene/gltf.c ${CMAKE_SOURCE_DIR}/scene/gltf_anim.c ${CMAKE_SOURCE_DIR}/scene/validate.c
          ${CMAKE_SOURCE_DIR}/image/decode8.c
  INCLUDES ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/kernels/shared ${CMAKE_SOURCE_DIR}/scene
  LIBS PkgConfig::CJSON PkgConfig::ASSIMP PkgConfig::PNG JPEG::JPEG m
  DICT gltf.dict)
set_tests_properties(fuzz_gltf_smoke PROPERTIES ENVIRONMENT
  "ASAN_OPTIONS=detect_leaks=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1;LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan-assimp.supp")
