/*
 * Persistence: jobs in SQLite (DATA/ibpt.db), each job's compiled scene in
 * DATA/jobs/ID/scene.bin, and its merged sums in DATA/jobs/ID/checkpoint.bin,
 * written atomically (write, fsync, rename, fsync of the folder) from a
 * snapshot taken on the loop. A checkpoint records the sums, the merged
 * counts and every sample range not merged yet (holes; assignments in
 * flight, listed as such; everything from next_sample on), so that a daemon restarted
 * after kill -9 hands out exactly the missing ranges: no index merged twice,
 * none skipped. Assignments in flight at the checkpoint come back as
 * orphans for a grace period, so that a worker holding a finished result
 * for one can still hand it in.
 */
#include <errno.h>
#include <fcntl.h>
#include <sqlite3.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "ibpt/scene.h"
#include "internal.h"

#define CKPT_MAGIC 0x43504249u /* "IBPC" */
#define CKPT_VERSION 1u
/* Ranges a checkpoint may list per technique (holes and orphans). */
#define CKPT_MAX_RANGES 65536u

typedef struct {
  uint32_t magic, version, width, height;
  uint64_t merged[2];
  uint32_t next_sample[2];
  uint32_t num_ranges[2];
  uint32_t num_orphans;
  uint32_t pad;
  uint64_t rays;
  double device_seconds, elapsed;
} ckpt_header_t;

typedef struct {
  uint64_t id;
  uint32_t technique, begin, count, pad;
} ckpt_orphan_t;

static int exec_sql(sqlite3 *db, const char *sql) {
  char *err = NULL;
  int rc = sqlite3_exec(db, sql, NULL, NULL, &err);
  if (rc != SQLITE_OK) {
    fprintf(stderr, "ibpt-daemon: sqlite: %s\n", err ? err : sqlite3_errstr(rc));
    sqlite3_free(err);
    return -1;
  }
  return 0;
}

int store_open(daemon_t *d, ibpt_diag_t *diag) {
  char path[600];
  snprintf(path, sizeof(path), "%s/ibpt.db", d->data_dir);
  sqlite3 *db;
  if (sqlite3_open(path, &db) != SQLITE_OK) {
    int err = ibpt_diag_set(diag, IBPT_EIO, "cannot open %s: %s", path, sqlite3_errmsg(db));
    sqlite3_close(db);
    return err;
  }
  if (exec_sql(db, "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;"
                   "CREATE TABLE IF NOT EXISTS jobs(id INTEGER PRIMARY KEY, name TEXT, state INTEGER,"
                   " technique INTEGER, ratio_pt INTEGER, ratio_lt INTEGER, priority INTEGER,"
                   " spp_pt INTEGER, spp_lt INTEGER, time_limit REAL, seed INTEGER, created TEXT,"
                   " error TEXT, scene_hash TEXT);"
                   "CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value INTEGER);") != 0) {
    sqlite3_close(db);
    return ibpt_diag_set(diag, IBPT_EIO, "cannot create the tables in %s", path);
  }
  d->db = db;
  return 0;
}

void store_close(daemon_t *d) {
  if (d->db) sqlite3_close(d->db);
  d->db = NULL;
}

void store_put_meta(daemon_t *d, const char *key, uint64_t value) {
  if (!d->db) return;
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(d->db, "INSERT OR REPLACE INTO meta(key, value) VALUES(?, ?)", -1, &st, NULL) != SQLITE_OK)
    return;
  sqlite3_bind_text(st, 1, key, -1, SQLITE_STATIC);
  sqlite3_bind_int64(st, 2, (sqlite3_int64)value);
  sqlite3_step(st);
  sqlite3_finalize(st);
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

void store_put_job(daemon_t *d, const job_t *j) {
  if (!d->db) return;
  sqlite3_stmt *st;
  const char *sql = "INSERT OR REPLACE INTO jobs(id, name, state, technique, ratio_pt, ratio_lt, priority,"
                    " spp_pt, spp_lt, time_limit, seed, created, error, scene_hash)"
                    " VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)";
  if (sqlite3_prepare_v2(d->db, sql, -1, &st, NULL) != SQLITE_OK) return;
  sqlite3_bind_int64(st, 1, (sqlite3_int64)j->id);
  sqlite3_bind_text(st, 2, j->name, -1, SQLITE_STATIC);
  sqlite3_bind_int(st, 3, (int)j->state);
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
  if (sqlite3_step(st) != SQLITE_DONE) fprintf(stderr, "ibpt-daemon: sqlite: %s\n", sqlite3_errmsg(d->db));
  sqlite3_finalize(st);
}

/* ---- checkpoints ---- */

typedef struct {
  uv_work_t req;
  daemon_t *d;
  uint64_t job_id;
  char path[700];
  char *data;
  size_t len;
  int err;
} ckpt_work_t;

static void ckpt_work(uv_work_t *req) {
  ckpt_work_t *w = req->data;
  w->err = ibpt_file_write_atomic(w->path, w->data, w->len);
}

static void ckpt_after(uv_work_t *req, int status) {
  ckpt_work_t *w = req->data;
  job_t *j = job_find(w->d, w->job_id);
  if (j) j->checkpoint_pending = 0;
  if (status == 0 && w->err) fprintf(stderr, "ibpt-daemon: checkpoint %s failed: %s\n", w->path, strerror(errno));
  free(w->data);
  free(w);
}

/* Serialises a job's state on the loop; returns the buffer (malloc'ed). */
static char *ckpt_snapshot(daemon_t *d, const job_t *j, size_t *len) {
  uint32_t nr[2] = {0, 0}, no = 0;
  for (int t = 0; t < 2; t++)
    for (range_t *r = j->holes[t]; r; r = r->next) nr[t]++;
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->job == j) no++;
  if (nr[0] > CKPT_MAX_RANGES || nr[1] > CKPT_MAX_RANGES || no > CKPT_MAX_RANGES) return NULL;
  size_t pixels = (size_t)j->width * j->height;
  size_t n = sizeof(ckpt_header_t) + (size_t)(nr[0] + nr[1]) * 8 + (size_t)no * sizeof(ckpt_orphan_t) +
             2 * pixels * 3 * sizeof(double);
  char *b = malloc(n);
  if (!b) return NULL;
  ckpt_header_t h;
  memset(&h, 0, sizeof(h));
  h.magic = CKPT_MAGIC;
  h.version = CKPT_VERSION;
  h.width = j->width;
  h.height = j->height;
  for (int t = 0; t < 2; t++) {
    h.merged[t] = j->merged[t];
    h.next_sample[t] = j->next_sample[t];
    h.num_ranges[t] = nr[t];
  }
  h.num_orphans = no;
  h.rays = j->rays;
  h.device_seconds = j->device_seconds;
  h.elapsed = j->started_ms ? (double)(daemon_now_ms(d) - j->started_ms) / 1000.0 + j->elapsed_before : j->elapsed_before;
  char *p = b;
  memcpy(p, &h, sizeof(h));
  p += sizeof(h);
  for (uint32_t t = 0; t < 2; t++) {
    for (range_t *r = j->holes[t]; r; r = r->next) {
      memcpy(p, &r->begin, 4);
      memcpy(p + 4, &r->count, 4);
      p += 8;
    }
  }
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->job == j) {
      ckpt_orphan_t o = {a->id, a->technique, a->sample_begin, a->sample_count, 0};
      memcpy(p, &o, sizeof(o));
      p += sizeof(o);
    }
  memcpy(p, j->sum[0], pixels * 3 * sizeof(double));
  p += pixels * 3 * sizeof(double);
  memcpy(p, j->sum[1], pixels * 3 * sizeof(double));
  *len = n;
  return b;
}

void store_checkpoint(daemon_t *d, job_t *j, int sync) {
  if (j->checkpoint_pending) return;
  size_t len;
  char *data = ckpt_snapshot(d, j, &len);
  if (!data) return;
  char path[700];
  snprintf(path, sizeof(path), "%s/checkpoint.bin", j->dir);
  j->checkpointed_merged = j->merged[0] + j->merged[1];
  if (sync) {
    /* At shutdown: written before the process exits. */
    if (ibpt_file_write_atomic(path, data, len) != 0) fprintf(stderr, "ibpt-daemon: checkpoint %s failed\n", path);
    free(data);
    return;
  }
  ckpt_work_t *w = calloc(1, sizeof(*w));
  if (!w) {
    free(data);
    return;
  }
  w->d = d;
  w->job_id = j->id;
  snprintf(w->path, sizeof(w->path), "%s", path);
  w->data = data;
  w->len = len;
  w->req.data = w;
  j->checkpoint_pending = 1;
  if (uv_queue_work(d->loop, &w->req, ckpt_work, ckpt_after) != 0) {
    j->checkpoint_pending = 0;
    free(data);
    free(w);
  }
}

void store_checkpoint_all(daemon_t *d, int sync) {
  for (job_t *j = d->jobs; j; j = j->next)
    if ((j->state == JOB_RUNNING || j->state == JOB_QUEUED) &&
        (sync || j->merged[0] + j->merged[1] != j->checkpointed_merged))
      store_checkpoint(d, j, sync);
  store_put_meta(d, "next_assignment_id", d->next_assignment_id + 1000000);
  store_put_meta(d, "next_job_id", d->next_job_id);
}

/* Restores a job's counts, sums and unmerged ranges; 0 if there was no
 * usable checkpoint (the job starts from nothing). */
static int load_checkpoint(daemon_t *d, job_t *j) {
  char path[700];
  snprintf(path, sizeof(path), "%s/checkpoint.bin", j->dir);
  ibpt_buf_t b;
  ibpt_diag_t diag;
  size_t pixels = (size_t)j->width * j->height;
  if (ibpt_file_read(path, sizeof(ckpt_header_t) + 2 * CKPT_MAX_RANGES * 8 + CKPT_MAX_RANGES * sizeof(ckpt_orphan_t) +
                          2 * pixels * 3 * sizeof(double), &b, &diag) != 0)
    return 0;
  ckpt_header_t h;
  int ok = b.len >= sizeof(h);
  if (ok) memcpy(&h, b.base, sizeof(h));
  ok = ok && h.magic == CKPT_MAGIC && h.version == CKPT_VERSION && h.width == j->width && h.height == j->height &&
       h.num_ranges[0] <= CKPT_MAX_RANGES && h.num_ranges[1] <= CKPT_MAX_RANGES && h.num_orphans <= CKPT_MAX_RANGES;
  size_t need = ok ? sizeof(h) + (size_t)(h.num_ranges[0] + h.num_ranges[1]) * 8 +
                         (size_t)h.num_orphans * sizeof(ckpt_orphan_t) + 2 * pixels * 3 * sizeof(double)
                   : 0;
  if (!ok || b.len != need) {
    fprintf(stderr, "ibpt-daemon: job %llu: checkpoint %s is damaged; the job starts over\n",
            (unsigned long long)j->id, path);
    free(b.base);
    return 0;
  }
  const char *p = b.base + sizeof(h);
  for (int t = 0; t < 2; t++) {
    j->merged[t] = h.merged[t];
    j->next_sample[t] = h.next_sample[t];
    for (uint32_t i = 0; i < h.num_ranges[t]; i++, p += 8) {
      uint32_t begin, count;
      memcpy(&begin, p, 4);
      memcpy(&count, p + 4, 4);
      job_return_range(j, (uint32_t)t, begin, count);
    }
  }
  /* Assignments in flight at the checkpoint come back as orphans: a worker
   * may still hand one in; unclaimed, its range returns to the holes. */
  uint64_t now = daemon_now_ms(d);
  for (uint32_t i = 0; i < h.num_orphans; i++, p += sizeof(ckpt_orphan_t)) {
    ckpt_orphan_t o;
    memcpy(&o, p, sizeof(o));
    orphan_add(d, j, o.id, o.technique, o.begin, o.count, now);
  }
  memcpy(j->sum[0], p, pixels * 3 * sizeof(double));
  memcpy(j->sum[1], p + pixels * 3 * sizeof(double), pixels * 3 * sizeof(double));
  j->rays = h.rays;
  j->device_seconds = h.device_seconds;
  j->elapsed_before = h.elapsed;
  j->checkpointed_merged = j->merged[0] + j->merged[1];
  free(b.base);
  return 1;
}

int store_load(daemon_t *d) {
  if (!d->db) return 0;
  d->next_assignment_id = get_meta(d, "next_assignment_id");
  uint64_t next_job = get_meta(d, "next_job_id");
  sqlite3_stmt *st;
  const char *sql = "SELECT id, name, state, technique, ratio_pt, ratio_lt, priority, spp_pt, spp_lt,"
                    " time_limit, seed, created, error FROM jobs ORDER BY id";
  if (sqlite3_prepare_v2(d->db, sql, -1, &st, NULL) != SQLITE_OK) return -1;
  int n = 0;
  while (sqlite3_step(st) == SQLITE_ROW) {
    uint64_t id = (uint64_t)sqlite3_column_int64(st, 0);
    if (id > next_job) next_job = id;
    char dir[600], path[700];
    snprintf(dir, sizeof(dir), "%s/jobs/%llu", d->data_dir, (unsigned long long)id);
    snprintf(path, sizeof(path), "%s/scene.bin", dir);
    ibpt_buf_t blob;
    ibpt_diag_t diag;
    if (ibpt_file_read(path, IBPT_SCENE_BLOB_MAX, &blob, &diag) != 0 ||
        ibpt_scene_validate(blob.base, blob.len, &diag) != 0) {
      fprintf(stderr, "ibpt-daemon: job %llu: %s; skipped\n", (unsigned long long)id, diag.msg);
      free(blob.base);
      continue;
    }
    uint32_t ratio[2] = {(uint32_t)sqlite3_column_int(st, 4), (uint32_t)sqlite3_column_int(st, 5)};
    int tech = sqlite3_column_int(st, 3);
    const char *name = (const char *)sqlite3_column_text(st, 1);
    ibpt_diag_t cdiag;
    job_t *j = job_create(d, id, name ? name : "job", blob.base, blob.len, tech, ratio[0] || ratio[1] ? ratio : (uint32_t[2]){1, 1},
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
    job_state_t state = (job_state_t)sqlite3_column_int(st, 2);
    load_checkpoint(d, j);
    if (state == JOB_RUNNING || state == JOB_QUEUED || state == JOB_PREPARING) {
      j->state = JOB_QUEUED; /* runs again when a device asks */
    } else {
      j->state = state;
      j->finished_ms = daemon_now_ms(d);
    }
    n++;
  }
  sqlite3_finalize(st);
  if (next_job > d->next_job_id) d->next_job_id = next_job;
  return n;
}
