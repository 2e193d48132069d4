/*
 * Random numbers keyed by the sample: a path's draws depend only on its
 * key (job seed, technique, global sample index, pixel or light-path
 * index), never on which device, launch or work-group computed it, so
 * splitting a job's sample indices across devices changes nothing.
 *
 * Default: a PCG32 stream (O'Neill 2014) started at a hash of the key.
 *
 * With -DIBPT_RNG_SOBOL (through IBPT_KERNEL_DEFINES): Owen-scrambled
 * Sobol points with hash-based scrambling (Burley 2020, "Practical
 * Hash-based Owen Scrambling"), padded in 2-D: draw d of a path is
 * component d % 2 of a 2-D Sobol point (a (0,2) sequence); each pair of
 * draws (d / 2) takes its point at a shuffled index (the Sobol index,
 * Owen-scrambled with a seed of the key and the pair) and Owen-scrambles
 * each component with a seed of its own. Each point is uniform on
 * [0,1)^2, so every estimate stays unbiased. The Sobol index is a
 * pixel's sample index for PT (its samples stratified) and pass * W*H +
 * light path for LT (rng_init_pass: a pass's light paths stratified
 * together). No tables: the two dimensions' direction numbers are the
 * identity and the Pascal matrix, computed. Not the default because on
 * PoCL it costs about 1.25x per sample for ~10% lower IBPT error at
 * equal samples (bench/results/convergence-vm.md, issue 11 section).
 */
#ifndef IBPT_UTIL_RNG_H
#define IBPT_UTIL_RNG_H

#include "../shared/compat.h"

/* SplitMix64's finaliser: a strong 64-bit mix. */
IBPT_DEVICE ibpt_u64 rng_mix64(ibpt_u64 z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9UL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebUL;
  return z ^ (z >> 31);
}

/* The key's 64-bit hash. */
IBPT_DEVICE ibpt_u64 rng_key(ibpt_u32 seed, ibpt_u32 technique, ibpt_u32 sample, ibpt_u32 index) {
  ibpt_u64 k = rng_mix64(((ibpt_u64)seed << 32) | (ibpt_u64)technique);
  return rng_mix64(k ^ (((ibpt_u64)sample << 32) | (ibpt_u64)index));
}

#ifndef IBPT_RNG_SOBOL

typedef struct {
  ibpt_u64 state;
} rng_t;

IBPT_DEVICE rng_t rng_init(ibpt_u32 seed, ibpt_u32 technique, ibpt_u32 sample,
                           ibpt_u32 index) {
  rng_t r;
  r.state = rng_key(seed, technique, sample, index);
  return r;
}

IBPT_DEVICE rng_t rng_init_pass(ibpt_u32 seed, ibpt_u32 technique, ibpt_u32 sample,
                                ibpt_u32 index, ibpt_u32 paths) {
  (void)paths;
  return rng_init(seed, technique, sample, index);
}

IBPT_DEVICE ibpt_u32 rng_next_u32(rng_t *r) {
  ibpt_u64 old = r->state;
  r->state = old * 6364136223846793005UL + 1442695040888963407UL;
  ibpt_u32 xorshifted = (ibpt_u32)(((old >> 18) ^ old) >> 27);
  ibpt_u32 rot = (ibpt_u32)(old >> 59);
  return (xorshifted >> rot) | (xorshifted << ((0u - rot) & 31u));
}

#else

typedef struct {
  ibpt_u32 index; /* the global sample index */
  ibpt_u32 dim;   /* draws taken so far */
  ibpt_u32 seed;  /* hash of (seed, technique, pixel or light path) */
  ibpt_u32 pair_seed, pair_index; /* of the current pair of draws */
} rng_t;

IBPT_DEVICE ibpt_u32 rng_reverse_bits(ibpt_u32 x) {
  x = ((x >> 1) & 0x55555555u) | ((x & 0x55555555u) << 1);
  x = ((x >> 2) & 0x33333333u) | ((x & 0x33333333u) << 2);
  x = ((x >> 4) & 0x0f0f0f0fu) | ((x & 0x0f0f0f0fu) << 4);
  x = ((x >> 8) & 0x00ff00ffu) | ((x & 0x00ff00ffu) << 8);
  return (x >> 16) | (x << 16);
}

/* The Laine-Karras hash (constants of Burley 2020): bit k of the result
 * depends only on bits 0..k of x, so applied to bit-reversed words it is
 * an Owen scramble (each bit flipped by a hash of the bits above it). */
IBPT_DEVICE ibpt_u32 rng_laine_karras(ibpt_u32 x, ibpt_u32 seed) {
  x += seed;
  x ^= x * 0x6c50b47cu;
  x ^= x * 0xb82f1e52u;
  x ^= x * 0xc7afe638u;
  x ^= x * 0x8d22f6e6u;
  return x;
}

/* A 32-bit mix (the 'lowbias32' hash of Wellons) for per-set seeds. */
IBPT_DEVICE ibpt_u32 rng_hash32(ibpt_u32 x) {
  x ^= x >> 16;
  x *= 0x7feb352du;
  x ^= x >> 15;
  x *= 0x846ca68bu;
  x ^= x >> 16;
  return x;
}

IBPT_DEVICE rng_t rng_init(ibpt_u32 seed, ibpt_u32 technique, ibpt_u32 sample,
                           ibpt_u32 index) {
  rng_t r;
  r.index = sample;
  r.dim = 0;
  r.pair_seed = r.pair_index = 0;
  /* The key without the sample: the sample is the Sobol index. */
  r.seed = (ibpt_u32)(rng_key(seed, technique, 0x9e3779b9u, index) >> 32);
  return r;
}

/*
 * A light path's generator: the light paths of a pass are one stretch of
 * the sequence, Sobol index sample * paths + index (mod 2^32; each 2^32
 * block of a job gets its own scramble), with a key without the index,
 * so the paths of a pass are stratified together over the light's
 * domain (keying each light path apart, as PT keys its pixel, would
 * stratify a path only against itself in other passes).
 */
IBPT_DEVICE rng_t rng_init_pass(ibpt_u32 seed, ibpt_u32 technique, ibpt_u32 sample,
                                ibpt_u32 index, ibpt_u32 paths) {
  ibpt_u64 g = (ibpt_u64)sample * paths + index;
  rng_t r;
  r.index = (ibpt_u32)g;
  r.dim = 0;
  r.pair_seed = r.pair_index = 0;
  r.seed = (ibpt_u32)(rng_key(seed, technique, 0x85ebca6bu, (ibpt_u32)(g >> 32)) >> 32);
  return r;
}

/* Sobol's second dimension in bit-reversed form: the Pascal matrix mod
 * 2, whose column k is (1 + z)^k, so output bit d is the XOR of the
 * input bits k whose bits include d's (a superset transform, 5 steps). */
IBPT_DEVICE ibpt_u32 rng_sobol1_reversed(ibpt_u32 i) {
  i ^= (i >> 1) & 0x55555555u;
  i ^= (i >> 2) & 0x33333333u;
  i ^= (i >> 4) & 0x0f0f0f0fu;
  i ^= (i >> 8) & 0x00ff00ffu;
  i ^= (i >> 16) & 0x0000ffffu;
  return i;
}

/* Everything runs on bit-reversed words, where Owen scrambling is the
 * Laine-Karras hash and Sobol's first dimension is the identity: the
 * shuffled index is reverse(LK(reverse(index))), and a component is
 * reverse(LK(sobol_reversed(shuffled index))). */
IBPT_DEVICE ibpt_u32 rng_next_u32(rng_t *r) {
  ibpt_u32 comp = r->dim & 1u;
  if (comp == 0) {
    /* A new pair: its seed and shuffled index, kept for its second draw. */
    r->pair_seed = rng_hash32(r->seed ^ rng_hash32((r->dim >> 1) + 0x68bc21ebu));
    r->pair_index = rng_reverse_bits(rng_laine_karras(rng_reverse_bits(r->index), r->pair_seed));
  }
  r->dim++;
  ibpt_u32 x = comp ? rng_sobol1_reversed(r->pair_index) : r->pair_index;
  return rng_reverse_bits(rng_laine_karras(x, r->pair_seed + comp * 0x2545f491u + 0x1b873593u));
}

#endif

/* A float in [0, 1): the top 24 bits, so 1 - 2^-24 is the largest. */
IBPT_DEVICE float rng_next(rng_t *r) {
  return (float)(rng_next_u32(r) >> 8) * (1.0f / 16777216.0f);
}

#endif
