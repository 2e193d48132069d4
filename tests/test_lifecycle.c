/*
 * Job lifecycle on a real farm (issue 12, item 1): pause and resume. A
 * paused job gets no new assignments while its in-flight ones finish and
 * merge; its state "paused" survives a daemon restart; resumed, it ends
 * with exactly the requested sample counts. A priority change reorders
 * waiting jobs and survives a restart. DELETE removes a job, whatever its
 * state, from memory, disk and database; --keep-finished and --keep-for
 * forget ended jobs. Actions offered in the job's
 * "actions" match what the daemon accepts. A worker stopped (SIGTERM)
 * mid-job takes no new assignment: it leaves once its running ones are in.
 */
#include "farm_util.h"
#include "render_util.h"
#include "test_util.h"

#define ASSERT_STREQ(a, b) ASSERT(strcmp((a), (b)) == 0)

#define SIZE 64
#define SPP 2048

static farm_fixture_t g_f;
static char g_done[32]; /* the job test_pause_resume() finished */

/* Restarts the daemon on the same ports, with one more option and its
 * value (`opt`, `val`; NULL: none). */
static void restart_daemon_with(const char *opt, const char *val) {
  ASSERT_EQ_INT(farm_fixture_restart_daemon_with(&g_f, opt, val), 0);
}

static void restart_daemon(void) { restart_daemon_with(NULL, NULL); }

static void start_workers(void) { farm_fixture_start_workers(&g_f); }

static void stop_workers(void) { farm_fixture_stop_workers(&g_f); }

static long job_action(const char *id, const char *action, cJSON **out) {
  return farm_job_action(g_f.d.http, id, action, out);
}

#define has_action farm_has_action

/* The job's JSON, waiting up to 60 s for the daemon to answer. */
static cJSON *job_get(const char *id) {
  cJSON *j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  return j;
}

/* Waits until `pred` holds for the job (up to `secs`); returns its JSON. */
static cJSON *job_wait(const char *id, double secs, int (*pred)(const cJSON *)) {
  cJSON *j = farm_job_wait(g_f.d.http, id, secs, pred);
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

static int is_rendering_or_over(const cJSON *j) { return is_rendering(j) || is_over(j); }

/* Submits the pause test's job of `spp` samples per pixel and pauses it
 * once it renders. Returns its id (the caller frees), or NULL when it
 * ended, or had every sample, before the pause landed: a fast machine can
 * finish a job between two polls. */
static char *submit_and_pause(int spp, double *pt, double *lt) {
  char q[200];
  snprintf(q, sizeof(q), "spp=%d&seed=3&width=%d&height=%d&name=lifecycle", spp, SIZE, SIZE);
  char *id = farm_fixture_submit(&g_f, q);

  cJSON *j = job_wait(id, 300, is_rendering_or_over);
  int over = is_over(j);
  if (!over) {
    ASSERT(has_action(j, "pause"));
    ASSERT(!has_action(j, "resume"));
  }
  cJSON_Delete(j);
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/pause", g_f.d.http, id);
  farm_buf_t b;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 405);
  free(b.data);
  long st = over ? 409 : job_action(id, "pause", &j);
  if (st == 409) { /* it had ended */
    if (!over) cJSON_Delete(j);
    printf("job %s of %d spp ended before its pause landed\n", id, spp);
    free(id);
    return NULL;
  }
  ASSERT_EQ_INT(st, 200);
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT(has_action(j, "resume"));
  ASSERT(!has_action(j, "pause"));
  ASSERT(has_action(j, "cancel"));
  cJSON_Delete(j);
  ASSERT_EQ_INT(job_action(id, "pause", NULL), 200); /* idempotent */

  /* In-flight assignments finish and merge; then nothing moves. */
  j = job_wait(id, 120, is_quiet);
  *pt = farm_num(j, "spp_pt"), *lt = farm_num(j, "spp_lt");
  if (is_over(j) || (*pt >= spp && *lt >= spp)) {
    printf("job %s of %d spp got all its samples from the assignments in flight at its pause (%s)\n", id, spp,
           farm_str(j, "state"));
    cJSON_Delete(j);
    free(id);
    return NULL;
  }
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT(farm_num(j, "eta_seconds") < 0);
  cJSON_Delete(j);
  return id;
}

/* Waits until the workers named w0 and w1 are both connected with their
 * devices (a restarted farm's workers take a while on a loaded machine). */
static void wait_workers(void) {
  for (double t0 = farm_now();; usleep(100000)) {
    ASSERT(farm_now() - t0 < 300);
    cJSON *w = farm_get_json(g_f.d.http, "/api/v1/workers"), *wk;
    int n = 0;
    cJSON_ArrayForEach(wk, cJSON_GetObjectItemCaseSensitive(w, "workers"))
      n += cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(wk, "devices")) > 0;
    cJSON_Delete(w);
    if (n == 2) return;
  }
}

static void delete_and_check(const char *id);

/* That the paused job `id` (with `pt` + `lt` merged) got nothing while
 * workers were there to take it: a probe job, younger and so queued after
 * it, is submitted and rendered to its end, which takes the scheduler
 * handing out work with the paused job ahead in the queue (a fixed sleep
 * proves that only on a machine as fast as the one that chose it). The
 * probe is deleted again. */
static void expect_paused_untouched(const char *id, double pt, double lt) {
  char *probe = farm_fixture_submit(&g_f, "spp=2&seed=5&width=16&height=16&name=probe");
  cJSON *j = job_wait(probe, 300, is_over);
  ASSERT_STREQ(farm_str(j, "state"), "done");
  cJSON_Delete(j);
  j = job_get(id);
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT(farm_num(j, "spp_pt") == pt && farm_num(j, "spp_lt") == lt);
  ASSERT(farm_num(j, "inflight") == 0);
  ASSERT(has_action(j, "resume"));
  cJSON_Delete(j);
  delete_and_check(probe);
  free(probe);
}

/* Class: a paused job handed new work, or its pause lost on a restart.
 * The pause must land while the job renders: a job that ended first is
 * followed by one four times longer. */
static void test_pause_resume(void) {
  int spp = SPP;
  double pt = 0, lt = 0;
  char *id = NULL;
  for (int tries = 0; !(id = submit_and_pause(spp, &pt, &lt)); tries++, spp *= 4) ASSERT(tries < 4);
  expect_paused_untouched(id, pt, lt);
  printf("paused at %.0f PT + %.0f LT spp of %d; a younger job rendered meanwhile\n", pt, lt, spp);
  cJSON *j;
  char url[400];
  farm_buf_t b;

  /* A restart keeps it paused, with its counts, while workers are there. */
  stop_workers();
  ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
  restart_daemon();
  start_workers();
  wait_workers();
  expect_paused_untouched(id, pt, lt);

  /* Resumed: it ends with exactly the target, in the image too. */
  ASSERT_EQ_INT(job_action(id, "resume", &j), 200);
  ASSERT(strcmp(farm_str(j, "state"), "paused"));
  cJSON_Delete(j);
  j = job_wait(id, 300, is_over);
  ASSERT_STREQ(farm_str(j, "state"), "done");
  ASSERT(farm_num(j, "spp_pt") == spp && farm_num(j, "spp_lt") == spp);
  ASSERT(!has_action(j, "pause") && !has_action(j, "resume"));
  cJSON_Delete(j);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", g_f.d.http, id);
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
  snprintf(path, sizeof(path), "%s/jobs/%s", g_f.data, id);
  return stat(path, &st) == 0;
}

/* DELETE /api/v1/jobs/ID; then the job is gone from the API, the list and
 * the disk (the folder is removed off the loop: waited for). */
static void delete_and_check(const char *id) {
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", g_f.d.http, id);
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
  cJSON *list = farm_get_json(g_f.d.http, "/api/v1/jobs");
  const cJSON *e, *jobs = cJSON_GetObjectItemCaseSensitive(list, "jobs");
  ASSERT(cJSON_IsArray(jobs));
  cJSON_ArrayForEach(e, jobs) ASSERT(strcmp(farm_str(e, "id"), id));
  cJSON_Delete(list);
  st = farm_http("DELETE", url, NULL, NULL, 0, &b);
  free(b.data);
  ASSERT_EQ_INT(st, 404);
}

static char *submit_scene_spp(const char *name, int spp, int size) {
  char q[200];
  snprintf(q, sizeof(q), "spp=%d&seed=3&width=%d&height=%d&name=%s", spp, size, size, name);
  return farm_fixture_submit(&g_f, q);
}

/* Waits up to 60 s for a job to be gone from the API and the disk. */
static void wait_gone(const char *id) {
  double t0 = farm_now();
  for (;;) {
    cJSON *j = farm_job_get(g_f.d.http, id);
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
  ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
  restart_daemon_with("--keep-finished", "2");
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
  ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
  restart_daemon_with("--keep-for", "2");
  start_workers();
  wait_gone(ids[1]);
  wait_gone(ids[2]);
  for (int i = 0; i < 3; i++) free(ids[i]);
}

/* One round of the priority test with jobs of `spp`: a and b submitted
 * with no worker, b raised, the daemon restarted, workers started. 1 when
 * a stayed queued, with nothing, until b had a quarter of its samples; 0
 * when a started first (a fast machine can hand out all of a short b, and
 * start a, between two polls): a longer round is needed. */
static int priority_round(int spp, char **a, char **b) {
  stop_workers();
  *a = submit_scene_spp("older", spp, SIZE), *b = submit_scene_spp("younger", spp, SIZE);
  cJSON *j;
  ASSERT(job_action(*b, "priority?priority=abc", &j) == 400);
  ASSERT_STR_CONTAINS(farm_str(j, "error"), "priority");
  cJSON_Delete(j);
  ASSERT(job_action(*b, "priority", NULL) == 400);
  ASSERT(job_action(*b, "priority?priority=1&x=2", NULL) == 400);
  ASSERT(job_action(*b, "priority?priority=1000001", NULL) == 400);
  ASSERT_EQ_INT(job_action(*b, "priority?priority=10", &j), 200);
  ASSERT(farm_num(j, "priority") == 10);
  ASSERT(has_action(j, "priority"));
  cJSON_Delete(j);
  ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
  restart_daemon();
  j = job_get(*b);
  ASSERT(farm_num(j, "priority") == 10);
  cJSON_Delete(j);
  start_workers();
  for (double t0 = farm_now();; usleep(50000)) {
    ASSERT(farm_now() - t0 < 300);
    /* a before b: a's emptiness is seen no later than b's progress. */
    cJSON *ja = job_get(*a), *jb = job_get(*b);
    double spp_b = farm_num(jb, "spp_pt") + farm_num(jb, "spp_lt");
    int a_started = farm_num(ja, "spp_pt") + farm_num(ja, "spp_lt") > 0 || strcmp(farm_str(ja, "state"), "queued");
    cJSON_Delete(ja);
    cJSON_Delete(jb);
    if (a_started) {
      /* Rightly once all of b is handed out (in flight or merged): on a
       * short job that can be before b is seen at a quarter. A scheduler
       * that ignores the priority starts a at once in every round. */
      printf("job %s started before job %s (%d spp) was seen at a quarter (%.0f); a longer round\n", *a, *b, spp,
             spp_b);
      return 0;
    }
    if (spp_b >= spp / 2) return 1;
  }
}

/* Class: a priority change not taken by the scheduler, or lost on a
 * restart. With no worker, two jobs wait; the younger one is raised, the
 * daemon restarted; once workers come, only the raised one renders (until
 * a quarter of it is merged: rounds of four times longer jobs until that
 * is seen, at most four). */
static void test_priority(void) {
  char *a, *b;
  for (int tries = 0, spp = SPP; !priority_round(spp, &a, &b); tries++, spp *= 4) {
    ASSERT(tries < 3);
    delete_and_check(b);
    delete_and_check(a);
    free(a);
    free(b);
  }
  cJSON *j;
  /* Class: a deleted job left in memory, on disk or in the database.
   * One running, one queued; neither is back after a restart. */
  j = job_get(b);
  ASSERT(has_action(j, "delete"));
  cJSON_Delete(j);
  delete_and_check(b);
  delete_and_check(a);
  stop_workers();
  ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
  restart_daemon();
  start_workers();
  j = job_get(g_done);
  cJSON_Delete(j);
  ASSERT(farm_job_get(g_f.d.http, a) == NULL && farm_job_get(g_f.d.http, b) == NULL);
  ASSERT(!folder_exists(a) && !folder_exists(b));
  /* A finished job: forgotten at once. */
  delete_and_check(g_done);
  free(a);
  free(b);
}

/* Class: a worker told to stop (SIGTERM) that goes on taking the new
 * assignments the daemon sends it (each result freeing a slot), so that
 * it leaves only once the farm runs out of work. It finishes its running
 * assignments and exits 0 while the job goes on with the other worker; a
 * job that a fast machine ended first is followed by one four times
 * longer. */
static void test_sigterm_worker_leaves(void) {
  char *id = NULL;
  for (int tries = 0, spp = SPP;; tries++, spp *= 4) {
    ASSERT(tries < 4);
    id = submit_scene_spp("sigterm", spp, SIZE);
    cJSON_Delete(job_wait(id, 300, is_rendering_or_over));
    double t0 = farm_now();
    int st = farm_fixture_stop_worker(&g_f, 0, SIGTERM); /* -1: still there after 30 s (killed) */
    cJSON *j = job_get(id);
    int over = is_over(j);
    printf("worker w0 stopped (SIGTERM) while job %s (%d spp) renders: exit %d after %.1f s, the job %s\n", id, spp,
           st, farm_now() - t0, farm_str(j, "state"));
    cJSON_Delete(j);
    ASSERT_EQ_INT(st, 0);
    farm_fixture_start_worker(&g_f, 0);
    if (!over) break;
    delete_and_check(id);
    free(id);
  }
  delete_and_check(id); /* the other worker renders the rest of it meanwhile */
  free(id);
}

int main(int argc, char **argv) {
  test_require_opencl();
  ASSERT(argc == 3);
  ASSERT_EQ_INT(farm_fixture_start(&g_f, "lifecycle", argv[1], argv[2]), 0);
  start_workers();
  test_pause_resume();
  test_sigterm_worker_leaves();
  test_priority();
  test_retention();
  ASSERT_EQ_INT(farm_fixture_stop(&g_f, 0), 0);
  printf("test_lifecycle: passed (logs in %s)\n", g_f.dir);
  return 0;
}
