/*
 * Submissions are read in an isolated child (daemon/import.c); each test is
 * named after the failure class it covers:
 *  - truncated_binary_ply: every cut of a binary PLY is refused with a
 *    reason, in process (it segfaulted assimp's post-processing) and through
 *    the daemon (400);
 *  - polygon_quadratic: faces of 150,000 and 20,000 corners are refused
 *    (the latter by IBPT_MESH_POLYGON_MAX) instead of triangulating for up
 *    to ~40 s, and one of 1024 corners loads; through the daemon, 400;
 *  - material_flood: 40,000 "usemtl" lines load within the 3 s CPU limit
 *    (they took 33 s);
 *  - importer_crash: a crashing import is a 422 naming the crash, and the
 *    daemon goes on serving and renders another job with a worker;
 *  - cpu_limit, memory_cap, wall_timeout: a spinning, a hogging and a
 *    sleeping import get 422, 422 and 503 naming their limit; during the
 *    sleeping one the daemon answers and a second submission waits for the
 *    only import slot (--import-jobs 1) and then succeeds;
 *  - forged_blob: a bogus blob from the child is refused (422);
 *  - refused submissions leave no job folder; /metrics counts imports by
 *    outcome;
 *  - daemon_exit_ends_imports: SIGTERM ends a running import at once (the
 *    daemon exits 0 without waiting for its 300 s limit), and after
 *    kill -9 of the daemon its import child dies too;
 *  - sandbox: the child cannot open a socket, nor (with Landlock) files
 *    outside its job folder;
 *  - same_code_as_fuzzer: on every seed of fuzz_mesh the import child and
 *    the fuzzed function (mesh_input_load) agree on the outcome.
 * The crash, spin, hog, sleep, forge and probe behaviours come from the
 * child's test hook (IBPT_IMPORT_TEST=1 and a marker in the upload).
 * usage: test_import DAEMON WORKER
 */
#include <dirent.h>
#include <errno.h>
#include <pthread.h>
#include <sys/syscall.h>

#include "farm_util.h"
#include "ibpt/client.h"
#include "ibpt/scene.h"
#include "fuzz/mesh_input.h"
#include "test_util.h"

static char g_dir[256], g_daemon_bin[512], g_worker_bin[512];

/* Daemons and workers this test started, killed should an assertion
 * abort it (or an import crash it in process), so that none is left. */
static pid_t g_started[16];

static void started_add(pid_t pid) {
  for (int i = 0; i < 16; i++)
    if (g_started[i] == 0) {
      g_started[i] = pid;
      return;
    }
}

static void on_fatal(int sig) {
  for (int i = 0; i < 16; i++)
    if (g_started[i] > 0) kill(g_started[i], SIGKILL);
  signal(sig, SIG_DFL);
  raise(sig);
}

#define SCENE_HEAD                                                                                  \
  "{\"format\":\"ibpt-scene/1\",\"name\":\"%s\",\"film\":{\"width\":16,\"height\":16},"            \
  "\"camera\":{\"type\":\"thinlens\",\"origin\":[0.3,0.4,4],\"target\":[0.3,0.3,0],\"up\":[0,1,0]," \
  "\"fov_y\":40},\"materials\":{\"white\":{\"type\":\"diffuse\",\"reflectance\":[0.5,0.5,0.5]}},"
#define QUAD_LIGHT                                                                                  \
  "{\"type\":\"quad\",\"material\":\"white\",\"origin\":[-1,2,-1],\"edge_u\":[2,0,0],"               \
  "\"edge_v\":[0,0,2],\"emission\":[5,5,5]}"

static void write_file(const char *path, const void *data, size_t len) {
  FILE *f = fopen(path, "wb");
  ASSERT(f != NULL);
  ASSERT_EQ_INT(fwrite(data, 1, len, f), len);
  ASSERT_EQ_INT(fclose(f), 0);
}

/* A folder with scene.json (named `name`) holding the mesh `mesh_name`
 * (NULL: only a light) with the given bytes. */
static void make_scene_dir(const char *dir, const char *name, const char *mesh_name, const void *mesh,
                           size_t mesh_len) {
  ASSERT_EQ_INT(ibpt_mkdir_p(dir), 0);
  char path[700], json[2048];
  int n = snprintf(json, sizeof(json), SCENE_HEAD, name);
  if (mesh_name)
    n += snprintf(json + n, sizeof(json) - (size_t)n,
                  "\"shapes\":[{\"type\":\"mesh\",\"material\":\"white\",\"file\":\"%s\"}]}", mesh_name);
  else
    n += snprintf(json + n, sizeof(json) - (size_t)n, "\"shapes\":[" QUAD_LIGHT "]}");
  snprintf(path, sizeof(path), "%s/scene.json", dir);
  write_file(path, json, (size_t)n);
  if (mesh_name) {
    snprintf(path, sizeof(path), "%s/%s", dir, mesh_name);
    write_file(path, mesh, mesh_len);
  }
}

/* POSTs the scene of `dir` (a bundle when it has a mesh); returns the
 * status and the body in `resp`. */
static long submit_dir(const daemon_proc_t *d, const char *dir, const char *query, farm_buf_t *resp) {
  char scene[700], url[400];
  snprintf(scene, sizeof(scene), "%s/scene.json", dir);
  ibpt_bundle_t b;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_bundle_build(scene, 64u << 20, &b, &diag), 0);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?%s", d->http, query ? query : "spp=1");
  long st = farm_http("POST", url, b.content_type, b.body.base, b.body.len, resp);
  ibpt_bundle_free(&b);
  return st;
}

/* Submits and checks the status and that the error names `what`. */
static void expect_submit(const daemon_proc_t *d, const char *dir, long status, const char *what) {
  farm_buf_t r;
  long st = submit_dir(d, dir, NULL, &r);
  printf("  %s -> %ld %s\n", strrchr(dir, '/') + 1, st, r.data ? r.data : "");
  ASSERT_EQ_INT(st, status);
  if (what) ASSERT(r.data && strstr(r.data, what));
  free(r.data);
}

static void expect_hook(const daemon_proc_t *d, const char *hook, long status, const char *what) {
  char dir[400], name[64];
  snprintf(dir, sizeof(dir), "%s/hook-%s", g_dir, hook);
  snprintf(name, sizeof(name), "ibpt-import-test:%s", hook);
  make_scene_dir(dir, name, NULL, NULL, 0);
  expect_submit(d, dir, status, what);
}

static int healthz(const daemon_proc_t *d) {
  char url[200];
  snprintf(url, sizeof(url), "http://%s/healthz", d->http);
  farm_buf_t r;
  long st = farm_http("GET", url, NULL, NULL, 0, &r);
  free(r.data);
  return st == 200;
}

/* A binary little-endian PLY of a cube (8 vertices, 6 quads); returns its
 * length and the header's in *hdr_len. */
static size_t cube_binary_ply(char *out, size_t *hdr_len) {
  static const char hdr[] =
      "ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\nproperty float y\n"
      "property float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n";
  size_t n = strlen(hdr);
  memcpy(out, hdr, n);
  *hdr_len = n;
  for (int i = 0; i < 8; i++) {
    float v[3] = {(float)(i & 1), (float)((i >> 1) & 1), (float)((i >> 2) & 1)};
    memcpy(out + n, v, sizeof(v));
    n += sizeof(v);
  }
  static const int32_t faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                                      {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (int f = 0; f < 6; f++) {
    out[n++] = 4;
    memcpy(out + n, faces[f], sizeof(faces[f]));
    n += sizeof(faces[f]);
  }
  return n;
}

static void test_truncated_binary_ply(const daemon_proc_t *d) {
  char ply[512], why[IBPT_WHY_MAX];
  size_t hdr, full = cube_binary_ply(ply, &hdr);
  ibpt_scene_desc_t desc;
  ASSERT_EQ_INT(mesh_input_load((const uint8_t *)ply, full, &desc, why), 0);
  ASSERT_EQ_INT(desc.num_triangles, 12);
  ibpt_scene_desc_free(&desc);
  /* Every cut after the header: a reason, no crash. */
  for (size_t cut = hdr; cut < full; cut++) {
    int err = mesh_input_load((const uint8_t *)ply, cut, &desc, why);
    ibpt_scene_desc_free(&desc);
    if (err == 0) fprintf(stderr, "cut at %zu of %zu accepted\n", cut, full);
    ASSERT(err != 0);
    ASSERT(why[0] != '\0');
  }
  printf("truncated_binary_ply: %zu cuts refused in process\n", full - hdr);
  char dir[400];
  snprintf(dir, sizeof(dir), "%s/truncated-ply", g_dir);
  make_scene_dir(dir, "truncated", "cube.ply", ply, hdr + 31); /* 179 bytes */
  expect_submit(d, dir, 400, "binary PLY is truncated");
}

/* An OBJ of one face with `corners` corners over three vertices. */
static char *polygon_obj(unsigned corners, size_t *len) {
  char *s = malloc(64 + (size_t)corners * 2);
  size_t n = (size_t)sprintf(s, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf");
  for (unsigned i = 0; i < corners; i++) n += (size_t)sprintf(s + n, " %u", i % 3 + 1);
  s[n++] = '\n';
  *len = n;
  return s;
}

static void test_polygon_quadratic(const daemon_proc_t *d) {
  char why[IBPT_WHY_MAX];
  ibpt_scene_desc_t desc;
  size_t len;
  char *ok = polygon_obj(IBPT_MESH_POLYGON_MAX, &len);
  ASSERT_EQ_INT(mesh_input_load((const uint8_t *)ok, len, &desc, why), 0);
  ASSERT(desc.num_triangles >= 1);
  ibpt_scene_desc_free(&desc);
  free(ok);
  /* The case, 150,000 corners (300 KB, ~40 s): refused. */
  char *huge = polygon_obj(150000, &len);
  ASSERT(mesh_input_load((const uint8_t *)huge, len, &desc, why) != 0);
  ibpt_scene_desc_free(&desc);
  free(huge);
  /* 20,000 corners pass assimp's own validation (32767) but not the cap. */
  char *big = polygon_obj(20000, &len);
  ASSERT_EQ_INT(mesh_input_load((const uint8_t *)big, len, &desc, why), IBPT_ESCENE);
  ASSERT(strstr(why, "IBPT_MESH_POLYGON_MAX"));
  ibpt_scene_desc_free(&desc);
  printf("polygon_quadratic: faces of 150000 and 20000 corners refused: %s\n", why);
  char dir[400];
  snprintf(dir, sizeof(dir), "%s/polygon", g_dir);
  make_scene_dir(dir, "polygon", "poly.obj", big, len);
  free(big);
  expect_submit(d, dir, 400, "IBPT_MESH_POLYGON_MAX");
}

static void test_material_flood(const daemon_proc_t *d) {
  unsigned n = 40000;
  char *s = malloc((size_t)n * 32 + 64);
  size_t len = (size_t)sprintf(s, "mtllib lib.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n");
  for (unsigned i = 0; i < n; i++) len += (size_t)sprintf(s + len, "usemtl m%u\nf 1 2 3\n", i);
  char why[IBPT_WHY_MAX];
  ibpt_scene_desc_t desc;
  ASSERT_EQ_INT(mesh_input_load((const uint8_t *)s, len, &desc, why), 0);
  ASSERT_EQ_INT(desc.num_triangles, n);
  ibpt_scene_desc_free(&desc);
  char dir[400];
  snprintf(dir, sizeof(dir), "%s/usemtl", g_dir);
  make_scene_dir(dir, "usemtl", "flood.obj", s, len);
  free(s);
  printf("material_flood: %zu bytes, %u usemtl lines\n", len, n);
  /* 201 within the daemon's 3 s CPU limit (without the fix: 33 s, 422). */
  expect_submit(d, dir, 201, NULL);
}

typedef struct {
  const daemon_proc_t *d;
  char dir[400];
  long status;
  farm_buf_t resp;
} async_submit_t;

static void *async_submit(void *arg) {
  async_submit_t *a = arg;
  a->status = submit_dir(a->d, a->dir, NULL, &a->resp);
  return NULL;
}

static void test_importer_crash(const daemon_proc_t *d) {
  expect_hook(d, "crash", 422, "importer crashed on this submission");
  ASSERT(healthz(d));
  char url[200];
  snprintf(url, sizeof(url), "http://%s/metrics", d->http);
  farm_buf_t m;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &m), 200);
  ASSERT(strstr(m.data, "ibpt_imports_total{outcome=\"crashed\"} 1\n"));
  ASSERT(strstr(m.data, "ibpt_imports_total{outcome=\"cpu_limit\"} 1\n"));
  free(m.data);
  /* Another job is imported and rendered by a worker. */
  char dir[400];
  snprintf(dir, sizeof(dir), "%s/after-crash", g_dir);
  make_scene_dir(dir, "after-crash", NULL, NULL, 0);
  farm_buf_t r;
  ASSERT_EQ_INT(submit_dir(d, dir, "spp=2&width=16&height=16", &r), 201);
  cJSON *j = cJSON_Parse(r.data);
  free(r.data);
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", farm_str(j, "id"));
  cJSON_Delete(j);
  char log[400];
  snprintf(log, sizeof(log), "%s/worker.log", g_dir);
  pid_t w = farm_start_worker(g_worker_bin, d->workers, "0", "w0", log);
  started_add(w);
  double t0 = farm_now();
  const char *state = "";
  cJSON *s = NULL;
  while (farm_now() - t0 < 300) {
    cJSON_Delete(s);
    s = farm_get_json(d->http, path);
    ASSERT(s != NULL);
    state = farm_str(s, "state");
    if (!strcmp(state, "done") || !strcmp(state, "failed")) break;
    usleep(200000);
  }
  printf("importer_crash: 422, then a job rendered: %s\n", state);
  ASSERT(!strcmp(state, "done"));
  cJSON_Delete(s);
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
}

/* A job's state once it is done or failed (300 s at most). */
static char *wait_job_state(const daemon_proc_t *d, const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  double t0 = farm_now();
  char *state = NULL;
  while (farm_now() - t0 < 300) {
    cJSON *s = farm_get_json(d->http, path);
    ASSERT(s != NULL);
    free(state);
    state = strdup(farm_str(s, "state"));
    cJSON_Delete(s);
    if (!strcmp(state, "done") || !strcmp(state, "failed")) break;
    usleep(200000);
  }
  return state;
}

/* glTF submissions through the import child: a .gltf bundled with its
 * .bin by the client, a .glb body as it is (model/gltf-binary), both
 * rendered by a worker, the same compiled scene from both; a broken .glb
 * is a 400 naming the part; a .gltf
 * whose buffer URI leaves its folder is refused by the client already. */
static void test_gltf_jobs(const daemon_proc_t *d) {
  char path[600], url[400];
  const char *src = test_source_dir();
  ibpt_bundle_t b;
  ibpt_diag_t diag = {{0}};
  snprintf(path, sizeof(path), "%s/tests/data/gltf/broken/uri-dotdot.gltf", src);
  ASSERT(ibpt_bundle_build(path, 64u << 20, &b, &diag) != 0);
  printf("gltf: client refuses %s\n", diag.msg);
  ASSERT(strstr(diag.msg, "buffers[0].uri") != NULL);
  snprintf(path, sizeof(path), "%s/tests/data/gltf/scene.gltf", src);
  ASSERT_EQ_INT(ibpt_bundle_build(path, 64u << 20, &b, &diag), 0);
  ASSERT_EQ_INT((int)b.num_meshes, 2); /* scene.gltf and scene.bin */
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?spp=2&width=32&height=24", d->http);
  farm_buf_t r1, r2, r3;
  long st = farm_http("POST", url, b.content_type, b.body.base, b.body.len, &r1);
  ibpt_bundle_free(&b);
  printf("gltf: .gltf bundle -> %ld %s\n", st, r1.data ? r1.data : "");
  ASSERT_EQ_INT(st, 201);
  farm_buf_t glb;
  snprintf(path, sizeof(path), "%s/tests/data/gltf/scene.glb", src);
  ASSERT_EQ_INT(farm_read_file(path, &glb), 0);
  st = farm_http("POST", url, "model/gltf-binary", glb.data, glb.len, &r2);
  printf("gltf: .glb body -> %ld %s\n", st, r2.data ? r2.data : "");
  ASSERT_EQ_INT(st, 201);
  st = farm_http("POST", url, "model/gltf-binary", glb.data, glb.len / 2, &r3);
  printf("gltf: truncated .glb body -> %ld %s\n", st, r3.data ? r3.data : "");
  ASSERT_EQ_INT(st, 400); /* a parse error of the submission, as for a broken scene JSON */
  ASSERT(r3.data && strstr(r3.data, "scene.glb: header"));
  free(r3.data);
  free(glb.data);
  char log[400];
  snprintf(log, sizeof(log), "%s/worker-gltf.log", g_dir);
  pid_t w = farm_start_worker(g_worker_bin, d->workers, "0", "wg", log);
  started_add(w);
  /* The exporter wrote the same scene both ways: the same blob. */
  cJSON *j1 = cJSON_Parse(r1.data), *j2 = cJSON_Parse(r2.data);
  ASSERT(j1 && j2 && !strcmp(farm_str(j1, "scene_hash"), farm_str(j2, "scene_hash")));
  cJSON_Delete(j1);
  cJSON_Delete(j2);
  farm_buf_t *rs[2] = {&r1, &r2};
  for (int i = 0; i < 2; i++) {
    cJSON *j = cJSON_Parse(rs[i]->data);
    ASSERT(j != NULL);
    char *state = wait_job_state(d, farm_str(j, "id"));
    printf("gltf: job %s %s\n", farm_str(j, "id"), state);
    ASSERT(!strcmp(state, "done"));
    free(state);
    cJSON_Delete(j);
    free(rs[i]->data);
  }
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
}

/* Starts a daemon on `data` with two more flags and their values; the
 * admin token it made is used from now on (the caller frees *token). */
static void start_daemon(const char *data, const char *f1, const char *v1, const char *f2, const char *v2,
                         daemon_proc_t *d, char **token) {
  char log[600];
  snprintf(log, sizeof(log), "%s.log", data);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", (char *)data,
                  (char *)f1, (char *)v1, (char *)f2, (char *)v2, NULL};
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, d), 0);
  started_add(d->pid);
  char tok[600];
  snprintf(tok, sizeof(tok), "%s/admin.token", data);
  farm_buf_t t;
  ASSERT_EQ_INT(farm_read_file(tok, &t), 0);
  t.data[strcspn(t.data, "\r\n")] = '\0';
  *token = t.data;
  g_farm_token = t.data;
}

/* Import children of daemons whose data folder is under g_dir. */
static int import_children(void) {
  DIR *dd = opendir("/proc");
  ASSERT(dd != NULL);
  struct dirent *e;
  int n = 0;
  while ((e = readdir(dd)) != NULL) {
    char path[300], buf[2048];
    if (e->d_name[0] < '1' || e->d_name[0] > '9') continue;
    snprintf(path, sizeof(path), "/proc/%s/cmdline", e->d_name);
    FILE *f = fopen(path, "rb");
    if (!f) continue;
    size_t len = fread(buf, 1, sizeof(buf) - 1, f);
    fclose(f);
    buf[len] = '\0';
    size_t a0 = strlen(buf);
    if (a0 + 1 < len && !strcmp(buf + a0 + 1, "import") && a0 + 8 < len && strstr(buf + a0 + 8, g_dir)) n++;
  }
  closedir(dd);
  return n;
}

static int wait_children(int want, double seconds) {
  double t0 = farm_now();
  int n;
  while ((n = import_children()) != want && farm_now() - t0 < seconds) usleep(100000);
  return n;
}

static void test_daemon_exit_ends_imports(void) {
  char data[400];
  snprintf(data, sizeof(data), "%s/data-c", g_dir);
  for (int sig = 0; sig < 2; sig++) {
    daemon_proc_t d;
    char *token;
    start_daemon(data, "--import-timeout", "300", "--import-cpu", "300", &d, &token);
    async_submit_t a = {&d, "", 0, {NULL, 0}};
    snprintf(a.dir, sizeof(a.dir), "%s/hook-sleep", g_dir);
    make_scene_dir(a.dir, "ibpt-import-test:sleep", NULL, NULL, 0);
    pthread_t th;
    ASSERT_EQ_INT(pthread_create(&th, NULL, async_submit, &a), 0);
    ASSERT_EQ_INT(wait_children(1, 60), 1);
    if (sig == 0) {
      /* SIGTERM: the import is ended, not waited for (300 s). */
      ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
    } else {
      /* kill -9: the child dies with its daemon. */
      kill(d.pid, SIGKILL);
      waitpid(d.pid, NULL, 0);
    }
    ASSERT_EQ_INT(wait_children(0, 30), 0);
    pthread_join(th, NULL);
    free(a.resp.data);
    free(token);
    printf("daemon_exit_ends_imports: after %s no import child is left\n", sig ? "kill -9" : "SIGTERM");
  }
}

static void test_wall_timeout(const char *data) {
  daemon_proc_t d;
  char *token;
  const char *saved = g_farm_token;
  start_daemon(data, "--import-timeout", "4", "--import-jobs", "1", &d, &token);
  async_submit_t sleeper = {&d, "", 0, {NULL, 0}}, normal = {&d, "", 0, {NULL, 0}};
  snprintf(sleeper.dir, sizeof(sleeper.dir), "%s/hook-sleep", g_dir);
  make_scene_dir(sleeper.dir, "ibpt-import-test:sleep", NULL, NULL, 0);
  snprintf(normal.dir, sizeof(normal.dir), "%s/queued", g_dir);
  make_scene_dir(normal.dir, "queued", NULL, NULL, 0);
  pthread_t a, b;
  ASSERT_EQ_INT(pthread_create(&a, NULL, async_submit, &sleeper), 0);
  usleep(500000);
  ASSERT_EQ_INT(pthread_create(&b, NULL, async_submit, &normal), 0);
  /* Both are pending: the daemon still answers. */
  usleep(500000);
  ASSERT(healthz(&d));
  cJSON *jobs = farm_get_json(d.http, "/api/v1/jobs");
  ASSERT(jobs != NULL);
  cJSON_Delete(jobs);
  pthread_join(a, NULL);
  pthread_join(b, NULL);
  printf("wall_timeout: sleeping import -> %ld %s; queued one -> %ld\n", sleeper.status,
         sleeper.resp.data ? sleeper.resp.data : "", normal.status);
  ASSERT_EQ_INT(sleeper.status, 503);
  ASSERT(strstr(sleeper.resp.data, "--import-timeout"));
  ASSERT_EQ_INT(normal.status, 201);
  free(sleeper.resp.data);
  free(normal.resp.data);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  g_farm_token = saved;
  free(token);
}

static int landlock_available(void) {
  return syscall(SYS_landlock_create_ruleset, NULL, 0, 1u /* LANDLOCK_CREATE_RULESET_VERSION */) >= 1;
}

static void test_sandbox(const daemon_proc_t *d) {
  expect_hook(d, "socket", 400, "socket Operation not permitted");
  if (landlock_available())
    expect_hook(d, "escape", 400, "write outside refused, read outside refused");
  else
    printf("sandbox: SKIPPED the file check: this kernel has no Landlock\n");
}

/* Runs the import child as the daemon does, on `dir`; returns its code
 * (0 with the triangle count in *tris) and the reason in `msg`. */
static int run_child(const char *dir, uint32_t *tris, char *msg, size_t cap) {
  int fds[2];
  ASSERT_EQ_INT(pipe(fds), 0);
  char parent[24]; /* the child's parent, as the daemon passes its own pid */
  snprintf(parent, sizeof(parent), "%ld", (long)getpid());
  pid_t pid = fork();
  if (pid == 0) {
    dup2(fds[1], 1);
    close(fds[0]);
    close(fds[1]);
    execl(g_daemon_bin, g_daemon_bin, "import", dir, "0", "0", "0", "4294967296", "30", "67108864", "16", "0", "0",
          "0", parent, (char *)NULL);
    _exit(127);
  }
  close(fds[1]);
  size_t size = 1 << 20, n = 0;
  char *buf = malloc(size);
  for (;;) {
    if (n == size) buf = realloc(buf, size *= 2);
    ssize_t r = read(fds[0], buf + n, size - n);
    if (r <= 0) break;
    n += (size_t)r;
  }
  close(fds[0]);
  int st;
  waitpid(pid, &st, 0);
  ASSERT(WIFEXITED(st) && WEXITSTATUS(st) == 0);
  struct {
    uint32_t magic;
    int32_t err;
    uint32_t msg_len, name_len;
    uint64_t blob_len;
  } h;
  ASSERT(n >= sizeof(h));
  memcpy(&h, buf, sizeof(h));
  ASSERT_EQ_INT(n, sizeof(h) + h.msg_len + h.name_len + h.blob_len);
  snprintf(msg, cap, "%.*s", (int)h.msg_len, buf + sizeof(h));
  *tris = 0;
  if (h.err == 0) {
    ibpt_diag_t diag;
    void *blob = malloc(h.blob_len);
    memcpy(blob, buf + sizeof(h) + h.msg_len + h.name_len, h.blob_len);
    ASSERT_EQ_INT(ibpt_scene_validate(blob, h.blob_len, &diag), 0);
    *tris = ((const ibpt_scene_header_t *)blob)->num_triangles;
    free(blob);
  }
  free(buf);
  return h.err;
}

static void test_same_code_as_fuzzer(void) {
  char corpus[600];
  snprintf(corpus, sizeof(corpus), "%s/tests/fuzz/corpus/mesh", test_source_dir());
  DIR *dd = opendir(corpus);
  ASSERT(dd != NULL);
  struct dirent *e;
  int files = 0, accepted = 0;
  while ((e = readdir(dd)) != NULL) {
    if (e->d_name[0] == '.') continue;
    char path[1200], dir[600], why[IBPT_WHY_MAX], msg[600];
    snprintf(path, sizeof(path), "%s/%s", corpus, e->d_name);
    farm_buf_t f;
    ASSERT_EQ_INT(farm_read_file(path, &f), 0);
    ibpt_scene_desc_t desc;
    int in_err = mesh_input_load((const uint8_t *)f.data, f.len, &desc, why);
    snprintf(dir, sizeof(dir), "%s/seed-%s", g_dir, e->d_name);
    const char *ext = mesh_input_hint((const uint8_t *)f.data, f.len);
    char mesh[32];
    snprintf(mesh, sizeof(mesh), "mesh.%s", ext);
    make_scene_dir(dir, "seed", mesh, f.data, f.len);
    uint32_t tris;
    int child_err = run_child(dir, &tris, msg, sizeof(msg));
    printf("  %-28s in process %d (%u triangles) / child %d (%u): %s\n", e->d_name, in_err,
           in_err ? 0 : desc.num_triangles, child_err, tris, child_err ? msg : "ok");
    ASSERT_EQ_INT(child_err, in_err);
    if (in_err) ASSERT(strstr(msg, why) != NULL);
    else ASSERT_EQ_INT(tris, desc.num_triangles);
    accepted += in_err == 0;
    files++;
    ibpt_scene_desc_free(&desc);
    free(f.data);
  }
  closedir(dd);
  printf("same_code_as_fuzzer: %d seeds agree (%d accepted)\n", files, accepted);
  ASSERT(files >= 8 && accepted >= 3 && accepted < files);
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  signal(SIGABRT, on_fatal);
  signal(SIGSEGV, on_fatal);
  if (argc != 3) {
    fprintf(stderr, "usage: test_import DAEMON WORKER\n");
    return 2;
  }
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[1]);
  snprintf(g_worker_bin, sizeof(g_worker_bin), "%s", argv[2]);
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-import-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  curl_global_init(CURL_GLOBAL_ALL);
  test_same_code_as_fuzzer();
  /* The hook is read by import children only; the daemon passes its
   * environment on. */
  setenv("IBPT_IMPORT_TEST", "1", 1);
  char data[400], data_b[400], log[400];
  snprintf(data, sizeof(data), "%s/data", g_dir);
  snprintf(data_b, sizeof(data_b), "%s/data-b", g_dir);
  snprintf(log, sizeof(log), "%s/daemon.log", g_dir);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data,
                  "--import-memory", "512", "--import-cpu", "3", "--import-timeout", "300", NULL};
  daemon_proc_t d;
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &d), 0);
  started_add(d.pid);
  printf("daemon: http %s (logs in %s)\n", d.http, g_dir);
  char tok[500];
  snprintf(tok, sizeof(tok), "%s/admin.token", data);
  farm_buf_t t;
  ASSERT_EQ_INT(farm_read_file(tok, &t), 0);
  t.data[strcspn(t.data, "\r\n")] = '\0';
  g_farm_token = t.data;
  snprintf(tok, sizeof(tok), "%s/worker.token", data);
  farm_buf_t wt;
  ASSERT_EQ_INT(farm_read_file(tok, &wt), 0);
  wt.data[strcspn(wt.data, "\r\n")] = '\0';
  setenv("IBPT_WORKER_TOKEN", wt.data, 1);
  free(wt.data);

  test_truncated_binary_ply(&d);
  test_polygon_quadratic(&d);
  test_material_flood(&d);
  test_sandbox(&d);
  printf("cpu_limit:\n");
  expect_hook(&d, "spin", 422, "CPU-time limit of 3 s");
  printf("memory_cap:\n");
  expect_hook(&d, "hog", 422, "memory cap of 512 MiB");
  printf("forged_blob:\n");
  expect_hook(&d, "forge", 422, "compiled scene is invalid");
  test_importer_crash(&d);
  /* Only the two accepted jobs keep a folder: refused ones leave nothing
   * (a folder refused after its import is removed off the loop, after the
   * reply: waited for). */
  char jobs[500];
  snprintf(jobs, sizeof(jobs), "%s/jobs", data);
  int folders = -1;
  for (double t0 = farm_now(); folders != 2 && farm_now() - t0 < 60; usleep(100000)) {
    DIR *jd = opendir(jobs);
    ASSERT(jd != NULL);
    folders = 0;
    for (struct dirent *e; (e = readdir(jd)) != NULL;) folders += e->d_name[0] != '.';
    closedir(jd);
  }
  printf("refused submissions leave no folder: %d job folders\n", folders);
  ASSERT_EQ_INT(folders, 2);
  test_gltf_jobs(&d);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  test_wall_timeout(data_b);
  test_daemon_exit_ends_imports();
  free(t.data);
  curl_global_cleanup();
  char rm[400];
  snprintf(rm, sizeof(rm), "rm -rf '%s'", g_dir);
  if (system(rm) != 0) fprintf(stderr, "could not remove %s\n", g_dir);
  printf("test_import: all passed\n");
  return 0;
}
