/*
 * Operating the farm (issue 12, item 7), on a real daemon and two real
 * workers (PoCL):
 *  - farm: worker tags in HELLO and /api/v1/workers; a job that requires
 *    tags runs only on workers having them (exact counts, the other
 *    worker handed nothing), one no worker can take says so; a worker
 *    drained finishes its assignments and gets no new ones, a worker
 *    disabled has its assignments taken back at once and gets none until
 *    enabled (exact counts in both); the state follows the worker's name
 *    across a reconnect; admin only. SIGHUP reloads the token file: a new
 *    token works, a removed one gets 401, a broken file keeps the old
 *    tokens and says why, and a connected worker whose token is removed
 *    is dropped and exits 3 with the reason. The tag list parser and
 *    HELLO's tags[] are strict. Every line the daemon and the workers
 *    logged (--log-format json) is a JSON object with ts, level and msg.
 *  - promtool: the daemon's and a worker's /metrics pass Debian's
 *    `promtool check metrics` (skipped, 77, only where promtool is
 *    absent); samples per technique are exact; no label takes a job id;
 *    the worker's /healthz follows its connection.
 */
#include "farm_util.h"
#include "ibpt/log.h"
#include "ibpt/protocol.h"
#include "render_util.h"
#include "test_util.h"

#define SIZE 32
/* Samples per pixel of the jobs during which a worker is drained or
 * disabled: enough that most of the job is left when that happens. */
#define SPP_LONG 1500
#define STR_(x) #x
#define STR(x) STR_(x)

static farm_fixture_t g_f;
static char g_daemon_bin[512], g_worker_bin[512];

/* Every daemon of this test logs JSON lines, debug ones too. */
static char *const g_daemon_opts[] = {"--log-format", "json", "--log-level", "debug", NULL};
/* The workers: wa (PoCL device 0) and wb (device 1) with their tags, wm
 * (device 0) with a /metrics listener on a port of its choosing; logs in
 * DIR/worker0.log, DIR/worker1.log. */
static char *const g_wa_opts[] = {"--log-format", "json", "--tag", "gpu,a100", NULL};
static char *const g_wb_opts[] = {"--log-format", "json", "--tag", "cpu", NULL};
static char *const g_wm_opts[] = {"--log-format", "json", "--tag", "gpu", "--metrics", "127.0.0.1:0", NULL};

/* The connected worker named `name` in /api/v1/workers (the caller frees
 * *all), waiting up to `secs` for it. */
static const cJSON *worker_get(const char *name, double secs, cJSON **all) {
  return farm_worker_get(g_f.d.http, name, secs, all);
}

static double worker_num(const char *name, const char *key) {
  cJSON *all;
  const cJSON *w = worker_get(name, 60, &all);
  ASSERT(w != NULL);
  double v = farm_num(w, key);
  cJSON_Delete(all);
  return v;
}

static char *submit(const char *extra) {
  char q[300];
  snprintf(q, sizeof(q), "seed=5&width=%d&height=%d&%s", SIZE, SIZE, extra);
  return farm_fixture_submit(&g_f, q);
}

static cJSON *job_wait(const char *id, double secs, int (*pred)(const cJSON *)) {
  double t0 = farm_now();
  for (;;) {
    cJSON *j = farm_job_get(g_f.d.http, id);
    if (j && pred(j)) return j;
    cJSON_Delete(j);
    ASSERT(farm_now() - t0 < secs);
    usleep(100000);
  }
}

static int is_over(const cJSON *j) {
  const char *s = farm_str(j, "state");
  return !strcmp(s, "done") || !strcmp(s, "failed") || !strcmp(s, "cancelled");
}

/* The job ended done with exactly `spp` samples per pixel of each pass. */
static void expect_exact(const char *id, int spp) {
  cJSON *j = job_wait(id, 600, is_over);
  if (strcmp(farm_str(j, "state"), "done")) fprintf(stderr, "job %s: %s %s\n", id, farm_str(j, "state"), farm_str(j, "error"));
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT((int)farm_num(j, "spp_pt"), spp);
  ASSERT_EQ_INT((int)farm_num(j, "spp_lt"), spp);
  cJSON_Delete(j);
}

/* Whether the job of `spp` samples per pixel has most of them still to
 * do (so that what follows is seen on a job that goes on). */
static int is_early(const char *id, int spp) {
  cJSON *j = farm_job_get(g_f.d.http, id);
  ASSERT(j != NULL);
  double done = farm_num(j, "spp_pt") + farm_num(j, "spp_lt");
  cJSON_Delete(j);
  if (done > spp) printf("job %s: %g of %d samples per pixel done already: a job four times longer\n", id, done, 2 * spp);
  return done <= spp;
}

static long post(const char *path, cJSON **out) {
  char url[400];
  snprintf(url, sizeof(url), "http://%s%s", g_f.d.http, path);
  farm_buf_t b;
  long st = farm_http("POST", url, NULL, NULL, 0, &b);
  if (out) *out = b.data ? cJSON_Parse(b.data) : NULL;
  free(b.data);
  return st;
}

static long get_status(const char *path, const char *token) {
  const char *saved = g_farm_token;
  g_farm_token = token;
  char url[400];
  snprintf(url, sizeof(url), "http://%s%s", g_f.d.http, path);
  farm_buf_t b;
  long st = farm_http("GET", url, NULL, NULL, 0, &b);
  free(b.data);
  g_farm_token = saved;
  return st;
}

static long worker_action(const char *name, const char *action, cJSON **out) {
  char id[32], path[128];
  cJSON *all;
  const cJSON *w = worker_get(name, 60, &all);
  ASSERT(w != NULL);
  snprintf(id, sizeof(id), "%s", farm_str(w, "id"));
  cJSON_Delete(all);
  snprintf(path, sizeof(path), "/api/v1/workers/%s/%s", id, action);
  return post(path, out);
}

/* Class: the tag grammar, the list parser and HELLO's tags[] (strict). */
static void test_tag_parsing(void) {
  char tags[IBPT_WIRE_MAX_TAGS][IBPT_WIRE_TAG_MAX];
  uint32_t n;
  ASSERT_EQ_INT(ibpt_tags_parse("gpu,a100", 8, tags, &n, NULL), 0);
  ASSERT_EQ_INT((int)n, 2);
  ASSERT(!strcmp(tags[1], "a100"));
  const char *bad[] = {"", ",", "gpu,", ",gpu", "GPU", "-gpu", "gp u", "gpu,gpu", "a,b,c,d,e,f,g,h,i,j,k,l,m,n,o,p,q",
                       "abcdefghijklmnopqrstuvwxyz012345"};
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    ibpt_diag_t diag = {{0}};
    ASSERT(ibpt_tags_parse(bad[i], strlen(bad[i]), tags, &n, &diag) == IBPT_EINVAL);
    ASSERT(diag.msg[0]);
  }
  ASSERT_EQ_INT(ibpt_tags_parse("abcdefghijklmnopqrstuvwxyz01234", 31, tags, &n, NULL), 0);
  /* HELLO: tags round-trip; absent is none; bad entries are refused. */
  static ibpt_msg_hello_t m, back;
  memset(&m, 0, sizeof(m));
  snprintf(m.name, sizeof(m.name), "w");
  snprintf(m.token, sizeof(m.token), "t");
  m.protocol = IBPT_WIRE_VERSION;
  m.num_devices = 1;
  snprintf(m.devices[0].name, sizeof(m.devices[0].name), "d");
  snprintf(m.devices[0].vendor, sizeof(m.devices[0].vendor), "v");
  snprintf(m.devices[0].type, sizeof(m.devices[0].type), "gpu");
  m.num_tags = 2;
  snprintf(m.tags[0], IBPT_WIRE_TAG_MAX, "gpu");
  snprintf(m.tags[1], IBPT_WIRE_TAG_MAX, "a100");
  ibpt_buf_t frame;
  ASSERT_EQ_INT(ibpt_msg_hello_encode(&m, &frame), 0);
  ibpt_frame_t f;
  memset(&f, 0, sizeof(f));
  f.type = IBPT_MSG_HELLO;
  f.header = frame.base + IBPT_WIRE_FRAME_HEADER;
  f.header_len = (uint32_t)(frame.len - IBPT_WIRE_FRAME_HEADER);
  ASSERT_EQ_INT(ibpt_msg_hello_decode(&f, &back, NULL), 0);
  ASSERT_EQ_INT((int)back.num_tags, 2);
  ASSERT(!strcmp(back.tags[1], "a100"));
  free(frame.base);
  snprintf(m.tags[1], IBPT_WIRE_TAG_MAX, "A100");
  ASSERT_EQ_INT(ibpt_msg_hello_encode(&m, &frame), IBPT_EINVAL);
  const char *headers[] = {
      "{\"name\":\"w\",\"token\":\"t\",\"protocol\":1,\"devices\":[],\"scenes\":[],\"tags\":\"gpu\"}",
      "{\"name\":\"w\",\"token\":\"t\",\"protocol\":1,\"devices\":[],\"scenes\":[],\"tags\":[\"GPU\"]}",
      "{\"name\":\"w\",\"token\":\"t\",\"protocol\":1,\"devices\":[],\"scenes\":[],\"tags\":[1]}",
      "{\"name\":\"w\",\"token\":\"t\",\"protocol\":1,\"devices\":[],\"scenes\":[],\"tags\":[\"a\",\"a\"]}",
      ("{\"name\":\"w\",\"token\":\"t\",\"protocol\":1,\"devices\":[],\"scenes\":[],\"tags\":[\"a\",\"b\",\"c\",\"d\","
       "\"e\",\"f\",\"g\",\"h\",\"i\",\"j\",\"k\",\"l\",\"m\",\"n\",\"o\",\"p\",\"q\"]}"),
  };
  for (size_t i = 0; i < sizeof(headers) / sizeof(headers[0]); i++) {
    ibpt_diag_t diag = {{0}};
    f.header = headers[i];
    f.header_len = (uint32_t)strlen(headers[i]);
    ASSERT_EQ_INT(ibpt_msg_hello_decode(&f, &back, &diag), IBPT_EPARSE);
    ASSERT_STR_CONTAINS(diag.msg, "tags");
  }
  const char *none = "{\"name\":\"w\",\"token\":\"t\",\"protocol\":1,\"devices\":[],\"scenes\":[]}";
  f.header = none;
  f.header_len = (uint32_t)strlen(none);
  ASSERT_EQ_INT(ibpt_msg_hello_decode(&f, &back, NULL), 0);
  ASSERT_EQ_INT((int)back.num_tags, 0);
  printf("tags: list parser and HELLO tags[] strict, absent tags accepted\n");
}

/* Class: a log line that does not parse (quotes, control characters or
 * bytes that are not UTF-8 in a message), or without its time and level. */
static void test_log_format(void) {
  const char *msgs[] = {"job 4 done: 64 PT + 64 LT spp\n", "a \"quoted\" \\ name\twith\ncontrol \x01 bytes",
                        "not utf-8: \xff\xfe \xc3( end", ""};
  ibpt_log_fields_t f = {.job = 4, .worker = 7, .assignment = 123456789012345ull, .device_plus1 = IBPT_LOG_DEVICE(0),
                         .peer = "w\"1\n"};
  for (size_t i = 0; i < sizeof(msgs) / sizeof(msgs[0]); i++) {
    char line[10000];
    size_t n = ibpt_log_format(line, sizeof(line), 1, "ibpt-daemon", IBPT_LOG_WARN, 1797443252123ull, i ? &f : NULL,
                               msgs[i]);
    ASSERT(n == strlen(line) && n > 0 && line[n - 1] == '\n' && strchr(line, '\n') == line + n - 1);
    cJSON *o = cJSON_Parse(line);
    ASSERT(o != NULL);
    ASSERT(!strcmp(farm_str(o, "ts"), "2026-12-16T17:47:32.123Z"));
    ASSERT(!strcmp(farm_str(o, "level"), "warn"));
    ASSERT(!strcmp(farm_str(o, "prog"), "ibpt-daemon"));
    const cJSON *m = cJSON_GetObjectItemCaseSensitive(o, "msg");
    ASSERT(cJSON_IsString(m));
    if (i == 0) ASSERT(!strcmp(m->valuestring, "job 4 done: 64 PT + 64 LT spp")); /* its newline is the line's */
    if (i == 1) ASSERT(!strcmp(m->valuestring, msgs[1]));
    if (i) {
      ASSERT_EQ_INT((int)farm_num(o, "job"), 4);
      ASSERT_EQ_INT((int)farm_num(o, "worker"), 7);
      ASSERT(farm_num(o, "assignment") == 123456789012345.0);
      ASSERT_EQ_INT((int)farm_num(o, "device"), 0);
      ASSERT(!strcmp(farm_str(o, "peer"), "w\"1\n"));
    }
    cJSON_Delete(o);
    n = ibpt_log_format(line, sizeof(line), 0, "ibpt-worker", IBPT_LOG_ERROR, 1797443252123ull, i ? &f : NULL, msgs[i]);
    ASSERT(strchr(line, '\n') == line + n - 1);
    ASSERT(!strncmp(line, "2026-12-16T17:47:32.123Z error ibpt-worker: ", 44));
    if (i) ASSERT_STR_CONTAINS(line, " job=4 worker=7 assignment=123456789012345 device=0");
  }
  /* Levels and formats: unknown ones refused, nothing changed. */
  ASSERT_EQ_INT(ibpt_log_setup(NULL, "xml", NULL), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_log_setup(NULL, NULL, "verbose"), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_log_setup("t", "json", "warn"), 0);
  ASSERT(ibpt_log_enabled(IBPT_LOG_WARN) && !ibpt_log_enabled(IBPT_LOG_INFO));
  ASSERT_EQ_INT(ibpt_log_setup(NULL, "text", "info"), 0);
  printf("log: JSON lines parse whatever the message holds, text lines stay one line, levels filter\n");
}

static int has_tag(const cJSON *w, const char *tag) {
  const cJSON *t;
  cJSON_ArrayForEach(t, cJSON_GetObjectItemCaseSensitive(w, "tags")) if (cJSON_IsString(t) && !strcmp(t->valuestring, tag)) return 1;
  return 0;
}

/* The job says it waits for a worker with a100 and cpu. */
static int says_no_worker_has_both(const cJSON *j) { return strstr(farm_str(j, "waiting"), "a100,cpu") != NULL; }

/* Class: a job's work handed to a worker without the tags it requires,
 * or a job no worker can take that says nothing. */
static void test_require(void) {
  cJSON *all;
  const cJSON *w = worker_get("wa", 300, &all);
  ASSERT(w != NULL);
  ASSERT(has_tag(w, "gpu") && has_tag(w, "a100") && !has_tag(w, "cpu"));
  ASSERT(!strcmp(farm_str(w, "state"), "active"));
  cJSON_Delete(all);
  ASSERT((w = worker_get("wb", 300, &all)) != NULL);
  ASSERT(has_tag(w, "cpu") && !has_tag(w, "gpu"));
  cJSON_Delete(all);
  double b0 = worker_num("wb", "assignments_issued");

  char *id = submit("spp=48&require=gpu");
  expect_exact(id, 48);
  cJSON *j = farm_job_get(g_f.d.http, id);
  const cJSON *req = cJSON_GetObjectItemCaseSensitive(j, "require");
  ASSERT(cJSON_GetArraySize(req) == 1 && !strcmp(cJSON_GetArrayItem(req, 0)->valuestring, "gpu"));
  cJSON_Delete(j);
  ASSERT(worker_num("wa", "assignments_issued") > 0);
  ASSERT_EQ_INT((int)worker_num("wb", "assignments_issued"), (int)b0);
  free(id);

  /* No worker has both: it waits, and says why. */
  id = submit("spp=16&require=a100,cpu");
  j = job_wait(id, 120, says_no_worker_has_both); /* once the scheduler looked (a loaded machine: seconds) */
  ASSERT(!strcmp(farm_str(j, "state"), "queued"));
  ASSERT_EQ_INT((int)farm_num(j, "eligible_devices"), 0);
  ASSERT_STR_CONTAINS(farm_str(j, "waiting"), "a100,cpu");
  ASSERT(!strcmp(farm_str(j, "waiting_for"), "workers")); /* and no ETA */
  ASSERT(cJSON_IsNull(cJSON_GetObjectItemCaseSensitive(j, "eta_s")));
  ASSERT_EQ_INT((int)(farm_num(j, "spp_pt") + farm_num(j, "spp_lt")), 0);
  cJSON_Delete(j);
  /* The requirement is kept across a restart (on the same ports). */
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  j = NULL;
  for (int i = 0; i < 600 && !(j = farm_job_get(g_f.d.http, id)); i++) usleep(100000);
  ASSERT(j != NULL);
  req = cJSON_GetObjectItemCaseSensitive(j, "require");
  ASSERT(cJSON_GetArraySize(req) == 2 && !strcmp(cJSON_GetArrayItem(req, 1)->valuestring, "cpu"));
  cJSON_Delete(j);
  ASSERT(worker_get("wa", 300, &all) != NULL);
  cJSON_Delete(all);
  ASSERT(worker_get("wb", 300, &all) != NULL);
  cJSON_Delete(all);
  j = job_wait(id, 120, says_no_worker_has_both);
  ASSERT(!strcmp(farm_str(j, "state"), "queued"));
  ASSERT_EQ_INT((int)(farm_num(j, "spp_pt") + farm_num(j, "spp_lt")), 0);
  cJSON_Delete(j);
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/cancel", id);
  ASSERT_EQ_INT(post(path, NULL), 200);
  free(id);

  /* Bad requirements: 400 naming require. */
  const char *bad[] = {"require=GPU", "require=gpu,,x", "require=", "require=a,a"};
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    char url[400];
    snprintf(url, sizeof(url), "http://%s/api/v1/jobs?spp=4&%s", g_f.d.http, bad[i]);
    farm_buf_t b;
    ASSERT_EQ_INT(farm_http("POST", url, "application/json", "{}", 2, &b), 400);
    ASSERT_STR_CONTAINS(b.data, "require");
    free(b.data);
  }
  printf("require: gpu job exact on the gpu worker only (the cpu worker handed nothing); an untakeable job waits and says "
         "why, its requirement kept across a restart\n");
}

/* Submits a job of `spp` and, once worker `name` has been handed a part
 * of it, POSTs `action` on that worker: 200, its state then `state` (the
 * reply in *r; the caller deletes it). Returns the job's id. */
static char *submit_and_act(int spp, const char *name, const char *action, const char *state, cJSON **r) {
  char q[32];
  snprintf(q, sizeof(q), "spp=%d", spp);
  char *id = submit(q);
  double issued = worker_num(name, "assignments_issued");
  for (int i = 0; i < 3000 && worker_num(name, "assignments_issued") == issued; i++) usleep(100000);
  ASSERT_EQ_INT(worker_action(name, action, r), 200);
  ASSERT(!strcmp(farm_str(*r, "state"), state));
  return id;
}

/* Class: a drained worker handed new work, a disabled one keeping or
 * getting work, a state lost on reconnect, or counts off after either. */
static void test_drain_disable(void) {
  /* Roles: a submit token may not. */
  char sub[128];
  ASSERT_EQ_INT(farm_new_token(g_f.daemon_bin, "submitter", "submit", g_f.auth, sub), 0);
  kill(g_f.d.pid, SIGHUP);
  for (int i = 0; i < 600 && get_status("/api/v1/jobs", sub) != 200; i++) usleep(100000);
  const char *saved = g_farm_token;
  g_farm_token = sub;
  ASSERT_EQ_INT(worker_action("wa", "drain", NULL), 403);
  g_farm_token = saved;
  ASSERT_EQ_INT(post("/api/v1/workers/999999/drain", NULL), 404);
  ASSERT_EQ_INT(post("/api/v1/workers/1/frobnicate", NULL), 404);
  ASSERT_EQ_INT(get_status("/api/v1/workers/1/drain", g_f.token), 405);

  /* Drain wa while it renders: its in-flight work finishes, then nothing.
   * The job is long enough that most of it is left when wa is drained
   * (checked), so an active wa would have been handed more; on a machine
   * fast enough to do most of it first, a job four times longer. */
  cJSON *r;
  char *id = NULL;
  int spp = SPP_LONG;
  for (int tries = 0;; tries++, spp *= 4) {
    ASSERT(tries < 4);
    id = submit_and_act(spp, "wa", "drain", "draining", &r);
    cJSON_Delete(r);
    if (is_early(id, spp)) break;
    expect_exact(id, spp);
    free(id);
    ASSERT_EQ_INT(worker_action("wa", "enable", NULL), 200);
  }
  for (int i = 0; i < 3000 && worker_num("wa", "assignments_in_flight") > 0; i++) usleep(100000);
  ASSERT_EQ_INT((int)worker_num("wa", "assignments_in_flight"), 0);
  double drained = worker_num("wa", "assignments_issued");
  expect_exact(id, spp);
  ASSERT_EQ_INT((int)worker_num("wa", "assignments_issued"), (int)drained);
  free(id);
  ASSERT_EQ_INT(worker_action("wa", "enable", &r), 200);
  ASSERT(!strcmp(farm_str(r, "state"), "active"));
  cJSON_Delete(r);
  printf("drain: wa finished its assignments, got none more (%g issued), job exact\n", drained);

  /* Disable wb while it renders: its work is taken back at once (the
   * job, again, with most of it left). */
  double disabled = 0;
  for (int tries = 0, spp_d = SPP_LONG;; tries++, spp_d *= 4) {
    ASSERT(tries < 4);
    id = submit_and_act(spp_d, "wb", "disable", "disabled", &r);
    ASSERT_EQ_INT((int)farm_num(r, "assignments_in_flight"), 0);
    disabled = farm_num(r, "assignments_issued");
    cJSON_Delete(r);
    int early = is_early(id, spp_d);
    expect_exact(id, spp_d);
    ASSERT_EQ_INT((int)worker_num("wb", "assignments_issued"), (int)disabled);
    free(id);
    if (early) break;
    ASSERT_EQ_INT(worker_action("wb", "enable", NULL), 200);
  }

  /* The state follows the name across a reconnect. */
  ASSERT_EQ_INT(farm_fixture_stop_worker(&g_f, 1, SIGTERM), 0);
  farm_fixture_start_worker(&g_f, 1);
  cJSON *all;
  const cJSON *w = NULL;
  for (int i = 0; i < 1200; i++) {
    w = worker_get("wb", 60, &all);
    if (w && farm_num(w, "assignments_issued") == 0) break; /* the new connection */
    cJSON_Delete(all);
    all = NULL;
    usleep(100000);
  }
  ASSERT(w != NULL && all != NULL);
  ASSERT(!strcmp(farm_str(w, "state"), "disabled"));
  cJSON_Delete(all);
  ASSERT_EQ_INT(worker_action("wb", "enable", NULL), 200);
  printf("disable: wb's work taken back at once (%g issued, none after), job exact; still disabled after a reconnect\n",
         disabled);
}

/* Rewrites the auth file keeping the tokens whose name is not `drop`. */
static void auth_drop(const char *drop) {
  farm_buf_t b;
  ASSERT(farm_read_file(g_f.auth, &b) == 0);
  cJSON *root = cJSON_Parse(b.data);
  free(b.data);
  cJSON *list = cJSON_GetObjectItemCaseSensitive(root, "tokens");
  for (int i = cJSON_GetArraySize(list) - 1; i >= 0; i--)
    if (!strcmp(farm_str(cJSON_GetArrayItem(list, i), "name"), drop)) cJSON_DeleteItemFromArray(list, i);
  char *text = cJSON_Print(root);
  char tmp[320];
  snprintf(tmp, sizeof(tmp), "%s.new", g_f.auth);
  FILE *f = fopen(tmp, "w");
  fputs(text, f);
  fclose(f);
  ASSERT(rename(tmp, g_f.auth) == 0);
  free(text);
  cJSON_Delete(root);
}

/* Waits up to 60 s for the log DIR/`file` to contain `needle` (a line the
 * daemon or a worker writes once it acted, after the action answered). */
static int log_has(const char *file, const char *needle) {
  char path[400];
  snprintf(path, sizeof(path), "%s/%s", g_f.dir, file);
  return farm_wait_file_has(path, needle, 60);
}

/* Class: tokens fixed at start (SIGHUP killing the daemon), a removed
 * token still let in, a broken file losing every token, a revoked worker
 * staying connected or retrying forever. */
static void test_reload(void) {
  char fresh[128];
  ASSERT_EQ_INT(farm_new_token(g_f.daemon_bin, "late", "read", g_f.auth, fresh), 0);
  ASSERT_EQ_INT((int)get_status("/api/v1/jobs", fresh), 401);
  kill(g_f.d.pid, SIGHUP);
  int st = 0;
  for (int i = 0; i < 600 && (st = (int)get_status("/api/v1/jobs", fresh)) != 200; i++) usleep(100000);
  ASSERT_EQ_INT(st, 200);
  auth_drop("late");
  kill(g_f.d.pid, SIGHUP);
  for (int i = 0; i < 600 && (st = (int)get_status("/api/v1/jobs", fresh)) != 401; i++) usleep(100000);
  ASSERT_EQ_INT(st, 401);
  ASSERT_EQ_INT((int)get_status("/api/v1/jobs", g_f.token), 200);
  /* A broken file: the tokens in use stay, and the log says why. */
  farm_buf_t keep;
  ASSERT(farm_read_file(g_f.auth, &keep) == 0);
  FILE *f = fopen(g_f.auth, "w");
  fputs("{\"tokens\": [{\"name\": \"x\"", f);
  fclose(f);
  kill(g_f.d.pid, SIGHUP);
  ASSERT(log_has("daemon.log", "token file not reloaded"));
  ASSERT_EQ_INT((int)get_status("/api/v1/jobs", g_f.token), 200);
  ASSERT(waitpid(g_f.d.pid, NULL, WNOHANG) == 0); /* SIGHUP did not kill it */
  f = fopen(g_f.auth, "w");
  fwrite(keep.data, 1, keep.len, f);
  fclose(f);
  free(keep.data);
  /* The workers' token removed: connected workers are dropped, and exit
   * 3 with the reason when their reconnect is refused. */
  auth_drop("workers");
  kill(g_f.d.pid, SIGHUP);
  ASSERT_EQ_INT(farm_wait_exit(g_f.w[1], 60), 3);
  g_f.w[1] = 0;
  ASSERT(log_has("worker1.log", "refused by the daemon"));
  ASSERT(log_has("worker1.log", "authentication failed"));
  ASSERT(log_has("daemon.log", "its token was removed"));
  printf("SIGHUP: new token in, removed token 401, broken file kept the old tokens, revoked worker dropped and exited 3\n");
}

/* Class: a log line of the daemon or a worker without a timestamp and a
 * level, or one that is not JSON under --log-format json. Checks every
 * line of `file`; counts lines with a job and with a worker field. */
static int g_image_lines; /* the daemon's "image of job" lines of made images */

static void check_json_log(const char *file, int *with_job, int *with_worker) {
  farm_buf_t b;
  char path[400];
  snprintf(path, sizeof(path), "%s/%s", g_f.dir, file);
  ASSERT(farm_read_file(path, &b) == 0 && b.data);
  int lines = 0;
  for (char *line = b.data, *next; line && *line; line = next) {
    next = strchr(line, '\n');
    if (next) *next++ = '\0';
    if (!*line) continue;
    lines++;
    cJSON *o = cJSON_Parse(line);
    if (!o) fprintf(stderr, "%s: not a JSON line: %s\n", file, line);
    ASSERT(o != NULL);
    const char *ts = farm_str(o, "ts"), *level = farm_str(o, "level");
    int y, mo, dd, h, mi, sec, ms;
    char z = 0;
    ASSERT(strlen(ts) == 24 && sscanf(ts, "%4d-%2d-%2dT%2d:%2d:%2d.%3d%c", &y, &mo, &dd, &h, &mi, &sec, &ms, &z) == 8 &&
           z == 'Z' && y >= 2024 && mo >= 1 && mo <= 12);
    ASSERT(!strcmp(level, "error") || !strcmp(level, "warn") || !strcmp(level, "info") || !strcmp(level, "debug"));
    ASSERT(cJSON_IsString(cJSON_GetObjectItemCaseSensitive(o, "msg")));
    ASSERT(!strncmp(farm_str(o, "prog"), "ibpt-", 5));
    /* An image written or encoded is no error (it was logged as one). */
    const char *msg = farm_str(o, "msg");
    if (!strncmp(msg, "image of job ", 13) && !strstr(msg, "in the pool, 0 bytes")) {
      if (!strcmp(level, "error")) fprintf(stderr, "%s: an image that was made, logged as an error: %s\n", file, msg);
      ASSERT(strcmp(level, "error") != 0);
      g_image_lines++;
    }
    *with_job += cJSON_IsNumber(cJSON_GetObjectItemCaseSensitive(o, "job"));
    *with_worker += cJSON_IsNumber(cJSON_GetObjectItemCaseSensitive(o, "worker"));
    cJSON_Delete(o);
  }
  free(b.data);
  ASSERT(lines > 0);
}

static void test_json_logs(void) {
  int job = 0, worker = 0, wjob = 0, wworker = 0;
  check_json_log("daemon.log", &job, &worker);
  ASSERT(job > 0 && worker > 0);
  ASSERT(g_image_lines > 0); /* the jobs' final images */
  check_json_log("worker0.log", &wjob, &wworker); /* wa */
  check_json_log("worker1.log", &wjob, &wworker); /* wb */
  printf("logs: every line of the daemon and the workers is JSON with ts, level, prog, msg (%d with a job, %d with "
         "a worker)\n", job, worker);
}

static int run_farm(void) {
  test_tag_parsing();
  test_log_format();
  ASSERT_EQ_INT(farm_fixture_start_with(&g_f, "ops", g_daemon_bin, g_worker_bin, g_daemon_opts), 0);
  farm_fixture_worker_setup(&g_f, 0, "0", "wa", g_wa_opts);
  farm_fixture_worker_setup(&g_f, 1, "1", "wb", g_wb_opts);
  farm_fixture_start_workers(&g_f);
  test_require();
  test_drain_disable();
  test_reload();
  farm_fixture_stop_workers(&g_f); /* wa was refused with wb (exit 3): its status is not this test's */
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  test_json_logs();
  return 0;
}

/* The value of the sample `series` (its whole name with labels) in a
 * Prometheus text, or -1. */
static double metric(const char *text, const char *series) {
  size_t n = strlen(series);
  for (const char *p = text; p && *p; p = strchr(p, '\n'), p = p ? p + 1 : NULL)
    if (!strncmp(p, series, n) && p[n] == ' ') return atof(p + n + 1);
  return -1;
}

/* promtool check metrics on a text; its exit status (its output shown). */
static int promtool_check(const char *text, const char *what) {
  char path[400], cmd[900];
  snprintf(path, sizeof(path), "%s/%s.prom", g_f.dir, what);
  FILE *f = fopen(path, "w");
  fputs(text, f);
  fclose(f);
  snprintf(cmd, sizeof(cmd), "promtool check metrics < '%s' 2>&1", path);
  FILE *p = popen(cmd, "r");
  char line[512];
  while (p && fgets(line, sizeof(line), p)) fprintf(stderr, "promtool (%s): %s", what, line);
  int st = p ? pclose(p) : -1;
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

/* Class: metrics Prometheus cannot ingest or lint, labels that grow with
 * the jobs ever submitted, counts that do not add up, a worker that
 * looks healthy while not connected. */
static int run_promtool(void) {
  if (system("command -v promtool > /dev/null 2>&1") != 0) {
    printf("promtool is not installed (Debian package prometheus): skipped\n");
    return TEST_SKIP_CODE;
  }
  ASSERT_EQ_INT(farm_fixture_start_with(&g_f, "ops", g_daemon_bin, g_worker_bin, g_daemon_opts), 0);
  farm_fixture_worker_setup(&g_f, 0, "0", "wm", g_wm_opts);
  farm_fixture_start_worker(&g_f, 0);
  char addr[128] = "";
  for (int i = 0; i < 600 && !addr[0]; i++) {
    farm_buf_t b;
    char path[400];
    snprintf(path, sizeof(path), "%s/worker0.log", g_f.dir);
    if (farm_read_file(path, &b) == 0 && b.data) {
      const char *m = strstr(b.data, "metrics on http://");
      if (m) sscanf(m + 18, "%127[0-9.:]", addr);
    }
    free(b.data);
    if (!addr[0]) usleep(100000);
  }
  ASSERT(addr[0]);
  ASSERT(strncmp(addr, "127.0.0.1:", 10) == 0);
  char *ids[2] = {submit("spp=24"), submit("spp=8&technique=pt")};
  expect_exact(ids[0], 24);
  cJSON *j = job_wait(ids[1], 600, is_over);
  ASSERT(!strcmp(farm_str(j, "state"), "done") && farm_num(j, "spp_pt") == 8);
  cJSON_Delete(j);

  char url[300];
  snprintf(url, sizeof(url), "http://%s/metrics", g_f.d.http);
  farm_buf_t dm, wm, hz;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &dm), 200);
  const char *saved = g_farm_token;
  g_farm_token = NULL; /* the worker's listener is loopback and asks for none */
  snprintf(url, sizeof(url), "http://%s/metrics", addr);
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &wm), 200);
  snprintf(url, sizeof(url), "http://%s/healthz", addr);
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &hz), 200);
  free(hz.data);
  ASSERT_EQ_INT(promtool_check(dm.data, "daemon"), 0);
  ASSERT_EQ_INT(promtool_check(wm.data, "worker"), 0);
  /* Exact counts: (24 + 8) PT and 24 LT samples per pixel over 32x32. */
  ASSERT_EQ_INT((int)metric(dm.data, "ibpt_samples_total{technique=\"pt\"}"), 32 * SIZE * SIZE);
  ASSERT_EQ_INT((int)metric(dm.data, "ibpt_samples_total{technique=\"lt\"}"), 24 * SIZE * SIZE);
  ASSERT(metric(dm.data, "ibpt_rays_total{technique=\"lt\"}") > 0);
  ASSERT(metric(dm.data, "ibpt_device_seconds_total{technique=\"pt\"}") > 0);
  ASSERT(metric(dm.data, "ibpt_http_request_duration_seconds_count") > 0);
  ASSERT(metric(dm.data, "ibpt_build_info{version=\"" IBPT_TEST_VERSION "\"}") == 1);
  ASSERT(strstr(dm.data, "job=\"") == NULL);
  /* The worker rendered all of it (a reissued twin could only add). */
  ASSERT(metric(wm.data, "ibpt_worker_samples_total{device=\"0\"}") >= 56 * SIZE * SIZE);
  ASSERT(metric(wm.data, "ibpt_worker_assignments_total{device=\"0\"}") >= 2);
  ASSERT_EQ_INT((int)metric(wm.data, "ibpt_worker_connected"), 1);
  free(dm.data);
  free(wm.data);
  /* Not connected: unhealthy. */
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  long st = 0;
  for (int i = 0; i < 600 && (st = farm_http("GET", url, NULL, NULL, 0, &hz)) != 503; i++) {
    free(hz.data);
    usleep(100000);
  }
  ASSERT_EQ_INT((int)st, 503);
  ASSERT_STR_CONTAINS(hz.data, "not connected");
  free(hz.data);
  g_farm_token = saved;
  ASSERT_EQ_INT(farm_fixture_stop_worker(&g_f, 0, SIGTERM), 0);
  free(ids[0]);
  free(ids[1]);
  printf("promtool: daemon and worker /metrics pass; samples per technique exact; no job label; /healthz 503 when away\n");
  return 0;
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  ASSERT(argc == 4);
  int promtool = !strcmp(argv[1], "promtool");
  test_require_opencl();
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[2]);
  snprintf(g_worker_bin, sizeof(g_worker_bin), "%s", argv[3]);
  int rc = promtool ? run_promtool() : run_farm();
  if (rc == 0) {
    ASSERT_EQ_INT(farm_fixture_stop(&g_f, 0), 0); /* nothing left running; curl cleaned up */
    printf("test_ops %s: passed (logs in %s)\n", argv[1], g_f.dir);
  }
  return rc;
}
