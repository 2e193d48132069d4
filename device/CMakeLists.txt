# ibpt_device: OpenCL devices (enumeration, program build with an on-disk
# binary cache, scene upload, pass launches) and the local multi-device
# renderer.
add_library(ibpt_device STATIC device.c local_render.c)
target_link_libraries(ibpt_device PUBLIC ibpt_base ibpt_kernel_types
  PRIVATE ibpt_kernels OpenCL::OpenCL Threads::Threads m)
