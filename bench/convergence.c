/*
 * Convergence benchmark (not a test), the design's central figure: L2
 * error against a high-sample-count IBPT reference versus samples per
 * pixel, for MIS path tracing (pt) and IBPT, over the whole image and in
 * the caustic regions, at equal sample counts (one IBPT sample = one PT
 * sample plus one LT pass) and at equal time (error x time, since the
 * squared error of an unbiased estimator falls as 1/time).
 *
 * Caustic regions are the pixels where the reference's LT layer carries at
 * least 90% of the light: where only light tracing finds the paths well
 * (directly lit diffuse surfaces are shared between VE and LE at 30-70%).
 * The reference is cached in PREFIX-ref.bin.
 *
 * usage: convergence SCENE.json REF_SPP MAX_SPP PREFIX
 * writes PREFIX.csv and PREFIX-mask.png; prints a Markdown table.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench_util.h"
#include "ibpt/image.h"
#include "ibpt/scene.h"
#include "ibpt/device.h"

typedef struct {
  double all, caustic, other;
} mse_t;

/* IBPT runs with --ratio auto (ibpt-render's default) unless
 * $IBPT_RATIO is 1:1; the reference always at 1:1, reproducible. No PT
 * multiplier map (bench/convergence_boost.c measures it). */
static int render(ibpt_device_t **devs, int n, const ibpt_buf_t *blob, ibpt_technique_t tech,
                  uint32_t spp, uint32_t seed, int ratio_auto, ibpt_render_result_t *r) {
  return bench_render(devs, n, blob, tech, spp, seed, 0, ratio_auto, r);
}

static mse_t error_of(const float *img, const float *ref, const unsigned char *mask, size_t npix) {
  double s[2] = {0, 0};
  size_t n[2] = {0, 0};
  for (size_t i = 0; i < npix; i++) {
    double e = 0;
    for (int c = 0; c < 3; c++) {
      double d = (double)img[3 * i + c] - ref[3 * i + c];
      e += d * d / 3;
    }
    s[mask[i]] += e;
    n[mask[i]]++;
  }
  mse_t m;
  m.all = (s[0] + s[1]) / (double)npix;
  m.caustic = n[1] ? s[1] / (double)n[1] : 0;
  m.other = n[0] ? s[0] / (double)n[0] : 0;
  return m;
}

int main(int argc, char **argv) {
  if (argc != 5) {
    fprintf(stderr, "usage: convergence SCENE.json REF_SPP MAX_SPP PREFIX\n");
    return 2;
  }
  uint32_t ref_spp = (uint32_t)atoi(argv[2]), max_spp = (uint32_t)atoi(argv[3]);
  const char *prefix = argv[4];
  ibpt_diag_t diag;
  char name[IBPT_SCENE_MAX_NAME];
  ibpt_buf_t blob;
  if (ibpt_scene_load_blob(argv[1], 0, 0, &blob, name, sizeof(name), &diag)) {
    fprintf(stderr, "%s: %s\n", argv[1], diag.msg);
    return 1;
  }
  const ibpt_scene_header_t *h = (const void *)blob.base;
  uint32_t w = h->camera.width, hh = h->camera.height;
  size_t npix = (size_t)w * hh;
  ibpt_device_info_t *infos;
  int ndev = 0;
  if (ibpt_device_list(&infos, &ndev, &diag) || ndev == 0) return 1;
  ibpt_device_t *devs[8];
  int nopen = 0;
  for (int i = 0; i < ndev && i < 8; i++)
    if (ibpt_device_open(i, &devs[nopen], &diag) == 0) nopen++;
  printf("scene %s %ux%u, %d x %s, reference IBPT %u spp\n", name, w, hh, nopen, infos[0].name,
         ref_spp);
  free(infos);

  /* The reference, rendered once and cached. */
  float *ref = malloc(sizeof(float) * npix * 3), *ref_lt = malloc(sizeof(float) * npix * 3);
  char path[1024];
  snprintf(path, sizeof(path), "%s-ref.bin", prefix);
  FILE *f = fopen(path, "rb");
  uint32_t hdr[3] = {0, 0, 0};
  int have = f && fread(hdr, sizeof(hdr), 1, f) == 1 && hdr[0] == ref_spp && hdr[1] == w &&
             hdr[2] == hh && fread(ref, sizeof(float), npix * 3, f) == npix * 3 &&
             fread(ref_lt, sizeof(float), npix * 3, f) == npix * 3;
  if (f) fclose(f);
  if (!have) {
    ibpt_render_result_t r;
    if (render(devs, nopen, &blob, IBPT_TECHNIQUE_IBPT, ref_spp, 987654, 0, &r)) return 1;
    ibpt_render_result_image(&r, ref, NULL, ref_lt);
    printf("reference rendered in %.1f s\n", r.seconds);
    ibpt_render_result_free(&r);
    f = fopen(path, "wb");
    uint32_t out[3] = {ref_spp, w, hh};
    if (f) {
      fwrite(out, sizeof(out), 1, f);
      fwrite(ref, sizeof(float), npix * 3, f);
      fwrite(ref_lt, sizeof(float), npix * 3, f);
      fclose(f);
    }
  }
  unsigned char *mask = calloc(npix, 1);
  float *mask_img = calloc(npix * 3, sizeof(float));
  size_t ncaustic = 0;
  for (size_t i = 0; i < npix; i++) {
    double tot = ref[3 * i] + ref[3 * i + 1] + ref[3 * i + 2];
    double lt = ref_lt[3 * i] + ref_lt[3 * i + 1] + ref_lt[3 * i + 2];
    mask[i] = tot > 1e-4 && lt >= 0.9 * tot;
    ncaustic += mask[i];
    for (int c = 0; c < 3; c++) mask_img[3 * i + c] = mask[i] ? 1.0f : 0.25f * ref[3 * i + c];
  }
  snprintf(path, sizeof(path), "%s-mask.png", prefix);
  ibpt_png_write(path, (int)w, (int)hh, mask_img, 0, &diag);
  printf("caustic mask: %zu of %zu pixels (%.1f%%)\n\n", ncaustic, npix, 100.0 * ncaustic / npix);

  snprintf(path, sizeof(path), "%s.csv", prefix);
  FILE *csv = fopen(path, "w");
  fprintf(csv, "technique,spp,seconds,mse_all,mse_caustic,mse_other\n");
  printf("| spp | PT s | IBPT s | PT MSE all | IBPT MSE all | PT MSE caustic | IBPT MSE caustic | "
         "equal-spp ratio caustic | equal-time ratio caustic | equal-time ratio all | "
         "equal-time ratio non-caustic | equal-time ratio caustic, reference noise removed |\n"
         "|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  float *img = malloc(sizeof(float) * npix * 3);
  /* The reference's own squared error inflates every measured MSE by the
   * same amount; IBPT's error falls as 1/spp, so the reference (IBPT at
   * ref_spp) carries about MSE_IBPT(1 spp) / (ref_spp + 1) of it. */
  double ref_noise_caustic = -1;
  for (uint32_t spp = 1, k = 0; spp <= max_spp; spp *= 2, k++) {
    mse_t m[2];
    double secs[2];
    for (int t = 0; t < 2; t++) {
      ibpt_render_result_t r;
      ibpt_technique_t tech = t == 0 ? IBPT_TECHNIQUE_PT : IBPT_TECHNIQUE_IBPT;
      const char *ratio = getenv("IBPT_RATIO");
      int ratio_auto = t == 1 && !(ratio && !strcmp(ratio, "1:1"));
      if (render(devs, nopen, &blob, tech, spp, 1000 + 10 * k + (uint32_t)t, ratio_auto, &r)) return 1;
      if (t == 1)
        printf("<!-- ibpt %u spp: PT %llu + LT %llu passes, PT time share %.2f -->\n", spp,
               (unsigned long long)r.spp_pt, (unsigned long long)r.spp_lt, r.share_pt);
      ibpt_render_result_image(&r, img, NULL, NULL);
      m[t] = error_of(img, ref, mask, npix);
      secs[t] = r.seconds;
      fprintf(csv, "%s,%u,%.4f,%.6g,%.6g,%.6g\n", t == 0 ? "pt" : "ibpt", spp, r.seconds, m[t].all,
              m[t].caustic, m[t].other);
      ibpt_render_result_free(&r);
    }
    if (ref_noise_caustic < 0) ref_noise_caustic = m[1].caustic / (ref_spp + 1.0);
    double pc = m[0].caustic - ref_noise_caustic, ic = m[1].caustic - ref_noise_caustic;
    char corrected[32] = "-";
    if (pc > 0 && ic > 0) snprintf(corrected, sizeof(corrected), "%.1f", pc * secs[0] / (ic * secs[1]));
    printf("| %u | %.2f | %.2f | %.4g | %.4g | %.4g | %.4g | %.1f | %.1f | %.2f | %.2f | %s |\n", spp,
           secs[0], secs[1], m[0].all, m[1].all, m[0].caustic, m[1].caustic,
           m[0].caustic / m[1].caustic, m[0].caustic * secs[0] / (m[1].caustic * secs[1]),
           m[0].all * secs[0] / (m[1].all * secs[1]),
           m[0].other * secs[0] / (m[1].other * secs[1]), corrected);
    fflush(stdout);
  }
  fclose(csv);
  for (int i = 0; i < nopen; i++) ibpt_device_close(devs[i]);
  free(img);
  free(ref);
  free(ref_lt);
  free(mask);
  free(mask_img);
  free(blob.base);
  return 0;
}
