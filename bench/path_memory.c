/*
 * Memory per path (not a test): renders a scene with max_depth 8 and with
 * 1024 and prints the device memory each path uses (the kernels' private
 * memory per work-item, as the driver reports it) and in total (device
 * buffers), with the depth actually reached. The figures do not depend on
 * max_depth: a path carries one MIS float and a fixed set of registers.
 *
 * usage: path_memory SCENE.json
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "ibpt/device.h"

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: path_memory SCENE.json\n");
    return 2;
  }
  ibpt_diag_t diag;
  char name[IBPT_SCENE_MAX_NAME];
  ibpt_buf_t blob;
  if (ibpt_scene_load_blob(argv[1], 0, 0, &blob, name, sizeof(name), &diag)) {
    fprintf(stderr, "%s: %s\n", argv[1], diag.msg);
    return 1;
  }
  ibpt_device_t *dev;
  if (ibpt_device_open(0, &dev, &diag)) {
    fprintf(stderr, "%s\n", diag.msg);
    return 1;
  }
  const ibpt_scene_header_t *h = (const void *)blob.base;
  printf("| max_depth | private memory per path, PT kernel | per path, LT kernel | device buffers in total | "
         "paths per launch | rays per path (measured) |\n|---|---|---|---|---|---|\n");
  uint32_t depths[2] = {8, 1024};
  for (int i = 0; i < 2; i++) {
    ibpt_render_opts_t o;
    memset(&o, 0, sizeof(o));
    o.technique = IBPT_TECHNIQUE_IBPT;
    o.spp = 4;
    o.seed = 1;
    o.max_depth = depths[i];
    o.rr_depth_override = UINT32_MAX;
    ibpt_render_result_t r;
    if (ibpt_render_local(&dev, 1, blob.base, blob.len, &o, &r, &diag)) {
      fprintf(stderr, "%s\n", diag.msg);
      return 1;
    }
    uint64_t ppt, plt, buf;
    if (ibpt_device_memory(dev, &ppt, &plt, &buf)) return 1;
    double paths = (double)(r.spp_pt + r.spp_lt) * h->camera.width * h->camera.height;
    printf("| %u | %llu B | %llu B | %.3g MB | %u | %.2f |\n", depths[i], (unsigned long long)ppt,
           (unsigned long long)plt, (double)buf / 1e6, h->camera.width * h->camera.height,
           (double)r.rays / paths);
    ibpt_render_result_free(&r);
  }
  ibpt_device_close(dev);
  free(blob.base);
  return 0;
}
