/*
 * Typed pointers into a compiled scene blob on the device (the layout is in
 * ibpt_types.h). Built once per work-item from the blob's header.
 */
#ifndef IBPT_UTIL_SCENE_VIEW_H
#define IBPT_UTIL_SCENE_VIEW_H

#include "../shared/ibpt_types.h"

typedef struct {
  IBPT_GLOBAL const ibpt_scene_header_t *h;
#define IBPT_SCENE_VIEW_FIELD_(name, type, num) IBPT_GLOBAL const type *name;
  IBPT_BLOB_SECTIONS(IBPT_SCENE_VIEW_FIELD_)
#undef IBPT_SCENE_VIEW_FIELD_
  ibpt_u32 cutouts; /* IBPT_SCENE_FLAG_CUTOUTS: traversal asks tex_hit_kept */
  float ray_eps; /* offset that lifts ray origins off surfaces */
} scene_t;

IBPT_DEVICE scene_t scene_view(IBPT_GLOBAL const unsigned char *blob) {
  scene_t s;
  s.h = (IBPT_GLOBAL const ibpt_scene_header_t *)blob;
#define IBPT_SCENE_VIEW_SET_(name, type, num) s.name = (IBPT_GLOBAL const type *)(blob + s.h->off_##name);
  IBPT_BLOB_SECTIONS(IBPT_SCENE_VIEW_SET_)
#undef IBPT_SCENE_VIEW_SET_
  s.cutouts = s.h->flags & IBPT_SCENE_FLAG_CUTOUTS;
  /* Float intersection error grows with coordinate magnitude; 2^-15 of
   * the scene's extent stays well above it (about 2^-21 relative for a
   * triangle test) and well below any feature size of a sane scene. */
  s.ray_eps = 3.0e-5f * (1.0f + s.h->scene_extent);
  return s;
}

#endif
