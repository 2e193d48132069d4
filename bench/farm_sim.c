/*
 * Farm at scale, by simulation (issue 12 item 8; the soak figure of item 3).
 * Runs the real ibpt-daemon against N simulated workers that speak the wire
 * protocol from one epoll loop (each with 1-4 devices; an ASSIGN is
 * answered with a valid RESULT after the device time that `--sps` paths per
 * second gives) and M jobs submitted over HTTP. Every sample of technique T
 * at pixel component i adds value(i, T), so the finished image must be
 * value(i, PT) + value(i, LT): each job is checked to end done with exact
 * counts and that image. Prints one markdown table row of figures.
 *
 * usage: farm_sim DAEMON_BIN SCENE [--workers N] [--jobs M] [--sps X]
 *        [--width W] [--height H] [--spp S] [--soak K] [--max-jobs R] [--label L]
 *        [--log FILE]  (the daemon's log there, kept: its slow-iteration lines)
 * Not a test: a benchmark (bench/run_farm_sim.sh runs it).
 */
#include <math.h>
#include <errno.h>
#include <pthread.h>
#include <sys/epoll.h>

#include "../tests/farm_util.h"
#include "fake_worker.h"
#include "ibpt/image.h"
#include "ibpt/protocol.h"

/* Why 4: the brief's 1-4 devices per simulated worker. */
#define SIM_MAX_DEV 4

typedef struct {
  uint64_t job;
  uint32_t tech, begin, count;
} range_t;

typedef struct {
  ibpt_msg_assign_t a; /* what it answers */
  double due;
  int worker;
  unsigned gen; /* the worker's connection it came on */
} pend_t;

typedef struct {
  int fd, ndev, welcomed, dead;
  ibpt_frame_reader_t *r;
  char *out;
  size_t out_len, out_off, out_cap;
  double next_hb, dev_free[SIM_MAX_DEV];
  int want_out;
  int dropped;        /* closed by the mass disconnect: stays away */
  unsigned gen;       /* connections made */
  unsigned backoff_ms; /* as a real worker: 250 ms doubling to 10 s */
  double reconnect_at; /* 0: none due */
} simw_t;

static simw_t *g_w;
static int g_nw, g_ep;
static double g_sps = 5e7;
static char g_wtok[128];
static pend_t *g_pend;
static size_t g_npend, g_cap_pend;
static volatile int g_stop, g_drop_half;
static volatile unsigned long long g_assigns, g_results;
static volatile int g_welcomed;
static volatile unsigned long long g_reconnects;
static const char *g_addr;
/* Ranges lost in the mass disconnect, and when the last was handed out again. */
static range_t *g_lost;
static size_t g_nlost, g_lost_left;
static double g_drop_t, g_reassign_done;
static pthread_mutex_t g_mu = PTHREAD_MUTEX_INITIALIZER;

/* Exact in float for the sums of a few thousand samples: multiples of 1/64. */
static float value(size_t i, uint32_t tech) { return (float)((i / 3) % 61 + 1 + (i % 3) + 8 * tech) / 64.0f; }

static void sim_close(simw_t *w);

static void sim_flush(simw_t *w) {
  while (w->out_off < w->out_len) {
    ssize_t n = send(w->fd, w->out + w->out_off, w->out_len - w->out_off, MSG_NOSIGNAL);
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
    if (n <= 0) { /* the daemon closed it (an eviction before HELLO among them) */
      sim_close(w);
      return;
    }
    w->out_off += (size_t)n;
  }
  if (w->out_off == w->out_len) w->out_off = w->out_len = 0;
  int want = w->out_len > 0;
  if (want != w->want_out) {
    struct epoll_event ev = {.events = EPOLLIN | (want ? EPOLLOUT : 0), .data.u32 = (uint32_t)(w - g_w)};
    epoll_ctl(g_ep, EPOLL_CTL_MOD, w->fd, &ev);
    w->want_out = want;
  }
}

static void sim_send(simw_t *w, ibpt_buf_t f) {
  if (w->dead) {
    free(f.base);
    return;
  }
  if (w->out_len + f.len > w->out_cap) {
    size_t cap = w->out_len + f.len + (1 << 16);
    w->out = realloc(w->out, cap);
    w->out_cap = cap;
  }
  memcpy(w->out + w->out_len, f.base, f.len);
  w->out_len += f.len;
  free(f.base);
  sim_flush(w);
}

static void sim_heartbeat(simw_t *w, double now) {
  const char *states[SIM_MAX_DEV];
  for (int k = 0; k < w->ndev; k++) states[k] = w->dev_free[k] > now ? "busy" : "idle";
  ibpt_buf_t f;
  if (fake_heartbeat_encode((uint64_t)(now * 1000), (uint32_t)w->ndev, states, g_sps, &f) == 0) sim_send(w, f);
  w->next_hb = now + 1.0;
}

static void lost_check(const ibpt_msg_assign_t *a, double now) {
  if (g_lost_left == 0) return;
  for (size_t i = 0; i < g_nlost; i++) {
    range_t *l = &g_lost[i];
    if (l->count == 0 || l->job != a->job || l->tech != a->technique) continue;
    if (l->begin >= a->sample_begin && l->begin < a->sample_begin + a->sample_count) {
      l->count = 0;
      if (--g_lost_left == 0) g_reassign_done = now - g_drop_t;
    }
  }
}

static int sim_on_frame(void *user, const ibpt_frame_t *f) {
  simw_t *w = user;
  double now = farm_now();
  if (f->type == IBPT_MSG_WELCOME && !w->welcomed) {
    w->welcomed = 1;
    w->backoff_ms = 250;
    g_welcomed++;
    return 0;
  }
  if (f->type != IBPT_MSG_ASSIGN) return 0;
  ibpt_msg_assign_t a;
  ibpt_diag_t d;
  if (ibpt_msg_assign_decode(f, &a, &d) != 0 || a.device >= (uint32_t)w->ndev) return IBPT_EPARSE;
  g_assigns++;
  lost_check(&a, now);
  double dur = (double)a.width * a.height * a.sample_count / g_sps;
  double start = w->dev_free[a.device] > now ? w->dev_free[a.device] : now;
  w->dev_free[a.device] = start + dur;
  if (g_npend == g_cap_pend) {
    g_cap_pend = g_cap_pend ? 2 * g_cap_pend : 1024;
    g_pend = realloc(g_pend, g_cap_pend * sizeof(pend_t));
  }
  g_pend[g_npend++] = (pend_t){a, start + dur, (int)(w - g_w), w->gen};
  return 0;
}

static void sim_result(const pend_t *p) {
  simw_t *w = &g_w[p->worker];
  float *rgb = fake_image(&p->a, value, (float)p->a.sample_count);
  if (!rgb) return;
  uint64_t rays = (uint64_t)p->a.width * p->a.height * p->a.sample_count;
  ibpt_buf_t out;
  if (ibpt_msg_result_encode_for(&p->a, rgb, rays, (double)rays / g_sps, &out) == 0) {
    sim_send(w, out);
    g_results++;
  }
  free(rgb);
}

static void sim_close(simw_t *w) {
  if (w->fd < 0) return;
  epoll_ctl(g_ep, EPOLL_CTL_DEL, w->fd, NULL);
  close(w->fd);
  w->fd = -1;
  w->dead = 1;
  if (w->welcomed) g_welcomed--;
  w->welcomed = 0;
  if (!w->dropped) { /* as a real worker does: reconnect after a backoff */
    w->reconnect_at = farm_now() + w->backoff_ms * (0.5 + (double)rand() / RAND_MAX) / 1000.0;
    w->backoff_ms = w->backoff_ms * 2 > 10000 ? 10000 : w->backoff_ms * 2;
  }
}

/* Closes every other worker at once and records what they held. */
static void sim_drop_half(double now) {
  pthread_mutex_lock(&g_mu);
  g_nlost = 0;
  g_lost = malloc((g_npend + 1) * sizeof(range_t));
  for (size_t i = 0; i < g_npend; i++)
    if (g_pend[i].worker % 2 == 1 && g_pend[i].gen == g_w[g_pend[i].worker].gen)
      g_lost[g_nlost++] = (range_t){g_pend[i].a.job, g_pend[i].a.technique, g_pend[i].a.sample_begin,
                                    g_pend[i].a.sample_count};
  g_lost_left = g_nlost;
  g_drop_t = now;
  g_reassign_done = g_nlost ? -1 : 0;
  for (int i = 1; i < g_nw; i += 2) {
    g_w[i].dropped = 1;
    g_w[i].reconnect_at = 0;
    sim_close(&g_w[i]);
  }
  size_t k = 0;
  for (size_t i = 0; i < g_npend; i++)
    if (g_pend[i].worker % 2 == 0) g_pend[k++] = g_pend[i];
  g_npend = k;
  pthread_mutex_unlock(&g_mu);
}

static int sim_start_worker(const char *addr, int i);

static void *sim_loop(void *arg) {
  (void)arg;
  struct epoll_event evs[256];
  char *buf = malloc(1 << 16);
  while (!g_stop) {
    double now = farm_now();
    if (g_drop_half == 1) {
      sim_drop_half(now);
      g_drop_half = 2;
    }
    double next = now + 0.05;
    size_t k = 0;
    for (size_t i = 0; i < g_npend; i++) {
      if (g_pend[i].due <= now) {
        pend_t p = g_pend[i];
        if (!g_w[p.worker].dead && g_w[p.worker].gen == p.gen) sim_result(&p);
      } else {
        if (g_pend[i].due < next) next = g_pend[i].due;
        g_pend[k++] = g_pend[i];
      }
    }
    g_npend = k;
    for (int i = 0; i < g_nw; i++) {
      simw_t *w = &g_w[i];
      if (!w->dead && w->next_hb <= now) sim_heartbeat(w, now);
      if (w->fd < 0 && !w->dropped && w->reconnect_at > 0 && w->reconnect_at <= now) {
        if (w->gen > 0) g_reconnects++;
        if (sim_start_worker(g_addr, i) != 0) {
          w->dead = 1;
          w->reconnect_at = now + 1.0;
        }
      }
    }
    int ms = (int)((next - farm_now()) * 1000);
    if (ms < 0) ms = 0;
    int n = epoll_wait(g_ep, evs, 256, ms);
    for (int e = 0; e < n; e++) {
      simw_t *w = &g_w[evs[e].data.u32];
      if (w->dead) continue;
      if (evs[e].events & EPOLLOUT) sim_flush(w);
      if (evs[e].events & (EPOLLIN | EPOLLHUP | EPOLLERR)) {
        for (;;) {
          ssize_t r = recv(w->fd, buf, 1 << 16, 0);
          if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
          ibpt_diag_t d;
          if (r <= 0 || ibpt_frame_reader_feed(w->r, buf, (size_t)r, &d) != 0) {
            if (r > 0) fprintf(stderr, "farm_sim: worker %d: %s\n", (int)(w - g_w), d.msg);
            sim_close(w);
            break;
          }
        }
      }
    }
  }
  free(buf);
  return NULL;
}

/* Connects worker i from 127.0.0.(2 + i % 200): the daemon allows 8
 * unauthenticated connections per address. */
static int sim_connect(const char *addr, int i) {
  char src[32];
  snprintf(src, sizeof(src), "127.0.0.%d", 2 + i % 200);
  return fake_tcp_connect(addr, src, 0, 0, FAKE_TCP_NONBLOCK);
}

static int sim_start_worker(const char *addr, int i) {
  simw_t *w = &g_w[i];
  w->reconnect_at = 0;
  w->fd = sim_connect(addr, i);
  if (w->fd < 0) return -1;
  w->dead = 0;
  w->gen++;
  w->out_len = w->out_off = 0;
  w->want_out = 0;
  for (int k = 0; k < SIM_MAX_DEV; k++) w->dev_free[k] = 0;
  ibpt_frame_reader_free(w->r);
  w->ndev = 1 + i % SIM_MAX_DEV;
  ibpt_wire_limits_t lim;
  ibpt_wire_limits_default(&lim);
  w->r = ibpt_frame_reader_new(&lim, sim_on_frame, w);
  struct epoll_event ev = {.events = EPOLLIN, .data.u32 = (uint32_t)i};
  epoll_ctl(g_ep, EPOLL_CTL_ADD, w->fd, &ev);
  char name[32];
  snprintf(name, sizeof(name), "sim-%d", i);
  fake_hello_t h = {.name = name, .token = g_wtok, .ndev = (uint32_t)w->ndev, .dev_name = "simulated-gpu",
                    .vendor = "farm_sim", .type = "gpu", .compute_units = 80, .memory = 16ull << 30};
  ibpt_buf_t hello;
  if (fake_hello_encode(&h, &hello) != 0) return -1;
  w->next_hb = farm_now() + 1.0;
  sim_send(w, hello);
  return 0;
}

static long rss_kib(pid_t pid) {
  char path[64], line[256];
  snprintf(path, sizeof(path), "/proc/%d/status", (int)pid);
  FILE *f = fopen(path, "r");
  long v = -1;
  while (f && fgets(line, sizeof(line), f))
    if (!strncmp(line, "VmRSS:", 6)) v = strtol(line + 6, NULL, 10);
  if (f) fclose(f);
  return v;
}

/* Loop-iteration histogram: cumulative counts of the 2^k ms buckets. */
#define SIM_BUCKETS 24
typedef struct {
  double le[SIM_BUCKETS];
  unsigned long long n[SIM_BUCKETS];
  int nb;
  double max, max_cpu; /* max_cpu: -1 when the daemon does not report it */
} hist_t;

static char *http_text(const char *http, const char *path) {
  char url[512];
  snprintf(url, sizeof(url), "http://%s%s", http, path);
  farm_buf_t b;
  long st = farm_http("GET", url, NULL, NULL, 0, &b);
  if (st != 200) {
    free(b.data);
    return NULL;
  }
  return b.data;
}

static void hist_read(const char *http, hist_t *h) {
  memset(h, 0, sizeof(*h));
  h->max_cpu = -1;
  char *t = http_text(http, "/metrics");
  for (char *p = t; p && *p;) {
    char *e = strchr(p, '\n');
    if (e) *e = '\0';
    double le;
    unsigned long long c;
    if (sscanf(p, "ibpt_loop_iteration_seconds_bucket{le=\"%lf\"} %llu", &le, &c) == 2 && h->nb < SIM_BUCKETS) {
      h->le[h->nb] = le;
      h->n[h->nb++] = c;
    }
    sscanf(p, "ibpt_loop_iteration_max_seconds %lf", &h->max);
    sscanf(p, "ibpt_loop_iteration_max_cpu_seconds %lf", &h->max_cpu);
    p = e ? e + 1 : NULL;
  }
  free(t);
}

/* The upper bound of the bucket that holds the 99th percentile of the
 * iterations between two readings. */
static double hist_p99(const hist_t *a, const hist_t *b) {
  if (b->nb == 0) return -1;
  unsigned long long total = 0;
  for (int k = 0; k < b->nb; k++) total = b->n[k] - (k < a->nb ? a->n[k] : 0);
  /* the last finite bucket's cumulative count approximates the total */
  for (int k = 0; k < b->nb; k++) {
    unsigned long long c = b->n[k] - (k < a->nb ? a->n[k] : 0);
    if (total > 0 && (double)c >= 0.99 * (double)total) return b->le[k];
  }
  return b->le[b->nb - 1];
}

static int jobs_all_done(const char *http, char **ids, int n, int *done) {
  cJSON *j = farm_get_json(http, "/api/v1/jobs");
  int d = 0, bad = 0;
  const cJSON *arr = cJSON_GetObjectItemCaseSensitive(j, "jobs"), *it;
  cJSON_ArrayForEach(it, arr) {
    for (int i = 0; i < n; i++)
      if (ids[i] && !strcmp(farm_str(it, "id"), ids[i])) {
        const char *s = farm_str(it, "state");
        if (!strcmp(s, "done")) d++;
        else if (!strcmp(s, "failed") || !strcmp(s, "cancelled")) bad++;
      }
  }
  cJSON_Delete(j);
  *done = d;
  return bad ? -1 : d == n;
}

/* The job ended done with exact counts, nothing in flight, and its image. */
static int job_check(const char *http, const char *dir, const char *id, int spp) {
  cJSON *j = farm_job_get(http, id);
  int ok = j && !strcmp(farm_str(j, "state"), "done") && farm_num(j, "spp_pt") == spp &&
           farm_num(j, "spp_lt") == spp && farm_num(j, "inflight") == 0;
  if (!ok) {
    char *s = j ? cJSON_PrintUnformatted(j) : NULL;
    fprintf(stderr, "farm_sim: job %s: %s\n", id, s ? s : "(none)");
    free(s);
  }
  cJSON_Delete(j);
  if (!ok) return -1;
  char url[512], path[512];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/image.exr", http, id);
  farm_buf_t b;
  if (farm_http("GET", url, NULL, NULL, 0, &b) != 200) {
    free(b.data);
    fprintf(stderr, "farm_sim: job %s: no image\n", id);
    return -1;
  }
  snprintf(path, sizeof(path), "%s/check.exr", dir);
  FILE *f = fopen(path, "wb");
  fwrite(b.data, 1, b.len, f);
  fclose(f);
  free(b.data);
  int w, h;
  float *rgb = NULL;
  ibpt_diag_t d;
  if (ibpt_exr_read_rgb(path, "", &w, &h, &rgb, &d) != 0) {
    fprintf(stderr, "farm_sim: job %s: image: %s\n", id, d.msg);
    return -1;
  }
  int bad = 0;
  for (size_t i = 0; i < (size_t)w * h * 3 && !bad; i++) {
    float want = value(i, 0) + value(i, 1);
    if (fabsf(rgb[i] - want) > 1e-5f * want) {
      fprintf(stderr, "farm_sim: job %s: pixel value %zu is %g, not %g\n", id, i, rgb[i], want);
      bad = 1;
    }
  }
  free(rgb);
  unlink(path);
  return bad ? -1 : 0;
}

/* CPU seconds (user + system) of a process so far. */
static double cpu_s(pid_t pid) {
  char path[64];
  snprintf(path, sizeof(path), "/proc/%d/stat", (int)pid);
  FILE *f = fopen(path, "r");
  unsigned long long ut = 0, st = 0;
  int ok = f && fscanf(f, "%*d %*s %*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %llu %llu", &ut, &st) == 2;
  if (f) fclose(f);
  return ok ? (double)(ut + st) / (double)sysconf(_SC_CLK_TCK) : -1;
}

static long du_kib(const char *dir) {
  char cmd[600];
  snprintf(cmd, sizeof(cmd), "du -sk '%s' 2>/dev/null", dir);
  FILE *p = popen(cmd, "r");
  long v = -1;
  if (p && fscanf(p, "%ld", &v) != 1) v = -1;
  if (p) pclose(p);
  return v;
}

static char *submit(const char *http, const farm_buf_t *scene, int w, int h, int spp, int k) {
  char q[256];
  snprintf(q, sizeof(q), "spp=%d&width=%d&height=%d&name=sim-%d", spp, w, h, k);
  for (int tries = 0; tries < 20; tries++) {
    char *id = farm_submit(http, scene->data, scene->len, q);
    if (id) return id;
    sleep(1); /* 503 when imports queue up on a loaded machine */
  }
  return NULL;
}

static int wait_jobs(const char *http, char **ids, int n, double timeout) {
  double t0 = farm_now();
  int d = 0, r;
  while ((r = jobs_all_done(http, ids, n, &d)) == 0) {
    if (farm_now() - t0 > timeout) return -1;
    usleep(100000);
  }
  return r == 1 ? 0 : -1;
}

/* Soak: K jobs of 1024x1024 (`spp`), four at a time; RSS and the data
 * folder's size after 5 and after K finished. */
static int soak(const char *http, const char *data, pid_t dpid, const farm_buf_t *scene, int k, int spp,
                int max_jobs) {
  long rss5 = -1, du5 = -1, rss0 = rss_kib(dpid);
  char *ids[4] = {0};
  int finished = 0, submitted = 0, bad = 0;
  double t0 = farm_now();
  while (finished < k && !bad) {
    for (int s = 0; s < 4; s++) {
      if (!ids[s] && submitted < k) {
        ids[s] = submit(http, scene, 1024, 1024, spp, submitted++);
        if (!ids[s]) bad = 1;
      }
    }
    for (int s = 0; s < 4 && !bad; s++) {
      if (!ids[s]) continue;
      if (wait_jobs(http, &ids[s], 1, 600) != 0 || job_check(http, data, ids[s], spp) != 0) bad = 1;
      free(ids[s]);
      ids[s] = NULL;
      if (++finished == 5) {
        usleep(500000);
        rss5 = rss_kib(dpid);
        du5 = du_kib(data);
      }
    }
  }
  sleep(1);
  long rssk = rss_kib(dpid), duk = du_kib(data);
  printf("| %d | 1024x1024, %d spp | %d | %ld | %ld | %ld | %.2f | %ld | %ld | %.1f | %s |\n", k, spp, max_jobs,
         rss0, rss5, rssk, rss5 > 0 ? (double)rssk / (double)rss5 : -1.0, du5, duk, farm_now() - t0,
         bad ? "FAILED" : "all done, exact counts and images");
  return bad ? -1 : 0;
}

int main(int argc, char **argv) {
  if (argc < 3) {
    fprintf(stderr, "usage: farm_sim DAEMON_BIN SCENE [--workers N] [--jobs M] [--sps X] [--width W] "
                    "[--height H] [--spp S] [--soak K] [--max-jobs R] [--label L] [--log FILE]\n");
    return 2;
  }
  const char *bin = argv[1];
  int nw = 100, nj = 10, width = 64, height = 64, spp = 1024, soak_k = 0, max_jobs = 1024;
  const char *label = "daemon", *keep_log = NULL;
  for (int i = 3; i + 1 < argc; i += 2) {
    if (!strcmp(argv[i], "--workers")) nw = atoi(argv[i + 1]);
    else if (!strcmp(argv[i], "--jobs")) nj = atoi(argv[i + 1]);
    else if (!strcmp(argv[i], "--sps")) g_sps = atof(argv[i + 1]);
    else if (!strcmp(argv[i], "--width")) width = atoi(argv[i + 1]);
    else if (!strcmp(argv[i], "--height")) height = atoi(argv[i + 1]);
    else if (!strcmp(argv[i], "--spp")) spp = atoi(argv[i + 1]);
    else if (!strcmp(argv[i], "--soak")) soak_k = atoi(argv[i + 1]);
    else if (!strcmp(argv[i], "--max-jobs")) max_jobs = atoi(argv[i + 1]);
    else if (!strcmp(argv[i], "--label")) label = argv[i + 1];
    else if (!strcmp(argv[i], "--log")) keep_log = argv[i + 1];
  }
  /* Why 5000: the simulator's epoll loop and the daemon's limits are what
   * is measured, not this program's memory. */
  if (nw < 2 || nw > 5000 || nj < 1 || nj > 1000 || g_sps <= 0) return 2;
  farm_buf_t scene;
  if (farm_read_file(argv[2], &scene) != 0) return 2;
  char dir[] = "/tmp/ibpt-farmsim-XXXXXX";
  if (!mkdtemp(dir)) return 1;
  char data[300], auth[300], log[300], admin[128];
  snprintf(data, sizeof(data), "%s/data", dir);
  snprintf(auth, sizeof(auth), "%s/auth.json", dir);
  if (keep_log) snprintf(log, sizeof(log), "%s", keep_log);
  else snprintf(log, sizeof(log), "%s/daemon.log", dir);
  if (farm_new_token(bin, "admin", "admin", auth, admin) != 0 ||
      farm_new_token(bin, "sim", "worker", auth, g_wtok) != 0) {
    fprintf(stderr, "farm_sim: no tokens\n");
    return 1;
  }
  g_farm_token = admin;
  curl_global_init(CURL_GLOBAL_DEFAULT);
  char mw[32], mj[32];
  snprintf(mw, sizeof(mw), "%d", nw + 16);
  snprintf(mj, sizeof(mj), "%d", max_jobs);
  char *args[] = {(char *)bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data,
                  "--auth", auth, "--rate-limit", "0", "--max-workers", mw, "--max-jobs", mj,
                  "--checkpoint", "10", NULL};
  daemon_proc_t d;
  if (farm_start_daemon_argv(bin, log, args, &d) != 0) return 1;
  usleep(300000);
  long rss0 = rss_kib(d.pid);
  g_ep = epoll_create1(0);
  g_nw = nw;
  g_w = calloc((size_t)nw, sizeof(simw_t));
  int rc = 0;
  double t_conn = farm_now();
  g_addr = d.workers;
  for (int i = 0; i < nw; i++) { /* all at once: the loop connects them */
    g_w[i].fd = -1;
    g_w[i].dead = 1;
    g_w[i].backoff_ms = 250;
    g_w[i].reconnect_at = t_conn;
  }
  pthread_t th;
  pthread_create(&th, NULL, sim_loop, NULL);
  while (g_welcomed < nw && farm_now() - t_conn < 120) usleep(20000);
  double conn_s = farm_now() - t_conn;
  int welcomed = g_welcomed;
  usleep(1500000); /* a heartbeat from each */
  long rss1 = rss_kib(d.pid);
  if (welcomed < nw) {
    fprintf(stderr, "farm_sim: only %d of %d workers welcomed\n", welcomed, nw);
    rc = 1;
  }
  if (soak_k > 0) {
    if (rc == 0) rc = soak(d.http, data, d.pid, &scene, soak_k, spp, max_jobs) ? 1 : 0;
  } else if (rc == 0) {
    hist_t h0, h1;
    hist_read(d.http, &h0);
    char **ids = calloc((size_t)nj, sizeof(char *));
    unsigned long long a0 = g_assigns, r0 = g_results;
    double t0 = farm_now(), dcpu0 = cpu_s(d.pid), scpu0 = cpu_s(getpid());
    /* The mass disconnect, while the jobs run: once half of them are
     * submitted and the first has started (submitting the rest takes
     * seconds, the jobs a fraction of that each). */
    int done = 0, dropped_mid = 0;
    for (int k = 0; k < nj && rc == 0; k++) {
      if (!(ids[k] = submit(d.http, &scene, width, height, spp, k))) rc = 1;
      if (k + 1 == (nj + 1) / 2 && rc == 0) {
        for (int tries = 0; tries < 100 && g_assigns == a0; tries++) usleep(10000);
        jobs_all_done(d.http, ids, k + 1, &done);
        dropped_mid = done < k + 1;
        g_drop_half = 1;
        while (g_drop_half != 2) usleep(1000);
      }
    }
    double t_sub = farm_now() - t0;
    long rss2 = rss_kib(d.pid);
    if (rc == 0 && wait_jobs(d.http, ids, nj, 600) != 0) {
      fprintf(stderr, "farm_sim: jobs did not all end done\n");
      rc = 1;
    }
    double t_all = farm_now() - t0, dcpu = cpu_s(d.pid) - dcpu0, scpu = cpu_s(getpid()) - scpu0;
    unsigned long long na = g_assigns - a0, nr = g_results - r0;
    hist_read(d.http, &h1);
    int checked = 0;
    for (int k = 0; k < nj && rc == 0; k++)
      if (job_check(d.http, dir, ids[k], spp) == 0) checked++;
    if (checked < nj) rc = 1;
    pthread_mutex_lock(&g_mu);
    double reassign = g_reassign_done;
    size_t nlost = g_nlost;
    pthread_mutex_unlock(&g_mu);
    int devs = 0;
    for (int i = 0; i < nw; i++) devs += g_w[i].ndev;
    char cpu_max[32] = "-";
    if (h1.max_cpu >= 0) snprintf(cpu_max, sizeof(cpu_max), "%.1f", 1000 * h1.max_cpu);
    printf("| %s | %d (%d devices) | %d | %dx%d, %d spp | %.1f | %.1f | %.1f | %.0f | %.0f | %.1f | %.1f | %s | "
           "%.1f | %.1f | %zu: %s | %llu | %.0f | %.0f | %d/%d |\n",
           label, nw, devs, nj, width, height, spp, conn_s, t_sub, t_all, (double)na / t_all, (double)nr / t_all,
           1000 * hist_p99(&h0, &h1), 1000 * h1.max, cpu_max, (double)(rss1 - rss0) / nw, (double)(rss2 - rss1) / nj,
           nlost,
           !dropped_mid ? "first half done before the drop"
           : reassign < 0 ? "not all reissued"
                          : (snprintf(log, sizeof(log), "%.3f s", reassign), log),
           (unsigned long long)g_reconnects, dcpu, scpu, checked, nj);
    (void)t_sub;
    for (int k = 0; k < nj; k++) free(ids[k]);
    free(ids);
  }
  g_stop = 1;
  pthread_join(th, NULL);
  farm_stop(d.pid, SIGTERM);
  for (int i = 0; i < nw; i++) {
    sim_close(&g_w[i]);
    ibpt_frame_reader_free(g_w[i].r);
    free(g_w[i].out);
  }
  free(g_w);
  free(g_pend);
  free(g_lost);
  free(scene.data);
  char cmd[400];
  snprintf(cmd, sizeof(cmd), "rm -rf '%s'", dir); /* the folder this run made */
  if (rc == 0 && system(cmd) != 0) rc = 1;
  if (rc != 0) fprintf(stderr, "farm_sim: failed; daemon log and data kept in %s\n", dir);
  curl_global_cleanup();
  return rc;
}
