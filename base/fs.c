/*
 * File helpers: folders, whole-file reads with a cap, atomic writes, and
 * the 64-bit content hash.
 */
#include <errno.h>
#include <fcntl.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ibpt/base.h"

int ibpt_mkdir_p(const char *path) {
  char tmp[1024];
  if ((size_t)snprintf(tmp, sizeof(tmp), "%s", path) >= sizeof(tmp)) {
    errno = ENAMETOOLONG;
    return IBPT_ETOOLONG;
  }
  for (char *p = tmp + 1; *p; p++)
    if (*p == '/') {
      *p = '\0';
      if (mkdir(tmp, 0755) != 0 && errno != EEXIST) return ibpt_err_from_errno(errno);
      *p = '/';
    }
  return mkdir(tmp, 0755) != 0 && errno != EEXIST ? ibpt_err_from_errno(errno) : 0;
}

int ibpt_file_read(const char *path, size_t cap, ibpt_buf_t *out, ibpt_diag_t *diag) {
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
int ibpt_file_write_atomic(const char *path, const void *data, size_t len) {
  char tmp[800];
  if ((size_t)snprintf(tmp, sizeof(tmp), "%s.tmp", path) >= sizeof(tmp)) {
    errno = ENAMETOOLONG;
    return IBPT_ETOOLONG;
  }
  int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) return ibpt_err_from_errno(errno);
  const char *p = data;
  size_t left = len;
  while (left > 0) {
    ssize_t n = write(fd, p, left);
    if (n <= 0) {
      int e = n < 0 ? errno : ENOSPC;
      close(fd);
      unlink(tmp);
      errno = e;
      return ibpt_err_from_errno(e);
    }
    p += n;
    left -= (size_t)n;
  }
  if (fsync(fd) != 0 || close(fd) != 0 || rename(tmp, path) != 0) {
    int e = errno;
    unlink(tmp);
    errno = e;
    return ibpt_err_from_errno(e);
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

int ibpt_file_read_capped(const char *path, size_t cap, char **out,
                          size_t *out_len, char *why) {
  *out = NULL;
  *out_len = 0;
  struct stat st;
  /* stat() before open() so that a FIFO or a device is refused without
   * blocking in open(); fstat() after it guards against a swap between. */
  if (stat(path, &st) != 0) {
    snprintf(why, IBPT_WHY_MAX, "cannot open: %s", strerror(errno));
    return IBPT_EIO;
  }
  if (!S_ISREG(st.st_mode)) {
    snprintf(why, IBPT_WHY_MAX, "not a regular file");
    return IBPT_EIO;
  }
  if ((unsigned long long)st.st_size > (unsigned long long)cap) {
    snprintf(why, IBPT_WHY_MAX,
             "file is %lld bytes, above the cap of %zu bytes",
             (long long)st.st_size, cap);
    return IBPT_ETOOBIG;
  }
  int fd = open(path, O_RDONLY | O_CLOEXEC | O_NOCTTY);
  if (fd < 0) {
    snprintf(why, IBPT_WHY_MAX, "cannot open: %s", strerror(errno));
    return IBPT_EIO;
  }
  if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    close(fd);
    snprintf(why, IBPT_WHY_MAX, "not a regular file");
    return IBPT_EIO;
  }
  if ((unsigned long long)st.st_size > (unsigned long long)cap) {
    close(fd);
    snprintf(why, IBPT_WHY_MAX,
             "file is %lld bytes, above the cap of %zu bytes",
             (long long)st.st_size, cap);
    return IBPT_ETOOBIG;
  }
  size_t size = (size_t)st.st_size;
  char *buf = malloc(size + 1);
  if (buf == NULL) {
    close(fd);
    snprintf(why, IBPT_WHY_MAX, "out of memory for %zu bytes", size);
    return IBPT_ENOMEM;
  }
  /* Read at most `size` bytes: a file that grows meanwhile is cut at the
   * size that was checked, one that shrinks gives what is there. */
  size_t got = 0;
  while (got < size) {
    ssize_t n = read(fd, buf + got, size - got);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      snprintf(why, IBPT_WHY_MAX, "read error: %s", strerror(errno));
      free(buf);
      close(fd);
      return IBPT_EIO;
    }
    if (n == 0) break;
    got += (size_t)n;
  }
  close(fd);
  buf[got] = '\0';
  *out = buf;
  *out_len = got;
  return 0;
}

uint64_t ibpt_hash64(const void *data, size_t len, uint64_t seed) {
  const unsigned char *p = data;
  uint64_t h = 1469598103934665603ull ^ seed;
  for (size_t i = 0; i < len; i++) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}
