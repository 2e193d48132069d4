cmake_minimum_required(VERSION 3.25)
project(ibpt VERSION 0.1.0 LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(IBPT_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(IBPT_FUZZ "Build the libFuzzer targets (needs clang)" OFF)

add_compile_options(-Wall -Wextra -Werror -D_GNU_SOURCE)
if(IBPT_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

include(cmake/IbptDeps.cmake)
include(GNUInstallDirs)
enable_testing()

# Libraries, in dependency order (nothing points up):
#   base <- scene <- device      base <- image      base <- protocol
# and the programs on top: render (ibpt-render), worker (ibpt-worker),
# daemon (ibpt-daemon), client (ibpt).
add_subdirectory(tools)
add_subdirectory(base)
add_subdirectory(kernels)
add_subdirectory(scene)
add_subdirectory(image)
add_subdirectory(protocol)
add_subdirectory(device)
add_subdirectory(render)
add_subdirectory(worker)
add_subdirectory(daemon)
add_subdirectory(client)
add_subdirectory(tests)
add_subdirectory(bench)
