/*
 * Kernel tests on a real OpenCL device (PoCL here): BVH traversal in the
 * kernel agrees with a brute-force host intersection of every primitive,
 * for closest hits and for shadow (any-hit) queries, on random rays.
 */
#include <stdlib.h>

#include "bvh/intersect.h"
#include "ibpt/device.h"
#include "render_util.h"
#include "scene_gen.h"
#include "test_util.h"

#define NUM_RAYS 50000


int main(void) {
  test_require_opencl();
  ibpt_diag_t diag = {{0}};
  ibpt_device_t *dev;
  int err = ibpt_device_open(0, &dev, &diag);
  if (err) {
    fprintf(stderr, "test_kernels: cannot open OpenCL device 0: %s\n", diag.msg);
    return 1;
  }
  printf("device: %s\n", ibpt_device_info(dev)->name);
  ibpt_scene_desc_t d;
  ASSERT(gen_random_scene(&d, 4000, 300, 11) == 0);
  ibpt_buf_t blob;
  ASSERT_EQ_INT(ibpt_scene_compile(&d, 0, 0, &blob, &diag), 0);
  ibpt_scene_desc_free(&d);
  ASSERT_EQ_INT(ibpt_device_set_scene(dev, blob.base, blob.len, &diag), 0);

  float *rays = malloc(sizeof(float) * 6 * NUM_RAYS);
  float *tmax = malloc(sizeof(float) * NUM_RAYS);
  float *out_t = malloc(sizeof(float) * NUM_RAYS);
  uint32_t *out_p = malloc(sizeof(uint32_t) * NUM_RAYS);
  uint64_t s = 99;
  for (int i = 0; i < NUM_RAYS; i++) {
    for (int a = 0; a < 3; a++) rays[6 * i + a] = 5 * gen_float(&s) - 2.5f;
    vec3 dir = v3_normalize(v3(2 * gen_float(&s) - 1, 2 * gen_float(&s) - 1, 2 * gen_float(&s) - 1));
    rays[6 * i + 3] = dir.x;
    rays[6 * i + 4] = dir.y;
    rays[6 * i + 5] = dir.z;
    tmax[i] = i % 2 ? 3.0e38f : 4 * gen_float(&s);
  }
  scene_t sc = scene_view((const unsigned char *)blob.base);

  /* Closest hits. */
  ASSERT_EQ_INT(ibpt_device_trace(dev, rays, tmax, NUM_RAYS, 0, out_t, out_p, &diag), 0);
  int hits = 0, ties = 0;
  for (int i = 0; i < NUM_RAYS; i++) {
    ray_t r;
    r.o = v3_load(rays + 6 * i);
    r.d = v3_load(rays + 6 * i + 3);
    float tb;
    uint32_t pb;
    int gb = gen_brute_force(&sc, r, tmax[i], &tb, &pb);
    if (!gb) {
      if (out_t[i] >= 0) fprintf(stderr, "ray %d: kernel hit at %g, brute force missed\n", i, out_t[i]);
      ASSERT(out_t[i] < 0);
      continue;
    }
    hits++;
    ASSERT(out_t[i] >= 0);
    ASSERT_NEAR(out_t[i], tb, 1e-4 * tb);
    if (out_p[i] != pb) {
      ties++;
      ASSERT_NEAR(out_t[i], tb, 1e-5 * tb);
    }
  }
  printf("closest hit: %d of %d rays hit, %d ties, all agree\n", hits, NUM_RAYS, ties);
  ASSERT(hits > NUM_RAYS / 10);
  ASSERT(ties < NUM_RAYS / 1000 + 5);

  /* Any-hit (shadow rays). */
  ASSERT_EQ_INT(ibpt_device_trace(dev, rays, tmax, NUM_RAYS, 1, out_t, out_p, &diag), 0);
  int occluded = 0;
  for (int i = 0; i < NUM_RAYS; i++) {
    ray_t r;
    r.o = v3_load(rays + 6 * i);
    r.d = v3_load(rays + 6 * i + 3);
    float tb;
    uint32_t pb;
    int gb = gen_brute_force(&sc, r, tmax[i], &tb, &pb);
    ASSERT_EQ_INT(out_t[i] >= 0, gb);
    if (gb) {
      occluded++;
      ASSERT(out_t[i] < tmax[i]);
    }
  }
  printf("any hit: %d of %d occluded, all agree\n", occluded, NUM_RAYS);
  free(rays);
  free(tmax);
  free(out_t);
  free(out_p);
  free(blob.base);
  ibpt_device_close(dev);
  printf("test_kernels: all passed\n");
  return 0;
}
