/*
 * The convergence benchmark's image regions (bench/convergence.c), shared
 * with bench/ratio_split.c so that both judge the same pixels:
 *   lt      the LT-carried caustic: the reference's LT layer holds >= 90%
 *           of the pixel;
 *   focus   outside lt, a pixel that sees a mirror or glass first, inside
 *           the box, at least FOCUS_GAIN (IBPT_FOCUS_GAIN) times as bright
 *           as the median diffuse-first pixel (a caustic seen through it);
 *   caustic lt + focus; all; other (all but caustic).
 */
#ifndef IBPT_BENCH_REGIONS_H
#define IBPT_BENCH_REGIONS_H

#include <stdint.h>
#include <stdlib.h>

#include "ibpt/device.h"

enum { R_LT, R_FOCUS, R_CAUSTIC, R_ALL, R_OTHER, NREG };
static const char *const reg_name[NREG] = {"lt", "focus", "caustic", "all", "other"};

/* A focus pixel is this many times brighter than the median diffuse-first
 * pixel: a caustic, not the walls and floor a glass or mirror shows. */
#define FOCUS_GAIN 3.0
static inline double focus_gain(void) {
  const char *g = getenv("IBPT_FOCUS_GAIN");
  return g ? atof(g) : FOCUS_GAIN;
}

static inline double bench_lum(const float *c) { return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]; }

static inline int bench_cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

/* Sets reg[i] to the regions pixel i is in (bit g for region g) from the
 * reference `ref` and its LT layer `ref_lt` (RGB, w x h), the map's pixel
 * classes `cls` and the focus box {x0, y0, x1, y1}; returns the median
 * diffuse-first luminance (0 if none, or out of memory). */
static inline double bench_regions(uint32_t w, uint32_t h, const float *ref, const float *ref_lt,
                                   const uint8_t *cls, const int box[4], uint8_t *reg) {
  size_t npix = (size_t)w * h, ndiffuse = 0;
  double *lums = malloc(sizeof(double) * npix), diffuse_lum = 0;
  for (size_t i = 0; lums && i < npix; i++)
    if (cls[i] == IBPT_PT_CLASS_DIFFUSE) lums[ndiffuse++] = bench_lum(&ref[3 * i]);
  if (ndiffuse) {
    qsort(lums, ndiffuse, sizeof(double), bench_cmp_double);
    diffuse_lum = lums[ndiffuse / 2];
  }
  free(lums);
  for (size_t i = 0; i < npix; i++) {
    double tot = ref[3 * i] + ref[3 * i + 1] + ref[3 * i + 2];
    double lt = ref_lt[3 * i] + ref_lt[3 * i + 1] + ref_lt[3 * i + 2];
    int in_lt = tot > 1e-4 && lt >= 0.9 * tot;
    int x = (int)(i % w), y = (int)(i / w);
    int in_focus = !in_lt && cls[i] != IBPT_PT_CLASS_DIFFUSE && x >= box[0] && x < box[2] && y >= box[1] &&
                   y < box[3] && bench_lum(&ref[3 * i]) >= focus_gain() * diffuse_lum;
    reg[i] = (uint8_t)(in_lt << R_LT | in_focus << R_FOCUS | (in_lt || in_focus) << R_CAUSTIC | 1 << R_ALL |
                       !(in_lt || in_focus) << R_OTHER);
  }
  return diffuse_lum;
}

#endif
