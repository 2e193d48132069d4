/*
 * The scheduler: hands each device with room in its queue an assignment of
 * consecutive global sample indices of one technique of the most urgent
 * job (priority, then age). Each device keeps a role (PT or LT) per job
 * while the job's PT:LT counts stay at its ratio; a device switches role
 * when the technique it renders runs ahead. Assignments are sized to
 * DAEMON_ASSIGN_SECONDS on the device that takes them, from its measured
 * speed on that job; a job's tail is split over its share of the active
 * devices (those the jobs of the top priority share), no finer than
 * DAEMON_ASSIGN_MIN_SECONDS; a job with a time limit gets assignments
 * that end by it (plan_fit_time). The rules live in assignments.c (the model); this
 * file picks jobs and devices and sends what the model decided.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt_types.h"
#include "internal.h"

static int job_wants_work(daemon_t *d, job_t *j) {
  if (j->state != JOB_QUEUED && j->state != JOB_RUNNING) return 0;
  if (j->paused) return 0;
  if (j->time_limit > 0 && j->started_ms && job_elapsed(d, j) >= j->time_limit) return 0;
  if (!plan_available(d, j, 0) && !plan_available(d, j, 1)) return 0;
  return 1;
}

/* The most urgent job that still has samples to hand out and that this
 * worker has not failed too often. */
static job_t *pick_job(daemon_t *d, const worker_t *w) {
  job_t *best = NULL;
  for (job_t *j = d->jobs; j; j = j->next) {
    if (!job_wants_work(d, j)) continue;
    if (worker_failures(w, j->id) >= DAEMON_MAX_FAILURES_PER_JOB) continue;
    if (!worker_may_take(w, j)) continue; /* drained, disabled, or without the job's tags */
    if (!best || j->priority > best->priority) best = j; /* list is in age order */
  }
  /* Its scene is compressed in the pool first; the scheduler runs again
   * then. Nothing less urgent is handed out meanwhile: a job whose frame
   * happens to be ready first must not overtake a higher priority. */
  if (best && !best->scene_frame) {
    job_scene_prepare(d, best);
    return NULL;
  }
  return best;
}

/* Sends the scene (once per connection) and the ASSIGN of `a`. A send may
 * mark the worker for closing; nothing is freed before workers_reap(). */
static void send_assignment(daemon_t *d, worker_t *w, assignment_t *a) {
  job_t *j = a->job;
  device_t *dv = &w->devices[a->device];
  w->assignments_issued++;
  if (j->state == JOB_QUEUED) {
    j->state = JOB_RUNNING;
    j->started_ms = daemon_now_ms(d);
    j->recent_ms = j->started_ms;
    store_put_job(d, j);
  }
  int sent = 0;
  for (int i = 0; i < 16; i++)
    if (!strcmp(w->scenes_sent[i], j->scene_hash)) sent = 1;
  ibpt_buf_t frame;
  if (!sent) {
    d->bytes_out += j->scene_frame->len;
    worker_send_shared(w, j->scene_frame);
    snprintf(w->scenes_sent[w->scenes_sent_next], 65, "%s", j->scene_hash);
    w->scenes_sent_next = (w->scenes_sent_next + 1) % 16;
  }
  ibpt_msg_assign_t m;
  memset(&m, 0, sizeof(m));
  m.assignment = a->id;
  m.job = j->id;
  m.device = dv->index;
  m.technique = a->technique;
  snprintf(m.scene, sizeof(m.scene), "%s", j->scene_hash);
  m.sample_begin = a->sample_begin;
  m.sample_count = a->sample_count;
  m.seed = j->seed;
  m.width = j->width;
  m.height = j->height;
  m.max_depth = j->max_depth;
  m.rr_depth = j->rr_depth;
  m.n_pt = (float)j->ratio[0];
  m.n_lt = (float)j->ratio[1];
  m.pt_boost = j->pt_boost;
  if (ibpt_msg_assign_encode(&m, &frame) == 0) {
    d->bytes_out += frame.len;
    worker_send(w, frame);
  }
}

/* The devices a job may count on for its tail (plan_count): the active
 * ones shared by the jobs that want work at the highest priority, which
 * get them first. */
static uint32_t job_pool(daemon_t *d) {
  int32_t top = INT32_MIN;
  uint32_t n = 0;
  for (job_t *j = d->jobs; j; j = j->next) {
    if (!job_wants_work(d, j)) continue;
    if (!n || j->priority > top) {
      top = j->priority;
      n = 1;
    } else if (j->priority == top) {
      n++;
    }
  }
  return n ? (d->active_devices + n - 1) / n : d->active_devices;
}

void scheduler_run(daemon_t *d) {
  d->dirty = 0;
  if (d->shutting_down) return;
  uint64_t now = daemon_now_ms(d);
  d->active_devices = 0;
  for (worker_t *w = d->workers; w; w = w->next)
    if (w->hello_done && !w->closing)
      for (uint32_t i = 0; i < w->num_devices; i++) {
        device_t *dv = &w->devices[i];
        if (dv->failed && now >= dv->retry_ms) { /* its backoff is over: try it again */
          dv->failed = 0;
          snprintf(dv->state, sizeof(dv->state), "idle");
        }
        d->active_devices += dv->failed || w->admin != WORKER_ACTIVE ? 0u : 1u;
      }
  uint32_t pool = job_pool(d);
  /* Round-robin over devices until nothing more can be handed out. */
  for (int pass = 0; pass < DAEMON_INFLIGHT_PER_DEVICE; pass++)
    for (worker_t *w = d->workers; w; w = w->next) {
      if (!w->hello_done || w->closing) continue;
      for (uint32_t i = 0; i < w->num_devices; i++) {
        device_t *dv = &w->devices[i];
        if (dv->failed || dv->inflight > (uint32_t)pass) continue;
        job_t *j = pick_job(d, w);
        if (!j) continue;
        int t = plan_technique(d, j, dv);
        if (t < 0) continue;
        uint32_t count = plan_count(j, dv, t, pool);
        if (j->time_limit > 0) count = plan_fit_time(d, j, w, i, t, count, j->time_limit - job_elapsed(d, j), now);
        assignment_t *a = plan_issue(d, j, w, i, t, count, now);
        if (a) send_assignment(d, w, a);
      }
    }
}
