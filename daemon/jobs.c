/*
 * Jobs: their life cycle, the merge of results in double precision, and
 * their images. A job's sample indices are handed out per technique as
 * consecutive ranges; a range lost with a worker goes back to the job as a
 * hole and is handed out again, so the final counts are exact and no index
 * is merged twice.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ibpt/log.h"
#include "ibpt/scene.h"
#include "ibpt_types.h"
#include "internal.h"

uint64_t daemon_now_ms(daemon_t *d) { return uv_now(d->loop); }

double job_elapsed(daemon_t *d, const job_t *j) {
  if (!j->started_ms) return j->elapsed_before;
  uint64_t end = j->finished_ms ? j->finished_ms : daemon_now_ms(d);
  /* Paused time is not rendering time (nor counted toward a time limit). */
  uint64_t paused = j->paused_total_ms;
  if (j->paused_since_ms && end > j->paused_since_ms) paused += end - j->paused_since_ms;
  uint64_t ran = end > j->started_ms ? end - j->started_ms : 0;
  return j->elapsed_before + (double)(ran > paused ? ran - paused : 0) / 1000.0;
}

job_t *job_find(daemon_t *d, uint64_t id) {
  for (job_t *j = d->jobs; j; j = j->next)
    if (j->id == id) return j;
  return NULL;
}

const char *job_state_name(job_state_t s) {
  switch (s) {
  case JOB_QUEUED:
    return "queued";
  case JOB_PREPARING:
    return "preparing";
  case JOB_RUNNING:
    return "running";
  case JOB_DONE:
    return "done";
  case JOB_CANCELLED:
    return "cancelled";
  case JOB_FAILED:
    return "failed";
  case JOB_FINISHING:
    return "finishing";
  }
  return "unknown";
}

void shared_frame_unref(shared_frame_t *f) {
  if (!f || --f->refs > 0) return;
  free(f->data);
  free(f);
}

typedef struct {
  uv_work_t req;
  daemon_t *d;
  uint64_t job;
  const void *blob; /* the job's: it is not freed while scene_preparing */
  void *owned;      /* the blob, handed over by job_forget() meanwhile */
  size_t blob_len;
  char hash[IBPT_SHA256_HEX_LEN];
  ibpt_buf_t frame;
  int err;
} scene_work_t;

static void scene_work(uv_work_t *req) {
  scene_work_t *w = req->data;
  w->err = ibpt_msg_scene_encode(w->hash, w->blob, w->blob_len, &w->frame);
}

static void scene_after(uv_work_t *req, int status) {
  scene_work_t *w = req->data;
  job_t *j = w->owned ? NULL : job_find(w->d, w->job); /* owned: that job is gone */
  free(w->owned);
  shared_frame_t *f = !w->err && status == 0 && j ? calloc(1, sizeof(*f)) : NULL;
  if (j) {
    j->scene_preparing = 0;
    j->scene_work = NULL;
  }
  if (f && j) {
    f->refs = 1;
    f->len = w->frame.len;
    f->data = w->frame.base;
    j->scene_frame = f;
    w->d->dirty = 1;
  } else {
    free(w->frame.base);
    free(f);
    /* Out of memory: the scheduler tries again at its next tick. */
  }
  free(w);
}

void job_scene_prepare(daemon_t *d, job_t *j) {
  if (j->scene_frame || j->scene_preparing) return;
  scene_work_t *w = calloc(1, sizeof(*w));
  if (!w) return; /* out of memory: tried again at the next scheduling */
  w->req.data = w;
  w->d = d;
  w->job = j->id;
  w->blob = j->blob;
  w->blob_len = j->blob_len;
  memcpy(w->hash, j->scene_hash, sizeof(w->hash));
  j->scene_preparing = 1;
  j->scene_work = w;
  if (uv_queue_work(d->loop, &w->req, scene_work, scene_after) != 0) {
    j->scene_preparing = 0;
    j->scene_work = NULL;
    free(w);
  }
}

job_t *job_create(daemon_t *d, uint64_t id, const char *name, void *blob, size_t blob_len, int technique,
                  const uint32_t ratio[2], int32_t priority, uint32_t spp, double time_limit,
                  uint32_t seed, ibpt_diag_t *diag) {
  char hash[IBPT_SHA256_HEX_LEN];
  ibpt_sha256_hex(blob, blob_len, hash);
  return job_create_hashed(d, hash, id, name, blob, blob_len, technique, ratio, priority, spp, time_limit, seed,
                           diag);
}

/* The brightest light of the job's blob bounds what a result may hold
 * (workers.c); a textured emitter's peak is its emission times its
 * brightest texel. */
static void job_radiance_bound(job_t *j) {
  const ibpt_scene_header_t *h = j->blob;
  ibpt_scene_blob_view_t view;
  ibpt_scene_blob_view(j->blob, &view);
  j->max_radiance = 0;
  for (uint32_t i = 0; i < h->num_lights; i++) {
    for (int c = 0; c < 3; c++)
      if (view.lights[i].emission[c] > j->max_radiance) j->max_radiance = view.lights[i].emission[c];
    if (view.lights[i].peak > j->max_radiance) j->max_radiance = view.lights[i].peak;
  }
}

void job_set_scene(job_t *j, void *blob, size_t blob_len, const char *scene_hash) {
  free(j->blob);
  j->blob = blob;
  j->blob_len = blob_len;
  snprintf(j->scene_hash, sizeof(j->scene_hash), "%s", scene_hash);
  job_radiance_bound(j);
}

/* job_create_hashed's work; `h` is the blob's header, or with blob NULL
 * one from a stored scene being recompiled (job_create_recompiling). */
static job_t *job_new(daemon_t *d, const char *scene_hash, uint64_t id, const char *name,
                      const ibpt_scene_header_t *h, void *blob, size_t blob_len, int technique,
                      const uint32_t ratio[2], int32_t priority, uint32_t spp, double time_limit, uint32_t seed,
                      ibpt_diag_t *diag) {
  if (d->num_jobs >= d->max_jobs) {
    /* Forget the oldest finished job to make room, if there is one. */
    job_t **pp = NULL, **it;
    for (it = &d->jobs; *it && !pp; it = &(*it)->next)
      if (((*it)->state == JOB_DONE || (*it)->state == JOB_CANCELLED || (*it)->state == JOB_FAILED) &&
          !(*it)->scene_preparing)
        pp = it; /* the list is in age order: the oldest */
    if (!pp) {
      /* (a job whose scene frame is still being made is not forgotten) */
      free(blob);
      ibpt_diag_set(diag, IBPT_ELIMIT, "jobs: the daemon holds %u unfinished jobs, its cap (--max-jobs)",
                    d->max_jobs);
      return NULL;
    }
    job_forget(d, *pp);
  }
  job_t *j = calloc(1, sizeof(*j));
  size_t pixels = (size_t)h->camera.width * h->camera.height;
  if (j) {
    j->sum[0] = calloc(pixels * 3, sizeof(double));
    j->sum[1] = calloc(pixels * 3, sizeof(double));
  }
  if (!j || !j->sum[0] || !j->sum[1]) {
    if (j) {
      free(j->sum[0]);
      free(j->sum[1]);
    }
    free(j);
    free(blob);
    ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for the job's film");
    return NULL;
  }
  j->id = id;
  snprintf(j->name, sizeof(j->name), "%s", name && *name ? name : "job");
  j->state = JOB_QUEUED;
  j->technique = technique;
  j->ratio[0] = technique == 1 ? 0 : ratio[0];
  j->ratio[1] = technique == 0 ? 0 : ratio[1];
  uint32_t rmax = j->ratio[0] > j->ratio[1] ? j->ratio[0] : j->ratio[1];
  for (int t = 0; t < 2; t++)
    j->spp_target[t] =
        j->ratio[t] ? (spp ? (uint32_t)(((uint64_t)spp * j->ratio[t] + rmax - 1) / rmax) : UINT32_MAX)
                    : 0;
  j->priority = priority;
  j->width = h->camera.width;
  j->height = h->camera.height;
  j->max_depth = h->max_depth;
  j->rr_depth = h->rr_depth;
  j->pt_boost = 1; /* no map unless the submission (or the job's row) says so */
  j->fps = IBPT_FPS_DEFAULT; /* an animation's submission (or the job's row) says otherwise */
  j->seed = seed;
  j->time_limit = time_limit;
  j->blob = blob;
  j->blob_len = blob_len;
  if (blob) job_radiance_bound(j);
  else j->recompiling = 1;
  snprintf(j->scene_hash, sizeof(j->scene_hash), "%s", scene_hash);
  j->created_ms = daemon_now_ms(d);
  time_t now = time(NULL);
  struct tm tm;
  gmtime_r(&now, &tm);
  strftime(j->created_iso, sizeof(j->created_iso), "%Y-%m-%dT%H:%M:%SZ", &tm);
  snprintf(j->dir, sizeof(j->dir), "%s/jobs/%llu", d->data_dir, (unsigned long long)j->id);
  /* Append: the list stays in age order. */
  job_t **it = &d->jobs;
  while (*it) it = &(*it)->next;
  *it = j;
  d->num_jobs++;
  return j;
}

job_t *job_create_hashed(daemon_t *d, const char *scene_hash, uint64_t id, const char *name, void *blob,
                         size_t blob_len, int technique, const uint32_t ratio[2], int32_t priority, uint32_t spp,
                         double time_limit, uint32_t seed, ibpt_diag_t *diag) {
  return job_new(d, scene_hash, id, name, blob, blob, blob_len, technique, ratio, priority, spp, time_limit, seed,
                 diag);
}

job_t *job_create_recompiling(daemon_t *d, const char *scene_hash, uint64_t id, const char *name,
                              const void *header, int technique, const uint32_t ratio[2], int32_t priority,
                              double time_limit, uint32_t seed, ibpt_diag_t *diag) {
  return job_new(d, scene_hash, id, name, header, NULL, 0, technique, ratio, priority, 0, time_limit, seed, diag);
}

static void free_holes(job_t *j) {
  for (int t = 0; t < 2; t++)
    while (j->holes[t]) {
      range_t *r = j->holes[t];
      j->holes[t] = r->next;
      free(r);
    }
}

/* Unlinks `j` from `*list`; 1 when it was there. */
static int job_unlink(job_t **list, job_t *j) {
  for (job_t **pp = list; *pp; pp = &(*pp)->next)
    if (*pp == j) {
      *pp = j->next;
      j->next = NULL;
      return 1;
    }
  return 0;
}

void job_hold(daemon_t *d, job_t *j) {
  if (!job_unlink(&d->jobs, j)) return;
  j->next = d->jobs_storing;
  d->jobs_storing = j;
}

void job_publish(daemon_t *d, job_t *j) {
  if (!job_unlink(&d->jobs_storing, j)) return;
  job_t **it = &d->jobs; /* appended: the list stays in age order */
  while (*it) it = &(*it)->next;
  *it = j;
}

void job_forget(daemon_t *d, job_t *j) {
  if (job_unlink(&d->jobs, j) || job_unlink(&d->jobs_storing, j)) d->num_jobs--;
  images_forget_job(d, j->id);
  store_forget_job(d, j); /* its row, then its folder */
  free_holes(j);
  if (j->scene_preparing && j->scene_work) ((scene_work_t *)j->scene_work)->owned = j->blob;
  else free(j->blob);
  shared_frame_unref(j->scene_frame);
  free(j->sum[0]);
  free(j->sum[1]);
  free(j->auto_q_tile[0]);
  free(j->auto_q_tile[1]);
  jobinfo_free(j);
  free(j);
}

/* A job ended: when no open job uses its scene any more, the workers that
 * hold it are told (CANCEL's ended_scene), so that they free the scene and
 * its PT maps once nothing renders it, and it leaves their connections'
 * record of scenes sent (a later job of it, or a continue, sends it again). */
static void job_scene_release(daemon_t *d, const job_t *j) {
  if (!j->scene_hash[0]) return;
  for (const job_t *o = d->jobs; o; o = o->next)
    if (o != j && (o->state == JOB_QUEUED || o->state == JOB_RUNNING || o->state == JOB_PREPARING) &&
        !strcmp(o->scene_hash, j->scene_hash))
      return;
  for (worker_t *w = d->workers; w; w = w->next) {
    if (w->closing || !w->hello_done) continue;
    int held = 0;
    for (int i = 0; i < 16; i++)
      if (!strcmp(w->scenes_sent[i], j->scene_hash)) {
        w->scenes_sent[i][0] = '\0';
        held = 1;
      }
    ibpt_buf_t frame;
    if (held && ibpt_msg_cancel_encode_ex(j->id, 0, j->scene_hash, &frame) == 0) worker_send(w, frame);
  }
}

/* Ends a job: drops its assignments (workers are told to cancel); their
 * ranges join the holes, which the final checkpoint keeps, so that a
 * continue renders exactly the indices never merged. The state shows once
 * the final sums and image are durable. */
static void job_end(daemon_t *d, job_t *j, job_state_t state) {
  j->finished_ms = daemon_now_ms(d);
  for (assignment_t *a = d->assignments, *next; a; a = next) {
    next = a->next;
    if (a->job != j) continue;
    ibpt_buf_t frame;
    if (a->worker && ibpt_msg_cancel_encode(j->id, a->id, &frame) == 0) worker_send(a->worker, frame);
    assignment_lose(d, a); /* the range once per group of twins; removes `a` only */
  }
  job_scene_release(d, j);
  ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id},
                "job %llu %s: %llu PT + %llu LT spp\n", (unsigned long long)j->id,
                job_state_name(state), (unsigned long long)j->merged[0],
                (unsigned long long)j->merged[1]);
  store_job_end(d, j, state);
}

const char *job_shown_state(const job_t *j) {
  if (j->recompiling && (j->state == JOB_QUEUED || j->state == JOB_RUNNING)) return "recompiling";
  if (j->paused && (j->state == JOB_QUEUED || j->state == JOB_RUNNING)) return "paused";
  return job_state_name(j->state);
}

/* One job's values after a change (jobs_change). */
typedef struct {
  uint64_t id;
  uint32_t gen; /* its number in j->pause_stored or j->priority_stored */
  int paused;
  uint64_t paused_since_ms, paused_total_ms;
  int32_t priority;
} job_undo_t;

typedef struct {
  job_change_t what;
  store_row_cb cb;
  void *arg;
  uint32_t n;
  job_undo_t u[];
} job_changes_t;

static void pause_apply(daemon_t *d, job_t *j, int paused) {
  if (j->paused == !!paused) return;
  j->paused = !!paused;
  uint64_t now = daemon_now_ms(d);
  if (paused && j->started_ms) {
    j->paused_since_ms = now;
    j->checkpointed_merged = UINT64_MAX; /* the next checkpoint keeps the elapsed time at the pause */
  } else if (!paused && j->paused_since_ms) {
    j->paused_total_ms += now - j->paused_since_ms;
    j->paused_since_ms = 0;
  }
}

/* The rows are committed or refused (callbacks come in queue order).
 * Committed: the values become the stored ones. Refused: a job whose
 * field no later change (still in flight) has touched gets the stored
 * values back, and its row is written again, since rows queued after the
 * refused one (a checkpoint's, an end's) carried the refused values. */
static void changes_committed(daemon_t *d, void *arg, int err, const char *why) {
  job_changes_t *c = arg;
  for (uint32_t k = 0; k < c->n; k++) {
    const job_undo_t *u = &c->u[k];
    job_t *j = job_find(d, u->id);
    if (!j) continue;
    job_stored_t *s = c->what == JOB_CHANGE_PRIORITY ? &j->priority_stored : &j->pause_stored;
    s->inflight--;
    if (!err) {
      s->paused = u->paused;
      s->since_ms = u->paused_since_ms;
      s->total_ms = u->paused_total_ms;
      s->priority = u->priority;
      continue;
    }
    if (s->gen != u->gen) continue;
    if (c->what == JOB_CHANGE_PRIORITY) {
      j->priority = s->priority;
    } else {
      j->paused = s->paused;
      j->paused_since_ms = s->since_ms;
      j->paused_total_ms = s->total_ms;
      j->checkpointed_merged = UINT64_MAX; /* a checkpoint meanwhile froze the elapsed time at the pause */
    }
    if (j->state == JOB_QUEUED || j->state == JOB_RUNNING) store_put_job(d, j);
    d->dirty = 1;
  }
  if (err)
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: job %llu%s: a %s could not be stored (undone): %s\n",
                  (unsigned long long)(c->n ? c->u[0].id : 0), c->n > 1 ? " and its group" : "",
                  c->what == JOB_CHANGE_PRIORITY ? "priority" : c->what == JOB_CHANGE_PAUSE ? "pause" : "resume", why);
  c->cb(d, c->arg, err, why);
  free(c);
}

int jobs_change(daemon_t *d, job_t *const *jobs, uint32_t n, job_change_t what, int32_t priority, store_row_cb cb,
                void *arg) {
  job_changes_t *c = calloc(1, sizeof(*c) + sizeof(job_undo_t) * (n ? n : 1));
  job_t **rows = calloc(n ? n : 1, sizeof(*rows));
  if (!c || !rows) {
    free(c);
    free(rows);
    return IBPT_ENOMEM;
  }
  c->what = what;
  c->cb = cb;
  c->arg = arg;
  for (uint32_t k = 0; k < n; k++) {
    job_t *j = jobs[k];
    if (j->state != JOB_QUEUED && j->state != JOB_RUNNING) continue;
    job_stored_t *s = what == JOB_CHANGE_PRIORITY ? &j->priority_stored : &j->pause_stored;
    if (s->inflight++ == 0) { /* the values now are the stored ones */
      s->paused = j->paused;
      s->since_ms = j->paused_since_ms;
      s->total_ms = j->paused_total_ms;
      s->priority = j->priority;
    }
    if (what == JOB_CHANGE_PRIORITY) {
      j->priority = priority;
    } else {
      pause_apply(d, j, what == JOB_CHANGE_PAUSE);
      ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id}, "job %llu %s\n", (unsigned long long)j->id,
                    what == JOB_CHANGE_PAUSE ? "paused" : "resumed");
    }
    c->u[c->n] = (job_undo_t){j->id, ++s->gen, j->paused, j->paused_since_ms, j->paused_total_ms, j->priority};
    rows[c->n++] = j;
  }
  uint32_t changed = c->n;
  if (!changed) {
    free(c);
    free(rows);
    return IBPT_ESTATE;
  }
  d->dirty = 1; /* a paused job takes no new assignment from now on, a resumed one takes them again */
  store_put_jobs_then(d, rows, changed, changes_committed, c);
  free(rows);
  return (int)changed;
}

int job_delete(daemon_t *d, job_t *j) {
  job_cancel(d, j);
  /* Its final files are being written: forgotten after (one waiting for
   * disk space with nothing in flight goes at once). */
  if (j->state == JOB_FINISHING && (j->checkpoint_pending || !j->final_nospc)) {
    j->delete_pending = 1;
    return 0;
  }
  ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id}, "job %llu deleted\n",
                (unsigned long long)j->id);
  job_forget(d, j);
  return 1;
}

static int job_ended(const job_t *j) {
  return j->state == JOB_DONE || j->state == JOB_CANCELLED || j->state == JOB_FAILED;
}

void jobs_retain(daemon_t *d) {
  if (!d->keep_finished && d->keep_for <= 0) return;
  uint64_t now = daemon_now_ms(d);
  uint32_t ended = 0;
  for (job_t *j = d->jobs; j; j = j->next) ended += job_ended(j) && strncmp(j->error, "quarantined: ", 13);
  /* The list is in age order: the oldest ended jobs go first. */
  for (job_t *j = d->jobs, *next; j; j = next) {
    next = j->next;
    /* (a continue under way is answered first) */
    if (!job_ended(j) || j->continuing || !strncmp(j->error, "quarantined: ", 13)) continue;
    int over = d->keep_finished && ended > d->keep_finished;
    int old = d->keep_for > 0 && (double)(now - j->finished_ms) / 1000.0 >= d->keep_for;
    if (!over && !old) continue;
    ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id}, "job %llu forgotten (%s)\n",
                  (unsigned long long)j->id, over ? "--keep-finished" : "--keep-for");
    job_forget(d, j);
    ended--;
  }
}

void job_cancel(daemon_t *d, job_t *j) {
  if (j->state != JOB_QUEUED && j->state != JOB_RUNNING && j->state != JOB_PREPARING) return;
  job_end(d, j, JOB_CANCELLED);
}

void job_fail(daemon_t *d, job_t *j, const char *why) {
  if (j->state != JOB_QUEUED && j->state != JOB_RUNNING && j->state != JOB_PREPARING) return;
  snprintf(j->error, sizeof(j->error), "%s", why);
  job_end(d, j, JOB_FAILED);
}

int job_merge(daemon_t *d, const ibpt_msg_result_t *m, const float *rgb) {
  assignment_t *a = assignment_find(d, m->assignment);
  job_t *j = job_find(d, m->job);
  if (!a || !j || a->job != j || a->technique != m->technique || a->sample_begin != m->sample_begin ||
      a->sample_count != m->sample_count || m->width != j->width || m->height != j->height) {
    d->duplicates_total++;
    if (j) j->duplicates++;
    return IBPT_EINVAL;
  }
  size_t n = (size_t)j->width * j->height * 3;
  double *sum = j->sum[m->technique];
  for (size_t i = 0; i < n; i++) sum[i] += rgb[i];
  store_ckpt_merged(j, (int)m->technique, rgb);
  j->rays += m->rays;
  j->device_seconds += m->seconds;
  j->results++;
  d->results_total++;
  uint64_t now = daemon_now_ms(d);
  j->recent_samples += (uint64_t)m->sample_count * j->width * j->height;
  if (now - j->recent_ms >= 2000) {
    double secs = (double)(now - j->recent_ms) / 1000.0;
    j->sps_recent = j->recent_ms ? (double)j->recent_samples / secs : 0;
    j->recent_ms = now;
    j->recent_samples = 0;
  }
  /* Twins of an overdue assignment still rendering the range: cancelled. */
  for (assignment_t *t = a->twinned ? d->assignments : NULL; t; t = t->next) {
    ibpt_buf_t frame;
    if (t != a && t->worker && t->job == j && t->technique == a->technique &&
        t->sample_begin == a->sample_begin && t->sample_count == a->sample_count &&
        ibpt_msg_cancel_encode(j->id, t->id, &frame) == 0)
      worker_send(t->worker, frame);
  }
  jobinfo_merged(d, j, a, m);
  assignment_done(d, a);
  job_check_finished(d, j);
  return 0;
}

void job_check_finished(daemon_t *d, job_t *j) {
  if (j->state != JOB_RUNNING && j->state != JOB_QUEUED) return;
  if (j->recompiling) return; /* checked again once its scene is back (recompile.c) */
  /* Done when every pass has its target; a pass without one (spp 0: a
   * time limit only) is never done by counts, whatever is in flight. */
  int done = 1;
  for (int t = 0; t < 2; t++)
    if (j->ratio[t] && (j->spp_target[t] == UINT32_MAX || j->merged[t] < j->spp_target[t])) done = 0;
  int timed_out = j->time_limit > 0 && j->started_ms && job_elapsed(d, j) >= j->time_limit;
  if (timed_out && j->inflight == 0) done = 1;
  if (done && j->inflight == 0) job_end(d, j, JOB_DONE);
}

void job_image(const job_t *j, float *rgb, float *pt, float *lt) {
  size_t n = (size_t)j->width * j->height * 3;
  double s0 = j->merged[0] ? 1.0 / (double)j->merged[0] : 0;
  double s1 = j->merged[1] ? 1.0 / (double)j->merged[1] : 0;
  for (size_t i = 0; i < n; i++) {
    /* (sums on disk or a zero film: NULL) */
    double a = j->sum[0] ? j->sum[0][i] * s0 : 0, b = j->sum[1] ? j->sum[1][i] * s1 : 0;
    if (rgb) rgb[i] = (float)(a + b);
    if (pt) pt[i] = (float)a;
    if (lt) lt[i] = (float)b;
  }
}
