/*
 * libFuzzer harness for mesh import (OBJ and PLY through assimp, after
 * ibpt's pre-checks): every input goes through mesh_input_load(), i.e.
 * ibpt_mesh_load_memory(), the code the daemon's import child runs on each
 * mesh of a submission (test_import checks that the two agree on the
 * seeds). The smoke run gives it the import child's limits: -rss_limit_mb
 * at the daemon's default memory cap and a per-input -timeout, so that a
 * hog or a quadratic input is a finding too. The contract checked: a
 * refusal has a reason; an accepted mesh has at least one triangle, every
 * vertex, normal and texture coordinate finite and every shading normal of
 * unit length.
 */
#include <math.h>
#include <stdio.h>

#include "mesh_input.h"

static void check(int cond, const char *what, const char *why) {
  if (!cond) {
    fprintf(stderr, "fuzz_mesh: contract broken: %s (reason \"%s\")\n", what, why);
    abort();
  }
}

/* Imports one input and checks the outcome; returns 0 (always kept). */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  ibpt_scene_desc_t desc;
  char why[IBPT_WHY_MAX];
  int err = mesh_input_load(data, size, &desc, why);
  if (err) {
    check(why[0] != '\0', "a refusal without a reason", why);
  } else {
    check(desc.num_triangles >= 1, "accepted without triangles", why);
    for (uint32_t i = 0; i < desc.num_triangles; i++) {
      const ibpt_desc_triangle_t *t = &desc.triangles[i];
      for (int k = 0; k < 3; k++) {
        double n2 = 0;
        for (int j = 0; j < 3; j++) {
          check(isfinite(t->v[k][j]) && fabs(t->v[k][j]) <= IBPT_SCENE_COORD_MAX, "vertex", why);
          check(isfinite(t->n[k][j]), "normal", why);
          n2 += (double)t->n[k][j] * t->n[k][j];
        }
        if (t->has_normals) check(fabs(n2 - 1.0) < 1e-3, "shading normal not of unit length", why);
        for (int j = 0; j < 2 && t->has_uv; j++) check(isfinite(t->uv[k][j]), "texture coordinate", why);
      }
    }
  }
  ibpt_scene_desc_free(&desc);
  return 0;
}
