/*
 * Private to ibpt-daemon: reading and compiling a submission in a child
 * process (import.c). The daemon never parses a scene, a mesh or a bundle
 * in its own address space: it re-executes itself as `ibpt-daemon import`
 * with memory, CPU-time, file-size and file-count limits, no network and
 * (where the kernel has Landlock) no file access outside the job's folder,
 * and reads back the compiled blob, which it validates before use.
 */
#ifndef IBPT_DAEMON_IMPORT_H
#define IBPT_DAEMON_IMPORT_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/base.h"

/* Defaults of the --import-* flags. Memory: assimp holds a mesh several
 * times over while it reads it, and the compiler the triangles, the BVH
 * and the blob, so a 512 MiB mesh file (IBPT_MESH_FILE_MAX) of 16 M
 * triangles (IBPT_SCENE_MAX_TRIANGLES) needs a few GiB. CPU: reading and
 * compiling that takes about half a minute here. Wall clock: under the
 * client's 120 s request timeout, so that it hears the reason. */
#define IMPORT_MEMORY_DEFAULT (4096ull << 20)
#define IMPORT_CPU_DEFAULT 60.0
#define IMPORT_TIMEOUT_DEFAULT 90.0
/* Imports at once (--import-jobs); more wait in a queue of this length,
 * beyond which a submission gets 503. Each holds a thread-pool thread for
 * up to the wall-clock limit, so the pool is sized to keep two free. */
#define IMPORT_JOBS_DEFAULT 2
#define IMPORT_QUEUE_MAX 64

typedef struct {
  uint64_t memory; /* RLIMIT_AS of the child, bytes */
  double cpu_s;    /* RLIMIT_CPU of the child, seconds */
  double timeout_s; /* wall clock, enforced by the parent with SIGKILL */
  uint64_t max_bytes; /* a bundle unpacks to at most this (also RLIMIT_FSIZE) */
  unsigned max_files; /* entries of a bundle */
  /* Bytes of an animation's answer, all frames' blobs together (0: no cap
   * but the memory limit per frame): the daemon holds them all at once,
   * so its --memory-budget bounds them. */
  uint64_t max_answer;
} import_limits_t;

/* How an import ended, for the HTTP status. */
typedef enum {
  IMPORT_OK,       /* blob returned and valid */
  IMPORT_REFUSED,  /* the scene or bundle is wrong: `err` and the reason */
  IMPORT_CRASHED,  /* the child died of a signal */
  IMPORT_CPU,      /* the child ran out of CPU time */
  IMPORT_MEMORY,   /* the child ran out of memory under its cap */
  IMPORT_TIMEOUT,  /* wall clock ran out with CPU time left: the machine is busy */
  IMPORT_BADOUTPUT, /* the child's answer is malformed or its blob invalid */
  IMPORT_INTERNAL  /* the child could not be started */
} import_outcome_t;

typedef struct {
  import_outcome_t outcome;
  int err;          /* IBPT_E* code, 0 on IMPORT_OK */
  ibpt_diag_t diag; /* the reason, for the client */
  void *blob;       /* IMPORT_OK: the compiled scene, malloc'ed, caller frees */
  size_t blob_len;
  char scene_name[128];
  /* import_run_frames with frames: one blob per frame (num_frames of them
   * on IMPORT_OK; blob above stays NULL), malloc'ed, freed with
   * import_result_free(). */
  uint32_t num_frames;
  void **frame_blobs;
  size_t *frame_lens;
} import_result_t;

/* The frames of an animation to compile (docs/scene-format.md): `count`
 * frames from `first`, glTF animations at `fps`. */
typedef struct {
  int32_t first;
  uint32_t count;
  double fps;
} import_frames_t;

/* is_bundle of import_run for a stored job's input/ as an earlier import
 * left it: unpacked, the scene scene.json, else scene.glb, else
 * scene.gltf (store.c recompiles a blob of a version no longer read). */
#define IMPORT_KEPT 3

/* With IBPT_IMPORT_TEST=1, an import child waits while its folder holds a
 * file of this name (a test hook: child_test_hook). */
#define IMPORT_HOLD_NAME "ibpt-import-hold"

/*
 * Runs `ibpt-daemon import` on the job folder `dir`, which holds either
 * scene.json or (is_bundle 1: a tar/zip bundle, 2: a .glb) the upload as
 * .upload, or (IMPORT_KEPT) what an earlier import left; the child unpacks and
 * compiles it with the film size `width` x `height` (0: the scene's) under
 * `lim`. Blocks (a thread-pool thread) until the child ends or is killed
 * at the wall-clock limit. Fills `res`; on IMPORT_OK the blob has passed
 * ibpt_scene_validate(). Returns 0 when res->outcome is IMPORT_OK, else
 * res->err (never 0).
 */
int import_run(const char *dir, int is_bundle, uint32_t width, uint32_t height, const import_limits_t *lim,
               import_result_t *res);

/*
 * import_run() compiling each of `frames` (NULL: a still, as import_run):
 * the child reads the upload once and answers one validated blob per
 * frame, in order (res->frame_blobs), or the first frame's error, which
 * names the frame. Same outcomes otherwise.
 */
int import_run_frames(const char *dir, int is_bundle, uint32_t width, uint32_t height, const import_frames_t *frames,
                      const import_limits_t *lim, import_result_t *res);
/* Frees the blobs an import returned (res->blob and the frames'). */
void import_result_free(import_result_t *res);

/*
 * Kills every import child now running and makes later import_run() calls
 * fail at once ("shutting down"); for SIGTERM. Thread-safe.
 */
void import_stop_all(void);

/*
 * The child: `ibpt-daemon import DIR BUNDLE WIDTH HEIGHT MEMORY CPU
 * MAX_BYTES MAX_FILES FIRST COUNT FPS PARENT`, as import_run_frames() starts it
 * (COUNT 0: a still; PARENT the daemon's pid). Applies its limits and
 * sandbox before reading anything, then writes the answer on standard
 * output. Returns the exit status.
 */
int import_child_main(int argc, char **argv);

#endif
