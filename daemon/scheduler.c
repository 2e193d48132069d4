/*
 * The scheduler: hands each device with room in its queue an assignment of
 * consecutive global sample indices of one technique of the most urgent
 * job (priority, then age). Each device keeps a role (PT or LT) per job
 * while the job's PT:LT counts stay at its ratio; a device switches role
 * when the technique it renders runs ahead. Assignments are sized to
 * DAEMON_ASSIGN_SECONDS on the device that takes them, from its measured
 * speed on that job.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt_types.h"
#include "internal.h"

assignment_t *assignment_find(daemon_t *d, uint64_t id) {
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->id == id) return a;
  return NULL;
}

void assignment_remove(daemon_t *d, assignment_t *a) {
  assignment_t **it = &d->assignments;
  while (*it && *it != a) it = &(*it)->next;
  if (!*it) return;
  *it = a->next;
  if (a->job && a->job->inflight) a->job->inflight--;
  if (a->worker && a->device < a->worker->num_devices && a->worker->devices[a->device].inflight)
    a->worker->devices[a->device].inflight--;
  free(a);
}

static int job_wants_work(daemon_t *d, job_t *j) {
  if (j->state != JOB_QUEUED && j->state != JOB_RUNNING) return 0;
  if (j->time_limit > 0 && j->started_ms && job_elapsed(d, j) >= j->time_limit) return 0;
  for (int t = 0; t < 2; t++)
    if (j->ratio[t] && (j->holes[t] || j->next_sample[t] < j->spp_target[t])) return 1;
  return 0;
}

/* The most urgent job that still has samples to hand out and that this
 * worker has not failed too often. */
static job_t *pick_job(daemon_t *d, const worker_t *w) {
  job_t *best = NULL;
  for (job_t *j = d->jobs; j; j = j->next) {
    if (!job_wants_work(d, j)) continue;
    if (worker_failures(w, j->id) >= DAEMON_MAX_FAILURES_PER_JOB) continue;
    if (!best || j->priority > best->priority) best = j; /* list is in age order */
  }
  return best;
}

/* Issued fraction of a technique against its share of the ratio. */
static double progress(const job_t *j, int t) {
  return (double)j->next_sample[t] / (double)j->ratio[t];
}

static int tech_available(const job_t *j, int t) {
  return j->ratio[t] && (j->holes[t] || j->next_sample[t] < j->spp_target[t]);
}

/* Paths per second of this device on this job and technique, measured
 * from its results; 0 when unknown (then one sample per pixel is issued). */
static double device_rate(const device_t *dv, const job_t *j, int t) {
  return dv->rate_job == j->id ? dv->rate[t] : 0;
}

static void issue(daemon_t *d, worker_t *w, uint32_t di, job_t *j) {
  device_t *dv = &w->devices[di];
  /* Role: keep it while its technique is not ahead of the other by more
   * than what this assignment adds; otherwise take the lagging one. */
  int t;
  if (!tech_available(j, 0))
    t = 1;
  else if (!tech_available(j, 1))
    t = 0;
  else {
    int lag = progress(j, 0) <= progress(j, 1) ? 0 : 1;
    t = (dv->job == j->id && dv->role >= 0) ? dv->role : lag;
    if (t != lag && progress(j, t) > progress(j, lag) + 1.0) t = lag;
  }
  /* Size: DAEMON_ASSIGN_SECONDS of work at the measured speed. */
  double rate = device_rate(dv, j, t);
  uint64_t pixels = (uint64_t)j->width * j->height;
  double want = rate > 0 ? rate * DAEMON_ASSIGN_SECONDS / (double)pixels : 1.0;
  /* Near the end, split what is left over all devices so that none idles
   * while another finishes a long last assignment. */
  uint64_t left_total = 0;
  for (range_t *r = j->holes[t]; r; r = r->next) left_total += r->count;
  if (j->spp_target[t] != UINT32_MAX) left_total += j->spp_target[t] - j->next_sample[t];
  double share = (double)left_total / (double)(d->active_devices ? d->active_devices : 1);
  if (j->spp_target[t] != UINT32_MAX && want > share) want = share;
  uint32_t count = want < 1 ? 1 : want > 65536 ? 65536 : (uint32_t)want;
  uint32_t begin;
  if (j->holes[t]) {
    range_t *r = j->holes[t];
    begin = r->begin;
    if (count >= r->count) {
      count = r->count;
      j->holes[t] = r->next;
      free(r);
    } else {
      r->begin += count;
      r->count -= count;
    }
  } else {
    uint32_t left = j->spp_target[t] - j->next_sample[t];
    if (count > left) count = left;
    if ((uint64_t)j->next_sample[t] + count > UINT32_MAX) return;
    begin = j->next_sample[t];
    j->next_sample[t] += count;
  }
  assignment_t *a = calloc(1, sizeof(*a));
  if (!a) {
    job_return_range(j, (uint32_t)t, begin, count);
    return;
  }
  a->id = ++d->next_assignment_id;
  a->job = j;
  a->worker = w;
  a->device = di;
  a->technique = (uint32_t)t;
  a->sample_begin = begin;
  a->sample_count = count;
  a->issued_ms = daemon_now_ms(d);
  a->next = d->assignments;
  d->assignments = a;
  j->inflight++;
  dv->inflight++;
  dv->job = j->id;
  dv->role = t;
  if (j->state == JOB_QUEUED) {
    j->state = JOB_RUNNING;
    j->started_ms = daemon_now_ms(d);
    j->recent_ms = j->started_ms;
    store_put_job(d, j);
  }

  /* The scene first, once per connection. */
  int sent = 0;
  for (int i = 0; i < 16; i++)
    if (!strcmp(w->scenes_sent[i], j->scene_hash)) sent = 1;
  ibpt_buf_t frame;
  if (!sent && ibpt_msg_scene_encode(j->scene_hash, j->blob, j->blob_len, &frame) == 0) {
    d->bytes_out += frame.len;
    worker_send(w, frame);
    snprintf(w->scenes_sent[w->scenes_sent_next], 65, "%s", j->scene_hash);
    w->scenes_sent_next = (w->scenes_sent_next + 1) % 16;
  }
  ibpt_msg_assign_t m;
  memset(&m, 0, sizeof(m));
  m.assignment = a->id;
  m.job = j->id;
  m.device = dv->index;
  m.technique = (uint32_t)t;
  snprintf(m.scene, sizeof(m.scene), "%s", j->scene_hash);
  m.sample_begin = begin;
  m.sample_count = count;
  m.seed = j->seed;
  m.width = j->width;
  m.height = j->height;
  m.max_depth = j->max_depth;
  m.rr_depth = j->rr_depth;
  m.n_pt = (float)j->ratio[0];
  m.n_lt = (float)j->ratio[1];
  if (ibpt_msg_assign_encode(&m, &frame) == 0) {
    d->bytes_out += frame.len;
    worker_send(w, frame);
  }
}

void scheduler_run(daemon_t *d) {
  if (d->shutting_down) return;
  d->active_devices = 0;
  for (worker_t *w = d->workers; w; w = w->next)
    if (w->hello_done && !w->closing)
      for (uint32_t i = 0; i < w->num_devices; i++) d->active_devices += w->devices[i].failed ? 0u : 1u;
  /* Round-robin over devices until nothing more can be handed out. */
  for (int pass = 0; pass < DAEMON_INFLIGHT_PER_DEVICE; pass++)
    for (worker_t *w = d->workers; w; w = w->next) {
      if (!w->hello_done || w->closing) continue;
      for (uint32_t i = 0; i < w->num_devices; i++) {
        device_t *dv = &w->devices[i];
        if (dv->failed || dv->inflight > (uint32_t)pass) continue;
        job_t *j = pick_job(d, w);
        if (!j) continue;
        issue(d, w, i, j);
      }
    }
}
