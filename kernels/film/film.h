/*
 * Splatting light-tracing contributions into the film. Work-items land on
 * arbitrary pixels, so the add is atomic. Which add is the host's choice
 * per device (device.c, splat_options), made through one define:
 *   IBPT_SPLAT_FLOAT_ATOMIC: a native float add, cl_ext_float_atomics'
 *     atomic_fetch_add_explicit on atomic_float (OpenCL C 2.0+: the host
 *     builds with -cl-std=CL3.0 then);
 *   IBPT_SPLAT_PTX_RED: NVIDIA's fire-and-forget red.global.add.f32 as
 *     inline PTX (NVIDIA's OpenCL compiler takes inline asm), for NVIDIA
 *     drivers without cl_ext_float_atomics;
 *   IBPT_SPLAT_XCHG: the exchange loop, a benchmark variant;
 *   none: a compare-and-swap loop on the float's bits, which OpenCL 1.2
 *     has on every device (no extension needed).
 * All of them add the same values, so images differ only in the order of
 * float additions (which atomics never fix anyway).
 * The film holds 4 floats per pixel (R, G, B, spare).
 */
#ifndef IBPT_FILM_FILM_H
#define IBPT_FILM_FILM_H

#include "../util/math.h"

#if defined(IBPT_KERNEL_CODE) && defined(IBPT_SPLAT_FLOAT_ATOMIC)
IBPT_DEVICE void film_atomic_add(__global float *addr, float v) {
  volatile __global atomic_float *a = (volatile __global atomic_float *)addr;
#if defined(__opencl_c_ext_fp32_global_atomic_add)
  atomic_fetch_add_explicit(a, v, memory_order_relaxed, memory_scope_device);
#elif defined(__clang__) && __OPENCL_C_VERSION__ >= 200
  /* The same operation through clang's builtin (LLVM's atomicrmw fadd),
   * for clang-based compilers whose headers do not declare the extension
   * (PoCL, the offline GPU compile check): the back end emits the native
   * instruction where the target has one, a CAS loop elsewhere. */
  __opencl_atomic_fetch_add(a, v, memory_order_relaxed, memory_scope_device);
#else
#error "IBPT_SPLAT_FLOAT_ATOMIC needs cl_ext_float_atomics (global fp32 add), OpenCL C 2.0+"
#endif
}
#elif defined(IBPT_KERNEL_CODE) && defined(IBPT_SPLAT_PTX_RED)
IBPT_DEVICE void film_atomic_add(__global float *addr, float v) {
  __asm__ volatile("red.global.add.f32 [%0], %1;" : : "l"(addr), "f"(v) : "memory");
}
#elif defined(IBPT_KERNEL_CODE) && defined(IBPT_SPLAT_XCHG)
/* The exchange variant: take the pixel's value out (leaving 0), add, put
 * the sum back; whatever another work-item added meanwhile comes back out
 * and goes round again. Chosen with IBPT_KERNEL_DEFINES=-DIBPT_SPLAT_XCHG
 * (see bench/run_render_bench.sh for the comparison). */
IBPT_DEVICE void film_atomic_add(__global float *addr, float v) {
  while (v != 0.0f) v = atomic_xchg(addr, atomic_xchg(addr, 0.0f) + v);
}
#elif defined(IBPT_KERNEL_CODE)
/* Compare-and-swap on the float's bits: retry until no other work-item
 * changed the pixel between the read and the swap; a failed swap returns
 * the pixel's current bits, which the next try starts from (one memory
 * round trip per try, not two). */
IBPT_DEVICE void film_atomic_add(__global float *addr, float v) {
  union {
    unsigned int u;
    float f;
  } old_v, new_v;
  __global volatile unsigned int *p = (__global volatile unsigned int *)addr;
  old_v.u = *p;
  for (;;) {
    new_v.f = old_v.f + v;
    unsigned int seen = atomic_cmpxchg(p, old_v.u, new_v.u);
    if (seen == old_v.u) break;
    old_v.u = seen;
  }
}
#else
IBPT_DEVICE void film_atomic_add(float *addr, float v) { *addr += v; }
#endif
/*
 * Asks for the pixel holding film point (fx, fy), inside the film, to be
 * brought into the cache for writing, so that the splat that follows a
 * shadow ray finds it there. On CPUs the splat's read of a random pixel
 * missed the caches (a 256x256 film is 1 MiB, its pixels hit at random)
 * and cost a sixth of an LT sample (bench/results/lt-cost-2-vm.md); the
 * traversal in between hides the fetch. A hint only: nothing is read or
 * written, so no value is live across the ray and the image is the same
 * bits. OpenCL's prefetch() is a no-op on PoCL, so clang's builtin
 * (prefetchw on x86) where the target is a CPU, nothing elsewhere (GPU
 * atomics go to L2 without a round trip; a hint would cost a register).
 */
IBPT_DEVICE void film_prefetch(IBPT_GLOBAL const float *film, ibpt_u32 width, float fx, float fy) {
#if defined(IBPT_KERNEL_CODE) && defined(__clang__) && \
    (defined(__x86_64__) || defined(__i386__) || defined(__aarch64__))
  ibpt_u32 px = (ibpt_u32)fx, py = (ibpt_u32)fy;
  __builtin_prefetch(film + 4 * ((size_t)py * width + px), 1, 3);
#else
  (void)film;
  (void)width;
  (void)fx;
  (void)fy;
#endif
}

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
