/*
 * The one-of-each definitions of base/error.c: the error table (names,
 * messages, the HTTP status every daemon route answers for a code), errno
 * pass-through (the code and the message carry the errno, across threads,
 * from the file helpers too), and the technique names (the renderer, the
 * wire protocol, the daemon and the client parse and print through them).
 */
#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "ibpt/base.h"
#include "ibpt/opts.h"
#include "test_util.h"

static void test_techniques(void) {
  static const char *const want[] = {"pt", "lt", "ibpt"};
  ASSERT_EQ_INT(IBPT_TECHNIQUE_COUNT, 3);
  for (int t = 0; t < IBPT_TECHNIQUE_COUNT; t++) {
    ASSERT_STR_EQ(ibpt_technique_name(t), want[t]);
    ibpt_technique_t got = IBPT_TECHNIQUE_COUNT;
    ASSERT_EQ_INT(ibpt_technique_parse(want[t], &got), 0);
    ASSERT_EQ_INT(got, t);
  }
  /* The wire's and the checkpoints' numbers. */
  ASSERT_EQ_INT(IBPT_TECHNIQUE_PT, 0);
  ASSERT_EQ_INT(IBPT_TECHNIQUE_LT, 1);
  ASSERT_EQ_INT(IBPT_TECHNIQUE_IBPT, 2);
  ASSERT_STR_EQ(ibpt_technique_name(-1), "?");
  ASSERT_STR_EQ(ibpt_technique_name(3), "?");
  static const char *const bad[] = {"", "PT", "pt ", " pt", "ib", "ibpt2", "bdpt", "l"};
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    ibpt_technique_t got = IBPT_TECHNIQUE_LT;
    ASSERT_EQ_INT(ibpt_technique_parse(bad[i], &got), IBPT_EINVAL);
    ASSERT_EQ_INT(got, IBPT_TECHNIQUE_LT); /* untouched */
  }
  ibpt_technique_t got = IBPT_TECHNIQUE_LT;
  ASSERT_EQ_INT(ibpt_technique_parse(NULL, &got), IBPT_EINVAL);
}

/* The statuses the daemon's routes answer (docs/http-api.md,
 * tests/test_daemon_http.c's table): one row per code. */
static void test_http_table(void) {
  static const struct {
    int err, status;
  } want[] = {
      {0, 200},
      {IBPT_EINVAL, 400},      {IBPT_EPARSE, 400},   {IBPT_ESCENE, 400},     {IBPT_EFORMAT, 400},
      {IBPT_EPROTO, 400},      {IBPT_EAUTH, 401},    {IBPT_EPERM, 403},      {IBPT_ENOTFOUND, 404},
      {IBPT_EMETHOD, 405},     {IBPT_ESTATE, 409},   {IBPT_ECANCELLED, 409}, {IBPT_ETOOBIG, 413},
      {IBPT_ETOOLONG, 414},    {IBPT_EMEDIA, 415},   {IBPT_EIMPORT, 422},    {IBPT_ERATE, 429},
      {IBPT_EIO, 500},         {IBPT_ECL, 500},      {IBPT_ENODEV, 500},     {IBPT_EBUILD, 500},
      {IBPT_EIMAGE, 500},      {IBPT_EINTR, 500},    {IBPT_ENOMEM, 503},     {IBPT_ELIMIT, 503},
      {IBPT_ENOSPC, 507},
      /* passed-through errnos by their class */
      {-ENOSPC, 507},          {-EDQUOT, 507},       {-EFBIG, 507},          {-ENOMEM, 503},
      {-ENOENT, 500},          {-EACCES, 500},       {-EIO, 500},
      /* not a code */
      {-5000, 500},            {IBPT_ERRNO_END_, 500}, {7, 500},
  };
  for (size_t i = 0; i < sizeof(want) / sizeof(want[0]); i++) {
    if (ibpt_err_http_status(want[i].err) != want[i].status)
      fprintf(stderr, "code %d (%s): status %d, want %d\n", want[i].err, ibpt_err_name(want[i].err),
              ibpt_err_http_status(want[i].err), want[i].status);
    ASSERT_EQ_INT(ibpt_err_http_status(want[i].err), want[i].status);
  }
  /* Every code of the table: a name, a message and an error status, all
   * distinct names, and no code inside the errno range. */
  int n = 0;
  for (int e = IBPT_ERRNO_BASE_ + 1; e < IBPT_ERRNO_END_; e++, n++) {
    ASSERT(e < -IBPT_ERR_SYS_MAX);
    ASSERT(strcmp(ibpt_err_name(e), "UNKNOWN") != 0 && strcmp(ibpt_err_name(e), "ERRNO") != 0);
    ASSERT(strcmp(ibpt_strerror(e), "unknown error") != 0);
    int st = ibpt_err_http_status(e);
    ASSERT(st >= 400 && st <= 599);
    ASSERT_EQ_INT(ibpt_err_errno(e), 0);
    ASSERT_EQ_INT(ibpt_err_class(e), e);
    for (int f = IBPT_ERRNO_BASE_ + 1; f < e; f++) ASSERT(strcmp(ibpt_err_name(e), ibpt_err_name(f)) != 0);
  }
  ASSERT_EQ_INT(n, 25);
  ASSERT_STR_EQ(ibpt_err_name(IBPT_EAUTH), "AUTH");
  ASSERT_STR_EQ(ibpt_err_name(IBPT_ECANCELLED), "CANCELLED");
  ASSERT_STR_EQ(ibpt_err_name(0), "OK");
  ASSERT_STR_EQ(ibpt_err_name(-ENOENT), "ERRNO");
  ASSERT_STR_EQ(ibpt_err_name(-5000), "UNKNOWN");
  ASSERT_STR_EQ(ibpt_strerror(IBPT_ENOTFOUND), "no such object");
  ASSERT_STR_EQ(ibpt_strerror(0), "success");
  ASSERT_STR_EQ(ibpt_strerror(-5000), "unknown error");
}

/* A write on another thread (as the daemon's pool does): its errno comes
 * back in the code, whatever errno the caller's thread has meanwhile. */
typedef struct {
  const char *path;
  int rc;
} write_job_t;

static void *write_thread(void *arg) {
  write_job_t *w = arg;
  w->rc = ibpt_file_write_atomic(w->path, "x", 1);
  errno = 0; /* what a pool thread's next call would do to it */
  return NULL;
}

static void test_errno_pass_through(void) {
  /* The code is -errno; the class and status follow it. */
  ASSERT_EQ_INT(ibpt_err_from_errno(ENOENT), -ENOENT);
  ASSERT_EQ_INT(ibpt_err_errno(-ENOENT), ENOENT);
  ASSERT_EQ_INT(ibpt_err_class(-ENOENT), IBPT_EIO);
  ASSERT_EQ_INT(ibpt_err_class(-ENOSPC), IBPT_ENOSPC);
  ASSERT_EQ_INT(ibpt_err_class(-ENOMEM), IBPT_ENOMEM);
  ASSERT_EQ_INT(ibpt_err_from_errno(0), IBPT_EIO); /* no errno: no pass-through */
  ASSERT_EQ_INT(ibpt_err_from_errno(-3), IBPT_EIO);
  ASSERT_STR_EQ(ibpt_strerror(-ENOENT), "No such file or directory");
  ASSERT_STR_EQ(ibpt_strerror(-ENOSPC), "No space left on device");
  /* The message says so. */
  ibpt_diag_t diag = {{0}};
  int err = ibpt_diag_errno(&diag, EACCES, "cannot write %s", "/x/y");
  ASSERT_EQ_INT(err, -EACCES);
  ASSERT_STR_EQ(diag.msg, "cannot write /x/y: Permission denied (errno 13)");
  ASSERT_EQ_INT(ibpt_diag_errno(NULL, ENOSPC, "x"), -ENOSPC);
  /* A long reason keeps its errno when there is room and never overflows. */
  char longpath[600];
  memset(longpath, 'a', sizeof(longpath) - 1);
  longpath[sizeof(longpath) - 1] = '\0';
  ASSERT_EQ_INT(ibpt_diag_errno(&diag, ENOENT, "cannot write %s", longpath), -ENOENT);
  ASSERT_EQ_INT((int)strlen(diag.msg), (int)sizeof(diag.msg) - 1);

  /* The file helpers return the failing call's -errno. */
  char dir[] = "/tmp/ibpt-test-base-XXXXXX";
  ASSERT(mkdtemp(dir) != NULL);
  char path[256], file[256];
  snprintf(file, sizeof(file), "%s/file", dir);
  ASSERT_EQ_INT(ibpt_file_write_atomic(file, "x", 1), 0);
  snprintf(path, sizeof(path), "%s/file/sub", dir); /* below a file */
  ASSERT_EQ_INT(ibpt_mkdir_p(path), -ENOTDIR);
  snprintf(path, sizeof(path), "%s/missing/file", dir);
  write_job_t w = {path, 0};
  pthread_t th;
  ASSERT_EQ_INT(pthread_create(&th, NULL, write_thread, &w), 0);
  ASSERT_EQ_INT(pthread_join(th, NULL), 0);
  ASSERT_EQ_INT(w.rc, -ENOENT);
  ASSERT_EQ_INT(ibpt_err_http_status(w.rc), 500);
  /* Paths the helpers cannot hold: a code of their own, nothing written. */
  char huge[2048];
  memset(huge, 'b', sizeof(huge) - 1);
  huge[sizeof(huge) - 1] = '\0';
  ASSERT_EQ_INT(ibpt_mkdir_p(huge), IBPT_ETOOLONG);
  ASSERT_EQ_INT(ibpt_file_write_atomic(huge, "x", 1), IBPT_ETOOLONG);
  ASSERT_EQ_INT(ibpt_err_http_status(IBPT_ETOOLONG), 414);
  ASSERT_EQ_INT(unlink(file), 0);
  ASSERT_EQ_INT(rmdir(dir), 0);
}

/* The digest's text form: exactly 64 lowercase hex digits. */
static void test_sha256_text(void) {
  ibpt_sha256_t h, back;
  for (int i = 0; i < IBPT_SHA256_LEN; i++) h.b[i] = (uint8_t)(i * 37 + 5);
  char hex[IBPT_SHA256_HEX_LEN];
  ibpt_sha256_to_hex(&h, hex);
  ASSERT_EQ_INT((int)strlen(hex), 64);
  ASSERT_STR_EQ(hex, "052a4f7499bee3082d52779cc1e60b30557a9fc4e90e33587da2c7ec11365b80");
  ASSERT_EQ_INT(ibpt_sha256_from_hex(hex, &back), 0);
  ASSERT(ibpt_sha256_equal(&h, &back));
  ASSERT(ibpt_sha256_hex_valid(hex));
  back.b[31] ^= 1;
  ASSERT(!ibpt_sha256_equal(&h, &back));
  char bad[80];
  static const int cut[] = {0, 1, 63};
  for (size_t i = 0; i < sizeof(cut) / sizeof(cut[0]); i++) { /* too short */
    memcpy(bad, hex, (size_t)cut[i]);
    bad[cut[i]] = '\0';
    ASSERT_EQ_INT(ibpt_sha256_from_hex(bad, &back), IBPT_EINVAL);
  }
  snprintf(bad, sizeof(bad), "%s0", hex); /* too long */
  ASSERT_EQ_INT(ibpt_sha256_from_hex(bad, &back), IBPT_EINVAL);
  static const char subst[] = {'A', 'F', 'g', ' ', '-', 'x'};
  for (size_t i = 0; i < sizeof(subst); i++) { /* not lowercase hex */
    memcpy(bad, hex, sizeof(hex));
    bad[17] = subst[i];
    ASSERT_EQ_INT(ibpt_sha256_from_hex(bad, &back), IBPT_EINVAL);
    ASSERT(!ibpt_sha256_hex_valid(bad));
  }
  ASSERT_EQ_INT(ibpt_sha256_from_hex(NULL, &back), IBPT_EINVAL);
  ASSERT(!ibpt_sha256_hex_valid(NULL));
}

/* The one command-line style (base/opts.c). */
enum { T_SPP, T_OUT, T_QUIET, T_HIDDEN, T_COUNT };
static const ibpt_opt_t g_table[T_COUNT] = {
    [T_SPP] = {"--spp", NULL, "N", "samples per pixel\nsecond line"},
    [T_OUT] = {"--out", "-o", "FILE", "where to write"},
    [T_QUIET] = {"--quiet", NULL, NULL, "no output"},
    [T_HIDDEN] = {"--secret", NULL, "X", NULL},
};

static int parse(int max_pos, ibpt_opts_t *o, ibpt_diag_t *d, const char *const *words) {
  char *argv[16];
  int argc = 0;
  argv[argc++] = (char *)"prog";
  while (*words && argc < 16) argv[argc++] = (char *)*words++;
  memset(d, 0, sizeof(*d));
  return ibpt_opts_parse(g_table, T_COUNT, max_pos, argc, argv, 1, o, d);
}

static void test_opts(void) {
  ibpt_opts_t o;
  ibpt_diag_t d;
  /* Every form: separate value, "=", alias, flag, last one wins, a
   * negative number and "-" are positional, "--" ends the options. */
  ASSERT_EQ_INT(parse(4, &o, &d, (const char *const[]){"scene.json", "--spp", "4", "-o", "a.exr", "--quiet",
                                                         "--spp=8", "-5", "-", "--", "--out", NULL}), 0);
  ASSERT_STR_EQ(o.value[T_SPP], "8");
  ASSERT_STR_EQ(o.value[T_OUT], "a.exr");
  ASSERT_STR_EQ(o.value[T_QUIET], "");
  ASSERT(o.value[T_HIDDEN] == NULL);
  ASSERT_EQ_INT(o.num_positional, 4);
  ASSERT_STR_EQ(o.positional[0], "scene.json");
  ASSERT_STR_EQ(o.positional[1], "-5");
  ASSERT_STR_EQ(o.positional[2], "-");
  ASSERT_STR_EQ(o.positional[3], "--out");
  ASSERT_EQ_INT(o.help, 0);
  /* A value may look like an option; the alias takes "=" too. */
  ASSERT_EQ_INT(parse(0, &o, &d, (const char *const[]){"--out", "--quiet", "--secret=-x", NULL}), 0);
  ASSERT_STR_EQ(o.value[T_OUT], "--quiet");
  ASSERT(o.value[T_QUIET] == NULL);
  ASSERT_STR_EQ(o.value[T_HIDDEN], "-x");
  ASSERT_EQ_INT(parse(0, &o, &d, (const char *const[]){"-o=x.png", NULL}), 0);
  ASSERT_STR_EQ(o.value[T_OUT], "x.png");
  /* Refusals name the word. */
  static const struct {
    const char *words[4];
    const char *msg;
  } bad[] = {
      {{"--bogus", NULL}, "unknown option --bogus"},
      {{"--spp", NULL}, "--spp needs a value"},
      {{"--quiet=1", NULL}, "--quiet takes no value"},
      {{"a", "b", NULL}, "unexpected argument \"b\""},
      {{"--sp", "1", NULL}, "unknown option --sp"},   /* no prefixes */
      {{"--spp2", "1", NULL}, "unknown option --spp2"},
      {{"-x", NULL}, "unknown option -x"},
  };
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    ASSERT_EQ_INT(parse(1, &o, &d, bad[i].words), IBPT_EINVAL);
    ASSERT_STR_EQ(d.msg, bad[i].msg);
  }
  /* --help or -h anywhere before "--", whatever follows. */
  ASSERT_EQ_INT(parse(0, &o, &d, (const char *const[]){"--spp", "1", "-h", "--bogus", NULL}), 0);
  ASSERT_EQ_INT(o.help, 1);
  ASSERT_EQ_INT(parse(1, &o, &d, (const char *const[]){"--", "--help", NULL}), 0);
  ASSERT_EQ_INT(o.help, 0);
  ASSERT_STR_EQ(o.positional[0], "--help");
  /* Caps of the parser itself. */
  char *none[] = {(char *)"prog"};
  ASSERT_EQ_INT(ibpt_opts_parse(g_table, IBPT_OPTS_MAX + 1, 0, 1, none, 1, &o, &d), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_opts_parse(g_table, T_COUNT, IBPT_OPTS_POSITIONAL_MAX + 1, 1, none, 1, &o, &d), IBPT_EINVAL);

  /* --help is the table: every listed option with its value and help,
   * continuation lines indented, the unlisted one left out. */
  char *text = NULL;
  size_t len = 0;
  FILE *f = open_memstream(&text, &len);
  ASSERT(f != NULL);
  ibpt_opts_help(f, "prog [options]", g_table, T_COUNT, "the end\n");
  fclose(f);
  ASSERT_STR_CONTAINS(text, "usage: prog [options]\noptions:\n");
  ASSERT_STR_CONTAINS(text, "  --spp N                   samples per pixel\n                            second line\n");
  ASSERT_STR_CONTAINS(text, "  --out, -o FILE            where to write\n");
  ASSERT_STR_CONTAINS(text, "  --quiet                   no output\n");
  ASSERT(strstr(text, "--secret") == NULL);
  ASSERT_STR_CONTAINS(text, "the end\n");
  free(text);
}

int main(void) {
  test_opts();
  test_sha256_text();
  test_http_table();
  test_errno_pass_through();
  test_techniques();
  printf("test_base: all passed\n");
  return 0;
}
