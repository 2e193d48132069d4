/*
 * Preparing a submitted job, in the thread pool: the upload (a scene JSON,
 * or a tar/zip bundle of the scene and its meshes) is written into the
 * job's folder, and a child process (import.c) unpacks, reads and compiles
 * it; the blob it returns has been validated.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "submit.h"

void submit_prepare(submit_work_t *s) {
  s->err = 0;
  s->outcome = IMPORT_INTERNAL;
  if (ibpt_mkdir_p(s->dir) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot create %s: %s", s->dir, strerror(errno));
    return;
  }
  char path[1100];
  snprintf(path, sizeof(path), "%s/%s", s->dir, s->is_bundle ? ".upload" : "scene.json");
  if (ibpt_file_write_atomic(path, s->body, s->body_len) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot write %s", path);
    return;
  }
  import_result_t r;
  s->err = import_run(s->dir, s->is_bundle, s->width, s->height, &s->limits, &r);
  s->outcome = r.outcome;
  s->diag = r.diag;
  if (s->err) return;
  snprintf(s->scene_name, sizeof(s->scene_name), "%s", r.scene_name);
  if (s->max_depth) ((ibpt_scene_header_t *)r.blob)->max_depth = s->max_depth;
  s->err = ibpt_scene_validate(r.blob, r.blob_len, &s->diag);
  if (s->err) {
    s->outcome = IMPORT_BADOUTPUT;
    free(r.blob);
    return;
  }
  /* Kept for restarts. */
  snprintf(path, sizeof(path), "%s/scene.bin", s->dir);
  if (ibpt_file_write_atomic(path, r.blob, r.blob_len) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot write %s", path);
    s->outcome = IMPORT_INTERNAL;
    free(r.blob);
    return;
  }
  s->blob = r.blob;
  s->blob_len = r.blob_len;
}
