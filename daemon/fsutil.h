/*
 * Private to ibpt-daemon: file helpers (fsutil.c).
 */
#ifndef IBPT_DAEMON_FSUTIL_H
#define IBPT_DAEMON_FSUTIL_H

#include <stddef.h>

#include "ibpt/error.h"

/* Creates a folder and its parents; 0 or -1. */
int mkdir_p(const char *path);
/* Reads a whole file into a malloc'ed buffer (at most `cap` bytes). */
int read_file(const char *path, size_t cap, ibpt_buf_t *out, ibpt_diag_t *diag);
/* Writes `len` bytes to `path` atomically: write, fsync, rename, fsync of
 * the folder. 0 or -1. */
int store_write_atomic(const char *path, const void *data, size_t len);

#endif
