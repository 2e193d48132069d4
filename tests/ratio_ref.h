/*
 * Test helpers for --ratio auto / ratio=auto (tests/test_farm.c,
 * tests/test_render.c): an independent, machine-free estimate of each
 * technique's per-sample variance with its standard error, the sqrt(V c)
 * rule, and the standard error of a share the rule gives from variances
 * estimated with a few chunks or results. A share depends on the costs the
 * renderer measured on its machine (a PT pass cost 1.66x an LT pass here,
 * 1.84x on CI's machine): checked against the rule on these variances and
 * the costs it measured itself, never against another renderer's share.
 */
#ifndef IBPT_TEST_RATIO_REF_H
#define IBPT_TEST_RATIO_REF_H

#include <math.h>
#include <stdlib.h>

#include "ibpt/device.h"
#include "ibpt/scene.h"
#include "test_util.h"

/* The tolerance of a variance or share against the independent estimate,
 * in standard errors. */
#define RATIO_TOL_SE 5.0
/* Chunks of the independent estimate: its standard error is then small
 * next to that of an estimate from a few results. One sample per pixel
 * each (a renderer's smallest chunk, whose variance estimate spreads the
 * most): standard errors scaled from them hold for larger chunks too. */
#define RATIO_IND_CHUNKS 128
/* Sample indices of the independent chunks: past every test render's. */
#define RATIO_IND_FIRST_SAMPLE (1u << 20)

/* v[t]: technique t's per-sample variance of the luminance, summed over
 * the pixels, with the MIS weights at 1:1 (what ratio=auto estimates);
 * rel_se[t]: the jackknife standard error of v[t] over the chunks,
 * relative to v[t], times sqrt(K - 1): over sqrt(K' - 1) it is the
 * relative error of an estimate from K' chunks. */
typedef struct {
  double v[2], rel_se[2];
} ratio_ref_t;

/* Estimates `out` on `dev`, which holds the scene `blob` (and the PT map
 * of `boost` where boost > 1), from RATIO_IND_CHUNKS chunks of one sample
 * per pixel of each technique by the renderers' formula sum_i (sum_k
 * y_ki^2 - Y_i^2 / K) / (K - 1). No timing enters. */
static inline void ratio_reference(ibpt_device_t *dev, const ibpt_buf_t *blob, uint32_t seed, uint32_t boost,
                                   ratio_ref_t *out) {
  enum { K = RATIO_IND_CHUNKS };
  const ibpt_scene_header_t *h = (const void *)blob->base;
  size_t pix = (size_t)h->camera.width * h->camera.height;
  ibpt_diag_t diag = {{0}};
  float *film = malloc(sizeof(float) * pix * 4);
  double *y = malloc(sizeof(double) * K * pix), *sum = malloc(sizeof(double) * pix);
  ASSERT(film && y && sum);
  for (uint32_t t = 0; t < 2; t++) {
    double q = 0, qk[K];
    for (size_t i = 0; i < pix; i++) sum[i] = 0;
    for (int k = 0; k < K; k++) {
      ibpt_pass_params_t pp = {0};
      pp.seed = seed;
      pp.n_pt = pp.n_lt = 1.0f;
      pp.pt_boost = boost;
      pp.sample_begin = RATIO_IND_FIRST_SAMPLE + (uint32_t)k;
      pp.sample_count = 1;
      pp.width = h->camera.width;
      pp.height = h->camera.height;
      pp.max_depth = h->max_depth;
      pp.rr_depth = h->rr_depth;
      uint64_t rays = 0;
      ASSERT_EQ_INT(ibpt_device_run_pass(dev, t, &pp, film, &rays, &diag), 0);
      qk[k] = 0;
      for (size_t i = 0; i < pix; i++) {
        double l = 0.2126 * film[4 * i] + 0.7152 * film[4 * i + 1] + 0.0722 * film[4 * i + 2];
        y[(size_t)k * pix + i] = l;
        sum[i] += l;
        qk[k] += l * l;
      }
      q += qk[k];
    }
    double yy = 0;
    for (size_t i = 0; i < pix; i++) yy += sum[i] * sum[i];
    out->v[t] = (q - yy / K) / (K - 1);
    /* Leave chunk j out: q - qk[j] and the sums less y_j, over K - 1 chunks. */
    double loo[K], mean = 0;
    for (int j = 0; j < K; j++) {
      double yyj = 0;
      for (size_t i = 0; i < pix; i++) {
        double sj = sum[i] - y[(size_t)j * pix + i];
        yyj += sj * sj;
      }
      loo[j] = (q - qk[j] - yyj / (K - 1)) / (K - 2);
      mean += loo[j] / K;
    }
    double var = 0;
    for (int j = 0; j < K; j++) var += (loo[j] - mean) * (loo[j] - mean);
    var *= (double)(K - 1) / K;
    ASSERT(out->v[t] > 0);
    out->rel_se[t] = sqrt(var) / out->v[t] * sqrt((double)(K - 1));
  }
  free(film);
  free(y);
  free(sum);
}

/* The sqrt(V c) rule's PT share, clamped to [0.1, 0.9] as the daemon and
 * ibpt-render clamp it. */
static inline double ratio_rule(double v_pt, double v_lt, double c_pt, double c_lt) {
  double a = sqrt(v_pt * c_pt), b = sqrt(v_lt * c_lt), s = a / (a + b);
  return s < 0.1 ? 0.1 : s > 0.9 ? 0.9 : s;
}

/* The standard error of the rule's share at s from variances estimated
 * with k_pt and k_lt chunks, and of the reference's own: d s / d ln(V_pt
 * / V_lt) = s (1 - s) / 2. */
static inline double ratio_share_se(const ratio_ref_t *ref, double s, double k_pt, double k_lt) {
  double e = 0, k[2] = {k_pt, k_lt};
  for (int t = 0; t < 2; t++)
    e += ref->rel_se[t] * ref->rel_se[t] * (1.0 / (k[t] - 1) + 1.0 / (RATIO_IND_CHUNKS - 1));
  return s * (1 - s) / 2 * sqrt(e);
}

/* ibpt-render's merges as --ratio auto counts and times them: set
 * ratio_on_progress as on_progress with a zeroed ratio_progress_t. */
typedef struct {
  uint64_t spp[2], chunks[2];
  double busy[2];
} ratio_progress_t;

static inline void ratio_on_progress(void *user, const ibpt_render_progress_t *p) {
  ratio_progress_t *rp = user;
  uint64_t spp[2] = {p->spp_pt, p->spp_lt};
  for (int t = 0; t < 2; t++) rp->chunks[t] += spp[t] != rp->spp[t];
  rp->spp[0] = p->spp_pt;
  rp->spp[1] = p->spp_lt;
  rp->busy[0] = p->busy_pt;
  rp->busy[1] = p->busy_lt;
}

/* Checks a finished --ratio auto render `r` (its merges in `rp`) against
 * the rule on `ref` and its own costs (device seconds per pass of its
 * merged chunks): at least 3 chunks of each technique merged (the pilot;
 * fewer leaves the share at 1:1), and the share within RATIO_TOL_SE
 * standard errors. Prints under `what`. */
static inline void ratio_check_offline(const ratio_ref_t *ref, const ratio_progress_t *rp, double share,
                                       const char *what) {
  ASSERT(rp->chunks[0] >= 3 && rp->chunks[1] >= 3 && rp->busy[0] > 0 && rp->busy[1] > 0);
  double c[2] = {rp->busy[0] / (double)rp->spp[0], rp->busy[1] / (double)rp->spp[1]};
  double want = ratio_rule(ref->v[0], ref->v[1], c[0], c[1]);
  double se = ratio_share_se(ref, want, (double)rp->chunks[0], (double)rp->chunks[1]);
  printf("%s: PT share %.3f from %llu : %llu chunks, cost %.3g : %.3g s per pass; the rule on the independent "
         "V (%.4g : %.4g) and those costs %.3f +- %.3f (z = %.2f)\n",
         what, share, (unsigned long long)rp->chunks[0], (unsigned long long)rp->chunks[1], c[0], c[1], ref->v[0],
         ref->v[1], want, se, (share - want) / se);
  ASSERT(fabs(share - want) <= RATIO_TOL_SE * se + 1e-9);
}

#endif
