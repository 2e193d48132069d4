#include "ibpt/base.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>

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
