/*
 * Helpers shared by the benchmark programs (not tests).
 */
#ifndef IBPT_BENCH_UTIL_H
#define IBPT_BENCH_UTIL_H

#include <stdio.h>
#include <string.h>

#include "ibpt/device.h"

/* A local render of a compiled scene with the scene's Russian roulette:
 * `spp` samples per technique, the PT multiplier map's K (`boost`, 0:
 * none) and --ratio auto when `ratio_auto`. Prints the reason of a
 * failure; returns the render's code. */
static inline int bench_render(ibpt_device_t **devs, int n, const ibpt_buf_t *blob,
                               ibpt_technique_t tech, uint32_t spp, uint32_t seed,
                               uint32_t boost, int ratio_auto, ibpt_render_result_t *r) {
  ibpt_render_opts_t o;
  memset(&o, 0, sizeof(o));
  o.technique = tech;
  o.spp = spp;
  o.seed = seed;
  o.pt_boost = boost;
  o.ratio_auto = ratio_auto;
  o.rr_depth_override = UINT32_MAX;
  ibpt_diag_t diag;
  int err = ibpt_render_local(devs, n, blob->base, blob->len, &o, r, &diag);
  if (err) fprintf(stderr, "render: %s\n", diag.msg);
  return err;
}

/* Squared error per pixel of `img` against `ref` (both npix * 3
 * floats), the mean over the channels, into e[npix]. */
static inline void bench_pixel_errors(const float *img, const float *ref, size_t npix, double *e) {
  for (size_t i = 0; i < npix; i++) {
    e[i] = 0;
    for (int c = 0; c < 3; c++) {
      double d = (double)img[3 * i + c] - ref[3 * i + c];
      e[i] += d * d / 3;
    }
  }
}

#endif
