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
#include "ibpt/opts.h"
#include "ibpt/protocol.h"

#define MAX_DEVICES 64

enum { O_CONNECT, O_DEVICES, O_NAME, O_TLS_CA, O_TOKEN_FILE, O_TAG, O_METRICS, O_LOG_FORMAT, O_LOG_LEVEL, O_COUNT };

/* ibpt-worker's options; --help is written from this table. */
static const ibpt_opt_t worker_opts[O_COUNT] = {
    [O_CONNECT] = {"--connect", NULL, "HOST:PORT", "the daemon's worker port, e.g. 127.0.0.1:7071"},
    [O_DEVICES] = {"--devices", NULL, "all|LIST", "OpenCL devices to use (indices from ibpt-render\n"
                                                 "--list-devices; default all)"},
    [O_NAME] = {"--name", NULL, "NAME", "name shown in the farm status (default the host name)"},
    [O_TLS_CA] = {"--tls-ca", NULL, "FILE", "CA certificate (PEM): connect with TLS and verify the\n"
                                           "daemon (default $IBPT_TLS_CA)"},
    [O_TOKEN_FILE] = {"--token-file", NULL, "FILE", "file holding the worker token (default $IBPT_WORKER_TOKEN,\n"
                                                   "else the worker.token a local daemon left in $IBPT_DATA,\n"
                                                   "./ibpt-data or /var/lib/ibpt)"},
    [O_TAG] = {"--tag", NULL, "TAGS", "tags of this worker, e.g. gpu,a100 (at most 16 names of 1\n"
                                     "to 31 of a-z 0-9 _ . -); a job submitted with require=TAGS\n"
                                     "runs only on workers having them all"},
    [O_METRICS] = {"--metrics", NULL, "[HOST:]PORT", "GET /healthz and GET /metrics (Prometheus; off unless\n"
                                                    "given; a numeric host, 127.0.0.1 without one; port 0\n"
                                                    "picks one)"},
    [O_LOG_FORMAT] = {"--log-format", NULL, "text|json", "log lines on stderr (default text)"},
    [O_LOG_LEVEL] = {"--log-level", NULL, "L", "lowest level logged: error, warn, info (default) or debug"},
};

static void usage(FILE *f) {
  ibpt_opts_help(f, "ibpt-worker --connect HOST:PORT [--devices all|LIST] [--name NAME] [--token-file FILE] [options]",
                 worker_opts, O_COUNT, "Exits 3 when the daemon refuses this worker (its token, its protocol version).\n");
}

int main(int argc, char **argv) {
  ibpt_opts_t o;
  int prc = ibpt_opts_main("ibpt-worker", worker_opts, O_COUNT, 0, argc, argv, usage, &o);
  if (prc >= 0) return prc;
  const char *connect = o.value[O_CONNECT], *devices = o.value[O_DEVICES] ? o.value[O_DEVICES] : "all";
  const char *name = o.value[O_NAME], *token_file = o.value[O_TOKEN_FILE];
  const char *tls_ca = o.value[O_TLS_CA] ? o.value[O_TLS_CA] : getenv("IBPT_TLS_CA");
  const char *tags = o.value[O_TAG], *metrics = o.value[O_METRICS], *log_format = o.value[O_LOG_FORMAT];
  const char *log_level = o.value[O_LOG_LEVEL];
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
