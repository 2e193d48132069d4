/*
 * The live status page at `/`: static files embedded in the binary,
 * served without a token (they hold no data; the page asks for one and
 * uses it against the API). Each has an ETag; the HTML is no-cache so a
 * new daemon's page is picked up at once, the rest revalidate too.
 */
#include <h2o.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "internal.h"
#include "query.h"
#include "web.h"

const web_asset_t *web_asset_find(const char *path) {
  if (!strcmp(path, "/")) path = "/index.html";
  for (const web_asset_t *a = web_assets; a->path; a++)
    if (!strcmp(a->path, path)) return a;
  return NULL;
}

int web_route(daemon_t *d, h2o_req_t *req, const char *path) {
  (void)d;
  if (!strncmp(path, "/api/", 5) || !strcmp(path, "/metrics")) return -1;
  const web_asset_t *a = web_asset_find(path);
  if (!a) return -1;
  int get = h2o_memis(req->method.base, req->method.len, H2O_STRLIT("GET"));
  int head = h2o_memis(req->method.base, req->method.len, H2O_STRLIT("HEAD"));
  h2o_headers_t *hs = &req->res.headers;
  if (!get && !head) {
    req->res.status = ibpt_err_http_status(IBPT_EMETHOD);
    req->res.reason = "Method Not Allowed";
    h2o_add_header(&req->pool, hs, H2O_TOKEN_CONTENT_TYPE, NULL, H2O_STRLIT("text/plain"));
    h2o_send_inline(req, H2O_STRLIT("the page takes GET\n"));
    return 0;
  }
  /* The page's files take no query parameters either (docs/http-api.md). */
  query_t q;
  char msg[200], body[260];
  if (req->query_at != SIZE_MAX &&
      query_parse_buf(req->path.base + req->query_at + 1, req->path.len - req->query_at - 1,
                      (const char *const[]){NULL}, &q, msg, sizeof(msg)) != 0) {
    cJSON *e = cJSON_CreateObject();
    char clean[200];
    ibpt_utf8_sanitize(msg, clean, sizeof(clean));
    cJSON_AddStringToObject(e, "error", clean);
    int n = cJSON_PrintPreallocated(e, body, sizeof(body), 0) ? (int)strlen(body) : 0;
    cJSON_Delete(e);
    req->res.status = ibpt_err_http_status(IBPT_EINVAL);
    req->res.reason = "Bad Request";
    h2o_add_header(&req->pool, hs, H2O_TOKEN_CONTENT_TYPE, NULL, H2O_STRLIT("application/json"));
    h2o_send_inline(req, body, (size_t)n);
    return 0;
  }
  h2o_add_header(&req->pool, hs, H2O_TOKEN_ETAG, NULL, a->etag, strlen(a->etag));
  h2o_add_header(&req->pool, hs, H2O_TOKEN_CACHE_CONTROL, NULL, H2O_STRLIT("no-cache"));
  h2o_add_header_by_str(&req->pool, hs, H2O_STRLIT("x-content-type-options"), 0, NULL, H2O_STRLIT("nosniff"));
  /* The page loads only its own files and talks only to this daemon. */
  h2o_add_header_by_str(&req->pool, hs, H2O_STRLIT("content-security-policy"), 0, NULL,
                        H2O_STRLIT("default-src 'self'; img-src 'self' blob:; connect-src 'self'; frame-ancestors 'none'"));
  ssize_t i = h2o_find_header(&req->headers, H2O_TOKEN_IF_NONE_MATCH, -1);
  if (i >= 0 && h2o_memis(req->headers.entries[i].value.base, req->headers.entries[i].value.len, a->etag,
                          strlen(a->etag))) {
    req->res.status = 304;
    req->res.reason = "Not Modified";
    h2o_send_inline(req, "", 0);
    return 0;
  }
  req->res.status = 200;
  req->res.reason = "OK";
  req->res.content_length = a->len;
  h2o_add_header(&req->pool, hs, H2O_TOKEN_CONTENT_TYPE, NULL, a->ctype, strlen(a->ctype));
  h2o_send_inline(req, (const char *)a->data, a->len);
  return 0;
}
