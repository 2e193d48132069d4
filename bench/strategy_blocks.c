/*
 * Per-strategy variance by 8x8 block (issue 11; not a test): which of
 * IBPT's four strategies (VI, VE of the PT pass, LE, LI of the LT pass)
 * carries the variance of the blocks where IBPT is worse than pt at equal
 * rays. Renders pt, IBPT, and IBPT with one strategy's contributions kept
 * (-DIBPT_STRATEGY_MASK through $IBPT_KERNEL_DEFINES: the weights are
 * unchanged, so for one seed the four parts sum to the IBPT image), each
 * over SEEDS seeds at SPP samples per pixel, and estimates every pixel's
 * variance per render from the spread over the seeds (no reference
 * needed). A block's figure is its mean pixel variance x the rays a
 * render traced; pt's over IBPT's is the equal-rays ratio (< 1: IBPT is
 * worse). Prints the count of worse blocks, the worst ones with each
 * strategy's share of IBPT's variance and of its mean, and the largest
 * single (seed, pixel) share of each strategy's block variance (near 1:
 * one firefly carries it).
 *
 * usage: strategy_blocks SCENE.json SPP SEEDS [TOP]
 * environment: IBPT_CONV_SIZE=WxH (another film size), IBPT_PT_BOOST=K
 * (IBPT's K, 1 off; default IBPT_PT_BOOST_DEFAULT), IBPT_RATIO=auto (the
 * full IBPT render at --ratio auto; the parts stay 1:1, whose counts do
 * not depend on the mask), IBPT_BLOCK=X,Y (also print that block),
 * IBPT_PARTS=LIST (the parts to render, e.g. "LE,LI"; default all four, and
 * the IBPT image: "ibpt,VI,VE,LE,LI"), IBPT_SEED0=S (the first seed, default 1), IBPT_VAR_OUT=FILE (per-pixel
 * variances then sums over the seeds, doubles, each variant's in turn), IBPT_PT_MULT=M (pt renders M x
 * SPP per seed, its variance scaled to SPP: pt's rare paths seen as often
 * as IBPT's at pixels of multiplier M).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench_util.h"
#include "ibpt/device.h"
#include "ibpt/scene.h"

/* Variants: pt, IBPT at 1:1, its four strategies apart, and IBPT as
 * configured (auto ratio) when asked. */
enum { V_PT, V_IBPT, V_VI, V_VE, V_LE, V_LI, V_PTPASS, V_LTPASS, V_AUTO, NVAR };
static const char *const var_name[NVAR] = {"pt", "ibpt", "VI", "VE", "LE", "LI", "PT pass",
                                           "LT pass", "ibpt auto"};
/* The strategy masks (bits 1 << MIS_VI .. MIS_LI of kernels/integrator/mis.h). */
static const int var_mask[NVAR] = {15, 15, 1, 2, 4, 8, 0, 0, 15};
#define BLOCK 8
/* At most this many devices of each variant are opened. */
#define MAX_DEVS 8

typedef struct {
  double *sum, *sq; /* per pixel (channel mean) sums over the seeds */
  double *maxdev;   /* per pixel: the largest squared deviation term seen */
  double rays;
  int used;
} acc_t;

int main(int argc, char **argv) {
  if (argc != 4 && argc != 5) {
    fprintf(stderr, "usage: strategy_blocks SCENE.json SPP SEEDS [TOP]\n");
    return 2;
  }
  uint32_t spp = (uint32_t)atoi(argv[2]);
  int seeds = atoi(argv[3]), top = argc == 5 ? atoi(argv[4]) : 12;
  const char *boost_env = getenv("IBPT_PT_BOOST"), *ratio = getenv("IBPT_RATIO");
  uint32_t boost = boost_env ? (uint32_t)atoi(boost_env) : IBPT_PT_BOOST_DEFAULT;
  int with_auto = ratio && !strcmp(ratio, "auto");
  const char *s0 = getenv("IBPT_SEED0");
  uint32_t seed0 = s0 ? (uint32_t)atoi(s0) : 1;
  const char *pm = getenv("IBPT_PT_MULT");
  uint32_t pt_mult = pm ? (uint32_t)atoi(pm) : 1;
  if (pt_mult < 1) pt_mult = 1;
  int want_x = -1, want_y = -1;
  const char *wb = getenv("IBPT_BLOCK");
  if (wb && sscanf(wb, "%d,%d", &want_x, &want_y) != 2) return 2;
  if (spp < 1 || seeds < 2 || boost < 1 || boost > IBPT_PT_BOOST_MAX) return 2;
  ibpt_diag_t diag;
  char name[IBPT_SCENE_MAX_NAME];
  ibpt_buf_t blob;
  int lerr = bench_load_scene(argv[1], &blob, name, sizeof(name));
  if (lerr) return lerr;
  const ibpt_scene_header_t *h = (const void *)blob.base;
  uint32_t w = h->camera.width, hh = h->camera.height;
  size_t npix = (size_t)w * hh;
  const char *env_defs = getenv("IBPT_KERNEL_DEFINES");
  char *base_defs = env_defs ? strdup(env_defs) : NULL;
  char defs[512];

  /* One set of devices per kernel variant (masks 15, 1, 2, 4, 8). */
  ibpt_device_t *devs[16][MAX_DEVS];
  int ndevs[16] = {0};
  const int masks[5] = {15, 1, 2, 4, 8};
  const char *parts_env = getenv("IBPT_PARTS");
  for (int k = 0; k < 5; k++) {
    /* Only the masks of the parts asked for (pt and ibpt use 15). */
    if (k > 0 && parts_env) {
      char list[64], item[16];
      snprintf(list, sizeof(list), ",%s,", parts_env);
      snprintf(item, sizeof(item), ",%s,", var_name[V_VI + k - 1]);
      if (!strstr(list, item)) continue;
    }
    /* The mask on top of the caller's own defines. */
    snprintf(defs, sizeof(defs), "%s -DIBPT_STRATEGY_MASK=%d", base_defs ? base_defs : "",
             masks[k]);
    ndevs[masks[k]] = bench_open_devices(masks[k] == 15 ? base_defs : defs, devs[masks[k]],
                                         MAX_DEVS);
    if (!ndevs[masks[k]]) {
      fprintf(stderr, "no OpenCL device for mask %d\n", masks[k]);
      return 1;
    }
  }
  printf("scene %s %ux%u, %d devices; %d seeds from %u at %u spp (pt %u spp, variance scaled to "
         "%u); IBPT 1:1 (parts), K = %u\n", name, w, hh, ndevs[15], seeds, seed0, spp,
         spp * pt_mult, spp, boost);

  acc_t acc[NVAR];
  for (int v = 0; v < NVAR; v++) {
    acc[v].sum = calloc(npix, sizeof(double));
    acc[v].sq = calloc(npix, sizeof(double));
    acc[v].maxdev = calloc(npix, sizeof(double));
    acc[v].rays = 0;
    acc[v].used = v != V_AUTO || with_auto;
  }
  const char *parts = getenv("IBPT_PARTS");
  if (parts) {
    /* Only the parts named (pt always): the others stay zero. */
    char list[64];
    snprintf(list, sizeof(list), ",%s,", parts);
    for (int v = V_IBPT; v <= V_LI; v++) {
      char item[16];
      snprintf(item, sizeof(item), ",%s,", var_name[v]);
      acc[v].used = strstr(list, item) != NULL;
    }
  }
  /* Without the IBPT image its place is taken by the sum of the parts
   * rendered. */
  int ibpt_summed = !acc[V_IBPT].used;
  acc[V_IBPT].used = 1;
  float *img[NVAR];
  for (int v = 0; v < NVAR; v++) img[v] = malloc(sizeof(float) * npix * 3);
  double *vals = malloc(sizeof(double) * npix * (size_t)seeds * NVAR);
  for (int s = 0; s < seeds; s++) {
    for (int v = 0; v < NVAR; v++) {
      if (!acc[v].used || v == V_PTPASS || v == V_LTPASS || (v == V_IBPT && ibpt_summed)) {
        if (v != V_AUTO) memset(img[v], 0, sizeof(float) * npix * 3);
        continue;
      }
      ibpt_render_result_t r;
      ibpt_render_opts_t o;
      memset(&o, 0, sizeof(o));
      o.technique = v == V_PT ? IBPT_TECHNIQUE_PT : IBPT_TECHNIQUE_IBPT;
      o.spp = v == V_PT ? spp * pt_mult : spp;
      o.seed = seed0 + (uint32_t)s;
      o.pt_boost = v == V_PT ? 0 : boost;
      o.ratio_auto = v == V_AUTO;
      o.rr_depth_override = UINT32_MAX;
      int m = var_mask[v];
      if (ibpt_render_local(devs[m], ndevs[m], blob.base, blob.len, &o, &r, &diag)) {
        fprintf(stderr, "render: %s\n", diag.msg);
        return 1;
      }
      ibpt_render_result_image(&r, img[v], NULL, NULL);
      acc[v].rays += (double)r.rays / seeds / (v == V_PT ? pt_mult : 1);
      if (v == V_AUTO)
        printf("<!-- ibpt auto seed %d: PT %llu + LT %llu -->\n", s,
               (unsigned long long)r.spp_pt, (unsigned long long)r.spp_lt);
      ibpt_render_result_free(&r);
    }
    for (size_t i = 0; i < npix * 3; i++) {
      img[V_PTPASS][i] = img[V_VI][i] + img[V_VE][i];
      img[V_LTPASS][i] = img[V_LE][i] + img[V_LI][i];
      if (ibpt_summed) img[V_IBPT][i] = img[V_PTPASS][i] + img[V_LTPASS][i];
    }
    for (int v = 0; v < NVAR; v++) {
      if (!acc[v].used) continue;
      for (size_t i = 0; i < npix; i++) {
        double x = ((double)img[v][3 * i] + img[v][3 * i + 1] + img[v][3 * i + 2]) / 3;
        vals[((size_t)v * seeds + s) * npix + i] = x;
        acc[v].sum[i] += x;
      }
    }
    fprintf(stderr, "seed %d of %d done\n", s + 1, seeds);
  }
  /* Variances (two passes over the kept values: no cancellation). */
  for (int v = 0; v < NVAR; v++) {
    if (!acc[v].used) continue;
    for (size_t i = 0; i < npix; i++) {
      double mean = acc[v].sum[i] / seeds;
      for (int s = 0; s < seeds; s++) {
        double d = vals[((size_t)v * seeds + s) * npix + i] - mean;
        double t = d * d / (seeds - 1);
        if (v == V_PT) t *= pt_mult;
        acc[v].sq[i] += t;
        if (t > acc[v].maxdev[i]) acc[v].maxdev[i] = t;
      }
    }
  }
  /* Every IBPT variant traces the same rays (the mask drops splats, not
   * paths). */
  double ibpt_rays = 0;
  for (int v = V_IBPT; v <= V_LI; v++)
    if (acc[v].rays > ibpt_rays) ibpt_rays = acc[v].rays;
  for (int v = V_IBPT; v <= V_LTPASS; v++) acc[v].rays = ibpt_rays;

  /* Blocks. */
  int bw = (int)(w / BLOCK), bh = (int)(hh / BLOCK), nb = bw * bh;
  double *bvar[NVAR], *bmean[NVAR], *bmax[NVAR];
  for (int v = 0; v < NVAR; v++) {
    bvar[v] = calloc((size_t)nb, sizeof(double));
    bmean[v] = calloc((size_t)nb, sizeof(double));
    bmax[v] = calloc((size_t)nb, sizeof(double));
    if (!acc[v].used) continue;
    for (int b = 0; b < nb; b++) {
      int bx = (b % bw) * BLOCK, by = (b / bw) * BLOCK;
      for (int y = by; y < by + BLOCK; y++)
        for (int x = bx; x < bx + BLOCK; x++) {
          size_t i = (size_t)y * w + (size_t)x;
          bvar[v][b] += acc[v].sq[i] / (BLOCK * BLOCK);
          bmean[v][b] += acc[v].sum[i] / seeds / (BLOCK * BLOCK);
          if (acc[v].maxdev[i] > bmax[v][b]) bmax[v][b] = acc[v].maxdev[i];
        }
      bmax[v][b] = bvar[v][b] > 0 ? bmax[v][b] / (bvar[v][b] * BLOCK * BLOCK) : 0;
    }
  }
  printf("rays per render: pt %.4g, ibpt %.4g (%.2fx)%s\n", acc[V_PT].rays, acc[V_IBPT].rays,
         acc[V_IBPT].rays / acc[V_PT].rays, with_auto ? "" : "; IBPT_RATIO=auto adds ibpt auto");
  if (with_auto)
    printf("rays per render, ibpt auto: %.4g (%.2fx pt)\n", acc[V_AUTO].rays,
           acc[V_AUTO].rays / acc[V_PT].rays);
  int order[NVAR] = {V_IBPT, V_AUTO};
  for (int k = 0; k < 2; k++) {
    int v = order[k];
    if (!acc[v].used) continue;
    int worse = 0, ranked = 0;
    double tot_pt = 0, tot_i = 0;
    for (int b = 0; b < nb; b++) {
      tot_pt += bvar[V_PT][b];
      tot_i += bvar[v][b];
      if (!(bvar[V_PT][b] > 0) && !(bvar[v][b] > 0)) continue;
      ranked++;
      worse += bvar[V_PT][b] * acc[V_PT].rays < bvar[v][b] * acc[v].rays;
    }
    printf("%s: %d of %d blocks worse than pt at equal rays; whole image variance ratio "
           "pt/%s at equal rays %.3g\n", var_name[v], worse, ranked, var_name[v],
           tot_pt * acc[V_PT].rays / (tot_i * acc[v].rays));
  }
  /* Whole-image shares of IBPT's variance. */
  {
    double tot[NVAR] = {0};
    for (int v = 0; v < NVAR; v++)
      for (int b = 0; b < nb; b++) tot[v] += bvar[v][b];
    printf("whole image, variance per render: pt %.4g, ibpt %.4g; shares of ibpt's: VI %.3f, VE "
           "%.3f, LE %.3f, LI %.3f (PT pass %.3f, LT pass %.3f)\n", tot[V_PT], tot[V_IBPT],
           tot[V_VI] / tot[V_IBPT], tot[V_VE] / tot[V_IBPT], tot[V_LE] / tot[V_IBPT],
           tot[V_LI] / tot[V_IBPT], tot[V_PTPASS] / tot[V_IBPT], tot[V_LTPASS] / tot[V_IBPT]);
  }
  /* Per pixel class of the map (diffuse, specular, caustic first): the
   * variance sums and shares, and the equal-rays ratio. */
  {
    uint8_t *cls = malloc(npix);
    if (cls && ibpt_pt_map_classify(blob.base, blob.len, cls, &diag) == 0) {
      static const char *const cname[3] = {"diffuse", "specular", "caustic"};
      for (int c = 0; c < 3; c++) {
        double t[NVAR] = {0};
        size_t n = 0;
        for (size_t i = 0; i < npix; i++) {
          if (cls[i] != c) continue;
          n++;
          for (int v = 0; v < NVAR; v++) t[v] += acc[v].sq[i];
        }
        if (!n || !(t[V_IBPT] > 0)) continue;
        printf("class %s (%zu pixels, m = %u): variance pt %.4g, ibpt %.4g (equal samples %.3g, "
               "equal rays %.3g); shares of ibpt's: VI %.3f, VE %.3f, LE %.3f, LI %.3f\n",
               cname[c], n, c == 0 ? 1u : ibpt_pt_map_multiplier(boost, (unsigned)c), t[V_PT],
               t[V_IBPT], t[V_PT] / t[V_IBPT],
               t[V_PT] * acc[V_PT].rays / (t[V_IBPT] * acc[V_IBPT].rays), t[V_VI] / t[V_IBPT],
               t[V_VE] / t[V_IBPT], t[V_LE] / t[V_IBPT], t[V_LI] / t[V_IBPT]);
      }
    }
    free(cls);
  }
  /* Per-pixel variances, for later study: PREFIX.var (doubles, npix per
   * variant in the order of var_name) when $IBPT_VAR_OUT names it. */
  const char *vout = getenv("IBPT_VAR_OUT");
  if (vout) {
    FILE *f = fopen(vout, "wb");
    if (f) {
      for (int v = 0; v < NVAR; v++) fwrite(acc[v].sq, sizeof(double), npix, f);
      for (int v = 0; v < NVAR; v++) fwrite(acc[v].sum, sizeof(double), npix, f);
      fclose(f);
    }
  }
  /* The worst blocks of IBPT at 1:1 by equal-rays ratio. */
  int *idx = malloc(sizeof(int) * (size_t)nb);
  double *ratio_b = malloc(sizeof(double) * (size_t)nb);
  int n_idx = 0;
  for (int b = 0; b < nb; b++) {
    double q = bvar[V_IBPT][b] > 0 ? bvar[V_PT][b] * acc[V_PT].rays /
                                          (bvar[V_IBPT][b] * acc[V_IBPT].rays)
                                    : 1e300;
    ratio_b[b] = q;
    idx[n_idx++] = b;
  }
  for (int i = 1; i < n_idx; i++) /* insertion sort by ratio, ascending */
    for (int j = i; j > 0 && ratio_b[idx[j]] < ratio_b[idx[j - 1]]; j--) {
      int t = idx[j];
      idx[j] = idx[j - 1];
      idx[j - 1] = t;
    }
  printf("\n| block (x,y) | ratio pt/ibpt (equal rays) | var pt | var ibpt | VI | VE | LE | LI | "
         "mean pt | mean ibpt | mean VI | VE | LE | LI | top (seed,pixel) share: pt | ibpt | VI | "
         "VE | LE | LI |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
         "---|---|\n");
  for (int k = 0; k < n_idx + 1; k++) {
    int b;
    if (k < top && k < n_idx)
      b = idx[k];
    else if (k == n_idx && want_x >= 0)
      b = (want_y / BLOCK) * bw + want_x / BLOCK;
    else
      continue;
    if (b < 0 || b >= nb) continue;
    printf("| (%d,%d) | %.3g | %.3g | %.3g |", (b % bw) * BLOCK, (b / bw) * BLOCK, ratio_b[b],
           bvar[V_PT][b], bvar[V_IBPT][b]);
    for (int v = V_VI; v <= V_LI; v++)
      printf(" %.3f |", bvar[V_IBPT][b] > 0 ? bvar[v][b] / bvar[V_IBPT][b] : 0);
    printf(" %.3g | %.3g |", bmean[V_PT][b], bmean[V_IBPT][b]);
    for (int v = V_VI; v <= V_LI; v++) printf(" %.3g |", bmean[v][b]);
    int vs[6] = {V_PT, V_IBPT, V_VI, V_VE, V_LE, V_LI};
    for (int j = 0; j < 6; j++) printf(" %.2f |", bmax[vs[j]][b]);
    printf("\n");
  }
  for (int v = 0; v < NVAR; v++) {
    free(acc[v].sum);
    free(acc[v].sq);
    free(acc[v].maxdev);
    free(img[v]);
    free(bvar[v]);
    free(bmean[v]);
    free(bmax[v]);
  }
  free(vals);
  free(idx);
  free(ratio_b);
  for (int k = 0; k < 5; k++)
    for (int i = 0; i < ndevs[masks[k]]; i++) ibpt_device_close(devs[masks[k]][i]);
  free(base_defs);
  free(blob.base);
  return 0;
}
