/*
 * libFuzzer harness for the daemon's stored-scene parser (state_scene_parse),
 * the loader of DATA/jobs/ID/state/scene.bin: the envelope, then every
 * count, offset and index of the compiled blob. With bit 0 of the first
 * byte the envelope's length and SHA-256 are recomputed over the rest, so
 * that the blob validator behind the checksum is reached. The contract: no
 * crash, an error with a reason, or a blob copy of the payload's length.
 * A file it refuses goes to state_scene_parse_old (a blob of a version no
 * longer read, for the recompile) and, taken, is compared with the last
 * valid blob seen (state_scene_same, which must stay within the old
 * blob's bytes however its header lies); a valid blob is its own scene.
 * Seeds: IBPT_WRITE_STATE_CORPUS=tests/fuzz/corpus test_state.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/scene.h"
#include "state_file.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 1) return 0;
  size_t len = size - 1;
  unsigned char *file = malloc(len ? len : 1);
  if (!file) return 0;
  memcpy(file, data + 1, len);
  if ((data[0] & 1) && len >= STATE_HEADER_BYTES) state_file_reseal(file, len);
  ibpt_buf_t blob;
  ibpt_diag_t diag = {{0}};
  int err = state_scene_parse(file, len, &blob, &diag);
  if (err != 0 && (diag.msg[0] == '\0' || blob.base != NULL)) {
    fprintf(stderr, "fuzz_state_scene: an error without a reason, or a blob left\n");
    abort();
  }
  if (err == 0 && blob.len != len - STATE_HEADER_BYTES) abort();
  static ibpt_buf_t valid; /* the last valid blob, kept across inputs */
  if (err == 0) {
    if (state_scene_same(blob.base, blob.base, blob.len, &diag) != 0) abort();
    free(valid.base);
    valid = blob;
    blob.base = NULL;
  } else {
    uint32_t version;
    ibpt_buf_t old;
    if (state_scene_parse_old(file, len, &old, &version, NULL, &diag) == 0) {
      if (version >= IBPT_SCENE_VERSION_OLDEST || old.len != len - STATE_HEADER_BYTES) abort();
      if (valid.base) (void)state_scene_same(valid.base, old.base, old.len, &diag);
      free(old.base);
    } else if (diag.msg[0] == '\0' || old.base != NULL) {
      abort();
    }
  }
  free(blob.base);
  free(file);
  return 0;
}
