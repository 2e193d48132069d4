/*
 * Output paths: the format follows the extension, and the folder is
 * tried before a render or a download starts, so that a typo costs
 * nothing (see ibpt/base.h).
 */
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ibpt/base.h"

static int ends_with(const char *s, const char *ext) {
  size_t n = strlen(s), e = strlen(ext);
  return n > e && !strcasecmp(s + n - e, ext);
}

int ibpt_output_format(const char *path, const char *what, ibpt_diag_t *diag) {
  if (ends_with(path, ".exr")) return 0;
  if (ends_with(path, ".png")) return 1;
  return ibpt_diag_set(diag, IBPT_EINVAL, "%s: the file must end in .exr (OpenEXR) or .png (8-bit sRGB), not \"%.200s\"",
                       what, path);
}

int ibpt_output_check(const char *path, const char *what, ibpt_diag_t *diag) {
  int fmt = ibpt_output_format(path, what, diag);
  if (fmt < 0) return fmt;
  struct stat st;
  if (stat(path, &st) == 0 && S_ISDIR(st.st_mode))
    return ibpt_diag_set(diag, IBPT_EIO, "%s: %.300s is a folder", what, path);
  char dir[4096];
  const char *slash = strrchr(path, '/');
  if (!slash)
    snprintf(dir, sizeof(dir), ".");
  else if (slash == path)
    snprintf(dir, sizeof(dir), "/");
  else
    snprintf(dir, sizeof(dir), "%.*s", (int)(slash - path), path);
  if (stat(dir, &st) != 0 || !S_ISDIR(st.st_mode))
    return ibpt_diag_set(diag, IBPT_EIO, "%s: the folder %.300s does not exist", what, dir);
  /* Permission bits do not tell (root, ACLs, a read-only mount): try. */
  char probe[4200];
  snprintf(probe, sizeof(probe), "%s/.ibpt-probe.%ld", dir, (long)getpid());
  int fd = open(probe, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) {
    int e = errno;
    if (e == EEXIST) return fmt; /* a probe of ours left over: the folder takes files */
    return ibpt_diag_set(diag, IBPT_EIO, "%s: cannot write in the folder %.300s: %s", what, dir, strerror(e));
  }
  close(fd);
  unlink(probe);
  return fmt;
}
