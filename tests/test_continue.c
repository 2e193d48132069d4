/*
 * Job lifecycle, part 2 (issue 12, items 1 and 3): continue, finished sums
 * on disk, paused time. On a real farm (a daemon, two one-device workers):
 *
 * - a done job continued (POST .../continue?add=N) ends with exactly the
 *   new counts and the image of a clean local render of all its samples
 *   (1e-4 per tile); its sums were read back from disk (a done job holds
 *   none in memory: the jobs' memory gauge, and an image of it after a
 *   restart); a cancelled job continued renders exactly the indices it
 *   ended without; every bad request is refused naming its parameter;
 * - the daemon killed (IBPT_FAULT_CONTINUE) at each step of a continue
 *   restarts with either the old done job and its image, or the continued
 *   job, which ends with the new counts and the clean image; never a
 *   quarantined job;
 * - a time-limited job with no sample target runs until its limit, not
 *   less, and continues to a new limit; paused time counts neither toward
 *   its limit nor its elapsed time, across a kill -9 of the daemon.
 */
#include "farm_db.h"
#include "farm_image.h"
#include "farm_util.h"
#include "render_util.h"
#include "test_util.h"

#define ASSERT_STREQ(a, b) ASSERT(strcmp((a), (b)) == 0)
#define SEED 9
/* The jobs table's state of a paused job (JOB_STORED_PAUSED, daemon/internal.h). */
#define STORED_PAUSED 100

static farm_fixture_t g_f;

/* Restarts the daemon on the same ports and data folder. */
static void restart_daemon(void) { ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0); }

static long job_action(const char *id, const char *action, cJSON **out) {
  return farm_job_action(g_f.d.http, id, action, out);
}

/* The status of POST .../continue?QUERY; a refusal's error must name `needle`. */
static void expect_continue(const char *id, const char *query, long status, const char *needle) {
  char action[200];
  snprintf(action, sizeof(action), "continue%s%s", *query ? "?" : "", query);
  cJSON *j = NULL;
  long st = job_action(id, action, &j);
  printf("  continue?%-22s -> %ld %s\n", query, st, farm_str(j, "error"));
  ASSERT_EQ_INT(st, status);
  if (needle) ASSERT_STR_CONTAINS(farm_str(j, "error"), needle);
  cJSON_Delete(j);
}

#define has_action farm_has_action

static cJSON *job_get(const char *id) {
  cJSON *j = farm_job_get_wait(g_f.d.http, id);
  ASSERT(j != NULL);
  return j;
}

static cJSON *job_wait(const char *id, double secs, int (*pred)(const cJSON *)) {
  cJSON *j = farm_job_wait(g_f.d.http, id, secs, pred);
  ASSERT(j != NULL);
  return j;
}

static int is_over(const cJSON *j) {
  const char *s = farm_str(j, "state");
  return !strcmp(s, "done") || !strcmp(s, "failed") || !strcmp(s, "cancelled");
}
static int is_rendering(const cJSON *j) { return farm_num(j, "spp_pt") + farm_num(j, "spp_lt") > 0; }
static int is_quiet(const cJSON *j) { return farm_num(j, "inflight") == 0; }

static char *submit(const char *query) { return farm_fixture_submit(&g_f, query); }

/* ibpt_memory_bytes{use="jobs"} from /metrics. */
static double jobs_memory(void) {
  char url[300];
  snprintf(url, sizeof(url), "http://%s/metrics", g_f.d.http);
  farm_buf_t b;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
  const char *k = strstr(b.data, "ibpt_memory_bytes{use=\"jobs\"} ");
  ASSERT(k != NULL);
  double v = atof(k + strlen("ibpt_memory_bytes{use=\"jobs\"} "));
  free(b.data);
  return v;
}

static void expect_done(const char *id, int spp) {
  cJSON *j = job_wait(id, 300, is_over);
  ASSERT_STREQ(farm_str(j, "state"), "done");
  ASSERT_EQ_INT(farm_num(j, "spp_pt"), spp);
  ASSERT_EQ_INT(farm_num(j, "spp_lt"), spp);
  cJSON_Delete(j);
}

/* Class: a continue that re-renders or skips sample indices, or a done
 * job's sums kept in memory. */
static void test_continue_done(void) {
  const int size = 48;
  char q[200];
  snprintf(q, sizeof(q), "spp=16&seed=%d&width=%d&height=%d&name=continued", SEED, size, size);
  char *id = submit(q);
  cJSON *j = job_wait(id, 300, is_over);
  ASSERT(has_action(j, "continue"));
  cJSON_Delete(j);
  expect_done(id, 16);
  /* Its sums are on disk: the jobs hold their blobs only. */
  double mem = jobs_memory();
  printf("jobs' memory with one done %dx%d job: %.0f bytes (its sums would be %d)\n", size, size, mem,
         size * size * 48);
  ASSERT(mem < size * size * 48);
  farm_check_image(g_f.d.http, g_f.dir, id, size, 16, SEED, "done, from disk");

  printf("refusals:\n");
  expect_continue(id, "", 400, "spp");
  expect_continue(id, "spp=8", 400, "spp");
  expect_continue(id, "spp=16", 400, "spp");
  expect_continue(id, "spp=20&add=4", 400, "add");
  expect_continue(id, "spp=abc", 400, "spp");
  expect_continue(id, "add=0", 400, "add");
  expect_continue(id, "time=-1", 400, "time");
  expect_continue(id, "samples=4", 400, "samples");
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/continue?add=4", g_f.d.http, id);
  farm_buf_t b;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 405);
  free(b.data);

  /* Continued, it renders: a second continue is refused. A fast machine
   * can render the added samples before that probe lands; then the probe
   * was a continue (200, 4 more samples), and the job is continued again
   * with four times more until a probe lands while it renders. */
  int spp = 16;
  char action[64];
  for (int tries = 0, add = 16;; tries++, add *= 4) {
    ASSERT(tries < 5);
    snprintf(action, sizeof(action), "continue?add=%d", add);
    ASSERT_EQ_INT(job_action(id, action, &j), 200);
    ASSERT(strcmp(farm_str(j, "state"), "done"));
    ASSERT_EQ_INT(farm_num(j, "spp_target"), spp + add);
    ASSERT(!has_action(j, "continue"));
    cJSON_Delete(j);
    spp += add;
    long st = job_action(id, "continue?add=4", &j);
    printf("  continue?add=4 while it renders -> %ld %s\n", st, farm_str(j, "error"));
    if (st == 409) {
      ASSERT_STR_CONTAINS(farm_str(j, "error"), "only a done or cancelled job");
      cJSON_Delete(j);
      break;
    }
    ASSERT_EQ_INT(st, 200); /* it had ended: the probe continued it by 4 */
    cJSON_Delete(j);
    spp += 4;
    printf("job %s rendered its added samples before the probe landed; a longer continue\n", id);
    expect_done(id, spp);
  }
  expect_done(id, spp);
  char what[64];
  snprintf(what, sizeof(what), "continued 16 -> %d", spp);
  farm_check_image(g_f.d.http, g_f.dir, id, size, spp, SEED, what);
  /* After a restart, the image comes from the checkpoint on disk. */
  ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
  restart_daemon();
  expect_done(id, spp);
  farm_check_image(g_f.d.http, g_f.dir, id, size, spp, SEED, "continued, after a restart");
  /* Continued once more with spp= (the new target). */
  snprintf(action, sizeof(action), "continue?spp=%d", spp + 8);
  ASSERT_EQ_INT(job_action(id, action, NULL), 200);
  expect_done(id, spp + 8);
  farm_check_image(g_f.d.http, g_f.dir, id, size, spp + 8, SEED, "continued by 8 after a restart");
  free(id);
}

/* Class: a cancelled job continued that loses the ranges it was cancelled
 * with (in flight, or holes): its image would miss those indices. */
static void test_continue_cancelled(void) {
  const int size = 32;
  int spp = 256;
  char q[200];
  char *id = NULL;
  cJSON *j = NULL;
  /* The cancel must land while the job renders: a fast idle machine can
   * finish a job between two polls, so a job that ended done first is
   * followed by one four times longer. */
  for (int tries = 0;; tries++, spp *= 4) {
    ASSERT(tries < 5);
    snprintf(q, sizeof(q), "spp=%d&seed=%d&width=%d&height=%d&name=cancelled", spp, SEED, size, size);
    id = submit(q);
    cJSON_Delete(job_wait(id, 300, is_rendering));
    j = NULL;
    long st = job_action(id, "cancel", &j);
    ASSERT(st == 200 || st == 409); /* 409: it had ended already */
    cJSON_Delete(j);
    j = job_wait(id, 300, is_over);
    if (!strcmp(farm_str(j, "state"), "cancelled")) break;
    ASSERT_STREQ(farm_str(j, "state"), "done");
    printf("job %s of %d spp was done before its cancel landed; a longer one\n", id, spp);
    cJSON_Delete(j);
    free(id);
  }
  ASSERT_STREQ(farm_str(j, "state"), "cancelled");
  printf("cancelled at %.0f PT + %.0f LT of %d\n", farm_num(j, "spp_pt"), farm_num(j, "spp_lt"), spp);
  ASSERT(farm_num(j, "spp_pt") < spp || farm_num(j, "spp_lt") < spp);
  ASSERT(has_action(j, "continue"));
  cJSON_Delete(j);
  char action[64];
  snprintf(action, sizeof(action), "continue?spp=%d", spp);
  ASSERT_EQ_INT(job_action(id, action, NULL), 200);
  expect_done(id, spp);
  farm_check_image(g_f.d.http, g_f.dir, id, size, spp, SEED, "cancelled, continued");
  free(id);
}

/* Class: a crash in the middle of a continue leaving a job whose row and
 * checkpoint disagree (quarantined), or counts that are not exact. The
 * daemon is killed at each step: 1 before anything durable, 2 once the
 * row has the new targets, 3 once the checkpoint has them too. */
static void test_continue_kills(void) {
  const int size = 32;
  char q[200];
  snprintf(q, sizeof(q), "spp=8&seed=%d&width=%d&height=%d&name=killed", SEED, size, size);
  char *id = submit(q);
  expect_done(id, 8);
  int spp = 8;
  for (int step = 1; step <= 3; step++) {
    ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
    char s[8];
    snprintf(s, sizeof(s), "%d", step);
    setenv("IBPT_FAULT_CONTINUE", s, 1);
    restart_daemon();
    unsetenv("IBPT_FAULT_CONTINUE");
    expect_done(id, spp); /* loaded done, its sums on disk */
    long st = job_action(id, "continue?add=8", NULL);
    ASSERT_EQ_INT(farm_wait_exit(g_f.d.pid, 120), 128 + SIGKILL);
    restart_daemon();
    cJSON *j = job_wait(id, 300, is_over);
    printf("killed at continue step %d (reply %ld): restarted %s with %.0f + %.0f spp, error %s\n", step, st,
           farm_str(j, "state"), farm_num(j, "spp_pt"), farm_num(j, "spp_lt"), farm_str(j, "error"));
    ASSERT_STREQ(farm_str(j, "state"), "done");
    cJSON_Delete(j);
    if (step > 1) spp += 8; /* the row said continued: it renders on */
    expect_done(id, spp);
    char what[64];
    snprintf(what, sizeof(what), "killed at continue step %d", step);
    farm_check_image(g_f.d.http, g_f.dir, id, size, spp, SEED, what);
  }
  free(id);
}

/* Class: a time-limited job without a sample target that ends before its
 * limit (it once ended whenever nothing was in flight), and paused time
 * counted toward the limit or the elapsed time, also across a kill -9. */
static void test_time_limits(void) {
  char *id = submit("spp=0&time=3&seed=4&width=32&height=32&name=timed");
  double t0 = farm_now();
  cJSON *j = job_wait(id, 300, is_over);
  double wall = farm_now() - t0, elapsed = farm_num(j, "elapsed_seconds");
  printf("time=3, spp=0: %s after %.2f s (elapsed %.3f s), %.0f + %.0f spp\n", farm_str(j, "state"), wall,
         elapsed, farm_num(j, "spp_pt"), farm_num(j, "spp_lt"));
  ASSERT_STREQ(farm_str(j, "state"), "done");
  ASSERT(elapsed >= 3.0);
  /* Its assignments are sized to end by the limit (plan_fit_time): it ends
   * within a tick, transfers and misjudged speeds of it, not an assignment
   * or two (2 s each, sized from one-sample speeds 4-5x off) later, as it
   * did (+4.2 and +7.8 s here before plan_fit_time). The bound is one such
   * assignment, loose for a loaded machine's changing speeds (+0.01 to
   * +0.2 s measured here, idle). On a machine at load 18 it ended +2.5 s
   * late (speeds changing under the load), so the bound is two such
   * assignments; the exact bound (2 ms) is test_scheduler's, on the model
   * with `now` as an argument, where the old sizing is caught 3.4 s late. */
  ASSERT(elapsed <= 3.0 + 2 * 2.0 /* DAEMON_ASSIGN_SECONDS */);
  ASSERT(farm_num(j, "spp_pt") > 0 && farm_num(j, "spp_lt") > 0);
  double pt = farm_num(j, "spp_pt");
  cJSON_Delete(j);
  expect_continue(id, "add=4", 400, "add");
  expect_continue(id, "time=2", 400, "time");
  /* (It ends once its last assignments are in: elapsed passes the limit.) */
  double limit = elapsed + 2;
  char action[64];
  snprintf(action, sizeof(action), "continue?time=%.3f", limit);
  ASSERT_EQ_INT(job_action(id, action, NULL), 200);
  j = job_wait(id, 300, is_over);
  printf("continued to time=%.3f: %s, elapsed %.3f s, %.0f + %.0f spp\n", limit, farm_str(j, "state"),
         farm_num(j, "elapsed_seconds"), farm_num(j, "spp_pt"), farm_num(j, "spp_lt"));
  ASSERT_STREQ(farm_str(j, "state"), "done");
  ASSERT(farm_num(j, "elapsed_seconds") >= limit);
  ASSERT(farm_num(j, "spp_pt") > pt);
  cJSON_Delete(j);
  free(id);

  /* Paused for longer than its whole limit, killed while paused. The
   * pause must land while it renders: on a slow machine the first results
   * can come late in a short limit, so a job that ended before its pause
   * is followed by one with a limit four times longer. */
  double limit_p = 4, e1 = 0;
  for (int tries = 0;; tries++, limit_p *= 4) {
    ASSERT(tries < 3);
    char q[200];
    snprintf(q, sizeof(q), "spp=0&time=%g&seed=5&width=32&height=32&name=paused", limit_p);
    id = submit(q);
    cJSON_Delete(job_wait(id, 300, is_rendering));
    long st = job_action(id, "pause", NULL);
    ASSERT(st == 200 || st == 409); /* 409: it had ended */
    j = st == 200 ? job_wait(id, 120, is_quiet) : NULL;
    e1 = j ? farm_num(j, "elapsed_seconds") : 0;
    if (j && !strcmp(farm_str(j, "state"), "paused")) break;
    printf("time-limited job %s (%g s) ended before its pause landed; a longer one\n", id, limit_p);
    cJSON_Delete(j);
    free(id);
  }
  cJSON_Delete(j);
  sleep((unsigned)limit_p + 1);
  j = job_get(id);
  double e2 = farm_num(j, "elapsed_seconds");
  printf("paused at elapsed %.3f s; %.0f s later %.3f s (%s)\n", e1, limit_p + 1, e2, farm_str(j, "state"));
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT(e2 == e1);
  ASSERT(e1 < limit_p);
  cJSON_Delete(j);
  /* The pause is durable before the kill: its row is committed in a batch
   * off the loop, after the pause answered (waited for); its checkpoint
   * is one of the ten or more taken (every 0.5 s) while it stayed paused. */
  char sql[128];
  snprintf(sql, sizeof(sql), "SELECT state FROM jobs WHERE id = %s", id);
  ASSERT_EQ_INT((int)farm_db_wait(g_f.data, sql, STORED_PAUSED, 0, 60), STORED_PAUSED);
  ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGKILL), 128 + SIGKILL);
  restart_daemon();
  j = job_get(id);
  double e3 = farm_num(j, "elapsed_seconds");
  printf("after kill -9 and restart: %s, elapsed %.3f s\n", farm_str(j, "state"), e3);
  ASSERT_STREQ(farm_str(j, "state"), "paused");
  ASSERT_NEAR(e3, e1, 1e-3);
  cJSON_Delete(j);
  sleep(2);
  j = job_get(id);
  ASSERT_NEAR(farm_num(j, "elapsed_seconds"), e1, 1e-3);
  cJSON_Delete(j);
  ASSERT_EQ_INT(job_action(id, "resume", NULL), 200);
  t0 = farm_now();
  j = job_wait(id, 300, is_over);
  wall = farm_now() - t0;
  printf("resumed: %s after %.2f s more, elapsed %.3f s\n", farm_str(j, "state"), wall,
         farm_num(j, "elapsed_seconds"));
  ASSERT_STREQ(farm_str(j, "state"), "done");
  ASSERT(farm_num(j, "elapsed_seconds") >= limit_p);
  ASSERT(wall >= limit_p - e1 - 0.25); /* the rest of its limit, rendered after the resume */
  cJSON_Delete(j);
  free(id);
}

int main(int argc, char **argv) {
  test_require_opencl();
  ASSERT(argc == 3);
  ASSERT_EQ_INT(farm_fixture_start(&g_f, "continue", argv[1], argv[2]), 0);
  farm_fixture_start_workers(&g_f);
  const char *only = getenv("IBPT_TEST_ONLY");
  if (!only || !strcmp(only, "done")) test_continue_done();
  if (!only || !strcmp(only, "cancelled")) test_continue_cancelled();
  if (!only || !strcmp(only, "kills")) test_continue_kills();
  if (!only || !strcmp(only, "time")) test_time_limits();
  ASSERT_EQ_INT(farm_fixture_stop(&g_f, 0), 0);
  printf("test_continue: passed (logs in %s)\n", g_f.dir);
  return 0;
}
