/*
 * The scale benchmark's timer: reads a scene (an ibpt-scene/1 JSON or a
 * glTF file) with ibpt_scene_load, compiles it (BVH included) with
 * ibpt_scene_compile, and prints the time of each, the triangle and
 * texel counts, the blob size and the peak resident set size.
 *   scale_import SCENE
 */
#include <stdio.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <time.h>

#include "ibpt/scene.h"

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: scale_import SCENE\n");
    return 2;
  }
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  double t0 = now();
  if (ibpt_scene_load(argv[1], &d, &diag) != 0) {
    fprintf(stderr, "%s\n", diag.msg);
    return 1;
  }
  double t1 = now();
  ibpt_buf_t blob = {NULL, 0};
  if (ibpt_scene_compile(&d, 0, 0, &blob, &diag) != 0) {
    fprintf(stderr, "%s\n", diag.msg);
    return 1;
  }
  double t2 = now();
  struct rusage ru;
  getrusage(RUSAGE_SELF, &ru);
  printf("triangles %u textures %u texel_bytes %llu import_s %.2f compile_bvh_s %.2f blob_mib %.1f peak_rss_mib %.0f\n",
         d.num_triangles, d.num_textures, (unsigned long long)d.texel_bytes, t1 - t0, t2 - t1,
         (double)blob.len / 1048576.0, (double)ru.ru_maxrss / 1024.0);
  free(blob.base);
  ibpt_scene_desc_free(&d);
  return 0;
}
