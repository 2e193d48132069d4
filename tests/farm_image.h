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

/* `http`: the daemon's address; `dir`: a folder for the downloaded file
 * (fetched again while the daemon answers otherwise, for up to 60 s: it
 * may be restarting); `devs`: the devices of the clean render. */
static inline void farm_check_image_on(ibpt_device_t **devs, int ndev, const char *http, const char *dir,
                                       const char *id, int size, int spp, int seed, const char *what) {
  char url[400], path[1024];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", http, id);
  snprintf(path, sizeof(path), "%s/job-%s.exr", dir, id);
  ASSERT_EQ_INT(farm_fetch_file(url, path, 60), 200);
  int w, h, spt, slt;
  float *farm;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &w, &h, &farm, &diag), 0);
  ASSERT_EQ_INT(w, size);
  ASSERT_EQ_INT(h, size);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_pt", &spt, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_lt", &slt, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(spt, spp);
  ASSERT_EQ_INT(slt, spp);
  unlink(path);
  double mean = 0;
  for (size_t i = 0; i < (size_t)size * size * 3; i++) mean += farm[i];
  ASSERT(mean > 0);
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  float *clean = render_clean_file(devs, ndev, path, size, (uint32_t)spp, (uint32_t)seed);
  ASSERT(clean != NULL);
  ASSERT(tiles_agree(farm, clean, size, 1e-4, what));
  free(farm);
  free(clean);
}

/* The same on devices opened for it. */
static inline void farm_check_image(const char *http, const char *dir, const char *id, int size, int spp, int seed,
                                    const char *what) {
  ibpt_device_t *devs[2];
  int ndev = open_test_devices(devs, 2);
  ASSERT(ndev >= 1);
  farm_check_image_on(devs, ndev, http, dir, id, size, spp, seed, what);
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
}

#endif
