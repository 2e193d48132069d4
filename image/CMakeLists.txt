# ibpt_image: OpenEXR (OpenEXRCore), Radiance RGBE (read) and PNG (libpng) files.
add_library(ibpt_image STATIC exr.c hdr.c png.c)
target_link_libraries(ibpt_image PUBLIC ibpt_base
  PRIVATE OpenEXR::OpenEXRCore PkgConfig::PNG m)
