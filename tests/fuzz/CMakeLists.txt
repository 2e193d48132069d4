# libFuzzer targets, built only with -DIBPT_FUZZ=ON and clang:
#   CC=clang cmake -S . -B build-fuzz -DIBPT_FUZZ=ON
#   cmake --build build-fuzz --target fuzz_scene
#   build-fuzz/tests/fuzz/fuzz_scene tests/fuzz/corpus/scene
if(NOT CMAKE_C_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "IBPT_FUZZ=ON needs clang (configure with CC=clang)")
endif()

set(IBPT_FUZZ_SANITIZERS address,undefined)

# The scene reader compiled once more with coverage instrumentation
# (fuzzer-no-link), so that libFuzzer sees inside it; ibpt_protocol itself
# stays as the rest of the build wants it.
add_library(ibpt_scene_fuzz STATIC
  ${CMAKE_SOURCE_DIR}/protocol/error.c
  ${CMAKE_SOURCE_DIR}/protocol/scene_desc.c
  ${CMAKE_SOURCE_DIR}/protocol/scene_parse.c
  ${CMAKE_SOURCE_DIR}/protocol/scene_mesh.c)
target_include_directories(ibpt_scene_fuzz
  PUBLIC ${CMAKE_SOURCE_DIR}/protocol/include ${CMAKE_SOURCE_DIR}/kernels
  PRIVATE ${CJSON_INCLUDE})
target_compile_options(ibpt_scene_fuzz PRIVATE
  -fsanitize=fuzzer-no-link,${IBPT_FUZZ_SANITIZERS}
  -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_link_libraries(ibpt_scene_fuzz PRIVATE ${CJSON_LIB} PkgConfig::ASSIMP m)

add_executable(fuzz_scene fuzz_scene.c)
target_compile_options(fuzz_scene PRIVATE
  -fsanitize=fuzzer,${IBPT_FUZZ_SANITIZERS}
  -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_link_options(fuzz_scene PRIVATE -fsanitize=fuzzer,${IBPT_FUZZ_SANITIZERS})
target_compile_definitions(fuzz_scene PRIVATE
  IBPT_FUZZ_DATA_DIR="${CMAKE_SOURCE_DIR}/tests/data")
target_link_libraries(fuzz_scene PRIVATE ibpt_scene_fuzz)

# Smoke run: 20 seconds over the seed corpus. New inputs go to a folder in
# the build tree (the first corpus folder), never into the checked-in seeds;
# crash files land in the build tree too.
set(FUZZ_SCENE_WORK ${CMAKE_CURRENT_BINARY_DIR}/corpus-scene)
file(MAKE_DIRECTORY ${FUZZ_SCENE_WORK})
add_test(NAME fuzz_scene_smoke
  COMMAND fuzz_scene -max_total_time=20 -timeout=10 -rss_limit_mb=4096
          -dict=${CMAKE_CURRENT_SOURCE_DIR}/scene.dict
          -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/
          ${FUZZ_SCENE_WORK} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/scene)
set_tests_properties(fuzz_scene_smoke PROPERTIES LABELS slow TIMEOUT 120
  ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")

# The wire protocol (frames, messages, zstd payloads) instrumented the same
# way, for fuzz_frame. zstd and OpenSSL are found again here because their
# imported targets are visible only in the directory that found them.
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
find_package(OpenSSL REQUIRED)
add_library(ibpt_frame_fuzz STATIC
  ${CMAKE_SOURCE_DIR}/protocol/error.c
  ${CMAKE_SOURCE_DIR}/protocol/wire.c
  ${CMAKE_SOURCE_DIR}/protocol/messages.c)
target_include_directories(ibpt_frame_fuzz
  PUBLIC ${CMAKE_SOURCE_DIR}/protocol/include ${CMAKE_SOURCE_DIR}/kernels
  PRIVATE ${CJSON_INCLUDE})
target_compile_options(ibpt_frame_fuzz PRIVATE
  -fsanitize=fuzzer-no-link,${IBPT_FUZZ_SANITIZERS}
  -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_link_libraries(ibpt_frame_fuzz PRIVATE ${CJSON_LIB} PkgConfig::ZSTD OpenSSL::Crypto m)

add_executable(fuzz_frame fuzz_frame.c)
target_compile_options(fuzz_frame PRIVATE
  -fsanitize=fuzzer,${IBPT_FUZZ_SANITIZERS}
  -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_link_options(fuzz_frame PRIVATE -fsanitize=fuzzer,${IBPT_FUZZ_SANITIZERS})
target_link_libraries(fuzz_frame PRIVATE ibpt_frame_fuzz)

# Smoke run: 20 seconds over the seed corpus (one valid frame of every type
# and two sessions, written by IBPT_WRITE_FRAME_CORPUS=... test_protocol);
# new inputs and crash files stay in the build tree.
set(FUZZ_FRAME_WORK ${CMAKE_CURRENT_BINARY_DIR}/corpus-frame)
file(MAKE_DIRECTORY ${FUZZ_FRAME_WORK})
add_test(NAME fuzz_frame_smoke
  COMMAND fuzz_frame -max_total_time=20 -timeout=10 -rss_limit_mb=4096
          -dict=${CMAKE_CURRENT_SOURCE_DIR}/frame.dict
          -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/
          ${FUZZ_FRAME_WORK} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/frame)
set_tests_properties(fuzz_frame_smoke PROPERTIES LABELS slow TIMEOUT 120
  ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")

# The daemon's bundle reader (libarchive), instrumented the same way.
pkg_check_modules(ARCHIVE_F REQUIRED IMPORTED_TARGET libarchive)
add_library(ibpt_bundle_fuzz STATIC
  ${CMAKE_SOURCE_DIR}/protocol/error.c
  ${CMAKE_SOURCE_DIR}/daemon/bundle.c
  ${CMAKE_SOURCE_DIR}/daemon/fsutil.c)
target_include_directories(ibpt_bundle_fuzz PUBLIC ${CMAKE_SOURCE_DIR}/protocol/include ${CMAKE_SOURCE_DIR}/daemon)
target_compile_options(ibpt_bundle_fuzz PRIVATE
  -fsanitize=fuzzer-no-link,${IBPT_FUZZ_SANITIZERS}
  -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_link_libraries(ibpt_bundle_fuzz PRIVATE PkgConfig::ARCHIVE_F)

add_executable(fuzz_bundle fuzz_bundle.c)
target_compile_options(fuzz_bundle PRIVATE
  -fsanitize=fuzzer,${IBPT_FUZZ_SANITIZERS}
  -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_link_options(fuzz_bundle PRIVATE -fsanitize=fuzzer,${IBPT_FUZZ_SANITIZERS})
target_link_libraries(fuzz_bundle PRIVATE ibpt_bundle_fuzz)

set(FUZZ_BUNDLE_WORK ${CMAKE_CURRENT_BINARY_DIR}/corpus-bundle)
file(MAKE_DIRECTORY ${FUZZ_BUNDLE_WORK})
add_test(NAME fuzz_bundle_smoke
  COMMAND fuzz_bundle -max_total_time=20 -timeout=10 -rss_limit_mb=4096
          -artifact_prefix=${CMAKE_CURRENT_BINARY_DIR}/
          ${FUZZ_BUNDLE_WORK} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/bundle)
set_tests_properties(fuzz_bundle_smoke PROPERTIES LABELS slow TIMEOUT 120
  ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
