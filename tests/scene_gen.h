/*
 * Test helper: random scenes built directly as descriptions (no JSON), for
 * the BVH and kernel tests.
 */
#ifndef IBPT_TEST_SCENE_GEN_H
#define IBPT_TEST_SCENE_GEN_H

#include <stdint.h>
#include <string.h>

#include "bvh/intersect.h"
#include "ibpt/scene.h"

static inline uint64_t gen_next(uint64_t *s) {
  uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

static inline float gen_float(uint64_t *s) { return (float)(gen_next(s) >> 40) / 16777216.0f; }

/*
 * Fills `d` with `nt` random small triangles and `ns` random spheres in
 * [-1, 1]^3, one diffuse material, a pinhole camera looking at the origin
 * and a 16x16 film. Free with ibpt_scene_desc_free().
 */
static inline int gen_random_scene(ibpt_scene_desc_t *d, uint32_t nt, uint32_t ns, uint64_t seed) {
  memset(d, 0, sizeof(*d));
  d->width = d->height = 16;
  d->max_depth = 8;
  d->rr_depth = 4;
  float cam[9] = {0, 0, 5, 0, 0, 0, 0, 1, 0};
  memcpy(d->camera.origin, cam, sizeof(float) * 3);
  memcpy(d->camera.target, cam + 3, sizeof(float) * 3);
  memcpy(d->camera.up, cam + 6, sizeof(float) * 3);
  d->camera.fov_y_degrees = 40;
  d->camera.focus_distance = 5;
  d->materials = calloc(1, sizeof(*d->materials));
  d->material_names = calloc(1, sizeof(*d->material_names));
  if (!d->materials || !d->material_names) return -1;
  d->num_materials = 1;
  d->materials[0].type = IBPT_MAT_DIFFUSE;
  d->materials[0].reflectance[0] = d->materials[0].reflectance[1] =
      d->materials[0].reflectance[2] = 0.5f;
  uint64_t s = seed;
  for (uint32_t i = 0; i < nt; i++) {
    ibpt_desc_triangle_t t;
    memset(&t, 0, sizeof(t));
    float c[3], size = 0.02f + 0.2f * gen_float(&s);
    for (int a = 0; a < 3; a++) c[a] = 2 * gen_float(&s) - 1;
    for (int v = 0; v < 3; v++)
      for (int a = 0; a < 3; a++) t.v[v][a] = c[a] + size * (2 * gen_float(&s) - 1);
    if (ibpt_scene_desc_add_triangle(d, &t) != 0) return -1;
  }
  for (uint32_t i = 0; i < ns; i++) {
    ibpt_desc_sphere_t sp;
    memset(&sp, 0, sizeof(sp));
    for (int a = 0; a < 3; a++) sp.center[a] = 2 * gen_float(&s) - 1;
    sp.radius = 0.02f + 0.15f * gen_float(&s);
    if (ibpt_scene_desc_add_sphere(d, &sp) != 0) return -1;
  }
  return 0;
}

/* The closest hit before tmax over every primitive of the scene, without
 * the BVH: the reference for traversal tests. */
static inline int gen_brute_force(const scene_t *sc, ray_t r, float tmax, float *t_out, uint32_t *prim) {
  float t = tmax, bu, bv;
  uint32_t best = IBPT_NO_INDEX;
  for (uint32_t i = 0; i < sc->h->num_triangles; i++)
    if (intersect_triangle(&scene_triangles(sc)[i], r, 0.0f, &t, &bu, &bv)) best = i;
  for (uint32_t i = 0; i < sc->h->num_spheres; i++)
    if (intersect_sphere(&scene_spheres(sc)[i], r, 0.0f, &t)) best = i | IBPT_PRIM_SPHERE_BIT;
  *t_out = t;
  *prim = best;
  return best != IBPT_NO_INDEX;
}

#endif
