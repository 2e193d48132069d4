/*
 * Animations at the scene level (docs/scene-format.md, "Animation"):
 * - the Blender-exported anim.gltf (tools/make_gltf_anim.py) at frames
 *   1..4, 24 fps: the "Mover" cube and the camera where Blender put them
 *   (anim-expected.json, Blender's own world matrices per frame), the
 *   "Stepper" cube's STEP rotation (0 until frame 3, then 90 degrees about
 *   y: one triangle's vertices against the closed form), in the compiled
 *   blob's camera too;
 * - a CUBICSPLINE translation in a hand-made glTF against glTF's Hermite
 *   formula, and a LINEAR rotation against slerp;
 * - ibpt-scene/1 camera keyframes: linear interpolation of origin, target
 *   and fov_y, held outside the keys, the first key without a frame; the
 *   compiled blob's camera; malformed keyframes refused with their paths;
 * - frame ranges ("A..B", strict) and per-frame names (out.####.exr).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cjson/cJSON.h>

#include "ibpt/scene.h"
#include "test_util.h"

static char g_dir[2048]; /* tests/data/gltf */
static char g_tmp[256];

static cJSON *read_json(const char *path) {
  FILE *f = fopen(path, "rb");
  ASSERT(f != NULL);
  static char buf[1 << 16];
  size_t n = fread(buf, 1, sizeof(buf) - 1, f);
  fclose(f);
  buf[n] = '\0';
  cJSON *j = cJSON_Parse(buf);
  ASSERT(j != NULL);
  return j;
}

static void jvec(const cJSON *a, double out[3]) {
  ASSERT(cJSON_GetArraySize(a) == 3);
  for (int i = 0; i < 3; i++) out[i] = cJSON_GetArrayItem(a, i)->valuedouble;
}

/* Bounds centre of the triangles whose centroid lies in z > zmin, z < zmax. */
static void centre(const ibpt_scene_desc_t *d, double zmin, double zmax, double c[3], uint32_t *first) {
  double lo[3] = {1e30, 1e30, 1e30}, hi[3] = {-1e30, -1e30, -1e30};
  *first = UINT32_MAX;
  for (uint32_t t = 0; t < d->num_triangles; t++) {
    double z = (d->triangles[t].v[0][2] + d->triangles[t].v[1][2] + d->triangles[t].v[2][2]) / 3;
    if (z <= zmin || z >= zmax) continue;
    if (*first == UINT32_MAX) *first = t;
    for (int k = 0; k < 3; k++)
      for (int i = 0; i < 3; i++) {
        lo[i] = fmin(lo[i], d->triangles[t].v[k][i]);
        hi[i] = fmax(hi[i], d->triangles[t].v[k][i]);
      }
  }
  ASSERT(*first != UINT32_MAX);
  for (int i = 0; i < 3; i++) c[i] = (lo[i] + hi[i]) / 2;
}

static void test_gltf_frames_match_blender(void) {
  char path[4096];
  snprintf(path, sizeof(path), "%s/anim-expected.json", g_dir);
  cJSON *exp = read_json(path);
  double fps = cJSON_GetObjectItem(exp, "fps")->valuedouble;
  snprintf(path, sizeof(path), "%s/anim.gltf", g_dir);
  float step0[3][3];
  for (int f = 1; f <= 4; f++) {
    char key[8];
    snprintf(key, sizeof(key), "%d", f);
    const cJSON *e = cJSON_GetObjectItem(cJSON_GetObjectItem(exp, "frames"), key);
    ibpt_scene_frame_t fr = {f, fps};
    ibpt_scene_desc_t d;
    ibpt_diag_t diag = {{0}};
    int rc = ibpt_scene_load_frame(path, &fr, &d, &diag);
    if (rc) fprintf(stderr, "%s\n", diag.msg);
    ASSERT_EQ_INT(rc, 0);
    double mover[3], cam[3], c[3];
    jvec(cJSON_GetObjectItem(e, "Mover"), mover);
    jvec(cJSON_GetObjectItem(e, "Cam"), cam);
    uint32_t first;
    centre(&d, -2, 2, c, &first);
    for (int i = 0; i < 3; i++) ASSERT_NEAR(c[i], mover[i], 1e-5);
    ASSERT_NEAR(mover[0], f - 1.0, 1e-5); /* the keys: x 0 at frame 1, 3 at frame 4 */
    for (int i = 0; i < 3; i++) ASSERT_NEAR(d.camera.origin[i], cam[i], 1e-5);
    ASSERT_NEAR(cam[2], 10.0 + 2.0 * (f - 1), 1e-5);
    /* The Stepper (at z = -4): STEP keys 0 degrees (frame 1), 90 (frame 3). */
    centre(&d, -6, -2, c, &first);
    ASSERT_NEAR(c[2], -4.0, 1e-5);
    const ibpt_desc_triangle_t *t = &d.triangles[first];
    if (f == 1) memcpy(step0, t->v, sizeof(step0));
    double deg = cJSON_GetObjectItem(e, "Stepper_rot_z_deg")->valuedouble;
    ASSERT_NEAR(deg, f >= 3 ? 90.0 : 0.0, 1e-4);
    for (int k = 0; k < 3; k++) {
      /* about +y through (0, 0, -4): x' = z, z' = -x (90 degrees) */
      double x = step0[k][0], z = step0[k][2] + 4.0;
      double ex = f >= 3 ? z : x, ez = (f >= 3 ? -x : z) - 4.0;
      ASSERT_NEAR(t->v[k][0], ex, 1e-5);
      ASSERT_NEAR(t->v[k][2], ez, 1e-5);
    }
    /* The compiled blob of the frame has that camera. */
    ibpt_buf_t blob = {0};
    ASSERT_EQ_INT(ibpt_scene_compile_frame(path, &fr, 32, 24, &blob, NULL, 0, &diag), 0);
    ASSERT_EQ_INT(ibpt_scene_validate(blob.base, blob.len, &diag), 0);
    ibpt_scene_blob_view_t v;
    ibpt_scene_blob_view(blob.base, &v);
    for (int i = 0; i < 3; i++) ASSERT_NEAR(v.header->camera.origin[i], cam[i], 1e-5);
    free(blob.base);
    ibpt_scene_desc_free(&d);
  }
  /* STEP holds between keys: at 48 fps, frame 5 is t = 2.5 / 24 s, between
   * the keys of frames 2 (0 degrees) and 3 (90); LINEAR would give 45. */
  ibpt_scene_frame_t half = {5, 2 * fps};
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_load_frame(path, &half, &d, &diag), 0);
  double c[3];
  uint32_t first;
  centre(&d, -6, -2, c, &first);
  for (int k = 0; k < 3; k++)
    for (int i = 0; i < 3; i++) ASSERT_NEAR(d.triangles[first].v[k][i], step0[k][i], 1e-5);
  centre(&d, -2, 2, c, &first);
  ASSERT_NEAR(c[0], 1.5, 1e-5); /* the Mover halfway between frames 2 and 3 */
  ibpt_scene_desc_free(&d);
  /* Through ibpt-scene/1's "import" with a placement: the same frame. */
  const char *imp = "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 16, \"height\": 16},"
                    " \"import\": [{\"file\": \"anim.gltf\", \"camera\": \"Cam\","
                    " \"transform\": {\"translate\": [0, 5, 0]}}]}";
  ibpt_scene_frame_t f4 = {4, fps};
  int rc = ibpt_scene_parse_frame(imp, strlen(imp), g_dir, &f4, &d, &diag);
  if (rc) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  ASSERT_NEAR(d.camera.origin[1], 5.0, 1e-5);
  ASSERT_NEAR(d.camera.origin[2], 16.0, 1e-5);
  centre(&d, -2, 2, c, &first);
  ASSERT_NEAR(c[0], 3.0, 1e-5);
  ASSERT_NEAR(c[1], 5.0, 1e-5);
  ibpt_scene_desc_free(&d);
  /* Without a frame: the file's static transforms (the camera's node at z 10). */
  ASSERT_EQ_INT(ibpt_scene_load(path, &d, &diag), 0);
  ASSERT_NEAR(d.camera.origin[2], 10.0, 1e-6);
  ibpt_scene_desc_free(&d);
  cJSON_Delete(exp);
}

static void write_file(const char *name, const void *data, size_t len) {
  char path[512];
  snprintf(path, sizeof(path), "%s/%s", g_tmp, name);
  FILE *f = fopen(path, "wb");
  ASSERT(f != NULL);
  ASSERT(fwrite(data, 1, len, f) == len);
  fclose(f);
}

/* A triangle node with a CUBICSPLINE translation (two keys, t = 0 and 2 s)
 * and a LINEAR rotation (0 to 90 degrees about z over 0..2 s). */
static void test_gltf_cubic_and_slerp(void) {
  float bin[64];
  size_t n = 0;
  const float tri[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  memcpy(bin + n, tri, sizeof(tri)), n += 9;           /* 0: positions, 36 bytes */
  const float times[2] = {0, 2};
  memcpy(bin + n, times, sizeof(times)), n += 2;       /* 36: times */
  /* (in-tangent, value, out-tangent) per key */
  const float cubic[18] = {0, 0, 0, 0, 0, 0, 3, 0, 0, /**/ 0, 6, 0, 4, 2, 0, 0, 0, 0};
  memcpy(bin + n, cubic, sizeof(cubic)), n += 18;      /* 44: 72 bytes */
  const float s = (float)sqrt(0.5);
  const float rot[8] = {0, 0, 0, 1, 0, 0, s, s};
  memcpy(bin + n, rot, sizeof(rot)), n += 8;           /* 116: 32 bytes */
  write_file("cubic.bin", bin, n * 4);
  const char *gltf =
      "{\"asset\": {\"version\": \"2.0\"}, \"scene\": 0, \"scenes\": [{\"nodes\": [0]}],"
      "\"nodes\": [{\"name\": \"T\", \"mesh\": 0}],"
      "\"meshes\": [{\"primitives\": [{\"attributes\": {\"POSITION\": 0}}]}],"
      "\"buffers\": [{\"uri\": \"cubic.bin\", \"byteLength\": 148}],"
      "\"bufferViews\": [{\"buffer\": 0, \"byteOffset\": 0, \"byteLength\": 36},"
      " {\"buffer\": 0, \"byteOffset\": 36, \"byteLength\": 8},"
      " {\"buffer\": 0, \"byteOffset\": 44, \"byteLength\": 72},"
      " {\"buffer\": 0, \"byteOffset\": 116, \"byteLength\": 32}],"
      "\"accessors\": [{\"bufferView\": 0, \"componentType\": 5126, \"count\": 3, \"type\": \"VEC3\","
      "  \"min\": [0, 0, 0], \"max\": [1, 1, 0]},"
      " {\"bufferView\": 1, \"componentType\": 5126, \"count\": 2, \"type\": \"SCALAR\", \"min\": [0], \"max\": [2]},"
      " {\"bufferView\": 2, \"componentType\": 5126, \"count\": 6, \"type\": \"VEC3\"},"
      " {\"bufferView\": 3, \"componentType\": 5126, \"count\": 2, \"type\": \"VEC4\"}],"
      "\"animations\": [{\"channels\": [{\"sampler\": 0, \"target\": {\"node\": 0, \"path\": \"translation\"}},"
      "  {\"sampler\": 1, \"target\": {\"node\": 0, \"path\": \"rotation\"}}],"
      " \"samplers\": [{\"input\": 1, \"output\": 2, \"interpolation\": \"CUBICSPLINE\"},"
      "  {\"input\": 1, \"output\": 3, \"interpolation\": \"LINEAR\"}]}]}";
  write_file("cubic.gltf", gltf, strlen(gltf));
  char path[512];
  snprintf(path, sizeof(path), "%s/cubic.gltf", g_tmp);
  for (int f = 0; f <= 5; f++) {
    ibpt_scene_frame_t fr = {f, 2.0}; /* t = f / 2 s */
    ibpt_scene_desc_t d;
    ibpt_diag_t diag = {{0}};
    int rc = ibpt_scene_load_frame(path, &fr, &d, &diag);
    if (rc) fprintf(stderr, "%s\n", diag.msg);
    ASSERT_EQ_INT(rc, 0);
    ASSERT_EQ_INT(d.num_triangles, 1);
    double t = fmin(f / 2.0, 2.0), u = t / 2.0, dt = 2.0;
    /* Hermite: p0 = 0, m0 = out-tangent 3 (x), p1 = 4 (x) / 2 (y), m1 = in-tangent (0, 6) */
    double h00 = 2 * u * u * u - 3 * u * u + 1, h10 = u * u * u - 2 * u * u + u, h01 = -2 * u * u * u + 3 * u * u,
           h11 = u * u * u - u * u;
    double tx = h10 * dt * 3 + h01 * 4 + h00 * 0, ty = h01 * 2 + h11 * dt * 6;
    double ang = u * 3.14159265358979323846 / 2; /* slerp of 0..90 degrees about z */
    const ibpt_desc_triangle_t *tr = &d.triangles[0];
    /* vertex (0,0,0) sits at the translation; (1,0,0) turns by ang */
    int k0 = -1, k1 = -1;
    for (int k = 0; k < 3; k++) {
      double dx = tr->v[k][0] - tx, dy = tr->v[k][1] - ty;
      if (fabs(dx) < 1e-4 && fabs(dy) < 1e-4) k0 = k;
      if (fabs(dx - cos(ang)) < 1e-4 && fabs(dy - sin(ang)) < 1e-4) k1 = k;
    }
    if (k0 < 0 || k1 < 0)
      fprintf(stderr, "frame %d: (%g %g) (%g %g) (%g %g), want t (%g %g) angle %g\n", f, tr->v[0][0], tr->v[0][1],
              tr->v[1][0], tr->v[1][1], tr->v[2][0], tr->v[2][1], tx, ty, ang);
    ASSERT(k0 >= 0 && k1 >= 0);
    ibpt_scene_desc_free(&d);
  }
  /* An unknown interpolation, times not increasing: refused with the part. */
  char *bad = strdup(gltf);
  char *p = strstr(bad, "CUBICSPLINE");
  memcpy(p, "CUBICSPLINX", 11);
  write_file("bad1.gltf", bad, strlen(bad));
  free(bad);
  snprintf(path, sizeof(path), "%s/bad1.gltf", g_tmp);
  ibpt_scene_frame_t fr = {1, 24};
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT(ibpt_scene_load_frame(path, &fr, &d, &diag) != 0);
  ASSERT_STR_CONTAINS(diag.msg, "animations[0].samplers[0]");
  ASSERT_STR_CONTAINS(diag.msg, "interpolation");
  const float back[2] = {2, 0};
  memcpy(bin + 9, back, sizeof(back));
  write_file("cubic.bin", bin, n * 4);
  snprintf(path, sizeof(path), "%s/cubic.gltf", g_tmp);
  ASSERT(ibpt_scene_load_frame(path, &fr, &d, &diag) != 0);
  ASSERT_STR_CONTAINS(diag.msg, "increasing");
}

#define KEY_SCENE(CAM)                                                                                  \
  "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 16, \"height\": 16}, \"camera\": " CAM ","     \
  " \"materials\": {\"w\": {\"type\": \"diffuse\", \"reflectance\": [0.5, 0.5, 0.5]}},"                 \
  " \"shapes\": [{\"type\": \"sphere\", \"center\": [0, 0, 0], \"radius\": 1, \"material\": \"w\"}]}"

static const char *const g_keys =
    KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"keyframes\": ["
              "{\"frame\": 1, \"origin\": [0, 0, 5], \"target\": [0, 0, 0], \"fov_y\": 40},"
              "{\"frame\": 5, \"origin\": [4, 0, 5], \"target\": [4, 1, 0], \"fov_y\": 60},"
              "{\"frame\": 7, \"origin\": [4, 0, 9], \"target\": [4, 1, 0]}], \"fov_y\": 30}");

static void test_camera_keyframes(void) {
  static const struct {
    int frame;
    double o[3], t[3], fov;
  } want[] = {{-3, {0, 0, 5}, {0, 0, 0}, 40}, {1, {0, 0, 5}, {0, 0, 0}, 40}, {2, {1, 0, 5}, {1, 0.25, 0}, 45},
              {3, {2, 0, 5}, {2, 0.5, 0}, 50}, {5, {4, 0, 5}, {4, 1, 0}, 60},  {6, {4, 0, 7}, {4, 1, 0}, 45},
              {7, {4, 0, 9}, {4, 1, 0}, 30},   {100, {4, 0, 9}, {4, 1, 0}, 30}};
  for (size_t i = 0; i < sizeof(want) / sizeof(want[0]); i++) {
    ibpt_scene_frame_t fr = {want[i].frame, 24};
    ibpt_scene_desc_t d;
    ibpt_diag_t diag = {{0}};
    int rc = ibpt_scene_parse_frame(g_keys, strlen(g_keys), NULL, &fr, &d, &diag);
    if (rc) fprintf(stderr, "%s\n", diag.msg);
    ASSERT_EQ_INT(rc, 0);
    for (int a = 0; a < 3; a++) {
      ASSERT_NEAR(d.camera.origin[a], want[i].o[a], 1e-6);
      ASSERT_NEAR(d.camera.target[a], want[i].t[a], 1e-6);
    }
    ASSERT_NEAR(d.camera.fov_y_degrees, want[i].fov, 1e-5);
    /* focus follows the interpolated view when not given */
    double l = 0;
    for (int a = 0; a < 3; a++) l += (want[i].t[a] - want[i].o[a]) * (want[i].t[a] - want[i].o[a]);
    ASSERT_NEAR(d.camera.focus_distance, sqrt(l), 1e-5);
    ibpt_buf_t blob = {0};
    ASSERT_EQ_INT(ibpt_scene_compile(&d, 0, 0, &blob, &diag), 0);
    ibpt_scene_blob_view_t v;
    ibpt_scene_blob_view(blob.base, &v);
    ASSERT_NEAR(v.header->camera.tan_half_h, tan(want[i].fov * 3.14159265358979323846 / 360.0), 1e-5);
    for (int a = 0; a < 3; a++) ASSERT_NEAR(v.header->camera.origin[a], want[i].o[a], 1e-6);
    free(blob.base);
    ibpt_scene_desc_free(&d);
  }
  /* No frame: the first key. */
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_parse(g_keys, strlen(g_keys), NULL, &d, &diag), 0);
  ASSERT_NEAR(d.camera.origin[0], 0, 0);
  ASSERT_NEAR(d.camera.fov_y_degrees, 40, 1e-6);
  ibpt_scene_desc_free(&d);
}

static void expect_error(const char *json, const ibpt_scene_frame_t *fr, const char *path, const char *reason) {
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  int rc = ibpt_scene_parse_frame(json, strlen(json), NULL, fr, &d, &diag);
  if (rc == 0 || !strstr(diag.msg, path) || !strstr(diag.msg, reason))
    fprintf(stderr, "rc %d, \"%s\"; want %s: ...%s\n", rc, diag.msg, path, reason);
  ASSERT(rc != 0);
  ASSERT_STR_CONTAINS(diag.msg, path);
  ASSERT_STR_CONTAINS(diag.msg, reason);
}

#define K1 "{\"frame\": 1, \"origin\": [0, 0, 5], \"target\": [0, 0, 0]}"
static void test_camera_keyframes_malformed(void) {
  ibpt_scene_frame_t f3 = {3, 24};
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": {}}"), NULL,
               "camera.keyframes", "must be an array");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": []}"), NULL,
               "camera.keyframes", "at least one");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": [7]}"), NULL,
               "camera.keyframes[0]", "must be an object");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": "
                         "[{\"origin\": [0, 0, 5], \"target\": [0, 0, 0]}]}"),
               NULL, "camera.keyframes[0]", "missing required key \"frame\"");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": "
                         "[{\"frame\": 1.5, \"origin\": [0, 0, 5], \"target\": [0, 0, 0]}]}"),
               NULL, "camera.keyframes[0].frame", "must be an integer");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": "
                         "[{\"frame\": 2000000, \"origin\": [0, 0, 5], \"target\": [0, 0, 0]}]}"),
               NULL, "camera.keyframes[0].frame", "must be an integer in");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": [" K1 "," K1
                         "]}"),
               NULL, "camera.keyframes[1].frame", "greater than the previous");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": "
                         "[{\"frame\": 1, \"origin\": [0, 0, 5], \"target\": [0, 0, 0], \"look\": 1}]}"),
               NULL, "camera.keyframes[0].look", "unknown key");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"keyframes\": [" K1 "]}"), NULL,
               "camera.keyframes[0]", "missing required key \"fov_y\"");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"origin\": [0, 0, 1], "
                         "\"keyframes\": [" K1 "]}"),
               NULL, "camera.origin", "cannot be given with");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": "
                         "[{\"frame\": 1, \"origin\": [0, 0, 5], \"target\": [0, 0, 5]}]}"),
               NULL, "camera.keyframes[0].target", "must differ from origin");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": "
                         "[{\"frame\": 1, \"origin\": [0, 0, 5], \"target\": [0, 9, 5]}]}"),
               NULL, "camera.keyframes[0]", "not parallel");
  expect_error(KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": "
                         "[{\"frame\": 1, \"origin\": [0, 0, 5], \"target\": [0, 0, 0], \"fov_y\": 180}]}"),
               NULL, "camera.keyframes[0].fov_y", "(0, 180)");
  /* Valid keys whose interpolated view meets the origin at frame 3 only. */
  const char *meet = KEY_SCENE("{\"type\": \"pinhole\", \"up\": [0, 1, 0], \"fov_y\": 40, \"keyframes\": ["
                               "{\"frame\": 1, \"origin\": [0, 0, 0], \"target\": [1, 0, 0]},"
                               "{\"frame\": 5, \"origin\": [0, 0, 0], \"target\": [-1, 0, 0]}]}");
  expect_error(meet, &f3, "at frame 3", "must differ from origin");
  ibpt_scene_frame_t f2 = {2, 24};
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_parse_frame(meet, strlen(meet), NULL, &f2, &d, &diag), 0);
  ibpt_scene_desc_free(&d);
  /* Frames and rates outside their ranges. */
  ibpt_scene_frame_t big = {IBPT_FRAME_MAX + 1, 24}, nofps = {1, 0};
  ASSERT_EQ_INT(ibpt_scene_parse_frame(g_keys, strlen(g_keys), NULL, &big, &d, &diag), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_scene_parse_frame(g_keys, strlen(g_keys), NULL, &nofps, &d, &diag), IBPT_EINVAL);
}

/* Frame ranges and per-frame names (base/frames.c). */
static void test_frame_ranges_and_paths(void) {
  int32_t a, b;
  ASSERT_EQ_INT(ibpt_frames_parse("1..4", &a, &b), 0);
  ASSERT(a == 1 && b == 4);
  ASSERT_EQ_INT(ibpt_frames_parse("-3..-1", &a, &b), 0);
  ASSERT(a == -3 && b == -1);
  ASSERT_EQ_INT(ibpt_frames_parse("7", &a, &b), 0);
  ASSERT(a == 7 && b == 7);
  static const char *const bad[] = {"", "..", "1..", "..4", "4..1", "01..4", "1..04", "-0", "+1", " 1", "1 ..2",
                                    "1...4", "1..2..3", "a..b", "1000001", "-1000001..0", "0x10", "99999999999"};
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    if (ibpt_frames_parse(bad[i], &a, &b) == 0) fprintf(stderr, "\"%s\" parsed\n", bad[i]);
    ASSERT_EQ_INT(ibpt_frames_parse(bad[i], &a, &b), IBPT_EINVAL);
  }
  char out[64];
  ASSERT_EQ_INT(ibpt_frame_path("out.####.exr", 7, out, sizeof(out)), 0);
  ASSERT(!strcmp(out, "out.0007.exr"));
  ASSERT_EQ_INT(ibpt_frame_path("d/f#.exr", 123, out, sizeof(out)), 0);
  ASSERT(!strcmp(out, "d/f123.exr"));
  ASSERT_EQ_INT(ibpt_frame_path("f.###.exr", -5, out, sizeof(out)), 0);
  ASSERT(!strcmp(out, "f.-005.exr"));
  ASSERT_EQ_INT(ibpt_frame_path("out.exr", 1, out, sizeof(out)), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_frame_path("a#b#.exr", 1, out, sizeof(out)), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_frame_path("##########.exr", 1, out, sizeof(out)), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_frame_path("####.exr", 1, out, 6), IBPT_ETOOBIG);
}

int main(void) {
  snprintf(g_dir, sizeof(g_dir), "%s/tests/data/gltf", test_source_dir());
  snprintf(g_tmp, sizeof(g_tmp), "/tmp/ibpt-test-anim-XXXXXX");
  ASSERT(mkdtemp(g_tmp) != NULL);
  printf("glTF frames against Blender\n");
  test_gltf_frames_match_blender();
  printf("CUBICSPLINE and slerp\n");
  test_gltf_cubic_and_slerp();
  printf("camera keyframes\n");
  test_camera_keyframes();
  printf("malformed keyframes\n");
  test_camera_keyframes_malformed();
  printf("frame ranges and paths\n");
  test_frame_ranges_and_paths();
  const char *files[] = {"cubic.gltf", "cubic.bin", "bad1.gltf"};
  for (size_t i = 0; i < 3; i++) {
    char p[512];
    snprintf(p, sizeof(p), "%s/%s", g_tmp, files[i]);
    unlink(p);
  }
  rmdir(g_tmp);
  printf("test_animation: all passed\n");
  return 0;
}
