/*
 * libFuzzer harness for glTF import: every input goes through
 * ibpt_gltf_load_memory(), the code the daemon's import child runs on a
 * submitted .glb or .gltf (the JSON checks, then assimp from memory). An
 * input that starts with "glTF" is a .glb; any other is a .gltf whose only
 * buffers can be data: URIs (no file is served, so a URI naming a file is
 * refused, never opened). The contract checked: a refusal has a reason
 * naming the input; an accepted model has finite vertices inside the
 * coordinate cap, unit shading normals, material indices in range and
 * finite, nonnegative light emission.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "internal.h"

static void check(int cond, const char *what, const char *why) {
  if (!cond) {
    fprintf(stderr, "fuzz_gltf: contract broken: %s (reason \"%s\")\n", what, why);
    abort();
  }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  ibpt_scene_desc_t desc;
  memset(&desc, 0, sizeof(desc));
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  /* Odd sizes at an animation frame (gltf_anim.c reads the animations),
   * even ones without. */
  ibpt_scene_frame_t fr = {(int32_t)(size % 7), 24};
  ibpt_gltf_opts_t o = {&xf, NULL, -1, 1, NULL, size % 2 ? &fr : NULL};
  ibpt_desc_camera_t cam;
  int has = 0;
  char why[IBPT_WHY_MAX] = "";
  int is_glb = size >= 4 && memcmp(data, "glTF", 4) == 0;
  int err = ibpt_gltf_load_memory("fuzz.glb", (const char *)data, size, is_glb, NULL, 0, &o, &desc, &cam, &has, why);
  if (err) {
    check(strncmp(why, "fuzz.glb: ", 10) == 0, "a refusal without the file's name", why);
  } else {
    check(has, "accepted without a camera", why);
    for (uint32_t i = 0; i < desc.num_triangles; i++) {
      const ibpt_desc_triangle_t *t = &desc.triangles[i];
      check(t->material < desc.num_materials, "material index", why);
      for (int k = 0; k < 3; k++) {
        double n2 = 0;
        for (int j = 0; j < 3; j++) {
          check(isfinite(t->v[k][j]) && fabs(t->v[k][j]) <= IBPT_SCENE_COORD_MAX, "vertex", why);
          n2 += (double)t->n[k][j] * t->n[k][j];
        }
        if (t->has_normals) check(fabs(n2 - 1.0) < 1e-3, "shading normal not of unit length", why);
      }
    }
    for (uint32_t i = 0; i < desc.num_lights; i++)
      for (int j = 0; j < 3; j++)
        check(isfinite(desc.lights[i].emission[j]) && desc.lights[i].emission[j] >= 0, "light emission", why);
  }
  ibpt_scene_desc_free(&desc);
  return 0;
}
