/*
 * Textured area emitters: a triangle of an emissive PBR material emits
 * its factor times its emissive texture (sRGB decoded, UV set 0,
 * KHR_texture_transform, bilinear, as every other texture lookup), and
 * its points are sampled by a distribution that follows the texture.
 *
 * The distribution (shared with the scene compiler, which builds it): the
 * triangle's barycentric domain is cut into n^2 congruent cells, n per
 * edge (n twice the triangle's longest edge in texels of its emissive
 * texture, at most IBPT_LIGHT_CELLS_MAX), each of area A / n^2. Row j (b2
 * in [j/n, (j+1)/n)) holds n - j upright cells (corners (i, j), (i+1, j),
 * (i, j+1) in units of 1/n) and n - j - 1 inverted ones between them,
 * numbered 2i (upright) and 2i + 1 (inverted) from the row's start
 * 2nj - j^2. A cell is chosen from a CDF of its luminous power (the
 * texture integrated over the cell by quadrature, plus a floor of 1e-3 of
 * the texture's peak so that no cell where the bilinear filter can emit
 * has density 0), then a point uniformly inside it. The density per unit
 * area of a point is pdf_select * P(cell) * n^2 / A, a function of the
 * point's cell alone, which both passes and the MIS evaluate alike.
 * Unlike a 2D distribution over the texture mapped through the UVs, this
 * needs no unique UV layout: repeats, mirrors, transforms and triangles
 * sharing texels all work, and a point's density is found from its own
 * triangle alone.
 */
#ifndef IBPT_LIGHT_EMITTER_H
#define IBPT_LIGHT_EMITTER_H

#include "../texture/texture.h"

/* The largest emissive texel value per channel: the largest half float.
 * An RGBE texel can reach 1e38, which times an emission factor (up to
 * 1e12) would overflow to infinity. */
#define EMITTER_TEX_MAX 65504.0f

/* Relative floor of every cell's power (see above). */
#define EMITTER_CELL_FLOOR 1.0e-3f

/* The emissive texture of triangle `prim`'s material at barycentrics
 * (b1, b2) (of v1 and v2), clamped to [0, EMITTER_TEX_MAX] (NaN to 0);
 * white without a PBR material or a texture. */
IBPT_DEVICE vec3 emitter_tex(const scene_t *sc, ibpt_u32 prim, float b1, float b2) {
  IBPT_GLOBAL const ibpt_triangle_t *t = &scene_triangles(sc)[prim];
  IBPT_GLOBAL const ibpt_material_t *m = &scene_materials(sc)[t->material];
  if (m->type != IBPT_MAT_PBR) return v3_splat(1.0f);
  IBPT_GLOBAL const ibpt_texref_t *r = &scene_pbr(sc)[m->pbr].tex[IBPT_TEXSLOT_EMISSIVE];
  if (r->texture == IBPT_NO_INDEX) return v3_splat(1.0f);
  float u, v, a;
  tex_uv_at(tex_tri_uv(sc, t), b1, b2, &u, &v);
  vec3 c = tex_lookup(sc, r, u, v, &a);
  return v3(ibpt_fmin(ibpt_fmax(c.x, 0.0f), EMITTER_TEX_MAX),
            ibpt_fmin(ibpt_fmax(c.y, 0.0f), EMITTER_TEX_MAX),
            ibpt_fmin(ibpt_fmax(c.z, 0.0f), EMITTER_TEX_MAX));
}

/* First cell of row j of an n-per-edge subdivision. */
IBPT_DEVICE ibpt_u32 emitter_row_start(ibpt_u32 n, ibpt_u32 j) { return 2u * n * j - j * j; }

/* The cell holding barycentrics (b1, b2) (clamped into the triangle). */
IBPT_DEVICE ibpt_u32 emitter_cell(ibpt_u32 n, float b1, float b2) {
  /* fmin/fmax also take a NaN to 0: no float-to-integer overflow. */
  float x = ibpt_fmin(ibpt_fmax(b1, 0.0f), 1.0f) * (float)n;
  float y = ibpt_fmin(ibpt_fmax(b2, 0.0f), 1.0f) * (float)n;
  ibpt_u32 j = (ibpt_u32)y;
  if (j > n - 1u) j = n - 1u;
  ibpt_u32 i = (ibpt_u32)x;
  if (i > n - 1u - j) i = n - 1u - j;
  float fx = x - (float)i, fy = y - (float)j;
  ibpt_u32 flip = fx + fy > 1.0f && i + j + 2u <= n ? 1u : 0u;
  return emitter_row_start(n, j) + 2u * i + flip;
}

/* Barycentrics of the point (s1, s2) (uniform on the unit right
 * triangle) of cell c. */
IBPT_DEVICE void emitter_cell_point(ibpt_u32 n, ibpt_u32 c, float s1, float s2, float *b1,
                                    float *b2) {
  ibpt_u32 lo = 0, hi = n - 1u;
  while (lo < hi) { /* the last row starting at or before c */
    ibpt_u32 mid = (lo + hi + 1u) >> 1;
    if (emitter_row_start(n, mid) <= c)
      lo = mid;
    else
      hi = mid - 1u;
  }
  ibpt_u32 r = c - emitter_row_start(n, lo), i = r >> 1;
  float x = (r & 1u) ? (float)(i + 1u) - s1 : (float)i + s1;
  float y = (r & 1u) ? (float)(lo + 1u) - s2 : (float)lo + s2;
  float inv = 1.0f / (float)n;
  *b1 = x * inv;
  *b2 = y * inv;
}

#endif
