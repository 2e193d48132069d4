/*
 * 8-bit sRGB PNG previews of linear images through libpng.
 *
 * Each sample is scaled by 2^exposure, clamped to [0, 1] (NaN and negative
 * values give 0), encoded with the sRGB transfer curve (IEC 61966-2-1) and
 * rounded to the nearest of 256 codes. The file carries an sRGB chunk (and
 * the matching gAMA and cHRM for readers that ignore sRGB).
 */
#include "ibpt/image.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <png.h>

/* Previews are of renders, whose sides are capped as for EXR files. */
#define PNG_MAX_SIDE IBPT_EXR_MAX_SIDE
/* A path leaves room for the ".tmp.<pid>" suffix within PATH_MAX. */
#define TMP_SUFFIX_MAX 32

/* libpng's error message, kept for the diag instead of stderr. */
typedef struct {
  char msg[200];
} png_errbuf_t;

static void png_error_fn(png_structp png, png_const_charp msg) {
  png_errbuf_t *eb = png_get_error_ptr(png);
  if (eb != NULL)
    snprintf(eb->msg, sizeof(eb->msg), "%s", msg ? msg : "libpng error");
  png_longjmp(png, 1);
}

static void png_warning_fn(png_structp png, png_const_charp msg) {
  (void)png;
  (void)msg;
}

/*
 * The 8-bit sRGB code of linear value `v` times `scale`: clamp to [0, 1]
 * (NaN to 0), apply the sRGB OETF, round to nearest.
 */
static png_byte srgb_code(float v, double scale) {
  double x = (double)v * scale;
  if (!(x > 0.0))
    return 0;
  if (x >= 1.0)
    return 255;
  double s = x <= 0.0031308 ? 12.92 * x : 1.055 * pow(x, 1.0 / 2.4) - 0.055;
  return (png_byte)(s * 255.0 + 0.5);
}

/*
 * Encodes the image into `fp`; libpng errors come back here through
 * longjmp, so nothing that lives across setjmp is changed after it but
 * through volatile objects. Returns 0 or IBPT_EIMAGE with the reason in
 * `eb`.
 */
static int png_encode(FILE *fp, png_rw_ptr write_fn, void *io, int width,
                      int height, const float *rgb, double scale,
                      png_byte *row, png_errbuf_t *eb) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, eb,
                                            png_error_fn, png_warning_fn);
  if (png == NULL) {
    snprintf(eb->msg, sizeof(eb->msg), "cannot create a libpng writer");
    return IBPT_EIMAGE;
  }
  png_infop info = png_create_info_struct(png);
  if (info == NULL) {
    png_destroy_write_struct(&png, NULL);
    snprintf(eb->msg, sizeof(eb->msg), "cannot create a libpng info struct");
    return IBPT_EIMAGE;
  }
  volatile int y = 0;
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return IBPT_EIMAGE;
  }
  if (write_fn != NULL)
    png_set_write_fn(png, io, write_fn, NULL);
  else
    png_init_io(png, fp);
  png_set_IHDR(png, info, (png_uint_32)width, (png_uint_32)height, 8,
               PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_sRGB_gAMA_and_cHRM(png, info, PNG_sRGB_INTENT_PERCEPTUAL);
  png_write_info(png, info);
  for (y = 0; y < height; y++) {
    const float *src = rgb + (size_t)y * (size_t)width * 3;
    for (size_t i = 0; i < (size_t)width * 3; i++)
      row[i] = srgb_code(src[i], scale);
    png_write_row(png, row);
  }
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  return 0;
}

/*
 * Writes `path` through "<path>.tmp.<pid>", renamed into place once
 * complete and synced; on failure the temporary file is removed and `path`
 * is left as it was. Borrows `rgb`; keeps nothing. Returns 0, IBPT_EINVAL
 * for bad arguments (a non-finite exposure included), IBPT_ENOMEM, or
 * IBPT_EIMAGE with the file and the reason in `diag`.
 */
int ibpt_png_write(const char *path, int width, int height, const float *rgb,
                   float exposure, ibpt_diag_t *diag) {
  if (path == NULL || path[0] == '\0' || rgb == NULL)
    return ibpt_diag_set(diag, IBPT_EINVAL, "PNG write: missing argument");
  if (strlen(path) > PATH_MAX - TMP_SUFFIX_MAX)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "PNG write: path is longer than %d bytes",
                         PATH_MAX - TMP_SUFFIX_MAX);
  if (width < 1 || width > PNG_MAX_SIDE || height < 1 || height > PNG_MAX_SIDE)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "PNG write %s: size %d by %d is outside 1..%d", path,
                         width, height, PNG_MAX_SIDE);
  if (!isfinite(exposure))
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "PNG write %s: exposure is not a finite number", path);

  png_byte *row = malloc((size_t)width * 3);
  if (row == NULL)
    return ibpt_diag_set(diag, IBPT_ENOMEM, "PNG write %s: out of memory",
                         path);
  char tmp[PATH_MAX];
  snprintf(tmp, sizeof(tmp), "%s.tmp.%ld", path, (long)getpid());
  FILE *fp = fopen(tmp, "wbe");
  if (fp == NULL) {
    int e = errno;
    free(row);
    return ibpt_diag_set(diag, IBPT_EIMAGE, "cannot create PNG %s: %s", tmp,
                         strerror(e));
  }

  png_errbuf_t eb = {.msg = ""};
  int rc = png_encode(fp, NULL, NULL, width, height, rgb, exp2((double)exposure),
                      row, &eb);
  free(row);
  if (rc != 0) {
    fclose(fp);
    unlink(tmp);
    return ibpt_diag_set(diag, IBPT_EIMAGE, "cannot write PNG %s: %s", path,
                         eb.msg);
  }
  const char *step = NULL;
  if (fflush(fp) != 0)
    step = "write";
  else if (fsync(fileno(fp)) != 0)
    step = "sync";
  int e = errno;
  if (fclose(fp) != 0 && step == NULL) {
    step = "close";
    e = errno;
  }
  if (step == NULL && rename(tmp, path) != 0) {
    step = "rename into place";
    e = errno;
  }
  if (step != NULL) {
    unlink(tmp);
    return ibpt_diag_set(diag, IBPT_EIMAGE, "cannot write PNG %s: %s: %s", path,
                         step, strerror(e));
  }
  return 0;
}

/* A PNG being encoded into memory, at most `max` bytes. */
typedef struct {
  char *base;
  size_t len, cap, max;
  int too_big;
} png_mem_t;

static void png_mem_write(png_structp png, png_bytep data, png_size_t n) {
  png_mem_t *m = png_get_io_ptr(png);
  if (n > m->max - m->len) {
    m->too_big = 1;
    png_error(png, "larger than the bytes allowed");
  }
  if (m->len + n > m->cap) {
    size_t cap = m->cap ? m->cap : 65536;
    while (cap < m->len + n)
      cap = cap > m->max / 2 ? m->max : cap * 2;
    char *g = realloc(m->base, cap);
    if (g == NULL)
      png_error(png, "out of memory");
    m->base = g;
    m->cap = cap;
  }
  memcpy(m->base + m->len, data, n);
  m->len += n;
}

int ibpt_png_encode(int width, int height, const float *rgb, float exposure,
                    size_t max_bytes, ibpt_buf_t *out, ibpt_diag_t *diag) {
  out->base = NULL;
  out->len = 0;
  if (rgb == NULL)
    return ibpt_diag_set(diag, IBPT_EINVAL, "PNG encode: no pixels");
  if (width < 1 || width > PNG_MAX_SIDE || height < 1 || height > PNG_MAX_SIDE)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "PNG encode: size %d by %d is outside 1..%d", width,
                         height, PNG_MAX_SIDE);
  if (!isfinite(exposure))
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "PNG encode: exposure is not a finite number");
  png_byte *row = malloc((size_t)width * 3);
  if (row == NULL)
    return ibpt_diag_set(diag, IBPT_ENOMEM, "PNG encode: out of memory");
  png_mem_t m = {NULL, 0, 0, max_bytes, 0};
  png_errbuf_t eb = {.msg = ""};
  int rc = png_encode(NULL, png_mem_write, &m, width, height, rgb,
                      exp2((double)exposure), row, &eb);
  free(row);
  if (rc != 0) {
    free(m.base);
    if (m.too_big)
      return ibpt_diag_set(diag, IBPT_ETOOBIG,
                           "PNG encode: larger than the %zu bytes allowed",
                           max_bytes);
    return ibpt_diag_set(diag, IBPT_EIMAGE, "cannot encode PNG: %s", eb.msg);
  }
  out->base = m.base;
  out->len = m.len;
  return 0;
}
