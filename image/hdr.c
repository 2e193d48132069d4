/*
 * Radiance RGBE (.hdr) images, read only: environment maps from outside.
 *
 * Accepted: the "#?RADIANCE" or "#?RGBE" signature, header lines up to an
 * empty line (FORMAT, if given, must be 32-bit_rle_rgbe; other variables
 * such as EXPOSURE are ignored, as most renderers do), the resolution line
 * "-Y H +X W" (top row first) or "+Y H +X W" (bottom row first), then each
 * scanline either flat (4 bytes a pixel) or in the adaptive run-length
 * encoding (2, 2, W >> 8, W & 255, then each of the four channels as runs
 * and literals) for widths 8 to 32767. The old run-length encoding (1, 1,
 * 1, count) and other orientations are refused with a message. Every
 * count is checked against what is left of the line and of the input
 * before it is used; the pixel count is checked against the caller's cap
 * before anything is allocated.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/image.h"

/* Header bytes before the resolution line: real headers are a few
 * hundred bytes; a file that has not ended its header by then is not an
 * image this reader wants. */
#define HDR_HEADER_MAX 65536u
/* Side lengths of the resolution line, before the pixel cap. */
#define HDR_SIDE_MAX 65535

/* Reads one line (without its '\n') starting at *pos; returns its length
 * or IBPT_EPARSE when no '\n' comes within `max` bytes or the input. */
static long hdr_line(const unsigned char *d, size_t len, size_t *pos, size_t max,
                     const char **line) {
  size_t start = *pos;
  for (size_t i = start; i < len && i - start < max; i++)
    if (d[i] == '\n') {
      *line = (const char *)d + start;
      *pos = i + 1;
      return (long)(i - start);
    }
  return IBPT_EPARSE;
}

/* Parses a decimal side length in [1, HDR_SIDE_MAX] at *p; advances.
 * 0 or IBPT_EPARSE. */
static int hdr_side(const char **p, const char *end, int *out) {
  long v = 0;
  const char *s = *p;
  if (s >= end || *s < '0' || *s > '9') return IBPT_EPARSE;
  while (s < end && *s >= '0' && *s <= '9') {
    v = v * 10 + (*s - '0');
    if (v > HDR_SIDE_MAX) return IBPT_EPARSE;
    s++;
  }
  if (v < 1) return IBPT_EPARSE;
  *p = s;
  *out = (int)v;
  return 0;
}

/* Expects the literal `lit` at *p; advances. 0 or IBPT_EPARSE. */
static int hdr_expect(const char **p, const char *end, const char *lit) {
  size_t n = strlen(lit);
  if ((size_t)(end - *p) < n || memcmp(*p, lit, n) != 0) return IBPT_EPARSE;
  *p += n;
  return 0;
}

/* One RGBE pixel to linear floats (the exponent biased by 128, the
 * mantissas 8 bits). */
static void hdr_rgbe(const unsigned char *e, float *out) {
  if (e[3] == 0) {
    out[0] = out[1] = out[2] = 0.0f;
    return;
  }
  float f = ldexpf(1.0f, (int)e[3] - (128 + 8));
  out[0] = e[0] * f;
  out[1] = e[1] * f;
  out[2] = e[2] * f;
}

/*
 * Decodes one scanline of `w` pixels at d[*pos..len) into `line` (4w
 * bytes, RGBE). Returns 0 or a reason.
 */
static const char *hdr_scanline(const unsigned char *d, size_t len, size_t *pos, int w,
                                unsigned char *line) {
  size_t p = *pos;
  int rle = w >= 8 && w <= 32767 && len - p >= 4 && d[p] == 2 && d[p + 1] == 2 &&
            (d[p + 2] & 0x80) == 0;
  if (!rle) {
    if (len - p >= 4 && d[p] == 1 && d[p + 1] == 1 && d[p + 2] == 1)
      return "old-style run-length encoding is not read";
    if (len - p < (size_t)w * 4u) return "the pixel data end early";
    memcpy(line, d + p, (size_t)w * 4u);
    *pos = p + (size_t)w * 4u;
    return NULL;
  }
  if ((((int)d[p + 2] << 8) | d[p + 3]) != w) return "a scanline's width differs from the image's";
  p += 4;
  for (int c = 0; c < 4; c++) {
    int x = 0;
    while (x < w) {
      if (p >= len) return "the pixel data end early";
      unsigned n = d[p++];
      if (n > 128) {
        n -= 128;
        if (n > (unsigned)(w - x)) return "a run overruns its scanline";
        if (p >= len) return "the pixel data end early";
        for (unsigned k = 0; k < n; k++) line[4 * (x + (int)k) + c] = d[p];
        p++;
      } else {
        if (n == 0) return "a literal of zero bytes";
        if (n > (unsigned)(w - x)) return "a literal overruns its scanline";
        if (len - p < n) return "the pixel data end early";
        for (unsigned k = 0; k < n; k++) line[4 * (x + (int)k) + c] = d[p + k];
        p += n;
      }
      x += (int)n;
    }
  }
  *pos = p;
  return NULL;
}

/*
 * Decodes `len` bytes of a Radiance RGBE image into a malloc'ed array of
 * width*height*3 floats, top row first, that the caller frees. Refuses
 * (IBPT_ETOOBIG) an image of more than `max_pixels` pixels before
 * allocating. Returns 0, IBPT_EINVAL, IBPT_ETOOBIG, IBPT_ENOMEM or
 * IBPT_EIMAGE with the reason in `diag`; *rgb is NULL on failure.
 */
int ibpt_hdr_decode(const void *data, size_t len, uint64_t max_pixels, int *width, int *height,
                    float **rgb, ibpt_diag_t *diag) {
  if (rgb != NULL) *rgb = NULL;
  if ((data == NULL && len > 0) || width == NULL || height == NULL || rgb == NULL)
    return ibpt_diag_set(diag, IBPT_EINVAL, "HDR decode: missing argument");
  const unsigned char *d = data;
  size_t pos = 0;
  const char *line;
  long n = hdr_line(d, len, &pos, HDR_HEADER_MAX, &line);
  if (n < 0 || !((n >= 10 && memcmp(line, "#?RADIANCE", 10) == 0) ||
                 (n >= 6 && memcmp(line, "#?RGBE", 6) == 0)))
    return ibpt_diag_set(diag, IBPT_EIMAGE, "not a Radiance HDR image (no #?RADIANCE signature)");
  for (;;) {
    n = hdr_line(d, len, &pos, HDR_HEADER_MAX, &line);
    if (n < 0 || pos > HDR_HEADER_MAX)
      return ibpt_diag_set(diag, IBPT_EIMAGE, "HDR header does not end within %u bytes",
                           HDR_HEADER_MAX);
    if (n == 0) break;
    if (n >= 7 && memcmp(line, "FORMAT=", 7) == 0 &&
        !(n == 7 + 15 && memcmp(line + 7, "32-bit_rle_rgbe", 15) == 0))
      return ibpt_diag_set(diag, IBPT_EIMAGE, "HDR format \"%.*s\" is not 32-bit_rle_rgbe",
                           (int)(n - 7 > 40 ? 40 : n - 7), line + 7);
  }
  n = hdr_line(d, len, &pos, 64, &line);
  if (n < 0) return ibpt_diag_set(diag, IBPT_EIMAGE, "HDR resolution line missing");
  const char *p = line, *end = line + n;
  int w = 0, h = 0, bottom_up;
  if (hdr_expect(&p, end, "-Y ") == 0)
    bottom_up = 0;
  else if (hdr_expect(&p, end, "+Y ") == 0)
    bottom_up = 1;
  else
    return ibpt_diag_set(diag, IBPT_EIMAGE, "HDR resolution line must be \"-Y H +X W\" or \"+Y H +X W\"");
  if (hdr_side(&p, end, &h) || hdr_expect(&p, end, " +X ") || hdr_side(&p, end, &w) || p != end)
    return ibpt_diag_set(diag, IBPT_EIMAGE, "HDR resolution line must be \"-Y H +X W\" or \"+Y H +X W\"");
  if ((uint64_t)w * (uint64_t)h > max_pixels)
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "HDR image of %d by %d pixels exceeds the cap of %llu",
                         w, h, (unsigned long long)max_pixels);
  float *out = malloc(sizeof(float) * 3u * (size_t)w * (size_t)h);
  unsigned char *scan = malloc(4u * (size_t)w);
  if (out == NULL || scan == NULL) {
    free(out);
    free(scan);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "HDR: no memory for %d by %d pixels", w, h);
  }
  for (int y = 0; y < h; y++) {
    const char *why = hdr_scanline(d, len, &pos, w, scan);
    if (why) {
      free(out);
      free(scan);
      return ibpt_diag_set(diag, IBPT_EIMAGE, "HDR scanline %d: %s", y, why);
    }
    int row = bottom_up ? h - 1 - y : y;
    for (int x = 0; x < w; x++) hdr_rgbe(scan + 4 * x, out + 3 * ((size_t)row * w + x));
  }
  free(scan);
  *width = w;
  *height = h;
  *rgb = out;
  return 0;
}

/*
 * Reads a Radiance RGBE file (at most what `max_pixels` pixels can take,
 * refused from its size alone beyond that) with ibpt_hdr_decode(). Same
 * contract; IBPT_EIO for a file that cannot be read.
 */
int ibpt_hdr_read_rgb_capped(const char *path, uint64_t max_pixels, int *width, int *height,
                             float **rgb, ibpt_diag_t *diag) {
  if (rgb != NULL) *rgb = NULL;
  if (path == NULL) return ibpt_diag_set(diag, IBPT_EINVAL, "HDR read: missing path");
  /* Run-length data can exceed 4 bytes a pixel by a count byte per 128
   * literals and 4 bytes a scanline; the header adds at most its cap. */
  uint64_t cap64 = max_pixels * 4u + max_pixels / 32u + 4u * HDR_SIDE_MAX + 2u * HDR_HEADER_MAX;
  size_t cap = cap64 > (uint64_t)SIZE_MAX / 2 ? SIZE_MAX / 2 : (size_t)cap64;
  char *buf = NULL;
  size_t len = 0;
  char why[IBPT_WHY_MAX];
  int err = ibpt_file_read_capped(path, cap, &buf, &len, why);
  if (err) return ibpt_diag_set(diag, err, "HDR %s: %s", path, why);
  err = ibpt_hdr_decode(buf, len, max_pixels, width, height, rgb, diag);
  free(buf);
  return err;
}
