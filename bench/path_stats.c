/*
 * Where the rays of a PT or LT sample go (issue 11 item 7; not a test):
 * runs the kernels' own path code on the host (pt_path_start /
 * pt_path_bounce, lt_path_start / lt_path_bounce, the same draws as the
 * device) for every pixel (light-path index) of a scene for S samples,
 * and counts, per sample, through the MIS record hooks (mis.h):
 *   - extension rays (one per bounce) and connection rays (the rest);
 *   - scattering vertices by depth (the path length distribution), the
 *     delta ones (no connection), and how each path ended (escaped, at
 *     max_depth, or at a vertex: roulette or an absorbing BSDF sample);
 *   - connections that reach their shadow ray (the pixel hook, LT; the
 *     shadow rays themselves, PT), those unoccluded (a weight recorded),
 *     and so the non-delta vertices whose connection was culled before
 *     any ray (behind the lens, outside the film, a black BSDF value, a
 *     light sample facing away).
 * No pt_boost map (every pixel m = 1), counts n_PT = n_LT = 1 as
 * render_bench's ibpt. Deterministic: rays and counts, no timings.
 *
 * usage: path_stats SCENE.json pt|lt [SPP] [WIDTH HEIGHT]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/device.h"
#include "ibpt/scene.h"
#include "bench_util.h"
#include "integrator/path_lt.h"
#include "integrator/path_pt.h"

/* Depths counted one by one; deeper vertices share the last bin. */
#define DEPTH_BINS 12

static double n_vertex[DEPTH_BINS], n_delta, n_pixel, n_weight[4], n_weight_k1;
/* Weights of the paths of one segment: LT's LE and PT's VI (k = 1). */
static double w_le_k1, n_vi_k1, w_vi_k1;
/* Unoccluded connections (VE, LE of k >= 2) by weight: below 1e-3,
 * 1e-2, 0.1, 0.5, and above; and the sum of their weights. */
#define WEIGHT_BINS 5
static double w_hist[2][WEIGHT_BINS], w_sum[2];
static int bounce_vertex; /* a vertex was recorded in the current bounce */

void mis_record_vertex(int side, int index, vec3 p, vec3 ng, vec3 ns, const ibpt_material_t *mat) {
  (void)side;
  (void)p;
  (void)ng;
  (void)ns;
  if (!mat || index < 1) return; /* the lens, the light point, the environment */
  n_vertex[index < DEPTH_BINS ? index : DEPTH_BINS - 1] += 1.0;
  if (bsdf_is_delta(mat)) n_delta += 1.0;
  bounce_vertex = 1;
}

void mis_record_weight(int strategy, int k, vec3 endpoint, vec3 endpoint_n, ibpt_u32 light,
                       float w) {
  (void)endpoint;
  (void)endpoint_n;
  (void)light;
  n_weight[strategy] += 1.0;
  if (k == 1 && strategy == MIS_LE) n_weight_k1 += 1.0, w_le_k1 += w;
  if (k == 1 && strategy == MIS_VI) n_vi_k1 += 1.0, w_vi_k1 += w;
  if (strategy == MIS_VE || (strategy == MIS_LE && k >= 2)) {
    int side = strategy == MIS_LE, b = w < 1e-3f ? 0 : w < 1e-2f ? 1 : w < 0.1f ? 2 : w < 0.5f ? 3 : 4;
    w_hist[side][b] += 1.0;
    w_sum[side] += w;
  }
}

void mis_record_pixel(ibpt_u32 pixel) {
  (void)pixel;
  n_pixel += 1.0;
}

int main(int argc, char **argv) {
  if (argc < 3) {
    fprintf(stderr, "usage: path_stats SCENE.json pt|lt [SPP] [WIDTH HEIGHT]\n");
    return 2;
  }
  int lt = strcmp(argv[2], "lt") == 0;
  uint32_t spp = argc > 3 ? (uint32_t)atoi(argv[3]) : 1;
  uint32_t w = argc > 5 ? (uint32_t)atoi(argv[4]) : 0, h = argc > 5 ? (uint32_t)atoi(argv[5]) : 0;
  if (spp < 1 || spp > 1024) return 2;
  ibpt_buf_t blob;
  char name[256];
  ibpt_pass_params_t pp;
  if (bench_host_scene(argv[1], w, h, spp, &blob, name, sizeof name, &pp)) return 1;
  scene_t sc = scene_view((const unsigned char *)blob.base);
  uint32_t n = pp.width * pp.height;
  float *film = calloc((size_t)n * 4, sizeof(float));
  if (!film) return 2;
  double samples = 0, rays = 0, k1_rays = 0, ext = 0, escaped = 0, at_max = 0, at_vertex = 0, no_start = 0;
  for (uint32_t s = 0; s < spp; s++) {
    for (uint32_t idx = 0; idx < n; idx++) {
      ibpt_u32 nr = 0;
      samples += 1.0;
      int live;
      if (lt) {
        lt_path_t P;
        live = lt_path_start(&sc, &pp, NULL, rng_init_pass(pp.seed, IBPT_TECH_LT, s, idx, n), film,
                             &P, &nr);
        if (!live) no_start += 1.0;
        k1_rays += nr;
        while (live) {
          bounce_vertex = 0;
          ibpt_u32 depth = P.n;
          ext += 1.0;
          live = lt_path_bounce(&sc, &pp, NULL, film, &P, &nr);
          if (!live) {
            if (!bounce_vertex)
              depth + 2 > pp.max_depth ? (at_max += 1.0) : (escaped += 1.0);
            else
              at_vertex += 1.0;
          }
        }
      } else {
        pt_path_t P;
        pt_path_start(&sc, &pp, idx, 1.0f, rng_init(pp.seed, IBPT_TECH_PT, s, idx), &P);
        do {
          bounce_vertex = 0;
          ibpt_u32 m = P.m;
          if (m <= pp.max_depth) ext += 1.0;
          live = pt_path_bounce(&sc, &pp, &P, &nr);
          if (!live) {
            if (!bounce_vertex)
              m > pp.max_depth ? (at_max += 1.0) : (escaped += 1.0);
            else
              m == pp.max_depth ? (at_max += 1.0) : (at_vertex += 1.0);
          }
        } while (live);
      }
      rays += nr;
    }
  }
  double verts = 0;
  for (int i = 0; i < DEPTH_BINS; i++) verts += n_vertex[i];
  double conn = rays - ext;
  printf("scene %s %ux%u, %s, %u spp (%.0f samples), max_depth %u, rr_depth %u\n", name, pp.width,
         pp.height, lt ? "lt" : "pt", spp, samples, pp.max_depth, pp.rr_depth);
  printf("rays per sample %.3f: extension %.3f, connection (shadow) %.3f\n", rays / samples,
         ext / samples, conn / samples);
  printf("scattering vertices per sample %.3f, of which delta %.3f\n", verts / samples,
         n_delta / samples);
  if (lt) {
    /* The pixel hook runs where a weight is computed: for a vertex's
     * LE before its shadow ray, for the one-segment LE after it (only
     * when unoccluded), for LI (no ray) always. */
    double le_traced = n_pixel - n_weight[MIS_LI] - n_weight_k1;
    printf("paths that leave no light %.4f\n", no_start / samples);
    uint32_t left = 0, area = 0;
    for (uint32_t i = 0; i < sc.h->num_lights; i++) {
      area += scene_lights(&sc)[i].type == IBPT_LIGHT_AREA || scene_lights(&sc)[i].type == IBPT_LIGHT_ENV;
      left += (scene_lights(&sc)[i].flags & IBPT_LIGHT_FLAG_NO_DIRECT_LE) != 0;
    }
    printf("area lights and environment left to VI without the one-segment LE (mis_direct_le): %u "
           "of %u\n", left, area);
    printf("one-segment LE (light point to lens): traced %.3f, unoccluded %.3f, mean weight %.4f\n",
           k1_rays / samples, n_weight_k1 / samples, n_weight_k1 > 0 ? w_le_k1 / n_weight_k1 : 0.0);
    printf("vertex LE (v to lens): traced %.3f, unoccluded %.3f; LI splats %.5f\n",
           le_traced / samples, (n_weight[MIS_LE] - n_weight_k1) / samples,
           n_weight[MIS_LI] / samples);
    printf("non-delta vertices whose LE was culled before the ray %.3f (behind the lens, off the "
           "film, black BSDF)\n",
           (verts - n_delta - le_traced) / samples);
  } else {
    printf("VE shadow rays %.3f, unoccluded %.3f; VI hits %.4f, of one segment %.4f (mean weight "
           "%.4f)\n", conn / samples, n_weight[MIS_VE] / samples, n_weight[MIS_VI] / samples,
           n_vi_k1 / samples, n_vi_k1 > 0 ? w_vi_k1 / n_vi_k1 : 0.0);
    printf("non-delta vertices whose connection was culled before the ray %.3f\n",
           (verts - n_delta - conn) / samples);
  }
  {
    double n = 0;
    for (int b = 0; b < WEIGHT_BINS; b++) n += w_hist[lt][b];
    printf("unoccluded %s connections by weight: <1e-3 %.3f, <1e-2 %.3f, <0.1 %.3f, <0.5 %.3f, "
           ">=0.5 %.3f (per sample), mean weight %.4f\n", lt ? "vertex LE" : "VE",
           w_hist[lt][0] / samples, w_hist[lt][1] / samples, w_hist[lt][2] / samples,
           w_hist[lt][3] / samples, w_hist[lt][4] / samples, n > 0 ? w_sum[lt] / n : 0.0);
  }
  printf("paths ended: escaped %.3f, at max_depth %.4f, at a vertex (roulette or absorbed) %.3f\n",
         escaped / samples, at_max / samples, at_vertex / samples);
  printf("scattering vertices by depth (per sample):");
  for (int i = 1; i < DEPTH_BINS; i++)
    printf(" %d%s:%.3f", i, i == DEPTH_BINS - 1 ? "+" : "", n_vertex[i] / samples);
  printf("\n");
  free(film);
  free(blob.base);
  return 0;
}
