/*
 * libFuzzer harness for the scene reader: every input is handed to
 * ibpt_scene_parse() with mesh paths resolving against tests/data (so that
 * "tetra.obj" and "cube.ply" load), and the result is checked for the
 * reader's contract: a refusal leaves nothing to free and a message of the
 * form "<json path>: <reason>"; an accepted scene has every index in range
 * and every number finite.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"

#ifndef IBPT_FUZZ_DATA_DIR
#define IBPT_FUZZ_DATA_DIR "tests/data"
#endif

static void check(int cond, const char *what, const ibpt_diag_t *diag) {
  if (!cond) {
    fprintf(stderr, "fuzz_scene: contract broken: %s (diag \"%s\")\n", what,
            diag->msg);
    abort();
  }
}

static void check_desc(const ibpt_scene_desc_t *d, const ibpt_diag_t *diag) {
  check(d->width >= 1 && d->width <= IBPT_FILM_MAX, "film width", diag);
  check(d->height >= 1 && d->height <= IBPT_FILM_MAX, "film height", diag);
  check(d->max_depth >= 1 && d->max_depth <= IBPT_MAX_DEPTH_LIMIT,
        "max_depth", diag);
  check(d->num_triangles + d->num_spheres >= 1, "no primitives", diag);
  check(d->camera.focus_distance > 0, "focus distance", diag);
  for (uint32_t i = 0; i < d->num_triangles; i++) {
    const ibpt_desc_triangle_t *t = &d->triangles[i];
    check(t->material < d->num_materials, "triangle material", diag);
    for (int k = 0; k < 3; k++)
      for (int j = 0; j < 3; j++) {
        check(isfinite(t->v[k][j]), "triangle vertex", diag);
        check(isfinite(t->n[k][j]), "triangle normal", diag);
      }
  }
  for (uint32_t i = 0; i < d->num_spheres; i++) {
    const ibpt_desc_sphere_t *s = &d->spheres[i];
    check(s->material < d->num_materials, "sphere material", diag);
    check(s->radius > 0 && isfinite(s->radius), "sphere radius", diag);
  }
  check(d->num_lights <= IBPT_SCENE_MAX_LIGHTS && (d->num_lights == 0) == (d->lights == NULL),
        "light count", diag);
  for (uint32_t i = 0; i < d->num_lights; i++) {
    const ibpt_desc_light_t *l = &d->lights[i];
    check(l->type == IBPT_LIGHT_POINT || l->type == IBPT_LIGHT_SPOT ||
              l->type == IBPT_LIGHT_DIRECTIONAL,
          "light type", diag);
    for (int k = 0; k < 3; k++)
      check(isfinite(l->pos[k]) && isfinite(l->dir[k]) && l->emission[k] >= 0 &&
                isfinite(l->emission[k]),
            "light numbers", diag);
    check(l->cos_outer >= -1 && l->cos_outer <= 1 && l->cos_blend >= 0 && l->cos_blend <= 2,
          "spot cone", diag);
  }
  const ibpt_desc_env_t *e = &d->env;
  check(e->type <= IBPT_ENV_MAP, "environment type", diag);
  check((e->type == IBPT_ENV_MAP) == (e->rgb != NULL), "environment map", diag);
  if (e->rgb != NULL)
    check(e->width >= 1 && e->height >= 1 &&
              (uint64_t)e->width * e->height <= IBPT_ENV_MAX_TEXELS,
          "environment size", diag);
}

/*
 * Parses one fuzzer input as scene JSON and checks the outcome; returns 0
 * (the input is always worth keeping in the corpus).
 */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  const char *base = getenv("IBPT_FUZZ_DATA_DIR");
  if (base == NULL) base = IBPT_FUZZ_DATA_DIR;
  ibpt_scene_desc_t desc;
  ibpt_diag_t diag;
  /* Odd sizes at an animation frame (camera keyframes interpolated). */
  ibpt_scene_frame_t fr = {(int32_t)(size % 9), 24};
  int rc = ibpt_scene_parse_frame((const char *)data, size, base, size % 2 ? &fr : NULL, &desc, &diag);
  if (rc == 0) {
    check_desc(&desc, &diag);
  } else {
    check(rc < 0, "positive code", &diag);
    check(desc.triangles == NULL && desc.spheres == NULL &&
              desc.materials == NULL && desc.material_names == NULL &&
              desc.lights == NULL && desc.env.rgb == NULL,
          "refusal left arrays", &diag);
    check(memchr(diag.msg, '\0', sizeof(diag.msg)) != NULL, "unterminated",
          &diag);
    check(strstr(diag.msg, ": ") != NULL && diag.msg[0] != ':',
          "message without a path", &diag);
  }
  ibpt_scene_desc_free(&desc);
  return 0;
}
