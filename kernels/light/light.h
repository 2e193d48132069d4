/*
 * Area lights: choosing a light in proportion to power, sampling a point
 * on it uniformly by area, the density of that choice, and emission.
 * Lights are one-sided Lambertian emitters.
 */
#ifndef IBPT_LIGHT_LIGHT_H
#define IBPT_LIGHT_LIGHT_H

#include "../sample/sampling.h"
#include "../util/scene_view.h"

typedef struct {
  vec3 p;       /* point on the light */
  vec3 n;       /* its emitting normal */
  vec3 le;      /* emitted radiance toward the front */
  float pdf_a;  /* density per unit area, choice of the light included */
  ibpt_u32 light;
} light_sample_t;

/* Index of the light whose CDF interval holds u (binary search). */
IBPT_DEVICE ibpt_u32 light_choose(const scene_t *sc, float u) {
  ibpt_u32 lo = 0, hi = sc->h->num_lights - 1;
  while (lo < hi) {
    ibpt_u32 mid = (lo + hi) >> 1;
    if (u < sc->lights[mid].cdf)
      hi = mid;
    else
      lo = mid + 1;
  }
  return lo;
}

/* Density per unit area of having sampled a point on light `li`. */
IBPT_DEVICE float light_pdf_area(const scene_t *sc, ibpt_u32 li) {
  IBPT_GLOBAL const ibpt_light_t *l = &sc->lights[li];
  return l->area > 0.0f ? l->pdf_select / l->area : 0.0f;
}

/* Samples a light point; returns 0 when the scene has no lights. */
IBPT_DEVICE int light_sample(const scene_t *sc, float u0, float u1, float u2,
                             light_sample_t *ls) {
  if (sc->h->num_lights == 0 || !(sc->h->total_power > 0.0f)) return 0;
  ibpt_u32 li = light_choose(sc, u0);
  IBPT_GLOBAL const ibpt_light_t *l = &sc->lights[li];
  ibpt_u32 prim = l->prim;
  if (prim & IBPT_PRIM_SPHERE_BIT) {
    IBPT_GLOBAL const ibpt_sphere_t *s = &sc->spheres[prim & ~IBPT_PRIM_SPHERE_BIT];
    vec3 dir = sample_uniform_sphere(u1, u2);
    ls->p = v3_madd(v3_gload(s->center), dir, s->radius);
    ls->n = s->flip ? v3_neg(dir) : dir;
  } else {
    IBPT_GLOBAL const ibpt_triangle_t *t = &sc->triangles[prim];
    float b1, b2;
    sample_triangle(u1, u2, &b1, &b2);
    vec3 e1 = v3_gload(t->e1), e2 = v3_gload(t->e2);
    ls->p = v3_add(v3_gload(t->v0), v3_add(v3_scale(e1, b1), v3_scale(e2, b2)));
    ls->n = v3_normalize(v3_cross(e1, e2));
  }
  ls->le = v3_gload(l->emission);
  ls->pdf_a = light_pdf_area(sc, li);
  ls->light = li;
  return ls->pdf_a > 0.0f;
}

/* Radiance leaving a light with normal n in direction w (unit). */
IBPT_DEVICE vec3 light_emission(const scene_t *sc, ibpt_u32 li, vec3 n, vec3 w) {
  if (v3_dot(n, w) <= 0.0f) return v3_splat(0.0f);
  return v3_gload(sc->lights[li].emission);
}

#endif
