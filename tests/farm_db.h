/*
 * Test helpers for the farm tests that read a daemon's database
 * (DATA/ibpt.db) while it runs: WAL mode, so a reader sees what is
 * committed. Most of the daemon's row writes (job rows, log entries) are
 * committed in batches in its thread pool, after the reply of the request
 * that made them (README, limits: job-table writes): a test that checks a
 * row waits for it (farm_db_wait_*), never reads once.
 */
#ifndef IBPT_TEST_FARM_DB_H
#define IBPT_TEST_FARM_DB_H

#include <sqlite3.h>
#include <stdio.h>
#include <unistd.h>

#include "farm_util.h"

/* The one integer that `sql` yields on DATA/ibpt.db, -1 when it fails
 * (no such file or table, no row). */
static inline long long farm_db_int(const char *data, const char *sql) {
  char db[400];
  snprintf(db, sizeof(db), "%s/ibpt.db", data);
  sqlite3 *sq;
  long long v = -1;
  if (sqlite3_open_v2(db, &sq, SQLITE_OPEN_READONLY, NULL) == SQLITE_OK) {
    sqlite3_busy_timeout(sq, 10000);
    sqlite3_stmt *st;
    if (sqlite3_prepare_v2(sq, sql, -1, &st, NULL) == SQLITE_OK) {
      if (sqlite3_step(st) == SQLITE_ROW) v = sqlite3_column_int64(st, 0);
      sqlite3_finalize(st);
    }
  }
  sqlite3_close(sq);
  return v;
}

/* farm_db_int() once it is `want` (`at_least`: at least `want`), or its
 * last value after `secs`. */
static inline long long farm_db_wait(const char *data, const char *sql, long long want, int at_least, double secs) {
  long long v = farm_db_int(data, sql);
  for (double t0 = farm_now(); (at_least ? v < want : v != want) && farm_now() - t0 < secs; v = farm_db_int(data, sql))
    usleep(100000);
  return v;
}

#endif
