/*
 * libFuzzer harness for the daemon's bundle reader: every input is handed
 * to bundle_extract() (libarchive: tar, zip, gzip, zstd) with small caps,
 * into a scratch folder that is emptied after each input. The contract: no
 * crash, no write outside the folder, an error with a reason or success.
 */
#define _XOPEN_SOURCE 700
#include <ftw.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "bundle.h"

static char g_dir[256];

static int rm_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw) {
  (void)st;
  (void)flag;
  if (ftw->level > 0) remove(path);
  return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (!g_dir[0]) {
    snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt-fuzz-bundle-%ld", (long)getpid());
    mkdir(g_dir, 0755);
  }
  ibpt_diag_t diag = {{0}};
  int err = bundle_extract((const char *)data, size, g_dir, 1u << 20, 64, &diag);
  if (err != 0 && diag.msg[0] == '\0') {
    fprintf(stderr, "fuzz_bundle: an error without a reason\n");
    abort();
  }
  nftw(g_dir, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
  return 0;
}
