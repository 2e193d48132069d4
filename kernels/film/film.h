/*
 * Splatting light-tracing contributions into the film. Work-items land on
 * arbitrary pixels, so the add is atomic: a compare-and-swap loop on the
 * float's bits, which OpenCL 1.2 has on every device (no float-atomics
 * extension needed). The film holds 4 floats per pixel (R, G, B, spare).
 */
#ifndef IBPT_FILM_FILM_H
#define IBPT_FILM_FILM_H

#include "../util/math.h"

#if defined(IBPT_KERNEL_CODE) && defined(IBPT_SPLAT_XCHG)
/* The exchange variant: take the pixel's value out (leaving 0), add, put
 * the sum back; whatever another work-item added meanwhile comes back out
 * and goes round again. Chosen with IBPT_KERNEL_DEFINES=-DIBPT_SPLAT_XCHG
 * (see bench/run_render_bench.sh for the comparison). */
IBPT_DEVICE void film_atomic_add(__global float *addr, float v) {
  while (v != 0.0f) v = atomic_xchg(addr, atomic_xchg(addr, 0.0f) + v);
}
#elif defined(IBPT_KERNEL_CODE)
/* Compare-and-swap on the float's bits: retry until no other work-item
 * changed the pixel between the read and the swap. */
IBPT_DEVICE void film_atomic_add(__global float *addr, float v) {
  union {
    unsigned int u;
    float f;
  } old_v, new_v;
  __global volatile unsigned int *p = (__global volatile unsigned int *)addr;
  do {
    old_v.u = *p;
    new_v.f = old_v.f + v;
  } while (atomic_cmpxchg(p, old_v.u, new_v.u) != old_v.u);
}
#else
IBPT_DEVICE void film_atomic_add(float *addr, float v) { *addr += v; }
#endif

/* Adds `value` to the pixel holding film point (fx, fy). */
IBPT_DEVICE void film_splat(IBPT_GLOBAL float *film, ibpt_u32 width, float fx, float fy,
                            vec3 value) {
  if (!(ibpt_isfinite(value.x) && ibpt_isfinite(value.y) && ibpt_isfinite(value.z))) {
    film_atomic_add(film + 3, 1.0f); /* pixel 0's spare slot counts drops */
    return;
  }
  ibpt_u32 px = (ibpt_u32)fx, py = (ibpt_u32)fy;
  IBPT_GLOBAL float *p = film + 4 * ((size_t)py * width + px);
  if (value.x != 0.0f) film_atomic_add(p, value.x);
  if (value.y != 0.0f) film_atomic_add(p + 1, value.y);
  if (value.z != 0.0f) film_atomic_add(p + 2, value.z);
}

#endif
