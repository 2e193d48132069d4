/*
 * Private to ibpt-daemon: preparing a submitted job in the thread pool.
 */
#ifndef IBPT_DAEMON_SUBMIT_H
#define IBPT_DAEMON_SUBMIT_H

#include <stddef.h>
#include <stdint.h>

#include "internal.h"

typedef struct {
  /* In: the job's folder, the upload (owned), its kind, overrides, caps. */
  char dir[512];
  char *body;
  size_t body_len;
  int is_bundle;
  uint32_t width, height, max_depth;
  uint64_t max_bytes;
  unsigned max_files;
  /* Out: the compiled blob (malloc'ed) or an error with its reason. */
  void *blob;
  size_t blob_len;
  char scene_name[128];
  int err;
  ibpt_diag_t diag;
} submit_work_t;

/* Writes the upload into s->dir/input, reads and compiles the scene and
 * seals it into s->dir/state/scene.bin. On failure (s->err) the job's
 * folder is removed. Runs in the thread pool; touches nothing but `s` and
 * the job's folder. */
void submit_prepare(submit_work_t *s);

#endif
