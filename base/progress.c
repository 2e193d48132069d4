/*
 * Progress and ETA, one definition for every tool (see ibpt/progress.h).
 */
#include "ibpt/progress.h"

#include <math.h>
#include <string.h>

void ibpt_progress_eval(const ibpt_progress_t *p, ibpt_progress_eval_t *out) {
  double known = 0, c[2] = {1, 1};
  int nknown = 0;
  for (int t = 0; t < 2; t++)
    if (p->use[t] && p->cost[t] > 0 && isfinite(p->cost[t])) {
      known += p->cost[t];
      nknown++;
    }
  for (int t = 0; t < 2; t++)
    if (nknown) c[t] = p->cost[t] > 0 && isfinite(p->cost[t]) ? p->cost[t] : known / nknown;
  double done = 0, left = 0, samples = 0;
  int bounded = 1;
  for (int t = 0; t < 2; t++) {
    if (!p->use[t]) continue;
    done += c[t] * (double)p->done[t];
    samples += (double)p->done[t];
    if (p->target_total)
      continue; /* the shared budget below replaces the per-pass targets */
    if (p->target[t])
      left += p->done[t] < p->target[t] ? c[t] * (double)(p->target[t] - p->done[t]) : 0;
    else if (!p->target_total)
      bounded = 0;
  }
  if (p->target_total) {
    /* What is left of a shared budget costs the mean so far. */
    double per = samples > 0 ? done / samples : (c[0] + c[1]) / 2;
    double rest = (double)p->target_total - samples;
    if (rest > 0) left += per * rest;
  }
  out->work_done = done;
  out->work_left = bounded ? left : -1;
  out->time_left = -1;
  double f = -1;
  if (bounded) f = left <= 0 ? 1 : done / (done + left);
  if (p->time_limit > 0) {
    double ft = p->elapsed / p->time_limit;
    if (!(ft >= 0)) ft = 0;
    if (ft > 1) ft = 1;
    if (ft > f) f = ft;
    out->time_left = p->time_limit > p->elapsed ? p->time_limit - p->elapsed : 0;
  }
  if (f < 0) f = 0;
  int complete = p->done_flag || (bounded && left <= 0);
  if (!complete && f > IBPT_PROGRESS_UNFINISHED_MAX) f = IBPT_PROGRESS_UNFINISHED_MAX;
  if (complete) f = 1;
  out->fraction = f;
}

int ibpt_progress_percent(double fraction) {
  if (!(fraction > 0)) return 0;
  if (fraction >= 1) return 100;
  int pc = (int)floor(fraction * 100 + 1e-9); /* 0.29 * 100 is 28.999...: 29 */
  return pc > 99 ? 99 : pc;
}

void ibpt_rate_reset(ibpt_rate_t *r) { memset(r, 0, sizeof(*r)); }

void ibpt_rate_observe(ibpt_rate_t *r, double t, double work) {
  if (!isfinite(t) || !isfinite(work)) return;
  if (!r->started) {
    r->started = 1;
    r->t_last = t;
    r->w_last = work;
    return;
  }
  if (work <= r->w_last || t < r->t_last) return;
  double dt = t - r->t_last, dw = work - r->w_last;
  double keep = exp2(-dt / IBPT_RATE_HALF_LIFE);
  r->sum_dt = r->sum_dt * keep + dt;
  r->sum_dw = r->sum_dw * keep + dw;
  r->covered += dt;
  r->updates++;
  r->t_last = t;
  r->w_last = work;
}

double ibpt_rate_value(const ibpt_rate_t *r) {
  if (r->updates < IBPT_RATE_MIN_UPDATES || r->covered < IBPT_RATE_MIN_SECONDS || !(r->sum_dt > 0)) return 0;
  return r->sum_dw / r->sum_dt;
}

double ibpt_eta_seconds(const ibpt_rate_t *r, const ibpt_progress_eval_t *e, double now) {
  if (e->fraction >= 1) return 0;
  double eta = -1, rate = ibpt_rate_value(r);
  if (rate > 0 && e->work_left >= 0) {
    double since = now > r->t_last ? now - r->t_last : 0;
    eta = e->work_left / rate - since;
    if (eta < 0) eta = 0;
  }
  if (e->time_left >= 0 && (eta < 0 || e->time_left < eta)) eta = e->time_left;
  return eta;
}
