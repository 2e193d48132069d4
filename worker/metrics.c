/*
 * The worker's tiny HTTP listener (--metrics HOST:PORT): GET /healthz and
 * GET /metrics on the worker's own libuv loop, for probes and Prometheus.
 * Each connection sends one request head (parsed by ibpt_httphead_parse,
 * at most IBPT_HTTPHEAD_MAX bytes, within WHTTP_TIMEOUT_MS), gets one
 * answer and is closed. At most WHTTP_MAX_CONNECTIONS at once; more are
 * closed as they arrive.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/httphead.h"
#include "ibpt/protocol.h"
#include "metrics.h"

/* A probe and a scraper or two; beyond that a peer is misbehaving. */
#define WHTTP_MAX_CONNECTIONS 8
/* A scrape sends its head at once; a stalled peer holds little long. */
#define WHTTP_TIMEOUT_MS 5000
/* The largest answer: the metrics of 64 devices fit easily. */
#define WHTTP_BODY_MAX (64u << 10)

typedef struct whttp_conn whttp_conn_t;

struct worker_http {
  uv_tcp_t listener;
  worker_http_fn fn;
  void *user;
  unsigned connections;
  whttp_conn_t *conns;
  char address[80];
};

struct whttp_conn {
  uv_tcp_t tcp;
  uv_timer_t timer;
  worker_http_t *srv; /* NULL once the server is closing */
  int handles;        /* handles not closed yet */
  int answered;
  size_t len;
  char buf[IBPT_HTTPHEAD_MAX + 1];
  uv_write_t wreq;
  char *out;
  whttp_conn_t *next;
};

static void conn_closed(uv_handle_t *h) {
  whttp_conn_t *c = h->data;
  if (--c->handles > 0) return;
  if (c->srv) {
    whttp_conn_t **it = &c->srv->conns;
    while (*it && *it != c) it = &(*it)->next;
    if (*it) *it = c->next;
    c->srv->connections--;
  }
  free(c->out);
  free(c);
}

static void conn_close(whttp_conn_t *c) {
  if (uv_is_closing((uv_handle_t *)&c->tcp)) return;
  uv_close((uv_handle_t *)&c->tcp, conn_closed);
  uv_close((uv_handle_t *)&c->timer, conn_closed);
}

static void on_written(uv_write_t *req, int status) {
  (void)status;
  conn_close(req->data);
}

static void answer(whttp_conn_t *c, int status, const char *ctype, const char *body, size_t len) {
  const char *reason = status == 200 ? "OK" : status == 503 ? "Service Unavailable" : status == 404 ? "Not Found"
                     : status == 405 ? "Method Not Allowed" : "Bad Request";
  c->answered = 1;
  uv_read_stop((uv_stream_t *)&c->tcp);
  c->out = malloc(len + 256);
  if (!c->out) {
    conn_close(c);
    return;
  }
  int n = snprintf(c->out, 256,
                   "HTTP/1.1 %d %s\r\nContent-Type: %s\r\nContent-Length: %zu\r\nConnection: close\r\n\r\n",
                   status, reason, ctype, len);
  memcpy(c->out + n, body, len);
  uv_buf_t b = uv_buf_init(c->out, (unsigned)(n + len));
  c->wreq.data = c;
  if (uv_write(&c->wreq, (uv_stream_t *)&c->tcp, &b, 1, on_written) != 0) conn_close(c);
}

static void answer_text(whttp_conn_t *c, int status, const char *text) {
  answer(c, status, "text/plain; charset=utf-8", text, strlen(text));
}

static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf) {
  whttp_conn_t *c = h->data;
  (void)suggested;
  *buf = uv_buf_init(c->buf + c->len, (unsigned)(IBPT_HTTPHEAD_MAX - c->len));
}

static void on_read(uv_stream_t *s, ssize_t nread, const uv_buf_t *buf) {
  whttp_conn_t *c = s->data;
  (void)buf;
  if (c->answered) return;
  if (nread < 0 || !c->srv) {
    conn_close(c);
    return;
  }
  c->len += (size_t)nread;
  ibpt_httphead_t head;
  int rc = ibpt_httphead_parse(c->buf, c->len, &head);
  if (rc == 0 && c->len < IBPT_HTTPHEAD_MAX) return; /* more to come */
  if (rc <= 0) {
    answer_text(c, 400, "bad request\n");
    return;
  }
  int get = !strcmp(head.method, "GET"), is_head = !strcmp(head.method, "HEAD");
  if (strcmp(head.path, "/healthz") && strcmp(head.path, "/metrics")) {
    answer_text(c, 404, "only /healthz and /metrics\n");
    return;
  }
  if (!get && !is_head) {
    answer_text(c, 405, "GET only\n");
    return;
  }
  char *body = malloc(WHTTP_BODY_MAX);
  if (!body) {
    conn_close(c);
    return;
  }
  int status = 200;
  int metrics = !strcmp(head.path, "/metrics");
  size_t n = c->srv->fn(c->srv->user, metrics, &status, body, WHTTP_BODY_MAX);
  if (n >= WHTTP_BODY_MAX) n = WHTTP_BODY_MAX - 1;
  answer(c, status, metrics ? "text/plain; version=0.0.4" : "text/plain; charset=utf-8", body, is_head ? 0 : n);
  free(body);
}

static void on_timeout(uv_timer_t *t) { conn_close(t->data); }

static void on_connection(uv_stream_t *server, int status) {
  worker_http_t *h = server->data;
  if (status < 0) return;
  whttp_conn_t *c = calloc(1, sizeof(*c));
  if (!c) return;
  uv_tcp_init(server->loop, &c->tcp);
  uv_timer_init(server->loop, &c->timer);
  c->tcp.data = c->timer.data = c;
  c->handles = 2;
  c->srv = h;
  c->next = h->conns;
  h->conns = c;
  h->connections++;
  if (uv_accept(server, (uv_stream_t *)&c->tcp) != 0 || h->connections > WHTTP_MAX_CONNECTIONS) {
    conn_close(c);
    return;
  }
  uv_timer_start(&c->timer, on_timeout, WHTTP_TIMEOUT_MS, 0);
  uv_read_start((uv_stream_t *)&c->tcp, on_alloc, on_read);
}

static void listener_closed(uv_handle_t *handle) { free(handle->data); }

int worker_http_start(uv_loop_t *loop, const char *addr, worker_http_fn fn, void *user, worker_http_t **out,
                      ibpt_diag_t *diag) {
  *out = NULL;
  /* A port alone is on the loopback interface. */
  char given[96];
  if (strlen(addr) < 8 && addr[0] && strspn(addr, "0123456789") == strlen(addr)) {
    snprintf(given, sizeof(given), "127.0.0.1:%s", addr);
    addr = given;
  }
  const char *colon = strrchr(addr, ':');
  char host[64];
  if (!colon || colon == addr || (size_t)(colon - addr) >= sizeof(host))
    return ibpt_diag_set(diag, IBPT_EINVAL, "--metrics: must be HOST:PORT, not %.80s", addr);
  memcpy(host, addr, (size_t)(colon - addr));
  host[colon - addr] = '\0';
  char *end;
  long port = strtol(colon + 1, &end, 10);
  if (!colon[1] || *end || port < 0 || port > 65535)
    return ibpt_diag_set(diag, IBPT_EINVAL, "--metrics: bad port in %.80s", addr);
  worker_http_t *h = calloc(1, sizeof(*h));
  if (!h) return IBPT_ENOMEM;
  h->fn = fn;
  h->user = user;
  int rc = ibpt_listen(loop, &h->listener, host, (int)port, 16, on_connection, h->address, sizeof(h->address),
                       "--metrics", diag);
  h->listener.data = h;
  if (rc != 0) {
    uv_close((uv_handle_t *)&h->listener, listener_closed);
    return rc;
  }
  *out = h;
  return 0;
}

const char *worker_http_address(const worker_http_t *h) { return h->address; }

void worker_http_close(worker_http_t *h) {
  if (!h) return;
  for (whttp_conn_t *c = h->conns; c; c = c->next) {
    c->srv = NULL;
    conn_close(c);
  }
  h->conns = NULL;
  uv_close((uv_handle_t *)&h->listener, listener_closed);
}
