/*
 * Error codes shared by every part: functions return 0 or one of the
 * negative IBPT_E* codes below; ibpt_strerror() names them. Where a failure
 * needs more than a code (a JSON path, a file name, a driver log) the
 * function also fills an ibpt_diag_t with a sentence a user can act on.
 */
#ifndef IBPT_BASE_H
#define IBPT_BASE_H

#include <stddef.h>
#include <stdint.h>

#define IBPT_ERRNO_MAP(XX)                                        \
  XX(NOMEM, "out of memory")                                      \
  XX(INVAL, "invalid argument")                                   \
  XX(IO, "input/output error")                                    \
  XX(TOOBIG, "input exceeds a size cap")                          \
  XX(PARSE, "malformed input")                                    \
  XX(SCENE, "invalid scene")                                      \
  XX(FORMAT, "unsupported or corrupt binary format")              \
  XX(CL, "OpenCL error")                                          \
  XX(NODEV, "no usable OpenCL device")                            \
  XX(BUILD, "OpenCL program build failed")                        \
  XX(IMAGE, "image file error")                                   \
  XX(INTR, "interrupted")                                         \
  XX(NOSPC, "no space left on the storage")

typedef enum {
  IBPT_OK = 0,
#define IBPT_ERRNO_ENUM(name, msg) IBPT_E##name,
  IBPT_ERRNO_BASE_ = -1000,
  IBPT_ERRNO_MAP(IBPT_ERRNO_ENUM)
#undef IBPT_ERRNO_ENUM
  IBPT_ERRNO_END_
} ibpt_errno_t;

/* Returns a static string naming `err` (0 or a negative IBPT_E* code). */
const char *ibpt_strerror(int err);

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
 * The code for a failed system call's errno: IBPT_ENOSPC for a full disk,
 * a quota or a file-size limit (ENOSPC, EDQUOT, EFBIG), IBPT_ENOMEM for
 * ENOMEM, else IBPT_EIO.
 */
int ibpt_err_from_errno(int e);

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

/* Creates a folder and its parents; 0 or -1. */
int ibpt_mkdir_p(const char *path);
/* Reads a whole file into a malloc'ed buffer (at most `cap` bytes). */
int ibpt_file_read(const char *path, size_t cap, ibpt_buf_t *out, ibpt_diag_t *diag);
/* Writes `len` bytes to `path` atomically: write, fsync, rename, fsync of
 * the folder. 0 or -1. */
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
