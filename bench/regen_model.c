/*
 * SIMT model of path regeneration (issue 11; after the GPU review's
 * ../shared/gpu/regen_model.c): runs the kernels' own path code on the
 * host (pt_path_start / pt_path_bounce, lt_path_start / lt_path_bounce),
 * one bounce loop iteration at a time, for warps of 32 consecutive
 * work-items (consecutive pixels, or light-path indices, of one lane),
 * each with a queue of Q samples (PT: Q * m(p) paths with the PT
 * multiplier map), and replays them in lockstep two ways:
 *   - as traced to the end (IBPT_REGEN=0): the warp runs path j of every
 *     lane together and reconverges after the longest;
 *   - with regeneration (IBPT_REGEN=1): every lane walks its own queue,
 *     one bounce per warp iteration, until the longest queue is done.
 * Figures: lane use = useful lane-iterations (a live path's bounce) over
 * 32 x warp iterations; traversal efficiency = BVH node visits over 32 x
 * the widest lane's visits per traversal section of each iteration (the
 * closest hit, the shadow ray, and LT's light-point shadow ray at a
 * start). No memory effects, no shading cost. Built by
 * bench/run_regen_model.sh against a copy of kernels/ whose traversal
 * counts node visits into sim_visits[any_hit].
 *
 * ptorder: ptmap with the work-items' pixels in the device's order with
 * the map (ibpt_pt_map_order: by falling multiplier), as the PT kernel
 * takes them.
 *
 * usage: regen_model SCENE.json pt|lt|ptmap|ptorder Q [WIDTH HEIGHT]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/device.h"
#include "ibpt/scene.h"
#include "bench_util.h"
#include "integrator/path_lt.h"
#include "integrator/path_pt.h"

long sim_visits[2];
int sim_kind;

#define WARP 32
/* Paths a lane's queue may hold: Q at most 64 times the map's 16. */
#define MAX_QUEUE_PATHS 1024

typedef struct {
  int n, cap;
  int *closest, *shadow, *start; /* node visits per iteration */
  int *first;                    /* 1 where a path starts */
  int paths;
  int *path_end;                 /* iteration after each path's last */
} lane_t;

static void push(lane_t *L, int c, int s, int st, int first) {
  if (L->n == L->cap) {
    L->cap = L->cap ? 2 * L->cap : 256;
    L->closest = realloc(L->closest, L->cap * sizeof(int));
    L->shadow = realloc(L->shadow, L->cap * sizeof(int));
    L->start = realloc(L->start, L->cap * sizeof(int));
    L->first = realloc(L->first, L->cap * sizeof(int));
    if (!L->closest || !L->shadow || !L->start || !L->first) exit(2);
  }
  L->closest[L->n] = c;
  L->shadow[L->n] = s;
  L->start[L->n] = st;
  L->first[L->n] = first;
  L->n++;
}

static int imax(int a, int b) { return a > b ? a : b; }

int main(int argc, char **argv) {
  if (argc < 4) {
    fprintf(stderr, "usage: regen_model SCENE.json pt|lt|ptmap|ptorder Q [WIDTH HEIGHT]\n");
    return 2;
  }
  int lt = strcmp(argv[2], "lt") == 0, use_order = strcmp(argv[2], "ptorder") == 0;
  int use_map = use_order || strcmp(argv[2], "ptmap") == 0;
  int q = atoi(argv[3]);
  uint32_t w = argc > 5 ? (uint32_t)atoi(argv[4]) : 0, h = argc > 5 ? (uint32_t)atoi(argv[5]) : 0;
  if (q < 1 || q > 64) return 2;
  ibpt_buf_t blob;
  char name[256];
  ibpt_pass_params_t pp;
  if (bench_host_scene(argv[1], w, h, (uint32_t)q, &blob, name, sizeof name, &pp)) return 1;
  scene_t sc = scene_view((const unsigned char *)blob.base);
  uint32_t n = pp.width * pp.height;
  uint8_t *map = calloc(n, 1);
  if (!map) return 2;
  memset(map, 1, n);
  if (use_map) {
    pp.pt_boost = IBPT_PT_BOOST_DEFAULT;
    ibpt_diag_t d;
    if (ibpt_pt_map_compute(blob.base, blob.len, pp.pt_boost, map, &d)) return 1;
  }
  uint32_t *order = malloc((size_t)n * sizeof(uint32_t));
  if (!order) return 2;
  if (use_order)
    ibpt_pt_map_order(map, n, order);
  else
    for (uint32_t i = 0; i < n; i++) order[i] = i;
  float *film = calloc((size_t)n * 4, sizeof(float));
  lane_t lanes[WARP];
  memset(lanes, 0, sizeof lanes);
  for (int l = 0; l < WARP; l++) lanes[l].path_end = malloc(MAX_QUEUE_PATHS * sizeof(int));
  double useful = 0, it_lock = 0, it_regen = 0, work = 0, t_lock = 0, t_regen = 0, rays = 0;
  double paths = 0;
  for (uint32_t w0 = 0; w0 < n; w0 += WARP) {
    int nl = (int)(n - w0 < WARP ? n - w0 : WARP);
    for (int l = 0; l < nl; l++) {
      lane_t *L = &lanes[l];
      L->n = L->paths = 0;
      uint32_t idx = order[w0 + (uint32_t)l], m = map[idx];
      for (uint32_t t = 0; t < (uint32_t)q * m; t++) {
        uint32_t s = t / m;
        ibpt_u32 nr = 0;
        sim_visits[0] = sim_visits[1] = 0;
        int live;
        if (lt) {
          lt_path_t P;
          live = lt_path_start(&sc, &pp, map, rng_init_pass(pp.seed, IBPT_TECH_LT, s, idx, n), film,
                               &P, &nr);
          int st = (int)sim_visits[1], first = 1;
          while (live) {
            sim_visits[0] = sim_visits[1] = 0;
            live = lt_path_bounce(&sc, &pp, map, film, &P, &nr);
            push(L, (int)sim_visits[0], (int)sim_visits[1], st, first);
            work += (double)(sim_visits[0] + sim_visits[1] + st);
            st = first = 0;
          }
          if (first && st) { /* no ray left the light: the start alone */
            push(L, 0, 0, st, 1);
            work += st;
          }
        } else {
          pt_path_t P;
          pt_path_start(&sc, &pp, idx, (float)m,
                        rng_init(pp.seed, IBPT_TECH_PT, s * m + t % m, idx), &P);
          int first = 1;
          do {
            sim_visits[0] = sim_visits[1] = 0;
            live = pt_path_bounce(&sc, &pp, &P, &nr);
            push(L, (int)sim_visits[0], (int)sim_visits[1], 0, first);
            work += (double)(sim_visits[0] + sim_visits[1]);
            first = 0;
          } while (live);
        }
        rays += nr;
        paths++;
        L->path_end[L->paths++] = L->n;
      }
      useful += L->n;
    }
    /* Traced to the end: path j of every lane together. */
    int maxpaths = 0;
    for (int l = 0; l < nl; l++) maxpaths = imax(maxpaths, lanes[l].paths);
    for (int j = 0; j < maxpaths; j++) {
      int len = 0;
      for (int l = 0; l < nl; l++) {
        if (j >= lanes[l].paths) continue;
        int b = j ? lanes[l].path_end[j - 1] : 0;
        len = imax(len, lanes[l].path_end[j] - b);
      }
      for (int i = 0; i < len; i++) {
        int mc = 0, ms = 0, mst = 0;
        for (int l = 0; l < nl; l++) {
          if (j >= lanes[l].paths) continue;
          int b = j ? lanes[l].path_end[j - 1] : 0;
          if (b + i >= lanes[l].path_end[j]) continue;
          mc = imax(mc, lanes[l].closest[b + i]);
          ms = imax(ms, lanes[l].shadow[b + i]);
          mst = imax(mst, lanes[l].start[b + i]);
        }
        t_lock += mc + ms + mst;
      }
      it_lock += len;
    }
    /* Regeneration: every lane walks its own list. */
    int len = 0;
    for (int l = 0; l < nl; l++) len = imax(len, lanes[l].n);
    for (int i = 0; i < len; i++) {
      int mc = 0, ms = 0, mst = 0;
      for (int l = 0; l < nl; l++) {
        if (i >= lanes[l].n) continue;
        mc = imax(mc, lanes[l].closest[i]);
        ms = imax(ms, lanes[l].shadow[i]);
        mst = imax(mst, lanes[l].start[i]);
      }
      t_regen += mc + ms + mst;
    }
    it_regen += len;
  }
  /* One row of bench/run_regen_model.sh's table. */
  printf("| %s | %s | %d | %.2f | %.2f | %.1f%% | %.1f%% | %.2fx | %.1f%% | %.1f%% | %.2fx |\n",
         name, argv[2], q, rays / paths, useful / paths, 100 * useful / (WARP * it_lock),
         100 * useful / (WARP * it_regen), it_lock / it_regen, 100 * work / (WARP * t_lock),
         100 * work / (WARP * t_regen), t_lock / t_regen);
  return 0;
}
