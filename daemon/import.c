/*
 * Submissions are read and compiled in a child process, never in the
 * daemon: a mesh that crashes assimp (issue 9: a truncated binary PLY of
 * under 200 bytes segfaulted its post-processing) or makes it spin (a few
 * hundred KB held a thread for 40 s) costs that one submission a 4xx and
 * nothing else.
 *
 * The child is the daemon's own binary, re-executed through /proc/self/exe
 * as `ibpt-daemon import ...` with posix_spawn from a thread-pool thread
 * (no fork without exec in a threaded process). Re-executing itself rather
 * than a separate `ibpt-import` program means that the importer is always
 * the very code (and version) of the running daemon, found without a path
 * lookup, even when the installed file is replaced during an upgrade.
 *
 * Before it reads a byte of the submission the child sets its limits
 * (RLIMIT_AS, RLIMIT_CPU, RLIMIT_FSIZE, RLIMIT_NOFILE, RLIMIT_CORE = 0),
 * closes every descriptor but 0-2 (the parent also passes none: closefrom
 * in the spawn), leaves the network (a new network namespace where the
 * kernel allows one, as root or through a user namespace; Landlock's TCP
 * rules; and a seccomp filter that refuses socket(), socketpair(),
 * io_uring and exec in any case), and, where the kernel has Landlock,
 * confines its file access to the job's folder (read and write) and /proc
 * (read). It answers on standard output (a pipe): a header, the reason,
 * the scene's name and the compiled blob. Its standard error goes to
 * DIR/import.log. The parent enforces the wall-clock limit with SIGKILL,
 * maps the way the child ended to an outcome, and validates the blob with
 * ibpt_scene_validate() before anything uses it.
 */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <linux/audit.h>
#include <linux/filter.h>
#include <linux/landlock.h>
#include <linux/seccomp.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "bundle.h"
#include "ibpt/log.h"
#include "ibpt/scene.h"
#include "import.h"

extern char **environ;

/* Sanitizer builds (tests): the sanitizer whose runtime reserves shadow
 * memory before main(), and the variable that holds its options. */
#if defined(__SANITIZE_ADDRESS__)
#define IMPORT_SAN_OPTIONS "ASAN_OPTIONS"
#elif defined(__SANITIZE_THREAD__)
#define IMPORT_SAN_OPTIONS "TSAN_OPTIONS"
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define IMPORT_SAN_OPTIONS "ASAN_OPTIONS"
#elif __has_feature(thread_sanitizer)
#define IMPORT_SAN_OPTIONS "TSAN_OPTIONS"
#endif
#endif

/* The answer's header on the pipe; all fields little-endian host order
 * (the same machine writes and reads it). */
#define IMPORT_MAGIC 0x49504249u /* "IBPI" */
typedef struct {
  uint32_t magic;
  int32_t err;
  uint32_t msg_len, name_len;
  uint64_t blob_len;
} import_answer_t;

/* The upload of a bundle in the job folder, until the child unpacks it. */
#define IMPORT_UPLOAD_NAME ".upload"
/* Descriptors the child may hold: its three, the files it reads and
 * writes one at a time, and what libraries open on the way. */
#define IMPORT_NOFILE 64
/* The child's log and its answer's reason: room beyond the unpacked cap. */
#define IMPORT_LOG_SLACK (1u << 20)

/* ---- the child ---- */

/* Writes n bytes of `p` to fd; 0, or the write's -errno (-EIO for a write
 * that wrote nothing and set none). */
static int write_all(int fd, const void *p, size_t n) {
  const char *c = p;
  while (n > 0) {
    ssize_t w = write(fd, c, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return ibpt_err_from_errno(w < 0 ? errno : EIO);
    c += w;
    n -= (size_t)w;
  }
  return 0;
}

static int answer(int err, const char *msg, const char *name, const void *blob, size_t blob_len) {
  import_answer_t h = {IMPORT_MAGIC, err, (uint32_t)strlen(msg), (uint32_t)strlen(name), blob_len};
  if (write_all(1, &h, sizeof(h)) || write_all(1, msg, h.msg_len) || write_all(1, name, h.name_len) ||
      (blob_len && write_all(1, blob, blob_len)))
    return 1;
  return 0;
}

/* Writes "WHAT: the errno's description" into `why`; returns -errno. */
static int child_why(char *why, size_t cap, const char *what) {
  int e = errno;
  snprintf(why, cap, "%s: %s", what, strerror(e));
  return ibpt_err_from_errno(e);
}

/* Limits first: nothing of the submission has been read yet. 0, or the
 * failed setrlimit's -errno with `why` set. */
static int child_limits(uint64_t memory, double cpu_s, uint64_t max_bytes, char *why, size_t cap) {
  struct rlimit r = {0, 0};
  if (setrlimit(RLIMIT_CORE, &r)) return child_why(why, cap, "RLIMIT_CORE");
  uint64_t as = memory;
#ifdef IMPORT_SAN_OPTIONS
  /* AddressSanitizer and ThreadSanitizer reserve terabytes of shadow
   * before main(): the cap counts from what is mapped now (large
   * allocations are still capped). */
  FILE *f = fopen("/proc/self/statm", "r");
  unsigned long long pages = 0;
  if (f) {
    if (fscanf(f, "%llu", &pages) != 1) pages = 0;
    fclose(f);
  }
  as += pages * (uint64_t)sysconf(_SC_PAGESIZE);
#endif
  r.rlim_cur = r.rlim_max = as;
  if (setrlimit(RLIMIT_AS, &r)) return child_why(why, cap, "RLIMIT_AS");
  /* SIGXCPU at the soft limit, SIGKILL a second later should it be caught. */
  r.rlim_cur = (rlim_t)ceil(cpu_s);
  r.rlim_max = r.rlim_cur + 1;
  if (setrlimit(RLIMIT_CPU, &r)) return child_why(why, cap, "RLIMIT_CPU");
  /* Writes past it fail with EFBIG (SIGXFSZ ignored) instead of killing. */
  signal(SIGXFSZ, SIG_IGN);
  r.rlim_cur = r.rlim_max = max_bytes + IMPORT_LOG_SLACK;
  if (setrlimit(RLIMIT_FSIZE, &r)) return child_why(why, cap, "RLIMIT_FSIZE");
  r.rlim_cur = r.rlim_max = IMPORT_NOFILE;
  if (setrlimit(RLIMIT_NOFILE, &r)) return child_why(why, cap, "RLIMIT_NOFILE");
  return 0;
}

#ifndef LANDLOCK_ACCESS_FS_REFER
#define LANDLOCK_ACCESS_FS_REFER (1ULL << 13)
#endif
#ifndef LANDLOCK_ACCESS_FS_TRUNCATE
#define LANDLOCK_ACCESS_FS_TRUNCATE (1ULL << 14)
#endif

/*
 * Landlock: files only under `dir` (read, write, create) and /proc (read,
 * for the sanitizers' reports); TCP bind and connect nowhere (ABI 4);
 * no abstract Unix sockets and no signals to processes outside (ABI 6).
 * Returns the ABI version used, 0 when the kernel has no Landlock, or the
 * first failed call's -errno.
 */
static int child_landlock(const char *dir) {
  long abi = syscall(SYS_landlock_create_ruleset, NULL, 0, LANDLOCK_CREATE_RULESET_VERSION);
  if (abi < 1) return 0;
  uint64_t read_acc = LANDLOCK_ACCESS_FS_READ_FILE | LANDLOCK_ACCESS_FS_READ_DIR;
  uint64_t fs = read_acc | LANDLOCK_ACCESS_FS_EXECUTE | LANDLOCK_ACCESS_FS_WRITE_FILE |
                LANDLOCK_ACCESS_FS_REMOVE_DIR | LANDLOCK_ACCESS_FS_REMOVE_FILE | LANDLOCK_ACCESS_FS_MAKE_CHAR |
                LANDLOCK_ACCESS_FS_MAKE_DIR | LANDLOCK_ACCESS_FS_MAKE_REG | LANDLOCK_ACCESS_FS_MAKE_SOCK |
                LANDLOCK_ACCESS_FS_MAKE_FIFO | LANDLOCK_ACCESS_FS_MAKE_BLOCK | LANDLOCK_ACCESS_FS_MAKE_SYM;
  if (abi >= 2) fs |= LANDLOCK_ACCESS_FS_REFER;
  if (abi >= 3) fs |= LANDLOCK_ACCESS_FS_TRUNCATE;
  struct {
    uint64_t fs, net, scoped;
  } attr = {fs, 0, 0};
  size_t attr_size = sizeof(uint64_t);
  if (abi >= 4) {
    attr.net = (1ULL << 0) | (1ULL << 1); /* LANDLOCK_ACCESS_NET_BIND_TCP, _CONNECT_TCP */
    attr_size = 2 * sizeof(uint64_t);
  }
  if (abi >= 6) {
    attr.scoped = (1ULL << 0) | (1ULL << 1); /* LANDLOCK_SCOPE_ABSTRACT_UNIX_SOCKET, _SIGNAL */
    attr_size = 3 * sizeof(uint64_t);
  }
  int rs = (int)syscall(SYS_landlock_create_ruleset, &attr, attr_size, 0);
  if (rs < 0) return ibpt_err_from_errno(errno);
  /* In the job folder: read, unpack (files and folders), remove the
   * upload; no links, devices, sockets or fifos. */
  struct landlock_path_beneath_attr pb;
  pb.allowed_access = fs & (read_acc | LANDLOCK_ACCESS_FS_WRITE_FILE | LANDLOCK_ACCESS_FS_MAKE_REG |
                            LANDLOCK_ACCESS_FS_MAKE_DIR | LANDLOCK_ACCESS_FS_REMOVE_FILE |
                            LANDLOCK_ACCESS_FS_REMOVE_DIR | LANDLOCK_ACCESS_FS_TRUNCATE);
  pb.parent_fd = open(dir, O_PATH | O_CLOEXEC);
  int bad = pb.parent_fd < 0 || syscall(SYS_landlock_add_rule, rs, LANDLOCK_RULE_PATH_BENEATH, &pb, 0);
  int e = bad ? errno : 0;
  if (pb.parent_fd >= 0) close(pb.parent_fd);
  pb.allowed_access = read_acc;
  pb.parent_fd = open("/proc", O_PATH | O_CLOEXEC);
  if (pb.parent_fd >= 0) {
    syscall(SYS_landlock_add_rule, rs, LANDLOCK_RULE_PATH_BENEATH, &pb, 0);
    close(pb.parent_fd);
  }
  if (!bad && syscall(SYS_landlock_restrict_self, rs, 0)) {
    bad = 1;
    e = errno;
  }
  close(rs);
  return bad ? ibpt_err_from_errno(e) : (int)abi;
}

#if defined(__x86_64__)
#define IMPORT_AUDIT_ARCH AUDIT_ARCH_X86_64
#elif defined(__aarch64__)
#define IMPORT_AUDIT_ARCH AUDIT_ARCH_AARCH64
#endif

/* seccomp: socket(), socketpair(), io_uring (which can open sockets) and
 * exec fail with EPERM; another architecture's calls are killed. */
static int child_seccomp(void) {
#ifdef IMPORT_AUDIT_ARCH
#define DENY(nr) BPF_JUMP(BPF_JMP | BPF_JEQ | BPF_K, (nr), 0, 1), BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_ERRNO | EPERM)
  struct sock_filter f[] = {
      BPF_STMT(BPF_LD | BPF_W | BPF_ABS, offsetof(struct seccomp_data, arch)),
      BPF_JUMP(BPF_JMP | BPF_JEQ | BPF_K, IMPORT_AUDIT_ARCH, 1, 0),
      BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_KILL_PROCESS),
      BPF_STMT(BPF_LD | BPF_W | BPF_ABS, offsetof(struct seccomp_data, nr)),
#ifdef __x86_64__
      /* x32 numbers alias the 64-bit ones with bit 30 set. */
      BPF_JUMP(BPF_JMP | BPF_JGE | BPF_K, 0x40000000u, 0, 1),
      BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_KILL_PROCESS),
#endif
      DENY(SYS_socket),
      DENY(SYS_socketpair),
      DENY(SYS_io_uring_setup),
      DENY(SYS_execve),
      DENY(SYS_execveat),
      BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_ALLOW),
  };
#undef DENY
  struct sock_fprog prog = {(unsigned short)(sizeof(f) / sizeof(f[0])), f};
  return prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, &prog);
#else
  return 0;
#endif
}

/* Leaves the network and the file system but the job's folder; the
 * seccomp filter is required, the namespace and Landlock are used where
 * the kernel allows them. 0, or the failed call's -errno with `why` set. */
static int child_sandbox(const char *dir, char *why, size_t cap) {
  if (unshare(CLONE_NEWNET) != 0) (void)unshare(CLONE_NEWUSER | CLONE_NEWNET);
  if (prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0)) return child_why(why, cap, "no_new_privs");
  int rc = child_landlock(dir);
  if (rc < 0) {
    errno = ibpt_err_errno(rc);
    return child_why(why, cap, "landlock");
  }
  if (child_seccomp()) return child_why(why, cap, "seccomp");
  return 0;
}

/*
 * A test hook, honoured by the child alone and only when the daemon runs
 * with IBPT_IMPORT_TEST=1 in its environment: an upload that contains
 * "ibpt-import-test:WHAT" makes the child, after its limits and sandbox
 * are in place, do WHAT: "crash" (SIGSEGV), "spin" (CPU forever), "sleep"
 * (wall clock forever), "hog" (touch memory until the cap refuses),
 * "socket" and "escape" (try the network, and files outside the job
 * folder, and answer what happened), "forge" (answer a bogus blob).
 * Returns 1 when it answered.
 */
static int child_test_hook(int is_bundle, uint64_t memory) {
  const char *env = getenv("IBPT_IMPORT_TEST");
  if (!env || strcmp(env, "1")) return 0;
  ibpt_buf_t up = {NULL, 0};
  if (ibpt_file_read(is_bundle ? IMPORT_UPLOAD_NAME : "scene.json", 1 << 20, &up, NULL) != 0) return 0;
  char t[16] = "";
  const char *m = memmem(up.base, up.len, "ibpt-import-test:", 17);
  if (m) sscanf(m + 17, "%15[a-z]", t);
  free(up.base);
  if (!strcmp(t, "crash")) raise(SIGSEGV);
  if (!strcmp(t, "spin"))
    for (volatile uint64_t i = 0;; i++) {
    }
  if (!strcmp(t, "sleep"))
    for (;;) pause();
  char msg[256];
  if (!strcmp(t, "hog")) {
    /* 64 MiB blocks, each page touched (so the memory is really used),
     * up to twice the cap: a cap that does not hold ends with an answer
     * that says so instead of taking the machine. One store per page, not
     * a memset: under ThreadSanitizer on a loaded machine a memset of
     * 512 MiB ran into the 3 s CPU limit before the memory cap (CI's TSan
     * stage), so the test saw the wrong limit. */
    long page = sysconf(_SC_PAGESIZE);
    if (page <= 0) page = 4096;
    for (uint64_t got = 0; got <= 2 * memory; got += 64u << 20) {
      volatile char *p = malloc(64u << 20);
      if (!p) return answer(IBPT_ENOMEM, "out of memory", "", NULL, 0), 1;
      for (size_t o = 0; o < (64u << 20); o += (size_t)page) p[o] = 1;
    }
    return answer(IBPT_EINVAL, "test hook: twice the memory cap allocated: it does not hold", "", NULL, 0), 1;
  }
  if (!strcmp(t, "socket")) {
    int s = socket(AF_INET, SOCK_STREAM, 0);
    snprintf(msg, sizeof(msg), "test hook: socket %s", s >= 0 ? "opened" : strerror(errno));
    return answer(IBPT_EINVAL, msg, "", NULL, 0), 1;
  }
  if (!strcmp(t, "forge")) {
    static const char bogus[256] = "IBPS";
    return answer(0, "", "forged", bogus, sizeof(bogus)), 1;
  }
  if (!strcmp(t, "escape")) {
    int fd = open("/tmp/ibpt-import-escape", O_WRONLY | O_CREAT | O_TRUNC, 0600);
    int rd = open("/etc/hostname", O_RDONLY);
    snprintf(msg, sizeof(msg), "test hook: write outside %s, read outside %s", fd >= 0 ? "opened" : "refused",
             rd >= 0 ? "opened" : "refused");
    if (fd >= 0) unlink("/tmp/ibpt-import-escape");
    return answer(IBPT_EINVAL, msg, "", NULL, 0), 1;
  }
  return 0;
}

/* Reads, unpacks and compiles (each of `count` frames from `first` at
 * `fps`, when count > 0: one answer record per frame, stopping at the
 * first error, which names its frame); answers with the blob or the reason. */
static int child_import(int is_bundle, uint32_t width, uint32_t height, uint64_t max_bytes, unsigned max_files,
                        int32_t first, uint32_t count, double fps) {
  ibpt_diag_t diag = {{0}};
  int err = 0;
  const char *scene = "scene.json";
  if (is_bundle == IMPORT_KEPT) {
    /* A stored job's input as an earlier import left it (unpacked). */
    if (access(scene, F_OK) != 0) scene = access("scene.glb", F_OK) == 0 ? "scene.glb" : "scene.gltf";
    if (access(scene, F_OK) != 0)
      return answer(IBPT_ENOTFOUND, "the kept input has no scene.json (or scene.glb, scene.gltf)", "", NULL, 0);
  } else if (is_bundle == 2) {
    /* A .glb body (model/gltf-binary): the model is the scene. */
    scene = "scene.glb";
    if (rename(IMPORT_UPLOAD_NAME, scene) != 0)
      return answer(IBPT_EIO, "cannot rename the upload to scene.glb", "", NULL, 0);
  } else if (is_bundle) {
    ibpt_buf_t up = {NULL, 0};
    err = ibpt_file_read(IMPORT_UPLOAD_NAME, max_bytes, &up, &diag);
    if (!err) {
      unlink(IMPORT_UPLOAD_NAME);
      err = bundle_extract(up.base, up.len, ".", max_bytes, max_files, &diag);
      free(up.base);
    }
    /* The scene: scene.json, else a glTF model as the scene itself. */
    if (!err && access(scene, F_OK) != 0) scene = access("scene.glb", F_OK) == 0 ? "scene.glb" : "scene.gltf";
    if (!err && access(scene, F_OK) != 0)
      err = ibpt_diag_set(&diag, IBPT_EPARSE, "bundle: no scene.json (or scene.glb, scene.gltf) at its top level");
    if (err) return answer(err, diag.msg, "", NULL, 0);
  }
  int rc = 0;
  for (uint32_t k = 0; k < (count ? count : 1) && rc == 0; k++) {
    ibpt_buf_t blob = {NULL, 0};
    char name[128] = "";
    ibpt_scene_frame_t fr = {(int32_t)(first + (int64_t)k), fps};
    err = ibpt_scene_compile_frame(scene, count ? &fr : NULL, width, height, &blob, name, sizeof(name), &diag);
    /* assimp turns a failed allocation into an error string. */
    if (err && strstr(diag.msg, "bad_alloc")) err = IBPT_ENOMEM;
    char msg[sizeof(diag.msg) + 32];
    if (err && count) snprintf(msg, sizeof(msg), "frame %ld: %s", (long)fr.frame, diag.msg);
    else snprintf(msg, sizeof(msg), "%s", err ? diag.msg : "");
    msg[sizeof(diag.msg) - 1] = '\0'; /* the parent takes a reason of fewer bytes */
    rc = answer(err, msg, err ? "" : name, blob.base, err ? 0 : blob.len);
    free(blob.base);
    if (err) break;
  }
  return rc;
}

int import_child_main(int argc, char **argv) {
  if (argc != 14) {
    fprintf(stderr, "ibpt-daemon import: internal subcommand of the daemon\n");
    return 2;
  }
  const char *dir = argv[2];
  int is_bundle = atoi(argv[3]);
  uint32_t width = (uint32_t)strtoul(argv[4], NULL, 10), height = (uint32_t)strtoul(argv[5], NULL, 10);
  uint64_t memory = strtoull(argv[6], NULL, 10), max_bytes = strtoull(argv[8], NULL, 10);
  double cpu_s = strtod(argv[7], NULL);
  unsigned max_files = (unsigned)strtoul(argv[9], NULL, 10);
  int32_t first = (int32_t)strtol(argv[10], NULL, 10);
  uint32_t count = (uint32_t)strtoul(argv[11], NULL, 10);
  double fps = strtod(argv[12], NULL);
  char why[256];
  /* Dies with the daemon (the thread that started it is a pool thread,
   * which lives as long as the daemon), even after kill -9. */
  /* The daemon's pid comes from the daemon: one read here could already
   * see the reaper, when the daemon died between the spawn and this line
   * (a slow start, under a sanitizer), and the child would outlive it. */
  pid_t parent = (pid_t)strtol(argv[13], NULL, 10);
  prctl(PR_SET_PDEATHSIG, SIGKILL);
  if (getppid() != parent) return 1;
  /* Nothing but 0-2 survives, whatever the parent leaked. */
  if (syscall(SYS_close_range, 3u, ~0u, 0u) != 0)
    for (int fd = 3; fd < IMPORT_NOFILE * 16; fd++) close(fd);
  if (child_limits(memory, cpu_s, max_bytes, why, sizeof(why)) || child_sandbox(dir, why, sizeof(why)) ||
      chdir(dir) != 0) {
    char msg[400];
    snprintf(msg, sizeof(msg), "import sandbox: %s", why);
    fprintf(stderr, "ibpt-daemon import: %s\n", msg);
    return answer(IBPT_EIO, msg, "", NULL, 0) ? 1 : 3;
  }
  if (child_test_hook(is_bundle, memory)) return 0;
  return child_import(is_bundle, width, height, max_bytes, max_files, first, count, fps);
}

/* ---- the parent ---- */

/* Children running, so that a shutdown can end them at once instead of
 * waiting for their limits; as many as --import-jobs allows. */
#define IMPORT_CHILDREN_MAX 64
static pthread_mutex_t g_children_lock = PTHREAD_MUTEX_INITIALIZER;
static pid_t g_children[IMPORT_CHILDREN_MAX];
static int g_stopping;

/* Adds (add) or removes a child; adding fails once the daemon stops. */
static int children_update(pid_t pid, int add) {
  int ok = 0;
  pthread_mutex_lock(&g_children_lock);
  for (int i = 0; i < IMPORT_CHILDREN_MAX; i++)
    if (g_children[i] == (add ? 0 : pid)) {
      if (add && g_stopping) break;
      g_children[i] = add ? pid : 0;
      ok = 1;
      break;
    }
  pthread_mutex_unlock(&g_children_lock);
  return ok;
}

void import_stop_all(void) {
  pthread_mutex_lock(&g_children_lock);
  g_stopping = 1;
  for (int i = 0; i < IMPORT_CHILDREN_MAX; i++)
    if (g_children[i] > 0) kill(g_children[i], SIGKILL);
  pthread_mutex_unlock(&g_children_lock);
}

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* Reads the child's answer until EOF, the wall-clock deadline or `cap`
 * bytes; returns 0, 1 (deadline) or 2 (too long or a read error). */
static int read_answer(int fd, double deadline, size_t cap, ibpt_buf_t *out) {
  size_t size = 1 << 16;
  out->base = malloc(size);
  out->len = 0;
  if (!out->base) return 2;
  for (;;) {
    double left = deadline - now_s();
    if (left <= 0) return 1;
    struct pollfd p = {fd, POLLIN, 0};
    int n = poll(&p, 1, (int)fmin(left * 1000.0 + 1, 1000.0));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return 2;
    if (n == 0) continue;
    if (out->len == size) {
      if (size >= cap) return 2;
      size_t ns = size * 2 > cap ? cap : size * 2;
      char *nb = realloc(out->base, ns);
      if (!nb) return 2;
      out->base = nb;
      size = ns;
    }
    ssize_t r = read(fd, out->base + out->len, size - out->len);
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) return 2;
    if (r == 0) return 0;
    out->len += (size_t)r;
  }
}

static int result_set(import_result_t *res, import_outcome_t o, int err, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int result_set(import_result_t *res, import_outcome_t o, int err, const char *fmt, ...) {
  res->outcome = o;
  res->err = err;
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(res->diag.msg, sizeof(res->diag.msg), fmt, ap);
  va_end(ap);
  return err;
}

/* Parses the record at `*off` of an answer (the last one when `last`):
 * the blob is copied out and validated; `*off` moves past it. */
static int answer_parse_one(const ibpt_buf_t *a, size_t *off, int last, import_result_t *res,
                            const import_limits_t *lim, void **blob_out, size_t *len_out) {
  import_answer_t h;
  if (a->len - *off < sizeof(h))
    return result_set(res, IMPORT_BADOUTPUT, IBPT_EFORMAT, "the importer's answer is cut short (%zu bytes)",
                      a->len);
  memcpy(&h, a->base + *off, sizeof(h));
  uint64_t rec = sizeof(h) + (uint64_t)h.msg_len + h.name_len + h.blob_len;
  if (h.magic != IMPORT_MAGIC || h.msg_len >= sizeof(res->diag.msg) || h.name_len >= sizeof(res->scene_name) ||
      rec > (uint64_t)(a->len - *off) || (last && rec != (uint64_t)(a->len - *off)))
    return result_set(res, IMPORT_BADOUTPUT, IBPT_EFORMAT, "the importer's answer is malformed");
  const char *msg = a->base + *off + sizeof(h), *name = msg + h.msg_len;
  *off += (size_t)rec;
  if (h.err != 0 && *off != a->len)
    return result_set(res, IMPORT_BADOUTPUT, IBPT_EFORMAT, "the importer's answer is malformed");
  if (h.err != 0) {
    if (h.err == IBPT_ENOMEM)
      return result_set(res, IMPORT_MEMORY, IBPT_ENOMEM,
                        "the import exceeded its memory cap of %llu MiB (--import-memory)",
                        (unsigned long long)(lim->memory >> 20));
    if (h.err <= IBPT_ERRNO_BASE_ || h.err >= IBPT_ERRNO_END_ || h.blob_len)
      return result_set(res, IMPORT_BADOUTPUT, IBPT_EFORMAT, "the importer's answer is malformed");
    return result_set(res, IMPORT_REFUSED, h.err, "%.*s", (int)h.msg_len, msg);
  }
  memcpy(res->scene_name, name, h.name_len);
  res->scene_name[h.name_len] = '\0';
  /* Copied first: validation wants the blob aligned as malloc aligns. */
  void *blob = malloc(h.blob_len ? h.blob_len : 1);
  if (!blob) return result_set(res, IMPORT_INTERNAL, IBPT_ENOMEM, "out of memory");
  memcpy(blob, name + h.name_len, h.blob_len);
  ibpt_diag_t vd = {{0}};
  if (ibpt_scene_validate(blob, (size_t)h.blob_len, &vd) != 0) {
    free(blob);
    return result_set(res, IMPORT_BADOUTPUT, IBPT_EFORMAT, "the importer's compiled scene is invalid: %s", vd.msg);
  }
  *blob_out = blob;
  *len_out = h.blob_len;
  res->outcome = IMPORT_OK;
  res->err = 0;
  return 0;
}

/* Parses a complete answer: one record (a still), or one per frame asked
 * for, of which only the last may be an error (the child stops there). */
static int answer_parse(const ibpt_buf_t *a, import_result_t *res, const import_limits_t *lim, uint32_t frames) {
  size_t off = 0;
  if (frames == 0) return answer_parse_one(a, &off, 1, res, lim, &res->blob, &res->blob_len);
  res->frame_blobs = calloc(frames, sizeof(void *));
  res->frame_lens = calloc(frames, sizeof(size_t));
  if (!res->frame_blobs || !res->frame_lens) return result_set(res, IMPORT_INTERNAL, IBPT_ENOMEM, "out of memory");
  for (uint32_t k = 0; k < frames; k++) {
    int err = answer_parse_one(a, &off, k + 1 == frames, res, lim, &res->frame_blobs[k], &res->frame_lens[k]);
    if (err) {
      import_result_free(res);
      return err;
    }
    res->num_frames = k + 1;
  }
  return 0;
}

void import_result_free(import_result_t *res) {
  for (uint32_t k = 0; res->frame_blobs && k < res->num_frames; k++) free(res->frame_blobs[k]);
  free(res->frame_blobs);
  free(res->frame_lens);
  res->frame_blobs = NULL;
  res->frame_lens = NULL;
  res->num_frames = 0;
  free(res->blob);
  res->blob = NULL;
}

/* The child's environment: the daemon's, and in AddressSanitizer and
 * ThreadSanitizer builds malloc returning NULL at the cap like libc's
 * (instead of a report) and a deadly signal ending in abort() (instead of
 * the sanitizer's exit code), so that a crash still reads as one. */
static char **child_env(char *asan_buf, size_t cap) {
#ifdef IMPORT_SAN_OPTIONS
  size_t n = 0;
  while (environ[n]) n++;
  char **env = calloc(n + 2, sizeof(char *));
  if (!env) return NULL;
  size_t k = 0, name_len = strlen(IMPORT_SAN_OPTIONS);
  const char *old = getenv(IMPORT_SAN_OPTIONS);
  snprintf(asan_buf, cap, IMPORT_SAN_OPTIONS "=%s%sallocator_may_return_null=1:abort_on_error=1", old ? old : "",
           old && *old ? ":" : "");
  for (size_t i = 0; i < n; i++)
    if (strncmp(environ[i], IMPORT_SAN_OPTIONS "=", name_len + 1)) env[k++] = environ[i];
  env[k++] = asan_buf;
  return env;
#else
  (void)asan_buf, (void)cap;
  return environ;
#endif
}

int import_run(const char *dir, int is_bundle, uint32_t width, uint32_t height, const import_limits_t *lim,
               import_result_t *res) {
  return import_run_frames(dir, is_bundle, width, height, NULL, lim, res);
}

int import_run_frames(const char *dir, int is_bundle, uint32_t width, uint32_t height, const import_frames_t *frames,
                      const import_limits_t *lim, import_result_t *res) {
  memset(res, 0, sizeof(*res));
  uint32_t nframes = frames ? frames->count : 0;
  char a_first[16], a_count[16], a_fps[32], a_parent[24];
  snprintf(a_parent, sizeof(a_parent), "%ld", (long)getpid());
  snprintf(a_first, sizeof(a_first), "%ld", frames ? (long)frames->first : 0L);
  snprintf(a_count, sizeof(a_count), "%u", nframes);
  snprintf(a_fps, sizeof(a_fps), "%.17g", frames ? frames->fps : 0.0);
  char a_w[16], a_h[16], a_mem[24], a_cpu[24], a_bytes[24], a_files[16], log[1100], asan[2048];
  snprintf(a_w, sizeof(a_w), "%u", width);
  snprintf(a_h, sizeof(a_h), "%u", height);
  snprintf(a_mem, sizeof(a_mem), "%llu", (unsigned long long)lim->memory);
  snprintf(a_cpu, sizeof(a_cpu), "%.3f", lim->cpu_s);
  snprintf(a_bytes, sizeof(a_bytes), "%llu", (unsigned long long)lim->max_bytes);
  snprintf(a_files, sizeof(a_files), "%u", lim->max_files);
  snprintf(log, sizeof(log), "%s/import.log", dir);
  char *argv[] = {"ibpt-daemon", "import", (char *)dir, is_bundle == IMPORT_KEPT ? "3" : is_bundle == 2 ? "2" : is_bundle ? "1" : "0", a_w, a_h, a_mem, a_cpu, a_bytes, a_files,
                  a_first, a_count, a_fps, a_parent, NULL};
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0)
    return result_set(res, IMPORT_INTERNAL, IBPT_EIO, "cannot start the importer: pipe: %s", strerror(errno));
  posix_spawn_file_actions_t fa;
  posix_spawnattr_t at;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&fa, fds[1], 1);
  posix_spawn_file_actions_addopen(&fa, 2, log, O_WRONLY | O_CREAT | O_TRUNC, 0600);
  posix_spawn_file_actions_addclosefrom_np(&fa, 3);
  posix_spawnattr_init(&at);
  sigset_t none, def;
  sigemptyset(&none);
  sigemptyset(&def);
  int defaults[] = {SIGPIPE, SIGXCPU, SIGXFSZ, SIGINT, SIGTERM, SIGHUP, SIGCHLD, SIGSEGV, SIGABRT};
  for (size_t i = 0; i < sizeof(defaults) / sizeof(defaults[0]); i++) sigaddset(&def, defaults[i]);
  posix_spawnattr_setsigmask(&at, &none);
  posix_spawnattr_setsigdefault(&at, &def);
  posix_spawnattr_setflags(&at, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  char **env = child_env(asan, sizeof(asan));
  pid_t pid = -1;
  int rc = env ? posix_spawn(&pid, "/proc/self/exe", &fa, &at, argv, env) : ENOMEM;
  if (env != environ) free(env);
  posix_spawn_file_actions_destroy(&fa);
  posix_spawnattr_destroy(&at);
  close(fds[1]);
  if (rc != 0) {
    close(fds[0]);
    return result_set(res, IMPORT_INTERNAL, IBPT_EIO, "cannot start the importer: %s", strerror(rc));
  }
  double start = now_s();
  ibpt_buf_t out = {NULL, 0};
  /* The answer holds at most what the child could allocate, per frame. */
  size_t cap = (size_t)(lim->memory + (1u << 20)) * (nframes ? nframes : 1);
  if (nframes && lim->max_answer && cap > lim->max_answer + (1u << 20)) cap = (size_t)lim->max_answer + (1u << 20);
  /* Registered until it is reaped below (a zombie keeps its pid). */
  int rr = children_update(pid, 1) ? read_answer(fds[0], start + lim->timeout_s, cap, &out) : 3;
  if (rr != 0) kill(pid, SIGKILL);
  children_update(pid, 0);
  close(fds[0]);
  int status = 0;
  struct rusage ru;
  memset(&ru, 0, sizeof(ru));
  while (wait4(pid, &status, 0, &ru) < 0 && errno == EINTR) {
  }
  double cpu = (double)ru.ru_utime.tv_sec + ru.ru_utime.tv_usec * 1e-6 + (double)ru.ru_stime.tv_sec +
               ru.ru_stime.tv_usec * 1e-6;
  double wall = now_s() - start;
  uint64_t peak = (uint64_t)ru.ru_maxrss << 10;
  int cpu_out = cpu >= lim->cpu_s * 0.95;
  int stopping;
  pthread_mutex_lock(&g_children_lock);
  stopping = g_stopping;
  pthread_mutex_unlock(&g_children_lock);
  if (stopping && (rr != 0 || WIFSIGNALED(status))) {
    result_set(res, IMPORT_TIMEOUT, IBPT_EINTR, "the daemon is shutting down");
  } else if (rr == 1 && !cpu_out) {
    result_set(res, IMPORT_TIMEOUT, IBPT_EINTR,
               "the import did not finish within %g s (--import-timeout) and had used only %.1f s of CPU: the "
               "daemon is busy, try again later",
               lim->timeout_s, cpu);
  } else if ((WIFSIGNALED(status) && (WTERMSIG(status) == SIGXCPU || (WTERMSIG(status) == SIGKILL && cpu_out))) ||
             (rr == 1 && cpu_out)) {
    result_set(res, IMPORT_CPU, IBPT_EINTR,
               "the import exceeded its CPU-time limit of %g s (--import-cpu) on this submission", lim->cpu_s);
  } else if (rr == 2) {
    result_set(res, IMPORT_BADOUTPUT, IBPT_EFORMAT, "the importer's answer is longer than %zu bytes or unreadable",
               cap);
  } else if (WIFSIGNALED(status)) {
    int sig = WTERMSIG(status);
    if (peak >= lim->memory / 10 * 9)
      result_set(res, IMPORT_MEMORY, IBPT_ENOMEM,
                 "the import exceeded its memory cap of %llu MiB (--import-memory) and was killed by signal %d",
                 (unsigned long long)(lim->memory >> 20), sig);
    else
      result_set(res, IMPORT_CRASHED, IBPT_EFORMAT,
                 "the scene and mesh importer crashed on this submission (signal %d, %s); the daemon is unaffected",
                 sig, strsignal(sig));
  } else {
    answer_parse(&out, res, lim, nframes);
    if (res->outcome == IMPORT_BADOUTPUT && WIFEXITED(status) && WEXITSTATUS(status) != 0)
      result_set(res, IMPORT_CRASHED, IBPT_EFORMAT,
                 "the scene and mesh importer failed on this submission (exit status %d); the daemon is unaffected",
                 WEXITSTATUS(status));
  }
  free(out.base);
  if (res->outcome != IMPORT_OK && res->outcome != IMPORT_REFUSED)
    ibpt_log_line(
        IBPT_LOG_ERROR, NULL,
        "ibpt-daemon: import of %s: %s (%.1f s wall, %.1f s CPU, %llu MiB peak; log in %s)\n", dir,
        res->diag.msg, wall, cpu, (unsigned long long)(peak >> 20), log);
  return res->outcome == IMPORT_OK ? 0 : (res->err ? res->err : IBPT_EFORMAT);
}
