/*
 * The LT pass's splat adds (kernels/film/film.h, chosen per device by
 * device.c from $IBPT_SPLAT or the device's extensions): every variant
 * adds the same values to the same pixels, so a render with the native
 * float atomic add must give the compare-and-swap loop's image up to the
 * order of float additions, pixel by pixel (a lost, doubled or misplaced
 * splat would differ by whole splats: many orders of magnitude above the
 * tolerance). Run on device 0 with the same seed; a variant the device
 * cannot build (the float atomic needs OpenCL C 3.0 with
 * cl_ext_float_atomics, or PoCL; inline PTX needs NVIDIA) is reported and
 * left out: on PoCL here the float atomic is compared.
 */
#include <stdlib.h>
#include <string.h>

#include "ibpt/device.h"
#include "ibpt/scene.h"
#include "render_util.h"
#include "test_util.h"

/* Per-pixel tolerance, relative to the pixel plus 1% of the image's
 * largest (as in test_render's launch-size check): splats added in
 * another order differ by at most about (splats of the pixel) * 2^-24 of
 * its sum; measured about 1e-6 here. */
#define SPLAT_TOL_PIXEL 1e-4
/* The image's total, relative: rounding of the same sums, 32 samples. */
#define SPLAT_TOL_TOTAL 1e-5

/* Opens device 0 with $IBPT_SPLAT = mode and renders the LT pass of
 * `blob` (32 passes, seed 5); returns 0 when the device reports another
 * mode than the one asked for (it cannot build that one). */
static int render_mode(const char *mode, const ibpt_buf_t *blob, ibpt_render_result_t *r) {
  setenv("IBPT_SPLAT", mode, 1);
  ibpt_device_t *dev;
  ibpt_diag_t diag = {{0}};
  int err = ibpt_device_open(0, &dev, &diag);
  if (err) fprintf(stderr, "opening device 0 with IBPT_SPLAT=%s: %s\n", mode, diag.msg);
  ASSERT_EQ_INT(err, 0);
  const ibpt_device_info_t *info = ibpt_device_info(dev);
  printf("IBPT_SPLAT=%s on %s: %s\n", mode, info->name, info->splat);
  int ok = strcmp(info->splat, mode) == 0 || strcmp(mode, "auto") == 0;
  if (ok) ASSERT_EQ_INT(render_blob(&dev, 1, blob, IBPT_TECHNIQUE_LT, 32, 5, r), 0);
  ibpt_device_close(dev);
  unsetenv("IBPT_SPLAT");
  return ok;
}

/* Largest per-pixel difference of b against a (see SPLAT_TOL_PIXEL); the
 * totals' relative difference in *total. */
static double image_diff(const double *a, const double *b, size_t n, double *total) {
  double top = 0, sa = 0, sb = 0, m = 0;
  for (size_t i = 0; i < n; i++) top = fmax(top, fabs(a[i]));
  for (size_t i = 0; i < n; i++) {
    sa += a[i];
    sb += b[i];
    double d = fabs(a[i] - b[i]) / (fabs(a[i]) + 1e-2 * top);
    if (d > m) m = d;
  }
  ASSERT(top > 0 && sa > 0);
  *total = fabs(sa - sb) / sa;
  return m;
}

int main(void) {
  setvbuf(stdout, NULL, _IONBF, 0);
  setenv("POCL_DEVICES", "pthread", 0);
  test_require_opencl();
  char path[1024];
  /* Caustics through glass and many LE splats per pixel on a small film:
   * contended pixels, where a broken atomic would lose adds. */
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 32, 32, &blob), 0);
  ibpt_render_result_t ref;
  ASSERT(render_mode("cas", &blob, &ref));
  size_t n = (size_t)ref.width * ref.height * 3;
  const char *modes[] = {"float-atomic", "ptx-red", "auto"};
  int compared = 0;
  for (size_t k = 0; k < sizeof(modes) / sizeof(modes[0]); k++) {
    ibpt_render_result_t r;
    if (!render_mode(modes[k], &blob, &r)) {
      printf("IBPT_SPLAT=%s: this device cannot build it, not compared\n", modes[k]);
      continue;
    }
    ASSERT_EQ_INT(r.dropped, ref.dropped);
    double total, d = image_diff(ref.lt_sum, r.lt_sum, n, &total);
    printf("IBPT_SPLAT=%s against cas: largest pixel difference %.3g, total %.3g\n", modes[k], d,
           total);
    ASSERT(d < SPLAT_TOL_PIXEL);
    ASSERT(total < SPLAT_TOL_TOTAL);
    compared += strcmp(modes[k], "auto") != 0;
    ibpt_render_result_free(&r);
  }
  printf("test_splat: %d native variant(s) compared\n", compared);
  ibpt_render_result_free(&ref);
  free(blob.base);
  printf("test_splat: all passed\n");
  return 0;
}
