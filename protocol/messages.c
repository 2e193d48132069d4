/*
 * The typed messages of the worker <-> coordinator protocol (see
 * ibpt/wire.h): each encoder builds a compact JSON header with cJSON and
 * wraps it in a frame; each decoder parses a frame's JSON header, checks
 * every required key's presence, JSON type and range, and names the first
 * bad key in the diagnostic ("ASSIGN: key \"width\": ..."). Unknown keys
 * are ignored, so that newer peers may add keys.
 *
 * Numbers that are 64 bits wide travel in one of two ways: ids (job,
 * assignment, worker) as decimal strings, since JSON numbers lose
 * precision past 2^53; counts and sizes (memory, rays, raw_size, time_ms)
 * as JSON numbers, which must then be integers in 0 .. 2^53.
 */
#include "ibpt/protocol.h"

#include <float.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "ibpt_types.h"

/* Film sides accepted in ASSIGN and RESULT, as the scene format allows. */
#define MSG_FILM_MAX 16384u
/* The largest integer a JSON number (an IEEE double) holds exactly. */
#define MSG_EXACT_MAX 9007199254740992.0
#define MSG_EXACT_MAX_U64 (1ull << 53)
/* Bytes of the decimal form of a u64 (18446744073709551615). */
#define MSG_U64_DIGITS 20
/* zstd levels. Results are compressed on the worker between a device's
 * batches and are noisy float sums that barely compress at any level, so
 * the fast level 3 is used. Scenes use level 3 as well: on a compiled
 * scene of 1.4 MB (shared/scenes/glasses.json) level 3 gave 31.3% of the
 * raw size at about 190 MB/s, level 6 29.3% at 77 MB/s and level 9 28.8%
 * at 43 MB/s; past level 3 compressing takes longer than the bytes it
 * saves take to cross a 1 Gbit/s link. */
#define MSG_ZSTD_RESULT_LEVEL 3
#define MSG_ZSTD_SCENE_LEVEL 3

static const char *msg_name(unsigned type) {
  static const char *const names[] = {"?",         "HELLO",  "WELCOME",   "SCENE_REQ",
                                      "SCENE",     "ASSIGN", "RESULT",    "HEARTBEAT",
                                      "CANCEL",    "DEVICE_FAILED", "BYE", "ERROR"};
  return type < sizeof(names) / sizeof(names[0]) ? names[type] : "?";
}

/* ---- Decoding ---- */

/* The state of one decode: the message name for diagnostics. */
typedef struct {
  const char *msg;
  ibpt_diag_t *diag;
} dec_t;

static int bad(const dec_t *d, const char *key, const char *why) {
  return ibpt_diag_set(d->diag, IBPT_EPARSE, "%s: key \"%s\": %s", d->msg, key, why);
}

static int is_json_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; }

/*
 * Parses the frame's JSON header into `*root` after checking that the
 * frame is of `type`; the root must be an object and nothing but white
 * space may follow it. The header is copied with a terminating NUL first,
 * so that cJSON, whatever its version, cannot read past the frame.
 */
static int dec_begin(dec_t *d, const ibpt_frame_t *f, unsigned type, cJSON **root,
                     ibpt_diag_t *diag) {
  d->msg = msg_name(type);
  d->diag = diag;
  *root = NULL;
  if (f->type != type)
    return ibpt_diag_set(diag, IBPT_EPARSE, "%s: the frame is of type %u (%s), not %s", d->msg,
                         (unsigned)f->type, msg_name(f->type), d->msg);
  if (f->header == NULL || f->header_len == 0)
    return ibpt_diag_set(diag, IBPT_EPARSE, "%s: the frame has no JSON header", d->msg);
  char *copy = malloc((size_t)f->header_len + 1);
  if (copy == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "%s: out of memory", d->msg);
  memcpy(copy, f->header, f->header_len);
  copy[f->header_len] = '\0';
  const char *end = NULL;
  cJSON *j = cJSON_ParseWithLengthOpts(copy, f->header_len, &end, 0);
  size_t off = end != NULL && end >= copy ? (size_t)(end - copy) : 0;
  if (j == NULL) {
    free(copy);
    return ibpt_diag_set(diag, IBPT_EPARSE, "%s: the header is not valid JSON (at byte %zu)",
                         d->msg, off);
  }
  while (off < f->header_len && is_json_space(copy[off])) off++;
  free(copy);
  if (off < f->header_len) {
    cJSON_Delete(j);
    return ibpt_diag_set(diag, IBPT_EPARSE, "%s: bytes follow the JSON header's object (at byte %zu)",
                         d->msg, off);
  }
  if (!cJSON_IsObject(j)) {
    cJSON_Delete(j);
    return ibpt_diag_set(diag, IBPT_EPARSE, "%s: the JSON header is not an object", d->msg);
  }
  *root = j;
  return 0;
}

/* Finds `key` in `obj`; a missing key is an error when `required`, else
 * `*item` is NULL and 0 is returned. `path` names the key in messages. */
static int dec_item(const dec_t *d, const cJSON *obj, const char *key, const char *path,
                    int required, const cJSON **item) {
  *item = cJSON_GetObjectItemCaseSensitive(obj, key);
  if (*item == NULL && required) return bad(d, path, "is missing");
  return 0;
}

/* An integer-valued number in lo..hi (hi <= 2^53). */
static int dec_int(const dec_t *d, const cJSON *obj, const char *key, const char *path,
                   double lo, double hi, double *out) {
  const cJSON *it;
  int rc = dec_item(d, obj, key, path, 1, &it);
  if (rc != 0) return rc;
  double v = cJSON_IsNumber(it) ? it->valuedouble : NAN;
  if (!(isfinite(v) && v == floor(v) && v >= lo && v <= hi)) {
    char why[96];
    snprintf(why, sizeof(why), "must be an integer in %.0f..%.0f", lo, hi);
    return bad(d, path, why);
  }
  *out = v;
  return 0;
}

static int dec_u32(const dec_t *d, const cJSON *obj, const char *key, const char *path,
                   uint32_t lo, uint32_t hi, uint32_t *out) {
  double v;
  int rc = dec_int(d, obj, key, path, lo, hi, &v);
  if (rc == 0) *out = (uint32_t)v;
  return rc;
}

static int dec_u53(const dec_t *d, const cJSON *obj, const char *key, const char *path,
                   uint64_t *out) {
  double v;
  int rc = dec_int(d, obj, key, path, 0, MSG_EXACT_MAX, &v);
  if (rc == 0) *out = (uint64_t)v;
  return rc;
}

/* A finite number >= 0 (and <= `hi`). */
static int dec_nonneg(const dec_t *d, const cJSON *obj, const char *key, const char *path,
                      double hi, double *out) {
  const cJSON *it;
  int rc = dec_item(d, obj, key, path, 1, &it);
  if (rc != 0) return rc;
  double v = cJSON_IsNumber(it) ? it->valuedouble : NAN;
  if (!(isfinite(v) && v >= 0 && v <= hi)) {
    char why[96];
    snprintf(why, sizeof(why), "must be a finite number in 0..%g", hi);
    return bad(d, path, why);
  }
  *out = v;
  return 0;
}

/* A string of at most `size` - 1 bytes, copied with its NUL. */
static int dec_str(const dec_t *d, const cJSON *obj, const char *key, const char *path,
                   char *out, size_t size) {
  const cJSON *it;
  int rc = dec_item(d, obj, key, path, 1, &it);
  if (rc != 0) return rc;
  if (!cJSON_IsString(it) || it->valuestring == NULL) return bad(d, path, "must be a string");
  size_t n = strlen(it->valuestring);
  if (n >= size) {
    char why[96];
    snprintf(why, sizeof(why), "is %zu bytes long, longer than the %zu allowed", n, size - 1);
    return bad(d, path, why);
  }
  memcpy(out, it->valuestring, n + 1);
  return 0;
}

/* Parses a decimal u64 of 1..20 digits with no sign; returns 0 or
 * IBPT_EPARSE. */
static int parse_u64(const char *s, uint64_t *out) {
  size_t n = strlen(s);
  if (n == 0 || n > MSG_U64_DIGITS) return IBPT_EPARSE;
  uint64_t v = 0;
  for (size_t i = 0; i < n; i++) {
    if (s[i] < '0' || s[i] > '9') return IBPT_EPARSE;
    unsigned digit = (unsigned)(s[i] - '0');
    if (v > (UINT64_MAX - digit) / 10) return IBPT_EPARSE;
    v = v * 10 + digit;
  }
  *out = v;
  return 0;
}

static int dec_id(const dec_t *d, const cJSON *obj, const char *key, const char *path,
                  int required, uint64_t *out) {
  const cJSON *it;
  int rc = dec_item(d, obj, key, path, required, &it);
  if (rc != 0 || it == NULL) return rc;
  if (!cJSON_IsString(it) || it->valuestring == NULL || parse_u64(it->valuestring, out) != 0)
    return bad(d, path, "must be a decimal string of an unsigned 64-bit number");
  return 0;
}

static int dec_hash_item(const dec_t *d, const cJSON *it, const char *path, char out[IBPT_SHA256_HEX_LEN]) {
  if (!cJSON_IsString(it) || !ibpt_sha256_hex_valid(it->valuestring))
    return bad(d, path, "must be 64 lowercase hex digits (a SHA-256)");
  memcpy(out, it->valuestring, IBPT_SHA256_HEX_LEN);
  return 0;
}

static int dec_hash(const dec_t *d, const cJSON *obj, const char *key, char out[IBPT_SHA256_HEX_LEN]) {
  const cJSON *it;
  int rc = dec_item(d, obj, key, key, 1, &it);
  if (rc != 0) return rc;
  return dec_hash_item(d, it, key, out);
}

static int dec_technique(const dec_t *d, const cJSON *obj, uint32_t *out) {
  const cJSON *it;
  int rc = dec_item(d, obj, "technique", "technique", 1, &it);
  if (rc != 0) return rc;
  ibpt_technique_t t; /* one pass: "pt" or "lt" */
  if (!cJSON_IsString(it) || ibpt_technique_parse(it->valuestring, &t) != 0 || t == IBPT_TECHNIQUE_IBPT)
    return bad(d, "technique", "must be \"pt\" or \"lt\"");
  *out = (uint32_t)t;
  return 0;
}

/* An array of at most IBPT_WIRE_MAX_DEVICES entries; `*arr` NULL when
 * absent and not required. */
static int dec_array(const dec_t *d, const cJSON *obj, const char *key, int required,
                     const cJSON **arr, uint32_t *count) {
  int rc = dec_item(d, obj, key, key, required, arr);
  *count = 0;
  if (rc != 0 || *arr == NULL) return rc;
  if (!cJSON_IsArray(*arr)) return bad(d, key, "must be an array");
  int n = cJSON_GetArraySize(*arr);
  if (n < 0 || n > IBPT_WIRE_MAX_DEVICES) {
    char why[96];
    snprintf(why, sizeof(why), "has %d entries, more than the %d allowed", n,
             IBPT_WIRE_MAX_DEVICES);
    return bad(d, key, why);
  }
  *count = (uint32_t)n;
  return 0;
}

/* Checks that array entry `path` is an object. */
static int dec_entry_obj(const dec_t *d, const cJSON *e, const char *path) {
  return cJSON_IsObject(e) ? 0 : bad(d, path, "must be an object");
}

/* ---- Encoding ---- */

/* Collects additions to a cJSON object; the first failure sticks. */
typedef struct {
  cJSON *root;
  int err;
} enc_t;

static cJSON *enc_begin(enc_t *e) {
  e->root = cJSON_CreateObject();
  e->err = e->root == NULL ? IBPT_ENOMEM : 0;
  return e->root;
}

static void enc_fail(enc_t *e, int err) {
  if (e->err == 0) e->err = err;
}

/* Numbers are printed here rather than by cJSON, whose printer accepts a
 * 15-digit form that is only approximately equal (2^53 would come out as
 * 9007199254740990): integers exactly, other numbers with the 17
 * significant digits that give back the same double. */
static void enc_raw(enc_t *e, cJSON *obj, const char *key, const char *text) {
  if (obj == NULL) return enc_fail(e, IBPT_ENOMEM);
  if (cJSON_AddRawToObject(obj, key, text) == NULL) enc_fail(e, IBPT_ENOMEM);
}

static void enc_num(enc_t *e, cJSON *obj, const char *key, double v) {
  if (!isfinite(v)) return enc_fail(e, IBPT_EINVAL);
  char s[40];
  snprintf(s, sizeof(s), "%.17g", v);
  enc_raw(e, obj, key, s);
}

static void enc_u53(enc_t *e, cJSON *obj, const char *key, uint64_t v) {
  if (v > MSG_EXACT_MAX_U64) return enc_fail(e, IBPT_EINVAL);
  char s[32];
  snprintf(s, sizeof(s), "%" PRIu64, v);
  enc_raw(e, obj, key, s);
}

/* Adds a string of at most `max` bytes (so that the peer's buffer fits it). */
static void enc_str(enc_t *e, cJSON *obj, const char *key, const char *s, size_t max) {
  if (obj == NULL) return enc_fail(e, IBPT_ENOMEM);
  if (s == NULL || strnlen(s, max + 1) > max) return enc_fail(e, IBPT_EINVAL);
  if (cJSON_AddStringToObject(obj, key, s) == NULL) enc_fail(e, IBPT_ENOMEM);
}

static void enc_id(enc_t *e, cJSON *obj, const char *key, uint64_t v) {
  char s[MSG_U64_DIGITS + 1];
  snprintf(s, sizeof(s), "%" PRIu64, v);
  enc_str(e, obj, key, s, MSG_U64_DIGITS);
}

static void enc_hash(enc_t *e, cJSON *obj, const char *key, const char *h) {
  if (h == NULL || !ibpt_sha256_hex_valid(h)) return enc_fail(e, IBPT_EINVAL);
  enc_str(e, obj, key, h, 64);
}

static void enc_technique(enc_t *e, cJSON *obj, uint32_t t) {
  if (t != IBPT_TECHNIQUE_PT && t != IBPT_TECHNIQUE_LT) return enc_fail(e, IBPT_EINVAL);
  enc_str(e, obj, "technique", ibpt_technique_name((int)t), 2);
}

static cJSON *enc_array(enc_t *e, cJSON *obj, const char *key, uint32_t n) {
  if (obj == NULL) {
    enc_fail(e, IBPT_ENOMEM);
    return NULL;
  }
  if (n > IBPT_WIRE_MAX_DEVICES) {
    enc_fail(e, IBPT_EINVAL);
    return NULL;
  }
  cJSON *a = cJSON_AddArrayToObject(obj, key);
  if (a == NULL) enc_fail(e, IBPT_ENOMEM);
  return a;
}

static cJSON *enc_entry(enc_t *e, cJSON *arr) {
  if (arr == NULL) return NULL;
  cJSON *o = cJSON_CreateObject();
  if (o == NULL || !cJSON_AddItemToArray(arr, o)) {
    cJSON_Delete(o);
    enc_fail(e, IBPT_ENOMEM);
    return NULL;
  }
  return o;
}

/* Prints the object compactly and frames it with `payload`; frees the
 * object whatever happens. */
static int enc_finish(enc_t *e, uint16_t type, const void *payload, size_t payload_len,
                      ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  int rc = e->err;
  char *json = NULL;
  if (rc == 0) {
    json = cJSON_PrintUnformatted(e->root);
    if (json == NULL) rc = IBPT_ENOMEM;
  }
  cJSON_Delete(e->root);
  e->root = NULL;
  if (rc == 0 && json != NULL) rc = ibpt_frame_encode(type, json, strlen(json), payload, payload_len, out);
  cJSON_free(json);
  return rc;
}

/* A valid uint32 film side. */
static int film_ok(uint32_t v) { return v >= 1 && v <= MSG_FILM_MAX; }

/* ---- tags ---- */

int ibpt_tag_ok(const char *s, size_t n) {
  if (n == 0 || n >= IBPT_WIRE_TAG_MAX) return 0;
  for (size_t i = 0; i < n; i++) {
    char c = s[i];
    int alnum = (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9');
    if (!alnum && (i == 0 || (c != '_' && c != '.' && c != '-'))) return 0;
  }
  return 1;
}

int ibpt_tags_parse(const char *list, size_t len, char tags[][IBPT_WIRE_TAG_MAX], uint32_t *n, ibpt_diag_t *diag) {
  uint32_t count = 0;
  size_t i = 0;
  *n = 0;
  if (len == 0) return ibpt_diag_set(diag, IBPT_EINVAL, "empty tag list");
  while (i <= len) {
    size_t j = i;
    while (j < len && list[j] != ',') j++;
    if (!ibpt_tag_ok(list + i, j - i))
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "tag \"%.*s\": must be 1 to 31 of a-z 0-9 _ . - starting with a letter or digit",
                           (int)(j - i > 40 ? 40 : j - i), list + i);
    if (count == IBPT_WIRE_MAX_TAGS)
      return ibpt_diag_set(diag, IBPT_EINVAL, "more than %d tags", IBPT_WIRE_MAX_TAGS);
    memcpy(tags[count], list + i, j - i);
    tags[count][j - i] = '\0';
    for (uint32_t k = 0; k < count; k++)
      if (!strcmp(tags[k], tags[count]))
        return ibpt_diag_set(diag, IBPT_EINVAL, "tag \"%s\" given twice", tags[count]);
    count++;
    i = j + 1;
  }
  *n = count;
  return 0;
}

/* ---- HELLO ---- */

/*
 * Encodes a HELLO (name, token, protocol, devices[], scenes[], tags[] and
 * pt_boost_max and pt_map when > 1) into a
 * malloc'ed frame at `*out` that the caller frees. Returns 0, IBPT_ENOMEM,
 * or IBPT_EINVAL for a value the decoder would refuse (a string too long
 * for its buffer, an unknown device type, a bad scene hash, more than 64
 * devices or scenes).
 */
int ibpt_msg_hello_encode(const ibpt_msg_hello_t *m, ibpt_buf_t *out) {
  enc_t e;
  cJSON *root = enc_begin(&e);
  enc_str(&e, root, "name", m->name, IBPT_WIRE_NAME_MAX - 1);
  enc_str(&e, root, "token", m->token, IBPT_WIRE_TOKEN_MAX - 1);
  enc_u53(&e, root, "protocol", m->protocol);
  cJSON *devs = enc_array(&e, root, "devices", m->num_devices);
  for (uint32_t i = 0; devs != NULL && i < m->num_devices; i++) {
    const ibpt_wire_device_t *dv = &m->devices[i];
    cJSON *o = enc_entry(&e, devs);
    if (strcmp(dv->type, "gpu") != 0 && strcmp(dv->type, "cpu") != 0 &&
        strcmp(dv->type, "other") != 0)
      enc_fail(&e, IBPT_EINVAL);
    enc_u53(&e, o, "index", dv->index);
    enc_str(&e, o, "name", dv->name, IBPT_WIRE_NAME_MAX - 1);
    enc_str(&e, o, "vendor", dv->vendor, IBPT_WIRE_NAME_MAX - 1);
    enc_str(&e, o, "type", dv->type, sizeof(dv->type) - 1);
    enc_u53(&e, o, "compute_units", dv->compute_units);
    enc_u53(&e, o, "memory", dv->memory);
  }
  cJSON *scenes = enc_array(&e, root, "scenes", m->num_scenes);
  for (uint32_t i = 0; scenes != NULL && i < m->num_scenes; i++) {
    const char *h = m->scenes[i];
    if (!ibpt_sha256_hex_valid(h)) {
      enc_fail(&e, IBPT_EINVAL);
      break;
    }
    cJSON *s = cJSON_CreateString(h);
    if (s == NULL || !cJSON_AddItemToArray(scenes, s)) {
      cJSON_Delete(s);
      enc_fail(&e, IBPT_ENOMEM);
    }
  }
  if (m->num_tags > IBPT_WIRE_MAX_TAGS || m->pt_boost_max > IBPT_WIRE_PT_BOOST_MAX) enc_fail(&e, IBPT_EINVAL);
  if (m->pt_boost_max > 1) enc_u53(&e, root, "pt_boost_max", m->pt_boost_max);
  if (m->pt_map > IBPT_WIRE_PT_MAP_RULE_MAX) enc_fail(&e, IBPT_EINVAL);
  if (m->pt_map > 1) enc_u53(&e, root, "pt_map", m->pt_map);
  if (m->mis > IBPT_WIRE_MIS_RULE_MAX) enc_fail(&e, IBPT_EINVAL);
  if (m->mis > 1) enc_u53(&e, root, "mis", m->mis);
  cJSON *tags = m->num_tags && !e.err ? enc_array(&e, root, "tags", m->num_tags) : NULL;
  for (uint32_t i = 0; tags != NULL && i < m->num_tags; i++) {
    if (!ibpt_tag_ok(m->tags[i], strnlen(m->tags[i], IBPT_WIRE_TAG_MAX))) {
      enc_fail(&e, IBPT_EINVAL);
      break;
    }
    cJSON *s = cJSON_CreateString(m->tags[i]);
    if (s == NULL || !cJSON_AddItemToArray(tags, s)) {
      cJSON_Delete(s);
      enc_fail(&e, IBPT_ENOMEM);
    }
  }
  return enc_finish(&e, IBPT_MSG_HELLO, NULL, 0, out);
}

/*
 * Decodes a HELLO frame's header into `*m` (partly written on failure).
 * Every key is required; devices[] and scenes[] hold at most 64 entries.
 * `protocol` is returned as sent: comparing it is the caller's business.
 */
int ibpt_msg_hello_decode(const ibpt_frame_t *f, ibpt_msg_hello_t *m, ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_HELLO, &root, diag);
  if (rc != 0) return rc;
  memset(m, 0, sizeof(*m));
  const cJSON *devs, *scenes;
  uint32_t nd = 0, ns = 0;
  if ((rc = dec_str(&d, root, "name", "name", m->name, sizeof(m->name))) != 0 ||
      (rc = dec_str(&d, root, "token", "token", m->token, sizeof(m->token))) != 0 ||
      (rc = dec_u32(&d, root, "protocol", "protocol", 0, UINT32_MAX, &m->protocol)) != 0 ||
      (rc = dec_array(&d, root, "devices", 1, &devs, &nd)) != 0 ||
      (rc = dec_array(&d, root, "scenes", 1, &scenes, &ns)) != 0)
    goto done;
  for (uint32_t i = 0; i < nd; i++) {
    const cJSON *o = cJSON_GetArrayItem(devs, (int)i);
    ibpt_wire_device_t *dv = &m->devices[i];
    char p[6][48];
    snprintf(p[0], sizeof(p[0]), "devices[%u]", (unsigned)i);
    snprintf(p[1], sizeof(p[1]), "devices[%u].index", (unsigned)i);
    snprintf(p[2], sizeof(p[2]), "devices[%u].name", (unsigned)i);
    snprintf(p[3], sizeof(p[3]), "devices[%u].vendor", (unsigned)i);
    snprintf(p[4], sizeof(p[4]), "devices[%u].type", (unsigned)i);
    snprintf(p[5], sizeof(p[5]), "devices[%u].compute_units", (unsigned)i);
    char pm[48];
    snprintf(pm, sizeof(pm), "devices[%u].memory", (unsigned)i);
    if ((rc = dec_entry_obj(&d, o, p[0])) != 0 ||
        (rc = dec_u32(&d, o, "index", p[1], 0, UINT32_MAX, &dv->index)) != 0 ||
        (rc = dec_str(&d, o, "name", p[2], dv->name, sizeof(dv->name))) != 0 ||
        (rc = dec_str(&d, o, "vendor", p[3], dv->vendor, sizeof(dv->vendor))) != 0 ||
        (rc = dec_str(&d, o, "type", p[4], dv->type, sizeof(dv->type))) != 0)
      goto done;
    if (strcmp(dv->type, "gpu") != 0 && strcmp(dv->type, "cpu") != 0 &&
        strcmp(dv->type, "other") != 0) {
      rc = bad(&d, p[4], "must be \"gpu\", \"cpu\" or \"other\"");
      goto done;
    }
    if ((rc = dec_u32(&d, o, "compute_units", p[5], 0, UINT32_MAX, &dv->compute_units)) != 0 ||
        (rc = dec_u53(&d, o, "memory", pm, &dv->memory)) != 0)
      goto done;
  }
  m->num_devices = nd;
  for (uint32_t i = 0; i < ns; i++) {
    char p[32];
    snprintf(p, sizeof(p), "scenes[%u]", (unsigned)i);
    if ((rc = dec_hash_item(&d, cJSON_GetArrayItem(scenes, (int)i), p, m->scenes[i])) != 0)
      goto done;
  }
  m->num_scenes = ns;
  /* Optional (older workers send none), but strict when present. */
  const cJSON *tags = NULL;
  uint32_t nt = 0;
  if ((rc = dec_array(&d, root, "tags", 0, &tags, &nt)) != 0) goto done;
  if (nt > IBPT_WIRE_MAX_TAGS) {
    rc = bad(&d, "tags", "has more entries than the 16 allowed");
    goto done;
  }
  for (uint32_t i = 0; i < nt; i++) {
    const cJSON *it = cJSON_GetArrayItem(tags, (int)i);
    char p[32];
    snprintf(p, sizeof(p), "tags[%u]", (unsigned)i);
    if (!cJSON_IsString(it) || it->valuestring == NULL ||
        !ibpt_tag_ok(it->valuestring, strlen(it->valuestring))) {
      rc = bad(&d, p, "must be a tag: 1 to 31 of a-z 0-9 _ . - starting with a letter or digit");
      goto done;
    }
    for (uint32_t k = 0; k < i; k++)
      if (!strcmp(m->tags[k], it->valuestring)) {
        rc = bad(&d, p, "repeats an earlier tag");
        goto done;
      }
    memcpy(m->tags[i], it->valuestring, strlen(it->valuestring) + 1);
  }
  m->num_tags = nt;
  m->pt_boost_max = 1;
  if (cJSON_GetObjectItemCaseSensitive(root, "pt_boost_max") != NULL)
    rc = dec_u32(&d, root, "pt_boost_max", "pt_boost_max", 1, IBPT_WIRE_PT_BOOST_MAX, &m->pt_boost_max);
  m->pt_map = 1;
  if (rc == 0 && cJSON_GetObjectItemCaseSensitive(root, "pt_map") != NULL)
    rc = dec_u32(&d, root, "pt_map", "pt_map", 1, IBPT_WIRE_PT_MAP_RULE_MAX, &m->pt_map);
  m->mis = 1;
  if (rc == 0 && cJSON_GetObjectItemCaseSensitive(root, "mis") != NULL)
    rc = dec_u32(&d, root, "mis", "mis", 1, IBPT_WIRE_MIS_RULE_MAX, &m->mis);
done:
  cJSON_Delete(root);
  return rc;
}

/* ---- WELCOME ---- */

/*
 * Encodes a WELCOME with `worker_id` (a decimal u64 string, at most 31
 * bytes) and the heartbeat period into a malloc'ed frame at `*out` that
 * the caller frees. Returns 0, IBPT_EINVAL or IBPT_ENOMEM.
 */
int ibpt_msg_welcome_encode(const char *worker_id, uint32_t heartbeat_ms, ibpt_buf_t *out) {
  uint64_t id;
  enc_t e;
  cJSON *root = enc_begin(&e);
  if (worker_id == NULL || parse_u64(worker_id, &id) != 0) enc_fail(&e, IBPT_EINVAL);
  enc_str(&e, root, "worker_id", worker_id, 31);
  enc_u53(&e, root, "heartbeat_ms", heartbeat_ms);
  return enc_finish(&e, IBPT_MSG_WELCOME, NULL, 0, out);
}

/*
 * Decodes a WELCOME frame: `worker_id` receives the id string (a decimal
 * u64, NUL-terminated), `*heartbeat_ms` the period. Returns 0 or
 * IBPT_EPARSE with `diag` naming the key.
 */
int ibpt_msg_welcome_decode(const ibpt_frame_t *f, char worker_id[32], uint32_t *heartbeat_ms,
                            ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_WELCOME, &root, diag);
  if (rc != 0) return rc;
  uint64_t id;
  if ((rc = dec_id(&d, root, "worker_id", "worker_id", 1, &id)) == 0 &&
      (rc = dec_str(&d, root, "worker_id", "worker_id", worker_id, 32)) == 0)
    rc = dec_u32(&d, root, "heartbeat_ms", "heartbeat_ms", 0, UINT32_MAX, heartbeat_ms);
  cJSON_Delete(root);
  return rc;
}

/* ---- SCENE_REQ and SCENE ---- */

/*
 * Encodes a SCENE_REQ for the scene hash `scene` (64 lowercase hex
 * digits) into a malloc'ed frame at `*out` that the caller frees.
 * Returns 0, IBPT_EINVAL or IBPT_ENOMEM.
 */
int ibpt_msg_scene_req_encode(const char scene[IBPT_SHA256_HEX_LEN], ibpt_buf_t *out) {
  enc_t e;
  cJSON *root = enc_begin(&e);
  enc_hash(&e, root, "scene", scene);
  return enc_finish(&e, IBPT_MSG_SCENE_REQ, NULL, 0, out);
}

/*
 * Decodes a SCENE_REQ frame's scene hash into `scene` (NUL-terminated).
 * Returns 0 or IBPT_EPARSE.
 */
int ibpt_msg_scene_req_decode(const ibpt_frame_t *f, char scene[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_SCENE_REQ, &root, diag);
  if (rc != 0) return rc;
  rc = dec_hash(&d, root, "scene", scene);
  cJSON_Delete(root);
  return rc;
}

/*
 * Encodes a SCENE: compresses the `len` bytes of the compiled blob at
 * `blob` (zstd level 3) as the payload and records `len` as raw_size.
 * The hash is not recomputed: the caller passes the blob's SHA-256.
 * `*out` receives a malloc'ed frame the caller frees. Returns 0,
 * IBPT_EINVAL or IBPT_ENOMEM.
 */
int ibpt_msg_scene_encode(const char scene[IBPT_SHA256_HEX_LEN], const void *blob, size_t len, ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  if ((uint64_t)len > MSG_EXACT_MAX_U64 || (blob == NULL && len != 0)) return IBPT_EINVAL;
  enc_t e;
  cJSON *root = enc_begin(&e);
  enc_hash(&e, root, "scene", scene);
  enc_u53(&e, root, "raw_size", len);
  if (e.err != 0) return enc_finish(&e, IBPT_MSG_SCENE, NULL, 0, out);
  ibpt_buf_t z;
  int rc = ibpt_zstd_compress(blob, len, MSG_ZSTD_SCENE_LEVEL, &z);
  if (rc != 0) {
    enc_fail(&e, rc);
    return enc_finish(&e, IBPT_MSG_SCENE, NULL, 0, out);
  }
  rc = enc_finish(&e, IBPT_MSG_SCENE, z.base, z.len, out);
  free(z.base);
  return rc;
}

/*
 * Decodes a SCENE frame's header: the hash into `scene`, the blob's size
 * into `*raw_size`. The payload is left to the caller, who passes it to
 * ibpt_zstd_decompress() with raw_size and limits.max_scene_raw and
 * checks the blob's SHA-256 against `scene`. Returns 0 or IBPT_EPARSE.
 */
int ibpt_msg_scene_decode(const ibpt_frame_t *f, char scene[IBPT_SHA256_HEX_LEN], uint64_t *raw_size,
                          ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_SCENE, &root, diag);
  if (rc != 0) return rc;
  if ((rc = dec_hash(&d, root, "scene", scene)) == 0)
    rc = dec_u53(&d, root, "raw_size", "raw_size", raw_size);
  cJSON_Delete(root);
  return rc;
}

/* ---- ASSIGN ---- */

/*
 * Encodes an ASSIGN into a malloc'ed frame at `*out` that the caller
 * frees. Returns 0, IBPT_ENOMEM, or IBPT_EINVAL for a value the decoder
 * would refuse (see ibpt_msg_assign_decode).
 */
int ibpt_msg_assign_encode(const ibpt_msg_assign_t *m, ibpt_buf_t *out) {
  enc_t e;
  cJSON *root = enc_begin(&e);
  if (!film_ok(m->width) || !film_ok(m->height) || m->max_depth < 1 || m->sample_count < 1 ||
      !(m->n_pt >= 0) || !(m->n_lt >= 0))
    enc_fail(&e, IBPT_EINVAL);
  enc_id(&e, root, "assignment", m->assignment);
  enc_id(&e, root, "job", m->job);
  enc_u53(&e, root, "device", m->device);
  enc_technique(&e, root, m->technique);
  enc_hash(&e, root, "scene", m->scene);
  enc_u53(&e, root, "sample_begin", m->sample_begin);
  enc_u53(&e, root, "sample_count", m->sample_count);
  enc_u53(&e, root, "seed", m->seed);
  enc_u53(&e, root, "width", m->width);
  enc_u53(&e, root, "height", m->height);
  enc_u53(&e, root, "max_depth", m->max_depth);
  enc_u53(&e, root, "rr_depth", m->rr_depth);
  enc_num(&e, root, "n_pt", m->n_pt);
  enc_num(&e, root, "n_lt", m->n_lt);
  if (m->pt_boost > IBPT_WIRE_PT_BOOST_MAX) enc_fail(&e, IBPT_EINVAL);
  if (m->pt_boost > 1) enc_u53(&e, root, "pt_boost", m->pt_boost);
  return enc_finish(&e, IBPT_MSG_ASSIGN, NULL, 0, out);
}

/*
 * Decodes an ASSIGN frame into `*m` (partly written on failure). All keys
 * but pt_boost are required: ids as decimal strings, technique "pt" or
 * "lt", the scene hash, width and height in 1..16384, max_depth and
 * sample_count >= 1, the other integers any uint32, and n_pt, n_lt finite
 * floats >= 0; pt_boost, when present, in 1..IBPT_WIRE_PT_BOOST_MAX (1
 * when absent). Returns 0 or IBPT_EPARSE.
 */
int ibpt_msg_assign_decode(const ibpt_frame_t *f, ibpt_msg_assign_t *m, ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_ASSIGN, &root, diag);
  if (rc != 0) return rc;
  memset(m, 0, sizeof(*m));
  double n_pt = 0, n_lt = 0;
  if ((rc = dec_id(&d, root, "assignment", "assignment", 1, &m->assignment)) == 0 &&
      (rc = dec_id(&d, root, "job", "job", 1, &m->job)) == 0 &&
      (rc = dec_u32(&d, root, "device", "device", 0, UINT32_MAX, &m->device)) == 0 &&
      (rc = dec_technique(&d, root, &m->technique)) == 0 &&
      (rc = dec_hash(&d, root, "scene", m->scene)) == 0 &&
      (rc = dec_u32(&d, root, "sample_begin", "sample_begin", 0, UINT32_MAX,
                    &m->sample_begin)) == 0 &&
      (rc = dec_u32(&d, root, "sample_count", "sample_count", 1, UINT32_MAX,
                    &m->sample_count)) == 0 &&
      (rc = dec_u32(&d, root, "seed", "seed", 0, UINT32_MAX, &m->seed)) == 0 &&
      (rc = dec_u32(&d, root, "width", "width", 1, MSG_FILM_MAX, &m->width)) == 0 &&
      (rc = dec_u32(&d, root, "height", "height", 1, MSG_FILM_MAX, &m->height)) == 0 &&
      (rc = dec_u32(&d, root, "max_depth", "max_depth", 1, UINT32_MAX, &m->max_depth)) == 0 &&
      (rc = dec_u32(&d, root, "rr_depth", "rr_depth", 0, UINT32_MAX, &m->rr_depth)) == 0 &&
      (rc = dec_nonneg(&d, root, "n_pt", "n_pt", FLT_MAX, &n_pt)) == 0 &&
      (rc = dec_nonneg(&d, root, "n_lt", "n_lt", FLT_MAX, &n_lt)) == 0) {
    m->n_pt = (float)n_pt;
    m->n_lt = (float)n_lt;
    m->pt_boost = 1;
    if (cJSON_GetObjectItemCaseSensitive(root, "pt_boost") != NULL)
      rc = dec_u32(&d, root, "pt_boost", "pt_boost", 1, IBPT_WIRE_PT_BOOST_MAX, &m->pt_boost);
  }
  cJSON_Delete(root);
  return rc;
}

/* ---- RESULT ---- */

/*
 * Fills `*m` with the RESULT header answering assignment `*a`: its ids,
 * device, technique, sample range and film copied, `rays` and `seconds`
 * as the caller measured them, raw_size and shuffle 0 (the encoder writes
 * both). Keeps no pointer.
 */
void ibpt_msg_result_init(ibpt_msg_result_t *m, const ibpt_msg_assign_t *a, uint64_t rays,
                          double seconds) {
  memset(m, 0, sizeof(*m));
  m->assignment = a->assignment;
  m->job = a->job;
  m->device = a->device;
  m->technique = a->technique;
  m->sample_begin = a->sample_begin;
  m->sample_count = a->sample_count;
  m->width = a->width;
  m->height = a->height;
  m->rays = rays;
  m->seconds = seconds;
}

/*
 * Encodes the RESULT answering `*a` (ibpt_msg_result_init, then
 * ibpt_msg_result_encode with the width*height*3 floats at `rgb`).
 * `*out` receives a malloc'ed frame the caller frees. Returns what
 * ibpt_msg_result_encode returns.
 */
int ibpt_msg_result_encode_for(const ibpt_msg_assign_t *a, const float *rgb, uint64_t rays,
                               double seconds, ibpt_buf_t *out) {
  ibpt_msg_result_t m;
  ibpt_msg_result_init(&m, a, rays, seconds);
  return ibpt_msg_result_encode(&m, rgb, out);
}

/*
 * Encodes a RESULT: the header from `*m` (its raw_size is ignored and
 * written as width*height*12) and, as payload, the width*height*3 floats
 * at `rgb` compressed with zstd level 3. `*out` receives a malloc'ed
 * frame the caller frees. Returns 0, IBPT_EINVAL (width or height outside
 * 1..16384, sample_count 0, an unknown technique, seconds negative or not
 * finite, rays past 2^53) or IBPT_ENOMEM.
 */
int ibpt_msg_result_encode(const ibpt_msg_result_t *m, const float *rgb, ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  if (!film_ok(m->width) || !film_ok(m->height) || m->sample_count < 1 || rgb == NULL ||
      !(m->seconds >= 0))
    return IBPT_EINVAL;
  uint64_t raw = (uint64_t)m->width * m->height * 12u;
  if (raw > SIZE_MAX) return IBPT_EINVAL;
  enc_t e;
  cJSON *root = enc_begin(&e);
  enc_id(&e, root, "assignment", m->assignment);
  enc_id(&e, root, "job", m->job);
  enc_u53(&e, root, "device", m->device);
  enc_technique(&e, root, m->technique);
  enc_u53(&e, root, "sample_begin", m->sample_begin);
  enc_u53(&e, root, "sample_count", m->sample_count);
  enc_u53(&e, root, "width", m->width);
  enc_u53(&e, root, "height", m->height);
  enc_u53(&e, root, "rays", m->rays);
  enc_num(&e, root, "seconds", m->seconds);
  enc_u53(&e, root, "raw_size", raw);
  enc_u53(&e, root, "shuffle", 4);
  if (e.err != 0) return enc_finish(&e, IBPT_MSG_RESULT, NULL, 0, out);
  /* Byte planes: the exponent bytes of neighbouring floats sit together,
   * where zstd finds their repetition. */
  size_t nf = (size_t)raw / 4;
  unsigned char *planes = malloc((size_t)raw);
  if (!planes) {
    enc_fail(&e, IBPT_ENOMEM);
    return enc_finish(&e, IBPT_MSG_RESULT, NULL, 0, out);
  }
  const unsigned char *src = (const unsigned char *)rgb;
  for (size_t i = 0; i < nf; i++)
    for (int b = 0; b < 4; b++) planes[(size_t)b * nf + i] = src[4 * i + (size_t)b];
  ibpt_buf_t z;
  int rc = ibpt_zstd_compress(planes, (size_t)raw, MSG_ZSTD_RESULT_LEVEL, &z);
  free(planes);
  if (rc != 0) {
    enc_fail(&e, rc);
    return enc_finish(&e, IBPT_MSG_RESULT, NULL, 0, out);
  }
  rc = enc_finish(&e, IBPT_MSG_RESULT, z.base, z.len, out);
  free(z.base);
  return rc;
}

/*
 * Decodes a RESULT frame's header into `*m` (partly written on failure):
 * all keys required, width and height in 1..16384, sample_count >= 1,
 * seconds finite and >= 0, raw_size == width*height*12. The payload is
 * left to the caller (ibpt_zstd_decompress with raw_size and
 * limits.max_result_raw). Returns 0 or IBPT_EPARSE.
 */
int ibpt_msg_result_decode(const ibpt_frame_t *f, ibpt_msg_result_t *m, ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_RESULT, &root, diag);
  if (rc != 0) return rc;
  memset(m, 0, sizeof(*m));
  if ((rc = dec_id(&d, root, "assignment", "assignment", 1, &m->assignment)) == 0 &&
      (rc = dec_id(&d, root, "job", "job", 1, &m->job)) == 0 &&
      (rc = dec_u32(&d, root, "device", "device", 0, UINT32_MAX, &m->device)) == 0 &&
      (rc = dec_technique(&d, root, &m->technique)) == 0 &&
      (rc = dec_u32(&d, root, "sample_begin", "sample_begin", 0, UINT32_MAX,
                    &m->sample_begin)) == 0 &&
      (rc = dec_u32(&d, root, "sample_count", "sample_count", 1, UINT32_MAX,
                    &m->sample_count)) == 0 &&
      (rc = dec_u32(&d, root, "width", "width", 1, MSG_FILM_MAX, &m->width)) == 0 &&
      (rc = dec_u32(&d, root, "height", "height", 1, MSG_FILM_MAX, &m->height)) == 0 &&
      (rc = dec_u53(&d, root, "rays", "rays", &m->rays)) == 0 &&
      (rc = dec_nonneg(&d, root, "seconds", "seconds", DBL_MAX, &m->seconds)) == 0 &&
      (rc = dec_u53(&d, root, "raw_size", "raw_size", &m->raw_size)) == 0) {
    uint64_t want = (uint64_t)m->width * m->height * 12u;
    if (m->raw_size != want) {
      char why[128];
      snprintf(why, sizeof(why), "is %" PRIu64 " but width*height*12 is %" PRIu64, m->raw_size,
               want);
      rc = bad(&d, "raw_size", why);
    }
  }
  if (rc == 0 && cJSON_GetObjectItemCaseSensitive(root, "shuffle") != NULL) {
    uint64_t sh = 0;
    rc = dec_u53(&d, root, "shuffle", "shuffle", &sh);
    if (rc == 0 && sh != 0 && sh != 4) rc = bad(&d, "shuffle", "must be 0 or 4");
    m->shuffle = (uint32_t)sh;
  }
  cJSON_Delete(root);
  return rc;
}

int ibpt_msg_result_image(const ibpt_frame_t *f, const ibpt_msg_result_t *m, size_t cap, float **rgb,
                          ibpt_diag_t *diag) {
  *rgb = NULL;
  void *raw = NULL;
  int rc = ibpt_zstd_decompress(f->payload, (size_t)f->payload_len, (size_t)m->raw_size, cap, &raw, diag);
  if (rc != 0) return rc;
  if (m->shuffle == 4) {
    size_t nf = (size_t)m->raw_size / 4;
    unsigned char *out = malloc((size_t)m->raw_size ? (size_t)m->raw_size : 1);
    if (!out) {
      free(raw);
      return IBPT_ENOMEM;
    }
    const unsigned char *planes = raw;
    for (size_t i = 0; i < nf; i++)
      for (int b = 0; b < 4; b++) out[4 * i + (size_t)b] = planes[(size_t)b * nf + i];
    free(raw);
    raw = out;
  }
  *rgb = raw;
  return 0;
}

/* ---- HEARTBEAT ---- */

/*
 * Encodes a HEARTBEAT into a malloc'ed frame at `*out` that the caller
 * frees; devices[] is written only when num_devices > 0 (the coordinator
 * sends none). Returns 0, IBPT_EINVAL (more than 64 devices, an unknown
 * state, a rate negative or not finite, time_ms past 2^53) or IBPT_ENOMEM.
 */
int ibpt_msg_heartbeat_encode(const ibpt_msg_heartbeat_t *m, ibpt_buf_t *out) {
  enc_t e;
  cJSON *root = enc_begin(&e);
  enc_u53(&e, root, "time_ms", m->time_ms);
  if (m->num_devices > 0) {
    cJSON *devs = enc_array(&e, root, "devices", m->num_devices);
    for (uint32_t i = 0; devs != NULL && i < m->num_devices; i++) {
      const char *st = m->devices[i].state;
      if (strcmp(st, "idle") != 0 && strcmp(st, "busy") != 0 && strcmp(st, "failed") != 0)
        enc_fail(&e, IBPT_EINVAL);
      if (!(m->devices[i].samples_per_second >= 0)) enc_fail(&e, IBPT_EINVAL);
      cJSON *o = enc_entry(&e, devs);
      enc_u53(&e, o, "index", m->devices[i].index);
      enc_str(&e, o, "state", st, sizeof(m->devices[i].state) - 1);
      enc_num(&e, o, "samples_per_second", m->devices[i].samples_per_second);
    }
  }
  return enc_finish(&e, IBPT_MSG_HEARTBEAT, NULL, 0, out);
}

/*
 * Decodes a HEARTBEAT frame into `*m` (partly written on failure):
 * time_ms is required; devices[] is optional (num_devices 0 when absent),
 * each entry with index, state "idle"|"busy"|"failed" and a finite
 * samples_per_second >= 0. Returns 0 or IBPT_EPARSE.
 */
int ibpt_msg_heartbeat_decode(const ibpt_frame_t *f, ibpt_msg_heartbeat_t *m, ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_HEARTBEAT, &root, diag);
  if (rc != 0) return rc;
  memset(m, 0, sizeof(*m));
  const cJSON *devs;
  uint32_t n = 0;
  if ((rc = dec_u53(&d, root, "time_ms", "time_ms", &m->time_ms)) != 0 ||
      (rc = dec_array(&d, root, "devices", 0, &devs, &n)) != 0)
    goto done;
  for (uint32_t i = 0; i < n; i++) {
    const cJSON *o = cJSON_GetArrayItem(devs, (int)i);
    char p[4][48];
    snprintf(p[0], sizeof(p[0]), "devices[%u]", (unsigned)i);
    snprintf(p[1], sizeof(p[1]), "devices[%u].index", (unsigned)i);
    snprintf(p[2], sizeof(p[2]), "devices[%u].state", (unsigned)i);
    snprintf(p[3], sizeof(p[3]), "devices[%u].samples_per_second", (unsigned)i);
    char *st = m->devices[i].state;
    if ((rc = dec_entry_obj(&d, o, p[0])) != 0 ||
        (rc = dec_u32(&d, o, "index", p[1], 0, UINT32_MAX, &m->devices[i].index)) != 0 ||
        (rc = dec_str(&d, o, "state", p[2], st, sizeof(m->devices[i].state))) != 0)
      goto done;
    if (strcmp(st, "idle") != 0 && strcmp(st, "busy") != 0 && strcmp(st, "failed") != 0) {
      rc = bad(&d, p[2], "must be \"idle\", \"busy\" or \"failed\"");
      goto done;
    }
    if ((rc = dec_nonneg(&d, o, "samples_per_second", p[3], DBL_MAX,
                         &m->devices[i].samples_per_second)) != 0)
      goto done;
  }
  m->num_devices = n;
done:
  cJSON_Delete(root);
  return rc;
}

/* ---- CANCEL and DEVICE_FAILED ---- */

/*
 * Encodes a CANCEL of `job`; `assignment` 0 means the whole job and is
 * left out (ids start at 1); `ended_scene` (NULL or "": left out) says
 * the job ended and no open job of the daemon uses that scene. `*out`
 * receives a malloc'ed frame the caller frees. Returns 0, IBPT_EINVAL (a
 * scene that is no SHA-256) or IBPT_ENOMEM.
 */
int ibpt_msg_cancel_encode_ex(uint64_t job, uint64_t assignment, const char *ended_scene, ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  if (ended_scene && *ended_scene && !ibpt_sha256_hex_valid(ended_scene)) return IBPT_EINVAL;
  enc_t e;
  cJSON *root = enc_begin(&e);
  enc_id(&e, root, "job", job);
  if (assignment != 0) enc_id(&e, root, "assignment", assignment);
  if (ended_scene && *ended_scene) enc_hash(&e, root, "ended_scene", ended_scene);
  return enc_finish(&e, IBPT_MSG_CANCEL, NULL, 0, out);
}

int ibpt_msg_cancel_encode(uint64_t job, uint64_t assignment, ibpt_buf_t *out) {
  return ibpt_msg_cancel_encode_ex(job, assignment, NULL, out);
}

/*
 * Decodes a CANCEL frame: `*job` (required), `*assignment` (0 when
 * absent, meaning every assignment of the job) and `ended_scene` ("" when
 * absent; else 64 hex digits). Returns 0 or IBPT_EPARSE.
 */
int ibpt_msg_cancel_decode_ex(const ibpt_frame_t *f, uint64_t *job, uint64_t *assignment,
                              char ended_scene[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_CANCEL, &root, diag);
  if (rc != 0) return rc;
  *assignment = 0;
  ended_scene[0] = '\0';
  const cJSON *it = NULL;
  if ((rc = dec_id(&d, root, "job", "job", 1, job)) == 0)
    rc = dec_id(&d, root, "assignment", "assignment", 0, assignment);
  if (rc == 0 && (rc = dec_item(&d, root, "ended_scene", "ended_scene", 0, &it)) == 0 && it)
    rc = dec_hash_item(&d, it, "ended_scene", ended_scene);
  cJSON_Delete(root);
  return rc;
}

int ibpt_msg_cancel_decode(const ibpt_frame_t *f, uint64_t *job, uint64_t *assignment,
                           ibpt_diag_t *diag) {
  char scene[IBPT_SHA256_HEX_LEN];
  return ibpt_msg_cancel_decode_ex(f, job, assignment, scene, diag);
}

/*
 * Encodes a DEVICE_FAILED for `device` with `reason` (at most 511 bytes);
 * `assignment` 0 means the device failed with none running and is left
 * out. `*out` receives a malloc'ed frame the caller frees. Returns 0,
 * IBPT_EINVAL or IBPT_ENOMEM.
 */
int ibpt_msg_device_failed_encode(uint32_t device, uint64_t assignment, const char *reason,
                                  ibpt_buf_t *out) {
  enc_t e;
  cJSON *root = enc_begin(&e);
  enc_u53(&e, root, "device", device);
  if (assignment != 0) enc_id(&e, root, "assignment", assignment);
  enc_str(&e, root, "reason", reason, IBPT_WIRE_REASON_MAX - 1);
  return enc_finish(&e, IBPT_MSG_DEVICE_FAILED, NULL, 0, out);
}

/*
 * Decodes a DEVICE_FAILED frame: `*device` and `reason` required,
 * `*assignment` 0 when absent. Returns 0 or IBPT_EPARSE.
 */
int ibpt_msg_device_failed_decode(const ibpt_frame_t *f, uint32_t *device, uint64_t *assignment,
                                  char reason[IBPT_WIRE_REASON_MAX], ibpt_diag_t *diag) {
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, IBPT_MSG_DEVICE_FAILED, &root, diag);
  if (rc != 0) return rc;
  *assignment = 0;
  if ((rc = dec_u32(&d, root, "device", "device", 0, UINT32_MAX, device)) == 0 &&
      (rc = dec_id(&d, root, "assignment", "assignment", 0, assignment)) == 0)
    rc = dec_str(&d, root, "reason", "reason", reason, IBPT_WIRE_REASON_MAX);
  cJSON_Delete(root);
  return rc;
}

/* ---- BYE and ERROR ---- */

/*
 * Encodes a BYE ("reason") or ERROR ("message") carrying `text` (at most
 * 511 bytes) into a malloc'ed frame at `*out` that the caller frees.
 * Returns 0, IBPT_EINVAL (another type, text too long) or IBPT_ENOMEM.
 */
int ibpt_msg_text_encode(uint16_t type, const char *text, ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  if (type != IBPT_MSG_BYE && type != IBPT_MSG_ERROR) return IBPT_EINVAL;
  enc_t e;
  cJSON *root = enc_begin(&e);
  enc_str(&e, root, type == IBPT_MSG_BYE ? "reason" : "message", text, IBPT_WIRE_REASON_MAX - 1);
  return enc_finish(&e, type, NULL, 0, out);
}

/*
 * Decodes a BYE or ERROR frame's text into `text` (NUL-terminated).
 * Returns 0 or IBPT_EPARSE (another frame type, the key missing, not a
 * string or longer than 511 bytes).
 */
int ibpt_msg_text_decode(const ibpt_frame_t *f, char text[IBPT_WIRE_REASON_MAX],
                         ibpt_diag_t *diag) {
  unsigned type = f->type == IBPT_MSG_ERROR ? IBPT_MSG_ERROR : IBPT_MSG_BYE;
  dec_t d;
  cJSON *root;
  int rc = dec_begin(&d, f, type, &root, diag);
  if (rc != 0) return rc;
  rc = dec_str(&d, root, type == IBPT_MSG_BYE ? "reason" : "message",
               type == IBPT_MSG_BYE ? "reason" : "message", text, IBPT_WIRE_REASON_MAX);
  cJSON_Delete(root);
  return rc;
}
