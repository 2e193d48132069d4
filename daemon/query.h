/*
 * Private to ibpt-daemon: strict parsing of URL query strings and of the
 * numbers in them (daemon/query.c). Buffers in, no h2o: fuzzed by
 * tests/fuzz/fuzz_query.c.
 */
#ifndef IBPT_DAEMON_QUERY_H
#define IBPT_DAEMON_QUERY_H

#include <stddef.h>
#include <stdint.h>

/* At most this many parameters (a submission takes ten), keys of at most
 * 31 bytes, values of at most 1023 bytes decoded (a 127-byte name with
 * every byte escaped is 381 bytes as sent). */
#define QUERY_MAX_PARAMS 16
#define QUERY_KEY_MAX 32
#define QUERY_VALUE_MAX 1024

typedef struct {
  char key[QUERY_KEY_MAX];
  char val[QUERY_VALUE_MAX];
} qparam_t;

typedef struct {
  qparam_t p[QUERY_MAX_PARAMS];
  int n;
} query_t;

/*
 * Parses the query string s[0..len) (without the '?') into `q`: every
 * parameter is KEY=VALUE with a non-empty value, percent-decoded ('+' is a
 * space; a bad escape or a NUL byte is refused), each key one of `allowed`
 * (NULL-terminated) and given at most once. Returns 0, or with a sentence
 * naming the parameter in `msg` (`cap` bytes) IBPT_EPARSE (malformed: a bad
 * escape, an empty key or value, a key twice, a trailing '&'), IBPT_EINVAL
 * (a key not in `allowed`) or IBPT_ETOOBIG (a key, a value or the count
 * over the caps above).
 */
int query_parse_buf(const char *s, size_t len, const char *const *allowed, query_t *q, char *msg, size_t cap);

/* The decoded value of `key`, or NULL. */
const char *query_find(const query_t *q, const char *key);

/* A decimal integer as the whole string, in [lo, hi]: an optional '-'
 * (only where lo < 0), digits without leading zeros; no '+', space, hex,
 * octal, "-0" or wrap-around. 0, IBPT_EPARSE (not such a number) or
 * IBPT_EINVAL (outside [lo, hi] or int64_t); `*out` untouched on error. */
int parse_int(const char *s, int64_t lo, int64_t hi, int64_t *out);

/* A decimal number as the whole string, in [lo, hi]:
 * [-]DIGITS[.DIGITS][e[-+]DIGITS] (what %g prints), at most 32 digits per
 * part and 3 in the exponent; no hex, inf, nan, leading '+' or space. 0,
 * IBPT_EPARSE (not such a number) or IBPT_EINVAL (outside [lo, hi]);
 * `*out` untouched on error. */
int parse_decimal(const char *s, double lo, double hi, double *out);

/* "A:B" with both decimal integers (parse_int) in [lo, hi]. 0, IBPT_EPARSE
 * or IBPT_EINVAL (as parse_int's). */
int parse_ratio(const char *s, int64_t lo, int64_t hi, uint32_t out[2]);

/* Whether an If-None-Match value v[0..len) (a comma-separated list of
 * entity tags, weak "W/" ones compared as strong) lists `etag` or is "*".
 * Reads only v[0..len). */
int query_etag_listed(const char *v, size_t len, const char *etag);

/* A comma-separated list, each item one of names[0..n) (n <= 32): sets
 * *mask to the bits of the items given and returns 0, or IBPT_EINVAL with
 * the first unknown or empty item copied to `bad` (`cap` bytes, cut). */
int query_name_list(const char *s, const char *const *names, int n, unsigned *mask, char *bad, size_t cap);

#endif
