/*
 * Scene bundles: a tar or zip archive (read with libarchive) of scene.json
 * and the mesh files it names, unpacked into a job's folder with caps on
 * the total size and the number of entries; only regular files with
 * relative paths without ".." are accepted.
 */
#include <archive.h>
#include <archive_entry.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bundle.h"
#include "ibpt/base.h"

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

int bundle_extract(const char *body, size_t body_len, const char *dir, uint64_t max_bytes, unsigned max_files,
                   ibpt_diag_t *diag) {
  struct archive *a = archive_read_new();
  archive_read_support_format_tar(a);
  archive_read_support_format_zip(a);
  archive_read_support_filter_gzip(a);
  archive_read_support_filter_zstd(a);
  if (archive_read_open_memory(a, body, body_len) != ARCHIVE_OK) {
    int err = ibpt_diag_set(diag, IBPT_EPARSE, "bundle: not a tar or zip archive: %s",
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
      err = ibpt_diag_set(diag, IBPT_EPARSE, "bundle: %s is not a regular file", name ? name : "?");
      break;
    }
    if (!safe_path(name)) {
      err = ibpt_diag_set(diag, IBPT_EPARSE,
                          "bundle: entry path \"%s\" must be relative, without \"..\", at most %d bytes",
                          name, BUNDLE_PATH_MAX);
      break;
    }
    if (++files > max_files) {
      err = ibpt_diag_set(diag, IBPT_ETOOBIG, "bundle: more than %u files", max_files);
      break;
    }
    char path[1024];
    snprintf(path, sizeof(path), "%s/%s", dir, name);
    char *slash = strrchr(path, '/');
    *slash = '\0';
    ibpt_mkdir_p(path);
    *slash = '/';
    FILE *f = fopen(path, "wb");
    if (!f) {
      err = ibpt_diag_errno(diag, errno, "bundle: cannot write %s", name);
      break;
    }
    la_ssize_t n;
    while ((n = archive_read_data(a, buf, 1 << 16)) > 0) {
      total += (uint64_t)n;
      if (total > max_bytes) {
        err = ibpt_diag_set(diag, IBPT_ETOOBIG, "bundle: unpacks to more than %llu bytes",
                            (unsigned long long)max_bytes);
        break;
      }
      if (fwrite(buf, 1, (size_t)n, f) != (size_t)n) {
        err = ibpt_diag_errno(diag, errno, "bundle: short write of %s", name);
        break;
      }
    }
    if (n < 0 && !err)
      err = ibpt_diag_set(diag, IBPT_EPARSE, "bundle: %s: %s", name, archive_error_string(a));
    /* Buffered data reaches the disk here: a full disk may show only now. */
    if (fclose(f) != 0 && !err)
      err = ibpt_diag_errno(diag, errno, "bundle: cannot write %s", name);
  }
  if (!err && rc != ARCHIVE_EOF && rc != ARCHIVE_OK)
    err = ibpt_diag_set(diag, IBPT_EPARSE, "bundle: %s", archive_error_string(a));
  free(buf);
  archive_read_free(a);
  return err;
}
