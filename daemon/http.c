/*
 * The client port: HTTP through h2o on the daemon's libuv loop (no
 * hand-written HTTP parsing). Routes are in docs/http-api.md. Requests
 * that need blocking work (a submission's scene, an image's encoding) go
 * to the thread pool and answer from the after-work callback; a request
 * whose client has gone by then is noticed through a pool-owned token.
 */
#include <h2o.h>
#include <h2o/socket/uv-binding.h>
#include <openssl/rand.h>
#include <stddef.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>
#include <sys/time.h>

#include <cjson/cJSON.h>

#include "ibpt/device.h" /* IBPT_PT_BOOST_DEFAULT and _MAX, no device code */
#include "ibpt/image.h"
#include "ibpt/log.h"
#include "ibpt/scene.h"
#include "ibpt/ratio.h"
#include "internal.h"
#include "query.h"
#include "ratelimit.h"
#include "submit.h"
#include "frames.h"

/* Time a client may take to send a request's headers, and idle keep-alive
 * time between requests (h2o's http1 req_timeout covers both, http2's
 * idle_timeout the second, handshake_timeout a TLS handshake): a stalled
 * client is cut off while others are served. */
#define HTTP_REQ_TIMEOUT_MS 10000
/* A backstop behind h2o's timers: a connection with no request being
 * answered for this long that has received nothing for HTTP_REQ_TIMEOUT_MS
 * (the kernel's count, so an upload still arriving is never cut) is closed
 * by the daemon itself; six times h2o's own, which come first. */
#define HTTP_IDLE_MAX_MS (6 * HTTP_REQ_TIMEOUT_MS)
/* A connection that received data this recently, after its first packet
 * (an upload's body still arriving, which h2o answers only once it is
 * whole), is not taken to make room for this long, while others are; a
 * second is many round trips. */
#define HTTP_ACTIVE_MS 1000
/* Connections looked at (by the kernel's count of their last data) per
 * connection accepted at the cap: bounded, so a flood of accepts costs a
 * few system calls each; when all are receiving, the first is taken. */
#define HTTP_VICTIM_TRIES 8
/* How often the idle connections are looked at: a backstop of a minute
 * need not be exact, and 512 connections a second cost nothing. */
#define HTTP_SWEEP_MS 1000
/* Connections one client address may hold: far more than a browser or a
 * dashboard opens, an eighth of the default --max-connections. */
#define HTTP_MAX_PER_ADDR 64
/* Open connections are counted per address hash in a table this long (a
 * collision shares one count, which errs towards refusing). */
#define HTTP_ADDR_BUCKETS 4096

typedef struct http_conn http_conn_t;

typedef struct {
  h2o_globalconf_t config;
  h2o_context_t ctx;
  http_conn_t *conns; /* every open connection, oldest first */
  http_conn_t *conns_tail;
  unsigned evicting; /* connections shut down, not yet closed */
  uint64_t evicted_full, evicted_idle; /* evictions so far: to make room, for idling too long */
  uv_timer_t sweep;
  rate_table_t rates; /* request-rate limit per client address (ratelimit.h) */
  h2o_accept_ctx_t accept_ctx;
  uv_tcp_t listener;
  daemon_t *d;
  unsigned connections;
  uint16_t addr_connections[HTTP_ADDR_BUCKETS]; /* open connections per address hash */
} http_t;

typedef struct {
  h2o_handler_t super;
  daemon_t *d;
} handler_t;

static void conn_count_request(http_t *h, h2o_conn_t *conn, int delta);

/* ---- responses ---- */

/* Adds a string to a JSON object with invalid UTF-8 bytes replaced
 * (cJSON escapes control characters but copies other bytes as they are),
 * so that every reply is valid JSON whatever a worker or a scene said. */
static void json_str(cJSON *o, const char *key, const char *s) {
  char buf[1024];
  ibpt_utf8_sanitize(s ? s : "", buf, sizeof(buf));
  cJSON_AddStringToObject(o, key, buf);
}

/* The reason phrase of an HTTP/1.1 status line (HTTP/2 has none). */
static const char *status_reason(int status) {
  switch (status) {
  case 200: return "OK";
  case 201: return "Created";
  case 202: return "Accepted";
  case 204: return "No Content";
  case 304: return "Not Modified";
  case 400: return "Bad Request";
  case 401: return "Unauthorized";
  case 403: return "Forbidden";
  case 404: return "Not Found";
  case 405: return "Method Not Allowed";
  case 409: return "Conflict";
  case 413: return "Payload Too Large";
  case 414: return "URI Too Long";
  case 415: return "Unsupported Media Type";
  case 422: return "Unprocessable Content";
  case 429: return "Too Many Requests";
  case 500: return "Internal Server Error";
  case 503: return "Service Unavailable";
  case 507: return "Insufficient Storage";
  default: return status < 400 ? "OK" : "Error";
  }
}

static void send_body(h2o_req_t *req, int status, const char *ctype, const char *body, size_t len) {
  req->res.status = status;
  req->res.reason = status_reason(status);
  if (status == 503 || status == 429)
    h2o_set_header(&req->pool, &req->res.headers, H2O_TOKEN_RETRY_AFTER, H2O_STRLIT("1"), 0);
  h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_CONTENT_TYPE, NULL, ctype, strlen(ctype));
  h2o_send_inline(req, body, len);
}

static void send_json(h2o_req_t *req, int status, cJSON *obj) {
  char *s = cJSON_PrintUnformatted(obj);
  cJSON_Delete(obj);
  if (!s) {
    send_body(req, 500, "application/json", "{\"error\":\"out of memory\"}", 25);
    return;
  }
  send_body(req, status, "application/json", s, strlen(s));
  free(s);
}

/* Answers an error: the status is the table's for the code `err`
 * (ibpt_err_http_status, ibpt/base.h: one mapping for every route), the
 * body {"error": the reason formatted from `fmt` and `ap`}. */
static void send_errorv(h2o_req_t *req, int err, const char *fmt, va_list ap) {
  char msg[600];
  vsnprintf(msg, sizeof(msg), fmt, ap);
  cJSON *o = cJSON_CreateObject();
  json_str(o, "error", msg);
  send_json(req, ibpt_err_http_status(err), o);
}

/* send_errorv() for a route: returns 0 (the request is answered). */
static int send_error(h2o_req_t *req, int err, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int send_error(h2o_req_t *req, int err, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  send_errorv(req, err, fmt, ap);
  va_end(ap);
  return 0;
}

/* send_errorv() for a helper that refuses rather than answers: returns
 * `err` (an IBPT_E* code) for its caller to pass on. */
static int send_refusal(h2o_req_t *req, int err, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int send_refusal(h2o_req_t *req, int err, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  send_errorv(req, err, fmt, ap);
  va_end(ap);
  return err;
}

/* ---- pending requests that outlive their handler call ---- */

typedef struct pending pending_t;
typedef struct {
  pending_t *p;
} req_token_t;

struct pending {
  uv_work_t work;
  h2o_req_t *req; /* NULL once the request is gone */
  req_token_t *token;
  daemon_t *d;
  /* submission */
  submit_work_t sub;
  uint64_t job_id;
  char name[128];
  int technique;
  uint32_t ratio[2], spp, seed;
  uint32_t pt_boost; /* pt_boost=: the PT multiplier map's K */
  int ratio_auto;
  int ratio_rule; /* ratio=tiles: IBPT_RATIO_RULE_TILES */
  int32_t priority;
  double time_limit;
  uint32_t num_require; /* require=: tags a worker must have */
  char require[IBPT_WIRE_MAX_TAGS][IBPT_WIRE_TAG_MAX];
  float exposure; /* an image's */
  job_change_t change; /* pause, resume or priority: which, and of a group (job_id its id) */
  int group;
  pending_t *next_import; /* in the daemon's queue of imports waiting */
  /* A submission's jobs while their rows are committed (not listed yet). */
  job_t **jobs;
  uint32_t num_jobs;
};

static void token_dispose(void *p) {
  req_token_t *t = p;
  if (t->p) t->p->req = NULL;
}

static pending_t *pending_new(daemon_t *d, h2o_req_t *req) {
  pending_t *p = calloc(1, sizeof(*p));
  if (!p) return NULL;
  p->d = d;
  p->req = req;
  p->token = h2o_mem_alloc_shared(&req->pool, sizeof(req_token_t), token_dispose);
  p->token->p = p;
  p->work.data = p;
  return p;
}

/* Detaches from the request before answering it. */
static h2o_req_t *pending_take_req(pending_t *p) {
  h2o_req_t *req = p->req;
  if (req) p->token->p = NULL;
  return req;
}

/* ---- JSON views ---- */

cJSON *job_json(daemon_t *d, const job_t *j) {
  cJSON *o = cJSON_CreateObject();
  char id[32];
  snprintf(id, sizeof(id), "%llu", (unsigned long long)j->id);
  json_str(o, "id", id);
  json_str(o, "name", j->name);
  json_str(o, "state", job_shown_state(j));
  /* Its stored scene is being recompiled after an upgrade (recompile.c). */
  cJSON_AddBoolToObject(o, "recompiling", j->recompiling);
  ops_job_json(d, j, o);
  json_str(o, "technique", ibpt_technique_name(j->technique));
  cJSON *ratio = cJSON_AddArrayToObject(o, "ratio");
  cJSON_AddItemToArray(ratio, cJSON_CreateNumber(j->ratio[0]));
  cJSON_AddItemToArray(ratio, cJSON_CreateNumber(j->ratio[1]));
  if (j->ratio_auto) { /* ratio=auto: what it measured and chose (plan_ratio_auto) */
    cJSON *a = cJSON_AddObjectToObject(o, "ratio_auto");
    cJSON_AddBoolToObject(a, "chosen", j->ratio_auto == 2);
    json_str(a, "rule", j->ratio_rule == IBPT_RATIO_RULE_TILES ? "tiles" : "image");
    cJSON_AddNumberToObject(a, "share_pt", j->ratio_auto == 2 ? j->auto_share_pt : 0.5);
    cJSON_AddNumberToObject(a, "variance_pt", j->auto_variance[0]);
    cJSON_AddNumberToObject(a, "variance_lt", j->auto_variance[1]);
    cJSON_AddNumberToObject(a, "cost_pt", j->auto_cost[0]);
    cJSON_AddNumberToObject(a, "cost_lt", j->auto_cost[1]);
    cJSON_AddNumberToObject(a, "results_pt", j->auto_results[0]); /* K_t: the variances' standard errors */
    cJSON_AddNumberToObject(a, "results_lt", j->auto_results[1]);
  }
  cJSON_AddNumberToObject(o, "priority", j->priority);
  cJSON_AddNumberToObject(o, "width", j->width);
  cJSON_AddNumberToObject(o, "height", j->height);
  cJSON_AddNumberToObject(o, "seed", j->seed);
  cJSON_AddNumberToObject(o, "pt_boost", j->pt_boost);
  uint32_t target = 0;
  for (int t = 0; t < 2; t++)
    if (j->ratio[t] && j->spp_target[t] != UINT32_MAX && j->spp_target[t] > target) target = j->spp_target[t];
  cJSON_AddNumberToObject(o, "spp_target", target);
  cJSON_AddNumberToObject(o, "spp_target_pt", j->ratio[0] && j->spp_target[0] != UINT32_MAX ? j->spp_target[0] : 0);
  cJSON_AddNumberToObject(o, "spp_target_lt", j->ratio[1] && j->spp_target[1] != UINT32_MAX ? j->spp_target[1] : 0);
  cJSON_AddNumberToObject(o, "time_limit", j->time_limit);
  cJSON_AddNumberToObject(o, "spp_pt", (double)j->merged[0]);
  cJSON_AddNumberToObject(o, "spp_lt", (double)j->merged[1]);
  cJSON_AddNumberToObject(o, "inflight", j->inflight);
  double elapsed = job_elapsed(d, j);
  /* Running: over the last few seconds; finished: over the whole job. */
  double sps = j->state == JOB_RUNNING ? j->sps_recent : 0;
  if (sps == 0 && elapsed > 0)
    sps = (double)(j->merged[0] + j->merged[1]) * j->width * j->height / elapsed;
  cJSON_AddNumberToObject(o, "samples_per_second", sps);
  jobinfo_json(d, (job_t *)j, o); /* progress, eta_s, waiting_for, warnings */
  cJSON_AddNumberToObject(o, "elapsed_seconds", elapsed);
  cJSON_AddNumberToObject(o, "rays", (double)j->rays);
  cJSON_AddNumberToObject(o, "device_seconds", j->device_seconds);
  cJSON_AddNumberToObject(o, "device_failures", j->device_failures);
  cJSON_AddNumberToObject(o, "bad_results", (double)j->bad_results);
  cJSON_AddNumberToObject(o, "reissued", (double)j->reissued);
  cJSON_AddNumberToObject(o, "duplicates", (double)j->duplicates);
  json_str(o, "created", j->created_iso);
  json_str(o, "scene_hash", j->scene_hash);
  if (j->group) { /* a frame of an animation (frames.c) */
    snprintf(id, sizeof(id), "%llu", (unsigned long long)j->group);
    json_str(o, "group", id);
    cJSON_AddNumberToObject(o, "frame", j->frame);
    cJSON_AddNumberToObject(o, "fps", j->fps);
  }
  if (j->error[0])
    json_str(o, "error", j->error);
  else
    cJSON_AddNullToObject(o, "error");
  /* The lifecycle actions this job takes now (POST /api/v1/jobs/ID/ACTION). */
  cJSON *acts = cJSON_AddArrayToObject(o, "actions");
  if (j->state != JOB_DONE && j->state != JOB_CANCELLED && j->state != JOB_FAILED)
    cJSON_AddItemToArray(acts, cJSON_CreateString("cancel"));
  if (j->state == JOB_QUEUED || j->state == JOB_RUNNING)
    cJSON_AddItemToArray(acts, cJSON_CreateString(j->paused ? "resume" : "pause"));
  if (j->state == JOB_QUEUED || j->state == JOB_RUNNING) cJSON_AddItemToArray(acts, cJSON_CreateString("priority"));
  if ((j->state == JOB_DONE || j->state == JOB_CANCELLED) && !j->continuing && !j->delete_pending)
    cJSON_AddItemToArray(acts, cJSON_CreateString("continue"));
  if (!j->delete_pending) cJSON_AddItemToArray(acts, cJSON_CreateString("delete"));
  cJSON *devs = cJSON_AddArrayToObject(o, "devices");
  for (worker_t *w = d->workers; w; w = w->next) {
    if (w->closing || !w->hello_done) continue;
    for (uint32_t i = 0; i < w->num_devices; i++) {
      const device_t *dv = &w->devices[i];
      if (dv->job != j->id || dv->inflight == 0) continue;
      cJSON *e = cJSON_CreateObject();
      json_str(e, "worker", w->name);
      cJSON_AddNumberToObject(e, "device", dv->index);
      json_str(e, "name", dv->info.name);
      json_str(e, "role", ibpt_technique_name(dv->role));
      cJSON_AddItemToArray(devs, e);
    }
  }
  return o;
}

cJSON *workers_json(daemon_t *d) {
  cJSON *o = cJSON_CreateObject();
  cJSON *arr = cJSON_AddArrayToObject(o, "workers");
  uint64_t now = daemon_now_ms(d);
  for (worker_t *w = d->workers; w; w = w->next) {
    if (w->closing || !w->hello_done) continue;
    cJSON *e = cJSON_CreateObject();
    char id[32];
    snprintf(id, sizeof(id), "%llu", (unsigned long long)w->id);
    json_str(e, "id", id);
    json_str(e, "name", w->name);
    json_str(e, "address", w->address);
    cJSON_AddBoolToObject(e, "connected", 1);
    cJSON_AddNumberToObject(e, "last_heartbeat_seconds", (double)(now - w->last_seen_ms) / 1000.0);
    worker_ops_json(w, e);
    cJSON *devs = cJSON_AddArrayToObject(e, "devices");
    for (uint32_t i = 0; i < w->num_devices; i++) {
      const device_t *dv = &w->devices[i];
      cJSON *x = cJSON_CreateObject();
      cJSON_AddNumberToObject(x, "index", dv->index);
      json_str(x, "name", dv->info.name);
      json_str(x, "vendor", dv->info.vendor);
      json_str(x, "type", dv->info.type);
      cJSON_AddNumberToObject(x, "compute_units", dv->info.compute_units);
      cJSON_AddNumberToObject(x, "memory", (double)dv->info.memory);
      json_str(x, "state", dv->failed ? "failed" : dv->inflight ? "busy" : "idle");
      cJSON_AddNumberToObject(x, "failures", dv->failures); /* in a row, since its last good result */
      if (dv->job && dv->inflight) {
        char jid[32];
        snprintf(jid, sizeof(jid), "%llu", (unsigned long long)dv->job);
        json_str(x, "job", jid);
      } else {
        cJSON_AddNullToObject(x, "job");
      }
      /* The technique of its last assignment: a device keeps its role
       * between assignments (null before its first). */
      if (dv->role == 0 || dv->role == 1) json_str(x, "role", ibpt_technique_name(dv->role));
      else cJSON_AddNullToObject(x, "role");
      cJSON_AddNumberToObject(x, "samples_per_second", dv->samples_per_second);
      cJSON_AddItemToArray(devs, x);
    }
    cJSON_AddItemToArray(arr, e);
  }
  return o;
}

/* ---- query parameters (query.c) ---- */

static int query_parse(h2o_req_t *req, const char *const *allowed, query_t *q) {
  char msg[200];
  if (req->query_at == SIZE_MAX) {
    q->n = 0;
    return 0;
  }
  const char *p = req->path.base + req->query_at + 1;
  size_t n = req->path.len - req->query_at - 1;
  if (query_parse_buf(p, n, allowed, q, msg, sizeof(msg)) == 0) return 0;
  return send_refusal(req, IBPT_EINVAL, "%s", msg); /* a 400 whatever the class, as documented */
}

/* An integer parameter: 0 when absent, 1 when read, or a 400 sent
 * (naming the key and its range) and IBPT_EINVAL. */
static int query_int(h2o_req_t *req, const query_t *q, const char *key, int64_t lo, int64_t hi, int64_t *out) {
  const char *v = query_find(q, key);
  if (!v) return 0;
  if (parse_int(v, lo, hi, out) == 0) return 1;
  return send_refusal(req, IBPT_EINVAL, "%s: must be a decimal integer in %lld..%lld", key,
                      (long long)lo, (long long)hi);
}

/* ---- routes ---- */

static void submit_work(uv_work_t *w) { submit_prepare(&((pending_t *)w->data)->sub); }

/*
 * The error code of a failed submission (its status by the table): the
 * scene's own errors 400 (413 when a cap is exceeded); what the submission
 * did to its importer (a crash, the CPU or memory limit, a bogus answer)
 * IBPT_EIMPORT, 422; a busy machine (wall clock out with CPU time left)
 * IBPT_ELIMIT, 503; a failure to start one 500.
 */
static int submit_status(const submit_work_t *s) {
  switch (s->outcome) {
  case IMPORT_REFUSED:
    return ibpt_err_http_status(s->err) == 500 ? IBPT_EINVAL : s->err;
  case IMPORT_CRASHED:
  case IMPORT_CPU:
  case IMPORT_MEMORY:
  case IMPORT_BADOUTPUT:
    return IBPT_EIMPORT;
  case IMPORT_TIMEOUT:
    return IBPT_ELIMIT;
  default:
    return s->err;
  }
}

static void submit_after(uv_work_t *w, int status);

/* Imports by how they ended, for /metrics (loop thread only). */
#define IMPORT_OUTCOMES (IMPORT_INTERNAL + 1)
static uint64_t g_import_outcomes[IMPORT_OUTCOMES];
static const char *const g_import_outcome_names[IMPORT_OUTCOMES] = {
    "ok", "refused", "crashed", "cpu_limit", "memory_cap", "timeout", "bad_output", "internal"};

static int frames_new_ids(daemon_t *d, pending_t *p);

/* A reservation of job ids the first waiting submission needed landed
 * (or failed: that submission is refused with the reason). */
static void job_ids_reserved(daemon_t *d, void *arg, int err, const char *why) {
  (void)arg;
  pending_t *p = d->import_queue;
  if (d->shutting_down) return; /* the waiting submissions go with the daemon, unanswered as at any stop */
  if (err && p) {
    d->import_queue = p->next_import;
    d->import_queued--;
    h2o_req_t *req = pending_take_req(p);
    if (req) send_error(req, err, "cannot record a new job id in the database: %.300s", why);
    free(p->sub.body);
    free(p);
  }
  imports_start(d);
}

void imports_start(daemon_t *d) {
  while (d->import_queue && d->imports_running < d->import_jobs) {
    pending_t *p = d->import_queue;
    if (!p->req) { /* the client went away while it waited */
      d->import_queue = p->next_import;
      d->import_queued--;
      free(p->sub.body);
      free(p);
      continue;
    }
    /* Its ids (and its frames') are reserved in the database first; the
     * reservation's callback starts it (job_ids_reserved). */
    int err = store_job_ids_wait(d, 1 + p->sub.frames.count, job_ids_reserved);
    if (err == IBPT_ELIMIT) return;
    d->import_queue = p->next_import;
    d->import_queued--;
    if (!err && store_new_job_id(d, &p->job_id) == 0 && !(p->sub.frames.count && frames_new_ids(d, p) != 0)) {
      snprintf(p->sub.dir, sizeof(p->sub.dir), "%s/jobs/%llu", d->data_dir,
               (unsigned long long)(p->sub.frames.count ? p->sub.frame_ids[0] : p->job_id));
      if (uv_queue_work(d->loop, &p->work, submit_work, submit_after) == 0) {
        d->imports_running++;
        continue;
      }
      err = IBPT_ELIMIT;
    }
    h2o_req_t *req = pending_take_req(p);
    send_error(req, err ? err : IBPT_ELIMIT, "cannot %s", err == IBPT_ELIMIT ? "queue the submission" : "record a new job id in the database");
    free(p->sub.frame_ids);
    free(p->sub.body);
    free(p);
  }
  recompile_start(d);
}

static int job_passes(int technique) { return technique == 2 ? 2 : 1; }

/* The most one image of any held job (and of a new w x h one) takes. */
static uint64_t max_image_cost(daemon_t *d, uint32_t w, uint32_t h, int passes) {
  uint64_t m = image_cost(w, h, passes, 0);
  for (job_t *j = d->jobs; j; j = j->next) {
    uint64_t c = image_cost(j->width, j->height, (j->ratio[0] != 0) + (j->ratio[1] != 0), 0);
    if (c > m) m = c;
  }
  return m;
}

/*
 * Whether a new w x h job with a `blob_len`-byte scene fits --memory-budget
 * next to what the daemon holds, so that nothing done for it (its film,
 * checkpoints, results, one image at a time) can pass the budget. With
 * `make_room`, the oldest finished jobs are forgotten while that helps.
 * Returns 0, or IBPT_ETOOBIG (413: it never fits, even alone) or
 * IBPT_ELIMIT (503: not while the jobs held stay) with the reason in `msg`.
 */
static int memory_admit(daemon_t *d, uint32_t w, uint32_t h, uint64_t blob_len, int passes, int make_room,
                        uint32_t count, char *msg, size_t cap) {
  /* `count` jobs of that size at once (the frames of an animation). */
  uint64_t job = job_memory_cost(w, h, blob_len, 0) * count, alone = job + image_cost(w, h, passes, 0);
  if (alone > d->memory_budget) {
    snprintf(msg, cap,
             "memory: a %ux%u film needs %llu bytes (sums, checkpoint, results, image), more than "
             "--memory-budget %llu",
             w, h, (unsigned long long)alone, (unsigned long long)d->memory_budget);
    return IBPT_ETOOBIG;
  }
  for (;;) {
    uint64_t img = max_image_cost(d, w, h, passes), pinned = images_pinned(d);
    uint64_t need = jobs_memory(d) + job + (pinned > img ? pinned : img);
    if (need <= d->memory_budget) {
      images_trim(d);
      return 0;
    }
    job_t *old = NULL;
    for (job_t *j = d->jobs; j && make_room && !old; j = j->next)
      if (j->state == JOB_DONE || j->state == JOB_CANCELLED || j->state == JOB_FAILED) old = j;
    if (!old) {
      snprintf(msg, cap,
               "memory: the jobs held need %llu bytes of --memory-budget %llu; a %ux%u film does not fit "
               "next to them until one ends",
               (unsigned long long)(need - job), (unsigned long long)d->memory_budget, w, h);
      return IBPT_ELIMIT;
    }
    ibpt_log_line(IBPT_LOG_WARN, &(ibpt_log_fields_t){.job = old->id},
                  "job %llu forgotten to make room in the memory budget\n",
                  (unsigned long long)old->id);
    job_forget(d, old);
  }
}

/* The ids of an animation: p->job_id is its group, then one job id per
 * frame, each committed (frames.c); the import runs in the first frame's
 * folder. 0, IBPT_ENOMEM or store_new_job_id's IBPT_EIO. */
static int frames_new_ids(daemon_t *d, pending_t *p) {
  p->sub.frame_ids = calloc(p->sub.frames.count, sizeof(uint64_t));
  if (!p->sub.frame_ids) return IBPT_ENOMEM;
  for (uint32_t k = 0; k < p->sub.frames.count; k++) {
    int err = store_new_job_id(d, &p->sub.frame_ids[k]);
    if (err != 0) return err;
  }
  snprintf(p->sub.data_dir, sizeof(p->sub.data_dir), "%s", d->data_dir);
  return 0;
}

/* The end of a submission, once its jobs' rows (and required tags) are
 * committed or refused (store_put_new_jobs): only then are the jobs
 * listed and scheduled and the 201 sent; refused, they are forgotten
 * with their folders (nothing answered 201 is lost, nothing refused is
 * kept) and the answer is SQLite's reason (500, or 507 for a full disk). */
static void submit_committed(daemon_t *d, void *arg, int err, const char *why) {
  pending_t *p = arg;
  h2o_req_t *req = pending_take_req(p);
  uint32_t n = p->num_jobs;
  if (err) {
    uint64_t first = p->jobs[0]->id;
    for (uint32_t k = 0; k < n; k++) job_forget(d, p->jobs[k]); /* its folder goes with it */
    if (req)
      send_error(req, err, "job %llu could not be stored, so it is not kept: %s: %.300s", (unsigned long long)first,
                 ibpt_strerror(err), why);
  } else {
    for (uint32_t k = 0; k < n; k++) {
      job_publish(d, p->jobs[k]);
      jobinfo_submitted(d, p->jobs[k]);
    }
    if (p->sub.frames.count) {
      ibpt_log_line(IBPT_LOG_INFO, NULL, "animation %llu queued: %s, frames %ld..%ld as jobs %llu..%llu\n",
                    (unsigned long long)p->job_id, p->jobs[0]->name, (long)p->sub.frames.first,
                    (long)(p->sub.frames.first + (int64_t)n - 1), (unsigned long long)p->jobs[0]->id,
                    (unsigned long long)p->jobs[n - 1]->id);
      if (req) send_json(req, 201, frames_group_json(d, p->job_id));
    } else {
      const job_t *j = p->jobs[0];
      ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id}, "job %llu queued: %s, %ux%u, %s\n",
                    (unsigned long long)j->id, j->name, j->width, j->height, j->scene_hash);
      if (req) send_json(req, 201, job_json(d, j));
    }
    d->dirty = 1; /* the scheduler runs after this loop iteration */
  }
  free(p->jobs);
  free(p->sub.frame_ids);
  free(p);
}

/* Holds the submission's `n` new jobs (p->jobs) unlisted and queues
 * their rows; submit_committed answers. */
static void submit_store(daemon_t *d, pending_t *p) {
  for (uint32_t k = 0; k < p->num_jobs; k++) job_hold(d, p->jobs[k]);
  store_put_new_jobs(d, p->jobs, p->num_jobs, submit_committed, p);
}

/* The end of an animation's import: one job per frame (or, with `st`, the
 * refusal and every frame's folder removed); the answer is the group,
 * once the frames' rows are committed (all or none). */
static void submit_after_frames(daemon_t *d, pending_t *p, const char *name, int st, const char *msg) {
  uint32_t n = p->sub.frames.count, made = 0;
  ibpt_diag_t diag = {{0}};
  p->jobs = st ? NULL : calloc(n, sizeof(job_t *));
  if (!st && !p->jobs) {
    st = IBPT_ENOMEM;
    msg = "out of memory";
  }
  for (uint32_t k = 0; k < n && !st; k++, made++) {
    char fname[128];
    snprintf(fname, sizeof(fname), "%.100s", name);
    job_t *j = p->sub.frame_hashes
                   ? job_create_hashed(d, p->sub.frame_hashes[k], p->sub.frame_ids[k], fname, p->sub.frame_blobs[k],
                                       p->sub.frame_lens[k], p->technique, p->ratio, p->priority, p->spp,
                                       p->time_limit, p->seed, &diag)
                   : job_create(d, p->sub.frame_ids[k], fname, p->sub.frame_blobs[k], p->sub.frame_lens[k],
                                p->technique, p->ratio, p->priority, p->spp, p->time_limit, p->seed, &diag);
    if (!j) {
      st = IBPT_ELIMIT;
      msg = diag.msg;
      break;
    }
    p->sub.frame_blobs[k] = NULL; /* the job owns it */
    j->pt_boost = p->pt_boost;
    j->group = p->job_id;
    j->frame = (int32_t)(p->sub.frames.first + (int64_t)k);
    j->fps = p->sub.frames.fps; /* stored: a recompile of the kept input compiles this frame at it */
    j->num_require = p->num_require;
    memcpy(j->require, p->require, sizeof(j->require));
    job_hold(d, j); /* not listed, and not forgotten to make room for the next frame */
    p->jobs[p->num_jobs++] = j;
  }
  for (uint32_t k = 0; k < n; k++) free(p->sub.frame_blobs[k]);
  free(p->sub.frame_hashes);
  free(p->sub.frame_blobs);
  free(p->sub.frame_lens);
  free(p->sub.body);
  p->sub.frame_hashes = NULL;
  p->sub.frame_blobs = NULL;
  p->sub.frame_lens = NULL;
  p->sub.body = NULL;
  if (st) {
    for (uint32_t k = 0; k < made; k++) job_forget(d, p->jobs[k]); /* all or nothing: none has run or been answered */
    for (uint32_t k = made; k < n; k++) {
      char dir[600];
      snprintf(dir, sizeof(dir), "%s/jobs/%llu", d->data_dir, (unsigned long long)p->sub.frame_ids[k]);
      store_remove_folder(d, dir);
    }
    h2o_req_t *req = pending_take_req(p);
    if (req) send_error(req, st, "%s", msg);
    free(p->jobs);
    free(p->sub.frame_ids);
    free(p);
  } else {
    submit_store(d, p);
  }
  imports_start(d);
}

static void submit_after(uv_work_t *w, int status) {
  pending_t *p = w->data;
  daemon_t *d = p->d;
  (void)status;
  d->imports_running--;
  if ((unsigned)p->sub.outcome < IMPORT_OUTCOMES) g_import_outcomes[p->sub.outcome]++;
  const char *name = p->name[0] ? p->name : p->sub.scene_name;
  char msg[600];
  int st = 0;
  if (p->sub.err) {
    st = submit_status(&p->sub);
    snprintf(msg, sizeof(msg), "%s", p->sub.diag.msg);
  } else if (!ibpt_text_name_ok(name, strlen(name))) {
    st = IBPT_EINVAL;
    snprintf(msg, sizeof(msg), "name: the scene's name is not UTF-8 text without control characters; give ?name=");
  } else {
    const ibpt_scene_header_t *hd = p->sub.blob;
    size_t blob_len = p->sub.blob_len;
    uint32_t count = p->sub.frames.count ? p->sub.frames.count : 1;
    if (p->sub.frames.count) { /* the frames: the largest blob, count times */
      hd = p->sub.frame_blobs[0];
      for (uint32_t k = 0; k < count; k++)
        if (p->sub.frame_lens[k] > blob_len) blob_len = p->sub.frame_lens[k];
    }
    st = memory_admit(d, hd->camera.width, hd->camera.height, blob_len, job_passes(p->technique), 1, count, msg,
                      sizeof(msg));
    if (!st && p->sub.frames.count && d->num_jobs + count > d->max_jobs) {
      st = IBPT_ELIMIT;
      snprintf(msg, sizeof(msg), "frames: %u frame jobs do not fit next to the %u jobs held (at most %u)", count,
               d->num_jobs, d->max_jobs);
    }
  }
  if (!p->sub.err && p->sub.frames.count) {
    submit_after_frames(d, p, name, st, msg);
    return;
  }
  job_t *j = NULL;
  if (!st) {
    ibpt_diag_t diag = {{0}};
    j = job_create_hashed(d, p->sub.scene_hash, p->job_id, name, p->sub.blob, p->sub.blob_len, p->technique,
                          p->ratio, p->priority, p->spp, p->time_limit, p->seed, &diag);
    p->sub.blob = NULL; /* the job owns it (freed already when none was made) */
    if (!j) {
      st = IBPT_ELIMIT;
      snprintf(msg, sizeof(msg), "%s", diag.msg);
    }
  }
  if (j) p->jobs = malloc(sizeof(job_t *));
  if (j && !p->jobs) {
    job_forget(d, j);
    j = NULL;
    st = IBPT_ENOMEM;
    snprintf(msg, sizeof(msg), "out of memory");
  }
  free(p->sub.body);
  p->sub.body = NULL;
  if (!j) {
    /* A failed import removed the job's folder; one refused here has it. */
    if (!p->sub.err && st != IBPT_ENOMEM) store_remove_folder(d, p->sub.dir);
    h2o_req_t *req = pending_take_req(p);
    if (req) send_error(req, st, "%s", msg);
    free(p->sub.blob);
    free(p->sub.frame_ids);
    free(p);
  } else {
    j->ratio_auto = p->ratio_auto;
    j->ratio_rule = p->ratio_rule;
    j->pt_boost = p->pt_boost;
    j->num_require = p->num_require;
    memcpy(j->require, p->require, sizeof(j->require));
    p->jobs[0] = j;
    p->num_jobs = 1;
    submit_store(d, p);
  }
  imports_start(d);
}

static const char *const submit_keys[] = {"technique", "ratio", "spp",    "time",      "priority",
                                          "seed",      "width", "height", "max_depth", "name",
                                          "require",   "frames",    "fps",   "pt_boost", NULL};

/* Reads the submission's query into `p`; 0, or IBPT_EINVAL with a 400 sent. */
static int submit_options(h2o_req_t *req, pending_t *p) {
  query_t q;
  int r;
  if ((r = query_parse(req, submit_keys, &q)) != 0) return r;
  const char *v;
  int64_t x;
  p->technique = IBPT_TECHNIQUE_IBPT;
  p->ratio[0] = p->ratio[1] = 1;
  p->spp = 64;
  p->seed = 1;
  if ((v = query_find(&q, "technique"))) {
    ibpt_technique_t t;
    if (ibpt_technique_parse(v, &t) == 0) p->technique = (int)t;
    else
      return send_refusal(req, IBPT_EINVAL, "technique: must be pt, lt or ibpt, not \"%.32s\"", v);
  }
  if ((v = query_find(&q, "ratio")) && (!strcmp(v, "auto") || !strcmp(v, "tiles"))) {
    if (p->technique != IBPT_TECHNIQUE_IBPT)
      return send_refusal(req, IBPT_EINVAL, "ratio: %s needs technique ibpt", v);
    p->ratio_auto = 1; /* MIS weights at 1:1, the split measured (plan_ratio_auto) */
    p->ratio_rule = !strcmp(v, "tiles") ? IBPT_RATIO_RULE_TILES : IBPT_RATIO_RULE_IMAGE;
  } else if (v && parse_ratio(v, 1, 1000, p->ratio) != 0) {
    return send_refusal(req, IBPT_EINVAL,
                        "ratio: must be auto, tiles or PT:LT with decimal integers 1..1000, e.g. 1:1");
  }
  /* ibpt's PT multiplier map, by default as ibpt-render's (README "Per-pixel
   * PT samples"); pt and lt never use one. */
  p->pt_boost = p->technique == IBPT_TECHNIQUE_IBPT ? IBPT_PT_BOOST_DEFAULT : 1;
  if ((r = query_int(req, &q, "pt_boost", 1, IBPT_PT_BOOST_MAX, &x)) < 0) return r;
  if (r && x > 1 && p->technique != IBPT_TECHNIQUE_IBPT)
    return send_refusal(req, IBPT_EINVAL, "pt_boost: above 1 needs technique ibpt");
  if (r) p->pt_boost = (uint32_t)x;
  if ((r = query_int(req, &q, "spp", 0, 1 << 30, &x)) < 0) return r;
  if (r) p->spp = (uint32_t)x;
  if ((v = query_find(&q, "time"))) {
    double t;
    if (*v == '-' || parse_decimal(v, 0, 1e7, &t) != 0)
      return send_refusal(req, IBPT_EINVAL, "time: must be decimal seconds in 0..10000000");
    p->time_limit = t;
  }
  if (p->spp == 0 && p->time_limit == 0)
    return send_refusal(req, IBPT_EINVAL, "spp: 0 needs a time limit");
  if ((r = query_int(req, &q, "priority", -1000000, 1000000, &x)) < 0) return r;
  if (r) p->priority = (int32_t)x;
  if ((r = query_int(req, &q, "seed", 0, UINT32_MAX, &x)) < 0) return r;
  if (r) p->seed = (uint32_t)x;
  if ((r = query_int(req, &q, "width", 1, IBPT_FILM_MAX, &x)) < 0) return r;
  if (r) p->sub.width = (uint32_t)x;
  if ((r = query_int(req, &q, "height", 1, IBPT_FILM_MAX, &x)) < 0) return r;
  if (r) p->sub.height = (uint32_t)x;
  if ((p->sub.width == 0) != (p->sub.height == 0))
    return send_refusal(req, IBPT_EINVAL, "width, height: give both or neither");
  if ((r = query_int(req, &q, "max_depth", 1, IBPT_MAX_DEPTH_LIMIT, &x)) < 0) return r;
  if (r) p->sub.max_depth = (uint32_t)x;
  if ((v = query_find(&q, "frames"))) {
    int32_t a, b;
    if (ibpt_frames_parse(v, &a, &b) != 0)
      return send_refusal(req, IBPT_EINVAL,
                          "frames: must be A..B (or A), decimal integers with A <= B within +-%d",
                          IBPT_FRAMES_ABS_MAX);
    if ((int64_t)b - a >= FRAMES_MAX_PER_SUBMISSION)
      return send_refusal(
          req, IBPT_EINVAL,
          "frames: %lld frames exceed the cap of %d per submission (each frame is a job; "
          "submit longer animations in parts)",
          (long long)b - a + 1, FRAMES_MAX_PER_SUBMISSION);
    p->sub.frames.first = a;
    p->sub.frames.count = (uint32_t)(b - a + 1);
    p->sub.frames.fps = IBPT_FPS_DEFAULT;
  }
  if ((v = query_find(&q, "fps"))) {
    double f;
    if (!p->sub.frames.count) return send_refusal(req, IBPT_EINVAL, "fps: needs frames=A..B");
    if (parse_decimal(v, 0, IBPT_FPS_MAX, &f) != 0 || !(f > 0))
      return send_refusal(req, IBPT_EINVAL, "fps: must be decimal frames per second in (0, %g]",
                          IBPT_FPS_MAX);
    p->sub.frames.fps = f;
  }
  if ((v = query_find(&q, "name"))) {
    size_t n = strlen(v);
    if (n >= sizeof(p->name))
      return send_refusal(req, IBPT_EINVAL, "name: at most %zu bytes", sizeof(p->name) - 1);
    if (!ibpt_text_name_ok(v, n))
      return send_refusal(req, IBPT_EINVAL, "name: must be UTF-8 text without control characters");
    memcpy(p->name, v, n + 1);
  }
  if ((v = query_find(&q, "require"))) {
    ibpt_diag_t diag = {{0}};
    if (ibpt_tags_parse(v, strlen(v), p->require, &p->num_require, &diag) != 0)
      return send_refusal(req, IBPT_EINVAL, "require: %s", diag.msg);
  }
  return 0;
}

/* An admin action on a worker, once its state is committed or refused. */
static void worker_answered(daemon_t *d, void *arg, int status, cJSON *out, const char *msg) {
  pending_t *p = arg;
  h2o_req_t *req = pending_take_req(p);
  (void)d;
  if (req && out) send_json(req, 200, out);
  else if (req) send_error(req, status ? status : IBPT_ENOMEM, "%s", msg);
  else cJSON_Delete(out);
  free(p);
}

static int route_submit(daemon_t *d, h2o_req_t *req) {
  if (d->shutting_down) return send_error(req, IBPT_ELIMIT, "the daemon is shutting down");
  pending_t *p = pending_new(d, req);
  if (!p) return send_error(req, IBPT_ENOMEM, "out of memory");
  int bad = submit_options(req, p) != 0;
  if (!bad && p->sub.width) {
    /* The film is known already: refuse what can never fit before any work. */
    char msg[600];
    int st = memory_admit(d, p->sub.width, p->sub.height, 0, job_passes(p->technique), 0,
                          p->sub.frames.count ? p->sub.frames.count : 1, msg, sizeof(msg));
    if (st == IBPT_ETOOBIG) bad = send_error(req, st, "%s", msg) + 1;
  }
  if (!bad && req->entity.len == 0) bad = send_error(req, IBPT_EINVAL, "body: empty; send a scene JSON or a tar bundle") + 1;
  ssize_t ct = h2o_find_header(&req->headers, H2O_TOKEN_CONTENT_TYPE, -1);
  if (!bad) {
    h2o_iovec_t t = ct >= 0 ? req->headers.entries[ct].value : h2o_iovec_init(H2O_STRLIT(""));
    if (t.len >= 16 && !strncasecmp(t.base, "application/json", 16))
      p->sub.is_bundle = 0;
    else if ((t.len >= 17 && !strncasecmp(t.base, "application/x-tar", 17)) ||
             (t.len >= 15 && !strncasecmp(t.base, "application/zip", 15)) ||
             (t.len >= 24 && !strncasecmp(t.base, "application/octet-stream", 24)))
      p->sub.is_bundle = 1;
    else if (t.len >= 17 && !strncasecmp(t.base, "model/gltf-binary", 17))
      p->sub.is_bundle = 2; /* a .glb as it is */
    else
      bad = send_error(req, IBPT_EMEDIA,
                       "Content-Type: must be application/json (a scene), application/x-tar, application/zip or "
                       "application/octet-stream (a bundle), or model/gltf-binary (a .glb)") + 1;
  }
  if (bad) {
    p->token->p = NULL;
    free(p);
    return 0;
  }
  p->sub.body = malloc(req->entity.len);
  if (!p->sub.body) {
    p->token->p = NULL;
    free(p);
    return send_error(req, IBPT_ENOMEM, "out of memory");
  }
  memcpy(p->sub.body, req->entity.base, req->entity.len);
  p->sub.body_len = req->entity.len;
  p->sub.limits = d->import_limits;
  p->sub.limits.max_bytes = d->max_upload;
  p->sub.limits.max_files = DAEMON_MAX_BUNDLE_FILES;
  p->sub.limits.max_answer = d->memory_budget; /* an animation's blobs, all held at once */
  if (p->sub.frames.count) { /* each frame is read and compiled: its CPU and wall-clock limits per frame */
    p->sub.limits.cpu_s *= p->sub.frames.count;
    p->sub.limits.timeout_s *= p->sub.frames.count;
  }
  if (d->import_queued >= IMPORT_QUEUE_MAX) {
    p->token->p = NULL;
    free(p->sub.body);
    free(p);
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_RETRY_AFTER, NULL, H2O_STRLIT("5"));
    return send_error(req, IBPT_ELIMIT, "%u submissions are being imported and %u wait (--import-jobs; queue of %u): try again",
                      d->imports_running, d->import_queued, IMPORT_QUEUE_MAX);
  }
  /* Queued, then started in order as import slots free. */
  pending_t **tail = &d->import_queue;
  while (*tail) tail = &(*tail)->next_import;
  *tail = p;
  d->import_queued++;
  imports_start(d);
  return 0;
}

/* An image's bytes sent straight from its (cached) blob: the blob is
 * released when h2o frees the request, after the bytes are written. */
typedef struct {
  h2o_generator_t gen;
  daemon_t *d;
  image_blob_t *blob;
} blob_send_t;

static void blob_send_dispose(void *x) {
  blob_send_t *b = x;
  image_blob_release(b->d, b->blob);
}

static void blob_proceed(h2o_generator_t *g, h2o_req_t *req) {
  (void)g;
  (void)req;
}

static void blob_stop(h2o_generator_t *g, h2o_req_t *req) {
  (void)g;
  (void)req;
}

/* An image's entity tag: job, scene, the sample counts it was made from,
 * format and exposure; the same tag is the same bytes. */
static void image_etag(const pending_t *p, const uint64_t spp[2], char *out, size_t cap) {
  if (p->technique)
    snprintf(out, cap, "\"%llu-%.12s-%llu-%llu-png-%g\"", (unsigned long long)p->job_id, p->name,
             (unsigned long long)spp[0], (unsigned long long)spp[1], (double)p->exposure);
  else
    snprintf(out, cap, "\"%llu-%.12s-%llu-%llu-exr\"", (unsigned long long)p->job_id, p->name,
             (unsigned long long)spp[0], (unsigned long long)spp[1]);
}

/* Whether If-None-Match lists `etag` (query.c). */
static int etag_matches(h2o_req_t *req, const char *etag) {
  ssize_t i = h2o_find_header(&req->headers, H2O_TOKEN_IF_NONE_MATCH, -1);
  return i >= 0 && query_etag_listed(req->headers.entries[i].value.base, req->headers.entries[i].value.len, etag);
}

/* Content-Disposition's file name: the job's name in letters, digits,
 * '.', '-' and '_' (others become '_'), then the id and the extension. */
static void image_filename(const job_t *j, int png, char *out, size_t cap) {
  char base[64];
  size_t n = 0;
  for (const char *c = j->name; *c && n < sizeof(base) - 1; c++)
    base[n++] = (*c >= 'a' && *c <= 'z') || (*c >= 'A' && *c <= 'Z') || (*c >= '0' && *c <= '9') || *c == '.' ||
                        *c == '-' || *c == '_'
                    ? *c
                    : '_';
  base[n] = '\0';
  snprintf(out, cap, "%s-%llu.%s", n ? base : "job", (unsigned long long)j->id, png ? "png" : "exr");
}

static void image_ready(void *arg, image_blob_t *blob, int err, const char *msg) {
  pending_t *p = arg;
  h2o_req_t *req = pending_take_req(p);
  job_t *j = req ? job_find(p->d, p->job_id) : NULL;
  if (req && blob) {
    blob_send_t *b = h2o_mem_alloc_shared(&req->pool, sizeof(*b), blob_send_dispose);
    b->gen.proceed = blob_proceed;
    b->gen.stop = blob_stop;
    b->d = p->d;
    b->blob = blob;
    blob = NULL;
    const ibpt_buf_t *data = image_blob_data(b->blob);
    const char *ctype = p->technique ? "image/png" : "image/x-exr";
    req->res.status = 200;
    req->res.reason = "OK";
    req->res.content_length = data->len;
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_CONTENT_TYPE, NULL, ctype, strlen(ctype));
    uint64_t spp[2];
    image_blob_counts(b->blob, spp);
    char etag[160], fname[96], disp[140];
    image_etag(p, spp, etag, sizeof(etag));
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_ETAG, NULL, h2o_strdup(&req->pool, etag, SIZE_MAX).base,
                   strlen(etag));
    if (j) {
      image_filename(j, p->technique, fname, sizeof(fname));
      snprintf(disp, sizeof(disp), "attachment; filename=\"%s\"", fname);
      h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_CONTENT_DISPOSITION, NULL,
                     h2o_strdup(&req->pool, disp, SIZE_MAX).base, strlen(disp));
      char *lm = h2o_mem_alloc_pool(&req->pool, H2O_TIMESTR_RFC1123_LEN + 1);
      time_t when = (time_t)jobinfo_last_modified(p->d, j);
      struct tm gmt;
      gmtime_r(&when, &gmt);
      h2o_time2str_rfc1123(lm, &gmt);
      h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_LAST_MODIFIED, NULL, lm, strlen(lm));
    }
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_CACHE_CONTROL, NULL, H2O_STRLIT("no-cache"));
    h2o_start_response(req, &b->gen);
    h2o_iovec_t body = h2o_iovec_init(data->base, data->len);
    h2o_send(req, &body, 1, H2O_SEND_STATE_FINAL);
  } else if (req) {
    send_error(req, err, "%s", msg);
  }
  if (blob) image_blob_release(p->d, blob);
  free(p);
}

static const char *const png_keys[] = {"exposure", NULL};
static const char *const no_keys[] = {NULL};
static const char *const priority_keys[] = {"priority", NULL};

static const char *const change_names[] = {"pause", "resume", "priority"};

/* A pause, resume or priority change's rows committed (200, the job or
 * group as it is now) or refused (500/507 with SQLite's reason, undone). */
static void change_stored(daemon_t *d, void *arg, int err, const char *why) {
  pending_t *p = arg;
  h2o_req_t *req = pending_take_req(p);
  job_t *j = p->group ? NULL : job_find(d, p->job_id);
  if (!req) {
  } else if (err) {
    send_error(req, err, "%s %llu: its %s could not be stored (nothing changed): sqlite: %.300s",
               p->group ? "animation" : "job", (unsigned long long)p->job_id, change_names[p->change], why);
  } else if (p->group) {
    send_json(req, 200, frames_group_json(d, p->job_id));
  } else if (j) {
    send_json(req, 200, job_json(d, j));
  } else {
    send_error(req, IBPT_ENOTFOUND, "job %llu: forgotten while its %s was stored", (unsigned long long)p->job_id,
               change_names[p->change]);
  }
  free(p);
}

/* Applies `what` to `n` jobs (of group `group` when not 0, else the job
 * jobs[0]) and answers once their rows are committed (jobs_change). */
static int route_change(daemon_t *d, h2o_req_t *req, job_t *const *jobs, uint32_t n, uint64_t group,
                        job_change_t what, int32_t priority) {
  pending_t *p = pending_new(d, req);
  if (!p) return send_error(req, IBPT_ENOMEM, "out of memory");
  p->job_id = group ? group : jobs[0]->id;
  p->group = group != 0;
  p->change = what;
  int r = jobs_change(d, jobs, n, what, priority, change_stored, p);
  if (r > 0) return 0;
  pending_take_req(p);
  free(p);
  if (r == IBPT_ENOMEM) return send_error(req, IBPT_ENOMEM, "out of memory");
  if (group)
    return send_error(req, IBPT_ESTATE, "animation %llu: no frame can %s now", (unsigned long long)group,
                      change_names[what]);
  return send_error(req, IBPT_ESTATE, "job %llu: %s, %s", (unsigned long long)jobs[0]->id, job_shown_state(jobs[0]),
                    what == JOB_CHANGE_PRIORITY ? "its priority no longer matters"
                    : what == JOB_CHANGE_PAUSE  ? "it cannot pause"
                                                : "it cannot resume");
}

/* The priority=N of POST .../priority: the range of a submission's
 * priority. 0 with it in `x`, else -1 (answered). */
static int priority_query(h2o_req_t *req, int64_t *x) {
  query_t q;
  if (query_parse(req, priority_keys, &q) != 0) return -1;
  int r = query_int(req, &q, "priority", -1000000, 1000000, x);
  if (r < 0) return -1;
  if (r == 0) return send_error(req, IBPT_EINVAL, "priority: missing (a decimal integer in -1000000..1000000)"), -1;
  return 0;
}

static const char *const continue_keys[] = {"spp", "add", "time", NULL};

static void continued(void *arg, job_t *j, int err, const char *msg) {
  pending_t *p = arg;
  h2o_req_t *req = pending_take_req(p);
  if (req && err == 0 && j) send_json(req, 200, job_json(p->d, j));
  else if (req) send_error(req, err ? err : IBPT_ENOTFOUND, "%s", msg ? msg : "the job was forgotten");
  free(p);
}

/* POST .../continue?spp=N|add=N[&time=S] (continue.c). */
static int route_continue(daemon_t *d, h2o_req_t *req, job_t *j) {
  query_t q;
  if (query_parse(req, continue_keys, &q) != 0) return 0;
  job_more_t m = {-1, -1, -1};
  int64_t x;
  int r;
  if ((r = query_int(req, &q, "spp", 1, 1 << 30, &x)) < 0) return 0;
  if (r) m.spp = x;
  if ((r = query_int(req, &q, "add", 1, 1 << 30, &x)) < 0) return 0;
  if (r) m.add = x;
  const char *v = query_find(&q, "time");
  if (v && (*v == '-' || parse_decimal(v, 0, 1e7, &m.time) != 0 || m.time <= 0))
    return send_error(req, IBPT_EINVAL, "time: must be decimal seconds in (0, 10000000]");
  pending_t *p = pending_new(d, req);
  if (!p) return send_error(req, IBPT_ENOMEM, "out of memory");
  job_continue(d, j, &m, continued, p);
  return 0;
}

/* GET/DELETE /api/v1/jobs/GROUP and its actions (frames.c). */
static int route_group(daemon_t *d, h2o_req_t *req, uint64_t id, const char *end, int get, int post, int del) {
  char msg[300] = "";
  int st;
  int64_t x = 0;
  if (!*end && get) {
    send_json(req, 200, frames_group_json(d, id));
    return 0;
  }
  if (!*end && del) {
    st = frames_group_action(d, id, "delete", msg, sizeof(msg));
  } else if (!*end) {
    return send_error(req, IBPT_EMETHOD, "method: an animation takes GET or DELETE");
  } else if (!strcmp(end, "/cancel") || !strcmp(end, "/pause") || !strcmp(end, "/resume") ||
             !strcmp(end, "/priority")) {
    if (!post) return send_error(req, IBPT_EMETHOD, "method: %s takes POST", end + 1);
    if (end[1] == 'p' && end[2] == 'r' && priority_query(req, &x) != 0) return 0;
    if (end[1] != 'c') {
      uint32_t n;
      job_t **jobs = frames_group_jobs(d, id, &n);
      if (!jobs) return send_error(req, IBPT_ENOMEM, "out of memory");
      job_change_t what = end[1] == 'r' ? JOB_CHANGE_RESUME : end[2] == 'r' ? JOB_CHANGE_PRIORITY : JOB_CHANGE_PAUSE;
      route_change(d, req, jobs, n, id, what, (int32_t)x);
      free(jobs);
      return 0;
    }
    st = frames_group_action(d, id, end + 1, msg, sizeof(msg));
  } else {
    return send_error(req, IBPT_ENOTFOUND, "path: no route /api/v1/jobs/%llu%.64s", (unsigned long long)id, end);
  }
  if (st == 204) return send_body(req, 204, "application/json", "", 0), 0;
  if (st < 0) return send_error(req, st, "%s", msg);
  if (st == 202 && !frames_group_exists(d, id)) return send_body(req, 204, "application/json", "", 0), 0;
  send_json(req, st, frames_group_json(d, id));
  return 0;
}

static int route_image(daemon_t *d, h2o_req_t *req, job_t *j, int png) {
  query_t q;
  if (query_parse(req, png ? png_keys : no_keys, &q) != 0) return 0;
  double x = 0;
  const char *v = query_find(&q, "exposure");
  if (v && (parse_decimal(v, -64, 64, &x) != 0 || x <= -64 || x >= 64))
    return send_error(req, IBPT_EINVAL, "exposure: must be decimal stops in (-64, 64)");
  pending_t *p = pending_new(d, req);
  if (!p) return send_error(req, IBPT_ENOMEM, "out of memory");
  p->technique = png; /* which Content-Type */
  p->exposure = (float)x;
  p->job_id = j->id;
  snprintf(p->name, sizeof(p->name), "%.12s", j->scene_hash);
  /* The image of these counts is what the client has: 304, nothing encoded. */
  char etag[160];
  image_etag(p, j->merged, etag, sizeof(etag));
  if (etag_matches(req, etag)) {
    p->token->p = NULL;
    free(p);
    req->res.status = 304;
    req->res.reason = "Not Modified";
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_ETAG, NULL, h2o_strdup(&req->pool, etag, SIZE_MAX).base,
                   strlen(etag));
    h2o_send_inline(req, "", 0);
    return 0;
  }
  image_request(d, j, png, (float)x, image_ready, p);
  return 0;
}

static const char *const list_keys[] = {"state", "name", "name_prefix", "limit", "after", NULL};
static const char *const list_states[] = {"queued", "preparing", "running",   "paused",
                                          "finishing", "done",   "cancelled", "failed"};
/* Jobs one page may hold: the whole list fits (--max-jobs' default). */
#define LIST_LIMIT_MAX 10000

/* Appends `v` percent-encoded (unreserved bytes as they are) to out. */
static void url_append(char *out, size_t cap, const char *v) {
  size_t n = strlen(out);
  for (const unsigned char *c = (const unsigned char *)v; *c && n + 4 < cap; c++) {
    if ((*c >= 'a' && *c <= 'z') || (*c >= 'A' && *c <= 'Z') || (*c >= '0' && *c <= '9') || *c == '-' || *c == '.' ||
        *c == '_' || *c == '~' || *c == ',')
      out[n++] = (char)*c;
    else
      n += (size_t)snprintf(out + n, cap - n, "%%%02X", *c);
  }
  out[n] = '\0';
}

static int cmp_job_desc(const void *a, const void *b) {
  uint64_t x = (*(job_t *const *)a)->id, y = (*(job_t *const *)b)->id;
  return x < y ? 1 : x > y ? -1 : 0;
}

/*
 * GET /api/v1/jobs: newest first (by id, which only grows, so the order
 * is stable), filtered by `state` (a shown state or a comma-separated
 * list of them) and `name` (exact) or `name_prefix`; paged by `limit`
 * and the cursor `after` (jobs with a smaller id than it), with `next`
 * the path of the next page (null on the last).
 */
static int route_list(daemon_t *d, h2o_req_t *req) {
  query_t q;
  if (query_parse(req, list_keys, &q) != 0) return 0;
  unsigned mask = 0;
  const char *sv = query_find(&q, "state");
  char bad[72];
  if (sv && query_name_list(sv, list_states, 8, &mask, bad, sizeof(bad)) != 0)
    return send_error(req, IBPT_EINVAL,
                      "state: \"%s\" is not a job state (queued, preparing, running, paused, finishing, done, "
                      "cancelled, failed; several with commas)",
                      bad);
  const char *name = query_find(&q, "name"), *prefix = query_find(&q, "name_prefix");
  if (name && prefix) return send_error(req, IBPT_EINVAL, "name, name_prefix: give one of them");
  int64_t limit = 0, after = 0;
  if (query_int(req, &q, "limit", 1, LIST_LIMIT_MAX, &limit) < 0) return 0;
  if (query_int(req, &q, "after", 1, INT64_MAX, &after) < 0) return 0;
  job_t **list = malloc(sizeof(*list) * (d->num_jobs + 1));
  if (!list) return send_error(req, IBPT_ENOMEM, "out of memory");
  unsigned n = 0;
  for (job_t *j = d->jobs; j && n < d->num_jobs; j = j->next) {
    if (after && j->id >= (uint64_t)after) continue;
    if (mask) {
      const char *st = job_shown_state(j);
      int k = 0;
      while (k < 8 && strcmp(list_states[k], st)) k++;
      if (k == 8 || !(mask & (1u << k))) continue;
    }
    if (name && strcmp(j->name, name)) continue;
    if (prefix && strncmp(j->name, prefix, strlen(prefix))) continue;
    list[n++] = j;
  }
  qsort(list, n, sizeof(*list), cmp_job_desc);
  unsigned shown = limit && n > (uint64_t)limit ? (unsigned)limit : n;
  cJSON *o = cJSON_CreateObject();
  cJSON *arr = cJSON_AddArrayToObject(o, "jobs");
  for (unsigned i = 0; i < shown; i++) cJSON_AddItemToArray(arr, job_json(d, list[i]));
  if (shown < n) {
    char next[8192] = "/api/v1/jobs?", cur[32]; /* state and name: 1023 bytes each, escaped */
    if (sv) {
      strcat(next, "state=");
      url_append(next, sizeof(next), sv);
      strcat(next, "&");
    }
    if (name || prefix) {
      strcat(next, name ? "name=" : "name_prefix=");
      url_append(next, sizeof(next), name ? name : prefix);
      strcat(next, "&");
    }
    snprintf(cur, sizeof(cur), "%llu", (unsigned long long)list[shown - 1]->id);
    size_t len = strlen(next);
    snprintf(next + len, sizeof(next) - len, "limit=%lld&after=%s", (long long)limit, cur);
    json_str(o, "next", next);
    json_str(o, "next_after", cur);
  } else {
    cJSON_AddNullToObject(o, "next");
    cJSON_AddNullToObject(o, "next_after");
  }
  free(list);
  send_json(req, 200, o);
  return 0;
}

static int route_metrics(daemon_t *d, h2o_req_t *req) {
  size_t cap = 20480 + (size_t)d->num_workers * 512;
  char *b = malloc(cap);
  if (!b) return send_error(req, IBPT_ENOMEM, "out of memory");
  size_t n = 0;
#define OUT(...) n += (size_t)snprintf(b + n, n < cap ? cap - n : 0, __VA_ARGS__)
  unsigned counts[JOB_STATES] = {0};
  for (job_t *j = d->jobs; j; j = j->next) counts[j->state]++;
  OUT("# HELP ibpt_jobs Jobs by state.\n# TYPE ibpt_jobs gauge\n");
  for (int s = 0; s < JOB_STATES; s++) OUT("ibpt_jobs{state=\"%s\"} %u\n", job_state_name((job_state_t)s), counts[s]);
  unsigned nw = 0, busy = 0, idle = 0, failed = 0;
  for (worker_t *w = d->workers; w; w = w->next) {
    if (w->closing || !w->hello_done) continue;
    nw++;
    for (uint32_t i = 0; i < w->num_devices; i++) {
      if (w->devices[i].failed) failed++;
      else if (w->devices[i].inflight) busy++;
      else idle++;
    }
  }
  OUT("# HELP ibpt_workers Connected workers.\n# TYPE ibpt_workers gauge\nibpt_workers %u\n", nw);
  http_t *h = d->http;
  OUT("# HELP ibpt_http_connections Open HTTP connections.\n# TYPE ibpt_http_connections gauge\n"
      "ibpt_http_connections %u\n", h->connections - h->evicting);
  OUT("# HELP ibpt_http_connections_evicted_total Idle HTTP connections closed by the daemon: to make room at "
      "the cap (full), or idle too long (idle).\n# TYPE ibpt_http_connections_evicted_total counter\n"
      "ibpt_http_connections_evicted_total{reason=\"full\"} %llu\n"
      "ibpt_http_connections_evicted_total{reason=\"idle\"} %llu\n",
      (unsigned long long)h->evicted_full, (unsigned long long)h->evicted_idle);
  OUT("# HELP ibpt_imports_total Submissions read by import children, by outcome.\n"
      "# TYPE ibpt_imports_total counter\n");
  for (int o = 0; o < IMPORT_OUTCOMES; o++)
    OUT("ibpt_imports_total{outcome=\"%s\"} %llu\n", g_import_outcome_names[o],
        (unsigned long long)g_import_outcomes[o]);
  OUT("# HELP ibpt_imports Imports running and waiting (submissions; running counts recompiles too).\n"
      "# TYPE ibpt_imports gauge\n"
      "ibpt_imports{state=\"running\"} %u\nibpt_imports{state=\"queued\"} %u\n", d->imports_running,
      d->import_queued);
  uint32_t rq, rr;
  recompile_counts(d, &rq, &rr);
  OUT("# HELP ibpt_recompiles Stored jobs' scenes of an old blob version being recompiled, and waiting.\n"
      "# TYPE ibpt_recompiles gauge\nibpt_recompiles{state=\"running\"} %u\nibpt_recompiles{state=\"queued\"} %u\n",
      rr, rq);
  uint64_t db_batches, db_writes, db_waiting;
  store_rows_stats(d, &db_batches, &db_writes, &db_waiting);
  OUT("# HELP ibpt_db_writes_total Database writes queued (job rows, logs, admin states, id counters).\n"
      "# TYPE ibpt_db_writes_total counter\nibpt_db_writes_total %llu\n"
      "# HELP ibpt_db_write_batches_total Transactions committing them (in the thread pool).\n"
      "# TYPE ibpt_db_write_batches_total counter\nibpt_db_write_batches_total %llu\n"
      "# HELP ibpt_db_writes_waiting Database writes queued or being committed.\n"
      "# TYPE ibpt_db_writes_waiting gauge\nibpt_db_writes_waiting %llu\n",
      (unsigned long long)db_writes, (unsigned long long)db_batches, (unsigned long long)db_waiting);
  OUT("# HELP ibpt_devices Devices by state.\n# TYPE ibpt_devices gauge\n");
  OUT("ibpt_devices{state=\"busy\"} %u\nibpt_devices{state=\"idle\"} %u\nibpt_devices{state=\"failed\"} %u\n",
      busy, idle, failed);
  OUT("# HELP ibpt_results_total Results merged.\n# TYPE ibpt_results_total counter\nibpt_results_total %llu\n",
      (unsigned long long)d->results_total);
  OUT("# HELP ibpt_results_dropped_total Duplicate or stale results dropped.\n# TYPE ibpt_results_dropped_total counter\n"
      "ibpt_results_dropped_total %llu\n", (unsigned long long)d->duplicates_total);
  OUT("# HELP ibpt_workers_dropped_total Workers dropped.\n# TYPE ibpt_workers_dropped_total counter\n"
      "ibpt_workers_dropped_total %llu\n", (unsigned long long)d->dropped_workers);
  OUT("# HELP ibpt_worker_bytes_received_total Bytes from workers.\n# TYPE ibpt_worker_bytes_received_total counter\n"
      "ibpt_worker_bytes_received_total %llu\n", (unsigned long long)d->bytes_in);
  OUT("# HELP ibpt_worker_bytes_sent_total Bytes to workers.\n# TYPE ibpt_worker_bytes_sent_total counter\n"
      "ibpt_worker_bytes_sent_total %llu\n", (unsigned long long)d->bytes_out);
  unsigned running, queued, cached;
  uint64_t encodes;
  images_stats(d, &running, &queued, &cached, &encodes);
  OUT("# HELP ibpt_memory_budget_bytes --memory-budget.\n# TYPE ibpt_memory_budget_bytes gauge\n"
      "ibpt_memory_budget_bytes %llu\n", (unsigned long long)d->memory_budget);
  OUT("# HELP ibpt_memory_bytes Bytes counted against the budget.\n# TYPE ibpt_memory_bytes gauge\n"
      "ibpt_memory_bytes{use=\"jobs\"} %llu\nibpt_memory_bytes{use=\"images\"} %llu\n",
      (unsigned long long)jobs_memory(d), (unsigned long long)images_memory(d));
  OUT("# HELP ibpt_image_encodes Image encodes by state.\n# TYPE ibpt_image_encodes gauge\n"
      "ibpt_image_encodes{state=\"running\"} %u\nibpt_image_encodes{state=\"queued\"} %u\n"
      "ibpt_image_encodes{state=\"cached\"} %u\n", running, queued, cached);
  OUT("# HELP ibpt_image_encodes_total Image encodes started (a cached image costs none).\n"
      "# TYPE ibpt_image_encodes_total counter\nibpt_image_encodes_total %llu\n", (unsigned long long)encodes);
  /* No label takes a job's id: the series would grow with every job ever
   * submitted (per-job counts are in /api/v1/jobs). */
  n += workers_metrics(d, b + (n < cap ? n : cap), n < cap ? cap - n : 0);
  n += ops_metrics(d, b + (n < cap ? n : cap), n < cap ? cap - n : 0);
#undef OUT
  if (n >= cap) n = cap - 1;
  send_body(req, 200, "text/plain; version=0.0.4", b, n);
  free(b);
  return 0;
}

static int is_method(h2o_req_t *req, const char *m) {
  return h2o_memis(req->method.base, req->method.len, m, strlen(m));
}

/* The caller's role from "Authorization: Bearer TOKEN"; AUTH_NONE when
 * missing or unknown. */
static auth_role_t request_role(daemon_t *d, h2o_req_t *req) {
  ssize_t i = h2o_find_header(&req->headers, H2O_TOKEN_AUTHORIZATION, -1);
  if (i < 0) return AUTH_NONE;
  h2o_iovec_t v = req->headers.entries[i].value;
  if (v.len < 7 || strncasecmp(v.base, "Bearer ", 7) != 0) return AUTH_NONE;
  const auth_entry_t *e = auth_check(&d->auth, v.base + 7, v.len - 7);
  return e ? e->role : AUTH_NONE;
}

/* 401 without a valid token, 403 for a role that may not do this; the
 * answers say nothing about which tokens exist. */
static int deny(h2o_req_t *req, auth_role_t have) {
  if (have == AUTH_NONE) {
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_WWW_AUTHENTICATE, NULL,
                   H2O_STRLIT("Bearer realm=\"ibpt\""));
    return send_error(req, IBPT_EAUTH, "authentication required: send Authorization: Bearer TOKEN");
  }
  return send_error(req, IBPT_EPERM, "forbidden: this token's role may not do that");
}

/* 1 if the client may make one more request now. */
/* FNV-1a of a peer's address without the port. */
static uint64_t addr_key(const struct sockaddr_storage *sa, size_t n) {
  uint64_t key = 1469598103934665603ull;
  const unsigned char *p = (const unsigned char *)sa;
  size_t off = sa->ss_family == AF_INET6 ? offsetof(struct sockaddr_in6, sin6_addr) : offsetof(struct sockaddr_in, sin_addr);
  size_t len = sa->ss_family == AF_INET6 ? 16 : 4;
  if (n < off + len) len = 0;
  for (size_t i = 0; i < len; i++) key = (key ^ p[off + i]) * 1099511628211ull;
  return key;
}

static int rate_ok(daemon_t *d, h2o_req_t *req) {
  http_t *h = d->http;
  if (d->rate_limit <= 0) return 1;
  struct sockaddr_storage sa;
  memset(&sa, 0, sizeof(sa));
  req->conn->callbacks->get_peername(req->conn, (struct sockaddr *)&sa);
  return rate_take(&h->rates, (struct sockaddr *)&sa, d->rate_limit, daemon_now_ms(d));
}

/* Whether `have` may do what needs `need` (workers only use their port). */
static int allowed(auth_role_t have, auth_role_t need) {
  return have != AUTH_NONE && have != AUTH_WORKER && have >= need;
}

static int on_req(h2o_handler_t *self, h2o_req_t *req) {
  daemon_t *d = ((handler_t *)self)->d;
  conn_count_request(d->http, req->conn, +1); /* until its end (on_request_done): not idle */
  /* The path without the query. */
  char path[512];
  size_t plen = req->path_normalized.len;
  if (plen >= sizeof(path)) return send_error(req, IBPT_ETOOLONG, "path: longer than %zu bytes", sizeof(path) - 1);
  memcpy(path, req->path_normalized.base, plen);
  path[plen] = '\0';
  int get = is_method(req, "GET") || is_method(req, "HEAD"), post = is_method(req, "POST");
  int del = is_method(req, "DELETE");

  int takes_query = !strcmp(path, "/api/v1/jobs") && (post || get);
  takes_query |= !strncmp(path, "/api/v1/jobs/", 13) && strstr(path, "/image.") != NULL;
  takes_query |= !strncmp(path, "/api/v1/jobs/", 13) && plen > 9 && !strcmp(path + plen - 9, "/priority");
  takes_query |= !strncmp(path, "/api/v1/jobs/", 13) && plen > 9 && !strcmp(path + plen - 9, "/continue");
  if (!strcmp(path, "/healthz")) {
    if (!get) return send_error(req, IBPT_EMETHOD, "method: /healthz takes GET");
    query_t q;
    if (query_parse(req, no_keys, &q) != 0) return 0;
    send_body(req, 200, "text/plain", "ok\n", 3);
    return 0;
  }
  if (!rate_ok(d, req)) {
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_RETRY_AFTER, NULL, H2O_STRLIT("1"));
    return send_error(req, IBPT_ERATE, "rate limit: more than %g requests per second from this address", d->rate_limit);
  }
  /* The page and the event stream check their own tokens (events.c, web.c). */
  if (web_route(d, req, path) == 0 || events_route(d, req, path) == 0) return 0;
  /* Everything but the health check needs a token: reading needs read,
   * changing needs submit. */
  auth_role_t role = request_role(d, req);
  if (!allowed(role, post || del ? AUTH_SUBMIT : AUTH_READ)) return deny(req, role);
  if (!takes_query) {
    query_t q;
    if (query_parse(req, no_keys, &q) != 0) return 0;
  }
  if (!strcmp(path, "/metrics")) {
    if (!get) return send_error(req, IBPT_EMETHOD, "method: /metrics takes GET");
    return route_metrics(d, req);
  }
  if (!strncmp(path, "/api/v1/workers/", 16)) {
    if (!allowed(role, AUTH_ADMIN)) return deny(req, role);
    char msg[256];
    pending_t *p = pending_new(d, req);
    if (!p) return send_error(req, IBPT_ENOMEM, "out of memory");
    int st = ops_worker_action(d, path + 16, post, worker_answered, p, msg, sizeof(msg));
    if (st) {
      p->token->p = NULL;
      free(p);
      return send_error(req, st, "%s", msg);
    }
    return 0;
  }
  if (!strcmp(path, "/api/v1/workers")) {
    if (!get) return send_error(req, IBPT_EMETHOD, "method: /api/v1/workers takes GET");
    send_json(req, 200, workers_json(d));
    return 0;
  }
  if (!strcmp(path, "/api/v1/jobs")) {
    if (post) return route_submit(d, req);
    if (!get) return send_error(req, IBPT_EMETHOD, "method: /api/v1/jobs takes GET or POST");
    return route_list(d, req);
  }
  if (!strncmp(path, "/api/v1/jobs/", 13)) {
    const char *rest = path + 13;
    /* The id: the segment up to the next '/', all decimal digits, at
     * most 2^64 - 1; anything else is a malformed id (400 naming it),
     * not a route that does not exist. */
    size_t seg = strcspn(rest, "/");
    unsigned long long id = 0;
    int ok = seg > 0 && seg <= 20;
    for (size_t i = 0; ok && i < seg; i++) {
      unsigned digit = (unsigned)(rest[i] - '0');
      if (digit > 9 || id > (ULLONG_MAX - digit) / 10) ok = 0;
      else id = id * 10 + digit;
    }
    if (!ok)
      return send_error(req, IBPT_EINVAL, "job: \"%.*s%s\" is not a job id (a decimal number of a job or animation)",
                        (int)(seg > 64 ? 64 : seg), rest, seg > 64 ? "..." : "");
    char *end = (char *)rest + seg;
    job_t *j = job_find(d, id);
    if (!j && frames_group_exists(d, id)) {
      /* An animation: GET/DELETE it, its actions, or a frame's routes. */
      if (!strncmp(end, "/frames/", 8)) {
        char *fe;
        long f = strtol(end + 8, &fe, 10);
        if (fe == end + 8 || (*fe && *fe != '/') || !(j = frames_job(d, id, (int32_t)f)) || labs(f) > IBPT_FRAME_MAX)
          return send_error(req, IBPT_ENOTFOUND, "animation %llu: no frame \"%.16s\"", id, end + 8);
        end = fe; /* the frame's job routes */
      } else {
        return route_group(d, req, id, end, get, post, del);
      }
    }
    if (!j) return send_error(req, IBPT_ENOTFOUND, "job %llu: no such job", id);
    if (!*end && del) {
      if (job_delete(d, j)) { /* gone */
        send_body(req, 204, "application/json", "", 0);
        return 0;
      }
      send_json(req, 202, job_json(d, j)); /* forgotten once its end is durable */
      return 0;
    }
    if (!*end) {
      if (!get) return send_error(req, IBPT_EMETHOD, "method: a job takes GET or DELETE");
      send_json(req, 200, job_json(d, j));
      return 0;
    }
    if (!strcmp(end, "/cancel")) {
      if (!post) return send_error(req, IBPT_EMETHOD, "method: cancel takes POST");
      job_cancel(d, j);
      send_json(req, 200, job_json(d, j));
      return 0;
    }
    if (!strcmp(end, "/pause") || !strcmp(end, "/resume")) {
      int pause = end[1] == 'p';
      if (!post) return send_error(req, IBPT_EMETHOD, "method: %s takes POST", end + 1);
      return route_change(d, req, &j, 1, 0, pause ? JOB_CHANGE_PAUSE : JOB_CHANGE_RESUME, 0);
    }
    if (!strcmp(end, "/priority")) {
      if (!post) return send_error(req, IBPT_EMETHOD, "method: priority takes POST");
      int64_t x;
      if (priority_query(req, &x) != 0) return 0;
      return route_change(d, req, &j, 1, 0, JOB_CHANGE_PRIORITY, (int32_t)x);
    }
    if (!strcmp(end, "/continue")) {
      if (!post) return send_error(req, IBPT_EMETHOD, "method: continue takes POST");
      return route_continue(d, req, j);
    }
    if (!strcmp(end, "/log")) {
      if (!get) return send_error(req, IBPT_EMETHOD, "method: a job's log takes GET");
      send_json(req, 200, jobinfo_log_json(d, j));
      return 0;
    }
    if (!strcmp(end, "/image.exr") || !strcmp(end, "/image.png")) {
      if (!get) return send_error(req, IBPT_EMETHOD, "method: images take GET");
      return route_image(d, req, j, end[7] == 'p');
    }
    return send_error(req, IBPT_ENOTFOUND, "path: no route %s", path);
  }
  return send_error(req, IBPT_ENOTFOUND, "path: no route %s (see /api/v1)", path);
}

/* ---- the listener ---- */

/* h2o takes the handle's data pointer for itself, so a connection keeps
 * its owner beside the handle (the handle first, so the close callback can
 * find the whole). */
struct http_conn {
  uv_tcp_t tcp;
  http_t *h;
  int bucket; /* index in h->addr_connections, -1 if not counted */
  h2o_socket_t *sock; /* h2o's socket over `tcp` (NULL until handed to h2o) */
  unsigned inflight;  /* requests being answered */
  uint64_t idle_ms;   /* loop time it last became idle (accepted, or its last request answered) */
  int evicted;        /* shut down; h2o closes it */
  uint64_t spared_ms; /* loop time until which it is not taken to make room (it was receiving) */
  http_conn_t *prev, *next;
};

static void on_conn_close(uv_handle_t *handle) {
  http_conn_t *c = (http_conn_t *)handle;
  http_t *h = c->h;
  if (h->connections) h->connections--;
  if (c->bucket >= 0 && h->addr_connections[c->bucket]) h->addr_connections[c->bucket]--;
  if (c->evicted && h->evicting) h->evicting--;
  if (c->sock) { /* linked */
    if (c->prev) c->prev->next = c->next;
    else h->conns = c->next;
    if (c->next) c->next->prev = c->prev;
    else h->conns_tail = c->prev;
  }
  free(c);
}

/* The open connection under h2o's connection `conn`, or NULL. */
static http_conn_t *conn_of(http_t *h, h2o_conn_t *conn) {
  h2o_socket_t *sock = conn && conn->callbacks->get_socket ? conn->callbacks->get_socket(conn) : NULL;
  if (!sock) return NULL;
  for (http_conn_t *c = h->conns; c; c = c->next)
    if (c->sock == sock) return c;
  return NULL;
}

/* A request of `conn` starts (+1) or ends (-1). */
static void conn_count_request(http_t *h, h2o_conn_t *conn, int delta) {
  http_conn_t *c = conn_of(h, conn);
  if (!c) return;
  if (delta > 0) {
    c->inflight++;
  } else if (c->inflight && --c->inflight == 0) {
    c->idle_ms = uv_now(c->tcp.loop);
  }
}

/* Closes an idle connection: its socket is shut down, so h2o reads the end
 * of the stream and closes it itself (never freed under h2o's feet). */
static void conn_evict(http_conn_t *c) {
  uv_os_fd_t fd;
  c->evicted = 1;
  c->h->evicting++;
  if (uv_fileno((uv_handle_t *)&c->tcp, &fd) == 0) shutdown(fd, SHUT_RDWR);
}

/* The connection to make room with: an idle one (those answering a
 * request are never evicted) of the address holding the most connections
 * (a flood's, not a client's that holds one or two), the one idle the
 * longest among those; NULL when none is idle. */
static http_conn_t *conn_victim(http_t *h, uint64_t now) {
  http_conn_t *best = NULL;
  unsigned best_n = 0;
  for (http_conn_t *c = h->conns; c; c = c->next) {
    if (c->inflight || c->evicted || c->spared_ms > now) continue;
    unsigned n = c->bucket >= 0 ? h->addr_connections[c->bucket] : 0;
    if (!best || n > best_n || (n == best_n && c->idle_ms < best->idle_ms)) {
      best = c;
      best_n = n;
    }
  }
  return best;
}

/* The kernel's count of milliseconds since the connection last received
 * data (UINT64_MAX when unknown) and of the data segments it received. */
static uint64_t conn_quiet_ms(http_conn_t *c, uint32_t *segments) {
  /* glibc's struct tcp_info stops before the kernel's later fields (Linux
   * 4.6 and newer fill them; an older kernel's shorter answer leaves
   * `segments` unknown: taken as many). */
  struct tcp_info_more {
    struct tcp_info base;
    uint64_t pacing_rate, max_pacing_rate, bytes_acked, bytes_received;
    uint32_t segs_out, segs_in, notsent_bytes, min_rtt, data_segs_in;
  } ti;
  uv_os_fd_t fd;
  socklen_t len = sizeof(ti);
  memset(&ti, 0, sizeof(ti));
  *segments = UINT32_MAX;
  if (uv_fileno((uv_handle_t *)&c->tcp, &fd) != 0 || getsockopt(fd, IPPROTO_TCP, TCP_INFO, &ti, &len) != 0)
    return UINT64_MAX;
  if (len >= offsetof(struct tcp_info_more, data_segs_in) + sizeof(ti.data_segs_in)) *segments = ti.data_segs_in;
  return ti.base.tcpi_last_data_recv;
}

/* Whether the connection is receiving a request still: data within the
 * last HTTP_ACTIVE_MS, and more than one segment of it (a connection that
 * sent nothing, or one packet of a request and then nothing, is idle). */
static int conn_receiving(http_conn_t *c) {
  uint32_t segs;
  uint64_t quiet = conn_quiet_ms(c, &segs);
  return quiet < HTTP_ACTIVE_MS && segs >= 2;
}

/* Nothing received for HTTP_REQ_TIMEOUT_MS (the sweep's backstop). */
static int quiet_enough(http_conn_t *c) {
  uint32_t segs;
  return conn_quiet_ms(c, &segs) > HTTP_REQ_TIMEOUT_MS;
}

/* Every HTTP_SWEEP_MS: connections idle too long are closed. */
static void on_sweep(uv_timer_t *t) {
  http_t *h = t->data;
  uint64_t now = uv_now(t->loop);
  for (http_conn_t *c = h->conns; c; c = c->next)
    if (!c->inflight && !c->evicted && now - c->idle_ms > HTTP_IDLE_MAX_MS && quiet_enough(c)) {
      conn_evict(c);
      h->evicted_idle++;
    }
}

static void on_accept(uv_stream_t *listener, int status) {
  http_t *h = listener->data;
  if (status != 0) return;
  http_conn_t *c = calloc(1, sizeof(*c));
  if (!c) return;
  c->h = h;
  uv_tcp_init(listener->loop, &c->tcp);
  h->connections++;
  c->bucket = -1;
  if (uv_accept(listener, (uv_stream_t *)&c->tcp) != 0 || h->d->shutting_down) {
    uv_close((uv_handle_t *)&c->tcp, on_conn_close);
    return;
  }
  /* At the cap the connection idle the longest makes room (a flood of
   * idle or half-sent connections cannot turn real clients away); when
   * every one is answering a request, the new one is refused. Connections
   * being evicted do not count: they are gone by the next iteration. */
  if (h->connections - h->evicting > h->d->max_connections) {
    uint64_t now = uv_now(listener->loop);
    http_conn_t *idle = NULL;
    for (int k = 0; k < HTTP_VICTIM_TRIES; k++) {
      http_conn_t *v = conn_victim(h, now);
      if (!v) break;
      if (!idle) idle = v; /* the first, should all be receiving */
      if (!conn_receiving(v)) {
        idle = v;
        break;
      }
      v->spared_ms = now + HTTP_ACTIVE_MS;
    }
    if (!idle) {
      uv_close((uv_handle_t *)&c->tcp, on_conn_close);
      return;
    }
    conn_evict(idle);
    h->evicted_full++;
  }
  /* One address may hold only a share of the connections, so that one
   * client holding many cannot lock the others out. */
  struct sockaddr_storage sa;
  int salen = sizeof(sa);
  memset(&sa, 0, sizeof(sa));
  if (uv_tcp_getpeername(&c->tcp, (struct sockaddr *)&sa, &salen) == 0) {
    int b = (int)(addr_key(&sa, (size_t)salen) % HTTP_ADDR_BUCKETS);
    if (h->addr_connections[b] >= HTTP_MAX_PER_ADDR) {
      uv_close((uv_handle_t *)&c->tcp, on_conn_close);
      return;
    }
    c->bucket = b;
    h->addr_connections[b]++;
  }
  h2o_socket_t *sock = h2o_uv_socket_create((uv_stream_t *)&c->tcp, on_conn_close);
  c->sock = sock;
  c->idle_ms = uv_now(listener->loop);
  c->prev = h->conns_tail;
  if (h->conns_tail) h->conns_tail->next = c;
  else h->conns = c;
  h->conns_tail = c;
  h2o_accept(&h->accept_ctx, sock);
}

/* A TLS server context from a PEM certificate chain and key: TLS 1.2 or
 * newer, HTTP/2 and HTTP/1.1 offered through ALPN. */
static SSL_CTX *tls_context(const char *cert, const char *key, ibpt_diag_t *diag) {
  SSL_CTX *ctx = SSL_CTX_new(TLS_server_method());
  if (!ctx) {
    ibpt_diag_set(diag, IBPT_EIO, "TLS: cannot create a context");
    return NULL;
  }
  SSL_CTX_set_min_proto_version(ctx, TLS1_2_VERSION);
  if (SSL_CTX_use_certificate_chain_file(ctx, cert) != 1) {
    ibpt_diag_set(diag, IBPT_EIO, "--tls-cert: cannot load a PEM certificate chain from %s", cert);
    SSL_CTX_free(ctx);
    return NULL;
  }
  if (SSL_CTX_use_PrivateKey_file(ctx, key, SSL_FILETYPE_PEM) != 1 || SSL_CTX_check_private_key(ctx) != 1) {
    ibpt_diag_set(diag, IBPT_EIO, "--tls-key: cannot load %s, or it does not match the certificate", key);
    SSL_CTX_free(ctx);
    return NULL;
  }
  h2o_ssl_register_alpn_protocols(ctx, h2o_http2_alpn_protocols);
  return ctx;
}

/* Every request's end (h2o's access-log hook): its duration into the
 * histogram, and an access-log line at debug level. */
typedef struct {
  h2o_logger_t super;
  daemon_t *d;
} request_logger_t;

static void on_request_done(h2o_logger_t *self, h2o_req_t *req) {
  daemon_t *d = ((request_logger_t *)self)->d;
  int64_t us = 0;
  if (!h2o_time_compute_duration(req, &us)) {
    struct timeval now;
    gettimeofday(&now, NULL);
    us = h2o_timeval_is_null(&req->timestamps.request_begin_at) ? 0
                                                               : h2o_timeval_subtract(&req->timestamps.request_begin_at, &now);
  }
  ops_count_request(d, (double)us / 1e6);
  conn_count_request(d->http, req->conn, -1);
  if (ibpt_log_enabled(IBPT_LOG_DEBUG))
    ibpt_log_line(IBPT_LOG_DEBUG, NULL, "http %.*s %.*s %d %.3f ms", (int)(req->method.len > 16 ? 16 : req->method.len),
             req->method.base, (int)(req->path_normalized.len > 200 ? 200 : req->path_normalized.len), req->path_normalized.base, req->res.status,
             (double)us / 1000.0);
}

int http_listen(daemon_t *d, const char *host, int port, ibpt_diag_t *diag) {
  http_t *h = calloc(1, sizeof(*h));
  if (!h) return IBPT_ENOMEM;
  h->d = d;
  d->http = h;
  uint64_t seed;
  if (RAND_bytes((unsigned char *)&seed, sizeof(seed)) != 1) seed = (uint64_t)uv_hrtime();
  rate_init(&h->rates, seed);
  h2o_config_init(&h->config);
  h->config.max_request_entity_size = d->max_upload;
  h->config.http1.req_timeout = HTTP_REQ_TIMEOUT_MS;
  h->config.http2.idle_timeout = HTTP_REQ_TIMEOUT_MS;
  h->config.handshake_timeout = HTTP_REQ_TIMEOUT_MS;
  h->config.server_name = h2o_iovec_init(H2O_STRLIT("ibpt-daemon"));
  h2o_hostconf_t *hc = h2o_config_register_host(&h->config, h2o_iovec_init(H2O_STRLIT("default")), 65535);
  h2o_pathconf_t *pc = h2o_config_register_path(hc, "/", 0);
  handler_t *hd = (handler_t *)h2o_create_handler(pc, sizeof(*hd));
  hd->super.on_req = on_req;
  hd->d = d;
  request_logger_t *lg = (request_logger_t *)h2o_create_logger(pc, sizeof(*lg));
  lg->super.log_access = on_request_done;
  lg->d = d;
  h2o_context_init(&h->ctx, d->loop, &h->config);
  h->accept_ctx.ctx = &h->ctx;
  h->accept_ctx.hosts = h->config.hosts;
  if (d->tls_cert) {
    h->accept_ctx.ssl_ctx = tls_context(d->tls_cert, d->tls_key, diag);
    if (!h->accept_ctx.ssl_ctx) return IBPT_EIO;
  }

  int rc = ibpt_listen(d->loop, &h->listener, host, port, 128, on_accept, d->http_addr, sizeof(d->http_addr),
                       "--http", diag);
  h->listener.data = h;
  if (rc == 0) {
    uv_timer_init(d->loop, &h->sweep);
    h->sweep.data = h;
    uv_timer_start(&h->sweep, on_sweep, HTTP_SWEEP_MS, HTTP_SWEEP_MS);
    uv_unref((uv_handle_t *)&h->sweep);
  }
  return rc;
}

void http_close(daemon_t *d) {
  http_t *h = d->http;
  if (!h) return;
  if (!uv_is_closing((uv_handle_t *)&h->listener)) uv_close((uv_handle_t *)&h->listener, NULL);
  if (uv_is_active((uv_handle_t *)&h->sweep) && !uv_is_closing((uv_handle_t *)&h->sweep))
    uv_close((uv_handle_t *)&h->sweep, NULL);
  h2o_context_request_shutdown(&h->ctx);
}
