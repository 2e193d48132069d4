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
#include <time.h>
#include <unistd.h>

#include "ibpt/scene.h"
#include "ibpt/device.h"

/* The kernels' pass numbers are the techniques of ibpt/base.h. */
_Static_assert(IBPT_TECH_PT == IBPT_TECHNIQUE_PT && IBPT_TECH_LT == IBPT_TECHNIQUE_LT, "pass numbers");

extern const char ibpt_kernel_source[];

/* What the ICD loader returns when no platform is installed
 * (CL_PLATFORM_NOT_FOUND_KHR from cl_khr_icd). */
#define CL_PLATFORM_NOT_FOUND_KHR_VALUE (-1001)

/* A build log longer than this is cut when reported. */
#define IBPT_CL_LOG_MAX 8192
/* A cached binary larger than this is not trusted (a real one is a few MiB). */
#define IBPT_CL_BINARY_MAX (256u << 20)

/* Paths in flight per compute unit when nothing else is said: a GPU's
 * compute unit (an NVIDIA SM, an AMD CU) holds up to 2048 work-items and
 * wants several per resident slot to hide memory latency (132 SMs of an
 * H100 give 270k); a CPU core runs one work-item at a time, 1024 of them
 * are work enough per launch for its threads. */
#define IBPT_ITEMS_PER_CU_GPU 2048u
#define IBPT_ITEMS_PER_CU_CPU 1024u
/* Upper bound of a launch target (items), so the slot buffers of a small
 * film stay at 16 MiB + 8 MiB whatever is asked for. */
#define IBPT_LAUNCH_ITEMS_MAX (1u << 20)
/* Paths per launch at least: a launch is the unit of cancellation, and
 * about a quarter of a second on a 2-core CPU, a few ms on a GPU. */
#define IBPT_LAUNCH_PATHS_MIN (1u << 18)
/* Paths per work-item and launch at least where the kernels regenerate
 * paths (GPUs by default, regen_mode): a lane whose path ends starts the
 * next of its queue, and only a queue of several paths gives it one
 * (bench/results/path-regen-vm.md: the SIMT model's lane use with queues of
 * 1, 4, 8, 16); launches are then this many times longer (a few tens of
 * ms on a GPU), the work-items per launch the same. */
#define IBPT_REGEN_QUEUE 8u
/* Work-group size aimed at: 4 warps / 2 wavefronts, rounded to the
 * kernel's preferred multiple and capped by what it can launch. */
#define IBPT_LOCAL_SIZE_TARGET 128u

struct ibpt_device {
  ibpt_device_info_t info;
  cl_device_id id;
  cl_context ctx;
  cl_command_queue queue;
  cl_program program;
  cl_kernel k_pt, k_lt, k_trace, k_reduce;
  size_t lsize[2];  /* work-group size of the PT and LT kernels */
  cl_mem scene;
  cl_mem film;      /* float4 per pixel: the LT film, the reduced PT sums */
  cl_mem rays;      /* ulong per pixel: reduced ray counts */
  cl_mem acc;       /* float4 per slot: PT sums of an assignment */
  cl_mem stats;     /* ulong per slot: ray counts of an assignment */
  size_t slots;     /* slots acc and stats hold */
  cl_mem pin_film, pin_rays; /* pinned host copies, mapped at pin_*_host */
  cl_mem pmap;      /* uchar per pixel: the PT multiplier map (1s until set) */
  cl_mem porder;    /* uint per pixel: the PT pass's pixel order with the map (ibpt_pt_map_order) */
  uint32_t pmap_boost; /* the pt_boost pmap was made for; 0: none */
  float *pin_film_host;
  uint64_t *pin_rays_host;
  size_t film_pixels;
  uint32_t width, height;
  uint32_t launch_items; /* work-items in flight per launch */
  uint64_t busy_ns;      /* kernel time measured by event profiling */
  ibpt_busy_span_t *spans; /* where finished pass kernels are recorded, or NULL */
  size_t spans_cap, *spans_count;
  int (*cancel)(void *);
  void *cancel_user;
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

static void splat_mode(cl_device_id id, const char **std, const char **define,
                       const char **name);
static int regen_mode(cl_device_id id);

static void describe(cl_device_id id, ibpt_device_info_t *info) {
  memset(info, 0, sizeof(*info));
  const char *std, *define, *splat;
  splat_mode(id, &std, &define, &splat);
  snprintf(info->splat, sizeof(info->splat), "%s", splat);
  info->regen = regen_mode(id);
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

/* 1 when the device lists OpenCL extension `name`. */
static int has_extension(cl_device_id id, const char *name) {
  size_t n = 0;
  if (clGetDeviceInfo(id, CL_DEVICE_EXTENSIONS, 0, NULL, &n) != CL_SUCCESS || n == 0) return 0;
  char *ext = calloc(1, n + 1);
  if (!ext) return 0;
  int found = 0;
  if (clGetDeviceInfo(id, CL_DEVICE_EXTENSIONS, n, ext, NULL) == CL_SUCCESS) {
    size_t len = strlen(name);
    for (const char *p = strstr(ext, name); p && !found; p = strstr(p + 1, name))
      found = (p == ext || p[-1] == ' ') && (p[len] == ' ' || p[len] == '\0');
  }
  free(ext);
  return found;
}

/* A register cap of more than this is no cap (sm_90 has 255 per thread). */
#define IBPT_MAX_REGISTERS_CAP 255

/* OpenCL 3.0 and cl_ext_float_atomics names, absent from the 1.2 headers
 * this file builds against (values from the Khronos registry). */
#define IBPT_CL_DEVICE_OPENCL_C_ALL_VERSIONS 0x1066
#define IBPT_CL_DEVICE_SINGLE_FP_ATOMIC_CAPABILITIES_EXT 0x4231
#define IBPT_CL_DEVICE_GLOBAL_FP_ATOMIC_ADD_EXT (1u << 1)
/* cl_name_version: a packed version (major << 22) and a 64-byte name. */
#define IBPT_CL_NAME_VERSION_SIZE 68
/* More OpenCL C versions than this in a device's list are not read. */
#define IBPT_CL_C_VERSIONS_MAX 32

/* "CL3.0" when the device compiles OpenCL C 3.0, else NULL. Not 2.0:
 * there every unqualified pointer is generic, which in the offline GPU
 * check (bench/gpu_compile_check.sh, AMD) moved the path state to scratch
 * memory (17 KB per work-item, with spills); 3.0 keeps them private unless
 * the generic address space is asked for. */
static const char *device_cl3_std(cl_device_id id) {
  unsigned char vers[IBPT_CL_C_VERSIONS_MAX * IBPT_CL_NAME_VERSION_SIZE];
  size_t got = 0;
  int best = 0;
  if (clGetDeviceInfo(id, IBPT_CL_DEVICE_OPENCL_C_ALL_VERSIONS, sizeof(vers), vers, &got) ==
          CL_SUCCESS &&
      got <= sizeof(vers)) {
    for (size_t off = 0; off + IBPT_CL_NAME_VERSION_SIZE <= got; off += IBPT_CL_NAME_VERSION_SIZE) {
      uint32_t v;
      memcpy(&v, vers + off, sizeof(v));
      if ((int)(v >> 22) > best) best = (int)(v >> 22);
    }
  }
  char cver[64] = {0};
  int major = 0;
  if (clGetDeviceInfo(id, CL_DEVICE_OPENCL_C_VERSION, sizeof(cver) - 1, cver, NULL) ==
          CL_SUCCESS &&
      sscanf(cver, "OpenCL C %d", &major) == 1 && major > best)
    best = major;
  return best >= 3 ? "CL3.0" : NULL;
}

/* 1 when the device adds floats atomically in global memory
 * (cl_ext_float_atomics with the global fp32 add capability). */
static int device_float_atomic_add(cl_device_id id) {
  if (!has_extension(id, "cl_ext_float_atomics")) return 0;
  cl_ulong caps = 0; /* cl_device_fp_atomic_capabilities_ext, a bitfield */
  return clGetDeviceInfo(id, IBPT_CL_DEVICE_SINGLE_FP_ATOMIC_CAPABILITIES_EXT, sizeof(caps),
                         &caps, NULL) == CL_SUCCESS &&
         (caps & IBPT_CL_DEVICE_GLOBAL_FP_ATOMIC_ADD_EXT) != 0;
}

/* 1 for a PoCL device: its compiler is clang, whose atomic builtin takes
 * floats (film.h), so the float-atomic variant builds there without the
 * extension (tests/test_splat.c runs it so). */
static int device_is_pocl(cl_device_id id) {
  cl_platform_id plat;
  char name[128] = {0};
  return clGetDeviceInfo(id, CL_DEVICE_PLATFORM, sizeof(plat), &plat, NULL) == CL_SUCCESS &&
         clGetPlatformInfo(plat, CL_PLATFORM_NAME, sizeof(name) - 1, name, NULL) == CL_SUCCESS &&
         strstr(name, "Portable Computing Language") != NULL;
}

/* 1 for an NVIDIA device: its OpenCL compiler takes inline PTX. */
static int device_is_nvidia(cl_device_id id) {
  char vendor[256] = {0};
  clGetDeviceInfo(id, CL_DEVICE_VENDOR, sizeof(vendor) - 1, vendor, NULL);
  return strstr(vendor, "NVIDIA") != NULL && has_extension(id, "cl_nv_device_attribute_query");
}

/*
 * How the LT pass adds its splats (kernels/film/film.h): the OpenCL C
 * standard to build with and the define. $IBPT_SPLAT forces one where
 * the device can build it, else the CAS loop: "cas", "float-atomic" (an
 * OpenCL C 3.0 device with the extension, or PoCL, whose clang lowers the
 * add itself), "ptx-red" (NVIDIA only: other compilers would not take, or
 * would silently drop, PTX). Otherwise ("auto"):
 * cl_ext_float_atomics where the device has a global float add, inline
 * PTX on NVIDIA, else the CAS loop. `*name` says which was chosen.
 */
static void splat_mode(cl_device_id id, const char **std, const char **define,
                       const char **name) {
  const char *force = getenv("IBPT_SPLAT");
  const char *cl3 = device_cl3_std(id);
  *std = "CL1.2";
  *define = "";
  *name = "cas";
  if (force && strcmp(force, "cas") == 0) return;
  int want_fa = force && strcmp(force, "float-atomic") == 0;
  int want_ptx = force && strcmp(force, "ptx-red") == 0;
  int automatic = !want_fa && !want_ptx;
  int native_fa = cl3 && device_float_atomic_add(id);
  if ((want_fa && (native_fa || (cl3 && device_is_pocl(id)))) || (automatic && native_fa)) {
    *std = cl3;
    *define = " -DIBPT_SPLAT_FLOAT_ATOMIC";
    *name = "float-atomic";
  } else if ((want_ptx || automatic) && device_is_nvidia(id)) {
    *define = " -DIBPT_SPLAT_PTX_RED";
    *name = "ptx-red";
  }
}

/*
 * Path regeneration in the pass kernels (kernels/ibpt.cl, IBPT_REGEN: a
 * work-item starts its next path as soon as one ends instead of waiting
 * at the end of each round for the longest path of its warp). The same
 * image either way. $IBPT_REGEN=0 or 1 forces it; otherwise on for GPUs
 * (SIMT lanes idle without it) and off for other devices, where a
 * work-item runs alone on its core and nothing waits
 * (bench/results/path-regen-vm.md).
 */
static int regen_mode(cl_device_id id) {
  const char *force = getenv("IBPT_REGEN");
  if (force && (strcmp(force, "0") == 0 || strcmp(force, "1") == 0)) return force[0] == '1';
  cl_device_type type = 0;
  clGetDeviceInfo(id, CL_DEVICE_TYPE, sizeof(type), &type, NULL);
  return (type & CL_DEVICE_TYPE_GPU) != 0;
}

/* Build options: the OpenCL C standard (1.2, or the one the splat mode
 * needs) with its splat define, the path regeneration define
 * (regen_mode), IBPT_CPU_SIMD on CPUs, $IBPT_KERNEL_DEFINES (a tuning and
 * benchmarking knob, e.g. -DIBPT_SPLAT_XCHG) when it holds only option
 * characters, and $IBPT_MAX_REGISTERS (16..255) as a register cap where
 * the driver takes one (NVIDIA's cl_nv_compiler_options; others have no
 * such option in OpenCL and ignore it). IEEE-conformant float always (no
 * fast math: the kernels test for non-finite values). */
static void build_options(cl_device_id id, char *buf, size_t len) {
  const char *extra = getenv("IBPT_KERNEL_DEFINES");
  int ok = extra != NULL;
  for (const char *c = extra; ok && *c; c++)
    ok = (*c >= 'A' && *c <= 'Z') || (*c >= 'a' && *c <= 'z') || (*c >= '0' && *c <= '9') ||
         *c == '_' || *c == '-' || *c == ' ' || *c == '=';
  char regs[48] = "";
  const char *cap = getenv("IBPT_MAX_REGISTERS");
  int n = cap ? atoi(cap) : 0;
  if (n >= 16 && n <= IBPT_MAX_REGISTERS_CAP && has_extension(id, "cl_nv_compiler_options"))
    snprintf(regs, sizeof(regs), " -cl-nv-maxrregcount=%d", n);
  const char *std, *define, *name;
  splat_mode(id, &std, &define, &name);
  /* CPUs test a leaf packet's four triangles as one float4 SIMD test and
   * find a node's hit slots with vector compares; GPUs (SIMT: a float4 is
   * four registers per work-item) loop the lanes and slots. */
  cl_device_type type = 0;
  clGetDeviceInfo(id, CL_DEVICE_TYPE, sizeof(type), &type, NULL);
  const char *simd = (type & CL_DEVICE_TYPE_CPU) ? " -DIBPT_CPU_SIMD" : "";
  snprintf(buf, len, "-cl-std=%s%s -DIBPT_REGEN=%d%s%s%s%s", std, define, regen_mode(id), simd,
           ok ? " " : "", ok ? extra : "", regs);
}

static void cache_path(cl_device_id id, const ibpt_device_info_t *info, char *buf, size_t len) {
  char dir[900];
  ibpt_device_cache_dir(dir, sizeof(dir));
  uint64_t h = ibpt_hash64(ibpt_kernel_source, strlen(ibpt_kernel_source), 0);
  h = ibpt_hash64(info->name, strlen(info->name), h);
  h = ibpt_hash64(info->vendor, strlen(info->vendor), h);
  h = ibpt_hash64(info->driver, strlen(info->driver), h);
  h = ibpt_hash64(info->platform, strlen(info->platform), h);
  char opts[512];
  build_options(id, opts, sizeof(opts));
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
  build_options(d->id, opts, sizeof(opts));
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
  cache_path(d->id, &d->info, path, sizeof(path));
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
  build_options(d->id, opts, sizeof(opts));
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

/* The work-group size of kernel k: IBPT_LOCAL_SIZE_TARGET rounded down to
 * the kernel's preferred multiple (at least one multiple) and capped by
 * the largest group it launches with; $IBPT_LOCAL_SIZE overrides it when
 * the kernel can take it. */
static size_t local_size(ibpt_device_t *d, cl_kernel k) {
  size_t max = 0, mult = 0;
  if (clGetKernelWorkGroupInfo(k, d->id, CL_KERNEL_WORK_GROUP_SIZE, sizeof(max), &max, NULL) !=
          CL_SUCCESS ||
      max == 0)
    max = 1;
  if (clGetKernelWorkGroupInfo(k, d->id, CL_KERNEL_PREFERRED_WORK_GROUP_SIZE_MULTIPLE,
                               sizeof(mult), &mult, NULL) != CL_SUCCESS ||
      mult == 0)
    mult = 1;
  const char *env = getenv("IBPT_LOCAL_SIZE");
  long want = env ? atol(env) : 0;
  if (want > 0 && (size_t)want <= max) return (size_t)want;
  size_t ls = IBPT_LOCAL_SIZE_TARGET / mult * mult;
  if (ls == 0) ls = mult;
  while (ls > max && ls > mult) ls -= mult;
  return ls > max ? max : ls;
}

/* Work-items per launch from the compute units and the kind of device;
 * $IBPT_LAUNCH_ITEMS overrides it (benchmarks). */
static uint32_t default_launch_items(const ibpt_device_info_t *info) {
  const char *env = getenv("IBPT_LAUNCH_ITEMS");
  long want = env ? atol(env) : 0;
  if (want > 0) return want > IBPT_LAUNCH_ITEMS_MAX ? IBPT_LAUNCH_ITEMS_MAX : (uint32_t)want;
  uint64_t cu = info->compute_units ? info->compute_units : 1;
  uint64_t n = cu * (info->is_gpu ? IBPT_ITEMS_PER_CU_GPU : IBPT_ITEMS_PER_CU_CPU);
  return n > IBPT_LAUNCH_ITEMS_MAX ? IBPT_LAUNCH_ITEMS_MAX : (uint32_t)n;
}

static void release_film(ibpt_device_t *d) {
  if (d->pin_film_host) clEnqueueUnmapMemObject(d->queue, d->pin_film, d->pin_film_host, 0, NULL, NULL);
  if (d->pin_rays_host) clEnqueueUnmapMemObject(d->queue, d->pin_rays, d->pin_rays_host, 0, NULL, NULL);
  if (d->queue && (d->pin_film_host || d->pin_rays_host)) clFinish(d->queue);
  if (d->pin_film) clReleaseMemObject(d->pin_film);
  if (d->pin_rays) clReleaseMemObject(d->pin_rays);
  if (d->film) clReleaseMemObject(d->film);
  if (d->rays) clReleaseMemObject(d->rays);
  if (d->pmap) clReleaseMemObject(d->pmap);
  if (d->porder) clReleaseMemObject(d->porder);
  d->pin_film_host = NULL;
  d->pin_rays_host = NULL;
  d->pin_film = d->pin_rays = d->film = d->rays = d->pmap = d->porder = NULL;
  d->pmap_boost = 0;
  d->film_pixels = 0;
}

static void release_slots(ibpt_device_t *d) {
  if (d->acc) clReleaseMemObject(d->acc);
  if (d->stats) clReleaseMemObject(d->stats);
  d->acc = d->stats = NULL;
  d->slots = 0;
}

/* Sizes the per-pixel buffers (device and pinned host) for `pixels`. */
static int alloc_film(ibpt_device_t *d, size_t pixels, ibpt_diag_t *diag) {
  release_film(d);
  cl_int err;
  d->film = clCreateBuffer(d->ctx, CL_MEM_READ_WRITE, pixels * 4 * sizeof(float), NULL, &err);
  if (err == CL_SUCCESS)
    d->rays = clCreateBuffer(d->ctx, CL_MEM_READ_WRITE, pixels * sizeof(cl_ulong), NULL, &err);
  if (err == CL_SUCCESS)
    d->pmap = clCreateBuffer(d->ctx, CL_MEM_READ_ONLY, pixels, NULL, &err);
  if (err == CL_SUCCESS)
    d->porder = clCreateBuffer(d->ctx, CL_MEM_READ_ONLY, pixels * sizeof(cl_uint), NULL, &err);
  if (err == CL_SUCCESS)
    d->pin_film = clCreateBuffer(d->ctx, CL_MEM_READ_WRITE | CL_MEM_ALLOC_HOST_PTR,
                                 pixels * 4 * sizeof(float), NULL, &err);
  if (err == CL_SUCCESS)
    d->pin_rays = clCreateBuffer(d->ctx, CL_MEM_READ_WRITE | CL_MEM_ALLOC_HOST_PTR,
                                 pixels * sizeof(cl_ulong), NULL, &err);
  if (err == CL_SUCCESS)
    d->pin_film_host = clEnqueueMapBuffer(d->queue, d->pin_film, CL_TRUE, CL_MAP_READ | CL_MAP_WRITE,
                                          0, pixels * 4 * sizeof(float), 0, NULL, NULL, &err);
  if (err == CL_SUCCESS)
    d->pin_rays_host = clEnqueueMapBuffer(d->queue, d->pin_rays, CL_TRUE, CL_MAP_READ | CL_MAP_WRITE,
                                          0, pixels * sizeof(cl_ulong), 0, NULL, NULL, &err);
  if (err != CL_SUCCESS) {
    release_film(d);
    return cl_fail(diag, err, "allocating the film");
  }
  d->film_pixels = pixels;
  return 0;
}

/* Grows the per-slot buffers to hold `slots`. */
static int alloc_slots(ibpt_device_t *d, size_t slots, ibpt_diag_t *diag) {
  if (slots <= d->slots) return 0;
  release_slots(d);
  cl_int err;
  d->acc = clCreateBuffer(d->ctx, CL_MEM_READ_WRITE, slots * 4 * sizeof(float), NULL, &err);
  if (err == CL_SUCCESS)
    d->stats = clCreateBuffer(d->ctx, CL_MEM_READ_WRITE, slots * sizeof(cl_ulong), NULL, &err);
  if (err != CL_SUCCESS) {
    release_slots(d);
    return cl_fail(diag, err, "allocating the sample slots");
  }
  d->slots = slots;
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
  /* Profiling gives the kernel-busy time (ibpt_device_busy_seconds). */
  d->queue = clCreateCommandQueue(d->ctx, d->id, CL_QUEUE_PROFILING_ENABLE, &cerr);
  if (cerr != CL_SUCCESS) {
    err = cl_fail(diag, cerr, "clCreateCommandQueue");
    goto fail;
  }
  err = build_program(d, diag);
  if (err) goto fail;
  d->k_pt = clCreateKernel(d->program, "ibpt_pt_pass", &cerr);
  if (cerr == CL_SUCCESS) d->k_lt = clCreateKernel(d->program, "ibpt_lt_pass", &cerr);
  if (cerr == CL_SUCCESS) d->k_trace = clCreateKernel(d->program, "ibpt_trace_test", &cerr);
  if (cerr == CL_SUCCESS) d->k_reduce = clCreateKernel(d->program, "ibpt_lane_reduce", &cerr);
  if (cerr != CL_SUCCESS) {
    err = cl_fail(diag, cerr, "clCreateKernel");
    goto fail;
  }
  d->lsize[IBPT_TECH_PT] = local_size(d, d->k_pt);
  d->lsize[IBPT_TECH_LT] = local_size(d, d->k_lt);
  d->launch_items = default_launch_items(&d->info);
  *out = d;
  return 0;
fail:
  ibpt_device_close(d);
  return err;
}

void ibpt_device_close(ibpt_device_t *d) {
  if (!d) return;
  release_film(d);
  release_slots(d);
  if (d->scene) clReleaseMemObject(d->scene);
  if (d->k_reduce) clReleaseKernel(d->k_reduce);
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
    int rc = alloc_film(d, pixels, diag);
    if (rc) return rc;
  }
  d->width = h->camera.width;
  d->height = h->camera.height;
  /* A new scene has no multiplier map until one is set for it. */
  d->pmap_boost = 0;
  return 0;
}

int ibpt_device_set_pt_map(ibpt_device_t *d, const uint8_t *map, uint32_t boost,
                           ibpt_diag_t *diag) {
  if (!d->scene || !d->pmap)
    return ibpt_diag_set(diag, IBPT_EINVAL, "set_pt_map: no scene");
  if (boost < 2 || boost > IBPT_PT_BOOST_MAX)
    return ibpt_diag_set(diag, IBPT_EINVAL, "set_pt_map: pt_boost %u not in 2..%u", boost,
                         IBPT_PT_BOOST_MAX);
  uint32_t top = ibpt_pt_map_multiplier(boost, IBPT_PT_CLASS_CAUSTIC);
  for (size_t i = 0; i < d->film_pixels; i++)
    if (map[i] < 1 || map[i] > top)
      return ibpt_diag_set(diag, IBPT_EINVAL, "set_pt_map: pixel %zu has multiplier %u, not in 1..%u",
                           i, map[i], top);
  /* The pixels by falling multiplier ($IBPT_PT_ORDER=0: in pixel order,
   * for tests and A/B runs; the same sums either way). */
  uint32_t *order = malloc(d->film_pixels * sizeof(uint32_t));
  if (!order) return ibpt_diag_set(diag, IBPT_ENOMEM, "set_pt_map: out of memory");
  const char *env = getenv("IBPT_PT_ORDER");
  if (env && !strcmp(env, "0"))
    for (size_t i = 0; i < d->film_pixels; i++) order[i] = (uint32_t)i;
  else
    ibpt_pt_map_order(map, d->film_pixels, order);
  cl_int err = clEnqueueWriteBuffer(d->queue, d->pmap, CL_TRUE, 0, d->film_pixels, map, 0, NULL, NULL);
  if (err == CL_SUCCESS)
    err = clEnqueueWriteBuffer(d->queue, d->porder, CL_TRUE, 0, d->film_pixels * sizeof(uint32_t),
                               order, 0, NULL, NULL);
  free(order);
  if (err != CL_SUCCESS) return cl_fail(diag, err, "uploading the PT multiplier map");
  d->pmap_boost = boost;
  return 0;
}

/* Rounds the global size up to a multiple of the work-group size. */
static size_t round_up(size_t n, size_t ls) { return (n + ls - 1) / ls * ls; }

/* Adds the kernel time of a finished launch to busy_ns. */
static void add_busy(ibpt_device_t *d, cl_event ev) {
  cl_ulong t0 = 0, t1 = 0;
  if (clGetEventProfilingInfo(ev, CL_PROFILING_COMMAND_START, sizeof(t0), &t0, NULL) == CL_SUCCESS &&
      clGetEventProfilingInfo(ev, CL_PROFILING_COMMAND_END, sizeof(t1), &t1, NULL) == CL_SUCCESS &&
      t1 > t0) {
    d->busy_ns += t1 - t0;
    if (d->spans && *d->spans_count < d->spans_cap) {
      d->spans[*d->spans_count].start_ns = t0;
      d->spans[*d->spans_count].end_ns = t1;
      ++*d->spans_count;
    }
  }
}

/* Waits for a launch, counts its time and releases it. */
static cl_int finish_launch(ibpt_device_t *d, cl_event *ev) {
  if (!*ev) return CL_SUCCESS;
  cl_int err = clWaitForEvents(1, ev);
  cl_int status = CL_COMPLETE;
  if (err == CL_SUCCESS)
    err = clGetEventInfo(*ev, CL_EVENT_COMMAND_EXECUTION_STATUS, sizeof(status), &status, NULL);
  if (err == CL_SUCCESS && status < 0) err = status;
  if (err == CL_SUCCESS) add_busy(d, *ev);
  clReleaseEvent(*ev);
  *ev = NULL;
  return err;
}

void ibpt_device_launch_shape(const ibpt_device_t *d, uint32_t pixels, uint32_t samples,
                              uint32_t *lanes, uint32_t *steps) {
  uint64_t l = ((uint64_t)d->launch_items + pixels - 1) / pixels;
  if (l > samples) l = samples;
  if (l < 1) l = 1;
  uint64_t paths = d->launch_items > IBPT_LAUNCH_PATHS_MIN ? d->launch_items : IBPT_LAUNCH_PATHS_MIN;
  uint64_t st = (paths + l * pixels - 1) / (l * pixels);
  if (d->info.regen && st < IBPT_REGEN_QUEUE) st = IBPT_REGEN_QUEUE;
  *lanes = (uint32_t)l;
  *steps = st < 1 ? 1 : (uint32_t)st;
}

/* Test hook: IBPT_FAULT_SLOW_PASS=pt:F (or lt:F) makes every pass of that
 * technique take F times its kernel time (F in 1..100: past that a test
 * would only wait), the rest slept after it and counted as busy, as on a
 * machine where that technique runs F times slower: the tests of speed-
 * dependent behaviour (ratio auto, scheduling, ETAs) run on such a
 * machine here (tests/test_farm.c). */
static void fault_slow_pass(ibpt_device_t *d, uint32_t technique, uint64_t busy_before) {
  const char *env = getenv("IBPT_FAULT_SLOW_PASS");
  if (!env || strncmp(env, technique == IBPT_TECH_PT ? "pt:" : "lt:", 3)) return;
  double f = atof(env + 3);
  if (!(f > 1.0 && f <= 100.0)) return;
  uint64_t extra = (uint64_t)((f - 1.0) * (double)(d->busy_ns - busy_before));
  struct timespec ts = {(time_t)(extra / 1000000000u), (long)(extra % 1000000000u)};
  while (nanosleep(&ts, &ts) != 0 && errno == EINTR) {
  }
  d->busy_ns += extra;
}

int ibpt_device_run_pass(ibpt_device_t *d, uint32_t technique, const ibpt_pass_params_t *pp,
                         float *out, uint64_t *rays, ibpt_diag_t *diag) {
  uint64_t busy_before = d->busy_ns;
  if (!d->scene || pp->width != d->width || pp->height != d->height)
    return ibpt_diag_set(diag, IBPT_EINVAL, "run_pass: no scene, or a film size mismatch");
  if (technique != IBPT_TECH_PT && technique != IBPT_TECH_LT)
    return ibpt_diag_set(diag, IBPT_EINVAL, "run_pass: unknown technique %u", technique);
  if (pp->pt_boost > 1 && pp->pt_boost != d->pmap_boost)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "run_pass: pt_boost %u without its map (ibpt_device_set_pt_map)",
                         pp->pt_boost);
  *rays = 0;
  if (pp->sample_count == 0) {
    memset(out, 0, d->film_pixels * 4 * sizeof(float));
    return 0;
  }
  cl_kernel k = technique == IBPT_TECH_PT ? d->k_pt : d->k_lt;
  uint32_t pixels = (uint32_t)d->film_pixels, lanes, steps;
  ibpt_device_launch_shape(d, pixels, pp->sample_count, &lanes, &steps);
  size_t slots = (size_t)lanes * pixels;
  int rc = alloc_slots(d, slots, diag);
  if (rc) return rc;
  /* Sums of the whole assignment start at zero, on the device. */
  float zero = 0.0f;
  cl_ulong zero64 = 0;
  cl_int err = clEnqueueFillBuffer(d->queue, d->stats, &zero64, sizeof(zero64), 0,
                                   slots * sizeof(cl_ulong), 0, NULL, NULL);
  if (err == CL_SUCCESS)
    err = technique == IBPT_TECH_PT
              ? clEnqueueFillBuffer(d->queue, d->acc, &zero, sizeof(zero), 0,
                                    slots * 4 * sizeof(float), 0, NULL, NULL)
              : clEnqueueFillBuffer(d->queue, d->film, &zero, sizeof(zero), 0,
                                    d->film_pixels * 4 * sizeof(float), 0, NULL, NULL);
  if (err != CL_SUCCESS) return cl_fail(diag, err, "clearing the sums");
  cl_mem sums = technique == IBPT_TECH_PT ? d->acc : d->film;
  err = clSetKernelArg(k, 0, sizeof(cl_mem), &d->scene);
  err |= clSetKernelArg(k, 1, sizeof(*pp), pp);
  err |= clSetKernelArg(k, 2, sizeof(cl_uint), &lanes);
  err |= clSetKernelArg(k, 4, sizeof(cl_uint), &steps);
  err |= clSetKernelArg(k, 5, sizeof(cl_mem), &sums);
  err |= clSetKernelArg(k, 6, sizeof(cl_mem), &d->stats);
  err |= clSetKernelArg(k, 7, sizeof(cl_mem), &d->pmap);
  if (technique == IBPT_TECH_PT) err |= clSetKernelArg(k, 8, sizeof(cl_mem), &d->porder);
  if (err != CL_SUCCESS) return cl_fail(diag, err, "clSetKernelArg");
  size_t ls = d->lsize[technique];
  size_t gsize = round_up(slots, ls);
  uint32_t total_steps = (uint32_t)((pp->sample_count + (uint64_t)lanes - 1) / lanes);
  /* Two launches in the queue at a time: the next is queued before the
   * previous one is waited for, so the device never waits on the host. */
  cl_event prev = NULL, cur = NULL;
  int cancelled = 0;
  for (uint32_t first = 0; first < total_steps && err == CL_SUCCESS; first += steps) {
    if (d->cancel && d->cancel(d->cancel_user)) {
      cancelled = 1;
      break;
    }
    err = clSetKernelArg(k, 3, sizeof(cl_uint), &first);
    if (err == CL_SUCCESS)
      err = clEnqueueNDRangeKernel(d->queue, k, 1, NULL, &gsize, &ls, 0, NULL, &cur);
    if (err == CL_SUCCESS) err = clFlush(d->queue);
    if (err == CL_SUCCESS) err = finish_launch(d, &prev);
    prev = cur;
    cur = NULL;
  }
  if (err == CL_SUCCESS) err = finish_launch(d, &prev);
  if (prev) clReleaseEvent(prev);
  if (err != CL_SUCCESS)
    return cl_fail(diag, err, technique == IBPT_TECH_PT ? "running the PT pass" : "running the LT pass");
  if (cancelled) {
    clFinish(d->queue);
    return ibpt_diag_set(diag, IBPT_EINTR, "run_pass: cancelled");
  }
  /* One reduction and one readback (into pinned memory) per assignment. */
  cl_uint has_acc = technique == IBPT_TECH_PT, ul = lanes, up = pixels;
  cl_kernel r = d->k_reduce;
  err = clSetKernelArg(r, 0, sizeof(cl_mem), &d->acc);
  err |= clSetKernelArg(r, 1, sizeof(cl_mem), &d->stats);
  err |= clSetKernelArg(r, 2, sizeof(ul), &ul);
  err |= clSetKernelArg(r, 3, sizeof(up), &up);
  err |= clSetKernelArg(r, 4, sizeof(has_acc), &has_acc);
  err |= clSetKernelArg(r, 5, sizeof(cl_mem), &d->film);
  err |= clSetKernelArg(r, 6, sizeof(cl_mem), &d->rays);
  size_t rls = 64, rg = round_up(pixels, rls);
  if (err == CL_SUCCESS) err = clEnqueueNDRangeKernel(d->queue, r, 1, NULL, &rg, NULL, 0, NULL, NULL);
  if (err == CL_SUCCESS)
    err = clEnqueueReadBuffer(d->queue, d->rays, CL_FALSE, 0, d->film_pixels * sizeof(cl_ulong),
                              d->pin_rays_host, 0, NULL, NULL);
  if (err == CL_SUCCESS)
    err = clEnqueueReadBuffer(d->queue, d->film, CL_TRUE, 0, d->film_pixels * 4 * sizeof(float),
                              d->pin_film_host, 0, NULL, NULL);
  if (err != CL_SUCCESS) return cl_fail(diag, err, "reading the film back");
  memcpy(out, d->pin_film_host, d->film_pixels * 4 * sizeof(float));
  uint64_t total = 0;
  for (size_t i = 0; i < d->film_pixels; i++) total += d->pin_rays_host[i];
  *rays = total;
  fault_slow_pass(d, technique, busy_before);
  return 0;
}

void ibpt_device_set_launch_items(ibpt_device_t *d, uint32_t items) {
  if (items == 0) items = default_launch_items(&d->info);
  d->launch_items = items > IBPT_LAUNCH_ITEMS_MAX ? IBPT_LAUNCH_ITEMS_MAX : items;
}

uint32_t ibpt_device_launch_items(const ibpt_device_t *d) { return d->launch_items; }

void ibpt_device_set_cancel(ibpt_device_t *d, int (*fn)(void *), void *user) {
  d->cancel = fn;
  d->cancel_user = user;
}

double ibpt_device_busy_seconds(const ibpt_device_t *d) { return 1e-9 * (double)d->busy_ns; }

void ibpt_device_record_spans(ibpt_device_t *d, ibpt_busy_span_t *spans, size_t cap,
                              size_t *count) {
  d->spans = spans && count ? spans : NULL;
  d->spans_cap = d->spans ? cap : 0;
  d->spans_count = d->spans ? count : NULL;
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
  *buffers = scene +
             d->film_pixels * (2 * (4 * sizeof(float) + sizeof(cl_ulong)) + 1 + sizeof(cl_uint)) +
             d->slots * (4 * sizeof(float) + sizeof(cl_ulong));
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
  size_t ls = local_size(d, k), gsize = round_up(n, ls);
  if (err == CL_SUCCESS) err = clEnqueueNDRangeKernel(d->queue, k, 1, NULL, &gsize, &ls, 0, NULL, NULL);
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
