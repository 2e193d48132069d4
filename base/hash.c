/*
 * The one digest type (ibpt_sha256_t, ibpt/base.h) and its text form: 64
 * lowercase hex digits, as the wire protocol, the job table, the auth file
 * and the logs write it. Computing a digest needs libcrypto and lives with
 * the wire format (ibpt_sha256, protocol/wire.c).
 */
#include <string.h>

#include "ibpt/base.h"

void ibpt_sha256_to_hex(const ibpt_sha256_t *h, char out[IBPT_SHA256_HEX_LEN]) {
  static const char hex[] = "0123456789abcdef";
  for (int i = 0; i < IBPT_SHA256_LEN; i++) {
    out[2 * i] = hex[h->b[i] >> 4];
    out[2 * i + 1] = hex[h->b[i] & 15];
  }
  out[2 * IBPT_SHA256_LEN] = '\0';
}

static int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

int ibpt_sha256_from_hex(const char *s, ibpt_sha256_t *out) {
  if (s == NULL) return IBPT_EINVAL;
  ibpt_sha256_t h;
  for (int i = 0; i < IBPT_SHA256_LEN; i++) {
    int hi = hexval(s[2 * i]);
    int lo = hi < 0 ? -1 : hexval(s[2 * i + 1]); /* never reads past a NUL */
    if (lo < 0) return IBPT_EINVAL;
    h.b[i] = (uint8_t)(hi << 4 | lo);
  }
  if (s[2 * IBPT_SHA256_LEN] != '\0') return IBPT_EINVAL;
  if (out) *out = h;
  return 0;
}

int ibpt_sha256_hex_valid(const char *s) { return ibpt_sha256_from_hex(s, NULL) == 0; }

int ibpt_sha256_equal(const ibpt_sha256_t *a, const ibpt_sha256_t *b) {
  unsigned d = 0;
  for (int i = 0; i < IBPT_SHA256_LEN; i++) d |= (unsigned)(a->b[i] ^ b->b[i]);
  return d == 0;
}
