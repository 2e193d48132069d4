/*
 * The worker port: TCP connections from ibpt-worker processes, framed by
 * protocol/wire.c. A connection must say HELLO first; then it takes
 * assignments and sends results and heartbeats. A worker that closes, sends
 * a malformed frame or falls silent for DAEMON_WORKER_TIMEOUT_MS is dropped
 * and its assignments go back to their jobs, to be handed out again.
 */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "ibpt/log.h"
#include "ibpt/protocol.h"
#include "ibpt_types.h"
#include "ibpt/ratio.h"
#include "internal.h"

/* Bytes a connection may have queued for sending before it counts as
 * stalled (a few scenes and assignments; results flow the other way).
 * Tests lower it with IBPT_DAEMON_TEST_WRITE_CAP (see workers_listen). */
#define WORKER_MAX_WRITE_QUEUE (1536ull << 20)

static void shared_release(void *arg) { shared_frame_unref(arg); }

/* A send refused for the cap drops the worker (deferred: see worker_drop). */
static int sent(worker_t *w, int err) {
  if (err == IBPT_ETOOBIG) worker_drop(w, "stalled: too much unsent data");
  return err;
}

int worker_send(worker_t *w, ibpt_buf_t frame) {
  if (w->closing) {
    free(frame.base);
    return IBPT_EIO;
  }
  return sent(w, ibpt_conn_send(w->conn, frame));
}

int worker_send_shared(worker_t *w, shared_frame_t *f) {
  if (w->closing) return IBPT_EIO;
  f->refs++;
  return sent(w, ibpt_conn_send_ref(w->conn, f->data, f->len, shared_release, f));
}

/* The connection's close callback (from the loop, after workers_reap). */
static void on_conn_close(ibpt_conn_t *c, void *user) {
  worker_t *w = user;
  daemon_t *d = w->d;
  (void)c;
  worker_t **it = &d->workers;
  while (*it && *it != w) it = &(*it)->next;
  if (*it) *it = w->next;
  d->num_workers--;
  free(w);
}

/*
 * Deferred close (libuv's uv_close, redis' freeClientAsync): the worker is
 * only marked here, so that every caller up the stack (a send inside the
 * scheduler, a job's end iterating its assignments, a frame callback) may
 * go on using the worker and its assignments. workers_reap() returns its
 * assignments and closes the handle from the loop.
 */
void worker_drop(worker_t *w, const char *why) {
  if (w->closing) return;
  daemon_t *d = w->d;
  w->closing = 1;
  d->workers_to_reap++;
  if (w->unauth) {
    w->unauth = 0;
    d->num_unauth--;
  }
  ibpt_log_line(IBPT_LOG_WARN, &(ibpt_log_fields_t){.worker = w->id, .peer = w->name},
                "worker %llu (%s, %s) dropped: %s\n", (unsigned long long)w->id, w->name,
                w->address, why);
  if (w->hello_done) d->dropped_workers++;
  ibpt_conn_stop(w->conn);
  d->dirty = 1;
}

/* Closes the workers worker_drop() marked; their assignments go back to
 * their jobs here, exactly once. Called from the loop, never from inside
 * a send, a frame or a drop. */
void workers_reap(daemon_t *d) {
  /* Once per loop iteration: with hundreds of workers, walking them all
   * each time was the loop's largest CPU cost (perf, 500 workers). */
  for (worker_t *w = d->workers; w && d->workers_to_reap > 0; w = w->next) {
    if (w->closing != 1) continue;
    w->closing = 2;
    d->workers_to_reap--;
    assignments_release_worker(d, w);
    ibpt_conn_close(w->conn);
    d->dirty = 1;
  }
}

static void send_error(worker_t *w, const char *msg) {
  ibpt_buf_t frame;
  if (ibpt_msg_text_encode(IBPT_MSG_ERROR, msg, &frame) == 0) worker_send(w, frame);
}

static uint32_t workers_authenticated(daemon_t *d) {
  uint32_t n = 0;
  for (worker_t *x = d->workers; x; x = x->next) n += x->hello_done && !x->closing;
  return n;
}

/* Admin states by worker name, so that a drained or disabled worker that
 * reconnects (a new connection, a new id) stays so, mirrored in the
 * database so that a daemon restart keeps them. One entry per name
 * not active; a fleet has far fewer names than this, and beyond it the
 * oldest entry is forgotten (that worker becomes active again). */
#define ADMIN_NAMES_MAX 1024
static struct {
  char name[IBPT_WIRE_NAME_MAX];
  int admin;
} g_admin[ADMIN_NAMES_MAX];
static unsigned g_admin_next;

static int admin_remembered(const char *name) {
  for (unsigned i = 0; i < ADMIN_NAMES_MAX; i++)
    if (g_admin[i].admin && !strcmp(g_admin[i].name, name)) return g_admin[i].admin;
  return WORKER_ACTIVE;
}

/* The slot `name`'s state `admin` goes to (ADMIN_NAMES_MAX: none, an
 * active name not remembered), and the name that slot's entry would
 * forget to make room (into `forgot`, "" if none). Changes nothing. */
static unsigned admin_slot(const char *name, int admin, char forgot[IBPT_WIRE_NAME_MAX]) {
  forgot[0] = '\0';
  for (unsigned i = 0; i < ADMIN_NAMES_MAX; i++)
    if (g_admin[i].admin && !strcmp(g_admin[i].name, name)) return i;
  if (admin == WORKER_ACTIVE) return ADMIN_NAMES_MAX;
  unsigned slot = g_admin_next;
  if (g_admin[slot].admin) snprintf(forgot, IBPT_WIRE_NAME_MAX, "%s", g_admin[slot].name);
  return slot;
}

/* Remembers `name`'s state in the slot admin_slot() gave. */
static void admin_remember_at(unsigned slot, const char *name, int admin) {
  if (slot == ADMIN_NAMES_MAX) return;
  if (slot == g_admin_next && !(g_admin[slot].admin && !strcmp(g_admin[slot].name, name)))
    g_admin_next = (g_admin_next + 1) % ADMIN_NAMES_MAX;
  snprintf(g_admin[slot].name, sizeof(g_admin[slot].name), "%s", name);
  g_admin[slot].admin = admin;
}

/* Remembers `name`'s state; returns the name it forgot to make room
 * (into `forgot`, "" if none). */
static void admin_remember(const char *name, int admin, char forgot[IBPT_WIRE_NAME_MAX]) {
  admin_remember_at(admin_slot(name, admin, forgot), name, admin);
}

void worker_admin_restore(daemon_t *d, const char *name, int admin) {
  (void)d;
  char forgot[IBPT_WIRE_NAME_MAX];
  if (admin != WORKER_DRAINING && admin != WORKER_DISABLED) return;
  admin_remember(name, admin, forgot);
}

const char *worker_admin_name(int admin) {
  return admin == WORKER_DRAINING ? "draining" : admin == WORKER_DISABLED ? "disabled" : "active";
}

worker_t *worker_find(daemon_t *d, uint64_t id) {
  for (worker_t *w = d->workers; w; w = w->next)
    if (w->id == id && w->hello_done && !w->closing) return w;
  return NULL;
}

/* `w` takes the admin state its name now has. */
static void admin_apply(daemon_t *d, worker_t *w, int admin) {
  ibpt_log_fields_t lf = {.worker = w->id, .peer = w->name};
  if (w->admin != admin)
    ibpt_log_line(IBPT_LOG_INFO, &lf, "worker %llu (%s): %s", (unsigned long long)w->id, w->name,
             worker_admin_name(admin));
  w->admin = admin;
  if (admin == WORKER_DISABLED) {
    /* Its work is taken back now: the worker stops it (CANCEL of each of
     * its jobs) and the ranges go to other devices at once. A result that
     * still comes is for an unknown assignment and dropped. A worker has
     * at most two assignments per device in flight, so 64 jobs cover all
     * but a huge worker's; beyond that a job only misses its CANCEL (its
     * ranges are still taken back). */
    uint64_t cancelled[64];
    unsigned nc = 0;
    for (assignment_t *a = d->assignments; a; a = a->next) {
      if (a->worker != w || !a->job) continue;
      unsigned k = 0;
      while (k < nc && cancelled[k] != a->job->id) k++;
      if (k < nc || nc == 64) continue;
      cancelled[nc++] = a->job->id;
      ibpt_buf_t frame;
      if (ibpt_msg_cancel_encode(a->job->id, 0, &frame) == 0) worker_send(w, frame);
    }
    assignments_release_worker(d, w);
  }
  d->dirty = 1;
}

typedef struct {
  char name[IBPT_WIRE_NAME_MAX];
  int admin;
  store_row_cb cb;
  void *arg;
} admin_op_t;

/* The name's state is committed (or refused: nothing changes). */
static void admin_committed(daemon_t *d, void *arg, int err, const char *why) {
  admin_op_t *o = arg;
  if (!err) {
    char forgot[IBPT_WIRE_NAME_MAX];
    admin_remember(o->name, o->admin, forgot);
    /* Every connected worker of that name (one that reconnected while
     * the row was committed took the old state at its HELLO). */
    for (worker_t *w = d->workers; w; w = w->next)
      if (w->hello_done && !w->closing && !strcmp(w->name, o->name)) admin_apply(d, w, o->admin);
  }
  o->cb(d, o->arg, err, why);
  free(o);
}

int worker_set_admin(daemon_t *d, worker_t *w, worker_admin_t admin, store_row_cb cb, void *arg) {
  /* The database first: a state it could not keep is not taken (the
   * admin is told, and a restart cannot undo what was answered). */
  admin_op_t *o = calloc(1, sizeof(*o));
  if (!o) return IBPT_ENOMEM;
  snprintf(o->name, sizeof(o->name), "%s", w->name);
  o->admin = (int)admin;
  o->cb = cb;
  o->arg = arg;
  char forgot[IBPT_WIRE_NAME_MAX];
  admin_slot(w->name, (int)admin, forgot);
  store_put_worker_admin(d, w->name, (int)admin, forgot[0] ? forgot : NULL, admin_committed, o);
  return 0;
}

int worker_may_take(const worker_t *w, const job_t *j) {
  if (w->admin != WORKER_ACTIVE) return 0;
  if (j->pt_boost > 1 && (w->pt_boost_max < j->pt_boost || w->pt_map != IBPT_WIRE_PT_MAP_RULE)) return 0;
  /* Both passes of an ibpt job weigh by one rule (IBPT_WIRE_MIS_RULE). */
  if (j->technique == IBPT_TECHNIQUE_IBPT && w->mis != IBPT_WIRE_MIS_RULE) return 0;
  for (uint32_t i = 0; i < j->num_require; i++) {
    uint32_t k = 0;
    while (k < w->num_tags && strcmp(w->tags[k], j->require[i])) k++;
    if (k == w->num_tags) return 0;
  }
  return 1;
}

uint32_t job_eligible_devices(daemon_t *d, const job_t *j) {
  uint32_t n = 0;
  for (worker_t *w = d->workers; w; w = w->next) {
    if (!w->hello_done || w->closing || !worker_may_take(w, j)) continue;
    if (worker_failures(w, j->id) >= DAEMON_MAX_FAILURES_PER_JOB) continue;
    for (uint32_t k = 0; k < w->num_devices; k++) n += w->devices[k].retry_ms != UINT64_MAX;
  }
  return n;
}

void workers_check_tokens(daemon_t *d) {
  for (worker_t *w = d->workers; w; w = w->next) {
    if (!w->hello_done || w->closing) continue;
    int ok = 0;
    for (unsigned i = 0; i < d->auth.count; i++)
      ok |= !strcmp(d->auth.entries[i].sha256, w->token_sha256) && d->auth.entries[i].role == AUTH_WORKER;
    if (ok) continue;
    send_error(w, "authentication failed: this worker's token was removed from the daemon's token file");
    worker_drop(w, "its token was removed (token file reloaded)");
  }
}

/* Tags, admin state and assignment counts of a worker in /api/v1/workers. */
void worker_ops_json(const worker_t *w, struct cJSON *e) {
  cJSON *tags = cJSON_AddArrayToObject(e, "tags");
  for (uint32_t i = 0; tags && i < w->num_tags; i++) cJSON_AddItemToArray(tags, cJSON_CreateString(w->tags[i]));
  cJSON_AddStringToObject(e, "state", worker_admin_name(w->admin));
  uint32_t inflight = 0;
  for (uint32_t i = 0; i < w->num_devices; i++) inflight += w->devices[i].inflight;
  cJSON_AddNumberToObject(e, "assignments_in_flight", inflight);
  cJSON_AddNumberToObject(e, "assignments_issued", (double)w->assignments_issued);
}

static int on_hello(worker_t *w, const ibpt_frame_t *f, ibpt_diag_t *diag) {
  ibpt_msg_hello_t *m = malloc(sizeof(*m));
  if (!m) return IBPT_ENOMEM;
  int err = ibpt_msg_hello_decode(f, m, diag);
  if (!err && m->protocol != IBPT_WIRE_VERSION)
    err = ibpt_diag_set(diag, IBPT_EPROTO, "HELLO: protocol %u, this daemon speaks %u", m->protocol,
                        IBPT_WIRE_VERSION);
  if (!err && m->num_devices == 0) err = ibpt_diag_set(diag, IBPT_EPROTO, "HELLO: no devices");
  if (!err) {
    const auth_entry_t *e = auth_check(&w->d->auth, m->token, strlen(m->token));
    if (!e || e->role != AUTH_WORKER)
      err = ibpt_diag_set(diag, IBPT_EAUTH, "HELLO: authentication failed (a worker token is needed)");
  }
  if (!err && workers_authenticated(w->d) >= w->d->max_workers)
    err = ibpt_diag_set(diag, IBPT_ELIMIT, "too many workers connected (--max-workers)");
  if (err) {
    free(m);
    return err;
  }
  /* Authenticated: the usual frame caps from the next frame on. */
  ibpt_conn_set_limits(w->conn, &w->d->limits);
  if (w->unauth) {
    w->unauth = 0;
    w->d->num_unauth--;
  }
  snprintf(w->name, sizeof(w->name), "%s", m->name);
  w->num_devices = m->num_devices;
  for (uint32_t i = 0; i < m->num_devices; i++) {
    device_t *dv = &w->devices[i];
    memset(dv, 0, sizeof(*dv));
    dv->index = m->devices[i].index;
    dv->info = m->devices[i];
    dv->role = -1;
    snprintf(dv->state, sizeof(dv->state), "idle");
  }
  /* Scenes it already has need not be sent again (content addressing). */
  for (uint32_t i = 0; i < m->num_scenes && i < 16; i++) {
    snprintf(w->scenes_sent[w->scenes_sent_next], 65, "%s", m->scenes[i]);
    w->scenes_sent_next = (w->scenes_sent_next + 1) % 16;
  }
  w->num_tags = m->num_tags;
  memcpy(w->tags, m->tags, sizeof(w->tags));
  w->pt_boost_max = m->pt_boost_max;
  w->pt_map = m->pt_map;
  w->mis = m->mis;
  ibpt_sha256_hex(m->token, strlen(m->token), w->token_sha256);
  free(m);
  w->admin = admin_remembered(w->name);
  w->hello_done = 1;
  char id[32];
  snprintf(id, sizeof(id), "%llu", (unsigned long long)w->id);
  ibpt_buf_t frame;
  if (ibpt_msg_welcome_encode(id, DAEMON_HEARTBEAT_MS, &frame) == 0) worker_send(w, frame);
  ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.worker = w->id, .peer = w->name},
                "worker %s (%s) joined with %u device(s)\n", w->name, w->address, w->num_devices);
  w->d->dirty = 1;
  return 0;
}

static device_t *find_device(worker_t *w, uint32_t index) {
  for (uint32_t i = 0; i < w->num_devices; i++)
    if (w->devices[i].index == index) return &w->devices[i];
  return NULL;
}

/* A RESULT on its way through the thread pool: decompressed and checked
 * there, merged on the loop. */
typedef struct {
  uv_work_t req;
  daemon_t *d;
  uint64_t worker_id;
  ibpt_msg_result_t m;
  char *payload;
  uint64_t payload_len;
  size_t cap;
  double bound; /* largest value a pixel's sum may have */
  float *rgb;
  int err, bad; /* bad: the image decoded but its values are not sane */
  int lum;      /* its job measures for ratio=auto: lum_q is wanted */
  double lum_q; /* sum over pixels of the luminance sum^2, over the count */
  uint32_t width, height; /* ratio=tiles: the job's film (plan_ratio_tiles_add) */
  double *lum_tiles; /* ratio=tiles: lum_q per 8x8 tile, else NULL */
  ibpt_diag_t diag;
} result_work_t;

static worker_t *worker_by_id(daemon_t *d, uint64_t id) {
  for (worker_t *w = d->workers; w; w = w->next)
    if (w->id == id) return w;
  return NULL;
}

/* Thread pool: decompression and the check of every value. */
static void result_work(uv_work_t *req) {
  result_work_t *r = req->data;
  ibpt_frame_t f;
  memset(&f, 0, sizeof(f));
  f.type = IBPT_MSG_RESULT;
  f.payload = r->payload;
  f.payload_len = r->payload_len;
  r->err = ibpt_msg_result_image(&f, &r->m, r->cap, &r->rgb, &r->diag);
  free(r->payload);
  r->payload = NULL;
  if (r->err) return;
  size_t n = (size_t)r->m.width * r->m.height * 3;
  for (size_t i = 0; i < n; i++) {
    float v = r->rgb[i];
    if (!(v >= 0.0f && (double)v <= r->bound)) { /* NaN fails both */
      r->bad = 1;
      r->err = ibpt_diag_set(&r->diag, IBPT_EFORMAT,
                             "RESULT: pixel %zu channel %zu is %g (finite, >= 0 and <= %g expected)", i / 3,
                             i % 3, (double)v, r->bound);
      return;
    }
  }
  if (r->lum && r->m.sample_count) { /* ratio=auto's spread between results (plan_ratio_auto) */
    double q = 0;
    for (size_t i = 0; i < n; i += 3) {
      double y = 0.2126 * r->rgb[i] + 0.7152 * r->rgb[i + 1] + 0.0722 * r->rgb[i + 2];
      q += y * y;
    }
    r->lum_q = q / (double)r->m.sample_count;
    if (r->lum == 2 && r->width == r->m.width && r->height == r->m.height &&
        (r->lum_tiles = calloc(plan_ratio_tiles(r->width, r->height), sizeof(double))))
      plan_ratio_tiles_add(r->width, r->height, r->rgb, r->m.sample_count, r->lum_tiles);
  }
}

/* Loop: merge, or drop the worker that sent bad data (its ranges are
 * handed out again when it is reaped). */
/* ratio=auto's new targets are committed (or refused). Committed: the job
 * takes them and a checkpoint with them starts (none was written before:
 * store_checkpoint_all), so the row and the checkpoint agree whenever the
 * daemon stops. Refused: the choice is undone (a checkpoint with targets
 * the row lacks would quarantine the job at the next start) and made
 * again at a later result. Until then no checkpoint was started
 * (checkpoint_pending: an end waited for this). */
static void ratio_auto_committed(daemon_t *d, void *arg, int err, const char *why) {
  job_t *j = job_find(d, (uint64_t)(uintptr_t)arg);
  if (!j || !j->auto_storing) return;
  j->auto_storing = 0;
  j->checkpoint_pending = 0;
  if (err) {
    ibpt_log_line(IBPT_LOG_WARN, &(ibpt_log_fields_t){.job = j->id},
                  "job %llu: ratio auto: the new targets could not be stored (%s), kept %u PT + %u LT spp\\n",
                  (unsigned long long)j->id, why, j->spp_target[0], j->spp_target[1]);
    /* Rows queued meanwhile carry the refused targets: the old ones again. */
    store_put_job(d, j);
  } else {
    j->spp_target[0] = j->auto_target[0];
    j->spp_target[1] = j->auto_target[1];
    j->split[0] = j->auto_split[0];
    j->split[1] = j->auto_split[1];
    j->auto_share_pt = j->auto_share_new;
    j->ratio_auto = 2;
    ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id},
                  "job %llu: ratio auto: PT gets %.0f%% of the device time, targets %u PT + %u LT spp\\n",
                  (unsigned long long)j->id, 100.0 * j->auto_share_pt, j->spp_target[0], j->spp_target[1]);
    /* Test hook (tests/test_farm.c): a crash between the new row and
     * its checkpoint, as kill -9 would. */
    if (getenv("IBPT_FAULT_RATIO_AUTO")) raise(SIGKILL);
  }
  j->checkpointed_merged = UINT64_MAX; /* (counts as changed) */
  if (j->state == JOB_FINISHING) store_job_end(d, j, j->end_state); /* the end waited for this */
  else if (!err) store_checkpoint_all(d, 0);
  d->dirty = 1;
}

/* Once enough results are in, plan_ratio_auto chooses the split; the
 * job takes it only once its row is committed (ratio_auto_committed).
 * Meanwhile every row written carries the new targets (row_of) and what
 * is handed out stays within the old and the new ones (plan_available). */
static void ratio_auto_choose(daemon_t *d, job_t *j) {
  uint32_t targets[2] = {j->spp_target[0], j->spp_target[1]};
  double split[2] = {j->split[0], j->split[1]}, share = j->auto_share_pt;
  if (j->checkpoint_pending || !plan_ratio_auto(j)) return; /* (one writer of the job's files at a time) */
  j->auto_target[0] = j->spp_target[0];
  j->auto_target[1] = j->spp_target[1];
  j->auto_split[0] = j->split[0];
  j->auto_split[1] = j->split[1];
  j->auto_share_new = j->auto_share_pt;
  j->spp_target[0] = targets[0];
  j->spp_target[1] = targets[1];
  j->split[0] = split[0];
  j->split[1] = split[1];
  j->auto_share_pt = share;
  j->ratio_auto = 1;
  j->auto_storing = 1;
  j->checkpoint_pending = 1; /* none with either targets until the row lands; an end waits */
  store_put_job_then(d, j, ratio_auto_committed, (void *)(uintptr_t)j->id);
}

static void result_after(uv_work_t *req, int status) {
  result_work_t *r = req->data;
  daemon_t *d = r->d;
  worker_t *w = worker_by_id(d, r->worker_id);
  if (w && w->closing) w = NULL;
  assignment_t *a = assignment_find(d, r->m.assignment);
  if (a) a->result_pending = 0;
  if (status != 0 && !r->err) r->err = ibpt_diag_set(&r->diag, IBPT_EIO, "RESULT: decoding cancelled");
  if (r->err) {
    job_t *j = job_find(d, r->m.job);
    if (r->bad) {
      d->bad_results_total++;
      if (j) {
        j->bad_results++;
        snprintf(j->last_failure, sizeof(j->last_failure), "bad result from worker %llu: %.300s",
                 (unsigned long long)r->worker_id, r->diag.msg);
      }
    }
    ibpt_log_line(IBPT_LOG_WARN,
                  &(ibpt_log_fields_t){.job = r->m.job, .assignment = r->m.assignment},
                  "job %llu: result for assignment %llu refused: %s\n",
                  (unsigned long long)r->m.job, (unsigned long long)r->m.assignment, r->diag.msg);
    if (w) {
      send_error(w, r->diag.msg);
      worker_drop(w, r->bad ? "sent a result with bad values" : r->diag.msg);
    }
  } else {
    /* A worker dropped meanwhile had its ranges returned: stale. */
    if (a && a->worker && (!w || a->worker != w)) a = NULL;
    device_t *dv = w && a ? find_device(w, r->m.device) : NULL;
    if (dv && r->m.seconds > 0) {
      plan_measured(a->job, dv, (int)a->technique, r->m.sample_count, r->m.seconds);
      dv->failures = 0;
    }
    if (w && a) worker_failures_reset(w, a->job->id);
    job_t *j = a ? a->job : NULL; /* job_merge frees `a`, not the job */
    uint32_t tech = a ? a->technique : 0;
    if (!a || job_merge(d, &r->m, r->rgb) != 0) {
      ibpt_log_line(IBPT_LOG_WARN,
                    &(ibpt_log_fields_t){.worker = r->worker_id, .assignment = r->m.assignment},
                    "worker %llu: result for assignment %llu dropped (stale)\n",
                    (unsigned long long)r->worker_id, (unsigned long long)r->m.assignment);
    } else {
      ops_count_result(d, r->m.technique, (uint64_t)r->m.sample_count * r->m.width * r->m.height, r->m.rays,
                       r->m.seconds);
      if (r->lum && j->ratio_auto == 1 && tech < 2) {
        j->auto_q[tech] += r->lum_q;
        j->auto_results[tech]++;
        if (j->ratio_rule == IBPT_RATIO_RULE_TILES) {
          /* Every result's tiles, or the rule waits (plan_ratio_auto):
           * one missed would bias the tiles' spread. */
          size_t n = plan_ratio_tiles(j->width, j->height);
          if (!j->auto_q_tile[tech]) j->auto_q_tile[tech] = calloc(n, sizeof(double));
          if (j->auto_q_tile[tech] && r->lum_tiles)
            for (size_t b = 0; b < n; b++) j->auto_q_tile[tech][b] += r->lum_tiles[b];
          else
            j->ratio_rule = IBPT_RATIO_RULE_IMAGE; /* out of memory: the image rule */
        }
        if (!j->auto_storing) ratio_auto_choose(d, j);
      }
    }
  }
  free(r->rgb);
  free(r->lum_tiles);
  free(r);
  d->dirty = 1;
}

/* Unknown, duplicate or stale: dropped at once, before any decompression;
 * a flood of them drops the worker. */
static int result_unknown(worker_t *w, const ibpt_msg_result_t *m, ibpt_diag_t *diag) {
  daemon_t *d = w->d;
  uint64_t now = daemon_now_ms(d);
  d->duplicates_total++;
  d->unknown_results_total++;
  job_t *j = job_find(d, m->job);
  if (j) j->duplicates++;
  if (now - w->unknown_window_ms > DAEMON_UNKNOWN_WINDOW_MS) {
    w->unknown_window_ms = now;
    w->unknown_results = 0;
  }
  if (++w->unknown_results > DAEMON_MAX_UNKNOWN_RESULTS)
    return ibpt_diag_set(diag, IBPT_ELIMIT, "RESULT: more than %d for unknown assignments in %d s",
                         DAEMON_MAX_UNKNOWN_RESULTS, DAEMON_UNKNOWN_WINDOW_MS / 1000);
  if (w->unknown_results <= 4)
    ibpt_log_line(
        IBPT_LOG_WARN,
        &(ibpt_log_fields_t){.worker = w->id, .peer = w->name, .assignment = m->assignment},
        "worker %s: result for assignment %llu dropped (unknown, duplicate or stale)\n", w->name,
        (unsigned long long)m->assignment);
  return 0;
}

/* The assignment in flight that the RESULT `m` from `w` answers, or NULL
 * (unknown, duplicate, stale, or not what was assigned). */
static assignment_t *result_assignment(worker_t *w, const ibpt_msg_result_t *m) {
  assignment_t *a = assignment_find(w->d, m->assignment);
  /* Orphans (from before a restart) may be handed in by any worker. */
  if (a && a->worker && a->worker != w) a = NULL;
  job_t *j = a ? a->job : NULL;
  if (!a || a->result_pending || !j || j->id != m->job || a->technique != m->technique ||
      a->sample_begin != m->sample_begin || a->sample_count != m->sample_count || m->width != j->width ||
      m->height != j->height)
    return NULL;
  return a;
}

/* A frame's headers, before its payload is buffered: a RESULT's payload
 * is bounded by the film of the assignment it answers (zstd's bound of
 * width x height x 12 bytes; more is a protocol error that drops the
 * worker), and the payload of one that answers nothing in flight is
 * discarded unread (counted as unknown), so that no worker makes the
 * daemon hold or copy more than its assignments' results (a 1 GiB
 * payload for a 32x32 job held 1.5 GiB per connection and stalled the
 * loop for seconds). Other frames with a payload are capped by the
 * limits (a worker sends no SCENE: 0). */
static int on_conn_head(ibpt_conn_t *c, void *user, const ibpt_frame_t *f) {
  worker_t *w = user;
  (void)c;
  if (w->closing) return IBPT_EIO;
  if (!w->hello_done || f->type != IBPT_MSG_RESULT) return 0; /* on_frame refuses it */
  ibpt_diag_t diag = {{0}};
  ibpt_msg_result_t m;
  int err = ibpt_msg_result_decode(f, &m, &diag);
  if (!err && !result_assignment(w, &m)) {
    err = result_unknown(w, &m, &diag);
    if (!err) return IBPT_FRAME_SKIP;
  } else if (!err) {
    if (f->payload_len <= ibpt_zstd_bound(m.raw_size)) return 0;
    err = ibpt_diag_set(&diag, IBPT_ETOOBIG,
                        "RESULT: payload_len %llu exceeds the %llu bytes a %ux%u result compresses to at most",
                        (unsigned long long)f->payload_len, (unsigned long long)ibpt_zstd_bound(m.raw_size),
                        m.width, m.height);
  }
  send_error(w, diag.msg);
  worker_drop(w, diag.msg);
  return err;
}

static int on_result(worker_t *w, const ibpt_frame_t *f, ibpt_diag_t *diag) {
  daemon_t *d = w->d;
  ibpt_msg_result_t m;
  int err = ibpt_msg_result_decode(f, &m, diag);
  if (err) return err;
  assignment_t *a = result_assignment(w, &m);
  if (!a) return result_unknown(w, &m, diag);
  job_t *j = a->job;
  result_work_t *r = calloc(1, sizeof(*r));
  if (!r || !(r->payload = malloc(f->payload_len ? (size_t)f->payload_len : 1))) {
    free(r);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "RESULT: out of memory for %llu bytes",
                         (unsigned long long)f->payload_len);
  }
  memcpy(r->payload, f->payload, (size_t)f->payload_len);
  r->payload_len = f->payload_len;
  r->req.data = r;
  r->d = d;
  r->worker_id = w->id;
  r->m = m;
  r->cap = (size_t)d->limits.max_result_raw;
  r->bound = (double)m.sample_count * DAEMON_RESULT_BOUND * (j->max_radiance > 1.0f ? j->max_radiance : 1.0);
  r->lum = j->ratio_auto == 1 ? (j->ratio_rule == IBPT_RATIO_RULE_TILES ? 2 : 1) : 0;
  r->width = j->width;
  r->height = j->height;
  a->result_pending = 1;
  if (uv_queue_work(d->loop, &r->req, result_work, result_after) != 0) {
    a->result_pending = 0;
    free(r->payload);
    free(r);
    return ibpt_diag_set(diag, IBPT_EIO, "RESULT: cannot queue its decoding");
  }
  return 0;
}

static void job_fail_if_unrenderable(daemon_t *d, job_t *j);

static int on_heartbeat(worker_t *w, const ibpt_frame_t *f, ibpt_diag_t *diag) {
  ibpt_msg_heartbeat_t *m = malloc(sizeof(*m));
  if (!m) return IBPT_ENOMEM;
  int err = ibpt_msg_heartbeat_decode(f, m, diag), gave_up = 0;
  if (!err)
    for (uint32_t i = 0; i < m->num_devices; i++) {
      device_t *dv = find_device(w, m->devices[i].index);
      if (!dv) continue;
      if (!strcmp(m->devices[i].state, "failed") && dv->retry_ms != UINT64_MAX) {
        dv->retry_ms = UINT64_MAX; /* the worker gave up on it */
        dv->failed = 1;
        gave_up = 1;
      }
      if (!dv->failed || dv->retry_ms == UINT64_MAX)
        snprintf(dv->state, sizeof(dv->state), "%s", m->devices[i].state);
      dv->samples_per_second = m->devices[i].samples_per_second;
    }
  free(m);
  /* Jobs this worker failed may now have no device left. */
  if (gave_up)
    for (job_t *j = w->d->jobs; j; j = j->next)
      if (worker_failures(w, j->id)) job_fail_if_unrenderable(w->d, j);
  return err;
}

/* A job no remaining device may render ends as failed, with the reason. */
static void job_fail_if_unrenderable(daemon_t *d, job_t *j) {
  if (j->state != JOB_QUEUED && j->state != JOB_RUNNING) return;
  int usable = 0;
  for (worker_t *x = d->workers; x; x = x->next) {
    if (!x->hello_done || x->closing || worker_failures(x, j->id) >= DAEMON_MAX_FAILURES_PER_JOB) continue;
    for (uint32_t k = 0; k < x->num_devices; k++) usable += x->devices[k].retry_ms != UINT64_MAX;
  }
  if (!usable) {
    char why[512];
    snprintf(why, sizeof(why), "every device failed; last: %.400s", j->last_failure);
    job_fail(d, j, why);
  }
}

static int on_device_failed(worker_t *w, const ibpt_frame_t *f, ibpt_diag_t *diag) {
  uint32_t device;
  uint64_t assignment;
  char reason[IBPT_WIRE_REASON_MAX];
  int err = ibpt_msg_device_failed_decode(f, &device, &assignment, reason, diag);
  if (err) return err;
  daemon_t *d = w->d;
  device_t *dv = find_device(w, device);
  assignment_t *failed = assignment_find(d, assignment);
  job_t *fj = failed && failed->worker == w && dv && failed->device == (uint32_t)(dv - w->devices) ? failed->job : NULL;
  ibpt_log_line(IBPT_LOG_ERROR, &(ibpt_log_fields_t){.worker = w->id, .peer = w->name},
                "worker %s: device %u failed%s: %s\n", w->name, device,
                fj ? "" : " (a released assignment)", reason);
  /* One that was queued behind a failure and already taken back says
   * nothing new: only failures of assignments in flight count. */
  if (!fj) return 0;
  /* Maybe transient: no work for the device until a backoff of 1 s,
   * doubling per failure in a row, up to DAEMON_DEVICE_RETRY_MAX_MS. */
  dv->failed = 1;
  dv->failures++;
  uint64_t backoff = DAEMON_DEVICE_RETRY_MS << (dv->failures < 16 ? dv->failures - 1 : 15);
  if (backoff > DAEMON_DEVICE_RETRY_MAX_MS) backoff = DAEMON_DEVICE_RETRY_MAX_MS;
  if (dv->retry_ms != UINT64_MAX) dv->retry_ms = daemon_now_ms(d) + backoff;
  snprintf(dv->state, sizeof(dv->state), "failed");
  fj->device_failures++;
  snprintf(fj->last_failure, sizeof(fj->last_failure), "%.60s, device %u: %.300s", w->name, device, reason);
  unsigned i;
  for (i = 0; i < 8 && w->failures[i].job != fj->id; i++) {
  }
  if (i == 8) {
    for (i = 0; i < 8 && w->failures[i].job; i++) {
    }
    if (i == 8) i = (unsigned)(fj->id % 8);
    w->failures[i].job = fj->id;
    w->failures[i].count = 0;
  }
  w->failures[i].count++;
  assignments_release_device(d, w, (uint32_t)(dv - w->devices));
  job_fail_if_unrenderable(d, fj);
  d->dirty = 1;
  return 0;
}

void worker_failures_reset(worker_t *w, uint64_t job) {
  for (unsigned i = 0; i < 8; i++)
    if (w->failures[i].job == job) w->failures[i].count = 0;
}

uint32_t worker_failures(const worker_t *w, uint64_t job) {
  for (unsigned i = 0; i < 8; i++)
    if (w->failures[i].job == job) return w->failures[i].count;
  return 0;
}

static int on_frame(ibpt_conn_t *c, void *user, const ibpt_frame_t *f) {
  worker_t *w = user;
  (void)c;
  daemon_t *d = w->d;
  ibpt_diag_t diag = {{0}};
  int err = 0;
  w->last_seen_ms = daemon_now_ms(d);
  if (!w->hello_done && f->type != IBPT_MSG_HELLO) {
    send_error(w, "the first message must be HELLO");
    worker_drop(w, "spoke before HELLO");
    return IBPT_EPROTO;
  }
  switch (f->type) {
  case IBPT_MSG_HELLO:
    err = w->hello_done ? ibpt_diag_set(&diag, IBPT_EPROTO, "HELLO sent twice") : on_hello(w, f, &diag);
    break;
  case IBPT_MSG_RESULT:
    err = on_result(w, f, &diag);
    break;
  case IBPT_MSG_HEARTBEAT:
    err = on_heartbeat(w, f, &diag);
    break;
  case IBPT_MSG_SCENE_REQ: {
    char hash[IBPT_SHA256_HEX_LEN];
    err = ibpt_msg_scene_req_decode(f, hash, &diag);
    if (err) break;
    job_t *j;
    for (j = d->jobs; j; j = j->next)
      if (j->scene_frame && !strcmp(j->scene_hash, hash)) break;
    if (!j) {
      send_error(w, "unknown scene");
      break;
    }
    d->bytes_out += j->scene_frame->len;
    worker_send_shared(w, j->scene_frame);
    break;
  }
  case IBPT_MSG_DEVICE_FAILED:
    err = on_device_failed(w, f, &diag);
    break;
  case IBPT_MSG_BYE:
    worker_drop(w, "said goodbye");
    return 1;
  case IBPT_MSG_ERROR: {
    char text[IBPT_WIRE_REASON_MAX] = "";
    ibpt_msg_text_decode(f, text, &diag);
    ibpt_log_line(IBPT_LOG_ERROR, &(ibpt_log_fields_t){.worker = w->id, .peer = w->name},
                  "worker %s reports an error: %s\n", w->name, text);
    worker_drop(w, "reported an error");
    return 1;
  }
  default:
    err = ibpt_diag_set(&diag, IBPT_EPROTO, "message type %u is not for the daemon", f->type);
  }
  if (err) {
    send_error(w, diag.msg);
    worker_drop(w, diag.msg);
  }
  return err;
}

/* Bytes arrived: the worker is alive (a partly received frame counts). */
static void on_conn_bytes(ibpt_conn_t *c, void *user, size_t n) {
  worker_t *w = user;
  (void)c;
  w->d->bytes_in += n;
  w->last_seen_ms = daemon_now_ms(w->d);
  w->lag_at_seen = w->d->loop_lag_ms;
}

/* The stream ended or failed (a malformed frame, TLS). */
static void on_conn_error(ibpt_conn_t *c, void *user, int err, int gone, const char *why) {
  worker_t *w = user;
  (void)c;
  (void)err;
  if (w->closing) return;
  if (!gone) send_error(w, why);
  worker_drop(w, why);
}

static void on_connection(uv_stream_t *server, int status) {
  daemon_t *d = server->data;
  if (status < 0) return;
  worker_t *w = calloc(1, sizeof(*w));
  if (!w) return;
  w->d = d;
  ibpt_conn_config_t cfg = {
      .cb = {.on_frame = on_frame,
             .on_error = on_conn_error,
             .on_close = on_conn_close,
             .on_bytes = on_conn_bytes,
             .on_head = on_conn_head},
      .user = w,
      /* Tight caps until HELLO: a HELLO fits, nothing big is buffered. */
      .limits = &d->preauth_limits,
      .tls_ctx = d->tls_ctx,
      .tls_server = 1,
      .max_write_queue = d->max_write_queue,
      .send_buffer = d->test_small_buffers ? 4096 : 0,
  };
  if (ibpt_conn_accept(server, &cfg, &w->conn) != 0) {
    free(w);
    return;
  }
  w->next = d->workers;
  d->workers = w;
  d->num_workers++;
  w->id = ++d->next_worker_id;
  w->connected_ms = w->last_seen_ms = daemon_now_ms(d);
  w->lag_at_connect = w->lag_at_seen = d->loop_lag_ms;
  snprintf(w->name, sizeof(w->name), "(connecting)");
  ibpt_conn_peer(w->conn, w->address, sizeof(w->address));
  snprintf(w->ip, sizeof(w->ip), "%.*s", (int)(strrchr(w->address, ':') ? strrchr(w->address, ':') - w->address : 0),
           w->address);
  if (workers_authenticated(d) >= d->max_workers || d->shutting_down) {
    send_error(w, "too many workers connected (--max-workers)");
    worker_drop(w, "refused: connection cap");
    return;
  }
  /* Unauthenticated connections beyond their caps evict the oldest (the
   * list is newest first), so a flood cannot lock real workers out. */
  worker_t *oldest = NULL, *oldest_here = NULL;
  uint32_t here = 0;
  for (worker_t *x = d->workers; x; x = x->next) {
    if (!x->unauth) continue;
    oldest = x;
    if (!strcmp(x->ip, w->ip)) {
      here++;
      oldest_here = x;
    }
  }
  if (here >= DAEMON_MAX_UNAUTH_PER_ADDR || d->num_unauth >= DAEMON_MAX_UNAUTH) {
    worker_t *victim = here >= DAEMON_MAX_UNAUTH_PER_ADDR ? oldest_here : oldest;
    if (victim) {
      d->preauth_evicted_total++;
      worker_drop(victim, "evicted: too many connections without HELLO");
    }
  }
  w->unauth = 1;
  d->num_unauth++;
}

int workers_listen(daemon_t *d, const char *host, int port, ibpt_diag_t *diag) {
  /* Hidden test knob: a small unsent-data cap (and small socket buffers)
   * so that a peer that stops reading trips it within a test. */
  const char *cap = getenv("IBPT_DAEMON_TEST_WRITE_CAP");
  d->max_write_queue = cap && *cap ? strtoull(cap, NULL, 10) : WORKER_MAX_WRITE_QUEUE;
  d->test_small_buffers = cap && *cap;
  d->limits.max_scene_payload = 0; /* a worker sends no SCENE: refused at its first 24 bytes */
  d->preauth_limits = d->limits;
  d->preauth_limits.max_header = DAEMON_PREAUTH_MAX_HEADER;
  d->preauth_limits.max_scene_payload = d->preauth_limits.max_result_payload = 0;
  int rc = ibpt_listen(d->loop, &d->workers_listener, host, port, 128, on_connection, d->workers_addr,
                       sizeof(d->workers_addr), "--workers", diag);
  d->workers_listener.data = d;
  return rc;
}

/* Milliseconds from `since` to `now` less the loop's stalls counted since
 * then, never below 0: bytes read right after a stall are handled before
 * the tick adds that stall, so the stall can exceed the time since. */
static uint64_t elapsed_less_stalls(uint64_t now, uint64_t since, uint64_t stalls) {
  uint64_t elapsed = now > since ? now - since : 0;
  return elapsed > stalls ? elapsed - stalls : 0;
}

void workers_tick(daemon_t *d) {
  uint64_t now = daemon_now_ms(d);
  /* A late tick means the loop stalled (busy, or the process was stopped):
   * the peers' bytes of that time wait unread in their sockets, so the
   * lateness is not held against them (see the timeouts below). */
  if (now - d->last_tick_ms > DAEMON_TICK_MS + DAEMON_STALL_MS)
    d->loop_lag_ms += now - d->last_tick_ms - DAEMON_TICK_MS;
  d->last_tick_ms = now;
  for (worker_t *w = d->workers, *next; w; w = next) {
    next = w->next;
    if (w->closing) continue;
    /* Time the loop itself stalled is not the peer's silence: its bytes
     * waited unread in the socket. */
    uint64_t waited = elapsed_less_stalls(now, w->connected_ms, d->loop_lag_ms - w->lag_at_connect);
    uint64_t silent = elapsed_less_stalls(now, w->last_seen_ms, d->loop_lag_ms - w->lag_at_seen);
    if (!w->hello_done && waited > DAEMON_HELLO_TIMEOUT_MS)
      worker_drop(w, "no HELLO in time");
    else if (w->hello_done && silent > DAEMON_WORKER_TIMEOUT_MS)
      worker_drop(w, "stopped answering heartbeats");
  }
  /* Overdue assignments get a twin on another device. */
  assignments_expire(d, now);
  for (job_t *j = d->jobs; j; j = j->next) job_check_finished(d, j);
  d->dirty = 1;
}

void workers_close_all(daemon_t *d) {
  for (worker_t *w = d->workers; w; w = w->next) {
    if (w->closing) continue;
    ibpt_buf_t frame;
    if (ibpt_msg_text_encode(IBPT_MSG_BYE, "daemon shutting down", &frame) == 0) worker_send(w, frame);
    worker_drop(w, "daemon shutting down");
  }
  workers_reap(d); /* from a signal callback: nothing up the stack holds a worker */
  if (!uv_is_closing((uv_handle_t *)&d->workers_listener))
    uv_close((uv_handle_t *)&d->workers_listener, NULL);
}

size_t workers_metrics(daemon_t *d, char *b, size_t cap) {
  size_t n = 0;
#define OUT(...) n += (size_t)snprintf(b + n, n < cap ? cap - n : 0, __VA_ARGS__)
  OUT("# HELP ibpt_results_bad_total Results refused for NaN, Inf, negative or out-of-bound values (worker dropped).\n"
      "# TYPE ibpt_results_bad_total counter\nibpt_results_bad_total %llu\n",
      (unsigned long long)d->bad_results_total);
  OUT("# HELP ibpt_results_unknown_total Results for unknown, duplicate or stale assignments.\n"
      "# TYPE ibpt_results_unknown_total counter\nibpt_results_unknown_total %llu\n",
      (unsigned long long)d->unknown_results_total);
  OUT("# HELP ibpt_assignments_reissued_total Assignments issued again after their deadline.\n"
      "# TYPE ibpt_assignments_reissued_total counter\nibpt_assignments_reissued_total %llu\n",
      (unsigned long long)d->reissued_total);
  OUT("# HELP ibpt_worker_preauth_connections Worker-port connections that have not said HELLO.\n"
      "# TYPE ibpt_worker_preauth_connections gauge\nibpt_worker_preauth_connections %u\n", d->num_unauth);
  OUT("# HELP ibpt_worker_preauth_evicted_total Connections without HELLO evicted by newer ones.\n"
      "# TYPE ibpt_worker_preauth_evicted_total counter\nibpt_worker_preauth_evicted_total %llu\n",
      (unsigned long long)d->preauth_evicted_total);
  OUT("# HELP ibpt_loop_iteration_seconds Busy time of event-loop iterations.\n"
      "# TYPE ibpt_loop_iteration_seconds histogram\n");
  uint64_t acc = 0;
  for (int k = 0; k < 15; k++) {
    acc += d->loop_hist[k];
    OUT("ibpt_loop_iteration_seconds_bucket{le=\"%g\"} %llu\n", (double)(1u << k) / 1000.0, (unsigned long long)acc);
  }
  acc += d->loop_hist[15];
  OUT("ibpt_loop_iteration_seconds_bucket{le=\"+Inf\"} %llu\nibpt_loop_iteration_seconds_count %llu\n",
      (unsigned long long)acc, (unsigned long long)d->loop_iterations);
  OUT("# HELP ibpt_loop_iteration_max_seconds Longest event-loop iteration.\n"
      "# TYPE ibpt_loop_iteration_max_seconds gauge\nibpt_loop_iteration_max_seconds %.6f\n",
      (double)d->loop_max_us / 1e6);
  OUT("# HELP ibpt_loop_iteration_max_cpu_seconds Most CPU time of the loop thread in one iteration.\n"
      "# TYPE ibpt_loop_iteration_max_cpu_seconds gauge\nibpt_loop_iteration_max_cpu_seconds %.6f\n",
      (double)d->loop_max_cpu_us / 1e6);
  OUT("# HELP ibpt_loop_stall_seconds_total Lateness of the timeout tick beyond the stall threshold (not held against workers).\n"
      "# TYPE ibpt_loop_stall_seconds_total counter\nibpt_loop_stall_seconds_total %.3f\n",
      (double)d->loop_lag_ms / 1000.0);
#undef OUT
  return n;
}
