/*
 * The shared log format (include/ibpt/log.h): a timestamp, a level, the
 * program, the message and structured fields, as text or as one JSON
 * object per line. JSON strings are escaped here (base needs libc only):
 * quote, backslash and control characters, and bytes that are not UTF-8
 * replaced, so that every line parses whatever a message carries.
 */
#include "ibpt/log.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "ibpt/base.h"

/* A message is cut here: a line stays one write (PIPE_BUF-sized writes
 * are atomic on pipes; longer lines are still written with one call). */
#define LOG_MSG_MAX 4096
#define LOG_LINE_MAX (2 * LOG_MSG_MAX + 512)

static const char *const g_level_names[] = {"error", "warn", "info", "debug"};
static ibpt_log_level_t g_level = IBPT_LOG_INFO;
static int g_json;
static char g_prog[32] = "ibpt";

int ibpt_log_setup(const char *prog, const char *format, const char *level) {
  int json = g_json;
  ibpt_log_level_t lv = g_level;
  if (format) {
    if (!strcmp(format, "text")) json = 0;
    else if (!strcmp(format, "json")) json = 1;
    else return IBPT_EINVAL;
  }
  if (level) {
    int found = -1;
    for (int i = 0; i < 4; i++)
      if (!strcmp(level, g_level_names[i])) found = i;
    if (found < 0) return IBPT_EINVAL;
    lv = (ibpt_log_level_t)found;
  }
  g_json = json;
  g_level = lv;
  if (prog) snprintf(g_prog, sizeof(g_prog), "%s", prog);
  return 0;
}

int ibpt_log_enabled(ibpt_log_level_t level) { return level <= g_level; }

typedef struct {
  char *b;
  size_t n, cap;
} out_t;

static void put(out_t *o, const char *s, size_t len) {
  for (size_t i = 0; i < len && o->n + 1 < o->cap; i++) o->b[o->n++] = s[i];
  if (o->cap) o->b[o->n] = '\0';
}

static void puts_(out_t *o, const char *s) { put(o, s, strlen(s)); }

static void putf(out_t *o, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void putf(out_t *o, const char *fmt, ...) {
  char tmp[64];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(tmp, sizeof(tmp), fmt, ap);
  va_end(ap);
  puts_(o, tmp);
}

/* Length of the UTF-8 sequence at s (n bytes left), 0 if invalid. */
static size_t utf8_len(const unsigned char *s, size_t n) {
  size_t len = s[0] < 0x80 ? 1 : (s[0] & 0xe0) == 0xc0 ? 2 : (s[0] & 0xf0) == 0xe0 ? 3 : (s[0] & 0xf8) == 0xf0 ? 4 : 0;
  if (!len || len > n) return 0;
  return ibpt_utf8_valid((const char *)s, len) ? len : 0;
}

/* A JSON string with its quotes; invalid UTF-8 bytes become '?'. */
static void put_json_str(out_t *o, const char *s) {
  const unsigned char *p = (const unsigned char *)s;
  size_t n = strlen(s);
  puts_(o, "\"");
  for (size_t i = 0; i < n;) {
    unsigned char c = p[i];
    if (c == '"' || c == '\\') {
      char e[2] = {'\\', (char)c};
      put(o, e, 2);
      i++;
    } else if (c == '\n') {
      puts_(o, "\\n"), i++;
    } else if (c == '\t') {
      puts_(o, "\\t"), i++;
    } else if (c < 0x20 || c == 0x7f) {
      putf(o, "\\u%04x", c), i++;
    } else {
      size_t len = utf8_len(p + i, n - i);
      if (len) put(o, s + i, len), i += len;
      else puts_(o, "?"), i++;
    }
  }
  puts_(o, "\"");
}

/* Text form of a string: control characters (a newline in a message)
 * become spaces, so that one call is one line. */
static void put_text(out_t *o, const char *s) {
  for (; *s; s++) {
    char c = (unsigned char)*s < 0x20 ? ' ' : *s;
    put(o, &c, 1);
  }
}

size_t ibpt_log_format(char *buf, size_t cap, int json, const char *prog, ibpt_log_level_t level,
                       uint64_t unix_ms, const ibpt_log_fields_t *f, const char *msg) {
  out_t o = {buf, 0, cap};
  if (cap) buf[0] = '\0';
  time_t sec = (time_t)(unix_ms / 1000);
  struct tm tm;
  gmtime_r(&sec, &tm);
  char ts[40];
  size_t tl = strftime(ts, sizeof(ts), "%Y-%m-%dT%H:%M:%S", &tm);
  snprintf(ts + tl, sizeof(ts) - tl, ".%03uZ", (unsigned)(unix_ms % 1000));
  const char *lv = g_level_names[level <= IBPT_LOG_DEBUG ? level : IBPT_LOG_DEBUG];
  /* A message's own trailing newline is the line's end. */
  size_t ml = strlen(msg);
  char m[LOG_MSG_MAX + 1];
  if (ml > LOG_MSG_MAX) ml = LOG_MSG_MAX;
  memcpy(m, msg, ml);
  while (ml && m[ml - 1] == '\n') ml--;
  m[ml] = '\0';
  if (json) {
    putf(&o, "{\"ts\":\"%s\",\"level\":\"%s\",\"prog\":", ts, lv);
    put_json_str(&o, prog);
    puts_(&o, ",\"msg\":");
    put_json_str(&o, m);
    if (f) {
      if (f->job) putf(&o, ",\"job\":%llu", (unsigned long long)f->job);
      if (f->worker) putf(&o, ",\"worker\":%llu", (unsigned long long)f->worker);
      if (f->assignment) putf(&o, ",\"assignment\":%llu", (unsigned long long)f->assignment);
      if (f->device_plus1) putf(&o, ",\"device\":%u", f->device_plus1 - 1);
      if (f->peer) {
        puts_(&o, ",\"peer\":");
        put_json_str(&o, f->peer);
      }
    }
    puts_(&o, "}\n");
  } else {
    putf(&o, "%s %s ", ts, lv);
    put_text(&o, prog);
    puts_(&o, ": ");
    put_text(&o, m);
    if (f) {
      if (f->job) putf(&o, " job=%llu", (unsigned long long)f->job);
      if (f->worker) putf(&o, " worker=%llu", (unsigned long long)f->worker);
      if (f->assignment) putf(&o, " assignment=%llu", (unsigned long long)f->assignment);
      if (f->device_plus1) putf(&o, " device=%u", f->device_plus1 - 1);
      if (f->peer) {
        puts_(&o, " peer=");
        put_text(&o, f->peer);
      }
    }
    puts_(&o, "\n");
  }
  /* Cut short: the line still ends (JSON then does not parse, but a
   * message is capped well below the buffer, so only a huge peer can). */
  if (cap > 1 && o.n == cap - 1) buf[cap - 2] = '\n';
  return o.n;
}

void ibpt_log_line(ibpt_log_level_t level, const ibpt_log_fields_t *fields, const char *fmt, ...) {
  if (level > g_level) return;
  char msg[LOG_MSG_MAX + 1];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(msg, sizeof(msg), fmt, ap);
  va_end(ap);
  struct timespec now;
  clock_gettime(CLOCK_REALTIME, &now);
  uint64_t ms = (uint64_t)now.tv_sec * 1000u + (uint64_t)now.tv_nsec / 1000000u;
  char line[LOG_LINE_MAX];
  size_t n = ibpt_log_format(line, sizeof(line), g_json, g_prog, level, ms, fields, msg);
  /* One write: lines of different threads never mix. */
  ssize_t w = write(STDERR_FILENO, line, n);
  (void)w;
}
