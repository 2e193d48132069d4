/*
 * Private to ibpt-daemon: preparing a submitted job in the thread pool.
 */
#ifndef IBPT_DAEMON_SUBMIT_H
#define IBPT_DAEMON_SUBMIT_H

#include <stddef.h>
#include <stdint.h>

#include "import.h"
#include "internal.h"

typedef struct {
  /* In: the job's folder, the upload (owned), its kind, overrides, caps. */
  char dir[512];
  char *body;
  size_t body_len;
  int is_bundle; /* 0: scene JSON, 1: tar/zip bundle, 2: a .glb */
  uint32_t width, height, max_depth;
  import_limits_t limits; /* of the import child, caps of a bundle included */
  /* Out: the compiled blob (malloc'ed) or an error with its reason and
   * how the import ended (the HTTP status follows from it). */
  import_outcome_t outcome;
  void *blob;
  size_t blob_len;
  char scene_hash[IBPT_SHA256_HEX_LEN]; /* the blob's SHA-256, hashed here rather than on the loop */
  char scene_name[128];
  int err;
  ibpt_diag_t diag;
  /* An animation (frames.count > 0, daemon/frames.c): one job per frame;
   * frame k's folder is DATA/jobs/frame_ids[k] (dir is the first's, where
   * the import runs); out: frame k's blob, sealed into its folder. */
  import_frames_t frames;
  char data_dir[400];
  uint64_t *frame_ids;
  void **frame_blobs;
  size_t *frame_lens;
  char (*frame_hashes)[IBPT_SHA256_HEX_LEN]; /* each frame's SHA-256 (NULL: out of memory, hashed on the loop) */
} submit_work_t;

/* Writes the upload into s->dir/input and has an import child (import.h),
 * confined to that folder, read and compile it; seals the blob into
 * s->dir/state/scene.bin. On failure (s->err) the job's folder is removed.
 * Runs in the thread pool; touches nothing but `s` and the job's folder. */
void submit_prepare(submit_work_t *s);

/* Recompiles a stored job's scene from its kept input folder `input` (as
 * submit_prepare's import left it) for a blob `old` of a version that
 * ibpt_scene_upgrade cannot convert (old_len bytes, its header readable,
 * state_scene_parse_old): the same import child and limits `lim`, at the
 * old film size, `frame` (a one-frame animation range; NULL: a still),
 * the old max_depth, and version 5's one-sided lights. The new blob is
 * validated and must be the same scene (every section but the BVH's
 * byte for byte), so that the job's sums stay valid. Returns 0 with the
 * malloc'ed blob in *out, else the import's error or IBPT_EFORMAT with
 * the reason. Blocks for the import (seconds). */
int submit_recompile(const char *input, const void *old, size_t old_len, const import_frames_t *frame,
                     const import_limits_t *lim, ibpt_buf_t *out, ibpt_diag_t *diag);

#endif
