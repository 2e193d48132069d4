/*
 * Convergence benchmark (not a test), the design's central figure: L2
 * error against a high-sample-count IBPT reference versus samples per
 * pixel, for MIS path tracing (pt) and IBPT as ibpt-render renders it by
 * default (--ratio auto, the PT multiplier map with K = pt_boost), at equal
 * sample counts (one IBPT sample = one PT sample plus one LT pass) and at
 * equal time (error x time, since the squared error of an unbiased
 * estimator falls as 1/time), in these regions:
 *
 *  - lt: the LT-carried caustic, the pixels where the reference's LT layer
 *    carries at least 90% of the light (directly lit diffuse surfaces are
 *    shared between VE and LE at 30-70%);
 *  - focus: a caustic seen through a mirror or glass, the pixels whose
 *    centre ray meets a specular surface first (ibpt_pt_map_classify)
 *    whose reference luminance is at least FOCUS_GAIN times the median
 *    luminance of the image's diffuse-first pixels, inside an optional
 *    box (on
 *    cornell-glass: the bright focus under the glass sphere, seen through
 *    it; specular-diffuse-specular paths that only PT's implicit hits
 *    make);
 *  - caustic: lt and focus together, the caustic region;
 *  - all: the whole image; other: all but caustic.
 *
 * Equal-time ratios are pt's MSE x seconds over IBPT's; equal-rays ratios
 * use the rays each render traced in place of its seconds (deterministic,
 * the same on a loaded machine: traversal is most of a path's cost, but
 * LT splats and the map's host time are left out; equal-CPU-time ratios
 * use the process's CPU seconds, every thread's, the map's included: the
 * equal-time figure to read on a loaded machine). The reference is
 * two independent IBPT renders of REF_SPP / 2 samples (1:1, K =
 * IBPT_PT_BOOST_MAX), averaged; a quarter of their squared difference is an
 * unbiased estimate of the averaged reference's own squared error, which
 * inflates every measured MSE by the same amount and is subtracted ("noise
 * removed" columns; the raw MSEs are printed too). The summary pools rows
 * from 4 spp up (sums of MSE x seconds, steadier than one row on a loaded
 * machine). At the largest spp the 8x8 blocks are compared too (equal
 * rays): how many have an MSE worse than pt's, and the worst block's ratio
 * (blocks whose reference noise exceeds half of IBPT's error are too
 * uncertain to rank and are counted apart).
 *
 * usage: convergence SCENE.json REF_SPP MAX_SPP PREFIX
 * environment: IBPT_FOCUS_BOX=X0,Y0,X1,Y1 (the focus only in that pixel
 * box), IBPT_FOCUS_GAIN=G (in place of FOCUS_GAIN), IBPT_RATIO=1:1 (IBPT at 1:1; default auto), IBPT_PT_BOOST=K
 * (IBPT's K, 1 off; default IBPT_PT_BOOST_DEFAULT), IBPT_CONV_SIZE=WxH
 * (another film size), IBPT_CONV_PREV=1 (also IBPT with the previous map
 * rule, K at every specular-first pixel: rows "N prev"; =S:C, S there and
 * C at the caustic class's pixels; IBPT_CONV_TILES=1 in its place, IBPT
 * with the tile rule of the split, --ratio tiles: rows "N tiles"). The reference is cached in PREFIX-ref.bin; writes
 * PREFIX.csv and PREFIX-mask.png (lt white, focus red, other caustic-class
 * pixels blue, the rest the dimmed reference); prints Markdown tables.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bench_util.h"
#include "ibpt/device.h"
#include "ibpt/image.h"
#include "ibpt/ratio.h"
#include "ibpt/scene.h"
#include "regions.h"

/* Renders (or loads from PREFIX-ref.bin) the reference: two IBPT halves,
 * averaged into ref/ref_lt; noise[i] estimates the average's squared
 * error at pixel i. */
static int reference(ibpt_device_t **devs, int n, const ibpt_buf_t *blob, uint32_t ref_spp,
                     uint32_t w, uint32_t h, const char *prefix, float *ref, float *ref_lt,
                     double *noise) {
  size_t npix = (size_t)w * h;
  char path[1024];
  snprintf(path, sizeof(path), "%s-ref.bin", prefix);
  FILE *f = fopen(path, "rb");
  uint32_t hdr[4] = {0, 0, 0, 0};
  int have = f && fread(hdr, sizeof(hdr), 1, f) == 1 && hdr[0] == ref_spp && hdr[1] == w &&
             hdr[2] == h && hdr[3] == IBPT_PT_BOOST_MAX &&
             fread(ref, sizeof(float), npix * 3, f) == npix * 3 &&
             fread(ref_lt, sizeof(float), npix * 3, f) == npix * 3 &&
             fread(noise, sizeof(double), npix, f) == npix;
  if (f) fclose(f);
  if (have) return 0;
  float *half[2] = {malloc(sizeof(float) * npix * 3), malloc(sizeof(float) * npix * 3)};
  float *half_lt = malloc(sizeof(float) * npix * 3);
  double secs = 0;
  memset(ref_lt, 0, sizeof(float) * npix * 3);
  for (int k = 0; k < 2; k++) {
    ibpt_render_result_t r;
    if (bench_render(devs, n, blob, IBPT_TECHNIQUE_IBPT, ref_spp / 2, 987654 + (uint32_t)k,
                     IBPT_PT_BOOST_MAX, 0, &r))
      return 1;
    ibpt_render_result_image(&r, half[k], NULL, half_lt);
    for (size_t i = 0; i < npix * 3; i++) ref_lt[i] += 0.5f * half_lt[i];
    secs += r.seconds;
    ibpt_render_result_free(&r);
  }
  for (size_t i = 0; i < npix; i++) {
    noise[i] = 0;
    for (int c = 0; c < 3; c++) {
      double d = (double)half[0][3 * i + c] - half[1][3 * i + c];
      noise[i] += d * d / 4 / 3;
      ref[3 * i + c] = 0.5f * (half[0][3 * i + c] + half[1][3 * i + c]);
    }
  }
  printf("reference rendered in %.1f s\n", secs);
  free(half[0]);
  free(half[1]);
  free(half_lt);
  f = fopen(path, "wb");
  uint32_t out[4] = {ref_spp, w, h, IBPT_PT_BOOST_MAX};
  if (f) {
    fwrite(out, sizeof(out), 1, f);
    fwrite(ref, sizeof(float), npix * 3, f);
    fwrite(ref_lt, sizeof(float), npix * 3, f);
    fwrite(noise, sizeof(double), npix, f);
    fclose(f);
  }
  return 0;
}

int main(int argc, char **argv) {
  if (argc != 5) {
    fprintf(stderr, "usage: convergence SCENE.json REF_SPP MAX_SPP PREFIX\n");
    return 2;
  }
  uint32_t ref_spp = (uint32_t)atoi(argv[2]), max_spp = (uint32_t)atoi(argv[3]);
  const char *prefix = argv[4];
  const char *ratio = getenv("IBPT_RATIO"), *boost_env = getenv("IBPT_PT_BOOST");
  int ratio_auto = !(ratio && !strcmp(ratio, "1:1"));
  uint32_t boost = boost_env ? (uint32_t)atoi(boost_env) : IBPT_PT_BOOST_DEFAULT;
  if (ref_spp < 2 || boost < 1 || boost > IBPT_PT_BOOST_MAX) return 2;
  /* $IBPT_FOCUS_BOX=X0,Y0,X1,Y1: the focus region only inside that pixel
   * box (the film's pixels), e.g. one glass object and what it shows. */
  int box[4] = {0, 0, 1 << 30, 1 << 30};
  const char *fb = getenv("IBPT_FOCUS_BOX");
  if (fb && sscanf(fb, "%d,%d,%d,%d", &box[0], &box[1], &box[2], &box[3]) != 4) return 2;
  ibpt_diag_t diag;
  char name[IBPT_SCENE_MAX_NAME];
  ibpt_buf_t blob;
  int lerr = bench_load_scene(argv[1], &blob, name, sizeof(name));
  if (lerr) return lerr;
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
  printf("scene %s %ux%u, %d x %s, reference IBPT 2 x %u spp (1:1, K = %u); IBPT: ratio %s, "
         "pt_boost %u\n", name, w, hh, nopen, infos[0].name, ref_spp / 2, IBPT_PT_BOOST_MAX,
         ratio_auto ? "auto" : "1:1", boost);
  free(infos);

  float *ref = malloc(sizeof(float) * npix * 3), *ref_lt = malloc(sizeof(float) * npix * 3);
  double *noise = malloc(sizeof(double) * npix);
  if (reference(devs, nopen, &blob, ref_spp, w, hh, prefix, ref, ref_lt, noise)) return 1;

  /* Regions. */
  uint8_t *cls = malloc(npix);
  struct timespec t0, t1;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  if (ibpt_pt_map_classify(blob.base, blob.len, cls, &diag)) return 1;
  clock_gettime(CLOCK_MONOTONIC, &t1);
  printf("map classes computed in %.3f s (host, one thread)\n",
         (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec));
  /* The regions (bench/regions.h); the median luminance of the
   * diffuse-first pixels (robust to the lights and caustics among them). */
  uint8_t *reg = calloc(npix, 1);
  double diffuse_lum = bench_regions(w, hh, ref, ref_lt, cls, box, reg);
  unsigned char *in[NREG];
  size_t count[NREG] = {0};
  double ref_noise[NREG] = {0};
  float *mask_img = calloc(npix * 3, sizeof(float));
  for (int g = 0; g < NREG; g++) in[g] = calloc(npix, 1);
  for (size_t i = 0; i < npix; i++) {
    for (int g = 0; g < NREG; g++) {
      in[g][i] = reg[i] >> g & 1;
      count[g] += in[g][i];
      ref_noise[g] += in[g][i] ? noise[i] : 0;
    }
    for (int c = 0; c < 3; c++)
      mask_img[3 * i + c] = in[R_LT][i]                   ? 1.0f
                            : in[R_FOCUS][i]              ? (c == 0 ? 1.0f : 0.0f)
                            : cls[i] == IBPT_PT_CLASS_CAUSTIC ? (c == 2 ? 0.6f : 0.0f)
                                                          : 0.25f * ref[3 * i + c];
  }
  {
    size_t fh = 0;
    for (size_t i = 0; i < npix; i++) fh += in[R_FOCUS][i] && cls[i] == IBPT_PT_CLASS_CAUSTIC;
    printf("focus pixels of the caustic class: %zu\n", fh);
  }
  free(reg);
  for (int g = 0; g < NREG; g++) ref_noise[g] = count[g] ? ref_noise[g] / (double)count[g] : 0;
  char path[1024];
  snprintf(path, sizeof(path), "%s-mask.png", prefix);
  ibpt_png_write(path, (int)w, (int)hh, mask_img, 0, &diag);
  printf("regions (pixels): lt %zu, focus %zu (specular first, luminance >= %.2f = %.0f x the "
         "diffuse-first median, in [%d,%d)x[%d,%d)), caustic %zu, all %zu; reference noise (MSE): lt %.3g, focus %.3g, "
         "caustic %.3g, all %.3g\n\n", count[R_LT], count[R_FOCUS], focus_gain() * diffuse_lum,
         focus_gain(), box[0], box[2], box[1], box[3], count[R_CAUSTIC], count[R_ALL], ref_noise[R_LT], ref_noise[R_FOCUS],
         ref_noise[R_CAUSTIC], ref_noise[R_ALL]);

  snprintf(path, sizeof(path), "%s.csv", prefix);
  FILE *csv = fopen(path, "w");
  fprintf(csv, "technique,spp,seconds,mse_all,mse_caustic,mse_other,mse_lt,mse_focus\n");
  printf("| spp | PT s | IBPT s | rays ibpt / pt | MSE pt / ibpt: lt | focus | caustic | all | "
         "equal-time ratio, noise removed: caustic | all | "
         "equal-rays ratio, noise removed: lt | focus | caustic | all | other |\n"
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  float *img = malloc(sizeof(float) * npix * 3);
  /* Variants: 0 pt, 1 ibpt, 2 (IBPT_CONV_PREV=1) ibpt with the previous
   * map rule (K at every specular-first pixel, the caustic class too),
   * for the comparison with the step before. */
  const char *prev_env = getenv("IBPT_CONV_PREV");
  unsigned prev_s = boost, prev_c = boost;
  int nvar = prev_env && (!strcmp(prev_env, "1") || sscanf(prev_env, "%u:%u", &prev_s, &prev_c) == 2) &&
                     boost > 1 && prev_s >= 1 && prev_c >= 1 && prev_s <= IBPT_PT_MAP_MAX &&
                     prev_c <= IBPT_PT_MAP_MAX
                 ? 3
                 : 2;
  /* IBPT_CONV_TILES=1: the third variant is IBPT with the tile rule of
   * the split (same map, same samples). */
  const char *tiles_env = getenv("IBPT_CONV_TILES");
  int tiles = tiles_env && !strcmp(tiles_env, "1") && ratio_auto;
  if (tiles) nvar = 3;
  const char *var_name[3] = {"pt", "ibpt", tiles ? "ibpt-tiles" : "ibpt-prev"};
  const char *row_tag = tiles ? " tiles" : " prev";
  uint8_t *prev_map = malloc(npix);
  for (size_t i = 0; i < npix; i++)
    prev_map[i] = (uint8_t)(cls[i] == IBPT_PT_CLASS_DIFFUSE   ? 1
                            : cls[i] == IBPT_PT_CLASS_CAUSTIC ? prev_c
                                                              : prev_s);
  if (nvar == 3 && tiles)
    printf("ibpt-tiles (rows \"N tiles\"): the split by the tile rule (--ratio tiles)\n\n");
  else if (nvar == 3)
    printf("ibpt-prev (rows \"N prev\"): map %u at specular-first pixels, %u at caustic-class ones\n\n",
           prev_s, prev_c);
  double *err[3] = {malloc(sizeof(double) * npix), malloc(sizeof(double) * npix),
                    malloc(sizeof(double) * npix)};
  /* pooled_cpu: MSE x the process's CPU seconds (every thread, the map's
   * too), the equal-time figure that the machine's load moves least. */
  double pooled_cpu[3][NREG] = {{0}}, cpu[3] = {0, 0, 0};
  double pooled[3][NREG] = {{0}}, pooled_rays[3][NREG] = {{0}}, secs[3] = {0, 0, 0},
         rays[3] = {0, 0, 0};
  uint32_t last = 0;
  for (uint32_t spp = 1, k = 0; spp <= max_spp; spp *= 2, k++) {
    double mse[3][NREG];
    last = spp;
    for (int t = 0; t < nvar; t++) {
      ibpt_render_result_t r;
      ibpt_render_opts_t o;
      memset(&o, 0, sizeof(o));
      o.technique = t == 0 ? IBPT_TECHNIQUE_PT : IBPT_TECHNIQUE_IBPT;
      o.spp = spp;
      /* The previous rule renders the same samples as the new one. */
      o.seed = 1000 + 10 * k + (uint32_t)(t == 2 ? 1 : t);
      /* A caller's map is checked against pt_boost's largest multiplier. */
      o.pt_boost = t == 0 ? 0 : t == 2 && !tiles ? IBPT_PT_BOOST_MAX : boost;
      o.pt_map = t == 2 && !tiles ? prev_map : NULL;
      o.ratio_auto = t > 0 && ratio_auto;
      o.ratio_rule = t == 2 && tiles ? IBPT_RATIO_RULE_TILES : IBPT_RATIO_RULE_IMAGE;
      o.rr_depth_override = UINT32_MAX;
      double cpu0 = bench_cpu_now();
      if (ibpt_render_local(devs, nopen, blob.base, blob.len, &o, &r, &diag)) {
        fprintf(stderr, "render: %s\n", diag.msg);
        return 1;
      }
      cpu[t] = bench_cpu_now() - cpu0;
      if (t > 0)
        printf("<!-- %s %u spp: PT %llu + LT %llu passes, PT time share %.2f; CPU s %.2f, pt's "
               "%.2f -->\n", var_name[t], spp, (unsigned long long)r.spp_pt,
               (unsigned long long)r.spp_lt, r.share_pt, cpu[t], cpu[0]);
      ibpt_render_result_image(&r, img, NULL, NULL);
      bench_pixel_errors(img, ref, npix, err[t]);
      secs[t] = r.seconds;
      rays[t] = (double)r.rays;
      for (int g = 0; g < NREG; g++) {
        double sum = 0;
        for (size_t i = 0; i < npix; i++) sum += in[g][i] ? err[t][i] : 0;
        mse[t][g] = count[g] ? sum / (double)count[g] : 0;
        if (spp >= 4) {
          pooled[t][g] += (mse[t][g] - ref_noise[g]) * secs[t];
          pooled_cpu[t][g] += (mse[t][g] - ref_noise[g]) * cpu[t];
          pooled_rays[t][g] += (mse[t][g] - ref_noise[g]) * rays[t] / spp;
        }
      }
      fprintf(csv, "%s,%u,%.4f,%.6g,%.6g,%.6g,%.6g,%.6g\n", var_name[t], spp, secs[t],
              mse[t][R_ALL], mse[t][R_CAUSTIC], mse[t][R_OTHER], mse[t][R_LT], mse[t][R_FOCUS]);
      ibpt_render_result_free(&r);
    }
    for (int t = 1; t < nvar; t++) {
      printf("| %u%s | %.2f | %.2f | %.2f |", spp, t == 2 ? row_tag : "", secs[0], secs[t],
             rays[t] / rays[0]);
      for (int g = 0; g <= R_ALL; g++) printf(" %.4g / %.4g |", mse[0][g], mse[t][g]);
      for (int c = 0; c < 2; c++)
        for (int g = c == 0 ? R_CAUSTIC : 0; g < (c == 0 ? R_OTHER : NREG); g++) {
          double p = mse[0][g] - ref_noise[g], q = mse[t][g] - ref_noise[g];
          double cost = c == 0 ? secs[0] / secs[t] : rays[0] / rays[t];
          if (p > 0 && q > 0)
            printf(" %.2f |", p * cost / q);
          else
            printf(" - |");
        }
      printf("\n");
    }
    fflush(stdout);
  }
  for (int t = 1; t < nvar; t++)
    for (int c = 0; c < 3; c++) {
      double(*pl)[NREG] = c == 0 ? pooled : c == 1 ? pooled_rays : pooled_cpu;
      printf("%sequal-%s ratio pt / %s, rows from 4 spp pooled, reference noise removed:",
             c == 0 ? "\n" : "", c == 0 ? "time" : c == 1 ? "rays" : "CPU-time", var_name[t]);
      for (int g = 0; g < NREG; g++)
        if (pl[t][g] > 0 && pl[0][g] > 0)
          printf(" %s %.2f%s", reg_name[g], pl[0][g] / pl[t][g], g + 1 < NREG ? "," : "\n");
        else
          printf(" %s -%s", reg_name[g], g + 1 < NREG ? "," : "\n");
    }
  printf("\n");

  /* 8x8 blocks at the largest spp. */
  for (int t = 1; t < nvar; t++) {
    int blocks = 0, worse = 0, uncertain = 0, worst_x = -1, worst_y = -1;
    double worst = 1e300;
    for (uint32_t by = 0; by + 8 <= hh; by += 8)
      for (uint32_t bx = 0; bx + 8 <= w; bx += 8) {
        double sp = 0, si = 0, nz = 0;
        for (uint32_t y = by; y < by + 8; y++)
          for (uint32_t x = bx; x < bx + 8; x++) {
            size_t i = (size_t)y * w + x;
            sp += err[0][i];
            si += err[t][i];
            nz += noise[i];
          }
        if (!(sp > 0)) continue;
        blocks++;
        if (nz > 0.5 * si) {
          uncertain++;
          continue;
        }
        double q = (sp - nz) * rays[0] / ((si - nz) * rays[t]);
        worse += q < 1;
        if (q < worst) {
          worst = q;
          worst_x = (int)bx;
          worst_y = (int)by;
        }
      }
    printf("8x8 blocks at %u spp, %s (equal rays, noise removed): %d of %d worse than pt, worst "
           "ratio %.2f at (%d,%d); %d blocks not ranked (reference noise over half of IBPT's "
           "error)\n", last, var_name[t], worse, blocks, worst, worst_x, worst_y, uncertain);
  }
  /* The sqrt(V/c) rule per pixel class at the largest spp: V_o per IBPT
   * sample at the diffuse-first pixels, V_c per PT path at class c
   * (m_c paths a sample, PT alone there), costs per pixel-sample from the
   * two renders' rays; K_c = sqrt(V_c c_o / (V_o c_pt)) is the
   * multiplier that minimises the whole image's MSE at equal time. */
  {
    double s[3] = {0, 0, 0}, nz[3] = {0, 0, 0};
    size_t n[3] = {0, 0, 0};
    for (size_t i = 0; i < npix; i++) {
      s[cls[i]] += err[1][i];
      nz[cls[i]] += noise[i];
      n[cls[i]]++;
    }
    double c_o = rays[1] / ((double)last * (double)npix), c_pt = rays[0] / ((double)last * (double)npix);
    double v_o = n[0] ? (s[0] - nz[0]) / (double)n[0] * last : 0;
    printf("pixel classes at %u spp (diffuse, specular, caustic): %zu, %zu, %zu pixels; "
           "IBPT MSE %.4g, %.4g, %.4g (noise removed); rays per pixel-sample ibpt/pt %.2f\n",
           last, n[0], n[1], n[2], n[0] ? (s[0] - nz[0]) / (double)n[0] : 0,
           n[1] ? (s[1] - nz[1]) / (double)n[1] : 0, n[2] ? (s[2] - nz[2]) / (double)n[2] : 0,
           c_o / c_pt);
    for (int c = 1; c < 3; c++) {
      if (!n[c] || !(v_o > 0)) continue;
      double v_c = (s[c] - nz[c]) / (double)n[c] * last * ibpt_pt_map_multiplier(boost, c);
      printf("sqrt rule, class %s: V per PT path / V_o per IBPT sample %.3g, K = %.1f\n",
             c == 1 ? "specular" : "caustic", v_c / v_o, v_c > 0 ? sqrt(v_c * c_o / (v_o * c_pt)) : 0);
    }
  }
  fclose(csv);
  for (int i = 0; i < nopen; i++) ibpt_device_close(devs[i]);
  for (int g = 0; g < NREG; g++) free(in[g]);
  for (int t = 0; t < 3; t++) free(err[t]);
  free(prev_map);
  free(img);
  free(ref);
  free(ref_lt);
  free(noise);
  free(cls);
  free(mask_img);
  free(blob.base);
  return 0;
}
