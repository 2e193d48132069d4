/*
 * The libFuzzer harness shared by fuzz_png and fuzz_jpeg: one 8-bit
 * texture decoder (FUZZ_DECODE) from memory with the scene's texture cap.
 * An accepted image has a size within the cap and a buffer of exactly
 * width * height RGBA texels (ASan sees every byte read); a refusal has a
 * message and no pixels.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "ibpt/image.h"

/* The scene parser's cap on a decoded texture (scene/internal.h). */
#define FUZZ_MAX_PIXELS (64u << 20)

static void check(int cond, const char *what, const ibpt_diag_t *diag) {
  if (!cond) {
    fprintf(stderr, "fuzz decode8: contract broken: %s (diag \"%s\")\n", what, diag->msg);
    abort();
  }
}

/* Decodes one fuzzer input; returns 0 (always kept). */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  int w = -1, h = -1;
  uint8_t *rgba = NULL;
  ibpt_diag_t diag = {{0}};
  int rc = FUZZ_DECODE(data, size, FUZZ_MAX_PIXELS, &w, &h, &rgba, &diag);
  if (rc == 0) {
    check(rgba != NULL && w >= 1 && h >= 1 && (uint64_t)w * (uint64_t)h <= FUZZ_MAX_PIXELS,
          "accepted size", &diag);
    /* Every texel byte is read, so that ASan sees a short buffer. */
    volatile uint8_t sink = 0;
    for (size_t i = 0; i < (size_t)w * (size_t)h * 4u; i++) sink ^= rgba[i];
    (void)sink;
  } else {
    check(rc < 0 && rgba == NULL, "refusal", &diag);
    check(diag.msg[0] != '\0', "refusal without a message", &diag);
  }
  free(rgba);
  return 0;
}
