/*
 * Private to ibpt-daemon: the files of its own state (state_file.c), each
 * read back as outside bytes. Every state file is an envelope (magic, kind,
 * version, payload length, SHA-256 of the payload) around one payload; the
 * parsers are pure functions of (buffer, length, expected job parameters),
 * shared by the daemon, the tests and the fuzz targets.
 */
#ifndef IBPT_DAEMON_STATE_FILE_H
#define IBPT_DAEMON_STATE_FILE_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/base.h"

#define STATE_KIND_CHECKPOINT 1u /* DATA/jobs/ID/state/checkpoint.bin */
#define STATE_KIND_SCENE 2u      /* DATA/jobs/ID/state/scene.bin */
#define STATE_VERSION 1u
/* Envelope: 8 magic bytes, kind, version, payload length, SHA-256. */
#define STATE_HEADER_BYTES 56u
/* Ranges a checkpoint may list per technique. A job's unmerged ranges are
 * its holes (at most one per lost assignment) plus its assignments in
 * flight (two per device); far below this on any farm. */
#define STATE_MAX_RANGES 65536u
/* Largest film a checkpoint may describe: the scene format's cap. */
#define STATE_MAX_FILM 16384u

/* What the daemon knows of a job from its database row and scene. */
typedef struct {
  uint32_t width, height;
  uint32_t ratio[2];      /* 0: the technique is not used */
  uint32_t spp_target[2]; /* UINT32_MAX: no sample target (time limit) */
} state_job_t;

/* A job's checkpoint: merged counts and sums, and every range of sample
 * indices handed out but not merged (holes and assignments in flight; in
 * an ended job, those it ended without, which a continue hands out). */
typedef struct {
  state_job_t job;
  uint64_t merged[2];
  uint32_t next_sample[2];
  uint32_t num_ranges[2];
  uint32_t *ranges[2]; /* begin, count pairs; parse: malloc'ed, sorted */
  uint32_t ended;      /* written at job end: no range is in flight any more */
  uint64_t rays;
  double device_seconds, elapsed;
  /* Encode: the sums (width*height*3 doubles each). Parse: unused. */
  const double *sum[2];
  /* Parse: where the sums lie in the buffer (unaligned; use state_ckpt_sums). */
  const unsigned char *sum_bytes;
} state_ckpt_t;

/* Encodes `c` (its job, counts, ranges and sums) into a sealed checkpoint
 * file in *out (malloc'ed; the caller frees out->base). Returns 0,
 * IBPT_EINVAL (more ranges than STATE_MAX_RANGES) or IBPT_ENOMEM. */
int state_ckpt_encode(const state_ckpt_t *c, ibpt_buf_t *out);

/* Writes `c` as a sealed checkpoint file at `path` (atomically: PATH.tmp
 * written, fsync'd, renamed, folder fsync'd), streaming: the sums are read
 * where c->sum points (NULL: zeros), never copied into one buffer, so that
 * a thread-pool write needs no second copy of a large film. The same
 * bytes as state_ckpt_encode(). Returns 0, IBPT_EINVAL (too many ranges),
 * IBPT_ENOMEM, or an error from the file system (errno set). */
int state_ckpt_write(const state_ckpt_t *c, const char *path);

/* Parses a checkpoint file of `len` bytes as outside bytes against the
 * job `expect`: envelope and checksum, caps before allocating, film size,
 * ratio and targets equal to the job's, counts within the targets,
 * every range within [0, next_sample) without overlaps, merged plus
 * unmerged equal to next_sample (at most next_sample at job end, whose
 * lost ranges an older daemon did not keep), every float finite and
 * non-negative. Returns 0 with *out filled (out->job: the file's job;
 * free with state_ckpt_free; out->sum_bytes points into `buf`), or
 * IBPT_EFORMAT with the reason. */
int state_ckpt_parse(const void *buf, size_t len, const state_job_t *expect, state_ckpt_t *out,
                     ibpt_diag_t *diag);
/* The same, with `continued_ok`: the job was continued to more samples
 * (POST .../continue) and its first checkpoint since may not be written
 * yet, so an ended checkpoint whose targets are at most expect's passes
 * too (out->job.spp_target has the file's). */
int state_ckpt_parse_ex(const void *buf, size_t len, const state_job_t *expect, int continued_ok,
                        state_ckpt_t *out, ibpt_diag_t *diag);

/* Copies technique t's sums of a parsed checkpoint into dst
 * (width*height*3 doubles). */
void state_ckpt_sums(const state_ckpt_t *c, int t, double *dst);

/* Frees what state_ckpt_parse allocated. */
void state_ckpt_free(state_ckpt_t *c);

/* Largest checkpoint file of a job of this film size, for a capped read. */
size_t state_ckpt_max_bytes(uint32_t width, uint32_t height);

/* Seals a compiled scene blob into a scene state file in *out (malloc'ed).
 * Returns 0 or IBPT_ENOMEM. */
int state_scene_encode(const void *blob, size_t len, ibpt_buf_t *out);

/* Parses a scene state file: envelope, checksum, then every count, offset
 * and index of the blob (ibpt_scene_validate). Returns 0 with a malloc'ed
 * copy of the blob in *blob (the caller frees blob->base), or IBPT_EFORMAT
 * / IBPT_ENOMEM with the reason. */
int state_scene_parse(const void *buf, size_t len, ibpt_buf_t *blob, ibpt_diag_t *diag);
/* The same, saying what was stored: *from (may be NULL) the blob's version
 * in the file (an older one is converted by ibpt_scene_upgrade before it
 * is validated: *blob is IBPT_SCENE_VERSION), stored_sha (may be NULL) the
 * SHA-256 of the blob as the file holds it. */
int state_scene_parse_ex(const void *buf, size_t len, ibpt_buf_t *blob, uint32_t *from,
                         char stored_sha[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag);

/* A scene state file whose blob is a real ibpt blob (magic, total size)
 * of a version older than IBPT_SCENE_VERSION_OLDEST, which no step of
 * ibpt_scene_upgrade converts: 0 with a malloc'ed copy of the blob as
 * stored in *blob (not validated: only its header, whose layout every
 * version shares, may be read; the caller frees blob->base), its version
 * in *version and its SHA-256 in stored_sha (may be NULL); else
 * IBPT_EFORMAT / IBPT_ENOMEM with the reason. For the recompile of a
 * stored job from its kept input (store.c). */
int state_scene_parse_old(const void *buf, size_t len, ibpt_buf_t *blob, uint32_t *version,
                          char stored_sha[IBPT_SHA256_HEX_LEN], ibpt_diag_t *diag);

/* Whether `nb`, a valid blob of the current version recompiled from a
 * stored job's input, is the scene of its stored blob `ob` (olen bytes,
 * of an older version, from state_scene_parse_old): the same camera,
 * environment, bounds, power and rr_depth, and every section but the
 * BVH's (nodes, leaf packets and 8-wide nodes, the layout that changed) of the same
 * count and bytes, so that the job's sums stay valid. 0, or
 * IBPT_EFORMAT with what differs. */
int state_scene_same(const void *nb, const void *ob, size_t olen, ibpt_diag_t *diag);

/* Rewrites the envelope's payload length and SHA-256 over what follows the
 * header of `file` (len >= STATE_HEADER_BYTES): what a forger with write
 * access could do; for tests and fuzz targets, to reach the checks behind
 * the checksum. */
void state_file_reseal(void *file, size_t len);

/* Writes the file at `tmp` (already written) to disk, renames it to
 * `path` and syncs the folder, so that `path` is either the old file or
 * the whole new one after a crash. Returns 0 or IBPT_EIO. */
int state_file_commit(const char *tmp, const char *path);

/* Removes the folder `path` and everything under it, without following
 * links. Returns 0 (also when it does not exist) or IBPT_EIO. */
int state_tree_remove(const char *path);

#endif
