/*
 * What a path needs to know about the point it hit: position, geometric
 * and shading normals (both on the primitive's front side), material and
 * light, plus spawning rays off the surface without hitting it again.
 */
#ifndef IBPT_INTEGRATOR_SURFACE_H
#define IBPT_INTEGRATOR_SURFACE_H

#include "../bvh/intersect.h"

typedef struct {
  vec3 p;
  vec3 ng; /* geometric normal, the front side */
  vec3 ns; /* shading normal, turned to ng's hemisphere */
  ibpt_u32 material;
  ibpt_u32 light; /* light index or IBPT_NO_INDEX */
} surface_t;

IBPT_DEVICE surface_t surface_at(const scene_t *sc, ray_t r, const hit_t *hit) {
  surface_t s;
  s.p = v3_madd(r.o, r.d, hit->t);
  if (hit->prim & IBPT_PRIM_SPHERE_BIT) {
    IBPT_GLOBAL const ibpt_sphere_t *sp = &sc->spheres[hit->prim & ~IBPT_PRIM_SPHERE_BIT];
    vec3 n = v3_scale(v3_sub(s.p, v3_gload(sp->center)), 1.0f / sp->radius);
    n = v3_normalize(n);
    s.ng = sp->flip ? v3_neg(n) : n;
    s.ns = s.ng;
    s.material = sp->material;
    s.light = sp->light;
    /* Re-project onto the sphere to cut the intersection error. */
    s.p = v3_madd(v3_gload(sp->center), n, sp->radius);
  } else {
    IBPT_GLOBAL const ibpt_triangle_t *t = &sc->triangles[hit->prim];
    s.ng = v3_normalize(v3_cross(v3_gload(t->e1), v3_gload(t->e2)));
    s.ns = s.ng;
    if (t->normals != IBPT_NO_INDEX) {
      IBPT_GLOBAL const ibpt_tri_normals_t *tn = &sc->normals[t->normals];
      float w = 1.0f - hit->u - hit->v;
      vec3 n = v3_add(v3_scale(v3_gload(tn->n[0]), w),
                      v3_add(v3_scale(v3_gload(tn->n[1]), hit->u),
                             v3_scale(v3_gload(tn->n[2]), hit->v)));
      n = v3_normalize(n);
      if (v3_dot(n, n) > 0.5f) s.ns = v3_dot(n, s.ng) < 0.0f ? v3_neg(n) : n;
    }
    s.material = t->material;
    s.light = t->light;
  }
  return s;
}

/* A ray from p in direction d, lifted off the surface with normal ng to
 * the side d points to. */
IBPT_DEVICE ray_t surface_spawn(const scene_t *sc, vec3 p, vec3 ng, vec3 d) {
  ray_t r;
  r.o = v3_madd(p, ng, v3_dot(d, ng) > 0.0f ? sc->ray_eps : -sc->ray_eps);
  r.d = d;
  return r;
}

/* 1 when nothing blocks the segment from p (normal ng) to q (normal nq). */
IBPT_DEVICE int scene_visible(const scene_t *sc, vec3 p, vec3 ng, vec3 q, vec3 nq) {
  vec3 d = v3_sub(q, p);
  vec3 o = v3_madd(p, ng, v3_dot(d, ng) > 0.0f ? sc->ray_eps : -sc->ray_eps);
  vec3 e = v3_madd(q, nq, v3_dot(d, nq) < 0.0f ? sc->ray_eps : -sc->ray_eps);
  ray_t r;
  r.o = o;
  r.d = v3_sub(e, o);
  hit_t h;
  return !scene_intersect(sc, r, 0.0f, 1.0f, 1, &h);
}

/* 1 when nothing blocks the ray from p (normal ng) in direction w: the
 * way to a light at infinity is free. */
IBPT_DEVICE int scene_unoccluded(const scene_t *sc, vec3 p, vec3 ng, vec3 w) {
  hit_t h;
  return !scene_intersect(sc, surface_spawn(sc, p, ng, w), 0.0f, 3.0e38f, 1, &h);
}

#endif
