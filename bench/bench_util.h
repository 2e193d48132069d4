/*
 * Helpers shared by the benchmark programs (not tests).
 */
#ifndef IBPT_BENCH_UTIL_H
#define IBPT_BENCH_UTIL_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ibpt/device.h"
#include "ibpt/scene.h"

/* Monotonic wall-clock seconds. */
static inline double bench_wall_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* CPU seconds of the whole process (every thread: PoCL's workers and the
 * map's included); on a machine shared with other work a variant's CPU
 * time moves much less than its wall time. */
static inline double bench_cpu_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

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

/* Loads and compiles a scene at the film size of $IBPT_CONV_SIZE=WxH (the
 * scene's without it) into `blob` and its name. Prints the reason of a
 * failure; returns 0, 2 (a malformed size) or 1. */
static inline int bench_load_scene(const char *path, ibpt_buf_t *blob, char *name,
                                   size_t name_len) {
  unsigned sw = 0, sh = 0;
  const char *size = getenv("IBPT_CONV_SIZE");
  if (size && sscanf(size, "%ux%u", &sw, &sh) != 2) return 2;
  ibpt_diag_t diag;
  if (ibpt_scene_load_blob(path, sw, sh, blob, name, name_len, &diag)) {
    fprintf(stderr, "%s: %s\n", path, diag.msg);
    return 1;
  }
  return 0;
}

/* Opens up to `max` devices with the given extra kernel options in
 * $IBPT_KERNEL_DEFINES (NULL: none; the program is built, or taken from
 * the cache, at open); returns how many opened. */
static inline int bench_open_devices(const char *defines, ibpt_device_t **devs, int max) {
  if (defines)
    setenv("IBPT_KERNEL_DEFINES", defines, 1);
  else
    unsetenv("IBPT_KERNEL_DEFINES");
  ibpt_device_info_t *infos;
  int n = 0, open = 0;
  ibpt_diag_t diag;
  if (ibpt_device_list(&infos, &n, &diag)) return 0;
  free(infos);
  for (int i = 0; i < n && open < max; i++)
    if (ibpt_device_open(i, &devs[open], &diag) == 0) open++;
  return open;
}

/* For the programs that run the kernels' path code on the host
 * (regen_model, path_stats): loads SCENE.json at WxH (0: its own size)
 * into *blob and the pass parameters of `spp` samples of seed 1 with the
 * scene's depths and counts n_PT = n_LT = 1 into *pp. Prints the reason
 * of a failure; returns 0 or 1. */
static inline int bench_host_scene(const char *path, uint32_t w, uint32_t h, uint32_t spp,
                                   ibpt_buf_t *blob, char *name, size_t name_len,
                                   ibpt_pass_params_t *pp) {
  ibpt_diag_t d;
  memset(&d, 0, sizeof(d));
  if (ibpt_scene_load_blob(path, w, h, blob, name, name_len, &d)) {
    fprintf(stderr, "%s\n", d.msg);
    return 1;
  }
  const ibpt_scene_header_t *hd = (const void *)blob->base;
  memset(pp, 0, sizeof(*pp));
  pp->seed = 1;
  pp->sample_count = spp;
  pp->width = hd->camera.width;
  pp->height = hd->camera.height;
  pp->max_depth = hd->max_depth;
  pp->rr_depth = hd->rr_depth;
  pp->n_pt = 1;
  pp->n_lt = 1;
  return 0;
}

#endif
