# ibpt_base: error codes and reasons, buffers, file helpers, the content
# hash, the one definition of progress and ETA. Needs libc (and libm) only;
# every other library builds on it.
add_library(ibpt_base STATIC error.c fs.c hash.c opts.c utf8.c progress.c output.c log.c httphead.c frames.c ratio.c)
target_include_directories(ibpt_base PUBLIC ${CMAKE_SOURCE_DIR}/include)
target_link_libraries(ibpt_base PUBLIC m)
