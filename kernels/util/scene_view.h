/*
 * Typed pointers into a compiled scene blob on the device (the layout is in
 * ibpt_types.h), made from the blob's header where they are used.
 */
#ifndef IBPT_UTIL_SCENE_VIEW_H
#define IBPT_UTIL_SCENE_VIEW_H

#include "../shared/ibpt_types.h"

/*
 * Only the header pointer and two scalars are held: every section pointer
 * is made from the header's offset where it is used (a warp-uniform,
 * cached load), so a path kernel does not keep 13 more 64-bit pointers
 * live through its bounce loop (issue 11: registers limit GPU occupancy).
 */
typedef struct {
  IBPT_GLOBAL const ibpt_scene_header_t *h; /* also the blob's first byte */
  ibpt_u32 cutouts; /* IBPT_SCENE_FLAG_CUTOUTS: traversal asks tex_hit_kept */
  float ray_eps; /* offset that lifts ray origins off surfaces */
} scene_t;

/* Section `off` of the blob as a pointer to `type`. */
#define SCENE_SECTION(sc, type, off) \
  ((IBPT_GLOBAL const type *)((IBPT_GLOBAL const unsigned char *)(sc)->h + (sc)->h->off))

/* scene_NAME(sc): the section NAME (see ibpt_scene_header_t). */
#define SCENE_ACCESSOR(name, type)                                           \
  IBPT_DEVICE IBPT_GLOBAL const type *scene_##name(const scene_t *sc) {      \
    return SCENE_SECTION(sc, type, off_##name);                              \
  }
/* One accessor per section of the one list (IBPT_BLOB_SECTIONS). */
#define SCENE_ACCESSOR_X_(name, type, num) SCENE_ACCESSOR(name, type)
IBPT_BLOB_SECTIONS(SCENE_ACCESSOR_X_)
#undef SCENE_ACCESSOR_X_

IBPT_DEVICE scene_t scene_view(IBPT_GLOBAL const unsigned char *blob) {
  scene_t s;
  s.h = (IBPT_GLOBAL const ibpt_scene_header_t *)blob;
  s.cutouts = s.h->flags & IBPT_SCENE_FLAG_CUTOUTS;
  /* Float intersection error grows with coordinate magnitude; 2^-15 of
   * the scene's extent stays well above it (about 2^-21 relative for a
   * triangle test) and well below any feature size of a sane scene. */
  s.ray_eps = 3.0e-5f * (1.0f + s.h->scene_extent);
  return s;
}

#endif
