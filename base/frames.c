/*
 * Frame ranges and per-frame file names, shared by ibpt-render, the client
 * and the daemon (docs/scene-format.md, "Animation").
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/base.h"

/* One signed decimal integer in [-IBPT_FRAMES_ABS_MAX, IBPT_FRAMES_ABS_MAX],
 * written as it prints (no '+', spaces or leading zeros): 0 or IBPT_EINVAL. */
static int frame_number(const char *s, size_t n, int32_t *out) {
  char buf[16];
  if (n == 0 || n >= sizeof(buf)) return IBPT_EINVAL;
  memcpy(buf, s, n);
  buf[n] = '\0';
  for (size_t i = buf[0] == '-' ? 1 : 0; i < n; i++)
    if (buf[i] < '0' || buf[i] > '9') return IBPT_EINVAL;
  const char *digits = buf[0] == '-' ? buf + 1 : buf;
  if (digits[0] == '\0') return IBPT_EINVAL;
  /* Strict, like the daemon's integers: no leading zeros, no "-0". */
  if (digits[0] == '0' && (digits[1] != '\0' || digits != buf)) return IBPT_EINVAL;
  char *end;
  errno = 0;
  long v = strtol(buf, &end, 10);
  if (errno || *end || v < -IBPT_FRAMES_ABS_MAX || v > IBPT_FRAMES_ABS_MAX) return IBPT_EINVAL;
  *out = (int32_t)v;
  return 0;
}

int ibpt_frames_parse(const char *s, int32_t *first, int32_t *last) {
  if (s == NULL) return IBPT_EINVAL;
  const char *dots = strstr(s, "..");
  int32_t a, b;
  if (dots == NULL) {
    if (frame_number(s, strlen(s), &a) != 0) return IBPT_EINVAL;
    b = a;
  } else if (frame_number(s, (size_t)(dots - s), &a) != 0 || frame_number(dots + 2, strlen(dots + 2), &b) != 0) {
    return IBPT_EINVAL;
  }
  if (b < a) return IBPT_EINVAL;
  *first = a;
  *last = b;
  return 0;
}

int ibpt_frame_path(const char *pattern, int32_t frame, char *out, size_t cap) {
  const char *h = strchr(pattern, '#');
  if (h == NULL) return IBPT_EINVAL;
  size_t width = strspn(h, "#");
  if (strchr(h + width, '#') != NULL || width > 9) return IBPT_EINVAL;
  int n = snprintf(out, cap, "%.*s%s%0*ld%s", (int)(h - pattern), pattern, frame < 0 ? "-" : "", (int)width,
                   frame < 0 ? -(long)frame : (long)frame, h + width);
  if (n < 0 || (size_t)n >= cap) return IBPT_ETOOBIG;
  return 0;
}
