/*
 * The daemon's event stream (GET /api/v1/events, Server-Sent Events),
 * against a real daemon and worker:
 *  - test_event_stream_auth: no token 401, a bad token 401 (header, query
 *    or cookie), a worker token 403, an unknown query key 400; a read
 *    token in the header, ?token= or the ibpt_token cookie is let in;
 *  - test_event_stream_sequence: the stream starts with the current state
 *    and `ready`; a job submitted with no worker is `queued`, a worker that
 *    connects is a `worker` event, the job goes `running`, `progress`
 *    events carry increasing counts, then `done` with the final counts;
 *    the worker leaving is `worker_left`; event ids increase;
 *  - test_event_stream_slow_reader: a client that never reads is dropped
 *    (its connection closed) while another client keeps getting every
 *    event and the API keeps answering;
 *  - test_event_stream_groups: an animation is `group` events (its
 *    progress, ETA and group actions), `group_removed` once deleted;
 *  - test_event_stream_client_cap: the 65th stream at once is a 503;
 *  - test_event_stream_shutdown: SIGTERM with streams open exits 0 and
 *    ends them;
 *  - test_web_page_served: the status page's files, typed, with ETags.
 */
#include <ctype.h>
#include <errno.h>
#include <pthread.h>
#include <stdatomic.h>

#include "farm_util.h"
#include "test_util.h"

static char g_dir[256], g_daemon_bin[512], g_worker_bin[512], g_auth[300], g_wtoken_file[400];
static char g_admin[128], g_reader[128], g_worker_token[128];

/* ---- a stream read on a thread ---- */

typedef struct {
  pthread_t th;
  char url[700];
  char header[300]; /* extra request header, or "" */
  pthread_mutex_t mu;
  farm_buf_t buf;
  atomic_int stop; /* read by the stream's thread (an atomic, not volatile: TSan) */
  long status;
  int done;
} stream_t;

static size_t stream_write(char *p, size_t s, size_t n, void *u) {
  stream_t *st = u;
  if (st->stop) return 0;
  pthread_mutex_lock(&st->mu);
  size_t r = farm_collect(p, s, n, &st->buf);
  pthread_mutex_unlock(&st->mu);
  return r;
}

static int stream_progress(void *u, curl_off_t a, curl_off_t b, curl_off_t c, curl_off_t d) {
  (void)a, (void)b, (void)c, (void)d;
  return ((stream_t *)u)->stop;
}

static void *stream_run(void *arg) {
  stream_t *st = arg;
  CURL *c = curl_easy_init();
  struct curl_slist *h = NULL;
  if (st->header[0]) h = curl_slist_append(h, st->header);
  curl_easy_setopt(c, CURLOPT_URL, st->url);
  if (h) curl_easy_setopt(c, CURLOPT_HTTPHEADER, h);
  curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, stream_write);
  curl_easy_setopt(c, CURLOPT_WRITEDATA, st);
  curl_easy_setopt(c, CURLOPT_NOPROGRESS, 0L);
  curl_easy_setopt(c, CURLOPT_XFERINFOFUNCTION, stream_progress);
  curl_easy_setopt(c, CURLOPT_XFERINFODATA, st);
  curl_easy_perform(c);
  long status = 0;
  curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &status);
  curl_slist_free_all(h);
  curl_easy_cleanup(c);
  pthread_mutex_lock(&st->mu);
  st->status = status;
  st->done = 1;
  pthread_mutex_unlock(&st->mu);
  return NULL;
}

/* Opens the stream of daemon `http` with `query` and `header`. */
static stream_t *stream_open(const char *http, const char *query, const char *header) {
  stream_t *st = calloc(1, sizeof(*st));
  snprintf(st->url, sizeof(st->url), "http://%s/api/v1/events%s", http, query);
  snprintf(st->header, sizeof(st->header), "%s", header);
  pthread_mutex_init(&st->mu, NULL);
  pthread_create(&st->th, NULL, stream_run, st);
  return st;
}

/* Whether the stream's transfer ended (read under its lock). */
static int stream_done(stream_t *st) {
  pthread_mutex_lock(&st->mu);
  int done = st->done;
  pthread_mutex_unlock(&st->mu);
  return done;
}

static void stream_close(stream_t *st) {
  st->stop = 1;
  pthread_join(st->th, NULL);
  pthread_mutex_destroy(&st->mu);
  free(st->buf.data);
  free(st);
}

/* One parsed event. */
typedef struct {
  unsigned long long id;
  char type[32];
  cJSON *data;
} event_t;

typedef struct {
  event_t *e;
  int n;
} events_t;

static void events_free(events_t *ev) {
  for (int i = 0; i < ev->n; i++) cJSON_Delete(ev->e[i].data);
  free(ev->e);
  ev->e = NULL;
  ev->n = 0;
}

/* Parses every complete event received so far (comments and `retry:`
 * lines skipped); each data line must be JSON. */
static void stream_events(stream_t *st, events_t *ev) {
  events_free(ev);
  pthread_mutex_lock(&st->mu);
  char *copy = st->buf.data ? strdup(st->buf.data) : strdup("");
  pthread_mutex_unlock(&st->mu);
  char *p = copy, *end;
  while ((end = strstr(p, "\n\n")) != NULL) {
    *end = '\0';
    event_t e = {0};
    int has = 0;
    for (char *line = strtok(p, "\n"); line; line = strtok(NULL, "\n")) {
      if (!strncmp(line, "id: ", 4)) e.id = strtoull(line + 4, NULL, 10);
      else if (!strncmp(line, "event: ", 7)) snprintf(e.type, sizeof(e.type), "%s", line + 7);
      else if (!strncmp(line, "data: ", 6)) {
        e.data = cJSON_Parse(line + 6);
        ASSERT(e.data != NULL);
        has = 1;
      }
    }
    if (has) {
      ev->e = realloc(ev->e, sizeof(event_t) * (size_t)(ev->n + 1));
      ev->e[ev->n++] = e;
    }
    p = end + 2;
  }
  free(copy);
}

/* Index of the first event at or after `from` of `type` whose data has
 * "id" == id (NULL: any) and, when `jstate` is set, "state" == jstate; -1. */
static int find_event(const events_t *ev, int from, const char *type, const char *id, const char *jstate) {
  for (int i = from < 0 ? 0 : from; i < ev->n; i++) {
    if (strcmp(ev->e[i].type, type)) continue;
    if (id && strcmp(farm_str(ev->e[i].data, "id"), id)) continue;
    if (jstate && strcmp(farm_str(ev->e[i].data, "state"), jstate)) continue;
    return i;
  }
  return -1;
}

/* Waits up to `timeout` s for such an event; its index, or aborts. */
static int wait_event(stream_t *st, events_t *ev, int from, const char *type, const char *id, const char *jstate,
                      double timeout) {
  double t0 = farm_now();
  for (;;) {
    stream_events(st, ev);
    int i = find_event(ev, from, type, id, jstate);
    if (i >= 0) return i;
    if (farm_now() - t0 > timeout) {
      fprintf(stderr, "no %s event (id %s, state %s) within %.0f s; %d events:\n", type, id ? id : "*",
              jstate ? jstate : "*", timeout, ev->n);
      for (int k = 0; k < ev->n; k++) {
        char *s = cJSON_PrintUnformatted(ev->e[k].data);
        fprintf(stderr, "  %s %.160s\n", ev->e[k].type, s);
        free(s);
      }
      abort();
    }
    usleep(50000);
  }
}

/* Opens a stream and waits for its `ready`, again while the daemon
 * answers 503 (streams closed just before are let go at its next tick). */
static stream_t *stream_ready(const char *http, const char *query, const char *header, events_t *ev) {
  double t0 = farm_now();
  for (;;) {
    stream_t *st = stream_open(http, query, header);
    for (;;) {
      stream_events(st, ev);
      if (find_event(ev, 0, "ready", NULL, NULL) >= 0) return st;
      pthread_mutex_lock(&st->mu);
      int done = st->done;
      long status = st->status;
      pthread_mutex_unlock(&st->mu);
      if (done) {
        ASSERT_EQ_INT(status, 503);
        break;
      }
      ASSERT(farm_now() - t0 < 60);
      usleep(50000);
    }
    stream_close(st);
    ASSERT(farm_now() - t0 < 60);
    usleep(300000);
  }
}

/* ---- the farm ---- */

static int start_daemon(const char *name, daemon_proc_t *d) {
  char data[400], log[400];
  snprintf(data, sizeof(data), "%s/%s", g_dir, name);
  snprintf(log, sizeof(log), "%s/%s.log", g_dir, name);
  char *args[] = {g_daemon_bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", data,
                  "--auth", g_auth, "--rate-limit", "0", NULL};
  return farm_start_daemon_argv(g_daemon_bin, log, args, d);
}

static pid_t start_worker(const char *addr, const char *name) {
  char log[400];
  snprintf(log, sizeof(log), "%s/%s.log", g_dir, name);
  pid_t pid = fork();
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    int lf = open(log, O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (lf >= 0) {
      dup2(lf, 1);
      dup2(lf, 2);
    }
    setenv("POCL_DEVICES", "pthread", 1);
    farm_child_env();
    execl(g_worker_bin, g_worker_bin, "--connect", addr, "--devices", "0", "--name", name, "--token-file",
          g_wtoken_file, (char *)NULL);
    _exit(127);
  }
  return pid;
}

static char *submit_job(const char *http, const char *query) {
  char path[1024], url[1200];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  farm_buf_t scene, out;
  ASSERT_EQ_INT(farm_read_file(path, &scene), 0);
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?%s", http, query);
  long st = farm_http("POST", url, "application/json", scene.data, scene.len, &out);
  if (st != 201) fprintf(stderr, "submit ?%s: %ld %s\n", query, st, out.data ? out.data : "");
  ASSERT_EQ_INT(st, 201);
  cJSON *j = cJSON_Parse(out.data);
  ASSERT(j != NULL);
  char *id = strdup(farm_str(j, "id"));
  cJSON_Delete(j);
  free(out.data);
  free(scene.data);
  return id;
}

/* Status of a plain GET of the stream that the daemon answers at once
 * (refusals): with `query` and one `header` line. */
static long refused_status(const char *http, const char *query, const char *header) {
  stream_t *st = stream_open(http, query, header);
  double t0 = farm_now();
  while (!stream_done(st) && farm_now() - t0 <= 30) usleep(20000);
  pthread_mutex_lock(&st->mu);
  long status = st->done ? st->status : 200;
  pthread_mutex_unlock(&st->mu);
  stream_close(st);
  return status;
}

static void test_event_stream_auth(daemon_proc_t *d) {
  char h[300], q[300];
  ASSERT_EQ_INT(refused_status(d->http, "", ""), 401);
  ASSERT_EQ_INT(refused_status(d->http, "?token=0123456789abcdef", ""), 401);
  ASSERT_EQ_INT(refused_status(d->http, "", "Authorization: Bearer nope"), 401);
  ASSERT_EQ_INT(refused_status(d->http, "", "Cookie: ibpt_token=nope"), 401);
  snprintf(h, sizeof(h), "Authorization: Bearer %s", g_worker_token);
  ASSERT_EQ_INT(refused_status(d->http, "", h), 403);
  snprintf(q, sizeof(q), "?token=%s", g_worker_token);
  ASSERT_EQ_INT(refused_status(d->http, q, ""), 403);
  snprintf(q, sizeof(q), "?token=%s&since=1", g_reader);
  ASSERT_EQ_INT(refused_status(d->http, q, ""), 400);
  /* Let in: the header, the query, the cookie (among others). */
  const char *ways[3][2];
  char qa[300], hb[300], hc[400];
  snprintf(qa, sizeof(qa), "?token=%s", g_reader);
  snprintf(hb, sizeof(hb), "Authorization: Bearer %s", g_reader);
  snprintf(hc, sizeof(hc), "Cookie: theme=dark; ibpt_token=%s; x=1", g_reader);
  ways[0][0] = qa, ways[0][1] = "";
  ways[1][0] = "", ways[1][1] = hb;
  ways[2][0] = "", ways[2][1] = hc;
  for (int i = 0; i < 3; i++) {
    stream_t *st = stream_open(d->http, ways[i][0], ways[i][1]);
    events_t ev = {0};
    wait_event(st, &ev, 0, "ready", NULL, NULL, 60);
    events_free(&ev);
    stream_close(st);
  }
  printf("auth: 401 without or with a bad token, 403 for a worker token, 400 for an unknown key; "
         "header, ?token= and cookie let in\n");
}

/* The progress events of job `id` between indices `running` and `done`
 * (each checked: counts never going back, the one progress figure below
 * 1, an ETA, running); their number, the first and last counts. */
static int count_progress(const events_t *ev, const char *id, int running, int done, double *first, double *last) {
  double prev = -1;
  int progress = 0;
  *first = *last = -1;
  for (int i = running + 1; i < done; i++) {
    if (strcmp(ev->e[i].type, "progress") || strcmp(farm_str(ev->e[i].data, "id"), id)) continue;
    double n = farm_num(ev->e[i].data, "spp_pt") + farm_num(ev->e[i].data, "spp_lt");
    ASSERT(n >= prev);
    /* The one progress figure and what the job waits for come with it
     * (a time-limited job: an ETA from its limit, progress below 1). */
    ASSERT(farm_num(ev->e[i].data, "progress") > 0 && farm_num(ev->e[i].data, "progress") < 1);
    ASSERT(cJSON_IsNumber(cJSON_GetObjectItemCaseSensitive(ev->e[i].data, "eta_s")));
    ASSERT(cJSON_IsNull(cJSON_GetObjectItemCaseSensitive(ev->e[i].data, "waiting_for")));
    ASSERT_EQ_INT(strcmp(farm_str(ev->e[i].data, "state"), "running"), 0);
    if (*first < 0) *first = n;
    *last = prev = n;
    progress++;
  }
  return progress;
}

static void test_event_stream_sequence(daemon_proc_t *d) {
  char hdr[300];
  snprintf(hdr, sizeof(hdr), "Authorization: Bearer %s", g_reader);
  stream_t *st = stream_open(d->http, "", hdr);
  events_t ev = {0};
  int ready = wait_event(st, &ev, 0, "ready", NULL, NULL, 60);
  /* No worker yet: the job waits. A time limit makes it run long enough
   * for several results whatever the machine's speed (assignments are
   * sized to take seconds: on a loaded machine 6 s once gave only two). */
  char *id = submit_job(d->http, "width=48&height=36&spp=100000&time=12&name=events");
  int queued = wait_event(st, &ev, ready, "job", id, "queued", 60);
  ASSERT_EQ_INT(strcmp(farm_str(ev.e[queued].data, "waiting_for"), "workers"), 0);
  pid_t w = start_worker(d->workers, "ev-worker");
  int joined = wait_event(st, &ev, queued, "worker", NULL, NULL, 300);
  ASSERT_EQ_INT(strcmp(farm_str(ev.e[joined].data, "name"), "ev-worker"), 0);
  char wid[32];
  snprintf(wid, sizeof(wid), "%s", farm_str(ev.e[joined].data, "id"));
  int running = wait_event(st, &ev, queued, "job", id, "running", 300);
  int done = wait_event(st, &ev, running, "job", id, "done", 180);
  /* Progress between running and done: at least two, counts never going
   * back, the last ahead of the first, none beyond the final counts. A
   * machine slow enough to hand in fewer results in the limit is given a
   * job with a limit four times longer (the worker connected). */
  double first = -1, last = -1, final_n = 0;
  int progress = count_progress(&ev, id, running, done, &first, &last);
  for (int tries = 0, limit = 48; progress < 2; tries++, limit *= 4) {
    ASSERT(tries < 2);
    printf("sequence: %d progress events of job %s; again with time=%d\n", progress, id, limit);
    char q[200];
    snprintf(q, sizeof(q), "width=48&height=36&spp=100000&time=%d&name=events-longer", limit);
    char *id2 = submit_job(d->http, q);
    int r2 = wait_event(st, &ev, done, "job", id2, "running", 120);
    int d2 = wait_event(st, &ev, r2, "job", id2, "done", 3 * limit + 180);
    progress = count_progress(&ev, id2, r2, d2, &first, &last);
    final_n = farm_num(ev.e[d2].data, "spp_pt") + farm_num(ev.e[d2].data, "spp_lt");
    done = d2;
    free(id2);
  }
  if (final_n == 0) final_n = farm_num(ev.e[done].data, "spp_pt") + farm_num(ev.e[done].data, "spp_lt");
  printf("sequence: queued, worker joined, running, %d progress events (%.0f -> %.0f spp), done at %.0f\n",
         progress, first, last, final_n);
  ASSERT(progress >= 2);
  ASSERT(last > first);
  ASSERT(final_n >= last);
  /* A finished job offers only continue and delete; a running one offered cancel. */
  char *done_acts = cJSON_PrintUnformatted(cJSON_GetObjectItemCaseSensitive(ev.e[done].data, "actions"));
  ASSERT_EQ_INT(strcmp(done_acts, "[\"continue\",\"delete\"]"), 0);
  free(done_acts);
  char *acts = cJSON_PrintUnformatted(cJSON_GetObjectItemCaseSensitive(ev.e[running].data, "actions"));
  ASSERT_STR_CONTAINS(acts, "\"cancel\"");
  free(acts);
  ASSERT_EQ_INT(farm_stop(w, SIGTERM), 0);
  wait_event(st, &ev, done, "worker_left", wid, NULL, 60);
  for (int i = 1; i < ev.n; i++) ASSERT(ev.e[i].id > ev.e[i - 1].id);
  /* A second client gets the current state first. */
  stream_t *st2 = stream_open(d->http, "", hdr);
  events_t ev2 = {0};
  int r2 = wait_event(st2, &ev2, 0, "ready", NULL, NULL, 60);
  int snap = find_event(&ev2, 0, "job", id, "done");
  ASSERT(snap >= 0 && snap < r2);
  ASSERT(ev2.e[0].id > ev.e[ev.n - 1].id);
  events_free(&ev2);
  stream_close(st2);
  events_free(&ev);
  stream_close(st);
  free(id);
}

/* Class: an animation had no row of its own on the page (its actions went
 * per frame): the stream carries it as `group` events, the animation as
 * GET /api/v1/jobs/GROUP shows it (progress, ETA, frames, the group
 * actions), in a new client's snapshot too, again when a frame changes,
 * and `group_removed` once its frames are gone. */
static void test_event_stream_groups(daemon_proc_t *d) {
  char hdr[300];
  snprintf(hdr, sizeof(hdr), "Authorization: Bearer %s", g_reader);
  events_t ev = {0};
  stream_t *st = stream_ready(d->http, "", hdr, &ev);
  int from = ev.n;
  char *gid = submit_job(d->http, "width=16&height=16&spp=4&frames=1..2&require=nobody-has-this&name=anim");
  int g = wait_event(st, &ev, from, "group", gid, "queued", 60);
  const cJSON *e = ev.e[g].data;
  ASSERT_EQ_INT(strcmp(farm_str(e, "kind"), "animation"), 0);
  ASSERT_EQ_INT((int)farm_num(e, "frames_total"), 2);
  ASSERT_EQ_INT((int)farm_num(e, "progress"), 0);
  ASSERT(cJSON_IsNull(cJSON_GetObjectItemCaseSensitive(e, "eta_s")));
  char *acts = cJSON_PrintUnformatted(cJSON_GetObjectItemCaseSensitive(e, "actions"));
  ASSERT_EQ_INT(strcmp(acts, "[\"cancel\",\"pause\",\"priority\",\"delete\"]"), 0);
  free(acts);
  /* A group action: the row follows its frames. */
  ASSERT_EQ_INT(farm_job_action(d->http, gid, "pause", NULL), 200);
  int p = wait_event(st, &ev, g, "group", gid, "paused", 60);
  acts = cJSON_PrintUnformatted(cJSON_GetObjectItemCaseSensitive(ev.e[p].data, "actions"));
  ASSERT_STR_CONTAINS(acts, "\"resume\"");
  free(acts);
  /* A new client: the group in its snapshot, before `ready`. */
  events_t ev2 = {0};
  stream_t *st2 = stream_ready(d->http, "", hdr, &ev2);
  int snap = find_event(&ev2, 0, "group", gid, "paused"), ready = find_event(&ev2, 0, "ready", NULL, NULL);
  ASSERT(snap >= 0 && snap < ready);
  events_free(&ev2);
  stream_close(st2);
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s", d->http, gid);
  farm_buf_t b;
  long del = farm_http("DELETE", url, NULL, NULL, 0, &b);
  free(b.data);
  ASSERT(del == 204 || del == 202);
  wait_event(st, &ev, p, "group_removed", gid, NULL, 60);
  printf("groups: an animation's group event (queued, 2 frames, its actions), paused by its group action, in a new "
         "client's snapshot, group_removed once deleted\n");
  events_free(&ev);
  stream_close(st);
  free(gid);
}

static int log_has(const char *name, const char *what) {
  char path[400];
  snprintf(path, sizeof(path), "%s/%s.log", g_dir, name);
  farm_buf_t b;
  if (farm_read_file(path, &b) != 0) return 0;
  int has = b.data && strstr(b.data, what) != NULL;
  free(b.data);
  return has;
}

/* A raw connection asking for the stream, with a small receive buffer. */
/* A raw stream from the loopback address 127.0.0.`src` (0: the default
 * source), so that a test can open more streams than the daemon lets one
 * client address hold connections. */
static int raw_stream_from(const char *http, int rcvbuf, int src) {
  int fd;
  if (src == 0) {
    fd = farm_connect_ex(http, 30, rcvbuf);
  } else {
    char host[64];
    const char *colon = strrchr(http, ':');
    snprintf(host, sizeof(host), "%.*s", (int)(colon - http), http);
    struct sockaddr_in sa, me;
    memset(&sa, 0, sizeof(sa));
    sa.sin_family = AF_INET;
    sa.sin_port = htons((uint16_t)atoi(colon + 1));
    inet_pton(AF_INET, host, &sa.sin_addr);
    memset(&me, 0, sizeof(me));
    me.sin_family = AF_INET;
    me.sin_addr.s_addr = htonl(0x7f000000u | (uint32_t)src);
    fd = socket(AF_INET, SOCK_STREAM, 0);
    struct timeval tv = {30, 0};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    if (bind(fd, (struct sockaddr *)&me, sizeof(me)) != 0 || connect(fd, (struct sockaddr *)&sa, sizeof(sa)) != 0) {
      close(fd);
      fd = -1;
    }
  }
  ASSERT(fd >= 0);
  char req[512];
  int n = snprintf(req, sizeof(req), "GET /api/v1/events?token=%s HTTP/1.1\r\nHost: x\r\n\r\n", g_reader);
  ASSERT_EQ_INT(write(fd, req, (size_t)n), n);
  return fd;
}

static int raw_stream(const char *http, int rcvbuf) {
  int fd = farm_connect_ex(http, 30, rcvbuf);
  ASSERT(fd >= 0);
  char req[512];
  int n = snprintf(req, sizeof(req), "GET /api/v1/events?token=%s HTTP/1.1\r\nHost: x\r\n\r\n", g_reader);
  ASSERT_EQ_INT(write(fd, req, (size_t)n), n);
  return fd;
}

static void test_event_stream_slow_reader(daemon_proc_t *d, const char *log) {
  char hdr[300];
  snprintf(hdr, sizeof(hdr), "Authorization: Bearer %s", g_reader);
  events_t ev = {0};
  stream_t *st = stream_ready(d->http, "", hdr, &ev);
  int slow = raw_stream(d->http, 2048);
  /* Events by the hundred (each job is two: queued and cancelled), until
   * the daemon has dropped the reader that never reads. */
  char *last = NULL;
  int jobs = 0;
  double t0 = farm_now();
  while (!log_has(log, "dropped a slow event-stream client") && jobs < 900 && farm_now() - t0 < 240) {
    free(last);
    last = submit_job(d->http, "width=8&height=8&name=slow-reader-filler-with-a-long-name-to-weigh-more");
    char url[300];
    snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/cancel", d->http, last);
    farm_buf_t b;
    ASSERT_EQ_INT(farm_http("POST", url, NULL, NULL, 0, &b), 200);
    free(b.data);
    jobs++;
  }
  printf("slow reader: dropped after %d jobs (%d events) in %.1f s\n", jobs, 2 * jobs, farm_now() - t0);
  ASSERT(log_has(log, "dropped a slow event-stream client"));
  /* The reader that reads got everything, to the last cancel. */
  wait_event(st, &ev, 0, "job", last, "cancelled", 60);
  /* The dropped one's connection ends (EOF or a reset) once drained. */
  char buf[65536];
  ssize_t r;
  size_t total = 0;
  while ((r = read(slow, buf, sizeof(buf))) > 0) total += (size_t)r;
  ASSERT(r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK));
  printf("slow reader: its connection ended after %zu bytes\n", total);
  close(slow);
  /* The API still answers. */
  cJSON *j = farm_get_json(d->http, "/api/v1/workers");
  ASSERT(j != NULL);
  cJSON_Delete(j);
  free(last);
  events_free(&ev);
  stream_close(st);
}

/* Opens CAP + 1 raw streams; returns how many of the first CAP were let
 * in (200) and sets *last to whether the one after was refused (503). */
static int open_streams(daemon_proc_t *d, int *fds, int cap, int *last) {
  char line[64];
  int ok = 0;
  for (int i = 0; i <= cap; i++) {
    /* From 127.0.0.2, .3, ...: 16 streams per address, under the daemon's
     * cap of connections per client address. */
    fds[i] = raw_stream_from(d->http, 0, 2 + i / 16);
    ssize_t n = read(fds[i], line, 12);
    line[n > 0 ? n : 0] = '\0';
    if (i < cap) ok += strstr(line, " 200") != NULL;
    else *last = strstr(line, " 503") != NULL;
  }
  return ok;
}

static void test_event_stream_client_cap(daemon_proc_t *d) {
  enum { CAP = 64 };
  int fds[CAP + 1], ok = 0, last = 0;
  /* Streams closed just before are let go at the daemon's next tick. */
  double t0 = farm_now();
  do {
    if (ok) usleep(500000);
    ok = open_streams(d, fds, CAP, &last);
    for (int i = 0; i <= CAP; i++) close(fds[i]);
  } while (ok < CAP && farm_now() - t0 < 60);
  ASSERT_EQ_INT(ok, CAP);
  ASSERT(last);
  printf("client cap: %d streams at once, the next one 503\n", CAP);
}

/* Response headers of a GET of `path` (with an If-None-Match when `etag`
 * is set): the status; the headers in *hdrs (caller frees). */
static long get_headers(const char *http, const char *path, const char *etag, farm_buf_t *hdrs, farm_buf_t *body) {
  char url[300], inm[200];
  snprintf(url, sizeof(url), "http://%s%s", http, path);
  CURL *c = curl_easy_init();
  struct curl_slist *h = NULL;
  if (etag) {
    snprintf(inm, sizeof(inm), "If-None-Match: %s", etag);
    h = curl_slist_append(h, inm);
  }
  memset(hdrs, 0, sizeof(*hdrs));
  memset(body, 0, sizeof(*body));
  curl_easy_setopt(c, CURLOPT_URL, url);
  if (h) curl_easy_setopt(c, CURLOPT_HTTPHEADER, h);
  curl_easy_setopt(c, CURLOPT_HEADERFUNCTION, farm_collect);
  curl_easy_setopt(c, CURLOPT_HEADERDATA, hdrs);
  curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, farm_collect);
  curl_easy_setopt(c, CURLOPT_WRITEDATA, body);
  curl_easy_setopt(c, CURLOPT_TIMEOUT, 60L);
  long status = -1;
  if (curl_easy_perform(c) == CURLE_OK) curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &status);
  curl_slist_free_all(h);
  curl_easy_cleanup(c);
  return status;
}

/* test_web_page_served: / and its files without a token, each with its
 * Content-Type, an ETag (304 when it matches), no-cache, a CSP that allows
 * only the daemon itself; nothing from elsewhere in the HTML; the API
 * still wants a token. */
static void test_web_page_served(daemon_proc_t *d) {
  static const struct {
    const char *path, *ctype;
  } files[] = {{"/", "text/html; charset=utf-8"},
               {"/index.html", "text/html; charset=utf-8"},
               {"/app.js", "text/javascript; charset=utf-8"},
               {"/style.css", "text/css; charset=utf-8"}};
  const char *saved = g_farm_token;
  g_farm_token = NULL;
  for (size_t i = 0; i < sizeof(files) / sizeof(files[0]); i++) {
    farm_buf_t h, b;
    ASSERT_EQ_INT(get_headers(d->http, files[i].path, NULL, &h, &b), 200);
    char want[128];
    snprintf(want, sizeof(want), "content-type: %s\r\n", files[i].ctype);
    for (char *p = h.data; *p; p++) *p = (char)tolower((unsigned char)*p);
    ASSERT_STR_CONTAINS(h.data, want);
    ASSERT_STR_CONTAINS(h.data, "cache-control: no-cache\r\n");
    ASSERT_STR_CONTAINS(h.data, "content-security-policy: default-src 'self'");
    char *e = strstr(h.data, "etag: ");
    ASSERT(e != NULL);
    char etag[64];
    snprintf(etag, sizeof(etag), "%.*s", (int)strcspn(e + 6, "\r\n"), e + 6);
    ASSERT(b.len > 100);
    if (i == 0) {
      ASSERT_STR_CONTAINS(b.data, "<script src=\"/app.js\"");
      ASSERT(strstr(b.data, "http://") == NULL && strstr(b.data, "https://") == NULL);
    }
    free(h.data);
    free(b.data);
    ASSERT_EQ_INT(get_headers(d->http, files[i].path, etag, &h, &b), 304);
    free(h.data);
    free(b.data);
  }
  farm_buf_t h, b;
  ASSERT_EQ_INT(get_headers(d->http, "/nope.js", NULL, &h, &b), 401);
  free(h.data);
  free(b.data);
  ASSERT_EQ_INT(get_headers(d->http, "/api/v1/jobs", NULL, &h, &b), 401);
  free(h.data);
  free(b.data);
  g_farm_token = saved;
  printf("web page: /, app.js, style.css without a token, typed, ETag and 304, no-cache, CSP self\n");
}

int main(int argc, char **argv) {
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  if (argc != 3) {
    fprintf(stderr, "usage: test_events DAEMON WORKER\n");
    return 2;
  }
  snprintf(g_daemon_bin, sizeof(g_daemon_bin), "%s", argv[1]);
  snprintf(g_worker_bin, sizeof(g_worker_bin), "%s", argv[2]);
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-test-events-XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);
  curl_global_init(CURL_GLOBAL_ALL);
  snprintf(g_auth, sizeof(g_auth), "%s/auth.json", g_dir);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "admin", "admin", g_auth, g_admin), 0);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "reader", "read", g_auth, g_reader), 0);
  ASSERT_EQ_INT(farm_new_token(g_daemon_bin, "workers", "worker", g_auth, g_worker_token), 0);
  snprintf(g_wtoken_file, sizeof(g_wtoken_file), "%s/worker.token", g_dir);
  FILE *f = fopen(g_wtoken_file, "w");
  ASSERT(f != NULL);
  fprintf(f, "%s\n", g_worker_token);
  fclose(f);
  g_farm_token = g_admin;

  const char *only = getenv("IBPT_TEST_ONLY");
#define WANT(name) (!only || !*only || strstr(#name, only))
  daemon_proc_t d;
  ASSERT_EQ_INT(start_daemon("main", &d), 0);
  if (WANT(test_web_page_served)) test_web_page_served(&d);
  if (WANT(test_event_stream_auth)) test_event_stream_auth(&d);
  if (WANT(test_event_stream_sequence)) test_event_stream_sequence(&d);
  if (WANT(test_event_stream_groups)) test_event_stream_groups(&d);
  if (WANT(test_event_stream_client_cap)) test_event_stream_client_cap(&d);
  if (WANT(test_event_stream_slow_reader)) test_event_stream_slow_reader(&d, "main");
  /* test_event_stream_shutdown: streams open, SIGTERM, exit 0, streams end. */
  char hdr[300];
  snprintf(hdr, sizeof(hdr), "Authorization: Bearer %s", g_reader);
  events_t ev = {0};
  stream_t *st = stream_ready(d.http, "", hdr, &ev);
  ASSERT_EQ_INT(farm_stop(d.pid, SIGTERM), 0);
  double t0 = farm_now();
  while (!stream_done(st) && farm_now() - t0 < 30) usleep(50000);
  ASSERT(stream_done(st));
  events_free(&ev);
  stream_close(st);
  printf("shutdown: exit 0 with a stream open, the stream ended\n");

  curl_global_cleanup();
  char rm[400];
  snprintf(rm, sizeof(rm), "rm -rf '%s'", g_dir);
  if (system(rm) != 0) fprintf(stderr, "could not remove %s\n", g_dir);
  printf("test_events: all passed\n");
  return 0;
}
