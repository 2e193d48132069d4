/*
 * libFuzzer harness for the daemon's query strings (daemon/query.c) and
 * the UTF-8 checks of text it echoes (base/utf8.c). The first input byte
 * picks the route's key list, the rest is the query string. A parse that
 * succeeds must hold only allowed, distinct keys; every value is run
 * through the number parsers, and an integer that parses must print back
 * as exactly the same text (the strict form is the canonical one), as must
 * a frame range (frames=A..B, base/frames.c); every refusal is one of its
 * parser's documented IBPT_E* codes. The
 * UTF-8 sanitiser's output must always be valid, and equal to its input
 * exactly when the input is valid.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/base.h"
#include "query.h"

static const char *const submit_keys[] = {"technique", "ratio", "spp",    "time",      "priority",
                                          "seed",      "width", "height", "max_depth", "name",
                                          "frames",    "fps",   NULL};
static const char *const png_keys[] = {"exposure", NULL};
static const char *const no_keys[] = {NULL};
static const char *const list_keys[] = {"state", "name", "name_prefix", "limit", "after", NULL};
static const char *const states[] = {"queued", "preparing", "running", "paused", "finishing", "done", "cancelled", "failed"};

static void check(int cond, const char *what) {
  if (!cond) {
    fprintf(stderr, "fuzz_query: %s\n", what);
    abort();
  }
}

static void check_value(const char *v) {
  int64_t x;
  int err = parse_int(v, INT64_MIN + 1, INT64_MAX, &x);
  check(err == 0 || err == IBPT_EPARSE || err == IBPT_EINVAL, "parse_int: an undocumented code");
  if (err == 0) {
    char back[32];
    snprintf(back, sizeof(back), "%lld", (long long)x);
    check(strcmp(back, v) == 0, "an integer that parses prints back differently");
  }
  double d;
  err = parse_decimal(v, -1e7, 1e7, &d);
  check(err == 0 || err == IBPT_EPARSE || err == IBPT_EINVAL,
        "parse_decimal: an undocumented code");
  if (err == 0) check(d >= -1e7 && d <= 1e7, "a decimal outside its range");
  unsigned mask;
  char bad[72];
  err = query_name_list(v, states, 8, &mask, bad, sizeof(bad));
  check(err == 0 || err == IBPT_EINVAL, "query_name_list: an undocumented code");
  if (err == 0) check(mask != 0 && mask < 256, "state mask");
  uint32_t r[2];
  err = parse_ratio(v, 1, 1000, r);
  check(err == 0 || err == IBPT_EPARSE || err == IBPT_EINVAL, "parse_ratio: an undocumented code");
  if (err == 0) check(r[0] >= 1 && r[0] <= 1000 && r[1] >= 1 && r[1] <= 1000, "ratio range");
  int32_t fa, fb;
  if (ibpt_frames_parse(v, &fa, &fb) == 0) { /* frames=A..B: in range, ordered, and printed back */
    check(fa <= fb && fa >= -IBPT_FRAMES_ABS_MAX && fb <= IBPT_FRAMES_ABS_MAX, "frames range");
    char back[32], name[48];
    snprintf(back, sizeof(back), fa == fb && !strstr(v, "..") ? "%ld" : "%ld..%ld", (long)fa, (long)fb);
    check(strcmp(back, v) == 0, "a frame range that parses prints back differently");
    check(ibpt_frame_path("f.####.exr", fa, name, sizeof(name)) == 0, "a frame path");
  }
  size_t n = strlen(v);
  char out[QUERY_VALUE_MAX + 8];
  size_t m = ibpt_utf8_sanitize(v, out, sizeof(out));
  check(strlen(out) == m, "sanitised length");
  check(ibpt_utf8_valid(out, m), "sanitised text is not valid UTF-8");
  check(ibpt_utf8_valid(v, n) == (m == n && memcmp(out, v, n) == 0), "sanitising changed valid text");
  if (ibpt_text_name_ok(v, n)) check(ibpt_utf8_valid(v, n), "a name that is not UTF-8");
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size == 0) return 0;
  const char *const *keys = data[0] % 4 == 0   ? submit_keys
                            : data[0] % 4 == 1 ? png_keys
                            : data[0] % 4 == 2 ? list_keys
                                               : no_keys;
  /* The raw bytes as an If-None-Match header: only [1, size) is read. */
  const char *tag = "\"3-abc-1-1-exr\"";
  if (query_etag_listed((const char *)data + 1, size - 1, tag)) {
    int star = memchr(data + 1, '*', size - 1) != NULL;
    int has = 0;
    for (size_t i = 1; i + strlen(tag) <= size && !has; i++) has = !memcmp(data + i, tag, strlen(tag));
    check(star || has, "an If-None-Match without the tag or * matched");
  }
  static query_t q;
  char msg[200];
  int err = query_parse_buf((const char *)data + 1, size - 1, keys, &q, msg, sizeof(msg));
  if (err != 0) {
    check(msg[0] != '\0', "a refusal without a reason");
    check(err == IBPT_EPARSE || err == IBPT_EINVAL || err == IBPT_ETOOBIG,
          "query_parse_buf: an undocumented code");
    return 0;
  }
  check(q.n >= 0 && q.n <= QUERY_MAX_PARAMS, "parameter count");
  for (int i = 0; i < q.n; i++) {
    int known = 0;
    for (int k = 0; keys[k]; k++) known |= !strcmp(keys[k], q.p[i].key);
    check(known, "a key that is not allowed");
    for (int j = 0; j < i; j++) check(strcmp(q.p[i].key, q.p[j].key) != 0, "a duplicate key");
    check(q.p[i].val[0] != '\0', "an empty value");
    check(query_find(&q, q.p[i].key) == q.p[i].val, "query_find");
    check_value(q.p[i].val);
  }
  return 0;
}
