/*
 * Counter-based random numbers. A path's generator is seeded by hashing
 * its key (job seed, technique, global sample index, pixel or light-path
 * index), so that a sample's value depends only on that key and never on
 * which device, launch or work-group computed it. Within a path the draws
 * come from a PCG32 stream (O'Neill 2014) started at the hashed state.
 */
#ifndef IBPT_UTIL_RNG_H
#define IBPT_UTIL_RNG_H

#include "../shared/compat.h"

typedef struct {
  ibpt_u64 state;
} rng_t;

/* SplitMix64's finaliser: a strong 64-bit mix. */
IBPT_DEVICE ibpt_u64 rng_mix64(ibpt_u64 z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9UL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebUL;
  return z ^ (z >> 31);
}

IBPT_DEVICE rng_t rng_init(ibpt_u32 seed, ibpt_u32 technique, ibpt_u32 sample,
                           ibpt_u32 index) {
  ibpt_u64 k = rng_mix64(((ibpt_u64)seed << 32) | (ibpt_u64)technique);
  k = rng_mix64(k ^ (((ibpt_u64)sample << 32) | (ibpt_u64)index));
  rng_t r;
  r.state = k;
  return r;
}

IBPT_DEVICE ibpt_u32 rng_next_u32(rng_t *r) {
  ibpt_u64 old = r->state;
  r->state = old * 6364136223846793005UL + 1442695040888963407UL;
  ibpt_u32 xorshifted = (ibpt_u32)(((old >> 18) ^ old) >> 27);
  ibpt_u32 rot = (ibpt_u32)(old >> 59);
  return (xorshifted >> rot) | (xorshifted << ((0u - rot) & 31u));
}

/* A float in [0, 1): the top 24 bits, so 1 - 2^-24 is the largest. */
IBPT_DEVICE float rng_next(rng_t *r) {
  return (float)(rng_next_u32(r) >> 8) * (1.0f / 16777216.0f);
}

#endif
