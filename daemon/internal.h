/*
 * Private to ibpt-daemon: the coordinator's state. Everything here lives on
 * the libuv loop thread; work that blocks (scene files, BVH builds, EXR
 * encoding) goes to the libuv thread pool and comes back in its after-work
 * callback.
 */
#ifndef IBPT_DAEMON_INTERNAL_H
#define IBPT_DAEMON_INTERNAL_H

#include <stdatomic.h>
#include <stdint.h>
#include <uv.h>

#include "ibpt/base.h"
#include "ibpt/protocol.h"
#include "auth.h"
#include "import.h"
#include "state_file.h"

/* Limits, documented in the README. */
#define DAEMON_MAX_JOBS 1024           /* jobs kept (queued, running or finished) */
#define DAEMON_MAX_WORKERS 256         /* worker connections at once */
#define DAEMON_MAX_CONNECTIONS 512     /* HTTP connections at once */
#define DAEMON_MAX_UPLOAD (512u << 20) /* bytes of one job submission */
#define DAEMON_MAX_BUNDLE_FILES 4096   /* entries of a tar bundle */
#define DAEMON_HEARTBEAT_MS 1000       /* workers send a heartbeat this often */
#define DAEMON_WORKER_TIMEOUT_MS 6000  /* silent this long: the worker is dropped */
/* A connection must say HELLO within this: a real worker does so in
 * milliseconds (TLS included); an unauthenticated peer holds little long. */
#define DAEMON_HELLO_TIMEOUT_MS 3000
/* Unauthenticated worker-port connections: at most this many at once and
 * per client address; a new one beyond either evicts the oldest (so a
 * flood cannot lock real workers out, and authenticated workers are never
 * refused because of unauthenticated ones: they count against
 * --max-workers only). */
#define DAEMON_MAX_UNAUTH 64
#define DAEMON_MAX_UNAUTH_PER_ADDR 8
/* JSON header before HELLO: a HELLO of 64 devices and 64 scene hashes
 * fits in 32 KiB; no payload is accepted before HELLO. */
#define DAEMON_PREAUTH_MAX_HEADER (32u << 10)
/* Results for assignments that are unknown, stale or duplicated: a worker
 * back after a daemon restart hands in up to 64 it kept; more than this
 * within DAEMON_UNKNOWN_WINDOW_MS is a flood and the worker is dropped. */
#define DAEMON_MAX_UNKNOWN_RESULTS 256
#define DAEMON_UNKNOWN_WINDOW_MS 10000
/* The scheduler and the timeouts are checked this often (main.c). */
#define DAEMON_TICK_MS 250
/* A tick later than this beyond DAEMON_TICK_MS means the loop stalled:
 * that time is not held against workers' heartbeats (their bytes waited
 * unread). */
#define DAEMON_STALL_MS 200
/* A result's mean per sample may be at most this times the brightest
 * light's radiance: six orders of magnitude above what a light seen
 * directly gives, room for any firefly; NaN, Inf and 1e30 do not pass. */
#define DAEMON_RESULT_BOUND 1e6
/* Target length of one assignment on the device that takes it: long
 * enough that scheduling and transfers cost little, short enough that a
 * lost worker loses little and the time limit is kept. */
#define DAEMON_ASSIGN_SECONDS 2.0
/* The tail of a job is split over its share of the devices, but no
 * assignment is cut below this much device time (unless it is all that
 * is left): a job's end waits at most about this long for its slowest
 * device, and a farm of hundreds of devices is not driven into
 * assignments of one sample that the loop, not the devices, paces
 * (bench/results/farm-sim-vm.md). */
#define DAEMON_ASSIGN_MIN_SECONDS 0.25
/* A device not yet measured on a job is sized from the job's mean device
 * speed at this fraction of DAEMON_ASSIGN_SECONDS: one 4x slower than the
 * mean still hands in within the target. */
#define DAEMON_ASSIGN_UNMEASURED_FRACTION 0.25
/* plan_fit_time looks at a device's queue only when less than this is left
 * of a job's time limit: a device holds at most DAEMON_INFLIGHT_PER_DEVICE
 * assignments of about DAEMON_ASSIGN_SECONDS, so with this much left a new
 * one (about as long again) fits with twice the room (and the walk over
 * the assignments stays off the scheduler's path for most of a job). */
#define DAEMON_TIME_FIT_HORIZON_S (2.0 * (DAEMON_INFLIGHT_PER_DEVICE + 1) * DAEMON_ASSIGN_SECONDS)
/* ratio=auto (plan_ratio_auto): results of each technique merged before
 * the split is chosen (the variance comes from the spread between
 * results; fewer is too noisy to act on, as in ibpt-render's rule), and
 * the bounds of PT's share of device time (neither technique starved,
 * whatever a noisy estimate says). */
#define DAEMON_RATIO_MIN_RESULTS 4
#define DAEMON_RATIO_SHARE_MIN 0.1
#define DAEMON_INFLIGHT_PER_DEVICE 2 /* one running, one queued behind it */
#define DAEMON_CHECKPOINT_MS 10000 /* default --checkpoint interval */
/* An assignment not handed in after DAEMON_DEADLINE_FACTOR times its
 * expected time at the device's measured speed, plus the margin (network,
 * a result on a slow link, a loaded host), is issued again to another
 * device; the first result wins. Unmeasured devices (their first
 * assignment, one sample per pixel) get DAEMON_DEADLINE_UNMEASURED_MS. */
#define DAEMON_DEADLINE_FACTOR 4.0
#define DAEMON_DEADLINE_MARGIN_MS 5000
#define DAEMON_DEADLINE_UNMEASURED_MS 60000
/* Default --rate-limit: far above what a person or a dashboard sends, low
 * enough that one client cannot keep the loop busy. */
#define DAEMON_RATE_LIMIT 5000.0

/* JOB_FINISHING: ended, its final state being made durable (never stored). */
typedef enum { JOB_QUEUED, JOB_PREPARING, JOB_RUNNING, JOB_DONE, JOB_CANCELLED, JOB_FAILED, JOB_FINISHING } job_state_t;
#define JOB_STATES 7
/* The database's state code of a queued or running job that is paused
 * (j->paused), distinct from every job_state_t. */
#define JOB_STORED_PAUSED 100

/* A job's changes of one field by jobs_change: their count, those whose
 * rows are in flight, and the values that the database holds. */
typedef struct {
  uint32_t gen, inflight;
  int paused;
  uint64_t since_ms, total_ms;
  int32_t priority;
} job_stored_t;

typedef struct range {
  uint32_t begin, count;
  struct range *next;
} range_t;

/* A frame sent to many connections without copies (a job's SCENE):
 * freed when the last reference goes. */
typedef struct {
  int refs;
  size_t len;
  char *data;
} shared_frame_t;
void shared_frame_unref(shared_frame_t *f);

typedef struct job job_t;
typedef struct worker worker_t;
struct cJSON;
struct st_h2o_req_t;
typedef struct daemon_s daemon_t;
/* A database write's end, on the loop (store.c): err 0, or IBPT_ENOSPC /
 * IBPT_EIO with SQLite's reason in `why`. */
typedef void (*store_row_cb)(daemon_t *d, void *arg, int err, const char *why);

typedef struct {
  uint32_t index;
  ibpt_wire_device_t info;
  int failed;          /* no work for it before retry_ms (UINT64_MAX: never again) */
  uint32_t failures;   /* consecutive DEVICE_FAILED, reset by a merged result */
  uint64_t retry_ms;
  char state[8];
  double samples_per_second; /* from the last heartbeat */
  double rate[2];            /* paths per second per technique on rate_job */
  /* The evidence behind rate[]: paths and seconds of its results, the older
   * halved at each new one (plan_measured), so that long results outweigh
   * the one-sample first ones, whose speed is off by several times. */
  double rate_paths[2], rate_seconds[2];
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
  uint64_t deadline_ms; /* issued again to another device after this (0: none) */
  int reissued;         /* a twin was made for it at its deadline */
  int pending;          /* a twin waiting for a device (worker NULL, id 0) */
  int result_pending;   /* its RESULT is being decoded in the thread pool */
  int twinned;          /* it is, or has, a twin: only then is a twin looked for */
  struct assignment *next, *prev; /* in the daemon's list */
  struct assignment *hnext;       /* in its id's bucket (issued ones) */
} assignment_t;

struct worker {
  daemon_t *d;
  ibpt_conn_t *conn; /* protocol/conn.c: closed by workers_reap, freed with `w` */
  uint64_t id;
  char name[IBPT_WIRE_NAME_MAX];
  char address[64];
  int hello_done;
  int closing;
  uint64_t last_seen_ms;  /* when bytes last arrived (a partial frame counts) */
  uint64_t lag_at_seen;   /* d->loop_lag_ms then: loop stalls are not silence */
  uint64_t connected_ms;
  uint64_t lag_at_connect;
  char ip[48];            /* peer address without port, for per-address caps */
  int unauth;             /* counted in d->num_unauth */
  uint32_t unknown_results; /* in the current window */
  uint64_t unknown_window_ms;
  uint32_t num_devices;
  device_t devices[IBPT_WIRE_MAX_DEVICES];
  char scenes_sent[16][IBPT_SHA256_HEX_LEN]; /* scenes this connection has received (ring) */
  struct {
    uint64_t job;
    uint32_t count;
  } failures[8]; /* device failures per job on this worker (ring) */
  uint32_t scenes_sent_next;
  /* Operations (workers.c): tags from HELLO, the admin state set through
   * the API, the SHA-256 of the token it joined with (a token removed by
   * a reload drops it), assignments handed to it. */
  uint32_t num_tags;
  char tags[IBPT_WIRE_MAX_TAGS][IBPT_WIRE_TAG_MAX];
  uint32_t pt_boost_max; /* HELLO's: the largest pt_boost it renders (1: a worker without the map) */
  uint32_t pt_map;       /* HELLO's: its map rule (IBPT_WIRE_PT_MAP_RULE) */
  uint32_t mis;          /* HELLO's: its MIS weights' rule (IBPT_WIRE_MIS_RULE) */
  int admin; /* worker_admin_t */
  char token_sha256[IBPT_SHA256_HEX_LEN];
  uint64_t assignments_issued;
  worker_t *next;
};

struct job {
  uint64_t id;
  char name[128];
  job_state_t state;
  char error[512];
  int technique; /* ibpt_technique_t */
  uint32_t ratio[2];
  int32_t priority;
  uint32_t width, height, seed, max_depth, rr_depth;
  /* ibpt's PT multiplier map K (pt_boost=, 1: none), sent in every ASSIGN:
   * both passes' MIS weights count n_pt m(p), so it is fixed for the job's
   * life (a continue keeps it) and stored in its row. */
  uint32_t pt_boost;
  uint32_t spp_target[2]; /* per technique, 0 = unused */
  double time_limit;
  uint64_t created_ms, started_ms, finished_ms;
  char created_iso[32];
  /* The compiled scene and its content address. */
  void *blob;
  size_t blob_len;
  char scene_hash[IBPT_SHA256_HEX_LEN];
  /* The SCENE frame (zstd of the blob), made once in the thread pool when
   * the job first wants work; the job is not scheduled before it is there. */
  shared_frame_t *scene_frame;
  int scene_preparing;
  /* Merged, unnormalised sums per technique, in double precision. */
  double *sum[2];
  uint64_t merged[2];  /* samples merged per technique */
  uint32_t next_sample[2]; /* next sample index never handed out */
  range_t *holes[2];   /* ranges handed back by lost workers, to reissue */
  uint32_t inflight;
  uint32_t pending_twins[2]; /* twins waiting for a device, per technique */
  /* ratio=auto (plan_ratio_auto): 1 while the PT:LT split is measured, 2
   * once chosen. The MIS weights stay at ratio 1:1 throughout. Per
   * technique: the results merged meanwhile and the sum over them of
   * (sum over pixels of the result's luminance sum^2) / its count; the
   * split (the scheduler's weights, `ratio` for fixed jobs) and PT's
   * share of device time chosen. */
  int ratio_auto;
  /* ratio=tiles: the rule of the split (IBPT_RATIO_RULE_TILES,
   * include/ibpt/ratio.h; 0 the image rule), and per technique and 8x8
   * tile the sum over the results of (the tile's sum over its pixels of
   * the luminance sum^2) / the result's count (plan_ratio_tiles_add);
   * allocated at the first such result, freed with the job. */
  int ratio_rule;
  double *auto_q_tile[2];
  uint32_t auto_results[2];
  double auto_q[2];
  double split[2];
  double auto_share_pt, auto_variance[2], auto_cost[2];
  /* The split chosen while its row is being committed (workers.c): the
   * targets every row written meanwhile carries, and what is handed out
   * stays within both the old and the new ones until it lands. */
  int auto_storing;
  uint32_t auto_target[2];
  double auto_split[2], auto_share_new;
  /* Paths and device seconds of the results merged in this daemon's run,
   * per technique: the job's mean device speed (plan_count). */
  double measured_paths[2], measured_seconds[2];
  uint64_t rays;
  double device_seconds; /* device time spent on its assignments */
  uint64_t results, duplicates;
  uint64_t reissued;    /* assignments issued again after their deadline */
  uint64_t bad_results; /* results refused as NaN, Inf, negative or out of bound */
  float max_radiance;   /* brightest light of the scene, for the result bound */
  uint32_t device_failures;
  char last_failure[400];
  double sps_recent;     /* samples per second over the recent window */
  uint64_t recent_ms, recent_samples;
  char dir[512];         /* data folder of the job */
  int checkpoint_pending;
  uint64_t checkpointed_merged; /* merged[0] + merged[1] at the last checkpoint */
  double elapsed_before;        /* seconds rendered before a restart */
  job_state_t end_state;        /* while JOB_FINISHING: the state it ends in */
  int paused; /* queued or running, but handed no new assignments (shown as "paused") */
  /* Paused time since started_ms, which is not rendering time (job_elapsed). */
  uint64_t paused_since_ms, paused_total_ms;
  /* Pause and priority as stored (jobs_change): a refused last change returns to them. */
  job_stored_t pause_stored, priority_stored;
  /* Ended and durable: sum[] freed, the final checkpoint holds the sums
   * (images and a continue read them back off the loop). */
  int sums_on_disk;
  int continuing; /* a continue is reading its sums back */
  void *ckpt_copy; /* store.c's checkpoint whose copy of the sums is being taken */
  int delete_pending; /* DELETEd while ending: forgotten once its end is durable */
  int final_nospc;    /* ending: its final state met a full disk; written again at each checkpoint tick */
  void *scene_work;   /* while scene_preparing: the work item reading `blob` */
  uint64_t group; /* the animation this job is a frame of (frames.c), 0 for a still */
  int32_t frame;  /* its frame number, when group != 0 */
  double fps;     /* the frames per second it was compiled at (stored: a recompile uses it) */
  /* Its stored scene is of a blob version no longer read and is being
   * recompiled from its kept input (recompile.c): blob NULL, scene_hash
   * the row's; not scheduled, not ended, until it is back. */
  int recompiling;
  /* Tags a worker must have for its devices to get this job's work
   * (require=, persisted by ops.c). */
  uint32_t num_require;
  char require[IBPT_WIRE_MAX_TAGS][IBPT_WIRE_TAG_MAX];
  struct job_info *info; /* progress clock, ETA, log (jobinfo.c); freed by jobinfo_free() */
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
  uint64_t job_id_durable; /* the counter committed: ids up to it may be handed out (store_new_job_id) */
  /* Assignment ids up to this one are reserved in the database (the
   * scheduler hands out none beyond it: a restart starts above it); a
   * reservation in flight, and when a refused one is tried again. */
  uint64_t assignment_id_durable, assignment_id_retry_ms;
  int assignment_ids_storing, job_ids_storing;
  struct job *jobs_storing; /* submitted, their rows not committed yet: not listed, not scheduled */
  worker_t *workers;
  uint32_t num_workers;
  uint32_t active_devices; /* devices able to take work, counted by the scheduler */
  assignment_t *assignments;
  /* Issued assignments by id (assignments.c): a result finds its own in
   * constant time whatever the farm's size. */
  assignment_t **asg_buckets;
  uint32_t asg_nbuckets, asg_hashed;
  uint64_t results_total, duplicates_total, bytes_in, bytes_out, dropped_workers;
  int shutting_down;
  int dirty;              /* something changed: the scheduler runs after this loop iteration */
  uint32_t workers_to_reap; /* marked by worker_drop, not closed yet: workers_reap walks the list only then */
  uint32_t num_unauth;    /* worker-port connections that have not said HELLO */
  uint64_t bad_results_total, unknown_results_total, preauth_evicted_total, reissued_total;
  ibpt_wire_limits_t preauth_limits; /* frame caps before HELLO */
  /* Loop iterations' busy time (main.c): a histogram by powers of two of
   * milliseconds (bucket k: <= 2^k ms, the last: more), the longest, and
   * the sum of stalls (iterations over DAEMON_STALL_MS). */
  uint64_t loop_hist[16];
  uint64_t loop_iterations, loop_max_us;
  uint64_t loop_lag_ms, last_tick_ms; /* stalls seen by late ticks, summed */
  uint64_t loop_last_ns, loop_last_idle_ns;
  /* The loop thread's CPU time: the most one iteration used (an iteration
   * long in wall time but not in CPU waited for the machine, not for the
   * daemon's work), and the scheduler's part of the current one. */
  uint64_t loop_max_cpu_us, loop_last_cpu_ns, sched_ns;
  uv_check_t after_io;    /* runs once per loop iteration, after I/O: reaps, schedules */
  uint64_t max_write_queue; /* bytes unsent to one worker before it counts as stalled */
  int test_small_buffers;   /* IBPT_DAEMON_TEST_WRITE_CAP set: small socket send buffers */
  auth_t auth; /* tokens allowed in */
  void *db;    /* sqlite3 */
  uint64_t checkpoint_ms;
  double rate_limit; /* HTTP requests per second per client address; 0: none */
  /* Caps, from the DAEMON_* defaults or the command line. */
  uint64_t max_upload;
  uint32_t max_jobs, max_workers, max_connections;
  /* Retention (--keep-finished, --keep-for): ended jobs kept at most, and
   * seconds an ended job is kept; 0 = no such rule. */
  uint32_t keep_finished;
  double keep_for;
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
  void *store_rows;       /* store.c's queue of job-table writes */
  void *recompiles;       /* recompile.c's queue of stored scenes to recompile */
  void *ops; /* ops.c's state: token reloads, counters per technique, request durations */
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
/* As job_create(), with the blob's SHA-256 (64 hex digits) already known,
 * hashed in the thread pool (a big scene takes seconds to hash). */
job_t *job_create_hashed(daemon_t *d, const char *scene_hash, uint64_t id, const char *name, void *blob,
                         size_t blob_len, int technique, const uint32_t ratio[2], int32_t priority, uint32_t spp,
                         double time_limit, uint32_t seed, ibpt_diag_t *diag);
/* A job loaded from the database whose scene is being recompiled
 * (recompile.c): as job_create_hashed() without a blob (NULL, no samples
 * target: the row's are set by the caller), its film from `header`, the
 * stored blob's ibpt_scene_header_t (checked by recompile_check);
 * `recompiling` set. */
job_t *job_create_recompiling(daemon_t *d, const char *scene_hash, uint64_t id, const char *name,
                              const void *header, int technique, const uint32_t ratio[2], int32_t priority,
                              double time_limit, uint32_t seed, ibpt_diag_t *diag);
/* Sets the job's compiled scene (owned from now on; the old one freed),
 * its SHA-256 and the result bound from its lights. */
void job_set_scene(job_t *j, void *blob, size_t blob_len, const char *scene_hash);
void job_cancel(daemon_t *d, job_t *j);
/* The state a client sees: job_state_name(), or "paused" for a paused
 * queued or running job. */
const char *job_shown_state(const job_t *j);
typedef enum { JOB_CHANGE_PAUSE, JOB_CHANGE_RESUME, JOB_CHANGE_PRIORITY } job_change_t;
/* Pauses, resumes or sets the priority (to `priority`) of those of the
 * `n` jobs that are queued or running, at once in memory (a paused job is
 * handed no new assignment from now on; its in-flight ones still finish
 * and merge), their rows written as one unit. `cb(d, arg, err, why)` on the
 * loop once the rows are committed (err 0), or refused (IBPT_ENOSPC /
 * IBPT_EIO, SQLite's reason in `why`: every job's change undone first,
 * unless a later change of the same field replaced it). Returns the
 * number of jobs changed (cb will be called), IBPT_ESTATE when none could
 * take it or IBPT_ENOMEM (nothing changed, cb not called). */
int jobs_change(daemon_t *d, job_t *const *jobs, uint32_t n, job_change_t what, int32_t priority, store_row_cb cb,
                void *arg);
/* Frees a finished job and takes it out of the list; its row and folder
 * are removed. Safe while its scene is being compressed (the work item
 * then owns the blob). */
/* A new job whose rows are being committed: held off the list (not
 * listed, scheduled or checkpointed; its memory and its place under
 * --max-jobs count), then published at the list's end (age order). */
void job_hold(daemon_t *d, job_t *j);
void job_publish(daemon_t *d, job_t *j);
void job_forget(daemon_t *d, job_t *j);
/* DELETE: an ended job is forgotten at once (returns 1); one that has not
 * ended is cancelled and forgotten once its end is durable (returns 0; `j`
 * stays valid until then). */
int job_delete(daemon_t *d, job_t *j);
/* Applies the retention rules (d->keep_finished, d->keep_for): ended jobs
 * beyond the newest keep_finished, or ended more than keep_for seconds ago
 * (since the daemon started, for jobs it loaded ended), are forgotten with
 * their folders. Quarantined jobs are kept for a person to look at. */
void jobs_retain(daemon_t *d);
void job_fail(daemon_t *d, job_t *j, const char *why);
/* Starts compressing the job's scene into j->scene_frame in the thread
 * pool (once; the scheduler calls it for jobs that want work, so jobs
 * restored finished never pay for it). */
void job_scene_prepare(daemon_t *d, job_t *j);
/* Merges one result; returns 0, or IBPT_EINVAL for a stale or duplicate one. */
int job_merge(daemon_t *d, const ibpt_msg_result_t *m, const float *rgb);
void job_check_finished(daemon_t *d, job_t *j);
/* Normalised image (and each pass's part), width*height*3 floats. */
void job_image(const job_t *j, float *rgb, float *pt, float *lt);

/* jobinfo.c: progress, ETA, what a job waits for, its warnings and its
 * event log (docs/http-api.md). */
typedef struct job_info job_info_t;
struct cJSON;
/* Why an open, unpaused job is not rendering: no connected device can
 * take it (workers), or every able one is busy with other jobs (devices). */
typedef enum { JOB_WAIT_NONE, JOB_WAIT_WORKERS, JOB_WAIT_DEVICES } job_wait_t;
/* A new job was accepted: logs "submitted" (and the no-light warning). */
void jobinfo_submitted(daemon_t *d, job_t *j);
/* A result of assignment `a` was merged into `j` (before `a` is freed):
 * feeds the rate estimator and logs a device's first result. */
void jobinfo_merged(daemon_t *d, job_t *j, const assignment_t *a, const ibpt_msg_result_t *m);
/* Every DAEMON_TICK_MS: advances each job's ETA clock, logs changes. */
void jobinfo_tick(daemon_t *d);
/* Appends an entry to the job's log (`event` a short word). */
void jobinfo_log(daemon_t *d, job_t *j, const char *event, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
/* A job's progress and ETA (the one definition, ibpt/progress.h) and
 * what they come from: the rate (work per second now; 0 when none is
 * measured or the job is not rendering), in device seconds when
 * `units_seconds` (from this run's merges) else in samples. */
typedef struct {
  double fraction, eta; /* eta: -1 for none */
  double rate, work_left;
  int units_seconds;
  double pass_seconds[2];
  uint64_t pass_samples[2];
  job_wait_t waiting;
} jobinfo_progress_t;
void jobinfo_progress(daemon_t *d, job_t *j, jobinfo_progress_t *out);
/* Adds "progress", "eta_s", "eta_seconds", "waiting_for", "warnings" to a job object. */
void jobinfo_json(daemon_t *d, job_t *j, struct cJSON *o);
/* {"job", "entries": [{"time", "event", "message"}], "dropped"}; the caller owns it. */
struct cJSON *jobinfo_log_json(daemon_t *d, job_t *j);
/* What the job waits for, as of the last tick (the event stream's fingerprint). */
job_wait_t jobinfo_waiting(const job_t *j);
/* Wall-clock seconds of the last change of the job's image (its last merge). */
double jobinfo_last_modified(daemon_t *d, job_t *j);
/* Frees the job's info (job_forget). */
void jobinfo_free(job_t *j);
/* At a start: a log entry read back from the database (checked by
 * joblog_row_check, daemon/joblog.h), then, once all are, the "restored"
 * entry. */
struct joblog_entry;
void jobinfo_log_restore(daemon_t *d, job_t *j, const struct joblog_entry *e);
void jobinfo_restored(daemon_t *d, job_t *j);

/* continue.c: POST /api/v1/jobs/ID/continue. -1: not given. spp: the new
 * sample target (as a submission's: per pass by the ratio); add: that many
 * more than the current target; time: the new time limit in seconds of
 * rendering in all (paused time not counted). */
typedef struct {
  int64_t spp, add;
  double time;
} job_more_t;
/* On the loop: err 0 (j is the continued job) or an IBPT_E* code with
 * the reason (j NULL when it was forgotten meanwhile). */
typedef void (*job_continue_cb)(void *arg, job_t *j, int err, const char *msg);
/* Continues a done or cancelled job to the targets of `m`: its sums keep
 * growing from next_sample on (the ranges it ended without first), it is
 * queued again, once its row with the new targets is committed (until
 * then it stays as it is; refused: nothing changes, `cb` gets
 * IBPT_ENOSPC / IBPT_EIO with SQLite's reason). A job whose sums are on
 * disk has them read back off the loop first. `cb` is called once, maybe
 * before this returns. */
void job_continue(daemon_t *d, job_t *j, const job_more_t *m, job_continue_cb cb, void *arg);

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
 * image_blob_release() (err 0), or NULL with an IBPT_E* `err` and a reason. */
typedef void (*image_cb)(void *arg, image_blob_t *blob, int err, const char *msg);
/* Asks for job `j`'s current image (EXR, or PNG at `exposure` stops);
 * `cb` is called once, maybe before this returns. */
void image_request(daemon_t *d, job_t *j, int png, float exposure, image_cb cb, void *arg);
const ibpt_buf_t *image_blob_data(const image_blob_t *b);
/* The sample counts per technique the image was made from. */
void image_blob_counts(const image_blob_t *b, uint64_t spp[2]);
void image_blob_release(daemon_t *d, image_blob_t *b);
/* Writes DATA/jobs/ID/state/final.exr (atomically: written, fsync'd,
 * renamed, folder fsync'd) through the same queue and budget; `cb`, when
 * not NULL, is called on the loop once it is durable (blob, 200) or has
 * failed (NULL, status, reason), and releases the blob. */
void job_write_final(daemon_t *d, job_t *j, image_cb cb, void *arg);
/* Bytes one encode of a w x h image with `num_passes` passes needs, and
 * the cap on its output. */
uint64_t image_cost(uint32_t width, uint32_t height, int num_passes, int png);
uint64_t image_out_max(uint32_t width, uint32_t height, int num_passes, int png);
/* Bytes the daemon holds for a job (sums, checkpoint buffer, a result
 * being merged, the blob and its frame), fewer once it is finished; an
 * ended job whose sums are on disk holds its blob only (jobs_memory). */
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


/* A worker whose devices failed this job this often in a row (no result
 * merged in between) is kept away from it; a job no device may render
 * fails with the last reason. With the backoff below that is about 15 s
 * of persistent failure, while one transient failure costs a second. */
#define DAEMON_MAX_FAILURES_PER_JOB 5
#define DAEMON_DEVICE_RETRY_MS 1000ull      /* first backoff after a device failure */
#define DAEMON_DEVICE_RETRY_MAX_MS 30000ull /* longest backoff */
/* Device failures on a job on this worker since its last merged result. */
uint32_t worker_failures(const worker_t *w, uint64_t job);
/* A result of `w` on `job` was merged: its failures there are forgotten. */
void worker_failures_reset(worker_t *w, uint64_t job);

/* assignments.c: the model of ranges and assignments; no I/O, time as `now`. */
/* The assignment with this id in flight (a twin waiting for a device has
 * none), or NULL. */
assignment_t *assignment_find(daemon_t *d, uint64_t id);
/* Another assignment covering the same job, technique and range, or NULL. */
assignment_t *assignment_twin(daemon_t *d, const assignment_t *a);
/* Unlinks and frees `a`, keeping the job's and device's in-flight counts. */
void assignment_remove(daemon_t *d, assignment_t *a);
/* A range no longer rendered goes back to the job's holes (ignored once the
 * job ended). The job owns the hole. */
void job_return_range(job_t *j, uint32_t tech, uint32_t begin, uint32_t count);
/* `a` will not be handed in: its range goes back to the job unless a twin
 * still covers it (so each range returns exactly once); `a` is freed. */
void assignment_lose(daemon_t *d, assignment_t *a);
/* Loses every assignment of worker `w` / of its device slot `slot`. */
void assignments_release_worker(daemon_t *d, const worker_t *w);
void assignments_release_device(daemon_t *d, const worker_t *w, uint32_t slot);
/* `a`'s result was merged: counts it and frees `a` and its twins (whose
 * late results are then unknown, dropped as duplicates). */
void assignment_done(daemon_t *d, assignment_t *a);
/* 1 when technique `t` of `j` has samples to hand out (new, holes or a twin). */
int plan_available(daemon_t *d, const job_t *j, int t);
/* The technique device `dv` renders next on `j` (its role, unless that
 * runs ahead of the ratio), or -1 when neither has samples left. */
int plan_technique(daemon_t *d, const job_t *j, const device_t *dv);
/* Samples per pixel of the next assignment of technique `t` of `j` to
 * `dv`: DAEMON_ASSIGN_SECONDS at the device's measured speed on the job
 * (a fraction of it at the job's mean device speed when the device is
 * unmeasured there; 1 when nothing is measured), at most the device's
 * speed-weighted share of what is left over the `pool` devices the job
 * has (the tail is split), but never below DAEMON_ASSIGN_MIN_SECONDS of
 * device time unless less is left; in 1..65536. */
uint32_t plan_count(const job_t *j, const device_t *dv, int t, uint32_t pool);
/* Records a merged result of `count` samples per pixel of technique `t`
 * that took `seconds` on `dv`: the device's speed on `j` and the job's
 * mean device speed. */
void plan_measured(job_t *j, device_t *dv, int t, uint32_t count, double seconds);
/* ratio=auto, after a merge of job `j`: once each technique has
 * DAEMON_RATIO_MIN_RESULTS results, chooses PT's share of device time by
 * the sqrt(V c) rule from the results' spread and the measured costs and
 * sets the split (and, with a sample target, the per-technique targets,
 * same total, never below what is issued). Returns 1 when it chose (the
 * caller persists the job), else 0. */
int plan_ratio_auto(job_t *j);
/* ratio=tiles: the 8x8 tiles (IBPT_RATIO_TILE) of a film of width x
 * height pixels. */
size_t plan_ratio_tiles(uint32_t width, uint32_t height);
/* ratio=tiles: adds a result's per-tile terms to `tiles`
 * (plan_ratio_tiles(width, height) doubles): per tile, the sum over its
 * pixels of the luminance of `rgb` (the result's film, 3 floats a pixel)
 * squared, over the result's `count` samples per pixel. Pure; runs in the
 * pool. */
void plan_ratio_tiles_add(uint32_t width, uint32_t height, const float *rgb, uint32_t count,
                          double *tiles);
/* Frees the id index (at exit, once the list is empty). */
void assignments_free_index(daemon_t *d);
/* A job with a time limit (time=S): caps `count`, from plan_count, so that
 * the assignment to device `slot` of `w`, started once the device's
 * assignments in flight are expected to be done (in issue order, at its
 * measured speeds), ends by the limit, `time_left` seconds after `now`,
 * at the device's measured speed on this technique of the job (else its
 * speed on the other technique with room for twice as slow, else the
 * job's mean device speed with room for four times slower; a speed
 * measured over less than DAEMON_ASSIGN_MIN_SECONDS gets a probe of that
 * length first), and at most half of what is left while that is over
 * twice the floor (the last assignments shorten, each sized by the one
 * before). Returns `count`, fewer, or 0 (nothing to issue: less than
 * DAEMON_ASSIGN_MIN_SECONDS of device time is left before the limit, or
 * less than one sample per pixel), so that the job's end overshoots its
 * limit only by what the speeds were misjudged and the transfers, and
 * falls short of it by at most DAEMON_ASSIGN_MIN_SECONDS of the device's
 * time. Unchanged: a job without a limit, nothing measured yet (plan_count's
 * one sample per pixel), and a technique never issued (one sample per
 * pixel at least, so the image has both passes). */
uint32_t plan_fit_time(daemon_t *d, const job_t *j, const worker_t *w, uint32_t slot, int t, uint32_t count,
                       double time_left, uint64_t now);
/* When an assignment of `count` samples per pixel issued at `now` is overdue. */
uint64_t plan_deadline(const job_t *j, const device_t *dv, int t, uint32_t count, uint64_t now);
/* Takes the next range of technique `t` of `j` for device `slot` of `w`
 * (a waiting twin whole first, then at most `count` samples per pixel from
 * the holes, then new indices) and records the assignment; the caller
 * sends it. Returns the assignment (owned by d's list) or NULL. */
assignment_t *plan_issue(daemon_t *d, job_t *j, worker_t *w, uint32_t slot, int t, uint32_t count,
                         uint64_t now);
/* Orphans past their grace are lost; assignments past their deadline get
 * a twin. Returns how many changed. */
uint32_t assignments_expire(daemon_t *d, uint64_t now);

/* scheduler.c */
/* Hands out work to every device with room; sends scenes and ASSIGNs. Run
 * once per loop iteration when d->dirty (see main.c), never from inside a
 * send, a drop or a merge. */
void scheduler_run(daemon_t *d);

/* workers.c */
int workers_listen(daemon_t *d, const char *host, int port, ibpt_diag_t *diag);
void workers_tick(daemon_t *d);
int worker_send(worker_t *w, ibpt_buf_t frame); /* takes ownership of frame */
/* Sends a shared frame (a reference is held until written). */
int worker_send_shared(worker_t *w, shared_frame_t *f);
/* Marks `w` for closing (deferred: `w` and its assignments stay valid until
 * workers_reap() runs from the loop). */
void worker_drop(worker_t *w, const char *why);
/* Closes the marked workers and returns their assignments, exactly once. */
void workers_reap(daemon_t *d);
void workers_close_all(daemon_t *d);
/* Appends the worker port's counters and the loop histogram to `b` (cap
 * bytes, Prometheus text); returns the bytes it would write. */
size_t workers_metrics(daemon_t *d, char *b, size_t cap);

/* workers.c: operations on workers (docs/http-api.md). An admin drains a
 * worker (its assignments finish, it gets no new ones) or disables it (its
 * assignments are taken back and reissued at once, it gets none) until it
 * is enabled again. The state follows the worker's name across reconnects
 * and daemon restarts (the database's worker_admin table). */
typedef enum { WORKER_ACTIVE = 0, WORKER_DRAINING, WORKER_DISABLED } worker_admin_t;
const char *worker_admin_name(int admin);
/* The connected, welcomed worker with this id, or NULL. */
worker_t *worker_find(daemon_t *d, uint64_t id);
/* Sets `w`'s admin state (its name's, and every connected worker's of
 * that name) once it is committed to the database, then calls `cb` on
 * the loop (err 0; or IBPT_ENOSPC / IBPT_EIO with SQLite's reason and
 * nothing changed); disabling takes the workers' assignments back
 * (CANCEL sent, ranges reissued). Call from the loop, outside sends.
 * 0 (queued), or IBPT_ENOMEM (`cb` is not called). */
int worker_set_admin(daemon_t *d, worker_t *w, worker_admin_t admin, store_row_cb cb, void *arg);
/* At a start: a name's state read back from the database (a value that
 * is no state is ignored). */
void worker_admin_restore(daemon_t *d, const char *name, int admin);
/* 1 when worker `w` may be handed work of job `j`: active, having every
 * tag the job requires, and rendering the job's pt_boost (a worker that
 * predates the PT map would mix m = 1 samples into the job's sums). */
int worker_may_take(const worker_t *w, const job_t *j);
/* Devices that could take `j`'s work now (connected, active, tagged,
 * not given up). */
uint32_t job_eligible_devices(daemon_t *d, const job_t *j);
/* After a token reload: workers whose token is gone are told and dropped. */
void workers_check_tokens(daemon_t *d);
/* Adds a worker's tags, admin state and assignment counts to its JSON. */
void worker_ops_json(const worker_t *w, struct cJSON *e);

/* ops.c: SIGHUP (token reload), counters per technique, the HTTP request
 * duration histogram, build info, job tag requirements in the database. */
int ops_init(daemon_t *d, const char *auth_path);
void ops_close(daemon_t *d);
/* Reloads the token file: a good one replaces the tokens (workers whose
 * token is gone are dropped), a broken one keeps the old ones; logged. */
void ops_reload_tokens(daemon_t *d);
/* A result of `technique` merged: its samples (paths), rays and device time. */
void ops_count_result(daemon_t *d, uint32_t technique, uint64_t samples, uint64_t rays, double seconds);
/* One HTTP request answered after `seconds`. */
void ops_count_request(daemon_t *d, double seconds);
/* Appends ops' metrics (Prometheus text) to b; returns the bytes it would write. */
size_t ops_metrics(daemon_t *d, char *b, size_t cap);
/* The required tags of a job as stored (their own table, written with
 * a new job's row: store_put_new_jobs): `j`'s tags joined by commas into
 * `out` ("" when none); and loading them back at start. */
void ops_require_join(const job_t *j, char *out, size_t cap);
void ops_load_require(daemon_t *d);
/* Adds "require", "eligible_devices" and, when nothing can take its work,
 * "waiting" to a job's JSON. */
void ops_job_json(daemon_t *d, const job_t *j, struct cJSON *o);
/* POST /api/v1/workers/ID/drain|disable|enable (`rest` is "ID/ACTION"):
 * returns 0 when the state is being stored, then `cb` answers on the loop
 * (`status` 0 with the worker's JSON in `out`, which it owns; or
 * IBPT_ENOSPC / IBPT_EIO, the state not stored and nothing changed, with
 * the reason in `msg`); else IBPT_ENOTFOUND, IBPT_EMETHOD or IBPT_ENOMEM
 * with the reason in `err` (`cb` is not called). */
typedef void (*ops_answer_cb)(daemon_t *d, void *arg, int status, struct cJSON *out, const char *msg);
int ops_worker_action(daemon_t *d, const char *rest, int post, ops_answer_cb cb, void *arg, char *err, size_t cap);

/* store.c */
/* Opens DATA/ibpt.db: 0, or IBPT_EIO with the reason (naming the file)
 * when it is damaged, of another schema, or behind the job folders (empty
 * or replaced); with `reset` such a database is moved aside and a new one
 * started, the old job folders kept and their ids never reused. */
int store_open(daemon_t *d, int reset, ibpt_diag_t *diag);
void store_close(daemon_t *d);
/* Writes the job's row: a snapshot of it now, committed in order with
 * the other writes in the thread pool (a batch per transaction, a
 * savepoint per write); `cb` (may be NULL) is called on the loop once it
 * is committed (err 0) or failed (IBPT_ENOSPC for a full disk or
 * database, else IBPT_EIO, with SQLite's reason in `why`). */
void store_put_job_then(daemon_t *d, const job_t *j, store_row_cb cb, void *arg);
void store_put_job(daemon_t *d, const job_t *j);
/* New jobs' rows and their required tags, all or none (one savepoint),
 * queued like store_put_job_then; `cb` once for all of them. */
void store_put_new_jobs(daemon_t *d, job_t *const *jobs, uint32_t n, store_row_cb cb, void *arg);
/* The rows of `n` existing jobs (their tags untouched) as one unit, both
 * or neither, queued like store_put_job_then; `cb` once for all. */
void store_put_jobs_then(daemon_t *d, job_t *const *jobs, uint32_t n, store_row_cb cb, void *arg);
/* The row committed before it returns, on the calling thread: only while
 * the daemon starts (store_load, before the loop serves anything). 0, or
 * IBPT_ENOSPC / IBPT_EIO (store_db_errmsg says why). */
int store_put_job_sync(daemon_t *d, const job_t *j);
/* Queues log entry `seq` of job `job`, in `slot` of its bounded log
 * (replacing that slot's row), with the row writes. */
void store_put_log(daemon_t *d, uint64_t job, uint32_t slot, uint64_t seq, double wall, const char *event,
                   const char *text);
/* A worker name's admin state (0, active: its row deleted) and, when
 * `forget` is not NULL, that name's row deleted, both or neither, queued
 * with the row writes; `cb` is called as for store_put_job_then (an
 * admin's 200 waits for it: it promises the state outlives a restart). */
void store_put_worker_admin(daemon_t *d, const char *name, int admin, const char *forget, store_row_cb cb,
                            void *arg);
/* SQLite's message for the last failure on the loop's connection (static
 * or SQLite's; valid until the next call on it). */
const char *store_db_errmsg(daemon_t *d);
/* Reserves the next block of assignment ids in the database (queued
 * with the row writes) when less than half of the reserved ones are left
 * and none is being reserved; `retry`: also within a second of a refused
 * reservation (the checkpoint tick tries again; the scheduler does not). */
void store_reserve_assignment_ids(daemon_t *d, int retry);
/* Write batches and writes so far, and writes not committed yet
 * (/metrics); the queue's state, freed at exit. */
void store_rows_stats(daemon_t *d, uint64_t *batches, uint64_t *ops, uint64_t *waiting);
void store_rows_free(daemon_t *d);
/* A meta value committed before it returns, on the loop's connection: only
 * while the daemon starts (before the loop serves). 0, or IBPT_EIO. */
int store_put_meta(daemon_t *d, const char *key, uint64_t value);
/* Job ids: 0 when `n` more are reserved in the database; else
 * IBPT_ELIMIT with their reservation queued (or in flight), `cb` called
 * on the loop once it lands or fails (arg NULL), or another code when
 * none can be queued (no database, out of memory). */
int store_job_ids_wait(daemon_t *d, uint32_t n, store_row_cb cb);
/* The next job id, one reserved in the database (store_job_ids_wait):
 * ids are never reused. 0, or IBPT_ELIMIT when none is reserved. */
int store_new_job_id(daemon_t *d, uint64_t *id);
/* 1 when `err`, met writing a job's final state, is the data folder's
 * storage and not the job: a full disk or quota (the IBPT_ENOSPC class),
 * a folder turned read-only (EROFS: a remount after a device error), a
 * permission taken away (EACCES, EPERM), a device or network filesystem
 * error (EIO, ESTALE). An operator can clear each, so the end waits and is
 * written again (store_checkpoint_all); any other error (too many ranges,
 * a folder removed, out of memory) fails the job. */
int store_err_waits(int err);
/* Test hook, in any thread: when the environment variable `var` is
 * NAME:N (NAME an errno's name: ENOSPC, EDQUOT, EROFS, EIO, EACCES,
 * EPERM, ESTALE, ENOENT), the first N calls counted by `count` return
 * that errno's code (IBPT_EIO for another name); else 0. */
int store_fault_errno(const char *var, atomic_int *count);
/* Ends a job: its state becomes JOB_FINISHING until its final checkpoint
 * and image are durable, then `state` (in memory and in the database). */
void store_job_end(daemon_t *d, job_t *j, job_state_t state);
/* Checkpoints every unfinished job that changed (sync: every one, written
 * before returning, for shutdown). */
void store_checkpoint_all(daemon_t *d, int sync);
/* Deletes a forgotten job's row (after its queued writes), then its
 * folder (in the thread pool). */
void store_forget_job(daemon_t *d, const job_t *j);
/* Removes a folder tree in the thread pool (a rejected upload's). */
void store_remove_folder(daemon_t *d, const char *path);
/* Loads the jobs of the database, quarantining (failed, with the reason)
 * those whose state files are not trusted; returns how many, or IBPT_EIO
 * (logged) when the jobs table cannot be read. */
int store_load(daemon_t *d);
/* Quarantines job `j` (failed, error "quarantined: WHAT: WHY", no sums
 * held, its row written); `recompiling` cleared. */
void store_job_quarantine(daemon_t *d, job_t *j, const char *what, const char *why);

/* recompile.c: stored jobs of a blob version no longer read, recompiled
 * from their kept input after the daemon started serving. */
/* Whether a stored blob's `header` (its ibpt_scene_header_t, of an old
 * version) and a frame's `frame` and `fps` (is_frame: a frame of an
 * animation) can be recompiled: 0, or IBPT_EFORMAT with the reason for
 * the quarantine. */
int recompile_check(const void *header, int is_frame, int64_t frame, double fps, ibpt_diag_t *diag);
/* Queues the recompile of job `j` (created by job_create_recompiling)
 * from `input`, its kept input folder, at `frame` and `fps` when
 * is_frame. Started by recompile_start. 0, or IBPT_ENOMEM. */
int recompile_queue(daemon_t *d, const job_t *j, const char *input, int is_frame, int32_t frame, double fps);
/* Starts queued recompiles while --import-jobs allows, after submissions
 * waiting, leaving them one slot of two or more (imports_start calls it). */
void recompile_start(daemon_t *d);
/* Outcomes whose job was ending or continuing, applied once it is not;
 * then recompile_start. From the tick. */
void recompile_tick(daemon_t *d);
/* Recompiles waiting and running, for /metrics. */
void recompile_counts(daemon_t *d, uint32_t *queued, uint32_t *running);
/* At exit, after the loop: frees what waited. */
void recompile_free(daemon_t *d);
/* http.c: starts waiting imports (submissions, then recompiles) while
 * fewer than --import-jobs run. */
void imports_start(daemon_t *d);
/* Seconds a job has been rendering, across restarts, paused time not counted. */
double job_elapsed(daemon_t *d, const job_t *j);
/* Test hook: kills the daemon (SIGKILL, as kill -9 would) when the
 * environment variable `var` is `step` (IBPT_FAULT_FINISH: a job's end,
 * IBPT_FAULT_CONTINUE: a continue, see store_job_continue). */
void store_fault_point(const char *var, int step);
/* A job's checkpoint read back: counts, its own targets, unmerged ranges
 * (malloc'ed begin, count pairs) and, when asked for, the sums. */
typedef struct {
  double *sum[2]; /* width*height*3 doubles each (malloc'ed unless given) */
  uint64_t merged[2];
  uint32_t next_sample[2], spp_target[2];
  uint32_t num_ranges[2];
  uint32_t *ranges[2];
  int ended;
  uint64_t rays;
  double device_seconds, elapsed;
} job_sums_t;
/* In any thread: reads DATA/jobs/ID/state/checkpoint.bin of the job in
 * `job_dir` as outside bytes against `e` (state_ckpt_parse_ex, with
 * `continued_ok`) into *out,
 * technique t's sums too when bit t of `want` is set (into out->sum[t]
 * when set, else malloc'ed).
 * Returns 0, IBPT_EIO (no file), IBPT_EFORMAT or IBPT_ENOMEM with
 * the reason. The caller frees with job_sums_free(). */
int store_read_sums(const char *job_dir, const state_job_t *e, int continued_ok, int want, job_sums_t *out,
                    ibpt_diag_t *diag);
void job_sums_free(job_sums_t *s);
/* On the loop: `sums` (owned by the caller, freed after the call; steal
 * what you keep) or NULL with `err` and a reason. */
typedef void (*store_sums_cb)(daemon_t *d, void *arg, uint64_t job, job_sums_t *sums, int err, const char *msg);
/* Reads an ended job's sums back from its final checkpoint in the thread
 * pool; `cb` is called once on the loop (maybe before this returns). */
void store_sums_load(daemon_t *d, const job_t *j, store_sums_cb cb, void *arg);
/* A result was merged into j's technique t: a checkpoint copying the sums
 * meanwhile adds it to what it has copied (see store.c). */
void store_ckpt_merged(job_t *j, int t, const float *rgb);
/* A continue's row: `j`'s, with the state queued, sample targets
 * `target` and `time_limit`, `j` itself unchanged; queued like
 * store_put_job_then (`cb` answers the continue: the job takes the new
 * values only once it is committed). */
void store_put_job_continued(daemon_t *d, const job_t *j, const uint32_t target[2], double time_limit,
                             store_row_cb cb, void *arg);
/* The continued row is committed and `j` holds its new targets and sums:
 * its first checkpoint with them starts (else the next tick writes it). */
void store_job_continued(daemon_t *d, job_t *j);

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
 * returns -1 when `path` is not its own (a sentinel, not an error code:
 * the next route is tried), else 0 once it has answered. */
int events_route(daemon_t *d, struct st_h2o_req_t *req, const char *path);
/* Event-stream clients now, and those dropped for falling behind. */
void events_stats(unsigned *clients, uint64_t *dropped);
int web_route(daemon_t *d, struct st_h2o_req_t *req, const char *path);

#endif
