/*
 * libFuzzer harness for the compiled-scene blob validation
 * (ibpt_scene_validate, which every worker runs on the blobs it is sent):
 * a refusal has a message; an accepted blob is walked by the kernels' own
 * light code compiled as host C (choosing lights, sampling emission and
 * connections, the densities of points on area lights, textured emitters'
 * cells and texture lookups included), rays are traced through its BVH
 * (closest and any hit: nodes, leaf packets, cut-out lookups), and the
 * first and last element of
 * every section (the list of ibpt_types.h, through the host view) is read,
 * so that ASan sees any read the validation let out of bounds.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "bvh/intersect.h"
#include "light/light.h"

static void check(int cond, const char *what, const ibpt_diag_t *diag) {
  if (!cond) {
    fprintf(stderr, "fuzz_blob: contract broken: %s (diag \"%s\")\n", what, diag->msg);
    abort();
  }
}

/* Validates one fuzzer input and walks it when accepted; returns 0. */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  /* Blobs arrive 16-byte aligned (the worker's buffers); the exact size
   * is what the header must name. */
  unsigned char *buf = aligned_alloc(16, (size + 15) & ~(size_t)15);
  if (!buf) return 0;
  memcpy(buf, data, size);
  ibpt_diag_t diag = {{0}};
  int rc = ibpt_scene_validate(buf, size, &diag);
  if (rc != 0) {
    check(rc < 0 && diag.msg[0] != '\0', "refusal without a message", &diag);
    free(buf);
    return 0;
  }
  ibpt_scene_blob_view_t view;
  ibpt_scene_blob_view(buf, &view);
  volatile unsigned char sink = 0;
#define FUZZ_SECTION_TOUCH_(name, type, num)                                      \
  if (view.header->num > 0) {                                                     \
    sink ^= ((const unsigned char *)view.name)[0];                                \
    sink ^= ((const unsigned char *)(view.name + view.header->num))[-1];          \
  }
  IBPT_BLOB_SECTIONS(FUZZ_SECTION_TOUCH_)
#undef FUZZ_SECTION_TOUCH_
  (void)sink;
  scene_t sc = scene_view(buf);
  static const float u[6][5] = {{0.1f, 0.2f, 0.3f, 0.4f, 0.5f},   {0.9f, 0.7f, 0.05f, 0.6f, 0.3f},
                                {0.0f, 0.0f, 0.0f, 0.0f, 0.0f},   {0.99999994f, 0.99999994f, 0.5f, 0.99f, 0.01f},
                                {0.5f, 0.999f, 0.001f, 0.5f, 0.5f}, {0.33f, 0.5f, 0.99999994f, 0.2f, 0.8f}};
  for (int k = 0; k < 6; k++) {
    light_sample_t ls;
    (void)light_sample_emit(&sc, u[k][0], u[k][1], u[k][2], u[k][3], u[k][4], &ls);
    (void)light_sample(&sc, v3(0.1f, 0.2f, 0.3f), u[k][0], u[k][1], u[k][2], &ls);
  }
  for (ibpt_u32 li = 0; li < sc.h->num_lights && li < 64; li++) {
    if (scene_lights(&sc)[li].type != IBPT_LIGHT_AREA) continue;
    for (int k = 0; k < 6; k++) {
      (void)light_pdf_area(&sc, li, u[k][1], u[k][2] * (1.0f - u[k][1]));
      (void)light_emission(&sc, li, v3(0, 1, 0), v3(0, 1, 0), u[k][3], u[k][4]);
    }
  }
  /* Rays through the BVH (the kernels' traversal as host C): nodes, leaf
   * packets and the primitives they name, as far as validation let them
   * point, in both trees. Aimed from outside at the scene's centre and from the centre
   * out, closest and any hit. */
  vec3 c = v3_gload(sc.h->bound_center);
  float rad = sc.h->bound_radius;
  for (int k = 0; k < 6; k++) {
    vec3 d = v3_normalize(v3(u[k][0] - 0.5f, u[k][1] - 0.5f + 1e-3f, u[k][2] - 0.5f));
    ray_t r;
    r.o = v3_madd(c, d, -2.0f * rad);
    r.d = d;
    hit_t h;
    (void)scene_intersect(&sc, r, 0.0f, 3.0e38f, k & 1, &h);
    /* The 8-wide tree CPU devices traverse, where the blob has one:
     * closest hit (bvh_closest8, leaves on its stack) and any hit. */
    if (sc.h->num_nodes8 > 0) {
      (void)bvh_closest8(&sc, r, 0.0f, 3.0e38f, &h);
      (void)bvh_traverse(&sc, r, 0.0f, 3.0e38f, 1, 1, &h);
    }
    r.o = c;
    (void)scene_intersect(&sc, r, 0.0f, 3.0e38f, !(k & 1), &h);
    if (sc.h->num_nodes8 > 0) {
      (void)bvh_closest8(&sc, r, 0.0f, 3.0e38f, &h);
      (void)bvh_traverse(&sc, r, 0.0f, 3.0e38f, 1, 1, &h);
    }
  }
  free(buf);
  return 0;
}
