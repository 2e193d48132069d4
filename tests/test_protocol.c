/*
 * Tests of the worker <-> coordinator wire protocol (ibpt/wire.h): every
 * message type survives encode, frame parse and decode with non-trivial
 * values; a stream of frames read by ibpt_frame_reader gives the same
 * frames whether it arrives whole, one byte at a time or in random pieces,
 * and never buffers more than one frame; a table of malformed frames and
 * headers is refused with the expected code and message, by
 * ibpt_frame_parse and by the reader alike; the zstd and SHA-256 helpers
 * meet their contracts.
 */
#include <errno.h>
#include <float.h>
#include <inttypes.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "ibpt/protocol.h"
#include "ibpt_types.h"
#include "test_util.h"

#define H64 "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef"
#define H64B "fedcba9876543210fedcba9876543210fedcba9876543210fedcba9876543210"

/* Returns a malloc'ed copy of `s` with every ' turned into ", so that the
 * JSON in the tables below reads without backslashes. */
static char *dq(const char *s) {
  size_t n = strlen(s);
  char *out = malloc(n + 1);
  ASSERT(out != NULL);
  for (size_t i = 0; i <= n; i++) out[i] = s[i] == '\'' ? '"' : s[i];
  return out;
}

/* A small deterministic generator for splits and test data. */
static uint64_t g_rng = 0x9E3779B97F4A7C15ull;
static uint32_t rnd(void) {
  g_rng = g_rng * 6364136223846793005ull + 1442695040888963407ull;
  return (uint32_t)(g_rng >> 33);
}

static ibpt_frame_t parse_whole(const ibpt_buf_t *b) {
  ibpt_frame_t f;
  ibpt_diag_t diag = {{0}};
  long long n = ibpt_frame_parse(b->base, b->len, NULL, &f, &diag);
  if (n != (long long)b->len) fprintf(stderr, "parse: %lld (%s)\n", n, diag.msg);
  ASSERT_EQ_INT(n, b->len);
  return f;
}

/* ---- Round trips ---- */

static void test_hello_roundtrip(void) {
  ibpt_msg_hello_t *m = calloc(1, sizeof(*m));
  ibpt_msg_hello_t *g = calloc(1, sizeof(*g));
  ASSERT(m != NULL && g != NULL);
  snprintf(m->name, sizeof(m->name), "render-node-07 \"west\" \\ caf\xc3\xa9");
  memset(m->token, 't', IBPT_WIRE_TOKEN_MAX - 1); /* the longest token allowed */
  m->protocol = IBPT_WIRE_VERSION;
  m->num_devices = IBPT_WIRE_MAX_DEVICES;
  for (uint32_t i = 0; i < m->num_devices; i++) {
    ibpt_wire_device_t *d = &m->devices[i];
    d->index = i == 5 ? UINT32_MAX : i;
    snprintf(d->name, sizeof(d->name), "Device %u", (unsigned)i);
    snprintf(d->vendor, sizeof(d->vendor), "%s", i % 2 ? "NVIDIA Corporation" : "pocl");
    snprintf(d->type, sizeof(d->type), "%s", i % 3 == 0 ? "gpu" : i % 3 == 1 ? "cpu" : "other");
    d->compute_units = 132 + i;
    d->memory = i == 7 ? (1ull << 53) : 85899345920ull + i;
  }
  m->num_scenes = 2;
  memcpy(m->scenes[0], H64, 65);
  memcpy(m->scenes[1], H64B, 65);
  ibpt_buf_t b;
  ASSERT_EQ_INT(ibpt_msg_hello_encode(m, &b), 0);
  ibpt_frame_t f = parse_whole(&b);
  ASSERT_EQ_INT(f.type, IBPT_MSG_HELLO);
  ASSERT_EQ_INT(f.payload_len, 0);
  ibpt_diag_t diag;
  int rc = ibpt_msg_hello_decode(&f, g, &diag);
  if (rc != 0) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  ASSERT(strcmp(g->name, m->name) == 0);
  ASSERT(strcmp(g->token, m->token) == 0);
  ASSERT_EQ_INT(g->protocol, IBPT_WIRE_VERSION);
  ASSERT_EQ_INT(g->num_devices, m->num_devices);
  for (uint32_t i = 0; i < m->num_devices; i++) {
    ASSERT_EQ_INT(g->devices[i].index, m->devices[i].index);
    ASSERT(strcmp(g->devices[i].name, m->devices[i].name) == 0);
    ASSERT(strcmp(g->devices[i].vendor, m->devices[i].vendor) == 0);
    ASSERT(strcmp(g->devices[i].type, m->devices[i].type) == 0);
    ASSERT_EQ_INT(g->devices[i].compute_units, m->devices[i].compute_units);
    ASSERT(g->devices[i].memory == m->devices[i].memory);
  }
  ASSERT_EQ_INT(g->num_scenes, 2);
  ASSERT(strcmp(g->scenes[0], H64) == 0 && strcmp(g->scenes[1], H64B) == 0);
  ASSERT_EQ_INT(g->pt_boost_max, 1); /* absent: a worker without the PT map */
  ASSERT_EQ_INT(g->pt_map, 1);       /* absent: the first map rule */
  ASSERT_EQ_INT(g->mis, 1);          /* absent: the first weights rule */
  free(b.base);
  m->pt_boost_max = 4;
  m->pt_map = IBPT_WIRE_PT_MAP_RULE;
  m->mis = IBPT_WIRE_MIS_RULE;
  ASSERT_EQ_INT(ibpt_msg_hello_encode(m, &b), 0);
  f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_hello_decode(&f, g, &diag), 0);
  ASSERT_EQ_INT(g->pt_boost_max, 4);
  ASSERT_EQ_INT(g->pt_map, IBPT_WIRE_PT_MAP_RULE);
  ASSERT_EQ_INT(g->mis, IBPT_WIRE_MIS_RULE);
  /* The wrong decoder refuses the frame by type. */
  ibpt_msg_assign_t a;
  ASSERT_EQ_INT(ibpt_msg_assign_decode(&f, &a, &diag), IBPT_EPARSE);
  ASSERT_STR_CONTAINS(diag.msg, "not ASSIGN");
  free(b.base);

  /* Encoders refuse what decoders would refuse. */
  m->num_devices = IBPT_WIRE_MAX_DEVICES + 1;
  ASSERT_EQ_INT(ibpt_msg_hello_encode(m, &b), IBPT_EINVAL);
  ASSERT(b.base == NULL);
  m->num_devices = 1;
  snprintf(m->devices[0].type, sizeof(m->devices[0].type), "tpu");
  ASSERT_EQ_INT(ibpt_msg_hello_encode(m, &b), IBPT_EINVAL);
  snprintf(m->devices[0].type, sizeof(m->devices[0].type), "gpu");
  m->scenes[1][3] = 'G';
  ASSERT_EQ_INT(ibpt_msg_hello_encode(m, &b), IBPT_EINVAL);
  m->num_scenes = 0;
  m->num_devices = 0;
  ASSERT_EQ_INT(ibpt_msg_hello_encode(m, &b), 0);
  f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_hello_decode(&f, g, &diag), 0);
  ASSERT_EQ_INT(g->num_devices, 0);
  ASSERT_EQ_INT(g->num_scenes, 0);
  free(b.base);
  free(m);
  free(g);
}

/* One of the small messages, as sent and as decoded: a text (worker id,
 * scene hash, reason) and up to two numbers (WELCOME: heartbeat_ms;
 * CANCEL: job, assignment; DEVICE_FAILED: device, assignment). */
typedef struct {
  const char *text; /* NULL for CANCEL, which has none */
  uint64_t a, b;
} small_msg_t;

/* Encodes `*m` as a message of `type` with its typed encoder (BYE, ERROR
 * and any other type through ibpt_msg_text_encode). */
static int small_encode(uint16_t type, const small_msg_t *m, ibpt_buf_t *b) {
  switch (type) {
  case IBPT_MSG_WELCOME:
    return ibpt_msg_welcome_encode(m->text, (uint32_t)m->a, b);
  case IBPT_MSG_SCENE_REQ:
    return ibpt_msg_scene_req_encode(m->text, b);
  case IBPT_MSG_CANCEL:
    return ibpt_msg_cancel_encode(m->a, m->b, b);
  case IBPT_MSG_DEVICE_FAILED:
    return ibpt_msg_device_failed_encode((uint32_t)m->a, m->b, m->text, b);
  default:
    return ibpt_msg_text_encode(type, m->text, b);
  }
}

/* Decodes `f` with the typed decoder of `type` into `*g`, whose text is
 * `text` (IBPT_WIRE_REASON_MAX bytes, "" where the message has none). */
static int small_decode(uint16_t type, const ibpt_frame_t *f, small_msg_t *g, char *text,
                        ibpt_diag_t *diag) {
  text[0] = '\0';
  g->text = text;
  g->a = g->b = 0;
  switch (type) {
  case IBPT_MSG_WELCOME: {
    uint32_t hb = 0;
    int rc = ibpt_msg_welcome_decode(f, text, &hb, diag);
    g->a = hb;
    return rc;
  }
  case IBPT_MSG_SCENE_REQ:
    return ibpt_msg_scene_req_decode(f, text, diag);
  case IBPT_MSG_CANCEL:
    return ibpt_msg_cancel_decode(f, &g->a, &g->b, diag);
  case IBPT_MSG_DEVICE_FAILED: {
    uint32_t dev = 0;
    int rc = ibpt_msg_device_failed_decode(f, &dev, &g->b, text, diag);
    g->a = dev;
    return rc;
  }
  default:
    return ibpt_msg_text_decode(f, text, diag);
  }
}

static void test_small_roundtrips(void) {
  ibpt_buf_t b;
  ibpt_frame_t f;
  ibpt_diag_t diag;

  /* WELCOME, SCENE_REQ, CANCEL, DEVICE_FAILED, BYE, ERROR: every value
   * survives encode, frame parse and decode; what a decoder would refuse
   * does not encode (want IBPT_EINVAL, nothing allocated). */
  char longest[IBPT_WIRE_REASON_MAX], too_long[IBPT_WIRE_REASON_MAX + 1];
  memset(longest, 'r', sizeof(longest) - 1);
  longest[sizeof(longest) - 1] = '\0';
  memset(too_long, 'x', IBPT_WIRE_REASON_MAX);
  too_long[IBPT_WIRE_REASON_MAX] = '\0';
  char short_hash[65] = "abc";
  const struct {
    const char *name;
    uint16_t type;
    small_msg_t m;
    int want;
  } cases[] = {
      {"welcome, largest id and period", IBPT_MSG_WELCOME, {"18446744073709551615", 4294967295u, 0}, 0},
      {"welcome, id not decimal", IBPT_MSG_WELCOME, {"w-1", 1000, 0}, IBPT_EINVAL},
      {"scene_req", IBPT_MSG_SCENE_REQ, {H64B, 0, 0}, 0},
      {"scene_req, short hash", IBPT_MSG_SCENE_REQ, {short_hash, 0, 0}, IBPT_EINVAL},
      {"cancel, whole job", IBPT_MSG_CANCEL, {NULL, UINT64_MAX - 1, 0}, 0},
      {"cancel, id past 2^53", IBPT_MSG_CANCEL, {NULL, 3, 9007199254740993ull}, 0},
      {"device_failed, escapes", IBPT_MSG_DEVICE_FAILED, {"CL_OUT_OF_RESOURCES\n\t\"x\"", 3, 42}, 0},
      {"device_failed, longest reason", IBPT_MSG_DEVICE_FAILED, {longest, 0, 0}, 0},
      {"bye", IBPT_MSG_BYE, {"shutting down", 0, 0}, 0},
      {"error, longest message", IBPT_MSG_ERROR, {longest, 0, 0}, 0},
      {"text as HELLO", IBPT_MSG_HELLO, {"x", 0, 0}, IBPT_EINVAL},
      {"error, message too long", IBPT_MSG_ERROR, {too_long, 0, 0}, IBPT_EINVAL},
  };
  char text[IBPT_WIRE_REASON_MAX];
  for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
    const char *name = cases[i].name;
    const small_msg_t *m = &cases[i].m;
    b.base = NULL;
    ASSERT_CASE_EQ_INT(name, small_encode(cases[i].type, m, &b), cases[i].want);
    if (cases[i].want != 0) {
      ASSERT_CASE(name, b.base == NULL);
      continue;
    }
    f = parse_whole(&b);
    ASSERT_CASE_EQ_INT(name, f.type, cases[i].type);
    small_msg_t g;
    int rc = small_decode(cases[i].type, &f, &g, text, &diag);
    if (rc != 0) fprintf(stderr, "case \"%s\": %s\n", name, diag.msg);
    ASSERT_CASE_EQ_INT(name, rc, 0);
    ASSERT_CASE_STR_EQ(name, g.text, m->text ? m->text : "");
    ASSERT_CASE_EQ_INT(name, g.a, m->a);
    ASSERT_CASE_EQ_INT(name, g.b, m->b);
    free(b.base);
  }

  ibpt_msg_heartbeat_t *h = calloc(1, sizeof(*h)), *hg = calloc(1, sizeof(*hg));
  ASSERT(h != NULL && hg != NULL);
  h->time_ms = 1700000000123ull;
  h->num_devices = 3;
  const char *states[] = {"idle", "busy", "failed"};
  for (int i = 0; i < 3; i++) {
    h->devices[i].index = (uint32_t)(10 * i + 1);
    snprintf(h->devices[i].state, sizeof(h->devices[i].state), "%s", states[i]);
    h->devices[i].samples_per_second = 1234.5678 * (i + 1) + 1e-9;
  }
  ASSERT_EQ_INT(ibpt_msg_heartbeat_encode(h, &b), 0);
  f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_heartbeat_decode(&f, hg, &diag), 0);
  ASSERT(hg->time_ms == h->time_ms);
  ASSERT_EQ_INT(hg->num_devices, 3);
  for (int i = 0; i < 3; i++) {
    ASSERT_EQ_INT(hg->devices[i].index, h->devices[i].index);
    ASSERT(strcmp(hg->devices[i].state, states[i]) == 0);
    ASSERT(hg->devices[i].samples_per_second == h->devices[i].samples_per_second);
  }
  free(b.base);
  h->num_devices = 0; /* the coordinator's heartbeat: no devices key */
  ASSERT_EQ_INT(ibpt_msg_heartbeat_encode(h, &b), 0);
  ASSERT(memmem(b.base, b.len, "devices", 7) == NULL);
  f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_heartbeat_decode(&f, hg, &diag), 0);
  ASSERT_EQ_INT(hg->num_devices, 0);
  free(b.base);
  free(h);
  free(hg);
}

static void test_assign_roundtrip(void) {
  ibpt_msg_assign_t m = {0}, g;
  m.assignment = UINT64_MAX;
  m.job = 12345678901234567ull;
  m.device = 4;
  m.technique = IBPT_TECHNIQUE_LT;
  memcpy(m.scene, H64, 65);
  m.sample_begin = 4000000000u;
  m.sample_count = 294967295u;
  m.seed = 0xDEADBEEFu;
  m.width = 16384;
  m.height = 1;
  m.max_depth = 1024;
  m.rr_depth = 0;
  m.n_pt = 0.3f;
  m.n_lt = FLT_MAX;
  ibpt_buf_t b;
  ibpt_diag_t diag;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&m, &b), 0);
  ibpt_frame_t f = parse_whole(&b);
  int rc = ibpt_msg_assign_decode(&f, &g, &diag);
  if (rc != 0) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  ASSERT(g.assignment == m.assignment && g.job == m.job);
  ASSERT_EQ_INT(g.device, 4);
  ASSERT_EQ_INT(g.technique, IBPT_TECHNIQUE_LT);
  ASSERT(strcmp(g.scene, H64) == 0);
  ASSERT(g.sample_begin == m.sample_begin && g.sample_count == m.sample_count);
  ASSERT(g.seed == m.seed);
  ASSERT_EQ_INT(g.width, 16384);
  ASSERT_EQ_INT(g.height, 1);
  ASSERT_EQ_INT(g.max_depth, 1024);
  ASSERT_EQ_INT(g.rr_depth, 0);
  ASSERT(g.n_pt == m.n_pt && g.n_lt == m.n_lt);
  ASSERT_EQ_INT(g.pt_boost, 1); /* no pt_boost key: the map is off */
  ASSERT(memmem(b.base, b.len, "pt_boost", 8) == NULL);
  free(b.base);
  /* The PT multiplier map's K travels (issue 11); over the cap it does not encode. */
  m.pt_boost = IBPT_WIRE_PT_BOOST_MAX;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&m, &b), 0);
  f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_assign_decode(&f, &g, &diag), 0);
  ASSERT_EQ_INT(g.pt_boost, IBPT_WIRE_PT_BOOST_MAX);
  free(b.base);
  m.pt_boost = IBPT_WIRE_PT_BOOST_MAX + 1;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&m, &b), IBPT_EINVAL);
  m.pt_boost = 0;
  m.technique = IBPT_TECHNIQUE_PT;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&m, &b), 0);
  f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_assign_decode(&f, &g, &diag), 0);
  ASSERT_EQ_INT(g.technique, IBPT_TECHNIQUE_PT);
  free(b.base);
  m.technique = 2;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&m, &b), IBPT_EINVAL);
  m.technique = IBPT_TECHNIQUE_PT;
  m.width = 0;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&m, &b), IBPT_EINVAL);
  m.width = 8;
  m.n_pt = -1.0f;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&m, &b), IBPT_EINVAL);
}

static void test_scene_result_roundtrip(void) {
  /* A blob that compresses: repeated structure with some noise. */
  size_t len = 300000;
  unsigned char *blob = malloc(len);
  ASSERT(blob != NULL);
  for (size_t i = 0; i < len; i++) blob[i] = (unsigned char)((i % 251) ^ (rnd() % 4));
  char hash[65];
  ibpt_sha256_hex(blob, len, hash);
  ibpt_buf_t b;
  ibpt_diag_t diag;
  ASSERT_EQ_INT(ibpt_msg_scene_encode(hash, blob, len, &b), 0);
  ibpt_frame_t f = parse_whole(&b);
  ASSERT_EQ_INT(f.type, IBPT_MSG_SCENE);
  ASSERT(f.payload_len > 0 && f.payload_len < len);
  char scene[65];
  uint64_t raw = 0;
  ASSERT_EQ_INT(ibpt_msg_scene_decode(&f, scene, &raw, &diag), 0);
  ASSERT(strcmp(scene, hash) == 0);
  ASSERT_EQ_INT(raw, len);
  void *out = NULL;
  ASSERT_EQ_INT(ibpt_zstd_decompress(f.payload, f.payload_len, raw, 1u << 20, &out, &diag), 0);
  ASSERT(memcmp(out, blob, len) == 0);
  char again[65];
  ibpt_sha256_hex(out, raw, again);
  ASSERT(strcmp(again, scene) == 0);
  free(out);
  /* The cap is checked before anything else. */
  ASSERT_EQ_INT(ibpt_zstd_decompress(f.payload, f.payload_len, raw, len - 1, &out, &diag),
                IBPT_ETOOBIG);
  ASSERT(out == NULL);
  ASSERT_STR_CONTAINS(diag.msg, "exceeds the cap");
  free(b.base);
  free(blob);

  ibpt_msg_result_t m = {0}, g;
  m.assignment = 77;
  m.job = 9;
  m.device = 1;
  m.technique = IBPT_TECHNIQUE_PT;
  m.sample_begin = 64;
  m.sample_count = 32;
  m.width = 37;
  m.height = 23;
  m.rays = (1ull << 53) - 1;
  m.seconds = 12.3456789012345;
  m.raw_size = 5; /* ignored by the encoder */
  size_t n = (size_t)m.width * m.height * 3;
  float *rgb = malloc(n * sizeof(float));
  ASSERT(rgb != NULL);
  for (size_t i = 0; i < n; i++) rgb[i] = (float)(rnd() % 10000) * 0.37f;
  ASSERT_EQ_INT(ibpt_msg_result_encode(&m, rgb, &b), 0);
  f = parse_whole(&b);
  int rc = ibpt_msg_result_decode(&f, &g, &diag);
  if (rc != 0) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  ASSERT(g.assignment == 77 && g.job == 9);
  ASSERT_EQ_INT(g.device, 1);
  ASSERT_EQ_INT(g.technique, IBPT_TECHNIQUE_PT);
  ASSERT_EQ_INT(g.sample_begin, 64);
  ASSERT_EQ_INT(g.sample_count, 32);
  ASSERT_EQ_INT(g.width, 37);
  ASSERT_EQ_INT(g.height, 23);
  ASSERT(g.rays == m.rays);
  ASSERT(g.seconds == m.seconds);
  ASSERT_EQ_INT(g.raw_size, n * sizeof(float));
  ibpt_wire_limits_t lim;
  ibpt_wire_limits_default(&lim);
  ASSERT_EQ_INT(g.shuffle, 4);
  float *img = NULL;
  ASSERT_EQ_INT(ibpt_msg_result_image(&f, &g, lim.max_result_raw, &img, &diag), 0);
  ASSERT(memcmp(img, rgb, n * sizeof(float)) == 0);
  free(img);
  (void)out;
  free(b.base);
  m.width = 16385;
  ASSERT_EQ_INT(ibpt_msg_result_encode(&m, rgb, &b), IBPT_EINVAL);
  m.width = 37;
  m.rays = (1ull << 53) + 1;
  ASSERT_EQ_INT(ibpt_msg_result_encode(&m, rgb, &b), IBPT_EINVAL);
  ASSERT(b.base == NULL);
  free(rgb);
}

/* The one RESULT builder (ibpt_msg_result_init / _encode_for, used by the
 * worker, the fake workers and the farm simulator): every field of the
 * assignment it answers comes back from the daemon's decoder, with the
 * rays and seconds given, and the image bit for bit; what the decoder
 * would refuse does not encode; the image's cap holds. */
static void test_result_builder(void) {
  /* Ids past 2^53 (they travel as strings), a range near the top. */
  const ibpt_msg_assign_t a = {.assignment = 18446744073709551557ull, .job = 9007199254740993ull,
                               .device = 3, .technique = IBPT_TECHNIQUE_LT, .scene = H64,
                               .sample_begin = 4000000001u, .sample_count = 77, .seed = 5,
                               .width = 19, .height = 11, .max_depth = 8, .n_pt = 1, .n_lt = 1};
  ibpt_msg_result_t m;
  memset(&m, 0xab, sizeof(m)); /* init writes every field */
  ibpt_msg_result_init(&m, &a, 123456789, 0.75);
  ASSERT(m.assignment == a.assignment && m.job == a.job);
  ASSERT_EQ_INT(m.raw_size, 0);
  ASSERT_EQ_INT(m.shuffle, 0);
  size_t n = (size_t)a.width * a.height * 3;
  float *rgb = malloc(n * sizeof(float));
  ASSERT(rgb != NULL);
  for (size_t i = 0; i < n; i++) rgb[i] = (float)(rnd() % 100000) * 0.013f;
  ibpt_buf_t b;
  ibpt_diag_t diag;
  ASSERT_EQ_INT(ibpt_msg_result_encode_for(&a, rgb, (1ull << 53) - 1, 2.5e-7, &b), 0);
  ibpt_frame_t f = parse_whole(&b);
  ASSERT_EQ_INT(f.type, IBPT_MSG_RESULT);
  ibpt_msg_result_t g;
  int rc = ibpt_msg_result_decode(&f, &g, &diag);
  if (rc != 0) fprintf(stderr, "%s\n", diag.msg);
  ASSERT_EQ_INT(rc, 0);
  ASSERT(g.assignment == a.assignment && g.job == a.job);
  ASSERT_EQ_INT(g.device, a.device);
  ASSERT_EQ_INT(g.technique, a.technique);
  ASSERT(g.sample_begin == a.sample_begin);
  ASSERT_EQ_INT(g.sample_count, a.sample_count);
  ASSERT_EQ_INT(g.width, a.width);
  ASSERT_EQ_INT(g.height, a.height);
  ASSERT(g.rays == (1ull << 53) - 1);
  ASSERT(g.seconds == 2.5e-7);
  ASSERT_EQ_INT(g.raw_size, n * sizeof(float));
  ASSERT_EQ_INT(g.shuffle, 4);
  float *img = NULL;
  ASSERT_EQ_INT(ibpt_msg_result_image(&f, &g, n * sizeof(float) - 1, &img, &diag), IBPT_ETOOBIG);
  ASSERT(img == NULL);
  ASSERT_EQ_INT(ibpt_msg_result_image(&f, &g, n * sizeof(float), &img, &diag), 0);
  ASSERT(memcmp(img, rgb, n * sizeof(float)) == 0);
  free(img);
  free(b.base);

  /* Refused as the decoder would refuse them: nothing is allocated. */
  const struct {
    const char *name;
    uint32_t width, height, count, technique;
    uint64_t rays;
    double seconds;
  } bad[] = {
      {"width past 16384", 16385, 11, 77, IBPT_TECHNIQUE_LT, 0, 1},
      {"height 0", 19, 0, 77, IBPT_TECHNIQUE_LT, 0, 1},
      {"sample_count 0", 19, 11, 0, IBPT_TECHNIQUE_LT, 0, 1},
      {"technique 2", 19, 11, 77, 2, 0, 1},
      {"rays past 2^53", 19, 11, 77, IBPT_TECHNIQUE_PT, (1ull << 53) + 1, 1},
      {"seconds negative", 19, 11, 77, IBPT_TECHNIQUE_PT, 0, -1},
      {"seconds NaN", 19, 11, 77, IBPT_TECHNIQUE_PT, 0, NAN},
      {"seconds infinite", 19, 11, 77, IBPT_TECHNIQUE_PT, 0, INFINITY},
  };
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    ibpt_msg_assign_t x = a;
    x.width = bad[i].width;
    x.height = bad[i].height;
    x.sample_count = bad[i].count;
    x.technique = bad[i].technique;
    b.base = (char *)&x; /* must be reset */
    ASSERT_CASE_EQ_INT(bad[i].name, ibpt_msg_result_encode_for(&x, rgb, bad[i].rays, bad[i].seconds, &b),
                       IBPT_EINVAL);
    ASSERT_CASE(bad[i].name, b.base == NULL);
  }
  ASSERT_EQ_INT(ibpt_msg_result_encode_for(&a, NULL, 0, 1, &b), IBPT_EINVAL);
  free(rgb);
}

/* ---- Limits, frame parse, hashes, zstd ---- */

static void test_limits_and_parse(void) {
  ibpt_wire_limits_t lim;
  ibpt_wire_limits_default(&lim);
  ASSERT_EQ_INT(lim.max_header, 65536);
  ASSERT(lim.max_scene_payload == 1ull << 30);
  ASSERT(lim.max_scene_raw == 2ull << 30);
  ASSERT(lim.max_result_payload == 1ull << 30);
  ASSERT(lim.max_result_raw == 768ull << 20);
  ASSERT(lim.max_result_raw == 8192ull * 8192 * 12);

  /* The fixed header, byte by byte, is little-endian. */
  ibpt_buf_t b;
  ASSERT_EQ_INT(ibpt_frame_encode(IBPT_MSG_RESULT, "{}", 2, "xyz", 3, &b), 0);
  static const unsigned char want[24] = {'I', 'B', 'P', 'W', 1, 0, 6, 0, 2, 0, 0, 0,
                                         0,   0,   0,   0,   3, 0, 0, 0, 0, 0, 0, 0};
  ASSERT_EQ_INT(b.len, 29);
  ASSERT(memcmp(b.base, want, 24) == 0);
  ASSERT(memcmp(b.base + 24, "{}xyz", 5) == 0);
  /* Every proper prefix needs more; the whole frame parses. */
  ibpt_frame_t f;
  ibpt_diag_t diag;
  for (size_t i = 0; i < b.len; i++) ASSERT_EQ_INT(ibpt_frame_parse(b.base, i, &lim, &f, &diag), 0);
  ASSERT_EQ_INT(ibpt_frame_parse(b.base, b.len, &lim, &f, &diag), 29);
  ASSERT_EQ_INT(f.type, IBPT_MSG_RESULT);
  ASSERT_EQ_INT(f.header_len, 2);
  ASSERT(f.header == b.base + 24 && f.payload == b.base + 26);
  ASSERT_EQ_INT(f.payload_len, 3);
  /* Trailing bytes (the next frame) are not part of this one. */
  char two[64];
  memcpy(two, b.base, b.len);
  memcpy(two + b.len, b.base, 5);
  ASSERT_EQ_INT(ibpt_frame_parse(two, b.len + 5, &lim, &f, &diag), 29);
  free(b.base);
  ASSERT_EQ_INT(ibpt_frame_encode(0, "{}", 2, NULL, 0, &b), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_frame_encode(IBPT_MSG_BYE, "{", 1, NULL, 0, &b), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_frame_encode(IBPT_MSG_BYE, "{}", 2, NULL, 4, &b), IBPT_EINVAL);
  ASSERT(b.base == NULL && b.len == 0);
  /* A custom cap applies. */
  lim.max_header = 10;
  ASSERT_EQ_INT(ibpt_msg_text_encode(IBPT_MSG_BYE, "a reason longer than ten", &b), 0);
  ASSERT_EQ_INT(ibpt_frame_parse(b.base, 24, &lim, &f, &diag), IBPT_ETOOBIG);
  ASSERT_STR_CONTAINS(diag.msg, "cap of 10 bytes");
  free(b.base);
}

static void test_sha256(void) {
  char hex[65];
  ibpt_sha256_hex("abc", 3, hex);
  ASSERT(strcmp(hex, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad") == 0);
  ibpt_sha256_hex("", 0, hex);
  ASSERT(strcmp(hex, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855") == 0);
  ibpt_sha256_hex(NULL, 0, hex);
  ASSERT(strcmp(hex, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855") == 0);
  /* The binary digest and its text form agree both ways. */
  ibpt_sha256_t d, back;
  ASSERT_EQ_INT(ibpt_sha256("abc", 3, &d), 0);
  ASSERT_EQ_INT(d.b[0], 0xba);
  ASSERT_EQ_INT(d.b[31], 0xad);
  ASSERT_EQ_INT(ibpt_sha256_from_hex("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad", &back), 0);
  ASSERT(ibpt_sha256_equal(&d, &back));
  ibpt_sha256_to_hex(&d, hex);
  ASSERT(strcmp(hex, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad") == 0);
}

static void test_zstd(void) {
  ibpt_buf_t z;
  ibpt_diag_t diag;
  void *out = (void *)&z;
  ASSERT_EQ_INT(ibpt_zstd_compress(NULL, 0, 3, &z), 0);
  ASSERT_EQ_INT(ibpt_zstd_decompress(z.base, z.len, 0, 0, &out, &diag), 0);
  ASSERT(out != NULL);
  free(out);
  ASSERT_EQ_INT(ibpt_zstd_decompress(z.base, z.len, 1, 16, &out, &diag), IBPT_EFORMAT);
  ASSERT(out == NULL);
  free(z.base);
  const char text[] = "the quick brown fox jumps over the lazy dog, again and again and again";
  ASSERT_EQ_INT(ibpt_zstd_compress(text, sizeof(text), 19, &z), 0);
  ASSERT_EQ_INT(ibpt_zstd_decompress(z.base, z.len, sizeof(text), sizeof(text), &out, &diag), 0);
  ASSERT(memcmp(out, text, sizeof(text)) == 0);
  free(out);
  ASSERT_EQ_INT(ibpt_zstd_decompress(z.base, 0, sizeof(text), 4096, &out, &diag), IBPT_EFORMAT);
  ASSERT_EQ_INT(ibpt_zstd_decompress(NULL, 0, 0, 4096, &out, &diag), IBPT_EFORMAT);
  /* A corrupted block is caught by zstd itself. */
  for (size_t i = 6; i < z.len; i++) {
    char *bad = malloc(z.len);
    ASSERT(bad != NULL);
    memcpy(bad, z.base, z.len);
    bad[i] ^= 0x5a;
    int rc = ibpt_zstd_decompress(bad, z.len, sizeof(text), 4096, &out, &diag);
    ASSERT(rc == 0 || rc == IBPT_EFORMAT);
    if (rc == 0) free(out);
    else ASSERT(out == NULL);
    free(bad);
  }
  free(z.base);
}

/* ---- The stream reader ---- */

typedef struct {
  uint16_t type;
  uint32_t header_len;
  uint64_t payload_len;
  char *bytes; /* header then payload */
} rec_t;

typedef struct {
  rec_t *recs;
  size_t n, cap; /* frames recorded */
  int calls;     /* callbacks made */
  size_t max_buffered_in_cb;
  ibpt_frame_reader_t *r;
  int fail_at; /* return an error for the frame with this index; -1 never */
} collect_t;

static int collect_cb(void *user, const ibpt_frame_t *f) {
  collect_t *c = user;
  if (c->r != NULL) {
    size_t bb = ibpt_frame_reader_buffered(c->r);
    if (bb > c->max_buffered_in_cb) c->max_buffered_in_cb = bb;
  }
  if (c->calls++ == c->fail_at) return -77;
  if (c->n == c->cap) {
    c->cap = c->cap ? 2 * c->cap : 16;
    c->recs = realloc(c->recs, c->cap * sizeof(rec_t));
    ASSERT(c->recs != NULL);
  }
  rec_t *r = &c->recs[c->n++];
  r->type = f->type;
  r->header_len = f->header_len;
  r->payload_len = f->payload_len;
  r->bytes = malloc(f->header_len + f->payload_len);
  ASSERT(r->bytes != NULL);
  memcpy(r->bytes, f->header, f->header_len);
  if (f->payload_len) memcpy(r->bytes + f->header_len, f->payload, f->payload_len);
  return 0;
}

static void collect_free(collect_t *c) {
  for (size_t i = 0; i < c->n; i++) free(c->recs[i].bytes);
  free(c->recs);
  memset(c, 0, sizeof(*c));
}

/* Builds a stream of frames of every type; `sizes` receives each frame's
 * length. Returns the number of frames. */
static size_t build_stream(ibpt_buf_t *stream, size_t sizes[16]) {
  ibpt_buf_t fr[16];
  size_t n = 0;
  ibpt_msg_hello_t *h = calloc(1, sizeof(*h));
  ASSERT(h != NULL);
  snprintf(h->name, sizeof(h->name), "node");
  snprintf(h->token, sizeof(h->token), "secret");
  h->protocol = 1;
  h->num_devices = 2;
  for (int i = 0; i < 2; i++) {
    h->devices[i].index = (uint32_t)i;
    snprintf(h->devices[i].name, sizeof(h->devices[i].name), "dev%d", i);
    snprintf(h->devices[i].vendor, sizeof(h->devices[i].vendor), "v");
    snprintf(h->devices[i].type, sizeof(h->devices[i].type), "gpu");
    h->devices[i].compute_units = 8;
    h->devices[i].memory = 1 << 30;
  }
  ASSERT_EQ_INT(ibpt_msg_hello_encode(h, &fr[n++]), 0);
  free(h);
  ASSERT_EQ_INT(ibpt_msg_welcome_encode("5", 2000, &fr[n++]), 0);
  ASSERT_EQ_INT(ibpt_msg_scene_req_encode(H64, &fr[n++]), 0);
  /* A scene of incompressible bytes past the reader's first 1 MiB chunk,
   * so that its buffer grows. */
  size_t blen = (3u << 20) / 2;
  unsigned char *blob = malloc(blen);
  ASSERT(blob != NULL);
  for (size_t i = 0; i < blen; i++) blob[i] = (unsigned char)(rnd() >> 7);
  ASSERT_EQ_INT(ibpt_msg_scene_encode(H64, blob, blen, &fr[n++]), 0);
  free(blob);
  ibpt_msg_assign_t a = {0};
  a.assignment = 1;
  a.job = 1;
  memcpy(a.scene, H64, 65);
  a.sample_count = 16;
  a.width = a.height = 4;
  a.max_depth = 8;
  a.n_pt = 1;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&a, &fr[n++]), 0);
  ibpt_msg_result_t res = {0};
  res.assignment = 1;
  res.job = 1;
  res.sample_count = 16;
  res.width = res.height = 4;
  float rgb[48];
  for (int i = 0; i < 48; i++) rgb[i] = (float)i;
  ASSERT_EQ_INT(ibpt_msg_result_encode(&res, rgb, &fr[n++]), 0);
  ibpt_msg_heartbeat_t *hb = calloc(1, sizeof(*hb));
  ASSERT(hb != NULL);
  hb->time_ms = 99;
  ASSERT_EQ_INT(ibpt_msg_heartbeat_encode(hb, &fr[n++]), 0);
  free(hb);
  ASSERT_EQ_INT(ibpt_msg_cancel_encode(1, 1, &fr[n++]), 0);
  ASSERT_EQ_INT(ibpt_msg_device_failed_encode(1, 1, "lost", &fr[n++]), 0);
  ASSERT_EQ_INT(ibpt_msg_text_encode(IBPT_MSG_BYE, "bye", &fr[n++]), 0);
  ASSERT_EQ_INT(ibpt_msg_text_encode(IBPT_MSG_ERROR, "err", &fr[n++]), 0);
  ASSERT_EQ_INT(ibpt_msg_text_encode(IBPT_MSG_BYE, "again", &fr[n++]), 0);
  size_t total = 0;
  for (size_t i = 0; i < n; i++) total += fr[i].len;
  stream->base = malloc(total);
  ASSERT(stream->base != NULL);
  stream->len = 0;
  for (size_t i = 0; i < n; i++) {
    memcpy(stream->base + stream->len, fr[i].base, fr[i].len);
    stream->len += fr[i].len;
    sizes[i] = fr[i].len;
    free(fr[i].base);
  }
  return n;
}

/* Feeds `s` in pieces given by `mode` (0 whole, 1 bytes, 2 random) and
 * checks the frames against `ref` and the buffer bound. */
static void feed_stream(const ibpt_buf_t *s, const size_t *sizes, size_t nframes, int mode,
                        collect_t *c) {
  memset(c, 0, sizeof(*c));
  c->fail_at = -1;
  ibpt_frame_reader_t *r = ibpt_frame_reader_new(NULL, collect_cb, c);
  ASSERT(r != NULL);
  c->r = r;
  ibpt_diag_t diag;
  size_t off = 0, frame = 0, frame_end = sizes[0];
  while (off < s->len) {
    size_t piece = mode == 0 ? s->len : mode == 1 ? 1 : 1 + rnd() % (rnd() % 2 ? 40 : 300000);
    if (piece > s->len - off) piece = s->len - off;
    ASSERT_EQ_INT(ibpt_frame_reader_feed(r, s->base + off, piece, &diag), 0);
    off += piece;
    while (frame < nframes && off >= frame_end) {
      frame++;
      if (frame < nframes) frame_end += sizes[frame];
    }
    /* What is held is the start of the current frame, never more. */
    size_t held = ibpt_frame_reader_buffered(r);
    ASSERT(frame < nframes || held == 0);
    if (frame < nframes) {
      ASSERT(held < sizes[frame]);
      ASSERT_EQ_INT(held, sizes[frame] - (frame_end - off));
    }
  }
  ASSERT_EQ_INT(ibpt_frame_reader_buffered(r), 0);
  ibpt_frame_reader_free(r);
  c->r = NULL;
}

static void test_reader_splits(void) {
  ibpt_buf_t s;
  size_t sizes[16];
  size_t n = build_stream(&s, sizes);
  size_t largest = 0;
  for (size_t i = 0; i < n; i++) largest = sizes[i] > largest ? sizes[i] : largest;
  ASSERT(largest > (1u << 20));
  collect_t ref;
  feed_stream(&s, sizes, n, 0, &ref);
  ASSERT_EQ_INT(ref.n, n);
  /* The reference agrees with ibpt_frame_parse frame by frame. */
  size_t off = 0;
  for (size_t i = 0; i < n; i++) {
    ibpt_frame_t f;
    ibpt_diag_t diag;
    ASSERT_EQ_INT(ibpt_frame_parse(s.base + off, s.len - off, NULL, &f, &diag), sizes[i]);
    ASSERT_EQ_INT(ref.recs[i].type, f.type);
    ASSERT_EQ_INT(ref.recs[i].type, i == n - 1 ? IBPT_MSG_BYE : i + 1);
    ASSERT(memcmp(ref.recs[i].bytes, f.header, f.header_len) == 0);
    off += sizes[i];
  }
  int runs = 0;
  for (int mode = 1; mode <= 2; mode++) {
    for (int rep = 0; rep < (mode == 1 ? 1 : 8); rep++) {
      collect_t c;
      feed_stream(&s, sizes, n, mode, &c);
      ASSERT_EQ_INT(c.n, ref.n);
      for (size_t i = 0; i < n; i++) {
        ASSERT_EQ_INT(c.recs[i].type, ref.recs[i].type);
        ASSERT_EQ_INT(c.recs[i].header_len, ref.recs[i].header_len);
        ASSERT(c.recs[i].payload_len == ref.recs[i].payload_len);
        ASSERT(memcmp(c.recs[i].bytes, ref.recs[i].bytes,
                      c.recs[i].header_len + c.recs[i].payload_len) == 0);
      }
      /* During a callback the reader holds at most the frame delivered. */
      ASSERT(c.max_buffered_in_cb <= largest);
      collect_free(&c);
      runs++;
    }
  }
  ASSERT_EQ_INT(runs, 9);
  collect_free(&ref);
  free(s.base);
}

static void test_reader_callback_error(void) {
  ibpt_buf_t s;
  size_t sizes[16];
  size_t n = build_stream(&s, sizes);
  ASSERT(n >= 3);
  for (int mode = 0; mode < 2; mode++) {
    collect_t c;
    memset(&c, 0, sizeof(c));
    c.fail_at = 1;
    ibpt_frame_reader_t *r = ibpt_frame_reader_new(NULL, collect_cb, &c);
    ASSERT(r != NULL);
    ibpt_diag_t diag;
    int rc = 0;
    size_t off = 0;
    if (mode == 0) {
      rc = ibpt_frame_reader_feed(r, s.base, s.len, &diag);
    } else {
      while (off < s.len && rc == 0) rc = ibpt_frame_reader_feed(r, s.base + off++, 1, &diag);
      ASSERT_EQ_INT(off, sizes[0] + sizes[1]); /* stopped at the second frame's last byte */
    }
    ASSERT_EQ_INT(rc, -77);
    ASSERT_EQ_INT(c.calls, 2); /* the first frame, then the refused one: nothing after */
    ASSERT_EQ_INT(c.n, 1);
    ASSERT_EQ_INT(ibpt_frame_reader_buffered(r), 0);
    /* The stream stays failed. */
    ASSERT_EQ_INT(ibpt_frame_reader_feed(r, s.base, s.len, &diag), -77);
    ASSERT_STR_CONTAINS(diag.msg, "already failed");
    ASSERT_EQ_INT(c.calls, 2);
    ibpt_frame_reader_free(r);
    collect_free(&c);
  }
  /* Freeing a reader that holds a partial frame releases it. */
  collect_t c;
  memset(&c, 0, sizeof(c));
  c.fail_at = -1;
  ibpt_frame_reader_t *r = ibpt_frame_reader_new(NULL, collect_cb, &c);
  ibpt_diag_t diag;
  ASSERT_EQ_INT(ibpt_frame_reader_feed(r, s.base, sizes[0] + sizes[1] + sizes[2] + 1000, &diag), 0);
  ASSERT_EQ_INT(c.n, 3);
  ASSERT_EQ_INT(ibpt_frame_reader_buffered(r), 1000);
  ibpt_frame_reader_free(r);
  ibpt_frame_reader_free(NULL);
  collect_free(&c);
  free(s.base);
}

/* The head callback (ibpt_frame_reader_set_head_cb): a global so that the
 * callback sees the collector too. */
static struct {
  int heads;           /* calls */
  int fail;            /* answer a SCENE with -78 instead of skipping it */
  uint64_t head_plen;  /* the payload_len the last call saw */
  collect_t *c;
} g_head;

static int head_cb(void *user, const ibpt_frame_t *f) {
  (void)user;
  g_head.heads++;
  ASSERT(f->payload == NULL && f->payload_len > 0);
  ASSERT(f->header_len >= 2 && f->header[0] == '{' && f->header[f->header_len - 1] == '}');
  g_head.head_plen = f->payload_len;
  /* No payload byte is held when the headers are judged. */
  ASSERT(ibpt_frame_reader_buffered(g_head.c->r) <= IBPT_WIRE_FRAME_HEADER + f->header_len);
  if (f->type != IBPT_MSG_SCENE) return 0;
  return g_head.fail ? -78 : IBPT_FRAME_SKIP;
}

/* A reader with a head callback that skips the SCENE: every other frame
 * arrives as without it, whatever the split, the SCENE's payload is never
 * held (and on_frame not called for it), and a negative answer fails the
 * stream before its payload. */
static void test_reader_head(void) {
  ibpt_buf_t s;
  size_t sizes[16];
  size_t n = build_stream(&s, sizes);
  collect_t ref;
  feed_stream(&s, sizes, n, 0, &ref);
  size_t scene = n;
  for (size_t i = 0; i < n; i++)
    if (ref.recs[i].type == IBPT_MSG_SCENE) scene = i;
  ASSERT(scene < n && sizes[scene] > (1u << 20));
  size_t scene_off = 0, payloads = 0;
  for (size_t i = 0; i < scene; i++) scene_off += sizes[i];
  for (size_t i = 0; i < n; i++) payloads += ref.recs[i].payload_len > 0;
  size_t scene_head = IBPT_WIRE_FRAME_HEADER + ref.recs[scene].header_len;
  for (int mode = 0; mode <= 2; mode++) {
    for (int rep = 0; rep < (mode == 2 ? 8 : 1); rep++) {
      collect_t c;
      memset(&c, 0, sizeof(c));
      c.fail_at = -1;
      ibpt_frame_reader_t *r = ibpt_frame_reader_new(NULL, collect_cb, &c);
      ASSERT(r != NULL);
      ibpt_frame_reader_set_head_cb(r, head_cb);
      c.r = r;
      memset(&g_head, 0, sizeof(g_head));
      g_head.c = &c;
      ibpt_diag_t diag;
      size_t off = 0, held_in_scene = 0;
      while (off < s.len) {
        size_t piece = mode == 0 ? s.len : mode == 1 ? 1 : 1 + rnd() % (rnd() % 2 ? 40 : 300000);
        if (piece > s.len - off) piece = s.len - off;
        ASSERT_EQ_INT(ibpt_frame_reader_feed(r, s.base + off, piece, &diag), 0);
        off += piece;
        if (off > scene_off && off < scene_off + sizes[scene]) {
          size_t held = ibpt_frame_reader_buffered(r);
          if (held > held_in_scene) held_in_scene = held;
        }
      }
      ASSERT(held_in_scene <= scene_head);
      ASSERT_EQ_INT(ibpt_frame_reader_buffered(r), 0);
      ASSERT_EQ_INT(g_head.heads, (int)payloads);
      ASSERT_EQ_INT(c.n, n - 1);
      for (size_t i = 0, k = 0; i < n; i++) {
        if (i == scene) continue;
        ASSERT_EQ_INT(c.recs[k].type, ref.recs[i].type);
        ASSERT(c.recs[k].payload_len == ref.recs[i].payload_len);
        ASSERT(memcmp(c.recs[k].bytes, ref.recs[i].bytes, ref.recs[i].header_len + ref.recs[i].payload_len) == 0);
        k++;
      }
      ibpt_frame_reader_free(r);
      collect_free(&c);
    }
  }
  /* Refused at its headers: the error, before any payload byte. */
  for (int mode = 0; mode <= 1; mode++) {
    collect_t c;
    memset(&c, 0, sizeof(c));
    c.fail_at = -1;
    ibpt_frame_reader_t *r = ibpt_frame_reader_new(NULL, collect_cb, &c);
    ibpt_frame_reader_set_head_cb(r, head_cb);
    c.r = r;
    memset(&g_head, 0, sizeof(g_head));
    g_head.c = &c;
    g_head.fail = 1;
    ibpt_diag_t diag;
    int rc = 0;
    size_t off = 0;
    if (mode == 0) {
      rc = ibpt_frame_reader_feed(r, s.base, s.len, &diag);
    } else {
      while (off < s.len && rc == 0) rc = ibpt_frame_reader_feed(r, s.base + off++, 1, &diag);
      ASSERT_EQ_INT(off, scene_off + scene_head); /* stopped at the JSON header's last byte */
    }
    ASSERT_EQ_INT(rc, -78);
    ASSERT_EQ_INT(c.n, scene);
    ASSERT(g_head.head_plen == ref.recs[scene].payload_len);
    ASSERT_EQ_INT(ibpt_frame_reader_buffered(r), 0);
    ibpt_frame_reader_free(r);
    collect_free(&c);
  }
  collect_free(&ref);
  free(s.base);
}

/* ---- The table of malformed frames ---- */

/* What a case changes in an otherwise well-formed frame. */
enum {
  K_DECODE,   /* the frame is well formed; the message decoder refuses it */
  K_DIRECT,   /* the JSON is handed to the decoder in a frame built by hand */
  K_MAGIC,    /* bytes 0..3 = arg */
  K_VERSION,  /* bytes 4..5 = arg */
  K_TYPE,     /* bytes 6..7 = arg */
  K_HLEN,     /* bytes 8..11 = arg, and nothing follows the fixed header */
  K_RESERVED, /* bytes 12..15 = arg */
  K_PLEN,     /* bytes 16..23 = arg, and nothing follows the fixed header */
  K_RAW       /* the JSON bytes follow a fixed header built for them, unchecked */
};

/* Payloads for SCENE and RESULT cases. */
enum { P_NONE, P_Z48, P_Z40, P_GARBAGE, P_TRUNC, P_NOSIZE, P_TRAIL };

typedef struct {
  const char *name;
  int kind;
  uint16_t type;
  const char *json; /* ' for "; a leading '@' names a generated header */
  uint64_t arg;
  int payload;
  int expect;
  const char *msg;
} bad_t;

#define RES_OK "'assignment':'1','job':'2','device':0,'technique':'lt','sample_begin':0,"
#define RES_OK2 "'sample_count':1,'rays':10,'seconds':0.5"
#define ASG_A "'assignment':'1','job':'2','device':0,'technique':'pt','scene':'" H64 "',"
#define ASG_B "'sample_begin':0,'seed':7,'width':8,'height':8,'max_depth':5,'rr_depth':3,"

static const bad_t bad_cases[] = {
    /* The fixed header: refused after 24 bytes. */
    {"bad magic", K_MAGIC, IBPT_MSG_BYE, "{'reason':'x'}", 0x50545448u /* "HTTP" */, P_NONE,
     IBPT_EPARSE, "magic bytes 48"},
    {"version 2", K_VERSION, IBPT_MSG_BYE, "{'reason':'x'}", 2, P_NONE, IBPT_EPARSE,
     "version 2 is not supported"},
    {"type 0", K_TYPE, IBPT_MSG_BYE, "{'reason':'x'}", 0, P_NONE, IBPT_EPARSE,
     "type 0 is not a known"},
    {"type 99", K_TYPE, IBPT_MSG_BYE, "{'reason':'x'}", 99, P_NONE, IBPT_EPARSE,
     "type 99 is not a known"},
    {"type 12 (one past the end)", K_TYPE, IBPT_MSG_BYE, "{'reason':'x'}", 12, P_NONE,
     IBPT_EPARSE, "type 12"},
    {"reserved != 0", K_RESERVED, IBPT_MSG_BYE, "{'reason':'x'}", 0x100, P_NONE, IBPT_EPARSE,
     "reserved field is 0x00000100"},
    {"header_len 0", K_HLEN, IBPT_MSG_BYE, "{}", 0, P_NONE, IBPT_EPARSE, "header_len 0 is below"},
    {"header_len 1", K_HLEN, IBPT_MSG_BYE, "{}", 1, P_NONE, IBPT_EPARSE, "header_len 1 is below"},
    {"header_len one over the cap", K_HLEN, IBPT_MSG_BYE, "{}", 65537, P_NONE, IBPT_ETOOBIG,
     "header_len 65537 exceeds the cap of 65536"},
    {"header_len 0xFFFFFFFF", K_HLEN, IBPT_MSG_BYE, "{}", 0xFFFFFFFFu, P_NONE, IBPT_ETOOBIG,
     "header_len 4294967295 exceeds"},
    {"payload on a HELLO", K_PLEN, IBPT_MSG_HELLO, "{}", 5, P_NONE, IBPT_EPARSE,
     "payload_len 5 on a HELLO frame"},
    {"payload on a BYE", K_PLEN, IBPT_MSG_BYE, "{}", 1, P_NONE, IBPT_EPARSE,
     "payload_len 1 on a BYE frame"},
    {"scene payload 2^40", K_PLEN, IBPT_MSG_SCENE, "{}", 1ull << 40, P_NONE, IBPT_ETOOBIG,
     "payload_len 1099511627776 exceeds the cap of 1073741824 bytes for SCENE"},
    {"scene payload one over the cap", K_PLEN, IBPT_MSG_SCENE, "{}", (1ull << 30) + 1, P_NONE,
     IBPT_ETOOBIG, "for SCENE"},
    {"result payload 2^64-1", K_PLEN, IBPT_MSG_RESULT, "{}", UINT64_MAX, P_NONE, IBPT_ETOOBIG,
     "payload_len 18446744073709551615 exceeds the cap of 1073741824 bytes for RESULT"},
    /* The JSON header. */
    {"header not starting with '{'", K_RAW, IBPT_MSG_BYE, " {'reason':'x'}", 0, P_NONE,
     IBPT_EPARSE, "starts with byte 0x20, not '{'"},
    {"header is a JSON array", K_RAW, IBPT_MSG_BYE, "['reason']", 0, P_NONE, IBPT_EPARSE,
     "starts with byte 0x5b"},
    {"JSON array root (decoder)", K_DIRECT, IBPT_MSG_BYE, "['reason','x']", 0, P_NONE,
     IBPT_EPARSE, "BYE: the JSON header is not an object"},
    {"invalid JSON", K_DECODE, IBPT_MSG_BYE, "{'reason':}", 0, P_NONE, IBPT_EPARSE,
     "BYE: the header is not valid JSON"},
    {"unterminated JSON", K_DECODE, IBPT_MSG_BYE, "{'reason':'x'", 0, P_NONE, IBPT_EPARSE,
     "not valid JSON"},
    {"trailing bytes after the object", K_DECODE, IBPT_MSG_BYE, "{'reason':'x'} {}", 0, P_NONE,
     IBPT_EPARSE, "bytes follow the JSON header's object (at byte 15)"},
    {"NUL inside the header", K_DECODE, IBPT_MSG_BYE, "@nul", 0, P_NONE, IBPT_EPARSE,
     "bytes follow"},
    {"missing required key", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'n_pt':1,'n_lt':0}", 0, P_NONE, IBPT_EPARSE,
     "ASSIGN: key \"sample_count\": is missing"},
    {"wrong type (string for number)", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A "'sample_begin':0,'seed':7,'width':'8','height':8,'max_depth':5,'rr_depth':3,"
     "'sample_count':1,'n_pt':1,'n_lt':0}",
     0, P_NONE, IBPT_EPARSE, "ASSIGN: key \"width\": must be an integer in 1..16384"},
    {"negative number", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A "'sample_begin':0,'seed':-1,'width':8,'height':8,'max_depth':5,'rr_depth':3,"
     "'sample_count':1,'n_pt':1,'n_lt':0}",
     0, P_NONE, IBPT_EPARSE, "ASSIGN: key \"seed\": must be an integer in 0..4294967295"},
    {"1.5 for an integer", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'sample_count':1.5,'n_pt':1,'n_lt':0}", 0, P_NONE, IBPT_EPARSE,
     "ASSIGN: key \"sample_count\": must be an integer in 1..4294967295"},
    {"uint32 overflow", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A "'sample_begin':4294967296,'seed':7,'width':8,'height':8,'max_depth':5,"
     "'rr_depth':3,'sample_count':1,'n_pt':1,'n_lt':0}",
     0, P_NONE, IBPT_EPARSE, "key \"sample_begin\": must be an integer in 0..4294967295"},
    {"boolean for a number", K_DECODE, IBPT_MSG_WELCOME,
     "{'worker_id':'1','heartbeat_ms':true}", 0, P_NONE, IBPT_EPARSE,
     "WELCOME: key \"heartbeat_ms\": must be an integer"},
    {"pt_boost 0", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'sample_count':1,'n_pt':1,'n_lt':1,'pt_boost':0}", 0, P_NONE, IBPT_EPARSE,
     "ASSIGN: key \"pt_boost\": must be an integer in 1..16"},
    {"pt_boost over the cap", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'sample_count':1,'n_pt':1,'n_lt':1,'pt_boost':17}", 0, P_NONE, IBPT_EPARSE,
     "ASSIGN: key \"pt_boost\": must be an integer in 1..16"},
    {"pt_boost a string", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'sample_count':1,'n_pt':1,'n_lt':1,'pt_boost':'4'}", 0, P_NONE, IBPT_EPARSE,
     "ASSIGN: key \"pt_boost\": must be an integer"},
    {"HELLO pt_boost_max over the cap", K_DECODE, IBPT_MSG_HELLO,
     "{'name':'w','token':'t','protocol':1,'devices':[],'scenes':[],'pt_boost_max':99}", 0, P_NONE,
     IBPT_EPARSE, "HELLO: key \"pt_boost_max\": must be an integer in 1..16"},
    {"HELLO pt_map 0", K_DECODE, IBPT_MSG_HELLO,
     "{'name':'w','token':'t','protocol':1,'devices':[],'scenes':[],'pt_map':0}", 0, P_NONE,
     IBPT_EPARSE, "HELLO: key \"pt_map\": must be an integer in 1..255"},
    {"sample_count 0", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'sample_count':0,'n_pt':1,'n_lt':0}", 0, P_NONE, IBPT_EPARSE,
     "key \"sample_count\": must be an integer in 1..4294967295"},
    {"max_depth 0", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A "'sample_begin':0,'seed':7,'width':8,'height':8,'max_depth':0,'rr_depth':3,"
     "'sample_count':1,'n_pt':1,'n_lt':0}",
     0, P_NONE, IBPT_EPARSE, "key \"max_depth\": must be an integer in 1..4294967295"},
    {"ASSIGN width 16385", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A "'sample_begin':0,'seed':7,'width':16385,'height':8,'max_depth':5,'rr_depth':3,"
     "'sample_count':1,'n_pt':1,'n_lt':0}",
     0, P_NONE, IBPT_EPARSE, "key \"width\": must be an integer in 1..16384"},
    {"id \"-1\"", K_DECODE, IBPT_MSG_CANCEL, "{'job':'-1'}", 0, P_NONE, IBPT_EPARSE,
     "CANCEL: key \"job\": must be a decimal string of an unsigned 64-bit number"},
    {"id \"+1\"", K_DECODE, IBPT_MSG_CANCEL, "{'job':'+1'}", 0, P_NONE, IBPT_EPARSE,
     "key \"job\": must be a decimal string"},
    {"id \"\"", K_DECODE, IBPT_MSG_CANCEL, "{'job':''}", 0, P_NONE, IBPT_EPARSE,
     "key \"job\": must be a decimal string"},
    {"id \"18446744073709551616\" (overflow)", K_DECODE, IBPT_MSG_CANCEL,
     "{'job':'18446744073709551616'}", 0, P_NONE, IBPT_EPARSE,
     "key \"job\": must be a decimal string"},
    {"id of 21 digits", K_DECODE, IBPT_MSG_CANCEL, "{'job':'000000000000000000001'}", 0, P_NONE,
     IBPT_EPARSE, "key \"job\": must be a decimal string"},
    {"id as a number", K_DECODE, IBPT_MSG_CANCEL, "{'job':12}", 0, P_NONE, IBPT_EPARSE,
     "key \"job\": must be a decimal string"},
    {"optional id bad", K_DECODE, IBPT_MSG_CANCEL, "{'job':'1','assignment':'1 '}", 0, P_NONE,
     IBPT_EPARSE, "key \"assignment\": must be a decimal string"},
    {"worker id not decimal", K_DECODE, IBPT_MSG_WELCOME, "{'worker_id':'w1','heartbeat_ms':5}",
     0, P_NONE, IBPT_EPARSE, "WELCOME: key \"worker_id\": must be a decimal string"},
    {"scene hash of 63 chars", K_DECODE, IBPT_MSG_SCENE_REQ,
     "{'scene':'0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcde'}", 0, P_NONE,
     IBPT_EPARSE, "SCENE_REQ: key \"scene\": must be 64 lowercase hex digits"},
    {"scene hash of 65 chars", K_DECODE, IBPT_MSG_SCENE_REQ, "{'scene':'" H64 "0'}", 0, P_NONE,
     IBPT_EPARSE, "key \"scene\": must be 64 lowercase hex digits"},
    {"scene hash uppercase", K_DECODE, IBPT_MSG_SCENE_REQ,
     "{'scene':'0123456789ABCDEF0123456789abcdef0123456789abcdef0123456789abcdef'}", 0, P_NONE,
     IBPT_EPARSE, "key \"scene\": must be 64 lowercase hex digits"},
    {"scene hash non-hex", K_DECODE, IBPT_MSG_SCENE_REQ,
     "{'scene':'0123456789abcdeg0123456789abcdef0123456789abcdef0123456789abcdef'}", 0, P_NONE,
     IBPT_EPARSE, "key \"scene\": must be 64 lowercase hex digits"},
    {"technique \"bdpt\"", K_DECODE, IBPT_MSG_ASSIGN,
     "{'assignment':'1','job':'2','device':0,'technique':'bdpt','scene':'" H64 "'," ASG_B
     "'sample_count':1,'n_pt':1,'n_lt':0}",
     0, P_NONE, IBPT_EPARSE, "ASSIGN: key \"technique\": must be \"pt\" or \"lt\""},
    {"name longer than its buffer", K_DECODE, IBPT_MSG_HELLO, "@name128", 0, P_NONE, IBPT_EPARSE,
     "HELLO: key \"name\": is 128 bytes long, longer than the 127 allowed"},
    {"65 devices", K_DECODE, IBPT_MSG_HELLO, "@devices65", 0, P_NONE, IBPT_EPARSE,
     "HELLO: key \"devices\": has 65 entries, more than the 64 allowed"},
    {"65 scenes", K_DECODE, IBPT_MSG_HELLO, "@scenes65", 0, P_NONE, IBPT_EPARSE,
     "HELLO: key \"scenes\": has 65 entries"},
    {"device type \"tpu\"", K_DECODE, IBPT_MSG_HELLO,
     "{'name':'n','token':'t','protocol':1,'scenes':[],'devices':[{'index':0,'name':'d',"
     "'vendor':'v','type':'tpu','compute_units':1,'memory':1}]}",
     0, P_NONE, IBPT_EPARSE, "key \"devices[0].type\": must be \"gpu\", \"cpu\" or \"other\""},
    {"device entry not an object", K_DECODE, IBPT_MSG_HELLO,
     "{'name':'n','token':'t','protocol':1,'scenes':[],'devices':[7]}", 0, P_NONE, IBPT_EPARSE,
     "key \"devices[0]\": must be an object"},
    {"devices not an array", K_DECODE, IBPT_MSG_HELLO,
     "{'name':'n','token':'t','protocol':1,'scenes':[],'devices':{}}", 0, P_NONE, IBPT_EPARSE,
     "key \"devices\": must be an array"},
    {"reason longer than its buffer", K_DECODE, IBPT_MSG_ERROR, "@message512", 0, P_NONE,
     IBPT_EPARSE, "ERROR: key \"message\": is 512 bytes long, longer than the 511 allowed"},
    {"NaN via 1e999", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'sample_count':1,'n_pt':1e999,'n_lt':0}", 0, P_NONE, IBPT_EPARSE,
     "ASSIGN: key \"n_pt\": must be a finite number"},
    {"n_lt negative", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'sample_count':1,'n_pt':1,'n_lt':-0.5}", 0, P_NONE, IBPT_EPARSE,
     "key \"n_lt\": must be a finite number"},
    {"n_pt past the float range", K_DECODE, IBPT_MSG_ASSIGN,
     "{" ASG_A ASG_B "'sample_count':1,'n_pt':1e39,'n_lt':0}", 0, P_NONE, IBPT_EPARSE,
     "key \"n_pt\": must be a finite number"},
    {"heartbeat state \"asleep\"", K_DECODE, IBPT_MSG_HEARTBEAT,
     "{'time_ms':1,'devices':[{'index':0,'state':'asleep','samples_per_second':1}]}", 0, P_NONE,
     IBPT_EPARSE, "HEARTBEAT: key \"devices[0].state\": must be \"idle\", \"busy\" or"},
    {"heartbeat rate 1e999", K_DECODE, IBPT_MSG_HEARTBEAT,
     "{'time_ms':1,'devices':[{'index':0,'state':'busy','samples_per_second':-1e999}]}", 0,
     P_NONE, IBPT_EPARSE, "key \"devices[0].samples_per_second\": must be a finite number"},
    {"time_ms past 2^53", K_DECODE, IBPT_MSG_HEARTBEAT, "{'time_ms':9007199254740994}", 0,
     P_NONE, IBPT_EPARSE, "key \"time_ms\": must be an integer in 0..9007199254740992"},
    {"device_failed reason a number", K_DECODE, IBPT_MSG_DEVICE_FAILED,
     "{'device':1,'reason':5}", 0, P_NONE, IBPT_EPARSE,
     "DEVICE_FAILED: key \"reason\": must be a string"},
    {"BYE without reason", K_DECODE, IBPT_MSG_BYE, "{'message':'x'}", 0, P_NONE, IBPT_EPARSE,
     "BYE: key \"reason\": is missing"},
    {"SCENE raw_size missing", K_DECODE, IBPT_MSG_SCENE, "{'scene':'" H64 "'}", 0, P_Z48,
     IBPT_EPARSE, "SCENE: key \"raw_size\": is missing"},
    {"RESULT raw_size mismatch", K_DECODE, IBPT_MSG_RESULT,
     "{" RES_OK RES_OK2 ",'width':2,'height':2,'raw_size':100}", 0, P_Z48, IBPT_EPARSE,
     "RESULT: key \"raw_size\": is 100 but width*height*12 is 48"},
    {"RESULT width 0", K_DECODE, IBPT_MSG_RESULT,
     "{" RES_OK RES_OK2 ",'width':0,'height':2,'raw_size':0}", 0, P_Z48, IBPT_EPARSE,
     "RESULT: key \"width\": must be an integer in 1..16384"},
    {"RESULT sample_count 0", K_DECODE, IBPT_MSG_RESULT,
     "{" RES_OK "'sample_count':0,'rays':10,'seconds':0.5,'width':2,'height':2,'raw_size':48}",
     0, P_Z48, IBPT_EPARSE, "RESULT: key \"sample_count\": must be an integer in 1..4294967295"},
    {"RESULT seconds negative", K_DECODE, IBPT_MSG_RESULT,
     "{" RES_OK "'sample_count':1,'rays':10,'seconds':-1,'width':2,'height':2,'raw_size':48}", 0,
     P_Z48, IBPT_EPARSE, "RESULT: key \"seconds\": must be a finite number"},
    /* Payloads, as the caller decompresses them with the header's raw_size. */
    {"zstd content size differs from raw_size", K_DECODE, IBPT_MSG_RESULT,
     "{" RES_OK RES_OK2 ",'width':2,'height':2,'raw_size':48}", 0, P_Z40, IBPT_EFORMAT,
     "zstd: the frame holds 40 bytes but raw_size says 48"},
    {"zstd garbage", K_DECODE, IBPT_MSG_SCENE, "{'scene':'" H64 "','raw_size':48}", 0,
     P_GARBAGE, IBPT_EFORMAT, "zstd: the payload is not a zstd frame"},
    {"truncated zstd", K_DECODE, IBPT_MSG_SCENE, "{'scene':'" H64 "','raw_size':48}", 0, P_TRUNC,
     IBPT_EFORMAT, "zstd: the frame is truncated or corrupt"},
    {"zstd without a content size", K_DECODE, IBPT_MSG_SCENE, "{'scene':'" H64 "','raw_size':3}",
     0, P_NOSIZE, IBPT_EFORMAT, "does not record its content size"},
    {"zstd with trailing bytes", K_DECODE, IBPT_MSG_SCENE, "{'scene':'" H64 "','raw_size':48}", 0,
     P_TRAIL, IBPT_EFORMAT, "4 bytes follow the frame's"},
    {"empty scene payload", K_DECODE, IBPT_MSG_SCENE, "{'scene':'" H64 "','raw_size':48}", 0,
     P_NONE, IBPT_EFORMAT, "zstd: the payload is empty"},
    {"scene raw_size over the cap", K_DECODE, IBPT_MSG_SCENE,
     "{'scene':'" H64 "','raw_size':2147483649}", 0, P_Z48, IBPT_ETOOBIG,
     "zstd: raw_size 2147483649 exceeds the cap of 2147483648 bytes"},
};

/* Expands a generated header name into its JSON (malloc'ed, with "). */
static char *make_json(const char *spec, size_t *len) {
  size_t cap = 64 * 1024;
  char *s = malloc(cap);
  ASSERT(s != NULL);
  size_t n = 0;
  if (strcmp(spec, "@name128") == 0) {
    n = (size_t)snprintf(s, cap, "{\"name\":\"");
    memset(s + n, 'n', 128);
    n += 128;
    n += (size_t)snprintf(s + n, cap - n,
                          "\",\"token\":\"t\",\"protocol\":1,\"devices\":[],\"scenes\":[]}");
  } else if (strcmp(spec, "@message512") == 0) {
    n = (size_t)snprintf(s, cap, "{\"message\":\"");
    memset(s + n, 'm', 512);
    n += 512;
    n += (size_t)snprintf(s + n, cap - n, "\"}");
  } else if (strcmp(spec, "@devices65") == 0) {
    n = (size_t)snprintf(s, cap, "{\"name\":\"n\",\"token\":\"t\",\"protocol\":1,\"scenes\":[],"
                                 "\"devices\":[");
    for (int i = 0; i < 65; i++)
      n += (size_t)snprintf(s + n, cap - n,
                            "%s{\"index\":%d,\"name\":\"d\",\"vendor\":\"v\",\"type\":\"cpu\","
                            "\"compute_units\":1,\"memory\":1}",
                            i ? "," : "", i);
    n += (size_t)snprintf(s + n, cap - n, "]}");
  } else if (strcmp(spec, "@scenes65") == 0) {
    n = (size_t)snprintf(s, cap, "{\"name\":\"n\",\"token\":\"t\",\"protocol\":1,\"devices\":[],"
                                 "\"scenes\":[");
    for (int i = 0; i < 65; i++) n += (size_t)snprintf(s + n, cap - n, "%s\"" H64 "\"", i ? "," : "");
    n += (size_t)snprintf(s + n, cap - n, "]}");
  } else if (strcmp(spec, "@nul") == 0) {
    memcpy(s, "{\"reason\":\"x\"}\0{}", 17);
    n = 17;
  } else {
    free(s);
    s = dq(spec);
    n = strlen(s);
  }
  ASSERT(n < cap);
  *len = n;
  return s;
}

static ibpt_buf_t make_payload(int kind) {
  ibpt_buf_t p = {NULL, 0};
  unsigned char raw[48];
  for (int i = 0; i < 48; i++) raw[i] = (unsigned char)(i * 37 + 1);
  switch (kind) {
  case P_NONE:
    break;
  case P_Z48:
  case P_TRUNC:
  case P_TRAIL:
    ASSERT_EQ_INT(ibpt_zstd_compress(raw, 48, 3, &p), 0);
    if (kind == P_TRUNC) p.len -= 3;
    if (kind == P_TRAIL) {
      p.base = realloc(p.base, p.len + 4);
      ASSERT(p.base != NULL);
      memcpy(p.base + p.len, "\x28\xb5\x2f\xfd", 4);
      p.len += 4;
    }
    break;
  case P_Z40:
    ASSERT_EQ_INT(ibpt_zstd_compress(raw, 40, 3, &p), 0);
    break;
  case P_GARBAGE:
    p.base = malloc(16);
    ASSERT(p.base != NULL);
    memcpy(p.base, "this is not zstd", 16);
    p.len = 16;
    break;
  case P_NOSIZE: {
    /* A zstd frame by hand: magic, a frame header descriptor without a
     * content size (a 1 KiB window instead), one raw last block "abc". */
    static const unsigned char z[] = {0x28, 0xb5, 0x2f, 0xfd, 0x00, 0x00, 0x19, 0x00, 0x00,
                                      'a',  'b',  'c'};
    p.base = malloc(sizeof(z));
    ASSERT(p.base != NULL);
    memcpy(p.base, z, sizeof(z));
    p.len = sizeof(z);
    break;
  }
  }
  return p;
}

/* Decodes a frame as its type says, and decompresses a SCENE's or
 * RESULT's payload with the header's raw_size: what a peer does. */
static int decode_any(const ibpt_frame_t *f, ibpt_diag_t *diag) {
  ibpt_wire_limits_t lim;
  ibpt_wire_limits_default(&lim);
  int rc = IBPT_EINVAL;
  switch (f->type) {
  case IBPT_MSG_HELLO: {
    ibpt_msg_hello_t *m = malloc(sizeof(*m));
    ASSERT(m != NULL);
    rc = ibpt_msg_hello_decode(f, m, diag);
    free(m);
    break;
  }
  case IBPT_MSG_WELCOME: {
    char id[32];
    uint32_t hb;
    rc = ibpt_msg_welcome_decode(f, id, &hb, diag);
    break;
  }
  case IBPT_MSG_SCENE_REQ: {
    char s[65];
    rc = ibpt_msg_scene_req_decode(f, s, diag);
    break;
  }
  case IBPT_MSG_SCENE: {
    char s[65];
    uint64_t raw;
    rc = ibpt_msg_scene_decode(f, s, &raw, diag);
    if (rc == 0) {
      void *out;
      rc = ibpt_zstd_decompress(f->payload, f->payload_len, raw, lim.max_scene_raw, &out, diag);
      if (rc == 0) free(out);
    }
    break;
  }
  case IBPT_MSG_ASSIGN: {
    ibpt_msg_assign_t m;
    rc = ibpt_msg_assign_decode(f, &m, diag);
    break;
  }
  case IBPT_MSG_RESULT: {
    ibpt_msg_result_t m;
    rc = ibpt_msg_result_decode(f, &m, diag);
    if (rc == 0) {
      void *out;
      rc = ibpt_zstd_decompress(f->payload, f->payload_len, m.raw_size, lim.max_result_raw, &out,
                                diag);
      if (rc == 0) free(out);
    }
    break;
  }
  case IBPT_MSG_HEARTBEAT: {
    ibpt_msg_heartbeat_t *m = malloc(sizeof(*m));
    ASSERT(m != NULL);
    rc = ibpt_msg_heartbeat_decode(f, m, diag);
    free(m);
    break;
  }
  case IBPT_MSG_CANCEL: {
    uint64_t j, a;
    rc = ibpt_msg_cancel_decode(f, &j, &a, diag);
    break;
  }
  case IBPT_MSG_DEVICE_FAILED: {
    uint32_t d;
    uint64_t a;
    char r[IBPT_WIRE_REASON_MAX];
    rc = ibpt_msg_device_failed_decode(f, &d, &a, r, diag);
    break;
  }
  case IBPT_MSG_BYE:
  case IBPT_MSG_ERROR: {
    char t[IBPT_WIRE_REASON_MAX];
    rc = ibpt_msg_text_decode(f, t, diag);
    break;
  }
  }
  return rc;
}

typedef struct {
  ibpt_diag_t diag;
  int frames;
} decode_user_t;

static int decode_cb(void *user, const ibpt_frame_t *f) {
  decode_user_t *u = user;
  u->frames++;
  return decode_any(f, &u->diag);
}

static void put_le(char *p, uint64_t v, int n) {
  for (int i = 0; i < n; i++) p[i] = (char)(unsigned char)(v >> (8 * i));
}

/* Runs `bytes` through ibpt_frame_reader whole and one byte at a time;
 * both must end in `expect` with `msg` in the diagnostic. Returns how many
 * bytes the byte-wise run consumed before the error. */
static size_t reader_expect(const char *bytes, size_t len, int expect, const char *msg,
                            int at_frame_level) {
  size_t consumed = 0;
  for (int mode = 0; mode < 2; mode++) {
    decode_user_t u;
    memset(&u, 0, sizeof(u));
    ibpt_frame_reader_t *r = ibpt_frame_reader_new(NULL, decode_cb, &u);
    ASSERT(r != NULL);
    ibpt_diag_t diag = {{0}};
    int rc = 0;
    size_t off = 0;
    if (mode == 0) {
      rc = ibpt_frame_reader_feed(r, bytes, len, &diag);
    } else {
      while (off < len && rc == 0) rc = ibpt_frame_reader_feed(r, bytes + off++, 1, &diag);
      consumed = off;
    }
    ASSERT_EQ_INT(rc, expect);
    ASSERT_STR_CONTAINS(at_frame_level ? diag.msg : u.diag.msg, msg);
    ASSERT_EQ_INT(u.frames, at_frame_level ? 0 : 1);
    ASSERT_EQ_INT(ibpt_frame_reader_buffered(r), 0);
    ibpt_frame_reader_free(r);
  }
  return consumed;
}

static void test_bad_table(void) {
  size_t ncases = sizeof(bad_cases) / sizeof(bad_cases[0]);
  ASSERT(ncases >= 25);
  for (size_t i = 0; i < ncases; i++) {
    const bad_t *c = &bad_cases[i];
    size_t jlen;
    char *json = make_json(c->json, &jlen);
    ibpt_buf_t pay = make_payload(c->payload);
    ibpt_diag_t diag = {{0}};
    ibpt_frame_t f;
    if (c->kind == K_DIRECT) {
      f.type = c->type;
      f.header = json;
      f.header_len = (uint32_t)jlen;
      f.payload = pay.base;
      f.payload_len = pay.len;
      int rc = decode_any(&f, &diag);
      if (rc != c->expect || strstr(diag.msg, c->msg) == NULL)
        fprintf(stderr, "case \"%s\": %d \"%s\"\n", c->name, rc, diag.msg);
      ASSERT_EQ_INT(rc, c->expect);
      ASSERT_STR_CONTAINS(diag.msg, c->msg);
      free(json);
      free(pay.base);
      continue;
    }
    /* A frame around the JSON, built by hand so that any header goes. */
    size_t len = 24 + jlen + pay.len;
    char *b = malloc(len);
    ASSERT(b != NULL);
    put_le(b, IBPT_WIRE_MAGIC, 4);
    put_le(b + 4, IBPT_WIRE_VERSION, 2);
    put_le(b + 6, c->type, 2);
    put_le(b + 8, jlen, 4);
    put_le(b + 12, 0, 4);
    put_le(b + 16, pay.len, 8);
    memcpy(b + 24, json, jlen);
    if (pay.len) memcpy(b + 24 + jlen, pay.base, pay.len);
    int fixed = 1;
    switch (c->kind) {
    case K_MAGIC: put_le(b, c->arg, 4); break;
    case K_VERSION: put_le(b + 4, c->arg, 2); break;
    case K_TYPE: put_le(b + 6, c->arg, 2); break;
    case K_HLEN: put_le(b + 8, c->arg, 4); len = 24; break;
    case K_RESERVED: put_le(b + 12, c->arg, 4); break;
    case K_PLEN: put_le(b + 16, c->arg, 8); len = 24; break;
    default: fixed = 0; break;
    }
    int frame_level = fixed || c->kind == K_RAW;
    long long n = ibpt_frame_parse(b, len, NULL, &f, &diag);
    if (frame_level) {
      if (n != c->expect || strstr(diag.msg, c->msg) == NULL)
        fprintf(stderr, "case \"%s\": %lld \"%s\"\n", c->name, n, diag.msg);
      ASSERT_EQ_INT(n, c->expect);
      ASSERT_STR_CONTAINS(diag.msg, c->msg);
      if (fixed) {
        /* Refused from the fixed header alone. */
        ASSERT_EQ_INT(ibpt_frame_parse(b, 24, NULL, &f, &diag), c->expect);
        ASSERT_EQ_INT(ibpt_frame_parse(b, 23, NULL, &f, &diag), c->kind == K_MAGIC ? c->expect : 0);
      } else {
        /* Refused as soon as the header's first byte arrives. */
        ASSERT_EQ_INT(ibpt_frame_parse(b, 25, NULL, &f, &diag), c->expect);
        ASSERT_EQ_INT(ibpt_frame_parse(b, 24, NULL, &f, &diag), 0);
      }
    } else {
      if (n != (long long)len) fprintf(stderr, "case \"%s\": parse %lld \"%s\"\n", c->name, n, diag.msg);
      ASSERT_EQ_INT(n, len);
      int rc = decode_any(&f, &diag);
      if (rc != c->expect || strstr(diag.msg, c->msg) == NULL)
        fprintf(stderr, "case \"%s\": %d \"%s\"\n", c->name, rc, diag.msg);
      ASSERT_EQ_INT(rc, c->expect);
      ASSERT_STR_CONTAINS(diag.msg, c->msg);
    }
    size_t consumed = reader_expect(b, len, c->expect, c->msg, frame_level);
    if (c->kind == K_MAGIC) ASSERT_EQ_INT(consumed, 1);
    else if (fixed) ASSERT_EQ_INT(consumed, 24);
    else if (c->kind == K_RAW) ASSERT_EQ_INT(consumed, 25);
    else ASSERT_EQ_INT(consumed, len);
    free(b);
    free(json);
    free(pay.base);
  }
  printf("  %zu malformed cases refused\n", ncases);
}

/* Unknown keys are ignored; duplicate keys take the first. */
static void test_forward_compat(void) {
  char *json = dq("{'reason':'first','future':{'nested':[1,2,{}]},'reason':'second'}");
  ibpt_buf_t b;
  ASSERT_EQ_INT(ibpt_frame_encode(IBPT_MSG_BYE, json, strlen(json), NULL, 0, &b), 0);
  ibpt_frame_t f = parse_whole(&b);
  char text[IBPT_WIRE_REASON_MAX];
  ibpt_diag_t diag;
  ASSERT_EQ_INT(ibpt_msg_text_decode(&f, text, &diag), 0);
  ASSERT(strcmp(text, "first") == 0);
  free(b.base);
  free(json);
  /* White space around the object is allowed. */
  json = dq("{ 'job' : '0' , 'assignment':'18446744073709551615' }\r\n");
  ASSERT_EQ_INT(ibpt_frame_encode(IBPT_MSG_CANCEL, json, strlen(json), NULL, 0, &b), 0);
  f = parse_whole(&b);
  uint64_t job = 1, asg = 0;
  ASSERT_EQ_INT(ibpt_msg_cancel_decode(&f, &job, &asg, &diag), 0);
  ASSERT(job == 0 && asg == UINT64_MAX);
  free(b.base);
  free(json);
}

/* CANCEL's ended_scene (a job ended, its scene no open job's): round
 * trip, absent as "", a bad hash refused naming the key, and the decoder
 * without it (an older worker's) reading the same frame. */
static void test_cancel_ended_scene(void) {
  ibpt_buf_t b;
  ibpt_diag_t diag;
  uint64_t job = 0, asg = 9;
  char scene[IBPT_SHA256_HEX_LEN];
  ASSERT_EQ_INT(ibpt_msg_cancel_encode_ex(7, 0, H64, &b), 0);
  ibpt_frame_t f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_cancel_decode_ex(&f, &job, &asg, scene, &diag), 0);
  ASSERT(job == 7 && asg == 0 && strcmp(scene, H64) == 0);
  ASSERT_EQ_INT(ibpt_msg_cancel_decode(&f, &job, &asg, &diag), 0);
  ASSERT(job == 7 && asg == 0);
  free(b.base);
  ASSERT_EQ_INT(ibpt_msg_cancel_encode(7, 3, &b), 0);
  f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_cancel_decode_ex(&f, &job, &asg, scene, &diag), 0);
  ASSERT(job == 7 && asg == 3 && scene[0] == 0);
  free(b.base);
  ASSERT_EQ_INT(ibpt_msg_cancel_encode_ex(7, 0, "abc", &b), IBPT_EINVAL);
  char *json = dq("{'job':'7','ended_scene':'xyz'}");
  ASSERT_EQ_INT(ibpt_frame_encode(IBPT_MSG_CANCEL, json, strlen(json), NULL, 0, &b), 0);
  f = parse_whole(&b);
  ASSERT_EQ_INT(ibpt_msg_cancel_decode_ex(&f, &job, &asg, scene, &diag), IBPT_EPARSE);
  ASSERT(strstr(diag.msg, "ended_scene") != NULL);
  free(b.base);
  free(json);
}

/* ---- The fuzzer's seed corpus ---- */

static void write_seed(const char *dir, const char *name, uint8_t sel, const ibpt_buf_t *frames,
                       size_t n) {
  char path[4096];
  snprintf(path, sizeof(path), "%s/%s", dir, name);
  FILE *f = fopen(path, "wb");
  ASSERT(f != NULL);
  ASSERT(fwrite(&sel, 1, 1, f) == 1);
  for (size_t i = 0; i < n; i++) ASSERT(fwrite(frames[i].base, 1, frames[i].len, f) == frames[i].len);
  ASSERT(fclose(f) == 0);
}

/*
 * Writes tests/fuzz/corpus/frame: one valid frame of every type (two
 * HEARTBEATs and CANCELs) and two whole sessions, each file led by the
 * byte that fuzz_frame reads as its split position and mode. Run as
 * IBPT_WRITE_FRAME_CORPUS=tests/fuzz/corpus/frame test_protocol.
 */
static void write_corpus(const char *dir) {
  ibpt_buf_t fr[13];
  ibpt_msg_hello_t *h = calloc(1, sizeof(*h));
  ASSERT(h != NULL);
  snprintf(h->name, sizeof(h->name), "node-1");
  snprintf(h->token, sizeof(h->token), "s3cret");
  h->protocol = IBPT_WIRE_VERSION;
  h->num_devices = 2;
  for (uint32_t i = 0; i < 2; i++) {
    h->devices[i].index = i;
    snprintf(h->devices[i].name, sizeof(h->devices[i].name), i ? "pthread-cpu" : "RTX 4090");
    snprintf(h->devices[i].vendor, sizeof(h->devices[i].vendor), i ? "pocl" : "NVIDIA");
    snprintf(h->devices[i].type, sizeof(h->devices[i].type), i ? "cpu" : "gpu");
    h->devices[i].compute_units = i ? 16 : 128;
    h->devices[i].memory = i ? 34359738368ull : 25757220864ull;
  }
  h->num_scenes = 1;
  memcpy(h->scenes[0], H64, 65);
  ASSERT_EQ_INT(ibpt_msg_hello_encode(h, &fr[0]), 0);
  free(h);
  ASSERT_EQ_INT(ibpt_msg_welcome_encode("17", 5000, &fr[1]), 0);
  ASSERT_EQ_INT(ibpt_msg_scene_req_encode(H64B, &fr[2]), 0);
  unsigned char blob[256];
  for (int i = 0; i < 256; i++) blob[i] = (unsigned char)(i < 128 ? i : 7);
  char hash[65];
  ibpt_sha256_hex(blob, sizeof(blob), hash);
  ASSERT_EQ_INT(ibpt_msg_scene_encode(hash, blob, sizeof(blob), &fr[3]), 0);
  ibpt_msg_assign_t a = {0};
  a.assignment = 3;
  a.job = 2;
  a.device = 1;
  a.technique = IBPT_TECHNIQUE_LT;
  memcpy(a.scene, hash, 65);
  a.sample_begin = 64;
  a.sample_count = 32;
  a.seed = 12345;
  a.width = 4;
  a.height = 3;
  a.max_depth = 16;
  a.rr_depth = 4;
  a.n_pt = 0.5f;
  a.n_lt = 1.25f;
  ASSERT_EQ_INT(ibpt_msg_assign_encode(&a, &fr[4]), 0);
  ibpt_msg_result_t res = {0};
  res.assignment = 3;
  res.job = 2;
  res.device = 1;
  res.technique = IBPT_TECHNIQUE_LT;
  res.sample_begin = 64;
  res.sample_count = 32;
  res.width = 4;
  res.height = 3;
  res.rays = 123456;
  res.seconds = 0.25;
  float rgb[36];
  for (int i = 0; i < 36; i++) rgb[i] = (float)(i % 5) * 0.5f;
  ASSERT_EQ_INT(ibpt_msg_result_encode(&res, rgb, &fr[5]), 0);
  ibpt_msg_heartbeat_t *hb = calloc(1, sizeof(*hb));
  ASSERT(hb != NULL);
  hb->time_ms = 1700000000000ull;
  hb->num_devices = 2;
  hb->devices[0].index = 0;
  snprintf(hb->devices[0].state, sizeof(hb->devices[0].state), "busy");
  hb->devices[0].samples_per_second = 1523.5;
  hb->devices[1].index = 1;
  snprintf(hb->devices[1].state, sizeof(hb->devices[1].state), "failed");
  ASSERT_EQ_INT(ibpt_msg_heartbeat_encode(hb, &fr[6]), 0);
  hb->num_devices = 0;
  ASSERT_EQ_INT(ibpt_msg_heartbeat_encode(hb, &fr[7]), 0);
  free(hb);
  ASSERT_EQ_INT(ibpt_msg_cancel_encode(2, 3, &fr[8]), 0);
  ASSERT_EQ_INT(ibpt_msg_cancel_encode(2, 0, &fr[9]), 0);
  ASSERT_EQ_INT(ibpt_msg_device_failed_encode(1, 3, "CL_OUT_OF_RESOURCES", &fr[10]), 0);
  ASSERT_EQ_INT(ibpt_msg_text_encode(IBPT_MSG_BYE, "shutting down", &fr[11]), 0);
  ASSERT_EQ_INT(ibpt_msg_text_encode(IBPT_MSG_ERROR, "bad token", &fr[12]), 0);
  static const char *const names[13] = {
      "hello", "welcome", "scene_req", "scene", "assign", "result", "heartbeat-worker",
      "heartbeat-daemon", "cancel", "cancel-job", "device_failed", "bye", "error"};
  for (int i = 0; i < 13; i++) {
    char name[64];
    snprintf(name, sizeof(name), "%02d-%s", i + 1, names[i]);
    write_seed(dir, name, (uint8_t)(i * 19), &fr[i], 1);
  }
  /* A worker's session as the coordinator sees it, split in the middle,
   * and the coordinator's side, stopping at the first refusal. */
  ibpt_buf_t w[] = {fr[0], fr[2], fr[5], fr[6], fr[10], fr[11]};
  write_seed(dir, "14-session-worker", 0x80, w, sizeof(w) / sizeof(w[0]));
  ibpt_buf_t d[] = {fr[1], fr[3], fr[4], fr[7], fr[8], fr[9], fr[12]};
  write_seed(dir, "15-session-daemon", 0x41, d, sizeof(d) / sizeof(d[0]));
  for (int i = 0; i < 13; i++) free(fr[i].base);
  printf("test_protocol: wrote 15 seeds to %s\n", dir);
}

/* ibpt_token_read/_find_dir return a code that says why (issue 8 item 5),
 * not a bare -1. */
static void test_token_codes(void) {
  char dir[] = "/tmp/ibpt-test-token-XXXXXX";
  ASSERT(mkdtemp(dir) != NULL);
  char path[256], tok[IBPT_TOKEN_FILE_MAX + 1], found[256];
  snprintf(path, sizeof(path), "%s/missing.token", dir);
  ASSERT_EQ_INT(ibpt_token_read(path, tok, sizeof(tok)), -ENOENT);
  snprintf(path, sizeof(path), "%s/empty.token", dir);
  FILE *f = fopen(path, "w");
  ASSERT(f != NULL);
  fclose(f);
  ASSERT_EQ_INT(ibpt_token_read(path, tok, sizeof(tok)), IBPT_EPARSE);
  snprintf(path, sizeof(path), "%s/long.token", dir);
  f = fopen(path, "w");
  ASSERT(f != NULL);
  for (int i = 0; i < IBPT_TOKEN_FILE_MAX + 10; i++) fputc('a', f);
  fputc('\n', f);
  fclose(f);
  ASSERT_EQ_INT(ibpt_token_read(path, tok, sizeof(tok)), IBPT_ETOOBIG);
  snprintf(path, sizeof(path), "%s/admin.token", dir);
  f = fopen(path, "w");
  ASSERT(f != NULL);
  fputs("abcdef\n", f);
  fclose(f);
  ASSERT_EQ_INT(ibpt_token_read(path, tok, 4), IBPT_ETOOBIG); /* no room */
  ASSERT_EQ_INT(ibpt_token_read(path, tok, sizeof(tok)), 0);
  ASSERT_STR_EQ(tok, "abcdef");
  const char *old = getenv("IBPT_DATA");
  char *saved = old ? strdup(old) : NULL;
  setenv("IBPT_DATA", dir, 1);
  ASSERT_EQ_INT(ibpt_token_find_dir("admin.token", tok, sizeof(tok), found, sizeof(found)), 0);
  ASSERT_STR_EQ(found, dir);
  ASSERT_EQ_INT(ibpt_token_find("ibpt-test-no-such.token", tok, sizeof(tok)), IBPT_ENOTFOUND);
  if (saved) setenv("IBPT_DATA", saved, 1);
  else unsetenv("IBPT_DATA");
  free(saved);
  const char *names[] = {"empty.token", "long.token", "admin.token"};
  for (int i = 0; i < 3; i++) {
    snprintf(path, sizeof(path), "%s/%s", dir, names[i]);
    ASSERT_EQ_INT(unlink(path), 0);
  }
  ASSERT_EQ_INT(rmdir(dir), 0);
}

int main(void) {
  const char *corpus = getenv("IBPT_WRITE_FRAME_CORPUS");
  if (corpus != NULL) {
    write_corpus(corpus);
    return 0;
  }
  struct {
    const char *name;
    void (*fn)(void);
  } tests[] = {
      {"limits and frame parse", test_limits_and_parse},
      {"sha256", test_sha256},
      {"zstd", test_zstd},
      {"hello round trip", test_hello_roundtrip},
      {"small messages round trip", test_small_roundtrips},
      {"assign round trip", test_assign_roundtrip},
      {"scene and result round trip", test_scene_result_roundtrip},
      {"result builder", test_result_builder},
      {"reader: whole, bytes, random splits", test_reader_splits},
      {"reader: callback error stops", test_reader_callback_error},
      {"reader: head callback skips and refuses before the payload", test_reader_head},
      {"malformed table", test_bad_table},
      {"forward compatibility", test_forward_compat},
      {"cancel's ended_scene", test_cancel_ended_scene},
      {"token files: error codes", test_token_codes},
  };
  size_t n = sizeof(tests) / sizeof(tests[0]);
  for (size_t i = 0; i < n; i++) {
    printf("test_protocol: %s\n", tests[i].name);
    fflush(stdout);
    tests[i].fn();
  }
  printf("test_protocol: %zu tests passed\n", n);
  return 0;
}
