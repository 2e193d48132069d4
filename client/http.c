/*
 * A small libcurl wrapper: one easy handle per connection to the daemon,
 * reused from request to request (so that polling keeps its TCP
 * connection), replies collected into a growing buffer under a cap,
 * timeouts, an optional bearer token, and a cancel flag that a signal
 * handler can raise.
 *
 * Only http:// and https:// are allowed and redirects are not followed:
 * the daemon has no reason to send the client elsewhere, and a token must
 * not travel to another host.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>
#include <curl/curl.h>

#include "ibpt/client.h"
#include "ibpt/protocol.h"

struct ibpt_http {
  CURL *curl;
  char *base_url;
  struct curl_slist *auth; /* the Authorization header, or NULL */
  long timeout_ms;
  const volatile sig_atomic_t *cancel;
  char errbuf[CURL_ERROR_SIZE];
};

/* A reply being collected. */
typedef struct {
  char *base;
  size_t len, cap_alloc;
  size_t max;
  int too_big;
  int nomem;
} reply_buf_t;

/* The first allocation of a reply buffer; it doubles from there. */
#define REPLY_INITIAL 4096

int ibpt_http_global_init(void) {
  return curl_global_init(CURL_GLOBAL_DEFAULT) == CURLE_OK ? 0 : IBPT_EIO;
}

void ibpt_http_global_cleanup(void) { curl_global_cleanup(); }

static int has_control(const char *s) {
  for (; *s; s++)
    if ((unsigned char)*s < 0x20 || *s == 0x7f) return 1;
  return 0;
}

int ibpt_http_open(const ibpt_http_conf_t *conf, ibpt_http_t **out, ibpt_diag_t *diag) {
  if (out != NULL) *out = NULL;
  if (out == NULL || conf == NULL || conf->base_url == NULL || conf->base_url[0] == '\0')
    return ibpt_diag_set(diag, IBPT_EINVAL, "no daemon address given");
  if (has_control(conf->base_url))
    return ibpt_diag_set(diag, IBPT_EINVAL, "the daemon address contains control characters");
  if (conf->token != NULL && (conf->token[0] == '\0' || has_control(conf->token)))
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "the token is empty or contains control characters");
  ibpt_http_t *h = calloc(1, sizeof(*h));
  if (h == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  /* "host:port" alone means http://host:port; trailing slashes go, so
   * that paths can be appended as they are. */
  const char *scheme = strstr(conf->base_url, "://") ? "" : "http://";
  size_t n = strlen(scheme) + strlen(conf->base_url);
  h->base_url = malloc(n + 1);
  if (h->base_url == NULL) {
    free(h);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  snprintf(h->base_url, n + 1, "%s%s", scheme, conf->base_url);
  while (n > 0 && h->base_url[n - 1] == '/') h->base_url[--n] = '\0';
  if (strncmp(h->base_url, "http://", 7) != 0 && strncmp(h->base_url, "https://", 8) != 0) {
    int err = ibpt_diag_set(diag, IBPT_EINVAL,
                            "daemon address %s: only http:// and https:// are supported",
                            h->base_url);
    ibpt_http_close(h);
    return err;
  }
  if (conf->token != NULL) {
    size_t tn = strlen(conf->token) + sizeof("Authorization: Bearer ");
    char *line = malloc(tn);
    if (line == NULL) {
      ibpt_http_close(h);
      return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
    }
    snprintf(line, tn, "Authorization: Bearer %s", conf->token);
    h->auth = curl_slist_append(NULL, line);
    free(line);
    if (h->auth == NULL) {
      ibpt_http_close(h);
      return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
    }
  }
  h->timeout_ms = conf->timeout_ms;
  h->cancel = conf->cancel;
  h->curl = curl_easy_init();
  if (h->curl == NULL) {
    ibpt_http_close(h);
    return ibpt_diag_set(diag, IBPT_EIO, "cannot initialise libcurl");
  }
  *out = h;
  return 0;
}

void ibpt_http_close(ibpt_http_t *h) {
  if (h == NULL) return;
  if (h->curl) curl_easy_cleanup(h->curl);
  curl_slist_free_all(h->auth);
  free(h->base_url);
  free(h);
}

const char *ibpt_http_base_url(const ibpt_http_t *h) { return h->base_url; }

void ibpt_http_response_free(ibpt_http_response_t *resp) {
  if (resp == NULL) return;
  free(resp->body);
  memset(resp, 0, sizeof(*resp));
}

/* libcurl's write callback: appends to the reply, refusing past the cap
 * (returning a short count makes libcurl stop with CURLE_WRITE_ERROR). */
static size_t on_write(char *data, size_t size, size_t nmemb, void *user) {
  reply_buf_t *r = user;
  size_t n = size * nmemb;
  if (n > r->max - r->len) {
    r->too_big = 1;
    return 0;
  }
  if (r->len + n + 1 > r->cap_alloc) {
    size_t c = r->cap_alloc ? r->cap_alloc : REPLY_INITIAL;
    while (c < r->len + n + 1) c = c > (SIZE_MAX / 2) ? SIZE_MAX : c * 2;
    if (c > r->max + 1) c = r->max + 1;
    char *p = realloc(r->base, c);
    if (p == NULL) {
      r->nomem = 1;
      return 0;
    }
    r->base = p;
    r->cap_alloc = c;
  }
  memcpy(r->base + r->len, data, n);
  r->len += n;
  return n;
}

/* libcurl's progress callback: a non-zero return aborts the transfer. */
static int on_progress(void *user, curl_off_t dltotal, curl_off_t dlnow, curl_off_t ultotal,
                       curl_off_t ulnow) {
  (void)dltotal, (void)dlnow, (void)ultotal, (void)ulnow;
  const ibpt_http_t *h = user;
  return *h->cancel != 0;
}

/* The base URL and `path`, malloc'ed; NULL without memory. */
static char *url_of(const ibpt_http_t *h, const char *path) {
  size_t un = strlen(h->base_url) + strlen(path) + 1;
  char *url = malloc(un);
  if (url) snprintf(url, un, "%s%s", h->base_url, path);
  return url;
}

/* Appends a copy of the Authorization header (if any) to *headers: 0 or
 * IBPT_ENOMEM. */
static int auth_headers(const ibpt_http_t *h, struct curl_slist **headers) {
  for (const struct curl_slist *s = h->auth; s; s = s->next) {
    struct curl_slist *tail = curl_slist_append(*headers, s->data);
    if (tail == NULL) return IBPT_ENOMEM;
    *headers = tail;
  }
  return 0;
}

/* The options every request shares: the URL, http(s) only, no
 * redirects, $IBPT_CA, the connect timeout, the cancel flag, `headers`. */
static void easy_setup(ibpt_http_t *h, const char *url, struct curl_slist *headers) {
  CURL *c = h->curl;
  curl_easy_reset(c);
  h->errbuf[0] = '\0';
  curl_easy_setopt(c, CURLOPT_URL, url);
  curl_easy_setopt(c, CURLOPT_PROTOCOLS_STR, "http,https");
  /* A daemon with its own certificate: trust the CA in $IBPT_CA. */
  const char *ca = getenv("IBPT_CA");
  if (ca && *ca) curl_easy_setopt(c, CURLOPT_CAINFO, ca);
  curl_easy_setopt(c, CURLOPT_FOLLOWLOCATION, 0L);
  curl_easy_setopt(c, CURLOPT_NOSIGNAL, 1L);
  curl_easy_setopt(c, CURLOPT_CONNECTTIMEOUT_MS, IBPT_HTTP_CONNECT_TIMEOUT_MS);
  curl_easy_setopt(c, CURLOPT_USERAGENT, "ibpt/" IBPT_VERSION);
  curl_easy_setopt(c, CURLOPT_ERRORBUFFER, h->errbuf);
  if (h->cancel) {
    curl_easy_setopt(c, CURLOPT_NOPROGRESS, 0L);
    curl_easy_setopt(c, CURLOPT_XFERINFOFUNCTION, on_progress);
    curl_easy_setopt(c, CURLOPT_XFERINFODATA, h);
  }
  if (headers) curl_easy_setopt(c, CURLOPT_HTTPHEADER, headers);
}

int ibpt_http_request(ibpt_http_t *h, const char *method, const char *path,
                      const char *content_type, const void *body, size_t body_len,
                      size_t max_reply, ibpt_http_response_t *resp, ibpt_diag_t *diag) {
  if (resp != NULL) memset(resp, 0, sizeof(*resp));
  if (h == NULL || method == NULL || path == NULL || path[0] != '/' || resp == NULL)
    return ibpt_diag_set(diag, IBPT_EINVAL, "bad HTTP request arguments");
  int post = strcmp(method, "POST") == 0, del = strcmp(method, "DELETE") == 0;
  if (!post && !del && strcmp(method, "GET") != 0)
    return ibpt_diag_set(diag, IBPT_EINVAL, "unsupported HTTP method %s", method);
  if (h->cancel && *h->cancel) return ibpt_diag_set(diag, IBPT_EINTR, "interrupted");

  char *url = url_of(h, path);
  if (url == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  struct curl_slist *headers = NULL, *tail;
  if (auth_headers(h, &headers) != 0) goto nomem;
  if (post) {
    /* Without a type, "Content-Type:" removes the form type that libcurl
     * would otherwise claim for a POST body. */
    char line[160];
    snprintf(line, sizeof(line), "Content-Type:%s%s", content_type ? " " : "",
             content_type ? content_type : "");
    /* No "Expect: 100-continue": the daemon reads every body anyway, and
     * a server that ignores Expect would cost a second's wait. */
    if ((tail = curl_slist_append(headers, line)) == NULL) goto nomem;
    headers = tail;
    if ((tail = curl_slist_append(headers, "Expect:")) == NULL) goto nomem;
    headers = tail;
  }

  reply_buf_t r = {NULL, 0, 0, max_reply, 0, 0};
  CURL *c = h->curl;
  easy_setup(h, url, headers);
  curl_easy_setopt(c, CURLOPT_TIMEOUT_MS, h->timeout_ms > 0 ? h->timeout_ms : 0L);
  curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, on_write);
  curl_easy_setopt(c, CURLOPT_WRITEDATA, &r);
  /* Refuses a reply whose Content-Length already says it is too big. */
  curl_easy_setopt(c, CURLOPT_MAXFILESIZE_LARGE, (curl_off_t)max_reply);
  if (post) {
    curl_easy_setopt(c, CURLOPT_POST, 1L);
    curl_easy_setopt(c, CURLOPT_POSTFIELDS, body ? (const char *)body : "");
    curl_easy_setopt(c, CURLOPT_POSTFIELDSIZE_LARGE, (curl_off_t)(body ? body_len : 0));
  } else {
    curl_easy_setopt(c, CURLOPT_HTTPGET, 1L);
  }
  /* The handle is reused: a DELETE's verb must not stick to the next request. */
  curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, del ? "DELETE" : NULL);

  CURLcode cc = curl_easy_perform(c);
  int err = 0;
  if (cc == CURLE_OK) {
    if (r.base == NULL && (r.base = malloc(1)) == NULL) {
      r.nomem = 1;
    } else {
      r.base[r.len] = '\0';
      resp->body = r.base;
      resp->len = r.len;
      r.base = NULL;
      curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &resp->status);
      char *ct = NULL;
      if (curl_easy_getinfo(c, CURLINFO_CONTENT_TYPE, &ct) == CURLE_OK && ct)
        snprintf(resp->content_type, sizeof(resp->content_type), "%s", ct);
    }
  }
  if (r.nomem) {
    err = ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory reading the reply to %s %s", method,
                        path);
  } else if (cc == CURLE_OK) {
    err = 0;
  } else if (r.too_big || cc == CURLE_FILESIZE_EXCEEDED) {
    err = ibpt_diag_set(diag, IBPT_ETOOBIG,
                        "the reply to %s %s exceeds the client's cap of %zu bytes", method, path,
                        max_reply);
  } else if (cc == CURLE_ABORTED_BY_CALLBACK) {
    err = ibpt_diag_set(diag, IBPT_EINTR, "interrupted");
  } else {
    err = ibpt_diag_set(diag, IBPT_EIO, "cannot reach daemon at %s: %s", h->base_url,
                        h->errbuf[0] ? h->errbuf : curl_easy_strerror(cc));
  }
  if (err) ibpt_http_response_free(resp);
  free(r.base);
  curl_slist_free_all(headers);
  free(url);
  return err;

nomem:
  curl_slist_free_all(headers);
  free(url);
  return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
}

char *ibpt_http_error_message(const ibpt_http_response_t *resp, char *out, size_t size) {
  if (size == 0) return out;
  out[0] = '\0';
  const char *text = NULL;
  size_t tlen = 0;
  cJSON *j = NULL;
  if (resp->body && resp->len) {
    j = cJSON_ParseWithLength(resp->body, resp->len);
    const cJSON *e = cJSON_GetObjectItemCaseSensitive(j, "error");
    if (cJSON_IsString(e) && e->valuestring[0]) {
      text = e->valuestring;
      tlen = strlen(text);
    } else if (j == NULL) {
      /* Not JSON: the first line of the text. */
      text = resp->body;
      while (tlen < resp->len && text[tlen] != '\n' && text[tlen] != '\r') tlen++;
    }
  }
  if (text && tlen) {
    size_t o = 0;
    for (size_t i = 0; i < tlen && o + 1 < size; i++) {
      unsigned char ch = (unsigned char)text[i];
      out[o++] = (ch < 0x20 || ch == 0x7f) ? '?' : (char)ch;
    }
    out[o] = '\0';
  } else {
    snprintf(out, size, "HTTP %ld", resp->status);
  }
  cJSON_Delete(j);
  return out;
}

int ibpt_http_token_owner_ok(const char *url, const char *addr_line, char *why, size_t why_size) {
  char full[1024];
  snprintf(full, sizeof(full), "%s%s", strstr(url, "://") ? "" : "http://", url);
  int ok = 0;
  CURLU *u = curl_url();
  char *scheme = NULL, *host = NULL, *port = NULL;
  if (!u || curl_url_set(u, CURLUPART_URL, full, 0) != CURLUE_OK ||
      curl_url_get(u, CURLUPART_SCHEME, &scheme, 0) != CURLUE_OK ||
      curl_url_get(u, CURLUPART_HOST, &host, 0) != CURLUE_OK ||
      curl_url_get(u, CURLUPART_PORT, &port, CURLU_DEFAULT_PORT) != CURLUE_OK)
    snprintf(why, why_size, "the daemon address %s cannot be parsed", url);
  else
    ok = ibpt_token_owner_ok(addr_line, "http", !strcmp(scheme, "https"), host, port, why, why_size);
  curl_free(scheme);
  curl_free(host);
  curl_free(port);
  curl_url_cleanup(u);
  return ok;
}

/* A stream being read: its chunks go to the caller once the status is 200. */
typedef struct {
  CURL *curl;
  ibpt_http_data_cb cb;
  void *user;
  int stopped; /* the callback asked to stop */
} stream_buf_t;

static size_t on_stream(char *data, size_t size, size_t nmemb, void *user) {
  stream_buf_t *st = user;
  long status = 0;
  curl_easy_getinfo(st->curl, CURLINFO_RESPONSE_CODE, &status);
  if (status != 200) return size * nmemb; /* not a stream: the status says why */
  if (st->cb(st->user, data, size * nmemb) != 0) {
    st->stopped = 1;
    return 0;
  }
  return size * nmemb;
}

int ibpt_http_stream(ibpt_http_t *h, const char *path, long idle_s, ibpt_http_data_cb cb, void *user,
                     long *status, ibpt_diag_t *diag) {
  *status = 0;
  if (h == NULL || path == NULL || path[0] != '/' || cb == NULL)
    return ibpt_diag_set(diag, IBPT_EINVAL, "bad HTTP request arguments");
  if (h->cancel && *h->cancel) return ibpt_diag_set(diag, IBPT_EINTR, "interrupted");
  char *url = url_of(h, path);
  if (url == NULL) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  struct curl_slist *headers = NULL, *tail;
  if (auth_headers(h, &headers) != 0 || (tail = curl_slist_append(headers, "Accept: text/event-stream")) == NULL) {
    curl_slist_free_all(headers);
    free(url);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  headers = tail;
  stream_buf_t st = {h->curl, cb, user, 0};
  easy_setup(h, url, headers);
  CURL *c = h->curl;
  curl_easy_setopt(c, CURLOPT_HTTPGET, 1L);
  curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, on_stream);
  curl_easy_setopt(c, CURLOPT_WRITEDATA, &st);
  /* No overall limit: a silent stream (the daemon pings every 15 s)
   * breaks off after idle_s. */
  curl_easy_setopt(c, CURLOPT_LOW_SPEED_LIMIT, 1L);
  curl_easy_setopt(c, CURLOPT_LOW_SPEED_TIME, idle_s);
  CURLcode cc = curl_easy_perform(c);
  curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, status);
  int err = 0;
  if (cc == CURLE_OK || st.stopped)
    err = 0;
  else if (cc == CURLE_ABORTED_BY_CALLBACK)
    err = ibpt_diag_set(diag, IBPT_EINTR, "interrupted");
  else
    err = ibpt_diag_set(diag, IBPT_EIO, "cannot reach daemon at %s: %s", h->base_url,
                        h->errbuf[0] ? h->errbuf : curl_easy_strerror(cc));
  curl_slist_free_all(headers);
  free(url);
  return err;
}
