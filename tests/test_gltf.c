/*
 * glTF 2.0 import: the files of tests/data/gltf, written by Blender's own
 * exporter (tools/make_gltf_scenes.py), against the values the same script
 * dumped from Blender (expected.json): geometry with node transforms and
 * one material per primitive, the camera, the punctual lights in ibpt's
 * units; warnings named once; every broken file an error naming the file
 * and the part; URI escapes refused; caps before allocation; "import" in
 * ibpt-scene/1 with a transform and a camera; the shapes assimp's reader
 * dereferenced unchecked, refused before it sees them.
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
  /* Points (no triangle) of 30 M vertices, twice: assimp would decode
   * them all; refused by the vertex count. */
  const char *points = "{\"asset\": {\"version\": \"2.0\"}, \"scenes\": [{\"nodes\": [0]}], \"nodes\": [{\"mesh\": 0}],"
                       " \"meshes\": [{\"primitives\": [{\"attributes\": {\"POSITION\": 0}, \"mode\": 0},"
                       " {\"attributes\": {\"POSITION\": 0}, \"mode\": 0}]}],"
                       " \"accessors\": [{\"componentType\": 5126, \"type\": \"VEC3\", \"count\": 30000000}]}";
  err = ibpt_gltf_load_memory("points.gltf", points, strlen(points), 0, NULL, 0, &o, &d, &cam, &has, why);
  printf("  %s\n", why);
  ASSERT_EQ_INT(err, IBPT_ETOOBIG);
  ASSERT_STR_CONTAINS(why, "points.gltf: meshes[0].primitives[1]: more than 50331648 vertices");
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

/*
 * The shapes that assimp 5.2's glTF reader dereferenced unchecked (found
 * by fuzz_gltf, or by reading its source), each refused with the file and
 * the part named before assimp sees a byte. The base model is one
 * triangle in a data: URI (positions 0,0,0 1,0,0 0,1,0; indices 0 1 2);
 * each case replaces top-level members of it.
 */
#define TRI_B64 "AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAAAAABAAIAAAA="
static const char *const tri_base =
    "{\"asset\": {\"version\": \"2.0\"}, \"scene\": 0, \"scenes\": [{\"nodes\": [0]}], \"nodes\": [{\"mesh\": 0}],"
    " \"meshes\": [{\"primitives\": [{\"attributes\": {\"POSITION\": 0}, \"indices\": 1}]}],"
    " \"accessors\": [{\"bufferView\": 0, \"componentType\": 5126, \"count\": 3, \"type\": \"VEC3\"},"
    " {\"bufferView\": 1, \"componentType\": 5123, \"count\": 3, \"type\": \"SCALAR\"}],"
    " \"bufferViews\": [{\"buffer\": 0, \"byteLength\": 36}, {\"buffer\": 0, \"byteOffset\": 36, \"byteLength\": 6}],"
    " \"buffers\": [{\"byteLength\": 44, \"uri\": \"data:application/octet-stream;base64," TRI_B64 "\"}]}";

/* Loads tri_base with the members of `patch` (a JSON object) replaced,
 * with the import options `o` (NULL: no camera wanted); returns the code,
 * the reason in why[], the camera in *cam and *has. */
static int load_patched_opts(const char *patch, const ibpt_gltf_opts_t *o, ibpt_scene_desc_t *d,
                             ibpt_desc_camera_t *cam, int *has, char *why) {
  cJSON *m = cJSON_Parse(tri_base), *p = cJSON_Parse(patch);
  ASSERT(m != NULL && p != NULL);
  for (cJSON *it = p->child; it; it = it->next) {
    cJSON_DeleteItemFromObjectCaseSensitive(m, it->string);
    cJSON_AddItemToObject(m, it->string, cJSON_Duplicate(it, 1));
  }
  char *text = cJSON_PrintUnformatted(m);
  ASSERT(text != NULL);
  /* IBPT_WRITE_GLTF_CORPUS=tests/fuzz/corpus/gltf writes each case as a
   * seed of fuzz_gltf. */
  static int seed;
  const char *dir = getenv("IBPT_WRITE_GLTF_CORPUS");
  if (dir != NULL) {
    char path[4096];
    snprintf(path, sizeof(path), "%s/shape-%02d.gltf", dir, seed++);
    FILE *f = fopen(path, "wb");
    ASSERT(f != NULL);
    fputs(text, f);
    fclose(f);
  }
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  ibpt_gltf_opts_t none = {&xf, NULL, -1, 0, NULL, NULL};
  *has = 0;
  memset(d, 0, sizeof(*d));
  why[0] = '\0';
  int err = ibpt_gltf_load_memory("tri.gltf", text, strlen(text), 0, NULL, 0, o ? o : &none, d, cam, has, why);
  free(text);
  cJSON_Delete(m);
  cJSON_Delete(p);
  return err;
}

static int load_patched(const char *patch, ibpt_scene_desc_t *d, char *why) {
  ibpt_desc_camera_t cam;
  int has;
  return load_patched_opts(patch, NULL, d, &cam, &has, why);
}

/* Loads the patched file `patch` with `o`: it must load and have a camera. */
static void load_camera_ok(const char *patch, ibpt_gltf_opts_t *o, ibpt_scene_desc_t *d, ibpt_desc_camera_t *cam) {
  int has;
  char why[IBPT_WHY_MAX];
  int err = load_patched_opts(patch, o, d, cam, &has, why);
  if (err) fprintf(stderr, "%s\n", why);
  ASSERT_EQ_INT(err, 0);
  ASSERT_EQ_INT(has, 1);
}

/* Loads `patch` with `o`: refused, the reason naming `part` and `reason`. */
static void load_camera_refused(const char *patch, ibpt_gltf_opts_t *o, const char *part, const char *reason) {
  ibpt_scene_desc_t d;
  ibpt_desc_camera_t cam;
  int has;
  char why[IBPT_WHY_MAX];
  ASSERT(load_patched_opts(patch, o, &d, &cam, &has, why) != 0);
  ASSERT_STR_CONTAINS(why, part);
  ASSERT_STR_CONTAINS(why, reason);
  ibpt_scene_desc_free(&d);
}

/*
 * A file whose first camera is orthographic (Blender exports them) renders
 * as its own scene from the first perspective camera, or a framing one when
 * it has none, each named in a warning; asked for by index, the
 * orthographic camera is an error naming it.
 */
static void test_gltf_orthographic_camera(void) {
#define CAMS_ORTHO_PERSP                                                                                         \
  "\"cameras\": [{\"type\": \"orthographic\", \"orthographic\": {\"xmag\": 1, \"ymag\": 1, \"zfar\": 10, " \
  "\"znear\": 0.1}}, {\"type\": \"perspective\", \"perspective\": {\"yfov\": 0.7}}]"
  const char *both = "{\"scenes\": [{\"nodes\": [0, 1, 2]}], \"nodes\": [{\"mesh\": 0}, {\"camera\": 0, "
                     "\"translation\": [0, 0, 5]}, {\"camera\": 1, \"translation\": [0, 0, 3]}], " CAMS_ORTHO_PERSP "}";
  const char *ortho = "{\"scenes\": [{\"nodes\": [0, 1]}], \"nodes\": [{\"mesh\": 0}, {\"camera\": 0, "
                      "\"translation\": [0, 0, 5]}], \"cameras\": [{\"type\": \"orthographic\", "
                      "\"orthographic\": {\"xmag\": 1, \"ymag\": 1, \"zfar\": 10, \"znear\": 0.1}}]}";
#undef CAMS_ORTHO_PERSP
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  ibpt_gltf_opts_t first = {&xf, NULL, -1, 1, NULL, NULL}, index0 = {&xf, NULL, 0, 0, NULL, NULL};
  ibpt_scene_desc_t d;
  ibpt_desc_camera_t cam;
  load_camera_ok(both, &first, &d, &cam);
  ASSERT_NEAR(cam.origin[2], 3.0, 1e-6); /* camera 1's node */
  ASSERT_NEAR(cam.fov_y_degrees, 0.7 * 180.0 / M_PI, 1e-4);
  ASSERT_EQ_INT(count_in(d.warnings, "cameras[0] (not perspective)"), 1);
  ASSERT_STR_CONTAINS(d.warnings, "cameras[1] is used");
  ibpt_scene_desc_free(&d);
  load_camera_ok(ortho, &first, &d, &cam);
  ASSERT_STR_CONTAINS(d.warnings, "no perspective camera that a node places (only those are supported); a framing camera");
  ibpt_scene_desc_free(&d);
  load_camera_refused(both, &index0, "cameras[0]", "only perspective cameras are supported (this one is \"orthographic\")");
}

/*
 * Class: a default camera that no node of the scene places (kept in the
 * file, or placed only by a node outside the scene) refused the whole
 * file, although a later camera is placed. The default is the first
 * perspective camera, in the order of `cameras`, that a node of the scene
 * places (not the first node's), the skipped ones named in a warning;
 * asked for by index, an unplaced camera is still an error naming it.
 */
static void test_gltf_unplaced_camera(void) {
#define PERSP(fov) "{\"type\": \"perspective\", \"perspective\": {\"yfov\": " fov "}}"
  /* cameras[0]: placed only by node 3, outside scenes[0]; cameras[1] at
   * z=3 and cameras[2] at z=7 (whose node comes first). */
  const char *file = "{\"scenes\": [{\"nodes\": [0, 1, 2]}], \"nodes\": [{\"mesh\": 0}, {\"camera\": 2, "
                     "\"translation\": [0, 0, 7]}, {\"camera\": 1, \"translation\": [0, 0, 3]}, {\"camera\": 0, "
                     "\"translation\": [0, 0, 9]}], \"cameras\": [" PERSP("0.5") ", " PERSP("0.7") ", " PERSP("0.9") "]}";
  const char *none = "{\"scenes\": [{\"nodes\": [0]}], \"nodes\": [{\"mesh\": 0}, {\"camera\": 0}], "
                     "\"cameras\": [" PERSP("0.5") "]}";
#undef PERSP
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  ibpt_gltf_opts_t first = {&xf, NULL, -1, 1, NULL, NULL}, index0 = {&xf, NULL, 0, 0, NULL, NULL};
  ibpt_scene_desc_t d;
  ibpt_desc_camera_t cam;
  load_camera_ok(file, &first, &d, &cam);
  ASSERT_NEAR(cam.origin[2], 3.0, 1e-6); /* camera 1's node */
  ASSERT_NEAR(cam.fov_y_degrees, 0.7 * 180.0 / M_PI, 1e-4);
  ASSERT_STR_CONTAINS(d.warnings, "cameras[1] is used, the first perspective camera a node places");
  ASSERT_EQ_INT(count_in(d.warnings, "cameras[0] (no node places it)"), 1);
  ibpt_scene_desc_free(&d);
  /* No camera placed: the framing camera, warned. */
  load_camera_ok(none, &first, &d, &cam);
  ASSERT_STR_CONTAINS(d.warnings, "no perspective camera is placed by a node of the scene (skipped: cameras[0]");
  ASSERT_STR_CONTAINS(d.warnings, "a framing camera looks along -z");
  ibpt_scene_desc_free(&d);
  load_camera_refused(file, &index0, "cameras[0]", "no node of the scene places this camera");
}

#define TEX_MAT "\"materials\": [{\"pbrMetallicRoughness\": {\"baseColorTexture\": {\"index\": 0}}}]"
#define TRI_MESH_MAT "\"meshes\": [{\"primitives\": [{\"attributes\": {\"POSITION\": 0}, \"indices\": 1, \"material\": 0}]}]"
#define SPARSE(extra) "\"accessors\": [{\"bufferView\": 0, \"componentType\": 5126, \"count\": 3, \"type\": \"VEC3\"," \
  " \"sparse\": " extra "}, {\"bufferView\": 1, \"componentType\": 5123, \"count\": 3, \"type\": \"SCALAR\"}]"

static void test_gltf_assimp_shapes_refused(void) {
  ibpt_scene_desc_t d;
  char why[IBPT_WHY_MAX];
  ASSERT_EQ_INT(load_patched("{}", &d, why), 0);
  ASSERT_EQ_INT((int)d.num_triangles, 1);
  ibpt_scene_desc_free(&d);
  static const struct {
    const char *shape, *patch, *part, *reason;
  } cases[] = {
      /* fuzz_gltf's segfault: strchr(mimeType, '/') + 1 handed to strcmp. */
      {"mimeType without a slash",
       "{\"images\": [{\"bufferView\": 1, \"mimeType\": \"image?png\"}], \"textures\": [{\"source\": 0}], " TEX_MAT
       ", " TRI_MESH_MAT "}",
       "tri.gltf: images[0]", "\"mimeType\" must be a MIME type"},
      {"mimeType not a string", "{\"images\": [{\"bufferView\": 1, \"mimeType\": 5}]}", "tri.gltf: images[0]",
       "mimeType"},
      {"image uri not a string", "{\"images\": [{\"uri\": 5}]}", "tri.gltf: images[0]", "\"uri\" must be a string"},
      {"array entry not an object", "{\"accessors\": [5]}", "tri.gltf: accessors[0]", "must be an object"},
      {"top-level member of the wrong type", "{\"skins\": {\"joints\": 1}}", "tri.gltf: skins", "must be an array"},
      {"extensions not an object", "{\"nodes\": [{\"mesh\": 0, \"extensions\": []}]}", "tri.gltf: nodes[0]",
       "\"extensions\" must be an object"},
      {"extensionsUsed entry not a string", "{\"extensionsUsed\": [5]}", "tri.gltf: extensionsUsed",
       "must be extension names"},
      {"asset not an object", "{\"asset\": []}", "tri.gltf: asset.version", "2.x"},
      {"light entry not an object", "{\"extensions\": {\"KHR_lights_punctual\": {\"lights\": [7]}}}",
       "tri.gltf: KHR_lights_punctual.lights[0]", "must be an object"},
      /* assimp's sparse patching read outside the view (a segfault). */
      {"sparse indices outside their view",
       "{" SPARSE("{\"count\": 1, \"indices\": {\"bufferView\": 1, \"componentType\": 5123, \"byteOffset\": 400000},"
                  " \"values\": {\"bufferView\": 0}}") "}",
       "tri.gltf: accessors[0].sparse", "exceed buffer view"},
      {"sparse count not a number", "{" SPARSE("{\"count\": \"x\"}") "}", "tri.gltf: accessors[0].sparse",
       "\"count\" must be an integer"},
      {"sparse index beyond the accessor's count",
       "{" SPARSE("{\"count\": 1, \"indices\": {\"bufferView\": 0, \"componentType\": 5125, \"byteOffset\": 12},"
                  " \"values\": {\"bufferView\": 0}}") "}",
       "tri.gltf: accessors[0].sparse", "indices: entry 0 is 1065353216, not below 3"},
      {"vertex index beyond the vertices",
       "{\"buffers\": [{\"byteLength\": 44, \"uri\": "
       "\"data:application/octet-stream;base64,AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAAAAABAAcAAAA=\"}]}",
       "tri.gltf: meshes[0].primitives[0].indices", "vertex index 2 is 7, not below 3"},
      {"data: URI with characters outside base64",
       "{\"buffers\": [{\"byteLength\": 44, \"uri\": "
       "\"data:application/octet-stream;base64,AAAA*AAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAAAAABAAIAAAA=\"}]}",
       "tri.gltf: buffers[0]", "character 4 is not base64"},
      {"TEXCOORD_0 of the wrong type",
       "{\"meshes\": [{\"primitives\": [{\"attributes\": {\"POSITION\": 0, \"TEXCOORD_0\": 1}, \"indices\": 1}]}]}",
       "tri.gltf: meshes[0].primitives[0].TEXCOORD_0", "must be of type VEC2"},
      {"TANGENT out of range",
       "{\"meshes\": [{\"primitives\": [{\"attributes\": {\"POSITION\": 0, \"TANGENT\": 9}, \"indices\": 1}]}]}",
       "tri.gltf: meshes[0].primitives[0].TANGENT", "accessor index below 2"},
      {"sampler member of the wrong type",
       "{\"samplers\": [{\"wrapS\": \"x\"}], \"images\": [{\"bufferView\": 1, \"mimeType\": \"image/png\"}],"
       " \"textures\": [{\"source\": 0, \"sampler\": 0}], " TEX_MAT ", " TRI_MESH_MAT "}",
       "tri.gltf: textures[0]", "\"wrapS\" must be an integer"},
      {"texture index out of range", "{" TEX_MAT ", " TRI_MESH_MAT "}", "tri.gltf: materials[0].baseColorTexture",
       "\"index\" refers to an entry of an array that is empty or missing"},
  };
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
    int err = load_patched(cases[i].patch, &d, why);
    printf("  %s: %s\n", cases[i].shape, why);
    ASSERT(err != 0);
    ASSERT_STR_CONTAINS(why, cases[i].part);
    ASSERT_STR_CONTAINS(why, cases[i].reason);
    ibpt_scene_desc_free(&d);
  }
  /* What assimp is given is the model rewritten from the checked JSON:
   * members that only assimp would read (a skin's joints, an animation,
   * an unknown extension's object, a primitive's extra attributes) never
   * reach it, so they cannot make it fail; the geometry is unchanged. */
  const char *unread =
      "{\"nodes\": [{\"mesh\": 0, \"skin\": 0}], \"skins\": [{\"joints\": [5]}],"
      " \"meshes\": [{\"weights\": \"x\", \"primitives\": [{\"attributes\": {\"POSITION\": 0, \"COLOR_0\": 9},"
      " \"indices\": 1, \"extensions\": {\"KHR_draco_mesh_compression\": {\"bufferView\": 9}}}]}],"
      " \"extensionsUsed\": [\"KHR_draco_mesh_compression\"]}";
  int err = load_patched(unread, &d, why);
  printf("  members assimp would read: %s\n", err ? why : "accepted");
  ASSERT_EQ_INT(err, 0);
  ASSERT_EQ_INT((int)d.num_triangles, 1);
  ASSERT_NEAR(d.triangles[0].v[1][0], 1.0, 0.0);
  ASSERT_NEAR(d.triangles[0].v[2][1], 1.0, 0.0);
  ibpt_scene_desc_free(&d);
}

/* sRGB code to linear, in double (IEC 61966-2-1). */
static double srgb_to_linear(int code) {
  double c = code / 255.0;
  return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4);
}

/*
 * An emissive texture from Blender (emissive.glb: a 1.2 x 0.6 lamp quad
 * facing down, Emission from a 2 x 1 image, strength 8, repeat wrap):
 * the material keeps the texture (sRGB) and the strength, and its two
 * triangles compile to textured emitters whose peak is the strength times
 * the brighter texel and whose power (their share of the total) is 2 pi A
 * (doubleSided: both faces emit) times the luminance of the texture's mean (the bilinear filter over a
 * repeating period averages the texels), within the quadrature and the
 * cells' floors (1%).
 */
static void test_gltf_emissive_texture(void) {
  const char *file = "emissive.glb";
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(load(file, &d, &diag), 0);
  const ibpt_desc_pbr_t *p = find_pbr(&d, file, "TexLamp");
  ASSERT(p->emissive_tex.texture != IBPT_NO_INDEX);
  ASSERT_NEAR(p->emissive_strength, 8.0, 1e-6);
  /* doubleSided: true, double-sided lighting: both faces emit. */
  ASSERT_EQ_INT(p->double_sided, 1);
  ASSERT_EQ_INT(p->emissive_two_sided, 1);
  ASSERT_EQ_INT((int)p->emissive_tex.wrap_s, (int)IBPT_WRAP_REPEAT);
  const ibpt_desc_texture_t *tx = &d.textures[p->emissive_tex.texture];
  ASSERT(tx->width == 2 && tx->height == 1 && tx->format == IBPT_TEX_RGBA8_SRGB);
  const unsigned char *px = tx->texels;
  ASSERT(px[0] > 200 && px[4] == 0 && px[5] == 0 && px[6] == 0);
  double mean[3], peak = 0;
  for (int c = 0; c < 3; c++) {
    double a = srgb_to_linear(px[c]), b = srgb_to_linear(px[4 + c]);
    mean[c] = p->emissive[c] * p->emissive_strength * 0.5 * (a + b);
    peak = fmax(peak, p->emissive[c] * p->emissive_strength * fmax(a, b));
  }
  ibpt_buf_t blob = {NULL, 0};
  ASSERT_EQ_INT(ibpt_scene_compile(&d, 8, 8, &blob, &diag), 0);
  ASSERT_EQ_INT(ibpt_scene_validate(blob.base, blob.len, &diag), 0);
  ibpt_scene_blob_view_t v;
  ibpt_scene_blob_view(blob.base, &v);
  double share = 0, area = 0;
  int textured = 0;
  for (uint32_t i = 0; i < v.header->num_lights; i++) {
    const ibpt_light_t *l = &v.lights[i];
    if (l->cells < 2) continue;
    textured++;
    share += l->pdf_select;
    area += l->area;
    ASSERT_NEAR(l->peak, peak, 1e-4 * peak);
    ASSERT_EQ_INT((int)l->flags, (int)IBPT_LIGHT_FLAG_TWO_SIDED);
    const ibpt_triangle_t *t = &v.triangles[l->prim];
    ASSERT(t->e1[2] * t->e2[0] - t->e1[0] * t->e2[2] < 0); /* facing down (-y) */
  }
  ASSERT_EQ_INT(textured, 2);
  ASSERT_NEAR(area, 0.72, 1e-5);
  double lum = 0.2126 * mean[0] + 0.7152 * mean[1] + 0.0722 * mean[2];
  double power = share * v.header->total_power, want = 2 * M_PI * area * lum;
  printf("  emissive texture: lamp power %.4f, 2 pi A Y(mean texel) (two faces) %.4f\n", power, want);
  ASSERT_NEAR(power, want, 0.01 * want);
  free(blob.base);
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
  printf("emissive texture\n");
  test_gltf_emissive_texture();
  printf("warnings\n");
  test_gltf_warnings_once();
  printf("broken files\n");
  test_gltf_broken_files_named();
  printf("import in a scene\n");
  test_gltf_import_in_scene(exp);
  printf("shapes assimp dereferenced\n");
  test_gltf_assimp_shapes_refused();
  printf("caps\n");
  test_gltf_caps();
  printf("orthographic camera\n");
  test_gltf_orthographic_camera();
  test_gltf_unplaced_camera();
  cJSON_Delete(exp);
  printf("test_gltf: all passed\n");
  return 0;
}
