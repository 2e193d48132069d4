/*
 * ibpt-daemon: the coordinator. Takes render jobs over HTTP, hands their
 * PT and LT passes to workers' devices, merges the results and writes the
 * EXR. usage: ibpt-daemon [--http HOST:PORT] [--workers HOST:PORT] [--data DIR]
 */
#include <malloc.h>
#include <signal.h>
#include <stdio.h>
#include <unistd.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ibpt/log.h"
#include "ibpt/opts.h"
#include "ibpt/protocol.h"
#include "internal.h"


/* Splits "HOST:PORT" into `host` (`cap` bytes) and `*port`; 0, or
 * IBPT_EINVAL for no colon, an empty or too long host, or a port that is
 * not a number in 0..65535. */
static int split_addr(const char *arg, char *host, size_t cap, int *port) {
  const char *colon = strrchr(arg, ':');
  if (!colon || colon == arg || (size_t)(colon - arg) >= cap) return IBPT_EINVAL;
  memcpy(host, arg, (size_t)(colon - arg));
  host[colon - arg] = '\0';
  char *end;
  long p = strtol(colon + 1, &end, 10);
  if (!colon[1] || *end || p < 0 || p > 65535) return IBPT_EINVAL;
  *port = (int)p;
  return 0;
}

/* Default --memory-budget: half the physical memory, or of the cgroup's
 * limit when that is lower; the other half is for what the budget does
 * not count (connection buffers, the allocator's slack, the page cache
 * that the checkpoints and images go through). */
static uint64_t default_memory_budget(void) {
  long pages = sysconf(_SC_PHYS_PAGES), size = sysconf(_SC_PAGESIZE);
  uint64_t phys = pages > 0 && size > 0 ? (uint64_t)pages * (uint64_t)size : (uint64_t)4 << 30;
  FILE *f = fopen("/sys/fs/cgroup/memory.max", "r");
  if (f) {
    unsigned long long v;
    if (fscanf(f, "%llu", &v) == 1 && v > 0 && v < phys) phys = v;
    fclose(f);
  }
  return phys / 2;
}

static void on_tick(uv_timer_t *t) {
  workers_tick(t->data);
  jobinfo_tick(t->data);
  jobs_retain(t->data);
  recompile_tick(t->data);
}

/* The busy time of the iteration that ends here (wall time since the last
 * one less the time spent waiting in poll), into the histogram. */
static uint64_t thread_cpu_ns(void) {
  struct timespec ts;
  if (clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts) != 0) return 0;
  return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* An iteration this long is logged with its CPU time and the scheduler's
 * part: a quarter second of a frozen loop is something to look into. */
#define LOOP_SLOW_LOG_US 250000

static void loop_measure(daemon_t *d) {
  uint64_t t = uv_hrtime(), idle = uv_metrics_idle_time(d->loop), cpu = thread_cpu_ns();
  if (d->loop_last_ns) {
    uint64_t wall = t - d->loop_last_ns, waited = idle - d->loop_last_idle_ns;
    uint64_t busy_us = (wall > waited ? wall - waited : 0) / 1000;
    uint64_t cpu_us = (cpu - d->loop_last_cpu_ns) / 1000;
    int k = 0;
    while (k < 15 && busy_us > (1000ull << k)) k++;
    d->loop_hist[k]++;
    d->loop_iterations++;
    if (busy_us > d->loop_max_us) d->loop_max_us = busy_us;
    if (cpu_us > d->loop_max_cpu_us) d->loop_max_cpu_us = cpu_us;
    if (busy_us > LOOP_SLOW_LOG_US)
      ibpt_log_line(IBPT_LOG_WARN, NULL, "ibpt-daemon: loop iteration of %llu ms (%llu ms of CPU, scheduler %llu ms)\n",
                    (unsigned long long)(busy_us / 1000), (unsigned long long)(cpu_us / 1000),
                    (unsigned long long)(d->sched_ns / 1000000));
  }
  d->sched_ns = 0;
  d->loop_last_ns = t;
  d->loop_last_idle_ns = idle;
  d->loop_last_cpu_ns = cpu;
}

/* Once per loop iteration, after I/O: connections marked for closing are
 * closed (their assignments returned), then the scheduler runs if anything
 * changed. Nothing else frees a worker or runs the scheduler, so no send,
 * drop or merge can free what its caller still uses. */
static void on_after_io(uv_check_t *c) {
  daemon_t *d = c->data;
  loop_measure(d);
  workers_reap(d);
  if (d->dirty) {
    uint64_t t0 = uv_hrtime();
    scheduler_run(d);
    d->sched_ns += uv_hrtime() - t0; /* counted in the next iteration's log line */
  }
}

static void on_checkpoint(uv_timer_t *t) { store_checkpoint_all(t->data, 0); }

static void on_walk_close(uv_handle_t *h, void *arg) {
  (void)arg;
  if (!uv_is_closing(h)) uv_close(h, NULL);
}

static void on_signal(uv_signal_t *s, int signum) {
  daemon_t *d = s->data;
  ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-daemon: signal %d, shutting down\n", signum);
  d->shutting_down = 1;
  /* Submissions being read are dropped, not waited for. */
  import_stop_all();
  /* Write what every unfinished job has so far. */
  for (job_t *j = d->jobs; j; j = j->next)
    if (j->state == JOB_RUNNING && j->merged[0] + j->merged[1] > 0) job_write_final(d, j, NULL, NULL);
  workers_close_all(d);
  http_close(d);
  /* Every unfinished job's state, on disk before exiting; the jobs' logs
   * note what changed since the last tick (their rows are committed as
   * the loop drains). */
  store_checkpoint_all(d, 1);
  jobinfo_tick(d);
  uv_timer_stop(&d->tick);
  uv_close((uv_handle_t *)&d->tick, NULL);
  uv_close((uv_handle_t *)&d->checkpoint_timer, NULL);
  uv_close((uv_handle_t *)&d->after_io, NULL);
  uv_close((uv_handle_t *)&d->sigint, NULL);
  uv_close((uv_handle_t *)&d->sigterm, NULL);
  /* h2o's own timers keep the loop alive: stop it; main() closes what is
   * left and drains the thread pool (the final EXRs) before exiting. */
  uv_stop(d->loop);
}

enum {
  O_HTTP, O_WORKERS, O_DATA, O_CHECKPOINT, O_RATE_LIMIT, O_MAX_UPLOAD, O_MAX_JOBS, O_KEEP_FINISHED, O_KEEP_FOR,
  O_MAX_WORKERS, O_MAX_CONNECTIONS, O_IMPORT_MEMORY, O_IMPORT_CPU, O_IMPORT_TIMEOUT, O_IMPORT_JOBS, O_MEMORY_BUDGET,
  O_TLS_CERT, O_TLS_KEY, O_RESET_DB, O_AUTH, O_LOG_FORMAT, O_LOG_LEVEL, O_COUNT
};

/* ibpt-daemon's options; --help is written from this table. */
static const ibpt_opt_t daemon_opts[O_COUNT] = {
    [O_HTTP] = {"--http", NULL, "HOST:PORT", "client API (default 127.0.0.1:7070; port 0 picks one)"},
    [O_WORKERS] = {"--workers", NULL, "HOST:PORT", "worker port (default 127.0.0.1:7071; port 0 picks one)"},
    [O_DATA] = {"--data", NULL, "DIR", "data folder for jobs and images (default ./ibpt-data)"},
    [O_CHECKPOINT] = {"--checkpoint", NULL, "SECONDS", "how often unfinished jobs are checkpointed (default 10)"},
    [O_RATE_LIMIT] = {"--rate-limit", NULL, "N", "HTTP requests per second per client address (default 5000;\n0: none)"},
    [O_MAX_UPLOAD] = {"--max-upload", NULL, "BYTES", "largest job submission (default 512 MiB)"},
    [O_MAX_JOBS] = {"--max-jobs", NULL, "N", "jobs held, finished ones forgotten first (default 1024)"},
    [O_KEEP_FINISHED] = {"--keep-finished", NULL, "N", "ended jobs kept at most, the oldest forgotten with their\n"
                                                      "folders (default: no limit but --max-jobs)"},
    [O_KEEP_FOR] = {"--keep-for", NULL, "SECONDS", "an ended job is forgotten with its folder this long after\n"
                                                  "it ended (counted from the daemon's start for jobs it\n"
                                                  "loaded; default: never)"},
    [O_MAX_WORKERS] = {"--max-workers", NULL, "N", "worker connections (default 256)"},
    [O_MAX_CONNECTIONS] = {"--max-connections", NULL, "N", "HTTP connections (default 512)"},
    [O_IMPORT_MEMORY] = {"--import-memory", NULL, "MIB", "memory cap of the child that reads one submission\n"
                                                        "(default 4096)"},
    [O_IMPORT_CPU] = {"--import-cpu", NULL, "S", "its CPU-time limit (default 60)"},
    [O_IMPORT_TIMEOUT] = {"--import-timeout", NULL, "S", "its wall-clock limit (default 90)"},
    [O_IMPORT_JOBS] = {"--import-jobs", NULL, "N", "submissions read at once, more wait (default 2)"},
    [O_MEMORY_BUDGET] = {"--memory-budget", NULL, "BYTES", "memory for films, scenes and image encodes: a\n"
                                                          "submission that does not fit next to the jobs held is\n"
                                                          "refused (default half the physical memory or the\n"
                                                          "cgroup limit)"},
    [O_TLS_CERT] = {"--tls-cert", NULL, "FILE", "TLS on both ports (PEM, with --tls-key): HTTPS for\n"
                                               "clients, and workers must connect with --tls-ca"},
    [O_TLS_KEY] = {"--tls-key", NULL, "FILE", "the certificate's private key (PEM)"},
    [O_RESET_DB] = {"--reset-db", NULL, NULL, "a damaged database, or one behind the job folders, is\n"
                                             "moved aside and a new one started (the old job folders\n"
                                             "are kept, not loaded); without it such a database stops\n"
                                             "the daemon"},
    [O_AUTH] = {"--auth", NULL, "FILE", "token file (default DATA/auth.json, created with an admin\n"
                                       "and a worker token left in DATA/admin.token and\n"
                                       "DATA/worker.token)"},
    [O_LOG_FORMAT] = {"--log-format", NULL, "text|json", "log lines on stderr: text (default) or one JSON object\n"
                                                        "per line"},
    [O_LOG_LEVEL] = {"--log-level", NULL, "L", "lowest level logged: error, warn, info (default) or debug"},
};

static void usage(FILE *f) {
  ibpt_opts_help(f,
                 "ibpt-daemon [--http HOST:PORT] [--workers HOST:PORT] [--data DIR] [--auth FILE] [options]\n"
                 "       ibpt-daemon token new NAME ROLE --auth FILE   (ROLE: admin, submit, read, worker)",
                 daemon_opts, O_COUNT,
                 "SIGHUP reloads the token file (a broken one keeps the tokens in use).\n"
                 "The chosen addresses are printed on the first line of standard output.\n");
}

/* ibpt-daemon token new NAME ROLE --auth FILE: prints the token once. */
static int token_command(int argc, char **argv) {
  if (argc != 7 || strcmp(argv[2], "new") || strcmp(argv[5], "--auth")) {
    fprintf(stderr, "usage: ibpt-daemon token new NAME ROLE --auth FILE\n");
    return 2;
  }
  auth_role_t role;
  if (auth_role_parse(argv[4], &role) != 0) {
    fprintf(stderr, "ibpt-daemon: ROLE must be admin, submit, read or worker, not %s\n", argv[4]);
    return 2;
  }
  char token[65];
  ibpt_diag_t diag = {{0}};
  if (auth_add(argv[6], argv[3], role, token, &diag) != 0) {
    fprintf(stderr, "ibpt-daemon: %s\n", diag.msg);
    return 1;
  }
  printf("%s\n", token);
  fprintf(stderr, "ibpt-daemon: added %s token \"%s\" to %s (a running daemon reads it at its next start)\n",
          argv[4], argv[3], argv[6]);
  return 0;
}

int main(int argc, char **argv) {
  const char *http = "127.0.0.1:7070", *workers = "127.0.0.1:7071", *data = "ibpt-data", *auth = NULL;
  double checkpoint_s = DAEMON_CHECKPOINT_MS / 1000.0, rate_limit = DAEMON_RATE_LIMIT;
  const char *tls_cert = NULL, *tls_key = NULL, *log_format = NULL, *log_level = NULL;
  uint64_t max_upload = DAEMON_MAX_UPLOAD, memory_budget = default_memory_budget();
  uint32_t max_jobs = DAEMON_MAX_JOBS, max_workers = DAEMON_MAX_WORKERS, max_connections = DAEMON_MAX_CONNECTIONS;
  int reset_db = 0;
  uint32_t keep_finished = 0;
  double keep_for = 0;
  if (argc > 1 && !strcmp(argv[1], "token")) return token_command(argc, argv);
  /* The import child (import.c), started by the daemon itself. */
  if (argc > 1 && !strcmp(argv[1], "import")) return import_child_main(argc, argv);
  import_limits_t import_limits = {IMPORT_MEMORY_DEFAULT, IMPORT_CPU_DEFAULT, IMPORT_TIMEOUT_DEFAULT, 0, 0, 0};
  uint32_t import_jobs = IMPORT_JOBS_DEFAULT;
  ibpt_opts_t o;
  int prc = ibpt_opts_main("ibpt-daemon", daemon_opts, O_COUNT, 0, argc, argv, usage, &o);
  if (prc >= 0) return prc;
  for (int k = 0; k < O_COUNT; k++) {
    const char *v = o.value[k], *opt = daemon_opts[k].name;
    if (!v) continue;
    switch (k) {
    case O_RESET_DB: reset_db = 1; break;
    case O_HTTP: http = v; break;
    case O_WORKERS: workers = v; break;
    case O_DATA: data = v; break;
    case O_AUTH: auth = v; break;
    case O_TLS_CERT: tls_cert = v; break;
    case O_LOG_FORMAT: log_format = v; break;
    case O_LOG_LEVEL: log_level = v; break;
    case O_TLS_KEY: tls_key = v; break;
    case O_CHECKPOINT: {
      char *end;
      double sec = strtod(v, &end);
      if (*end || !(sec >= 0.1 && sec <= 86400)) {
        fprintf(stderr, "ibpt-daemon: --checkpoint must be seconds in 0.1..86400\n");
        return 2;
      }
      checkpoint_s = sec;
      break;
    }
    case O_MAX_UPLOAD:
    case O_MAX_JOBS:
    case O_MAX_WORKERS:
    case O_MAX_CONNECTIONS: {
      char *end;
      unsigned long long x = strtoull(v, &end, 10);
      int upload = k == O_MAX_UPLOAD;
      if (*end || v[0] == '-' || x < 1 || x > (upload ? (4ull << 30) : 1000000ull)) {
        fprintf(stderr, "ibpt-daemon: %s must be a positive integer%s\n", opt, upload ? " of bytes up to 4 GiB" : " up to 1000000");
        return 2;
      }
      if (upload) max_upload = x;
      else if (k == O_MAX_JOBS) max_jobs = (uint32_t)x;
      else if (k == O_MAX_WORKERS) max_workers = (uint32_t)x;
      else max_connections = (uint32_t)x;
      break;
    }
    case O_KEEP_FINISHED: {
      char *end;
      unsigned long long x = strtoull(v, &end, 10);
      /* 1000000: --max-jobs' own cap; 0 would forget each job as it ends. */
      if (*end || v[0] == '-' || x < 1 || x > 1000000ull) {
        fprintf(stderr, "ibpt-daemon: --keep-finished must be a positive integer up to 1000000\n");
        return 2;
      }
      keep_finished = (uint32_t)x;
      break;
    }
    case O_KEEP_FOR: {
      char *end;
      double sec = strtod(v, &end);
      /* At least a second, so a client sees a job end; at most ten years. */
      if (*end || !(sec >= 1 && sec <= 315360000)) {
        fprintf(stderr, "ibpt-daemon: --keep-for must be seconds in 1..315360000\n");
        return 2;
      }
      keep_for = sec;
      break;
    }
    case O_IMPORT_MEMORY:
    case O_IMPORT_JOBS: {
      char *end;
      unsigned long long x = strtoull(v, &end, 10);
      int mem = k == O_IMPORT_MEMORY;
      /* 64 MiB: below it the daemon's own binary cannot even start. */
      if (*end || v[0] == '-' || x < (mem ? 64u : 1u) || x > (mem ? (1ull << 20) : 64u)) {
        fprintf(stderr, "ibpt-daemon: %s must be an integer in %s\n", opt, mem ? "64..1048576 (MiB)" : "1..64");
        return 2;
      }
      if (mem) import_limits.memory = x << 20;
      else import_jobs = (uint32_t)x;
      break;
    }
    case O_IMPORT_CPU:
    case O_IMPORT_TIMEOUT: {
      char *end;
      double sec = strtod(v, &end);
      if (*end || !(sec >= 1 && sec <= 86400)) {
        fprintf(stderr, "ibpt-daemon: %s must be seconds in 1..86400\n", opt);
        return 2;
      }
      if (k == O_IMPORT_CPU) import_limits.cpu_s = sec;
      else import_limits.timeout_s = sec;
      break;
    }
    case O_MEMORY_BUDGET: {
      char *end;
      unsigned long long b = strtoull(v, &end, 10);
      /* At least 16 MiB: the daemon's own tables; at most 1 PiB. */
      if (*end || v[0] < '0' || v[0] > '9' || b < (16ull << 20) || b > (1ull << 50)) {
        fprintf(stderr, "ibpt-daemon: --memory-budget must be a decimal number of bytes from 16 MiB to 1 PiB\n");
        return 2;
      }
      memory_budget = b;
      break;
    }
    default: { /* O_RATE_LIMIT */
      char *end;
      double r = strtod(v, &end);
      if (*end || !(r >= 0 && r <= 1e7)) {
        fprintf(stderr, "ibpt-daemon: --rate-limit must be requests per second in 0..1e7\n");
        return 2;
      }
      rate_limit = r;
    }
    }
  }
  if (ibpt_log_setup("ibpt-daemon", log_format, log_level) != 0) {
    fprintf(stderr, "ibpt-daemon: --log-format must be text or json, --log-level error, warn, info or debug\n");
    return 2;
  }
  static daemon_t d;
  memset(&d, 0, sizeof(d));
  signal(SIGPIPE, SIG_IGN);
  /* Films, snapshots and images are large and short-lived: from 1 MiB up
   * they get their own mappings, given back to the system when freed, so
   * that the memory held is what --memory-budget counts (glibc's moving
   * threshold would otherwise keep freed buffers of up to 32 MiB). */
  mallopt(M_MMAP_THRESHOLD, 1 << 20);
  /* Past a file-size limit a write fails with EFBIG (answered 507), rather
   * than the signal killing the daemon. */
  signal(SIGXFSZ, SIG_IGN);
  d.loop = uv_default_loop();
  uv_loop_configure(d.loop, UV_METRICS_IDLE_TIME); /* for the loop-latency histogram */
  d.rate_limit = rate_limit;
  d.max_upload = max_upload;
  d.memory_budget = memory_budget;
  d.max_jobs = max_jobs;
  d.keep_finished = keep_finished;
  d.keep_for = keep_for;
  d.max_workers = max_workers;
  d.max_connections = max_connections;
  d.import_limits = import_limits;
  d.import_jobs = import_jobs;
  /* Each import holds a pool thread while its child runs: keep two more
   * for image encoding and checkpoints (libuv reads this on first use). */
  if (!getenv("UV_THREADPOOL_SIZE")) {
    char n[16];
    snprintf(n, sizeof(n), "%u", import_jobs + 2 < 4 ? 4 : import_jobs + 2);
    setenv("UV_THREADPOOL_SIZE", n, 1);
  }
  if ((tls_cert == NULL) != (tls_key == NULL)) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: --tls-cert and --tls-key go together\n");
    return 2;
  }
  d.tls_cert = tls_cert;
  d.tls_key = tls_key;
  if (tls_cert) {
    ibpt_diag_t tdiag = {{0}};
    d.tls_ctx = ibpt_tls_server_context(tls_cert, tls_key, &tdiag);
    if (!d.tls_ctx) {
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: --tls-cert/--tls-key: %s\n", tdiag.msg);
      return 1;
    }
  }
  snprintf(d.data_dir, sizeof(d.data_dir), "%s", data);
  if (ibpt_mkdir_p(d.data_dir) != 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: cannot create the data folder %s\n",
                  d.data_dir);
    return 1;
  }
  ibpt_wire_limits_default(&d.limits);
  char auth_path[600];
  if (auth) {
    snprintf(auth_path, sizeof(auth_path), "%s", auth);
  } else {
    snprintf(auth_path, sizeof(auth_path), "%s/auth.json", d.data_dir);
    ibpt_diag_t adiag = {{0}};
    if (auth_init_default(d.data_dir, auth_path, &adiag) != 0) {
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: %s\n", adiag.msg);
      return 1;
    }
  }
  {
    ibpt_diag_t adiag = {{0}};
    if (auth_load(auth_path, &d.auth, &adiag) != 0) {
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: --auth: %s\n", adiag.msg);
      return 1;
    }
  }
  char host[256];
  int port;
  ibpt_diag_t diag = {{0}};
  if (store_open(&d, reset_db, &diag) != 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: %s\n", diag.msg);
    return 1;
  }
  if (ops_init(&d, auth_path) != 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: out of memory\n");
    return 1;
  }
  int restored = store_load(&d);
  ops_load_require(&d);
  if (restored > 0)
    ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-daemon: %d job(s) restored from %s\n", restored,
                  d.data_dir);
  if (split_addr(http, host, sizeof(host), &port) != 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: --http must be HOST:PORT, not %s\n", http);
    return 2;
  }
  if (http_listen(&d, host, port, &diag) != 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: %s\n", diag.msg);
    return 1;
  }
  if (split_addr(workers, host, sizeof(host), &port) != 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: --workers must be HOST:PORT, not %s\n",
                  workers);
    return 2;
  }
  if (workers_listen(&d, host, port, &diag) != 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: %s\n", diag.msg);
    return 1;
  }
  char addr_line[1024], addr_path[600];
  snprintf(addr_line, sizeof(addr_line), "ibpt-daemon http %s workers %s data %s%s\n", d.http_addr,
           d.workers_addr, d.data_dir, d.tls_cert ? " tls" : "");
  /* Next to the tokens it leaves: who owns them (see IBPT_DAEMON_ADDR_FILE). */
  snprintf(addr_path, sizeof(addr_path), "%s/%s", d.data_dir, IBPT_DAEMON_ADDR_FILE);
  if (ibpt_file_write_atomic(addr_path, addr_line, strlen(addr_line)) != 0)
    ibpt_log_line(IBPT_LOG_ERROR, NULL,
                  "ibpt-daemon: cannot write %s (local clients will need --token)\n", addr_path);
  fputs(addr_line, stdout);
  fflush(stdout);
  uv_check_init(d.loop, &d.after_io);
  d.after_io.data = &d;
  uv_check_start(&d.after_io, on_after_io);
  uv_timer_init(d.loop, &d.tick);
  d.tick.data = &d;
  uv_timer_start(&d.tick, on_tick, DAEMON_TICK_MS, DAEMON_TICK_MS);
  /* The tick measures loop stalls from the previous tick; the first one
   * measures from here (a stall before it must count too). */
  uv_update_time(d.loop);
  d.last_tick_ms = uv_now(d.loop);
  uv_timer_init(d.loop, &d.checkpoint_timer);
  d.checkpoint_timer.data = &d;
  d.checkpoint_ms = (uint64_t)(checkpoint_s * 1000.0);
  uv_timer_start(&d.checkpoint_timer, on_checkpoint, d.checkpoint_ms, d.checkpoint_ms);
  uv_signal_init(d.loop, &d.sigint);
  uv_signal_init(d.loop, &d.sigterm);
  d.sigint.data = d.sigterm.data = &d;
  uv_signal_start(&d.sigint, on_signal, SIGINT);
  uv_signal_start(&d.sigterm, on_signal, SIGTERM);
  uv_run(d.loop, UV_RUN_DEFAULT);
  /* h2o keeps timers of its own; close whatever is left and drain. */
  uv_walk(d.loop, on_walk_close, NULL);
  uv_run(d.loop, UV_RUN_DEFAULT);
  remove(addr_path);
  auth_free(&d.auth);
  ops_close(&d);
  store_close(&d);
  store_rows_free(&d);
  recompile_free(&d);
  assignments_free_index(&d);
  if (d.tls_ctx) ibpt_tls_context_free(d.tls_ctx);
  ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-daemon: stopped\n");
  return 0;
}
