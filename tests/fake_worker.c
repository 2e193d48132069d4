/*
 * Fake workers for tests and benchmarks (see fake_worker.h).
 */
#include "fake_worker.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

static double fake_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* ---- messages ---- */

int fake_hello_encode(const fake_hello_t *h, ibpt_buf_t *out) {
  if (h->ndev > IBPT_WIRE_MAX_DEVICES) return IBPT_EINVAL;
  ibpt_msg_hello_t *m = calloc(1, sizeof(*m)); /* 30 KiB: not on a thread's stack */
  if (!m) return IBPT_ENOMEM;
  snprintf(m->name, sizeof(m->name), "%s", h->name ? h->name : "fake");
  snprintf(m->token, sizeof(m->token), "%s", h->token ? h->token : "");
  m->protocol = IBPT_WIRE_VERSION;
  m->pt_boost_max = h->pt_boost_max ? h->pt_boost_max : IBPT_WIRE_PT_BOOST_MAX;
  m->pt_map = h->pt_map ? h->pt_map : IBPT_WIRE_PT_MAP_RULE;
  m->mis = h->mis ? h->mis : IBPT_WIRE_MIS_RULE;
  m->num_devices = h->ndev;
  for (uint32_t i = 0; i < h->ndev; i++) {
    ibpt_wire_device_t *d = &m->devices[i];
    d->index = i;
    if (h->dev_name)
      snprintf(d->name, sizeof(d->name), "%s", h->dev_name);
    else
      snprintf(d->name, sizeof(d->name), "fake%u", i);
    snprintf(d->vendor, sizeof(d->vendor), "%s", h->vendor ? h->vendor : "none");
    snprintf(d->type, sizeof(d->type), "%s", h->type ? h->type : "cpu");
    d->compute_units = h->compute_units;
    d->memory = h->memory;
  }
  if (h->scene) {
    m->num_scenes = 1;
    snprintf(m->scenes[0], sizeof(m->scenes[0]), "%s", h->scene);
  }
  int err = ibpt_msg_hello_encode(m, out);
  free(m);
  return err;
}

int fake_heartbeat_encode(uint64_t time_ms, uint32_t ndev, const char *const *states, double sps,
                          ibpt_buf_t *out) {
  if (ndev > IBPT_WIRE_MAX_DEVICES) return IBPT_EINVAL;
  ibpt_msg_heartbeat_t *hb = calloc(1, sizeof(*hb));
  if (!hb) return IBPT_ENOMEM;
  hb->time_ms = time_ms;
  hb->num_devices = ndev;
  for (uint32_t k = 0; k < ndev; k++) {
    hb->devices[k].index = k;
    snprintf(hb->devices[k].state, sizeof(hb->devices[k].state), "%s", states[k]);
    hb->devices[k].samples_per_second = sps;
  }
  int err = ibpt_msg_heartbeat_encode(hb, out);
  free(hb);
  return err;
}

float fake_noise(size_t i, uint32_t tech) {
  /* Knuth's multiplicative hash: neighbouring components differ. */
  return (float)((i * 2654435761u + tech * 977u) % 1000u) / 128.0f;
}

float *fake_image(const ibpt_msg_assign_t *a, fake_value_fn value, float k) {
  size_t n = (size_t)a->width * a->height * 3;
  float *rgb = malloc(n * sizeof(float));
  if (!rgb) return NULL;
  for (size_t i = 0; i < n; i++) rgb[i] = value(i, a->technique) * k;
  return rgb;
}

static void put_le(unsigned char *p, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; i++) p[i] = (unsigned char)(v >> (8 * i));
}

void fake_raw_header(unsigned char out[IBPT_WIRE_FRAME_HEADER], uint16_t type, uint32_t header_len,
                     uint64_t payload_len) {
  put_le(out, IBPT_WIRE_MAGIC, 4);
  put_le(out + 4, IBPT_WIRE_VERSION, 2);
  put_le(out + 6, type, 2);
  put_le(out + 8, header_len, 4);
  put_le(out + 12, 0, 4);
  put_le(out + 16, payload_len, 8);
}

/* ---- connections ---- */

int fake_tcp_connect(const char *addr, const char *src, int rcvbuf, int timeout_s, fake_tcp_mode_t mode) {
  const char *colon = strrchr(addr, ':');
  if (!colon) return -1;
  char host[64];
  snprintf(host, sizeof(host), "%.*s", (int)(colon - addr), addr);
  struct sockaddr_in sa;
  memset(&sa, 0, sizeof(sa));
  sa.sin_family = AF_INET;
  sa.sin_port = htons((uint16_t)atoi(colon + 1));
  if (inet_pton(AF_INET, host, &sa.sin_addr) != 1) return -1;
  int fd = socket(AF_INET, SOCK_STREAM | (mode == FAKE_TCP_ASYNC ? SOCK_NONBLOCK : 0), 0);
  if (fd < 0) return -1;
  if (rcvbuf > 0) setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
  if (timeout_s > 0) {
    struct timeval tv = {timeout_s, 0};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  }
  if (src) {
    struct sockaddr_in me;
    memset(&me, 0, sizeof(me));
    me.sin_family = AF_INET;
    if (inet_pton(AF_INET, src, &me.sin_addr) != 1 || bind(fd, (struct sockaddr *)&me, sizeof(me)) != 0) {
      close(fd);
      return -1;
    }
  }
  if (connect(fd, (struct sockaddr *)&sa, sizeof(sa)) != 0 && !(mode == FAKE_TCP_ASYNC && errno == EINPROGRESS)) {
    close(fd);
    return -1;
  }
  if (mode == FAKE_TCP_NONBLOCK) fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
  return fd;
}

int fake_send_all(int fd, const void *data, size_t len) {
  const char *p = data;
  size_t off = 0;
  while (off < len) {
    ssize_t n = send(fd, p + off, len - off, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return IBPT_EIO;
    off += (size_t)n;
  }
  return 0;
}

int fake_send_frame(int fd, ibpt_buf_t f) {
  int err = fake_send_all(fd, f.base, f.len);
  free(f.base);
  return err;
}

int fake_closed(int fd) {
  char tmp[65536];
  for (;;) {
    ssize_t r = recv(fd, tmp, sizeof(tmp), 0);
    if (r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) return 1;
    if (r < 0 && errno != EINTR) return 0;
  }
}

int fake_conn_open(fake_conn_t *c, const char *addr, const fake_hello_t *h, int rcvbuf, int timeout_s) {
  memset(c, 0, sizeof(*c));
  c->fd = fake_tcp_connect(addr, NULL, rcvbuf, timeout_s, FAKE_TCP_BLOCKING);
  if (c->fd < 0) return IBPT_EIO;
  ibpt_buf_t hello;
  int err = fake_hello_encode(h, &hello);
  if (err == 0) err = fake_send_frame(c->fd, hello);
  return err;
}

/* Why 64 KiB: a read's chunk, the size of a loopback socket's usual window. */
#define FAKE_READ_CHUNK 65536

int fake_conn_read(fake_conn_t *c, ibpt_frame_t *f) {
  if (c->last) { /* the frame returned last is consumed now */
    memmove(c->buf, c->buf + c->last, c->len - c->last);
    c->len -= c->last;
    c->last = 0;
  }
  ibpt_wire_limits_t lim;
  ibpt_wire_limits_default(&lim);
  for (;;) {
    if (c->len > 0) {
      ibpt_diag_t diag;
      long long n = ibpt_frame_parse(c->buf, c->len, &lim, f, &diag);
      if (n < 0) {
        fprintf(stderr, "fake worker: a frame from the daemon: %s\n", diag.msg);
        return (int)n;
      }
      if (n > 0) {
        c->last = (size_t)n;
        return 0;
      }
    }
    if (c->cap - c->len < FAKE_READ_CHUNK) {
      size_t cap = c->cap ? 2 * c->cap : 4 * FAKE_READ_CHUNK;
      while (cap - c->len < FAKE_READ_CHUNK) cap *= 2;
      char *g = realloc(c->buf, cap);
      if (!g) return IBPT_ENOMEM;
      c->buf = g;
      c->cap = cap;
    }
    ssize_t r = recv(c->fd, c->buf + c->len, FAKE_READ_CHUNK, 0);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return IBPT_EIO;
    c->len += (size_t)r;
  }
}

int fake_conn_next_assign(fake_conn_t *c, ibpt_msg_assign_t *a) {
  ibpt_frame_t f;
  int err;
  while ((err = fake_conn_read(c, &f)) == 0) {
    if (f.type != IBPT_MSG_ASSIGN) continue;
    ibpt_diag_t diag;
    if (ibpt_msg_assign_decode(&f, a, &diag) != 0) {
      fprintf(stderr, "fake worker: an ASSIGN: %s\n", diag.msg);
      return IBPT_EPARSE;
    }
    return 0;
  }
  return err;
}

void fake_conn_close(fake_conn_t *c) {
  if (c->fd >= 0) close(c->fd);
  free(c->buf);
  memset(c, 0, sizeof(*c));
  c->fd = -1;
}

static void *pulse_run(void *arg) {
  fake_pulse_t *p = arg;
  const char *busy[IBPT_WIRE_MAX_DEVICES];
  for (uint32_t k = 0; k < p->ndev; k++) busy[k] = "busy";
  while (!p->stop) {
    ibpt_buf_t f;
    if (fake_heartbeat_encode((uint64_t)(fake_now() * 1000), p->ndev, busy, 0, &f) != 0 ||
        fake_send_frame(p->fd, f) != 0)
      break;
    for (int i = 0; i < 10 && !p->stop; i++) usleep(50000);
  }
  return NULL;
}

int fake_pulse_start(fake_pulse_t *p, int fd, uint32_t ndev) {
  p->fd = fd;
  p->ndev = ndev > IBPT_WIRE_MAX_DEVICES ? IBPT_WIRE_MAX_DEVICES : ndev;
  p->stop = 0;
  return pthread_create(&p->thread, NULL, pulse_run, p) == 0 ? 0 : IBPT_ENOMEM;
}

void fake_pulse_stop(fake_pulse_t *p) {
  p->stop = 1;
  pthread_join(p->thread, NULL);
}

/* ---- a threaded fake worker ---- */

/* Sends a heartbeat when the last is 0.5 s old. Called between frames and
 * around each result, so that encoding big results on a loaded machine
 * never silences the fake worker for long (a real worker heartbeats from
 * its own loop while its devices render). */
static void worker_heartbeat_due(fake_worker_t *w) {
  double t = fake_now();
  if (t - w->last_hb < 0.5) return;
  static const char *const idle[] = {"idle"};
  ibpt_buf_t f;
  if (fake_heartbeat_encode((uint64_t)(t * 1000), 1, idle, 0, &f) == 0) fake_send_frame(w->fd, f);
  w->last_hb = t;
}

static int worker_on_frame(void *user, const ibpt_frame_t *f) {
  fake_worker_t *w = user;
  worker_heartbeat_due(w);
  if (f->type == IBPT_MSG_WELCOME) w->welcomed = 1;
  if (f->type != IBPT_MSG_ASSIGN) return 0;
  ibpt_msg_assign_t a;
  ibpt_diag_t d;
  if (ibpt_msg_assign_decode(f, &a, &d) != 0) return 0;
  /* Samples begin..end-1; with per_sample, odd ones count twice. */
  uint32_t end = a.sample_begin + a.sample_count;
  float k = (float)a.sample_count + (w->per_sample ? (float)(end / 2 - a.sample_begin / 2) : 0.0f);
  float *rgb = fake_image(&a, w->value ? w->value : fake_noise, k);
  if (!rgb) return IBPT_ENOMEM;
  if (w->poison_after && w->results >= w->poison_after) rgb[0] = NAN;
  /* Per sample, a steady speed: assignments stay small and results keep coming. */
  double seconds = w->per_sample ? 0.5 * a.sample_count : 0.5;
  if (a.technique < 2 && w->sleep_per[a.technique] > 0) {
    /* A device of a known, steady speed: it takes that long, heartbeating. */
    seconds = w->sleep_per[a.technique] * a.sample_count;
    double until = fake_now() + seconds;
    while (!w->stop && fake_now() < until) {
      double left = until - fake_now();
      usleep((useconds_t)(1e6 * (left < 0.05 ? (left > 0 ? left : 0) : 0.05)));
      worker_heartbeat_due(w);
    }
  }
  ibpt_buf_t out;
  worker_heartbeat_due(w);
  if (ibpt_msg_result_encode_for(&a, rgb, (uint64_t)a.width * a.height * 3, seconds, &out) == 0) fake_send_frame(w->fd, out);
  free(rgb);
  worker_heartbeat_due(w);
  w->results++;
  return 0;
}

static void *worker_run(void *arg) {
  fake_worker_t *w = arg;
  fake_hello_t h = {.name = w->name, .token = w->token, .ndev = 1, .dev_name = "fake", .pt_boost_max = w->pt_boost_max,
                   .pt_map = w->pt_map, .mis = w->mis};
  ibpt_buf_t hello;
  if (fake_hello_encode(&h, &hello) != 0 || fake_send_frame(w->fd, hello) != 0) {
    w->dropped = 1;
    return NULL;
  }
  ibpt_wire_limits_t lim;
  ibpt_wire_limits_default(&lim);
  ibpt_frame_reader_t *r = ibpt_frame_reader_new(&lim, worker_on_frame, w);
  char *buf = malloc(FAKE_READ_CHUNK);
  if (!r || !buf) w->dropped = 1;
  while (!w->stop && !w->dropped) {
    worker_heartbeat_due(w);
    struct pollfd p = {w->fd, POLLIN, 0};
    if (poll(&p, 1, 100) <= 0) continue;
    ssize_t n = recv(w->fd, buf, FAKE_READ_CHUNK, 0);
    ibpt_diag_t d;
    if (n <= 0 || ibpt_frame_reader_feed(r, buf, (size_t)n, &d) != 0) w->dropped = 1;
  }
  free(buf);
  ibpt_frame_reader_free(r);
  return NULL;
}

int fake_worker_launch(fake_worker_t *w, double timeout_s) {
  w->fd = fake_tcp_connect(w->addr, NULL, 0, 5, FAKE_TCP_BLOCKING);
  if (w->fd < 0) return IBPT_EIO;
  if (pthread_create(&w->thread, NULL, worker_run, w) != 0) {
    close(w->fd);
    w->fd = -1;
    return IBPT_ENOMEM;
  }
  double t0 = fake_now();
  while (!w->welcomed && !w->dropped && fake_now() - t0 < timeout_s) usleep(20000);
  if (w->welcomed) return 0;
  fake_worker_stop(w);
  return IBPT_EIO;
}

void fake_worker_stop(fake_worker_t *w) {
  w->stop = 1;
  pthread_join(w->thread, NULL);
  close(w->fd);
  w->fd = -1;
}
