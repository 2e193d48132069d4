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
  SHA256(file + STATE_HEADER_BYTES, payload_len, file + 24);
}

void state_file_reseal(void *file, size_t len) {
  unsigned char *b = file;
  uint64_t n = len - STATE_HEADER_BYTES;
  memcpy(b + 16, &n, 8);
  SHA256(b + STATE_HEADER_BYTES, (size_t)n, b + 24);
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
  unsigned char sum[32];
  SHA256(b + STATE_HEADER_BYTES, (size_t)n, sum);
  if (memcmp(sum, b + 24, 32) != 0) return ibpt_diag_set(diag, IBPT_EFORMAT, "checksum mismatch (SHA-256)");
  *payload = b + STATE_HEADER_BYTES;
  *plen = (size_t)n;
  return 0;
}

size_t state_ckpt_max_bytes(uint32_t width, uint32_t height) {
  return STATE_HEADER_BYTES + sizeof(ckpt_fixed_t) + 2 * (size_t)STATE_MAX_RANGES * 8 +
         2 * (size_t)width * height * 3 * sizeof(double);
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
  for (int t = 0; t < 2; t++) {
    if (h.ratio[t] != e->ratio[t] || h.spp_target[t] != e->spp_target[t])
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
  if (h.ended > 1) return bad(out, diag, "ended flag %u, not 0 or 1", h.ended);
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
    if (h.ended && n) return bad(out, diag, "%s: %u ranges left in an ended job", tn[t], n);
  }
  for (int t = 0; t < 2; t++) {
    uint64_t unmerged = 0;
    for (uint32_t i = 0; i < out->num_ranges[t]; i++) unmerged += out->ranges[t][2 * i + 1];
    if (!h.ended && h.merged[t] + unmerged != h.next_sample[t])
      return bad(out, diag, "%s: merged plus unmerged is %llu, not the %u handed out", tn[t],
                 (unsigned long long)(h.merged[t] + unmerged), h.next_sample[t]);
  }
  size_t nd = 2 * sums / sizeof(double);
  for (size_t i = 0; i < nd; i++) {
    double v;
    memcpy(&v, p + i * sizeof(double), sizeof(v));
    if (!isfinite(v) || v < 0)
      return bad(out, diag, "film: sum %zu is not finite and non-negative", i);
  }
  out->job = *e;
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
  blob->base = NULL;
  blob->len = 0;
  const unsigned char *p = NULL;
  size_t plen = 0;
  int err = unseal(buf, len, STATE_KIND_SCENE, &p, &plen, diag);
  if (err) return err;
  /* A copy: the blob must be aligned for the validator and owned by the job. */
  char *copy = malloc(plen ? plen : 1);
  if (!copy) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for a scene of %zu bytes", plen);
  memcpy(copy, p, plen);
  ibpt_diag_t vd = {{0}};
  if (ibpt_scene_validate(copy, plen, &vd) != 0) {
    free(copy);
    return ibpt_diag_set(diag, IBPT_EFORMAT, "%.400s", vd.msg);
  }
  blob->base = copy;
  blob->len = plen;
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
