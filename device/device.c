/*
 * OpenCL devices: enumeration, program build (from the embedded source, or
 * from a binary cached per device, driver, source hash and options), scene
 * upload and pass launches.
 */
#define CL_TARGET_OPENCL_VERSION 120
#include <CL/cl.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ibpt/scene.h"
#include "ibpt/device.h"

extern const char ibpt_kernel_source[];

/* What the ICD loader returns when no platform is installed
 * (CL_PLATFORM_NOT_FOUND_KHR from cl_khr_icd). */
#define CL_PLATFORM_NOT_FOUND_KHR_VALUE (-1001)

/* Options every build gets: OpenCL C 1.2, IEEE-conformant float (no fast
 * math: the kernels test for non-finite values). */
#define IBPT_CL_BUILD_OPTIONS "-cl-std=CL1.2"
/* A build log longer than this is cut when reported. */
#define IBPT_CL_LOG_MAX 8192
/* A cached binary larger than this is not trusted (a real one is a few MiB). */
#define IBPT_CL_BINARY_MAX (256u << 20)

struct ibpt_device {
  ibpt_device_info_t info;
  cl_device_id id;
  cl_context ctx;
  cl_command_queue queue;
  cl_program program;
  cl_kernel k_pt, k_lt, k_trace;
  cl_mem scene;
  cl_mem film;
  cl_mem stats; /* one ray count per work-item */
  uint32_t *stats_host;
  size_t film_pixels;
  uint32_t width, height;
  int from_source;
};

static int cl_fail(ibpt_diag_t *diag, cl_int err, const char *what) {
  return ibpt_diag_set(diag, IBPT_ECL, "OpenCL: %s failed (error %d)", what, (int)err);
}

/* Collects all devices of all platforms, in platform order. */
static int enumerate(cl_device_id **ids_out, int *count, ibpt_diag_t *diag) {
  cl_uint np = 0;
  *ids_out = NULL;
  *count = 0;
  cl_int err = clGetPlatformIDs(0, NULL, &np);
  if (err == CL_PLATFORM_NOT_FOUND_KHR_VALUE || np == 0) return 0;
  if (err != CL_SUCCESS) return cl_fail(diag, err, "clGetPlatformIDs");
  cl_platform_id *plats = calloc(np, sizeof(*plats));
  if (!plats) return IBPT_ENOMEM;
  clGetPlatformIDs(np, plats, NULL);
  cl_device_id *ids = NULL;
  int n = 0;
  for (cl_uint p = 0; p < np; p++) {
    cl_uint nd = 0;
    if (clGetDeviceIDs(plats[p], CL_DEVICE_TYPE_ALL, 0, NULL, &nd) != CL_SUCCESS || nd == 0)
      continue;
    cl_device_id *grown = realloc(ids, sizeof(*ids) * (n + nd));
    if (!grown) {
      free(ids);
      free(plats);
      return IBPT_ENOMEM;
    }
    ids = grown;
    clGetDeviceIDs(plats[p], CL_DEVICE_TYPE_ALL, nd, ids + n, NULL);
    n += (int)nd;
  }
  free(plats);
  *ids_out = ids;
  *count = n;
  return 0;
}

static void describe(cl_device_id id, ibpt_device_info_t *info) {
  memset(info, 0, sizeof(*info));
  clGetDeviceInfo(id, CL_DEVICE_NAME, sizeof(info->name) - 1, info->name, NULL);
  clGetDeviceInfo(id, CL_DEVICE_VENDOR, sizeof(info->vendor) - 1, info->vendor, NULL);
  clGetDeviceInfo(id, CL_DRIVER_VERSION, sizeof(info->driver) - 1, info->driver, NULL);
  cl_platform_id plat;
  if (clGetDeviceInfo(id, CL_DEVICE_PLATFORM, sizeof(plat), &plat, NULL) == CL_SUCCESS) {
    char name[128] = {0}, ver[120] = {0};
    clGetPlatformInfo(plat, CL_PLATFORM_NAME, sizeof(name) - 1, name, NULL);
    clGetPlatformInfo(plat, CL_PLATFORM_VERSION, sizeof(ver) - 1, ver, NULL);
    snprintf(info->platform, sizeof(info->platform), "%s (%s)", name, ver);
  }
  cl_device_type type = 0;
  clGetDeviceInfo(id, CL_DEVICE_TYPE, sizeof(type), &type, NULL);
  info->is_gpu = (type & CL_DEVICE_TYPE_GPU) != 0;
  cl_uint cu = 0;
  clGetDeviceInfo(id, CL_DEVICE_MAX_COMPUTE_UNITS, sizeof(cu), &cu, NULL);
  info->compute_units = cu;
  cl_ulong mem = 0;
  clGetDeviceInfo(id, CL_DEVICE_GLOBAL_MEM_SIZE, sizeof(mem), &mem, NULL);
  info->global_mem = mem;
}

int ibpt_device_list(ibpt_device_info_t **infos, int *count, ibpt_diag_t *diag) {
  cl_device_id *ids;
  int n;
  *infos = NULL;
  *count = 0;
  int err = enumerate(&ids, &n, diag);
  if (err) return err;
  if (n == 0) return 0;
  ibpt_device_info_t *out = calloc((size_t)n, sizeof(*out));
  if (!out) {
    free(ids);
    return IBPT_ENOMEM;
  }
  for (int i = 0; i < n; i++) describe(ids[i], &out[i]);
  free(ids);
  *infos = out;
  *count = n;
  return 0;
}

void ibpt_device_cache_dir(char *buf, size_t len) {
  const char *d = getenv("IBPT_CACHE_DIR");
  if (d && *d) {
    snprintf(buf, len, "%s", d);
    return;
  }
  d = getenv("XDG_CACHE_HOME");
  if (d && *d) {
    snprintf(buf, len, "%s/ibpt", d);
    return;
  }
  d = getenv("HOME");
  snprintf(buf, len, "%s/.cache/ibpt", d && *d ? d : "/tmp");
}

static void mkdir_p(const char *path) {
  char tmp[1400];
  snprintf(tmp, sizeof(tmp), "%s", path);
  for (char *p = tmp + 1; *p; p++) {
    if (*p == '/') {
      *p = '\0';
      mkdir(tmp, 0755);
      *p = '/';
    }
  }
  mkdir(tmp, 0755);
}

/* Build options: the fixed ones plus $IBPT_KERNEL_DEFINES (a tuning and
 * benchmarking knob, e.g. -DIBPT_SPLAT_XCHG), which must hold only -D
 * options. */
static void build_options(char *buf, size_t len) {
  const char *extra = getenv("IBPT_KERNEL_DEFINES");
  int ok = extra != NULL;
  for (const char *c = extra; ok && *c; c++)
    ok = (*c >= 'A' && *c <= 'Z') || (*c >= 'a' && *c <= 'z') || (*c >= '0' && *c <= '9') ||
         *c == '_' || *c == '-' || *c == ' ' || *c == '=';
  snprintf(buf, len, "%s%s%s", IBPT_CL_BUILD_OPTIONS, ok ? " " : "", ok ? extra : "");
}

static void cache_path(const ibpt_device_info_t *info, char *buf, size_t len) {
  char dir[900];
  ibpt_device_cache_dir(dir, sizeof(dir));
  uint64_t h = ibpt_hash64(ibpt_kernel_source, strlen(ibpt_kernel_source), 0);
  h = ibpt_hash64(info->name, strlen(info->name), h);
  h = ibpt_hash64(info->vendor, strlen(info->vendor), h);
  h = ibpt_hash64(info->driver, strlen(info->driver), h);
  h = ibpt_hash64(info->platform, strlen(info->platform), h);
  char opts[512];
  build_options(opts, sizeof(opts));
  h = ibpt_hash64(opts, strlen(opts), h);
  snprintf(buf, len, "%s/program-%016llx.bin", dir, (unsigned long long)h);
}

/* Tries the cached binary; returns a built program or NULL. */
static cl_program load_cached(ibpt_device_t *d, const char *path) {
  FILE *f = fopen(path, "rb");
  if (!f) return NULL;
  struct stat st;
  if (fstat(fileno(f), &st) != 0 || st.st_size <= 0 || (uint64_t)st.st_size > IBPT_CL_BINARY_MAX) {
    fclose(f);
    return NULL;
  }
  size_t size = (size_t)st.st_size;
  unsigned char *bin = malloc(size);
  if (!bin || fread(bin, 1, size, f) != size) {
    free(bin);
    fclose(f);
    return NULL;
  }
  fclose(f);
  cl_int status = CL_SUCCESS, err;
  const unsigned char *bins[1] = {bin};
  cl_program prog = clCreateProgramWithBinary(d->ctx, 1, &d->id, &size, bins, &status, &err);
  free(bin);
  if (err != CL_SUCCESS || status != CL_SUCCESS) {
    if (prog) clReleaseProgram(prog);
    return NULL;
  }
  char opts[512];
  build_options(opts, sizeof(opts));
  if (clBuildProgram(prog, 1, &d->id, opts, NULL, NULL) != CL_SUCCESS) {
    clReleaseProgram(prog);
    return NULL;
  }
  return prog;
}

/* Writes the program's binary to the cache, atomically; best effort. */
static void store_cached(cl_program prog, const char *path) {
  size_t size = 0;
  if (clGetProgramInfo(prog, CL_PROGRAM_BINARY_SIZES, sizeof(size), &size, NULL) != CL_SUCCESS ||
      size == 0 || size > IBPT_CL_BINARY_MAX)
    return;
  unsigned char *bin = malloc(size);
  if (!bin) return;
  unsigned char *bins[1] = {bin};
  if (clGetProgramInfo(prog, CL_PROGRAM_BINARIES, sizeof(bins), bins, NULL) == CL_SUCCESS) {
    char dir[1300], tmp[1340];
    snprintf(dir, sizeof(dir), "%s", path);
    char *slash = strrchr(dir, '/');
    if (slash) {
      *slash = '\0';
      mkdir_p(dir);
    }
    snprintf(tmp, sizeof(tmp), "%s.tmp.%ld", path, (long)getpid());
    FILE *f = fopen(tmp, "wb");
    if (f) {
      int ok = fwrite(bin, 1, size, f) == size;
      ok = (fclose(f) == 0) && ok;
      if (!ok || rename(tmp, path) != 0) remove(tmp);
    }
  }
  free(bin);
}

static int build_program(ibpt_device_t *d, ibpt_diag_t *diag) {
  char path[1200];
  cache_path(&d->info, path, sizeof(path));
  d->program = load_cached(d, path);
  if (d->program) {
    d->from_source = 0;
    return 0;
  }
  cl_int err;
  const char *src = ibpt_kernel_source;
  d->program = clCreateProgramWithSource(d->ctx, 1, &src, NULL, &err);
  if (err != CL_SUCCESS) return cl_fail(diag, err, "clCreateProgramWithSource");
  char opts[512];
  build_options(opts, sizeof(opts));
  err = clBuildProgram(d->program, 1, &d->id, opts, NULL, NULL);
  if (err != CL_SUCCESS) {
    char *log = calloc(1, IBPT_CL_LOG_MAX + 1);
    if (log)
      clGetProgramBuildInfo(d->program, d->id, CL_PROGRAM_BUILD_LOG, IBPT_CL_LOG_MAX, log, NULL);
    ibpt_diag_set(diag, IBPT_EBUILD, "building the kernels for %s failed (error %d):\n%s",
                  d->info.name, (int)err, log ? log : "");
    free(log);
    return IBPT_EBUILD;
  }
  d->from_source = 1;
  store_cached(d->program, path);
  return 0;
}

int ibpt_device_open(int index, ibpt_device_t **out, ibpt_diag_t *diag) {
  *out = NULL;
  cl_device_id *ids;
  int n;
  int err = enumerate(&ids, &n, diag);
  if (err) return err;
  if (index < 0 || index >= n) {
    free(ids);
    return ibpt_diag_set(diag, IBPT_ENODEV, "no OpenCL device %d (this machine has %d)", index, n);
  }
  ibpt_device_t *d = calloc(1, sizeof(*d));
  if (!d) {
    free(ids);
    return IBPT_ENOMEM;
  }
  d->id = ids[index];
  free(ids);
  describe(d->id, &d->info);
  cl_int cerr;
  d->ctx = clCreateContext(NULL, 1, &d->id, NULL, NULL, &cerr);
  if (cerr != CL_SUCCESS) {
    err = cl_fail(diag, cerr, "clCreateContext");
    goto fail;
  }
  d->queue = clCreateCommandQueue(d->ctx, d->id, 0, &cerr);
  if (cerr != CL_SUCCESS) {
    err = cl_fail(diag, cerr, "clCreateCommandQueue");
    goto fail;
  }
  err = build_program(d, diag);
  if (err) goto fail;
  d->k_pt = clCreateKernel(d->program, "ibpt_pt_pass", &cerr);
  if (cerr == CL_SUCCESS) d->k_lt = clCreateKernel(d->program, "ibpt_lt_pass", &cerr);
  if (cerr == CL_SUCCESS) d->k_trace = clCreateKernel(d->program, "ibpt_trace_test", &cerr);
  if (cerr != CL_SUCCESS) {
    err = cl_fail(diag, cerr, "clCreateKernel");
    goto fail;
  }
  *out = d;
  return 0;
fail:
  ibpt_device_close(d);
  return err;
}

void ibpt_device_close(ibpt_device_t *d) {
  if (!d) return;
  if (d->film) clReleaseMemObject(d->film);
  if (d->stats) clReleaseMemObject(d->stats);
  free(d->stats_host);
  if (d->scene) clReleaseMemObject(d->scene);
  if (d->k_pt) clReleaseKernel(d->k_pt);
  if (d->k_lt) clReleaseKernel(d->k_lt);
  if (d->k_trace) clReleaseKernel(d->k_trace);
  if (d->program) clReleaseProgram(d->program);
  if (d->queue) clReleaseCommandQueue(d->queue);
  if (d->ctx) clReleaseContext(d->ctx);
  free(d);
}

const ibpt_device_info_t *ibpt_device_info(const ibpt_device_t *d) { return &d->info; }

int ibpt_device_built_from_source(const ibpt_device_t *d) { return d->from_source; }

int ibpt_device_set_scene(ibpt_device_t *d, const void *blob, size_t len, ibpt_diag_t *diag) {
  const ibpt_scene_header_t *h = blob;
  if (len < sizeof(*h)) return ibpt_diag_set(diag, IBPT_EINVAL, "scene blob too short");
  cl_int err;
  if (d->scene) clReleaseMemObject(d->scene);
  d->scene = clCreateBuffer(d->ctx, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, len, (void *)blob, &err);
  if (err != CL_SUCCESS) {
    d->scene = NULL;
    return cl_fail(diag, err, "uploading the scene");
  }
  size_t pixels = (size_t)h->camera.width * h->camera.height;
  if (pixels != d->film_pixels) {
    if (d->film) clReleaseMemObject(d->film);
    if (d->stats) clReleaseMemObject(d->stats);
    free(d->stats_host);
    d->film_pixels = 0;
    d->stats = NULL;
    d->stats_host = malloc(pixels * sizeof(uint32_t));
    d->film = clCreateBuffer(d->ctx, CL_MEM_READ_WRITE, pixels * 4 * sizeof(float), NULL, &err);
    if (err == CL_SUCCESS)
      d->stats = clCreateBuffer(d->ctx, CL_MEM_WRITE_ONLY, pixels * sizeof(uint32_t), NULL, &err);
    if (err != CL_SUCCESS || !d->stats_host) {
      if (d->film) clReleaseMemObject(d->film);
      d->film = NULL;
      return cl_fail(diag, err, "allocating the film");
    }
    d->film_pixels = pixels;
  }
  d->width = h->camera.width;
  d->height = h->camera.height;
  return 0;
}

/* Rounds the global size up to a multiple of 64, a work-group size every
 * device accepts for these kernels. */
static size_t global_size(size_t n) { return (n + 63) / 64 * 64; }

int ibpt_device_run_pass(ibpt_device_t *d, uint32_t technique, const ibpt_pass_params_t *pp,
                         float *out, uint64_t *rays, ibpt_diag_t *diag) {
  if (!d->scene || pp->width != d->width || pp->height != d->height)
    return ibpt_diag_set(diag, IBPT_EINVAL, "run_pass: no scene, or a film size mismatch");
  if (technique != IBPT_TECH_PT && technique != IBPT_TECH_LT)
    return ibpt_diag_set(diag, IBPT_EINVAL, "run_pass: unknown technique %u", technique);
  cl_kernel k = technique == IBPT_TECH_PT ? d->k_pt : d->k_lt;
  cl_int err;
  if (technique == IBPT_TECH_LT) {
    /* Light paths splat anywhere: the film starts from zero. */
    float zero = 0.0f;
    err = clEnqueueFillBuffer(d->queue, d->film, &zero, sizeof(zero), 0,
                              d->film_pixels * 4 * sizeof(float), 0, NULL, NULL);
    if (err != CL_SUCCESS) return cl_fail(diag, err, "clearing the film");
  }
  err = clSetKernelArg(k, 0, sizeof(cl_mem), &d->scene);
  err |= clSetKernelArg(k, 1, sizeof(*pp), pp);
  err |= clSetKernelArg(k, 2, sizeof(cl_mem), &d->film);
  err |= clSetKernelArg(k, 3, sizeof(cl_mem), &d->stats);
  if (err != CL_SUCCESS) return cl_fail(diag, err, "clSetKernelArg");
  size_t gsize = global_size(d->film_pixels);
  const char *ls = getenv("IBPT_LOCAL_SIZE");
  size_t lsize = ls ? (size_t)atoi(ls) : 0;
  err = clEnqueueNDRangeKernel(d->queue, k, 1, NULL, &gsize, lsize ? &lsize : NULL, 0, NULL, NULL);
  if (err != CL_SUCCESS)
    return cl_fail(diag, err, technique == IBPT_TECH_PT ? "launching the PT pass" : "launching the LT pass");
  err = clEnqueueReadBuffer(d->queue, d->stats, CL_FALSE, 0, d->film_pixels * sizeof(uint32_t),
                            d->stats_host, 0, NULL, NULL);
  if (err == CL_SUCCESS)
    err = clEnqueueReadBuffer(d->queue, d->film, CL_TRUE, 0, d->film_pixels * 4 * sizeof(float),
                              out, 0, NULL, NULL);
  if (err != CL_SUCCESS) return cl_fail(diag, err, "reading the film back");
  uint64_t total = 0;
  for (size_t i = 0; i < d->film_pixels; i++) total += d->stats_host[i];
  *rays = total;
  return 0;
}

int ibpt_device_memory(ibpt_device_t *d, uint64_t *private_pt, uint64_t *private_lt,
                       uint64_t *buffers) {
  cl_ulong a = 0, b = 0;
  cl_int err = clGetKernelWorkGroupInfo(d->k_pt, d->id, CL_KERNEL_PRIVATE_MEM_SIZE, sizeof(a), &a, NULL);
  if (err == CL_SUCCESS)
    err = clGetKernelWorkGroupInfo(d->k_lt, d->id, CL_KERNEL_PRIVATE_MEM_SIZE, sizeof(b), &b, NULL);
  if (err != CL_SUCCESS) return IBPT_ECL;
  *private_pt = a;
  *private_lt = b;
  size_t scene = 0;
  if (d->scene) clGetMemObjectInfo(d->scene, CL_MEM_SIZE, sizeof(scene), &scene, NULL);
  *buffers = scene + d->film_pixels * (4 * sizeof(float) + sizeof(uint32_t));
  return 0;
}

int ibpt_device_trace(ibpt_device_t *d, const float *rays, const float *tmax, uint32_t n,
                      int any_hit, float *out_t, uint32_t *out_prim, ibpt_diag_t *diag) {
  if (!d->scene) return ibpt_diag_set(diag, IBPT_EINVAL, "trace: no scene");
  cl_int err;
  cl_mem b_rays = clCreateBuffer(d->ctx, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR,
                                 sizeof(float) * 6 * n, (void *)rays, &err);
  cl_mem b_tmax = clCreateBuffer(d->ctx, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR,
                                 sizeof(float) * n, (void *)tmax, &err);
  cl_mem b_t = clCreateBuffer(d->ctx, CL_MEM_WRITE_ONLY, sizeof(float) * n, NULL, &err);
  cl_mem b_p = clCreateBuffer(d->ctx, CL_MEM_WRITE_ONLY, sizeof(uint32_t) * n, NULL, &err);
  int rc = 0;
  if (!b_rays || !b_tmax || !b_t || !b_p) {
    rc = cl_fail(diag, err, "allocating trace buffers");
    goto done;
  }
  cl_uint un = n, ua = any_hit ? 1u : 0u;
  cl_kernel k = d->k_trace;
  err = clSetKernelArg(k, 0, sizeof(cl_mem), &d->scene);
  err |= clSetKernelArg(k, 1, sizeof(cl_mem), &b_rays);
  err |= clSetKernelArg(k, 2, sizeof(cl_mem), &b_tmax);
  err |= clSetKernelArg(k, 3, sizeof(un), &un);
  err |= clSetKernelArg(k, 4, sizeof(ua), &ua);
  err |= clSetKernelArg(k, 5, sizeof(cl_mem), &b_t);
  err |= clSetKernelArg(k, 6, sizeof(cl_mem), &b_p);
  size_t gsize = global_size(n);
  if (err == CL_SUCCESS) err = clEnqueueNDRangeKernel(d->queue, k, 1, NULL, &gsize, NULL, 0, NULL, NULL);
  if (err == CL_SUCCESS)
    err = clEnqueueReadBuffer(d->queue, b_t, CL_TRUE, 0, sizeof(float) * n, out_t, 0, NULL, NULL);
  if (err == CL_SUCCESS)
    err = clEnqueueReadBuffer(d->queue, b_p, CL_TRUE, 0, sizeof(uint32_t) * n, out_prim, 0, NULL, NULL);
  if (err != CL_SUCCESS) rc = cl_fail(diag, err, "tracing test rays");
done:
  if (b_rays) clReleaseMemObject(b_rays);
  if (b_tmax) clReleaseMemObject(b_tmax);
  if (b_t) clReleaseMemObject(b_t);
  if (b_p) clReleaseMemObject(b_p);
  return rc;
}
