/*
 * The `ibpt-scene/1` reader: JSON (through cJSON) into an
 * ibpt_scene_desc_t, following shared/scene-format.md.
 *
 * Strictness. Everything the format does not describe is refused: unknown
 * keys at every level, duplicate keys, wrong types, numbers that are not
 * finite (cJSON turns 1e999 into infinity) or whose magnitude exceeds
 * IBPT_SCENE_COORD_MAX, and values outside their ranges. Every refusal
 * fills the diagnostic with "<json path>: <reason>", for example
 * "shapes[3].radius: must be > 0"; problems with the document as a whole
 * use the path "(root)". Keys that are not plain identifiers appear in
 * paths as ["key"], with unprintable bytes escaped as \xHH.
 *
 * Required keys: "format", "film" (with "width" and "height"), "camera"
 * (with "type", "origin", "target", "up" and "fov_y"), "materials" (every
 * material with "type" and all of its type's parameters: "reflectance" for
 * diffuse and mirror, "ior" for dielectric, "reflectance" and "roughness"
 * for conductor) and "shapes" (at least one; every shape with "type",
 * "material" and its geometry: quad "origin", "edge_u", "edge_v"; sphere
 * "center", "radius"; mesh "file"). Optional, with defaults: "name" (""),
 * "render" with "max_depth" (32) and "rr_depth" (4), the camera's
 * "aperture_radius" (0) and "focus_distance" (|target - origin|), a
 * shape's "emission" (none), a sphere's "flip_normals" (false), a mesh's
 * "transform" (identity).
 *
 * Mesh paths are restricted on purpose: they must be relative to the
 * scene's folder and may not contain ".." components, because scenes will
 * travel over the network as bundles and a scene must not reach files
 * outside its bundle. (Symbolic links inside the folder are not
 * resolved; a bundle unpacker must not create them.)
 *
 * Numbers are stored as 32-bit floats and checked as such where rounding
 * matters (a radius of 1e-60 is 0, a field of view of 179.999999999 is
 * 180). Quads become two triangles, (o, o+u, o+u+v) and (o, o+u+v, o+v),
 * both with the normal edge_u x edge_v. Mesh transforms apply to vertices;
 * vertex normals go through the cofactor matrix, det * M^-T, and are
 * renormalised. A mirroring transform (negative determinant) keeps the
 * triangles as they are: the front follows the winding in world space, as
 * the format says, so it turns to the other side of the surface, and the
 * cofactor matrix turns the shading normals with it, keeping them on the
 * side of the winding's normal exactly as in the file.
 *
 * Error codes: IBPT_EPARSE for text that is not JSON, IBPT_ESCENE for JSON
 * that is not a valid scene, IBPT_ETOOBIG for the caps in ibpt/scene.h,
 * IBPT_EIO for files that cannot be read, IBPT_ENOMEM, IBPT_EINVAL for
 * NULL arguments.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include <cjson/cJSON.h>

#include "ibpt/image.h"
#include "ibpt/scene.h"
#include "internal.h"

#define SCENE_FORMAT "ibpt-scene/1"
/* Defaults of "render", the values of the format's own example: deep
 * enough for glass, with Russian roulette after the first few bounces. */
#define DEFAULT_MAX_DEPTH 32u
#define DEFAULT_RR_DEPTH 4u

/*
 * Bytes of JSON path kept for messages. Paths of real scenes are short
 * ("materials.glass.reflectance[2]"); a longer one is cut and ends in
 * "...", so the message still fits ibpt_diag_t.
 */
#define PATH_BUF 160u
/* Bytes of a string from the scene quoted in a message before "...": enough
 * to recognise a name, short enough to leave room for the path. File paths
 * get more, since a caller needs all of one to find the file. */
#define QUOTE_MAX 64u
#define QUOTE_PATH_MAX 200u
/* Quoted string buffers: each byte may become \xHH, plus "..." and NUL. */
#define QUOTE_BUF (QUOTE_MAX * 4u + 4u)
#define QUOTE_PATH_BUF (QUOTE_PATH_MAX * 4u + 4u)

/* An up vector counts as parallel to the view direction when the sine of
 * the angle between them is below this (about 0.00006 degrees): the right
 * vector of the camera basis, their normalised cross product, would keep
 * only about one significant digit in 32-bit floats. */
#define CAMERA_PARALLEL_SIN 1e-6

#define DEG_TO_RAD (3.14159265358979323846 / 180.0)

/* A material name and its index, sorted by name for lookups. */
typedef struct {
  const char *name;
  uint32_t index;
} mat_ref_t;

typedef struct {
  char path[PATH_BUF]; /* current JSON path, NUL-terminated */
  size_t len;          /* strlen(path) */
  ibpt_diag_t *diag;
  const char *base_dir;
  ibpt_scene_desc_t *desc;
  mat_ref_t *by_name; /* desc->num_materials entries, sorted */
  char **tex_names;   /* file of each texture loaded, for sharing */
  uint32_t *tex_formats;
  uint32_t num_tex_names;
  const ibpt_scene_frame_t *frame; /* the animation frame read, or NULL */
} ctx_t;

/* ---- Paths and messages ---- */

/* Appends `s` to the path, cutting it with "..." when it does not fit. */
static void path_append(ctx_t *c, const char *s) {
  size_t n = strlen(s);
  if (c->len + n + 4 > PATH_BUF) {
    /* Keep what fits and mark the cut; room for "..." and NUL is kept. */
    if (c->len + 4 <= PATH_BUF) {
      size_t room = PATH_BUF - 4 - c->len;
      memcpy(c->path + c->len, s, room);
      memcpy(c->path + c->len + room, "...", 4);
      c->len += room + 3;
    }
    return;
  }
  memcpy(c->path + c->len, s, n + 1);
  c->len += n;
}

static void path_pop(ctx_t *c, size_t mark) {
  c->len = mark;
  c->path[mark] = '\0';
}

/* Writes `s` into `out` (4 * max + 4 bytes) with '"', '\\' and
 * unprintable bytes escaped, cut after `max` bytes of input with "...". */
static const char *quote_n(const char *s, char *out, size_t max) {
  static const char hex[] = "0123456789abcdef";
  size_t o = 0, i = 0;
  for (; s[i] != '\0' && i < max; i++) {
    unsigned char ch = (unsigned char)s[i];
    if (ch == '"' || ch == '\\') {
      out[o++] = '\\';
      out[o++] = (char)ch;
    } else if (ch >= 0x20 && ch < 0x7f) {
      out[o++] = (char)ch;
    } else {
      out[o++] = '\\';
      out[o++] = 'x';
      out[o++] = hex[ch >> 4];
      out[o++] = hex[ch & 15];
    }
  }
  if (s[i] != '\0') {
    memcpy(out + o, "...", 3);
    o += 3;
  }
  out[o] = '\0';
  return out;
}

/* quote_n() for names and values, into a QUOTE_BUF buffer. */
static const char *quote(const char *s, char *out) {
  return quote_n(s, out, QUOTE_MAX);
}

static int is_identifier(const char *s) {
  if (!((*s >= 'a' && *s <= 'z') || (*s >= 'A' && *s <= 'Z') || *s == '_'))
    return 0;
  for (s++; *s; s++)
    if (!((*s >= 'a' && *s <= 'z') || (*s >= 'A' && *s <= 'Z') ||
          (*s >= '0' && *s <= '9') || *s == '_' || *s == '-'))
      return 0;
  return 1;
}

/* Appends an object key to the path; returns the mark to pop back to. */
static size_t push_key(ctx_t *c, const char *key) {
  size_t mark = c->len;
  if (key == NULL) key = "";
  if (is_identifier(key)) {
    if (c->len > 0) path_append(c, ".");
    path_append(c, key);
  } else {
    char q[QUOTE_BUF], seg[QUOTE_BUF + 8];
    snprintf(seg, sizeof(seg), "[\"%s\"]", quote(key, q));
    path_append(c, seg);
  }
  return mark;
}

/* Appends an array index to the path; returns the mark to pop back to. */
static size_t push_index(ctx_t *c, size_t i) {
  size_t mark = c->len;
  char seg[32];
  snprintf(seg, sizeof(seg), "[%zu]", i);
  path_append(c, seg);
  return mark;
}

/* Fills the diagnostic with "<path>: <reason>" for the code `err`. */
static void fail_set(ctx_t *c, int err, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void fail_set(ctx_t *c, int err, const char *fmt, ...) {
  char reason[IBPT_WHY_MAX];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(reason, sizeof(reason), fmt, ap);
  va_end(ap);
  ibpt_diag_set(c->diag, err, "%s: %s", c->len ? c->path : "(root)", reason);
}

/* Like fail_set(), for the member `key` of the current object. */
static void fail_key_set(ctx_t *c, const char *key, int err, const char *fmt,
                         ...) __attribute__((format(printf, 4, 5)));
static void fail_key_set(ctx_t *c, const char *key, int err, const char *fmt,
                         ...) {
  char reason[IBPT_WHY_MAX];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(reason, sizeof(reason), fmt, ap);
  va_end(ap);
  push_key(c, key);
  fail_set(c, err, "%s", reason);
}

/*
 * `return fail(c, err, ...)` fills the diagnostic and returns `err`. Macros
 * rather than functions so that the code returned is visibly `err` (the
 * static analyser does not look into variadic functions); `err` is always
 * a constant or a plain variable here.
 */
#define fail(c, err, ...) (fail_set((c), (err), __VA_ARGS__), (err))
#define fail_key(c, key, err, ...) \
  (fail_key_set((c), (key), (err), __VA_ARGS__), (err))

static int fail_missing(ctx_t *c, const char *key) {
  return fail(c, IBPT_ESCENE, "missing required key \"%s\"", key);
}

static const char *type_name(const cJSON *it) {
  if (cJSON_IsObject(it)) return "an object";
  if (cJSON_IsArray(it)) return "an array";
  if (cJSON_IsString(it)) return "a string";
  if (cJSON_IsNumber(it)) return "a number";
  if (cJSON_IsBool(it)) return "a boolean";
  if (cJSON_IsNull(it)) return "null";
  return "an invalid value";
}

/* ---- Schema helpers ---- */

/*
 * Checks that every key of `obj` is one of the `n` (at most 32) `allowed`
 * keys and that none repeats. `what` names the object in the message
 * ("a sphere"). Returns 0 or IBPT_ESCENE.
 */
static int check_keys(ctx_t *c, const cJSON *obj, const char *const *allowed,
                      size_t n, const char *what) {
  uint32_t seen = 0;
  for (const cJSON *it = obj->child; it != NULL; it = it->next) {
    const char *key = it->string ? it->string : "";
    size_t k = 0;
    while (k < n && strcmp(key, allowed[k]) != 0) k++;
    if (k == n) {
      char list[IBPT_WHY_MAX / 2];
      size_t o = 0;
      list[0] = '\0';
      for (size_t j = 0; j < n; j++) {
        int w = snprintf(list + o, sizeof(list) - o, "%s%s", j ? ", " : "",
                         allowed[j]);
        if (w < 0 || (size_t)w >= sizeof(list) - o) break;
        o += (size_t)w;
      }
      push_key(c, key);
      return fail(c, IBPT_ESCENE, "unknown key (%s takes: %s)", what, list);
    }
    if (seen & (1u << k)) {
      push_key(c, key);
      return fail(c, IBPT_ESCENE, "duplicate key");
    }
    seen |= 1u << k;
  }
  return 0;
}

static const cJSON *member(const cJSON *obj, const char *key) {
  return cJSON_GetObjectItemCaseSensitive(obj, key);
}

/* Reads the current item as a finite number within IBPT_SCENE_COORD_MAX. */
static int read_number(ctx_t *c, const cJSON *it, double *out) {
  if (!cJSON_IsNumber(it))
    return fail(c, IBPT_ESCENE, "must be a number (got %s)", type_name(it));
  double v = it->valuedouble;
  if (!isfinite(v)) return fail(c, IBPT_ESCENE, "must be finite");
  if (fabs(v) > IBPT_SCENE_COORD_MAX)
    return fail(c, IBPT_ESCENE, "magnitude must be at most %g",
                IBPT_SCENE_COORD_MAX);
  *out = v;
  return 0;
}

/* Reads the current item as an integer in [lo, hi]. */
static int read_uint(ctx_t *c, const cJSON *it, uint32_t lo, uint32_t hi,
                     uint32_t *out) {
  if (!cJSON_IsNumber(it))
    return fail(c, IBPT_ESCENE, "must be an integer (got %s)",
                type_name(it));
  double v = it->valuedouble;
  if (!isfinite(v)) return fail(c, IBPT_ESCENE, "must be finite");
  if (v != floor(v)) return fail(c, IBPT_ESCENE, "must be an integer");
  if (v < (double)lo || v > (double)hi)
    return fail(c, IBPT_ESCENE, "must be in [%u, %u]", lo, hi);
  *out = (uint32_t)v;
  return 0;
}

/* Reads the current item as an array of exactly `n` numbers. */
static int read_vec(ctx_t *c, const cJSON *it, int n, double *out) {
  if (!cJSON_IsArray(it))
    return fail(c, IBPT_ESCENE, "must be an array of %d numbers (got %s)", n,
                type_name(it));
  int count = 0;
  for (const cJSON *e = it->child; e != NULL; e = e->next) count++;
  if (count != n)
    return fail(c, IBPT_ESCENE,
                "must be an array of %d numbers (got %d element%s)", n, count,
                count == 1 ? "" : "s");
  int i = 0;
  for (const cJSON *e = it->child; e != NULL; e = e->next, i++) {
    size_t mark = push_index(c, (size_t)i);
    int err = read_number(c, e, &out[i]);
    if (err) return err;
    path_pop(c, mark);
  }
  return 0;
}

/*
 * Looks up obj[key] and reads it with read_number(). `*present` tells
 * whether it was there; a missing required key is an error.
 */
static int get_number(ctx_t *c, const cJSON *obj, const char *key,
                      int required, double *out, int *present) {
  const cJSON *it = member(obj, key);
  *present = it != NULL;
  if (it == NULL) return required ? fail_missing(c, key) : 0;
  size_t mark = push_key(c, key);
  int err = read_number(c, it, out);
  if (err) return err;
  path_pop(c, mark);
  return 0;
}

/* Like get_number() for an array of `n` numbers. */
static int get_vec(ctx_t *c, const cJSON *obj, const char *key, int n,
                   int required, double *out, int *present) {
  const cJSON *it = member(obj, key);
  *present = it != NULL;
  if (it == NULL) return required ? fail_missing(c, key) : 0;
  size_t mark = push_key(c, key);
  int err = read_vec(c, it, n, out);
  if (err) return err;
  path_pop(c, mark);
  return 0;
}

/* Looks up obj[key] as an integer in [lo, hi]; keeps `*out` if absent. */
static int get_uint(ctx_t *c, const cJSON *obj, const char *key,
                    int required, uint32_t lo, uint32_t hi, uint32_t *out) {
  const cJSON *it = member(obj, key);
  if (it == NULL) return required ? fail_missing(c, key) : 0;
  size_t mark = push_key(c, key);
  int err = read_uint(c, it, lo, hi, out);
  if (err) return err;
  path_pop(c, mark);
  return 0;
}

/* Looks up obj[key] as a string; `*out` is NULL when absent. */
static int get_string(ctx_t *c, const cJSON *obj, const char *key,
                      int required, const char **out) {
  const cJSON *it = member(obj, key);
  *out = NULL;
  if (it == NULL) return required ? fail_missing(c, key) : 0;
  if (!cJSON_IsString(it) || it->valuestring == NULL)
    return fail_key(c, key, IBPT_ESCENE, "must be a string (got %s)",
                    type_name(it));
  *out = it->valuestring;
  return 0;
}

/* Looks up obj[key] as a boolean, 0 or 1; `*out` is 0 when absent. */
static int get_bool(ctx_t *c, const cJSON *obj, const char *key, int *out) {
  const cJSON *it = member(obj, key);
  *out = 0;
  if (it == NULL) return 0;
  if (!cJSON_IsBool(it))
    return fail_key(c, key, IBPT_ESCENE, "must be a boolean (got %s)", type_name(it));
  *out = cJSON_IsTrue(it) ? 1 : 0;
  return 0;
}

/* Checks that the member `key` is an object; `*out` is NULL when absent. */
static int get_object(ctx_t *c, const cJSON *obj, const char *key,
                      int required, const cJSON **out) {
  const cJSON *it = member(obj, key);
  *out = NULL;
  if (it == NULL) return required ? fail_missing(c, key) : 0;
  if (!cJSON_IsObject(it))
    return fail_key(c, key, IBPT_ESCENE, "must be an object (got %s)",
                    type_name(it));
  *out = it;
  return 0;
}

/* Checks every component of a colour (already read) against [0, 1]. */
static int check_unit_vec(ctx_t *c, const char *key, const double *v) {
  for (int i = 0; i < 3; i++)
    if (!(v[i] >= 0.0 && v[i] <= 1.0)) {
      size_t mark = push_key(c, key);
      push_index(c, (size_t)i);
      int err = fail(c, IBPT_ESCENE, "must be in [0, 1]");
      path_pop(c, mark);
      return err;
    }
  return 0;
}

/* ---- Sections ---- */

static int parse_film(ctx_t *c, const cJSON *film) {
  static const char *const keys[] = {"width", "height"};
  int err = check_keys(c, film, keys, 2, "film");
  if (!err)
    err = get_uint(c, film, "width", 1, 1, IBPT_FILM_MAX, &c->desc->width);
  if (!err)
    err = get_uint(c, film, "height", 1, 1, IBPT_FILM_MAX, &c->desc->height);
  return err;
}

/*
 * Camera keyframes (docs/scene-format.md, "Animation"): "keyframes" is an
 * array of {"frame", "origin", "target", "fov_y"} in strictly increasing
 * integer frames; at frame f the camera's origin, target and fov_y are
 * interpolated linearly between the keys around f (held before the first
 * and after the last). Without a frame (c->frame NULL) the first key is
 * used. `fov` holds the camera's own fov_y (or a negative value for none)
 * on entry. Each key must be a valid camera with the camera's `up`.
 */
static int camera_key_check(ctx_t *c, const double o[3], const double t[3], const double up[3]);
static int parse_camera_keys(ctx_t *c, const cJSON *keys, const double up[3], double origin[3],
                             double target[3], double *fov) {
  static const char *const kkeys[] = {"frame", "origin", "target", "fov_y"};
  if (!cJSON_IsArray(keys)) return fail(c, IBPT_ESCENE, "must be an array (got %s)", type_name(keys));
  size_t n = 0, i = 0;
  for (const cJSON *k = keys->child; k; k = k->next) n++;
  if (n == 0) return fail(c, IBPT_ESCENE, "must hold at least one keyframe");
  if (n > IBPT_CAMERA_KEYS_MAX)
    return fail(c, IBPT_ETOOBIG, "%zu keyframes exceed the cap of %u (IBPT_CAMERA_KEYS_MAX)", n,
                IBPT_CAMERA_KEYS_MAX);
  double want = 0, prev_f = 0, prev_o[3] = {0}, prev_t[3] = {0}, prev_v = 0;
  int done = 0;
  for (const cJSON *k = keys->child; k; k = k->next, i++) {
    size_t mark = push_index(c, i);
    if (!cJSON_IsObject(k)) return fail(c, IBPT_ESCENE, "must be an object (got %s)", type_name(k));
    int err = check_keys(c, k, kkeys, 4, "a camera keyframe"), have;
    if (err) return err;
    const cJSON *fi = member(k, "frame");
    if (fi == NULL) return fail_missing(c, "frame");
    double fv = cJSON_IsNumber(fi) ? fi->valuedouble : NAN;
    if (!(fv == floor(fv)) || fabs(fv) > IBPT_FRAME_MAX)
      return fail_key(c, "frame", IBPT_ESCENE, "must be an integer in [-%d, %d]", IBPT_FRAME_MAX,
                      IBPT_FRAME_MAX);
    if (i > 0 && !(fv > prev_f))
      return fail_key(c, "frame", IBPT_ESCENE, "must be greater than the previous keyframe's (%.0f)", prev_f);
    double o[3], t[3], v = *fov;
    if ((err = get_vec(c, k, "origin", 3, 1, o, &have))) return err;
    if ((err = get_vec(c, k, "target", 3, 1, t, &have))) return err;
    if ((err = get_number(c, k, "fov_y", 0, &v, &have))) return err;
    if (!have && v < 0) return fail_missing(c, "fov_y");
    if (!((float)v > 0.0f && (float)v < 180.0f)) return fail_key(c, "fov_y", IBPT_ESCENE, "must be in (0, 180)");
    if ((err = camera_key_check(c, o, t, up))) return err;
    path_pop(c, mark);
    if (i == 0) want = c->frame ? (double)c->frame->frame : fv;
    if (!done && want <= fv) {
      /* the first key at or after the frame: interpolate from the previous */
      double u = i == 0 ? 1.0 : (want - prev_f) / (fv - prev_f);
      for (int a = 0; a < 3; a++) {
        origin[a] = i == 0 ? o[a] : prev_o[a] + u * (o[a] - prev_o[a]);
        target[a] = i == 0 ? t[a] : prev_t[a] + u * (t[a] - prev_t[a]);
      }
      *fov = i == 0 ? v : prev_v + u * (v - prev_v);
      done = 1;
    }
    prev_f = fv;
    prev_v = v;
    memcpy(prev_o, o, sizeof(o));
    memcpy(prev_t, t, sizeof(t));
  }
  if (!done) { /* after the last key: held */
    memcpy(origin, prev_o, sizeof(prev_o));
    memcpy(target, prev_t, sizeof(prev_t));
    *fov = prev_v;
  }
  return 0;
}

/* The view of one camera (a key, or the camera at its frame): target away
 * from origin, up not parallel to the view, checked on the 32-bit values
 * that the renderer sees. The message names the current path. */
static int camera_key_check(ctx_t *c, const double o[3], const double t[3], const double up[3]) {
  double dir[3], len2 = 0.0, up2 = 0.0;
  for (int i = 0; i < 3; i++) {
    dir[i] = (double)(float)t[i] - (float)o[i];
    len2 += dir[i] * dir[i];
    up2 += (double)(float)up[i] * (float)up[i];
  }
  if (!(len2 > 0.0)) return fail_key(c, "target", IBPT_ESCENE, "must differ from origin");
  double u[3] = {(float)up[0], (float)up[1], (float)up[2]};
  double cx = u[1] * dir[2] - u[2] * dir[1];
  double cy = u[2] * dir[0] - u[0] * dir[2];
  double cz = u[0] * dir[1] - u[1] * dir[0];
  if (!(sqrt(cx * cx + cy * cy + cz * cz) > CAMERA_PARALLEL_SIN * sqrt(up2) * sqrt(len2)))
    return fail(c, IBPT_ESCENE, "the camera's up must be nonzero and not parallel to the view direction");
  return 0;
}

static int parse_camera(ctx_t *c, const cJSON *cam) {
  static const char *const keys[] = {
      "type", "origin", "target", "up", "fov_y", "aperture_radius",
      "focus_distance", "keyframes"};
  ibpt_desc_camera_t *out = &c->desc->camera;
  int err = check_keys(c, cam, keys, 8, "camera");
  if (err) return err;
  const char *type;
  if ((err = get_string(c, cam, "type", 1, &type))) return err;
  int pinhole = strcmp(type, "pinhole") == 0;
  if (!pinhole && strcmp(type, "thinlens") != 0) {
    char q[QUOTE_BUF];
    return fail_key(c, "type", IBPT_ESCENE,
                    "unknown camera type \"%s\" (expected thinlens or "
                    "pinhole)",
                    quote(type, q));
  }
  double origin[3], target[3], up[3], fov = -1.0, aperture = 0.0, focus = 0.0;
  int have, have_focus;
  const cJSON *keyframes = member(cam, "keyframes");
  if (keyframes != NULL) {
    if (member(cam, "origin") != NULL)
      return fail_key(c, "origin", IBPT_ESCENE, "cannot be given with \"keyframes\" (each keyframe gives it)");
    if (member(cam, "target") != NULL)
      return fail_key(c, "target", IBPT_ESCENE, "cannot be given with \"keyframes\" (each keyframe gives it)");
    if ((err = get_vec(c, cam, "up", 3, 1, up, &have))) return err;
    if ((err = get_number(c, cam, "fov_y", 0, &fov, &have))) return err;
    if (have && !((float)fov > 0.0f && (float)fov < 180.0f))
      return fail_key(c, "fov_y", IBPT_ESCENE, "must be in (0, 180)");
    size_t mark = push_key(c, "keyframes");
    if ((err = parse_camera_keys(c, keyframes, up, origin, target, &fov))) return err;
    path_pop(c, mark);
  } else {
    if ((err = get_vec(c, cam, "origin", 3, 1, origin, &have))) return err;
    if ((err = get_vec(c, cam, "target", 3, 1, target, &have))) return err;
    if ((err = get_vec(c, cam, "up", 3, 1, up, &have))) return err;
    if ((err = get_number(c, cam, "fov_y", 1, &fov, &have))) return err;
  }
  /* Checked as the 32-bit value: 179.999999999 would round to 180. */
  if (!((float)fov > 0.0f && (float)fov < 180.0f))
    return fail_key(c, "fov_y", IBPT_ESCENE, "must be in (0, 180)");
  if ((err = get_number(c, cam, "aperture_radius", 0, &aperture, &have)))
    return err;
  if (!(aperture >= 0.0))
    return fail_key(c, "aperture_radius", IBPT_ESCENE, "must be >= 0");
  if (pinhole && aperture != 0.0)
    return fail_key(c, "aperture_radius", IBPT_ESCENE,
                    "must be absent or 0 for a pinhole camera");
  if ((err = get_number(c, cam, "focus_distance", 0, &focus, &have_focus)))
    return err;
  if (have_focus && !((float)focus > 0.0f))
    return fail_key(c, "focus_distance", IBPT_ESCENE, "must be > 0");
  if (keyframes != NULL && c->frame != NULL) {
    /* The camera between two valid keys may still look along its up. */
    char at[48];
    snprintf(at, sizeof(at), "keyframes (at frame %ld)", (long)c->frame->frame);
    size_t mark = push_key(c, at);
    if ((err = camera_key_check(c, origin, target, up))) return err;
    path_pop(c, mark);
  }

  /* The checks below use the 32-bit values that the renderer will see. */
  for (int i = 0; i < 3; i++) {
    out->origin[i] = (float)origin[i];
    out->target[i] = (float)target[i];
    out->up[i] = (float)up[i];
  }
  double dir[3], u[3], len2 = 0.0, up2 = 0.0;
  for (int i = 0; i < 3; i++) {
    dir[i] = (double)out->target[i] - out->origin[i];
    u[i] = out->up[i];
    len2 += dir[i] * dir[i];
    up2 += u[i] * u[i];
  }
  if (!(len2 > 0.0))
    return fail_key(c, "target", IBPT_ESCENE, "must differ from origin");
  double cx = u[1] * dir[2] - u[2] * dir[1];
  double cy = u[2] * dir[0] - u[0] * dir[2];
  double cz = u[0] * dir[1] - u[1] * dir[0];
  double cross = sqrt(cx * cx + cy * cy + cz * cz);
  if (!(cross > CAMERA_PARALLEL_SIN * sqrt(up2) * sqrt(len2)))
    return fail_key(c, "up", IBPT_ESCENE,
                    "must be nonzero and not parallel to the view direction");
  out->fov_y_degrees = (float)fov;
  out->aperture_radius = (float)aperture;
  out->focus_distance = have_focus ? (float)focus : (float)sqrt(len2);
  return 0;
}

static int parse_render(ctx_t *c, const cJSON *render) {
  static const char *const keys[] = {"max_depth", "rr_depth"};
  int err = check_keys(c, render, keys, 2, "render");
  if (!err)
    err = get_uint(c, render, "max_depth", 0, 1, IBPT_MAX_DEPTH_LIMIT,
                   &c->desc->max_depth);
  if (!err)
    err = get_uint(c, render, "rr_depth", 0, 0, IBPT_MAX_DEPTH_LIMIT,
                   &c->desc->rr_depth);
  return err;
}

static int check_mesh_path(ctx_t *c, const char *file);

/* 1 when `file` ends in `ext` (lower case, with the dot), any case. */
static int has_ext(const char *file, const char *ext) {
  size_t fl = strlen(file), el = strlen(ext);
  if (fl < el) return 0;
  for (size_t i = 0; i < el; i++)
    if ((file[fl - el + i] | 0x20) != ext[i]) return 0;
  return 1;
}

/* IEEE half of a float (round to nearest even; overflow to infinity is
 * excluded by the caller's finite, clamped inputs). */
static uint16_t float_to_half(float f) {
  uint32_t x;
  memcpy(&x, &f, sizeof(x));
  uint32_t sign = (x >> 16) & 0x8000u;
  x &= 0x7fffffffu;
  if (x >= 0x477fe000u) return (uint16_t)(sign | 0x7bffu); /* clamp at 65504 */
  if (x < 0x38800000u) { /* subnormal half */
    float a;
    memcpy(&a, &x, sizeof(a));
    return (uint16_t)(sign | (uint32_t)lrintf(a * 16777216.0f));
  }
  uint32_t r = x - 0x38000000u;
  r = (r + 0x0fffu + ((r >> 13) & 1u)) >> 13;
  return (uint16_t)(sign | r);
}

/*
 * Loads a texture file (PNG, JPEG: 8 bits, `srgb` picks the format; EXR,
 * HDR: half floats) relative to the scene's folder into the description,
 * once per (file, colour space); stores its index.
 */
static int load_texture(ctx_t *c, const char *file, int srgb, uint32_t *index) {
  int err = check_mesh_path(c, file);
  if (err) return err;
  int hdr = has_ext(file, ".exr") || has_ext(file, ".hdr");
  uint32_t fmt = hdr ? IBPT_TEX_RGBA16F : srgb ? IBPT_TEX_RGBA8_SRGB : IBPT_TEX_RGBA8_LINEAR;
  for (uint32_t i = 0; i < c->num_tex_names; i++)
    if (c->tex_formats[i] == fmt && strcmp(c->tex_names[i], file) == 0) {
      *index = i;
      return 0;
    }
  char q[QUOTE_PATH_BUF];
  size_t n = strlen(c->base_dir) + strlen(file) + 2;
  char *full = malloc(n);
  if (!full) return fail(c, IBPT_ENOMEM, "out of memory");
  snprintf(full, n, "%s/%s", c->base_dir, file);
  ibpt_diag_t d = {{0}};
  int w = 0, h = 0;
  void *texels = NULL;
  if (hdr) {
    float *rgb = NULL;
    err = has_ext(file, ".hdr")
              ? ibpt_hdr_read_rgb_capped(full, IBPT_TEXTURE_MAX_PIXELS, &w, &h, &rgb, &d)
              : ibpt_exr_read_rgb_capped(full, "", IBPT_TEXTURE_MAX_PIXELS, &w, &h, &rgb, &d);
    if (!err) {
      uint16_t *hv = malloc((size_t)w * (size_t)h * 8u);
      if (!hv) err = IBPT_ENOMEM, snprintf(d.msg, sizeof(d.msg), "out of memory");
      for (size_t i = 0; hv && i < (size_t)w * (size_t)h; i++) {
        for (int k = 0; k < 3; k++) {
          float v = rgb[3 * i + k];
          if (!(v >= 0.0f) || !isfinite(v)) v = 0.0f; /* no negative or NaN light */
          hv[4 * i + k] = float_to_half(v);
        }
        hv[4 * i + 3] = 0x3c00u; /* 1.0 */
      }
      texels = hv;
    }
    free(rgb);
  } else if (has_ext(file, ".png") || has_ext(file, ".jpg") || has_ext(file, ".jpeg")) {
    char *data = NULL;
    size_t len = 0;
    char why[IBPT_WHY_MAX];
    err = ibpt_file_read_capped(full, IBPT_TEXTURE_FILE_MAX, &data, &len, why);
    if (err) {
      snprintf(d.msg, sizeof(d.msg), "%s", why);
    } else {
      uint8_t *rgba = NULL;
      err = has_ext(file, ".png")
                ? ibpt_png_decode(data, len, IBPT_TEXTURE_MAX_PIXELS, &w, &h, &rgba, &d)
                : ibpt_jpeg_decode(data, len, IBPT_TEXTURE_MAX_PIXELS, &w, &h, &rgba, &d);
      texels = rgba;
    }
    free(data);
  } else {
    free(full);
    return fail_key(c, "file", IBPT_ESCENE,
                    "texture \"%s\": expected a .png, .jpg, .jpeg, .exr or .hdr file",
                    quote_n(file, q, QUOTE_PATH_MAX));
  }
  free(full);
  if (err)
    return fail_key(c, "file", err == IBPT_ETOOBIG || err == IBPT_ENOMEM ? err : IBPT_ESCENE,
                    "texture \"%s\": %s", quote_n(file, q, QUOTE_PATH_MAX), d.msg);
  ibpt_desc_texture_t t = {fmt, (uint32_t)w, (uint32_t)h, texels};
  err = ibpt_scene_desc_add_texture(c->desc, &t, index);
  free(texels);
  if (err)
    return fail_key(c, "file", err, "texture \"%s\": %dx%d exceeds the texture caps",
                    quote_n(file, q, QUOTE_PATH_MAX), w, h);
  char **names = realloc(c->tex_names, sizeof(char *) * (c->num_tex_names + 1));
  uint32_t *fmts = realloc(c->tex_formats, sizeof(uint32_t) * (c->num_tex_names + 1));
  if (names) c->tex_names = names;
  if (fmts) c->tex_formats = fmts;
  char *dup = names && fmts ? strdup(file) : NULL;
  if (!dup) return fail(c, IBPT_ENOMEM, "out of memory");
  c->tex_names[c->num_tex_names] = dup;
  c->tex_formats[c->num_tex_names++] = fmt;
  return 0;
}

/* A wrap mode by name, or -1 (a sentinel, not an error code) for none. */
static int wrap_mode(const char *s) {
  if (strcmp(s, "repeat") == 0) return (int)IBPT_WRAP_REPEAT;
  if (strcmp(s, "clamp") == 0) return (int)IBPT_WRAP_CLAMP;
  if (strcmp(s, "mirror") == 0) return (int)IBPT_WRAP_MIRROR;
  return -1;
}

/* Parses obj[key], a texture reference: a file name, or an object with
 * "file" and optional "wrap_s", "wrap_t", "offset", "scale", "rotation". */
static int parse_texref(ctx_t *c, const cJSON *obj, const char *key, int srgb,
                        ibpt_desc_texref_t *r) {
  static const char *const keys[] = {"file", "wrap_s", "wrap_t", "offset", "scale", "rotation"};
  const cJSON *it = member(obj, key);
  if (it == NULL) return 0;
  size_t mark = push_key(c, key);
  const char *file = NULL;
  int err = 0;
  if (cJSON_IsString(it) && it->valuestring) {
    file = it->valuestring;
  } else if (cJSON_IsObject(it)) {
    if ((err = check_keys(c, it, keys, 6, "a texture"))) return err;
    if ((err = get_string(c, it, "file", 1, &file))) return err;
    const char *wn[2] = {"wrap_s", "wrap_t"};
    uint32_t *wv[2] = {&r->wrap_s, &r->wrap_t};
    for (int k = 0; k < 2; k++) {
      const char *ws;
      if ((err = get_string(c, it, wn[k], 0, &ws))) return err;
      if (ws == NULL) continue;
      int m = wrap_mode(ws);
      if (m < 0) return fail_key(c, wn[k], IBPT_ESCENE, "must be \"repeat\", \"clamp\" or \"mirror\"");
      *wv[k] = (uint32_t)m;
    }
    double off[2] = {0, 0}, sc[2] = {1, 1}, rot = 0;
    int have;
    if ((err = get_vec(c, it, "offset", 2, 0, off, &have))) return err;
    if ((err = get_vec(c, it, "scale", 2, 0, sc, &have))) return err;
    if ((err = get_number(c, it, "rotation", 0, &rot, &have))) return err;
    /* The bounds ibpt_scene_desc_add_pbr checks. */
    if (fabs(off[0]) > 1e6 || fabs(off[1]) > 1e6 || fabs(sc[0]) > 1e6 || fabs(sc[1]) > 1e6 ||
        fabs(rot) > 1e6)
      return fail(c, IBPT_ESCENE, "offset, scale and rotation must lie within +-1e6");
    for (int k = 0; k < 2; k++) {
      r->offset[k] = (float)off[k];
      r->scale[k] = (float)sc[k];
    }
    r->rotation = (float)rot;
  } else {
    return fail(c, IBPT_ESCENE, "must be a file name or an object (got %s)", type_name(it));
  }
  if ((err = load_texture(c, file, srgb, &r->texture))) return err;
  path_pop(c, mark);
  return 0;
}

/* Reads obj[key] as a number in [lo, hi] into `*out` when present. */
static int get_ranged(ctx_t *c, const cJSON *obj, const char *key, double lo, double hi,
                      float *out) {
  double v;
  int have, err = get_number(c, obj, key, 0, &v, &have);
  if (err || !have) return err;
  if (!(v >= lo && v <= hi)) return fail_key(c, key, IBPT_ESCENE, "must be in [%g, %g]", lo, hi);
  *out = (float)v;
  return 0;
}

/* The "pbr" material: glTF metallic-roughness (docs/scene-format.md). */
static int parse_pbr(ctx_t *c, const cJSON *m, ibpt_material_t *out) {
  static const char *const keys[] = {
      "type", "base_color", "metallic", "roughness", "emissive", "emissive_strength",
      "transmission", "ior", "alpha_mode", "alpha_cutoff", "double_sided", "normal_scale",
      "base_color_texture", "metallic_roughness_texture", "normal_texture",
      "emissive_texture", "transmission_texture", "emissive_two_sided"};
  int err = check_keys(c, m, keys, 18, "a pbr material");
  if (err) return err;
  ibpt_desc_pbr_t p;
  ibpt_desc_pbr_init(&p);
  const cJSON *bc = member(m, "base_color");
  if (bc != NULL) {
    int n = cJSON_IsArray(bc) && cJSON_GetArraySize(bc) == 4 ? 4 : 3;
    double v[4] = {1, 1, 1, 1};
    int have;
    if ((err = get_vec(c, m, "base_color", n, 0, v, &have))) return err;
    for (int i = 0; i < 4; i++) {
      if (!(v[i] >= 0.0 && v[i] <= 1.0))
        return fail_key(c, "base_color", IBPT_ESCENE, "components must be in [0, 1]");
      p.base_color[i] = (float)v[i];
    }
  }
  double e[3] = {0, 0, 0};
  int have;
  if ((err = get_vec(c, m, "emissive", 3, 0, e, &have))) return err;
  for (int i = 0; i < 3; i++) {
    if (!(e[i] >= 0.0 && e[i] <= 1.0))
      return fail_key(c, "emissive", IBPT_ESCENE, "components must be in [0, 1]");
    p.emissive[i] = (float)e[i];
  }
  if ((err = get_ranged(c, m, "metallic", 0, 1, &p.metallic)) ||
      (err = get_ranged(c, m, "roughness", 0, 1, &p.roughness)) ||
      (err = get_ranged(c, m, "emissive_strength", 0, 1e12, &p.emissive_strength)) ||
      (err = get_ranged(c, m, "transmission", 0, 1, &p.transmission)) ||
      (err = get_ranged(c, m, "ior", 1, 10, &p.ior)) ||
      (err = get_ranged(c, m, "alpha_cutoff", 0, 1, &p.alpha_cutoff)) ||
      (err = get_ranged(c, m, "normal_scale", -1e3, 1e3, &p.normal_scale)))
    return err;
  const char *am;
  if ((err = get_string(c, m, "alpha_mode", 0, &am))) return err;
  if (am != NULL) {
    if (strcmp(am, "opaque") == 0) p.alpha_mode = IBPT_ALPHA_OPAQUE;
    else if (strcmp(am, "mask") == 0) p.alpha_mode = IBPT_ALPHA_MASK;
    else if (strcmp(am, "blend") == 0) p.alpha_mode = IBPT_ALPHA_BLEND;
    else return fail_key(c, "alpha_mode", IBPT_ESCENE, "must be \"opaque\", \"mask\" or \"blend\"");
  }
  const cJSON *ds = member(m, "double_sided");
  if (ds != NULL && !cJSON_IsBool(ds))
    return fail_key(c, "double_sided", IBPT_ESCENE, "must be a boolean (got %s)", type_name(ds));
  /* ibpt-scene/1 surfaces scatter on both sides unless told otherwise. */
  p.double_sided = ds == NULL || cJSON_IsTrue(ds);
  if ((err = get_bool(c, m, "emissive_two_sided", &p.emissive_two_sided))) return err;
  if ((err = parse_texref(c, m, "base_color_texture", 1, &p.base_color_tex)) ||
      (err = parse_texref(c, m, "metallic_roughness_texture", 0, &p.metallic_roughness_tex)) ||
      (err = parse_texref(c, m, "normal_texture", 0, &p.normal_tex)) ||
      (err = parse_texref(c, m, "emissive_texture", 1, &p.emissive_tex)) ||
      (err = parse_texref(c, m, "transmission_texture", 0, &p.transmission_tex)))
    return err;
  uint32_t idx;
  err = ibpt_desc_pbr_push(c->desc, &p, &idx);
  if (err) return fail(c, err, "out of memory or beyond the cap of PBR materials");
  memset(out, 0, sizeof(*out));
  out->type = IBPT_MAT_PBR;
  for (int i = 0; i < 3; i++) out->reflectance[i] = p.base_color[i];
  out->ior = p.ior;
  out->roughness = p.roughness;
  out->metallic = p.metallic;
  out->transmission = p.transmission;
  out->pbr = idx;
  return 0;
}

/* Parses one material (the path names it already). */
static int parse_material(ctx_t *c, const cJSON *m, ibpt_material_t *out) {
  static const char *const diffuse[] = {"type", "reflectance"};
  static const char *const dielectric[] = {"type", "ior"};
  static const char *const conductor[] = {"type", "reflectance",
                                          "roughness"};
  if (!cJSON_IsObject(m))
    return fail(c, IBPT_ESCENE, "must be an object (got %s)", type_name(m));
  const char *type;
  int err = get_string(c, m, "type", 1, &type);
  if (err) return err;
  memset(out, 0, sizeof(*out));
  double refl[3] = {1.0, 1.0, 1.0}, v = 0.0;
  int have;
  if (strcmp(type, "pbr") == 0) return parse_pbr(c, m, out);
  if (strcmp(type, "diffuse") == 0 || strcmp(type, "mirror") == 0) {
    int is_diffuse = type[0] == 'd';
    out->type = is_diffuse ? IBPT_MAT_DIFFUSE : IBPT_MAT_MIRROR;
    err = check_keys(c, m, diffuse, 2,
                     is_diffuse ? "a diffuse material" : "a mirror material");
    if (!err) err = get_vec(c, m, "reflectance", 3, 1, refl, &have);
    if (!err) err = check_unit_vec(c, "reflectance", refl);
  } else if (strcmp(type, "dielectric") == 0) {
    out->type = IBPT_MAT_DIELECTRIC;
    err = check_keys(c, m, dielectric, 2, "a dielectric material");
    if (!err) err = get_number(c, m, "ior", 1, &v, &have);
    if (!err && !((float)v > 0.0f))
      err = fail_key(c, "ior", IBPT_ESCENE, "must be > 0");
    if (!err) out->ior = (float)v;
  } else if (strcmp(type, "conductor") == 0) {
    out->type = IBPT_MAT_CONDUCTOR;
    err = check_keys(c, m, conductor, 3, "a conductor material");
    if (!err) err = get_vec(c, m, "reflectance", 3, 1, refl, &have);
    if (!err) err = check_unit_vec(c, "reflectance", refl);
    if (!err) err = get_number(c, m, "roughness", 1, &v, &have);
    if (!err && !(v >= 0.0 && v <= 1.0))
      err = fail_key(c, "roughness", IBPT_ESCENE, "must be in [0, 1]");
    if (!err) out->roughness = (float)v;
  } else {
    char q[QUOTE_BUF];
    return fail_key(c, "type", IBPT_ESCENE,
                    "unknown material type \"%s\" (expected diffuse, mirror, "
                    "dielectric, conductor or pbr)",
                    quote(type, q));
  }
  if (err) return err;
  /* A dielectric keeps reflectance 1: it has no tint. */
  for (int i = 0; i < 3; i++) out->reflectance[i] = (float)refl[i];
  return 0;
}

static int cmp_mat_ref(const void *a, const void *b) {
  return strcmp(((const mat_ref_t *)a)->name, ((const mat_ref_t *)b)->name);
}

static int parse_materials(ctx_t *c, const cJSON *mats) {
  ibpt_scene_desc_t *d = c->desc;
  size_t n = 0;
  for (const cJSON *it = mats->child; it != NULL; it = it->next) n++;
  if (n > IBPT_SCENE_MAX_MATERIALS)
    return fail(c, IBPT_ETOOBIG,
                "%zu materials exceed the cap of %u "
                "(IBPT_SCENE_MAX_MATERIALS)",
                n, IBPT_SCENE_MAX_MATERIALS);
  if (n == 0) return 0;
  d->materials = calloc(n, sizeof(*d->materials));
  d->material_names = calloc(n, sizeof(*d->material_names));
  c->by_name = calloc(n, sizeof(*c->by_name));
  if (d->materials == NULL || d->material_names == NULL || c->by_name == NULL)
    return fail(c, IBPT_ENOMEM, "out of memory for %zu materials", n);
  uint32_t i = 0;
  for (const cJSON *it = mats->child; it != NULL; it = it->next, i++) {
    const char *name = it->string ? it->string : "";
    size_t mark = push_key(c, name);
    size_t len = strlen(name);
    if (len == 0)
      return fail(c, IBPT_ESCENE, "material name must not be empty");
    if (len >= IBPT_SCENE_MAX_NAME)
      return fail(c, IBPT_ESCENE, "material name must be at most %u bytes",
                  IBPT_SCENE_MAX_NAME - 1);
    int err = parse_material(c, it, &d->materials[i]);
    if (err) return err;
    memcpy(d->material_names[i], name, len + 1);
    c->by_name[i].name = d->material_names[i];
    c->by_name[i].index = i;
    d->num_materials = i + 1;
    path_pop(c, mark);
  }
  qsort(c->by_name, n, sizeof(*c->by_name), cmp_mat_ref);
  for (size_t k = 1; k < n; k++)
    if (strcmp(c->by_name[k - 1].name, c->by_name[k].name) == 0) {
      push_key(c, c->by_name[k].name);
      return fail(c, IBPT_ESCENE, "duplicate key");
    }
  return 0;
}

/* Index of the material called `name`, or -1 (a sentinel "not found",
 * not an error code). */
static long find_material(const ctx_t *c, const char *name) {
  if (c->by_name == NULL) return -1;
  mat_ref_t key = {name, 0};
  const mat_ref_t *hit = bsearch(&key, c->by_name, c->desc->num_materials,
                                 sizeof(*c->by_name), cmp_mat_ref);
  return hit ? (long)hit->index : -1;
}

/* Parses a mesh "transform" object (the path names it already). */
static int parse_transform(ctx_t *c, const cJSON *t, ibpt_xform_t *xf) {
  static const char *const keys[] = {"scale", "rotate", "translate",
                                     "matrix"};
  int err = check_keys(c, t, keys, 4, "a transform");
  if (err) return err;
  ibpt_xform_identity(xf);
  const cJSON *matrix = member(t, "matrix");
  if (matrix != NULL) {
    for (int k = 0; k < 3; k++)
      if (member(t, keys[k]) != NULL)
        return fail(c, IBPT_ESCENE,
                    "\"matrix\" cannot be combined with \"%s\"", keys[k]);
    double m[16];
    int have;
    if ((err = get_vec(c, t, "matrix", 16, 1, m, &have))) return err;
    if (m[12] != 0.0 || m[13] != 0.0 || m[14] != 0.0 || m[15] != 1.0)
      return fail_key(c, "matrix", IBPT_ESCENE,
                      "last row must be [0, 0, 0, 1] (only affine "
                      "transforms are allowed)");
    for (int i = 0; i < 3; i++) {
      for (int j = 0; j < 3; j++) xf->lin[i][j] = m[4 * i + j];
      xf->trans[i] = m[4 * i + 3];
    }
  } else {
    double s[3] = {1.0, 1.0, 1.0};
    const cJSON *scale = member(t, "scale");
    if (scale != NULL) {
      size_t mark = push_key(c, "scale");
      if (cJSON_IsNumber(scale)) {
        if ((err = read_number(c, scale, &s[0]))) return err;
        if (s[0] == 0.0) return fail(c, IBPT_ESCENE, "must be nonzero");
        s[1] = s[2] = s[0];
      } else if (cJSON_IsArray(scale)) {
        if ((err = read_vec(c, scale, 3, s))) return err;
        for (int i = 0; i < 3; i++)
          if (s[i] == 0.0) {
            push_index(c, (size_t)i);
            return fail(c, IBPT_ESCENE, "must be nonzero");
          }
      } else {
        return fail(c, IBPT_ESCENE,
                    "must be a number or an array of 3 numbers (got %s)",
                    type_name(scale));
      }
      path_pop(c, mark);
    }
    double r[4];
    int have_rot, have_tr;
    if ((err = get_vec(c, t, "rotate", 4, 0, r, &have_rot))) return err;
    double rot[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    if (have_rot) {
      double al = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
      if (!(al > 0.0) || !isfinite(al))
        return fail_key(c, "rotate", IBPT_ESCENE,
                        "axis (the first three numbers) must be nonzero");
      double x = r[0] / al, y = r[1] / al, z = r[2] / al;
      double th = r[3] * DEG_TO_RAD, co = cos(th), si = sin(th),
             tc = 1.0 - co;
      /* Rodrigues' formula: rotation by th about the unit axis (x, y, z),
       * counter-clockwise when the axis points at the viewer. */
      double rr[3][3] = {
          {tc * x * x + co, tc * x * y - si * z, tc * x * z + si * y},
          {tc * x * y + si * z, tc * y * y + co, tc * y * z - si * x},
          {tc * x * z - si * y, tc * y * z + si * x, tc * z * z + co}};
      memcpy(rot, rr, sizeof(rot));
    }
    double tr[3] = {0.0, 0.0, 0.0};
    if ((err = get_vec(c, t, "translate", 3, 0, tr, &have_tr))) return err;
    /* Scale, then rotate, then translate: p' = R (S p) + T. */
    for (int i = 0; i < 3; i++) {
      for (int j = 0; j < 3; j++) xf->lin[i][j] = rot[i][j] * s[j];
      xf->trans[i] = tr[i];
    }
  }
  if (ibpt_xform_finish(xf) != 0)
    return fail(c, IBPT_ESCENE, "singular transform (determinant %g)",
                xf->det);
  return 0;
}

/* Checks a mesh path against the bundle rules (see the file comment). */
static int check_mesh_path(ctx_t *c, const char *file) {
  if (c->base_dir == NULL)
    return fail_key(c, "file", IBPT_ESCENE,
                    "files cannot be loaded: the scene has no base "
                    "directory");
  if (file[0] == '\0')
    return fail_key(c, "file", IBPT_ESCENE, "must not be empty");
  if (file[0] == '/')
    return fail_key(c, "file", IBPT_ESCENE,
                    "must be a path relative to the scene's folder "
                    "(absolute paths are refused)");
  for (const char *p = file; *p;) {
    const char *e = strchr(p, '/');
    size_t n = e ? (size_t)(e - p) : strlen(p);
    if (n == 2 && p[0] == '.' && p[1] == '.')
      return fail_key(c, "file", IBPT_ESCENE,
                      "must not contain \"..\" components (files must "
                      "lie inside the scene's folder)");
    p += n;
    if (*p == '/') p++;
  }
  return 0;
}

/* Adds a triangle made by the parser (a quad half). */
static int add_triangle(ctx_t *c, const ibpt_desc_triangle_t *tri) {
  int err = ibpt_scene_desc_add_triangle(c->desc, tri);
  if (err == IBPT_ETOOBIG)
    return fail(c, err,
                "the scene would exceed the cap of %u triangles "
                "(IBPT_SCENE_MAX_TRIANGLES)",
                IBPT_SCENE_MAX_TRIANGLES);
  if (err) return fail(c, err, "out of memory");
  return 0;
}

/* Twice the area of the float triangle (a, b, c), computed in double. */
static double tri_area2(const float a[3], const float b[3], const float *cc) {
  double e1[3], e2[3];
  for (int i = 0; i < 3; i++) {
    e1[i] = (double)b[i] - a[i];
    e2[i] = (double)cc[i] - a[i];
  }
  double x = e1[1] * e2[2] - e1[2] * e2[1];
  double y = e1[2] * e2[0] - e1[0] * e2[2];
  double z = e1[0] * e2[1] - e1[1] * e2[0];
  return sqrt(x * x + y * y + z * z);
}

static int parse_quad(ctx_t *c, const cJSON *s, ibpt_desc_triangle_t *proto) {
  double o[3], u[3], v[3];
  int have, err;
  if ((err = get_vec(c, s, "origin", 3, 1, o, &have))) return err;
  if ((err = get_vec(c, s, "edge_u", 3, 1, u, &have))) return err;
  if ((err = get_vec(c, s, "edge_v", 3, 1, v, &have))) return err;
  double cx = u[1] * v[2] - u[2] * v[1];
  double cy = u[2] * v[0] - u[0] * v[2];
  double cz = u[0] * v[1] - u[1] * v[0];
  if (cx == 0.0 && cy == 0.0 && cz == 0.0)
    return fail(c, IBPT_ESCENE,
                "zero-area quad (edge_u x edge_v = 0)");
  /* Corners o, o+u, o+u+v, o+v; the two triangles keep the winding, so
   * both have the normal edge_u x edge_v. */
  float q[4][3];
  for (int i = 0; i < 3; i++) {
    double p[4] = {o[i], o[i] + u[i], o[i] + u[i] + v[i], o[i] + v[i]};
    for (int k = 0; k < 4; k++) {
      if (fabs(p[k]) > IBPT_SCENE_COORD_MAX)
        return fail(c, IBPT_ESCENE, "corners must lie within +-%g",
                    IBPT_SCENE_COORD_MAX);
      q[k][i] = (float)p[k];
    }
  }
  if (!(tri_area2(q[0], q[1], q[2]) > 0.0) ||
      !(tri_area2(q[0], q[2], q[3]) > 0.0))
    return fail(c, IBPT_ESCENE,
                "quad is degenerate at 32-bit float precision");
  static const int idx[2][3] = {{0, 1, 2}, {0, 2, 3}};
  /* Texture coordinates: (s, t) of origin + s edge_u + t edge_v. */
  static const float quv[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  for (int t = 0; t < 2; t++) {
    ibpt_desc_triangle_t tri = *proto;
    for (int k = 0; k < 3; k++) memcpy(tri.v[k], q[idx[t][k]], sizeof(q[0]));
    for (int k = 0; k < 3; k++) memcpy(tri.uv[k], quv[idx[t][k]], sizeof(quv[0]));
    /* Only PBR materials look textures up; the others keep no UVs. */
    tri.has_uv = c->desc->materials[proto->material].type == IBPT_MAT_PBR;
    if ((err = add_triangle(c, &tri))) return err;
  }
  return 0;
}

static int parse_sphere(ctx_t *c, const cJSON *s, const ibpt_desc_triangle_t
                        *proto) {
  double center[3], radius;
  int have, err;
  if ((err = get_vec(c, s, "center", 3, 1, center, &have))) return err;
  if ((err = get_number(c, s, "radius", 1, &radius, &have))) return err;
  if (!((float)radius > 0.0f))
    return fail_key(c, "radius", IBPT_ESCENE, "must be > 0");
  const cJSON *flip = member(s, "flip_normals");
  if (flip != NULL && !cJSON_IsBool(flip))
    return fail_key(c, "flip_normals", IBPT_ESCENE,
                    "must be a boolean (got %s)", type_name(flip));
  ibpt_desc_sphere_t sp;
  memset(&sp, 0, sizeof(sp));
  for (int i = 0; i < 3; i++) sp.center[i] = (float)center[i];
  sp.radius = (float)radius;
  sp.flip = flip != NULL && cJSON_IsTrue(flip);
  sp.material = proto->material;
  sp.emissive = proto->emissive;
  sp.two_sided = proto->two_sided;
  memcpy(sp.emission, proto->emission, sizeof(sp.emission));
  err = ibpt_scene_desc_add_sphere(c->desc, &sp);
  if (err == IBPT_ETOOBIG)
    return fail(c, err,
                "the scene would exceed the cap of %u spheres "
                "(IBPT_SCENE_MAX_SPHERES)",
                IBPT_SCENE_MAX_SPHERES);
  if (err) return fail(c, err, "out of memory");
  return 0;
}

static int parse_mesh(ctx_t *c, const cJSON *s,
                      const ibpt_desc_triangle_t *proto) {
  const char *file;
  int err = get_string(c, s, "file", 1, &file);
  if (err) return err;
  if ((err = check_mesh_path(c, file))) return err;
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  const cJSON *t;
  if ((err = get_object(c, s, "transform", 0, &t))) return err;
  if (t != NULL) {
    size_t mark = push_key(c, "transform");
    if ((err = parse_transform(c, t, &xf))) return err;
    path_pop(c, mark);
  }
  char why[IBPT_WHY_MAX];
  /* Only PBR materials look textures up: they take the file's UVs. */
  const ibpt_material_t *mat = &c->desc->materials[proto->material];
  ibpt_desc_triangle_t mp = *proto;
  mp.has_uv = mat->type == IBPT_MAT_PBR;
  uint32_t first = c->desc->num_triangles;
  err = ibpt_mesh_load(c->base_dir, file, &xf, &mp, c->desc, why);
  char q[QUOTE_PATH_BUF];
  if (err)
    return fail_key(c, "file", err, "mesh \"%s\": %s",
                    quote_n(file, q, QUOTE_PATH_MAX), why);
  /* A textured material needs texture coordinates on every triangle: a
   * mesh without them would show one texel everywhere. */
  const ibpt_desc_pbr_t *p = mp.has_uv && mat->pbr < c->desc->num_pbr ? &c->desc->pbr[mat->pbr] : NULL;
  const ibpt_desc_texref_t *refs[] = {p ? &p->base_color_tex : NULL, p ? &p->metallic_roughness_tex : NULL,
                                      p ? &p->normal_tex : NULL, p ? &p->emissive_tex : NULL,
                                      p ? &p->transmission_tex : NULL};
  int textured = 0;
  for (size_t k = 0; k < sizeof(refs) / sizeof(refs[0]); k++)
    textured |= refs[k] != NULL && refs[k]->texture != IBPT_NO_INDEX;
  uint32_t without = 0;
  char qm[QUOTE_BUF];
  for (uint32_t t = first; textured && t < c->desc->num_triangles; t++) without += !c->desc->triangles[t].has_uv;
  if (without > 0)
    return fail_key(c, "file", IBPT_ESCENE,
                    "mesh \"%s\": %u of its %u triangles have no texture coordinates (OBJ \"vt\", PLY u/v or "
                    "s/t), which the textures of material \"%s\" need",
                    quote_n(file, q, QUOTE_PATH_MAX), without, c->desc->num_triangles - first,
                    quote(c->desc->material_names[proto->material], qm));
  return 0;
}

static int parse_shape(ctx_t *c, const cJSON *s) {
  static const char *const quad[] = {"type", "material", "emission",
                                     "origin", "edge_u", "edge_v", "two_sided"};
  static const char *const sphere[] = {"type", "material", "emission",
                                       "center", "radius", "flip_normals", "two_sided"};
  static const char *const mesh[] = {"type", "material", "emission", "file",
                                     "transform", "two_sided"};
  if (!cJSON_IsObject(s))
    return fail(c, IBPT_ESCENE, "must be an object (got %s)", type_name(s));
  const char *type;
  int err = get_string(c, s, "type", 1, &type);
  if (err) return err;
  int kind;
  if (strcmp(type, "quad") == 0) {
    kind = 0;
    err = check_keys(c, s, quad, 7, "a quad");
  } else if (strcmp(type, "sphere") == 0) {
    kind = 1;
    err = check_keys(c, s, sphere, 7, "a sphere");
  } else if (strcmp(type, "mesh") == 0) {
    kind = 2;
    err = check_keys(c, s, mesh, 6, "a mesh");
  } else {
    char q[QUOTE_BUF];
    return fail_key(c, "type", IBPT_ESCENE,
                    "unknown shape type \"%s\" (expected quad, sphere or "
                    "mesh)",
                    quote(type, q));
  }
  if (err) return err;

  ibpt_desc_triangle_t proto;
  memset(&proto, 0, sizeof(proto));
  const char *mat;
  if ((err = get_string(c, s, "material", 1, &mat))) return err;
  long mi = find_material(c, mat);
  if (mi < 0) {
    char q[QUOTE_BUF];
    return fail_key(c, "material", IBPT_ESCENE, "unknown material \"%s\"",
                    quote(mat, q));
  }
  proto.material = (uint32_t)mi;
  double em[3] = {0.0, 0.0, 0.0};
  int have;
  if ((err = get_vec(c, s, "emission", 3, 0, em, &have))) return err;
  for (int i = 0; i < 3; i++) {
    if (!(em[i] >= 0.0)) {
      push_key(c, "emission");
      push_index(c, (size_t)i);
      return fail(c, IBPT_ESCENE, "must be >= 0");
    }
    proto.emission[i] = (float)em[i];
    if (proto.emission[i] > 0.0f) proto.emissive = 1;
  }
  if ((err = get_bool(c, s, "two_sided", &proto.two_sided))) return err;
  if (kind == 0) return parse_quad(c, s, &proto);
  if (kind == 1) return parse_sphere(c, s, &proto);
  return parse_mesh(c, s, &proto);
}

static int parse_shapes(ctx_t *c, const cJSON *shapes) {
  size_t n = 0;
  for (const cJSON *it = shapes->child; it != NULL; it = it->next) n++;
  if (n == 0) return fail(c, IBPT_ESCENE, "must contain at least one shape");
  if (n > IBPT_SCENE_MAX_SHAPES)
    return fail(c, IBPT_ETOOBIG,
                "%zu shapes exceed the cap of %u (IBPT_SCENE_MAX_SHAPES)", n,
                IBPT_SCENE_MAX_SHAPES);
  size_t i = 0;
  for (const cJSON *it = shapes->child; it != NULL; it = it->next, i++) {
    size_t mark = push_index(c, i);
    int err = parse_shape(c, it);
    if (err) return err;
    path_pop(c, mark);
  }
  return 0;
}

/* ---- Lights and environment ---- */

/* Reads obj[key] (required) as a colour or intensity: three finite
 * numbers >= 0. */
static int get_nonneg_vec(ctx_t *c, const cJSON *obj, const char *key, float out[3]) {
  double v[3];
  int have, err = get_vec(c, obj, key, 3, 1, v, &have);
  if (err) return err;
  for (int i = 0; i < 3; i++) {
    if (!(v[i] >= 0.0)) {
      size_t mark = push_key(c, key);
      push_index(c, (size_t)i);
      err = fail(c, IBPT_ESCENE, "must be >= 0");
      path_pop(c, mark);
      return err;
    }
    out[i] = (float)v[i];
  }
  return 0;
}

/* Reads obj[key] (required) as a direction, normalised in double. */
static int get_direction(ctx_t *c, const cJSON *obj, const char *key, float out[3]) {
  double v[3];
  int have, err = get_vec(c, obj, key, 3, 1, v, &have);
  if (err) return err;
  double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (!(l > 0.0) || !isfinite(l)) return fail_key(c, key, IBPT_ESCENE, "must be a nonzero vector");
  for (int i = 0; i < 3; i++) out[i] = (float)(v[i] / l);
  return 0;
}

/* An angle in degrees, optional with a default, within [lo, hi]. */
static int get_angle(ctx_t *c, const cJSON *obj, const char *key, double def, double lo,
                     double hi, double *out) {
  int have, err = get_number(c, obj, key, 0, out, &have);
  if (err) return err;
  if (!have) *out = def;
  if (!(*out >= lo && *out <= hi))
    return fail_key(c, key, IBPT_ESCENE, "must be in [%g, %g] degrees", lo, hi);
  return 0;
}

static int parse_light(ctx_t *c, const cJSON *l, ibpt_desc_light_t *out) {
  static const char *const point[] = {"type", "position", "intensity"};
  static const char *const spot[] = {"type", "position", "direction", "intensity",
                                     "outer_angle", "inner_angle"};
  static const char *const directional[] = {"type", "direction", "irradiance"};
  if (!cJSON_IsObject(l))
    return fail(c, IBPT_ESCENE, "must be an object (got %s)", type_name(l));
  const char *type;
  int err = get_string(c, l, "type", 1, &type);
  if (err) return err;
  memset(out, 0, sizeof(*out));
  double p[3];
  int have;
  if (strcmp(type, "point") == 0 || strcmp(type, "spot") == 0) {
    int is_spot = type[0] == 's';
    out->type = is_spot ? IBPT_LIGHT_SPOT : IBPT_LIGHT_POINT;
    if ((err = is_spot ? check_keys(c, l, spot, 6, "a spot light")
                       : check_keys(c, l, point, 3, "a point light")))
      return err;
    if ((err = get_vec(c, l, "position", 3, 1, p, &have))) return err;
    for (int i = 0; i < 3; i++) out->pos[i] = (float)p[i];
    if ((err = get_nonneg_vec(c, l, "intensity", out->emission))) return err;
    if (is_spot) {
      double outer, inner;
      if ((err = get_direction(c, l, "direction", out->dir))) return err;
      /* glTF's outerConeAngle and innerConeAngle, as half-angles. */
      if ((err = get_angle(c, l, "outer_angle", 45.0, 0.0, 90.0, &outer))) return err;
      if (!(outer > 0.0)) return fail_key(c, "outer_angle", IBPT_ESCENE, "must be > 0");
      if ((err = get_angle(c, l, "inner_angle", 0.0, 0.0, outer, &inner))) return err;
      if (!(inner < outer))
        return fail_key(c, "inner_angle", IBPT_ESCENE, "must be below outer_angle");
      ibpt_light_spot_cone(outer, inner, out);
    }
  } else if (strcmp(type, "directional") == 0) {
    out->type = IBPT_LIGHT_DIRECTIONAL;
    if ((err = check_keys(c, l, directional, 3, "a directional light"))) return err;
    if ((err = get_direction(c, l, "direction", out->dir))) return err;
    if ((err = get_nonneg_vec(c, l, "irradiance", out->emission))) return err;
  } else {
    char q[QUOTE_BUF];
    return fail_key(c, "type", IBPT_ESCENE,
                    "unknown light type \"%s\" (expected point, spot or directional)",
                    quote(type, q));
  }
  return 0;
}

static int parse_lights(ctx_t *c, const cJSON *lights) {
  size_t n = 0;
  for (const cJSON *it = lights->child; it != NULL; it = it->next) n++;
  if (n > IBPT_SCENE_MAX_LIGHTS)
    return fail(c, IBPT_ETOOBIG, "%zu lights exceed the cap of %u (IBPT_SCENE_MAX_LIGHTS)", n,
                IBPT_SCENE_MAX_LIGHTS);
  if (n == 0) return 0;
  c->desc->lights = calloc(n, sizeof(*c->desc->lights));
  if (!c->desc->lights) return fail(c, IBPT_ENOMEM, "out of memory");
  size_t i = 0;
  for (const cJSON *it = lights->child; it != NULL; it = it->next, i++) {
    size_t mark = push_index(c, i);
    int err = parse_light(c, it, &c->desc->lights[i]);
    if (err) return err;
    c->desc->num_lights = (uint32_t)i + 1;
    path_pop(c, mark);
  }
  return 0;
}

/* Reads an environment map file (EXR or Radiance HDR) relative to the
 * scene's folder. */
static int load_env_map(ctx_t *c, const char *file, ibpt_desc_env_t *env) {
  int err = check_mesh_path(c, file);
  if (err) return err;
  size_t n = strlen(c->base_dir) + strlen(file) + 2;
  char *full = malloc(n);
  if (!full) return fail(c, IBPT_ENOMEM, "out of memory");
  snprintf(full, n, "%s/%s", c->base_dir, file);
  int w = 0, h = 0;
  float *rgb = NULL;
  ibpt_diag_t d = {{0}};
  /* Radiance RGBE for a name ending in .hdr (any case), else OpenEXR. */
  size_t fl = strlen(file);
  int is_hdr = fl >= 4 && file[fl - 4] == '.' && (file[fl - 3] | 0x20) == 'h' &&
               (file[fl - 2] | 0x20) == 'd' && (file[fl - 1] | 0x20) == 'r';
  err = is_hdr ? ibpt_hdr_read_rgb_capped(full, IBPT_ENV_MAX_TEXELS, &w, &h, &rgb, &d)
               : ibpt_exr_read_rgb_capped(full, "", IBPT_ENV_MAX_TEXELS, &w, &h, &rgb, &d);
  free(full);
  char q[QUOTE_PATH_BUF];
  if (err)
    return fail_key(c, "file", err == IBPT_ETOOBIG || err == IBPT_ENOMEM ? err : IBPT_ESCENE,
                    "environment map \"%s\": %s", quote_n(file, q, QUOTE_PATH_MAX), d.msg);
  env->rgb = rgb;
  env->width = (uint32_t)w;
  env->height = (uint32_t)h;
  if ((uint32_t)w > IBPT_ENV_MAX_SIDE || (uint32_t)h > IBPT_ENV_MAX_SIDE)
    return fail_key(c, "file", IBPT_ETOOBIG, "environment map \"%s\": %dx%d exceeds %u per side",
                    quote_n(file, q, QUOTE_PATH_MAX), w, h, IBPT_ENV_MAX_SIDE);
  for (size_t i = 0; i < (size_t)w * (size_t)h * 3u; i++)
    if (!(rgb[i] >= 0.0f) || !isfinite(rgb[i]))
      return fail_key(c, "file", IBPT_ESCENE,
                      "environment map \"%s\": texel %zu is negative or not finite",
                      quote_n(file, q, QUOTE_PATH_MAX), i / 3);
  return 0;
}

static int parse_environment(ctx_t *c, const cJSON *e) {
  static const char *const constant[] = {"type", "radiance"};
  static const char *const map[] = {"type", "file", "rotation", "strength"};
  ibpt_desc_env_t *env = &c->desc->env;
  const char *type;
  int err = get_string(c, e, "type", 1, &type);
  if (err) return err;
  if (strcmp(type, "constant") == 0) {
    if ((err = check_keys(c, e, constant, 2, "a constant environment"))) return err;
    env->type = IBPT_ENV_CONSTANT;
    return get_nonneg_vec(c, e, "radiance", env->radiance);
  }
  if (strcmp(type, "map") != 0) {
    char q[QUOTE_BUF];
    return fail_key(c, "type", IBPT_ESCENE,
                    "unknown environment type \"%s\" (expected constant or map)", quote(type, q));
  }
  if ((err = check_keys(c, e, map, 4, "a map environment"))) return err;
  double rot = 0.0, strength = 1.0;
  int have;
  if ((err = get_number(c, e, "rotation", 0, &rot, &have))) return err;
  if (!(rot >= -360.0 && rot <= 360.0))
    return fail_key(c, "rotation", IBPT_ESCENE, "must be in [-360, 360] degrees");
  if ((err = get_number(c, e, "strength", 0, &strength, &have))) return err;
  if (!(strength >= 0.0)) return fail_key(c, "strength", IBPT_ESCENE, "must be >= 0");
  const char *file;
  if ((err = get_string(c, e, "file", 1, &file))) return err;
  env->type = IBPT_ENV_MAP;
  env->rotation_degrees = (float)rot;
  env->radiance[0] = env->radiance[1] = env->radiance[2] = (float)strength;
  return load_env_map(c, file, env);
}

/* Says whether an "import" list (any shape) asks for a glTF camera. */
static int imports_give_camera(const cJSON *imports) {
  for (const cJSON *it = cJSON_IsArray(imports) ? imports->child : NULL; it; it = it->next)
    if (member(it, "camera") != NULL) return 1;
  return 0;
}

/* Says whether `file` ends in .gltf or .glb (any case). */
static int is_gltf_name(const char *file) {
  size_t n = strlen(file);
  return (n > 5 && strcasecmp(file + n - 5, ".gltf") == 0) || (n > 4 && strcasecmp(file + n - 4, ".glb") == 0);
}

/* One entry of "import": {"file", "transform", "camera"}. */
static int parse_import(ctx_t *c, const cJSON *im, int *camera_taken) {
  static const char *const keys[] = {"file", "transform", "camera"};
  if (!cJSON_IsObject(im)) return fail(c, IBPT_ESCENE, "must be an object (got %s)", type_name(im));
  int err = check_keys(c, im, keys, 3, "an import");
  if (err) return err;
  const char *file;
  if ((err = get_string(c, im, "file", 1, &file))) return err;
  if ((err = check_mesh_path(c, file))) return err;
  if (!is_gltf_name(file)) return fail_key(c, "file", IBPT_ESCENE, "must be a glTF 2.0 file (.gltf or .glb)");
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  const cJSON *t;
  if ((err = get_object(c, im, "transform", 0, &t))) return err;
  if (t != NULL) {
    size_t mark = push_key(c, "transform");
    if ((err = parse_transform(c, t, &xf))) return err;
    path_pop(c, mark);
  }
  ibpt_gltf_opts_t o = {&xf, NULL, -1, 0, NULL, c->frame};
  const cJSON *cam = member(im, "camera");
  if (cam != NULL) {
    if (*camera_taken) return fail_key(c, "camera", IBPT_ESCENE, "only one import may give the camera");
    if (cJSON_IsString(cam) && cam->valuestring != NULL) {
      o.camera_name = cam->valuestring;
    } else if (cJSON_IsNumber(cam) && cam->valuedouble >= 0 && cam->valuedouble < 65536 &&
               cam->valuedouble == floor(cam->valuedouble)) {
      o.camera_index = (long)cam->valuedouble;
    } else {
      return fail_key(c, "camera", IBPT_ESCENE, "must be a camera's name or index (an integer >= 0)");
    }
    *camera_taken = 1;
  }
  char why[IBPT_WHY_MAX];
  int has_camera = 0;
  ibpt_desc_camera_t camera;
  if ((err = ibpt_gltf_load(c->base_dir, file, &o, c->desc, &camera, &has_camera, why)))
    return fail_key(c, "file", err, "%s", why);
  if (has_camera) c->desc->camera = camera;
  return 0;
}

static int parse_imports(ctx_t *c, const cJSON *imports) {
  if (!cJSON_IsArray(imports)) return fail(c, IBPT_ESCENE, "must be an array (got %s)", type_name(imports));
  /* Each import is a file of up to IBPT_MESH_FILE_MAX; a scene of more
   * than this many is a scene for a different pipeline. */
  size_t n = 0, i = 0;
  for (const cJSON *it = imports->child; it; it = it->next) n++;
  if (n == 0) return fail(c, IBPT_ESCENE, "must contain at least one import");
  if (n > IBPT_SCENE_MAX_SHAPES)
    return fail(c, IBPT_ETOOBIG, "%zu imports exceed the cap of %u (IBPT_SCENE_MAX_SHAPES)", n,
                IBPT_SCENE_MAX_SHAPES);
  int camera_taken = 0;
  for (const cJSON *it = imports->child; it; it = it->next, i++) {
    size_t mark = push_index(c, i);
    int err = parse_import(c, it, &camera_taken);
    if (err) return err;
    path_pop(c, mark);
  }
  if (c->desc->num_triangles == 0 && c->desc->num_spheres == 0)
    return fail(c, IBPT_ESCENE, "the scene has no shape (none in \"shapes\", none in the imports)");
  return 0;
}

static int parse_root(ctx_t *c, const cJSON *root) {
  static const char *const keys[] = {"format", "name",   "film",   "camera",      "render",
                                     "materials", "shapes", "lights", "environment", "import"};
  if (!cJSON_IsObject(root))
    return fail(c, IBPT_ESCENE, "must be an object (got %s)",
                type_name(root));
  /* "format" first, so that a document of another kind is named as such
   * rather than for its first unknown key. */
  const cJSON *format = member(root, "format");
  if (format == NULL) return fail_missing(c, "format");
  if (!cJSON_IsString(format) || format->valuestring == NULL)
    return fail_key(c, "format", IBPT_ESCENE,
                    "must be the string \"" SCENE_FORMAT "\" (got %s)",
                    type_name(format));
  if (strcmp(format->valuestring, SCENE_FORMAT) != 0) {
    char q[QUOTE_BUF];
    return fail_key(c, "format", IBPT_ESCENE,
                    "must be \"" SCENE_FORMAT "\" (got \"%s\")",
                    quote(format->valuestring, q));
  }
  int err = check_keys(c, root, keys, 10, "a scene");
  if (err) return err;

  const char *name;
  if ((err = get_string(c, root, "name", 0, &name))) return err;
  if (name != NULL) {
    size_t len = strlen(name);
    if (len >= IBPT_SCENE_MAX_NAME)
      return fail_key(c, "name", IBPT_ESCENE, "must be at most %u bytes",
                      IBPT_SCENE_MAX_NAME - 1);
    memcpy(c->desc->name, name, len + 1);
  }
  static const struct {
    const char *key;
    int required;
    int (*parse)(ctx_t *, const cJSON *);
  } sections[] = {{"film", 1, parse_film},
                  {"camera", 1, parse_camera},
                  {"render", 0, parse_render},
                  {"materials", 1, parse_materials},
                  {"environment", 0, parse_environment}};
  /* With "import", the glTF files may bring the camera, the materials and
   * all the shapes. */
  const cJSON *imports = member(root, "import");
  int camera_imported = imports_give_camera(imports);
  for (size_t k = 0; k < sizeof(sections) / sizeof(sections[0]); k++) {
    const cJSON *sec;
    int required = sections[k].required && !(imports != NULL && sections[k].parse == parse_materials) &&
                   !(camera_imported && sections[k].parse == parse_camera);
    if (camera_imported && sections[k].parse == parse_camera && member(root, "camera") != NULL)
      return fail_key(c, "camera", IBPT_ESCENE, "cannot be given when an import names its \"camera\"");
    if ((err = get_object(c, root, sections[k].key, required, &sec)))
      return err;
    if (sec == NULL) continue;
    size_t mark = push_key(c, sections[k].key);
    if ((err = sections[k].parse(c, sec))) return err;
    path_pop(c, mark);
  }
  const cJSON *shapes = member(root, "shapes");
  if (shapes == NULL && imports == NULL) return fail_missing(c, "shapes");
  size_t mark = push_key(c, "shapes");
  if (shapes != NULL && !cJSON_IsArray(shapes))
    return fail(c, IBPT_ESCENE, "must be an array (got %s)",
                type_name(shapes));
  if (shapes != NULL && (shapes->child != NULL || imports == NULL) && (err = parse_shapes(c, shapes))) return err;
  path_pop(c, mark);
  const cJSON *lights = member(root, "lights");
  if (lights != NULL) {
    mark = push_key(c, "lights");
    if (!cJSON_IsArray(lights))
      return fail(c, IBPT_ESCENE, "must be an array (got %s)", type_name(lights));
    if ((err = parse_lights(c, lights))) return err;
    path_pop(c, mark);
  }
  /* Last: the materials' name index covers the scene's own materials only,
   * and the imports append theirs. */
  if (imports != NULL) {
    mark = push_key(c, "import");
    if ((err = parse_imports(c, imports))) return err;
    path_pop(c, mark);
  }
  return 0;
}

/* ---- JSON errors ---- */

/*
 * Says whether the JSON text ends inside a string or with brackets still
 * open, to tell a truncated document from a malformed one.
 */
static int json_truncated(const char *s, size_t len) {
  size_t depth = 0;
  int in_string = 0, escape = 0;
  for (size_t i = 0; i < len; i++) {
    char ch = s[i];
    if (in_string) {
      if (escape) escape = 0;
      else if (ch == '\\') escape = 1;
      else if (ch == '"') in_string = 0;
    } else if (ch == '"') {
      in_string = 1;
    } else if (ch == '{' || ch == '[') {
      depth++;
    } else if ((ch == '}' || ch == ']') && depth > 0) {
      depth--;
    }
  }
  return in_string || depth > 0;
}

static int json_error(ibpt_diag_t *diag, const char *s, size_t len,
                      size_t off) {
  size_t line = 1, col = 1;
  if (off > len) off = len;
  for (size_t i = 0; i < off; i++) {
    if (s[i] == '\n') {
      line++;
      col = 1;
    } else {
      col++;
    }
  }
  size_t ws = 0;
  while (ws < len && (unsigned char)s[ws] <= 32) ws++;
  if (ws == len)
    ibpt_diag_set(diag, IBPT_EPARSE, "(root): invalid JSON: empty input");
  else
    ibpt_diag_set(diag, IBPT_EPARSE,
                  "(root): invalid JSON at byte %zu (line %zu, column %zu)%s",
                  off, line, col,
                  json_truncated(s, len)
                      ? ": unexpected end of input (truncated?)"
                      : "");
  return IBPT_EPARSE;
}

/* ---- Entry points ---- */

/*
 * Parses `len` bytes of scene JSON (no NUL needed) into `*desc`, which is
 * zeroed first. Mesh files resolve against `base_dir` (NULL refuses
 * meshes). Returns 0 with `*desc` owning its arrays (free it with
 * ibpt_scene_desc_free), or a negative code with `*desc` zeroed and a
 * "<json path>: <reason>" message in `diag` (which may be NULL).
 */
int ibpt_scene_parse(const char *json, size_t len, const char *base_dir,
                     ibpt_scene_desc_t *desc, ibpt_diag_t *diag) {
  return ibpt_scene_parse_frame(json, len, base_dir, NULL, desc, diag);
}

/* Checks a frame asked for (NULL is none); 0 or IBPT_EINVAL. */
static int frame_check(const ibpt_scene_frame_t *frame, ibpt_diag_t *diag) {
  if (frame != NULL && (frame->frame < -IBPT_FRAME_MAX || frame->frame > IBPT_FRAME_MAX ||
                        !(frame->fps > 0 && frame->fps <= IBPT_FPS_MAX)))
    return ibpt_diag_set(diag, IBPT_EINVAL, "(root): frame %ld at %g fps: frames lie in [-%d, %d], fps in (0, %g]",
                         (long)frame->frame, frame->fps, IBPT_FRAME_MAX, IBPT_FRAME_MAX, IBPT_FPS_MAX);
  return 0;
}

int ibpt_scene_parse_frame(const char *json, size_t len, const char *base_dir, const ibpt_scene_frame_t *frame,
                           ibpt_scene_desc_t *desc, ibpt_diag_t *diag) {
  if (diag != NULL) diag->msg[0] = '\0';
  if (frame_check(frame, diag)) {
    if (desc) memset(desc, 0, sizeof(*desc));
    return IBPT_EINVAL;
  }
  if (desc == NULL || (json == NULL && len > 0))
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "(root): no scene description or no JSON given");
  memset(desc, 0, sizeof(*desc));
  if (len > IBPT_SCENE_JSON_MAX)
    return ibpt_diag_set(diag, IBPT_ETOOBIG,
                         "(root): scene JSON is %zu bytes, above the cap of "
                         "%u bytes (IBPT_SCENE_JSON_MAX)",
                         len, IBPT_SCENE_JSON_MAX);
  const char *nul = len ? memchr(json, '\0', len) : NULL;
  if (nul != NULL)
    return ibpt_diag_set(diag, IBPT_EPARSE,
                         "(root): invalid JSON: NUL byte at byte %zu",
                         (size_t)(nul - json));
  /* cJSON gets its own NUL-terminated copy, so that no reading of it can
   * run past the caller's `len` bytes. */
  char *text = malloc(len + 1);
  if (text == NULL)
    return ibpt_diag_set(diag, IBPT_ENOMEM,
                         "(root): out of memory for %zu bytes of JSON", len);
  if (len) memcpy(text, json, len);
  text[len] = '\0';
  const char *end = NULL;
  cJSON *root = cJSON_ParseWithLengthOpts(text, len, &end, 0);
  int err = 0;
  if (root == NULL) {
    size_t off = end != NULL && end >= text ? (size_t)(end - text) : 0;
    err = json_error(diag, text, len, off);
  } else {
    size_t off = end != NULL && end >= text ? (size_t)(end - text) : len;
    while (off < len && (unsigned char)text[off] <= 32) off++;
    if (off < len) {
      ibpt_diag_set(diag, IBPT_EPARSE,
                    "(root): invalid JSON: unexpected data after the "
                    "top-level value at byte %zu",
                    off);
      err = IBPT_EPARSE;
    }
  }
  if (err == 0) {
    ctx_t c;
    memset(&c, 0, sizeof(c));
    c.diag = diag;
    c.base_dir = base_dir;
    c.desc = desc;
    c.frame = frame;
    desc->max_depth = DEFAULT_MAX_DEPTH;
    desc->rr_depth = DEFAULT_RR_DEPTH;
    err = parse_root(&c, root);
    free(c.by_name);
    for (uint32_t i = 0; i < c.num_tex_names; i++) free(c.tex_names[i]);
    free(c.tex_names);
    free(c.tex_formats);
  }
  cJSON_Delete(root);
  free(text);
  if (err) ibpt_scene_desc_free(desc);
  return err;
}

/* Film width of a glTF file rendered on its own; the height follows the
 * camera's aspect ratio (glTF's "aspectRatio", else 4:3). */
#define GLTF_FILM_WIDTH 1024u

/* A glTF file as a scene of its own: see ibpt_scene_load(). */
static int gltf_scene_load(const char *path, const ibpt_scene_frame_t *frame, ibpt_scene_desc_t *desc,
                           ibpt_diag_t *diag) {
  const char *slash = strrchr(path, '/');
  char dir[4096];
  if (slash == NULL) snprintf(dir, sizeof(dir), ".");
  else if ((size_t)snprintf(dir, sizeof(dir), "%.*s", slash == path ? 1 : (int)(slash - path), path) >= sizeof(dir))
    return ibpt_diag_set(diag, IBPT_ESCENE, "(root): path too long");
  desc->max_depth = DEFAULT_MAX_DEPTH;
  desc->rr_depth = DEFAULT_RR_DEPTH;
  ibpt_xform_t xf;
  ibpt_xform_identity(&xf);
  double aspect = 0;
  ibpt_gltf_opts_t o = {&xf, NULL, -1, 1, &aspect, frame};
  char why[IBPT_WHY_MAX];
  int has_camera = 0;
  int err = ibpt_gltf_load(dir, slash ? slash + 1 : path, &o, desc, &desc->camera, &has_camera, why);
  if (err) {
    ibpt_scene_desc_free(desc);
    return ibpt_diag_set(diag, err, "%s", why);
  }
  snprintf(desc->name, sizeof(desc->name), "%.200s", slash ? slash + 1 : path);
  desc->width = GLTF_FILM_WIDTH;
  desc->height = (uint32_t)lround(GLTF_FILM_WIDTH / (aspect > 0 ? aspect : 4.0 / 3.0));
  if (desc->height < 1) desc->height = 1;
  if (desc->height > IBPT_FILM_MAX) desc->height = IBPT_FILM_MAX;
  return 0;
}

/*
 * Reads the scene file at `path` (refused from its size alone when above
 * IBPT_SCENE_JSON_MAX) and parses it with mesh paths resolving against
 * its folder. Same contract as ibpt_scene_parse(); a file that cannot be
 * read gives IBPT_EIO and a message naming it.
 */
int ibpt_scene_load(const char *path, ibpt_scene_desc_t *desc,
                    ibpt_diag_t *diag) {
  return ibpt_scene_load_frame(path, NULL, desc, diag);
}

int ibpt_scene_load_frame(const char *path, const ibpt_scene_frame_t *frame, ibpt_scene_desc_t *desc,
                          ibpt_diag_t *diag) {
  if (diag != NULL) diag->msg[0] = '\0';
  if (desc == NULL || path == NULL)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "(root): no scene description or no path given");
  memset(desc, 0, sizeof(*desc));
  if (frame_check(frame, diag)) return IBPT_EINVAL;
  if (is_gltf_name(path)) return gltf_scene_load(path, frame, desc, diag);
  char *text = NULL;
  size_t len = 0;
  char why[IBPT_WHY_MAX];
  char q[QUOTE_PATH_BUF];
  int err = ibpt_file_read_capped(path, IBPT_SCENE_JSON_MAX, &text, &len,
                                  why);
  if (err)
    return ibpt_diag_set(diag, err, "(root): scene file \"%s\": %s%s",
                         quote_n(path, q, QUOTE_PATH_MAX), why,
                         err == IBPT_ETOOBIG ? " (IBPT_SCENE_JSON_MAX)" : "");
  size_t plen = strlen(path);
  char *dir = malloc(plen + 2);
  if (dir == NULL) {
    free(text);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "(root): out of memory");
  }
  const char *slash = strrchr(path, '/');
  if (slash == NULL) {
    memcpy(dir, ".", 2);
  } else if (slash == path) {
    memcpy(dir, "/", 2);
  } else {
    memcpy(dir, path, (size_t)(slash - path));
    dir[slash - path] = '\0';
  }
  err = ibpt_scene_parse_frame(text, len, dir, frame, desc, diag);
  free(dir);
  free(text);
  return err;
}
