/*
 * The per-pixel PT multiplier map of an ibpt render (ibpt_pt_map_compute):
 * host code over the compiled blob, through the kernels' own traversal
 * and materials compiled as C. It must be the same on every machine that
 * renders a part of a job (PT and LT weights of one path use it), so it
 * uses no libm call and is built without floating-point contraction: IEEE
 * single precision gives the same bits everywhere.
 */
#include <string.h>

#include "bsdf/bsdf.h"
#include "bvh/intersect.h"
#include "camera/camera.h"
#include "ibpt/device.h"
#include "integrator/surface.h"
#include "util/scene_view.h"

int ibpt_pt_map_compute(const void *blob, size_t len, uint32_t boost, uint8_t *map,
                        ibpt_diag_t *diag) {
  if (len < sizeof(ibpt_scene_header_t))
    return ibpt_diag_set(diag, IBPT_EINVAL, "pt map: scene blob too short");
  if (boost < 1 || boost > IBPT_PT_BOOST_MAX)
    return ibpt_diag_set(diag, IBPT_EINVAL, "pt map: pt_boost %u not in 1..%u", boost,
                         IBPT_PT_BOOST_MAX);
  scene_t sc = scene_view((const unsigned char *)blob);
  camera_t cam = camera_load(&sc);
  for (uint32_t y = 0; y < cam.height; y++)
    for (uint32_t x = 0; x < cam.width; x++) {
      /* The ray through the pixel's centre and the lens centre: the
       * film direction itself (no lens sample, no trigonometry). */
      ray_t r;
      r.o = cam.origin;
      r.d = v3_normalize(camera_film_dir(&cam, (float)x + 0.5f, (float)y + 0.5f));
      hit_t h;
      int m = 1;
      if (boost > 1 && scene_intersect(&sc, r, 0.0f, 3.0e38f, 0, &h)) {
        surface_t s = surface_at(&sc, r, &h);
        if (bsdf_is_delta(&s.mat)) m = (int)boost;
      }
      map[(size_t)y * cam.width + x] = (uint8_t)m;
    }
  return 0;
}
