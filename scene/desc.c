/*
 * The scene description: growable arrays of world-space triangles and
 * spheres, capped at IBPT_SCENE_MAX_TRIANGLES and IBPT_SCENE_MAX_SPHERES.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "internal.h"

/* First capacity of an array: small scenes (a Cornell box is 12 triangles
 * and two spheres) then need one allocation. */
#define DESC_INITIAL_CAP 16u

/*
 * Makes room for one more element in `*arr` (`num` used of `*cap`, each
 * `elem` bytes), doubling the capacity up to `max`. Returns 0,
 * IBPT_ETOOBIG when `num` has reached `max`, or IBPT_ENOMEM.
 */
static int grow(void **arr, uint32_t num, uint32_t *cap, uint32_t max,
                size_t elem) {
  if (num < *cap) return 0;
  if (num >= max) return IBPT_ETOOBIG;
  uint32_t want = *cap ? *cap : DESC_INITIAL_CAP;
  while (want <= num) want = want > max / 2 ? max : want * 2;
  if (want > max) want = max;
  void *p = realloc(*arr, (size_t)want * elem);
  if (p == NULL) return IBPT_ENOMEM;
  *arr = p;
  *cap = want;
  return 0;
}

/*
 * Frees the description's arrays and zeroes it, so that freeing twice or
 * freeing a zeroed description is harmless. NULL-safe.
 */
void ibpt_scene_desc_free(ibpt_scene_desc_t *desc) {
  if (desc == NULL) return;
  free(desc->materials);
  free(desc->material_names);
  free(desc->triangles);
  free(desc->spheres);
  free(desc->lights);
  free(desc->env.rgb);
  free(desc->warnings);
  free(desc->pbr);
  for (uint32_t i = 0; i < desc->num_textures; i++) free(desc->textures[i].texels);
  free(desc->textures);
  memset(desc, 0, sizeof(*desc));
}

/*
 * Copies `*tri` to the end of the description's triangle array, growing
 * it. Returns 0, IBPT_EINVAL for NULL arguments, IBPT_ETOOBIG when the
 * description already holds IBPT_SCENE_MAX_TRIANGLES triangles, or
 * IBPT_ENOMEM; on failure the description is unchanged.
 */
int ibpt_scene_desc_add_triangle(ibpt_scene_desc_t *desc,
                                 const ibpt_desc_triangle_t *tri) {
  if (desc == NULL || tri == NULL) return IBPT_EINVAL;
  void *arr = desc->triangles;
  int err = grow(&arr, desc->num_triangles, &desc->cap_triangles,
                 IBPT_SCENE_MAX_TRIANGLES, sizeof(*tri));
  desc->triangles = arr;
  if (err) return err;
  desc->triangles[desc->num_triangles++] = *tri;
  return 0;
}

/*
 * Copies `*sphere` to the end of the description's sphere array, growing
 * it. Returns 0, IBPT_EINVAL for NULL arguments, IBPT_ETOOBIG when the
 * description already holds IBPT_SCENE_MAX_SPHERES spheres, or
 * IBPT_ENOMEM; on failure the description is unchanged.
 */
int ibpt_scene_desc_add_sphere(ibpt_scene_desc_t *desc,
                               const ibpt_desc_sphere_t *sphere) {
  if (desc == NULL || sphere == NULL) return IBPT_EINVAL;
  void *arr = desc->spheres;
  int err = grow(&arr, desc->num_spheres, &desc->cap_spheres,
                 IBPT_SCENE_MAX_SPHERES, sizeof(*sphere));
  desc->spheres = arr;
  if (err) return err;
  desc->spheres[desc->num_spheres++] = *sphere;
  return 0;
}

/* Warnings kept per scene: a few hundred lines of text is plenty to name
 * every unsupported feature once; more are dropped. */
#define DESC_WARNINGS_MAX (64u << 10)

/* Appends a warning line unless it is there already; see internal.h. */
void ibpt_scene_desc_warn(ibpt_scene_desc_t *desc, const char *fmt, ...) {
  char line[IBPT_WHY_MAX];
  va_list ap;
  va_start(ap, fmt);
  int n = vsnprintf(line, sizeof(line) - 1, fmt, ap);
  va_end(ap);
  if (n < 0) return;
  size_t len = strlen(line);
  line[len++] = '\n';
  line[len] = '\0';
  if (desc->warnings != NULL) {
    for (const char *p = desc->warnings; p < desc->warnings + desc->warnings_len;) {
      const char *e = memchr(p, '\n', (size_t)(desc->warnings + desc->warnings_len - p));
      if (e == NULL) break;
      if ((size_t)(e - p + 1) == len && memcmp(p, line, len) == 0) return;
      p = e + 1;
    }
  }
  if (desc->warnings_len + len + 1 > DESC_WARNINGS_MAX) return;
  char *w = realloc(desc->warnings, desc->warnings_len + len + 1);
  if (w == NULL) return;
  memcpy(w + desc->warnings_len, line, len + 1);
  desc->warnings = w;
  desc->warnings_len += len;
}

/* Spot cone from glTF's half-angles, as Blender imports them: spot_size =
 * 2 outer, spot_blend = 1 - inner / outer, and Cycles smooths over
 * (1 - cos(outer)) * spot_blend in cosine. */
void ibpt_light_spot_cone(double outer_deg, double inner_deg, ibpt_desc_light_t *light) {
  double co = cos(outer_deg * (3.14159265358979323846 / 180.0));
  light->cos_outer = (float)co;
  light->cos_blend = (float)((1.0 - co) * (1.0 - inner_deg / outer_deg));
}

/*
 * Fills `*pbr` with the glTF defaults (see scene.h). NULL-safe.
 */
void ibpt_desc_pbr_init(ibpt_desc_pbr_t *pbr) {
  if (pbr == NULL) return;
  memset(pbr, 0, sizeof(*pbr));
  for (int i = 0; i < 4; i++) pbr->base_color[i] = 1.0f;
  pbr->metallic = 1.0f;
  pbr->roughness = 1.0f;
  pbr->emissive_strength = 1.0f;
  pbr->ior = 1.5f;
  pbr->alpha_mode = IBPT_ALPHA_OPAQUE;
  pbr->alpha_cutoff = 0.5f;
  pbr->normal_scale = 1.0f;
  ibpt_desc_texref_t *refs[] = {&pbr->base_color_tex, &pbr->metallic_roughness_tex,
                                &pbr->normal_tex, &pbr->emissive_tex, &pbr->transmission_tex};
  for (size_t i = 0; i < sizeof(refs) / sizeof(refs[0]); i++) {
    refs[i]->texture = IBPT_NO_INDEX;
    refs[i]->wrap_s = refs[i]->wrap_t = IBPT_WRAP_REPEAT;
    refs[i]->scale[0] = refs[i]->scale[1] = 1.0f;
  }
}

/* 1 when `x` is finite and within [lo, hi]. */
static int in_range(float x, float lo, float hi) {
  return isfinite(x) && x >= lo && x <= hi;
}

/* 1 when a texture reference is well formed against `num_textures`. */
static int texref_ok(const ibpt_desc_texref_t *r, uint32_t num_textures) {
  /* Transforms beyond this are nonsense, and keep the kernel's float
   * arithmetic on UVs far from overflow. */
  const float big = 1e6f;
  return (r->texture == IBPT_NO_INDEX || r->texture < num_textures) && r->uv_set == 0 && r->wrap_s < IBPT_WRAP_MODES &&
         r->wrap_t < IBPT_WRAP_MODES && in_range(r->offset[0], -big, big) &&
         in_range(r->offset[1], -big, big) && in_range(r->scale[0], -big, big) &&
         in_range(r->scale[1], -big, big) && in_range(r->rotation, -big, big);
}

/*
 * 1 when every field of `p` is in range (see ibpt_scene_desc_add_pbr);
 * shared with the blob compiler.
 */
int ibpt_desc_pbr_ok(const ibpt_desc_pbr_t *p, uint32_t num_textures) {
  /* Emission beyond this overflows float in the power sums. */
  const float emax = 1e12f;
  for (int i = 0; i < 4; i++)
    if (!in_range(p->base_color[i], 0.0f, 1.0f)) return 0;
  for (int i = 0; i < 3; i++)
    if (!in_range(p->emissive[i], 0.0f, 1.0f)) return 0;
  return in_range(p->metallic, 0.0f, 1.0f) && in_range(p->roughness, 0.0f, 1.0f) &&
         in_range(p->emissive_strength, 0.0f, emax) && in_range(p->transmission, 0.0f, 1.0f) &&
         in_range(p->ior, 1.0f, 10.0f) && p->alpha_mode < IBPT_ALPHA_MODES &&
         in_range(p->alpha_cutoff, 0.0f, 1.0f) && (p->double_sided == 0 || p->double_sided == 1) &&
         (p->emissive_two_sided == 0 || p->emissive_two_sided == 1) &&
         in_range(p->normal_scale, -1e3f, 1e3f) && texref_ok(&p->base_color_tex, num_textures) &&
         texref_ok(&p->metallic_roughness_tex, num_textures) &&
         texref_ok(&p->normal_tex, num_textures) && texref_ok(&p->emissive_tex, num_textures) &&
         texref_ok(&p->transmission_tex, num_textures);
}

/*
 * Appends a PBR material and its material entry (type IBPT_MAT_PBR,
 * `pbr` the PBR index). Returns 0, IBPT_EINVAL, IBPT_ETOOBIG or
 * IBPT_ENOMEM; on failure the description is unchanged.
 */
int ibpt_scene_desc_add_pbr(ibpt_scene_desc_t *desc, const char *name,
                            const ibpt_desc_pbr_t *pbr, uint32_t *index) {
  if (desc == NULL || name == NULL || pbr == NULL) return IBPT_EINVAL;
  size_t len = strlen(name);
  if (len >= IBPT_SCENE_MAX_NAME || !ibpt_desc_pbr_ok(pbr, desc->num_textures))
    return IBPT_EINVAL;
  if (desc->num_materials >= IBPT_SCENE_MAX_MATERIALS) return IBPT_ETOOBIG;
  /* The material and name arrays share cap_materials: grow both before
   * committing either. */
  uint32_t cap = desc->cap_materials < desc->num_materials ? desc->num_materials
                                                           : desc->cap_materials;
  uint32_t cap_names = cap;
  void *mats = desc->materials, *names = desc->material_names, *pbrs = desc->pbr;
  int err = grow(&mats, desc->num_materials, &cap, IBPT_SCENE_MAX_MATERIALS,
                 sizeof(*desc->materials));
  desc->materials = mats;
  if (err) return err;
  err = grow(&names, desc->num_materials, &cap_names, IBPT_SCENE_MAX_MATERIALS,
             sizeof(*desc->material_names));
  desc->material_names = names;
  if (err) return err;
  desc->cap_materials = cap < cap_names ? cap : cap_names;
  err = grow(&pbrs, desc->num_pbr, &desc->cap_pbr, IBPT_SCENE_MAX_PBR, sizeof(*pbr));
  desc->pbr = pbrs;
  if (err) return err;
  uint32_t mi = desc->num_materials;
  ibpt_material_t *m = &desc->materials[mi];
  memset(m, 0, sizeof(*m));
  m->type = IBPT_MAT_PBR;
  for (int i = 0; i < 3; i++) m->reflectance[i] = pbr->base_color[i];
  m->ior = pbr->ior;
  m->roughness = pbr->roughness;
  m->metallic = pbr->metallic;
  m->transmission = pbr->transmission;
  m->pbr = desc->num_pbr;
  memcpy(desc->material_names[mi], name, len + 1);
  desc->pbr[desc->num_pbr++] = *pbr;
  desc->num_materials++;
  if (index) *index = mi;
  return 0;
}

/*
 * Appends a copy of `*tex` (texels included). Returns 0, IBPT_EINVAL,
 * IBPT_ETOOBIG or IBPT_ENOMEM; on failure the description is unchanged.
 */
int ibpt_scene_desc_add_texture(ibpt_scene_desc_t *desc, const ibpt_desc_texture_t *tex,
                                uint32_t *index) {
  if (desc == NULL || tex == NULL || tex->texels == NULL) return IBPT_EINVAL;
  uint32_t bpt = ibpt_texture_texel_bytes(tex->format);
  if (bpt == 0 || tex->width == 0 || tex->height == 0) return IBPT_EINVAL;
  if (tex->width > IBPT_TEX_MAX_SIDE || tex->height > IBPT_TEX_MAX_SIDE) return IBPT_ETOOBIG;
  uint64_t bytes = (uint64_t)tex->width * tex->height * bpt;
  if (desc->texel_bytes + bytes > IBPT_SCENE_TEXEL_BYTES_MAX) return IBPT_ETOOBIG;
  void *arr = desc->textures;
  int err = grow(&arr, desc->num_textures, &desc->cap_textures, IBPT_SCENE_MAX_TEXTURES,
                 sizeof(*tex));
  desc->textures = arr;
  if (err) return err;
  void *copy = malloc((size_t)bytes);
  if (copy == NULL) return IBPT_ENOMEM;
  memcpy(copy, tex->texels, (size_t)bytes);
  ibpt_desc_texture_t *t = &desc->textures[desc->num_textures];
  *t = *tex;
  t->texels = copy;
  desc->texel_bytes += bytes;
  if (index) *index = desc->num_textures;
  desc->num_textures++;
  return 0;
}

/*
 * Appends `*pbr` to the PBR table only (the parser owns the material
 * array) and stores its index. Returns 0, IBPT_ETOOBIG or IBPT_ENOMEM.
 */
int ibpt_desc_pbr_push(ibpt_scene_desc_t *desc, const ibpt_desc_pbr_t *pbr, uint32_t *index) {
  void *arr = desc->pbr;
  int err = grow(&arr, desc->num_pbr, &desc->cap_pbr, IBPT_SCENE_MAX_PBR, sizeof(*pbr));
  desc->pbr = arr;
  if (err) return err;
  *index = desc->num_pbr;
  desc->pbr[desc->num_pbr++] = *pbr;
  return 0;
}
