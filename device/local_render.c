/*
 * The local renderer: every given device runs in its own thread, taking
 * launches of consecutive global sample indices from one shared schedule,
 * and the host merges each launch's film into double-precision sums. As a
 * sample's value depends only on its index, the image does not depend on
 * which device rendered which launch.
 */
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ibpt/device.h"
#include "ibpt/ratio.h"

/* Paths per chunk handed to a device (which cuts it into launches of its
 * own size, summing on the device): about half a second on a 2-core CPU;
 * the chunk is the unit of progress, of the host merge and of the time
 * limit. */
#define PATHS_PER_LAUNCH (1u << 19)
/* Chunks a small sample-limited render is cut into at least: enough for
 * 2-4 devices to share it. */
#define MIN_CHUNKS 4u
/* Paths a chunk keeps at least where a small render is cut into
 * MIN_CHUNKS: about one device launch (IBPT_LAUNCH_PATHS_MIN in
 * device.c). Each chunk pays fixed costs around its launches (clearing
 * the sums, the reduction, the readback, the host merge, the device
 * thread's wake-up: 0.2-15 ms on this loaded 2-core machine), which a
 * chunk of a few thousand paths does not cover (a 64x64 render of 16 spp
 * in four chunks kept its PoCL device busy 87-96% of its wall time, as
 * one chunk 95-100%: bench/results/render-vm.md), and on a GPU a launch
 * of so few work-items leaves most of the chip idle. A render of fewer
 * paths is one chunk. */
#define CHUNK_PATHS_MIN (1u << 18)

typedef struct {
  pthread_mutex_t lock;
  const ibpt_render_opts_t *opts;
  uint32_t width, height, max_depth, rr_depth;
  uint32_t launch_spp;          /* samples per launch */
  uint64_t next[2];             /* next global sample index to hand out */
  uint64_t target;              /* per technique; UINT64_MAX for none */
  uint64_t total_cap;           /* both techniques together; UINT64_MAX for none */
  int use[2];                   /* which techniques this render uses */
  uint32_t pt_boost;            /* the multiplier map's K (ibpt), else 0 */
  /* --ratio auto (see ratio_update): per technique, merged chunks, their
   * device seconds, and per pixel the sum over chunks of (chunk's
   * luminance sum)^2 / (chunk's count); the share of time PT gets. */
  uint64_t chunks[2];
  double chunk_seconds[2];
  double *lum_sq[2];
  double *tile_var[2]; /* --ratio tiles: per tile, the variance summed over its pixels */
  double share_pt;
  double busy[2]; /* device seconds of each technique's merged chunks (progress) */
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

/* Device seconds per sample pass of technique t so far (1 before any). */
static double cost_per_sample(const render_state_t *st, int t) {
  uint64_t n = t == IBPT_TECH_PT ? st->result->spp_pt : st->result->spp_lt;
  return n && st->chunk_seconds[t] > 0 ? st->chunk_seconds[t] / (double)n : 1.0;
}

/* Chunks of each technique merged before --ratio auto moves off 1:1: the
 * variance comes from the spread between chunks, and fewer than this is
 * too noisy to act on. */
#define RATIO_MIN_CHUNKS 3
/* The auto share of PT time stays in [0.1, 0.9]: a technique is never
 * starved, whatever a noisy estimate says. */
#define RATIO_SHARE_MIN 0.1
/* A sample-limited --ratio auto render measures with chunks of at most
 * spp / (RATIO_PILOT_DIVISOR * RATIO_MIN_CHUNKS) samples until each
 * technique has RATIO_MIN_CHUNKS merged chunks (as the daemon's ratio=auto
 * measures with short assignments first): the pilot takes about a quarter
 * of the render, so the split is chosen while most of it is still to
 * come, whatever the devices' relative speeds. */
#define RATIO_PILOT_DIVISOR 4

/* Whether --ratio auto is still measuring: a technique has fewer than
 * RATIO_MIN_CHUNKS merged chunks. Launches are then keyed by sample count
 * (1:1), so that both techniques reach the count: keyed by time, the
 * cheaper technique took the short render's launches and the other never
 * got its chunks on a machine where their costs are far apart. */
static int ratio_piloting(const render_state_t *st) {
  return st->opts->ratio_auto && st->use[0] && st->use[1] &&
         (st->chunks[0] < RATIO_MIN_CHUNKS || st->chunks[1] < RATIO_MIN_CHUNKS);
}

/* The scheduling key of technique t: the samples handed out, or with
 * --ratio auto the device time they cost over the technique's share. */
static double launch_key(const render_state_t *st, int t) {
  if (!st->opts->ratio_auto || ratio_piloting(st)) return (double)st->next[t];
  double share = t == IBPT_TECH_PT ? st->share_pt : 1.0 - st->share_pt;
  return (double)st->next[t] * cost_per_sample(st, t) / share;
}

/* Picks the next launch under the lock: the used technique that is behind
 * (PT on a tie), so the PT:LT counts stay at 1:1, or with --ratio auto
 * their device times at share_pt : 1 - share_pt. Returns 0 when done. */
static int next_launch(render_state_t *st, uint32_t *tech, uint32_t *begin, uint32_t *count) {
  if (st->error) return 0;
  if (st->opts->cancel && *st->opts->cancel) return 0;
  if (st->deadline > 0 && now_seconds() >= st->deadline) return 0;
  /* With --ratio auto, spp N is 2N sample passes in all, split by the
   * rule (see ratio_update). */
  if (st->total_cap != UINT64_MAX && st->next[0] + st->next[1] >= st->total_cap) return 0;
  int pick = -1;
  for (int t = 0; t < 2; t++) {
    if (!st->use[t] || st->next[t] >= st->target) continue;
    if (pick < 0 || launch_key(st, t) < launch_key(st, pick)) pick = t;
  }
  if (pick < 0) return 0;
  uint64_t n = st->launch_spp;
  if (ratio_piloting(st) && !st->opts->chunk_spp && st->opts->spp) {
    uint64_t pilot = st->opts->spp / (RATIO_PILOT_DIVISOR * RATIO_MIN_CHUNKS);
    if (pilot < 1) pilot = 1;
    if (n > pilot) n = pilot;
  }
  if (st->target - st->next[pick] < n) n = st->target - st->next[pick];
  if (st->total_cap != UINT64_MAX && st->total_cap - st->next[0] - st->next[1] < n)
    n = st->total_cap - st->next[0] - st->next[1];
  /* Global sample indices are 32-bit in the kernels. */
  if (st->next[pick] + n > UINT32_MAX) return 0;
  *tech = (uint32_t)pick;
  *begin = (uint32_t)st->next[pick];
  *count = (uint32_t)n;
  st->next[pick] += n;
  return 1;
}

/*
 * --ratio auto, under the lock after a merge of `count` samples of
 * technique t whose luminance sums per pixel are in `film` (4 floats per
 * pixel). Each technique's per-sample variance V_t (summed over the
 * pixels) comes from the spread of its chunks: sum_k n_k (e_k - e)^2 /
 * (K - 1), with e_k a chunk's per-pixel mean. With c_t the device
 * seconds per sample, the image variance V_pt / N_pt + V_lt / N_lt at a
 * fixed total time is lowest when the techniques' times are in the
 * ratio sqrt(V_pt c_pt) : sqrt(V_lt c_lt) (Neyman allocation); that is
 * share_pt. The MIS weights stay at n_pt = n_lt = 1 throughout, so every
 * sample is an unbiased estimate of its technique's weighted part, and
 * the count-aware merge (sum / count per technique) of any counts adds
 * up to the image. With --ratio tiles (IBPT_RATIO_RULE_TILES) the same
 * spread is summed per 8x8 tile instead and ibpt_ratio_share_tiles
 * weighs every tile once (include/ibpt/ratio.h).
 */
static void ratio_update(render_state_t *st, int t, const float *film, uint32_t count,
                         double seconds) {
  size_t pixels = (size_t)st->width * st->height;
  st->chunks[t]++;
  st->chunk_seconds[t] += seconds;
  if (!st->lum_sq[t]) return;
  for (size_t i = 0; i < pixels; i++) {
    double y = 0.2126 * film[4 * i] + 0.7152 * film[4 * i + 1] + 0.0722 * film[4 * i + 2];
    st->lum_sq[t][i] += y * y / count;
  }
  if (st->chunks[0] < RATIO_MIN_CHUNKS || st->chunks[1] < RATIO_MIN_CHUNKS) return;
  double v[2], c[2];
  size_t tx = (st->width + IBPT_RATIO_TILE - 1) / IBPT_RATIO_TILE;
  size_t ntiles = tx * ((st->height + IBPT_RATIO_TILE - 1) / IBPT_RATIO_TILE);
  int tiles = st->opts->ratio_rule == IBPT_RATIO_RULE_TILES && st->tile_var[0];
  for (int k = 0; k < 2; k++) {
    const double *sum = k == IBPT_TECH_PT ? st->result->pt_sum : st->result->lt_sum;
    double n = (double)(k == IBPT_TECH_PT ? st->result->spp_pt : st->result->spp_lt);
    double dof = (double)(st->chunks[k] - 1);
    v[k] = 0;
    if (tiles) memset(st->tile_var[k], 0, ntiles * sizeof(double));
    for (size_t i = 0; i < pixels; i++) {
      double y = 0.2126 * sum[3 * i] + 0.7152 * sum[3 * i + 1] + 0.0722 * sum[3 * i + 2];
      double d = st->lum_sq[k][i] - y * y / n;
      v[k] += d;
      if (tiles) st->tile_var[k][(i / st->width / IBPT_RATIO_TILE) * tx + (i % st->width) / IBPT_RATIO_TILE] += d / dof;
    }
    v[k] = v[k] > 0 ? v[k] / dof : 0;
    c[k] = cost_per_sample(st, k);
  }
  if (v[0] + v[1] > 0) {
    double share = tiles ? ibpt_ratio_share_tiles(st->tile_var[0], st->tile_var[1], ntiles, c[0], c[1])
                         : ibpt_ratio_share_image(v[0], v[1], c[0], c[1]);
    st->share_pt = share < RATIO_SHARE_MIN ? RATIO_SHARE_MIN
                   : share > 1 - RATIO_SHARE_MIN ? 1 - RATIO_SHARE_MIN : share;
  }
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
    pp.pt_boost = st->pt_boost;
    pp.sample_begin = begin;
    pp.sample_count = count;
    pp.width = st->width;
    pp.height = st->height;
    pp.max_depth = st->max_depth;
    pp.rr_depth = st->rr_depth;
    uint64_t rays = 0;
    /* The chunk's device time (event profiling), the cost --ratio auto
     * weighs: host threads and the other devices do not inflate it. */
    double t0 = ibpt_device_busy_seconds(dt->dev);
    int err = ibpt_device_run_pass(dt->dev, tech, &pp, film, &rays, &diag);
    double took = ibpt_device_busy_seconds(dt->dev) - t0;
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
    if (st->opts->ratio_auto) ratio_update(st, (int)tech, film, count, took);
    st->busy[tech] += took;
    r->seconds = now_seconds() - st->start;
    if (st->opts->on_progress) {
      ibpt_render_progress_t p;
      p.seconds = r->seconds;
      p.spp_pt = r->spp_pt;
      p.spp_lt = r->spp_lt;
      p.spp_target = st->target == UINT64_MAX ? 0 : st->target;
      p.time_limit = st->opts->time_limit;
      p.use_pt = st->use[IBPT_TECH_PT];
      p.use_lt = st->use[IBPT_TECH_LT];
      p.total_target = st->total_cap == UINT64_MAX ? 0 : st->total_cap;
      p.busy_pt = st->busy[IBPT_TECH_PT];
      p.busy_lt = st->busy[IBPT_TECH_LT];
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
  st.total_cap = UINT64_MAX;
  st.use[IBPT_TECH_PT] = opts->technique != IBPT_TECHNIQUE_LT;
  st.use[IBPT_TECH_LT] = opts->technique != IBPT_TECHNIQUE_PT;
  int auto_ratio = opts->ratio_auto && st.use[0] && st.use[1];
  /* A sample-limited render of fewer than MIN_CHUNKS chunks is cut into
   * that many, so that every device gets a share, but into chunks of no
   * fewer than CHUNK_PATHS_MIN paths (--ratio auto keeps its cut: it
   * steers the split chunk by chunk); the same cut for any number of
   * devices, so that the image does not depend on it. */
  if (!opts->chunk_spp && opts->spp && st.launch_spp * (uint64_t)MIN_CHUNKS > opts->spp) {
    st.launch_spp = (opts->spp + MIN_CHUNKS - 1) / MIN_CHUNKS;
    uint32_t floor_spp = (uint32_t)((CHUNK_PATHS_MIN + pixels - 1) / pixels);
    if (!auto_ratio && st.launch_spp < floor_spp)
      st.launch_spp = floor_spp < opts->spp ? floor_spp : opts->spp;
  }
  st.result = result;
  result->width = st.width;
  result->height = st.height;
  result->pt_sum = calloc(pixels * 3, sizeof(double));
  result->lt_sum = calloc(pixels * 3, sizeof(double));
  st.share_pt = 0.5;
  size_t ntiles = ((st.width + IBPT_RATIO_TILE - 1) / IBPT_RATIO_TILE) *
                  ((st.height + IBPT_RATIO_TILE - 1) / IBPT_RATIO_TILE);
  int tiles = auto_ratio && opts->ratio_rule == IBPT_RATIO_RULE_TILES;
  for (int t = 0; t < 2 && auto_ratio; t++) st.lum_sq[t] = calloc(pixels, sizeof(double));
  for (int t = 0; t < 2 && tiles; t++) st.tile_var[t] = calloc(ntiles, sizeof(double));
  if (auto_ratio && opts->spp) {
    /* 2N passes in all; the share's clamp keeps either technique from
     * taking nearly all of them. */
    st.total_cap = 2 * (uint64_t)opts->spp;
    st.target = st.total_cap;
  }
  device_thread_t *dts = calloc((size_t)num_devs, sizeof(*dts));
  pthread_t *threads = calloc((size_t)num_devs, sizeof(*threads));
  if (!result->pt_sum || !result->lt_sum || !dts || !threads ||
      (auto_ratio && (!st.lum_sq[0] || !st.lum_sq[1])) || (tiles && (!st.tile_var[0] || !st.tile_var[1]))) {
    free(st.lum_sq[0]);
    free(st.lum_sq[1]);
    free(st.tile_var[0]);
    free(st.tile_var[1]);
    free(dts);
    free(threads);
    ibpt_render_result_free(result);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for the film");
  }
  /* The PT multiplier map, once for all devices (ibpt only: where LT is
   * absent it would only move PT samples around). */
  uint8_t *map = NULL;
  double map_seconds = now_seconds();
  int err = 0;
  if (st.use[0] && st.use[1] && opts->pt_boost > 1) {
    st.pt_boost = opts->pt_boost;
    map = malloc(pixels);
    if (!map)
      err = ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory for the PT map");
    else if (opts->pt_map)
      memcpy(map, opts->pt_map, pixels);
    else
      err = ibpt_pt_map_compute(blob, len, st.pt_boost, map, diag);
  }
  map_seconds = map ? now_seconds() - map_seconds : 0.0;
  for (int i = 0; i < num_devs && !err; i++) {
    err = ibpt_device_set_scene(devs[i], blob, len, diag);
    if (!err && map) err = ibpt_device_set_pt_map(devs[i], map, st.pt_boost, diag);
  }
  if (err) {
    free(map);
    free(st.lum_sq[0]);
    free(st.lum_sq[1]);
    free(st.tile_var[0]);
    free(st.tile_var[1]);
    free(dts);
    free(threads);
    ibpt_render_result_free(result);
    return err;
  }
  free(map);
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
  /* The map's host time counts as render time (equal-time figures). */
  result->seconds = now_seconds() - st.start + map_seconds;
  result->share_pt = st.share_pt;
  free(st.lum_sq[0]);
  free(st.lum_sq[1]);
  free(st.tile_var[0]);
  free(st.tile_var[1]);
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
