/*
 * GET /api/v1/events: job and worker changes as Server-Sent Events.
 *
 * Nothing in the daemon calls in here when something changes: a libuv
 * timer compares a compact fingerprint of every job (state, error,
 * priority, merged counts per technique) and of every worker (each
 * device's state, job, role and rounded speed) with the previous tick's
 * and sends `job`, `progress`, `job_removed`, `worker` and `worker_left`
 * events for what differs, and `group` (`group_removed`) for an
 * animation one of whose frames had one. Each client has a bounded queue of unsent
 * bytes: one that falls behind (or whose socket stops draining) is
 * dropped, never buffered without limit.
 */
#include <h2o.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/socket.h>
#include <time.h>

#include <cjson/cJSON.h>

#include "cookie.h"
#include "frames.h"
#include "ibpt/log.h"
#include "internal.h"
#include "query.h"

/* Observing every job and worker four times a second costs a few
 * microseconds per thousand jobs and feels live to a person. */
#define EVENTS_TICK_MS 250
/* A running job's counts are sent at most this often (a page refreshes
 * its preview on them). */
#define EVENTS_PROGRESS_MS 500
/* A comment line this often keeps proxies from closing an idle stream. */
#define EVENTS_HEARTBEAT_MS 15000
/* People watching at once; each holds a connection out of
 * DAEMON_MAX_CONNECTIONS, so this leaves most of them to the API. */
#define EVENTS_MAX_CLIENTS 64
/* Unsent bytes per client beyond its first snapshot (every job and worker,
 * at most DAEMON_MAX_JOBS of about 1 KiB): about a hundred job events,
 * far more than one tick of a busy farm produces, so only a reader that
 * stopped reading gets there. */
#define EVENTS_QUEUE_MAX (128u << 10)
/* The kernel's send buffer of a stream (SO_SNDBUF): what a stalled reader
 * can hold there besides its queue. */
#define EVENTS_SNDBUF (32 << 10)
/* A write that has not drained for this long counts as a stalled reader. */
#define EVENTS_STALL_MS 20000

typedef struct client client_t;
struct client {
  h2o_generator_t gen;
  h2o_req_t *req;
  char *queue; /* bytes not yet handed to h2o */
  size_t qlen, qcap;
  size_t limit;   /* most unsent bytes: its first snapshot plus EVENTS_QUEUE_MAX */
  char *inflight; /* bytes h2o is sending */
  int sending, ending, gone;
  uint64_t send_ms; /* when the in-flight write started */
  uint64_t last_ms; /* when anything was last queued */
  client_t *next;
};

typedef struct {
  uint64_t id;
  uint64_t fp;       /* state, error and priority */
  uint64_t merged[2];
  uint64_t sent_ms;  /* last progress event */
  uint64_t group;    /* its animation, 0 for a still */
} job_snap_t;

typedef struct {
  uint64_t id;
  uint64_t fp;
} worker_snap_t;

typedef struct {
  daemon_t *d;
  uv_timer_t timer;
  int started;
  client_t *clients;
  unsigned num_clients;
  uint64_t next_id; /* SSE event ids, increasing across restarts */
  uint64_t dropped;
  job_snap_t *jobs;
  size_t num_jobs;
  worker_snap_t *workers;
  size_t num_workers;
} events_t;

static events_t g_ev;

/* ---- fingerprints ---- */

static uint64_t fnv(uint64_t h, const void *p, size_t n) {
  const unsigned char *b = p;
  for (size_t i = 0; i < n; i++) h = (h ^ b[i]) * 1099511628211ull;
  return h;
}

static uint64_t job_fp(const job_t *j) {
  uint64_t h = 1469598103934665603ull;
  int s = (int)j->state;
  h = fnv(h, &s, sizeof(s));
  h = fnv(h, &j->paused, sizeof(j->paused));
  h = fnv(h, &j->recompiling, sizeof(j->recompiling));
  h = fnv(h, &j->priority, sizeof(j->priority));
  h = fnv(h, j->error, strlen(j->error));
  job_wait_t w = jobinfo_waiting(j); /* waiting_for changed */
  h = fnv(h, &w, sizeof(w));
  return h;
}

/* Speeds rounded to two significant digits: a heartbeat's jitter is not a
 * change worth an event. */
static uint64_t worker_fp(const worker_t *w) {
  uint64_t h = 1469598103934665603ull;
  for (uint32_t i = 0; i < w->num_devices; i++) {
    const device_t *dv = &w->devices[i];
    int busy = dv->inflight > 0;
    char sps[32];
    snprintf(sps, sizeof(sps), "%.2g", dv->samples_per_second);
    h = fnv(h, &dv->failed, sizeof(dv->failed));
    h = fnv(h, &busy, sizeof(busy));
    if (busy) {
      h = fnv(h, &dv->job, sizeof(dv->job));
      h = fnv(h, &dv->role, sizeof(dv->role));
    }
    h = fnv(h, sps, strlen(sps));
  }
  return h;
}

static int cmp_id(const void *a, const void *b) {
  uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
  return x < y ? -1 : x > y;
}

/* ---- sending ---- */

static void client_flush(client_t *c);

static void on_proceed(h2o_generator_t *gen, h2o_req_t *req) {
  client_t *c = (client_t *)gen;
  (void)req;
  c->sending = 0;
  client_flush(c);
}

static void on_stop(h2o_generator_t *gen, h2o_req_t *req) {
  client_t *c = (client_t *)gen;
  (void)req;
  c->gone = 1;
}

/* The request's memory is going: the client leaves the list. */
static void client_dispose(void *p) {
  client_t *c = p;
  for (client_t **pp = &g_ev.clients; *pp; pp = &(*pp)->next)
    if (*pp == c) {
      *pp = c->next;
      g_ev.num_clients--;
      break;
    }
  free(c->queue);
  free(c->inflight);
}

/* Hands the queue to h2o when no write is in flight; ends the response
 * once `ending` is set (after which `c` may be gone). */
static void client_flush(client_t *c) {
  if (c->sending || c->gone) return;
  free(c->inflight);
  c->inflight = NULL;
  if (c->ending) {
    c->sending = 1;
    c->gone = 1;
    h2o_send(c->req, NULL, 0, H2O_SEND_STATE_FINAL);
    return;
  }
  if (c->qlen == 0) return;
  c->inflight = c->queue;
  h2o_iovec_t b = h2o_iovec_init(c->inflight, c->qlen);
  c->queue = NULL;
  c->qlen = c->qcap = 0;
  c->sending = 1;
  c->send_ms = daemon_now_ms(g_ev.d);
  h2o_send(c->req, &b, 1, H2O_SEND_STATE_IN_PROGRESS);
}

/* The stream's socket descriptor, or -1 (a sentinel, not an error code:
 * no descriptor to look at). h2o does not expose it; its
 * libuv socket keeps the stream right after the h2o_socket_t, and the
 * stream's data points back at the socket, which is checked. */
static int client_fd(client_t *c) {
  h2o_socket_t *sock = c->req->conn->callbacks->get_socket ? c->req->conn->callbacks->get_socket(c->req->conn) : NULL;
  if (!sock) return -1;
  uv_stream_t *s = *(uv_stream_t **)((char *)sock + sizeof(h2o_socket_t));
  uv_os_fd_t fd;
  if (!s || s->data != sock || uv_fileno((uv_handle_t *)s, &fd) != 0) return -1;
  return fd;
}

/* Drops a client that fell behind (`why`; NULL: one that has gone): its
 * queue is freed now; a write that never drains is cut by shutting the
 * socket down, which makes h2o close the connection (and dispose of the
 * request) on its own. */
static void client_drop(client_t *c, const char *why) {
  if (c->ending) return;
  if (why) {
    g_ev.dropped++;
    ibpt_log_line(IBPT_LOG_WARN, NULL, "events: dropped a slow event-stream client (%s)\n", why);
  }
  free(c->queue);
  c->queue = NULL;
  c->qlen = c->qcap = 0;
  c->ending = 1;
  if (c->sending) {
    int fd = client_fd(c);
    if (fd >= 0) shutdown(fd, SHUT_RDWR);
  }
  /* Otherwise the tick's flush_all() ends the response: not here, since
   * callers walk the client list and ending may dispose of `c`. */
}

/* Appends raw bytes to a client's queue; drops it past EVENTS_QUEUE_MAX. */
static void client_put(client_t *c, const char *s, size_t n) {
  if (c->ending || c->gone) return;
  if (c->qlen + n > c->limit) {
    client_drop(c, "queue full");
    return;
  }
  if (c->qlen + n > c->qcap) {
    size_t cap = c->qcap ? c->qcap : 4096;
    while (cap < c->qlen + n) cap *= 2;
    char *q = realloc(c->queue, cap);
    if (!q) {
      client_drop(c, "out of memory");
      return;
    }
    c->queue = q;
    c->qcap = cap;
  }
  memcpy(c->queue + c->qlen, s, n);
  c->qlen += n;
  c->last_ms = daemon_now_ms(g_ev.d);
}

/* Queues one event ("id:", "event:", one "data:" line: cJSON's
 * unformatted output has no newlines) for `only`, or every client. */
static void event_put(client_t *only, const char *type, cJSON *data) {
  char *s = cJSON_PrintUnformatted(data);
  cJSON_Delete(data);
  if (!s) return;
  char head[96];
  int hn = snprintf(head, sizeof(head), "id: %llu\nevent: %s\ndata: ", (unsigned long long)++g_ev.next_id, type);
  size_t sn = strlen(s);
  for (client_t *c = only ? only : g_ev.clients; c; c = only ? NULL : c->next) {
    client_put(c, head, (size_t)hn);
    client_put(c, s, sn);
    client_put(c, "\n\n", 2);
  }
  free(s);
}

static void flush_all(void) {
  client_t *c = g_ev.clients;
  while (c) {
    client_t *next = c->next; /* flush may end and dispose of c */
    client_flush(c);
    c = next;
  }
}

/* ---- observing ---- */

static cJSON *worker_item(cJSON *all, uint64_t id) {
  char sid[32];
  snprintf(sid, sizeof(sid), "%llu", (unsigned long long)id);
  cJSON *arr = cJSON_GetObjectItemCaseSensitive(all, "workers"), *e;
  cJSON_ArrayForEach(e, arr) {
    cJSON *v = cJSON_GetObjectItemCaseSensitive(e, "id");
    if (cJSON_IsString(v) && !strcmp(v->valuestring, sid)) return e;
  }
  return NULL;
}

static cJSON *id_object(uint64_t id) {
  char sid[32];
  snprintf(sid, sizeof(sid), "%llu", (unsigned long long)id);
  cJSON *o = cJSON_CreateObject();
  cJSON_AddStringToObject(o, "id", sid);
  return o;
}

/* Animations whose frames had an event this tick (a set, in `*g`). */
typedef struct {
  uint64_t *ids;
  size_t n, cap;
} groups_t;

static void groups_add(groups_t *g, uint64_t group) {
  if (!group) return;
  for (size_t i = 0; i < g->n; i++)
    if (g->ids[i] == group) return;
  if (g->n == g->cap) {
    size_t cap = g->cap ? 2 * g->cap : 16;
    uint64_t *ids = realloc(g->ids, cap * sizeof(*ids));
    if (!ids) return; /* its row waits for the next change of a frame */
    g->ids = ids;
    g->cap = cap;
  }
  g->ids[g->n++] = group;
}

/* A `group` event (the animation as GET /api/v1/jobs/GROUP shows it:
 * progress, ETA, actions over its frames) for each of `g`, or
 * `group_removed` once its last frame is gone; for `only` or everyone. */
static void groups_put(daemon_t *d, client_t *only, groups_t *g) {
  for (size_t i = 0; i < g->n; i++) {
    if (frames_group_exists(d, g->ids[i])) event_put(only, "group", frames_group_json(d, g->ids[i]));
    else event_put(only, "group_removed", id_object(g->ids[i]));
  }
  free(g->ids);
  memset(g, 0, sizeof(*g));
}

static void observe_jobs(daemon_t *d, uint64_t now) {
  size_t n = 0;
  for (job_t *j = d->jobs; j; j = j->next) n++;
  job_snap_t *snap = calloc(n + 1, sizeof(*snap));
  if (!snap) return;
  job_t **by = calloc(n + 1, sizeof(*by));
  if (!by) {
    free(snap);
    return;
  }
  size_t k = 0;
  for (job_t *j = d->jobs; j && k < n; j = j->next, k++) {
    snap[k].id = j->id;
    snap[k].fp = job_fp(j);
    snap[k].merged[0] = j->merged[0];
    snap[k].merged[1] = j->merged[1];
    snap[k].group = j->group;
  }
  qsort(snap, n, sizeof(*snap), cmp_id);
  for (job_t *j = d->jobs; j; j = j->next) {
    job_snap_t key = {.id = j->id};
    job_snap_t *s = bsearch(&key, snap, n, sizeof(*snap), cmp_id);
    if (s) by[s - snap] = j;
  }
  groups_t touched = {0};
  size_t a = 0, b = 0; /* merge of the old (sorted) and new snapshots */
  while (a < g_ev.num_jobs || b < n) {
    job_snap_t *o = a < g_ev.num_jobs ? &g_ev.jobs[a] : NULL, *s = b < n ? &snap[b] : NULL;
    if (o && (!s || o->id < s->id)) {
      event_put(NULL, "job_removed", id_object(o->id));
      groups_add(&touched, o->group);
      a++;
      continue;
    }
    const job_t *j = by[b];
    if (!o || o->id > s->id) {
      event_put(NULL, "job", job_json(d, j));
      groups_add(&touched, j->group);
      s->sent_ms = now;
    } else {
      s->sent_ms = o->sent_ms;
      int counts = memcmp(o->merged, s->merged, sizeof(s->merged)) != 0;
      if (o->fp != s->fp) {
        event_put(NULL, "job", job_json(d, j));
        groups_add(&touched, j->group);
        s->sent_ms = now;
      } else if (counts && now - o->sent_ms >= EVENTS_PROGRESS_MS) {
        event_put(NULL, "progress", job_json(d, j));
        groups_add(&touched, j->group);
        s->sent_ms = now;
      } else if (counts) {
        /* Not sent yet: keep the old counts so the change is seen later. */
        memcpy(s->merged, o->merged, sizeof(s->merged));
      }
      a++;
    }
    b++;
  }
  groups_put(d, NULL, &touched);
  free(by);
  free(g_ev.jobs);
  g_ev.jobs = snap;
  g_ev.num_jobs = n;
}

static void observe_workers(daemon_t *d) {
  size_t n = 0;
  for (worker_t *w = d->workers; w; w = w->next)
    if (!w->closing && w->hello_done) n++;
  worker_snap_t *snap = calloc(n + 1, sizeof(*snap));
  if (!snap) return;
  size_t k = 0;
  for (worker_t *w = d->workers; w && k < n; w = w->next)
    if (!w->closing && w->hello_done) {
      snap[k].id = w->id;
      snap[k++].fp = worker_fp(w);
    }
  n = k;
  qsort(snap, n, sizeof(*snap), cmp_id);
  cJSON *all = NULL; /* built once, when some worker changed */
  size_t a = 0, b = 0;
  while (a < g_ev.num_workers || b < n) {
    worker_snap_t *o = a < g_ev.num_workers ? &g_ev.workers[a] : NULL, *s = b < n ? &snap[b] : NULL;
    if (o && (!s || o->id < s->id)) {
      event_put(NULL, "worker_left", id_object(o->id));
      a++;
      continue;
    }
    if (!o || o->id > s->id || o->fp != s->fp) {
      if (!all) all = workers_json(d);
      cJSON *e = worker_item(all, s->id);
      if (e) event_put(NULL, "worker", cJSON_Duplicate(e, 1));
    }
    if (o && o->id == s->id) a++;
    b++;
  }
  cJSON_Delete(all);
  free(g_ev.workers);
  g_ev.workers = snap;
  g_ev.num_workers = n;
}

static void on_tick(uv_timer_t *t) {
  daemon_t *d = t->data;
  uint64_t now = daemon_now_ms(d);
  if (d->shutting_down) {
    for (client_t *c = g_ev.clients; c; c = c->next) c->ending = 1;
    flush_all();
    return;
  }
  observe_jobs(d, now);
  observe_workers(d);
  for (client_t *c = g_ev.clients; c; c = c->next) {
    /* h2o reads nothing from a connection while it streams a response, so
     * a client that closed is seen here (EOF) rather than at the next
     * write. */
    int fd = client_fd(c);
    char b;
    if (fd >= 0 && recv(fd, &b, 1, MSG_PEEK | MSG_DONTWAIT) == 0)
      client_drop(c, NULL);
    else if (c->sending && now - c->send_ms > EVENTS_STALL_MS)
      client_drop(c, "socket not draining");
    else if (now - c->last_ms >= EVENTS_HEARTBEAT_MS)
      client_put(c, ": ping\n\n", 8);
  }
  flush_all();
}

/* ---- the route ---- */

/* The caller's role: a bearer header, else ?token=, else the ibpt_token
 * cookie (a browser's EventSource can send only the last two). */
static auth_role_t stream_role(daemon_t *d, h2o_req_t *req, const query_t *q) {
  ssize_t i = h2o_find_header(&req->headers, H2O_TOKEN_AUTHORIZATION, -1);
  const auth_entry_t *e = NULL;
  if (i >= 0) {
    h2o_iovec_t v = req->headers.entries[i].value;
    if (v.len >= 7 && !strncasecmp(v.base, "Bearer ", 7)) e = auth_check(&d->auth, v.base + 7, v.len - 7);
    return e ? e->role : AUTH_NONE;
  }
  const char *tok = query_find(q, "token");
  if (tok) {
    e = auth_check(&d->auth, tok, strlen(tok));
    return e ? e->role : AUTH_NONE;
  }
  char cookie[512];
  for (i = -1; (i = h2o_find_header(&req->headers, H2O_TOKEN_COOKIE, i)) >= 0;) {
    h2o_iovec_t v = req->headers.entries[i].value;
    int n = cookie_find(v.base, v.len, "ibpt_token", cookie, sizeof(cookie));
    if (n > 0 && (e = auth_check(&d->auth, cookie, (size_t)n)) != NULL) return e->role;
  }
  return AUTH_NONE;
}

/* An error answer; the status is the table's for `err` (ibpt/base.h). */
static void send_plain(h2o_req_t *req, int err, const char *msg) {
  int status = ibpt_err_http_status(err);
  req->res.status = status;
  req->res.reason = "Error";
  if (status == 401)
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_WWW_AUTHENTICATE, NULL,
                   H2O_STRLIT("Bearer realm=\"ibpt\""));
  if (status == 503)
    h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_RETRY_AFTER, NULL, H2O_STRLIT("5"));
  cJSON *o = cJSON_CreateObject();
  cJSON_AddStringToObject(o, "error", msg);
  char *s = cJSON_PrintUnformatted(o);
  cJSON_Delete(o);
  h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_CONTENT_TYPE, NULL, H2O_STRLIT("application/json"));
  h2o_send_inline(req, s ? s : "{}", s ? strlen(s) : 2);
  free(s);
}

static void events_start(daemon_t *d) {
  if (g_ev.started) return;
  g_ev.started = 1;
  g_ev.d = d;
  /* Ids go on from the wall clock in ms x 1000, so they keep increasing
   * over a restart unless the daemon sent a thousand events per ms (a
   * reconnecting EventSource sends the last one it saw); below 2^53 for
   * two centuries, so JavaScript reads them exactly. */
  struct timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  g_ev.next_id = ((uint64_t)ts.tv_sec * 1000 + (uint64_t)ts.tv_nsec / 1000000) * 1000;
  uv_timer_init(d->loop, &g_ev.timer);
  g_ev.timer.data = d;
  uv_timer_start(&g_ev.timer, on_tick, EVENTS_TICK_MS, EVENTS_TICK_MS);
  /* The first tick's baseline: nothing is "new" to the clients then,
   * since each got every job and worker when it connected. */
  observe_jobs(d, daemon_now_ms(d));
  observe_workers(d);
}

static const char *const events_keys[] = {"token", NULL};

int events_route(daemon_t *d, h2o_req_t *req, const char *path) {
  if (strcmp(path, "/api/v1/events") != 0) return -1;
  if (!h2o_memis(req->method.base, req->method.len, H2O_STRLIT("GET"))) {
    send_plain(req, IBPT_EMETHOD, "method: /api/v1/events takes GET");
    return 0;
  }
  query_t q;
  char msg[200];
  q.n = 0;
  if (req->query_at != SIZE_MAX &&
      query_parse_buf(req->path.base + req->query_at + 1, req->path.len - req->query_at - 1, events_keys, &q, msg,
                      sizeof(msg)) != 0) {
    send_plain(req, IBPT_EINVAL, msg);
    return 0;
  }
  auth_role_t role = stream_role(d, req, &q);
  if (role == AUTH_NONE) {
    send_plain(req, IBPT_EAUTH, "authentication required: Authorization: Bearer TOKEN, ?token= or the ibpt_token cookie");
    return 0;
  }
  if (role == AUTH_WORKER) {
    send_plain(req, IBPT_EPERM, "forbidden: this token's role may not do that");
    return 0;
  }
  if (d->shutting_down) {
    send_plain(req, IBPT_ELIMIT, "the daemon is shutting down");
    return 0;
  }
  if (g_ev.num_clients >= EVENTS_MAX_CLIENTS) {
    send_plain(req, IBPT_ELIMIT, "events: too many event-stream clients");
    return 0;
  }
  events_start(d);
  client_t *c = h2o_mem_alloc_shared(&req->pool, sizeof(*c), client_dispose);
  memset(c, 0, sizeof(*c));
  c->gen.proceed = on_proceed;
  c->gen.stop = on_stop;
  c->req = req;
  c->limit = SIZE_MAX; /* the snapshot always fits */
  c->last_ms = daemon_now_ms(d);
  c->next = g_ev.clients;
  g_ev.clients = c;
  g_ev.num_clients++;
  int fd = client_fd(c);
  if (fd >= 0) {
    int sz = EVENTS_SNDBUF;
    setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &sz, sizeof(sz));
  }
  req->res.status = 200;
  req->res.reason = "OK";
  h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_CONTENT_TYPE, NULL, H2O_STRLIT("text/event-stream"));
  h2o_add_header(&req->pool, &req->res.headers, H2O_TOKEN_CACHE_CONTROL, NULL, H2O_STRLIT("no-cache"));
  h2o_start_response(req, &c->gen);
  /* Every job and worker as it is now, then `ready`: a client that
   * reconnects (with Last-Event-ID or not) has missed nothing. */
  client_put(c, "retry: 2000\n\n", 13);
  groups_t groups = {0};
  for (job_t *j = d->jobs; j; j = j->next) {
    event_put(c, "job", job_json(d, j));
    groups_add(&groups, j->group);
  }
  groups_put(d, c, &groups);
  cJSON *all = workers_json(d), *e;
  cJSON_ArrayForEach(e, cJSON_GetObjectItemCaseSensitive(all, "workers")) event_put(c, "worker", cJSON_Duplicate(e, 1));
  cJSON_Delete(all);
  event_put(c, "ready", cJSON_CreateObject());
  c->limit = c->qlen + EVENTS_QUEUE_MAX;
  client_flush(c);
  return 0;
}

void events_stats(unsigned *clients, uint64_t *dropped) {
  *clients = g_ev.num_clients;
  *dropped = g_ev.dropped;
}
