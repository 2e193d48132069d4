/*
 * Fake workers: the worker side of the wire protocol for the tests and the
 * benchmarks that stand in for real workers (tests/test_hostile.c,
 * tests/test_daemon_http.c, bench/farm_sim.c), built on the project's own
 * protocol library (include/ibpt/protocol.h) so that what they send is
 * what a real worker sends, and hand-made bytes only where a test means
 * them to be malformed (fake_raw_header).
 *
 * Three layers, each usable alone:
 *  - messages: HELLO, HEARTBEAT and RESULT frames built from a few
 *    fields (a RESULT from the ASSIGN it answers), and the known images
 *    the fakes render (value(pixel component, technique) x a weight);
 *  - a blocking connection (fake_conn_t): connect with a chosen receive
 *    buffer, source address and timeout, say HELLO, send frames, read
 *    whole frames and ASSIGNs, tell whether the daemon closed it, keep a
 *    peer that stopped reading alive with heartbeats (fake_pulse_t);
 *    fake_tcp_connect alone for non-blocking loops (farm_sim's epoll,
 *    the flood's attacker);
 *  - a threaded fake worker (fake_worker_t): one connection on its own
 *    thread that answers every ASSIGN with a known image, heartbeating,
 *    optionally at a steady simulated speed or with a poisoned result.
 *
 * Fallible functions return 0 or a negative IBPT_E* code (IBPT_EIO for a
 * closed or timed-out connection; fake_tcp_connect a socket or -1);
 * nothing here aborts, the caller asserts.
 */
#ifndef IBPT_TESTS_FAKE_WORKER_H
#define IBPT_TESTS_FAKE_WORKER_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "ibpt/protocol.h"

/* ---- messages ---- */

/* What a fake worker says in its HELLO. NULL strings take the defaults
 * noted; `name` may hold any bytes (a hostile name is a test case). */
typedef struct {
  const char *name;
  const char *token;
  uint32_t ndev;          /* devices 0..ndev-1, at most IBPT_WIRE_MAX_DEVICES */
  const char *dev_name;   /* every device's name; NULL: "fake<i>" */
  const char *vendor;     /* NULL: "none" */
  const char *type;       /* "gpu", "cpu" or "other"; NULL: "cpu" */
  uint32_t compute_units;
  uint64_t memory;
  const char *scene;      /* one cached scene hash (64 hex digits), or NULL */
  /* The largest ASSIGN pt_boost it takes; 0: IBPT_WIRE_PT_BOOST_MAX (its
   * images are made up, so any); 1: a worker that predates the PT map. */
  uint32_t pt_boost_max;
  uint32_t pt_map; /* its map rule; 0: IBPT_WIRE_PT_MAP_RULE */
  uint32_t mis;    /* its MIS weights' rule; 0: IBPT_WIRE_MIS_RULE */
} fake_hello_t;

/* Encodes the HELLO `h` describes; `*out` is malloc'ed (caller frees).
 * IBPT_EINVAL when ndev is over the wire's cap. */
int fake_hello_encode(const fake_hello_t *h, ibpt_buf_t *out);

/* A HEARTBEAT at `time_ms` for `ndev` devices, device k in state
 * `states[k]` ("idle", "busy", "failed") at `sps` samples per second;
 * `*out` is malloc'ed (caller frees). */
int fake_heartbeat_encode(uint64_t time_ms, uint32_t ndev, const char *const *states, double sps,
                          ibpt_buf_t *out);

/* What a fake renders at pixel component i (0 .. width*height*3) for
 * technique `tech`. */
typedef float (*fake_value_fn)(size_t i, uint32_t tech);

/* One fixed value per pixel component and technique in [0, 7.9], a
 * multiple of 1/128 (the default of fake_worker_t). */
float fake_noise(size_t i, uint32_t tech);

/* The image of assignment `a`: value(i, a->technique) * k for every
 * component; malloc'ed (caller frees), NULL when out of memory. */
float *fake_image(const ibpt_msg_assign_t *a, fake_value_fn value, float k);

/*
 * A frame's fixed 24-byte header with exactly the fields given (magic and
 * version right, reserved 0), for the tests that send deliberately
 * malformed or oversized frames byte by byte; everything else goes
 * through the encoders above.
 */
void fake_raw_header(unsigned char out[IBPT_WIRE_FRAME_HEADER], uint16_t type, uint32_t header_len,
                     uint64_t payload_len);

/* ---- connections ---- */

/* How fake_tcp_connect leaves the socket. */
typedef enum {
  FAKE_TCP_BLOCKING = 0, /* connected, blocking, receive timeout as asked */
  FAKE_TCP_NONBLOCK,     /* connected, then non-blocking (an epoll loop's) */
  FAKE_TCP_ASYNC         /* non-blocking from the start: connect may still be in progress */
} fake_tcp_mode_t;

/*
 * Connects to numeric IPv4 `addr` ("host:port") from `src` (a local
 * address to bind, NULL: any), with a receive buffer of `rcvbuf` bytes when
 * > 0 (set before connecting, so that it bounds the window the daemon
 * sees) and a receive timeout of `timeout_s` seconds when > 0. Returns
 * the socket (the caller closes it) or -1.
 */
int fake_tcp_connect(const char *addr, const char *src, int rcvbuf, int timeout_s, fake_tcp_mode_t mode);

/* Sends all `len` bytes on a blocking socket (no SIGPIPE); 0, or IBPT_EIO
 * when the peer is gone. */
int fake_send_all(int fd, const void *data, size_t len);

/* Sends the frame `f` and frees it, whatever the outcome; as fake_send_all. */
int fake_send_frame(int fd, ibpt_buf_t f);

/* 1 when the peer closed `fd` (read until EOF, an error, or the socket's
 * receive timeout: then 0). Discards what it reads. */
int fake_closed(int fd);

/* A blocking connection of a fake worker and the bytes read from it but
 * not yet consumed; fake_conn_open fills it. */
typedef struct {
  int fd;
  char *buf; /* malloc'ed, grown as frames arrive */
  size_t len, cap;
  size_t last; /* bytes of the frame fake_conn_read returned last: dropped at the next read */
} fake_conn_t;

/*
 * Connects `c` to `addr` (a receive timeout of `timeout_s` seconds,
 * `rcvbuf` as fake_tcp_connect) and sends the HELLO `h`. 0, or IBPT_EIO
 * (no connection) / an encoder's code; close with fake_conn_close.
 */
int fake_conn_open(fake_conn_t *c, const char *addr, const fake_hello_t *h, int rcvbuf, int timeout_s);

/*
 * Reads the next whole frame into `*f` (its pointers valid until the next
 * read or close), parsed with the protocol library under the default
 * caps. 0, IBPT_EIO on EOF or timeout, or the parser's code.
 */
int fake_conn_read(fake_conn_t *c, ibpt_frame_t *f);

/* Reads frames until an ASSIGN, decoded into `*a`; 0 or as
 * fake_conn_read (IBPT_EPARSE for an ASSIGN that does not decode). */
int fake_conn_next_assign(fake_conn_t *c, ibpt_msg_assign_t *a);

/* Closes the socket and frees the buffer (safe on a closed c, and on one
 * whose fake_conn_open failed). */
void fake_conn_close(fake_conn_t *c);

/*
 * A pulse: a thread that sends a HEARTBEAT ("busy" for devices
 * 0..ndev-1) on `fd` every 0.5 s and reads nothing, so that a peer that
 * has stopped reading stays alive to the daemon however long the test
 * takes around it (the daemon drops a worker silent for 6 s). It stops at
 * fake_pulse_stop or at the first failed send. 0 or IBPT_ENOMEM.
 */
typedef struct {
  int fd;
  uint32_t ndev;
  atomic_int stop;
  pthread_t thread;
} fake_pulse_t;
int fake_pulse_start(fake_pulse_t *p, int fd, uint32_t ndev);
/* Stops and joins the pulse's thread (before the caller closes its fd). */
void fake_pulse_stop(fake_pulse_t *p);

/* ---- a threaded fake worker ---- */

/*
 * One connection on its own thread: HELLO with one device, a heartbeat
 * every 0.5 s, and for every ASSIGN a RESULT of value(i, technique) * k,
 * k = sample_count (plus, with `per_sample`, one more per odd sample index,
 * so that the image tells which samples it holds).
 * Set the configuration fields (zero the rest), then fake_worker_launch.
 */
typedef struct {
  /* configuration */
  const char *addr;
  const char *name;  /* may hold any bytes */
  const char *token; /* the worker token */
  fake_value_fn value; /* NULL: fake_noise */
  int per_sample;      /* sample s weighs 1 + s % 2; claims 0.5 s per sample */
  double sleep_per[2]; /* > 0: seconds per sample of PT / LT, slept and reported (a steady device) */
  unsigned poison_after; /* > 0: results after this many carry a NaN */
  uint32_t pt_boost_max; /* its HELLO's (fake_hello_t) */
  uint32_t pt_map;       /* its HELLO's (fake_hello_t) */
  uint32_t mis;          /* its HELLO's (fake_hello_t) */
  /* state, shared with the worker's thread: atomics, not volatile (a
   * volatile is no happens-before edge; ThreadSanitizer reports it) */
  atomic_int stop;
  atomic_int dropped; /* the daemon closed the connection, or a frame did not parse */
  atomic_int welcomed;
  atomic_uint results; /* RESULTs sent */
  int fd;
  double last_hb; /* when the last heartbeat went out (the thread's) */
  pthread_t thread;
} fake_worker_t;

/* Connects `w` and starts its thread; waits up to `timeout_s` for the
 * WELCOME. 0, or IBPT_EIO (no connection, or no WELCOME in time: then
 * stopped and closed again). */
int fake_worker_launch(fake_worker_t *w, double timeout_s);

/* Stops the thread, joins it and closes the connection. */
void fake_worker_stop(fake_worker_t *w);

#endif
