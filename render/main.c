/*
 * ibpt-render: renders a scene on this machine's OpenCL devices and
 * writes an EXR (and optionally a PNG preview).
 */
#include <errno.h>
#include <limits.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "ibpt/image.h"
#include "ibpt/opts.h"
#include "ibpt/progress.h"
#include "ibpt/ratio.h"
#include "ibpt/scene.h"
#include "ibpt/device.h"

#define MAX_DEVICES 64 /* more OpenCL devices than any one machine has */
#define DEFAULT_SPP 16
/* Frames of one --frames run: a day of film at 24 fps; each is rendered
 * and written in turn, so this only bounds a typo's cost. */
#define RENDER_MAX_FRAMES 100000
/* PT paths per sample where a pixel sees a specular surface first (ibpt);
 * a farm job's default is the same (IBPT_PT_BOOST_DEFAULT). */
#define DEFAULT_PT_BOOST IBPT_PT_BOOST_DEFAULT

static volatile int g_cancel;

static void on_signal(int sig) {
  (void)sig;
  g_cancel = 1;
}

enum {
  O_OUT, O_PNG, O_TECHNIQUE, O_SPP, O_TIME, O_RATIO, O_PT_BOOST, O_SEED, O_DEVICES, O_WIDTH, O_HEIGHT, O_MAX_DEPTH,
  O_FRAMES, O_FPS, O_EXPOSURE, O_QUIET, O_LIST_DEVICES, O_COUNT
};

#define STR_(x) #x
#define STR(x) STR_(x)
_Static_assert(IBPT_PT_BOOST_MAX == 16u && DEFAULT_PT_BOOST == 8u, "--pt-boost's help text");
/* ibpt-render's options; --help is written from this table. */
static const ibpt_opt_t render_opts[O_COUNT] = {
    [O_OUT] = {"--out", "-o", "IMAGE", ".exr writes the OpenEXR (radiance and each pass), .png an\n"
                                       "8-bit sRGB image; any other extension, or a folder that does\n"
                                       "not take the file, is an error before rendering"},
    [O_PNG] = {"--png", NULL, "PREVIEW.png", "also write an sRGB preview"},
    [O_TECHNIQUE] = {"--technique", NULL, "pt|lt|ibpt", "light transport technique (default ibpt)"},
    [O_SPP] = {"--spp", NULL, "N", "samples per pixel of each technique (default " STR(DEFAULT_SPP) "\n"
                                   "when no --time is given)"},
    [O_TIME] = {"--time", NULL, "SECONDS", "stop after this long (with --spp: whichever first)"},
    [O_RATIO] = {"--ratio", NULL, "auto|tiles|1:1", "ibpt: PT:LT split, auto (default) from measured cost\n"
                                             "and variance (--spp N is then 2N passes in all);\n"
                                             "tiles: the same, every 8x8 tile's error weighed once"},
    [O_PT_BOOST] = {"--pt-boost", NULL, "K", "ibpt: K PT paths per sample at pixels that see a\n"
                                             "specular surface first (1..16, default 8; 1: off)"},
    [O_SEED] = {"--seed", NULL, "S", "job seed (default 1)"},
    [O_DEVICES] = {"--devices", NULL, "all|LIST", "devices to use, e.g. 0,2 (default all)"},
    [O_WIDTH] = {"--width", NULL, "W", "override the film width (with --height)"},
    [O_HEIGHT] = {"--height", NULL, "H", "override the film height"},
    [O_MAX_DEPTH] = {"--max-depth", NULL, "N", "override the scene's max_depth"},
    [O_FRAMES] = {"--frames", NULL, "A..B", "render frames A to B of an animation, each its own\n"
                                           "image: --out (and --png) name a run of '#' that\n"
                                           "becomes the frame number, e.g. out.####.exr"},
    [O_FPS] = {"--fps", NULL, "F", "frames per second of glTF animations (default 24)"},
    [O_EXPOSURE] = {"--exposure", NULL, "EV", "preview exposure in stops (default 0)"},
    [O_QUIET] = {"--quiet", NULL, NULL, "no progress output"},
    [O_LIST_DEVICES] = {"--list-devices", NULL, NULL, "list the OpenCL devices and exit"},
};

static void usage(FILE *f) {
  ibpt_opts_help(f,
                 "ibpt-render SCENE.json|MODEL.glb|MODEL.gltf --out IMAGE.exr|IMAGE.png [options]\n"
                 "       ibpt-render --list-devices",
                 render_opts, O_COUNT, NULL);
}

/* Parses a whole decimal string in [lo, hi] into `*out`: 0 or IBPT_EINVAL
 * (`*out` untouched). */
static int parse_u32(const char *s, uint32_t lo, uint32_t hi, uint32_t *out) {
  char *end;
  errno = 0;
  unsigned long long v = strtoull(s, &end, 10);
  if (errno || end == s || *end || s[0] == '-' || v < lo || v > hi) return IBPT_EINVAL;
  *out = (uint32_t)v;
  return 0;
}

static int list_devices(void) {
  ibpt_device_info_t *infos;
  int n;
  ibpt_diag_t diag = {{0}};
  int err = ibpt_device_list(&infos, &n, &diag);
  if (err) {
    fprintf(stderr, "ibpt-render: %s\n", diag.msg[0] ? diag.msg : ibpt_strerror(err));
    return 1;
  }
  if (n == 0) printf("no OpenCL devices (is an ICD such as pocl-opencl-icd installed?)\n");
  for (int i = 0; i < n; i++)
    printf("%d: %s | %s | %s | %u compute units | %.1f GiB | driver %s | %s | LT splat %s | path regeneration %s\n", i,
           infos[i].name, infos[i].vendor, infos[i].is_gpu ? "GPU" : "CPU/other",
           infos[i].compute_units, (double)infos[i].global_mem / (1024.0 * 1024.0 * 1024.0),
           infos[i].driver, infos[i].platform, infos[i].splat, infos[i].regen ? "on" : "off");
  free(infos);
  return 0;
}

typedef struct {
  int tty;
  int quiet;
  double last_print;
  ibpt_rate_t rate; /* device seconds merged per second (ibpt/progress.h) */
} progress_t;

/* The bar and the ETA by the one definition of progress (ibpt/progress.h):
 * both passes weighted by their measured cost, 100% only when both are
 * finished. */
static void on_progress(void *user, const ibpt_render_progress_t *p) {
  progress_t *pr = user;
  if (pr->quiet) return;
  ibpt_progress_t in;
  memset(&in, 0, sizeof(in));
  in.use[0] = p->use_pt;
  in.use[1] = p->use_lt;
  in.done[0] = p->spp_pt;
  in.done[1] = p->spp_lt;
  in.target[0] = in.target[1] = p->spp_target;
  in.target_total = p->total_target;
  in.cost[0] = p->spp_pt ? p->busy_pt / (double)p->spp_pt : 0;
  in.cost[1] = p->spp_lt ? p->busy_lt / (double)p->spp_lt : 0;
  in.elapsed = p->seconds;
  in.time_limit = p->time_limit;
  ibpt_rate_observe(&pr->rate, p->seconds, p->busy_pt + p->busy_lt);
  ibpt_progress_eval_t e;
  ibpt_progress_eval(&in, &e);
  double eta = ibpt_eta_seconds(&pr->rate, &e, p->seconds);
  int pc = ibpt_progress_percent(e.fraction);
  char etas[32];
  if (eta >= 0)
    snprintf(etas, sizeof(etas), "%.1fs", eta);
  else
    snprintf(etas, sizeof(etas), "-");
  if (pr->tty) {
    char bar[41];
    int fill = (int)(e.fraction * 40);
    for (int i = 0; i < 40; i++) bar[i] = i < fill ? '#' : '-';
    bar[40] = '\0';
    fprintf(stderr, "\r[%s] %3d%%  pt %llu  lt %llu spp  %.1fs  eta %s ", bar, pc, (unsigned long long)p->spp_pt,
            (unsigned long long)p->spp_lt, p->seconds, etas);
    fflush(stderr);
  } else if (p->seconds - pr->last_print >= 2.0 || e.fraction >= 1) {
    pr->last_print = p->seconds;
    fprintf(stderr, "progress %d%% pt %llu lt %llu spp %.1fs eta %s\n", pc, (unsigned long long)p->spp_pt,
            (unsigned long long)p->spp_lt, p->seconds, etas);
  }
}

int main(int argc, char **argv) {
  const char *scene_path = NULL, *out_path = NULL, *png_path = NULL, *devices = "all";
  const char *tech_name = "ibpt";
  const char *ratio_name = "auto";
  uint32_t spp = 0, seed = 1, width = 0, height = 0, max_depth = 0, pt_boost = DEFAULT_PT_BOOST;
  double time_limit = 0, exposure = 0;
  int quiet = 0, animated = 0;
  int32_t frame_first = 0, frame_last = 0;
  double fps = IBPT_FPS_DEFAULT;
  ibpt_opts_t o;
  int prc = ibpt_opts_main("ibpt-render", render_opts, O_COUNT, 2, argc, argv, usage, &o);
  if (prc >= 0) return prc;
  if (o.value[O_LIST_DEVICES]) return list_devices();
  if (o.num_positional > 1) {
    fprintf(stderr, "ibpt-render: more than one scene given (%s)\n", o.positional[1]);
    return 2;
  }
  if (o.num_positional) scene_path = o.positional[0];
  quiet = o.value[O_QUIET] != NULL;
  for (int k = 0; k < O_COUNT; k++) {
    const char *v = o.value[k];
    if (!v || k == O_QUIET || k == O_LIST_DEVICES) continue;
    int bad = 0;
    switch (k) {
    case O_OUT: out_path = v; break;
    case O_PNG: png_path = v; break;
    case O_TECHNIQUE: tech_name = v; break;
    case O_RATIO: ratio_name = v; break;
    case O_DEVICES: devices = v; break;
    case O_FRAMES:
      bad = ibpt_frames_parse(v, &frame_first, &frame_last) != 0 ||
            (int64_t)frame_last - frame_first >= RENDER_MAX_FRAMES;
      animated = 1;
      break;
    case O_FPS: {
      char *end;
      fps = strtod(v, &end);
      bad = end == v || *end || !(fps > 0 && fps <= IBPT_FPS_MAX);
      break;
    }
    case O_SPP: bad = parse_u32(v, 1, 1u << 30, &spp); break;
    case O_PT_BOOST: bad = parse_u32(v, 1, IBPT_PT_BOOST_MAX, &pt_boost); break;
    case O_SEED: bad = parse_u32(v, 0, UINT32_MAX, &seed); break;
    case O_WIDTH: bad = parse_u32(v, 1, IBPT_FILM_MAX, &width); break;
    case O_HEIGHT: bad = parse_u32(v, 1, IBPT_FILM_MAX, &height); break;
    case O_MAX_DEPTH: bad = parse_u32(v, 1, IBPT_MAX_DEPTH_LIMIT, &max_depth); break;
    default: { /* --time, --exposure */
      char *end;
      double d = strtod(v, &end);
      bad = end == v || *end || d != d;
      if (k == O_TIME) {
        bad = bad || !(d > 0 && d < 1e7);
        time_limit = d;
      } else {
        bad = bad || !(d > -64 && d < 64);
        exposure = d;
      }
    }
    }
    if (bad) {
      fprintf(stderr, "ibpt-render: bad value for %s: %s\n", render_opts[k].name, v);
      return 2;
    }
  }
  if (!scene_path || !out_path) {
    if (scene_path) fprintf(stderr, "ibpt-render: --out IMAGE.exr|IMAGE.png is missing\n");
    usage(stderr);
    return 2;
  }
  /* The output's format is its extension; its folder must take a file,
   * all before any rendering. */
  ibpt_diag_t odiag = {{0}};
  int out_png = ibpt_output_format(out_path, "--out", &odiag);
  if (out_png < 0 || (png_path && ibpt_output_format(png_path, "--png", &odiag) != 1)) {
    if (out_png >= 0) snprintf(odiag.msg, sizeof(odiag.msg), "--png: the preview must end in .png, not \"%.200s\"", png_path);
    fprintf(stderr, "ibpt-render: %s\n", odiag.msg);
    return 2;
  }
  if (ibpt_output_check(out_path, "--out", &odiag) < 0 || (png_path && ibpt_output_check(png_path, "--png", &odiag) < 0)) {
    fprintf(stderr, "ibpt-render: %s\n", odiag.msg);
    return 1;
  }
  ibpt_technique_t tech;
  if (ibpt_technique_parse(tech_name, &tech) != 0) {
    fprintf(stderr, "ibpt-render: --technique must be pt, lt or ibpt, not %s\n", tech_name);
    return 2;
  }
  if (strcmp(ratio_name, "auto") != 0 && strcmp(ratio_name, "tiles") != 0 && strcmp(ratio_name, "1:1") != 0) {
    fprintf(stderr, "ibpt-render: --ratio must be auto, tiles or 1:1, not %s\n", ratio_name);
    return 2;
  }
  /* As --help and `ibpt submit` say: the film is overridden whole (one
   * of the two kept the other from the scene, a stretched image), and an
   * exposure is a PNG's (an EXR is radiance). */
  if ((width == 0) != (height == 0)) {
    fprintf(stderr, "ibpt-render: --width and --height go together\n");
    return 2;
  }
  if (exposure != 0 && !out_png && !png_path) {
    fprintf(stderr, "ibpt-render: --exposure applies to PNG output only (--png, or --out IMAGE.png)\n");
    return 2;
  }
  if (spp == 0 && time_limit == 0) spp = DEFAULT_SPP;
  char probe[4096];
  if (animated && (ibpt_frame_path(out_path, frame_first, probe, sizeof(probe)) != 0 ||
                   (png_path && ibpt_frame_path(png_path, frame_first, probe, sizeof(probe)) != 0))) {
    fprintf(stderr, "ibpt-render: --frames: --out%s must hold one run of '#' for the frame number, "
            "e.g. out.####.exr\n", png_path ? " and --png" : "");
    return 2;
  }

  ibpt_diag_t diag = {{0}};
  ibpt_buf_t blob = {NULL, 0};
  char scene_name[IBPT_SCENE_MAX_NAME];
  int err;

  /* Open the devices asked for. */
  ibpt_device_info_t *infos;
  int ndev;
  err = ibpt_device_list(&infos, &ndev, &diag);
  if (err || ndev == 0) {
    fprintf(stderr, "ibpt-render: no OpenCL device found%s%s\n", err ? ": " : "",
            err ? diag.msg : " (install an ICD, e.g. pocl-opencl-icd)");
    free(blob.base);
    return 1;
  }
  free(infos);
  int want[MAX_DEVICES], nwant = 0;
  if (!strcmp(devices, "all")) {
    for (int i = 0; i < ndev && i < MAX_DEVICES; i++) want[nwant++] = i;
  } else {
    char buf[256];
    snprintf(buf, sizeof(buf), "%s", devices);
    for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ",")) {
      uint32_t idx;
      if (parse_u32(tok, 0, (uint32_t)ndev - 1, &idx) != 0 || nwant == MAX_DEVICES) {
        fprintf(stderr, "ibpt-render: --devices: no device %s (this machine has 0..%d)\n", tok,
                ndev - 1);
        free(blob.base);
        return 2;
      }
      for (int j = 0; j < nwant; j++)
        if (want[j] == (int)idx) {
          fprintf(stderr, "ibpt-render: --devices: device %u given twice\n", idx);
          free(blob.base);
          return 2;
        }
      want[nwant++] = (int)idx;
    }
  }
  ibpt_device_t *devs[MAX_DEVICES];
  int nopen = 0;
  for (int i = 0; i < nwant; i++) {
    err = ibpt_device_open(want[i], &devs[nopen], &diag);
    if (err) {
      fprintf(stderr, "ibpt-render: device %d: %s\n", want[i], diag.msg);
      for (int j = 0; j < nopen; j++) ibpt_device_close(devs[j]);
      free(blob.base);
      return 1;
    }
    if (!quiet)
      fprintf(stderr, "device %d: %s (%s)\n", want[i], ibpt_device_info(devs[nopen])->name,
              ibpt_device_built_from_source(devs[nopen]) ? "kernels built" : "kernels cached");
    nopen++;
  }

  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  int rc = 0;
  for (int64_t fr = frame_first; fr <= frame_last && !rc && !g_cancel; fr++) {
  ibpt_scene_frame_t frame = {(int32_t)fr, fps};
  char out_frame[4096], png_frame[4096];
  if (animated) {
    ibpt_frame_path(out_path, frame.frame, out_frame, sizeof(out_frame));
    if (png_path) ibpt_frame_path(png_path, frame.frame, png_frame, sizeof(png_frame));
    if (!quiet) fprintf(stderr, "frame %ld -> %s\n", (long)fr, out_frame);
  } else {
    snprintf(out_frame, sizeof(out_frame), "%s", out_path);
    if (png_path) snprintf(png_frame, sizeof(png_frame), "%s", png_path);
  }
  err = ibpt_scene_compile_frame(scene_path, animated ? &frame : NULL, width, height, &blob, scene_name,
                                 sizeof(scene_name), &diag);
  if (err) {
    fprintf(stderr, "ibpt-render: %s: %s\n", scene_path, diag.msg);
    rc = 1;
    break;
  }
  if (((const ibpt_scene_header_t *)blob.base)->num_lights == 0)
    fprintf(stderr, "ibpt-render: warning: %s: %s\n", scene_path, IBPT_SCENE_NO_LIGHT_WARNING);
  progress_t pr = {isatty(2), quiet, -1e9, {0}};
  ibpt_render_opts_t opts = {0};
  opts.technique = tech;
  opts.spp = spp;
  opts.ratio_auto = tech == IBPT_TECHNIQUE_IBPT && strcmp(ratio_name, "1:1") != 0;
  opts.ratio_rule = !strcmp(ratio_name, "tiles") ? IBPT_RATIO_RULE_TILES : IBPT_RATIO_RULE_IMAGE;
  opts.time_limit = time_limit;
  opts.pt_boost = tech == IBPT_TECHNIQUE_IBPT ? pt_boost : 1;
  opts.seed = seed;
  opts.max_depth = max_depth;
  opts.rr_depth_override = UINT32_MAX;
  opts.on_progress = on_progress;
  opts.user = &pr;
  opts.cancel = &g_cancel;
  ibpt_render_result_t res;
  err = ibpt_render_local(devs, nopen, blob.base, blob.len, &opts, &res, &diag);
  ibpt_exr_camera_t camera;
  ibpt_scene_blob_exr_camera(blob.base, &camera);
  uint32_t depth_used = max_depth ? max_depth : ((const ibpt_scene_header_t *)blob.base)->max_depth;
  free(blob.base);
  blob.base = NULL;
  if (pr.tty && !quiet) fputc('\n', stderr);
  if (err && err != IBPT_EINTR) {
    fprintf(stderr, "ibpt-render: %s\n", diag.msg[0] ? diag.msg : ibpt_strerror(err));
    rc = 1;
    break;
  }
  if (err == IBPT_EINTR) fprintf(stderr, "ibpt-render: interrupted, writing what was rendered\n");

  size_t n = (size_t)res.width * res.height * 3;
  float *rgb = malloc(n * sizeof(float)), *pt = malloc(n * sizeof(float)),
        *lt = malloc(n * sizeof(float));
  if (!rgb || !pt || !lt) {
    fprintf(stderr, "ibpt-render: out of memory\n");
    free(rgb);
    free(pt);
    free(lt);
    ibpt_render_result_free(&res);
    rc = 1;
    break;
  }
  ibpt_render_result_image(&res, rgb, pt, lt);
  ibpt_render_exr_t exr = {
      .width = (int)res.width,
      .height = (int)res.height,
      .rgb = rgb,
      .pt = tech != IBPT_TECHNIQUE_LT ? pt : NULL,
      .lt = tech != IBPT_TECHNIQUE_PT ? lt : NULL,
      .spp_pt = res.spp_pt,
      .spp_lt = res.spp_lt,
      .technique = tech_name,
      .seed = seed,
      .pt_boost = opts.pt_boost,
      .max_depth = depth_used,
      .scene = scene_name,
      .render_seconds = res.seconds,
      .camera = &camera,
      .has_frame = animated,
      .frame = (int32_t)fr,
  };
  if (out_png)
    err = ibpt_png_write(out_frame, (int)res.width, (int)res.height, rgb, (float)exposure, &diag);
  else
    err = ibpt_render_exr_write(out_frame, &exr, &diag);
  if (err) {
    fprintf(stderr, "ibpt-render: %s\n", diag.msg);
    rc = 1;
  }
  if (!rc && png_path) {
    err = ibpt_png_write(png_frame, (int)res.width, (int)res.height, rgb, (float)exposure, &diag);
    if (err) {
      fprintf(stderr, "ibpt-render: %s\n", diag.msg);
      rc = 1;
    }
  }
  double paths = (double)(res.spp_pt + res.spp_lt) * res.width * res.height;
  if (rc == 0)
    printf("%s: %llu PT + %llu LT samples per pixel in %.2f s: %.4g samples/s, %.4g rays/s\n",
           out_frame, (unsigned long long)res.spp_pt, (unsigned long long)res.spp_lt, res.seconds,
           res.seconds > 0 ? paths / res.seconds : 0.0,
           res.seconds > 0 ? (double)res.rays / res.seconds : 0.0);
  if (rc == 0 && opts.ratio_auto)
    printf("ratio %s: PT got %.0f%% of the device time at the end\n", ratio_name, 100.0 * res.share_pt);
  if (res.dropped) fprintf(stderr, "warning: %llu non-finite samples dropped\n",
                           (unsigned long long)res.dropped);
  free(rgb);
  free(pt);
  free(lt);
  ibpt_render_result_free(&res);
  }
  for (int j = 0; j < nopen; j++) ibpt_device_close(devs[j]);
  return rc;
}
