/*
 * Preparing a submitted job, in the thread pool: the upload (a scene JSON,
 * or a tar/zip bundle of the scene and its meshes read with libarchive) is
 * written into the job's folder, then read and compiled by the protocol
 * library like any scene file.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "bundle.h"
#include "submit.h"

void submit_prepare(submit_work_t *s) {
  s->err = 0;
  if (ibpt_mkdir_p(s->dir) != 0) {
    s->err = ibpt_diag_set(&s->diag, ibpt_err_from_errno(errno), "cannot create %s: %s", s->dir, strerror(errno));
    return;
  }
  char scene[1100];
  snprintf(scene, sizeof(scene), "%s/scene.json", s->dir);
  if (s->is_bundle) {
    s->err = bundle_extract(s->body, s->body_len, s->dir, s->max_bytes, s->max_files, &s->diag);
    if (s->err) return;
    FILE *f = fopen(scene, "rb");
    if (!f) {
      s->err = ibpt_diag_set(&s->diag, IBPT_EPARSE, "bundle: no scene.json at its top level");
      return;
    }
    fclose(f);
  } else if (ibpt_file_write_atomic(scene, s->body, s->body_len) != 0) {
    s->err = ibpt_diag_set(&s->diag, ibpt_err_from_errno(errno), "cannot write %s: %s", scene, strerror(errno));
    return;
  }
  ibpt_buf_t blob;
  s->err = ibpt_scene_load_blob(scene, s->width, s->height, &blob, s->scene_name, sizeof(s->scene_name),
                                &s->diag);
  /* A file the upload names but lacks is the client's mistake, not the disk's. */
  if (s->err == IBPT_EIO) s->err = IBPT_ESCENE;
  if (s->err) return;
  if (s->max_depth) ((ibpt_scene_header_t *)blob.base)->max_depth = s->max_depth;
  s->err = ibpt_scene_validate(blob.base, blob.len, &s->diag);
  if (s->err) {
    free(blob.base);
    return;
  }
  /* Kept for restarts. */
  char path[1100];
  snprintf(path, sizeof(path), "%s/scene.bin", s->dir);
  if (ibpt_file_write_atomic(path, blob.base, blob.len) != 0) {
    s->err = ibpt_diag_set(&s->diag, ibpt_err_from_errno(errno), "cannot write %s: %s", path, strerror(errno));
    free(blob.base);
    return;
  }
  s->blob = blob.base;
  s->blob_len = blob.len;
}
