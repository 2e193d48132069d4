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

int main(void) {
  test_techniques();
  printf("test_base: all passed\n");
  return 0;
}
