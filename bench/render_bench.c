/*
 * Render-core benchmark (not a test): for each scene given, at its own
 * resolution or at the sizes asked for, pixel-samples per second and rays
 * per second of the pt, lt and ibpt techniques on 1 and on 2 OpenCL
 * devices, with the kernel-busy fraction from event profiling; then the
 * BVH build time of random triangle soups of 100k and 1M triangles.
 * Prints Markdown tables.
 *
 * usage: render_bench [--spp N | --paths N] [--only pt|lt|ibpt] [--no-bvh]
 *                     [--size WxH[,WxH|own...]] [--max-devices N] [--rounds R]
 *                     [--trace] SCENE.json...
 * --size renders every scene at each size of the list ("own": its own
 * film size) instead of its own film size alone; --paths N sets each
 * row's spp to N / (W*H) rounded (at least 1), so that every size
 * renders the same number of paths and its rate is not a small
 * render's fixed costs; --max-devices uses at most N devices (default
 * 2); --rounds R runs every row R times, round after round (so that a
 * loaded machine's drift hits every row alike), and prints each row's
 * median with the rounds' range, then whether issue 11's two criteria
 * hold (64x64 no slower per pixel-sample than 256x256; kernel busy above
 * 90% at 256x256); --trace prints every pass kernel's span to stderr.
 *
 * "kernel busy" is the union of the used devices' pass-kernel spans
 * (event profiling) over the render's wall time: the fraction of the
 * time some device had a pass kernel running. With several PoCL devices
 * of one process that is the busy time of their one shared thread pool
 * (their spans are on one clock); "per device" is each device's kernel
 * time over the wall time, averaged over the devices (about 1/n with n
 * PoCL devices, which take turns on the pool). Devices of different
 * platforms have no common clock: their union is not computed ("-").
 */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <sys/resource.h>

#include "ibpt/scene.h"
#include "ibpt/device.h"

static double now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* CPU seconds (user + system) of the process, all threads: a loaded
 * machine's other processes change it far less than the wall time. */
static double cpu_seconds(void) {
  struct rusage ru;
  getrusage(RUSAGE_SELF, &ru);
  return (double)ru.ru_utime.tv_sec + 1e-6 * (double)ru.ru_utime.tv_usec +
         (double)ru.ru_stime.tv_sec + 1e-6 * (double)ru.ru_stime.tv_usec;
}

/* The 1-minute load average, or -1. */
static double load_average(void) {
  double l = -1;
  FILE *f = fopen("/proc/loadavg", "r");
  if (f) {
    if (fscanf(f, "%lf", &l) != 1) l = -1;
    fclose(f);
  }
  return l;
}

static uint64_t rng_state = 12345;
static float frand(void) {
  rng_state = rng_state * 6364136223846793005ull + 1442695040888963407ull;
  return (float)(rng_state >> 40) / 16777216.0f;
}

/* Compile time of a scene of n random triangles of roughly equal size. */
static double bvh_build_seconds(uint32_t n) {
  ibpt_scene_desc_t d;
  memset(&d, 0, sizeof(d));
  d.width = d.height = 16;
  d.max_depth = 8;
  d.rr_depth = 4;
  float cam[9] = {0, 0, 5, 0, 0, 0, 0, 1, 0};
  memcpy(d.camera.origin, cam, 12);
  memcpy(d.camera.target, cam + 3, 12);
  memcpy(d.camera.up, cam + 6, 12);
  d.camera.fov_y_degrees = 40;
  d.camera.focus_distance = 5;
  d.materials = calloc(1, sizeof(*d.materials));
  d.material_names = calloc(1, sizeof(*d.material_names));
  d.num_materials = 1;
  float size = 2.0f / cbrtf((float)n);
  for (uint32_t i = 0; i < n; i++) {
    ibpt_desc_triangle_t t;
    memset(&t, 0, sizeof(t));
    float c[3] = {2 * frand() - 1, 2 * frand() - 1, 2 * frand() - 1};
    for (int v = 0; v < 3; v++)
      for (int a = 0; a < 3; a++) t.v[v][a] = c[a] + size * (frand() - 0.5f);
    if (ibpt_scene_desc_add_triangle(&d, &t) != 0) abort();
  }
  ibpt_buf_t blob;
  ibpt_diag_t diag;
  double t0 = now();
  if (ibpt_scene_compile(&d, 0, 0, &blob, &diag) != 0) {
    fprintf(stderr, "compile: %s\n", diag.msg);
    exit(1);
  }
  double t1 = now();
  free(blob.base);
  ibpt_scene_desc_free(&d);
  return t1 - t0;
}


/* Spans recorded per device and render: one per pass launch, far more
 * than any row here makes (a 1M-path row is a few dozen launches). */
#define SPANS_MAX 65536
/* Film sizes and rounds one run takes at most. */
#define SIZES_MAX 8
#define ROUNDS_MAX 15

typedef struct {
  double seconds, rate, rays, rays_per_sample, busy, busy_dev, per_cpu, load;
  uint64_t spp_pt, spp_lt, launches;
} row_t;

static int cmp_span(const void *a, const void *b) {
  const ibpt_busy_span_t *x = a, *y = b;
  return x->start_ns < y->start_ns ? -1 : x->start_ns > y->start_ns;
}

/* Length of the union of n spans (sorted in place), in seconds. */
static double union_seconds(ibpt_busy_span_t *s, size_t n) {
  qsort(s, n, sizeof(*s), cmp_span);
  uint64_t total = 0, lo = 0, hi = 0;
  for (size_t i = 0; i < n; i++) {
    if (i == 0 || s[i].start_ns > hi) {
      total += hi - lo;
      lo = s[i].start_ns;
      hi = s[i].end_ns;
    } else if (s[i].end_ns > hi) {
      hi = s[i].end_ns;
    }
  }
  if (n) total += hi - lo;
  return 1e-9 * (double)total;
}

static int render(ibpt_device_t **devs, int n, const ibpt_buf_t *blob, ibpt_technique_t tech,
                  uint32_t spp, ibpt_render_result_t *r) {
  ibpt_render_opts_t o;
  memset(&o, 0, sizeof(o));
  o.technique = tech;
  o.spp = spp;
  o.seed = 1;
  o.rr_depth_override = UINT32_MAX;
  ibpt_diag_t diag;
  int err = ibpt_render_local(devs, n, blob->base, blob->len, &o, r, &diag);
  if (err) fprintf(stderr, "render: %s\n", diag.msg);
  return err;
}

/* One row: renders and measures. `one_clock`: the devices share a
 * profiling clock (one platform). */
static int measure(ibpt_device_t **devs, int n, int one_clock, const ibpt_buf_t *blob,
                   ibpt_technique_t tech, uint32_t spp, ibpt_busy_span_t *spans, int trace,
                   row_t *row) {
  const ibpt_scene_header_t *h = (const void *)blob->base;
  size_t counts[2] = {0, 0};
  for (int i = 0; i < n; i++) ibpt_device_record_spans(devs[i], spans + (size_t)i * SPANS_MAX,
                                                       SPANS_MAX, &counts[i]);
  double busy0 = 0;
  for (int i = 0; i < n; i++) busy0 += ibpt_device_busy_seconds(devs[i]);
  row->load = load_average();
  double c0 = cpu_seconds();
  ibpt_render_result_t r;
  int err = render(devs, n, blob, tech, spp, &r);
  double cpu = cpu_seconds() - c0;
  for (int i = 0; i < n; i++) ibpt_device_record_spans(devs[i], NULL, 0, NULL);
  if (err) return err;
  double busy = -busy0;
  for (int i = 0; i < n; i++) busy += ibpt_device_busy_seconds(devs[i]);
  double paths = (double)(r.spp_pt + r.spp_lt) * h->camera.width * h->camera.height;
  row->seconds = r.seconds;
  row->spp_pt = r.spp_pt;
  row->spp_lt = r.spp_lt;
  row->rate = paths / r.seconds;
  row->rays = (double)r.rays / r.seconds;
  row->rays_per_sample = (double)r.rays / paths;
  row->busy_dev = busy / (r.seconds * n);
  row->per_cpu = cpu > 0 ? paths / cpu : 0;
  row->launches = counts[0] + counts[1];
  if (trace) {
    uint64_t t0 = UINT64_MAX;
    for (int i = 0; i < n; i++)
      for (size_t k = 0; k < counts[i]; k++)
        if (spans[(size_t)i * SPANS_MAX + k].start_ns < t0) t0 = spans[(size_t)i * SPANS_MAX + k].start_ns;
    for (int i = 0; i < n; i++)
      for (size_t k = 0; k < counts[i]; k++) {
        const ibpt_busy_span_t *s = &spans[(size_t)i * SPANS_MAX + k];
        fprintf(stderr, "span dev %d launch %zu: %.3f ms .. %.3f ms\n", i, k,
                1e-6 * (double)(s->start_ns - t0), 1e-6 * (double)(s->end_ns - t0));
      }
  }
  /* The spans of both devices side by side, then merged. */
  if (n == 2) memmove(spans + counts[0], spans + SPANS_MAX, counts[1] * sizeof(*spans));
  row->busy = one_clock ? union_seconds(spans, counts[0] + counts[1]) / r.seconds : -1;
  ibpt_render_result_free(&r);
  return 0;
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

/* The median of n values (sorted in place). */
static double median(double *v, int n) {
  qsort(v, (size_t)n, sizeof(*v), cmp_double);
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* Median and range over n rounds of the double at byte offset `off` of a row. */
typedef struct {
  double med, lo, hi;
} stat_t;

static stat_t row_stat(const row_t *rows, int n, size_t off) {
  double v[ROUNDS_MAX];
  for (int k = 0; k < n; k++) memcpy(&v[k], (const char *)&rows[k] + off, sizeof(double));
  stat_t st;
  st.med = median(v, n);
  st.lo = v[0];
  st.hi = v[n - 1];
  return st;
}
#define ROW_STAT(rows, n, field) row_stat((rows), (n), offsetof(row_t, field))

static void print_busy(double b) {
  if (b < 0)
    printf(" - |");
  else
    printf(" %.0f%% |", 100.0 * b);
}

int main(int argc, char **argv) {
  uint32_t spp = 16;
  uint64_t paths_per_row = 0;
  int first = 1, only = -1, bvh = 1, max_devices = 2, rounds = 1, trace = 0;
  uint32_t sizes[SIZES_MAX][2];
  int nsizes = 0;
  while (first < argc && argv[first][0] == '-') {
    if (!strcmp(argv[first], "--spp") && first + 1 < argc) {
      spp = (uint32_t)atoi(argv[first + 1]);
      first += 2;
    } else if (!strcmp(argv[first], "--paths") && first + 1 < argc) {
      paths_per_row = strtoull(argv[first + 1], NULL, 10);
      first += 2;
    } else if (!strcmp(argv[first], "--only") && first + 1 < argc) {
      only = !strcmp(argv[first + 1], "pt") ? 0 : !strcmp(argv[first + 1], "lt") ? 1 : 2;
      first += 2;
    } else if (!strcmp(argv[first], "--size") && first + 1 < argc) {
      const char *p = argv[first + 1];
      while (*p) {
        uint32_t w = 0, h = 0;
        int used = 0;
        if (!strncmp(p, "own", 3)) {
          used = 3;
        } else if (sscanf(p, "%ux%u%n", &w, &h, &used) != 2 || w == 0 || h == 0) {
          fprintf(stderr, "render_bench: --size wants WxH or own, comma-separated\n");
          return 2;
        }
        if (nsizes == SIZES_MAX) {
          fprintf(stderr, "render_bench: at most %d sizes\n", SIZES_MAX);
          return 2;
        }
        sizes[nsizes][0] = w;
        sizes[nsizes][1] = h;
        nsizes++;
        p += used;
        if (*p == ',') p++;
      }
      first += 2;
    } else if (!strcmp(argv[first], "--max-devices") && first + 1 < argc) {
      max_devices = atoi(argv[first + 1]);
      if (max_devices < 1 || max_devices > 2) {
        fprintf(stderr, "render_bench: --max-devices wants 1 or 2\n");
        return 2;
      }
      first += 2;
    } else if (!strcmp(argv[first], "--rounds") && first + 1 < argc) {
      rounds = atoi(argv[first + 1]);
      if (rounds < 1 || rounds > ROUNDS_MAX) {
        fprintf(stderr, "render_bench: --rounds wants 1..%d\n", ROUNDS_MAX);
        return 2;
      }
      first += 2;
    } else if (!strcmp(argv[first], "--no-bvh")) {
      bvh = 0;
      first++;
    } else if (!strcmp(argv[first], "--trace")) {
      trace = 1;
      first++;
    } else {
      fprintf(stderr, "render_bench: unknown option %s\n", argv[first]);
      return 2;
    }
  }
  if (nsizes == 0) {
    sizes[0][0] = sizes[0][1] = 0;
    nsizes = 1;
  }
  ibpt_device_info_t *infos;
  int ndev = 0;
  ibpt_diag_t diag;
  if (ibpt_device_list(&infos, &ndev, &diag) != 0 || ndev == 0) {
    fprintf(stderr, "no OpenCL devices\n");
    return 1;
  }
  ibpt_device_t *devs[2];
  int nopen = 0;
  for (int i = 0; i < ndev && i < max_devices; i++) {
    if (ibpt_device_open(i, &devs[nopen], &diag) != 0) {
      fprintf(stderr, "device %d: %s\n", i, diag.msg);
      return 1;
    }
    nopen++;
  }
  int one_clock = nopen < 2 || !strcmp(infos[0].platform, infos[1].platform);
  printf("devices: %d x %s (%u compute units each), driver %s, %s, LT splat %s, path regeneration %s\n\n",
         nopen, infos[0].name, infos[0].compute_units, infos[0].driver, infos[0].platform,
         infos[0].splat, infos[0].regen ? "on" : "off");
  free(infos);
  int nscenes = argc - first;
  ibpt_buf_t *blobs = calloc((size_t)(nscenes * nsizes) + 1, sizeof(*blobs));
  char(*names)[IBPT_SCENE_MAX_NAME] = calloc((size_t)nscenes + 1, sizeof(*names));
  ibpt_busy_span_t *spans = malloc(2 * SPANS_MAX * sizeof(*spans));
  /* rows[((scene * nsizes + size) * 3 + technique) * 2 + devices - 1][round] */
  size_t nrows = (size_t)nscenes * nsizes * 3 * 2;
  row_t(*rows)[ROUNDS_MAX] = calloc(nrows + 1, sizeof(*rows));
  uint8_t *done = calloc(nrows + 1, 1);
  if (!blobs || !names || !spans || !rows || !done) {
    fprintf(stderr, "render_bench: out of memory\n");
    return 1;
  }
  for (int a = 0; a < nscenes; a++)
    for (int z = 0; z < nsizes; z++) {
      ibpt_buf_t *b = &blobs[a * nsizes + z];
      if (ibpt_scene_load_blob(argv[first + a], sizes[z][0], sizes[z][1], b, names[a],
                               sizeof(names[a]), &diag) != 0) {
        fprintf(stderr, "%s: %s\n", argv[first + a], diag.msg);
        return 1;
      }
      /* A size the list names twice (own = 256x256) is rendered once. */
      const ibpt_scene_header_t *h = (const void *)b->base;
      for (int y = 0; y < z; y++) {
        const ibpt_scene_header_t *g = (const void *)blobs[a * nsizes + y].base;
        if (g && g->camera.width == h->camera.width && g->camera.height == h->camera.height) {
          free(b->base);
          b->base = NULL;
          break;
        }
      }
    }
  const char *tnames[] = {"pt", "lt", "ibpt"};
  const char *header =
      "| scene | size | technique | devices | spp (PT+LT) | seconds | samples/s | rays/s | "
      "rays/sample | kernel busy | per device | launches | samples/CPU-s | load |\n"
      "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
  if (rounds == 1) printf("%s", header);
  for (int round = 0; round < rounds; round++)
    for (int a = 0; a < nscenes; a++)
      for (int z = 0; z < nsizes; z++) {
        const ibpt_buf_t *blob = &blobs[a * nsizes + z];
        if (!blob->base) continue;
        const ibpt_scene_header_t *h = (const void *)blob->base;
        uint32_t pixels = h->camera.width * h->camera.height;
        uint32_t row_spp = spp;
        if (paths_per_row) {
          row_spp = (uint32_t)((paths_per_row + pixels / 2) / pixels);
          if (row_spp < 1) row_spp = 1;
        }
        /* Warm-up: builds and caches the kernels, uploads, fills the caches. */
        ibpt_render_result_t r;
        if (round == 0) {
          if (render(devs, nopen, blob, IBPT_TECHNIQUE_IBPT, 1, &r) != 0) return 1;
          ibpt_render_result_free(&r);
        }
        for (int t = 0; t < 3; t++)
          for (int n = 1; n <= nopen; n++) {
            if (only >= 0 && t != only) continue;
            size_t k = (((size_t)a * nsizes + z) * 3 + t) * 2 + n - 1;
            row_t *row = &rows[k][round];
            if (trace)
              fprintf(stderr, "%s %ux%u %s %d devices, round %d:\n", names[a], h->camera.width,
                      h->camera.height, tnames[t], n, round + 1);
            if (measure(devs, n, one_clock, blob, (ibpt_technique_t)t, row_spp, spans, trace, row))
              return 1;
            done[k] = 1;
            if (rounds > 1) continue;
            printf("| %s | %ux%u | %s | %d | %llu+%llu | %.2f | %.3g | %.3g | %.2f |", names[a],
                   h->camera.width, h->camera.height, tnames[t], n,
                   (unsigned long long)row->spp_pt, (unsigned long long)row->spp_lt, row->seconds,
                   row->rate, row->rays, row->rays_per_sample);
            print_busy(row->busy);
            print_busy(row->busy_dev);
            printf(" %llu | %.3g | %.1f |\n", (unsigned long long)row->launches, row->per_cpu,
                   row->load);
            fflush(stdout);
          }
      }
  if (rounds > 1) {
    printf("Median of %d rounds, [min-max] over the rounds.\n\n%s", rounds, header);
    for (size_t k = 0; k < nrows; k++) {
      if (!done[k]) continue;
      int a = (int)(k / ((size_t)nsizes * 6)), z = (int)(k / 6 % (size_t)nsizes);
      int t = (int)(k / 2 % 3), n = (int)(k % 2) + 1;
      const ibpt_scene_header_t *h = (const void *)blobs[a * nsizes + z].base;
      const row_t *rr = rows[k];
      stat_t rate = ROW_STAT(rr, rounds, rate), busy = ROW_STAT(rr, rounds, busy),
             dev = ROW_STAT(rr, rounds, busy_dev), cpu = ROW_STAT(rr, rounds, per_cpu),
             secs = ROW_STAT(rr, rounds, seconds), load = ROW_STAT(rr, rounds, load),
             rays = ROW_STAT(rr, rounds, rays);
      printf("| %s | %ux%u | %s | %d | %llu+%llu | %.2f | %.3g [%.3g-%.3g] | %.3g | %.2f |",
             names[a], h->camera.width, h->camera.height, tnames[t], n,
             (unsigned long long)rr[0].spp_pt, (unsigned long long)rr[0].spp_lt, secs.med,
             rate.med, rate.lo, rate.hi, rays.med, rr[0].rays_per_sample);
      if (busy.med < 0)
        printf(" - |");
      else
        printf(" %.0f%% [%.0f-%.0f] |", 100 * busy.med, 100 * busy.lo, 100 * busy.hi);
      printf(" %.0f%% [%.0f-%.0f] | %llu | %.3g [%.3g-%.3g] | %.1f [%.1f-%.1f] |\n",
             100 * dev.med, 100 * dev.lo, 100 * dev.hi, (unsigned long long)rr[0].launches,
             cpu.med, cpu.lo, cpu.hi, load.med, load.lo, load.hi);
    }
    /* Issue 11's criteria, on the medians, where the sizes were run. */
    int small = -1, big = -1;
    for (int z = 0; z < nsizes; z++) {
      if (sizes[z][0] == 64 && sizes[z][1] == 64) small = z;
      if (sizes[z][0] == 256 && sizes[z][1] == 256) big = z;
    }
    if (small >= 0 && big >= 0) {
      printf("\nIssue 11's criteria on the medians (64x64 against 256x256 per pixel-sample by wall "
             "time, and by CPU time; kernel busy at 256x256 above 90%%):\n\n");
      int rows_n = 0, wall_ok = 0, cpu_ok = 0, busy_ok = 0, overlap = 0;
      for (int a = 0; a < nscenes; a++)
        for (int t = 0; t < 3; t++)
          for (int n = 1; n <= nopen; n++) {
            size_t ks = (((size_t)a * nsizes + small) * 3 + t) * 2 + n - 1;
            size_t kb = (((size_t)a * nsizes + big) * 3 + t) * 2 + n - 1;
            if (!done[ks] || !done[kb]) continue;
            stat_t ws = ROW_STAT(rows[ks], rounds, rate), wb = ROW_STAT(rows[kb], rounds, rate);
            double cs = ROW_STAT(rows[ks], rounds, per_cpu).med;
            double cb = ROW_STAT(rows[kb], rounds, per_cpu).med;
            double bb = ROW_STAT(rows[kb], rounds, busy).med;
            /* The two sizes' ranges over the rounds overlap: the medians'
             * order is within the load's noise. */
            int within = ws.lo <= wb.hi && wb.lo <= ws.hi;
            rows_n++;
            wall_ok += ws.med >= wb.med;
            cpu_ok += cs >= cb;
            busy_ok += bb > 0.9;
            overlap += within;
            printf("- %s %s, %d device%s: 64x64 / 256x256 = %.2f by wall time (%s%s), %.2f by CPU "
                   "time (%s); kernel busy at 256x256 %.0f%% (%s)\n",
                   names[a], tnames[t], n, n > 1 ? "s" : "", ws.med / wb.med,
                   ws.med >= wb.med ? "holds" : "fails", within ? ", ranges overlap" : "",
                   cs / cb, cs >= cb ? "holds" : "fails", 100 * bb,
                   bb > 0.9 ? "holds" : bb < 0 ? "no common clock" : "fails");
          }
      printf("\nIn all: 64x64 no slower per pixel-sample than 256x256 in %d of %d rows by wall time "
             "(the rounds' ranges of the two sizes overlap in %d), in %d of %d by CPU time; kernel "
             "busy above 90%% at 256x256 in %d of %d.\n",
             wall_ok, rows_n, overlap, cpu_ok, rows_n, busy_ok, rows_n);
    }
  }
  for (int i = 0; i < nscenes * nsizes; i++) free(blobs[i].base);
  free(blobs);
  free(names);
  free(spans);
  free(rows);
  free(done);
  for (int i = 0; i < nopen; i++) ibpt_device_close(devs[i]);
  if (!bvh) return 0;
  printf("\n| BVH build (binned SAH, one thread) | seconds |\n|---|---|\n");
  uint32_t bsizes[] = {100000, 1000000};
  for (int i = 0; i < 2; i++)
    printf("| %u random triangles | %.2f |\n", bsizes[i], bvh_build_seconds(bsizes[i]));
  return 0;
}
