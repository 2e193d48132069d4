/*
 * Token files: one token on the first line. A daemon started without
 * --auth leaves DATA/admin.token and DATA/worker.token; clients and workers
 * on the same machine look for them in $IBPT_DATA, ./ibpt-data and
 * /var/lib/ibpt, in that order, when no token is given.
 */
#ifndef IBPT_TOKEN_H
#define IBPT_TOKEN_H

#include <stddef.h>

/* Longest token a file may hold (tokens are 64 hex digits). */
#define IBPT_TOKEN_FILE_MAX 256

/* Reads the first line of `path` into `out`; 0, or -1 if unreadable. */
int ibpt_token_read(const char *path, char *out, size_t cap);

/* Looks for file `name` ("admin.token", "worker.token") in the default
 * places; 0 and the token in `out`, or -1. */
int ibpt_token_find(const char *name, char *out, size_t cap);

#endif
