/*
 * Minimal assertion helpers for the test executables (after libuv's
 * ASSERT_*): each failing assert prints both sides and the location, and
 * aborts.
 */
#ifndef IBPT_TEST_UTIL_H
#define IBPT_TEST_UTIL_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define ASSERT(cond)                                                     \
  do {                                                                   \
    if (!(cond)) {                                                       \
      fprintf(stderr, "%s:%d: assertion failed: %s\n", __FILE__,        \
              __LINE__, #cond);                                          \
      abort();                                                           \
    }                                                                    \
  } while (0)

#define ASSERT_EQ_INT(a, b)                                              \
  do {                                                                   \
    long long a_ = (long long)(a), b_ = (long long)(b);                  \
    if (a_ != b_) {                                                      \
      fprintf(stderr, "%s:%d: %s == %s failed: %lld vs %lld\n",         \
              __FILE__, __LINE__, #a, #b, a_, b_);                       \
      abort();                                                           \
    }                                                                    \
  } while (0)

#define ASSERT_NEAR(a, b, tol)                                           \
  do {                                                                   \
    double a_ = (double)(a), b_ = (double)(b), t_ = (double)(tol);       \
    if (!(fabs(a_ - b_) <= t_)) {                                        \
      fprintf(stderr, "%s:%d: |%s - %s| <= %s failed: %.9g vs %.9g\n", \
              __FILE__, __LINE__, #a, #b, #tol, a_, b_);                 \
      abort();                                                           \
    }                                                                    \
  } while (0)

#ifndef ASSERT_STR_EQ
#define ASSERT_STR_EQ(a, b)                                                                 \
  do {                                                                                      \
    const char *a_ = (a), *b_ = (b);                                                        \
    if (strcmp(a_, b_) != 0) {                                                              \
      fprintf(stderr, "%s:%d: %s == %s failed: \"%s\" vs \"%s\"\n", __FILE__, __LINE__, #a, \
              #b, a_, b_);                                                                  \
      abort();                                                                              \
    }                                                                                       \
  } while (0)
#endif

#define ASSERT_STR_CONTAINS(hay, needle)                                 \
  do {                                                                   \
    const char *h_ = (hay), *n_ = (needle);                              \
    if (strstr(h_, n_) == NULL) {                                        \
      fprintf(stderr, "%s:%d: \"%s\" does not contain \"%s\"\n",        \
              __FILE__, __LINE__, h_, n_);                               \
      abort();                                                           \
    }                                                                    \
  } while (0)

/* The same, for one case of a table: the failure names the case. */
#define ASSERT_CASE(name, cond)                                                                \
  do {                                                                                         \
    if (!(cond)) {                                                                             \
      fprintf(stderr, "%s:%d: case \"%s\": assertion failed: %s\n", __FILE__, __LINE__, (name), \
              #cond);                                                                          \
      abort();                                                                                 \
    }                                                                                          \
  } while (0)

#define ASSERT_CASE_EQ_INT(name, a, b)                                                        \
  do {                                                                                        \
    long long a_ = (long long)(a), b_ = (long long)(b);                                       \
    if (a_ != b_) {                                                                           \
      fprintf(stderr, "%s:%d: case \"%s\": %s == %s failed: %lld vs %lld\n", __FILE__, __LINE__, \
              (name), #a, #b, a_, b_);                                                        \
      abort();                                                                                \
    }                                                                                         \
  } while (0)

#define ASSERT_CASE_STR_EQ(name, a, b)                                                          \
  do {                                                                                          \
    const char *a_ = (a), *b_ = (b);                                                            \
    if (strcmp(a_, b_) != 0) {                                                                  \
      fprintf(stderr, "%s:%d: case \"%s\": %s == %s failed: \"%s\" vs \"%s\"\n", __FILE__,       \
              __LINE__, (name), #a, #b, a_, b_);                                                \
      abort();                                                                                  \
    }                                                                                           \
  } while (0)

#define ASSERT_CASE_STR_CONTAINS(name, hay, needle)                                           \
  do {                                                                                        \
    const char *h_ = (hay), *n_ = (needle);                                                   \
    if (strstr(h_, n_) == NULL) {                                                             \
      fprintf(stderr, "%s:%d: case \"%s\": \"%s\" does not contain \"%s\"\n", __FILE__,         \
              __LINE__, (name), h_, n_);                                                      \
      abort();                                                                                \
    }                                                                                         \
  } while (0)

/*
 * Exit code of a test that cannot run here (a missing OpenCL device, a
 * missing ../shared folder): CTest reports it as skipped, not passed
 * (SKIP_RETURN_CODE in tests/CMakeLists.txt).
 */
#define TEST_SKIP_CODE 77

static inline void test_skip(const char *why) {
  printf("SKIPPED: %s\n", why);
  fflush(stdout);
  exit(TEST_SKIP_CODE);
}

/* Directory of the source tree and of ../shared (may not exist). */
static inline const char *test_source_dir(void) {
  const char *d = getenv("IBPT_SOURCE_DIR");
  return d ? d : ".";
}
static inline const char *test_shared_dir(void) {
  const char *d = getenv("IBPT_SHARED_DIR");
  return d ? d : "../shared";
}

/* A self-signed certificate for 127.0.0.1 (openssl from Debian) as
 * DIR/NAME.crt and DIR/NAME.key. */
static inline void test_make_cert(const char *dir, const char *name) {
  char cmd[1400];
  snprintf(cmd, sizeof(cmd),
           "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=127.0.0.1 "
           "-addext subjectAltName=IP:127.0.0.1 -keyout %s/%s.key -out %s/%s.crt > /dev/null 2>&1",
           dir, name, dir, name);
  ASSERT_EQ_INT(system(cmd), 0);
}

#endif
