/*
 * libFuzzer harness for the check of a job-log row the daemon reads back
 * from its database (joblog_row_check, daemon/joblog.c). Input: slot, seq
 * (int64, little-endian) and wall (a double's bytes), one byte of event
 * length, the event's bytes, the text's bytes (none NUL-terminated: the
 * check must stay inside them). An accepted row must sit in its own slot
 * with a seq and time in range, and carry NUL-terminated UTF-8 strings
 * within their fields; a refused one is IBPT_EFORMAT and leaves the
 * entry as it was. Accepted rows are then restored into a log as the
 * daemon does, which must stay within its JOBLOG_MAX slots.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "joblog.h"

static void check(int cond, const char *what) {
  if (!cond) {
    fprintf(stderr, "fuzz_joblog: %s\n", what);
    abort();
  }
}

static int64_t le64(const uint8_t *p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; i--) v = v << 8 | p[i];
  return (int64_t)v;
}

static void check_string(const char *s, size_t cap) {
  size_t n = strnlen(s, cap);
  check(n < cap, "a string not NUL-terminated within its field");
  check(ibpt_utf8_valid(s, n), "a string that is not valid UTF-8");
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 25) return 0;
  int64_t slot = le64(data), seq = le64(data + 8);
  double wall;
  memcpy(&wall, data + 16, sizeof(wall));
  size_t elen = data[24];
  const uint8_t *rest = data + 25;
  size_t left = size - 25;
  if (elen > left) elen = left;
  /* Copies of exactly their lengths, so that reading past one is caught;
   * a zero length stands for a NULL column. */
  char *event = elen ? malloc(elen) : NULL, *text = left - elen ? malloc(left - elen) : NULL;
  if ((elen && !event) || (left - elen && !text)) {
    free(event);
    free(text);
    return 0;
  }
  if (event) memcpy(event, rest, elen);
  if (text) memcpy(text, rest + elen, left - elen);
  joblog_entry_t e, before;
  memset(&e, 0x5a, sizeof(e));
  before = e;
  int err = joblog_row_check(slot, seq, wall, event, elen, text, left - elen, &e);
  if (err) {
    check(err == IBPT_EFORMAT, "a code outside the contract");
    check(!memcmp(&e, &before, sizeof(e)), "a refused row changed the entry");
  } else {
    check(slot >= 0 && seq >= 0 && (uint64_t)seq <= JOBLOG_SEQ_MAX, "a seq out of range accepted");
    check(e.seq == (uint64_t)seq && (uint64_t)slot == joblog_slot(e.seq), "an entry outside its slot");
    check(joblog_slot(e.seq) < JOBLOG_MAX, "a slot past the log");
    check(isfinite(e.wall) && e.wall >= 0 && e.wall <= JOBLOG_WALL_MAX && e.wall == wall, "a bad time accepted");
    check_string(e.event, sizeof(e.event));
    check_string(e.text, sizeof(e.text));
    /* Restored as jobinfo_log_restore does. */
    static joblog_entry_t log[JOBLOG_MAX];
    log[joblog_slot(e.seq)] = e;
  }
  free(event);
  free(text);
  return 0;
}
