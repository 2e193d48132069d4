/*
 * Operations: what an operator needs beside the job API. SIGHUP reloads
 * the token file (a broken file keeps the old tokens; workers whose token
 * is gone are dropped), counters of samples, rays and device time per
 * technique, the HTTP request duration histogram and build info for
 * /metrics, the admin actions on workers (drain, disable, enable), and
 * the tags a job requires, kept in a table of their own
 * (job_require(id, tags)) beside the jobs table of store.c.
 */
#include <sqlite3.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "ibpt/log.h"
#include "internal.h"

/* Upper bounds of the request duration buckets, in seconds: from a cached
 * status answer (well under 1 ms) to a big image encode or upload. */
static const double g_req_bounds[] = {0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
                                      0.1,    0.25,  0.5,    1,     2.5,  5,     10};
#define REQ_BUCKETS (sizeof(g_req_bounds) / sizeof(g_req_bounds[0]))

typedef struct {
  char auth_path[600];
  uv_signal_t sighup;
  uint64_t samples[2], rays[2];
  double device_seconds[2];
  uint64_t req_hist[REQ_BUCKETS + 1]; /* the last: above every bound */
  uint64_t req_count;
  double req_sum;
  uint64_t reloads_ok, reloads_failed;
} ops_t;

static void on_sighup(uv_signal_t *s, int signum) {
  (void)signum;
  ops_reload_tokens(s->data);
}

int ops_init(daemon_t *d, const char *auth_path) {
  ops_t *o = calloc(1, sizeof(*o));
  if (!o) return IBPT_ENOMEM;
  snprintf(o->auth_path, sizeof(o->auth_path), "%s", auth_path);
  d->ops = o;
  /* SIGHUP no longer kills the daemon: it reloads the tokens. */
  uv_signal_init(d->loop, &o->sighup);
  o->sighup.data = d;
  uv_signal_start(&o->sighup, on_sighup, SIGHUP);
  if (d->db &&
      sqlite3_exec(d->db, "CREATE TABLE IF NOT EXISTS job_require(id INTEGER PRIMARY KEY, tags TEXT)", NULL, NULL,
                   NULL) != SQLITE_OK)
    ibpt_log_warn("ibpt-daemon: cannot create the job_require table: %s (tag requirements are not kept)",
                  sqlite3_errmsg(d->db));
  return 0;
}

void ops_close(daemon_t *d) {
  free(d->ops);
  d->ops = NULL;
}

void ops_reload_tokens(daemon_t *d) {
  ops_t *o = d->ops;
  auth_t fresh;
  ibpt_diag_t diag = {{0}};
  if (auth_load(o->auth_path, &fresh, &diag) != 0) {
    o->reloads_failed++;
    ibpt_log_error("ibpt-daemon: SIGHUP: token file not reloaded, keeping the %u tokens in use: %s", d->auth.count,
                   diag.msg);
    return;
  }
  /* Requests only look tokens up on the loop (auth_check returns roles,
   * kept by no one), so the old table can go at once. */
  auth_free(&d->auth);
  d->auth = fresh;
  o->reloads_ok++;
  ibpt_log_info("ibpt-daemon: SIGHUP: reloaded %u tokens from %s", d->auth.count, o->auth_path);
  workers_check_tokens(d);
}

void ops_count_result(daemon_t *d, uint32_t technique, uint64_t samples, uint64_t rays, double seconds) {
  ops_t *o = d->ops;
  if (!o || technique > 1) return;
  o->samples[technique] += samples;
  o->rays[technique] += rays;
  if (seconds > 0) o->device_seconds[technique] += seconds;
}

void ops_count_request(daemon_t *d, double seconds) {
  ops_t *o = d->ops;
  if (!o) return;
  if (!(seconds >= 0)) seconds = 0;
  size_t k = 0;
  while (k < REQ_BUCKETS && seconds > g_req_bounds[k]) k++;
  o->req_hist[k]++;
  o->req_count++;
  o->req_sum += seconds;
}

size_t ops_metrics(daemon_t *d, char *b, size_t cap) {
  ops_t *o = d->ops;
  size_t n = 0;
  if (!o) return 0;
#define OUT(...) n += (size_t)snprintf(b + n, n < cap ? cap - n : 0, __VA_ARGS__)
  OUT("# HELP ibpt_build_info The daemon's version.\n# TYPE ibpt_build_info gauge\n"
      "ibpt_build_info{version=\"%s\"} 1\n", IBPT_VERSION);
  OUT("# HELP ibpt_samples_total Path samples merged (samples per pixel times pixels), by technique.\n"
      "# TYPE ibpt_samples_total counter\n");
  for (int t = 0; t < 2; t++) OUT("ibpt_samples_total{technique=\"%s\"} %llu\n", ibpt_technique_name(t), (unsigned long long)o->samples[t]);
  OUT("# HELP ibpt_rays_total Rays traced for merged results, by technique.\n# TYPE ibpt_rays_total counter\n");
  for (int t = 0; t < 2; t++) OUT("ibpt_rays_total{technique=\"%s\"} %llu\n", ibpt_technique_name(t), (unsigned long long)o->rays[t]);
  OUT("# HELP ibpt_device_seconds_total Device time spent on merged results, by technique.\n"
      "# TYPE ibpt_device_seconds_total counter\n");
  for (int t = 0; t < 2; t++) OUT("ibpt_device_seconds_total{technique=\"%s\"} %.6f\n", ibpt_technique_name(t), o->device_seconds[t]);
  OUT("# HELP ibpt_http_request_duration_seconds Time from a request's arrival to its answer.\n"
      "# TYPE ibpt_http_request_duration_seconds histogram\n");
  uint64_t acc = 0;
  for (size_t k = 0; k < REQ_BUCKETS; k++) {
    acc += o->req_hist[k];
    OUT("ibpt_http_request_duration_seconds_bucket{le=\"%g\"} %llu\n", g_req_bounds[k], (unsigned long long)acc);
  }
  OUT("ibpt_http_request_duration_seconds_bucket{le=\"+Inf\"} %llu\n"
      "ibpt_http_request_duration_seconds_sum %.6f\nibpt_http_request_duration_seconds_count %llu\n",
      (unsigned long long)o->req_count, o->req_sum, (unsigned long long)o->req_count);
  OUT("# HELP ibpt_token_reloads_total Token file reloads on SIGHUP, by outcome.\n"
      "# TYPE ibpt_token_reloads_total counter\n"
      "ibpt_token_reloads_total{outcome=\"ok\"} %llu\nibpt_token_reloads_total{outcome=\"failed\"} %llu\n",
      (unsigned long long)o->reloads_ok, (unsigned long long)o->reloads_failed);
  unsigned state[3] = {0};
  for (worker_t *w = d->workers; w; w = w->next)
    if (w->hello_done && !w->closing && w->admin >= 0 && w->admin <= 2) state[w->admin]++;
  OUT("# HELP ibpt_workers_by_state Connected workers by admin state.\n# TYPE ibpt_workers_by_state gauge\n");
  for (int s = 0; s < 3; s++) OUT("ibpt_workers_by_state{state=\"%s\"} %u\n", worker_admin_name(s), state[s]);
#undef OUT
  return n;
}

/* The tags as one comma-separated string (what ibpt_tags_parse reads). */
static void tags_join(const job_t *j, char *out, size_t cap) {
  size_t n = 0;
  out[0] = '\0';
  for (uint32_t i = 0; i < j->num_require && n < cap; i++)
    n += (size_t)snprintf(out + n, cap - n, "%s%s", i ? "," : "", j->require[i]);
}

void ops_require_join(const job_t *j, char *out, size_t cap) { tags_join(j, out, cap); }

void ops_load_require(daemon_t *d) {
  if (!d->db) return;
  /* Rows of forgotten jobs go first. */
  sqlite3_exec(d->db, "DELETE FROM job_require WHERE id NOT IN (SELECT id FROM jobs)", NULL, NULL, NULL);
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(d->db, "SELECT id, tags FROM job_require", -1, &st, NULL) != SQLITE_OK) return;
  while (sqlite3_step(st) == SQLITE_ROW) {
    job_t *j = job_find(d, (uint64_t)sqlite3_column_int64(st, 0));
    const char *tags = (const char *)sqlite3_column_text(st, 1);
    if (!j) continue;
    ibpt_diag_t diag = {{0}};
    /* Read back as outside bytes: a bad row fails its job (running it
     * anywhere would ignore what its submitter asked for). */
    if (!tags || ibpt_tags_parse(tags, strlen(tags), j->require, &j->num_require, &diag) != 0) {
      char why[600];
      snprintf(why, sizeof(why), "its required tags in the database are not valid: %s", tags ? diag.msg : "missing");
      j->num_require = 0;
      job_fail(d, j, why);
    }
  }
  sqlite3_finalize(st);
}

void ops_job_json(daemon_t *d, const job_t *j, struct cJSON *o) {
  cJSON *req = cJSON_AddArrayToObject(o, "require");
  for (uint32_t i = 0; req && i < j->num_require; i++) cJSON_AddItemToArray(req, cJSON_CreateString(j->require[i]));
  int wants = (j->state == JOB_QUEUED || j->state == JOB_RUNNING) && !j->paused;
  /* Counted for jobs that may still get work only: the event stream
   * builds every job's JSON four times a second. */
  uint32_t n = j->state == JOB_QUEUED || j->state == JOB_RUNNING ? job_eligible_devices(d, j) : 0;
  cJSON_AddNumberToObject(o, "eligible_devices", n);
  if (!wants || n) {
    cJSON_AddNullToObject(o, "waiting");
    return;
  }
  char tags[IBPT_WIRE_MAX_TAGS * IBPT_WIRE_TAG_MAX + 1], why[800];
  tags_join(j, tags, sizeof(tags));
  if (j->num_require)
    snprintf(why, sizeof(why), "no connected, active worker has the tags %s", tags);
  else
    snprintf(why, sizeof(why), "no connected, active worker");
  cJSON_AddStringToObject(o, "waiting", why);
}

typedef struct {
  uint64_t id;
  int admin;
  char name[IBPT_WIRE_NAME_MAX];
  ops_answer_cb cb;
  void *arg;
} worker_action_t;

/* worker_set_admin's answer: the worker's JSON (its state now), or why not. */
static void worker_action_done(daemon_t *d, void *arg, int err, const char *why) {
  worker_action_t *x = arg;
  char msg[512];
  cJSON *o = NULL;
  if (err) {
    snprintf(msg, sizeof(msg), "worker %llu: its %s state could not be stored (nothing changed): sqlite: %.300s",
             (unsigned long long)x->id, worker_admin_name(x->admin), why);
  } else if ((o = cJSON_CreateObject()) != NULL) {
    char sid[32];
    snprintf(sid, sizeof(sid), "%llu", (unsigned long long)x->id);
    cJSON_AddStringToObject(o, "id", sid);
    cJSON_AddStringToObject(o, "name", x->name);
    worker_t *w = worker_find(d, x->id);
    if (w) worker_ops_json(w, o);
    else cJSON_AddStringToObject(o, "state", worker_admin_name(x->admin)); /* gone meanwhile: its name keeps it */
    msg[0] = '\0';
  } else {
    err = IBPT_ENOMEM;
    snprintf(msg, sizeof(msg), "out of memory");
  }
  x->cb(d, x->arg, err, o, msg);
  free(x);
}

int ops_worker_action(daemon_t *d, const char *rest, int post, ops_answer_cb cb, void *arg, char *err, size_t cap) {
  char *end;
  unsigned long long id = strtoull(rest, &end, 10);
  if (end == rest || rest[0] < '0' || rest[0] > '9' || *end != '/') {
    snprintf(err, cap, "worker: \"%.64s\" is not a worker id followed by /drain, /disable or /enable", rest);
    return IBPT_ENOTFOUND;
  }
  worker_admin_t admin;
  if (!strcmp(end, "/drain")) admin = WORKER_DRAINING;
  else if (!strcmp(end, "/disable")) admin = WORKER_DISABLED;
  else if (!strcmp(end, "/enable")) admin = WORKER_ACTIVE;
  else {
    snprintf(err, cap, "path: no route %.64s (drain, disable or enable)", end);
    return IBPT_ENOTFOUND;
  }
  if (!post) {
    snprintf(err, cap, "method: %s takes POST", end + 1);
    return IBPT_EMETHOD;
  }
  worker_t *w = worker_find(d, id);
  if (!w) {
    snprintf(err, cap, "worker %llu: no such worker connected", id);
    return IBPT_ENOTFOUND;
  }
  worker_action_t *x = calloc(1, sizeof(*x));
  if (x) {
    *x = (worker_action_t){.id = id, .admin = (int)admin, .cb = cb, .arg = arg};
    snprintf(x->name, sizeof(x->name), "%s", w->name);
  }
  if (!x || worker_set_admin(d, w, admin, worker_action_done, x) != 0) {
    free(x);
    snprintf(err, cap, "out of memory");
    return IBPT_ENOMEM;
  }
  return 0;
}
