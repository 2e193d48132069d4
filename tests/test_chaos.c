/*
 * Chaos test: a farm of a daemon and two workers renders a series of jobs
 * while a seeded random schedule kills (kill -9) or freezes (SIGSTOP, then
 * SIGCONT) any of the three processes at random moments, including right
 * after a job's last results and right after it shows as done. The daemon
 * restarts on the same ports and data folder; killed workers restart.
 *
 * Every job must end done with exactly the requested sample counts, and
 * its final EXR must agree with a clean local render of the same sample
 * indices (tiles to 1e-4 relative: a sample merged twice or lost moves a
 * tile by percents). A job that showed as done must still be done, with
 * the same counts, after any later kill.
 *
 * Each round deals one to three random blows while its job runs, and one
 * in two rounds ends with a kill right after the last results or right
 * after done.
 *
 * usage: test_chaos DAEMON WORKER [ROUNDS]   (IBPT_CHAOS_ROUNDS, default 20)
 * With IBPT_CHAOS_REPORT=FILE it writes its figures there as Markdown.
 */
#include <math.h>

#include "farm_image.h"
#include "farm_util.h"
#include "ibpt/image.h"
#include "render_util.h"
#include "test_util.h"

static farm_fixture_t g_f;
static int g_daemon_stopped, g_worker_stopped[2];

static uint64_t g_rng = 20261216;
static double urand(void) {
  g_rng = g_rng * 6364136223846793005ull + 1442695040888963407ull;
  return (double)(g_rng >> 11) / 9007199254740992.0;
}

/* What the schedule did, for the report. */
enum { A_KILL_DAEMON, A_KILL_WORKER, A_STOP_DAEMON, A_STOP_WORKER, A_KILL_AFTER_LAST, A_KILL_AFTER_DONE, A_COUNT };
static const char *const g_action_names[A_COUNT] = {
    "kill -9 of the daemon mid-job",     "kill -9 of a worker",
    "SIGSTOP of the daemon (0.2-8 s)",   "SIGSTOP of a worker (0.2-9 s)",
    "kill -9 of the daemon right after the last results", "kill -9 of the daemon right after done"};
static int g_actions[A_COUNT];

static void restart_daemon(void) {
  ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0);
  g_daemon_stopped = 0;
}

static void start_worker(int i) {
  farm_fixture_start_worker(&g_f, i);
  g_worker_stopped[i] = 0;
}

static void kill_daemon_and_restart(void) {
  if (g_daemon_stopped) kill(g_f.d.pid, SIGCONT);
  farm_stop(g_f.d.pid, SIGKILL);
  usleep((useconds_t)(300000 * urand()));
  restart_daemon();
}

static cJSON *job_get(const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  return farm_get_json(g_f.d.http, path);
}

static char *submit(int spp, int size, uint32_t seed) {
  char path[1024], url[1400];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene, resp;
  ASSERT(farm_read_file(path, &scene) == 0);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?spp=%d&seed=%u&width=%d&height=%d&name=chaos", g_f.d.http,
           spp, seed, size, size);
  long st = -1;
  /* The daemon may be frozen or restarting from the previous round. */
  for (double t0 = farm_now(); farm_now() - t0 < 60; usleep(100000)) {
    st = farm_http("POST", url, "application/json", scene.data, scene.len, &resp);
    if (st == 201) break;
    free(resp.data);
  }
  ASSERT_EQ_INT(st, 201);
  free(scene.data);
  cJSON *j = cJSON_Parse(resp.data);
  free(resp.data);
  char *id = strdup(farm_str(j, "id"));
  cJSON_Delete(j);
  return id;
}

/* Resumes whatever the schedule froze. */
static void resume_all(void) {
  if (g_daemon_stopped) kill(g_f.d.pid, SIGCONT);
  g_daemon_stopped = 0;
  for (int i = 0; i < 2; i++) {
    if (g_worker_stopped[i]) kill(g_f.w[i], SIGCONT);
    g_worker_stopped[i] = 0;
  }
}

/* One random action while the job runs. */
static void chaos_action(void) {
  double u = urand();
  if (u < 0.25) {
    kill_daemon_and_restart();
    g_actions[A_KILL_DAEMON]++;
  } else if (u < 0.5) {
    int w = urand() < 0.5 ? 0 : 1;
    if (g_worker_stopped[w]) kill(g_f.w[w], SIGCONT);
    farm_stop(g_f.w[w], SIGKILL);
    start_worker(w);
    g_actions[A_KILL_WORKER]++;
  } else if (u < 0.75) {
    /* Frozen up to 8 s: longer than the workers' heartbeat timeout. */
    kill(g_f.d.pid, SIGSTOP);
    g_daemon_stopped = 1;
    usleep((useconds_t)(200000 + 7800000 * urand() * urand()));
    kill(g_f.d.pid, SIGCONT);
    g_daemon_stopped = 0;
    g_actions[A_STOP_DAEMON]++;
  } else {
    int w = urand() < 0.5 ? 0 : 1;
    kill(g_f.w[w], SIGSTOP);
    g_worker_stopped[w] = 1;
    usleep((useconds_t)(200000 + 8800000 * urand() * urand()));
    kill(g_f.w[w], SIGCONT);
    g_worker_stopped[w] = 0;
    g_actions[A_STOP_WORKER]++;
  }
}

/* Checks the finished job: done, exact counts, image equal to a clean
 * render of the same sample indices. */
static void check_job(const char *id, int spp, int size, uint32_t seed, ibpt_device_t **devs, int ndev) {
  cJSON *s = NULL;
  for (double t0 = farm_now(); !s && farm_now() - t0 < 60; usleep(100000)) s = job_get(id);
  ASSERT(s != NULL);
  if (strcmp(farm_str(s, "state"), "done") != 0)
    fprintf(stderr, "job %s: state %s: %s\n", id, farm_str(s, "state"), farm_str(s, "error"));
  ASSERT(!strcmp(farm_str(s, "state"), "done"));
  ASSERT_EQ_INT(farm_num(s, "spp_pt"), spp);
  ASSERT_EQ_INT(farm_num(s, "spp_lt"), spp);
  cJSON_Delete(s);
  char what[64];
  snprintf(what, sizeof(what), "job %s after chaos", id);
  farm_check_image_on(devs, ndev, g_f.d.http, g_f.dir, id, size, spp, (int)seed, what);
}

int main(int argc, char **argv) {
  test_require_opencl();
  ASSERT(argc == 3 || argc == 4);
  int rounds = 20;
  const char *env = getenv("IBPT_CHAOS_ROUNDS");
  if (argc == 4) rounds = atoi(argv[3]);
  else if (env) rounds = atoi(env);
  ASSERT(rounds >= 1 && rounds <= 1000);
  ASSERT_EQ_INT(farm_fixture_start(&g_f, "chaos", argv[1], argv[2]), 0);
  printf("%d rounds\n", rounds);
  start_worker(0);
  start_worker(1);
  ibpt_device_t *devs[2];
  int ndev = open_test_devices(devs, 2);
  ASSERT(ndev >= 1);

  double t_start = farm_now(), worst_round = 0;
  char **done_ids = calloc((size_t)rounds, sizeof(char *));
  int *done_spp = calloc((size_t)rounds, sizeof(int));
  for (int round = 0; round < rounds; round++) {
    double t0 = farm_now();
    /* Small and large films, short and long jobs. */
    int size = round % 3 == 2 ? 192 : (round % 3 == 1 ? 64 : 32);
    int spp = size == 192 ? 8 : 16 + 8 * (round % 4);
    uint32_t seed = 100u + (uint32_t)round;
    char *id = submit(spp, size, seed);
    /* Where this round's last blow falls: mid-job, right after the last
     * results, or right after done. */
    double u = urand();
    int tail = u < 0.25 ? A_KILL_AFTER_LAST : (u < 0.45 ? A_KILL_AFTER_DONE : -1);
    /* One to three blows while it runs; the first soon, so that short
     * jobs get one too. */
    double next = farm_now() + 0.05 + 0.5 * urand();
    int blows = 1 + (int)(3 * urand()), dealt = 0;
    int tail_done = 0;
    for (;;) {
      ASSERT(farm_now() - t0 < 240);
      cJSON *s = job_get(id);
      if (s) {
        const char *st = farm_str(s, "state");
        double merged = farm_num(s, "spp_pt") + farm_num(s, "spp_lt");
        int over = !strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "cancelled");
        if (!tail_done && tail == A_KILL_AFTER_LAST && merged >= 2.0 * spp * 0.9) {
          kill_daemon_and_restart();
          g_actions[A_KILL_AFTER_LAST]++;
          tail_done = 1;
          over = 0;
        } else if (!tail_done && over && (tail == A_KILL_AFTER_DONE || dealt == 0)) {
          /* Also when the job ended before any blow fell: no round goes
           * untouched. */
          kill_daemon_and_restart();
          g_actions[A_KILL_AFTER_DONE]++;
          tail_done = 1;
          over = 0;
        }
        cJSON_Delete(s);
        if (over) break;
      }
      if (dealt < blows && farm_now() >= next) {
        chaos_action();
        dealt++;
        next = farm_now() + 0.3 + 2.0 * urand();
      }
      usleep(20000);
    }
    resume_all();
    check_job(id, spp, size, seed, devs, ndev);
    done_ids[round] = id;
    done_spp[round] = spp;
    /* Every job done so far is still done, with its counts, after all the
     * kills since. */
    for (int k = 0; k <= round; k++) {
      cJSON *s = NULL;
      for (double tw = farm_now(); !s && farm_now() - tw < 60; usleep(100000)) s = job_get(done_ids[k]);
      ASSERT(s != NULL);
      ASSERT(!strcmp(farm_str(s, "state"), "done"));
      ASSERT_EQ_INT(farm_num(s, "spp_pt"), done_spp[k]);
      ASSERT_EQ_INT(farm_num(s, "spp_lt"), done_spp[k]);
      cJSON_Delete(s);
    }
    double dt = farm_now() - t0;
    if (dt > worst_round) worst_round = dt;
    printf("round %d: job %s %dx%d, %d+%d spp: done, exact, equal to a clean render (%.1f s)\n", round + 1,
           id, size, size, spp, spp, dt);
  }
  double total = farm_now() - t_start;
  int nactions = 0;
  for (int a = 0; a < A_COUNT; a++) nactions += g_actions[a];
  printf("%d rounds, %d actions, %.1f s\n", rounds, nactions, total);
  for (int a = 0; a < A_COUNT; a++) printf("  %-55s %d\n", g_action_names[a], g_actions[a]);
  const char *report = getenv("IBPT_CHAOS_REPORT");
  if (report) {
    FILE *f = fopen(report, "w");
    ASSERT(f != NULL);
    fprintf(f, "| rounds | jobs done with exact counts and a clean-render image | actions | total s | worst round s |\n");
    fprintf(f, "|---|---|---|---|---|\n| %d | %d of %d | %d | %.1f | %.1f |\n\n", rounds, rounds, rounds, nactions,
            total, worst_round);
    fprintf(f, "| action | times |\n|---|---|\n");
    for (int a = 0; a < A_COUNT; a++) fprintf(f, "| %s | %d |\n", g_action_names[a], g_actions[a]);
    fclose(f);
  }
  for (int k = 0; k < rounds; k++) free(done_ids[k]);
  free(done_ids);
  free(done_spp);
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
  ASSERT_EQ_INT(farm_fixture_stop(&g_f, 1), 0);
  printf("test_chaos: all passed\n");
  return 0;
}
