/*
 * Job lifecycle on a real farm (issue 12, item 1): pause and resume. A
 * paused job gets no new assignments while its in-flight ones finish and
 * merge; its state "paused" survives a daemon restart; resumed, it ends
 * with exactly the requested sample counts. A priority change reorders
 * waiting jobs and survives a restart. DELETE removes a job, whatever its
 * state, from memory, disk and database; --keep-finished and --keep-for
 * forget ended jobs. Actions offered in the job's
 * "actions" match what the daemon accepts.
 */
#include "farm_util.h"
#include "render_util.h"
#include "test_util.h"

#define ASSERT_STREQ(a, b) ASSERT(strcmp((a), (b)) == 0)

#define SIZE 64
#define SPP 2048

static char g_dir[256], g_daemon_bin[512], g_worker_bin[512], g_token[128], g_auth[300], g_data[300];
static daemon_proc_t g_d;
static char g_done[32]; /* the job test_pause_resume() finished */
static pid_t g_w[2];

/* Starts (or restarts, on the same ports) the daemon; a restart may add
 * one option with its value (`opt`, `val`; NULL: none). */
static void start_daemon_with(int restart, const char *opt, const char *val) {
  char log[300];
  snprintf(log, sizeof(log), "%s/daemon.log", g_dir);
  if (!restart) {
    ASSERT_EQ_INT(farm_start_daemon(g_daemon_bin, g_data, log, g_auth, &g_d), 0);
    return;
  }
  daemon_proc_t d;
  char *args[] = {g_daemon_bin, "--http", g_d.http, "--workers", g_d.workers, "--data", g_data,
                  "--checkpoint", "0.5", "--auth", g_auth, (char *)opt, (char *)val, NULL};
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d), 0);
  g_d.pid = d.pid;
}

static void start_daemon(int restart) { start_daemon_with(restart, NULL, NULL); }

static void start_workers(void) {
  for (int i = 0; i < 2; i++) {
    char log[300], dev[4], name[8];
    snprintf(log, sizeof(log), "%s/worker%d.log", g_dir, i);
    snprintf(dev, sizeof(dev), "%d", i);
    snprintf(name, sizeof(name), "w%d", i);
    g_w[i] = farm_start_worker(g_worker_bin, g_d.workers, dev, name, log);
  }
}

static void stop_workers(void) {
  for (int i = 0; i < 2; i++) farm_stop(g_w[i], SIGTERM);
}

static long job_action(const char *id, const char *action, cJSON **out) {
  return farm_job_action(g_d.http, id, action, out);
}

#define has_action farm_has_action

/* The job's JSON, waiting up to 60 s for the daemon to answer. */
static cJSON *job_get(const char *id) {
  cJSON *j = farm_job_get_wait(g_d.http, id);
  ASSERT(j != NULL);
  return j;
}

/* Waits until `pred` holds for the job (up to `secs`); returns its JSON. */
static cJSON *job_wait(const char *id, double secs, int (*pred)(const cJSON *)) {
  cJSON *j = farm_job_wait(g_d.http, id, secs, pred);
  ASSERT(j != NULL);
  return j;
}

static int is_rendering(const cJSON *j) {
  return !strcmp(farm_str(j, "state"), "running") && farm_num(j, "spp_pt") + farm_num(j, "spp_lt") > 0;
}
static int is_quiet(const cJSON *j) { return farm_num(j, "inflight") == 0; }
static int is_over(const cJSON *j) {
  const char *s = farm_str(j, "state");
  return !strcmp(s, "done") || !strcmp(s, "failed") || !strcmp(s, "cancelled");
}

/* Class: a paused job handed new work, or its pause lost on a restart. */
static void test_pause_resume(void) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  char q[200];
  snprintf(q, sizeof(q), "spp=%d&seed=3&width=%d&height=%d&name=lifecycle", SPP, SIZE, SIZE);
  char *id = farm_submit(g_d.http, scene.data, scene.len, q);
  free(scene.data);
  ASSERT(id != NULL);

  cJSON *j = job_wait(id, 300, is_rendering);
  ASSERT(has_action(j, "pause"));
  ASSERT(!has_action(j, "resume"));
  cJSON_Delete(j);
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/pause", g_d.http, id);
  farm_buf_t b;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 405);
  free(b.data);
  ASSERT_EQ_INT(job_action(id, "pause", &j), 200);
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT(has_action(j, "resume"));
  ASSERT(!has_action(j, "pause"));
  ASSERT(has_action(j, "cancel"));
  cJSON_Delete(j);
  ASSERT_EQ_INT(job_action(id, "pause", NULL), 200); /* idempotent */

  /* In-flight assignments finish and merge; then nothing moves. */
  j = job_wait(id, 120, is_quiet);
  double pt = farm_num(j, "spp_pt"), lt = farm_num(j, "spp_lt");
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT(pt < SPP || lt < SPP);
  ASSERT(farm_num(j, "eta_seconds") < 0);
  cJSON_Delete(j);
  sleep(3);
  j = job_get(id);
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT(farm_num(j, "spp_pt") == pt && farm_num(j, "spp_lt") == lt);
  ASSERT(farm_num(j, "inflight") == 0);
  cJSON_Delete(j);
  printf("paused at %.0f PT + %.0f LT spp of %d\n", pt, lt, SPP);

  /* A restart keeps it paused, with its counts, while workers are there. */
  stop_workers();
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  start_daemon(1);
  start_workers();
  sleep(4);
  j = job_get(id);
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT(farm_num(j, "spp_pt") == pt && farm_num(j, "spp_lt") == lt);
  ASSERT(farm_num(j, "inflight") == 0);
  ASSERT(has_action(j, "resume"));
  cJSON_Delete(j);

  /* Resumed: it ends with exactly the target, in the image too. */
  ASSERT_EQ_INT(job_action(id, "resume", &j), 200);
  ASSERT(strcmp(farm_str(j, "state"), "paused"));
  cJSON_Delete(j);
  j = job_wait(id, 300, is_over);
  ASSERT_STREQ(farm_str(j, "state"), "done");
  ASSERT(farm_num(j, "spp_pt") == SPP && farm_num(j, "spp_lt") == SPP);
  ASSERT(!has_action(j, "pause") && !has_action(j, "resume"));
  cJSON_Delete(j);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", g_d.http, id);
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
  ASSERT(b.len > 1000);
  free(b.data);
  /* An ended job cannot be paused or resumed. */
  ASSERT_EQ_INT(job_action(id, "pause", NULL), 409);
  ASSERT_EQ_INT(job_action(id, "resume", NULL), 409);
  snprintf(g_done, sizeof(g_done), "%s", id);
  free(id);
}

static int folder_exists(const char *id) {
  char path[600];
  struct stat st;
  snprintf(path, sizeof(path), "%s/jobs/%s", g_data, id);
  return stat(path, &st) == 0;
}

/* DELETE /api/v1/jobs/ID; then the job is gone from the API, the list and
 * the disk (the folder is removed off the loop: waited for). */
static void delete_and_check(const char *id) {
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", g_d.http, id);
  ASSERT(folder_exists(id));
  farm_buf_t b;
  long st = farm_http("DELETE", url, NULL, NULL, 0, &b);
  free(b.data);
  ASSERT(st == 204 || st == 202);
  double t0 = farm_now();
  for (;;) {
    st = farm_http("GET", url, NULL, NULL, 0, &b);
    free(b.data);
    if (st == 404 && !folder_exists(id)) break;
    if (st != 200 && st != 404) printf("GET %s: %ld\n", id, st);
    ASSERT(st == 200 || st == 404);
    ASSERT(farm_now() - t0 < 60);
    usleep(100000);
  }
  cJSON *list = farm_get_json(g_d.http, "/api/v1/jobs");
  const cJSON *e, *jobs = cJSON_GetObjectItemCaseSensitive(list, "jobs");
  ASSERT(cJSON_IsArray(jobs));
  cJSON_ArrayForEach(e, jobs) ASSERT(strcmp(farm_str(e, "id"), id));
  cJSON_Delete(list);
  st = farm_http("DELETE", url, NULL, NULL, 0, &b);
  free(b.data);
  ASSERT_EQ_INT(st, 404);
}

static char *submit_scene_spp(const char *name, int spp, int size) {
  char path[1024], q[200];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  snprintf(q, sizeof(q), "spp=%d&seed=3&width=%d&height=%d&name=%s", spp, size, size, name);
  char *id = farm_submit(g_d.http, scene.data, scene.len, q);
  free(scene.data);
  ASSERT(id != NULL);
  return id;
}

static char *submit_scene(const char *name) { return submit_scene_spp(name, SPP, SIZE); }

/* Waits up to 60 s for a job to be gone from the API and the disk. */
static void wait_gone(const char *id) {
  double t0 = farm_now();
  for (;;) {
    cJSON *j = farm_job_get(g_d.http, id);
    int gone = j == NULL && !folder_exists(id);
    cJSON_Delete(j);
    if (gone) return;
    ASSERT(farm_now() - t0 < 60);
    usleep(100000);
  }
}

/* Class: ended jobs (and their folders) kept forever. --keep-finished 2:
 * of three ended jobs the oldest goes, the two newest stay; restarted with
 * --keep-for 2, those go too. */
static void test_retention(void) {
  stop_workers();
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  start_daemon_with(1, "--keep-finished", "2");
  start_workers();
  char *ids[3];
  for (int i = 0; i < 3; i++) {
    ids[i] = submit_scene_spp("kept", 4, 16);
    cJSON_Delete(job_wait(ids[i], 300, is_over));
  }
  wait_gone(ids[0]);
  for (int i = 1; i < 3; i++) {
    cJSON *j = job_get(ids[i]);
    ASSERT_STREQ(farm_str(j, "state"), "done");
    ASSERT(folder_exists(ids[i]));
    cJSON_Delete(j);
  }
  stop_workers();
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  start_daemon_with(1, "--keep-for", "2");
  start_workers();
  wait_gone(ids[1]);
  wait_gone(ids[2]);
  for (int i = 0; i < 3; i++) free(ids[i]);
}

/* Class: a priority change not taken by the scheduler, or lost on a
 * restart. With no worker, two jobs wait; the younger one is raised, the
 * daemon restarted; once workers come, only the raised one renders. */
static void test_priority(void) {
  stop_workers();
  char *a = submit_scene("older"), *b = submit_scene("younger");
  cJSON *j;
  ASSERT(job_action(b, "priority?priority=abc", &j) == 400);
  ASSERT_STR_CONTAINS(farm_str(j, "error"), "priority");
  cJSON_Delete(j);
  ASSERT(job_action(b, "priority", NULL) == 400);
  ASSERT(job_action(b, "priority?priority=1&x=2", NULL) == 400);
  ASSERT(job_action(b, "priority?priority=1000001", NULL) == 400);
  ASSERT_EQ_INT(job_action(b, "priority?priority=10", &j), 200);
  ASSERT(farm_num(j, "priority") == 10);
  ASSERT(has_action(j, "priority"));
  cJSON_Delete(j);
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  start_daemon(1);
  j = job_get(b);
  ASSERT(farm_num(j, "priority") == 10);
  cJSON_Delete(j);
  start_workers();
  double t0 = farm_now();
  for (;;) {
    cJSON *jb = job_get(b), *ja = job_get(a);
    double spp_b = farm_num(jb, "spp_pt") + farm_num(jb, "spp_lt");
    ASSERT(farm_num(ja, "spp_pt") + farm_num(ja, "spp_lt") == 0);
    ASSERT_STREQ(farm_str(ja, "state"), "queued");
    cJSON_Delete(ja);
    cJSON_Delete(jb);
    if (spp_b >= SPP / 2) break;
    ASSERT(farm_now() - t0 < 300);
    usleep(100000);
  }
  /* Class: a deleted job left in memory, on disk or in the database.
   * One running, one queued; neither is back after a restart. */
  j = job_get(b);
  ASSERT(has_action(j, "delete"));
  cJSON_Delete(j);
  delete_and_check(b);
  delete_and_check(a);
  stop_workers();
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  start_daemon(1);
  start_workers();
  j = job_get(g_done);
  cJSON_Delete(j);
  ASSERT(farm_job_get(g_d.http, a) == NULL && farm_job_get(g_d.http, b) == NULL);
  ASSERT(!folder_exists(a) && !folder_exists(b));
  /* A finished job: forgotten at once. */
  delete_and_check(g_done);
  free(a);
  free(b);
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  test_require_opencl();
  ASSERT(argc == 3);
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[1]);
  snprintf(g_worker_bin, sizeof(g_worker_bin), "%s", argv[2]);
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-lifecycle-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  curl_global_init(CURL_GLOBAL_ALL);
  snprintf(g_data, sizeof(g_data), "%s/data", g_dir);
  snprintf(g_auth, sizeof(g_auth), "%s/auth.json", g_dir);
  ASSERT_EQ_INT(farm_auth_setup(g_daemon_bin, g_auth, g_token), 0);
  start_daemon(0);
  printf("daemon: http %s workers %s (logs in %s)\n", g_d.http, g_d.workers, g_dir);
  start_workers();
  test_pause_resume();
  test_priority();
  test_retention();
  stop_workers();
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  curl_global_cleanup();
  printf("test_lifecycle: passed (logs in %s)\n", g_dir);
  return 0;
}
