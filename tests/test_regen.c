/*
 * Path regeneration in the pass kernels (issue 11; kernels/ibpt.cl,
 * IBPT_REGEN): a work-item that starts its next path as soon as one ends
 * renders the same image as one that traces each path to its end (the
 * reference order, IBPT_REGEN=0), on launches where the work-items' paths
 * have very different lengths. The same device is opened once per mode.
 *
 * - PT: the sums are the same bits (each work-item runs the same paths in
 *   the same order; only their bounces interleave with other work-items'),
 *   with and without the PT multiplier map (m paths per sample), for
 *   several launch shapes (one work-item per pixel with all samples
 *   queued; lanes that split a pixel's samples; one sample per work-item);
 * - LT: the same ray count exactly; the film to float rounding only
 *   (splats are float atomics whose order the device's threads decide:
 *   the tolerance of test_render's launch-size check), and not
 *   identically zero;
 * - the scene really has paths of very different lengths within a group
 *   of 32 work-items (host trace of the same kernel code).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "integrator/path_lt.h"
#include "integrator/path_pt.h"
#include "render_util.h"
#include "test_util.h"

/* Relative per-pixel tolerance of LT films whose splat order differs
 * (float atomics; test_render's LAUNCH_TOL_LT). */
#define REGEN_TOL_LT 1e-4

/* Opens device 0 with $IBPT_REGEN set to `mode`. */
static ibpt_device_t *open_mode(int mode) {
  setenv("IBPT_REGEN", mode ? "1" : "0", 1);
  ibpt_device_t *d = NULL;
  ibpt_diag_t diag = {{0}};
  if (ibpt_device_open(0, &d, &diag) != 0) {
    fprintf(stderr, "cannot open device 0 (IBPT_REGEN=%d): %s\n", mode, diag.msg);
    exit(1);
  }
  unsetenv("IBPT_REGEN");
  ASSERT_EQ_INT(ibpt_device_info(d)->regen, mode);
  return d;
}

/* Segments of the PT paths of samples 0..3 in the pixels of film row
 * `row` (a group of 32 work-items), traced on the host with the kernels'
 * code: the shortest and the longest. */
static void path_lengths(const ibpt_buf_t *blob, uint32_t row, uint32_t *lo, uint32_t *hi) {
  scene_t sc = scene_view((const unsigned char *)blob->base);
  const ibpt_scene_header_t *h = (const ibpt_scene_header_t *)blob->base;
  ibpt_pass_params_t pp = {0};
  pp.seed = 5;
  pp.width = h->camera.width;
  pp.height = h->camera.height;
  pp.max_depth = h->max_depth;
  pp.rr_depth = h->rr_depth;
  pp.n_pt = 1.0f;
  pp.n_lt = 1.0f;
  *lo = UINT32_MAX;
  *hi = 0;
  for (uint32_t i = 0; i < 4 * 32 && i < 4 * pp.width; i++) {
    uint32_t pixel = row * pp.width + i / 4, rays = 0, segments = 0;
    pt_path_t P;
    pt_path_start(&sc, &pp, pixel, 1.0f, rng_init(pp.seed, IBPT_TECH_PT, i % 4, pixel), &P);
    do segments++;
    while (pt_path_bounce(&sc, &pp, &P, &rays));
    if (segments < *lo) *lo = segments;
    if (segments > *hi) *hi = segments;
  }
}

static int run(ibpt_device_t *d, uint32_t tech, const ibpt_pass_params_t *pp, float *out,
               uint64_t *rays) {
  ibpt_diag_t diag = {{0}};
  int err = ibpt_device_run_pass(d, tech, pp, out, rays, &diag);
  if (err) fprintf(stderr, "run_pass: %s\n", diag.msg);
  return err;
}

/* Renders `spp` samples of both passes of `scene` (at 32x32) in both
 * modes for each launch size and compares them. */
static void compare(ibpt_device_t *ref, ibpt_device_t *regen, const char *scene, uint32_t spp,
                    uint32_t pt_boost) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), scene);
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 32, 32, &blob), 0);
  const ibpt_scene_header_t *h = (const ibpt_scene_header_t *)blob.base;
  const uint32_t np = 32 * 32;
  ibpt_diag_t diag = {{0}};
  uint8_t map[32 * 32];
  ibpt_device_t *devs[2] = {ref, regen};
  for (int i = 0; i < 2; i++) {
    ASSERT_EQ_INT(ibpt_device_set_scene(devs[i], blob.base, blob.len, &diag), 0);
    if (pt_boost > 1) {
      ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, pt_boost, map, &diag), 0);
      ASSERT_EQ_INT(ibpt_device_set_pt_map(devs[i], map, pt_boost, &diag), 0);
    }
  }
  ibpt_pass_params_t pp = {0};
  pp.seed = 5;
  pp.sample_begin = 3;
  pp.sample_count = spp;
  pp.width = h->camera.width;
  pp.height = h->camera.height;
  pp.max_depth = h->max_depth;
  pp.rr_depth = h->rr_depth;
  pp.n_pt = (float)spp;
  pp.n_lt = (float)spp;
  pp.pt_boost = pt_boost;
  /* Work-items per launch: one per pixel, every sample queued in it (the
   * longest queues); 3 lanes per pixel (a stride that does not divide the
   * samples); one sample per work-item (nothing to regenerate: the same
   * as the reference trivially, a check of the launch bookkeeping). */
  const uint32_t items[3] = {np, 3 * np, spp * np};
  float *a = malloc(np * 4 * sizeof(float)), *b = malloc(np * 4 * sizeof(float));
  ASSERT(a && b);
  for (int k = 0; k < 3; k++) {
    for (int i = 0; i < 2; i++) ibpt_device_set_launch_items(devs[i], items[k]);
    uint32_t lanes, steps;
    ibpt_device_launch_shape(regen, np, spp, &lanes, &steps);
    uint32_t queue = (spp + lanes - 1) / lanes; /* samples per work-item */
    if (steps < queue) queue = steps;
    for (uint32_t tech = IBPT_TECH_PT; tech <= IBPT_TECH_LT; tech++) {
      uint64_t ra = 0, rb = 0;
      ASSERT_EQ_INT(run(ref, tech, &pp, a, &ra), 0);
      ASSERT_EQ_INT(run(regen, tech, &pp, b, &rb), 0);
      double peak = 0, worst = 0, total = 0;
      for (uint32_t p = 0; p < np; p++)
        for (int c = 0; c < 3; c++) peak = fmax(peak, fabs((double)a[4 * p + c]));
      for (uint32_t p = 0; p < np; p++)
        for (int c = 0; c < 4; c++) {
          total += a[4 * p + c];
          worst = fmax(worst, fabs((double)a[4 * p + c] - (double)b[4 * p + c]));
        }
      int same = memcmp(a, b, np * 4 * sizeof(float)) == 0;
      printf("%s%s %s, %u lanes x %u samples per work-item: %llu rays both ways %s; largest "
             "difference %.3g of a peak of %.3g (%s)\n",
             scene, pt_boost > 1 ? " (pt map)" : "", tech == IBPT_TECH_PT ? "PT" : "LT", lanes,
             queue, (unsigned long long)ra, ra == rb ? "(equal)" : "DIFFER",
             worst, peak, same ? "same bits" : "rounding");
      ASSERT(peak > 0 && isfinite(total));
      ASSERT(ra == rb && ra > 0);
      if (tech == IBPT_TECH_PT)
        ASSERT(same);
      else
        ASSERT(worst <= REGEN_TOL_LT * peak);
    }
  }
  for (int i = 0; i < 2; i++) ibpt_device_set_launch_items(devs[i], 0);
  free(a);
  free(b);
  free(blob.base);
}

int main(void) {
  setvbuf(stdout, NULL, _IONBF, 0);
  setenv("POCL_DEVICES", "pthread", 0);
  test_require_opencl();
  /* Paths of very different lengths side by side: in env-furnace (a
   * white sphere on a white floor under a constant sky, no absorption
   * until roulette at depth 4 caps survival at 0.95) a pixel that sees the
   * sky ends at its first segment and one on the floor bounces for tens
   * of segments. Row 20 of the 32x32 film crosses the sky, the sphere and
   * the floor. */
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/env-furnace.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 32, 32, &blob), 0);
  uint32_t lo, hi;
  uint32_t best = 0, best_row = 0;
  for (uint32_t row = 0; row < 32; row++) {
    path_lengths(&blob, row, &lo, &hi);
    if (lo == 1 && hi > best) {
      best = hi;
      best_row = row;
    }
  }
  printf("env-furnace: in row %u, PT paths of 1 to %u segments\n", best_row, best);
  ASSERT(best >= 8);
  free(blob.base);

  ibpt_device_t *ref = open_mode(0), *regen = open_mode(1);
  compare(ref, regen, "env-furnace.json", 12, 0);
  /* Glass and a mirror (delta vertices, caustics) with the PT multiplier
   * map: boosted pixels queue m = 4 paths per sample. */
  compare(ref, regen, "cornell-caustic.json", 8, 4);
  ibpt_device_close(ref);
  ibpt_device_close(regen);
  printf("test_regen: all passed\n");
  return 0;
}
