/*
 * ibpt-worker's engine: one connection to the daemon on a libuv loop, and
 * one thread per OpenCL device with its own queue of assignments. Device
 * threads hand finished results (compressed already) back to the loop
 * through a uv_async_t. Scenes are cached by content hash. When the
 * connection goes, queued work is dropped (the daemon hands it out again),
 * running work finishes and its results wait for the reconnect (a daemon
 * restarted from a checkpoint takes them), and the worker reconnects with
 * exponential backoff.
 */
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <uv.h>

#include "farm.h"
#include "metrics.h"
#include "ibpt/log.h"
#include "ibpt/scene.h"
#include "ibpt/protocol.h"
#include "ibpt/device.h"

/* Scenes kept in memory; the oldest is forgotten beyond this. */
#define SCENE_CACHE 8
/* A failed device waits 0.25 s, doubling per failure in a row (ready
 * before the daemon's own backoff of 1 s, doubling, hands it work again),
 * and is given up after this many failures in a row (about 30 s). */
#define WORKER_DEVICE_RETRY_MS 250L
#define WORKER_DEVICE_MAX_FAILURES 8
#define BACKOFF_MIN_MS 250
/* Finished results kept while the daemon is away; older ones are dropped
 * (the daemon hands their ranges out again). */
#define RESULTS_KEPT 64
#define BACKOFF_MAX_MS 10000

_Static_assert(IBPT_WIRE_PT_BOOST_MAX == IBPT_PT_BOOST_MAX, "ASSIGN's pt_boost cap is the device's");
_Static_assert(IBPT_WIRE_PT_MAP_RULE == IBPT_PT_MAP_RULE, "HELLO's pt_map is the device's map rule");
_Static_assert(IBPT_WIRE_MIS_RULE == IBPT_MIS_RULE, "HELLO's mis is the kernels' weights rule");

typedef struct job_item {
  ibpt_msg_assign_t a;
  struct job_item *next;
} job_item_t;

typedef struct result_item {
  ibpt_buf_t frame; /* an encoded RESULT or DEVICE_FAILED */
  struct result_item *next;
} result_item_t;

/* PT multiplier maps of one scene kept at once (one per K; a scene's jobs
 * nearly always share the default K): beyond it the least recently used
 * map no device is reading is replaced. */
#define SCENE_MAPS 4

/* The PT multiplier map of a scene for one K (README "Per-pixel PT
 * samples"): computed once on this worker by the first device thread that
 * needs it (seconds of host time at 1080p) and uploaded by every device
 * from this copy; freed with its scene (scene_store, the worker's end). */
typedef struct {
  uint32_t boost;  /* its K; 0: the slot is free */
  int computing;   /* a device thread is computing it (map still NULL) */
  uint8_t *map;    /* width * height bytes of the scene's film */
  unsigned users;  /* device threads uploading it right now */
  uint64_t used;
} scene_map_t;

typedef struct {
  char hash[IBPT_SHA256_HEX_LEN];
  void *blob;
  size_t len;
  uint64_t used;
  scene_map_t maps[SCENE_MAPS];
  /* The daemon said its job ended (CANCEL's ended_scene): freed with its
   * maps once no assignment of it is queued or running (scenes_release). */
  int release;
} scene_entry_t;

/* A finished assignment waiting to be compressed and framed, off the
 * device's thread so that the device goes on to its next assignment. */
typedef struct pack_item {
  ibpt_msg_result_t m;
  float *rgb;
  struct pack_item *next;
} pack_item_t;

typedef struct farm farm_t;

typedef struct {
  farm_t *f;
  int index; /* OpenCL device index */
  ibpt_device_t *dev;
  pthread_t thread;
  job_item_t *queue;
  int busy, failed;
  int failures;         /* consecutive failed assignments; a success resets it */
  int faults_injected;  /* launches failed by the IBPT_FAULT_DEVICE hook */
  uint64_t running_job; /* job of the running assignment */
  int abort;            /* the running assignment should stop */
  char current_scene[IBPT_SHA256_HEX_LEN];
  uint32_t map_boost; /* the K of the PT map set on the device for current_scene; 0: none */
  double samples_per_second;
  /* For --metrics (under f->lock): assignments rendered, their samples
   * (paths) and rays, time spent rendering, failed assignments. */
  uint64_t done, samples, rays, failures_total;
  double busy_seconds;
} dev_slot_t;

struct farm {
  const farm_options_t *opt;
  uv_loop_t *loop;
  ibpt_conn_t *conn; /* the connection to the daemon (protocol/conn.c), NULL between connections */
  int conn_closing;  /* ibpt_conn_close called on it; on_conn_close clears conn */
  uv_timer_t heartbeat, reconnect;
  uv_async_t wake;
  uv_signal_t sigterm, sigint;
  int connected, connecting, stopping, welcomed, resolving;
  int welcomed_once; /* a WELCOME arrived on some connection */
  unsigned backoff_ms;
  uint32_t heartbeat_ms;
  void *tls_ctx;   /* client SSL_CTX when --tls-ca is given */
  char host[256];  /* the daemon's address, for certificate checks */
  ibpt_wire_limits_t limits;
  pthread_mutex_t lock;
  pthread_cond_t cond;
  int quit;
  result_item_t *results, **results_tail;
  pack_item_t *packs, **packs_tail;
  unsigned packing; /* results queued or being compressed */
  pthread_t packer;
  scene_entry_t scenes[SCENE_CACHE];
  uint64_t scene_clock;
  int ndev;
  dev_slot_t devs[IBPT_WIRE_MAX_DEVICES];
  int exit_code;
  worker_http_t *http;   /* --metrics listener, or NULL */
  double started;        /* now_s() at start */
  uint64_t welcomes;     /* connections the daemon welcomed */
  char worker_id[32];    /* the daemon's id for this worker, "" before a WELCOME */
  uint64_t maps_computed; /* PT multiplier maps computed (scene_map_get), for --metrics */
  uint64_t scenes_released; /* scenes freed at their jobs' end (scenes_release), for --metrics */
  double map_seconds;     /* host time spent computing them */
};

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void send_frame(farm_t *f, ibpt_buf_t frame) {
  if (!f->connected) {
    free(frame.base);
    return;
  }
  ibpt_conn_send(f->conn, frame);
}

/* ---- scenes (the cache is shared with device threads under f->lock) ---- */

static scene_entry_t *scene_find(farm_t *f, const char *hash) {
  for (int i = 0; i < SCENE_CACHE; i++)
    if (f->scenes[i].blob && !strcmp(f->scenes[i].hash, hash)) return &f->scenes[i];
  return NULL;
}

/* Frees a scene's maps (no device reads them: the scene is not in use). */
static void scene_maps_free(scene_entry_t *e) {
  for (int k = 0; k < SCENE_MAPS; k++) free(e->maps[k].map);
  memset(e->maps, 0, sizeof(e->maps));
}

/* Frees the scenes marked for release that no assignment uses (none
 * queued for them, no device rendering them; a device busy with a scene
 * holds its maps too). Under f->lock. */
static void scenes_release(farm_t *f) {
  for (int i = 0; i < SCENE_CACHE; i++) {
    scene_entry_t *e = &f->scenes[i];
    if (!e->release || !e->blob) continue;
    int in_use = 0;
    for (int k = 0; k < f->ndev && !in_use; k++) {
      dev_slot_t *s = &f->devs[k];
      if (s->busy && !strcmp(s->current_scene, e->hash)) in_use = 1;
      for (job_item_t *it = s->queue; it && !in_use; it = it->next)
        if (!strcmp(it->a.scene, e->hash)) in_use = 1;
    }
    if (in_use) continue;
    ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-worker: scene %.12s released (its job ended)\n", e->hash);
    free(e->blob);
    scene_maps_free(e);
    memset(e, 0, sizeof(*e));
    f->scenes_released++;
  }
}

static void scene_store(farm_t *f, const char *hash, void *blob, size_t len) {
  pthread_mutex_lock(&f->lock);
  scene_entry_t *e = scene_find(f, hash);
  if (e) {
    free(blob);
  } else {
    /* Replace the least recently used entry no device is rendering. */
    int victim = -1;
    for (int i = 0; i < SCENE_CACHE; i++) {
      int in_use = 0;
      for (int k = 0; k < f->ndev; k++)
        if (f->devs[k].busy && !strcmp(f->devs[k].current_scene, f->scenes[i].hash)) in_use = 1;
      if (in_use) continue;
      if (victim < 0 || !f->scenes[i].blob || f->scenes[i].used < f->scenes[victim].used) victim = i;
    }
    if (victim < 0) {
      free(blob);
    } else {
      free(f->scenes[victim].blob);
      e = &f->scenes[victim];
      scene_maps_free(e);
      snprintf(e->hash, sizeof(e->hash), "%s", hash);
      e->blob = blob;
      e->len = len;
    }
  }
  if (e) {
    e->used = ++f->scene_clock;
    e->release = 0; /* wanted again */
  }
  pthread_cond_broadcast(&f->cond);
  pthread_mutex_unlock(&f->lock);
}

/* ---- device threads ---- */

static void post_result(farm_t *f, ibpt_buf_t frame) {
  result_item_t *r = malloc(sizeof(*r));
  if (!r) {
    free(frame.base);
    return;
  }
  r->frame = frame;
  r->next = NULL;
  pthread_mutex_lock(&f->lock);
  *f->results_tail = r;
  f->results_tail = &r->next;
  pthread_mutex_unlock(&f->lock);
  uv_async_send(&f->wake);
}

/* The packer thread: compresses and frames finished results. */
static void *packer_main(void *arg) {
  farm_t *f = arg;
  for (;;) {
    pthread_mutex_lock(&f->lock);
    while (!f->packs && !f->quit) pthread_cond_wait(&f->cond, &f->lock);
    if (f->quit) {
      /* The loop is gone: nothing can be sent any more. */
      while (f->packs) {
        pack_item_t *dead = f->packs;
        f->packs = dead->next;
        free(dead->rgb);
        free(dead);
      }
      pthread_mutex_unlock(&f->lock);
      break;
    }
    pack_item_t *pk = f->packs;
    f->packs = pk->next;
    if (!f->packs) f->packs_tail = &f->packs;
    pthread_mutex_unlock(&f->lock);
    ibpt_buf_t frame;
    if (ibpt_msg_result_encode(&pk->m, pk->rgb, &frame) == 0) post_result(f, frame);
    free(pk->rgb);
    free(pk);
    pthread_mutex_lock(&f->lock);
    f->packing--;
    pthread_mutex_unlock(&f->lock);
    uv_async_send(&f->wake);
  }
  return NULL;
}

/* The device's cancel hook: stop between launches when the assignment
 * was taken back or the worker quits. */
static int assignment_cancelled(void *user) {
  dev_slot_t *s = user;
  pthread_mutex_lock(&s->f->lock);
  int stop = s->abort || s->f->quit;
  pthread_mutex_unlock(&s->f->lock);
  return stop;
}

/*
 * The PT multiplier map of scene entry `e` for K = `boost`, for a device
 * thread busy with that scene (so that the entry stays): the cached one,
 * or computed now by this thread and kept for the worker's other devices
 * (one that another thread is computing is waited for; devices on other
 * scenes go on meanwhile, the lock is not held while computing). Returns
 * the slot with users counted (scene_map_put), or NULL with *own set to
 * a map of this thread's own when every slot is taken (or *own NULL and
 * the error in diag).
 */
static scene_map_t *scene_map_get(farm_t *f, scene_entry_t *e, uint32_t boost, const void *blob, size_t len,
                                  size_t pixels, uint8_t **own, int *rc, ibpt_diag_t *diag) {
  *own = NULL;
  *rc = 0;
  pthread_mutex_lock(&f->lock);
  scene_map_t *m;
  for (;;) {
    m = NULL;
    for (int k = 0; k < SCENE_MAPS; k++)
      if (e->maps[k].boost == boost) m = &e->maps[k];
    if (!m || !m->computing || f->quit) break;
    pthread_cond_wait(&f->cond, &f->lock);
  }
  if (f->quit) {
    pthread_mutex_unlock(&f->lock);
    *rc = IBPT_ECANCELLED;
    return NULL;
  }
  if (m) {
    m->users++;
    m->used = ++f->scene_clock;
    pthread_mutex_unlock(&f->lock);
    return m;
  }
  /* Not there: a free slot, else the least recently used one that is
   * neither being computed nor read. */
  for (int k = 0; k < SCENE_MAPS; k++) {
    scene_map_t *c = &e->maps[k];
    if (c->computing || c->users) continue;
    if (!m || !c->boost || (m->boost && c->used < m->used)) m = c;
  }
  if (m) {
    free(m->map);
    m->map = NULL;
    m->boost = boost;
    m->computing = 1;
    m->users = 1;
  }
  pthread_mutex_unlock(&f->lock);
  uint8_t *map = malloc(pixels + 1);
  double t0 = now_s();
  *rc = map ? ibpt_pt_map_compute(blob, len, boost, map, diag)
            : ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for the PT map");
  double secs = now_s() - t0;
  if (*rc) {
    free(map);
    map = NULL;
  }
  pthread_mutex_lock(&f->lock);
  if (map) {
    f->maps_computed++;
    f->map_seconds += secs;
  }
  if (m) {
    m->computing = 0;
    if (map) {
      m->map = map;
      m->used = ++f->scene_clock;
    } else {
      m->boost = 0; /* the next one to ask tries again */
      m->users = 0;
      m = NULL;
    }
    pthread_cond_broadcast(&f->cond);
  } else {
    *own = map;
  }
  pthread_mutex_unlock(&f->lock);
  if (map)
    ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-worker: PT map of scene %.12s (pt_boost %u) computed in %.2f s%s\n",
                  e->hash, boost, secs, m ? ", shared by this worker's devices" : "");
  return m;
}

static void scene_map_put(farm_t *f, scene_map_t *m) {
  pthread_mutex_lock(&f->lock);
  m->users--;
  pthread_mutex_unlock(&f->lock);
}

/*
 * Sets the PT multiplier map of assignment `a`'s K on the device (the
 * scene `blob` of cache entry `e` is the one on it), unless it is there
 * already: both passes of a job with pt_boost > 1 use it, and it is the
 * same map ibpt-render builds (ibpt_pt_map_compute is a deterministic
 * function of the blob and K; the worker computes it once per scene and
 * K for all its devices, scene_map_get), so farm and local images agree.
 * A new scene on the device clears it.
 */
static int map_for(dev_slot_t *s, const ibpt_msg_assign_t *a, scene_entry_t *e, const void *blob, size_t len,
                   ibpt_diag_t *diag) {
  if (a->pt_boost <= 1 || s->map_boost == a->pt_boost) return 0;
  if (len < sizeof(ibpt_scene_header_t)) return ibpt_diag_set(diag, IBPT_EINVAL, "PT map: scene blob too short");
  /* The map covers the scene's film (the ASSIGN's width and height are the
   * daemon's word; the pass checks they agree). */
  const ibpt_scene_header_t *h = blob;
  uint8_t *own = NULL;
  int rc = 0;
  scene_map_t *m = scene_map_get(s->f, e, a->pt_boost, blob, len, (size_t)h->camera.width * h->camera.height, &own,
                                 &rc, diag);
  if (m) {
    rc = ibpt_device_set_pt_map(s->dev, m->map, a->pt_boost, diag);
    scene_map_put(s->f, m);
  } else if (own) {
    rc = ibpt_device_set_pt_map(s->dev, own, a->pt_boost, diag);
    free(own);
  }
  if (rc == 0) s->map_boost = a->pt_boost;
  return rc;
}

/* Renders one assignment; returns 0, IBPT_ECANCELLED if it was
 * cancelled, or another error code.
 * The device runs it whole (its own launches, sums kept on the device,
 * one readback); only the cancel hook runs between launches. */
static int render_assignment(dev_slot_t *s, const ibpt_msg_assign_t *a, float *out_rgb,
                             uint64_t *rays, ibpt_diag_t *diag) {
  size_t pixels = (size_t)a->width * a->height;
  float *film = malloc(pixels * 4 * sizeof(float));
  if (!film) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for the film");
  *rays = 0;
  if (assignment_cancelled(s)) {
    free(film);
    return IBPT_ECANCELLED;
  }
  ibpt_pass_params_t pp;
  memset(&pp, 0, sizeof(pp));
  pp.seed = a->seed;
  pp.sample_begin = a->sample_begin;
  pp.sample_count = a->sample_count;
  pp.width = a->width;
  pp.height = a->height;
  pp.max_depth = a->max_depth;
  pp.rr_depth = a->rr_depth;
  pp.n_pt = a->n_pt;
  pp.n_lt = a->n_lt;
  pp.pt_boost = a->pt_boost > 1 ? a->pt_boost : 0;
  int rc;
  if (s->f->opt->fail_device == s->index &&
      (s->f->opt->fail_count <= 0 || s->faults_injected++ < s->f->opt->fail_count)) {
    rc = ibpt_diag_set(diag, IBPT_ECL, "injected fault (IBPT_FAULT_DEVICE=%d): kernel launch failed", s->index);
  } else {
    ibpt_device_set_cancel(s->dev, assignment_cancelled, s);
    rc = ibpt_device_run_pass(s->dev, a->technique, &pp, film, rays, diag);
    ibpt_device_set_cancel(s->dev, NULL, NULL);
    if (rc == IBPT_EINTR) rc = IBPT_ECANCELLED;
  }
  if (rc == 0)
    for (size_t i = 0; i < pixels; i++)
      for (int c = 0; c < 3; c++) out_rgb[3 * i + c] = film[4 * i + c];
  free(film);
  return rc;
}

static void *device_main(void *arg) {
  dev_slot_t *s = arg;
  farm_t *f = s->f;
  for (;;) {
    pthread_mutex_lock(&f->lock);
    while (!f->quit && (!s->queue || (s->queue && !scene_find(f, s->queue->a.scene))))
      pthread_cond_wait(&f->cond, &f->lock);
    if (f->quit) {
      pthread_mutex_unlock(&f->lock);
      break;
    }
    job_item_t *it = s->queue;
    s->queue = it->next;
    scene_entry_t *e = scene_find(f, it->a.scene);
    s->busy = 1;
    int need_upload = strcmp(s->current_scene, it->a.scene) != 0;
    snprintf(s->current_scene, sizeof(s->current_scene), "%s", it->a.scene);
    void *blob = e->blob;
    size_t len = e->len;
    s->running_job = it->a.job;
    s->abort = 0;
    pthread_mutex_unlock(&f->lock);

    ibpt_diag_t diag = {{0}};
    int rc = 0;
    if (need_upload) {
      s->map_boost = 0;
      rc = ibpt_device_set_scene(s->dev, blob, len, &diag);
    }
    size_t n = (size_t)it->a.width * it->a.height * 3;
    float *rgb = malloc(n * sizeof(float));
    uint64_t rays = 0;
    if (!rgb) rc = ibpt_diag_set(&diag, IBPT_ENOMEM, "out of memory for the image");
    if (rc == 0) rc = map_for(s, &it->a, e, blob, len, &diag);
    /* The result's seconds are the render's alone: the map is host work
     * done once per scene and K for the whole worker (counted in
     * ibpt_worker_pt_map_seconds_total), and counted in the first result
     * it made ratio=auto's pilot costs (results of 10-40 ms here, about 1
     * ms on a GPU) and the daemon's speed of that device wrong. */
    double t0 = now_s();
    if (rc == 0) rc = render_assignment(s, &it->a, rgb, &rays, &diag);
    double secs = now_s() - t0;
    ibpt_buf_t frame = {NULL, 0};
    if (rc == 0) {
      ibpt_msg_result_t m;
      ibpt_msg_result_init(&m, &it->a, rays, secs > 1e-6 ? secs : 1e-6);
      pack_item_t *pk = malloc(sizeof(*pk));
      pthread_mutex_lock(&f->lock);
      s->failures = 0;
      s->done++;
      s->samples += (uint64_t)it->a.sample_count * it->a.width * it->a.height;
      s->rays += rays;
      s->busy_seconds += secs;
      s->samples_per_second = (double)it->a.sample_count * it->a.width * it->a.height / m.seconds;
      if (pk) {
        pk->m = m;
        pk->rgb = rgb;
        pk->next = NULL;
        *f->packs_tail = pk;
        f->packs_tail = &pk->next;
        f->packing++;
        rgb = NULL; /* the packer owns it now */
        pthread_cond_broadcast(&f->cond);
      }
      pthread_mutex_unlock(&f->lock);
    } else if (rc != IBPT_ECANCELLED) {
      ibpt_log_line(IBPT_LOG_ERROR, &(ibpt_log_fields_t){.device_plus1 = IBPT_LOG_DEVICE(s->index)},
                    "ibpt-worker: device %d failed: %s\n", s->index, diag.msg);
      if (ibpt_msg_device_failed_encode(it->a.device, it->a.assignment, diag.msg, &frame) == 0)
        post_result(f, frame);
      pthread_mutex_lock(&f->lock);
      s->failures_total++;
      s->busy_seconds += secs;
      /* Maybe transient: its queue goes back to the daemon (which reissues
       * it), the scene is uploaded again, and after a backoff the device
       * takes work again; it gives up after WORKER_DEVICE_MAX_FAILURES in
       * a row. */
      while (s->queue) {
        job_item_t *q = s->queue;
        s->queue = q->next;
        free(q);
      }
      s->current_scene[0] = '\0';
      if (++s->failures >= WORKER_DEVICE_MAX_FAILURES) {
        s->failed = 1;
      } else {
        struct timespec until;
        clock_gettime(CLOCK_REALTIME, &until);
        long ms = WORKER_DEVICE_RETRY_MS << (s->failures - 1);
        until.tv_sec += ms / 1000;
        until.tv_nsec += (ms % 1000) * 1000000L;
        if (until.tv_nsec >= 1000000000L) {
          until.tv_sec++;
          until.tv_nsec -= 1000000000L;
        }
        while (!f->quit && pthread_cond_timedwait(&f->cond, &f->lock, &until) == 0) {
        }
      }
      pthread_mutex_unlock(&f->lock);
    }
    free(rgb);
    free(it);
    pthread_mutex_lock(&f->lock);
    s->busy = 0;
    scenes_release(f);
    pthread_cond_broadcast(&f->cond);
    int failed = s->failed;
    pthread_mutex_unlock(&f->lock);
    uv_async_send(&f->wake);
    if (failed) break;
  }
  return NULL;
}

/* ---- the connection ---- */

static void schedule_reconnect(farm_t *f);

static void drop_queues(farm_t *f) {
  pthread_mutex_lock(&f->lock);
  for (int i = 0; i < f->ndev; i++) {
    while (f->devs[i].queue) {
      job_item_t *it = f->devs[i].queue;
      f->devs[i].queue = it->next;
      free(it);
    }
    /* A running assignment finishes: its result is handed in after the
     * reconnect (a daemon restarted from a checkpoint still wants it). */
  }
  pthread_mutex_unlock(&f->lock);
}

/* The connection's close callback, from the loop: the connection frees
 * its reader and TLS session itself after this returns. */
static void on_conn_close(ibpt_conn_t *c, void *user) {
  farm_t *f = user;
  (void)c;
  f->conn = NULL;
  f->conn_closing = 0;
  if (!f->stopping) schedule_reconnect(f);
}

static void conn_close(farm_t *f) {
  if (!f->conn || f->conn_closing) return;
  f->conn_closing = 1;
  ibpt_conn_close(f->conn);
}

static void begin_stop(farm_t *f);

static void disconnect(farm_t *f, const char *why) {
  if (!f->conn || f->conn_closing) return;
  if (f->connected) ibpt_log_line(IBPT_LOG_WARN, NULL, "ibpt-worker: disconnected: %s\n", why);
  f->connected = 0;
  f->welcomed = 0;
  uv_timer_stop(&f->heartbeat);
  drop_queues(f);
  conn_close(f);
}

static void send_hello(farm_t *f) {
  ibpt_msg_hello_t *m = calloc(1, sizeof(*m));
  if (!m) return;
  snprintf(m->name, sizeof(m->name), "%s", f->opt->name);
  snprintf(m->token, sizeof(m->token), "%s", f->opt->token ? f->opt->token : "");
  m->protocol = IBPT_WIRE_VERSION;
  m->num_tags = f->opt->num_tags;
  m->pt_boost_max = IBPT_PT_BOOST_MAX; /* it builds the PT map for any K (see map_for) */
  m->pt_map = IBPT_WIRE_PT_MAP_RULE;     /* ibpt_pt_map_compute's rule */
  m->mis = IBPT_WIRE_MIS_RULE;           /* the kernels' weights (IBPT_MIS_RULE) */
  memcpy(m->tags, f->opt->tags, sizeof(m->tags));
  /* Under the lock: a device's thread marks it failed. */
  pthread_mutex_lock(&f->lock);
  for (int i = 0; i < f->ndev; i++) {
    if (f->devs[i].failed) continue;
    const ibpt_device_info_t *info = ibpt_device_info(f->devs[i].dev);
    ibpt_wire_device_t *d = &m->devices[m->num_devices++];
    d->index = (uint32_t)f->devs[i].index;
    snprintf(d->name, sizeof(d->name), "%.127s", info->name);
    snprintf(d->vendor, sizeof(d->vendor), "%.127s", info->vendor);
    snprintf(d->type, sizeof(d->type), "%s", info->is_gpu ? "gpu" : "cpu");
    d->compute_units = info->compute_units;
    d->memory = info->global_mem;
  }
  for (int i = 0; i < SCENE_CACHE; i++)
    if (f->scenes[i].blob) snprintf(m->scenes[m->num_scenes++], 65, "%s", f->scenes[i].hash);
  pthread_mutex_unlock(&f->lock);
  ibpt_buf_t frame;
  if (ibpt_msg_hello_encode(m, &frame) == 0) send_frame(f, frame);
  free(m);
}

static void send_heartbeat(farm_t *f) {
  ibpt_msg_heartbeat_t *m = calloc(1, sizeof(*m));
  if (!m) return;
  m->time_ms = (uint64_t)(now_s() * 1000.0);
  pthread_mutex_lock(&f->lock);
  for (int i = 0; i < f->ndev; i++) {
    dev_slot_t *s = &f->devs[i];
    m->devices[m->num_devices].index = (uint32_t)s->index;
    snprintf(m->devices[m->num_devices].state, 8, "%s", s->failed ? "failed" : s->busy ? "busy" : "idle");
    m->devices[m->num_devices].samples_per_second = s->samples_per_second;
    m->num_devices++;
  }
  pthread_mutex_unlock(&f->lock);
  ibpt_buf_t frame;
  if (ibpt_msg_heartbeat_encode(m, &frame) == 0) send_frame(f, frame);
  free(m);
}

static void on_heartbeat(uv_timer_t *t) { send_heartbeat(t->data); }

static dev_slot_t *slot_of(farm_t *f, uint32_t index) {
  for (int i = 0; i < f->ndev; i++)
    if ((uint32_t)f->devs[i].index == index) return &f->devs[i];
  return NULL;
}

static int on_frame(ibpt_conn_t *c, void *user, const ibpt_frame_t *fr) {
  farm_t *f = user;
  (void)c;
  ibpt_diag_t diag = {{0}};
  int err = 0;
  switch (fr->type) {
  case IBPT_MSG_WELCOME: {
    char id[32];
    err = ibpt_msg_welcome_decode(fr, id, &f->heartbeat_ms, &diag);
    if (err) break;
    ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-worker: joined as worker %s\n", id);
    snprintf(f->worker_id, sizeof(f->worker_id), "%s", id);
    f->welcomes++;
    f->welcomed = 1;
    f->welcomed_once = 1;
    uv_async_send(&f->wake); /* results kept while away go out now */
    f->backoff_ms = BACKOFF_MIN_MS;
    uint32_t every = f->heartbeat_ms < 100 ? 100 : f->heartbeat_ms;
    uv_timer_start(&f->heartbeat, on_heartbeat, every, every);
    break;
  }
  case IBPT_MSG_SCENE: {
    char hash[IBPT_SHA256_HEX_LEN];
    uint64_t raw;
    err = ibpt_msg_scene_decode(fr, hash, &raw, &diag);
    if (err) break;
    void *blob = NULL;
    err = ibpt_zstd_decompress(fr->payload, (size_t)fr->payload_len, (size_t)raw,
                               (size_t)f->limits.max_scene_raw, &blob, &diag);
    if (err) break;
    char got[IBPT_SHA256_HEX_LEN];
    ibpt_sha256_hex(blob, (size_t)raw, got);
    if (strcmp(got, hash) != 0) {
      free(blob);
      err = ibpt_diag_set(&diag, IBPT_EFORMAT, "SCENE: content does not match its hash");
      break;
    }
    err = ibpt_scene_validate(blob, (size_t)raw, &diag);
    if (err) {
      free(blob);
      break;
    }
    scene_store(f, hash, blob, (size_t)raw);
    break;
  }
  case IBPT_MSG_ASSIGN: {
    job_item_t *it = calloc(1, sizeof(*it));
    if (!it) return IBPT_ENOMEM;
    err = ibpt_msg_assign_decode(fr, &it->a, &diag);
    dev_slot_t *s = err ? NULL : slot_of(f, it->a.device);
    if (!err && !s) err = ibpt_diag_set(&diag, IBPT_EPROTO, "ASSIGN: no device %u here", it->a.device);
    if (err) {
      free(it);
      break;
    }
    if (f->stopping) { /* leaving: not started; the daemon hands it out again once this worker is gone */
      free(it);
      break;
    }
    pthread_mutex_lock(&f->lock);
    scene_entry_t *e = scene_find(f, it->a.scene);
    int have = e != NULL;
    if (e) e->release = 0; /* a job of the scene again */
    job_item_t **tail = &s->queue;
    while (*tail) tail = &(*tail)->next;
    *tail = it;
    pthread_cond_broadcast(&f->cond);
    pthread_mutex_unlock(&f->lock);
    if (!have) {
      ibpt_buf_t frame;
      if (ibpt_msg_scene_req_encode(it->a.scene, &frame) == 0) send_frame(f, frame);
    }
    break;
  }
  case IBPT_MSG_CANCEL: {
    uint64_t job, assignment;
    char ended[IBPT_SHA256_HEX_LEN];
    err = ibpt_msg_cancel_decode_ex(fr, &job, &assignment, ended, &diag);
    if (err) break;
    pthread_mutex_lock(&f->lock);
    for (int i = 0; i < f->ndev; i++) {
      job_item_t **it = &f->devs[i].queue;
      while (*it) {
        if ((*it)->a.job == job) {
          job_item_t *dead = *it;
          *it = dead->next;
          free(dead);
        } else {
          it = &(*it)->next;
        }
      }
      if (f->devs[i].busy && f->devs[i].running_job == job) f->devs[i].abort = 1;
    }
    /* The job ended and no other job of the daemon uses its scene: the
     * scene and its PT maps go once nothing renders them. */
    scene_entry_t *e = ended[0] ? scene_find(f, ended) : NULL;
    if (e) {
      e->release = 1;
      scenes_release(f);
    }
    pthread_mutex_unlock(&f->lock);
    break;
  }
  case IBPT_MSG_HEARTBEAT:
    break;
  case IBPT_MSG_BYE:
  case IBPT_MSG_ERROR: {
    char text[IBPT_WIRE_REASON_MAX] = "";
    ibpt_msg_text_decode(fr, text, &diag);
    ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-worker: daemon says %s: %s\n",
                  fr->type == IBPT_MSG_BYE ? "bye" : "error", text);
    int was_welcomed = f->welcomed;
    disconnect(f, "closed by the daemon");
    /* An ERROR before WELCOME is the daemon refusing this worker (its
     * token, its protocol version): retrying would be refused again. A
     * worker welcomed before goes on retrying (a daemon restarting may
     * refuse it for a while), unless it is its token that is refused: a
     * token removed from the daemon's file does not come back by itself. */
    if (fr->type == IBPT_MSG_ERROR && !was_welcomed &&
        (!f->welcomed_once || strstr(text, "authentication failed") != NULL)) {
      ibpt_log_line(IBPT_LOG_WARN, NULL, "ibpt-worker: refused by the daemon: %s\n", text);
      f->exit_code = FARM_EXIT_REFUSED;
      begin_stop(f);
    }
    return 1;
  }
  default:
    err = ibpt_diag_set(&diag, IBPT_EPROTO, "message type %u is not for a worker", fr->type);
  }
  if (err) {
    ibpt_buf_t frame;
    if (ibpt_msg_text_encode(IBPT_MSG_ERROR, diag.msg, &frame) == 0) send_frame(f, frame);
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: protocol error: %s\n", diag.msg);
    disconnect(f, diag.msg);
  }
  return err;
}

/* The stream ended or failed: a malformed frame, TLS, the daemon gone. */
static void on_conn_error(ibpt_conn_t *c, void *user, int err, int gone, const char *why) {
  farm_t *f = user;
  (void)c;
  (void)err;
  if (gone) {
    disconnect(f, !strcmp(why, "connection closed") ? "the daemon closed the connection" : why);
    return;
  }
  if (f->connected) ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: %s\n", why);
  disconnect(f, why);
}

static void on_connect(ibpt_conn_t *c, void *user, int status) {
  farm_t *f = user;
  (void)c;
  f->connecting = 0;
  if (status != 0) { /* the connection closes itself; on_conn_close retries */
    if (f->backoff_ms <= BACKOFF_MIN_MS)
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: cannot connect to %s: %s (retrying)\n",
                    f->opt->connect, uv_strerror(status));
    return;
  }
  if (f->stopping) {
    conn_close(f);
    return;
  }
  f->connected = 1;
  ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-worker: connected to %s\n", f->opt->connect);
  send_hello(f);
}

static void connect_to(farm_t *f, const struct sockaddr *sa) {
  ibpt_conn_config_t cfg = {
      .cb = {.on_frame = on_frame, .on_error = on_conn_error, .on_close = on_conn_close, .on_connect = on_connect},
      .user = f,
      .limits = &f->limits,
      .tls_ctx = f->tls_ctx,
      .peer_host = f->host,
      /* No cap: what a worker sends is bounded by itself (RESULTS_KEPT
       * results, one heartbeat per period). */
      .max_write_queue = 0,
  };
  f->connecting = 1;
  if (ibpt_conn_connect(f->loop, sa, &cfg, &f->conn) != 0) {
    f->connecting = 0;
    schedule_reconnect(f);
  }
}

static void on_resolved(uv_getaddrinfo_t *req, int status, struct addrinfo *res) {
  farm_t *f = req->data;
  free(req);
  f->resolving = 0;
  if (status != 0 || !res || f->stopping) {
    if (status != 0 && f->backoff_ms <= BACKOFF_MIN_MS)
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: cannot resolve %s: %s (retrying)\n",
                    f->host, uv_strerror(status));
    if (res) uv_freeaddrinfo(res);
    schedule_reconnect(f);
    return;
  }
  connect_to(f, res->ai_addr);
  uv_freeaddrinfo(res);
}

static void try_connect(farm_t *f) {
  if (f->stopping || f->conn || f->resolving) return;
  char host[256];
  const char *colon = strrchr(f->opt->connect, ':');
  size_t hl = colon ? (size_t)(colon - f->opt->connect) : 0;
  if (!colon || hl == 0 || hl >= sizeof(host)) return;
  memcpy(host, f->opt->connect, hl);
  host[hl] = '\0';
  snprintf(f->host, sizeof(f->host), "%s", host);
  int port = atoi(colon + 1);
  struct sockaddr_storage sa;
  if (uv_ip4_addr(host, port, (struct sockaddr_in *)&sa) == 0 ||
      uv_ip6_addr(host, port, (struct sockaddr_in6 *)&sa) == 0) {
    connect_to(f, (struct sockaddr *)&sa);
    return;
  }
  /* A host name (e.g. a Kubernetes service): resolved off the loop. */
  uv_getaddrinfo_t *req = malloc(sizeof(*req));
  if (!req) return;
  req->data = f;
  struct addrinfo hints;
  memset(&hints, 0, sizeof(hints));
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  f->resolving = 1;
  if (uv_getaddrinfo(f->loop, req, on_resolved, host, colon + 1, &hints) != 0) {
    f->resolving = 0;
    free(req);
    schedule_reconnect(f);
  }
}

static void on_reconnect(uv_timer_t *t) { try_connect(t->data); }

static void schedule_reconnect(farm_t *f) {
  if (f->stopping) return;
  uv_timer_start(&f->reconnect, on_reconnect, f->backoff_ms, 0);
  f->backoff_ms = f->backoff_ms * 2 > BACKOFF_MAX_MS ? BACKOFF_MAX_MS : f->backoff_ms * 2;
}

/* Results and state changes from the device threads. */
static void on_wake(uv_async_t *a) {
  farm_t *f = a->data;
  pthread_mutex_lock(&f->lock);
  /* Results wait while the daemon is away (at most RESULTS_KEPT). */
  result_item_t *list = NULL;
  if (f->welcomed || f->stopping) {
    list = f->results;
    f->results = NULL;
    f->results_tail = &f->results;
  } else {
    unsigned n = 0;
    for (result_item_t *r = f->results; r; r = r->next) n++;
    while (n-- > RESULTS_KEPT) {
      result_item_t *r = f->results;
      f->results = r->next;
      if (!f->results) f->results_tail = &f->results;
      free(r->frame.base);
      free(r);
    }
  }
  int busy = f->packing > 0, queued = 0;
  for (int i = 0; i < f->ndev; i++) {
    busy |= f->devs[i].busy;
    queued |= f->devs[i].queue != NULL;
  }
  pthread_mutex_unlock(&f->lock);
  while (list) {
    result_item_t *r = list;
    list = r->next;
    send_frame(f, r->frame);
    free(r);
  }
  /* Stopping: once every device has handed in its work, say goodbye. */
  if (f->stopping && !busy) {
    if (f->connected) {
      ibpt_buf_t frame;
      if (ibpt_msg_text_encode(IBPT_MSG_BYE, "worker shutting down", &frame) == 0) send_frame(f, frame);
    }
    f->connected = 0;
    uv_timer_stop(&f->heartbeat);
    uv_timer_stop(&f->reconnect);
    conn_close(f);
    uv_close((uv_handle_t *)&f->heartbeat, NULL);
    uv_close((uv_handle_t *)&f->reconnect, NULL);
    uv_close((uv_handle_t *)&f->sigterm, NULL);
    uv_close((uv_handle_t *)&f->sigint, NULL);
    uv_close((uv_handle_t *)&f->wake, NULL);
    worker_http_close(f->http);
    f->http = NULL;
  }
  (void)queued;
}

static void on_signal(uv_signal_t *s, int signum) {
  farm_t *f = s->data;
  if (f->stopping) return;
  ibpt_log_line(IBPT_LOG_INFO, NULL,
                "ibpt-worker: signal %d: finishing the running assignments, then leaving\n",
                signum);
  begin_stop(f);
}

/* Stops the worker: running assignments finish and are handed in (see
 * flush_results), queued ones are dropped, then the loop ends. */
static void begin_stop(farm_t *f) {
  if (f->stopping) return;
  f->stopping = 1;
  /* Queued work is not started; the daemon hands it out again. */
  pthread_mutex_lock(&f->lock);
  for (int i = 0; i < f->ndev; i++)
    while (f->devs[i].queue) {
      job_item_t *it = f->devs[i].queue;
      f->devs[i].queue = it->next;
      free(it);
    }
  pthread_mutex_unlock(&f->lock);
  uv_async_send(&f->wake);
}

/* GET /metrics (Prometheus text) and GET /healthz of --metrics. */
static size_t farm_http_answer(void *user, int metrics, int *status, char *b, size_t cap) {
  farm_t *f = user;
  size_t n = 0;
#define OUT(...) n += (size_t)snprintf(b + n, n < cap ? cap - n : 0, __VA_ARGS__)
  pthread_mutex_lock(&f->lock);
  int usable = 0;
  for (int i = 0; i < f->ndev; i++) usable += !f->devs[i].failed;
  if (!metrics) {
    if (!f->welcomed) {
      *status = 503;
      OUT("not connected to the daemon%s\n", f->stopping ? " (stopping)" : "");
    } else if (!usable) {
      *status = 503;
      OUT("every device failed\n");
    } else {
      OUT("ok: worker %s, %d of %d device(s) usable\n", f->worker_id, usable, f->ndev);
    }
    pthread_mutex_unlock(&f->lock);
    return n;
  }
  double up = now_s() - f->started;
  OUT("# HELP ibpt_worker_build_info The worker's version.\n# TYPE ibpt_worker_build_info gauge\n"
      "ibpt_worker_build_info{version=\"%s\"} 1\n", IBPT_VERSION);
  OUT("# HELP ibpt_worker_connected 1 while the daemon has welcomed this worker.\n"
      "# TYPE ibpt_worker_connected gauge\nibpt_worker_connected %d\n", f->welcomed ? 1 : 0);
  OUT("# HELP ibpt_worker_welcomes_total Connections the daemon welcomed (1 + reconnects).\n"
      "# TYPE ibpt_worker_welcomes_total counter\nibpt_worker_welcomes_total %llu\n", (unsigned long long)f->welcomes);
  OUT("# HELP ibpt_worker_pt_maps_computed_total PT multiplier maps computed (once per scene and pt_boost, shared "
      "by the devices).\n# TYPE ibpt_worker_pt_maps_computed_total counter\nibpt_worker_pt_maps_computed_total %llu\n",
      (unsigned long long)f->maps_computed);
  int scenes = 0, maps = 0;
  for (int i = 0; i < SCENE_CACHE; i++) {
    scenes += f->scenes[i].blob != NULL;
    for (int k = 0; k < SCENE_MAPS; k++) maps += f->scenes[i].maps[k].map != NULL;
  }
  OUT("# HELP ibpt_worker_scenes_cached Scenes held in memory (at most %d).\n# TYPE ibpt_worker_scenes_cached gauge\n"
      "ibpt_worker_scenes_cached %d\n", SCENE_CACHE, scenes);
  OUT("# HELP ibpt_worker_pt_maps_cached PT multiplier maps held in memory.\n# TYPE ibpt_worker_pt_maps_cached gauge\n"
      "ibpt_worker_pt_maps_cached %d\n", maps);
  OUT("# HELP ibpt_worker_scenes_released_total Scenes freed once the daemon said their jobs ended.\n"
      "# TYPE ibpt_worker_scenes_released_total counter\nibpt_worker_scenes_released_total %llu\n",
      (unsigned long long)f->scenes_released);
  OUT("# HELP ibpt_worker_pt_map_seconds_total Host seconds spent computing PT multiplier maps.\n"
      "# TYPE ibpt_worker_pt_map_seconds_total counter\nibpt_worker_pt_map_seconds_total %.6f\n", f->map_seconds);
  OUT("# HELP ibpt_worker_uptime_seconds Seconds since the worker started.\n"
      "# TYPE ibpt_worker_uptime_seconds gauge\nibpt_worker_uptime_seconds %.3f\n", up);
  int busy = 0, failed = 0;
  for (int i = 0; i < f->ndev; i++) {
    failed += f->devs[i].failed;
    busy += !f->devs[i].failed && f->devs[i].busy;
  }
  OUT("# HELP ibpt_worker_devices Devices by state.\n# TYPE ibpt_worker_devices gauge\n"
      "ibpt_worker_devices{state=\"busy\"} %d\nibpt_worker_devices{state=\"idle\"} %d\n"
      "ibpt_worker_devices{state=\"failed\"} %d\n", busy, f->ndev - busy - failed, failed);
  static const struct {
    const char *name, *help, *type;
  } series[] = {
      {"ibpt_worker_assignments_total", "Assignments rendered, by OpenCL device index.", "counter"},
      {"ibpt_worker_samples_total", "Path samples rendered (samples per pixel times pixels), by device.", "counter"},
      {"ibpt_worker_rays_total", "Rays traced, by device.", "counter"},
      {"ibpt_worker_device_failures_total", "Assignments that failed on the device.", "counter"},
      {"ibpt_worker_device_busy_seconds_total", "Seconds the device spent rendering.", "counter"},
      {"ibpt_worker_device_busy_ratio", "Busy seconds over the worker's uptime.", "gauge"},
  };
  for (size_t k = 0; k < sizeof(series) / sizeof(series[0]); k++) {
    OUT("# HELP %s %s\n# TYPE %s %s\n", series[k].name, series[k].help, series[k].name, series[k].type);
    for (int i = 0; i < f->ndev; i++) {
      const dev_slot_t *s = &f->devs[i];
      OUT("%s{device=\"%d\"} ", series[k].name, s->index);
      if (k == 0) OUT("%llu\n", (unsigned long long)s->done);
      else if (k == 1) OUT("%llu\n", (unsigned long long)s->samples);
      else if (k == 2) OUT("%llu\n", (unsigned long long)s->rays);
      else if (k == 3) OUT("%llu\n", (unsigned long long)s->failures_total);
      else if (k == 4) OUT("%.6f\n", s->busy_seconds);
      else OUT("%.6f\n", up > 0 ? s->busy_seconds / up : 0.0);
    }
  }
  pthread_mutex_unlock(&f->lock);
#undef OUT
  return n;
}

int farm_worker_run(const farm_options_t *opt, ibpt_device_t **devs, const int *indices, int ndev) {
  static farm_t f;
  memset(&f, 0, sizeof(f));
  f.opt = opt;
  f.loop = uv_default_loop();
  f.backoff_ms = BACKOFF_MIN_MS;
  ibpt_wire_limits_default(&f.limits);
  pthread_mutex_init(&f.lock, NULL);
  pthread_cond_init(&f.cond, NULL);
  f.results_tail = &f.results;
  f.packs_tail = &f.packs;
  f.ndev = ndev;
  uv_timer_init(f.loop, &f.heartbeat);
  uv_timer_init(f.loop, &f.reconnect);
  f.heartbeat.data = f.reconnect.data = &f;
  uv_async_init(f.loop, &f.wake, on_wake);
  f.wake.data = &f;
  uv_signal_init(f.loop, &f.sigterm);
  uv_signal_init(f.loop, &f.sigint);
  f.sigterm.data = f.sigint.data = &f;
  uv_signal_start(&f.sigterm, on_signal, SIGTERM);
  uv_signal_start(&f.sigint, on_signal, SIGINT);
  if (opt->tls_ca) {
    ibpt_diag_t diag = {{0}};
    f.tls_ctx = ibpt_tls_client_context(opt->tls_ca, &diag);
    if (!f.tls_ctx) {
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: --tls-ca: %s\n", diag.msg);
      return 2;
    }
  }
  f.started = now_s();
  if (opt->metrics) {
    ibpt_diag_t diag = {{0}};
    if (worker_http_start(f.loop, opt->metrics, farm_http_answer, &f, &f.http, &diag) != 0) {
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-worker: %s\n", diag.msg);
      return 2;
    }
    ibpt_log_info("ibpt-worker: metrics on http://%s/metrics, health on /healthz", worker_http_address(f.http));
  }
  pthread_create(&f.packer, NULL, packer_main, &f);
  for (int i = 0; i < ndev; i++) {
    f.devs[i].f = &f;
    f.devs[i].index = indices[i];
    f.devs[i].dev = devs[i];
    pthread_create(&f.devs[i].thread, NULL, device_main, &f.devs[i]);
  }
  try_connect(&f);
  uv_run(f.loop, UV_RUN_DEFAULT);
  pthread_mutex_lock(&f.lock);
  f.quit = 1;
  pthread_cond_broadcast(&f.cond);
  pthread_mutex_unlock(&f.lock);
  for (int i = 0; i < ndev; i++) pthread_join(f.devs[i].thread, NULL);
  pthread_join(f.packer, NULL);
  while (f.results) {
    result_item_t *r = f.results;
    f.results = r->next;
    free(r->frame.base);
    free(r);
  }
  for (int i = 0; i < SCENE_CACHE; i++) {
    free(f.scenes[i].blob);
    scene_maps_free(&f.scenes[i]);
  }
  if (f.tls_ctx) ibpt_tls_context_free(f.tls_ctx);
  uv_loop_close(f.loop);
  pthread_mutex_destroy(&f.lock);
  pthread_cond_destroy(&f.cond);
  return f.exit_code;
}
