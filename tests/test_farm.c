/*
 * Integration tests of the farm on 127.0.0.1, ports chosen at run time: a
 * real ibpt-daemon and two ibpt-worker processes (one PoCL device each)
 * render scenes/cornell-caustic.json.
 *  1. The status endpoints show both workers, their roles and the job's
 *     progress while it runs; the result agrees with a local render of the
 *     same sample indices (the RNG is keyed by index, so only float
 *     summation order differs) and has exactly the requested counts.
 *     With ratio=auto the daemon's variances agree with an independent
 *     estimate within RATIO_TOL_SE standard errors, its PT share of device
 *     time follows from them and its own costs, ibpt-render --ratio auto's
 *     share follows from the same variances and its costs, and the image
 *     equals a clean render of the same sample indices.
 *  2. kill -9 of one worker in the middle still yields a finished job with
 *     exactly the requested sample counts, agreeing with the local render
 *     (so no sample was lost or merged twice).
 *  3. A table of malformed frames, oversized lengths and bad HTTP requests
 *     each gets its error while a job in flight finishes.
 *  4. Tokens: every route but /healthz answers 401 without a valid token,
 *     403 to a read-only token on a mutating route; a worker with a wrong
 *     token is refused; a daemon without --auth makes its own tokens.
 *  5. Limits: a slowloris client is cut off while other requests are
 *     served; past the request-rate limit the daemon answers 429; uploads,
 *     jobs, worker and HTTP connections over their caps get their errors.
 *  6. TLS on the HTTP port: a client trusting the daemon's CA is served,
 *     one trusting another CA is refused, plain HTTP gets nothing.
 */
#include <errno.h>
#include <math.h>

#include "farm_util.h"
#include "ibpt/image.h"
#include "ibpt/protocol.h"
#include "ratio_ref.h"
#include "render_util.h"
#include "test_util.h"

#define SIZE 64

static char g_dir[256], g_daemon_bin[512], g_worker_bin[512];
static char g_admin[128], g_reader[128], g_worker_token[128];
static daemon_proc_t g_d;
static pid_t g_w[2];

static char *job_submit(const char *query) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  char *id = farm_submit(g_d.http, scene.data, scene.len, query);
  free(scene.data);
  ASSERT(id != NULL);
  return id;
}

/* A job of `spp` per pass at SIZE x SIZE. */
static char *job_submit_spp(int spp, int seed, const char *name) {
  char q[128];
  snprintf(q, sizeof(q), "spp=%d&seed=%d&width=%d&height=%d&name=%s", spp, seed, SIZE, SIZE, name);
  return job_submit(q);
}

static cJSON *job_get(const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  return farm_get_json(g_d.http, path);
}

/* Waits for a job to end; returns its final JSON. */
static cJSON *job_wait(const char *id, double timeout) {
  double t0 = farm_now();
  for (;;) {
    cJSON *j = job_get(id);
    ASSERT(j != NULL);
    const char *st = farm_str(j, "state");
    if (!strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "cancelled")) return j;
    cJSON_Delete(j);
    ASSERT(farm_now() - t0 < timeout);
    usleep(100000);
  }
}

/* The job's EXR, fetched over HTTP and read back. */
static float *job_image(const char *id, int *spp_pt, int *spp_lt) {
  char url[256], path[512];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", g_d.http, id);
  farm_buf_t b;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
  snprintf(path, sizeof(path), "%s/job-%s.exr", g_dir, id);
  FILE *f = fopen(path, "wb");
  fwrite(b.data, 1, b.len, f);
  fclose(f);
  free(b.data);
  int w, h;
  float *rgb;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &w, &h, &rgb, &diag), 0);
  ASSERT_EQ_INT(w, SIZE);
  ASSERT_EQ_INT(h, SIZE);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_pt", spp_pt, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_lt", spp_lt, NULL, 0, &diag), 0);
  return rgb;
}

/* The same samples rendered locally, in this process, with the farm's
 * default pt_boost (ibpt-render's; render_clean_image). */
static float *local_image(ibpt_device_t **devs, int ndev, uint32_t spp, uint32_t seed) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  float *rgb = render_clean_file(devs, ndev, path, SIZE, spp, seed);
  ASSERT(rgb != NULL);
  return rgb;
}

/* ... as ibpt-render --pt-boost 1 renders them (no PT multiplier map). */
static float *local_image_no_map(ibpt_device_t **devs, int ndev, uint32_t spp, uint32_t seed) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, SIZE, SIZE, &blob), 0);
  ibpt_render_result_t r;
  ASSERT_EQ_INT(render_blob_boost(devs, ndev, &blob, IBPT_TECHNIQUE_IBPT, spp, seed, 1, &r), 0);
  float *rgb = malloc(sizeof(float) * SIZE * SIZE * 3);
  ibpt_render_result_image(&r, rgb, NULL, NULL);
  ibpt_render_result_free(&r);
  free(blob.base);
  return rgb;
}

static void compare_images(const float *a, const float *b, const char *what) {
  ASSERT(tiles_agree(a, b, SIZE, 1e-4, what));
}

/* The job ends done with exactly `spp` of each pass, in its EXR too, and
 * its image equals a clean local render of the same sample indices. */
static void expect_clean(const char *id, int spp, uint32_t seed, ibpt_device_t **devs, int ndev, const char *what) {
  cJSON *j = job_wait(id, 300);
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT(farm_num(j, "spp_pt"), spp);
  ASSERT_EQ_INT(farm_num(j, "spp_lt"), spp);
  cJSON_Delete(j);
  int spt, slt;
  float *farm = job_image(id, &spt, &slt);
  ASSERT_EQ_INT(spt, spp);
  ASSERT_EQ_INT(slt, spp);
  float *local = local_image(devs, ndev, (uint32_t)spp, seed);
  compare_images(farm, local, what);
  free(farm);
  free(local);
}

/* One job of `spp` samples per pixel of each pass, watched while it runs:
 * both workers, their roles, partial progress seen (in saw[0..3]). */
static char *watch_job(int spp, int saw[4]) {
  char *id = job_submit_spp(spp, 7, "farm-test");
  int saw_roles[2] = {0, 0}, saw_both = 0, saw_progress = 0;
  double t0 = farm_now();
  /* A device keeps its role after its last assignment, so the roles are
   * read once more after the end: a warm cache can finish this job in
   * less than a second, between two polls. */
  for (int over = 0, last = 0; !last; last = over) {
    cJSON *w = farm_get_json(g_d.http, "/api/v1/workers");
    ASSERT(w != NULL);
    cJSON *arr = cJSON_GetObjectItemCaseSensitive(w, "workers");
    if (cJSON_GetArraySize(arr) == 2) saw_both = 1;
    cJSON *wk;
    cJSON_ArrayForEach(wk, arr) {
      cJSON *dv;
      cJSON_ArrayForEach(dv, cJSON_GetObjectItemCaseSensitive(wk, "devices")) {
        const char *role = farm_str(dv, "role");
        if (!strcmp(role, "pt")) saw_roles[0] = 1;
        if (!strcmp(role, "lt")) saw_roles[1] = 1;
      }
    }
    cJSON_Delete(w);
    cJSON *j = job_get(id);
    const char *st = farm_str(j, "state");
    double done = farm_num(j, "spp_pt") + farm_num(j, "spp_lt");
    if (!strcmp(st, "running") && done > 0 && done < 2 * spp) saw_progress = 1;
    over = !strcmp(st, "done") || !strcmp(st, "failed");
    cJSON_Delete(j);
    ASSERT(farm_now() - t0 < 300);
    if (!over) usleep(20000);
  }
  printf("status while running (%d spp): both workers %d, roles pt %d lt %d, partial progress %d\n", spp, saw_both,
         saw_roles[0], saw_roles[1], saw_progress);
  saw[0] = saw_both, saw[1] = saw_roles[0], saw[2] = saw_roles[1], saw[3] = saw_progress;
  return id;
}

static void test_render_and_status(ibpt_device_t **devs, int ndev) {
  /* Large enough that both devices change roles a few times (assignments
   * are at least DAEMON_ASSIGN_MIN_SECONDS of device time). A fast machine
   * can end it between two polls, before any partial progress is seen:
   * then it is followed by a job four times longer. */
  int spp = 48, saw[4];
  char *id;
  for (int tries = 0;; tries++, spp *= 4) {
    ASSERT(tries < 4);
    id = watch_job(spp, saw);
    if (saw[0] && saw[1] && saw[2] && saw[3]) break;
    printf("the job ended before both roles and its progress were seen; again with a job four times longer\n");
    cJSON_Delete(job_wait(id, 60));
    free(id);
  }
  ASSERT(saw[0] && saw[1] && saw[2] && saw[3]);
  expect_clean(id, spp, 7, devs, ndev, "two workers");
  /* Issue 11: the job carries ibpt-render's default pt_boost to every
   * worker, whose PT and LT passes both use the map: the farm's image is
   * ibpt-render's with the default --pt-boost (expect_clean). The scene has pixels
   * where the map is K (its glass), and there the render without the map
   * differs, so that comparison fails when the farm leaves the map out. */
  cJSON *j = job_get(id);
  ASSERT_EQ_INT(farm_num(j, "pt_boost"), IBPT_PT_BOOST_DEFAULT);
  cJSON_Delete(j);
  int spt, slt;
  float *farm = job_image(id, &spt, &slt);
  char exr[512];
  snprintf(exr, sizeof(exr), "%s/job-%s.exr", g_dir, id);
  int boost = 0;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_exr_read_attr(exr, "ibpt.pt_boost", &boost, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(boost, IBPT_PT_BOOST_DEFAULT);
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, SIZE, SIZE, &blob), 0);
  uint8_t map[SIZE * SIZE];
  ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, IBPT_PT_BOOST_DEFAULT, map, &diag), 0);
  int boosted = 0;
  for (int i = 0; i < SIZE * SIZE; i++) boosted += map[i] == IBPT_PT_BOOST_DEFAULT;
  free(blob.base);
  printf("PT map: %d of %d pixels at K = %u\n", boosted, SIZE * SIZE, IBPT_PT_BOOST_DEFAULT);
  ASSERT(boosted > 0);
  float *plain = local_image_no_map(devs, ndev, (uint32_t)spp, 7);
  ASSERT(!tiles_agree(farm, plain, SIZE, 1e-4, "two workers against a render without the PT map (must differ)"));
  free(plain);
  free(farm);
  free(id);
  /* pt_boost=1 turns the map off: the job equals ibpt-render --pt-boost 1. */
  id = job_submit("spp=8&seed=9&width=64&height=64&pt_boost=1&name=no-boost");
  j = job_wait(id, 120);
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT(farm_num(j, "pt_boost"), 1);
  cJSON_Delete(j);
  farm = job_image(id, &spt, &slt);
  float *local = local_image_no_map(devs, ndev, 8, 9);
  compare_images(farm, local, "pt_boost=1");
  free(farm);
  free(local);
  free(id);
}

/* cornell-caustic at SIZE x SIZE on `dev`, with the map of `boost` (the
 * caller frees blob->base). */
static void caustic_on_device(ibpt_device_t *dev, uint32_t boost, ibpt_buf_t *blob) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ASSERT_EQ_INT(load_blob(path, SIZE, SIZE, blob), 0);
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_device_set_scene(dev, blob->base, blob->len, &diag), 0);
  uint8_t map[SIZE * SIZE];
  ASSERT_EQ_INT(ibpt_pt_map_compute(blob->base, blob->len, boost, map, &diag), 0);
  ASSERT_EQ_INT(ibpt_device_set_pt_map(dev, map, boost, &diag), 0);
}

/* A clean render of PT samples [0, spp_pt) and LT samples [0, spp_lt)
 * with the MIS weights at 1:1, each pass normalised by its own count, and
 * the default PT multiplier map in both passes (a job's default). */
static float *local_split_image_k(ibpt_device_t *dev, uint32_t spp_pt, uint32_t spp_lt, uint32_t seed,
                                  uint32_t boost) {
  ibpt_buf_t blob;
  caustic_on_device(dev, boost, &blob);
  ibpt_diag_t diag = {{0}};
  const ibpt_scene_header_t *h = (const void *)blob.base;
  float *film = malloc(sizeof(float) * SIZE * SIZE * 4), *rgb = calloc(SIZE * SIZE * 3, sizeof(float));
  for (uint32_t t = 0; t < 2; t++) {
    ibpt_pass_params_t pp = {0};
    pp.seed = seed;
    pp.n_pt = pp.n_lt = 1.0f;
    pp.pt_boost = boost;
    pp.sample_begin = 0;
    pp.sample_count = t == 0 ? spp_pt : spp_lt;
    pp.width = pp.height = SIZE;
    pp.max_depth = h->max_depth;
    pp.rr_depth = h->rr_depth;
    uint64_t rays = 0;
    ASSERT_EQ_INT(ibpt_device_run_pass(dev, t, &pp, film, &rays, &diag), 0);
    for (size_t i = 0; i < (size_t)SIZE * SIZE; i++)
      for (int c = 0; c < 3; c++) rgb[3 * i + c] += film[4 * i + c] / (float)pp.sample_count;
  }
  free(film);
  free(blob.base);
  return rgb;
}

static float *local_split_image(ibpt_device_t *dev, uint32_t spp_pt, uint32_t spp_lt, uint32_t seed) {
  return local_split_image_k(dev, spp_pt, spp_lt, seed, IBPT_PT_BOOST_DEFAULT);
}

/* ratio=auto: the daemon chooses PT's share of device time by the same
 * sqrt(V c) rule as ibpt-render --ratio auto, from the results' spread
 * and timings. The costs are each one's own device times (the workers'
 * and the offline render's, which differ with the machine: the CI
 * failure), so each share is checked against the rule on an independent,
 * machine-free estimate of V and the costs it measured itself, within
 * RATIO_TOL_SE standard errors; the daemon's variances against that
 * estimate too, its share against the rule on its own figures exactly,
 * its targets as the split at those costs, the total 2 x spp, and the
 * image equals a clean render of the same sample indices (MIS at 1:1,
 * each pass by its own count). */
static void test_ratio_auto(ibpt_device_t **devs, int ndev, uint32_t boost) {
  const uint32_t spp = 64, seed = 11;
  char q[128];
  snprintf(q, sizeof(q), "spp=%u&seed=%u&width=%d&height=%d&ratio=auto&pt_boost=%u&name=auto", spp, seed, SIZE, SIZE,
           boost);
  char *id = job_submit(q);
  cJSON *j = job_wait(id, 300);
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  const cJSON *ra = cJSON_GetObjectItemCaseSensitive(j, "ratio_auto");
  if (!ra || !cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(ra, "chosen"))) {
    char *txt = cJSON_PrintUnformatted(j);
    fprintf(stderr, "ratio auto job: %s\n", txt);
    free(txt);
  }
  ASSERT(ra != NULL && cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(ra, "chosen")));
  double share = farm_num(ra, "share_pt");
  double fv[2] = {farm_num(ra, "variance_pt"), farm_num(ra, "variance_lt")};
  double fc[2] = {farm_num(ra, "cost_pt"), farm_num(ra, "cost_lt")};
  double fk[2] = {farm_num(ra, "results_pt"), farm_num(ra, "results_lt")};
  int npt = (int)farm_num(j, "spp_pt"), nlt = (int)farm_num(j, "spp_lt");
  printf("ratio auto, pt_boost %u, on the farm: PT share of device time %.3f (V %.4g : %.4g from %.0f : %.0f results, "
         "cost %.3g : %.3g s per pass), %d PT + %d LT spp\n",
         boost, share, fv[0], fv[1], fk[0], fk[1], fc[0], fc[1], npt, nlt);
  ASSERT_EQ_INT(npt + nlt, 2 * (int)spp);
  ASSERT_EQ_INT((int)farm_num(j, "spp_target_pt"), npt);
  ASSERT_EQ_INT((int)farm_num(j, "spp_target_lt"), nlt);
  for (int t = 0; t < 2; t++) ASSERT(fk[t] >= 4 && fv[t] > 0 && fc[t] > 0);
  /* The share is the rule on the daemon's own figures; the targets are
   * that share of time at its costs (or, where the rule's count is below
   * what was handed out before the choice, that count: at most the
   * pilot's assignments, a quarter of a pass's target or so). */
  ASSERT_NEAR(share, ratio_rule(fv[0], fv[1], fc[0], fc[1]), 1e-9);
  double f = (share / fc[0]) / (share / fc[0] + (1 - share) / fc[1]);
  int rule_pt = (int)llround(2.0 * spp * f);
  printf("ratio auto on the farm: the split at its costs is %d PT spp\n", rule_pt);
  ASSERT(npt == rule_pt || (rule_pt < npt && npt <= (int)spp / 2) || (rule_pt > npt && nlt <= (int)spp / 2));
  cJSON_Delete(j);
  int spt, slt;
  float *farm = job_image(id, &spt, &slt);
  ASSERT_EQ_INT(spt, npt);
  ASSERT_EQ_INT(slt, nlt);
  float *local = local_split_image_k(devs[0], (uint32_t)npt, (uint32_t)nlt, seed, boost);
  compare_images(farm, local, "ratio auto");
  free(farm);
  free(local);
  free(id);
  /* The variances against the independent estimate. */
  ratio_ref_t ref;
  ibpt_buf_t rblob;
  caustic_on_device(devs[0], boost, &rblob);
  ratio_reference(devs[0], &rblob, seed, boost, &ref);
  free(rblob.base);
  for (int t = 0; t < 2; t++) {
    double se = ref.rel_se[t] * sqrt(1.0 / (fk[t] - 1) + 1.0 / (RATIO_IND_CHUNKS - 1));
    double z = log(fv[t] / ref.v[t]) / se;
    printf("ratio auto: %s variance on the farm %.4g, independent %.4g (relative se %.3g of one from %.0f results), "
           "z = %.2f\n", t ? "LT" : "PT", fv[t], ref.v[t], se, fk[t], z);
    ASSERT(fabs(z) <= RATIO_TOL_SE);
  }
  double want = ratio_rule(ref.v[0], ref.v[1], fc[0], fc[1]);
  double se_f = ratio_share_se(&ref, want, fk[0], fk[1]);
  printf("ratio auto: the rule on the independent V and the farm's costs gives %.3f +- %.3f; the farm chose "
         "%.3f (z = %.2f)\n", want, se_f, share, (share - want) / se_f);
  ASSERT(fabs(share - want) <= RATIO_TOL_SE * se_f + 1e-9);
  /* The offline rule on the same scene, in this process: its share against
   * the rule on the independent V and its own costs (device seconds per
   * pass of its merged chunks), from its count of chunks. */
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, SIZE, SIZE, &blob), 0);
  ibpt_render_opts_t o = {0};
  ratio_progress_t rp = {{0, 0}, {0, 0}, {0, 0}};
  o.technique = IBPT_TECHNIQUE_IBPT;
  o.spp = spp;
  o.seed = seed;
  o.ratio_auto = 1;
  o.pt_boost = boost; /* as the job's */
  o.rr_depth_override = UINT32_MAX;
  o.on_progress = ratio_on_progress;
  o.user = &rp;
  ibpt_render_result_t r;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_render_local(devs, ndev, blob.base, blob.len, &o, &r, &diag), 0);
  ASSERT_EQ_INT((int)(r.spp_pt + r.spp_lt), 2 * (int)spp);
  printf("ratio auto offline, the farm's share %.3f\n", share);
  ratio_check_offline(&ref, &rp, r.share_pt, "ratio auto offline (ibpt-render's rule)");
  ibpt_render_result_free(&r);
  free(blob.base);
}

/* ratio=tiles: the daemon's tile rule (plan_ratio_auto with
 * IBPT_RATIO_RULE_TILES, checked against the rule in test_scheduler) runs
 * on real results: the per-tile terms computed in the pool reach the
 * job (the rule stays "tiles": a missing tile term falls back to the
 * image rule), the split is chosen, the job spends 2 x spp passes and its
 * image equals a clean render of the same sample indices. */
static void test_ratio_tiles(ibpt_device_t **devs) {
  const uint32_t spp = 64, seed = 12;
  char q[128];
  snprintf(q, sizeof(q), "spp=%u&seed=%u&width=%d&height=%d&ratio=tiles&name=tiles", spp, seed, SIZE, SIZE);
  char *id = job_submit(q);
  cJSON *j = job_wait(id, 300);
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  const cJSON *ra = cJSON_GetObjectItemCaseSensitive(j, "ratio_auto");
  ASSERT(ra != NULL && cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(ra, "chosen")));
  ASSERT(!strcmp(farm_str(ra, "rule"), "tiles"));
  double share = farm_num(ra, "share_pt");
  int npt = (int)farm_num(j, "spp_pt"), nlt = (int)farm_num(j, "spp_lt");
  printf("ratio tiles on the farm: PT share of device time %.3f (the image rule on its figures %.3f), %d PT + %d LT "
         "spp\n", share, ratio_rule(farm_num(ra, "variance_pt"), farm_num(ra, "variance_lt"), farm_num(ra, "cost_pt"),
                                   farm_num(ra, "cost_lt")), npt, nlt);
  ASSERT(share >= 0.1 && share <= 0.9);
  ASSERT_EQ_INT(npt + nlt, 2 * (int)spp);
  cJSON_Delete(j);
  int spt, slt;
  float *farm = job_image(id, &spt, &slt);
  ASSERT_EQ_INT(spt, npt);
  ASSERT_EQ_INT(slt, nlt);
  float *local = local_split_image(devs[0], (uint32_t)npt, (uint32_t)nlt, seed);
  compare_images(farm, local, "ratio tiles");
  free(farm);
  free(local);
  free(id);
}

/* ratio=auto across a crash of the daemon right after the split is
 * chosen, between the new targets' database row and their first
 * checkpoint (IBPT_FAULT_RATIO_AUTO: the daemon kills itself there): the
 * job comes back (not quarantined: no checkpoint holds the old targets),
 * ends with exactly the chosen counts, and its image equals a clean
 * render of the same sample indices (nothing merged twice). */
static void test_ratio_auto_restart(ibpt_device_t **devs, const char *data, const char *auth) {
  const uint32_t spp = 256, seed = 5;
  char log[300];
  snprintf(log, sizeof(log), "%s/daemon-ratio-auto.log", g_dir);
  char *args[] = {g_daemon_bin, "--http", g_d.http, "--workers", g_d.workers, "--data", (char *)data,
                  "--checkpoint", "0.5", "--auth", (char *)auth, NULL};
  daemon_proc_t d2;
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  setenv("IBPT_FAULT_RATIO_AUTO", "1", 1);
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d2), 0);
  unsetenv("IBPT_FAULT_RATIO_AUTO");
  g_d.pid = d2.pid;
  char q[128];
  snprintf(q, sizeof(q), "spp=%u&seed=%u&width=%d&height=%d&ratio=auto&name=auto-restart", spp, seed, SIZE, SIZE);
  char *id = job_submit(q);
  ASSERT_EQ_INT(farm_wait_exit(g_d.pid, 120), 128 + SIGKILL); /* at the choice */
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d2), 0);
  g_d.pid = d2.pid;
  cJSON *j = job_wait(id, 300);
  if (strcmp(farm_str(j, "state"), "done")) {
    char *txt = cJSON_PrintUnformatted(j);
    fprintf(stderr, "after the restart: %s\n", txt);
    free(txt);
  }
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  int npt = (int)farm_num(j, "spp_pt"), nlt = (int)farm_num(j, "spp_lt");
  ASSERT_EQ_INT(npt + nlt, 2 * (int)spp);
  ASSERT_EQ_INT((int)farm_num(j, "spp_target_pt"), npt);
  ASSERT_EQ_INT((int)farm_num(j, "spp_target_lt"), nlt);
  /* The chosen split, as the daemon logged it right before the kill (not
   * "not 1:1": the rule gives 1:1 counts where PT's cost over LT's is
   * V_pt / V_lt, 2.3 here, within the costs of real machines). */
  FILE *lf = fopen(log, "r");
  ASSERT(lf != NULL);
  char line[1024], want[64];
  unsigned lpt = 0, llt = 0;
  snprintf(want, sizeof(want), "job %s: ratio auto: PT gets", id);
  while (fgets(line, sizeof(line), lf)) {
    char *at = strstr(line, want), *tg = at ? strstr(at, "targets ") : NULL;
    if (tg) ASSERT_EQ_INT(sscanf(tg, "targets %u PT + %u LT spp", &lpt, &llt), 2);
  }
  fclose(lf);
  printf("ratio auto before the kill: targets %u PT + %u LT spp logged\n", lpt, llt);
  ASSERT_EQ_INT((int)lpt, npt);
  ASSERT_EQ_INT((int)llt, nlt);
  cJSON_Delete(j);
  int spt, slt;
  float *farm = job_image(id, &spt, &slt);
  float *local = local_split_image(devs[0], (uint32_t)npt, (uint32_t)nlt, seed);
  compare_images(farm, local, "ratio auto, daemon killed after the choice");
  printf("ratio auto across kill -9 of the daemon: %d PT + %d LT spp, as chosen\n", npt, nlt);
  free(farm);
  free(local);
  free(id);
}

/* A replacement for the killed worker 0 joins. */
static void start_replacement(void) {
  char log[300];
  snprintf(log, sizeof(log), "%s/worker0b.log", g_dir);
  g_w[0] = farm_start_worker(g_worker_bin, g_d.workers, "0", "w0b", log);
}

static void test_kill_worker(ibpt_device_t **devs, int ndev) {
  /* Worker 0 is killed once some samples are merged; the kill must land
   * mid-job (the job not done right after it): a job that a fast machine
   * ended first is followed by one four times longer. */
  int spp = 40;
  char *id = NULL;
  for (int tries = 0;; tries++, spp *= 4) {
    ASSERT(tries < 4);
    id = job_submit_spp(spp, 11, "kill-test");
    double t0 = farm_now();
    for (;;) {
      cJSON *j = job_get(id);
      double got = farm_num(j, "spp_pt") + farm_num(j, "spp_lt");
      cJSON_Delete(j);
      if (got >= 4) break;
      ASSERT(farm_now() - t0 < 120);
      usleep(20000);
    }
    farm_stop(g_w[0], SIGKILL);
    cJSON *j = job_get(id);
    int mid = j && strcmp(farm_str(j, "state"), "done");
    cJSON_Delete(j);
    if (mid) break;
    printf("job %s of %d spp was done when worker 0 was killed; again with a job four times longer\n", id, spp);
    cJSON_Delete(job_wait(id, 300));
    free(id);
    start_replacement();
  }
  printf("killed worker 0 (kill -9) in the middle of the job\n");
  expect_clean(id, spp, 11, devs, ndev, "after kill -9");
  free(id);
  start_replacement();
}

/* Sends raw bytes on the worker port; expects an ERROR frame whose message
 * contains `expect`, then the connection closed. */
static void bad_frame(const char *what, const void *bytes, size_t len, const char *expect) {
  int fd = farm_connect(g_d.workers);
  ASSERT(fd >= 0);
  ASSERT(send(fd, bytes, len, MSG_NOSIGNAL) == (ssize_t)len);
  static char buf[1 << 16];
  size_t n = farm_read_all(fd, buf, sizeof(buf));
  close(fd);
  ibpt_wire_limits_t lim;
  ibpt_wire_limits_default(&lim);
  ibpt_frame_t f;
  ibpt_diag_t diag = {{0}};
  long long used = ibpt_frame_parse(buf, n, &lim, &f, &diag);
  if (used <= 0 || f.type != IBPT_MSG_ERROR) fprintf(stderr, "%s: no ERROR frame back (%zu bytes)\n", what, n);
  ASSERT(used > 0 && f.type == IBPT_MSG_ERROR);
  char text[IBPT_WIRE_REASON_MAX];
  ASSERT_EQ_INT(ibpt_msg_text_decode(&f, text, &diag), 0);
  if (!strstr(text, expect)) fprintf(stderr, "%s: error \"%s\" lacks \"%s\"\n", what, text, expect);
  ASSERT_STR_CONTAINS(text, expect);
  printf("  frame %-34s -> ERROR \"%s\"\n", what, text);
}

static void put_le(unsigned char *p, uint64_t v, int n) {
  for (int i = 0; i < n; i++) p[i] = (unsigned char)(v >> (8 * i));
}

static void make_header(unsigned char h[24], uint32_t magic, uint16_t ver, uint16_t type,
                        uint32_t hlen, uint32_t reserved, uint64_t plen) {
  put_le(h, magic, 4);
  put_le(h + 4, ver, 2);
  put_le(h + 6, type, 2);
  put_le(h + 8, hlen, 4);
  put_le(h + 12, reserved, 4);
  put_le(h + 16, plen, 8);
}

static void bad_http(const char *what, const char *method, const char *path, const char *ctype,
                     const char *body, long expect_status, const char *expect) {
  char url[512];
  snprintf(url, sizeof(url), "http://%s%s", g_d.http, path);
  farm_buf_t b;
  long st = farm_http(method, url, ctype, body, body ? strlen(body) : 0, &b);
  if (st != expect_status || !b.data || !strstr(b.data, expect))
    fprintf(stderr, "%s: got %ld %s\n", what, st, b.data ? b.data : "");
  ASSERT_EQ_INT(st, expect_status);
  ASSERT(b.data != NULL);
  ASSERT_STR_CONTAINS(b.data, expect);
  printf("  http  %-34s -> %ld %s\n", what, st, b.data);
  free(b.data);
}

/* The malformed frames and requests, each with its error. */
static void bad_inputs(void) {
  unsigned char h[24 + 64];
  make_header(h, 0x12345678u, 1, IBPT_MSG_HELLO, 2, 0, 0);
  memcpy(h + 24, "{}", 2);
  bad_frame("bad magic", h, 26, "magic");
  make_header(h, IBPT_WIRE_MAGIC, 2, IBPT_MSG_HELLO, 2, 0, 0);
  bad_frame("version 2", h, 26, "version");
  make_header(h, IBPT_WIRE_MAGIC, 1, 99, 2, 0, 0);
  bad_frame("unknown type 99", h, 26, "type");
  make_header(h, IBPT_WIRE_MAGIC, 1, IBPT_MSG_HELLO, 0xffffffffu, 0, 0);
  bad_frame("header_len 4 GiB", h, 24, "header");
  make_header(h, IBPT_WIRE_MAGIC, 1, IBPT_MSG_SCENE, 2, 0, 1ull << 40);
  bad_frame("scene payload 1 TiB", h, 24, "payload");
  make_header(h, IBPT_WIRE_MAGIC, 1, IBPT_MSG_HELLO, 2, 0, 5);
  bad_frame("payload on a HELLO", h, 24, "payload");
  make_header(h, IBPT_WIRE_MAGIC, 1, IBPT_MSG_HELLO, 2, 7, 0);
  bad_frame("reserved field set", h, 24, "reserved");
  ibpt_buf_t fr;
  ASSERT_EQ_INT(ibpt_msg_cancel_encode(1, 1, &fr), 0);
  bad_frame("CANCEL before HELLO", fr.base, fr.len, "HELLO");
  free(fr.base);
  const char *notjson = "{not json";
  make_header(h, IBPT_WIRE_MAGIC, 1, IBPT_MSG_HELLO, (uint32_t)strlen(notjson), 0, 0);
  memcpy(h + 24, notjson, strlen(notjson));
  bad_frame("HELLO with broken JSON", h, 24 + strlen(notjson), "HELLO");
  const char *nodev = "{\"name\":\"x\",\"token\":\"\",\"protocol\":1,\"devices\":[],\"scenes\":[]}";
  make_header(h, IBPT_WIRE_MAGIC, 1, IBPT_MSG_HELLO, (uint32_t)strlen(nodev), 0, 0);
  char big[512];
  memcpy(big, h, 24);
  memcpy(big + 24, nodev, strlen(nodev));
  bad_frame("HELLO without devices", big, 24 + strlen(nodev), "devices");

  bad_http("unknown job", "GET", "/api/v1/jobs/999999", NULL, NULL, 404, "no such job");
  bad_http("job id not a number", "GET", "/api/v1/jobs/abc", NULL, NULL, 400, "not a job id");
  bad_http("unknown route", "GET", "/api/v2/things", NULL, NULL, 404, "no route");
  bad_http("wrong method", "DELETE", "/healthz", NULL, NULL, 405, "GET");
  bad_http("spp not a number", "POST", "/api/v1/jobs?spp=lots", "application/json", "{}", 400, "spp");
  bad_http("bad technique", "POST", "/api/v1/jobs?technique=bdpt", "application/json", "{}", 400, "technique");
  bad_http("bad ratio", "POST", "/api/v1/jobs?ratio=1-1", "application/json", "{}", 400, "ratio");
  bad_http("width without height", "POST", "/api/v1/jobs?width=64", "application/json", "{}", 400, "height");
  bad_http("empty body", "POST", "/api/v1/jobs", "application/json", "", 400, "body");
  bad_http("wrong content type", "POST", "/api/v1/jobs", "text/plain", "hello", 415, "Content-Type");
  bad_http("scene not JSON", "POST", "/api/v1/jobs", "application/json", "{oops", 400, "(root)");
  bad_http("scene missing keys", "POST", "/api/v1/jobs", "application/json",
           "{\"format\": \"ibpt-scene/1\"}", 400, "film");
  bad_http("bundle not an archive", "POST", "/api/v1/jobs", "application/x-tar", "not a tar", 400, "bundle");
  bad_http("cancel with GET", "GET", "/api/v1/jobs/1/cancel", NULL, NULL, 405, "POST");
  /* Raw garbage on the HTTP port: answered or closed, never a crash. */
  int fd = farm_connect(g_d.http);
  ASSERT(fd >= 0);
  const char *junk = "\x01\x02 NOT HTTP AT ALL\r\n\r\n";
  send(fd, junk, strlen(junk), MSG_NOSIGNAL);
  char buf[512];
  size_t n = farm_read_all(fd, buf, sizeof(buf) - 1);
  buf[n] = '\0';
  close(fd);
  printf("  http  raw garbage -> %zu bytes back (%.12s)\n", n, n ? buf : "closed");
  ASSERT(n == 0 || strncmp(buf, "HTTP/1.1 4", 10) == 0);
}

/* The bad inputs must all land while the job renders (it is still not
 * done after them): a job that a fast machine ended first is followed by
 * one four times longer. */
static void test_bad_input_while_running(void) {
  int spp = 32;
  char *id = NULL;
  for (int tries = 0;; tries++, spp *= 4) {
    ASSERT(tries < 5);
    id = job_submit_spp(spp, 3, "busy");
    printf("malformed input while job %s (%d spp) renders:\n", id, spp);
    bad_inputs();
    cJSON *j = job_get(id);
    ASSERT(j != NULL);
    int running = strcmp(farm_str(j, "state"), "done") != 0;
    cJSON_Delete(j);
    if (running) break;
    printf("job %s was done before the last bad input; again with a job four times longer\n", id);
    free(id);
  }
  cJSON *j = job_wait(id, 300);
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT(farm_num(j, "spp_pt"), spp);
  ASSERT_EQ_INT(farm_num(j, "spp_lt"), spp);
  cJSON_Delete(j);
  printf("the job in flight finished with %d + %d spp\n", spp, spp);
  cJSON *hz = farm_get_json(g_d.http, "/api/v1/workers");
  ASSERT(hz != NULL);
  cJSON_Delete(hz);
  free(id);
}

static void expect_status(const char *method, const char *path, const char *ctype, const char *body,
                          const char *token, long want) {
  char url[512];
  snprintf(url, sizeof(url), "http://%s%s", g_d.http, path);
  const char *saved = g_farm_token;
  g_farm_token = token;
  farm_buf_t b;
  long st = farm_http(method, url, ctype, body, body ? strlen(body) : 0, &b);
  g_farm_token = saved;
  if (st != want) fprintf(stderr, "%s %s with %s: %ld, wanted %ld (%s)\n", method, path,
                          token ? "a token" : "no token", st, want, b.data ? b.data : "");
  ASSERT_EQ_INT(st, want);
  /* Refusals say nothing about the farm. */
  if (want == 401 || want == 403) ASSERT(b.data && !strstr(b.data, "job ") && !strstr(b.data, "worker "));
  free(b.data);
}

static void test_auth(void) {
  const char *routes[][2] = {
      {"GET", "/api/v1/jobs"},          {"GET", "/api/v1/jobs/1"},          {"GET", "/api/v1/jobs/1/image.exr"},
      {"GET", "/api/v1/jobs/1/image.png"}, {"GET", "/api/v1/workers"},      {"GET", "/metrics"},
      {"POST", "/api/v1/jobs"},         {"POST", "/api/v1/jobs/1/cancel"}, {"GET", "/api/v1/nothing"},
  };
  for (size_t i = 0; i < sizeof(routes) / sizeof(routes[0]); i++) {
    expect_status(routes[i][0], routes[i][1], "application/json", "{}", NULL, 401);
    expect_status(routes[i][0], routes[i][1], "application/json", "{}", "not-a-token", 401);
    expect_status(routes[i][0], routes[i][1], "application/json", "{}", g_worker_token, 403);
  }
  expect_status("GET", "/healthz", NULL, NULL, NULL, 200);
  expect_status("GET", "/api/v1/jobs", NULL, NULL, g_reader, 200);
  expect_status("GET", "/metrics", NULL, NULL, g_reader, 200);
  expect_status("POST", "/api/v1/jobs", "application/json", "{}", g_reader, 403);
  expect_status("POST", "/api/v1/jobs/1/cancel", NULL, NULL, g_reader, 403);
  printf("tokens: 9 routes x (none, bad, worker token) -> 401/401/403; read token: GET 200, POST 403\n");
  /* A worker with a wrong token is refused. */
  ibpt_msg_hello_t *m = calloc(1, sizeof(*m));
  snprintf(m->name, sizeof(m->name), "intruder");
  snprintf(m->token, sizeof(m->token), "%s", g_reader);
  m->protocol = IBPT_WIRE_VERSION;
  m->num_devices = 1;
  snprintf(m->devices[0].name, sizeof(m->devices[0].name), "fake");
  snprintf(m->devices[0].vendor, sizeof(m->devices[0].vendor), "none");
  snprintf(m->devices[0].type, sizeof(m->devices[0].type), "cpu");
  ibpt_buf_t fr;
  ASSERT_EQ_INT(ibpt_msg_hello_encode(m, &fr), 0);
  bad_frame("HELLO with a read token", fr.base, fr.len, "authentication failed");
  free(fr.base);
  snprintf(m->token, sizeof(m->token), "0123");
  ASSERT_EQ_INT(ibpt_msg_hello_encode(m, &fr), 0);
  bad_frame("HELLO with a wrong token", fr.base, fr.len, "authentication failed");
  free(fr.base);
  free(m);
  /* A real worker with a wrong token exits with FARM_EXIT_REFUSED (3) and
   * the daemon's reason instead of retrying forever. */
  char wlog[1100];
  snprintf(wlog, sizeof(wlog), "%s/worker-refused.log", g_dir);
  setenv("IBPT_WORKER_TOKEN", "0123456789abcdef", 1);
  pid_t w = farm_start_worker(g_worker_bin, g_d.workers, "0", "refused", wlog);
  setenv("IBPT_WORKER_TOKEN", g_worker_token, 1);
  int st = 0, exited = 0;
  for (double t0 = farm_now(); !exited && farm_now() - t0 < 60;) {
    if (waitpid(w, &st, WNOHANG) == w)
      exited = 1;
    else
      usleep(50000);
  }
  if (!exited) farm_stop(w, SIGKILL);
  ASSERT(exited);
  ASSERT(WIFEXITED(st));
  ASSERT_EQ_INT(WEXITSTATUS(st), 3);
  farm_buf_t lb;
  ASSERT_EQ_INT(farm_read_file(wlog, &lb), 0);
  ASSERT_STR_CONTAINS(lb.data, "refused by the daemon: HELLO: authentication failed");
  free(lb.data);
  printf("a worker with a wrong token exits 3 with the daemon's reason\n");
}

/* Without --auth the daemon creates DATA/auth.json (hashes only) and
 * leaves an admin and a worker token in DATA. */
static void test_default_tokens(void) {
  char data[300], log[300], path[400];
  snprintf(data, sizeof(data), "%s/data-default", g_dir);
  snprintf(log, sizeof(log), "%s/daemon-default.log", g_dir);
  daemon_proc_t d2;
  ASSERT_EQ_INT(farm_start_daemon(g_daemon_bin, data, log, NULL, &d2), 0);
  char admin[300], worker[300];
  snprintf(path, sizeof(path), "%s/admin.token", data);
  ASSERT_EQ_INT(ibpt_token_read(path, admin, sizeof(admin)), 0);
  snprintf(path, sizeof(path), "%s/worker.token", data);
  ASSERT_EQ_INT(ibpt_token_read(path, worker, sizeof(worker)), 0);
  snprintf(path, sizeof(path), "%s/auth.json", data);
  farm_buf_t a;
  ASSERT_EQ_INT(farm_read_file(path, &a), 0);
  ASSERT(strstr(a.data, admin) == NULL && strstr(a.data, worker) == NULL);
  ASSERT_STR_CONTAINS(a.data, "sha256");
  free(a.data);
  daemon_proc_t saved = g_d;
  g_d = d2;
  expect_status("GET", "/api/v1/jobs", NULL, NULL, admin, 200);
  expect_status("GET", "/api/v1/jobs", NULL, NULL, NULL, 401);
  g_d = saved;
  ASSERT_EQ_INT(farm_stop(d2.pid, SIGTERM), 0);
  printf("a daemon without --auth made its own admin and worker tokens (only their hashes in auth.json)\n");
}

/* The slow connection's state: 1 while the daemon holds it open (one
 * more byte of its never-ending header sent), 0 once it is cut off (a
 * failed send, EOF, an error, or any response). */
static int slowloris_open(int fd, int drip) {
  if (drip && send(fd, "a", 1, MSG_NOSIGNAL) != 1) return 0;
  char c;
  ssize_t r = recv(fd, &c, 1, MSG_DONTWAIT);
  return r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK);
}

static void test_slowloris(void) {
  int fd = farm_connect(g_d.http);
  ASSERT(fd >= 0);
  const char *start = "GET /api/v1/jobs HTTP/1.1\r\nHost: x\r\nX-Slow: ";
  ASSERT(send(fd, start, strlen(start), MSG_NOSIGNAL) > 0);
  double t0 = farm_now(), closed_at = -1, dripped = t0;
  int served = 0;
  /* One more byte of the header each second; other requests back to back
   * meanwhile, each counted as served only if the slow connection was
   * still open after it came back (so it was not held until the cut-off,
   * on a machine of any speed: no bound on its seconds). */
  while (farm_now() - t0 < 30) {
    double now = farm_now();
    int drip = now - dripped >= 1.0;
    if (drip) dripped = now;
    if (!slowloris_open(fd, drip)) {
      closed_at = farm_now() - t0;
      break;
    }
    cJSON *j = farm_get_json(g_d.http, "/api/v1/jobs");
    ASSERT(j != NULL);
    cJSON_Delete(j);
    if (!slowloris_open(fd, 0)) {
      closed_at = farm_now() - t0;
      break;
    }
    served++;
    usleep(100000);
  }
  close(fd);
  printf("slowloris: cut off after %.1f s while %d other requests were served\n", closed_at, served);
  ASSERT(closed_at > 0 && closed_at < 25);
  ASSERT(served >= 3);
}

static void test_rate_limit(void) {
  char data[300], log[300];
  snprintf(data, sizeof(data), "%s/data-rate", g_dir);
  snprintf(log, sizeof(log), "%s/daemon-rate.log", g_dir);
  char auth[300];
  snprintf(auth, sizeof(auth), "%s/auth.json", g_dir);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data,
                  "--auth", auth, "--rate-limit", "20", NULL};
  daemon_proc_t d2;
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d2), 0);
  int ok = 0, limited = 0;
  char url[256];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs", d2.http);
  /* At least 100 quick requests, and more until one is limited: a slow
   * machine may send them slower than the limit at first. */
  int n = 0;
  for (; n < 100 || (limited == 0 && n < 5000); n++) {
    farm_buf_t b;
    long st = farm_http("GET", url, NULL, NULL, 0, &b);
    if (st == 200) ok++;
    if (st == 429) {
      limited++;
      ASSERT(b.data && strstr(b.data, "rate limit"));
    }
    free(b.data);
  }
  printf("rate limit 20/s: %d of %d quick requests served, %d answered 429\n", ok, n, limited);
  ASSERT(limited > 0 && ok >= 20 && ok + limited == n);
  sleep(1);
  farm_buf_t b;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
  free(b.data);
  ASSERT_EQ_INT(farm_stop(d2.pid, SIGTERM), 0);
}

static void test_caps(void) {
  char data[300], log[300], auth[300];
  snprintf(data, sizeof(data), "%s/data-caps", g_dir);
  snprintf(log, sizeof(log), "%s/daemon-caps.log", g_dir);
  snprintf(auth, sizeof(auth), "%s/auth.json", g_dir);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data, "--auth", auth,
                  "--max-upload", "4096", "--max-jobs", "2", "--max-workers", "1", "--max-connections", "4", NULL};
  daemon_proc_t d2;
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d2), 0);
  char url[256], path[1024];
  farm_buf_t b, scene;
  /* Upload over --max-upload: 413. */
  char *big = malloc(8192);
  memset(big, ' ', 8191);
  big[0] = '{';
  big[8190] = '}';
  big[8191] = '\0';
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs", d2.http);
  long st = farm_http("POST", url, "application/json", big, 8191, &b);
  free(big);
  free(b.data);
  ASSERT_EQ_INT(st, 413);
  /* Jobs over --max-jobs (nothing renders them: no worker yet): 503. */
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ASSERT(farm_read_file(path, &scene) == 0);
  ASSERT(scene.len < 4096);
  for (int i = 0; i < 3; i++) {
    st = farm_http("POST", url, "application/json", scene.data, scene.len, &b);
    if (i < 2) ASSERT_EQ_INT(st, 201);
    else {
      ASSERT_EQ_INT(st, 503);
      ASSERT_STR_CONTAINS(b.data, "max-jobs");
    }
    free(b.data);
  }
  free(scene.data);
  /* Workers over --max-workers: the second is refused. */
  char wlog[300];
  snprintf(wlog, sizeof(wlog), "%s/worker-caps.log", g_dir);
  pid_t w1 = farm_start_worker(g_worker_bin, d2.workers, "0", "caps", wlog);
  int nw = 0;
  for (double t0 = farm_now(); nw != 1 && farm_now() - t0 < 300; usleep(100000)) { /* a loaded machine */
    cJSON *w = NULL;
    snprintf(url, sizeof(url), "http://%s/api/v1/workers", d2.http);
    ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
    w = cJSON_Parse(b.data);
    free(b.data);
    nw = cJSON_GetArraySize(cJSON_GetObjectItemCaseSensitive(w, "workers"));
    cJSON_Delete(w);
  }
  ASSERT_EQ_INT(nw, 1);
  daemon_proc_t saved = g_d;
  g_d = d2;
  ibpt_buf_t fr;
  ASSERT_EQ_INT(ibpt_msg_cancel_encode(1, 1, &fr), 0);
  bad_frame("a second worker over the cap", fr.base, fr.len, "too many workers");
  free(fr.base);
  g_d = saved;
  ASSERT_EQ_INT(farm_stop(w1, SIGTERM), 0);
  /* HTTP connections over --max-connections: an idle one makes room (the
   * new one is answered, an idle one closed); requests being answered
   * (event streams) are never evicted, so beyond four of them a new
   * connection is closed at once. */
  int fds[4];
  for (int i = 0; i < 4; i++) ASSERT((fds[i] = farm_connect(d2.http)) >= 0);
  int extra = farm_connect(d2.http);
  ASSERT(extra >= 0);
  const char *req = "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n";
  send(extra, req, strlen(req), MSG_NOSIGNAL);
  char buf[256];
  size_t n = farm_read_all(extra, buf, sizeof(buf) - 1);
  buf[n] = '\0';
  close(extra);
  ASSERT_STR_CONTAINS(buf, " 200 ");
  int evicted = 0;
  for (int i = 0; i < 4; i++) {
    char c;
    evicted += recv(fds[i], &c, 1, MSG_DONTWAIT) == 0;
  }
  for (int i = 0; i < 4; i++) close(fds[i]);
  ASSERT(evicted <= 1);
  char sse_req[300];
  snprintf(sse_req, sizeof(sse_req), "GET /api/v1/events HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer %s\r\n\r\n",
           g_admin);
  for (int i = 0; i < 4; i++) { /* the idle ones just closed may still count: retried until answered */
    char head[512] = "";
    for (int k = 0; k < 100 && !strstr(head, " 200 "); k++) {
      if (k) close(fds[i]), usleep(100000);
      ASSERT((fds[i] = farm_connect(d2.http)) >= 0);
      send(fds[i], sse_req, strlen(sse_req), MSG_NOSIGNAL);
      ssize_t got = recv(fds[i], head, sizeof(head) - 1, 0);
      head[got > 0 ? got : 0] = '\0';
    }
    ASSERT_STR_CONTAINS(head, " 200 ");
  }
  extra = farm_connect(d2.http);
  ASSERT(extra >= 0);
  req = "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n";
  send(extra, req, strlen(req), MSG_NOSIGNAL);
  n = farm_read_all(extra, buf, sizeof(buf));
  close(extra);
  for (int i = 0; i < 4; i++) close(fds[i]);
  ASSERT_EQ_INT(n, 0);
  printf("caps: upload over --max-upload 413, a third job over --max-jobs 503, a second worker over "
         "--max-workers refused, a fifth HTTP connection over --max-connections served by evicting an idle "
         "one (%d seen closed), closed at once when all four are event streams\n", evicted);
  ASSERT_EQ_INT(farm_stop(d2.pid, SIGTERM), 0);
}

static void test_tls(void) {
  test_make_cert(g_dir, "good");
  test_make_cert(g_dir, "other");
  char data[300], log[300], auth[300], cert[300], key[300], good[300], other[300];
  snprintf(data, sizeof(data), "%s/data-tls", g_dir);
  snprintf(log, sizeof(log), "%s/daemon-tls.log", g_dir);
  snprintf(auth, sizeof(auth), "%s/auth.json", g_dir);
  snprintf(cert, sizeof(cert), "%s/good.crt", g_dir);
  snprintf(key, sizeof(key), "%s/good.key", g_dir);
  snprintf(good, sizeof(good), "%s/good.crt", g_dir);
  snprintf(other, sizeof(other), "%s/other.crt", g_dir);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data,
                  "--auth", auth, "--tls-cert", cert, "--tls-key", key, NULL};
  daemon_proc_t d2;
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d2), 0);
  char url[256];
  snprintf(url, sizeof(url), "https://%s/api/v1/jobs", d2.http);
  farm_buf_t b;
  g_farm_ca = good;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
  free(b.data);
  g_farm_ca = other;
  long st = farm_http("GET", url, NULL, NULL, 0, &b);
  free(b.data);
  ASSERT_EQ_INT(st, -1); /* the certificate does not verify: no HTTP status at all */
  g_farm_ca = NULL;
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs", d2.http);
  st = farm_http("GET", url, NULL, NULL, 0, &b);
  free(b.data);
  ASSERT(st != 200);
  printf("TLS: served with the right CA, refused with another CA, plain HTTP not served (%ld)\n", st);
  /* The worker port: a worker trusting the right CA joins and renders, one
   * trusting another CA is refused (it verifies the daemon). */
  char wlog[300], blog[300];
  snprintf(wlog, sizeof(wlog), "%s/worker-tls.log", g_dir);
  snprintf(blog, sizeof(blog), "%s/worker-tls-bad.log", g_dir);
  setenv("IBPT_TLS_CA", good, 1);
  pid_t wg = farm_start_worker(g_worker_bin, d2.workers, "0", "tls-good", wlog);
  setenv("IBPT_TLS_CA", other, 1);
  pid_t wb = farm_start_worker(g_worker_bin, d2.workers, "1", "tls-bad", blog);
  unsetenv("IBPT_TLS_CA");
  g_farm_ca = good;
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene;
  ASSERT(farm_read_file(path, &scene) == 0);
  snprintf(url, sizeof(url), "https://%s/api/v1/jobs?spp=4&width=32&height=32&name=tls", d2.http);
  ASSERT_EQ_INT(farm_http("POST", url, "application/json", scene.data, scene.len, &b), 201);
  free(scene.data);
  cJSON *j = cJSON_Parse(b.data);
  free(b.data);
  char jpath[128];
  snprintf(jpath, sizeof(jpath), "/api/v1/jobs/%s", farm_str(j, "id"));
  cJSON_Delete(j);
  daemon_proc_t saved = g_d;
  g_d = d2;
  double t0 = farm_now();
  int done = 0;
  while (!done && farm_now() - t0 < 300) { /* a loaded machine */
    snprintf(url, sizeof(url), "https://%s%s", d2.http, jpath);
    ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
    j = cJSON_Parse(b.data);
    free(b.data);
    done = !strcmp(farm_str(j, "state"), "done");
    cJSON_Delete(j);
    usleep(100000);
  }
  ASSERT(done);
  /* The other worker has tried by now (a loaded machine may still be
   * starting it when the job ends: waited for), so its absence from the
   * list is its refusal, not its lateness. */
  ASSERT(farm_wait_file_has(blog, "does not verify", 120));
  snprintf(url, sizeof(url), "https://%s/api/v1/workers", d2.http);
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
  ASSERT_STR_CONTAINS(b.data, "tls-good");
  ASSERT(strstr(b.data, "tls-bad") == NULL);
  free(b.data);
  g_d = saved;
  g_farm_ca = NULL;
  farm_stop(wb, SIGTERM);
  ASSERT_EQ_INT(farm_stop(wg, SIGTERM), 0);
  printf("TLS on the worker port: the worker with the right CA rendered the job, the other was refused\n");
  ASSERT_EQ_INT(farm_stop(d2.pid, SIGTERM), 0);
}

/* The worker's GET `url` (its --metrics listener, which asks for no
 * token); the body, which the caller frees. */
static char *worker_metrics(const char *url) {
  const char *saved = g_farm_token;
  farm_buf_t b;
  g_farm_token = NULL;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &b), 200);
  g_farm_token = saved;
  return b.data;
}

/* Issue 11's PT map on a worker of two devices: computed once for the
 * job (scene and K) and shared by both devices, which both render the job
 * (their PT and LT passes use the map); the image equals a clean local
 * render with the map (expect_clean), so the shared map is the one each
 * device computed before. Once the job ends the worker frees its scene
 * and map (the daemon's CANCEL with ended_scene: no open job uses the
 * scene; they stayed until the scene left the cache of 8 scenes): the
 * worker's metrics show none held. A second job of the same scene
 * (another seed) gets the scene again and computes no map: each device
 * still has the scene and map it uploaded (device memory holds one scene
 * per device; the host copies are what the cache of 8 held).
 * Both one-device workers leave first (SIGTERM, exit 0), so that the job
 * is this worker's alone. */
static void test_shared_map(ibpt_device_t **devs, int ndev) {
  ASSERT_EQ_INT(farm_stop(g_w[0], SIGTERM), 0);
  ASSERT_EQ_INT(farm_stop(g_w[1], SIGTERM), 0);
  char log[300], addr[128];
  snprintf(log, sizeof(log), "%s/worker-two.log", g_dir);
  char *args[] = {g_worker_bin, "--connect", g_d.workers, "--devices", "0,1", "--name", "two",
                  "--metrics", "127.0.0.1:0", NULL};
  pid_t w = farm_start_worker_argv(g_worker_bin, log, args);
  ASSERT_EQ_INT(farm_worker_metrics_addr(log, 60, addr), 0);
  char url[300];
  snprintf(url, sizeof(url), "http://%s/metrics", addr);
  double maps = -1, a0 = -1, a1 = -1;
  for (int k = 0; k < 2; k++) {
    int spp = 24, seed = 21 + k;
    char *id = job_submit_spp(spp, seed, "two-devices");
    expect_clean(id, spp, (uint32_t)seed, devs, ndev, "one worker of two devices (shared PT map)");
    free(id);
    char *m = worker_metrics(url);
    maps = farm_metric(m, "ibpt_worker_pt_maps_computed_total");
    a0 = farm_metric(m, "ibpt_worker_assignments_total{device=\"0\"}");
    a1 = farm_metric(m, "ibpt_worker_assignments_total{device=\"1\"}");
    free(m);
    printf("job %d on one worker of two devices: assignments %g + %g, PT maps computed %g\n", k + 1, a0, a1, maps);
    /* Both devices start on the job at once (two assignments each). */
    ASSERT(a0 >= 1 && a1 >= 1);
    ASSERT_EQ_INT((int)maps, 1);
    /* The job's scene and map released (the CANCEL reaches the worker
     * after the job shows done: waited for). */
    double scenes = -1, held = -1, released = -1;
    for (double t0 = farm_now(); scenes != 0 || held != 0 || released != k + 1; usleep(100000)) {
      if (farm_now() - t0 > 60) {
        fprintf(stderr, "after job %d: scenes cached %g, PT maps cached %g, scenes released %g\n", k + 1, scenes,
                held, released);
        ASSERT(0);
      }
      m = worker_metrics(url);
      scenes = farm_metric(m, "ibpt_worker_scenes_cached");
      held = farm_metric(m, "ibpt_worker_pt_maps_cached");
      released = farm_metric(m, "ibpt_worker_scenes_released_total");
      free(m);
    }
    printf("job %d ended: the worker holds no scene and no PT map (%g released)\n", k + 1, released);
  }
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  test_require_opencl();
  if (argc != 3) {
    fprintf(stderr, "usage: test_farm DAEMON WORKER\n");
    return 2;
  }
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[1]);
  snprintf(g_worker_bin, sizeof(g_worker_bin), "%s", argv[2]);
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-farm-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  curl_global_init(CURL_GLOBAL_ALL);
  char data[300], log[300], auth[300];
  snprintf(data, sizeof(data), "%s/data", g_dir);
  snprintf(log, sizeof(log), "%s/daemon.log", g_dir);
  snprintf(auth, sizeof(auth), "%s/auth.json", g_dir);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "admin", "admin", auth, g_admin), 0);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "reader", "read", auth, g_reader), 0);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "workers", "worker", auth, g_worker_token), 0);
  setenv("IBPT_WORKER_TOKEN", g_worker_token, 1);
  g_farm_token = g_admin;
  ASSERT_EQ_INT(farm_start_daemon(g_daemon_bin, data, log, auth, &g_d), 0);
  printf("daemon: http %s workers %s (logs in %s)\n", g_d.http, g_d.workers, g_dir);
  for (int i = 0; i < 2; i++) {
    char dev[4], name[8];
    snprintf(dev, sizeof(dev), "%d", i);
    snprintf(name, sizeof(name), "w%d", i);
    snprintf(log, sizeof(log), "%s/worker%d.log", g_dir, i);
    g_w[i] = farm_start_worker(g_worker_bin, g_d.workers, dev, name, log);
  }
  ibpt_device_t *devs[2];
  int ndev = open_test_devices(devs, 2);
  ASSERT(ndev >= 1);
  /* IBPT_TEST_ONLY=auto runs the ratio=auto checks alone (their runs on
   * a skewed or loaded machine), =ratio the first alone (at the default
   * map; with IBPT_FAULT_SLOW_PASS it is the skewed machine). */
  const char *only = getenv("IBPT_TEST_ONLY");
  /* =map: test_shared_map alone. */
  int map_only = only && !strcmp(only, "map");
  int all = !only || (strcmp(only, "auto") && strcmp(only, "ratio") && !map_only);
  if (all) test_render_and_status(devs, ndev);
  if (!map_only) test_ratio_auto(devs, ndev, IBPT_PT_BOOST_DEFAULT);
  /* The largest map multiplies a PT pass's cost, as a machine where PT
   * runs much slower than LT would (CI's, where the offline share stayed
   * at 1:1): the same checks hold. */
  if (!map_only && (!only || strcmp(only, "ratio"))) test_ratio_auto(devs, ndev, IBPT_PT_BOOST_MAX);
  if (!map_only && (!only || strcmp(only, "ratio"))) test_ratio_tiles(devs);
  if (all) {
    test_kill_worker(devs, ndev);
    test_bad_input_while_running();
    test_auth();
    test_default_tokens();
    test_slowloris();
    test_rate_limit();
    test_caps();
    test_tls();
  }
  if (!map_only && (!only || strcmp(only, "ratio"))) test_ratio_auto_restart(devs, data, auth);
  /* Everything leaves cleanly on SIGTERM (the workers in test_shared_map). */
  if (all || map_only) {
    /* IBPT_TEST_ONLY=map: the workers just started are welcomed first (a
     * SIGTERM before a worker's handler is set would kill it). */
    for (int i = 0; map_only && i < 2; i++) {
      cJSON *all_w;
      ASSERT(farm_worker_get(g_d.http, i ? "w1" : "w0", 120, &all_w) != NULL);
      cJSON_Delete(all_w);
    }
    test_shared_map(devs, ndev);
  } else {
    ASSERT_EQ_INT(farm_stop(g_w[0], SIGTERM), 0);
    ASSERT_EQ_INT(farm_stop(g_w[1], SIGTERM), 0);
  }
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  printf("workers and daemon exited with 0 on SIGTERM\n");
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
  curl_global_cleanup();
  /* Passed: the logs and data are not needed any more. */
  char rm[400];
  snprintf(rm, sizeof(rm), "rm -rf '%s'", g_dir);
  if (system(rm) != 0) fprintf(stderr, "could not remove %s\n", g_dir);
  printf("test_farm: all passed\n");
  return 0;
}
