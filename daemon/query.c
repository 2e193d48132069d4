/*
 * Strict query strings (see query.h): one pass over the bytes as sent,
 * every key checked against the route's list, every number parsed whole.
 */
#include "query.h"

#include "ibpt/base.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int hexval(char c) { /* -1: a sentinel (not a hex digit), not an error */
  return c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : c >= 'A' && c <= 'F' ? c - 'A' + 10 : -1;
}

/* Percent-decodes src[0..n) ('+' is a space) into `out` (`cap` bytes,
 * NUL-terminated). Returns 0, IBPT_EPARSE for a bad escape or a NUL byte,
 * or IBPT_ETOOBIG when it needs more than `cap` bytes. */
static int pct_decode(const char *src, size_t n, char *out, size_t cap) {
  size_t o = 0;
  for (size_t i = 0; i < n; i++) {
    char c = src[i];
    if (c == '%') {
      if (i + 2 >= n) return IBPT_EPARSE;
      int hi = hexval(src[i + 1]), lo = hexval(src[i + 2]);
      if (hi < 0 || lo < 0) return IBPT_EPARSE;
      c = (char)(hi * 16 + lo);
      if (c == '\0') return IBPT_EPARSE;
      i += 2;
    } else if (c == '+') {
      c = ' ';
    } else if (c == '\0') {
      return IBPT_EPARSE;
    }
    if (o + 1 >= cap) return IBPT_ETOOBIG;
    out[o++] = c;
  }
  out[o] = '\0';
  return 0;
}

int query_parse_buf(const char *s, size_t len, const char *const *allowed, query_t *q, char *msg, size_t cap) {
  q->n = 0;
  if (len == 0) return 0;
  const char *p = s, *end = s + len;
  for (;;) {
    const char *amp = memchr(p, '&', (size_t)(end - p));
    const char *stop = amp ? amp : end;
    const char *eq = memchr(p, '=', (size_t)(stop - p));
    char key[QUERY_KEY_MAX];
    int err = pct_decode(p, (size_t)((eq ? eq : stop) - p), key, sizeof(key));
    if (err != 0 || !key[0]) {
      snprintf(msg, cap, "query: a parameter with an empty, malformed or over-long key (at most %d bytes)",
               QUERY_KEY_MAX - 1);
      return err ? err : IBPT_EPARSE;
    }
    int known = 0;
    for (int i = 0; allowed[i] && !known; i++) known = !strcmp(allowed[i], key);
    if (!known) {
      snprintf(msg, cap, "%s: unknown query parameter for this route", key);
      return IBPT_EINVAL;
    }
    for (int i = 0; i < q->n; i++)
      if (!strcmp(q->p[i].key, key)) {
        snprintf(msg, cap, "%s: given more than once", key);
        return IBPT_EPARSE;
      }
    if (!eq || eq + 1 == stop) {
      snprintf(msg, cap, "%s: needs a value", key);
      return IBPT_EPARSE;
    }
    if (q->n == QUERY_MAX_PARAMS) {
      snprintf(msg, cap, "query: more than %d parameters", QUERY_MAX_PARAMS);
      return IBPT_ETOOBIG;
    }
    qparam_t *e = &q->p[q->n];
    if ((err = pct_decode(eq + 1, (size_t)(stop - eq - 1), e->val, sizeof(e->val))) != 0) {
      snprintf(msg, cap, "%s: malformed %%-escape, a NUL byte, or longer than %d bytes", key, QUERY_VALUE_MAX - 1);
      return err;
    }
    memcpy(e->key, key, sizeof(key));
    q->n++;
    if (!amp) return 0;
    p = amp + 1;
    if (p == end) {
      snprintf(msg, cap, "query: ends with '&'");
      return IBPT_EPARSE;
    }
  }
}

const char *query_find(const query_t *q, const char *key) {
  for (int i = 0; i < q->n; i++)
    if (!strcmp(q->p[i].key, key)) return q->p[i].val;
  return NULL;
}

/* A decimal integer as the whole string, in [lo, hi]: an optional '-'
 * (only where lo < 0), digits without leading zeros; no '+', space, hex,
 * octal or wrap-around. 0, IBPT_EPARSE (not such a number) or IBPT_EINVAL
 * (outside [lo, hi] or int64_t). */
int parse_int(const char *s, int64_t lo, int64_t hi, int64_t *out) {
  int neg = *s == '-';
  if (neg) {
    if (lo >= 0) return IBPT_EINVAL; /* out of range */
    s++;
  }
  if (!*s || (s[0] == '0' && s[1])) return IBPT_EPARSE;
  uint64_t v = 0;
  for (; *s; s++) {
    if (*s < '0' || *s > '9') return IBPT_EPARSE;
    uint64_t digit = (uint64_t)(*s - '0');
    if (v > ((uint64_t)INT64_MAX - digit) / 10) return IBPT_EINVAL; /* before it could wrap */
    v = v * 10 + digit;
  }
  if (neg && v == 0) return IBPT_EPARSE;
  int64_t x = neg ? -(int64_t)v : (int64_t)v;
  if (x < lo || x > hi) return IBPT_EINVAL;
  *out = x;
  return 0;
}

/* A decimal number as the whole string, in [lo, hi]:
 * [-]DIGITS[.DIGITS][e[-+]DIGITS] (what %g prints); no hex, inf, nan,
 * leading '+' or space. 0, IBPT_EPARSE (not such a number) or IBPT_EINVAL
 * (outside [lo, hi]). */
int parse_decimal(const char *s, double lo, double hi, double *out) {
  const char *p = s + (*s == '-');
  size_t ndig = strspn(p, "0123456789");
  if (ndig == 0 || ndig > 32) return IBPT_EPARSE;
  p += ndig;
  if (*p == '.') {
    size_t nf = strspn(p + 1, "0123456789");
    if (nf == 0 || nf > 32) return IBPT_EPARSE;
    p += 1 + nf;
  }
  if (*p == 'e' || *p == 'E') {
    p += 1 + (p[1] == '-' || p[1] == '+');
    size_t ne = strspn(p, "0123456789");
    if (ne == 0 || ne > 3) return IBPT_EPARSE;
    p += ne;
  }
  if (*p) return IBPT_EPARSE;
  double x = strtod(s, NULL);
  if (!(x >= lo && x <= hi)) return IBPT_EINVAL;
  *out = x;
  return 0;
}


int parse_ratio(const char *s, int64_t lo, int64_t hi, uint32_t out[2]) {
  const char *colon = strchr(s, ':');
  char a[24];
  int64_t x = 0, y = 0;
  if (!colon || (size_t)(colon - s) >= sizeof(a)) return IBPT_EPARSE;
  memcpy(a, s, (size_t)(colon - s));
  a[colon - s] = '\0';
  int err = parse_int(a, lo, hi, &x);
  if (err == 0) err = parse_int(colon + 1, lo, hi, &y);
  if (err != 0) return err;
  out[0] = (uint32_t)x;
  out[1] = (uint32_t)y;
  return 0;
}

int query_etag_listed(const char *v, size_t len, const char *etag) {
  size_t n = strlen(etag), k = 0;
  while (k < len) {
    while (k < len && (v[k] == ' ' || v[k] == '\t' || v[k] == ',')) k++;
    size_t b = k;
    while (k < len && v[k] != ',') k++;
    size_t e = k;
    while (e > b && (v[e - 1] == ' ' || v[e - 1] == '\t')) e--;
    if (e - b >= 2 && v[b] == 'W' && v[b + 1] == '/') b += 2;
    if ((e - b == 1 && v[b] == '*') || (e - b == n && n && !memcmp(v + b, etag, n))) return 1;
  }
  return 0;
}

int query_name_list(const char *s, const char *const *names, int n, unsigned *mask, char *bad, size_t cap) {
  *mask = 0;
  for (const char *c = s;;) {
    const char *comma = strchr(c, ',');
    size_t len = comma ? (size_t)(comma - c) : strlen(c);
    int found = -1; /* a sentinel: no name matched yet, not an error */
    for (int k = 0; k < n && k < 32 && found < 0; k++)
      if (strlen(names[k]) == len && !strncmp(names[k], c, len)) found = k;
    if (found < 0) {
      snprintf(bad, cap, "%.*s", (int)(len > 64 ? 64 : len), c);
      return IBPT_EINVAL;
    }
    *mask |= 1u << found;
    if (!comma) return 0;
    c = comma + 1;
  }
}
