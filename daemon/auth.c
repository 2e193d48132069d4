/*
 * Tokens: the auth file (JSON: name, role and the SHA-256 of each token,
 * never the token itself), constant-time lookup, and `ibpt-daemon token
 * new`. Without --auth the daemon keeps DATA/auth.json and, on first start,
 * creates one admin and one worker token whose plain text it leaves in
 * DATA/admin.token and DATA/worker.token (mode 0600), where a client or a
 * worker on the same machine finds them.
 */
#include <errno.h>
#include <fcntl.h>
#include <openssl/crypto.h>
#include <openssl/rand.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cjson/cJSON.h>

#include "auth.h"
#include "ibpt/log.h"
#include "ibpt/protocol.h"
#include "internal.h"

/* An auth file holds at most this many tokens and this many bytes. */
#define AUTH_MAX_TOKENS 4096
#define AUTH_FILE_MAX (4u << 20)

const char *auth_role_name(auth_role_t r) {
  switch (r) {
  case AUTH_READ:
    return "read";
  case AUTH_SUBMIT:
    return "submit";
  case AUTH_ADMIN:
    return "admin";
  case AUTH_WORKER:
    return "worker";
  default:
    return "none";
  }
}

int auth_role_parse(const char *s, auth_role_t *r) {
  const auth_role_t all[] = {AUTH_READ, AUTH_SUBMIT, AUTH_ADMIN, AUTH_WORKER};
  for (int i = 0; i < 4; i++)
    if (!strcmp(s, auth_role_name(all[i]))) {
      *r = all[i];
      return 0;
    }
  return IBPT_EINVAL;
}

void auth_free(auth_t *a) {
  free(a->entries);
  a->entries = NULL;
  a->count = 0;
}

int auth_load(const char *path, auth_t *a, ibpt_diag_t *diag) {
  memset(a, 0, sizeof(*a));
  ibpt_buf_t b;
  int err = ibpt_file_read(path, AUTH_FILE_MAX, &b, diag);
  if (err) return err;
  cJSON *root = cJSON_ParseWithLength(b.base, b.len);
  free(b.base);
  cJSON *list = root ? cJSON_GetObjectItemCaseSensitive(root, "tokens") : NULL;
  if (!cJSON_IsArray(list)) {
    cJSON_Delete(root);
    return ibpt_diag_set(diag, IBPT_EPARSE, "%s: not an auth file (an object with a \"tokens\" array)", path);
  }
  int n = cJSON_GetArraySize(list);
  if (n > AUTH_MAX_TOKENS) {
    cJSON_Delete(root);
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "%s: more than %d tokens", path, AUTH_MAX_TOKENS);
  }
  a->entries = calloc((size_t)(n ? n : 1), sizeof(*a->entries));
  if (!a->entries) {
    cJSON_Delete(root);
    return IBPT_ENOMEM;
  }
  cJSON *e;
  int i = 0;
  cJSON_ArrayForEach(e, list) {
    const cJSON *name = cJSON_GetObjectItemCaseSensitive(e, "name");
    const cJSON *role = cJSON_GetObjectItemCaseSensitive(e, "role");
    const cJSON *hash = cJSON_GetObjectItemCaseSensitive(e, "sha256");
    auth_entry_t *x = &a->entries[i];
    if (!cJSON_IsString(name) || !cJSON_IsString(role) || !cJSON_IsString(hash) ||
        !ibpt_sha256_hex_valid(hash->valuestring) || strlen(name->valuestring) >= sizeof(x->name) ||
        auth_role_parse(role->valuestring, &x->role) != 0) {
      cJSON_Delete(root);
      auth_free(a);
      return ibpt_diag_set(diag, IBPT_EPARSE, "%s: tokens[%d] needs name, role (admin, submit, read, worker) and sha256",
                           path, i);
    }
    snprintf(x->name, sizeof(x->name), "%s", name->valuestring);
    memcpy(x->sha256, hash->valuestring, IBPT_SHA256_HEX_LEN);
    i++;
  }
  a->count = (unsigned)i;
  cJSON_Delete(root);
  return 0;
}

const auth_entry_t *auth_check(const auth_t *a, const char *token, size_t len) {
  if (len == 0 || len > IBPT_WIRE_TOKEN_MAX) return NULL;
  char h[IBPT_SHA256_HEX_LEN];
  ibpt_sha256_hex(token, len, h);
  const auth_entry_t *found = NULL;
  /* Every entry is compared, in constant time, whatever matches. */
  for (unsigned i = 0; i < a->count; i++)
    if (CRYPTO_memcmp(h, a->entries[i].sha256, IBPT_SHA256_HEX_LEN) == 0) found = &a->entries[i];
  return found;
}

/* Writes `path` through a temporary file and a rename; 0, or the failed
 * call's -errno (EIO for a short write that set none). */
static int write_atomic(const char *path, const char *data, size_t len, mode_t mode) {
  char tmp[1100];
  snprintf(tmp, sizeof(tmp), "%s.tmp.%ld", path, (long)getpid());
  int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC, mode);
  if (fd < 0) return ibpt_err_from_errno(errno);
  int e = 0;
  errno = 0;
  if (write(fd, data, len) != (ssize_t)len) e = errno ? errno : EIO;
  if (fsync(fd) != 0 && !e) e = errno;
  if (close(fd) != 0 && !e) e = errno;
  if (!e && rename(tmp, path) != 0) e = errno;
  if (e) {
    unlink(tmp);
    return ibpt_err_from_errno(e);
  }
  return 0;
}

/* A fresh token: 32 random bytes as 64 hex digits; 0, or IBPT_EIO when
 * OpenSSL has no random bytes. */
static int new_token(char out[65]) {
  unsigned char r[32];
  if (RAND_bytes(r, sizeof(r)) != 1) return IBPT_EIO;
  for (int i = 0; i < 32; i++) snprintf(out + 2 * i, 3, "%02x", r[i]);
  return 0;
}

int auth_add(const char *path, const char *name, auth_role_t role, char token[65], ibpt_diag_t *diag) {
  if (!*name || strlen(name) >= 64)
    return ibpt_diag_set(diag, IBPT_EINVAL, "token name: 1 to 63 bytes");
  cJSON *root = NULL;
  ibpt_buf_t b;
  ibpt_diag_t ignore;
  if (ibpt_file_read(path, AUTH_FILE_MAX, &b, &ignore) == 0) {
    root = cJSON_ParseWithLength(b.base, b.len);
    free(b.base);
    if (!root || !cJSON_IsArray(cJSON_GetObjectItemCaseSensitive(root, "tokens"))) {
      cJSON_Delete(root);
      return ibpt_diag_set(diag, IBPT_EPARSE, "%s: not an auth file; not changed", path);
    }
  } else {
    root = cJSON_CreateObject();
    cJSON_AddArrayToObject(root, "tokens");
  }
  if (new_token(token) != 0) {
    cJSON_Delete(root);
    return ibpt_diag_set(diag, IBPT_EIO, "no random bytes for a token");
  }
  char h[IBPT_SHA256_HEX_LEN];
  ibpt_sha256_hex(token, 64, h);
  cJSON *e = cJSON_CreateObject();
  cJSON_AddStringToObject(e, "name", name);
  cJSON_AddStringToObject(e, "role", auth_role_name(role));
  cJSON_AddStringToObject(e, "sha256", h);
  cJSON_AddItemToArray(cJSON_GetObjectItemCaseSensitive(root, "tokens"), e);
  char *text = cJSON_Print(root);
  cJSON_Delete(root);
  if (!text) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for %s", path);
  int rc = write_atomic(path, text, strlen(text), 0600);
  free(text);
  if (rc != 0) return ibpt_diag_errno(diag, ibpt_err_errno(rc), "cannot write %s", path);
  return 0;
}

int auth_init_default(const char *data_dir, const char *path, ibpt_diag_t *diag) {
  struct stat st;
  if (stat(path, &st) == 0) return 0;
  const struct {
    const char *name, *file;
    auth_role_t role;
  } first[] = {{"local-admin", "admin.token", AUTH_ADMIN}, {"local-worker", "worker.token", AUTH_WORKER}};
  for (int i = 0; i < 2; i++) {
    char token[65], file[600];
    int err = auth_add(path, first[i].name, first[i].role, token, diag);
    if (err) return err;
    snprintf(file, sizeof(file), "%s/%s", data_dir, first[i].file);
    char line[80];
    snprintf(line, sizeof(line), "%s\n", token);
    int rc = write_atomic(file, line, strlen(line), 0600);
    if (rc != 0) return ibpt_diag_errno(diag, ibpt_err_errno(rc), "cannot write %s", file);
  }
  ibpt_log_line(IBPT_LOG_INFO, NULL,
                "ibpt-daemon: created %s with an admin and a worker token (%s/admin.token, "
                "%s/worker.token)\n",
                path, data_dir, data_dir);
  return 0;
}
