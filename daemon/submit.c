/*
 * Preparing a submitted job, in the thread pool: the upload (a scene JSON,
 * or a tar/zip bundle of the scene and its meshes read with libarchive) is
 * written into the job's folder, then read and compiled by the protocol
 * library like any scene file.
 */
#include <archive.h>
#include <archive_entry.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "submit.h"

/* A bundle entry's path: relative, no "..", at most this long. */
#define BUNDLE_PATH_MAX 255

static int safe_path(const char *p) {
  if (!*p || p[0] == '/' || strlen(p) > BUNDLE_PATH_MAX) return 0;
  const char *s = p;
  while (*s) {
    const char *e = strchr(s, '/');
    size_t n = e ? (size_t)(e - s) : strlen(s);
    if ((n == 2 && s[0] == '.' && s[1] == '.') || n == 0) return 0;
    s += n;
    if (*s == '/') s++;
  }
  for (const char *c = p; *c; c++)
    if ((unsigned char)*c < 0x20 || *c == '\\') return 0;
  return 1;
}

static int write_all(const char *path, const void *data, size_t len) {
  FILE *f = fopen(path, "wb");
  if (!f) return -1;
  int ok = fwrite(data, 1, len, f) == len;
  ok = (fclose(f) == 0) && ok;
  return ok ? 0 : -1;
}

static int extract_bundle(submit_work_t *s) {
  struct archive *a = archive_read_new();
  archive_read_support_format_tar(a);
  archive_read_support_format_zip(a);
  archive_read_support_filter_gzip(a);
  archive_read_support_filter_zstd(a);
  if (archive_read_open_memory(a, s->body, s->body_len) != ARCHIVE_OK) {
    int err = ibpt_diag_set(&s->diag, IBPT_EPARSE, "bundle: not a tar or zip archive: %s",
                            archive_error_string(a));
    archive_read_free(a);
    return err;
  }
  struct archive_entry *e;
  uint64_t total = 0;
  unsigned files = 0;
  int err = 0, rc;
  char *buf = malloc(1 << 16);
  while (!err && (rc = archive_read_next_header(a, &e)) == ARCHIVE_OK) {
    const char *name = archive_entry_pathname(e);
    while (name && name[0] == '.' && name[1] == '/') name += 2;
    mode_t type = archive_entry_filetype(e);
    if (!name || !*name || (type == AE_IFDIR)) continue;
    if (type != AE_IFREG) {
      err = ibpt_diag_set(&s->diag, IBPT_EPARSE, "bundle: %s is not a regular file", name ? name : "?");
      break;
    }
    if (!safe_path(name)) {
      err = ibpt_diag_set(&s->diag, IBPT_EPARSE,
                          "bundle: entry path \"%s\" must be relative, without \"..\", at most %d bytes",
                          name, BUNDLE_PATH_MAX);
      break;
    }
    if (++files > s->max_files) {
      err = ibpt_diag_set(&s->diag, IBPT_ETOOBIG, "bundle: more than %u files", s->max_files);
      break;
    }
    char path[1024];
    snprintf(path, sizeof(path), "%s/%s", s->dir, name);
    char *slash = strrchr(path, '/');
    *slash = '\0';
    mkdir_p(path);
    *slash = '/';
    FILE *f = fopen(path, "wb");
    if (!f) {
      err = ibpt_diag_set(&s->diag, IBPT_EIO, "bundle: cannot write %s: %s", name, strerror(errno));
      break;
    }
    la_ssize_t n;
    while ((n = archive_read_data(a, buf, 1 << 16)) > 0) {
      total += (uint64_t)n;
      if (total > s->max_bytes) {
        err = ibpt_diag_set(&s->diag, IBPT_ETOOBIG, "bundle: unpacks to more than %llu bytes",
                            (unsigned long long)s->max_bytes);
        break;
      }
      if (fwrite(buf, 1, (size_t)n, f) != (size_t)n) {
        err = ibpt_diag_set(&s->diag, IBPT_EIO, "bundle: short write of %s", name);
        break;
      }
    }
    if (n < 0 && !err)
      err = ibpt_diag_set(&s->diag, IBPT_EPARSE, "bundle: %s: %s", name, archive_error_string(a));
    fclose(f);
  }
  if (!err && rc != ARCHIVE_EOF && rc != ARCHIVE_OK)
    err = ibpt_diag_set(&s->diag, IBPT_EPARSE, "bundle: %s", archive_error_string(a));
  free(buf);
  archive_read_free(a);
  return err;
}

void submit_prepare(submit_work_t *s) {
  s->err = 0;
  if (mkdir_p(s->dir) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot create %s: %s", s->dir, strerror(errno));
    return;
  }
  char scene[1100];
  snprintf(scene, sizeof(scene), "%s/scene.json", s->dir);
  if (s->is_bundle) {
    s->err = extract_bundle(s);
    if (s->err) return;
    FILE *f = fopen(scene, "rb");
    if (!f) {
      s->err = ibpt_diag_set(&s->diag, IBPT_EPARSE, "bundle: no scene.json at its top level");
      return;
    }
    fclose(f);
  } else if (write_all(scene, s->body, s->body_len) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot write %s", scene);
    return;
  }
  ibpt_scene_desc_t desc;
  s->err = ibpt_scene_load(scene, &desc, &s->diag);
  if (s->err) return;
  snprintf(s->scene_name, sizeof(s->scene_name), "%.127s", desc.name);
  ibpt_buf_t blob;
  s->err = ibpt_scene_compile(&desc, s->width, s->height, &blob, &s->diag);
  ibpt_scene_desc_free(&desc);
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
  if (store_write_atomic(path, blob.base, blob.len) != 0) {
    s->err = ibpt_diag_set(&s->diag, IBPT_EIO, "cannot write %s", path);
    free(blob.base);
    return;
  }
  s->blob = blob.base;
  s->blob_len = blob.len;
}
