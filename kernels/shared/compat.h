/*
 * Qualifier and math macros that let the kernel headers compile both as
 * OpenCL C 1.2 (on the device) and as C11 (on the host, for unit tests and
 * for code shared with the scene compiler).
 */
#ifndef IBPT_COMPAT_H
#define IBPT_COMPAT_H

#ifdef __OPENCL_C_VERSION__
#define IBPT_KERNEL_CODE 1
#define IBPT_DEVICE static inline
#define IBPT_GLOBAL __global
typedef uchar ibpt_u8;
typedef uint ibpt_u32;
typedef int ibpt_i32;
typedef ulong ibpt_u64;
#define IBPT_STATIC_ASSERT(cond, msg) typedef char ibpt_static_assert_##msg[(cond) ? 1 : -1]
#else
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#define IBPT_DEVICE static inline
#define IBPT_GLOBAL
typedef uint8_t ibpt_u8;
typedef uint32_t ibpt_u32;
typedef int32_t ibpt_i32;
typedef uint64_t ibpt_u64;
#define IBPT_STATIC_ASSERT(cond, msg) _Static_assert(cond, #msg)
#endif

/* A device function every compiler must inline: the path bounce and
 * start functions, whose state struct stays in registers only when they
 * are (LLVM's default threshold leaves them out of line for AMD, with
 * the state in scratch memory). Clang-based OpenCL compilers take the
 * attribute; others inline as they see fit. */
#if defined(IBPT_KERNEL_CODE) && defined(__clang__)
#define IBPT_DEVICE_INLINE IBPT_DEVICE __attribute__((always_inline))
#else
#define IBPT_DEVICE_INLINE IBPT_DEVICE
#endif

#define IBPT_PI 3.14159265358979323846f
#define IBPT_INV_PI 0.31830988618379067154f

/* Float math under one name on both sides: OpenCL C overloads the plain
 * names for float, C needs the f-suffixed functions. */
#ifdef IBPT_KERNEL_CODE
#define ibpt_sqrt(x) sqrt(x)
#define ibpt_fabs(x) fabs(x)
#define ibpt_fmin(a, b) fmin(a, b)
#define ibpt_fmax(a, b) fmax(a, b)
#define ibpt_sin(x) sin(x)
#define ibpt_cos(x) cos(x)
#define ibpt_tan(x) tan(x)
#define ibpt_exp(x) exp(x)
#define ibpt_pow(a, b) pow(a, b)
#define ibpt_floor(x) floor(x)
#define ibpt_atan2(a, b) atan2(a, b)
#define ibpt_acos(x) acos(x)
#define ibpt_log(x) log(x)
#define ibpt_isfinite(x) isfinite(x)
#else
#define ibpt_sqrt(x) sqrtf(x)
#define ibpt_fabs(x) fabsf(x)
#define ibpt_fmin(a, b) fminf(a, b)
#define ibpt_fmax(a, b) fmaxf(a, b)
#define ibpt_sin(x) sinf(x)
#define ibpt_cos(x) cosf(x)
#define ibpt_tan(x) tanf(x)
#define ibpt_exp(x) expf(x)
#define ibpt_pow(a, b) powf(a, b)
#define ibpt_floor(x) floorf(x)
#define ibpt_atan2(a, b) atan2f(a, b)
#define ibpt_acos(x) acosf(x)
#define ibpt_log(x) logf(x)
#define ibpt_isfinite(x) isfinite(x)
#endif

IBPT_DEVICE float ibpt_clamp(float x, float lo, float hi) {
  return x < lo ? lo : (x > hi ? hi : x);
}

#endif
