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
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/ratio.h"
#include "internal.h"

/*
 * Scale (hundreds of workers, thousands of assignments): the list is
 * doubly linked (removal in constant time), issued assignments are
 * indexed by id (a result finds its own in constant time), a job counts
 * its waiting twins (whether it has work is known in constant time), and
 * only an assignment marked `twinned` is searched for twins.
 */

/* Fibonacci hashing of an id into 2^bits buckets. */
static uint32_t asg_bucket(const daemon_t *d, uint64_t id) {
  return (uint32_t)((id * 0x9E3779B97F4A7C15ull) >> 32) & (d->asg_nbuckets - 1);
}

/* Doubles the buckets when the index holds more than two per bucket;
 * out of memory the chains just grow longer. */
static void asg_index_grow(daemon_t *d) {
  if (d->asg_nbuckets && d->asg_hashed <= 2 * d->asg_nbuckets) return;
  uint32_t n = d->asg_nbuckets ? 2 * d->asg_nbuckets : 256;
  assignment_t **b = calloc(n, sizeof(*b));
  if (!b) return;
  uint32_t old_n = d->asg_nbuckets;
  assignment_t **old = d->asg_buckets;
  d->asg_buckets = b;
  d->asg_nbuckets = n;
  for (uint32_t i = 0; i < old_n; i++)
    for (assignment_t *a = old[i], *next; a; a = next) {
      next = a->hnext;
      uint32_t k = asg_bucket(d, a->id);
      a->hnext = b[k];
      b[k] = a;
    }
  free(old);
}

static void asg_index_add(daemon_t *d, assignment_t *a) {
  d->asg_hashed++;
  asg_index_grow(d);
  if (!d->asg_nbuckets) { /* no index at all (out of memory): found by the list */
    d->asg_hashed--;
    return;
  }
  uint32_t k = asg_bucket(d, a->id);
  a->hnext = d->asg_buckets[k];
  d->asg_buckets[k] = a;
}

static void asg_index_del(daemon_t *d, assignment_t *a) {
  if (!d->asg_nbuckets) return;
  for (assignment_t **it = &d->asg_buckets[asg_bucket(d, a->id)]; *it; it = &(*it)->hnext)
    if (*it == a) {
      *it = a->hnext;
      a->hnext = NULL;
      d->asg_hashed--;
      return;
    }
}

void assignments_free_index(daemon_t *d) {
  free(d->asg_buckets);
  d->asg_buckets = NULL;
  d->asg_nbuckets = d->asg_hashed = 0;
}

static void asg_link(daemon_t *d, assignment_t *a) {
  a->prev = NULL;
  a->next = d->assignments;
  if (a->next) a->next->prev = a;
  d->assignments = a;
}

assignment_t *assignment_find(daemon_t *d, uint64_t id) {
  if (!d->asg_nbuckets) {
    for (assignment_t *a = d->assignments; a; a = a->next)
      if (a->id == id && !a->pending) return a;
    return NULL;
  }
  for (assignment_t *a = d->asg_buckets[asg_bucket(d, id)]; a; a = a->hnext)
    if (a->id == id && !a->pending) return a;
  return NULL;
}

/* The other assignments of the same job and range: the twins issued when
 * an assignment ran past its deadline (NULL when none). */
assignment_t *assignment_twin(daemon_t *d, const assignment_t *a) {
  if (!a->twinned) return NULL;
  for (assignment_t *x = d->assignments; x; x = x->next)
    if (x != a && x->job == a->job && x->technique == a->technique && x->sample_begin == a->sample_begin &&
        x->sample_count == a->sample_count)
      return x;
  return NULL;
}

void assignment_remove(daemon_t *d, assignment_t *a) {
  if (a->prev) a->prev->next = a->next;
  else if (d->assignments == a) d->assignments = a->next;
  else return; /* not in the list */
  if (a->next) a->next->prev = a->prev;
  if (!a->pending) asg_index_del(d, a);
  else if (a->job && a->technique < 2 && a->job->pending_twins[a->technique]) a->job->pending_twins[a->technique]--;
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

/* Issued fraction of a technique against its share of the ratio (of the
 * split an auto job chose). */
static double progress(const job_t *j, int t) {
  double w = j->ratio_auto && j->split[t] > 0 ? j->split[t] : (double)j->ratio[t];
  return (double)j->next_sample[t] / w;
}

/* The twin waiting for a device on this job and technique, if any. */
static assignment_t *pending_twin(daemon_t *d, const job_t *j, int t, const worker_t *w) {
  if (!j->pending_twins[t]) return NULL;
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->pending && a->job == j && a->technique == (uint32_t)t) {
      /* Not to the worker that holds the overdue one. */
      assignment_t *o = assignment_twin(d, a);
      if (!o || o->worker != w) return a;
    }
  return NULL;
}

/* Where technique t's fresh indices stop: its target, and while
 * ratio=auto's new targets are being committed the lower of the old and
 * the new one, so that whichever the job ends with was never passed. */
static uint32_t issue_target(const job_t *j, int t) {
  return j->auto_storing && j->auto_target[t] < j->spp_target[t] ? j->auto_target[t] : j->spp_target[t];
}

int plan_available(daemon_t *d, const job_t *j, int t) {
  if (!j->ratio[t]) return 0;
  (void)d;
  return j->holes[t] || j->next_sample[t] < issue_target(j, t) || j->pending_twins[t] > 0;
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

/* The job's mean paths per second per device on technique t (from the
 * results merged in this run); 0 when none. */
static double job_mean_rate(const job_t *j, int t) {
  return j->measured_seconds[t] > 0 ? j->measured_paths[t] / j->measured_seconds[t] : 0;
}

void plan_measured(job_t *j, device_t *dv, int t, uint32_t count, double seconds) {
  if (t < 0 || t > 1 || !(seconds > 0)) return;
  double paths = (double)count * (double)j->width * (double)j->height;
  if (dv->rate_job != j->id) {
    dv->rate[1 - t] = 0;
    dv->rate_paths[0] = dv->rate_paths[1] = dv->rate_seconds[0] = dv->rate_seconds[1] = 0;
  }
  /* Weighted by duration, the older evidence halved: a device's speed
   * follows its long results (a one-sample result, launch overheads and
   * a machine to itself, was 5x off here), and still its changes. */
  dv->rate_paths[t] = 0.5 * dv->rate_paths[t] + paths;
  dv->rate_seconds[t] = 0.5 * dv->rate_seconds[t] + seconds;
  dv->rate[t] = dv->rate_paths[t] / dv->rate_seconds[t];
  dv->rate_job = j->id;
  j->measured_paths[t] += paths;
  j->measured_seconds[t] += seconds;
}

uint32_t plan_count(const job_t *j, const device_t *dv, int t, uint32_t pool) {
  double pixels = (double)j->width * (double)j->height;
  double rate = device_rate(dv, j, t), mean = job_mean_rate(j, t), seconds = DAEMON_ASSIGN_SECONDS;
  if (!(rate > 0)) {
    /* New to this job: the job's mean device speed, else this device's
     * speed on its last job, for a shorter time (its deadline stays that
     * of an unmeasured device). */
    double last = dv->rate_job ? (dv->rate[t] > 0 ? dv->rate[t] : dv->rate[1 - t]) : 0;
    rate = mean > 0 ? mean : last;
    seconds *= DAEMON_ASSIGN_UNMEASURED_FRACTION;
  }
  if (!(rate > 0)) return 1; /* nothing measured yet: one sample per pixel */
  double want = rate * seconds / pixels, least = rate * DAEMON_ASSIGN_MIN_SECONDS / pixels;
  if (j->spp_target[t] != UINT32_MAX) {
    /* The tail: what is left, split over the job's devices by speed, so
     * that they finish together and none holds the end with a long last
     * assignment; but no finer than DAEMON_ASSIGN_MIN_SECONDS. */
    uint64_t left = j->spp_target[t] - j->next_sample[t];
    for (range_t *r = j->holes[t]; r; r = r->next) left += r->count;
    double share = (double)left * rate / ((double)(pool ? pool : 1) * (mean > 0 ? mean : rate));
    if (share < least) share = least;
    if (want > share) want = share;
  }
  if (j->ratio_auto == 1) {
    /* ratio=auto measures with short assignments first, so that the split
     * is chosen while most of the job is still to be handed out: at most
     * the least device time, and at most a quarter of the target over
     * DAEMON_RATIO_MIN_RESULTS. */
    double warm = (double)j->spp_target[t] / (4.0 * DAEMON_RATIO_MIN_RESULTS);
    if (want > least) want = least;
    if (want > warm) want = warm;
  }
  /* 65536 samples per pixel in one assignment: far beyond DAEMON_ASSIGN_SECONDS on any device. */
  return want < 1 ? 1 : want > 65536 ? 65536 : (uint32_t)want;
}

/*
 * ratio=auto. Each result k of technique t (n_k samples per pixel, sums
 * y_ki per pixel i, as luminance) is an independent estimate; over the K_t
 * results merged so far, with N_t = sum n_k and Y_ti the merged sums,
 *   V_t = sum_i (sum_k y_ki^2 / n_k - Y_ti^2 / N_t) / (K_t - 1)
 * is an unbiased estimate of the per-sample variance summed over the
 * pixels (E sum_k n_k (e_k - e)^2 = (K - 1) sigma^2 for any n_k). With c_t
 * the device seconds per sample pass (the results' own timings), the
 * image variance V_pt / N_pt + V_lt / N_lt at a fixed device time is
 * lowest when the techniques' times are in the ratio sqrt(V_pt c_pt) :
 * sqrt(V_lt c_lt), as ibpt-render --ratio auto (device/local_render.c).
 * The MIS weights stay at 1:1 and each pass is normalised by its own
 * count, so any split is unbiased; it changes only between assignments.
 */
size_t plan_ratio_tiles(uint32_t width, uint32_t height) {
  return (size_t)((width + IBPT_RATIO_TILE - 1) / IBPT_RATIO_TILE) *
         ((height + IBPT_RATIO_TILE - 1) / IBPT_RATIO_TILE);
}

/* The tile of pixel i of a film `width` pixels wide. */
static size_t ratio_tile_of(uint32_t width, size_t i) {
  size_t tx = (width + IBPT_RATIO_TILE - 1) / IBPT_RATIO_TILE;
  return (i / width / IBPT_RATIO_TILE) * tx + (i % width) / IBPT_RATIO_TILE;
}

void plan_ratio_tiles_add(uint32_t width, uint32_t height, const float *rgb, uint32_t count,
                          double *tiles) {
  size_t pixels = (size_t)width * height;
  for (size_t i = 0; i < pixels; i++) {
    double y = 0.2126 * rgb[3 * i] + 0.7152 * rgb[3 * i + 1] + 0.0722 * rgb[3 * i + 2];
    tiles[ratio_tile_of(width, i)] += y * y / (double)count;
  }
}

/* ratio=tiles: the per-sample variance of each tile of technique t,
 * into v (plan_ratio_tiles(j) doubles), by the formula of V_t over the
 * tile's pixels. */
static void ratio_tile_variances(const job_t *j, int t, double *v) {
  size_t n = plan_ratio_tiles(j->width, j->height), pixels = (size_t)j->width * j->height;
  for (size_t b = 0; b < n; b++) v[b] = j->auto_q_tile[t][b];
  for (size_t i = 0; i < pixels; i++) {
    const double *s = j->sum[t] + 3 * i;
    double y = 0.2126 * s[0] + 0.7152 * s[1] + 0.0722 * s[2];
    v[ratio_tile_of(j->width, i)] -= y * y / (double)j->merged[t];
  }
  for (size_t b = 0; b < n; b++) v[b] /= (double)(j->auto_results[t] - 1);
}

int plan_ratio_auto(job_t *j) {
  if (j->ratio_auto != 1 || (j->state != JOB_RUNNING && j->state != JOB_QUEUED)) return 0;
  double pixels = (double)j->width * (double)j->height, sd[2], cost[2];
  int tiles = j->ratio_rule == IBPT_RATIO_RULE_TILES;
  for (int t = 0; t < 2; t++) {
    if (j->auto_results[t] < DAEMON_RATIO_MIN_RESULTS || !j->merged[t] || !(j->measured_paths[t] > 0)) return 0;
    if (tiles && !j->auto_q_tile[t]) return 0;
    double yy = 0;
    for (size_t i = 0; i < (size_t)pixels; i++) {
      const double *s = j->sum[t] + 3 * i;
      double y = 0.2126 * s[0] + 0.7152 * s[1] + 0.0722 * s[2];
      yy += y * y;
    }
    double v = (j->auto_q[t] - yy / (double)j->merged[t]) / (double)(j->auto_results[t] - 1);
    cost[t] = j->measured_seconds[t] * pixels / j->measured_paths[t];
    j->auto_variance[t] = v > 0 ? v : 0;
    j->auto_cost[t] = cost[t];
    sd[t] = sqrt(j->auto_variance[t] * cost[t]);
  }
  double s = sd[0] + sd[1] > 0 ? sd[0] / (sd[0] + sd[1]) : 0.5;
  if (tiles) {
    size_t n = plan_ratio_tiles(j->width, j->height);
    double *v = malloc(2 * n * sizeof(double));
    if (!v) return 0; /* chosen at a later result */
    ratio_tile_variances(j, 0, v);
    ratio_tile_variances(j, 1, v + n);
    s = ibpt_ratio_share_tiles(v, v + n, n, cost[0], cost[1]);
    free(v);
  }
  s = s < DAEMON_RATIO_SHARE_MIN ? DAEMON_RATIO_SHARE_MIN : s > 1 - DAEMON_RATIO_SHARE_MIN ? 1 - DAEMON_RATIO_SHARE_MIN : s;
  /* Samples in proportion to time over cost. */
  double f = (s / cost[0]) / (s / cost[0] + (1 - s) / cost[1]);
  j->auto_share_pt = s;
  j->split[0] = f;
  j->split[1] = 1 - f;
  if (j->spp_target[0] != UINT32_MAX && j->spp_target[1] != UINT32_MAX) {
    uint64_t total = (uint64_t)j->spp_target[0] + j->spp_target[1];
    uint64_t lo = j->next_sample[0] > 1 ? j->next_sample[0] : 1;
    uint64_t hi = total - (j->next_sample[1] > 1 ? j->next_sample[1] : 1);
    uint64_t pt = (uint64_t)llround((double)total * f);
    pt = pt < lo ? lo : pt > hi ? hi : pt;
    j->spp_target[0] = (uint32_t)pt;
    j->spp_target[1] = (uint32_t)(total - pt);
  }
  double m = j->split[0] < j->split[1] ? j->split[0] : j->split[1];
  j->split[0] /= m;
  j->split[1] /= m;
  j->ratio_auto = 2;
  return 1;
}

/* The paths per second `dv` is expected to render of technique t of `j`,
 * and in *room the fraction of the time left to plan with at that speed:
 * measured (room 1); else its speed on the job's other technique (a
 * device switches roles; the techniques' costs differ by a small factor,
 * 1.6 on cornell-glass: room for twice as slow); else the job's mean
 * device speed (room for a device four times slower, as plan_count's
 * DAEMON_ASSIGN_UNMEASURED_FRACTION; the means of the two techniques
 * cannot correct each other: different devices measured them); room 0
 * when measured over too short a time; 0 when nothing is known. An
 * unmeasured device's next assignment is measured and fills the rest. */
static double rate_estimate(const device_t *dv, const job_t *j, int t, double *room) {
  double rate = device_rate(dv, j, t), other = device_rate(dv, j, 1 - t);
  *room = rate > 0 ? 1.0 : other > 0 ? 0.5 : DAEMON_ASSIGN_UNMEASURED_FRACTION;
  /* Measured over less than the floor's device time (the first results
   * of a job are one sample per pixel, 4-5x too fast here): a probe of
   * the floor's length (plan_fit_time) measures it first. */
  int by = rate > 0 ? t : 1 - t;
  if ((rate > 0 || other > 0) && dv->rate_seconds[by] < DAEMON_ASSIGN_MIN_SECONDS) *room = 0;
  return rate > 0 ? rate : other > 0 ? other : job_mean_rate(j, t);
}

/* Expected seconds of device time of an assignment in flight on `dv`
 * (rate_estimate), DAEMON_ASSIGN_MIN_SECONDS when nothing is known (it was
 * sized as one sample per pixel). */
static double inflight_seconds(const device_t *dv, const assignment_t *a) {
  const job_t *j = a->job;
  int t = a->technique < 2 ? (int)a->technique : 0;
  double room;
  double rate = rate_estimate(dv, j, t, &room);
  if (!(rate > 0)) return DAEMON_ASSIGN_MIN_SECONDS;
  return (double)a->sample_count * (double)j->width * (double)j->height / rate;
}

/* Seconds from `now` until device `slot` of `w` is expected to be done
 * with the assignments it holds: the worker runs them in turn, in the
 * order they were issued, each from when the one before ended (or from
 * its own issue, when the device was idle then). */
static double device_busy_seconds(daemon_t *d, const worker_t *w, uint32_t slot, uint64_t now) {
  const device_t *dv = &w->devices[slot];
  if (!dv->inflight) return 0;
  /* A device holds DAEMON_INFLIGHT_PER_DEVICE (a twin handed to it may add
   * one); past this many the rest count at their issue order anyway. */
  enum { HELD_MAX = 8 };
  const assignment_t *held[HELD_MAX];
  int n = 0;
  for (const assignment_t *a = d->assignments; a && n < HELD_MAX; a = a->next)
    if (a->worker == w && a->device == slot && !a->pending) held[n++] = a;
  for (int i = 1; i < n; i++) /* insertion sort by issue time (a handful) */
    for (int k = i; k > 0 && held[k]->issued_ms < held[k - 1]->issued_ms; k--) {
      const assignment_t *x = held[k];
      held[k] = held[k - 1];
      held[k - 1] = x;
    }
  double end = 0; /* seconds relative to `now` */
  for (int i = 0; i < n; i++) {
    double issued = -(double)(now - (held[i]->issued_ms < now ? held[i]->issued_ms : now)) / 1000.0;
    double start = end > issued ? end : issued;
    end = start + inflight_seconds(dv, held[i]);
  }
  return end > 0 ? end : 0;
}

uint32_t plan_fit_time(daemon_t *d, const job_t *j, const worker_t *w, uint32_t slot, int t, uint32_t count,
                       double time_left, uint64_t now) {
  if (!(j->time_limit > 0) || count == 0 || t < 0 || t > 1) return count;
  if (time_left >= DAEMON_TIME_FIT_HORIZON_S) return count;
  const device_t *dv = &w->devices[slot];
  double room;
  double rate = rate_estimate(dv, j, t, &room);
  if (!(rate > 0)) return count; /* nothing measured: plan_count's one sample per pixel */
  double left = time_left - device_busy_seconds(d, w, slot, now), plan = left * room;
  /* Half of what is left while that is more than twice the floor: the
   * last assignments get shorter and each is sized from the speed the one
   * before measured, so a misjudged speed costs a short piece's error at
   * the end, not a long one's. */
  if (left > 2 * DAEMON_ASSIGN_MIN_SECONDS && plan > left / 2) plan = left / 2;
  /* The floor: DAEMON_ASSIGN_MIN_SECONDS at the estimate while that much
   * is left (a device slower than estimated overshoots by at most about
   * that), nothing once less is left. */
  if (plan < DAEMON_ASSIGN_MIN_SECONDS) plan = DAEMON_ASSIGN_MIN_SECONDS;
  double pixels = (double)j->width * (double)j->height;
  double fit = left >= DAEMON_ASSIGN_MIN_SECONDS ? floor(rate * plan / pixels) : 0;
  if (fit > count) fit = count;
  if (fit < 1 && j->next_sample[t] == 0 && !j->holes[t]) fit = 1; /* both passes in the image */
  return (uint32_t)fit;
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
    j->pending_twins[t]--;
    a->id = ++d->next_assignment_id;
    asg_index_add(d, a);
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
      if (j->next_sample[t] >= issue_target(j, t)) return NULL; /* only twins of another worker's */
      uint32_t left = issue_target(j, t) - j->next_sample[t];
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
    asg_link(d, a);
    asg_index_add(d, a);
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
      t->twinned = a->twinned = 1;
      t->issued_ms = now;
      asg_link(d, t);
      if (t->technique < 2) a->job->pending_twins[t->technique]++;
      a->job->inflight++;
      a->job->reissued++;
      d->reissued_total++;
      n++;
    }
  }
  return n;
}
