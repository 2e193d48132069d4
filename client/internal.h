/*
 * Private to the client: argument and query-string helpers (args.c), the
 * formatting of jobs, workers and progress (format.c), and what the
 * commands share (commands.c).
 */
#ifndef IBPT_CLIENT_INTERNAL_H
#define IBPT_CLIENT_INTERNAL_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include <cjson/cJSON.h>

#include "ibpt/client.h"

/* Exit statuses of the command line. */
#define IBPT_EXIT_OK 0
#define IBPT_EXIT_FAIL 1
#define IBPT_EXIT_USAGE 2
#define IBPT_EXIT_INTR 130 /* 128 + SIGINT, what a shell reports */

/* ---- args.c ---------------------------------------------------------- */

/*
 * Parses a whole decimal string into a number in [lo, hi]. No sign for
 * unsigned values, no trailing characters, no empty strings. Returns 0 or
 * IBPT_EINVAL (and leaves `*out` alone).
 */
int ibpt_args_u32(const char *s, uint32_t lo, uint32_t hi, uint32_t *out);
int ibpt_args_i32(const char *s, int32_t lo, int32_t hi, int32_t *out);

/* Parses a finite number in [lo, hi] (the whole string). 0 or IBPT_EINVAL. */
int ibpt_args_double(const char *s, double lo, double hi, double *out);

/*
 * Parses a ratio "A:B" of two integers in [1, IBPT_ARGS_RATIO_MAX] (the
 * daemon's range: a pass with no share is a technique of its own, pt or
 * lt). Returns 0 or IBPT_EINVAL.
 */
#define IBPT_ARGS_RATIO_MAX 1000u
int ibpt_args_ratio(const char *s, uint32_t *a, uint32_t *b);

/*
 * Matches argv[*i] against the option `name` ("--spp"), written either as
 * "--spp VALUE" or "--spp=VALUE". On a match stores the value (pointing
 * into argv) in `*val`, moves *i to the last word used and returns 1.
 * Returns 0 when argv[*i] is not this option and IBPT_EINVAL when it is
 * but has no value.
 */
int ibpt_args_value(int argc, char **argv, int *i, const char *name, const char **val);

/*
 * Appends `s` to `dst` (of `size` bytes) percent-encoded for a URL query
 * value or path segment: RFC 3986 unreserved characters and ':' stay, all
 * else becomes %XX (so '/', '&', '=', '+', ' ' are all escaped). Returns 0,
 * or IBPT_ETOOBIG when it does not fit (dst is then left NUL-terminated,
 * truncated).
 */
int ibpt_url_escape(const char *s, char *dst, size_t size);

/* A query string being built: "?a=1&b=x%20y". Fixed size on purpose: the
 * API has a dozen parameters and names are capped by the scene format. */
#define IBPT_QUERY_MAX 4096
typedef struct {
  char s[IBPT_QUERY_MAX];
  size_t len;
  int overflow; /* set when an append did not fit */
} ibpt_query_t;

/* Empties `q`. */
void ibpt_query_init(ibpt_query_t *q);

/* Appends "key=value" with the value escaped; returns 0 or IBPT_ETOOBIG
 * on overflow (`q` then unchanged but for its overflow flag). */
int ibpt_query_add(ibpt_query_t *q, const char *key, const char *value);
int ibpt_query_add_u32(ibpt_query_t *q, const char *key, uint32_t value);
int ibpt_query_add_i32(ibpt_query_t *q, const char *key, int32_t value);
int ibpt_query_add_double(ibpt_query_t *q, const char *key, double value);

/* ---- sse.c ----------------------------------------------------------- */

/* The most one line or one event's data may hold: the daemon's largest
 * event (a job object) is a few KiB. */
#define IBPT_SSE_MAX (1u << 20)

/* Called once per complete event with its type ("message" when it has
 * none) and data (NUL-terminated, `len` bytes); non-zero stops the feed. */
typedef int (*ibpt_sse_cb)(void *user, const char *type, const char *data, size_t len);

typedef struct {
  char *line; /* a line not yet ended */
  size_t llen, lcap;
  char *data; /* the event's data so far */
  size_t dlen, dcap;
  int has_data;
  char type[32];
} ibpt_sse_t;

void ibpt_sse_init(ibpt_sse_t *p);
/* Frees the reader's buffers (it may be initialised again). */
void ibpt_sse_free(ibpt_sse_t *p);
/*
 * Reads `n` more bytes of a stream. Returns 0, IBPT_ETOOBIG when a line or
 * an event's data passes IBPT_SSE_MAX, IBPT_ENOMEM, or the first
 * non-zero value a callback returned (the rest of the bytes unread).
 */
int ibpt_sse_feed(ibpt_sse_t *p, const char *s, size_t n, ibpt_sse_cb cb, void *user);

/* ---- format.c -------------------------------------------------------- */

/* Copies a string for a terminal: control characters and DEL become '?',
 * longer text is cut to `size` - 1 bytes (with "..." at the end). */
void ibpt_fmt_sanitize(const char *s, char *out, size_t size);

/*
 * The value of `key` in `obj` as display text: strings sanitised, whole
 * numbers without a fraction, other numbers with %g, booleans as
 * yes/no, and "-" for null or a missing key. Returns `out`.
 */
const char *ibpt_fmt_field(const cJSON *obj, const char *key, char *out, size_t size);

/* Formats a duration: "12.3s", "4m05s", "2h03m", "3d04h"; "-" when
 * negative or not finite. Returns `out`. */
const char *ibpt_fmt_duration(double seconds, char *out, size_t size);

/* Formats a rate: "950", "12.3k", "1.20M", "3.4G"; "-" when negative or
 * not finite. Returns `out`. */
const char *ibpt_fmt_rate(double per_second, char *out, size_t size);

/* Where a job stands, worked out from its JSON object (docs/http-api.md). */
typedef struct {
  int has_pt, has_lt;         /* which passes the technique runs */
  double target_pt, target_lt; /* per-pass spp targets; 0: none (time limit only) */
  double spp_pt, spp_lt;       /* samples per pixel done */
  double fraction;             /* 0..1; -1 when it cannot be told */
  double eta;                  /* seconds; -1 unknown */
  double rate;                 /* samples per second; -1 unknown */
  double elapsed;              /* seconds; -1 unknown */
  char state[16];              /* "queued", ... ; "?" when missing */
  char waiting[16];            /* "workers" or "devices" when nothing renders it; "" */
} ibpt_job_progress_t;

/*
 * Fills `p` from a job object. Per-pass targets come from
 * "spp_target_pt"/"spp_target_lt" when the daemon sends them, otherwise
 * from "spp_target" and "ratio" (a:b gives spp*a/max(a,b) and
 * spp*b/max(a,b), rounded up as the daemon does) and "technique".
 */
void ibpt_job_progress(const cJSON *job, ibpt_job_progress_t *p);

/*
 * Checks that a job object from the daemon has what the commands print:
 * an "id" (string or number) and a known "state". Returns 0, or
 * IBPT_EPARSE with what is missing in `why` ("has no job \"state\"").
 * A reply that fails this is an error (exit 1), never printed as "?".
 */
int ibpt_job_check(const cJSON *job, char *why, size_t size);

/* True when a reply of GET /api/v1/jobs/ID is an animation (a frame
 * group, "kind": "animation"), not a job. */
int ibpt_group_is(const cJSON *reply);

/*
 * Prints `ibpt status GROUP`: the group's state, frames, progress and ETA
 * (the daemon's, by the one definition of ibpt/progress.h), then a table
 * of its frames: FRAME, JOB, STATE, PROGRESS, PT SPP, LT SPP, ETA.
 * Returns 0, or IBPT_EPARSE with what is missing in `why` (nothing printed).
 */
int ibpt_group_print_details(FILE *f, const cJSON *group, char *why, size_t size);

/* True for the states a job does not leave: done, failed, cancelled. */
int ibpt_job_state_final(const char *state);

/*
 * One line of progress without a line end, e.g.
 * "[#####-----]  50%  pt 32/64  lt 32/64 spp  1.20M samples/s  eta 40.5s  running";
 * with `bar` 0 the bracketed bar is left out. Returns `out`.
 */
const char *ibpt_job_progress_line(const ibpt_job_progress_t *p, int bar, char *out,
                                   size_t size);

/*
 * Prints the table of `ibpt status` for a reply {"jobs": [...]}: ID, NAME,
 * STATE, PT and LT (done/target spp), SAMPLES/S, ETA. Prints "no jobs"
 * for an empty list. Returns 0, or IBPT_EPARSE when `reply` has no "jobs"
 * array.
 */
int ibpt_jobs_print_table(FILE *f, const cJSON *reply);

/*
 * Prints a job's details for `ibpt status JOB`, including the devices
 * working on it; `workers` (a {"workers": [...]} reply, or NULL) names
 * the workers and devices when given.
 */
void ibpt_job_print_details(FILE *f, const cJSON *job, const cJSON *workers);

/*
 * Prints the table of `ibpt workers` for a reply {"workers": [...]}: one
 * row per device with WORKER, ADDRESS, DEVICE, TYPE, STATE, JOB, ROLE,
 * SAMPLES/S, HEARTBEAT. Returns 0 or IBPT_EPARSE.
 */
int ibpt_workers_print_table(FILE *f, const cJSON *reply);

#endif
