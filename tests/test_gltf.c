/*
 * glTF 2.0 import: the files of tests/data/gltf, written by Blender's own
 * exporter (tools/make_gltf_scenes.py), against the values the same script
 * dumped from Blender (expected.json): geometry with node transforms and
 * one material per primitive, the camera, the punctual lights in ibpt's
 * units; warnings named once; every broken file an error naming the file
 * and the part; URI escapes refused; caps before allocation; "import" in
 * ibpt-scene/1 with a transform and a camera.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cjson/cJSON.h>

#include "../scene/internal.h"
#include "ibpt/scene.h"
#include "test_util.h"

static char g_dir[2048]; /* tests/data/gltf */

#define CAM_JSON ", \"camera\": {\"type\": \"pinhole\", \"origin\": [0, 0, 5], \"target\": [0, 0, 0], \"up\": [0, 1, 0], \"fov_y\": 40}"


static cJSON *load_expected(void) {
  char path[4096];
  snprintf(path, sizeof(path), "%s/expected.json", g_dir);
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

static double num(const cJSON *o, const char *k) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, k);
  ASSERT(cJSON_IsNumber(v));
  return v->valuedouble;
}

static void vec(const cJSON *o, const char *k, double out[3]) {
  const cJSON *a = cJSON_GetObjectItemCaseSensitive(o, k);
  ASSERT(cJSON_GetArraySize(a) == 3);
  for (int i = 0; i < 3; i++) out[i] = cJSON_GetArrayItem(a, i)->valuedouble;
}

static int load(const char *file, ibpt_scene_desc_t *d, ibpt_diag_t *diag) {
  char path[4096];
  snprintf(path, sizeof(path), "%s/%s", g_dir, file);
  return ibpt_scene_load(path, d, diag);
}

/* Triangles of the material named `label:mat`, their count and bounds,
 * minus `shift` on x. */
static void check_material_geometry(const ibpt_scene_desc_t *d, const char *label, const char *mat,
                                    const cJSON *e, double shift) {
  char name[512];
  snprintf(name, sizeof(name), "%s:%s", label, mat);
  long mi = -1;
  for (uint32_t m = 0; m < d->num_materials; m++)
    if (strcmp(d->material_names[m], name) == 0) mi = m;
  if (mi < 0) fprintf(stderr, "no material %s\n", name);
  ASSERT(mi >= 0);
  double lo[3] = {1e30, 1e30, 1e30}, hi[3] = {-1e30, -1e30, -1e30};
  int count = 0;
  for (uint32_t t = 0; t < d->num_triangles; t++) {
    if (d->triangles[t].material != (uint32_t)mi) continue;
    count++;
    for (int k = 0; k < 3; k++)
      for (int i = 0; i < 3; i++) {
        double v = d->triangles[t].v[k][i] - (i == 0 ? shift : 0.0);
        lo[i] = fmin(lo[i], v);
        hi[i] = fmax(hi[i], v);
      }
  }
  ASSERT_EQ_INT(count, (int)num(e, "triangles"));
  double emin[3], emax[3];
  vec(e, "min", emin);
  vec(e, "max", emax);
  for (int i = 0; i < 3; i++) {
    ASSERT_NEAR(lo[i], emin[i], 1e-4);
    ASSERT_NEAR(hi[i], emax[i], 1e-4);
  }
}

/* The PBR record of the material `label:name`. */
static const ibpt_desc_pbr_t *find_pbr(const ibpt_scene_desc_t *d, const char *label, const char *name) {
  char full[512];
  snprintf(full, sizeof(full), "%s:%s", label, name);
  for (uint32_t m = 0; m < d->num_materials; m++)
    if (strcmp(d->material_names[m], full) == 0) {
      ASSERT_EQ_INT((int)d->materials[m].type, (int)IBPT_MAT_PBR);
      ASSERT(d->materials[m].pbr < d->num_pbr);
      return &d->pbr[d->materials[m].pbr];
    }
  fprintf(stderr, "no material %s\n", full);
  ASSERT(0);
  return NULL;
}

/* Geometry, hierarchy and materials, for the .glb and the .gltf + .bin. */
static void test_gltf_geometry_matches_exporter(const cJSON *exp) {
  const char *files[] = {"scene.glb", "scene.gltf"};
  for (int f = 0; f < 2; f++) {
    ibpt_scene_desc_t d;
    ibpt_diag_t diag = {{0}};
    int err = load(files[f], &d, &diag);
    if (err) fprintf(stderr, "%s\n", diag.msg);
    ASSERT_EQ_INT(err, 0);
    int total = 0;
    const cJSON *objs = cJSON_GetObjectItemCaseSensitive(exp, "objects");
    for (const cJSON *o = objs->child; o; o = o->next)
      for (const cJSON *m = o->child; m; m = m->next) {
        check_material_geometry(&d, files[f], m->string, m, 0.0);
        total += (int)num(m, "triangles");
      }
    ASSERT_EQ_INT((int)d.num_triangles, total);
    /* Materials: Blender's Principled values, as glTF metallic-roughness. */
    const ibpt_desc_pbr_t *lamp = find_pbr(&d, files[f], "Lamp"), *gold = find_pbr(&d, files[f], "Gold");
    ASSERT_NEAR(lamp->emissive[0] * lamp->emissive_strength, 5.0, 1e-4);
    ASSERT_NEAR(lamp->emissive[1] * lamp->emissive_strength, 4.5, 1e-4);
    ASSERT_NEAR(gold->metallic, 1.0, 1e-6);
    ASSERT_NEAR(gold->roughness, 0.3, 1e-4);
    ASSERT_NEAR(gold->base_color[1], 0.78, 1e-4);
    ASSERT_NEAR(find_pbr(&d, files[f], "Red")->metallic, 0.0, 1e-6);
    ibpt_scene_desc_free(&d);
  }
}

static void test_gltf_camera(const cJSON *exp) {
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(load("scene.glb", &d, &diag), 0);
  const cJSON *c = cJSON_GetObjectItemCaseSensitive(exp, "camera");
  double o[3], f[3], u[3];
  vec(c, "origin", o);
  vec(c, "forward", f);
  vec(c, "up", u);
  for (int i = 0; i < 3; i++) {
    ASSERT_NEAR(d.camera.origin[i], o[i], 1e-4);
    ASSERT_NEAR(d.camera.target[i] - d.camera.origin[i], f[i], 1e-4);
    ASSERT_NEAR(d.camera.up[i], u[i], 1e-4);
  }
  ASSERT_NEAR(d.camera.fov_y_degrees, num(c, "yfov_degrees"), 1e-3);
  ASSERT_EQ_INT((int)d.width, 1024);
  ASSERT_EQ_INT((int)d.height, (int)lround(1024 / num(c, "aspect")));
  ibpt_scene_desc_free(&d);
  /* No camera in the file: a framing camera that sees the whole cube. */
  ASSERT_EQ_INT(load("nocamera.glb", &d, &diag), 0);
  ASSERT_NEAR(d.camera.target[2], 0.0, 1e-6);
  ASSERT(d.camera.origin[2] > 0.5f / tanf(20.0f * 3.14159265f / 180.0f));
  ASSERT_STR_CONTAINS(d.warnings, "no camera");
  ibpt_scene_desc_free(&d);
}

static void test_gltf_lights_units(const cJSON *exp) {
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(load("scene.gltf", &d, &diag), 0);
  const cJSON *ls = cJSON_GetObjectItemCaseSensitive(exp, "lights");
  ASSERT_EQ_INT((int)d.num_lights, cJSON_GetArraySize(ls));
  for (const cJSON *l = ls->child; l; l = l->next) {
    const char *type = cJSON_GetObjectItemCaseSensitive(l, "type")->valuestring;
    uint32_t want = !strcmp(type, "point") ? IBPT_LIGHT_POINT : !strcmp(type, "spot") ? IBPT_LIGHT_SPOT
                                                                                      : IBPT_LIGHT_DIRECTIONAL;
    const ibpt_desc_light_t *hit = NULL;
    for (uint32_t i = 0; i < d.num_lights; i++)
      if (d.lights[i].type == want) hit = &d.lights[i];
    ASSERT(hit != NULL);
    double p[3], dir[3], em[3];
    vec(l, "position", p);
    vec(l, "direction", dir);
    vec(l, "emission", em);
    for (int i = 0; i < 3; i++) {
      if (want != IBPT_LIGHT_DIRECTIONAL) ASSERT_NEAR(hit->pos[i], p[i], 1e-4);
      if (want != IBPT_LIGHT_POINT) ASSERT_NEAR(hit->dir[i], dir[i], 1e-4);
      /* Blender's exporter wrote candela (lux); the conversion back is
       * Blender's importer's: W/sr = cd / 683, W/m^2 = lux / 683. */
      ASSERT_NEAR(hit->emission[i], em[i], 1e-4 * em[i] + 1e-6);
    }
    if (want == IBPT_LIGHT_SPOT) {
      double outer = num(l, "outer_degrees") * 3.14159265358979 / 180.0;
      ASSERT_NEAR(hit->cos_outer, cos(outer), 1e-5);
      /* Blender exports its blend as the inner angle; spot_blend comes back. */
      ASSERT_NEAR(hit->cos_blend, (1.0 - cos(outer)) * num(l, "blend"), 1e-3);
    }
  }
  ibpt_scene_desc_free(&d);
}

static int count_in(const char *hay, const char *needle) {
  int n = 0;
  for (const char *p = hay; p && (p = strstr(p, needle)) != NULL; p++) n++;
  return n;
}

/* A textured material (the PNG a file next to the .gltf, or in a buffer
 * view of the .glb, with the exporter's tangents): the PNG decoded (4 x 4 checker, sRGB), the base
 * colour texture referenced with repeat wrap, UV set 0 as Blender wrote it. */
static void test_gltf_texture_and_uv(const char *file) {
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(load(file, &d, &diag), 0);
  ASSERT_EQ_INT((int)d.num_textures, 1);
  ASSERT_EQ_INT((int)d.textures[0].width, 4);
  ASSERT_EQ_INT((int)d.textures[0].height, 4);
  ASSERT_EQ_INT((int)d.textures[0].format, (int)IBPT_TEX_RGBA8_SRGB);
  const unsigned char *px = d.textures[0].texels;
  /* The checker: bright and dark texels side by side. */
  ASSERT(abs((int)px[0] - (int)px[4]) > 100);
  const ibpt_desc_pbr_t *p = find_pbr(&d, file, "Checker");
  ASSERT_EQ_INT((int)p->base_color_tex.texture, 0);
  ASSERT_EQ_INT((int)p->base_color_tex.wrap_s, (int)IBPT_WRAP_REPEAT);
  ASSERT_EQ_INT((int)d.num_triangles, 2);
  /* Blender's UV (u, v) is glTF's (u, 1 - v): the corner at Blender
   * (-1, -1) (glTF x = -1, z = 1) had UV (0, 0). */
  int seen = 0;
  for (uint32_t t = 0; t < d.num_triangles; t++) {
    ASSERT(d.triangles[t].has_uv);
    for (int k = 0; k < 3; k++)
      if (fabsf(d.triangles[t].v[k][0] + 1) < 1e-6f && fabsf(d.triangles[t].v[k][2] - 1) < 1e-6f) {
        ASSERT_NEAR(d.triangles[t].uv[k][0], 0.0, 1e-6);
        ASSERT_NEAR(d.triangles[t].uv[k][1], 1.0, 1e-6);
        seen++;
      }
  }
  ASSERT(seen >= 1);
  /* Tangents: textured.glb was exported with Blender's (u runs along +x);
   * textured.gltf without, so the kernels derive them from the UVs. */
  int want_tangents = strstr(file, ".glb") != NULL;
  for (uint32_t t = 0; t < d.num_triangles; t++) {
    ASSERT_EQ_INT(d.triangles[t].has_tangents, want_tangents);
    for (int k = 0; k < 3 && want_tangents; k++) {
      ASSERT_NEAR(d.triangles[t].tangent[k][0], 1.0, 1e-5);
      ASSERT_NEAR(d.triangles[t].tangent[k][1], 0.0, 1e-5);
      ASSERT_NEAR(d.triangles[t].tangent[k][2], 0.0, 1e-5);
      ASSERT_NEAR(fabsf(d.triangles[t].tangent[k][3]), 1.0, 0);
    }
  }
  ibpt_buf_t blob = {NULL, 0};
  ASSERT_EQ_INT(ibpt_scene_compile(&d, 8, 8, &blob, &diag), 0);
  ASSERT_EQ_INT(ibpt_scene_validate(blob.base, blob.len, &diag), 0);
  free(blob.base);
  ibpt_scene_desc_free(&d);
}

static void test_gltf_warnings_once(void) {
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(load("broken/unknown-ext.gltf", &d, &diag), 0);
  ASSERT_EQ_INT(count_in(d.warnings, "extension EXT_fancy_thing is not supported"), 1);
  ibpt_scene_desc_free(&d);
  /* textured.gltf has one camera: asking for camera 3 is an error. */
  const char *json = "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 8, \"height\": 8},"
                     " \"import\": [{\"file\": \"textured.gltf\"}, {\"file\": \"textured.gltf\", \"camera\": 3}]}";
  int err = ibpt_scene_parse(json, strlen(json), g_dir, &d, &diag);
  ASSERT(err != 0);
  ASSERT_STR_CONTAINS(diag.msg, "import[1]");
  ASSERT_STR_CONTAINS(diag.msg, "camera 3 asked for, the file has 1");
  /* The same model imported twice: each warning still once, material
   * names unique. */
  json = "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 8, \"height\": 8}" CAM_JSON
         ", \"import\": [{\"file\": \"broken/unknown-ext.gltf\"}, {\"file\": \"broken/unknown-ext.gltf\"}]}";
  err = ibpt_scene_parse(json, strlen(json), g_dir, &d, &diag);
  if (err) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(err, 0);
  ASSERT_EQ_INT(count_in(d.warnings, "extension EXT_fancy_thing is not supported"), 1);
  for (uint32_t a = 0; a < d.num_materials; a++)
    for (uint32_t b = a + 1; b < d.num_materials; b++) ASSERT(strcmp(d.material_names[a], d.material_names[b]) != 0);
  ibpt_scene_desc_free(&d);
}

static void test_gltf_broken_files_named(void) {
  static const struct {
    const char *file, *part, *reason;
  } cases[] = {
      {"broken/truncated.glb", "truncated.glb: header", "truncated"},
      {"broken/bad-accessor.gltf", "bad-accessor.gltf: accessors[0]", "exceed buffer view"},
      {"broken/bad-index.gltf", "bad-index.gltf: meshes[0].primitives[0].POSITION", "accessor index"},
      {"broken/missing-bin.gltf", "missing-bin.gltf: buffers[0]", "\"missing.bin\" is missing"},
      {"broken/uri-dotdot.gltf", "uri-dotdot.gltf: buffers[0]", "leaves the model's folder"},
      {"broken/uri-absolute.gltf", "uri-absolute.gltf: buffers[0]", "absolute path"},
      {"broken/uri-http.gltf", "uri-http.gltf: buffers[0]", "has a scheme"},
      {"broken/uri-escaped.gltf", "uri-escaped.gltf: buffers[0]", "bad %-escape"},
      {"broken/cycle.gltf", "cycle.gltf: nodes[0]", "appears twice"},
      {"broken/required-ext.gltf", "required-ext.gltf: extensionsRequired", "KHR_draco_mesh_compression"},
  };
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
    ibpt_scene_desc_t d;
    ibpt_diag_t diag = {{0}};
    int err = load(cases[i].file, &d, &diag);
    printf("  %s: %s\n", cases[i].file, diag.msg);
    ASSERT(err != 0);
    ASSERT_STR_CONTAINS(diag.msg, cases[i].part);
    ASSERT_STR_CONTAINS(diag.msg, cases[i].reason);
  }
}


/* An ibpt-scene/1 file with its own shape and an imported glTF. */
static void test_gltf_import_in_scene(const cJSON *exp) {
  const char *json =
      "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 16, \"height\": 12},"
      " \"materials\": {\"w\": {\"type\": \"diffuse\", \"reflectance\": [0.5, 0.5, 0.5]}},"
      " \"shapes\": [{\"type\": \"quad\", \"material\": \"w\", \"origin\": [0, -1, 0], \"edge_u\": [1, 0, 0],"
      " \"edge_v\": [0, 0, 1]}],"
      " \"environment\": {\"type\": \"constant\", \"radiance\": [0.1, 0.1, 0.1]},"
      " \"import\": [{\"file\": \"scene.glb\", \"transform\": {\"translate\": [10, 0, 0]}, \"camera\": \"Cam\"}]}";
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  int err = ibpt_scene_parse(json, strlen(json), g_dir, &d, &diag);
  if (err) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(err, 0);
  const cJSON *objs = cJSON_GetObjectItemCaseSensitive(exp, "objects");
  int total = 2;
  for (const cJSON *o = objs->child; o; o = o->next)
    for (const cJSON *m = o->child; m; m = m->next) {
      check_material_geometry(&d, "scene.glb", m->string, m, 10.0);
      total += (int)num(m, "triangles");
    }
  ASSERT_EQ_INT((int)d.num_triangles, total);
  double o[3];
  vec(cJSON_GetObjectItemCaseSensitive(exp, "camera"), "origin", o);
  ASSERT_NEAR(d.camera.origin[0], o[0] + 10.0, 1e-4);
  ASSERT_EQ_INT((int)d.num_lights, 3);
  ASSERT_EQ_INT((int)d.width, 16);
  ibpt_buf_t blob = {NULL, 0};
  ASSERT_EQ_INT(ibpt_scene_compile(&d, 0, 0, &blob, &diag), 0);
  ASSERT_EQ_INT(ibpt_scene_validate(blob.base, blob.len, &diag), 0);
  free(blob.base);
  ibpt_scene_desc_free(&d);

  static const struct {
    const char *import, *extra, *msg;
  } bad[] = {
      {"{\"file\": \"scene.glb\", \"colour\": 1}", CAM_JSON, "import[0]"},
      {"{\"file\": \"../gltf/scene.glb\"}", CAM_JSON, "\"..\""},
      {"{\"file\": \"/tmp/x.glb\"}", CAM_JSON, "absolute"},
      {"{\"file\": \"expected.json\"}", CAM_JSON, "must be a glTF 2.0 file"},
      {"{\"file\": \"scene.glb\", \"camera\": \"Nope\"}", "", "no camera (or camera node) is named \"Nope\""},
      {"{\"file\": \"scene.glb\", \"camera\": 7}", "", "camera 7 asked for"},
      {"{\"file\": \"scene.glb\", \"camera\": 0}",
       ", \"camera\": {\"type\": \"pinhole\", \"origin\": [0, 0, 5], \"target\": [0, 0, 0], \"up\": [0, 1, 0], "
       "\"fov_y\": 40}",
       "cannot be given when an import names"},
  };
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    char doc[2048];
    snprintf(doc, sizeof(doc),
             "{\"format\": \"ibpt-scene/1\", \"film\": {\"width\": 8, \"height\": 8}%s, \"import\": [%s]}",
             bad[i].extra, bad[i].import);
    err = ibpt_scene_parse(doc, strlen(doc), g_dir, &d, &diag);
    printf("  %s\n", diag.msg);
    ASSERT(err != 0);
    ASSERT_STR_CONTAINS(diag.msg, bad[i].msg);
  }
}

/* Caps checked from the JSON, before assimp or any large allocation. */
static void test_gltf_caps(void) {
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  ibpt_gltf_opts_t o = {&xf, NULL, -1, 0, NULL, NULL};
  ibpt_desc_camera_t cam;
  int has = 0;
  char why[IBPT_WHY_MAX];
  ibpt_scene_desc_t d;
  memset(&d, 0, sizeof(d));
  /* A strip of 17 M triangles from an accessor without a buffer view
   * (zeros, no bytes behind it): refused by count. */
  const char *big = "{\"asset\": {\"version\": \"2.0\"}, \"scenes\": [{\"nodes\": [0]}], \"nodes\": [{\"mesh\": 0}],"
                    " \"meshes\": [{\"primitives\": [{\"attributes\": {\"POSITION\": 0}, \"mode\": 5}]}],"
                    " \"accessors\": [{\"componentType\": 5126, \"type\": \"VEC3\", \"count\": 17000000}]}";
  int err = ibpt_gltf_load_memory("big.gltf", big, strlen(big), 0, NULL, 0, &o, &d, &cam, &has, why);
  printf("  %s\n", why);
  ASSERT_EQ_INT(err, IBPT_ETOOBIG);
  ASSERT_STR_CONTAINS(why, "IBPT_SCENE_MAX_TRIANGLES");
  ASSERT_EQ_INT((int)d.num_triangles, 0);
  /* One small mesh instanced by many nodes: the instances count. */
  char *many = malloc(16 << 20);
  ASSERT(many != NULL);
  size_t n = (size_t)sprintf(many, "{\"asset\": {\"version\": \"2.0\"}, \"scenes\": [{\"nodes\": [");
  for (int i = 0; i < 600000; i++) n += (size_t)sprintf(many + n, "%s%d", i ? "," : "", i);
  n += (size_t)sprintf(many + n, "]}], \"meshes\": [{\"primitives\": [{\"attributes\": {\"POSITION\": 0}}]}],"
                                  " \"accessors\": [{\"componentType\": 5126, \"type\": \"VEC3\", \"count\": 90}],"
                                  " \"nodes\": [");
  for (int i = 0; i < 600000; i++) n += (size_t)sprintf(many + n, "%s{\"mesh\": 0}", i ? "," : "");
  n += (size_t)sprintf(many + n, "]}");
  err = ibpt_gltf_load_memory("many.gltf", many, n, 0, NULL, 0, &o, &d, &cam, &has, why);
  printf("  %s\n", why);
  ASSERT_EQ_INT(err, IBPT_ETOOBIG);
  ASSERT_STR_CONTAINS(why, "all mesh instances");
  /* A chain of nodes deeper than the cap. */
  n = (size_t)sprintf(many, "{\"asset\": {\"version\": \"2.0\"}, \"scenes\": [{\"nodes\": [0]}], \"nodes\": [");
  for (int i = 0; i < 100; i++) n += (size_t)sprintf(many + n, "%s{\"children\": [%d]}", i ? "," : "", i + 1);
  n += (size_t)sprintf(many + n, ",{}]}");
  err = ibpt_gltf_load_memory("deep.gltf", many, n, 0, NULL, 0, &o, &d, &cam, &has, why);
  printf("  %s\n", why);
  ASSERT_EQ_INT(err, IBPT_ETOOBIG);
  ASSERT_STR_CONTAINS(why, "deeper than");
  free(many);
  /* A data: URI is read by assimp itself, but only up to a cap. */
  ibpt_scene_desc_free(&d);
}

int main(void) {
  snprintf(g_dir, sizeof(g_dir), "%s/tests/data/gltf", test_source_dir());
  cJSON *exp = load_expected();
  printf("geometry\n");
  test_gltf_geometry_matches_exporter(exp);
  printf("camera\n");
  test_gltf_camera(exp);
  printf("lights\n");
  test_gltf_lights_units(exp);
  printf("texture and uv\n");
  test_gltf_texture_and_uv("textured.gltf");
  test_gltf_texture_and_uv("textured.glb");
  printf("warnings\n");
  test_gltf_warnings_once();
  printf("broken files\n");
  test_gltf_broken_files_named();
  printf("import in a scene\n");
  test_gltf_import_in_scene(exp);
  printf("caps\n");
  test_gltf_caps();
  cJSON_Delete(exp);
  printf("test_gltf: all passed\n");
  return 0;
}
