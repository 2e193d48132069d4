/*
 * Finding the token a local daemon left for clients and workers on the
 * same machine (see daemon/auth.c).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/protocol.h"

int ibpt_token_read(const char *path, char *out, size_t cap) {
  FILE *f = fopen(path, "r");
  if (!f) return -1;
  char line[IBPT_TOKEN_FILE_MAX + 2];
  int ok = fgets(line, sizeof(line), f) != NULL;
  fclose(f);
  if (!ok) return -1;
  size_t n = strcspn(line, "\r\n");
  if (n == 0 || n >= cap || n > IBPT_TOKEN_FILE_MAX) return -1;
  memcpy(out, line, n);
  out[n] = '\0';
  return 0;
}

int ibpt_token_find(const char *name, char *out, size_t cap) {
  char path[1024];
  const char *data = getenv("IBPT_DATA");
  if (data && *data) {
    snprintf(path, sizeof(path), "%s/%s", data, name);
    if (ibpt_token_read(path, out, cap) == 0) return 0;
  }
  const char *dirs[] = {"ibpt-data", "/var/lib/ibpt"};
  for (int i = 0; i < 2; i++) {
    snprintf(path, sizeof(path), "%s/%s", dirs[i], name);
    if (ibpt_token_read(path, out, cap) == 0) return 0;
  }
  return -1;
}
