/*
 * Private to ibpt-daemon: the coordinator's state. Everything here lives on
 * the libuv loop thread; work that blocks (scene files, BVH builds, EXR
 * encoding) goes to the libuv thread pool and comes back in its after-work
 * callback.
 */
#ifndef IBPT_DAEMON_INTERNAL_H
#define IBPT_DAEMON_INTERNAL_H

#include <stdint.h>
#include <uv.h>

#include "ibpt/base.h"
#include "ibpt/protocol.h"
#include "auth.h"
#include "import.h"

/* Limits, documented in the README. */
#define DAEMON_MAX_JOBS 1024           /* jobs kept (queued, running or finished) */
#define DAEMON_MAX_WORKERS 256         /* worker connections at once */
#define DAEMON_MAX_CONNECTIONS 512     /* HTTP connections at once */
#define DAEMON_MAX_UPLOAD (512u << 20) /* bytes of one job submission */
#define DAEMON_MAX_BUNDLE_FILES 4096   /* entries of a tar bundle */
#define DAEMON_HEARTBEAT_MS 1000       /* workers send a heartbeat this often */
#define DAEMON_WORKER_TIMEOUT_MS 6000  /* silent this long: the worker is dropped */
#define DAEMON_HELLO_TIMEOUT_MS 5000   /* a connection must say hello within this */
/* Target length of one assignment on the device that takes it: long
 * enough that scheduling and transfers cost little, short enough that a
 * lost worker loses little and the time limit is kept. */
#define DAEMON_ASSIGN_SECONDS 2.0
#define DAEMON_INFLIGHT_PER_DEVICE 2 /* one running, one queued behind it */
/* After a restart, how long a worker may take to hand in a result for an
 * assignment that was in flight (it reconnects with backoff up to 10 s). */
#define DAEMON_ORPHAN_GRACE_MS 15000
#define DAEMON_CHECKPOINT_MS 10000 /* default --checkpoint interval */
/* Default --rate-limit: far above what a person or a dashboard sends, low
 * enough that one client cannot keep the loop busy. */
#define DAEMON_RATE_LIMIT 5000.0

typedef enum { JOB_QUEUED, JOB_PREPARING, JOB_RUNNING, JOB_DONE, JOB_CANCELLED, JOB_FAILED } job_state_t;

typedef struct range {
  uint32_t begin, count;
  struct range *next;
} range_t;

typedef struct job job_t;
typedef struct worker worker_t;
typedef struct daemon_s daemon_t;

typedef struct {
  uint32_t index;
  ibpt_wire_device_t info;
  int failed;
  char state[8];
  double samples_per_second; /* from the last heartbeat */
  double rate[2];            /* paths per second per technique on rate_job */
  uint64_t rate_job;
  uint32_t inflight;
  uint64_t job; /* job of the last assignment, 0 if none */
  int role;     /* technique of the last assignment, -1 if none */
} device_t;

typedef struct assignment {
  uint64_t id;
  job_t *job;
  worker_t *worker;
  uint32_t device;
  uint32_t technique;
  uint32_t sample_begin, sample_count;
  uint64_t issued_ms;
  uint64_t expires_ms; /* orphans (worker NULL) from a checkpoint: until then */
  struct assignment *next; /* in the daemon's list */
} assignment_t;

struct worker {
  daemon_t *d;
  uv_tcp_t tcp;
  uint64_t id;
  char name[IBPT_WIRE_NAME_MAX];
  char address[64];
  int hello_done;
  int closing;
  uint64_t last_seen_ms;
  uint64_t connected_ms;
  ibpt_frame_reader_t *reader;
  struct ibpt_tls *tls; /* TLS session when the worker port has one */
  ibpt_diag_t reader_diag;
  uint32_t num_devices;
  device_t devices[IBPT_WIRE_MAX_DEVICES];
  char scenes_sent[16][65]; /* scenes this connection has received (ring) */
  struct {
    uint64_t job;
    uint32_t count;
  } failures[8]; /* device failures per job on this worker (ring) */
  uint32_t scenes_sent_next;
  worker_t *next;
};

struct job {
  uint64_t id;
  char name[128];
  job_state_t state;
  char error[512];
  int technique; /* ibpt_render_technique_t */
  uint32_t ratio[2];
  int32_t priority;
  uint32_t width, height, seed, max_depth, rr_depth;
  uint32_t spp_target[2]; /* per technique, 0 = unused */
  double time_limit;
  uint64_t created_ms, started_ms, finished_ms;
  char created_iso[32];
  /* The compiled scene and its content address. */
  void *blob;
  size_t blob_len;
  char scene_hash[65];
  /* Merged, unnormalised sums per technique, in double precision. */
  double *sum[2];
  uint64_t merged[2];  /* samples merged per technique */
  uint32_t next_sample[2]; /* next sample index never handed out */
  range_t *holes[2];   /* ranges handed back by lost workers, to reissue */
  uint32_t inflight;
  uint64_t rays;
  double device_seconds; /* device time spent on its assignments */
  uint64_t results, duplicates;
  uint32_t device_failures;
  char last_failure[400];
  double sps_recent;     /* samples per second over the recent window */
  uint64_t recent_ms, recent_samples;
  char dir[512];         /* data folder of the job */
  int checkpoint_pending;
  uint64_t checkpointed_merged; /* merged[0] + merged[1] at the last checkpoint */
  double elapsed_before;        /* seconds rendered before a restart */
  job_t *next;
};

struct daemon_s {
  uv_loop_t *loop;
  char data_dir[400];
  uv_tcp_t workers_listener;
  uv_timer_t tick;
  uv_signal_t sigint, sigterm;
  char http_addr[64], workers_addr[64];
  ibpt_wire_limits_t limits;
  job_t *jobs;
  uint32_t num_jobs;
  uint64_t next_job_id, next_assignment_id, next_worker_id;
  worker_t *workers;
  uint32_t num_workers;
  uint32_t active_devices; /* devices able to take work, counted by the scheduler */
  assignment_t *assignments;
  uint64_t results_total, duplicates_total, bytes_in, bytes_out, dropped_workers;
  int shutting_down;
  auth_t auth; /* tokens allowed in */
  void *db;    /* sqlite3 */
  uint64_t checkpoint_ms;
  double rate_limit; /* HTTP requests per second per client address; 0: none */
  /* Caps, from the DAEMON_* defaults or the command line. */
  uint64_t max_upload;
  uint32_t max_jobs, max_workers, max_connections;
  const char *tls_cert, *tls_key; /* PEM files: TLS on both ports */
  void *tls_ctx;                  /* the worker port's SSL_CTX */
  uv_timer_t checkpoint_timer;
  void *http;  /* http.c's state */
  /* Submissions are read in child processes (import.h): their limits,
   * how many run at once, and those waiting (http.c's pending requests). */
  import_limits_t import_limits;
  uint32_t import_jobs, imports_running, import_queued;
  struct pending *import_queue;
  void *images; /* images.c's state */
  uint64_t memory_budget; /* --memory-budget: bytes for films, blobs and images */
};

uint64_t daemon_now_ms(daemon_t *d);

/* jobs.c */
job_t *job_find(daemon_t *d, uint64_t id);
const char *job_state_name(job_state_t s);
/* Takes ownership of `blob`. `id` comes from daemon_new_job_id(). Returns
 * the queued job or NULL (with diag). */
job_t *job_create(daemon_t *d, uint64_t id, const char *name, void *blob, size_t blob_len, int technique,
                  const uint32_t ratio[2], int32_t priority, uint32_t spp, double time_limit,
                  uint32_t seed, ibpt_diag_t *diag);
void job_cancel(daemon_t *d, job_t *j);
/* Frees a finished job and takes it out of the list. */
void job_forget(daemon_t *d, job_t *j);
void job_fail(daemon_t *d, job_t *j, const char *why);
/* Merges one result; returns 0, or IBPT_EINVAL for a stale or duplicate one. */
int job_merge(daemon_t *d, const ibpt_msg_result_t *m, const float *rgb);
/* Returns the job's ranges of a lost assignment to its holes. */
void job_return_range(job_t *j, uint32_t tech, uint32_t begin, uint32_t count);
void job_check_finished(daemon_t *d, job_t *j);
/* Normalised image (and each pass's part), width*height*3 floats. */
void job_image(const job_t *j, float *rgb, float *pt, float *lt);
double job_eta_seconds(const job_t *j, daemon_t *d);

/* images.c: job images encoded in the thread pool, at most
 * DAEMON_MAX_ENCODES at once (the pool's other threads stay free for
 * submissions and checkpoints), at most DAEMON_MAX_IMAGE_QUEUE requests
 * waiting (then 503), each encode's memory (copied sums, float layer,
 * output at its cap) counted against --memory-budget, and the last
 * DAEMON_IMAGE_CACHE results kept per (job, sample counts, format,
 * exposure) so that an unchanged image costs nothing to fetch again. */
#define DAEMON_MAX_ENCODES 2
#define DAEMON_MAX_IMAGE_QUEUE 64
#define DAEMON_IMAGE_CACHE 16
typedef struct image_blob image_blob_t;
/* On the loop: `blob` is a reference the callee releases with
 * image_blob_release(), or NULL with an HTTP `status` and a reason. */
typedef void (*image_cb)(void *arg, image_blob_t *blob, int status, const char *msg);
/* Asks for job `j`'s current image (EXR, or PNG at `exposure` stops);
 * `cb` is called once, maybe before this returns. */
void image_request(daemon_t *d, job_t *j, int png, float exposure, image_cb cb, void *arg);
const ibpt_buf_t *image_blob_data(const image_blob_t *b);
void image_blob_release(daemon_t *d, image_blob_t *b);
/* Writes DATA/jobs/<id>/final.exr through the same queue and budget. */
void job_write_final_async(daemon_t *d, job_t *j);
/* Bytes one encode of a w x h image with `num_passes` passes needs, and
 * the cap on its output. */
uint64_t image_cost(uint32_t width, uint32_t height, int num_passes, int png);
uint64_t image_out_max(uint32_t width, uint32_t height, int num_passes, int png);
/* Bytes the daemon holds for a job (sums, checkpoint buffer, a result
 * being merged, the blob and its frame), fewer once it is finished. */
uint64_t job_memory_cost(uint32_t width, uint32_t height, uint64_t blob_len, int finished);
uint64_t jobs_memory(daemon_t *d);
/* Bytes of the image encodes and blobs; those not evictable from the cache. */
uint64_t images_memory(daemon_t *d);
uint64_t images_pinned(daemon_t *d);
/* Drops cached images until the budget holds again (or only pinned ones are left). */
void images_trim(daemon_t *d);
/* Drops a forgotten job's cached images. */
void images_forget_job(daemon_t *d, uint64_t job);
void images_stats(daemon_t *d, unsigned *running, unsigned *queued, unsigned *cached, uint64_t *total);


/* A worker whose devices failed this job this often is kept away from it. */
#define DAEMON_MAX_FAILURES_PER_JOB 2
/* Device failures on a job on this worker. */
uint32_t worker_failures(const worker_t *w, uint64_t job);

/* scheduler.c */
void scheduler_run(daemon_t *d);
void assignment_remove(daemon_t *d, assignment_t *a);
assignment_t *assignment_find(daemon_t *d, uint64_t id);

/* workers.c */
int workers_listen(daemon_t *d, const char *host, int port, ibpt_diag_t *diag);
void workers_tick(daemon_t *d);
int worker_send(worker_t *w, ibpt_buf_t frame); /* takes ownership of frame */
void worker_drop(worker_t *w, const char *why);
void workers_close_all(daemon_t *d);

/* store.c */
int store_open(daemon_t *d, ibpt_diag_t *diag);
void store_close(daemon_t *d);
void store_put_job(daemon_t *d, const job_t *j);
void store_put_meta(daemon_t *d, const char *key, uint64_t value);
/* Checkpoints a job (sync: written before returning, for shutdown). */
void store_checkpoint(daemon_t *d, job_t *j, int sync);
void store_checkpoint_all(daemon_t *d, int sync);
/* Loads the jobs of the database; returns how many. */
int store_load(daemon_t *d);
/* scheduler.c: an assignment in flight at a checkpoint, after a restart. */
void orphan_add(daemon_t *d, job_t *j, uint64_t id, uint32_t tech, uint32_t begin, uint32_t count,
                uint64_t now);
/* Seconds a job has been rendering, across restarts. */
double job_elapsed(daemon_t *d, const job_t *j);

/* http.c */
int http_listen(daemon_t *d, const char *host, int port, ibpt_diag_t *diag);
void http_close(daemon_t *d);
struct cJSON;
struct st_h2o_req_t;
/* A job as the API shows it (GET /api/v1/jobs/ID), and every worker
 * ({"workers": [...]}); the caller owns the object. */
struct cJSON *job_json(daemon_t *d, const job_t *j);
struct cJSON *workers_json(daemon_t *d);

/* events.c: GET /api/v1/events (Server-Sent Events, docs/http-api.md),
 * observed from a timer of its own; web.c: the page at `/`. Each route
 * returns -1 when `path` is not its own, else 0 once it has answered. */
int events_route(daemon_t *d, struct st_h2o_req_t *req, const char *path);
/* Event-stream clients now, and those dropped for falling behind. */
void events_stats(unsigned *clients, uint64_t *dropped);
int web_route(daemon_t *d, struct st_h2o_req_t *req, const char *path);

#endif
