/*
 * Compiles a scene description into the flat blob that devices consume:
 * camera frame, materials, triangles as (v0, e1, e2), spheres, a light
 * table for choosing lights in proportion to power, and a BVH over all
 * primitives. The layout is described in kernels/shared/ibpt_types.h.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../kernels/light/emitter.h"
#include "bvh_build.h"
#include "ibpt/scene.h"
#include "internal.h"

/* Rec. 709 luminance of linear RGB. */
static float luminance(const float c[3]) {
  return 0.2126f * c[0] + 0.7152f * c[1] + 0.0722f * c[2];
}

static void sub3(float r[3], const float a[3], const float b[3]) {
  for (int i = 0; i < 3; i++) r[i] = a[i] - b[i];
}

static void cross3(float r[3], const float a[3], const float b[3]) {
  float x = a[1] * b[2] - a[2] * b[1];
  float y = a[2] * b[0] - a[0] * b[2];
  float z = a[0] * b[1] - a[1] * b[0];
  r[0] = x;
  r[1] = y;
  r[2] = z;
}

static float len3(const float a[3]) {
  return sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
}

/* Scales `a` to unit length: 0, or IBPT_EINVAL (`a` untouched) when its
 * length is zero or not finite. */
static int normalize3(float a[3]) {
  float l = len3(a);
  if (!(l > 0) || !isfinite(l)) return IBPT_EINVAL;
  for (int i = 0; i < 3; i++) a[i] /= l;
  return 0;
}

static uint32_t align16(uint32_t x) { return (x + 15u) & ~15u; }

static int finite_n(const float *v, int n) {
  for (int i = 0; i < n; i++)
    if (!isfinite(v[i])) return 0;
  return 1;
}

/* The PBR record of material `mi`, or NULL for the other materials. */
static const ibpt_desc_pbr_t *desc_pbr_of(const ibpt_scene_desc_t *d, uint32_t mi) {
  if (mi >= d->num_materials || d->materials[mi].type != IBPT_MAT_PBR) return NULL;
  return &d->pbr[d->materials[mi].pbr];
}

/* Emission of a triangle: its own, else its PBR material's (factor times
 * strength; an emissive texture scales it at each point). */
static void tri_emission(const ibpt_scene_desc_t *d, const ibpt_desc_triangle_t *t, float e[3]) {
  const ibpt_desc_pbr_t *p = desc_pbr_of(d, t->material);
  for (int i = 0; i < 3; i++)
    e[i] = t->emissive ? t->emission[i] : p ? p->emissive[i] * p->emissive_strength : 0.0f;
}

/* Whether a triangle's emission leaves both faces: its own emission's
 * flag, else its PBR material's (glTF doubleSided). */
static int tri_two_sided(const ibpt_scene_desc_t *d, const ibpt_desc_triangle_t *t) {
  const ibpt_desc_pbr_t *p = desc_pbr_of(d, t->material);
  return t->emissive ? t->two_sided != 0 : p != NULL && p->emissive_two_sided;
}

static int tri_emissive(const ibpt_scene_desc_t *d, const ibpt_desc_triangle_t *t) {
  float e[3];
  tri_emission(d, t, e);
  return t->emissive || e[0] > 0 || e[1] > 0 || e[2] > 0;
}

/*
 * glTF's KHR_texture_transform as a 2x3 matrix: T(offset) R(rotation)
 * S(scale), with R = [c s; -s c]: u' = c u + s v, v' = -s u + c v (after
 * the scale). That is the rotation counter-clockwise in glTF's UV space,
 * whose v points down, as Blender's exporter and importer, three.js,
 * Babylon.js, Cesium and the TextureTransformTest sample have it; the GLSL
 * listing of the extension's text is the transpose (glTF issue 1563), which
 * this followed before and turned every rotated texture the other way.
 */
static void compile_texref(const ibpt_desc_texref_t *r, ibpt_texref_t *o) {
  memset(o, 0, sizeof(*o));
  o->texture = r->texture;
  o->wrap_s = r->wrap_s;
  o->wrap_t = r->wrap_t;
  float c = cosf(r->rotation), s = sinf(r->rotation);
  /* Without a rotation the same values either way; computed as before so
   * that the zeros keep their signs and a stored job's scene.json
   * recompiles to the bytes of its stored blob (state_scene_same). */
  float s1 = s == 0.0f ? -s : s;
  o->m[0] = c * r->scale[0];
  o->m[1] = s1 * r->scale[1];
  o->m[2] = r->offset[0];
  o->m[3] = (s == 0.0f ? s : -s) * r->scale[0];
  o->m[4] = c * r->scale[1];
  o->m[5] = r->offset[1];
}

/*
 * The longest edge of an emissive triangle in texels of its emissive
 * texture (after the texture transform), 0 when its emission is not
 * textured (its own emission, no texture) and -1 (a sentinel, not an error
 * code) when it is textured but has no UVs (then its texture is looked up
 * at (0, 0) everywhere).
 */
static double tri_emissive_texels(const ibpt_scene_desc_t *d, const ibpt_desc_triangle_t *t) {
  const ibpt_desc_pbr_t *p = desc_pbr_of(d, t->material);
  if (t->emissive || !p || p->emissive_tex.texture == IBPT_NO_INDEX) return 0;
  if (!t->has_uv) return -1;
  ibpt_texref_t r;
  compile_texref(&p->emissive_tex, &r);
  const ibpt_desc_texture_t *tex = &d->textures[r.texture];
  double longest = 0;
  for (int e = 0; e < 3; e++) {
    double du = (double)t->uv[(e + 1) % 3][0] - t->uv[e][0];
    double dv = (double)t->uv[(e + 1) % 3][1] - t->uv[e][1];
    double x = (r.m[0] * du + r.m[1] * dv) * tex->width, y = (r.m[3] * du + r.m[4] * dv) * tex->height;
    double l = sqrt(x * x + y * y);
    if (l > longest) longest = l;
  }
  return isfinite(longest) ? longest : 1e30;
}

/* One triangle's UVs and unit tangents (w forced to +-1). */
static void compile_uv(const ibpt_desc_triangle_t *t, ibpt_tri_uv_t *o) {
  memset(o, 0, sizeof(*o));
  memcpy(o->uv, t->uv, sizeof(o->uv));
  o->has_tangents = 0;
  if (!t->has_tangents) return;
  o->has_tangents = 1;
  for (int v = 0; v < 3; v++) {
    float tg[3] = {t->tangent[v][0], t->tangent[v][1], t->tangent[v][2]};
    if (normalize3(tg) != 0) o->has_tangents = 0;
    memcpy(o->tangent[v], tg, sizeof(tg));
    o->tangent[v][3] = t->tangent[v][3] < 0 ? -1.0f : 1.0f;
  }
  if (!o->has_tangents) memset(o->tangent, 0, sizeof(o->tangent));
}

/* The PBR records, the texture table and the texels (each texture at a
 * 16-byte-aligned offset of the texel section). */
static void compile_pbr(const ibpt_scene_desc_t *d, const ibpt_scene_header_t *h, char *base) {
  ibpt_pbr_t *out = (ibpt_pbr_t *)(base + h->off_pbr);
  for (uint32_t i = 0; i < d->num_pbr; i++) {
    const ibpt_desc_pbr_t *p = &d->pbr[i];
    ibpt_pbr_t *o = &out[i];
    memcpy(o->base_color, p->base_color, sizeof(o->base_color));
    for (int k = 0; k < 3; k++) o->emission[k] = p->emissive[k] * p->emissive_strength;
    o->alpha_cutoff = p->alpha_cutoff;
    o->metallic = p->metallic;
    o->roughness = p->roughness;
    o->transmission = p->transmission;
    o->ior = p->ior;
    o->alpha_mode = p->alpha_mode;
    o->double_sided = p->double_sided ? 1u : 0u;
    o->normal_scale = p->normal_scale;
    compile_texref(&p->base_color_tex, &o->tex[IBPT_TEXSLOT_BASE]);
    compile_texref(&p->metallic_roughness_tex, &o->tex[IBPT_TEXSLOT_MR]);
    compile_texref(&p->normal_tex, &o->tex[IBPT_TEXSLOT_NORMAL]);
    compile_texref(&p->emissive_tex, &o->tex[IBPT_TEXSLOT_EMISSIVE]);
    compile_texref(&p->transmission_tex, &o->tex[IBPT_TEXSLOT_TRANSMISSION]);
  }
  ibpt_texture_t *tt = (ibpt_texture_t *)(base + h->off_textures);
  uint64_t off = 0;
  for (uint32_t i = 0; i < d->num_textures; i++) {
    const ibpt_desc_texture_t *t = &d->textures[i];
    uint64_t bytes = (uint64_t)t->width * t->height * ibpt_texture_texel_bytes(t->format);
    tt[i].format = t->format;
    tt[i].width = t->width;
    tt[i].height = t->height;
    tt[i].offset = (uint32_t)off;
    memcpy(base + h->off_texels + off, t->texels, (size_t)bytes);
    off = (off + bytes + 15u) & ~(uint64_t)15u;
  }
}

/* The CDF (n + 1 floats, from 0 to exactly 1) of n weights summing to
 * `total`; uniform when the total is 0. */
static void cdf_fill(const double *w, uint32_t n, double total, float *cdf) {
  double run = 0;
  cdf[0] = 0;
  for (uint32_t i = 0; i < n; i++) {
    run += w[i];
    cdf[i + 1] = total > 0 ? (float)(run / total) : (float)(i + 1) / (float)n;
  }
  cdf[n] = 1.0f;
}

/* Floats of an environment map's data: texels, marginal and conditional
 * CDFs (layout in ibpt_types.h). */
static uint64_t env_data_floats(uint32_t w, uint32_t h) {
  return (uint64_t)w * h * 3u + (h + 1u) + (uint64_t)h * (w + 1u);
}

/*
 * Fills the marginal and conditional CDFs of a map from its texels
 * (weights luminance * sin(theta) of each row's centre, accumulated in
 * double). Writes into `*integral` the integral of luminance over the
 * sphere, the environment's share of the light power before the disk
 * area. Returns 0 or IBPT_ENOMEM.
 */
static int env_build_cdfs(const ibpt_env_t *env, float *data, double *integral) {
  uint32_t w = env->width, h = env->height;
  const float *rgb = data;
  float *marg = data + (size_t)w * h * 3u;
  float *cond = marg + h + 1u;
  double strength = luminance(env->radiance), total = 0;
  double *row = malloc(sizeof(double) * (h ? h : 1u));
  if (!row) return IBPT_ENOMEM;
  for (uint32_t j = 0; j < h; j++) {
    double st = sin(M_PI * (j + 0.5) / h), acc = 0;
    float *c = cond + (size_t)j * (w + 1u);
    for (uint32_t i = 0; i < w; i++) {
      double l = luminance(rgb + 3 * ((size_t)j * w + i));
      acc += (l > 0 ? l : 0) * st;
    }
    double run = 0;
    c[0] = 0;
    for (uint32_t i = 0; i < w; i++) {
      double l = luminance(rgb + 3 * ((size_t)j * w + i));
      run += (l > 0 ? l : 0) * st;
      c[i + 1] = acc > 0 ? (float)(run / acc) : (float)(i + 1) / (float)w;
    }
    c[w] = 1.0f;
    row[j] = acc;
    total += acc;
  }
  cdf_fill(row, h, total, marg);
  free(row);
  /* Sum of luminance * sin * (2 pi / w) (pi / h) over texels. */
  *integral = strength * total * (2.0 * M_PI / w) * (M_PI / h);
  return 0;
}

/*
 * The cells per edge of each triangle light's subdivision (emitter.h):
 * 0 untextured, 1 textured without a table (no UVs, or under half a
 * texel), else twice its longest edge in texels, at most
 * IBPT_LIGHT_CELLS_MAX;
 * all halved until their CDFs fit IBPT_LIGHT_DIST_MAX floats. Returns
 * the floats of the light-distribution section.
 */
static uint32_t emitter_plan(const ibpt_scene_desc_t *d, uint32_t *cells, uint32_t ntl) {
  for (uint32_t i = 0, il = 0; i < d->num_triangles && il < ntl; i++) {
    const ibpt_desc_triangle_t *t = &d->triangles[i];
    if (!tri_emissive(d, t)) continue;
    /* Two cells per texel along the longest edge resolve the bilinear
     * filter's ramps between texel centres. */
    double want = 2.0 * tri_emissive_texels(d, t);
    cells[il++] = want == 0 ? 0u : want < 1 ? 1u
                  : want >= IBPT_LIGHT_CELLS_MAX ? IBPT_LIGHT_CELLS_MAX : (uint32_t)ceil(want);
  }
  for (;;) {
    uint64_t total = 0;
    for (uint32_t i = 0; i < ntl; i++)
      if (cells[i] >= 2) total += (uint64_t)cells[i] * cells[i] + 1u;
    if (total <= IBPT_LIGHT_DIST_MAX) return (uint32_t)total;
    for (uint32_t i = 0; i < ntl; i++)
      if (cells[i] >= 2) cells[i] /= 2;
  }
}

/* The per-channel peak of a texture's texels as emitter_tex() clamps them. */
static void texture_peak(const scene_t *sc, uint32_t ti, float peak[3]) {
  IBPT_GLOBAL const ibpt_texture_t *t = &scene_textures(sc)[ti];
  peak[0] = peak[1] = peak[2] = 0;
  for (uint32_t y = 0; y < t->height; y++)
    for (uint32_t x = 0; x < t->width; x++) {
      float a;
      vec3 c = tex_texel(sc, t, x, y, &a);
      float v[3] = {c.x, c.y, c.z};
      for (int k = 0; k < 3; k++)
        if (v[k] > peak[k]) peak[k] = fminf(v[k], EMITTER_TEX_MAX);
    }
}

/*
 * Fills the textured triangle lights (light_tri[il] the triangle of
 * light il) of the blob at `base` (every section but the lights' choice
 * written): cells, CDF, peak, and their power in power[il] (pi times the
 * integral of the emitted luminance over the triangle, the cells' floors
 * included). The integral over each cell is a 3-point rule on k^2
 * sub-cells, k the cell's size in texels (at most 4).
 */
static int emitter_build(const ibpt_scene_desc_t *d, char *base, const uint32_t *cells,
                         const uint32_t *light_tri, uint32_t ntl, double *power) {
  scene_t sc = scene_view((const unsigned char *)base);
  ibpt_light_t *lights = (ibpt_light_t *)(base + sc.h->off_lights);
  float *dist = (float *)(base + sc.h->off_light_dist);
  float(*peaks)[3] = calloc(d->num_textures ? d->num_textures : 1u, sizeof(*peaks));
  unsigned char *have = calloc(d->num_textures ? d->num_textures : 1u, 1);
  double *w = malloc(sizeof(double) * IBPT_LIGHT_CELLS_MAX * IBPT_LIGHT_CELLS_MAX);
  if (!peaks || !have || !w) {
    free(peaks);
    free(have);
    free(w);
    return IBPT_ENOMEM;
  }
  static const float rule[3][2] = {{1.0f / 6, 1.0f / 6}, {2.0f / 3, 1.0f / 6}, {1.0f / 6, 2.0f / 3}};
  uint32_t off = 0;
  for (uint32_t il = 0; il < ntl; il++) {
    ibpt_light_t *l = &lights[il];
    l->cells = cells[il];
    l->dist = IBPT_NO_INDEX;
    if (cells[il] == 0) continue;
    const ibpt_desc_triangle_t *t = &d->triangles[light_tri[il]];
    uint32_t ti = desc_pbr_of(d, t->material)->emissive_tex.texture;
    if (!have[ti]) {
      texture_peak(&sc, ti, peaks[ti]);
      have[ti] = 1;
    }
    float em[3] = {l->emission[0], l->emission[1], l->emission[2]};
    float top[3] = {em[0] * peaks[ti][0], em[1] * peaks[ti][1], em[2] * peaks[ti][2]};
    l->peak = fmaxf(top[0], fmaxf(top[1], top[2]));
    double floor_w = EMITTER_CELL_FLOOR * luminance(top);
    uint32_t n = cells[il], nc = n * n;
    double texels = tri_emissive_texels(d, t);
    uint32_t k = texels <= n ? 1u : texels >= 4.0 * n ? 4u : (uint32_t)ceil(texels / n);
    double sum = 0;
    for (uint32_t c = 0; c < nc; c++) {
      double acc = 0;
      for (uint32_t q = 0; q < k * k; q++)
        for (int r = 0; r < 3; r++) {
          float s1, s2, b1, b2;
          emitter_cell_point(k, q, rule[r][0], rule[r][1], &s1, &s2);
          emitter_cell_point(n, c, s1, s2, &b1, &b2);
          vec3 tx = emitter_tex(&sc, light_tri[il], b1, b2);
          float e[3] = {em[0] * tx.x, em[1] * tx.y, em[2] * tx.z};
          acc += luminance(e);
        }
      w[c] = acc / (3.0 * k * k) + floor_w;
      sum += w[c];
    }
    power[il] = M_PI * l->area * sum / nc;
    if (n < 2) continue;
    l->dist = off;
    cdf_fill(w, nc, sum, dist + off);
    off += nc + 1u;
  }
  free(peaks);
  free(have);
  free(w);
  return 0;
}

static int compile_camera(const ibpt_scene_desc_t *desc, uint32_t width,
                          uint32_t height, ibpt_camera_t *cam,
                          ibpt_diag_t *diag) {
  const ibpt_desc_camera_t *c = &desc->camera;
  memset(cam, 0, sizeof(*cam));
  memcpy(cam->origin, c->origin, sizeof(cam->origin));
  sub3(cam->forward, c->target, c->origin);
  if (normalize3(cam->forward) != 0)
    return ibpt_diag_set(diag, IBPT_ESCENE,
                         "camera: origin and target coincide");
  cross3(cam->right, cam->forward, c->up);
  if (normalize3(cam->right) != 0)
    return ibpt_diag_set(diag, IBPT_ESCENE,
                         "camera.up: parallel to the view direction");
  cross3(cam->up, cam->right, cam->forward);
  cam->aperture_radius = c->aperture_radius;
  cam->focus_distance = c->focus_distance;
  cam->tan_half_h = tanf(0.5f * c->fov_y_degrees * (float)M_PI / 180.0f);
  cam->tan_half_w = cam->tan_half_h * (float)width / (float)height;
  cam->width = width;
  cam->height = height;
  return 0;
}

int ibpt_scene_compile(const ibpt_scene_desc_t *desc, uint32_t width,
                       uint32_t height, ibpt_buf_t *blob, ibpt_diag_t *diag) {
  blob->base = NULL;
  blob->len = 0;
  if (width == 0) width = desc->width;
  if (height == 0) height = desc->height;
  if (width < 1 || width > IBPT_FILM_MAX || height < 1 ||
      height > IBPT_FILM_MAX)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "film: %ux%u is outside 1..%u per side", width,
                         height, IBPT_FILM_MAX);
  uint32_t nt = desc->num_triangles, ns = desc->num_spheres;
  uint32_t nm = desc->num_materials;
  if (nt + (uint64_t)ns == 0)
    return ibpt_diag_set(diag, IBPT_ESCENE, "shapes: the scene is empty");
  if (nt > IBPT_SCENE_MAX_TRIANGLES || ns > IBPT_SCENE_MAX_SPHERES ||
      nm > IBPT_SCENE_MAX_MATERIALS || nm == 0)
    return ibpt_diag_set(diag, IBPT_ETOOBIG,
                         "shapes: %u triangles, %u spheres, %u materials "
                         "exceed the caps",
                         nt, ns, nm);

  for (uint32_t i = 0; i < nm; i++)
    if (desc->materials[i].type == IBPT_MAT_PBR &&
        (desc->materials[i].pbr >= desc->num_pbr ||
         !ibpt_desc_pbr_ok(&desc->pbr[desc->materials[i].pbr], desc->num_textures)))
      return ibpt_diag_set(diag, IBPT_ESCENE, "materials[%u]: a PBR material out of range", i);
  uint64_t texel_bytes = 0;
  for (uint32_t i = 0; i < desc->num_textures; i++) {
    const ibpt_desc_texture_t *t = &desc->textures[i];
    uint32_t bpt = ibpt_texture_texel_bytes(t->format);
    if (bpt == 0 || t->width < 1 || t->height < 1 || t->width > IBPT_TEX_MAX_SIDE ||
        t->height > IBPT_TEX_MAX_SIDE || t->texels == NULL)
      return ibpt_diag_set(diag, IBPT_ESCENE, "textures[%u]: bad format or size", i);
    texel_bytes += ((uint64_t)t->width * t->height * bpt + 15u) & ~(uint64_t)15u;
  }
  if (desc->num_textures > IBPT_SCENE_MAX_TEXTURES || texel_bytes > IBPT_SCENE_TEXEL_BYTES_MAX)
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "textures: %u textures of %llu bytes exceed the caps",
                         desc->num_textures, (unsigned long long)texel_bytes);
  ibpt_camera_t cam;
  int err = compile_camera(desc, width, height, &cam, diag);
  if (err) return err;

  uint32_t nprims = nt + ns;
  uint32_t nnormals = 0, nlights = 0, nuvs = 0, cutouts = 0;
  for (uint32_t i = 0; i < nt; i++) {
    const ibpt_desc_triangle_t *t = &desc->triangles[i];
    if (t->material >= nm)
      return ibpt_diag_set(diag, IBPT_ESCENE, "triangles[%u]: material %u out of range", i,
                           t->material);
    nnormals += t->has_normals || t->has_uv ? 1u : 0u;
    nuvs += t->has_uv ? 1u : 0u;
    nlights += tri_emissive(desc, t) ? 1u : 0u;
    const ibpt_desc_pbr_t *p = desc_pbr_of(desc, t->material);
    if (p && (p->alpha_mode != IBPT_ALPHA_OPAQUE)) cutouts = 1;
    if (t->has_uv && !finite_n(&t->uv[0][0], 6))
      return ibpt_diag_set(diag, IBPT_ESCENE, "triangles[%u]: UVs not finite", i);
    if (t->has_tangents && !finite_n(&t->tangent[0][0], 12))
      return ibpt_diag_set(diag, IBPT_ESCENE, "triangles[%u]: tangents not finite", i);
  }
  uint32_t ntl = nlights; /* triangle lights come first */
  for (uint32_t i = 0; i < ns; i++) nlights += desc->spheres[i].emissive ? 1u : 0u;
  uint32_t narea = nlights;
  if (desc->num_lights > IBPT_SCENE_MAX_LIGHTS)
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "lights: %u exceed the cap of %u", desc->num_lights,
                         IBPT_SCENE_MAX_LIGHTS);
  nlights += desc->num_lights;
  const ibpt_desc_env_t *denv = &desc->env;
  int have_env = denv->type == IBPT_ENV_CONSTANT || denv->type == IBPT_ENV_MAP;
  uint32_t env_w = 0, env_h = 0;
  if (denv->type == IBPT_ENV_MAP) {
    env_w = denv->width;
    env_h = denv->height;
    if (env_w < 1 || env_h < 1 || env_w > IBPT_ENV_MAX_SIDE || env_h > IBPT_ENV_MAX_SIDE ||
        (uint64_t)env_w * env_h > IBPT_ENV_MAX_TEXELS || !denv->rgb)
      return ibpt_diag_set(diag, IBPT_ETOOBIG, "environment: a %ux%u map is outside the caps",
                           env_w, env_h);
  }
  uint32_t nenv_data = have_env && env_w ? (uint32_t)env_data_floats(env_w, env_h) : 0u;
  if (have_env) nlights++;

  ibpt_aabb_t *boxes = malloc(sizeof(*boxes) * nprims);
  if (!boxes) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  float extent = 0;
  for (uint32_t i = 0; i < nt; i++) {
    const ibpt_desc_triangle_t *t = &desc->triangles[i];
    for (int a = 0; a < 3; a++) {
      float lo = fminf(t->v[0][a], fminf(t->v[1][a], t->v[2][a]));
      float hi = fmaxf(t->v[0][a], fmaxf(t->v[1][a], t->v[2][a]));
      boxes[i].bmin[a] = lo;
      boxes[i].bmax[a] = hi;
      extent = fmaxf(extent, fmaxf(fabsf(lo), fabsf(hi)));
    }
  }
  for (uint32_t i = 0; i < ns; i++) {
    const ibpt_desc_sphere_t *s = &desc->spheres[i];
    for (int a = 0; a < 3; a++) {
      boxes[nt + i].bmin[a] = s->center[a] - s->radius;
      boxes[nt + i].bmax[a] = s->center[a] + s->radius;
      extent = fmaxf(extent, fabsf(s->center[a]) + s->radius);
    }
  }
  bvh2_node_t *nodes2 = NULL;
  uint32_t *order = NULL, nnodes2 = 0;
  err = ibpt_bvh_build(boxes, nprims, &nodes2, &nnodes2, &order);
  free(boxes);
  if (err) return ibpt_diag_set(diag, err, "BVH build: out of memory");
  ibpt_bvh_node_t *nodes = NULL;
  bvh_packet_t *packets = NULL;
  uint32_t nnodes = 0, stack = 0, npackets = 0;
  err = ibpt_bvh_collapse4(nodes2, nnodes2, &nodes, &nnodes, &stack, &packets, &npackets);
  free(nodes2);
  /* From here `order` holds the packets' lanes: IBPT_LEAF_LANES primitive
   * references per packet, IBPT_NO_INDEX in its unused lanes. */
  uint32_t *lanes = err ? NULL : malloc(sizeof(uint32_t) * IBPT_LEAF_LANES * (size_t)npackets);
  if (lanes) {
    for (uint32_t k = 0; k < npackets; k++)
      for (uint32_t i = 0; i < IBPT_LEAF_LANES; i++) {
        uint32_t p = i < packets[k].count ? order[packets[k].first + i] : UINT32_MAX;
        lanes[IBPT_LEAF_LANES * (size_t)k + i] =
            p == UINT32_MAX ? IBPT_NO_INDEX : p < nt ? p : ((p - nt) | IBPT_PRIM_SPHERE_BIT);
      }
  }
  free(packets);
  free(order);
  order = lanes;
  if (err || !lanes) {
    free(nodes);
    free(order);
    return ibpt_diag_set(diag, err ? err : IBPT_ENOMEM, "BVH build: out of memory");
  }
  if (stack + 1 > IBPT_BVH_STACK) {
    free(nodes);
    free(order);
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "scene: its BVH needs a traversal stack of %u, more than %u",
                         stack + 1, IBPT_BVH_STACK);
  }

  /* Textured emitters' subdivisions (their light indices, in triangle
   * order, are the first ntl). */
  uint32_t *cells = calloc(ntl ? ntl : 1u, sizeof(uint32_t));
  uint32_t *light_tri = calloc(ntl ? ntl : 1u, sizeof(uint32_t));
  if (!cells || !light_tri) {
    free(cells);
    free(light_tri);
    free(nodes);
    free(order);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  uint32_t ndist = emitter_plan(desc, cells, ntl);

  /* Lay the sections out, each at a 16-byte-aligned offset. */
  ibpt_scene_header_t h;
  memset(&h, 0, sizeof(h));
  uint64_t off = align16(sizeof(h));
  uint64_t count[IBPT_BLOB_NUM_SECTIONS] = {0}; /* elements per section */
  count[IBPT_BLOB_SEC_materials] = nm;
  count[IBPT_BLOB_SEC_triangles] = nt;
  count[IBPT_BLOB_SEC_normals] = nnormals;
  count[IBPT_BLOB_SEC_spheres] = ns;
  count[IBPT_BLOB_SEC_nodes] = nnodes;
  count[IBPT_BLOB_SEC_leaves] = npackets;
  count[IBPT_BLOB_SEC_lights] = nlights;
  count[IBPT_BLOB_SEC_env_data] = nenv_data;
  count[IBPT_BLOB_SEC_pbr] = desc->num_pbr;
  count[IBPT_BLOB_SEC_textures] = desc->num_textures;
  count[IBPT_BLOB_SEC_texels] = texel_bytes;
  count[IBPT_BLOB_SEC_uvs] = nuvs;
  count[IBPT_BLOB_SEC_light_dist] = ndist;
  /* The BVH's nodes and leaf packets start on a 64-byte line (the
   * device buffer's base is aligned at least so): a 128-byte node is then
   * two cache lines, not three, for every ray that reads it. */
#define IBPT_BLOB_LAYOUT_(name, type, num)                                \
  h.num = (uint32_t)count[IBPT_BLOB_SEC_##name];                          \
  if (IBPT_BLOB_SEC_##name == IBPT_BLOB_SEC_nodes ||                      \
      IBPT_BLOB_SEC_##name == IBPT_BLOB_SEC_leaves)                       \
    off = (off + 63u) & ~(uint64_t)63u;                                   \
  h.off_##name = (uint32_t)off;                                           \
  off = (off + count[IBPT_BLOB_SEC_##name] * sizeof(type) + 15u) & ~(uint64_t)15u;
  IBPT_BLOB_SECTIONS(IBPT_BLOB_LAYOUT_)
#undef IBPT_BLOB_LAYOUT_
  if (off > IBPT_SCENE_BLOB_MAX) {
    free(cells);
    free(light_tri);
    free(nodes);
    free(order);
    return ibpt_diag_set(diag, IBPT_ETOOBIG,
                         "scene: compiled size %llu bytes exceeds the cap",
                         (unsigned long long)off);
  }
  char *base = calloc(1, (size_t)off);
  if (!base) {
    free(cells);
    free(light_tri);
    free(nodes);
    free(order);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  h.magic = IBPT_SCENE_MAGIC;
  h.version = IBPT_SCENE_VERSION;
  h.total_size = (uint32_t)off;
  h.max_depth = desc->max_depth;
  h.rr_depth = desc->rr_depth;
  h.scene_extent = extent;
  h.camera = cam;
  h.flags = cutouts ? IBPT_SCENE_FLAG_CUTOUTS : 0u;
  compile_pbr(desc, &h, base);
  {
    /* The bounding sphere: around the primitives' box and the lens, a
     * little larger so that the emitting disk lies outside everything. */
    float lo[3], hi[3];
    for (int a = 0; a < 3; a++) {
      lo[a] = cam.origin[a] - cam.aperture_radius;
      hi[a] = cam.origin[a] + cam.aperture_radius;
    }
    for (uint32_t i = 0; i < nt; i++)
      for (int v = 0; v < 3; v++)
        for (int a = 0; a < 3; a++) {
          lo[a] = fminf(lo[a], desc->triangles[i].v[v][a]);
          hi[a] = fmaxf(hi[a], desc->triangles[i].v[v][a]);
        }
    for (uint32_t i = 0; i < ns; i++)
      for (int a = 0; a < 3; a++) {
        lo[a] = fminf(lo[a], desc->spheres[i].center[a] - desc->spheres[i].radius);
        hi[a] = fmaxf(hi[a], desc->spheres[i].center[a] + desc->spheres[i].radius);
      }
    double r2 = 0;
    for (int a = 0; a < 3; a++) {
      h.bound_center[a] = 0.5f * (lo[a] + hi[a]);
      double d = 0.5 * ((double)hi[a] - lo[a]);
      r2 += d * d;
    }
    h.bound_radius = (float)(sqrt(r2) * 1.01 + 1e-3 * (1.0 + extent));
  }

  ibpt_material_t *mats = (ibpt_material_t *)(base + h.off_materials);
  memcpy(mats, desc->materials, sizeof(*mats) * nm);
  for (uint32_t i = 0; i < nm; i++)
    if (mats[i].type != IBPT_MAT_PBR) mats[i].pbr = IBPT_NO_INDEX;
  ibpt_tri_uv_t *uvs = (ibpt_tri_uv_t *)(base + h.off_uvs);
  uint32_t iu = 0;
  ibpt_triangle_t *tris = (ibpt_triangle_t *)(base + h.off_triangles);
  ibpt_tri_normals_t *norms = (ibpt_tri_normals_t *)(base + h.off_normals);
  ibpt_sphere_t *sph = (ibpt_sphere_t *)(base + h.off_spheres);
  ibpt_light_t *lights = (ibpt_light_t *)(base + h.off_lights);
  ibpt_bvh_leaf_t *leaves = (ibpt_bvh_leaf_t *)(base + h.off_leaves);

  uint32_t in = 0, il = 0;
  double total_power = 0;
  for (uint32_t i = 0; i < nt; i++) {
    const ibpt_desc_triangle_t *t = &desc->triangles[i];
    ibpt_triangle_t *o = &tris[i];
    memcpy(o->v0, t->v[0], sizeof(o->v0));
    sub3(o->e1, t->v[1], t->v[0]);
    sub3(o->e2, t->v[2], t->v[0]);
    o->material = t->material;
    o->normals = IBPT_NO_INDEX;
    o->light = IBPT_NO_INDEX;
    if (t->has_normals || t->has_uv) {
      if (t->has_normals) {
        memcpy(norms[in].n, t->n, sizeof(norms[in].n));
      } else {
        float gn[3];
        cross3(gn, o->e1, o->e2);
        if (normalize3(gn) != 0) gn[0] = gn[1] = 0, gn[2] = 1;
        for (int v = 0; v < 3; v++) memcpy(norms[in].n[v], gn, sizeof(gn));
      }
      norms[in].uv = IBPT_NO_INDEX;
      if (t->has_uv) {
        compile_uv(t, &uvs[iu]);
        norms[in].uv = iu++;
      }
      o->normals = in++;
    }
    if (tri_emissive(desc, t)) {
      float cr[3];
      cross3(cr, o->e1, o->e2);
      ibpt_light_t *l = &lights[il];
      float em[3];
      tri_emission(desc, t, em);
      memcpy(l->emission, em, sizeof(l->emission));
      l->prim = i;
      l->flags = tri_two_sided(desc, t) ? IBPT_LIGHT_FLAG_TWO_SIDED : 0u;
      l->area = 0.5f * len3(cr);
      total_power += (double)luminance(em) * l->area * M_PI;
      light_tri[il] = i;
      o->light = il++;
    }
  }
  for (uint32_t i = 0; i < ns; i++) {
    const ibpt_desc_sphere_t *s = &desc->spheres[i];
    ibpt_sphere_t *o = &sph[i];
    memcpy(o->center, s->center, sizeof(o->center));
    o->radius = s->radius;
    o->material = s->material;
    o->flip = s->flip ? 1u : 0u;
    o->light = IBPT_NO_INDEX;
    if (s->emissive) {
      ibpt_light_t *l = &lights[il];
      memcpy(l->emission, s->emission, sizeof(l->emission));
      l->prim = i | IBPT_PRIM_SPHERE_BIT;
      l->flags = s->two_sided ? IBPT_LIGHT_FLAG_TWO_SIDED : 0u;
      l->area = 4.0f * (float)M_PI * s->radius * s->radius;
      total_power += (double)luminance(s->emission) * l->area * M_PI;
      o->light = il++;
    }
  }
  for (uint32_t i = 0; i < nlights; i++) {
    if (i >= narea) lights[i].prim = IBPT_NO_INDEX;
    lights[i].type = i < narea ? IBPT_LIGHT_AREA : IBPT_LIGHT_POINT;
  }
  /* Power of the others: point, 4 pi I; spot, I times its cone's solid
   * angle; directional and environment, what crosses the disk of the
   * bounding sphere. Any positive choice keeps the estimate unbiased;
   * these make the choice follow the light's share of the image. */
  double *power = calloc(nlights ? nlights : 1u, sizeof(double));
  if (!power) {
    free(cells);
    free(light_tri);
    free(base);
    free(nodes);
    free(order);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  double disk = M_PI * (double)h.bound_radius * h.bound_radius;
  for (uint32_t i = 0; i < nlights; i++) {
    power[i] = (double)luminance(lights[i].emission) * lights[i].area * M_PI;
    lights[i].dist = IBPT_NO_INDEX;
  }
  /* Textured emitters: their cells, CDFs and power (the sections they
   * read are written; the view needs the header). */
  memcpy(base, &h, sizeof(h));
  if (emitter_build(desc, base, cells, light_tri, ntl, power) != 0) {
    free(power);
    free(base);
    free(nodes);
    free(order);
    free(cells);
    free(light_tri);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  free(cells);
  free(light_tri);
  /* A two-sided emitter sends the same radiance out of both faces. */
  for (uint32_t i = 0; i < narea; i++)
    if (lights[i].flags & IBPT_LIGHT_FLAG_TWO_SIDED) power[i] *= 2.0;
  for (uint32_t k = 0; k < desc->num_lights; k++) {
    const ibpt_desc_light_t *d = &desc->lights[k];
    ibpt_light_t *l = &lights[narea + k];
    l->type = d->type;
    memcpy(l->emission, d->emission, sizeof(l->emission));
    memcpy(l->pos, d->pos, sizeof(l->pos));
    memcpy(l->dir, d->dir, sizeof(l->dir));
    l->cos_outer = d->cos_outer;
    l->cos_blend = d->cos_blend;
    double li = luminance(d->emission);
    if (d->type == IBPT_LIGHT_POINT) power[narea + k] = 4 * M_PI * li;
    else if (d->type == IBPT_LIGHT_SPOT) power[narea + k] = 2 * M_PI * (1.0 - d->cos_outer) * li;
    else power[narea + k] = disk * li;
  }
  if (have_env) {
    uint32_t ei = nlights - 1;
    ibpt_light_t *l = &lights[ei];
    l->type = IBPT_LIGHT_ENV;
    l->emission[0] = l->emission[1] = l->emission[2] = 1.0f;
    ibpt_env_t *e = &h.env;
    e->type = denv->type;
    e->light = ei;
    e->width = env_w;
    e->height = env_h;
    memcpy(e->radiance, denv->radiance, sizeof(e->radiance));
    double rot = (double)denv->rotation_degrees * M_PI / 180.0;
    e->cos_rot = (float)cos(rot);
    e->sin_rot = (float)sin(rot);
    double integral;
    if (env_w) {
      float *data = (float *)(base + h.off_env_data);
      memcpy(data, denv->rgb, sizeof(float) * 3u * env_w * env_h);
      if (env_build_cdfs(e, data, &integral) != 0) {
        free(power);
        free(base);
        free(nodes);
        free(order);
        return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
      }
    } else {
      integral = 4 * M_PI * luminance(denv->radiance);
    }
    power[ei] = disk * integral;
  }
  total_power = 0;
  for (uint32_t i = 0; i < nlights; i++) total_power += power[i];
  /* Choice probabilities in proportion to power, as a CDF. */
  double acc = 0;
  for (uint32_t i = 0; i < nlights; i++) {
    double p = power[i];
    lights[i].pdf_select = total_power > 0 ? (float)(p / total_power) : 0;
    acc += p;
    lights[i].cdf = total_power > 0 ? (float)(acc / total_power) : 0;
  }
  if (nlights > 0 && total_power > 0) lights[nlights - 1].cdf = 1.0f;
  for (uint32_t i = 0; i < nlights; i++)
    if (!lights[i].cells)
      lights[i].peak = fmaxf(lights[i].emission[0], fmaxf(lights[i].emission[1], lights[i].emission[2]));
  h.total_power = (float)total_power;
  free(power);
  /* Which area lights (and environment) keep the LT pass's path of one
   * segment. */
  if (have_env) ibpt_scene_direct_le_env(&lights[nlights - 1], h.env.type, &h.camera);
  if (ibpt_scene_direct_le_rule(lights, narea, tris, sph, &h.camera) != 0) {
    free(base);
    free(nodes);
    free(order);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }

  memcpy(base + h.off_nodes, nodes, sizeof(*nodes) * nnodes);
  for (uint32_t k = 0; k < npackets; k++) {
    ibpt_bvh_leaf_t *lf = &leaves[k];
    for (uint32_t i = 0; i < IBPT_LEAF_LANES; i++) {
      uint32_t p = order[IBPT_LEAF_LANES * (size_t)k + i];
      lf->prim[i] = p;
      /* Spheres and empty lanes keep the calloc's zeros: no triangle. */
      if (p == IBPT_NO_INDEX || (p & IBPT_PRIM_SPHERE_BIT)) continue;
      const ibpt_triangle_t *t = &tris[p];
      lf->v0x[i] = t->v0[0], lf->v0y[i] = t->v0[1], lf->v0z[i] = t->v0[2];
      lf->e1x[i] = t->e1[0], lf->e1y[i] = t->e1[1], lf->e1z[i] = t->e1[2];
      lf->e2x[i] = t->e2[0], lf->e2y[i] = t->e2[1], lf->e2z[i] = t->e2[2];
    }
  }
  free(nodes);
  free(order);
  memcpy(base, &h, sizeof(h));
  blob->base = base;
  blob->len = (size_t)off;
  return 0;
}

int ibpt_scene_load_blob(const char *path, uint32_t width, uint32_t height, ibpt_buf_t *blob,
                         char *name, size_t name_len, ibpt_diag_t *diag) {
  return ibpt_scene_compile_frame(path, NULL, width, height, blob, name, name_len, diag);
}

int ibpt_scene_compile_frame(const char *path, const ibpt_scene_frame_t *frame, uint32_t width, uint32_t height,
                             ibpt_buf_t *blob, char *name, size_t name_len, ibpt_diag_t *diag) {
  blob->base = NULL;
  blob->len = 0;
  ibpt_scene_desc_t desc;
  int err = ibpt_scene_load_frame(path, frame, &desc, diag);
  if (err) return err;
  if (name && name_len) snprintf(name, name_len, "%s", desc.name[0] ? desc.name : path);
  /* The readers' warnings (a glTF feature that is not rendered, once each)
   * go to stderr: the terminal of ibpt-render, the import.log of a job. */
  for (const char *w = desc.warnings, *e; w && (e = strchr(w, '\n')) != NULL; w = e + 1)
    fprintf(stderr, "warning: %.*s\n", (int)(e - w), w);
  err = ibpt_scene_compile(&desc, width, height, blob, diag);
  ibpt_scene_desc_free(&desc);
  return err;
}
