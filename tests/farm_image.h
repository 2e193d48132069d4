/*
 * Test helper for the farm tests: a job's EXR from the daemon against a
 * clean local render of the same sample indices (cornell-caustic, ibpt,
 * `spp` of each technique, the job's seed): every 8x8 tile agrees to 1e-4
 * relative, the EXR says those counts, and the image is not black.
 */
#ifndef IBPT_TEST_FARM_IMAGE_H
#define IBPT_TEST_FARM_IMAGE_H

#include "farm_util.h"
#include "ibpt/image.h"
#include "render_util.h"
#include "test_util.h"

/* `http`: the daemon's address; `dir`: a folder for the downloaded file. */
static inline void farm_check_image(const char *http, const char *dir, const char *id, int size, int spp, int seed,
                                    const char *what) {
  char url[400], path[1024];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", http, id);
  farm_buf_t img;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &img), 200);
  snprintf(path, sizeof(path), "%s/final.exr", dir);
  FILE *f = fopen(path, "wb");
  ASSERT(f != NULL);
  fwrite(img.data, 1, img.len, f);
  fclose(f);
  free(img.data);
  int w, h, spt, slt;
  float *farm;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &w, &h, &farm, &diag), 0);
  ASSERT_EQ_INT(w, size);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_pt", &spt, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_lt", &slt, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(spt, spp);
  ASSERT_EQ_INT(slt, spp);
  double mean = 0;
  for (size_t i = 0; i < (size_t)size * size * 3; i++) mean += farm[i];
  ASSERT(mean > 0);
  ibpt_device_t *devs[2];
  int ndev = open_test_devices(devs, 2);
  ASSERT(ndev >= 1);
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, (uint32_t)size, (uint32_t)size, &blob), 0);
  ibpt_render_result_t r;
  ASSERT_EQ_INT(render_blob(devs, ndev, &blob, IBPT_TECHNIQUE_IBPT, (uint32_t)spp, (uint32_t)seed, &r), 0);
  float *clean = malloc(sizeof(float) * (size_t)size * size * 3);
  ibpt_render_result_image(&r, clean, NULL, NULL);
  ASSERT(tiles_agree(farm, clean, size, 1e-4, what));
  free(farm);
  free(clean);
  ibpt_render_result_free(&r);
  free(blob.base);
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
}

#endif
