/*
 * Private to ibpt-daemon: the web page's files, embedded at build time
 * (cmake/embed_web.cmake over daemon/web/), and their route (web.c).
 */
#ifndef IBPT_DAEMON_WEB_H
#define IBPT_DAEMON_WEB_H

#include <stddef.h>

typedef struct {
  const char *path;  /* "/index.html" */
  const char *ctype; /* Content-Type */
  const unsigned char *data;
  size_t len;
  const char *etag; /* quoted, from the file's SHA-256 */
} web_asset_t;

/* Every embedded file, ended by an entry whose path is NULL. */
extern const web_asset_t web_assets[];

/* The asset served at `path` ("/" is /index.html), or NULL. */
const web_asset_t *web_asset_find(const char *path);

#endif
