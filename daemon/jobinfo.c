/*
 * What the daemon tells about a job beyond its counts: progress and ETA
 * (the one definition in ibpt/progress.h), what it waits for, its
 * warnings, and its event log (GET /api/v1/jobs/ID/log).
 *
 * The ETA's clock is the job's active time: it runs while the job has
 * assignments in flight or could get some (running, not paused, some
 * connected device able to take it), so paused time and time waiting for
 * workers do not dilute the measured rate. Work is measured in device
 * seconds (what workers report per result), so a pass's cost per sample
 * weighs its remaining samples; a worker that reports none falls back to
 * samples.
 *
 * The log is bounded per job: the first JOBLOG_HEAD entries are kept,
 * then the last ones in a ring (the oldest of those dropped first), and
 * the number dropped between them is reported. It is persisted: each
 * entry is written to the database's job_log table in the slot it holds
 * (so the table holds at most JOBLOG_MAX rows a job), queued with the
 * other row writes (daemon/store.c: committed in batches in the thread
 * pool, never on the loop); a daemon start reads them back (an entry a
 * crash kept from the disk is missing, never shown out of order) and
 * adds a "restored" entry; a forgotten job's rows go with its row.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <cjson/cJSON.h>

#include "ibpt/progress.h"
#include "ibpt/scene.h"
#include "internal.h"
#include "joblog.h"

/* Devices remembered per job to log each one once when it first takes
 * part (and when its worker leaves); beyond, one "more devices" entry. */
#define JOBINFO_PARTS 16

typedef joblog_entry_t log_entry_t;

struct job_info {
  daemon_t *d; /* to persist log entries */
  uint64_t job;
  ibpt_rate_t rate;
  int units_seconds;  /* work in device seconds (1) or in samples (0) */
  double active_s;    /* the ETA's clock */
  uint64_t clock_ms;  /* loop time of the last clock update */
  int active;
  double pass_seconds[2];   /* device seconds reported by this run's merges */
  uint64_t pass_samples[2]; /* samples per pixel those cover */
  job_wait_t waiting;
  /* What the log has seen, to note changes. */
  job_wait_t seen_waiting;
  uint64_t wait_changes;      /* changes of `waiting` seen by clock_update */
  uint64_t seen_wait_changes; /* ... as of the last look (observe) */
  job_state_t seen_state;
  int seen_paused;
  int32_t seen_priority;
  uint64_t seen_reissued, seen_bad;
  uint32_t seen_failures;
  struct {
    uint64_t worker;
    uint32_t device;
    int left;
  } parts[JOBINFO_PARTS];
  int nparts, parts_full;
  log_entry_t log[JOBLOG_MAX];
  uint64_t logged; /* entries ever logged */
  int no_light;
  double last_modified; /* wall seconds of the last change of the image */
};

static double wall_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void log_add(job_info_t *x, double wall, const char *event, const char *fmt, va_list ap) {
  uint64_t k = x->logged++;
  size_t slot = joblog_slot(k);
  log_entry_t *e = &x->log[slot];
  e->seq = k;
  e->wall = wall;
  snprintf(e->event, sizeof(e->event), "%s", event);
  vsnprintf(e->text, sizeof(e->text), fmt, ap);
  store_put_log(x->d, x->job, (uint32_t)slot, k, wall, e->event, e->text);
}

static void log_at(job_info_t *x, double wall, const char *event, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static void log_at(job_info_t *x, double wall, const char *event, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  log_add(x, wall, event, fmt, ap);
  va_end(ap);
}

static int blob_has_light(const job_t *j) {
  const ibpt_scene_header_t *h = j->blob;
  return !h || j->blob_len < sizeof(*h) || h->num_lights > 0;
}

static job_info_t *info_new(daemon_t *d, job_t *j) {
  job_info_t *x = calloc(1, sizeof(*x));
  if (!x) return NULL;
  x->d = d;
  x->job = j->id;
  x->clock_ms = daemon_now_ms(d);
  x->seen_state = j->state;
  x->seen_paused = j->paused;
  x->seen_priority = j->priority;
  x->seen_reissued = j->reissued;
  x->seen_bad = j->bad_results;
  x->seen_failures = j->device_failures;
  x->no_light = !blob_has_light(j);
  x->last_modified = wall_now();
  j->info = x;
  return x;
}

void jobinfo_submitted(daemon_t *d, job_t *j) {
  job_info_t *x = j->info ? j->info : info_new(d, j);
  if (!x) return;
  log_at(x, wall_now(), "submitted", "%ux%u, %s, spp %u/%u, time limit %gs, priority %d", j->width, j->height,
         ibpt_technique_name(j->technique),
         j->spp_target[0] == UINT32_MAX ? 0 : j->spp_target[0], j->spp_target[1] == UINT32_MAX ? 0 : j->spp_target[1],
         j->time_limit, j->priority);
  if (x->no_light) log_at(x, wall_now(), "warning", "%s", IBPT_SCENE_NO_LIGHT_WARNING);
}

/* The job's info, made on first use for a job loaded from the database. */
static void note_restored(job_info_t *x, const job_t *j) {
  log_at(x, wall_now(), "restored", "loaded by a daemon start: %s, pt %llu, lt %llu spp merged",
         job_shown_state(j), (unsigned long long)j->merged[0], (unsigned long long)j->merged[1]);
}

static job_info_t *info_get(daemon_t *d, job_t *j) {
  if (j->info) return j->info;
  job_info_t *x = info_new(d, j);
  if (x) note_restored(x, j);
  return x;
}

void jobinfo_log_restore(daemon_t *d, job_t *j, const joblog_entry_t *e) {
  job_info_t *x = j->info ? j->info : info_new(d, j);
  if (!x) return;
  x->log[joblog_slot(e->seq)] = *e;
  if (e->seq >= x->logged) x->logged = e->seq + 1;
}

void jobinfo_restored(daemon_t *d, job_t *j) {
  if (j->info) note_restored(j->info, j);
  else info_get(d, j); /* made now, with its "restored" entry */
}

void jobinfo_log(daemon_t *d, job_t *j, const char *event, const char *fmt, ...) {
  job_info_t *x = info_get(d, j);
  if (!x) return;
  va_list ap;
  va_start(ap, fmt);
  log_add(x, wall_now(), event, fmt, ap);
  va_end(ap);
}

static int job_open(const job_t *j) {
  return j->state == JOB_QUEUED || j->state == JOB_PREPARING || j->state == JOB_RUNNING;
}

/* Whether any connected device could take `j` now, and whether one of
 * those is idle. */
static job_wait_t wait_compute(daemon_t *d, const job_t *j) {
  if (!job_open(j) || j->paused) return JOB_WAIT_NONE;
  int able = 0;
  for (worker_t *w = d->workers; w; w = w->next) {
    if (w->closing || !w->hello_done || worker_failures(w, j->id) >= DAEMON_MAX_FAILURES_PER_JOB) continue;
    if (!worker_may_take(w, j)) continue; /* drained, disabled, or without the job's tags */
    for (uint32_t i = 0; i < w->num_devices; i++) {
      const device_t *dv = &w->devices[i];
      if (dv->failed) continue;
      able = 1;
      /* The answer is known at the first able device that is idle or
       * on this job (or at the first able one, with work in flight):
       * every job's JSON and tick asks, so no walk of the whole farm. */
      if (j->inflight > 0 || dv->inflight == 0 || dv->job == j->id) return JOB_WAIT_NONE;
    }
  }
  return able ? JOB_WAIT_DEVICES : JOB_WAIT_WORKERS;
}

/* Advances the ETA clock to now and decides whether it runs from here. */
static void clock_update(daemon_t *d, job_t *j, job_info_t *x) {
  uint64_t now = daemon_now_ms(d);
  if (x->active && now > x->clock_ms) x->active_s += (double)(now - x->clock_ms) / 1000.0;
  x->clock_ms = now;
  job_wait_t w = wait_compute(d, j);
  x->wait_changes += w != x->waiting;
  x->waiting = w;
  x->active = j->inflight > 0 || (j->state == JOB_RUNNING && !j->paused && x->waiting == JOB_WAIT_NONE);
}

static double work_now(const job_t *j, const job_info_t *x) {
  return x->units_seconds ? x->pass_seconds[0] + x->pass_seconds[1] : (double)(j->merged[0] + j->merged[1]);
}

/* Logs "started" once the job has its first assignment, at that time. */
static void note_start(daemon_t *d, const job_t *j, job_info_t *x) {
  if ((x->seen_state != JOB_QUEUED && x->seen_state != JOB_PREPARING) || !j->started_ms) return;
  uint64_t now = daemon_now_ms(d);
  double ago = now > j->started_ms ? (double)(now - j->started_ms) / 1000.0 : 0;
  log_at(x, wall_now() - ago, "started", "first assignment handed out");
  x->seen_state = JOB_RUNNING;
}

void jobinfo_merged(daemon_t *d, job_t *j, const assignment_t *a, const ibpt_msg_result_t *m) {
  job_info_t *x = info_get(d, j);
  if (!x) return;
  note_start(d, j, x);
  clock_update(d, j, x);
  int t = m->technique ? 1 : 0;
  if (m->seconds > 0 && isfinite(m->seconds)) {
    if (!x->units_seconds) { /* from samples to device seconds: a new start */
      x->units_seconds = 1;
      ibpt_rate_reset(&x->rate);
    }
    x->pass_seconds[t] += m->seconds;
    x->pass_samples[t] += m->sample_count;
  }
  ibpt_rate_observe(&x->rate, x->active_s, work_now(j, x));
  x->last_modified = wall_now();
  /* Each device that takes part, once. */
  const worker_t *w = a->worker;
  if (!w) return;
  uint32_t dev = a->device < w->num_devices ? w->devices[a->device].index : a->device;
  for (int i = 0; i < x->nparts; i++)
    if (x->parts[i].worker == w->id && x->parts[i].device == dev) return;
  if (x->nparts == JOBINFO_PARTS) {
    if (!x->parts_full) log_at(x, x->last_modified, "worker", "more than %d devices take part", JOBINFO_PARTS);
    x->parts_full = 1;
    return;
  }
  x->parts[x->nparts].worker = w->id;
  x->parts[x->nparts].device = dev;
  x->parts[x->nparts].left = 0;
  x->nparts++;
  char name[64];
  ibpt_utf8_sanitize(w->name, name, sizeof(name));
  log_at(x, x->last_modified, "worker", "worker %s (%llu) device %u takes part: first result, %s, %u spp", name,
         (unsigned long long)w->id, dev, ibpt_technique_name(t), m->sample_count);
}

/* Notes what changed in `j` since the last look in its log. */
static void observe(daemon_t *d, job_t *j, job_info_t *x, double wall) {
  clock_update(d, j, x);
  note_start(d, j, x);
  if (x->seen_state != j->state) {
    if (j->state == JOB_DONE || j->state == JOB_CANCELLED || j->state == JOB_FAILED)
      log_at(x, wall, "end", "%s: pt %llu, lt %llu spp in %.1fs%s%.200s", job_state_name(j->state),
             (unsigned long long)j->merged[0], (unsigned long long)j->merged[1], job_elapsed(d, j),
             j->error[0] ? ": " : "", j->error);
    x->seen_state = j->state;
  }
  if (x->seen_paused != j->paused) {
    log_at(x, wall, j->paused ? "paused" : "resumed", "%s", j->paused ? "no new assignments" : "assignments again");
    x->seen_paused = j->paused;
  }
  if (x->seen_priority != j->priority) {
    log_at(x, wall, "priority", "priority %d (was %d)", j->priority, x->seen_priority);
    x->seen_priority = j->priority;
  }
  if (x->seen_reissued != j->reissued) {
    log_at(x, wall, "retry", "%llu assignment(s) overdue, issued again to another device",
           (unsigned long long)(j->reissued - x->seen_reissued));
    x->seen_reissued = j->reissued;
  }
  if (x->seen_bad != j->bad_results) {
    log_at(x, wall, "bad_result", "%llu result(s) refused (NaN, Inf, negative or out of bound); worker dropped, "
           "ranges reissued", (unsigned long long)(j->bad_results - x->seen_bad));
    x->seen_bad = j->bad_results;
  }
  if (x->seen_failures != j->device_failures) {
    log_at(x, wall, "retry", "device failed (%u so far), work reissued: %.80s", j->device_failures, j->last_failure);
    x->seen_failures = j->device_failures;
  }
  /* Devices that took part and whose worker is gone while the job runs. */
  for (int i = 0; i < x->nparts; i++) {
    if (x->parts[i].left || !job_open(j)) continue;
    int here = 0;
    for (worker_t *w = d->workers; w && !here; w = w->next) here = w->id == x->parts[i].worker && !w->closing;
    if (here) continue;
    for (int k = 0; k < x->nparts; k++)
      if (x->parts[k].worker == x->parts[i].worker) x->parts[k].left = 1;
    log_at(x, wall, "worker_left", "worker %llu left; its assignments in flight go back to the job",
           (unsigned long long)x->parts[i].worker);
  }
  /* Last: what follows from the changes above (a worker gone, now waiting). */
  /* A wait that ended and began again between two looks (a worker came,
   * took part and was dropped within a tick) is a change too: the log
   * must not say the job still runs on a worker that left. */
  job_wait_t before = x->seen_waiting;
  int flipped = x->wait_changes != x->seen_wait_changes;
  x->seen_waiting = x->waiting;
  x->seen_wait_changes = x->wait_changes;
  if ((x->waiting != before || (flipped && x->waiting != JOB_WAIT_NONE)) && job_open(j)) {
    if (x->waiting == JOB_WAIT_WORKERS)
      log_at(x, wall, "waiting", "waiting for workers: no connected device can take it");
    else if (x->waiting == JOB_WAIT_DEVICES)
      log_at(x, wall, "waiting", "waiting for devices: every able device is busy with other jobs");
    else if (before != JOB_WAIT_NONE)
      log_at(x, wall, "waiting", "devices available again");
  }
}

void jobinfo_tick(daemon_t *d) {
  double wall = wall_now();
  for (job_t *j = d->jobs; j; j = j->next) {
    job_info_t *x = info_get(d, j);
    if (x) observe(d, j, x, wall);
  }
}

job_wait_t jobinfo_waiting(const job_t *j) { return j->info ? j->info->waiting : JOB_WAIT_NONE; }

double jobinfo_last_modified(daemon_t *d, job_t *j) {
  job_info_t *x = info_get(d, j);
  return x ? x->last_modified : wall_now();
}

void jobinfo_free(job_t *j) {
  free(j->info);
  j->info = NULL;
}

/* The progress inputs of `j` (both passes, cost per sample from this run's merges). */
static void progress_of(daemon_t *d, const job_t *j, const job_info_t *x, ibpt_progress_t *p) {
  memset(p, 0, sizeof(*p));
  for (int t = 0; t < 2; t++) {
    p->use[t] = j->ratio[t] != 0;
    p->done[t] = j->merged[t];
    p->target[t] = j->spp_target[t] == UINT32_MAX ? 0 : j->spp_target[t];
    if (x && x->units_seconds && x->pass_samples[t]) p->cost[t] = x->pass_seconds[t] / (double)x->pass_samples[t];
  }
  p->elapsed = job_elapsed(d, j);
  p->time_limit = j->time_limit;
  p->done_flag = j->state == JOB_DONE || (j->state == JOB_FINISHING && j->end_state == JOB_DONE);
}

void jobinfo_progress(daemon_t *d, job_t *j, jobinfo_progress_t *out) {
  job_info_t *x = info_get(d, j);
  if (x) clock_update(d, j, x);
  ibpt_progress_t p;
  ibpt_progress_eval_t e;
  progress_of(d, j, x, &p);
  ibpt_progress_eval(&p, &e);
  memset(out, 0, sizeof(*out));
  out->fraction = e.fraction;
  out->work_left = e.work_left;
  out->eta = -1;
  out->waiting = x ? x->waiting : JOB_WAIT_NONE;
  if (!x) return;
  if (job_open(j) && !j->paused && out->waiting == JOB_WAIT_NONE) {
    out->eta = ibpt_eta_seconds(&x->rate, &e, x->active_s);
    if (j->state != JOB_RUNNING && out->eta > 0 && e.time_left < 0) out->eta = -1;
    out->rate = ibpt_rate_value(&x->rate);
  }
  out->units_seconds = x->units_seconds;
  for (int t = 0; t < 2; t++) {
    out->pass_seconds[t] = x->pass_seconds[t];
    out->pass_samples[t] = x->pass_samples[t];
  }
}

void jobinfo_json(daemon_t *d, job_t *j, cJSON *o) {
  jobinfo_progress_t pr;
  jobinfo_progress(d, j, &pr);
  job_info_t *x = j->info;
  cJSON_AddNumberToObject(o, "progress", pr.fraction);
  double eta = pr.eta;
  job_wait_t w = pr.waiting;
  if (eta >= 0)
    cJSON_AddNumberToObject(o, "eta_s", eta);
  else
    cJSON_AddNullToObject(o, "eta_s");
  /* The old field, kept for older clients: -1 for none. */
  cJSON_AddNumberToObject(o, "eta_seconds", eta);
  if (w == JOB_WAIT_WORKERS)
    cJSON_AddStringToObject(o, "waiting_for", "workers");
  else if (w == JOB_WAIT_DEVICES)
    cJSON_AddStringToObject(o, "waiting_for", "devices");
  else
    cJSON_AddNullToObject(o, "waiting_for");
  cJSON *warn = cJSON_AddArrayToObject(o, "warnings");
  if (x && x->no_light) cJSON_AddItemToArray(warn, cJSON_CreateString(IBPT_SCENE_NO_LIGHT_WARNING));
}

static void iso_time(double wall, char *out, size_t cap) {
  time_t s = (time_t)wall;
  struct tm tm;
  gmtime_r(&s, &tm);
  char b[32];
  strftime(b, sizeof(b), "%Y-%m-%dT%H:%M:%S", &tm);
  snprintf(out, cap, "%s.%03dZ", b, (int)((wall - (double)s) * 1000) % 1000);
}

cJSON *jobinfo_log_json(daemon_t *d, job_t *j) {
  job_info_t *x = info_get(d, j);
  if (x) observe(d, j, x, wall_now()); /* up to date, not as of the last tick */
  cJSON *o = cJSON_CreateObject();
  char id[32];
  snprintf(id, sizeof(id), "%llu", (unsigned long long)j->id);
  cJSON_AddStringToObject(o, "job", id);
  cJSON *arr = cJSON_AddArrayToObject(o, "entries");
  uint64_t n = x ? x->logged : 0, dropped = n > JOBLOG_MAX ? n - JOBLOG_MAX : 0;
  for (uint64_t k = 0; k < n; k = k + 1 == JOBLOG_HEAD ? JOBLOG_HEAD + dropped : k + 1) {
    const log_entry_t *e = &x->log[joblog_slot(k)];
    if (e->seq != k || !e->event[0]) continue; /* lost to a crash before it was written */
    cJSON *it = cJSON_CreateObject();
    char t[40], text[sizeof(e->text)];
    iso_time(e->wall, t, sizeof(t));
    cJSON_AddStringToObject(it, "time", t);
    cJSON_AddStringToObject(it, "event", e->event);
    ibpt_utf8_sanitize(e->text, text, sizeof(text));
    cJSON_AddStringToObject(it, "message", text);
    cJSON_AddItemToArray(arr, it);
  }
  cJSON_AddNumberToObject(o, "dropped", (double)dropped);
  return o;
}
