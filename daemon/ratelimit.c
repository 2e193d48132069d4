/*
 * The request-rate limit per client address (see ratelimit.h): buckets
 * found by a seeded hash and linear probing with a full key compare.
 */
#include "ratelimit.h"

#include <netinet/in.h>
#include <string.h>

void rate_init(rate_table_t *t, uint64_t seed) {
  memset(t, 0, sizeof(*t));
  t->seed = seed;
}

static void make_key(const struct sockaddr *sa, uint8_t key[RATE_KEY_LEN]) {
  memset(key, 0, RATE_KEY_LEN);
  key[0] = (uint8_t)sa->sa_family;
  if (sa->sa_family == AF_INET)
    memcpy(key + 1, &((const struct sockaddr_in *)sa)->sin_addr, 4);
  else if (sa->sa_family == AF_INET6)
    memcpy(key + 1, &((const struct sockaddr_in6 *)sa)->sin6_addr, 8);
}

/* The bucket's tokens at `now`, capped. */
static double refill(const rate_bucket_t *b, double rate, double cap, uint64_t now_ms) {
  double x = b->tokens + (double)(now_ms > b->last_ms ? now_ms - b->last_ms : 0) / 1000.0 * rate;
  return x > cap ? cap : x;
}

static int take(rate_bucket_t *b, double rate, double cap, uint64_t now_ms) {
  b->tokens = refill(b, rate, cap, now_ms);
  b->last_ms = now_ms;
  if (b->tokens < 1.0) return 0;
  b->tokens -= 1.0;
  return 1;
}

int rate_take(rate_table_t *t, const struct sockaddr *sa, double rate, uint64_t now_ms) {
  uint8_t key[RATE_KEY_LEN];
  make_key(sa, key);
  uint64_t h = 1469598103934665603ull ^ t->seed;
  for (int i = 0; i < RATE_KEY_LEN; i++) h = (h ^ key[i]) * 1099511628211ull;
  h ^= h >> 29;
  double cap = 2.0 * rate;
  rate_bucket_t *free_slot = NULL;
  for (int i = 0; i < RATE_PROBE; i++) {
    rate_bucket_t *b = &t->slots[(h + (uint64_t)i) % RATE_SLOTS];
    if (b->used && !memcmp(b->key, key, RATE_KEY_LEN)) return take(b, rate, cap, now_ms);
    /* Unused, or full again: handing it over loses nothing. */
    if (!free_slot && (!b->used || refill(b, rate, cap, now_ms) >= cap)) free_slot = b;
  }
  if (free_slot) {
    memcpy(free_slot->key, key, RATE_KEY_LEN);
    free_slot->used = 1;
    free_slot->tokens = cap;
    free_slot->last_ms = now_ms;
    return take(free_slot, rate, cap, now_ms);
  }
  rate_bucket_t *o = &t->overflow[(h >> 32) % RATE_OVERFLOW];
  if (!o->used) {
    o->used = 1;
    o->tokens = cap;
    o->last_ms = now_ms;
  }
  return take(o, rate, cap, now_ms);
}
