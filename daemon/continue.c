/*
 * Continue (issue 12, item 1): an ended job (done or cancelled) renders on
 * to new targets. Its sums keep growing with new sample indices
 * (next_sample onwards, after the ranges it ended without), so that its
 * image is that of a clean render of every index below the new targets.
 *
 * Order: the sums are in memory first (read back off the loop from the
 * final checkpoint when they were freed to disk, held aside), then the
 * database row takes the new targets and the queued state (the commit
 * point, store_put_job_continued), and only once it is committed does the
 * job take them in memory (it gets work), the answer go out (200) and a
 * checkpoint with the new targets start (store_job_continued). A refused
 * row changes nothing: the job stays ended, its sums go back, 500/507
 * with SQLite's reason. A crash before the row leaves the old ended job
 * with its checkpoint and image; a crash after it restarts the continued
 * job from the ended checkpoint (the loader accepts an ended checkpoint
 * whose targets are at most the row's for a job that has not ended), with
 * exact counts.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/log.h"
#include "internal.h"

/* A continue's sample target: at most a submission's spp (http.c). */
#define CONTINUE_MAX_SPP (1u << 30)

typedef struct {
  daemon_t *d;
  uint64_t job;
  uint32_t target[2];
  double time_limit;
  job_continue_cb cb;
  void *arg;
  /* Held until the row commits: the sums read back from disk, or a zero
   * film's new ones (a job ended before any merge holds none). */
  job_sums_t *sums;
  double *fresh[2];
} cont_t;

static void cont_free(cont_t *c) {
  if (c->sums) job_sums_free(c->sums);
  free(c->sums);
  free(c->fresh[0]);
  free(c->fresh[1]);
  free(c);
}

static int ended_for_continue(const job_t *j) { return j->state == JOB_DONE || j->state == JOB_CANCELLED; }

/* The job's current "spp" (the largest sample target of its passes), 0
 * when it has none (a time limit only). */
static uint32_t spp_of(const job_t *j) {
  uint32_t s = 0;
  for (int t = 0; t < 2; t++)
    if (j->ratio[t] && j->spp_target[t] != UINT32_MAX && j->spp_target[t] > s) s = j->spp_target[t];
  return s;
}

/* Checks `m` against `j` and fills the new targets and time limit; 0, or
 * IBPT_ESTATE (the job cannot continue now) or IBPT_EINVAL (the request)
 * with the reason in `why`. */
static int plan(daemon_t *d, const job_t *j, const job_more_t *m, uint32_t target[2], double *time_limit, char *why,
                size_t n) {
  if (!ended_for_continue(j) || j->continuing || j->delete_pending) {
    snprintf(why, n, "job %llu: %s%s; only a done or cancelled job continues", (unsigned long long)j->id,
             job_shown_state(j), j->continuing ? " (a continue is under way)" : "");
    return IBPT_ESTATE;
  }
  if (m->spp < 0 && m->add < 0 && m->time < 0) {
    snprintf(why, n, "spp, add, time: give a new sample target (spp=N or add=N) or time limit (time=S)");
    return IBPT_EINVAL;
  }
  if (m->spp >= 0 && m->add >= 0) {
    snprintf(why, n, "spp, add: give one of them");
    return IBPT_EINVAL;
  }
  uint64_t spp = m->spp >= 0 ? (uint64_t)m->spp : 0;
  if (m->add >= 0) {
    if (!spp_of(j)) {
      snprintf(why, n, "add: job %llu has no sample target (a time limit only); give time=S",
               (unsigned long long)j->id);
      return IBPT_EINVAL;
    }
    spp = (uint64_t)spp_of(j) + (uint64_t)m->add;
    if (spp > CONTINUE_MAX_SPP) {
      snprintf(why, n, "add: the target would be %llu, above %u", (unsigned long long)spp, CONTINUE_MAX_SPP);
      return IBPT_EINVAL;
    }
  }
  for (int t = 0; t < 2; t++) {
    /* An older daemon's cancel dropped its in-flight ranges: those indices
     * are unknown, and a target above them would never be reached. */
    uint64_t holes = 0;
    for (const range_t *r = j->holes[t]; r; r = r->next) holes += r->count;
    if (j->ratio[t] && j->merged[t] + holes < j->next_sample[t]) {
      snprintf(why, n, "job %llu ended without a record of %llu of its sample indices (an older daemon); it cannot "
               "continue exactly", (unsigned long long)j->id,
               (unsigned long long)(j->next_sample[t] - j->merged[t] - holes));
      return IBPT_ESTATE;
    }
  }
  uint32_t rmax = j->ratio[0] > j->ratio[1] ? j->ratio[0] : j->ratio[1];
  const char *tn[2] = {"PT", "LT"};
  for (int t = 0; t < 2; t++) {
    target[t] = j->spp_target[t];
    if (!spp || !j->ratio[t]) continue;
    /* As a submission's spp: per pass by the ratio (job_create). */
    target[t] = (uint32_t)((spp * j->ratio[t] + rmax - 1) / rmax);
    if (target[t] < j->next_sample[t]) {
      snprintf(why, n, "%s: %llu is below the %u samples per pixel of %s the job has handed out",
                 m->add >= 0 ? "add" : "spp", (unsigned long long)spp, j->next_sample[t], tn[t]);
      return IBPT_EINVAL;
    }
  }
  *time_limit = m->time >= 0 ? m->time : j->time_limit;
  double elapsed = job_elapsed(d, j);
  if (*time_limit > 0 && *time_limit <= elapsed) {
    snprintf(why, n, "time: the job has rendered %.3f s already; its time limit %.3f s leaves nothing%s", elapsed,
             *time_limit, m->time >= 0 ? "" : " (give a larger time=S)");
    return IBPT_EINVAL;
  }
  int all = 1;
  for (int t = 0; t < 2; t++)
    if (j->ratio[t] && (target[t] == UINT32_MAX || j->merged[t] < target[t])) all = 0;
  if (all) {
    snprintf(why, n, "spp: job %llu has its %u samples per pixel already; give a larger spp or add",
             (unsigned long long)j->id, spp_of(j));
    return IBPT_EINVAL;
  }
  return 0;
}

/* The row is committed: the job takes its new targets and sums and
 * becomes queued, then its first checkpoint with them starts. */
static void apply(cont_t *c, job_t *j) {
  daemon_t *d = c->d;
  j->continuing = 0;
  for (int t = 0; t < 2; t++) {
    if (c->sums) {
      free(j->sum[t]); /* NULL: an ended job's sums on disk are not held */
      j->sum[t] = c->sums->sum[t];
      c->sums->sum[t] = NULL;
    } else if (!j->sum[t]) {
      j->sum[t] = c->fresh[t];
      c->fresh[t] = NULL;
    }
  }
  if (c->sums) j->sums_on_disk = 0;
  j->elapsed_before = job_elapsed(d, j);
  j->started_ms = j->finished_ms = 0;
  j->paused = 0;
  j->paused_since_ms = j->paused_total_ms = 0;
  j->sps_recent = 0;
  j->recent_ms = j->recent_samples = 0;
  j->spp_target[0] = c->target[0];
  j->spp_target[1] = c->target[1];
  j->time_limit = c->time_limit;
  j->error[0] = '\0';
  j->state = JOB_QUEUED; /* the ranges it ended without are its holes: handed out first */
  j->checkpointed_merged = UINT64_MAX; /* retried by the periodic checkpoint if this one cannot start */
  store_job_continued(d, j);
  d->dirty = 1;
  ibpt_log_line(IBPT_LOG_INFO, &(ibpt_log_fields_t){.job = j->id}, "job %llu continued to %u PT + %u LT spp, time limit %g s\n", (unsigned long long)j->id,
          j->spp_target[0], j->spp_target[1], j->time_limit);
}

/* The continued row's commit (or refusal): answered from here. */
static void row_stored(daemon_t *d, void *arg, int err, const char *why) {
  cont_t *c = arg;
  job_t *j = job_find(d, c->job);
  if (!j) {
    c->cb(c->arg, NULL, IBPT_ENOTFOUND, "the job was forgotten while its continue was stored");
  } else if (err) {
    j->continuing = 0; /* nothing changed: still ended, its sums where they were */
    char msg[500];
    snprintf(msg, sizeof(msg), "job %llu: its continue could not be stored (nothing changed): sqlite: %.300s",
             (unsigned long long)j->id, why);
    ibpt_log_line(IBPT_LOG_ERROR, &(ibpt_log_fields_t){.job = j->id}, "ibpt-daemon: %s\n", msg);
    c->cb(c->arg, j, err, msg);
  } else {
    apply(c, j);
    c->cb(c->arg, j, 0, NULL);
  }
  cont_free(c);
}

/* The sums are at hand: the row with the new targets is queued; the job
 * stays as it is (ended, continuing) until it commits. */
static void store_row(cont_t *c, job_t *j) {
  j->continuing = 1;
  store_put_job_continued(c->d, j, c->target, c->time_limit, row_stored, c);
}

static void sums_loaded(daemon_t *d, void *arg, uint64_t id, job_sums_t *sums, int err, const char *msg) {
  cont_t *c = arg;
  job_t *j = job_find(d, id);
  if (!j) {
    c->cb(c->arg, NULL, IBPT_ENOTFOUND, "the job was forgotten while its sums were read back");
  } else if (!sums) {
    j->continuing = 0;
    char why[500];
    snprintf(why, sizeof(why), "job %llu: its sums cannot be read back: %.400s", (unsigned long long)id, msg);
    c->cb(c->arg, j, err == IBPT_ENOMEM ? IBPT_ENOMEM : IBPT_EIO, why);
  } else if (!ended_for_continue(j) || !j->sums_on_disk) {
    j->continuing = 0;
    c->cb(c->arg, j, IBPT_ESTATE, "the job changed while its sums were read back");
  } else {
    for (int t = 0; t < 2; t++)
      if (sums->merged[t] != j->merged[t]) {
        j->continuing = 0;
        char why[200];
        snprintf(why, sizeof(why), "job %llu: its checkpoint has %llu %s samples, the job %llu",
                 (unsigned long long)j->id, (unsigned long long)sums->merged[t], t ? "LT" : "PT",
                 (unsigned long long)j->merged[t]);
        c->cb(c->arg, j, IBPT_EIO, why); /* the checkpoint disagrees: 500 */
        free(c);
        return;
      }
    /* Kept until the row commits (the caller frees what it was given). */
    c->sums = malloc(sizeof(*c->sums));
    if (!c->sums) {
      j->continuing = 0;
      c->cb(c->arg, j, IBPT_ENOMEM, "out of memory");
      free(c);
      return;
    }
    *c->sums = *sums;
    memset(sums, 0, sizeof(*sums));
    store_row(c, j);
    return;
  }
  free(c);
}

void job_continue(daemon_t *d, job_t *j, const job_more_t *m, job_continue_cb cb, void *arg) {
  char why[400];
  cont_t *c = calloc(1, sizeof(*c));
  if (!c) {
    cb(arg, j, IBPT_ENOMEM, "out of memory");
    return;
  }
  *c = (cont_t){.d = d, .job = j->id, .cb = cb, .arg = arg};
  int status = plan(d, j, m, c->target, &c->time_limit, why, sizeof(why));
  if (!status && j->sums_on_disk) {
    /* Its sums come back into memory: they count against the budget. */
    uint64_t need = jobs_memory(d) + job_memory_cost(j->width, j->height, j->blob_len, 0);
    if (need > d->memory_budget) {
      snprintf(why, sizeof(why), "memory: the job's film needs %llu bytes more than --memory-budget %llu leaves",
               (unsigned long long)(need - d->memory_budget), (unsigned long long)d->memory_budget);
      status = IBPT_ELIMIT;
    }
  }
  if (status) {
    cb(arg, j, status, why);
    free(c);
    return;
  }
  if (!j->sums_on_disk) {
    size_t n = (size_t)j->width * j->height * 3;
    for (int t = 0; t < 2; t++) /* a zero film (ended before any merge) gets its sums */
      if (!j->sum[t] && !(c->fresh[t] = calloc(n, sizeof(double)))) {
        cb(arg, j, IBPT_ENOMEM, "out of memory for the job's film");
        cont_free(c);
        return;
      }
    store_row(c, j);
    return;
  }
  j->continuing = 1;
  store_sums_load(d, j, sums_loaded, c);
}
