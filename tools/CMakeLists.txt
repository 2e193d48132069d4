# Build-time tools.
# kernel_embed flattens the OpenCL kernels into one C string (kernels/).
add_executable(kernel_embed kernel_embed.c)
