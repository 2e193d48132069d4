/*
 * A strict parser of HTTP/1.x request heads (include/ibpt/httphead.h):
 * enough for a health probe and a Prometheus scrape, and nothing more.
 */
#include "ibpt/httphead.h"

#include <string.h>

#include "ibpt/base.h"

/* The end of the line starting at `i` (the index of its LF), or -1 when
 * it has not arrived. */
static long line_end(const char *buf, size_t len, size_t i) {
  const char *lf = memchr(buf + i, '\n', len - i);
  return lf ? (long)(lf - buf) : -1;
}

static int is_tchar(unsigned char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || (c && strchr("!#$%&'*+-.^_`|~", c));
}

static int parse_request_line(const char *s, size_t n, ibpt_httphead_t *out) {
  size_t i = 0, m = 0;
  while (i < n && s[i] >= 'A' && s[i] <= 'Z') i++;
  m = i;
  if (m == 0 || m >= sizeof(out->method) || i >= n || s[i] != ' ') return IBPT_EPARSE;
  memcpy(out->method, s, m);
  out->method[m] = '\0';
  size_t t = ++i;
  while (i < n && s[i] != ' ') {
    unsigned char c = (unsigned char)s[i];
    if (c < 0x21 || c == 0x7f) return IBPT_EPARSE;
    i++;
  }
  if (i == t || s[t] != '/' || i >= n) return IBPT_EPARSE;
  size_t p = t;
  while (p < i && s[p] != '?') p++;
  if (p - t >= sizeof(out->path)) return IBPT_EPARSE;
  memcpy(out->path, s + t, p - t);
  out->path[p - t] = '\0';
  i++;
  if (n - i != 8 || memcmp(s + i, "HTTP/1.", 7) != 0 || (s[i + 7] != '0' && s[i + 7] != '1')) return IBPT_EPARSE;
  out->minor = s[i + 7] - '0';
  return 0;
}

static int parse_header_line(const char *s, size_t n) {
  size_t i = 0;
  while (i < n && is_tchar((unsigned char)s[i])) i++;
  if (i == 0 || i >= n || s[i] != ':') return IBPT_EPARSE;
  for (i++; i < n; i++) {
    unsigned char c = (unsigned char)s[i];
    if ((c < 0x20 && c != '\t') || c == 0x7f) return IBPT_EPARSE;
  }
  return 0;
}

int ibpt_httphead_parse(const char *buf, size_t len, ibpt_httphead_t *out) {
  memset(out, 0, sizeof(*out));
  size_t i = 0;
  for (int first = 1;; first = 0) {
    long e = line_end(buf, len, i);
    if (e < 0) return len - i > IBPT_HTTPHEAD_MAX ? IBPT_EPARSE : 0;
    size_t n = (size_t)e - i;
    if (n && buf[i + n - 1] == '\r') n--;
    if (first) {
      if (parse_request_line(buf + i, n, out) != 0) return IBPT_EPARSE;
    } else if (n == 0) {
      return (int)((size_t)e + 1);
    } else if (parse_header_line(buf + i, n) != 0) {
      return IBPT_EPARSE;
    }
    i = (size_t)e + 1;
    if (i > IBPT_HTTPHEAD_MAX) return IBPT_EPARSE;
  }
}
