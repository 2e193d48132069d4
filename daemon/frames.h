/*
 * Private to ibpt-daemon: animations as groups of frame jobs (frames.c).
 */
#ifndef IBPT_DAEMON_FRAMES_H
#define IBPT_DAEMON_FRAMES_H

#include <stdint.h>

#include "internal.h"

/* Frames of one submission: each is a job holding its compiled scene in
 * memory and a row, and the daemon holds DAEMON_MAX_JOBS (1024) jobs in
 * all; a quarter of that leaves room for other work. Longer animations are
 * submitted in parts (frames=1..256, 257..512, ...). */
#define FRAMES_MAX_PER_SUBMISSION 256

/* 1 when some job is a frame of animation `group` (0 is never a group). */
int frames_group_exists(daemon_t *d, uint64_t group);
/* The job of frame `frame` of `group`, or NULL. */
job_t *frames_job(daemon_t *d, uint64_t group, int32_t frame);
/* The animation as the API shows it (GET /api/v1/jobs/GROUP): state over
 * all frames, progress (the mean of the frames' progress, both passes
 * counting), summed sample counts and targets, and each frame with its
 * job id, state and progress. The caller owns the object. */
struct cJSON *frames_group_json(daemon_t *d, uint64_t group);
/* The frames of `group` (their count in `n`), malloc'ed, valid until the
 * loop's next turn; NULL when out of memory. */
job_t **frames_group_jobs(daemon_t *d, uint64_t group, uint32_t *n);
/* Applies "cancel" or "delete" to every frame of `group` (pause, resume
 * and priority: jobs_change over frames_group_jobs). Returns the HTTP
 * status of success, 200 (204 or 202 for delete: all forgotten, or some
 * once their end is durable), or a negative code with a reason in `msg`:
 * IBPT_ESTATE when no frame could take the action, IBPT_ENOMEM. */
int frames_group_action(daemon_t *d, uint64_t group, const char *action, char *msg, size_t cap);

#endif
