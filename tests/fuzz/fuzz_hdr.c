/*
 * libFuzzer harness for the Radiance RGBE reader (ibpt_hdr_decode, from
 * memory, with the environment map's cap): an accepted image has a size
 * within the cap and every float finite and >= 0; a refusal has a message
 * and no pixels.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "ibpt/image.h"
#include "ibpt/scene.h"

static void check(int cond, const char *what, const ibpt_diag_t *diag) {
  if (!cond) {
    fprintf(stderr, "fuzz_hdr: contract broken: %s (diag \"%s\")\n", what, diag->msg);
    abort();
  }
}

/* Decodes one fuzzer input; returns 0 (always kept). */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  int w = -1, h = -1;
  float *rgb = NULL;
  ibpt_diag_t diag = {{0}};
  int rc = ibpt_hdr_decode(data, size, IBPT_ENV_MAX_TEXELS, &w, &h, &rgb, &diag);
  if (rc == 0) {
    check(rgb != NULL && w >= 1 && h >= 1 && (uint64_t)w * (uint64_t)h <= IBPT_ENV_MAX_TEXELS,
          "accepted size", &diag);
    for (size_t i = 0; i < (size_t)w * (size_t)h * 3u; i++)
      check(isfinite(rgb[i]) && rgb[i] >= 0, "pixel value", &diag);
  } else {
    check(rc < 0 && rgb == NULL, "refusal", &diag);
    check(diag.msg[0] != '\0', "refusal without a message", &diag);
  }
  free(rgb);
  return 0;
}
