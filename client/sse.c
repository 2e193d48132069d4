/*
 * A Server-Sent Events reader (the daemon's GET /api/v1/events): bytes in
 * as they arrive, one callback per complete event. Lines end in "\n" or
 * "\r\n"; "event:" sets the type, "data:" lines are joined with "\n",
 * comments (":") and other fields ("id:", "retry:") are skipped.
 */
#include <stdlib.h>
#include <string.h>

#include "internal.h"

void ibpt_sse_init(ibpt_sse_t *p) { memset(p, 0, sizeof(*p)); }

void ibpt_sse_free(ibpt_sse_t *p) {
  free(p->line);
  free(p->data);
  memset(p, 0, sizeof(*p));
}

/* Appends n bytes to a growing buffer capped at IBPT_SSE_MAX: 0,
 * IBPT_ETOOBIG past the cap or IBPT_ENOMEM. */
static int grow(char **b, size_t *len, size_t *cap, const char *s, size_t n) {
  if (n > IBPT_SSE_MAX - *len) return IBPT_ETOOBIG;
  if (*len + n + 1 > *cap) {
    size_t c = *cap ? *cap : 256;
    while (c < *len + n + 1) c *= 2;
    char *q = realloc(*b, c);
    if (!q) return IBPT_ENOMEM;
    *b = q;
    *cap = c;
  }
  memcpy(*b + *len, s, n);
  *len += n;
  (*b)[*len] = '\0';
  return 0;
}

/* One line without its end; returns 0, IBPT_ETOOBIG, IBPT_ENOMEM or the
 * callback's value. */
static int line_done(ibpt_sse_t *p, const char *s, size_t n, ibpt_sse_cb cb, void *user) {
  if (n > 0 && s[n - 1] == '\r') n--;
  if (n == 0) { /* the end of an event */
    int r = 0;
    if (p->has_data) {
      if (p->dlen > 0 && p->data[p->dlen - 1] == '\n') p->data[--p->dlen] = '\0';
      r = cb(user, p->type[0] ? p->type : "message", p->data ? p->data : "", p->dlen);
    }
    p->type[0] = '\0';
    p->dlen = 0;
    p->has_data = 0;
    return r;
  }
  if (s[0] == ':') return 0;
  size_t f = 0;
  while (f < n && s[f] != ':') f++;
  size_t v = f < n ? f + 1 : n;
  if (v < n && s[v] == ' ') v++;
  if (f == 5 && !memcmp(s, "event", 5)) {
    size_t k = n - v < sizeof(p->type) - 1 ? n - v : sizeof(p->type) - 1;
    memcpy(p->type, s + v, k);
    p->type[k] = '\0';
  } else if (f == 4 && !memcmp(s, "data", 4)) {
    int rc = grow(&p->data, &p->dlen, &p->dcap, s + v, n - v);
    if (rc == 0) rc = grow(&p->data, &p->dlen, &p->dcap, "\n", 1);
    if (rc != 0) return rc;
    p->has_data = 1;
  }
  return 0;
}

int ibpt_sse_feed(ibpt_sse_t *p, const char *s, size_t n, ibpt_sse_cb cb, void *user) {
  while (n > 0) {
    const char *nl = memchr(s, '\n', n);
    size_t k = nl ? (size_t)(nl - s) : n;
    int r;
    if (p->llen == 0 && nl) {
      r = line_done(p, s, k, cb, user); /* a whole line: no copy */
    } else {
      int rc = grow(&p->line, &p->llen, &p->lcap, s, k);
      if (rc != 0) return rc;
      if (!nl) return 0;
      r = line_done(p, p->line, p->llen, cb, user);
      p->llen = 0;
    }
    if (r) return r;
    s += k + 1;
    n -= k + 1;
  }
  return 0;
}
