/*
 * Where an ibpt render's time goes beyond its rays (issue 11, equal
 * time): for one scene, the PT multiplier map's host time (on one host
 * thread and on one per CPU), then renders of pt, ibpt without the map
 * and ibpt with it (1:1, --ratio auto, and --ratio auto with the map on
 * one thread, as before it took one per CPU), each with its wall
 * seconds, the process's CPU seconds (all threads, the figure to read on
 * a loaded machine), the device-busy seconds and rays of each pass, and
 * their cost per ray. Variants are interleaved over ROUNDS rounds (the
 * machine's load then hits each alike); a table gives each variant's
 * median. Last, each pass alone on one device by map (pass_costs): what
 * a ray costs by the class of its pixel.
 *
 * usage: ibpt_cost SCENE.json SPP [ROUNDS]   (bench/run_ibpt_cost.sh)
 * $IBPT_PT_BOOST: the map's K (default IBPT_PT_BOOST_DEFAULT).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench_util.h"

typedef struct {
  double busy_pt, busy_lt;
} busy_t;

static void on_progress(void *user, const ibpt_render_progress_t *p) {
  busy_t *b = user;
  b->busy_pt = p->busy_pt;
  b->busy_lt = p->busy_lt;
}

/* The last variant is the one before the map's classes took one host
 * thread per CPU (the same render, its map on one thread). */
enum { V_PT, V_IBPT_NOMAP, V_IBPT_MAP, V_IBPT_MAP_AUTO, V_IBPT_MAP_AUTO_1T, NVAR };
static const char *const var_name[NVAR] = {"pt", "ibpt K=1 1:1", "ibpt map 1:1",
                                           "ibpt map auto", "ibpt map auto, map on 1 thread"};

typedef struct {
  double wall, cpu, busy_pt, busy_lt, rays;
  uint64_t spp_pt, spp_lt;
} row_t;

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

static double median(double *v, int n) {
  qsort(v, (size_t)n, sizeof(double), cmp_double);
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* The PT pass alone on one device, about `spp` samples' paths per pixel
 * in one assignment, each map twice (interleaved): its busy and CPU
 * seconds per ray with no map, the render's map, K at every pixel (each
 * work-item the same work again: a cost per ray above the no-map one
 * there is the launch's, not the rays') and K at the diffuse-first pixels
 * only (the map's ray mix turned over: the rays' own cost by class). */
static void pass_costs(ibpt_device_t *d, const ibpt_buf_t *blob, const uint8_t *map,
                       uint32_t boost, uint32_t spp) {
  const ibpt_scene_header_t *h = (const void *)blob->base;
  size_t npix = (size_t)h->camera.width * h->camera.height;
  uint8_t *maps[4] = {NULL, (uint8_t *)map, malloc(npix), malloc(npix)};
  float *film = malloc(npix * 4 * sizeof(float));
  ibpt_diag_t diag;
  if (!maps[2] || !maps[3] || !film || ibpt_device_set_scene(d, blob->base, blob->len, &diag))
    exit(1);
  memset(maps[2], (int)boost, npix);
  for (size_t i = 0; i < npix; i++) maps[3][i] = map[i] == 1 ? (uint8_t)boost : 1;
  static const char *const what[6] = {"PT, no map", "PT, the map", "PT, K everywhere",
                                      "PT, K at diffuse only", "LT, no map", "LT, the map"};
  printf("\nOne pass alone, one device, about %u paths per pixel in one assignment:\n\n"
         "| pass, map | samples | busy s | CPU s | Mrays | busy ns / ray | CPU ns / ray |\n"
         "|---|---|---|---|---|---|---|\n", spp);
  for (int k = 0; k < 12; k++) {
    int v = k % 6;
    ibpt_pass_params_t pp;
    memset(&pp, 0, sizeof(pp));
    pp.seed = 7;
    pp.n_pt = pp.n_lt = 1.0f;
    pp.pt_boost = v == 0 || v == 4 ? 0 : boost;
    pp.sample_count = v == 2 || v == 3 ? (spp + boost - 1) / boost : spp;
    pp.width = h->camera.width;
    pp.height = h->camera.height;
    pp.max_depth = h->max_depth;
    pp.rr_depth = h->rr_depth;
    if (pp.pt_boost && ibpt_device_set_pt_map(d, maps[v == 5 ? 1 : v], boost, &diag)) exit(1);
    uint64_t rays = 0;
    double b0 = ibpt_device_busy_seconds(d), c0 = bench_cpu_now();
    if (ibpt_device_run_pass(d, v >= 4 ? IBPT_TECH_LT : IBPT_TECH_PT, &pp, film, &rays, &diag)) {
      fprintf(stderr, "pass: %s\n", diag.msg);
      exit(1);
    }
    double busy = ibpt_device_busy_seconds(d) - b0, cpu = bench_cpu_now() - c0;
    printf("| %s | %u | %.2f | %.2f | %.1f | %.0f | %.0f |\n", what[v], pp.sample_count, busy,
           cpu, (double)rays * 1e-6, busy / (double)rays * 1e9, cpu / (double)rays * 1e9);
  }
  free(maps[2]);
  free(maps[3]);
  free(film);
}

static void print_rows(row_t (*rows)[NVAR], int rounds) {
  printf("| round | variant | PT + LT passes | wall s | CPU s | busy PT s | busy LT s | Mrays | "
         "CPU ns / ray | busy ns / ray |\n|---|---|---|---|---|---|---|---|---|---|\n");
  for (int k = 0; k < rounds; k++)
    for (int v = 0; v < NVAR; v++) {
      row_t *w = &rows[k][v];
      printf("| %d | %s | %llu + %llu | %.2f | %.2f | %.2f | %.2f | %.1f | %.0f | %.0f |\n", k + 1,
             var_name[v], (unsigned long long)w->spp_pt, (unsigned long long)w->spp_lt, w->wall,
             w->cpu, w->busy_pt, w->busy_lt, w->rays * 1e-6, w->cpu / w->rays * 1e9,
             (w->busy_pt + w->busy_lt) / w->rays * 1e9);
    }
  printf("\nmedians over the rounds (ratios to pt's of the same round):\n\n"
         "| variant | wall s | CPU s | wall / pt | CPU / pt | rays / pt | CPU per ray / pt's | "
         "busy PT s per pass | busy LT s per pass |\n|---|---|---|---|---|---|---|---|---|\n");
  for (int v = 0; v < NVAR; v++) {
    double wl[64], wr[64], c[64], cr[64], rr[64], cpr[64], bp[64], bl[64];
    for (int k = 0; k < rounds; k++) {
      row_t *w = &rows[k][v], *p = &rows[k][V_PT];
      wl[k] = w->wall;
      wr[k] = w->wall / p->wall;
      c[k] = w->cpu;
      cr[k] = w->cpu / p->cpu;
      rr[k] = w->rays / p->rays;
      cpr[k] = (w->cpu / w->rays) / (p->cpu / p->rays);
      bp[k] = w->spp_pt ? w->busy_pt / (double)w->spp_pt : 0;
      bl[k] = w->spp_lt ? w->busy_lt / (double)w->spp_lt : 0;
    }
    printf("| %s | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.4f | %.4f |\n", var_name[v],
           median(wl, rounds), median(c, rounds), median(wr, rounds), median(cr, rounds), median(rr, rounds), median(cpr, rounds), median(bp, rounds),
           median(bl, rounds));
  }
}

int main(int argc, char **argv) {
  if (argc < 3 || argc > 4) {
    fprintf(stderr, "usage: ibpt_cost SCENE.json SPP [ROUNDS]\n");
    return 2;
  }
  uint32_t spp = (uint32_t)atoi(argv[2]);
  int rounds = argc == 4 ? atoi(argv[3]) : 3;
  const char *boost_env = getenv("IBPT_PT_BOOST");
  uint32_t boost = boost_env ? (uint32_t)atoi(boost_env) : IBPT_PT_BOOST_DEFAULT;
  if (spp < 1 || rounds < 0 || rounds > 64 || boost < 2 || boost > IBPT_PT_BOOST_MAX) return 2;
  char name[IBPT_SCENE_MAX_NAME];
  ibpt_buf_t blob;
  int lerr = bench_load_scene(argv[1], &blob, name, sizeof(name));
  if (lerr) return lerr;
  const ibpt_scene_header_t *h = (const void *)blob.base;
  size_t npix = (size_t)h->camera.width * h->camera.height;
  ibpt_device_t *devs[8];
  int ndev = bench_open_devices(getenv("IBPT_KERNEL_DEFINES"), devs, 8);
  if (ndev == 0) {
    fprintf(stderr, "no device\n");
    return 1;
  }
  printf("scene %s %ux%u, %d x %s, %u spp, K = %u, %d rounds\n\n", name, h->camera.width,
         h->camera.height, ndev, ibpt_device_info(devs[0])->name, spp, boost, rounds);

  /* The map's host time, alone (each render below computes it again):
   * its classes on one host thread and on one per CPU (the default). */
  uint8_t *map = malloc(npix), *cls1 = malloc(npix);
  ibpt_diag_t diag;
  if (!map || !cls1) return 1;
  double map_wall[2], map_cpu[2];
  for (int k = 0; k < 2; k++) {
    double w0 = bench_wall_now(), c0 = bench_cpu_now();
    if (ibpt_pt_map_classify_threads(blob.base, blob.len, k == 0 ? cls1 : map, k == 0 ? 1 : 0,
                                     &diag))
      return 1;
    map_wall[k] = bench_wall_now() - w0;
    map_cpu[k] = bench_cpu_now() - c0;
  }
  if (memcmp(cls1, map, npix)) {
    fprintf(stderr, "the map's classes differ between 1 and N threads\n");
    return 1;
  }
  for (size_t i = 0; i < npix; i++) map[i] = (uint8_t)ibpt_pt_map_multiplier(boost, map[i]);
  free(cls1);
  size_t hist[IBPT_PT_MAP_MAX + 1] = {0};
  double paths = 0;
  for (size_t i = 0; i < npix; i++) {
    hist[map[i]]++;
    paths += map[i];
  }
  printf("map: %.3f s wall, %.3f s CPU on one host thread; %.3f s wall, %.3f s CPU on one per "
         "CPU (the default); pixels by multiplier:", map_wall[0], map_cpu[0], map_wall[1],
         map_cpu[1]);
  for (int m = 1; m <= (int)IBPT_PT_MAP_MAX; m++)
    if (hist[m]) printf(" %d: %zu", m, hist[m]);
  printf("; PT paths per pixel-sample %.3f\n\n", paths / (double)npix);

  /* A warm-up render: the first launches build or load the kernels. */
  {
    ibpt_render_opts_t o;
    memset(&o, 0, sizeof(o));
    o.technique = IBPT_TECHNIQUE_IBPT;
    o.spp = 1;
    o.seed = 99;
    o.rr_depth_override = UINT32_MAX;
    ibpt_render_result_t r;
    if (ibpt_render_local(devs, ndev, blob.base, blob.len, &o, &r, &diag)) return 1;
    ibpt_render_result_free(&r);
  }
  row_t rows[64][NVAR];
  for (int k = 0; k < rounds; k++)
    for (int v = 0; v < NVAR; v++) {
      ibpt_render_opts_t o;
      memset(&o, 0, sizeof(o));
      busy_t b = {0, 0};
      o.technique = v == V_PT ? IBPT_TECHNIQUE_PT : IBPT_TECHNIQUE_IBPT;
      o.spp = spp;
      o.seed = 1 + (uint32_t)k;
      o.pt_boost = v >= V_IBPT_MAP ? boost : 0;
      o.ratio_auto = v >= V_IBPT_MAP_AUTO;
      if (v == V_IBPT_MAP_AUTO_1T)
        setenv("IBPT_PT_MAP_THREADS", "1", 1);
      else
        unsetenv("IBPT_PT_MAP_THREADS");
      o.rr_depth_override = UINT32_MAX;
      o.on_progress = on_progress;
      o.user = &b;
      ibpt_render_result_t r;
      double cw = bench_wall_now(), cc = bench_cpu_now();
      if (ibpt_render_local(devs, ndev, blob.base, blob.len, &o, &r, &diag)) {
        fprintf(stderr, "render: %s\n", diag.msg);
        return 1;
      }
      row_t *w = &rows[k][v];
      w->wall = bench_wall_now() - cw;
      w->cpu = bench_cpu_now() - cc;
      w->busy_pt = b.busy_pt;
      w->busy_lt = b.busy_lt;
      w->rays = (double)r.rays;
      w->spp_pt = r.spp_pt;
      w->spp_lt = r.spp_lt;
      ibpt_render_result_free(&r);
    }
  if (rounds > 0) print_rows(rows, rounds);
  pass_costs(devs[0], &blob, map, boost, spp);
  free(map);
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
  free(blob.base);
  return 0;
}
