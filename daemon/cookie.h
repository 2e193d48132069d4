/*
 * Private to ibpt-daemon: reading one cookie out of a Cookie header
 * (daemon/cookie.c). Buffers in, no h2o: fuzzed by tests/fuzz/fuzz_cookie.c.
 */
#ifndef IBPT_DAEMON_COOKIE_H
#define IBPT_DAEMON_COOKIE_H

#include <stddef.h>

#include "ibpt/base.h"

/* A Cookie header longer than this is not looked at: browsers cap one
 * cookie at 4 KiB and a page of ours sets one. */
#define COOKIE_HEADER_MAX 8192

/*
 * Finds the cookie `name` in the header value s[0..len) ("a=1; b=2"):
 * copies its value (without quotes) to `out` (`cap` bytes, NUL-terminated)
 * and returns its length (> 0), or a negative code: IBPT_ENOTFOUND when it
 * is absent, IBPT_EPARSE when it is empty or holds bytes outside printable
 * ASCII, IBPT_ETOOBIG when it is longer than cap - 1 or the header is over
 * COOKIE_HEADER_MAX, IBPT_EINVAL for cap 0. Never reads past `len`; needs
 * no NUL.
 */
int cookie_find(const char *s, size_t len, const char *name, char *out, size_t cap);

#endif
