/*
 * Persistence: jobs in SQLite (DATA/ibpt.db), and per job two folders that
 * never mix: DATA/jobs/ID/input/ holds the upload (the scene JSON or the
 * unpacked bundle) and nothing else, DATA/jobs/ID/state/ holds the
 * daemon's own files: the compiled scene (scene.bin), the checkpoint of
 * merged sums and unmerged ranges (checkpoint.bin), the final image
 * (final.exr). Every file is written atomically (write, fsync, rename,
 * fsync of the folder) from a snapshot taken on the loop, and every state
 * file is read back as outside bytes (state_file.c): a bad one quarantines
 * its job (failed, with the reason), it never crashes the daemon.
 *
 * Ordering: a job's end becomes visible (in memory, hence the API, and in
 * the database) only after its final checkpoint and image are durable; a
 * crash in between restarts it as running, with its merged sums on disk,
 * and it ends again at once. Job ids come from a counter made durable
 * before an id is used and never below an existing job folder. A damaged
 * database, or one that is behind the job folders (empty, replaced), stops
 * the daemon unless --reset-db is given.
 */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <sqlite3.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "ibpt/log.h"
#include "ibpt/scene.h"
#include "internal.h"
#include "state_file.h"

/* The database's PRAGMA user_version: 2 is the jobs table of this layout
 * (input/ and state/ folders); 0 with tables is the layout before it; 3
 * adds each job's animation group and frame (daemon/frames.c), to which
 * a schema-2 database is migrated (its jobs are stills: group 0). */
#define STORE_SCHEMA 3

static int exec_sql(sqlite3 *db, const char *sql) {
  char *err = NULL;
  int rc = sqlite3_exec(db, sql, NULL, NULL, &err);
  if (rc != SQLITE_OK) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: sqlite: %s\n",
                  err ? err : sqlite3_errstr(rc));
    sqlite3_free(err);
    return -1;
  }
  return 0;
}

/* One integer from a query, or -1 when it fails. */
static int64_t query_int(sqlite3 *db, const char *sql) {
  sqlite3_stmt *st;
  int64_t v = -1;
  if (sqlite3_prepare_v2(db, sql, -1, &st, NULL) != SQLITE_OK) return -1;
  if (sqlite3_step(st) == SQLITE_ROW) v = sqlite3_column_int64(st, 0);
  sqlite3_finalize(st);
  return v;
}

#define JOB_COLUMNS                                                                                          \
  "id, name, state, technique, ratio_pt, ratio_lt, priority, spp_pt, spp_lt, time_limit, seed, created, error," \
  " scene_hash, group_id, frame"

/* Checks a database that opened: integrity, schema, counter. Returns 0,
 * or a reason in diag. */
static int check_db(sqlite3 *db, const char *path, ibpt_diag_t *diag) {
  sqlite3_stmt *st;
  int ok = 0;
  const char *why = "integrity_check failed";
  if (sqlite3_prepare_v2(db, "PRAGMA integrity_check", -1, &st, NULL) == SQLITE_OK) {
    ok = sqlite3_step(st) == SQLITE_ROW && !strcmp((const char *)sqlite3_column_text(st, 0), "ok");
    sqlite3_finalize(st);
  } else {
    why = sqlite3_errmsg(db);
  }
  if (!ok) return ibpt_diag_set(diag, IBPT_EIO, "database %s is damaged (%s)", path, why);
  int64_t version = query_int(db, "PRAGMA user_version");
  int64_t tables = query_int(db, "SELECT count(*) FROM sqlite_master WHERE type = 'table'");
  if (version == 0 && tables == 0) {
    if (exec_sql(db, "CREATE TABLE jobs(id INTEGER PRIMARY KEY, name TEXT, state INTEGER,"
                     " technique INTEGER, ratio_pt INTEGER, ratio_lt INTEGER, priority INTEGER,"
                     " spp_pt INTEGER, spp_lt INTEGER, time_limit REAL, seed INTEGER, created TEXT,"
                     " error TEXT, scene_hash TEXT, group_id INTEGER NOT NULL DEFAULT 0,"
                     " frame INTEGER NOT NULL DEFAULT 0);"
                     "CREATE TABLE meta(key TEXT PRIMARY KEY, value INTEGER);"
                     "PRAGMA user_version = 3;") != 0)
      return ibpt_diag_set(diag, IBPT_EIO, "cannot create the tables in %s", path);
    return 0;
  }
  if (version == 2 && tables > 0) { /* schema 2 -> 3: every job a still */
    sqlite3_stmt *has;
    int have = sqlite3_prepare_v2(db, "SELECT group_id, frame FROM jobs LIMIT 0", -1, &has, NULL) == SQLITE_OK;
    if (have) sqlite3_finalize(has); /* the columns are there already: only the version */
    if (exec_sql(db, have ? "PRAGMA user_version = 3;"
                          : "BEGIN; ALTER TABLE jobs ADD COLUMN group_id INTEGER NOT NULL DEFAULT 0;"
                            " ALTER TABLE jobs ADD COLUMN frame INTEGER NOT NULL DEFAULT 0;"
                            " PRAGMA user_version = 3; COMMIT;") != 0) {
      exec_sql(db, "ROLLBACK");
      return ibpt_diag_set(diag, IBPT_EIO, "database %s: cannot migrate schema 2 to 3", path);
    }
    ibpt_log_info("database %s migrated from schema 2 to 3 (animation frames)\n", path);
    version = 3;
  }
  if (version != STORE_SCHEMA)
    return ibpt_diag_set(diag, IBPT_EIO,
                         "database %s has schema %lld, this daemon reads %d (a data folder of an older "
                         "ibpt-daemon, whose uploads and state shared the job folders, is not loaded)",
                         path, (long long)version, STORE_SCHEMA);
  if (sqlite3_prepare_v2(db, "SELECT " JOB_COLUMNS " FROM jobs", -1, &st, NULL) != SQLITE_OK ||
      (sqlite3_finalize(st), query_int(db, "SELECT count(*) FROM meta") < 0))
    return ibpt_diag_set(diag, IBPT_EIO, "database %s: tables do not match schema %d", path, STORE_SCHEMA);
  return 0;
}

/* The largest numeric folder name under DATA/jobs, 0 if none. */
static uint64_t max_job_folder(daemon_t *d) {
  char path[600];
  snprintf(path, sizeof(path), "%s/jobs", d->data_dir);
  DIR *dir = opendir(path);
  uint64_t max = 0;
  if (!dir) return 0;
  struct dirent *e;
  while ((e = readdir(dir))) {
    char *end;
    unsigned long long id = strtoull(e->d_name, &end, 10);
    if (e->d_name[0] >= '1' && e->d_name[0] <= '9' && !*end && id > max) max = id;
  }
  closedir(dir);
  return max;
}

static uint64_t get_meta(daemon_t *d, const char *key) {
  sqlite3_stmt *st;
  uint64_t v = 0;
  if (sqlite3_prepare_v2(d->db, "SELECT value FROM meta WHERE key = ?", -1, &st, NULL) != SQLITE_OK) return 0;
  sqlite3_bind_text(st, 1, key, -1, SQLITE_STATIC);
  if (sqlite3_step(st) == SQLITE_ROW) v = (uint64_t)sqlite3_column_int64(st, 0);
  sqlite3_finalize(st);
  return v;
}

static int open_db(daemon_t *d, const char *path, ibpt_diag_t *diag) {
  sqlite3 *db;
  if (sqlite3_open_v2(path, &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, NULL) != SQLITE_OK) {
    int err = ibpt_diag_set(diag, IBPT_EIO, "cannot open the database %s: %s", path, sqlite3_errmsg(db));
    sqlite3_close(db);
    return err;
  }
  /* FULL: a commit (a job id, a job's end) is on disk when it returns. */
  int err = exec_sql(db, "PRAGMA journal_mode=WAL; PRAGMA synchronous=FULL;") != 0
                ? ibpt_diag_set(diag, IBPT_EIO, "database %s is damaged (cannot set its journal mode)", path)
                : check_db(db, path, diag);
  if (err) {
    sqlite3_close(db);
    return err;
  }
  d->db = db;
  return 0;
}

/* --reset-db: the database and its journal are moved aside, by name. */
static void move_db_aside(const char *path) {
  char to[700];
  long now = (long)time(NULL);
  const char *suffix[] = {"", "-wal", "-shm"};
  for (int i = 0; i < 3; i++) {
    char from[700];
    snprintf(from, sizeof(from), "%s%s", path, suffix[i]);
    snprintf(to, sizeof(to), "%s.damaged-%ld%s", path, now, suffix[i]);
    if (rename(from, to) == 0)
      ibpt_log_line(IBPT_LOG_WARN, NULL, "ibpt-daemon: --reset-db: moved %s to %s\n", from, to);
  }
}

int store_open(daemon_t *d, int reset, ibpt_diag_t *diag) {
  char path[600];
  snprintf(path, sizeof(path), "%s/ibpt.db", d->data_dir);
  int err = open_db(d, path, diag);
  uint64_t folders = max_job_folder(d);
  if (!err && folders > get_meta(d, "next_job_id")) {
    err = ibpt_diag_set(diag, IBPT_EIO,
                        "database %s knows job ids up to %llu but the job folder %s/jobs/%llu exists: the "
                        "database is empty, replaced or older than the job folders",
                        path, (unsigned long long)get_meta(d, "next_job_id"), d->data_dir,
                        (unsigned long long)folders);
    store_close(d);
  }
  if (!err) return 0;
  if (!reset) {
    size_t n = strlen(diag->msg);
    snprintf(diag->msg + n, sizeof(diag->msg) - n, "; not starting (--reset-db moves it aside and starts a new one)");
    return err;
  }
  ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: %s\n", diag->msg);
  move_db_aside(path);
  err = open_db(d, path, diag);
  if (err) return err;
  /* The old jobs' folders stay, unloaded (and never swept); their ids are
   * never reused. */
  if (store_put_meta(d, "next_job_id", folders) != 0 || store_put_meta(d, "kept_folders", folders) != 0) {
    store_close(d);
    return ibpt_diag_set(diag, IBPT_EIO, "cannot write the new database %s", path);
  }
  ibpt_log_line(
      IBPT_LOG_WARN, NULL,
      "ibpt-daemon: --reset-db: new database %s; job folders up to %llu are kept but not loaded\n",
      path, (unsigned long long)folders);
  return 0;
}

void store_close(daemon_t *d) {
  if (d->db) sqlite3_close(d->db);
  d->db = NULL;
}

int store_put_meta(daemon_t *d, const char *key, uint64_t value) {
  if (!d->db) return IBPT_EIO;
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(d->db, "INSERT OR REPLACE INTO meta(key, value) VALUES(?, ?)", -1, &st, NULL) != SQLITE_OK)
    return IBPT_EIO;
  sqlite3_bind_text(st, 1, key, -1, SQLITE_STATIC);
  sqlite3_bind_int64(st, 2, (sqlite3_int64)value);
  int rc = sqlite3_step(st);
  sqlite3_finalize(st);
  if (rc != SQLITE_DONE) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: sqlite: %s\n", sqlite3_errmsg(d->db));
    return IBPT_EIO;
  }
  return 0;
}

int store_new_job_id(daemon_t *d, uint64_t *id) {
  uint64_t next = d->next_job_id + 1;
  int err = store_put_meta(d, "next_job_id", next);
  if (err) return err;
  d->next_job_id = next;
  *id = next;
  return 0;
}

void store_put_job(daemon_t *d, const job_t *j) {
  if (!d->db) return;
  sqlite3_stmt *st;
  const char *sql = "INSERT OR REPLACE INTO jobs(" JOB_COLUMNS ") VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)";
  if (sqlite3_prepare_v2(d->db, sql, -1, &st, NULL) != SQLITE_OK) return;
  sqlite3_bind_int64(st, 1, (sqlite3_int64)j->id);
  sqlite3_bind_text(st, 2, j->name, -1, SQLITE_STATIC);
  int paused = j->paused && (j->state == JOB_QUEUED || j->state == JOB_RUNNING);
  sqlite3_bind_int(st, 3, paused ? JOB_STORED_PAUSED : (int)j->state);
  sqlite3_bind_int(st, 4, j->technique);
  sqlite3_bind_int(st, 5, (int)j->ratio[0]);
  sqlite3_bind_int(st, 6, (int)j->ratio[1]);
  sqlite3_bind_int(st, 7, j->priority);
  sqlite3_bind_int64(st, 8, j->spp_target[0]);
  sqlite3_bind_int64(st, 9, j->spp_target[1]);
  sqlite3_bind_double(st, 10, j->time_limit);
  sqlite3_bind_int64(st, 11, j->seed);
  sqlite3_bind_text(st, 12, j->created_iso, -1, SQLITE_STATIC);
  sqlite3_bind_text(st, 13, j->error, -1, SQLITE_STATIC);
  sqlite3_bind_text(st, 14, j->scene_hash, -1, SQLITE_STATIC);
  sqlite3_bind_int64(st, 15, (sqlite3_int64)j->group);
  sqlite3_bind_int64(st, 16, j->frame);
  if (sqlite3_step(st) != SQLITE_DONE)
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: sqlite: %s\n", sqlite3_errmsg(d->db));
  sqlite3_finalize(st);
}

/* ---- checkpoints and job ends ---- */

/* Test hook: IBPT_FAULT_FINISH=N kills the daemon (SIGKILL, as kill -9
 * would) at step N of a job's end: 1 before anything is written, 2 once
 * the final checkpoint is durable, 3 once the final image is, 4 once the
 * database says the job ended. */
static void fault_point(int step) {
  const char *e = getenv("IBPT_FAULT_FINISH");
  if (e && atoi(e) == step) raise(SIGKILL);
}

typedef struct {
  uv_work_t req;
  daemon_t *d;
  uint64_t job_id;
  int finish;        /* the job's end: its state once everything is durable */
  job_state_t state;
  char dir[600];     /* the job's state folder */
  ibpt_buf_t ckpt;
  int err;
  ibpt_diag_t diag;
} ckpt_work_t;

static void ckpt_work(uv_work_t *req) {
  ckpt_work_t *w = req->data;
  char path[700];
  snprintf(path, sizeof(path), "%s/checkpoint.bin", w->dir);
  if (ibpt_mkdir_p(w->dir) != 0 || ibpt_file_write_atomic(path, w->ckpt.base, w->ckpt.len) != 0) {
    w->err = ibpt_diag_set(&w->diag, IBPT_EIO, "cannot write %s: %s", path, strerror(errno));
    return;
  }
  if (w->finish) fault_point(2);
}

static int ckpt_start(daemon_t *d, job_t *j, int finish, job_state_t state);

/* Only now is the end visible, in the API and in the database: after the
 * final checkpoint and the final image are durable (`why`: NULL, or the
 * reason neither could be written, and the job fails with it). */
static void job_end_visible(daemon_t *d, job_t *j, const char *why) {
  fault_point(3);
  j->checkpoint_pending = 0;
  if (why) {
    snprintf(j->error, sizeof(j->error), "its final state could not be written: %.400s", why);
    j->state = JOB_FAILED;
  } else {
    j->state = j->end_state;
  }
  store_put_job(d, j);
  ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id}, "job %llu %s\n",
                (unsigned long long)j->id, job_state_name(j->state));
  fault_point(4);
  if (j->delete_pending) job_delete(d, j); /* callers do not touch `j` after this */
}

typedef struct {
  daemon_t *d;
  uint64_t job_id;
} final_arg_t;

/* images.c's answer for a job's final image (`arg`, a final_arg_t). */
static void final_written(void *arg, image_blob_t *blob, int status, const char *msg) {
  final_arg_t *a = arg;
  daemon_t *d = a->d;
  if (blob) image_blob_release(d, blob);
  job_t *j = job_find(d, a->job_id);
  free(a);
  if (j && j->state == JOB_FINISHING) job_end_visible(d, j, status == 200 ? NULL : msg);
}

static void ckpt_after(uv_work_t *req, int status) {
  ckpt_work_t *w = req->data;
  daemon_t *d = w->d;
  job_t *j = job_find(d, w->job_id);
  if (status == 0 && w->err)
    ibpt_log_line(IBPT_LOG_ERROR, &(ibpt_log_fields_t){.job = w->job_id},
                  "ibpt-daemon: job %llu: %s\n", (unsigned long long)w->job_id, w->diag.msg);
  if (j) {
    j->checkpoint_pending = 0;
    if (w->finish) {
      if (w->err) {
        job_end_visible(d, j, w->diag.msg);
      } else if (j->merged[0] + j->merged[1] > 0) {
        /* The final image next (images.c), then the end is visible. */
        final_arg_t *a = malloc(sizeof(*a));
        if (!a) {
          job_end_visible(d, j, "out of memory");
        } else {
          *a = (final_arg_t){d, j->id};
          j->checkpoint_pending = 1;
          job_write_final(d, j, final_written, a);
        }
      } else {
        job_end_visible(d, j, NULL);
      }
    } else if (j->state == JOB_FINISHING) {
      /* The end waited for this periodic checkpoint. */
      ckpt_start(d, j, 1, j->end_state);
    }
  }
  free(w->ckpt.base);
  free(w);
}

/* Whether `a` is the first assignment of its range in the daemon's list:
 * an overdue assignment and its twins (assignments.c) share one range,
 * which a checkpoint lists once (its loader refuses overlapping ranges). */
static int first_of_range(daemon_t *d, const assignment_t *a) {
  if (!a->twinned) return 1; /* no other shares its range */
  for (const assignment_t *x = d->assignments; x != a; x = x->next)
    if (x->job == a->job && x->technique == a->technique && x->sample_begin == a->sample_begin &&
        x->sample_count == a->sample_count)
      return 0;
  return 1;
}

/* Serialises a job's state on the loop into a sealed checkpoint. */
static int ckpt_snapshot(daemon_t *d, const job_t *j, int ended, ibpt_buf_t *out) {
  state_ckpt_t c;
  memset(&c, 0, sizeof(c));
  c.job = (state_job_t){j->width, j->height, {j->ratio[0], j->ratio[1]}, {j->spp_target[0], j->spp_target[1]}};
  uint32_t n[2] = {0, 0};
  for (int t = 0; t < 2; t++)
    for (range_t *r = j->holes[t]; r; r = r->next) n[t]++;
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->job == j && a->technique < 2 && first_of_range(d, a)) n[a->technique]++;
  if (n[0] > STATE_MAX_RANGES || n[1] > STATE_MAX_RANGES) return IBPT_ETOOBIG;
  int err = 0;
  for (int t = 0; t < 2 && !err; t++)
    if (n[t] && !(c.ranges[t] = malloc((size_t)n[t] * 8))) err = IBPT_ENOMEM;
  if (!err) {
    for (int t = 0; t < 2; t++)
      for (range_t *r = j->holes[t]; r; r = r->next) {
        if (!r->count) continue; /* nothing to hand out; the loader refuses empty ranges */
        c.ranges[t][2 * c.num_ranges[t]] = r->begin;
        c.ranges[t][2 * c.num_ranges[t]++ + 1] = r->count;
      }
    /* Assignments in flight are unmerged ranges like the holes: after a
     * restart they are handed out again at once. */
    for (assignment_t *a = d->assignments; a; a = a->next)
      if (a->job == j && a->technique < 2 && first_of_range(d, a)) {
        c.ranges[a->technique][2 * c.num_ranges[a->technique]] = a->sample_begin;
        c.ranges[a->technique][2 * c.num_ranges[a->technique]++ + 1] = a->sample_count;
      }
    for (int t = 0; t < 2; t++) {
      c.merged[t] = j->merged[t];
      c.next_sample[t] = j->next_sample[t];
      c.sum[t] = j->sum[t];
    }
    c.ended = (uint32_t)ended;
    c.rays = j->rays;
    c.device_seconds = j->device_seconds;
    c.elapsed = job_elapsed(d, j);
    err = state_ckpt_encode(&c, out);
  }
  free(c.ranges[0]);
  free(c.ranges[1]);
  return err;
}

/* Queues a checkpoint (finish: the job's end, with its image) in the
 * thread pool. Returns 0 or a code. */
static int ckpt_start(daemon_t *d, job_t *j, int finish, job_state_t state) {
  ckpt_work_t *w = calloc(1, sizeof(*w));
  if (!w) return IBPT_ENOMEM;
  int err = ckpt_snapshot(d, j, finish, &w->ckpt);
  if (!err) {
    w->d = d;
    w->job_id = j->id;
    w->finish = finish;
    w->state = state;
    snprintf(w->dir, sizeof(w->dir), "%s/state", j->dir);
    w->req.data = w;
    err = uv_queue_work(d->loop, &w->req, ckpt_work, ckpt_after) != 0 ? IBPT_EIO : 0;
  }
  if (err) {
    free(w->ckpt.base);
    free(w);
    return err;
  }
  j->checkpoint_pending = 1;
  j->checkpointed_merged = j->merged[0] + j->merged[1];
  return 0;
}

void store_job_end(daemon_t *d, job_t *j, job_state_t state) {
  fault_point(1);
  j->state = JOB_FINISHING;
  j->end_state = state;
  /* One writer of the job's files at a time: a periodic checkpoint in
   * flight hands over to the end in its after-work callback. */
  if (j->checkpoint_pending) return;
  if (ckpt_start(d, j, 1, state) != 0) {
    snprintf(j->error, sizeof(j->error), "its final state could not be written: out of memory");
    j->state = JOB_FAILED;
    store_put_job(d, j);
  }
}

/* At shutdown: written before the process exits. */
static void ckpt_sync(daemon_t *d, job_t *j) {
  ibpt_buf_t b;
  char dir[600], path[700];
  snprintf(dir, sizeof(dir), "%s/state", j->dir);
  snprintf(path, sizeof(path), "%s/checkpoint.bin", dir);
  if (ckpt_snapshot(d, j, 0, &b) != 0 || ibpt_mkdir_p(dir) != 0 || ibpt_file_write_atomic(path, b.base, b.len) != 0)
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: checkpoint %s failed\n", path);
  free(b.base);
}

void store_checkpoint_all(daemon_t *d, int sync) {
  for (job_t *j = d->jobs; j; j = j->next) {
    if (j->state != JOB_RUNNING && j->state != JOB_QUEUED) continue;
    if (j->checkpoint_pending || (!sync && j->merged[0] + j->merged[1] == j->checkpointed_merged)) continue;
    /* ratio=auto: no periodic checkpoint before the split is chosen, so
     * that none holds the targets the choice replaces (the database row
     * and the checkpoint must agree after a crash; plan_ratio_auto). */
    if (!sync && j->ratio_auto == 1) continue;
    if (sync) ckpt_sync(d, j);
    else ckpt_start(d, j, 0, j->state);
  }
  store_put_meta(d, "next_assignment_id", d->next_assignment_id + 1000000);
}

/* ---- forgetting ---- */

static void tree_work(uv_work_t *req) {
  char *path = req->data;
  if (state_tree_remove(path) != 0)
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: cannot remove %s: %s\n", path,
                  strerror(errno));
}

static void tree_after(uv_work_t *req, int status) {
  (void)status;
  free(req->data);
  free(req);
}

void store_remove_folder(daemon_t *d, const char *path) {
  uv_work_t *req = malloc(sizeof(*req));
  char *copy = strdup(path);
  if (!req || !copy || (req->data = copy, uv_queue_work(d->loop, req, tree_work, tree_after) != 0)) {
    if (copy) state_tree_remove(copy);
    free(copy);
    free(req);
  }
}

void store_forget_job(daemon_t *d, const job_t *j) {
  sqlite3_stmt *st;
  if (d->db && sqlite3_prepare_v2(d->db, "DELETE FROM jobs WHERE id = ?", -1, &st, NULL) == SQLITE_OK) {
    sqlite3_bind_int64(st, 1, (sqlite3_int64)j->id);
    if (sqlite3_step(st) != SQLITE_DONE)
      ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: sqlite: %s\n", sqlite3_errmsg(d->db));
    sqlite3_finalize(st);
  }
  /* The row first: a crash in between leaves a folder without a row, which
   * the next start removes. */
  store_remove_folder(d, j->dir);
}

/* ---- loading ---- */

/* A job whose state files cannot be trusted: kept, failed, with the reason. */
static void quarantine(daemon_t *d, job_t *j, const char *what, const char *why) {
  snprintf(j->error, sizeof(j->error), "quarantined: %s: %.400s", what, why);
  ibpt_log_line(IBPT_LOG_WARN, &(ibpt_log_fields_t){.job = j->id}, "ibpt-daemon: job %llu %s\n",
                (unsigned long long)j->id, j->error);
  for (int t = 0; t < 2; t++) {
    memset(j->sum[t], 0, (size_t)j->width * j->height * 3 * sizeof(double));
    j->merged[t] = 0;
  }
  j->state = JOB_FAILED;
  j->finished_ms = daemon_now_ms(d);
  store_put_job(d, j);
}

/* A job whose scene cannot be loaded has no film: a bare record. */
static job_t *quarantine_bare(daemon_t *d, uint64_t id, const char *name, const char *why) {
  job_t *j = calloc(1, sizeof(*j));
  if (!j) return NULL;
  j->id = id;
  snprintf(j->name, sizeof(j->name), "%s", name && *name ? name : "job");
  snprintf(j->dir, sizeof(j->dir), "%s/jobs/%llu", d->data_dir, (unsigned long long)id);
  j->sum[0] = calloc(1, sizeof(double));
  j->sum[1] = calloc(1, sizeof(double));
  job_t **it = &d->jobs;
  while (*it) it = &(*it)->next;
  *it = j;
  d->num_jobs++;
  quarantine(d, j, "scene.bin", why);
  return j;
}

/* Restores a job's counts, sums and unmerged ranges from its checkpoint.
 * Returns 0 (restored, or none yet: the job starts from nothing), or
 * IBPT_EFORMAT with the reason. */
static int load_checkpoint(job_t *j, job_state_t state, ibpt_diag_t *diag) {
  char path[700];
  snprintf(path, sizeof(path), "%s/state/checkpoint.bin", j->dir);
  ibpt_buf_t b;
  if (access(path, F_OK) != 0 && errno == ENOENT) {
    if (state == JOB_DONE) return ibpt_diag_set(diag, IBPT_EFORMAT, "done, but it has no checkpoint");
    return 0;
  }
  ibpt_diag_t rd = {{0}};
  if (ibpt_file_read(path, state_ckpt_max_bytes(j->width, j->height), &b, &rd) != 0)
    return ibpt_diag_set(diag, IBPT_EFORMAT, "%.400s", rd.msg);
  state_job_t e = {j->width, j->height, {j->ratio[0], j->ratio[1]}, {j->spp_target[0], j->spp_target[1]}};
  state_ckpt_t c;
  int err = state_ckpt_parse(b.base, b.len, &e, &c, diag);
  if (!err && state == JOB_DONE && !c.ended) err = ibpt_diag_set(diag, IBPT_EFORMAT, "done, but not ended");
  for (int t = 0; t < 2 && !err; t++)
    if (state == JOB_DONE && j->time_limit <= 0 && j->ratio[t] && c.merged[t] != j->spp_target[t])
      err = ibpt_diag_set(diag, IBPT_EFORMAT, "done with %llu of %u samples", (unsigned long long)c.merged[t],
                          j->spp_target[t]);
  if (!err) {
    for (int t = 0; t < 2; t++) {
      j->merged[t] = c.merged[t];
      j->next_sample[t] = c.next_sample[t];
      state_ckpt_sums(&c, t, j->sum[t]);
      /* Unmerged ranges go back to the holes at once: a result for one of
       * them from before the restart names an assignment this daemon does
       * not know, and is dropped. */
      for (uint32_t i = 0; i < c.num_ranges[t]; i++)
        job_return_range(j, (uint32_t)t, c.ranges[t][2 * i], c.ranges[t][2 * i + 1]);
    }
    j->rays = c.rays;
    j->device_seconds = c.device_seconds;
    j->elapsed_before = c.elapsed;
    j->checkpointed_merged = j->merged[0] + j->merged[1];
  }
  state_ckpt_free(&c);
  free(b.base);
  return err;
}

/* Removes the job folders the database has no row for (a submission cut
 * off by a crash, a forgotten job whose folder outlived its row), and the
 * previous run's temporary images. */
static void sweep_folders(daemon_t *d) {
  uint64_t kept = get_meta(d, "kept_folders"); /* left by --reset-db */
  char path[600];
  /* Image files of requests a previous run was serving when it stopped. */
  snprintf(path, sizeof(path), "%s/tmp", d->data_dir);
  if (state_tree_remove(path) != 0)
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: cannot empty %s: %s\n", path,
                  strerror(errno));
  snprintf(path, sizeof(path), "%s/jobs", d->data_dir);
  DIR *dir = opendir(path);
  if (!dir) return;
  struct dirent *e;
  while ((e = readdir(dir))) {
    char *end;
    unsigned long long id = strtoull(e->d_name, &end, 10);
    if (e->d_name[0] < '1' || e->d_name[0] > '9' || *end || id > d->next_job_id || id <= kept || job_find(d, id))
      continue;
    char sub[900];
    snprintf(sub, sizeof(sub), "%s/%s", path, e->d_name);
    ibpt_log_line(IBPT_LOG_INFO, NULL, "ibpt-daemon: removing %s: no job of the database owns it\n",
                  sub);
    state_tree_remove(sub);
  }
  closedir(dir);
}

int store_load(daemon_t *d) {
  if (!d->db) return 0;
  d->next_assignment_id = get_meta(d, "next_assignment_id");
  uint64_t next_job = get_meta(d, "next_job_id");
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(d->db, "SELECT " JOB_COLUMNS " FROM jobs ORDER BY id", -1, &st, NULL) != SQLITE_OK) return -1;
  int n = 0;
  while (sqlite3_step(st) == SQLITE_ROW) {
    uint64_t id = (uint64_t)sqlite3_column_int64(st, 0);
    if (id > next_job) next_job = id;
    const char *name = (const char *)sqlite3_column_text(st, 1);
    int state_num = sqlite3_column_int(st, 2);
    int paused = state_num == JOB_STORED_PAUSED;
    if (paused) state_num = JOB_QUEUED;
    job_state_t state = state_num >= 0 && state_num <= JOB_FAILED ? (job_state_t)state_num : JOB_FAILED;
    char path[700];
    snprintf(path, sizeof(path), "%s/jobs/%llu/state/scene.bin", d->data_dir, (unsigned long long)id);
    ibpt_buf_t file, blob = {0};
    ibpt_diag_t diag = {{0}};
    int err = ibpt_file_read(path, (size_t)IBPT_SCENE_BLOB_MAX + STATE_HEADER_BYTES, &file, &diag);
    if (!err) {
      err = state_scene_parse(file.base, file.len, &blob, &diag);
      free(file.base);
    }
    const char *hash = (const char *)sqlite3_column_text(st, 13);
    char got[65];
    if (!err) {
      ibpt_sha256_hex(blob.base, blob.len, got);
      if (!hash || strcmp(hash, got))
        err = ibpt_diag_set(&diag, IBPT_EFORMAT, "its SHA-256 %.16s... is not the job's %.16s...", got,
                            hash ? hash : "");
    }
    if (err) {
      free(blob.base);
      if (quarantine_bare(d, id, name, diag.msg)) n++;
      continue;
    }
    uint32_t ratio[2] = {(uint32_t)sqlite3_column_int(st, 4), (uint32_t)sqlite3_column_int(st, 5)};
    int tech = sqlite3_column_int(st, 3);
    ibpt_diag_t cdiag;
    job_t *j = job_create_hashed(d, got, id, name ? name : "job", blob.base, blob.len, tech, ratio[0] || ratio[1] ? ratio : (uint32_t[2]){1, 1},
                          sqlite3_column_int(st, 6), 0, sqlite3_column_double(st, 9),
                          (uint32_t)sqlite3_column_int64(st, 10), &cdiag);
    if (!j) continue;
    j->ratio[0] = ratio[0];
    j->ratio[1] = ratio[1];
    j->spp_target[0] = (uint32_t)sqlite3_column_int64(st, 7);
    j->spp_target[1] = (uint32_t)sqlite3_column_int64(st, 8);
    const char *created = (const char *)sqlite3_column_text(st, 11);
    if (created) snprintf(j->created_iso, sizeof(j->created_iso), "%s", created);
    const char *error = (const char *)sqlite3_column_text(st, 12);
    if (error) snprintf(j->error, sizeof(j->error), "%s", error);
    j->group = (uint64_t)sqlite3_column_int64(st, 14);
    int64_t frame = sqlite3_column_int64(st, 15);
    j->frame = frame >= -IBPT_FRAME_MAX && frame <= IBPT_FRAME_MAX ? (int32_t)frame : 0;
    n++;
    if (!strncmp(j->error, "quarantined: ", 13)) {
      j->state = JOB_FAILED; /* stays as it was found */
      j->finished_ms = daemon_now_ms(d);
      continue;
    }
    if (state_num < 0 || state_num > JOB_FAILED) {
      ibpt_diag_set(&diag, IBPT_EFORMAT, "state %d in the database is not a state", state_num);
      quarantine(d, j, "ibpt.db", diag.msg);
      continue;
    }
    if (load_checkpoint(j, state, &diag) != 0) {
      quarantine(d, j, "checkpoint.bin", diag.msg);
      continue;
    }
    if (state == JOB_RUNNING || state == JOB_QUEUED || state == JOB_PREPARING) {
      j->state = JOB_QUEUED; /* runs again when a device asks, or ends at once if it has everything */
      j->paused = paused;
    } else {
      j->state = state;
      j->finished_ms = daemon_now_ms(d);
    }
  }
  sqlite3_finalize(st);
  if (next_job > d->next_job_id) d->next_job_id = next_job;
  sweep_folders(d);
  return n;
}
