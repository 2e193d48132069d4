/*
 * The daemon's assignment model (daemon/assignments.c) without sockets or
 * a loop: simulated devices of different speeds take assignments, hand in
 * results after their simulated duration, hang, and are dropped in every
 * state (idle, one or two assignments in flight, holding an overdue one
 * whose twin runs elsewhere, holding a twin, half of 200 devices at once).
 * After every event (every 64th with hundreds of devices) the test checks
 * that each sample index is exactly once in: never issued, a hole, an
 * assignment group in flight, or merged; at every issue that the PT:LT
 * progress stays at the ratio, that the tail is split over the job's share
 * of the devices, and that no assignment of a measured device is cut below
 * DAEMON_ASSIGN_MIN_SECONDS unless it took all there was; at the end that
 * the counts are exact. With four devices and one job, and with 200-256
 * devices and 10-16 jobs.
 *
 * The same simulation runs against deliberately broken copies of four
 * model functions (a release that returns a twin-covered range, a sizing
 * without the tail split, roles that never switch, and the sizing before
 * the farm simulation, whose tail split had no floor); the checks must
 * catch each, so they can fail.
 *
 * Time limits (plan_fit_time): a job of time=S with no sample target on
 * four devices of speeds 40:4:1:20 (with and without a drop mid-way, and
 * S as short as 0.5 s) ends within 2 ms (the simulation's rounding) of its
 * limit, with no live device idle more than DAEMON_ASSIGN_MIN_SECONDS and
 * two samples per pixel before it, no index merged twice and counts that
 * are exactly the indices merged; the sizing before it (assignments not
 * fitted to the time left) ends 3.4 s late and is caught.
 *
 * ratio=auto's rule (plan_ratio_auto) against the analytic sqrt(V c)
 * answer on synthetic results of known variance and cost, within 4
 * standard errors, and a broken estimator (spread about 0) caught.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/ratio.h"
#include "internal.h"
#include "test_util.h"

/* Why 256 and 16: the many-devices case (the farm at scale, by
 * simulation, has hundreds); a handful of jobs at once. */
#define MAX_DEV 256
#define MAX_JOBS 16
#define PIXELS 64 /* 8 x 8 */

typedef struct {
  void (*release_worker)(daemon_t *d, const worker_t *w);
  uint32_t (*count)(const job_t *j, const device_t *dv, int t, uint32_t pool);
  int (*technique)(daemon_t *d, const job_t *j, const device_t *dv);
  /* plan_fit_time for jobs with a time limit; NULL: none (the sizing before it). */
  uint32_t (*fit)(daemon_t *d, const job_t *j, const worker_t *w, uint32_t slot, int t, uint32_t count,
                  double time_left, uint64_t now);
} model_ops_t;

/* Broken copy 3: a device keeps its first role for good (the faster
 * devices' technique runs away from the ratio). */
static int broken_technique(daemon_t *d, const job_t *j, const device_t *dv) {
  int a0 = plan_available(d, j, 0), a1 = plan_available(d, j, 1);
  if (!a0) return a1 ? 1 : -1;
  if (!a1) return 0;
  if (dv->job == j->id && dv->role >= 0) return dv->role;
  return (double)j->next_sample[0] / j->ratio[0] <= (double)j->next_sample[1] / j->ratio[1] ? 0 : 1;
}

/* Broken copy 1: returns every range of the worker, even one a twin still
 * covers (that range would be rendered and merged twice). */
static void broken_release_worker(daemon_t *d, const worker_t *w) {
  for (assignment_t *a = d->assignments, *next; a; a = next) {
    next = a->next;
    if (a->worker != w) continue;
    job_return_range(a->job, a->technique, a->sample_begin, a->sample_count);
    assignment_remove(d, a);
  }
}

/* Broken copy 2: sizes by speed only; the last assignments are not split. */
static uint32_t broken_count(const job_t *j, const device_t *dv, int t, uint32_t pool) {
  (void)pool;
  double rate = dv->rate_job == j->id ? dv->rate[t] : 0;
  double want = rate > 0 ? rate * DAEMON_ASSIGN_SECONDS / (double)PIXELS : 1.0;
  return want < 1 ? 1 : want > 65536 ? 65536 : (uint32_t)want;
}

/* Broken copy 4, the sizing before the farm simulation: the tail split
 * evenly over the devices with no floor, so that with many devices the
 * assignments shrink to one sample and the loop sets the pace. */
static uint32_t old_count(const job_t *j, const device_t *dv, int t, uint32_t pool) {
  double rate = dv->rate_job == j->id ? dv->rate[t] : 0;
  double want = rate > 0 ? rate * DAEMON_ASSIGN_SECONDS / (double)PIXELS : 1.0;
  uint64_t left = j->spp_target[t] - j->next_sample[t];
  for (range_t *r = j->holes[t]; r; r = r->next) left += r->count;
  double share = (double)left / (double)(pool ? pool : 1);
  if (want > share) want = share;
  return want < 1 ? 1 : want > 65536 ? 65536 : (uint32_t)want;
}

typedef struct {
  daemon_t d;
  job_t j[MAX_JOBS];
  int nj, nd;
  worker_t w[MAX_DEV];
  double speed[MAX_DEV]; /* true paths per second; 0: hung (never hands in) */
  int alive[MAX_DEV];
  uint8_t *merged[MAX_JOBS][2]; /* per sample index: times merged */
  uint32_t target;
  uint64_t now;
  int violations;
  uint32_t max_count[MAX_JOBS]; /* largest assignment issued */
  uint64_t issued;              /* assignments issued */
  const model_ops_t *ops;
} sim_t;

static void violation(sim_t *s, const char *what, uint32_t t, uint32_t i) {
  if (s->violations++ < 3) fprintf(stderr, "  violation at %llu ms: %s (technique %u, index %u)\n",
                                   (unsigned long long)s->now, what, t, i);
}

/* Every index of job `q` exactly once in: merged, a hole, an in-flight
 * group (an assignment and its twins count once), or past next_sample. */
static void check_job(sim_t *s, int q) {
  job_t *j = &s->j[q];
  for (uint32_t t = 0; t < 2; t++) {
    uint32_t n = s->target;
    uint8_t *cover = calloc(n, 1);
    for (uint32_t i = 0; i < n; i++) cover[i] = s->merged[q][t][i];
    for (uint32_t i = j->next_sample[t]; i < n; i++) cover[i]++;
    for (range_t *r = j->holes[t]; r; r = r->next)
      for (uint32_t i = r->begin; i < r->begin + r->count && i < n; i++) cover[i]++;
    for (assignment_t *a = s->d.assignments; a; a = a->next) {
      if (a->job != j || a->technique != t) continue;
      /* Count a group once: only its first member in the list. */
      int first = 1;
      for (assignment_t *b = s->d.assignments; b != a; b = b->next)
        if (b->job == j && b->technique == t && b->sample_begin == a->sample_begin &&
            b->sample_count == a->sample_count)
          first = 0;
      if (!first) continue;
      for (uint32_t i = a->sample_begin; i < a->sample_begin + a->sample_count && i < n; i++) cover[i]++;
    }
    for (uint32_t i = 0; i < n; i++)
      if (cover[i] != 1) {
        violation(s, cover[i] ? "index covered twice" : "index lost", t, i);
        break;
      }
    free(cover);
  }
}

static void check_partition(sim_t *s) {
  for (int q = 0; q < s->nj; q++) check_job(s, q);
}

static uint64_t left_total(const job_t *j, int t) {
  uint64_t left = j->spp_target[t] - j->next_sample[t];
  for (range_t *r = j->holes[t]; r; r = r->next) left += r->count;
  return left;
}

static int wants_work(sim_t *s, int q) {
  const job_t *j = &s->j[q];
  if (j->time_limit > 0 && (double)s->now >= 1000.0 * j->time_limit) return 0; /* job_wants_work */
  return plan_available(&s->d, &s->j[q], 0) || plan_available(&s->d, &s->j[q], 1);
}

/* The scheduler's loop over devices, through the model (and ops->count
 * in place of plan_count, to let the broken copies in): the oldest job
 * with work first, its tail split over its share of the live devices. */
static void fill(sim_t *s) {
  uint32_t alive = 0, wanting = 0;
  double alive_speed = 0;
  for (int k = 0; k < s->nd; k++)
    if (s->alive[k]) {
      alive++;
      alive_speed += s->speed[k];
    }
  for (int q = 0; q < s->nj; q++) wanting += (uint32_t)wants_work(s, q);
  uint32_t pool = wanting ? (alive + wanting - 1) / wanting : alive;
  for (int pass = 0; pass < DAEMON_INFLIGHT_PER_DEVICE; pass++)
    for (int k = 0; k < s->nd; k++) {
      if (!s->alive[k]) continue;
      device_t *dv = &s->w[k].devices[0];
      if (dv->inflight > (uint32_t)pass) continue;
      int q = 0;
      while (q < s->nj && !wants_work(s, q)) q++;
      if (q == s->nj) continue;
      job_t *j = &s->j[q];
      int t = s->ops->technique(&s->d, j, dv);
      if (t < 0) continue;
      uint64_t before = left_total(j, t);
      int measured = dv->rate_job == j->id && dv->rate[t] > 0;
      range_t hole = j->holes[t] ? *j->holes[t] : (range_t){0, 0, NULL};
      uint32_t want = s->ops->count(j, dv, t, pool);
      if (j->time_limit > 0 && s->ops->fit) /* as scheduler_run */
        want = s->ops->fit(&s->d, j, &s->w[k], 0, t, want, j->time_limit - (double)s->now / 1000.0, s->now);
      assignment_t *a = plan_issue(&s->d, j, &s->w[k], 0, t, want, s->now);
      if (!a) continue;
      s->issued++;
      if (measured && !a->twinned && s->speed[k] > 0) {
        /* Tail split: an assignment of a measured device takes at most
         * DAEMON_ASSIGN_MIN_SECONDS or three times its speed's share of what
         * was left over the job's devices (at their mean speed). */
        double mean = alive_speed / alive;
        double secs = (double)a->sample_count * PIXELS / s->speed[k];
        double share = 3.0 * (double)before * PIXELS / ((double)pool * mean);
        if (secs > DAEMON_ASSIGN_MIN_SECONDS + (double)PIXELS / s->speed[k] && secs > share)
          violation(s, "tail not split", (uint32_t)t, a->sample_begin);
        /* Not split too fine: below the least device time only when it
         * took all there was (the last new indices, or a whole hole). */
        int whole = (a->sample_begin == hole.begin && a->sample_count == hole.count && hole.count) ||
                    (a->sample_begin + a->sample_count == j->spp_target[t] && !hole.count);
        if (secs < 0.99 * DAEMON_ASSIGN_MIN_SECONDS - (double)PIXELS / s->speed[k] && !whole)
          violation(s, "assignment below the least device time", (uint32_t)t, a->sample_begin);
      }
      /* Ratio: the issued progress of the two techniques (samples over
       * their share of the ratio) within one sample per pixel plus the
       * largest assignment: a device switches role when its technique
       * runs ahead. */
      if (a->sample_count > s->max_count[q]) s->max_count[q] = a->sample_count;
      double p0 = (double)j->next_sample[0] / j->ratio[0], p1 = (double)j->next_sample[1] / j->ratio[1];
      double rmin = j->ratio[0] < j->ratio[1] ? j->ratio[0] : j->ratio[1];
      double lim = 1.0 + (double)s->max_count[q] / rmin + 1e-9;
      if (p0 - p1 > lim || p1 - p0 > lim) violation(s, "ratio not kept", (uint32_t)t, a->sample_begin);
      if (s->nd <= 8) check_job(s, q);
    }
}

/* Hands in the result of `a` as the daemon does: an id still in flight is
 * merged once, anything else is a duplicate and dropped. */
static void hand_in(sim_t *s, uint64_t id, int k) {
  assignment_t *a = assignment_find(&s->d, id);
  if (!a || a->worker != &s->w[k]) return; /* unknown, stale or a twin's loser: dropped */
  int q = (int)(a->job - s->j);
  for (uint32_t i = a->sample_begin; i < a->sample_begin + a->sample_count; i++) s->merged[q][a->technique][i]++;
  device_t *dv = &s->w[k].devices[0];
  plan_measured(a->job, dv, (int)a->technique, a->sample_count,
                (double)a->sample_count * PIXELS / s->speed[k]);
  assignment_done(&s->d, a);
}

static void drop(sim_t *s, int k) {
  s->alive[k] = 0;
  s->ops->release_worker(&s->d, &s->w[k]);
  if (s->nd <= 8) check_partition(s);
}

/* Runs `nj` jobs of `spp` per technique (ratio r0:r1) on `nd` devices to
 * their end; returns the number of violations seen. Scenario 0: four
 * devices, drops of idle and busy ones; 1: four devices, one hung; 2:
 * many devices of many speeds, half of them dropped at once mid-way. */
static int run(const model_ops_t *ops, uint32_t r0, uint32_t r1, uint32_t spp, int scenario, int nd, int nj) {
  static sim_t s;
  memset(&s, 0, sizeof(s));
  s.ops = ops;
  s.nd = nd;
  s.nj = nj;
  uint32_t rmax = r0 > r1 ? r0 : r1;
  for (int q = 0; q < nj; q++) {
    job_t *j = &s.j[q];
    j->id = (uint64_t)q + 1;
    j->state = JOB_RUNNING;
    j->width = j->height = 8;
    j->ratio[0] = r0;
    j->ratio[1] = r1;
    j->spp_target[0] = (uint32_t)(((uint64_t)spp * r0 + rmax - 1) / rmax);
    j->spp_target[1] = (uint32_t)(((uint64_t)spp * r1 + rmax - 1) / rmax);
    s.merged[q][0] = calloc(spp, 1);
    s.merged[q][1] = calloc(spp, 1);
  }
  s.target = spp;
  /* Speeds in paths per second: 8x8 pixels, so 6400 = 100 spp/s. Device
   * 3 hangs in scenario 1 (holds assignments, never hands in). */
  double speeds[4] = {64000, 6400, 1600, scenario == 1 ? 0 : 32000};
  for (int k = 0; k < nd; k++) {
    s.w[k].num_devices = 1;
    s.w[k].devices[0].role = -1;
    s.w[k].hello_done = 1;
    s.speed[k] = speeds[k % 4];
    s.alive[k] = 1;
  }
  int dropped1 = 0, dropped2 = 0;
  fill(&s);
  for (int step = 0; step < 400000; step++) {
    /* The next event: the earliest result of a working device, or the
     * earliest deadline. */
    assignment_t *next = NULL;
    uint64_t when = UINT64_MAX;
    for (assignment_t *a = s.d.assignments; a; a = a->next) {
      if (!a->worker || a->pending) continue;
      int k = (int)(a->worker - s.w);
      if (s.speed[k] > 0) {
        uint64_t done = a->issued_ms + (uint64_t)(1000.0 * a->sample_count * PIXELS / s.speed[k]) + 1;
        if (done < when) when = done, next = a;
      }
      if (a->deadline_ms && !a->reissued && a->deadline_ms < when) when = a->deadline_ms, next = NULL;
    }
    if (when == UINT64_MAX) break;
    if (when > s.now) s.now = when;
    if (next) {
      int k = (int)(next->worker - s.w);
      hand_in(&s, next->id, k);
    }
    if (assignments_expire(&s.d, s.now) && nd <= 8) check_partition(&s);
    job_t *j0 = &s.j[0];
    /* Drops in every state. */
    if (scenario == 0 && !dropped1 && j0->next_sample[0] > spp / 3) {
      drop(&s, 1); /* two assignments in flight */
      dropped1 = 1;
    }
    if (scenario == 0 && !dropped2 && j0->next_sample[1] > spp / 2) {
      s.alive[2] = 0; /* no new work; drop it once it is idle */
      if (!s.w[2].devices[0].inflight) {
        drop(&s, 2);
        dropped2 = 1;
      }
    }
    if (scenario == 1 && !dropped1 && j0->reissued >= 2) {
      /* The hung worker, holding overdue assignments whose twins are out. */
      int twins_out = 0;
      for (assignment_t *a = s.d.assignments; a; a = a->next) twins_out += a->worker && a->worker != &s.w[3];
      if (twins_out) {
        drop(&s, 3);
        dropped1 = 1;
      }
    }
    if (scenario == 2 && !dropped1 && s.j[nj / 2].next_sample[0] > 0) {
      for (int k = 1; k < nd; k += 2) drop(&s, k); /* the mass disconnect */
      check_partition(&s);
      dropped1 = 1;
    }
    if (nd <= 8 || step % 64 == 0) check_partition(&s);
    fill(&s);
  }
  check_partition(&s);
  for (int q = 0; q < nj; q++)
    for (int t = 0; t < 2; t++) {
      uint64_t merged = 0;
      for (uint32_t i = 0; i < spp; i++) {
        if (i < s.j[q].spp_target[t] && s.merged[q][t][i] != 1) {
          violation(&s, "index not merged exactly once", (uint32_t)t, i);
          break;
        }
        merged += s.merged[q][t][i];
      }
      if (merged != s.j[q].spp_target[t] || s.j[q].merged[t] != s.j[q].spp_target[t])
        violation(&s, "counts not exact", (uint32_t)t, (uint32_t)merged);
    }
  if (scenario != 0 && !dropped1) violation(&s, "the drop never happened", 0, 0);
  if (scenario == 2) printf("  %d devices, %d jobs: %llu assignments\n", nd, nj, (unsigned long long)s.issued);
  /* Everything released. */
  while (s.d.assignments) assignment_remove(&s.d, s.d.assignments);
  assignments_free_index(&s.d);
  for (int q = 0; q < nj; q++) {
    for (int t = 0; t < 2; t++) {
      while (s.j[q].holes[t]) {
        range_t *r = s.j[q].holes[t];
        s.j[q].holes[t] = r->next;
        free(r);
      }
      free(s.merged[q][t]);
    }
  }
  return s.violations;
}

/*
 * A job with a time limit and no sample target (time=S, spp=0) on four
 * devices of speeds 1:0.1:0.025:0.5 (1000 down to 25 samples per pixel per
 * second), starting at t = 0, to its end; with `drop_one`, the device holding
 * two assignments is dropped at half the limit (its ranges are handed out
 * again). The job ends once the limit has passed and nothing is in
 * flight: at its last merge, or at the limit. Checks: no index merged
 * twice, the counts exactly the indices merged (a time-limited job's sums
 * are whatever complete samples merged), both passes present, the job's
 * end within TIMED_OVER_MS of the limit, and no live device idle more
 * than DAEMON_ASSIGN_MIN_SECONDS plus a sample per pixel before it.
 * Returns the violations; *over and *idle get the end's lateness and the
 * longest idle time before the limit, in seconds.
 */
#define TIMED_INDICES 65536 /* 1000 spp/s for at most a minute: far more than is reached */
#define TIMED_OVER_MS 2     /* the simulated completions' rounding (1 ms each) */
static int run_timed(const model_ops_t *ops, double limit, int drop_one, double *over, double *idle) {
  static sim_t s;
  memset(&s, 0, sizeof(s));
  s.ops = ops;
  s.nd = 4;
  s.nj = 1;
  job_t *j = &s.j[0];
  j->id = 1;
  j->state = JOB_RUNNING;
  j->width = j->height = 8;
  j->ratio[0] = j->ratio[1] = 1;
  j->spp_target[0] = j->spp_target[1] = UINT32_MAX;
  j->time_limit = limit;
  s.merged[0][0] = calloc(TIMED_INDICES, 1);
  s.merged[0][1] = calloc(TIMED_INDICES, 1);
  s.target = TIMED_INDICES;
  double speeds[4] = {64000, 6400, 1600, 32000};
  uint64_t last_done[4] = {0, 0, 0, 0};
  for (int k = 0; k < s.nd; k++) {
    s.w[k].num_devices = 1;
    s.w[k].devices[0].role = -1;
    s.w[k].hello_done = 1;
    s.speed[k] = speeds[k];
    s.alive[k] = 1;
  }
  uint64_t limit_ms = (uint64_t)(1000.0 * limit), end = 0;
  int dropped = 0;
  fill(&s);
  for (int step = 0; step < 400000; step++) {
    assignment_t *next = NULL;
    uint64_t when = UINT64_MAX;
    for (assignment_t *a = s.d.assignments; a; a = a->next) {
      if (!a->worker || a->pending) continue;
      int k = (int)(a->worker - s.w);
      /* Each device renders its assignments in turn, in issue order. */
      uint64_t start = a->issued_ms > last_done[k] ? a->issued_ms : last_done[k];
      for (assignment_t *b = s.d.assignments; b; b = b->next)
        if (b != a && b->worker == a->worker && !b->pending && b->issued_ms < a->issued_ms) start = UINT64_MAX;
      if (start == UINT64_MAX) continue; /* one issued before it runs first */
      uint64_t done = start + (uint64_t)(1000.0 * a->sample_count * PIXELS / s.speed[k]) + 1;
      if (done < when) when = done, next = a;
    }
    if (!next) break;
    if (when > s.now) s.now = when;
    int k = (int)(next->worker - s.w);
    last_done[k] = s.now;
    if (s.now > end) end = s.now;
    hand_in(&s, next->id, k);
    if (drop_one && !dropped && s.now >= limit_ms / 2 && s.w[1].devices[0].inflight == 2) {
      drop(&s, 1);
      dropped = 1;
    }
    check_partition(&s);
    fill(&s);
  }
  if (end < limit_ms) end = limit_ms;
  int v0 = s.violations;
  for (int t = 0; t < 2; t++) {
    uint64_t merged = 0;
    for (uint32_t i = 0; i < TIMED_INDICES; i++) {
      if (s.merged[0][t][i] > 1) violation(&s, "index merged twice", (uint32_t)t, i);
      merged += s.merged[0][t][i];
    }
    if (merged != j->merged[t]) violation(&s, "counts not the indices merged", (uint32_t)t, (uint32_t)merged);
    if (!merged) violation(&s, "a pass without samples", (uint32_t)t, 0);
  }
  if (drop_one && !dropped) violation(&s, "the drop never happened", 0, 0);
  *over = ((double)end - (double)limit_ms) / 1000.0;
  *idle = 0;
  for (int k = 0; k < s.nd; k++) {
    if (!s.alive[k]) continue;
    double gap = ((double)limit_ms - (double)last_done[k]) / 1000.0;
    if (gap > *idle) *idle = gap;
    if (gap > DAEMON_ASSIGN_MIN_SECONDS + 2.0 * PIXELS / s.speed[k] + 0.002)
      violation(&s, "a device idle long before the limit", 0, (uint32_t)k);
  }
  if (end > limit_ms + TIMED_OVER_MS) violation(&s, "the job ended past its time limit", 0, (uint32_t)(end - limit_ms));
  printf("  time=%g%s: %llu + %llu spp, ended %+.3f s from the limit, longest idle before it %.3f s%s\n", limit,
         drop_one ? ", a device dropped" : "", (unsigned long long)j->merged[0], (unsigned long long)j->merged[1], *over,
         *idle, s.violations > v0 ? " (violations)" : "");
  while (s.d.assignments) assignment_remove(&s.d, s.d.assignments);
  assignments_free_index(&s.d);
  for (int t = 0; t < 2; t++) {
    while (j->holes[t]) {
      range_t *r = j->holes[t];
      j->holes[t] = r->next;
      free(r);
    }
    free(s.merged[0][t]);
  }
  return s.violations;
}

/* A standard normal deviate (Box-Muller on a fixed xorshift stream). */
static double gauss(uint64_t *state) {
  double u[2];
  for (int k = 0; k < 2; k++) {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    u[k] = ((double)(*state >> 11) + 0.5) / 9007199254740992.0;
  }
  return sqrt(-2.0 * log(u[0])) * cos(6.283185307179586 * u[1]);
}

/* plan_ratio_auto against the analytic rule: per-pixel samples of known
 * standard deviation sd_t (grey, so luminance = value) and known cost c_t
 * per sample pass; K results of random sizes per technique. The chosen
 * share of PT time must be sd_pt sqrt(c_pt) / (sd_pt sqrt(c_pt) + sd_lt
 * sqrt(c_lt)) within 4 standard errors (the variance estimate of P pixels
 * over K - 1 degrees of freedom each has relative error sqrt(2 / (P (K -
 * 1)))), the targets keep their total and the issued counts. With
 * `broken`, the estimate leaves out the merged mean (the spread about 0,
 * not about the mean): the check must catch it. */
static int ratio_auto_case(double sd_pt, double sd_lt, double c_pt, double c_lt, int k, int broken) {
  static job_t j;
  memset(&j, 0, sizeof(j));
  j.id = 1;
  j.state = JOB_RUNNING;
  j.width = j.height = 8;
  j.ratio[0] = j.ratio[1] = 1;
  j.ratio_auto = 1;
  j.spp_target[0] = j.spp_target[1] = 100000;
  double sum[2][PIXELS * 3];
  memset(sum, 0, sizeof(sum));
  j.sum[0] = sum[0];
  j.sum[1] = sum[1];
  uint64_t rng = 0x9E3779B97F4A7C15ull;
  double sd[2] = {sd_pt, sd_lt}, c[2] = {c_pt, c_lt}, mean[2] = {20.0, 1.0};
  device_t dv;
  memset(&dv, 0, sizeof(dv));
  int chosen = 0;
  for (int r = 0; r < k && !chosen; r++)
    for (int t = 0; t < 2 && !chosen; t++) {
      uint32_t n = 5 + (uint32_t)(rng >> 60) * 7; /* sizes 5..110 */
      double q = 0;
      for (int i = 0; i < PIXELS; i++) {
        double y = n * mean[t] + sqrt((double)n) * sd[t] * gauss(&rng); /* the sum of n samples */
        for (int ch = 0; ch < 3; ch++) sum[t][3 * i + ch] += y;
        q += y * y;
      }
      j.next_sample[t] += n;
      j.merged[t] += n;
      plan_measured(&j, &dv, t, n, n * c[t]);
      j.auto_q[t] += q / n;
      j.auto_results[t]++;
      chosen = broken ? 0 : plan_ratio_auto(&j);
      if (broken && j.auto_results[0] >= DAEMON_RATIO_MIN_RESULTS && j.auto_results[1] >= DAEMON_RATIO_MIN_RESULTS) {
        /* the broken estimator: V = sum_k y_k^2 / n_k / (K - 1), no mean */
        double s[2];
        for (int u = 0; u < 2; u++) s[u] = sqrt(j.auto_q[u] / (j.auto_results[u] - 1) * c[u]);
        j.auto_share_pt = s[0] / (s[0] + s[1]);
        chosen = 1;
      }
    }
  if (!chosen) return -1;
  double a = sd_pt * sqrt(c_pt), b = sd_lt * sqrt(c_lt), want = a / (a + b);
  if (want < DAEMON_RATIO_SHARE_MIN) want = DAEMON_RATIO_SHARE_MIN;
  if (want > 1 - DAEMON_RATIO_SHARE_MIN) want = 1 - DAEMON_RATIO_SHARE_MIN;
  int kk = (int)j.auto_results[0];
  double rel = sqrt(2.0 / (PIXELS * (kk - 1))) / 2; /* of each sqrt(V) */
  double se = want * (1 - want) * sqrt(2.0) * rel;
  printf("  sd %g : %g, cost %g : %g, %u + %u results: share %.3f, rule %.3f (se %.3f)\n", sd_pt, sd_lt, c_pt,
         c_lt, j.auto_results[0], j.auto_results[1], j.auto_share_pt, want, se);
  int bad = fabs(j.auto_share_pt - want) > 4 * se + 1e-9;
  if (!broken) {
    bad |= j.spp_target[0] + j.spp_target[1] != 200000;
    bad |= j.spp_target[0] < j.next_sample[0] || j.spp_target[1] < j.next_sample[1];
    double f = (want / c_pt) / (want / c_pt + (1 - want) / c_lt); /* samples over time */
    bad |= fabs((double)j.spp_target[0] / 200000 - f) > 0.2;
    bad |= j.ratio_auto != 2 || plan_ratio_auto(&j) != 0; /* chosen once */
  }
  return bad;
}

/* ratio=tiles (plan_ratio_auto with IBPT_RATIO_RULE_TILES) on a 16x8 film
 * of two 8x8 tiles: the left one PT-carried (sd 10 : 0.1 per sample), the
 * right one LT-carried (1 : 3), grey, costs 1e-3 : 2e-3 s a pass, K
 * results of random sizes per technique, each result's tiles added as the
 * pool adds them (plan_ratio_tiles_add). The share must be the tile rule
 * on the true per-tile variances (ibpt_ratio_share_tiles: 0.554) within
 * 0.06 (chosen at DAEMON_RATIO_MIN_RESULTS results each: a tile's
 * variance from 64 pixels x 3 degrees of freedom has a relative error
 * near 0.1, the share about 0.02; fixed seed), 0.15 from the image rule's
 * 0.70 on the same job. With `rule` the image rule, the same check must
 * fail. */
static int ratio_tiles_case(int rule, int k) {
  enum { W = 16, H = 8, N = W * H };
  static job_t j;
  memset(&j, 0, sizeof(j));
  j.id = 1;
  j.state = JOB_RUNNING;
  j.width = W;
  j.height = H;
  j.ratio[0] = j.ratio[1] = 1;
  j.ratio_auto = 1;
  j.ratio_rule = rule;
  j.spp_target[0] = j.spp_target[1] = 100000;
  static double sum[2][N * 3], qt[2][2];
  memset(sum, 0, sizeof(sum));
  memset(qt, 0, sizeof(qt));
  j.sum[0] = sum[0];
  j.sum[1] = sum[1];
  j.auto_q_tile[0] = qt[0];
  j.auto_q_tile[1] = qt[1];
  ASSERT_EQ_INT((int)plan_ratio_tiles(W, H), 2);
  const double sd[2][2] = {{10.0, 1.0}, {0.1, 3.0}}; /* [technique][tile] */
  const double c[2] = {1e-3, 2e-3}, mean[2] = {20.0, 1.0};
  uint64_t rng = 0xD1B54A32D192ED03ull;
  float rgb[N * 3];
  device_t dv;
  memset(&dv, 0, sizeof(dv));
  int chosen = 0;
  for (int r = 0; r < k && !chosen; r++)
    for (int t = 0; t < 2 && !chosen; t++) {
      uint32_t n = 5 + (uint32_t)(rng >> 60) * 7;
      double q = 0;
      for (int i = 0; i < N; i++) {
        int b = (i % W) / 8;
        double y = n * mean[t] + sqrt((double)n) * sd[t][b] * gauss(&rng);
        for (int ch = 0; ch < 3; ch++) {
          sum[t][3 * i + ch] += y;
          rgb[3 * i + ch] = (float)y;
        }
        /* the luminance of the float film, as the pool sees it */
        double yf = 0.2126 * rgb[3 * i] + 0.7152 * rgb[3 * i + 1] + 0.0722 * rgb[3 * i + 2];
        q += yf * yf;
      }
      plan_ratio_tiles_add(W, H, rgb, n, j.auto_q_tile[t]);
      j.next_sample[t] += n;
      j.merged[t] += n;
      plan_measured(&j, &dv, t, n, n * c[t]);
      j.auto_q[t] += q / n;
      j.auto_results[t]++;
      chosen = plan_ratio_auto(&j);
    }
  if (!chosen) return -1;
  double vp[2], vl[2], tp = 0, tl = 0;
  for (int b = 0; b < 2; b++) {
    vp[b] = 64 * sd[0][b] * sd[0][b];
    vl[b] = 64 * sd[1][b] * sd[1][b];
    tp += vp[b];
    tl += vl[b];
  }
  double want = ibpt_ratio_share_tiles(vp, vl, 2, c[0], c[1]), image = ibpt_ratio_share_image(tp, tl, c[0], c[1]);
  printf("  ratio %s, %u + %u results: share %.3f; the tile rule on the true variances %.3f, the image rule %.3f\n",
         rule == IBPT_RATIO_RULE_TILES ? "tiles" : "auto (image rule)", j.auto_results[0], j.auto_results[1],
         j.auto_share_pt, want, image);
  int bad = fabs(j.auto_share_pt - want) > 0.06 || fabs(image - want) < 0.12;
  bad |= j.spp_target[0] + j.spp_target[1] != 200000 || j.ratio_auto != 2;
  return bad;
}

int main(void) {
  setvbuf(stdout, NULL, _IONBF, 0);
  const model_ops_t real = {assignments_release_worker, plan_count, plan_technique, plan_fit_time};
  const model_ops_t bad_release = {broken_release_worker, plan_count, plan_technique, plan_fit_time};
  const model_ops_t bad_count = {assignments_release_worker, broken_count, plan_technique, plan_fit_time};
  const model_ops_t bad_role = {assignments_release_worker, plan_count, broken_technique, plan_fit_time};
  const model_ops_t bad_old = {assignments_release_worker, old_count, plan_technique, plan_fit_time};
  const model_ops_t no_fit = {assignments_release_worker, plan_count, plan_technique, NULL};
  /* Time limits (plan_fit_time): the job ends at its limit, not an
   * assignment or two later, with its devices busy until then. */
  printf("time limits:\n");
  double over, idle;
  ASSERT_EQ_INT(run_timed(&real, 3.0, 0, &over, &idle), 0);
  ASSERT_EQ_INT(run_timed(&real, 10.0, 0, &over, &idle), 0);
  ASSERT_EQ_INT(run_timed(&real, 10.0, 1, &over, &idle), 0);
  ASSERT_EQ_INT(run_timed(&real, 0.5, 0, &over, &idle), 0);
  int v = run_timed(&no_fit, 10.0, 0, &over, &idle);
  printf("the sizing before (assignments not fitted to the time left): %d violation(s), %.3f s late\n", v, over);
  ASSERT(v > 0 && over > 0.5);
  /* Drops of idle and busy workers, ratios 1:1 and 1:3. */
  ASSERT_EQ_INT(run(&real, 1, 1, 4000, 0, 4, 1), 0);
  ASSERT_EQ_INT(run(&real, 1, 3, 6000, 0, 4, 1), 0);
  /* A hung worker: deadlines, twins, first result wins, then it is dropped. */
  ASSERT_EQ_INT(run(&real, 1, 1, 3000, 1, 4, 1), 0);
  ASSERT_EQ_INT(run(&real, 2, 1, 3000, 1, 4, 1), 0);
  /* Many devices and many jobs, half the devices dropped at once. */
  ASSERT_EQ_INT(run(&real, 1, 1, 3000, 2, 200, 10), 0);
  ASSERT_EQ_INT(run(&real, 1, 2, 3000, 2, 256, 16), 0);
  printf("model: ratios kept, tails split, no assignment below the least device time, every index merged\n"
         "       exactly once, drops in every state, with 4 and with 200-256 devices\n");
  /* The checks catch broken copies. */
  v = run(&bad_release, 1, 1, 3000, 1, 4, 1);
  printf("broken release (returns twin-covered ranges): %d violation(s)\n", v);
  ASSERT(v > 0);
  v = run(&bad_count, 1, 1, 3000, 2, 200, 10);
  printf("broken sizing (no tail split): %d violation(s)\n", v);
  ASSERT(v > 0);
  v = run(&bad_role, 1, 1, 4000, 0, 4, 1);
  printf("broken roles (never switch): %d violation(s)\n", v);
  ASSERT(v > 0);
  /* ratio=auto's rule against the analytic answer, and a broken estimator. */
  printf("ratio auto (plan_ratio_auto) against sd sqrt(c):\n");
  ASSERT_EQ_INT(ratio_auto_case(1.0, 3.0, 1e-3, 2e-3, 12, 0), 0);
  ASSERT_EQ_INT(ratio_auto_case(4.0, 1.0, 1e-3, 1.6e-3, 12, 0), 0);
  ASSERT_EQ_INT(ratio_auto_case(1.0, 1.0, 1e-3, 1e-3, 12, 0), 0);
  ASSERT_EQ_INT(ratio_auto_case(1.0, 30.0, 1e-3, 1e-3, 12, 0), 0); /* clamped at the share's bound */
  printf("ratio tiles (plan_ratio_auto, tile rule) against the rule on the true tile variances:\n");
  ASSERT_EQ_INT(ratio_tiles_case(IBPT_RATIO_RULE_TILES, 12), 0);
  v = ratio_tiles_case(IBPT_RATIO_RULE_IMAGE, 12);
  printf("the image rule on the same job: %s\n", v ? "caught" : "NOT caught");
  ASSERT(v == 1);
  v = ratio_auto_case(1.0, 3.0, 1e-3, 2e-3, 12, 1);
  printf("broken variance estimate (spread about 0, not the mean): %s\n", v ? "caught" : "NOT caught");
  ASSERT(v == 1);
  v = run(&bad_old, 1, 1, 3000, 2, 200, 10);
  printf("the sizing before (tail split evenly with no floor) with 200 devices: %d violation(s)\n", v);
  ASSERT(v > 0);
  return 0;
}
