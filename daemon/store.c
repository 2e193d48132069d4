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
#include <stdatomic.h>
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
#include "joblog.h"
#include "state_file.h"
#include "submit.h"

/* The database's PRAGMA user_version: 2 is the jobs table of this layout
 * (input/ and state/ folders); 0 with tables is the layout before it; 3
 * adds each job's animation group and frame (daemon/frames.c), to which
 * a schema-2 database is migrated (its jobs are stills: group 0); 4 adds
 * the admin states of workers by name (worker_admin) and the jobs' event
 * logs (job_log: one row per kept entry, the slot it holds in the job's
 * bounded log, daemon/jobinfo.c), to which a schema-3 database is
 * migrated (no worker drained, every log empty); 5 adds each job's PT
 * multiplier map K (pt_boost, issue 11), to which a schema-4 database is
 * migrated (its jobs rendered without the map: K = 1); 6 adds each job's
 * frames per second (fps: the glTF animation time its frame was compiled
 * at, so that a recompile of its kept input gives the same scene), to
 * which a schema-5 database is migrated (the default its recompile used,
 * IBPT_FPS_DEFAULT). */
#define STORE_SCHEMA 6
/* IBPT_FPS_DEFAULT as SQL text (the fps column's default). */
#define STORE_STR_(x) #x
#define STORE_STR(x) STORE_STR_(x)
#define STORE_FPS_DEFAULT STORE_STR(IBPT_FPS_DEFAULT)
#define STORE_TABLES_4                                                                                      \
  "CREATE TABLE IF NOT EXISTS worker_admin(name TEXT PRIMARY KEY, admin INTEGER NOT NULL);"                 \
  " CREATE TABLE IF NOT EXISTS job_log(job INTEGER NOT NULL, slot INTEGER NOT NULL, seq INTEGER NOT NULL,"  \
  " wall REAL NOT NULL, event TEXT, message TEXT, PRIMARY KEY(job, slot));"

/* Runs `sql` (one or more statements); 0, or IBPT_EIO (logged). */
static int exec_sql(sqlite3 *db, const char *sql) {
  char *err = NULL;
  int rc = sqlite3_exec(db, sql, NULL, NULL, &err);
  if (rc != SQLITE_OK) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: sqlite: %s\n",
                  err ? err : sqlite3_errstr(rc));
    sqlite3_free(err);
    return IBPT_EIO;
  }
  return 0;
}

/* The IBPT_E* class of the last failure on `db`: IBPT_ENOSPC for a full
 * database or disk, else IBPT_EIO. */
static int db_err(sqlite3 *db) { return sqlite3_errcode(db) == SQLITE_FULL ? IBPT_ENOSPC : IBPT_EIO; }

/* One integer from a query, or -1 when it fails: a sentinel, not an error
 * code (the queries count rows or read user_version, never negative). */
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
  " scene_hash, group_id, frame, pt_boost, fps"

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
                     " frame INTEGER NOT NULL DEFAULT 0, pt_boost INTEGER NOT NULL DEFAULT 1,"
                     " fps REAL NOT NULL DEFAULT " STORE_FPS_DEFAULT ");"
                     "CREATE TABLE meta(key TEXT PRIMARY KEY, value INTEGER);" STORE_TABLES_4
                     "PRAGMA user_version = 6;") != 0)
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
  if (version == 3 && tables > 0) { /* schema 3 -> 4: no admin state, empty logs */
    if (exec_sql(db, "BEGIN; " STORE_TABLES_4 " PRAGMA user_version = 4; COMMIT;") != 0) {
      exec_sql(db, "ROLLBACK");
      return ibpt_diag_set(diag, IBPT_EIO, "database %s: cannot migrate schema 3 to 4", path);
    }
    ibpt_log_info("database %s migrated from schema 3 to 4 (worker states, job logs)\n", path);
    version = 4;
  }
  if (version == 4 && tables > 0) { /* schema 4 -> 5: every job rendered without the PT map (K = 1) */
    sqlite3_stmt *has;
    int have = sqlite3_prepare_v2(db, "SELECT pt_boost FROM jobs LIMIT 0", -1, &has, NULL) == SQLITE_OK;
    if (have) sqlite3_finalize(has); /* the column is there already: only the version */
    if (exec_sql(db, have ? "PRAGMA user_version = 5;"
                          : "BEGIN; ALTER TABLE jobs ADD COLUMN pt_boost INTEGER NOT NULL DEFAULT 1;"
                            " PRAGMA user_version = 5; COMMIT;") != 0) {
      exec_sql(db, "ROLLBACK");
      return ibpt_diag_set(diag, IBPT_EIO, "database %s: cannot migrate schema 4 to 5", path);
    }
    ibpt_log_info("database %s migrated from schema 4 to 5 (pt_boost: its jobs keep K = 1)\n", path);
    version = 5;
  }
  if (version == 5 && tables > 0) { /* schema 5 -> 6: every animation at the default fps its recompile used */
    sqlite3_stmt *has;
    int have = sqlite3_prepare_v2(db, "SELECT fps FROM jobs LIMIT 0", -1, &has, NULL) == SQLITE_OK;
    if (have) sqlite3_finalize(has); /* the column is there already: only the version */
    if (exec_sql(db, have ? "PRAGMA user_version = 6;"
                          : "BEGIN; ALTER TABLE jobs ADD COLUMN fps REAL NOT NULL DEFAULT " STORE_FPS_DEFAULT ";"
                            " PRAGMA user_version = 6; COMMIT;") != 0) {
      exec_sql(db, "ROLLBACK");
      return ibpt_diag_set(diag, IBPT_EIO, "database %s: cannot migrate schema 5 to 6", path);
    }
    ibpt_log_info("database %s migrated from schema 5 to 6 (fps: its animations at %s)\n", path, STORE_FPS_DEFAULT);
    version = 6;
  }
  if (version != STORE_SCHEMA)
    return ibpt_diag_set(diag, IBPT_EIO,
                         "database %s has schema %lld, this daemon reads %d (a data folder of an older "
                         "ibpt-daemon, whose uploads and state shared the job folders, is not loaded)",
                         path, (long long)version, STORE_SCHEMA);
  if (sqlite3_prepare_v2(db, "SELECT " JOB_COLUMNS " FROM jobs", -1, &st, NULL) != SQLITE_OK ||
      (sqlite3_finalize(st), query_int(db, "SELECT count(*) FROM meta") < 0) ||
      query_int(db, "SELECT count(*) FROM worker_admin") < 0 || query_int(db, "SELECT count(*) FROM job_log") < 0)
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
  /* busy_timeout: a write waits for the row writer's transaction (store_put_job). */
  int err = exec_sql(db, "PRAGMA journal_mode=WAL; PRAGMA synchronous=FULL; PRAGMA busy_timeout=60000;") != 0
                ? ibpt_diag_set(diag, IBPT_EIO, "database %s is damaged (cannot set its journal mode)", path)
                : check_db(db, path, diag);
  if (err) {
    sqlite3_close(db);
    return err;
  }
  d->db = db;
  return 0;
}

/* --reset-db: the database and its journal are moved aside, by name.
 * 0 (also for a file that is not there), or the -errno of a rename that
 * failed, with the reason in `diag`: the new database must not be opened
 * over the old one (or beside its stale WAL). */
static int move_db_aside(const char *path, ibpt_diag_t *diag) {
  char to[700];
  long now = (long)time(NULL);
  const char *suffix[] = {"", "-wal", "-shm"};
  for (int i = 0; i < 3; i++) {
    char from[700];
    snprintf(from, sizeof(from), "%s%s", path, suffix[i]);
    snprintf(to, sizeof(to), "%s.damaged-%ld%s", path, now, suffix[i]);
    if (rename(from, to) == 0)
      ibpt_log_line(IBPT_LOG_WARN, NULL, "ibpt-daemon: --reset-db: moved %s to %s\n", from, to);
    else if (errno != ENOENT)
      return ibpt_diag_errno(diag, errno, "--reset-db: cannot move %s aside to %s", from, to);
  }
  return 0;
}

int store_open(daemon_t *d, int reset, ibpt_diag_t *diag) {
  char path[600];
  snprintf(path, sizeof(path), "%s/ibpt.db", d->data_dir);
  /* A folder that cannot be written (a read-only mount, permissions) is
   * said so, not taken for a damaged database (whose advice, --reset-db,
   * would move a sound one aside); nothing is moved. */
  if (access(d->data_dir, W_OK) != 0 || (access(path, F_OK) == 0 && access(path, W_OK) != 0))
    return ibpt_diag_errno(diag, errno, "the data folder %s or its database %s cannot be written; not starting",
                           d->data_dir, path);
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
  if ((err = move_db_aside(path, diag)) != 0) return err;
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

/*
 * The database's writes (a commit is an fsync: milliseconds, tens on a
 * loaded disk, seconds behind another writer's lock) leave the loop: each
 * is a snapshot taken on the loop (a job's row, a log entry, a worker's
 * admin state, a counter), queued in order, and committed in the pool in
 * batches (one transaction for what queued up meanwhile); their callbacks
 * run on the loop in the same order once committed. One batch at a time,
 * so a later write never lands before an earlier one (a DELETE after a
 * row's last update, a continue's checkpoint after its row). Within a
 * batch each unit (one write, or the chained writes of a submission: its
 * rows and their tags) has a savepoint of its own: a unit the database
 * refuses fails alone, with SQLite's reason, and the others commit.
 */
typedef enum { ROW_JOB, ROW_DEL, ROW_LOG, ROW_ADMIN, ROW_META } row_kind_t;

typedef struct row_op {
  row_kind_t kind;
  int chain; /* the next write belongs to this one's unit: both or neither */
  /* ROW_LOG: entry `seq` of job `id` in `slot` */
  uint32_t slot;
  uint64_t seq;
  double wall;
  char event[16], text[120];
  /* ROW_JOB, ROW_DEL: the job (ROW_META: the value, `name` the key;
   * ROW_ADMIN: `name`'s state in `state`, and the row of `forget` deleted
   * when it is not empty) */
  uint64_t id;
  char name[128], created[32], error[512], hash[IBPT_SHA256_HEX_LEN];
  int state, technique, ratio[2], priority;
  int64_t spp[2], seed;
  uint64_t group; /* an animation's frame jobs: their group and frame */
  int64_t frame;
  int pt_boost;
  double fps;
  double time_limit;
  char require[IBPT_WIRE_MAX_TAGS * IBPT_WIRE_TAG_MAX + 1]; /* ROW_JOB of a new job: its tags ("" none) */
  char forget[IBPT_WIRE_NAME_MAX];
  char folder[512]; /* ROW_DEL: removed once the row is gone */
  store_row_cb cb;
  void *arg;
  int err;
  char why[256]; /* SQLite's reason when err */
  struct row_op *next;
} row_op_t;

typedef struct {
  uv_work_t req;
  sqlite3 *db; /* a connection of its own: the loop's reads stay outside its transactions */
  row_op_t *head, *tail; /* waiting */
  row_op_t *batch;       /* being committed */
  int busy;
  uint64_t batches, ops, done; /* batches started; writes queued; writes whose callbacks ran */
} rows_t;

static rows_t *rows_of(daemon_t *d) {
  if (d->store_rows || !d->db) return d->store_rows;
  rows_t *r = calloc(1, sizeof(*r));
  char path[600];
  snprintf(path, sizeof(path), "%s/ibpt.db", d->data_dir);
  if (r && (sqlite3_open_v2(path, &r->db, SQLITE_OPEN_READWRITE, NULL) != SQLITE_OK ||
            exec_sql(r->db, "PRAGMA synchronous=FULL; PRAGMA busy_timeout=60000;") != 0)) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: cannot open a second connection to %s; writes stay on the loop\n", path);
    sqlite3_close(r->db);
    free(r);
    r = NULL;
  }
  d->store_rows = r;
  return r;
}

/* One prepared statement stepped to its end; 0 or db_err's code. */
static int step_done(sqlite3 *db, sqlite3_stmt *st) {
  int rc = sqlite3_step(st);
  int err = rc == SQLITE_DONE ? 0 : db_err(db);
  sqlite3_finalize(st);
  return err;
}

/* A log entry's row: the entry that held its slot before is replaced. */
static int log_exec(sqlite3 *db, const row_op_t *o) {
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(db, "INSERT OR REPLACE INTO job_log(job, slot, seq, wall, event, message)"
                             " VALUES(?, ?, ?, ?, ?, ?)", -1, &st, NULL) != SQLITE_OK)
    return db_err(db);
  sqlite3_bind_int64(st, 1, (sqlite3_int64)o->id);
  sqlite3_bind_int64(st, 2, (sqlite3_int64)o->slot);
  sqlite3_bind_int64(st, 3, (sqlite3_int64)o->seq);
  sqlite3_bind_double(st, 4, o->wall);
  sqlite3_bind_text(st, 5, o->event, -1, SQLITE_STATIC);
  sqlite3_bind_text(st, 6, o->text, -1, SQLITE_STATIC);
  return step_done(db, st);
}

/* One admin row: `name`'s state, or its row deleted for the active state. */
static int admin_row(sqlite3 *db, const char *name, int admin) {
  sqlite3_stmt *st;
  const char *sql = admin ? "INSERT OR REPLACE INTO worker_admin(name, admin) VALUES(?, ?)"
                          : "DELETE FROM worker_admin WHERE name = ?";
  if (sqlite3_prepare_v2(db, sql, -1, &st, NULL) != SQLITE_OK) return db_err(db);
  sqlite3_bind_text(st, 1, name, -1, SQLITE_STATIC);
  if (admin) sqlite3_bind_int(st, 2, admin);
  return step_done(db, st);
}

/* A value of the meta table. */
static int meta_row(sqlite3 *db, const char *key, uint64_t value) {
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(db, "INSERT OR REPLACE INTO meta(key, value) VALUES(?, ?)", -1, &st, NULL) != SQLITE_OK)
    return db_err(db);
  sqlite3_bind_text(st, 1, key, -1, SQLITE_STATIC);
  sqlite3_bind_int64(st, 2, (sqlite3_int64)value);
  return step_done(db, st);
}

/* A new job's required tags (ops.c reads them back at start). */
static int require_row(sqlite3 *db, uint64_t id, const char *tags) {
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(db, "INSERT OR REPLACE INTO job_require(id, tags) VALUES(?, ?)", -1, &st, NULL) != SQLITE_OK)
    return db_err(db);
  sqlite3_bind_int64(st, 1, (sqlite3_int64)id);
  sqlite3_bind_text(st, 2, tags, -1, SQLITE_STATIC);
  return step_done(db, st);
}

/* One write; 0 or db_err's code (the caller reads SQLite's message). */
static int row_exec(sqlite3 *db, const row_op_t *o) {
  sqlite3_stmt *st;
  switch (o->kind) {
  case ROW_LOG: return log_exec(db, o);
  case ROW_META: return meta_row(db, o->name, o->id);
  case ROW_ADMIN: {
    int err = admin_row(db, o->name, o->state);
    return err || !o->forget[0] ? err : admin_row(db, o->forget, WORKER_ACTIVE);
  }
  case ROW_DEL: /* the log first: the job's row is what the next start goes by */
    if (sqlite3_prepare_v2(db, "DELETE FROM job_log WHERE job = ?", -1, &st, NULL) != SQLITE_OK) return db_err(db);
    sqlite3_bind_int64(st, 1, (sqlite3_int64)o->id);
    if (step_done(db, st) != 0) return db_err(db);
    if (sqlite3_prepare_v2(db, "DELETE FROM jobs WHERE id = ?", -1, &st, NULL) != SQLITE_OK) return db_err(db);
    sqlite3_bind_int64(st, 1, (sqlite3_int64)o->id);
    return step_done(db, st);
  case ROW_JOB: break;
  }
  if (o->require[0]) { /* its tags first: a row alone would run the job anywhere after a restart */
    int err = require_row(db, o->id, o->require);
    if (err) return err;
  }
  if (sqlite3_prepare_v2(db, "INSERT OR REPLACE INTO jobs(" JOB_COLUMNS ") VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                         -1, &st, NULL) != SQLITE_OK)
    return db_err(db);
  sqlite3_bind_int64(st, 1, (sqlite3_int64)o->id);
  sqlite3_bind_text(st, 2, o->name, -1, SQLITE_STATIC);
  sqlite3_bind_int(st, 3, o->state);
  sqlite3_bind_int(st, 4, o->technique);
  sqlite3_bind_int(st, 5, o->ratio[0]);
  sqlite3_bind_int(st, 6, o->ratio[1]);
  sqlite3_bind_int(st, 7, o->priority);
  sqlite3_bind_int64(st, 8, o->spp[0]);
  sqlite3_bind_int64(st, 9, o->spp[1]);
  sqlite3_bind_double(st, 10, o->time_limit);
  sqlite3_bind_int64(st, 11, o->seed);
  sqlite3_bind_text(st, 12, o->created, -1, SQLITE_STATIC);
  sqlite3_bind_text(st, 13, o->error, -1, SQLITE_STATIC);
  sqlite3_bind_text(st, 14, o->hash, -1, SQLITE_STATIC);
  sqlite3_bind_int64(st, 15, (sqlite3_int64)o->group);
  sqlite3_bind_int64(st, 16, o->frame);
  sqlite3_bind_int(st, 17, o->pt_boost);
  sqlite3_bind_double(st, 18, o->fps);
  return step_done(db, st);
}

/* Sets err and why on the writes from `o` to `end` (exclusive). */
static void ops_fail(row_op_t *o, const row_op_t *end, int err, const char *why) {
  for (; o != end; o = o->next)
    if (!o->err) {
      o->err = err;
      snprintf(o->why, sizeof(o->why), "%s", why);
    }
}

/* Commits `batch` on `db` (in the pool, or on the loop when nothing else
 * can): one transaction, a savepoint per unit. Sets each write's err. */
static void batch_commit(sqlite3 *db, row_op_t *batch) {
  if (exec_sql(db, "BEGIN IMMEDIATE") != 0) {
    ops_fail(batch, NULL, db_err(db), sqlite3_errmsg(db));
    return;
  }
  for (row_op_t *u = batch, *end; u; u = end) {
    end = u;
    while (end->chain && end->next) end = end->next;
    end = end->next; /* the unit is [u, end) */
    int err = exec_sql(db, "SAVEPOINT unit") != 0 ? db_err(db) : 0;
    for (row_op_t *o = u; o != end && !err; o = o->next) err = row_exec(db, o);
    if (!err) {
      exec_sql(db, "RELEASE unit");
      continue;
    }
    char why[256];
    snprintf(why, sizeof(why), "%s", sqlite3_errmsg(db));
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: sqlite: %s %llu: %s\n",
                  u->kind == ROW_ADMIN ? "worker" : u->kind == ROW_META ? "counter" : "job",
                  (unsigned long long)(u->kind == ROW_ADMIN ? 0 : u->id), why);
    exec_sql(db, "ROLLBACK TO unit; RELEASE unit");
    ops_fail(u, end, err, why);
  }
  if (exec_sql(db, "COMMIT") != 0) {
    ops_fail(batch, NULL, db_err(db), sqlite3_errmsg(db));
    exec_sql(db, "ROLLBACK");
  }
}

/* In the pool: one transaction for the batch. */
static void rows_work(uv_work_t *req) {
  daemon_t *d = req->data;
  rows_t *r = d->store_rows;
  batch_commit(r->db, r->batch);
}

static void rows_start(daemon_t *d);

/* On the loop: each write's consequence and callback, in order. */
static void rows_done(daemon_t *d, row_op_t *batch) {
  for (row_op_t *o = batch, *next; o; o = next) {
    next = o->next;
    /* The row first: a crash in between leaves a folder without a row,
     * which the next start removes. A DELETE refused keeps the folder:
     * the job comes back whole after a restart, never as a row without
     * its files. */
    if (o->kind == ROW_DEL && !o->err) store_remove_folder(d, o->folder);
    if (o->cb) o->cb(d, o->arg, o->err, o->why);
    free(o);
  }
}

static void rows_after(uv_work_t *req, int status) {
  daemon_t *d = req->data;
  rows_t *r = d->store_rows;
  if (status != 0) ops_fail(r->batch, NULL, IBPT_EIO, "the write was cancelled");
  row_op_t *batch = r->batch;
  r->batch = NULL;
  r->busy = 0;
  for (row_op_t *o = batch; o; o = o->next) r->done++;
  rows_done(d, batch);
  rows_start(d);
}

static void rows_start(daemon_t *d) {
  rows_t *r = rows_of(d);
  if (r->busy || !r->head) return;
  r->batch = r->head;
  r->head = r->tail = NULL;
  r->busy = 1;
  r->batches++;
  r->req.data = d;
  if (uv_queue_work(d->loop, &r->req, rows_work, rows_after) != 0) {
    rows_work(&r->req); /* cannot queue: written here, in order */
    rows_after(&r->req, 0);
  }
}

/* Queues the writes `first`..`last` (linked, in order); nothing waits. */
static void rows_push_chain(daemon_t *d, row_op_t *first, row_op_t *last) {
  rows_t *r = rows_of(d);
  if (!r) { /* no second connection: written here, on the loop */
    if (d->db) batch_commit(d->db, first);
    else ops_fail(first, NULL, IBPT_EIO, "no database is open");
    rows_done(d, first);
    return;
  }
  for (row_op_t *o = first; o; o = o->next) r->ops++;
  if (r->tail) r->tail->next = first;
  else r->head = first;
  r->tail = last;
  rows_start(d);
}

static void rows_push(daemon_t *d, row_op_t *o) { rows_push_chain(d, o, o); }

static row_op_t *row_of(const job_t *j) {
  row_op_t *o = calloc(1, sizeof(*o));
  if (!o) return NULL;
  o->kind = ROW_JOB;
  o->id = j->id;
  snprintf(o->name, sizeof(o->name), "%s", j->name);
  int paused = j->paused && (j->state == JOB_QUEUED || j->state == JOB_RUNNING);
  o->state = paused ? JOB_STORED_PAUSED : (int)j->state;
  o->technique = j->technique;
  o->ratio[0] = (int)j->ratio[0];
  o->ratio[1] = (int)j->ratio[1];
  o->priority = j->priority;
  /* ratio=auto's new targets while their row is being committed: every
   * row written from then on carries them (plan_ratio_auto). */
  for (int t = 0; t < 2; t++) o->spp[t] = j->auto_storing ? j->auto_target[t] : j->spp_target[t];
  o->time_limit = j->time_limit;
  o->seed = j->seed;
  snprintf(o->created, sizeof(o->created), "%s", j->created_iso);
  snprintf(o->error, sizeof(o->error), "%s", j->error);
  snprintf(o->hash, sizeof(o->hash), "%s", j->scene_hash);
  o->group = j->group;
  o->frame = j->frame;
  o->pt_boost = (int)j->pt_boost;
  o->fps = j->fps;
  return o;
}

void store_put_job_then(daemon_t *d, const job_t *j, store_row_cb cb, void *arg) {
  row_op_t *o = d->db ? row_of(j) : NULL;
  if (!o) {
    if (cb) cb(d, arg, IBPT_EIO, d->db ? "out of memory" : "no database is open");
    return;
  }
  o->cb = cb;
  o->arg = arg;
  rows_push(d, o);
}

void store_put_job(daemon_t *d, const job_t *j) { store_put_job_then(d, j, NULL, NULL); }

/* The rows of `jobs` chained as one unit; with their tags when `tags`. */
static void put_jobs(daemon_t *d, job_t *const *jobs, uint32_t n, int tags, store_row_cb cb, void *arg) {
  row_op_t *first = NULL, *last = NULL;
  for (uint32_t k = 0; k < n; k++) {
    row_op_t *o = d->db ? row_of(jobs[k]) : NULL;
    if (!o) {
      while (first) {
        row_op_t *x = first;
        first = x->next;
        free(x);
      }
      cb(d, arg, IBPT_EIO, d->db ? "out of memory" : "no database is open");
      return;
    }
    if (tags) ops_require_join(jobs[k], o->require, sizeof(o->require));
    if (last) {
      last->chain = 1;
      last->next = o;
    } else {
      first = o;
    }
    last = o;
  }
  if (!first) {
    cb(d, arg, 0, "");
    return;
  }
  last->cb = cb;
  last->arg = arg;
  rows_push_chain(d, first, last);
}

void store_put_new_jobs(daemon_t *d, job_t *const *jobs, uint32_t n, store_row_cb cb, void *arg) {
  put_jobs(d, jobs, n, 1, cb, arg);
}

void store_put_jobs_then(daemon_t *d, job_t *const *jobs, uint32_t n, store_row_cb cb, void *arg) {
  put_jobs(d, jobs, n, 0, cb, arg);
}

int store_put_job_sync(daemon_t *d, const job_t *j) {
  row_op_t *o = d->db ? row_of(j) : NULL;
  int err = o ? row_exec(d->db, o) : IBPT_EIO;
  if (err && o) ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: sqlite: %s\n", sqlite3_errmsg(d->db));
  free(o);
  return err;
}

void store_put_log(daemon_t *d, uint64_t job, uint32_t slot, uint64_t seq, double wall, const char *event,
                   const char *text) {
  row_op_t *o = d->db ? calloc(1, sizeof(*o)) : NULL;
  if (!o) return; /* no database, or out of memory: the entry stays in memory only */
  o->kind = ROW_LOG;
  o->id = job;
  o->slot = slot;
  o->seq = seq;
  o->wall = wall;
  snprintf(o->event, sizeof(o->event), "%s", event);
  snprintf(o->text, sizeof(o->text), "%s", text);
  rows_push(d, o);
}

const char *store_db_errmsg(daemon_t *d) { return d->db ? sqlite3_errmsg(d->db) : "no database is open"; }

void store_put_worker_admin(daemon_t *d, const char *name, int admin, const char *forget, store_row_cb cb,
                            void *arg) {
  row_op_t *o = d->db ? calloc(1, sizeof(*o)) : NULL;
  if (!o) {
    cb(d, arg, IBPT_EIO, d->db ? "out of memory" : "no database is open");
    return;
  }
  o->kind = ROW_ADMIN;
  snprintf(o->name, sizeof(o->name), "%s", name);
  o->state = admin;
  snprintf(o->forget, sizeof(o->forget), "%s", forget ? forget : "");
  o->cb = cb;
  o->arg = arg;
  rows_push(d, o);
}

void store_rows_stats(daemon_t *d, uint64_t *batches, uint64_t *ops, uint64_t *waiting) {
  rows_t *r = d->store_rows;
  *batches = r ? r->batches : 0;
  *ops = r ? r->ops : 0;
  *waiting = r ? r->ops - r->done : 0;
}

void store_rows_free(daemon_t *d) {
  rows_t *r = d->store_rows;
  if (r) sqlite3_close(r->db);
  free(r);
  d->store_rows = NULL;
}

/* ---- id counters ----
 *
 * Job and assignment ids are reserved in the database in blocks before
 * any of them is handed out: a restart goes on above the last reserved
 * block, skipping its unused rest, so ids stay unique and increasing,
 * with gaps. The first block of each is reserved at start (before the
 * loop serves anything); the next one is queued with the row writes when
 * half of the current one is used, so the loop never waits for a commit.
 * A refused reservation is logged and tried again (assignments: at the
 * next checkpoint tick; job ids: at the next submission); meanwhile
 * nothing is handed out beyond what is reserved.
 *
 * Job ids: 64 per block (a reservation per 32 submissions; an animation
 * takes one id per frame, and its submission waits for a block that
 * covers them, queued at once). Assignment ids: 2^24 per block, a
 * reservation per 8 M assignments, 2^29 restarts before the ids pass
 * 2^53 (the API's JSON numbers); IBPT_TEST_ASSIGN_ID_BLOCK=N (a test
 * hook, 2..2^24) makes blocks of N. */
#define STORE_JOB_ID_BLOCK 64
#define STORE_ASSIGN_ID_BLOCK ((uint64_t)1 << 24)

static uint64_t assign_id_block(void) {
  const char *e = getenv("IBPT_TEST_ASSIGN_ID_BLOCK");
  long long n = e ? atoll(e) : 0;
  return n >= 2 && (uint64_t)n <= STORE_ASSIGN_ID_BLOCK ? (uint64_t)n : STORE_ASSIGN_ID_BLOCK;
}

/* Queues meta `key` = `top` with the row writes; `cb` gets `arg`. */
static int meta_push(daemon_t *d, const char *key, uint64_t top, store_row_cb cb, void *arg) {
  row_op_t *o = d->db ? calloc(1, sizeof(*o)) : NULL;
  if (!o) return IBPT_ENOMEM;
  o->kind = ROW_META;
  snprintf(o->name, sizeof(o->name), "%s", key);
  o->id = top;
  o->cb = cb;
  o->arg = arg;
  rows_push(d, o);
  return 0;
}

static store_row_cb g_job_ids_waiter; /* called once the reservation in flight lands */

static void job_ids_committed(daemon_t *d, void *arg, int err, const char *why) {
  uint64_t top = (uint64_t)(uintptr_t)arg;
  d->job_ids_storing = 0;
  if (err)
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: job ids up to %llu could not be reserved: %s\n",
                  (unsigned long long)top, why);
  else if (top > d->job_id_durable)
    d->job_id_durable = top;
  store_row_cb cb = g_job_ids_waiter;
  g_job_ids_waiter = NULL;
  if (cb) cb(d, NULL, err, why);
}

/* Queues the reservation of job ids up to at least `n` past the ones
 * handed out (a block more), unless one is in flight. */
static void job_ids_reserve(daemon_t *d, uint64_t n) {
  if (d->job_ids_storing || !d->db) return;
  uint64_t base = d->job_id_durable > d->next_job_id ? d->job_id_durable : d->next_job_id;
  uint64_t top = d->next_job_id + n > base ? d->next_job_id + n : base;
  top += STORE_JOB_ID_BLOCK;
  if (meta_push(d, "next_job_id", top, job_ids_committed, (void *)(uintptr_t)top) == 0) d->job_ids_storing = 1;
}

int store_job_ids_wait(daemon_t *d, uint32_t n, store_row_cb cb) {
  if (d->job_id_durable >= d->next_job_id + n) return 0;
  if (!d->db) return IBPT_EIO;
  g_job_ids_waiter = cb;
  job_ids_reserve(d, n);
  return d->job_ids_storing ? IBPT_ELIMIT : IBPT_ENOMEM;
}

int store_new_job_id(daemon_t *d, uint64_t *id) {
  if (d->next_job_id >= d->job_id_durable) return IBPT_ELIMIT; /* store_job_ids_wait first */
  *id = ++d->next_job_id;
  if (d->job_id_durable - d->next_job_id < STORE_JOB_ID_BLOCK / 2) job_ids_reserve(d, 0);
  return 0;
}

static void assign_ids_committed(daemon_t *d, void *arg, int err, const char *why) {
  uint64_t top = (uint64_t)(uintptr_t)arg;
  d->assignment_ids_storing = 0;
  if (err) {
    d->assignment_id_retry_ms = daemon_now_ms(d) + 1000;
    ibpt_log_line(IBPT_LOG_ERROR, NULL,
                  "ibpt-daemon: assignment ids up to %llu could not be reserved: %s (tried again; none is "
                  "handed out beyond %llu)\n",
                  (unsigned long long)top, why, (unsigned long long)d->assignment_id_durable);
    return;
  }
  if (top > d->assignment_id_durable) d->assignment_id_durable = top;
  d->dirty = 1; /* the scheduler may have stopped at the old end */
}

void store_reserve_assignment_ids(daemon_t *d, int retry) {
  uint64_t block = assign_id_block(), next = d->next_assignment_id, durable = d->assignment_id_durable;
  if (d->assignment_ids_storing || !d->db || (durable > next && durable - next > block / 2)) return;
  if (!retry && daemon_now_ms(d) < d->assignment_id_retry_ms) return;
  uint64_t top = (durable > next ? durable : next) + block;
  if (meta_push(d, "next_assignment_id", top, assign_ids_committed, (void *)(uintptr_t)top) == 0)
    d->assignment_ids_storing = 1;
}

/* At start, on the loop's connection: the first block of each. */
static void ids_reserve_at_start(daemon_t *d) {
  uint64_t top = d->next_assignment_id + assign_id_block();
  if (store_put_meta(d, "next_assignment_id", top) == 0) d->assignment_id_durable = top;
  else ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: no assignment ids reserved at start (tried again)\n");
  d->assignment_id_durable = d->assignment_id_durable < d->next_assignment_id ? d->next_assignment_id
                                                                               : d->assignment_id_durable;
  top = d->next_job_id + STORE_JOB_ID_BLOCK;
  d->job_id_durable = d->next_job_id;
  if (store_put_meta(d, "next_job_id", top) == 0) d->job_id_durable = top;
  else ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: no job ids reserved at start (tried at each submission)\n");
}

/* ---- checkpoints and job ends ---- */

void store_fault_point(const char *var, int step) {
  const char *e = getenv(var);
  if (e && atoi(e) == step) raise(SIGKILL);
}

/* IBPT_FAULT_FINISH=N: step N of a job's end: 1 before anything is
 * written, 2 once the final checkpoint is durable, 3 once the final image
 * is, 4 once the database says the job ended. */
static void fault_point(int step) { store_fault_point("IBPT_FAULT_FINISH", step); }

/*
 * A checkpoint in flight. Its snapshot is taken without holding the loop:
 * the copies of the sums are allocated (and touched) in the pool, filled
 * on the loop CKPT_SLICE doubles per turn, and a result merged meanwhile
 * is added to the part already copied too (store_ckpt_merged), so that at
 * the last slice the copy is the job's sums of that moment, exactly;
 * counts and ranges are taken in that same turn. The file is then written
 * from the copy in the pool (state_ckpt_write: checksum and write stream
 * over it, no second buffer).
 */
typedef struct ckpt_work {
  uv_work_t req;
  daemon_t *d;
  uint64_t job_id;
  int finish;        /* the job's end: its state once everything is durable */
  job_state_t state;
  char dir[600];     /* the job's state folder */
  int continued; /* the first checkpoint of a continued job (IBPT_FAULT_CONTINUE=3) */
  size_t len;        /* doubles per technique */
  double *sum[2];    /* the copies */
  size_t copied[2];  /* doubles of each copied so far */
  state_ckpt_t c;    /* the snapshot's counts and ranges, once copied */
  double loop_ms, loop_max_ms; /* time on the loop, in all and the longest turn */
  int err;
  ibpt_diag_t diag;
} ckpt_work_t;

/* Doubles copied per loop turn: 8 MiB, a few milliseconds. */
#define CKPT_SLICE ((size_t)1 << 20)

static double mono_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

int store_fault_errno(const char *var, atomic_int *count) {
  const char *f = getenv(var), *colon = f ? strchr(f, ':') : NULL;
  if (!colon || atomic_fetch_add(count, 1) >= atoi(colon + 1)) return 0;
  static const struct {
    const char *name;
    int e;
  } names[] = {{"ENOSPC", ENOSPC}, {"EDQUOT", EDQUOT}, {"EROFS", EROFS},   {"EIO", EIO},
               {"EACCES", EACCES}, {"EPERM", EPERM},   {"ESTALE", ESTALE}, {"ENOENT", ENOENT}};
  for (size_t i = 0; i < sizeof(names) / sizeof(names[0]); i++)
    if (strlen(names[i].name) == (size_t)(colon - f) && !strncmp(f, names[i].name, (size_t)(colon - f)))
      return ibpt_err_from_errno(names[i].e);
  return IBPT_EIO;
}

/* Test hooks: IBPT_FAULT_NOSPC=N, the first N final checkpoints meet a
 * full disk; IBPT_FAULT_FINAL=NAME:N, they fail with errno NAME
 * (store_fault_errno). In any thread. */
static int final_fault(void) {
  static atomic_int nospc_faults, final_faults;
  const char *nospc = getenv("IBPT_FAULT_NOSPC");
  if (nospc && atomic_fetch_add(&nospc_faults, 1) < atoi(nospc)) return IBPT_ENOSPC;
  return store_fault_errno("IBPT_FAULT_FINAL", &final_faults);
}

int store_err_waits(int err) {
  if (ibpt_err_class(err) == IBPT_ENOSPC) return 1; /* ENOSPC, EDQUOT, EFBIG */
  int e = ibpt_err_errno(err);
  return e == EROFS || e == EIO || e == EACCES || e == EPERM || e == ESTALE;
}

static void ckpt_work(uv_work_t *req) {
  ckpt_work_t *w = req->data;
  char path[700];
  snprintf(path, sizeof(path), "%s/checkpoint.bin", w->dir);
  /* The codes carry the errno back from this pool thread. */
  int err = ibpt_mkdir_p(w->dir);
  if (!err) err = state_ckpt_write(&w->c, path);
  if (!err && w->finish) err = final_fault();
  if (err) {
    w->err = ibpt_diag_set(&w->diag, err, "cannot write %s: %s", path,
                           err == IBPT_EINVAL ? "too many ranges" : ibpt_strerror(err));
    return;
  }
  if (w->finish) fault_point(2);
  if (w->continued) store_fault_point("IBPT_FAULT_CONTINUE", 3);
}

static void ckpt_free(ckpt_work_t *w) {
  free(w->sum[0]);
  free(w->sum[1]);
  free(w->c.ranges[0]);
  free(w->c.ranges[1]);
  free(w);
}

static int ckpt_start(daemon_t *d, job_t *j, int finish, job_state_t state, int continued);

/* The database says the job ended. */
static void end_committed(daemon_t *d, void *arg, int err, const char *why) {
  (void)d;
  (void)arg;
  (void)why;
  /* Refused: the row says running, and the next start ends the job again
   * from its final checkpoint (durable already). */
  (void)err;
  fault_point(4);
}

/* Only now is the end visible, in the API and in the database: after the
 * final checkpoint and the final image are durable (`why`: NULL, or the
 * reason neither could be written, and the job fails with it). */
static void job_end_visible(daemon_t *d, job_t *j, const char *why, int err) {
  fault_point(3);
  j->checkpoint_pending = 0;
  if (why && store_err_waits(err) && !j->delete_pending) {
    /* A full disk, or a data folder turned read-only, is no fault of the
     * job: it stays finishing, its sums in memory (images are served),
     * and the end is written again at each checkpoint tick until the
     * folder takes it (a DELETE, which frees room, forgets it at once).
     * Failing it lost every sample rendered. */
    if (!j->final_nospc)
      ibpt_log_line(IBPT_LOG_ERROR, &(ibpt_log_fields_t){.job = j->id},
                    "job %llu: its final state waits for %s (%.400s); written again every checkpoint\n",
                    (unsigned long long)j->id,
                    ibpt_err_class(err) == IBPT_ENOSPC ? "disk space" : "a data folder that takes it", why);
    j->final_nospc = 1;
    return;
  }
  j->final_nospc = 0;
  if (why) {
    snprintf(j->error, sizeof(j->error), "its final state could not be written: %.400s", why);
    j->state = JOB_FAILED;
  } else {
    j->state = j->end_state;
    /* Its sums are in the final checkpoint now: read back when needed. */
    free(j->sum[0]);
    free(j->sum[1]);
    j->sum[0] = j->sum[1] = NULL;
    j->sums_on_disk = 1;
  }
  store_put_job_then(d, j, end_committed, NULL);
  ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id}, "job %llu %s\n",
                (unsigned long long)j->id, job_state_name(j->state));
  if (j->delete_pending) job_delete(d, j); /* callers do not touch `j` after this */
}

typedef struct {
  daemon_t *d;
  uint64_t job_id;
} final_arg_t;

/* images.c's answer for a job's final image (`arg`, a final_arg_t). */
static void final_written(void *arg, image_blob_t *blob, int err, const char *msg) {
  final_arg_t *a = arg;
  daemon_t *d = a->d;
  if (blob) image_blob_release(d, blob);
  job_t *j = job_find(d, a->job_id);
  free(a);
  if (j && j->state == JOB_FINISHING) job_end_visible(d, j, err == 0 ? NULL : msg, err);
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
    /* A periodic one that failed counts as not taken: the next tick writes
     * it again even when nothing was merged meanwhile. */
    if (w->err && !w->finish) j->checkpointed_merged = UINT64_MAX;
    if (w->finish) {
      if (w->err) {
        job_end_visible(d, j, w->diag.msg, w->err);
      } else if (j->merged[0] + j->merged[1] > 0) {
        /* The final image next (images.c), then the end is visible. */
        final_arg_t *a = malloc(sizeof(*a));
        if (!a) {
          job_end_visible(d, j, "out of memory", IBPT_ENOMEM);
        } else {
          *a = (final_arg_t){d, j->id};
          j->checkpoint_pending = 1;
          job_write_final(d, j, final_written, a);
        }
      } else {
        job_end_visible(d, j, NULL, 0);
      }
    } else if (j->state == JOB_FINISHING) {
      /* The end waited for this periodic checkpoint. */
      ckpt_start(d, j, 1, j->end_state, 0);
    }
  }
  ckpt_free(w);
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

/* A job's counts and unmerged ranges into `c` (ranges malloc'ed; the
 * caller sets c->sum). Returns 0, IBPT_ETOOBIG or IBPT_ENOMEM. */
static int ckpt_meta(daemon_t *d, const job_t *j, int ended, state_ckpt_t *c) {
  memset(c, 0, sizeof(*c));
  c->job = (state_job_t){j->width, j->height, {j->ratio[0], j->ratio[1]}, {j->spp_target[0], j->spp_target[1]}};
  uint32_t n[2] = {0, 0};
  for (int t = 0; t < 2; t++)
    for (range_t *r = j->holes[t]; r; r = r->next) n[t]++;
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->job == j && a->technique < 2 && first_of_range(d, a)) n[a->technique]++;
  if (n[0] > STATE_MAX_RANGES || n[1] > STATE_MAX_RANGES) return IBPT_ETOOBIG;
  for (int t = 0; t < 2; t++)
    if (n[t] && !(c->ranges[t] = malloc((size_t)n[t] * 8))) {
      free(c->ranges[0]);
      c->ranges[0] = NULL;
      return IBPT_ENOMEM;
    }
  for (int t = 0; t < 2; t++)
    for (range_t *r = j->holes[t]; r; r = r->next) {
      if (!r->count) continue; /* nothing to hand out; the loader refuses empty ranges */
      c->ranges[t][2 * c->num_ranges[t]] = r->begin;
      c->ranges[t][2 * c->num_ranges[t]++ + 1] = r->count;
    }
  /* Assignments in flight are unmerged ranges like the holes: after a
   * restart they are handed out again at once. */
  for (assignment_t *a = d->assignments; a; a = a->next)
    if (a->job == j && a->technique < 2 && first_of_range(d, a)) {
      c->ranges[a->technique][2 * c->num_ranges[a->technique]] = a->sample_begin;
      c->ranges[a->technique][2 * c->num_ranges[a->technique]++ + 1] = a->sample_count;
    }
  for (int t = 0; t < 2; t++) {
    c->merged[t] = j->merged[t];
    c->next_sample[t] = j->next_sample[t];
  }
  c->ended = (uint32_t)ended;
  c->rays = j->rays;
  c->device_seconds = j->device_seconds;
  c->elapsed = job_elapsed(d, j);
  return 0;
}

void store_ckpt_merged(job_t *j, int t, const float *rgb) {
  ckpt_work_t *w = j->ckpt_copy;
  if (!w) return;
  /* The same additions as the merge's: the copied part stays equal to the sums. */
  double *s = w->sum[t];
  for (size_t i = 0; i < w->copied[t]; i++) s[i] += rgb[i];
}

static void ckpt_copy_turn(uv_work_t *req, int status);
static void ckpt_nothing(uv_work_t *req) { (void)req; }

/* A checkpoint that cannot be taken: the job hears of it as of a failed write. */
static void ckpt_abandon(ckpt_work_t *w, int err, const char *why) {
  job_t *j = job_find(w->d, w->job_id);
  if (j && j->ckpt_copy == w) j->ckpt_copy = NULL;
  w->err = ibpt_diag_set(&w->diag, err, "checkpoint of job %llu: %s", (unsigned long long)w->job_id, why);
  ckpt_after(&w->req, 0);
}

/* On the loop: one slice of the copy (all of it at shutdown); once it is
 * whole, the counts and ranges, and the write goes to the pool. */
static void ckpt_copy_step(ckpt_work_t *w) {
  daemon_t *d = w->d;
  job_t *j = job_find(d, w->job_id);
  if (!j || !j->sum[0] || !j->sum[1]) {
    ckpt_abandon(w, IBPT_EIO, "the job's sums are gone");
    return;
  }
  j->ckpt_copy = w;
  double t0 = mono_ms();
  size_t budget = d->shutting_down ? SIZE_MAX : CKPT_SLICE;
  for (int t = 0; t < 2 && budget; t++) {
    size_t n = w->len - w->copied[t];
    if (n > budget) n = budget;
    memcpy(w->sum[t] + w->copied[t], j->sum[t] + w->copied[t], n * sizeof(double));
    w->copied[t] += n;
    budget -= n;
  }
  int whole = w->copied[0] == w->len && w->copied[1] == w->len;
  int err = 0;
  if (whole) {
    j->ckpt_copy = NULL;
    err = ckpt_meta(d, j, w->finish, &w->c);
    w->c.sum[0] = w->sum[0];
    w->c.sum[1] = w->sum[1];
    if (!err) j->checkpointed_merged = j->merged[0] + j->merged[1];
  }
  double ms = mono_ms() - t0;
  w->loop_ms += ms;
  if (ms > w->loop_max_ms) w->loop_max_ms = ms;
  if (err) {
    ckpt_abandon(w, err, err == IBPT_ETOOBIG ? "too many unmerged ranges" : "out of memory");
    return;
  }
  if (whole ? uv_queue_work(d->loop, &w->req, ckpt_work, ckpt_after) != 0
            : uv_queue_work(d->loop, &w->req, ckpt_nothing, ckpt_copy_turn) != 0)
    ckpt_abandon(w, IBPT_EIO, "cannot queue its work");
}

static void ckpt_copy_turn(uv_work_t *req, int status) {
  (void)status;
  ckpt_copy_step(req->data);
}

/* In the pool: the copies, allocated and touched (no page faults on the loop). */
static void ckpt_alloc(uv_work_t *req) {
  ckpt_work_t *w = req->data;
  for (int t = 0; t < 2 && !w->err; t++) {
    w->sum[t] = malloc(w->len * sizeof(double));
    if (w->sum[t]) memset(w->sum[t], 0, w->len * sizeof(double));
    else w->err = ibpt_diag_set(&w->diag, IBPT_ENOMEM, "out of memory for the checkpoint's copy of the sums");
  }
}

static void ckpt_alloc_after(uv_work_t *req, int status) {
  ckpt_work_t *w = req->data;
  (void)status;
  if (w->err) ckpt_after(req, 0);
  else ckpt_copy_step(w);
}

/* Queues a checkpoint (finish: the job's end, with its image): its copy,
 * then its write in the pool. Returns 0 or a code. */
static int ckpt_start(daemon_t *d, job_t *j, int finish, job_state_t state, int continued) {
  ckpt_work_t *w = calloc(1, sizeof(*w));
  if (!w) return IBPT_ENOMEM;
  w->d = d;
  w->job_id = j->id;
  w->finish = finish;
  w->continued = continued;
  w->state = state;
  w->len = (size_t)j->width * j->height * 3;
  snprintf(w->dir, sizeof(w->dir), "%s/state", j->dir);
  w->req.data = w;
  if (uv_queue_work(d->loop, &w->req, ckpt_alloc, ckpt_alloc_after) != 0) {
    free(w);
    return IBPT_EIO;
  }
  j->checkpoint_pending = 1;
  return 0;
}

void store_put_job_continued(daemon_t *d, const job_t *j, const uint32_t target[2], double time_limit,
                             store_row_cb cb, void *arg) {
  store_fault_point("IBPT_FAULT_CONTINUE", 1);
  /* The row is the commit point: before it the job is the old ended one
   * (its ended checkpoint and image untouched, and so is the job in
   * memory); after it the loader takes that ended checkpoint for a
   * continued job (targets at most the row's, state_ckpt_parse's
   * continued_ok) until the next one is written. */
  row_op_t *o = d->db ? row_of(j) : NULL;
  if (!o) {
    cb(d, arg, IBPT_EIO, d->db ? "out of memory" : "no database is open");
    return;
  }
  o->state = JOB_QUEUED;
  o->spp[0] = target[0];
  o->spp[1] = target[1];
  o->time_limit = time_limit;
  o->error[0] = '\0';
  o->cb = cb;
  o->arg = arg;
  rows_push(d, o);
}

void store_job_continued(daemon_t *d, job_t *j) {
  store_fault_point("IBPT_FAULT_CONTINUE", 2);
  /* An ended job has no checkpoint in flight; one would hand over to the
   * next tick (checkpointed_merged says not taken). */
  if (j->checkpoint_pending) return;
  int e = ckpt_start(d, j, 0, j->state, 1);
  if (e)
    ibpt_log_line(IBPT_LOG_ERROR, &(ibpt_log_fields_t){.job = j->id},
                  "job %llu: its first checkpoint after the continue: %s (retried at the next tick)\n",
                  (unsigned long long)j->id, ibpt_strerror(e));
}

void store_job_end(daemon_t *d, job_t *j, job_state_t state) {
  fault_point(1);
  j->state = JOB_FINISHING;
  j->end_state = state;
  /* One writer of the job's files at a time: a periodic checkpoint in
   * flight hands over to the end in its after-work callback. */
  if (j->checkpoint_pending) return;
  if (ckpt_start(d, j, 1, state, 0) != 0) {
    snprintf(j->error, sizeof(j->error), "its final state could not be written: out of memory");
    j->state = JOB_FAILED;
    store_put_job(d, j);
  }
}

/* At shutdown: written before the process exits, from the sums themselves. */
static void ckpt_sync(daemon_t *d, job_t *j) {
  state_ckpt_t c;
  char dir[600], path[700];
  snprintf(dir, sizeof(dir), "%s/state", j->dir);
  snprintf(path, sizeof(path), "%s/checkpoint.bin", dir);
  int err = ckpt_meta(d, j, 0, &c);
  c.sum[0] = j->sum[0];
  c.sum[1] = j->sum[1];
  if (err || ibpt_mkdir_p(dir) != 0 || state_ckpt_write(&c, path) != 0)
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: checkpoint %s failed\n", path);
  free(c.ranges[0]);
  free(c.ranges[1]);
}

void store_checkpoint_all(daemon_t *d, int sync) {
  for (job_t *j = d->jobs; j; j = j->next) {
    if (j->state == JOB_FINISHING && j->final_nospc && !j->checkpoint_pending) {
      /* Its end met a full disk: again now (at shutdown, its sums as a
       * running job's, which the next start ends at once). */
      if (sync) ckpt_sync(d, j);
      else ckpt_start(d, j, 1, j->end_state, 0);
      continue;
    }
    if (j->state != JOB_RUNNING && j->state != JOB_QUEUED) continue;
    if (j->checkpoint_pending || (!sync && j->merged[0] + j->merged[1] == j->checkpointed_merged)) continue;
    /* ratio=auto: no periodic checkpoint before the split is chosen, so
     * that none holds the targets the choice replaces (the database row
     * and the checkpoint must agree after a crash; plan_ratio_auto). */
    if (!sync && j->ratio_auto == 1) continue;
    if (sync) ckpt_sync(d, j);
    else ckpt_start(d, j, 0, j->state, 0);
  }
  /* A refused reservation of assignment ids is tried again here. */
  if (!sync) store_reserve_assignment_ids(d, 1);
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
  row_op_t *o = calloc(1, sizeof(*o));
  if (!o) { /* out of memory: the folder without its row is removed at the next start */
    store_remove_folder(d, j->dir);
    return;
  }
  o->kind = ROW_DEL;
  o->id = j->id;
  snprintf(o->folder, sizeof(o->folder), "%s", j->dir);
  if (!d->db) {
    store_remove_folder(d, o->folder);
    free(o);
    return;
  }
  rows_push(d, o); /* after the row's earlier writes; the folder once the row is gone */
}

/* ---- loading ---- */

/* A job whose state files cannot be trusted: kept, failed, with the reason. */
static void quarantine(daemon_t *d, job_t *j, const char *what, const char *why) {
  snprintf(j->error, sizeof(j->error), "quarantined: %s: %.400s", what, why);
  ibpt_log_line(IBPT_LOG_WARN, &(ibpt_log_fields_t){.job = j->id}, "ibpt-daemon: job %llu %s\n",
                (unsigned long long)j->id, j->error);
  for (int t = 0; t < 2; t++) {
    free(j->sum[t]); /* a zero film: no sums held, none on disk */
    j->sum[t] = NULL;
    j->merged[t] = 0;
  }
  j->sums_on_disk = 0;
  j->recompiling = 0;
  j->state = JOB_FAILED;
  j->finished_ms = daemon_now_ms(d);
  store_put_job(d, j);
}

void store_job_quarantine(daemon_t *d, job_t *j, const char *what, const char *why) { quarantine(d, j, what, why); }

/* A job whose scene cannot be loaded has no film: a bare record. */
static job_t *quarantine_bare(daemon_t *d, uint64_t id, const char *name, const char *why) {
  job_t *j = calloc(1, sizeof(*j));
  if (!j) return NULL;
  j->id = id;
  j->fps = IBPT_FPS_DEFAULT;
  snprintf(j->name, sizeof(j->name), "%s", name && *name ? name : "job");
  snprintf(j->dir, sizeof(j->dir), "%s/jobs/%llu", d->data_dir, (unsigned long long)id);
  job_t **it = &d->jobs;
  while (*it) it = &(*it)->next;
  *it = j;
  d->num_jobs++;
  quarantine(d, j, "scene.bin", why);
  return j;
}

void job_sums_free(job_sums_t *s) {
  for (int t = 0; t < 2; t++) {
    free(s->sum[t]);
    free(s->ranges[t]);
    s->sum[t] = NULL;
    s->ranges[t] = NULL;
  }
}

int store_read_sums(const char *job_dir, const state_job_t *e, int continued_ok, int want, job_sums_t *out,
                    ibpt_diag_t *diag) {
  char path[700];
  snprintf(path, sizeof(path), "%s/state/checkpoint.bin", job_dir);
  ibpt_buf_t b;
  ibpt_diag_t rd = {{0}};
  if (ibpt_file_read(path, state_ckpt_max_bytes(e->width, e->height), &b, &rd) != 0)
    return ibpt_diag_set(diag, access(path, F_OK) != 0 && errno == ENOENT ? IBPT_EIO : IBPT_EFORMAT, "%.400s",
                         rd.msg);
  state_ckpt_t c;
  int err = state_ckpt_parse_ex(b.base, b.len, e, continued_ok, &c, diag);
  size_t n = (size_t)e->width * e->height * 3;
  for (int t = 0; t < 2 && !err; t++) {
    out->merged[t] = c.merged[t];
    out->next_sample[t] = c.next_sample[t];
    out->spp_target[t] = c.job.spp_target[t];
    out->num_ranges[t] = c.num_ranges[t];
    out->ranges[t] = c.ranges[t]; /* handed over */
    c.ranges[t] = NULL;
    if (!(want & (1 << t))) continue;
    if (!out->sum[t] && !(out->sum[t] = malloc(n * sizeof(double))))
      err = ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for the sums of %s", path);
    else
      state_ckpt_sums(&c, t, out->sum[t]);
  }
  if (!err) {
    out->ended = (int)c.ended;
    out->rays = c.rays;
    out->device_seconds = c.device_seconds;
    out->elapsed = c.elapsed;
  }
  state_ckpt_free(&c);
  free(b.base);
  return err;
}

/* The job as its checkpoint must describe it. */
static state_job_t ckpt_expect(const job_t *j) {
  return (state_job_t){j->width, j->height, {j->ratio[0], j->ratio[1]}, {j->spp_target[0], j->spp_target[1]}};
}

/* Restores a job's counts, sums and unmerged ranges from its checkpoint;
 * an ended job's sums stay on disk (validated, not kept). Returns 0
 * (restored, or none yet: the job starts from nothing), or IBPT_EFORMAT
 * with the reason. */
static int load_checkpoint(job_t *j, job_state_t state, ibpt_diag_t *diag) {
  char path[700];
  snprintf(path, sizeof(path), "%s/state/checkpoint.bin", j->dir);
  int ended = state == JOB_DONE || state == JOB_CANCELLED || state == JOB_FAILED;
  if (access(path, F_OK) != 0 && errno == ENOENT) {
    if (state == JOB_DONE) return ibpt_diag_set(diag, IBPT_EFORMAT, "done, but it has no checkpoint");
    if (ended) { /* ended before anything was merged: a zero film */
      free(j->sum[0]);
      free(j->sum[1]);
      j->sum[0] = j->sum[1] = NULL;
    }
    return 0;
  }
  state_job_t e = ckpt_expect(j);
  job_sums_t c;
  memset(&c, 0, sizeof(c));
  c.sum[0] = j->sum[0];
  c.sum[1] = j->sum[1];
  int err = store_read_sums(j->dir, &e, !ended, ended ? 0 : 3, &c, diag);
  if (!err && state == JOB_DONE && !c.ended) err = ibpt_diag_set(diag, IBPT_EFORMAT, "done, but not ended");
  for (int t = 0; t < 2 && !err; t++)
    if (state == JOB_DONE && j->time_limit <= 0 && j->ratio[t] && c.merged[t] != j->spp_target[t])
      err = ibpt_diag_set(diag, IBPT_EFORMAT, "done with %llu of %u samples", (unsigned long long)c.merged[t],
                          j->spp_target[t]);
  if (!err) {
    for (int t = 0; t < 2; t++) {
      j->merged[t] = c.merged[t];
      j->next_sample[t] = c.next_sample[t];
      /* Unmerged ranges go back to the holes at once: a result for one of
       * them from before the restart names an assignment this daemon does
       * not know, and is dropped. An ended job keeps them for a continue. */
      for (uint32_t i = 0; i < c.num_ranges[t]; i++)
        job_return_range(j, (uint32_t)t, c.ranges[t][2 * i], c.ranges[t][2 * i + 1]);
    }
    j->rays = c.rays;
    j->device_seconds = c.device_seconds;
    j->elapsed_before = c.elapsed;
    j->checkpointed_merged = j->merged[0] + j->merged[1];
    if (ended) {
      free(j->sum[0]);
      free(j->sum[1]);
      j->sum[0] = j->sum[1] = NULL;
      j->sums_on_disk = 1;
    }
  }
  c.sum[0] = c.sum[1] = NULL; /* the job's */
  job_sums_free(&c);
  return err;
}

/* ---- sums read back for a continue ---- */

typedef struct {
  uv_work_t req;
  daemon_t *d;
  uint64_t job;
  char dir[512];
  state_job_t expect;
  job_sums_t sums;
  int err;
  ibpt_diag_t diag;
  store_sums_cb cb;
  void *arg;
} sums_work_t;

static void sums_work(uv_work_t *req) {
  sums_work_t *w = req->data;
  w->err = store_read_sums(w->dir, &w->expect, 0, 3, &w->sums, &w->diag);
}

static void sums_after(uv_work_t *req, int status) {
  sums_work_t *w = req->data;
  if (status != 0 && !w->err) w->err = ibpt_diag_set(&w->diag, IBPT_EIO, "the read was cancelled");
  w->cb(w->d, w->arg, w->job, w->err ? NULL : &w->sums, w->err, w->diag.msg);
  job_sums_free(&w->sums);
  free(w);
}

void store_sums_load(daemon_t *d, const job_t *j, store_sums_cb cb, void *arg) {
  sums_work_t *w = calloc(1, sizeof(*w));
  if (!w) {
    cb(d, arg, j->id, NULL, IBPT_ENOMEM, "out of memory");
    return;
  }
  w->req.data = w;
  w->d = d;
  w->job = j->id;
  snprintf(w->dir, sizeof(w->dir), "%s", j->dir);
  w->expect = ckpt_expect(j);
  w->cb = cb;
  w->arg = arg;
  if (uv_queue_work(d->loop, &w->req, sums_work, sums_after) != 0) {
    free(w);
    cb(d, arg, j->id, NULL, IBPT_EIO, "cannot queue the read of the sums");
  }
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

/* The jobs' logs, read back as outside bytes (joblog_row_check checks
 * each row against its job's log layout); rows of jobs no longer there
 * (a forget cut off by a crash) are deleted. Then each job's log notes
 * this start. */
static void load_logs(daemon_t *d) {
  exec_sql(d->db, "DELETE FROM job_log WHERE job NOT IN (SELECT id FROM jobs)");
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(d->db, "SELECT job, slot, seq, wall, event, message FROM job_log ORDER BY job, seq", -1, &st,
                         NULL) == SQLITE_OK) {
    job_t *j = NULL;
    while (sqlite3_step(st) == SQLITE_ROW) {
      uint64_t id = (uint64_t)sqlite3_column_int64(st, 0);
      if (!j || j->id != id) j = job_find(d, id);
      if (!j) continue;
      /* Text before bytes: sqlite3_column_bytes gives the length of the text form. */
      const char *event = (const char *)sqlite3_column_text(st, 4);
      size_t event_len = (size_t)sqlite3_column_bytes(st, 4);
      const char *text = (const char *)sqlite3_column_text(st, 5);
      size_t text_len = (size_t)sqlite3_column_bytes(st, 5);
      joblog_entry_t e;
      if (joblog_row_check(sqlite3_column_int64(st, 1), sqlite3_column_int64(st, 2), sqlite3_column_double(st, 3),
                           event, event_len, text, text_len, &e) == 0)
        jobinfo_log_restore(d, j, &e);
    }
    sqlite3_finalize(st);
  }
  for (job_t *j = d->jobs; j; j = j->next) jobinfo_restored(d, j);
}

/* A job whose stored blob was of an older version (`from`) and is now
 * IBPT_SCENE_VERSION in memory (converted by ibpt_scene_upgrade; a
 * recompiled one is stored by recompile.c in the same order, its row
 * through the row queue since it lands after the start), with the new
 * blob's SHA-256: the row first (synchronously), then scene.bin, so that
 * a crash in between leaves a pair the loader accepts (the old file
 * converts to the row's hash). A failure is logged: the job renders on
 * from memory, and the next start converts again. */
static void scene_upgraded(daemon_t *d, job_t *j, uint32_t from) {
  ibpt_log_fields_t lf = {.job = j->id};
  ibpt_log_line(IBPT_LOG_INFO, &lf, "ibpt-daemon: job %llu: scene blob version %u converted to %u\n",
                (unsigned long long)j->id, from, IBPT_SCENE_VERSION);
  if (store_put_job_sync(d, j) != 0) return;
  char path[700];
  snprintf(path, sizeof(path), "%s/state/scene.bin", j->dir);
  ibpt_buf_t sealed = {0};
  int err = state_scene_encode(j->blob, j->blob_len, &sealed);
  if (!err) err = ibpt_file_write_atomic(path, sealed.base, sealed.len);
  free(sealed.base);
  if (err)
    ibpt_log_line(IBPT_LOG_ERROR, &lf, "ibpt-daemon: job %llu: cannot rewrite %s: %s\n", (unsigned long long)j->id,
                  path, ibpt_strerror(err));
}

/* The kept input/ folder of job `id`: its own, or for a frame of an
 * animation (`group`) the one of the group's first job that still has it
 * (the import ran in the first frame's folder, daemon/submit.c). 0 with
 * the path, or IBPT_ENOTFOUND. */
static int find_input(daemon_t *d, uint64_t id, uint64_t group, char *out, size_t cap) {
  snprintf(out, cap, "%s/jobs/%llu/input", d->data_dir, (unsigned long long)id);
  if (access(out, F_OK) == 0) return 0;
  if (!group) return IBPT_ENOTFOUND;
  sqlite3_stmt *st;
  int err = IBPT_ENOTFOUND;
  if (sqlite3_prepare_v2(d->db, "SELECT id FROM jobs WHERE group_id = ? ORDER BY id", -1, &st, NULL) != SQLITE_OK)
    return err;
  sqlite3_bind_int64(st, 1, (sqlite3_int64)group);
  while (err && sqlite3_step(st) == SQLITE_ROW) {
    snprintf(out, cap, "%s/jobs/%llu/input", d->data_dir, (unsigned long long)sqlite3_column_int64(st, 0));
    if (access(out, F_OK) == 0) err = 0;
  }
  sqlite3_finalize(st);
  return err;
}

/* Workers' admin states by name (workers.c keeps them as it would have). */
static void load_worker_admin(daemon_t *d) {
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(d->db, "SELECT name, admin FROM worker_admin ORDER BY rowid", -1, &st, NULL) != SQLITE_OK)
    return;
  while (sqlite3_step(st) == SQLITE_ROW) {
    const char *name = (const char *)sqlite3_column_text(st, 0);
    if (name) worker_admin_restore(d, name, sqlite3_column_int(st, 1));
  }
  sqlite3_finalize(st);
}

int store_load(daemon_t *d) {
  if (!d->db) return 0;
  d->next_assignment_id = get_meta(d, "next_assignment_id");
  uint64_t next_job = get_meta(d, "next_job_id");
  sqlite3_stmt *st;
  if (sqlite3_prepare_v2(d->db, "SELECT " JOB_COLUMNS " FROM jobs ORDER BY id", -1, &st, NULL) != SQLITE_OK) {
    ibpt_log_line(IBPT_LOG_ERROR, NULL, "ibpt-daemon: sqlite: %s\n", sqlite3_errmsg(d->db));
    return IBPT_EIO;
  }
  int n = 0;
  struct upgraded {
    uint64_t id;
    uint32_t from;
  } *upgraded = NULL; /* the jobs whose blob was converted, and its version */
  size_t n_upgraded = 0;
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
    uint32_t from = 0;
    char stored[IBPT_SHA256_HEX_LEN];
    uint64_t group = (uint64_t)sqlite3_column_int64(st, 14);
    int64_t frame = sqlite3_column_int64(st, 15);
    double fps = sqlite3_column_double(st, 17);
    /* A blob of a version ibpt_scene_upgrade cannot convert: recompiled
     * from the kept input once the daemon serves (recompile.c), the job
     * held meanwhile with the old blob's header. */
    int recompile = 0;
    ibpt_scene_header_t old_h;
    char input[700];
    if (!err) {
      err = state_scene_parse_ex(file.base, file.len, &blob, &from, stored, &diag);
      ibpt_buf_t old = {0};
      ibpt_diag_t od = {{0}};
      if (err == IBPT_EFORMAT && state_scene_parse_old(file.base, file.len, &old, &from, stored, &od) == 0) {
        memcpy(&old_h, old.base, sizeof(old_h));
        free(old.base);
        recompile = 1;
        err = recompile_check(&old_h, group != 0, frame, fps, &diag);
        if (!err && find_input(d, id, group, input, sizeof(input)) != 0)
          err = ibpt_diag_set(&diag, IBPT_EFORMAT, "blob version %u is no longer read and the job's input is missing",
                              from);
      }
      free(file.base);
    }
    const char *hash = (const char *)sqlite3_column_text(st, 13);
    char got[IBPT_SHA256_HEX_LEN];
    if (!err && recompile) {
      /* The row's hash, checked against the recompiled blob's (or the
       * stored one's) when the recompile ends. */
      if (!hash || strlen(hash) != IBPT_SHA256_HEX_LEN - 1)
        err = ibpt_diag_set(&diag, IBPT_EFORMAT, "the job's row has no SHA-256 of its scene");
      else
        snprintf(got, sizeof(got), "%s", hash);
    } else if (!err) {
      /* A blob of an older version was converted (upgraded below): the row
       * names the stored bytes, or the converted ones once it was written
       * after a conversion that scene.bin has not caught up with. */
      ibpt_sha256_hex(blob.base, blob.len, got);
      if (!hash || (strcmp(hash, got) && (from == IBPT_SCENE_VERSION || strcmp(hash, stored))))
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
    const uint32_t *r2 = ratio[0] || ratio[1] ? ratio : (uint32_t[2]){1, 1};
    job_t *j = recompile ? job_create_recompiling(d, got, id, name ? name : "job", &old_h, tech, r2,
                                                  sqlite3_column_int(st, 6), sqlite3_column_double(st, 9),
                                                  (uint32_t)sqlite3_column_int64(st, 10), &cdiag)
                         : job_create_hashed(d, got, id, name ? name : "job", blob.base, blob.len, tech, r2,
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
    j->group = group;
    j->frame = frame >= -IBPT_FRAME_MAX && frame <= IBPT_FRAME_MAX ? (int32_t)frame : 0;
    /* Outside bytes too: a K the wire cannot carry quarantines the job below. */
    int64_t boost = sqlite3_column_int64(st, 16);
    j->pt_boost = boost >= 1 && boost <= IBPT_WIRE_PT_BOOST_MAX ? (uint32_t)boost : 1;
    if (fps > 0 && fps <= IBPT_FPS_MAX) j->fps = fps; /* else job_create's default, quarantined below for a frame */
    n++;
    if (!strncmp(j->error, "quarantined: ", 13)) {
      j->state = JOB_FAILED; /* stays as it was found, with a zero film */
      j->recompiling = 0;
      j->finished_ms = daemon_now_ms(d);
      free(j->sum[0]);
      free(j->sum[1]);
      j->sum[0] = j->sum[1] = NULL;
      continue;
    }
    if (state_num < 0 || state_num > JOB_FAILED) {
      ibpt_diag_set(&diag, IBPT_EFORMAT, "state %d in the database is not a state", state_num);
      quarantine(d, j, "ibpt.db", diag.msg);
      continue;
    }
    if (j->group && !(fps > 0 && fps <= IBPT_FPS_MAX)) {
      ibpt_diag_set(&diag, IBPT_EFORMAT, "fps %g in the database is not in (0, %g]", fps, IBPT_FPS_MAX);
      quarantine(d, j, "ibpt.db", diag.msg);
      continue;
    }
    if (boost < 1 || boost > IBPT_WIRE_PT_BOOST_MAX) {
      ibpt_diag_set(&diag, IBPT_EFORMAT, "pt_boost %lld in the database is not in 1..%u", (long long)boost,
                    IBPT_WIRE_PT_BOOST_MAX);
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
    if (recompile && recompile_queue(d, j, input, group != 0, j->frame, j->fps) != 0) {
      quarantine(d, j, "scene.bin", "out of memory for its recompile");
      continue;
    }
    /* A converted blob is stored again once the loader's read is over (a
     * write on this connection while the SELECT is open can find its
     * snapshot stale: SQLITE_BUSY at once, the row not written). */
    if (!recompile && from != IBPT_SCENE_VERSION) {
      struct upgraded *more = realloc(upgraded, (n_upgraded + 1) * sizeof(*upgraded));
      if (more) { /* else not stored again: converted again at the next start */
        upgraded = more;
        upgraded[n_upgraded++] = (struct upgraded){j->id, from};
      }
    }
  }
  sqlite3_finalize(st);
  for (size_t k = 0; k < n_upgraded; k++) {
    job_t *j = job_find(d, upgraded[k].id);
    if (j) scene_upgraded(d, j, upgraded[k].from);
  }
  free(upgraded);
  recompile_start(d);
  if (next_job > d->next_job_id) d->next_job_id = next_job;
  ids_reserve_at_start(d);
  load_logs(d);
  load_worker_admin(d);
  sweep_folders(d);
  return n;
}
