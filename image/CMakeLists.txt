# ibpt_image: OpenEXR (OpenEXRCore) and PNG (libpng) files.
add_library(ibpt_image STATIC exr.c png.c)
target_link_libraries(ibpt_image PUBLIC ibpt_base
  PRIVATE OpenEXR::OpenEXRCore PkgConfig::PNG m)
