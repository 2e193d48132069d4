/*
 * The job log's layout and the check of a persisted row (joblog.h).
 */
#include "joblog.h"

#include <math.h>
#include <string.h>

_Static_assert(sizeof(((joblog_entry_t *)0)->event) <= 128 && sizeof(((joblog_entry_t *)0)->text) <= 128,
               "copy_text's buffer holds a field");

size_t joblog_slot(uint64_t seq) {
  return seq < JOBLOG_HEAD ? (size_t)seq : JOBLOG_HEAD + (size_t)((seq - JOBLOG_HEAD) % (JOBLOG_MAX - JOBLOG_HEAD));
}

/* Copies s[0..len) up to its first NUL and at most cap - 1 bytes into
 * `out` as valid UTF-8 (a cut or invalid sequence becomes '?'). */
static void copy_text(const char *s, size_t len, char *out, size_t cap) {
  char tmp[128];
  size_t n = 0;
  if (s)
    while (n < len && n + 1 < cap && n + 1 < sizeof(tmp) && s[n]) {
      tmp[n] = s[n];
      n++;
    }
  tmp[n] = '\0';
  ibpt_utf8_sanitize(tmp, out, cap);
}

int joblog_row_check(int64_t slot, int64_t seq, double wall, const char *event, size_t event_len, const char *text,
                     size_t text_len, joblog_entry_t *out) {
  if (slot < 0 || seq < 0 || (uint64_t)seq > JOBLOG_SEQ_MAX || (uint64_t)slot != joblog_slot((uint64_t)seq))
    return IBPT_EFORMAT;
  if (!isfinite(wall) || wall < 0 || wall > JOBLOG_WALL_MAX) return IBPT_EFORMAT;
  out->seq = (uint64_t)seq;
  out->wall = wall;
  copy_text(event, event_len, out->event, sizeof(out->event));
  copy_text(text, text_len, out->text, sizeof(out->text));
  return 0;
}
