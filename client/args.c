/*
 * Command-line values and query strings: strict number parsing (whole
 * strings, ranges checked), "--opt VALUE" / "--opt=VALUE" matching, and
 * percent-encoding for URLs.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

int ibpt_args_u32(const char *s, uint32_t lo, uint32_t hi, uint32_t *out) {
  if (s == NULL || *s < '0' || *s > '9') return IBPT_EINVAL; /* no sign, no space */
  char *end;
  errno = 0;
  unsigned long long v = strtoull(s, &end, 10);
  if (errno || *end || v < lo || v > hi) return IBPT_EINVAL;
  *out = (uint32_t)v;
  return 0;
}

int ibpt_args_i32(const char *s, int32_t lo, int32_t hi, int32_t *out) {
  if (s == NULL) return IBPT_EINVAL;
  const char *d = (*s == '-' || *s == '+') ? s + 1 : s;
  if (*d < '0' || *d > '9') return IBPT_EINVAL;
  char *end;
  errno = 0;
  long long v = strtoll(s, &end, 10);
  if (errno || *end || v < lo || v > hi) return IBPT_EINVAL;
  *out = (int32_t)v;
  return 0;
}

int ibpt_args_double(const char *s, double lo, double hi, double *out) {
  if (s == NULL || *s == '\0' || *s == ' ' || *s == '\t') return IBPT_EINVAL;
  char *end;
  errno = 0;
  double v = strtod(s, &end);
  if (errno == ERANGE || *end || !isfinite(v) || v < lo || v > hi) return IBPT_EINVAL;
  *out = v;
  return 0;
}

int ibpt_args_ratio(const char *s, uint32_t *a, uint32_t *b) {
  if (s == NULL) return IBPT_EINVAL;
  const char *colon = strchr(s, ':');
  if (colon == NULL || colon == s) return IBPT_EINVAL;
  char left[16];
  size_t n = (size_t)(colon - s);
  if (n >= sizeof(left)) return IBPT_EINVAL;
  memcpy(left, s, n);
  left[n] = '\0';
  uint32_t x, y;
  if (ibpt_args_u32(left, 1, IBPT_ARGS_RATIO_MAX, &x) ||
      ibpt_args_u32(colon + 1, 1, IBPT_ARGS_RATIO_MAX, &y))
    return IBPT_EINVAL;
  *a = x;
  *b = y;
  return 0;
}

int ibpt_args_value(int argc, char **argv, int *i, const char *name, const char **val) {
  const char *a = argv[*i];
  size_t n = strlen(name);
  if (strncmp(a, name, n) != 0) return 0;
  if (a[n] == '=') {
    *val = a + n + 1;
    return 1;
  }
  if (a[n] != '\0') return 0;
  if (*i + 1 >= argc) return IBPT_EINVAL;
  *val = argv[++*i];
  return 1;
}

int ibpt_url_escape(const char *s, char *dst, size_t size) {
  static const char hex[] = "0123456789ABCDEF";
  if (size == 0) return IBPT_ETOOBIG;
  size_t o = strlen(dst);
  for (const unsigned char *p = (const unsigned char *)s; *p; p++) {
    int keep = (*p >= 'A' && *p <= 'Z') || (*p >= 'a' && *p <= 'z') || (*p >= '0' && *p <= '9') ||
               *p == '-' || *p == '.' || *p == '_' || *p == '~' || *p == ':';
    size_t need = keep ? 1 : 3;
    if (o + need >= size) {
      dst[o] = '\0';
      return IBPT_ETOOBIG;
    }
    if (keep) {
      dst[o++] = (char)*p;
    } else {
      dst[o++] = '%';
      dst[o++] = hex[*p >> 4];
      dst[o++] = hex[*p & 15];
    }
  }
  dst[o] = '\0';
  return 0;
}

void ibpt_query_init(ibpt_query_t *q) {
  q->s[0] = '\0';
  q->len = 0;
  q->overflow = 0;
}

int ibpt_query_add(ibpt_query_t *q, const char *key, const char *value) {
  size_t save = q->len;
  int n = snprintf(q->s + q->len, sizeof(q->s) - q->len, "%c%s=", q->len ? '&' : '?', key);
  if (n < 0 || (size_t)n >= sizeof(q->s) - q->len ||
      ibpt_url_escape(value, q->s, sizeof(q->s)) != 0) {
    q->s[save] = '\0';
    q->len = save;
    q->overflow = 1;
    return IBPT_ETOOBIG;
  }
  q->len = strlen(q->s);
  return 0;
}

int ibpt_query_add_u32(ibpt_query_t *q, const char *key, uint32_t value) {
  char v[16];
  snprintf(v, sizeof(v), "%u", value);
  return ibpt_query_add(q, key, v);
}

int ibpt_query_add_i32(ibpt_query_t *q, const char *key, int32_t value) {
  char v[16];
  snprintf(v, sizeof(v), "%d", value);
  return ibpt_query_add(q, key, v);
}

int ibpt_query_add_double(ibpt_query_t *q, const char *key, double value) {
  /* The shortest of %.15g (every decimal a user types of up to 15 digits,
   * so "0.1" stays "0.1") and %.17g (every bit of a double) that reads
   * back as the same value. */
  char v[32];
  snprintf(v, sizeof(v), "%.15g", value);
  if (strtod(v, NULL) != value) snprintf(v, sizeof(v), "%.17g", value);
  return ibpt_query_add(q, key, v);
}
