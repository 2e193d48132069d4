# Build-time tools.
# kernel_embed flattens the OpenCL kernels into one C string (kernels/).
add_executable(kernel_embed kernel_embed.c)
# make_sky writes the example environment map scenes/textures/sky.exr.
add_executable(make_sky make_sky.c)
target_link_libraries(make_sky PRIVATE ibpt_image m)
