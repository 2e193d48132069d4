# ibpt_base: error codes and reasons, buffers, file helpers, the content
# hash. Needs libc only; every other library builds on it.
add_library(ibpt_base STATIC error.c fs.c utf8.c frames.c)
target_include_directories(ibpt_base PUBLIC ${CMAKE_SOURCE_DIR}/include)
