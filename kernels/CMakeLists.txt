# The OpenCL kernels, flattened into one C string at build time (with #line
# directives naming the real files) and linked into the device library.
file(GLOB_RECURSE IBPT_KERNEL_FILES CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/*.h ${CMAKE_CURRENT_SOURCE_DIR}/*.cl)
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/ibpt_kernel_source.c
  COMMAND kernel_embed ${CMAKE_CURRENT_BINARY_DIR}/ibpt_kernel_source.c
          ibpt_kernel_source ${CMAKE_CURRENT_SOURCE_DIR} ibpt.cl
  DEPENDS kernel_embed ${IBPT_KERNEL_FILES}
  COMMENT "Embedding OpenCL kernels")
add_library(ibpt_kernels STATIC ${CMAKE_CURRENT_BINARY_DIR}/ibpt_kernel_source.c)

# The same flattened source as plain OpenCL C, for offline GPU compilers
# (bench/gpu_compile_check.sh): `cmake --build B --target ibpt_kernel_flat`.
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/ibpt_flat.cl
  COMMAND kernel_embed --flat ${CMAKE_CURRENT_BINARY_DIR}/ibpt_flat.cl
          ${CMAKE_CURRENT_SOURCE_DIR} ibpt.cl
  DEPENDS kernel_embed ${IBPT_KERNEL_FILES}
  COMMENT "Flattening OpenCL kernels")
add_custom_target(ibpt_kernel_flat DEPENDS ${CMAKE_CURRENT_BINARY_DIR}/ibpt_flat.cl)

# The layouts shared by host and device (kernels/shared/): the only part of
# the kernel tree on other targets' include path.
add_library(ibpt_kernel_types INTERFACE)
target_include_directories(ibpt_kernel_types INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/shared)
