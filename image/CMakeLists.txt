# ibpt_image: OpenEXR (OpenEXRCore), Radiance RGBE (read), PNG (libpng; write and
# decode) and JPEG (libjpeg; decode) files.
find_package(JPEG REQUIRED)
add_library(ibpt_image STATIC exr.c render_exr.c hdr.c png.c decode8.c)
target_link_libraries(ibpt_image PUBLIC ibpt_base
  PRIVATE OpenEXR::OpenEXRCore PkgConfig::PNG JPEG::JPEG m)
target_compile_definitions(ibpt_image PRIVATE IBPT_VERSION="${PROJECT_VERSION}")
