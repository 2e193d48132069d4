/*
 * Error codes shared by every part: functions return 0 or a negative code,
 * either one of the IBPT_E* codes below or a system call's errno passed
 * through as -errno (libuv's convention: Linux's errno values are below
 * 134, the IBPT_E* codes are -999 and up, below -IBPT_ERR_SYS_MAX).
 * ibpt_strerror() names them. Where a failure needs more than a code (a
 * JSON path, a file name, a driver log) the function also fills an
 * ibpt_diag_t with a sentence a user can act on.
 *
 * The one table of codes: XX(NAME, message, HTTP status). The status is
 * what every daemon route answers for the code (ibpt_err_http_status):
 * the client's mistakes 4xx, the daemon's own failures 5xx.
 */
#ifndef IBPT_BASE_H
#define IBPT_BASE_H

#include <stddef.h>
#include <stdint.h>

#define IBPT_ERRNO_MAP(XX)                                                         \
  XX(NOMEM, "out of memory", 503)                                                  \
  XX(INVAL, "invalid argument", 400)                                               \
  XX(IO, "input/output error", 500)                                                \
  XX(TOOBIG, "input exceeds a size cap", 413)                                      \
  XX(PARSE, "malformed input", 400)                                                \
  XX(SCENE, "invalid scene", 400)                                                  \
  XX(FORMAT, "unsupported or corrupt binary format", 400)                          \
  XX(CL, "OpenCL error", 500)                                                      \
  XX(NODEV, "no usable OpenCL device", 500)                                        \
  XX(BUILD, "OpenCL program build failed", 500)                                    \
  XX(IMAGE, "image file error", 500)                                               \
  XX(INTR, "interrupted", 500)                                                     \
  XX(NOSPC, "no space left on the storage", 507)                                   \
  XX(AUTH, "authentication required or failed", 401)                               \
  XX(PERM, "not permitted for this role", 403)                                     \
  XX(PROTO, "protocol violation", 400)                                             \
  XX(LIMIT, "a limit is reached (busy): try again later", 503)                     \
  XX(RATE, "request rate limit exceeded", 429)                                     \
  XX(NOTFOUND, "no such object", 404)                                              \
  XX(METHOD, "method not allowed", 405)                                            \
  XX(STATE, "not possible in the object's current state", 409)                     \
  XX(CANCELLED, "cancelled", 409)                                                  \
  XX(TOOLONG, "name or path too long", 414)                                        \
  XX(MEDIA, "unsupported media type", 415)                                         \
  XX(IMPORT, "the input made its importer fail (crash, memory or CPU limit)", 422)

typedef enum {
  IBPT_OK = 0,
#define IBPT_ERRNO_ENUM(name, msg, http) IBPT_E##name,
  IBPT_ERRNO_BASE_ = -1000,
  IBPT_ERRNO_MAP(IBPT_ERRNO_ENUM)
#undef IBPT_ERRNO_ENUM
  IBPT_ERRNO_END_
} ibpt_errno_t;

/* Codes -1 .. -IBPT_ERR_SYS_MAX are a system errno passed through
 * (any errno Linux has, with room; the IBPT_E* codes lie below). */
#define IBPT_ERR_SYS_MAX 511
_Static_assert(IBPT_ERRNO_END_ - 1 < -IBPT_ERR_SYS_MAX, "IBPT_E* codes overlap passed-through errnos");

/*
 * Returns a static string for `err`: "success" for 0, the table's message
 * for an IBPT_E* code, the system's description of the errno (without
 * translation) for a passed-through -errno, "unknown error" otherwise.
 */
const char *ibpt_strerror(int err);

/* The code's name without its prefix ("NOMEM", ...; "OK" for 0, "ERRNO"
 * for a passed-through errno, "UNKNOWN" otherwise); static. */
const char *ibpt_err_name(int err);

/* The errno a code carries (a passed-through -errno), else 0. */
int ibpt_err_errno(int err);

/*
 * The IBPT_E* class of a code: itself for IBPT_E* codes; for a
 * passed-through errno IBPT_ENOSPC for a full disk, a quota or a file-size
 * limit (ENOSPC, EDQUOT, EFBIG), IBPT_ENOMEM for ENOMEM, else IBPT_EIO.
 */
int ibpt_err_class(int err);

/*
 * The HTTP status every daemon route answers for `err` (the table above,
 * through ibpt_err_class): 200 for 0, 500 for an unknown code.
 */
int ibpt_err_http_status(int err);

/*
 * The techniques of a render, one definition for the renderer, the wire
 * protocol, the daemon and the client: the PT pass, the LT pass, or both
 * combined by MIS (IBPT). PT and LT are also the kernels' pass numbers
 * (IBPT_TECH_PT, IBPT_TECH_LT of kernels/shared/ibpt_types.h, asserted
 * equal in device/device.c). XX(NAME, "name as written").
 */
#define IBPT_TECHNIQUE_MAP(XX) XX(PT, "pt") XX(LT, "lt") XX(IBPT, "ibpt")
typedef enum {
#define IBPT_TECHNIQUE_ENUM(name, str) IBPT_TECHNIQUE_##name,
  IBPT_TECHNIQUE_MAP(IBPT_TECHNIQUE_ENUM)
#undef IBPT_TECHNIQUE_ENUM
  IBPT_TECHNIQUE_COUNT
} ibpt_technique_t;

/* The name of technique `t` ("pt", "lt", "ibpt"); "?" for any other value. */
const char *ibpt_technique_name(int t);

/*
 * Parses a technique's name (exactly as ibpt_technique_name() writes it)
 * into `*out`: 0, or IBPT_EINVAL (`*out` untouched) for NULL or any other
 * string.
 */
int ibpt_technique_parse(const char *s, ibpt_technique_t *out);

/* A human-readable reason for a failure; always NUL-terminated. */
typedef struct {
  char msg[512];
} ibpt_diag_t;

/*
 * Formats a reason into `diag` (which may be NULL) and returns `err`, so
 * that callers can write `return ibpt_diag_set(d, IBPT_ESCENE, "...")`.
 */
int ibpt_diag_set(ibpt_diag_t *diag, int err, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/*
 * The code for a failed system call's errno `e`: -e, the errno passed
 * through (ibpt_err_class() gives its IBPT_E* class); IBPT_EIO when `e`
 * is not a positive errno.
 */
int ibpt_err_from_errno(int e);

/*
 * ibpt_diag_set() for a failed system call: formats the reason into
 * `diag` (which may be NULL) followed by ": " and the errno's description
 * and "(errno N)", and returns ibpt_err_from_errno(e), so that the code
 * and the message both carry the errno.
 */
int ibpt_diag_errno(ibpt_diag_t *diag, int e, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

/*
 * Text that is echoed in JSON (base/utf8.c). ibpt_utf8_valid: 1 when
 * s[0..n) is well-formed UTF-8 (no overlong forms, surrogates or code
 * points past U+10FFFF), else 0. ibpt_text_name_ok: valid UTF-8 without
 * control characters (C0, DEL, C1), for names. ibpt_utf8_sanitize: copies
 * the NUL-terminated `in` into `out` (`cap` bytes, NUL-terminated, cut at
 * a character boundary) with each invalid byte replaced by '?'; returns
 * the bytes written.
 */
int ibpt_utf8_valid(const char *s, size_t n);
int ibpt_text_name_ok(const char *s, size_t n);
size_t ibpt_utf8_sanitize(const char *in, char *out, size_t cap);

/*
 * Frame ranges of animations (base/frames.c). ibpt_frames_parse reads "A..B"
 * or "A" (decimal integers as they print: no '+', spaces or leading zeros;
 * A <= B, each within IBPT_FRAMES_ABS_MAX): 0 or
 * IBPT_EINVAL. ibpt_frame_path writes `pattern` with its one run of '#'
 * replaced by `frame` zero-padded to the run's length (Blender's
 * convention: out.####.exr, frame 7 -> out.0007.exr; a negative frame gets
 * a '-' before its digits): 0, IBPT_EINVAL when the pattern has no run
 * (or two, or one longer than 9), IBPT_ETOOBIG when `cap` is too small.
 */
#define IBPT_FRAMES_ABS_MAX 1000000 /* = IBPT_FRAME_MAX of ibpt/scene.h */
int ibpt_frames_parse(const char *s, int32_t *first, int32_t *last);
int ibpt_frame_path(const char *pattern, int32_t frame, char *out, size_t cap);

/* One buffer type, layout-compatible with uv_buf_t; passed by value. */
typedef struct {
  char *base;
  size_t len;
} ibpt_buf_t;

/*
 * File helpers (base/fs.c).
 */

/* Creates a folder and its parents: 0, the failing mkdir's -errno
 * (errno also set), or IBPT_ETOOLONG for a path of 1024 bytes or more. */
int ibpt_mkdir_p(const char *path);
/* Reads a whole file into a malloc'ed buffer (at most `cap` bytes). */
int ibpt_file_read(const char *path, size_t cap, ibpt_buf_t *out, ibpt_diag_t *diag);
/* Writes `len` bytes to `path` atomically: write, fsync, rename, fsync of
 * the folder. 0, the failing call's -errno (errno also set; a write of no
 * bytes counts as ENOSPC), or IBPT_ETOOLONG for a path of 796 bytes or
 * more. Safe on any thread: the code carries the errno back. */
int ibpt_file_write_atomic(const char *path, const void *data, size_t len);

/*
 * Bytes of the reason that helpers such as ibpt_file_read_capped() write for their caller, who
 * prefixes it with a JSON path; well under ibpt_diag_t's 512 bytes so that
 * the path fits as well.
 */
#define IBPT_WHY_MAX 384

/*
 * Reads the whole regular file at `path` into a malloc'ed buffer that the
 * caller frees with free(); `*out` is NUL-terminated one byte past
 * `*out_len` for the convenience of text parsers. The size is checked
 * against `cap` with stat() before anything is read. Returns 0,
 * IBPT_EIO (missing, not a regular file, read error), IBPT_ETOOBIG (larger
 * than `cap`) or IBPT_ENOMEM, with a sentence in `why` (IBPT_WHY_MAX bytes)
 * that does not repeat `path`. Nothing is left to free on failure.
 */
int ibpt_file_read_capped(const char *path, size_t cap, char **out,
                          size_t *out_len, char *why);

/*
 * The one digest type (base/hash.c): a SHA-256, as binary, and its text
 * form, 64 lowercase hex digits and a NUL (IBPT_SHA256_HEX_LEN bytes), the
 * form the wire protocol, the job table, the auth file and the logs use
 * wherever a digest appears. ibpt_sha256_to_hex writes the text form;
 * ibpt_sha256_from_hex reads exactly 64 lowercase hex digits followed by
 * the NUL (`out` may be NULL: a check only): 0 or IBPT_EINVAL, never
 * reading past the string's end; ibpt_sha256_hex_valid: 1 when it would
 * read. ibpt_sha256_equal: 1 when equal, in time independent of the
 * contents (for token digests). The digest of bytes: ibpt_sha256 in
 * ibpt/protocol.h (libcrypto).
 */
#define IBPT_SHA256_LEN 32
#define IBPT_SHA256_HEX_LEN (2 * IBPT_SHA256_LEN + 1)
typedef struct {
  uint8_t b[IBPT_SHA256_LEN];
} ibpt_sha256_t;
void ibpt_sha256_to_hex(const ibpt_sha256_t *h, char out[IBPT_SHA256_HEX_LEN]);
int ibpt_sha256_from_hex(const char *s, ibpt_sha256_t *out);
int ibpt_sha256_hex_valid(const char *s);
int ibpt_sha256_equal(const ibpt_sha256_t *a, const ibpt_sha256_t *b);

/*
 * Returns a 64-bit FNV-1a hash of the blob, for content addressing and
 * cache keys.
 */
uint64_t ibpt_hash64(const void *data, size_t len, uint64_t seed);

/*
 * Output images (base/output.c), checked before any work is done.
 * ibpt_output_format: 0 for a path ending in ".exr", 1 for ".png" (any
 * case), else IBPT_EINVAL with a sentence naming `what` (the option) in
 * `diag`. ibpt_output_check: the format as above, and the folder the file
 * goes in exists and takes a new file (a probe file is created there and
 * removed), and `path` is not a folder; IBPT_EIO with the reason otherwise.
 */
int ibpt_output_format(const char *path, const char *what, ibpt_diag_t *diag);
int ibpt_output_check(const char *path, const char *what, ibpt_diag_t *diag);

#endif
