/*
 * The error of an IBPT image split into its two passes (issue 11; not a
 * test): for each PT multiplier map asked for, the per-pixel variance per
 * sample of the PT pass (a_i) and of the LT pass (b_i), and each pass's
 * rays per pixel-sample, so that the MSE of any split (N_pt PT samples,
 * N_lt LT passes) over any set of pixels R is predicted as
 *   MSE_R = A_R / N_pt + B_R / N_lt,  A_R = mean over R of a_i (B_R alike),
 * the two passes being independent and each normalised by its own count
 * (the MIS weights stay at 1:1 whatever the counts). Also pt's (MIS path
 * tracing) own per-pixel variance and rays, for the equal-rays ratios of
 * bench/convergence.c. Variances come from the spread between CHUNKS
 * chunks of CHUNK_SPP consecutive sample indices of one seed (independent
 * samples; no reference needed), per colour channel, their mean over the
 * channels (as bench/convergence.c's MSE), and of the luminance (what
 * ratio=auto measures).
 *
 * The regions are bench/convergence.c's, from its cached reference
 * (REF_PREFIX-ref.bin, written by a convergence run) and the map's
 * classes: lt (the reference's LT layer >= 90%), focus (specular-first
 * pixels >= 3x the diffuse-first median luminance, inside
 * $IBPT_FOCUS_BOX), caustic, all, other.
 *
 * usage: ratio_split SCENE.json REF_PREFIX CHUNK_SPP CHUNKS OUT MAP...
 * MAP is S:C, the multiplier at specular-first and at caustic-class
 * pixels (1:1 is no map). Writes OUT (doubles; bench/ratio_split.py reads
 * it): per pixel the class, the region bits, pt's channel-mean and
 * luminance variance and luminance mean; per map the rays per sample of
 * each pass and per pixel a_i, b_i, their luminance variances and each
 * pass's luminance mean. Prints a summary per map.
 * environment: IBPT_FOCUS_BOX=X0,Y0,X1,Y1, IBPT_CONV_SIZE=WxH, IBPT_SEED=S
 * (default 4242).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench_util.h"
#include "ibpt/device.h"
#include "ibpt/scene.h"
#include "regions.h"


/* Per-pixel statistics of one pass over its chunks. */
typedef struct {
  double *var;  /* channel-mean variance per sample */
  double *lvar; /* luminance variance per sample */
  double *mean; /* luminance mean per sample */
  double rays;  /* per pixel-sample */
} pass_stats_t;

/* Runs CHUNKS chunks of `spp` samples of pass `tech` on `dev` (scene and
 * map set) and fills `ps`. */
static int run_chunks(ibpt_device_t *dev, uint32_t tech, const ibpt_pass_params_t *base,
                      uint32_t spp, int chunks, size_t npix, pass_stats_t *ps) {
  float *film = malloc(sizeof(float) * npix * 4);
  double *s = calloc(npix * 3, sizeof(double)), *q = calloc(npix * 3, sizeof(double));
  double *ls = calloc(npix, sizeof(double)), *lq = calloc(npix, sizeof(double));
  ibpt_diag_t diag;
  uint64_t rays_all = 0;
  for (int k = 0; k < chunks; k++) {
    ibpt_pass_params_t pp = *base;
    pp.sample_begin = (uint32_t)k * spp;
    pp.sample_count = spp;
    uint64_t rays = 0;
    if (ibpt_device_run_pass(dev, tech, &pp, film, &rays, &diag)) {
      fprintf(stderr, "pass: %s\n", diag.msg);
      return 1;
    }
    rays_all += rays;
    for (size_t i = 0; i < npix; i++) {
      for (int c = 0; c < 3; c++) {
        double x = film[4 * i + c] / (double)spp;
        s[3 * i + c] += x;
        q[3 * i + c] += x * x;
      }
      double y = bench_lum(&film[4 * i]) / (double)spp;
      ls[i] += y;
      lq[i] += y * y;
    }
  }
  /* Per sample: spp times the variance of a chunk's mean. */
  for (size_t i = 0; i < npix; i++) {
    double v = 0;
    for (int c = 0; c < 3; c++) {
      double m = s[3 * i + c] / chunks;
      double d = (q[3 * i + c] - chunks * m * m) / (chunks - 1);
      v += (d > 0 ? d : 0) / 3;
    }
    ps->var[i] = v * spp;
    double m = ls[i] / chunks, d = (lq[i] - chunks * m * m) / (chunks - 1);
    ps->lvar[i] = (d > 0 ? d : 0) * spp;
    ps->mean[i] = m;
  }
  ps->rays = (double)rays_all / ((double)chunks * spp * (double)npix);
  free(film);
  free(s);
  free(q);
  free(ls);
  free(lq);
  return 0;
}

static void stats_alloc(pass_stats_t *ps, size_t npix) {
  ps->var = malloc(sizeof(double) * npix);
  ps->lvar = malloc(sizeof(double) * npix);
  ps->mean = malloc(sizeof(double) * npix);
}

static void stats_free(pass_stats_t *ps) {
  free(ps->var);
  free(ps->lvar);
  free(ps->mean);
}

static void stats_write(FILE *f, const pass_stats_t *ps, size_t npix) {
  fwrite(ps->var, sizeof(double), npix, f);
  fwrite(ps->lvar, sizeof(double), npix, f);
  fwrite(ps->mean, sizeof(double), npix, f);
}

int main(int argc, char **argv) {
  if (argc < 7) {
    fprintf(stderr, "usage: ratio_split SCENE.json REF_PREFIX CHUNK_SPP CHUNKS OUT MAP...\n");
    return 2;
  }
  uint32_t spp = (uint32_t)atoi(argv[3]);
  int chunks = atoi(argv[4]);
  if (spp < 1 || chunks < 2) return 2;
  int box[4] = {0, 0, 1 << 30, 1 << 30};
  const char *fb = getenv("IBPT_FOCUS_BOX");
  if (fb && sscanf(fb, "%d,%d,%d,%d", &box[0], &box[1], &box[2], &box[3]) != 4) return 2;
  const char *se = getenv("IBPT_SEED");
  uint32_t seed = se ? (uint32_t)atoi(se) : 4242;
  ibpt_diag_t diag;
  char name[IBPT_SCENE_MAX_NAME];
  ibpt_buf_t blob;
  int lerr = bench_load_scene(argv[1], &blob, name, sizeof(name));
  if (lerr) return lerr;
  const ibpt_scene_header_t *h = (const void *)blob.base;
  uint32_t w = h->camera.width, hh = h->camera.height;
  size_t npix = (size_t)w * hh;

  /* The reference of bench/convergence.c (any REF_SPP). */
  char path[1024];
  snprintf(path, sizeof(path), "%s-ref.bin", argv[2]);
  FILE *f = fopen(path, "rb");
  uint32_t hdr[4];
  float *ref = malloc(sizeof(float) * npix * 3), *ref_lt = malloc(sizeof(float) * npix * 3);
  if (!f || fread(hdr, sizeof(hdr), 1, f) != 1 || hdr[1] != w || hdr[2] != hh ||
      fread(ref, sizeof(float), npix * 3, f) != npix * 3 ||
      fread(ref_lt, sizeof(float), npix * 3, f) != npix * 3) {
    fprintf(stderr, "%s: no reference of %ux%u (run bench/convergence first)\n", path, w, hh);
    return 1;
  }
  fclose(f);
  uint8_t *cls = malloc(npix), *reg = calloc(npix, 1);
  if (ibpt_pt_map_classify(blob.base, blob.len, cls, &diag)) return 1;
  bench_regions(w, hh, ref, ref_lt, cls, box, reg);
  size_t count[NREG] = {0};
  for (size_t i = 0; i < npix; i++)
    for (int g = 0; g < NREG; g++) count[g] += reg[i] >> g & 1;
  printf("scene %s %ux%u; %d chunks of %u spp per pass (seed %u); regions (pixels):", name, w, hh,
         chunks, spp, seed);
  for (int g = 0; g < NREG; g++) printf(" %s %zu", reg_name[g], count[g]);
  printf("\n");

  ibpt_device_t *devs[1];
  if (bench_open_devices(getenv("IBPT_KERNEL_DEFINES"), devs, 1) < 1) {
    fprintf(stderr, "no OpenCL device\n");
    return 1;
  }
  ibpt_device_t *dev = devs[0];
  if (ibpt_device_set_scene(dev, blob.base, blob.len, &diag)) {
    fprintf(stderr, "scene: %s\n", diag.msg);
    return 1;
  }
  FILE *out = fopen(argv[5], "wb");
  if (!out) return 1;
  uint32_t nmaps = (uint32_t)(argc - 6), ohdr[4] = {w, hh, nmaps, 0};
  fwrite(ohdr, sizeof(ohdr), 1, out);
  fwrite(cls, 1, npix, out);
  fwrite(reg, 1, npix, out);

  ibpt_pass_params_t base;
  memset(&base, 0, sizeof(base));
  base.seed = seed;
  base.width = w;
  base.height = hh;
  base.max_depth = h->max_depth;
  base.rr_depth = h->rr_depth;
  pass_stats_t pt;
  stats_alloc(&pt, npix);
  base.n_pt = 1.0f;
  base.n_lt = 0.0f;
  if (run_chunks(dev, IBPT_TECH_PT, &base, spp, chunks, npix, &pt)) return 1;
  fwrite(&pt.rays, sizeof(double), 1, out);
  stats_write(out, &pt, npix);
  double ptv[NREG] = {0};
  for (size_t i = 0; i < npix; i++)
    for (int g = 0; g < NREG; g++) ptv[g] += reg[i] >> g & 1 ? pt.var[i] / (double)count[g] : 0;
  printf("pt: rays per sample %.3f, variance per sample:", pt.rays);
  for (int g = 0; g < NREG; g++) printf(" %s %.4g", reg_name[g], ptv[g]);
  printf("\n");
  fflush(stdout);

  uint8_t *map = malloc(npix);
  for (int mi = 6; mi < argc; mi++) {
    unsigned ms, mc;
    if (sscanf(argv[mi], "%u:%u", &ms, &mc) != 2 || ms < 1 || mc < 1 || ms > IBPT_PT_MAP_MAX ||
        mc > IBPT_PT_MAP_MAX)
      return 2;
    uint32_t ms32[2] = {ms, mc};
    fwrite(ms32, sizeof(ms32), 1, out);
    for (size_t i = 0; i < npix; i++)
      map[i] = (uint8_t)(cls[i] == IBPT_PT_CLASS_DIFFUSE   ? 1
                         : cls[i] == IBPT_PT_CLASS_CAUSTIC ? mc
                                                           : ms);
    base.pt_boost = ms == 1 && mc == 1 ? 0 : IBPT_PT_BOOST_MAX;
    if (base.pt_boost && ibpt_device_set_pt_map(dev, map, base.pt_boost, &diag)) {
      fprintf(stderr, "map: %s\n", diag.msg);
      return 1;
    }
    base.n_pt = 1.0f;
    base.n_lt = 1.0f;
    pass_stats_t ps[2];
    for (int t = 0; t < 2; t++) {
      stats_alloc(&ps[t], npix);
      if (run_chunks(dev, t == 0 ? IBPT_TECH_PT : IBPT_TECH_LT, &base, spp, chunks, npix, &ps[t]))
        return 1;
    }
    fwrite(&ps[0].rays, sizeof(double), 1, out);
    fwrite(&ps[1].rays, sizeof(double), 1, out);
    stats_write(out, &ps[0], npix);
    stats_write(out, &ps[1], npix);
    double a[NREG] = {0}, b[NREG] = {0};
    for (size_t i = 0; i < npix; i++)
      for (int g = 0; g < NREG; g++)
        if (reg[i] >> g & 1) {
          a[g] += ps[0].var[i] / (double)count[g];
          b[g] += ps[1].var[i] / (double)count[g];
        }
    printf("map %u:%u: rays per sample PT %.3f LT %.3f; variance per sample (PT pass / LT pass):",
           ms, mc, ps[0].rays, ps[1].rays);
    for (int g = 0; g < NREG; g++) printf(" %s %.4g / %.4g", reg_name[g], a[g], b[g]);
    printf("\n");
    fflush(stdout);
    stats_free(&ps[0]);
    stats_free(&ps[1]);
  }
  fclose(out);
  stats_free(&pt);
  ibpt_device_close(dev);
  free(map);
  free(ref);
  free(ref_lt);
  free(cls);
  free(reg);
  free(blob.base);
  return 0;
}
