/*
 * Typed pointers into a compiled scene blob on the device (the layout is in
 * ibpt_types.h). Built once per work-item from the blob's header.
 */
#ifndef IBPT_UTIL_SCENE_VIEW_H
#define IBPT_UTIL_SCENE_VIEW_H

#include "../shared/ibpt_types.h"

typedef struct {
  IBPT_GLOBAL const ibpt_scene_header_t *h;
  IBPT_GLOBAL const ibpt_material_t *materials;
  IBPT_GLOBAL const ibpt_triangle_t *triangles;
  IBPT_GLOBAL const ibpt_tri_normals_t *normals;
  IBPT_GLOBAL const ibpt_sphere_t *spheres;
  IBPT_GLOBAL const ibpt_bvh_node_t *nodes;
  IBPT_GLOBAL const ibpt_u32 *refs;
  IBPT_GLOBAL const ibpt_light_t *lights;
  IBPT_GLOBAL const float *env_data;
  IBPT_GLOBAL const ibpt_pbr_t *pbr;
  IBPT_GLOBAL const ibpt_texture_t *textures;
  IBPT_GLOBAL const unsigned char *texels;
  IBPT_GLOBAL const ibpt_tri_uv_t *uvs;
  IBPT_GLOBAL const float *light_dist;
  ibpt_u32 cutouts; /* IBPT_SCENE_FLAG_CUTOUTS: traversal asks tex_hit_kept */
  float ray_eps; /* offset that lifts ray origins off surfaces */
} scene_t;

IBPT_DEVICE scene_t scene_view(IBPT_GLOBAL const unsigned char *blob) {
  scene_t s;
  s.h = (IBPT_GLOBAL const ibpt_scene_header_t *)blob;
  s.materials = (IBPT_GLOBAL const ibpt_material_t *)(blob + s.h->off_materials);
  s.triangles = (IBPT_GLOBAL const ibpt_triangle_t *)(blob + s.h->off_triangles);
  s.normals = (IBPT_GLOBAL const ibpt_tri_normals_t *)(blob + s.h->off_normals);
  s.spheres = (IBPT_GLOBAL const ibpt_sphere_t *)(blob + s.h->off_spheres);
  s.nodes = (IBPT_GLOBAL const ibpt_bvh_node_t *)(blob + s.h->off_nodes);
  s.refs = (IBPT_GLOBAL const ibpt_u32 *)(blob + s.h->off_refs);
  s.lights = (IBPT_GLOBAL const ibpt_light_t *)(blob + s.h->off_lights);
  s.env_data = (IBPT_GLOBAL const float *)(blob + s.h->off_env_data);
  s.pbr = (IBPT_GLOBAL const ibpt_pbr_t *)(blob + s.h->off_pbr);
  s.textures = (IBPT_GLOBAL const ibpt_texture_t *)(blob + s.h->off_textures);
  s.texels = blob + s.h->off_texels;
  s.uvs = (IBPT_GLOBAL const ibpt_tri_uv_t *)(blob + s.h->off_uvs);
  s.light_dist = (IBPT_GLOBAL const float *)(blob + s.h->off_light_dist);
  s.cutouts = s.h->flags & IBPT_SCENE_FLAG_CUTOUTS;
  /* Float intersection error grows with coordinate magnitude; 2^-15 of
   * the scene's extent stays well above it (about 2^-21 relative for a
   * triangle test) and well below any feature size of a sane scene. */
  s.ray_eps = 3.0e-5f * (1.0f + s.h->scene_extent);
  return s;
}

#endif
