/*
 * Tests of the client (client/): argument and query-string helpers, scene
 * bundles read back with libarchive, path refusals, the tables and
 * progress lines made from canned JSON, and the HTTP wrapper and the
 * commands against a small HTTP responder on 127.0.0.1 (a thread with
 * plain sockets, a port chosen at run time, canned replies).
 */
#include <archive.h>
#include <archive_entry.h>
#include <arpa/inet.h>
#include <cjson/cJSON.h>
#include <errno.h>
#include <netinet/in.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ibpt/client.h"
#include "internal.h"
#include "test_util.h"


#define ASSERT_STR_LACKS(hay, needle)                                                  \
  do {                                                                                 \
    const char *h_ = (hay), *n_ = (needle);                                            \
    if (strstr(h_, n_) != NULL) {                                                      \
      fprintf(stderr, "%s:%d: \"%s\" contains \"%s\"\n", __FILE__, __LINE__, h_, n_); \
      abort();                                                                         \
    }                                                                                  \
  } while (0)

static char g_dir[256]; /* a fresh temporary folder */

static void write_file(const char *rel, const char *text, size_t len) {
  char path[512];
  snprintf(path, sizeof(path), "%s/%s", g_dir, rel);
  FILE *f = fopen(path, "wb");
  ASSERT(f != NULL);
  ASSERT_EQ_INT(fwrite(text, 1, len, f), len);
  ASSERT_EQ_INT(fclose(f), 0);
}

/* Reads a whole file (test data, small) into a malloc'ed string. */
static char *slurp(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  ASSERT(f != NULL);
  ASSERT_EQ_INT(fseek(f, 0, SEEK_END), 0);
  long n = ftell(f);
  ASSERT(n >= 0);
  rewind(f);
  char *b = malloc((size_t)n + 1);
  ASSERT(b != NULL);
  ASSERT_EQ_INT(fread(b, 1, (size_t)n, f), n);
  b[n] = '\0';
  fclose(f);
  *len = (size_t)n;
  return b;
}

static char *test_data(const char *name, size_t *len) {
  char path[512];
  snprintf(path, sizeof(path), "%s/tests/data/%s", test_source_dir(), name);
  return slurp(path, len);
}

/* ---- arguments and query strings ------------------------------------- */

static void test_args(void) {
  uint32_t u = 7;
  ASSERT_EQ_INT(ibpt_args_u32("64", 1, 100, &u), 0);
  ASSERT_EQ_INT(u, 64);
  static const char *const bad_u[] = {"", "-1", "+3", " 4", "4 ", "4x", "0x10", "101", "0",
                                      "99999999999999999999"};
  for (size_t i = 0; i < sizeof(bad_u) / sizeof(bad_u[0]); i++) {
    u = 7;
    ASSERT_EQ_INT(ibpt_args_u32(bad_u[i], 1, 100, &u), IBPT_EINVAL);
    ASSERT_EQ_INT(u, 7);
  }
  ASSERT_EQ_INT(ibpt_args_u32("4294967295", 0, UINT32_MAX, &u), 0);
  ASSERT_EQ_INT(u, UINT32_MAX);
  ASSERT_EQ_INT(ibpt_args_u32("4294967296", 0, UINT32_MAX, &u), IBPT_EINVAL);

  int32_t i = 0;
  ASSERT_EQ_INT(ibpt_args_i32("-5", INT32_MIN, INT32_MAX, &i), 0);
  ASSERT_EQ_INT(i, -5);
  ASSERT_EQ_INT(ibpt_args_i32("+5", INT32_MIN, INT32_MAX, &i), 0);
  ASSERT_EQ_INT(i, 5);
  ASSERT_EQ_INT(ibpt_args_i32("-2147483649", INT32_MIN, INT32_MAX, &i), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_args_i32("-", INT32_MIN, INT32_MAX, &i), IBPT_EINVAL);

  double d = 0;
  ASSERT_EQ_INT(ibpt_args_double("2.5", 0, 10, &d), 0);
  ASSERT_NEAR(d, 2.5, 0);
  ASSERT_EQ_INT(ibpt_args_double("-1.5", -64, 64, &d), 0);
  ASSERT_NEAR(d, -1.5, 0);
  static const char *const bad_d[] = {"", "nan", "inf", "1e999", "11", "2.5s", " 1"};
  for (size_t k = 0; k < sizeof(bad_d) / sizeof(bad_d[0]); k++)
    ASSERT_EQ_INT(ibpt_args_double(bad_d[k], 0, 10, &d), IBPT_EINVAL);

  uint32_t a = 0, b = 0;
  ASSERT_EQ_INT(ibpt_args_ratio("1:3", &a, &b), 0);
  ASSERT_EQ_INT(a, 1);
  ASSERT_EQ_INT(b, 3);
  ASSERT_EQ_INT(ibpt_args_ratio("1000:1", &a, &b), 0);
  static const char *const bad_r[] = {"1", ":1", "1:", "0:1", "1:0", "1:2:3", "-1:2", "1:2x",
                                      "1001:1", "12345678901234567:1"};
  for (size_t k = 0; k < sizeof(bad_r) / sizeof(bad_r[0]); k++)
    ASSERT_EQ_INT(ibpt_args_ratio(bad_r[k], &a, &b), IBPT_EINVAL);

  char *argv[] = {"x", "--spp", "8", "--spp=9", "--sppx", "--spp"};
  int argc = 6, k = 1;
  const char *v = NULL;
  ASSERT_EQ_INT(ibpt_args_value(argc, argv, &k, "--spp", &v), 1);
  ASSERT_STR_EQ(v, "8");
  ASSERT_EQ_INT(k, 2);
  k = 3;
  ASSERT_EQ_INT(ibpt_args_value(argc, argv, &k, "--spp", &v), 1);
  ASSERT_STR_EQ(v, "9");
  ASSERT_EQ_INT(k, 3);
  k = 4;
  ASSERT_EQ_INT(ibpt_args_value(argc, argv, &k, "--spp", &v), 0);
  k = 5;
  ASSERT_EQ_INT(ibpt_args_value(argc, argv, &k, "--spp", &v), IBPT_EINVAL);
}

static void test_query(void) {
  char buf[64] = "";
  ASSERT_EQ_INT(ibpt_url_escape("a b&c=d/e+f:g~h_i.j-k%\xc3\xa9", buf, sizeof(buf)), 0);
  ASSERT_STR_EQ(buf, "a%20b%26c%3Dd%2Fe%2Bf:g~h_i.j-k%25%C3%A9");
  char small[5] = "";
  ASSERT_EQ_INT(ibpt_url_escape("ab cd", small, sizeof(small)), IBPT_ETOOBIG);
  ASSERT_STR_EQ(small, "ab"); /* "%20" did not fit after "ab" */

  ibpt_query_t q;
  ibpt_query_init(&q);
  ASSERT_STR_EQ(q.s, "");
  ASSERT_EQ_INT(ibpt_query_add_u32(&q, "spp", 64), 0);
  ASSERT_EQ_INT(ibpt_query_add(&q, "ratio", "1:3"), 0);
  ASSERT_EQ_INT(ibpt_query_add_i32(&q, "priority", -2), 0);
  ASSERT_EQ_INT(ibpt_query_add_double(&q, "time", 0.1), 0);
  ASSERT_EQ_INT(ibpt_query_add_double(&q, "exposure", 1.0 / 3.0), 0);
  ASSERT_EQ_INT(ibpt_query_add(&q, "name", "my job & co"), 0);
  ASSERT_STR_EQ(q.s,
                "?spp=64&ratio=1:3&priority=-2&time=0.1&exposure=0.33333333333333331"
                "&name=my%20job%20%26%20co");
  ASSERT_EQ_INT(q.len, strlen(q.s));
  ASSERT_EQ_INT(q.overflow, 0);

  /* An append that does not fit leaves the query as it was. */
  char big[IBPT_QUERY_MAX];
  memset(big, ' ', sizeof(big) - 1);
  big[sizeof(big) - 1] = '\0';
  char before[IBPT_QUERY_MAX];
  snprintf(before, sizeof(before), "%s", q.s);
  ASSERT_EQ_INT(ibpt_query_add(&q, "name", big), IBPT_ETOOBIG);
  ASSERT_EQ_INT(q.overflow, 1);
  ASSERT_STR_EQ(q.s, before);
}

/* ---- bundles ----------------------------------------------------------- */

#define SCENE_HEAD                                                                   \
  "{\"format\":\"ibpt-scene/1\",\"name\":\"two meshes\","                           \
  "\"film\":{\"width\":8,\"height\":8},"                                            \
  "\"camera\":{\"type\":\"thinlens\",\"origin\":[0,1,4],\"target\":[0,1,0],"       \
  "\"up\":[0,1,0],\"fov_y\":40},"                                                   \
  "\"materials\":{\"white\":{\"type\":\"diffuse\",\"reflectance\":[0.5,0.5,0.5]}},"
#define QUAD_SHAPE                                                                   \
  "{\"type\":\"quad\",\"material\":\"white\",\"origin\":[0,0,0],\"edge_u\":[1,0,0]," \
  "\"edge_v\":[0,0,-1],\"emission\":[1,1,1]}"
#define MESH_SHAPE(file) "{\"type\":\"mesh\",\"material\":\"white\",\"file\":\"" file "\"}"

static const char g_two_mesh_scene[] =
    SCENE_HEAD "\"shapes\":[" QUAD_SHAPE "," MESH_SHAPE("meshes/tetra.obj") "," MESH_SHAPE(
        "cube.ply") "," MESH_SHAPE("meshes/tetra.obj") "]}";

/* Puts the two-mesh scene and its meshes into g_dir. */
static void make_scene_files(void) {
  char path[512];
  snprintf(path, sizeof(path), "%s/meshes", g_dir);
  ASSERT_EQ_INT(mkdir(path, 0755), 0);
  size_t n;
  char *obj = test_data("tetra.obj", &n);
  write_file("meshes/tetra.obj", obj, n);
  free(obj);
  char *ply = test_data("cube.ply", &n);
  write_file("cube.ply", ply, n);
  free(ply);
  write_file("scene.json", g_two_mesh_scene, strlen(g_two_mesh_scene));
  static const char quads[] = SCENE_HEAD "\"shapes\":[" QUAD_SHAPE "]}";
  write_file("quads.json", quads, strlen(quads));
}

/* Reads entry `k` of a tar in memory: checks name and contents. */
typedef struct {
  const char *name;
  const char *data;
  size_t len;
} entry_t;

static void check_tar(const ibpt_buf_t *tar, const entry_t *want, int n) {
  struct archive *a = archive_read_new();
  ASSERT(a != NULL);
  ASSERT_EQ_INT(archive_read_support_format_tar(a), ARCHIVE_OK);
  ASSERT_EQ_INT(archive_read_open_memory(a, tar->base, tar->len), ARCHIVE_OK);
  struct archive_entry *e;
  int k = 0;
  while (archive_read_next_header(a, &e) == ARCHIVE_OK) {
    ASSERT(k < n);
    ASSERT_STR_EQ(archive_entry_pathname(e), want[k].name);
    ASSERT_EQ_INT(archive_entry_filetype(e), AE_IFREG);
    ASSERT_EQ_INT(archive_entry_perm(e), 0644);
    ASSERT_EQ_INT(archive_entry_mtime(e), 0);
    ASSERT_EQ_INT(archive_entry_size(e), want[k].len);
    char *got = malloc(want[k].len + 1);
    ASSERT(got != NULL);
    ASSERT_EQ_INT(archive_read_data(a, got, want[k].len + 1), want[k].len);
    ASSERT(memcmp(got, want[k].data, want[k].len) == 0);
    free(got);
    k++;
  }
  ASSERT_EQ_INT(k, n);
  ASSERT_EQ_INT(archive_read_free(a), ARCHIVE_OK);
}

static void test_bundle(void) {
  char scene[512];
  snprintf(scene, sizeof(scene), "%s/scene.json", g_dir);
  ibpt_bundle_t b;
  ibpt_diag_t d = {{0}};
  ASSERT_EQ_INT(ibpt_bundle_build(scene, IBPT_CLIENT_BUNDLE_MAX, &b, &d), 0);
  ASSERT_STR_EQ(b.content_type, "application/x-tar");
  ASSERT_EQ_INT(b.num_meshes, 2); /* tetra.obj named twice, stored once */
  size_t on, pn;
  char *obj = test_data("tetra.obj", &on), *ply = test_data("cube.ply", &pn);
  entry_t want[] = {{"scene.json", g_two_mesh_scene, strlen(g_two_mesh_scene)},
                    {"meshes/tetra.obj", obj, on},
                    {"cube.ply", ply, pn}};
  check_tar(&b.body, want, 3);

  /* The same scene gives the same bytes. */
  ibpt_bundle_t b2;
  ASSERT_EQ_INT(ibpt_bundle_build(scene, IBPT_CLIENT_BUNDLE_MAX, &b2, &d), 0);
  ASSERT_EQ_INT(b2.body.len, b.body.len);
  ASSERT(memcmp(b2.body.base, b.body.base, b.body.len) == 0);
  ibpt_bundle_free(&b2);

  /* Under a cap it does not fit, the bundle is refused. */
  ASSERT_EQ_INT(ibpt_bundle_build(scene, b.body.len - 1, &b2, &d), IBPT_ETOOBIG);
  ASSERT_STR_CONTAINS(d.msg, "cap");
  ASSERT(b2.body.base == NULL);
  ibpt_bundle_free(&b);
  free(obj);
  free(ply);

  /* No meshes: the JSON as it is. */
  snprintf(scene, sizeof(scene), "%s/quads.json", g_dir);
  ASSERT_EQ_INT(ibpt_bundle_build(scene, IBPT_CLIENT_BUNDLE_MAX, &b, &d), 0);
  ASSERT_STR_EQ(b.content_type, "application/json");
  ASSERT_EQ_INT(b.num_meshes, 0);
  size_t qn;
  char *quads = slurp(scene, &qn);
  ASSERT_EQ_INT(b.body.len, qn);
  ASSERT(memcmp(b.body.base, quads, qn) == 0);
  free(quads);
  ibpt_bundle_free(&b);
  ibpt_bundle_free(&b); /* freeing twice is harmless: the first zeroed it */

  /* An environment map travels in the bundle like a mesh. */
  snprintf(scene, sizeof(scene), "%s/scenes/env-map.json", test_source_dir());
  ASSERT_EQ_INT(ibpt_bundle_build(scene, IBPT_CLIENT_BUNDLE_MAX, &b, &d), 0);
  ASSERT_STR_EQ(b.content_type, "application/x-tar");
  ASSERT_EQ_INT(b.num_meshes, 1);
  size_t sn, xn;
  char *sj = slurp(scene, &sn);
  snprintf(scene, sizeof(scene), "%s/scenes/textures/sky.exr", test_source_dir());
  char *sky = slurp(scene, &xn);
  entry_t want_env[] = {{"scene.json", sj, sn}, {"textures/sky.exr", sky, xn}};
  check_tar(&b.body, want_env, 2);
  free(sj);
  free(sky);
  ibpt_bundle_free(&b);
}

static void test_bundle_refusals(void) {
  static const struct {
    const char *file;
    const char *reason;
  } bad[] = {
      {"../x.obj", "\"..\""},        {"meshes/../../x.obj", "\"..\""}, {"a/..", "\"..\""},
      {"/etc/passwd", "absolute"},   {"", "empty"},                    {"scene.json", "name"},
      {"a\nb.obj", "control"},
  };
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    ibpt_diag_t d = {{0}};
    ASSERT_EQ_INT(ibpt_bundle_check_path(bad[i].file, "shapes[1].file", &d), IBPT_ESCENE);
    ASSERT_STR_CONTAINS(d.msg, "shapes[1].file: ");
    ASSERT_STR_CONTAINS(d.msg, bad[i].reason);
  }
  static const char *const good[] = {"a.obj", "meshes/a.obj", "./a.obj", "..a/b..", "a/.../b"};
  for (size_t i = 0; i < sizeof(good) / sizeof(good[0]); i++)
    ASSERT_EQ_INT(ibpt_bundle_check_path(good[i], "f", NULL), 0);

  /* And through the builder, with the shape's index in the message. */
  static const struct {
    const char *json;
    int err;
    const char *reason;
  } scenes[] = {
      {"{\"format\":\"ibpt-scene/1\",\"shapes\":[" QUAD_SHAPE "," MESH_SHAPE("../x.obj") "]}", IBPT_ESCENE,
       "shapes[1].file: \"../x.obj\" must not contain"},
      {"{\"format\":\"ibpt-scene/1\",\"shapes\":[" MESH_SHAPE("/abs/x.obj") "]}", IBPT_ESCENE,
       "shapes[0].file: \"/abs/x.obj\" must be a path relative"},
      {"{\"format\":\"ibpt-scene/1\",\"shapes\":[{\"type\":\"mesh\",\"file\":3}]}", IBPT_ESCENE, "shapes[0].file: must be"},
      {"{\"format\":\"ibpt-scene/1\",\"shapes\":[" MESH_SHAPE("missing.obj") "]}", IBPT_EIO,
       "bad.json: shapes[0].file: \"missing.obj\": No such file"},
      /* A missing file is named with the part that names it, not as a mesh. */
      {"{\"format\":\"ibpt-scene/1\",\"environment\":{\"type\":\"map\",\"file\":\"sky.hdr\"}}", IBPT_EIO,
       "bad.json: environment.file: \"sky.hdr\": No such file"},
      {"{\"format\":\"ibpt-scene/1\",\"import\":[{\"file\":\"nope.glb\"}]}", IBPT_EIO,
       "bad.json: import[0].file: \"nope.glb\": No such file"},
      {"{\"format\":\"ibpt-scene/1\",\"shapes\":[" MESH_SHAPE("meshes") "]}", IBPT_EIO, "not a regular file"},
      {"{\"format\":\"ibpt-scene/1\",\"shapes\":[", IBPT_EPARSE, "not valid JSON"},
  };
  char path[512];
  snprintf(path, sizeof(path), "%s/bad.json", g_dir);
  for (size_t i = 0; i < sizeof(scenes) / sizeof(scenes[0]); i++) {
    write_file("bad.json", scenes[i].json, strlen(scenes[i].json));
    ibpt_bundle_t b;
    ibpt_diag_t d = {{0}};
    ASSERT_EQ_INT(ibpt_bundle_build(path, IBPT_CLIENT_BUNDLE_MAX, &b, &d), scenes[i].err);
    ASSERT_STR_CONTAINS(d.msg, scenes[i].reason);
    ASSERT(b.body.base == NULL);
  }
  unlink(path);
  /* A .gltf model whose image is missing: the image's part is named. */
  static const char gltf[] = "{\"asset\": {\"version\": \"2.0\"}, \"images\": [{\"uri\": \"gone.png\"}]}";
  write_file("model.gltf", gltf, strlen(gltf));
  snprintf(path, sizeof(path), "%s/model.gltf", g_dir);
  {
    ibpt_bundle_t b;
    ibpt_diag_t d = {{0}};
    ASSERT_EQ_INT(ibpt_bundle_build(path, IBPT_CLIENT_BUNDLE_MAX, &b, &d), IBPT_EIO);
    ASSERT_STR_CONTAINS(d.msg, "model.gltf: model.gltf: images[0].uri: \"gone.png\": No such file");
  }
  unlink(path);
  ibpt_bundle_t b;
  ibpt_diag_t d = {{0}};
  snprintf(path, sizeof(path), "%s/nonexistent.json", g_dir);
  ASSERT_EQ_INT(ibpt_bundle_build(path, IBPT_CLIENT_BUNDLE_MAX, &b, &d), IBPT_EIO);
  ASSERT_STR_CONTAINS(d.msg, "nonexistent.json");
}

/* ---- formatting ---------------------------------------------------------- */

static const char g_jobs_json[] =
    "{\"jobs\": ["
    "{\"id\": \"3\", \"name\": \"cornell\", \"state\": \"running\", \"technique\": \"ibpt\","
    " \"ratio\": [1, 1], \"pt_boost\": 4, \"priority\": 0, \"width\": 256, \"height\": 256,"
    " \"spp_target\": 64, \"time_limit\": 0, \"spp_pt\": 12, \"spp_lt\": 12,"
    " \"samples_per_second\": 1.2e6, \"eta_seconds\": 40.5, \"elapsed_seconds\": 10.1,"
    " \"created\": \"2026-12-12T17:00:00Z\", \"error\": null,"
    " \"devices\": [{\"worker\": \"w1\", \"device\": 0, \"role\": \"pt\"},"
    "               {\"worker\": \"w2\", \"device\": 1, \"role\": \"lt\"}]},"
    "{\"id\": \"2\", \"name\": \"a very long name that will not fit in the table's column at all\","
    " \"state\": \"queued\", \"technique\": \"ibpt\", \"ratio\": [1, 4], \"spp_target\": 100,"
    " \"spp_pt\": 0, \"spp_lt\": 0, \"samples_per_second\": 0, \"eta_seconds\": null},"
    "{\"id\": 1, \"name\": \"evil\\u001b[2J\", \"state\": \"done\", \"technique\": \"pt\","
    " \"spp_target\": 16, \"spp_pt\": 16, \"spp_lt\": 0, \"elapsed_seconds\": 125}"
    "]}";

static const char g_workers_json[] =
    "{\"workers\": ["
    "{\"id\": \"w1\", \"name\": \"gpu-node-3\", \"address\": \"127.0.0.1:50312\","
    " \"connected\": true, \"last_heartbeat_seconds\": 0.4,"
    " \"devices\": [{\"index\": 0, \"name\": \"pthread-x\", \"type\": \"cpu\", \"state\": \"busy\","
    "  \"job\": \"3\", \"role\": \"pt\", \"samples_per_second\": 8.1e5},"
    "  {\"index\": 1, \"name\": \"H100\", \"type\": \"gpu\", \"state\": \"idle\", \"job\": null,"
    "  \"role\": null, \"samples_per_second\": 0}]},"
    "{\"id\": \"w2\", \"name\": \"old-box\", \"address\": \"10.0.0.2:4000\", \"connected\": false,"
    " \"last_heartbeat_seconds\": 95, \"devices\": []}"
    "]}";

/* Runs `print` into a memory stream and returns the text (malloc'ed). */
static char *capture_table(int (*print)(FILE *, const cJSON *), const char *json, int want) {
  cJSON *j = cJSON_Parse(json);
  ASSERT(j != NULL);
  char *text = NULL;
  size_t n = 0;
  FILE *f = open_memstream(&text, &n);
  ASSERT(f != NULL);
  ASSERT_EQ_INT(print(f, j), want);
  fclose(f);
  cJSON_Delete(j);
  return text;
}

static void test_format(void) {
  char b[64];
  ASSERT_STR_EQ(ibpt_fmt_duration(40.5, b, sizeof(b)), "40.5s");
  ASSERT_STR_EQ(ibpt_fmt_duration(245, b, sizeof(b)), "4m05s");
  ASSERT_STR_EQ(ibpt_fmt_duration(7380, b, sizeof(b)), "2h03m");
  ASSERT_STR_EQ(ibpt_fmt_duration(3 * 86400 + 4 * 3600, b, sizeof(b)), "3d04h");
  ASSERT_STR_EQ(ibpt_fmt_duration(-1, b, sizeof(b)), "-");
  ASSERT_STR_EQ(ibpt_fmt_rate(950, b, sizeof(b)), "950");
  ASSERT_STR_EQ(ibpt_fmt_rate(1.2e6, b, sizeof(b)), "1.2M");
  ASSERT_STR_EQ(ibpt_fmt_rate(12345, b, sizeof(b)), "12.3k");
  ASSERT_STR_EQ(ibpt_fmt_rate(999.7, b, sizeof(b)), "1k");
  ASSERT_STR_EQ(ibpt_fmt_rate(-1, b, sizeof(b)), "-");
  char s[8];
  ibpt_fmt_sanitize("ab\x1b[c", s, sizeof(s));
  ASSERT_STR_EQ(s, "ab?[c");
  ibpt_fmt_sanitize("abcdefghij", s, sizeof(s));
  ASSERT_STR_EQ(s, "abcd...");

  /* The table. */
  char *t = capture_table(ibpt_jobs_print_table, g_jobs_json, 0);
  ASSERT_STR_CONTAINS(t, "ID  NAME");
  ASSERT_STR_CONTAINS(t, "STATE    PT SPP  LT SPP  SAMPLES/S  ETA\n");
  ASSERT_STR_CONTAINS(t, "3   cornell ");
  ASSERT_STR_CONTAINS(t, "running  12/64   12/64   1.2M       40.5s\n");
  /* 1:4 with 100 spp: PT 25, LT 100. */
  ASSERT_STR_CONTAINS(t, "a very long name that will not fit in the tab...  queued");
  ASSERT_STR_CONTAINS(t, "queued   0/25    0/100   -          -\n");
  /* A numeric id prints as an integer; an escape sequence is defused. */
  ASSERT_STR_CONTAINS(t, "1   evil?[2J");
  ASSERT_STR_CONTAINS(t, "done     16/16   -       -          -\n");
  ASSERT_STR_LACKS(t, "\x1b");
  free(t);
  t = capture_table(ibpt_jobs_print_table, "{\"jobs\": []}", 0);
  ASSERT_STR_EQ(t, "no jobs\n");
  free(t);
  t = capture_table(ibpt_jobs_print_table, "{\"job\": []}", IBPT_EPARSE);
  free(t);

  /* Progress of one job, and its line. */
  cJSON *jobs = cJSON_Parse(g_jobs_json);
  ASSERT(jobs != NULL);
  const cJSON *job = cJSON_GetArrayItem(cJSON_GetObjectItem(jobs, "jobs"), 0);
  ibpt_job_progress_t p;
  ibpt_job_progress(job, &p);
  ASSERT_EQ_INT(p.has_pt, 1);
  ASSERT_EQ_INT(p.has_lt, 1);
  ASSERT_NEAR(p.target_pt, 64, 0);
  ASSERT_NEAR(p.fraction, 24.0 / 128.0, 1e-12);
  ASSERT_NEAR(p.eta, 40.5, 0);
  char line[256];
  ASSERT_STR_EQ(ibpt_job_progress_line(&p, 1, line, sizeof(line)),
                "[#####-------------------------]  18%  pt 12/64  lt 12/64 spp  1.2M samples/s"
                "  eta 40.5s  running");
  ASSERT_STR_EQ(ibpt_job_progress_line(&p, 0, line, sizeof(line)),
                " 18%  pt 12/64  lt 12/64 spp  1.2M samples/s  eta 40.5s  running");

  /* Details, with device names from the workers. */
  cJSON *workers = cJSON_Parse(g_workers_json);
  ASSERT(workers != NULL);
  char *text = NULL;
  size_t n = 0;
  FILE *f = open_memstream(&text, &n);
  ASSERT(f != NULL);
  ibpt_job_print_details(f, job, workers);
  fclose(f);
  ASSERT_STR_CONTAINS(text, "job 3 \"cornell\"\n");
  ASSERT_STR_CONTAINS(text, "  state        running\n");
  ASSERT_STR_CONTAINS(text, "  technique    ibpt (ratio pt:lt 1:1)\n");
  /* The job's pt_boost, as the JSON has it (issue 11). */
  ASSERT_STR_CONTAINS(text, "  pt boost     4 PT paths per PT sample where a pixel sees a mirror or glass first\n");
  ASSERT_STR_CONTAINS(text, "  resolution   256x256\n");
  ASSERT_STR_CONTAINS(text, "  progress     18%  pt 12/64 spp  lt 12/64 spp\n");
  ASSERT_STR_CONTAINS(text, "  devices      w1 (gpu-node-3) device 0 pthread-x  role pt  810k samples/s\n");
  ASSERT_STR_CONTAINS(text, "               w2 (old-box) device 1  role lt\n");
  ASSERT_STR_LACKS(text, "error");
  free(text);
  cJSON_Delete(jobs);
  cJSON_Delete(workers);

  /* A time limit nearer than the spp target drives the fraction. */
  cJSON *tj = cJSON_Parse("{\"state\":\"running\",\"technique\":\"lt\",\"spp_target\":1000,"
                          "\"spp_lt\":10,\"time_limit\":20,\"elapsed_seconds\":5}");
  ibpt_job_progress(tj, &p);
  ASSERT_EQ_INT(p.has_pt, 0);
  ASSERT_NEAR(p.fraction, 0.25, 1e-12);
  ASSERT_NEAR(p.eta, -1, 0); /* no ETA of the client's own: only the daemon's measured one */
  cJSON_Delete(tj);
  /* The daemon's progress, eta_s and waiting_for are shown as they are
   * (an unfinished 0.9995 is 99%, never 100%). */
  tj = cJSON_Parse("{\"state\":\"running\",\"technique\":\"ibpt\",\"spp_target\":8,\"spp_pt\":8,"
                   "\"spp_lt\":7,\"progress\":0.9995,\"eta_s\":null,\"eta_seconds\":12,"
                   "\"waiting_for\":\"workers\",\"samples_per_second\":0}");
  ibpt_job_progress(tj, &p);
  ASSERT_NEAR(p.fraction, 0.9995, 0);
  ASSERT_NEAR(p.eta, -1, 0);
  ASSERT_STR_EQ(ibpt_job_progress_line(&p, 0, line, sizeof(line)),
                " 99%  pt 8/8  lt 7/8 spp  0 samples/s  eta -  running, waiting for workers");
  cJSON_Delete(tj);

  t = capture_table(ibpt_workers_print_table, g_workers_json, 0);
  ASSERT_STR_CONTAINS(t, "WORKER      ADDRESS          DEVICE       TYPE  STATE         JOB  ROLE  "
                         "SAMPLES/S  HEARTBEAT\n");
  ASSERT_STR_CONTAINS(t, "gpu-node-3  127.0.0.1:50312  0 pthread-x  cpu   busy          3    pt    "
                         "810k       0.4s ago\n");
  ASSERT_STR_CONTAINS(t, "gpu-node-3  127.0.0.1:50312  1 H100       gpu   idle          -    -     "
                         "0          0.4s ago\n");
  ASSERT_STR_CONTAINS(t, "old-box     10.0.0.2:4000    -            -     disconnected  -    -     "
                         "-          1m35s ago\n");
  free(t);
  t = capture_table(ibpt_workers_print_table, "{\"workers\": []}", 0);
  ASSERT_STR_EQ(t, "no workers connected\n");
  free(t);
}

/* ---- a canned HTTP responder -------------------------------------------- */

typedef struct {
  const char *method, *target; /* target: exact, or a prefix when it ends in '*' */
  int status;
  const char *ctype;
  const char *body[3]; /* successive replies; the last repeats */
  size_t len[3];       /* 0: strlen(body) */
  int nbodies;
  int no_length; /* no Content-Length: the reply ends when the connection closes */
  int hits;
  int sigint_at; /* when > 0: after this many hits, SIGINT to the process (Ctrl-C) */
} route_t;

static struct {
  int fd, port;
  pthread_t thread;
  pthread_mutex_t mu;
  route_t *routes;
  int nroutes;
  int requests;
  char method[8], target[4096], headers[8192];
  char *body;
  size_t body_len;
} srv = {.mu = PTHREAD_MUTEX_INITIALIZER};

static void send_all(int fd, const char *p, size_t n) {
  while (n > 0) {
    ssize_t w = send(fd, p, n, MSG_NOSIGNAL);
    if (w <= 0) return; /* the client hung up (a cap test): fine */
    p += w;
    n -= (size_t)w;
  }
}

/* Finds a header's value (case aside) in the raw header block. */
static const char *header_value(const char *headers, const char *name, char *out, size_t size) {
  size_t n = strlen(name);
  for (const char *l = headers; l && *l; l = strstr(l, "\r\n") ? strstr(l, "\r\n") + 2 : NULL) {
    if (strncasecmp(l, name, n) == 0 && l[n] == ':') {
      const char *v = l + n + 1;
      while (*v == ' ') v++;
      const char *e = strstr(v, "\r\n");
      size_t m = e ? (size_t)(e - v) : strlen(v);
      if (m >= size) m = size - 1;
      memcpy(out, v, m);
      out[m] = '\0';
      return out;
    }
  }
  return NULL;
}

static void serve_one(int c) {
  /* Read the head (capped at 64 KiB), then the body by Content-Length. */
  size_t cap = 1 << 16, len = 0;
  char *buf = malloc(cap + 1);
  char *end = NULL;
  while (!end && len < cap) {
    ssize_t r = recv(c, buf + len, cap - len, 0);
    if (r <= 0) {
      free(buf);
      return;
    }
    len += (size_t)r;
    buf[len] = '\0';
    end = strstr(buf, "\r\n\r\n");
  }
  ASSERT(end != NULL);
  *end = '\0';
  char cl[32];
  size_t blen = header_value(buf, "Content-Length", cl, sizeof(cl)) ? strtoul(cl, NULL, 10) : 0;
  char *body = malloc(blen + 1);
  size_t have = len - (size_t)(end + 4 - buf);
  if (have > blen) have = blen;
  memcpy(body, end + 4, have);
  while (have < blen) {
    ssize_t r = recv(c, body + have, blen - have, 0);
    if (r <= 0) break;
    have += (size_t)r;
  }
  body[have] = '\0';

  pthread_mutex_lock(&srv.mu);
  srv.requests++;
  sscanf(buf, "%7s %4095s", srv.method, srv.target);
  const char *hl = strstr(buf, "\r\n");
  snprintf(srv.headers, sizeof(srv.headers), "%s", hl ? hl + 2 : "");
  free(srv.body);
  srv.body = body;
  srv.body_len = have;
  route_t *rt = NULL;
  for (int i = 0; i < srv.nroutes && !rt; i++) {
    route_t *r = &srv.routes[i];
    size_t tn = strlen(r->target);
    int match = r->target[tn - 1] == '*' ? strncmp(srv.target, r->target, tn - 1) == 0
                                         : strcmp(srv.target, r->target) == 0;
    if (match && !strcmp(srv.method, r->method)) rt = r;
  }
  char head[512];
  const char *rb = "{\"error\": \"no such route\"}";
  size_t rlen = strlen(rb);
  int status = 404, no_length = 0, fire = 0;
  const char *ctype = "application/json";
  if (rt) {
    int k = rt->hits < rt->nbodies ? rt->hits : rt->nbodies - 1;
    rt->hits++;
    rb = rt->body[k];
    rlen = rt->len[k] ? rt->len[k] : strlen(rb);
    status = rt->status;
    ctype = rt->ctype;
    no_length = rt->no_length;
    fire = rt->sigint_at > 0 && rt->hits == rt->sigint_at;
  }
  pthread_mutex_unlock(&srv.mu);
  int hn;
  if (no_length)
    hn = snprintf(head, sizeof(head), "HTTP/1.1 %d X\r\nContent-Type: %s\r\nConnection: close\r\n\r\n",
                  status, ctype);
  else
    hn = snprintf(head, sizeof(head),
                  "HTTP/1.1 %d X\r\nContent-Type: %s\r\nContent-Length: %zu\r\n"
                  "Connection: close\r\n\r\n",
                  status, ctype, rlen);
  send_all(c, head, (size_t)hn);
  send_all(c, rb, rlen);
  free(buf);
  if (fire) kill(getpid(), SIGINT);
}

static void *serve(void *arg) {
  (void)arg;
  for (;;) {
    int c = accept(srv.fd, NULL, NULL);
    if (c < 0) {
      if (errno == EINTR || errno == ECONNABORTED) continue;
      return NULL; /* shut down */
    }
    serve_one(c);
    close(c);
  }
}

static void server_start(route_t *routes, int n) {
  srv.routes = routes;
  srv.nroutes = n;
  srv.fd = socket(AF_INET, SOCK_STREAM, 0);
  ASSERT(srv.fd >= 0);
  struct sockaddr_in a = {0};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  ASSERT_EQ_INT(bind(srv.fd, (struct sockaddr *)&a, sizeof(a)), 0);
  ASSERT_EQ_INT(listen(srv.fd, 16), 0);
  socklen_t al = sizeof(a);
  ASSERT_EQ_INT(getsockname(srv.fd, (struct sockaddr *)&a, &al), 0);
  srv.port = ntohs(a.sin_port);
  ASSERT_EQ_INT(pthread_create(&srv.thread, NULL, serve, NULL), 0);
}

static void server_stop(void) {
  shutdown(srv.fd, SHUT_RDWR);
  pthread_join(srv.thread, NULL);
  close(srv.fd);
  free(srv.body);
  srv.body = NULL;
}

/* A port where nothing listens: bound, then closed again. */
static int dead_port(void) {
  int fd = socket(AF_INET, SOCK_STREAM, 0);
  struct sockaddr_in a = {0};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ_INT(bind(fd, (struct sockaddr *)&a, sizeof(a)), 0);
  socklen_t al = sizeof(a);
  ASSERT_EQ_INT(getsockname(fd, (struct sockaddr *)&a, &al), 0);
  close(fd);
  return ntohs(a.sin_port);
}

static char g_big[2 << 20]; /* a reply larger than the 1 MiB cap used below */

static void test_http(void) {
  memset(g_big, 'x', sizeof(g_big));
  route_t routes[] = {
      {"GET", "/ok", 200, "application/json", {"{\"jobs\": []}"}, {0}, 1, 0, 0, 0},
      {"GET", "/err", 400, "application/json", {"{\"error\": \"spp: must be >= 1\"}"}, {0}, 1, 0, 0, 0},
      {"GET", "/text", 503, "text/plain", {"overloaded\r\nmore"}, {0}, 1, 0, 0, 0},
      {"GET", "/empty", 500, "text/plain", {""}, {0}, 1, 0, 0, 0},
      {"GET", "/big", 200, "application/octet-stream", {g_big}, {sizeof(g_big)}, 1, 0, 0, 0},
      {"GET", "/bignolen", 200, "application/octet-stream", {g_big}, {sizeof(g_big)}, 1, 1, 0, 0},
      {"POST", "/echo", 201, "application/json", {"{}"}, {0}, 1, 0, 0, 0},
  };
  server_start(routes, (int)(sizeof(routes) / sizeof(routes[0])));
  char url[64];
  snprintf(url, sizeof(url), "127.0.0.1:%d/", srv.port); /* no scheme, a trailing slash */
  ibpt_http_conf_t conf = {url, "s3cret", 5000, NULL};
  ibpt_http_t *h;
  ibpt_diag_t d = {{0}};
  ASSERT_EQ_INT(ibpt_http_open(&conf, &h, &d), 0);
  char expect[64];
  snprintf(expect, sizeof(expect), "http://127.0.0.1:%d", srv.port);
  ASSERT_STR_EQ(ibpt_http_base_url(h), expect);

  ibpt_http_response_t r;
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/ok", NULL, NULL, 0, 1 << 20, &r, &d), 0);
  ASSERT_EQ_INT(r.status, 200);
  ASSERT_STR_EQ(r.body, "{\"jobs\": []}");
  ASSERT_EQ_INT(r.len, 12);
  ASSERT_STR_EQ(r.content_type, "application/json");
  ASSERT_STR_EQ(srv.method, "GET");
  char hv[128];
  ASSERT(header_value(srv.headers, "Authorization", hv, sizeof(hv)) != NULL);
  ASSERT_STR_EQ(hv, "Bearer s3cret");
  ASSERT(header_value(srv.headers, "User-Agent", hv, sizeof(hv)) != NULL);
  ASSERT_STR_CONTAINS(hv, "ibpt/");
  ibpt_http_response_free(&r);

  char msg[256];
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/err", NULL, NULL, 0, 1 << 20, &r, &d), 0);
  ASSERT_EQ_INT(r.status, 400);
  ASSERT_STR_EQ(ibpt_http_error_message(&r, msg, sizeof(msg)), "spp: must be >= 1");
  ibpt_http_response_free(&r);
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/text", NULL, NULL, 0, 1 << 20, &r, &d), 0);
  ASSERT_STR_EQ(ibpt_http_error_message(&r, msg, sizeof(msg)), "overloaded");
  ibpt_http_response_free(&r);
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/empty", NULL, NULL, 0, 1 << 20, &r, &d), 0);
  ASSERT_STR_EQ(ibpt_http_error_message(&r, msg, sizeof(msg)), "HTTP 500");
  ibpt_http_response_free(&r);
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/nowhere", NULL, NULL, 0, 1 << 20, &r, &d), 0);
  ASSERT_EQ_INT(r.status, 404);
  ASSERT_STR_EQ(ibpt_http_error_message(&r, msg, sizeof(msg)), "no such route");
  ibpt_http_response_free(&r);

  /* The size cap, told by Content-Length and found while reading. */
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/big", NULL, NULL, 0, 1 << 20, &r, &d), IBPT_ETOOBIG);
  ASSERT_STR_CONTAINS(d.msg, "exceeds the client's cap of 1048576 bytes");
  ASSERT(r.body == NULL);
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/bignolen", NULL, NULL, 0, 1 << 20, &r, &d),
                IBPT_ETOOBIG);
  ASSERT(r.body == NULL);
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/bignolen", NULL, NULL, 0, sizeof(g_big), &r, &d),
                0);
  ASSERT_EQ_INT(r.len, sizeof(g_big));
  ASSERT(memcmp(r.body, g_big, sizeof(g_big)) == 0);
  ibpt_http_response_free(&r);

  /* POST carries its body and type; an empty POST carries no type. */
  static const char payload[] = "tar\0bytes";
  ASSERT_EQ_INT(ibpt_http_request(h, "POST", "/echo", "application/x-tar", payload,
                                  sizeof(payload), 1 << 20, &r, &d),
                0);
  ASSERT_EQ_INT(r.status, 201);
  ASSERT_EQ_INT(srv.body_len, sizeof(payload));
  ASSERT(memcmp(srv.body, payload, sizeof(payload)) == 0);
  ASSERT(header_value(srv.headers, "Content-Type", hv, sizeof(hv)) != NULL);
  ASSERT_STR_EQ(hv, "application/x-tar");
  ASSERT(header_value(srv.headers, "Expect", hv, sizeof(hv)) == NULL);
  ibpt_http_response_free(&r);
  ASSERT_EQ_INT(ibpt_http_request(h, "POST", "/echo", NULL, NULL, 0, 1 << 20, &r, &d), 0);
  ASSERT_EQ_INT(srv.body_len, 0);
  ASSERT(header_value(srv.headers, "Content-Type", hv, sizeof(hv)) == NULL);
  ibpt_http_response_free(&r);

  ASSERT_EQ_INT(ibpt_http_request(h, "PUT", "/echo", NULL, NULL, 0, 1 << 20, &r, &d), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "ok", NULL, NULL, 0, 1 << 20, &r, &d), IBPT_EINVAL);

  /* A raised cancel flag stops a request before it starts. */
  static volatile sig_atomic_t flag = 1;
  ibpt_http_t *hc;
  ibpt_http_conf_t cc = {url, NULL, 5000, &flag};
  ASSERT_EQ_INT(ibpt_http_open(&cc, &hc, &d), 0);
  ASSERT_EQ_INT(ibpt_http_request(hc, "GET", "/ok", NULL, NULL, 0, 1 << 20, &r, &d), IBPT_EINTR);
  ibpt_http_close(hc);
  ibpt_http_close(h);
  server_stop();

  /* Nothing listening. */
  snprintf(url, sizeof(url), "http://127.0.0.1:%d", dead_port());
  conf.base_url = url;
  conf.token = NULL;
  ASSERT_EQ_INT(ibpt_http_open(&conf, &h, &d), 0);
  ASSERT_EQ_INT(ibpt_http_request(h, "GET", "/ok", NULL, NULL, 0, 1 << 20, &r, &d), IBPT_EIO);
  char want[96];
  snprintf(want, sizeof(want), "cannot reach daemon at %s: ", url);
  ASSERT_STR_CONTAINS(d.msg, want);
  ibpt_http_close(h);

  /* Addresses and tokens that are refused up front. */
  static const ibpt_http_conf_t bad[] = {
      {"", NULL, 0, NULL},
      {"ftp://127.0.0.1", NULL, 0, NULL},
      {"http://127.0.0.1", "a\r\nX-Evil: 1", 0, NULL},
      {"http://127.0.0.1", "", 0, NULL},
  };
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    h = (ibpt_http_t *)1;
    ASSERT_EQ_INT(ibpt_http_open(&bad[i], &h, &d), IBPT_EINVAL);
    ASSERT(h == NULL);
  }
}

/* ---- the commands against the responder ------------------------------- */

typedef struct {
  int rc;
  char *out, *err;
} run_t;

/* Runs `ibpt ARGS...` (NULL-terminated) with --daemon pointing at the
 * responder. */
static run_t run_cli(const char *first, ...) {
  char daemon[64];
  snprintf(daemon, sizeof(daemon), "http://127.0.0.1:%d", srv.port);
  char *argv[32] = {"ibpt", "--daemon", daemon};
  int argc = 3;
  va_list ap;
  va_start(ap, first);
  for (const char *a = first; a; a = va_arg(ap, const char *)) {
    ASSERT(argc < 31);
    argv[argc++] = (char *)a;
  }
  va_end(ap);
  argv[argc] = NULL;
  run_t r;
  size_t on, en;
  FILE *out = open_memstream(&r.out, &on), *err = open_memstream(&r.err, &en);
  ASSERT(out && err);
  r.rc = ibpt_client_run(argc, argv, out, err);
  fclose(out);
  fclose(err);
  return r;
}

/* Checks an exit status, showing what the command said when it differs. */
#define CHECK_RC(r, want)                                               \
  do {                                                                  \
    if ((r).rc != (want)) fprintf(stderr, "out: %s\nerr: %s\n", (r).out, (r).err); \
    ASSERT_EQ_INT((r).rc, (want));                                      \
  } while (0)

static void run_free(run_t *r) {
  free(r->out);
  free(r->err);
}

/* One command against the responder and what must come of it; a NULL (or
 * 0) field is not checked. */
typedef struct {
  const char *name;
  const char *argv[8]; /* NULL-terminated */
  int rc;
  const char *out;         /* the whole standard output */
  const char *out_has[8];  /* pieces the standard output contains */
  const char *out_lacks[2];
  const char *out_reply; /* the standard output is this reply as it came, then "\n" */
  const char *err;       /* the whole standard error */
  const char *err_has;
  const char *method, *target; /* of the last request the responder saw */
  int sends_one;               /* exactly one request is sent */
} cli_case_t;

/* Runs every case of `cases` in order; a failure names its case. */
static void run_cases(const cli_case_t *cases, size_t n) {
  for (size_t i = 0; i < n; i++) {
    const cli_case_t *c = &cases[i];
    const char *const *a = c->argv;
    int before = srv.requests;
    run_t r = run_cli(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], NULL);
    if (r.rc != c->rc) fprintf(stderr, "case \"%s\": out: %s\nerr: %s\n", c->name, r.out, r.err);
    ASSERT_CASE_EQ_INT(c->name, r.rc, c->rc);
    if (c->out) ASSERT_CASE_STR_EQ(c->name, r.out, c->out);
    for (int k = 0; k < 8 && c->out_has[k]; k++) ASSERT_CASE_STR_CONTAINS(c->name, r.out, c->out_has[k]);
    for (int k = 0; k < 2 && c->out_lacks[k]; k++) {
      if (strstr(r.out, c->out_lacks[k])) fprintf(stderr, "case \"%s\": out: %s\n", c->name, r.out);
      ASSERT_CASE(c->name, strstr(r.out, c->out_lacks[k]) == NULL);
    }
    if (c->out_reply) {
      size_t len = strlen(c->out_reply);
      ASSERT_CASE(c->name, strncmp(r.out, c->out_reply, len) == 0);
      ASSERT_CASE_STR_EQ(c->name, r.out + len, "\n");
    }
    if (c->err) ASSERT_CASE_STR_EQ(c->name, r.err, c->err);
    if (c->err_has) ASSERT_CASE_STR_CONTAINS(c->name, r.err, c->err_has);
    if (c->method) ASSERT_CASE_STR_EQ(c->name, srv.method, c->method);
    if (c->target) ASSERT_CASE_STR_EQ(c->name, srv.target, c->target);
    if (c->sends_one) ASSERT_CASE_EQ_INT(c->name, srv.requests, before + 1);
    run_free(&r);
  }
}

static const char g_png[] = "\x89PNG\r\n\x1a\nrest of a png";

static void test_commands(void) {
  static const char job_queued[] =
      "{\"id\": \"7\", \"name\": \"two meshes\", \"state\": \"queued\", \"technique\": \"ibpt\","
      " \"ratio\": [1, 1], \"spp_target\": 4, \"spp_pt\": 0, \"spp_lt\": 0, \"warnings\": [\"no light here\"]}";
  static const char job_running[] =
      "{\"id\": \"7\", \"state\": \"running\", \"technique\": \"ibpt\", \"ratio\": [1, 1],"
      " \"spp_target\": 4, \"spp_pt\": 2, \"spp_lt\": 2, \"samples_per_second\": 1000}";
  static const char job_done[] =
      "{\"id\": \"7\", \"state\": \"done\", \"technique\": \"ibpt\", \"ratio\": [1, 1],"
      " \"spp_target\": 4, \"spp_pt\": 4, \"spp_lt\": 4, \"elapsed_seconds\": 2.5}";
  static const char job_failed[] =
      "{\"id\": \"8\", \"state\": \"failed\", \"technique\": \"pt\", \"spp_target\": 4,"
      " \"error\": \"worker w1 lost\"}";
  /* An animation of three frames: one done, one running, one queued. */
  static const char group[] =
      "{\"id\": \"20\", \"kind\": \"animation\", \"name\": \"walk\", \"state\": \"running\","
      " \"frame_first\": 1, \"frame_last\": 3, \"frames_total\": 3, \"frames_done\": 1, \"progress\": 0.5,"
      " \"eta_s\": 42, \"spp_pt\": 12, \"spp_lt\": 12, \"spp_target_pt\": 24, \"spp_target_lt\": 24,"
      " \"frames\": [{\"frame\": 1, \"job\": \"21\", \"state\": \"done\", \"progress\": 1, \"eta_s\": null,"
      " \"spp_pt\": 8, \"spp_lt\": 8, \"spp_target_pt\": 8, \"spp_target_lt\": 8},"
      " {\"frame\": 2, \"job\": \"22\", \"state\": \"running\", \"progress\": 0.5, \"eta_s\": 4,"
      " \"spp_pt\": 4, \"spp_lt\": 4, \"spp_target_pt\": 8, \"spp_target_lt\": 8},"
      " {\"frame\": 3, \"job\": \"23\", \"state\": \"queued\", \"progress\": 0, \"eta_s\": null,"
      " \"spp_pt\": 0, \"spp_lt\": 0, \"spp_target_pt\": 8, \"spp_target_lt\": 8}]}";
  /* The same animation followed to its end by watch (wait_frames). */
  static const char group_end[] =
      "{\"id\": \"40\", \"kind\": \"animation\", \"state\": \"done\", \"frames_total\": 3, \"frames_done\": 3,"
      " \"progress\": 1, \"eta_s\": null, \"frames\": []}";
  static const char group_bad[] =
      "{\"id\": \"30\", \"kind\": \"animation\", \"state\": \"running\", \"frames\": [{\"job\": \"31\"}]}";
  route_t routes[] = {
      {"GET", "/api/v1/jobs/20", 200, "application/json", {group}, {0}, 1, 0, 0, 0},
      {"GET", "/api/v1/jobs/40", 200, "application/json", {group, group, group_end}, {0}, 3, 0, 0, 0},
      {"GET", "/api/v1/jobs/30", 200, "application/json", {group_bad}, {0}, 1, 0, 0, 0},
      {"POST", "/api/v1/jobs?*", 201, "application/json", {job_queued}, {0}, 1, 0, 0, 0},
      {"POST", "/api/v1/jobs", 201, "application/json", {job_queued}, {0}, 1, 0, 0, 0},
      {"GET", "/api/v1/jobs", 200, "application/json", {g_jobs_json}, {0}, 1, 0, 0, 0},
      {"GET", "/api/v1/jobs/7", 200, "application/json", {job_running, job_done}, {0}, 2, 0, 0, 0},
      {"GET", "/api/v1/jobs/8", 200, "application/json", {job_failed}, {0}, 1, 0, 0, 0},
      {"GET", "/api/v1/jobs/9", 200, "application/json", {job_running}, {0}, 1, 0, 0, 2},
      {"GET", "/api/v1/jobs/7/image.png?exposure=1.5", 200, "image/png", {g_png},
       {sizeof(g_png) - 1}, 1, 0, 0, 0},
      {"GET", "/api/v1/jobs/7/image.exr", 200, "image/x-exr", {"{\"not\": \"exr\"}"}, {0}, 1, 0, 0, 0},
      {"POST", "/api/v1/jobs/7/cancel", 200, "application/json",
       {"{\"id\": \"7\", \"state\": \"running\"}"}, {0}, 1, 0, 0, 0},
      {"POST", "/api/v1/jobs/8/cancel", 200, "application/json", {job_failed}, {0}, 1, 0, 0, 0},
      {"POST", "/api/v1/jobs/7/pause", 200, "application/json",
       {"{\"id\": \"7\", \"state\": \"paused\"}"}, {0}, 1, 0, 0, 0},
      {"POST", "/api/v1/jobs/7/priority?priority=-5", 200, "application/json",
       {"{\"id\": \"7\", \"state\": \"running\", \"priority\": -5}"}, {0}, 1, 0, 0, 0},
      {"POST", "/api/v1/jobs/7/continue?add=16&time=2.5", 200, "application/json",
       {"{\"id\": \"7\", \"state\": \"queued\"}"}, {0}, 1, 0, 0, 0},
      {"DELETE", "/api/v1/jobs/7", 204, "application/json", {""}, {0}, 1, 0, 0, 0},
      {"DELETE", "/api/v1/jobs/8", 202, "application/json", {"{\"id\": \"8\", \"state\": \"finishing\"}"}, {0}, 1, 0, 0, 0},
      {"GET", "/api/v1/workers", 200, "application/json", {g_workers_json}, {0}, 1, 0, 0, 0},
  };
  server_start(routes, (int)(sizeof(routes) / sizeof(routes[0])));

  /* submit: the bundle and the query string. */
  char scene[512];
  snprintf(scene, sizeof(scene), "%s/scene.json", g_dir);
  run_t r = run_cli("submit", scene, "--spp", "4", "--ratio=2:1", "--name", "my job", "--priority",
                    "-1", "--technique", "ibpt", "--pt-boost", "2", NULL);
  CHECK_RC(r, 0);
  ASSERT(strncmp(r.out, "job 7\n", 6) == 0);
  ASSERT_STR_CONTAINS(r.out, "tar bundle with 2 mesh files");
  ASSERT_STR_CONTAINS(r.err, "warning: job 7: no light here\n"); /* the daemon's warnings */
  ASSERT_STR_EQ(srv.target,
                "/api/v1/jobs?spp=4&technique=ibpt&ratio=2:1&pt_boost=2&priority=-1&name=my%20job");
  char hv[128];
  ASSERT(header_value(srv.headers, "Content-Type", hv, sizeof(hv)) != NULL);
  ASSERT_STR_EQ(hv, "application/x-tar");
  ibpt_buf_t sent = {srv.body, srv.body_len};
  size_t on, pn;
  char *obj = test_data("tetra.obj", &on), *ply = test_data("cube.ply", &pn);
  entry_t want[] = {{"scene.json", g_two_mesh_scene, strlen(g_two_mesh_scene)},
                    {"meshes/tetra.obj", obj, on},
                    {"cube.ply", ply, pn}};
  check_tar(&sent, want, 3);
  free(obj);
  free(ply);
  run_free(&r);

  /* --json prints the reply as it came. */
  snprintf(scene, sizeof(scene), "%s/quads.json", g_dir);
  r = run_cli("submit", "--json", scene, NULL);
  CHECK_RC(r, 0);
  ASSERT(strncmp(r.out, job_queued, strlen(job_queued)) == 0);
  ASSERT_STR_EQ(r.out + strlen(job_queued), "\n");
  ASSERT_STR_EQ(srv.target, "/api/v1/jobs");
  run_free(&r);

  /* Following an animation (watch looks once, then polls the group): its
   * frames, the percent rounded down and its ETA. */
  r = run_cli("watch", "40", NULL);
  CHECK_RC(r, 0);
  ASSERT_STR_CONTAINS(r.err, "animation 40: 1 of 3 frames, 50%, eta 42.0s\n");
  ASSERT_STR_CONTAINS(r.err, "animation 40: 3 of 3 frames, 100%, eta -\n");
  run_free(&r);

  /* A glTF model is sent as scene.glb: the job is named by its own file. */
  snprintf(scene, sizeof(scene), "%s/tests/data/gltf/normalmap.glb", test_source_dir());
  r = run_cli("submit", "--json", scene, NULL);
  CHECK_RC(r, 0);
  ASSERT_STR_EQ(srv.target, "/api/v1/jobs?name=normalmap.glb");
  run_free(&r);

  /* Refused before anything is sent. */
  int before = srv.requests;
  static const char *const usage[][8] = {
      {"submit", NULL},
      {"submit", "x.json", "--spp", "0", NULL},
      {"submit", "x.json", "--technique", "bdpt", NULL},
      {"submit", "x.json", "--technique", "pt", "--ratio", "1:1", NULL},
      {"submit", "x.json", "--width", "0", "--height", "8", NULL},
      {"submit", "x.json", "--width", "8", NULL},
      {"submit", "x.json", "--spp", "0", NULL},
      {"submit", "x.json", "--ratio", "0:1", NULL},
      {"submit", "x.json", "--exposure", "1", NULL},
      {"submit", "x.json", "--out", "x.jpg", NULL},
      {"submit", "x.json", "--png", "x.exr", NULL},
      {"submit", "x.json", "--spp", NULL},
      {"submit", "x.json", "--bogus", NULL},
      {"submit", "x.json", "--pt-boost", "0", NULL},
      {"submit", "x.json", "--pt-boost", "17", NULL},
      {"submit", "x.json", "--technique", "lt", "--pt-boost", "2", NULL},
      {"fetch", "7", "-o", "x.jpg", NULL},
      {"fetch", "7", NULL},
      {"fetch", "7", "-o", "x.exr", "--exposure", "1"},
      {"watch", NULL},
      {"workers", "extra", NULL},
      {"frobnicate", NULL},
      {"status", "--timeout", "-1", NULL},
  };
  for (size_t i = 0; i < sizeof(usage) / sizeof(usage[0]); i++) {
    r = run_cli(usage[i][0], usage[i][1], usage[i][2], usage[i][3], usage[i][4], usage[i][5],
                usage[i][6], NULL);
    if (r.rc != IBPT_EXIT_USAGE) fprintf(stderr, "case %zu\n", i);
    CHECK_RC(r, IBPT_EXIT_USAGE);
    ASSERT_STR_CONTAINS(r.err, "--help'");
    run_free(&r);
  }
  ASSERT_EQ_INT(srv.requests, before);
  /* An output that cannot be written (no such folder, a folder that takes
   * no file, the output a folder) fails before anything is sent: exit 1. */
  {
    char nodir[400];
    snprintf(nodir, sizeof(nodir), "%s/no/such/folder/x.exr", g_dir);
    snprintf(scene, sizeof(scene), "%s/quads.json", g_dir);
    const char *bad[][4] = {{"submit", scene, "--out", nodir},
                            {"submit", scene, "--png", "/proc/x.png"},
                            {"fetch", "7", "-o", nodir},
                            {"fetch", "7", "-o", "/proc/x.png"}};
    for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
      r = run_cli(bad[i][0], bad[i][1], bad[i][2], bad[i][3], NULL);
      CHECK_RC(r, IBPT_EXIT_FAIL);
      ASSERT(strstr(r.err, "does not exist") || strstr(r.err, "cannot write"));
      run_free(&r);
    }
    char dirout[300];
    snprintf(dirout, sizeof(dirout), "%s/adir.exr", g_dir);
    ASSERT_EQ_INT(mkdir(dirout, 0755), 0);
    r = run_cli("fetch", "7", "-o", dirout, NULL);
    CHECK_RC(r, IBPT_EXIT_FAIL);
    ASSERT_STR_CONTAINS(r.err, "is a folder");
    run_free(&r);
    rmdir(dirout);
  }
  ASSERT_EQ_INT(srv.requests, before);
  /* A scene the reader refuses never reaches the daemon. */
  write_file("bad.json", "{\"shapes\": []}", 14);
  snprintf(scene, sizeof(scene), "%s/bad.json", g_dir);
  r = run_cli("submit", scene, NULL);
  CHECK_RC(r, IBPT_EXIT_FAIL);
  ASSERT_STR_CONTAINS(r.err, "ibpt: ");
  ASSERT_EQ_INT(srv.requests, before);
  run_free(&r);

  /* Help. */
  r = run_cli("--help", NULL);
  CHECK_RC(r, 0);
  ASSERT_STR_CONTAINS(r.out, "ibpt submit SCENE.json");
  run_free(&r);
  r = run_cli("watch", "--help", NULL);
  CHECK_RC(r, 0);
  ASSERT_STR_CONTAINS(r.out, "usage: ibpt watch JOB");
  run_free(&r);
  ASSERT_EQ_INT(srv.requests, before);

  /* status, as a table, as JSON, and of one job; a worker name no
   * connected worker has: the list is fetched, nothing is posted; an
   * animation: the group's line and one row per frame, not a job's
   * details; a job id is escaped into one path segment. */
  const cli_case_t status_cases[] = {
      {.name = "status", .argv = {"status"}, .out_has = {"running  12/64   12/64"}},
      {.name = "status --json", .argv = {"status", "--json"}, .out_reply = g_jobs_json},
      {.name = "status of a failed job",
       .argv = {"status", "8"},
       .out_has = {"job 8\n  state        failed\n", "  error        worker w1 lost\n",
                   "  devices      none\n"},
       .target = "/api/v1/workers"},
      {.name = "drain an unknown worker",
       .argv = {"workers", "drain", "no-such-node"},
       .rc = IBPT_EXIT_FAIL,
       .err_has = "no single connected worker is named \"no-such-node\"",
       .target = "/api/v1/workers",
       .sends_one = 1},
      {.name = "status of an animation",
       .argv = {"status", "20"},
       .out_has = {"animation 20 \"walk\"\n  state        running\n", "  frames       1..3: 1 of 3 done\n",
                   "  progress     50%  pt 12/24 spp  lt 12/24 spp\n", "  eta          42.0s\n",
                   "FRAME  JOB  STATE    PROGRESS  PT SPP  LT SPP  ETA\n",
                   "1      21   done     100%      8/8     8/8     -\n",
                   "2      22   running  50%       4/8     4/8     4.0s\n",
                   "3      23   queued   0%        0/8     0/8     -\n"},
       .out_lacks = {"technique", "devices"}},
      {.name = "status of an animation --json", .argv = {"status", "20", "--json"}, .out_reply = group},
      {.name = "an animation's frame without frame or state",
       .argv = {"status", "30"},
       .rc = IBPT_EXIT_FAIL,
       .out = "",
       .err_has = "a frame without \"frame\" or \"state\""},
      {.name = "a job id with slashes",
       .argv = {"status", "9/../x"},
       .rc = IBPT_EXIT_FAIL,
       .err = "ibpt: no such route (HTTP 404)\n",
       .target = "/api/v1/jobs/9%2F..%2Fx"},
  };
  run_cases(status_cases, sizeof(status_cases) / sizeof(status_cases[0]));

  /* watch: running, then done; a failed job exits 1 with its error. */
  r = run_cli("watch", "7", NULL);
  CHECK_RC(r, 0);
  ASSERT_STR_CONTAINS(r.err, "job 7  50%  pt 2/4  lt 2/4 spp  1k samples/s  eta -  running\n");
  ASSERT_STR_CONTAINS(r.err, "job 7 100%  pt 4/4  lt 4/4 spp  - samples/s  eta -  done\n");
  ASSERT_STR_EQ(r.out, "job 7 done: pt 4 lt 4 spp in 2.5s\n");
  run_free(&r);
  r = run_cli("watch", "8", "--json", NULL);
  CHECK_RC(r, IBPT_EXIT_FAIL);
  ASSERT(strncmp(r.out, job_failed, strlen(job_failed)) == 0);
  ASSERT_STR_EQ(r.out + strlen(job_failed), "\n");
  ASSERT_STR_EQ(r.err, "ibpt: job 8 failed: worker w1 lost\n");
  run_free(&r);

  /* Ctrl-C while watching: 130, and the job is left running. */
  r = run_cli("watch", "9", NULL);
  CHECK_RC(r, IBPT_EXIT_INTR);
  ASSERT_STR_CONTAINS(r.err, "ibpt: interrupted; job 9 goes on on the daemon");
  run_free(&r);
  ASSERT(signal(SIGINT, SIG_DFL) == SIG_DFL); /* the handler is gone again */

  /* fetch: written whole through a rename; a reply that is not the
   * format asked for is refused and nothing is written. */
  char file[512];
  snprintf(file, sizeof(file), "%s/out.PNG", g_dir);
  r = run_cli("fetch", "7", "-o", file, "--exposure", "1.5", NULL);
  CHECK_RC(r, 0);
  ASSERT_STR_CONTAINS(r.out, "wrote ");
  size_t n;
  char *got = slurp(file, &n);
  ASSERT_EQ_INT(n, sizeof(g_png) - 1);
  ASSERT(memcmp(got, g_png, n) == 0);
  free(got);
  struct stat st;
  ASSERT_EQ_INT(stat(file, &st), 0);
  mode_t mask = umask(0);
  umask(mask);
  ASSERT_EQ_INT(st.st_mode & 0777, 0666 & ~mask); /* as a plain open makes it, not mkstemp's 0600 */
  unlink(file);
  run_free(&r);
  snprintf(file, sizeof(file), "%s/out.exr", g_dir);
  r = run_cli("fetch", "7", "--out", file, "--json", NULL);
  CHECK_RC(r, IBPT_EXIT_FAIL);
  ASSERT_STR_CONTAINS(r.err, "is not an EXR image");
  ASSERT(stat(file, &st) != 0);
  run_free(&r);

  /* cancel, the lifecycle actions (the path, the query and the state
   * after), delete and workers. */
  const cli_case_t life_cases[] = {
      {.name = "cancel",
       .argv = {"cancel", "7"},
       .out = "job 7: cancel requested (state now running)\n",
       .method = "POST"},
      {.name = "cancel a failed job", .argv = {"cancel", "8"}, .out = "job 8 already failed; nothing to cancel\n"},
      {.name = "pause", .argv = {"pause", "7"}, .out = "job 7: pause requested (state now paused)\n"},
      {.name = "priority",
       .argv = {"priority", "7", "-5"},
       .out = "job 7: priority requested (state now running)\n"},
      {.name = "priority without a value", .argv = {"priority", "7"}, .rc = IBPT_EXIT_USAGE},
      {.name = "continue --add --time",
       .argv = {"continue", "7", "--add", "16", "--time", "2.5"},
       .out = "job 7: continue requested (state now queued)\n",
       .target = "/api/v1/jobs/7/continue?add=16&time=2.5"},
      {.name = "continue to nothing", .argv = {"continue", "7"}, .rc = IBPT_EXIT_USAGE},
      {.name = "continue --spp and --add", .argv = {"continue", "7", "--spp", "8", "--add", "8"}, .rc = IBPT_EXIT_USAGE},
      {.name = "continue --spp 0", .argv = {"continue", "7", "--spp", "0"}, .rc = IBPT_EXIT_USAGE},
      {.name = "delete", .argv = {"delete", "7"}, .out = "job 7 deleted\n", .method = "DELETE"},
      {.name = "delete a finishing job",
       .argv = {"delete", "8"},
       .out_has = {"deleted once its end is written (state now finishing)"}},
      {.name = "workers", .argv = {"workers"}, .out_has = {"gpu-node-3  127.0.0.1:50312  0 pthread-x"}},
  };
  run_cases(life_cases, sizeof(life_cases) / sizeof(life_cases[0]));
  server_stop();

  /* No daemon at all. */
  srv.port = dead_port();
  r = run_cli("workers", NULL);
  CHECK_RC(r, IBPT_EXIT_FAIL);
  ASSERT_STR_CONTAINS(r.err, "ibpt: cannot reach daemon at http://127.0.0.1:");
  run_free(&r);
}

/* ---- issue 9 item 13: replies missing what the commands print ------- */

/* test_reply_missing_fields: a job reply without "state" or "id" (or with
 * a state nobody knows) is an error with exit 1 naming the field, for
 * every command that reads one; nothing is printed as "?". */
static void test_reply_missing_fields(void) {
  static const char no_state[] = "{\"id\": \"10\", \"technique\": \"ibpt\", \"spp_target\": 4}";
  static const char no_id[] = "{\"state\": \"queued\"}";
  static const char odd_state[] = "{\"id\": \"10\", \"state\": \"exploded\"}";
  static const char list[] = "{\"jobs\": [{\"id\": \"1\", \"state\": \"done\"}, {\"id\": \"2\"}]}";
  route_t routes[] = {
      {"POST", "/api/v1/jobs", 201, "application/json", {no_id}, {0}, 1, 0, 0, 0},
      {"GET", "/api/v1/jobs", 200, "application/json", {list}, {0}, 1, 0, 0, 0},
      {"GET", "/api/v1/jobs/10", 200, "application/json", {no_state}, {0}, 1, 0, 0, 0},
      {"GET", "/api/v1/jobs/11", 200, "application/json", {odd_state}, {0}, 1, 0, 0, 0},
      {"POST", "/api/v1/jobs/10/cancel", 200, "application/json", {no_state}, {0}, 1, 0, 0, 0},
  };
  server_start(routes, (int)(sizeof(routes) / sizeof(routes[0])));
  char scene[512];
  snprintf(scene, sizeof(scene), "%s/quads.json", g_dir);
  const struct {
    const char *a[4];
    const char *says;
  } cases[] = {
      {{"submit", scene, NULL}, "has no job \"id\""},
      {{"status", NULL}, "a job has no job \"state\""},
      {{"status", "--json", NULL}, "a job has no job \"state\""},
      {{"status", "10", NULL}, "has no job \"state\""},
      {{"status", "10", "--json", NULL}, "has no job \"state\""},
      {{"watch", "10", NULL}, "has no job \"state\""},
      {{"watch", "11", NULL}, "unknown job state \"exploded\""},
      {{"cancel", "10", NULL}, "has no job \"state\""},
  };
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
    run_t r = run_cli(cases[i].a[0], cases[i].a[1], cases[i].a[2], cases[i].a[3], NULL);
    if (r.rc != IBPT_EXIT_FAIL) fprintf(stderr, "case %zu\n", i);
    CHECK_RC(r, IBPT_EXIT_FAIL);
    ASSERT_STR_CONTAINS(r.err, cases[i].says);
    ASSERT_STR_LACKS(r.out, "?");
    run_free(&r);
  }
  server_stop();
  printf("replies missing fields: every command exits 1 naming the field\n");
}

/* ---- issue 9 item 12: a found token goes only to its own daemon ------ */

/* test_token_leak_to_other_daemon: the admin token a local daemon left in
 * its data folder reaches that daemon (loopback, the port it wrote in
 * daemon.addr) and nothing else: another port, a folder without an
 * address, a non-loopback host all get no request at all and a message
 * asking for --token; an explicit --token still goes where it is told. */
static void test_token_leak_to_other_daemon(void) {
  route_t routes[] = {
      {"GET", "/api/v1/workers", 200, "application/json", {g_workers_json}, {0}, 1, 0, 0, 0},
  };
  server_start(routes, 1);
  char data[512], path[600], line[256], hv[256], url[128];
  snprintf(data, sizeof(data), "%s/data", g_dir);
  ASSERT_EQ_INT(mkdir(data, 0700), 0);
  write_file("data/admin.token", "found-admin-token\n", 18);
  setenv("IBPT_DATA", data, 1);
  unsetenv("IBPT_TOKEN");

  /* Its own daemon: the token is sent. */
  int n = snprintf(line, sizeof(line), "ibpt-daemon http 127.0.0.1:%d workers 127.0.0.1:1 data %s\n",
                   srv.port, data);
  write_file("data/daemon.addr", line, (size_t)n);
  run_t r = run_cli("workers", NULL);
  CHECK_RC(r, 0);
  ASSERT(header_value(srv.headers, "Authorization", hv, sizeof(hv)) != NULL);
  ASSERT_STR_EQ(hv, "Bearer found-admin-token");
  run_free(&r);
  /* localhost is loopback too. */
  snprintf(url, sizeof(url), "http://localhost:%d", srv.port);
  r = run_cli("workers", "--daemon", url, NULL);
  CHECK_RC(r, 0);
  run_free(&r);

  /* Another daemon's port, a non-loopback host (even with the same port),
   * a look-alike name, TLS where the owner has none: nothing is sent. */
  int before = srv.requests;
  const char *other[] = {"http://127.0.0.1:1", "http://10.0.0.5:%d", "http://127.0.0.1.example.com:%d",
                         "https://127.0.0.1:%d"};
  for (size_t i = 0; i < sizeof(other) / sizeof(other[0]); i++) {
    snprintf(url, sizeof(url), other[i], srv.port);
    r = run_cli("workers", "--daemon", url, NULL);
    CHECK_RC(r, IBPT_EXIT_FAIL);
    ASSERT_STR_CONTAINS(r.err, "not sending the admin token");
    ASSERT_STR_CONTAINS(r.err, "give --token or IBPT_TOKEN");
    run_free(&r);
  }
  /* A folder whose daemon left no address. */
  snprintf(path, sizeof(path), "%s/daemon.addr", data);
  ASSERT_EQ_INT(unlink(path), 0);
  r = run_cli("workers", NULL);
  CHECK_RC(r, IBPT_EXIT_FAIL);
  ASSERT_STR_CONTAINS(r.err, "left no address");
  run_free(&r);
  ASSERT_EQ_INT(srv.requests, before);

  /* An explicit token goes where it is told. */
  r = run_cli("workers", "--token", "explicit-token", NULL);
  CHECK_RC(r, 0);
  ASSERT(header_value(srv.headers, "Authorization", hv, sizeof(hv)) != NULL);
  ASSERT_STR_EQ(hv, "Bearer explicit-token");
  run_free(&r);

  /* The decision itself, on addresses no test server can have. */
  static const struct {
    const char *url, *addr;
    int ok;
  } cases[] = {
      {"http://127.0.0.1:7070", "ibpt-daemon http 127.0.0.1:7070 workers 127.0.0.1:7071 data d", 1},
      {"127.0.0.1:7070", "ibpt-daemon http 127.0.0.1:7070 workers 127.0.0.1:7071 data d", 1},
      {"http://[::1]:7070", "ibpt-daemon http 0.0.0.0:7070 workers 0.0.0.0:7071 data d", 1},
      {"https://127.0.0.2:7070", "ibpt-daemon http :::7070 workers :::7071 data d tls", 1},
      {"http://127.0.0.1:7070", "ibpt-daemon http 10.0.0.5:7070 workers 10.0.0.5:7071 data d", 0},
      {"http://192.168.1.2:7070", "ibpt-daemon http 0.0.0.0:7070 workers 0.0.0.0:7071 data d", 0},
      {"http://localhost.example:7070", "ibpt-daemon http 0.0.0.0:7070 workers 0.0.0.0:7071 data d", 0},
      {"http://127.0.0.1", "ibpt-daemon http 127.0.0.1:7070 workers 127.0.0.1:7071 data d", 0},
      {"http://127.0.0.1:7070", "garbage", 0},
      {"http://127.0.0.1:7070", NULL, 0},
  };
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
    char why[256] = "";
    int ok = ibpt_http_token_owner_ok(cases[i].url, cases[i].addr, why, sizeof(why));
    if (ok != cases[i].ok) fprintf(stderr, "case %zu: %s vs %s: %s\n", i, cases[i].url, cases[i].addr, why);
    ASSERT_EQ_INT(ok, cases[i].ok);
    if (!ok) ASSERT(why[0] != '\0');
  }
  unsetenv("IBPT_DATA");
  snprintf(path, sizeof(path), "%s/admin.token", data);
  unlink(path);
  ASSERT_EQ_INT(rmdir(data), 0);
  server_stop();
  printf("token leak: the found token reached its own daemon only\n");
}

/* test_watch_event_stream: `watch` follows the job through
 * GET /api/v1/events (no GET of the job at all: the fake daemon has no
 * such route), skipping other jobs' and workers' events, comments, ids
 * and retry lines, joining a multi-line data field, reading CRLF lines;
 * `watch --json` prints one job object per line, each change once. */
static void test_watch_event_stream(void) {
  static const char stream[] =
      ": hello\n\nretry: 2000\n\n"
      "id: 1\nevent: job\ndata: {\"id\": \"12\", \"state\": \"queued\", \"technique\": \"ibpt\", \"ratio\": [1, 1],"
      " \"spp_target\": 4, \"spp_pt\": 0, \"spp_lt\": 0}\n\n"
      "id: 2\nevent: job\ndata: {\"id\": \"13\", \"state\": \"failed\", \"technique\": \"pt\"}\n\n"
      "id: 3\nevent: worker\ndata: {\"id\": \"12\", \"name\": \"w\", \"devices\": []}\n\n"
      "event: ready\ndata: {}\n\n"
      "id: 4\r\nevent: progress\r\ndata: {\"id\": \"12\", \"state\": \"running\",\r\ndata: \"technique\": \"ibpt\","
      " \"ratio\": [1, 1], \"spp_target\": 4, \"spp_pt\": 2, \"spp_lt\": 2, \"samples_per_second\": 1000}\r\n\r\n"
      ": ping\n\n"
      "id: 5\nevent: progress\ndata: {\"id\": \"12\", \"state\": \"running\", \"technique\": \"ibpt\", \"ratio\": [1, 1],"
      " \"spp_target\": 4, \"spp_pt\": 2, \"spp_lt\": 2, \"samples_per_second\": 1100}\n\n"
      "id: 6\nevent: job\ndata: {\"id\": \"12\", \"state\": \"done\", \"technique\": \"ibpt\", \"ratio\": [1, 1],"
      " \"spp_target\": 4, \"spp_pt\": 4, \"spp_lt\": 4, \"elapsed_seconds\": 1.5}\n\n";
  route_t routes[] = {
      {"GET", "/api/v1/events", 200, "text/event-stream", {stream}, {0}, 1, 0, 0, 0},
  };
  server_start(routes, 1);
  run_t r = run_cli("watch", "12", NULL);
  CHECK_RC(r, 0);
  ASSERT_STR_CONTAINS(r.err, "job 12  50%  pt 2/4  lt 2/4 spp  1k samples/s  eta -  running\n");
  ASSERT_STR_EQ(r.out, "job 12 done: pt 4 lt 4 spp in 1.5s\n");
  ASSERT_STR_EQ(srv.target, "/api/v1/events");
  run_free(&r);
  r = run_cli("watch", "12", "--json", NULL);
  CHECK_RC(r, 0);
  const char *want[] = {"queued", "running", "done"};
  int n = 0;
  for (char *line = strtok(r.out, "\n"); line; line = strtok(NULL, "\n"), n++) {
    cJSON *j = cJSON_Parse(line);
    ASSERT(j != NULL);
    ASSERT(n < 3);
    ASSERT_STR_EQ(cJSON_GetObjectItemCaseSensitive(j, "state")->valuestring, want[n]);
    cJSON_Delete(j);
  }
  ASSERT_EQ_INT(n, 3); /* the second progress event changed no count: no line */
  run_free(&r);
  /* A job the stream does not know: polled, and its 404 reported. */
  r = run_cli("watch", "14", NULL);
  CHECK_RC(r, IBPT_EXIT_FAIL);
  ASSERT_STR_EQ(srv.target, "/api/v1/jobs/14");
  run_free(&r);
  server_stop();
  printf("watch: follows the event stream; --json one object per line\n");
}

int main(void) {
  const char *tmp = getenv("TMPDIR");
  snprintf(g_dir, sizeof(g_dir), "%s/ibpt-client-XXXXXX", tmp && tmp[0] ? tmp : "/tmp");
  ASSERT(mkdtemp(g_dir) != NULL);
  ASSERT_EQ_INT(ibpt_http_global_init(), 0);
  make_scene_files();

  test_args();
  test_query();
  test_bundle();
  test_bundle_refusals();
  test_format();
  test_http();
  test_commands();
  test_watch_event_stream();
  test_token_leak_to_other_daemon();
  test_reply_missing_fields();

  ibpt_http_global_cleanup();
  static const char *const files[] = {"scene.json", "quads.json", "bad.json", "cube.ply",
                                      "meshes/tetra.obj"};
  char path[512];
  for (size_t i = 0; i < sizeof(files) / sizeof(files[0]); i++) {
    snprintf(path, sizeof(path), "%s/%s", g_dir, files[i]);
    unlink(path);
  }
  snprintf(path, sizeof(path), "%s/meshes", g_dir);
  rmdir(path);
  ASSERT_EQ_INT(rmdir(g_dir), 0);
  printf("test_client: all passed\n");
  return 0;
}
