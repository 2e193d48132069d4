/*
 * Idle HTTP connections against the connection cap (issue 9, item 8
 * leftover), on a real daemon with --max-connections 64:
 *  - a flood of idle and half-sent connections from eight addresses
 *    (127.0.0.2..9, all loopback on Linux), as many as the cap, cannot
 *    turn a real client away: each new connection at the cap evicts an
 *    idle one (of the address holding the most), so real requests from
 *    127.0.0.1 are all answered; a request being answered (an event
 *    stream) is never evicted;
 *  - idle connections are closed by their timeouts (a half-sent request
 *    by the header timeout, a keep-alive one by the idle timeout) while
 *    the event stream stays;
 *  - an upload whose body is still arriving (no request being answered
 *    yet) is spared while others make room, even as the first choice
 *    (the oldest connection of the address holding the most).
 */
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <sys/socket.h>

#include "farm_util.h"
#include "test_util.h"

#define CAP 64
#define ADDRS 8
#define REAL 8

static char g_dir[256], g_daemon_bin[512], g_admin[128], g_auth[300], g_data[300];
static daemon_proc_t g_d;
static int g_port;

/* A connection to the daemon's HTTP port from 127.0.0.`from`; -1 if refused. */
static int conn_from(int from) {
  int fd = socket(AF_INET, SOCK_STREAM, 0);
  ASSERT(fd >= 0);
  struct sockaddr_in src = {.sin_family = AF_INET}, dst = {.sin_family = AF_INET, .sin_port = htons((uint16_t)g_port)};
  src.sin_addr.s_addr = htonl(0x7f000000u | (uint32_t)from);
  dst.sin_addr.s_addr = htonl(0x7f000001u);
  ASSERT_EQ_INT(bind(fd, (struct sockaddr *)&src, sizeof(src)), 0);
  if (connect(fd, (struct sockaddr *)&dst, sizeof(dst)) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

/* 1 when the daemon has closed `fd` (end of stream or reset), waiting up to `ms`. */
static int closed_within(int fd, int ms) {
  char buf[4096];
  double t0 = farm_now();
  do {
    struct pollfd p = {.fd = fd, .events = POLLIN};
    if (poll(&p, 1, ms < 100 ? ms : 100) <= 0) continue;
    ssize_t n = recv(fd, buf, sizeof(buf), MSG_DONTWAIT);
    if (n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK)) return 1;
  } while (farm_now() - t0 < ms / 1000.0);
  return 0;
}

/* What the daemon answers to `req` on `fd` (the caller frees), up to the
 * end of the headers; NULL when it closes without an answer. */
static char *exchange(int fd, const char *req) {
  if (send(fd, req, strlen(req), MSG_NOSIGNAL) != (ssize_t)strlen(req)) return NULL;
  char *buf = calloc(1, 8192);
  size_t len = 0;
  for (double t0 = farm_now(); farm_now() - t0 < 60 && !strstr(buf, "\r\n\r\n");) {
    struct pollfd p = {.fd = fd, .events = POLLIN};
    if (poll(&p, 1, 200) <= 0) continue;
    ssize_t n = recv(fd, buf + len, 8191 - len, 0);
    if (n <= 0) break;
    len += (size_t)n;
  }
  if (!strstr(buf, "\r\n\r\n")) {
    free(buf);
    return NULL;
  }
  return buf;
}

/* One more flood connection (from 127.0.0.2..9 in turn), every other one
 * with half a request line. */
static void flood_one(int *flood, int *n) {
  int i = (*n)++;
  flood[i] = conn_from(2 + i % ADDRS);
  ASSERT(flood[i] >= 0);
  if (i % 2) ASSERT(send(flood[i], "GET /healthz HTTP/1.1\r\nHo", 25, MSG_NOSIGNAL) == 25);
}

/* A real request from 127.0.0.1 on a new connection: answered 200. */
static void real_request(int k) {
  int fd = conn_from(1);
  ASSERT(fd >= 0);
  char *r = exchange(fd, "GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
  if (!r) fprintf(stderr, "real request %d: closed without an answer (the cap full of idle connections)\n", k);
  ASSERT(r != NULL);
  ASSERT_STR_CONTAINS(r, " 200 ");
  free(r);
  close(fd);
}

static void start_daemon(void) {
  char log[300];
  snprintf(log, sizeof(log), "%s/daemon.log", g_dir);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", g_data, "--auth", g_auth,
                  "--max-connections", "64", NULL};
  ASSERT_EQ_INT(farm_start_daemon_argv(g_daemon_bin, log, args, &g_d), 0);
  g_port = atoi(strrchr(g_d.http, ':') + 1);
}

/* Class: idle or half-sent connections filling the cap turn real clients
 * away (and the eviction that makes room taking a request in flight). */
static void test_flood_evicted(void) {
  /* A request in flight: an event stream, for as long as it is read. */
  int sse = conn_from(1);
  ASSERT(sse >= 0);
  char req[400];
  snprintf(req, sizeof(req), "GET /api/v1/events HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer %s\r\n\r\n", g_admin);
  char *head = exchange(sse, req);
  ASSERT(head != NULL);
  ASSERT_STR_CONTAINS(head, " 200 ");
  free(head);

  /* The flood: as many connections as the cap, half of them with half a
   * request line, from eight addresses; the last ones find the cap full. */
  int flood[CAP + REAL], nflood = 0;
  while (nflood < CAP) flood_one(flood, &nflood);
  /* The daemon has taken them all once one of them is closed (the cap is
   * 64 with the event stream: one of the flood is refused or evicted). */
  int gone = 0;
  for (double t0 = farm_now(); !gone && farm_now() - t0 < 60;)
    for (int i = 0; i < nflood && !gone; i++) gone = closed_within(flood[i], 1);
  ASSERT(gone);

  /* Real requests, each on a new connection, the cap full again before
   * each (one more flood connection): all answered. */
  for (int k = 0; k < REAL; k++) {
    if (k) flood_one(flood, &nflood);
    real_request(k);
  }
  int evicted = 0;
  for (int i = 0; i < nflood; i++) evicted += closed_within(flood[i], 1);
  ASSERT(evicted >= REAL + 1); /* one for the flood's last, one for each real request */
  ASSERT(!closed_within(sse, 1)); /* a request being answered is never evicted */
  char url[200];
  snprintf(url, sizeof(url), "http://%s/metrics", g_d.http);
  farm_buf_t m;
  ASSERT_EQ_INT(farm_http("GET", url, NULL, NULL, 0, &m), 200);
  const char *full = strstr(m.data, "ibpt_http_connections_evicted_total{reason=\"full\"} ");
  ASSERT(full != NULL);
  ASSERT(atoi(full + strlen("ibpt_http_connections_evicted_total{reason=\"full\"} ")) >= REAL + 1);
  free(m.data);
  printf("a flood of %d idle / half-sent connections from %d addresses: %d real requests answered, %d flood "
         "connections evicted, the event stream kept\n", nflood, ADDRS, REAL, evicted);

  /* Timeouts: what is left of the flood (silent, half-sent) and a
   * keep-alive connection after its answer are closed by the daemon;
   * the event stream is not. */
  int ka = conn_from(1);
  ASSERT(ka >= 0);
  char *r = exchange(ka, "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n");
  ASSERT(r != NULL);
  ASSERT_STR_CONTAINS(r, " 200 ");
  free(r);
  double t0 = farm_now();
  ASSERT(closed_within(ka, 120000));
  for (int i = 0; i < nflood; i++) ASSERT(closed_within(flood[i], 120000));
  double took = farm_now() - t0;
  ASSERT(!closed_within(sse, 1));
  printf("timeouts: the keep-alive connection and every half-sent or silent one closed within %.1f s (header and "
         "idle timeout 10 s), the event stream kept\n", took);
  for (int i = 0; i < nflood; i++) close(flood[i]);
  close(ka);
  close(sse);
}

/* A metric of the daemon's /metrics (its whole name with labels), or -1. */
static double metric(const char *series) {
  char url[200];
  snprintf(url, sizeof(url), "http://%s/metrics", g_d.http);
  farm_buf_t m;
  double v = -1;
  if (farm_http("GET", url, NULL, NULL, 0, &m) == 200 && m.data) {
    size_t n = strlen(series);
    for (const char *p = m.data; p; p = strchr(p, '\n'), p = p ? p + 1 : NULL)
      if (!strncmp(p, series, n) && p[n] == ' ') v = atof(p + n + 1);
  }
  free(m.data);
  return v;
}

static struct {
  int fd, stop, failed, sent;
  double max_gap; /* the longest time between two sends (s): a feeder held off the CPU */
} g_up;

/* Sends the upload's body a byte every 20 ms until told to stop, counting
 * the sends and the longest gap between two of them. */
static void *upload_feed(void *arg) {
  (void)arg;
  double last = farm_now();
  while (!__atomic_load_n(&g_up.stop, __ATOMIC_SEQ_CST)) {
    if (send(g_up.fd, "x", 1, MSG_NOSIGNAL) != 1) __atomic_store_n(&g_up.failed, 1, __ATOMIC_SEQ_CST);
    __atomic_add_fetch(&g_up.sent, 1, __ATOMIC_SEQ_CST);
    double t = farm_now();
    if (t - last > g_up.max_gap) g_up.max_gap = t - last;
    last = t;
    usleep(20000);
  }
  return NULL;
}

/* Class: an upload still arriving taken to make room (it holds no request
 * being answered until its body is whole). It is the first choice here:
 * the oldest connection of the address holding the most (127.0.0.11, ten). */
static void test_upload_spared(void) {
  for (int attempt = 0;; attempt++) {
    ASSERT(attempt < 4);
    for (int i = 0; i < 600 && metric("ibpt_http_connections") > 1; i++) usleep(100000); /* the last test's gone */
    ASSERT(metric("ibpt_http_connections") <= 1);
    double evicted0 = metric("ibpt_http_connections_evicted_total{reason=\"full\"}");
    g_up.fd = conn_from(11);
    ASSERT(g_up.fd >= 0);
    g_up.stop = g_up.failed = g_up.sent = 0;
    g_up.max_gap = 0;
    const char *head = "POST /api/v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                       "Content-Length: 1000000\r\n\r\n";
    ASSERT(send(g_up.fd, head, strlen(head), MSG_NOSIGNAL) == (ssize_t)strlen(head));
    double t_up = farm_now();
    pthread_t feeder;
    ASSERT_EQ_INT(pthread_create(&feeder, NULL, upload_feed, NULL), 0);
    /* The body must be arriving before the flood starts: a connection that
     * sent one segment of a request and then nothing is idle by the
     * daemon's rule (on a loaded machine the feeder may not have run yet). */
    while (__atomic_load_n(&g_up.sent, __ATOMIC_SEQ_CST) < 3) usleep(5000);
    int sib[9], flood[CAP + REAL], nflood = 0;
    for (int i = 0; i < 9; i++) ASSERT((sib[i] = conn_from(11)) >= 0);
    while (nflood < CAP) flood_one(flood, &nflood);
    for (int k = 0; k < REAL; k++) real_request(k);
    /* The flood passed the cap by 10 connections (1 + 9 + 64 for 64), the
     * first real request by one more: at least that many evictions. */
    double ev = 0;
    for (int i = 0; i < 600 && (ev = metric("ibpt_http_connections_evicted_total{reason=\"full\"}")) < evicted0 + 11; i++)
      usleep(100000);
    ASSERT(ev >= evicted0 + 11);
    int up_closed = closed_within(g_up.fd, 1);
    __atomic_store_n(&g_up.stop, 1, __ATOMIC_SEQ_CST);
    pthread_join(feeder, NULL);
    double took = farm_now() - t_up;
    int sib_gone = 0;
    for (int i = 0; i < 9; i++) sib_gone += closed_within(sib[i], 1);
    close(g_up.fd);
    for (int i = 0; i < 9; i++) close(sib[i]);
    for (int i = 0; i < nflood; i++) close(flood[i]);
    if (!up_closed && !g_up.failed) {
      printf("an upload still arriving, the first choice to make room, spared through %.0f evictions (%d of its "
             "address's idle connections taken instead) in %.1f s\n", ev - evicted0, sib_gone, took);
      ASSERT(sib_gone >= 1);
      return;
    }
    /* h2o gives a whole request 10 s: past that, its timeout may be what
     * closed the upload (a slow machine): again. */
    if (took >= 9) {
      printf("the upload was closed after %.1f s (h2o's request timeout, 10 s): again\n", took);
      continue;
    }
    /* A feeder held off the CPU for most of HTTP_ACTIVE_MS (1 s) made the
     * upload look idle, rightly: again. */
    if (g_up.max_gap > 0.5) {
      printf("the upload's feeder was held off for %.1f s (a loaded machine): again\n", g_up.max_gap);
      continue;
    }
    printf("upload: closed %d, send failed %d, after %.1f s, %.0f evictions, siblings taken %d\n", up_closed,
           g_up.failed, took, ev - evicted0, sib_gone);
    ASSERT(!"an upload still arriving was evicted");
  }
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  ASSERT(argc >= 2);
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[1]);
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-http-idle-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  snprintf(g_data, sizeof(g_data), "%s/data", g_dir);
  snprintf(g_auth, sizeof(g_auth), "%s/auth.json", g_dir);
  curl_global_init(CURL_GLOBAL_ALL);
  ASSERT_EQ_INT(farm_auth_setup(g_daemon_bin, g_auth, g_admin), 0);
  start_daemon();
  printf("daemon: http %s (logs in %s)\n", g_d.http, g_dir);
  test_flood_evicted();
  test_upload_spared();
  ASSERT_EQ_INT(farm_stop(g_d.pid, SIGTERM), 0);
  curl_global_cleanup();
  printf("test_http_idle: passed\n");
  return 0;
}
