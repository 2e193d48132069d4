/*
 * What a path needs to know about the point it hit: position, geometric
 * and shading normals (both on the primitive's front side), material and
 * light, plus spawning rays off the surface without hitting it again.
 */
#ifndef IBPT_INTEGRATOR_SURFACE_H
#define IBPT_INTEGRATOR_SURFACE_H

#include "../bsdf/bsdf.h"
#include "../bvh/intersect.h"
#include "../texture/texture.h"

typedef struct {
  vec3 p;
  vec3 ng; /* geometric normal, the front side */
  vec3 ns; /* shading normal, turned to ng's hemisphere */
  ibpt_u32 material;
  ibpt_u32 light; /* light index or IBPT_NO_INDEX */
  ibpt_material_t mat; /* the material here, PBR textures resolved */
} surface_t;

/* A unit vector orthogonal to n, from t (Gram-Schmidt), or any. */
IBPT_DEVICE vec3 surface_ortho(vec3 t, vec3 n) {
  vec3 o = v3_sub(t, v3_scale(n, v3_dot(n, t)));
  float l2 = v3_dot(o, o);
  return l2 > 1e-12f ? v3_scale(o, 1.0f / ibpt_sqrt(l2)) : frame_from_normal(n).t;
}

/*
 * Resolves a PBR material at a triangle point: base colour, metallic,
 * roughness (as GGX alpha = roughness^2, floored at BSDF_MIN_ROUGHNESS
 * when a diffuse part exists) and transmission times their textures, and
 * the normal map applied to `s->ns` in the tangent frame (the vertex
 * tangents, or the frame the UVs induce). The adjoint correction of
 * shading normals in the LT pass then covers normal maps too.
 */
IBPT_DEVICE void surface_resolve_pbr(const scene_t *sc, IBPT_GLOBAL const ibpt_triangle_t *t,
                                     const hit_t *hit, surface_t *s) {
  IBPT_GLOBAL const ibpt_pbr_t *p = &scene_pbr(sc)[s->mat.pbr];
  IBPT_GLOBAL const ibpt_tri_uv_t *uvr = tex_tri_uv(sc, t);
  float u, v, a;
  tex_uv_at(uvr, hit->u, hit->v, &u, &v);
  vec3 base = v3_mul(v3_gload(p->base_color), tex_lookup(sc, &p->tex[IBPT_TEXSLOT_BASE], u, v, &a));
  vec3 mr = tex_lookup(sc, &p->tex[IBPT_TEXSLOT_MR], u, v, &a);
  vec3 tr = tex_lookup(sc, &p->tex[IBPT_TEXSLOT_TRANSMISSION], u, v, &a);
  float metal = ibpt_clamp(p->metallic * mr.z, 0.0f, 1.0f);
  float rough = ibpt_clamp(p->roughness * mr.y, 0.0f, 1.0f);
  float trans = ibpt_clamp(p->transmission * tr.x, 0.0f, 1.0f);
  float alpha = rough * rough;
  if ((1.0f - metal) * (1.0f - trans) > 0.0f) alpha = ibpt_fmax(alpha, BSDF_MIN_ROUGHNESS);
  s->mat.reflectance[0] = ibpt_clamp(base.x, 0.0f, 1.0f);
  s->mat.reflectance[1] = ibpt_clamp(base.y, 0.0f, 1.0f);
  s->mat.reflectance[2] = ibpt_clamp(base.z, 0.0f, 1.0f);
  s->mat.metallic = metal;
  s->mat.roughness = alpha;
  s->mat.transmission = trans;
  s->mat.ior = p->ior;
  s->mat.flags = p->double_sided ? 0u : IBPT_PBR_ONE_SIDED;
  IBPT_GLOBAL const ibpt_texref_t *nr = &p->tex[IBPT_TEXSLOT_NORMAL];
  if (nr->texture == IBPT_NO_INDEX || !uvr) return;
  vec3 tn = tex_lookup(sc, nr, u, v, &a);
  tn = v3(p->normal_scale * (2.0f * tn.x - 1.0f), p->normal_scale * (2.0f * tn.y - 1.0f),
          2.0f * tn.z - 1.0f);
  vec3 n = s->ns, tg, bt;
  if (uvr->has_tangents) {
    float w = 1.0f - hit->u - hit->v;
    vec3 t3 = v3_add(v3_scale(v3_gload(uvr->tangent[0]), w),
                     v3_add(v3_scale(v3_gload(uvr->tangent[1]), hit->u),
                            v3_scale(v3_gload(uvr->tangent[2]), hit->v)));
    tg = surface_ortho(t3, n);
    bt = v3_scale(v3_cross(n, tg), uvr->tangent[0][3]);
  } else {
    /* dp/du and dp/dv of the triangle from its UVs. */
    float du1 = uvr->uv[1][0] - uvr->uv[0][0], dv1 = uvr->uv[1][1] - uvr->uv[0][1];
    float du2 = uvr->uv[2][0] - uvr->uv[0][0], dv2 = uvr->uv[2][1] - uvr->uv[0][1];
    float det = du1 * dv2 - du2 * dv1;
    vec3 e1 = v3_gload(t->e1), e2 = v3_gload(t->e2);
    vec3 dpdu = det != 0.0f ? v3_scale(v3_sub(v3_scale(e1, dv2), v3_scale(e2, dv1)), 1.0f / det)
                            : frame_from_normal(n).t;
    vec3 dpdv = det != 0.0f ? v3_scale(v3_sub(v3_scale(e2, du1), v3_scale(e1, du2)), 1.0f / det)
                            : frame_from_normal(n).b;
    /* glTF's v grows down the image and a normal map's +Y (green) points
     * up it (the exporters' bitangent, cross(n, t) w for unmirrored UVs):
     * the bitangent is the one of -dp/dv's side, mirrored UVs included. */
    tg = surface_ortho(dpdu, n);
    bt = v3_scale(v3_cross(n, tg), v3_dot(v3_cross(n, tg), dpdv) > 0.0f ? -1.0f : 1.0f);
  }
  vec3 m = v3_normalize(v3_add(v3_add(v3_scale(tg, tn.x), v3_scale(bt, tn.y)), v3_scale(n, tn.z)));
  if (ibpt_isfinite(m.x + m.y + m.z) && v3_dot(m, m) > 0.5f)
    s->ns = v3_dot(m, s->ng) < 0.0f ? v3_neg(m) : m;
}

IBPT_DEVICE surface_t surface_at(const scene_t *sc, ray_t r, const hit_t *hit) {
  surface_t s;
  s.p = v3_madd(r.o, r.d, hit->t);
  if (hit->prim & IBPT_PRIM_SPHERE_BIT) {
    IBPT_GLOBAL const ibpt_sphere_t *sp = &scene_spheres(sc)[hit->prim & ~IBPT_PRIM_SPHERE_BIT];
    vec3 n = v3_scale(v3_sub(s.p, v3_gload(sp->center)), 1.0f / sp->radius);
    n = v3_normalize(n);
    s.ng = sp->flip ? v3_neg(n) : n;
    s.ns = s.ng;
    s.material = sp->material;
    s.light = sp->light;
    s.mat = scene_materials(sc)[s.material];
    /* Re-project onto the sphere to cut the intersection error. */
    s.p = v3_madd(v3_gload(sp->center), n, sp->radius);
  } else {
    IBPT_GLOBAL const ibpt_triangle_t *t = &scene_triangles(sc)[hit->prim];
    s.ng = v3_normalize(v3_cross(v3_gload(t->e1), v3_gload(t->e2)));
    s.ns = s.ng;
    if (t->normals != IBPT_NO_INDEX) {
      IBPT_GLOBAL const ibpt_tri_normals_t *tn = &scene_normals(sc)[t->normals];
      float w = 1.0f - hit->u - hit->v;
      vec3 n = v3_add(v3_scale(v3_gload(tn->n[0]), w),
                      v3_add(v3_scale(v3_gload(tn->n[1]), hit->u),
                             v3_scale(v3_gload(tn->n[2]), hit->v)));
      n = v3_normalize(n);
      if (v3_dot(n, n) > 0.5f) s.ns = v3_dot(n, s.ng) < 0.0f ? v3_neg(n) : n;
    }
    s.material = t->material;
    s.light = t->light;
    s.mat = scene_materials(sc)[s.material];
    if (s.mat.type == IBPT_MAT_PBR) surface_resolve_pbr(sc, t, hit, &s);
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
