/*
 * The one definition of progress and ETA (base/progress.c) on a synthetic
 * clock: no 100% while a pass is unfinished (whatever the costs), passes
 * weighted by cost, a time limit, no ETA before a rate is measured, and
 * the ETA of a steady simulated farm (two devices of different speeds, an
 * LT sample costing twice a PT one, jittered chunk times, a slow start)
 * within 20% of the true remaining time from 10% progress on.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ibpt/progress.h"
#include "test_util.h"

static ibpt_progress_t two_pass(uint64_t pt, uint64_t lt, uint64_t target) {
  ibpt_progress_t p;
  memset(&p, 0, sizeof(p));
  p.use[0] = p.use[1] = 1;
  p.done[0] = pt;
  p.done[1] = lt;
  p.target[0] = p.target[1] = target;
  return p;
}

static void test_never_100_while_a_pass_runs(void) {
  ibpt_progress_eval_t e;
  /* The review's case: PT 256/256, LT 232/256. */
  ibpt_progress_t p = two_pass(256, 232, 256);
  ibpt_progress_eval(&p, &e);
  ASSERT(e.fraction < 1);
  ASSERT(ibpt_progress_percent(e.fraction) <= 95);
  /* One LT pass left, and LT nearly free: still not 100. */
  p = two_pass(256, 255, 256);
  p.cost[0] = 1;
  p.cost[1] = 1e-9;
  ibpt_progress_eval(&p, &e);
  ASSERT(e.fraction < 1);
  ASSERT_EQ_INT(ibpt_progress_percent(e.fraction), 99);
  /* Both done: 100 exactly. */
  p = two_pass(256, 256, 256);
  ibpt_progress_eval(&p, &e);
  ASSERT(e.fraction == 1);
  ASSERT_EQ_INT(ibpt_progress_percent(e.fraction), 100);
  ASSERT(e.work_left == 0);
  /* A time limit reached while results are still in flight: 99 until done. */
  memset(&p, 0, sizeof(p));
  p.use[0] = 1;
  p.elapsed = 12;
  p.time_limit = 10;
  ibpt_progress_eval(&p, &e);
  ASSERT_EQ_INT(ibpt_progress_percent(e.fraction), 99);
  ASSERT(e.work_left < 0); /* unbounded by samples */
  ASSERT(e.time_left == 0);
  p.done_flag = 1;
  ibpt_progress_eval(&p, &e);
  ASSERT_EQ_INT(ibpt_progress_percent(e.fraction), 100);
  /* A shared budget (--ratio auto): 2N passes in all. */
  memset(&p, 0, sizeof(p));
  p.use[0] = p.use[1] = 1;
  p.target[0] = p.target[1] = 64;
  p.target_total = 64;
  p.done[0] = 40;
  p.done[1] = 23;
  ibpt_progress_eval(&p, &e);
  ASSERT(e.fraction < 1);
  p.done[1] = 24;
  ibpt_progress_eval(&p, &e);
  ASSERT(e.fraction == 1);
  printf("progress: 100%% only when every pass is finished (or the job is done)\n");
}

static void test_cost_weights_and_time(void) {
  ibpt_progress_eval_t e;
  ibpt_progress_t p = two_pass(100, 0, 100);
  /* Unmeasured: samples count equally. */
  ibpt_progress_eval(&p, &e);
  ASSERT_NEAR(e.fraction, 0.5, 1e-12);
  /* LT three times PT's cost: PT's half is a quarter of the work. */
  p.cost[0] = 1;
  p.cost[1] = 3;
  ibpt_progress_eval(&p, &e);
  ASSERT_NEAR(e.fraction, 0.25, 1e-12);
  ASSERT_NEAR(e.work_left, 300, 1e-9);
  /* Only PT measured: LT takes PT's cost. */
  p.cost[1] = 0;
  ibpt_progress_eval(&p, &e);
  ASSERT_NEAR(e.fraction, 0.5, 1e-12);
  /* A time limit is elapsed / limit when it is the nearer end. */
  p = two_pass(10, 10, 100);
  p.elapsed = 5;
  p.time_limit = 10;
  ibpt_progress_eval(&p, &e);
  ASSERT_NEAR(e.fraction, 0.5, 1e-12);
  ASSERT_NEAR(e.time_left, 5, 1e-12);
  /* Only one pass used: the other's counts do not matter. */
  p = two_pass(30, 999, 60);
  p.use[1] = 0;
  ibpt_progress_eval(&p, &e);
  ASSERT_NEAR(e.fraction, 0.5, 1e-12);
  printf("progress: passes weighted by cost, time limits, unused passes ignored\n");
}

static void test_no_eta_before_a_rate(void) {
  ibpt_rate_t r;
  ibpt_rate_reset(&r);
  ibpt_progress_t p = two_pass(0, 0, 100);
  ibpt_progress_eval_t e;
  ibpt_progress_eval(&p, &e);
  ASSERT(ibpt_eta_seconds(&r, &e, 0) == -1);
  ibpt_rate_observe(&r, 0.5, 1); /* the first result: the baseline */
  p.done[0] = 1;
  ibpt_progress_eval(&p, &e);
  ASSERT(ibpt_rate_value(&r) == 0);
  ASSERT(ibpt_eta_seconds(&r, &e, 0.6) == -1);
  ibpt_rate_observe(&r, 0.7, 2); /* one increment */
  ASSERT(ibpt_eta_seconds(&r, &e, 0.8) == -1);
  ibpt_rate_observe(&r, 0.9, 3); /* two, but over 0.4 s */
  ASSERT(ibpt_eta_seconds(&r, &e, 1.0) == -1);
  ibpt_rate_observe(&r, 1.6, 6); /* two more over 1.1 s: a rate */
  p.done[0] = 6;
  ibpt_progress_eval(&p, &e);
  ASSERT(ibpt_rate_value(&r) > 0);
  ASSERT(ibpt_eta_seconds(&r, &e, 1.6) > 0);
  /* Work that does not grow, or a clock going back, changes nothing. */
  double v = ibpt_rate_value(&r);
  ibpt_rate_observe(&r, 5, 6);
  ibpt_rate_observe(&r, 1.0, 9);
  ASSERT(ibpt_rate_value(&r) == v);
  /* A time-limited job has an ETA from its limit alone. */
  ibpt_rate_reset(&r);
  memset(&p, 0, sizeof(p));
  p.use[0] = 1;
  p.elapsed = 3;
  p.time_limit = 10;
  ibpt_progress_eval(&p, &e);
  ASSERT_NEAR(ibpt_eta_seconds(&r, &e, 0), 7, 1e-12);
  printf("eta: none before %d increments over %.1f s after the first result\n", IBPT_RATE_MIN_UPDATES,
         IBPT_RATE_MIN_SECONDS);
}

/* Deterministic jitter in [-1, 1]. */
static double jitter(uint64_t *s) {
  *s = *s * 6364136223846793005ull + 1442695040888963407ull;
  return (double)(*s >> 11) / (double)(1ull << 53) * 2 - 1;
}

/* A simulated farm: results of two devices as (time, pass, samples, device seconds). */
typedef struct {
  double t;
  int pass;
  uint32_t n;
  double secs;
} sim_result_t;

#define SIM_MAX 4096

/* Devices of speeds 1 and 0.6 (PT samples per second), LT twice PT's
 * cost, chunks of about 2 s with +-15% jitter, the first results late
 * (scene transfer, kernel build), each device taking the pass that is
 * behind. Returns the results in time order. */
static int simulate(uint32_t target, sim_result_t *out, uint64_t seed) {
  const double speed[2] = {1.0, 0.6}, cost[2] = {1.0, 2.0};
  double free_at[2] = {2.5, 3.1};
  uint64_t issued[2] = {0, 0};
  int n = 0;
  while (n < SIM_MAX) {
    int dev = free_at[0] <= free_at[1] ? 0 : 1;
    int pass = issued[0] * cost[0] <= issued[1] * cost[1] ? 0 : 1;
    if (issued[pass] >= target) pass = 1 - pass;
    if (issued[pass] >= target) break;
    /* About 2 s of this device's time at its speed. */
    uint32_t cnt = (uint32_t)fmax(1, floor(2.0 * speed[dev] / cost[pass]));
    if (issued[pass] + cnt > target) cnt = (uint32_t)(target - issued[pass]);
    double secs = cnt * cost[pass] / speed[dev] * (1 + 0.15 * jitter(&seed));
    issued[pass] += cnt;
    free_at[dev] += secs;
    out[n++] = (sim_result_t){free_at[dev], pass, cnt, secs};
  }
  /* In time order (insertion sort: nearly sorted already). */
  for (int i = 1; i < n; i++)
    for (int k = i; k > 0 && out[k].t < out[k - 1].t; k--) {
      sim_result_t x = out[k];
      out[k] = out[k - 1];
      out[k - 1] = x;
    }
  return n;
}

static void test_steady_eta_within_20_percent(void) {
  static sim_result_t res[SIM_MAX];
  const uint32_t target = 96;
  double worst = 0, worst_end = 0;
  int checked = 0;
  for (uint64_t seed = 1; seed <= 8; seed++) {
    int n = simulate(target, res, seed);
    double end = res[n - 1].t;
    ibpt_rate_t r;
    ibpt_rate_reset(&r);
    ibpt_progress_t p = two_pass(0, 0, target);
    double secs[2] = {0, 0};
    int had_eta_at_10 = 0;
    for (int i = 0; i < n; i++) {
      p.done[res[i].pass] += res[i].n;
      secs[res[i].pass] += res[i].secs;
      for (int t = 0; t < 2; t++) p.cost[t] = p.done[t] ? secs[t] / (double)p.done[t] : 0;
      ibpt_rate_observe(&r, res[i].t, secs[0] + secs[1]);
      ibpt_progress_eval_t e;
      ibpt_progress_eval(&p, &e);
      if (i == n - 1) {
        ASSERT(e.fraction == 1);
        break;
      }
      ASSERT(e.fraction < 1);
      /* Look at the estimate at the result and between it and the next. */
      for (int k = 0; k < 4; k++) {
        double now = res[i].t + (res[i + 1].t - res[i].t) * k / 4.0;
        double eta = ibpt_eta_seconds(&r, &e, now), truth = end - now;
        if (e.fraction < 0.1) continue;
        if (eta < 0) {
          fprintf(stderr, "seed %llu: no ETA at %.0f%%\n", (unsigned long long)seed, e.fraction * 100);
          ASSERT(eta >= 0);
        }
        had_eta_at_10 = 1;
        /* The predicted end within 20% of the job's duration, and the
         * remaining time within 20% of the true one until the last tenth
         * (the tail is a few chunks, in flight in parallel on the two
         * devices, which no rate can time to 20%). */
        double err_end = fabs(eta - truth) / end;
        if (err_end > worst_end) worst_end = err_end;
        ASSERT(err_end <= 0.2);
        if (truth > 0.1 * end) {
          double rel = fabs(eta - truth) / truth;
          if (rel > worst) worst = rel;
          if (rel > 0.2)
            fprintf(stderr, "seed %llu at %.1f s (%.0f%%): eta %.2f, truth %.2f\n", (unsigned long long)seed, now,
                    e.fraction * 100, eta, truth);
          ASSERT(rel <= 0.2);
          checked++;
        }
      }
    }
    ASSERT(had_eta_at_10);
  }
  printf("eta: steady simulated farm, %d estimates from 10%% on: remaining time within %.1f%% (bound 20%%), "
         "predicted end within %.1f%% of the duration\n",
         checked, worst * 100, worst_end * 100);
}

int main(void) {
  test_never_100_while_a_pass_runs();
  test_cost_weights_and_time();
  test_no_eta_before_a_rate();
  test_steady_eta_within_20_percent();
  printf("test_progress: all passed\n");
  return 0;
}
