/*
 * One log format for the daemon and the worker (base/log.c). Every line has
 * an ISO-8601 UTC timestamp with milliseconds and a level; in the text
 * format (the default)
 *
 *   2026-12-16T17:47:32.123Z info ibpt-daemon: job 4 done: ... job=4
 *
 * and in the JSON format one object per line,
 *
 *   {"ts":"2026-12-16T17:47:32.123Z","level":"info","prog":"ibpt-daemon",
 *    "msg":"job 4 done: ...","job":4}
 *
 * with the structured fields a call site has (job, worker, assignment,
 * device) as numbers, and `peer` (a worker's name, a client address) as a
 * string. Lines go to stderr with one write each, so lines of different
 * threads never interleave. Configured once at start, before threads.
 */
#ifndef IBPT_LOG_H
#define IBPT_LOG_H

#include <stddef.h>
#include <stdint.h>

typedef enum { IBPT_LOG_ERROR = 0, IBPT_LOG_WARN, IBPT_LOG_INFO, IBPT_LOG_DEBUG } ibpt_log_level_t;

/* Structured fields of one line; 0 (NULL for `peer`) means absent. A
 * device index is stored plus one, so that device 0 is present: use
 * IBPT_LOG_DEVICE(i). */
typedef struct {
  uint64_t job, worker, assignment;
  uint32_t device_plus1;
  const char *peer;
} ibpt_log_fields_t;
#define IBPT_LOG_DEVICE(i) ((uint32_t)(i) + 1u)

/*
 * Sets the program name that starts every line, the format ("text" or
 * "json", NULL: text) and the lowest level written ("error", "warn",
 * "info" or "debug", NULL: info). Returns 0, or IBPT_EINVAL for an unknown
 * format or level (nothing changed).
 */
int ibpt_log_setup(const char *prog, const char *format, const char *level);

/* 1 when lines of `level` are written. */
int ibpt_log_enabled(ibpt_log_level_t level);

/*
 * Writes one line at `level` (dropped below the configured level): the
 * printf-style message, then `fields` (may be NULL). A message longer
 * than 4 KiB is cut; a trailing newline in it is dropped.
 */
void ibpt_log_line(ibpt_log_level_t level, const ibpt_log_fields_t *fields, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Shorthands without fields. */
#define ibpt_log_error(...) ibpt_log_line(IBPT_LOG_ERROR, NULL, __VA_ARGS__)
#define ibpt_log_warn(...) ibpt_log_line(IBPT_LOG_WARN, NULL, __VA_ARGS__)
#define ibpt_log_info(...) ibpt_log_line(IBPT_LOG_INFO, NULL, __VA_ARGS__)
#define ibpt_log_debug(...) ibpt_log_line(IBPT_LOG_DEBUG, NULL, __VA_ARGS__)

/*
 * Formats the line ibpt_log_line() would write into `out` (`cap` bytes, NUL
 * terminated, ending in a newline when it fits) at wall-clock time
 * `unix_ms`, in JSON when `json`; returns its length. For tests.
 */
size_t ibpt_log_format(char *out, size_t cap, int json, const char *prog, ibpt_log_level_t level,
                       uint64_t unix_ms, const ibpt_log_fields_t *fields, const char *msg);

#endif
