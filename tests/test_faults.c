/*
 * Fault test, bounded in time: a job renders while workers are killed
 * (kill -9) and restarted at random and the daemon is killed (kill -9) and
 * restarted twice on the same ports and data folder. The daemon resumes
 * from its last checkpoint; the final image must have exactly the
 * requested sample counts and agree with a clean local render of the same
 * sample indices (to float summation order: a sample merged twice or
 * skipped would move a tile by percents).
 * Then device faults: a worker whose device fails every launch (the
 * IBPT_FAULT_DEVICE hook) is marked failed and its assignments reissued,
 * the job still finishes with exact counts; with only failing devices left
 * a job ends as failed, with the reason.
 */
#include <math.h>

#include "farm_util.h"
#include "ibpt/image.h"
#include "render_util.h"
#include "test_util.h"

#define SIZE 96
#define SPP 96

static char g_dir[256], g_daemon_bin[512], g_worker_bin[512], g_token[128], g_auth[300], g_data[300];
static daemon_proc_t g_d;
static pid_t g_w[2];

static uint64_t g_rng = 20261212;
static double urand(void) {
  g_rng = g_rng * 6364136223846793005ull + 1442695040888963407ull;
  return (double)(g_rng >> 11) / 9007199254740992.0;
}

/* Starts (or restarts, on the same ports) the daemon, checkpointing every
 * half second. */
static void start_daemon(int restart) {
  char log[300];
  snprintf(log, sizeof(log), "%s/daemon.log", g_dir);
  if (!restart) {
    ASSERT_EQ_INT(farm_start_daemon(g_daemon_bin, g_data, log, g_auth, &g_d), 0);
    return;
  }
  pid_t pid = fork();
  if (pid == 0) {
    int lf = open(log, O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (lf >= 0) {
      dup2(lf, 1);
      dup2(lf, 2);
    }
    farm_child_env();
    execl(g_daemon_bin, g_daemon_bin, "--http", g_d.http, "--workers", g_d.workers, "--data", g_data, "--auth",
          g_auth, "--checkpoint", "0.5", (char *)NULL);
    _exit(127);
  }
  g_d.pid = pid;
}

static void start_worker(int i) {
  char log[300], dev[4], name[8];
  snprintf(log, sizeof(log), "%s/worker%d.log", g_dir, i);
  snprintf(dev, sizeof(dev), "%d", i);
  snprintf(name, sizeof(name), "w%d", i);
  g_w[i] = farm_start_worker(g_worker_bin, g_d.workers, dev, name, log);
}

/* The job's JSON, or NULL while the daemon is down. */
static cJSON *job_get(const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  return farm_get_json(g_d.http, path);
}

static char *submit(int spp, int size) {
  char path[1024], url[1400];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene, resp;
  ASSERT(farm_read_file(path, &scene) == 0);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?spp=%d&seed=9&width=%d&height=%d&name=devfault", g_d.http,
           spp, size, size);
  ASSERT_EQ_INT(farm_http("POST", url, "application/json", scene.data, scene.len, &resp), 201);
  free(scene.data);
  cJSON *j = cJSON_Parse(resp.data);
  free(resp.data);
  char *id = strdup(farm_str(j, "id"));
  cJSON_Delete(j);
  return id;
}

static cJSON *wait_end(const char *id) {
  double t0 = farm_now();
  for (;;) {
    ASSERT(farm_now() - t0 < 120);
    cJSON *s = job_get(id);
    if (s) {
      const char *st = farm_str(s, "state");
      if (!strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "cancelled")) return s;
      cJSON_Delete(s);
    }
    usleep(100000);
  }
}

static pid_t start_faulty_worker(void) {
  char log[300];
  snprintf(log, sizeof(log), "%s/faulty.log", g_dir);
  setenv("IBPT_FAULT_DEVICE", "0", 1);
  pid_t p = farm_start_worker(g_worker_bin, g_d.workers, "0", "faulty", log);
  unsetenv("IBPT_FAULT_DEVICE");
  return p;
}

static void test_device_faults(void) {
  /* With healthy workers beside it: reissued, exact counts. */
  pid_t bad = start_faulty_worker();
  usleep(1500000);
  char *id = submit(32, 64);
  cJSON *s = wait_end(id);
  ASSERT(!strcmp(farm_str(s, "state"), "done"));
  ASSERT_EQ_INT(farm_num(s, "spp_pt"), 32);
  ASSERT_EQ_INT(farm_num(s, "spp_lt"), 32);
  double failures = farm_num(s, "device_failures");
  cJSON_Delete(s);
  free(id);
  cJSON *w = farm_get_json(g_d.http, "/api/v1/workers");
  ASSERT(w != NULL);
  int marked = 0;
  cJSON *wk, *dv;
  cJSON_ArrayForEach(wk, cJSON_GetObjectItemCaseSensitive(w, "workers")) {
    if (strcmp(farm_str(wk, "name"), "faulty")) continue;
    cJSON_ArrayForEach(dv, cJSON_GetObjectItemCaseSensitive(wk, "devices")) marked |= !strcmp(farm_str(dv, "state"), "failed");
  }
  cJSON_Delete(w);
  printf("a failing device: job done with exact counts, %.0f device failure(s), device marked failed: %d\n", failures,
         marked);
  ASSERT(failures >= 1 && marked);
  /* Only failing devices left: the job fails with the reason. */
  farm_stop(g_w[0], SIGTERM);
  farm_stop(g_w[1], SIGTERM);
  farm_stop(bad, SIGKILL);
  bad = start_faulty_worker();
  usleep(1500000);
  id = submit(8, 32);
  s = wait_end(id);
  printf("only failing devices: job %s: %s\n", farm_str(s, "state"), farm_str(s, "error"));
  ASSERT(!strcmp(farm_str(s, "state"), "failed"));
  ASSERT_STR_CONTAINS(farm_str(s, "error"), "injected fault");
  cJSON_Delete(s);
  free(id);
  farm_stop(bad, SIGTERM);
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  test_require_opencl();
  ASSERT(argc == 3);
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[1]);
  snprintf(g_worker_bin, sizeof(g_worker_bin), "%s", argv[2]);
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-faults-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  curl_global_init(CURL_GLOBAL_ALL);
  snprintf(g_data, sizeof(g_data), "%s/data", g_dir);
  snprintf(g_auth, sizeof(g_auth), "%s/auth.json", g_dir);
  char wtoken[128];
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "admin", "admin", g_auth, g_token), 0);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "workers", "worker", g_auth, wtoken), 0);
  setenv("IBPT_WORKER_TOKEN", wtoken, 1);
  g_farm_token = g_token;
  /* The first start picks the ports; restarts reuse them. */
  start_daemon(0);
  printf("daemon: http %s workers %s (logs in %s)\n", g_d.http, g_d.workers, g_dir);
  start_worker(0);
  start_worker(1);

  char path[1024], url[1400];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene, resp;
  ASSERT(farm_read_file(path, &scene) == 0);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?spp=%d&seed=5&width=%d&height=%d&name=faults", g_d.http, SPP,
           SIZE, SIZE);
  ASSERT_EQ_INT(farm_http("POST", url, "application/json", scene.data, scene.len, &resp), 201);
  free(scene.data);
  cJSON *j = cJSON_Parse(resp.data);
  free(resp.data);
  char id[32];
  snprintf(id, sizeof(id), "%s", farm_str(j, "id"));
  cJSON_Delete(j);

  int daemon_kills = 0, worker_kills = 0;
  double t0 = farm_now(), next_worker_kill = t0 + 0.5 + urand();
  double last_spp = 0;
  for (;;) {
    ASSERT(farm_now() - t0 < 300);
    cJSON *s = job_get(id);
    if (s) {
      double spp = farm_num(s, "spp_pt") + farm_num(s, "spp_lt");
      const char *st = farm_str(s, "state");
      int over = !strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "cancelled");
      if (over) {
        cJSON_Delete(s);
        break;
      }
      /* Kill the daemon at a third and at two thirds of the way. */
      if (daemon_kills < 2 && spp >= (daemon_kills + 1) * 2.0 * SPP / 3.0) {
        farm_stop(g_d.pid, SIGKILL);
        daemon_kills++;
        printf("kill -9 of the daemon at %.0f of %d samples merged; restarting it\n", spp, 2 * SPP);
        usleep(200000);
        start_daemon(1);
      }
      if (spp < last_spp) printf("resumed from a checkpoint at %.0f samples (had %.0f)\n", spp, last_spp);
      last_spp = spp;
      cJSON_Delete(s);
    }
    if (farm_now() >= next_worker_kill) {
      int w = urand() < 0.5 ? 0 : 1;
      farm_stop(g_w[w], SIGKILL);
      worker_kills++;
      start_worker(w);
      next_worker_kill = farm_now() + 0.7 + 1.5 * urand();
    }
    usleep(100000);
  }
  printf("%d daemon kills, %d worker kills, %.1f s\n", daemon_kills, worker_kills, farm_now() - t0);
  ASSERT_EQ_INT(daemon_kills, 2);
  ASSERT(worker_kills >= 2);
  cJSON *s = job_get(id);
  ASSERT(s != NULL);
  ASSERT(!strcmp(farm_str(s, "state"), "done"));
  ASSERT_EQ_INT(farm_num(s, "spp_pt"), SPP);
  ASSERT_EQ_INT(farm_num(s, "spp_lt"), SPP);
  cJSON_Delete(s);

  /* The final EXR against a clean render of the same sample indices. */
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", g_d.http, id);
  farm_buf_t img;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &img), 200);
  snprintf(path, sizeof(path), "%s/final.exr", g_dir);
  FILE *f = fopen(path, "wb");
  fwrite(img.data, 1, img.len, f);
  fclose(f);
  free(img.data);
  int w, h, spt, slt;
  float *farm;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &w, &h, &farm, &diag), 0);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_pt", &spt, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_lt", &slt, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(spt, SPP);
  ASSERT_EQ_INT(slt, SPP);
  ibpt_device_t *devs[2];
  int ndev = open_test_devices(devs, 2);
  ASSERT(ndev >= 1);
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, SIZE, SIZE, &blob), 0);
  ibpt_render_result_t r;
  ASSERT_EQ_INT(render_blob(devs, ndev, &blob, IBPT_RENDER_IBPT, SPP, 5, &r), 0);
  float *clean = malloc(sizeof(float) * SIZE * SIZE * 3);
  ibpt_render_result_image(&r, clean, NULL, NULL);
  ASSERT(tiles_agree(farm, clean, SIZE, 1e-4, "after crashes and restarts"));
  free(farm);
  free(clean);
  ibpt_render_result_free(&r);
  free(blob.base);
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
  test_device_faults();
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  curl_global_cleanup();
  /* Passed: the logs and data are not needed any more. */
  char rm[400];
  snprintf(rm, sizeof(rm), "rm -rf '%s'", g_dir);
  if (system(rm) != 0) fprintf(stderr, "could not remove %s\n", g_dir);
  printf("test_faults: all passed\n");
  return 0;
}
