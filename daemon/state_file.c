/*
 * The daemon's state files (checkpoints, stored scenes): sealed in an
 * envelope with a SHA-256 of the payload, and parsed back as outside bytes,
 * since a disk, a restore from backup or anyone with write access to the
 * data folder may have changed them. Pure functions on buffers, so that
 * the daemon, test_state and the fuzz targets share them.
 */
#define _XOPEN_SOURCE 700
#include "state_file.h"

#include <errno.h>
#include <fcntl.h>
#include <ftw.h>
#include <math.h>
#include <stdarg.h>
#include <openssl/evp.h>
#include <openssl/sha.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ibpt/scene.h"

static const char STATE_MAGIC[8] = {'I', 'B', 'P', 'T', 'S', 'T', 'A', 'T'};

/* The checkpoint payload's fixed part, little-endian on every target the
 * daemon runs on (x86-64, aarch64). */
typedef struct {
  uint32_t width, height;
  uint32_t ratio[2];
  uint32_t spp_target[2];
  uint64_t merged[2];
  uint32_t next_sample[2];
  uint32_t num_ranges[2];
  uint32_t ended, pad;
  uint64_t rays;
  double device_seconds, elapsed;
} ckpt_fixed_t;
_Static_assert(sizeof(ckpt_fixed_t) == 88, "checkpoint layout");

static void seal(unsigned char *file, uint32_t kind, size_t payload_len) {
  memcpy(file, STATE_MAGIC, 8);
  uint32_t v[2] = {kind, STATE_VERSION};
  uint64_t n = payload_len;
  memcpy(file + 8, v, 8);
  memcpy(file + 16, &n, 8);
  ibpt_sha256_t h;
  SHA256(file + STATE_HEADER_BYTES, payload_len, h.b);
  memcpy(file + 24, h.b, IBPT_SHA256_LEN);
}

void state_file_reseal(void *file, size_t len) {
  unsigned char *b = file;
  uint64_t n = len - STATE_HEADER_BYTES;
  memcpy(b + 16, &n, 8);
  ibpt_sha256_t h;
  SHA256(b + STATE_HEADER_BYTES, (size_t)n, h.b);
  memcpy(b + 24, h.b, IBPT_SHA256_LEN);
}

/* Checks the envelope of `buf`; on success *payload and *plen name the
 * payload inside it. */
static int unseal(const void *buf, size_t len, uint32_t kind, const unsigned char **payload, size_t *plen,
                  ibpt_diag_t *diag) {
  const unsigned char *b = buf;
  if (len < STATE_HEADER_BYTES)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "%zu bytes, shorter than the %u-byte header", len, STATE_HEADER_BYTES);
  if (memcmp(b, STATE_MAGIC, 8) != 0) return ibpt_diag_set(diag, IBPT_EFORMAT, "not an ibpt state file (magic)");
  uint32_t v[2];
  uint64_t n;
  memcpy(v, b + 8, 8);
  memcpy(&n, b + 16, 8);
  if (v[0] != kind) return ibpt_diag_set(diag, IBPT_EFORMAT, "kind %u, expected %u", v[0], kind);
  if (v[1] != STATE_VERSION)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "version %u, this daemon reads %u", v[1], STATE_VERSION);
  if (n != len - STATE_HEADER_BYTES)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "payload of %llu bytes announced, %zu present", (unsigned long long)n,
                         len - STATE_HEADER_BYTES);
  ibpt_sha256_t sum, want;
  memcpy(want.b, b + 24, IBPT_SHA256_LEN);
  SHA256(b + STATE_HEADER_BYTES, (size_t)n, sum.b);
  if (!ibpt_sha256_equal(&sum, &want)) return ibpt_diag_set(diag, IBPT_EFORMAT, "checksum mismatch (SHA-256)");
  *payload = b + STATE_HEADER_BYTES;
  *plen = (size_t)n;
  return 0;
}

size_t state_ckpt_max_bytes(uint32_t width, uint32_t height) {
  return STATE_HEADER_BYTES + sizeof(ckpt_fixed_t) + 2 * (size_t)STATE_MAX_RANGES * 8 +
         2 * (size_t)width * height * 3 * sizeof(double);
}

/* The fixed part of `c`'s payload. */
static void ckpt_fixed(const state_ckpt_t *c, ckpt_fixed_t *out) {
  ckpt_fixed_t h;
  memset(&h, 0, sizeof(h));
  h.width = c->job.width;
  h.height = c->job.height;
  for (int t = 0; t < 2; t++) {
    h.ratio[t] = c->job.ratio[t];
    h.spp_target[t] = c->job.spp_target[t];
    h.merged[t] = c->merged[t];
    h.next_sample[t] = c->next_sample[t];
    h.num_ranges[t] = c->num_ranges[t];
  }
  h.ended = c->ended;
  h.rays = c->rays;
  h.device_seconds = c->device_seconds;
  h.elapsed = c->elapsed;
  *out = h;
}

int state_ckpt_encode(const state_ckpt_t *c, ibpt_buf_t *out) {
  out->base = NULL;
  out->len = 0;
  if (c->num_ranges[0] > STATE_MAX_RANGES || c->num_ranges[1] > STATE_MAX_RANGES) return IBPT_EINVAL;
  size_t sums = (size_t)c->job.width * c->job.height * 3 * sizeof(double);
  size_t payload = sizeof(ckpt_fixed_t) + (size_t)(c->num_ranges[0] + c->num_ranges[1]) * 8 + 2 * sums;
  unsigned char *b = malloc(STATE_HEADER_BYTES + payload);
  if (!b) return IBPT_ENOMEM;
  ckpt_fixed_t h;
  ckpt_fixed(c, &h);
  unsigned char *p = b + STATE_HEADER_BYTES;
  memcpy(p, &h, sizeof(h));
  p += sizeof(h);
  for (int t = 0; t < 2; t++) {
    if (c->num_ranges[t]) memcpy(p, c->ranges[t], (size_t)c->num_ranges[t] * 8);
    p += (size_t)c->num_ranges[t] * 8;
  }
  for (int t = 0; t < 2; t++) {
    if (c->sum[t]) memcpy(p, c->sum[t], sums);
    else memset(p, 0, sums);
    p += sums;
  }
  seal(b, STATE_KIND_CHECKPOINT, payload);
  out->base = (char *)b;
  out->len = STATE_HEADER_BYTES + payload;
  return 0;
}

/* The pieces of a checkpoint's payload in file order (a NULL base: that
 * many zero bytes); returns how many. */
static int ckpt_pieces(const state_ckpt_t *c, const ckpt_fixed_t *h, ibpt_buf_t piece[5]) {
  size_t sums = (size_t)c->job.width * c->job.height * 3 * sizeof(double);
  piece[0] = (ibpt_buf_t){(char *)h, sizeof(*h)};
  for (int t = 0; t < 2; t++) {
    piece[1 + t] = (ibpt_buf_t){(char *)c->ranges[t], (size_t)c->num_ranges[t] * 8};
    piece[3 + t] = (ibpt_buf_t){(char *)c->sum[t], sums};
  }
  return 5;
}

/* Writes `len` bytes of `data` (zeros when NULL) to fd; 0, or the write's
 * -errno (-EIO for a write that wrote nothing and set none). */
static int write_all(int fd, const char *data, size_t len) {
  static const char zeros[1 << 16];
  while (len > 0) {
    size_t n = data ? len : (len < sizeof(zeros) ? len : sizeof(zeros));
    ssize_t w = write(fd, data ? data : zeros, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return ibpt_err_from_errno(w < 0 ? errno : EIO);
    len -= (size_t)w;
    if (data) data += w;
  }
  return 0;
}

int state_ckpt_write(const state_ckpt_t *c, const char *path) {
  if (c->num_ranges[0] > STATE_MAX_RANGES || c->num_ranges[1] > STATE_MAX_RANGES) return IBPT_EINVAL;
  ckpt_fixed_t h;
  ckpt_fixed(c, &h);
  ibpt_buf_t piece[5];
  int np = ckpt_pieces(c, &h, piece);
  /* The checksum first (a pass over the sums), then the file. */
  unsigned char head[STATE_HEADER_BYTES];
  uint64_t payload = 0;
  EVP_MD_CTX *md = EVP_MD_CTX_new();
  int ok = md && EVP_DigestInit_ex(md, EVP_sha256(), NULL) == 1;
  static const unsigned char zeros[1 << 16];
  for (int i = 0; i < np && ok; i++) {
    payload += piece[i].len;
    for (size_t off = 0; off < piece[i].len && ok;) {
      size_t n = piece[i].base ? piece[i].len : (piece[i].len - off < sizeof(zeros) ? piece[i].len - off : sizeof(zeros));
      ok = EVP_DigestUpdate(md, piece[i].base ? (const void *)piece[i].base : zeros, n) == 1;
      off += n;
    }
  }
  unsigned int dlen = 0;
  ok = ok && EVP_DigestFinal_ex(md, head + 24, &dlen) == 1 && dlen == 32;
  EVP_MD_CTX_free(md);
  if (!ok) return IBPT_ENOMEM;
  memcpy(head, STATE_MAGIC, 8);
  uint32_t v[2] = {STATE_KIND_CHECKPOINT, STATE_VERSION};
  memcpy(head + 8, v, 8);
  memcpy(head + 16, &payload, 8);
  char tmp[1100];
  snprintf(tmp, sizeof(tmp), "%s.tmp", path);
  int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) return ibpt_err_from_errno(errno);
  int err = write_all(fd, (const char *)head, sizeof(head));
  for (int i = 0; i < np && !err; i++)
    err = write_all(fd, piece[i].base, piece[i].len);
  int saved = errno;
  if (close(fd) != 0 && !err) err = ibpt_err_from_errno(errno);
  if (err) {
    unlink(tmp);
    errno = saved;
    return err;
  }
  return state_file_commit(tmp, path);
}

static int cmp_range(const void *a, const void *b) {
  uint32_t x, y;
  memcpy(&x, a, 4);
  memcpy(&y, b, 4);
  return x < y ? -1 : x > y;
}

/* Frees what the parse allocated and returns IBPT_EFORMAT with the reason. */
static int bad(state_ckpt_t *out, ibpt_diag_t *diag, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int bad(state_ckpt_t *out, ibpt_diag_t *diag, const char *fmt, ...) {
  state_ckpt_free(out);
  char msg[300];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(msg, sizeof(msg), fmt, ap);
  va_end(ap);
  return ibpt_diag_set(diag, IBPT_EFORMAT, "%s", msg);
}

int state_ckpt_parse(const void *buf, size_t len, const state_job_t *e, state_ckpt_t *out, ibpt_diag_t *diag) {
  return state_ckpt_parse_ex(buf, len, e, 0, out, diag);
}

int state_ckpt_parse_ex(const void *buf, size_t len, const state_job_t *e, int continued_ok, state_ckpt_t *out,
                        ibpt_diag_t *diag) {
  memset(out, 0, sizeof(*out));
  const unsigned char *p = NULL;
  size_t plen = 0;
  int err = unseal(buf, len, STATE_KIND_CHECKPOINT, &p, &plen, diag);
  if (err) return err;
  ckpt_fixed_t h;
  if (plen < sizeof(h)) return ibpt_diag_set(diag, IBPT_EFORMAT, "payload of %zu bytes is too short", plen);
  memcpy(&h, p, sizeof(h));
  if (h.width != e->width || h.height != e->height)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "film %ux%u, the job's is %ux%u", h.width, h.height, e->width,
                         e->height);
  if (h.width == 0 || h.height == 0 || h.width > STATE_MAX_FILM || h.height > STATE_MAX_FILM)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "film %ux%u outside 1..%u", h.width, h.height, STATE_MAX_FILM);
  const char *tn[2] = {"PT", "LT"};
  if (h.ended > 1) return bad(out, diag, "ended flag %u, not 0 or 1", h.ended);
  for (int t = 0; t < 2; t++) {
    /* A continued job's row has its new targets before its checkpoint. */
    int continued = continued_ok && h.ended && h.spp_target[t] <= e->spp_target[t];
    if (h.ratio[t] != e->ratio[t] || (h.spp_target[t] != e->spp_target[t] && !continued))
      return bad(out, diag, "%s: ratio %u, target %u differ from the job's %u, %u", tn[t], h.ratio[t],
                 h.spp_target[t], e->ratio[t], e->spp_target[t]);
    if (h.num_ranges[t] > STATE_MAX_RANGES)
      return bad(out, diag, "%s: %u ranges, more than %u", tn[t], h.num_ranges[t], STATE_MAX_RANGES);
    if (h.next_sample[t] > h.spp_target[t])
      return bad(out, diag, "%s: %u samples handed out, beyond the target %u", tn[t], h.next_sample[t],
                 h.spp_target[t]);
    if (h.merged[t] > h.next_sample[t])
      return bad(out, diag, "%s: %llu samples merged, more than the %u handed out", tn[t],
                 (unsigned long long)h.merged[t],
                 h.next_sample[t]);
    if (!h.ratio[t] && h.next_sample[t])
      return bad(out, diag, "%s: %u samples of a technique the job does not use", tn[t], h.next_sample[t]);
  }
  if (!isfinite(h.device_seconds) || h.device_seconds < 0 || !isfinite(h.elapsed) || h.elapsed < 0)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "device seconds or elapsed time not finite and non-negative");
  size_t sums = (size_t)h.width * h.height * 3 * sizeof(double);
  size_t need = sizeof(h) + (size_t)(h.num_ranges[0] + h.num_ranges[1]) * 8 + 2 * sums;
  if (plen != need)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "payload of %zu bytes, its header describes %zu", plen, need);
  p += sizeof(h);
  for (int t = 0; t < 2; t++) {
    out->merged[t] = h.merged[t];
    out->next_sample[t] = h.next_sample[t];
    out->num_ranges[t] = h.num_ranges[t];
    uint32_t n = h.num_ranges[t];
    if (!n) continue;
    out->ranges[t] = malloc((size_t)n * 8);
    if (!out->ranges[t]) {
      state_ckpt_free(out);
      return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for %u ranges", n);
    }
    memcpy(out->ranges[t], p, (size_t)n * 8);
    p += (size_t)n * 8;
    qsort(out->ranges[t], n, 8, cmp_range);
    uint64_t end = 0;
    for (uint32_t i = 0; i < n; i++) {
      uint32_t b = out->ranges[t][2 * i], c = out->ranges[t][2 * i + 1];
      if (c == 0) return bad(out, diag, "%s: empty range at %u", tn[t], b);
      if (b < end)
        return bad(out, diag, "%s: range at %u overlaps the one ending at %llu", tn[t], b, (unsigned long long)end);
      end = (uint64_t)b + c;
      if (end > h.next_sample[t])
        return bad(out, diag, "%s: range ends at %llu, beyond the %u handed out", tn[t], (unsigned long long)end,
                   h.next_sample[t]);
    }
  }
  for (int t = 0; t < 2; t++) {
    uint64_t unmerged = 0;
    for (uint32_t i = 0; i < out->num_ranges[t]; i++) unmerged += out->ranges[t][2 * i + 1];
    if (h.ended ? h.merged[t] + unmerged > h.next_sample[t] : h.merged[t] + unmerged != h.next_sample[t])
      return bad(out, diag, "%s: merged plus unmerged is %llu, %s the %u handed out", tn[t],
                 (unsigned long long)(h.merged[t] + unmerged), h.ended ? "more than" : "not", h.next_sample[t]);
  }
  size_t nd = 2 * sums / sizeof(double);
  for (size_t i = 0; i < nd; i++) {
    double v;
    memcpy(&v, p + i * sizeof(double), sizeof(v));
    if (!isfinite(v) || v < 0)
      return bad(out, diag, "film: sum %zu is not finite and non-negative", i);
  }
  out->job = *e;
  for (int t = 0; t < 2; t++) out->job.spp_target[t] = h.spp_target[t];
  out->ended = h.ended;
  out->rays = h.rays;
  out->device_seconds = h.device_seconds;
  out->elapsed = h.elapsed;
  out->sum_bytes = p;
  return 0;
}

void state_ckpt_sums(const state_ckpt_t *c, int t, double *dst) {
  size_t sums = (size_t)c->job.width * c->job.height * 3 * sizeof(double);
  memcpy(dst, c->sum_bytes + (size_t)t * sums, sums);
}

void state_ckpt_free(state_ckpt_t *c) {
  for (int t = 0; t < 2; t++) {
    free(c->ranges[t]);
    c->ranges[t] = NULL;
    c->num_ranges[t] = 0;
  }
}

int state_scene_encode(const void *blob, size_t len, ibpt_buf_t *out) {
  out->len = 0;
  out->base = malloc(STATE_HEADER_BYTES + len);
  if (!out->base) return IBPT_ENOMEM;
  memcpy(out->base + STATE_HEADER_BYTES, blob, len);
  seal((unsigned char *)out->base, STATE_KIND_SCENE, len);
  out->len = STATE_HEADER_BYTES + len;
  return 0;
}

int state_scene_parse(const void *buf, size_t len, ibpt_buf_t *blob, ibpt_diag_t *diag) {
  return state_scene_parse_ex(buf, len, blob, NULL, NULL, diag);
}

/* Unseals a scene state file into a malloc'ed copy of its blob (aligned
 * for the validator, owned by the job) and hashes it (stored_sha may be
 * NULL). Returns 0, or the envelope's error with the reason. */
static int scene_unseal_copy(const void *buf, size_t len, char **copy_out, size_t *plen_out,
                             char stored_sha[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag) {
  const unsigned char *p = NULL;
  size_t plen = 0;
  *copy_out = NULL;
  int err = unseal(buf, len, STATE_KIND_SCENE, &p, &plen, diag);
  if (err) return err;
  char *copy = malloc(plen ? plen : 1);
  if (!copy) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for a scene of %zu bytes", plen);
  memcpy(copy, p, plen);
  if (stored_sha) {
    ibpt_sha256_t h;
    SHA256((const unsigned char *)copy, plen, h.b);
    ibpt_sha256_to_hex(&h, stored_sha);
  }
  *copy_out = copy;
  *plen_out = plen;
  return 0;
}

int state_scene_parse_old(const void *buf, size_t len, ibpt_buf_t *blob, uint32_t *version,
                          char stored_sha[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag) {
  *version = 0;
  blob->base = NULL;
  blob->len = 0;
  char *copy;
  size_t plen = 0;
  int err = scene_unseal_copy(buf, len, &copy, &plen, stored_sha, diag);
  if (err) return err;
  ibpt_scene_header_t h;
  if (plen < sizeof(h)) {
    free(copy);
    return ibpt_diag_set(diag, IBPT_EFORMAT, "scene blob: %zu bytes is shorter than its header", plen);
  }
  memcpy(&h, copy, sizeof(h));
  if (h.magic != IBPT_SCENE_MAGIC || h.version >= IBPT_SCENE_VERSION_OLDEST || h.total_size != plen) {
    free(copy);
    return ibpt_diag_set(diag, IBPT_EFORMAT, "scene blob: not an ibpt blob of a version before %u",
                         IBPT_SCENE_VERSION_OLDEST);
  }
  blob->base = copy;
  blob->len = plen;
  *version = h.version;
  return 0;
}

/* Whether section `num`/`off` of `elem`-byte entries lies within `len`. */
static int section_in(uint32_t num, uint32_t off, size_t elem, size_t len) {
  return (uint64_t)off <= len && (uint64_t)num * elem <= len - off;
}

int state_scene_same(const void *nb, const void *ob, size_t olen, ibpt_diag_t *diag) {
  ibpt_scene_header_t n, o;
  memcpy(&n, nb, sizeof(n));
  memcpy(&o, ob, sizeof(o));
  if (memcmp(&n.camera, &o.camera, sizeof(n.camera)) || memcmp(&n.env, &o.env, sizeof(n.env)) ||
      memcmp(n.bound_center, o.bound_center, sizeof(n.bound_center)) || n.bound_radius != o.bound_radius ||
      n.rr_depth != o.rr_depth || n.total_power != o.total_power || n.scene_extent != o.scene_extent)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "its input compiles to another camera, environment or bounds");
#define RECOMPILE_SAME_(name, type, num)                                                                       \
  if (IBPT_BLOB_SEC_##name != IBPT_BLOB_SEC_nodes && IBPT_BLOB_SEC_##name != IBPT_BLOB_SEC_leaves &&         \
      IBPT_BLOB_SEC_##name != IBPT_BLOB_SEC_nodes8 &&                                                          \
      (n.num != o.num || !section_in(o.num, o.off_##name, sizeof(type), olen) ||                              \
       memcmp((const char *)nb + n.off_##name, (const char *)ob + o.off_##name, (size_t)n.num * sizeof(type)))) \
    return ibpt_diag_set(diag, IBPT_EFORMAT, "its input compiles to other " #name " (%u, stored %u)", n.num, o.num);
  IBPT_BLOB_SECTIONS(RECOMPILE_SAME_)
#undef RECOMPILE_SAME_
  return 0;
}

int state_scene_parse_ex(const void *buf, size_t len, ibpt_buf_t *blob, uint32_t *from,
                         char stored_sha[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag) {
  if (from) *from = 0;
  blob->base = NULL;
  blob->len = 0;
  char *copy;
  size_t plen = 0;
  int err = scene_unseal_copy(buf, len, &copy, &plen, stored_sha, diag);
  if (err) return err;
  ibpt_diag_t vd = {{0}};
  uint32_t version = 0;
  if (ibpt_scene_upgrade(copy, plen, &version, &vd) != 0 || ibpt_scene_validate(copy, plen, &vd) != 0) {
    free(copy);
    return ibpt_diag_set(diag, IBPT_EFORMAT, "%.400s", vd.msg);
  }
  blob->base = copy;
  blob->len = plen;
  if (from) *from = version;
  return 0;
}

int state_file_commit(const char *tmp, const char *path) {
  int fd = open(tmp, O_RDONLY);
  if (fd < 0) return IBPT_EIO;
  int ok = fsync(fd) == 0;
  close(fd);
  if (!ok || rename(tmp, path) != 0) {
    unlink(tmp);
    return IBPT_EIO;
  }
  char dir[1024];
  snprintf(dir, sizeof(dir), "%s", path);
  char *slash = strrchr(dir, '/');
  if (slash) {
    *slash = '\0';
    int dfd = open(dir, O_RDONLY | O_DIRECTORY);
    if (dfd < 0) return IBPT_EIO;
    ok = fsync(dfd) == 0;
    close(dfd);
    if (!ok) return IBPT_EIO;
  }
  return 0;
}

static int remove_one(const char *path, const struct stat *st, int flag, struct FTW *ftw) {
  (void)st;
  (void)ftw;
  int rc = flag == FTW_DP ? rmdir(path) : unlink(path);
  return rc != 0 && errno != ENOENT ? -1 : 0;
}

int state_tree_remove(const char *path) {
  struct stat st;
  if (lstat(path, &st) != 0) return errno == ENOENT ? 0 : IBPT_EIO;
  /* Folders are removed after their contents; links are removed, never followed. */
  return nftw(path, remove_one, 16, FTW_DEPTH | FTW_PHYS) == 0 ? 0 : IBPT_EIO;
}
