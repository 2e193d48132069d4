/*
 * Preparing a submitted job, in the thread pool: the upload (a scene JSON,
 * or a tar/zip bundle of the scene and its meshes read with libarchive) is
 * written into the job's input/ folder, which holds nothing else, then
 * read and compiled by the scene library like any scene file; the compiled
 * blob is sealed into the job's state/ folder, which no upload can name.
 * A rejected upload leaves nothing behind.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "bundle.h"
#include "state_file.h"
#include "submit.h"

static void prepare(submit_work_t *s) {
  char input[600], state[600];
  snprintf(input, sizeof(input), "%s/input", s->dir);
  snprintf(state, sizeof(state), "%s/state", s->dir);
  if (ibpt_mkdir_p(input) != 0 || ibpt_mkdir_p(state) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot create %s: %s", s->dir, strerror(errno));
    return;
  }
  char scene[1100];
  snprintf(scene, sizeof(scene), "%s/scene.json", input);
  if (s->is_bundle) {
    s->err = bundle_extract(s->body, s->body_len, input, s->max_bytes, s->max_files, &s->diag);
    if (s->err) return;
    FILE *f = fopen(scene, "rb");
    if (!f) {
      s->err = ibpt_diag_set(&s->diag, IBPT_EPARSE, "bundle: no scene.json at its top level");
      return;
    }
    fclose(f);
  } else if (ibpt_file_write_atomic(scene, s->body, s->body_len) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot write %s", scene);
    return;
  }
  ibpt_buf_t blob;
  s->err = ibpt_scene_load_blob(scene, s->width, s->height, &blob, s->scene_name, sizeof(s->scene_name),
                                &s->diag);
  if (s->err) return;
  if (s->max_depth) ((ibpt_scene_header_t *)blob.base)->max_depth = s->max_depth;
  s->err = ibpt_scene_validate(blob.base, blob.len, &s->diag);
  ibpt_buf_t sealed = {0};
  if (!s->err && (s->err = state_scene_encode(blob.base, blob.len, &sealed)) != 0)
    ibpt_diag_set(&s->diag, s->err, "out of memory for the scene");
  if (s->err) {
    free(blob.base);
    return;
  }
  /* Kept for restarts. */
  char path[1100];
  snprintf(path, sizeof(path), "%s/scene.bin", state);
  if (ibpt_file_write_atomic(path, sealed.base, sealed.len) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot write %s", path);
    free(sealed.base);
    free(blob.base);
    return;
  }
  free(sealed.base);
  s->blob = blob.base;
  s->blob_len = blob.len;
}

void submit_prepare(submit_work_t *s) {
  s->err = 0;
  prepare(s);
  if (s->err && state_tree_remove(s->dir) != 0)
    fprintf(stderr, "ibpt-daemon: cannot remove %s: %s\n", s->dir, strerror(errno));
}
