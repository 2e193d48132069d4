/*
 * The framed libuv connection (include/ibpt/protocol.h): one uv_tcp_t, an
 * optional TLS session, a frame reader and a capped write queue, for the
 * daemon's worker port and the worker alike.
 *
 * Everything the connection owns is freed in one place, conn_closed(),
 * libuv's close callback, after the user's on_close. Nothing calls back
 * into the user from inside an ibpt_conn_* call; a close from inside a
 * callback only marks the connection and hands the handle to uv_close,
 * whose callback runs later from the loop. That is what makes a reader
 * freed inside its own callback (a BYE in on_frame) impossible.
 */
#include <stdlib.h>
#include <string.h>
#include <uv.h>

#include "ibpt/protocol.h"

/* Bytes read per read callback: a few TLS records; a frame larger than
 * this is assembled by the frame reader over several reads. */
#define CONN_READ_BUFFER (64 * 1024)

struct ibpt_conn {
  uv_tcp_t tcp;
  uv_connect_t connect_req;
  ibpt_conn_config_t cfg;
  char peer_host[256]; /* cfg.peer_host points here */
  ibpt_frame_reader_t *reader;
  ibpt_tls_t *tls;
  ibpt_diag_t reader_diag; /* a reader error inside the TLS callback */
  int reading;  /* uv_read_start done and not stopped */
  int stopped;  /* no more reads, callbacks or sends */
  int closing;  /* uv_close called */
  int connecting;
  char rbuf[CONN_READ_BUFFER];
};

typedef struct {
  uv_write_t req;
  ibpt_conn_t *c;
  char *owned;                 /* freed after the write */
  void (*release)(void *arg);  /* or this, for bytes the caller keeps */
  void *arg;
} conn_write_t;

static void conn_closed(uv_handle_t *h) {
  ibpt_conn_t *c = h->data;
  c->cfg.cb.on_close(c, c->cfg.user);
  ibpt_frame_reader_free(c->reader);
  ibpt_tls_free(c->tls);
  free(c);
}

static void read_stop(ibpt_conn_t *c) {
  if (c->reading) uv_read_stop((uv_stream_t *)&c->tcp);
  c->reading = 0;
}

void ibpt_conn_stop(ibpt_conn_t *c) {
  read_stop(c);
  c->stopped = 1;
}

void ibpt_conn_close(ibpt_conn_t *c) {
  ibpt_conn_stop(c);
  if (c->closing) return;
  c->closing = 1;
  uv_close((uv_handle_t *)&c->tcp, conn_closed);
}

static void on_write(uv_write_t *req, int status) {
  conn_write_t *wr = (conn_write_t *)req;
  ibpt_conn_t *c = wr->c; /* valid: libuv calls back every write before the close callback */
  if (wr->release)
    wr->release(wr->arg);
  else
    free(wr->owned);
  free(wr);
  if (c->cfg.cb.on_written) c->cfg.cb.on_written(c, c->cfg.user, status);
}

size_t ibpt_conn_write_queue(const ibpt_conn_t *c) {
  return uv_stream_get_write_queue_size((const uv_stream_t *)&c->tcp);
}

/* Puts bytes on the socket: `owned` (freed after) or `data` released by
 * `release(arg)`. The cap is checked against what already waits. */
static int raw_write(ibpt_conn_t *c, char *owned, const void *data, size_t len, void (*release)(void *),
                     void *arg) {
  int err = 0;
  if (c->stopped || c->closing)
    err = IBPT_EIO;
  else if (c->cfg.max_write_queue && ibpt_conn_write_queue(c) > c->cfg.max_write_queue) {
    ibpt_conn_stop(c); /* stalled: the owner closes it */
    err = IBPT_ETOOBIG;
  }
  conn_write_t *wr = err ? NULL : calloc(1, sizeof(*wr));
  if (!err && !wr) err = IBPT_ENOMEM;
  if (err) {
    if (release)
      release(arg);
    else
      free(owned);
    return err;
  }
  wr->c = c;
  wr->owned = owned;
  wr->release = release;
  wr->arg = arg;
  uv_buf_t b = uv_buf_init(owned ? owned : (char *)data, (unsigned)len);
  if (uv_write(&wr->req, (uv_stream_t *)&c->tcp, &b, 1, on_write) != 0) {
    if (release)
      release(arg);
    else
      free(owned);
    free(wr);
    return IBPT_EIO;
  }
  return 0;
}

/* Puts the TLS session's ciphertext on the wire. */
static int tls_flush(ibpt_conn_t *c) {
  ibpt_buf_t out;
  if (ibpt_tls_take_output(c->tls, &out) != 0) return IBPT_ENOMEM;
  if (!out.len) {
    free(out.base);
    return 0;
  }
  return raw_write(c, out.base, NULL, out.len, NULL, NULL);
}

static int send_bytes(ibpt_conn_t *c, char *owned, const void *data, size_t len, void (*release)(void *),
                      void *arg) {
  if (!c->tls || c->stopped || c->closing) return raw_write(c, owned, data, len, release, arg);
  ibpt_diag_t diag;
  int err = ibpt_tls_write(c->tls, owned ? owned : data, len, &diag);
  if (release)
    release(arg);
  else
    free(owned);
  return err ? err : tls_flush(c);
}

int ibpt_conn_send(ibpt_conn_t *c, ibpt_buf_t frame) {
  return send_bytes(c, frame.base, NULL, frame.len, NULL, NULL);
}

int ibpt_conn_send_ref(ibpt_conn_t *c, const void *data, size_t len, void (*release)(void *arg), void *arg) {
  return send_bytes(c, NULL, data, len, release, arg);
}

void ibpt_conn_set_limits(ibpt_conn_t *c, const ibpt_wire_limits_t *lim) {
  ibpt_frame_reader_set_limits(c->reader, lim);
}

void ibpt_conn_peer(const ibpt_conn_t *c, char *buf, size_t cap) {
  struct sockaddr_storage sa;
  int len = sizeof(sa);
  char ip[64] = "?";
  int port = 0;
  if (uv_tcp_getpeername(&c->tcp, (struct sockaddr *)&sa, &len) == 0) {
    if (sa.ss_family == AF_INET) {
      uv_ip4_name((struct sockaddr_in *)&sa, ip, sizeof(ip));
      port = ntohs(((struct sockaddr_in *)&sa)->sin_port);
    } else if (sa.ss_family == AF_INET6) {
      uv_ip6_name((struct sockaddr_in6 *)&sa, ip, sizeof(ip));
      port = ntohs(((struct sockaddr_in6 *)&sa)->sin6_port);
    }
  }
  if (port)
    snprintf(buf, cap, "%s:%d", ip, port);
  else
    snprintf(buf, cap, "?");
}

/* The reader's callback: frames go to the user until the connection is
 * stopped (a close inside on_frame stops the frames after it). */
static int conn_frame(void *user, const ibpt_frame_t *f) {
  ibpt_conn_t *c = user;
  if (c->stopped) return 1;
  int rc = c->cfg.cb.on_frame(c, c->cfg.user, f);
  if (rc) read_stop(c); /* the user refused the stream: no more frames */
  return rc;
}

/* The reader's head callback: as conn_frame (a negative answer stops
 * reading). */
static int conn_head(void *user, const ibpt_frame_t *f) {
  ibpt_conn_t *c = user;
  if (c->stopped) return IBPT_EIO;
  int rc = c->cfg.cb.on_head(c, c->cfg.user, f);
  if (rc < 0) read_stop(c);
  return rc;
}

/* Plaintext out of the TLS session goes to the frame reader. */
static int conn_plain(void *user, const char *data, size_t len) {
  ibpt_conn_t *c = user;
  if (c->stopped || !c->reading) return 1;
  return ibpt_frame_reader_feed(c->reader, data, len, &c->reader_diag);
}

static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf) {
  ibpt_conn_t *c = h->data;
  (void)suggested;
  *buf = uv_buf_init(c->rbuf, sizeof(c->rbuf));
}

static void fail(ibpt_conn_t *c, int err, int gone, const char *why) {
  read_stop(c);
  if (!c->stopped) c->cfg.cb.on_error(c, c->cfg.user, err, gone, why);
}

static void on_read(uv_stream_t *s, ssize_t nread, const uv_buf_t *buf) {
  ibpt_conn_t *c = s->data;
  (void)buf;
  if (c->stopped || !c->reading || nread == 0) return;
  if (nread < 0) {
    fail(c, IBPT_EIO, 1, nread == UV_EOF ? "connection closed" : uv_strerror((int)nread));
    return;
  }
  if (c->cfg.cb.on_bytes) c->cfg.cb.on_bytes(c, c->cfg.user, (size_t)nread);
  if (c->stopped || !c->reading) return;
  ibpt_diag_t diag = {{0}};
  int err;
  if (c->tls) {
    c->reader_diag.msg[0] = '\0';
    err = ibpt_tls_feed(c->tls, c->rbuf, (size_t)nread, conn_plain, c, &diag);
    if (!c->stopped) tls_flush(c); /* handshake records, alerts */
    if (err && c->reader_diag.msg[0]) diag = c->reader_diag;
  } else {
    err = ibpt_frame_reader_feed(c->reader, c->rbuf, (size_t)nread, &diag);
  }
  /* Positive: on_frame stopped the stream itself and has dealt with it. */
  if (err < 0 && c->reading) fail(c, err, 0, diag.msg[0] ? diag.msg : ibpt_strerror(err));
}

static ibpt_conn_t *conn_new(uv_loop_t *loop, const ibpt_conn_config_t *cfg) {
  if (!cfg->cb.on_frame || !cfg->cb.on_error || !cfg->cb.on_close) return NULL;
  ibpt_conn_t *c = calloc(1, sizeof(*c));
  if (!c) return NULL;
  c->cfg = *cfg;
  if (cfg->peer_host) snprintf(c->peer_host, sizeof(c->peer_host), "%s", cfg->peer_host);
  c->cfg.peer_host = cfg->peer_host ? c->peer_host : NULL;
  c->cfg.limits = NULL;
  c->reader = ibpt_frame_reader_new(cfg->limits, conn_frame, c);
  if (c->reader && cfg->cb.on_head) ibpt_frame_reader_set_head_cb(c->reader, conn_head);
  if (!c->reader || uv_tcp_init(loop, &c->tcp) != 0) {
    ibpt_frame_reader_free(c->reader);
    free(c);
    return NULL;
  }
  c->tcp.data = c;
  return c;
}

/* Reading, TLS and socket options once the stream is connected. */
static int conn_start(ibpt_conn_t *c) {
  if (c->cfg.tls_ctx) {
    c->tls = ibpt_tls_new(c->cfg.tls_ctx, c->cfg.tls_server, c->cfg.peer_host);
    if (!c->tls) return IBPT_ENOMEM;
  }
  uv_tcp_nodelay(&c->tcp, 1);
  if (c->cfg.send_buffer > 0) {
    int sz = c->cfg.send_buffer;
    uv_send_buffer_size((uv_handle_t *)&c->tcp, &sz);
  }
  if (uv_read_start((uv_stream_t *)&c->tcp, on_alloc, on_read) != 0) return IBPT_EIO;
  c->reading = 1;
  if (c->tls && !c->cfg.tls_server) return tls_flush(c); /* the ClientHello */
  return 0;
}

/* A connection that never reached its user: closed without on_close. */
static void conn_discarded(uv_handle_t *h) {
  ibpt_conn_t *c = h->data;
  ibpt_frame_reader_free(c->reader);
  ibpt_tls_free(c->tls);
  free(c);
}

static void free_handle(uv_handle_t *h) { free(h); }

int ibpt_conn_accept(uv_stream_t *server, const ibpt_conn_config_t *cfg, ibpt_conn_t **out) {
  *out = NULL;
  ibpt_conn_t *c = conn_new(server->loop, cfg);
  if (!c) {
    /* Take the pending connection off the backlog all the same. */
    uv_tcp_t *t = malloc(sizeof(*t));
    if (t && uv_tcp_init(server->loop, t) == 0) {
      uv_accept(server, (uv_stream_t *)t);
      uv_close((uv_handle_t *)t, free_handle);
    } else {
      free(t);
    }
    return IBPT_ENOMEM;
  }
  int err = uv_accept(server, (uv_stream_t *)&c->tcp) != 0 ? IBPT_EIO : conn_start(c);
  if (err) {
    c->stopped = c->closing = 1;
    read_stop(c);
    uv_close((uv_handle_t *)&c->tcp, conn_discarded);
    return err;
  }
  *out = c;
  return 0;
}

static void on_connect(uv_connect_t *req, int status) {
  ibpt_conn_t *c = req->data;
  c->connecting = 0;
  if (c->closing) return; /* closed while connecting: on_close follows */
  if (status == 0 && conn_start(c) != 0) status = UV_ENOMEM;
  if (status != 0) {
    c->cfg.cb.on_connect(c, c->cfg.user, status);
    ibpt_conn_close(c);
    return;
  }
  c->cfg.cb.on_connect(c, c->cfg.user, 0);
}

int ibpt_conn_connect(uv_loop_t *loop, const struct sockaddr *addr, const ibpt_conn_config_t *cfg,
                      ibpt_conn_t **out) {
  *out = NULL;
  if (!cfg->cb.on_connect) return IBPT_EINVAL;
  ibpt_conn_t *c = conn_new(loop, cfg);
  if (!c) return IBPT_ENOMEM;
  c->connect_req.data = c;
  c->connecting = 1;
  if (uv_tcp_connect(&c->connect_req, &c->tcp, addr, on_connect) != 0) {
    c->stopped = c->closing = 1;
    uv_close((uv_handle_t *)&c->tcp, conn_discarded);
    return IBPT_EIO;
  }
  *out = c;
  return 0;
}
