/*
 * Ray throughput against Intel Embree (a benchmark, not a test): for each
 * scene given, at its own resolution, collects a realistic incoherent ray
 * set by host-side random walks (camera rays through random pixels and
 * lens points, then up to 5 bounces sampled from the materials' own BSDFs:
 * cosine-weighted for diffuse surfaces, reflection/refraction for the
 * specular ones), recording every ray as it is traced, and the shadow rays
 * from each non-specular hit toward a random light point (as
 * scene_visible() builds them). Then it traces exactly the same rays
 *
 *   - with our BVH traversal in the OpenCL kernel (ibpt_device_trace() on
 *     device 0, closest hit resp. any hit, in chunks of 1M rays), and
 *   - with Embree 3 on the same CPU (same triangles and spheres, one thread
 *     per core, rtcIntersect1/rtcOccluded1 and the 16-wide packet calls),
 *
 * best of 5 runs each (--repeats, the variants interleaved), checks that
 * the first 100k hits agree, counts the traversal work per ray, and prints
 * Markdown tables.
 *
 * ibpt_device_trace() uploads the rays and reads the hits back on every
 * call; on PoCL those are memcpys. The "trace only" column subtracts the
 * time the same calls take for rays that miss the scene's root box (the
 * copies, the launch and a root-box test per ray).
 *
 * usage: embree_rays [--rays N] [--threads T] [--repeats R] [--seed S]
 *                    [--quality medium|high] SCENE.json...
 */
#include <embree3/rtcore.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "bsdf/bsdf.h"
#include "bvh/intersect.h"
#include "camera/camera.h"
#include "ibpt/scene.h"
#include "ibpt/device.h"
#include "integrator/surface.h"
#include "light/light.h"
#include "sample/sampling.h"
#include "util/rng.h"
#include "bench_util.h"

#define MAX_BOUNCES 5
#define CHUNK (1u << 20)
#define CHECK_RAYS 100000u
#define T_HUGE 3.0e38f

/* CPU seconds of the last ibpt_trace_set / embree_trace_set call. */
static double g_last_cpu;

static void *xmalloc(size_t n) {
  void *p = malloc(n ? n : 1);
  if (!p) {
    fprintf(stderr, "out of memory (%zu bytes)\n", n);
    exit(1);
  }
  return p;
}

/* A ray set: origin and direction (6 floats) and tmax per ray. */
typedef struct {
  float *rays;
  float *tmax;
  uint32_t n, cap;
} rayset_t;

static void rayset_init(rayset_t *s, uint32_t cap) {
  s->rays = xmalloc(sizeof(float) * 6 * (size_t)cap);
  s->tmax = xmalloc(sizeof(float) * (size_t)cap);
  s->n = 0;
  s->cap = cap;
}

static void rayset_free(rayset_t *s) {
  free(s->rays);
  free(s->tmax);
}

static void rayset_add(rayset_t *s, ray_t r, float tmax) {
  if (s->n >= s->cap) return;
  float *p = s->rays + 6 * (size_t)s->n;
  p[0] = r.o.x;
  p[1] = r.o.y;
  p[2] = r.o.z;
  p[3] = r.d.x;
  p[4] = r.d.y;
  p[5] = r.d.z;
  s->tmax[s->n++] = tmax;
}

/* Random walks until `closest` holds its capacity; shadow rays on the way
 * (at most as many). Returns the number of paths. */
static uint32_t collect_rays(const ibpt_buf_t *blob, uint32_t seed, rayset_t *closest,
                             rayset_t *shadow) {
  scene_t sc = scene_view((const unsigned char *)blob->base);
  camera_t cam = camera_load(&sc);
  uint32_t paths = 0;
  while (closest->n < closest->cap) {
    rng_t rng = rng_init(seed, 0, paths++, 0);
    float fx = rng_next(&rng) * (float)cam.width, fy = rng_next(&rng) * (float)cam.height;
    float l1 = rng_next(&rng), l2 = rng_next(&rng);
    vec3 lens;
    ray_t ray = camera_ray(&cam, fx, fy, l1, l2, &lens);
    for (int depth = 0; depth <= MAX_BOUNCES && closest->n < closest->cap; depth++) {
      rayset_add(closest, ray, T_HUGE);
      hit_t h = {0.0f, IBPT_NO_INDEX, 0.0f, 0.0f};
      if (!scene_intersect(&sc, ray, 0.0f, T_HUGE, 0, &h)) break;
      surface_t s = surface_at(&sc, ray, &h);
      IBPT_GLOBAL const ibpt_material_t *mat = &scene_materials(&sc)[s.material];
      float ul0 = rng_next(&rng), ul1 = rng_next(&rng), ul2 = rng_next(&rng);
      float ub0 = rng_next(&rng), ub1 = rng_next(&rng), ub2 = rng_next(&rng);
      light_sample_t ls;
      memset(&ls, 0, sizeof(ls));
      if (!bsdf_is_delta(mat) && light_sample(&sc, s.p, ul0, ul1, ul2, &ls) && !ls.infinite &&
          v3_dot(ls.n, v3_sub(s.p, ls.p)) > 0.0f) {
        /* Exactly the ray scene_visible() traces. */
        vec3 d = v3_sub(ls.p, s.p);
        vec3 o = v3_madd(s.p, s.ng, v3_dot(d, s.ng) > 0.0f ? sc.ray_eps : -sc.ray_eps);
        vec3 e = v3_madd(ls.p, ls.n, v3_dot(d, ls.n) < 0.0f ? sc.ray_eps : -sc.ray_eps);
        ray_t sr;
        sr.o = o;
        sr.d = v3_sub(e, o);
        rayset_add(shadow, sr, 1.0f);
      }
      if (depth == MAX_BOUNCES) break;
      vec3 wo = v3_neg(ray.d);
      bsdf_sample_t bs;
      if (!bsdf_sample(mat, s.ns, s.ng, wo, ub0, ub1, ub2, 1, &bs)) break;
      ray = surface_spawn(&sc, s.p, s.ng, bs.wi);
    }
  }
  return paths;
}

/* ---- ibpt: the OpenCL kernel ---------------------------------------- */

/* Seconds for ibpt_device_trace() over the whole set, in chunks. */
static double ibpt_trace_set(ibpt_device_t *dev, const rayset_t *s, int any_hit, float *out_t,
                             uint32_t *out_prim) {
  ibpt_diag_t diag;
  double t0 = bench_wall_now(), c0 = bench_cpu_now();
  for (uint32_t b = 0; b < s->n; b += CHUNK) {
    uint32_t n = s->n - b < CHUNK ? s->n - b : CHUNK;
    if (ibpt_device_trace(dev, s->rays + 6 * (size_t)b, s->tmax + b, n, any_hit, out_t + b,
                          out_prim + b, &diag) != 0) {
      fprintf(stderr, "ibpt_device_trace: %s\n", diag.msg);
      exit(1);
    }
  }
  g_last_cpu = bench_cpu_now() - c0;
  return bench_wall_now() - t0;
}

/* ---- work per ray of ibpt's traversal ------------------------------- */

/*
 * Work per ray of the kernel's traversal: a step-for-step replica of
 * scene_intersect() in bvh/intersect.h (4-wide nodes) with counters: nodes
 * visited, box tests (four per node, one SIMD test in the kernel), leaves,
 * primitive tests, and `stale`: nodes popped from the stack whose entry
 * distance lies beyond the closest hit found since. The kernel skips them;
 * without `cull` the replica visits them, to measure what skipping saves.
 */
typedef struct {
  double inner, boxes, prims, leaves, stale;
} work_t;

static int counted_intersect(const scene_t *sc, ray_t r, float tmin, float tmax, int any_hit,
                             int cull, hit_t *hit, work_t *w) {
  vec3 inv_d = v3(safe_inv(r.d.x), safe_inv(r.d.y), safe_inv(r.d.z));
  ibpt_u32 stack[BVH_STACK_SIZE];
  float stack_t[BVH_STACK_SIZE];
  int sp = 0;
  ibpt_u32 node = 0;
  hit->prim = IBPT_NO_INDEX;
  hit->t = tmax;
  for (;;) {
    const ibpt_bvh_node_t *n = &scene_nodes(sc)[node];
    w->inner += 1;
    w->boxes += 4;
    float t[4];
    intersect_box4(n, r.o, inv_d, tmin, hit->t, t);
    ibpt_u32 kid[4];
    float kt[4];
    int nk = 0;
    for (int i = 0; i < 4; i++) {
      ibpt_u32 c = n->child[i];
      if (c == IBPT_NO_INDEX || t[i] > 1e38f || t[i] > hit->t) continue;
      if (n->count[i] > 0) {
        w->leaves += 1;
        w->prims += n->count[i];
        if (intersect_leaf(sc, r, tmin, c, n->count[i], any_hit, hit) && any_hit) return 1;
        continue;
      }
      int j = nk++;
      while (j > 0 && kt[j - 1] > t[i]) {
        kt[j] = kt[j - 1];
        kid[j] = kid[j - 1];
        j--;
      }
      kt[j] = t[i];
      kid[j] = c;
    }
    if (nk > 0) {
      for (int j = nk - 1; j >= 1; j--)
        if (sp < BVH_STACK_SIZE) {
          stack_t[sp] = kt[j];
          stack[sp++] = kid[j];
        }
      node = kid[0];
      continue;
    }
    for (;;) {
      if (sp == 0) return hit->prim != IBPT_NO_INDEX;
      --sp;
      int stale = stack_t[sp] > hit->t;
      if (stale) w->stale += 1;
      if (!(cull && stale)) break;
    }
    node = stack[sp];
  }
}

/* Mean work per ray over the first n rays; counts rays whose replica
 * result differs from out_t (the kernel's), which should be 0. */
static work_t measure_work(const ibpt_buf_t *blob, const rayset_t *s, uint32_t n, int any_hit,
                           int cull, const float *out_t, uint32_t *mismatch) {
  scene_t sc = scene_view((const unsigned char *)blob->base);
  work_t w = {0, 0, 0, 0, 0};
  *mismatch = 0;
  for (uint32_t i = 0; i < n; i++) {
    const float *p = s->rays + 6 * (size_t)i;
    ray_t r;
    r.o = v3(p[0], p[1], p[2]);
    r.d = v3(p[3], p[4], p[5]);
    hit_t h;
    int got = counted_intersect(&sc, r, 0.0f, s->tmax[i], any_hit, cull, &h, &w);
    /* The device may contract a*b+c into fma (OpenCL's default): distances
     * agree to rounding, not bit for bit. */
    if ((got != 0) != (out_t[i] >= 0.0f) ||
        (got && !any_hit && fabsf(h.t - out_t[i]) > 1e-4f * fabsf(h.t)))
      ++*mismatch;
  }
  w.inner /= n;
  w.boxes /= n;
  w.prims /= n;
  w.leaves /= n;
  w.stale /= n;
  return w;
}

/* ---- Embree ---------------------------------------------------------- */

static RTCScene embree_scene(RTCDevice dev, const ibpt_buf_t *blob, enum RTCBuildQuality q) {
  scene_t sc = scene_view((const unsigned char *)blob->base);
  const ibpt_scene_header_t *h = sc.h;
  RTCScene scene = rtcNewScene(dev);
  rtcSetSceneFlags(scene, RTC_SCENE_FLAG_NONE);
  rtcSetSceneBuildQuality(scene, q);
  if (h->num_triangles > 0) {
    RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_TRIANGLE);
    float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                        3 * sizeof(float), 3 * (size_t)h->num_triangles);
    unsigned *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                           3 * sizeof(unsigned), h->num_triangles);
    for (uint32_t i = 0; i < h->num_triangles; i++) {
      const ibpt_triangle_t *t = &scene_triangles(&sc)[i];
      for (int a = 0; a < 3; a++) {
        vb[9 * (size_t)i + a] = t->v0[a];
        vb[9 * (size_t)i + 3 + a] = t->v0[a] + t->e1[a];
        vb[9 * (size_t)i + 6 + a] = t->v0[a] + t->e2[a];
      }
      for (int k = 0; k < 3; k++) ib[3 * (size_t)i + k] = 3 * i + (unsigned)k;
    }
    rtcSetGeometryBuildQuality(g, q);
    rtcCommitGeometry(g);
    rtcAttachGeometryByID(scene, g, 0);
    rtcReleaseGeometry(g);
  }
  if (h->num_spheres > 0) {
    RTCGeometry g = rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_SPHERE_POINT);
    float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4,
                                        4 * sizeof(float), h->num_spheres);
    for (uint32_t i = 0; i < h->num_spheres; i++) {
      const ibpt_sphere_t *s = &scene_spheres(&sc)[i];
      vb[4 * (size_t)i] = s->center[0];
      vb[4 * (size_t)i + 1] = s->center[1];
      vb[4 * (size_t)i + 2] = s->center[2];
      vb[4 * (size_t)i + 3] = s->radius;
    }
    rtcSetGeometryBuildQuality(g, q);
    rtcCommitGeometry(g);
    rtcAttachGeometryByID(scene, g, 1);
    rtcReleaseGeometry(g);
  }
  rtcCommitScene(scene);
  return scene;
}

/* Our primitive reference for an Embree hit (geometry 0: triangles,
 * geometry 1: spheres). */
static uint32_t prim_ref(unsigned geom, unsigned prim) {
  if (geom == RTC_INVALID_GEOMETRY_ID) return IBPT_NO_INDEX;
  return geom == 1 ? (prim | IBPT_PRIM_SPHERE_BIT) : prim;
}

typedef struct {
  RTCScene scene;
  const rayset_t *s;
  uint32_t begin, end;
  int any_hit, packets;
  float *out_t;
  uint32_t *out_prim;
} job_t;

static void embree_single(const job_t *j) {
  struct RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT;
  for (uint32_t i = j->begin; i < j->end; i++) {
    const float *p = j->s->rays + 6 * (size_t)i;
    struct RTCRayHit rh;
    rh.ray.org_x = p[0];
    rh.ray.org_y = p[1];
    rh.ray.org_z = p[2];
    rh.ray.dir_x = p[3];
    rh.ray.dir_y = p[4];
    rh.ray.dir_z = p[5];
    rh.ray.tnear = 0.0f;
    rh.ray.tfar = j->s->tmax[i];
    rh.ray.time = 0.0f;
    rh.ray.mask = 0xffffffffu;
    rh.ray.id = 0;
    rh.ray.flags = 0;
    if (j->any_hit) {
      rtcOccluded1(j->scene, &ctx, &rh.ray);
      int occ = rh.ray.tfar < 0.0f;
      j->out_t[i] = occ ? 0.5f : -1.0f;
      j->out_prim[i] = occ ? 0 : IBPT_NO_INDEX;
    } else {
      rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
      rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
      rtcIntersect1(j->scene, &ctx, &rh);
      int got = rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
      j->out_t[i] = got ? rh.ray.tfar : -1.0f;
      j->out_prim[i] = prim_ref(rh.hit.geomID, rh.hit.primID);
    }
  }
}

static void embree_packets(const job_t *j) {
  struct RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT;
  struct RTCRayHit16 rh __attribute__((aligned(64)));
  int valid[16] __attribute__((aligned(64)));
  for (uint32_t b = j->begin; b < j->end; b += 16) {
    uint32_t m = j->end - b < 16 ? j->end - b : 16;
    for (uint32_t k = 0; k < 16; k++) {
      uint32_t i = b + (k < m ? k : 0);
      const float *p = j->s->rays + 6 * (size_t)i;
      valid[k] = k < m ? -1 : 0;
      rh.ray.org_x[k] = p[0];
      rh.ray.org_y[k] = p[1];
      rh.ray.org_z[k] = p[2];
      rh.ray.dir_x[k] = p[3];
      rh.ray.dir_y[k] = p[4];
      rh.ray.dir_z[k] = p[5];
      rh.ray.tnear[k] = 0.0f;
      rh.ray.tfar[k] = j->s->tmax[i];
      rh.ray.time[k] = 0.0f;
      rh.ray.mask[k] = 0xffffffffu;
      rh.ray.id[k] = k;
      rh.ray.flags[k] = 0;
      rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
      rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
    }
    if (j->any_hit) {
      rtcOccluded16(valid, j->scene, &ctx, &rh.ray);
      for (uint32_t k = 0; k < m; k++) {
        int occ = rh.ray.tfar[k] < 0.0f;
        j->out_t[b + k] = occ ? 0.5f : -1.0f;
        j->out_prim[b + k] = occ ? 0 : IBPT_NO_INDEX;
      }
    } else {
      rtcIntersect16(valid, j->scene, &ctx, &rh);
      for (uint32_t k = 0; k < m; k++) {
        int got = rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
        j->out_t[b + k] = got ? rh.ray.tfar[k] : -1.0f;
        j->out_prim[b + k] = prim_ref(rh.hit.geomID[k], rh.hit.primID[k]);
      }
    }
  }
}

static void *embree_thread(void *arg) {
  const job_t *j = arg;
  if (j->packets)
    embree_packets(j);
  else
    embree_single(j);
  return NULL;
}

/* Seconds for the whole set on `threads` threads, contiguous slices
 * (multiples of 16 rays). */
static double embree_trace_set(RTCScene scene, const rayset_t *s, int any_hit, int packets,
                               int threads, float *out_t, uint32_t *out_prim) {
  pthread_t tid[256];
  job_t jobs[256];
  uint32_t per = (s->n / (uint32_t)threads + 15) / 16 * 16;
  double t0 = bench_wall_now(), c0 = bench_cpu_now();
  for (int t = 0; t < threads; t++) {
    uint32_t b = per * (uint32_t)t, e = b + per;
    if (b > s->n) b = s->n;
    if (e > s->n || t == threads - 1) e = s->n;
    jobs[t] = (job_t){scene, s, b, e, any_hit, packets, out_t, out_prim};
    if (pthread_create(&tid[t], NULL, embree_thread, &jobs[t]) != 0) {
      fprintf(stderr, "pthread_create failed\n");
      exit(1);
    }
  }
  for (int t = 0; t < threads; t++) pthread_join(tid[t], NULL);
  g_last_cpu = bench_cpu_now() - c0;
  return bench_wall_now() - t0;
}

/* ---- agreement ------------------------------------------------------- */

typedef struct {
  uint32_t checked, hits, hit_miss, distance;
  double worst_rel; /* largest relative distance difference among both-hit rays */
} agree_t;

static agree_t compare(const float *a, const float *b, uint32_t n, int any_hit) {
  agree_t r = {0, 0, 0, 0, 0.0};
  r.checked = n;
  for (uint32_t i = 0; i < n; i++) {
    int ha = a[i] >= 0.0f, hb = b[i] >= 0.0f;
    if (ha != hb) {
      r.hit_miss++;
      continue;
    }
    if (!ha) continue;
    r.hits++;
    if (any_hit) continue;
    double rel = fabs((double)a[i] - b[i]) / fmax(fabs((double)a[i]), fabs((double)b[i]));
    if (rel > r.worst_rel) r.worst_rel = rel;
    if (rel > 1e-3) {
      r.distance++;
      if (r.distance <= 3)
        fprintf(stderr, "  ray %u: distances %.9g and %.9g differ by %.2g relative\n", i,
                (double)a[i], (double)b[i], rel);
    }
  }
  return r;
}

/* ---- main ------------------------------------------------------------ */

typedef struct {
  char scene[256];
  const char *set;
  uint32_t rays, tris, spheres, nodes;
  double ibpt, ibpt_trace, emb1, emb16;
  double cpu_ibpt, cpu_emb1, cpu_emb16; /* best CPU seconds of each */
  agree_t agree, agree16;
  work_t work, work_cull;
  uint32_t work_mismatch, cull_mismatch;
} row_t;

static void cpu_model(char *buf, size_t len) {
  snprintf(buf, len, "unknown CPU");
  FILE *f = fopen("/proc/cpuinfo", "r");
  if (!f) return;
  char line[512];
  while (fgets(line, sizeof(line), f)) {
    if (!strncmp(line, "model name", 10)) {
      char *c = strchr(line, ':');
      if (c) {
        c++;
        while (*c == ' ' || *c == '\t') c++;
        c[strcspn(c, "\n")] = '\0';
        snprintf(buf, len, "%s", c);
      }
      break;
    }
  }
  fclose(f);
}

static double best_of(double a, double b) { return a < b ? a : b; }

int main(int argc, char **argv) {
  uint32_t nrays = 2000000;
  int threads = (int)sysconf(_SC_NPROCESSORS_ONLN);
  uint32_t seed = 1;
  int repeats = 5;
  enum RTCBuildQuality quality = RTC_BUILD_QUALITY_HIGH;
  int first = 1;
  while (first + 1 < argc && argv[first][0] == '-' && argv[first][1] == '-') {
    if (!strcmp(argv[first], "--rays"))
      nrays = (uint32_t)strtoul(argv[first + 1], NULL, 10);
    else if (!strcmp(argv[first], "--threads"))
      threads = atoi(argv[first + 1]);
    else if (!strcmp(argv[first], "--quality") && !strcmp(argv[first + 1], "medium"))
      quality = RTC_BUILD_QUALITY_MEDIUM;
    else if (!strcmp(argv[first], "--quality") && !strcmp(argv[first + 1], "high"))
      quality = RTC_BUILD_QUALITY_HIGH;
    else if (!strcmp(argv[first], "--repeats"))
      repeats = atoi(argv[first + 1]);
    else if (!strcmp(argv[first], "--seed"))
      seed = (uint32_t)strtoul(argv[first + 1], NULL, 10);
    else
      break;
    first += 2;
  }
  if (first >= argc || nrays == 0 || threads < 1 || threads > 256 || repeats < 1) {
    fprintf(stderr, "usage: embree_rays [--rays N] [--threads T] [--repeats R] [--seed S] "
                    "[--quality medium|high] SCENE.json...\n");
    return 2;
  }
  setvbuf(stdout, NULL, _IOLBF, 0);

  ibpt_diag_t diag;
  ibpt_device_t *dev;
  if (ibpt_device_open(0, &dev, &diag) != 0) {
    fprintf(stderr, "device 0: %s\n", diag.msg);
    return 1;
  }
  const ibpt_device_info_t *info = ibpt_device_info(dev);
  RTCDevice edev = rtcNewDevice(NULL);
  if (!edev) {
    fprintf(stderr, "rtcNewDevice failed (error %d)\n", (int)rtcGetDeviceError(NULL));
    return 1;
  }
  char cpu[256];
  cpu_model(cpu, sizeof(cpu));
  printf("machine: %s, %ld online CPUs\n", cpu, sysconf(_SC_NPROCESSORS_ONLN));
  printf("ibpt: OpenCL device 0: %s (%u compute units), driver %s, %s\n", info->name,
         info->compute_units, info->driver, info->platform);
  printf("Embree %s: %d tracing threads; native ray4/8/16 packets: %d/%d/%d; "
         "scene flags NONE, build quality %s, context flag INCOHERENT\n",
         RTC_VERSION_STRING, threads,
         (int)rtcGetDeviceProperty(edev, RTC_DEVICE_PROPERTY_NATIVE_RAY4_SUPPORTED),
         (int)rtcGetDeviceProperty(edev, RTC_DEVICE_PROPERTY_NATIVE_RAY8_SUPPORTED),
         (int)rtcGetDeviceProperty(edev, RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED),
         quality == RTC_BUILD_QUALITY_HIGH ? "HIGH (SAH with spatial splits)" : "MEDIUM");
  printf("rays: camera rays through random pixels and lens points, then up to %d bounces "
         "sampled from the BSDFs (tmax %g); shadow rays from each non-specular hit to a random "
         "light point (tmax 1); %u closest-hit rays per scene; best of %d runs\n\n",
         MAX_BOUNCES, (double)T_HUGE, nrays, repeats);

  int nscenes = argc - first;
  row_t *rows = calloc((size_t)nscenes * 2, sizeof(*rows));
  int nrows = 0;
  for (int a = first; a < argc; a++) {
    char name[IBPT_SCENE_MAX_NAME];
    ibpt_buf_t blob;
    if (ibpt_scene_load_blob(argv[a], 0, 0, &blob, name, sizeof(name), &diag) != 0) {
      fprintf(stderr, "%s: %s\n", argv[a], diag.msg);
      return 1;
    }
    const ibpt_scene_header_t *h = (const void *)blob.base;
    rayset_t sets[2];
    rayset_init(&sets[0], nrays);
    rayset_init(&sets[1], nrays);
    double tg = bench_wall_now();
    uint32_t paths = collect_rays(&blob, seed, &sets[0], &sets[1]);
    fprintf(stderr, "%s: %u paths, %u closest-hit and %u shadow rays collected in %.1f s\n",
            name, paths, sets[0].n, sets[1].n, bench_wall_now() - tg);

    if (ibpt_device_set_scene(dev, blob.base, blob.len, &diag) != 0) {
      fprintf(stderr, "%s: %s\n", argv[a], diag.msg);
      return 1;
    }
    RTCScene escene = embree_scene(edev, &blob, quality);
    if (rtcGetDeviceError(edev) != RTC_ERROR_NONE) {
      fprintf(stderr, "%s: Embree scene build failed (error %d)\n", argv[a],
              (int)rtcGetDeviceError(edev));
      return 1;
    }

    uint32_t cap = nrays;
    float *t_ibpt = xmalloc(sizeof(float) * cap), *t_emb = xmalloc(sizeof(float) * cap),
          *t_emb16 = xmalloc(sizeof(float) * cap);
    uint32_t *p_ibpt = xmalloc(sizeof(uint32_t) * cap), *p_emb = xmalloc(sizeof(uint32_t) * cap);

    /* Rays that miss the root box, for the copy and launch overhead: from
     * far outside the scene, pointing away from it. */
    rayset_t null_set;
    rayset_init(&null_set, cap);
    {
      float far = 10.0f * (1.0f + h->scene_extent);
      ray_t r;
      r.o = v3(far, far, far);
      r.d = v3_normalize(v3(1.0f, 1.0f, 1.0f));
      for (uint32_t i = 0; i < cap; i++) rayset_add(&null_set, r, T_HUGE);
    }
    /* Warm-up: the kernel build (or cache load) and first touches. */
    {
      rayset_t w = sets[0];
      w.n = w.n < 4096 ? w.n : 4096;
      ibpt_trace_set(dev, &w, 0, t_ibpt, p_ibpt);
    }

    for (int s = 0; s < 2; s++) {
      rayset_t *set = &sets[s];
      int any = s == 1;
      row_t *r = &rows[nrows++];
      snprintf(r->scene, sizeof(r->scene), "%s", name);
      r->set = any ? "shadow (any hit)" : "closest hit";
      r->rays = set->n;
      r->tris = h->num_triangles;
      r->spheres = h->num_spheres;
      r->nodes = h->num_nodes;
      if (set->n == 0) continue;
      double bi = 1e30, bo = 1e30, b1 = 1e30, b16 = 1e30, ci = 1e30, c1 = 1e30, c16 = 1e30;
      for (int rep = 0; rep < repeats; rep++) {
        bi = best_of(bi, ibpt_trace_set(dev, set, any, t_ibpt, p_ibpt));
        ci = best_of(ci, g_last_cpu);
        rayset_t ns = null_set;
        ns.n = set->n;
        /* null_set's tmax is huge; for any_hit the same (it misses). */
        bo = best_of(bo, ibpt_trace_set(dev, &ns, any, t_emb16, p_emb));
        b1 = best_of(b1, embree_trace_set(escene, set, any, 0, threads, t_emb, p_emb));
        c1 = best_of(c1, g_last_cpu);
        b16 = best_of(b16, embree_trace_set(escene, set, any, 1, threads, t_emb16, p_emb));
        c16 = best_of(c16, g_last_cpu);
      }
      r->cpu_ibpt = ci;
      r->cpu_emb1 = c1;
      r->cpu_emb16 = c16;
      /* t_emb16 holds the packet results of the last run, t_emb the 1-ray
       * ones (its p_emb was overwritten by the packets; only t is compared). */
      uint32_t nc = set->n < CHECK_RAYS ? set->n : CHECK_RAYS;
      r->agree = compare(t_ibpt, t_emb, nc, any);
      r->agree16 = compare(t_emb, t_emb16, set->n, any);
      r->ibpt = set->n / bi;
      r->ibpt_trace = bi > bo ? set->n / (bi - bo) : 0.0;
      r->emb1 = set->n / b1;
      r->work = measure_work(&blob, set, nc, any, 0, t_ibpt, &r->work_mismatch);
      r->work_cull = measure_work(&blob, set, nc, any, 1, t_ibpt, &r->cull_mismatch);
      r->emb16 = set->n / b16;
      fprintf(stderr,
              "%s, %s: ibpt %.3f s (overhead %.3f s), Embree 1-ray %.3f s, 16-wide %.3f s; "
              "CPU seconds: ibpt %.3f, Embree 1-ray %.3f, 16-wide %.3f\n",
              name, r->set, bi, bo, b1, b16, ci, c1, c16);
    }
    rtcReleaseScene(escene);
    rayset_free(&null_set);
    rayset_free(&sets[0]);
    rayset_free(&sets[1]);
    free(t_ibpt);
    free(t_emb);
    free(t_emb16);
    free(p_ibpt);
    free(p_emb);
    free(blob.base);
  }

  printf("| scene | ray set | rays | ibpt rays/s | ibpt rays/s (trace only) "
         "| Embree rays/s (1-ray API) | Embree rays/s (16-wide) | ratio Embree/ibpt "
         "| ratio Embree/ibpt, CPU time |\n");
  printf("|---|---|---|---|---|---|---|---|---|\n");
  for (int i = 0; i < nrows; i++) {
    row_t *r = &rows[i];
    double best = r->emb1 > r->emb16 ? r->emb1 : r->emb16;
    double best_cpu = r->cpu_emb1 < r->cpu_emb16 ? r->cpu_emb1 : r->cpu_emb16;
    printf("| %s | %s | %u | %.3g | %.3g | %.3g | %.3g | %.2f | %.2f |\n", r->scene, r->set,
           r->rays, r->ibpt, r->ibpt_trace, r->emb1, r->emb16, r->ibpt > 0 ? best / r->ibpt : 0.0,
           best_cpu > 0 ? r->cpu_ibpt / best_cpu : 0.0);
  }
  printf("\n- ibpt rays/s: ibpt_device_trace() on OpenCL device 0, copies of rays and hits "
         "included; trace only: minus the time of the same calls for rays that miss the root box.\n"
         "- ratio: the faster Embree variant over ibpt rays/s (copies included); CPU time: "
         "the same from the process's CPU seconds (all threads; best of the runs), which other "
         "work on the machine disturbs far less than wall time.\n\n");
  printf("| scene | triangles | spheres | ibpt BVH nodes | ray set | rays checked | hits "
         "| hit/miss disagreements | distance disagreements (rel > 1e-3) | worst rel. distance "
         "| Embree 1-ray vs 16-wide disagreements (all rays) |\n");
  printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (int i = 0; i < nrows; i++) {
    row_t *r = &rows[i];
    char dist[32] = "n/a", worst[32] = "n/a";
    if (r->set[0] != 's') {
      snprintf(dist, sizeof(dist), "%u", r->agree.distance);
      snprintf(worst, sizeof(worst), "%.2g", r->agree.worst_rel);
    }
    printf("| %s | %u | %u | %u | %s | %u | %u | %u | %s | %s | %u |\n", r->scene, r->tris,
           r->spheres, r->nodes, r->set, r->agree.checked, r->agree.hits, r->agree.hit_miss, dist,
           worst, r->agree16.hit_miss + r->agree16.distance);
  }
  printf("\n| scene | ray set | inner nodes visited / ray | box tests / ray | leaves visited / ray "
         "| primitive tests / ray | stale pops / ray | replica vs kernel mismatches "
         "| with culling: inner nodes / ray | with culling: primitive tests / ray "
         "| with culling: mismatches |\n");
  printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (int i = 0; i < nrows; i++) {
    row_t *r = &rows[i];
    printf("| %s | %s | %.1f | %.1f | %.1f | %.1f | %.2f | %u | %.1f | %.1f | %u |\n", r->scene,
           r->set, r->work.inner, r->work.boxes, r->work.leaves, r->work.prims, r->work.stale,
           r->work_mismatch, r->work_cull.inner, r->work_cull.prims, r->cull_mismatch);
  }
  printf("\nwork per ray: a counting replica of scene_intersect() (4-wide nodes; box tests count four "
         "per node) over the first %u rays of each set (mismatches: rays whose hit or miss, or hit "
         "distance to 1e-4, differs from the kernel's). Stale pops: popped nodes whose entry "
         "distance lies beyond the closest hit found since they were pushed; the first columns "
         "visit them anyway, the culling columns skip them as the kernel does.\n",
         CHECK_RAYS);
  free(rows);
  rtcReleaseDevice(edev);
  ibpt_device_close(dev);
  return 0;
}
