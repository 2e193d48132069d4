/*
 * The error model (ibpt/base.h): the one table of codes, their names,
 * messages and HTTP statuses, errno pass-through; and the technique names.
 */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE /* strerrordesc_np: the untranslated, thread-safe description */
#endif
#include "ibpt/base.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define IBPT_ERR_INDEX(err) ((err) - IBPT_ERRNO_BASE_ - 1)
#define IBPT_ERR_COUNT (IBPT_ERRNO_END_ - IBPT_ERRNO_BASE_ - 1)

static const struct {
  const char *name, *msg;
  int http;
} g_errors[] = {
#define IBPT_ERRNO_ROW(name, msg, http) {#name, msg, http},
    IBPT_ERRNO_MAP(IBPT_ERRNO_ROW)
#undef IBPT_ERRNO_ROW
};
_Static_assert(sizeof(g_errors) / sizeof(g_errors[0]) == IBPT_ERR_COUNT, "one row per code");

static int is_table_code(int err) { return err > IBPT_ERRNO_BASE_ && err < IBPT_ERRNO_END_; }

int ibpt_err_errno(int err) { return err < 0 && err >= -IBPT_ERR_SYS_MAX ? -err : 0; }

const char *ibpt_strerror(int err) {
  if (err == 0) return "success";
  if (is_table_code(err)) return g_errors[IBPT_ERR_INDEX(err)].msg;
  int e = ibpt_err_errno(err);
  if (e != 0) {
#if defined(__GLIBC__) && (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 32))
    const char *d = strerrordesc_np(e);
#else
    const char *d = strerror(e);
#endif
    return d ? d : "unknown system error";
  }
  return "unknown error";
}

const char *ibpt_err_name(int err) {
  if (err == 0) return "OK";
  if (is_table_code(err)) return g_errors[IBPT_ERR_INDEX(err)].name;
  return ibpt_err_errno(err) ? "ERRNO" : "UNKNOWN";
}

int ibpt_err_class(int err) {
  int e = ibpt_err_errno(err);
  if (e == 0) return err;
  if (e == ENOSPC || e == EDQUOT || e == EFBIG) return IBPT_ENOSPC;
  if (e == ENOMEM) return IBPT_ENOMEM;
  return IBPT_EIO;
}

int ibpt_err_http_status(int err) {
  if (err == 0) return 200;
  err = ibpt_err_class(err);
  return is_table_code(err) ? g_errors[IBPT_ERR_INDEX(err)].http : 500;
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

int ibpt_err_from_errno(int e) { return e > 0 && e <= IBPT_ERR_SYS_MAX ? -e : IBPT_EIO; }

int ibpt_diag_errno(ibpt_diag_t *diag, int e, const char *fmt, ...) {
  int err = ibpt_err_from_errno(e);
  if (diag != NULL) {
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(diag->msg, sizeof(diag->msg), fmt, ap);
    va_end(ap);
    size_t at = n < 0 ? 0 : (size_t)n < sizeof(diag->msg) ? (size_t)n : sizeof(diag->msg) - 1;
    snprintf(diag->msg + at, sizeof(diag->msg) - at, ": %s (errno %d)", ibpt_strerror(err), e);
  }
  return err;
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
