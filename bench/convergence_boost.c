/*
 * Equal-time convergence of issue 11's changes (not a test): MSE against a
 * high-spp reference of MIS path tracing (pt), IBPT without the PT
 * multiplier map ("old") and with it ("new", K = pt_boost), at 1, 2, 4
 * ... MAX_SPP samples, in
 * four regions:
 *  - caustic: the pixels where the reference's LT layer carries at least
 *    90% of the light (the caustics light tracing sees directly);
 *  - box: a pixel rectangle given on the command line (e.g. a caustic
 *    and the glass that shows it);
 *  - specular: the pixels that see a mirror or glass first (the map's
 *    boosted pixels), where light tracing has no strategy;
 *  - all: the whole image.
 * Equal time: MSE x seconds (an unbiased estimator's squared error falls
 * as 1/time), each render's own wall clock (the map's host time
 * included); ratios pt/old and pt/new. At the largest spp, the 8x8 blocks
 * whose equal-time MSE is worse than pt's are counted.
 *
 * usage: convergence_boost SCENE.json REF_SPP MAX_SPP PREFIX X0,Y0,X1,Y1 [K]
 * (the reference always with K = 4; environment: IBPT_RATIO=auto for --ratio auto in both ibpt runs,
 * default 1:1; IBPT_CONV_SIZE=WxH for another film size). The reference (new IBPT, 1:1, map on) is cached in
 * PREFIX-ref.bin; writes PREFIX.csv; prints Markdown tables.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench_util.h"
#include "ibpt/device.h"
#include "ibpt/scene.h"

enum { R_CAUSTIC, R_BOX, R_SPECULAR, R_ALL, NREG };
enum { T_PT, T_OLD, T_NEW, NTECH };
static const char *const tech_name[NTECH] = {"pt", "ibpt-old", "ibpt-new"};

int main(int argc, char **argv) {
  if (argc != 6 && argc != 7) {
    fprintf(stderr, "usage: convergence_boost SCENE.json REF_SPP MAX_SPP PREFIX X0,Y0,X1,Y1 [K]\n");
    return 2;
  }
  uint32_t ref_spp = (uint32_t)atoi(argv[2]), max_spp = (uint32_t)atoi(argv[3]);
  const char *prefix = argv[4];
  int box[4];
  if (sscanf(argv[5], "%d,%d,%d,%d", &box[0], &box[1], &box[2], &box[3]) != 4) return 2;
  uint32_t K = argc == 7 ? (uint32_t)atoi(argv[6]) : 4;
  /* The reference always uses K = 4, so that runs with other K share it. */
  const uint32_t ref_k = 4;
  const char *ratio = getenv("IBPT_RATIO");
  int ratio_auto = ratio && !strcmp(ratio, "auto");
  ibpt_diag_t diag;
  char name[IBPT_SCENE_MAX_NAME];
  ibpt_buf_t blob;
  /* $IBPT_CONV_SIZE=WxH renders at another film size (the box is in
   * those pixels). */
  unsigned sw = 0, sh = 0;
  const char *size = getenv("IBPT_CONV_SIZE");
  if (size && sscanf(size, "%ux%u", &sw, &sh) != 2) return 2;
  if (ibpt_scene_load_blob(argv[1], sw, sh, &blob, name, sizeof(name), &diag)) {
    fprintf(stderr, "%s: %s\n", argv[1], diag.msg);
    return 1;
  }
  const ibpt_scene_header_t *h = (const void *)blob.base;
  uint32_t w = h->camera.width, hh = h->camera.height;
  size_t npix = (size_t)w * hh;
  const char *extra = getenv("IBPT_KERNEL_DEFINES");
  char old_defs[512];
  /* Both sets with the same kernels (kept apart for variants built with
   * other defines). */
  snprintf(old_defs, sizeof(old_defs), "%s", extra ? extra : "");
  char *new_defs = extra ? strdup(extra) : NULL;
  ibpt_device_t *old_devs[8], *new_devs[8];
  int nold = bench_open_devices(old_defs, old_devs, 8), nnew = bench_open_devices(new_defs, new_devs, 8);
  if (nold == 0 || nold != nnew) return 1;
  printf("scene %s %ux%u, %d device(s) (%s), reference new IBPT %u spp with K = 4, new with "
         "K = %u, ratio %s\n", name, w, hh, nnew, ibpt_device_info(new_devs[0])->name, ref_spp, K,
         ratio_auto ? "auto" : "1:1");

  float *ref = malloc(sizeof(float) * npix * 3), *ref_lt = malloc(sizeof(float) * npix * 3);
  char path[1024];
  snprintf(path, sizeof(path), "%s-ref.bin", prefix);
  FILE *f = fopen(path, "rb");
  uint32_t hdr[4] = {0, 0, 0, 0};
  int have = f && fread(hdr, sizeof(hdr), 1, f) == 1 && hdr[0] == ref_spp && hdr[1] == w &&
             hdr[2] == hh && hdr[3] == ref_k && fread(ref, sizeof(float), npix * 3, f) == npix * 3 &&
             fread(ref_lt, sizeof(float), npix * 3, f) == npix * 3;
  if (f) fclose(f);
  if (!have) {
    ibpt_render_result_t r;
    if (bench_render(new_devs, nnew, &blob, IBPT_TECHNIQUE_IBPT, ref_spp, 987654, ref_k, 0, &r)) return 1;
    ibpt_render_result_image(&r, ref, NULL, ref_lt);
    printf("reference rendered in %.1f s\n", r.seconds);
    ibpt_render_result_free(&r);
    f = fopen(path, "wb");
    uint32_t out[4] = {ref_spp, w, hh, ref_k};
    if (f) {
      fwrite(out, sizeof(out), 1, f);
      fwrite(ref, sizeof(float), npix * 3, f);
      fwrite(ref_lt, sizeof(float), npix * 3, f);
      fclose(f);
    }
  }
  /* Region membership per pixel. */
  uint8_t *map = malloc(npix);
  if (ibpt_pt_map_compute(blob.base, blob.len, K > 1 ? K : 2, map, &diag)) return 1;
  unsigned char *in[NREG];
  size_t count[NREG] = {0};
  for (int g = 0; g < NREG; g++) in[g] = calloc(npix, 1);
  for (size_t i = 0; i < npix; i++) {
    int x = (int)(i % w), y = (int)(i / w);
    double tot = ref[3 * i] + ref[3 * i + 1] + ref[3 * i + 2];
    double lt = ref_lt[3 * i] + ref_lt[3 * i + 1] + ref_lt[3 * i + 2];
    in[R_CAUSTIC][i] = tot > 1e-4 && lt >= 0.9 * tot;
    in[R_BOX][i] = x >= box[0] && x < box[2] && y >= box[1] && y < box[3];
    in[R_SPECULAR][i] = map[i] > 1;
    in[R_ALL][i] = 1;
    for (int g = 0; g < NREG; g++) count[g] += in[g][i];
  }
  printf("regions: caustic %zu, box [%d,%d)x[%d,%d) %zu, specular %zu, all %zu pixels\n\n",
         count[R_CAUSTIC], box[0], box[2], box[1], box[3], count[R_BOX], count[R_SPECULAR],
         count[R_ALL]);

  snprintf(path, sizeof(path), "%s.csv", prefix);
  FILE *csv = fopen(path, "w");
  fprintf(csv, "technique,spp,seconds,mse_caustic,mse_box,mse_specular,mse_all\n");
  printf("| spp | s pt / old / new | MSE caustic pt / old / new | MSE box | MSE specular | MSE all | "
         "equal-time pt/old: caustic, box, specular, all | equal-time pt/new: caustic, box, "
         "specular, all |\n|---|---|---|---|---|---|---|---|\n");
  float *img = malloc(sizeof(float) * npix * 3);
  double *err[NTECH];
  for (int t = 0; t < NTECH; t++) err[t] = malloc(sizeof(double) * npix);
  double secs[NTECH], mse[NTECH][NREG];
  uint32_t last = 0;
  for (uint32_t spp = 1, k = 0; spp <= max_spp; spp *= 2, k++) {
    last = spp;
    for (int t = 0; t < NTECH; t++) {
      ibpt_render_result_t r;
      ibpt_device_t **devs = t == T_OLD ? old_devs : new_devs;
      if (bench_render(devs, nnew, &blob, t == T_PT ? IBPT_TECHNIQUE_PT : IBPT_TECHNIQUE_IBPT, spp,
                 1000 + 10 * k + (uint32_t)t, t == T_NEW ? K : 0, t != T_PT && ratio_auto, &r))
        return 1;
      ibpt_render_result_image(&r, img, NULL, NULL);
      bench_pixel_errors(img, ref, npix, err[t]);
      secs[t] = r.seconds;
      for (int g = 0; g < NREG; g++) {
        double s = 0;
        for (size_t i = 0; i < npix; i++) s += in[g][i] ? err[t][i] : 0;
        mse[t][g] = count[g] ? s / (double)count[g] : 0;
      }
      fprintf(csv, "%s,%u,%.4f,%.6g,%.6g,%.6g,%.6g\n", tech_name[t], spp, secs[t],
              mse[t][R_CAUSTIC], mse[t][R_BOX], mse[t][R_SPECULAR], mse[t][R_ALL]);
      ibpt_render_result_free(&r);
    }
    printf("| %u | %.2f / %.2f / %.2f |", spp, secs[T_PT], secs[T_OLD], secs[T_NEW]);
    for (int g = 0; g < NREG; g++)
      printf(" %.4g / %.4g / %.4g |", mse[T_PT][g], mse[T_OLD][g], mse[T_NEW][g]);
    for (int t = T_OLD; t <= T_NEW; t++) {
      for (int g = 0; g < NREG; g++)
        printf("%s%.2f", g ? ", " : " ", mse[T_PT][g] * secs[T_PT] / (mse[t][g] * secs[t]));
      printf(" |");
    }
    printf("\n");
    fflush(stdout);
  }
  /* 8x8 blocks at the largest spp: equal-time MSE worse than pt's. */
  int worse[NTECH] = {0}, blocks = 0;
  for (uint32_t by = 0; by + 8 <= hh; by += 8)
    for (uint32_t bx = 0; bx + 8 <= w; bx += 8) {
      double s[NTECH] = {0};
      for (uint32_t y = by; y < by + 8; y++)
        for (uint32_t x = bx; x < bx + 8; x++)
          for (int t = 0; t < NTECH; t++) s[t] += err[t][(size_t)y * w + x];
      if (!(s[T_PT] > 0)) continue;
      blocks++;
      for (int t = T_OLD; t <= T_NEW; t++) worse[t] += s[t] * secs[t] > s[T_PT] * secs[T_PT];
    }
  printf("\n8x8 blocks (with error) whose equal-time MSE at %u spp is worse than pt's: old %d, new %d "
         "of %d\n", last, worse[T_OLD], worse[T_NEW], blocks);
  fclose(csv);
  for (int i = 0; i < nnew; i++) {
    ibpt_device_close(old_devs[i]);
    ibpt_device_close(new_devs[i]);
  }
  for (int t = 0; t < NTECH; t++) free(err[t]);
  for (int g = 0; g < NREG; g++) free(in[g]);
  free(new_defs);
  free(map);
  free(img);
  free(ref);
  free(ref_lt);
  free(blob.base);
  return 0;
}
