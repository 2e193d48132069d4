/*
 * ibpt-worker: runs the farm's passes on this machine's OpenCL devices.
 * usage: ibpt-worker --connect HOST:PORT [--devices all|LIST] [--name NAME] [--token-file FILE]
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "farm.h"
#include "ibpt/log.h"
#include "ibpt/protocol.h"

#define MAX_DEVICES 64

static void usage(FILE *f) {
  fprintf(f, "usage: ibpt-worker --connect HOST:PORT [--devices all|LIST] [--name NAME] [--token-file FILE] [--tls-ca FILE]\n"
             "  --connect  the daemon's worker port, e.g. 127.0.0.1:7071\n"
             "  --devices  OpenCL devices to use (indices from ibpt-render --list-devices; default all)\n"
             "  --name     name shown in the farm status (default the host name)\n"
             "  --tls-ca   CA certificate (PEM): connect with TLS and verify the daemon (default $IBPT_TLS_CA)\n"
             "  --token-file  file holding the worker token (default $IBPT_WORKER_TOKEN, else the\n"
             "             worker.token a local daemon left in $IBPT_DATA, ./ibpt-data or /var/lib/ibpt)\n"
             "  --tag      tags of this worker, e.g. gpu,a100 (at most 16 names of 1 to 31 of a-z 0-9 _ . -);\n"
             "             a job submitted with require=TAGS runs only on workers having them all\n"
             "  --metrics  [HOST:]PORT for GET /healthz and GET /metrics (Prometheus; off unless given;\n"
             "             a numeric host, 127.0.0.1 without one; port 0 picks one)\n"
             "  --log-format text|json  log lines on stderr (default text)\n"
             "  --log-level error|warn|info|debug  lowest level logged (default info)\n"
             "Exits 3 when the daemon refuses this worker (its token, its protocol version).\n");
}

int main(int argc, char **argv) {
  const char *connect = NULL, *devices = "all", *name = NULL, *token_file = NULL, *tls_ca = getenv("IBPT_TLS_CA");
  const char *tags = NULL, *metrics = NULL, *log_format = NULL, *log_level = NULL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
      usage(stdout);
      return 0;
    }
    if (i + 1 >= argc) {
      fprintf(stderr, "ibpt-worker: %s needs a value (see --help)\n", argv[i]);
      return 2;
    }
    if (!strcmp(argv[i], "--connect"))
      connect = argv[++i];
    else if (!strcmp(argv[i], "--devices"))
      devices = argv[++i];
    else if (!strcmp(argv[i], "--name"))
      name = argv[++i];
    else if (!strcmp(argv[i], "--token-file"))
      token_file = argv[++i];
    else if (!strcmp(argv[i], "--tls-ca"))
      tls_ca = argv[++i];
    else if (!strcmp(argv[i], "--tag"))
      tags = argv[++i];
    else if (!strcmp(argv[i], "--metrics"))
      metrics = argv[++i];
    else if (!strcmp(argv[i], "--log-format"))
      log_format = argv[++i];
    else if (!strcmp(argv[i], "--log-level"))
      log_level = argv[++i];
    else {
      fprintf(stderr, "ibpt-worker: unknown option %s (see --help)\n", argv[i]);
      return 2;
    }
  }
  if (!connect) {
    usage(stderr);
    return 2;
  }
  if (ibpt_log_setup("ibpt-worker", log_format, log_level) != 0) {
    fprintf(stderr, "ibpt-worker: --log-format must be text or json, --log-level error, warn, info or debug\n");
    return 2;
  }
  static farm_options_t opt;
  if (tags) {
    ibpt_diag_t tdiag = {{0}};
    if (ibpt_tags_parse(tags, strlen(tags), opt.tags, &opt.num_tags, &tdiag) != 0) {
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: --tag: %s\n", tdiag.msg);
      return 2;
    }
  }
  char host[256];
  if (!name) {
    if (gethostname(host, sizeof(host)) != 0) snprintf(host, sizeof(host), "worker");
    host[sizeof(host) - 1] = '\0';
    name = host;
  }
  ibpt_device_info_t *infos;
  int n = 0;
  ibpt_diag_t diag = {{0}};
  if (ibpt_device_list(&infos, &n, &diag) != 0 || n == 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: no OpenCL device found%s%s\n",
                  diag.msg[0] ? ": " : "", diag.msg);
    return 1;
  }
  free(infos);
  int want[MAX_DEVICES], nwant = 0;
  if (!strcmp(devices, "all")) {
    for (int i = 0; i < n && i < MAX_DEVICES; i++) want[nwant++] = i;
  } else {
    char buf[256];
    snprintf(buf, sizeof(buf), "%s", devices);
    for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ",")) {
      char *end;
      errno = 0;
      long v = strtol(tok, &end, 10);
      if (errno || *end || v < 0 || v >= n || nwant == MAX_DEVICES) {
        ibpt_log_line(IBPT_LOG_ERROR, NULL,
                      "ibpt-worker: --devices: no device %s (this machine has 0..%d)\n", tok,
                      n - 1);
        return 2;
      }
      want[nwant++] = (int)v;
    }
  }
  /* The token first: a refusal leaves nothing open. */
  static char token[IBPT_TOKEN_FILE_MAX + 1];
  char dir[512];
  const char *env = getenv("IBPT_WORKER_TOKEN");
  if (token_file) {
    if (ibpt_token_read(token_file, token, sizeof(token)) != 0) {
      ibpt_log_line(IBPT_LOG_ERROR, NULL,
                    "ibpt-worker: --token-file: cannot read a token from %s\n", token_file);
      return 2;
    }
  } else if (env && *env) {
    snprintf(token, sizeof(token), "%s", env);
  } else if (ibpt_token_find_dir("worker.token", token, sizeof(token), dir, sizeof(dir)) != 0) {
    ibpt_log_line(IBPT_LOG_WARN, NULL,
                  "ibpt-worker: no worker token (give --token-file or IBPT_WORKER_TOKEN)\n");
  } else {
    /* A found token goes only to the daemon that left it. */
    char path[600], line[1100] = "", host[300], why[600];
    snprintf(path, sizeof(path), "%s/%s", dir, IBPT_DAEMON_ADDR_FILE);
    FILE *f = fopen(path, "r");
    if (f) {
      if (!fgets(line, sizeof(line), f)) line[0] = '\0';
      fclose(f);
    }
    const char *colon = strrchr(connect, ':');
    snprintf(host, sizeof(host), "%.*s", colon ? (int)(colon - connect) : 0, connect);
    if (!colon || !ibpt_token_owner_ok(f ? line : NULL, "workers", tls_ca && *tls_ca, host, colon + 1, why,
                                       sizeof(why))) {
      ibpt_log_line(
          IBPT_LOG_ERROR, NULL,
          "ibpt-worker: not sending the worker token found in %s to %s: %s; give --token-file or "
          "IBPT_WORKER_TOKEN\n",
          dir, connect, why);
      return 2;
    }
  }
  ibpt_device_t *devs[MAX_DEVICES];
  int idx[MAX_DEVICES], nopen = 0;
  for (int i = 0; i < nwant; i++) {
    if (ibpt_device_open(want[i], &devs[nopen], &diag) != 0) {
      ibpt_log_line(IBPT_LOG_WARN, NULL, "ibpt-worker: device %d: %s (left out)\n", want[i],
                    diag.msg);
      continue;
    }
    ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-worker: device %d: %s\n", want[i],
                  ibpt_device_info(devs[nopen])->name);
    idx[nopen++] = want[i];
  }
  if (nopen == 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: no device could be opened\n");
    return 1;
  }
  /* Test hook: IBPT_FAULT_DEVICE=N makes device N fail every launch, as a
   * device that lost its context would; with IBPT_FAULT_COUNT=K only its
   * first K launches fail (a transient fault). */
  const char *fault = getenv("IBPT_FAULT_DEVICE"), *fault_count = getenv("IBPT_FAULT_COUNT");
  opt.connect = connect;
  opt.name = name;
  opt.token = token;
  opt.fail_device = fault && *fault ? atoi(fault) : -1;
  opt.fail_count = fault_count && *fault_count ? atoi(fault_count) : 0;
  opt.tls_ca = tls_ca && *tls_ca ? tls_ca : NULL;
  opt.metrics = metrics;
  int rc = farm_worker_run(&opt, devs, idx, nopen);
  for (int i = 0; i < nopen; i++) ibpt_device_close(devs[i]);
  return rc;
}
