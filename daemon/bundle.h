/*
 * Private to ibpt-daemon: unpacking scene bundles (bundle.c).
 */
#ifndef IBPT_DAEMON_BUNDLE_H
#define IBPT_DAEMON_BUNDLE_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/base.h"

/* Unpacks the tar or zip archive in `body` into `dir` (which exists),
 * refusing more than `max_bytes` unpacked or `max_files` entries, links,
 * devices, absolute paths and "..". Returns 0 or a code with a reason. */
int bundle_extract(const char *body, size_t body_len, const char *dir, uint64_t max_bytes, unsigned max_files,
                   ibpt_diag_t *diag);

#endif
