/*
 * Human-readable output: tables of jobs and workers, a job's details, and
 * progress lines, all read from the daemon's JSON (docs/http-api.md).
 * Every field is optional here: a missing or mistyped one prints as "-"
 * rather than failing, so the client keeps working while the daemon
 * grows. Text from the daemon is sanitised before it reaches a terminal.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/progress.h"
#include "internal.h"

/* Widest a cell of a table may be; longer text is cut with "...". */
#define CELL_MAX 48
/* Most columns of a table here. */
#define TABLE_COLS 10

void ibpt_fmt_sanitize(const char *s, char *out, size_t size) {
  if (size == 0) return;
  size_t n = strlen(s), o = 0;
  int cut = n >= size;
  size_t keep = cut ? (size > 4 ? size - 4 : size - 1) : n;
  for (size_t i = 0; i < keep; i++) {
    unsigned char c = (unsigned char)s[i];
    out[o++] = (c < 0x20 || c == 0x7f) ? '?' : (char)c;
  }
  if (cut && size > 4) {
    memcpy(out + o, "...", 3);
    o += 3;
  }
  out[o] = '\0';
}

const char *ibpt_fmt_field(const cJSON *obj, const char *key, char *out, size_t size) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
  if (cJSON_IsString(v)) {
    ibpt_fmt_sanitize(v->valuestring, out, size);
  } else if (cJSON_IsNumber(v)) {
    double d = v->valuedouble;
    if (d == floor(d) && fabs(d) < 1e15)
      snprintf(out, size, "%.0f", d);
    else
      snprintf(out, size, "%g", d);
  } else if (cJSON_IsBool(v)) {
    snprintf(out, size, "%s", cJSON_IsTrue(v) ? "yes" : "no");
  } else {
    snprintf(out, size, "-");
  }
  return out;
}

const char *ibpt_fmt_duration(double s, char *out, size_t size) {
  if (!isfinite(s) || s < 0) {
    snprintf(out, size, "-");
  } else if (s < 60) {
    snprintf(out, size, "%.1fs", s);
  } else if (s < 3600) {
    long t = lround(s);
    snprintf(out, size, "%ldm%02lds", t / 60, t % 60);
  } else if (s < 86400) {
    long t = lround(s / 60);
    snprintf(out, size, "%ldh%02ldm", t / 60, t % 60);
  } else if (s < 1e9) {
    long t = lround(s / 3600);
    snprintf(out, size, "%ldd%02ldh", t / 24, t % 24);
  } else {
    snprintf(out, size, "forever");
  }
  return out;
}

const char *ibpt_fmt_rate(double r, char *out, size_t size) {
  static const char *const unit[] = {"", "k", "M", "G", "T", "P"};
  if (!isfinite(r) || r < 0) {
    snprintf(out, size, "-");
    return out;
  }
  int u = 0;
  while (r >= 999.5 && u < 5) {
    r /= 1000;
    u++;
  }
  if (u == 0)
    snprintf(out, size, "%.0f", r);
  else
    snprintf(out, size, "%.3g%s", r, unit[u]);
  return out;
}

/* A number field, or `dflt` when missing or not a finite number. */
static double num(const cJSON *obj, const char *key, double dflt) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
  return cJSON_IsNumber(v) && isfinite(v->valuedouble) ? v->valuedouble : dflt;
}

int ibpt_job_state_final(const char *state) {
  return !strcmp(state, "done") || !strcmp(state, "failed") || !strcmp(state, "cancelled");
}

int ibpt_job_check(const cJSON *job, char *why, size_t size) {
  static const char *const states[] = {"queued",    "preparing", "running", "paused",
                                             "finishing", "done",      "cancelled", "failed"};
  const cJSON *id = cJSON_GetObjectItemCaseSensitive(job, "id");
  const cJSON *st = cJSON_GetObjectItemCaseSensitive(job, "state");
  if (!cJSON_IsObject(job)) {
    snprintf(why, size, "is not a job object");
    return IBPT_EPARSE;
  }
  if (!(cJSON_IsString(id) && id->valuestring[0]) && !cJSON_IsNumber(id)) {
    snprintf(why, size, "has no job \"id\"");
    return IBPT_EPARSE;
  }
  if (!cJSON_IsString(st)) {
    snprintf(why, size, "has no job \"state\"");
    return IBPT_EPARSE;
  }
  for (size_t i = 0; i < sizeof(states) / sizeof(states[0]); i++)
    if (!strcmp(st->valuestring, states[i])) return 0;
  char s[32];
  ibpt_fmt_sanitize(st->valuestring, s, sizeof(s));
  snprintf(why, size, "has an unknown job state \"%s\"", s);
  return IBPT_EPARSE;
}

void ibpt_job_progress(const cJSON *job, ibpt_job_progress_t *p) {
  memset(p, 0, sizeof(*p));
  const cJSON *st = cJSON_GetObjectItemCaseSensitive(job, "state");
  ibpt_fmt_sanitize(cJSON_IsString(st) ? st->valuestring : "?", p->state, sizeof(p->state));
  const cJSON *tech = cJSON_GetObjectItemCaseSensitive(job, "technique");
  ibpt_technique_t t = IBPT_TECHNIQUE_IBPT; /* an older daemon, or a name this client does not know */
  if (cJSON_IsString(tech) && ibpt_technique_parse(tech->valuestring, &t) != 0) t = IBPT_TECHNIQUE_IBPT;
  p->has_pt = t != IBPT_TECHNIQUE_LT;
  p->has_lt = t != IBPT_TECHNIQUE_PT;
  double target = num(job, "spp_target", 0);
  if (target < 0) target = 0;
  p->target_pt = p->has_pt ? target : 0;
  p->target_lt = p->has_lt ? target : 0;
  const cJSON *ratio = cJSON_GetObjectItemCaseSensitive(job, "ratio");
  if (p->has_pt && p->has_lt && cJSON_GetArraySize(ratio) == 2 &&
      cJSON_IsNumber(cJSON_GetArrayItem(ratio, 0)) && cJSON_IsNumber(cJSON_GetArrayItem(ratio, 1))) {
    double a = cJSON_GetArrayItem(ratio, 0)->valuedouble;
    double b = cJSON_GetArrayItem(ratio, 1)->valuedouble;
    if (isfinite(a) && isfinite(b) && a >= 0 && b >= 0 && (a > 0 || b > 0)) {
      double m = a > b ? a : b;
      p->target_pt = ceil(target * a / m);
      p->target_lt = ceil(target * b / m);
      if (a == 0) p->has_pt = 0;
      if (b == 0) p->has_lt = 0;
    }
  }
  p->target_pt = num(job, "spp_target_pt", p->target_pt);
  p->target_lt = num(job, "spp_target_lt", p->target_lt);
  p->spp_pt = num(job, "spp_pt", 0);
  p->spp_lt = num(job, "spp_lt", 0);
  p->rate = num(job, "samples_per_second", -1);
  p->elapsed = num(job, "elapsed_seconds", -1);

  /* The daemon's own figures (the one definition, ibpt/progress.h); for
   * an older daemon the same definition from the counts alone. */
  const cJSON *pr = cJSON_GetObjectItemCaseSensitive(job, "progress");
  if (cJSON_IsNumber(pr) && isfinite(pr->valuedouble)) {
    p->fraction = fmin(fmax(pr->valuedouble, 0), 1);
  } else {
    ibpt_progress_t in;
    memset(&in, 0, sizeof(in));
    in.use[0] = p->has_pt;
    in.use[1] = p->has_lt;
    in.done[0] = p->spp_pt > 0 ? (uint64_t)p->spp_pt : 0;
    in.done[1] = p->spp_lt > 0 ? (uint64_t)p->spp_lt : 0;
    in.target[0] = p->target_pt > 0 ? (uint64_t)p->target_pt : 0;
    in.target[1] = p->target_lt > 0 ? (uint64_t)p->target_lt : 0;
    in.elapsed = p->elapsed > 0 ? p->elapsed : 0;
    in.time_limit = num(job, "time_limit", 0);
    if (!(in.time_limit > 0)) in.time_limit = 0;
    in.done_flag = !strcmp(p->state, "done");
    ibpt_progress_eval_t e;
    ibpt_progress_eval(&in, &e);
    p->fraction = e.fraction;
  }
  /* No ETA of the client's own: the daemon's measured one, or none. */
  const cJSON *eta = cJSON_GetObjectItemCaseSensitive(job, "eta_s");
  if (eta)
    p->eta = cJSON_IsNumber(eta) ? eta->valuedouble : -1;
  else
    p->eta = num(job, "eta_seconds", -1);
  if (ibpt_job_state_final(p->state)) p->eta = -1;
  const cJSON *wf = cJSON_GetObjectItemCaseSensitive(job, "waiting_for");
  if (cJSON_IsString(wf)) ibpt_fmt_sanitize(wf->valuestring, p->waiting, sizeof(p->waiting));
}

/* "12/64" (done of target) or "12" when there is no target; "-" for a
 * pass the job does not run. */
static const char *pass_text(int has, double done, double target, char *out, size_t size) {
  if (!has)
    snprintf(out, size, "-");
  else if (target > 0)
    snprintf(out, size, "%.0f/%.0f", done, target);
  else
    snprintf(out, size, "%.0f", done);
  return out;
}

const char *ibpt_job_progress_line(const ibpt_job_progress_t *p, int bar, char *out,
                                   size_t size) {
  enum { BAR = 30 };
  char b[BAR + 4] = "", pct[8], pt[48], lt[48], rate[16], eta[16];
  double f = p->fraction < 0 ? 0 : fmin(p->fraction, 1.0);
  if (bar) {
    int fill = (int)(f * BAR);
    b[0] = '[';
    for (int i = 0; i < BAR; i++) b[1 + i] = i < fill ? '#' : '-';
    b[BAR + 1] = ']';
    b[BAR + 2] = ' ';
    b[BAR + 3] = '\0';
  }
  if (p->fraction < 0)
    snprintf(pct, sizeof(pct), "  ?%%");
  else
    snprintf(pct, sizeof(pct), "%3d%%", ibpt_progress_percent(f));
  char passes[112] = "";
  if (p->has_pt) {
    snprintf(passes, sizeof(passes), "pt %s",
             pass_text(1, p->spp_pt, p->target_pt, pt, sizeof(pt)));
  }
  if (p->has_lt) {
    size_t o = strlen(passes);
    snprintf(passes + o, sizeof(passes) - o, "%slt %s", o ? "  " : "",
             pass_text(1, p->spp_lt, p->target_lt, lt, sizeof(lt)));
  }
  if (p->waiting[0])
    snprintf(eta, sizeof(eta), "-");
  else
    ibpt_fmt_duration(p->eta, eta, sizeof(eta));
  snprintf(out, size, "%s%s  %s spp  %s samples/s  eta %s  %s%s%s", b, pct, passes,
           ibpt_fmt_rate(p->rate, rate, sizeof(rate)), eta, p->state, p->waiting[0] ? ", waiting for " : "",
           p->waiting);
  return out;
}

/* A table of text cells printed with columns as wide as their widest
 * cell, two spaces apart, the last column unpadded. */
typedef struct {
  int ncols, nrows, cap;
  char (*cells)[TABLE_COLS][CELL_MAX + 1];
} table_t;

/* Adds an empty row: its index, or IBPT_ENOMEM (negative). */
static int table_row(table_t *t) {
  if (t->nrows == t->cap) {
    int c = t->cap ? t->cap * 2 : 16;
    void *p = realloc(t->cells, (size_t)c * sizeof(*t->cells));
    if (p == NULL) return IBPT_ENOMEM;
    t->cells = p;
    t->cap = c;
  }
  memset(t->cells[t->nrows], 0, sizeof(*t->cells));
  return t->nrows++;
}

static void table_set(table_t *t, int row, int col, const char *text) {
  ibpt_fmt_sanitize(text, t->cells[row][col], CELL_MAX + 1);
}

static void table_print(FILE *f, const table_t *t) {
  int w[TABLE_COLS] = {0};
  for (int r = 0; r < t->nrows; r++)
    for (int c = 0; c < t->ncols; c++) {
      int n = (int)strlen(t->cells[r][c]);
      if (n > w[c]) w[c] = n;
    }
  for (int r = 0; r < t->nrows; r++) {
    for (int c = 0; c < t->ncols; c++) {
      if (c == t->ncols - 1)
        fprintf(f, "%s\n", t->cells[r][c]);
      else
        fprintf(f, "%-*s  ", w[c], t->cells[r][c]);
    }
  }
}

static void table_free(table_t *t) { free(t->cells); }

int ibpt_jobs_print_table(FILE *f, const cJSON *reply) {
  const cJSON *jobs = cJSON_GetObjectItemCaseSensitive(reply, "jobs");
  if (!cJSON_IsArray(jobs)) return IBPT_EPARSE;
  if (cJSON_GetArraySize(jobs) == 0) {
    fprintf(f, "no jobs\n");
    return 0;
  }
  static const char *const head[] = {"ID", "NAME", "STATE", "PT SPP", "LT SPP", "SAMPLES/S",
                                     "ETA"};
  table_t t = {7, 0, 0, NULL};
  int r = table_row(&t);
  if (r < 0) return IBPT_ENOMEM;
  for (int c = 0; c < 7; c++) table_set(&t, r, c, head[c]);
  const cJSON *job;
  cJSON_ArrayForEach(job, jobs) {
    if ((r = table_row(&t)) < 0) {
      table_free(&t);
      return IBPT_ENOMEM;
    }
    ibpt_job_progress_t p;
    ibpt_job_progress(job, &p);
    char buf[CELL_MAX + 1];
    table_set(&t, r, 0, ibpt_fmt_field(job, "id", buf, sizeof(buf)));
    table_set(&t, r, 1, ibpt_fmt_field(job, "name", buf, sizeof(buf)));
    table_set(&t, r, 2, p.state);
    table_set(&t, r, 3, pass_text(p.has_pt, p.spp_pt, p.target_pt, buf, sizeof(buf)));
    table_set(&t, r, 4, pass_text(p.has_lt, p.spp_lt, p.target_lt, buf, sizeof(buf)));
    table_set(&t, r, 5,
              strcmp(p.state, "running") ? "-" : ibpt_fmt_rate(p.rate, buf, sizeof(buf)));
    if (p.waiting[0])
      snprintf(buf, sizeof(buf), "waiting for %s", p.waiting);
    else
      ibpt_fmt_duration(p.eta, buf, sizeof(buf));
    table_set(&t, r, 6, buf);
  }
  table_print(f, &t);
  table_free(&t);
  return 0;
}

int ibpt_group_is(const cJSON *reply) {
  const cJSON *kind = cJSON_GetObjectItemCaseSensitive(reply, "kind");
  return cJSON_IsString(kind) && !strcmp(kind->valuestring, "animation");
}

/* A frame's (or the group's) progress as a job's, its passes those with
 * a target or samples (a frame object names no technique). */
static void frame_progress(const cJSON *o, ibpt_job_progress_t *p) {
  ibpt_job_progress(o, p);
  p->has_pt = p->target_pt > 0 || p->spp_pt > 0;
  p->has_lt = p->target_lt > 0 || p->spp_lt > 0;
}

int ibpt_group_print_details(FILE *f, const cJSON *group, char *why, size_t size) {
  const cJSON *frames = cJSON_GetObjectItemCaseSensitive(group, "frames"), *fr;
  if (ibpt_job_check(group, why, size) != 0) return IBPT_EPARSE;
  if (!cJSON_IsArray(frames)) return snprintf(why, size, "has no \"frames\" array"), IBPT_EPARSE;
  cJSON_ArrayForEach(fr, frames) {
    const cJSON *st = cJSON_GetObjectItemCaseSensitive(fr, "state");
    if (!cJSON_IsNumber(cJSON_GetObjectItemCaseSensitive(fr, "frame")) || !cJSON_IsString(st))
      return snprintf(why, size, "has a frame without \"frame\" or \"state\""), IBPT_EPARSE;
  }
  char a[160], b[160], pt[48], lt[48];
  ibpt_job_progress_t p;
  frame_progress(group, &p);
  fprintf(f, "animation %s", ibpt_fmt_field(group, "id", a, sizeof(a)));
  const cJSON *name = cJSON_GetObjectItemCaseSensitive(group, "name");
  if (cJSON_IsString(name) && name->valuestring[0]) fprintf(f, " \"%s\"", ibpt_fmt_field(group, "name", a, sizeof(a)));
  fprintf(f, "\n  state        %s\n", p.state);
  fprintf(f, "  frames       %s..%s: %s of %s done\n", ibpt_fmt_field(group, "frame_first", a, sizeof(a)),
          ibpt_fmt_field(group, "frame_last", b, sizeof(b)), ibpt_fmt_field(group, "frames_done", pt, sizeof(pt)),
          ibpt_fmt_field(group, "frames_total", lt, sizeof(lt)));
  fprintf(f, "  progress     %d%%  ", ibpt_progress_percent(p.fraction < 0 ? 0 : p.fraction));
  if (p.has_pt) fprintf(f, "pt %s spp  ", pass_text(1, p.spp_pt, p.target_pt, pt, sizeof(pt)));
  if (p.has_lt) fprintf(f, "lt %s spp", pass_text(1, p.spp_lt, p.target_lt, lt, sizeof(lt)));
  fprintf(f, "\n  eta          %s\n", ibpt_fmt_duration(p.eta, a, sizeof(a)));
  static const char *const head[] = {"FRAME", "JOB", "STATE", "PROGRESS", "PT SPP", "LT SPP", "ETA"};
  table_t t = {7, 0, 0, NULL};
  int r = table_row(&t);
  if (r < 0) return snprintf(why, size, "out of memory"), IBPT_ENOMEM;
  for (int c = 0; c < 7; c++) table_set(&t, r, c, head[c]);
  cJSON_ArrayForEach(fr, frames) {
    if ((r = table_row(&t)) < 0) {
      table_free(&t);
      return snprintf(why, size, "out of memory"), IBPT_ENOMEM;
    }
    ibpt_job_progress_t q;
    frame_progress(fr, &q);
    char buf[CELL_MAX + 1];
    table_set(&t, r, 0, ibpt_fmt_field(fr, "frame", buf, sizeof(buf)));
    table_set(&t, r, 1, ibpt_fmt_field(fr, "job", buf, sizeof(buf)));
    table_set(&t, r, 2, q.state);
    snprintf(buf, sizeof(buf), "%d%%", ibpt_progress_percent(q.fraction < 0 ? 0 : q.fraction));
    table_set(&t, r, 3, buf);
    table_set(&t, r, 4, pass_text(q.has_pt, q.spp_pt, q.target_pt, buf, sizeof(buf)));
    table_set(&t, r, 5, pass_text(q.has_lt, q.spp_lt, q.target_lt, buf, sizeof(buf)));
    table_set(&t, r, 6, ibpt_fmt_duration(q.eta, buf, sizeof(buf)));
  }
  table_print(f, &t);
  table_free(&t);
  return 0;
}

/* The worker object whose "id" is `id` in a {"workers": [...]} reply. */
static const cJSON *find_worker(const cJSON *workers, const char *id) {
  const cJSON *w;
  cJSON_ArrayForEach(w, cJSON_GetObjectItemCaseSensitive(workers, "workers")) {
    const cJSON *wid = cJSON_GetObjectItemCaseSensitive(w, "id");
    if (cJSON_IsString(wid) && !strcmp(wid->valuestring, id)) return w;
  }
  return NULL;
}

void ibpt_job_print_details(FILE *f, const cJSON *job, const cJSON *workers) {
  char a[160], b[160], c[64];
  ibpt_job_progress_t p;
  ibpt_job_progress(job, &p);
  fprintf(f, "job %s", ibpt_fmt_field(job, "id", a, sizeof(a)));
  const cJSON *name = cJSON_GetObjectItemCaseSensitive(job, "name");
  if (cJSON_IsString(name) && name->valuestring[0])
    fprintf(f, " \"%s\"", ibpt_fmt_field(job, "name", a, sizeof(a)));
  fprintf(f, "\n  state        %s\n", p.state);
  fprintf(f, "  technique    %s", ibpt_fmt_field(job, "technique", a, sizeof(a)));
  const cJSON *ratio = cJSON_GetObjectItemCaseSensitive(job, "ratio");
  if (p.has_pt && p.has_lt && cJSON_GetArraySize(ratio) == 2)
    fprintf(f, " (ratio pt:lt %g:%g)", cJSON_GetArrayItem(ratio, 0)->valuedouble,
            cJSON_GetArrayItem(ratio, 1)->valuedouble);
  /* pt_boost K: PT paths per PT sample where a pixel sees a specular
   * surface first (technique ibpt only; 1 is off). */
  const cJSON *boost = cJSON_GetObjectItemCaseSensitive(job, "pt_boost");
  if (p.has_pt && p.has_lt && cJSON_IsNumber(boost))
    fprintf(f, "\n  pt boost     %s%s", ibpt_fmt_field(job, "pt_boost", a, sizeof(a)),
            boost->valuedouble == 1 ? " (off)" : " PT paths per PT sample where a pixel sees a mirror or glass first");
  fprintf(f, "\n  priority     %s\n", ibpt_fmt_field(job, "priority", a, sizeof(a)));
  fprintf(f, "  resolution   %sx%s\n", ibpt_fmt_field(job, "width", a, sizeof(a)),
          ibpt_fmt_field(job, "height", b, sizeof(b)));
  double limit = num(job, "time_limit", 0);
  if (num(job, "spp_target", 0) > 0) {
    fprintf(f, "  target       %s spp per technique", ibpt_fmt_field(job, "spp_target", a, sizeof(a)));
    if (limit > 0) fprintf(f, ", at most %s", ibpt_fmt_duration(limit, c, sizeof(c)));
  } else {
    /* A time limit only: no sample target (not "0 spp"). */
    fprintf(f, "  target       %s of rendering, no sample target", ibpt_fmt_duration(limit, c, sizeof(c)));
  }
  fprintf(f, "\n");
  char pt[48], lt[48];
  fprintf(f, "  progress     ");
  if (p.fraction >= 0) fprintf(f, "%d%%  ", ibpt_progress_percent(p.fraction));
  if (p.has_pt) fprintf(f, "pt %s spp  ", pass_text(1, p.spp_pt, p.target_pt, pt, sizeof(pt)));
  if (p.has_lt) fprintf(f, "lt %s spp", pass_text(1, p.spp_lt, p.target_lt, lt, sizeof(lt)));
  fprintf(f, "\n  speed        %s samples/s\n", ibpt_fmt_rate(p.rate, a, sizeof(a)));
  fprintf(f, "  elapsed      %s\n", ibpt_fmt_duration(p.elapsed, a, sizeof(a)));
  fprintf(f, "  eta          %s\n", ibpt_fmt_duration(p.eta, a, sizeof(a)));
  if (p.waiting[0]) fprintf(f, "  waiting for  %s (nothing renders it now)\n", p.waiting);
  const cJSON *warns = cJSON_GetObjectItemCaseSensitive(job, "warnings"), *wv;
  cJSON_ArrayForEach(wv, warns) if (cJSON_IsString(wv)) {
    ibpt_fmt_sanitize(wv->valuestring, a, sizeof(a));
    fprintf(f, "  warning      %s\n", a);
  }
  fprintf(f, "  created      %s\n", ibpt_fmt_field(job, "created", a, sizeof(a)));
  const cJSON *err = cJSON_GetObjectItemCaseSensitive(job, "error");
  if (cJSON_IsString(err)) fprintf(f, "  error        %s\n", ibpt_fmt_field(job, "error", a, sizeof(a)));

  const cJSON *devs = cJSON_GetObjectItemCaseSensitive(job, "devices");
  int ndev = cJSON_GetArraySize(devs);
  if (ndev == 0) {
    fprintf(f, "  devices      none\n");
    return;
  }
  int first = 1;
  const cJSON *d;
  cJSON_ArrayForEach(d, devs) {
    const cJSON *wid = cJSON_GetObjectItemCaseSensitive(d, "worker");
    const cJSON *w = cJSON_IsString(wid) ? find_worker(workers, wid->valuestring) : NULL;
    fprintf(f, "  %-12s %s", first ? "devices" : "", ibpt_fmt_field(d, "worker", a, sizeof(a)));
    if (w && cJSON_IsString(cJSON_GetObjectItemCaseSensitive(w, "name")))
      fprintf(f, " (%s)", ibpt_fmt_field(w, "name", b, sizeof(b)));
    fprintf(f, " device %s", ibpt_fmt_field(d, "device", a, sizeof(a)));
    /* The worker's own record of that device: its name and speed. */
    const cJSON *wd = NULL, *x;
    const cJSON *devidx = cJSON_GetObjectItemCaseSensitive(d, "device");
    const cJSON *wdevs = w ? cJSON_GetObjectItemCaseSensitive(w, "devices") : NULL;
    cJSON_ArrayForEach(x, wdevs) {
      const cJSON *xi = cJSON_GetObjectItemCaseSensitive(x, "index");
      if (cJSON_IsNumber(xi) && cJSON_IsNumber(devidx) && xi->valuedouble == devidx->valuedouble)
        wd = x;
    }
    if (wd && cJSON_IsString(cJSON_GetObjectItemCaseSensitive(wd, "name")))
      fprintf(f, " %s", ibpt_fmt_field(wd, "name", b, sizeof(b)));
    fprintf(f, "  role %s", ibpt_fmt_field(d, "role", a, sizeof(a)));
    if (wd)
      fprintf(f, "  %s samples/s",
              ibpt_fmt_rate(num(wd, "samples_per_second", -1), b, sizeof(b)));
    fprintf(f, "\n");
    first = 0;
  }
}

int ibpt_workers_print_table(FILE *f, const cJSON *reply) {
  const cJSON *workers = cJSON_GetObjectItemCaseSensitive(reply, "workers");
  if (!cJSON_IsArray(workers)) return IBPT_EPARSE;
  if (cJSON_GetArraySize(workers) == 0) {
    fprintf(f, "no workers connected\n");
    return 0;
  }
  static const char *const head[] = {"WORKER", "ADDRESS", "DEVICE", "TYPE",      "STATE",
                                     "JOB",    "ROLE",    "SAMPLES/S", "HEARTBEAT"};
  table_t t = {9, 0, 0, NULL};
  int r = table_row(&t);
  if (r < 0) return IBPT_ENOMEM;
  for (int c = 0; c < 9; c++) table_set(&t, r, c, head[c]);
  const cJSON *w;
  cJSON_ArrayForEach(w, workers) {
    char name[CELL_MAX + 1], addr[CELL_MAX + 1], beat[CELL_MAX + 1], buf[CELL_MAX + 1],
        buf2[CELL_MAX + 1];
    const cJSON *nm = cJSON_GetObjectItemCaseSensitive(w, "name");
    ibpt_fmt_field(w, cJSON_IsString(nm) ? "name" : "id", name, sizeof(name));
    /* A drained or disabled worker says so beside its name. */
    const cJSON *adm = cJSON_GetObjectItemCaseSensitive(w, "state");
    if (cJSON_IsString(adm) && strcmp(adm->valuestring, "active") && strlen(name) + 12 < sizeof(name))
      snprintf(name + strlen(name), sizeof(name) - strlen(name), " [%.9s]", adm->valuestring);
    ibpt_fmt_field(w, "address", addr, sizeof(addr));
    int connected = !cJSON_IsFalse(cJSON_GetObjectItemCaseSensitive(w, "connected"));
    double hb = num(w, "last_heartbeat_seconds", -1);
    if (hb >= 0) {
      char d[24];
      snprintf(beat, sizeof(beat), "%s ago", ibpt_fmt_duration(hb, d, sizeof(d)));
    } else {
      snprintf(beat, sizeof(beat), "-");
    }
    const cJSON *devs = cJSON_GetObjectItemCaseSensitive(w, "devices");
    if (cJSON_GetArraySize(devs) == 0) {
      if ((r = table_row(&t)) < 0) goto nomem;
      const char *row[] = {name, addr, "-", "-", connected ? "no devices" : "disconnected",
                           "-",  "-",  "-", beat};
      for (int c = 0; c < 9; c++) table_set(&t, r, c, row[c]);
      continue;
    }
    const cJSON *d;
    cJSON_ArrayForEach(d, devs) {
      if ((r = table_row(&t)) < 0) goto nomem;
      char dev[CELL_MAX + 20], idx[16], dname[CELL_MAX + 1];
      ibpt_fmt_field(d, "index", idx, sizeof(idx));
      ibpt_fmt_field(d, "name", dname, sizeof(dname));
      snprintf(dev, sizeof(dev), "%s %s", idx, dname);
      table_set(&t, r, 0, name);
      table_set(&t, r, 1, addr);
      table_set(&t, r, 2, dev);
      table_set(&t, r, 3, ibpt_fmt_field(d, "type", buf, sizeof(buf)));
      table_set(&t, r, 4, connected ? ibpt_fmt_field(d, "state", buf, sizeof(buf)) : "disconnected");
      table_set(&t, r, 5, ibpt_fmt_field(d, "job", buf, sizeof(buf)));
      table_set(&t, r, 6, ibpt_fmt_field(d, "role", buf, sizeof(buf)));
      table_set(&t, r, 7, ibpt_fmt_rate(num(d, "samples_per_second", -1), buf2, sizeof(buf2)));
      table_set(&t, r, 8, beat);
    }
  }
  table_print(f, &t);
  table_free(&t);
  return 0;
nomem:
  table_free(&t);
  return IBPT_ENOMEM;
}
