/*
 * Test helpers for the farm: real daemon and worker processes on 127.0.0.1
 * with ports chosen at run time, HTTP through libcurl, raw worker-port
 * connections for protocol edge cases.
 */
#ifndef IBPT_TEST_FARM_UTIL_H
#define IBPT_TEST_FARM_UTIL_H

#include <arpa/inet.h>
#include <curl/curl.h>
#include <dirent.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <cjson/cJSON.h>

typedef struct {
  pid_t pid;
  char http[64];    /* host:port */
  char workers[64]; /* host:port */
} daemon_proc_t;

static inline double farm_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/*
 * ThreadSanitizer in the processes a test starts (tests/CMakeLists.txt):
 * IBPT_CHILD_TSAN_OPTIONS has them go on after a report and exit 66 at
 * the end, and their reports (theirs and their own children's, the
 * import children) are written to files under IBPT_CHILD_SANITIZER_LOG,
 * in a folder of this test process: a report of a process the test
 * killed with SIGKILL, or whose exit status it does not look at, still
 * fails the test when it exits (farm_sanitizer_check).
 */
static inline void farm_sanitizer_dir(pid_t test, char *out, size_t cap) {
  const char *root = getenv("IBPT_CHILD_SANITIZER_LOG");
  if (!root || !*root) {
    out[0] = '\0';
    return;
  }
  snprintf(out, cap, "%s/test-%ld", root, (long)test);
}

/* Prints every report under this test's folder; returns how many. */
static inline int farm_sanitizer_reports(void) {
  char dir[600];
  farm_sanitizer_dir(getpid(), dir, sizeof(dir));
  DIR *dd = dir[0] ? opendir(dir) : NULL;
  if (!dd) return 0;
  int n = 0;
  for (struct dirent *e; (e = readdir(dd)) != NULL;) {
    if (e->d_name[0] == '.') continue;
    char path[1200], line[1024];
    snprintf(path, sizeof(path), "%s/%s", dir, e->d_name);
    FILE *f = fopen(path, "r");
    if (!f) continue;
    fprintf(stderr, "---- sanitizer report of a started process (%s):\n", path);
    while (fgets(line, sizeof(line), f)) fputs(line, stderr);
    fclose(f);
    n++;
  }
  closedir(dd);
  return n;
}

/* At the test's exit: a started process's report fails it (exit 66). */
static inline void farm_sanitizer_check(void) {
  if (farm_sanitizer_reports() > 0) {
    fprintf(stderr, "a process started by this test had sanitizer reports (above)\n");
    _exit(66);
  }
  char dir[600];
  farm_sanitizer_dir(getpid(), dir, sizeof(dir));
  if (dir[0]) rmdir(dir); /* empty: nothing to keep */
}

/* Before main(): this test's report folder, empty (a pid is reused). */
__attribute__((constructor)) static void farm_sanitizer_init(void) {
  char dir[600];
  farm_sanitizer_dir(getpid(), dir, sizeof(dir));
  if (!dir[0]) return;
  const char *root = getenv("IBPT_CHILD_SANITIZER_LOG");
  mkdir(root, 0755);
  mkdir(dir, 0755);
  DIR *dd = opendir(dir);
  if (dd) {
    for (struct dirent *e; (e = readdir(dd)) != NULL;) {
      char path[1200];
      snprintf(path, sizeof(path), "%s/%s", dir, e->d_name);
      if (e->d_name[0] != '.') unlink(path);
    }
    closedir(dd);
  }
  atexit(farm_sanitizer_check);
}

/* In a child about to exec a daemon or a worker: its sanitizer options
 * (leak checks on; the test executable's own are off; ThreadSanitizer's
 * reports into this test's folder). */
static inline void farm_child_env(void) {
  const char *asan = getenv("IBPT_CHILD_ASAN_OPTIONS");
  if (asan != NULL) setenv("ASAN_OPTIONS", asan, 1);
  const char *tsan = getenv("IBPT_CHILD_TSAN_OPTIONS");
  char dir[600], opts[2048];
  farm_sanitizer_dir(getppid(), dir, sizeof(dir));
  if (tsan != NULL) {
    snprintf(opts, sizeof(opts), "%s%s%s%s", tsan, dir[0] ? ":log_path=" : "", dir, dir[0] ? "/tsan" : "");
    setenv("TSAN_OPTIONS", opts, 1);
  }
}

/* Starts a daemon with the given arguments (argv[0] is `bin`, NULL at the
 * end); reads the ports from its first line; its log goes to `log`. */
static inline int farm_start_daemon_argv(const char *bin, const char *log, char *const *args,
                                         daemon_proc_t *d) {
  int fds[2];
  if (pipe(fds) != 0) return -1;
  pid_t pid = fork();
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL); /* a test that aborts leaves no daemon behind */
    dup2(fds[1], 1);
    close(fds[0]);
    close(fds[1]);
    int lf = open(log, O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (lf >= 0) dup2(lf, 2);
    farm_child_env();
    execv(bin, args);
    _exit(127);
  }
  close(fds[1]);
  char line[512];
  size_t n = 0;
  while (n < sizeof(line) - 1) {
    ssize_t r = read(fds[0], line + n, 1);
    if (r <= 0 || line[n] == '\n') break;
    n++;
  }
  line[n] = '\0';
  close(fds[0]);
  d->pid = pid;
  if (sscanf(line, "ibpt-daemon http %63s workers %63s", d->http, d->workers) != 2) {
    fprintf(stderr, "daemon's first line: \"%s\"\n", line);
    kill(pid, SIGKILL);
    waitpid(pid, NULL, 0);
    return -1;
  }
  return 0;
}

/* Starts a daemon on ports chosen by the kernel, checkpointing every half
 * second, with the token file `auth` (NULL: the daemon makes its own). */
static inline int farm_start_daemon(const char *bin, const char *data, const char *log,
                                    const char *auth, daemon_proc_t *d) {
  char *args[] = {(char *)bin, "--http", "127.0.0.1:0", "--workers", "127.0.0.1:0", "--data", (char *)data,
                  "--checkpoint", "0.5", auth ? "--auth" : NULL, (char *)auth, NULL};
  return farm_start_daemon_argv(bin, log, args, d);
}

/* Starts a worker with the given arguments (argv[0] is `bin`, NULL at the
 * end) on PoCL's two pthread devices; its output goes to `log`. */
static inline pid_t farm_start_worker_argv(const char *bin, const char *log, char *const *args) {
  pid_t pid = fork();
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL); /* nor a worker */
    int lf = open(log, O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (lf >= 0) {
      dup2(lf, 1);
      dup2(lf, 2);
    }
    setenv("POCL_DEVICES", "pthread pthread", 1);
    farm_child_env();
    execv(bin, args);
    _exit(127);
  }
  return pid;
}

/* Starts a worker on one PoCL device. */
static inline pid_t farm_start_worker(const char *bin, const char *workers_addr, const char *device,
                                      const char *name, const char *log) {
  char *args[] = {(char *)bin, "--connect", (char *)workers_addr, "--devices", (char *)device, "--name", (char *)name,
                  NULL};
  return farm_start_worker_argv(bin, log, args);
}

/* Waits up to `secs` for the process to exit (then kills it). Returns its
 * exit status (128 + N for signal N), or -1 if it had to be killed. */
static inline int farm_wait_exit(pid_t pid, double secs) {
  for (int i = 0; i < (int)(secs * 10); i++) {
    int st;
    if (waitpid(pid, &st, WNOHANG) == pid) {
      int code = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      if (code == 66) farm_sanitizer_reports(); /* ThreadSanitizer's exit code: say why */
      return code;
    }
    usleep(100000);
  }
  kill(pid, SIGKILL);
  waitpid(pid, NULL, 0);
  return -1;
}

/* Sends `sig` and waits up to 30 s for the process to exit (then kills
 * it). Returns its exit status, or -1 if it had to be killed. */
static inline int farm_stop(pid_t pid, int sig) {
  if (pid <= 0) return -1;
  kill(pid, sig);
  return farm_wait_exit(pid, 30);
}

typedef struct {
  char *data;
  size_t len;
} farm_buf_t;

/* The smallest power of two of at least `n` bytes. */
static inline size_t farm_pow2(size_t n) {
  size_t c = 64;
  while (c < n) c *= 2;
  return c;
}

/* libcurl's write callback: appends to the farm_buf_t `u`, which started
 * empty ({NULL, 0}) and grew only here, so that its allocation is
 * farm_pow2(len + 1). Growing by doubling keeps a large body linear: a
 * realloc per piece copied a 32 MiB EXR some 2000 times, minutes under
 * ASan (whose realloc always moves), past the request's timeout. */
static inline size_t farm_collect(char *p, size_t s, size_t n, void *u) {
  farm_buf_t *b = u;
  size_t add = s * n, cap = farm_pow2(b->len + add + 1);
  if (!b->data || cap > farm_pow2(b->len + 1)) {
    char *g = realloc(b->data, cap);
    if (!g) return 0;
    b->data = g;
  }
  memcpy(b->data + b->len, p, add);
  b->len += add;
  b->data[b->len] = '\0';
  return add;
}

/* The bearer token farm_http() sends, and the CA file it trusts for
 * https; NULL for none. */
static const char *g_farm_token;
static const char *g_farm_ca;

static inline size_t farm_retry_after(char *p, size_t s, size_t n, void *u) {
  if (s * n >= 12 && !strncasecmp(p, "Retry-After:", 12)) *(int *)u = 1;
  return s * n;
}

/* One HTTP request; returns the status (or -1) and the body in *out
 * (caller frees out->data); *retry_after (when not NULL) tells whether
 * the reply had a Retry-After header. */
static inline long farm_http_ex(const char *method, const char *url, const char *ctype, const void *body,
                                size_t body_len, farm_buf_t *out, int *retry_after) {
  CURL *c = curl_easy_init();
  out->data = NULL;
  out->len = 0;
  struct curl_slist *h = NULL;
  if (g_farm_token) {
    char hdr[400];
    snprintf(hdr, sizeof(hdr), "Authorization: Bearer %s", g_farm_token);
    h = curl_slist_append(h, hdr);
  }
  if (ctype) {
    char hdr[128];
    snprintf(hdr, sizeof(hdr), "Content-Type: %s", ctype);
    h = curl_slist_append(h, hdr);
  }
  curl_easy_setopt(c, CURLOPT_URL, url);
  curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, method);
  if (body) {
    curl_easy_setopt(c, CURLOPT_POSTFIELDS, body);
    curl_easy_setopt(c, CURLOPT_POSTFIELDSIZE_LARGE, (curl_off_t)body_len);
  }
  if (h) curl_easy_setopt(c, CURLOPT_HTTPHEADER, h);
  curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, farm_collect);
  curl_easy_setopt(c, CURLOPT_WRITEDATA, out);
  if (retry_after) {
    *retry_after = 0;
    curl_easy_setopt(c, CURLOPT_HEADERFUNCTION, farm_retry_after);
    curl_easy_setopt(c, CURLOPT_HEADERDATA, retry_after);
  }
  curl_easy_setopt(c, CURLOPT_TIMEOUT, 300L);
  if (g_farm_ca) curl_easy_setopt(c, CURLOPT_CAINFO, g_farm_ca);
  long status = -1;
  if (curl_easy_perform(c) == CURLE_OK) curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &status);
  curl_slist_free_all(h);
  curl_easy_cleanup(c);
  return status;
}

static inline long farm_http(const char *method, const char *url, const char *ctype, const void *body,
                             size_t body_len, farm_buf_t *out) {
  return farm_http_ex(method, url, ctype, body, body_len, out, NULL);
}

/* POSTs a scene JSON to /api/v1/jobs?QUERY on `http` (host:port); returns
 * the new job's id (malloc'ed), or NULL (the status and body printed). */
static inline char *farm_submit(const char *http, const void *body, size_t len, const char *query) {
  char url[1400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs?%s", http, query);
  farm_buf_t resp;
  long st = farm_http("POST", url, "application/json", body, len, &resp);
  if (st != 201) {
    fprintf(stderr, "submit: %ld %s\n", st, resp.data ? resp.data : "");
    free(resp.data);
    return NULL;
  }
  cJSON *j = cJSON_Parse(resp.data);
  free(resp.data);
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(j, "id");
  char *id = cJSON_IsString(v) ? strdup(v->valuestring) : NULL;
  cJSON_Delete(j);
  return id;
}

/* GET of a JSON document; NULL on any failure. */
static inline cJSON *farm_get_json(const char *http, const char *path) {
  char url[512];
  snprintf(url, sizeof(url), "http://%s%s", http, path);
  farm_buf_t b;
  long st = farm_http("GET", url, NULL, NULL, 0, &b);
  cJSON *j = st == 200 && b.data ? cJSON_Parse(b.data) : NULL;
  free(b.data);
  return j;
}

/* GET /api/v1/jobs/ID; NULL on any failure. */
static inline cJSON *farm_job_get(const char *http, const char *id) {
  char path[128];
  snprintf(path, sizeof(path), "/api/v1/jobs/%s", id);
  return farm_get_json(http, path);
}

static inline const char *farm_str(const cJSON *o, const char *key) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, key);
  return cJSON_IsString(v) ? v->valuestring : "";
}

static inline double farm_num(const cJSON *o, const char *key) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, key);
  return cJSON_IsNumber(v) ? v->valuedouble : -1;
}

/* GETs `url` until it answers 200 (for at most `secs`: a daemon may be
 * restarting) and writes the body to `path`. Returns the last status, or
 * -1 when the file cannot be written. */
static inline long farm_fetch_file(const char *url, const char *path, double secs) {
  farm_buf_t b = {0};
  long st = -1;
  for (double t0 = farm_now(); farm_now() - t0 < secs; usleep(100000)) {
    st = farm_http("GET", url, NULL, NULL, 0, &b);
    if (st == 200) break;
    free(b.data);
    b.data = NULL;
  }
  if (st != 200) return st;
  FILE *f = fopen(path, "wb");
  int ok = f && fwrite(b.data, 1, b.len, f) == b.len;
  if (f && fclose(f) != 0) ok = 0;
  free(b.data);
  return ok ? st : -1;
}

static inline int farm_read_file(const char *path, farm_buf_t *out) {
  FILE *f = fopen(path, "rb");
  out->data = NULL;
  out->len = 0;
  if (!f) return -1;
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  out->data = malloc((size_t)n + 1);
  out->len = fread(out->data, 1, (size_t)n, f);
  out->data[out->len] = '\0';
  fclose(f);
  return 0;
}

/* Whether the file `path` (a log another process writes) contains `needle`. */
static inline int farm_file_has(const char *path, const char *needle) {
  farm_buf_t b;
  if (farm_read_file(path, &b) != 0) return 0;
  int has = b.data && strstr(b.data, needle) != NULL;
  free(b.data);
  return has;
}

/* Waits up to `secs` until the file `path` contains `needle`: a line that
 * a daemon or worker logs once it acted, which can be after the request
 * that made it act was answered. Whether it came. */
static inline int farm_wait_file_has(const char *path, const char *needle, double secs) {
  for (double t0 = farm_now(); !farm_file_has(path, needle); usleep(100000))
    if (farm_now() - t0 > secs) return 0;
  return 1;
}

/* Appends one regular file to a ustar archive in *t (a bundle to submit). */
static inline void farm_tar_add(farm_buf_t *t, const char *name, const void *data, size_t len) {
  size_t blocks = 512 + (len + 511) / 512 * 512;
  t->data = realloc(t->data, t->len + blocks + 1024);
  if (!t->data) abort(); /* a test cannot go on without its bundle */
  unsigned char *h = (unsigned char *)t->data + t->len;
  memset(h, 0, blocks);
  snprintf((char *)h, 100, "%s", name);
  memcpy(h + 100, "0000644", 8);
  memcpy(h + 108, "0000000", 8);
  memcpy(h + 116, "0000000", 8);
  snprintf((char *)h + 124, 12, "%011o", (unsigned)len);
  memcpy(h + 136, "00000000000", 12);
  h[156] = '0';
  memcpy(h + 257, "ustar", 6);
  memcpy(h + 263, "00", 2);
  memset(h + 148, ' ', 8);
  unsigned sum = 0;
  for (int i = 0; i < 512; i++) sum += h[i];
  snprintf((char *)h + 148, 8, "%06o", sum);
  memcpy(h + 512, data, len);
  t->len += blocks;
  memset(t->data + t->len, 0, 1024); /* the end-of-archive blocks, until the next entry */
}

/* The value of the series `series` (name and labels, as written) in a
 * Prometheus text, or -1 when it is not there. */
static inline double farm_metric(const char *text, const char *series) {
  size_t n = strlen(series);
  for (const char *p = text; p && *p; p = strchr(p, '\n'), p = p ? p + 1 : NULL)
    if (!strncmp(p, series, n) && p[n] == ' ') return atof(p + n + 1);
  return -1;
}

/* The HOST:PORT of a worker's --metrics listener, read from its log
 * `path` (the line it writes once listening), within `secs`; 0, or -1. */
static inline int farm_worker_metrics_addr(const char *path, double secs, char addr[128]) {
  addr[0] = '\0';
  for (double t0 = farm_now(); !addr[0]; usleep(100000)) {
    farm_buf_t b;
    if (farm_read_file(path, &b) == 0 && b.data) {
      const char *m = strstr(b.data, "metrics on http://");
      if (m) sscanf(m + 18, "%127[0-9.:]", addr);
    }
    free(b.data);
    if (!addr[0] && farm_now() - t0 > secs) return -1;
  }
  return 0;
}

/* Waits up to `secs` until `path` is gone: the daemon removes a folder
 * off its loop, after the reply of the request that removed its job (a
 * deleted or forgotten job's, a refused submission's). Whether it is. */
static inline int farm_wait_gone(const char *path, double secs) {
  struct stat st;
  for (double t0 = farm_now(); stat(path, &st) == 0; usleep(100000))
    if (farm_now() - t0 > secs) return 0;
  return 1;
}

/* Connects to host:port over TCP with a receive timeout of `timeout_s`
 * and, when `rcvbuf` is not 0, that receive buffer (set before connecting,
 * so it bounds the window the peer sees); -1 on failure. */
static inline int farm_connect_ex(const char *addr, int timeout_s, int rcvbuf) {
  char host[64];
  const char *colon = strrchr(addr, ':');
  snprintf(host, sizeof(host), "%.*s", (int)(colon - addr), addr);
  struct sockaddr_in sa;
  memset(&sa, 0, sizeof(sa));
  sa.sin_family = AF_INET;
  sa.sin_port = htons((uint16_t)atoi(colon + 1));
  inet_pton(AF_INET, host, &sa.sin_addr);
  int fd = socket(AF_INET, SOCK_STREAM, 0);
  struct timeval tv = {timeout_s, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  if (rcvbuf) setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof(rcvbuf));
  if (connect(fd, (struct sockaddr *)&sa, sizeof(sa)) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

/* Connects to host:port over TCP with a 5 s receive timeout; -1 on failure. */
static inline int farm_connect(const char *addr) { return farm_connect_ex(addr, 5, 0); }

/* Reads until the peer closes or the timeout; returns bytes read. */
static inline size_t farm_read_all(int fd, char *buf, size_t cap) {
  size_t n = 0;
  while (n < cap) {
    ssize_t r = recv(fd, buf + n, cap - n, 0);
    if (r <= 0) break;
    n += (size_t)r;
  }
  return n;
}

/* Runs `ibpt-daemon token new NAME ROLE --auth FILE`; the token in out. */
static inline int farm_new_token(const char *bin, const char *name, const char *role, const char *file,
                                 char out[128]) {
  char cmd[1200];
  snprintf(cmd, sizeof(cmd), "'%s' token new '%s' '%s' --auth '%s' 2>/dev/null", bin, name, role, file);
  FILE *p = popen(cmd, "r");
  if (!p) return -1;
  int ok = fgets(out, 128, p) != NULL;
  int st = pclose(p);
  if (!ok || st != 0) return -1;
  out[strcspn(out, "\n")] = '\0';
  return strlen(out) == 64 ? 0 : -1;
}

/* Writes the token file `auth` with an admin token (into `admin`, sent
 * by farm_http() from now on) and a worker token (in IBPT_WORKER_TOKEN,
 * which the workers started later read). */
static inline int farm_auth_setup(const char *bin, const char *auth, char admin[128]) {
  char wtoken[128];
  if (farm_new_token(bin, "admin", "admin", auth, admin) != 0 ||
      farm_new_token(bin, "workers", "worker", auth, wtoken) != 0)
    return -1;
  setenv("IBPT_WORKER_TOKEN", wtoken, 1);
  g_farm_token = admin;
  return 0;
}

/* ---- a job's lifecycle over the API ---- */

/* POST /api/v1/jobs/ID/ACTION on `http`; the status, the reply in *out
 * (or NULL; the caller deletes it). */
static inline long farm_job_action(const char *http, const char *id, const char *action, cJSON **out) {
  char url[400];
  snprintf(url, sizeof(url), "http://%s/api/v1/jobs/%s/%s", http, id, action);
  farm_buf_t b;
  long st = farm_http("POST", url, NULL, NULL, 0, &b);
  if (out) *out = b.data ? cJSON_Parse(b.data) : NULL;
  free(b.data);
  return st;
}

/* Whether the job's "actions" list `action`. */
static inline int farm_has_action(const cJSON *job, const char *action) {
  const cJSON *a, *acts = cJSON_GetObjectItemCaseSensitive(job, "actions");
  cJSON_ArrayForEach(a, acts) if (cJSON_IsString(a) && !strcmp(a->valuestring, action)) return 1;
  return 0;
}

/* The job's JSON, waiting up to 60 s for the daemon to answer; NULL then. */
static inline cJSON *farm_job_get_wait(const char *http, const char *id) {
  for (int i = 0; i < 600; i++) {
    cJSON *j = farm_job_get(http, id);
    if (j) return j;
    usleep(100000);
  }
  fprintf(stderr, "the daemon at %s does not answer for job %s\n", http, id);
  return NULL;
}

/* Waits up to `secs` until `pred` holds for the job; its JSON, or NULL
 * (the daemon silent for 60 s, or the time is up). */
static inline cJSON *farm_job_wait(const char *http, const char *id, double secs, int (*pred)(const cJSON *)) {
  double t0 = farm_now();
  for (;;) {
    cJSON *j = farm_job_get_wait(http, id);
    if (!j || pred(j)) return j;
    cJSON_Delete(j);
    if (farm_now() - t0 >= secs) {
      fprintf(stderr, "job %s: still not there after %.0f s\n", id, secs);
      return NULL;
    }
    usleep(100000);
  }
}

/* Whether a job's JSON says it ended (done, failed or cancelled). */
static inline int farm_job_over(const cJSON *j) {
  const char *s = farm_str(j, "state");
  return !strcmp(s, "done") || !strcmp(s, "failed") || !strcmp(s, "cancelled");
}

/* The connected worker named `name` in /api/v1/workers on `http` (the
 * caller frees *all), waiting up to `secs` for it; NULL then. */
static inline const cJSON *farm_worker_get(const char *http, const char *name, double secs, cJSON **all) {
  double t0 = farm_now();
  for (;;) {
    *all = farm_get_json(http, "/api/v1/workers");
    const cJSON *w;
    cJSON_ArrayForEach(w, cJSON_GetObjectItemCaseSensitive(*all, "workers")) if (!strcmp(farm_str(w, "name"), name)) return w;
    cJSON_Delete(*all);
    *all = NULL;
    if (farm_now() - t0 > secs) return NULL;
    usleep(100000);
  }
}

/* ---- one farm per test: a folder, tokens, a daemon and its workers ---- */

/* At most this many options a test adds to every start of its daemon or
 * of one worker (pairs like "--tag gpu" count two): the argv arrays below
 * are fixed-size. */
#define FARM_FIXTURE_MAX_OPTS 12

/* What a farm test's main() sets up: its folder under /tmp, a token file
 * with an admin token (sent by farm_http()) and a worker token, a daemon
 * on ports chosen by the kernel (kept across restarts, as is its data
 * folder), and up to two one-device workers, by default named w0, w1 on
 * PoCL devices 0, 1 (farm_fixture_worker_setup() for others). Logs in
 * DIR/daemon.log and DIR/workerN.log, the daemon's data in DIR/data. */
typedef struct {
  char dir[256], daemon_bin[512], worker_bin[512];
  char data[300], auth[300], log[300];
  char token[128]; /* the admin token */
  char *const *daemon_opts; /* more options of every daemon start, NULL-ended (the caller's; NULL: none) */
  daemon_proc_t d;
  pid_t w[2]; /* 0: not running */
  char wdev[2][16], wname[2][64]; /* worker i's device and name ("": i and wI) */
  char *const *wopts[2];          /* its more options, NULL-ended (the caller's; NULL: none) */
} farm_fixture_t;

/* The daemon's argv for `http` and `workers` (host:port, port 0: chosen
 * by the kernel): data, token file, a checkpoint every half second, the
 * fixture's options, then `opt` and `val` (NULL: none). */
static inline void farm_fixture_daemon_argv(farm_fixture_t *f, char *http, char *workers, const char *opt,
                                            const char *val, char *args[16 + FARM_FIXTURE_MAX_OPTS]) {
  int n = 0;
  char *fixed[] = {f->daemon_bin, "--http", http, "--workers", workers, "--data", f->data, "--checkpoint", "0.5",
                   "--auth", f->auth};
  for (size_t i = 0; i < sizeof(fixed) / sizeof(fixed[0]); i++) args[n++] = fixed[i];
  for (int i = 0; f->daemon_opts && f->daemon_opts[i] && i < FARM_FIXTURE_MAX_OPTS; i++) args[n++] = f->daemon_opts[i];
  if (opt) args[n++] = (char *)opt;
  if (opt && val) args[n++] = (char *)val;
  args[n] = NULL;
}

/* The prologue of a farm test: stdout unbuffered, SIGPIPE ignored, the
 * folder /tmp/ibpt-test-NAME-XXXXXX, curl, the tokens, the daemon with
 * `daemon_opts` (NULL-ended, kept by the caller for the restarts; NULL:
 * none) and no worker yet (farm_fixture_start_workers()). 0, or -1 (said
 * why). */
static inline int farm_fixture_start_with(farm_fixture_t *f, const char *name, const char *daemon_bin,
                                          const char *worker_bin, char *const *daemon_opts) {
  memset(f, 0, sizeof(*f));
  setvbuf(stdout, NULL, _IONBF, 0);
  signal(SIGPIPE, SIG_IGN);
  snprintf(f->daemon_bin, sizeof(f->daemon_bin), "%s", daemon_bin);
  snprintf(f->worker_bin, sizeof(f->worker_bin), "%s", worker_bin);
  f->daemon_opts = daemon_opts;
  snprintf(f->dir, sizeof(f->dir), "/tmp/ibpt-test-%s-XXXXXX", name);
  if (!mkdtemp(f->dir)) {
    perror("mkdtemp");
    return -1;
  }
  curl_global_init(CURL_GLOBAL_ALL);
  snprintf(f->data, sizeof(f->data), "%s/data", f->dir);
  snprintf(f->auth, sizeof(f->auth), "%s/auth.json", f->dir);
  snprintf(f->log, sizeof(f->log), "%s/daemon.log", f->dir);
  if (farm_auth_setup(f->daemon_bin, f->auth, f->token) != 0) {
    fprintf(stderr, "cannot write the token file %s\n", f->auth);
    return -1;
  }
  char *args[16 + FARM_FIXTURE_MAX_OPTS];
  farm_fixture_daemon_argv(f, "127.0.0.1:0", "127.0.0.1:0", NULL, NULL, args);
  if (farm_start_daemon_argv(f->daemon_bin, f->log, args, &f->d) != 0) return -1;
  printf("daemon: http %s workers %s (logs in %s)\n", f->d.http, f->d.workers, f->dir);
  return 0;
}

static inline int farm_fixture_start(farm_fixture_t *f, const char *name, const char *daemon_bin,
                                     const char *worker_bin) {
  return farm_fixture_start_with(f, name, daemon_bin, worker_bin, NULL);
}

/* Starts the daemon again on the same ports and data folder (the old one
 * must be gone), with its options and one more option and its value
 * (`opt`, `val`; NULL: none); returns once it listens. The old ports may
 * take a moment to be free: tried for up to 30 s. 0, or -1. */
static inline int farm_fixture_restart_daemon_with(farm_fixture_t *f, const char *opt, const char *val) {
  char *args[16 + FARM_FIXTURE_MAX_OPTS];
  farm_fixture_daemon_argv(f, f->d.http, f->d.workers, opt, val, args);
  daemon_proc_t d;
  for (double t0 = farm_now(); farm_start_daemon_argv(f->daemon_bin, f->log, args, &d) != 0; usleep(100000))
    if (farm_now() - t0 > 30) return -1;
  f->d.pid = d.pid;
  return 0;
}

static inline int farm_fixture_restart_daemon(farm_fixture_t *f) {
  return farm_fixture_restart_daemon_with(f, NULL, NULL);
}

/* How worker `i` (0 or 1) starts from now on: PoCL device `dev`, named
 * `name`, with `opts` (NULL-ended, kept by the caller; NULL: none). */
static inline void farm_fixture_worker_setup(farm_fixture_t *f, int i, const char *dev, const char *name,
                                             char *const *opts) {
  snprintf(f->wdev[i], sizeof(f->wdev[i]), "%s", dev);
  snprintf(f->wname[i], sizeof(f->wname[i]), "%s", name);
  f->wopts[i] = opts;
}

/* Starts (or starts again) worker `i` (0 or 1) as set up (by default
 * PoCL device i, named wI), its output in DIR/workerI.log. */
static inline void farm_fixture_start_worker(farm_fixture_t *f, int i) {
  char log[300], dev[16], name[64];
  snprintf(log, sizeof(log), "%s/worker%d.log", f->dir, i);
  snprintf(dev, sizeof(dev), "%s", f->wdev[i][0] ? f->wdev[i] : (i ? "1" : "0"));
  snprintf(name, sizeof(name), "%s", f->wname[i][0] ? f->wname[i] : (i ? "w1" : "w0"));
  char *args[8 + FARM_FIXTURE_MAX_OPTS] = {f->worker_bin, "--connect", f->d.workers, "--devices", dev, "--name", name};
  int n = 7;
  for (int k = 0; f->wopts[i] && f->wopts[i][k] && k < FARM_FIXTURE_MAX_OPTS; k++) args[n++] = f->wopts[i][k];
  args[n] = NULL;
  f->w[i] = farm_start_worker_argv(f->worker_bin, log, args);
}

static inline void farm_fixture_start_workers(farm_fixture_t *f) {
  for (int i = 0; i < 2; i++) farm_fixture_start_worker(f, i);
}

/* Stops worker `i` with `sig` (waiting up to 30 s); its exit status (-1:
 * it had to be killed; 0 when it was not running). */
static inline int farm_fixture_stop_worker(farm_fixture_t *f, int i, int sig) {
  int st = f->w[i] > 0 ? farm_stop(f->w[i], sig) : 0;
  f->w[i] = 0;
  return st;
}

/* Stops both workers with SIGTERM; 0 when each that ran exited 0. */
static inline int farm_fixture_stop_workers(farm_fixture_t *f) {
  int bad = 0;
  for (int i = 0; i < 2; i++)
    if (farm_fixture_stop_worker(f, i, SIGTERM) != 0) bad = 1;
  return bad ? -1 : 0;
}

/* Stops the daemon with `sig` (waiting up to 30 s); its exit status (-1:
 * it had to be killed; 0 when none was running). */
static inline int farm_fixture_stop_daemon(farm_fixture_t *f, int sig) {
  int st = f->d.pid > 0 ? farm_stop(f->d.pid, sig) : 0;
  f->d.pid = 0;
  return st;
}

/* Submits scenes/cornell-caustic.json (the farm tests' scene) of the
 * source tree to the fixture's daemon with `query`; the new job's id
 * (malloc'ed). A test without it cannot go on: aborts (said why). */
static inline char *farm_fixture_submit(farm_fixture_t *f, const char *query) {
  const char *src = getenv("IBPT_SOURCE_DIR");
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", src ? src : ".");
  farm_buf_t scene;
  if (farm_read_file(path, &scene) != 0) {
    fprintf(stderr, "cannot read %s\n", path);
    abort();
  }
  char *id = farm_submit(f->d.http, scene.data, scene.len, query);
  free(scene.data);
  if (!id) {
    fprintf(stderr, "submit of %s?%s refused\n", path, query);
    abort();
  }
  return id;
}

/* The end of a farm test: workers and daemon stopped (SIGTERM), curl
 * cleaned up, the folder removed when `remove` (a test that passed).
 * Returns the daemon's exit status, or -1 when a worker did not exit 0. */
static inline int farm_fixture_stop(farm_fixture_t *f, int remove) {
  int workers = farm_fixture_stop_workers(f);
  int st = farm_fixture_stop_daemon(f, SIGTERM);
  curl_global_cleanup();
  if (remove && st == 0 && workers == 0) {
    char rm[400];
    snprintf(rm, sizeof(rm), "rm -rf '%s'", f->dir);
    if (system(rm) != 0) fprintf(stderr, "could not remove %s\n", f->dir);
  }
  return workers ? -1 : st;
}

#endif
