/*
 * libFuzzer harness for the client's Server-Sent Events reader
 * (client/sse.c). The input is fed in pieces whose sizes come from its
 * first byte, so that lines and events split at every place; each event
 * must hand over NUL-terminated data of the length it says, within
 * IBPT_SSE_MAX, and a type of at most 31 bytes. Feeding the same bytes in
 * one piece must give the same events.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

static void check(int cond, const char *what) {
  if (!cond) {
    fprintf(stderr, "fuzz_sse: %s\n", what);
    abort();
  }
}

typedef struct {
  uint64_t hash;
  unsigned count;
} seen_t;

static int on_event(void *user, const char *type, const char *data, size_t len) {
  seen_t *s = user;
  check(strlen(type) < 32, "type too long");
  check(len <= IBPT_SSE_MAX, "data over the cap");
  check(data[len] == '\0', "data not NUL-terminated");
  for (size_t i = 0; type[i]; i++) s->hash = (s->hash ^ (unsigned char)type[i]) * 1099511628211ull;
  for (size_t i = 0; i < len; i++) s->hash = (s->hash ^ (unsigned char)data[i]) * 1099511628211ull;
  s->hash = (s->hash ^ len) * 1099511628211ull;
  s->count++;
  return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 1) return 0;
  size_t step = (size_t)data[0] % 17 + 1;
  const char *s = (const char *)data + 1;
  size_t n = size - 1;
  seen_t a = {1469598103934665603ull, 0}, b = a;
  ibpt_sse_t p;
  ibpt_sse_init(&p);
  int ra = 0;
  for (size_t i = 0; i < n && !ra; i += step) ra = ibpt_sse_feed(&p, s + i, i + step < n ? step : n - i, on_event, &a);
  ibpt_sse_free(&p);
  ibpt_sse_init(&p);
  int rb = ibpt_sse_feed(&p, s, n, on_event, &b);
  ibpt_sse_free(&p);
  check(ra == rb, "pieces and whole disagree on the outcome");
  check(a.count == b.count && a.hash == b.hash, "pieces and whole give different events");
  return 0;
}
