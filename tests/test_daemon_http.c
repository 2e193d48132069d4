/*
 * The daemon's HTTP side against hostile use (issue 9, items 5, 9 and 13),
 * with real ibpt-daemon processes on 127.0.0.1 (ports chosen at run time)
 * and a fake worker speaking the wire protocol from a thread:
 *  - test_image_downloads_off_the_loop: 32 concurrent EXR and PNG
 *    downloads of a large job while the worker heartbeats: the worker is
 *    never dropped, every download is the right bytes or a clean 503, and
 *    the daemon's peak memory stays within its --memory-budget;
 *  - test_image_snapshot_consistent_while_merging: while results keep
 *    coming in, each image is exactly the sums of the counts it states;
 *  - test_memory_budget_refuses_huge_films: 16384x16384 refused under a
 *    small machine's budget, a medium film under a smaller one, a film that
 *    fits alone but not next to the jobs held refused until one ends;
 *  - test_worker_token_leak_to_other_daemon (item 12, the worker's side):
 *    a worker.token found in a data folder goes only to that daemon;
 *  - test_rate_limit_bucket_collision: a bucket collision never refills a
 *    bucket (the limiter itself, daemon/ratelimit.c, fed 100000 addresses);
 *  - test_job_name_utf8_and_json: invalid UTF-8 and control characters in
 *    names are refused with 400 naming `name`, and every reply is valid
 *    UTF-8 JSON whatever a worker calls itself;
 *  - test_strict_query: numbers in odd forms, out-of-range ratios,
 *    duplicate and unknown keys are 400 naming the key;
 *  - test_submit_disk_errors_are_5xx: a full disk (a file-size limit) gives
 *    507 and an unwritable job folder 500, not 400.
 */
#define _GNU_SOURCE 1 /* strptime, timegm */
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sys/resource.h>

#include "../daemon/query.h"
#include "../daemon/ratelimit.h"
#include "fake_worker.h"
#include "farm_util.h"
#include "ibpt/device.h"
#include "ibpt/image.h"
#include "ibpt/protocol.h"
#include "test_util.h"

/* AddressSanitizer and ThreadSanitizer builds: their shadow memory counts
 * in the daemon's RSS (ThreadSanitizer's several times what it shadows). */
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define UNDER_SHADOW_SANITIZER 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
#define UNDER_SHADOW_SANITIZER 1
#endif
#endif
#ifndef UNDER_SHADOW_SANITIZER
#define UNDER_SHADOW_SANITIZER 0
#endif

static char g_dir[256], g_daemon_bin[512], g_worker_bin[512], g_auth[300];
static char g_admin[128], g_worker_token[128];

/* ---- HTTP with the status, body and Retry-After ---- */

typedef struct {
  long status;
  farm_buf_t body;
  int retry_after;
} reply_t;

static void http_do(const char *method, const char *http, const char *path, const char *ctype, const void *body,
                    size_t len, reply_t *r) {
  char url[4200];
  snprintf(url, sizeof(url), "http://%s%s", http, path);
  memset(r, 0, sizeof(*r));
  r->status = farm_http_ex(method, url, ctype, body, len, &r->body, &r->retry_after);
}

static char *read_scene(size_t *len) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t b;
  ASSERT_EQ_INT(farm_read_file(path, &b), 0);
  *len = b.len;
  return b.data;
}

/* POSTs the test scene (or `scene`) with `query`; the reply in r. */
static void submit(const char *http, const char *query, const char *scene, reply_t *r) {
  size_t len;
  char *s = scene ? strdup(scene) : read_scene(&len);
  char path[2048];
  snprintf(path, sizeof(path), "/api/v1/jobs%s%s", query[0] ? "?" : "", query);
  http_do("POST", http, path, "application/json", s, strlen(s), r);
  free(s);
}

/* The error text of a JSON reply; the body must be valid UTF-8 JSON. */
static const char *error_of(reply_t *r, char *out, size_t cap) {
  ASSERT(r->body.data != NULL);
  ASSERT(ibpt_utf8_valid(r->body.data, r->body.len));
  cJSON *j = cJSON_Parse(r->body.data);
  ASSERT(j != NULL);
  snprintf(out, cap, "%s", farm_str(j, "error"));
  cJSON_Delete(j);
  return out;
}

static void expect_refused(const char *http, const char *query, long status, const char *names) {
  reply_t r;
  submit(http, query, NULL, &r);
  char e[600];
  if (r.status != status) fprintf(stderr, "?%s: %ld %s\n", query, r.status, r.body.data ? r.body.data : "");
  ASSERT_EQ_INT(r.status, status);
  error_of(&r, e, sizeof(e));
  if (!strstr(e, names)) fprintf(stderr, "?%s: \"%s\" does not name %s\n", query, e, names);
  ASSERT_STR_CONTAINS(e, names);
  free(r.body.data);
}

static char *submit_ok(const char *http, const char *query) {
  reply_t r;
  submit(http, query, NULL, &r);
  if (r.status != 201) fprintf(stderr, "?%s: %ld %s\n", query, r.status, r.body.data ? r.body.data : "");
  ASSERT_EQ_INT(r.status, 201);
  ASSERT(ibpt_utf8_valid(r.body.data, r.body.len));
  cJSON *j = cJSON_Parse(r.body.data);
  ASSERT(j != NULL);
  char *id = strdup(farm_str(j, "id"));
  cJSON_Delete(j);
  free(r.body.data);
  return id;
}

static int start_daemon(const char *name, const char *budget, daemon_proc_t *d) {
  char data[400], log[400];
  snprintf(data, sizeof(data), "%s/%s", g_dir, name);
  snprintf(log, sizeof(log), "%s/%s.log", g_dir, name);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data,
                  "--auth", g_auth, "--rate-limit", "0", budget ? "--memory-budget" : NULL, (char *)budget,
                  NULL};
  return farm_start_daemon_argv(g_daemon_bin, log, args, d);
}

static double metric(const char *http, const char *line_start) {
  reply_t r;
  http_do("GET", http, "/metrics", NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 200);
  char want[200];
  snprintf(want, sizeof(want), "\n%s", line_start);
  const char *p = strstr(r.body.data, want);
  double v = p ? strtod(p + strlen(want), NULL) : -1;
  free(r.body.data);
  return v;
}

/* ---- fake workers (tests/fake_worker.h): HELLO, heartbeats, noise for
 * every assignment ---- */

/* Connects a fake worker whose fields were set by the caller (addr, name,
 * sleep_per, ...) with the test's worker token; it must be welcomed (30 s:
 * a loaded machine). */
static void worker_launch(fake_worker_t *w) {
  w->token = g_worker_token;
  ASSERT_EQ_INT(fake_worker_launch(w, 30), 0);
}

static void worker_start(fake_worker_t *w, const char *addr, const char *name) {
  memset(w, 0, sizeof(*w));
  w->addr = addr;
  w->name = name;
  worker_launch(w);
}

/* Waits up to 60 s for a cancel to be visible: once the job's end is
 * durable (written in the thread pool, after the cancel answered), and
 * only then is the job finished, forgettable to make room. */
static void wait_cancelled(const char *http, const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  for (double t0 = farm_now();; usleep(50000)) {
    reply_t r;
    http_do("GET", http, path, NULL, NULL, 0, &r);
    int ended = r.status == 200 && strstr(r.body.data, "\"state\":\"cancelled\"") != NULL;
    free(r.body.data);
    if (ended) return;
    ASSERT(farm_now() - t0 < 60);
  }
}

static cJSON *job_wait(const char *http, const char *id, double timeout) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  double t0 = farm_now();
  for (;;) {
    reply_t r;
    http_do("GET", http, path, NULL, NULL, 0, &r);
    ASSERT_EQ_INT(r.status, 200);
    cJSON *j = cJSON_Parse(r.body.data);
    free(r.body.data);
    if (!strcmp(farm_str(j, "state"), "done")) return j;
    cJSON_Delete(j);
    ASSERT(farm_now() - t0 < timeout);
    usleep(100000);
  }
}

/* A process's "VmHWM:" (peak) or "VmRSS:" (now) in KiB. */
static long rss_kib(pid_t pid, const char *which) {
  char path[64], line[256];
  snprintf(path, sizeof(path), "/proc/%d/status", (int)pid);
  FILE *f = fopen(path, "r");
  long v = -1;
  while (f && fgets(line, sizeof(line), f))
    if (!strncmp(line, which, 6)) v = strtol(line + 6, NULL, 10);
  if (f) fclose(f);
  return v;
}

/* A daemon's log, read whole (caller frees). */
static char *read_log(const char *name) {
  char log[400];
  farm_buf_t lb;
  snprintf(log, sizeof(log), "%s/%s.log", g_dir, name);
  ASSERT_EQ_INT(farm_read_file(log, &lb), 0);
  return lb.data;
}

/* ---- issue 9 item 12, the worker's side: a found worker token goes
 * only to the daemon that left it ---- */

static int wait_exit(pid_t pid, double timeout) {
  double t0 = farm_now();
  for (;;) {
    int st;
    if (waitpid(pid, &st, WNOHANG) == pid) return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
    if (farm_now() - t0 > timeout) return -1;
    usleep(100000);
  }
}

static void test_worker_token_leak_to_other_daemon(void) {
  char data[400], log[400], addr[1100], line[1100], wlog[400];
  snprintf(data, sizeof(data), "%s/owntokens", g_dir);
  snprintf(log, sizeof(log), "%s/owntokens.log", g_dir);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data, NULL};
  daemon_proc_t d;
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d), 0);
  /* The address file says who owns the tokens beside it. */
  snprintf(addr, sizeof(addr), "%s/daemon.addr", data);
  FILE *f = fopen(addr, "r");
  ASSERT(f != NULL);
  ASSERT(fgets(line, sizeof(line), f) != NULL);
  fclose(f);
  ASSERT_STR_CONTAINS(line, d.workers);
  setenv("IBPT_DATA", data, 1);
  unsetenv("IBPT_WORKER_TOKEN");
  /* Another port on loopback: the worker refuses to send the token. */
  snprintf(wlog, sizeof(wlog), "%s/worker-other.log", g_dir);
  pid_t w = farm_start_worker(g_worker_bin, "127.0.0.1:1", "0", "leaky", wlog);
  int rc = wait_exit(w, 120);
  if (rc < 0) farm_stop(w, SIGKILL); /* it went on trying: leave nothing running */
  ASSERT_EQ_INT(rc, 2);
  char *wl = read_log("worker-other");
  ASSERT_STR_CONTAINS(wl, "not sending the worker token");
  free(wl);
  /* Its own daemon: the worker joins with the found token. */
  snprintf(wlog, sizeof(wlog), "%s/worker-own.log", g_dir);
  w = farm_start_worker(g_worker_bin, d.workers, "0", "own", wlog);
  char admin[300], path[500];
  snprintf(path, sizeof(path), "%s/admin.token", data);
  ASSERT_EQ_INT(ibpt_token_read(path, admin, sizeof(admin)), 0);
  const char *saved = g_farm_token;
  g_farm_token = admin;
  int joined = 0;
  for (int i = 0; i < 600 && !joined; i++) {
    cJSON *j = farm_get_json(d.http, "/api/v1/workers");
    joined = j && cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(j, "workers")) == 1;
    cJSON_Delete(j);
    if (!joined) usleep(100000);
  }
  g_farm_token = saved;
  ASSERT(joined);
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  unsetenv("IBPT_DATA");
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  ASSERT(access(addr, F_OK) != 0); /* gone with its daemon */
  printf("worker token: refused for another port, sent to its own daemon; daemon.addr removed at exit\n");
}

/* ---- issue 9 item 5: image downloads ---- */

/* The film of the download and the merging tests: 1024
 * (IBPT_TEST_IMAGE_SIDE=4096 to measure a large job's loop cost by hand,
 * the budget scales with it; 256 in CI's ThreadSanitizer stage, where
 * every access costs several times more: one copy turn per pass there). */
static int g_big = 1024;
#define BIG g_big
#define DOWNLOADS 32 /* 4 EXR, 28 PNG at as many exposures */

typedef struct {
  const char *http;
  char path[128];
  reply_t r;
} download_t;

static void *download(void *arg) {
  download_t *x = arg;
  http_do("GET", x->http, x->path, NULL, NULL, 0, &x->r);
  return NULL;
}

static void test_image_downloads_off_the_loop(void) {
  daemon_proc_t d;
  /* Room for the job and two encodes at a time, far less than sixteen. */
  const uint64_t budget = (uint64_t)400000000 * (uint64_t)BIG / 1024 * (uint64_t)BIG / 1024;
  char b[32];
  snprintf(b, sizeof(b), "%llu", (unsigned long long)budget);
  ASSERT_EQ_INT(start_daemon("images", b, &d), 0);
  long rss0 = rss_kib(d.pid, "VmRSS:"); /* before anything counted against the budget */
  fake_worker_t w;
  worker_start(&w, d.workers, "fake-worker");
  char q[128];
  snprintf(q, sizeof(q), "spp=1&width=%d&height=%d&name=big", BIG, BIG);
  char *id = submit_ok(d.http, q);
  cJSON_Delete(job_wait(d.http, id, 120));

  /* What the images must be: the worker's values, normalised. */
  size_t n = (size_t)BIG * BIG * 3;
  float *want = malloc(n * sizeof(float));
  for (size_t i = 0; i < n; i++) want[i] = (float)((double)fake_noise(i, 0) + (double)fake_noise(i, 1));

  download_t dl[DOWNLOADS];
  pthread_t th[DOWNLOADS];
  for (int i = 0; i < DOWNLOADS; i++) {
    dl[i].http = d.http;
    if (i % 8 == 0)
      snprintf(dl[i].path, sizeof(dl[i].path), "/api/v1/jobs/%s/image.exr", id);
    else /* every PNG a different exposure: a different image */
      snprintf(dl[i].path, sizeof(dl[i].path), "/api/v1/jobs/%s/image.png?exposure=-%d.5", id, i);
    ASSERT_EQ_INT(pthread_create(&th[i], NULL, download, &dl[i]), 0);
  }
  for (int i = 0; i < DOWNLOADS; i++) pthread_join(th[i], NULL);
  int ok = 0, busy = 0;
  char *exr0 = NULL;
  size_t exr0_len = 0;
  for (int i = 0; i < DOWNLOADS; i++) {
    reply_t *r = &dl[i].r;
    if (r->status == 503) {
      char e[600];
      ASSERT(r->retry_after);
      ASSERT(error_of(r, e, sizeof(e))[0] != '\0');
      busy++;
    } else {
      if (r->status != 200) fprintf(stderr, "%s: %ld %s\n", dl[i].path, r->status, r->body.data ? r->body.data : "");
      ASSERT_EQ_INT(r->status, 200);
      ok++;
      if (i % 8 == 0) {
        if (!exr0) {
          exr0 = r->body.data;
          exr0_len = r->body.len;
          r->body.data = NULL;
          char path[400];
          snprintf(path, sizeof(path), "%s/big.exr", g_dir);
          FILE *f = fopen(path, "wb");
          ASSERT_EQ_INT(fwrite(exr0, 1, exr0_len, f), exr0_len);
          fclose(f);
          int ww, hh, spp;
          float *rgb;
          ibpt_diag_t dg;
          ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &ww, &hh, &rgb, &dg), 0);
          ASSERT_EQ_INT(ww, BIG);
          ASSERT_EQ_INT(hh, BIG);
          ASSERT(memcmp(rgb, want, n * sizeof(float)) == 0);
          free(rgb);
          ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "pt", &ww, &hh, &rgb, &dg), 0);
          for (size_t k = 0; k < n; k++) ASSERT(rgb[k] == fake_noise(k, 0));
          free(rgb);
          ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_pt", &spp, NULL, 0, &dg), 0);
          ASSERT_EQ_INT(spp, 1);
          unlink(path);
        } else {
          ASSERT_EQ_INT(r->body.len, exr0_len);
          ASSERT(memcmp(r->body.data, exr0, exr0_len) == 0);
        }
      } else {
        ibpt_buf_t png;
        ibpt_diag_t dg;
        ASSERT_EQ_INT(ibpt_png_encode(BIG, BIG, want, -(float)i - 0.5f, (size_t)1 << 30, &png, &dg), 0);
        ASSERT_EQ_INT(r->body.len, png.len);
        ASSERT(memcmp(r->body.data, png.base, png.len) == 0);
        free(png.base);
      }
    }
    free(r->body.data);
  }
  size_t exr_len = exr0_len;
  free(exr0);
  free(want);
  ASSERT(ok > 0);
  /* The worker heartbeated all along and was never dropped. */
  ASSERT(!w.dropped);
  ASSERT_EQ_INT(metric(d.http, "ibpt_workers_dropped_total "), 0);
  ASSERT_EQ_INT(metric(d.http, "ibpt_workers "), 1);
  long rss1 = rss_kib(d.pid, "VmHWM:");
  printf("image downloads: %d of %d served (%d busy), worker kept; daemon RSS %ld KiB at start, peak %ld KiB "
         "(budget %llu KiB)\n",
         ok, DOWNLOADS, busy, rss0, rss1, (unsigned long long)(budget >> 10));
  /* The budget counts what the daemon allocates (large buffers are their
   * own mappings, so freed ones leave). */
  if (!UNDER_SHADOW_SANITIZER) ASSERT(rss1 - rss0 < (long)(budget >> 10));
  /* Repeated, unchanged: from the cache, no new encode. */
  double cached = metric(d.http, "ibpt_image_encodes{state=\"cached\"} ");
  ASSERT(cached >= 1);
  double encodes = -1;
  for (int k = 0; k < 4; k++) {
    /* The first may encode again (the cache keeps the 16 most recent). */
    if (k == 1) encodes = metric(d.http, "ibpt_image_encodes_total ");
    reply_t again;
    http_do("GET", d.http, dl[0].path, NULL, NULL, 0, &again);
    ASSERT_EQ_INT(again.status, 200);
    ASSERT_EQ_INT(again.body.len, exr_len);
    free(again.body.data);
  }
  ASSERT_EQ_INT(metric(d.http, "ibpt_image_encodes_total "), encodes);
  fake_worker_stop(&w);
  free(id);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  farm_buf_t lb = {read_log("images"), 0};
  const char *on_loop = strstr(lb.data, " ms on the loop");
  if (on_loop) {
    const char *s = on_loop;
    while (s > lb.data && s[-1] != ' ') s--;
    const char *turn = strstr(on_loop, "longest turn ");
    printf("loop cost of a %dx%d image snapshot: %.*s ms in all, the longest turn %.*s ms\n", BIG, BIG,
           (int)(on_loop - s), s, turn ? (int)strcspn(turn + 13, " ") : 0, turn ? turn + 13 : "");
  }
  ASSERT(on_loop != NULL);
  free(lb.data);
}

/* While results keep coming in, every image is one consistent snapshot:
 * its pixels are exactly the sums of the sample counts it says it has
 * (the loop copies the sums in turns and starts again when a merge came
 * in between). At least one image must be taken mid-job (some but not all
 * samples in): a job that ended before that (a fast machine) is run again
 * four times longer. */
static void test_image_snapshot_consistent_while_merging(void) {
  daemon_proc_t d;
  const int side = g_big;
  char budget[32]; /* 400 MB for 1024^2, more for a larger film */
  snprintf(budget, sizeof(budget), "%llu",
           (unsigned long long)(side > 1024 ? (uint64_t)400000000 * side / 1024 * side / 1024 : 400000000));
  ASSERT_EQ_INT(start_daemon("merging", budget, &d), 0);
  fake_worker_t w;
  memset(&w, 0, sizeof(w));
  w.addr = d.workers;
  w.name = "busy-worker";
  w.per_sample = 1; /* before its thread starts: it reads it */
  worker_launch(&w);
  char q[128], path[160], file[400];
  snprintf(file, sizeof(file), "%s/busy.exr", g_dir);
  int images = 0, distinct = 0, mid = 0, spp = 200;
  for (int attempt = 0; mid == 0; attempt++, spp *= 4) {
    ASSERT(attempt < 3);
    snprintf(q, sizeof(q), "spp=%d&width=%d&height=%d&name=busy", spp, side, side);
    char *id = submit_ok(d.http, q);
    snprintf(path, sizeof(path), "/api/v1/jobs/%s/image.exr", id);
    int last_spp = -1;
    double t0 = farm_now();
    for (;;) {
      reply_t r;
      http_do("GET", d.http, path, NULL, NULL, 0, &r);
      ASSERT_EQ_INT(r.status, 200);
      FILE *f = fopen(file, "wb");
      ASSERT_EQ_INT(fwrite(r.body.data, 1, r.body.len, f), r.body.len);
      fclose(f);
      free(r.body.data);
      int ww, hh, n[2];
      float *rgb, *pt;
      ibpt_diag_t dg;
      ASSERT_EQ_INT(ibpt_exr_read_attr(file, "ibpt.spp_pt", &n[0], NULL, 0, &dg), 0);
      ASSERT_EQ_INT(ibpt_exr_read_attr(file, "ibpt.spp_lt", &n[1], NULL, 0, &dg), 0);
      ASSERT_EQ_INT(ibpt_exr_read_rgb(file, "", &ww, &hh, &rgb, &dg), 0);
      ASSERT_EQ_INT(ibpt_exr_read_rgb(file, "pt", &ww, &hh, &pt, &dg), 0);
      double s[2];
      for (int t = 0; t < 2; t++) s[t] = n[t] ? 1.0 / (double)n[t] : 0;
      double kk[2] = {n[0] + n[0] / 2, n[1] + n[1] / 2};
      for (size_t i = 0; i < (size_t)side * side * 3; i += 7) {
        double a = (double)(fake_noise(i, 0) * (float)kk[0]) * s[0];
        double b = (double)(fake_noise(i, 1) * (float)kk[1]) * s[1];
        if (pt[i] != (float)a || rgb[i] != (float)(a + b)) {
          fprintf(stderr, "image %d (spp %d+%d), value %zu: %g, %g vs %g, %g\n", images, n[0], n[1], i, pt[i], rgb[i],
                  (float)a, (float)(a + b));
          ASSERT(0);
        }
      }
      free(rgb);
      free(pt);
      images++;
      if (n[0] + n[1] != last_spp) distinct++;
      if (n[0] + n[1] > 0 && n[0] + n[1] < 2 * spp) mid++;
      last_spp = n[0] + n[1];
      cJSON *j = NULL;
      reply_t jr;
      snprintf(q, sizeof(q), "/api/v1/jobs/%s", id);
      http_do("GET", d.http, q, NULL, NULL, 0, &jr);
      j = cJSON_Parse(jr.body.data);
      free(jr.body.data);
      int done = !strcmp(farm_str(j, "state"), "done");
      cJSON_Delete(j);
      if (done && images >= 2) break;
      ASSERT(farm_now() - t0 < 300);
    }
    free(id);
  }
  unlink(file);
  ASSERT(!w.dropped);
  fake_worker_stop(&w);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  farm_buf_t lb = {read_log("merging"), 0};
  int restarts = 0;
  for (const char *p = lb.data; (p = strstr(p, " restarts)")) != NULL; p++) {
    const char *b = p;
    while (b > lb.data && b[-1] != ' ') b--;
    restarts += atoi(b);
  }
  free(lb.data);
  printf("images while merging: %d images at %d sample counts (%d mid-job), each consistent (%d copies restarted)\n",
         images, distinct, mid, restarts);
}

/* ---- issue 9 item 9: the memory budget ---- */

static void test_memory_budget_refuses_huge_films(void) {
  daemon_proc_t d;
  /* A small machine's default budget (half of 16 GiB). */
  ASSERT_EQ_INT(start_daemon("budget8g", "8589934592", &d), 0);
  expect_refused(d.http, "width=16384&height=16384", 413, "--memory-budget");
  /* The film given by the scene itself, checked once the scene is read. */
  size_t len;
  char *scene = read_scene(&len);
  char *film = strstr(scene, "\"width\": 128, \"height\": 128");
  ASSERT(film != NULL);
  char *big = malloc(len + 64);
  snprintf(big, len + 64, "%.*s\"width\": 16384, \"height\": 16384%s", (int)(film - scene), scene,
           film + strlen("\"width\": 128, \"height\": 128"));
  reply_t r;
  submit(d.http, "", big, &r);
  char e[600];
  ASSERT_EQ_INT(r.status, 413);
  ASSERT_STR_CONTAINS(error_of(&r, e, sizeof(e)), "--memory-budget");
  free(r.body.data);
  free(big);
  free(scene);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);

  /* The default budget, read back: 16384x16384 needs some 32 GiB. */
  ASSERT_EQ_INT(start_daemon("budgetdefault", NULL, &d), 0);
  double def = metric(d.http, "ibpt_memory_budget_bytes ");
  ASSERT(def > 0);
  if (def < 32e9) expect_refused(d.http, "width=16384&height=16384", 413, "--memory-budget");
  else printf("default budget %.0f bytes: this machine is not small; 16384x16384 left to the 8 GiB case\n", def);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);

  /* A smaller budget: a medium film never fits; two that fit alone do
   * not fit together (503 until one ends). No worker: jobs stay queued. */
  ASSERT_EQ_INT(start_daemon("budget300m", "300000000", &d), 0);
  expect_refused(d.http, "width=2048&height=2048", 413, "--memory-budget");
  char *a = submit_ok(d.http, "width=1024&height=1024&name=a");
  reply_t r2;
  submit(d.http, "width=1024&height=1024&name=b", NULL, &r2);
  ASSERT_EQ_INT(r2.status, 503);
  ASSERT(r2.retry_after);
  ASSERT_STR_CONTAINS(error_of(&r2, e, sizeof(e)), "--memory-budget");
  free(r2.body.data);
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/cancel", a);
  http_do("POST", d.http, path, NULL, NULL, 0, &r2);
  ASSERT_EQ_INT(r2.status, 200);
  free(r2.body.data);
  wait_cancelled(d.http, a);
  free(submit_ok(d.http, "width=1024&height=1024&name=b"));
  double used = metric(d.http, "ibpt_memory_bytes{use=\"jobs\"} ");
  ASSERT(used > 0 && used <= 300000000);
  free(a);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  printf("memory budget: 16384^2 refused (413), 2048^2 refused under 300 MB, a second 1024^2 503 until the first ended\n");
}

/* Job `id`'s JSON, read once (caller deletes). */
static cJSON *job_get(daemon_proc_t *d, const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  reply_t r;
  http_do("GET", d->http, path, NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 200);
  cJSON *j = cJSON_Parse(r.body.data);
  free(r.body.data);
  ASSERT(j != NULL);
  return j;
}

/* Issue 11: a worker that predates the PT multiplier map (no pt_boost_max
 * in its HELLO) renders every ASSIGN with m = 1, and one of another map
 * rule (HELLO's pt_map, e.g. the first rule, without the caustic class)
 * computes another map; either, mixed into a job of pt_boost 4, would
 * bias it: it gets the job of pt_boost=1, never the one of the default
 * pt_boost, which waits for workers; the job says its K. */
static void pt_boost_worker_case(daemon_proc_t *d, const char *name, uint32_t pt_boost_max,
                                 uint32_t pt_map) {
  fake_worker_t w;
  memset(&w, 0, sizeof(w));
  w.addr = d->workers;
  w.name = name;
  w.pt_boost_max = pt_boost_max;
  w.pt_map = pt_map;
  worker_launch(&w);
  char *plain = submit_ok(d->http, "width=8&height=8&spp=2&pt_boost=1&name=plain");
  char *boosted = submit_ok(d->http, "width=8&height=8&spp=2&name=boosted");
  cJSON *j = job_wait(d->http, plain, 120);
  ASSERT_EQ_INT(farm_num(j, "pt_boost"), 1);
  cJSON_Delete(j);
  j = job_get(d, boosted);
  printf("pt_boost: worker %s (pt_boost_max %u, pt_map %u) rendered the pt_boost=1 job; the job of "
         "pt_boost %g is %s, waiting for %s\n", name, pt_boost_max, pt_map, farm_num(j, "pt_boost"),
         farm_str(j, "state"), farm_str(j, "waiting_for"));
  ASSERT_EQ_INT(farm_num(j, "pt_boost"), IBPT_PT_BOOST_DEFAULT);
  ASSERT_STR_EQ(farm_str(j, "state"), "queued");
  ASSERT_STR_EQ(farm_str(j, "waiting_for"), "workers");
  ASSERT_EQ_INT(farm_num(j, "spp_pt") + farm_num(j, "spp_lt"), 0);
  cJSON_Delete(j);
  fake_worker_stop(&w);
  free(plain);
  free(boosted);
}

static void test_pt_boost_needs_a_worker_with_the_map(daemon_proc_t *d) {
  pt_boost_worker_case(d, "old-worker", 1, 0);
  pt_boost_worker_case(d, "first-rule-worker", 0, 1);
}

/* Issue 11: a worker whose kernels weigh paths by another MIS rule
 * (HELLO's mis: 1, the rule before mis_delta_ratio) mixed into an ibpt
 * job would bias it (the PT pass's and the LT pass's weights of a path no
 * longer sum to one): it renders a pt job, whose weights sum to one under
 * either rule, never an ibpt one, which waits for workers. Without the
 * rule in worker_may_take the ibpt job is rendered by it. */
static void test_ibpt_needs_a_worker_of_the_weights(daemon_proc_t *d) {
  fake_worker_t w;
  memset(&w, 0, sizeof(w));
  w.addr = d->workers;
  w.name = "first-weights-worker";
  w.mis = 1;
  worker_launch(&w);
  char *plain = submit_ok(d->http, "width=8&height=8&spp=2&technique=pt&name=pt-only");
  char *ibpt = submit_ok(d->http, "width=8&height=8&spp=2&pt_boost=1&name=ibpt-weights");
  cJSON *j = job_wait(d->http, plain, 120);
  ASSERT_STR_EQ(farm_str(j, "state"), "done");
  cJSON_Delete(j);
  j = job_get(d, ibpt);
  printf("mis: a worker of weights rule 1 rendered the pt job; the ibpt job is %s, waiting for %s\n",
         farm_str(j, "state"), farm_str(j, "waiting_for"));
  ASSERT_STR_EQ(farm_str(j, "state"), "queued");
  ASSERT_STR_EQ(farm_str(j, "waiting_for"), "workers");
  ASSERT_EQ_INT(farm_num(j, "spp_pt") + farm_num(j, "spp_lt"), 0);
  cJSON_Delete(j);
  fake_worker_stop(&w);
  free(plain);
  free(ibpt);
}

/* Making room (for --max-jobs, or in the memory budget) forgets the
 * oldest finished job, not the newest. */
static void test_forget_oldest_finished_job(void) {
  char data[400], log[400];
  snprintf(data, sizeof(data), "%s/maxjobs", g_dir);
  snprintf(log, sizeof(log), "%s/maxjobs.log", g_dir);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data,
                  "--auth", g_auth, "--max-jobs", "2", NULL};
  daemon_proc_t d;
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d), 0);
  char *id[3], path[128];
  for (int i = 0; i < 2; i++) {
    id[i] = submit_ok(d.http, "width=8&height=8");
    snprintf(path, sizeof(path), "/api/v1/jobs/%s/cancel", id[i]);
    reply_t r;
    http_do("POST", d.http, path, NULL, NULL, 0, &r);
    ASSERT_EQ_INT(r.status, 200);
    free(r.body.data);
    wait_cancelled(d.http, id[i]); /* finished only then */
  }
  id[2] = submit_ok(d.http, "width=8&height=8");
  long want[3] = {404, 200, 200};
  for (int i = 0; i < 3; i++) {
    reply_t r;
    snprintf(path, sizeof(path), "/api/v1/jobs/%s", id[i]);
    http_do("GET", d.http, path, NULL, NULL, 0, &r);
    ASSERT_EQ_INT(r.status, want[i]);
    free(r.body.data);
    free(id[i]);
  }
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  printf("max jobs: the oldest finished job was forgotten to make room\n");
}

/* ---- issue 9 item 13 ---- */

/* The limiter fed far more addresses than it has slots, all at one
 * instant: the exhausted address stays exhausted. */
static void test_rate_limit_bucket_collision(void) {
  rate_table_t *t = malloc(sizeof(*t));
  rate_init(t, 12345);
  struct sockaddr_in a;
  memset(&a, 0, sizeof(a));
  a.sin_family = AF_INET;
  inet_pton(AF_INET, "192.0.2.7", &a.sin_addr);
  const double rate = 5; /* 10 tokens of room */
  const uint64_t now = 1000000;
  for (int i = 0; i < 10; i++) ASSERT_EQ_INT(rate_take(t, (struct sockaddr *)&a, rate, now), 1);
  ASSERT_EQ_INT(rate_take(t, (struct sockaddr *)&a, rate, now), 0);
  struct sockaddr_in o = a;
  for (uint32_t i = 0; i < 100000; i++) {
    o.sin_addr.s_addr = htonl(0x0A000000u + i);
    rate_take(t, (struct sockaddr *)&o, rate, now);
    ASSERT_EQ_INT(rate_take(t, (struct sockaddr *)&a, rate, now), 0);
  }
  /* It refills with time, and only with time. */
  ASSERT_EQ_INT(rate_take(t, (struct sockaddr *)&a, rate, now + 100), 0);
  ASSERT_EQ_INT(rate_take(t, (struct sockaddr *)&a, rate, now + 400), 1);
  /* One IPv6 /64 is one client (two seconds on: the flood's buckets are
   * full again and free to reuse). */
  const uint64_t later = now + 3000;
  struct sockaddr_in6 v6;
  memset(&v6, 0, sizeof(v6));
  v6.sin6_family = AF_INET6;
  inet_pton(AF_INET6, "2001:db8:1:2::1", &v6.sin6_addr);
  for (int i = 0; i < 10; i++) ASSERT_EQ_INT(rate_take(t, (struct sockaddr *)&v6, rate, later), 1);
  inet_pton(AF_INET6, "2001:db8:1:2:ffff::9", &v6.sin6_addr);
  ASSERT_EQ_INT(rate_take(t, (struct sockaddr *)&v6, rate, later), 0);
  inet_pton(AF_INET6, "2001:db8:1:3::1", &v6.sin6_addr);
  ASSERT_EQ_INT(rate_take(t, (struct sockaddr *)&v6, rate, later), 1);
  free(t);
  printf("rate limit: an exhausted bucket stayed exhausted through 100000 colliding addresses\n");
}

/* The query parsers' refusals are IBPT_E* codes, each the class of what
 * is wrong (issue 8 item 5: no bare -1), with a reason where they give one. */
static void test_query_error_codes(void) {
  static query_t q;
  static const char *const keys[] = {"spp", "name", NULL};
  char msg[200];
#define QP(s) query_parse_buf(s, strlen(s), keys, &q, msg, sizeof(msg))
  ASSERT_EQ_INT(QP("spp=4&name=a%20b"), 0);
  ASSERT_EQ_INT(q.n, 2);
  ASSERT_EQ_INT(QP("bogus=1"), IBPT_EINVAL);
  ASSERT(strstr(msg, "bogus") != NULL);
  ASSERT_EQ_INT(QP("spp=1&spp=2"), IBPT_EPARSE);
  ASSERT_EQ_INT(QP("spp"), IBPT_EPARSE);
  ASSERT_EQ_INT(QP("spp=1&"), IBPT_EPARSE);
  ASSERT_EQ_INT(QP("name=%zz"), IBPT_EPARSE);
  ASSERT_EQ_INT(QP("name=%00"), IBPT_EPARSE);
  ASSERT_EQ_INT(QP("%zz=1"), IBPT_EPARSE);
  char longv[QUERY_VALUE_MAX + 16] = "name=";
  memset(longv + 5, 'x', QUERY_VALUE_MAX);
  longv[5 + QUERY_VALUE_MAX] = '\0';
  ASSERT_EQ_INT(QP(longv), IBPT_ETOOBIG);
  char longk[QUERY_KEY_MAX + 8];
  memset(longk, 'k', QUERY_KEY_MAX);
  memcpy(longk + QUERY_KEY_MAX, "=1", 3);
  ASSERT_EQ_INT(QP(longk), IBPT_ETOOBIG);
  static const char *const many[] = {"a", "b", "c", "d", "e", "f", "g", "h", "i",
                                     "j", "k", "l", "m", "n", "o", "p", "q", NULL};
  ASSERT_EQ_INT(
      query_parse_buf("a=1&b=1&c=1&d=1&e=1&f=1&g=1&h=1&i=1&j=1&k=1&l=1&m=1&n=1&o=1&p=1&q=1", 67,
                      many, &q, msg, sizeof(msg)),
      IBPT_ETOOBIG);
#undef QP
  int64_t x = 7;
  ASSERT_EQ_INT(parse_int("12", 0, 100, &x), 0);
  ASSERT_EQ_INT((int)x, 12);
  ASSERT_EQ_INT(parse_int("012", 0, 100, &x), IBPT_EPARSE);
  ASSERT_EQ_INT(parse_int("1x", 0, 100, &x), IBPT_EPARSE);
  ASSERT_EQ_INT(parse_int("-0", -5, 100, &x), IBPT_EPARSE);
  ASSERT_EQ_INT(parse_int("101", 0, 100, &x), IBPT_EINVAL);
  ASSERT_EQ_INT(parse_int("-1", 0, 100, &x), IBPT_EINVAL);
  ASSERT_EQ_INT(parse_int("99999999999999999999", 0, INT64_MAX, &x), IBPT_EINVAL);
  ASSERT_EQ_INT((int)x, 12); /* untouched by the refusals */
  double f = 0;
  ASSERT_EQ_INT(parse_decimal("1.5e1", 0, 100, &f), 0);
  ASSERT(f == 15);
  ASSERT_EQ_INT(parse_decimal("inf", 0, 100, &f), IBPT_EPARSE);
  ASSERT_EQ_INT(parse_decimal("1.", 0, 100, &f), IBPT_EPARSE);
  ASSERT_EQ_INT(parse_decimal("200", 0, 100, &f), IBPT_EINVAL);
  uint32_t r[2];
  ASSERT_EQ_INT(parse_ratio("3:4", 1, 1000, r), 0);
  ASSERT_EQ_INT((int)r[1], 4);
  ASSERT_EQ_INT(parse_ratio("34", 1, 1000, r), IBPT_EPARSE);
  ASSERT_EQ_INT(parse_ratio("3:x", 1, 1000, r), IBPT_EPARSE);
  ASSERT_EQ_INT(parse_ratio("3:1001", 1, 1000, r), IBPT_EINVAL);
  static const char *const names[] = {"queued", "done"};
  unsigned mask = 0;
  char bad[16];
  ASSERT_EQ_INT(query_name_list("done,queued", names, 2, &mask, bad, sizeof(bad)), 0);
  ASSERT_EQ_INT((int)mask, 3);
  ASSERT_EQ_INT(query_name_list("done,nope", names, 2, &mask, bad, sizeof(bad)), IBPT_EINVAL);
  ASSERT(!strcmp(bad, "nope"));
  printf("query codes: refusals are IBPT_EPARSE, IBPT_EINVAL or IBPT_ETOOBIG by class\n");
}

static void test_job_name_utf8_and_json(daemon_proc_t *d) {
  static const char *const bad[] = {"name=%FF%FEx", "name=a%0Ab", "name=%C2%85x", "name=%ED%A0%80",
                                    "name=%C0%AF", "name=tab%09"};
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) expect_refused(d->http, bad[i], 400, "name");
  /* Valid UTF-8 goes through and comes back as it was. */
  char *id = submit_ok(d->http, "width=8&height=8&name=caf%C3%A9%20%E2%9C%93");
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  reply_t r;
  http_do("GET", d->http, path, NULL, NULL, 0, &r);
  cJSON *j = cJSON_Parse(r.body.data);
  ASSERT_STR_CONTAINS(farm_str(j, "name"), "caf\xc3\xa9 \xe2\x9c\x93");
  cJSON_Delete(j);
  free(r.body.data);
  free(id);
  /* A scene whose own name is not UTF-8. */
  size_t len;
  char *scene = read_scene(&len);
  char *nm = strstr(scene, "\"cornell-caustic\"");
  ASSERT(nm != NULL);
  nm[1] = (char)0xff;
  submit(d->http, "width=8&height=8", scene, &r);
  char e[600];
  ASSERT_EQ_INT(r.status, 400);
  ASSERT_STR_CONTAINS(error_of(&r, e, sizeof(e)), "name");
  free(r.body.data);
  free(scene);
  /* Bytes echoed in an error are valid UTF-8 JSON. */
  submit(d->http, "technique=%FF%FE", NULL, &r);
  ASSERT_EQ_INT(r.status, 400);
  ASSERT_STR_CONTAINS(error_of(&r, e, sizeof(e)), "technique");
  free(r.body.data);
  /* A worker that calls itself something that is not UTF-8. */
  fake_worker_t w;
  worker_start(&w, d->workers, "bad\xff\xfe name\x01");
  http_do("GET", d->http, "/api/v1/workers", NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 200);
  ASSERT(ibpt_utf8_valid(r.body.data, r.body.len));
  j = cJSON_Parse(r.body.data);
  ASSERT(j != NULL);
  ASSERT_STR_CONTAINS(r.body.data, "name");
  cJSON_Delete(j);
  free(r.body.data);
  http_do("GET", d->http, "/api/v1/jobs", NULL, NULL, 0, &r);
  ASSERT(ibpt_utf8_valid(r.body.data, r.body.len));
  free(r.body.data);
  fake_worker_stop(&w);
  printf("names: invalid UTF-8 and control characters refused; every reply valid UTF-8 JSON\n");
}

static void test_strict_query(daemon_proc_t *d) {
  static const struct {
    const char *query, *names;
  } cases[] = {
      {"ratio=4294967297:1", "ratio"}, {"ratio=1:0", "ratio"},    {"ratio=+1:1", "ratio"},
      {"ratio=1:1:1", "ratio"},        {"ratio=01:1", "ratio"},   {"ratio=%201:1", "ratio"},
      {"ratio=1001:1", "ratio"},       {"time=0x10", "time"},     {"time=inf", "time"},
      {"time=nan", "time"},            {"time=%2010", "time"},    {"time=1e400", "time"},
      {"time=-1", "time"},             {"time=10%20", "time"},    {"spp=%2B5", "spp"},
      {"spp=0x10", "spp"},             {"spp=010", "spp"},        {"spp=%205", "spp"},
      {"spp=99999999999999999999", "spp"}, {"seed=4294967296", "seed"}, {"seed=-1", "seed"},
      {"priority=--1", "priority"},    {"priority=-0", "priority"}, {"spp=1&spp=2", "spp"},
      {"foo=1", "foo"},                {"spp", "spp"},            {"spp=", "spp"},
      {"name=%zz", "name"},            {"name=a%00b", "name"},    {"spp=4&", "query"},
      {"width=8&height=8&width=8", "width"}, {"max_depth=1e2", "max_depth"},
      {"priority=77777777777777777777", "priority"}, {"spp=18446744073709551617", "spp"},
      {"seed=18446744073709551616", "seed"}, {"pt_boost=0", "pt_boost"}, {"pt_boost=17", "pt_boost"},
      {"pt_boost=2&technique=pt", "pt_boost"}, {"technique=lt&pt_boost=4", "pt_boost"},
  };
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++)
    expect_refused(d->http, cases[i].query, 400, cases[i].names);
  /* Other routes take no parameters (PNG takes exposure only). */
  reply_t r;
  char e[600];
  http_do("GET", d->http, "/api/v1/jobs?x=1", NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 400);
  ASSERT_STR_CONTAINS(error_of(&r, e, sizeof(e)), "x");
  free(r.body.data);
  char *id = submit_ok(d->http, "width=8&height=8&time=1.5&priority=-5&ratio=3:2&spp=0");
  char path[160];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/image.exr?exposure=1", id);
  http_do("GET", d->http, path, NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 400);
  ASSERT_STR_CONTAINS(error_of(&r, e, sizeof(e)), "exposure");
  free(r.body.data);
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/image.png?exposure=0x1", id);
  http_do("GET", d->http, path, NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 400);
  ASSERT_STR_CONTAINS(error_of(&r, e, sizeof(e)), "exposure");
  free(r.body.data);
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/image.png?exposure=-1.25", id);
  http_do("GET", d->http, path, NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 200);
  free(r.body.data);
  cJSON *j = NULL;
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  http_do("GET", d->http, path, NULL, NULL, 0, &r);
  j = cJSON_Parse(r.body.data);
  ASSERT_EQ_INT(farm_num(j, "time_limit"), 1.5);
  ASSERT_EQ_INT(farm_num(j, "priority"), -5);
  cJSON_Delete(j);
  free(r.body.data);
  free(id);
  printf("query: %zu malformed, out-of-range, duplicate or unknown parameters refused, each naming its key\n",
         sizeof(cases) / sizeof(cases[0]));
}

/* Class: a malformed job id (letters after the digits, a sign, a number
 * past 2^64 - 1, nothing) answered 404 "no route", or "no such job" for
 * whatever number strtoull made of it. Each route's status and wording: a
 * malformed id 400 naming it, a well-formed unknown one 404 "no such
 * job", an unknown action of a job 404 "no route". */
static void test_route_status_wording(daemon_proc_t *d) {
  char *id = submit_ok(d->http, "width=8&height=8&spp=1&require=nobody-has-this");
  char *gid = submit_ok(d->http, "width=8&height=8&spp=1&require=nobody-has-this&frames=1..2");
  char idx[64], idslash[64], bogus[96], gbogus[96], gframe[96], idpath[64];
  snprintf(idx, sizeof(idx), "%sx", id);
  snprintf(idslash, sizeof(idslash), "/api/v1/jobs/%sabc/cancel", id);
  snprintf(bogus, sizeof(bogus), "/api/v1/jobs/%s/bogus", id);
  snprintf(gbogus, sizeof(gbogus), "/api/v1/jobs/%s/bogus", gid);
  snprintf(gframe, sizeof(gframe), "/api/v1/jobs/%s/frames/x", gid);
  snprintf(idpath, sizeof(idpath), "/api/v1/jobs/%s", id);
  char p1[96];
  snprintf(p1, sizeof(p1), "/api/v1/jobs/%s", idx);
  static char longid[200];
  memset(longid, 0, sizeof(longid));
  snprintf(longid, sizeof(longid), "/api/v1/jobs/");
  memset(longid + 13, '7', 100);
  const struct {
    const char *method, *path;
    long status;
    const char *needle;
  } cases[] = {
      {"GET", "/api/v1/jobs/abc", 400, "\"abc\" is not a job id"},
      {"GET", p1, 400, "is not a job id"},
      {"POST", idslash, 400, "abc\" is not a job id"},
      {"GET", "/api/v1/jobs/-1", 400, "\"-1\" is not a job id"},
      {"GET", "/api/v1/jobs/+1", 400, "\"+1\" is not a job id"},
      {"GET", "/api/v1/jobs/18446744073709551616", 400, "\"18446744073709551616\" is not a job id"},
      {"GET", longid, 400, "...\" is not a job id"},
      {"GET", "/api/v1/jobs/1.5/log", 400, "\"1.5\" is not a job id"},
      {"GET", "/api/v1/jobs/18446744073709551615", 404, "no such job"},
      {"GET", "/api/v1/jobs/424242/log", 404, "job 424242: no such job"},
      {"GET", bogus, 404, "no route"},
      {"GET", gbogus, 404, "no route"},
      {"GET", gframe, 404, "no frame"},
      {"GET", "/api/v2/things", 404, "no route"},
      {"GET", idpath, 200, "\"state\""},
  };
  reply_t r;
  char e[600];
  size_t n = sizeof(cases) / sizeof(cases[0]);
  for (size_t i = 0; i < n; i++) {
    http_do(cases[i].method, d->http, cases[i].path, NULL, NULL, 0, &r);
    const char *body = cases[i].status >= 400 ? error_of(&r, e, sizeof(e)) : (r.body.data ? r.body.data : "");
    if (r.status != cases[i].status || (cases[i].needle && !strstr(body, cases[i].needle)))
      fprintf(stderr, "%s %.60s: %ld %s (expected %ld with %s)\n", cases[i].method, cases[i].path, r.status, body,
              cases[i].status, cases[i].needle ? cases[i].needle : "-");
    ASSERT_EQ_INT(r.status, cases[i].status);
    if (cases[i].needle) ASSERT_STR_CONTAINS(body, cases[i].needle);
    free(r.body.data);
  }
  const char *gone[] = {id, gid};
  for (int k = 0; k < 2; k++) {
    snprintf(idpath, sizeof(idpath), "/api/v1/jobs/%s", gone[k]);
    http_do("DELETE", d->http, idpath, NULL, NULL, 0, &r);
    ASSERT(r.status == 204 || r.status == 202 || r.status == 200);
    free(r.body.data);
  }
  free(id);
  free(gid);
  printf("routes: %zu statuses and wordings (malformed ids 400 naming them, unknown ones 404)\n", n);
}

static void test_submit_disk_errors_are_5xx(void) {
  daemon_proc_t d;
  ASSERT_EQ_INT(start_daemon("fulldisk", NULL, &d), 0);
  /* A file-size limit of 1 MiB: writing a larger upload fails as a full
   * disk would (EFBIG; ENOSPC is answered the same). */
  struct rlimit lim = {1 << 20, 1 << 20};
  ASSERT_EQ_INT(prlimit(d.pid, RLIMIT_FSIZE, &lim, NULL), 0);
  size_t len;
  char *scene = read_scene(&len);
  size_t pad = (size_t)2 << 20;
  char *big = malloc(len + pad + 1);
  memcpy(big, scene, len);
  memset(big + len, ' ', pad);
  big[len + pad] = '\0';
  reply_t r;
  submit(d.http, "width=8&height=8", big, &r);
  char e[600];
  if (r.status != 507) fprintf(stderr, "full disk: %ld %s\n", r.status, r.body.data ? r.body.data : "");
  ASSERT_EQ_INT(r.status, 507);
  ASSERT(error_of(&r, e, sizeof(e))[0] != '\0');
  free(r.body.data);
  free(big);
  /* The next job's folder cannot be made: the daemon's fault, 500. */
  char path[600];
  snprintf(path, sizeof(path), "%s/fulldisk/jobs/2", g_dir);
  FILE *f = fopen(path, "w");
  ASSERT(f != NULL);
  fclose(f);
  submit(d.http, "width=8&height=8", scene, &r);
  if (r.status != 500) fprintf(stderr, "blocked folder: %ld %s\n", r.status, r.body.data ? r.body.data : "");
  ASSERT_EQ_INT(r.status, 500);
  free(r.body.data);
  /* A scene that names a mesh the upload lacks is still the client's. */
  static const char missing[] =
      "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 8, \"height\": 8}, \"camera\": {\"type\": \"pinhole\","
      " \"origin\": [0,0,3], \"target\": [0,0,0], \"up\": [0,1,0], \"fov_y\": 40}, \"materials\": {\"w\": "
      "{\"type\": \"diffuse\", \"reflectance\": [0.5,0.5,0.5]}}, \"shapes\": [{\"type\": \"mesh\", \"file\": "
      "\"nope.obj\", \"material\": \"w\"}]}";
  submit(d.http, "", missing, &r);
  if (r.status != 400) fprintf(stderr, "missing mesh: %ld %s\n", r.status, r.body.data ? r.body.data : "");
  ASSERT_EQ_INT(r.status, 400);
  free(r.body.data);
  free(scene);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  printf("disk errors: full disk 507, unwritable job folder 500, a missing mesh still 400\n");
}

/* ---- issue 12, items 5 and 6: progress and ETA, a strict API ---- */

/* A reply with its headers. */
typedef struct {
  long status;
  farm_buf_t body, head;
} hreply_t;

static void http_hdr(const char *method, const char *http, const char *path, const char *extra, hreply_t *r) {
  char url[4200];
  snprintf(url, sizeof(url), "http://%s%s", http, path);
  memset(r, 0, sizeof(*r));
  CURL *c = curl_easy_init();
  struct curl_slist *h = NULL;
  char auth[400];
  snprintf(auth, sizeof(auth), "Authorization: Bearer %s", g_admin);
  h = curl_slist_append(h, auth);
  if (extra) h = curl_slist_append(h, extra);
  curl_easy_setopt(c, CURLOPT_URL, url);
  curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, method);
  curl_easy_setopt(c, CURLOPT_HTTPHEADER, h);
  curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, farm_collect);
  curl_easy_setopt(c, CURLOPT_WRITEDATA, &r->body);
  curl_easy_setopt(c, CURLOPT_HEADERFUNCTION, farm_collect);
  curl_easy_setopt(c, CURLOPT_HEADERDATA, &r->head);
  curl_easy_setopt(c, CURLOPT_TIMEOUT, 120L);
  r->status = -1;
  if (curl_easy_perform(c) == CURLE_OK) curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &r->status);
  curl_slist_free_all(h);
  curl_easy_cleanup(c);
}

/* The value of header `name` (case aside) in r->head, or "" (out: cap bytes). */
static const char *hdr_value(const hreply_t *r, const char *name, char *out, size_t cap) {
  out[0] = '\0';
  size_t n = strlen(name);
  for (const char *p = r->head.data; p && *p;) {
    const char *eol = strchr(p, '\n');
    if (!strncasecmp(p, name, n) && p[n] == ':') {
      const char *v = p + n + 1;
      while (*v == ' ') v++;
      size_t len = (size_t)((eol ? eol : v + strlen(v)) - v);
      while (len && (v[len - 1] == '\r' || v[len - 1] == ' ')) len--;
      snprintf(out, cap, "%.*s", (int)len, v);
      return out;
    }
    p = eol ? eol + 1 : NULL;
  }
  return out;
}

/* Whether the space-separated words of `want` occur in `have` in that order. */
static int in_order(const char *have, const char *want) {
  char w[256];
  snprintf(w, sizeof(w), "%s", want);
  const char *at = have;
  for (char *tok = strtok(w, " "); tok; tok = strtok(NULL, " ")) {
    char word[64];
    snprintf(word, sizeof(word), "%s ", tok);
    const char *p = at;
    while ((p = strstr(p, word)) && p != have && p[-1] != ' ') p++;
    if (!p) return 0;
    at = p + strlen(word);
  }
  return 1;
}

static void hreply_free(hreply_t *r) {
  free(r->body.data);
  free(r->head.data);
}

static cJSON *get_json(const char *http, const char *path) {
  reply_t r;
  http_do("GET", http, path, NULL, NULL, 0, &r);
  if (r.status != 200) fprintf(stderr, "GET %s: %ld %s\n", path, r.status, r.body.data ? r.body.data : "");
  ASSERT_EQ_INT(r.status, 200);
  ASSERT(ibpt_utf8_valid(r.body.data, r.body.len));
  cJSON *j = cJSON_Parse(r.body.data);
  ASSERT(j != NULL);
  free(r.body.data);
  return j;
}

/* The events of job `id`'s log, each followed by a space, into `out`
 * (`cap` bytes); returns the log's count of dropped entries. */
static int log_events(const char *http, const char *id, char *out, size_t cap) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/log", id);
  cJSON *o = get_json(http, path);
  out[0] = '\0';
  const cJSON *e;
  cJSON_ArrayForEach(e, cJSON_GetObjectItemCaseSensitive(o, "entries")) {
    size_t l = strlen(out);
    snprintf(out + l, cap - l, "%s ", farm_str(e, "event"));
  }
  int dropped = (int)farm_num(o, "dropped");
  cJSON_Delete(o);
  return dropped;
}

/* Waits until job `id`'s log holds the events `want` in that order (the
 * daemon notes changes on a 250 ms timer, later on a loaded machine); its
 * events in `out`. */
static void wait_log(const char *http, const char *id, const char *want, char *out, size_t cap) {
  double t0 = farm_now();
  for (;;) {
    log_events(http, id, out, cap);
    if (in_order(out, want)) return;
    if (farm_now() - t0 > 60) fprintf(stderr, "log: %s (waiting for %s)\n", out, want);
    ASSERT(farm_now() - t0 <= 60);
    usleep(100000);
  }
}

/* Every route, with a parameter it does not take, a malformed query and
 * the malformed values of the parameters it does take: each a 400 whose
 * error names the parameter (and nothing was done: the job is still
 * there, queued, with its priority). */
static void test_every_route_refuses_bad_queries(void) {
  daemon_proc_t d;
  ASSERT_EQ_INT(start_daemon("routes", NULL, &d), 0);
  char *id = submit_ok(d.http, "width=8&height=8&spp=4&name=keep");
  char j[64];
  snprintf(j, sizeof(j), "/api/v1/jobs/%s", id);
  static const struct {
    const char *method, *path, *query, *names;
  } cases[] = {
      {"GET", "/healthz", "bogus=1", "bogus"},
      {"GET", "/metrics", "bogus=1", "bogus"},
      {"GET", "/api/v1/workers", "bogus=1", "bogus"},
      {"GET", "/api/v1/jobs", "bogus=1", "bogus"},
      {"GET", "/api/v1/jobs", "state=nope", "state"},
      {"GET", "/api/v1/jobs", "state=queued,", "state"},
      {"GET", "/api/v1/jobs", "state=queued&state=done", "state"},
      {"GET", "/api/v1/jobs", "limit=0", "limit"},
      {"GET", "/api/v1/jobs", "limit=10001", "limit"},
      {"GET", "/api/v1/jobs", "limit=x", "limit"},
      {"GET", "/api/v1/jobs", "limit=-1", "limit"},
      {"GET", "/api/v1/jobs", "after=0", "after"},
      {"GET", "/api/v1/jobs", "after=1x", "after"},
      {"GET", "/api/v1/jobs", "name=", "name"},
      {"GET", "/api/v1/jobs", "name=a&name_prefix=b", "name"},
      {"GET", "/api/v1/jobs", "%zz=1", "query"},
      {"POST", "/api/v1/jobs", "bogus=1", "bogus"},
      {"GET", "@", "bogus=1", "bogus"},
      {"DELETE", "@", "bogus=1", "bogus"},
      {"GET", "@/log", "bogus=1", "bogus"},
      {"GET", "@/image.exr", "bogus=1", "bogus"},
      {"GET", "@/image.exr", "exposure=1", "exposure"},
      {"GET", "@/image.png", "exposure=x", "exposure"},
      {"GET", "@/image.png", "exposure=64", "exposure"},
      {"GET", "@/image.png", "bogus=1", "bogus"},
      {"POST", "@/cancel", "bogus=1", "bogus"},
      {"POST", "@/pause", "bogus=1", "bogus"},
      {"POST", "@/resume", "bogus=1", "bogus"},
      {"POST", "@/priority", "bogus=1", "bogus"},
      {"POST", "@/priority", "priority=1e3", "priority"},
      {"POST", "@/priority", "priority=1&priority=2", "priority"},
      {"GET", "/api/v1/events", "bogus=1", "bogus"},
      {"GET", "/", "bogus=1", "bogus"},
      {"GET", "/app.js", "v=2", "v"},
      {"GET", "/style.css", "%zz", "query"},
  };
  size_t n = sizeof(cases) / sizeof(cases[0]);
  for (size_t i = 0; i < n; i++) {
    char path[600];
    snprintf(path, sizeof(path), "%s%s?%s", cases[i].path[0] == '@' ? j : cases[i].path,
             cases[i].path[0] == '@' ? cases[i].path + 1 : "", cases[i].query);
    reply_t r;
    http_do(cases[i].method, d.http, path, NULL, NULL, 0, &r);
    if (r.status != 400 || !r.body.data || !strstr(r.body.data, cases[i].names))
      fprintf(stderr, "%s %s: %ld %s (should be 400 naming %s)\n", cases[i].method, path, r.status,
              r.body.data ? r.body.data : "", cases[i].names);
    ASSERT_EQ_INT(r.status, 400);
    ASSERT(ibpt_utf8_valid(r.body.data, r.body.len));
    ASSERT_STR_CONTAINS(r.body.data, cases[i].names);
    free(r.body.data);
  }
  cJSON *job = get_json(d.http, j);
  ASSERT_STR_EQ(farm_str(job, "state"), "queued");
  ASSERT_STR_EQ(farm_str(job, "name"), "keep");
  cJSON_Delete(job);
  free(id);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  printf("routes: %zu unknown, repeated or malformed query parameters over every route, each a 400 naming it\n", n);
}

/* The ids of a {"jobs": [...]} reply, comma-separated, into out. */
static void list_ids(const cJSON *o, char *out, size_t cap) {
  out[0] = '\0';
  const cJSON *e;
  cJSON_ArrayForEach(e, cJSON_GetObjectItemCaseSensitive(o, "jobs")) {
    size_t k = strlen(out);
    snprintf(out + k, cap - k, "%s%s", k ? "," : "", farm_str(e, "id"));
  }
}

static void test_list_filters_and_pages(void) {
  daemon_proc_t d;
  ASSERT_EQ_INT(start_daemon("list", NULL, &d), 0);
  static const char *names[] = {"alpha-1", "alpha-2", "beta", "alpha 3", "gamma"};
  char *ids[5];
  for (int i = 0; i < 5; i++) {
    char q[128], esc[64];
    snprintf(esc, sizeof(esc), "%s", names[i]);
    for (char *c = esc; *c; c++)
      if (*c == ' ') *c = '+';
    snprintf(q, sizeof(q), "width=8&height=8&spp=4&name=%s", esc);
    ids[i] = submit_ok(d.http, q);
  }
  reply_t r;
  char path[256], got[256], want[256];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/cancel", ids[2]);
  http_do("POST", d.http, path, NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 200);
  free(r.body.data);
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", ids[2]);
  for (int k = 0; k < 300; k++) { /* cancelled once its end is durable */
    cJSON *c = get_json(d.http, path);
    int ok = !strcmp(farm_str(c, "state"), "cancelled");
    cJSON_Delete(c);
    if (ok) break;
    ASSERT(k < 299);
    usleep(100000);
  }
  /* No worker: the others stay queued. Newest first. */
  static const struct {
    const char *query;
    int want[5];
  } cases[] = {
      {"", {4, 3, 2, 1, 0}},
      {"state=queued", {4, 3, 1, 0, -1}},
      {"state=cancelled", {2, -1}},
      {"state=cancelled,queued", {4, 3, 2, 1, 0}},
      {"state=running", {-1}},
      {"name=alpha-2", {1, -1}},
      {"name=alpha", {-1}},
      {"name=alpha+3", {3, -1}},
      {"name_prefix=alpha", {3, 1, 0, -1}},
      {"name_prefix=alpha&state=cancelled", {-1}},
  };
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
    snprintf(path, sizeof(path), "/api/v1/jobs%s%s", cases[i].query[0] ? "?" : "", cases[i].query);
    cJSON *o = get_json(d.http, path);
    list_ids(o, got, sizeof(got));
    want[0] = '\0';
    for (int k = 0; k < 5 && cases[i].want[k] >= 0; k++) {
      size_t l = strlen(want);
      snprintf(want + l, sizeof(want) - l, "%s%s", l ? "," : "", ids[cases[i].want[k]]);
    }
    if (strcmp(got, want)) fprintf(stderr, "?%s: [%s], not [%s]\n", cases[i].query, got, want);
    ASSERT_STR_EQ(got, want);
    ASSERT(cJSON_IsNull(cJSON_GetObjectItemCaseSensitive(o, "next")));
    cJSON_Delete(o);
  }
  /* Pages of 2 by the cursor, following `next` (which keeps the filter):
   * every job once, in order, the last page without a next. */
  const char *starts[] = {"/api/v1/jobs?limit=2", "/api/v1/jobs?name_prefix=alpha&limit=2"};
  const char *expect[] = {"", ""};
  char all[256], alpha[256];
  snprintf(all, sizeof(all), "%s,%s,%s,%s,%s", ids[4], ids[3], ids[2], ids[1], ids[0]);
  snprintf(alpha, sizeof(alpha), "%s,%s,%s", ids[3], ids[1], ids[0]);
  expect[0] = all;
  expect[1] = alpha;
  for (int s = 0; s < 2; s++) {
    char next[2048], seen[512] = "";
    snprintf(next, sizeof(next), "%s", starts[s]);
    int pages = 0;
    for (;;) {
      cJSON *o = get_json(d.http, next);
      list_ids(o, got, sizeof(got));
      ASSERT(cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(o, "jobs")) <= 2);
      size_t l = strlen(seen);
      snprintf(seen + l, sizeof(seen) - l, "%s%s", l && got[0] ? "," : "", got);
      pages++;
      const cJSON *nx = cJSON_GetObjectItemCaseSensitive(o, "next");
      if (cJSON_IsNull(nx)) {
        cJSON_Delete(o);
        break;
      }
      ASSERT(cJSON_IsString(nx));
      if (s == 1) ASSERT_STR_CONTAINS(nx->valuestring, "name_prefix=alpha");
      snprintf(next, sizeof(next), "%s", nx->valuestring);
      cJSON_Delete(o);
      ASSERT(pages < 10);
    }
    ASSERT_STR_EQ(seen, expect[s]);
    ASSERT_EQ_INT(pages, s == 0 ? 3 : 2);
  }
  for (int i = 0; i < 5; i++) free(ids[i]);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  printf("list: state and name filters, name prefixes, pages of 2 by the cursor with every job once\n");
}

static const char g_no_light_scene[] =
    "{\"format\": \"ibpt-scene/1\", \"name\": \"dark\", \"film\": {\"width\": 8, \"height\": 8}, \"camera\": "
    "{\"type\": \"pinhole\", \"origin\": [0,0,3], \"target\": [0,0,0], \"up\": [0,1,0], \"fov_y\": 40}, "
    "\"materials\": {\"w\": {\"type\": \"diffuse\", \"reflectance\": [0.5,0.5,0.5]}}, \"shapes\": [{\"type\": "
    "\"sphere\", \"center\": [0,0,0], \"radius\": 1, \"material\": \"w\"}]}";

/* A done job's images: Content-Length, ETag, Last-Modified,
 * Content-Disposition, 304 on If-None-Match; its log; warnings. */
static void test_images_log_warnings(void) {
  daemon_proc_t d;
  ASSERT_EQ_INT(start_daemon("headers", NULL, &d), 0);
  /* A scene without light: a warning in the 201 and in the job. */
  reply_t r;
  submit(d.http, "spp=2", g_no_light_scene, &r);
  ASSERT_EQ_INT(r.status, 201);
  cJSON *o = cJSON_Parse(r.body.data);
  const cJSON *w = cJSON_GetObjectItemCaseSensitive(o, "warnings");
  ASSERT_EQ_INT(cJSON_GetArraySize(w), 1);
  ASSERT_STR_CONTAINS(cJSON_GetArrayItem(w, 0)->valuestring, "no light");
  char dark[32];
  snprintf(dark, sizeof(dark), "%s", farm_str(o, "id"));
  cJSON_Delete(o);
  free(r.body.data);
  char path[256];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", dark);
  o = get_json(d.http, path);
  ASSERT_EQ_INT(cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(o, "warnings")), 1);
  /* No worker yet: waiting for workers, no ETA. */
  ASSERT_STR_EQ(farm_str(o, "waiting_for"), "workers");
  ASSERT(cJSON_IsNull(cJSON_GetObjectItemCaseSensitive(o, "eta_s")));
  ASSERT_NEAR(farm_num(o, "progress"), 0, 0);
  cJSON_Delete(o);
  /* The lit scene: no warning. */
  char *id = submit_ok(d.http, "width=8&height=8&spp=6&name=shot+010%2Fa");
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  o = get_json(d.http, path);
  ASSERT_EQ_INT(cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(o, "warnings")), 0);
  cJSON_Delete(o);
  fake_worker_t fw;
  worker_start(&fw, d.workers, "log-worker");
  cJSON_Delete(job_wait(d.http, dark, 120));
  o = job_wait(d.http, id, 120);
  ASSERT_NEAR(farm_num(o, "progress"), 1, 0);
  ASSERT(cJSON_IsNull(cJSON_GetObjectItemCaseSensitive(o, "waiting_for")));
  cJSON_Delete(o);

  hreply_t h;
  char v[512], etag[256];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/image.exr", id);
  http_hdr("GET", d.http, path, NULL, &h);
  ASSERT_EQ_INT(h.status, 200);
  ASSERT(h.body.len > 100);
  ASSERT_EQ_INT(strtoull(hdr_value(&h, "content-length", v, sizeof(v)), NULL, 10), h.body.len);
  hdr_value(&h, "etag", etag, sizeof(etag));
  ASSERT(etag[0] == '"' && strlen(etag) > 4);
  char fname[128];
  snprintf(fname, sizeof(fname), "attachment; filename=\"shot_010_a-%s.exr\"", id);
  ASSERT_STR_EQ(hdr_value(&h, "content-disposition", v, sizeof(v)), fname);
  struct tm tm;
  memset(&tm, 0, sizeof(tm));
  const char *end = strptime(hdr_value(&h, "last-modified", v, sizeof(v)), "%a, %d %b %Y %H:%M:%S GMT", &tm);
  ASSERT(end != NULL && *end == '\0');
  double lm = (double)timegm(&tm);
  ASSERT(fabs(lm - (double)time(NULL)) < 600);
  hreply_free(&h);
  /* The same image again: 304 and no body; another tag: the image. */
  char inm[300];
  snprintf(inm, sizeof(inm), "If-None-Match: W/\"nope\", %s", etag);
  http_hdr("GET", d.http, path, inm, &h);
  ASSERT_EQ_INT(h.status, 304);
  ASSERT_EQ_INT(h.body.len, 0);
  ASSERT_STR_EQ(hdr_value(&h, "etag", v, sizeof(v)), etag);
  hreply_free(&h);
  http_hdr("GET", d.http, path, "If-None-Match: \"other\"", &h);
  ASSERT_EQ_INT(h.status, 200);
  hreply_free(&h);
  /* PNGs: their own tags, by exposure. */
  char tags[2][256];
  for (int k = 0; k < 2; k++) {
    snprintf(path, sizeof(path), "/api/v1/jobs/%s/image.png?exposure=%s", id, k ? "1.5" : "0");
    http_hdr("GET", d.http, path, NULL, &h);
    ASSERT_EQ_INT(h.status, 200);
    ASSERT_EQ_INT(strtoull(hdr_value(&h, "content-length", v, sizeof(v)), NULL, 10), h.body.len);
    hdr_value(&h, "etag", tags[k], sizeof(tags[k]));
    ASSERT_STR_CONTAINS(hdr_value(&h, "content-disposition", v, sizeof(v)), ".png\"");
    hreply_free(&h);
  }
  ASSERT(strcmp(tags[0], tags[1]) && strcmp(tags[0], etag) && strcmp(tags[1], etag));

  /* The log: submitted, started, the worker that took part, the end. */
  char events[1024] = "";
  wait_log(d.http, id, "submitted started worker end", events, sizeof(events));
  events[0] = '\0';
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/log", id);
  o = get_json(d.http, path);
  ASSERT_STR_EQ(farm_str(o, "job"), id);
  const cJSON *e;
  cJSON_ArrayForEach(e, cJSON_GetObjectItemCaseSensitive(o, "entries")) {
    size_t l = strlen(events);
    snprintf(events + l, sizeof(events) - l, "%s ", farm_str(e, "event"));
    ASSERT(strlen(farm_str(e, "time")) == 24); /* 2026-12-16T18:00:00.000Z */
    if (!strcmp(farm_str(e, "event"), "worker")) ASSERT_STR_CONTAINS(farm_str(e, "message"), "log-worker");
  }
  if (!in_order(events, "submitted started worker end")) fprintf(stderr, "log: %s\n", events);
  ASSERT(in_order(events, "submitted started worker end"));
  cJSON_Delete(o);
  /* Pause, priority, resume, cancel of a queued job: each logged. */
  fake_worker_stop(&fw);
  char *q = submit_ok(d.http, "width=8&height=8&spp=4");
  const char *acts[] = {"pause", "priority?priority=7", "resume", "cancel"};
  const char *logged[] = {"submitted paused", "submitted paused priority", "submitted paused priority resumed",
                          "submitted paused priority resumed end"};
  for (int k = 0; k < 4; k++) {
    snprintf(path, sizeof(path), "/api/v1/jobs/%s/%s", q, acts[k]);
    http_do("POST", d.http, path, NULL, NULL, 0, &r);
    ASSERT_EQ_INT(r.status, 200);
    free(r.body.data);
    /* Each change noted before the next is made. */
    wait_log(d.http, q, logged[k], events, sizeof(events));
  }
  ASSERT_EQ_INT(log_events(d.http, q, events, sizeof(events)), 0);
  /* A worker whose second result holds a NaN: a bad result, the worker
   * dropped, the job waiting for workers, then cancelled. */
  char *b = submit_ok(d.http, "width=8&height=8&spp=400");
  memset(&fw, 0, sizeof(fw));
  fw.addr = d.workers;
  fw.name = "nan-worker";
  fw.sleep_per[0] = fw.sleep_per[1] = 0.02;
  fw.poison_after = 1;
  worker_launch(&fw);
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", b);
  for (int k = 0;; k++) { /* until the daemon has dropped it and the job waits */
    cJSON *c = get_json(d.http, path);
    int waiting = farm_num(c, "bad_results") >= 1 && !strcmp(farm_str(c, "waiting_for"), "workers");
    cJSON_Delete(c);
    if (waiting) break;
    ASSERT(k < 600);
    usleep(100000);
  }
  /* The wait noted (both orders of bad_result and worker_left end so). */
  wait_log(d.http, b, "bad_result waiting", events, sizeof(events));
  snprintf(path, sizeof(path), "/api/v1/jobs/%s/cancel", b);
  http_do("POST", d.http, path, NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 200);
  free(r.body.data);
  fake_worker_stop(&fw);
  for (int k = 0;; k++) {
    snprintf(path, sizeof(path), "/api/v1/jobs/%s", b);
    cJSON *c = get_json(d.http, path);
    int ended = !strcmp(farm_str(c, "state"), "cancelled");
    cJSON_Delete(c);
    if (ended) break;
    ASSERT(k < 600);
    usleep(100000);
  }
  wait_log(d.http, b, "waiting end", events, sizeof(events));
  /* Results are decoded on the pool side by side: when the NaN result is
   * judged before the good first one, the worker is dropped first and the
   * good one is stale (result_after), so the worker never took part and
   * the log names no worker, and none that left. If it took part, its
   * leaving is logged. */
  int took_part = in_order(events, "worker");
  int logged_ok = took_part ? in_order(events, "submitted started worker bad_result worker_left waiting end") ||
                                  in_order(events, "submitted started worker worker_left bad_result waiting end")
                            : in_order(events, "submitted started bad_result waiting end") &&
                                  !in_order(events, "worker_left");
  if (!logged_ok) fprintf(stderr, "log: %s\n", events);
  ASSERT(logged_ok);
  free(b);
  http_do("GET", d.http, "/api/v1/jobs/999/log", NULL, NULL, 0, &r);
  ASSERT_EQ_INT(r.status, 404);
  free(r.body.data);
  free(q);
  free(id);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  printf("images: Content-Length, ETag (by counts, format, exposure), Last-Modified, Content-Disposition, "
         "304 on If-None-Match; log: submitted, started, worker, bad_result, worker_left, waiting, pause, "
         "priority, resume, end; no-light warning in the 201 and the job\n");
}

/*
 * The ETA of a steady job against the truth: a fake device of a known
 * speed (PT 40 ms, LT 80 ms per sample per pixel, slept and reported)
 * renders 170 + 170 spp (about 20 s), paused for 7 s on the way (the
 * assignments in flight go on for about 4 s, then it idles). Checked:
 * waiting for workers and no ETA before the worker comes; no ETA before
 * anything is merged; progress below 1 while a pass is short of its
 * target and equal to the cost-weighted count; no ETA while paused; from
 * 10% on an ETA, within 20% of the true remaining time until the last
 * tenth and the predicted end within 20% of the duration throughout.
 */
#define ETA_SPP 170
#define ETA_POLLS 2048
static void test_eta_of_a_steady_job(void) {
  daemon_proc_t d;
  ASSERT_EQ_INT(start_daemon("eta", NULL, &d), 0);
  char q[128];
  snprintf(q, sizeof(q), "width=8&height=8&spp=%d", ETA_SPP);
  char *id = submit_ok(d.http, q);
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  /* Said once the scheduler looked (a loaded machine: later). */
  cJSON *o = NULL;
  for (double tw = farm_now(); (o = get_json(d.http, path)) && strcmp(farm_str(o, "waiting_for"), "workers"); usleep(50000)) {
    ASSERT(farm_now() - tw < 60);
    cJSON_Delete(o);
  }
  ASSERT_STR_EQ(farm_str(o, "waiting_for"), "workers");
  ASSERT(cJSON_IsNull(cJSON_GetObjectItemCaseSensitive(o, "eta_s")));
  cJSON_Delete(o);
  fake_worker_t fw;
  memset(&fw, 0, sizeof(fw));
  fw.addr = d.workers;
  fw.name = "steady";
  fw.sleep_per[0] = 0.04;
  fw.sleep_per[1] = 0.08;
  worker_launch(&fw);
  static struct {
    double t, progress, eta;
    int paused, pt, lt;
  } s[ETA_POLLS];
  int n = 0, paused = 0;
  double t0 = farm_now(), pause_at = -1, resumed_at = -1, end = -1;
  while (n < ETA_POLLS) {
    o = get_json(d.http, path);
    double t = farm_now() - t0;
    const char *st = farm_str(o, "state");
    const cJSON *eta = cJSON_GetObjectItemCaseSensitive(o, "eta_s");
    s[n].t = t;
    s[n].progress = farm_num(o, "progress");
    s[n].eta = cJSON_IsNumber(eta) ? eta->valuedouble : -1;
    s[n].paused = !strcmp(st, "paused");
    s[n].pt = (int)farm_num(o, "spp_pt");
    s[n].lt = (int)farm_num(o, "spp_lt");
    /* 100% only with both passes complete; cost-weighted while running. */
    if (s[n].pt < ETA_SPP || s[n].lt < ETA_SPP) ASSERT(s[n].progress < 1);
    if (s[n].pt + s[n].lt == 0) ASSERT(s[n].eta < 0);
    if (s[n].pt > 0 && s[n].lt > 0 && strcmp(st, "done")) {
      double want = (0.04 * s[n].pt + 0.08 * s[n].lt) / (0.12 * ETA_SPP);
      ASSERT_NEAR(s[n].progress, want, 1e-6);
    }
    if (s[n].paused) ASSERT(s[n].eta < 0);
    int done = !strcmp(st, "done");
    cJSON_Delete(o);
    n++;
    if (done) {
      end = t;
      break;
    }
    if (!paused && s[n - 1].progress >= 0.4) {
      char p2[160];
      snprintf(p2, sizeof(p2), "%s/pause", path);
      reply_t r;
      http_do("POST", d.http, p2, NULL, NULL, 0, &r);
      ASSERT_EQ_INT(r.status, 200);
      free(r.body.data);
      paused = 1;
      pause_at = t;
    } else if (paused == 1 && t - pause_at >= 7) {
      char p2[160];
      snprintf(p2, sizeof(p2), "%s/resume", path);
      reply_t r;
      http_do("POST", d.http, p2, NULL, NULL, 0, &r);
      ASSERT_EQ_INT(r.status, 200);
      free(r.body.data);
      paused = 2;
      resumed_at = farm_now() - t0;
    }
    ASSERT(t < 240);
    usleep(200000);
  }
  ASSERT(end > 0 && resumed_at > 0);
  fake_worker_stop(&fw);
  /* The truth: the time left to the end, less the idle part of the pause
   * still ahead (the assignments in flight when it was paused still
   * render: idle from the last merge in the pause to the resume). */
  double stall = pause_at;
  for (int i = 1; i < n; i++)
    if (s[i].t > pause_at && s[i].t <= resumed_at && s[i].pt + s[i].lt != s[i - 1].pt + s[i - 1].lt) stall = s[i].t;
  double idle = resumed_at - stall;
  double first = -1, duration = end - idle, worst = 0, worst_end = 0;
  int checked = 0;
  for (int i = 0; i < n; i++) {
    if (s[i].progress < 0.1 || s[i].paused || s[i].progress >= 1) continue;
    if (s[i].t >= pause_at - 0.5 && s[i].t <= resumed_at + 0.5) continue; /* the requests in flight */
    double truth = end - s[i].t - (s[i].t < pause_at ? idle : 0);
    if (s[i].eta < 0) fprintf(stderr, "no ETA at %.1f s (%.0f%%)\n", s[i].t, s[i].progress * 100);
    ASSERT(s[i].eta >= 0);
    if (first < 0) first = s[i].progress;
    double e_end = fabs(s[i].eta - truth) / duration;
    if (e_end > worst_end) worst_end = e_end;
    if (truth > 0.1 * duration) {
      double rel = fabs(s[i].eta - truth) / truth;
      if (rel > worst) worst = rel;
      if (rel > 0.2) fprintf(stderr, "at %.1f s (%.0f%%): eta %.2f s, truth %.2f s\n", s[i].t, s[i].progress * 100,
                             s[i].eta, truth);
      ASSERT(rel <= 0.2);
      checked++;
    }
  }
  ASSERT(worst_end <= 0.2);
  ASSERT(checked >= 20);
  free(id);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  printf("eta: a steady %.1f s job paused 7 s (%.1f s idle): %d estimates from 10%% on, remaining time within %.1f%% "
         "(bound 20%%), predicted end within %.1f%% of the duration\n",
         duration, idle, checked, worst * 100, worst_end * 100);
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  if (argc != 3) {
    fprintf(stderr, "usage: test_daemon_http DAEMON WORKER\n");
    return 2;
  }
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[1]);
  snprintf(g_worker_bin, sizeof(g_worker_bin), "%s", argv[2]);
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-http-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  curl_global_init(CURL_GLOBAL_ALL);
  snprintf(g_auth, sizeof(g_auth), "%s/auth.json", g_dir);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "admin", "admin", g_auth, g_admin), 0);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "workers", "worker", g_auth, g_worker_token), 0);
  g_farm_token = g_admin;

  /* IBPT_TEST_ONLY=NAME runs one class (to show it failing on an older daemon). */
  const char *only = getenv("IBPT_TEST_ONLY");
  const char *side = getenv("IBPT_TEST_IMAGE_SIDE");
  if (side && atoi(side) >= 64 && atoi(side) <= 8192) g_big = atoi(side);
#define WANT(name) (!only || !*only || strstr(#name, only))
  if (WANT(test_rate_limit_bucket_collision)) test_rate_limit_bucket_collision();
  if (WANT(test_query_error_codes)) test_query_error_codes();
  if (WANT(test_worker_token_leak_to_other_daemon)) test_worker_token_leak_to_other_daemon();
  if (WANT(test_strict_query) || WANT(test_job_name_utf8_and_json) || WANT(test_route_status_wording)) {
    daemon_proc_t d;
    ASSERT_EQ_INT(start_daemon("main", NULL, &d), 0);
    if (WANT(test_route_status_wording)) test_route_status_wording(&d);
    if (WANT(test_strict_query)) test_strict_query(&d);
    if (WANT(test_job_name_utf8_and_json)) test_job_name_utf8_and_json(&d);
    ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  }
  if (WANT(test_pt_boost_needs_a_worker_with_the_map) || WANT(test_ibpt_needs_a_worker_of_the_weights)) {
    daemon_proc_t d;
    ASSERT_EQ_INT(start_daemon("ptmap", NULL, &d), 0);
    if (WANT(test_pt_boost_needs_a_worker_with_the_map)) test_pt_boost_needs_a_worker_with_the_map(&d);
    if (WANT(test_ibpt_needs_a_worker_of_the_weights)) test_ibpt_needs_a_worker_of_the_weights(&d);
    ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  }
  if (WANT(test_submit_disk_errors_are_5xx)) test_submit_disk_errors_are_5xx();
  if (WANT(test_every_route_refuses_bad_queries)) test_every_route_refuses_bad_queries();
  if (WANT(test_list_filters_and_pages)) test_list_filters_and_pages();
  if (WANT(test_images_log_warnings)) test_images_log_warnings();
  if (WANT(test_eta_of_a_steady_job)) test_eta_of_a_steady_job();
  if (WANT(test_memory_budget_refuses_huge_films)) test_memory_budget_refuses_huge_films();
  if (WANT(test_forget_oldest_finished_job)) test_forget_oldest_finished_job();
  if (WANT(test_image_downloads_off_the_loop)) test_image_downloads_off_the_loop();
  if (WANT(test_image_snapshot_consistent_while_merging)) test_image_snapshot_consistent_while_merging();

  curl_global_cleanup();
  char rm[400];
  snprintf(rm, sizeof(rm), "rm -rf '%s'", g_dir);
  if (system(rm) != 0) fprintf(stderr, "could not remove %s\n", g_dir);
  printf("test_daemon_http: all passed\n");
  return 0;
}
