/*
 * libFuzzer harness for the Cookie header reader (daemon/cookie.c). The
 * first input byte picks the output size, the rest is the header value
 * (not NUL-terminated: the reader must stay inside it). A cookie found
 * must fit the buffer, be printable ASCII without quotes, backslashes or
 * separators' whitespace, and occur in the input after "ibpt_token="; a
 * failure is one of the codes cookie.h names.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cookie.h"

static void check(int cond, const char *what) {
  if (!cond) {
    fprintf(stderr, "fuzz_cookie: %s\n", what);
    abort();
  }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 1) return 0;
  size_t cap = data[0];
  size_t len = size - 1;
  /* A copy of exactly len bytes, so that reading past it is caught. */
  char *s = malloc(len ? len : 1);
  if (!s) return 0;
  memcpy(s, data + 1, len);
  char *out = malloc(cap ? cap : 1);
  if (!out) {
    free(s);
    return 0;
  }
  int n = cookie_find(s, len, "ibpt_token", out, cap);
  check(n >= 0 || n == IBPT_ENOTFOUND || n == IBPT_EPARSE || n == IBPT_ETOOBIG || (n == IBPT_EINVAL && cap == 0),
        "a code outside the contract");
  check(cap != 0 || n == IBPT_EINVAL, "no buffer but not IBPT_EINVAL");
  if (n >= 0) {
    check(n > 0 && (size_t)n < cap, "length out of the buffer");
    check(strlen(out) == (size_t)n, "not NUL-terminated at its length");
    for (int i = 0; i < n; i++)
      check(out[i] > 0x20 && out[i] < 0x7f && out[i] != '"' && out[i] != '\\', "a byte outside the allowed set");
    check(len <= COOKIE_HEADER_MAX, "a header over the cap was read");
    int found = 0;
    for (size_t i = 0; i + 11 + (size_t)n <= len && !found; i++)
      found = !memcmp(s + i, "ibpt_token=", 11) && memmem(s + i + 11, len - i - 11, out, (size_t)n) != NULL;
    check(found, "a value not after ibpt_token= in the input");
  }
  free(out);
  free(s);
  return 0;
}
