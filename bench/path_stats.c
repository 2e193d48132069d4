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
  (void)w;
  n_weight[strategy] += 1.0;
  if (k == 1) n_weight_k1 += 1.0;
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
    printf("one-segment LE (light point to lens): traced %.3f, unoccluded %.3f\n", k1_rays / samples,
           n_weight_k1 / samples);
    printf("vertex LE (v to lens): traced %.3f, unoccluded %.3f; LI splats %.5f\n",
           le_traced / samples, (n_weight[MIS_LE] - n_weight_k1) / samples,
           n_weight[MIS_LI] / samples);
    printf("non-delta vertices whose LE was culled before the ray %.3f (behind the lens, off the "
           "film, black BSDF)\n",
           (verts - n_delta - le_traced) / samples);
  } else {
    printf("VE shadow rays %.3f, unoccluded %.3f; VI hits %.4f\n", conn / samples,
           n_weight[MIS_VE] / samples, n_weight[MIS_VI] / samples);
    printf("non-delta vertices whose connection was culled before the ray %.3f\n",
           (verts - n_delta - conn) / samples);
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
