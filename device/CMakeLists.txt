# ibpt_device: OpenCL devices (enumeration, program build with an on-disk
# binary cache, scene upload, pass launches) and the local multi-device
# renderer.
add_library(ibpt_device STATIC device.c local_render.c pt_map.c)
# pt_map.c runs the kernels' traversal as host C: their headers, and no
# floating-point contraction, so the map has the same bits everywhere.
target_include_directories(ibpt_device PRIVATE ${CMAKE_SOURCE_DIR}/kernels)
set_source_files_properties(pt_map.c PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
target_link_libraries(ibpt_device PUBLIC ibpt_base ibpt_kernel_types
  PRIVATE ibpt_kernels OpenCL::OpenCL Threads::Threads m)
