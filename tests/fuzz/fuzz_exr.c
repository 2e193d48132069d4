/*
 * libFuzzer harness for the EXR reader as the scene reader uses it for
 * environment maps from outside (ibpt_exr_read_rgb_capped with the map
 * cap): every input is written to a file (the reader takes a path) and
 * read back; an accepted image must have a size within the cap and
 * width * height * 3 floats, a refusal a message and no pixels.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "ibpt/image.h"
#include "ibpt/scene.h"

static void check(int cond, const char *what, const ibpt_diag_t *diag) {
  if (!cond) {
    fprintf(stderr, "fuzz_exr: contract broken: %s (diag \"%s\")\n", what, diag->msg);
    abort();
  }
}

/* Reads one fuzzer input as an EXR file; returns 0 (always kept). */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  static char path[64];
  if (path[0] == '\0') snprintf(path, sizeof(path), "/tmp/fuzz_exr.%d.exr", (int)getpid());
  FILE *f = fopen(path, "wb");
  if (f == NULL) abort();
  if (size && fwrite(data, 1, size, f) != size) abort();
  fclose(f);
  int w = -1, h = -1;
  float *rgb = NULL;
  ibpt_diag_t diag = {{0}};
  int rc = ibpt_exr_read_rgb_capped(path, "", IBPT_ENV_MAX_TEXELS, &w, &h, &rgb, &diag);
  unlink(path); /* nothing is left behind when the run ends */
  if (rc == 0) {
    check(rgb != NULL && w >= 1 && h >= 1 && (uint64_t)w * (uint64_t)h <= IBPT_ENV_MAX_TEXELS,
          "accepted size", &diag);
    /* Every float is written (ASan and MSan see a read of each). */
    volatile float sum = 0;
    for (size_t i = 0; i < (size_t)w * (size_t)h * 3u; i++) sum += rgb[i];
    (void)sum;
  } else {
    check(rc < 0 && rgb == NULL, "refusal", &diag);
    check(diag.msg[0] != '\0', "refusal without a message", &diag);
  }
  free(rgb);
  return 0;
}
