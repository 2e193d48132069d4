/*
 * Private to ibpt-daemon: bearer tokens and their roles (auth.c).
 */
#ifndef IBPT_DAEMON_AUTH_H
#define IBPT_DAEMON_AUTH_H

#include <stddef.h>

#include "ibpt/base.h"

/* Roles, each allowed what the ones before it are (but worker, which is
 * only for the worker port). */
typedef enum { AUTH_NONE = 0, AUTH_READ, AUTH_SUBMIT, AUTH_ADMIN, AUTH_WORKER } auth_role_t;

typedef struct {
  char name[64];
  auth_role_t role;
  char sha256[IBPT_SHA256_HEX_LEN]; /* of the token, hex */
} auth_entry_t;

typedef struct {
  auth_entry_t *entries;
  unsigned count;
} auth_t;

/* The role's name ("read", ...; "none" for AUTH_NONE); static. */
const char *auth_role_name(auth_role_t r);
/* Parses a role's name as auth_role_name() writes it into `*r`: 0, or
 * IBPT_EINVAL (`*r` untouched) for any other string. */
int auth_role_parse(const char *s, auth_role_t *r);
/* Loads an auth file into `a` (free with auth_free); 0, or an IBPT_E*
 * code (or -errno) with `diag` set. */
int auth_load(const char *path, auth_t *a, ibpt_diag_t *diag);
void auth_free(auth_t *a);
/* The entry whose hash matches `token`, compared in constant time; NULL. */
const auth_entry_t *auth_check(const auth_t *a, const char *token, size_t len);
/* Adds a new random token to the file (created if missing, written
 * atomically, mode 0600) and returns it in `token` (64 hex digits); 0, or
 * an IBPT_E* code or the write's -errno, with `diag` set. */
int auth_add(const char *path, const char *name, auth_role_t role, char token[65], ibpt_diag_t *diag);
/* Creates `path` with an admin and a worker token if it does not exist,
 * leaving their plain text in DATA/admin.token and DATA/worker.token; 0,
 * or auth_add()'s codes. */
int auth_init_default(const char *data_dir, const char *path, ibpt_diag_t *diag);

#endif
