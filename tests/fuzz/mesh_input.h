/*
 * The input of fuzz_mesh, shared by the harness and by test_import (which
 * checks that the daemon's import child gives the same outcome on every
 * seed): the bytes of one mesh file, read by the PLY reader when they start
 * with "ply" and by the OBJ reader otherwise, through
 * ibpt_mesh_load_memory(), the function the child's scene reader calls for
 * every mesh of a submission.
 */
#ifndef IBPT_FUZZ_MESH_INPUT_H
#define IBPT_FUZZ_MESH_INPUT_H

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/base.h"
#include "ibpt/scene.h"
#include "internal.h" /* scene/internal.h: ibpt_mesh_load_memory */

/* The reader an input goes to: "ply" or "obj". */
static inline const char *mesh_input_hint(const uint8_t *data, size_t size) {
  return size >= 3 && memcmp(data, "ply", 3) == 0 ? "ply" : "obj";
}

/*
 * Imports one input with the identity transform and material 0 into
 * `desc` (zeroed here; the caller frees it with ibpt_scene_desc_free()).
 * Returns what ibpt_mesh_load_memory() returns, the reason in `why`
 * (IBPT_WHY_MAX bytes).
 */
static inline int mesh_input_load(const uint8_t *data, size_t size, ibpt_scene_desc_t *desc, char *why) {
  memset(desc, 0, sizeof(*desc));
  why[0] = '\0';
  char *copy = malloc(size + 1);
  if (!copy) return IBPT_ENOMEM;
  if (size) memcpy(copy, data, size);
  copy[size] = '\0';
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  /* Material 0, no emission; UVs taken (as for a PBR material), so that
   * the texture-coordinate path is fuzzed too. */
  ibpt_desc_triangle_t proto;
  memset(&proto, 0, sizeof(proto));
  proto.has_uv = 1;
  int err = ibpt_mesh_load_memory(copy, size, mesh_input_hint(data, size), &xf, &proto, desc, why);
  free(copy);
  return err;
}

#endif
