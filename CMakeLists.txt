cmake_minimum_required(VERSION 3.25)
project(ibpt VERSION 0.1.0 LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(IBPT_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
option(IBPT_WERROR "Treat warnings as errors" ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

include(cmake/IbptSanitizers.cmake)
include(cmake/IbptWarnings.cmake)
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

# Every target of the project gets the warning flags.
ibpt_apply_warnings(${CMAKE_SOURCE_DIR})
