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

find_package(PkgConfig REQUIRED)
find_package(OpenCL REQUIRED)
find_package(Threads REQUIRED)
pkg_check_modules(ASSIMP REQUIRED IMPORTED_TARGET assimp)
pkg_check_modules(PNG REQUIRED IMPORTED_TARGET libpng)
find_library(CJSON_LIB cjson REQUIRED)
find_path(CJSON_INCLUDE cjson/cJSON.h REQUIRED)
find_library(EXRCORE_LIB OpenEXRCore REQUIRED)
find_path(EXRCORE_INCLUDE openexr.h PATH_SUFFIXES OpenEXR REQUIRED)

include(GNUInstallDirs)
enable_testing()

add_subdirectory(kernels)
add_subdirectory(protocol)
add_subdirectory(worker)
add_subdirectory(tests)
add_subdirectory(bench)
