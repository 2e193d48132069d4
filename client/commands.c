/*
 * The `ibpt` commands: submit, status, watch, fetch, cancel, pause, resume,
 * priority, continue, delete, workers and help, over the daemon's HTTP API (docs/http-api.md).
 *
 * Output: results on `out` (a job id, a table, the daemon's raw JSON with
 * --json), diagnostics and progress on `err`. Exit statuses: 0 success, 1
 * failure, 2 usage error, 130 interrupted.
 */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "ibpt/opts.h"
#include "ibpt/progress.h"
#include "ibpt/scene.h"
#include "ibpt/protocol.h"
#include "internal.h"

/* What parse_args() and submit_query() return to say "go on": a sentinel,
 * not an error (they return exit statuses, all >= 0, otherwise). */
#define CLI_GO_ON (-1)

/* Overall limit on one request unless --timeout says otherwise: ample for
 * a JSON reply, and for uploading or fetching a few hundred MiB on a
 * local network. */
#define DEFAULT_TIMEOUT_S 120.0
/* How often `watch` polls, and how often it prints a line when stderr is
 * not a terminal. */
#define WATCH_POLL_S 0.5
#define WATCH_LINE_S 2.0
/* How long `watch` keeps polling a daemon that stopped answering (a
 * restart, a network hiccup) before it gives up; a daemon that does not
 * answer the first poll fails at once. */
#define WATCH_RETRY_S 10.0
/* The daemon's range of priorities. */
#define IBPT_PRIORITY_MAX 1000000
/* Longest job id accepted on the command line; ids are short numbers. */
#define JOB_ID_MAX 128

static volatile sig_atomic_t g_interrupted;

static void on_sigint(int sig) {
  (void)sig;
  g_interrupted = 1;
}

typedef struct command command_t;

typedef struct {
  FILE *out, *err;
  const command_t *cmd; /* NULL before the command is known */
  const char *daemon;
  const char *token;
  double timeout;
  int json;
  ibpt_http_t *http; /* opened on first use */
} cli_t;

/* Options: the common ones and each command's own, matched by table
 * (ibpt/opts.h, the style of every program); --help is written from the
 * tables. */
#define MAX_OPTS 20 /* of one command: submit has 17 */
#define NUM_COMMON 4
#define MAX_POS 2

typedef struct {
  const char *val[MAX_OPTS]; /* by index in the command's table; flags get "" */
  const char *pos[MAX_POS];
  int npos;
} parsed_t;

struct command {
  const char *name;
  int (*run)(cli_t *c, int argc, char **argv);
  const char *synopsis;
  const char *help; /* what it does; its options follow from `opts` */
  const ibpt_opt_t *opts;
  int nopts;
};

static const command_t *find_command(const char *name);

static void print_raw(FILE *f, const ibpt_http_response_t *r) {
  fwrite(r->body, 1, r->len, f);
  if (r->len == 0 || r->body[r->len - 1] != '\n') fputc('\n', f);
}

static int usage_error(cli_t *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int usage_error(cli_t *c, const char *fmt, ...) {
  const char *name = c->cmd ? c->cmd->name : NULL;
  fprintf(c->err, "ibpt%s%s: ", name ? " " : "", name ? name : "");
  va_list ap;
  va_start(ap, fmt);
  vfprintf(c->err, fmt, ap);
  va_end(ap);
  fprintf(c->err, " (see 'ibpt %s%s--help')\n", name ? name : "", name ? " " : "");
  return IBPT_EXIT_USAGE;
}

static int fail(cli_t *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int fail(cli_t *c, const char *fmt, ...) {
  fprintf(c->err, "ibpt: ");
  va_list ap;
  va_start(ap, fmt);
  vfprintf(c->err, fmt, ap);
  va_end(ap);
  fputc('\n', c->err);
  return IBPT_EXIT_FAIL;
}

static const ibpt_opt_t common_opts[NUM_COMMON] = {
    {"--daemon", NULL, "URL", "daemon address (default $IBPT_DAEMON, else " IBPT_CLIENT_DEFAULT_DAEMON ")"},
    {"--token", NULL, "TOKEN", "bearer token sent to the daemon (default $IBPT_TOKEN, else the\n"
                               "admin.token a local daemon left in $IBPT_DATA, ./ibpt-data or\n"
                               "/var/lib/ibpt, sent only to that daemon's own loopback address)"},
    {"--timeout", NULL, "S", "limit on each request in seconds, 0 for none (default 120)"},
    {"--json", NULL, NULL, "print the daemon's JSON instead of text"}};

/* The common options' part of every --help. */
static void common_help(FILE *f) {
  ibpt_opts_help_list(f, "common options (before or after the command):", common_opts, NUM_COMMON);
  fprintf(f, "exit status: 0 success, 1 failure, 2 usage error, 130 interrupted\n");
}

/* A command's --help: its synopsis, what it does, its options and the
 * common ones. */
static void command_help(FILE *f, const command_t *cmd) {
  fprintf(f, "usage: ibpt %s\n%s", cmd->synopsis, cmd->help);
  ibpt_opts_help_list(f, "options:", cmd->opts, cmd->nopts);
  common_help(f);
}

/* Applies a common option; returns 0 or a usage error. */
static int set_common(cli_t *c, int k, const char *v) {
  switch (k) {
  case 0:
    c->daemon = v;
    return 0;
  case 1:
    c->token = v;
    return 0;
  case 2:
    if (ibpt_args_double(v, 0, 1e7, &c->timeout))
      return usage_error(c, "--timeout must be a number of seconds >= 0, not \"%s\"", v);
    return 0;
  default:
    c->json = 1;
    return 0;
  }
}

/*
 * Parses a command's arguments (argv[0] is the command's name) against
 * its option table `opts` and the common options, with at most `max_pos`
 * positional words. Returns CLI_GO_ON (a sentinel) to go on, or an exit
 * status to return at once (0 after --help, 2 after a usage error).
 */
static int parse_args(cli_t *c, int argc, char **argv, const ibpt_opt_t *opts, int nopts,
                      int max_pos, parsed_t *p) {
  memset(p, 0, sizeof(*p));
  ibpt_opt_t all[MAX_OPTS + NUM_COMMON];
  if (nopts > MAX_OPTS) return usage_error(c, "internal: %d options", nopts);
  if (nopts) memcpy(all, opts, sizeof(*opts) * (size_t)nopts);
  memcpy(all + nopts, common_opts, sizeof(common_opts));
  ibpt_opts_t o;
  ibpt_diag_t d = {{0}};
  if (ibpt_opts_parse(all, nopts + NUM_COMMON, max_pos, argc, argv, 1, &o, &d) != 0) return usage_error(c, "%s", d.msg);
  if (o.help) {
    command_help(c->out, c->cmd);
    return IBPT_EXIT_OK;
  }
  for (int k = 0; k < nopts; k++) p->val[k] = o.value[k];
  for (int k = 0; k < NUM_COMMON; k++) {
    int rc = o.value[nopts + k] ? set_common(c, k, o.value[nopts + k]) : 0;
    if (rc) return rc;
  }
  p->npos = o.num_positional;
  for (int k = 0; k < p->npos; k++) p->pos[k] = o.positional[k];
  return CLI_GO_ON;
}

/* Opens the connection to the daemon on first use; returns an exit
 * status, 0 when connected. */
static int connect_daemon(cli_t *c) {
  if (c->http) return 0;
  /* A local daemon's admin token, when none is given: only for the daemon
   * that left it, never for another address (it is a credential). */
  static char found[IBPT_TOKEN_FILE_MAX + 1];
  char dir[512];
  if (!c->token && ibpt_token_find_dir("admin.token", found, sizeof(found), dir, sizeof(dir)) == 0) {
    char path[600], line[1100] = "", why[600];
    snprintf(path, sizeof(path), "%s/%s", dir, IBPT_DAEMON_ADDR_FILE);
    FILE *f = fopen(path, "r");
    if (f) {
      if (!fgets(line, sizeof(line), f)) line[0] = '\0';
      fclose(f);
    }
    if (!ibpt_http_token_owner_ok(c->daemon, f ? line : NULL, why, sizeof(why)))
      return fail(c, "not sending the admin token found in %s to %s: %s; give --token or IBPT_TOKEN", dir,
                  c->daemon, why);
    c->token = found;
  }
  ibpt_http_conf_t conf = {c->daemon, c->token, (long)(c->timeout * 1000.0), &g_interrupted};
  ibpt_diag_t d = {{0}};
  int err = ibpt_http_open(&conf, &c->http, &d);
  if (err == IBPT_EINVAL) return usage_error(c, "%s", d.msg);
  if (err) return fail(c, "%s", d.msg);
  return 0;
}

/*
 * Sends a request and checks the reply: a 2xx status and, when `json` is
 * not NULL, a body that parses as JSON (`*json` then owns the tree). On
 * success returns 0 and the caller owns `*resp`; otherwise prints why and
 * returns an exit status with nothing to free.
 */
static int call(cli_t *c, const char *method, const char *path, const char *ctype,
                const void *body, size_t len, size_t cap, ibpt_http_response_t *resp,
                cJSON **json) {
  if (json) *json = NULL;
  int rc = connect_daemon(c);
  if (rc) return rc;
  ibpt_diag_t d = {{0}};
  int err = ibpt_http_request(c->http, method, path, ctype, body, len, cap, resp, &d);
  if (err == IBPT_EINTR) return IBPT_EXIT_INTR;
  if (err) return fail(c, "%s", d.msg);
  if (resp->status < 200 || resp->status > 299) {
    char msg[512];
    ibpt_http_error_message(resp, msg, sizeof(msg));
    if (strncmp(msg, "HTTP ", 5) == 0) /* no reason in the body: name the request */
      fail(c, "%s %s: %s", method, path, msg);
    else
      fail(c, "%s (HTTP %ld)", msg, resp->status);
    ibpt_http_response_free(resp);
    return IBPT_EXIT_FAIL;
  }
  if (json) {
    *json = cJSON_ParseWithLength(resp->body, resp->len);
    if (*json == NULL) {
      ibpt_http_response_free(resp);
      return fail(c, "the daemon's reply to %s %s is not JSON", method, path);
    }
  }
  return 0;
}

/* Checks a job id from the command line and escapes it for a path. */
static int job_path(cli_t *c, const char *id, const char *suffix, char *out, size_t size) {
  if (id == NULL) return usage_error(c, "no job given");
  if (id[0] == '\0' || strlen(id) > JOB_ID_MAX)
    return usage_error(c, "a job id has 1 to %d characters", JOB_ID_MAX);
  char esc[3 * JOB_ID_MAX + 1] = "";
  ibpt_url_escape(id, esc, sizeof(esc));
  snprintf(out, size, "/api/v1/jobs/%s%s", esc, suffix);
  return 0;
}

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* Sleeps, returning early when SIGINT arrives. */
static void nap(double s) {
  struct timespec ts = {(time_t)s, (long)((s - floor(s)) * 1e9)};
  if (!g_interrupted) nanosleep(&ts, NULL);
}

/* Where `err` is a terminal (fileno is -1 for memory streams). */
static int is_tty(FILE *f) {
  int fd = fileno(f);
  return fd >= 0 && isatty(fd);
}

/* A job being followed: what has been shown of it. */
typedef struct {
  cli_t *c;
  const char *id;
  char sid[JOB_ID_MAX + 1];
  int tty;        /* a \r bar on the terminal */
  int lines;      /* --json: one job object per line, on every change */
  int shown;      /* a \r bar is on the terminal */
  double last_line;
  char last_state[16];
  char last_json[64]; /* state and counts of the last line printed with --json */
  int rc;         /* the exit status once final */
  /* The event stream. */
  ibpt_sse_t sse;
  int seen_job;   /* the stream's snapshot had the job */
  int ended;      /* final state reached */
  int absent;     /* `ready` came without the job */
  int bad;        /* an event that is not a job object */
} watch_t;

/*
 * Shows one state of the job (`job`, its JSON text `raw` of `len` bytes):
 * the progress line, or with `lines` the object on one line. Returns 1
 * once the job has ended (w->rc is its exit status), else 0.
 */
static int watch_show(watch_t *w, cJSON *job, const char *raw, size_t len) {
  cli_t *c = w->c;
  ibpt_job_progress_t p;
  ibpt_job_progress(job, &p);
  int final_state = ibpt_job_state_final(p.state);
  char line[256];
  double t = now_s();
  if (w->lines) {
    char key[64];
    snprintf(key, sizeof(key), "%.15s %.0f %.0f", p.state, p.spp_pt, p.spp_lt);
    if (strcmp(key, w->last_json) || final_state) {
      /* The daemon's own text, on one line. */
      for (size_t i = 0; i < len; i++) fputc(raw[i] == '\n' || raw[i] == '\r' ? ' ' : raw[i], c->out);
      fputc('\n', c->out);
      fflush(c->out);
      snprintf(w->last_json, sizeof(w->last_json), "%s", key);
    }
  } else if (w->tty) {
    fprintf(c->err, "\r%s\033[K", ibpt_job_progress_line(&p, 1, line, sizeof(line)));
    fflush(c->err);
    w->shown = 1;
  } else if (!c->json && (t - w->last_line >= WATCH_LINE_S || strcmp(p.state, w->last_state) || final_state)) {
    fprintf(c->err, "job %s %s\n", w->sid, ibpt_job_progress_line(&p, 0, line, sizeof(line)));
    fflush(c->err);
    w->last_line = t;
  }
  snprintf(w->last_state, sizeof(w->last_state), "%s", p.state);
  if (!final_state) return 0;
  if (w->shown) fputc('\n', c->err);
  w->shown = 0;
  char el[24], pt[24] = "", lt[24] = "";
  if (p.has_pt) snprintf(pt, sizeof(pt), " pt %.0f", p.spp_pt);
  if (p.has_lt) snprintf(lt, sizeof(lt), " lt %.0f", p.spp_lt);
  if (c->json && !w->lines) {
    fwrite(raw, 1, len, c->out);
    if (len == 0 || raw[len - 1] != '\n') fputc('\n', c->out);
  } else if (!c->json && !strcmp(p.state, "done")) {
    fprintf(c->out, "job %s done:%s%s spp in %s\n", w->sid, pt, lt, ibpt_fmt_duration(p.elapsed, el, sizeof(el)));
  }
  if (!strcmp(p.state, "done")) {
    w->rc = IBPT_EXIT_OK;
  } else {
    char why[256];
    ibpt_fmt_field(job, "error", why, sizeof(why));
    if (!strcmp(p.state, "failed"))
      fail(c, "job %s failed: %s", w->sid, strcmp(why, "-") ? why : "no reason given");
    else if (strcmp(why, "-"))
      fail(c, "job %s cancelled: %s", w->sid, why);
    else
      fail(c, "job %s cancelled", w->sid);
    w->rc = IBPT_EXIT_FAIL;
  }
  return 1;
}

/* One event of the stream: job and progress events of our job are shown. */
static int watch_event(void *user, const char *type, const char *data, size_t len) {
  watch_t *w = user;
  if (!strcmp(type, "ready")) {
    if (!w->seen_job) w->absent = 1;
    return w->absent;
  }
  if (strcmp(type, "job") && strcmp(type, "progress") && strcmp(type, "job_removed")) return 0;
  cJSON *job = cJSON_ParseWithLength(data, len);
  char why[128];
  const cJSON *jid = cJSON_GetObjectItemCaseSensitive(job, "id");
  if (!cJSON_IsString(jid) || strcmp(jid->valuestring, w->id)) {
    cJSON_Delete(job);
    return 0;
  }
  if (!strcmp(type, "job_removed")) { /* forgotten: polling reports it */
    cJSON_Delete(job);
    w->absent = 1;
    return 1;
  }
  if (ibpt_job_check(job, why, sizeof(why)) != 0) {
    cJSON_Delete(job);
    w->bad = 1;
    return 1;
  }
  w->seen_job = 1;
  w->ended = watch_show(w, job, data, len);
  cJSON_Delete(job);
  return w->ended;
}

static int watch_data(void *user, const char *data, size_t len) {
  watch_t *w = user;
  return ibpt_sse_feed(&w->sse, data, len, watch_event, w) != 0;
}

/* A silent stream breaks off after this long (the daemon pings every 15 s). */
#define WATCH_STREAM_IDLE_S 45L

/*
 * Follows the job through GET /api/v1/events. Returns 1 when it ended
 * (w->rc set), 0 when the caller should poll instead: a daemon without
 * the stream (404), a refusal the poll will explain, a stream that broke
 * off (the poll retries for WATCH_RETRY_S), or a job it does not know.
 */
static int watch_stream(watch_t *w) {
  ibpt_diag_t d = {{0}};
  long status = 0;
  ibpt_sse_init(&w->sse);
  int err = ibpt_http_stream(w->c->http, "/api/v1/events", WATCH_STREAM_IDLE_S, watch_data, w, &status, &d);
  ibpt_sse_free(&w->sse);
  if (w->ended) return 1;
  if (err == IBPT_EINTR) {
    w->rc = IBPT_EXIT_INTR;
    return 1;
  }
  return 0;
}

/*
 * Follows a job until it ends, as `watch` does; `id` is the job's id.
 * The daemon's event stream tells it of every change; against a daemon
 * without one (or when the stream breaks off) it polls the job. Returns 0
 * when it is done, 1 when it failed or was cancelled (or the daemon went
 * away), 130 on SIGINT. With --json only the final job object is printed,
 * on `out`, unless `lines`: then every change is a job object on a line.
 */
static int wait_frames(cli_t *c, const char *id);

static int follow(cli_t *c, const char *id, int lines) {
  char path[64 + 3 * JOB_ID_MAX];
  int rc = job_path(c, id, "", path, sizeof(path));
  if (rc) return rc;
  watch_t w;
  memset(&w, 0, sizeof(w));
  w.c = c;
  w.id = id;
  w.lines = lines && c->json;
  w.last_line = -1e30;
  ibpt_fmt_sanitize(id, w.sid, sizeof(w.sid));
  w.tty = !c->json && is_tty(c->err);
  struct sigaction sa, old;
  memset(&sa, 0, sizeof(sa));
  sa.sa_handler = on_sigint;
  sigemptyset(&sa.sa_mask);
  g_interrupted = 0;
  sigaction(SIGINT, &sa, &old);
  rc = connect_daemon(c);
  int streamed = !rc && watch_stream(&w);
  if (streamed) rc = w.rc;
  double first_failure = -1;
  int seen = 0;  /* the daemon answered once: later failures are retried */
  int animation = 0; /* the id is an animation's */
  cJSON *job = NULL;
  ibpt_http_response_t resp = {0};
  while (!rc && !streamed) {
    if (g_interrupted) {
      rc = IBPT_EXIT_INTR;
      break;
    }
    ibpt_diag_t d = {{0}};
    ibpt_http_response_free(&resp);
    int err = ibpt_http_request(c->http, "GET", path, NULL, NULL, 0, IBPT_CLIENT_JSON_MAX,
                                &resp, &d);
    if (err == IBPT_EINTR) {
      rc = IBPT_EXIT_INTR;
      break;
    }
    if (err == IBPT_EIO && seen) {
      double t = now_s();
      if (first_failure < 0) first_failure = t;
      if (t - first_failure >= WATCH_RETRY_S) {
        if (w.shown) fputc('\n', c->err);
        rc = fail(c, "%s (gave up after %.0f s)", d.msg, WATCH_RETRY_S);
        break;
      }
      nap(WATCH_POLL_S);
      continue;
    }
    first_failure = -1;
    seen = 1;
    if (err) {
      if (w.shown) fputc('\n', c->err);
      rc = fail(c, "%s", d.msg);
      break;
    }
    if (resp.status < 200 || resp.status > 299) {
      char msg[512];
      if (w.shown) fputc('\n', c->err);
      rc = fail(c, "job %s: %s (HTTP %ld)", w.sid, ibpt_http_error_message(&resp, msg, sizeof(msg)),
                resp.status);
      break;
    }
    cJSON_Delete(job);
    job = cJSON_ParseWithLength(resp.body, resp.len);
    if (job == NULL) {
      if (w.shown) fputc('\n', c->err);
      rc = fail(c, "the daemon's reply to GET %s is not JSON", path);
      break;
    }
    char why[128];
    const cJSON *kind = cJSON_GetObjectItemCaseSensitive(job, "kind");
    if (cJSON_IsString(kind) && !strcmp(kind->valuestring, "animation")) { /* frames.c: its frames, polled */
      animation = 1;
      break;
    }
    if (ibpt_job_check(job, why, sizeof(why)) != 0) {
      if (w.shown) fputc('\n', c->err);
      w.shown = 0;
      rc = fail(c, "the daemon's reply to GET %s %s", path, why);
      break;
    }
    if (watch_show(&w, job, resp.body, resp.len)) {
      rc = w.rc;
      break;
    }
    nap(WATCH_POLL_S);
  }
  if (w.shown) fputc('\n', c->err);
  if (rc == IBPT_EXIT_INTR)
    fprintf(c->err, "ibpt: interrupted; job %s goes on on the daemon ('ibpt cancel %s' stops it)\n",
            w.sid, w.sid);
  sigaction(SIGINT, &old, NULL);
  g_interrupted = 0; /* SIGINT is the default action again: the flag has done its work */
  ibpt_http_response_free(&resp);
  cJSON_Delete(job);
  if (animation) rc = wait_frames(c, id);
  return rc;
}

/* Writes `len` bytes to `path` through a temporary file in the same
 * folder and a rename, so that `path` is never seen half written. */
static int write_atomic(cli_t *c, const char *path, const char *data, size_t len) {
  size_t n = strlen(path) + sizeof(".tmp.XXXXXX");
  char *tmp = malloc(n);
  if (tmp == NULL) return fail(c, "out of memory");
  snprintf(tmp, n, "%s.tmp.XXXXXX", path);
  int fd = mkstemp(tmp);
  if (fd < 0) {
    int e = errno;
    free(tmp);
    return fail(c, "cannot write %s: %s", path, strerror(e));
  }
  /* mkstemp makes the file 0600; give it the mode a plain open would. */
  mode_t mask = umask(0);
  umask(mask);
  int e = 0;
  if (fchmod(fd, 0666 & ~mask) != 0) e = errno;
  for (size_t done = 0; !e && done < len;) {
    ssize_t w = write(fd, data + done, len - done);
    if (w < 0 && errno == EINTR) continue;
    if (w < 0) e = errno;
    else done += (size_t)w;
  }
  if (!e && fsync(fd) != 0) e = errno;
  if (close(fd) != 0 && !e) e = errno;
  if (!e && rename(tmp, path) != 0) e = errno;
  if (e) unlink(tmp);
  free(tmp);
  if (e) return fail(c, "cannot write %s: %s", path, strerror(e));
  return 0;
}

/* Downloads the job's image as EXR or PNG into `file`. */
static int fetch_image(cli_t *c, const char *id, const char *file, int png, int has_exposure,
                       double exposure) {
  char path[128 + 3 * JOB_ID_MAX];
  int rc = job_path(c, id, png ? "/image.png" : "/image.exr", path, sizeof(path));
  if (rc) return rc;
  if (png && has_exposure) {
    ibpt_query_t q;
    ibpt_query_init(&q);
    ibpt_query_add_double(&q, "exposure", exposure);
    size_t used = strlen(path), add = strlen(q.s);
    if (used + add >= sizeof(path)) return usage_error(c, "fetch: the image URL is too long");
    memcpy(path + used, q.s, add + 1);
  }
  ibpt_http_response_t resp;
  rc = call(c, "GET", path, NULL, NULL, 0, IBPT_CLIENT_IMAGE_MAX, &resp, NULL);
  if (rc) return rc;
  static const unsigned char exr_magic[4] = {0x76, 0x2f, 0x31, 0x01};
  static const unsigned char png_magic[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  const unsigned char *magic = png ? png_magic : exr_magic;
  size_t mlen = png ? sizeof(png_magic) : sizeof(exr_magic);
  if (resp.len < mlen || memcmp(resp.body, magic, mlen) != 0) {
    char ct[sizeof(resp.content_type)];
    ibpt_fmt_sanitize(resp.content_type[0] ? resp.content_type : "none", ct, sizeof(ct));
    rc = fail(c, "the daemon's reply to GET %s is not a%s image (%zu bytes, Content-Type %s)",
              path, png ? " PNG" : "n EXR", resp.len, ct);
  } else {
    rc = write_atomic(c, file, resp.body, resp.len);
  }
  if (!rc) {
    if (c->json) {
      cJSON *o = cJSON_CreateObject();
      char *s = NULL;
      if (o && cJSON_AddStringToObject(o, "job", id) && cJSON_AddStringToObject(o, "file", file) &&
          cJSON_AddStringToObject(o, "format", png ? "png" : "exr") &&
          cJSON_AddNumberToObject(o, "bytes", (double)resp.len))
        s = cJSON_PrintUnformatted(o);
      if (s)
        fprintf(c->out, "%s\n", s);
      else
        rc = fail(c, "out of memory");
      free(s);
      cJSON_Delete(o);
    } else {
      char sf[256];
      ibpt_fmt_sanitize(file, sf, sizeof(sf));
      fprintf(c->out, "wrote %s (%zu bytes)\n", sf, resp.len);
    }
  }
  ibpt_http_response_free(&resp);
  return rc;
}

/* ---- submit ----------------------------------------------------------- */

enum {
  S_SPP, S_TIME, S_TECH, S_RATIO, S_PRIO, S_WIDTH, S_HEIGHT, S_SEED, S_DEPTH, S_NAME, S_WAIT,
  S_OUT, S_PNG, S_EXPOSURE, S_REQUIRE, S_FRAMES, S_FPS, S_BOOST, S_COUNT
};
static const ibpt_opt_t submit_opts[S_COUNT] = {
    [S_SPP] = {"--spp", NULL, "N", "samples per pixel of each technique the job uses (default\n"
                                   "64; 0 with --time: no sample target)"},
    [S_TIME] = {"--time", NULL, "S", "stop after S seconds (with --spp: whichever comes first)"},
    [S_TECH] = {"--technique", NULL, "T", "ibpt (default), pt or lt"},
    [S_RATIO] = {"--ratio", NULL, "A:B|auto|tiles", "PT:LT sample ratio for ibpt, integers 1..1000 (default\n"
                                             "1:1); the larger side gets --spp samples per pixel, the\n"
                                             "other proportionally fewer; auto: the daemon splits\n"
                                             "2 x --spp by the techniques' measured variance and cost;\n"
                                             "tiles: the same, every 8x8 tile's error weighed once"},
    [S_PRIO] = {"--priority", NULL, "P", "integer in -1000000..1000000, higher runs first (default 0)"},
    [S_WIDTH] = {"--width", NULL, "W", "override the scene's film width (with --height)"},
    [S_HEIGHT] = {"--height", NULL, "H", "override the scene's film height (with --width)"},
    [S_SEED] = {"--seed", NULL, "S", "job seed (default 1)"},
    [S_DEPTH] = {"--max-depth", NULL, "N", "override the scene's max_depth"},
    [S_NAME] = {"--name", NULL, "NAME", "job name (default the scene's name)"},
    [S_WAIT] = {"--wait", NULL, NULL, "follow the job as 'ibpt watch' does until it ends"},
    [S_OUT] = {"--out", "-o", "FILE", "fetch the final image as EXR or PNG by its extension\n"
                                      "(.exr, .png; implies --wait; checked before submitting)"},
    [S_PNG] = {"--png", NULL, "FILE.png", "with --wait: fetch an sRGB preview (implies --wait)"},
    [S_EXPOSURE] = {"--exposure", NULL, "EV", "exposure of the --png preview in stops (default 0)"},
    [S_REQUIRE] = {"--require", NULL, "TAGS", "run only on workers having every tag (ibpt-worker --tag),\n"
                                             "e.g. gpu,a100"},
    [S_FRAMES] = {"--frames", NULL, "A..B", "an animation: one job per frame (--out/--png then name a\n"
                                           "run of '#' for the frame number, frame.####.exr)"},
    [S_FPS] = {"--fps", NULL, "F", "frames per second of glTF animations (default 24)"},
    [S_BOOST] = {"--pt-boost", NULL, "K", "ibpt's PT paths per sample at pixels that see a mirror or\n"
                                        "glass first, 1..16, 1 off (default 8, as ibpt-render)"},
};

static int bad_value(cli_t *c, const char *opt, const char *v, const char *want) {
  return usage_error(c, "%s must be %s, not \"%s\"", opt, want, v);
}

/*
 * Turns submit's options into the query string of POST /api/v1/jobs.
 * Only the options given are sent; the daemon supplies the defaults.
 * Returns CLI_GO_ON (a sentinel: the query is ready) or a usage error's
 * exit status.
 */
static int submit_query(cli_t *c, const parsed_t *p, ibpt_query_t *q) {
  const char *const *v = p->val;
  uint32_t u, a, b;
  int32_t i;
  ibpt_query_init(q);
  double time_limit = 0;
  if (v[S_TIME]) {
    if (ibpt_args_double(v[S_TIME], 0, 1e7, &time_limit))
      return bad_value(c, "--time", v[S_TIME], "a number of seconds from 0 (no limit) to 1e7");
  }
  if (v[S_SPP]) {
    if (ibpt_args_u32(v[S_SPP], 0, 1u << 30, &u))
      return bad_value(c, "--spp", v[S_SPP], "an integer from 1 to 2^30 (0 with --time)");
    if (u == 0 && time_limit == 0) return usage_error(c, "--spp 0 needs a --time limit");
    ibpt_query_add_u32(q, "spp", u);
  }
  if (v[S_TIME]) ibpt_query_add_double(q, "time", time_limit);
  const char *tech = v[S_TECH] ? v[S_TECH] : ibpt_technique_name(IBPT_TECHNIQUE_IBPT);
  ibpt_technique_t tech_id;
  if (ibpt_technique_parse(tech, &tech_id) != 0)
    return bad_value(c, "--technique", tech, "ibpt, pt or lt");
  if (v[S_TECH]) ibpt_query_add(q, "technique", tech);
  if (v[S_RATIO]) {
    int is_auto = !strcmp(v[S_RATIO], "auto") || !strcmp(v[S_RATIO], "tiles");
    if (!is_auto && ibpt_args_ratio(v[S_RATIO], &a, &b))
      return bad_value(c, "--ratio", v[S_RATIO], "auto, tiles, or PT:LT, two integers from 1 to 1000");
    if (tech_id != IBPT_TECHNIQUE_IBPT)
      return usage_error(c, "--ratio applies to --technique ibpt only");
    char r[32];
    if (is_auto) snprintf(r, sizeof(r), "%s", v[S_RATIO]);
    else snprintf(r, sizeof(r), "%u:%u", a, b);
    ibpt_query_add(q, "ratio", r);
  }
  if (v[S_BOOST]) { /* the daemon's default is ibpt-render's */
    if (ibpt_args_u32(v[S_BOOST], 1, IBPT_WIRE_PT_BOOST_MAX, &u))
      return bad_value(c, "--pt-boost", v[S_BOOST], "an integer from 1 (off) to 16");
    if (u > 1 && strcmp(tech, "ibpt")) return usage_error(c, "--pt-boost applies to --technique ibpt only");
    ibpt_query_add_u32(q, "pt_boost", u);
  }
  if (v[S_PRIO]) {
    if (ibpt_args_i32(v[S_PRIO], -IBPT_PRIORITY_MAX, IBPT_PRIORITY_MAX, &i))
      return bad_value(c, "--priority", v[S_PRIO], "an integer from -1000000 to 1000000");
    ibpt_query_add_i32(q, "priority", i);
  }
  static const struct {
    int k;
    const char *opt, *key;
    uint32_t lo, hi;
    const char *want;
  } ints[] = {
      {S_WIDTH, "--width", "width", 1, IBPT_FILM_MAX, "an integer from 1 to 16384"},
      {S_HEIGHT, "--height", "height", 1, IBPT_FILM_MAX, "an integer from 1 to 16384"},
      {S_SEED, "--seed", "seed", 0, UINT32_MAX, "an integer from 0 to 4294967295"},
      {S_DEPTH, "--max-depth", "max_depth", 1, IBPT_MAX_DEPTH_LIMIT,
       "an integer from 1 to 65536"},
  };
  for (size_t k = 0; k < sizeof(ints) / sizeof(ints[0]); k++) {
    const char *s = v[ints[k].k];
    if (s == NULL) continue;
    if (ibpt_args_u32(s, ints[k].lo, ints[k].hi, &u)) return bad_value(c, ints[k].opt, s, ints[k].want);
    ibpt_query_add_u32(q, ints[k].key, u);
  }
  if ((v[S_WIDTH] == NULL) != (v[S_HEIGHT] == NULL))
    return usage_error(c, "--width and --height go together");
  if (v[S_NAME]) {
    const char *n = v[S_NAME];
    if (n[0] == '\0' || strlen(n) >= IBPT_SCENE_MAX_NAME)
      return usage_error(c, "--name must have 1 to %u bytes", IBPT_SCENE_MAX_NAME - 1);
    for (const char *s = n; *s; s++)
      if ((unsigned char)*s < 0x20 || *s == 0x7f)
        return usage_error(c, "--name must not contain control characters");
    ibpt_query_add(q, "name", n);
  } else if (p->npos > 0) {
    /* A glTF model travels as scene.glb or scene.gltf (client/bundle.c),
     * which would name the job: its own file name does, as --help says
     * ("the scene's name"; a JSON scene's is its "name" or path). A name
     * --name would refuse is left to the daemon's default. */
    const char *m = p->pos[0], *base = strrchr(m, '/');
    base = base ? base + 1 : m;
    size_t n = strlen(base);
    int model = (n > 4 && strcasecmp(base + n - 4, ".glb") == 0) || (n > 5 && strcasecmp(base + n - 5, ".gltf") == 0);
    int clean = n < IBPT_SCENE_MAX_NAME;
    for (const char *s = base; *s && clean; s++)
      if ((unsigned char)*s < 0x20 || *s == 0x7f) clean = 0;
    if (model && clean) ibpt_query_add(q, "name", base);
  }
  if (v[S_REQUIRE]) ibpt_query_add(q, "require", v[S_REQUIRE]); /* the daemon checks the tags */
  if (v[S_FRAMES]) {
    int32_t fa, fb;
    if (ibpt_frames_parse(v[S_FRAMES], &fa, &fb))
      return bad_value(c, "--frames", v[S_FRAMES], "A..B (or A), integers with A <= B");
    ibpt_query_add(q, "frames", v[S_FRAMES]);
  }
  if (v[S_FPS]) {
    double fps;
    if (!v[S_FRAMES]) return usage_error(c, "--fps needs --frames");
    if (ibpt_args_double(v[S_FPS], 1e-9, IBPT_FPS_MAX, &fps))
      return bad_value(c, "--fps", v[S_FPS], "frames per second, above 0 and at most 1000");
    ibpt_query_add_double(q, "fps", fps);
  }
  if (q->overflow) return usage_error(c, "the options do not fit a query string");
  return CLI_GO_ON;
}

/*
 * Fetches the frames of animation `id` whose numbers lie in [first, last]
 * into `pattern` with its run of '#' replaced by each frame's number (the
 * frame's own job's image route). Returns the exit status.
 */
static int fetch_frames(cli_t *c, const char *id, const char *pattern, int png, int32_t first, int32_t last) {
  char path[128 + 3 * JOB_ID_MAX], probe[4096];
  if (ibpt_frame_path(pattern, first, probe, sizeof(probe)) != 0)
    return usage_error(c, "--frames: the output must hold one run of '#' for the frame number, e.g. "
                       "frame.####.exr");
  int rc = job_path(c, id, "", path, sizeof(path));
  if (rc) return rc;
  ibpt_http_response_t resp;
  cJSON *g;
  if ((rc = call(c, "GET", path, NULL, NULL, 0, IBPT_CLIENT_JSON_MAX, &resp, &g))) return rc;
  const cJSON *frames = cJSON_GetObjectItemCaseSensitive(g, "frames");
  if (!cJSON_IsArray(frames)) rc = fail(c, "job %s is not an animation (its reply lists no \"frames\")", id);
  int got = 0;
  for (const cJSON *f = frames ? frames->child : NULL; f && !rc; f = f->next) {
    const cJSON *num = cJSON_GetObjectItemCaseSensitive(f, "frame"), *job = cJSON_GetObjectItemCaseSensitive(f, "job");
    if (!cJSON_IsNumber(num) || !cJSON_IsString(job) || fabs(num->valuedouble) > IBPT_FRAMES_ABS_MAX) {
      rc = fail(c, "the daemon's reply to GET %s has a malformed frame", path);
      break;
    }
    int32_t n = (int32_t)num->valuedouble;
    if (n < first || n > last) continue;
    char file[4096];
    ibpt_frame_path(pattern, n, file, sizeof(file));
    rc = fetch_image(c, job->valuestring, file, png, 0, 0);
    got++;
  }
  if (!rc && !got) rc = fail(c, "animation %s has no frame in %ld..%ld", id, (long)first, (long)last);
  cJSON_Delete(g);
  ibpt_http_response_free(&resp);
  return rc;
}

/* Polls animation `id` until every frame has ended; the exit status. */
static int wait_frames(cli_t *c, const char *id) {
  char path[128 + 3 * JOB_ID_MAX];
  int rc = job_path(c, id, "", path, sizeof(path));
  int last_pct = -1;
  char last_eta[32] = "";
  for (; !rc && !g_interrupted; nap(0.5)) {
    ibpt_http_response_t resp;
    cJSON *g;
    if ((rc = call(c, "GET", path, NULL, NULL, 0, IBPT_CLIENT_JSON_MAX, &resp, &g))) break;
    const cJSON *st = cJSON_GetObjectItemCaseSensitive(g, "state");
    const char *state = cJSON_IsString(st) ? st->valuestring : "";
    double pr = cJSON_GetNumberValue(cJSON_GetObjectItemCaseSensitive(g, "progress")), done = cJSON_GetNumberValue(cJSON_GetObjectItemCaseSensitive(g, "frames_done")),
           total = cJSON_GetNumberValue(cJSON_GetObjectItemCaseSensitive(g, "frames_total"));
    /* The percent as everywhere (rounded down: 100 only when every frame
     * has ended) and the group's ETA ("-" before a rate exists). */
    const cJSON *eta = cJSON_GetObjectItemCaseSensitive(g, "eta_s");
    char es[32];
    ibpt_fmt_duration(cJSON_IsNumber(eta) ? eta->valuedouble : -1, es, sizeof(es));
    int pct = ibpt_progress_percent(pr > 0 ? pr : 0);
    if (!c->json && (pct != last_pct || strcmp(es, last_eta) != 0))
      fprintf(c->err, "animation %s: %.0f of %.0f frames, %d%%, eta %s\n", id, done, total, pct, es);
    last_pct = pct;
    snprintf(last_eta, sizeof(last_eta), "%s", es);
    int over = !strcmp(state, "done") || !strcmp(state, "failed") || !strcmp(state, "cancelled");
    if (over && strcmp(state, "done")) rc = fail(c, "animation %s ended %s", id, state);
    cJSON_Delete(g);
    ibpt_http_response_free(&resp);
    if (over) return rc;
  }
  return rc ? rc : g_interrupted ? IBPT_EXIT_FAIL : IBPT_EXIT_OK;
}

static int cmd_submit(cli_t *c, int argc, char **argv) {
  parsed_t p;
  int rc = parse_args(c, argc, argv, submit_opts, S_COUNT, 1, &p);
  if (rc != CLI_GO_ON) return rc;
  if (p.npos == 0) return usage_error(c, "no scene given");
  ibpt_query_t q;
  if ((rc = submit_query(c, &p, &q)) != CLI_GO_ON) return rc;
  const char *out = p.val[S_OUT], *png = p.val[S_PNG];
  double exposure = 0;
  int32_t f_first = 0, f_last = 0;
  int animated = p.val[S_FRAMES] != NULL && ibpt_frames_parse(p.val[S_FRAMES], &f_first, &f_last) == 0;
  char probe[4096];
  if (animated && ((out && ibpt_frame_path(out, 0, probe, sizeof(probe))) ||
                   (png && ibpt_frame_path(png, 0, probe, sizeof(probe)))))
    return usage_error(c, "--frames: --out and --png must hold one run of '#' for the frame number, e.g. "
                       "frame.####.exr");
  /* --out follows its extension (.exr or .png); --png is a PNG. Both are
   * checked, and their folders tried, before anything is sent. */
  ibpt_diag_t od = {{0}};
  int out_png = out ? ibpt_output_format(out, "--out", &od) : 0;
  if (out_png < 0) return usage_error(c, "%s", od.msg);
  if (png && ibpt_output_format(png, "--png", &od) != 1)
    return usage_error(c, "--png: the preview must end in .png, not \"%s\"", png);
  if ((out && ibpt_output_check(out, "--out", &od) < 0) || (png && ibpt_output_check(png, "--png", &od) < 0))
    return fail(c, "%s", od.msg);
  if (p.val[S_EXPOSURE]) {
    if (!png && !out_png) return usage_error(c, "--exposure applies to PNG output only");
    if (ibpt_args_double(p.val[S_EXPOSURE], -64, 64, &exposure))
      return bad_value(c, "--exposure", p.val[S_EXPOSURE], "a number of stops from -64 to 64");
  }
  int wait = p.val[S_WAIT] || out || png;
  const char *scene = p.pos[0];

  /* The daemon reads and checks the scene (and names the JSON path of a
   * mistake); the client reads only what it needs to find the files to
   * bundle, so that it links no mesh or image decoder. */
  ibpt_diag_t d = {{0}};
  int err;
  ibpt_bundle_t bundle;
  if ((err = ibpt_bundle_build(scene, IBPT_CLIENT_BUNDLE_MAX, &bundle, &d)))
    return fail(c, "%s", d.msg);

  char path[16 + IBPT_QUERY_MAX];
  snprintf(path, sizeof(path), "/api/v1/jobs%s", q.s);
  ibpt_http_response_t resp;
  cJSON *job;
  rc = call(c, "POST", path, bundle.content_type, bundle.body.base, bundle.body.len,
            IBPT_CLIENT_JSON_MAX, &resp, &job);
  size_t sent = bundle.body.len, nmesh = bundle.num_meshes;
  ibpt_bundle_free(&bundle);
  if (rc) return rc;
  char why[128];
  if (animated) { /* the answer is the animation (its frames are jobs) */
    const cJSON *gid = cJSON_GetObjectItemCaseSensitive(job, "id");
    char gs[JOB_ID_MAX + 1];
    snprintf(gs, sizeof(gs), "%s", cJSON_IsString(gid) ? gid->valuestring : "");
    if (c->json) print_raw(c->out, &resp);
    else fprintf(c->out, "animation %s: frames %ld..%ld, %zu bytes sent\n", gs, (long)f_first, (long)f_last, sent);
    fflush(c->out);
    cJSON_Delete(job);
    ibpt_http_response_free(&resp);
    if (!gs[0]) return fail(c, "the daemon's reply to POST /api/v1/jobs has no animation \"id\"");
    if (!wait) return IBPT_EXIT_OK;
    rc = wait_frames(c, gs);
    if (rc == IBPT_EXIT_OK && out) rc = fetch_frames(c, gs, out, out_png, f_first, f_last);
    if (rc == IBPT_EXIT_OK && png) rc = fetch_frames(c, gs, png, 1, f_first, f_last);
    return rc;
  }
  if (ibpt_job_check(job, why, sizeof(why)) != 0) {
    cJSON_Delete(job);
    ibpt_http_response_free(&resp);
    return fail(c, "the daemon's reply to POST /api/v1/jobs %s", why);
  }
  char id[JOB_ID_MAX + 1];
  const cJSON *jid = cJSON_GetObjectItemCaseSensitive(job, "id");
  if (cJSON_IsString(jid) && jid->valuestring[0] && strlen(jid->valuestring) <= JOB_ID_MAX) {
    snprintf(id, sizeof(id), "%s", jid->valuestring);
  } else if (cJSON_IsNumber(jid)) {
    ibpt_fmt_field(job, "id", id, sizeof(id));
  } else {
    cJSON_Delete(job);
    ibpt_http_response_free(&resp);
    return fail(c, "the daemon's reply to POST /api/v1/jobs has no job \"id\"");
  }
  char sid[JOB_ID_MAX + 1], state[32];
  ibpt_fmt_sanitize(id, sid, sizeof(sid));
  if (c->json) {
    print_raw(c->out, &resp);
  } else {
    fprintf(c->out, "job %s\n", sid);
    fprintf(c->out, "  %s: %zu bytes sent (%s", ibpt_fmt_field(job, "state", state, sizeof(state)),
            sent, nmesh ? "tar bundle with " : "scene JSON");
    if (nmesh) fprintf(c->out, "%zu mesh file%s", nmesh, nmesh == 1 ? "" : "s");
    fprintf(c->out, ")\n");
  }
  /* The daemon's warnings about the scene (a scene without light). */
  const cJSON *warns = cJSON_GetObjectItemCaseSensitive(job, "warnings"), *wv;
  cJSON_ArrayForEach(wv, warns) if (cJSON_IsString(wv)) {
    char wmsg[300];
    ibpt_fmt_sanitize(wv->valuestring, wmsg, sizeof(wmsg));
    fprintf(c->err, "warning: job %s: %s\n", sid, wmsg);
  }
  fflush(c->out);
  cJSON_Delete(job);
  ibpt_http_response_free(&resp);
  if (!wait) return IBPT_EXIT_OK;
  rc = follow(c, id, 0);
  if (rc == IBPT_EXIT_OK && out) rc = fetch_image(c, id, out, out_png, out_png && p.val[S_EXPOSURE], exposure);
  if (rc == IBPT_EXIT_OK && png) rc = fetch_image(c, id, png, 1, p.val[S_EXPOSURE] != NULL, exposure);
  return rc;
}

/* ---- status, watch, fetch, cancel, workers ---------------------------- */

static int cmd_status(cli_t *c, int argc, char **argv) {
  parsed_t p;
  int rc = parse_args(c, argc, argv, NULL, 0, 1, &p);
  if (rc != CLI_GO_ON) return rc;
  ibpt_http_response_t resp;
  cJSON *j;
  if (p.npos == 0) {
    if ((rc = call(c, "GET", "/api/v1/jobs", NULL, NULL, 0, IBPT_CLIENT_JSON_MAX, &resp, &j)))
      return rc;
    const cJSON *e, *arr = cJSON_GetObjectItemCaseSensitive(j, "jobs");
    char why[128] = "";
    cJSON_ArrayForEach(e, arr) if (!why[0] && ibpt_job_check(e, why, sizeof(why)) != 0) break;
    if (why[0]) {
      rc = fail(c, "the daemon's reply to GET /api/v1/jobs: a job %s", why);
    } else if (c->json) {
      print_raw(c->out, &resp);
    } else if (ibpt_jobs_print_table(c->out, j) != 0) {
      rc = fail(c, "the daemon's reply to GET /api/v1/jobs has no \"jobs\" array");
    }
  } else {
    char path[64 + 3 * JOB_ID_MAX];
    if ((rc = job_path(c, p.pos[0], "", path, sizeof(path)))) return rc;
    if ((rc = call(c, "GET", path, NULL, NULL, 0, IBPT_CLIENT_JSON_MAX, &resp, &j))) return rc;
    char why[128];
    if (ibpt_group_is(j)) { /* an animation: its frames (checked before anything is printed) */
      if (c->json) print_raw(c->out, &resp);
      else if (ibpt_group_print_details(c->out, j, why, sizeof(why)) != 0)
        rc = fail(c, "the daemon's reply to GET %s %s", path, why);
    } else if (ibpt_job_check(j, why, sizeof(why)) != 0) {
      rc = fail(c, "the daemon's reply to GET %s %s", path, why);
    } else if (c->json) {
      print_raw(c->out, &resp);
    } else {
      /* The workers name the devices; without them the ids still show. */
      ibpt_http_response_t wr;
      cJSON *w = NULL;
      ibpt_diag_t d;
      if (ibpt_http_request(c->http, "GET", "/api/v1/workers", NULL, NULL, 0,
                            IBPT_CLIENT_JSON_MAX, &wr, &d) == 0) {
        if (wr.status >= 200 && wr.status <= 299) w = cJSON_ParseWithLength(wr.body, wr.len);
        ibpt_http_response_free(&wr);
      }
      ibpt_job_print_details(c->out, j, w);
      cJSON_Delete(w);
    }
  }
  cJSON_Delete(j);
  ibpt_http_response_free(&resp);
  return rc;
}

static int cmd_watch(cli_t *c, int argc, char **argv) {
  parsed_t p;
  int rc = parse_args(c, argc, argv, NULL, 0, 1, &p);
  if (rc != CLI_GO_ON) return rc;
  if (p.npos == 0) return usage_error(c, "no job given");
  return follow(c, p.pos[0], 1);
}

static const ibpt_opt_t fetch_opts[] = {
    {"--out", "-o", "FILE", "where to write (through a temporary file and a rename)"},
    {"--exposure", NULL, "EV", "PNG exposure in stops (default 0)"},
    {"--frames", NULL, "all|A..B", "JOB is an animation: fetch those frames, each into FILE\n"
                                   "with its run of '#' replaced by the frame number\n"
                                   "(frame.####.exr)"}};

static int cmd_fetch(cli_t *c, int argc, char **argv) {
  parsed_t p;
  int rc = parse_args(c, argc, argv, fetch_opts, 3, 1, &p);
  if (rc != CLI_GO_ON) return rc;
  if (p.npos == 0) return usage_error(c, "no job given");
  const char *file = p.val[0];
  if (file == NULL) return usage_error(c, "no output given (-o FILE.exr or -o FILE.png)");
  ibpt_diag_t od = {{0}};
  int png = ibpt_output_format(file, "-o", &od);
  if (png < 0) return usage_error(c, "%s", od.msg);
  double exposure = 0;
  if (p.val[1]) {
    if (!png) return usage_error(c, "--exposure applies to PNG output only");
    if (ibpt_args_double(p.val[1], -64, 64, &exposure))
      return bad_value(c, "--exposure", p.val[1], "a number of stops from -64 to 64");
  }
  /* An output that cannot be written fails before the download. */
  if (ibpt_output_check(file, "-o", &od) < 0) return fail(c, "%s", od.msg);
  if (p.val[2]) { /* an animation's frames: "all" or A..B */
    int32_t a = -IBPT_FRAMES_ABS_MAX, b = IBPT_FRAMES_ABS_MAX;
    if (strcmp(p.val[2], "all") != 0 && ibpt_frames_parse(p.val[2], &a, &b) != 0)
      return bad_value(c, "--frames", p.val[2], "all, or A..B (or A) with integers A <= B");
    if (p.val[1]) return usage_error(c, "--exposure does not apply with --frames");
    return fetch_frames(c, p.pos[0], file, png, a, b);
  }
  return fetch_image(c, p.pos[0], file, png, p.val[1] != NULL, exposure);
}

/* POST /api/v1/jobs/JOB/ACTION[?PARAM=VALUE] (cancel, pause, resume,
 * priority; delete is DELETE /api/v1/jobs/JOB) and a line on the state the job is in after it. With `param`,
 * the command takes JOB VALUE; the daemon checks VALUE. */
static int job_action_send(cli_t *c, const char *job, const char *action, const char *suffix);

static int job_action(cli_t *c, int argc, char **argv, const char *action, const char *param) {
  parsed_t p;
  int rc = parse_args(c, argc, argv, NULL, 0, param ? 2 : 1, &p);
  if (rc != CLI_GO_ON) return rc;
  if (param && p.npos < 2) return usage_error(c, "no %s given", param);
  char suffix[16 + 3 * 64] = "", esc[3 * 64 + 1] = "";
  if (param && strlen(p.pos[1]) > 64) return usage_error(c, "%s: at most 64 characters", param);
  if (param) ibpt_url_escape(p.pos[1], esc, sizeof(esc));
  int del = !strcmp(action, "delete"); /* DELETE /api/v1/jobs/JOB: 204 when gone at once */
  snprintf(suffix, sizeof(suffix), "%s%s%s%s%s%s", del ? "" : "/", del ? "" : action, param ? "?" : "",
           param ? param : "", param ? "=" : "", esc);
  return job_action_send(c, p.npos ? p.pos[0] : NULL, action, suffix);
}

/* Sends POST (DELETE for delete) /api/v1/jobs/JOB + `suffix` and prints a
 * line on the state the job is in after it. */
static int job_action_send(cli_t *c, const char *job, const char *action, const char *suffix) {
  int rc, del = !strcmp(action, "delete");
  const char *method = del ? "DELETE" : "POST";
  char path[64 + 3 * JOB_ID_MAX + IBPT_QUERY_MAX];
  if ((rc = job_path(c, job, suffix, path, sizeof(path)))) return rc;
  ibpt_http_response_t resp;
  cJSON *j = NULL;
  if ((rc = call(c, method, path, NULL, NULL, 0, IBPT_CLIENT_JSON_MAX, &resp, NULL))) return rc;
  char sid[JOB_ID_MAX + 1], state[32], why[128];
  ibpt_fmt_sanitize(job, sid, sizeof(sid));
  if (del && resp.status == 204) {
    fprintf(c->out, "job %s deleted\n", sid);
  } else if (!(j = cJSON_ParseWithLength(resp.body, resp.len))) {
    rc = fail(c, "the daemon's reply to %s %s is not JSON", method, path);
  } else if (ibpt_job_check(j, why, sizeof(why)) != 0) {
    rc = fail(c, "the daemon's reply to %s %s %s", method, path, why);
  } else if (c->json) {
    print_raw(c->out, &resp);
  } else {
    ibpt_fmt_field(j, "state", state, sizeof(state));
    if (!strcmp(action, "cancel") && !strcmp(state, "cancelled"))
      fprintf(c->out, "job %s cancelled\n", sid);
    else if (!strcmp(action, "cancel") && ibpt_job_state_final(state))
      fprintf(c->out, "job %s already %s; nothing to cancel\n", sid, state);
    else if (del)
      fprintf(c->out, "job %s: cancelled, deleted once its end is written (state now %s)\n", sid, state);
    else
      fprintf(c->out, "job %s: %s requested (state now %s)\n", sid, action, state);
  }
  cJSON_Delete(j);
  ibpt_http_response_free(&resp);
  return rc;
}

static int cmd_cancel(cli_t *c, int argc, char **argv) { return job_action(c, argc, argv, "cancel", NULL); }
static int cmd_pause(cli_t *c, int argc, char **argv) { return job_action(c, argc, argv, "pause", NULL); }
static int cmd_resume(cli_t *c, int argc, char **argv) { return job_action(c, argc, argv, "resume", NULL); }
static int cmd_delete(cli_t *c, int argc, char **argv) { return job_action(c, argc, argv, "delete", NULL); }
static int cmd_priority(cli_t *c, int argc, char **argv) {
  return job_action(c, argc, argv, "priority", "priority");
}

/* ibpt continue JOB --spp N | --add N [--time S]: POST .../continue. */
enum { C_SPP, C_ADD, C_TIME, C_COUNT };
static const ibpt_opt_t continue_opts[C_COUNT] = {
    [C_SPP] = {"--spp", NULL, "N", "the new sample target (as submit's --spp)"},
    [C_ADD] = {"--add", NULL, "N", "N samples per pixel more than the current target"},
    [C_TIME] = {"--time", NULL, "S", "the new time limit: S seconds of rendering in all"}};

static int cmd_continue(cli_t *c, int argc, char **argv) {
  parsed_t p;
  int rc = parse_args(c, argc, argv, continue_opts, C_COUNT, 1, &p);
  if (rc != CLI_GO_ON) return rc;
  const char *const *v = p.val;
  if (!v[C_SPP] && !v[C_ADD] && !v[C_TIME]) return usage_error(c, "give --spp N, --add N or --time S");
  if (v[C_SPP] && v[C_ADD]) return usage_error(c, "--spp and --add: give one of them");
  ibpt_query_t q;
  ibpt_query_init(&q);
  uint32_t u;
  double t;
  for (int k = C_SPP; k <= C_ADD; k++) {
    if (!v[k]) continue;
    if (ibpt_args_u32(v[k], 1, 1u << 30, &u)) return bad_value(c, continue_opts[k].name, v[k], "an integer from 1 to 2^30");
    ibpt_query_add_u32(&q, k == C_SPP ? "spp" : "add", u);
  }
  if (v[C_TIME]) {
    if (ibpt_args_double(v[C_TIME], 0, 1e7, &t) || t <= 0)
      return bad_value(c, "--time", v[C_TIME], "a number of seconds above 0, at most 1e7");
    ibpt_query_add_double(&q, "time", t);
  }
  char suffix[16 + IBPT_QUERY_MAX];
  snprintf(suffix, sizeof(suffix), "/continue%s", q.s);
  return job_action_send(c, p.npos ? p.pos[0] : NULL, "continue", suffix);
}

/* The id of the one connected worker named `name` (in the GET
 * /api/v1/workers reply `j`) into `id`: 0, IBPT_ENOTFOUND when none is,
 * IBPT_EINVAL when several are (the name is ambiguous). */
static int worker_id_by_name(const cJSON *j, const char *name, char *id, size_t cap) {
  int found = 0;
  const cJSON *w;
  cJSON_ArrayForEach(w, cJSON_GetObjectItemCaseSensitive(j, "workers")) {
    const cJSON *n = cJSON_GetObjectItemCaseSensitive(w, "name"), *i = cJSON_GetObjectItemCaseSensitive(w, "id");
    if (cJSON_IsString(n) && cJSON_IsString(i) && !strcmp(n->valuestring, name)) {
      snprintf(id, cap, "%s", i->valuestring);
      found++;
    }
  }
  return found == 1 ? 0 : found == 0 ? IBPT_ENOTFOUND : IBPT_EINVAL;
}

/* ibpt workers drain|disable|enable WORKER (an id, or the name of exactly
 * one connected worker): POST /api/v1/workers/ID/ACTION (admin token). */
static int worker_action(cli_t *c, const char *action, const char *who) {
  char id[64], path[128], sw[80];
  int rc;
  ibpt_fmt_sanitize(who, sw, sizeof(sw));
  if (strlen(who) > 63) return usage_error(c, "WORKER: an id or a name of at most 63 bytes");
  if (who[0] && strspn(who, "0123456789") == strlen(who)) {
    snprintf(id, sizeof(id), "%s", who);
  } else {
    ibpt_http_response_t list;
    cJSON *lj;
    if ((rc = call(c, "GET", "/api/v1/workers", NULL, NULL, 0, IBPT_CLIENT_JSON_MAX, &list, &lj))) return rc;
    int bad = worker_id_by_name(lj, who, id, sizeof(id));
    cJSON_Delete(lj);
    ibpt_http_response_free(&list);
    if (bad) return fail(c, "no single connected worker is named \"%s\" (give its id: ibpt workers --json)", sw);
  }
  snprintf(path, sizeof(path), "/api/v1/workers/%s/%s", id, action);
  ibpt_http_response_t resp;
  cJSON *j;
  if ((rc = call(c, "POST", path, NULL, NULL, 0, IBPT_CLIENT_JSON_MAX, &resp, &j))) return rc;
  char state[32];
  if (c->json)
    print_raw(c->out, &resp);
  else
    fprintf(c->out, "worker %s (%s): %s\n", id, sw, ibpt_fmt_field(j, "state", state, sizeof(state)));
  cJSON_Delete(j);
  ibpt_http_response_free(&resp);
  return 0;
}

static int cmd_workers(cli_t *c, int argc, char **argv) {
  parsed_t p;
  int rc = parse_args(c, argc, argv, NULL, 0, 2, &p);
  if (rc != CLI_GO_ON) return rc;
  if (p.npos > 0) {
    const char *a = p.pos[0];
    if (strcmp(a, "drain") && strcmp(a, "disable") && strcmp(a, "enable"))
      return usage_error(c, "workers takes drain, disable or enable WORKER, or nothing");
    if (p.npos < 2) return usage_error(c, "workers %s: no WORKER given", a);
    return worker_action(c, a, p.pos[1]);
  }
  ibpt_http_response_t resp;
  cJSON *j;
  if ((rc = call(c, "GET", "/api/v1/workers", NULL, NULL, 0, IBPT_CLIENT_JSON_MAX, &resp, &j)))
    return rc;
  if (c->json)
    print_raw(c->out, &resp);
  else if (ibpt_workers_print_table(c->out, j) != 0)
    rc = fail(c, "the daemon's reply to GET /api/v1/workers has no \"workers\" array");
  cJSON_Delete(j);
  ibpt_http_response_free(&resp);
  return rc;
}

/* ---- help and dispatch ------------------------------------------------ */

static int cmd_help(cli_t *c, int argc, char **argv);

static const command_t commands[] = {
    {"submit", cmd_submit, "submit SCENE.json [options]",
     "Submits a render job: the scene, and the mesh files it names, uploaded as one bundle.\n"
     "Prints \"job ID\" on the first line.\n"
     "Options not given take the daemon's defaults.\n",
     submit_opts, S_COUNT},
    {"status", cmd_status, "status [JOB]",
     "Without JOB: a table of jobs, newest first (spp done/target per technique).\n"
     "With JOB: the job's details, including the devices working on it; an animation\n"
     "(the id submit --frames printed): each frame's state and progress, the whole one's\n"
     "progress and ETA. --json prints the daemon's reply.\n", NULL, 0},
    {"watch", cmd_watch, "watch JOB",
     "Follows a job's progress (a bar on a terminal, else a line every 2 s) until it ends,\n"
     "through the daemon's event stream (polling a daemon without one). With --json, one\n"
     "job object per line on every change. Exits 0 when the job is done, 1 when it failed\n"
     "or was cancelled, 130 on Ctrl-C (the job goes on).\n", NULL, 0},
    {"fetch", cmd_fetch, "fetch JOB -o FILE.exr|FILE.png [--exposure EV] [--frames all|A..B]",
     "Downloads a job's current (or final) image: EXR with all layers, or an sRGB PNG\n"
     "preview, chosen by the output's extension.\n",
     fetch_opts, 3},
    {"cancel", cmd_cancel, "cancel JOB", "Cancels a job.\n", NULL, 0},
    {"pause", cmd_pause, "pause JOB",
     "Pauses a queued or running job: it gets no new assignments (those in flight still\n"
     "merge). Kept across daemon restarts.\n", NULL, 0},
    {"resume", cmd_resume, "resume JOB", "Resumes a paused job.\n", NULL, 0},
    {"delete", cmd_delete, "delete JOB",
     "Deletes a job: cancels it if it has not ended, then removes its files and its entry.\n", NULL, 0},
    {"priority", cmd_priority, "priority JOB P",
     "Sets a queued or running job's priority: an integer in -1000000..1000000, higher runs\n"
     "first.\n", NULL, 0},
    {"continue", cmd_continue, "continue JOB --spp N|--add N [--time S]",
     "Continues a done or cancelled job to more samples: its image keeps growing with new\n"
     "sample indices and stays unbiased.\n",
     continue_opts, C_COUNT},
    {"workers", cmd_workers, "workers [drain|disable|enable WORKER]",
     "Lists the workers and their devices. With an action (admin token): drain lets\n"
     "WORKER (an id, or the name of one connected worker) finish its assignments and gives\n"
     "it no new ones; disable takes its assignments back at once (handed to other devices)\n"
     "and gives it none; enable undoes either. The state follows the worker's name across\n"
     "reconnects until the daemon restarts.\n", NULL, 0},
    {"help", cmd_help, "help [COMMAND]", "Shows help for ibpt or one of its commands.\n", NULL, 0},
};
#define NUM_COMMANDS (sizeof(commands) / sizeof(commands[0]))

static const command_t *find_command(const char *name) {
  for (size_t i = 0; i < NUM_COMMANDS; i++)
    if (!strcmp(commands[i].name, name)) return &commands[i];
  return NULL;
}

static void main_usage(FILE *f) {
  fprintf(f,
          "usage: ibpt [common options] COMMAND [ARGS]\n"
          "A client for the ibpt render farm's daemon.\n"
          "commands:\n");
  for (size_t i = 0; i < NUM_COMMANDS; i++) fprintf(f, "  ibpt %s\n", commands[i].synopsis);
  common_help(f);
  fprintf(f, "'ibpt COMMAND --help' tells more.\n");
}

static int cmd_help(cli_t *c, int argc, char **argv) {
  parsed_t p;
  int rc = parse_args(c, argc, argv, NULL, 0, 1, &p);
  if (rc != CLI_GO_ON) return rc;
  if (p.npos == 0) {
    main_usage(c->out);
    return IBPT_EXIT_OK;
  }
  const command_t *cmd = find_command(p.pos[0]);
  if (cmd == NULL) return usage_error(c, "no command \"%s\"", p.pos[0]);
  command_help(c->out, cmd);
  return IBPT_EXIT_OK;
}

int ibpt_client_run(int argc, char **argv, FILE *out, FILE *err) {
  cli_t c = {out, err, NULL, NULL, NULL, DEFAULT_TIMEOUT_S, 0, NULL};
  const char *env = getenv("IBPT_DAEMON");
  c.daemon = env && env[0] ? env : IBPT_CLIENT_DEFAULT_DAEMON;
  env = getenv("IBPT_TOKEN");
  c.token = env && env[0] ? env : NULL;
  int i = 1;
  for (; i < argc && argv[i][0] == '-'; i++) {
    if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
      main_usage(out);
      return IBPT_EXIT_OK;
    }
    if (!strcmp(argv[i], "--version")) {
      fprintf(out, "ibpt %s\n", IBPT_VERSION);
      return IBPT_EXIT_OK;
    }
    const char *v;
    ibpt_diag_t d = {{0}};
    int k = ibpt_opts_match(common_opts, NUM_COMMON, argc, argv, &i, &v, &d);
    if (k < 0) return usage_error(&c, "%s", d.msg);
    int rc = set_common(&c, k, v);
    if (rc) return rc;
  }
  if (i == argc) {
    main_usage(err);
    return IBPT_EXIT_USAGE;
  }
  c.cmd = find_command(argv[i]);
  if (c.cmd == NULL) return usage_error(&c, "no command \"%s\"", argv[i]);
  int rc = c.cmd->run(&c, argc - i, argv + i);
  ibpt_http_close(c.http);
  fflush(out);
  return rc;
}
