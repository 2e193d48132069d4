/*
 * The sample generator (kernels/util/rng.h, compiled for the host with
 * IBPT_RNG_SOBOL, as the kernels get it from IBPT_KERNEL_DEFINES): the
 * Owen-scrambled Sobol sampler is
 *  - stratified: the first 2^m samples of one key give, in every pair of
 *    draws, a (0,m,2)-net (one point in each of the 2^m elementary
 *    intervals of every shape 2^-a x 2^-(m-a)), which independent random
 *    numbers are not;
 *  - keyed: the same key gives the same draws, another pixel or seed
 *    other ones, and a split of the sample range is the same sequence;
 *  - uniform: each draw's mean and second moment over many keys are
 *    those of U[0,1) within a stated number of standard errors, and draws
 *    of different pairs are uncorrelated.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define IBPT_RNG_SOBOL 1
#include "util/rng.h"
#include "test_util.h"

#define NET_LOG2 10 /* nets of 1024 points */
#define DRAWS 12     /* six pairs of draws per sample, as a path's first bounces */
#define TOL_SE 5.0   /* a 5-sigma miss has probability ~6e-7 per check */

/* 1 when pts (n = 2^m points in [0,1)^2, as 24-bit integers) put exactly
 * one point in each elementary interval of each shape. */
static int is_net(const uint32_t (*pts)[2], int m) {
  int n = 1 << m;
  int *cells = malloc(sizeof(int) * (size_t)n);
  int ok = 1;
  for (int a = 0; a <= m && ok; a++) {
    memset(cells, 0, sizeof(int) * (size_t)n);
    for (int i = 0; i < n; i++) {
      uint32_t cx = a ? pts[i][0] >> (24 - a) : 0, cy = m - a ? pts[i][1] >> (24 - (m - a)) : 0;
      if (cells[(cx << (m - a)) | cy]++) ok = 0;
    }
  }
  free(cells);
  return ok;
}

static void draws_of(uint32_t seed, uint32_t tech, uint32_t sample, uint32_t pixel,
                     uint32_t out[DRAWS]) {
  rng_t r = rng_init(seed, tech, sample, pixel);
  for (int d = 0; d < DRAWS; d++) out[d] = rng_next_u32(&r) >> 8;
}

static void test_sobol_stratified(void) {
  int n = 1 << NET_LOG2;
  uint32_t (*pts)[2] = malloc(sizeof(*pts) * (size_t)n);
  uint32_t dr[DRAWS];
  int nets = 0;
  for (uint32_t pixel = 0; pixel < 8; pixel++)
    for (int pair = 0; pair < DRAWS / 2; pair++) {
      for (int i = 0; i < n; i++) {
        draws_of(7, pixel & 1, (uint32_t)i, pixel, dr);
        pts[i][0] = dr[2 * pair];
        pts[i][1] = dr[2 * pair + 1];
      }
      ASSERT(is_net((const uint32_t(*)[2])pts, NET_LOG2));
      nets++;
    }
  /* The same check on independent draws of another pair: mixing
   * components of two pairs is not a net (the check can fail). */
  for (int i = 0; i < n; i++) {
    draws_of(7, 0, (uint32_t)i, 0, dr);
    pts[i][0] = dr[0];
    pts[i][1] = dr[2];
  }
  ASSERT(!is_net((const uint32_t(*)[2])pts, NET_LOG2));
  printf("sampler: %d pairs x pixels of %d samples are (0,%d,2)-nets; a cross-pair one is not\n",
         nets, n, NET_LOG2);
  free(pts);
}

/* LT: the first light paths of a pass (rng_init_pass) are one net. */
static void test_pass_stratified(void) {
  int n = 1 << NET_LOG2;
  uint32_t (*pts)[2] = malloc(sizeof(*pts) * (size_t)n);
  for (int pair = 0; pair < DRAWS / 2; pair++) {
    for (int i = 0; i < n; i++) {
      rng_t r = rng_init_pass(7, 1, 3, (uint32_t)i, (uint32_t)n);
      for (int d = 0; d < 2 * pair; d++) rng_next_u32(&r);
      pts[i][0] = rng_next_u32(&r) >> 8;
      pts[i][1] = rng_next_u32(&r) >> 8;
    }
    ASSERT(is_net((const uint32_t(*)[2])pts, NET_LOG2));
  }
  printf("sampler: the %d light paths of a pass are a (0,%d,2)-net in every pair\n", n, NET_LOG2);
  free(pts);
}

static void test_keyed(void) {
  uint32_t a[DRAWS], b[DRAWS];
  draws_of(3, 0, 12345, 77, a);
  draws_of(3, 0, 12345, 77, b);
  ASSERT(memcmp(a, b, sizeof(a)) == 0);
  const uint32_t other[4][4] = {{4, 0, 12345, 77}, {3, 1, 12345, 77}, {3, 0, 12346, 77}, {3, 0, 12345, 78}};
  for (int k = 0; k < 4; k++) {
    draws_of(other[k][0], other[k][1], other[k][2], other[k][3], b);
    ASSERT(memcmp(a, b, sizeof(a)) != 0);
  }
  printf("sampler: draws depend on the key only, and on every part of it\n");
}

static void test_uniform(void) {
  const int keys = 200000;
  double s1[DRAWS] = {0}, s2[DRAWS] = {0}, cross = 0;
  uint32_t dr[DRAWS];
  for (int k = 0; k < keys; k++) {
    /* Different pixels and samples, as a render's keys. */
    draws_of(11, 0, (uint32_t)k / 97, (uint32_t)k % 97 * 131, dr);
    for (int d = 0; d < DRAWS; d++) {
      double u = dr[d] / 16777216.0;
      s1[d] += u;
      s2[d] += u * u;
    }
    cross += (dr[0] / 16777216.0 - 0.5) * (dr[2] / 16777216.0 - 0.5);
  }
  double worst = 0;
  for (int d = 0; d < DRAWS; d++) {
    /* Mean 1/2 (sd of u: 1/sqrt(12)), second moment 1/3 (sd sqrt(4/45)). */
    double z1 = (s1[d] / keys - 0.5) / (sqrt(1.0 / 12) / sqrt(keys));
    double z2 = (s2[d] / keys - 1.0 / 3) / (sqrt(4.0 / 45) / sqrt(keys));
    worst = fmax(worst, fmax(fabs(z1), fabs(z2)));
  }
  double zc = (cross / keys) / ((1.0 / 12) / sqrt(keys));
  printf("sampler: %d keys, moments within %.2f standard errors, pair correlation z = %.2f\n", keys,
         worst, zc);
  ASSERT(worst < TOL_SE);
  ASSERT(fabs(zc) < TOL_SE);
}

int main(void) {
  test_sobol_stratified();
  test_pass_stratified();
  test_keyed();
  test_uniform();
  printf("test_sampler: all passed\n");
  return 0;
}
