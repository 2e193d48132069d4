/*
 * Finding the token a local daemon left for clients and workers on the
 * same machine (see daemon/auth.c).
 */
#include <arpa/inet.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "ibpt/protocol.h"

int ibpt_token_read(const char *path, char *out, size_t cap) {
  FILE *f = fopen(path, "r");
  if (!f) return ibpt_err_from_errno(errno);
  char line[IBPT_TOKEN_FILE_MAX + 2];
  int ok = fgets(line, sizeof(line), f) != NULL;
  fclose(f);
  if (!ok) return IBPT_EPARSE;
  size_t n = strcspn(line, "\r\n");
  if (n == 0) return IBPT_EPARSE;
  if (n >= cap || n > IBPT_TOKEN_FILE_MAX) return IBPT_ETOOBIG;
  memcpy(out, line, n);
  out[n] = '\0';
  return 0;
}

int ibpt_token_find_dir(const char *name, char *out, size_t cap, char *dir, size_t dir_cap) {
  char path[1024];
  const char *data = getenv("IBPT_DATA");
  const char *dirs[] = {data && *data ? data : NULL, "ibpt-data", "/var/lib/ibpt"};
  for (int i = 0; i < 3; i++) {
    if (!dirs[i]) continue;
    snprintf(path, sizeof(path), "%s/%s", dirs[i], name);
    if (ibpt_token_read(path, out, cap) == 0) {
      if (dir && dir_cap) snprintf(dir, dir_cap, "%s", dirs[i]);
      return 0;
    }
  }
  return IBPT_ENOTFOUND;
}

int ibpt_token_find(const char *name, char *out, size_t cap) {
  return ibpt_token_find_dir(name, out, cap, NULL, 0);
}

/* 127.0.0.0/8, ::1 (with or without URL brackets) or localhost. */
static int host_is_loopback(const char *host) {
  struct in_addr a4;
  struct in6_addr a6;
  char h[64];
  size_t n = strlen(host);
  if (n >= 2 && host[0] == '[' && host[n - 1] == ']' && n - 2 < sizeof(h)) {
    memcpy(h, host + 1, n - 2);
    h[n - 2] = '\0';
    host = h;
  }
  if (!strcasecmp(host, "localhost")) return 1;
  if (inet_pton(AF_INET, host, &a4) == 1) return (ntohl(a4.s_addr) >> 24) == 127;
  if (inet_pton(AF_INET6, host, &a6) == 1) return IN6_IS_ADDR_LOOPBACK(&a6);
  return 0;
}

/* Loopback, or an address that takes every interface (0.0.0.0, ::). */
static int bind_is_local(const char *host) {
  struct in_addr a4;
  struct in6_addr a6;
  if (host_is_loopback(host)) return 1;
  if (inet_pton(AF_INET, host, &a4) == 1) return a4.s_addr == 0;
  if (inet_pton(AF_INET6, host, &a6) == 1) return IN6_IS_ADDR_UNSPECIFIED(&a6);
  return 0;
}

int ibpt_token_owner_ok(const char *addr_line, const char *port_kind, int tls, const char *host,
                        const char *port, char *why, size_t why_size) {
  char http[300], workers[300], tail[16] = "";
  if (!host_is_loopback(host)) {
    snprintf(why, why_size, "%s is not a loopback address", host);
    return 0;
  }
  if (!addr_line ||
      sscanf(addr_line, "ibpt-daemon http %299s workers %299s data %*s %15s", http, workers, tail) < 2) {
    snprintf(why, why_size, "the daemon that owns it left no address (%s)", IBPT_DAEMON_ADDR_FILE);
    return 0;
  }
  int own_tls = !strcmp(tail, "tls");
  const char *bind = !strcmp(port_kind, "http") ? http : workers;
  const char *colon = strrchr(bind, ':');
  char bind_host[300];
  snprintf(bind_host, sizeof(bind_host), "%.*s", colon ? (int)(colon - bind) : 0, bind);
  if (!colon || !bind_is_local(bind_host) || strcmp(colon + 1, port) != 0 || tls != own_tls) {
    snprintf(why, why_size, "it belongs to the daemon at %s%s, not %s:%s", bind, own_tls ? " (TLS)" : "", host,
             port);
    return 0;
  }
  return 1;
}
