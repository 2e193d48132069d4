/*
 * The framed libuv connection (protocol/conn.c) and the listen helper
 * (protocol/listen.c) on loopback, in one process and one loop, with no
 * dependence on timing: every wait is for a condition (bytes counted by
 * on_bytes, frames, callbacks), under a guard timer that only catches a
 * hang.
 *
 * - split: two frames written by a raw socket split at every byte boundary
 *   (each first part waited for before the rest is written), then one byte
 *   per read; pre-authentication caps raised from on_frame; a frame over
 *   the tight cap and a bad magic refused through on_error.
 * - exchange (TLS off and on): frames both ways, one of 3 MiB, echoed with
 *   ibpt_conn_send_ref (every release exactly once); the peer's close seen
 *   as `gone`; on_close once per side. With TLS, a client that trusts
 *   another certificate is refused.
 * - cap (TLS off and on): a peer that stops reading; sends go on until the
 *   cap trips with IBPT_ETOOBIG, no callback runs inside a send, later
 *   sends are refused, and every queued byte is released at the close.
 * - close inside callbacks: in on_frame (the frames after it in the same
 *   read are not delivered), in on_written with writes still queued (they
 *   come back cancelled), in on_connect, and while connecting.
 */
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <stdint.h>
#include <sys/socket.h>
#include <unistd.h>
#include <uv.h>

#include "ibpt/protocol.h"
#include "test_util.h"

static uv_loop_t *g_loop;
static uv_timer_t g_guard;
static char g_dir[256];
static char g_cert[300], g_key[300], g_other[300];

static void guard_fired(uv_timer_t *t) {
  (void)t;
  fprintf(stderr, "test_conn: a wait did not end in 300 s (a hang)\n");
  abort();
}

/* Runs the loop until `cond` holds; the guard only catches a hang. */
#define WAIT(cond)                                         \
  do {                                                     \
    uv_timer_start(&g_guard, guard_fired, 300000, 0);      \
    while (!(cond)) uv_run(g_loop, UV_RUN_ONCE);           \
    uv_timer_stop(&g_guard);                               \
  } while (0)

/* One end of a connection and what its callbacks saw. */
typedef struct side {
  ibpt_conn_t *c;
  int in_send; /* inside an ibpt_conn_* call: no callback may run */
  int frames, errors, closes, connects, connect_status, gone, err;
  char why[512];
  uint64_t bytes;
  size_t total_payload;
  uint16_t types[16];
  char last[4096]; /* the last frame's JSON header */
  int writes, cancelled;
  int echo;              /* send every frame back (send_ref) */
  int close_on_frame;    /* close inside on_frame at this frame (1-based) */
  int close_on_written;  /* close inside the first on_written */
  int close_on_connect;
  int raise_limits;      /* lift the caps in on_frame */
  int close_on_error;
} side_t;

static int g_releases, g_refs;

static void release(void *arg) {
  ASSERT(arg != NULL);
  g_releases++;
  free(arg);
}

static int cb_frame(ibpt_conn_t *c, void *user, const ibpt_frame_t *f) {
  side_t *s = user;
  ASSERT(!s->in_send);
  ASSERT(c == s->c);
  if (s->frames < 16) s->types[s->frames] = f->type;
  s->frames++;
  s->total_payload += (size_t)f->payload_len;
  size_t n = f->header_len < sizeof(s->last) - 1 ? f->header_len : sizeof(s->last) - 1;
  memcpy(s->last, f->header, n);
  s->last[n] = '\0';
  for (uint64_t i = 0; i < f->payload_len; i++) ASSERT_EQ_INT((unsigned char)f->payload[i], (unsigned char)(i * 7 + 3));
  if (s->raise_limits) {
    ibpt_wire_limits_t lim;
    ibpt_wire_limits_default(&lim);
    ibpt_conn_set_limits(c, &lim);
  }
  if (s->echo) {
    size_t len = IBPT_WIRE_FRAME_HEADER + f->header_len + (size_t)f->payload_len;
    char *copy = malloc(len);
    ASSERT(copy != NULL);
    memcpy(copy, f->header - IBPT_WIRE_FRAME_HEADER, len);
    g_refs++;
    ASSERT_EQ_INT(ibpt_conn_send_ref(c, copy, len, release, copy), 0);
  }
  if (s->close_on_frame && s->frames == s->close_on_frame) {
    ibpt_conn_close(c);
    return 1;
  }
  return 0;
}

static void cb_error(ibpt_conn_t *c, void *user, int err, int gone, const char *why) {
  side_t *s = user;
  ASSERT(!s->in_send);
  ASSERT(err < 0);
  s->errors++;
  s->gone = gone;
  s->err = err;
  snprintf(s->why, sizeof(s->why), "%s", why);
  if (s->close_on_error) ibpt_conn_close(c);
}

static void cb_close(ibpt_conn_t *c, void *user) {
  side_t *s = user;
  ASSERT(!s->in_send);
  ASSERT(c == s->c);
  s->closes++;
  s->c = NULL;
}

static void cb_bytes(ibpt_conn_t *c, void *user, size_t n) {
  side_t *s = user;
  (void)c;
  ASSERT(!s->in_send);
  s->bytes += n;
}

static void cb_connect(ibpt_conn_t *c, void *user, int status) {
  side_t *s = user;
  ASSERT(!s->in_send);
  s->connects++;
  s->connect_status = status;
  if (s->close_on_connect) ibpt_conn_close(c);
}

static void cb_written(ibpt_conn_t *c, void *user, int status) {
  side_t *s = user;
  ASSERT(!s->in_send);
  s->writes++;
  if (status == UV_ECANCELED) s->cancelled++;
  if (s->close_on_written && s->writes == 1) ibpt_conn_close(c);
}

static ibpt_conn_config_t config(side_t *s, void *tls_ctx, int server) {
  ibpt_conn_config_t cfg = {
      .cb = {.on_frame = cb_frame, .on_error = cb_error, .on_close = cb_close, .on_bytes = cb_bytes,
             .on_connect = cb_connect, .on_written = cb_written},
      .user = s,
      .tls_ctx = tls_ctx,
      .tls_server = server,
      .peer_host = server ? NULL : "127.0.0.1",
  };
  return cfg;
}

/* The listener: each connection accepted goes to g_accept_side with
 * g_accept_cfg. */
static uv_tcp_t g_listener;
static char g_addr[64];
static int g_port;
static side_t *g_accept_side;
static ibpt_conn_config_t g_accept_cfg;

static void on_connection(uv_stream_t *server, int status) {
  ASSERT_EQ_INT(status, 0);
  ASSERT(g_accept_side != NULL && g_accept_side->c == NULL);
  g_accept_cfg.user = g_accept_side;
  ASSERT_EQ_INT(ibpt_conn_accept(server, &g_accept_cfg, &g_accept_side->c), 0);
  g_accept_side = NULL;
}

static void expect_accept(side_t *s, ibpt_conn_config_t cfg) {
  g_accept_side = s;
  g_accept_cfg = cfg;
}

static ibpt_buf_t frame_make(uint16_t type, const char *json, size_t payload) {
  char *p = calloc(payload ? payload : 1, 1);
  ASSERT(p != NULL);
  for (size_t i = 0; i < payload; i++) p[i] = (char)(unsigned char)(i * 7 + 3);
  ibpt_buf_t out;
  ASSERT_EQ_INT(ibpt_frame_encode(type, json, strlen(json), p, payload, &out), 0);
  free(p);
  return out;
}

static int raw_connect(void) {
  int fd = socket(AF_INET, SOCK_STREAM, 0);
  ASSERT(fd >= 0);
  int one = 1;
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
  struct sockaddr_in sa;
  memset(&sa, 0, sizeof(sa));
  sa.sin_family = AF_INET;
  sa.sin_port = htons((uint16_t)g_port);
  sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ_INT(connect(fd, (struct sockaddr *)&sa, sizeof(sa)), 0);
  return fd;
}

static void write_all(int fd, const char *p, size_t n) {
  while (n) {
    ssize_t k = write(fd, p, n);
    ASSERT(k > 0);
    p += k;
    n -= (size_t)k;
  }
}

static void test_split(void) {
  side_t s;
  memset(&s, 0, sizeof(s));
  ibpt_conn_config_t cfg = config(&s, NULL, 1);
  /* Tight caps first (as before HELLO): a 64-byte JSON header at most. */
  ibpt_wire_limits_t tight;
  ibpt_wire_limits_default(&tight);
  tight.max_header = 64;
  cfg.limits = &tight;
  s.raise_limits = 1;
  expect_accept(&s, cfg);
  int fd = raw_connect();
  WAIT(s.c != NULL);

  char big_json[200];
  snprintf(big_json, sizeof(big_json), "{\"pad\":\"%0150d\"}", 7); /* over the tight cap */
  ibpt_buf_t a = frame_make(IBPT_MSG_HELLO, "{\"n\":1}", 0);
  ibpt_buf_t b = frame_make(IBPT_MSG_SCENE, big_json, 300);
  size_t len = a.len + b.len;
  char *stream = malloc(len);
  ASSERT(stream != NULL);
  memcpy(stream, a.base, a.len);
  memcpy(stream + a.len, b.base, b.len);
  /* Every split point: the first part is received (on_bytes) before the
   * rest is written, so the reader sees exactly that boundary. */
  uint64_t bytes = 0;
  int frames = 0;
  for (size_t k = 1; k < len; k++) {
    write_all(fd, stream, k);
    WAIT(s.bytes >= bytes + k);
    ASSERT_EQ_INT(s.bytes, bytes + k);
    write_all(fd, stream + k, len - k);
    WAIT(s.frames == frames + 2);
    bytes += len;
    frames += 2;
    ASSERT_EQ_INT(s.types[(frames - 2) % 16], IBPT_MSG_HELLO);
    ASSERT_EQ_INT(s.types[(frames - 1) % 16], IBPT_MSG_SCENE);
    ASSERT_STR_EQ(s.last, big_json);
  }
  /* One byte per read. */
  for (size_t k = 0; k < len; k++) {
    write_all(fd, stream + k, 1);
    WAIT(s.bytes == bytes + k + 1);
    ASSERT_EQ_INT(s.frames, frames + (k >= a.len - 1) + (k == len - 1));
  }
  frames += 2;
  ASSERT_EQ_INT(s.total_payload, (size_t)(len - 1 + 1) * 300);
  ASSERT_EQ_INT(s.errors, 0);
  /* A bad magic: refused through on_error (not gone), then closed. */
  char bad[IBPT_WIRE_FRAME_HEADER];
  memcpy(bad, a.base, sizeof(bad));
  bad[0] ^= 0x55;
  write_all(fd, bad, sizeof(bad));
  WAIT(s.errors == 1);
  ASSERT_EQ_INT(s.gone, 0);
  ASSERT_EQ_INT(s.err, IBPT_EPARSE);
  ASSERT_STR_CONTAINS(s.why, "magic");
  ASSERT_EQ_INT(s.frames, frames);
  ibpt_conn_close(s.c);
  WAIT(s.closes == 1);
  close(fd);

  /* The tight cap holds on a new connection: its first frame is too big. */
  memset(&s, 0, sizeof(s));
  expect_accept(&s, cfg);
  fd = raw_connect();
  WAIT(s.c != NULL);
  write_all(fd, b.base, b.len);
  WAIT(s.errors == 1);
  ASSERT_EQ_INT(s.err, IBPT_ETOOBIG);
  ASSERT_EQ_INT(s.frames, 0);
  /* The peer's close after its own: `gone`. */
  memset(s.why, 0, sizeof(s.why));
  ibpt_conn_close(s.c);
  WAIT(s.closes == 1);
  close(fd);
  free(stream);
  free(a.base);
  free(b.base);
  printf("split: 2 frames at each of %zu split points and one byte per read; caps raised in on_frame; "
         "bad magic and an over-cap header refused\n",
         len - 1);
}

static void connect_side(side_t *s, ibpt_conn_config_t cfg) {
  struct sockaddr_in sa;
  ASSERT_EQ_INT(uv_ip4_addr("127.0.0.1", g_port, &sa), 0);
  ASSERT_EQ_INT(ibpt_conn_connect(g_loop, (struct sockaddr *)&sa, &cfg, &s->c), 0);
}

static int send_frame(side_t *s, ibpt_buf_t f) {
  s->in_send = 1;
  int err = ibpt_conn_send(s->c, f);
  s->in_send = 0;
  return err;
}

/* A server side that closes on its errors and a client connecting to it. */
static void pair_start(side_t *srv, side_t *cli, void *srv_ctx, void *cli_ctx) {
  memset(srv, 0, sizeof(*srv));
  memset(cli, 0, sizeof(*cli));
  srv->close_on_error = 1;
  cli->close_on_error = 1;
  expect_accept(srv, config(srv, srv_ctx, 1));
  connect_side(cli, config(cli, cli_ctx, 0));
  WAIT(cli->connects == 1);
}

static void test_exchange(void *srv_ctx, void *cli_ctx) {
  side_t srv, cli;
  pair_start(&srv, &cli, srv_ctx, cli_ctx);
  srv.echo = 1;
  cli.close_on_error = 0;
  g_releases = g_refs = 0;
  ASSERT_EQ_INT(cli.connect_status, 0);
  ASSERT_EQ_INT(send_frame(&cli, frame_make(IBPT_MSG_HEARTBEAT, "{\"time_ms\":1}", 0)), 0);
  /* TLS holds at most 1 MiB before its handshake ends: the first frame
   * arriving means it has. */
  WAIT(srv.frames == 1);
  ASSERT_EQ_INT(send_frame(&cli, frame_make(IBPT_MSG_RESULT, "{\"big\":1}", 3u << 20)), 0);
  ASSERT_EQ_INT(send_frame(&cli, frame_make(IBPT_MSG_SCENE, "{\"reason\":\"x\"}", 5)), 0);
  WAIT(cli.frames == 3);
  ASSERT_EQ_INT(srv.frames, 3);
  ASSERT_EQ_INT(cli.types[0], IBPT_MSG_HEARTBEAT);
  ASSERT_EQ_INT(cli.types[1], IBPT_MSG_RESULT);
  ASSERT_EQ_INT(cli.types[2], IBPT_MSG_SCENE);
  ASSERT_EQ_INT(cli.total_payload, (3u << 20) + 5);
  ASSERT_STR_EQ(cli.last, "{\"reason\":\"x\"}");
  /* The client closes: the server sees the stream gone and closes. */
  ibpt_conn_close(cli.c);
  WAIT(cli.closes == 1 && srv.closes == 1);
  ASSERT_EQ_INT(srv.errors, 1);
  ASSERT_EQ_INT(srv.gone, 1);
  ASSERT_EQ_INT(cli.errors, 0);
  ASSERT_EQ_INT(g_releases, g_refs);
  ASSERT_EQ_INT(g_refs, 3);
  printf("exchange%s: 3 frames (one of 3 MiB) each way, releases %d of %d, the peer's close seen as gone\n",
         srv_ctx ? " (TLS)" : "", g_releases, g_refs);
}

static void test_tls_refused(void *srv_ctx, void *wrong_ctx) {
  side_t srv, cli;
  pair_start(&srv, &cli, srv_ctx, wrong_ctx);
  ASSERT_EQ_INT(send_frame(&cli, frame_make(IBPT_MSG_HEARTBEAT, "{\"time_ms\":1}", 0)), 0);
  WAIT(cli.closes == 1 && srv.closes == 1);
  ASSERT_EQ_INT(cli.errors, 1);
  ASSERT_EQ_INT(cli.gone, 0);
  ASSERT_STR_CONTAINS(cli.why, "verify");
  ASSERT_EQ_INT(srv.frames, 0);
  printf("tls: a client that trusts another certificate is refused (%s)\n", cli.why);
}

/* A connected pair that has exchanged one frame (TLS handshake done),
 * then the client stops reading. */
static void stalled_pair(side_t *srv, side_t *cli, void *srv_ctx, void *cli_ctx, uint64_t cap) {
  memset(srv, 0, sizeof(*srv));
  memset(cli, 0, sizeof(*cli));
  ibpt_conn_config_t scfg = config(srv, srv_ctx, 1);
  scfg.max_write_queue = cap;
  scfg.send_buffer = 4096;
  expect_accept(srv, scfg);
  connect_side(cli, config(cli, cli_ctx, 0));
  WAIT(cli->connects == 1 && srv->c != NULL);
  ASSERT_EQ_INT(send_frame(cli, frame_make(IBPT_MSG_HEARTBEAT, "{\"time_ms\":1}", 0)), 0);
  WAIT(srv->frames == 1);
  ASSERT_EQ_INT(send_frame(srv, frame_make(IBPT_MSG_HEARTBEAT, "{\"time_ms\":2}", 0)), 0);
  WAIT(cli->frames == 1);
  ibpt_conn_stop(cli->c);
}

static void test_cap(void *srv_ctx, void *cli_ctx) {
  side_t srv, cli;
  const uint64_t cap = 256 * 1024;
  stalled_pair(&srv, &cli, srv_ctx, cli_ctx, cap);
  g_releases = g_refs = 0;
  /* 64 KiB frames until the cap trips; the client's socket buffers are
   * finite, so it trips after at most their size plus the cap. */
  const size_t chunk = 64 * 1024;
  int err = 0;
  size_t sent = 0;
  for (int i = 0; i < 1024 && !err; i++) { /* 64 MiB at most */
    ibpt_buf_t f = frame_make(IBPT_MSG_SCENE, "{\"s\":1}", chunk - 32);
    char *copy = malloc(f.len);
    ASSERT(copy != NULL);
    memcpy(copy, f.base, f.len);
    size_t n = f.len;
    free(f.base);
    g_refs++;
    srv.in_send = 1;
    err = ibpt_conn_send_ref(srv.c, copy, n, release, copy);
    srv.in_send = 0;
    if (!err) sent += n;
  }
  ASSERT_EQ_INT(err, IBPT_ETOOBIG);
  ASSERT(ibpt_conn_write_queue(srv.c) > cap);
  /* Refused from now on (the frame is still released). */
  ASSERT_EQ_INT(send_frame(&srv, frame_make(IBPT_MSG_HEARTBEAT, "{}", 0)), IBPT_EIO);
  ASSERT_EQ_INT(srv.errors, 0);
  ASSERT_EQ_INT(srv.closes, 0);
  size_t queued = ibpt_conn_write_queue(srv.c);
  ibpt_conn_close(srv.c);
  WAIT(srv.closes == 1);
  ibpt_conn_close(cli.c);
  WAIT(cli.closes == 1);
  ASSERT_EQ_INT(g_releases, g_refs);
  ASSERT(srv.cancelled > 0);
  printf("cap%s: tripped after %zu bytes with %zu queued (cap %llu), %d writes cancelled at the close, "
         "%d of %d released\n",
         srv_ctx ? " (TLS)" : "", sent, queued, (unsigned long long)cap, srv.cancelled, g_releases, g_refs);
}

static void test_close_in_written(void *srv_ctx, void *cli_ctx) {
  side_t srv, cli;
  stalled_pair(&srv, &cli, srv_ctx, cli_ctx, 0);
  WAIT(srv.writes >= 1); /* the first reply is written */
  srv.writes = 0;
  srv.close_on_written = 1;
  /* Queue writes behind a peer that reads nothing: the first is written
   * at once, the rest wait in the queue. */
  int sends = 0;
  while (ibpt_conn_write_queue(srv.c) == 0 || sends < 4) {
    ASSERT_EQ_INT(send_frame(&srv, frame_make(IBPT_MSG_SCENE, "{\"s\":1}", 32 * 1024)), 0);
    sends++;
    ASSERT(sends < 100000);
  }
  WAIT(srv.closes == 1);
  ASSERT(srv.cancelled > 0);
  ASSERT(srv.writes <= sends);
  int writes = srv.writes;
  ibpt_conn_close(cli.c);
  WAIT(cli.closes == 1);
  printf("close in on_written%s: %d sends, %d write callbacks (%d cancelled), one close\n", srv_ctx ? " (TLS)" : "",
         sends, writes, srv.cancelled);
}

static void test_close_in_callbacks(void) {
  /* In on_frame: three frames in one write, the first closes. */
  side_t srv, cli;
  memset(&srv, 0, sizeof(srv));
  memset(&cli, 0, sizeof(cli));
  srv.close_on_frame = 1;
  expect_accept(&srv, config(&srv, NULL, 1));
  connect_side(&cli, config(&cli, NULL, 0));
  WAIT(cli.connects == 1);
  ibpt_buf_t f[3];
  size_t total = 0;
  for (int i = 0; i < 3; i++) {
    f[i] = frame_make(IBPT_MSG_BYE, "{\"reason\":\"bye\"}", 0);
    total += f[i].len;
  }
  char *all = malloc(total);
  ASSERT(all != NULL);
  for (int i = 0, at = 0; i < 3; at += (int)f[i].len, i++) {
    memcpy(all + at, f[i].base, f[i].len);
    free(f[i].base);
  }
  ASSERT_EQ_INT(send_frame(&cli, (ibpt_buf_t){all, total}), 0);
  WAIT(srv.closes == 1);
  ASSERT_EQ_INT(srv.frames, 1);
  ASSERT_EQ_INT(srv.errors, 0);
  WAIT(cli.errors == 1); /* the server's close reaches the client */
  ASSERT_EQ_INT(cli.gone, 1);
  ibpt_conn_close(cli.c);
  WAIT(cli.closes == 1);

  /* In on_connect. */
  memset(&srv, 0, sizeof(srv));
  memset(&cli, 0, sizeof(cli));
  srv.close_on_error = 1;
  cli.close_on_connect = 1;
  expect_accept(&srv, config(&srv, NULL, 1));
  connect_side(&cli, config(&cli, NULL, 0));
  WAIT(cli.closes == 1 && srv.closes == 1);
  ASSERT_EQ_INT(cli.connects, 1);
  ASSERT_EQ_INT(cli.frames + cli.errors, 0);

  /* While connecting: no on_connect, one on_close. The server side may
   * or may not have accepted by then; drain it either way. */
  memset(&srv, 0, sizeof(srv));
  memset(&cli, 0, sizeof(cli));
  srv.close_on_error = 1;
  expect_accept(&srv, config(&srv, NULL, 1));
  connect_side(&cli, config(&cli, NULL, 0));
  ibpt_conn_close(cli.c);
  WAIT(cli.closes == 1);
  ASSERT_EQ_INT(cli.connects, 0);
  if (srv.c) WAIT(srv.closes == 1);
  g_accept_side = NULL;
  /* A connect that fails: a port nobody listens on (the listener's own
   * port after it closed would race; port 1 on loopback is refused). */
  memset(&cli, 0, sizeof(cli));
  struct sockaddr_in sa;
  ASSERT_EQ_INT(uv_ip4_addr("127.0.0.1", 1, &sa), 0);
  ASSERT_EQ_INT(ibpt_conn_connect(g_loop, (struct sockaddr *)&sa, &(ibpt_conn_config_t){.cb = config(&cli, NULL, 0).cb, .user = &cli}, &cli.c), 0);
  WAIT(cli.closes == 1);
  ASSERT_EQ_INT(cli.connects, 1);
  ASSERT(cli.connect_status != 0);
  printf("close inside on_frame (1 of 3 frames delivered), on_connect, while connecting; a refused connect closes\n");
}

int main(void) {
  g_loop = uv_default_loop();
  uv_timer_init(g_loop, &g_guard);
  ibpt_diag_t diag = {{0}};
  /* The listen helper: port 0 gets a real port, reported back. */
  ASSERT_EQ_INT(ibpt_listen(g_loop, &g_listener, "127.0.0.1", 0, 16, on_connection, g_addr, sizeof(g_addr), "test",
                            &diag),
                0);
  ASSERT(strncmp(g_addr, "127.0.0.1:", 10) == 0);
  g_port = atoi(g_addr + 10);
  ASSERT(g_port > 0 && g_port < 65536);
  uv_tcp_t bad;
  ASSERT_EQ_INT(ibpt_listen(g_loop, &bad, "not-an-address", 0, 16, on_connection, g_addr + 0, 8, "--x", &diag),
                IBPT_EINVAL);
  ASSERT_STR_CONTAINS(diag.msg, "--x: bad address");
  uv_close((uv_handle_t *)&bad, NULL);
  uv_tcp_t busy;
  char busy_addr[64];
  ASSERT_EQ_INT(ibpt_listen(g_loop, &busy, "127.0.0.1", g_port, 16, on_connection, busy_addr, sizeof(busy_addr),
                            "--y", &diag),
                IBPT_EIO);
  ASSERT_STR_CONTAINS(diag.msg, "--y: cannot listen");
  uv_close((uv_handle_t *)&busy, NULL);
  printf("listen: %s; a bad address and a taken port refused\n", g_addr);

  test_split();
  test_exchange(NULL, NULL);
  test_cap(NULL, NULL);
  test_close_in_written(NULL, NULL);
  test_close_in_callbacks();

  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-conn-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  test_make_cert(g_dir, "good");
  test_make_cert(g_dir, "other");
  snprintf(g_cert, sizeof(g_cert), "%s/good.crt", g_dir);
  snprintf(g_key, sizeof(g_key), "%s/good.key", g_dir);
  snprintf(g_other, sizeof(g_other), "%s/other.crt", g_dir);
  void *srv_ctx = ibpt_tls_server_context(g_cert, g_key, &diag);
  void *cli_ctx = ibpt_tls_client_context(g_cert, &diag);
  void *wrong_ctx = ibpt_tls_client_context(g_other, &diag);
  ASSERT(srv_ctx && cli_ctx && wrong_ctx);
  test_exchange(srv_ctx, cli_ctx);
  test_tls_refused(srv_ctx, wrong_ctx);
  test_cap(srv_ctx, cli_ctx);
  test_close_in_written(srv_ctx, cli_ctx);
  ibpt_tls_context_free(srv_ctx);
  ibpt_tls_context_free(cli_ctx);
  ibpt_tls_context_free(wrong_ctx);
  char cmd[400];
  snprintf(cmd, sizeof(cmd), "rm -rf '%s'", g_dir);
  ASSERT_EQ_INT(system(cmd), 0);

  uv_close((uv_handle_t *)&g_listener, NULL);
  uv_close((uv_handle_t *)&g_guard, NULL);
  uv_run(g_loop, UV_RUN_DEFAULT);
  ASSERT_EQ_INT(uv_loop_close(g_loop), 0);
  printf("test_conn: ok\n");
  return 0;
}
