/*
 * Image files: OpenEXR through OpenEXRCore (the C API) and PNG previews
 * through libpng.
 */
#ifndef IBPT_IMAGE_H
#define IBPT_IMAGE_H

#include <stddef.h>
#include <stdint.h>

#include "ibpt/base.h"

/* At most this many RGB layers in one EXR besides the main R, G, B. */
#define IBPT_EXR_MAX_LAYERS 8
/* Caps when reading an EXR from outside. */
#define IBPT_EXR_MAX_SIDE 16384
#define IBPT_EXR_MAX_CHANNELS 64

/* One RGB layer: `rgb` holds width*height*3 floats, row-major, top row
 * first. An empty name means the main R, G, B channels. */
typedef struct {
  const char *name; /* e.g. "pt" gives pt.R, pt.G, pt.B */
  const float *rgb;
} ibpt_exr_layer_t;

/* The kinds of header attribute ibpt writes (the values of `kind`). */
typedef enum {
  IBPT_EXR_ATTR_STRING = 0,         /* sval */
  IBPT_EXR_ATTR_INT = 1,            /* ival */
  IBPT_EXR_ATTR_FLOAT = 2,          /* fval */
  IBPT_EXR_ATTR_M44F = 3,           /* mval: 16 floats (Imath order: points are row vectors, p' = p M) */
  IBPT_EXR_ATTR_CHROMATICITIES = 4  /* mval: 8 floats, red/green/blue/white x, y */
} ibpt_exr_attr_kind_t;

typedef struct {
  const char *key; /* e.g. "ibpt.technique" */
  int kind;        /* ibpt_exr_attr_kind_t */
  int ival;
  const char *sval;
  float fval;
  const float *mval;
} ibpt_exr_attr_t;

/*
 * Writes a scanline EXR (float32 channels, ZIP compression) with the given
 * layers and header attributes. Nothing is kept; `path` is written whole
 * (through a temporary file renamed into place, so a reader never sees a
 * half-written image).
 */
int ibpt_exr_write(const char *path, int width, int height,
                   const ibpt_exr_layer_t *layers, int num_layers,
                   const ibpt_exr_attr_t *attrs, int num_attrs,
                   ibpt_diag_t *diag);

/*
 * Encodes the same EXR as ibpt_exr_write() into memory: `out->base` is
 * malloc'ed (the caller frees it) and holds `out->len` bytes. Encoding
 * stops with IBPT_ETOOBIG once the file would pass `max_bytes`, so the
 * caller bounds the memory it takes. Borrows `layers` and `attrs`.
 * Returns 0, IBPT_EINVAL, IBPT_ETOOBIG or IBPT_EIMAGE (nothing to free).
 */
int ibpt_exr_encode(int width, int height, const ibpt_exr_layer_t *layers,
                    int num_layers, const ibpt_exr_attr_t *attrs, int num_attrs,
                    size_t max_bytes, ibpt_buf_t *out, ibpt_diag_t *diag);

/* A render's camera, for the EXR's worldToCamera and worldToNDC: the
 * lens centre, an orthonormal frame (right, up, forward = the viewing
 * direction) and the film's half extents at unit distance. */
typedef struct {
  float origin[3], right[3], up[3], forward[3];
  float tan_half_w, tan_half_h;
} ibpt_exr_camera_t;

/*
 * What the EXR of a render holds: the one schema of `ibpt-render` and of
 * the farm's images. Channels R, G, B (the image: the PT pass and the LT
 * pass, each normalised by its own sample count), pt.R/G/B and lt.R/G/B
 * (each pass alone, for the passes the render has); attributes
 * chromaticities (Rec.709 primaries, D65: the renderer's linear RGB),
 * software, capDate (UTC) and utcOffset 0, worldToCamera and worldToNDC
 * (OpenEXR's conventions: camera space x right, y up, +z the viewing
 * direction; NDC (0,0) the top-left and (1,1) the bottom-right corner of
 * the film), and ibpt.spp_pt, ibpt.spp_lt, ibpt.technique, ibpt.seed,
 * ibpt.scene, ibpt.max_depth, ibpt.render_seconds (a float), ibpt.version,
 * ibpt.pt_boost when set, on the farm ibpt.job and ibpt.job_name, and for
 * a frame of an animation ibpt.frame.
 */
typedef struct {
  int width, height;
  const float *rgb;     /* width*height*3 floats */
  const float *pt, *lt; /* each pass alone; NULL for a pass the render has not */
  uint64_t spp_pt, spp_lt;
  const char *technique; /* "pt", "lt" or "ibpt" */
  uint32_t seed;
  uint32_t max_depth;
  uint32_t pt_boost;    /* ibpt's PT multiplier map K; 0: not written */
  const char *scene;    /* the scene's name ("" if unknown) */
  const char *job;      /* the farm's job id, NULL from ibpt-render */
  const char *job_name; /* the farm's job name, NULL from ibpt-render */
  double render_seconds;
  const ibpt_exr_camera_t *camera; /* NULL: no camera matrices */
  int64_t created;      /* capDate as Unix seconds; 0: now */
  int has_frame;        /* a frame of an animation: ibpt.frame = frame */
  int32_t frame;
} ibpt_render_exr_t;

/* Encodes a render's EXR into memory (as ibpt_exr_encode(), at most
 * `max_bytes`). Returns 0, IBPT_EINVAL, IBPT_ETOOBIG or IBPT_EIMAGE. */
int ibpt_render_exr_encode(const ibpt_render_exr_t *r, size_t max_bytes, ibpt_buf_t *out, ibpt_diag_t *diag);

/* Writes a render's EXR to `path` (as ibpt_exr_write(): atomically). */
int ibpt_render_exr_write(const char *path, const ibpt_render_exr_t *r, ibpt_diag_t *diag);

/* The world-to-camera and world-to-NDC matrices of `c` (16 floats each,
 * Imath order), as the render EXR stores them. */
void ibpt_render_exr_matrices(const ibpt_exr_camera_t *c, float world_to_camera[16], float world_to_ndc[16]);

/*
 * Reads the three channels `<layer>.R/G/B` (layer "" for plain R, G, B) of
 * a float or half EXR into a malloc'ed width*height*3 array that the
 * caller frees. Refuses images larger than the caps above.
 */
int ibpt_exr_read_rgb(const char *path, const char *layer, int *width,
                      int *height, float **rgb, ibpt_diag_t *diag);

/* ibpt_exr_read_rgb() that refuses, from the header and before any pixel
 * is allocated, an image of more than `max_pixels` pixels (IBPT_ETOOBIG):
 * for files from outside, such as a scene's environment map. */
int ibpt_exr_read_rgb_capped(const char *path, const char *layer, uint64_t max_pixels, int *width,
                             int *height, float **rgb, ibpt_diag_t *diag);

/*
 * Reads an int attribute (`ival` given) or a string attribute (copied into
 * `sval`, `sval_len` bytes with the NUL) of an EXR's header.
 */
int ibpt_exr_read_attr(const char *path, const char *key, int *ival,
                       char *sval, int sval_len, ibpt_diag_t *diag);

/*
 * Decodes `len` bytes of a Radiance RGBE (.hdr) image into a malloc'ed
 * width*height*3 array of linear floats, top row first, that the caller
 * frees; an image of more than `max_pixels` pixels is refused
 * (IBPT_ETOOBIG) from its resolution line, before anything is allocated.
 * IBPT_EIMAGE names what is wrong with a malformed file. Made for input
 * from outside: every length is checked before it is used.
 */
int ibpt_hdr_decode(const void *data, size_t len, uint64_t max_pixels, int *width, int *height,
                    float **rgb, ibpt_diag_t *diag);

/* Reads a .hdr file (refused from its size alone when larger than
 * `max_pixels` pixels can be) and decodes it with ibpt_hdr_decode(). */
int ibpt_hdr_read_rgb_capped(const char *path, uint64_t max_pixels, int *width, int *height,
                             float **rgb, ibpt_diag_t *diag);

/*
 * Writes an 8-bit sRGB PNG of linear `rgb` (width*height*3 floats) scaled
 * by 2^exposure, clamped, and encoded with the sRGB transfer curve.
 */
int ibpt_png_write(const char *path, int width, int height, const float *rgb,
                   float exposure, ibpt_diag_t *diag);

/*
 * Encodes the same PNG as ibpt_png_write() into memory: `out->base` is
 * malloc'ed (the caller frees it), at most `max_bytes` long, else
 * IBPT_ETOOBIG. Returns 0, IBPT_EINVAL, IBPT_ENOMEM, IBPT_ETOOBIG or
 * IBPT_EIMAGE (nothing to free on failure).
 */
int ibpt_png_encode(int width, int height, const float *rgb, float exposure,
                    size_t max_bytes, ibpt_buf_t *out, ibpt_diag_t *diag);

/*
 * Decodes `len` bytes of a PNG (any bit depth, palette, grey or alpha)
 * into a malloc'ed width*height*4 RGBA8 array, top row first, that the
 * caller frees (16 bits are reduced to 8, a missing alpha is 255). An
 * image of more than `max_pixels` pixels is refused (IBPT_ETOOBIG) from
 * its header, before any pixel memory; malformed data give IBPT_EIMAGE
 * with a reason. For input from outside; nothing to free on failure.
 */
int ibpt_png_decode(const void *data, size_t len, uint64_t max_pixels, int *width, int *height,
                    uint8_t **rgba, ibpt_diag_t *diag);

/* The same for a JPEG (baseline or progressive; decoded to RGB, alpha
 * 255), through libjpeg. */
int ibpt_jpeg_decode(const void *data, size_t len, uint64_t max_pixels, int *width, int *height,
                     uint8_t **rgba, ibpt_diag_t *diag);

#endif
