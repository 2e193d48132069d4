/*
 * OpenEXR files through OpenEXRCore, the C API of OpenEXR 3.x.
 *
 * Writing: one scanline part, float32 channels, ZIP compression (16 lines
 * per chunk). A layer "pt" becomes the channels pt.R, pt.G, pt.B and the
 * main layer (name "") the channels R, G, B. OpenEXR keeps a part's
 * channel list sorted by name and packs each chunk in that order, so the
 * encoder's channel list is matched back to the caller's layers by name
 * and every channel reads straight out of the caller's interleaved RGB
 * array (pixel stride 12 bytes, line stride width * 12 bytes).
 *
 * Reading: the first part of a scanline file, HALF or FLOAT channels, which
 * the decoder converts to float32 into an interleaved RGB array.
 *
 * OpenEXRCore prints its errors to stderr unless given a handler; the
 * handler below keeps the first message of the current call (through a
 * thread-local pointer, because the library may call it with no context,
 * and calling back into a context from inside its handler could take a
 * lock the library already holds) so that it ends up in the caller's diag.
 */
#include "ibpt/image.h"

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <openexr.h>

/*
 * OpenEXR names (channels, attributes) are at most 31 bytes unless a file
 * opts into long names, which older readers reject; a layer name leaves
 * room for the ".R" suffix.
 */
#define EXR_NAME_MAX 31
#define LAYER_NAME_MAX (EXR_NAME_MAX - 2)
/*
 * A string attribute carries metadata such as a scene name or a technique;
 * readers load the whole header before any pixel, so a longer value is a
 * caller's bug rather than metadata.
 */
#define ATTR_STRING_MAX 4096
/* The main layer plus IBPT_EXR_MAX_LAYERS named ones, three channels each. */
#define WRITE_MAX_LAYERS (IBPT_EXR_MAX_LAYERS + 1)
#define WRITE_MAX_CHANNELS (WRITE_MAX_LAYERS * 3)
/* A path leaves room for the ".tmp.<pid>" suffix (at most 15 bytes). */
#define TMP_SUFFIX_MAX 32

/*
 * The first OpenEXR error message of the current call on this thread; its
 * size leaves room in a diag for the file name around it.
 */
typedef struct {
  char msg[256];
  int have;
} exr_errbuf_t;

static _Thread_local exr_errbuf_t *tls_err;

static void exr_error_handler(exr_const_context_t ctxt, exr_result_t code,
                              const char *msg) {
  (void)ctxt;
  (void)code;
  if (tls_err != NULL && !tls_err->have && msg != NULL) {
    snprintf(tls_err->msg, sizeof(tls_err->msg), "%s", msg);
    tls_err->have = 1;
  }
}

/* Formats "<what> <path>: <reason> (<EXR_ERR_...>)" into diag. */
static int exr_fail(ibpt_diag_t *diag, const exr_errbuf_t *eb, exr_result_t rv,
                    const char *what, const char *path) {
  const char *reason = eb->have ? eb->msg : exr_get_default_error_message(rv);
  return ibpt_diag_set(diag, IBPT_EIMAGE, "%s %s: %s (%s)", what, path, reason,
                       exr_get_error_code_as_string(rv));
}

/* Writing goes through our own descriptor, so that we can fsync it. The
 * write callbacks below return the bytes written or -1: OpenEXRCore's
 * exr_write_func_ptr_t contract, not an IBPT_E* code (the reason goes to
 * `error_cb`). */
typedef struct {
  int fd;
} exr_out_t;

static int64_t exr_write_fn(exr_const_context_t ctxt, void *userdata,
                            const void *buffer, uint64_t sz, uint64_t offset,
                            exr_stream_error_func_ptr_t error_cb) {
  exr_out_t *out = userdata;
  const uint8_t *p = buffer;
  uint64_t done = 0;
  while (done < sz) {
    ssize_t n =
        pwrite(out->fd, p + done, (size_t)(sz - done), (off_t)(offset + done));
    if (n < 0) {
      if (errno == EINTR)
        continue;
      if (error_cb != NULL)
        error_cb(ctxt, EXR_ERR_WRITE_IO, "write failed: %s", strerror(errno));
      return -1;
    }
    done += (uint64_t)n;
  }
  return (int64_t)done;
}

static int name_char_ok(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') ||
         (c >= '0' && c <= '9') || c == '_' || c == '-' || c == '.';
}

/*
 * A layer or attribute name: 1..max bytes of [A-Za-z0-9_.-], dots only
 * between parts (so "a.b" is a nested layer and ".a", "a.", "a..b" are not
 * names). Returns 1 when `s` is such a name.
 */
static int name_ok(const char *s, size_t max) {
  size_t n = strlen(s);
  if (n == 0 || n > max || s[0] == '.' || s[n - 1] == '.')
    return 0;
  for (size_t i = 0; i < n; i++) {
    if (!name_char_ok(s[i]) || (s[i] == '.' && s[i + 1] == '.'))
      return 0;
  }
  return 1;
}

/* Attributes that OpenEXR itself defines for a scanline part. */
static int attr_reserved(const char *key) {
  static const char *const reserved[] = {
      "channels",
      "compression",
      "dataWindow",
      "displayWindow",
      "lineOrder",
      "pixelAspectRatio",
      "screenWindowCenter",
      "screenWindowWidth",
      "name",
      "type",
      "version",
      "chunkCount",
      "tiles",
  };
  for (size_t i = 0; i < sizeof(reserved) / sizeof(reserved[0]); i++) {
    if (strcmp(key, reserved[i]) == 0)
      return 1;
  }
  return 0;
}

static int validate_write(const char *path, int width, int height,
                          const ibpt_exr_layer_t *layers, int num_layers,
                          const ibpt_exr_attr_t *attrs, int num_attrs,
                          ibpt_diag_t *diag) {
  if (path == NULL || path[0] == '\0')
    return ibpt_diag_set(diag, IBPT_EINVAL, "EXR write: no path given");
  if (strlen(path) > PATH_MAX - TMP_SUFFIX_MAX)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "EXR write: path is longer than %d bytes",
                         PATH_MAX - TMP_SUFFIX_MAX);
  if (width < 1 || width > IBPT_EXR_MAX_SIDE || height < 1 ||
      height > IBPT_EXR_MAX_SIDE)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "EXR write %s: size %d by %d is outside 1..%d", path,
                         width, height, IBPT_EXR_MAX_SIDE);
  if (layers == NULL || num_layers < 1 || num_layers > WRITE_MAX_LAYERS)
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "EXR write %s: %d layers; need 1..%d (the main "
                         "layer and up to %d named ones)",
                         path, num_layers, WRITE_MAX_LAYERS,
                         IBPT_EXR_MAX_LAYERS);
  int named = 0;
  for (int i = 0; i < num_layers; i++) {
    const char *name = layers[i].name;
    if (name == NULL)
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: layer %d has no name (use \"\" "
                           "for the main R, G, B)",
                           path, i);
    if (name[0] != '\0' && !name_ok(name, LAYER_NAME_MAX))
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: layer name \"%.64s\" is not 1..%d "
                           "of [A-Za-z0-9_.-] with dots between parts",
                           path, name, LAYER_NAME_MAX);
    if (layers[i].rgb == NULL)
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: layer \"%s\" has no pixels", path,
                           name);
    if (name[0] != '\0' && ++named > IBPT_EXR_MAX_LAYERS)
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: more than %d named layers", path,
                           IBPT_EXR_MAX_LAYERS);
    for (int j = 0; j < i; j++) {
      if (strcmp(layers[j].name, name) == 0)
        return ibpt_diag_set(diag, IBPT_EINVAL,
                             "EXR write %s: layer \"%s\" given twice", path,
                             name);
    }
  }
  if (num_attrs < 0 || (num_attrs > 0 && attrs == NULL))
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "EXR write %s: %d attributes but no array", path,
                         num_attrs);
  for (int i = 0; i < num_attrs; i++) {
    const char *key = attrs[i].key;
    if (key == NULL || !name_ok(key, EXR_NAME_MAX))
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: attribute %d key \"%.64s\" is not "
                           "1..%d of [A-Za-z0-9_.-]",
                           path, i, key ? key : "(null)", EXR_NAME_MAX);
    if (attr_reserved(key))
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: attribute \"%s\" is OpenEXR's own",
                           path, key);
    int kind = attrs[i].kind;
    if (kind < IBPT_EXR_ATTR_STRING || kind > IBPT_EXR_ATTR_CHROMATICITIES)
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: attribute \"%s\" has kind %d",
                           path, key, kind);
    if ((kind == IBPT_EXR_ATTR_M44F || kind == IBPT_EXR_ATTR_CHROMATICITIES) &&
        attrs[i].mval == NULL)
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: attribute \"%s\" has no values",
                           path, key);
    if (kind == IBPT_EXR_ATTR_STRING &&
        (attrs[i].sval == NULL || strlen(attrs[i].sval) > ATTR_STRING_MAX))
      return ibpt_diag_set(diag, IBPT_EINVAL,
                           "EXR write %s: string attribute \"%s\" is missing "
                           "or longer than %d bytes",
                           path, key, ATTR_STRING_MAX);
    for (int j = 0; j < i; j++) {
      if (strcmp(attrs[j].key, key) == 0)
        return ibpt_diag_set(diag, IBPT_EINVAL,
                             "EXR write %s: attribute \"%s\" given twice", path,
                             key);
    }
  }
  return 0;
}

/* A channel we write: its name and where its first sample lives. */
typedef struct {
  char name[EXR_NAME_MAX + 1];
  const float *base; /* layer's rgb + component */
} out_channel_t;

/* Defines the part, its channels and attributes, and writes the header. */
static exr_result_t write_header(exr_context_t ctx, int width, int height,
                                 const out_channel_t *chans, int num_chans,
                                 const ibpt_exr_attr_t *attrs, int num_attrs) {
  int part = 0;
  exr_result_t rv = exr_add_part(ctx, NULL, EXR_STORAGE_SCANLINE, &part);
  if (rv == EXR_ERR_SUCCESS)
    rv = exr_initialize_required_attr_simple(ctx, part, width, height,
                                             EXR_COMPRESSION_ZIP);
  for (int i = 0; rv == EXR_ERR_SUCCESS && i < num_chans; i++)
    rv = exr_add_channel(ctx, part, chans[i].name, EXR_PIXEL_FLOAT,
                         EXR_PERCEPTUALLY_LOGARITHMIC, 1, 1);
  for (int i = 0; rv == EXR_ERR_SUCCESS && i < num_attrs; i++) {
    const ibpt_exr_attr_t *a = &attrs[i];
    switch (a->kind) {
    case IBPT_EXR_ATTR_INT:
      rv = exr_attr_set_int(ctx, part, a->key, a->ival);
      break;
    case IBPT_EXR_ATTR_FLOAT:
      rv = exr_attr_set_float(ctx, part, a->key, a->fval);
      break;
    case IBPT_EXR_ATTR_M44F: {
      exr_attr_m44f_t m;
      memcpy(m.m, a->mval, sizeof(m.m));
      rv = exr_attr_set_m44f(ctx, part, a->key, &m);
      break;
    }
    case IBPT_EXR_ATTR_CHROMATICITIES: {
      exr_attr_chromaticities_t c = {a->mval[0], a->mval[1], a->mval[2],
                                     a->mval[3], a->mval[4], a->mval[5],
                                     a->mval[6], a->mval[7]};
      rv = exr_attr_set_chromaticities(ctx, part, a->key, &c);
      break;
    }
    default:
      rv = exr_attr_set_string(ctx, part, a->key, a->sval);
      break;
    }
  }
  if (rv == EXR_ERR_SUCCESS)
    rv = exr_write_header(ctx);
  return rv;
}

/*
 * Points every channel of the encoder at its samples for the chunk that
 * starts at row `row` (0 is the top row). Returns 0, or IBPT_EINVAL when
 * the encoder lists a channel we did not define.
 */
static int bind_encode_channels(exr_encode_pipeline_t *enc,
                                const out_channel_t *chans, int num_chans,
                                int width, int row) {
  for (int i = 0; i < enc->channel_count; i++) {
    exr_coding_channel_info_t *c = &enc->channels[i];
    const out_channel_t *src = NULL;
    for (int j = 0; j < num_chans; j++) {
      if (strcmp(c->channel_name, chans[j].name) == 0) {
        src = &chans[j];
        break;
      }
    }
    if (src == NULL)
      return IBPT_EINVAL;
    c->user_bytes_per_element = 4;
    c->user_data_type = EXR_PIXEL_FLOAT;
    c->user_pixel_stride = 3 * (int32_t)sizeof(float);
    c->user_line_stride = width * 3 * (int32_t)sizeof(float);
    c->encode_from_ptr =
        (const uint8_t *)(src->base + (size_t)row * (size_t)width * 3);
  }
  return 0;
}

/*
 * OpenEXRCore's ZIP compressor (3.1 and later, up to the fix of OpenEXR
 * issue #2306) keeps its zlib bytes when they are exactly as long as the
 * packed pixels, but a reader takes a chunk whose size equals its packed
 * size for uncompressed data: that chunk reads back as random floats. It
 * happens for nearly incompressible chunks (noisy renders at low sample
 * counts, small films), a few times in a thousand. This wrapper runs the
 * library's compressor and, in that case, stores the packed pixels
 * instead, which is what the format means by a chunk of that size. The
 * library's routine is kept in `encoding_user_data`.
 */
typedef exr_result_t (*exr_compress_fn_t)(exr_encode_pipeline_t *);

typedef struct {
  exr_compress_fn_t compress;
} compress_hook_t;

static exr_result_t compress_not_ambiguous(exr_encode_pipeline_t *enc) {
  const compress_hook_t *hook = enc->encoding_user_data;
  exr_result_t rv = hook->compress(enc);
  if (rv == EXR_ERR_SUCCESS && enc->compressed_buffer != NULL &&
      enc->compressed_buffer != enc->packed_buffer &&
      enc->compressed_bytes == enc->packed_bytes &&
      enc->compressed_alloc_size >= enc->packed_bytes)
    memcpy(enc->compressed_buffer, enc->packed_buffer,
           (size_t)enc->packed_bytes);
  return rv;
}

/* Encodes and writes every scanline chunk of part 0. */
static exr_result_t write_pixels(exr_context_t ctx, int width, int height,
                                 const out_channel_t *chans, int num_chans) {
  exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
  compress_hook_t hook = {NULL};
  int have_enc = 0;
  int32_t lines = 0;
  exr_result_t rv = exr_get_scanlines_per_chunk(ctx, 0, &lines);
  if (rv == EXR_ERR_SUCCESS && lines < 1)
    rv = EXR_ERR_INVALID_ARGUMENT;
  for (int y = 0; rv == EXR_ERR_SUCCESS && y < height; y += lines) {
    exr_chunk_info_t cinfo;
    rv = exr_write_scanline_chunk_info(ctx, 0, y, &cinfo);
    if (rv != EXR_ERR_SUCCESS)
      break;
    if (!have_enc) {
      rv = exr_encoding_initialize(ctx, 0, &cinfo, &enc);
      if (rv != EXR_ERR_SUCCESS)
        break;
      have_enc = 1;
    } else {
      rv = exr_encoding_update(ctx, 0, &cinfo, &enc);
      if (rv != EXR_ERR_SUCCESS)
        break;
    }
    if (bind_encode_channels(&enc, chans, num_chans, width, cinfo.start_y) !=
        0) {
      exr_error_handler(NULL, EXR_ERR_INVALID_ARGUMENT,
                        "encoder lists a channel that was not defined");
      rv = EXR_ERR_INVALID_ARGUMENT;
      break;
    }
    if (y == 0) {
      rv = exr_encoding_choose_default_routines(ctx, 0, &enc);
      if (rv != EXR_ERR_SUCCESS)
        break;
      if (enc.compress_fn != NULL) {
        hook.compress = enc.compress_fn;
        enc.encoding_user_data = &hook;
        enc.compress_fn = compress_not_ambiguous;
      }
    }
    rv = exr_encoding_run(ctx, 0, &enc);
  }
  if (have_enc) {
    exr_result_t drv = exr_encoding_destroy(ctx, &enc);
    if (rv == EXR_ERR_SUCCESS)
      rv = drv;
  }
  return rv;
}

/* Fills `chans` from the caller's layers; returns how many. */
static int make_channels(const ibpt_exr_layer_t *layers, int num_layers,
                         out_channel_t chans[WRITE_MAX_CHANNELS]) {
  int num_chans = 0;
  for (int i = 0; i < num_layers; i++) {
    for (int c = 0; c < 3; c++) {
      out_channel_t *oc = &chans[num_chans++];
      const char *name = layers[i].name;
      snprintf(oc->name, sizeof(oc->name), "%s%s%c", name,
               name[0] != '\0' ? "." : "", "RGB"[c]);
      oc->base = layers[i].rgb + c;
    }
  }
  return num_chans;
}

/*
 * Encodes the whole file through `write_fn` (given `userdata`); `name`
 * only labels the context. Returns EXR_ERR_SUCCESS or the first error,
 * its message in `eb`.
 */
static exr_result_t encode_all(const char *name, void *userdata,
                               exr_write_func_ptr_t write_fn, int width,
                               int height, const ibpt_exr_layer_t *layers,
                               int num_layers, const ibpt_exr_attr_t *attrs,
                               int num_attrs, exr_errbuf_t *eb) {
  out_channel_t chans[WRITE_MAX_CHANNELS];
  int num_chans = make_channels(layers, num_layers, chans);
  exr_errbuf_t *saved = tls_err;
  tls_err = eb;
  exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
  init.error_handler_fn = exr_error_handler;
  init.user_data = userdata;
  init.write_fn = write_fn;

  exr_context_t ctx = NULL;
  exr_result_t rv = exr_start_write(&ctx, name, EXR_WRITE_FILE_DIRECTLY, &init);
  if (rv == EXR_ERR_SUCCESS)
    rv = write_header(ctx, width, height, chans, num_chans, attrs, num_attrs);
  if (rv == EXR_ERR_SUCCESS)
    rv = write_pixels(ctx, width, height, chans, num_chans);
  if (ctx != NULL) {
    /* exr_finish writes the chunk offset table of a complete file. */
    exr_result_t frv = exr_finish(&ctx);
    if (rv == EXR_ERR_SUCCESS)
      rv = frv;
  }
  tls_err = saved;
  return rv;
}

/*
 * Writes `path` through "<path>.tmp.<pid>", renamed into place once the
 * file is complete and synced; on failure the temporary file is removed
 * and `path` is left as it was. Borrows `layers` and `attrs`; keeps
 * nothing. Returns 0, IBPT_EINVAL for bad arguments, or IBPT_EIMAGE with
 * the file and OpenEXR's (or the system's) reason in `diag`.
 */
int ibpt_exr_write(const char *path, int width, int height,
                   const ibpt_exr_layer_t *layers, int num_layers,
                   const ibpt_exr_attr_t *attrs, int num_attrs,
                   ibpt_diag_t *diag) {
  int err = validate_write(path, width, height, layers, num_layers, attrs,
                           num_attrs, diag);
  if (err != 0)
    return err;

  char tmp[PATH_MAX];
  snprintf(tmp, sizeof(tmp), "%s.tmp.%ld", path, (long)getpid());
  exr_out_t out;
  out.fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (out.fd < 0)
    return ibpt_diag_set(diag, IBPT_EIMAGE, "cannot create EXR %s: %s", tmp,
                         strerror(errno));

  exr_errbuf_t eb = {.have = 0};
  exr_result_t rv = encode_all(tmp, &out, exr_write_fn, width, height, layers,
                               num_layers, attrs, num_attrs, &eb);
  if (rv != EXR_ERR_SUCCESS) {
    close(out.fd);
    unlink(tmp);
    return exr_fail(diag, &eb, rv, "cannot write EXR", path);
  }
  const char *step = "sync";
  int ok = fsync(out.fd) == 0;
  if (close(out.fd) != 0 && ok) {
    ok = 0;
    step = "close";
  }
  if (ok && rename(tmp, path) != 0) {
    ok = 0;
    step = "rename into place";
  }
  if (!ok) {
    int e = errno;
    unlink(tmp);
    return ibpt_diag_set(diag, IBPT_EIMAGE, "cannot write EXR %s: %s: %s", path,
                         step, strerror(e));
  }
  return 0;
}

/* An EXR being encoded into memory, at most `max` bytes. */
typedef struct {
  char *base;
  size_t len, cap, max;
  int too_big;
} exr_mem_t;

/* The first allocation of an in-memory file; it doubles from there. */
#define MEM_INITIAL ((size_t)1 << 20)

static int64_t exr_mem_write_fn(exr_const_context_t ctxt, void *userdata,
                                const void *buffer, uint64_t sz,
                                uint64_t offset,
                                exr_stream_error_func_ptr_t error_cb) {
  exr_mem_t *m = userdata;
  if (offset > m->max || sz > m->max - offset) {
    m->too_big = 1;
    if (error_cb != NULL)
      error_cb(ctxt, EXR_ERR_WRITE_IO, "larger than the %zu bytes allowed",
               m->max);
    return -1;
  }
  size_t end = (size_t)(offset + sz);
  if (end > m->cap) {
    size_t cap = m->cap ? m->cap : MEM_INITIAL;
    while (cap < end)
      cap = cap > m->max / 2 ? m->max : cap * 2;
    char *g = realloc(m->base, cap);
    if (g == NULL) {
      if (error_cb != NULL)
        error_cb(ctxt, EXR_ERR_OUT_OF_MEMORY, "out of memory");
      return -1;
    }
    m->base = g;
    m->cap = cap;
  }
  if (offset > m->len) /* a hole: OpenEXR fills the offset table later */
    memset(m->base + m->len, 0, (size_t)offset - m->len);
  memcpy(m->base + offset, buffer, (size_t)sz);
  if (end > m->len)
    m->len = end;
  return (int64_t)sz;
}

int ibpt_exr_encode(int width, int height, const ibpt_exr_layer_t *layers,
                    int num_layers, const ibpt_exr_attr_t *attrs, int num_attrs,
                    size_t max_bytes, ibpt_buf_t *out, ibpt_diag_t *diag) {
  out->base = NULL;
  out->len = 0;
  int err = validate_write("(memory)", width, height, layers, num_layers,
                           attrs, num_attrs, diag);
  if (err != 0)
    return err;
  exr_mem_t m = {NULL, 0, 0, max_bytes, 0};
  exr_errbuf_t eb = {.have = 0};
  exr_result_t rv = encode_all("(memory)", &m, exr_mem_write_fn, width, height,
                               layers, num_layers, attrs, num_attrs, &eb);
  if (rv != EXR_ERR_SUCCESS) {
    free(m.base);
    if (m.too_big)
      return ibpt_diag_set(diag, IBPT_ETOOBIG,
                           "EXR encode: larger than the %zu bytes allowed",
                           max_bytes);
    return exr_fail(diag, &eb, rv, "cannot encode EXR", "in memory");
  }
  out->base = m.base;
  out->len = m.len;
  return 0;
}

/* Opens `path` for reading with our error handler. */
static exr_result_t open_read(const char *path, exr_context_t *ctx) {
  exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
  init.error_handler_fn = exr_error_handler;
  *ctx = NULL;
  return exr_start_read(ctx, path, &init);
}

/*
 * Checks that part 0 of an open file is a scanline image within the caps
 * and finds the channels `<layer>.R/G/B`; fills idx with their positions
 * in the channel list.
 */
static int check_read_part(exr_context_t ctx, const char *path,
                           const char *layer, exr_attr_box2i_t *dw, int idx[3],
                           ibpt_diag_t *diag) {
  exr_storage_t storage;
  exr_result_t rv = exr_get_storage(ctx, 0, &storage);
  if (rv != EXR_ERR_SUCCESS)
    return ibpt_diag_set(diag, IBPT_EIMAGE, "cannot read EXR %s: %s", path,
                         exr_get_default_error_message(rv));
  if (storage != EXR_STORAGE_SCANLINE)
    return ibpt_diag_set(diag, IBPT_EIMAGE,
                         "cannot read EXR %s: only scanline images are "
                         "read, not tiled or deep ones",
                         path);
  rv = exr_get_data_window(ctx, 0, dw);
  if (rv != EXR_ERR_SUCCESS)
    return ibpt_diag_set(diag, IBPT_EIMAGE, "cannot read EXR %s: %s", path,
                         exr_get_default_error_message(rv));
  int64_t w = (int64_t)dw->max.x - dw->min.x + 1;
  int64_t h = (int64_t)dw->max.y - dw->min.y + 1;
  if (w < 1 || h < 1)
    return ibpt_diag_set(diag, IBPT_EIMAGE,
                         "cannot read EXR %s: empty data window", path);
  if (w > IBPT_EXR_MAX_SIDE || h > IBPT_EXR_MAX_SIDE)
    return ibpt_diag_set(diag, IBPT_ETOOBIG,
                         "EXR %s is %" PRId64 " by %" PRId64
                         " pixels; at most %d per side are read",
                         path, w, h, IBPT_EXR_MAX_SIDE);

  const exr_attr_chlist_t *chl = NULL;
  rv = exr_get_channels(ctx, 0, &chl);
  if (rv != EXR_ERR_SUCCESS || chl == NULL)
    return ibpt_diag_set(diag, IBPT_EIMAGE,
                         "cannot read EXR %s: no channel list", path);
  if (chl->num_channels > IBPT_EXR_MAX_CHANNELS)
    return ibpt_diag_set(diag, IBPT_ETOOBIG,
                         "EXR %s has %d channels; at most %d are read", path,
                         chl->num_channels, IBPT_EXR_MAX_CHANNELS);
  for (int c = 0; c < 3; c++) {
    char want[EXR_NAME_MAX + 3];
    snprintf(want, sizeof(want), "%s%s%c", layer, layer[0] ? "." : "",
             "RGB"[c]);
    idx[c] = -1;
    for (int i = 0; i < chl->num_channels; i++) {
      if (strcmp(chl->entries[i].name.str, want) == 0) {
        idx[c] = i;
        break;
      }
    }
    if (idx[c] < 0) {
      /* The channels it does have, as many as fit beside the path. */
      char have[200] = "";
      size_t used = 0;
      for (int i = 0; i < chl->num_channels && used < sizeof(have); i++) {
        int n = snprintf(have + used, sizeof(have) - used, "%s%s",
                         i ? ", " : "", chl->entries[i].name.str);
        if (n < 0)
          break;
        used += (size_t)n;
      }
      return ibpt_diag_set(diag, IBPT_EIMAGE,
                           "EXR %s has no channel \"%s\" (it has: %s)", path,
                           want, have);
    }
    const exr_attr_chlist_entry_t *e = &chl->entries[idx[c]];
    if (e->pixel_type != EXR_PIXEL_HALF && e->pixel_type != EXR_PIXEL_FLOAT)
      return ibpt_diag_set(diag, IBPT_EIMAGE,
                           "EXR %s: channel \"%s\" holds integers; only half "
                           "and float channels are read",
                           path, want);
    if (e->x_sampling != 1 || e->y_sampling != 1)
      return ibpt_diag_set(diag, IBPT_EIMAGE,
                           "EXR %s: channel \"%s\" is subsampled", path, want);
  }
  return 0;
}

/* Decodes every scanline chunk of part 0 into `rgb` (w*h*3 floats). */
static exr_result_t read_pixels(exr_context_t ctx, const exr_attr_box2i_t *dw,
                                const int idx[3], int w, float *rgb) {
  const exr_attr_chlist_t *chl = NULL;
  exr_result_t rv = exr_get_channels(ctx, 0, &chl);
  int32_t lines = 0;
  if (rv == EXR_ERR_SUCCESS)
    rv = exr_get_scanlines_per_chunk(ctx, 0, &lines);
  if (rv == EXR_ERR_SUCCESS && lines < 1)
    rv = EXR_ERR_INVALID_ARGUMENT;
  exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
  int have_dec = 0;
  for (int64_t y = dw->min.y; rv == EXR_ERR_SUCCESS && y <= dw->max.y;
       y += lines) {
    exr_chunk_info_t cinfo;
    rv = exr_read_scanline_chunk_info(ctx, 0, (int)y, &cinfo);
    if (rv != EXR_ERR_SUCCESS)
      break;
    if (!have_dec) {
      rv = exr_decoding_initialize(ctx, 0, &cinfo, &dec);
      if (rv != EXR_ERR_SUCCESS)
        break;
      have_dec = 1;
    } else {
      rv = exr_decoding_update(ctx, 0, &cinfo, &dec);
      if (rv != EXR_ERR_SUCCESS)
        break;
    }
    int64_t row = (int64_t)cinfo.start_y - dw->min.y;
    if (row < 0 || row + cinfo.height > (int64_t)dw->max.y - dw->min.y + 1) {
      rv = EXR_ERR_CORRUPT_CHUNK;
      break;
    }
    for (int i = 0; i < dec.channel_count; i++) {
      exr_coding_channel_info_t *c = &dec.channels[i];
      c->decode_to_ptr = NULL;
      for (int k = 0; k < 3; k++) {
        if (strcmp(c->channel_name, chl->entries[idx[k]].name.str) != 0)
          continue;
        c->user_bytes_per_element = 4;
        c->user_data_type = EXR_PIXEL_FLOAT;
        c->user_pixel_stride = 3 * (int32_t)sizeof(float);
        c->user_line_stride = w * 3 * (int32_t)sizeof(float);
        c->decode_to_ptr =
            (uint8_t *)(rgb + (size_t)row * (size_t)w * 3 + (size_t)k);
      }
    }
    if (y == dw->min.y) {
      rv = exr_decoding_choose_default_routines(ctx, 0, &dec);
      if (rv != EXR_ERR_SUCCESS)
        break;
    }
    rv = exr_decoding_run(ctx, 0, &dec);
  }
  if (have_dec) {
    exr_result_t drv = exr_decoding_destroy(ctx, &dec);
    if (rv == EXR_ERR_SUCCESS)
      rv = drv;
  }
  return rv;
}

/* Reads the layer once the arguments are checked; see below. */
static int read_rgb(const char *path, const char *layer, uint64_t max_pixels, int *width,
                    int *height, float **rgb, exr_errbuf_t *eb,
                    ibpt_diag_t *diag) {
  exr_context_t ctx = NULL;
  exr_result_t rv = open_read(path, &ctx);
  if (rv != EXR_ERR_SUCCESS)
    return exr_fail(diag, eb, rv, "cannot read EXR", path);

  exr_attr_box2i_t dw;
  int idx[3];
  int err = check_read_part(ctx, path, layer, &dw, idx, diag);
  if (err != 0) {
    exr_finish(&ctx);
    return err;
  }
  int w = dw.max.x - dw.min.x + 1;
  int h = dw.max.y - dw.min.y + 1;
  if ((uint64_t)w * (uint64_t)h > max_pixels) {
    exr_finish(&ctx);
    return ibpt_diag_set(diag, IBPT_ETOOBIG, "EXR %s: %d by %d pixels exceed the cap of %llu", path,
                         w, h, (unsigned long long)max_pixels);
  }
  float *buf = calloc((size_t)w * (size_t)h * 3, sizeof(float));
  if (buf == NULL) {
    exr_finish(&ctx);
    return ibpt_diag_set(diag, IBPT_ENOMEM,
                         "EXR %s: no memory for %d by %d pixels", path, w, h);
  }
  rv = read_pixels(ctx, &dw, idx, w, buf);
  exr_finish(&ctx);
  if (rv != EXR_ERR_SUCCESS) {
    free(buf);
    return exr_fail(diag, eb, rv, "cannot read EXR", path);
  }
  *width = w;
  *height = h;
  *rgb = buf;
  return 0;
}

/*
 * Reads channels `<layer>.R/G/B` of part 0 of a scanline EXR into a
 * malloc'ed array of width*height*3 floats, top row of the data window
 * first; the caller frees *rgb. Returns 0; IBPT_EINVAL for bad arguments;
 * IBPT_ETOOBIG when the data window or channel list exceeds the caps;
 * IBPT_ENOMEM; IBPT_EIMAGE for a missing channel, an unsupported or
 * corrupt file, with the reason in `diag`. *rgb is NULL on failure.
 */
int ibpt_exr_read_rgb(const char *path, const char *layer, int *width,
                      int *height, float **rgb, ibpt_diag_t *diag) {
  return ibpt_exr_read_rgb_capped(path, layer, UINT64_MAX, width, height, rgb, diag);
}

/* ibpt_exr_read_rgb() refusing, before any pixel is allocated, an image
 * of more than `max_pixels` pixels (IBPT_ETOOBIG). */
int ibpt_exr_read_rgb_capped(const char *path, const char *layer, uint64_t max_pixels, int *width,
                             int *height, float **rgb, ibpt_diag_t *diag) {
  if (rgb != NULL)
    *rgb = NULL;
  if (path == NULL || path[0] == '\0' || layer == NULL || width == NULL ||
      height == NULL || rgb == NULL)
    return ibpt_diag_set(diag, IBPT_EINVAL, "EXR read: missing argument");
  if (layer[0] != '\0' && !name_ok(layer, LAYER_NAME_MAX))
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "EXR read %s: \"%.64s\" is not a layer name", path,
                         layer);
  exr_errbuf_t eb = {.have = 0};
  exr_errbuf_t *saved = tls_err;
  tls_err = &eb;
  int err = read_rgb(path, layer, max_pixels, width, height, rgb, &eb, diag);
  tls_err = saved;
  return err;
}

/* Reads the attribute once the arguments are checked; see below. */
static int read_attr(const char *path, const char *key, int *ival, char *sval,
                     int sval_len, exr_errbuf_t *eb, ibpt_diag_t *diag) {
  exr_context_t ctx = NULL;
  exr_result_t rv = open_read(path, &ctx);
  if (rv != EXR_ERR_SUCCESS)
    return exr_fail(diag, eb, rv, "cannot read EXR", path);

  int err = 0;
  const exr_attribute_t *attr = NULL;
  rv = exr_get_attribute_by_name(ctx, 0, key, &attr);
  if (rv == EXR_ERR_NO_ATTR_BY_NAME || (rv == EXR_ERR_SUCCESS && !attr)) {
    err = ibpt_diag_set(diag, IBPT_EIMAGE, "EXR %s: attribute %.64s not found",
                        path, key);
  } else if (rv != EXR_ERR_SUCCESS) {
    err = exr_fail(diag, eb, rv, "cannot read EXR", path);
  } else if (attr->type == EXR_ATTR_INT && ival != NULL) {
    *ival = attr->i;
    if (sval != NULL)
      snprintf(sval, (size_t)sval_len, "%d", (int)attr->i);
  } else if (attr->type == EXR_ATTR_STRING && sval != NULL) {
    const exr_attr_string_t *s = attr->string;
    int32_t n = (s != NULL && s->str != NULL) ? s->length : 0;
    if (n < 0 || n >= sval_len) {
      err = ibpt_diag_set(diag, IBPT_ETOOBIG,
                          "EXR %s: attribute %.64s is %d bytes; the buffer "
                          "holds %d with the NUL",
                          path, key, (int)n, sval_len);
    } else {
      if (n > 0)
        memcpy(sval, s->str, (size_t)n);
      sval[n] = '\0';
    }
  } else {
    err = ibpt_diag_set(diag, IBPT_EIMAGE,
                        "EXR %s: attribute %.64s has type %s, expected %s",
                        path, key, attr->type_name ? attr->type_name : "?",
                        ival != NULL && sval != NULL ? "int or string"
                        : ival != NULL               ? "int"
                                                     : "string");
  }
  exr_finish(&ctx);
  return err;
}

/*
 * Reads header attribute `key` of part 0. An int attribute needs `ival`
 * (and, when `sval` is given too, also goes there as decimal text); a
 * string attribute needs `sval` with room for it and its NUL. Pass NULL
 * for the one you do not expect, so that a wrong type is an error.
 * Returns 0; IBPT_EINVAL for bad arguments; IBPT_EIMAGE when the file
 * cannot be read, the attribute is missing ("attribute X not found") or
 * has another type; IBPT_ETOOBIG when the string does not fit in `sval`.
 */
int ibpt_exr_read_attr(const char *path, const char *key, int *ival, char *sval,
                       int sval_len, ibpt_diag_t *diag) {
  if (path == NULL || path[0] == '\0' || key == NULL || key[0] == '\0' ||
      (ival == NULL && sval == NULL) || (sval != NULL && sval_len < 1))
    return ibpt_diag_set(diag, IBPT_EINVAL,
                         "EXR attribute read: missing argument");
  exr_errbuf_t eb = {.have = 0};
  exr_errbuf_t *saved = tls_err;
  tls_err = &eb;
  int err = read_attr(path, key, ival, sval, sval_len, &eb, diag);
  tls_err = saved;
  return err;
}
