/*
 * Lights: choosing one in proportion to power, sampling a connection to
 * it (PT pass) or an emitted ray from it (LT pass), and the densities the
 * MIS needs. Five kinds (IBPT_LIGHT_*):
 *
 *  - area: Lambertian emitters on primitives (a triangle of an emissive
 *    PBR material with its emissive texture, sampled by the texture:
 *    emitter.h), one-sided (the front face) or two-sided
 *    (IBPT_LIGHT_FLAG_TWO_SIDED: both faces, emission density 1/(2 pi));
 *  - point and spot: delta positions with a radiant intensity (a spot's
 *    falls off as Cycles': cos(theta) times Blender's smoothstep blend,
 *    0 beyond its outer cone);
 *  - directional: a delta direction with an irradiance;
 *  - environment: radiance from infinitely far away, constant or an
 *    equirectangular map sampled by luminance * sin(theta).
 *
 * Every light endpoint is described by two densities (mis.h uses them in
 * place of the area light's):
 *  - `pdf`, of the endpoint itself: per unit area for area lights
 *    (choice / area; on a textured emitter choice * P(cell) * n^2 / area,
 *    emitter.h), the choice probability alone for delta positions
 *    and delta directions, and per unit solid angle of the direction for
 *    the environment (choice * p(w));
 *  - `emit`, of the next vertex from the light: per unit projected solid
 *    angle for finite lights (1/pi area, 1/(2 pi) two-sided area, 1/(4 pi) point, 1/(cone solid
 *    angle) spot; a point light's "cosine" is 1), and per unit area of
 *    the disk of the bounding sphere, 1/(pi R^2), for lights at infinity,
 *    whose rays start on that disk, perpendicular to their direction.
 * The geometric factor of the light's segment is cos_l cos / d^2 for
 * finite lights (cos_l = 1 for point and spot) and cos alone at infinity.
 */
#ifndef IBPT_LIGHT_LIGHT_H
#define IBPT_LIGHT_LIGHT_H

#include "../sample/sampling.h"
#include "../util/scene_view.h"
#include "emitter.h"

/* A light endpoint seen from a scene point x (a connection, PT pass) or
 * an emitted ray (LT pass). */
typedef struct {
  vec3 p;      /* finite lights: the point on the light; at infinity: the ray origin on the disk */
  vec3 n;      /* area: emitting normal; others: the direction light leaves in */
  vec3 w;      /* connection: unit direction from x toward the light; emission: the ray direction */
  vec3 le;     /* radiance (area, environment), intensity (point, spot), irradiance (directional) */
  vec3 rad;    /* finite lights: what the point emits whatever the direction (area: its radiance) */
  float pdf;   /* endpoint density (see above) */
  float emit;  /* emission density toward the next vertex (see above) */
  float d2;    /* connection: squared distance, 1 at infinity */
  float cos_l; /* connection: cosine at the light, 1 unless an area light */
  ibpt_u32 light;
  int delta;    /* point, spot, directional: no implicit strategy */
  int infinite; /* directional, environment */
} light_sample_t;

IBPT_DEVICE int light_type_delta(ibpt_u32 t) {
  return t == IBPT_LIGHT_POINT || t == IBPT_LIGHT_SPOT || t == IBPT_LIGHT_DIRECTIONAL;
}

IBPT_DEVICE int light_type_infinite(ibpt_u32 t) {
  return t == IBPT_LIGHT_DIRECTIONAL || t == IBPT_LIGHT_ENV;
}

/* Index of the light whose CDF interval holds u (binary search). */
IBPT_DEVICE ibpt_u32 light_choose(const scene_t *sc, float u) {
  ibpt_u32 lo = 0, hi = sc->h->num_lights - 1;
  while (lo < hi) {
    ibpt_u32 mid = (lo + hi) >> 1;
    if (u < scene_lights(sc)[mid].cdf)
      hi = mid;
    else
      lo = mid + 1;
  }
  return lo;
}

/* Density per unit area of having sampled the point of area light `li`
 * at barycentrics (b1, b2) (triangles; a sphere's is uniform). */
IBPT_DEVICE float light_pdf_area(const scene_t *sc, ibpt_u32 li, float b1, float b2) {
  IBPT_GLOBAL const ibpt_light_t *l = &scene_lights(sc)[li];
  if (!(l->area > 0.0f)) return 0.0f;
  float p = l->pdf_select / l->area;
  if (l->cells < 2u) return p;
  ibpt_u32 n = l->cells, c = emitter_cell(n, b1, b2);
  IBPT_GLOBAL const float *cdf = scene_light_dist(sc) + l->dist;
  return p * (cdf[c + 1u] - cdf[c]) * (float)(n * n);
}

/* Radiance of area light `li` at barycentrics (b1, b2), any direction
 * in front of it. */
IBPT_DEVICE vec3 light_area_radiance(const scene_t *sc, ibpt_u32 li, float b1, float b2) {
  IBPT_GLOBAL const ibpt_light_t *l = &scene_lights(sc)[li];
  vec3 e = v3_gload(l->emission);
  return l->cells ? v3_mul(e, emitter_tex(sc, l->prim, b1, b2)) : e;
}

/* The cosine at area light `li` (normal n) of direction w leaving it: the
 * signed one for a one-sided light (<= 0 behind it: nothing leaves),
 * |cos| for a two-sided one. */
IBPT_DEVICE float light_area_cos(const scene_t *sc, ibpt_u32 li, vec3 n, vec3 w) {
  float c = v3_dot(n, w);
  return (scene_lights(sc)[li].flags & IBPT_LIGHT_FLAG_TWO_SIDED) ? ibpt_fabs(c) : c;
}

/* Emission density per unit projected solid angle of area light `li`:
 * (cos / pi) / cos one-sided, half of it on each face two-sided. */
IBPT_DEVICE float light_area_emit_pdf(const scene_t *sc, ibpt_u32 li) {
  return (scene_lights(sc)[li].flags & IBPT_LIGHT_FLAG_TWO_SIDED) ? 0.5f * IBPT_INV_PI : IBPT_INV_PI;
}

/* Emission density per unit disk area of a light at infinity. */
IBPT_DEVICE float light_disk_pdf(const scene_t *sc) {
  float r = sc->h->bound_radius;
  return 1.0f / (IBPT_PI * r * r);
}

/* ---- Environment ---- */

/* Index of the interval of an (n+1)-float CDF holding u, clamped. */
IBPT_DEVICE ibpt_u32 env_cdf_find(IBPT_GLOBAL const float *cdf, ibpt_u32 n, float u) {
  ibpt_u32 lo = 0, hi = n - 1;
  while (lo < hi) {
    ibpt_u32 mid = (lo + hi) >> 1;
    if (u < cdf[mid + 1])
      hi = mid;
    else
      lo = mid + 1;
  }
  return lo;
}

/*
 * Map coordinates of a world direction (unit): the rotation about +y is
 * undone, then u = 1/2 + atan2(z, x) / (2 pi), v = acos(y) / pi (v = 0
 * is the top row, +y; u = 1/2 the centre column, +x; u = 1/4 is -z).
 * This is Blender's equirectangular mapping once its z-up world is seen
 * y-up as glTF does (x, y, z) = (x_b, z_b, -y_b).
 */
IBPT_DEVICE void env_dir_to_uv(IBPT_GLOBAL const ibpt_env_t *e, vec3 w, float *u, float *v) {
  float x = e->cos_rot * w.x - e->sin_rot * w.z;
  float z = e->sin_rot * w.x + e->cos_rot * w.z;
  float y = ibpt_fmin(1.0f, ibpt_fmax(-1.0f, w.y));
  *u = 0.5f + ibpt_atan2(z, x) * (0.5f * IBPT_INV_PI);
  *v = ibpt_acos(y) * IBPT_INV_PI;
}

/* The world direction of map coordinates (u, v); the inverse of the
 * above. */
IBPT_DEVICE vec3 env_uv_to_dir(IBPT_GLOBAL const ibpt_env_t *e, float u, float v) {
  float theta = IBPT_PI * v, phi = 2.0f * IBPT_PI * (u - 0.5f);
  float st = ibpt_sin(theta);
  float x = st * ibpt_cos(phi), y = ibpt_cos(theta), z = st * ibpt_sin(phi);
  return v3(e->cos_rot * x + e->sin_rot * z, y, -e->sin_rot * x + e->cos_rot * z);
}

/* The texel holding (u, v), clamped into the map. */
IBPT_DEVICE void env_texel(IBPT_GLOBAL const ibpt_env_t *e, float u, float v, ibpt_u32 *i,
                           ibpt_u32 *j) {
  float fi = u * (float)e->width, fj = v * (float)e->height;
  *i = fi <= 0.0f ? 0u : (fi >= (float)(e->width - 1) ? e->width - 1 : (ibpt_u32)fi);
  *j = fj <= 0.0f ? 0u : (fj >= (float)(e->height - 1) ? e->height - 1 : (ibpt_u32)fj);
}

/* Density per unit (u, v) of texel (i, j) under the 2D distribution. */
IBPT_DEVICE float env_texel_pdf(const scene_t *sc, ibpt_u32 i, ibpt_u32 j) {
  IBPT_GLOBAL const ibpt_env_t *e = &sc->h->env;
  ibpt_u32 w = e->width, h = e->height;
  IBPT_GLOBAL const float *marg = scene_env_data(sc) + (ibpt_u32)(w * h * 3u);
  IBPT_GLOBAL const float *cond = marg + h + 1u + j * (w + 1u);
  return (marg[j + 1] - marg[j]) * (float)h * (cond[i + 1] - cond[i]) * (float)w;
}

/* Radiance arriving from direction w (unit, pointing away from the
 * scene). */
IBPT_DEVICE vec3 env_radiance(const scene_t *sc, vec3 w) {
  IBPT_GLOBAL const ibpt_env_t *e = &sc->h->env;
  vec3 s = v3_gload(e->radiance);
  if (e->type != IBPT_ENV_MAP) return e->type == IBPT_ENV_CONSTANT ? s : v3_splat(0.0f);
  float u, v;
  ibpt_u32 i, j;
  env_dir_to_uv(e, w, &u, &v);
  env_texel(e, u, v, &i, &j);
  return v3_mul(s, v3_gload(scene_env_data(sc) + 3u * (j * e->width + i)));
}

/* Solid-angle density of sampling direction w, the light's choice left
 * out. */
IBPT_DEVICE float env_pdf(const scene_t *sc, vec3 w) {
  IBPT_GLOBAL const ibpt_env_t *e = &sc->h->env;
  if (e->type != IBPT_ENV_MAP) return 0.25f * IBPT_INV_PI;
  float u, v;
  ibpt_u32 i, j;
  env_dir_to_uv(e, w, &u, &v);
  env_texel(e, u, v, &i, &j);
  float st = ibpt_sin(IBPT_PI * v);
  return st > 0.0f ? env_texel_pdf(sc, i, j) / (2.0f * IBPT_PI * IBPT_PI * st) : 0.0f;
}

/* Samples a direction toward the environment; returns its solid-angle
 * density (0: nothing sampled). */
IBPT_DEVICE float env_sample(const scene_t *sc, float u1, float u2, vec3 *w) {
  IBPT_GLOBAL const ibpt_env_t *e = &sc->h->env;
  if (e->type != IBPT_ENV_MAP) {
    *w = sample_uniform_sphere(u1, u2);
    return 0.25f * IBPT_INV_PI;
  }
  ibpt_u32 wd = e->width, h = e->height;
  IBPT_GLOBAL const float *marg = scene_env_data(sc) + (ibpt_u32)(wd * h * 3u);
  ibpt_u32 j = env_cdf_find(marg, h, u1);
  float dm = marg[j + 1] - marg[j];
  float fv = dm > 0.0f ? ibpt_fmin(1.0f, ibpt_fmax(0.0f, (u1 - marg[j]) / dm)) : 0.5f;
  IBPT_GLOBAL const float *cond = marg + h + 1u + j * (wd + 1u);
  ibpt_u32 i = env_cdf_find(cond, wd, u2);
  float dc = cond[i + 1] - cond[i];
  float fu = dc > 0.0f ? ibpt_fmin(1.0f, ibpt_fmax(0.0f, (u2 - cond[i]) / dc)) : 0.5f;
  float u = ((float)i + fu) / (float)wd, v = ((float)j + fv) / (float)h;
  *w = env_uv_to_dir(e, u, v);
  /* The density of the texel the direction falls in, as env_pdf() finds
   * it, so that both passes agree on it. */
  return env_pdf(sc, *w);
}

/* ---- Punctual lights ---- */

/* A spot's falloff for a direction w leaving it (unit), as Cycles 3.4
 * has it: 0 outside the outer cone, else cos(theta) (the angle from the
 * axis) times a smoothstep over cos_blend in cosine inside its edge. */
IBPT_DEVICE float spot_falloff(IBPT_GLOBAL const ibpt_light_t *l, vec3 w) {
  float ct = v3_dot(w, v3_gload(l->dir));
  float t = ct - l->cos_outer;
  if (!(t > 0.0f)) return 0.0f;
  if (t >= l->cos_blend) return ct;
  float x = t / l->cos_blend;
  return ct * x * x * (3.0f - 2.0f * x);
}

/*
 * What finite light `li` emits from its point (normal n for area lights,
 * `e` what the point emits: light_sample_t.rad) in direction w (unit,
 * leaving the light): radiance or intensity, the emission density
 * `*emit` of that direction and the cosine `*cos_l` at the light (1 for
 * point and spot).
 */
IBPT_DEVICE vec3 light_eval_finite(const scene_t *sc, ibpt_u32 li, vec3 n, vec3 e, vec3 w,
                                   float *emit, float *cos_l) {
  IBPT_GLOBAL const ibpt_light_t *l = &scene_lights(sc)[li];
  if (l->type == IBPT_LIGHT_AREA) {
    *cos_l = light_area_cos(sc, li, n, w);
    *emit = light_area_emit_pdf(sc, li);
    return *cos_l > 0.0f ? e : v3_splat(0.0f);
  }
  *cos_l = 1.0f;
  if (l->type == IBPT_LIGHT_POINT) {
    *emit = 0.25f * IBPT_INV_PI;
    return e;
  }
  float f = spot_falloff(l, w);
  *emit = f > 0.0f ? 1.0f / (2.0f * IBPT_PI * (1.0f - l->cos_outer)) : 0.0f;
  return v3_scale(e, f);
}

/* Radiance leaving area light `li` at barycentrics (b1, b2) (a hit's u
 * and v), normal n, in direction w (unit): 0 behind a one-sided light. */
IBPT_DEVICE vec3 light_emission(const scene_t *sc, ibpt_u32 li, vec3 n, vec3 w, float b1,
                                float b2) {
  if (light_area_cos(sc, li, n, w) <= 0.0f) return v3_splat(0.0f);
  return light_area_radiance(sc, li, b1, b2);
}

/*
 * A point on light li's primitive and its normal, its radiance in *rad
 * and its density per unit area in *pdf: uniform by area on spheres and
 * untextured triangles, by the cells' CDF (emitter.h) on textured ones,
 * the remainder of u1 within the chosen cell's interval placing the
 * point inside it.
 */
IBPT_DEVICE void light_area_point(const scene_t *sc, ibpt_u32 li, float u1, float u2, vec3 *p,
                                  vec3 *n, vec3 *rad, float *pdf) {
  IBPT_GLOBAL const ibpt_light_t *l = &scene_lights(sc)[li];
  ibpt_u32 prim = l->prim;
  if (prim & IBPT_PRIM_SPHERE_BIT) {
    IBPT_GLOBAL const ibpt_sphere_t *s = &scene_spheres(sc)[prim & ~IBPT_PRIM_SPHERE_BIT];
    vec3 dir = sample_uniform_sphere(u1, u2);
    *p = v3_madd(v3_gload(s->center), dir, s->radius);
    *n = s->flip ? v3_neg(dir) : dir;
    *rad = v3_gload(l->emission);
    *pdf = light_pdf_area(sc, li, 0.0f, 0.0f);
  } else {
    IBPT_GLOBAL const ibpt_triangle_t *t = &scene_triangles(sc)[prim];
    float b1, b2;
    if (l->cells >= 2u) {
      ibpt_u32 nc = l->cells * l->cells;
      IBPT_GLOBAL const float *cdf = scene_light_dist(sc) + l->dist;
      ibpt_u32 c = env_cdf_find(cdf, nc, u1);
      float dc = cdf[c + 1u] - cdf[c];
      float r = dc > 0.0f ? ibpt_fmin(0.99999994f, ibpt_fmax(0.0f, (u1 - cdf[c]) / dc)) : 0.5f;
      float s1, s2;
      sample_triangle(r, u2, &s1, &s2);
      emitter_cell_point(l->cells, c, s1, s2, &b1, &b2);
    } else {
      sample_triangle(u1, u2, &b1, &b2);
    }
    vec3 e1 = v3_gload(t->e1), e2 = v3_gload(t->e2);
    *p = v3_add(v3_gload(t->v0), v3_add(v3_scale(e1, b1), v3_scale(e2, b2)));
    *n = v3_normalize(v3_cross(e1, e2));
    *rad = light_area_radiance(sc, li, b1, b2);
    /* The density of the cell the point falls in, as a hit there finds
     * it, so that both passes agree on it. */
    *pdf = light_pdf_area(sc, li, b1, b2);
  }
}

/* The endpoint density of the environment for direction w. */
IBPT_DEVICE float light_env_pdf(const scene_t *sc, vec3 w) {
  return scene_lights(sc)[sc->h->env.light].pdf_select * env_pdf(sc, w);
}

/* Chooses a light from u0 and fills the sample's light, delta and
 * infinite fields; NULL when the scene has no lights. */
IBPT_DEVICE IBPT_GLOBAL const ibpt_light_t *light_pick(const scene_t *sc, float u0,
                                                       light_sample_t *ls) {
  if (sc->h->num_lights == 0 || !(sc->h->total_power > 0.0f)) return 0;
  ls->light = light_choose(sc, u0);
  IBPT_GLOBAL const ibpt_light_t *l = &scene_lights(sc)[ls->light];
  ls->delta = light_type_delta(l->type);
  ls->infinite = light_type_infinite(l->type);
  ls->d2 = 1.0f;
  ls->cos_l = 1.0f;
  return l;
}

/* For a light at infinity: the direction toward it (sampled from (u1,
 * u2) for the environment), what arrives from there and the endpoint
 * density. */
IBPT_DEVICE vec3 light_infinite_dir(const scene_t *sc, IBPT_GLOBAL const ibpt_light_t *l,
                                    float u1, float u2, light_sample_t *ls) {
  vec3 w;
  if (l->type == IBPT_LIGHT_DIRECTIONAL) {
    w = v3_neg(v3_gload(l->dir));
    ls->le = v3_gload(l->emission);
    ls->pdf = l->pdf_select;
  } else {
    float pw = env_sample(sc, u1, u2, &w);
    ls->le = env_radiance(sc, w);
    ls->pdf = l->pdf_select * pw;
  }
  ls->emit = light_disk_pdf(sc);
  return w;
}

/*
 * Samples a connection from scene point x to a light (PT pass). Fills
 * everything in *ls for the direction toward the light; returns 0 when
 * nothing was sampled (no lights, zero density, x at the light).
 */
IBPT_DEVICE int light_sample(const scene_t *sc, vec3 x, float u0, float u1, float u2,
                             light_sample_t *ls) {
  IBPT_GLOBAL const ibpt_light_t *l = light_pick(sc, u0, ls);
  if (!l) return 0;
  ibpt_u32 li = ls->light;
  if (ls->infinite) {
    ls->w = light_infinite_dir(sc, l, u1, u2, ls);
    ls->n = v3_neg(ls->w);
    ls->p = v3_madd(x, ls->w, 2.0f * sc->h->bound_radius);
    return ls->pdf > 0.0f;
  }
  if (l->type == IBPT_LIGHT_AREA) {
    light_area_point(sc, li, u1, u2, &ls->p, &ls->n, &ls->rad, &ls->pdf);
  } else {
    ls->p = v3_gload(l->pos);
    ls->pdf = l->pdf_select;
    ls->rad = v3_gload(l->emission);
    ls->n = v3(0.0f, 0.0f, 0.0f); /* set below, from w (said here for -O3's flow analysis) */
  }
  vec3 d = v3_sub(ls->p, x);
  ls->d2 = v3_dot(d, d);
  if (!(ls->d2 > 0.0f)) return 0;
  ls->w = v3_scale(d, 1.0f / ibpt_sqrt(ls->d2));
  if (l->type != IBPT_LIGHT_AREA) ls->n = v3_neg(ls->w);
  ls->le = light_eval_finite(sc, li, ls->n, ls->rad, v3_neg(ls->w), &ls->emit, &ls->cos_l);
  return ls->pdf > 0.0f && ls->cos_l > 0.0f;
}

/*
 * Samples an emitted ray (LT pass) from (u0 .. u4): origin ls->p,
 * direction ls->w, ls->n the normal to lift the origin along (area) or
 * the direction itself, ls->le what leaves along it, and both densities.
 * Returns 0 when nothing was sampled.
 */
IBPT_DEVICE int light_sample_emit(const scene_t *sc, float u0, float u1, float u2, float u3,
                                  float u4, light_sample_t *ls) {
  IBPT_GLOBAL const ibpt_light_t *l = light_pick(sc, u0, ls);
  if (!l) return 0;
  ibpt_u32 li = ls->light;
  if (ls->infinite) {
    /* A direction w0 toward the light, then a ray along -w0 from the disk
     * of radius R facing it, centred R from the bounding sphere's centre. */
    vec3 w0 = light_infinite_dir(sc, l, u1, u2, ls);
    float r = sc->h->bound_radius;
    frame_t f = frame_from_normal(w0);
    vec3 dk = sample_disk_concentric(u3, u4);
    vec3 c = v3_madd(v3_gload(sc->h->bound_center), w0, r);
    ls->p = v3_add(c, v3_add(v3_scale(f.t, dk.x * r), v3_scale(f.b, dk.y * r)));
    ls->w = v3_neg(w0);
    ls->n = ls->w;
    return ls->pdf > 0.0f;
  }
  if (l->type == IBPT_LIGHT_AREA) {
    light_area_point(sc, li, u1, u2, &ls->p, &ls->n, &ls->rad, &ls->pdf);
    /* Two-sided: a face with probability 1/2 (u3 halved and stretched),
     * then cosine-weighted about it; ls->n stays the geometric normal
     * (rays are lifted to the side they leave on). */
    vec3 side = ls->n;
    if (l->flags & IBPT_LIGHT_FLAG_TWO_SIDED) {
      int back = u3 >= 0.5f;
      u3 = ibpt_fmin(0.99999994f, back ? 2.0f * u3 - 1.0f : 2.0f * u3);
      if (back) side = v3_neg(side);
    }
    frame_t lf = frame_from_normal(side);
    ls->w = frame_to_world(lf, sample_cosine_hemisphere(u3, u4));
  } else {
    ls->p = v3_gload(l->pos);
    ls->pdf = l->pdf_select;
    ls->rad = v3_gload(l->emission);
    vec3 d = sample_uniform_sphere(u3, u4);
    if (l->type == IBPT_LIGHT_SPOT) {
      /* Uniform within the outer cone about the axis. */
      float z = 1.0f - u3 * (1.0f - l->cos_outer);
      float sr = ibpt_sqrt(ibpt_fmax(0.0f, 1.0f - z * z)), phi = 2.0f * IBPT_PI * u4;
      frame_t af = frame_from_normal(v3_gload(l->dir));
      d = frame_to_world(af, v3(sr * ibpt_cos(phi), sr * ibpt_sin(phi), z));
    }
    ls->w = d;
    ls->n = d;
  }
  float cos_l;
  ls->le = light_eval_finite(sc, li, ls->n, ls->rad, ls->w, &ls->emit, &cos_l);
  return ls->pdf > 0.0f && ls->emit > 0.0f && cos_l > 0.0f;
}

#endif
