/*
 * Error codes shared by every part: functions return 0 or one of the
 * negative IBPT_E* codes below; ibpt_strerror() names them. Where a failure
 * needs more than a code (a JSON path, a file name, a driver log) the
 * function also fills an ibpt_diag_t with a sentence a user can act on.
 */
#ifndef IBPT_ERROR_H
#define IBPT_ERROR_H

#include <stddef.h>

#define IBPT_ERRNO_MAP(XX)                                        \
  XX(NOMEM, "out of memory")                                      \
  XX(INVAL, "invalid argument")                                   \
  XX(IO, "input/output error")                                    \
  XX(TOOBIG, "input exceeds a size cap")                          \
  XX(PARSE, "malformed input")                                    \
  XX(SCENE, "invalid scene")                                      \
  XX(FORMAT, "unsupported or corrupt binary format")              \
  XX(CL, "OpenCL error")                                          \
  XX(NODEV, "no usable OpenCL device")                            \
  XX(BUILD, "OpenCL program build failed")                        \
  XX(IMAGE, "image file error")                                   \
  XX(INTR, "interrupted")

typedef enum {
  IBPT_OK = 0,
#define IBPT_ERRNO_ENUM(name, msg) IBPT_E##name,
  IBPT_ERRNO_BASE_ = -1000,
  IBPT_ERRNO_MAP(IBPT_ERRNO_ENUM)
#undef IBPT_ERRNO_ENUM
  IBPT_ERRNO_END_
} ibpt_errno_t;

/* Returns a static string naming `err` (0 or a negative IBPT_E* code). */
const char *ibpt_strerror(int err);

/* A human-readable reason for a failure; always NUL-terminated. */
typedef struct {
  char msg[512];
} ibpt_diag_t;

/*
 * Formats a reason into `diag` (which may be NULL) and returns `err`, so
 * that callers can write `return ibpt_diag_set(d, IBPT_ESCENE, "...")`.
 */
int ibpt_diag_set(ibpt_diag_t *diag, int err, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* One buffer type, layout-compatible with uv_buf_t; passed by value. */
typedef struct {
  char *base;
  size_t len;
} ibpt_buf_t;

#endif
