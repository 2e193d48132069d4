/*
 * Entry points of the ibpt program, one kernel per pass, plus a traversal
 * kernel used by the tests. Every kernel takes the compiled scene blob as
 * is (see ibpt_types.h).
 */
#include "shared/ibpt_types.h"
#include "integrator/path_lt.h"
#include "integrator/path_pt.h"

/* Path regeneration in the pass kernels (issue 11): 1 (the default) lets
 * a work-item start its next path as soon as one ends, one bounce per
 * loop iteration; 0 traces each path to its end before the next (the
 * order as before, for A/B runs). The same sums either way; the host
 * picks per device (device.c, regen_mode). */
#ifndef IBPT_REGEN
#define IBPT_REGEN 1
#endif

/* The device must agree with the host on every shared layout. */
IBPT_STATIC_ASSERT(sizeof(ibpt_scene_header_t) == 288, header_layout);
IBPT_STATIC_ASSERT(sizeof(ibpt_pass_params_t) == 48, params_layout);
IBPT_STATIC_ASSERT(sizeof(vec3) == 12, vec3_layout);

/*
 * Work of a launch, not tied to pixels. An assignment (sample_begin,
 * sample_count) is cut into `lanes` x W*H slots: slot = lane * W*H +
 * pixel (or light-path index) takes the assignment's samples s with
 * s % lanes == lane, `steps` of them per launch starting at step `first`
 * (sample s = lane + lanes * step). A slot's sums live in acc[slot] on the
 * device for the whole assignment and ibpt_lane_reduce adds the lanes up
 * once at its end, so a sample's value depends only on its global index
 * and the image only on rounding, not on the launch size.
 */
IBPT_DEVICE int slot_of(const ibpt_pass_params_t *pp, ibpt_u32 lanes, ibpt_u32 *lane,
                        ibpt_u32 *pixel) {
  ibpt_u32 pixels = pp->width * pp->height;
  ibpt_u32 slot = (ibpt_u32)get_global_id(0);
  if (slot >= lanes * pixels) return 0;
  *lane = slot / pixels;
  *pixel = slot - *lane * pixels;
  return 1;
}

/*
 * PT pass: slot (lane, pixel) renders its samples of this launch and adds
 * their radiance to acc[slot].xyz; acc[slot].w counts paths dropped as
 * non-finite, stats[slot] the rays traced. The host zeroes both at the
 * start of an assignment. With pp.pt_boost > 1, PT sample s at pixel p is
 * m = pmap[p] paths, keyed by sample index s * m + i (i < m; unique per
 * pixel, and sample s itself when m is 1), whose mean is the sample's
 * value: any range of sample indices still sums to its count of samples.
 * With the map, work-item k of a lane renders pixel porder[k] (into that
 * pixel's slot): the pixels by falling m (ibpt_pt_map_order), so the 32
 * lanes of a warp queue the same number of paths (in pixel order, a warp
 * where a few pixels have m = 8 or 32 idles its other lanes most of the
 * time) and the longest work-groups start first. A slot gets the same
 * paths in the same order either way: the same bits.
 */
__kernel void ibpt_pt_pass(__global const uchar *restrict blob, ibpt_pass_params_t pp,
                           ibpt_u32 lanes, ibpt_u32 first, ibpt_u32 steps,
                           __global float4 *restrict acc, __global ulong *restrict stats,
                           __global const uchar *restrict pmap,
                           __global const ibpt_u32 *restrict porder) {
  ibpt_u32 lane, pixel;
  if (!slot_of(&pp, lanes, &lane, &pixel)) return;
  if (pp.pt_boost > 1u) pixel = porder[pixel];
  ibpt_u32 slot = lane * (pp.width * pp.height) + pixel;
  scene_t sc = scene_view(blob);
  ibpt_u32 m = pp.pt_boost > 1u ? (ibpt_u32)pmap[pixel] : 1u;
  float mf = (float)m, inv_m = 1.0f / mf;
  vec3 sum = v3_splat(0.0f);
  float dropped = 0.0f;
  ibpt_u32 nrays = 0;
  ibpt_u32 paths = steps * m;
  /* Path t of this launch is path t % m of sample first + t / m: one loop,
   * as without a map (nested loops cost registers on GPUs). */
#if IBPT_REGEN
  /* Path regeneration: every iteration is one bounce of the work-item's
   * live path; when it ends, the next of its queue starts in the same
   * iteration, so lanes of a warp do not wait for the longest path of
   * each round. Paths run in the same order, so the sums are the same
   * bits as tracing each to its end. */
  pt_path_t P;
  int live = 0;
  for (ibpt_u32 t = 0;;) {
    if (!live) {
      ibpt_u32 s = lane + lanes * (first + t / m);
      if (t >= paths || s >= pp.sample_count) break;
      pt_path_start(&sc, &pp, pixel, mf,
                    rng_init(pp.seed, IBPT_TECH_PT, (pp.sample_begin + s) * m + t % m, pixel), &P);
      t++;
    }
    live = pt_path_bounce(&sc, &pp, &P, &nrays);
    if (live) continue;
    vec3 l = P.radiance;
#else
  for (ibpt_u32 t = 0; t < paths; t++) {
    ibpt_u32 s = lane + lanes * (first + t / m);
    if (s >= pp.sample_count) break;
    rng_t rng = rng_init(pp.seed, IBPT_TECH_PT, (pp.sample_begin + s) * m + t % m, pixel);
    vec3 l = pt_trace_path(&sc, &pp, pixel, mf, &rng, &nrays);
#endif
    /* The mean of a sample's m paths (l itself, bit for bit, at m = 1). */
    if (isfinite(l.x) && isfinite(l.y) && isfinite(l.z))
      sum = v3_add(sum, v3_scale(l, inv_m));
    else
      dropped += 1.0f;
  }
  acc[slot] += (float4)(sum.x, sum.y, sum.z, dropped);
  stats[slot] += nrays;
}

/*
 * LT pass: slot (lane, index) traces light path `index` of its passes of
 * this launch (a pass is W*H light paths) and splats into `film`, which
 * the host zeroes at the start of an assignment; stats[slot] adds the
 * rays traced; a splat's weights count its pixel's PT multiplier pmap[p]
 * when pp.pt_boost > 1.
 */
__kernel void ibpt_lt_pass(__global const uchar *restrict blob, ibpt_pass_params_t pp,
                           ibpt_u32 lanes, ibpt_u32 first, ibpt_u32 steps,
                           __global float *restrict film, __global ulong *restrict stats,
                           __global const uchar *restrict pmap) {
  ibpt_u32 lane, index;
  if (!slot_of(&pp, lanes, &lane, &index)) return;
  ibpt_u32 slot = (ibpt_u32)get_global_id(0);
  scene_t sc = scene_view(blob);
  ibpt_u32 nrays = 0;
#if IBPT_REGEN
  /* Path regeneration, as in the PT pass: one bounce per iteration, the
   * next light path of the queue started as soon as one ends (a path
   * that leaves no light starts the next at once). */
  lt_path_t P;
  int live = 0;
  for (ibpt_u32 j = first;;) {
    while (!live) {
      ibpt_u32 s = lane + lanes * j;
      if (j >= first + steps || s >= pp.sample_count) break;
      live = lt_path_start(&sc, &pp, pmap,
                           rng_init_pass(pp.seed, IBPT_TECH_LT, pp.sample_begin + s, index,
                                         pp.width * pp.height),
                           film, &P, &nrays);
      j++;
    }
    if (!live) break;
    live = lt_path_bounce(&sc, &pp, pmap, film, &P, &nrays);
  }
#else
  for (ibpt_u32 j = first; j < first + steps; j++) {
    ibpt_u32 s = lane + lanes * j;
    if (s >= pp.sample_count) break;
    rng_t rng = rng_init_pass(pp.seed, IBPT_TECH_LT, pp.sample_begin + s, index,
                              pp.width * pp.height);
    lt_trace_path(&sc, &pp, pmap, &rng, film, &nrays);
  }
#endif
  stats[slot] += nrays;
}

/*
 * End of an assignment: work-item p adds the lanes of pixel p in lane
 * order (a fixed order, so the same configuration gives the same bits):
 * with acc non-zero (PT) out[p] = sum of acc[lane * pixels + p]; rays[p]
 * = sum of stats[lane * pixels + p] for both passes.
 */
__kernel void ibpt_lane_reduce(__global const float4 *restrict acc,
                               __global const ulong *restrict stats, ibpt_u32 lanes,
                               ibpt_u32 pixels, ibpt_u32 has_acc, __global float4 *restrict out,
                               __global ulong *restrict rays) {
  ibpt_u32 p = (ibpt_u32)get_global_id(0);
  if (p >= pixels) return;
  float4 sum = (float4)(0.0f);
  ulong n = 0;
  for (ibpt_u32 l = 0; l < lanes; l++) {
    if (has_acc) sum += acc[(size_t)l * pixels + p];
    n += stats[(size_t)l * pixels + p];
  }
  if (has_acc) out[p] = sum;
  rays[p] = n;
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
