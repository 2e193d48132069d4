/*
 * Texture lookups of PBR materials: a triangle's UVs at a hit, the
 * KHR_texture_transform, wrap modes, bilinear filtering and the decoding
 * of every texel format (8-bit sRGB or linear, half float, RGBE). All
 * indices were checked by the blob validation; coordinates are reduced to
 * one period before they become integers, so no UV (however large) makes
 * a texel index leave its texture.
 */
#ifndef IBPT_TEXTURE_TEXTURE_H
#define IBPT_TEXTURE_TEXTURE_H

#include "../util/math.h"
#include "../util/scene_view.h"
#ifndef IBPT_KERNEL_CODE
#include <string.h>
#endif

/* Bits to float, both sides. */
IBPT_DEVICE float tex_bits_float(ibpt_u32 b) {
#ifdef IBPT_KERNEL_CODE
  return as_float(b);
#else
  float f;
  memcpy(&f, &b, sizeof(f));
  return f;
#endif
}

/* IEEE half to float (denormals, infinities and NaN included). */
IBPT_DEVICE float tex_half(ibpt_u32 h) {
  ibpt_u32 sign = (h & 0x8000u) << 16, e = (h >> 10) & 0x1fu, m = h & 0x3ffu;
  float v;
  if (e == 0) v = (float)m * (1.0f / 16777216.0f); /* m * 2^-24 */
  else if (e == 31) v = tex_bits_float(0x7f800000u | (m << 13));
  else v = tex_bits_float(((e + 112u) << 23) | (m << 13));
  return sign ? -v : v;
}

/* The sRGB transfer curve, decoded (IEC 61966-2-1). */
IBPT_DEVICE float tex_srgb(float c) {
  return c <= 0.04045f ? c * (1.0f / 12.92f) : ibpt_pow((c + 0.055f) * (1.0f / 1.055f), 2.4f);
}

/* Texel (x, y) of texture `t` as linear RGB; alpha in `*a`. */
IBPT_DEVICE vec3 tex_texel(const scene_t *sc, IBPT_GLOBAL const ibpt_texture_t *t, ibpt_u32 x,
                           ibpt_u32 y, float *a) {
  ibpt_u32 i = y * t->width + x;
  IBPT_GLOBAL const ibpt_u32 *w = (IBPT_GLOBAL const ibpt_u32 *)(sc->texels + t->offset);
  if (t->format == IBPT_TEX_RGBA16F) {
    ibpt_u32 lo = w[2 * i], hi = w[2 * i + 1];
    *a = tex_half(hi >> 16);
    return v3(tex_half(lo & 0xffffu), tex_half(lo >> 16), tex_half(hi & 0xffffu));
  }
  ibpt_u32 p = w[i];
  float r = (float)(p & 0xffu), g = (float)((p >> 8) & 0xffu), b = (float)((p >> 16) & 0xffu);
  ibpt_u32 e = p >> 24;
  if (t->format == IBPT_TEX_RGBE) {
    *a = 1.0f;
    /* R * 2^(e - 136): the exponent field is biased by 128, the mantissas are 8 bits. */
    float f = e == 0 ? 0.0f : tex_bits_float(((e > 9u ? e - 9u : 0u)) << 23);
    return v3(r * f, g * f, b * f);
  }
  const float k = 1.0f / 255.0f;
  *a = (float)e * k;
  vec3 c = v3(r * k, g * k, b * k);
  if (t->format == IBPT_TEX_RGBA8_SRGB) c = v3(tex_srgb(c.x), tex_srgb(c.y), tex_srgb(c.z));
  return c;
}

/* One coordinate reduced by the wrap mode to about [0, 1] (clamp to a
 * little beyond, which the texel clamp then handles). */
IBPT_DEVICE float tex_wrap_coord(float u, ibpt_u32 mode) {
  if (mode == IBPT_WRAP_CLAMP) return ibpt_clamp(u, -1.0f, 2.0f);
  if (mode == IBPT_WRAP_MIRROR) {
    float m = u - 2.0f * ibpt_floor(0.5f * u); /* [0, 2) */
    return m;
  }
  return u - ibpt_floor(u);
}

/* Texel index `i` (any integer within a few periods) wrapped into [0, n). */
IBPT_DEVICE ibpt_u32 tex_wrap_index(int i, ibpt_u32 n, ibpt_u32 mode) {
  int ni = (int)n;
  if (mode == IBPT_WRAP_CLAMP) return (ibpt_u32)(i < 0 ? 0 : (i >= ni ? ni - 1 : i));
  if (mode == IBPT_WRAP_MIRROR) {
    int m = ((i % (2 * ni)) + 2 * ni) % (2 * ni);
    return (ibpt_u32)(m < ni ? m : 2 * ni - 1 - m);
  }
  return (ibpt_u32)(((i % ni) + ni) % ni);
}

/*
 * The bilinear lookup of reference `r` at texture coordinates (u, v):
 * linear RGB, alpha in `*a`. A reference without a texture gives white.
 */
IBPT_DEVICE vec3 tex_lookup(const scene_t *sc, IBPT_GLOBAL const ibpt_texref_t *r, float u, float v,
                            float *a) {
  *a = 1.0f;
  if (r->texture == IBPT_NO_INDEX) return v3_splat(1.0f);
  IBPT_GLOBAL const ibpt_texture_t *t = &sc->textures[r->texture];
  float tu = r->m[0] * u + r->m[1] * v + r->m[2];
  float tv = r->m[3] * u + r->m[4] * v + r->m[5];
  if (!ibpt_isfinite(tu)) tu = 0.0f;
  if (!ibpt_isfinite(tv)) tv = 0.0f;
  /* Texel centres at (i + 0.5) / width; glTF's v grows down the image. */
  float x = tex_wrap_coord(tu, r->wrap_s) * (float)t->width - 0.5f;
  float y = tex_wrap_coord(tv, r->wrap_t) * (float)t->height - 0.5f;
  float fx = ibpt_floor(x), fy = ibpt_floor(y);
  float ax = x - fx, ay = y - fy;
  int ix = (int)fx, iy = (int)fy;
  ibpt_u32 x0 = tex_wrap_index(ix, t->width, r->wrap_s), x1 = tex_wrap_index(ix + 1, t->width, r->wrap_s);
  ibpt_u32 y0 = tex_wrap_index(iy, t->height, r->wrap_t), y1 = tex_wrap_index(iy + 1, t->height, r->wrap_t);
  float a00, a10, a01, a11;
  vec3 c00 = tex_texel(sc, t, x0, y0, &a00), c10 = tex_texel(sc, t, x1, y0, &a10);
  vec3 c01 = tex_texel(sc, t, x0, y1, &a01), c11 = tex_texel(sc, t, x1, y1, &a11);
  float w00 = (1.0f - ax) * (1.0f - ay), w10 = ax * (1.0f - ay), w01 = (1.0f - ax) * ay, w11 = ax * ay;
  *a = a00 * w00 + a10 * w10 + a01 * w01 + a11 * w11;
  return v3_add(v3_add(v3_scale(c00, w00), v3_scale(c10, w10)),
                v3_add(v3_scale(c01, w01), v3_scale(c11, w11)));
}

/* The UV record of triangle `tri`, or NULL when it has none. */
IBPT_DEVICE IBPT_GLOBAL const ibpt_tri_uv_t *tex_tri_uv(const scene_t *sc,
                                                       IBPT_GLOBAL const ibpt_triangle_t *tri) {
  if (tri->normals == IBPT_NO_INDEX) return 0;
  ibpt_u32 ui = sc->normals[tri->normals].uv;
  return ui == IBPT_NO_INDEX ? 0 : &sc->uvs[ui];
}

/* Interpolated UVs at barycentrics (bu, bv); (0, 0) without a record. */
IBPT_DEVICE void tex_uv_at(IBPT_GLOBAL const ibpt_tri_uv_t *uv, float bu, float bv, float *u,
                           float *v) {
  *u = 0.0f;
  *v = 0.0f;
  if (!uv) return;
  float w = 1.0f - bu - bv;
  *u = w * uv->uv[0][0] + bu * uv->uv[1][0] + bv * uv->uv[2][0];
  *v = w * uv->uv[0][1] + bu * uv->uv[1][1] + bv * uv->uv[2][1];
}

/*
 * Whether a ray keeps its hit on triangle `ref` at (bu, bv): 0 where a
 * PBR material's alpha (base colour factor times texture) lies below the
 * cutoff of its MASK or BLEND mode. Called by traversal for every
 * triangle hit when the scene has cut-outs.
 */
IBPT_DEVICE int tex_hit_kept(const scene_t *sc, ibpt_u32 ref, float bu, float bv) {
  IBPT_GLOBAL const ibpt_triangle_t *tri = &sc->triangles[ref];
  IBPT_GLOBAL const ibpt_material_t *m = &sc->materials[tri->material];
  if (m->type != IBPT_MAT_PBR) return 1;
  IBPT_GLOBAL const ibpt_pbr_t *p = &sc->pbr[m->pbr];
  if (p->alpha_mode == IBPT_ALPHA_OPAQUE) return 1;
  float u, v, a;
  tex_uv_at(tex_tri_uv(sc, tri), bu, bv, &u, &v);
  (void)tex_lookup(sc, &p->tex[IBPT_TEXSLOT_BASE], u, v, &a);
  return a * p->base_color[3] >= p->alpha_cutoff;
}

#endif
