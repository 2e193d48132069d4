/*
 * glTF 2.0 import (.gltf with its .bin buffers, and .glb) for scene
 * descriptions.
 *
 * Geometry is decoded by assimp (its glTF 2.0 reader: accessors, sparse
 * accessors, strips and fans, node transforms), from memory, through the
 * same in-memory file system as OBJ/PLY meshes: it serves the model and the
 * buffers that the model names and nothing else. Before assimp sees a
 * byte, the JSON (of the .gltf, or the JSON chunk of the .glb) is checked
 * here with cJSON: every index in range, every accessor inside its buffer
 * view and every view inside its buffer (whose file must be at least that
 * long), URIs relative and inside the folder, the node graph a forest no
 * deeper than GLTF_DEPTH_MAX, the triangles of all mesh instances under
 * the scene cap; the errors name the file and the part, e.g.
 * "model.gltf: meshes[3].primitives[0].indices: ...". Cameras,
 * KHR_lights_punctual lights and materials are read from that JSON
 * directly (their units and conventions are glTF's, without assimp's
 * conversions); the triangles come from assimp's node tree.
 *
 * Materials become glTF metallic-roughness materials (ibpt_desc_pbr_t:
 * factors, KHR_materials_emissive_strength, _transmission, _ior, alpha
 * mode, double-sided) with their textures: PNG images (a file of the
 * bundle or a buffer view) and JPEG images decoded by the image library
 * (sizes checked from the header before the texels are allocated), with
 * the sampler's wrap modes and KHR_texture_transform; other images are
 * named in a warning.
 * Every extension that is used but not rendered is named once; an
 * unsupported required extension is an error.
 */
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include <assimp/postprocess.h>
#include <assimp/cimport.h>
#include <assimp/scene.h>
#include <cjson/cJSON.h>

#include "ibpt/image.h"
#include "internal.h"

/* The JSON of a .gltf (data: URIs included) or of a .glb's JSON chunk:
 * exporters write a few MB for large scenes; cJSON keeps about 10 times
 * the text in memory. */
#define GLTF_JSON_MAX (64u << 20)
/* One data: URI (base64, in the JSON); larger buffers belong in files. */
#define GLTF_DATA_URI_MAX (16u << 20)
/* Entries of any one top-level array (nodes, accessors, ...): far above
 * real files (a city model has tens of thousands of nodes), it bounds the
 * work of the checks below before assimp builds its own copies. */
#define GLTF_ARRAY_MAX (1u << 20)
/* Buffers (files) of one model: exporters write one, tiles a few dozen. */
#define GLTF_BUFFERS_MAX 1024u
/* Primitives over all meshes: each becomes one assimp mesh. */
#define GLTF_PRIMITIVES_MAX 65536u
/* Vertices (POSITION elements) over all primitives: the corners of the
 * scene's triangle cap, unindexed; assimp decodes each primitive's
 * attributes, points and lines included, before any triangle counts. */
#define GLTF_VERTICES_MAX (3.0 * IBPT_SCENE_MAX_TRIANGLES)
/* Depth of the node hierarchy: the traversal recurses. */
#define GLTF_DEPTH_MAX 64u
/* 683 lm/W, the luminous efficacy Blender's importer uses (PBR_WATTS_TO_LUMENS). */
#define GLTF_LM_PER_W 683.0
#define GLTF_PI 3.14159265358979323846

static const char *const supported_ext[] = {"KHR_lights_punctual", "KHR_materials_emissive_strength",
                                            "KHR_materials_transmission", "KHR_materials_ior",
                                            "KHR_texture_transform"};

typedef struct {
  double m[4][4]; /* column-vector convention: p' = m p */
} mat4_t;

typedef struct {
  const char *label;
  char *why;
  ibpt_scene_desc_t *desc;
  const cJSON *root;
  int is_glb;
  size_t bin_len;
  const ibpt_memfile_t *files;
  size_t nfiles;
  const cJSON *nodes, *meshes, *accessors, *views, *buffers, *materials, *cameras, *lights;
  int n_nodes, n_meshes, n_accessors, n_views, n_buffers, n_materials, n_cameras, n_lights;
  /* The entries of each array by index: cJSON_GetArrayItem() walks the
   * list, which made a model of 600,000 nodes quadratic (minutes). */
  const cJSON **ix_nodes, **ix_views, **ix_accessors, **ix_lights, **ix_cameras, **ix_materials;
  const cJSON **ix_buffers, **ix_textures, **ix_images, **ix_samplers;
  const cJSON *textures, *images, *samplers;
  int n_textures, n_images, n_samplers;
  uint32_t *tex_cache; /* per image and colour space: texture index + 1, 0: not loaded */
  const char *bin;     /* a .glb's BIN chunk */
  double *buffer_len;      /* bytes of each buffer */
  const char **buf_data;   /* each buffer's bytes (BIN chunk, bundle file or decoded data: URI) */
  char **buf_owned;        /* the decoded data: URIs, freed at the end */
  unsigned char *visited;  /* per node */
  uint64_t triangles;      /* over all mesh instances */
  /* the camera chosen and where its node puts it */
  int camera_want;
  int camera_default; /* no camera asked for: the first perspective one a node places (default_camera) */
  /* Per camera: whether a node of the scene places it, and the first
   * such node's world matrix. */
  unsigned char *camera_placed;
  mat4_t *camera_world;
  const ibpt_gltf_opts_t *opts;
  /* Animated local transforms at the frame's time (gltf_anim.c), per
   * node; NULL when no frame is asked for. */
  ibpt_gltf_trs_t *anim;
} gl_t;

/* ---- messages ---- */

static int gl_fail(gl_t *g, int err, const char *part, const char *fmt, ...) __attribute__((format(printf, 4, 5)));
static int gl_fail(gl_t *g, int err, const char *part, const char *fmt, ...) {
  char reason[IBPT_WHY_MAX];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(reason, sizeof(reason), fmt, ap);
  va_end(ap);
  snprintf(g->why, IBPT_WHY_MAX, "%.80s: %.80s: %.200s", g->label, part, reason);
  return err;
}

/* ---- JSON access ---- */

static const cJSON *member(const cJSON *o, const char *k) {
  return cJSON_IsObject(o) ? cJSON_GetObjectItemCaseSensitive(o, k) : NULL;
}

/* A top-level (or nested) array: NULL and 0 when absent, an error when not
 * an array or too long. */
static int get_array(gl_t *g, const cJSON *o, const char *key, const char *part, const cJSON **out, int *n) {
  *out = NULL;
  *n = 0;
  const cJSON *a = member(o, key);
  if (a == NULL) return 0;
  if (!cJSON_IsArray(a)) return gl_fail(g, IBPT_EPARSE, part, "must be an array");
  int count = cJSON_GetArraySize(a);
  if ((unsigned)count > GLTF_ARRAY_MAX)
    return gl_fail(g, IBPT_ETOOBIG, part, "%d entries exceed the cap of %u", count, GLTF_ARRAY_MAX);
  *out = a;
  *n = count;
  return 0;
}

/* `def` of get_int() for an optional index without a default: -1. */
#define GL_OPT (-2e9)

/* An integer member in [lo, hi]; `def` when absent (def < lo: required;
 * GL_OPT: optional, -1 when absent). */
static int get_int(gl_t *g, const cJSON *o, const char *key, const char *part, double lo, double hi, double def,
                   double *out) {
  const cJSON *v = member(o, key);
  if (v == NULL && def == GL_OPT) {
    *out = -1;
    return 0;
  }
  if (v == NULL) {
    if (def < lo) return gl_fail(g, IBPT_EPARSE, part, "\"%s\" is missing", key);
    *out = def;
    return 0;
  }
  if (hi < lo) /* an index into an array the file does not have, or has empty */
    return gl_fail(g, IBPT_EPARSE, part, "\"%s\" refers to an entry of an array that is empty or missing", key);
  if (!cJSON_IsNumber(v) || v->valuedouble != floor(v->valuedouble) || v->valuedouble < lo || v->valuedouble > hi)
    return gl_fail(g, IBPT_EPARSE, part, "\"%s\" must be an integer in [%.0f, %.0f]", key, lo, hi);
  *out = v->valuedouble;
  return 0;
}

/* A finite number member in [lo, hi], `def` when absent. */
static int get_num(gl_t *g, const cJSON *o, const char *key, const char *part, double lo, double hi, double def,
                   double *out) {
  const cJSON *v = member(o, key);
  if (v == NULL) {
    *out = def;
    return 0;
  }
  if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble) || v->valuedouble < lo || v->valuedouble > hi)
    return gl_fail(g, IBPT_EPARSE, part, "\"%s\" must be a number in [%g, %g]", key, lo, hi);
  *out = v->valuedouble;
  return 0;
}

/* `n` finite numbers of an array member, `def` kept when absent. */
static int get_nums(gl_t *g, const cJSON *o, const char *key, const char *part, int n, double lim, double *out) {
  const cJSON *v = member(o, key);
  if (v == NULL) return 0;
  if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != n)
    return gl_fail(g, IBPT_EPARSE, part, "\"%s\" must be an array of %d numbers", key, n);
  int i = 0;
  for (const cJSON *it = v->child; it; it = it->next, i++) {
    if (!cJSON_IsNumber(it) || !isfinite(it->valuedouble) || fabs(it->valuedouble) > lim)
      return gl_fail(g, IBPT_EPARSE, part, "\"%s\"[%d] must be a finite number within +-%g", key, i, lim);
    out[i] = it->valuedouble;
  }
  return 0;
}

static const char *get_str(const cJSON *o, const char *key) {
  const cJSON *v = member(o, key);
  return cJSON_IsString(v) ? v->valuestring : NULL;
}

static int is_supported_ext(const char *name) {
  for (size_t i = 0; i < sizeof(supported_ext) / sizeof(supported_ext[0]); i++)
    if (strcmp(name, supported_ext[i]) == 0) return 1;
  return 0;
}

/* An array of the `n` entries of `a`, by index (malloc'ed; NULL on no
 * memory). */
static const cJSON **index_array(const cJSON *a, int n) {
  const cJSON **ix = calloc((size_t)n + 1, sizeof(*ix));
  int i = 0;
  for (const cJSON *it = a ? a->child : NULL; it && ix && i < n; it = it->next) ix[i++] = it;
  return ix;
}

/* ---- URIs ---- */

/* Decodes %XX escapes of `uri` into `out` (`cap` bytes). Returns 0,
 * IBPT_EPARSE for a bad escape, an escaped NUL or '/' (a hidden separator),
 * or IBPT_ETOOLONG when `out` has no room. */
static int uri_decode(const char *uri, char *out, size_t cap) {
  size_t o = 0;
  for (const char *p = uri; *p; p++) {
    int ch = (unsigned char)*p;
    if (ch == '%') {
      if (!isxdigit((unsigned char)p[1]) || !isxdigit((unsigned char)p[2])) return IBPT_EPARSE;
      char hex[3] = {p[1], p[2], 0};
      ch = (int)strtol(hex, NULL, 16);
      if (ch == 0 || ch == '/' || ch == '\\') return IBPT_EPARSE;
      p += 2;
    }
    if (o + 1 >= cap) return IBPT_ETOOLONG;
    out[o++] = (char)ch;
  }
  out[o] = '\0';
  return 0;
}

/*
 * Checks a file URI (buffer or image) against the bundle rules: relative,
 * no scheme, no "..", no backslash, decodable; writes the decoded path.
 * Returns 0 or IBPT_ESCENE with the reason.
 */
static int check_uri(gl_t *g, const char *uri, const char *part, char *path, size_t cap) {
  if (uri[0] == '\0') return gl_fail(g, IBPT_ESCENE, part, "empty uri");
  for (const char *p = uri; *p && *p != '/'; p++)
    if (*p == ':')
      return gl_fail(g, IBPT_ESCENE, part,
                     "uri \"%.64s\" has a scheme: only relative file names inside the model's folder and data: "
                     "URIs are read",
                     uri);
  if (strchr(uri, '\\') != NULL) return gl_fail(g, IBPT_ESCENE, part, "uri \"%.64s\" contains a backslash", uri);
  if (uri_decode(uri, path, cap) != 0)
    return gl_fail(g, IBPT_ESCENE, part, "uri \"%.64s\" has a bad %%-escape or is too long", uri);
  if (path[0] == '/') return gl_fail(g, IBPT_ESCENE, part, "uri \"%.64s\" is an absolute path", uri);
  for (const char *p = path; *p;) {
    const char *e = strchr(p, '/');
    size_t n = e ? (size_t)(e - p) : strlen(p);
    if (n == 2 && p[0] == '.' && p[1] == '.')
      return gl_fail(g, IBPT_ESCENE, part, "uri \"%.64s\" leaves the model's folder (\"..\")", uri);
    p += n;
    if (*p == '/') p++;
  }
  return 0;
}

/* The file served under `uri` (as written, or decoded), or NULL. */
static const ibpt_memfile_t *find_file(const gl_t *g, const char *uri, const char *path) {
  for (size_t i = 0; i < g->nfiles; i++)
    if (strcmp(g->files[i].name, uri) == 0 || strcmp(g->files[i].name, path) == 0) return &g->files[i];
  return NULL;
}

/* ---- checks of the JSON ---- */

/* ---- the bytes behind the JSON ----
 *
 * assimp's glTF 2.0 reader (Debian's 5.2) trusts what the data says as
 * much as what the JSON says: a sparse accessor's indices and a
 * primitive's vertex indices are used to address memory unchecked. So
 * every buffer's bytes are at hand during the checks (the BIN chunk, a
 * file of the bundle, or a data: URI decoded here), the index values are
 * checked, and assimp is later served each buffer as a plain file of
 * exactly its bytes (see "the model assimp reads" below). */

static int comp_size(double ct);

/* The 6-bit value of base64 character `c`, or -1 (a sentinel, not an
 * error code) for a character outside the alphabet. */
static int b64_value(int c) {
  if (c >= 'A' && c <= 'Z') return c - 'A';
  if (c >= 'a' && c <= 'z') return c - 'a' + 26;
  if (c >= '0' && c <= '9') return c - '0' + 52;
  if (c == '+') return 62;
  if (c == '/') return 63;
  return -1;
}

/* Decodes the `n` base64 characters at `p` (strict: only the alphabet,
 * '=' padding at the end) into buffer `bi`, which must then hold at least
 * `need` bytes. */
static int decode_data_uri(gl_t *g, int bi, const char *p, size_t n, double need, const char *part) {
  if (n % 4 != 0) return gl_fail(g, IBPT_EPARSE, part, "data: URI: base64 of %zu characters (not a multiple of 4)", n);
  size_t pad = n >= 1 && p[n - 1] == '=' ? (n >= 2 && p[n - 2] == '=' ? 2 : 1) : 0;
  char *out = malloc(n / 4 * 3 + 1);
  if (out == NULL) return gl_fail(g, IBPT_ENOMEM, part, "out of memory");
  size_t o = 0;
  for (size_t i = 0; i < n; i += 4) {
    int v[4];
    for (int k = 0; k < 4; k++) {
      v[k] = i + k >= n - pad ? 0 : b64_value((unsigned char)p[i + k]);
      if (v[k] < 0) {
        free(out);
        return gl_fail(g, IBPT_EPARSE, part, "data: URI: character %zu is not base64", i + k);
      }
    }
    uint32_t w = (uint32_t)v[0] << 18 | (uint32_t)v[1] << 12 | (uint32_t)v[2] << 6 | (uint32_t)v[3];
    out[o++] = (char)(w >> 16);
    out[o++] = (char)(w >> 8);
    out[o++] = (char)w;
  }
  o -= pad;
  if ((double)o < need) {
    free(out);
    return gl_fail(g, IBPT_EPARSE, part, "data: URI holds %zu bytes, fewer than byteLength %.0f", o, need);
  }
  g->buf_owned[bi] = out;
  g->buf_data[bi] = out;
  return 0;
}

/* Checks that the `count` unsigned integers of component type `ct` at
 * byte `off` of view `vi` (`stride` bytes apart; 0: packed) are all below
 * `limit`. The view is inside its buffer (check_views) and the elements
 * inside the view (check_in_view). */
static int check_uints_below(gl_t *g, const char *part, const char *what, int vi, double off, double count, int ct,
                             double stride, double limit) {
  const cJSON *v = g->ix_views[vi];
  int bi = (int)member(v, "buffer")->valuedouble;
  const cJSON *vo = member(v, "byteOffset");
  size_t es = (size_t)comp_size(ct), step = stride > 0 ? (size_t)stride : es;
  const unsigned char *p = (const unsigned char *)g->buf_data[bi];
  if (p == NULL) return gl_fail(g, IBPT_EPARSE, part, "the bytes of buffer %d are not at hand", bi);
  p += (size_t)(vo ? vo->valuedouble : 0) + (size_t)off;
  for (size_t k = 0; k < (size_t)count; k++, p += step) {
    uint32_t x = es == 1 ? p[0] : es == 2 ? (uint32_t)(p[0] | p[1] << 8) : (uint32_t)p[0] | (uint32_t)p[1] << 8 |
                                                                          (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
    if ((double)x >= limit)
      return gl_fail(g, IBPT_EPARSE, part, "%s %zu is %u, not below %.0f", what, k, x, limit);
  }
  return 0;
}


static int check_extensions(gl_t *g) {
  const cJSON *a;
  int n, err;
  if ((err = get_array(g, g->root, "extensionsRequired", "extensionsRequired", &a, &n))) return err;
  for (const cJSON *it = a ? a->child : NULL; it; it = it->next)
    if (!cJSON_IsString(it) || !is_supported_ext(it->valuestring))
      return gl_fail(g, IBPT_ESCENE, "extensionsRequired", "extension \"%.64s\" is required but not supported",
                     cJSON_IsString(it) ? it->valuestring : "?");
  if ((err = get_array(g, g->root, "extensionsUsed", "extensionsUsed", &a, &n))) return err;
  for (const cJSON *it = a ? a->child : NULL; it; it = it->next)
    if (!cJSON_IsString(it))
      return gl_fail(g, IBPT_EPARSE, "extensionsUsed", "entries must be extension names (strings)");
  for (const cJSON *it = a ? a->child : NULL; it; it = it->next)
    if (!is_supported_ext(it->valuestring))
      ibpt_scene_desc_warn(g->desc, "%.100s: extension %.64s is not supported and is ignored", g->label,
                           it->valuestring);
  return 0;
}

/* The JSON types of what the checks below and the readers here take for
 * granted: every entry of a top-level array (and of the lights) an
 * object, "extensions" objects, an image's uri and mimeType
 * strings (a MIME type "type/subtype"). A mistyped member is an error
 * naming it, never a surprise further on. */
static int check_shapes(gl_t *g) {
  static const char *const keys[] = {"nodes",   "meshes",   "accessors", "bufferViews", "buffers", "materials",
                                     "cameras", "textures", "images",    "samplers",    "scenes",  "skins",
                                     "animations"};
  char part[64];
  for (size_t k = 0; k < sizeof(keys) / sizeof(keys[0]) + 1; k++) {
    const cJSON *a = k < sizeof(keys) / sizeof(keys[0]) ? member(g->root, keys[k]) : g->lights;
    const char *name = k < sizeof(keys) / sizeof(keys[0]) ? keys[k] : "KHR_lights_punctual.lights";
    if (a != NULL && !cJSON_IsArray(a)) return gl_fail(g, IBPT_EPARSE, name, "must be an array");
    int i = 0;
    for (const cJSON *it = a ? a->child : NULL; it; it = it->next, i++) {
      snprintf(part, sizeof(part), "%s[%d]", name, i);
      if (!cJSON_IsObject(it)) return gl_fail(g, IBPT_EPARSE, part, "must be an object");
      const cJSON *ext = member(it, "extensions");
      if (ext && !cJSON_IsObject(ext))
        return gl_fail(g, IBPT_EPARSE, part, "\"extensions\" must be an object");
    }
  }
  const cJSON *ext = member(g->root, "extensions");
  if (ext && !cJSON_IsObject(ext)) return gl_fail(g, IBPT_EPARSE, "extensions", "must be an object");
  int i = 0;
  for (const cJSON *im = g->images ? g->images->child : NULL; im; im = im->next, i++) {
    snprintf(part, sizeof(part), "images[%d]", i);
    const cJSON *u = member(im, "uri"), *mt = member(im, "mimeType");
    if (u && !cJSON_IsString(u)) return gl_fail(g, IBPT_EPARSE, part, "\"uri\" must be a string");
    const char *slash = cJSON_IsString(mt) ? strchr(mt->valuestring, '/') : NULL;
    if (mt && (slash == NULL || slash == mt->valuestring || slash[1] == '\0' || strchr(slash + 1, '/')))
      return gl_fail(g, IBPT_EPARSE, part, "\"mimeType\" must be a MIME type such as \"image/png\"");
  }
  return 0;
}

static int check_buffers(gl_t *g) {
  char part[64], path[1024];
  if ((unsigned)g->n_buffers > GLTF_BUFFERS_MAX)
    return gl_fail(g, IBPT_ETOOBIG, "buffers", "%d buffers exceed the cap of %u", g->n_buffers, GLTF_BUFFERS_MAX);
  g->buffer_len = calloc((size_t)g->n_buffers + 1, sizeof(double));
  g->buf_data = calloc((size_t)g->n_buffers + 1, sizeof(*g->buf_data));
  g->buf_owned = calloc((size_t)g->n_buffers + 1, sizeof(*g->buf_owned));
  if (!g->buffer_len || !g->buf_data || !g->buf_owned) return gl_fail(g, IBPT_ENOMEM, "buffers", "out of memory");
  int i = 0;
  for (const cJSON *b = g->buffers ? g->buffers->child : NULL; b; b = b->next, i++) {
    snprintf(part, sizeof(part), "buffers[%d]", i);
    double len;
    int err = get_int(g, b, "byteLength", part, 1, IBPT_MESH_FILE_MAX, -1, &len);
    if (err) return err;
    g->buffer_len[i] = len;
    const cJSON *u = member(b, "uri");
    if (u == NULL) {
      if (!g->is_glb || i != 0)
        return gl_fail(g, IBPT_EPARSE, part, "has no uri (only the first buffer of a .glb may use its BIN chunk)");
      if ((double)g->bin_len < len)
        return gl_fail(g, IBPT_EPARSE, part, "byteLength %.0f exceeds the %zu bytes of the BIN chunk", len,
                       g->bin_len);
      g->buf_data[i] = g->bin;
      continue;
    }
    if (!cJSON_IsString(u)) return gl_fail(g, IBPT_EPARSE, part, "\"uri\" must be a string");
    const char *uri = u->valuestring;
    if (strncmp(uri, "data:", 5) == 0) {
      size_t ul = strlen(uri);
      if (ul > GLTF_DATA_URI_MAX)
        return gl_fail(g, IBPT_ETOOBIG, part, "data: URI of %zu bytes exceeds the cap of %u (GLTF_DATA_URI_MAX)",
                       ul, GLTF_DATA_URI_MAX);
      const char *comma = strchr(uri, ',');
      if (comma == NULL || comma - uri < 12 || memcmp(comma - 7, ";base64", 7) != 0)
        return gl_fail(g, IBPT_EPARSE, part, "data: URI must be base64 (\"data:...;base64,...\")");
      size_t chars = ul - (size_t)(comma + 1 - uri);
      if ((double)(chars / 4 * 3) + 3 < len)
        return gl_fail(g, IBPT_EPARSE, part, "data: URI holds fewer than byteLength %.0f bytes", len);
      if ((err = decode_data_uri(g, i, comma + 1, chars, len, part))) return err;
      continue;
    }
    if ((err = check_uri(g, uri, part, path, sizeof(path)))) return err;
    const ibpt_memfile_t *f = find_file(g, uri, path);
    if (f == NULL) return gl_fail(g, IBPT_EIO, part, "file \"%.200s\" is missing", path);
    if ((double)f->len < len)
      return gl_fail(g, IBPT_EPARSE, part, "file \"%.200s\" has %zu bytes, fewer than byteLength %.0f", path,
                     f->len, len);
    g->buf_data[i] = f->data;
  }
  return 0;
}

static int check_views(gl_t *g) {
  char part[64];
  int i = 0;
  for (const cJSON *v = g->views ? g->views->child : NULL; v; v = v->next, i++) {
    snprintf(part, sizeof(part), "bufferViews[%d]", i);
    double b, off, len, stride;
    int err;
    if ((err = get_int(g, v, "buffer", part, 0, g->n_buffers - 1, -1, &b))) return err;
    if ((err = get_int(g, v, "byteOffset", part, 0, IBPT_MESH_FILE_MAX, 0, &off))) return err;
    if ((err = get_int(g, v, "byteLength", part, 1, IBPT_MESH_FILE_MAX, -1, &len))) return err;
    if ((err = get_int(g, v, "byteStride", part, 4, 252, 4, &stride))) return err;
    if (off + len > g->buffer_len[(int)b])
      return gl_fail(g, IBPT_EPARSE, part, "bytes [%.0f, %.0f) lie outside buffer %d of %.0f bytes", off, off + len,
                     (int)b, g->buffer_len[(int)b]);
  }
  return 0;
}

static int comp_size(double ct) {
  switch ((int)ct) {
  case 5120: case 5121: return 1;
  case 5122: case 5123: return 2;
  case 5125: case 5126: return 4;
  default: return 0;
  }
}

static int type_comps(const char *t) {
  static const struct { const char *n; int c; } types[] = {{"SCALAR", 1}, {"VEC2", 2}, {"VEC3", 3}, {"VEC4", 4},
                                                           {"MAT2", 4},   {"MAT3", 9}, {"MAT4", 16}};
  for (size_t i = 0; t && i < sizeof(types) / sizeof(types[0]); i++)
    if (strcmp(t, types[i].n) == 0) return types[i].c;
  return 0;
}

/* Checks that `count` elements of `elem` bytes from `off` in view `vi`
 * stay inside the view. */
static int check_in_view(gl_t *g, const char *part, int vi, double off, double count, double elem) {
  const cJSON *v = g->ix_views[vi];
  double vlen = 0, stride = 0;
  const cJSON *s = member(v, "byteStride");
  vlen = member(v, "byteLength")->valuedouble;
  stride = s ? s->valuedouble : elem;
  if (stride < elem) stride = elem;
  if (off + stride * (count - 1) + elem > vlen)
    return gl_fail(g, IBPT_EPARSE, part, "%.0f elements of %.0f bytes (stride %.0f) from byte %.0f exceed buffer view %d of %.0f bytes",
                   count, elem, stride, off, vi, vlen);
  return 0;
}

static int check_accessors(gl_t *g) {
  char part[96];
  int i = 0;
  for (const cJSON *a = g->accessors ? g->accessors->child : NULL; a; a = a->next, i++) {
    snprintf(part, sizeof(part), "accessors[%d]", i);
    double ct, count, off, vi;
    int err;
    if ((err = get_int(g, a, "componentType", part, 5120, 5126, -1, &ct))) return err;
    int cs = comp_size(ct), nc = type_comps(get_str(a, "type"));
    if (cs == 0) return gl_fail(g, IBPT_EPARSE, part, "componentType %.0f is not a glTF component type", ct);
    if (nc == 0) return gl_fail(g, IBPT_EPARSE, part, "\"type\" must be SCALAR, VEC2..4 or MAT2..4");
    if ((err = get_int(g, a, "count", part, 1, IBPT_SCENE_MAX_TRIANGLES * 3.0, -1, &count))) return err;
    if ((err = get_int(g, a, "byteOffset", part, 0, IBPT_MESH_FILE_MAX, 0, &off))) return err;
    if ((err = get_int(g, a, "bufferView", part, 0, g->n_views - 1, GL_OPT, &vi))) return err;
    if (member(a, "bufferView") != NULL && (err = check_in_view(g, part, (int)vi, off, count, (double)cs * nc)))
      return err;
    const cJSON *sp = member(a, "sparse");
    if (sp != NULL) {
      snprintf(part, sizeof(part), "accessors[%d].sparse", i);
      double sc, ivi, vvi, ioff, voff, ict;
      const cJSON *ix = member(sp, "indices"), *vx = member(sp, "values");
      if ((err = get_int(g, sp, "count", part, 1, count, -1, &sc))) return err;
      if (!cJSON_IsObject(ix) || !cJSON_IsObject(vx))
        return gl_fail(g, IBPT_EPARSE, part, "needs \"indices\" and \"values\" objects");
      if ((err = get_int(g, ix, "bufferView", part, 0, g->n_views - 1, -1, &ivi))) return err;
      if ((err = get_int(g, ix, "byteOffset", part, 0, IBPT_MESH_FILE_MAX, 0, &ioff))) return err;
      if ((err = get_int(g, ix, "componentType", part, 5121, 5125, -1, &ict))) return err;
      if (ict != 5121 && ict != 5123 && ict != 5125)
        return gl_fail(g, IBPT_EPARSE, part, "indices.componentType must be an unsigned integer type");
      if ((err = check_in_view(g, part, (int)ivi, ioff, sc, comp_size(ict)))) return err;
      if ((err = get_int(g, vx, "bufferView", part, 0, g->n_views - 1, -1, &vvi))) return err;
      if ((err = get_int(g, vx, "byteOffset", part, 0, IBPT_MESH_FILE_MAX, 0, &voff))) return err;
      if ((err = check_in_view(g, part, (int)vvi, voff, sc, (double)cs * nc))) return err;
      /* assimp writes each value at its index unchecked. */
      if ((err = check_uints_below(g, part, "indices: entry", (int)ivi, ioff, sc, (int)ict, 0, count))) return err;
    }
  }
  return 0;
}

/* The accessor `key` of `o` (required or not), checked to be of one of
 * the types given; its element count in *count. */
static int check_attr(gl_t *g, const cJSON *o, const char *key, const char *part, int required, const char *type,
                      int float_only, double *count) {
  char sub[128];
  snprintf(sub, sizeof(sub), "%s.%s", part, key);
  const cJSON *v = member(o, key);
  *count = 0;
  if (v == NULL) return required ? gl_fail(g, IBPT_EPARSE, part, "\"%s\" is missing", key) : 0;
  if (!cJSON_IsNumber(v) || v->valuedouble != floor(v->valuedouble) || v->valuedouble < 0 ||
      v->valuedouble >= g->n_accessors)
    return gl_fail(g, IBPT_EPARSE, sub, "must be an accessor index below %d", g->n_accessors);
  const cJSON *a = g->ix_accessors[(int)v->valuedouble];
  const char *t = get_str(a, "type");
  double ct = member(a, "componentType")->valuedouble;
  if (t == NULL || strcmp(t, type) != 0)
    return gl_fail(g, IBPT_EPARSE, sub, "accessor %d must be of type %s", (int)v->valuedouble, type);
  if (float_only && ct != 5126)
    return gl_fail(g, IBPT_ESCENE, sub, "accessor %d must hold floats (KHR_mesh_quantization is not supported)",
                   (int)v->valuedouble);
  if (!float_only && ct != 5121 && ct != 5123 && ct != 5125)
    return gl_fail(g, IBPT_EPARSE, sub, "accessor %d must hold unsigned integers", (int)v->valuedouble);
  *count = member(a, "count")->valuedouble;
  return 0;
}

/* Checks that the vertex indices of primitive `p` (its "indices"
 * accessor, checked by check_attr, and that accessor's sparse values) are
 * below `npos`, the primitive's vertex count: assimp 5.2 indexes its
 * vertex arrays with them before any check of ours could run. */
static int check_index_values(gl_t *g, const cJSON *p, const char *part, double npos) {
  char sub[128];
  snprintf(sub, sizeof(sub), "%s.indices", part);
  const cJSON *a = g->ix_accessors[(int)member(p, "indices")->valuedouble];
  int ct = (int)member(a, "componentType")->valuedouble, err;
  double count = member(a, "count")->valuedouble;
  const cJSON *vi = member(a, "bufferView"), *ao = member(a, "byteOffset");
  if (vi != NULL) {
    const cJSON *st = member(g->ix_views[(int)vi->valuedouble], "byteStride");
    if ((err = check_uints_below(g, sub, "vertex index", (int)vi->valuedouble, ao ? ao->valuedouble : 0, count, ct,
                                 st ? st->valuedouble : 0, npos)))
      return err;
  }
  const cJSON *vx = member(member(a, "sparse"), "values");
  if (vx != NULL) {
    const cJSON *vo = member(vx, "byteOffset");
    double sc = member(member(a, "sparse"), "count")->valuedouble;
    if ((err = check_uints_below(g, sub, "sparse vertex index", (int)member(vx, "bufferView")->valuedouble,
                                 vo ? vo->valuedouble : 0, sc, ct, 0, npos)))
      return err;
  }
  return 0;
}

/* Checks meshes; writes each mesh's triangle count into tris[]. */
static int check_meshes(gl_t *g, double *tris) {
  char part[96];
  unsigned prims = 0;
  double vertices = 0;
  int i = 0;
  for (const cJSON *m = g->meshes ? g->meshes->child : NULL; m; m = m->next, i++) {
    snprintf(part, sizeof(part), "meshes[%d]", i);
    const cJSON *pa;
    int np, err;
    if ((err = get_array(g, m, "primitives", part, &pa, &np))) return err;
    if (np == 0) return gl_fail(g, IBPT_EPARSE, part, "has no primitives");
    if ((prims += (unsigned)np) > GLTF_PRIMITIVES_MAX)
      return gl_fail(g, IBPT_ETOOBIG, part, "more than %u primitives in all", GLTF_PRIMITIVES_MAX);
    int k = 0;
    tris[i] = 0;
    for (const cJSON *p = pa->child; p; p = p->next, k++) {
      snprintf(part, sizeof(part), "meshes[%d].primitives[%d]", i, k);
      const cJSON *at = member(p, "attributes");
      if (!cJSON_IsObject(at)) return gl_fail(g, IBPT_EPARSE, part, "\"attributes\" must be an object");
      double npos, nn, ni, mode, mat;
      if ((err = check_attr(g, at, "POSITION", part, 1, "VEC3", 1, &npos))) return err;
      if ((err = check_attr(g, at, "NORMAL", part, 0, "VEC3", 1, &nn))) return err;
      if (nn != 0 && nn != npos)
        return gl_fail(g, IBPT_EPARSE, part, "NORMAL has %.0f elements, POSITION %.0f", nn, npos);
      double nuv, ntan;
      if ((err = check_attr(g, at, "TEXCOORD_0", part, 0, "VEC2", 1, &nuv))) return err;
      if ((err = check_attr(g, at, "TANGENT", part, 0, "VEC4", 1, &ntan))) return err;
      if ((nuv != 0 && nuv != npos) || (ntan != 0 && ntan != npos))
        return gl_fail(g, IBPT_EPARSE, part, "TEXCOORD_0 or TANGENT has not the %.0f elements of POSITION", npos);
      if ((err = check_attr(g, p, "indices", part, 0, "SCALAR", 0, &ni))) return err;
      if (ni > 0 && (err = check_index_values(g, p, part, npos))) return err;
      if ((err = get_int(g, p, "mode", part, 0, 6, 4, &mode))) return err;
      if ((err = get_int(g, p, "material", part, 0, g->n_materials - 1, GL_OPT, &mat))) return err;
      if (member(p, "targets") != NULL)
        ibpt_scene_desc_warn(g->desc, "%.100s: morph targets are not supported (the base shape is rendered)",
                             g->label);
      /* assimp decodes every attribute of every primitive (once per
       * mesh), whatever its triangles: as many vertices in all as the
       * scene's triangle cap has corners. */
      if ((vertices += npos) > GLTF_VERTICES_MAX)
        return gl_fail(g, IBPT_ETOOBIG, part, "more than %.0f vertices over all primitives (GLTF_VERTICES_MAX)",
                       GLTF_VERTICES_MAX);
      double n = ni > 0 ? ni : npos;
      if (mode < 4) {
        ibpt_scene_desc_warn(g->desc, "%.100s: points and lines (primitive mode %.0f) are not rendered", g->label,
                             mode);
      } else if (mode == 4) {
        tris[i] += floor(n / 3);
      } else if (n >= 3) {
        tris[i] += n - 2;
      }
    }
  }
  return 0;
}

static void mat4_identity(mat4_t *m) {
  memset(m, 0, sizeof(*m));
  for (int i = 0; i < 4; i++) m->m[i][i] = 1.0;
}

static void mat4_mul(const mat4_t *a, const mat4_t *b, mat4_t *out) {
  mat4_t r;
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++) {
      double s = 0;
      for (int k = 0; k < 4; k++) s += a->m[i][k] * b->m[k][j];
      r.m[i][j] = s;
    }
  *out = r;
}

/* A node's local transform: "matrix" (column-major) or T * R * S, with
 * the animated properties of node `ni` at the frame's time. */
static int node_local(gl_t *g, int ni, const cJSON *n, const char *part, mat4_t *out) {
  double mat[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  double t[3] = {0, 0, 0}, r[4] = {0, 0, 0, 1}, s[3] = {1, 1, 1};
  int err;
  if ((err = get_nums(g, n, "matrix", part, 16, IBPT_SCENE_COORD_MAX, mat))) return err;
  if ((err = get_nums(g, n, "translation", part, 3, IBPT_SCENE_COORD_MAX, t))) return err;
  if ((err = get_nums(g, n, "rotation", part, 4, 2.0, r))) return err;
  if ((err = get_nums(g, n, "scale", part, 3, IBPT_SCENE_COORD_MAX, s))) return err;
  const ibpt_gltf_trs_t *an = g->anim ? &g->anim[ni] : NULL;
  if (an && an->has && member(n, "matrix") != NULL)
    return gl_fail(g, IBPT_EPARSE, part, "is animated, so it must not have a \"matrix\" (glTF 2.0, 5.25)");
  if (an && (an->has & 1u)) memcpy(t, an->t, sizeof(t));
  if (an && (an->has & 2u)) memcpy(r, an->r, sizeof(r));
  if (an && (an->has & 4u)) memcpy(s, an->s, sizeof(s));
  if (member(n, "matrix") != NULL) {
    for (int i = 0; i < 4; i++)
      for (int j = 0; j < 4; j++) out->m[i][j] = mat[4 * j + i];
    return 0;
  }
  double ql = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]);
  if (!(ql > 1e-6)) return gl_fail(g, IBPT_EPARSE, part, "\"rotation\" is not a unit quaternion");
  double x = r[0] / ql, y = r[1] / ql, z = r[2] / ql, w = r[3] / ql;
  double R[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
                    {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
                    {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}};
  mat4_identity(out);
  for (int i = 0; i < 3; i++) {
    for (int j = 0; j < 3; j++) out->m[i][j] = R[i][j] * s[j];
    out->m[i][3] = t[i];
  }
  return 0;
}

/* `m` applied to a point (w = 1) or a direction (w = 0), then the
 * placement. */
static void place(const gl_t *g, const mat4_t *m, const double in[3], double w, double out[3]) {
  double a[3];
  for (int i = 0; i < 3; i++) a[i] = m->m[i][0] * in[0] + m->m[i][1] * in[1] + m->m[i][2] * in[2] + m->m[i][3] * w;
  const ibpt_xform_t *xf = g->opts->xf;
  for (int i = 0; i < 3; i++)
    out[i] = xf->lin[i][0] * a[0] + xf->lin[i][1] * a[1] + xf->lin[i][2] * a[2] + (w != 0 ? xf->trans[i] : 0.0);
}

static int add_light(gl_t *g, int li, const mat4_t *world, const char *part) {
  char lp[64];
  snprintf(lp, sizeof(lp), "KHR_lights_punctual.lights[%d]", li);
  const cJSON *l = g->ix_lights[li];
  const char *type = get_str(l, "type");
  double color[3] = {1, 1, 1}, inten = 0, inner = 0, outer = 0;
  int err;
  if ((err = get_nums(g, l, "color", lp, 3, 1e9, color))) return err;
  for (int i = 0; i < 3; i++)
    if (color[i] < 0) return gl_fail(g, IBPT_EPARSE, lp, "\"color\" must be >= 0");
  if ((err = get_num(g, l, "intensity", lp, 0, 1e18, 1.0, &inten))) return err;
  ibpt_desc_light_t L;
  memset(&L, 0, sizeof(L));
  double o[3] = {0, 0, 0}, d[3] = {0, 0, -1}, pos[3], dir[3];
  place(g, world, o, 1, pos);
  place(g, world, d, 0, dir);
  double dl = sqrt(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
  if (!(dl > 0) || !isfinite(dl)) return gl_fail(g, IBPT_ESCENE, part, "the light's node transform is singular");
  for (int i = 0; i < 3; i++) {
    if (!(fabs(pos[i]) <= IBPT_SCENE_COORD_MAX)) return gl_fail(g, IBPT_ESCENE, part, "light position out of range");
    L.pos[i] = (float)pos[i];
    L.dir[i] = (float)(dir[i] / dl);
    /* Blender's importer: W = cd * 4 pi / 683 for point and spot, W/m^2 =
     * lux / 683 for a sun; see docs/scene-format.md. */
    L.emission[i] = (float)(color[i] * inten / GLTF_LM_PER_W);
  }
  if (type && strcmp(type, "point") == 0) {
    L.type = IBPT_LIGHT_POINT;
  } else if (type && strcmp(type, "directional") == 0) {
    L.type = IBPT_LIGHT_DIRECTIONAL;
  } else if (type && strcmp(type, "spot") == 0) {
    const cJSON *sp = member(l, "spot");
    if ((err = get_num(g, sp, "outerConeAngle", lp, 1e-6, GLTF_PI / 2, GLTF_PI / 4, &outer))) return err;
    if ((err = get_num(g, sp, "innerConeAngle", lp, 0, outer * (1 - 1e-6), 0, &inner))) return err;
    L.type = IBPT_LIGHT_SPOT;
    ibpt_light_spot_cone(outer * 180.0 / GLTF_PI, inner * 180.0 / GLTF_PI, &L);
  } else {
    return gl_fail(g, IBPT_EPARSE, lp, "\"type\" must be point, spot or directional");
  }
  ibpt_scene_desc_t *desc = g->desc;
  if (desc->num_lights >= IBPT_SCENE_MAX_LIGHTS)
    return gl_fail(g, IBPT_ETOOBIG, part, "more than %u lights (IBPT_SCENE_MAX_LIGHTS)", IBPT_SCENE_MAX_LIGHTS);
  ibpt_desc_light_t *nl = realloc(desc->lights, (desc->num_lights + 1) * sizeof(*nl));
  if (!nl) return gl_fail(g, IBPT_ENOMEM, part, "out of memory");
  desc->lights = nl;
  nl[desc->num_lights++] = L;
  return 0;
}

/* Visits node `ni` and its subtree: cycles, depth, indices, triangle
 * count of the instances, lights and the chosen camera. */
static int visit_node(gl_t *g, int ni, const mat4_t *parent, unsigned depth, const double *tris) {
  char part[64];
  snprintf(part, sizeof(part), "nodes[%d]", ni);
  if (depth > GLTF_DEPTH_MAX)
    return gl_fail(g, IBPT_ETOOBIG, part, "lies deeper than %u levels in the hierarchy", GLTF_DEPTH_MAX);
  if (g->visited[ni])
    return gl_fail(g, IBPT_EPARSE, part, "appears twice in the hierarchy (a cycle, or two parents)");
  g->visited[ni] = 1;
  const cJSON *n = g->ix_nodes[ni];
  if (!cJSON_IsObject(n)) return gl_fail(g, IBPT_EPARSE, part, "must be an object");
  mat4_t local, world;
  int err;
  if ((err = node_local(g, ni, n, part, &local))) return err;
  mat4_mul(parent, &local, &world);
  double v;
  if ((err = get_int(g, n, "mesh", part, 0, g->n_meshes - 1, GL_OPT, &v))) return err;
  if (member(n, "mesh") != NULL) g->triangles += (uint64_t)tris[(int)v];
  if (member(n, "skin") != NULL)
    ibpt_scene_desc_warn(g->desc, "%.100s: skins are not supported (meshes are rendered in their bind pose)",
                         g->label);
  if ((err = get_int(g, n, "camera", part, 0, g->n_cameras - 1, GL_OPT, &v))) return err;
  if (member(n, "camera") != NULL && !g->camera_placed[(int)v]) {
    g->camera_placed[(int)v] = 1;
    g->camera_world[(int)v] = world;
  }
  const cJSON *ext = member(member(n, "extensions"), "KHR_lights_punctual");
  if (ext != NULL) {
    if ((err = get_int(g, ext, "light", part, 0, g->n_lights - 1, -1, &v))) return err;
    if ((err = add_light(g, (int)v, &world, part))) return err;
  }
  const cJSON *ch;
  int nch;
  if ((err = get_array(g, n, "children", part, &ch, &nch))) return err;
  for (const cJSON *c = ch ? ch->child : NULL; c; c = c->next) {
    if (!cJSON_IsNumber(c) || c->valuedouble != floor(c->valuedouble) || c->valuedouble < 0 ||
        c->valuedouble >= g->n_nodes)
      return gl_fail(g, IBPT_EPARSE, part, "\"children\" must hold node indices below %d", g->n_nodes);
    if ((err = visit_node(g, (int)c->valuedouble, &world, depth + 1, tris))) return err;
  }
  return 0;
}

/* The index of the camera that opts ask for, -1 for none, or an error. */
static int choose_camera(gl_t *g, int *out) {
  const ibpt_gltf_opts_t *o = g->opts;
  *out = -1;
  if (o->camera_name != NULL) {
    int i = 0;
    for (const cJSON *c = g->cameras ? g->cameras->child : NULL; c; c = c->next, i++) {
      const char *nm = get_str(c, "name");
      if (nm && strcmp(nm, o->camera_name) == 0) return *out = i, 0;
    }
    /* Blender names the camera object's node, not always the camera. */
    i = 0;
    for (const cJSON *n = g->nodes ? g->nodes->child : NULL; n; n = n->next, i++) {
      const char *nm = get_str(n, "name");
      const cJSON *cam = member(n, "camera");
      if (nm && cJSON_IsNumber(cam) && strcmp(nm, o->camera_name) == 0 && cam->valuedouble >= 0 &&
          cam->valuedouble < g->n_cameras)
        return *out = (int)cam->valuedouble, 0;
    }
    return gl_fail(g, IBPT_ESCENE, "cameras", "no camera (or camera node) is named \"%.64s\"", o->camera_name);
  }
  if (o->camera_index >= 0) {
    if (o->camera_index >= g->n_cameras)
      return gl_fail(g, IBPT_ESCENE, "cameras", "camera %ld asked for, the file has %d", o->camera_index,
                     g->n_cameras);
    return *out = (int)o->camera_index, 0;
  }
  g->camera_default = o->camera_default; /* chosen once the nodes are visited */
  return 0;
}

/* No camera asked for: the first perspective camera that a node of the
 * scene places. Cameras before it are skipped, named in a warning, rather
 * than refusing a file that was not asked for them: an orthographic one
 * (Blender exports them) or one no node places (a camera kept in the
 * file but not in its scene); asked for by name or index, either is an
 * error (make_camera). -1 when there is none. */
static int default_camera(gl_t *g) {
  int first = -1;
  for (int i = 0; i < g->n_cameras && first < 0; i++) {
    const char *type = get_str(g->ix_cameras[i], "type");
    if (type && strcmp(type, "perspective") == 0 && g->camera_placed[i]) first = i;
  }
  char skipped[200] = "";
  size_t len = 0;
  for (int i = 0; i < (first < 0 ? g->n_cameras : first) && len + 40 < sizeof(skipped); i++) {
    const char *type = get_str(g->ix_cameras[i], "type");
    int persp = type && strcmp(type, "perspective") == 0;
    len += (size_t)snprintf(skipped + len, sizeof(skipped) - len, "%scameras[%d] (%s)", len ? ", " : "", i,
                            persp ? "no node places it" : "not perspective");
  }
  if (first > 0)
    ibpt_scene_desc_warn(g->desc, "%.100s: cameras[%d] is used, the first perspective camera a node places; "
                         "skipped: %s", g->label, first, skipped);
  else if (first < 0 && g->n_cameras > 0)
    ibpt_scene_desc_warn(g->desc, "%.100s: no perspective camera is placed by a node of the scene (skipped: %s)",
                         g->label, skipped);
  return first;
}

static int make_camera(gl_t *g, int ci, ibpt_desc_camera_t *cam) {
  char part[64];
  snprintf(part, sizeof(part), "cameras[%d]", ci);
  const cJSON *c = g->ix_cameras[ci];
  const char *type = get_str(c, "type");
  if (type == NULL || strcmp(type, "perspective") != 0)
    return gl_fail(g, IBPT_ESCENE, part, "only perspective cameras are supported (this one is \"%.32s\")",
                   type ? type : "?");
  double yfov = 0;
  int err = get_num(g, member(c, "perspective"), "yfov", part, 1e-4, GLTF_PI - 1e-4, -1, &yfov);
  if (err) return err;
  if (yfov < 0) return gl_fail(g, IBPT_EPARSE, part, "perspective.yfov is missing");
  if (!g->camera_placed[ci]) return gl_fail(g, IBPT_ESCENE, part, "no node of the scene places this camera");
  const mat4_t *world = &g->camera_world[ci];
  double o[3] = {0, 0, 0}, f[3] = {0, 0, -1}, u[3] = {0, 1, 0}, po[3], pf[3], pu[3];
  place(g, world, o, 1, po);
  place(g, world, f, 0, pf);
  place(g, world, u, 0, pu);
  double fl = sqrt(pf[0] * pf[0] + pf[1] * pf[1] + pf[2] * pf[2]);
  double ul = sqrt(pu[0] * pu[0] + pu[1] * pu[1] + pu[2] * pu[2]);
  if (!(fl > 0) || !(ul > 0) || !isfinite(fl) || !isfinite(ul))
    return gl_fail(g, IBPT_ESCENE, part, "its node transform is singular");
  memset(cam, 0, sizeof(*cam));
  for (int i = 0; i < 3; i++) {
    cam->origin[i] = (float)po[i];
    cam->target[i] = (float)(po[i] + pf[i] / fl);
    cam->up[i] = (float)(pu[i] / ul);
  }
  cam->fov_y_degrees = (float)(yfov * 180.0 / GLTF_PI);
  double aspect = 0;
  if ((err = get_num(g, member(c, "perspective"), "aspectRatio", part, 1e-3, 1e3, 0, &aspect))) return err;
  if (g->opts->aspect) *g->opts->aspect = aspect;
  cam->focus_distance = 1.0f;
  return 0;
}

/* A camera looking at the bounds of the triangles from `first` on, along
 * -z, with a 40 degree vertical field of view. */
static void framing_camera(const ibpt_scene_desc_t *d, uint32_t first, ibpt_desc_camera_t *cam) {
  double lo[3] = {1e30, 1e30, 1e30}, hi[3] = {-1e30, -1e30, -1e30};
  for (uint32_t t = first; t < d->num_triangles; t++)
    for (int k = 0; k < 3; k++)
      for (int i = 0; i < 3; i++) {
        lo[i] = fmin(lo[i], d->triangles[t].v[k][i]);
        hi[i] = fmax(hi[i], d->triangles[t].v[k][i]);
      }
  double c[3], r2 = 0;
  for (int i = 0; i < 3; i++) {
    c[i] = 0.5 * (lo[i] + hi[i]);
    r2 += 0.25 * (hi[i] - lo[i]) * (hi[i] - lo[i]);
  }
  double r = sqrt(r2) > 0 ? sqrt(r2) : 1.0;
  double dist = 1.1 * r / sin(20.0 * GLTF_PI / 180.0);
  memset(cam, 0, sizeof(*cam));
  for (int i = 0; i < 3; i++) cam->origin[i] = cam->target[i] = (float)c[i];
  cam->origin[2] = (float)(c[2] + dist);
  cam->up[1] = 1.0f;
  cam->fov_y_degrees = 40.0f;
  cam->focus_distance = (float)dist;
}

/* ---- textures (PNG and JPEG through image/decode8.c) ---- */

/* The bytes of images[ii]: a file of the bundle (uri) or a buffer view. */
static int image_bytes(gl_t *g, int ii, const char **data, size_t *len, const char **mime) {
  char part[64], path[1024];
  snprintf(part, sizeof(part), "images[%d]", ii);
  const cJSON *im = g->ix_images[ii];
  const char *uri = get_str(im, "uri");
  *mime = get_str(im, "mimeType");
  int err;
  if (uri != NULL) {
    if (strncmp(uri, "data:", 5) == 0) {
      ibpt_scene_desc_warn(g->desc, "%.100s: images in data: URIs are not read (%s is not rendered)", g->label, part);
      *data = NULL;
      return 0;
    }
    if ((err = check_uri(g, uri, part, path, sizeof(path)))) return err;
    const ibpt_memfile_t *f = find_file(g, uri, path);
    if (f == NULL) return gl_fail(g, IBPT_EIO, part, "file \"%.200s\" is missing", path);
    *data = f->data;
    *len = f->len;
    size_t pl = strlen(path);
    if (*mime == NULL) *mime = pl > 4 && strcasecmp(path + pl - 4, ".png") == 0 ? "image/png" : "image/jpeg";
    return 0;
  }
  double vi;
  if ((err = get_int(g, im, "bufferView", part, 0, g->n_views - 1, -1, &vi))) return err;
  const cJSON *v = g->ix_views[(int)vi];
  int bi = (int)member(v, "buffer")->valuedouble;
  double off = member(v, "byteOffset") ? member(v, "byteOffset")->valuedouble : 0;
  *len = (size_t)member(v, "byteLength")->valuedouble;
  const char *buf = NULL;
  const char *buri = get_str(g->ix_buffers[bi], "uri");
  if (buri == NULL) {
    buf = g->bin;
  } else if (strncmp(buri, "data:", 5) != 0) {
    if ((err = check_uri(g, buri, part, path, sizeof(path)))) return err;
    const ibpt_memfile_t *f = find_file(g, buri, path);
    buf = f ? f->data : NULL;
  }
  if (buf == NULL) {
    ibpt_scene_desc_warn(g->desc, "%.100s: images in data: buffers are not read (%s is not rendered)", g->label, part);
    *data = NULL;
    return 0;
  }
  *data = buf + (size_t)off; /* inside the buffer: check_views */
  return 0;
}

/* Decodes images[ii] as RGBA8 into a new texture (sRGB or linear); sets
 * *tex to its index, or IBPT_NO_INDEX when it is not rendered. */
static int load_texture(gl_t *g, int ii, int srgb, uint32_t *tex) {
  *tex = IBPT_NO_INDEX;
  int slot = ii * 2 + (srgb ? 1 : 0);
  if (g->tex_cache[slot] != 0) {
    *tex = g->tex_cache[slot] - 1;
    return 0;
  }
  char part[64];
  snprintf(part, sizeof(part), "images[%d]", ii);
  const char *data = NULL, *mime = NULL;
  size_t len = 0;
  int err = image_bytes(g, ii, &data, &len, &mime);
  if (err || data == NULL) return err;
  int is_png = mime && strcmp(mime, "image/png") == 0, is_jpeg = mime && strcmp(mime, "image/jpeg") == 0;
  if (!is_png && !is_jpeg) {
    ibpt_scene_desc_warn(g->desc, "%.100s: %.32s textures are not supported (PNG and JPEG are; %s is not rendered)",
                         g->label, mime ? mime : "untyped", part);
    return 0;
  }
  /* The decoders refuse, from the header and before the texels are
   * allocated, an image of more pixels than the side cap allows or than
   * the scene's texel budget has left (RGBA8: 4 bytes a pixel). */
  int w = 0, h = 0;
  uint8_t *px = NULL;
  ibpt_diag_t dd = {{0}};
  uint64_t max_px = (uint64_t)IBPT_TEX_MAX_SIDE * IBPT_TEX_MAX_SIDE;
  uint64_t left = g->desc->texel_bytes < IBPT_SCENE_TEXEL_BYTES_MAX ? (IBPT_SCENE_TEXEL_BYTES_MAX - g->desc->texel_bytes) / 4 : 0;
  if (left < max_px) max_px = left;
  err = is_png ? ibpt_png_decode(data, len, max_px, &w, &h, &px, &dd)
               : ibpt_jpeg_decode(data, len, max_px, &w, &h, &px, &dd);
  if (err) return gl_fail(g, err == IBPT_ETOOBIG || err == IBPT_ENOMEM ? err : IBPT_EPARSE, part, "%s", dd.msg);
  ibpt_desc_texture_t t = {srgb ? IBPT_TEX_RGBA8_SRGB : IBPT_TEX_RGBA8_LINEAR, (uint32_t)w, (uint32_t)h, px};
  err = ibpt_scene_desc_add_texture(g->desc, &t, tex);
  free(px);
  if (err) return gl_fail(g, err, part, "cannot add the texture (%s)", ibpt_strerror(err));
  g->tex_cache[slot] = *tex + 1;
  return 0;
}

static uint32_t wrap_mode(double w) {
  return w == 33071 ? IBPT_WRAP_CLAMP : w == 33648 ? IBPT_WRAP_MIRROR : IBPT_WRAP_REPEAT;
}

/* Fills `ref` from the textureInfo `key` of `o`, when present. */
static int load_texref(gl_t *g, const cJSON *o, const char *key, const char *mpart, int srgb,
                       ibpt_desc_texref_t *ref, float *scale) {
  const cJSON *ti = member(o, key);
  if (ti == NULL) return 0;
  char part[128];
  snprintf(part, sizeof(part), "%s.%s", mpart, key);
  double idx = 0, tc = 0, src = 0, si = 0, ws = 0, wt = 0;
  int err;
  if ((err = get_int(g, ti, "index", part, 0, g->n_textures - 1, -1, &idx))) return err;
  if ((err = get_int(g, ti, "texCoord", part, 0, 255, 0, &tc))) return err;
  if (scale && (err = get_num(g, ti, "scale", part, -1e6, 1e6, 1.0, &ws)) == 0) *scale = (float)ws;
  if (err) return err;
  const cJSON *ext = member(member(ti, "extensions"), "KHR_texture_transform");
  if (ext && member(ext, "texCoord")) {
    double t2;
    if ((err = get_int(g, ext, "texCoord", part, 0, 255, 0, &t2))) return err;
    tc = t2;
  }
  if (tc != 0) {
    ibpt_scene_desc_warn(g->desc, "%.100s: texture coordinates other than TEXCOORD_0 are not supported (%s)",
                         g->label, part);
    return 0;
  }
  const cJSON *tx = g->ix_textures[(int)idx];
  char tpart[64];
  snprintf(tpart, sizeof(tpart), "textures[%d]", (int)idx);
  if ((err = get_int(g, tx, "source", tpart, 0, g->n_images - 1, GL_OPT, &src))) return err;
  if (src < 0) {
    ibpt_scene_desc_warn(g->desc, "%.100s: %s has no PNG/JPEG source (an extension's image?): not rendered",
                         g->label, tpart);
    return 0;
  }
  if ((err = get_int(g, tx, "sampler", tpart, 0, g->n_samplers - 1, GL_OPT, &si))) return err;
  ws = wt = 10497;
  if (si >= 0) {
    const cJSON *sm = g->ix_samplers[(int)si];
    if ((err = get_int(g, sm, "wrapS", tpart, 0, 1e9, 10497, &ws)) || (err = get_int(g, sm, "wrapT", tpart, 0, 1e9, 10497, &wt)))
      return err;
  }
  uint32_t t;
  if ((err = load_texture(g, (int)src, srgb, &t))) return err;
  if (t == IBPT_NO_INDEX) return 0;
  ref->texture = t;
  ref->uv_set = 0;
  ref->wrap_s = wrap_mode(ws);
  ref->wrap_t = wrap_mode(wt);
  if (ext) {
    double off[2] = {0, 0}, sc[2] = {1, 1}, rot = 0;
    if ((err = get_nums(g, ext, "offset", part, 2, 1e6, off)) || (err = get_nums(g, ext, "scale", part, 2, 1e6, sc)) ||
        (err = get_num(g, ext, "rotation", part, -1e6, 1e6, 0, &rot)))
      return err;
    ref->offset[0] = (float)off[0];
    ref->offset[1] = (float)off[1];
    ref->scale[0] = (float)sc[0];
    ref->scale[1] = (float)sc[1];
    ref->rotation = (float)rot;
  }
  return 0;
}

/* Appends the file's materials (and a default one last) as glTF
 * metallic-roughness materials with their textures. */
static int add_materials(gl_t *g, uint32_t *base, float (*emission)[3]) {
  ibpt_scene_desc_t *d = g->desc;
  uint32_t n = (uint32_t)g->n_materials + 1;
  (void)emission;
  if (d->num_materials + n > IBPT_SCENE_MAX_MATERIALS)
    return gl_fail(g, IBPT_ETOOBIG, "materials", "the scene would exceed %u materials (IBPT_SCENE_MAX_MATERIALS)",
                   IBPT_SCENE_MAX_MATERIALS);
  g->tex_cache = calloc((size_t)g->n_images * 2 + 2, sizeof(uint32_t));
  if (g->tex_cache == NULL) return gl_fail(g, IBPT_ENOMEM, "images", "out of memory");
  *base = d->num_materials;
  for (uint32_t i = 0; i < n; i++) {
    char part[64];
    snprintf(part, sizeof(part), "materials[%u]", i);
    const cJSON *mj = i + 1 < n ? g->ix_materials[i] : NULL;
    const cJSON *pbr = member(mj, "pbrMetallicRoughness");
    ibpt_desc_pbr_t p;
    ibpt_desc_pbr_init(&p);
    double bc[4] = {1, 1, 1, 1}, metal = 1, rough = 1, emis[3] = {0, 0, 0}, strength = 1, trans = 0, ior = 1.5,
           cutoff = 0.5;
    int err;
    if ((err = get_nums(g, pbr, "baseColorFactor", part, 4, 1.0, bc))) return err;
    if ((err = get_num(g, pbr, "metallicFactor", part, 0, 1, 1, &metal))) return err;
    if ((err = get_num(g, pbr, "roughnessFactor", part, 0, 1, 1, &rough))) return err;
    if ((err = get_nums(g, mj, "emissiveFactor", part, 3, 1.0, emis))) return err;
    if ((err = get_num(g, mj, "alphaCutoff", part, 0, 1, 0.5, &cutoff))) return err;
    const cJSON *ext = member(mj, "extensions");
    if ((err = get_num(g, member(ext, "KHR_materials_emissive_strength"), "emissiveStrength", part, 0, 1e9, 1,
                       &strength)))
      return err;
    if ((err = get_num(g, member(ext, "KHR_materials_transmission"), "transmissionFactor", part, 0, 1, 0, &trans)))
      return err;
    if ((err = get_num(g, member(ext, "KHR_materials_ior"), "ior", part, 1, 10, 1.5, &ior))) return err;
    for (int k = 0; k < 4; k++) {
      if (bc[k] < 0) return gl_fail(g, IBPT_EPARSE, part, "baseColorFactor must be in [0, 1]");
      p.base_color[k] = (float)bc[k];
    }
    for (int k = 0; k < 3; k++) {
      if (emis[k] < 0) return gl_fail(g, IBPT_EPARSE, part, "emissiveFactor must be in [0, 1]");
      p.emissive[k] = (float)emis[k];
    }
    if (mj == NULL) {
      /* Primitives without a material: Blender's default grey. */
      p.base_color[0] = p.base_color[1] = p.base_color[2] = 0.8f;
      metal = 0;
      rough = 0.5;
      p.double_sided = 1;
    }
    p.metallic = (float)metal;
    p.roughness = (float)rough;
    p.emissive_strength = (float)strength;
    p.transmission = (float)trans;
    p.ior = (float)ior;
    p.alpha_cutoff = (float)cutoff;
    const cJSON *ds = member(mj, "doubleSided");
    if (mj) p.double_sided = cJSON_IsTrue(ds);
    /* glTF 2.0: doubleSided enables double-sided lighting, the back face's
     * normal reversed; an emissive back face emits (as Cycles does). */
    p.emissive_two_sided = mj != NULL && p.double_sided;
    const char *am = get_str(mj, "alphaMode");
    p.alpha_mode = am && !strcmp(am, "MASK") ? IBPT_ALPHA_MASK : am && !strcmp(am, "BLEND") ? IBPT_ALPHA_BLEND
                                                                                          : IBPT_ALPHA_OPAQUE;
    if (am && strcmp(am, "BLEND") == 0)
      ibpt_scene_desc_warn(g->desc, "%.100s: alphaMode BLEND is rendered as a cut-out at alphaCutoff", g->label);
    if ((err = load_texref(g, pbr, "baseColorTexture", part, 1, &p.base_color_tex, NULL)) ||
        (err = load_texref(g, pbr, "metallicRoughnessTexture", part, 0, &p.metallic_roughness_tex, NULL)) ||
        (err = load_texref(g, mj, "normalTexture", part, 0, &p.normal_tex, &p.normal_scale)) ||
        (err = load_texref(g, mj, "emissiveTexture", part, 1, &p.emissive_tex, NULL)) ||
        (err = load_texref(g, member(ext, "KHR_materials_transmission"), "transmissionTexture", part, 0,
                           &p.transmission_tex, NULL)))
      return err;
    if (member(mj, "occlusionTexture"))
      ibpt_scene_desc_warn(g->desc, "%.100s: occlusionTexture is ignored (a path tracer computes occlusion)",
                           g->label);
    char name[IBPT_SCENE_MAX_NAME];
    const char *nm = get_str(mj, "name");
    snprintf(name, sizeof(name), "%.100s:%.120s", g->label, nm ? nm : (mj ? part : "(default)"));
    /* Names stay unique when a model is imported twice or names repeat. */
    for (uint32_t k = 0; k < d->num_materials; k++)
      if (strcmp(d->material_names[k], name) == 0) {
        snprintf(name, sizeof(name), "%.100s:%.100s#%u", g->label, nm ? nm : part, d->num_materials);
        break;
      }
    if ((err = ibpt_scene_desc_add_pbr(d, name, &p, NULL)))
      return gl_fail(g, err, part, "refused (%s): a factor out of range?", ibpt_strerror(err));
  }
  return 0;
}

/* Walks assimp's node tree and appends the triangles of each mesh. */
static int add_nodes(gl_t *g, const struct aiScene *sc, const struct aiNode *node, const mat4_t *parent,
                     unsigned depth, uint32_t mat_base, const float (*emission)[3], uint32_t *added) {
  if (depth > GLTF_DEPTH_MAX + 2) return gl_fail(g, IBPT_ETOOBIG, "nodes", "hierarchy too deep");
  mat4_t local, world;
  const struct aiMatrix4x4 *t = &node->mTransformation;
  const float r[4][4] = {{t->a1, t->a2, t->a3, t->a4},
                         {t->b1, t->b2, t->b3, t->b4},
                         {t->c1, t->c2, t->c3, t->c4},
                         {t->d1, t->d2, t->d3, t->d4}};
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++) local.m[i][j] = r[i][j];
  mat4_mul(parent, &local, &world);
  ibpt_xform_t xf;
  const ibpt_xform_t *pl = g->opts->xf;
  for (int i = 0; i < 3; i++) {
    for (int j = 0; j < 3; j++)
      xf.lin[i][j] = pl->lin[i][0] * world.m[0][j] + pl->lin[i][1] * world.m[1][j] + pl->lin[i][2] * world.m[2][j];
    xf.trans[i] = pl->lin[i][0] * world.m[0][3] + pl->lin[i][1] * world.m[1][3] + pl->lin[i][2] * world.m[2][3] +
                  pl->trans[i];
  }
  int singular = ibpt_xform_finish(&xf) != 0;
  for (unsigned k = 0; k < node->mNumMeshes && node->mMeshes; k++) {
    unsigned mi = node->mMeshes[k];
    if (mi >= sc->mNumMeshes || sc->mMeshes[mi] == NULL) continue;
    if (singular) {
      ibpt_scene_desc_warn(g->desc, "%.100s: a node with a singular transform is skipped", g->label);
      break;
    }
    const struct aiMesh *mesh = sc->mMeshes[mi];
    uint32_t m = mesh->mMaterialIndex < (unsigned)g->n_materials ? mesh->mMaterialIndex : (uint32_t)g->n_materials;
    ibpt_desc_triangle_t proto;
    memset(&proto, 0, sizeof(proto));
    proto.material = mat_base + m;
    proto.has_uv = 1; /* the material's emission makes the triangle a light (compile.c) */
    proto.has_tangents = 1; /* the file's TANGENT; without, the kernels derive them from the UVs */
    (void)emission;
    char why[IBPT_WHY_MAX];
    int err = ibpt_mesh_add_triangles(mesh, &xf, &proto, g->desc, added, why);
    if (err) return gl_fail(g, err, "meshes", "%s", why);
  }
  for (unsigned c = 0; c < node->mNumChildren && node->mChildren; c++)
    if (node->mChildren[c]) {
      int err = add_nodes(g, sc, node->mChildren[c], &world, depth + 1, mat_base, emission, added);
      if (err) return err;
    }
  return 0;
}

/* Reads an accessor for gltf_anim.c (ibpt_gltf_read_fn): floats, or
 * normalised integers; bounds were checked by check_accessors. */
static int read_accessor(void *ctx, int ai, int comps, size_t max, double **out, size_t *count, char *why) {
  gl_t *g = ctx;
  char part[64];
  snprintf(part, sizeof(part), "accessors[%d]", ai);
  *out = NULL;
  *count = 0;
  const cJSON *a = g->ix_accessors[ai];
  int ct = (int)member(a, "componentType")->valuedouble, cs = comp_size(ct);
  size_t n = (size_t)member(a, "count")->valuedouble;
  (void)why;
  if (type_comps(get_str(a, "type")) != comps)
    return gl_fail(g, IBPT_EPARSE, part, "an animation accessor of %d components must be %s", comps,
                   comps == 1 ? "SCALAR" : comps == 3 ? "VEC3" : "VEC4");
  if (ct != 5126 && !cJSON_IsTrue(member(a, "normalized")))
    return gl_fail(g, IBPT_EPARSE, part, "an animation accessor must hold floats or normalized integers");
  if (n > max) return gl_fail(g, IBPT_ETOOBIG, part, "%zu animation keys exceed the cap of %zu (GLTF_ANIM_KEYS_MAX)", n, max);
  if (member(a, "sparse") != NULL) {
    ibpt_scene_desc_warn(g->desc, "%.100s: sparse animation accessors are not read (%s)", g->label, part);
    return 1;
  }
  double *v = calloc(n * (size_t)comps + 1, sizeof(double));
  if (!v) return gl_fail(g, IBPT_ENOMEM, part, "out of memory");
  *out = v;
  *count = n;
  const cJSON *bv = member(a, "bufferView");
  if (bv == NULL) return 0; /* all zeros */
  const cJSON *view = g->ix_views[(int)bv->valuedouble];
  /* every buffer's bytes, data: URIs decoded (check_buffers) */
  const char *data = g->buf_data[(int)member(view, "buffer")->valuedouble];
  if (data == NULL) return gl_fail(g, IBPT_EPARSE, part, "the bytes of its buffer are not at hand");
  const cJSON *so = member(view, "byteStride"), *vo = member(view, "byteOffset"), *ao = member(a, "byteOffset");
  size_t elem = (size_t)cs * (size_t)comps, stride = so ? (size_t)so->valuedouble : elem;
  if (stride < elem) stride = elem;
  const unsigned char *p = (const unsigned char *)data + (vo ? (size_t)vo->valuedouble : 0) +
                           (ao ? (size_t)ao->valuedouble : 0);
  for (size_t k = 0; k < n; k++)
    for (int c = 0; c < comps; c++) {
      const unsigned char *e = p + k * stride + (size_t)c * (size_t)cs;
      double x;
      switch (ct) {
      case 5126: { float f; memcpy(&f, e, 4); x = f; break; }
      case 5120: x = fmax((signed char)e[0] / 127.0, -1.0); break;
      case 5121: x = e[0] / 255.0; break;
      case 5122: { int16_t q; memcpy(&q, e, 2); x = fmax(q / 32767.0, -1.0); break; }
      case 5123: { uint16_t q; memcpy(&q, e, 2); x = q / 65535.0; break; }
      default: { uint32_t q; memcpy(&q, e, 4); x = q / 4294967295.0; break; }
      }
      v[k * (size_t)comps + (size_t)c] = x;
    }
  return 0;
}

/* ---- the model assimp reads ----
 *
 * assimp never sees the file's own JSON. Its glTF 2.0 reader (Debian's
 * 5.2) dereferences many shapes unchecked: an image's mimeType without a
 * '/' (a strcmp on address 1, found by fuzz_gltf), members of the wrong
 * JSON type, samplers, skins, animations, extension objects, base64 with
 * stray characters... Rather than chase each, it is given a model written
 * here from the checked JSON alone, with only what it is asked for
 * (geometry: nodes with one matrix each, meshes with POSITION, NORMAL,
 * TEXCOORD_0, TANGENT, indices, mode and material, accessors, buffer views
 * and buffers), every member of the type and range the checks above
 * established, and each buffer served as a plain file of its bytes (no
 * data: URI, no %-escape and no .glb container reach assimp). Materials
 * are empty objects: only their indices matter (cameras, lights,
 * materials and textures are read from the JSON here). Nodes outside the
 * scene are empty, so that indices stay the file's. */

/* Adds `item` to the object `o` under `key` (or to the array `o` when
 * key is NULL); 0 when out of memory (the item is then freed). */
static int put(cJSON *o, const char *key, cJSON *item) {
  if (item == NULL) return 0;
  if (o != NULL && (key ? cJSON_AddItemToObject(o, key, item) : cJSON_AddItemToArray(o, item))) return 1;
  cJSON_Delete(item);
  return 0;
}

/* A new object (or array) added to `o` under `key`; NULL when `o` is NULL
 * or out of memory. */
static cJSON *put_new(cJSON *o, const char *key, int array) {
  cJSON *c = array ? cJSON_CreateArray() : cJSON_CreateObject();
  return put(o, key, c) ? c : NULL;
}

/* A copy of member `key` of `from` into `to`, when present. */
static int put_copy(cJSON *to, const cJSON *from, const char *key) {
  const cJSON *v = member(from, key);
  return v == NULL || put(to, key, cJSON_Duplicate(v, 1));
}

static int put_node(gl_t *g, cJSON *out, int ni) {
  cJSON *o = put_new(out, NULL, 0);
  if (o == NULL) return 0;
  if (!g->visited[ni]) return 1;
  const cJSON *n = g->ix_nodes[ni];
  mat4_t local;
  /* At the frame's time when one is asked for: assimp's geometry then
   * follows the animation, as the camera and lights do (visit_node). */
  if (node_local(g, ni, n, "nodes", &local) != 0) return 0; /* checked by visit_node: does not fail */
  double m[16];
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++) m[4 * j + i] = local.m[i][j];
  return put(o, "matrix", cJSON_CreateDoubleArray(m, 16)) && put_copy(o, n, "mesh") && put_copy(o, n, "children");
}

static int put_mesh(cJSON *out, const cJSON *mesh) {
  static const char *const attrs[] = {"POSITION", "NORMAL", "TEXCOORD_0", "TANGENT"};
  cJSON *prims = put_new(put_new(out, NULL, 0), "primitives", 1);
  if (prims == NULL) return 0;
  for (const cJSON *p = member(mesh, "primitives")->child; p; p = p->next) {
    cJSON *q = put_new(prims, NULL, 0), *at = put_new(q, "attributes", 0);
    if (at == NULL) return 0;
    for (size_t k = 0; k < sizeof(attrs) / sizeof(attrs[0]); k++)
      if (!put_copy(at, member(p, "attributes"), attrs[k])) return 0;
    if (!put_copy(q, p, "indices") || !put_copy(q, p, "mode") || !put_copy(q, p, "material")) return 0;
  }
  return 1;
}

static int put_accessor(cJSON *out, const cJSON *a) {
  cJSON *o = put_new(out, NULL, 0);
  if (o == NULL || !put_copy(o, a, "bufferView") || !put_copy(o, a, "byteOffset") ||
      !put_copy(o, a, "componentType") || !put_copy(o, a, "count") || !put_copy(o, a, "type"))
    return 0;
  const cJSON *sp = member(a, "sparse");
  if (sp == NULL) return 1;
  cJSON *s = put_new(o, "sparse", 0), *ix = put_new(s, "indices", 0), *vx = put_new(s, "values", 0);
  if (vx == NULL) return 0;
  const cJSON *si = member(sp, "indices"), *sv = member(sp, "values");
  return put_copy(s, sp, "count") && put_copy(ix, si, "bufferView") && put_copy(ix, si, "byteOffset") &&
         put_copy(ix, si, "componentType") && put_copy(vx, sv, "bufferView") && put_copy(vx, sv, "byteOffset");
}

/* The buffer file name that the rewritten model gives buffer `i`. */
static void buffer_name(int i, char *out, size_t cap) { snprintf(out, cap, "ibpt-buffer-%d.bin", i); }

/* The JSON text of the model assimp reads (malloc'ed), for the scene
 * object `sn`; NULL when out of memory. */
static char *assimp_model(gl_t *g, const cJSON *sn) {
  cJSON *m = cJSON_CreateObject();
  cJSON *asset = put_new(m, "asset", 0), *scenes = put_new(m, "scenes", 1), *scene = put_new(scenes, NULL, 0);
  cJSON *nodes = put_new(m, "nodes", 1), *meshes = put_new(m, "meshes", 1), *accs = put_new(m, "accessors", 1);
  cJSON *views = put_new(m, "bufferViews", 1), *bufs = put_new(m, "buffers", 1), *mats = put_new(m, "materials", 1);
  int ok = asset && scene && nodes && meshes && accs && views && bufs && mats &&
           put(asset, "version", cJSON_CreateString("2.0")) && put(m, "scene", cJSON_CreateNumber(0)) &&
           put_copy(scene, sn, "nodes");
  for (int i = 0; ok && i < g->n_nodes; i++) ok = put_node(g, nodes, i);
  for (const cJSON *x = g->meshes ? g->meshes->child : NULL; ok && x; x = x->next) ok = put_mesh(meshes, x);
  for (const cJSON *x = g->accessors ? g->accessors->child : NULL; ok && x; x = x->next) ok = put_accessor(accs, x);
  for (const cJSON *x = g->views ? g->views->child : NULL; ok && x; x = x->next) {
    cJSON *o = put_new(views, NULL, 0);
    ok = o && put_copy(o, x, "buffer") && put_copy(o, x, "byteOffset") &&
         put_copy(o, x, "byteLength") && put_copy(o, x, "byteStride");
  }
  for (int i = 0; ok && i < g->n_buffers; i++) {
    char name[32];
    buffer_name(i, name, sizeof(name));
    cJSON *o = put_new(bufs, NULL, 0);
    ok = o && put(o, "byteLength", cJSON_CreateNumber(g->buffer_len[i])) &&
         put(o, "uri", cJSON_CreateString(name));
  }
  for (int i = 0; ok && i < g->n_materials; i++) ok = put(mats, NULL, cJSON_CreateObject());
  char *text = ok ? cJSON_PrintUnformatted(m) : NULL;
  cJSON_Delete(m);
  return text;
}

static uint32_t rd32(const char *p) {
  const unsigned char *u = (const unsigned char *)p;
  return (uint32_t)u[0] | (uint32_t)u[1] << 8 | (uint32_t)u[2] << 16 | (uint32_t)u[3] << 24;
}

/* Finds the JSON and BIN chunks of a .glb. */
static int glb_split(gl_t *g, const char *data, size_t len, const char **json, size_t *json_len) {
  if (len < 20 || memcmp(data, "glTF", 4) != 0) return gl_fail(g, IBPT_EPARSE, "header", "not a .glb (no glTF magic)");
  if (rd32(data + 4) != 2) return gl_fail(g, IBPT_ESCENE, "header", "glTF container version %u, expected 2", rd32(data + 4));
  if (rd32(data + 8) != len)
    return gl_fail(g, IBPT_EPARSE, "header", "declares %u bytes, the file has %zu (truncated?)", rd32(data + 8), len);
  size_t cl = rd32(data + 12);
  if (rd32(data + 16) != 0x4E4F534Au || cl > len - 20)
    return gl_fail(g, IBPT_EPARSE, "JSON chunk", "missing, or longer than the file");
  *json = data + 20;
  *json_len = cl;
  size_t at = 20 + ((cl + 3) & ~(size_t)3);
  g->bin_len = 0;
  if (at + 8 <= len && rd32(data + at + 4) == 0x004E4942u) {
    size_t bl = rd32(data + at);
    if (bl > len - at - 8) return gl_fail(g, IBPT_EPARSE, "BIN chunk", "longer than the file (truncated?)");
    g->bin_len = bl;
    g->bin = data + at + 8;
  }
  return 0;
}

/* Imports a glTF held in memory; see internal.h. */
int ibpt_gltf_load_memory(const char *label, const char *main, size_t len, int is_glb, const ibpt_memfile_t *files,
                          size_t nfiles, const ibpt_gltf_opts_t *opts, ibpt_scene_desc_t *desc,
                          ibpt_desc_camera_t *camera, int *has_camera, char *why) {
  gl_t g;
  memset(&g, 0, sizeof(g));
  g.label = label;
  g.why = why;
  g.desc = desc;
  g.is_glb = is_glb;
  g.files = files;
  g.nfiles = nfiles;
  g.opts = opts;
  *has_camera = 0;
  const char *json = main;
  size_t json_len = len;
  int err = 0;
  if (is_glb && (err = glb_split(&g, main, len, &json, &json_len))) return err;
  if (json_len > GLTF_JSON_MAX)
    return gl_fail(&g, IBPT_ETOOBIG, "JSON", "%zu bytes exceed the cap of %u (GLTF_JSON_MAX)", json_len,
                   GLTF_JSON_MAX);
  cJSON *root = cJSON_ParseWithLength(json, json_len);
  if (root == NULL) return gl_fail(&g, IBPT_EPARSE, "JSON", "not valid JSON (truncated?)");
  g.root = root;
  double *tris = NULL;
  const struct aiScene *sc = NULL;
  float(*emission)[3] = NULL;
  uint32_t first_tri = desc->num_triangles;
  const char *ver = get_str(member(root, "asset"), "version");
  if (!cJSON_IsObject(root) || ver == NULL || strncmp(ver, "2.", 2) != 0) {
    err = gl_fail(&g, IBPT_ESCENE, "asset.version", "must be \"2.x\" (a glTF 2.0 file)");
    goto done;
  }
  if ((err = check_extensions(&g))) goto done;
  static const struct {
    const char *key;
    size_t off_arr, off_n;
  } arrays[] = {{"nodes", offsetof(gl_t, nodes), offsetof(gl_t, n_nodes)},
                {"meshes", offsetof(gl_t, meshes), offsetof(gl_t, n_meshes)},
                {"accessors", offsetof(gl_t, accessors), offsetof(gl_t, n_accessors)},
                {"bufferViews", offsetof(gl_t, views), offsetof(gl_t, n_views)},
                {"buffers", offsetof(gl_t, buffers), offsetof(gl_t, n_buffers)},
                {"materials", offsetof(gl_t, materials), offsetof(gl_t, n_materials)},
                {"cameras", offsetof(gl_t, cameras), offsetof(gl_t, n_cameras)},
                {"textures", offsetof(gl_t, textures), offsetof(gl_t, n_textures)},
                {"images", offsetof(gl_t, images), offsetof(gl_t, n_images)},
                {"samplers", offsetof(gl_t, samplers), offsetof(gl_t, n_samplers)}};
  for (size_t k = 0; k < sizeof(arrays) / sizeof(arrays[0]); k++)
    if ((err = get_array(&g, root, arrays[k].key, arrays[k].key, (const cJSON **)((char *)&g + arrays[k].off_arr),
                         (int *)((char *)&g + arrays[k].off_n))))
      goto done;
  if ((err = get_array(&g, member(member(root, "extensions"), "KHR_lights_punctual"), "lights",
                       "KHR_lights_punctual.lights", &g.lights, &g.n_lights)))
    goto done;
  if ((err = check_shapes(&g))) goto done;
  g.ix_nodes = index_array(g.nodes, g.n_nodes);
  g.ix_views = index_array(g.views, g.n_views);
  g.ix_accessors = index_array(g.accessors, g.n_accessors);
  g.ix_lights = index_array(g.lights, g.n_lights);
  g.ix_cameras = index_array(g.cameras, g.n_cameras);
  g.ix_materials = index_array(g.materials, g.n_materials);
  g.ix_buffers = index_array(g.buffers, g.n_buffers);
  g.ix_textures = index_array(g.textures, g.n_textures);
  g.ix_images = index_array(g.images, g.n_images);
  g.ix_samplers = index_array(g.samplers, g.n_samplers);
  if (!g.ix_nodes || !g.ix_views || !g.ix_accessors || !g.ix_lights || !g.ix_cameras || !g.ix_materials ||
      !g.ix_buffers || !g.ix_textures || !g.ix_images || !g.ix_samplers) {
    err = gl_fail(&g, IBPT_ENOMEM, "(file)", "out of memory");
    goto done;
  }
  if ((err = check_buffers(&g)) || (err = check_views(&g)) || (err = check_accessors(&g))) goto done;
  tris = calloc((size_t)g.n_meshes + 1, sizeof(double));
  g.visited = calloc((size_t)g.n_nodes + 1, 1);
  g.camera_placed = calloc((size_t)g.n_cameras + 1, 1);
  g.camera_world = calloc((size_t)g.n_cameras + 1, sizeof(*g.camera_world));
  emission = calloc((size_t)g.n_materials + 1, sizeof(*emission));
  if (!tris || !g.visited || !g.camera_placed || !g.camera_world || !emission) {
    err = gl_fail(&g, IBPT_ENOMEM, "(file)", "out of memory");
    goto done;
  }
  if ((err = check_meshes(&g, tris))) goto done;
  if ((err = choose_camera(&g, &g.camera_want))) goto done;
  if (opts->frame != NULL) { /* the animations at the frame's time (gltf_anim.c) */
    g.anim = calloc((size_t)g.n_nodes + 1, sizeof(*g.anim));
    if (!g.anim) {
      err = gl_fail(&g, IBPT_ENOMEM, "(file)", "out of memory");
      goto done;
    }
    err = ibpt_gltf_animate(root, g.n_nodes, g.n_accessors, (double)opts->frame->frame / opts->frame->fps,
                            read_accessor, &g, g.anim, desc, label, why);
    if (err) goto done;
  }
  /* The scene: "scene", else the first; its root nodes. */
  const cJSON *scenes;
  int n_scenes;
  double si;
  if ((err = get_array(&g, root, "scenes", "scenes", &scenes, &n_scenes))) goto done;
  if (n_scenes == 0) {
    err = gl_fail(&g, IBPT_ESCENE, "scenes", "the file has no scene");
    goto done;
  }
  if ((err = get_int(&g, root, "scene", "scene", 0, n_scenes - 1, 0, &si))) goto done;
  const cJSON *sn = cJSON_GetArrayItem(scenes, (int)si), *rootn;
  int n_root;
  char part[64];
  snprintf(part, sizeof(part), "scenes[%d]", (int)si);
  if ((err = get_array(&g, sn, "nodes", part, &rootn, &n_root))) goto done;
  mat4_t id;
  mat4_identity(&id);
  for (const cJSON *r = rootn ? rootn->child : NULL; r; r = r->next) {
    if (!cJSON_IsNumber(r) || r->valuedouble != floor(r->valuedouble) || r->valuedouble < 0 ||
        r->valuedouble >= g.n_nodes) {
      err = gl_fail(&g, IBPT_EPARSE, part, "\"nodes\" must hold node indices below %d", g.n_nodes);
      goto done;
    }
    if ((err = visit_node(&g, (int)r->valuedouble, &id, 0, tris))) goto done;
  }
  if (g.camera_default) g.camera_want = default_camera(&g);
  if (g.triangles + desc->num_triangles > IBPT_SCENE_MAX_TRIANGLES) {
    err = gl_fail(&g, IBPT_ETOOBIG, "meshes", "%llu triangles (all mesh instances) exceed the cap of %u "
                  "(IBPT_SCENE_MAX_TRIANGLES)", (unsigned long long)g.triangles, IBPT_SCENE_MAX_TRIANGLES);
    goto done;
  }
  uint32_t mat_base = 0;
  if ((err = add_materials(&g, &mat_base, emission))) goto done;
  /* assimp reads the model written from the checked JSON and each
   * buffer's bytes, nothing else (see "the model assimp reads"). */
  char *model = assimp_model(&g, sn);
  ibpt_memfile_t *served = calloc((size_t)g.n_buffers + 1, sizeof(*served));
  char (*names)[32] = calloc((size_t)g.n_buffers + 1, sizeof(*names));
  if (!model || !served || !names) {
    free(model), free(served), free(names);
    err = gl_fail(&g, IBPT_ENOMEM, "(file)", "out of memory");
    goto done;
  }
  served[0].name = "ibpt-model.gltf";
  served[0].data = model;
  served[0].len = strlen(model);
  for (int i = 0; i < g.n_buffers; i++) {
    buffer_name(i, names[i], sizeof(names[i]));
    served[i + 1].name = names[i];
    served[i + 1].data = g.buf_data[i];
    served[i + 1].len = (size_t)g.buffer_len[i];
  }
  char awhy[IBPT_WHY_MAX];
  err = ibpt_assimp_read(served, (size_t)g.n_buffers + 1, aiProcess_Triangulate, &sc, awhy);
  free(served);
  free(names);
  free(model);
  if (err) {
    err = gl_fail(&g, err, "(file)", "%s", awhy);
    goto done;
  }
  uint32_t added = 0;
  /* The model assimp read carries every node's matrix from node_local(),
   * at the frame's time when one is asked for (put_node). */
  if (sc->mRootNode && (err = add_nodes(&g, sc, sc->mRootNode, &id, 0, mat_base, (const float(*)[3])emission, &added)))
    goto done;
  if (g.camera_want >= 0) {
    if ((err = make_camera(&g, g.camera_want, camera))) goto done;
    *has_camera = 1;
  } else if (opts->camera_default) {
    if (added == 0) {
      err = gl_fail(&g, IBPT_ESCENE, "meshes", "no triangle to frame and no camera");
      goto done;
    }
    framing_camera(desc, first_tri, camera);
    *has_camera = 1;
    if (g.n_cameras > 0)
      ibpt_scene_desc_warn(desc, "%.100s: the file has no perspective camera that a node places (only those are "
                           "supported); a framing camera looks along -z", label);
    else
      ibpt_scene_desc_warn(desc, "%.100s: the file has no camera; a framing camera looks along -z", label);
  }
done:
  if (sc) aiReleaseImport(sc);
  free(tris);
  free(emission);
  free(g.visited);
  free(g.camera_placed);
  free(g.camera_world);
  free(g.buffer_len);
  for (int i = 0; g.buf_owned && i < g.n_buffers; i++) free(g.buf_owned[i]);
  free(g.buf_owned);
  free(g.buf_data);
  free(g.ix_nodes);
  free(g.ix_views);
  free(g.ix_accessors);
  free(g.ix_lights);
  free(g.ix_cameras);
  free(g.ix_materials);
  free(g.ix_buffers);
  free(g.ix_textures);
  free(g.ix_images);
  free(g.ix_samplers);
  free(g.tex_cache);
  free(g.anim);
  cJSON_Delete(root);
  return err;
}

/* Reads the model and its buffer files from disk; see internal.h. */
int ibpt_gltf_load(const char *base_dir, const char *file, const ibpt_gltf_opts_t *opts, ibpt_scene_desc_t *desc,
                   ibpt_desc_camera_t *camera, int *has_camera, char *why) {
  size_t fl = strlen(file);
  int is_glb = fl > 4 && strcasecmp(file + fl - 4, ".glb") == 0;
  char path[4096], dir[4096];
  const char *slash = strrchr(file, '/');
  if ((size_t)snprintf(path, sizeof(path), "%s/%s", base_dir, file) >= sizeof(path) ||
      (size_t)snprintf(dir, sizeof(dir), "%s/%.*s", base_dir, slash ? (int)(slash - file) : 0, file) >= sizeof(dir)) {
    snprintf(why, IBPT_WHY_MAX, "%.100s: path too long", file);
    return IBPT_ESCENE;
  }
  const char *label = slash ? slash + 1 : file;
  char *data = NULL;
  size_t len = 0;
  char r[IBPT_WHY_MAX];
  int err = ibpt_file_read_capped(path, is_glb ? IBPT_MESH_FILE_MAX : GLTF_JSON_MAX, &data, &len, r);
  if (err) {
    snprintf(why, IBPT_WHY_MAX, "%.80s: %.280s", label, r);
    return err;
  }
  /* The buffer files it names (checked again, with the parts named, by
   * ibpt_gltf_load_memory). */
  ibpt_memfile_t *files = NULL;
  size_t nfiles = 0;
  cJSON *root = NULL;
  if (!is_glb) {
    root = cJSON_ParseWithLength(data, len);
    const cJSON *bufs = member(root, "buffers"), *imgs = member(root, "images");
    int nb = cJSON_IsArray(bufs) ? cJSON_GetArraySize(bufs) : 0;
    int ni = cJSON_IsArray(imgs) ? cJSON_GetArraySize(imgs) : 0;
    if (nb > (int)GLTF_BUFFERS_MAX) nb = 0; /* refused with its reason below */
    if (ni > (int)GLTF_ARRAY_MAX) ni = 0;
    files = calloc((size_t)nb + (size_t)ni + 1, sizeof(*files));
    uint64_t total = 0;
    /* Buffers, then images (by URI); each file once. */
    const cJSON *b = nb ? bufs->child : NULL;
    for (int pass = 0; pass < 2; pass++, b = ni ? imgs->child : NULL)
    for (; b && files && !err; b = b->next) {
      const char *uri = get_str(b, "uri");
      char dec[1024];
      gl_t g = {.label = label, .why = why};
      if (uri == NULL || strncmp(uri, "data:", 5) == 0 || check_uri(&g, uri, "buffers", dec, sizeof(dec)) != 0)
        continue;
      char fp[8192];
      snprintf(fp, sizeof(fp), "%s/%s", dir, dec);
      char *fd = NULL;
      size_t flen = 0;
      int dup = 0;
      for (size_t k = 0; k < nfiles && !dup; k++) dup = strcmp(files[k].name, uri) == 0;
      if (dup || ibpt_file_read_capped(fp, IBPT_MESH_FILE_MAX, &fd, &flen, r) != 0) continue;
      if ((total += flen) > IBPT_MESH_FILE_MAX) {
        free(fd);
        snprintf(why, IBPT_WHY_MAX, "%.100s: buffers and images: more than %u bytes in all (IBPT_MESH_FILE_MAX)", label,
                 IBPT_MESH_FILE_MAX);
        err = IBPT_ETOOBIG;
        break;
      }
      files[nfiles].name = uri;
      files[nfiles].data = fd;
      files[nfiles].len = flen;
      nfiles++;
    }
    if (!files && !err) {
      snprintf(why, IBPT_WHY_MAX, "%.100s: out of memory", label);
      err = IBPT_ENOMEM;
    }
  }
  if (!err)
    err = ibpt_gltf_load_memory(label, data, len, is_glb, files, nfiles, opts, desc, camera, has_camera, why);
  for (size_t i = 0; i < nfiles; i++) free((void *)files[i].data);
  free(files);
  cJSON_Delete(root);
  free(data);
  return err;
}
