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
