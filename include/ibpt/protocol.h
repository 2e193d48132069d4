/*
 * The worker <-> coordinator wire protocol over TCP.
 *
 * A frame is a fixed 24-byte little-endian header, a JSON header (a UTF-8
 * object, parsed with cJSON) and a binary payload:
 *
 *   offset size field
 *   0      4    magic        "IBPW" (0x57504249 read as little-endian u32)
 *   4      2    version      IBPT_WIRE_VERSION
 *   6      2    type         ibpt_msg_type_t
 *   8      4    header_len   bytes of JSON, 2 .. limits.max_header
 *   12     4    reserved     must be 0
 *   16     8    payload_len  bytes of payload, 0 .. the cap of its type
 *
 * Every length is checked against its cap before anything is allocated; a
 * violation is an error that names the field, after which the peer closes
 * the connection. Images and scenes in payloads are zstd-compressed.
 *
 * Messages (JSON keys; unknown keys are ignored for forward compatibility,
 * missing or ill-typed required keys are errors):
 *   HELLO      w->d  name, token, protocol (= version), devices[] {index, name,
 *                    vendor, type "gpu"|"cpu"|"other", compute_units, memory},
 *                    scenes[] (hashes already cached), optional tags[] (at
 *                    most IBPT_WIRE_MAX_TAGS names, see ibpt_tag_ok; a daemon
 *                    that predates them ignores them), optional pt_boost_max
 *                    (the largest ASSIGN pt_boost it renders, 1..
 *                    IBPT_WIRE_PT_BOOST_MAX; absent: 1, a worker that
 *                    predates the PT multiplier map and renders every
 *                    ASSIGN with m = 1, so it gets no job with pt_boost > 1),
 *                    optional pt_map (the map rule it computes, see
 *                    IBPT_WIRE_PT_MAP_RULE; absent: 1; a worker whose rule
 *                    is not the daemon's gets no job with pt_boost > 1),
 *                    optional mis (the MIS weights' rule its kernels
 *                    follow, see IBPT_WIRE_MIS_RULE; absent: 1; a worker
 *                    whose rule is not the daemon's gets no ibpt job)
 *   WELCOME    d->w  worker_id, heartbeat_ms
 *   SCENE_REQ  w->d  scene
 *   SCENE      d->w  scene, raw_size; payload = zstd(compiled blob)
 *   ASSIGN     d->w  assignment, job, device, technique "pt"|"lt", scene,
 *                    sample_begin, sample_count, seed, width, height,
 *                    max_depth, rr_depth, n_pt, n_lt, optional pt_boost
 *                    (the job's PT multiplier map K, 1..IBPT_WIRE_PT_BOOST_MAX;
 *                    absent: 1; the worker recomputes the map from the
 *                    scene with ibpt_pt_map_compute and both passes use it)
 *   RESULT     w->d  assignment, job, device, technique, sample_begin,
 *                    sample_count, width, height, rays, seconds, raw_size,
 *                    optional shuffle (4: the float bytes are stored as four
 *                    planes, all first bytes, then all second bytes...,
 *                    which zstd compresses better);
 *                    payload = zstd(float32 R,G,B unnormalised sums, row-major)
 *   HEARTBEAT  both  time_ms; from a worker also devices[] {index, state
 *                    "idle"|"busy"|"failed", samples_per_second}
 *   CANCEL     d->w  job (and optionally assignment), optional ended_scene
 *                    (the job ended and no open job of the daemon uses
 *                    that scene: the worker frees the scene and its PT
 *                    maps once no assignment of it is queued or running;
 *                    the daemon sends it again before a later ASSIGN of
 *                    it; a worker that predates it ignores the key and
 *                    keeps its cache of 8 scenes)
 *   DEVICE_FAILED w->d device, assignment, reason
 *   BYE        both  reason
 *   ERROR      both  message (the sender closes after it)
 * Scene hashes are 64 hex digits (SHA-256 of the compiled blob); ids are
 * decimal strings of unsigned 64-bit numbers.
 */
#ifndef IBPT_PROTOCOL_H
#define IBPT_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/base.h"

#define IBPT_WIRE_MAGIC 0x57504249u
#define IBPT_WIRE_VERSION 1u
#define IBPT_WIRE_FRAME_HEADER 24u

typedef enum {
  IBPT_MSG_HELLO = 1,
  IBPT_MSG_WELCOME = 2,
  IBPT_MSG_SCENE_REQ = 3,
  IBPT_MSG_SCENE = 4,
  IBPT_MSG_ASSIGN = 5,
  IBPT_MSG_RESULT = 6,
  IBPT_MSG_HEARTBEAT = 7,
  IBPT_MSG_CANCEL = 8,
  IBPT_MSG_DEVICE_FAILED = 9,
  IBPT_MSG_BYE = 10,
  IBPT_MSG_ERROR = 11,
  IBPT_MSG_TYPE_END_
} ibpt_msg_type_t;

/* Caps on a frame; ibpt_wire_limits_default() gives the documented ones. */
typedef struct {
  uint32_t max_header;       /* JSON header bytes: 64 KiB */
  uint64_t max_scene_payload; /* compressed scene: 1 GiB */
  uint64_t max_scene_raw;     /* decompressed scene blob: 2 GiB */
  uint64_t max_result_payload; /* compressed image: 1 GiB */
  uint64_t max_result_raw;     /* decompressed image: 768 MiB (8192^2 RGB float) */
} ibpt_wire_limits_t;

void ibpt_wire_limits_default(ibpt_wire_limits_t *lim);

/* A decoded frame; `header` and `payload` point into the buffer parsed. */
typedef struct {
  uint16_t type;
  const char *header;
  uint32_t header_len;
  const char *payload;
  uint64_t payload_len;
} ibpt_frame_t;

/*
 * Parses one frame from `len` bytes at `buf` (never reads past `len`,
 * needs no NUL). Returns the number of bytes the frame takes (> 0) and
 * fills `*frame`, 0 when more bytes are needed, or a negative code
 * (IBPT_EPARSE for a bad magic/version/type/reserved field, IBPT_ETOOBIG
 * for a length over its cap) with `diag` naming the field. Checks the
 * fixed header before waiting for the rest, so a bad length is refused
 * after 24 bytes.
 */
long long ibpt_frame_parse(const char *buf, size_t len, const ibpt_wire_limits_t *lim,
                           ibpt_frame_t *frame, ibpt_diag_t *diag);

/*
 * Builds a frame. `header_json` is `header_len` bytes of JSON; the payload
 * may be empty. `*out` receives a malloc'ed buffer the caller frees.
 */
int ibpt_frame_encode(uint16_t type, const char *header_json, size_t header_len,
                      const void *payload, size_t payload_len, ibpt_buf_t *out);

/*
 * Incremental reader for a byte stream: feed it whatever arrived; it calls
 * `on_frame` for each complete frame (the frame's pointers are valid only
 * during the call) and returns 0, or the first error (the connection must
 * then be closed). It holds at most one frame's bytes, allocated only after
 * the fixed header passed the caps.
 */
typedef struct ibpt_frame_reader ibpt_frame_reader_t;
typedef int (*ibpt_frame_cb)(void *user, const ibpt_frame_t *frame);
ibpt_frame_reader_t *ibpt_frame_reader_new(const ibpt_wire_limits_t *lim, ibpt_frame_cb on_frame,
                                           void *user);
int ibpt_frame_reader_feed(ibpt_frame_reader_t *r, const char *data, size_t len,
                           ibpt_diag_t *diag);
/* Bytes currently buffered (for stall and memory accounting). */
size_t ibpt_frame_reader_buffered(const ibpt_frame_reader_t *r);
void ibpt_frame_reader_free(ibpt_frame_reader_t *r);
/*
 * Optional: a callback that sees each frame that carries a payload once
 * its fixed and JSON headers have arrived, before any payload byte is
 * buffered (`head->payload` NULL, `payload_len` as declared), so that a
 * receiver can bound a payload by what the frame says it is for (the
 * daemon: a RESULT by its assignment's film). It returns 0 (buffer the
 * frame and call on_frame as usual), IBPT_FRAME_SKIP (the payload is
 * discarded as it arrives, never held, and on_frame is not called for
 * it) or a negative code (the stream fails with it, as a non-zero
 * on_frame's: the callback reports through its `user`).
 */
#define IBPT_FRAME_SKIP 1
typedef int (*ibpt_frame_head_cb)(void *user, const ibpt_frame_t *head);
void ibpt_frame_reader_set_head_cb(ibpt_frame_reader_t *r, ibpt_frame_head_cb on_head);
/* Replaces the reader's caps with a copy of `lim` from the next frame on
 * (may be called from on_frame: tight caps before authentication, the
 * usual ones after). */
void ibpt_frame_reader_set_limits(ibpt_frame_reader_t *r, const ibpt_wire_limits_t *lim);

/* zstd helpers. Compress: `*out` malloc'ed. Decompress: the frame's
 * content size must equal `raw_size` (<= cap), else IBPT_EFORMAT. */
int ibpt_zstd_compress(const void *data, size_t len, int level, ibpt_buf_t *out);
/* The largest frame ibpt_zstd_compress makes of `len` bytes (zstd's
 * compress bound; UINT64_MAX when `len` is beyond what zstd takes). */
uint64_t ibpt_zstd_bound(uint64_t len);
int ibpt_zstd_decompress(const void *data, size_t len, size_t raw_size, size_t cap, void **out,
                         ibpt_diag_t *diag);

/* The SHA-256 of `len` bytes (ibpt_sha256_t, ibpt/base.h): 0, or
 * IBPT_ENOMEM should OpenSSL fail (`*out` zeroed). */
int ibpt_sha256(const void *data, size_t len, ibpt_sha256_t *out);
/* The same in its text form (ibpt_sha256_to_hex); should OpenSSL fail,
 * `out` is the empty string, which no hash check accepts. */
void ibpt_sha256_hex(const void *data, size_t len, char out[IBPT_SHA256_HEX_LEN]);

#define IBPT_WIRE_NAME_MAX 128
#define IBPT_WIRE_TOKEN_MAX 256
#define IBPT_WIRE_MAX_DEVICES 64
#define IBPT_WIRE_REASON_MAX 512
/* Worker tags (--tag gpu,a100) and a job's required tags: a fleet needs a
 * few classes (vendor, model, memory size, pool), not an inventory. */
#define IBPT_WIRE_MAX_TAGS 16
#define IBPT_WIRE_TAG_MAX 32 /* bytes with the NUL: names of 1..31 bytes */
/* ASSIGN's pt_boost cap: IBPT_PT_BOOST_MAX of ibpt/device.h (one PT
 * sample is at most that many paths; worker/farm.c checks they agree). */
#define IBPT_WIRE_PT_BOOST_MAX 16u
/* The PT multiplier map rule of this build (HELLO's pt_map): 1, K at the
 * pixels that see a specular surface first (the first map); 2, also 4K
 * where such a pixel shows a caustic (ibpt_pt_map_classify). Every worker
 * of a job must compute the same map (both passes' weights use it), so a
 * job with pt_boost > 1 goes only to workers of the daemon's rule. */
#define IBPT_WIRE_PT_MAP_RULE 2u
/* The largest pt_map a HELLO may carry (a byte; later rules decode). */
#define IBPT_WIRE_PT_MAP_RULE_MAX 255u
/* The MIS weights' rule of this build's kernels (HELLO's mis): 1, the
 * density ratio at a mirror or glass vertex counted as 1; 2, that ratio
 * exact with shading normals (mis_delta_ratio in kernels/integrator/mis.h);
 * 3, the light seen directly left to VI where the blob's light says so
 * (IBPT_LIGHT_FLAG_NO_DIRECT_LE, mis_direct_le). An ibpt job's PT and LT passes must weigh every path by the same rule,
 * or the weights of a path do not sum to one and the image is biased;
 * pt-only and lt-only jobs use one pass's strategies, whose weights sum to
 * one under either rule. So an ibpt job goes only to workers of the
 * daemon's rule. Change it with any change of the weights. */
#define IBPT_WIRE_MIS_RULE 3u
/* The largest mis a HELLO may carry (later rules decode). */
#define IBPT_WIRE_MIS_RULE_MAX 255u

/* 1 when s[0..n) is a tag: 1..31 bytes of [a-z0-9_.-] starting with a
 * letter or digit. */
int ibpt_tag_ok(const char *s, size_t n);
/*
 * Parses a comma-separated tag list (`len` bytes, no NUL needed) into
 * `tags`, without duplicates. Returns 0 with *n set, or IBPT_EINVAL with
 * the reason (an empty or bad name, more than IBPT_WIRE_MAX_TAGS).
 */
int ibpt_tags_parse(const char *list, size_t len, char tags[][IBPT_WIRE_TAG_MAX], uint32_t *n, ibpt_diag_t *diag);

typedef struct {
  uint32_t index;
  char name[IBPT_WIRE_NAME_MAX];
  char vendor[IBPT_WIRE_NAME_MAX];
  char type[8]; /* "gpu", "cpu" or "other" */
  uint32_t compute_units;
  uint64_t memory;
} ibpt_wire_device_t;

typedef struct {
  char name[IBPT_WIRE_NAME_MAX];
  char token[IBPT_WIRE_TOKEN_MAX];
  uint32_t protocol;
  uint32_t num_devices;
  ibpt_wire_device_t devices[IBPT_WIRE_MAX_DEVICES];
  uint32_t num_scenes;
  char scenes[IBPT_WIRE_MAX_DEVICES][IBPT_SHA256_HEX_LEN]; /* cached scene hashes, at most 64 listed */
  uint32_t num_tags;                       /* 0 when the key is absent */
  char tags[IBPT_WIRE_MAX_TAGS][IBPT_WIRE_TAG_MAX];
  uint32_t pt_boost_max; /* 1 when the key is absent (written only when > 1) */
  uint32_t pt_map;       /* the map rule; 1 when the key is absent (written only when > 1) */
  uint32_t mis;          /* the MIS weights' rule; 1 when the key is absent (written only when > 1) */
} ibpt_msg_hello_t;

typedef struct {
  uint64_t assignment, job;
  uint32_t device;
  uint32_t technique; /* IBPT_TECHNIQUE_PT or IBPT_TECHNIQUE_LT (ibpt/base.h) */
  char scene[IBPT_SHA256_HEX_LEN];
  uint32_t sample_begin, sample_count, seed;
  uint32_t width, height, max_depth, rr_depth;
  float n_pt, n_lt;
  uint32_t pt_boost; /* PT multiplier map K; 0 or 1: none (the key is written only when > 1) */
} ibpt_msg_assign_t;

typedef struct {
  uint64_t assignment, job;
  uint32_t device, technique;
  uint32_t sample_begin, sample_count;
  uint32_t width, height;
  uint64_t rays;
  double seconds;
  uint64_t raw_size;
  uint32_t shuffle; /* 0 or 4 (byte planes); the encoder always writes 4 */
} ibpt_msg_result_t;

typedef struct {
  uint64_t time_ms;
  uint32_t num_devices;
  struct {
    uint32_t index;
    char state[8]; /* "idle", "busy", "failed" */
    double samples_per_second;
  } devices[IBPT_WIRE_MAX_DEVICES];
} ibpt_msg_heartbeat_t;

/*
 * Typed messages: encode builds a whole frame (header JSON and payload);
 * decode reads a frame's JSON header (payload left to the caller), checks
 * every required key's presence, type and range, and names the bad key in
 * `diag`. Returns 0 or IBPT_EPARSE.
 */
int ibpt_msg_hello_encode(const ibpt_msg_hello_t *m, ibpt_buf_t *out);
int ibpt_msg_hello_decode(const ibpt_frame_t *f, ibpt_msg_hello_t *m, ibpt_diag_t *diag);
int ibpt_msg_welcome_encode(const char *worker_id, uint32_t heartbeat_ms, ibpt_buf_t *out);
int ibpt_msg_welcome_decode(const ibpt_frame_t *f, char worker_id[32], uint32_t *heartbeat_ms,
                            ibpt_diag_t *diag);
int ibpt_msg_scene_req_encode(const char scene[IBPT_SHA256_HEX_LEN], ibpt_buf_t *out);
int ibpt_msg_scene_req_decode(const ibpt_frame_t *f, char scene[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag);
/* SCENE compresses `blob` itself. */
int ibpt_msg_scene_encode(const char scene[IBPT_SHA256_HEX_LEN], const void *blob, size_t len, ibpt_buf_t *out);
int ibpt_msg_scene_decode(const ibpt_frame_t *f, char scene[IBPT_SHA256_HEX_LEN], uint64_t *raw_size,
                          ibpt_diag_t *diag);
int ibpt_msg_assign_encode(const ibpt_msg_assign_t *m, ibpt_buf_t *out);
int ibpt_msg_assign_decode(const ibpt_frame_t *f, ibpt_msg_assign_t *m, ibpt_diag_t *diag);
/* RESULT compresses the width*height*3 floats `rgb` itself and sets raw_size. */
int ibpt_msg_result_encode(const ibpt_msg_result_t *m, const float *rgb, ibpt_buf_t *out);
/* The one RESULT builder (worker, fake workers, simulators): `*m` answers
 * assignment `*a` (its ids, device, technique, samples and film) with the
 * `rays` and `seconds` measured; raw_size and shuffle are left to the
 * encoder. _encode_for builds and encodes it in one call. */
void ibpt_msg_result_init(ibpt_msg_result_t *m, const ibpt_msg_assign_t *a, uint64_t rays,
                          double seconds);
int ibpt_msg_result_encode_for(const ibpt_msg_assign_t *a, const float *rgb, uint64_t rays,
                               double seconds, ibpt_buf_t *out);
int ibpt_msg_result_decode(const ibpt_frame_t *f, ibpt_msg_result_t *m, ibpt_diag_t *diag);
/* A decoded RESULT's image: decompresses the payload (raw_size <= `cap`)
 * and undoes the byte planes; `*rgb` receives width*height*3 malloc'ed
 * floats the caller frees. Returns 0 or an error with a reason. */
int ibpt_msg_result_image(const ibpt_frame_t *f, const ibpt_msg_result_t *m, size_t cap, float **rgb,
                          ibpt_diag_t *diag);
int ibpt_msg_heartbeat_encode(const ibpt_msg_heartbeat_t *m, ibpt_buf_t *out);
int ibpt_msg_heartbeat_decode(const ibpt_frame_t *f, ibpt_msg_heartbeat_t *m, ibpt_diag_t *diag);
int ibpt_msg_cancel_encode(uint64_t job, uint64_t assignment, ibpt_buf_t *out);
int ibpt_msg_cancel_decode(const ibpt_frame_t *f, uint64_t *job, uint64_t *assignment,
                           ibpt_diag_t *diag);
/* CANCEL with its optional ended_scene (NULL or "" when absent; decoded
 * as "" when absent); the two above leave it out. */
int ibpt_msg_cancel_encode_ex(uint64_t job, uint64_t assignment, const char *ended_scene, ibpt_buf_t *out);
int ibpt_msg_cancel_decode_ex(const ibpt_frame_t *f, uint64_t *job, uint64_t *assignment,
                              char ended_scene[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag);
int ibpt_msg_device_failed_encode(uint32_t device, uint64_t assignment, const char *reason,
                                  ibpt_buf_t *out);
int ibpt_msg_device_failed_decode(const ibpt_frame_t *f, uint32_t *device, uint64_t *assignment,
                                  char reason[IBPT_WIRE_REASON_MAX], ibpt_diag_t *diag);
/* BYE and ERROR carry one string: "reason" or "message". */
int ibpt_msg_text_encode(uint16_t type, const char *text, ibpt_buf_t *out);
int ibpt_msg_text_decode(const ibpt_frame_t *f, char text[IBPT_WIRE_REASON_MAX],
                         ibpt_diag_t *diag);

/*
 * Token files: one token on the first line. A daemon started without
 * --auth leaves DATA/admin.token and DATA/worker.token; clients and workers
 * on the same machine look for them in $IBPT_DATA, ./ibpt-data and
 * /var/lib/ibpt, in that order, when no token is given.
 */

/* Longest token a file may hold (tokens are 64 hex digits). */
#define IBPT_TOKEN_FILE_MAX 256

/* Reads the first line of `path` into `out`: 0, the failing fopen's
 * -errno, IBPT_EPARSE for an empty first line or file, or IBPT_ETOOBIG for
 * a line of `cap` bytes or more (or above IBPT_TOKEN_FILE_MAX). */
int ibpt_token_read(const char *path, char *out, size_t cap);

/* Looks for file `name` ("admin.token", "worker.token") in the default
 * places; 0 and the token in `out`, or IBPT_ENOTFOUND when no place has a
 * readable one. */
int ibpt_token_find(const char *name, char *out, size_t cap);

/* As ibpt_token_find(), and copies the folder the token was found in
 * into `dir` (`dir_cap` bytes; may be NULL). A found token is only for
 * the daemon that owns that folder: see IBPT_DAEMON_ADDR_FILE. */
int ibpt_token_find_dir(const char *name, char *out, size_t cap, char *dir, size_t dir_cap);

/* A daemon writes the first line of its standard output
 * ("ibpt-daemon http HOST:PORT workers HOST:PORT data DIR[ tls]") into
 * this file of its data folder while it runs, so that a client or a
 * worker that found a token there can tell whether an address belongs to
 * that daemon before it sends the token anywhere. */
#define IBPT_DAEMON_ADDR_FILE "daemon.addr"

/*
 * Whether a token found next to `addr_line` (that file's first line, or
 * NULL when there is none) may be sent to `host`:`port` on the daemon's
 * `port_kind` port ("http" or "workers"), `tls` telling whether the
 * connection uses TLS: 1 when `host` is loopback (127.0.0.0/8, ::1,
 * localhost) and the daemon wrote that it listens there (on loopback or
 * every address) with the same port and TLS; 0 otherwise, with the reason
 * in `why` (`why_size` bytes).
 */
int ibpt_token_owner_ok(const char *addr_line, const char *port_kind, int tls, const char *host,
                        const char *port, char *why, size_t why_size);

/*
 * TLS over buffers, for the worker port (protocol/tls_buf.c, OpenSSL):
 * the caller moves ciphertext between the network and an ibpt_tls_t, and
 * gets plaintext through a callback. No sockets are touched.
 */

typedef struct ibpt_tls ibpt_tls_t;

/* Contexts (SSL_CTX), freed with ibpt_tls_context_free. A server context
 * loads a PEM certificate chain and key; a client context verifies the
 * peer against `ca_file` (NULL: the system's CAs). TLS 1.2 or newer. */
void *ibpt_tls_server_context(const char *cert, const char *key, ibpt_diag_t *diag);
void *ibpt_tls_client_context(const char *ca_file, ibpt_diag_t *diag);
void ibpt_tls_context_free(void *ctx);

/* A session. A client checks that the peer's certificate names
 * `peer_host` (an IP address or a host name). Free with ibpt_tls_free. */
ibpt_tls_t *ibpt_tls_new(void *ctx, int server, const char *peer_host);
void ibpt_tls_free(ibpt_tls_t *t);
int ibpt_tls_established(const ibpt_tls_t *t);

/* Plaintext handler; a non-zero return stops ibpt_tls_feed with it. */
typedef int (*ibpt_tls_plain_cb)(void *user, const char *data, size_t len);

/* Takes ciphertext from the network; calls `cb` with plaintext. Returns 0
 * or a negative code (handshake or verification failure, with a reason). */
int ibpt_tls_feed(ibpt_tls_t *t, const char *data, size_t len, ibpt_tls_plain_cb cb, void *user,
                  ibpt_diag_t *diag);
/* Queues plaintext to send (held until the handshake is done). */
int ibpt_tls_write(ibpt_tls_t *t, const void *data, size_t len, ibpt_diag_t *diag);
/* Ciphertext waiting for the network, as a malloc'ed buffer (len 0 if
 * none); send it after every feed and write. */
int ibpt_tls_take_output(ibpt_tls_t *t, ibpt_buf_t *out);

/*
 * A framed connection over libuv (protocol/conn.c, library ibpt_conn):
 * one TCP stream, an optional TLS session, a frame reader and a write
 * queue with a cap, shared by the daemon's worker port and the worker.
 * It owns its uv_tcp_t, its read buffer, its reader and its TLS session,
 * and frees them itself, in libuv's close callback, after on_close.
 *
 * Re-entrance, by construction: no ibpt_conn_* call ever calls back into
 * the user. Callbacks run only from libuv's own callbacks (read, connect,
 * write, close), so a send inside on_frame or a close inside any callback
 * is safe, and the reader and the TLS session are never freed while one
 * of their callbacks runs (they go in the close callback). After
 * ibpt_conn_stop() or ibpt_conn_close() no on_frame, on_bytes or on_error
 * is called any more; on_close comes exactly once, from the loop, after
 * ibpt_conn_close() (or a failed connect), and is the last callback.
 */
struct uv_loop_s;
struct uv_stream_s;
struct uv_tcp_s;
struct sockaddr;
typedef struct ibpt_conn ibpt_conn_t;

typedef struct {
  /* A whole frame (pointers valid during the call). 0: go on; anything
   * else stops reading this connection for good (the callback has dealt
   * with it: sent an ERROR, closed or stopped the connection). */
  int (*on_frame)(ibpt_conn_t *c, void *user, const ibpt_frame_t *frame);
  /* The stream failed, with the reason: `gone` 1 when the peer closed
   * ("connection closed") or the socket failed (`err` IBPT_EIO; nothing
   * can be sent any more), 0 for a malformed frame or a TLS failure (an
   * ERROR frame may still be sent). Reading has stopped; the owner closes
   * (or stops) the connection. */
  void (*on_error)(ibpt_conn_t *c, void *user, int err, int gone, const char *why);
  /* The handle is closed; `c` is freed when this returns. Required. */
  void (*on_close)(ibpt_conn_t *c, void *user);
  /* Optional: a frame's headers before its payload (ibpt_frame_head_cb:
   * 0, IBPT_FRAME_SKIP, or negative to stop reading, as on_frame). */
  int (*on_head)(ibpt_conn_t *c, void *user, const ibpt_frame_t *head);
  /* Optional: `n` bytes arrived (liveness: a partial frame counts). */
  void (*on_bytes)(ibpt_conn_t *c, void *user, size_t n);
  /* ibpt_conn_connect only: 0 when connected (reading has started, a TLS
   * ClientHello is on its way), else a libuv error and on_close follows. */
  void (*on_connect)(ibpt_conn_t *c, void *user, int status);
  /* Optional: a queued write finished (status 0) or failed. */
  void (*on_written)(ibpt_conn_t *c, void *user, int status);
} ibpt_conn_callbacks_t;

typedef struct {
  ibpt_conn_callbacks_t cb;
  void *user;
  /* Frame caps (copied; NULL: ibpt_wire_limits_default). */
  const ibpt_wire_limits_t *limits;
  /* TLS: an ibpt_tls_*_context (NULL: plaintext), the side, and for a
   * client the name or address its peer's certificate must carry. */
  void *tls_ctx;
  int tls_server;
  const char *peer_host;
  /* Bytes that may wait unsent before a send trips the cap (a peer that
   * stopped reading); 0: no cap. */
  uint64_t max_write_queue;
  /* Kernel send buffer in bytes (tests: a small one makes the cap trip
   * soon); 0 keeps the system's. */
  int send_buffer;
} ibpt_conn_config_t;

/*
 * Accepts a connection from the listening `server` (a uv_tcp_t from
 * ibpt_listen) and starts reading. Returns 0 with `*out`, or IBPT_ENOMEM /
 * IBPT_EIO (nothing to free: a failed accept closes what it opened; no
 * callback comes). `cfg` is copied (peer_host too).
 */
int ibpt_conn_accept(struct uv_stream_s *server, const ibpt_conn_config_t *cfg, ibpt_conn_t **out);

/*
 * Connects to `addr` (copied). Returns 0 with `*out` (cb.on_connect comes
 * later, from the loop), or an error with nothing allocated.
 */
int ibpt_conn_connect(struct uv_loop_s *loop, const struct sockaddr *addr, const ibpt_conn_config_t *cfg,
                      ibpt_conn_t **out);

/*
 * Sends an encoded frame, taking ownership of `frame.base` in every case.
 * Returns 0 when queued, IBPT_EIO on a stopped or closing connection,
 * IBPT_ETOOBIG when more than max_write_queue bytes already wait unsent:
 * the connection is then stopped (see ibpt_conn_stop) and the owner is
 * expected to close it; nothing is called back from here.
 */
int ibpt_conn_send(ibpt_conn_t *c, ibpt_buf_t frame);

/*
 * As ibpt_conn_send, for `len` bytes at `data` that the caller keeps
 * (one frame sent to many connections): `release(arg)` is called exactly
 * once when the bytes are no longer needed (after the write, at once when
 * TLS copied them or the send was refused), possibly before this returns.
 */
int ibpt_conn_send_ref(ibpt_conn_t *c, const void *data, size_t len, void (*release)(void *arg), void *arg);

/* Replaces the frame caps from the next frame on (may be called from
 * on_frame: tight caps before authentication, the usual ones after). */
void ibpt_conn_set_limits(ibpt_conn_t *c, const ibpt_wire_limits_t *lim);

/* The peer's "ADDRESS:PORT" into `buf` (`cap` bytes; "?" when unknown). */
void ibpt_conn_peer(const ibpt_conn_t *c, char *buf, size_t cap);

/* Bytes written to the socket and still unsent. */
size_t ibpt_conn_write_queue(const ibpt_conn_t *c);

/*
 * Stops the connection without closing it: no more reads and no more
 * callbacks except on_written of writes already queued; later sends are
 * refused. For owners that close later, from their own loop step (the
 * daemon marks a worker dropped and closes it when it is reaped).
 */
void ibpt_conn_stop(ibpt_conn_t *c);

/*
 * Closes the connection (idempotent): stops it, cancels unsent writes and
 * closes the handle; on_close follows from the loop and `c` is freed after
 * it. Safe from inside any callback of `c`.
 */
void ibpt_conn_close(ibpt_conn_t *c);

/*
 * One listening TCP socket (protocol/listen.c, every listener of the daemon
 * and the worker): initialises `server` on `loop`, binds `host` (a numeric
 * IPv4 or IPv6 address) and `port` (0: one the system picks), listens with
 * `backlog` and `on_connection` (a uv_connection_cb), and writes the bound
 * "HOST:PORT" into `addr` (`addr_cap` bytes). `server` is initialised on
 * every return (close it with uv_close, also after a failure). Returns 0,
 * IBPT_EINVAL for a bad address, or IBPT_EIO with the reason; `what` (the
 * option, e.g. "--workers") starts the reason.
 */
int ibpt_listen(struct uv_loop_s *loop, struct uv_tcp_s *server, const char *host, int port, int backlog,
                void (*on_connection)(struct uv_stream_s *server, int status), char *addr, size_t addr_cap,
                const char *what, ibpt_diag_t *diag);

#endif
