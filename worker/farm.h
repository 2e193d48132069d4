/*
 * Private to ibpt-worker: the farm worker engine (farm.c).
 */
#ifndef IBPT_FARM_WORKER_H
#define IBPT_FARM_WORKER_H

#include "ibpt/device.h"
#include "ibpt/protocol.h"

typedef struct {
  const char *connect; /* daemon worker port, HOST:PORT (numeric host) */
  const char *name;    /* this worker's name in the farm */
  const char *token;   /* worker token, or NULL */
  int fail_device;     /* test hook: this OpenCL index fails every launch; -1 none */
  int fail_count;      /* with fail_device: only its first N launches fail (0: all) */
  const char *tls_ca;  /* CA file: connect with TLS and verify the daemon; NULL: plain TCP */
  const char *metrics; /* --metrics HOST:PORT: /healthz and /metrics there; NULL: none */
  uint32_t num_tags;   /* --tag: sent in HELLO */
  char tags[IBPT_WIRE_MAX_TAGS][IBPT_WIRE_TAG_MAX];
} farm_options_t;

/* Exit code when the daemon refuses this worker before welcoming it (a
 * wrong or missing token, another protocol version), or refuses its token
 * after a reconnect (removed from the daemon's file): retrying cannot help. */
#define FARM_EXIT_REFUSED 3

/*
 * Serves the daemon with the given open devices (`indices` are their
 * OpenCL indices) until SIGTERM or SIGINT, reconnecting when the daemon
 * goes away. The devices stay the caller's. Returns the exit code: 0, or
 * FARM_EXIT_REFUSED.
 */
int farm_worker_run(const farm_options_t *opt, ibpt_device_t **devs, const int *indices, int ndev);

#endif
