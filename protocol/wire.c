/*
 * The frame layer of the worker <-> coordinator protocol (see ibpt/wire.h):
 * the fixed 24-byte header, the incremental stream reader, and the zstd and
 * SHA-256 helpers that the messages use. Nothing here touches a socket;
 * every parser works on (buffer, length, limits).
 */
#include "ibpt/protocol.h"

#include <limits.h>
#include <stdlib.h>
#include <string.h>

#include <openssl/evp.h>
#include <zstd.h>

/* JSON headers are small objects of keys and numbers; 64 KiB holds a HELLO
 * with 64 devices and 64 scene hashes many times over. */
#define WIRE_MAX_HEADER (64u * 1024u)
/* A compiled scene blob may reach 2 GiB; zstd brings one to about a third
 * of its size (31% for shared/scenes/glasses.json at level 3), so 1 GiB
 * bounds the compressed form a peer may send with room to spare. */
#define WIRE_MAX_SCENE_PAYLOAD (1ull << 30)
#define WIRE_MAX_SCENE_RAW (2ull << 30)
/* An 8192 x 8192 image of float32 R, G, B sums is 768 MiB raw; noisy
 * floats hardly compress, so the compressed form is allowed up to 1 GiB
 * (zstd's worst case exceeds its input only by a tiny fraction). */
#define WIRE_MAX_RESULT_PAYLOAD (1ull << 30)
#define WIRE_MAX_RESULT_RAW (768ull << 20)
/* The smallest JSON object, "{}". */
#define WIRE_MIN_HEADER 2u
/* The reader's first buffer for a frame's body; it grows by doubling up to
 * the frame's size as bytes arrive, so that a peer that announces a large
 * payload and sends nothing holds no more than this. */
#define WIRE_READER_FIRST_CHUNK ((size_t)1 << 20)

/*
 * Fills `*lim` with the documented caps: 64 KiB of JSON header, 1 GiB of
 * compressed scene (2 GiB raw) and 1 GiB of compressed result (768 MiB
 * raw, an 8192^2 RGB float image).
 */
void ibpt_wire_limits_default(ibpt_wire_limits_t *lim) {
  lim->max_header = WIRE_MAX_HEADER;
  lim->max_scene_payload = WIRE_MAX_SCENE_PAYLOAD;
  lim->max_scene_raw = WIRE_MAX_SCENE_RAW;
  lim->max_result_payload = WIRE_MAX_RESULT_PAYLOAD;
  lim->max_result_raw = WIRE_MAX_RESULT_RAW;
}

static uint16_t get_u16(const unsigned char *p) {
  return (uint16_t)(p[0] | (unsigned)p[1] << 8);
}

static uint32_t get_u32(const unsigned char *p) {
  return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static uint64_t get_u64(const unsigned char *p) {
  return (uint64_t)get_u32(p) | (uint64_t)get_u32(p + 4) << 32;
}

static void put_u16(unsigned char *p, uint16_t v) {
  p[0] = (unsigned char)v;
  p[1] = (unsigned char)(v >> 8);
}

static void put_u32(unsigned char *p, uint32_t v) {
  for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}

static void put_u64(unsigned char *p, uint64_t v) {
  for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}

static const char *type_name(unsigned type) {
  static const char *const names[] = {"?",         "HELLO",  "WELCOME",   "SCENE_REQ",
                                      "SCENE",     "ASSIGN", "RESULT",    "HEARTBEAT",
                                      "CANCEL",    "DEVICE_FAILED", "BYE", "ERROR"};
  return type < sizeof(names) / sizeof(names[0]) ? names[type] : "?";
}

/* What the fixed header says, once it passed every check. */
typedef struct {
  uint16_t type;
  uint32_t header_len;
  uint64_t payload_len;
  size_t total; /* 24 + header_len + payload_len */
} fixed_t;

/*
 * Checks the first `len` bytes of a frame. With fewer than 24 bytes only
 * the magic bytes present are compared (so that a peer speaking another
 * protocol is refused at once) and 1 is returned; with 24 or more, every
 * field is checked, `*fx` is filled and 0 is returned. Errors are negative.
 */
static int check_fixed(const unsigned char *b, size_t len, const ibpt_wire_limits_t *lim,
                       fixed_t *fx, ibpt_diag_t *diag) {
  static const unsigned char magic[4] = {'I', 'B', 'P', 'W'};
  size_t m = len < 4 ? len : 4;
  if (memcmp(b, magic, m) != 0) {
    static const char hex[] = "0123456789abcdef";
    char got[12];
    size_t k = 0;
    for (size_t i = 0; i < m; i++) {
      if (i > 0) got[k++] = ' ';
      got[k++] = hex[b[i] >> 4];
      got[k++] = hex[b[i] & 15];
    }
    got[k] = '\0';
    return ibpt_diag_set(diag, IBPT_EPARSE,
                         "frame: magic bytes %s are not \"IBPW\" (not an ibpt peer?)", got);
  }
  if (len < IBPT_WIRE_FRAME_HEADER) return 1;
  uint16_t version = get_u16(b + 4);
  uint16_t type = get_u16(b + 6);
  uint32_t header_len = get_u32(b + 8);
  uint32_t reserved = get_u32(b + 12);
  uint64_t payload_len = get_u64(b + 16);
  if (version != IBPT_WIRE_VERSION)
    return ibpt_diag_set(diag, IBPT_EPARSE, "frame: version %u is not supported (this peer speaks %u)",
                         (unsigned)version, IBPT_WIRE_VERSION);
  if (type < IBPT_MSG_HELLO || type >= IBPT_MSG_TYPE_END_)
    return ibpt_diag_set(diag, IBPT_EPARSE, "frame: type %u is not a known message type",
                         (unsigned)type);
  if (reserved != 0)
    return ibpt_diag_set(diag, IBPT_EPARSE, "frame: reserved field is 0x%08x, must be 0",
                         (unsigned)reserved);
  if (header_len < WIRE_MIN_HEADER)
    return ibpt_diag_set(diag, IBPT_EPARSE,
                         "frame: header_len %u is below 2 (the JSON header is an object)",
                         (unsigned)header_len);
  if (header_len > lim->max_header)
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "frame: header_len %u exceeds the cap of %u bytes",
                         (unsigned)header_len, (unsigned)lim->max_header);
  if (type == IBPT_MSG_SCENE || type == IBPT_MSG_RESULT) {
    uint64_t cap = type == IBPT_MSG_SCENE ? lim->max_scene_payload : lim->max_result_payload;
    if (payload_len > cap)
      return ibpt_diag_set(diag, IBPT_ETOOBIG,
                           "frame: payload_len %llu exceeds the cap of %llu bytes for %s",
                           (unsigned long long)payload_len, (unsigned long long)cap,
                           type_name(type));
  } else if (payload_len != 0) {
    return ibpt_diag_set(diag, IBPT_EPARSE,
                         "frame: payload_len %llu on a %s frame, which carries no payload",
                         (unsigned long long)payload_len, type_name(type));
  }
  /* The sum must fit a size_t and the long long that ibpt_frame_parse
   * returns, whatever caps the caller configured. */
  uint64_t max_total = (uint64_t)LLONG_MAX < (uint64_t)SIZE_MAX ? (uint64_t)LLONG_MAX
                                                                : (uint64_t)SIZE_MAX;
  uint64_t head = (uint64_t)IBPT_WIRE_FRAME_HEADER + header_len;
  if (payload_len > max_total - head)
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "frame: payload_len %llu does not fit in memory",
                         (unsigned long long)payload_len);
  fx->type = type;
  fx->header_len = header_len;
  fx->payload_len = payload_len;
  fx->total = (size_t)(head + payload_len);
  return 0;
}

/*
 * Parses one frame from `len` bytes at `buf` (never past `len`). Returns
 * the frame's size and fills `*frame` (pointing into `buf`), 0 when more
 * bytes are needed, or IBPT_EPARSE / IBPT_ETOOBIG with `diag` naming the
 * field. The fixed header is checked as soon as 24 bytes are present, the
 * magic as soon as its first byte is, and the JSON header's first byte
 * ('{') as soon as it is. `lim` NULL means the default caps.
 */
long long ibpt_frame_parse(const char *buf, size_t len, const ibpt_wire_limits_t *lim,
                           ibpt_frame_t *frame, ibpt_diag_t *diag) {
  ibpt_wire_limits_t def;
  if (lim == NULL) {
    ibpt_wire_limits_default(&def);
    lim = &def;
  }
  if (len == 0) return 0;
  const unsigned char *b = (const unsigned char *)buf;
  fixed_t fx = {0};
  int rc = check_fixed(b, len, lim, &fx, diag);
  if (rc < 0) return rc;
  if (rc > 0) return 0;
  if (len > IBPT_WIRE_FRAME_HEADER && b[IBPT_WIRE_FRAME_HEADER] != '{')
    return ibpt_diag_set(diag, IBPT_EPARSE,
                         "frame: the JSON header of a %s frame starts with byte 0x%02x, not '{'",
                         type_name(fx.type), (unsigned)b[IBPT_WIRE_FRAME_HEADER]);
  if (len < fx.total) return 0;
  frame->type = fx.type;
  frame->header = buf + IBPT_WIRE_FRAME_HEADER;
  frame->header_len = fx.header_len;
  frame->payload = buf + IBPT_WIRE_FRAME_HEADER + fx.header_len;
  frame->payload_len = fx.payload_len;
  return (long long)fx.total;
}

/*
 * Builds a frame of `type` from `header_len` bytes of JSON (2 .. 2^32-1)
 * and an optional payload. On success `*out` holds a malloc'ed buffer that
 * the caller frees; on failure (IBPT_EINVAL, IBPT_ENOMEM) `*out` is
 * {NULL, 0}. It does not check caps: the receiver does.
 */
int ibpt_frame_encode(uint16_t type, const char *header_json, size_t header_len,
                      const void *payload, size_t payload_len, ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  if (type < IBPT_MSG_HELLO || type >= IBPT_MSG_TYPE_END_ || header_json == NULL ||
      header_len < WIRE_MIN_HEADER || header_len > UINT32_MAX ||
      (payload == NULL && payload_len != 0))
    return IBPT_EINVAL;
  size_t head = IBPT_WIRE_FRAME_HEADER + header_len;
  if (payload_len > SIZE_MAX - head || head + payload_len > (uint64_t)LLONG_MAX)
    return IBPT_EINVAL;
  unsigned char *p = malloc(head + payload_len);
  if (p == NULL) return IBPT_ENOMEM;
  put_u32(p, IBPT_WIRE_MAGIC);
  put_u16(p + 4, (uint16_t)IBPT_WIRE_VERSION);
  put_u16(p + 6, type);
  put_u32(p + 8, (uint32_t)header_len);
  put_u32(p + 12, 0);
  put_u64(p + 16, (uint64_t)payload_len);
  memcpy(p + IBPT_WIRE_FRAME_HEADER, header_json, header_len);
  if (payload_len > 0) memcpy(p + head, payload, payload_len);
  out->base = (char *)p;
  out->len = head + payload_len;
  return 0;
}

struct ibpt_frame_reader {
  ibpt_wire_limits_t lim;
  ibpt_frame_cb on_frame;
  void *user;
  int err;                                   /* the error that stopped the stream, or 0 */
  unsigned char hdr[IBPT_WIRE_FRAME_HEADER]; /* a fixed header still arriving */
  size_t hdr_have;
  char *buf;    /* the frame being assembled once its fixed header passed */
  size_t cap;   /* bytes allocated at `buf` */
  size_t have;  /* bytes of the frame in `buf` */
  size_t total; /* the frame's size */
  ibpt_frame_head_cb on_head; /* NULL: every frame is buffered whole */
  int head_done;              /* on_head has seen the current frame */
  uint64_t skip;              /* payload bytes of a skipped frame still to discard */
};

/*
 * Creates a reader with a copy of `lim` (NULL: the defaults) that calls
 * `on_frame(user, frame)` for every complete frame. Returns NULL when out
 * of memory. The caller frees it with ibpt_frame_reader_free().
 */
ibpt_frame_reader_t *ibpt_frame_reader_new(const ibpt_wire_limits_t *lim, ibpt_frame_cb on_frame,
                                           void *user) {
  if (on_frame == NULL) return NULL;
  ibpt_frame_reader_t *r = calloc(1, sizeof(*r));
  if (r == NULL) return NULL;
  if (lim != NULL)
    r->lim = *lim;
  else
    ibpt_wire_limits_default(&r->lim);
  r->on_frame = on_frame;
  r->user = user;
  return r;
}

static void reader_drop(ibpt_frame_reader_t *r) {
  free(r->buf);
  r->buf = NULL;
  r->cap = r->have = r->total = 0;
  r->hdr_have = 0;
  r->head_done = 0;
}

/* Sets the callback that sees each frame's headers before its payload
 * (NULL: none). */
void ibpt_frame_reader_set_head_cb(ibpt_frame_reader_t *r, ibpt_frame_head_cb on_head) { r->on_head = on_head; }

/* The JSON header of the frame being assembled has arrived whole (and
 * its payload not yet): on_head judges it. 0: go on buffering; 1: its
 * payload is discarded as it arrives (r->skip); < 0: the stream fails. */
static int reader_head(ibpt_frame_reader_t *r) {
  ibpt_frame_t head;
  uint32_t header_len = get_u32((const unsigned char *)r->buf + 8);
  head.type = get_u16((const unsigned char *)r->buf + 6);
  head.header = r->buf + IBPT_WIRE_FRAME_HEADER;
  head.header_len = header_len;
  head.payload = NULL;
  head.payload_len = get_u64((const unsigned char *)r->buf + 16);
  r->head_done = 1;
  int rc = r->on_head(r->user, &head);
  if (rc < 0) return rc;
  if (rc == IBPT_FRAME_SKIP) {
    r->skip = head.payload_len - (r->have - IBPT_WIRE_FRAME_HEADER - header_len);
    reader_drop(r);
  }
  return 0;
}

static int reader_fail(ibpt_frame_reader_t *r, int err) {
  reader_drop(r);
  r->err = err;
  return err;
}

/* Makes room for `need` bytes of the current frame (need <= r->total). */
static int reader_reserve(ibpt_frame_reader_t *r, size_t need, ibpt_diag_t *diag) {
  if (need <= r->cap) return 0;
  size_t cap = r->cap > 0 ? r->cap : WIRE_READER_FIRST_CHUNK;
  while (cap < need) cap = cap > r->total / 2 ? r->total : cap * 2;
  if (cap > r->total) cap = r->total;
  char *p = realloc(r->buf, cap);
  if (p == NULL)
    return ibpt_diag_set(diag, IBPT_ENOMEM, "frame reader: out of memory for a %zu-byte frame",
                         r->total);
  r->buf = p;
  r->cap = cap;
  return 0;
}

/*
 * Feeds `len` bytes that arrived on the stream. Calls on_frame for each
 * frame completed, in order; a frame that lies whole inside `data` is
 * handed over in place, the rest are assembled in one buffer that holds
 * at most one frame (grown as its bytes arrive). Returns 0, a parse error
 * (with `diag` set), IBPT_ENOMEM, or the first non-zero value on_frame
 * returned (then `diag` is left as it was: on_frame reports through its
 * `user`). After an error every later call fails with the same code.
 * on_frame must not feed or free the reader it is called from.
 */
int ibpt_frame_reader_feed(ibpt_frame_reader_t *r, const char *data, size_t len,
                           ibpt_diag_t *diag) {
  if (r->err != 0)
    return ibpt_diag_set(diag, r->err, "frame reader: the stream already failed (%s)",
                         ibpt_strerror(r->err));
  while (len > 0) {
    ibpt_frame_t frame;
    fixed_t fx;
    if (r->skip > 0) { /* a skipped frame's payload: never held */
      size_t n = r->skip < len ? (size_t)r->skip : len;
      r->skip -= n;
      data += n;
      len -= n;
      continue;
    }
    if (r->buf == NULL && r->hdr_have == 0) {
      long long n = ibpt_frame_parse(data, len, &r->lim, &frame, diag);
      if (n < 0) return reader_fail(r, (int)n);
      if (n > 0) {
        int rc = 0;
        if (r->on_head && frame.payload_len > 0) {
          ibpt_frame_t head = frame;
          head.payload = NULL;
          rc = r->on_head(r->user, &head);
          if (rc < 0) return reader_fail(r, rc);
        }
        if (rc != IBPT_FRAME_SKIP) rc = r->on_frame(r->user, &frame);
        else rc = 0;
        if (rc != 0) return reader_fail(r, rc);
        data += n;
        len -= (size_t)n;
        continue;
      }
      if (len < IBPT_WIRE_FRAME_HEADER) {
        memcpy(r->hdr, data, len);
        r->hdr_have = len;
        return 0;
      }
      /* A frame longer than what arrived: its fixed header passed. */
      int rc = check_fixed((const unsigned char *)data, len, &r->lim, &fx, diag);
      if (rc < 0) return reader_fail(r, rc);
      r->total = fx.total;
      /* With on_head, the payload waits until the headers are judged. */
      size_t head = IBPT_WIRE_FRAME_HEADER + fx.header_len;
      size_t take = r->on_head && fx.payload_len > 0 && len > head ? head : len;
      rc = reader_reserve(r, take, diag);
      if (rc < 0) return reader_fail(r, rc);
      memcpy(r->buf, data, take);
      r->have = take;
      data += take;
      len -= take;
      if (r->on_head && fx.payload_len > 0 && r->have == head && (rc = reader_head(r)) < 0)
        return reader_fail(r, rc);
      continue;
    }
    if (r->buf == NULL) {
      size_t n = IBPT_WIRE_FRAME_HEADER - r->hdr_have;
      if (n > len) n = len;
      memcpy(r->hdr + r->hdr_have, data, n);
      r->hdr_have += n;
      data += n;
      len -= n;
      int rc = check_fixed(r->hdr, r->hdr_have, &r->lim, &fx, diag);
      if (rc < 0) return reader_fail(r, rc);
      if (rc > 0) continue; /* still part of the fixed header: len is 0 */
      r->total = fx.total;
      rc = reader_reserve(r, IBPT_WIRE_FRAME_HEADER, diag);
      if (rc < 0) return reader_fail(r, rc);
      memcpy(r->buf, r->hdr, IBPT_WIRE_FRAME_HEADER);
      r->have = IBPT_WIRE_FRAME_HEADER;
      r->hdr_have = 0;
      continue;
    }
    size_t n = r->total - r->have;
    size_t head = IBPT_WIRE_FRAME_HEADER + get_u32((const unsigned char *)r->buf + 8);
    int judge = r->on_head && !r->head_done && r->total > head;
    if (judge && n > head - r->have) n = head - r->have; /* up to the payload, then on_head */
    if (n > len) n = len;
    int rc = reader_reserve(r, r->have + n, diag);
    if (rc < 0) return reader_fail(r, rc);
    memcpy(r->buf + r->have, data, n);
    r->have += n;
    data += n;
    len -= n;
    if (judge && r->have == head) {
      if (r->buf[IBPT_WIRE_FRAME_HEADER] != '{') { /* as ibpt_frame_parse says it */
        long long bad = ibpt_frame_parse(r->buf, r->have, &r->lim, &frame, diag);
        return reader_fail(r, bad < 0 ? (int)bad : IBPT_EPARSE);
      }
      if ((rc = reader_head(r)) < 0) return reader_fail(r, rc);
      if (r->buf == NULL) continue; /* skipped */
    }
    long long got = ibpt_frame_parse(r->buf, r->have, &r->lim, &frame, diag);
    if (got < 0) return reader_fail(r, (int)got);
    if (got == 0) continue; /* the frame needs more: len is 0 */
    rc = r->on_frame(r->user, &frame);
    reader_drop(r);
    if (rc != 0) return reader_fail(r, rc);
  }
  return 0;
}

/*
 * Returns the bytes of the current, incomplete frame that the reader
 * holds: never more than one frame.
 */
size_t ibpt_frame_reader_buffered(const ibpt_frame_reader_t *r) {
  if (r->skip > 0) return 0;
  return r->buf != NULL ? r->have : r->hdr_have;
}

/* Copies `lim` into the reader; frames after the current one use it. */
void ibpt_frame_reader_set_limits(ibpt_frame_reader_t *r, const ibpt_wire_limits_t *lim) { r->lim = *lim; }

/* Frees the reader and any partial frame it holds; NULL is allowed. */
void ibpt_frame_reader_free(ibpt_frame_reader_t *r) {
  if (r == NULL) return;
  free(r->buf);
  free(r);
}

uint64_t ibpt_zstd_bound(uint64_t len) {
  if (len > (uint64_t)SIZE_MAX) return UINT64_MAX;
  size_t b = ZSTD_compressBound((size_t)len);
  return ZSTD_isError(b) || b == 0 ? UINT64_MAX : (uint64_t)b;
}

/*
 * Compresses `len` bytes at `data` with zstd at `level` (as ZSTD_compress
 * takes it) into one frame that records its content size. `*out` receives
 * a malloc'ed buffer the caller frees. Returns 0, IBPT_ENOMEM, or
 * IBPT_EINVAL if zstd refused; on failure `*out` is {NULL, 0}.
 */
int ibpt_zstd_compress(const void *data, size_t len, int level, ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  if (data == NULL && len != 0) return IBPT_EINVAL;
  static const char empty = 0;
  if (data == NULL) data = &empty;
  size_t bound = ZSTD_compressBound(len);
  if (ZSTD_isError(bound)) return IBPT_EINVAL;
  char *p = malloc(bound);
  if (p == NULL) return IBPT_ENOMEM;
  size_t n = ZSTD_compress(p, bound, data, len, level);
  if (ZSTD_isError(n)) {
    free(p);
    return IBPT_EINVAL;
  }
  char *shrunk = realloc(p, n);
  out->base = shrunk != NULL ? shrunk : p;
  out->len = n;
  return 0;
}

/*
 * Decompresses one zstd frame of exactly `len` bytes whose recorded
 * content size must equal `raw_size`, which must be <= `cap`; both are
 * checked before anything is allocated, and a frame that does not record
 * its size is refused. Returns 0 with `*out` a malloc'ed buffer of
 * raw_size bytes (at least 1 allocated) that the caller frees, or
 * IBPT_ETOOBIG / IBPT_EFORMAT / IBPT_ENOMEM with `*out` NULL and `diag`
 * set.
 */
int ibpt_zstd_decompress(const void *data, size_t len, size_t raw_size, size_t cap, void **out,
                         ibpt_diag_t *diag) {
  *out = NULL;
  if (raw_size > cap)
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "zstd: raw_size %zu exceeds the cap of %zu bytes",
                         raw_size, cap);
  if (data == NULL || len == 0)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "zstd: the payload is empty");
  unsigned long long content = ZSTD_getFrameContentSize(data, len);
  if (content == ZSTD_CONTENTSIZE_ERROR)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "zstd: the payload is not a zstd frame");
  if (content == ZSTD_CONTENTSIZE_UNKNOWN)
    return ibpt_diag_set(diag, IBPT_EFORMAT,
                         "zstd: the frame does not record its content size");
  if (content != (unsigned long long)raw_size)
    return ibpt_diag_set(diag, IBPT_EFORMAT,
                         "zstd: the frame holds %llu bytes but raw_size says %zu", content,
                         raw_size);
  size_t frame_len = ZSTD_findFrameCompressedSize(data, len);
  if (ZSTD_isError(frame_len))
    return ibpt_diag_set(diag, IBPT_EFORMAT, "zstd: the frame is truncated or corrupt (%s)",
                         ZSTD_getErrorName(frame_len));
  if (frame_len != len)
    return ibpt_diag_set(diag, IBPT_EFORMAT,
                         "zstd: %zu bytes follow the frame's %zu (one frame expected)",
                         len - frame_len, frame_len);
  void *p = malloc(raw_size > 0 ? raw_size : 1);
  if (p == NULL)
    return ibpt_diag_set(diag, IBPT_ENOMEM, "zstd: out of memory for %zu bytes", raw_size);
  size_t n = ZSTD_decompress(p, raw_size, data, len);
  if (ZSTD_isError(n) || n != raw_size) {
    free(p);
    return ibpt_diag_set(diag, IBPT_EFORMAT, "zstd: the frame is corrupt (%s)",
                         ZSTD_isError(n) ? ZSTD_getErrorName(n) : "short output");
  }
  *out = p;
  return 0;
}

int ibpt_sha256(const void *data, size_t len, ibpt_sha256_t *out) {
  static const unsigned char empty = 0;
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int md_len = 0;
  memset(out, 0, sizeof(*out));
  if (data == NULL) data = &empty;
  if (EVP_Digest(data, len, md, &md_len, EVP_sha256(), NULL) != 1 || md_len != IBPT_SHA256_LEN) return IBPT_ENOMEM;
  memcpy(out->b, md, IBPT_SHA256_LEN);
  return 0;
}

void ibpt_sha256_hex(const void *data, size_t len, char out[IBPT_SHA256_HEX_LEN]) {
  ibpt_sha256_t h;
  out[0] = '\0';
  if (ibpt_sha256(data, len, &h) == 0) ibpt_sha256_to_hex(&h, out);
}
