/*
 * libFuzzer harness for the wire protocol: the input's first byte picks a
 * split position and a mode, the rest is a byte stream that is fed to an
 * ibpt_frame_reader twice, whole and in two pieces split there. Both runs
 * must see the same frames and end with the same code. Every frame is
 * decoded with the decoder of its type; SCENE and RESULT payloads are
 * decompressed with the header's raw_size under a 16 MiB cap (and the
 * reader's payload caps are 16 MiB too), so that no input can make the
 * harness allocate much. A message that decodes is encoded again and must
 * decode to the same value; a refusal must be a negative code with a
 * message that names the message type. A third reader with a head
 * callback (ibpt_frame_reader_set_head_cb) skips every frame whose payload
 * length is odd: it must deliver exactly the other frames, byte for byte,
 * end with the same code and hold no more.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/protocol.h"
#include "ibpt_types.h"

/* Caps for the fuzzer: large enough for every frame a seed holds, small
 * enough that a claimed size cannot exhaust memory. */
#define FUZZ_CAP ((size_t)16 << 20)
/* Frames whose decode codes the first pass remembers for the second, which
 * decodes only frames past these again. */
#define FUZZ_MEMO 4096

static void check(int cond, const char *what, const ibpt_diag_t *diag) {
  if (!cond) {
    fprintf(stderr, "fuzz_frame: contract broken: %s (diag \"%s\")\n", what,
            diag != NULL ? diag->msg : "");
    abort();
  }
}

static const char *const type_names[] = {"?",      "HELLO",     "WELCOME", "SCENE_REQ",
                                         "SCENE",  "ASSIGN",    "RESULT",  "HEARTBEAT",
                                         "CANCEL", "DEVICE_FAILED", "BYE", "ERROR"};

/* A refusal: a negative code and a terminated message that starts with
 * the message type (or "zstd:" for a payload). */
static void check_refusal(int rc, uint16_t type, const ibpt_diag_t *diag) {
  check(rc < 0, "positive code", diag);
  check(memchr(diag->msg, '\0', sizeof(diag->msg)) != NULL, "unterminated", diag);
  if (rc == IBPT_ENOMEM) return;
  size_t n = strlen(type_names[type]);
  check((strncmp(diag->msg, type_names[type], n) == 0 && diag->msg[n] == ':') ||
            strncmp(diag->msg, "zstd: ", 6) == 0,
        "message does not name the message", diag);
}

/* Parses a freshly encoded frame (which must be whole and valid). */
static ibpt_frame_t reparse(const ibpt_buf_t *b) {
  ibpt_frame_t f;
  ibpt_diag_t diag = {{0}};
  long long n = ibpt_frame_parse(b->base, b->len, NULL, &f, &diag);
  check(n == (long long)b->len, "an encoded frame does not parse", &diag);
  return f;
}

static int is_hash(const char *s) {
  for (int i = 0; i < 64; i++)
    if (!((s[i] >= '0' && s[i] <= '9') || (s[i] >= 'a' && s[i] <= 'f'))) return 0;
  return s[64] == '\0';
}

/* Decodes one frame, checks the outcome and re-encodes what decoded.
 * Returns the decoder's code. */
static int decode_frame(const ibpt_frame_t *f) {
  ibpt_diag_t diag;
  memset(&diag, 0, sizeof(diag));
  ibpt_buf_t b = {NULL, 0};
  ibpt_frame_t g;
  int rc = 0;
  switch (f->type) {
  case IBPT_MSG_HELLO: {
    ibpt_msg_hello_t *m = malloc(sizeof(*m)), *m2 = malloc(sizeof(*m2));
    check(m != NULL && m2 != NULL, "malloc", NULL);
    rc = ibpt_msg_hello_decode(f, m, &diag);
    if (rc == 0) {
      check(m->num_devices <= IBPT_WIRE_MAX_DEVICES && m->num_scenes <= IBPT_WIRE_MAX_DEVICES,
            "hello counts", &diag);
      for (uint32_t i = 0; i < m->num_scenes; i++) check(is_hash(m->scenes[i]), "hash", &diag);
      check(m->num_tags <= IBPT_WIRE_MAX_TAGS, "hello tag count", &diag);
      for (uint32_t i = 0; i < m->num_tags; i++)
        check(ibpt_tag_ok(m->tags[i], strnlen(m->tags[i], IBPT_WIRE_TAG_MAX)), "hello tag", &diag);
      check(ibpt_msg_hello_encode(m, &b) == 0, "hello re-encode", &diag);
      g = reparse(&b);
      check(ibpt_msg_hello_decode(&g, m2, &diag) == 0, "hello re-decode", &diag);
      check(memcmp(m, m2, sizeof(*m)) == 0, "hello round trip", &diag);
    }
    free(m);
    free(m2);
    break;
  }
  case IBPT_MSG_WELCOME: {
    char id[32], id2[32];
    uint32_t hb, hb2;
    rc = ibpt_msg_welcome_decode(f, id, &hb, &diag);
    if (rc == 0) {
      check(ibpt_msg_welcome_encode(id, hb, &b) == 0, "welcome re-encode", &diag);
      g = reparse(&b);
      check(ibpt_msg_welcome_decode(&g, id2, &hb2, &diag) == 0, "welcome re-decode", &diag);
      check(strcmp(id, id2) == 0 && hb == hb2, "welcome round trip", &diag);
    }
    break;
  }
  case IBPT_MSG_SCENE_REQ: {
    char s[65], s2[65];
    rc = ibpt_msg_scene_req_decode(f, s, &diag);
    if (rc == 0) {
      check(is_hash(s), "hash", &diag);
      check(ibpt_msg_scene_req_encode(s, &b) == 0, "scene_req re-encode", &diag);
      g = reparse(&b);
      check(ibpt_msg_scene_req_decode(&g, s2, &diag) == 0 && strcmp(s, s2) == 0,
            "scene_req round trip", &diag);
    }
    break;
  }
  case IBPT_MSG_SCENE: {
    char s[65], s2[65];
    uint64_t raw, raw2;
    rc = ibpt_msg_scene_decode(f, s, &raw, &diag);
    if (rc == 0) {
      check(is_hash(s), "hash", &diag);
      void *blob = NULL;
      rc = ibpt_zstd_decompress(f->payload, f->payload_len, raw, FUZZ_CAP, &blob, &diag);
      if (rc == 0) {
        check(ibpt_msg_scene_encode(s, blob, raw, &b) == 0, "scene re-encode", &diag);
        g = reparse(&b);
        check(ibpt_msg_scene_decode(&g, s2, &raw2, &diag) == 0 && strcmp(s, s2) == 0 &&
                  raw == raw2,
              "scene round trip", &diag);
        void *blob2 = NULL;
        check(ibpt_zstd_decompress(g.payload, g.payload_len, raw2, FUZZ_CAP, &blob2, &diag) == 0,
              "scene payload round trip", &diag);
        check(memcmp(blob, blob2, raw) == 0, "scene blob round trip", &diag);
        free(blob2);
      } else {
        check(blob == NULL, "refused payload left a buffer", &diag);
      }
      free(blob);
    }
    break;
  }
  case IBPT_MSG_ASSIGN: {
    ibpt_msg_assign_t m, m2;
    rc = ibpt_msg_assign_decode(f, &m, &diag);
    if (rc == 0) {
      check(m.width >= 1 && m.width <= 16384 && m.height >= 1 && m.height <= 16384,
            "assign film", &diag);
      check(m.technique == IBPT_TECHNIQUE_PT || m.technique == IBPT_TECHNIQUE_LT, "technique", &diag);
      check(m.sample_count >= 1 && m.max_depth >= 1 && m.n_pt >= 0 && m.n_lt >= 0,
            "assign ranges", &diag);
      check(ibpt_msg_assign_encode(&m, &b) == 0, "assign re-encode", &diag);
      g = reparse(&b);
      check(ibpt_msg_assign_decode(&g, &m2, &diag) == 0, "assign re-decode", &diag);
      check(memcmp(&m, &m2, sizeof(m)) == 0, "assign round trip", &diag);
    }
    break;
  }
  case IBPT_MSG_RESULT: {
    ibpt_msg_result_t m, m2;
    rc = ibpt_msg_result_decode(f, &m, &diag);
    if (rc == 0) {
      check(m.raw_size == (uint64_t)m.width * m.height * 12, "result raw_size", &diag);
      float *rgb = NULL;
      rc = ibpt_msg_result_image(f, &m, FUZZ_CAP, &rgb, &diag);
      if (rc == 0) {
        check(ibpt_msg_result_encode(&m, rgb, &b) == 0, "result re-encode", &diag);
        g = reparse(&b);
        check(ibpt_msg_result_decode(&g, &m2, &diag) == 0, "result re-decode", &diag);
        /* The encoder always writes byte planes. */
        m.shuffle = 4;
        check(memcmp(&m, &m2, sizeof(m)) == 0, "result round trip", &diag);
        float *rgb2 = NULL;
        check(ibpt_msg_result_image(&g, &m2, FUZZ_CAP, &rgb2, &diag) == 0 &&
                  memcmp(rgb, rgb2, (size_t)m.raw_size) == 0,
              "result image round trip", &diag);
        free(rgb2);
      } else {
        check(rgb == NULL, "refused payload left a buffer", &diag);
      }
      free(rgb);
    }
    break;
  }
  case IBPT_MSG_HEARTBEAT: {
    ibpt_msg_heartbeat_t *m = malloc(sizeof(*m)), *m2 = malloc(sizeof(*m2));
    check(m != NULL && m2 != NULL, "malloc", NULL);
    rc = ibpt_msg_heartbeat_decode(f, m, &diag);
    if (rc == 0) {
      check(m->num_devices <= IBPT_WIRE_MAX_DEVICES, "heartbeat count", &diag);
      check(ibpt_msg_heartbeat_encode(m, &b) == 0, "heartbeat re-encode", &diag);
      g = reparse(&b);
      check(ibpt_msg_heartbeat_decode(&g, m2, &diag) == 0, "heartbeat re-decode", &diag);
      check(memcmp(m, m2, sizeof(*m)) == 0, "heartbeat round trip", &diag);
    }
    free(m);
    free(m2);
    break;
  }
  case IBPT_MSG_CANCEL: {
    uint64_t j, a, j2, a2;
    char sc[IBPT_SHA256_HEX_LEN], sc2[IBPT_SHA256_HEX_LEN];
    rc = ibpt_msg_cancel_decode_ex(f, &j, &a, sc, &diag);
    if (rc == 0) {
      check(sc[0] == 0 || ibpt_sha256_hex_valid(sc), "cancel ended_scene", &diag);
      check(ibpt_msg_cancel_encode_ex(j, a, sc, &b) == 0, "cancel re-encode", &diag);
      g = reparse(&b);
      check(ibpt_msg_cancel_decode_ex(&g, &j2, &a2, sc2, &diag) == 0 && j == j2 && a == a2 && !strcmp(sc, sc2),
            "cancel round trip", &diag);
    }
    break;
  }
  case IBPT_MSG_DEVICE_FAILED: {
    uint32_t d, d2;
    uint64_t a, a2;
    char r[IBPT_WIRE_REASON_MAX], r2[IBPT_WIRE_REASON_MAX];
    rc = ibpt_msg_device_failed_decode(f, &d, &a, r, &diag);
    if (rc == 0) {
      check(ibpt_msg_device_failed_encode(d, a, r, &b) == 0, "device_failed re-encode", &diag);
      g = reparse(&b);
      check(ibpt_msg_device_failed_decode(&g, &d2, &a2, r2, &diag) == 0 && d == d2 && a == a2 &&
                strcmp(r, r2) == 0,
            "device_failed round trip", &diag);
    }
    break;
  }
  case IBPT_MSG_BYE:
  case IBPT_MSG_ERROR: {
    char t[IBPT_WIRE_REASON_MAX], t2[IBPT_WIRE_REASON_MAX];
    rc = ibpt_msg_text_decode(f, t, &diag);
    if (rc == 0) {
      check(ibpt_msg_text_encode(f->type, t, &b) == 0, "text re-encode", &diag);
      g = reparse(&b);
      check(ibpt_msg_text_decode(&g, t2, &diag) == 0 && strcmp(t, t2) == 0, "text round trip",
            &diag);
    }
    break;
  }
  default:
    check(0, "the reader delivered a frame of an unknown type", NULL);
  }
  if (rc != 0) check_refusal(rc, f->type, &diag);
  free(b.base);
  return rc;
}

/* What one pass over the stream saw. */
typedef struct {
  int decode;       /* decode frames (first pass only) */
  int stop_on_bad;  /* return the decoder's error from the callback */
  uint32_t frames;
  uint64_t digest;  /* over every frame's type, lengths and decode code */
  uint64_t kept;    /* over the bytes of the frames a head callback keeps (even payload length) */
  int decode_rcs[FUZZ_MEMO]; /* the first pass's decode codes */
} pass_t;

/* Mixes a frame's headers and payload into `h` (FNV-1a). */
static uint64_t frame_hash(uint64_t h, const ibpt_frame_t *f) {
  h = (h ^ f->type) * 1099511628211ull;
  for (uint32_t i = 0; i < f->header_len; i++) h = (h ^ (unsigned char)f->header[i]) * 1099511628211ull;
  for (uint64_t i = 0; i < f->payload_len; i++) h = (h ^ (unsigned char)f->payload[i]) * 1099511628211ull;
  return (h ^ f->payload_len) * 1099511628211ull;
}

/* The third reader's: skips odd payload lengths, sees only headers. */
static int on_head_skip_odd(void *user, const ibpt_frame_t *f) {
  (void)user;
  check(f->payload == NULL && f->payload_len > 0, "head callback frame", NULL);
  check(f->header_len >= 2 && f->header[0] == '{', "head callback header", NULL);
  return f->payload_len & 1 ? IBPT_FRAME_SKIP : 0;
}

static int on_frame_kept(void *user, const ibpt_frame_t *f) {
  pass_t *p = user;
  check(!(f->payload_len & 1), "a skipped frame was delivered", NULL);
  p->kept = frame_hash(p->kept, f);
  return 0;
}

static int on_frame(void *user, const ibpt_frame_t *f) {
  pass_t *p = user;
  if (!(f->payload_len & 1)) p->kept = frame_hash(p->kept, f);
  check(f->type >= IBPT_MSG_HELLO && f->type < IBPT_MSG_TYPE_END_, "frame type", NULL);
  check(f->header_len >= 2 && f->header[0] == '{', "frame header", NULL);
  check(f->payload_len <= FUZZ_CAP, "frame payload cap", NULL);
  int rc;
  uint32_t k = p->frames;
  if (p->decode || k >= FUZZ_MEMO) {
    rc = decode_frame(f);
    if (k < FUZZ_MEMO) p->decode_rcs[k] = rc;
  } else {
    rc = p->decode_rcs[k];
  }
  p->digest = p->digest * 1099511628211ull ^
              ((uint64_t)f->type << 56 ^ (uint64_t)f->header_len << 32 ^ f->payload_len);
  p->frames++;
  return p->stop_on_bad ? rc : 0;
}

/*
 * Runs one fuzzer input through two readers (whole, and split at the
 * position the first byte picks) and checks that they agree; returns 0.
 */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 1) return 0;
  uint8_t sel = data[0];
  const char *s = (const char *)data + 1;
  size_t len = size - 1;
  size_t split = len > 0 ? (size_t)(sel >> 1) * len / 127 : 0;
  if (split > len) split = len;
  ibpt_wire_limits_t lim;
  ibpt_wire_limits_default(&lim);
  lim.max_scene_payload = FUZZ_CAP;
  lim.max_result_payload = FUZZ_CAP;
  lim.max_scene_raw = FUZZ_CAP;
  lim.max_result_raw = FUZZ_CAP;

  static pass_t pa, pb;
  memset(&pa, 0, sizeof(pa));
  pa.decode = 1;
  pa.stop_on_bad = sel & 1;
  ibpt_diag_t da, db;
  memset(&da, 0, sizeof(da));
  memset(&db, 0, sizeof(db));
  ibpt_frame_reader_t *r = ibpt_frame_reader_new(&lim, on_frame, &pa);
  check(r != NULL, "reader", NULL);
  int rca = ibpt_frame_reader_feed(r, s, len, &da);
  size_t held_a = ibpt_frame_reader_buffered(r);
  ibpt_frame_reader_free(r);

  memset(&pb, 0, sizeof(pb));
  pb.stop_on_bad = sel & 1;
  memcpy(pb.decode_rcs, pa.decode_rcs, sizeof(pb.decode_rcs));
  r = ibpt_frame_reader_new(&lim, on_frame, &pb);
  check(r != NULL, "reader", NULL);
  int rcb = ibpt_frame_reader_feed(r, s, split, &db);
  if (rcb == 0) rcb = ibpt_frame_reader_feed(r, s + split, len - split, &db);
  size_t held_b = ibpt_frame_reader_buffered(r);
  ibpt_frame_reader_free(r);

  static pass_t pc;
  memset(&pc, 0, sizeof(pc));
  ibpt_diag_t dc;
  memset(&dc, 0, sizeof(dc));
  r = ibpt_frame_reader_new(&lim, on_frame_kept, &pc);
  check(r != NULL, "reader", NULL);
  ibpt_frame_reader_set_head_cb(r, on_head_skip_odd);
  int rcc = ibpt_frame_reader_feed(r, s, split, &dc);
  if (rcc == 0) rcc = ibpt_frame_reader_feed(r, s + split, len - split, &dc);
  size_t held_c = ibpt_frame_reader_buffered(r);
  ibpt_frame_reader_free(r);
  if (!pa.stop_on_bad) {
    check(rca == rcc, "a head callback changed how the stream ends", &dc);
    check(pa.kept == pc.kept, "a head callback changed the frames kept", &dc);
    check(held_c <= held_a, "a head callback held more", &dc);
  }

  check(rca == rcb, "whole and split feeds end differently", &da);
  check(pa.frames == pb.frames && pa.digest == pb.digest, "whole and split feeds saw different frames",
        &da);
  check(held_a == held_b, "whole and split feeds hold different amounts", &da);
  check(held_a <= len, "held more than was fed", &da);
  if (rca != 0 && !pa.stop_on_bad) {
    check(rca == IBPT_EPARSE || rca == IBPT_ETOOBIG || rca == IBPT_ENOMEM, "reader code", &da);
    check(strncmp(da.msg, "frame", 5) == 0, "reader message", &da);
  }
  return 0;
}
