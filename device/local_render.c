/*
 * The local renderer: every given device runs in its own thread, taking
 * launches of consecutive global sample indices from one shared schedule,
 * and the host merges each launch's film into double-precision sums. As a
 * sample's value depends only on its index, the image does not depend on
 * which device rendered which launch.
 */
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ibpt/device.h"

/* Paths per chunk handed to a device (which cuts it into launches of its
 * own size, summing on the device): about half a second on a 2-core CPU;
 * the chunk is the unit of progress, of the host merge and of the time
 * limit. */
#define PATHS_PER_LAUNCH (1u << 19)

typedef struct {
  pthread_mutex_t lock;
  const ibpt_render_opts_t *opts;
  uint32_t width, height, max_depth, rr_depth;
  uint32_t launch_spp;          /* samples per launch */
  uint64_t next[2];             /* next global sample index to hand out */
  uint64_t target;              /* per technique; UINT64_MAX for none */
  int use[2];                   /* which techniques this render uses */
  double start, deadline;
  ibpt_render_result_t *result;
  int error;
  ibpt_diag_t diag;
} render_state_t;

typedef struct {
  render_state_t *st;
  ibpt_device_t *dev;
} device_thread_t;

static double now_seconds(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Picks the next launch under the lock: the used technique that is behind
 * (PT on a tie), so the PT:LT counts stay at 1:1. Returns 0 when done. */
static int next_launch(render_state_t *st, uint32_t *tech, uint32_t *begin, uint32_t *count) {
  if (st->error) return 0;
  if (st->opts->cancel && *st->opts->cancel) return 0;
  if (st->deadline > 0 && now_seconds() >= st->deadline) return 0;
  int pick = -1;
  for (int t = 0; t < 2; t++) {
    if (!st->use[t] || st->next[t] >= st->target) continue;
    if (pick < 0 || st->next[t] < st->next[pick]) pick = t;
  }
  if (pick < 0) return 0;
  uint64_t n = st->launch_spp;
  if (st->target - st->next[pick] < n) n = st->target - st->next[pick];
  /* Global sample indices are 32-bit in the kernels. */
  if (st->next[pick] + n > UINT32_MAX) return 0;
  *tech = (uint32_t)pick;
  *begin = (uint32_t)st->next[pick];
  *count = (uint32_t)n;
  st->next[pick] += n;
  return 1;
}

static void *device_main(void *arg) {
  device_thread_t *dt = arg;
  render_state_t *st = dt->st;
  size_t pixels = (size_t)st->width * st->height;
  float *film = malloc(pixels * 4 * sizeof(float));
  ibpt_diag_t diag;
  if (!film) {
    pthread_mutex_lock(&st->lock);
    if (!st->error) st->error = ibpt_diag_set(&st->diag, IBPT_ENOMEM, "out of memory");
    pthread_mutex_unlock(&st->lock);
    return NULL;
  }
  for (;;) {
    uint32_t tech, begin, count;
    pthread_mutex_lock(&st->lock);
    int more = next_launch(st, &tech, &begin, &count);
    pthread_mutex_unlock(&st->lock);
    if (!more) break;
    ibpt_pass_params_t pp = {0};
    pp.seed = st->opts->seed;
    pp.n_pt = st->use[IBPT_TECH_PT] ? 1.0f : 0.0f;
    pp.n_lt = st->use[IBPT_TECH_LT] ? 1.0f : 0.0f;
    pp.sample_begin = begin;
    pp.sample_count = count;
    pp.width = st->width;
    pp.height = st->height;
    pp.max_depth = st->max_depth;
    pp.rr_depth = st->rr_depth;
    uint64_t rays = 0;
    int err = ibpt_device_run_pass(dt->dev, tech, &pp, film, &rays, &diag);
    pthread_mutex_lock(&st->lock);
    if (err) {
      if (!st->error) {
        st->error = err;
        st->diag = diag;
      }
      pthread_mutex_unlock(&st->lock);
      break;
    }
    ibpt_render_result_t *r = st->result;
    double *sum = tech == IBPT_TECH_PT ? r->pt_sum : r->lt_sum;
    for (size_t i = 0; i < pixels; i++) {
      sum[3 * i + 0] += film[4 * i + 0];
      sum[3 * i + 1] += film[4 * i + 1];
      sum[3 * i + 2] += film[4 * i + 2];
      r->dropped += (uint64_t)film[4 * i + 3];
    }
    r->rays += rays;
    if (tech == IBPT_TECH_PT)
      r->spp_pt += count;
    else
      r->spp_lt += count;
    r->seconds = now_seconds() - st->start;
    if (st->opts->on_progress) {
      ibpt_render_progress_t p;
      p.seconds = r->seconds;
      p.spp_pt = r->spp_pt;
      p.spp_lt = r->spp_lt;
      p.spp_target = st->target == UINT64_MAX ? 0 : st->target;
      p.time_limit = st->opts->time_limit;
      st->opts->on_progress(st->opts->user, &p);
    }
    pthread_mutex_unlock(&st->lock);
  }
  free(film);
  return NULL;
}

int ibpt_render_local(ibpt_device_t **devs, int num_devs, const void *blob, size_t len,
                      const ibpt_render_opts_t *opts, ibpt_render_result_t *result,
                      ibpt_diag_t *diag) {
  memset(result, 0, sizeof(*result));
  if (num_devs < 1) return ibpt_diag_set(diag, IBPT_ENODEV, "no device to render on");
  if (opts->spp == 0 && !(opts->time_limit > 0))
    return ibpt_diag_set(diag, IBPT_EINVAL, "give a sample count or a time limit");
  const ibpt_scene_header_t *h = blob;
  render_state_t st;
  memset(&st, 0, sizeof(st));
  st.opts = opts;
  st.width = h->camera.width;
  st.height = h->camera.height;
  st.max_depth = opts->max_depth ? opts->max_depth : h->max_depth;
  st.rr_depth = opts->rr_depth_override != UINT32_MAX ? opts->rr_depth_override : h->rr_depth;
  size_t pixels = (size_t)st.width * st.height;
  st.launch_spp = opts->chunk_spp ? opts->chunk_spp
                                  : (uint32_t)((PATHS_PER_LAUNCH + pixels - 1) / pixels);
  st.target = opts->spp ? opts->spp : UINT64_MAX;
  st.use[IBPT_TECH_PT] = opts->technique != IBPT_RENDER_LT;
  st.use[IBPT_TECH_LT] = opts->technique != IBPT_RENDER_PT;
  st.result = result;
  result->width = st.width;
  result->height = st.height;
  result->pt_sum = calloc(pixels * 3, sizeof(double));
  result->lt_sum = calloc(pixels * 3, sizeof(double));
  device_thread_t *dts = calloc((size_t)num_devs, sizeof(*dts));
  pthread_t *threads = calloc((size_t)num_devs, sizeof(*threads));
  if (!result->pt_sum || !result->lt_sum || !dts || !threads) {
    free(dts);
    free(threads);
    ibpt_render_result_free(result);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for the film");
  }
  for (int i = 0; i < num_devs; i++) {
    int err = ibpt_device_set_scene(devs[i], blob, len, diag);
    if (err) {
      free(dts);
      free(threads);
      ibpt_render_result_free(result);
      return err;
    }
  }
  pthread_mutex_init(&st.lock, NULL);
  st.start = now_seconds();
  st.deadline = opts->time_limit > 0 ? st.start + opts->time_limit : 0;
  int started = 0;
  for (int i = 0; i < num_devs; i++) {
    dts[i].st = &st;
    dts[i].dev = devs[i];
    if (pthread_create(&threads[i], NULL, device_main, &dts[i]) != 0) break;
    started++;
  }
  for (int i = 0; i < started; i++) pthread_join(threads[i], NULL);
  pthread_mutex_destroy(&st.lock);
  result->seconds = now_seconds() - st.start;
  free(dts);
  free(threads);
  if (started == 0 && !st.error)
    st.error = ibpt_diag_set(&st.diag, IBPT_ENOMEM, "could not start render threads");
  if (st.error) {
    if (diag) *diag = st.diag;
    ibpt_render_result_free(result);
    return st.error;
  }
  if (opts->cancel && *opts->cancel) return IBPT_EINTR;
  return 0;
}

void ibpt_render_result_free(ibpt_render_result_t *r) {
  free(r->pt_sum);
  free(r->lt_sum);
  r->pt_sum = r->lt_sum = NULL;
}

void ibpt_render_result_image(const ibpt_render_result_t *r, float *rgb, float *pt_rgb,
                              float *lt_rgb) {
  size_t n = (size_t)r->width * r->height * 3;
  double spt = r->spp_pt ? 1.0 / (double)r->spp_pt : 0.0;
  double slt = r->spp_lt ? 1.0 / (double)r->spp_lt : 0.0;
  for (size_t i = 0; i < n; i++) {
    double a = r->pt_sum[i] * spt, b = r->lt_sum[i] * slt;
    if (rgb) rgb[i] = (float)(a + b);
    if (pt_rgb) pt_rgb[i] = (float)a;
    if (lt_rgb) lt_rgb[i] = (float)b;
  }
}
