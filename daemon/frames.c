/*
 * Animations on the farm (docs/http-api.md, "Animations"): a submission
 * with frames=A..B becomes one job per frame, each an ordinary job with
 * its own compiled scene (compiled at its frame in the import child), its
 * folder, its row and its image, tagged with the animation's group id and
 * its frame number. The group itself is no object of its own: it is the
 * set of jobs that carry its id (ids come from the same counter as jobs',
 * so a group id never names a job), which is what makes it survive a
 * restart with nothing but the jobs table's group_id and frame columns.
 * Frames are created in frame order, so the scheduler (priority, then
 * age) hands out frame A first; when its samples are all handed out the
 * next devices take frame A+1, so many devices render several frames at
 * once and few split one frame by samples.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "frames.h"
#include "ibpt/progress.h"

int frames_group_exists(daemon_t *d, uint64_t group) {
  if (group == 0) return 0;
  for (job_t *j = d->jobs; j; j = j->next)
    if (j->group == group) return 1;
  return 0;
}

job_t *frames_job(daemon_t *d, uint64_t group, int32_t frame) {
  for (job_t *j = d->jobs; group && j; j = j->next)
    if (j->group == group && j->frame == frame) return j;
  return NULL;
}

static int job_ended(const job_t *j) {
  return j->state == JOB_DONE || j->state == JOB_CANCELLED || j->state == JOB_FAILED;
}

/* ETA to JSON: a number, or null for none. */
static void add_eta(cJSON *o, double eta) {
  if (eta >= 0) cJSON_AddNumberToObject(o, "eta_s", eta);
  else cJSON_AddNullToObject(o, "eta_s");
}

cJSON *frames_group_json(daemon_t *d, uint64_t group) {
  cJSON *o = cJSON_CreateObject();
  char id[32];
  snprintf(id, sizeof(id), "%llu", (unsigned long long)group);
  cJSON_AddStringToObject(o, "id", id);
  cJSON_AddStringToObject(o, "kind", "animation");
  cJSON *frames = cJSON_CreateArray();
  unsigned n = 0, running = 0, queued = 0, paused = 0, failed = 0, cancelled = 0, ended = 0;
  double progress = 0, spp[2] = {0, 0}, target[2] = {0, 0};
  /* The group's progress and ETA by the one definition (ibpt/progress.h):
   * its frames' samples and targets summed per pass (an ended frame
   * whole), weighted by the cost per sample measured over its frames;
   * the ETA is the work left over the rates of the frames rendering now
   * (frames render at once on a big farm, one after another on a small
   * one: what renders now is what the rest will get). */
  ibpt_progress_t gp;
  memset(&gp, 0, sizeof(gp));
  double secs[2] = {0, 0}, samples[2] = {0, 0}, rate_s = 0, rate_n = 0, mean = 0;
  /* The frames done, for a rate while no rendering frame has one yet. */
  double done_spp[2] = {0, 0}, done_elapsed = 0;
  int rendering = 0;
  int32_t first = 0, last = 0;
  const job_t *any = NULL;
  for (const job_t *j = d->jobs; j; j = j->next) {
    if (j->group != group) continue;
    if (!any || j->frame < first) first = j->frame;
    if (!any || j->frame > last) last = j->frame;
    any = j;
    n++;
    jobinfo_progress_t jp;
    jobinfo_progress(d, (job_t *)j, &jp);
    double p = job_ended(j) ? 1.0 : jp.fraction; /* an ended frame is whole */
    mean += p;
    cJSON *f = cJSON_CreateObject();
    cJSON_AddNumberToObject(f, "frame", j->frame);
    snprintf(id, sizeof(id), "%llu", (unsigned long long)j->id);
    cJSON_AddStringToObject(f, "job", id);
    cJSON_AddStringToObject(f, "state", job_shown_state(j));
    cJSON_AddNumberToObject(f, "progress", p);
    add_eta(f, jp.eta);
    for (int t = 0; t < 2; t++) {
      uint32_t tg = j->ratio[t] && j->spp_target[t] != UINT32_MAX ? j->spp_target[t] : 0;
      cJSON_AddNumberToObject(f, t ? "spp_lt" : "spp_pt", (double)j->merged[t]);
      cJSON_AddNumberToObject(f, t ? "spp_target_lt" : "spp_target_pt", tg);
      spp[t] += (double)j->merged[t];
      target[t] += tg;
      gp.use[t] |= j->ratio[t] != 0;
      gp.target[t] += tg;
      gp.done[t] += job_ended(j) ? tg : j->merged[t] < tg ? j->merged[t] : tg;
      if (jp.units_seconds) {
        secs[t] += jp.pass_seconds[t];
        samples[t] += (double)jp.pass_samples[t];
      }
    }
    if (!job_ended(j) && jp.rate > 0) {
      rendering = 1;
      if (jp.units_seconds) rate_s += jp.rate;
      else rate_n += jp.rate;
    }
    cJSON_AddItemToArray(frames, f);
    if (j->state == JOB_DONE) {
      done_elapsed += job_elapsed(d, j);
      for (int t = 0; t < 2; t++) done_spp[t] += (double)j->merged[t];
    }
    if (job_ended(j)) {
      ended++;
      failed += j->state == JOB_FAILED;
      cancelled += j->state == JOB_CANCELLED;
    } else if (j->state == JOB_FINISHING) { /* ending: running until durable */
      running++;
    } else if (j->paused) {
      paused++;
    } else if (j->state == JOB_RUNNING) {
      running++;
    } else {
      queued++;
    }
  }
  /* The jobs list is in age order, which is frame order here. */
  cJSON_AddStringToObject(o, "name", any ? any->name : "");
  const char *state = running ? "running" : queued ? "queued" : paused ? "paused" : failed ? "failed"
                      : cancelled ? "cancelled" : "done";
  cJSON_AddStringToObject(o, "state", state);
  cJSON_AddNumberToObject(o, "frame_first", first);
  cJSON_AddNumberToObject(o, "frame_last", last);
  cJSON_AddNumberToObject(o, "frames_total", n);
  cJSON_AddNumberToObject(o, "frames_done", ended);
  for (int t = 0; t < 2; t++) gp.cost[t] = samples[t] > 0 ? secs[t] / samples[t] : 0;
  gp.done_flag = n && ended == n;
  ibpt_progress_eval_t ge;
  ibpt_progress_eval(&gp, &ge);
  int seconds = gp.cost[0] > 0 || gp.cost[1] > 0; /* the units of ge's work */
  double rate = seconds ? rate_s : rate_n, eta = -1;
  if (!(rate > 0) && running && done_elapsed > 0) {
    /* A frame renders but has no rate of its own yet (its first second
     * and two results): on a farm that renders the frames one after
     * another (frames of a few seconds each) that is most of the time, and
     * the ETA was null. The frames done give the rate instead: their work,
     * in the units of ge, over the seconds they rendered (frames rendered
     * side by side count their seconds each: then an ETA too long). */
    ibpt_progress_t dp = gp;
    ibpt_progress_eval_t de;
    for (int t = 0; t < 2; t++) dp.target[t] = dp.done[t] = (uint64_t)done_spp[t];
    dp.done_flag = 1;
    ibpt_progress_eval(&dp, &de);
    if (de.work_done > 0) rate = de.work_done / done_elapsed;
  }
  if (gp.target[0] + gp.target[1] > 0) {
    progress = ge.fraction;
    if (ended < n && (rendering || running) && rate > 0 && ge.work_left >= 0) eta = ge.work_left / rate;
  } else {
    progress = n ? mean / n : 0; /* frames with a time limit only: no work to sum */
  }
  if (ended < n && progress > IBPT_PROGRESS_UNFINISHED_MAX) progress = IBPT_PROGRESS_UNFINISHED_MAX;
  cJSON_AddNumberToObject(o, "progress", progress);
  add_eta(o, eta);
  cJSON_AddNumberToObject(o, "spp_pt", spp[0]);
  cJSON_AddNumberToObject(o, "spp_lt", spp[1]);
  cJSON_AddNumberToObject(o, "spp_target_pt", target[0]);
  cJSON_AddNumberToObject(o, "spp_target_lt", target[1]);
  cJSON *acts = cJSON_AddArrayToObject(o, "actions");
  if (ended < n) cJSON_AddItemToArray(acts, cJSON_CreateString("cancel"));
  if (queued + running) cJSON_AddItemToArray(acts, cJSON_CreateString("pause"));
  if (paused) cJSON_AddItemToArray(acts, cJSON_CreateString("resume"));
  if (ended < n) cJSON_AddItemToArray(acts, cJSON_CreateString("priority"));
  cJSON_AddItemToArray(acts, cJSON_CreateString("delete"));
  cJSON_AddItemToObject(o, "frames", frames);
  return o;
}

/* The ids of the group's frames (the list may change under an action). */
static uint64_t *group_ids(daemon_t *d, uint64_t group, unsigned *n) {
  *n = 0;
  for (job_t *j = d->jobs; j; j = j->next) *n += j->group == group;
  uint64_t *ids = malloc(sizeof(*ids) * (*n + 1));
  unsigned k = 0;
  for (job_t *j = d->jobs; ids && j; j = j->next)
    if (j->group == group) ids[k++] = j->id;
  return ids;
}

job_t **frames_group_jobs(daemon_t *d, uint64_t group, uint32_t *n) {
  *n = 0;
  for (job_t *j = d->jobs; j; j = j->next) *n += j->group == group;
  job_t **jobs = malloc(sizeof(*jobs) * (*n + 1));
  uint32_t k = 0;
  for (job_t *j = d->jobs; jobs && j; j = j->next)
    if (j->group == group) jobs[k++] = j;
  return jobs;
}

int frames_group_action(daemon_t *d, uint64_t group, const char *action, char *msg, size_t cap) {
  unsigned n;
  uint64_t *ids = group_ids(d, group, &n);
  if (!ids) return snprintf(msg, cap, "out of memory"), IBPT_ENOMEM;
  unsigned changed = 0, gone = 0;
  for (unsigned k = 0; k < n; k++) {
    job_t *j = job_find(d, ids[k]);
    if (!j) continue;
    if (!strcmp(action, "cancel")) {
      if (!job_ended(j)) job_cancel(d, j), changed++;
    } else if (!strcmp(action, "delete")) {
      gone += job_delete(d, j) != 0;
      changed++;
    }
  }
  free(ids);
  if (!strcmp(action, "delete")) return gone == changed ? 204 : 202;
  if (!changed && strcmp(action, "cancel") != 0) {
    snprintf(msg, cap, "animation %llu: no frame can %s now", (unsigned long long)group, action);
    return IBPT_ESTATE;
  }
  return 200;
}
