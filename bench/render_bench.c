/*
 * Render-core benchmark (not a test): for each scene given, at its own
 * resolution, samples per second and rays per second of the pt, lt and
 * ibpt techniques on 1 and on 2 OpenCL devices; then the BVH build time
 * of random triangle soups of 100k and 1M triangles. Prints a Markdown
 * table.
 *
 * usage: render_bench [--spp N] [--only pt|lt|ibpt] [--no-bvh] [--size WxH] [--max-devices N]
 *                     SCENE.json...
 * --size renders every scene at WxH instead of its own film size;
 * --max-devices uses at most N devices (default 2).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ibpt/scene.h"
#include "ibpt/device.h"

static double now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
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

int main(int argc, char **argv) {
  uint32_t spp = 16;
  int first = 1, only = -1, bvh = 1, max_devices = 2;
  uint32_t width = 0, height = 0;
  while (first < argc && argv[first][0] == '-') {
    if (!strcmp(argv[first], "--spp") && first + 1 < argc) {
      spp = (uint32_t)atoi(argv[first + 1]);
      first += 2;
    } else if (!strcmp(argv[first], "--only") && first + 1 < argc) {
      only = !strcmp(argv[first + 1], "pt") ? 0 : !strcmp(argv[first + 1], "lt") ? 1 : 2;
      first += 2;
    } else if (!strcmp(argv[first], "--size") && first + 1 < argc) {
      if (sscanf(argv[first + 1], "%ux%u", &width, &height) != 2 || width == 0 || height == 0) {
        fprintf(stderr, "render_bench: --size wants WxH\n");
        return 2;
      }
      first += 2;
    } else if (!strcmp(argv[first], "--max-devices") && first + 1 < argc) {
      max_devices = atoi(argv[first + 1]);
      if (max_devices < 1 || max_devices > 2) {
        fprintf(stderr, "render_bench: --max-devices wants 1 or 2\n");
        return 2;
      }
      first += 2;
    } else if (!strcmp(argv[first], "--no-bvh")) {
      bvh = 0;
      first++;
    } else {
      fprintf(stderr, "render_bench: unknown option %s\n", argv[first]);
      return 2;
    }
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
  printf("devices: %d x %s (%u compute units each), driver %s, %s, LT splat %s, path regeneration %s\n\n",
         nopen, infos[0].name, infos[0].compute_units, infos[0].driver, infos[0].platform,
         infos[0].splat, infos[0].regen ? "on" : "off");
  free(infos);
  printf("| scene | size | technique | devices | spp (PT+LT) | seconds | samples/s | rays/s | "
         "rays/sample | kernel busy |\n");
  printf("|---|---|---|---|---|---|---|---|---|---|\n");
  for (int a = first; a < argc; a++) {
    char name[IBPT_SCENE_MAX_NAME];
    ibpt_buf_t blob;
    if (ibpt_scene_load_blob(argv[a], width, height, &blob, name, sizeof(name), &diag) != 0) {
      fprintf(stderr, "%s: %s\n", argv[a], diag.msg);
      return 1;
    }
    const ibpt_scene_header_t *h = (const void *)blob.base;
    /* Warm-up: builds and caches the kernels, fills the caches. */
    ibpt_render_result_t r;
    if (render(devs, nopen, &blob, IBPT_TECHNIQUE_IBPT, 1, &r) != 0) return 1;
    ibpt_render_result_free(&r);
    const char *names[] = {"pt", "lt", "ibpt"};
    for (int t = 0; t < 3; t++)
      for (int n = 1; n <= nopen; n++) {
        if (only >= 0 && t != only) continue;
        /* Kernel-busy fraction: kernel time from event profiling over
         * wall time, summed over the devices used. */
        double busy0 = 0;
        for (int i = 0; i < n; i++) busy0 += ibpt_device_busy_seconds(devs[i]);
        if (render(devs, n, &blob, (ibpt_technique_t)t, spp, &r) != 0) return 1;
        double busy = -busy0;
        for (int i = 0; i < n; i++) busy += ibpt_device_busy_seconds(devs[i]);
        double paths = (double)(r.spp_pt + r.spp_lt) * h->camera.width * h->camera.height;
        printf("| %s | %ux%u | %s | %d | %llu+%llu | %.2f | %.3g | %.3g | %.2f | %.0f%% |\n", name,
               h->camera.width, h->camera.height, names[t], n, (unsigned long long)r.spp_pt,
               (unsigned long long)r.spp_lt, r.seconds, paths / r.seconds,
               (double)r.rays / r.seconds, (double)r.rays / paths,
               100.0 * busy / (r.seconds * n));
        fflush(stdout);
        ibpt_render_result_free(&r);
      }
    free(blob.base);
  }
  for (int i = 0; i < nopen; i++) ibpt_device_close(devs[i]);
  if (!bvh) return 0;
  printf("\n| BVH build (binned SAH, one thread) | seconds |\n|---|---|\n");
  uint32_t sizes[] = {100000, 1000000};
  for (int i = 0; i < 2; i++)
    printf("| %u random triangles | %.2f |\n", sizes[i], bvh_build_seconds(sizes[i]));
  return 0;
}
