/*
 * The head of an HTTP/1.x request, for the worker's tiny /healthz and
 * /metrics listener (base/httphead.c). Pure: a buffer in, a result out.
 */
#ifndef IBPT_HTTPHEAD_H
#define IBPT_HTTPHEAD_H

#include <stddef.h>

/* A head larger than this is refused (a probe's GET is a few hundred
 * bytes; nothing else is served). */
#define IBPT_HTTPHEAD_MAX 4096
#define IBPT_HTTPHEAD_PATH_MAX 256 /* bytes of the path with its NUL */

typedef struct {
  char method[16];                  /* e.g. "GET" */
  char path[IBPT_HTTPHEAD_PATH_MAX]; /* the target up to '?' */
  int minor;                        /* HTTP/1.minor */
} ibpt_httphead_t;

/*
 * Parses buf[0..len) (no NUL needed, never read past len): a request line
 * "METHOD SP /target SP HTTP/1.x" and header lines "Name: value", each
 * ending in CRLF (or LF), up to the empty line. Returns the bytes of the
 * head when it is complete, 0 when more bytes are needed (the caller
 * refuses a head that reaches IBPT_HTTPHEAD_MAX without ending), or
 * IBPT_EPARSE when it is malformed: a method other than 1..15 capital
 * letters, a target not starting with '/', longer than the path cap or
 * with control characters, another version, a header line without a
 * name and ':' or with control characters.
 */
int ibpt_httphead_parse(const char *buf, size_t len, ibpt_httphead_t *out);

#endif
