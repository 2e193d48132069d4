/*
 * Job images off the loop thread, bounded in concurrency and memory.
 *
 * A request (an HTTP download, or a job's final.exr) names a job, a format
 * and an exposure. Its key is the job, the job's merged sample counts, the
 * format and the exposure: a request whose key is in the cache is answered
 * at once with the cached bytes (reference-counted, never copied), one
 * whose key is being encoded waits for that encode, and any other waits in
 * a FIFO queue for one of DAEMON_MAX_ENCODES encode slots and for its
 * memory under the daemon's --memory-budget.
 *
 * Starting an encode, the loop copies the job's sums of the passes it runs
 * (one memcpy per pass: the loop's only per-pixel work, measured in the
 * log line of each encode); the pool thread normalises them (in place, so
 * that each pass's float layer lives in its own copy) and encodes into
 * memory (ibpt_exr_encode / ibpt_png_encode, no temporary file), and for a
 * final image writes the file.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ibpt/image.h"
#include "ibpt/log.h"
#include "ibpt/scene.h"
#include "internal.h"

typedef struct {
  uint64_t job;
  uint64_t spp[2];
  int png;
  float exposure;
} image_key_t;

struct image_blob {
  image_key_t key;
  unsigned refs;
  int cached;
  ibpt_buf_t data;
  uint64_t last_use;
  image_blob_t *next; /* in the cache */
};

typedef struct waiter {
  image_cb cb;
  void *arg;
  struct waiter *next;
} waiter_t;

/* A request waiting for an encode slot. */
typedef struct queued {
  uint64_t job;
  int png;
  float exposure;
  char path[600]; /* a final image's file; "" for a download */
  waiter_t *waiter; /* NULL for a final image nobody waits for */
  struct queued *next;
} queued_t;

typedef struct encode {
  uv_work_t alloc_work, work;
  size_t len; /* doubles per pass */
  int has[2];  /* the passes the job runs */
  size_t copied; /* doubles of the snapshot copied so far (both passes) */
  int restarts;
  double loop_max_ms; /* the longest turn of the copy */
  daemon_t *d;
  image_key_t key;
  uint64_t reserved; /* bytes counted against the budget while it runs */
  /* The snapshot: copies of the sums of the passes the job runs. */
  int width, height;
  double *sum[2];
  /* The job's sums are on disk (sums_on_disk): read from its checkpoint
   * in the pool, the key's counts from the file; `expect`, `dir` for it. */
  int from_disk;
  state_job_t expect;
  char dir[512];
  uint64_t disk_merged[2];
  uint32_t seed, max_depth, pt_boost;
  int has_camera;
  ibpt_exr_camera_t camera;
  int has_frame; /* a frame of an animation (frames.c) */
  int32_t frame;
  double seconds;
  char technique[8], name[128], job[32];
  char path[600];
  waiter_t *waiters;
  ibpt_buf_t out;
  int err;
  ibpt_diag_t diag;
  double loop_ms, pool_ms;
  struct encode *next;
} encode_t;

typedef struct {
  encode_t *running;
  unsigned num_running;
  queued_t *head, *tail;
  unsigned num_queued;
  image_blob_t *cache;
  unsigned num_cached;
  uint64_t reserved;   /* bytes of running encodes */
  uint64_t blob_bytes; /* bytes of live blobs, cached or being sent */
  uint64_t pinned;     /* bytes of live blobs that are not only cached */
  uint64_t use_clock;
  uint64_t encodes_total; /* encodes started, for /metrics */
} images_t;

static double now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static images_t *state(daemon_t *d) {
  if (!d->images) d->images = calloc(1, sizeof(images_t));
  return d->images;
}

static int passes(const job_t *j) { return (j->ratio[0] ? 1 : 0) + (j->ratio[1] ? 1 : 0); }

uint64_t image_cost(uint32_t width, uint32_t height, int num_passes, int png) {
  uint64_t px = (uint64_t)width * height;
  /* The copied sums, the main layer's floats, and the output at its cap. */
  return px * 24 * (uint64_t)num_passes + px * 12 + image_out_max(width, height, num_passes, png);
}

uint64_t image_out_max(uint32_t width, uint32_t height, int num_passes, int png) {
  uint64_t px = (uint64_t)width * height;
  /* EXR: float32 channels stored raw when ZIP does not help, an 8-byte
   * offset per 16-line chunk, and the header. PNG: 3 bytes a pixel and a
   * filter byte a row, plus zlib's worst case (0.1% and a little). */
  if (!png) return px * 12 * (uint64_t)(1 + num_passes) + (height / 16 + 1) * 8 + ((uint64_t)1 << 20);
  return (px * 3 + height) + (px * 3 + height) / 500 + ((uint64_t)1 << 20);
}

uint64_t job_memory_cost(uint32_t width, uint32_t height, uint64_t blob_len, int finished) {
  uint64_t px = (uint64_t)width * height;
  /* jobs.c keeps both techniques' sums in double. */
  uint64_t sums = px * 3 * 8 * 2;
  if (finished) return sums + blob_len;
  /* store.c's checkpoint buffer (the sums and the ranges), a result being
   * merged (its frame and its decoded floats), and the blob's zstd frame
   * for the workers (at most the blob's size). */
  return sums + (sums + ((uint64_t)1 << 20)) + px * 12 * 2 + blob_len * 2;
}

static int job_finished(const job_t *j) {
  return j->state == JOB_DONE || j->state == JOB_CANCELLED || j->state == JOB_FAILED;
}

uint64_t jobs_memory(daemon_t *d) {
  uint64_t n = 0;
  for (int held = 0; held < 2; held++) /* and the new jobs whose rows are being committed */
    for (job_t *j = held ? d->jobs_storing : d->jobs; j; j = j->next)
      n += !j->sum[0] && !j->sum[1] ? j->blob_len /* ended, its sums on disk or a zero film */
                                    : job_memory_cost(j->width, j->height, j->blob_len, job_finished(j));
  return n;
}

uint64_t images_memory(daemon_t *d) {
  images_t *s = state(d);
  return s ? s->reserved + s->blob_bytes : 0;
}

uint64_t images_pinned(daemon_t *d) {
  images_t *s = state(d);
  return s ? s->reserved + s->pinned : 0;
}

/* ---- blobs and the cache ---- */

static int key_eq(const image_key_t *a, const image_key_t *b) {
  return a->job == b->job && a->spp[0] == b->spp[0] && a->spp[1] == b->spp[1] && a->png == b->png &&
         (!a->png || a->exposure == b->exposure);
}

static void blob_ref(images_t *s, image_blob_t *b) {
  /* The first reference besides the cache's pins its bytes. */
  if (b->refs == (unsigned)b->cached) s->pinned += b->data.len;
  b->refs++;
}

void image_blob_release(daemon_t *d, image_blob_t *b) {
  images_t *s = state(d);
  if (!b) return;
  b->refs--;
  if (b->refs == (unsigned)b->cached) s->pinned -= b->data.len;
  if (b->refs == 0) {
    s->blob_bytes -= b->data.len;
    free(b->data.base);
    free(b);
  }
}

void image_blob_counts(const image_blob_t *b, uint64_t spp[2]) {
  spp[0] = b->key.spp[0];
  spp[1] = b->key.spp[1];
}

const ibpt_buf_t *image_blob_data(const image_blob_t *b) { return &b->data; }

static void cache_remove(images_t *s, image_blob_t **pp) {
  image_blob_t *b = *pp;
  *pp = b->next;
  s->num_cached--;
  /* Drops the cache's reference (not pinned: refs counted it as cached). */
  b->cached = 0;
  b->refs--;
  if (b->refs == 0) {
    s->blob_bytes -= b->data.len;
    free(b->data.base);
    free(b);
  }
}

/* Drops the least recently used blob that only the cache holds; 0 if none. */
static int cache_evict_one(images_t *s) {
  image_blob_t **victim = NULL;
  for (image_blob_t **pp = &s->cache; *pp; pp = &(*pp)->next)
    if ((*pp)->refs == 1 && (!victim || (*pp)->last_use < (*victim)->last_use)) victim = pp;
  if (!victim) return 0;
  cache_remove(s, victim);
  return 1;
}

static image_blob_t *cache_find(images_t *s, const image_key_t *k) {
  for (image_blob_t *b = s->cache; b; b = b->next)
    if (key_eq(&b->key, k)) {
      b->last_use = ++s->use_clock;
      return b;
    }
  return NULL;
}

void images_trim(daemon_t *d) {
  images_t *s = state(d);
  if (!s) return;
  while (jobs_memory(d) + s->reserved + s->blob_bytes > d->memory_budget && cache_evict_one(s)) {
  }
}

void images_forget_job(daemon_t *d, uint64_t job) {
  images_t *s = state(d);
  if (!s) return;
  for (image_blob_t **pp = &s->cache; *pp;)
    if ((*pp)->key.job == job) cache_remove(s, pp);
    else pp = &(*pp)->next;
}

/* ---- the encodes ---- */

static void encode_work(uv_work_t *w) {
  encode_t *e = w->data;
  double t0 = now_ms();
  size_t n = (size_t)e->width * e->height * 3;
  float *rgb = malloc(n * sizeof(float));
  if (!rgb) {
    e->err = ibpt_diag_set(&e->diag, IBPT_ENOMEM, "out of memory for the image");
    return;
  }
  double scale[2];
  for (int t = 0; t < 2; t++) scale[t] = e->key.spp[t] ? 1.0 / (double)e->key.spp[t] : 0;
  const double *a = e->sum[0], *b = e->sum[1];
  for (size_t i = 0; i < n; i++) rgb[i] = (float)((a ? a[i] * scale[0] : 0) + (b ? b[i] * scale[1] : 0));
  /* Each pass's floats in place over its doubles: float i is written over
   * bytes of doubles already read. */
  float *layer[2] = {NULL, NULL};
  for (int t = 0; t < 2; t++) {
    if (!e->sum[t]) continue;
    layer[t] = (float *)e->sum[t];
    for (size_t i = 0; i < n; i++) layer[t][i] = (float)(e->sum[t][i] * scale[t]);
  }
  int np = (e->sum[0] != NULL) + (e->sum[1] != NULL);
  size_t cap = (size_t)image_out_max((uint32_t)e->width, (uint32_t)e->height, np, e->key.png);
  if (e->key.png) {
    e->err = ibpt_png_encode(e->width, e->height, rgb, e->key.exposure, cap, &e->out, &e->diag);
  } else {
    /* The job's name is also the scene's: a submission names its job
     * after its scene unless it gives a name. */
    ibpt_render_exr_t exr = {
        .width = e->width,
        .height = e->height,
        .rgb = rgb,
        .pt = layer[0],
        .lt = layer[1],
        .spp_pt = e->key.spp[0],
        .spp_lt = e->key.spp[1],
        .technique = e->technique,
        .seed = e->seed,
        .max_depth = e->max_depth,
        .pt_boost = e->pt_boost,
        .scene = e->name,
        .job = e->job,
        .job_name = e->name,
        .render_seconds = e->seconds,
        .camera = e->has_camera ? &e->camera : NULL,
        .has_frame = e->has_frame,
        .frame = e->frame,
    };
    e->err = ibpt_render_exr_encode(&exr, cap, &e->out, &e->diag);
  }
  free(rgb);
  for (int t = 0; t < 2; t++) {
    free(e->sum[t]);
    e->sum[t] = NULL;
  }
  if (!e->err && e->path[0]) {
    char dir[600];
    snprintf(dir, sizeof(dir), "%s", e->path);
    char *slash = strrchr(dir, '/');
    if (slash) *slash = '\0';
    ibpt_mkdir_p(dir);
    /* Test hook IBPT_FAULT_FINAL_IMAGE=NAME:N: the first N final images
     * fail with errno NAME (store_fault_errno). */
    static atomic_int faults;
    int fault = store_fault_errno("IBPT_FAULT_FINAL_IMAGE", &faults);
    if (fault)
      e->err = ibpt_diag_set(&e->diag, fault, "cannot write %s: %s", e->path, ibpt_strerror(fault));
    else if (ibpt_file_write_atomic(e->path, e->out.base, e->out.len) != 0)
      e->err = ibpt_diag_errno(&e->diag, errno, "cannot write %s", e->path);
    if (e->err) { /* not written: the encoded file is not kept either (a full disk retries each tick) */
      free(e->out.base);
      e->out.base = NULL;
      e->out.len = 0;
    }
  }
  e->pool_ms = now_ms() - t0;
}

static void pump(daemon_t *d);

/* Takes `e` off the running list and gives its memory back. */
static void finish(images_t *s, encode_t *e) {
  s->reserved -= e->reserved;
  for (encode_t **pp = &s->running; *pp; pp = &(*pp)->next)
    if (*pp == e) {
      *pp = e->next;
      break;
    }
  s->num_running--;
}


static void answer(waiter_t *w, image_blob_t *b, int err, const char *msg) {
  w->cb(w->arg, b, err, msg);
  free(w);
}

/* The code answered for an encode's error: 503 out of memory, 507 a full disk, else 500. */
static int encode_status(int err) {
  /* A full disk or a read-only folder stays one: the final image is
   * written again (store_err_waits). */
  if (store_err_waits(err)) return err;
  int c = ibpt_err_class(err);
  return c == IBPT_ENOMEM ? c : IBPT_EIO;
}

static void encode_after(uv_work_t *w, int status) {
  encode_t *e = w->data;
  daemon_t *d = e->d;
  images_t *s = state(d);
  (void)status;
  finish(s, e);
  image_blob_t *b = NULL;
  if (!e->err) {
    b = calloc(1, sizeof(*b));
    if (!b) {
      free(e->out.base);
      e->err = ibpt_diag_set(&e->diag, IBPT_ENOMEM, "out of memory for the image");
    } else {
      b->key = e->key;
      b->data = e->out;
      s->blob_bytes += b->data.len;
      /* Held across the cache's eviction below (which drops only blobs
       * the cache alone holds) and across the answers: one may forget
       * the job (DELETE, a job_end that frees it), which drops the
       * cache's reference. Released after, a final image nobody asked
       * for is written, not kept. */
      blob_ref(s, b);
      if (!e->path[0] || e->waiters) {
        /* Cached (a final image only when someone wants it). */
        b->cached = 1;
        b->refs++;
        b->last_use = ++s->use_clock;
        b->next = s->cache;
        s->cache = b;
        s->num_cached++;
        while (s->num_cached > DAEMON_IMAGE_CACHE && cache_evict_one(s)) {
        }
      }
    }
  }
  /* Every encode is logged (its cost); only a failed one is an error. */
  ibpt_log_line(e->err ? IBPT_LOG_ERROR : IBPT_LOG_INFO, NULL,
                "image of job %s (%s, %llu+%llu spp): %s; %.1f ms on the loop (longest turn %.1f "
                "ms, %d restarts), "
                "%.0f ms in the pool, %zu bytes\n",
                e->job, e->key.png ? "png" : "exr", (unsigned long long)e->key.spp[0],
                (unsigned long long)e->key.spp[1],
                e->err       ? e->diag.msg
                : e->path[0] ? e->path
                             : "encoded",
                e->loop_ms, e->loop_max_ms, e->restarts, e->pool_ms, e->err ? 0 : b->data.len);
  for (waiter_t *x = e->waiters, *next; x; x = next) {
    next = x->next;
    if (b) {
      blob_ref(s, b);
      answer(x, b, 0, NULL);
    } else {
      answer(x, NULL, encode_status(e->err), e->diag.msg);
    }
  }
  image_blob_release(d, b);
  free(e);
  pump(d);
}

static void key_of(const job_t *j, int png, float exposure, image_key_t *k) {
  memset(k, 0, sizeof(*k));
  k->job = j->id;
  k->spp[0] = j->merged[0];
  k->spp[1] = j->merged[1];
  k->png = png;
  k->exposure = png ? exposure : 0;
}

static void fail_waiters(encode_t *e, int err, const char *msg) {
  for (waiter_t *x = e->waiters, *next; x; x = next) {
    next = x->next;
    answer(x, NULL, err, msg);
  }
  e->waiters = NULL;
}

/* In the pool: the snapshot's buffers, allocated and touched, so that the
 * loop's copy into them takes no page faults. */
static void alloc_work(uv_work_t *w) {
  encode_t *e = w->data;
  if (e->from_disk) {
    job_sums_t s;
    memset(&s, 0, sizeof(s));
    for (int t = 0; t < 2; t++) s.sum[t] = e->sum[t];
    e->err = store_read_sums(e->dir, &e->expect, 0, e->has[0] | e->has[1] << 1, &s, &e->diag);
    for (int t = 0; t < 2; t++) {
      e->sum[t] = s.sum[t];
      s.sum[t] = NULL;
      e->disk_merged[t] = s.merged[t];
    }
    job_sums_free(&s);
    return;
  }
  for (int t = 0; t < 2; t++) {
    if (!e->has[t]) continue;
    e->sum[t] = malloc(e->len * sizeof(double));
    if (e->sum[t]) memset(e->sum[t], 0, e->len * sizeof(double));
    else e->err = ibpt_diag_set(&e->diag, IBPT_ENOMEM, "out of memory for the image");
  }
}

/* Doubles the loop copies per turn (8 MiB, a few ms), so that a large
 * film's copy never holds the loop for long; between turns it serves
 * I/O and merges results. */
#define COPY_SLICE ((size_t)1 << 20)
/* Copies restarted because a result was merged in the middle; then the
 * rest is copied in one turn, which is consistent by construction. */
#define COPY_RESTARTS 2

static void drop(encode_t *e, int err, const char *msg) {
  daemon_t *d = e->d;
  fail_waiters(e, err, msg);
  free(e->sum[0]);
  free(e->sum[1]);
  finish(state(d), e);
  free(e);
  pump(d);
}

static void copy_turn(uv_work_t *w, int status);
static void copy_nothing(uv_work_t *w) { (void)w; }
static void alloc_after(uv_work_t *w, int status);

/*
 * On the loop: one turn of the copy of the sums (the loop's only
 * per-pixel work). The snapshot is consistent when the job's merged
 * counts are the same at its end as at its start (every merge adds
 * samples); otherwise it starts again. At shutdown, or after
 * COPY_RESTARTS, the rest is copied in one turn.
 */
static void copy_step(encode_t *e) {
  daemon_t *d = e->d;
  job_t *j = job_find(d, e->key.job);
  if (!j) {
    drop(e, IBPT_ENOTFOUND, "the job was forgotten before its image was made");
    return;
  }
  if ((e->has[0] && !j->sum[0]) || (e->has[1] && !j->sum[1])) {
    if (j->sums_on_disk) { /* freed to disk since the encode began: read from there */
      e->from_disk = 1;
      e->alloc_work.data = e;
      if (uv_queue_work(d->loop, &e->alloc_work, alloc_work, alloc_after) != 0)
        drop(e, IBPT_ELIMIT, "cannot queue the image");
      return;
    }
    e->copied = e->len * (size_t)(e->has[0] + e->has[1]); /* a zero film: the zeroed buffers */
  }
  if (j->merged[0] != e->key.spp[0] || j->merged[1] != e->key.spp[1]) {
    /* A result came in since the copy began. */
    e->key.spp[0] = j->merged[0];
    e->key.spp[1] = j->merged[1];
    e->copied = 0;
    e->restarts++;
  }
  int all = d->shutting_down || e->restarts > COPY_RESTARTS;
  double t0 = now_ms();
  size_t total = e->len * (size_t)(e->has[0] + e->has[1]);
  while (e->copied < total) {
    size_t t = e->has[0] && e->copied < e->len ? 0 : 1;
    size_t off = e->copied - (t == 1 && e->has[0] ? e->len : 0);
    size_t n = e->len - off;
    if (!all && n > COPY_SLICE) n = COPY_SLICE;
    memcpy(e->sum[t] + off, j->sum[t] + off, n * sizeof(double));
    e->copied += n;
    if (!all) break;
  }
  double ms = now_ms() - t0;
  e->loop_ms += ms;
  if (ms > e->loop_max_ms) e->loop_max_ms = ms;
  e->work.data = e;
  if (e->copied < total) {
    if (uv_queue_work(d->loop, &e->work, copy_nothing, copy_turn) != 0) drop(e, IBPT_ELIMIT, "cannot queue the image");
    return;
  }
  e->seconds = job_elapsed(d, j);
  if (uv_queue_work(d->loop, &e->work, encode_work, encode_after) != 0) drop(e, IBPT_ELIMIT, "cannot queue the image");
}

static void copy_turn(uv_work_t *w, int status) {
  (void)status;
  copy_step(w->data);
}

static void alloc_after(uv_work_t *w, int status) {
  encode_t *e = w->data;
  (void)status;
  if (e->err) {
    drop(e, IBPT_ELIMIT, e->diag.msg);
    return;
  }
  job_t *j = job_find(e->d, e->key.job);
  if (e->from_disk) {
    /* The image of what the checkpoint holds, with its counts. */
    e->key.spp[0] = e->disk_merged[0];
    e->key.spp[1] = e->disk_merged[1];
    if (j) e->seconds = job_elapsed(e->d, j);
    e->work.data = e;
    if (uv_queue_work(e->d->loop, &e->work, encode_work, encode_after) != 0) drop(e, IBPT_ELIMIT, "cannot queue the image");
    return;
  }
  if (j) {
    e->key.spp[0] = j->merged[0];
    e->key.spp[1] = j->merged[1];
  }
  copy_step(e);
}

/* Starts an encode of `j` for `q`; 0, IBPT_ENOMEM when out of memory, or
 * IBPT_ELIMIT when libuv cannot queue the work. */
static int start(daemon_t *d, job_t *j, queued_t *q, uint64_t cost) {
  images_t *s = state(d);
  encode_t *e = calloc(1, sizeof(*e));
  if (!e) return IBPT_ENOMEM;
  key_of(j, q->png, q->exposure, &e->key);
  e->d = d;
  e->width = (int)j->width;
  e->height = (int)j->height;
  e->len = (size_t)j->width * j->height * 3;
  for (int t = 0; t < 2; t++) e->has[t] = j->ratio[t] != 0;
  e->seed = j->seed;
  e->max_depth = j->max_depth;
  e->pt_boost = j->pt_boost;
  if (j->blob && j->blob_len >= sizeof(ibpt_scene_header_t)) {
    ibpt_scene_blob_exr_camera(j->blob, &e->camera);
    e->has_camera = 1;
  }
  snprintf(e->technique, sizeof(e->technique), "%s", ibpt_technique_name(j->technique));
  snprintf(e->name, sizeof(e->name), "%s", j->name);
  snprintf(e->job, sizeof(e->job), "%llu", (unsigned long long)j->id);
  e->has_frame = j->group != 0;
  e->frame = j->frame;
  snprintf(e->path, sizeof(e->path), "%s", q->path);
  e->from_disk = j->sums_on_disk;
  e->expect = (state_job_t){j->width, j->height, {j->ratio[0], j->ratio[1]}, {j->spp_target[0], j->spp_target[1]}};
  snprintf(e->dir, sizeof(e->dir), "%s", j->dir);
  e->waiters = q->waiter;
  e->reserved = cost;
  e->alloc_work.data = e;
  if (uv_queue_work(d->loop, &e->alloc_work, alloc_work, alloc_after) != 0) {
    free(e);
    return IBPT_ELIMIT;
  }
  s->reserved += cost;
  s->encodes_total++;
  e->next = s->running;
  s->running = e;
  s->num_running++;
  return 0;
}

/* Serves `q` from the cache or a running encode; 1 if it was. */
static int join_existing(images_t *s, const image_key_t *k, queued_t *q) {
  if (q->path[0]) return 0;
  image_blob_t *b = cache_find(s, k);
  if (b) {
    blob_ref(s, b);
    answer(q->waiter, b, 0, NULL);
    return 1;
  }
  for (encode_t *e = s->running; e; e = e->next)
    if (key_eq(&e->key, k)) {
      q->waiter->next = e->waiters;
      e->waiters = q->waiter;
      return 1;
    }
  return 0;
}

/* Starts what the slots and the budget allow, in order. */
static void pump(daemon_t *d) {
  images_t *s = state(d);
  while (s->head && s->num_running < DAEMON_MAX_ENCODES) {
    queued_t *q = s->head;
    job_t *j = job_find(d, q->job);
    image_key_t k;
    int done = 0;
    if (!j) {
      if (q->waiter) answer(q->waiter, NULL, IBPT_ENOTFOUND, "the job was forgotten before its image was made");
      done = 1;
    } else {
      key_of(j, q->png, q->exposure, &k);
      done = join_existing(s, &k, q);
    }
    if (!done) {
      int rc;
      uint64_t cost = image_cost(j->width, j->height, passes(j), q->png);
      /* Sums on disk: the checkpoint file is read whole beside the copies. */
      if (j->sums_on_disk) cost += state_ckpt_max_bytes(j->width, j->height);
      while (jobs_memory(d) + s->reserved + s->blob_bytes + cost > d->memory_budget && cache_evict_one(s)) {
      }
      if (jobs_memory(d) + s->reserved + s->blob_bytes + cost > d->memory_budget) {
        if (s->num_running > 0) return; /* wait for memory */
        char msg[300];
        snprintf(msg, sizeof(msg),
                 "memory: the image needs %llu bytes, more than --memory-budget %llu leaves next to the jobs",
                 (unsigned long long)cost, (unsigned long long)d->memory_budget);
        if (q->waiter) answer(q->waiter, NULL, IBPT_ELIMIT, msg);
        else
          ibpt_log_line(IBPT_LOG_WARN, NULL, "image %s of job %llu not written: %s\n", q->path,
                        (unsigned long long)q->job, msg);
      } else if ((rc = start(d, j, q, cost)) != 0) {
        if (q->waiter)
          answer(q->waiter, NULL, rc, rc == IBPT_ENOMEM ? "out of memory for the image" : "cannot queue the image");
      }
    }
    s->head = q->next;
    if (!s->head) s->tail = NULL;
    s->num_queued--;
    free(q);
  }
}

/* Queues an image of `j` for `w` (a response) or into `path` (a file, which
 * the queue's cap does not refuse); 0, IBPT_ENOMEM when out of memory, or
 * IBPT_ELIMIT when DAEMON_MAX_IMAGE_QUEUE responses wait already. */
static int enqueue(daemon_t *d, job_t *j, int png, float exposure, const char *path, waiter_t *w) {
  images_t *s = state(d);
  if (!s) return IBPT_ENOMEM;
  if (!path && s->num_queued >= DAEMON_MAX_IMAGE_QUEUE) return IBPT_ELIMIT;
  queued_t *q = calloc(1, sizeof(*q));
  if (!q) return IBPT_ENOMEM;
  q->job = j->id;
  q->png = png;
  q->exposure = exposure;
  snprintf(q->path, sizeof(q->path), "%s", path ? path : "");
  q->waiter = w;
  if (s->tail) s->tail->next = q;
  else s->head = q;
  s->tail = q;
  s->num_queued++;
  pump(d);
  return 0;
}

void image_request(daemon_t *d, job_t *j, int png, float exposure, image_cb cb, void *arg) {
  images_t *s = state(d);
  waiter_t *w = s ? calloc(1, sizeof(*w)) : NULL;
  if (!w) {
    cb(arg, NULL, IBPT_ENOMEM, "out of memory for the image");
    return;
  }
  w->cb = cb;
  w->arg = arg;
  image_key_t k;
  key_of(j, png, exposure, &k);
  queued_t probe = {0};
  probe.waiter = w;
  if (join_existing(s, &k, &probe)) return;
  int rc = enqueue(d, j, png, exposure, NULL, w);
  if (rc == IBPT_ENOMEM) {
    answer(w, NULL, rc, "out of memory for the image request");
  } else if (rc != 0) {
    char msg[200];
    snprintf(msg, sizeof(msg), "busy: %u image requests are waiting already; try again shortly",
             DAEMON_MAX_IMAGE_QUEUE);
    answer(w, NULL, rc, msg);
  }
}

void job_write_final(daemon_t *d, job_t *j, image_cb cb, void *arg) {
  char path[600];
  snprintf(path, sizeof(path), "%s/state/final.exr", j->dir);
  waiter_t *w = NULL;
  if (cb && !(w = calloc(1, sizeof(*w)))) {
    cb(arg, NULL, IBPT_ENOMEM, "out of memory for the final image");
    return;
  }
  if (w) {
    w->cb = cb;
    w->arg = arg;
  }
  int rc = enqueue(d, j, 0, 0, path, w);
  if (rc != 0) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "cannot queue %s: %s\n", path, ibpt_strerror(rc));
    if (w) answer(w, NULL, rc, "cannot queue the final image");
  }
}

void images_stats(daemon_t *d, unsigned *running, unsigned *queued, unsigned *cached, uint64_t *total) {
  images_t *s = state(d);
  *total = s ? s->encodes_total : 0;
  *running = s ? s->num_running : 0;
  *queued = s ? s->num_queued : 0;
  *cached = s ? s->num_cached : 0;
}
