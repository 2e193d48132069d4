/*
 * The one cookie the daemon reads: the event stream's token, for browsers
 * whose EventSource cannot send an Authorization header.
 */
#include "cookie.h"

#include <string.h>

int cookie_find(const char *s, size_t len, const char *name, char *out, size_t cap) {
  size_t nlen = strlen(name);
  if (cap == 0) return IBPT_EINVAL;
  if (len > COOKIE_HEADER_MAX) return IBPT_ETOOBIG;
  size_t i = 0;
  while (i < len) {
    while (i < len && (s[i] == ' ' || s[i] == '\t' || s[i] == ';')) i++;
    size_t start = i;
    while (i < len && s[i] != ';') i++;
    /* s[start..i) is one "key=value" pair. */
    size_t plen = i - start;
    if (plen > nlen && !memcmp(s + start, name, nlen) && s[start + nlen] == '=') {
      const char *v = s + start + nlen + 1;
      size_t vlen = plen - nlen - 1;
      while (vlen > 0 && (v[vlen - 1] == ' ' || v[vlen - 1] == '\t')) vlen--;
      if (vlen >= 2 && v[0] == '"' && v[vlen - 1] == '"') {
        v++;
        vlen -= 2;
      }
      if (vlen == 0) return IBPT_EPARSE;
      if (vlen >= cap) return IBPT_ETOOBIG;
      for (size_t k = 0; k < vlen; k++)
        if ((unsigned char)v[k] < 0x21 || (unsigned char)v[k] > 0x7e || v[k] == '"' || v[k] == '\\')
          return IBPT_EPARSE;
      memcpy(out, v, vlen);
      out[vlen] = '\0';
      return (int)vlen;
    }
  }
  return IBPT_ENOTFOUND;
}
