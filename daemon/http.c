/*
 * The client port: HTTP through h2o on the daemon's libuv loop (no
 * hand-written HTTP parsing). Routes are in docs/http-api.md. Requests
 * that need blocking work (a submission's scene, an image's encoding) go
 * to the thread pool and answer from the after-work callback; a request
 * whose client has gone by then is noticed through a pool-owned token.
 */
#include <h2o.h>
#include <h2o/socket/uv-binding.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "ibpt/image.h"
#include "ibpt/scene.h"
#include "internal.h"
#include "submit.h"

/* Seconds a client may take to send a request, and idle keep-alive time:
 * a stalled client is cut off while others are served. */
#define HTTP_REQ_TIMEOUT_MS 10000

/* Request-rate limit per client address: a token bucket of `rate`
 * requests per second holding up to two seconds' worth. Buckets live in a
 * fixed table indexed by a hash of the address (a collision shares one). */
#define RATE_BUCKETS 4096

typedef struct {
  uint64_t key;
  double tokens;
  uint64_t last_ms;
} rate_bucket_t;

typedef struct {
  h2o_globalconf_t config;
  h2o_context_t ctx;
  rate_bucket_t buckets[RATE_BUCKETS];
  h2o_accept_ctx_t accept_ctx;
  uv_tcp_t listener;
  daemon_t *d;
  unsigned connections;
  uint64_t image_counter;
} http_t;

typedef struct {
  h2o_handler_t super;
  daemon_t *d;
} handler_t;

/* ---- responses ---- */

static void send_body(h2o_req_t *req, int status, const char *ctype, const char *body, size_t len) {
  req->res.status = status;
  req->res.reason = status == 200 ? "OK" : status == 201 ? "Created" : "Error";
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

static int send_error(h2o_req_t *req, int status, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int send_error(h2o_req_t *req, int status, const char *fmt, ...) {
  char msg[600];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(msg, sizeof(msg), fmt, ap);
  va_end(ap);
  cJSON *o = cJSON_CreateObject();
  cJSON_AddStringToObject(o, "error", msg);
  send_json(req, status, o);
  return 0;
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
  int32_t priority;
  double time_limit;
  /* image */
  image_snapshot_t *snap;
  int png;
  float exposure;
  char path[700];
  ibpt_buf_t out;
  int err;
  ibpt_diag_t diag;
  pending_t *next_import; /* in the daemon's queue of imports waiting */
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

static cJSON *job_json(daemon_t *d, const job_t *j) {
  cJSON *o = cJSON_CreateObject();
  char id[32];
  snprintf(id, sizeof(id), "%llu", (unsigned long long)j->id);
  cJSON_AddStringToObject(o, "id", id);
  cJSON_AddStringToObject(o, "name", j->name);
  cJSON_AddStringToObject(o, "state", job_state_name(j->state));
  cJSON_AddStringToObject(o, "technique", j->technique == 0 ? "pt" : j->technique == 1 ? "lt" : "ibpt");
  cJSON *ratio = cJSON_AddArrayToObject(o, "ratio");
  cJSON_AddItemToArray(ratio, cJSON_CreateNumber(j->ratio[0]));
  cJSON_AddItemToArray(ratio, cJSON_CreateNumber(j->ratio[1]));
  cJSON_AddNumberToObject(o, "priority", j->priority);
  cJSON_AddNumberToObject(o, "width", j->width);
  cJSON_AddNumberToObject(o, "height", j->height);
  cJSON_AddNumberToObject(o, "seed", j->seed);
  uint32_t target = 0;
  for (int t = 0; t < 2; t++)
    if (j->ratio[t] && j->spp_target[t] != UINT32_MAX && j->spp_target[t] > target) target = j->spp_target[t];
  cJSON_AddNumberToObject(o, "spp_target", target);
  cJSON_AddNumberToObject(o, "spp_target_pt", j->ratio[0] && j->spp_target[0] != UINT32_MAX ? j->spp_target[0] : 0);
  cJSON_AddNumberToObject(o, "spp_target_lt", j->ratio[1] && j->spp_target[1] != UINT32_MAX ? j->spp_target[1] : 0);
  cJSON_AddNumberToObject(o, "time_limit", j->time_limit);
  cJSON_AddNumberToObject(o, "spp_pt", (double)j->merged[0]);
  cJSON_AddNumberToObject(o, "spp_lt", (double)j->merged[1]);
  double elapsed = job_elapsed(d, j);
  /* Running: over the last few seconds; finished: over the whole job. */
  double sps = j->state == JOB_RUNNING ? j->sps_recent : 0;
  if (sps == 0 && elapsed > 0)
    sps = (double)(j->merged[0] + j->merged[1]) * j->width * j->height / elapsed;
  cJSON_AddNumberToObject(o, "samples_per_second", sps);
  cJSON_AddNumberToObject(o, "eta_seconds", job_eta_seconds(j, d));
  cJSON_AddNumberToObject(o, "elapsed_seconds", elapsed);
  cJSON_AddNumberToObject(o, "rays", (double)j->rays);
  cJSON_AddNumberToObject(o, "device_seconds", j->device_seconds);
  cJSON_AddNumberToObject(o, "device_failures", j->device_failures);
  cJSON_AddStringToObject(o, "created", j->created_iso);
  cJSON_AddStringToObject(o, "scene_hash", j->scene_hash);
  if (j->error[0])
    cJSON_AddStringToObject(o, "error", j->error);
  else
    cJSON_AddNullToObject(o, "error");
  cJSON *devs = cJSON_AddArrayToObject(o, "devices");
  for (worker_t *w = d->workers; w; w = w->next) {
    if (w->closing || !w->hello_done) continue;
    for (uint32_t i = 0; i < w->num_devices; i++) {
      const device_t *dv = &w->devices[i];
      if (dv->job != j->id || dv->inflight == 0) continue;
      cJSON *e = cJSON_CreateObject();
      cJSON_AddStringToObject(e, "worker", w->name);
      cJSON_AddNumberToObject(e, "device", dv->index);
      cJSON_AddStringToObject(e, "name", dv->info.name);
      cJSON_AddStringToObject(e, "role", dv->role == 0 ? "pt" : "lt");
      cJSON_AddItemToArray(devs, e);
    }
  }
  return o;
}

static cJSON *workers_json(daemon_t *d) {
  cJSON *o = cJSON_CreateObject();
  cJSON *arr = cJSON_AddArrayToObject(o, "workers");
  uint64_t now = daemon_now_ms(d);
  for (worker_t *w = d->workers; w; w = w->next) {
    if (w->closing || !w->hello_done) continue;
    cJSON *e = cJSON_CreateObject();
    char id[32];
    snprintf(id, sizeof(id), "%llu", (unsigned long long)w->id);
    cJSON_AddStringToObject(e, "id", id);
    cJSON_AddStringToObject(e, "name", w->name);
    cJSON_AddStringToObject(e, "address", w->address);
    cJSON_AddBoolToObject(e, "connected", 1);
    cJSON_AddNumberToObject(e, "last_heartbeat_seconds", (double)(now - w->last_seen_ms) / 1000.0);
    cJSON *devs = cJSON_AddArrayToObject(e, "devices");
    for (uint32_t i = 0; i < w->num_devices; i++) {
      const device_t *dv = &w->devices[i];
      cJSON *x = cJSON_CreateObject();
      cJSON_AddNumberToObject(x, "index", dv->index);
      cJSON_AddStringToObject(x, "name", dv->info.name);
      cJSON_AddStringToObject(x, "vendor", dv->info.vendor);
      cJSON_AddStringToObject(x, "type", dv->info.type);
      cJSON_AddNumberToObject(x, "compute_units", dv->info.compute_units);
      cJSON_AddNumberToObject(x, "memory", (double)dv->info.memory);
      cJSON_AddStringToObject(x, "state", dv->failed ? "failed" : dv->inflight ? "busy" : "idle");
      if (dv->job && dv->inflight) {
        char jid[32];
        snprintf(jid, sizeof(jid), "%llu", (unsigned long long)dv->job);
        cJSON_AddStringToObject(x, "job", jid);
        cJSON_AddStringToObject(x, "role", dv->role == 0 ? "pt" : "lt");
      } else {
        cJSON_AddNullToObject(x, "job");
        cJSON_AddNullToObject(x, "role");
      }
      cJSON_AddNumberToObject(x, "samples_per_second", dv->samples_per_second);
      cJSON_AddItemToArray(devs, x);
    }
    cJSON_AddItemToArray(arr, e);
  }
  return o;
}

/* ---- query parameters ---- */

/* Finds `key` in the query string; copies its (undecoded) value. */
static int query_get(h2o_req_t *req, const char *key, char *out, size_t cap) {
  if (req->query_at == SIZE_MAX) return 0;
  const char *q = req->path.base + req->query_at + 1, *end = req->path.base + req->path.len;
  size_t klen = strlen(key);
  while (q < end) {
    const char *amp = memchr(q, '&', (size_t)(end - q));
    const char *stop = amp ? amp : end;
    if ((size_t)(stop - q) > klen && !memcmp(q, key, klen) && q[klen] == '=') {
      size_t n = (size_t)(stop - q) - klen - 1;
      if (n >= cap) return -1;
      memcpy(out, q + klen + 1, n);
      out[n] = '\0';
      /* Undo %XX and '+' for names. */
      char *r = out, *w = out;
      while (*r) {
        if (*r == '%' && r[1] && r[2]) {
          char hex[3] = {r[1], r[2], 0};
          *w++ = (char)strtol(hex, NULL, 16);
          r += 3;
        } else {
          *w++ = *r == '+' ? ' ' : *r;
          r++;
        }
      }
      *w = '\0';
      return 1;
    }
    q = stop + 1;
  }
  return 0;
}

static int query_u32(h2o_req_t *req, const char *key, uint32_t lo, uint32_t hi, uint32_t *out) {
  char v[32];
  int got = query_get(req, key, v, sizeof(v));
  if (got <= 0) return got;
  char *e;
  unsigned long long x = strtoull(v, &e, 10);
  if (!v[0] || *e || v[0] == '-' || x < lo || x > hi) return -1;
  *out = (uint32_t)x;
  return 1;
}

/* ---- routes ---- */

static void submit_work(uv_work_t *w) { submit_prepare(&((pending_t *)w->data)->sub); }

/*
 * The HTTP status of a failed submission: the scene's own errors 400 (413
 * when a cap is exceeded); what the submission did to its importer (a
 * crash, the CPU or memory limit, a bogus answer) 422; a busy machine
 * (wall clock out with CPU time left) 503; a failure to start one 500.
 */
static int submit_status(const submit_work_t *s) {
  switch (s->outcome) {
  case IMPORT_REFUSED:
    return s->err == IBPT_ETOOBIG ? 413 : 400;
  case IMPORT_CRASHED:
  case IMPORT_CPU:
  case IMPORT_MEMORY:
  case IMPORT_BADOUTPUT:
    return 422;
  case IMPORT_TIMEOUT:
    return 503;
  default:
    return 500;
  }
}

static void submit_after(uv_work_t *w, int status);

/* Imports by how they ended, for /metrics (loop thread only). */
#define IMPORT_OUTCOMES (IMPORT_INTERNAL + 1)
static uint64_t g_import_outcomes[IMPORT_OUTCOMES];
static const char *const g_import_outcome_names[IMPORT_OUTCOMES] = {
    "ok", "refused", "crashed", "cpu_limit", "memory_cap", "timeout", "bad_output", "internal"};

/* Starts queued imports while fewer than --import-jobs run. */
static void imports_start(daemon_t *d) {
  while (d->import_queue && d->imports_running < d->import_jobs) {
    pending_t *p = d->import_queue;
    d->import_queue = p->next_import;
    d->import_queued--;
    if (!p->req) { /* the client went away while it waited */
      free(p->sub.body);
      free(p);
      continue;
    }
    if (uv_queue_work(d->loop, &p->work, submit_work, submit_after) != 0) {
      h2o_req_t *req = pending_take_req(p);
      send_error(req, 503, "cannot queue the submission");
      free(p->sub.body);
      free(p);
      continue;
    }
    d->imports_running++;
  }
}

static void submit_after(uv_work_t *w, int status) {
  pending_t *p = w->data;
  daemon_t *d = p->d;
  h2o_req_t *req = pending_take_req(p);
  (void)status;
  d->imports_running--;
  if ((unsigned)p->sub.outcome < IMPORT_OUTCOMES) g_import_outcomes[p->sub.outcome]++;
  if (p->sub.err) {
    if (req) {
      int code = submit_status(&p->sub);
      if (code == 503) h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_RETRY_AFTER, NULL, H2O_STRLIT("10"));
      send_error(req, code, "%s", p->sub.diag.msg);
    }
    free(p->sub.blob);
  } else {
    ibpt_diag_t diag = {{0}};
    const char *name = p->name[0] ? p->name : p->sub.scene_name;
    job_t *j = job_create(d, p->job_id, name, p->sub.blob, p->sub.blob_len, p->technique, p->ratio,
                          p->priority, p->spp, p->time_limit, p->seed, &diag);
    if (!j) {
      if (req) send_error(req, 503, "%s", diag.msg);
    } else {
      fprintf(stderr, "job %llu queued: %s, %ux%u, %s\n", (unsigned long long)j->id, j->name,
              j->width, j->height, j->scene_hash);
      store_put_job(d, j);
      if (req) send_json(req, 201, job_json(d, j));
      scheduler_run(d);
    }
  }
  free(p->sub.body);
  free(p);
  imports_start(d);
}

static int route_submit(daemon_t *d, h2o_req_t *req) {
  if (d->shutting_down) return send_error(req, 503, "the daemon is shutting down");
  pending_t *p = pending_new(d, req);
  if (!p) return send_error(req, 503, "out of memory");
  char v[128];
  int bad = 0;
  p->technique = 2;
  p->ratio[0] = p->ratio[1] = 1;
  p->spp = 64;
  p->seed = 1;
  if (query_get(req, "technique", v, sizeof(v)) > 0) {
    if (!strcmp(v, "pt")) p->technique = 0;
    else if (!strcmp(v, "lt")) p->technique = 1;
    else if (!strcmp(v, "ibpt")) p->technique = 2;
    else bad = send_error(req, 400, "technique: must be pt, lt or ibpt, not \"%s\"", v) + 1;
  }
  if (!bad && query_get(req, "ratio", v, sizeof(v)) > 0) {
    unsigned a, b;
    char tail;
    if (sscanf(v, "%u:%u%c", &a, &b, &tail) != 2 || a < 1 || b < 1 || a > 1000 || b > 1000)
      bad = send_error(req, 400, "ratio: must be PT:LT with integers 1..1000, e.g. 1:1") + 1;
    else {
      p->ratio[0] = a;
      p->ratio[1] = b;
    }
  }
  uint32_t u;
  int r;
  if (!bad && (r = query_u32(req, "spp", 0, 1u << 30, &u)) != 0) {
    if (r < 0) bad = send_error(req, 400, "spp: must be an integer in 0..1073741824") + 1;
    else p->spp = u;
  }
  if (!bad && query_get(req, "time", v, sizeof(v)) > 0) {
    char *e;
    double t = strtod(v, &e);
    if (!v[0] || *e || !(t >= 0 && t <= 1e7)) bad = send_error(req, 400, "time: must be seconds in 0..1e7") + 1;
    else p->time_limit = t;
  }
  if (!bad && p->spp == 0 && p->time_limit == 0)
    bad = send_error(req, 400, "spp: 0 needs a time limit") + 1;
  if (!bad && query_get(req, "priority", v, sizeof(v)) > 0) {
    char *e;
    long pr = strtol(v, &e, 10);
    if (!v[0] || *e || pr < -1000000 || pr > 1000000)
      bad = send_error(req, 400, "priority: must be an integer in -1000000..1000000") + 1;
    else p->priority = (int32_t)pr;
  }
  if (!bad && (r = query_u32(req, "seed", 0, UINT32_MAX, &u)) != 0) {
    if (r < 0) bad = send_error(req, 400, "seed: must be an integer in 0..4294967295") + 1;
    else p->seed = u;
  }
  if (!bad && (r = query_u32(req, "width", 1, IBPT_FILM_MAX, &u)) != 0) {
    if (r < 0) bad = send_error(req, 400, "width: must be an integer in 1..%u", IBPT_FILM_MAX) + 1;
    else p->sub.width = u;
  }
  if (!bad && (r = query_u32(req, "height", 1, IBPT_FILM_MAX, &u)) != 0) {
    if (r < 0) bad = send_error(req, 400, "height: must be an integer in 1..%u", IBPT_FILM_MAX) + 1;
    else p->sub.height = u;
  }
  if (!bad && (p->sub.width == 0) != (p->sub.height == 0))
    bad = send_error(req, 400, "width, height: give both or neither") + 1;
  if (!bad && (r = query_u32(req, "max_depth", 1, IBPT_MAX_DEPTH_LIMIT, &u)) != 0) {
    if (r < 0) bad = send_error(req, 400, "max_depth: must be an integer in 1..%u", IBPT_MAX_DEPTH_LIMIT) + 1;
    else p->sub.max_depth = u;
  }
  if (!bad && (r = query_get(req, "name", p->name, sizeof(p->name))) < 0)
    bad = send_error(req, 400, "name: at most %zu bytes", sizeof(p->name) - 1) + 1;
  if (!bad && req->entity.len == 0) bad = send_error(req, 400, "body: empty; send a scene JSON or a tar bundle") + 1;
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
      bad = send_error(req, 415,
                       "Content-Type: must be application/json, application/x-tar or model/gltf-binary") + 1;
  }
  if (bad) {
    p->token->p = NULL;
    free(p);
    return 0;
  }
  p->job_id = ++d->next_job_id;
  snprintf(p->sub.dir, sizeof(p->sub.dir), "%s/jobs/%llu", d->data_dir, (unsigned long long)p->job_id);
  p->sub.body = malloc(req->entity.len);
  if (!p->sub.body) {
    p->token->p = NULL;
    free(p);
    return send_error(req, 503, "out of memory");
  }
  memcpy(p->sub.body, req->entity.base, req->entity.len);
  p->sub.body_len = req->entity.len;
  p->sub.limits = d->import_limits;
  p->sub.limits.max_bytes = d->max_upload;
  p->sub.limits.max_files = DAEMON_MAX_BUNDLE_FILES;
  if (d->import_queued >= IMPORT_QUEUE_MAX) {
    p->token->p = NULL;
    free(p->sub.body);
    free(p);
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_RETRY_AFTER, NULL, H2O_STRLIT("5"));
    return send_error(req, 503, "%u submissions are being imported and %u wait (--import-jobs; queue of %u): try again",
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

static void image_work(uv_work_t *w) {
  pending_t *p = w->data;
  image_snapshot_t *s = p->snap;
  if (p->png) {
    if (p->exposure != 0) {
      float k = exp2f(p->exposure);
      for (size_t i = 0; i < (size_t)s->width * s->height * 3; i++) s->rgb[i] *= k;
    }
    p->err = ibpt_png_write(p->path, s->width, s->height, s->rgb, 0.0f, &p->diag);
  } else {
    p->err = image_write_exr(s, p->path, &p->diag);
  }
  if (!p->err) p->err = ibpt_file_read(p->path, (size_t)4 << 30, &p->out, &p->diag);
  remove(p->path);
}

static void image_after(uv_work_t *w, int status) {
  pending_t *p = w->data;
  h2o_req_t *req = pending_take_req(p);
  (void)status;
  if (req) {
    if (p->err)
      send_error(req, 500, "%s", p->diag.msg);
    else
      send_body(req, 200, p->png ? "image/png" : "image/x-exr", p->out.base, p->out.len);
  }
  free(p->out.base);
  image_snapshot_free(p->snap);
  free(p);
}

static int route_image(daemon_t *d, h2o_req_t *req, job_t *j, int png) {
  http_t *h = d->http;
  pending_t *p = pending_new(d, req);
  if (!p) return send_error(req, 503, "out of memory");
  p->png = png;
  char v[32];
  if (png && query_get(req, "exposure", v, sizeof(v)) > 0) {
    char *e;
    double x = strtod(v, &e);
    if (!v[0] || *e || !(x > -64 && x < 64)) {
      p->token->p = NULL;
      free(p);
      return send_error(req, 400, "exposure: must be stops in (-64, 64)");
    }
    p->exposure = (float)x;
  }
  p->snap = image_snapshot(d, j);
  if (!p->snap) {
    p->token->p = NULL;
    free(p);
    return send_error(req, 503, "out of memory for the image");
  }
  snprintf(p->path, sizeof(p->path), "%s/tmp/image-%llu.%s", d->data_dir,
           (unsigned long long)++h->image_counter, png ? "png" : "exr");
  if (uv_queue_work(d->loop, &p->work, image_work, image_after) != 0) {
    p->token->p = NULL;
    image_snapshot_free(p->snap);
    free(p);
    return send_error(req, 503, "cannot queue the image");
  }
  return 0;
}

static int route_metrics(daemon_t *d, h2o_req_t *req) {
  size_t cap = 8192 + (size_t)d->num_jobs * 256 + (size_t)d->num_workers * 512;
  char *b = malloc(cap);
  if (!b) return send_error(req, 503, "out of memory");
  size_t n = 0;
#define OUT(...) n += (size_t)snprintf(b + n, n < cap ? cap - n : 0, __VA_ARGS__)
  unsigned counts[6] = {0};
  for (job_t *j = d->jobs; j; j = j->next) counts[j->state]++;
  OUT("# HELP ibpt_jobs Jobs by state.\n# TYPE ibpt_jobs gauge\n");
  for (int s = 0; s < 6; s++) OUT("ibpt_jobs{state=\"%s\"} %u\n", job_state_name((job_state_t)s), counts[s]);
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
  OUT("# HELP ibpt_imports_total Submissions read by import children, by outcome.\n"
      "# TYPE ibpt_imports_total counter\n");
  for (int o = 0; o < IMPORT_OUTCOMES; o++)
    OUT("ibpt_imports_total{outcome=\"%s\"} %llu\n", g_import_outcome_names[o],
        (unsigned long long)g_import_outcomes[o]);
  OUT("# HELP ibpt_imports Imports running and waiting.\n# TYPE ibpt_imports gauge\n"
      "ibpt_imports{state=\"running\"} %u\nibpt_imports{state=\"queued\"} %u\n", d->imports_running,
      d->import_queued);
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
  OUT("# HELP ibpt_job_spp Samples per pixel merged, by job and technique.\n# TYPE ibpt_job_spp gauge\n");
  for (job_t *j = d->jobs; j; j = j->next)
    for (int t = 0; t < 2; t++)
      if (j->ratio[t])
        OUT("ibpt_job_spp{job=\"%llu\",technique=\"%s\"} %llu\n", (unsigned long long)j->id,
            t == 0 ? "pt" : "lt", (unsigned long long)j->merged[t]);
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
    return send_error(req, 401, "authentication required: send Authorization: Bearer TOKEN");
  }
  return send_error(req, 403, "forbidden: this token's role may not do that");
}

/* 1 if the client may make one more request now. */
static int rate_ok(daemon_t *d, h2o_req_t *req) {
  http_t *h = d->http;
  if (d->rate_limit <= 0) return 1;
  struct sockaddr_storage sa;
  memset(&sa, 0, sizeof(sa));
  socklen_t n = req->conn->callbacks->get_peername(req->conn, (struct sockaddr *)&sa);
  uint64_t key = 1469598103934665603ull;
  const unsigned char *p = (const unsigned char *)&sa;
  /* The address without the port. */
  size_t off = sa.ss_family == AF_INET6 ? offsetof(struct sockaddr_in6, sin6_addr) : offsetof(struct sockaddr_in, sin_addr);
  size_t len = sa.ss_family == AF_INET6 ? 16 : 4;
  if (n < off + len) len = 0;
  for (size_t i = 0; i < len; i++) key = (key ^ p[off + i]) * 1099511628211ull;
  rate_bucket_t *b = &h->buckets[key % RATE_BUCKETS];
  uint64_t now = daemon_now_ms(d);
  double cap = 2.0 * d->rate_limit;
  if (b->key != key) {
    b->key = key;
    b->tokens = cap;
    b->last_ms = now;
  }
  b->tokens += (double)(now - b->last_ms) / 1000.0 * d->rate_limit;
  if (b->tokens > cap) b->tokens = cap;
  b->last_ms = now;
  if (b->tokens < 1.0) return 0;
  b->tokens -= 1.0;
  return 1;
}

/* Whether `have` may do what needs `need` (workers only use their port). */
static int allowed(auth_role_t have, auth_role_t need) {
  return have != AUTH_NONE && have != AUTH_WORKER && have >= need;
}

static int on_req(h2o_handler_t *self, h2o_req_t *req) {
  daemon_t *d = ((handler_t *)self)->d;
  /* The path without the query. */
  char path[512];
  size_t plen = req->path_normalized.len;
  if (plen >= sizeof(path)) return send_error(req, 414, "path: longer than %zu bytes", sizeof(path) - 1);
  memcpy(path, req->path_normalized.base, plen);
  path[plen] = '\0';
  int get = is_method(req, "GET") || is_method(req, "HEAD"), post = is_method(req, "POST");

  if (!strcmp(path, "/healthz")) {
    if (!get) return send_error(req, 405, "method: /healthz takes GET");
    send_body(req, 200, "text/plain", "ok\n", 3);
    return 0;
  }
  if (!rate_ok(d, req)) {
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_RETRY_AFTER, NULL, H2O_STRLIT("1"));
    return send_error(req, 429, "rate limit: more than %g requests per second from this address", d->rate_limit);
  }
  /* Everything but the health check needs a token: reading needs read,
   * changing needs submit. */
  auth_role_t role = request_role(d, req);
  if (!allowed(role, post ? AUTH_SUBMIT : AUTH_READ)) return deny(req, role);
  if (!strcmp(path, "/metrics")) {
    if (!get) return send_error(req, 405, "method: /metrics takes GET");
    return route_metrics(d, req);
  }
  if (!strcmp(path, "/api/v1/workers")) {
    if (!get) return send_error(req, 405, "method: /api/v1/workers takes GET");
    send_json(req, 200, workers_json(d));
    return 0;
  }
  if (!strcmp(path, "/api/v1/jobs")) {
    if (post) return route_submit(d, req);
    if (!get) return send_error(req, 405, "method: /api/v1/jobs takes GET or POST");
    cJSON *o = cJSON_CreateObject();
    cJSON *arr = cJSON_AddArrayToObject(o, "jobs");
    /* Newest first. */
    job_t **list = malloc(sizeof(*list) * (d->num_jobs + 1));
    unsigned n = 0;
    for (job_t *j = d->jobs; j && list && n < d->num_jobs; j = j->next) list[n++] = j;
    while (n > 0) cJSON_AddItemToArray(arr, job_json(d, list[--n]));
    free(list);
    send_json(req, 200, o);
    return 0;
  }
  if (!strncmp(path, "/api/v1/jobs/", 13)) {
    const char *rest = path + 13;
    char *end;
    unsigned long long id = strtoull(rest, &end, 10);
    if (end == rest || rest[0] == '-' || rest[0] == '+')
      return send_error(req, 404, "job: \"%.64s\" is not a job id", rest);
    job_t *j = job_find(d, id);
    if (!j) return send_error(req, 404, "job %llu: no such job", id);
    if (!*end) {
      if (!get) return send_error(req, 405, "method: a job takes GET");
      send_json(req, 200, job_json(d, j));
      return 0;
    }
    if (!strcmp(end, "/cancel")) {
      if (!post) return send_error(req, 405, "method: cancel takes POST");
      job_cancel(d, j);
      send_json(req, 200, job_json(d, j));
      return 0;
    }
    if (!strcmp(end, "/image.exr") || !strcmp(end, "/image.png")) {
      if (!get) return send_error(req, 405, "method: images take GET");
      return route_image(d, req, j, end[7] == 'p');
    }
    return send_error(req, 404, "path: no route %s", path);
  }
  return send_error(req, 404, "path: no route %s (see /api/v1)", path);
}

/* ---- the listener ---- */

/* h2o takes the handle's data pointer for itself, so a connection keeps
 * its owner beside the handle (the handle first, so the close callback can
 * find the whole). */
typedef struct {
  uv_tcp_t tcp;
  http_t *h;
} http_conn_t;

static void on_conn_close(uv_handle_t *handle) {
  http_conn_t *c = (http_conn_t *)handle;
  if (c->h->connections) c->h->connections--;
  free(c);
}

static void on_accept(uv_stream_t *listener, int status) {
  http_t *h = listener->data;
  if (status != 0) return;
  http_conn_t *c = calloc(1, sizeof(*c));
  if (!c) return;
  c->h = h;
  uv_tcp_init(listener->loop, &c->tcp);
  h->connections++;
  if (uv_accept(listener, (uv_stream_t *)&c->tcp) != 0 || h->connections > h->d->max_connections ||
      h->d->shutting_down) {
    uv_close((uv_handle_t *)&c->tcp, on_conn_close);
    return;
  }
  h2o_socket_t *sock = h2o_uv_socket_create((uv_stream_t *)&c->tcp, on_conn_close);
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

int http_listen(daemon_t *d, const char *host, int port, ibpt_diag_t *diag) {
  http_t *h = calloc(1, sizeof(*h));
  if (!h) return IBPT_ENOMEM;
  h->d = d;
  d->http = h;
  char tmp[600];
  snprintf(tmp, sizeof(tmp), "%s/tmp", d->data_dir);
  ibpt_mkdir_p(tmp);
  h2o_config_init(&h->config);
  h->config.max_request_entity_size = d->max_upload;
  h->config.http1.req_timeout = HTTP_REQ_TIMEOUT_MS;
  h->config.server_name = h2o_iovec_init(H2O_STRLIT("ibpt-daemon"));
  h2o_hostconf_t *hc = h2o_config_register_host(&h->config, h2o_iovec_init(H2O_STRLIT("default")), 65535);
  h2o_pathconf_t *pc = h2o_config_register_path(hc, "/", 0);
  handler_t *hd = (handler_t *)h2o_create_handler(pc, sizeof(*hd));
  hd->super.on_req = on_req;
  hd->d = d;
  h2o_context_init(&h->ctx, d->loop, &h->config);
  h->accept_ctx.ctx = &h->ctx;
  h->accept_ctx.hosts = h->config.hosts;
  if (d->tls_cert) {
    h->accept_ctx.ssl_ctx = tls_context(d->tls_cert, d->tls_key, diag);
    if (!h->accept_ctx.ssl_ctx) return IBPT_EIO;
  }

  struct sockaddr_storage sa;
  if (uv_ip4_addr(host, port, (struct sockaddr_in *)&sa) != 0 &&
      uv_ip6_addr(host, port, (struct sockaddr_in6 *)&sa) != 0)
    return ibpt_diag_set(diag, IBPT_EINVAL, "--http: bad address %s", host);
  uv_tcp_init(d->loop, &h->listener);
  h->listener.data = h;
  int rc = uv_tcp_bind(&h->listener, (struct sockaddr *)&sa, 0);
  if (rc == 0) rc = uv_listen((uv_stream_t *)&h->listener, 128, on_accept);
  if (rc != 0)
    return ibpt_diag_set(diag, IBPT_EIO, "--http: cannot listen on %s:%d: %s", host, port, uv_strerror(rc));
  struct sockaddr_storage bound;
  int len = sizeof(bound);
  uv_tcp_getsockname(&h->listener, (struct sockaddr *)&bound, &len);
  int p = bound.ss_family == AF_INET ? ntohs(((struct sockaddr_in *)&bound)->sin_port)
                                     : ntohs(((struct sockaddr_in6 *)&bound)->sin6_port);
  snprintf(d->http_addr, sizeof(d->http_addr), "%s:%d", host, p);
  return 0;
}

void http_close(daemon_t *d) {
  http_t *h = d->http;
  if (!h) return;
  if (!uv_is_closing((uv_handle_t *)&h->listener)) uv_close((uv_handle_t *)&h->listener, NULL);
  h2o_context_request_shutdown(&h->ctx);
}
