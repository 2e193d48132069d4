/*
 * Animations on the farm (issue 12 item 2): a real daemon and two workers
 * (one PoCL device each) render cornell-caustic with a keyframed camera,
 * frames 1..4 (frames=1..4), while the daemon is killed (kill -9) and
 * restarted once mid-animation. Then:
 * - the animation (GET /api/v1/jobs/GROUP) lists its 4 frames, each done
 *   with exactly the requested PT and LT counts, progress 1;
 * - each frame's image (GET .../frames/N/image.exr) agrees tile by tile
 *   (1e-4 relative) with a clean local render of that frame (the scene
 *   compiled at that frame, the same seed and counts), and differs from
 *   the clean render of another frame by far more (the camera moved);
 * - `ibpt fetch GROUP --frames all -o dir/frame.####.exr` writes the four
 *   files, byte for byte the images of the frames' own routes;
 * - the group's lifecycle actions reach every frame: pause (every frame
 *   paused), resume, cancel (every frame cancelled), delete (204, then
 *   404, every frame's folder gone);
 * - bad frames/fps parameters are 400 naming the parameter;
 * - a database of schema 2 (before animations) is migrated: its jobs load
 *   as stills with their counts;
 * - ibpt-render --frames writes each frame, equal to its clean render.
 */
#include <math.h>

#include <sqlite3.h>

#include "farm_util.h"
#include "ibpt/image.h"
#include "render_util.h"
#include "test_util.h"

#define SIZE 64
#define SPP 32
#define SEED 7u

static farm_fixture_t g_f;
static char g_client_bin[512], g_render_bin[512], g_scene[300];

static void restart_daemon(void) { ASSERT_EQ_INT(farm_fixture_restart_daemon(&g_f), 0); }

/* cornell-caustic with its camera keyframed: frame 1 where the scene has
 * it, frame 4 moved 0.6 to the right and looking 0.2 higher. */
static void write_scene(void) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t b;
  ASSERT(farm_read_file(path, &b) == 0);
  cJSON *s = cJSON_Parse(b.data);
  free(b.data);
  ASSERT(s != NULL);
  cJSON_DeleteItemFromObject(s, "camera");
  const char *cam = "{\"type\": \"thinlens\", \"up\": [0, 1, 0], \"fov_y\": 40, \"aperture_radius\": 0.02,"
                    " \"focus_distance\": 3.35, \"keyframes\": ["
                    "{\"frame\": 1, \"origin\": [0, 1, 3.6], \"target\": [0, 0.9, 0]},"
                    "{\"frame\": 4, \"origin\": [0.6, 1, 3.6], \"target\": [0, 1.1, 0]}]}";
  cJSON_AddItemToObject(s, "camera", cJSON_Parse(cam));
  char *text = cJSON_Print(s);
  snprintf(g_scene, sizeof(g_scene), "%s/anim.json", g_f.dir);
  FILE *f = fopen(g_scene, "w");
  ASSERT(f != NULL);
  fputs(text, f);
  fclose(f);
  free(text);
  cJSON_Delete(s);
}

static long post_scene(const char *query, farm_buf_t *resp) {
  farm_buf_t scene;
  ASSERT(farm_read_file(g_scene, &scene) == 0);
  char url[600];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?%s", g_f.d.http, query);
  long st = farm_http("POST", url, "application/json", scene.data, scene.len, resp);
  free(scene.data);
  return st;
}

static char *submit_animation(const char *query) {
  farm_buf_t resp;
  long st = -1;
  for (double t0 = farm_now(); farm_now() - t0 < 60; usleep(100000)) {
    st = post_scene(query, &resp);
    if (st == 201) break;
    free(resp.data);
  }
  ASSERT_EQ_INT(st, 201);
  cJSON *j = cJSON_Parse(resp.data);
  free(resp.data);
  ASSERT(!strcmp(farm_str(j, "kind"), "animation"));
  char *id = strdup(farm_str(j, "id"));
  cJSON_Delete(j);
  return id;
}

static cJSON *get_retry(const char *path) {
  cJSON *s = NULL;
  for (double t0 = farm_now(); !s && farm_now() - t0 < 60; usleep(100000)) s = farm_get_json(g_f.d.http, path);
  ASSERT(s != NULL);
  return s;
}

static cJSON *group_get(const char *gid) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", gid);
  return get_retry(path);
}

static float *fetch_exr(const char *url_path, const char *file, int *spt, int *slt) {
  char url[400];
  snprintf(url, sizeof(url), "http://%s%s", g_f.d.http, url_path);
  ASSERT_EQ_INT(farm_fetch_file(url, file, 60), 200);
  int w, h;
  float *rgb;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_exr_read_rgb(file, "", &w, &h, &rgb, &diag), 0);
  ASSERT_EQ_INT(w, SIZE);
  ASSERT_EQ_INT(h, SIZE);
  ASSERT_EQ_INT(ibpt_exr_read_attr(file, "ibpt.spp_pt", spt, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(ibpt_exr_read_attr(file, "ibpt.spp_lt", slt, NULL, 0, &diag), 0);
  return rgb;
}

/* A clean local render of frame `frame` of the scene. */
static float *local_frame(int frame, int spp, ibpt_device_t **devs, int ndev) {
  ibpt_scene_frame_t fr = {frame, IBPT_FPS_DEFAULT};
  ibpt_buf_t blob;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_compile_frame(g_scene, &fr, SIZE, SIZE, &blob, NULL, 0, &diag), 0);
  float *clean = render_clean_image(devs, ndev, &blob, (uint32_t)spp, SEED);
  ASSERT(clean != NULL);
  free(blob.base);
  return clean;
}

/* Largest relative difference of an 8x8 tile sum between two images. */
static double worst_tile(const float *a, const float *b) {
  double worst = 0;
  for (int ty = 0; ty < SIZE / 8; ty++)
    for (int tx = 0; tx < SIZE / 8; tx++)
      for (int c = 0; c < 3; c++) {
        double sa = tile_sum(a, SIZE, tx, ty, c), sb = tile_sum(b, SIZE, tx, ty, c);
        worst = fmax(worst, fabs(sa - sb) / (fabs(sb) + 1e-6));
      }
  return worst;
}

static int read_whole(const char *path, farm_buf_t *b) { return farm_read_file(path, b); }

static char g_frame_job[32]; /* a frame's job, done (for the migration) */
static int g_frame_spp;     /* its samples per pixel of each pass */

/* Submits the animation of `spp` samples per pixel per frame and kills
 * the daemon (kill -9) once it is under way (some samples merged), then
 * restarts it on the same ports. Returns the group's id once it ended, or
 * NULL when it ended before the kill landed (a fast machine can end it
 * between two looks). */
static char *animation_with_kill(int spp) {
  char query[200];
  snprintf(query, sizeof(query), "frames=1..4&spp=%d&seed=%u&width=%d&height=%d&name=anim", spp, SEED, SIZE, SIZE);
  char *gid = submit_animation(query);
  printf("animation %s of %d spp per frame submitted\n", gid, spp);
  int killed = 0;
  for (double t0 = farm_now();; usleep(50000)) {
    ASSERT(farm_now() - t0 < 300);
    cJSON *g = group_get(gid);
    double progress = farm_num(g, "progress");
    const char *st = farm_str(g, "state");
    int over = !strcmp(st, "done") || !strcmp(st, "failed") || !strcmp(st, "cancelled");
    if (!killed && over) {
      printf("the animation ended before the kill; again with four times the samples\n");
      cJSON_Delete(g);
      free(gid);
      return NULL;
    }
    if (!killed && progress > 0.1) {
      printf("kill -9 of the daemon at %.0f%% of the animation, frames done %.0f\n", 100 * progress,
             farm_num(g, "frames_done"));
      cJSON_Delete(g);
      farm_stop(g_f.d.pid, SIGKILL);
      restart_daemon();
      killed = 1;
      continue;
    }
    cJSON_Delete(g);
    if (over) return gid;
  }
}

static void test_animation_over_two_workers(ibpt_device_t **devs, int ndev) {
  /* The kill must land mid-animation: an animation that ended first is
   * followed by one four times longer. */
  int spp = SPP;
  char *gid = NULL;
  for (int tries = 0; !(gid = animation_with_kill(spp)); tries++, spp *= 4) ASSERT(tries < 4);
  cJSON *g = group_get(gid);
  ASSERT(!strcmp(farm_str(g, "state"), "done"));
  ASSERT_EQ_INT(farm_num(g, "frames_total"), 4);
  ASSERT_EQ_INT(farm_num(g, "frames_done"), 4);
  ASSERT_NEAR(farm_num(g, "progress"), 1.0, 1e-12);
  ASSERT_EQ_INT(farm_num(g, "spp_pt"), 4 * spp);
  ASSERT_EQ_INT(farm_num(g, "spp_lt"), 4 * spp);
  const cJSON *frames = cJSON_GetObjectItemCaseSensitive(g, "frames");
  ASSERT_EQ_INT(cJSON_GetArraySize(frames), 4);
  float *farm[5] = {0}, *clean[5] = {0};
  char jobs[5][32];
  int k = 0;
  for (const cJSON *f = frames->child; f; f = f->next, k++) {
    int n = (int)farm_num(f, "frame");
    ASSERT_EQ_INT(n, k + 1); /* in frame order */
    ASSERT(!strcmp(farm_str(f, "state"), "done"));
    ASSERT_EQ_INT(farm_num(f, "spp_pt"), spp);
    ASSERT_EQ_INT(farm_num(f, "spp_lt"), spp);
    snprintf(jobs[n], sizeof(jobs[n]), "%s", farm_str(f, "job"));
    /* the frame's job knows its animation */
    char path[128];
    snprintf(path, sizeof(path), "/api/v1/jobs/%s", jobs[n]);
    cJSON *j = get_retry(path);
    ASSERT(!strcmp(farm_str(j, "group"), gid));
    ASSERT_EQ_INT(farm_num(j, "frame"), n);
    ASSERT(!strcmp(farm_str(j, "state"), "done"));
    ASSERT_EQ_INT(farm_num(j, "spp_pt"), spp);
    ASSERT_EQ_INT(farm_num(j, "spp_lt"), spp);
    cJSON_Delete(j);
    char url_path[128], file[400];
    snprintf(url_path, sizeof(url_path), "/api/v1/jobs/%s/frames/%d/image.exr", gid, n);
    snprintf(file, sizeof(file), "%s/farm-%d.exr", g_f.dir, n);
    int spt, slt;
    farm[n] = fetch_exr(url_path, file, &spt, &slt);
    ASSERT_EQ_INT(spt, spp);
    ASSERT_EQ_INT(slt, spp);
    int fa;
    ibpt_diag_t ad = {{0}};
    ASSERT_EQ_INT(ibpt_exr_read_attr(file, "ibpt.frame", &fa, NULL, 0, &ad), 0);
    ASSERT_EQ_INT(fa, n);
    clean[n] = local_frame(n, spp, devs, ndev);
    char what[64];
    snprintf(what, sizeof(what), "animation %s frame %d", gid, n);
    ASSERT(tiles_agree(farm[n], clean[n], SIZE, 1e-4, what));
  }
  cJSON_Delete(g);
  snprintf(g_frame_job, sizeof(g_frame_job), "%s", jobs[2]);
  g_frame_spp = spp;
  /* The frames differ as the camera moved: each farm frame is far from
   * the clean render of the other frames. */
  for (int a = 1; a <= 4; a++)
    for (int b = 1; b <= 4; b++) {
      if (a == b) continue;
      double w = worst_tile(farm[a], clean[b]);
      if (!(w > 0.05)) fprintf(stderr, "frame %d against the clean frame %d: worst tile %.3g\n", a, b, w);
      ASSERT(w > 0.05);
    }
  printf("every frame differs from the others' clean renders by more than 5%% in some tile\n");
  /* The client fetches them all, byte for byte the frames' images. */
  char out[400], url[128];
  snprintf(out, sizeof(out), "%s/fetched/frame.####.exr", g_f.dir);
  char fdir[300];
  snprintf(fdir, sizeof(fdir), "%s/fetched", g_f.dir);
  mkdir(fdir, 0755);
  snprintf(url, sizeof(url), "http://%s", g_f.d.http);
  pid_t pid = fork();
  if (pid == 0) {
    setenv("IBPT_TOKEN", g_f.token, 1);
    execl(g_client_bin, g_client_bin, "--daemon", url, "fetch", gid, "--frames", "all", "-o", out, (char *)NULL);
    _exit(127);
  }
  ASSERT_EQ_INT(farm_wait_exit(pid, 60), 0);
  for (int n = 1; n <= 4; n++) {
    char a[400], b[400];
    snprintf(a, sizeof(a), "%s/fetched/frame.%04d.exr", g_f.dir, n);
    snprintf(b, sizeof(b), "%s/farm-%d.exr", g_f.dir, n);
    farm_buf_t fa, fb;
    ASSERT(read_whole(a, &fa) == 0);
    ASSERT(read_whole(b, &fb) == 0);
    ASSERT_EQ_INT(fa.len, fb.len);
    ASSERT(memcmp(fa.data, fb.data, fa.len) == 0);
    free(fa.data);
    free(fb.data);
    unlink(a);
    unlink(b);
    free(farm[n]);
    free(clean[n]);
  }
  rmdir(fdir);
  printf("ibpt fetch --frames all wrote the 4 frames\n");
  free(gid);
}

/* A .glb with a glTF animation (model/gltf-binary), frames 1..2: each
 * frame its own scene (the camera moved: other hashes), both done. */
static void test_gltf_animation(void) {
  char path[1024], url[600];
  snprintf(path, sizeof(path), "%s/tests/fuzz/corpus/gltf/anim.glb", test_source_dir());
  farm_buf_t glb, resp;
  ASSERT(farm_read_file(path, &glb) == 0);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?frames=1..2&spp=2&width=16&height=12&name=glb", g_f.d.http);
  long st = farm_http("POST", url, "model/gltf-binary", glb.data, glb.len, &resp);
  free(glb.data);
  if (st != 201) fprintf(stderr, "%ld %s\n", st, resp.data ? resp.data : "");
  ASSERT_EQ_INT(st, 201);
  cJSON *g = cJSON_Parse(resp.data);
  free(resp.data);
  char gid[32];
  snprintf(gid, sizeof(gid), "%s", farm_str(g, "id"));
  cJSON_Delete(g);
  for (double t0 = farm_now();; usleep(100000)) {
    ASSERT(farm_now() - t0 < 300); /* a loaded machine */
    g = group_get(gid);
    int over = !strcmp(farm_str(g, "state"), "done");
    if (over) break;
    cJSON_Delete(g);
  }
  char hash[2][65];
  int k = 0;
  for (const cJSON *f = cJSON_GetObjectItemCaseSensitive(g, "frames")->child; f; f = f->next, k++) {
    ASSERT(k < 2);
    char jp[128];
    snprintf(jp, sizeof(jp), "/api/v1/jobs/%s", farm_str(f, "job"));
    cJSON *j = get_retry(jp);
    ASSERT_EQ_INT(farm_num(j, "spp_pt"), 2);
    snprintf(hash[k], sizeof(hash[k]), "%s", farm_str(j, "scene_hash"));
    cJSON_Delete(j);
  }
  ASSERT_EQ_INT(k, 2);
  ASSERT(strcmp(hash[0], hash[1]) != 0);
  cJSON_Delete(g);
  printf("a .glb animation: frames 1..2 done, two scenes\n");
}

static long group_post(const char *gid, const char *action, cJSON **out) {
  char url[300];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/%s", g_f.d.http, gid, action);
  farm_buf_t resp;
  long st = farm_http("POST", url, NULL, NULL, 0, &resp);
  *out = resp.data ? cJSON_Parse(resp.data) : NULL;
  free(resp.data);
  return st;
}

/* Every frame of the group in `state`. */
static void frames_in_state(const char *gid, const char *state) {
  cJSON *g = group_get(gid);
  const cJSON *frames = cJSON_GetObjectItemCaseSensitive(g, "frames");
  ASSERT_EQ_INT(cJSON_GetArraySize(frames), 3);
  for (const cJSON *f = frames->child; f; f = f->next) {
    if (strcmp(farm_str(f, "state"), state)) fprintf(stderr, "frame state %s, want %s\n", farm_str(f, "state"), state);
    ASSERT(!strcmp(farm_str(f, "state"), state));
  }
  ASSERT(!strcmp(farm_str(g, "state"), state));
  cJSON_Delete(g);
}

static void test_group_lifecycle(void) {
  char *gid = submit_animation("frames=1..3&spp=100000&width=16&height=16&name=long");
  cJSON *o;
  ASSERT_EQ_INT(group_post(gid, "pause", &o), 200);
  cJSON_Delete(o);
  frames_in_state(gid, "paused");
  ASSERT_EQ_INT(group_post(gid, "resume", &o), 200);
  cJSON_Delete(o);
  cJSON *g = group_get(gid);
  ASSERT(strcmp(farm_str(g, "state"), "paused") != 0);
  char jobs[3][32];
  int k = 0;
  for (const cJSON *f = cJSON_GetObjectItemCaseSensitive(g, "frames")->child; f; f = f->next, k++)
    snprintf(jobs[k], sizeof(jobs[k]), "%s", farm_str(f, "job"));
  cJSON_Delete(g);
  ASSERT_EQ_INT(group_post(gid, "cancel", &o), 200);
  cJSON_Delete(o);
  for (double t0 = farm_now();; usleep(100000)) { /* cancelled once each end is durable */
    ASSERT(farm_now() - t0 < 300); /* a loaded machine */
    g = group_get(gid);
    int over = !strcmp(farm_str(g, "state"), "cancelled");
    cJSON_Delete(g);
    if (over) break;
  }
  frames_in_state(gid, "cancelled");
  char url[300];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", g_f.d.http, gid);
  farm_buf_t resp;
  ASSERT_EQ_INT(farm_http("DELETE", url, NULL, NULL, 0, &resp), 204);
  free(resp.data);
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &resp), 404);
  free(resp.data);
  for (int i = 0; i < 3; i++) {
    char path[600];
    snprintf(path, sizeof(path), "%s/jobs/%s", g_f.data, jobs[i]);
    ASSERT(farm_wait_gone(path, 60)); /* removed off the loop, after the 204 */
  }
  printf("group pause, resume, cancel and delete reached its 3 frames\n");
  free(gid);
}

static void test_bad_parameters(void) {
  static const struct {
    const char *query, *key;
  } bad[] = {{"frames=5..2", "frames"},    {"frames=1..1000", "frames"}, {"frames=a..b", "frames"},
             {"frames=1..", "frames"},     {"fps=24", "fps"},            {"frames=1..2&fps=0", "fps"},
             {"frames=1..2&fps=x", "fps"}, {"frames=1..2&fps=5000", "fps"}};
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    farm_buf_t resp;
    long st = post_scene(bad[i].query, &resp);
    if (st != 400 || !resp.data || !strstr(resp.data, bad[i].key))
      fprintf(stderr, "%s: %ld %s\n", bad[i].query, st, resp.data ? resp.data : "");
    ASSERT_EQ_INT(st, 400);
    ASSERT_STR_CONTAINS(resp.data, bad[i].key);
    free(resp.data);
  }
  printf("%zu bad frames/fps parameters: 400 naming them\n", sizeof(bad) / sizeof(bad[0]));
}

/* ibpt-render --frames 2..3 --out r.##.exr: each file its frame, equal to
 * a clean render of that frame (the same devices, seed and counts). */
static void test_render_frames(ibpt_device_t **devs, int ndev) {
  char out[400], spp[16], seed[16], size[16];
  snprintf(out, sizeof(out), "%s/r.##.exr", g_f.dir);
  snprintf(spp, sizeof(spp), "%d", SPP);
  snprintf(seed, sizeof(seed), "%u", SEED);
  snprintf(size, sizeof(size), "%d", SIZE);
  pid_t pid = fork();
  if (pid == 0) {
    setenv("POCL_DEVICES", "pthread pthread", 1);
    int null = open("/dev/null", O_WRONLY);
    dup2(null, 1);
    execl(g_render_bin, g_render_bin, g_scene, "--frames", "2..3", "--spp", spp, "--seed", seed, "--ratio", "1:1",
          /* its default --pt-boost is the farm's, which the clean render uses */
          "--width", size, "--height", size, "--quiet", "--out", out, (char *)NULL);
    _exit(127);
  }
  ASSERT_EQ_INT(farm_wait_exit(pid, 120), 0);
  for (int n = 2; n <= 3; n++) {
    char file[400], what[64];
    snprintf(file, sizeof(file), "%s/r.%02d.exr", g_f.dir, n);
    int w, h, spt, slt, fr;
    float *rgb;
    ibpt_diag_t diag = {{0}};
    ASSERT_EQ_INT(ibpt_exr_read_rgb(file, "", &w, &h, &rgb, &diag), 0);
    ASSERT_EQ_INT(w, SIZE);
    ASSERT_EQ_INT(h, SIZE);
    ASSERT_EQ_INT(ibpt_exr_read_attr(file, "ibpt.spp_pt", &spt, NULL, 0, &diag), 0);
    ASSERT_EQ_INT(ibpt_exr_read_attr(file, "ibpt.spp_lt", &slt, NULL, 0, &diag), 0);
    ASSERT_EQ_INT(ibpt_exr_read_attr(file, "ibpt.frame", &fr, NULL, 0, &diag), 0);
    ASSERT_EQ_INT(spt, SPP);
    ASSERT_EQ_INT(slt, SPP);
    ASSERT_EQ_INT(fr, n);
    float *clean = local_frame(n, SPP, devs, ndev);
    snprintf(what, sizeof(what), "ibpt-render --frames, frame %d", n);
    ASSERT(tiles_agree(rgb, clean, SIZE, 1e-4, what));
    float *other = local_frame(5 - n, SPP, devs, ndev);
    ASSERT(worst_tile(rgb, other) > 0.05);
    free(rgb);
    free(clean);
    free(other);
    unlink(file);
  }
}

/* The database made as schema 2 had it (no group_id, frame, pt_boost):
 * the daemon migrates it (2 -> 3 -> 4 -> 5 -> 6) and loads the jobs as stills with
 * their counts, rendered without the PT map (pt_boost 1, as every job
 * before schema 5 was). */
static void test_migration(void) {
  ASSERT_EQ_INT(farm_stop(g_f.d.pid, SIGTERM), 0);
  char db[400];
  snprintf(db, sizeof(db), "%s/ibpt.db", g_f.data);
  sqlite3 *sq;
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  ASSERT_EQ_INT(sqlite3_exec(sq, "ALTER TABLE jobs DROP COLUMN group_id; ALTER TABLE jobs DROP COLUMN frame;"
                                 " ALTER TABLE jobs DROP COLUMN pt_boost; PRAGMA user_version = 2;", NULL, NULL, NULL),
                SQLITE_OK);
  sqlite3_close(sq);
  restart_daemon();
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", g_frame_job);
  cJSON *j = get_retry(path);
  ASSERT(!strcmp(farm_str(j, "state"), "done"));
  ASSERT_EQ_INT(farm_num(j, "spp_pt"), g_frame_spp);
  ASSERT_EQ_INT(farm_num(j, "spp_lt"), g_frame_spp);
  ASSERT(cJSON_GetObjectItemCaseSensitive(j, "group") == NULL);
  ASSERT_EQ_INT(farm_num(j, "pt_boost"), 1);
  cJSON_Delete(j);
  ASSERT_EQ_INT(sqlite3_open(db, &sq), SQLITE_OK);
  sqlite3_stmt *st;
  ASSERT_EQ_INT(sqlite3_prepare_v2(sq, "PRAGMA user_version", -1, &st, NULL), SQLITE_OK);
  ASSERT_EQ_INT(sqlite3_step(st), SQLITE_ROW);
  ASSERT_EQ_INT(sqlite3_column_int(st, 0), 6); /* through 4 (tests/test_persist.c), 5 (pt_boost) to 6 (fps) */
  sqlite3_finalize(st);
  sqlite3_close(sq);
  printf("a schema-2 database migrated to 6: job %s loads as a still, done, %d+%d spp, pt_boost 1\n", g_frame_job, g_frame_spp, g_frame_spp);
}

int main(int argc, char **argv) {
  test_require_opencl();
  ASSERT(argc == 5);
  ASSERT_EQ_INT(farm_fixture_start(&g_f, "frames", argv[1], argv[2]), 0);
  snprintf(g_client_bin, sizeof(g_client_bin), "%s", argv[3]);
  snprintf(g_render_bin, sizeof(g_render_bin), "%s", argv[4]);
  write_scene();
  farm_fixture_start_workers(&g_f);
  ibpt_device_t *devs[2];
  int ndev = open_test_devices(devs, 2);
  ASSERT(ndev >= 1);
  test_bad_parameters();
  test_animation_over_two_workers(devs, ndev);
  test_group_lifecycle();
  test_gltf_animation();
  ASSERT_EQ_INT(farm_fixture_stop_workers(&g_f), 0);
  test_migration();
  ASSERT_EQ_INT(farm_fixture_stop_daemon(&g_f, SIGTERM), 0);
  test_render_frames(devs, ndev);
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
  ASSERT_EQ_INT(farm_fixture_stop(&g_f, 1), 0); /* this test's own folder removed */
  printf("test_frames: all passed\n");
  return 0;
}
