/*
 * The thin-lens camera: generating camera rays for a pixel, and mapping a
 * lens point and a scene point back to the film (for light tracing). The
 * film lies at unit distance along `forward` and spans
 * [-tan_half_w, tan_half_w] x [-tan_half_h, tan_half_h]; the lens is a
 * disk of radius `aperture_radius` around `origin`, facing `forward`.
 */
#ifndef IBPT_CAMERA_CAMERA_H
#define IBPT_CAMERA_CAMERA_H

#include "../bvh/intersect.h"
#include "../sample/sampling.h"

typedef struct {
  vec3 origin, forward, right, up;
  float radius, focus, tan_w, tan_h;
  ibpt_u32 width, height;
} camera_t;

IBPT_DEVICE camera_t camera_load(const scene_t *sc) {
  IBPT_GLOBAL const ibpt_camera_t *c = &sc->h->camera;
  camera_t cam;
  cam.origin = v3_gload(c->origin);
  cam.forward = v3_gload(c->forward);
  cam.right = v3_gload(c->right);
  cam.up = v3_gload(c->up);
  cam.radius = c->aperture_radius;
  cam.focus = c->focus_distance;
  cam.tan_w = c->tan_half_w;
  cam.tan_h = c->tan_half_h;
  cam.width = c->width;
  cam.height = c->height;
  return cam;
}

/* The film point at unit distance for film coordinates (fx, fy) in
 * pixels, y = 0 at the top. */
IBPT_DEVICE vec3 camera_film_dir(const camera_t *c, float fx, float fy) {
  float sx = (2.0f * fx / (float)c->width - 1.0f) * c->tan_w;
  float sy = (1.0f - 2.0f * fy / (float)c->height) * c->tan_h;
  return v3_add(c->forward, v3_add(v3_scale(c->right, sx), v3_scale(c->up, sy)));
}

/* A point on the lens disk, uniform by area, from (u1, u2); the lens
 * centre for a pinhole. */
IBPT_DEVICE vec3 camera_sample_lens(const camera_t *c, float u1, float u2) {
  if (!(c->radius > 0.0f)) return c->origin;
  vec3 d = sample_disk_concentric(u1, u2);
  return v3_add(c->origin, v3_add(v3_scale(c->right, d.x * c->radius), v3_scale(c->up, d.y * c->radius)));
}

/* A camera ray through film point (fx, fy) from lens sample (u1, u2). The
 * direction is unit length; `*lens` receives the lens point. */
IBPT_DEVICE ray_t camera_ray(const camera_t *c, float fx, float fy, float u1, float u2,
                             vec3 *lens) {
  vec3 film = camera_film_dir(c, fx, fy);
  ray_t r;
  if (c->radius > 0.0f) {
    vec3 l = camera_sample_lens(c, u1, u2);
    vec3 focus = v3_madd(c->origin, film, c->focus);
    r.o = l;
    r.d = v3_normalize(v3_sub(focus, l));
  } else {
    r.o = c->origin;
    r.d = v3_normalize(film);
  }
  *lens = r.o;
  return r;
}

/*
 * For a ray leaving lens point `l` in unit direction `w` (toward the
 * scene), finds the film coordinates in pixels it belongs to. Returns 0 if
 * it points behind the lens or lands outside the film.
 */
IBPT_DEVICE int camera_film_coords(const camera_t *c, vec3 l, vec3 w, float *fx, float *fy) {
  float cz = v3_dot(w, c->forward);
  if (cz <= 0.0f) return 0;
  vec3 film;
  if (c->radius > 0.0f) {
    /* The ray meets the plane of focus at F; every ray through F comes
     * from film point (F - origin) / focus. */
    vec3 f = v3_madd(l, w, c->focus / cz);
    film = v3_scale(v3_sub(f, c->origin), 1.0f / c->focus);
  } else {
    film = v3_scale(w, 1.0f / cz);
  }
  float sx = v3_dot(film, c->right) / c->tan_w;
  float sy = v3_dot(film, c->up) / c->tan_h;
  *fx = 0.5f * (sx + 1.0f) * (float)c->width;
  *fy = 0.5f * (1.0f - sy) * (float)c->height;
  return *fx >= 0.0f && *fx < (float)c->width && *fy >= 0.0f && *fy < (float)c->height;
}

/* Area of one pixel on the unit-distance film. */
IBPT_DEVICE float camera_pixel_area(const camera_t *c) {
  return (2.0f * c->tan_w / (float)c->width) * (2.0f * c->tan_h / (float)c->height);
}

#endif
