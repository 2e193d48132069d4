/*
 * 8-bit image decoders for textures: PNG through libpng and JPEG through
 * libjpeg(-turbo), from bytes in memory, into RGBA8 (top row first).
 *
 * Made for input from outside: the resolution is checked against the
 * caller's cap from the header, before any pixel buffer is allocated;
 * library errors long-jump back here and become IBPT_EIMAGE with the
 * library's message; 16-bit PNGs are reduced to 8 bits, palettes and grey
 * expanded, and a missing alpha becomes opaque.
 */
#include "ibpt/image.h"

#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <jpeglib.h>
#include <png.h>

/* Sides beyond this are refused whatever the pixel cap: they would
 * overflow libjpeg's and libpng's row arithmetic long before memory. */
#define DECODE8_MAX_SIDE 65535u

typedef struct {
  const unsigned char *data;
  size_t len, pos;
  char msg[200];
} png_src_t;

static void dec_png_error(png_structp png, png_const_charp msg) {
  png_src_t *s = png_get_error_ptr(png);
  if (s) snprintf(s->msg, sizeof(s->msg), "%s", msg ? msg : "libpng error");
  png_longjmp(png, 1);
}

static void dec_png_warning(png_structp png, png_const_charp msg) {
  (void)png;
  (void)msg;
}

static void dec_png_read(png_structp png, png_bytep out, size_t n) {
  png_src_t *s = png_get_io_ptr(png);
  if (n > s->len - s->pos) png_error(png, "truncated PNG data");
  memcpy(out, s->data + s->pos, n);
  s->pos += n;
}

/*
 * Decodes a PNG of `len` bytes into a malloc'ed width*height*4 RGBA8
 * buffer (`*rgba`, the caller frees it). More than `max_pixels` pixels:
 * IBPT_ETOOBIG from the header; malformed: IBPT_EIMAGE with a reason;
 * IBPT_ENOMEM. Nothing to free on failure.
 */
int ibpt_png_decode(const void *data, size_t len, uint64_t max_pixels, int *width, int *height,
                    uint8_t **rgba, ibpt_diag_t *diag) {
  *rgba = NULL;
  *width = *height = 0;
  if (data == NULL || len < 8 || png_sig_cmp(data, 0, 8) != 0)
    return ibpt_diag_set(diag, IBPT_EIMAGE, "not a PNG file");
  png_src_t src = {data, len, 0, {0}};
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &src, dec_png_error,
                                           dec_png_warning);
  if (!png) return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_read_struct(&png, NULL, NULL);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  uint8_t *volatile out = NULL;
  png_bytep *volatile rows = NULL;
  volatile int err = 0;
  if (setjmp(png_jmpbuf(png))) {
    free(out);
    free(rows);
    png_destroy_read_struct(&png, &info, NULL);
    if (err) return ibpt_diag_set(diag, err, "%s", err == IBPT_ETOOBIG ? src.msg : "out of memory");
    return ibpt_diag_set(diag, IBPT_EIMAGE, "PNG: %s", src.msg);
  }
  png_set_read_fn(png, &src, dec_png_read);
  /* libpng's own limits as a second line, and no huge ancillary chunks. */
  png_set_user_limits(png, DECODE8_MAX_SIDE, DECODE8_MAX_SIDE);
  png_set_chunk_malloc_max(png, 8u << 20);
  png_read_info(png, info);
  png_uint_32 w = png_get_image_width(png, info), h = png_get_image_height(png, info);
  if (w == 0 || h == 0 || (uint64_t)w * h > max_pixels) {
    snprintf(src.msg, sizeof(src.msg), "PNG of %ux%u pixels exceeds the cap of %llu",
             (unsigned)w, (unsigned)h, (unsigned long long)max_pixels);
    err = IBPT_ETOOBIG;
    png_longjmp(png, 1);
  }
  int ct = png_get_color_type(png, info), bd = png_get_bit_depth(png, info);
  if (bd == 16) png_set_strip_16(png);
  if (ct == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if (ct == PNG_COLOR_TYPE_GRAY && bd < 8) png_set_expand_gray_1_2_4_to_8(png);
  if (png_get_valid(png, info, PNG_INFO_tRNS)) png_set_tRNS_to_alpha(png);
  if (ct == PNG_COLOR_TYPE_GRAY || ct == PNG_COLOR_TYPE_GRAY_ALPHA) png_set_gray_to_rgb(png);
  png_set_filler(png, 0xff, PNG_FILLER_AFTER);
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  if (png_get_rowbytes(png, info) != (size_t)w * 4u) {
    snprintf(src.msg, sizeof(src.msg), "unexpected row layout");
    png_longjmp(png, 1);
  }
  out = malloc((size_t)w * h * 4u);
  rows = malloc(sizeof(png_bytep) * h);
  if (!out || !rows) {
    err = IBPT_ENOMEM;
    png_longjmp(png, 1);
  }
  for (png_uint_32 y = 0; y < h; y++) rows[y] = out + (size_t)y * w * 4u;
  png_read_image(png, rows);
  png_read_end(png, NULL);
  free(rows);
  png_destroy_read_struct(&png, &info, NULL);
  *rgba = out;
  *width = (int)w;
  *height = (int)h;
  return 0;
}

typedef struct {
  struct jpeg_error_mgr pub;
  jmp_buf jb;
  char msg[JMSG_LENGTH_MAX];
} jpeg_err_t;

static void dec_jpeg_error(j_common_ptr cinfo) {
  jpeg_err_t *e = (jpeg_err_t *)cinfo->err;
  (*cinfo->err->format_message)(cinfo, e->msg);
  longjmp(e->jb, 1);
}

static void dec_jpeg_message(j_common_ptr cinfo, int level) {
  (void)cinfo;
  (void)level;
}

/*
 * Decodes a baseline or progressive JPEG of `len` bytes into RGBA8 (alpha
 * 255); same contract as ibpt_png_decode.
 */
int ibpt_jpeg_decode(const void *data, size_t len, uint64_t max_pixels, int *width, int *height,
                     uint8_t **rgba, ibpt_diag_t *diag) {
  *rgba = NULL;
  *width = *height = 0;
  if (data == NULL || len < 4 || len > 0xffffffffu)
    return ibpt_diag_set(diag, IBPT_EIMAGE, "not a JPEG file");
  struct jpeg_decompress_struct ci;
  jpeg_err_t je;
  memset(&je, 0, sizeof(je));
  ci.err = jpeg_std_error(&je.pub);
  je.pub.error_exit = dec_jpeg_error;
  je.pub.emit_message = dec_jpeg_message;
  uint8_t *volatile out = NULL;
  unsigned char *volatile row = NULL;
  if (setjmp(je.jb)) {
    jpeg_destroy_decompress(&ci);
    free(out);
    free(row);
    return ibpt_diag_set(diag, IBPT_EIMAGE, "JPEG: %s", je.msg);
  }
  jpeg_create_decompress(&ci);
  jpeg_mem_src(&ci, (const unsigned char *)data, (unsigned long)len);
  jpeg_read_header(&ci, TRUE);
  uint64_t w = ci.image_width, h = ci.image_height;
  if (w == 0 || h == 0 || w > DECODE8_MAX_SIDE || h > DECODE8_MAX_SIDE || w * h > max_pixels) {
    jpeg_destroy_decompress(&ci);
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "JPEG of %llux%llu pixels exceeds the cap of %llu",
                         (unsigned long long)w, (unsigned long long)h,
                         (unsigned long long)max_pixels);
  }
  /* Progressive files buffer every coefficient: bound that memory too. */
  ci.mem->max_memory_to_use = 64L << 20;
  ci.out_color_space = JCS_RGB;
  jpeg_start_decompress(&ci);
  if (ci.output_components != 3 || ci.output_width != w || ci.output_height != h) {
    snprintf(je.msg, sizeof(je.msg), "unexpected output layout");
    longjmp(je.jb, 1);
  }
  out = malloc((size_t)w * h * 4u);
  row = malloc((size_t)w * 3u);
  if (!out || !row) {
    jpeg_destroy_decompress(&ci);
    free(out);
    free(row);
    return ibpt_diag_set(diag, IBPT_ENOMEM, "out of memory");
  }
  while (ci.output_scanline < ci.output_height) {
    size_t y = ci.output_scanline;
    JSAMPROW rp = row;
    if (jpeg_read_scanlines(&ci, &rp, 1) != 1) {
      snprintf(je.msg, sizeof(je.msg), "truncated data");
      longjmp(je.jb, 1);
    }
    for (size_t x = 0; x < w; x++) {
      uint8_t *o = out + (y * w + x) * 4u;
      o[0] = row[3 * x];
      o[1] = row[3 * x + 1];
      o[2] = row[3 * x + 2];
      o[3] = 255;
    }
  }
  jpeg_finish_decompress(&ci);
  jpeg_destroy_decompress(&ci);
  free(row);
  *rgba = out;
  *width = (int)w;
  *height = (int)h;
  return 0;
}
