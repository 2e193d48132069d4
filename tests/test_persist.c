/*
 * What the daemon keeps across a kill -9 besides jobs (issues 9 and 12),
 * on a real daemon and a real worker (PoCL):
 *  - a worker disabled before the kill is still disabled when it
 *    reconnects to the restarted daemon: a job submitted then gets no
 *    assignment (no eligible device, the worker handed nothing) until the
 *    worker is enabled, then finishes with exact counts; a drained one
 *    stays drained; an admin action the database refuses is a 500 that
 *    changes nothing; so is a submission whose rows it refuses (nothing
 *    kept), and ratio=auto's new targets it refuses are undone (the job
 *    ends at its old ones and loads after a restart, not quarantined);
 *  - a job whose scene.bin and row are of blob version 6 (before leaf
 *    packets, which no step converts) is recompiled from its kept input
 *    after the restart: it loads with its sums, renders on to exact
 *    counts; without its input it is quarantined with the reason;
 *  - a job's event log (GET /api/v1/jobs/ID/log) comes back after the kill
 *    with every entry it had, in order, then a "restored" entry; a deleted
 *    job's log rows leave the database with it;
 *  - a database of schema 3 (before both) is migrated to 4: its jobs load,
 *    the new tables are there and empty; damaged rows of them are ignored
 *    (orphans deleted), never shown or crashing the daemon;
 *  - an animation's status (GET of the group, `ibpt status GROUP`): each
 *    frame's state, progress and ETA, the group's progress (below 1 until
 *    every frame has ended, then 1) and an ETA (work left over the rate,
 *    ibpt/progress.h) that is within a factor of the time it really took.
 */
#include <pthread.h>

#include "farm_db.h"
#include "farm_util.h"
#include "ibpt/protocol.h"
#include "ibpt/scene.h"
#include "import.h"
#include "state_file.h"
#include "render_util.h"
#include "test_util.h"

#define SIZE 16
#define SPP 8
#define STORED_PAUSED 100 /* daemon/internal.h JOB_STORED_PAUSED: a paused job's state code in its row */

static farm_fixture_t g_f;
static char g_client_bin[512];

/* kill -9 (or `sig`), then the same ports again (the worker reconnects by itself). */
static void restart_daemon(int sig) {
  int st = farm_fixture_stop_daemon(&g_f, sig);
  ASSERT_EQ_INT(st, sig == SIGKILL ? 128 + SIGKILL : 0);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
}

static const cJSON *worker_get(const char *name, double secs, cJSON **all) {
  return farm_worker_get(g_f.d.http, name, secs, all);
}

/* POST of `action` to worker `name`; its status, and its body into
 * `body` (malloc'ed, NUL-terminated) when `body` is not NULL. */
static long worker_action_body(const char *name, const char *action, char **body) {
  char path[300], url[400];
  cJSON *all;
  const cJSON *w = worker_get(name, 120, &all);
  ASSERT(w != NULL);
  snprintf(path, sizeof(path), "/api/v1/workers/%s/%s", farm_str(w, "id"), action);
  cJSON_Delete(all);
  snprintf(url, sizeof(url), "http://%s%s", g_f.d.http, path);
  farm_buf_t b;
  long st = farm_http("POST", url, NULL, NULL, 0, &b);
  if (body) {
    *body = calloc(1, b.len + 1);
    ASSERT(*body != NULL);
    if (b.len) memcpy(*body, b.data, b.len);
  }
  free(b.data);
  return st;
}

static long worker_action(const char *name, const char *action) { return worker_action_body(name, action, NULL); }

static const char *worker_state(const char *name) {
  static char state[32];
  cJSON *all;
  const cJSON *w = worker_get(name, 120, &all);
  ASSERT(w != NULL);
  snprintf(state, sizeof(state), "%s", farm_str(w, "state"));
  cJSON_Delete(all);
  return state;
}

static long long db_int(const char *sql);

static char *submit(int spp) {
  char q[300];
  snprintf(q, sizeof(q), "seed=3&width=%d&height=%d&spp=%d", SIZE, SIZE, spp);
  char *id = farm_fixture_submit(&g_f, q);
  /* Durable before its 201 (the row is committed in the daemon's pool and
   * the reply sent from the commit's callback): read at once, no wait. */
  char sql[128];
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s", id);
  ASSERT_EQ_INT((int)db_int(sql), 1);
  return id;
}

static void expect_exact(const char *id, int spp) {
  cJSON *j = farm_job_wait(g_f.d.http, id, 600, farm_job_over);
  ASSERT(j != NULL);
  if (strcmp(farm_str(j, "state"), "done")) fprintf(stderr, "job %s: %s %s\n", id, farm_str(j, "state"), farm_str(j, "error"));
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT((int)farm_num(j, "spp_pt"), spp);
  ASSERT_EQ_INT((int)farm_num(j, "spp_lt"), spp);
  cJSON_Delete(j);
}

static cJSON *job_log(const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/log", id);
  for (int i = 0; i < 600; i++) {
    cJSON *l = farm_get_json(g_f.d.http, path);
    if (l) return l;
    usleep(100000);
  }
  ASSERT(!"the job's log never came");
  return NULL;
}

/* The one integer of `sql` on the database (-1 when it fails) once it is
 * `n` (`at_least`: at least `n`), or its last value after 60 s. The
 * daemon may be running (WAL: a reader sees what is committed); most row
 * writes are committed in batches off its loop, so a row can land after
 * the action that made it answered, and every check waits (the few
 * synchronous writes, a worker's admin state, pass at once). */
static long long db_wait(const char *sql, long long n, int at_least) { return farm_db_wait(g_f.data, sql, n, at_least, 60); }

/* The integer of `sql` read once: for a row that must be there already
 * (written before the reply that the check follows). */
static long long db_int(const char *sql) { return farm_db_int(g_f.data, sql); }

/* Runs `sql` on the database (the daemon may be running: WAL). */
static void db_exec(const char *sql) {
  char db[400];
  snprintf(db, sizeof(db), "%s/ibpt.db", g_f.data);
  sqlite3 *sq;
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  sqlite3_busy_timeout(sq, 60000);
  char *msg = NULL;
  int rc = sqlite3_exec(sq, sql, NULL, NULL, &msg);
  if (rc != SQLITE_OK) fprintf(stderr, "sqlite: %s: %s\n", sql, msg ? msg : sqlite3_errstr(rc));
  sqlite3_free(msg);
  ASSERT_EQ_INT(rc, SQLITE_OK);
  sqlite3_close(sq);
}

/* `action` on wp while the database refuses the write: a 500 naming why,
 * and wp's state still `state` (memory and database). */
static void expect_admin_refused(const char *action, const char *state) {
  char *body = NULL;
  ASSERT_EQ_INT(worker_action_body("wp", action, &body), 500);
  cJSON *e = cJSON_Parse(body);
  ASSERT(e != NULL);
  ASSERT_STR_CONTAINS(farm_str(e, "error"), "could not be stored (nothing changed)");
  ASSERT_STR_CONTAINS(farm_str(e, "error"), "test: the disk refuses");
  cJSON_Delete(e);
  free(body);
  ASSERT(!strcmp(worker_state("wp"), state));
}

/* Class: an admin action answered 200 (and taken in memory) that the
 * database did not keep, so that a restart silently undoes it. The
 * database refuses by triggers (deterministic, unlike a full disk). */
static void test_admin_store_fails(void) {
  ASSERT(!strcmp(worker_state("wp"), "active"));
  db_exec("CREATE TRIGGER test_no_insert BEFORE INSERT ON worker_admin BEGIN SELECT RAISE(ABORT, 'test: the disk "
          "refuses'); END; CREATE TRIGGER test_no_delete BEFORE DELETE ON worker_admin BEGIN SELECT RAISE(ABORT, "
          "'test: the disk refuses'); END;");
  expect_admin_refused("disable", "active");
  expect_admin_refused("drain", "active");
  ASSERT_EQ_INT((int)db_int("SELECT count(*) FROM worker_admin"), 0);
  /* Refused while leaving a stored state: it stays, in both. */
  db_exec("DROP TRIGGER test_no_insert");
  ASSERT_EQ_INT(worker_action("wp", "drain"), 200);
  expect_admin_refused("enable", "draining");
  ASSERT_EQ_INT((int)db_int("SELECT count(*) FROM worker_admin WHERE name = 'wp' AND admin = 1"), 1);
  db_exec("DROP TRIGGER test_no_delete");
  ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
  ASSERT(!strcmp(worker_state("wp"), "active"));
  ASSERT_EQ_INT((int)db_int("SELECT count(*) FROM worker_admin"), 0);
  printf("admin state the database refused: 500 with the reason, the state unchanged in memory and on disk\n");
}

/* The daemon's log (all its runs) as one string (caller frees); NULL when
 * it cannot be read. */
static char *daemon_log_text(void) {
  char path[300];
  snprintf(path, sizeof(path), "%s/daemon.log", g_f.dir);
  farm_buf_t f;
  if (farm_read_file(path, &f) != 0) return NULL;
  char *t = calloc(1, f.len + 1);
  ASSERT(t != NULL);
  memcpy(t, f.data, f.len);
  free(f.data);
  return t;
}

/* Occurrences of `needle` in the daemon's log (all its runs). */
static int daemon_log_count(const char *needle) {
  char *t = daemon_log_text();
  if (!t) return 0;
  int n = 0;
  for (const char *p = strstr(t, needle); p; p = strstr(p + 1, needle)) n++;
  free(t);
  return n;
}

/* Class: a submission answered 201 whose row (or required tags) the
 * database did not keep: the job is lost, or runs anywhere, after a
 * restart. Refused instead (500 with the reason), nothing kept; one
 * frame of an animation refused refuses the animation. */
static void test_submit_store_fails(void) {
  char path[1024], q[300], url[600];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  db_exec("CREATE TRIGGER test_no_job BEFORE INSERT ON jobs WHEN NEW.name LIKE 'refused%' BEGIN SELECT "
          "RAISE(ABORT, 'test: the disk refuses'); END; CREATE TRIGGER test_no_tags BEFORE INSERT ON job_require "
          "WHEN NEW.tags = 'refused' BEGIN SELECT RAISE(ABORT, 'test: the disk refuses'); END;");
  const char *queries[] = {"name=refused-row", "name=tags-refused&require=refused", "name=refused-frames&frames=1..3"};
  for (int i = 0; i < 3; i++) {
    long long jobs = db_int("SELECT count(*) FROM jobs");
    snprintf(q, sizeof(q), "seed=3&width=%d&height=%d&spp=%d&%s", SIZE, SIZE, SPP, queries[i]);
    snprintf(url, sizeof(url), "http://%s/api/v1/jobs?%s", g_f.d.http, q);
    farm_buf_t b;
    long st = farm_http("POST", url, "application/json", scene.data, scene.len, &b);
    char *body = calloc(1, b.len + 1);
    ASSERT(body != NULL);
    memcpy(body, b.data, b.len);
    free(b.data);
    if (st != 500) fprintf(stderr, "%s: %ld %s\n", queries[i], st, body);
    ASSERT_EQ_INT(st, 500);
    ASSERT_STR_CONTAINS(body, "could not be stored, so it is not kept");
    ASSERT_STR_CONTAINS(body, "test: the disk refuses");
    free(body);
    /* Nothing of it is listed or kept. */
    cJSON *all = farm_get_json(g_f.d.http, "/api/v1/jobs");
    ASSERT(all != NULL);
    char *txt = cJSON_PrintUnformatted(all);
    if (strstr(txt, "refused")) fprintf(stderr, "%s: listed: %s\n", queries[i], txt);
    ASSERT(strstr(txt, "refused") == NULL);
    free(txt);
    cJSON_Delete(all);
    ASSERT_EQ_INT((int)db_int("SELECT count(*) FROM jobs"), (int)jobs);
  }
  db_exec("DROP TRIGGER test_no_job; DROP TRIGGER test_no_tags;");
  free(scene.data);
  printf("submissions whose rows the database refused: 500 with the reason, nothing listed or kept\n");
}

/* Class: ratio=auto's new targets applied (and checkpointed) when their
 * row could not be written: the checkpoint then disagrees with the row
 * and the restarted daemon quarantines the job. Refused, the choice is
 * undone: the job ends at its old targets and loads after a restart. */
static void test_ratio_auto_store_fails(void) {
  char path[1024], q[300];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  const char *needle = "ratio auto: the new targets could not be stored";
  int seen = daemon_log_count(needle);
  char *id = NULL;
  uint32_t spp = 256;
  /* The choice needs DAEMON_RATIO_MIN_RESULTS results of each pass: a
   * job that a fast machine ends in fewer is followed by a longer one. */
  for (int tries = 0;; tries++, spp *= 4) {
    ASSERT(tries < 3);
    char sql[300];
    snprintf(sql, sizeof(sql), "CREATE TRIGGER test_no_split BEFORE INSERT ON jobs WHEN NEW.name = 'auto-refused' "
             "AND (NEW.spp_pt != %u OR NEW.spp_lt != %u) BEGIN SELECT RAISE(ABORT, 'test: the disk refuses'); END;",
             spp, spp);
    db_exec(sql);
    snprintf(q, sizeof(q), "seed=3&width=64&height=64&spp=%u&ratio=auto&name=auto-refused", spp);
    id = farm_submit(g_f.d.http, scene.data, scene.len, q);
    ASSERT(id != NULL);
    cJSON *j = farm_job_wait(g_f.d.http, id, 600, farm_job_over);
    ASSERT(j != NULL);
    ASSERT(!strcmp(farm_str(j, "state"), "done"));
    ASSERT_EQ_INT((int)farm_num(j, "spp_pt"), (int)spp); /* the old targets */
    ASSERT_EQ_INT((int)farm_num(j, "spp_lt"), (int)spp);
    cJSON_Delete(j);
    db_exec("DROP TRIGGER test_no_split");
    if (daemon_log_count(needle) > seen) break;
    free(id);
  }
  restart_daemon(SIGTERM);
  cJSON *j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  ASSERT(!cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error")));
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT((int)farm_num(j, "spp_pt"), (int)spp);
  cJSON_Delete(j);
  printf("ratio auto's targets refused by the database (%u spp): undone, the job ends at %u + %u and loads after a "
         "restart\n", spp, spp, spp);
  free(id);
  free(scene.data);
}

/* The value of metric `name` (a line "NAME VALUE") in the daemon's
 * /metrics, or -1 when it does not answer. */
static double metric(const char *name) {
  char url[300];
  snprintf(url, sizeof(url), "http://%s/metrics", g_f.d.http);
  farm_buf_t b;
  long st = farm_http("GET", url, NULL, NULL, 0, &b);
  double v = -1;
  char *t = st == 200 ? calloc(1, b.len + 1) : NULL;
  if (t) {
    memcpy(t, b.data, b.len);
    size_t n = strlen(name);
    for (char *p = t; (p = strstr(p, name)) != NULL; p += n)
      if ((p == t || p[-1] == '\n') && p[n] == ' ') {
        v = atof(p + n + 1);
        break;
      }
  }
  free(t);
  free(b.data);
  return v;
}

typedef struct {
  pthread_t th;
  const char *what; /* a query for a submission; else the admin action on wp */
  const farm_buf_t *scene;
  long status;
  char *body;
  volatile int done;
} bg_request_t;

static void *bg_request(void *arg) {
  bg_request_t *r = arg;
  if (r->scene) {
    char url[600];
    snprintf(url, sizeof(url), "http://%s/api/v1/jobs?%s", g_f.d.http, r->what);
    farm_buf_t b;
    r->status = farm_http("POST", url, "application/json", r->scene->data, r->scene->len, &b);
    r->body = calloc(1, b.len + 1);
    if (r->body && b.len) memcpy(r->body, b.data, b.len);
    free(b.data);
  } else {
    r->status = worker_action_body("wp", r->what, &r->body);
  }
  __atomic_store_n(&r->done, 1, __ATOMIC_RELEASE);
  return NULL;
}

static int bg_done(bg_request_t *r) { return __atomic_load_n(&r->done, __ATOMIC_ACQUIRE); }

/* Class (issue 8 item 3): a database commit on the event loop. A
 * submission's row and an admin's worker state are committed in the
 * pool and answered from the commit's callback; while the commit waits
 * (here for another writer's lock, as for a slow disk's fsync) the loop
 * serves every other request, the job is not listed yet and the worker
 * keeps its old state; once the lock goes both are answered and taken. */
static void test_slow_commit_serves(void) {
  char path[1024], db[400], q[300];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  snprintf(db, sizeof(db), "%s/ibpt.db", g_f.data);
  sqlite3 *sq;
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  sqlite3_busy_timeout(sq, 60000);
  ASSERT_EQ_INT(sqlite3_exec(sq, "BEGIN IMMEDIATE", NULL, NULL, NULL), SQLITE_OK); /* every writer waits */
  snprintf(q, sizeof(q), "seed=3&width=%d&height=%d&spp=%d&name=slow-commit", SIZE, SIZE, SPP);
  double imported = metric("ibpt_imports_total{outcome=\"ok\"}");
  ASSERT(imported >= 0);
  bg_request_t sub = {.what = q, .scene = &scene}, adm = {.what = "drain"};
  ASSERT_EQ_INT(pthread_create(&sub.th, NULL, bg_request, &sub), 0);
  ASSERT_EQ_INT(pthread_create(&adm.th, NULL, bg_request, &adm), 0);
  /* Until the import is over and both writes wait for the lock, then a
   * few requests more: each answered while neither is. */
  int answered = 0, waiting = 0;
  for (double t0 = farm_now(); waiting < 5; answered++) {
    ASSERT(farm_now() - t0 < 40); /* (the daemon's commit gives up after 60 s of lock) */
    double w = metric("ibpt_db_writes_waiting"), ok = metric("ibpt_imports_total{outcome=\"ok\"}");
    ASSERT(w >= 0 && ok >= 0); /* the loop answers */
    if (bg_done(&sub) || bg_done(&adm))
      fprintf(stderr, "answered while the database was locked: %ld %s / %ld %s\n", sub.status,
              sub.body ? sub.body : "", adm.status, adm.body ? adm.body : "");
    ASSERT(!bg_done(&sub) && !bg_done(&adm));
    if (w >= 2 && ok > imported) waiting++; /* imported: its row waits for the lock (as does the drain) */
    else usleep(20000);
  }
  cJSON *all = farm_get_json(g_f.d.http, "/api/v1/jobs");
  ASSERT(all != NULL);
  char *txt = cJSON_PrintUnformatted(all);
  ASSERT(strstr(txt, "slow-commit") == NULL); /* not listed before its row is durable */
  free(txt);
  cJSON_Delete(all);
  ASSERT(!strcmp(worker_state("wp"), "active"));
  ASSERT(!bg_done(&sub) && !bg_done(&adm));
  ASSERT_EQ_INT(sqlite3_exec(sq, "COMMIT", NULL, NULL, NULL), SQLITE_OK);
  sqlite3_close(sq);
  pthread_join(sub.th, NULL);
  pthread_join(adm.th, NULL);
  if (sub.status != 201 || adm.status != 200) fprintf(stderr, "%ld %s / %ld %s\n", sub.status, sub.body, adm.status, adm.body);
  ASSERT_EQ_INT(sub.status, 201);
  ASSERT_EQ_INT(adm.status, 200);
  cJSON *j = cJSON_Parse(sub.body);
  ASSERT(j != NULL);
  char *id = strdup(farm_str(j, "id"));
  cJSON_Delete(j);
  char sql[128];
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s", id);
  ASSERT_EQ_INT((int)db_int(sql), 1); /* durable before its 201 */
  ASSERT(!strcmp(worker_state("wp"), "draining"));
  ASSERT_EQ_INT((int)db_int("SELECT count(*) FROM worker_admin WHERE name = 'wp' AND admin = 1"), 1);
  ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
  expect_exact(id, SPP);
  printf("a submission and a drain whose commits waited for a locked database: %d requests answered meanwhile, "
         "neither taken nor answered until the commit, then 201 / 200 and the job done\n", answered);
  free(id);
  free(sub.body);
  free(adm.body);
  free(scene.data);
}

/* The ids "assignment N: job" lines of the daemon's debug log name (all
 * its runs), into `ids` (at most `cap`); their count. */
static int logged_assignments(uint64_t *ids, int cap) {
  char *t = daemon_log_text();
  if (!t) return 0;
  int n = 0;
  for (char *p = strstr(t, "assignment "); p && n < cap; p = strstr(p + 1, "assignment ")) {
    char *end;
    unsigned long long v = strtoull(p + 11, &end, 10);
    if (end > p + 11 && !strncmp(end, ": job ", 6)) ids[n++] = v;
  }
  free(t);
  return n;
}

/* Class: an assignment id handed out but never made durable: after a
 * restart the ids of the previous run come again, and a late RESULT of
 * the previous run could be merged into a new assignment of the same id.
 * Ids are reserved in blocks (4 here) before they are handed out; the
 * database refuses the next block: nothing is handed out beyond the
 * reserved ones (the refusal logged, tried again), and after a kill -9
 * the restarted daemon goes on above them: no id repeats across the
 * runs, and the job ends with exact counts. */
static void test_assignment_ids_refused(void) {
  const char *needle = "could not be reserved";
  int seen = daemon_log_count(needle);
  setenv("IBPT_TEST_ASSIGN_ID_BLOCK", "4", 1);
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  ASSERT_EQ_INT(farm_fixture_restart_daemon_with(&g_f, "--log-level", "debug"), 0);
  long long top = db_int("SELECT value FROM meta WHERE key = 'next_assignment_id'");
  db_exec("CREATE TRIGGER test_no_ids BEFORE INSERT ON meta WHEN NEW.key = 'next_assignment_id' BEGIN SELECT "
          "RAISE(ABORT, 'test: the disk refuses'); END;");
  cJSON *wall;
  ASSERT(worker_get("wp", 120, &wall) != NULL); /* reconnected */
  cJSON_Delete(wall);
  /* ratio=auto: its pilot hands each technique out in at least 12 parts
   * (plan_count), so the job needs more than 4 ids on any machine. */
  char q[200];
  snprintf(q, sizeof(q), "seed=3&width=%d&height=%d&spp=%d&ratio=auto&name=ids", SIZE, SIZE, SPP);
  char *id = farm_fixture_submit(&g_f, q);
  /* Stopped at the reserved ids: the refusal logged, nothing in flight. */
  double t0 = farm_now();
  while (daemon_log_count(needle) == seen) {
    ASSERT(farm_now() - t0 < 120);
    usleep(100000);
  }
  long long issued = -1;
  for (;;) {
    ASSERT(farm_now() - t0 < 120);
    cJSON *all;
    const cJSON *w = worker_get("wp", 120, &all);
    ASSERT(w != NULL);
    int inflight = (int)farm_num(w, "assignments_in_flight");
    issued = (long long)farm_num(w, "assignments_issued");
    cJSON_Delete(all);
    if (!inflight) break;
    usleep(100000);
  }
  ASSERT(issued > 0 && issued <= 4);
  ASSERT(db_int("SELECT value FROM meta WHERE key = 'next_assignment_id'") == top);
  cJSON *j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  ASSERT(strcmp(farm_str(j, "state"), "done"));
  cJSON_Delete(j);
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGKILL), 128 + SIGKILL);
  db_exec("DROP TRIGGER test_no_ids");
  ASSERT_EQ_INT(farm_fixture_restart_daemon_with(&g_f, "--log-level", "debug"), 0);
  j = farm_job_wait(g_f.d.http, id, 600, farm_job_over);
  ASSERT(j != NULL);
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT((int)(farm_num(j, "spp_pt") + farm_num(j, "spp_lt")), 2 * SPP); /* the split's targets, exactly */
  ASSERT_EQ_INT((int)farm_num(j, "spp_pt"), (int)farm_num(j, "spp_target_pt"));
  ASSERT_EQ_INT((int)farm_num(j, "spp_lt"), (int)farm_num(j, "spp_target_lt"));
  cJSON_Delete(j);
  uint64_t ids[4096];
  int n = logged_assignments(ids, 4096);
  ASSERT(n > (int)issued);
  for (int a = 0; a < n; a++)
    for (int b = a + 1; b < n; b++) {
      if (ids[a] == ids[b]) fprintf(stderr, "assignment id %llu handed out twice\n", (unsigned long long)ids[a]);
      ASSERT(ids[a] != ids[b]);
    }
  unsetenv("IBPT_TEST_ASSIGN_ID_BLOCK");
  restart_daemon(SIGTERM);
  printf("assignment ids refused by the database: %lld handed out (the reserved block), the refusal logged; after "
         "kill -9 the job ends exact and none of %d ids repeats\n", issued, n);
  free(id);
}

/* Class: a job's folder removed although its row's DELETE was refused:
 * after a restart the row is a job without its files (quarantined). A
 * refused DELETE keeps the folder: the job comes back whole. */
static void test_delete_store_fails(void) {
  char q[300], url[400], dir[600], sql[200];
  snprintf(q, sizeof(q), "seed=3&width=%d&height=%d&spp=%d&name=del-refused", SIZE, SIZE, SPP);
  char *id = farm_fixture_submit(&g_f, q);
  expect_exact(id, SPP);
  db_exec("CREATE TRIGGER test_no_delete_job BEFORE DELETE ON jobs WHEN OLD.name = 'del-refused' BEGIN SELECT "
          "RAISE(ABORT, 'test: the disk refuses'); END;");
  int seen = daemon_log_count("test: the disk refuses");
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", g_f.d.http, id);
  farm_buf_t b;
  ASSERT_EQ_INT(farm_http("DELETE", url, NULL, NULL, 0, &b), 204);
  free(b.data);
  for (double t0 = farm_now(); daemon_log_count("test: the disk refuses") == seen; usleep(50000))
    ASSERT(farm_now() - t0 < 120);
  snprintf(dir, sizeof(dir), "%s/jobs/%s/state/scene.bin", g_f.data, id);
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s", id);
  ASSERT_EQ_INT((int)db_int(sql), 1);
  ASSERT(access(dir, F_OK) == 0); /* kept with its row */
  restart_daemon(SIGTERM); /* (its work drained first: a folder removal queued would be done) */
  ASSERT(access(dir, F_OK) == 0);
  cJSON *j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  if (cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error"))) fprintf(stderr, "%s\n", farm_str(j, "error"));
  ASSERT(!cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error")));
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT((int)farm_num(j, "spp_pt"), SPP);
  cJSON_Delete(j);
  db_exec("DROP TRIGGER test_no_delete_job");
  ASSERT_EQ_INT(farm_http("DELETE", url, NULL, NULL, 0, &b), 204);
  free(b.data);
  ASSERT_EQ_INT((int)db_wait(sql, 0, 0), 0);
  for (double t0 = farm_now(); access(dir, F_OK) == 0; usleep(50000)) ASSERT(farm_now() - t0 < 120);
  printf("a DELETE the database refused: the job's folder kept with its row, the job back whole after a restart\n");
  free(id);
}

/* POST .../continue?add=N of job `id`; the status, the body in `body`
 * (malloc'ed, NUL-terminated) when it is not NULL. */
static long continue_add(const char *id, int n, char **body) {
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/continue?add=%d", g_f.d.http, id, n);
  farm_buf_t b;
  long st = farm_http("POST", url, NULL, NULL, 0, &b);
  if (body) {
    *body = calloc(1, b.len + 1);
    ASSERT(*body != NULL);
    memcpy(*body, b.data, b.len);
  }
  free(b.data);
  return st;
}

/* Job `id`'s row: a state in `states` (SQL, "(3)"), `spp` PT samples per
 * pixel targeted. */
static void expect_continue_row(const char *id, const char *states, int spp) {
  char sql[200];
  snprintf(sql, sizeof(sql), "SELECT state * 100000 + spp_pt FROM jobs WHERE id = %s", id);
  long long row = db_int(sql);
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s AND state IN %s AND spp_pt = %d", id, states,
           spp);
  if (db_int(sql) != 1)
    fprintf(stderr, "job %s: row state*100000+spp_pt %lld, expected a state in %s, spp %d\n", id, row, states, spp);
  ASSERT_EQ_INT((int)db_int(sql), 1);
}

/* Classes: a continue answered 200 before its row committed (a refused
 * row then lost the continue that the client was told happened, or a
 * restart before the row landed did), and a continue's checkpoint (new
 * targets) written although its row was refused (after a restart the
 * ended row and the checkpoint disagree: quarantined). A refused row is
 * a 500 with SQLite's reason and changes nothing (the API, the row, the
 * checkpoint: the old ended job after kill -9); an accepted one is a 200
 * once its row holds the new targets, kept through a kill -9 right after
 * it, and the job ends at them. */
static void test_continue_store_fails(void) {
  char q[300];
  snprintf(q, sizeof(q), "seed=3&width=%d&height=%d&spp=%d&name=cont-refused", SIZE, SIZE, SPP);
  char *id = farm_fixture_submit(&g_f, q);
  expect_exact(id, SPP);
  char sql[300];
  snprintf(sql, sizeof(sql), "CREATE TRIGGER test_no_continue BEFORE INSERT ON jobs WHEN NEW.name = 'cont-refused' "
           "AND NEW.spp_pt > %d BEGIN SELECT RAISE(ABORT, 'test: the disk refuses'); END;", SPP);
  db_exec(sql);
  char *body;
  long st = continue_add(id, SPP, &body);
  if (st != 500) fprintf(stderr, "continue: %ld %s\n", st, body);
  ASSERT_EQ_INT(st, 500);
  ASSERT_STR_CONTAINS(body, "could not be stored (nothing changed)");
  ASSERT_STR_CONTAINS(body, "test: the disk refuses");
  free(body);
  for (int k = 0; k < 2; k++) {
    cJSON *j = farm_job_get_wait(g_f.d.http, id);
    ASSERT(j != NULL);
    ASSERT(!cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error")));
    ASSERT(!strcmp(farm_str(j, "state"), "done"));
    ASSERT(farm_has_action(j, "continue"));
    cJSON_Delete(j);
    expect_exact(id, SPP);
    expect_continue_row(id, "(3)" /* done */, SPP);
    if (k == 0) restart_daemon(SIGKILL); /* the checkpoint has the old targets too: not quarantined */
  }
  db_exec("DROP TRIGGER test_no_continue");
  ASSERT_EQ_INT(continue_add(id, SPP, NULL), 200);
  /* Committed before its 200: read at once, no wait. */
  expect_continue_row(id, "(0, 2, 3)" /* queued, running, done again */, 2 * SPP);
  restart_daemon(SIGKILL);
  expect_exact(id, 2 * SPP);
  restart_daemon(SIGTERM);
  expect_exact(id, 2 * SPP);
  printf("a continue whose row the database refused: 500 with the reason, the job unchanged (API, row, after kill "
         "-9); accepted: 200 once its row holds the new targets, kept through a kill -9 right after it\n");
  free(id);
}

/* POST of `path` (after /api/v1/jobs/); the status, the body in `body`. */
static long job_post(const char *path, char **body) {
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", g_f.d.http, path);
  farm_buf_t b;
  long st = farm_http("POST", url, NULL, NULL, 0, &b);
  *body = calloc(1, b.len + 1);
  ASSERT(*body != NULL);
  memcpy(*body, b.data, b.len);
  free(b.data);
  return st;
}

/* `path` while the database refuses its row: a 500 naming why. */
static void expect_change_refused(const char *path) {
  char *body;
  long st = job_post(path, &body);
  if (st != 500) fprintf(stderr, "%s: %ld %s\n", path, st, body);
  ASSERT_EQ_INT(st, 500);
  ASSERT_STR_CONTAINS(body, "could not be stored (nothing changed)");
  ASSERT_STR_CONTAINS(body, "test: the disk refuses");
  free(body);
}

static void expect_change_ok(const char *path) {
  char *body;
  long st = job_post(path, &body);
  if (st != 200) fprintf(stderr, "%s: %ld %s\n", path, st, body);
  ASSERT_EQ_INT(st, 200);
  free(body);
}

/* Job `id`'s state and priority in the API equal `state` and `priority`,
 * and so do those of its row. */
static void expect_job(const char *id, const char *state, int priority) {
  cJSON *j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  if (strcmp(farm_str(j, "state"), state)) fprintf(stderr, "job %s: %s, not %s\n", id, farm_str(j, "state"), state);
  ASSERT(!strcmp(farm_str(j, "state"), state));
  ASSERT_EQ_INT((int)farm_num(j, "priority"), priority);
  cJSON_Delete(j);
  char sql[200];
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s AND (state = %d) = %d AND priority = %d", id,
           STORED_PAUSED, !strcmp(state, "paused"), priority);
  ASSERT_EQ_INT((int)db_int(sql), 1);
}

/* The frames of animation `gid` all shown as `state` (API and rows). */
static void expect_group(const char *gid, const char *state) {
  char path[100], sql[200];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", gid);
  cJSON *g = NULL;
  for (double t0 = farm_now(); !g && farm_now() - t0 < 60; usleep(100000)) g = farm_get_json(g_f.d.http, path);
  ASSERT(g != NULL);
  const cJSON *frames = cJSON_GetObjectItemCaseSensitive(g, "frames"), *f;
  ASSERT_EQ_INT(cJSON_GetArraySize(frames), 3);
  cJSON_ArrayForEach(f, frames) {
    if (strcmp(farm_str(f, "state"), state)) fprintf(stderr, "a frame of %s: %s, not %s\n", gid, farm_str(f, "state"), state);
    ASSERT(!strcmp(farm_str(f, "state"), state));
  }
  cJSON_Delete(g);
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE group_id = %s AND (state = %d) = %d", gid,
           STORED_PAUSED, !strcmp(state, "paused"));
  ASSERT_EQ_INT((int)db_int(sql), 3);
}

/* Class: a pause, resume or priority change answered 200 (and taken in
 * memory) before its row was committed: refused, a restart silently
 * brings the old state back. Refused now: a 500 with the reason, the
 * change undone in memory and absent on disk, after a kill -9 too;
 * accepted: a 200 that a kill -9 keeps. An animation's frames change as
 * one unit: one frame's row refused refuses them all. The jobs require a
 * tag no worker has, so they stay queued whatever the machine's speed. */
static void test_lifecycle_store_fails(void) {
  char q[300], path[100];
  snprintf(q, sizeof(q), "seed=3&width=%d&height=%d&spp=%d&name=life-refused&require=h4-none", SIZE, SIZE, SPP);
  char *id = farm_fixture_submit(&g_f, q);
  expect_job(id, "queued", 0);
  /* Each change refused (the trigger's condition), then accepted. */
  const struct {
    const char *action, *when, *before, *after;
    int prio_before, prio_after;
  } steps[] = {{"pause", "NEW.state = 100", "queued", "paused", 0, 0},
               {"resume", "NEW.state <> 100", "paused", "queued", 0, 0},
               {"priority?priority=77", "NEW.priority = 77", "queued", "queued", 0, 77}};
  for (int k = 0; k < 3; k++) {
    char sql[300];
    snprintf(sql, sizeof(sql), "CREATE TRIGGER test_no_change BEFORE INSERT ON jobs WHEN NEW.name = 'life-refused' "
             "AND %s BEGIN SELECT RAISE(ABORT, 'test: the disk refuses'); END;", steps[k].when);
    db_exec(sql);
    snprintf(path, sizeof(path), "%s/%s", id, steps[k].action);
    expect_change_refused(path);
    expect_job(id, steps[k].before, steps[k].prio_before);
    restart_daemon(SIGKILL);
    expect_job(id, steps[k].before, steps[k].prio_before);
    db_exec("DROP TRIGGER test_no_change");
    expect_change_ok(path);
    expect_job(id, steps[k].after, steps[k].prio_after);
    restart_daemon(SIGKILL);
    expect_job(id, steps[k].after, steps[k].prio_after);
  }
  /* an animation: frame 2's row refused, no frame paused */
  snprintf(q, sizeof(q), "seed=3&width=%d&height=%d&spp=%d&name=group-refused&require=h4-none&frames=1..3", SIZE,
           SIZE, SPP);
  char *gid = farm_fixture_submit(&g_f, q);
  expect_group(gid, "queued");
  db_exec("CREATE TRIGGER test_no_change BEFORE INSERT ON jobs WHEN NEW.frame = 2 AND NEW.state = 100 BEGIN "
          "SELECT RAISE(ABORT, 'test: the disk refuses'); END;");
  snprintf(path, sizeof(path), "%s/pause", gid);
  expect_change_refused(path);
  expect_group(gid, "queued");
  restart_daemon(SIGKILL);
  expect_group(gid, "queued");
  db_exec("DROP TRIGGER test_no_change");
  expect_change_ok(path);
  expect_group(gid, "paused");
  restart_daemon(SIGKILL);
  expect_group(gid, "paused");
  char url[400];
  const char *gone[] = {id, gid};
  for (int k = 0; k < 2; k++) {
    snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", g_f.d.http, gone[k]);
    farm_buf_t b;
    long st = farm_http("DELETE", url, NULL, NULL, 0, &b);
    free(b.data);
    ASSERT(st == 204 || st == 202);
  }
  printf("pause, resume, priority (and an animation's pause) the database refused: 500 with the reason, unchanged "
         "in the API and after kill -9; accepted: 200, kept after kill -9\n");
  free(id);
  free(gid);
}

/* Class: a worker's admin state forgotten by a daemon restart (it gets
 * work it was kept from). */
static void test_disabled_survives(void) {
  ASSERT_EQ_INT(worker_action("wp", "disable"), 200);
  ASSERT(!strcmp(worker_state("wp"), "disabled"));
  restart_daemon(SIGKILL);
  /* The worker reconnects by itself; until then it is not listed. */
  ASSERT(!strcmp(worker_state("wp"), "disabled"));
  char *id = submit(SPP);
  /* With the worker connected and disabled nothing can take the job:
   * the daemon says so, and hands it nothing. */
  cJSON *j = NULL;
  for (int i = 0; i < 600; i++) {
    j = farm_job_get_wait(g_f.d.http, id);
    ASSERT(j != NULL);
    if (cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "waiting"))) break;
    cJSON_Delete(j);
    j = NULL;
    usleep(100000);
  }
  ASSERT(j != NULL);
  ASSERT_EQ_INT((int)farm_num(j, "eligible_devices"), 0);
  ASSERT_EQ_INT((int)farm_num(j, "spp_pt") + (int)farm_num(j, "spp_lt"), 0);
  cJSON_Delete(j);
  cJSON *all;
  const cJSON *w = worker_get("wp", 120, &all);
  ASSERT(w != NULL);
  ASSERT(!strcmp(farm_str(w, "state"), "disabled"));
  ASSERT_EQ_INT((int)farm_num(w, "assignments_issued"), 0);
  cJSON_Delete(all);
  ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
  expect_exact(id, SPP);
  printf("disabled before a kill -9: still disabled after the restart (job %s waited, none issued); enabled: "
         "job exact\n", id);
  free(id);

  /* Draining is kept the same way; enabling deletes the row. */
  ASSERT_EQ_INT(worker_action("wp", "drain"), 200);
  restart_daemon(SIGKILL);
  ASSERT(!strcmp(worker_state("wp"), "draining"));
  ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
  ASSERT_EQ_INT((int)db_wait("SELECT count(*) FROM worker_admin", 0, 0), 0);
  printf("drained before a kill -9: still draining after the restart; enabled: no row left\n");
}

/* The job's JSON once `pred` holds (60 s at most). */
static int g_spp_min;
static int has_spp(const cJSON *j) { return farm_num(j, "spp_pt") + farm_num(j, "spp_lt") >= g_spp_min; }
static cJSON *job_when_spp(const char *id, int spp) {
  g_spp_min = spp;
  cJSON *j = farm_job_wait(g_f.d.http, id, 120, has_spp);
  ASSERT(j != NULL && has_spp(j));
  return j;
}

/* Job `id`'s JSON once the daemon has it and it is not recompiling its
 * scene (a stored job of an old blob version, recompiled after a start). */
static int not_recompiling(const cJSON *j) { return !cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(j, "recompiling")); }
static int scene_is_current(const char *id);
/* Job `id` once its recompile has ended and, unless it failed (an
 * error), its scene.bin is replaced (in the row's callback, after the job
 * is shown recompiled). */
static cJSON *job_when_recompiled(const char *id) {
  cJSON *j = farm_job_wait(g_f.d.http, id, 300, not_recompiling);
  ASSERT(j != NULL && not_recompiling(j));
  if (cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error"))) return j;
  for (double t0 = farm_now(); !scene_is_current(id); usleep(50000)) ASSERT(farm_now() - t0 < 120);
  return j;
}

/* The job's scene.bin read as the daemon reads it: 0 with its blob
 * (malloc'ed, 16-byte aligned copy) and the version it was stored at, or
 * state_scene_parse_ex's code (a version it no longer reads). */
static int try_scene_bin(const char *id, ibpt_buf_t *blob, uint32_t *from) {
  char path[600];
  snprintf(path, sizeof(path), "%s/jobs/%s/state/scene.bin", g_f.data, id);
  farm_buf_t f;
  ASSERT(farm_read_file(path, &f) == 0);
  ibpt_diag_t diag = {{0}};
  int err = state_scene_parse_ex(f.data, f.len, blob, from, NULL, &diag);
  free(f.data);
  return err;
}

static ibpt_buf_t read_scene_bin(const char *id, uint32_t *from) {
  ibpt_buf_t blob = {0};
  ASSERT_EQ_INT(try_scene_bin(id, &blob, from), 0);
  return blob;
}

/* Makes job `id`'s scene.bin what a daemon of blob `version` (5 or 6)
 * wrote: the current blob's header with that version (every section
 * but the BVH's is what that version held; a version-5 light's flags
 * word was padding, zero), so the recompiled blob must come out the
 * same scene. With `row`, the job's row names those bytes, as that
 * daemon stored it. */
static void make_old_scene(const char *id, uint32_t version, int row) {
  uint32_t from = 0;
  ibpt_buf_t blob = read_scene_bin(id, &from);
  ASSERT_EQ_INT(from, IBPT_SCENE_VERSION);
  ibpt_scene_header_t *h = (ibpt_scene_header_t *)blob.base;
  h->version = version;
  if (version < 6)
    for (uint32_t i = 0; i < h->num_lights; i++) ((ibpt_light_t *)((char *)blob.base + h->off_lights))[i].flags = 0;
  char old_hash[IBPT_SHA256_HEX_LEN], sql[400], path[600];
  ibpt_sha256_hex(blob.base, blob.len, old_hash);
  ibpt_buf_t sealed = {0};
  ASSERT_EQ_INT(state_scene_encode(blob.base, blob.len, &sealed), 0);
  snprintf(path, sizeof(path), "%s/jobs/%s/state/scene.bin", g_f.data, id);
  ASSERT_EQ_INT(ibpt_file_write_atomic(path, sealed.base, sealed.len), 0);
  free(sealed.base);
  free(blob.base);
  if (!row) return;
  snprintf(sql, sizeof(sql), "UPDATE jobs SET scene_hash = '%s' WHERE id = %s", old_hash, id);
  db_exec(sql);
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s AND scene_hash = '%s'", id, old_hash);
  ASSERT_EQ_INT((int)db_int(sql), 1);
}

/* Whether job `id`'s scene.bin is stored at a version the daemon reads. */
static int scene_is_current(const char *id) {
  ibpt_buf_t blob = {0};
  int ok = try_scene_bin(id, &blob, NULL) == 0;
  free(blob.base);
  return ok;
}

/* The SHA-256 of job `id`'s scene.bin blob, which must be stored at the
 * current version, and whether the job's row names it. */
static int scene_in_row(const char *id) {
  uint32_t from = 0;
  ibpt_buf_t blob = read_scene_bin(id, &from);
  ASSERT_EQ_INT(from, IBPT_SCENE_VERSION);
  char hash[IBPT_SHA256_HEX_LEN], sql[400];
  ibpt_sha256_hex(blob.base, blob.len, hash);
  free(blob.base);
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s AND scene_hash = '%s'", id, hash);
  return (int)db_int(sql) == 1;
}

/* Class: a job stored by the previous build across an upgrade that bumped
 * the blob version to one no step of ibpt_scene_upgrade reaches (7, leaf
 * packets: IBPT_SCENE_VERSION_OLDEST). The job runs partway, the daemon
 * stops, its scene.bin and row are made what a version-6 daemon wrote;
 * the restarted daemon recompiles it from its kept input/: it loads with
 * its samples, is stored at the current version under a row of the new
 * hash, renders on and ends with exact counts. A version-5 file under a
 * row of the recompiled hash (a stop between the row's commit and
 * scene.bin's rewrite) loads as well; so does an animation's frame, from
 * the group's input. The same job with an old blob and its input removed
 * is quarantined, the reason named. */
static void test_scene_v5_restart(void) {
  /* Unfinished at the stop: a target the worker cannot reach before it is
   * disabled, retried with a larger one when it did (a fast machine). */
  char *id = NULL, sql[400];
  int spp = 64;
  for (;; spp *= 8) {
    ASSERT(spp <= 64 * 8 * 8 * 8 * 8);
    id = submit(spp);
    cJSON *j = job_when_spp(id, 2);
    cJSON_Delete(j);
    ASSERT_EQ_INT(worker_action("wp", "disable"), 200);
    ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
    snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s AND state = 3", id); /* JOB_DONE */
    if (db_int(sql) == 0) break;
    ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
    ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
    free(id);
  }
  make_old_scene(id, 6, 1);
  /* And the last frame of test_group_status's animation, whose folder has
   * no input/ (the import ran in the first frame's): recompiled from the
   * group's, at its frame. */
  char fid[32], path[600];
  snprintf(fid, sizeof(fid), "%lld", db_int("SELECT id FROM jobs WHERE group_id != 0 AND frame = 3 ORDER BY id DESC LIMIT 1"));
  ASSERT(atoll(fid) > 0);
  snprintf(path, sizeof(path), "%s/jobs/%s/input", g_f.data, fid);
  ASSERT(access(path, F_OK) != 0);
  make_old_scene(fid, 6, 1);
  /* The recompile of `id` held in its import child (IBPT_IMPORT_TEST's
   * hold file, IMPORT_HOLD_NAME, in the input it runs in) for as long as
   * the checks below take: the restarted daemon serves at once. */
  char hold[700];
  snprintf(hold, sizeof(hold), "%s/jobs/%s/input/" IMPORT_HOLD_NAME, g_f.data, id);
  FILE *hf = fopen(hold, "w");
  ASSERT(hf != NULL);
  fclose(hf);
  setenv("IBPT_IMPORT_TEST", "1", 1);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  unsetenv("IBPT_IMPORT_TEST"); /* for later starts (this one has it) */
  cJSON *j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  if (cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error"))) fprintf(stderr, "job %s: %s\n", id, farm_str(j, "error"));
  ASSERT(!strcmp(farm_str(j, "state"), "recompiling"));
  ASSERT(cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(j, "recompiling")));
  int before = (int)(farm_num(j, "spp_pt") + farm_num(j, "spp_lt"));
  ASSERT(before >= 2); /* its sums came back with it */
  ASSERT(before < 2 * spp);
  cJSON_Delete(j);
  /* Not scheduled meanwhile: with the worker enabled, another job renders
   * to its end (the scheduler ran, the device was free) and `id` got
   * nothing. */
  ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
  char *other = submit(SPP);
  expect_exact(other, SPP);
  free(other);
  j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL && !strcmp(farm_str(j, "state"), "recompiling"));
  ASSERT_EQ_INT((int)(farm_num(j, "spp_pt") + farm_num(j, "spp_lt")), before);
  cJSON_Delete(j);
  ASSERT(!scene_is_current(id)); /* still the stored version-6 bytes (and the row names them) */
  /* One recompile at a time next to a submission's import (--import-jobs 2). */
  char murl[300];
  snprintf(murl, sizeof(murl), "http://%s/metrics", g_f.d.http);
  farm_buf_t m;
  ASSERT_EQ_INT((int)farm_http("GET", murl, NULL, NULL, 0, &m), 200);
  ASSERT_EQ_INT((int)farm_metric(m.data, "ibpt_recompiles{state=\"running\"}"), 1);
  ASSERT_EQ_INT((int)farm_metric(m.data, "ibpt_recompiles{state=\"queued\"}"), 0);
  ASSERT_EQ_INT((int)farm_metric(m.data, "ibpt_imports{state=\"running\"}"), 1); /* the held one */
  free(m.data);
  /* The frame of the animation recompiled meanwhile (its own recompile, not held). */
  j = job_when_recompiled(fid);
  ASSERT(!cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error")));
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  cJSON_Delete(j);
  ASSERT(scene_in_row(fid));
  printf("job %s's recompile held: the daemon served, the job \"recompiling\" with its %d spp and not scheduled "
         "while another job rendered\n", id, before);
  ASSERT_EQ_INT(unlink(hold), 0);
  j = job_when_recompiled(id);
  if (cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error"))) fprintf(stderr, "job %s: %s\n", id, farm_str(j, "error"));
  ASSERT(!cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error")));
  ASSERT(strcmp(farm_str(j, "state"), "failed"));
  ASSERT((int)(farm_num(j, "spp_pt") + farm_num(j, "spp_lt")) >= before);
  cJSON_Delete(j);
  ASSERT(scene_in_row(id)); /* stored at the current version, the row naming those bytes */
  /* It renders on, to exact counts. */
  expect_exact(id, spp);
  /* The crash window: the row names the recompiled bytes, the file still
   * holds the old version (5 here: one-sided lights). Loaded as well. */
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  make_old_scene(id, 5, 0);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  cJSON_Delete(job_when_recompiled(id)); /* ended: shown "done" while it recompiles */
  expect_exact(id, spp);
  ASSERT(scene_in_row(id));
  /* An old blob whose input is gone: quarantined, with the reason. */
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  make_old_scene(id, 6, 1);
  snprintf(path, sizeof(path), "%s/jobs/%s/input", g_f.data, id);
  ASSERT_EQ_INT(state_tree_remove(path), 0);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  ASSERT(!strcmp(farm_str(j, "state"), "failed"));
  ASSERT_STR_CONTAINS(farm_str(j, "error"), "quarantined");
  ASSERT_STR_CONTAINS(farm_str(j, "error"), "version 6");
  ASSERT_STR_CONTAINS(farm_str(j, "error"), "input is missing");
  printf("a job stored at blob version 6: recompiled from its input after the restart with its %d spp, rendered "
         "on to exact counts (%d spp); a version-5 file under a row of the recompiled hash loads too; without its "
         "input: %s\n", before, spp, farm_str(j, "error"));
  cJSON_Delete(j);
  free(id);
}

/* Class: what a stored job's import used, lost. A glTF animation's frame
 * submitted at a non-default fps (48: tests/data/gltf/anim.gltf's Mover
 * and camera are elsewhere at frame 2 than at 24) is stored with its fps,
 * made what a version-6 daemon wrote, and recompiled after the restart at
 * that fps: the same scene, so it loads (done, its counts), not
 * quarantined; its row keeps the fps. */
static void test_scene_old_fps(void) {
  farm_buf_t tar = {0}, gltf, bin;
  char path[1200];
  snprintf(path, sizeof(path), "%s/tests/data/gltf/anim.gltf", test_source_dir());
  ASSERT(farm_read_file(path, &gltf) == 0);
  snprintf(path, sizeof(path), "%s/tests/data/gltf/anim.bin", test_source_dir());
  ASSERT(farm_read_file(path, &bin) == 0);
  static const char scene[] = "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 16, \"height\": 16}, \"import\": [{\"file\": \"anim.gltf\", \"camera\": \"Cam\"}]}";
  farm_tar_add(&tar, "scene.json", scene, strlen(scene));
  farm_tar_add(&tar, "anim.gltf", gltf.data, gltf.len);
  farm_tar_add(&tar, "anim.bin", bin.data, bin.len);
  free(gltf.data);
  free(bin.data);
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?frames=2..2&fps=48&spp=2&seed=5&width=%d&height=%d&name=fps48",
           g_f.d.http, SIZE, SIZE);
  farm_buf_t r;
  long st = farm_http("POST", url, "application/x-tar", tar.data, tar.len + 1024, &r);
  free(tar.data);
  if (st != 201) fprintf(stderr, "submit: %ld %s\n", st, r.data ? r.data : "");
  ASSERT_EQ_INT((int)st, 201);
  cJSON *g = cJSON_Parse(r.data);
  free(r.data);
  const cJSON *f0 = cJSON_GetArrayItem(cJSON_GetObjectItemCaseSensitive(g, "frames"), 0);
  ASSERT(f0 != NULL);
  char fid[32];
  snprintf(fid, sizeof(fid), "%s", farm_str(f0, "job"));
  cJSON_Delete(g);
  expect_exact(fid, 2);
  char sql[300];
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM jobs WHERE id = %s AND fps = 48.0", fid);
  ASSERT_EQ_INT((int)db_int(sql), 1);
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  make_old_scene(fid, 6, 1);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  cJSON *j = job_when_recompiled(fid);
  if (cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error"))) fprintf(stderr, "job %s: %s\n", fid, farm_str(j, "error"));
  ASSERT(!cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error")));
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT((int)farm_num(j, "spp_pt"), 2);
  ASSERT(farm_num(j, "fps") == 48.0);
  cJSON_Delete(j);
  ASSERT(scene_in_row(fid));
  ASSERT_EQ_INT((int)db_int(sql), 1);
  printf("an animation frame at 48 fps stored at blob version 6: recompiled at its fps after the restart, done\n");
}

/* The log's entries as "event|message|time" lines, into `out`. */
static int log_lines(const cJSON *l, char *out, size_t cap) {
  const cJSON *e;
  int n = 0;
  size_t len = 0;
  out[0] = '\0';
  cJSON_ArrayForEach(e, cJSON_GetObjectItemCaseSensitive(l, "entries")) {
    len += (size_t)snprintf(out + len, len < cap ? cap - len : 0, "%s|%s|%s\n", farm_str(e, "event"),
                            farm_str(e, "message"), farm_str(e, "time"));
    n++;
  }
  ASSERT(len < cap);
  return n;
}

/* Class: a job's log lost, reordered or left behind by a restart or a
 * delete. */
static void test_log_survives(void) {
  char *id = submit(SPP);
  expect_exact(id, SPP);
  /* Ended: "end" is logged at the next tick, and committed soon after. */
  char sql[200];
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM job_log WHERE job = %s AND event = 'end'", id);
  ASSERT_EQ_INT((int)db_wait(sql, 1, 0), 1);
  cJSON *before = job_log(id);
  static char a[16384], b[16384];
  int na = log_lines(before, a, sizeof(a));
  ASSERT(na >= 4); /* submitted, started, a worker, end */
  ASSERT_STR_CONTAINS(a, "submitted|");
  ASSERT_STR_CONTAINS(a, "end|done");
  /* Every entry the API shows is committed before the kill. */
  snprintf(sql, sizeof(sql), "SELECT count(*) FROM job_log WHERE job = %s", id);
  ASSERT_EQ_INT((int)db_wait(sql, na, 1), na);
  restart_daemon(SIGKILL);
  cJSON *after = job_log(id);
  int nb = log_lines(after, b, sizeof(b));
  ASSERT_EQ_INT(nb, na + 1);
  ASSERT(strncmp(a, b, strlen(a)) == 0); /* the same entries, same order and times */
  ASSERT(strncmp(b + strlen(a), "restored|", 9) == 0);
  ASSERT_EQ_INT((int)farm_num(after, "dropped"), 0);
  cJSON_Delete(before);
  cJSON_Delete(after);
  printf("job %s's log after a kill -9: its %d entries, then \"restored\"\n", id, na);

  /* A deleted job's log goes with it. */
  char url[300];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", g_f.d.http, id);
  farm_buf_t r;
  long st = farm_http("DELETE", url, NULL, NULL, 0, &r);
  free(r.data);
  ASSERT(st == 200 || st == 204);
  ASSERT_EQ_INT((int)db_wait(sql, 0, 0), 0);
  printf("job %s deleted: its log rows are gone\n", id);
  free(id);
}

/* Class: a database of the schema before these tables not loaded, or
 * loaded without them. */
static void test_migration(void) {
  char *id = submit(SPP);
  expect_exact(id, SPP);
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  char db[400];
  snprintf(db, sizeof(db), "%s/ibpt.db", g_f.data);
  sqlite3 *sq;
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  ASSERT_EQ_INT(sqlite3_exec(sq, "DROP TABLE worker_admin; DROP TABLE job_log; PRAGMA user_version = 3;", NULL, NULL,
                             NULL), SQLITE_OK);
  sqlite3_close(sq);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  cJSON *j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT((int)farm_num(j, "spp_pt"), SPP);
  cJSON_Delete(j);
  ASSERT_EQ_INT((int)db_wait("PRAGMA user_version", 6, 0), 6); /* and on to 5 (pt_boost, tests/test_frames.c), 6 (fps) */
  ASSERT_EQ_INT((int)db_wait("SELECT count(*) FROM worker_admin", 0, 0), 0);
  /* This start's "restored" entries: queued with the other row writes,
   * committed in a batch off the loop, so they may land after the job
   * answers (at once on a fast machine, later on a loaded one). */
  ASSERT(db_wait("SELECT count(*) FROM job_log", 1, 1) >= 1);
  ASSERT_EQ_INT(worker_action("wp", "disable"), 200);
  ASSERT_EQ_INT((int)db_wait("SELECT count(*) FROM worker_admin WHERE name = 'wp' AND admin = 2", 1, 0), 1);
  ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
  printf("a schema-3 database migrated to 4 (and 5, 6): job %s loads done, the new tables are used\n", id);
  /* Schema 5 (before fps): migrated to 6, each job at the default fps its
   * recompile used before; the frame of test_scene_old_fps at 48 fps too,
   * the truth lost with its column (as a schema-5 daemon held it). */
  ASSERT_EQ_INT((int)db_int("SELECT count(*) FROM jobs WHERE fps = 48.0"), 1); /* kept through 3 -> 6 */
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  ASSERT_EQ_INT(sqlite3_exec(sq, "ALTER TABLE jobs DROP COLUMN fps; PRAGMA user_version = 5;", NULL, NULL, NULL),
                SQLITE_OK);
  sqlite3_close(sq);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL && !strcmp(farm_str(j, "state"), "done"));
  cJSON_Delete(j);
  ASSERT_EQ_INT((int)db_int("PRAGMA user_version"), 6);
  ASSERT(db_int("SELECT count(*) FROM jobs WHERE fps = 48.0") == 0); /* test_scene_old_fps's frame too */
  ASSERT_EQ_INT((int)db_int("SELECT count(*) FROM jobs WHERE fps != 24.0"), 0); /* IBPT_FPS_DEFAULT */
  ASSERT((int)db_int("SELECT count(*) FROM jobs WHERE group_id != 0") > 0);
  /* The worker back before the next test submits (its job would log
   * waiting for workers). */
  ASSERT(!strcmp(worker_state("wp"), "active"));
  printf("a schema-5 database migrated to 6: every job at fps 24\n");
  free(id);
}

/* `ibpt status ID [--json]` against the daemon: its output (malloc'ed) and exit status. */
static char *client_status(const char *id, int json, int *rc) {
  char cmd[1600];
  snprintf(cmd, sizeof(cmd), "IBPT_TOKEN='%s' '%s' --daemon http://%s status %s %s 2>&1", g_f.token, g_client_bin,
           g_f.d.http, id, json ? "--json" : "");
  FILE *p = popen(cmd, "r");
  ASSERT(p != NULL);
  size_t cap = 1 << 16, len = 0;
  char *out = calloc(1, cap);
  for (size_t n; (n = fread(out + len, 1, cap - 1 - len, p)) > 0;) len += n;
  int st = pclose(p);
  *rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return out;
}

/* Class: a frame group shown as a job (no frames), a group progress of
 * its own definition (100% before its last frame ends), an ETA in the
 * wrong units or none while it renders. */
static void test_group_status(void) {
  int spp = 384;
  for (int attempt = 0;; attempt++, spp *= 4) {
    char q[300];
    snprintf(q, sizeof(q), "frames=1..3&seed=4&width=%d&height=%d&spp=%d&name=walk", 2 * SIZE, 2 * SIZE, spp);
    char *gid = farm_fixture_submit(&g_f, q);
    double seen_eta = -1, seen_at = 0, seen_progress = 0, t_end = 0, first_at = -1, first_progress = 0, seen_rate = 0;
    int shown = 0, after_first = 0;
    for (double t0 = farm_now(); farm_now() - t0 < 600;) {
      cJSON *g = farm_job_get_wait(g_f.d.http, gid);
      ASSERT(g != NULL);
      ASSERT(!strcmp(farm_str(g, "kind"), "animation"));
      double pr = farm_num(g, "progress");
      const cJSON *eta = cJSON_GetObjectItemCaseSensitive(g, "eta_s");
      ASSERT(eta != NULL);
      int over = farm_num(g, "frames_done") == 3;
      ASSERT(pr >= 0 && pr <= 1);
      if (!over) ASSERT(pr < 1);
      if (!over && pr > 0 && first_at < 0) { /* its first merge: from here it renders */
        first_at = farm_now();
        first_progress = pr;
      }
      /* Once a frame is done its rate stands for the next ones: an ETA
       * even while the frame rendering now has no rate of its own (it was
       * null for the first seconds of every frame). */
      if (!over && farm_num(g, "frames_done") >= 1 && !strcmp(farm_str(g, "state"), "running")) {
        if (!cJSON_IsNumber(eta)) fprintf(stderr, "animation %s: running, a frame done, no ETA\n", gid);
        ASSERT(cJSON_IsNumber(eta));
        after_first++;
      }
      if (!over && cJSON_IsNumber(eta) && seen_eta < 0 && pr >= 0.2 && pr <= 0.7 && first_at >= 0 &&
          pr - first_progress >= 0.1) {
        seen_eta = eta->valuedouble;
        seen_at = farm_now();
        seen_progress = pr;
        seen_rate = (pr - first_progress) / (seen_at - first_at); /* progress per second so far */
        ASSERT(seen_eta > 0);
      }
      if (!over && !shown && !strcmp(farm_str(g, "state"), "running")) { /* the client's view, mid-run */
        int rc;
        char *out = client_status(gid, 0, &rc);
        ASSERT_EQ_INT(rc, 0);
        ASSERT(strncmp(out, "animation ", 10) == 0);
        ASSERT_STR_CONTAINS(out, "\"walk\"\n");
        ASSERT_STR_CONTAINS(out, "  frames       1..3: ");
        ASSERT_STR_CONTAINS(out, "FRAME  JOB");
        for (int k = 1; k <= 3; k++) {
          char row[16];
          snprintf(row, sizeof(row), "\n%d  ", k);
          ASSERT_STR_CONTAINS(out, row);
        }
        free(out);
        shown = 1;
      }
      if (over) {
        t_end = farm_now();
        ASSERT_NEAR(pr, 1.0, 1e-12);
        ASSERT(cJSON_IsNull(eta));
        const cJSON *f;
        cJSON_ArrayForEach(f, cJSON_GetObjectItemCaseSensitive(g, "frames")) {
          ASSERT(!strcmp(farm_str(f, "state"), "done"));
          ASSERT_NEAR(farm_num(f, "progress"), 1.0, 1e-12);
          ASSERT_EQ_INT((int)farm_num(f, "spp_pt"), spp);
          ASSERT(cJSON_IsNull(cJSON_GetObjectItemCaseSensitive(f, "eta_s")));
        }
        cJSON_Delete(g);
        break;
      }
      cJSON_Delete(g);
      usleep(100000);
    }
    ASSERT(t_end > 0);
    int rc;
    char *out = client_status(gid, 1, &rc);
    ASSERT_EQ_INT(rc, 0);
    cJSON *j = cJSON_Parse(out);
    ASSERT(j != NULL && cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(j, "frames")) == 3);
    cJSON_Delete(j);
    free(out);
    if (seen_eta < 0 || !shown) { /* ended before a rate was measured mid-way (a fast machine): longer */
      printf("animation %s of %d spp ended before an ETA was seen mid-way: again, 4 times longer\n", gid, spp);
      free(gid);
      ASSERT(attempt < 4);
      continue;
    }
    double took = t_end - seen_at, rest = (1 - seen_progress) / seen_rate;
    printf("animation %s (3 frames of %d spp): at %.0f%% its ETA was %.1f s; its progress so far, at %.3f per "
           "second, said %.1f s; it took %.1f s more; ended at 100%% with no ETA; an ETA in all %d looks after "
           "its first frame\n",
           gid, spp, 100 * seen_progress, seen_eta, seen_rate, rest, took, after_first);
    /* One worker: the ETA has the right size (its units, the work of
     * every frame left) against the rest at the speed the group showed
     * up to then, measured here; not against the time it then took, which
     * a shared machine's load can stretch or shrink any number of times
     * after the ETA was read. Loosely: the daemon times device seconds,
     * this its merged progress at 0.1 s polls. */
    ASSERT(seen_eta < 6 * rest + 3 && seen_eta > rest / 6 - 3);
    free(gid);
    break;
  }
}

/* Class: damaged rows of the new tables (outside bytes on load): an entry
 * out of its slot, a count or a time that is none, a huge message, rows
 * of a job that is gone, an admin state that is none. The daemon starts,
 * ignores what is not a row of its layout, deletes the orphans. */
static void test_damaged_rows(void) {
  char *id = submit(SPP);
  expect_exact(id, SPP);
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  char db[400], sql[4000], big[2100];
  snprintf(db, sizeof(db), "%s/ibpt.db", g_f.data);
  memset(big, 'm', sizeof(big) - 1);
  big[sizeof(big) - 1] = '\0';
  snprintf(sql, sizeof(sql),
           "INSERT OR REPLACE INTO job_log VALUES(%s, 5, 1000, 1.7e9, 'x', 'bogus-slot');"
           "INSERT OR REPLACE INTO job_log VALUES(%s, 40, 1000, 1e300, 'x', 'bogus-wall');"
           "INSERT OR REPLACE INTO job_log VALUES(%s, 9, 1125899906842625, 1.7e9, 'x', 'bogus-seq');"
           "INSERT OR REPLACE INTO job_log VALUES(%s, 10, -5, 1.7e9, 'x', 'bogus-negative');"
           "INSERT OR REPLACE INTO job_log VALUES(%s, 47, 47, 1.7e9, 'long', '%s');"
           "INSERT OR REPLACE INTO job_log VALUES(999999, 0, 0, 1.7e9, 'x', 'orphan');"
           "INSERT OR REPLACE INTO worker_admin VALUES('wp', 7);",
           id, id, id, id, id, big);
  sqlite3 *sq;
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  ASSERT_EQ_INT(sqlite3_exec(sq, sql, NULL, NULL, NULL), SQLITE_OK);
  sqlite3_close(sq);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  cJSON *l = job_log(id);
  static char lines[16384];
  int n = log_lines(l, lines, sizeof(lines));
  ASSERT(strstr(lines, "bogus") == NULL);
  ASSERT_STR_CONTAINS(lines, "end|done"); /* logged by the SIGTERM shutdown, at the latest */
  const char *lg = strstr(lines, "long|");
  ASSERT(lg != NULL);
  ASSERT(strchr(lg + 5, '|') - (lg + 5) < 120); /* the message capped as the log's own */
  ASSERT_STR_CONTAINS(lines, "restored|");
  ASSERT_EQ_INT((int)farm_num(l, "dropped"), 1); /* 49 entries counted, 48 kept */
  if (n != 6) fprintf(stderr, "log:\n%s", lines);
  ASSERT_EQ_INT(n, 6); /* submitted, started, worker, end, long, restored */
  cJSON_Delete(l);
  ASSERT_EQ_INT((int)db_wait("SELECT count(*) FROM job_log WHERE job = 999999", 0, 0), 0);
  ASSERT(!strcmp(worker_state("wp"), "active"));
  printf("damaged rows: %d entries shown, the out-of-slot, bad-count and bad-time rows ignored, the long message "
         "capped, orphans deleted, a bad admin state ignored\n", n);
  free(id);
}

/* IBPT_PERSIST_ONLY=NAME[,NAME]: only those cases (a developer's run). */
static int selected(const char *name) {
  const char *only = getenv("IBPT_PERSIST_ONLY");
  return !only || !*only || strstr(only, name) != NULL;
}

int main(int argc, char **argv) {
  ASSERT(argc == 4);
  test_require_opencl();
  snprintf(g_client_bin, sizeof(g_client_bin), "%s", argv[3]);
  ASSERT_EQ_INT(farm_fixture_start(&g_f, "persist", argv[1], argv[2]), 0);
  farm_fixture_worker_setup(&g_f, 0, "0", "wp", NULL);
  farm_fixture_start_worker(&g_f, 0);
  if (selected("group_status")) test_group_status();
  if (selected("log_survives")) test_log_survives();
  if (selected("disabled_survives")) test_disabled_survives();
  if (selected("admin_store_fails")) test_admin_store_fails();
  if (selected("submit_store_fails")) test_submit_store_fails();
  if (selected("ratio_auto_store_fails")) test_ratio_auto_store_fails();
  if (selected("slow_commit_serves")) test_slow_commit_serves();
  if (selected("assignment_ids_refused")) test_assignment_ids_refused();
  if (selected("delete_store_fails")) test_delete_store_fails();
  if (selected("continue_store_fails")) test_continue_store_fails();
  if (selected("lifecycle_store_fails")) test_lifecycle_store_fails();
  if (selected("scene_v5_restart")) test_scene_v5_restart();
  if (selected("scene_old_fps")) test_scene_old_fps();
  if (selected("migration")) test_migration();
  if (selected("damaged_rows")) test_damaged_rows();
  farm_fixture_stop_worker(&g_f, 0, SIGTERM);
  ASSERT_EQ_INT(farm_fixture_stop(&g_f, 0), 0);
  printf("test_persist: passed (logs in %s)\n", g_f.dir);
  return 0;
}
