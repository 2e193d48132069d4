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
#include <dirent.h>
#include <math.h>
#include <sqlite3.h>
#include <sys/mount.h>

#include "farm_image.h"
#include "farm_util.h"
#include "ibpt/base.h"
#include "state_file.h"
#include "ibpt/image.h"
#include "render_util.h"
#include "test_util.h"

#define SIZE 96
#define SPP 96

static farm_fixture_t g_f;

static uint64_t g_rng = 20261212;
static double urand(void) {
  g_rng = g_rng * 6364136223846793005ull + 1442695040888963407ull;
  return (double)(g_rng >> 11) / 9007199254740992.0;
}

/* Restarts the daemon on the same ports and data folder, checkpointing
 * every half second. */
static void restart_daemon(void) { ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0); }

static void start_worker(int i) { farm_fixture_start_worker(&g_f, i); }

/* The job's JSON from a daemon, or NULL while it is down. */
static cJSON *job_get_at(const daemon_proc_t *d, const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  return farm_get_json(d->http, path);
}

static cJSON *job_get(const char *id) { return job_get_at(&g_f.d, id); }

static char *submit(int spp, int size) {
  char q[200];
  snprintf(q, sizeof(q), "spp=%d&seed=9&width=%d&height=%d&name=devfault", spp, size, size);
  return farm_fixture_submit(&g_f, q);
}

static cJSON *wait_end(const char *id) {
  double t0 = farm_now();
  for (;;) {
    ASSERT(farm_now() - t0 < 300); /* a loaded machine */
    cJSON *s = job_get(id);
    if (s) {
      const char *st = farm_str(s, "state");
      if (!strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "cancelled")) return s;
      cJSON_Delete(s);
    }
    usleep(100000);
  }
}


/* The job's EXR against a clean local render of the same sample indices. */
static void check_image(const char *id, int size, int spp, int seed, const char *what) {
  farm_check_image(g_f.d.http, g_f.dir, id, size, spp, seed, what);
}

/* Class: in-flight ranges frozen after a restart (issue 9, item 13). The
 * daemon and both workers are killed while assignments are in flight; the
 * restarted daemon, with no worker that could hand anything in, must hold
 * no assignment of the job: its unmerged ranges are holes at once. Then the
 * job finishes with exact counts. */
static void test_orphans_not_frozen(void) {
  double t_start = farm_now();
  char *id = NULL;
  cJSON *s = NULL;
  int spp = 400;
  /* The kills must land mid-job: a fast machine can end the job in the
   * second before them, so a job found done after the restart is followed
   * by one four times longer (the workers started again). */
  for (int tries = 0;; tries++, spp *= 4) {
    ASSERT(tries < 4);
    id = submit(spp, 96);
    for (double t0 = farm_now();; usleep(50000)) {
      ASSERT(farm_now() - t0 < 120);
      cJSON *j = job_get(id);
      double got = j ? farm_num(j, "spp_pt") + farm_num(j, "spp_lt") : 0;
      cJSON_Delete(j);
      if (got >= 8) break;
    }
    usleep(1000000); /* checkpoints (every 0.5 s) taken with assignments in flight */
    farm_stop(g_f.d.pid, SIGKILL);
    farm_stop(g_f.w[0], SIGKILL);
    farm_stop(g_f.w[1], SIGKILL);
    restart_daemon();
    s = NULL;
    for (int i = 0; i < 200 && !s; i++) {
      s = job_get(id);
      if (!s) usleep(50000);
    }
    ASSERT(s != NULL);
    printf("restart with assignments in flight: job %s, %.0f + %.0f spp of %d, %.0f in flight (no worker connected)\n",
           farm_str(s, "state"), farm_num(s, "spp_pt"), farm_num(s, "spp_lt"), spp, farm_num(s, "inflight"));
    if (strcmp(farm_str(s, "state"), "done")) break;
    printf("the job ended before the kills landed; again with a job four times longer\n");
    cJSON_Delete(s);
    free(id);
    start_worker(0);
    start_worker(1);
  }
  ASSERT(!strcmp(farm_str(s, "state"), "queued"));
  ASSERT_EQ_INT(farm_num(s, "inflight"), 0);
  cJSON_Delete(s);
  start_worker(0);
  start_worker(1);
  s = wait_end(id);
  ASSERT(!strcmp(farm_str(s, "state"), "done"));
  ASSERT_EQ_INT(farm_num(s, "spp_pt"), spp);
  ASSERT_EQ_INT(farm_num(s, "spp_lt"), spp);
  cJSON_Delete(s);
  free(id);
  printf("restart with assignments in flight: %.1f s\n", farm_now() - t_start);
}

/* Class: a job visible as done before its final state is durable (issue
 * 9, item 3). The daemon is killed (SIGKILL, through the IBPT_FAULT_FINISH
 * hook) at every step of a job's end, and by polling at moments during the
 * end of a large film; after a restart a job that says done has exactly
 * its counts and the image of what was merged. */
static void test_finish_kill_offsets(void) {
  double t_start = farm_now();
  struct {
    int size, spp, step;
  } cases[] = {{32, 4, 1}, {32, 4, 2}, {32, 4, 3}, {32, 4, 4}, {1024, 1, 2}, {1024, 1, 3},
               {1024, 1, 0}};
  for (size_t k = 0; k < sizeof(cases) / sizeof(cases[0]); k++) {
    ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
    char step[8];
    snprintf(step, sizeof(step), "%d", cases[k].step);
    if (cases[k].step) setenv("IBPT_FAULT_FINISH", step, 1);
    restart_daemon();
    unsetenv("IBPT_FAULT_FINISH");
    char *id = NULL;
    for (int i = 0; i < 100 && !id; i++) {
      cJSON *h = farm_get_json(g_f.d.http, "/api/v1/jobs");
      if (h) id = submit(cases[k].spp, cases[k].size);
      cJSON_Delete(h);
      if (!id) usleep(100000);
    }
    ASSERT(id != NULL);
    int st;
    if (cases[k].step) {
      st = farm_wait_exit(g_f.d.pid, 180);
    } else {
      /* No hook: kill -9 at a random moment once every sample is merged
       * (the end's writes of a 1024x1024 film take a while). */
      double t0 = farm_now();
      for (;;) {
        ASSERT(farm_now() - t0 < 180);
        cJSON *s = job_get(id);
        int all = s && farm_num(s, "spp_pt") + farm_num(s, "spp_lt") >= 2 * cases[k].spp;
        cJSON_Delete(s);
        if (all) break;
        usleep(20000);
      }
      usleep((useconds_t)(urand() * 300000));
      st = farm_stop(g_f.d.pid, SIGKILL);
    }
    printf("%dx%d, kill at %s%d: daemon status %d; restarting\n", cases[k].size, cases[k].size,
           cases[k].step ? "end step " : "random moment ", cases[k].step, st);
    ASSERT_EQ_INT(st, 128 + SIGKILL);
    restart_daemon();
    cJSON *s = wait_end(id);
    ASSERT(!strcmp(farm_str(s, "state"), "done"));
    ASSERT_EQ_INT(farm_num(s, "spp_pt"), cases[k].spp);
    ASSERT_EQ_INT(farm_num(s, "spp_lt"), cases[k].spp);
    cJSON_Delete(s);
    char what[96];
    snprintf(what, sizeof(what), "%dx%d killed at %s%d", cases[k].size, cases[k].size,
             cases[k].step ? "end step " : "random moment ", cases[k].step);
    check_image(id, cases[k].size, cases[k].spp, 9, what);
    free(id);
  }
  printf("kills during job ends: %.1f s\n", farm_now() - t_start);
}

static pid_t start_faulty_worker(void) {
  char log[300];
  snprintf(log, sizeof(log), "%s/faulty.log", g_f.dir);
  setenv("IBPT_FAULT_DEVICE", "0", 1);
  pid_t p = farm_start_worker(g_f.worker_bin, g_f.d.workers, "0", "faulty", log);
  unsetenv("IBPT_FAULT_DEVICE");
  return p;
}

/* Waits until a worker named `name` is connected with its devices. */
static void wait_worker(const char *name) {
  for (double t0 = farm_now();; usleep(100000)) {
    ASSERT(farm_now() - t0 < 300);
    cJSON *w = farm_get_json(g_f.d.http, "/api/v1/workers"), *wk;
    int found = 0;
    cJSON_ArrayForEach(wk, cJSON_GetObjectItemCaseSensitive(w, "workers"))
      found |= !strcmp(farm_str(wk, "name"), name) && cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(wk, "devices")) > 0;
    cJSON_Delete(w);
    if (found) return;
  }
}

static void test_device_faults(void) {
  /* With healthy workers beside it: reissued, exact counts. */
  pid_t bad = start_faulty_worker();
  wait_worker("faulty");
  char *id = submit(32, 64);
  cJSON *s = wait_end(id);
  ASSERT(!strcmp(farm_str(s, "state"), "done"));
  ASSERT_EQ_INT(farm_num(s, "spp_pt"), 32);
  ASSERT_EQ_INT(farm_num(s, "spp_lt"), 32);
  double failures = farm_num(s, "device_failures");
  cJSON_Delete(s);
  free(id);
  cJSON *w = farm_get_json(g_f.d.http, "/api/v1/workers");
  ASSERT(w != NULL);
  /* Its failures in a row (its state is "failed" only during each
   * backoff, after which it is tried again). */
  int marked = 0;
  cJSON *wk, *dv;
  cJSON_ArrayForEach(wk, cJSON_GetObjectItemCaseSensitive(w, "workers")) {
    if (strcmp(farm_str(wk, "name"), "faulty")) continue;
    cJSON_ArrayForEach(dv, cJSON_GetObjectItemCaseSensitive(wk, "devices")) marked |= farm_num(dv, "failures") >= 1;
  }
  cJSON_Delete(w);
  printf("a failing device: job done with exact counts, %.0f device failure(s), failures counted on the device: %d\n", failures,
         marked);
  ASSERT(failures >= 1 && marked);
  /* Only failing devices left: the job fails with the reason. */
  ASSERT_EQ_INT(farm_fixture_stop_workers(&g_f), 0);
  farm_stop(bad, SIGKILL);
  bad = start_faulty_worker();
  wait_worker("faulty");
  id = submit(8, 32);
  s = wait_end(id);
  printf("only failing devices: job %s: %s\n", farm_str(s, "state"), farm_str(s, "error"));
  ASSERT(!strcmp(farm_str(s, "state"), "failed"));
  ASSERT_STR_CONTAINS(farm_str(s, "error"), "injected fault");
  cJSON_Delete(s);
  free(id);
  farm_stop(bad, SIGTERM);
}


/* ---- disk and database (issue 9, items 2 and 10) ---- */

/* Appends one regular file to a ustar archive in *t. */
static void tar_add(farm_buf_t *t, const char *name, const void *data, size_t len) {
  size_t blocks = 512 + (len + 511) / 512 * 512;
  t->data = realloc(t->data, t->len + blocks + 1024);
  ASSERT(t->data != NULL);
  unsigned char *h = (unsigned char *)t->data + t->len;
  memset(h, 0, blocks);
  snprintf((char *)h, 100, "%s", name);
  memcpy(h + 100, "0000644", 8);
  memcpy(h + 108, "0000000", 8);
  memcpy(h + 116, "0000000", 8);
  snprintf((char *)h + 124, 12, "%011o", (unsigned)len);
  memcpy(h + 136, "00000000000", 12);
  h[156] = '0';
  memcpy(h + 257, "ustar", 6);
  memcpy(h + 263, "00", 2);
  memset(h + 148, ' ', 8);
  unsigned sum = 0;
  for (int i = 0; i < 512; i++) sum += h[i];
  snprintf((char *)h + 148, 8, "%06o", sum);
  memcpy(h + 512, data, len);
  t->len += blocks;
  memset(t->data + t->len, 0, 1024); /* the end-of-archive blocks, until the next entry */
}

static int count_job_folders(const char *data) {
  char path[400];
  snprintf(path, sizeof(path), "%s/jobs", data);
  DIR *d = opendir(path);
  int n = 0;
  struct dirent *e;
  while (d && (e = readdir(d)))
    if (e->d_name[0] != '.') n++;
  if (d) closedir(d);
  return n;
}

/* count_job_folders() once it is `n`, or after 60 s: a refused upload's
 * folder may be removed off the loop, after the reply. */
static int wait_job_folders(const char *data, int n) {
  int got = count_job_folders(data);
  for (double t0 = farm_now(); got != n && farm_now() - t0 < 60; got = count_job_folders(data)) usleep(100000);
  return got;
}

static int exists(const char *data, const char *id, const char *rel) {
  char path[600];
  snprintf(path, sizeof(path), "%s/jobs/%s%s", data, id, rel);
  return access(path, F_OK) == 0;
}

static daemon_proc_t g_d2;
static char g_data2[300], g_log2[300];

static void start_d2(const char *extra) {
  char *args[] = {g_f.daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", g_data2, "--auth",
                  g_f.auth, "--max-jobs", "3", (char *)extra, NULL};
  ASSERT_EQ_INT(farm_start_daemon_argv(g_f.daemon_bin, g_log2, args, &g_d2), 0);
}

/* Starts the second daemon expecting it to refuse: returns its exit status
 * and checks that its log names `needle`. */
static void expect_refusal_ex(const char *what, const char *needle, const char *extra) {
  truncate(g_log2, 0);
  pid_t pid = fork();
  if (pid == 0) {
    int lf = open(g_log2, O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (lf >= 0) {
      dup2(lf, 1);
      dup2(lf, 2);
    }
    execl(g_f.daemon_bin, g_f.daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", g_data2,
          "--auth", g_f.auth, extra, (char *)NULL);
    _exit(127);
  }
  int st = farm_wait_exit(pid, 60);
  farm_buf_t log;
  ASSERT(farm_read_file(g_log2, &log) == 0);
  printf("%s: daemon exits %d: %s", what, st, log.data);
  ASSERT(st > 0 && st < 128);
  ASSERT_STR_CONTAINS(log.data, needle);
  ASSERT_STR_CONTAINS(log.data, "ibpt.db");
  free(log.data);
}
static void expect_refusal(const char *what, const char *needle) { expect_refusal_ex(what, needle, NULL); }

/* The read-only bind mount of the data folder, undone when an assertion
 * aborts the test (nothing else would). */
static char g_ro_mount[300];
static void ro_mount_undo(int sig) {
  if (g_ro_mount[0]) umount(g_ro_mount);
  signal(sig, SIG_DFL);
  raise(sig);
}

static char *submit_to(const daemon_proc_t *d, const char *query, const char *ctype, const void *body, size_t len,
                       long expect, char *err_out, size_t err_cap) {
  char url[600];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?%s", d->http, query);
  farm_buf_t resp;
  long st = farm_http("POST", url, ctype, body, len, &resp);
  if (st != expect) fprintf(stderr, "POST %s: %ld, expected %ld: %s\n", query, st, expect, resp.data ? resp.data : "");
  ASSERT_EQ_INT(st, expect);
  cJSON *j = cJSON_Parse(resp.data);
  free(resp.data);
  char *id = NULL;
  if (st == 201) id = strdup(farm_str(j, "id"));
  else if (err_out) snprintf(err_out, err_cap, "%s", farm_str(j, "error"));
  cJSON_Delete(j);
  return id;
}

static cJSON *d2_job(const char *id) { return job_get_at(&g_d2, id); }

static void d2_cancel(const char *id) {
  char url[300];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/cancel", g_d2.http, id);
  farm_buf_t r;
  ASSERT_EQ_INT(farm_http("POST", url, NULL, "", 0, &r), 200);
  free(r.data);
  for (int i = 0; i < 1200; i++) { /* 60 s: a loaded machine */
    cJSON *s = d2_job(id);
    int over = s && !strcmp(farm_str(s, "state"), "cancelled");
    cJSON_Delete(s);
    if (over) return;
    usleep(50000);
  }
  ASSERT(0 && "cancel did not take");
}

static void test_db_and_disk(void) {
  double t_start = farm_now();
  snprintf(g_data2, sizeof(g_data2), "%s/data2", g_f.dir);
  snprintf(g_log2, sizeof(g_log2), "%s/daemon2.log", g_f.dir);
  start_d2(NULL);
  char scene_path[1024];
  snprintf(scene_path, sizeof(scene_path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(scene_path, &scene) == 0);
  const char *q = "spp=8&width=32&height=32&seed=3";

  /* Class: rejected uploads stay on disk (item 10). Every failure of a
   * submission after its folder exists: bad JSON, a scene that does not
   * compile, a bundle that is not one, one without scene.json, one that
   * unpacks too far. */
  farm_buf_t nosc = {0}, dotdot = {0}, badmesh = {0};
  tar_add(&nosc, "other.json", scene.data, scene.len);
  tar_add(&dotdot, "scene.json", scene.data, scene.len);
  tar_add(&dotdot, "../escape.json", "{}", 2);
  const char *mesh_scene = "{\"format\": \"ibpt-scene/1\", \"shapes\": [{\"type\": \"mesh\", \"file\": \"m.obj\"}]}";
  tar_add(&badmesh, "scene.json", mesh_scene, strlen(mesh_scene));
  tar_add(&badmesh, "m.obj", "v 1 2\nf 9 9 9\n", 14);
  struct {
    const char *what, *ctype;
    const void *body;
    size_t len;
  } bad[] = {
      {"not JSON", "application/json", "{\"format\": ", 11},
      {"a scene that does not load", "application/json", "{\"format\": \"ibpt-scene/1\", \"camera\": 3}", 39},
      {"not an archive", "application/x-tar", "garbage, not a tar file at all", 30},
      {"a bundle without scene.json", "application/x-tar", nosc.data, nosc.len},
      {"a bundle with ..", "application/x-tar", dotdot.data, dotdot.len},
      {"a bundle whose scene does not load", "application/x-tar", badmesh.data, badmesh.len},
  };
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    char why[512] = "";
    char *id = submit_to(&g_d2, q, bad[i].ctype, bad[i].body, bad[i].len, 400, why, sizeof(why));
    ASSERT(id == NULL);
    int left = wait_job_folders(g_data2, 0);
    printf("rejected upload (%s): %s; job folders left: %d\n", bad[i].what, why, left);
    ASSERT_EQ_INT(left, 0);
  }
  free(nosc.data);
  free(dotdot.data);
  free(badmesh.data);

  /* Class: a bundle plants the daemon's state files (item 2): a forged
   * checkpoint claiming every sample (valid checksum, the job's own film and
   * targets) and a forged scene, at every name the daemon's files have. */
  state_ckpt_t c;
  memset(&c, 0, sizeof(c));
  c.job = (state_job_t){32, 32, {1, 1}, {8, 8}};
  c.merged[0] = c.merged[1] = 8;
  c.next_sample[0] = c.next_sample[1] = 8;
  c.ended = 1;
  double *forged_sum = malloc(sizeof(double) * 32 * 32 * 3);
  for (int i = 0; i < 32 * 32 * 3; i++) forged_sum[i] = 1e6;
  c.sum[0] = c.sum[1] = forged_sum;
  ibpt_buf_t ck, sc;
  ASSERT_EQ_INT(state_ckpt_encode(&c, &ck), 0);
  ASSERT_EQ_INT(state_scene_encode("forged", 6, &sc), 0);
  farm_buf_t plant = {0};
  tar_add(&plant, "scene.json", scene.data, scene.len);
  const char *names[] = {"checkpoint.bin", "state/checkpoint.bin", "scene.bin", "state/scene.bin", "final.exr"};
  for (int i = 0; i < 5; i++) {
    int is_ckpt = strstr(names[i], "checkpoint") != NULL;
    tar_add(&plant, names[i], is_ckpt ? ck.base : sc.base, is_ckpt ? ck.len : sc.len);
  }
  char *planted = submit_to(&g_d2, q, "application/x-tar", plant.data, plant.len, 201, NULL, 0);
  free(plant.data);
  ASSERT(exists(g_data2, planted, "/input/state/checkpoint.bin"));
  ASSERT(exists(g_data2, planted, "/state/scene.bin"));
  farm_buf_t real;
  char path[700];
  snprintf(path, sizeof(path), "%s/jobs/%s/state/scene.bin", g_data2, planted);
  ASSERT(farm_read_file(path, &real) == 0);
  ASSERT(real.len != sc.len);
  free(real.data);
  /* kill -9 and restart: the job is what it was (queued, nothing merged),
   * not what the bundle claimed; a temporary image of the killed run (an
   * image request in flight) is gone too. */
  ASSERT_EQ_INT(farm_stop(g_d2.pid, SIGKILL), 128 + SIGKILL);
  char stale[400];
  /* (Images are encoded in memory now; DATA/tmp is from older daemons.) */
  snprintf(stale, sizeof(stale), "%s/tmp", g_data2);
  mkdir(stale, 0755);
  snprintf(stale, sizeof(stale), "%s/tmp/image-7.exr", g_data2);
  FILE *sf = fopen(stale, "wb");
  ASSERT(sf != NULL);
  fclose(sf);
  start_d2(NULL);
  ASSERT(access(stale, F_OK) != 0);
  cJSON *s = d2_job(planted);
  ASSERT(s != NULL);
  printf("planted state files, after kill -9 and restart: %s, %.0f + %.0f spp\n", farm_str(s, "state"),
         farm_num(s, "spp_pt"), farm_num(s, "spp_lt"));
  ASSERT(!strcmp(farm_str(s, "state"), "queued"));
  ASSERT_EQ_INT(farm_num(s, "spp_pt") + farm_num(s, "spp_lt"), 0);
  cJSON_Delete(s);

  /* Class: a damaged or forged state file is loaded unchecked (item 2, 13):
   * it quarantines its job, with the reason; the daemon keeps running, and
   * a restart does not loop. */
  char *victim = submit_to(&g_d2, q, "application/json", scene.data, scene.len, 201, NULL, 0);
  ASSERT_EQ_INT(farm_stop(g_d2.pid, SIGTERM), 0);
  c.merged[0] = 9; /* beyond the target 8 */
  c.next_sample[0] = 9;
  ibpt_buf_t beyond;
  ASSERT_EQ_INT(state_ckpt_encode(&c, &beyond), 0);
  free(forged_sum);
  snprintf(path, sizeof(path), "%s/jobs/%s/state/checkpoint.bin", g_data2, planted);
  ASSERT_EQ_INT(ibpt_file_write_atomic(path, beyond.base, beyond.len), 0);
  snprintf(path, sizeof(path), "%s/jobs/%s/state/scene.bin", g_data2, victim);
  ASSERT_EQ_INT(truncate(path, 100), 0);
  free(beyond.base);
  free(ck.base);
  free(sc.base);
  for (int round = 0; round < 2; round++) {
    start_d2(NULL);
    const char *ids[] = {planted, victim};
    for (int i = 0; i < 2; i++) {
      s = d2_job(ids[i]);
      ASSERT(s != NULL);
      printf("restart %d, job %s: %s: %s\n", round + 1, ids[i], farm_str(s, "state"), farm_str(s, "error"));
      ASSERT(!strcmp(farm_str(s, "state"), "failed"));
      ASSERT_STR_CONTAINS(farm_str(s, "error"), "quarantined");
      ASSERT_STR_CONTAINS(farm_str(s, "error"), i ? "scene.bin" : "beyond the target");
      cJSON_Delete(s);
    }
    if (round == 0) ASSERT_EQ_INT(farm_stop(g_d2.pid, SIGKILL), 128 + SIGKILL);
  }

  /* Class: forgotten jobs' folders stay, ids reused (item 10). With room
   * for 3 jobs, a fourth forgets the oldest finished one: its row and its
   * folder go; ids only grow, across restarts too. */
  char *a = submit_to(&g_d2, q, "application/json", scene.data, scene.len, 201, NULL, 0);
  d2_cancel(a);
  char *b = submit_to(&g_d2, q, "application/json", scene.data, scene.len, 201, NULL, 0);
  printf("jobs %s %s %s %s; submitting a fourth forgets %s\n", planted, victim, a, b, planted);
  snprintf(path, sizeof(path), "%s/jobs/%s", g_data2, planted);
  ASSERT(farm_wait_gone(path, 60)); /* its row deleted first, then the folder, off the loop */
  ASSERT(atoll(b) > atoll(a) && atoll(a) > atoll(victim) && atoll(victim) > atoll(planted));
  ASSERT_EQ_INT(farm_stop(g_d2.pid, SIGKILL), 128 + SIGKILL);
  start_d2(NULL);
  s = d2_job(planted);
  ASSERT(s == NULL);
  char *c2 = submit_to(&g_d2, q, "application/json", scene.data, scene.len, 201, NULL, 0);
  printf("after kill -9 and restart: job %s forgotten for good, the next id is %s\n", planted, c2);
  ASSERT(atoll(c2) > atoll(b));
  ASSERT_EQ_INT(farm_stop(g_d2.pid, SIGTERM), 0);

  /* A database of the layout before state/ is refused, not loaded; a row
   * with a state that is none quarantines its job. */
  char db[400], saved[420], cmd[1400], sql[200];
  snprintf(db, sizeof(db), "%s/ibpt.db", g_data2);
  sqlite3 *sq;
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  snprintf(sql, sizeof(sql), "UPDATE jobs SET state = 99 WHERE id = %s; PRAGMA user_version = 0;", c2);
  ASSERT_EQ_INT(sqlite3_exec(sq, sql, NULL, NULL, NULL), SQLITE_OK);
  sqlite3_close(sq);
  expect_refusal("database of the old layout", "schema 0");
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  ASSERT_EQ_INT(sqlite3_exec(sq, "PRAGMA user_version = 2;", NULL, NULL, NULL), SQLITE_OK);
  sqlite3_close(sq);
  start_d2(NULL);
  s = d2_job(c2);
  ASSERT(s != NULL);
  printf("a row with state 99: %s: %s\n", farm_str(s, "state"), farm_str(s, "error"));
  ASSERT(!strcmp(farm_str(s, "state"), "failed"));
  ASSERT_STR_CONTAINS(farm_str(s, "error"), "quarantined: ibpt.db");
  cJSON_Delete(s);
  ASSERT_EQ_INT(farm_stop(g_d2.pid, SIGTERM), 0);

  /* Class: a damaged or empty database silently forgets every job (item
   * 10): the daemon refuses to start, naming the file; --reset-db moves it
   * aside and never reuses an id of the job folders. */
  /* Class: a data folder that cannot be written was called a damaged
   * database, with --reset-db as the advice: it is said so, and a
   * --reset-db moves nothing. Read-only by a bind mount (root: the mode
   * bits do not bind it), by the mode otherwise. */
  {
    int root = geteuid() == 0;
    snprintf(cmd, sizeof(cmd), "mount --bind '%s' '%s' && mount -o remount,ro,bind '%s'", g_data2, g_data2, g_data2);
    if (root) {
      snprintf(g_ro_mount, sizeof(g_ro_mount), "%s", g_data2);
      signal(SIGABRT, ro_mount_undo);
      ASSERT_EQ_INT(system(cmd), 0);
    } else {
      ASSERT_EQ_INT(chmod(g_data2, 0555), 0);
    }
    expect_refusal("read-only data folder", "cannot be written");
    expect_refusal_ex("read-only data folder with --reset-db", "cannot be written", "--reset-db");
    if (root) {
      ASSERT_EQ_INT(umount(g_data2), 0);
      g_ro_mount[0] = '\0';
      signal(SIGABRT, SIG_DFL);
    } else {
      ASSERT_EQ_INT(chmod(g_data2, 0755), 0);
    }
    farm_buf_t rl;
    ASSERT(farm_read_file(g_log2, &rl) == 0);
    ASSERT(strstr(rl.data, "damaged") == NULL);
    free(rl.data);
    ASSERT_EQ_INT(access(db, F_OK), 0); /* not moved aside */
  }
  snprintf(saved, sizeof(saved), "%s.saved", db);
  ASSERT_EQ_INT(rename(db, saved), 0);
  FILE *f = fopen(db, "wb");
  for (int i = 0; i < 64; i++) fputs("this is not a database page ", f);
  fclose(f);
  expect_refusal("garbage database", "damaged");
  snprintf(cmd, sizeof(cmd), "cp '%s' '%s' && dd if=/dev/zero of='%s' bs=1 seek=100 count=4000 conv=notrunc 2>/dev/null", saved, db, db);
  ASSERT_EQ_INT(system(cmd), 0);
  expect_refusal("database with its pages zeroed", "database");
  ASSERT_EQ_INT(remove(db), 0);
  expect_refusal("database missing beside job folders", "empty");
  f = fopen(db, "wb");
  fclose(f);
  expect_refusal("empty database file beside job folders", "empty");
  /* Class: --reset-db opening its new database over the old one when
   * that cannot be moved aside (the rename's failure was ignored): it
   * refuses to start, the old file untouched. Folders hold the names it
   * would move to. */
  char taken[500];
  long now = (long)time(NULL);
  for (long t = now - 2; t < now + 600; t++) {
    snprintf(taken, sizeof(taken), "%s.damaged-%ld", db, t);
    ASSERT_EQ_INT(mkdir(taken, 0755), 0);
  }
  expect_refusal_ex("--reset-db that cannot move the database aside", "cannot move", "--reset-db");
  /* The old file was not taken as the new database (a reset writes
   * kept_folders into the one it opens). */
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  sqlite3_stmt *kst;
  int kept = 0;
  if (sqlite3_prepare_v2(sq, "SELECT count(*) FROM meta WHERE key = 'kept_folders'", -1, &kst, NULL) == SQLITE_OK) {
    if (sqlite3_step(kst) == SQLITE_ROW) kept = sqlite3_column_int(kst, 0);
    sqlite3_finalize(kst);
  }
  sqlite3_close(sq);
  ASSERT_EQ_INT(kept, 0);
  for (long t = now - 2; t < now + 600; t++) {
    snprintf(taken, sizeof(taken), "%s.damaged-%ld", db, t);
    ASSERT_EQ_INT(rmdir(taken), 0);
  }
  start_d2("--reset-db");
  /* A restart after the reset keeps them too. */
  ASSERT_EQ_INT(farm_stop(g_d2.pid, SIGKILL), 128 + SIGKILL);
  start_d2(NULL);
  char *d = submit_to(&g_d2, q, "application/json", scene.data, scene.len, 201, NULL, 0);
  printf("--reset-db: started; the next id is %s; the old job folders are kept\n", d);
  ASSERT(atoll(d) > atoll(c2));
  ASSERT(exists(g_data2, b, "/state/checkpoint.bin"));
  ASSERT(exists(g_data2, c2, "/state/scene.bin"));
  ASSERT_EQ_INT(farm_stop(g_d2.pid, SIGTERM), 0);
  free(scene.data);
  free(planted);
  free(victim);
  free(a);
  free(b);
  free(c2);
  free(d);
  printf("disk and database: %.1f s\n", farm_now() - t_start);
}

/* Class: kill -9 of the daemon and of workers mid-job (restarts resume
 * from checkpoints, counts stay exact, the image equals a clean render of
 * the same sample indices). The daemon is killed at a third and at two
 * thirds of the way. A fast machine can finish a small job between two
 * polls, before the second kill lands; such a run proves too little, so it
 * is repeated with a job four times longer (the two kills are asserted,
 * never skipped). Returns the number of daemon kills that landed. */
static int crash_run(int spp) {
  char q[200], id[32];
  snprintf(q, sizeof(q), "spp=%d&seed=5&width=%d&height=%d&name=faults", spp, SIZE, SIZE);
  char *sub = farm_fixture_submit(&g_f, q);
  snprintf(id, sizeof(id), "%s", sub);
  free(sub);

  int daemon_kills = 0, worker_kills = 0;
  double t0 = farm_now(), next_worker_kill = t0 + 0.5 + urand();
  double last_spp = 0;
  for (;;) {
    ASSERT(farm_now() - t0 < 300);
    cJSON *s = job_get(id);
    if (s) {
      double got = farm_num(s, "spp_pt") + farm_num(s, "spp_lt");
      const char *st = farm_str(s, "state");
      int over = !strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "cancelled");
      if (over) {
        cJSON_Delete(s);
        break;
      }
      /* Kill the daemon at a third and at two thirds of the way. */
      if (daemon_kills < 2 && got >= (daemon_kills + 1) * 2.0 * spp / 3.0) {
        farm_stop(g_f.d.pid, SIGKILL);
        daemon_kills++;
        printf("kill -9 of the daemon at %.0f of %d samples merged; restarting it\n", got, 2 * spp);
        usleep(200000);
        restart_daemon();
      }
      if (got < last_spp) printf("resumed from a checkpoint at %.0f samples (had %.0f)\n", got, last_spp);
      last_spp = got;
      cJSON_Delete(s);
      /* Workers are killed at random moments, and also at a sixth and at a
       * half of the way, so that a fast machine, which finishes the job in
       * a few seconds, sees at least two worker kills too. */
      if (worker_kills < 2 && got >= (worker_kills == 0 ? 1.0 : 3.0) * 2.0 * spp / 6.0)
        next_worker_kill = farm_now();
    }
    if (farm_now() >= next_worker_kill) {
      int w = urand() < 0.5 ? 0 : 1;
      farm_stop(g_f.w[w], SIGKILL);
      worker_kills++;
      start_worker(w);
      next_worker_kill = farm_now() + 0.7 + 1.5 * urand();
    }
    usleep(100000);
  }
  printf("%d daemon kills, %d worker kills, %.1f s (%d spp per pass)\n", daemon_kills, worker_kills,
         farm_now() - t0, spp);
  cJSON *s = job_get(id);
  ASSERT(s != NULL);
  ASSERT(!strcmp(farm_str(s, "state"), "done"));
  ASSERT_EQ_INT(farm_num(s, "spp_pt"), spp);
  ASSERT_EQ_INT(farm_num(s, "spp_lt"), spp);
  cJSON_Delete(s);
  /* Whatever the kills, the final EXR equals a clean render of the same
   * sample indices. */
  check_image(id, SIZE, spp, 5, "after crashes and restarts");
  if (daemon_kills == 2) ASSERT(worker_kills >= 2);
  return daemon_kills;
}

int main(int argc, char **argv) {
  test_require_opencl();
  ASSERT(argc == 3);
  /* The first start picks the ports; restarts reuse them. */
  ASSERT_EQ_INT(farm_fixture_start(&g_f, "faults", argv[1], argv[2]), 0);
  /* A developer's shortcut: IBPT_FAULTS_ONLY=orphans|finish|disk runs one part. */
  const char *only = getenv("IBPT_FAULTS_ONLY");
  if (only) {
    if (strcmp(only, "disk")) {
      farm_fixture_start_workers(&g_f);
      if (!strcmp(only, "orphans")) test_orphans_not_frozen();
      if (!strcmp(only, "finish")) test_finish_kill_offsets();
      ASSERT_EQ_INT(farm_fixture_stop(&g_f, 0), 0);
    } else {
      ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
      test_db_and_disk();
      ASSERT_EQ_INT(farm_fixture_stop(&g_f, 0), 0);
    }
    printf("test_faults (%s only): passed; logs in %s\n", only, g_f.dir);
    return 0;
  }
  farm_fixture_start_workers(&g_f);

  int spp = SPP, kills = 0;
  for (int attempt = 0; attempt < 4 && kills < 2; attempt++, spp *= 4) {
    kills = crash_run(spp);
    if (kills < 2) printf("the job ended before both daemon kills landed; again with a job four times longer\n");
  }
  ASSERT_EQ_INT(kills, 2);
  test_orphans_not_frozen();
  test_finish_kill_offsets();
  test_device_faults();
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  test_db_and_disk();
  /* Passed: the logs and data are not needed any more. */
  ASSERT_EQ_INT(farm_fixture_stop(&g_f, 1), 0);
  printf("test_faults: all passed\n");
  return 0;
}
