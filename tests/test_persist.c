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
#include "farm_db.h"
#include "farm_util.h"
#include "ibpt/protocol.h"
#include "ibpt/scene.h"
#include "state_file.h"
#include "render_util.h"
#include "test_util.h"

#define SIZE 16
#define SPP 8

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

/* Occurrences of `needle` in the daemon's log (all its runs). */
static int daemon_log_count(const char *needle) {
  char path[300];
  snprintf(path, sizeof(path), "%s/daemon.log", g_f.dir);
  farm_buf_t f;
  if (farm_read_file(path, &f) != 0) return 0;
  char *t = calloc(1, f.len + 1);
  ASSERT(t != NULL);
  memcpy(t, f.data, f.len);
  int n = 0;
  for (const char *p = strstr(t, needle); p; p = strstr(p + 1, needle)) n++;
  free(t);
  free(f.data);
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

/* The job's scene.bin: its blob (malloc'ed, 16-byte aligned copy) and the
 * version it was stored at. */
static ibpt_buf_t read_scene_bin(const char *id, uint32_t *from) {
  char path[600];
  snprintf(path, sizeof(path), "%s/jobs/%s/state/scene.bin", g_f.data, id);
  farm_buf_t f;
  ASSERT(farm_read_file(path, &f) == 0);
  ibpt_buf_t blob = {0};
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(state_scene_parse_ex(f.data, f.len, &blob, from, NULL, &diag), 0);
  free(f.data);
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
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  cJSON *j = farm_job_get_wait(g_f.d.http, fid);
  ASSERT(j != NULL);
  ASSERT(!cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error")));
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  cJSON_Delete(j);
  ASSERT(scene_in_row(fid));
  j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  if (cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error"))) fprintf(stderr, "job %s: %s\n", id, farm_str(j, "error"));
  ASSERT(!cJSON_IsString(cJSON_GetObjectItemCaseSensitive(j, "error")));
  ASSERT(strcmp(farm_str(j, "state"), "failed"));
  int before = (int)(farm_num(j, "spp_pt") + farm_num(j, "spp_lt"));
  ASSERT(before >= 2); /* its sums came back with it */
  ASSERT(before < 2 * spp);
  cJSON_Delete(j);
  ASSERT(scene_in_row(id)); /* stored at the current version, the row naming those bytes */
  /* It renders on, to exact counts. */
  ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
  expect_exact(id, spp);
  /* The crash window: the row names the recompiled bytes, the file still
   * holds the old version (5 here: one-sided lights). Loaded as well. */
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  make_old_scene(id, 5, 0);
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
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
  ASSERT_EQ_INT((int)db_wait("PRAGMA user_version", 5, 0), 5); /* and on to 5 (pt_boost, tests/test_frames.c) */
  ASSERT_EQ_INT((int)db_wait("SELECT count(*) FROM worker_admin", 0, 0), 0);
  /* This start's "restored" entries: queued with the other row writes,
   * committed in a batch off the loop, so they may land after the job
   * answers (at once on a fast machine, later on a loaded one). */
  ASSERT(db_wait("SELECT count(*) FROM job_log", 1, 1) >= 1);
  ASSERT_EQ_INT(worker_action("wp", "disable"), 200);
  ASSERT_EQ_INT((int)db_wait("SELECT count(*) FROM worker_admin WHERE name = 'wp' AND admin = 2", 1, 0), 1);
  ASSERT_EQ_INT(worker_action("wp", "enable"), 200);
  printf("a schema-3 database migrated to 4 (and 5): job %s loads done, the new tables are used\n", id);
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
    int shown = 0;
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
           "second, said %.1f s; it took %.1f s more; ended at 100%% with no ETA\n",
           gid, spp, 100 * seen_progress, seen_eta, seen_rate, rest, took);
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
  ASSERT_EQ_INT(n, 6); /* submitted, started, worker, end, long, restored */
  cJSON_Delete(l);
  ASSERT_EQ_INT((int)db_wait("SELECT count(*) FROM job_log WHERE job = 999999", 0, 0), 0);
  ASSERT(!strcmp(worker_state("wp"), "active"));
  printf("damaged rows: %d entries shown, the out-of-slot, bad-count and bad-time rows ignored, the long message "
         "capped, orphans deleted, a bad admin state ignored\n", n);
  free(id);
}

int main(int argc, char **argv) {
  ASSERT(argc == 4);
  test_require_opencl();
  snprintf(g_client_bin, sizeof(g_client_bin), "%s", argv[3]);
  ASSERT_EQ_INT(farm_fixture_start(&g_f, "persist", argv[1], argv[2]), 0);
  farm_fixture_worker_setup(&g_f, 0, "0", "wp", NULL);
  farm_fixture_start_worker(&g_f, 0);
  test_group_status();
  test_log_survives();
  test_disabled_survives();
  test_admin_store_fails();
  test_submit_store_fails();
  test_ratio_auto_store_fails();
  test_scene_v5_restart();
  test_migration();
  test_damaged_rows();
  farm_fixture_stop_worker(&g_f, 0, SIGTERM);
  ASSERT_EQ_INT(farm_fixture_stop(&g_f, 0), 0);
  printf("test_persist: passed (logs in %s)\n", g_f.dir);
  return 0;
}
