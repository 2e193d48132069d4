/*
 * UTF-8 checks for text that is echoed in JSON: cJSON copies bytes as
 * they are, so invalid sequences would make its output invalid JSON.
 */
#include "ibpt/base.h"

/* Length of the valid sequence at s[0..n), or 0 (RFC 3629: no overlong
 * forms, no surrogates, nothing past U+10FFFF). */
static size_t seq_len(const unsigned char *s, size_t n) {
  unsigned c = s[0];
  if (c < 0x80) return 1;
  size_t len;
  unsigned lo = 0x80, hi = 0xBF;
  if (c >= 0xC2 && c <= 0xDF) len = 2;
  else if (c == 0xE0) len = 3, lo = 0xA0;
  else if (c == 0xED) len = 3, hi = 0x9F;
  else if (c >= 0xE1 && c <= 0xEF) len = 3;
  else if (c == 0xF0) len = 4, lo = 0x90;
  else if (c >= 0xF1 && c <= 0xF3) len = 4;
  else if (c == 0xF4) len = 4, hi = 0x8F;
  else return 0;
  if (n < len) return 0;
  if (s[1] < lo || s[1] > hi) return 0;
  for (size_t i = 2; i < len; i++)
    if (s[i] < 0x80 || s[i] > 0xBF) return 0;
  return len;
}

int ibpt_utf8_valid(const char *s, size_t n) {
  const unsigned char *p = (const unsigned char *)s;
  for (size_t i = 0; i < n;) {
    size_t k = seq_len(p + i, n - i);
    if (k == 0) return 0;
    i += k;
  }
  return 1;
}

int ibpt_text_name_ok(const char *s, size_t n) {
  for (size_t i = 0; i < n; i++) {
    unsigned char c = (unsigned char)s[i];
    if (c < 0x20 || c == 0x7f) return 0;
    /* C1 controls (U+0080..U+009F) are 0xC2 0x80..0x9F in UTF-8. */
    if (c == 0xC2 && i + 1 < n && (unsigned char)s[i + 1] <= 0x9F) return 0;
  }
  return ibpt_utf8_valid(s, n);
}

size_t ibpt_utf8_sanitize(const char *in, char *out, size_t cap) {
  const unsigned char *p = (const unsigned char *)in;
  size_t o = 0, n = 0;
  while (p[n]) n++;
  if (cap == 0) return 0;
  for (size_t i = 0; i < n && o + 1 < cap;) {
    size_t k = seq_len(p + i, n - i);
    if (k == 0) {
      out[o++] = '?';
      i++;
      continue;
    }
    if (o + k >= cap) break;
    for (size_t j = 0; j < k; j++) out[o++] = (char)p[i + j];
    i += k;
  }
  out[o] = '\0';
  return o;
}
