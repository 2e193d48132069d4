/*
 * Stored jobs whose scene.bin is of a blob version this build no longer
 * reads (5 and 6: version 7's leaf packets cannot be made in place) are
 * recompiled from their kept input/ after the daemon has started serving:
 * store_load creates such a job without a blob (`recompiling`: shown as
 * "recompiling", never scheduled or ended) and queues it here; the
 * recompile runs the import child of a submission (submit_recompile) in
 * the thread pool, sharing --import-jobs with submissions (which go
 * first), and seals the new blob into state/scene.recompiled there. Back
 * on the loop the job's row is committed with the new SHA-256, then the
 * file renamed over scene.bin (a crash in between leaves a pair the
 * loader accepts), and the job renders on exactly as it would have; a
 * scene that does not recompile, or not to the same scene, quarantines
 * the job with the reason.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "ibpt/log.h"
#include "ibpt/scene.h"
#include "internal.h"
#include "state_file.h"
#include "submit.h"

typedef struct recompile {
  uv_work_t req;
  daemon_t *d;
  uint64_t job;
  char dir[512];   /* the job's folder: state/scene.bin read, state/scene.recompiled written */
  char input[700]; /* its kept input (its own, or its animation's first frame's) */
  int is_frame;    /* a frame of an animation: compiled at `frame` */
  import_frames_t frame;
  import_limits_t lim;
  /* Out, from the pool. */
  ibpt_buf_t blob;
  uint32_t version;
  char hash[IBPT_SHA256_HEX_LEN], stored[IBPT_SHA256_HEX_LEN];
  int written; /* state/scene.recompiled holds the sealed blob */
  int err;
  ibpt_diag_t diag;
  struct recompile *next;
} recompile_t;

typedef struct {
  recompile_t *head, *tail; /* waiting for an import slot */
  recompile_t *deferred;    /* done, their job busy ending or continuing (recompile_tick) */
  uint32_t queued, running;
} recompiles_t;

static recompiles_t *queue_of(daemon_t *d) {
  if (!d->recompiles) d->recompiles = calloc(1, sizeof(recompiles_t));
  return d->recompiles;
}

int recompile_check(const void *header, int is_frame, int64_t frame, double fps, ibpt_diag_t *diag) {
  const ibpt_scene_header_t *h = header;
  if (h->camera.width < 1 || h->camera.width > IBPT_FILM_MAX || h->camera.height < 1 ||
      h->camera.height > IBPT_FILM_MAX)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "blob version %u is no longer read and its film %ux%u is not a film",
                         h->version, h->camera.width, h->camera.height);
  if (is_frame && (frame < -IBPT_FRAME_MAX || frame > IBPT_FRAME_MAX))
    return ibpt_diag_set(diag, IBPT_EFORMAT, "blob version %u is no longer read and frame %lld is not a frame",
                         h->version, (long long)frame);
  if (is_frame && !(fps > 0 && fps <= IBPT_FPS_MAX))
    return ibpt_diag_set(diag, IBPT_EFORMAT, "blob version %u is no longer read and fps %g is not in (0, %g]",
                         h->version, fps, IBPT_FPS_MAX);
  return 0;
}

static void scratch_path(const recompile_t *r, char *out, size_t cap) {
  snprintf(out, cap, "%s/state/scene.recompiled", r->dir);
}

static void recompile_free_one(recompile_t *r) {
  free(r->blob.base);
  free(r);
}

/* In the pool: the stored blob read again (not held while queued), the
 * import child, the check that it is the same scene, the sealed copy. */
static void recompile_work(uv_work_t *req) {
  recompile_t *r = req->data;
  char path[700];
  snprintf(path, sizeof(path), "%s/state/scene.bin", r->dir);
  ibpt_buf_t file = {0}, old = {0};
  ibpt_diag_t rd = {{0}};
  r->err = ibpt_file_read(path, (size_t)IBPT_SCENE_BLOB_MAX + STATE_HEADER_BYTES, &file, &r->diag);
  if (!r->err) r->err = state_scene_parse_old(file.base, file.len, &old, &r->version, r->stored, &r->diag);
  free(file.base);
  if (r->err) return;
  r->err = submit_recompile(r->input, old.base, old.len, r->is_frame ? &r->frame : NULL, &r->lim, &r->blob, &rd);
  free(old.base);
  if (r->err) {
    ibpt_diag_set(&r->diag, IBPT_EFORMAT, "blob version %u is no longer read and the job's input does not recompile: %s",
                  r->version, rd.msg);
    return;
  }
  /* A compiled scene can be hundreds of MiB: hashed and written here. */
  ibpt_sha256_hex(r->blob.base, r->blob.len, r->hash);
  ibpt_buf_t sealed = {0};
  int err = state_scene_encode(r->blob.base, r->blob.len, &sealed);
  scratch_path(r, path, sizeof(path));
  if (!err && ibpt_file_write_atomic(path, sealed.base, sealed.len) == 0) r->written = 1;
  free(sealed.base);
}

/* A recompiled scene's row on its way to the database; then its file. */
typedef struct {
  uint64_t job;
  char scratch[700], path[700];
} recompile_store_t;

/* The row with the recompiled scene's hash is committed (or refused): then
 * scene.bin is replaced (a stop between the two still loads: the next
 * start accepts the stored bytes under the new hash, see
 * recompile_verdict). */
static void recompile_stored(daemon_t *d, void *arg, int err, const char *why) {
  (void)d;
  recompile_store_t *st = arg;
  ibpt_log_fields_t lf = {.job = st->job};
  if (err) {
    unlink(st->scratch);
    ibpt_log_line(IBPT_LOG_ERROR, &lf, "ibpt-daemon: job %llu: cannot store its recompiled scene's row: %s\n",
                  (unsigned long long)st->job, why);
  } else if (state_file_commit(st->scratch, st->path) != 0) {
    unlink(st->scratch);
    ibpt_log_line(IBPT_LOG_ERROR, &lf, "ibpt-daemon: job %llu: cannot store its recompiled scene (%s)\n",
                  (unsigned long long)st->job, st->path);
  }
  free(st);
}

/* The recompile's outcome for its job, on the loop. Returns 0 when the
 * job is ending or continuing (tried again from recompile_tick), else 1
 * with `r` freed. */
static int recompile_verdict(daemon_t *d, recompile_t *r) {
  char scratch[700];
  scratch_path(r, scratch, sizeof(scratch));
  job_t *j = job_find(d, r->job);
  if (j && j->recompiling && !d->shutting_down && (j->state == JOB_FINISHING || j->continuing)) return 0;
  if (!j || !j->recompiling || d->shutting_down) {
    /* Forgotten meanwhile, or the daemon stopping (its child killed):
     * nothing changes; the next start recompiles again. */
    if (r->written) unlink(scratch);
    recompile_free_one(r);
    return 1;
  }
  ibpt_log_fields_t lf = {.job = j->id};
  /* The row names the stored bytes, or the recompiled ones once a start
   * before committed its row and stopped before scene.bin's rename. */
  if (!r->err && strcmp(j->scene_hash, r->hash) && strcmp(j->scene_hash, r->stored))
    r->err = ibpt_diag_set(&r->diag, IBPT_EFORMAT, "its SHA-256 %.16s... is not the job's %.16s...", r->hash,
                           j->scene_hash);
  if (r->err) {
    if (r->written) unlink(scratch);
    store_job_quarantine(d, j, "scene.bin", r->diag.msg); /* clears recompiling */
    recompile_free_one(r);
    d->dirty = 1;
    return 1;
  }
  job_set_scene(j, r->blob.base, r->blob.len, r->hash);
  r->blob.base = NULL;
  j->recompiling = 0;
  ibpt_log_line(IBPT_LOG_INFO, &lf, "ibpt-daemon: job %llu: scene blob version %u recompiled from its input as %u\n",
                (unsigned long long)j->id, r->version, IBPT_SCENE_VERSION);
  jobinfo_log(d, j, "recompiled", "scene blob version %u recompiled as %u", r->version, IBPT_SCENE_VERSION);
  /* The row first (committed in the pool with the other row writes: no
   * commit on the loop, which a pool transaction could keep waiting for
   * SQLite's busy timeout), then scene.bin, in the row's callback. A
   * failure is logged: the job renders on from memory, and the next start
   * recompiles again. */
  recompile_store_t *st = calloc(1, sizeof(*st));
  if (!st || !r->written) {
    free(st);
    if (r->written) unlink(scratch);
    ibpt_log_line(IBPT_LOG_ERROR, &lf, "ibpt-daemon: job %llu: cannot store its recompiled scene: %s\n",
                  (unsigned long long)j->id, r->written ? "out of memory" : "its scratch file was not written");
  } else {
    st->job = j->id;
    snprintf(st->scratch, sizeof(st->scratch), "%s", scratch);
    snprintf(st->path, sizeof(st->path), "%s/state/scene.bin", r->dir);
    store_put_job_then(d, j, recompile_stored, st);
  }
  recompile_free_one(r);
  d->dirty = 1;
  job_check_finished(d, j);
  return 1;
}

static void recompile_after(uv_work_t *req, int status) {
  recompile_t *r = req->data;
  daemon_t *d = r->d;
  recompiles_t *q = d->recompiles;
  q->running--;
  d->imports_running--;
  if (status != 0 && !r->err) r->err = ibpt_diag_set(&r->diag, IBPT_EIO, "the recompile was cancelled");
  if (!recompile_verdict(d, r)) {
    r->next = q->deferred;
    q->deferred = r;
  }
  imports_start(d); /* the slot it held: submissions first, then recompiles */
}

int recompile_queue(daemon_t *d, const job_t *j, const char *input, int is_frame, int32_t frame, double fps) {
  recompiles_t *q = queue_of(d);
  recompile_t *r = q ? calloc(1, sizeof(*r)) : NULL;
  if (!r) return IBPT_ENOMEM;
  r->req.data = r;
  r->d = d;
  r->job = j->id;
  snprintf(r->dir, sizeof(r->dir), "%s", j->dir);
  snprintf(r->input, sizeof(r->input), "%s", input);
  r->is_frame = is_frame;
  r->frame = (import_frames_t){frame, 1, fps};
  r->lim = d->import_limits; /* a submission's (http.c) */
  r->lim.max_bytes = d->max_upload;
  r->lim.max_files = DAEMON_MAX_BUNDLE_FILES;
  r->lim.max_answer = d->memory_budget;
  if (q->tail) q->tail->next = r;
  else q->head = r;
  q->tail = r;
  q->queued++;
  return 0;
}

void recompile_start(daemon_t *d) {
  recompiles_t *q = d->recompiles;
  /* Submissions waiting go first (a person waits for them); recompiles
   * leave one slot to submissions when there are two or more. */
  uint32_t cap = d->import_jobs > 1 ? d->import_jobs - 1 : 1;
  while (q && q->head && !d->shutting_down && !d->import_queued && d->imports_running < d->import_jobs &&
         q->running < cap) {
    recompile_t *r = q->head;
    q->head = r->next;
    if (!q->head) q->tail = NULL;
    q->queued--;
    r->next = NULL;
    if (!job_find(d, r->job)) { /* forgotten while it waited */
      recompile_free_one(r);
      continue;
    }
    if (uv_queue_work(d->loop, &r->req, recompile_work, recompile_after) != 0) {
      r->err = ibpt_diag_set(&r->diag, IBPT_EIO, "cannot queue the recompile");
      if (!recompile_verdict(d, r)) {
        r->next = q->deferred;
        q->deferred = r;
      }
      continue;
    }
    q->running++;
    d->imports_running++;
  }
}

void recompile_tick(daemon_t *d) {
  recompiles_t *q = d->recompiles;
  if (!q) return;
  for (recompile_t **pp = &q->deferred; *pp;) {
    recompile_t *r = *pp;
    recompile_t *next = r->next;
    if (recompile_verdict(d, r)) *pp = next;
    else pp = &r->next;
  }
  recompile_start(d);
}

void recompile_counts(daemon_t *d, uint32_t *queued, uint32_t *running) {
  const recompiles_t *q = d->recompiles;
  *queued = q ? q->queued : 0;
  *running = q ? q->running : 0;
}

void recompile_free(daemon_t *d) {
  recompiles_t *q = d->recompiles;
  if (!q) return;
  for (recompile_t *lists[2] = {q->head, q->deferred}, **l = lists; l < lists + 2; l++)
    while (*l) {
      recompile_t *r = *l;
      *l = r->next;
      recompile_free_one(r);
    }
  free(q);
  d->recompiles = NULL;
}
