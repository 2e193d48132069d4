/*
 * Tests of the `ibpt-scene/1` reader: every scene in scenes/ and in the
 * shared scenes folder loads with the expected counts; a table of
 * malformed scenes is refused with the expected code, JSON path and
 * reason; quads, transformed meshes and camera defaults come out with the
 * right geometry; caps are enforced.
 */
#include <dirent.h>
#include <math.h>
#include <errno.h>
#include <fcntl.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ibpt/scene.h"
#include "test_util.h"

/* Folders the test uses are at most TEST_DIR_MAX bytes, so that a folder
 * plus a file name always fits TEST_PATH_MAX. */
#define TEST_DIR_MAX 2048
#define TEST_PATH_MAX 4096

static char g_data_dir[TEST_DIR_MAX]; /* tests/data in the source tree */
static char g_tmp_dir[TEST_DIR_MAX];  /* a fresh temporary folder */

/* Returns a malloc'ed copy of `s` with every ' turned into ", so that the
 * JSON in the tables below reads without backslashes. */
static char *dq(const char *s) {
  size_t n = strlen(s);
  char *out = malloc(n + 1);
  ASSERT(out != NULL);
  for (size_t i = 0; i <= n; i++) out[i] = s[i] == '\'' ? '"' : s[i];
  return out;
}

static void write_file(const char *dir, const char *name, const char *text) {
  char path[TEST_PATH_MAX];
  snprintf(path, sizeof(path), "%s/%s", dir, name);
  FILE *f = fopen(path, "wb");
  ASSERT(f != NULL);
  ASSERT(fwrite(text, 1, strlen(text), f) == strlen(text));
  ASSERT(fclose(f) == 0);
}

static void remove_file(const char *dir, const char *name) {
  char path[TEST_PATH_MAX];
  snprintf(path, sizeof(path), "%s/%s", dir, name);
  ASSERT(remove(path) == 0);
}

static int desc_is_zero(const ibpt_scene_desc_t *d) {
  return d->materials == NULL && d->material_names == NULL &&
         d->triangles == NULL && d->spheres == NULL &&
         d->num_triangles == 0 && d->num_spheres == 0 &&
         d->num_materials == 0 && d->lights == NULL && d->num_lights == 0 &&
         d->env.rgb == NULL && d->env.type == IBPT_ENV_NONE;
}

/* ---- (a) Scene files ---- */

typedef struct {
  const char *file;
  uint32_t triangles, spheres, materials, width, height, max_depth;
  float aperture;
} expect_t;

static const expect_t project_expect[] = {
    {"cornell-caustic.json", 12, 2, 6, 128, 128, 16, 0.02f},
    {"furnace.json", 8, 5, 4, 64, 64, 1024, 0.04f},
    {"pinhole-furnace.json", 8, 5, 4, 64, 64, 1024, 0.0f},
    {"demo.json", 12 + 20, 2, 7, 256, 256, 32, 0.01f},
};

static const expect_t shared_expect[] = {
    {"cornell-glass.json", 12, 2, 6, 256, 256, 32, 0.02f},
    {"furnace.json", 8, 4, 4, 128, 128, 1024, 0.05f},
    /* Two wine glasses and three quads (table, wall, light). */
    {"glasses.json", 2 * 5376 + 3 * 2, 0, 4, 320, 240, 32, 0.01f},
};

static int cmp_str(const void *a, const void *b) {
  return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Checks what every valid scene must satisfy; returns its light count. */
static int check_sane(const ibpt_scene_desc_t *d) {
  ASSERT(d->width >= 1 && d->width <= IBPT_FILM_MAX);
  ASSERT(d->height >= 1 && d->height <= IBPT_FILM_MAX);
  ASSERT(d->max_depth >= 1);
  ASSERT(d->num_materials >= 1);
  ASSERT(d->num_triangles + d->num_spheres >= 1);
  ASSERT(d->camera.fov_y_degrees > 0 && d->camera.fov_y_degrees < 180);
  ASSERT(d->camera.focus_distance > 0);
  ASSERT(d->camera.aperture_radius >= 0);
  int lights = 0;
  for (uint32_t i = 0; i < d->num_triangles; i++) {
    const ibpt_desc_triangle_t *t = &d->triangles[i];
    ASSERT(t->material < d->num_materials);
    lights += t->emissive;
    for (int k = 0; k < 3; k++)
      for (int j = 0; j < 3; j++) ASSERT(isfinite(t->v[k][j]));
    if (t->has_normals)
      for (int k = 0; k < 3; k++) {
        const float *n = t->n[k];
        ASSERT_NEAR(n[0] * n[0] + n[1] * n[1] + n[2] * n[2], 1.0, 1e-5);
      }
  }
  for (uint32_t i = 0; i < d->num_spheres; i++) {
    ASSERT(d->spheres[i].material < d->num_materials);
    ASSERT(d->spheres[i].radius > 0);
    lights += d->spheres[i].emissive;
  }
  return lights;
}

/* Loads every *.json in `dir`; `exp` lists the files with known counts. */
static int load_folder(const char *dir, const expect_t *exp, size_t nexp) {
  DIR *dh = opendir(dir);
  if (dh == NULL) return -1;
  char *names[256];
  size_t n = 0;
  struct dirent *e;
  while ((e = readdir(dh)) != NULL) {
    size_t len = strlen(e->d_name);
    if (len > 5 && strcmp(e->d_name + len - 5, ".json") == 0) {
      ASSERT(n < sizeof(names) / sizeof(names[0]));
      names[n] = strdup(e->d_name);
      ASSERT(names[n] != NULL);
      n++;
    }
  }
  closedir(dh);
  qsort(names, n, sizeof(names[0]), cmp_str);
  size_t matched = 0;
  for (size_t i = 0; i < n; i++) {
    char path[TEST_PATH_MAX];
    snprintf(path, sizeof(path), "%s/%s", dir, names[i]);
    ibpt_scene_desc_t d;
    ibpt_diag_t diag;
    int rc = ibpt_scene_load(path, &d, &diag);
    if (rc != 0) fprintf(stderr, "%s: %s\n", path, diag.msg);
    ASSERT_EQ_INT(rc, 0);
    int lights = check_sane(&d);
    for (size_t k = 0; k < nexp; k++) {
      if (strcmp(exp[k].file, names[i]) != 0) continue;
      matched++;
      ASSERT(lights >= 1);
      ASSERT_EQ_INT(d.num_triangles, exp[k].triangles);
      ASSERT_EQ_INT(d.num_spheres, exp[k].spheres);
      ASSERT_EQ_INT(d.num_materials, exp[k].materials);
      ASSERT_EQ_INT(d.width, exp[k].width);
      ASSERT_EQ_INT(d.height, exp[k].height);
      ASSERT_EQ_INT(d.max_depth, exp[k].max_depth);
      ASSERT_NEAR(d.camera.aperture_radius, exp[k].aperture, 1e-7);
    }
    printf("  %s: %u triangles, %u spheres, %u materials\n", path,
           d.num_triangles, d.num_spheres, d.num_materials);
    ibpt_scene_desc_free(&d);
    free(names[i]);
  }
  ASSERT_EQ_INT(matched, nexp);
  return (int)n;
}

static void test_scene_files(void) {
  char dir[TEST_PATH_MAX];
  snprintf(dir, sizeof(dir), "%s/scenes", test_source_dir());
  int n = load_folder(dir, project_expect,
                      sizeof(project_expect) / sizeof(project_expect[0]));
  ASSERT(n >= 4);
}

/* The reference scenes of ../shared: a case of its own (`test_scene
 * shared`), reported as skipped where that folder is missing. */
static void test_shared_scene_files(void) {
  char dir[TEST_PATH_MAX];
  snprintf(dir, sizeof(dir), "%s/scenes", test_shared_dir());
  struct stat st;
  if (stat(dir, &st) != 0 || !S_ISDIR(st.st_mode)) {
    char why[TEST_PATH_MAX + 64];
    snprintf(why, sizeof(why), "shared scenes folder %s not found", dir);
    test_skip(why);
  }
  int n = load_folder(dir, shared_expect,
                  sizeof(shared_expect) / sizeof(shared_expect[0]));
  ASSERT(n >= 3);
}

/* ---- (b) Malformed scenes ---- */

enum { BASE_NONE, BASE_DATA, BASE_TMP };

typedef struct {
  const char *json; /* ' stands for " */
  int base;
  int rc;
  const char *path;   /* the message starts with "<path>: " */
  const char *reason; /* and contains this */
} bad_t;

#define HEAD "{'format':'ibpt-scene/1',"
#define FILM "'film':{'width':8,'height':8}"
#define CAM_BODY "'origin':[0,1,4],'target':[0,1,0],'up':[0,1,0],'fov_y':40"
#define CAM "'camera':{'type':'thinlens'," CAM_BODY "}"
#define WHITE "'white':{'type':'diffuse','reflectance':[0.5,0.5,0.5]}"
#define MATS "'materials':{" WHITE "}"
#define QUAD                                                        \
  "{'type':'quad','material':'white','origin':[0,0,0],'edge_u':[1,0,0]," \
  "'edge_v':[0,0,-1]}"
#define SHAPES(...) "'shapes':[" __VA_ARGS__ "]"
#define SCENE(film, cam, mats, shapes) HEAD film "," cam "," mats "," shapes "}"
/* A valid scene with one extra shape (after a good quad). */
#define WITH_SHAPE(s) SCENE(FILM, CAM, MATS, SHAPES(s))
#define WITH_CAM(body) SCENE(FILM, "'camera':{" body "}", MATS, SHAPES(QUAD))
#define WITH_MAT(m) SCENE(FILM, CAM, "'materials':{" WHITE "," m "}", SHAPES(QUAD))
#define MESH(file, extra) \
  "{'type':'mesh','material':'white','file':'" file "'" extra "}"
#define TMESH(t) MESH("tetra.obj", ",'transform':" t)

/* A valid scene with a "lights" array or an "environment". */
#define WITH_LIGHT(l) HEAD FILM "," CAM "," MATS "," SHAPES(QUAD) ",'lights':[" l "]}"
#define WITH_ENV(e) HEAD FILM "," CAM "," MATS "," SHAPES(QUAD) ",'environment':" e "}"
#define SPOT(extra) \
  "{'type':'spot','position':[0,1,0],'direction':[0,-1,0],'intensity':[1,1,1]" extra "}"

static const bad_t bad_cases[] = {
    /* Not JSON. */
    {"{'format':'ibpt-scene/1','film':{'width':8", BASE_NONE, IBPT_EPARSE,
     "(root)", "unexpected end of input"},
    {"{'format' 'ibpt-scene/1'}", BASE_NONE, IBPT_EPARSE, "(root)",
     "invalid JSON at byte 10 (line 1, column 11)"},
    {SCENE(FILM, CAM, MATS, SHAPES(QUAD)) " {}", BASE_NONE, IBPT_EPARSE,
     "(root)", "unexpected data after the top-level value"},
    {"", BASE_NONE, IBPT_EPARSE, "(root)", "empty input"},
    {"{'format':'ibpt-scene/1','film':{'width':NaN}}", BASE_NONE,
     IBPT_EPARSE, "(root)", "invalid JSON"},
    /* The top level. */
    {"[1, 2]", BASE_NONE, IBPT_ESCENE, "(root)",
     "must be an object (got an array)"},
    {"{'film':{}}", BASE_NONE, IBPT_ESCENE, "(root)",
     "missing required key \"format\""},
    {"{'format':'ibpt-scene/2'}", BASE_NONE, IBPT_ESCENE, "format",
     "must be \"ibpt-scene/1\" (got \"ibpt-scene/2\")"},
    {"{'format':1}", BASE_NONE, IBPT_ESCENE, "format",
     "must be the string \"ibpt-scene/1\" (got a number)"},
    {HEAD "'extra':1," FILM "," CAM "," MATS "," SHAPES(QUAD) "}", BASE_NONE,
     IBPT_ESCENE, "extra", "unknown key (a scene takes: format, name"},
    {HEAD "'a b':1}", BASE_NONE, IBPT_ESCENE, "[\"a b\"]", "unknown key"},
    {HEAD CAM "," MATS "," SHAPES(QUAD) "}", BASE_NONE, IBPT_ESCENE, "(root)",
     "missing required key \"film\""},
    {HEAD FILM "," CAM "," MATS "}", BASE_NONE, IBPT_ESCENE, "(root)",
     "missing required key \"shapes\""},
    {HEAD "'name':7," FILM "," CAM "," MATS "," SHAPES(QUAD) "}", BASE_NONE,
     IBPT_ESCENE, "name", "must be a string (got a number)"},
    /* film */
    {SCENE("'film':{'height':8}", CAM, MATS, SHAPES(QUAD)), BASE_NONE,
     IBPT_ESCENE, "film", "missing required key \"width\""},
    {SCENE("'film':[8,8]", CAM, MATS, SHAPES(QUAD)), BASE_NONE, IBPT_ESCENE,
     "film", "must be an object (got an array)"},
    {SCENE("'film':{'width':0,'height':8}", CAM, MATS, SHAPES(QUAD)),
     BASE_NONE, IBPT_ESCENE, "film.width", "must be in [1, 16384]"},
    {SCENE("'film':{'width':8,'height':16385}", CAM, MATS, SHAPES(QUAD)),
     BASE_NONE, IBPT_ESCENE, "film.height", "must be in [1, 16384]"},
    {SCENE("'film':{'width':8.5,'height':8}", CAM, MATS, SHAPES(QUAD)),
     BASE_NONE, IBPT_ESCENE, "film.width", "must be an integer"},
    {SCENE("'film':{'width':'8','height':8}", CAM, MATS, SHAPES(QUAD)),
     BASE_NONE, IBPT_ESCENE, "film.width", "must be an integer (got a string)"},
    {SCENE("'film':{'width':1e999,'height':8}", CAM, MATS, SHAPES(QUAD)),
     BASE_NONE, IBPT_ESCENE, "film.width", "must be finite"},
    {SCENE("'film':{'width':8,'height':8,'depth':1}", CAM, MATS, SHAPES(QUAD)),
     BASE_NONE, IBPT_ESCENE, "film.depth", "unknown key"},
    /* camera */
    {WITH_CAM("'type':'thinlens'," CAM_BODY ",'fov':40"), BASE_NONE,
     IBPT_ESCENE, "camera.fov", "unknown key (camera takes: type, origin"},
    {WITH_CAM("'type':'ortho'," CAM_BODY), BASE_NONE, IBPT_ESCENE,
     "camera.type", "unknown camera type \"ortho\""},
    {WITH_CAM(CAM_BODY), BASE_NONE, IBPT_ESCENE, "camera",
     "missing required key \"type\""},
    {WITH_CAM("'type':'thinlens','origin':[0,1,4],'target':[0,1,0],'up':[0,"
              "1,0],'fov_y':180"),
     BASE_NONE, IBPT_ESCENE, "camera.fov_y", "must be in (0, 180)"},
    {WITH_CAM("'type':'thinlens','origin':[0,1,4],'target':[0,1,0],'up':[0,"
              "1,0],'fov_y':0"),
     BASE_NONE, IBPT_ESCENE, "camera.fov_y", "must be in (0, 180)"},
    {WITH_CAM("'type':'thinlens','origin':[0,1,4],'target':[0,1,0],'up':[0,"
              "1,0],'fov_y':179.999999999"),
     BASE_NONE, IBPT_ESCENE, "camera.fov_y", "must be in (0, 180)"},
    {WITH_CAM("'type':'thinlens','origin':[0,1,4],'target':[0,1,4],'up':[0,"
              "1,0],'fov_y':40"),
     BASE_NONE, IBPT_ESCENE, "camera.target", "must differ from origin"},
    {WITH_CAM("'type':'thinlens','origin':[0,1,4],'target':[0,1,0],'up':[0,"
              "0,-2],'fov_y':40"),
     BASE_NONE, IBPT_ESCENE, "camera.up",
     "must be nonzero and not parallel to the view direction"},
    {WITH_CAM("'type':'thinlens','origin':[0,1,4],'target':[0,1,0],'up':[0,"
              "0,0],'fov_y':40"),
     BASE_NONE, IBPT_ESCENE, "camera.up", "must be nonzero"},
    {WITH_CAM("'type':'thinlens','origin':[0,1],'target':[0,1,0],'up':[0,1,"
              "0],'fov_y':40"),
     BASE_NONE, IBPT_ESCENE, "camera.origin",
     "must be an array of 3 numbers (got 2 elements)"},
    {WITH_CAM("'type':'thinlens','origin':[0,'1',4],'target':[0,1,0],'up':"
              "[0,1,0],'fov_y':40"),
     BASE_NONE, IBPT_ESCENE, "camera.origin[1]",
     "must be a number (got a string)"},
    {WITH_CAM("'type':'thinlens','origin':[0,1e999,4],'target':[0,1,0],'up':"
              "[0,1,0],'fov_y':40"),
     BASE_NONE, IBPT_ESCENE, "camera.origin[1]", "must be finite"},
    {WITH_CAM("'type':'thinlens','origin':[0,-1e999,4],'target':[0,1,0],"
              "'up':[0,1,0],'fov_y':40"),
     BASE_NONE, IBPT_ESCENE, "camera.origin[1]", "must be finite"},
    {WITH_CAM("'type':'thinlens','origin':[0,1e19,4],'target':[0,1,0],'up':"
              "[0,1,0],'fov_y':40"),
     BASE_NONE, IBPT_ESCENE, "camera.origin[1]",
     "magnitude must be at most 1e+18"},
    {WITH_CAM("'type':'thinlens'," CAM_BODY ",'aperture_radius':-0.1"),
     BASE_NONE, IBPT_ESCENE, "camera.aperture_radius", "must be >= 0"},
    {WITH_CAM("'type':'pinhole'," CAM_BODY ",'aperture_radius':0.1"),
     BASE_NONE, IBPT_ESCENE, "camera.aperture_radius",
     "must be absent or 0 for a pinhole camera"},
    {WITH_CAM("'type':'thinlens'," CAM_BODY ",'focus_distance':0"), BASE_NONE,
     IBPT_ESCENE, "camera.focus_distance", "must be > 0"},
    /* render */
    {HEAD FILM "," CAM ",'render':{'max_depth':0}," MATS "," SHAPES(QUAD) "}",
     BASE_NONE, IBPT_ESCENE, "render.max_depth", "must be in [1, 65536]"},
    {HEAD FILM "," CAM ",'render':{'rr_depth':-1}," MATS "," SHAPES(QUAD) "}",
     BASE_NONE, IBPT_ESCENE, "render.rr_depth", "must be in [0, 65536]"},
    {HEAD FILM "," CAM ",'render':{'spp':8}," MATS "," SHAPES(QUAD) "}",
     BASE_NONE, IBPT_ESCENE, "render.spp", "unknown key"},
    /* materials */
    {WITH_MAT("'glass':{'type':'glas','ior':1.5}"), BASE_NONE, IBPT_ESCENE,
     "materials.glass.type", "unknown material type \"glas\""},
    /* The glTF PBR material: keys, ranges, modes, textures. */
    {WITH_MAT("'p':{'type':'pbr','sheen':1}"), BASE_NONE, IBPT_ESCENE, "materials.p.sheen",
     "unknown key (a pbr material takes"},
    {WITH_MAT("'p':{'type':'pbr','metallic':1.5}"), BASE_NONE, IBPT_ESCENE,
     "materials.p.metallic", "must be in [0, 1]"},
    {WITH_MAT("'p':{'type':'pbr','ior':0.5}"), BASE_NONE, IBPT_ESCENE, "materials.p.ior",
     "must be in [1, 10]"},
    {WITH_MAT("'p':{'type':'pbr','base_color':[1,1,1,2]}"), BASE_NONE, IBPT_ESCENE,
     "materials.p.base_color", "must be in [0, 1]"},
    {WITH_MAT("'p':{'type':'pbr','alpha_mode':'cutout'}"), BASE_NONE, IBPT_ESCENE,
     "materials.p.alpha_mode", "must be \"opaque\""},
    {WITH_MAT("'p':{'type':'pbr','double_sided':1}"), BASE_NONE, IBPT_ESCENE,
     "materials.p.double_sided", "must be a boolean"},
    {WITH_MAT("'p':{'type':'pbr','emissive_two_sided':'yes'}"), BASE_NONE, IBPT_ESCENE,
     "materials.p.emissive_two_sided", "must be a boolean"},
    {WITH_MAT("'p':{'type':'pbr','base_color_texture':'sky.exr'}"), BASE_NONE, IBPT_ESCENE,
     "materials.p.base_color_texture.file", "no base directory"},
    {WITH_MAT("'p':{'type':'pbr','base_color_texture':'tetra.obj'}"), BASE_DATA, IBPT_ESCENE,
     "materials.p.base_color_texture.file", "expected a .png, .jpg"},
    {WITH_MAT("'p':{'type':'pbr','normal_texture':'../sky.png'}"), BASE_DATA, IBPT_ESCENE,
     "materials.p.normal_texture.file", "must not contain \"..\""},
    {WITH_MAT("'p':{'type':'pbr','normal_texture':'missing.png'}"), BASE_DATA, IBPT_ESCENE,
     "materials.p.normal_texture.file", "texture \"missing.png\""},
    {WITH_MAT("'p':{'type':'pbr','emissive_texture':'garbage.png'}"), BASE_TMP, IBPT_ESCENE,
     "materials.p.emissive_texture.file", "not a PNG file"},
    {WITH_MAT("'p':{'type':'pbr','emissive_texture':'garbage.jpg'}"), BASE_TMP, IBPT_ESCENE,
     "materials.p.emissive_texture.file", "JPEG"},
    {WITH_MAT("'p':{'type':'pbr','base_color_texture':{'file':'sky.hdr','wrap_s':'loop'}}"),
     BASE_DATA, IBPT_ESCENE, "materials.p.base_color_texture.wrap_s", "must be \"repeat\""},
    {WITH_MAT("'p':{'type':'pbr','base_color_texture':{'file':'sky.hdr','lod':2}}"), BASE_DATA,
     IBPT_ESCENE, "materials.p.base_color_texture.lod", "unknown key (a texture takes"},
    {WITH_MAT("'p':{'type':'pbr','base_color_texture':{'file':'sky.hdr','scale':[1e9,1]}}"),
     BASE_DATA, IBPT_ESCENE, "materials.p.base_color_texture", "within +-1e6"},
    {WITH_MAT("'p':{'type':'pbr','base_color_texture':7}"), BASE_DATA, IBPT_ESCENE,
     "materials.p.base_color_texture", "must be a file name or an object"},
    {WITH_MAT("'my glass':{'type':'glas','ior':1.5}"), BASE_NONE, IBPT_ESCENE,
     "materials[\"my glass\"].type", "unknown material type"},
    {WITH_MAT("'matte':{'type':'diffuse','reflectance':[0.5,0.5,0.5],"
              "'roughness':0.1}"),
     BASE_NONE, IBPT_ESCENE, "materials.matte.roughness",
     "unknown key (a diffuse material takes: type, reflectance)"},
    {WITH_MAT("'hot':{'type':'diffuse','reflectance':[1.5,0.5,0.5]}"),
     BASE_NONE, IBPT_ESCENE, "materials.hot.reflectance[0]",
     "must be in [0, 1]"},
    {WITH_MAT("'m':{'type':'mirror','reflectance':[1,1,-0.1]}"), BASE_NONE,
     IBPT_ESCENE, "materials.m.reflectance[2]", "must be in [0, 1]"},
    {WITH_MAT("'glass':{'type':'dielectric','ior':0}"), BASE_NONE,
     IBPT_ESCENE, "materials.glass.ior", "must be > 0"},
    {WITH_MAT("'glass':{'type':'dielectric'}"), BASE_NONE, IBPT_ESCENE,
     "materials.glass", "missing required key \"ior\""},
    {WITH_MAT("'metal':{'type':'conductor','reflectance':[1,1,1],"
              "'roughness':2}"),
     BASE_NONE, IBPT_ESCENE, "materials.metal.roughness",
     "must be in [0, 1]"},
    {WITH_MAT("'metal':{'type':'conductor','reflectance':[1,1,1]}"),
     BASE_NONE, IBPT_ESCENE, "materials.metal",
     "missing required key \"roughness\""},
    {WITH_MAT("'x':3"), BASE_NONE, IBPT_ESCENE, "materials.x",
     "must be an object (got a number)"},
    {WITH_MAT("'':{'type':'mirror','reflectance':[1,1,1]}"), BASE_NONE,
     IBPT_ESCENE, "materials[\"\"]", "material name must not be empty"},
    {WITH_MAT("'white':{'type':'mirror','reflectance':[1,1,1]}"), BASE_NONE,
     IBPT_ESCENE, "materials.white", "duplicate key"},
    {WITH_MAT("'m':{'type':'mirror','type':'mirror','reflectance':[1,1,1]}"),
     BASE_NONE, IBPT_ESCENE, "materials.m.type", "duplicate key"},
    /* shapes */
    {SCENE(FILM, CAM, MATS, SHAPES()), BASE_NONE, IBPT_ESCENE, "shapes",
     "must contain at least one shape"},
    {SCENE(FILM, CAM, MATS, "'shapes':{}"), BASE_NONE, IBPT_ESCENE, "shapes",
     "must be an array (got an object)"},
    {WITH_SHAPE(QUAD ",7"), BASE_NONE, IBPT_ESCENE, "shapes[1]",
     "must be an object (got a number)"},
    {WITH_SHAPE(QUAD ",{'type':'cube','material':'white'}"), BASE_NONE,
     IBPT_ESCENE, "shapes[1].type", "unknown shape type \"cube\""},
    {WITH_SHAPE("{'type':'sphere','material':'foo','center':[0,0,0],"
                "'radius':1}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].material",
     "unknown material \"foo\""},
    {WITH_SHAPE("{'type':'sphere','center':[0,0,0],'radius':1}"), BASE_NONE,
     IBPT_ESCENE, "shapes[0]", "missing required key \"material\""},
    {WITH_SHAPE("{'type':'sphere','material':'white','center':[0,0,0],"
                "'radius':1,'colour':[1,1,1]}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].colour", "unknown key (a sphere"},
    {WITH_SHAPE("{'type':'sphere','material':'white','center':[0,0,0],"
                "'radius':1,'transform':{'scale':2}}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].transform", "unknown key (a sphere"},
    {WITH_SHAPE("{'type':'sphere','material':'white','center':[0,0,0],"
                "'radius':0}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].radius", "must be > 0"},
    {WITH_SHAPE(QUAD ",{'type':'sphere','material':'white','center':[0,0,0],"
                "'radius':-1}"),
     BASE_NONE, IBPT_ESCENE, "shapes[1].radius", "must be > 0"},
    {WITH_SHAPE("{'type':'sphere','material':'white','center':[0,0,0],"
                "'radius':1e999}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].radius", "must be finite"},
    {WITH_SHAPE("{'type':'sphere','material':'white','center':[0,0,0],"
                "'radius':1e-60}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].radius", "must be > 0"},
    {WITH_SHAPE("{'type':'sphere','material':'white','center':[0,0,0],"
                "'radius':1,'flip_normals':1}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].flip_normals",
     "must be a boolean (got a number)"},
    {WITH_SHAPE("{'type':'quad','material':'white','origin':[0,0,0],"
                "'edge_u':[1,0,0],'edge_v':[0,1,0],'emission':[1,1,1],'two_sided':1}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].two_sided", "must be a boolean (got a number)"},
    {WITH_SHAPE("{'type':'quad','material':'white','origin':[0,0,0],"
                "'edge_u':[1,0,0],'edge_v':[-2,0,0]}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0]", "zero-area quad"},
    {WITH_SHAPE("{'type':'quad','material':'white','origin':[1e17,0,0],"
                "'edge_u':[1,0,0],'edge_v':[0,1,0]}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0]",
     "quad is degenerate at 32-bit float precision"},
    {WITH_SHAPE("{'type':'quad','material':'white','origin':[0,0,0],"
                "'edge_u':[1,0,0]}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0]", "missing required key \"edge_v\""},
    {WITH_SHAPE("{'type':'quad','material':'white','origin':[0,0,0],"
                "'edge_u':[1,0,0],'edge_v':[0,1,0],'emission':[1,-1,1]}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].emission[1]", "must be >= 0"},
    {WITH_SHAPE("{'type':'quad','material':'white','origin':[0,0,0],"
                "'edge_u':[1,0,0],'edge_v':[0,1,0],'emission':[1,1]}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].emission",
     "must be an array of 3 numbers (got 2 elements)"},
    {WITH_SHAPE("{'type':'quad','type':'quad','material':'white'}"),
     BASE_NONE, IBPT_ESCENE, "shapes[0].type", "duplicate key"},
    /* meshes and files */
    {WITH_SHAPE(MESH("nope.obj", "")), BASE_DATA, IBPT_EIO, "shapes[0].file",
     "mesh \"nope.obj\": cannot open: No such file or directory"},
    {WITH_SHAPE(MESH("tetra.stl", "")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].file", "unsupported mesh file extension"},
    {WITH_SHAPE(MESH("tetra", "")), BASE_DATA, IBPT_ESCENE, "shapes[0].file",
     "unsupported mesh file extension"},
    {WITH_SHAPE(MESH("/etc/passwd.obj", "")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].file", "absolute paths are refused"},
    {WITH_SHAPE(MESH("../data/tetra.obj", "")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].file", "must not contain \"..\" components"},
    {WITH_SHAPE(MESH("sub/../tetra.obj", "")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].file", "must not contain \"..\" components"},
    {WITH_SHAPE(MESH("", "")), BASE_DATA, IBPT_ESCENE, "shapes[0].file",
     "must not be empty"},
    {WITH_SHAPE(MESH("tetra.obj", "")), BASE_NONE, IBPT_ESCENE,
     "shapes[0].file", "the scene has no base directory"},
    {WITH_SHAPE("{'type':'mesh','material':'white'}"), BASE_DATA,
     IBPT_ESCENE, "shapes[0]", "missing required key \"file\""},
    {WITH_SHAPE(MESH("dir.obj", "")), BASE_TMP, IBPT_EIO, "shapes[0].file",
     "not a regular file"},
    {WITH_SHAPE(MESH("lines.obj", "")), BASE_TMP, IBPT_ESCENE,
     "shapes[0].file", "\": no triangle of nonzero area"},
    {WITH_SHAPE(MESH("flat.obj", "")), BASE_TMP, IBPT_ESCENE,
     "shapes[0].file", "\": no triangle of nonzero area"},
    {WITH_SHAPE(MESH("nan.obj", "")), BASE_TMP, IBPT_ESCENE,
     "shapes[0].file", "has a vertex that is not finite"},
    {WITH_SHAPE(MESH("badindex.obj", "")), BASE_TMP, IBPT_EPARSE,
     "shapes[0].file", "cannot read the mesh"},
    {WITH_SHAPE(MESH("liar.ply", "")), BASE_TMP, IBPT_EPARSE,
     "shapes[0].file", "PLY header declares 4000000000 elements"},
    {WITH_SHAPE(MESH("garbage.ply", "")), BASE_TMP, IBPT_EPARSE,
     "shapes[0].file", "not a PLY file"},
    /* transforms */
    {WITH_SHAPE(TMESH("{'skew':1}")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].transform.skew", "unknown key (a transform takes"},
    {WITH_SHAPE(TMESH("[1]")), BASE_DATA, IBPT_ESCENE, "shapes[0].transform",
     "must be an object (got an array)"},
    {WITH_SHAPE(TMESH("{'matrix':[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0]}")),
     BASE_DATA, IBPT_ESCENE, "shapes[0].transform.matrix",
     "must be an array of 16 numbers (got 15 elements)"},
    {WITH_SHAPE(TMESH("{'scale':2,'matrix':[1,0,0,0, 0,1,0,0, 0,0,1,0, "
                      "0,0,0,1]}")),
     BASE_DATA, IBPT_ESCENE, "shapes[0].transform",
     "\"matrix\" cannot be combined with \"scale\""},
    {WITH_SHAPE(TMESH("{'matrix':[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]}")),
     BASE_DATA, IBPT_ESCENE, "shapes[0].transform.matrix",
     "last row must be [0, 0, 0, 1]"},
    {WITH_SHAPE(TMESH("{'matrix':[1,0,0,0, 0,1,0,0, 0,0,0,0, 0,0,0,1]}")),
     BASE_DATA, IBPT_ESCENE, "shapes[0].transform",
     "singular transform (determinant 0)"},
    {WITH_SHAPE(TMESH("{'matrix':[1,0,0,0, 0,1,0,0, 0,0,1e999,0, "
                      "0,0,0,1]}")),
     BASE_DATA, IBPT_ESCENE, "shapes[0].transform.matrix[10]",
     "must be finite"},
    {WITH_SHAPE(TMESH("{'scale':0}")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].transform.scale", "must be nonzero"},
    {WITH_SHAPE(TMESH("{'scale':[1,0,1]}")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].transform.scale[1]", "must be nonzero"},
    {WITH_SHAPE(TMESH("{'scale':'big'}")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].transform.scale",
     "must be a number or an array of 3 numbers (got a string)"},
    {WITH_SHAPE(TMESH("{'rotate':[0,0,0,30]}")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].transform.rotate", "axis (the first three numbers)"},
    {WITH_SHAPE(TMESH("{'rotate':[0,1,0]}")), BASE_DATA, IBPT_ESCENE,
     "shapes[0].transform.rotate",
     "must be an array of 4 numbers (got 3 elements)"},
    {WITH_SHAPE(TMESH("{'translate':[1e18,0,0],'scale':1e18}")), BASE_DATA,
     IBPT_ESCENE, "shapes[0].file", "once transformed"},
    /* Punctual lights. */
    {HEAD FILM "," CAM "," MATS "," SHAPES(QUAD) ",'lights':{}}", BASE_NONE, IBPT_ESCENE,
     "lights", "must be an array (got an object)"},
    {WITH_LIGHT("{'type':'area'}"), BASE_NONE, IBPT_ESCENE, "lights[0].type",
     "unknown light type \"area\""},
    {WITH_LIGHT("7"), BASE_NONE, IBPT_ESCENE, "lights[0]", "must be an object (got a number)"},
    {WITH_LIGHT("{'type':'point','position':[0,1,0],'intensity':[1,1,1],'radius':1}"), BASE_NONE,
     IBPT_ESCENE, "lights[0].radius", "unknown key (a point light takes: type, position"},
    {WITH_LIGHT("{'type':'point','position':[0,1,0]}"), BASE_NONE, IBPT_ESCENE, "lights[0]",
     "missing required key \"intensity\""},
    {WITH_LIGHT("{'type':'point','position':[0,1,0],'intensity':[1,-1,1]}"), BASE_NONE,
     IBPT_ESCENE, "lights[0].intensity[1]", "must be >= 0"},
    {WITH_LIGHT("{'type':'point','position':[0,1e999,0],'intensity':[1,1,1]}"), BASE_NONE,
     IBPT_ESCENE, "lights[0].position[1]", "must be finite"},
    {WITH_LIGHT(SPOT(",'outer_angle':120")), BASE_NONE, IBPT_ESCENE, "lights[0].outer_angle",
     "must be in [0, 90] degrees"},
    {WITH_LIGHT(SPOT(",'outer_angle':0")), BASE_NONE, IBPT_ESCENE, "lights[0].outer_angle",
     "must be > 0"},
    {WITH_LIGHT(SPOT(",'outer_angle':30,'inner_angle':30")), BASE_NONE, IBPT_ESCENE,
     "lights[0].inner_angle", "must be below outer_angle"},
    {WITH_LIGHT(SPOT(",'inner_angle':-1")), BASE_NONE, IBPT_ESCENE, "lights[0].inner_angle",
     "must be in [0, 45] degrees"},
    {WITH_LIGHT("{'type':'spot','position':[0,1,0],'direction':[0,0,0],'intensity':[1,1,1]}"),
     BASE_NONE, IBPT_ESCENE, "lights[0].direction", "must be a nonzero vector"},
    {WITH_LIGHT("{'type':'directional','direction':[0,-1,0],'irradiance':'bright'}"), BASE_NONE,
     IBPT_ESCENE, "lights[0].irradiance", "must be an array of 3 numbers (got a string)"},
    {WITH_LIGHT("{'type':'directional','irradiance':[1,1,1]}"), BASE_NONE, IBPT_ESCENE,
     "lights[0]", "missing required key \"direction\""},
    {WITH_LIGHT("{'type':'directional','direction':[0,-1,0],'irradiance':[1,1,1],"
                "'direction':[0,-1,0]}"),
     BASE_NONE, IBPT_ESCENE, "lights[0].direction", "duplicate key"},
    /* The environment. */
    {WITH_ENV("[1]"), BASE_NONE, IBPT_ESCENE, "environment", "must be an object (got an array)"},
    {WITH_ENV("{'type':'sky'}"), BASE_NONE, IBPT_ESCENE, "environment.type",
     "unknown environment type \"sky\""},
    {WITH_ENV("{'radiance':[1,1,1]}"), BASE_NONE, IBPT_ESCENE, "environment",
     "missing required key \"type\""},
    {WITH_ENV("{'type':'constant','radiance':[1,1,1],'file':'a.exr'}"), BASE_NONE, IBPT_ESCENE,
     "environment.file", "unknown key (a constant environment takes: type, radiance)"},
    {WITH_ENV("{'type':'constant','radiance':[1,1,-2]}"), BASE_NONE, IBPT_ESCENE,
     "environment.radiance[2]", "must be >= 0"},
    {WITH_ENV("{'type':'map','file':'sky.exr'}"), BASE_NONE, IBPT_ESCENE, "environment.file",
     "files cannot be loaded"},
    {WITH_ENV("{'type':'map','file':'../sky.exr'}"), BASE_DATA, IBPT_ESCENE, "environment.file",
     "must not contain \"..\" components"},
    {WITH_ENV("{'type':'map','file':'/etc/sky.exr'}"), BASE_DATA, IBPT_ESCENE, "environment.file",
     "must be a path relative"},
    {WITH_ENV("{'type':'map','file':'missing.exr'}"), BASE_DATA, IBPT_ESCENE, "environment.file",
     "environment map \"missing.exr\""},
    {WITH_ENV("{'type':'map','file':'tetra.obj'}"), BASE_DATA, IBPT_ESCENE, "environment.file",
     "environment map \"tetra.obj\""},
    {WITH_ENV("{'type':'map','file':'sky.exr.HDR'}"), BASE_DATA, IBPT_ESCENE, "environment.file",
     "environment map \"sky.exr.HDR\": HDR"},
    {WITH_ENV("{'type':'map','file':'sky.exr','strength':-1}"), BASE_DATA, IBPT_ESCENE,
     "environment.strength", "must be >= 0"},
    {WITH_ENV("{'type':'map','file':'sky.exr','rotation':1000}"), BASE_DATA, IBPT_ESCENE,
     "environment.rotation", "must be in [-360, 360] degrees"},
    {WITH_ENV("{'type':'map','file':'sky.exr','gamma':2}"), BASE_DATA, IBPT_ESCENE,
     "environment.gamma", "unknown key (a map environment takes: type, file, rotation, strength)"},
};

/* Checks a refusal: code, "<path>: " at the start, the reason, and a
 * description left with nothing to free. */
static void check_refusal(const char *what, int rc, const ibpt_diag_t *diag,
                          const ibpt_scene_desc_t *d, int want_rc,
                          const char *want_path, const char *want_reason) {
  /* A path ending in '*' only has to start the message (a cut path). */
  char prefix[256];
  size_t wl = strlen(want_path);
  if (wl > 0 && want_path[wl - 1] == '*')
    snprintf(prefix, sizeof(prefix), "%.*s", (int)(wl - 1), want_path);
  else
    snprintf(prefix, sizeof(prefix), "%s: ", want_path);
  if (rc != want_rc || strncmp(diag->msg, prefix, strlen(prefix)) != 0 ||
      strstr(diag->msg, want_reason) == NULL) {
    fprintf(stderr, "case %s\n  got %d (%s) \"%s\"\n  want %d, \"%s\" ... \"%s\"\n",
            what, rc, ibpt_strerror(rc), diag->msg, want_rc, prefix,
            want_reason);
  }
  ASSERT_EQ_INT(rc, want_rc);
  ASSERT(strncmp(diag->msg, prefix, strlen(prefix)) == 0);
  ASSERT_STR_CONTAINS(diag->msg, want_reason);
  ASSERT(desc_is_zero(d));
}

static void make_tmp_files(void) {
  char path[TEST_PATH_MAX];
  snprintf(path, sizeof(path), "%s/dir.obj", g_tmp_dir);
  ASSERT(mkdir(path, 0700) == 0);
  /* Only a polyline and points: no triangles at all. */
  write_file(g_tmp_dir, "lines.obj",
             "v 0 0 0\nv 1 0 0\nv 1 1 0\nl 1 2 3\np 1\n");
  /* Only zero-area triangles (collinear vertices). */
  write_file(g_tmp_dir, "flat.obj",
             "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 3 2 1\n");
  write_file(g_tmp_dir, "nan.obj",
             "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n");
  write_file(g_tmp_dir, "badindex.obj",
             "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n");
  write_file(g_tmp_dir, "liar.ply",
             "ply\nformat binary_little_endian 1.0\n"
             "element vertex 4000000000\nproperty float x\nproperty float y\n"
             "property float z\nend_header\n");
  write_file(g_tmp_dir, "garbage.ply", "this is not a PLY file at all\n");
  write_file(g_tmp_dir, "garbage.png", "this is not a PNG file at all\n");
  write_file(g_tmp_dir, "garbage.jpg", "\xff\xd8\xff not a JPEG after all\n");
}

static void remove_tmp_files(void) {
  static const char *const files[] = {"lines.obj", "flat.obj", "nan.obj",
                                      "badindex.obj", "liar.ply",
                                      "garbage.ply", "garbage.png", "garbage.jpg"};
  for (size_t i = 0; i < sizeof(files) / sizeof(files[0]); i++)
    remove_file(g_tmp_dir, files[i]);
  char path[TEST_PATH_MAX];
  snprintf(path, sizeof(path), "%s/dir.obj", g_tmp_dir);
  ASSERT(rmdir(path) == 0);
}

static void test_bad_cases(void) {
  /* The template itself is valid, so each case fails for its own reason. */
  {
    char *json = dq(SCENE(FILM, CAM, MATS, SHAPES(QUAD)));
    ibpt_scene_desc_t d;
    ibpt_diag_t diag;
    int rc = ibpt_scene_parse(json, strlen(json), NULL, &d, &diag);
    if (rc) fprintf(stderr, "%s\n", diag.msg);
    ASSERT_EQ_INT(rc, 0);
    ibpt_scene_desc_free(&d);
    free(json);
  }
  size_t n = sizeof(bad_cases) / sizeof(bad_cases[0]);
  for (size_t i = 0; i < n; i++) {
    const bad_t *bc = &bad_cases[i];
    char *json = dq(bc->json);
    const char *base = bc->base == BASE_DATA  ? g_data_dir
                       : bc->base == BASE_TMP ? g_tmp_dir
                                              : NULL;
    ibpt_scene_desc_t d;
    ibpt_diag_t diag;
    memset(&d, 0xab, sizeof(d)); /* the parser must not trust it */
    int rc = ibpt_scene_parse(json, strlen(json), base, &d, &diag);
    char what[32];
    snprintf(what, sizeof(what), "#%zu", i);
    check_refusal(what, rc, &diag, &d, bc->rc, bc->path, bc->reason);
    if (getenv("IBPT_TEST_VERBOSE") != NULL)
      printf("  %-8s %s\n", ibpt_strerror(rc), diag.msg);
    free(json);
  }
  printf("  %zu malformed scenes refused as expected\n", n);
  ASSERT(n >= 35);
}

/* Cases that the string table cannot hold: NUL bytes, sizes, depth. */
static void test_bad_special(void) {
  ibpt_scene_desc_t d;
  ibpt_diag_t diag;

  /* A NUL byte inside the given length. */
  static const char with_nul[] = "{\"format\":\"ibpt-scene/1\"\0}";
  int rc = ibpt_scene_parse(with_nul, sizeof(with_nul) - 1, NULL, &d, &diag);
  check_refusal("nul", rc, &diag, &d, IBPT_EPARSE, "(root)",
                "NUL byte at byte 24");

  /* The length is honoured: a valid prefix of a longer buffer parses. */
  char *full = dq(SCENE(FILM, CAM, MATS, SHAPES(QUAD)) "garbage");
  rc = ibpt_scene_parse(full, strlen(full) - 7, NULL, &d, &diag);
  ASSERT_EQ_INT(rc, 0);
  ibpt_scene_desc_free(&d);
  free(full);

  /* NULL arguments. */
  ASSERT_EQ_INT(ibpt_scene_parse("{}", 2, NULL, NULL, &diag), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_scene_parse(NULL, 5, NULL, &d, &diag), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_scene_load(NULL, &d, NULL), IBPT_EINVAL);

  /* Nesting far deeper than cJSON's limit. */
  size_t depth = 5000;
  char *deep = malloc(2 * depth + 1);
  ASSERT(deep != NULL);
  memset(deep, '[', depth);
  memset(deep + depth, ']', depth);
  deep[2 * depth] = '\0';
  rc = ibpt_scene_parse(deep, 2 * depth, NULL, &d, &diag);
  check_refusal("deep", rc, &diag, &d, IBPT_EPARSE, "(root)", "invalid JSON");
  free(deep);

  /* A long key and a long material name: paths and quotes are cut, the
   * message still names the place. */
  char name[400];
  memset(name, 'a', 300);
  name[300] = '\0';
  char buf[2048];
  snprintf(buf, sizeof(buf),
           HEAD FILM "," CAM ",'materials':{" WHITE
                     ",'%s':{'type':'mirror','reflectance':[1,1,1]}},"
                     SHAPES(QUAD) "}",
           name);
  char *json = dq(buf);
  rc = ibpt_scene_parse(json, strlen(json), NULL, &d, &diag);
  check_refusal("long name", rc, &diag, &d, IBPT_ESCENE, "materials.aaaa*",
                "...: material name must be at most 255 bytes");
  ASSERT(strlen(diag.msg) < sizeof(diag.msg));
  free(json);
  snprintf(buf, sizeof(buf), HEAD "'name':'%s'," FILM "," CAM "," MATS ","
                                  SHAPES(QUAD) "}", name);
  json = dq(buf);
  rc = ibpt_scene_parse(json, strlen(json), NULL, &d, &diag);
  check_refusal("long scene name", rc, &diag, &d, IBPT_ESCENE, "name",
                "must be at most 255 bytes");
  free(json);

  /* More materials than IBPT_SCENE_MAX_MATERIALS. */
  size_t nm = IBPT_SCENE_MAX_MATERIALS + 1, cap = nm * 64 + 1024, o = 0;
  char *big = malloc(cap);
  ASSERT(big != NULL);
  o += (size_t)snprintf(big + o, cap - o, "%s", HEAD FILM "," CAM ",'materials':{");
  for (size_t i = 0; i < nm; i++)
    o += (size_t)snprintf(big + o, cap - o,
                          "%s'm%zu':{'type':'mirror','reflectance':[1,1,1]}",
                          i ? "," : "", i);
  o += (size_t)snprintf(big + o, cap - o, "}," SHAPES(QUAD) "}");
  ASSERT(o < cap);
  json = dq(big);
  rc = ibpt_scene_parse(json, strlen(json), NULL, &d, &diag);
  check_refusal("materials cap", rc, &diag, &d, IBPT_ETOOBIG, "materials",
                "4097 materials exceed the cap of 4096");
  free(json);
  free(big);

  /* More shapes than IBPT_SCENE_MAX_SHAPES. */
  size_t ns = IBPT_SCENE_MAX_SHAPES + 1;
  static const char sphere[] =
      "{'type':'sphere','material':'white','center':[0,0,0],'radius':1}";
  cap = ns * sizeof(sphere) + 1024;
  o = 0;
  big = malloc(cap);
  ASSERT(big != NULL);
  o += (size_t)snprintf(big + o, cap - o, "%s",
                        HEAD FILM "," CAM "," MATS ",'shapes':[");
  for (size_t i = 0; i < ns; i++)
    o += (size_t)snprintf(big + o, cap - o, "%s%s", i ? "," : "", sphere);
  o += (size_t)snprintf(big + o, cap - o, "]}");
  ASSERT(o < cap);
  json = dq(big);
  rc = ibpt_scene_parse(json, strlen(json), NULL, &d, &diag);
  check_refusal("shapes cap", rc, &diag, &d, IBPT_ETOOBIG, "shapes",
                "65537 shapes exceed the cap of 65536");
  free(json);
  free(big);
}

/* Files: missing, a folder, and one above IBPT_SCENE_JSON_MAX. */
static void test_load_files(void) {
  ibpt_scene_desc_t d;
  ibpt_diag_t diag;
  char path[TEST_PATH_MAX];

  snprintf(path, sizeof(path), "%s/missing.json", g_tmp_dir);
  int rc = ibpt_scene_load(path, &d, &diag);
  check_refusal("missing file", rc, &diag, &d, IBPT_EIO, "(root)",
                "missing.json\": cannot open: No such file or directory");

  rc = ibpt_scene_load(g_tmp_dir, &d, &diag);
  check_refusal("folder", rc, &diag, &d, IBPT_EIO, "(root)",
                "not a regular file");

  /* A sparse file one byte over the cap: refused from its size alone. */
  snprintf(path, sizeof(path), "%s/big.json", g_tmp_dir);
  int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0600);
  ASSERT(fd >= 0);
  ASSERT(ftruncate(fd, (off_t)IBPT_SCENE_JSON_MAX + 1) == 0);
  ASSERT(close(fd) == 0);
  rc = ibpt_scene_load(path, &d, &diag);
  check_refusal("big file", rc, &diag, &d, IBPT_ETOOBIG, "(root)",
                "big.json\": file is 16777217 bytes, above the cap of "
                "16777216 bytes (IBPT_SCENE_JSON_MAX)");
  ASSERT(unlink(path) == 0);

  /* The same cap on JSON held in memory (never read past the check). */
  size_t over = (size_t)IBPT_SCENE_JSON_MAX + 1;
  char *huge = malloc(over);
  ASSERT(huge != NULL);
  memset(huge, ' ', over);
  rc = ibpt_scene_parse(huge, over, NULL, &d, &diag);
  check_refusal("big buffer", rc, &diag, &d, IBPT_ETOOBIG, "(root)",
                "scene JSON is 16777217 bytes, above the cap of 16777216");
  free(huge);

  /* A sparse mesh file one byte over IBPT_MESH_FILE_MAX. */
  snprintf(path, sizeof(path), "%s/huge.obj", g_tmp_dir);
  fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0600);
  ASSERT(fd >= 0);
  ASSERT(ftruncate(fd, (off_t)IBPT_MESH_FILE_MAX + 1) == 0);
  ASSERT(close(fd) == 0);
  char *js = dq(SCENE(FILM, CAM, MATS, SHAPES(QUAD "," MESH("huge.obj", ""))));
  rc = ibpt_scene_parse(js, strlen(js), g_tmp_dir, &d, &diag);
  check_refusal("huge mesh", rc, &diag, &d, IBPT_ETOOBIG, "shapes[1].file",
                "mesh \"huge.obj\": file is 536870913 bytes, above the cap "
                "of 536870912 bytes (IBPT_MESH_FILE_MAX)");
  free(js);
  ASSERT(unlink(path) == 0);

  /* A good file next to its mesh loads through the folder of its path. */
  snprintf(path, sizeof(path), "%s/scene.json", g_tmp_dir);
  char *json = dq(SCENE(FILM, CAM, MATS, SHAPES(MESH("m.obj", ""))));
  write_file(g_tmp_dir, "scene.json", json);
  write_file(g_tmp_dir, "m.obj",
             "mtllib /dev/zero\nmtllib missing.mtl\n"
             "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  rc = ibpt_scene_load(path, &d, &diag);
  if (rc) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  ASSERT_EQ_INT(d.num_triangles, 1);
  ASSERT_EQ_INT(d.triangles[0].has_normals, 0);
  ibpt_scene_desc_free(&d);
  ibpt_scene_desc_free(&d); /* freeing twice is harmless */
  free(json);
  remove_file(g_tmp_dir, "scene.json");
  remove_file(g_tmp_dir, "m.obj");
}

/* ---- (c) Geometry ---- */

static void sub3(const float *a, const float *b, double *out) {
  for (int i = 0; i < 3; i++) out[i] = (double)a[i] - b[i];
}
static void cross3(const double *a, const double *b, double *out) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}
static double dot3(const double *a, const double *b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static double len3(const double *a) { return sqrt(dot3(a, a)); }

/* The geometric normal (unnormalised, length = twice the area). */
static void tri_normal(const ibpt_desc_triangle_t *t, double *n) {
  double e1[3], e2[3];
  sub3(t->v[1], t->v[0], e1);
  sub3(t->v[2], t->v[0], e2);
  cross3(e1, e2, n);
}

static void parse_ok(const char *single_quoted, const char *base,
                     ibpt_scene_desc_t *d) {
  char *json = dq(single_quoted);
  ibpt_diag_t diag;
  int rc = ibpt_scene_parse(json, strlen(json), base, d, &diag);
  if (rc) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  free(json);
}

/*
 * Texture coordinates of OBJ ("vt") and PLY (u/v, s/t, texture_u/_v)
 * meshes reach the triangles of a PBR material, in glTF's orientation
 * (v down: uv = (u, 1 - v_file)); other materials keep none; a textured
 * material on a mesh without them is refused, naming the mesh and the
 * material; an untextured PBR material on such a mesh renders its factors.
 */
#define PBR_MAT(extra) "'materials':{" WHITE ",'p':{'type':'pbr'" extra "}}"
#define PBR_MESH(file) "{'type':'mesh','material':'p','file':'" file "'}"

/* Checks that every corner of the quad [0,1]^2 of the xz plane has
 * uv = (x, z): the file's (x, 1 - z) flipped to glTF's v. */
static void check_quad_uvs(const ibpt_scene_desc_t *d, uint32_t first) {
  ASSERT_EQ_INT((int)(d->num_triangles - first), 2);
  for (uint32_t t = first; t < d->num_triangles; t++) {
    const ibpt_desc_triangle_t *tri = &d->triangles[t];
    ASSERT_EQ_INT(tri->has_uv, 1);
    for (int k = 0; k < 3; k++) {
      ASSERT_NEAR(tri->uv[k][0], tri->v[k][0], 1e-6);
      ASSERT_NEAR(tri->uv[k][1], tri->v[k][2], 1e-6);
    }
  }
}

static void test_mesh_uvs(void) {
  ibpt_scene_desc_t d;
  parse_ok(SCENE(FILM, CAM, PBR_MAT(",'base_color_texture':'checker.png'"), SHAPES(QUAD "," PBR_MESH("quad-uv.obj"))),
           g_data_dir, &d);
  check_quad_uvs(&d, 2);
  ibpt_scene_desc_free(&d);
  /* The same quad as PLY, with each naming of the coordinates that
   * assimp's reader knows. */
  static const char *const names[][2] = {{"u", "v"}, {"s", "t"}, {"texture_u", "texture_v"}};
  for (size_t i = 0; i < sizeof(names) / sizeof(names[0]); i++) {
    char ply[1024];
    snprintf(ply, sizeof(ply),
             "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
             "property float %s\nproperty float %s\nelement face 1\nproperty list uchar int vertex_indices\n"
             "end_header\n0 0 1 0 0\n1 0 1 1 0\n1 0 0 1 1\n0 0 0 0 1\n4 0 1 2 3\n",
             names[i][0], names[i][1]);
    write_file(g_tmp_dir, "quad-uv.ply", ply);
    parse_ok(SCENE(FILM, CAM, PBR_MAT(""), SHAPES(QUAD "," PBR_MESH("quad-uv.ply"))), g_tmp_dir, &d);
    check_quad_uvs(&d, 2);
    ibpt_scene_desc_free(&d);
    remove_file(g_tmp_dir, "quad-uv.ply");
  }
  /* A diffuse material looks no texture up: no UVs kept. */
  parse_ok(WITH_SHAPE(MESH("quad-uv.obj", "")), g_data_dir, &d);
  for (uint32_t t = 0; t < d.num_triangles; t++) ASSERT_EQ_INT(d.triangles[t].has_uv, 0);
  ibpt_scene_desc_free(&d);
  /* No UVs in the file: an untextured PBR material is fine ... */
  parse_ok(SCENE(FILM, CAM, PBR_MAT(""), SHAPES(QUAD "," PBR_MESH("tetra.obj"))), g_data_dir, &d);
  ASSERT_EQ_INT((int)d.num_triangles, 6);
  ibpt_scene_desc_free(&d);
  /* ... a textured one (any of its textures) is an error naming both. */
  static const char *const tex[] = {",'base_color_texture':'checker.png'", ",'normal_texture':'checker.png'",
                                    ",'metallic_roughness_texture':'checker.png'"};
  for (size_t i = 0; i < sizeof(tex) / sizeof(tex[0]); i++) {
    char tmpl[1024];
    snprintf(tmpl, sizeof(tmpl), "%s", SCENE(FILM, CAM, "'materials':{" WHITE ",'p':{'type':'pbr'%s}}",
                                             SHAPES(QUAD "," PBR_MESH("tetra.obj"))));
    char doc[1024];
    snprintf(doc, sizeof(doc), tmpl, tex[i]);
    char *json = dq(doc);
    ibpt_diag_t diag;
    int rc = ibpt_scene_parse(json, strlen(json), g_data_dir, &d, &diag);
    printf("  %s\n", diag.msg);
    ASSERT_EQ_INT(rc, IBPT_ESCENE);
    ASSERT_STR_CONTAINS(diag.msg, "shapes[1].file: mesh \"tetra.obj\": 4 of its 4 triangles have no texture "
                                  "coordinates");
    ASSERT_STR_CONTAINS(diag.msg, "material \"p\"");
    free(json);
  }
}

static void test_quad(void) {
  ibpt_scene_desc_t d;
  parse_ok(WITH_SHAPE("{'type':'quad','material':'white','origin':[0.5,0.25,"
                      "-1],'edge_u':[2,0,0.5],'edge_v':[0,1.5,0.25],"
                      "'emission':[0,0,0]}"),
           NULL, &d);
  ASSERT_EQ_INT(d.num_triangles, 2);
  const double o[3] = {0.5, 0.25, -1}, u[3] = {2, 0, 0.5},
               v[3] = {0, 1.5, 0.25};
  double uv[3];
  cross3(u, v, uv);
  double area = 0;
  for (int t = 0; t < 2; t++) {
    double n[3];
    tri_normal(&d.triangles[t], n);
    area += 0.5 * len3(n);
    /* Same direction as edge_u x edge_v. */
    ASSERT_NEAR(dot3(n, uv) / (len3(n) * len3(uv)), 1.0, 1e-6);
    ASSERT_EQ_INT(d.triangles[t].has_normals, 0);
    ASSERT_EQ_INT(d.triangles[t].emissive, 0);
    ASSERT_EQ_INT(d.triangles[t].material, 0);
  }
  ASSERT_NEAR(area, len3(uv), 1e-5);
  /* (o, o+u, o+u+v) and (o, o+u+v, o+v). */
  const double corner[2][3][2] = {{{0, 0}, {1, 0}, {1, 1}},
                                  {{0, 0}, {1, 1}, {0, 1}}};
  for (int t = 0; t < 2; t++)
    for (int k = 0; k < 3; k++)
      for (int i = 0; i < 3; i++)
        ASSERT_NEAR(d.triangles[t].v[k][i],
                    o[i] + corner[t][k][0] * u[i] + corner[t][k][1] * v[i],
                    1e-6);
  ibpt_scene_desc_free(&d);
}

/* The tetrahedron of tests/data/tetra.obj. */
static const double tetra_v[4][3] = {
    {1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}};

/* Applies lin and trans to p. */
static void apply(const double lin[3][3], const double *trans,
                  const double *p, double *out) {
  for (int i = 0; i < 3; i++)
    out[i] = lin[i][0] * p[0] + lin[i][1] * p[1] + lin[i][2] * p[2] +
             trans[i];
}

/*
 * Checks a transformed tetrahedron: four triangles whose vertices are the
 * file's vertices under (lin, trans), unit shading normals equal to the
 * normalised `nlin` times the file's normal (the vertex direction), and
 * shading normals on the same side as the winding's normal.
 */
static void check_tetra(const ibpt_scene_desc_t *d, const double lin[3][3],
                        const double *trans, const double nlin[3][3]) {
  ASSERT_EQ_INT(d->num_triangles, 4);
  const double zero[3] = {0, 0, 0};
  double centre[3];
  apply(lin, trans, zero, centre);
  for (uint32_t t = 0; t < 4; t++) {
    const ibpt_desc_triangle_t *tri = &d->triangles[t];
    ASSERT_EQ_INT(tri->has_normals, 1);
    double gn[3];
    tri_normal(tri, gn);
    for (int k = 0; k < 3; k++) {
      int found = -1;
      for (int j = 0; j < 4; j++) {
        double w[3];
        apply(lin, trans, tetra_v[j], w);
        if (fabs(w[0] - tri->v[k][0]) < 1e-5 &&
            fabs(w[1] - tri->v[k][1]) < 1e-5 &&
            fabs(w[2] - tri->v[k][2]) < 1e-5)
          found = j;
      }
      ASSERT(found >= 0);
      double n0[3], n[3];
      for (int i = 0; i < 3; i++) n0[i] = tetra_v[found][i] / sqrt(3.0);
      apply(nlin, zero, n0, n);
      double l = len3(n);
      const float *got = tri->n[k];
      ASSERT_NEAR(got[0] * got[0] + got[1] * got[1] + got[2] * got[2], 1.0,
                  1e-6);
      for (int i = 0; i < 3; i++) ASSERT_NEAR(got[i], n[i] / l, 1e-5);
      double gd[3] = {got[0], got[1], got[2]};
      ASSERT(dot3(gd, gn) > 0);
    }
    /* The winding's normal points away from the centre. */
    double c[3];
    for (int i = 0; i < 3; i++)
      c[i] = (tri->v[0][i] + tri->v[1][i] + tri->v[2][i]) / 3.0 - centre[i];
    double s = dot3(gn, c);
    /* A mirroring transform turns the front inward (see scene_parse.c). */
    double det = lin[0][0] * (lin[1][1] * lin[2][2] - lin[1][2] * lin[2][1]) -
                 lin[0][1] * (lin[1][0] * lin[2][2] - lin[1][2] * lin[2][0]) +
                 lin[0][2] * (lin[1][0] * lin[2][1] - lin[1][1] * lin[2][0]);
    ASSERT(det > 0 ? s > 0 : s < 0);
  }
}

static void test_mesh_transforms(void) {
  ibpt_scene_desc_t d;
  const double id[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  const double none[3] = {0, 0, 0};

  parse_ok(WITH_SHAPE(MESH("tetra.obj", "")), g_data_dir, &d);
  check_tetra(&d, id, none, id);
  ibpt_scene_desc_free(&d);

  /* scale 2, then 90 degrees about +z (x -> y), then translate. */
  parse_ok(WITH_SHAPE(TMESH("{'scale':2,'rotate':[0,0,3,90],'translate':[1,"
                            "2,3]}")),
           g_data_dir, &d);
  {
    const double lin[3][3] = {{0, -2, 0}, {2, 0, 0}, {0, 0, 2}};
    const double tr[3] = {1, 2, 3};
    const double rot[3][3] = {{0, -1, 0}, {1, 0, 0}, {0, 0, 1}};
    check_tetra(&d, lin, tr, rot);
    /* (1, 1, 1) -> (2, 2, 2) -> (-2, 2, 2) -> (-1, 4, 5). */
    int seen = 0;
    for (uint32_t t = 0; t < d.num_triangles; t++)
      for (int k = 0; k < 3; k++)
        if (fabs(d.triangles[t].v[k][0] + 1) < 1e-5 &&
            fabs(d.triangles[t].v[k][1] - 4) < 1e-5 &&
            fabs(d.triangles[t].v[k][2] - 5) < 1e-5)
          seen++;
    ASSERT_EQ_INT(seen, 3); /* the vertex is shared by three faces */
  }
  ibpt_scene_desc_free(&d);

  /* Non-uniform scale: normals by the inverse transpose. */
  parse_ok(WITH_SHAPE(TMESH("{'scale':[2,1,1]}")), g_data_dir, &d);
  {
    const double lin[3][3] = {{2, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    const double inv_t[3][3] = {{0.5, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    check_tetra(&d, lin, none, inv_t);
  }
  ibpt_scene_desc_free(&d);

  /* A mirroring matrix: geometry kept as is, shading normals follow the
   * world-space winding (cofactor matrix = det * inverse transpose). */
  parse_ok(WITH_SHAPE(TMESH("{'matrix':[-1,0,0,5, 0,1,0,0, 0,0,1,0, "
                            "0,0,0,1]}")),
           g_data_dir, &d);
  {
    const double lin[3][3] = {{-1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    const double tr[3] = {5, 0, 0};
    const double cof[3][3] = {{1, 0, 0}, {0, -1, 0}, {0, 0, -1}};
    check_tetra(&d, lin, tr, cof);
  }
  ibpt_scene_desc_free(&d);

  /* The ASCII PLY cube of quads, through a matrix with scale 3 and a
   * translation, with an emission. */
  parse_ok(WITH_SHAPE("{'type':'mesh','material':'white','file':'cube.ply',"
                      "'emission':[1,2,3],'transform':{'matrix':[3,0,0,10, "
                      "0,3,0,0, 0,0,3,0, 0,0,0,1]}}"),
           g_data_dir, &d);
  ASSERT_EQ_INT(d.num_triangles, 12);
  {
    double area = 0;
    const double centre[3] = {11.5, 1.5, 1.5};
    for (uint32_t t = 0; t < 12; t++) {
      const ibpt_desc_triangle_t *tri = &d.triangles[t];
      ASSERT_EQ_INT(tri->has_normals, 0);
      ASSERT_EQ_INT(tri->emissive, 1);
      ASSERT_NEAR(tri->emission[2], 3.0, 0);
      double n[3], c[3];
      tri_normal(tri, n);
      area += 0.5 * len3(n);
      for (int i = 0; i < 3; i++) {
        c[i] = (tri->v[0][i] + tri->v[1][i] + tri->v[2][i]) / 3.0 - centre[i];
        for (int k = 0; k < 3; k++) {
          double x = tri->v[k][i] - (i == 0 ? 10.0 : 0.0);
          ASSERT(fabs(x) < 1e-6 || fabs(x - 3.0) < 1e-6);
        }
      }
      ASSERT(dot3(n, c) > 0); /* counter-clockwise seen from outside */
    }
    ASSERT_NEAR(area, 6 * 9.0, 1e-4);
  }
  ibpt_scene_desc_free(&d);

  /* Upper-case extensions are accepted. */
  write_file(g_tmp_dir, "T.OBJ", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  parse_ok(WITH_SHAPE(MESH("T.OBJ", "")), g_tmp_dir, &d);
  ASSERT_EQ_INT(d.num_triangles, 1);
  ibpt_scene_desc_free(&d);
  remove_file(g_tmp_dir, "T.OBJ");
}

static void test_camera_and_defaults(void) {
  ibpt_scene_desc_t d;
  parse_ok(WITH_SHAPE("{'type':'sphere','material':'white','center':[1,2,3],"
                      "'radius':0.5,'flip_normals':true,"
                      "'emission':[0,0.5,0]}"),
           NULL, &d);
  ASSERT_NEAR(d.camera.focus_distance, 4.0, 1e-6); /* |target - origin| */
  ASSERT_NEAR(d.camera.aperture_radius, 0.0, 0);
  ASSERT_NEAR(d.camera.fov_y_degrees, 40.0, 0);
  ASSERT_EQ_INT(d.max_depth, 32);
  ASSERT_EQ_INT(d.rr_depth, 4);
  ASSERT_EQ_INT(d.name[0], 0);
  ASSERT_EQ_INT(d.width, 8);
  ASSERT_EQ_INT(d.num_spheres, 1);
  ASSERT_EQ_INT(d.spheres[0].flip, 1);
  ASSERT_EQ_INT(d.spheres[0].emissive, 1);
  ASSERT_NEAR(d.spheres[0].radius, 0.5, 0);
  ASSERT_NEAR(d.spheres[0].center[2], 3.0, 0);
  ibpt_scene_desc_free(&d);

  parse_ok(HEAD "'name':'t'," FILM
                ",'camera':{'type':'thinlens','origin':[1,2,3],'target':[4,"
                "6,3],'up':[0,0,1],'fov_y':30,'aperture_radius':0.1},"
                "'render':{'max_depth':7,'rr_depth':0},"
                "'materials':{'w':{'type':'diffuse','reflectance':[0.1,0.2,"
                "0.3]},'g':{'type':'dielectric','ior':1.33},"
                "'m':{'type':'conductor','reflectance':[0.9,0.6,0.3],"
                "'roughness':0.2},'s':{'type':'mirror','reflectance':[1,1,1]}},"
                "'shapes':[{'type':'sphere','material':'m','center':[0,0,0],"
                "'radius':1}]}",
           NULL, &d);
  ASSERT(strcmp(d.name, "t") == 0);
  ASSERT_NEAR(d.camera.focus_distance, 5.0, 1e-6);
  ASSERT_NEAR(d.camera.aperture_radius, 0.1, 1e-7);
  ASSERT_EQ_INT(d.max_depth, 7);
  ASSERT_EQ_INT(d.rr_depth, 0);
  ASSERT_EQ_INT(d.num_materials, 4);
  ASSERT(strcmp(d.material_names[2], "m") == 0);
  ASSERT_EQ_INT(d.materials[0].type, IBPT_MAT_DIFFUSE);
  ASSERT_NEAR(d.materials[0].reflectance[2], 0.3, 1e-7);
  ASSERT_EQ_INT(d.materials[1].type, IBPT_MAT_DIELECTRIC);
  ASSERT_NEAR(d.materials[1].ior, 1.33, 1e-6);
  ASSERT_EQ_INT(d.materials[2].type, IBPT_MAT_CONDUCTOR);
  ASSERT_NEAR(d.materials[2].roughness, 0.2, 1e-7);
  ASSERT_EQ_INT(d.materials[3].type, IBPT_MAT_MIRROR);
  ASSERT_EQ_INT(d.spheres[0].material, 2);
  ASSERT_EQ_INT(d.spheres[0].flip, 0);
  ASSERT_EQ_INT(d.spheres[0].emissive, 0);
  ibpt_scene_desc_free(&d);

  /* Pinhole: the aperture is 0, explicit 0 is accepted, focus kept. */
  parse_ok(WITH_CAM("'type':'pinhole'," CAM_BODY
                    ",'aperture_radius':0,'focus_distance':2"),
           NULL, &d);
  ASSERT_NEAR(d.camera.aperture_radius, 0.0, 0);
  ASSERT_NEAR(d.camera.focus_distance, 2.0, 0);
  ibpt_scene_desc_free(&d);

  char path[TEST_PATH_MAX];
  snprintf(path, sizeof(path), "%s/scenes/pinhole-furnace.json",
           test_source_dir());
  ibpt_diag_t diag;
  ASSERT_EQ_INT(ibpt_scene_load(path, &d, &diag), 0);
  ASSERT_NEAR(d.camera.aperture_radius, 0.0, 0);
  double dist = 0;
  for (int i = 0; i < 3; i++) {
    double x = (double)d.camera.target[i] - d.camera.origin[i];
    dist += x * x;
  }
  ASSERT_NEAR(d.camera.focus_distance, sqrt(dist), 1e-6);
  ibpt_scene_desc_free(&d);
}

/* ---- Lights and environment ---- */

/* A scene with every light kind and a map environment parses to the
 * stated values, compiles, validates, and every corruption of its light
 * table or environment is refused by the blob validation. */
static void test_lights_blob(void) {
  char *json = dq(HEAD FILM "," CAM "," MATS "," SHAPES(QUAD)
                  ",'lights':[{'type':'point','position':[0,2,0],'intensity':[1,2,3]},"
                  "{'type':'spot','position':[0,1,0],'direction':[0,-2,0],'intensity':[1,1,1],"
                  "'outer_angle':60,'inner_angle':15},"
                  "{'type':'directional','direction':[0,0,-3],'irradiance':[4,4,4]}],"
                  "'environment':{'type':'map','file':'sky.exr','rotation':90,'strength':2}}");
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  int rc = ibpt_scene_parse(json, strlen(json), g_data_dir, &d, &diag);
  if (rc) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  free(json);
  ASSERT_EQ_INT(d.num_lights, 3);
  ASSERT_EQ_INT(d.lights[0].type, IBPT_LIGHT_POINT);
  ASSERT_NEAR(d.lights[0].emission[2], 3.0, 0);
  ASSERT_EQ_INT(d.lights[1].type, IBPT_LIGHT_SPOT);
  ASSERT_NEAR(d.lights[1].dir[1], -1.0, 1e-7);
  ASSERT_NEAR(d.lights[1].cos_outer, 0.5, 1e-7);
  /* Blender's blend 1 - 15/60 over 1 - cos(60 degrees) in cosine. */
  ASSERT_NEAR(d.lights[1].cos_blend, 0.5 * 0.75, 1e-7);
  ASSERT_EQ_INT(d.lights[2].type, IBPT_LIGHT_DIRECTIONAL);
  ASSERT_NEAR(d.lights[2].dir[2], -1.0, 1e-7);
  ASSERT_EQ_INT(d.env.type, IBPT_ENV_MAP);
  ASSERT_EQ_INT(d.env.width, 64);
  ASSERT_EQ_INT(d.env.height, 32);
  ASSERT_NEAR(d.env.radiance[0], 2.0, 0);
  ASSERT_NEAR(d.env.rotation_degrees, 90.0, 0);
  ibpt_buf_t blob;
  ASSERT_EQ_INT(ibpt_scene_compile(&d, 0, 0, &blob, &diag), 0);
  ibpt_scene_desc_free(&d);
  ASSERT_EQ_INT(ibpt_scene_validate(blob.base, blob.len, &diag), 0);
  ibpt_scene_blob_view_t v;
  ibpt_scene_blob_view(blob.base, &v);
  const ibpt_scene_header_t *h = v.header;
  ASSERT_EQ_INT(h->num_lights, 4); /* three punctual lights, then the environment */
  ASSERT_EQ_INT(h->env.light, 3);
  ASSERT_EQ_INT(v.lights[3].type, IBPT_LIGHT_ENV);
  double sum = 0;
  for (uint32_t i = 0; i < h->num_lights - 1; i++) sum += v.lights[i].pdf_select;
  ASSERT_NEAR(sum + v.lights[3].pdf_select, 1.0, 1e-5);
  char *copy = aligned_alloc(16, (blob.len + 15) / 16 * 16);
  ibpt_scene_header_t *ch = (ibpt_scene_header_t *)copy;
  memcpy(copy, blob.base, blob.len);
  ibpt_scene_blob_view_t cv;
  ibpt_scene_blob_view(copy, &cv);
  ibpt_light_t *cl = (ibpt_light_t *)cv.lights;
  float *cd = (float *)cv.env_data;
  uint32_t texels = 3u * h->env.width * h->env.height;
  struct {
    int what;
    const char *expect;
  } cases[] = {{0, "unknown type"},         {1, "names a primitive"},
               {2, "not unit length"},      {3, "environment's light"},
               {4, "unknown environment"},  {5, "environment texel"},
               {6, "marginal CDF"},         {7, "CDF of row"},
               {8, "floats of environment"}, {9, "environment data without a map"},
               {10, "light 0 is invalid"},  {11, "bounding sphere"},
               {12, "environment the header does not name"}};
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
    memcpy(copy, blob.base, blob.len);
    switch (cases[i].what) {
      case 0: cl[1].type = 9; break;
      case 1: cl[0].prim = 0; break;
      case 2: cl[1].dir[0] = 0.5f; break;
      case 3: ch->env.light = 0; break;
      case 4: ch->env.type = 7; break;
      case 5: cd[5] = NAN; break;
      case 6: cd[texels + 1] = 2.0f; break;
      case 7: cd[texels + h->env.height + 1 + 3] = -1.0f; break;
      case 8: ch->env.width = 65; break;
      case 9: ch->env.type = IBPT_ENV_CONSTANT; ch->env.width = 0; ch->env.height = 0; break;
      case 10: cl[0].cos_outer = 3.0f; break;
      case 11: ch->bound_radius = -1.0f; break;
      case 12: cl[0].type = IBPT_LIGHT_ENV; break;
    }
    diag.msg[0] = 0;
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
    if (!strstr(diag.msg, cases[i].expect)) fprintf(stderr, "case %d: %s\n", cases[i].what, diag.msg);
    ASSERT_STR_CONTAINS(diag.msg, cases[i].expect);
  }
  /* A primitive may only point at the area light that names it back. */
  {
    char *json2 = dq(HEAD FILM "," CAM "," MATS ",'shapes':[{'type':'sphere','material':'white',"
                     "'center':[0,0,0],'radius':1,'emission':[1,1,1]}],"
                     "'lights':[{'type':'point','position':[0,2,0],'intensity':[1,1,1]}]}");
    ASSERT_EQ_INT(ibpt_scene_parse(json2, strlen(json2), NULL, &d, &diag), 0);
    free(json2);
    ibpt_buf_t b2;
    ASSERT_EQ_INT(ibpt_scene_compile(&d, 0, 0, &b2, &diag), 0);
    ibpt_scene_desc_free(&d);
    ASSERT_EQ_INT(ibpt_scene_validate(b2.base, b2.len, &diag), 0);
    ibpt_scene_blob_view(b2.base, &v);
    ((ibpt_sphere_t *)v.spheres)[0].light = 1; /* the point light */
    ASSERT_EQ_INT(ibpt_scene_validate(b2.base, b2.len, &diag), IBPT_EFORMAT);
    ASSERT_STR_CONTAINS(diag.msg, "sphere 0");
    free(b2.base);
  }
  /* The same sky as Radiance RGBE (tools/make_sky): the texels agree to
   * RGBE's 8-bit mantissas. */
  {
    char *j1 = dq(WITH_ENV("{'type':'map','file':'sky.exr'}"));
    char *j2 = dq(WITH_ENV("{'type':'map','file':'sky.hdr'}"));
    ibpt_scene_desc_t a, b;
    ASSERT_EQ_INT(ibpt_scene_parse(j1, strlen(j1), g_data_dir, &a, &diag), 0);
    rc = ibpt_scene_parse(j2, strlen(j2), g_data_dir, &b, &diag);
    if (rc) fprintf(stderr, "%s\n", diag.msg);
    ASSERT_EQ_INT(rc, 0);
    ASSERT_EQ_INT(b.env.width, a.env.width);
    ASSERT_EQ_INT(b.env.height, a.env.height);
    /* A channel loses at most one step of the pixel's shared exponent:
     * 1/128 of its largest channel (the mantissa truncated). */
    for (size_t i = 0; i < (size_t)a.env.width * a.env.height; i++) {
      const float *pa = a.env.rgb + 3 * i, *pb = b.env.rgb + 3 * i;
      double m = fmax(pa[0], fmax(pa[1], pa[2]));
      for (int c = 0; c < 3; c++) ASSERT_NEAR(pb[c], pa[c], m / 128.0 + 1e-6);
    }
    ibpt_scene_desc_free(&a);
    ibpt_scene_desc_free(&b);
    free(j1);
    free(j2);
  }
  free(copy);
  free(blob.base);
  printf("  lights and environment: parsed, compiled, %zu corruptions refused\n",
         sizeof(cases) / sizeof(cases[0]) + 1);
}

/* ---- The description's arrays ---- */

static void test_desc_caps(void) {
  ibpt_scene_desc_t d;
  memset(&d, 0, sizeof(d));
  ibpt_desc_sphere_t s;
  memset(&s, 0, sizeof(s));
  s.radius = 1;
  for (uint32_t i = 0; i < IBPT_SCENE_MAX_SPHERES; i++) {
    s.center[0] = (float)i;
    ASSERT_EQ_INT(ibpt_scene_desc_add_sphere(&d, &s), 0);
  }
  ASSERT_EQ_INT(ibpt_scene_desc_add_sphere(&d, &s), IBPT_ETOOBIG);
  ASSERT_EQ_INT(d.num_spheres, IBPT_SCENE_MAX_SPHERES);
  ASSERT(d.cap_spheres == IBPT_SCENE_MAX_SPHERES);
  ASSERT_NEAR(d.spheres[12345].center[0], 12345.0, 0);
  ibpt_desc_triangle_t t;
  memset(&t, 0, sizeof(t));
  t.material = 3;
  ASSERT_EQ_INT(ibpt_scene_desc_add_triangle(&d, &t), 0);
  ASSERT_EQ_INT(d.triangles[0].material, 3);
  ASSERT_EQ_INT(ibpt_scene_desc_add_triangle(NULL, &t), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_scene_desc_add_sphere(&d, NULL), IBPT_EINVAL);
  ibpt_scene_desc_free(&d);
  ASSERT(desc_is_zero(&d));
  ibpt_scene_desc_free(NULL);
}

/* The PBR and texture helpers: defaults, field checks, ownership, caps. */
static void test_desc_pbr_textures(void) {
  ibpt_scene_desc_t d;
  memset(&d, 0, sizeof(d));
  ibpt_desc_pbr_t p;
  ibpt_desc_pbr_init(&p);
  ASSERT_NEAR(p.metallic, 1, 0);
  ASSERT_NEAR(p.ior, 1.5, 0);
  ASSERT_EQ_INT(p.base_color_tex.texture, IBPT_NO_INDEX);
  uint32_t mi = 99;
  ASSERT_EQ_INT(ibpt_scene_desc_add_pbr(&d, "a", &p, &mi), 0);
  ASSERT_EQ_INT(mi, 0);
  ASSERT_EQ_INT(d.materials[0].type, IBPT_MAT_PBR);
  ASSERT_EQ_INT(d.materials[0].pbr, 0);
  ASSERT(strcmp(d.material_names[0], "a") == 0);
  /* A texture index beyond the table, a bad factor, a bad mode. */
  p.base_color_tex.texture = 0;
  ASSERT_EQ_INT(ibpt_scene_desc_add_pbr(&d, "b", &p, NULL), IBPT_EINVAL);
  uint8_t texels[2 * 3 * 4] = {1, 2, 3, 4};
  ibpt_desc_texture_t t = {IBPT_TEX_RGBA8_SRGB, 2, 3, texels};
  uint32_t ti = 99;
  ASSERT_EQ_INT(ibpt_scene_desc_add_texture(&d, &t, &ti), 0);
  ASSERT_EQ_INT(ti, 0);
  texels[0] = 7; /* the description holds a copy */
  ASSERT_EQ_INT(((uint8_t *)d.textures[0].texels)[0], 1);
  ASSERT_EQ_INT(d.texel_bytes, 24);
  ASSERT_EQ_INT(ibpt_scene_desc_add_pbr(&d, "b", &p, &mi), 0);
  ASSERT_EQ_INT(mi, 1);
  ASSERT_EQ_INT(d.materials[1].pbr, 1);
  p.roughness = NAN;
  ASSERT_EQ_INT(ibpt_scene_desc_add_pbr(&d, "c", &p, NULL), IBPT_EINVAL);
  p.roughness = 1;
  p.normal_tex.wrap_s = IBPT_WRAP_MODES;
  ASSERT_EQ_INT(ibpt_scene_desc_add_pbr(&d, "c", &p, NULL), IBPT_EINVAL);
  ASSERT_EQ_INT(d.num_materials, 2);
  t.format = IBPT_TEX_FORMATS;
  ASSERT_EQ_INT(ibpt_scene_desc_add_texture(&d, &t, NULL), IBPT_EINVAL);
  t.format = IBPT_TEX_RGBA16F;
  t.width = IBPT_TEX_MAX_SIDE + 1;
  ASSERT_EQ_INT(ibpt_scene_desc_add_texture(&d, &t, NULL), IBPT_ETOOBIG);
  ASSERT_EQ_INT(d.num_textures, 1);
  /* Growing past the first capacity keeps names and materials in step. */
  for (int i = 0; i < 40; i++) {
    char name[16];
    snprintf(name, sizeof(name), "m%d", i);
    ibpt_desc_pbr_init(&p);
    ASSERT_EQ_INT(ibpt_scene_desc_add_pbr(&d, name, &p, &mi), 0);
    ASSERT_EQ_INT(mi, 2 + i);
  }
  ASSERT(strcmp(d.material_names[41], "m39") == 0);
  ASSERT_EQ_INT(d.materials[41].pbr, 41);
  ibpt_scene_desc_free(&d);
  ASSERT(desc_is_zero(&d));
}

/* Texture files through the parser: PNG and JPEG decoded to RGBA8 in the
 * slot's colour space, one texture per (file, colour space), and an HDR
 * file as half floats. */
static void test_pbr_textures_parse(void) {
  char dir[TEST_PATH_MAX];
  snprintf(dir, sizeof(dir), "%s/scenes", test_source_dir());
  char *json = dq(SCENE(FILM, CAM,
                        "'materials':{'a':{'type':'pbr','base_color_texture':'textures/checker.png',"
                        "'normal_texture':'textures/checker.png','emissive_texture':"
                        "'textures/checker.png'},'b':{'type':'pbr','base_color_texture':"
                        "{'file':'textures/gradient.jpg','wrap_s':'mirror','rotation':0.5},"
                        "'metallic_roughness_texture':'textures/sky.exr'}}",
                        SHAPES("{'type':'quad','material':'a','origin':[0,0,0],'edge_u':[1,0,0],"
                               "'edge_v':[0,0,-1]}")));
  ibpt_scene_desc_t d;
  ibpt_diag_t diag = {{0}};
  int rc = ibpt_scene_parse(json, strlen(json), dir, &d, &diag);
  if (rc) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  ASSERT_EQ_INT(d.num_textures, 4); /* checker sRGB, checker linear, gradient, sky */
  ASSERT_EQ_INT(d.num_pbr, 2);
  const ibpt_desc_pbr_t *a = &d.pbr[0], *b = &d.pbr[1];
  ASSERT_EQ_INT(a->base_color_tex.texture, a->emissive_tex.texture);
  ASSERT(a->normal_tex.texture != a->base_color_tex.texture);
  const ibpt_desc_texture_t *ck = &d.textures[a->base_color_tex.texture];
  ASSERT(ck->format == IBPT_TEX_RGBA8_SRGB && ck->width == 2 && ck->height == 2);
  const uint8_t *px = ck->texels;
  ASSERT(px[0] == 255 && px[4] == 64 && px[7] == 255);
  ASSERT_EQ_INT(d.textures[a->normal_tex.texture].format, IBPT_TEX_RGBA8_LINEAR);
  const ibpt_desc_texture_t *jp = &d.textures[b->base_color_tex.texture];
  ASSERT(jp->format == IBPT_TEX_RGBA8_SRGB && jp->width == 8 && jp->height == 8);
  ASSERT_EQ_INT(((const uint8_t *)jp->texels)[3], 255);
  ASSERT_EQ_INT(b->base_color_tex.wrap_s, IBPT_WRAP_MIRROR);
  ASSERT_NEAR(b->base_color_tex.rotation, 0.5, 1e-7);
  ASSERT_EQ_INT(d.textures[b->metallic_roughness_tex.texture].format, IBPT_TEX_RGBA16F);
  /* Quads with a PBR material carry UVs (s, t) along their edges. */
  ASSERT(d.triangles[0].has_uv && d.triangles[0].uv[1][0] == 1.0f && d.triangles[0].uv[2][1] == 1.0f);
  ibpt_buf_t blob;
  ASSERT_EQ_INT(ibpt_scene_compile(&d, 0, 0, &blob, &diag), 0);
  ASSERT_EQ_INT(ibpt_scene_validate(blob.base, blob.len, &diag), 0);
  free(blob.base);
  ibpt_scene_desc_free(&d);
  free(json);
  printf("  PBR textures: PNG, JPEG and EXR decoded, shared per colour space\n");
}

/* Compiles scenes/NAME into *blob, which must validate, and views it. */
static void load_valid_blob(const char *name, ibpt_buf_t *blob, ibpt_scene_blob_view_t *v) {
  char path[TEST_PATH_MAX];
  snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), name);
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_scene_load_blob(path, 0, 0, blob, NULL, 0, &diag), 0);
  ASSERT_EQ_INT(ibpt_scene_validate(blob->base, blob->len, &diag), 0);
  ibpt_scene_blob_view(blob->base, v);
}

/* A compiled PBR scene validates, and each hostile edit of its new
 * sections (an index or a size a kernel would follow out of bounds, a
 * factor out of range) is refused. */
static void test_pbr_blob(void) {
  ibpt_buf_t blob;
  ibpt_diag_t diag = {{0}};
  ibpt_scene_blob_view_t v;
  load_valid_blob("pbr-mis.json", &blob, &v);
  const ibpt_scene_header_t *h = v.header;
  ASSERT(h->num_pbr == 6 && h->num_textures == 4 && h->num_uvs > 0);
  ASSERT(h->flags == IBPT_SCENE_FLAG_CUTOUTS);
  /* 8-bit sources stay 8 bits: 4 textures of 2x2, 2x2, 4x4, 4x4 RGBA8. */
  ASSERT_EQ_INT(h->num_texel_bytes, 16 + 16 + 64 + 64);
  char *copy = aligned_alloc(16, (blob.len + 15) & ~(size_t)15);
  ASSERT(copy != NULL);
  enum { NCASES = 10 };
  for (int k = 0; k < NCASES; k++) {
    memcpy(copy, blob.base, blob.len);
    ibpt_scene_blob_view_t w;
    ibpt_scene_blob_view(copy, &w);
    ibpt_scene_header_t *wh = (ibpt_scene_header_t *)copy;
    ibpt_texture_t *tx = (ibpt_texture_t *)w.textures;
    ibpt_pbr_t *pb = (ibpt_pbr_t *)w.pbr;
    ibpt_tri_normals_t *nr = (ibpt_tri_normals_t *)w.normals;
    ibpt_material_t *mt = (ibpt_material_t *)w.materials;
    uint32_t pm = 0;
    while (mt[pm].type != IBPT_MAT_PBR) pm++;
    switch (k) {
    case 0: tx[3].offset += 16; break;                         /* texels past the section */
    case 1: tx[0].width = IBPT_TEX_MAX_SIDE + 1; break;
    case 2: tx[1].format = IBPT_TEX_FORMATS; break;
    case 3: pb[0].tex[IBPT_TEXSLOT_BASE].texture = wh->num_textures; break;
    case 4: pb[1].tex[IBPT_TEXSLOT_NORMAL].wrap_t = IBPT_WRAP_MODES; break;
    case 5: pb[2].roughness = NAN; break;
    case 6: mt[pm].pbr = wh->num_pbr; break;
    case 7: nr[0].uv = wh->num_uvs; break;
    case 8: wh->flags |= 2u; break;
    case 9: wh->num_texel_bytes = (uint32_t)(blob.len - wh->off_texels + 1); break;
    }
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  }
  printf("  PBR blob: valid, and %d hostile edits refused\n", NCASES);
  free(copy);
  free(blob.base);
}

/* Textured emitters compile to cell CDFs (twice the longest edge in
 * texels per edge; peak = emission times the brightest texel) that
 * validate, and each hostile edit of a light's distribution (cells beyond
 * the cap, a table outside its section, overlapping or unordered tables,
 * a broken CDF, a table on a spot light, cells without a table, an
 * infinite peak) is refused. */
static void test_emitter_blob(void) {
  ibpt_buf_t blob;
  ibpt_diag_t diag = {{0}};
  ibpt_scene_blob_view_t v;
  load_valid_blob("emissive-mis.json", &blob, &v);
  const ibpt_scene_header_t *h = v.header;
  /* The lamp's two triangles (8x4 texture, scale 1.5 and rotation 0.4:
   * the UV diagonal (1, 1) goes to (1.5 cos + sin, cos - 1.5 sin) = (1.771,
   * 0.337), 14.2 texels, 29 cells), the panel's (2x1 texture:
   * diagonal sqrt(5) texels, 5 cells); the spot untextured. */
  uint32_t textured = 0, want = 0, first = IBPT_NO_INDEX;
  for (uint32_t i = 0; i < h->num_lights; i++) {
    const ibpt_light_t *l = &v.lights[i];
    if (!l->cells) continue;
    if (first == IBPT_NO_INDEX) first = i;
    ASSERT(l->cells == 29 || l->cells == 5);
    want += l->cells * l->cells + 1;
    textured++;
    /* The panel's texel 0 is sRGB (255, 128, 64): red peaks at 0.9 * 4. */
    if (l->cells == 5) ASSERT_NEAR(l->peak, 3.6, 1e-5);
  }
  ASSERT_EQ_INT(textured, 4);
  ASSERT_EQ_INT(h->num_light_dist, want);
  char *copy = aligned_alloc(16, (blob.len + 15) & ~(size_t)15);
  ASSERT(copy != NULL);
  enum { NCASES = 11 };
  for (int k = 0; k < NCASES; k++) {
    memcpy(copy, blob.base, blob.len);
    ibpt_scene_blob_view_t w;
    ibpt_scene_blob_view(copy, &w);
    ibpt_light_t *lt = (ibpt_light_t *)w.lights;
    float *dist = (float *)w.light_dist;
    ibpt_light_t *l = &lt[first], *l2 = &lt[first + 1];
    uint32_t spot = 0;
    while (lt[spot].type != IBPT_LIGHT_SPOT) spot++;
    switch (k) {
    case 0: l->cells = IBPT_LIGHT_CELLS_MAX + 1; break;
    case 1: l->dist = h->num_light_dist - 3; break;       /* the table past the section */
    case 2: l2->dist = l->dist; break;                    /* two lights share (overlap) a table */
    case 3: dist[l->dist + 5] = 2.0f; break;              /* a CDF above 1 */
    case 4: dist[l->dist + 5] = NAN; break;
    case 5: lt[spot].cells = 2, lt[spot].dist = 0; break; /* a table on a point */
    case 6: l->dist = IBPT_NO_INDEX; break;               /* cells without a table */
    case 7: l->peak = INFINITY; break;
    case 8: l->flags = 4u; break;                         /* an unknown light flag */
    case 9: lt[spot].flags = IBPT_LIGHT_FLAG_TWO_SIDED; break; /* two-sided on a spot */
    case 10: lt[spot].flags = IBPT_LIGHT_FLAG_NO_DIRECT_LE; break; /* no paths of one segment to drop */
    }
    ASSERT_EQ_INT(ibpt_scene_validate(copy, blob.len, &diag), IBPT_EFORMAT);
  }
  printf("  emitter blob: %u textured emitters valid, and %d hostile edits refused\n", textured, NCASES);
  free(copy);
  free(blob.base);
}

/* Runs every test of this file; any failure aborts with its location. */
int main(int argc, char **argv) {
  if (argc == 2 && strcmp(argv[1], "shared") == 0) {
    printf("shared scene files\n");
    test_shared_scene_files();
    printf("test_scene shared: all passed\n");
    return 0;
  }
  snprintf(g_data_dir, sizeof(g_data_dir), "%s/tests/data",
           test_source_dir());
  snprintf(g_tmp_dir, sizeof(g_tmp_dir), "/tmp/ibpt-test-scene-XXXXXX");
  ASSERT(mkdtemp(g_tmp_dir) != NULL);
  make_tmp_files();

  printf("scene files\n");
  test_scene_files();
  printf("malformed scenes\n");
  test_bad_cases();
  test_bad_special();
  test_load_files();
  printf("geometry\n");
  test_quad();
  test_mesh_transforms();
  test_mesh_uvs();
  test_camera_and_defaults();
  test_desc_caps();
  test_desc_pbr_textures();
  test_pbr_blob();
  test_emitter_blob();
  test_pbr_textures_parse();
  test_lights_blob();

  remove_tmp_files();
  ASSERT(rmdir(g_tmp_dir) == 0);
  printf("test_scene: all passed\n");
  return 0;
}
