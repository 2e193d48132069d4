/*
 * Test helpers for whole renders: loading a scene into a blob, opening
 * PoCL devices, rendering, and batch-means statistics.
 */
#ifndef IBPT_TEST_RENDER_UTIL_H
#define IBPT_TEST_RENDER_UTIL_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "bsdf/bsdf.h"
#include "camera/camera.h"
#include "ibpt/scene.h"
#include "ibpt/device.h"
#include "integrator/surface.h"
#include "test_util.h"

/* Loads and compiles a scene file (width/height 0 keep the scene's). */
static inline int load_blob(const char *path, uint32_t w, uint32_t h, ibpt_buf_t *blob) {
  ibpt_diag_t diag = {{0}};
  int err = ibpt_scene_load_blob(path, w, h, blob, NULL, 0, &diag);
  if (err) fprintf(stderr, "%s: %s\n", path, diag.msg);
  return err;
}

/*
 * Skips the test (TEST_SKIP_CODE) when this machine has no OpenCL device at
 * all; a device that is listed but fails to open is a failure, not a skip.
 */
static inline void test_require_opencl(void) {
  ibpt_device_info_t *infos = NULL;
  int count = 0;
  ibpt_diag_t diag = {{0}};
  int err = ibpt_device_list(&infos, &count, &diag);
  free(infos);
  if (err || count == 0) {
    char why[600];
    snprintf(why, sizeof(why), "no OpenCL device (%s)", err ? diag.msg : "none listed");
    test_skip(why);
  }
}

/*
 * Opens up to `want` OpenCL devices. Unless the caller's environment says
 * otherwise, PoCL is asked for two CPU devices so that multi-device code
 * is exercised on a machine without GPUs.
 */
static inline int open_test_devices(ibpt_device_t **devs, int want) {
  setenv("POCL_DEVICES", "pthread pthread", 0);
  test_require_opencl();
  int n = 0;
  for (int i = 0; i < want; i++) {
    ibpt_diag_t diag = {{0}};
    if (ibpt_device_open(i, &devs[n], &diag) != 0) {
      if (i == 0) fprintf(stderr, "cannot open OpenCL device 0: %s\n", diag.msg);
      break;
    }
    n++;
  }
  return n;
}

/* A render at 1:1 with the given PT multiplier map's K (0: none). */
static inline int render_blob_boost(ibpt_device_t **devs, int ndev, const ibpt_buf_t *blob,
                                    ibpt_technique_t tech, uint32_t spp, uint32_t seed,
                                    uint32_t pt_boost, ibpt_render_result_t *r) {
  ibpt_render_opts_t o = {0};
  o.technique = tech;
  o.spp = spp;
  o.seed = seed;
  o.pt_boost = pt_boost;
  o.rr_depth_override = UINT32_MAX;
  ibpt_diag_t diag = {{0}};
  int err = ibpt_render_local(devs, ndev, blob->base, blob->len, &o, r, &diag);
  if (err) fprintf(stderr, "render failed: %s\n", diag.msg);
  return err;
}

static inline int render_blob(ibpt_device_t **devs, int ndev, const ibpt_buf_t *blob,
                              ibpt_technique_t tech, uint32_t spp, uint32_t seed,
                              ibpt_render_result_t *r) {
  return render_blob_boost(devs, ndev, blob, tech, spp, seed, 0, r);
}

/* A clean local render of the compiled scene `blob` (ibpt, MIS at 1:1,
 * `spp` samples per pixel of each technique, `seed`): its RGB image, the
 * scene's width x height x 3 floats (the caller frees), or NULL. */
static inline float *render_clean_image(ibpt_device_t **devs, int ndev, const ibpt_buf_t *blob, uint32_t spp,
                                        uint32_t seed) {
  ibpt_render_result_t r;
  if (render_blob(devs, ndev, blob, IBPT_TECHNIQUE_IBPT, spp, seed, &r) != 0) return NULL;
  float *rgb = malloc(sizeof(float) * r.width * r.height * 3);
  if (rgb) ibpt_render_result_image(&r, rgb, NULL, NULL);
  ibpt_render_result_free(&r);
  return rgb;
}

/* The same of the scene file `path` at size x size. */
static inline float *render_clean_file(ibpt_device_t **devs, int ndev, const char *path, int size, uint32_t spp,
                                       uint32_t seed) {
  ibpt_buf_t blob;
  if (load_blob(path, (uint32_t)size, (uint32_t)size, &blob) != 0) return NULL;
  float *rgb = render_clean_image(devs, ndev, &blob, spp, seed);
  free(blob.base);
  return rgb;
}

/* Mean and standard error of data[b * stride + index] over b < nb. */
static inline void batch_stats(const double *data, int nb, size_t stride, size_t index,
                               double *mean, double *se) {
  double s = 0, s2 = 0;
  for (int b = 0; b < nb; b++) s += data[(size_t)b * stride + index];
  double m = s / nb;
  for (int b = 0; b < nb; b++) {
    double d = data[(size_t)b * stride + index] - m;
    s2 += d * d;
  }
  *mean = m;
  *se = sqrt(s2 / (nb - 1) / nb);
}

/*
 * Marks the tiles (tile x tile pixels, row-major) in which some primary
 * ray, 4x4 per pixel through the lens centre, first hits a delta surface:
 * there light tracing has only lens hits, which a small lens almost never
 * gets, so its estimate is heavy-tailed and its standard error useless.
 */
static inline void specular_tiles(const ibpt_buf_t *blob, int tile, int *mask) {
  scene_t sc = scene_view((const unsigned char *)blob->base);
  camera_t cam = camera_load(&sc);
  int tx = ((int)cam.width + tile - 1) / tile, ty = ((int)cam.height + tile - 1) / tile;
  for (int t = 0; t < tx * ty; t++) mask[t] = 0;
  for (int y = 0; y < (int)cam.height * 4; y++)
    for (int x = 0; x < (int)cam.width * 4; x++) {
      vec3 lens;
      ray_t r = camera_ray(&cam, (x + 0.5f) / 4, (y + 0.5f) / 4, 0.5f, 0.5f, &lens);
      hit_t h;
      if (!scene_intersect(&sc, r, 0.0f, 3e38f, 0, &h)) continue;
      surface_t s = surface_at(&sc, r, &h);
      if (bsdf_is_delta(&scene_materials(&sc)[s.material])) mask[(y / 4 / tile) * tx + x / 4 / tile] = 1;
    }
}

/*
 * Whether two renders of the same sample indices agree: every 8x8 tile's
 * sum, per channel, to `tol` relative (summation order is all that may
 * differ; a lost or doubled assignment moves a tile by percents). Prints
 * the worst difference; returns 1 when all agree.
 */
/* Sum of channel `c` over the 8x8 tile (tx, ty) of a size x size RGB image. */
static inline double tile_sum(const float *img, int size, int tx, int ty, int c) {
  double sum = 0;
  for (int y = 0; y < 8; y++)
    for (int x = 0; x < 8; x++) sum += img[3 * ((size_t)(ty * 8 + y) * (size_t)size + (size_t)(tx * 8 + x)) + (size_t)c];
  return sum;
}

static inline int tiles_agree(const float *a, const float *b, int size, double tol, const char *what) {
  double worst = 0;
  int ok = 1;
  for (int ty = 0; ty < size / 8; ty++)
    for (int tx = 0; tx < size / 8; tx++)
      for (int c = 0; c < 3; c++) {
        double sa = tile_sum(a, size, tx, ty, c), sb = tile_sum(b, size, tx, ty, c);
        double rel = fabs(sa - sb) / (fabs(sb) + 1e-6);
        if (rel > worst) worst = rel;
        if (!(rel < tol)) {
          fprintf(stderr, "%s: tile (%d,%d) channel %d: %.7g vs %.7g\n", what, tx, ty, c, sa, sb);
          ok = 0;
        }
      }
  if (ok) printf("%s: every tile agrees with the local render (worst relative difference %.2g)\n", what, worst);
  else printf("%s: tiles differ from the local render (worst relative difference %.2g)\n", what, worst);
  return ok;
}

#endif
