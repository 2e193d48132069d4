/*
 * Hostile and broken peers against a real daemon, with fake workers that
 * speak the wire protocol from this process. Each test is named after the
 * failure class it covers (issue 8 item 2, issue 9 items 4-8 and 11):
 *
 * - stalled_peer_scene_send: a worker says HELLO and stops reading; the
 *   daemon's unsent-data cap (lowered for the test) trips while the scene
 *   and the ASSIGN after it are sent (a use-after-free of the assignment
 *   before the deferred close).
 * - stalled_peer_job_end: a stalled worker holds four assignments when the
 *   job ends; the CANCEL sends trip the cap while the job's end iterates
 *   them (a use-after-free of the list before the deferred close).
 *
 * In both the daemon must keep serving and exit 0 on SIGTERM (under ASan
 * a use after free aborts it); the first job then finishes with exact
 * counts on a real worker after a restart with the usual cap.
 */
#include <errno.h>
#include <math.h>
#include <poll.h>

#include "fake_worker.h"
#include "farm_util.h"
#include "ibpt/image.h"
#include "ibpt/protocol.h"
#include "test_util.h"

/* The daemon's cap on results for unknown assignments (daemon/internal.h). */
#define DAEMON_MAX_UNKNOWN_RESULTS 256

static char g_dir[256], g_daemon_bin[512], g_worker_bin[512], g_token[128], g_wtoken[128], g_auth[300];
static daemon_proc_t g_d;
static int g_run;

/* Every child started, so that a failed assertion (abort) leaves none
 * running. */
static pid_t g_children[64];
static int g_nchildren;
static pid_t track(pid_t p) {
  if (p > 0 && g_nchildren < 64) g_children[g_nchildren++] = p;
  return p;
}
static void on_abort(int sig) {
  for (int i = 0; i < g_nchildren; i++) kill(g_children[i], SIGKILL);
  signal(sig, SIG_DFL);
  raise(sig);
}

/* A scene with 20000 random spheres: its compressed blob is far larger
 * than the socket buffers plus the lowered unsent-data cap. */
static char *big_scene(size_t *len, uint64_t seed) {
  size_t cap = 4u << 20, n = 0;
  char *s = malloc(cap);
  ASSERT(s != NULL);
  n += (size_t)snprintf(s + n, cap - n,
                        "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 32, \"height\": 32},"
                        "\"camera\": {\"type\": \"pinhole\", \"origin\": [0, 0, 6], \"target\": [0, 0, 0],"
                        "\"up\": [0, 1, 0], \"fov_y\": 40}, \"render\": {\"max_depth\": 4, \"rr_depth\": 2},"
                        "\"materials\": {\"w\": {\"type\": \"diffuse\", \"reflectance\": [0.5, 0.5, 0.5]}},"
                        "\"shapes\": [{\"type\": \"quad\", \"material\": \"w\", \"origin\": [-1, 3, -1],"
                        "\"edge_u\": [2, 0, 0], \"edge_v\": [0, 0, 2], \"emission\": [5, 5, 5]}");
  uint64_t r = seed;
  for (int i = 0; i < 20000; i++) {
    double v[4];
    for (int k = 0; k < 4; k++) {
      r = r * 6364136223846793005ull + 1442695040888963407ull;
      v[k] = (double)(r >> 11) / 9007199254740992.0;
    }
    n += (size_t)snprintf(s + n, cap - n,
                          ",{\"type\": \"sphere\", \"material\": \"w\", \"center\": [%.6f, %.6f, %.6f], "
                          "\"radius\": %.6f}",
                          4 * v[0] - 2, 4 * v[1] - 2, 4 * v[2] - 2, 0.001 + 0.01 * v[3]);
    ASSERT(n < cap - 256);
  }
  n += (size_t)snprintf(s + n, cap - n, "]}");
  *len = n;
  return s;
}

static void start_daemon(const char *name, const char *write_cap) {
  char log[400], data[400];
  snprintf(log, sizeof(log), "%s/%s-daemon.log", g_dir, name);
  snprintf(data, sizeof(data), "%s/%s-data", g_dir, name);
  if (write_cap)
    setenv("IBPT_DAEMON_TEST_WRITE_CAP", write_cap, 1);
  else
    unsetenv("IBPT_DAEMON_TEST_WRITE_CAP");
  ASSERT_EQ_INT(farm_start_daemon(g_daemon_bin, data, log, g_auth, &g_d), 0);
  track(g_d.pid);
  unsetenv("IBPT_DAEMON_TEST_WRITE_CAP");
}

/* SIGTERM: the daemon must exit 0 (an ASan abort or a crash does not). */
static void stop_daemon(void) { ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0); }

static char *submit_body(const char *body, size_t len, const char *query) {
  char *id = farm_submit(g_d.http, body, len, query);
  ASSERT(id != NULL);
  return id;
}

static cJSON *job_get(const char *id) { return farm_job_get(g_d.http, id); }

static cJSON *wait_state(const char *id, const char *want, double limit_s) {
  double t0 = farm_now();
  for (;;) {
    ASSERT(farm_now() - t0 < limit_s);
    cJSON *s = job_get(id);
    if (s) {
      const char *st = farm_str(s, "state");
      if (!strcmp(st, want)) return s;
      if (!strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "cancelled")) {
        fprintf(stderr, "job %s ended %s (%s), expected %s\n", id, st, farm_str(s, "error"), want);
        ASSERT(0);
      }
      cJSON_Delete(s);
    }
    usleep(100000);
  }
}

/* A fake worker (tests/fake_worker.h): a connection that said HELLO with
 * `ndev` devices and the scene `scene` cached (may be NULL). Its reads
 * give up after 60 s (only a failing case waits that long: a loaded
 * machine's daemon may take seconds). `rcvbuf` > 0 shrinks its receive
 * buffer before connecting, so that the daemon's unsent data piles up. */
static void fake_open(fake_conn_t *c, const char *name, uint32_t ndev, const char *scene, int rcvbuf) {
  fake_hello_t h = {.name = name, .token = g_wtoken, .ndev = ndev, .scene = scene};
  ASSERT_EQ_INT(fake_conn_open(c, g_d.workers, &h, rcvbuf, 60), 0);
}

static void check_exact(cJSON *s, int pt, int lt) {
  ASSERT_EQ_INT(farm_num(s, "spp_pt"), pt);
  ASSERT_EQ_INT(farm_num(s, "spp_lt"), lt);
}

static int workers_listed(const char *name) {
  cJSON *w = farm_get_json(g_d.http, "/api/v1/workers");
  ASSERT(w != NULL);
  int n = 0;
  cJSON *wk;
  cJSON_ArrayForEach(wk, cJSON_GetObjectItemCaseSensitive(w, "workers")) n += !strcmp(farm_str(wk, "name"), name);
  cJSON_Delete(w);
  return n;
}

static pid_t start_real_worker(const char *name) {
  char log[400];
  snprintf(log, sizeof(log), "%s/%s.log", g_dir, name);
  return track(farm_start_worker(g_worker_bin, g_d.workers, "0", name, log));
}

static void wait_gone(const char *name) {
  double t0 = farm_now();
  while (workers_listed(name)) {
    ASSERT(farm_now() - t0 < 120);
    usleep(100000);
  }
}

/* The daemon's log contains `what`, waited for up to 60 s (a drop is
 * logged by the daemon's loop, not in step with what the test sees). */
static int daemon_log_has(const char *name, const char *what) {
  char log[400];
  snprintf(log, sizeof(log), "%s/%s-daemon.log", g_dir, name);
  return farm_wait_file_has(log, what, 60);
}

/* The job's scene hash. */
static void job_hash(const char *id, char hash[65]) {
  cJSON *s = job_get(id);
  ASSERT(s != NULL);
  snprintf(hash, 65, "%s", farm_str(s, "scene_hash"));
  cJSON_Delete(s);
  ASSERT_EQ_INT(strlen(hash), 64);
}

/* Reads frames until `want` ASSIGNs arrived. */
static void fake_read_assigns(fake_conn_t *c, int want) {
  ibpt_frame_t f;
  int assigns = 0;
  while (assigns < want && fake_conn_read(c, &f) == 0) assigns += f.type == IBPT_MSG_ASSIGN;
  ASSERT_EQ_INT(assigns, want);
}

/* One SCENE_REQ, then no more reading: that scene's bytes stay unsent.
 * Heartbeats go on (`pulse`, stopped by the caller), so that the peer is
 * dropped for what it does not read and never for silence, however long
 * a loaded machine takes to import the next job. */
static void fake_stall_with_scene(fake_conn_t *c, const char *hash, uint32_t ndev, fake_pulse_t *pulse) {
  ibpt_buf_t req;
  ASSERT_EQ_INT(ibpt_msg_scene_req_encode(hash, &req), 0);
  ASSERT_EQ_INT(fake_send_frame(c->fd, req), 0);
  ASSERT_EQ_INT(fake_pulse_start(pulse, c->fd, ndev), 0);
  usleep(500000);
  ASSERT_EQ_INT(workers_listed("stalled"), 1);
}

/* A daemon with a 1 KiB unsent-data cap, a job of the big scene with
 * `query`, and a fake worker of `ndev` devices that claims the scene,
 * reads its 2 x ndev ASSIGNs (fewer when the job has fewer samples:
 * `assigns`), asks for the scene once and stops reading (heartbeating
 * with `pulse`). Returns the job. */
static char *stall_setup(const char *name, const char *query, uint32_t ndev, int assigns, fake_conn_t *c,
                         fake_pulse_t *pulse) {
  start_daemon(name, "1024");
  size_t len;
  char *scene = big_scene(&len, 77);
  char *id = submit_body(scene, len, query);
  free(scene);
  char hash[65];
  job_hash(id, hash);
  fake_open(c, "stalled", ndev, hash, 4096);
  fake_read_assigns(c, assigns);
  fake_stall_with_scene(c, hash, ndev, pulse);
  return id;
}

static void test_stalled_peer_scene_send(void) {
  /* Job A: one PT sample, one assignment for the fake worker's device. */
  fake_conn_t c;
  fake_pulse_t pulse;
  char *a = stall_setup("scene-send", "spp=1&technique=pt&seed=3&name=stall-a", 1, 1, &c, &pulse);
  size_t len;
  char *scene;
  /* Job B, another scene: the device's second slot takes it, and the cap
   * trips on B's SCENE, sent right after the assignment was recorded. */
  scene = big_scene(&len, 78);
  char *b = submit_body(scene, len, "spp=4&seed=4&name=stall-b");
  free(scene);
  wait_gone("stalled");
  ASSERT(daemon_log_has("scene-send", "stalled: too much unsent data"));
  cJSON *s = job_get(b);
  ASSERT(s != NULL);
  cJSON_Delete(s);
  fake_pulse_stop(&pulse);
  fake_conn_close(&c);
  /* Exit 0 (no ASan report), then the same data folder with the usual cap:
   * a real worker (which would trip a 1 KiB cap too) finishes both jobs. */
  stop_daemon();
  start_daemon("scene-send", NULL);
  pid_t w = start_real_worker("real-scene");
  s = wait_state(a, "done", 240);
  check_exact(s, 1, 0);
  cJSON_Delete(s);
  s = wait_state(b, "done", 240);
  check_exact(s, 4, 4);
  cJSON_Delete(s);
  printf("stalled_peer_scene_send: stalled worker dropped during a scene send, jobs done with exact counts\n");
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  stop_daemon();
  free(a);
  free(b);
}

static void test_stalled_peer_job_end(void) {
  /* Two devices: four assignments. */
  fake_conn_t c;
  fake_pulse_t pulse;
  char *id = stall_setup("job-end", "spp=64&seed=4&name=stall-end", 2, 4, &c, &pulse);
  cJSON *s;
  /* The job ends while it holds four assignments: CANCEL trips the cap. */
  char url[300];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/cancel", g_d.http, id);
  farm_buf_t resp;
  ASSERT_EQ_INT(farm_http("POST", url, NULL, "", 0, &resp), 200);
  free(resp.data);
  s = wait_state(id, "cancelled", 60);
  cJSON_Delete(s);
  wait_gone("stalled");
  ASSERT(daemon_log_has("job-end", "stalled: too much unsent data"));
  /* The daemon goes on serving, and exits 0 (no ASan report). */
  s = job_get(id);
  ASSERT(s != NULL);
  ASSERT_EQ_INT(farm_num(s, "spp_pt") + farm_num(s, "spp_lt"), 0);
  cJSON_Delete(s);
  printf("stalled_peer_job_end: stalled worker with 4 assignments dropped at the job's end, daemon serves on\n");
  fake_pulse_stop(&pulse);
  fake_conn_close(&c);
  stop_daemon();
  free(id);
}

/* ---- issue 9 classes ---- */

static char *small_job(const char *query) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  char *id = submit_body(scene.data, scene.len, query);
  free(scene.data);
  return id;
}

/* Reads frames until an ASSIGN; fills *m. */
static void fake_next_assign(fake_conn_t *c, ibpt_msg_assign_t *m) { ASSERT_EQ_INT(fake_conn_next_assign(c, m), 0); }

/* A RESULT for `a` whose every value is 0.25 but the middle one, `v`
 * (claiming `seconds`). */
static ibpt_buf_t fake_result(const ibpt_msg_assign_t *a, float v, double seconds) {
  size_t n = (size_t)a->width * a->height * 3;
  float *rgb = malloc(n * sizeof(float));
  ASSERT(rgb != NULL);
  for (size_t i = 0; i < n; i++) rgb[i] = i == n / 2 ? v : 0.25f;
  ibpt_buf_t fr;
  ASSERT_EQ_INT(ibpt_msg_result_encode_for(a, rgb, 0, seconds, &fr), 0);
  free(rgb);
  return fr;
}

static void fake_send(fake_conn_t *c, ibpt_buf_t fr) { ASSERT_EQ_INT(fake_send_frame(c->fd, fr), 0); }

static void fake_heartbeat(fake_conn_t *c) {
  static const char *const busy[] = {"busy"};
  ibpt_buf_t fr;
  ASSERT_EQ_INT(fake_heartbeat_encode(0, 1, busy, 0, &fr), 0);
  fake_send(c, fr);
}

static double metric(const char *name) {
  char url[300];
  snprintf(url, sizeof(url), "http://%s/metrics", g_d.http);
  farm_buf_t b;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
  char key[128];
  snprintf(key, sizeof(key), "\n%s ", name);
  char *p = strstr(b.data, key);
  double v = p ? atof(p + strlen(key)) : -1;
  free(b.data);
  return v;
}

/* Item 4: NaN, Inf, negative and huge values: the worker is dropped, the
 * range reissued, the event counted; the job ends exact and finite. */
/* A real worker `name` finishes job `id`: done with exactly `spp` samples
 * of each pass; the worker is stopped (exit 0) and the job object
 * returned (caller deletes). */
static cJSON *finish_on_real_worker(const char *id, const char *name, int spp) {
  pid_t w = start_real_worker(name);
  cJSON *s = wait_state(id, "done", 240);
  check_exact(s, spp, spp);
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  return s;
}

static void test_bad_result_values(void) {
  start_daemon("bad-values", NULL);
  char *id = small_job("spp=16&seed=6&width=32&height=32&name=bad-values");
  const float bad[4] = {NAN, INFINITY, -1.0f, 1e30f};
  for (int k = 0; k < 4; k++) {
    fake_conn_t c;
    fake_open(&c, "poisoner", 1, NULL, 0);
    ibpt_msg_assign_t a;
    fake_next_assign(&c, &a);
    fake_send(&c, fake_result(&a, bad[k], 0.01));
    ASSERT(fake_closed(c.fd));
    fake_conn_close(&c);
    wait_gone("poisoner");
  }
  cJSON *s = finish_on_real_worker(id, "real-values", 16);
  cJSON_Delete(s);
  /* The image: every value finite and sane. */
  char url[300], path[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", g_d.http, id);
  farm_buf_t img;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &img), 200);
  snprintf(path, sizeof(path), "%s/bad-values.exr", g_dir);
  FILE *fp = fopen(path, "wb");
  ASSERT(fp && fwrite(img.data, 1, img.len, fp) == img.len);
  fclose(fp);
  free(img.data);
  int iw, ih;
  float *rgb;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &iw, &ih, &rgb, &diag), 0);
  for (size_t i = 0; i < (size_t)iw * ih * 3; i++) ASSERT(isfinite(rgb[i]) && rgb[i] >= 0 && rgb[i] < 1e6f);
  free(rgb);
  ASSERT_EQ_INT(metric("ibpt_results_bad_total"), 4);
  s = job_get(id);
  ASSERT_EQ_INT(farm_num(s, "bad_results"), 4);
  cJSON_Delete(s);
  printf("bad_result_values: NaN, Inf, -1, 1e30 refused (4 counted, workers dropped), job exact\n");
  stop_daemon();
  free(id);
}

/* The daemon's peak resident memory (VmHWM) in KiB. */
static long daemon_hwm_kib(void) {
  char path[64], line[256];
  snprintf(path, sizeof(path), "/proc/%d/status", (int)g_d.pid);
  FILE *fp = fopen(path, "r");
  ASSERT(fp != NULL);
  long kib = -1;
  while (fgets(line, sizeof(line), fp))
    if (!strncmp(line, "VmHWM:", 6)) kib = atol(line + 6);
  fclose(fp);
  ASSERT(kib > 0);
  return kib;
}

/* A RESULT for `a` with a well-formed JSON header whose payload is
 * declared `payload_len` bytes long: the fixed and JSON headers only
 * (the caller sends the payload, or not). */
static void fake_send_result_head(fake_conn_t *c, const ibpt_msg_assign_t *a, uint64_t payload_len, uint16_t type) {
  ibpt_buf_t fr = fake_result(a, 0.25f, 0.01);
  uint32_t hl;
  memcpy(&hl, fr.base + 8, 4); /* little-endian, as the host here */
  unsigned char hdr[IBPT_WIRE_FRAME_HEADER];
  fake_raw_header(hdr, type, hl, payload_len);
  ASSERT_EQ_INT(fake_send_all(c->fd, hdr, sizeof(hdr)), 0);
  ASSERT_EQ_INT(fake_send_all(c->fd, fr.base + IBPT_WIRE_FRAME_HEADER, hl), 0);
  free(fr.base);
}

/* Items 5 and 9 (a worker's frames cost what its work is worth): a RESULT
 * for a real 32x32 assignment that declares a 256 MiB payload is refused
 * at its headers (the daemon buffered up to 1 GiB per connection for it,
 * copied it on the loop: 3.1 GB and a 2.5 s loop stall for two such
 * workers), one for an unknown assignment has its 256 MiB discarded as
 * it arrives (the worker stays: a stale result is no fault) and a SCENE
 * from a worker is refused at its first 24 bytes; the job then finishes
 * exact on a real worker. */
static void test_result_payload_bounded(void) {
  start_daemon("payload", NULL);
  char *id = small_job("spp=16&seed=8&width=32&height=32&name=payload");
  const uint64_t big = 256u << 20;
  long hwm0 = daemon_hwm_kib();
  /* Declared beyond what its film compresses to: refused, nothing sent. */
  fake_conn_t c;
  fake_open(&c, "bloater", 1, NULL, 0);
  ibpt_msg_assign_t a;
  fake_next_assign(&c, &a);
  fake_send_result_head(&c, &a, big, IBPT_MSG_RESULT);
  ASSERT(daemon_log_has("payload", "RESULT: payload_len 268435456 exceeds the"));
  ASSERT(fake_closed(c.fd));
  fake_conn_close(&c);
  wait_gone("bloater");
  /* For an unknown assignment: streamed whole, never held. */
  fake_open(&c, "stale", 1, NULL, 0);
  fake_next_assign(&c, &a);
  ibpt_msg_assign_t u = a;
  u.assignment += 100000;
  fake_send_result_head(&c, &u, big, IBPT_MSG_RESULT);
  size_t chunk = 1u << 20;
  char *zeros = calloc(1, chunk);
  ASSERT(zeros != NULL);
  for (uint64_t sent = 0; sent < big; sent += chunk) ASSERT_EQ_INT(fake_send_all(c.fd, zeros, chunk), 0);
  free(zeros);
  /* Its real result still merges on the same connection. */
  fake_send(&c, fake_result(&a, 0.25f, 0.01));
  fake_heartbeat(&c);
  ASSERT(daemon_log_has("payload", "result for assignment"));
  double t0 = farm_now();
  for (;;) { /* the stale one counted, the connection kept */
    cJSON *s = job_get(id);
    int dup = farm_num(s, "duplicates");
    cJSON_Delete(s);
    if (dup >= 1) break;
    ASSERT(farm_now() - t0 < 60);
    usleep(100000);
  }
  ASSERT_EQ_INT(workers_listed("stale"), 1);
  long hwm1 = daemon_hwm_kib();
  printf("result_payload_bounded: peak RSS %ld -> %ld KiB over a refused and a discarded 256 MiB payload\n", hwm0,
         hwm1);
  ASSERT(hwm1 - hwm0 < 128 * 1024);
  fake_conn_close(&c);
  wait_gone("stale");
  /* A SCENE from a worker. */
  fake_open(&c, "scener", 1, NULL, 0);
  fake_next_assign(&c, &a);
  fake_send_result_head(&c, &a, big, IBPT_MSG_SCENE);
  ASSERT(daemon_log_has("payload", "exceeds the cap of 0 bytes for SCENE"));
  ASSERT(fake_closed(c.fd));
  fake_conn_close(&c);
  wait_gone("scener");
  cJSON_Delete(finish_on_real_worker(id, "real-payload", 16));
  stop_daemon();
  free(id);
}

/* Item 13 (a full disk): a job whose final state meets a full disk is
 * not failed (every sample it rendered was lost so): it stays finishing,
 * its image served from memory, and is written again at each checkpoint
 * tick until there is room, then done with exact counts; one still
 * waiting is deleted at once (a DELETE is how room is made). The daemon's
 * test hook IBPT_FAULT_NOSPC=N makes its first N final checkpoints fail
 * with ENOSPC. */
static void test_full_disk_final_state(void) {
  setenv("IBPT_FAULT_NOSPC", "3", 1);
  start_daemon("nospc", NULL);
  unsetenv("IBPT_FAULT_NOSPC");
  char *id = small_job("spp=4&seed=9&width=32&height=32&name=nospc");
  pid_t w = start_real_worker("real-nospc");
  ASSERT(daemon_log_has("nospc", "its final state waits for disk space"));
  cJSON *s = wait_state(id, "done", 240);
  check_exact(s, 4, 4);
  ASSERT(farm_str(s, "error")[0] == 0);
  cJSON_Delete(s);
  char url[300];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", g_d.http, id);
  farm_buf_t img;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &img), 200);
  free(img.data);
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  stop_daemon();
  free(id);
  /* A disk that stays full: finishing, the image served, then deleted. */
  setenv("IBPT_FAULT_NOSPC", "1000000000", 1);
  start_daemon("nospc-forever", NULL);
  unsetenv("IBPT_FAULT_NOSPC");
  id = small_job("spp=4&seed=9&width=32&height=32&name=nospc2");
  w = start_real_worker("real-nospc2");
  ASSERT(daemon_log_has("nospc-forever", "its final state waits for disk space"));
  s = wait_state(id, "finishing", 60);
  check_exact(s, 4, 4);
  cJSON_Delete(s);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", g_d.http, id);
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &img), 200);
  free(img.data);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", g_d.http, id);
  ASSERT_EQ_INT(farm_http("DELETE", url, NULL, NULL, 0, &img), 204);
  free(img.data);
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &img), 404);
  free(img.data);
  printf("full_disk_final_state: 3 full-disk final writes, then done with exact counts; a job left waiting deleted\n");
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  stop_daemon();
  free(id);
}

/* Class: a data folder turned read-only (a remount after a device error)
 * or otherwise refusing writes while the daemon runs failed a job at its
 * end, losing every sample, although the operator can clear it as a full
 * disk (test_full_disk_final_state). EROFS at the final checkpoint and EIO
 * at the final image (the daemon's hooks IBPT_FAULT_FINAL=NAME:N and
 * IBPT_FAULT_FINAL_IMAGE=NAME:N: the first N fail with errno NAME) keep
 * the job finishing, then it is done with exact counts and its final.exr;
 * an error of the job's own folder (ENOENT: the folder removed) fails it
 * with the reason (store_err_waits). */
static void test_readonly_final_state(void) {
  const char *cases[][3] = {{"EROFS:1", "EIO:1", "done"}, {"ENOENT:1", "", "failed"}};
  for (int k = 0; k < 2; k++) {
    char name[32], q[200], path[600];
    snprintf(name, sizeof(name), "final-%d", k);
    setenv("IBPT_FAULT_FINAL", cases[k][0], 1);
    setenv("IBPT_FAULT_FINAL_IMAGE", cases[k][1], 1);
    start_daemon(name, NULL);
    unsetenv("IBPT_FAULT_FINAL");
    unsetenv("IBPT_FAULT_FINAL_IMAGE");
    snprintf(q, sizeof(q), "spp=4&seed=9&width=32&height=32&name=%s", name);
    char *id = small_job(q);
    pid_t w = start_real_worker(name);
    cJSON *s = NULL;
    for (double t0 = farm_now(); !s; usleep(100000)) {
      ASSERT(farm_now() - t0 < 240);
      s = job_get(id);
      if (s && strcmp(farm_str(s, "state"), "done") && strcmp(farm_str(s, "state"), "failed")) {
        cJSON_Delete(s);
        s = NULL;
      }
    }
    printf("readonly_final_state: final checkpoint %s, final image %s: %s (%s)\n", cases[k][0],
           *cases[k][1] ? cases[k][1] : "-", farm_str(s, "state"), farm_str(s, "error"));
    ASSERT(!strcmp(farm_str(s, "state"), cases[k][2]));
    check_exact(s, 4, 4);
    snprintf(path, sizeof(path), "%s/%s-data/jobs/%s/state/final.exr", g_dir, name, id);
    if (k == 0) {
      ASSERT(farm_str(s, "error")[0] == 0);
      ASSERT(daemon_log_has(name, "its final state waits for a data folder that takes it (cannot write"));
      ASSERT(daemon_log_has(name, "Read-only file system"));
      ASSERT_EQ_INT(access(path, R_OK), 0);
    } else {
      ASSERT_STR_CONTAINS(farm_str(s, "error"), "its final state could not be written");
      ASSERT_STR_CONTAINS(farm_str(s, "error"), "No such file or directory");
    }
    cJSON_Delete(s);
    ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
    stop_daemon();
    free(id);
  }
}

/* Item 5: results for unknown assignments are dropped without decoding and
 * a flood of them drops the sender; a healthy worker stays. */
static void test_unknown_result_flood(void) {
  start_daemon("unknown-flood", NULL);
  pid_t w = start_real_worker("healthy");
  double t0 = farm_now();
  while (!workers_listed("healthy")) {
    ASSERT(farm_now() - t0 < 60);
    usleep(100000);
  }
  fake_conn_t c;
  fake_open(&c, "flooder", 1, NULL, 0);
  ibpt_msg_assign_t a;
  memset(&a, 0, sizeof(a));
  a.assignment = 999999;
  a.job = 424242;
  a.sample_count = 1;
  a.width = a.height = 512;
  ibpt_buf_t fr = fake_result(&a, 0.5f, 1);
  int sent = 0;
  for (; sent < 2 * DAEMON_MAX_UNKNOWN_RESULTS; sent++)
    if (fake_send_all(c.fd, fr.base, fr.len) != 0) break;
  free(fr.base);
  ASSERT(sent > DAEMON_MAX_UNKNOWN_RESULTS);
  ASSERT(fake_closed(c.fd));
  fake_conn_close(&c);
  wait_gone("flooder");
  ASSERT(daemon_log_has("unknown-flood", "for unknown assignments"));
  ASSERT_EQ_INT(workers_listed("healthy"), 1);
  ASSERT_EQ_INT(metric("ibpt_workers_dropped_total"), 1);
  printf("unknown_result_flood: %d RESULTs for an unknown assignment, the flooder dropped, the healthy worker kept\n",
         sent);
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  stop_daemon();
}

/* Item 5: a loop stall longer than the heartbeat timeout (the daemon
 * stopped for 8 s) drops no healthy worker. */
static void test_loop_stall_keeps_workers(void) {
  start_daemon("stall", NULL);
  pid_t w1 = start_real_worker("steady1"), w2 = start_real_worker("steady2");
  /* The stall must land mid-job (assignments in flight): a job already
   * done when the daemon is stopped (a fast machine) is run again four
   * times longer. */
  int spp = 64, tries = 0;
  for (int mid = 0; !mid; spp *= 4) {
    ASSERT(tries++ < 4);
    char q[128];
    snprintf(q, sizeof(q), "spp=%d&seed=7&width=32&height=32&name=stall", spp);
    char *id = small_job(q);
    double t0 = farm_now();
    while (!workers_listed("steady1") || !workers_listed("steady2")) {
      ASSERT(farm_now() - t0 < 60);
      usleep(100000);
    }
    cJSON *s = job_get(id);
    ASSERT(s != NULL);
    mid = strcmp(farm_str(s, "state"), "done") != 0;
    cJSON_Delete(s);
    kill(g_d.pid, SIGSTOP);
    sleep(8);
    kill(g_d.pid, SIGCONT);
    s = wait_state(id, "done", 240);
    check_exact(s, spp, spp);
    cJSON_Delete(s);
    free(id);
  }
  ASSERT_EQ_INT(metric("ibpt_workers_dropped_total"), 0);
  printf("loop_stall_keeps_workers: an 8 s stall of the daemon mid-job (%d spp, try %d) dropped none of 2 workers\n",
         spp / 4, tries);
  ASSERT_EQ_INT(farm_stop(w1, SIGTERM), 0);
  ASSERT_EQ_INT(farm_stop(w2, SIGTERM), 0);
  stop_daemon();
}

/* Item 6: a result that takes longer than the heartbeat timeout to arrive
 * (no other frame meanwhile) is merged: a peer that is sending is alive. */
static void test_slow_result_alive(void) {
  start_daemon("slow-result", NULL);
  char *id = small_job("spp=1&technique=pt&seed=8&width=64&height=64&name=slow");
  fake_conn_t c;
  fake_open(&c, "slowlink", 1, NULL, 0);
  ibpt_msg_assign_t a;
  fake_next_assign(&c, &a);
  ibpt_buf_t fr = fake_result(&a, 0.5f, 1);
  /* About 9 s for the frame, in 90 pieces. */
  size_t step = fr.len / 90 + 1;
  for (size_t off = 0; off < fr.len; off += step) {
    size_t n = fr.len - off < step ? fr.len - off : step;
    ASSERT_EQ_INT(fake_send_all(c.fd, fr.base + off, n), 0);
    usleep(100000);
  }
  free(fr.base);
  cJSON *s = wait_state(id, "done", 60);
  check_exact(s, 1, 0);
  cJSON_Delete(s);
  ASSERT_EQ_INT(metric("ibpt_workers_dropped_total"), 0);
  printf("slow_result_alive: a RESULT sent over 9 s was merged, its worker kept\n");
  fake_conn_close(&c);
  stop_daemon();
  free(id);
}

/* Item 7: a worker that heartbeats but never hands in: its assignment is
 * reissued at its deadline, the first result wins, its late result is a
 * dropped duplicate and the counts stay exact. */
static void test_hung_worker_reissued(void) {
  start_daemon("hung", NULL);
  char *id = small_job("spp=16&technique=pt&seed=9&width=32&height=32&name=hung");
  fake_conn_t conn;
  fake_open(&conn, "hung", 1, NULL, 0);
  ibpt_msg_assign_t a, b, c;
  /* Two quick results make its speed known (and short deadlines). */
  fake_next_assign(&conn, &a);
  fake_next_assign(&conn, &b);
  fake_send(&conn, fake_result(&a, 0.5f, 0.001));
  fake_send(&conn, fake_result(&b, 0.5f, 0.001));
  fake_next_assign(&conn, &c);
  /* Now it hangs, heartbeating; a real worker joins. */
  pid_t w = start_real_worker("rescuer");
  double t0 = farm_now();
  cJSON *s = NULL;
  for (;;) {
    ASSERT(farm_now() - t0 < 120);
    fake_heartbeat(&conn);
    s = job_get(id);
    if (s && !strcmp(farm_str(s, "state"), "done")) break;
    cJSON_Delete(s);
    sleep(1);
  }
  check_exact(s, 16, 0);
  ASSERT(farm_num(s, "reissued") >= 1);
  /* The late result: dropped (the job counts it as a duplicate, whenever a
   * loaded daemon gets to it), counts unchanged. */
  double dup0 = farm_num(s, "duplicates");
  cJSON_Delete(s);
  fake_send(&conn, fake_result(&c, 0.5f, 1));
  for (t0 = farm_now();; usleep(100000)) {
    ASSERT(farm_now() - t0 < 60);
    s = job_get(id);
    if (s && farm_num(s, "duplicates") > dup0) break;
    cJSON_Delete(s);
  }
  check_exact(s, 16, 0);
  cJSON_Delete(s);
  ASSERT(metric("ibpt_assignments_reissued_total") >= 1);
  printf("hung_worker_reissued: overdue assignment reissued, job exact, the late result dropped\n");
  fake_conn_close(&conn);
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  stop_daemon();
  free(id);
}

/* Item 8: before HELLO a big frame is refused at its header, and a flood
 * of idle connections from the same address does not keep a real worker
 * out (the oldest unauthenticated ones are evicted). */
static void test_preauth_caps(void) {
  start_daemon("preauth", NULL);
  /* A RESULT header claiming 1 GiB before HELLO: refused at once. */
  unsigned char h[IBPT_WIRE_FRAME_HEADER + 2];
  fake_raw_header(h, IBPT_MSG_RESULT, 2, 1ull << 30);
  memcpy(h + IBPT_WIRE_FRAME_HEADER, "{}", 2);
  int fd = farm_connect(g_d.workers);
  ASSERT(send(fd, h, sizeof(h), MSG_NOSIGNAL) == (ssize_t)sizeof(h));
  char reply[4096];
  size_t n = farm_read_all(fd, reply, sizeof(reply));
  close(fd);
  ASSERT(n > 24);
  reply[n < sizeof(reply) ? n : sizeof(reply) - 1] = '\0';
  ASSERT(memmem(reply, n, "exceeds the cap", 15) != NULL);
  /* 300 idle connections, kept topped up, while a real worker joins. */
  enum { FLOOD = 300 };
  int fds[FLOOD];
  for (int i = 0; i < FLOOD; i++) fds[i] = farm_connect(g_d.workers);
  pid_t w = start_real_worker("joiner");
  double t0 = farm_now();
  int joined = 0, reconnects = 0;
  /* 120 s: a worker starting on a loaded machine (the flood holds it off
   * for good or not at all). */
  while (farm_now() - t0 < 120 && !joined) {
    for (int i = 0; i < FLOOD; i++) {
      struct pollfd p = {fds[i], POLLIN, 0};
      if (fds[i] < 0 || (poll(&p, 1, 0) == 1 && fake_closed(fds[i]))) {
        if (fds[i] >= 0) close(fds[i]);
        fds[i] = farm_connect(g_d.workers);
        reconnects++;
      }
    }
    joined = workers_listed("joiner");
    usleep(50000);
  }
  for (int i = 0; i < FLOOD; i++)
    if (fds[i] >= 0) close(fds[i]);
  printf("preauth_caps: 1 GiB header refused; a worker joined in %.1f s through %d idle connections (%d reconnects)\n",
         farm_now() - t0, FLOOD, reconnects);
  ASSERT(joined);
  ASSERT(metric("ibpt_worker_preauth_evicted_total") > 0);
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  stop_daemon();
}

/* Item 11: one transient device failure on the only worker: retried after
 * a backoff, the job finishes. */
static void test_transient_device_failure(void) {
  start_daemon("transient", NULL);
  char *id = small_job("spp=8&seed=10&width=32&height=32&name=transient");
  setenv("IBPT_FAULT_DEVICE", "0", 1);
  setenv("IBPT_FAULT_COUNT", "1", 1);
  pid_t w = start_real_worker("flaky");
  unsetenv("IBPT_FAULT_DEVICE");
  unsetenv("IBPT_FAULT_COUNT");
  cJSON *s = wait_state(id, "done", 240);
  check_exact(s, 8, 8);
  ASSERT_EQ_INT(farm_num(s, "device_failures"), 1);
  cJSON_Delete(s);
  printf("transient_device_failure: one failure on the only device, retried, job done\n");
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  stop_daemon();
  free(id);
}

/* ---- the flood (label slow) ---- */

/* The attacker, in a child process until killed: on both ports, from
 * 127.0.0.2, FLOOD_CONNS idle connections (more than the daemon's caps) kept topped up and FLOOD_SLOW
 * slowloris peers that send one byte a second (a frame header, a request
 * line). */
#define FLOOD_CONNS 600 /* more than either port's connection cap (512 HTTP, 256 workers) */
#define FLOOD_SLOW 20
static void attacker(const char *http, const char *workers, int ready_fd) {
  static const char slow_http[] = "GET /api/v1/jobs HTTP/1.1\r\nHost: x\r\nX-Slow: aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa";
  /* A HELLO header announcing 256 bytes of JSON, and the first six. */
  unsigned char slow_wire[IBPT_WIRE_FRAME_HEADER + 6];
  fake_raw_header(slow_wire, IBPT_MSG_HELLO, 256, 0);
  memcpy(slow_wire + IBPT_WIRE_FRAME_HEADER, "{\"name", 6);
  int fds[2][FLOOD_CONNS], sent[2][FLOOD_CONNS];
  const char *addrs[2] = {http, workers};
  for (int p = 0; p < 2; p++)
    for (int i = 0; i < FLOOD_CONNS; i++) fds[p][i] = -1, sent[p][i] = 0;
  for (unsigned round = 0;; round++) {
    for (int p = 0; p < 2; p++)
      for (int i = 0; i < FLOOD_CONNS; i++) {
        char tmp[4096];
        if (fds[p][i] >= 0) {
          ssize_t r = recv(fds[p][i], tmp, sizeof(tmp), 0);
          if (r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != ENOTCONN)) {
            close(fds[p][i]);
            fds[p][i] = -1;
          }
        }
        if (fds[p][i] < 0) {
          /* from another loopback address than the real clients' */
          fds[p][i] = fake_tcp_connect(addrs[p], "127.0.0.2", 0, 0, FAKE_TCP_ASYNC);
          sent[p][i] = 0;
        }
        /* Slowloris: one byte per second. */
        if (fds[p][i] >= 0 && i < FLOOD_SLOW && round % 10 == 0) {
          const char *msg = p == 0 ? slow_http : (const char *)slow_wire;
          size_t len = p == 0 ? sizeof(slow_http) - 1 : sizeof(slow_wire);
          if ((size_t)sent[p][i] < len && send(fds[p][i], msg + sent[p][i], 1, MSG_NOSIGNAL) == 1) sent[p][i]++;
        }
      }
    if (round == 0) { /* every connection tried once: the flood is on */
      if (write(ready_fd, "1", 1) != 1) _exit(1);
      close(ready_fd);
    }
    usleep(100000);
  }
}

static void test_flood(void) {
  start_daemon("flood", NULL);
  pid_t w1 = start_real_worker("real1"), w2 = start_real_worker("real2");
  int ready[2];
  ASSERT_EQ_INT(pipe(ready), 0);
  pid_t att = fork();
  track(att);
  if (att == 0) {
    close(ready[0]);
    attacker(g_d.http, g_d.workers, ready[1]);
    _exit(0);
  }
  close(ready[1]);
  /* The flood is on: the attacker has tried all its connections and the
   * daemon has begun evicting them (however long that takes here). */
  struct pollfd rp = {ready[0], POLLIN, 0};
  char rb;
  ASSERT(poll(&rp, 1, 120000) == 1 && read(ready[0], &rb, 1) == 1);
  close(ready[0]);
  for (double tf = farm_now(); metric("ibpt_worker_preauth_evicted_total") <= 0; usleep(100000))
    ASSERT(farm_now() - tf < 120);
  /* The submission is a real request too (retried, each try counted). */
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  int asked = 0, served = 0, done = 0;
  char *id = NULL;
  double ts = farm_now();
  while (!id && farm_now() - ts < 60) {
    asked++;
    id = farm_submit(g_d.http, scene.data, scene.len, "spp=32&seed=11&width=64&height=64&name=flood");
    served += id != NULL;
  }
  free(scene.data);
  ASSERT(id != NULL);
  pid_t w3 = start_real_worker("real3"); /* joins during the flood */
  double t0 = farm_now();
  while (farm_now() - t0 < 180) {
    cJSON *s = job_get(id);
    asked++;
    if (s) {
      served++;
      done = !strcmp(farm_str(s, "state"), "done");
      if (done) check_exact(s, 32, 32);
      cJSON_Delete(s);
    }
    if (done && farm_now() - t0 > 10) break;
    usleep(50000);
  }
  int joined = workers_listed("real3");
  double evicted = metric("ibpt_worker_preauth_evicted_total");
  kill(att, SIGKILL);
  waitpid(att, NULL, 0);
  printf("flood: %d of %d real requests served (%.1f%%), job %s in %.1f s, a worker joined during the flood: %d, "
         "%.0f unauthenticated connections evicted\n",
         served, asked, 100.0 * served / asked, done ? "done" : "NOT done", farm_now() - t0, joined, evicted);
  /* The worker that joined during the flood was never turned away. */
  char log[400];
  snprintf(log, sizeof(log), "%s/real3.log", g_dir);
  farm_buf_t wl;
  ASSERT(farm_read_file(log, &wl) == 0);
  int refused = strstr(wl.data, "daemon says error") != NULL || strstr(wl.data, "disconnected") != NULL;
  free(wl.data);
  printf("flood: the joining worker was turned away first: %d\n", refused);
  ASSERT(done);
  ASSERT(joined);
  ASSERT(!refused);
  ASSERT_EQ_INT(served, asked);
  ASSERT_EQ_INT(farm_stop(w1, SIGTERM), 0);
  ASSERT_EQ_INT(farm_stop(w2, SIGTERM), 0);
  ASSERT_EQ_INT(farm_stop(w3, SIGTERM), 0);
  stop_daemon();
  free(id);
}

static int selected(const char *name) {
  const char *only = getenv("IBPT_HOSTILE_ONLY");
  g_run++;
  return !only || !*only || strstr(only, name) != NULL;
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  signal(SIGABRT, on_abort);
  ASSERT(argc == 3);
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[1]);
  snprintf(g_worker_bin, sizeof(g_worker_bin), "%s", argv[2]);
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-hostile-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  curl_global_init(CURL_GLOBAL_ALL);
  snprintf(g_auth, sizeof(g_auth), "%s/auth.json", g_dir);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "admin", "admin", g_auth, g_token), 0);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "workers", "worker", g_auth, g_wtoken), 0);
  setenv("IBPT_WORKER_TOKEN", g_wtoken, 1);
  g_farm_token = g_token;
  printf("logs in %s\n", g_dir);
  if (selected("stalled_peer_scene_send")) test_stalled_peer_scene_send();
  if (selected("stalled_peer_job_end")) test_stalled_peer_job_end();
  if (selected("bad_result_values")) test_bad_result_values();
  if (selected("unknown_result_flood")) test_unknown_result_flood();
  if (selected("result_payload_bounded")) test_result_payload_bounded();
  if (selected("full_disk_final_state")) test_full_disk_final_state();
  if (selected("readonly_final_state")) test_readonly_final_state();
  if (selected("loop_stall_keeps_workers")) test_loop_stall_keeps_workers();
  if (selected("slow_result_alive")) test_slow_result_alive();
  if (selected("hung_worker_reissued")) test_hung_worker_reissued();
  if (selected("preauth_caps")) test_preauth_caps();
  if (selected("transient_device_failure")) test_transient_device_failure();
  /* The flood runs only when asked for (ctest: test_flood, label slow). */
  const char *only = getenv("IBPT_HOSTILE_ONLY");
  if (only && strstr(only, "flood")) test_flood();
  char cmd[400];
  snprintf(cmd, sizeof(cmd), "rm -rf '%s'", g_dir);
  if (system(cmd) != 0) fprintf(stderr, "could not remove %s\n", g_dir);
  curl_global_cleanup();
  return 0;
}
