/*
 * Entry points of the ibpt program, one kernel per pass, plus a traversal
 * kernel used by the tests. Every kernel takes the compiled scene blob as
 * is (see ibpt_types.h).
 */
#include "shared/ibpt_types.h"
#include "integrator/path_lt.h"
#include "integrator/path_pt.h"

/* The device must agree with the host on every shared layout. */
IBPT_STATIC_ASSERT(sizeof(ibpt_scene_header_t) == 272, header_layout);
IBPT_STATIC_ASSERT(sizeof(ibpt_pass_params_t) == 48, params_layout);
IBPT_STATIC_ASSERT(sizeof(vec3) == 12, vec3_layout);

/*
 * PT pass: work-item i renders pixel i for samples sample_begin ..
 * sample_begin + sample_count - 1 and writes the unnormalised sum of their
 * radiance to out[i].xyz; out[i].w counts samples dropped as non-finite.
 * stats[i] receives the number of rays it traced.
 */
__kernel void ibpt_pt_pass(__global const uchar *blob, ibpt_pass_params_t pp,
                           __global float4 *out, __global uint *stats) {
  ibpt_u32 pixel = (ibpt_u32)get_global_id(0);
  if (pixel >= pp.width * pp.height) return;
  scene_t sc = scene_view(blob);
  camera_t cam = camera_load(&sc);
  vec3 sum = v3_splat(0.0f);
  float dropped = 0.0f;
  ibpt_u32 nrays = 0;
  for (ibpt_u32 i = 0; i < pp.sample_count; i++) {
    rng_t rng = rng_init(pp.seed, IBPT_TECH_PT, pp.sample_begin + i, pixel);
    vec3 l = pt_trace_path(&sc, &cam, &pp, pixel, &rng, &nrays);
    if (isfinite(l.x) && isfinite(l.y) && isfinite(l.z))
      sum = v3_add(sum, l);
    else
      dropped += 1.0f;
  }
  out[pixel] = (float4)(sum.x, sum.y, sum.z, dropped);
  stats[pixel] = nrays;
}

/*
 * LT pass: work-item i traces light path i of each pass sample_begin ..
 * sample_begin + sample_count - 1 (a pass is W*H light paths) and splats
 * into `film`, which the host zeroes before the launch. stats[i]
 * receives the number of rays it traced.
 */
__kernel void ibpt_lt_pass(__global const uchar *blob, ibpt_pass_params_t pp,
                           __global float *film, __global uint *stats) {
  ibpt_u32 index = (ibpt_u32)get_global_id(0);
  if (index >= pp.width * pp.height) return;
  scene_t sc = scene_view(blob);
  camera_t cam = camera_load(&sc);
  ibpt_u32 nrays = 0;
  for (ibpt_u32 i = 0; i < pp.sample_count; i++) {
    rng_t rng = rng_init(pp.seed, IBPT_TECH_LT, pp.sample_begin + i, index);
    lt_trace_path(&sc, &cam, &pp, &rng, film, &nrays);
  }
  stats[index] = nrays;
}

/*
 * Traversal test: ray i is rays[6i .. 6i+5] (origin, direction); writes
 * the closest hit distance (or -1) and primitive reference, or for
 * any_hit != 0 whether anything lies within (0, tmax[i]).
 */
__kernel void ibpt_trace_test(__global const uchar *blob, __global const float *rays,
                              __global const float *tmax, ibpt_u32 n, ibpt_u32 any_hit,
                              __global float *out_t, __global ibpt_u32 *out_prim) {
  ibpt_u32 i = (ibpt_u32)get_global_id(0);
  if (i >= n) return;
  scene_t sc = scene_view(blob);
  ray_t r;
  r.o = v3(rays[6 * i], rays[6 * i + 1], rays[6 * i + 2]);
  r.d = v3(rays[6 * i + 3], rays[6 * i + 4], rays[6 * i + 5]);
  hit_t h;
  int got = scene_intersect(&sc, r, 0.0f, tmax[i], any_hit != 0, &h);
  out_t[i] = got ? h.t : -1.0f;
  out_prim[i] = got ? h.prim : IBPT_NO_INDEX;
}
