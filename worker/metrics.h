/*
 * Private to ibpt-worker: the /healthz and /metrics listener (metrics.c).
 */
#ifndef IBPT_WORKER_METRICS_H
#define IBPT_WORKER_METRICS_H

#include <stddef.h>
#include <uv.h>

#include "ibpt/base.h"

typedef struct worker_http worker_http_t;

/* Writes the answer to GET /metrics (`metrics` 1) or GET /healthz (0)
 * into buf (`cap` bytes) and returns its length; may set *status (200 by
 * default, 503 for an unhealthy worker). Runs on the loop. */
typedef size_t (*worker_http_fn)(void *user, int metrics, int *status, char *buf, size_t cap);

/*
 * Listens on `addr` (numeric HOST:PORT; port 0 picks one) on `loop`,
 * answering with `fn`. Returns 0 with *out (closed by worker_http_close),
 * or an error with the reason.
 */
int worker_http_start(uv_loop_t *loop, const char *addr, worker_http_fn fn, void *user, worker_http_t **out,
                      ibpt_diag_t *diag);
/* The address it listens on, HOST:PORT with the chosen port. */
const char *worker_http_address(const worker_http_t *h);
/* Closes the listener and its connections (freed in their close callbacks). */
void worker_http_close(worker_http_t *h);

#endif
