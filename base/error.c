#include "ibpt/base.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

const char *ibpt_strerror(int err) {
  switch (err) {
  case 0:
    return "success";
#define IBPT_ERRNO_CASE(name, msg) \
  case IBPT_E##name:               \
    return msg;
    IBPT_ERRNO_MAP(IBPT_ERRNO_CASE)
#undef IBPT_ERRNO_CASE
  default:
    return "unknown error";
  }
}

int ibpt_diag_set(ibpt_diag_t *diag, int err, const char *fmt, ...) {
  if (diag != NULL) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(diag->msg, sizeof(diag->msg), fmt, ap);
    va_end(ap);
  }
  return err;
}

int ibpt_err_from_errno(int e) {
  if (e == ENOSPC || e == EDQUOT || e == EFBIG) return IBPT_ENOSPC;
  if (e == ENOMEM) return IBPT_ENOMEM;
  return IBPT_EIO;
}

const char *ibpt_technique_name(int t) {
  static const char *const names[] = {
#define IBPT_TECHNIQUE_STR(name, str) str,
      IBPT_TECHNIQUE_MAP(IBPT_TECHNIQUE_STR)
#undef IBPT_TECHNIQUE_STR
  };
  return t >= 0 && t < IBPT_TECHNIQUE_COUNT ? names[t] : "?";
}

int ibpt_technique_parse(const char *s, ibpt_technique_t *out) {
  for (int t = 0; s != NULL && t < IBPT_TECHNIQUE_COUNT; t++)
    if (strcmp(s, ibpt_technique_name(t)) == 0) {
      *out = (ibpt_technique_t)t;
      return 0;
    }
  return IBPT_EINVAL;
}
