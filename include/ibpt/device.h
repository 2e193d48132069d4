/*
 * The worker library: OpenCL devices (enumeration, program build with an
 * on-disk binary cache, scene upload, pass launches) and the local
 * multi-device renderer behind `ibpt-render`.
 */
#ifndef IBPT_WORKER_H
#define IBPT_WORKER_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/base.h"
#include "ibpt_types.h"

typedef struct {
  char name[256];
  char vendor[256];
  char driver[128];   /* driver version */
  char platform[256]; /* platform name and version */
  int is_gpu;
  uint32_t compute_units;
  uint64_t global_mem;
  char splat[16]; /* how the LT pass adds splats: "cas", "float-atomic", "ptx-red" */
  int regen;      /* 1: the pass kernels regenerate paths ($IBPT_REGEN, else GPUs only) */
} ibpt_device_info_t;

/*
 * Lists every OpenCL device of every platform, in a stable order (platform
 * by platform). `*infos` receives a malloc'ed array the caller frees.
 * Returns 0 (possibly with *count == 0) or a negative code.
 */
int ibpt_device_list(ibpt_device_info_t **infos, int *count, ibpt_diag_t *diag);

typedef struct ibpt_device ibpt_device_t;

/*
 * Opens device `index` of ibpt_device_list(): a context, a queue, and the
 * ibpt program, built from the embedded source or loaded from the binary
 * cache (see ibpt_device_cache_dir). `*dev` is owned by the caller and
 * freed with ibpt_device_close(). Not thread-safe per device: use one
 * device from one thread at a time.
 */
int ibpt_device_open(int index, ibpt_device_t **dev, ibpt_diag_t *diag);

/* Releases everything a device holds; NULL-safe. */
void ibpt_device_close(ibpt_device_t *dev);

/* The description of an open device. */
const ibpt_device_info_t *ibpt_device_info(const ibpt_device_t *dev);

/* 1 when the last open built the program from source, 0 if from cache. */
int ibpt_device_built_from_source(const ibpt_device_t *dev);

/*
 * Uploads a compiled scene blob (which must have passed
 * ibpt_scene_validate) to the device and sizes the film buffers for its
 * camera. The device keeps its own copy; `blob` stays the caller's.
 */
int ibpt_device_set_scene(ibpt_device_t *dev, const void *blob, size_t len,
                          ibpt_diag_t *diag);

/*
 * The per-pixel PT multiplier map of an ibpt render with pt_boost K (the
 * pass parameter; README "Per-pixel PT samples"): m(p) =
 * ibpt_pt_map_multiplier(K, class of p) (ibpt_pt_map_classify): above 1
 * where the ray through pixel p's centre and the lens centre first meets
 * a specular (delta) surface, the pixels whose paths light tracing cannot
 * connect to the lens (it reaches them only by lens hits), most where it
 * shows a caustic, and 1 elsewhere; K = 1 gives all 1. A deterministic function of the blob (which must have
 * passed ibpt_scene_validate) and K, the same bits on every machine, so
 * workers rendering parts of one job recompute the same map. `map` holds
 * width * height bytes, row-major. Returns 0 or IBPT_EINVAL.
 */
/* The largest pt_boost: one PT sample is at most this many paths at a
 * pixel (a launch's longest work-item is this many times its shortest),
 * and the map holds one byte per pixel. */
#define IBPT_PT_BOOST_MAX 16u
/* ibpt's default K, the same for ibpt-render --pt-boost and a farm job's
 * pt_boost (one scene and seed give one image either way): where a pixel
 * sees a specular surface first light tracing has no strategy, and IBPT
 * would otherwise give it fewer PT paths per second than a pure PT render
 * (bench/results/convergence-boost-vm.md). 8 rather than 4: with
 * --ratio auto every region of cornell-glass and glasses, the LT-carried
 * caustic included, has a lower error at equal rays
 * (bench/results/convergence-glass-focus-vm.md), and the sqrt(V/c) rule
 * says 8-10 (cornell-glass) and 13-38 (glasses) for the specular class. */
#define IBPT_PT_BOOST_DEFAULT 8u
int ibpt_pt_map_compute(const void *blob, size_t len, uint32_t boost, uint8_t *map,
                        ibpt_diag_t *diag);

/* Pixel classes of the map (ibpt_pt_map_classify). */
#define IBPT_PT_CLASS_DIFFUSE 0  /* the centre ray meets a non-specular surface first, or nothing */
#define IBPT_PT_CLASS_SPECULAR 1 /* it meets a mirror or glass first */
/* ... and the first non-specular point behind the specular chain gets
 * light through a mirror or glass (a caustic seen through glass):
 * specular-diffuse-specular paths that only PT's implicit hits make. */
#define IBPT_PT_CLASS_CAUSTIC 2

/*
 * The class of every pixel (width * height bytes, row-major, into `cls`):
 * the ray through the pixel's centre and the lens centre is followed
 * through up to 8 specular vertices (refracting where glass refracts,
 * else reflecting) to its first non-specular point x; a pixel is of the
 * caustic class when one of 76 fixed, cosine-distributed directions from
 * x, followed the same way, meets a light after a specular vertex.
 * Deterministic like ibpt_pt_map_compute (a few hundred host rays per
 * specular-first pixel). Returns 0 or IBPT_EINVAL.
 */
int ibpt_pt_map_classify(const void *blob, size_t len, uint8_t *cls, ibpt_diag_t *diag);
/* ibpt_pt_map_classify on `threads` host threads (0: $IBPT_PT_MAP_THREADS
 * if set, else one per online CPU, the default of both functions above;
 * at most 16): every pixel is classified on its own, so the classes are
 * the same for any number. */
int ibpt_pt_map_classify_threads(const void *blob, size_t len, uint8_t *cls, int threads,
                                 ibpt_diag_t *diag);

/* The caustic class gets this many times K (capped at IBPT_PT_MAP_MAX):
 * the sqrt(V/c) rule (README "Per-pixel PT samples"), which minimises the
 * whole image's error, gives it 1.3-2.0x the specular class's multiplier
 * on cornell-glass and glasses; 4 is above that for the error of the
 * focus seen through glass, the region issue 11 judges (at K = 8, 64 in
 * place of 32 there no longer lowers it:
 * bench/results/convergence-glass-focus-vm.md). */
#define IBPT_PT_CAUSTIC_FACTOR 4u
/* The map rule ibpt_pt_map_compute follows (HELLO's pt_map,
 * IBPT_WIRE_PT_MAP_RULE): 2, the classes with the caustic one. Change it
 * with any change of the map. */
#define IBPT_PT_MAP_RULE 2u
/* The rule the kernels' MIS weights follow (HELLO's mis,
 * IBPT_WIRE_MIS_RULE): 2, the exact density ratio at mirror and glass
 * vertices with shading normals (mis_delta_ratio); 3, lights left to VI
 * without the path of one segment (mis_direct_le). Change it with any
 * change of the weights: a farm's ibpt job must not mix rules. */
#define IBPT_MIS_RULE 3u
/* The largest multiplier of any pixel: the map holds a byte per pixel,
 * and a launch's longest work-item is this many times its shortest (only
 * at caustic-class pixels, about 1% of cornell-glass's). */
#define IBPT_PT_MAP_MAX 64u

/* The order in which a PT pass with the map hands pixels to its
 * work-items: the `npix` pixel indices of `map` by falling multiplier,
 * in pixel order within one multiplier, into `order` (a permutation).
 * Consecutive work-items (a GPU warp) then queue the same number of
 * paths, and the longest work-groups start first
 * (bench/results/glasses-time-vm.md); each pixel keeps its own sums. */
void ibpt_pt_map_order(const uint8_t *map, size_t npix, uint32_t *order);

/* The multiplier m of a pixel of class `cls` under pt_boost K = `boost`:
 * 1 for K <= 1 or a diffuse-first pixel, K for the specular class, and
 * min(IBPT_PT_CAUSTIC_FACTOR K, IBPT_PT_MAP_MAX) for the caustic class
 * (README "Per-pixel PT samples"). */
uint32_t ibpt_pt_map_multiplier(uint32_t boost, int cls);

/*
 * Uploads the multiplier map (width * height bytes, each in 1..
 * ibpt_pt_map_multiplier(boost, IBPT_PT_CLASS_CAUSTIC)) of
 * the scene last set, for passes with pt_boost == boost (2..
 * IBPT_PT_BOOST_MAX); ibpt_device_run_pass refuses a pt_boost > 1 whose
 * map was not set since the last ibpt_device_set_scene.
 */
int ibpt_device_set_pt_map(ibpt_device_t *dev, const uint8_t *map, uint32_t boost,
                           ibpt_diag_t *diag);

/*
 * Runs samples sample_begin .. sample_begin + sample_count - 1 of pass
 * `technique` (IBPT_TECH_PT or IBPT_TECH_LT; per pixel for PT, light
 * passes of W*H paths for LT) and blocks until their sums are read back
 * into `out` (width * height * 4 floats: unnormalised R, G, B sums and a
 * count of samples dropped as non-finite). The device cuts the work into
 * launches of about ibpt_device_launch_items() work-items whatever the
 * film size, keeps the sums on the device for the whole call and reads
 * them back once; a sample's value depends only on its global index, so
 * `out` depends on the launch size only through float rounding, and is
 * the same bits for the same launch size. `*rays` receives the number of
 * rays traced. Returns IBPT_EINTR when the cancel hook (see
 * ibpt_device_set_cancel) said stop between two launches.
 */
int ibpt_device_run_pass(ibpt_device_t *dev, uint32_t technique,
                         const ibpt_pass_params_t *params, float *out,
                         uint64_t *rays, ibpt_diag_t *diag);

/*
 * Work-items per launch: by default the compute units times a per-kind
 * target (2048 on a GPU, 1024 on a CPU), or $IBPT_LAUNCH_ITEMS; `items`
 * 0 restores the default. At most 2^20 (the slot buffers' cap).
 */
void ibpt_device_set_launch_items(ibpt_device_t *dev, uint32_t items);
uint32_t ibpt_device_launch_items(const ibpt_device_t *dev);

/*
 * How ibpt_device_run_pass cuts `samples` samples of a `pixels` film:
 * `lanes` work-items per pixel (1 .. samples, about launch_items /
 * pixels) and `steps` samples per work-item and launch (at least 8
 * where the device regenerates paths: ibpt_device_info_t.regen).
 */
void ibpt_device_launch_shape(const ibpt_device_t *dev, uint32_t pixels, uint32_t samples,
                              uint32_t *lanes, uint32_t *steps);

/*
 * A hook ibpt_device_run_pass calls (from its own thread) before each
 * launch; a non-zero return stops the call with IBPT_EINTR. NULL clears.
 */
void ibpt_device_set_cancel(ibpt_device_t *dev, int (*fn)(void *), void *user);

/* Seconds the device spent running pass kernels since it was opened
 * (event profiling): the kernel-busy time of the render benchmark. */
double ibpt_device_busy_seconds(const ibpt_device_t *dev);

/* One pass kernel's run, on the device's profiling clock (ns). */
typedef struct {
  uint64_t start_ns, end_ns;
} ibpt_busy_span_t;

/*
 * From now on, every pass kernel that finishes on `dev` is appended to
 * spans[*count] (then ++*count) while *count < cap; later ones count
 * only toward ibpt_device_busy_seconds. The caller owns both arrays and
 * keeps them until it calls this again with spans NULL (which stops the
 * recording); it reads them only while no pass runs on the device. The
 * render benchmark's kernel-busy union over devices that share one
 * clock (PoCL's devices of one process) comes from these.
 */
void ibpt_device_record_spans(ibpt_device_t *dev, ibpt_busy_span_t *spans, size_t cap,
                              size_t *count);

/*
 * Test hook: traces `n` rays (6 floats each: origin, direction) against
 * the uploaded scene; writes hit distances (-1 for a miss) and primitive
 * references. With any_hit, only whether something lies before tmax[i].
 */
int ibpt_device_trace(ibpt_device_t *dev, const float *rays, const float *tmax,
                      uint32_t n, int any_hit, float *out_t, uint32_t *out_prim,
                      ibpt_diag_t *diag);

/*
 * Device memory of the passes: the private memory of one work-item (one
 * path) of the PT and LT kernels as the driver reports it, and the bytes
 * of the device buffers (scene, film, ray counts). Neither depends on
 * max_depth: a path's state is a fixed set of registers.
 */
int ibpt_device_memory(ibpt_device_t *dev, uint64_t *private_pt, uint64_t *private_lt,
                       uint64_t *buffers);

/* The folder where compiled programs are cached: $IBPT_CACHE_DIR, else
 * $XDG_CACHE_HOME/ibpt, else $HOME/.cache/ibpt. Written into `buf`. */
void ibpt_device_cache_dir(char *buf, size_t len);

typedef struct {
  double seconds;       /* elapsed so far */
  uint64_t spp_pt;      /* samples per pixel merged, PT */
  uint64_t spp_lt;      /* light passes merged, LT */
  uint64_t spp_target;  /* per technique, 0 when time-limited only */
  double time_limit;    /* 0 when sample-limited only */
  int use_pt, use_lt;   /* the passes it has */
  uint64_t total_target; /* both passes together (--ratio auto: 2N), in place of spp_target; 0: none */
  double busy_pt, busy_lt; /* device seconds spent on each pass's merged samples */
} ibpt_render_progress_t;

typedef struct {
  ibpt_technique_t technique;
  uint32_t spp;      /* samples per pixel of each technique used; 0: no cap */
  double time_limit; /* seconds; 0: no limit (then spp must be > 0) */
  uint32_t seed;
  uint32_t max_depth; /* 0: the scene's */
  uint32_t rr_depth_override; /* UINT32_MAX: the scene's */
  /* Called from the render threads (serialised) after each merge. */
  void (*on_progress)(void *user, const ibpt_render_progress_t *p);
  void *user;
  volatile int *cancel; /* optional: render stops when *cancel != 0 */
  uint32_t chunk_spp; /* samples per pixel a device takes at a time; 0: ~2^19 paths */
  /* ibpt only: 0 keeps the PT:LT counts at 1:1; 1 (--ratio auto) gives
   * each technique device time in proportion to sqrt(variance x cost)
   * as measured while the render runs (README, ibpt-render --ratio); spp, when
   * given, still caps each technique. */
  int ratio_auto;
  /* With ratio_auto, the rule of the split (include/ibpt/ratio.h):
   * IBPT_RATIO_RULE_IMAGE (0, --ratio auto) or IBPT_RATIO_RULE_TILES
   * (--ratio tiles). */
  int ratio_rule;
  /* ibpt only: the per-pixel PT multiplier map's K (ibpt_pt_map_compute;
   * 0 or 1: none): a PT sample is K paths where the pixel sees a
   * specular surface first, weighted accordingly in both passes. */
  uint32_t pt_boost;
  /* With pt_boost > 1: NULL computes the map (ibpt_pt_map_compute); else
   * this one is used, width * height bytes in 1..
   * ibpt_pt_map_multiplier(pt_boost, IBPT_PT_CLASS_CAUSTIC), the
   * caller's (bench/convergence.c compares map rules with it). */
  const uint8_t *pt_map;
} ibpt_render_opts_t;

typedef struct {
  uint32_t width, height;
  double *pt_sum; /* width*height*3, unnormalised sums of the PT pass */
  double *lt_sum; /* width*height*3, unnormalised sums of the LT pass */
  uint64_t spp_pt, spp_lt;
  uint64_t dropped; /* non-finite samples dropped */
  uint64_t rays;    /* rays traced, closest-hit and shadow */
  double seconds;
  double share_pt;  /* share of device time given to PT at the end (0.5 at 1:1) */
} ibpt_render_result_t;

/*
 * Renders a compiled scene on the given open devices at once, each taking
 * launches of consecutive global sample indices from a shared schedule.
 * Fills `result` (free its arrays with ibpt_render_result_free).
 */
int ibpt_render_local(ibpt_device_t **devs, int num_devs, const void *blob,
                      size_t len, const ibpt_render_opts_t *opts,
                      ibpt_render_result_t *result, ibpt_diag_t *diag);

void ibpt_render_result_free(ibpt_render_result_t *r);

/*
 * The radiance image: pt_sum / spp_pt + lt_sum / spp_lt, as floats, and
 * each pass's normalised part (pt_rgb, lt_rgb may be NULL). Arrays are
 * width*height*3, caller-allocated.
 */
void ibpt_render_result_image(const ibpt_render_result_t *r, float *rgb,
                              float *pt_rgb, float *lt_rgb);

#endif
