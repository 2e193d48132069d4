/*
 * Preparing a submitted job, in the thread pool: the upload (a scene JSON,
 * or a tar/zip bundle of the scene and its meshes) is written into the
 * job's input/ folder, which holds nothing else, and a child process
 * (import.c), confined to that folder, unpacks, reads and compiles it; the
 * blob it returns is validated and sealed into the job's state/ folder,
 * which no upload can name. A rejected upload leaves nothing behind.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ibpt/log.h"
#include "ibpt/protocol.h"
#include "ibpt/scene.h"
#include "state_file.h"
#include "submit.h"

/* Bytes of a failed import's log copied into the daemon's log. */
#define SUBMIT_LOG_TAIL 2048

/* A refused submission leaves nothing behind (its unpacked bundle could
 * be hundreds of MiB); what its importer said on stderr, when it broke,
 * goes to the daemon's log first. Links are removed, never followed. */
static void submit_discard(const submit_work_t *s) {
  if (s->outcome != IMPORT_REFUSED && s->outcome != IMPORT_OK) {
    char path[1100], tail[SUBMIT_LOG_TAIL + 1];
    snprintf(path, sizeof(path), "%s/input/import.log", s->dir);
    FILE *f = fopen(path, "rb");
    if (f) {
      if (fseek(f, 0, SEEK_END) == 0 && ftell(f) > SUBMIT_LOG_TAIL) fseek(f, -SUBMIT_LOG_TAIL, SEEK_END);
      else fseek(f, 0, SEEK_SET);
      size_t n = fread(tail, 1, SUBMIT_LOG_TAIL, f);
      fclose(f);
      for (size_t i = 0; i < n; i++)
        if ((tail[i] < 0x20 && tail[i] != '\n') || tail[i] == 0x7f) tail[i] = '?';
      tail[n] = '\0';
      if (n)
        ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-daemon: import log of %s (last %zu bytes):\n%s\n",
                      s->dir, n, tail);
    }
  }
  if (state_tree_remove(s->dir) != 0)
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: cannot remove %s: %s\n", s->dir,
                  strerror(errno));
  for (uint32_t k = 1; k < s->frames.count; k++) { /* the other frames' folders */
    char dir[600];
    snprintf(dir, sizeof(dir), "%s/jobs/%llu", s->data_dir, (unsigned long long)s->frame_ids[k]);
    if (state_tree_remove(dir) != 0 && errno != ENOENT)
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: cannot remove %s: %s\n", dir, strerror(errno));
  }
}

/* Overrides, validates and seals one blob into `state`/scene.bin. */
static int submit_seal(submit_work_t *s, void *blob, size_t len, const char *state) {
  char path[1200];
  if (s->max_depth) ((ibpt_scene_header_t *)blob)->max_depth = s->max_depth;
  if ((s->err = ibpt_scene_validate(blob, len, &s->diag)) != 0) {
    s->outcome = IMPORT_BADOUTPUT;
    return s->err;
  }
  ibpt_buf_t sealed = {0};
  if ((s->err = state_scene_encode(blob, len, &sealed)) != 0)
    return ibpt_diag_set(&s->diag, s->err, "out of memory for the scene");
  snprintf(path, sizeof(path), "%s/scene.bin", state);
  if (ibpt_mkdir_p(state) != 0 || ibpt_file_write_atomic(path, sealed.base, sealed.len) != 0) {
    s->err = ibpt_diag_errno(&s->diag, errno, "cannot write %s", path);
    s->outcome = IMPORT_INTERNAL;
  }
  free(sealed.base);
  return s->err;
}

void submit_prepare(submit_work_t *s) {
  s->err = 0;
  s->outcome = IMPORT_INTERNAL;
  char input[1100], state[1100], path[1200];
  snprintf(input, sizeof(input), "%s/input", s->dir);
  snprintf(state, sizeof(state), "%s/state", s->dir);
  if (ibpt_mkdir_p(input) != 0 || ibpt_mkdir_p(state) != 0) {
    s->err = ibpt_diag_errno(&s->diag, errno, "cannot create %s", s->dir);
    submit_discard(s);
    return;
  }
  snprintf(path, sizeof(path), "%s/%s", input, s->is_bundle ? ".upload" : "scene.json");
  if (ibpt_file_write_atomic(path, s->body, s->body_len) != 0) {
    s->err = ibpt_diag_errno(&s->diag, errno, "cannot write %s", path);
    submit_discard(s);
    return;
  }
  /* A still, or every frame of an animation (one blob each). */
  import_result_t r;
  s->err = import_run_frames(input, s->is_bundle, s->width, s->height, s->frames.count ? &s->frames : NULL,
                             &s->limits, &r);
  s->outcome = r.outcome;
  s->diag = r.diag;
  if (s->err) {
    submit_discard(s);
    return;
  }
  snprintf(s->scene_name, sizeof(s->scene_name), "%s", r.scene_name);
  /* The importer's log is kept only when it says something. */
  struct stat st;
  snprintf(path, sizeof(path), "%s/import.log", input);
  if (stat(path, &st) == 0 && st.st_size == 0) unlink(path);
  /* Kept for restarts, sealed (state_file.h): frame k in its own folder. */
  for (uint32_t k = 0; k < (s->frames.count ? s->frames.count : 1); k++) {
    char st_dir[1100];
    if (k == 0) snprintf(st_dir, sizeof(st_dir), "%s", state);
    else snprintf(st_dir, sizeof(st_dir), "%s/jobs/%llu/state", s->data_dir, (unsigned long long)s->frame_ids[k]);
    if (submit_seal(s, s->frames.count ? r.frame_blobs[k] : r.blob, s->frames.count ? r.frame_lens[k] : r.blob_len,
                    st_dir) != 0) {
      import_result_free(&r);
      submit_discard(s);
      return;
    }
  }
  /* The content addresses: a compiled scene can be hundreds of MiB,
   * seconds of SHA-256 that the loop must not spend. */
  if (r.blob) ibpt_sha256_hex(r.blob, r.blob_len, s->scene_hash);
  if (s->frames.count && (s->frame_hashes = calloc(s->frames.count, sizeof(*s->frame_hashes))) != NULL)
    for (uint32_t k = 0; k < s->frames.count; k++)
      ibpt_sha256_hex(r.frame_blobs[k], r.frame_lens[k], s->frame_hashes[k]);
  /* Handed over. */
  s->blob = r.blob;
  s->blob_len = r.blob_len;
  s->frame_blobs = r.frame_blobs;
  s->frame_lens = r.frame_lens;
}

int submit_recompile(const char *input, const void *old, size_t old_len, const import_frames_t *frame,
                     const import_limits_t *lim, ibpt_buf_t *out, ibpt_diag_t *diag) {
  out->base = NULL;
  out->len = 0;
  ibpt_scene_header_t h;
  memcpy(&h, old, sizeof(h));
  import_result_t r;
  int err = import_run_frames(input, IMPORT_KEPT, h.camera.width, h.camera.height, frame, lim, &r);
  if (err) {
    *diag = r.diag;
    return err;
  }
  char path[1200];
  struct stat st;
  snprintf(path, sizeof(path), "%s/import.log", input);
  if (stat(path, &st) == 0 && st.st_size == 0) unlink(path);
  if (frame) { /* handed over */
    out->base = r.frame_blobs[0];
    out->len = r.frame_lens[0];
    r.frame_blobs[0] = NULL;
  } else {
    out->base = r.blob;
    out->len = r.blob_len;
    r.blob = NULL;
  }
  import_result_free(&r);
  ibpt_scene_header_t *nh = (ibpt_scene_header_t *)out->base;
  nh->max_depth = h.max_depth; /* the submission's override, or the scene's own */
  if (h.version < 6u) {
    /* Version 5's lights were one-sided (the flags word was padding, zero
     * as written): the same meaning as the stored blob. */
    ibpt_light_t *lights = (ibpt_light_t *)(out->base + nh->off_lights);
    for (uint32_t i = 0; i < nh->num_lights; i++) lights[i].flags = 0;
  }
  if ((err = ibpt_scene_validate(out->base, out->len, diag)) == 0)
    err = state_scene_same(out->base, old, old_len, diag);
  if (err) {
    free(out->base);
    out->base = NULL;
    out->len = 0;
  }
  return err;
}
