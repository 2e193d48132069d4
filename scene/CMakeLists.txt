# The scene library, in two parts behind one header (ibpt/scene.h):
# ibpt_scene_blob checks a compiled blob from outside (libc only), for
# those who only consume blobs (the worker); ibpt_scene reads `ibpt-scene/1`
# (JSON, OBJ/PLY meshes through assimp) into a description and compiles it
# into the device blob (BVH).
add_library(ibpt_scene_blob STATIC validate.c)
target_link_libraries(ibpt_scene_blob PUBLIC ibpt_base ibpt_kernel_types PRIVATE m)

add_library(ibpt_scene STATIC desc.c parse.c mesh.c gltf.c gltf_anim.c compile.c direct_le.c bvh_build.c)
target_link_libraries(ibpt_scene PUBLIC ibpt_scene_blob
  PRIVATE ibpt_image PkgConfig::CJSON PkgConfig::ASSIMP m)
