/*
 * libFuzzer harness for the daemon's checkpoint parser (state_ckpt_parse),
 * the loader of DATA/jobs/ID/state/checkpoint.bin. An input is 8 bytes
 * that choose the job the file is checked against (flags, film size,
 * ratio, targets) and the file itself; with flag bit 0 the envelope's
 * length and SHA-256 are recomputed first, so that the checks behind the
 * checksum are reached, as a forger who can write the file would; with
 * bit 1 it is parsed as a continued job's (state_ckpt_parse_ex). The
 * contract: no crash, an error with a reason, or a checkpoint whose
 * ranges are sorted, disjoint, within next_sample and whose sums are
 * finite and non-negative. Seeds: IBPT_WRITE_STATE_CORPUS=tests/fuzz/corpus test_state.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "state_file.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 8) return 0;
  state_job_t e;
  e.width = 1u + data[1] % 16u;
  e.height = 1u + data[2] % 16u;
  e.ratio[0] = data[3] & 1u;
  e.ratio[1] = (data[3] >> 1) & 1u;
  e.spp_target[0] = e.ratio[0] ? (data[4] == 255 ? UINT32_MAX : (uint32_t)data[4] * 4u) : 0;
  e.spp_target[1] = e.ratio[1] ? (data[5] == 255 ? UINT32_MAX : (uint32_t)data[5] * 4u) : 0;
  size_t len = size - 8;
  unsigned char *file = malloc(len ? len : 1);
  if (!file) return 0;
  memcpy(file, data + 8, len);
  if ((data[0] & 1) && len >= STATE_HEADER_BYTES) state_file_reseal(file, len);
  state_ckpt_t c;
  ibpt_diag_t diag = {{0}};
  int continued = (data[0] >> 1) & 1;
  int err = state_ckpt_parse_ex(file, len, &e, continued, &c, &diag);
  if (err != 0) {
    if (diag.msg[0] == '\0') {
      fprintf(stderr, "fuzz_checkpoint: an error without a reason\n");
      abort();
    }
  } else {
    for (int t = 0; t < 2; t++) {
      uint64_t end = 0, unmerged = 0;
      for (uint32_t i = 0; i < c.num_ranges[t]; i++) {
        uint32_t b = c.ranges[t][2 * i], n = c.ranges[t][2 * i + 1];
        if (n == 0 || b < end || (uint64_t)b + n > c.next_sample[t]) abort();
        end = (uint64_t)b + n;
        unmerged += n;
      }
      if (c.next_sample[t] > c.job.spp_target[t] || c.job.spp_target[t] > e.spp_target[t] ||
          c.merged[t] > c.next_sample[t])
        abort();
      /* Other targets than the job's only for an ended checkpoint of a continued job. */
      if (c.job.spp_target[t] != e.spp_target[t] && !(continued && c.ended)) abort();
      if (!c.ended && c.merged[t] + unmerged != c.next_sample[t]) abort();
      if (c.merged[t] + unmerged > c.next_sample[t]) abort();
      size_t n = (size_t)e.width * e.height * 3;
      double *s = malloc(n * sizeof(double));
      if (s) {
        state_ckpt_sums(&c, t, s);
        for (size_t i = 0; i < n; i++)
          if (!isfinite(s[i]) || s[i] < 0) abort();
        free(s);
      }
    }
    state_ckpt_free(&c);
  }
  free(file);
  return 0;
}
