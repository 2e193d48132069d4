/*
 * The per-pixel PT multiplier map of an ibpt render (ibpt_pt_map_compute)
 * and the pixel classes it is made from (ibpt_pt_map_classify): host code
 * over the compiled blob, through the kernels' own traversal and materials
 * compiled as C. It must be the same on every machine that renders a part
 * of a job (PT and LT weights of one path use it), so it uses no libm call
 * but sqrt (correctly rounded by IEEE 754) and is built without
 * floating-point contraction: IEEE single precision gives the same bits
 * everywhere. Pixels are classified on their own, on one host thread per
 * CPU.
 */
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bsdf/bsdf.h"
#include "bvh/intersect.h"
#include "camera/camera.h"
#include "ibpt/device.h"
#include "integrator/surface.h"
#include "util/scene_view.h"

/* Specular vertices followed from the camera before the chain counts as
 * lost (a ray trapped between mirrors): the classes need the first
 * non-specular point of ordinary chains, 2-4 vertices through a sphere. */
#define PT_MAP_MAX_CHAIN 8
/* Probe directions from a point: a PT_MAP_PROBE_GRID x PT_MAP_PROBE_GRID
 * grid over the square around the unit disk, the points inside it lifted
 * to the hemisphere (a cosine-weighted set, Malley's method, without
 * trigonometry): 76 directions, each about 1/76 of the cosine-weighted
 * hemisphere, so a caustic that brings light through a mirror or glass
 * from a few percent of it (a focus brighter than the direct light) is
 * found, at a few hundred rays per specular-first pixel. */
#define PT_MAP_PROBE_GRID 10

/* Follows a specular chain from ray r (at most PT_MAP_MAX_CHAIN vertices,
 * refracting where glass refracts, else reflecting). Returns the number
 * of specular vertices passed; *end is 1 with the first non-specular hit
 * in *s and the direction of the ray that met it in *d, else 0 (the chain
 * left the scene, was absorbed or is lost). */
static int pt_map_chain(const scene_t *sc, ray_t r, surface_t *s, vec3 *d, int *end) {
  hit_t h;
  int v = 0;
  *end = 0;
  for (; v < PT_MAP_MAX_CHAIN && scene_intersect(sc, r, 0.0f, 3.0e38f, 0, &h); v++) {
    *s = surface_at(sc, r, &h);
    if (!bsdf_is_delta(&s->mat)) {
      *d = r.d;
      *end = 1;
      return v;
    }
    /* u3 above any Fresnel reflectance but total reflection's 1. */
    bsdf_sample_t bs;
    if (!bsdf_sample(&s->mat, s->ns, s->ng, v3_neg(r.d), 0.5f, 0.5f, 0.999f, 1, &bs)) return v + 1;
    r = surface_spawn(sc, s->p, s->ng, bs.wi);
  }
  return v;
}

/* 1 when some probe direction from non-specular point s (reached by a ray
 * of direction d) meets a light through one specular vertex or more. */
static int pt_map_caustic_at(const scene_t *sc, const surface_t *s, vec3 d) {
  /* The hemisphere the path came from. */
  vec3 n = v3_dot(s->ng, d) < 0.0f ? s->ng : v3_neg(s->ng);
  frame_t f = frame_from_normal(n);
  for (int j = 0; j < PT_MAP_PROBE_GRID; j++)
    for (int i = 0; i < PT_MAP_PROBE_GRID; i++) {
      float a = ((float)i + 0.5f) * (2.0f / PT_MAP_PROBE_GRID) - 1.0f;
      float b = ((float)j + 0.5f) * (2.0f / PT_MAP_PROBE_GRID) - 1.0f;
      float z2 = 1.0f - a * a - b * b;
      if (!(z2 > 0.0f)) continue;
      vec3 w = v3_add(v3_add(v3_scale(f.t, a), v3_scale(f.b, b)), v3_scale(n, ibpt_sqrt(z2)));
      surface_t e;
      vec3 de;
      int end;
      if (pt_map_chain(sc, surface_spawn(sc, s->p, s->ng, w), &e, &de, &end) > 0 && end &&
          e.light != IBPT_NO_INDEX)
        return 1;
    }
  return 0;
}

/* Branches of the camera's specular tree: glass splits a path into its
 * reflection and its refraction (a focus under a glass ball is seen in
 * its grazing reflection as well as through it), each branch followed
 * while it carries at least PT_MAP_MIN_WEIGHT of the pixel's light, at
 * most PT_MAP_MAX_BRANCHES of them (a pixel probes at most that many
 * points). */
#define PT_MAP_MAX_BRANCHES 8
#define PT_MAP_MIN_WEIGHT 0.05f

typedef struct {
  ray_t r;
  float w; /* the branch's share of the pixel's light (Fresnel products) */
  int v;   /* specular vertices passed */
} pt_map_branch_t;

/* The class of the pixel whose centre ray is r. */
static int pt_map_pixel_class(const scene_t *sc, ray_t r) {
  pt_map_branch_t st[PT_MAP_MAX_BRANCHES];
  int n = 1, taken = 0, c = IBPT_PT_CLASS_DIFFUSE;
  st[0].r = r;
  st[0].w = 1.0f;
  st[0].v = 0;
  while (n > 0) {
    pt_map_branch_t b = st[--n];
    hit_t h;
    if (!scene_intersect(sc, b.r, 0.0f, 3.0e38f, 0, &h)) continue;
    surface_t s = surface_at(sc, b.r, &h);
    if (!bsdf_is_delta(&s.mat)) {
      /* A non-specular point behind the chain, unless it emits (the
       * light seen through glass: no caustic to find). */
      if (b.v > 0 && s.light == IBPT_NO_INDEX && pt_map_caustic_at(sc, &s, b.r.d))
        return IBPT_PT_CLASS_CAUSTIC;
      continue;
    }
    if (b.v == 0) c = IBPT_PT_CLASS_SPECULAR;
    if (b.v + 1 >= PT_MAP_MAX_CHAIN) continue;
    /* The reflection (u3 = 0) and the refraction (u3 just under 1) of a
     * dielectric; a mirror's one direction either way. */
    float fr = 1.0f;
    if (s.mat.type == IBPT_MAT_DIELECTRIC) {
      float co = v3_dot(b.r.d, s.ns), ct;
      fr = co < 0.0f ? bsdf_fresnel_dielectric(-co, 1.0f, s.mat.ior, &ct)
                     : bsdf_fresnel_dielectric(co, s.mat.ior, 1.0f, &ct);
    }
    for (int k = 0; k < 2; k++) {
      float w = b.w * (k == 0 ? fr : 1.0f - fr);
      bsdf_sample_t bs;
      if (!(w >= PT_MAP_MIN_WEIGHT) || taken >= PT_MAP_MAX_BRANCHES || n >= PT_MAP_MAX_BRANCHES ||
          !bsdf_sample(&s.mat, s.ns, s.ng, v3_neg(b.r.d), 0.5f, 0.5f, k == 0 ? 0.0f : 0.999f, 1,
                       &bs))
        continue;
      st[n].r = surface_spawn(sc, s.p, s.ng, bs.wi);
      st[n].w = w;
      st[n].v = b.v + 1;
      n++;
      taken++;
    }
  }
  return c;
}

/* Host threads the classes are computed on at most: each pixel is
 * independent (the same classes for any number), and 16 covers the cores
 * a GPU host gives one render. */
#define PT_MAP_THREADS_MAX 16

typedef struct {
  scene_t sc;
  camera_t cam;
  uint8_t *cls;
  uint32_t next_row; /* the next row to take (atomic) */
} pt_map_job_t;

/* A thread's share: rows taken one at a time, so the rows dense with
 * specular pixels spread over the threads. */
static void *pt_map_rows(void *arg) {
  pt_map_job_t *j = arg;
  for (;;) {
    uint32_t y = __atomic_fetch_add(&j->next_row, 1u, __ATOMIC_RELAXED);
    if (y >= j->cam.height) return NULL;
    for (uint32_t x = 0; x < j->cam.width; x++) {
      /* The ray through the pixel's centre and the lens centre: the
       * film direction itself (no lens sample, no trigonometry). */
      ray_t r;
      r.o = j->cam.origin;
      r.d = v3_normalize(camera_film_dir(&j->cam, (float)x + 0.5f, (float)y + 0.5f));
      j->cls[(size_t)y * j->cam.width + x] = (uint8_t)pt_map_pixel_class(&j->sc, r);
    }
  }
}

int ibpt_pt_map_classify(const void *blob, size_t len, uint8_t *cls, ibpt_diag_t *diag) {
  return ibpt_pt_map_classify_threads(blob, len, cls, 0, diag);
}

int ibpt_pt_map_classify_threads(const void *blob, size_t len, uint8_t *cls, int threads,
                                 ibpt_diag_t *diag) {
  if (len < sizeof(ibpt_scene_header_t))
    return ibpt_diag_set(diag, IBPT_EINVAL, "pt map: scene blob too short");
  pt_map_job_t j;
  j.sc = scene_view((const unsigned char *)blob);
  j.cam = camera_load(&j.sc);
  j.cls = cls;
  j.next_row = 0;
  /* One thread per online CPU unless told (by the caller, else by
   * $IBPT_PT_MAP_THREADS: benchmarks' A/B runs), at most
   * PT_MAP_THREADS_MAX and one per row. */
  const char *env = getenv("IBPT_PT_MAP_THREADS");
  long nt = threads > 0 ? threads : env && atol(env) > 0 ? atol(env) : sysconf(_SC_NPROCESSORS_ONLN);
  if (nt < 1) nt = 1;
  if (nt > PT_MAP_THREADS_MAX) nt = PT_MAP_THREADS_MAX;
  if (nt > (long)j.cam.height) nt = (long)j.cam.height;
  pthread_t th[PT_MAP_THREADS_MAX];
  int started = 0;
  for (; started < nt - 1; started++)
    if (pthread_create(&th[started], NULL, pt_map_rows, &j) != 0) break;
  /* This thread takes rows too, so a failed pthread_create only slows it. */
  pt_map_rows(&j);
  for (int i = 0; i < started; i++) pthread_join(th[i], NULL);
  return 0;
}

uint32_t ibpt_pt_map_multiplier(uint32_t boost, int cls) {
  if (boost <= 1 || cls == IBPT_PT_CLASS_DIFFUSE) return 1;
  if (cls == IBPT_PT_CLASS_CAUSTIC)
    return IBPT_PT_CAUSTIC_FACTOR * boost < IBPT_PT_MAP_MAX ? IBPT_PT_CAUSTIC_FACTOR * boost
                                                            : IBPT_PT_MAP_MAX;
  return boost;
}

int ibpt_pt_map_compute(const void *blob, size_t len, uint32_t boost, uint8_t *map,
                        ibpt_diag_t *diag) {
  if (boost < 1 || boost > IBPT_PT_BOOST_MAX)
    return ibpt_diag_set(diag, IBPT_EINVAL, "pt map: pt_boost %u not in 1..%u", boost,
                         IBPT_PT_BOOST_MAX);
  int err = ibpt_pt_map_classify(blob, len, map, diag);
  if (err) return err;
  const ibpt_scene_header_t *h = blob;
  size_t npix = (size_t)h->camera.width * h->camera.height;
  for (size_t i = 0; i < npix; i++) map[i] = (uint8_t)ibpt_pt_map_multiplier(boost, map[i]);
  return 0;
}

void ibpt_pt_map_order(const uint8_t *map, size_t npix, uint32_t *order) {
  /* A counting sort: where each multiplier's run begins, largest first. */
  size_t start[IBPT_PT_MAP_MAX + 2];
  memset(start, 0, sizeof(start));
  for (size_t i = 0; i < npix; i++) start[map[i] > IBPT_PT_MAP_MAX ? IBPT_PT_MAP_MAX : map[i]]++;
  size_t at = 0;
  for (int m = (int)IBPT_PT_MAP_MAX; m >= 0; m--) {
    size_t n = start[m];
    start[m] = at;
    at += n;
  }
  for (size_t i = 0; i < npix; i++)
    order[start[map[i] > IBPT_PT_MAP_MAX ? IBPT_PT_MAP_MAX : map[i]]++] = (uint32_t)i;
}
