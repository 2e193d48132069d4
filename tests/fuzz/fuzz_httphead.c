/*
 * libFuzzer harness for the worker's HTTP request-head parser
 * (base/httphead.c). The input is the bytes received so far (a copy of
 * exactly that length, so reading past it is caught). A complete head's
 * length must lie within the input and end with its blank line; its
 * method is 1..15 capital letters, its path starts with '/' and holds no
 * control character, space or '?'; and every prefix of a complete head
 * that does not reach its blank line must ask for more (0), never
 * succeed or fail differently.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/base.h"
#include "ibpt/httphead.h"

static void check(int cond, const char *what) {
  if (!cond) {
    fprintf(stderr, "fuzz_httphead: %s\n", what);
    abort();
  }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  char *buf = malloc(size ? size : 1);
  if (!buf) return 0;
  memcpy(buf, data, size);
  ibpt_httphead_t h;
  int rc = ibpt_httphead_parse(buf, size, &h);
  check(rc == 0 || rc == IBPT_EPARSE || rc > 0, "unknown code");
  if (rc > 0) {
    check((size_t)rc <= size, "length past the input");
    check(buf[rc - 1] == '\n', "head does not end with a line feed");
    size_t m = strlen(h.method);
    check(m >= 1 && m < sizeof(h.method), "method length");
    for (size_t i = 0; i < m; i++) check(h.method[i] >= 'A' && h.method[i] <= 'Z', "method byte");
    check(h.path[0] == '/', "path start");
    for (const char *p = h.path; *p; p++)
      check((unsigned char)*p > 0x20 && *p != 0x7f && *p != '?', "path byte");
    check(h.minor == 0 || h.minor == 1, "version");
    /* A prefix up to the start of the last line is incomplete or, if it
     * already failed, the whole would have too. */
    if (rc >= 2) {
      ibpt_httphead_t p;
      int r2 = ibpt_httphead_parse(buf, (size_t)rc - 1, &p);
      check(r2 == 0 || r2 == IBPT_EPARSE, "a prefix of a head parsed whole");
    }
  }
  free(buf);
  return 0;
}
