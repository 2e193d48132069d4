/*
 * Validation of a compiled scene blob that came from outside. Every count
 * is checked against its cap and every section against the blob's bounds
 * before any element is read; then every index is checked, so that a
 * kernel walking a validated blob can never read out of bounds.
 */
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"

#define FAIL(...) return ibpt_diag_set(diag, IBPT_EFORMAT, __VA_ARGS__)

static int finite_n(const float *v, int n) {
  for (int i = 0; i < n; i++)
    if (!isfinite(v[i])) return 0;
  return 1;
}

/* Node bounds: finite for used slots, anything but NaN for empty ones. */
static int finite_or_empty(const ibpt_bvh_node_t *n) {
  for (int i = 0; i < 4; i++) {
    const float b[6] = {n->bmin_x[i], n->bmin_y[i], n->bmin_z[i], n->bmax_x[i], n->bmax_y[i], n->bmax_z[i]};
    for (int k = 0; k < 6; k++)
      if (n->child[i] != IBPT_NO_INDEX ? !isfinite(b[k]) : b[k] != b[k]) return 0;
  }
  return 1;
}

/* Lanes of leaf packet `k` in use (the used ones come first), or -1 when
 * its lanes are not a valid prefix of references whose triangle data
 * match their triangles (zeros for spheres and empty lanes). `seen`
 * marks each primitive; one seen twice is invalid too. */
static int leaf_lanes(const ibpt_scene_header_t *h, const ibpt_scene_blob_view_t *v, uint32_t k,
                      unsigned char *seen) {
  const ibpt_bvh_leaf_t *lf = &v->leaves[k];
  int used = 0;
  for (uint32_t i = 0; i < IBPT_LEAF_LANES; i++) {
    uint32_t r = lf->prim[i];
    float want[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
    if (r == IBPT_NO_INDEX) {
      if (i == 0) return -1;
    } else {
      if ((uint32_t)used != i) return -1;
      used++;
      uint32_t idx = r & ~IBPT_PRIM_SPHERE_BIT;
      int sphere = (r & IBPT_PRIM_SPHERE_BIT) != 0;
      if (sphere ? idx >= h->num_spheres : idx >= h->num_triangles) return -1;
      uint64_t bit = sphere ? (uint64_t)h->num_triangles + idx : idx;
      if (seen[bit / 8] & (1u << (bit % 8))) return -1;
      seen[bit / 8] |= (unsigned char)(1u << (bit % 8));
      if (!sphere) {
        const ibpt_triangle_t *t = &v->triangles[idx];
        memcpy(want, t->v0, sizeof(t->v0));
        memcpy(want + 3, t->e1, sizeof(t->e1));
        memcpy(want + 6, t->e2, sizeof(t->e2));
      }
    }
    const float got[9] = {lf->v0x[i], lf->v0y[i], lf->v0z[i], lf->e1x[i], lf->e1y[i],
                          lf->e1z[i], lf->e2x[i], lf->e2y[i], lf->e2z[i]};
    if (memcmp(got, want, sizeof(got)) != 0) return -1;
  }
  return used;
}

/* The header keeps the layout of version 5 whatever the section list. */
_Static_assert(offsetof(ibpt_scene_header_t, max_depth) == 16 + 7 * 8, "header: first sections");
_Static_assert(offsetof(ibpt_scene_header_t, bound_center) == 16 + 7 * 8 + 16 + 7 * 8, "header: all slots");

static int section_ok(uint32_t num, uint32_t off, size_t elem, size_t len) {
  if (off % 16 != 0) return 0;
  if (off > len) return 0;
  return (uint64_t)num * elem <= (uint64_t)(len - off);
}
void ibpt_scene_blob_view(const void *data, ibpt_scene_blob_view_t *v) {
  const char *b = data;
  v->header = (const ibpt_scene_header_t *)b;
#define IBPT_BLOB_VIEW_SET_(name, type, num) v->name = (const type *)(b + v->header->off_##name);
  IBPT_BLOB_SECTIONS(IBPT_BLOB_VIEW_SET_)
#undef IBPT_BLOB_VIEW_SET_
}

void ibpt_scene_blob_exr_camera(const void *data, ibpt_exr_camera_t *out) {
  const ibpt_camera_t *c = &((const ibpt_scene_header_t *)data)->camera;
  for (int i = 0; i < 3; i++) {
    out->origin[i] = c->origin[i];
    out->right[i] = c->right[i];
    out->up[i] = c->up[i];
    out->forward[i] = c->forward[i];
  }
  out->tan_half_w = c->tan_half_w;
  out->tan_half_h = c->tan_half_h;
}

/*
 * Bytes of one texel in `format`: 4 for the 8-bit and RGBE formats, 8 for
 * half floats, 0 for an unknown format.
 */
uint32_t ibpt_texture_texel_bytes(uint32_t format) {
  switch (format) {
  case IBPT_TEX_RGBA8_SRGB:
  case IBPT_TEX_RGBA8_LINEAR:
  case IBPT_TEX_RGBE: return 4;
  case IBPT_TEX_RGBA16F: return 8;
  default: return 0;
  }
}

/* 1 when `x` is finite and within [lo, hi]. */
static int in_range(float x, float lo, float hi) { return isfinite(x) && x >= lo && x <= hi; }

/*
 * The texture table, the PBR records and the UV table: every texture's
 * texels inside the texel section, every reference in range, every factor
 * within what the compiler writes, so that a kernel's lookups stay in
 * bounds and its arithmetic finite.
 */
static int validate_pbr(const ibpt_scene_header_t *h, const ibpt_scene_blob_view_t *v,
                        ibpt_diag_t *diag) {
  if (h->num_textures > IBPT_SCENE_MAX_TEXTURES || h->num_pbr > IBPT_SCENE_MAX_PBR)
    FAIL("scene blob: %u textures and %u PBR materials exceed the caps", h->num_textures,
         h->num_pbr);
  for (uint32_t i = 0; i < h->num_textures; i++) {
    const ibpt_texture_t *t = &v->textures[i];
    uint32_t bpt = ibpt_texture_texel_bytes(t->format);
    if (bpt == 0 || t->width < 1 || t->height < 1 || t->width > IBPT_TEX_MAX_SIDE ||
        t->height > IBPT_TEX_MAX_SIDE || t->offset % 16 != 0 ||
        (uint64_t)t->offset + (uint64_t)t->width * t->height * bpt > h->num_texel_bytes)
      FAIL("scene blob: texture %u is invalid or outside the texel section", i);
  }
  for (uint32_t i = 0; i < h->num_pbr; i++) {
    const ibpt_pbr_t *p = &v->pbr[i];
    int ok = p->alpha_mode < IBPT_ALPHA_MODES && p->double_sided <= 1 &&
             in_range(p->alpha_cutoff, 0, 1) && in_range(p->metallic, 0, 1) &&
             in_range(p->roughness, 0, 1) && in_range(p->transmission, 0, 1) &&
             in_range(p->ior, 1, 10) && in_range(p->normal_scale, -1e3f, 1e3f);
    for (int k = 0; k < 4; k++) ok = ok && in_range(p->base_color[k], 0, 1);
    for (int k = 0; k < 3; k++) ok = ok && in_range(p->emission[k], 0, 1e12f);
    for (uint32_t k = 0; k < IBPT_TEXSLOTS; k++) {
      const ibpt_texref_t *r = &p->tex[k];
      ok = ok && (r->texture == IBPT_NO_INDEX || r->texture < h->num_textures) &&
           r->wrap_s < IBPT_WRAP_MODES && r->wrap_t < IBPT_WRAP_MODES;
      for (int j = 0; j < 6; j++) ok = ok && in_range(r->m[j], -1e7f, 1e7f);
    }
    if (!ok) FAIL("scene blob: PBR material %u is invalid", i);
  }
  for (uint32_t i = 0; i < h->num_uvs; i++) {
    const ibpt_tri_uv_t *u = &v->uvs[i];
    int ok = u->has_tangents <= 1;
    for (int k = 0; k < 3; k++) {
      ok = ok && in_range(u->uv[k][0], -1e7f, 1e7f) && in_range(u->uv[k][1], -1e7f, 1e7f);
      for (int j = 0; j < 3; j++) ok = ok && in_range(u->tangent[k][j], -1.01f, 1.01f);
      ok = ok && (u->tangent[k][3] == 1.0f || u->tangent[k][3] == -1.0f || !u->has_tangents);
    }
    if (!ok) FAIL("scene blob: texture coordinates %u are invalid", i);
  }
  return 0;
}


/* Whether a primitive's light index `li` is none or the area light that
 * names primitive `prim` back (the light table lies inside the blob). */
static int area_light_of(const ibpt_scene_header_t *h, const ibpt_scene_blob_view_t *v,
                         uint32_t li, uint32_t prim) {
  if (li == IBPT_NO_INDEX) return 1;
  return li < h->num_lights && v->lights[li].type == IBPT_LIGHT_AREA && v->lights[li].prim == prim;
}

/* A CDF of n + 1 floats: from 0, non-decreasing, ending at 1. */
static int cdf_ok(const float *c, uint32_t n) {
  if (c[0] != 0.0f || c[n] != 1.0f) return 0;
  for (uint32_t i = 0; i < n; i++)
    if (!(c[i + 1] >= c[i])) return 0;
  return 1;
}

/* The environment record and its map data (sections already in bounds). */
static int validate_env(const ibpt_scene_header_t *h, const ibpt_scene_blob_view_t *v,
                        ibpt_diag_t *diag) {
  const ibpt_env_t *e = &h->env;
  if (e->type > IBPT_ENV_MAP) FAIL("scene blob: unknown environment type %u", e->type);
  if (!finite_n(e->radiance, 3) || !(e->radiance[0] >= 0 && e->radiance[1] >= 0 && e->radiance[2] >= 0) ||
      !isfinite(e->cos_rot) || !isfinite(e->sin_rot))
    FAIL("scene blob: bad environment");
  if (e->type != IBPT_ENV_NONE &&
      (e->light >= h->num_lights || v->lights[e->light].type != IBPT_LIGHT_ENV))
    FAIL("scene blob: the environment's light is missing");
  if (e->type != IBPT_ENV_MAP) {
    if (e->width != 0 || e->height != 0 || h->num_env_data != 0)
      FAIL("scene blob: environment data without a map");
    return 0;
  }
  uint32_t w = e->width, hh = e->height;
  if (w < 1 || hh < 1 || w > IBPT_ENV_MAX_SIDE || hh > IBPT_ENV_MAX_SIDE ||
      (uint64_t)w * hh > IBPT_ENV_MAX_TEXELS)
    FAIL("scene blob: environment map %ux%u exceeds the caps", w, hh);
  uint64_t want = (uint64_t)w * hh * 3u + (hh + 1u) + (uint64_t)hh * (w + 1u);
  if (h->num_env_data != want)
    FAIL("scene blob: %u floats of environment data for a %ux%u map", h->num_env_data, w, hh);
  const float *texels = v->env_data;
  for (uint64_t i = 0; i < (uint64_t)w * hh * 3u; i++)
    if (!(texels[i] >= 0) || !isfinite(texels[i])) FAIL("scene blob: environment texel %llu is invalid", (unsigned long long)(i / 3));
  const float *marg = texels + (size_t)w * hh * 3u;
  if (!cdf_ok(marg, hh)) FAIL("scene blob: the environment's marginal CDF is invalid");
  for (uint32_t j = 0; j < hh; j++)
    if (!cdf_ok(marg + hh + 1u + (size_t)j * (w + 1u), w))
      FAIL("scene blob: the environment's CDF of row %u is invalid", j);
  return 0;
}

/* The BVH walk of ibpt_scene_validate (below); stack and depth hold
 * 2 * IBPT_BVH_STACK entries. Returns 0 or IBPT_EFORMAT. */
static int walk_bvh(const ibpt_scene_header_t *h, const ibpt_scene_blob_view_t *v,
                    unsigned char *seen, uint32_t *stack, uint32_t *depth, uint32_t *visited,
                    uint64_t *leaf_prims, uint64_t *leaf_packets, ibpt_diag_t *diag) {
  uint32_t sp = 0;
  stack[sp] = 0;
  depth[sp++] = 0;
  while (sp > 0) {
    --sp;
    uint32_t ni = stack[sp], need = depth[sp];
    if (ni >= h->num_nodes) FAIL("scene blob: BVH node %u out of range", ni);
    if (++*visited > h->num_nodes) FAIL("scene blob: the BVH is not a tree");
    const ibpt_bvh_node_t *n = &v->nodes[ni];
    if (!finite_or_empty(n)) FAIL("scene blob: BVH node %u has non-finite bounds", ni);
    uint32_t interior = 0;
    for (int i = 0; i < 4; i++)
      if (n->child[i] != IBPT_NO_INDEX && n->count[i] == 0) interior++;
    uint32_t below = need + (interior > 0 ? interior - 1 : 0);
    if (below + 1 > IBPT_BVH_STACK) FAIL("scene blob: the BVH needs more than %u stack entries", IBPT_BVH_STACK);
    for (int i = 0; i < 4; i++) {
      uint32_t c = n->child[i];
      if (c == IBPT_NO_INDEX) {
        if (n->count[i] != 0) FAIL("scene blob: BVH node %u has a leaf without references", ni);
        continue;
      }
      if (n->count[i] > 0) {
        uint64_t npk = ((uint64_t)n->count[i] + IBPT_LEAF_LANES - 1) / IBPT_LEAF_LANES;
        if ((uint64_t)c + npk > h->num_leaves || *leaf_packets + npk > h->num_leaves)
          FAIL("scene blob: BVH leaf in node %u exceeds the leaf packets", ni);
        for (uint32_t k = 0; k < npk; k++) {
          uint32_t left = n->count[i] - IBPT_LEAF_LANES * k;
          if (leaf_lanes(h, v, c + k, seen) != (int)(left < IBPT_LEAF_LANES ? left : IBPT_LEAF_LANES))
            FAIL("scene blob: leaf packet %u is invalid or does not hold its leaf", c + k);
        }
        *leaf_prims += n->count[i];
        *leaf_packets += npk;
        continue;
      }
      if (c <= ni || c >= h->num_nodes) FAIL("scene blob: BVH node %u has bad children", ni);
      if (sp == 2 * IBPT_BVH_STACK) FAIL("scene blob: the BVH is too deep");
      stack[sp] = c;
      depth[sp++] = below;
    }
  }
  return 0;
}

/* Each step converts one version to the next with the same meaning; a
 * new IBPT_SCENE_VERSION needs its step here (or a higher
 * IBPT_SCENE_VERSION_OLDEST, quarantining older stored jobs). */
_Static_assert(IBPT_SCENE_VERSION == 7u, "a new blob version: add its step to ibpt_scene_upgrade");

int ibpt_scene_upgrade(void *data, size_t len, uint32_t *from, ibpt_diag_t *diag) {
  ibpt_scene_header_t h;
  if (from) *from = 0;
  if (len < sizeof(h) || ((uintptr_t)data % 16) != 0) return 0; /* ibpt_scene_validate says why */
  memcpy(&h, data, sizeof(h));
  if (from) *from = h.version;
  if (h.magic != IBPT_SCENE_MAGIC || h.version < IBPT_SCENE_VERSION_OLDEST || h.version >= IBPT_SCENE_VERSION)
    return 0;
  /* No step yet: 5 -> 6 (lights' flags cleared) was one until version 7
   * changed the BVH's layout (leaf packets, a larger section than the
   * references it replaced), which cannot be converted in place; with
   * IBPT_SCENE_VERSION_OLDEST 7 no blob reaches here. */
  if (h.total_size != len || len > IBPT_SCENE_BLOB_MAX)
    FAIL("scene blob: version %u of the wrong size", h.version);
  return 0;
}

int ibpt_scene_validate(const void *data, size_t len, ibpt_diag_t *diag) {
  ibpt_scene_header_t h;
  if (len < sizeof(h)) FAIL("scene blob: %zu bytes is shorter than its header", len);
  if (((uintptr_t)data % 16) != 0) FAIL("scene blob: buffer not 16-byte aligned");
  memcpy(&h, data, sizeof(h));
  if (h.magic != IBPT_SCENE_MAGIC) FAIL("scene blob: bad magic number");
  if (h.version != IBPT_SCENE_VERSION)
    FAIL("scene blob: version %u, this build reads version %u", h.version,
         IBPT_SCENE_VERSION);
  if (h.total_size != len || len > IBPT_SCENE_BLOB_MAX)
    FAIL("scene blob: header says %u bytes, got %zu", h.total_size, len);
  if (h.num_materials == 0 || h.num_materials > IBPT_SCENE_MAX_MATERIALS)
    FAIL("scene blob: %u materials", h.num_materials);
  if (h.num_triangles > IBPT_SCENE_MAX_TRIANGLES ||
      h.num_spheres > IBPT_SCENE_MAX_SPHERES ||
      h.num_normals > h.num_triangles)
    FAIL("scene blob: primitive counts exceed the caps");
  uint64_t nprims = (uint64_t)h.num_triangles + h.num_spheres;
  if (nprims == 0 || h.num_leaves == 0 || h.num_leaves > nprims)
    FAIL("scene blob: %u leaf packets for %llu primitives", h.num_leaves,
         (unsigned long long)nprims);
  if (h.num_nodes == 0 || h.num_nodes > 2 * nprims + 1)
    FAIL("scene blob: %u BVH nodes for %llu primitives", h.num_nodes,
         (unsigned long long)nprims);
  if (h.num_lights > nprims + IBPT_SCENE_MAX_LIGHTS + 1)
    FAIL("scene blob: %u lights exceed the caps", h.num_lights);
  int sections_ok = 1;
#define IBPT_BLOB_CHECK_(name, type, num) sections_ok &= section_ok(h.num, h.off_##name, sizeof(type), len);
  IBPT_BLOB_SECTIONS(IBPT_BLOB_CHECK_)
#undef IBPT_BLOB_CHECK_
  if (!sections_ok)
    FAIL("scene blob: a section lies outside the blob or is misaligned");
  if (h.max_depth < 1 || h.max_depth > IBPT_MAX_DEPTH_LIMIT)
    FAIL("scene blob: max_depth %u", h.max_depth);
  const ibpt_camera_t *c = &h.camera;
  if (c->width < 1 || c->width > IBPT_FILM_MAX || c->height < 1 ||
      c->height > IBPT_FILM_MAX)
    FAIL("scene blob: film %ux%u", c->width, c->height);
  if (!finite_n(c->origin, 3) || !finite_n(c->forward, 3) ||
      !finite_n(c->right, 3) || !finite_n(c->up, 3) ||
      !(c->aperture_radius >= 0) || !isfinite(c->aperture_radius) ||
      !(c->focus_distance > 0) || !isfinite(c->focus_distance) ||
      !(c->tan_half_w > 0) || !isfinite(c->tan_half_w) ||
      !(c->tan_half_h > 0) || !isfinite(c->tan_half_h))
    FAIL("scene blob: bad camera");
  if (!isfinite(h.scene_extent) || h.scene_extent < 0 || !isfinite(h.total_power))
    FAIL("scene blob: bad extent or power");

  if (!finite_n(h.bound_center, 3) || !(h.bound_radius > 0) || !isfinite(h.bound_radius))
    FAIL("scene blob: bad bounding sphere");

  ibpt_scene_blob_view_t v;
  ibpt_scene_blob_view(data, &v);
  if (h.flags & ~IBPT_SCENE_FLAG_CUTOUTS) FAIL("scene blob: unknown flags %#x", h.flags);
  if (h.num_uvs > h.num_normals) FAIL("scene blob: %u UV records for %u normal records", h.num_uvs,
                                      h.num_normals);
  int err = validate_env(&h, &v, diag);
  if (err) return err;
  if ((err = validate_pbr(&h, &v, diag))) return err;
  for (uint32_t i = 0; i < h.num_materials; i++) {
    const ibpt_material_t *m = &v.materials[i];
    if (m->type >= IBPT_MAT_COUNT || !finite_n(m->reflectance, 3) ||
        !isfinite(m->ior) || !isfinite(m->roughness) || !isfinite(m->metallic) ||
        !isfinite(m->transmission))
      FAIL("scene blob: material %u is invalid", i);
    if (m->type == IBPT_MAT_PBR && m->pbr >= h.num_pbr)
      FAIL("scene blob: material %u names PBR record %u of %u", i, m->pbr, h.num_pbr);
    if (m->type == IBPT_MAT_DIELECTRIC && !(m->ior > 0))
      FAIL("scene blob: material %u has ior %g", i, (double)m->ior);
  }
  for (uint32_t i = 0; i < h.num_triangles; i++) {
    const ibpt_triangle_t *t = &v.triangles[i];
    if (t->material >= h.num_materials ||
        (t->normals != IBPT_NO_INDEX && t->normals >= h.num_normals) ||
        !finite_n(t->v0, 3) || !finite_n(t->e1, 3) || !finite_n(t->e2, 3))
      FAIL("scene blob: triangle %u is invalid", i);
    if (!area_light_of(&h, &v, t->light, i))
      FAIL("scene blob: triangle %u names light %u, which is not its area light", i, t->light);
  }
  for (uint32_t i = 0; i < h.num_normals; i++)
    if (!finite_n(&v.normals[i].n[0][0], 9) ||
        (v.normals[i].uv != IBPT_NO_INDEX && v.normals[i].uv >= h.num_uvs))
      FAIL("scene blob: normals %u are not finite or name missing UVs", i);
  for (uint32_t i = 0; i < h.num_spheres; i++) {
    const ibpt_sphere_t *s = &v.spheres[i];
    if (s->material >= h.num_materials ||
        !finite_n(s->center, 3) || !(s->radius > 0) || !isfinite(s->radius))
      FAIL("scene blob: sphere %u is invalid", i);
    if (!area_light_of(&h, &v, s->light, i | IBPT_PRIM_SPHERE_BIT))
      FAIL("scene blob: sphere %u names light %u, which is not its area light", i, s->light);
  }
  if (h.num_light_dist > IBPT_LIGHT_DIST_MAX)
    FAIL("scene blob: %u floats of light distributions exceed the cap", h.num_light_dist);
  float prev_cdf = 0;
  uint64_t dist_end = 0; /* the tables lie in light order, apart: each is checked once */
  for (uint32_t i = 0; i < h.num_lights; i++) {
    const ibpt_light_t *l = &v.lights[i];
    if (l->type >= IBPT_LIGHT_TYPES) FAIL("scene blob: light %u has an unknown type", i);
    if (l->type == IBPT_LIGHT_AREA) {
      uint32_t idx = l->prim & ~IBPT_PRIM_SPHERE_BIT;
      int sphere = (l->prim & IBPT_PRIM_SPHERE_BIT) != 0;
      if (sphere ? idx >= h.num_spheres : idx >= h.num_triangles)
        FAIL("scene blob: light %u names a missing primitive", i);
      uint32_t back = sphere ? v.spheres[idx].light : v.triangles[idx].light;
      if (back != i) FAIL("scene blob: light %u and its primitive disagree", i);
    } else if (l->prim != IBPT_NO_INDEX || l->area != 0) {
      FAIL("scene blob: light %u is not an area light but names a primitive", i);
    }
    if ((l->flags & ~IBPT_LIGHT_FLAGS_ALL) != 0 ||
        (l->flags != 0 && l->type != IBPT_LIGHT_AREA &&
         !(l->type == IBPT_LIGHT_ENV && l->flags == IBPT_LIGHT_FLAG_NO_DIRECT_LE)))
      FAIL("scene blob: light %u has unknown flags or flags its kind of light cannot have", i);
    if (l->type == IBPT_LIGHT_ENV && (h.env.type == IBPT_ENV_NONE || h.env.light != i))
      FAIL("scene blob: light %u is an environment the header does not name", i);
    if ((l->type == IBPT_LIGHT_SPOT || l->type == IBPT_LIGHT_DIRECTIONAL) &&
        !(fabsf(l->dir[0] * l->dir[0] + l->dir[1] * l->dir[1] + l->dir[2] * l->dir[2] - 1.0f) < 1e-3f))
      FAIL("scene blob: light %u has a direction that is not unit length", i);
    if (!finite_n(l->emission, 3) || !(l->area >= 0) || !isfinite(l->area) ||
        !finite_n(l->pos, 3) || !finite_n(l->dir, 3) ||
        !(l->cos_outer >= -1 && l->cos_outer <= 1) || !(l->cos_blend >= 0 && l->cos_blend <= 2) ||
        !(l->pdf_select >= 0 && l->pdf_select <= 1) ||
        !(l->cdf >= prev_cdf && l->cdf <= 1))
      FAIL("scene blob: light %u is invalid", i);
    prev_cdf = l->cdf;
    /* A textured emitter: a triangle light, its CDF inside the section. */
    int tri_light = l->type == IBPT_LIGHT_AREA && !(l->prim & IBPT_PRIM_SPHERE_BIT);
    if (!(l->peak >= 0) || !isfinite(l->peak) || l->cells > IBPT_LIGHT_CELLS_MAX ||
        (l->cells && !tri_light) || (l->cells < 2) != (l->dist == IBPT_NO_INDEX))
      FAIL("scene blob: light %u has a bad emitter distribution", i);
    if (l->cells >= 2) {
      uint64_t nc = (uint64_t)l->cells * l->cells;
      if (l->dist < dist_end || l->dist + nc + 1 > h.num_light_dist ||
          !cdf_ok(v.light_dist + l->dist, (uint32_t)nc))
        FAIL("scene blob: light %u's cell CDF is invalid or outside its section", i);
      dist_end = l->dist + nc + 1;
    }
  }
  /* The BVH must be a tree with children after their parents, leaves
   * inside the leaf packets, every node reached exactly once, and no
   * path needing more than the kernel's stack (an explicit walk with a
   * bounded stack of (node, stack needed so far)). */
  uint32_t stack[2 * IBPT_BVH_STACK], depth[2 * IBPT_BVH_STACK], visited = 0;
  uint64_t leaf_prims = 0, leaf_packets = 0;
  /* Leaf packets are checked as the tree reaches them, each primitive
   * marked once: every one in exactly one lane, every packet used once. */
  unsigned char *seen = calloc(nprims / 8 + 1, 1);
  if (!seen) return ibpt_diag_set(diag, IBPT_ENOMEM, "scene blob: out of memory");
  err = walk_bvh(&h, &v, seen, stack, depth, &visited, &leaf_prims, &leaf_packets, diag);
  free(seen);
  if (err) return err;
  if (visited != h.num_nodes || leaf_prims != nprims || leaf_packets != h.num_leaves)
    FAIL("scene blob: the BVH does not cover every node and primitive once");
  return 0;
}
