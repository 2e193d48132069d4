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

#include "ibpt/log.h"
#include "ibpt_types.h"
#include "internal.h"

static int job_wants_work(daemon_t *d, job_t *j) {
  if (j->state != JOB_QUEUED && j->state != JOB_RUNNING) return 0;
  if (j->paused || j->recompiling) return 0; /* recompiling: no scene to send yet (recompile.c) */
  if (j->time_limit > 0 && j->started_ms && job_elapsed(d, j) >= j->time_limit) return 0;
  if (!plan_available(d, j, 0) && !plan_available(d, j, 1)) return 0;
  return 1;
}

/* The jobs that want work, most urgent first (priority, then age), taken
 * once per scheduler pass: with hundreds of devices, each scanning every
 * job held was the pass's cost (perf, 500 workers x 50 jobs). */
typedef struct {
  job_t **jobs;
  uint32_t n;
} candidates_t;

/* Orders by priority, highest first; ties keep the list's age order
 * (the sort is stable: qsort is not, so the position breaks ties). */
typedef struct {
  job_t *j;
  uint32_t pos;
} cand_sort_t;

static int cand_cmp(const void *a, const void *b) {
  const cand_sort_t *x = a, *y = b;
  if (x->j->priority != y->j->priority) return x->j->priority > y->j->priority ? -1 : 1;
  return x->pos < y->pos ? -1 : x->pos > y->pos;
}

/* Fills `c` with the jobs that want work; 0, or IBPT_ENOMEM (then the
 * pass hands out nothing; the next one tries again). */
static int candidates_take(daemon_t *d, candidates_t *c) {
  c->jobs = NULL;
  c->n = 0;
  uint32_t n = 0;
  for (job_t *j = d->jobs; j; j = j->next) n += (uint32_t)job_wants_work(d, j);
  if (!n) return 0;
  cand_sort_t *s = malloc(n * sizeof(*s));
  c->jobs = malloc(n * sizeof(*c->jobs));
  if (!s || !c->jobs) {
    free(s);
    free(c->jobs);
    c->jobs = NULL;
    return IBPT_ENOMEM;
  }
  uint32_t k = 0;
  for (job_t *j = d->jobs; j && k < n; j = j->next)
    if (job_wants_work(d, j)) {
      s[k].j = j;
      s[k].pos = k;
      k++;
    }
  qsort(s, k, sizeof(*s), cand_cmp);
  for (uint32_t i = 0; i < k; i++) c->jobs[i] = s[i].j;
  c->n = k;
  free(s);
  return 0;
}

/* The most urgent job that still has samples to hand out and that this
 * worker has not failed too often. A candidate that has handed out
 * everything since the pass began leaves the list. */
static job_t *pick_job(daemon_t *d, const worker_t *w, candidates_t *c) {
  job_t *best = NULL;
  uint32_t keep = 0, i = 0;
  for (; i < c->n && !best; i++) {
    job_t *j = c->jobs[i];
    if (!job_wants_work(d, j)) continue; /* dropped */
    c->jobs[keep++] = j;
    if (worker_failures(w, j->id) >= DAEMON_MAX_FAILURES_PER_JOB) continue;
    if (!worker_may_take(w, j)) continue; /* drained, disabled, or without the job's tags */
    best = j;
  }
  if (keep < i) memmove(&c->jobs[keep], &c->jobs[i], (c->n - i) * sizeof(*c->jobs));
  c->n = keep + (c->n - i);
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
  ibpt_log_line(IBPT_LOG_DEBUG, &(ibpt_log_fields_t){.job = j->id, .worker = w->id, .assignment = a->id},
                "assignment %llu: job %llu %s [%u, +%u)\n", (unsigned long long)a->id, (unsigned long long)j->id,
                a->technique ? "lt" : "pt", a->sample_begin, a->sample_count);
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
 * get them first (the candidates, most urgent first). */
static uint32_t job_pool(const daemon_t *d, const candidates_t *c) {
  uint32_t n = 0;
  while (n < c->n && c->jobs[n]->priority == c->jobs[0]->priority) n++;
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
  candidates_t c;
  if (candidates_take(d, &c) != 0) {
    d->dirty = 1; /* out of memory: try again after the next iteration */
    return;
  }
  uint32_t pool = job_pool(d, &c);
  /* Round-robin over devices until nothing more can be handed out (or no
   * job wants work any more). */
  for (int pass = 0; pass < DAEMON_INFLIGHT_PER_DEVICE && c.n > 0; pass++)
    for (worker_t *w = d->workers; w && c.n > 0; w = w->next) {
      if (!w->hello_done || w->closing) continue;
      for (uint32_t i = 0; i < w->num_devices && c.n > 0; i++) {
        device_t *dv = &w->devices[i];
        if (dv->failed || dv->inflight > (uint32_t)pass) continue;
        job_t *j = pick_job(d, w, &c);
        if (!j) continue;
        int t = plan_technique(d, j, dv);
        if (t < 0) continue;
        uint32_t count = plan_count(j, dv, t, pool);
        if (j->time_limit > 0) count = plan_fit_time(d, j, w, i, t, count, j->time_limit - job_elapsed(d, j), now);
        /* Only ids reserved in the database (a restart starts above them:
         * a result of this run can never match an assignment of the next). */
        if (d->next_assignment_id >= d->assignment_id_durable) goto out;
        assignment_t *a = plan_issue(d, j, w, i, t, count, now);
        if (a) send_assignment(d, w, a);
      }
    }
out:
  store_reserve_assignment_ids(d, 0); /* the next block, once half of this one is used */
  free(c.jobs);
}
