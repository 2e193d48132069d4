/*
 * The model of a job's sample indices and of the assignments in flight:
 * which range a device gets next, which technique, how many samples, when
 * an assignment is overdue, and what goes back to a job when a device or a
 * worker is lost. No I/O and no clock: time comes in as `now` (ms), so that
 * tests/test_scheduler.c drives it without sockets.
 *
 * Invariant (checked by that test): every sample index of a technique is,
 * at any time, in exactly one of: never handed out (>= next_sample), a
 * hole, the range of a group of assignments in flight (an assignment and
 * its twins, which all cover the same range), or merged.
 */
#include <stdlib.h>
#include <string.h>

#include "internal.h"

assignment_t *assignment_find(daemon_t *d, uint64_t id) {
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->id == id && !a->pending) return a;
  return NULL;
}

/* The other assignments of the same job and range: the twins issued when
 * an assignment ran past its deadline (NULL when none). */
assignment_t *assignment_twin(daemon_t *d, const assignment_t *a) {
  for (assignment_t *x = d->assignments; x; x = x->next)
    if (x != a && x->job == a->job && x->technique == a->technique && x->sample_begin == a->sample_begin &&
        x->sample_count == a->sample_count)
      return x;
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

void job_return_range(job_t *j, uint32_t tech, uint32_t begin, uint32_t count) {
  if (j->state != JOB_QUEUED && j->state != JOB_RUNNING) return;
  range_t *r = malloc(sizeof(*r));
  if (!r) return; /* out of memory: those samples are lost, the count stays short */
  r->begin = begin;
  r->count = count;
  r->next = j->holes[tech];
  j->holes[tech] = r;
}

void assignment_lose(daemon_t *d, assignment_t *a) {
  if (!assignment_twin(d, a)) job_return_range(a->job, a->technique, a->sample_begin, a->sample_count);
  assignment_remove(d, a);
}

void assignments_release_worker(daemon_t *d, const worker_t *w) {
  for (assignment_t *a = d->assignments, *next; a; a = next) {
    next = a->next;
    if (a->worker != w) continue;
    assignment_lose(d, a); /* removes `a` only: `next` stays valid */
  }
}

void assignments_release_device(daemon_t *d, const worker_t *w, uint32_t slot) {
  for (assignment_t *a = d->assignments, *next; a; a = next) {
    next = a->next;
    if (a->worker != w || a->device != slot) continue;
    assignment_lose(d, a);
  }
}

void assignment_done(daemon_t *d, assignment_t *a) {
  job_t *j = a->job;
  j->merged[a->technique] += a->sample_count;
  for (assignment_t *t; (t = assignment_twin(d, a));) assignment_remove(d, t);
  assignment_remove(d, a);
}

/* Issued fraction of a technique against its share of the ratio. */
static double progress(const job_t *j, int t) { return (double)j->next_sample[t] / (double)j->ratio[t]; }

/* The twin waiting for a device on this job and technique, if any. */
static assignment_t *pending_twin(daemon_t *d, const job_t *j, int t, const worker_t *w) {
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->pending && a->job == j && a->technique == (uint32_t)t) {
      /* Not to the worker that holds the overdue one. */
      assignment_t *o = assignment_twin(d, a);
      if (!o || o->worker != w) return a;
    }
  return NULL;
}

int plan_available(daemon_t *d, const job_t *j, int t) {
  if (!j->ratio[t]) return 0;
  if (j->holes[t] || j->next_sample[t] < j->spp_target[t]) return 1;
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->pending && a->job == j && a->technique == (uint32_t)t) return 1;
  return 0;
}

int plan_technique(daemon_t *d, const job_t *j, const device_t *dv) {
  int a0 = plan_available(d, j, 0), a1 = plan_available(d, j, 1);
  if (!a0) return a1 ? 1 : -1;
  if (!a1) return 0;
  /* Keep the role while its technique is not ahead of the other by more
   * than one sample per pixel of the ratio; otherwise take the lagging one. */
  int lag = progress(j, 0) <= progress(j, 1) ? 0 : 1;
  int t = (dv->job == j->id && dv->role >= 0) ? dv->role : lag;
  if (t != lag && progress(j, t) > progress(j, lag) + 1.0) t = lag;
  return t;
}

/* Paths per second of this device on this job and technique, measured
 * from its results; 0 when unknown. */
static double device_rate(const device_t *dv, const job_t *j, int t) {
  return dv->rate_job == j->id ? dv->rate[t] : 0;
}

uint32_t plan_count(const job_t *j, const device_t *dv, int t, uint32_t active_devices) {
  double rate = device_rate(dv, j, t);
  uint64_t pixels = (uint64_t)j->width * j->height;
  double want = rate > 0 ? rate * DAEMON_ASSIGN_SECONDS / (double)pixels : 1.0;
  /* Near the end, split what is left over all devices so that none idles
   * while another finishes a long last assignment. */
  uint64_t left_total = 0;
  for (range_t *r = j->holes[t]; r; r = r->next) left_total += r->count;
  if (j->spp_target[t] != UINT32_MAX) left_total += j->spp_target[t] - j->next_sample[t];
  double share = (double)left_total / (double)(active_devices ? active_devices : 1);
  if (j->spp_target[t] != UINT32_MAX && want > share) want = share;
  /* 65536 samples per pixel in one assignment: far beyond DAEMON_ASSIGN_SECONDS on any device. */
  return want < 1 ? 1 : want > 65536 ? 65536 : (uint32_t)want;
}

uint64_t plan_deadline(const job_t *j, const device_t *dv, int t, uint32_t count, uint64_t now) {
  double rate = device_rate(dv, j, t);
  if (!(rate > 0)) return now + DAEMON_DEADLINE_UNMEASURED_MS;
  double expected_ms = 1000.0 * (double)count * (double)j->width * (double)j->height / rate;
  double ms = DAEMON_DEADLINE_FACTOR * expected_ms + DAEMON_DEADLINE_MARGIN_MS;
  return now + (ms > 1e12 ? (uint64_t)1e12 : (uint64_t)ms);
}

assignment_t *plan_issue(daemon_t *d, job_t *j, worker_t *w, uint32_t slot, int t, uint32_t count,
                         uint64_t now) {
  device_t *dv = &w->devices[slot];
  if (t < 0 || t > 1 || count == 0) return NULL;
  assignment_t *a = pending_twin(d, j, t, w);
  if (a) {
    /* An overdue range, handed out whole. */
    a->pending = 0;
    a->id = ++d->next_assignment_id;
  } else {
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
      if (j->next_sample[t] >= j->spp_target[t]) return NULL; /* only twins of another worker's */
      uint32_t left = j->spp_target[t] - j->next_sample[t];
      if (count > left) count = left;
      begin = j->next_sample[t];
      j->next_sample[t] += count;
    }
    a = calloc(1, sizeof(*a));
    if (!a) {
      job_return_range(j, (uint32_t)t, begin, count);
      return NULL;
    }
    a->id = ++d->next_assignment_id;
    a->job = j;
    a->technique = (uint32_t)t;
    a->sample_begin = begin;
    a->sample_count = count;
    a->next = d->assignments;
    d->assignments = a;
    j->inflight++;
  }
  a->worker = w;
  a->device = slot;
  a->issued_ms = now;
  a->deadline_ms = plan_deadline(j, dv, t, a->sample_count, now);
  dv->inflight++;
  dv->job = j->id;
  dv->role = t;
  return a;
}

uint32_t assignments_expire(daemon_t *d, uint64_t now) {
  uint32_t n = 0;
  for (assignment_t *a = d->assignments, *next; a; a = next) {
    next = a->next;
    if (a->worker && !a->reissued && a->deadline_ms && now >= a->deadline_ms) {
      /* Overdue on a worker that may be hung: the same range goes to
       * another device too; the first result wins. */
      a->reissued = 1;
      assignment_t *t = calloc(1, sizeof(*t));
      if (!t) continue;
      t->job = a->job;
      t->technique = a->technique;
      t->sample_begin = a->sample_begin;
      t->sample_count = a->sample_count;
      t->pending = 1;
      t->issued_ms = now;
      t->next = d->assignments;
      d->assignments = t;
      a->job->inflight++;
      a->job->reissued++;
      d->reissued_total++;
      n++;
    }
  }
  return n;
}
