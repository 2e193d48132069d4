/*
 * One definition of a render's progress and ETA (base/progress.c), used by
 * the daemon (the job JSON, the event stream, the web page), the client
 * (`ibpt status`, `ibpt watch`, which show what the daemon computed) and
 * `ibpt-render`'s progress bar.
 *
 * Progress: both passes count, each weighted by its measured cost per
 * sample, so that it is 1 only when every pass has its target; a job with
 * only a time limit is elapsed / limit (with both, the nearer end).
 *
 * ETA: remaining work / measured rate. The rate is an exponentially
 * forgetting ratio estimator: the work merged and the (active) time it
 * took are each summed with weights halving every IBPT_RATE_HALF_LIFE
 * seconds, and the rate is the ratio of the two sums. Weighting each
 * interval by its length (rather than averaging per-result rates) makes
 * bursts of results (two arriving a millisecond apart) harmless, and the
 * forgetting follows a farm that changes (a worker joins or leaves) within
 * a few half-lives. There is no rate, so no ETA, until at least
 * IBPT_RATE_MIN_UPDATES increments over IBPT_RATE_MIN_SECONDS have been
 * seen after the first one (the first result's work took an unknown time:
 * scene transfer, kernel build).
 */
#ifndef IBPT_PROGRESS_H
#define IBPT_PROGRESS_H

#include <stdint.h>

/* Increments of work after the first observation, and seconds they must
 * cover, before a rate is reported: one result is an anecdote, two over
 * a second or more (two assignments of DAEMON_ASSIGN_SECONDS at least
 * overlap it) start to be a rate. */
#define IBPT_RATE_MIN_UPDATES 2
#define IBPT_RATE_MIN_SECONDS 1.0
/* Seconds over which an old interval's weight halves: ten assignments'
 * worth, long enough to smooth their granularity, short enough to follow
 * a worker joining within a minute. */
#define IBPT_RATE_HALF_LIFE 20.0
/* The most an unfinished render's progress shows: a pass still running
 * never reads as 100% (floor(99.9) is 99). */
#define IBPT_PROGRESS_UNFINISHED_MAX 0.999

/* Where a render stands (PT is pass 0, LT pass 1). */
typedef struct {
  int use[2];            /* which passes it has */
  uint64_t done[2];      /* samples per pixel merged per pass */
  uint64_t target[2];    /* per pass; 0: none */
  uint64_t target_total; /* both passes together (ibpt-render --ratio auto), in place of target; 0: none */
  double cost[2];        /* measured seconds per sample of each pass; <= 0: not measured */
  double elapsed;        /* seconds it has run (what its time limit counts) */
  double time_limit;     /* seconds; 0: none */
  int done_flag;         /* it ended with its work complete (a time limit reached counts) */
} ibpt_progress_t;

typedef struct {
  double fraction;  /* 0..1; 1 only when every pass has its target or done_flag */
  double work_done; /* sum of cost x samples (device seconds; samples when no cost is known) */
  double work_left; /* the same for what is left; -1 when unbounded (time limit only) */
  double time_left; /* seconds to the time limit; -1 when none */
} ibpt_progress_eval_t;

/*
 * Evaluates `p`: a pass without a measured cost takes the mean of the
 * measured ones, or 1 when none is (then the units are samples).
 */
void ibpt_progress_eval(const ibpt_progress_t *p, ibpt_progress_eval_t *out);

/* Whole percent shown for a fraction: rounded down, so 100 only at 1. */
int ibpt_progress_percent(double fraction);

/* The rate estimator (zero-initialised before use). */
typedef struct {
  int started;          /* the first observation is the baseline */
  double t_last, w_last; /* the last observation */
  double sum_dt, sum_dw; /* forgetting sums of the intervals since */
  double covered;        /* seconds since the baseline */
  unsigned updates;      /* increments of work since the baseline */
} ibpt_rate_t;

/*
 * Records that `work` (cumulative, in the units of work_left) has been
 * done at time `t` (seconds on a clock that stops while the job is
 * paused or nothing can render it). Work that did not grow and time that
 * went backwards are ignored; call it whenever work grows.
 */
void ibpt_rate_observe(ibpt_rate_t *r, double t, double work);

/* Work per second, or 0 while fewer than the minimum have been seen. */
double ibpt_rate_value(const ibpt_rate_t *r);

/* Forgets everything (the work's units changed). */
void ibpt_rate_reset(ibpt_rate_t *r);

/*
 * Seconds left at time `now` (the rate's clock): 0 once finished, else
 * the rate's estimate (work left / rate, less the time since the last
 * observation, at least 0) and the time limit, whichever is nearer; -1
 * when neither exists (no rate measured yet, no time limit).
 */
double ibpt_eta_seconds(const ibpt_rate_t *r, const ibpt_progress_eval_t *e, double now);

#endif
