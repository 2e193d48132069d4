/*
 * Private to ibpt-daemon: the layout of a job's event log and the check of
 * one persisted log row (daemon/joblog.c). Plain values in, no SQLite:
 * daemon/store.c feeds it each job_log row it reads back, and
 * tests/fuzz/fuzz_joblog.c drives it with arbitrary ones.
 */
#ifndef IBPT_DAEMON_JOBLOG_H
#define IBPT_DAEMON_JOBLOG_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/base.h"

/* Log entries kept per job: the first JOBLOG_HEAD (submission, start,
 * the first workers) and the latest JOBLOG_MAX - JOBLOG_HEAD; 48 entries
 * of 144 bytes are 7 KiB a job, 7 MiB at --max-jobs 1024. */
#define JOBLOG_HEAD 8
#define JOBLOG_MAX 48
/* Entries a job's log may count, read back from the database: far more
 * than a job logs (a few per state change), so a larger number is damage. */
#define JOBLOG_SEQ_MAX (1ull << 40)
/* Wall-clock seconds an entry may carry: after the epoch, before the year
 * 5138 (a later time is damage, not a clock). */
#define JOBLOG_WALL_MAX 1e11

/* One entry: event and text NUL-terminated, valid UTF-8. */
typedef struct joblog_entry {
  uint64_t seq; /* which entry of the job's log this is (0 first) */
  double wall;  /* seconds since the epoch */
  char event[16];
  char text[120];
} joblog_entry_t;

/* The slot entry `seq` holds in a job's log (below JOBLOG_MAX). */
size_t joblog_slot(uint64_t seq);

/*
 * Checks one job_log row read back as outside bytes: `slot` and `seq` as
 * stored (any int64), `wall`, and the event and text as bytes
 * (event[0..event_len), text[0..text_len); NULL for a NULL column,
 * no NUL needed). The entry must sit in its own slot (joblog_slot(seq)),
 * with seq at most JOBLOG_SEQ_MAX and a finite wall in 0..JOBLOG_WALL_MAX.
 * The strings are cut at a NUL or their field's size and made valid
 * UTF-8 (an invalid byte becomes '?'), as the log's own entries are
 * capped. Returns 0 with *out filled (its slot is joblog_slot(out->seq)),
 * or IBPT_EFORMAT with *out untouched.
 */
int joblog_row_check(int64_t slot, int64_t seq, double wall, const char *event, size_t event_len, const char *text,
                     size_t text_len, joblog_entry_t *out);

#endif
