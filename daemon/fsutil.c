/*
 * File helpers of the daemon, used from the thread pool and at start-up:
 * folders, whole-file reads with a cap, atomic writes.
 */
#include <errno.h>
#include <fcntl.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "fsutil.h"

int mkdir_p(const char *path) {
  char tmp[1024];
  snprintf(tmp, sizeof(tmp), "%s", path);
  for (char *p = tmp + 1; *p; p++)
    if (*p == '/') {
      *p = '\0';
      if (mkdir(tmp, 0755) != 0 && errno != EEXIST) return -1;
      *p = '/';
    }
  return mkdir(tmp, 0755) != 0 && errno != EEXIST ? -1 : 0;
}

int read_file(const char *path, size_t cap, ibpt_buf_t *out, ibpt_diag_t *diag) {
  out->base = NULL;
  out->len = 0;
  FILE *f = fopen(path, "rb");
  if (!f) return ibpt_diag_set(diag, IBPT_EIO, "cannot open %s: %s", path, strerror(errno));
  struct stat st;
  if (fstat(fileno(f), &st) != 0 || st.st_size < 0 || (uint64_t)st.st_size > cap) {
    fclose(f);
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "%s is larger than %zu bytes", path, cap);
  }
  out->base = malloc((size_t)st.st_size + 1);
  if (!out->base) {
    fclose(f);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory reading %s", path);
  }
  out->len = fread(out->base, 1, (size_t)st.st_size, f);
  fclose(f);
  if (out->len != (size_t)st.st_size) {
    free(out->base);
    out->base = NULL;
    return ibpt_diag_set(diag, IBPT_EIO, "short read of %s", path);
  }
  return 0;
}

/* Writes `len` bytes to `path` atomically. Runs in the thread pool. */
int store_write_atomic(const char *path, const void *data, size_t len) {
  char tmp[800];
  snprintf(tmp, sizeof(tmp), "%s.tmp", path);
  int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) return -1;
  const char *p = data;
  size_t left = len;
  while (left > 0) {
    ssize_t n = write(fd, p, left);
    if (n <= 0) {
      close(fd);
      unlink(tmp);
      return -1;
    }
    p += n;
    left -= (size_t)n;
  }
  if (fsync(fd) != 0 || close(fd) != 0 || rename(tmp, path) != 0) {
    unlink(tmp);
    return -1;
  }
  char dir[800];
  snprintf(dir, sizeof(dir), "%s", path);
  char *slash = strrchr(dir, '/');
  if (slash) {
    *slash = '\0';
    int dfd = open(dir, O_RDONLY | O_DIRECTORY);
    if (dfd >= 0) {
      fsync(dfd);
      close(dfd);
    }
  }
  return 0;
}
