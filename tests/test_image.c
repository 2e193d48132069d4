/*
 * Image files: EXR round trips through ibpt_exr_write / ibpt_exr_read_rgb /
 * ibpt_exr_read_attr (checked bit for bit, and against OpenEXRCore's own
 * view of the file), EXR files written here directly with OpenEXRCore
 * (half channels, a data window away from the origin), error cases, and
 * PNG codes read back with libpng.
 */
#include "ibpt/image.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <png.h>
#include <stdint.h>
#include <sys/stat.h>
#include <unistd.h>

#include <OpenEXR/openexr.h>

#include "test_util.h"

/* A pixel cap large enough for the resolution line to pass its own side
 * check and meet the cap (60000^2 > this). */
#define IBPT_ENV_CAP_TEST (4096u * 2048u)

static char g_dir[64];

/* A path inside the test's scratch directory, in a static rotating slot. */
static const char *tpath(const char *name) {
  static char bufs[4][256];
  static int next;
  char *b = bufs[next++ % 4];
  snprintf(b, sizeof(bufs[0]), "%s/%s", g_dir, name);
  return b;
}

static int file_exists(const char *path) {
  struct stat st;
  return stat(path, &st) == 0;
}

static void tmp_name(char *buf, size_t n, const char *path) {
  snprintf(buf, n, "%s.tmp.%ld", path, (long)getpid());
}

static void write_bytes(const char *path, const void *data, size_t len) {
  FILE *f = fopen(path, "wb");
  ASSERT(f != NULL);
  ASSERT_EQ_INT(fwrite(data, 1, len, f), len);
  ASSERT_EQ_INT(fclose(f), 0);
}

static void *read_bytes(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  ASSERT(f != NULL);
  ASSERT_EQ_INT(fseek(f, 0, SEEK_END), 0);
  long n = ftell(f);
  ASSERT(n > 0);
  rewind(f);
  void *data = malloc((size_t)n);
  ASSERT(data != NULL);
  ASSERT_EQ_INT(fread(data, 1, (size_t)n, f), n);
  fclose(f);
  *len = (size_t)n;
  return data;
}

/* Redirects stderr into a file, so that a test can check nothing is said. */
static int g_saved_stderr = -1;

static void stderr_capture_begin(void) {
  fflush(stderr);
  g_saved_stderr = dup(2);
  ASSERT(g_saved_stderr >= 0);
  int fd = open(tpath("stderr.txt"), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  ASSERT(fd >= 0);
  ASSERT(dup2(fd, 2) == 2);
  close(fd);
}

/* Restores stderr and returns how many bytes were written to it. */
static long stderr_capture_end(void) {
  fflush(stderr);
  ASSERT(dup2(g_saved_stderr, 2) == 2);
  close(g_saved_stderr);
  struct stat st;
  ASSERT_EQ_INT(stat(tpath("stderr.txt"), &st), 0);
  unlink(tpath("stderr.txt"));
  return (long)st.st_size;
}

/* Layer `l` of the round-trip image: distinct in x, y, channel and layer. */
static float pattern(int l, int x, int y, int c) {
  float v = (float)(l * 50000 + y * 1000 + x) + 0.25f * (float)c;
  return l == 2 ? -v : v;
}

#define RT_W 37
#define RT_H 23

static float *make_layer(int l, int w, int h) {
  float *p = malloc(sizeof(float) * (size_t)w * (size_t)h * 3);
  ASSERT(p != NULL);
  for (int y = 0; y < h; y++)
    for (int x = 0; x < w; x++)
      for (int c = 0; c < 3; c++)
        p[((size_t)y * (size_t)w + (size_t)x) * 3 + (size_t)c] =
            pattern(l, x, y, c);
  return p;
}

static void check_layer(const char *path, const char *name, const float *want,
                        int w, int h) {
  ibpt_diag_t d = {{0}};
  int rw = 0, rh = 0;
  float *got = NULL;
  int rc = ibpt_exr_read_rgb(path, name, &rw, &rh, &got, &d);
  if (rc != 0)
    fprintf(stderr, "read %s layer \"%s\": %s\n", path, name, d.msg);
  ASSERT_EQ_INT(rc, 0);
  ASSERT_EQ_INT(rw, w);
  ASSERT_EQ_INT(rh, h);
  ASSERT(got != NULL);
  for (size_t i = 0; i < (size_t)w * (size_t)h * 3; i++) {
    if (memcmp(&got[i], &want[i], sizeof(float)) != 0) {
      fprintf(stderr,
              "layer \"%s\" sample %zu (x %zu, y %zu, c %zu): %.9g "
              "vs %.9g\n",
              name, i, (i / 3) % (size_t)w, (i / 3) / (size_t)w, i % 3, got[i],
              want[i]);
      ASSERT(0);
    }
  }
  free(got);
}

/* OpenEXRCore's own view of a file we wrote: the layout we promise. */
static void check_exr_layout(const char *path, int w, int h) {
  exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
  exr_context_t ctx = NULL;
  ASSERT_EQ_INT(exr_start_read(&ctx, path, &init), EXR_ERR_SUCCESS);
  int parts = 0;
  ASSERT_EQ_INT(exr_get_count(ctx, &parts), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(parts, 1);
  exr_storage_t st;
  ASSERT_EQ_INT(exr_get_storage(ctx, 0, &st), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(st, EXR_STORAGE_SCANLINE);
  exr_compression_t comp;
  ASSERT_EQ_INT(exr_get_compression(ctx, 0, &comp), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(comp, EXR_COMPRESSION_ZIP);
  int32_t lines = 0;
  ASSERT_EQ_INT(exr_get_scanlines_per_chunk(ctx, 0, &lines), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(lines, 16);
  exr_attr_box2i_t dw;
  ASSERT_EQ_INT(exr_get_data_window(ctx, 0, &dw), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(dw.min.x, 0);
  ASSERT_EQ_INT(dw.min.y, 0);
  ASSERT_EQ_INT(dw.max.x, w - 1);
  ASSERT_EQ_INT(dw.max.y, h - 1);
  const exr_attr_chlist_t *chl = NULL;
  ASSERT_EQ_INT(exr_get_channels(ctx, 0, &chl), EXR_ERR_SUCCESS);
  static const char *const sorted[] = {"B",    "G",    "R",    "lt.B", "lt.G",
                                       "lt.R", "pt.B", "pt.G", "pt.R"};
  ASSERT_EQ_INT(chl->num_channels, 9);
  for (int i = 0; i < 9; i++) {
    ASSERT(strcmp(chl->entries[i].name.str, sorted[i]) == 0);
    ASSERT_EQ_INT(chl->entries[i].pixel_type, EXR_PIXEL_FLOAT);
  }
  int32_t v = 0;
  ASSERT_EQ_INT(exr_attr_get_int(ctx, 0, "ibpt.seed", &v), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(v, -7);
  exr_finish(&ctx);
}

static void test_exr_roundtrip(void) {
  const char *path = tpath("rt.exr");
  /* The caller's order is not OpenEXR's sorted channel order. */
  float *main_l = make_layer(0, RT_W, RT_H);
  float *pt = make_layer(1, RT_W, RT_H);
  float *lt = make_layer(2, RT_W, RT_H);
  ibpt_exr_layer_t layers[] = {{"pt", pt}, {"", main_l}, {"lt", lt}};
  char secs[32];
  snprintf(secs, sizeof(secs), "%.3f", 12.3456);
  ibpt_exr_attr_t attrs[] = {
      {"ibpt.spp_pt", 1, 64, NULL, 0, NULL},
      {"ibpt.spp_lt", 1, 32, NULL, 0, NULL},
      {"ibpt.technique", 0, 0, "bdpt-mis", 0, NULL},
      {"ibpt.seed", 1, -7, NULL, 0, NULL},
      {"ibpt.scene", 0, 0, "scenes/cornell box.json", 0, NULL},
      {"ibpt.render_seconds", 0, 0, secs, 0, NULL},
      {"ibpt.empty", 0, 0, "", 0, NULL},
  };
  ibpt_diag_t d = {{0}};
  int rc = ibpt_exr_write(path, RT_W, RT_H, layers, 3, attrs,
                          (int)(sizeof(attrs) / sizeof(attrs[0])), &d);
  if (rc != 0)
    fprintf(stderr, "write: %s\n", d.msg);
  ASSERT_EQ_INT(rc, 0);
  char tmp[300];
  tmp_name(tmp, sizeof(tmp), path);
  ASSERT(!file_exists(tmp));

  check_exr_layout(path, RT_W, RT_H);
  check_layer(path, "", main_l, RT_W, RT_H);
  check_layer(path, "pt", pt, RT_W, RT_H);
  check_layer(path, "lt", lt, RT_W, RT_H);

  int iv = 0;
  char sv[64];
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_pt", &iv, NULL, 0, &d), 0);
  ASSERT_EQ_INT(iv, 64);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.spp_lt", &iv, NULL, 0, &d), 0);
  ASSERT_EQ_INT(iv, 32);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.seed", &iv, NULL, 0, &d), 0);
  ASSERT_EQ_INT(iv, -7);
  ASSERT_EQ_INT(
      ibpt_exr_read_attr(path, "ibpt.technique", NULL, sv, (int)sizeof(sv), &d),
      0);
  ASSERT(strcmp(sv, "bdpt-mis") == 0);
  ASSERT_EQ_INT(
      ibpt_exr_read_attr(path, "ibpt.scene", NULL, sv, (int)sizeof(sv), &d), 0);
  ASSERT(strcmp(sv, "scenes/cornell box.json") == 0);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.render_seconds", NULL, sv,
                                   (int)sizeof(sv), &d),
                0);
  ASSERT(strcmp(sv, "12.346") == 0);
  ASSERT_EQ_INT(
      ibpt_exr_read_attr(path, "ibpt.empty", NULL, sv, (int)sizeof(sv), &d), 0);
  ASSERT(strcmp(sv, "") == 0);
  /* With both outputs, an int also comes back as text. */
  iv = 0;
  ASSERT_EQ_INT(
      ibpt_exr_read_attr(path, "ibpt.seed", &iv, sv, (int)sizeof(sv), &d), 0);
  ASSERT_EQ_INT(iv, -7);
  ASSERT(strcmp(sv, "-7") == 0);

  /* Attribute errors. */
  rc = ibpt_exr_read_attr(path, "ibpt.missing", &iv, NULL, 0, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT_STR_CONTAINS(d.msg, "attribute ibpt.missing not found");
  rc = ibpt_exr_read_attr(path, "ibpt.technique", &iv, NULL, 0, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT_STR_CONTAINS(d.msg, "ibpt.technique");
  rc = ibpt_exr_read_attr(path, "ibpt.spp_pt", NULL, sv, (int)sizeof(sv), &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  rc = ibpt_exr_read_attr(path, "ibpt.technique", NULL, sv, 8, &d);
  ASSERT_EQ_INT(rc, IBPT_ETOOBIG);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.technique", NULL, sv, 9, &d), 0);
  ASSERT(strcmp(sv, "bdpt-mis") == 0);
  rc = ibpt_exr_read_attr(path, "compression", &iv, sv, (int)sizeof(sv), &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT_EQ_INT(ibpt_exr_read_attr(path, "ibpt.seed", NULL, NULL, 0, &d),
                IBPT_EINVAL);

  /* A missing layer names the channel it looked for. */
  int w = 0, h = 0;
  float *rgb = (float *)&w;
  rc = ibpt_exr_read_rgb(path, "nope", &w, &h, &rgb, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT(rgb == NULL);
  ASSERT_STR_CONTAINS(d.msg, "\"nope.R\"");
  ASSERT_STR_CONTAINS(d.msg, path);

  /* Rewriting replaces the file whole. */
  ibpt_exr_layer_t one[] = {{"", pt}};
  ASSERT_EQ_INT(ibpt_exr_write(path, RT_W, RT_H, one, 1, NULL, 0, &d), 0);
  check_layer(path, "", pt, RT_W, RT_H);
  rc = ibpt_exr_read_rgb(path, "pt", &w, &h, &rgb, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT_STR_CONTAINS(d.msg, "pt.R");
  rc = ibpt_exr_read_attr(path, "ibpt.seed", &iv, NULL, 0, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);

  unlink(path);
  free(main_l);
  free(pt);
  free(lt);
}

/*
 * Random bits do not compress, so ZIP chunks are stored raw; a 1x1 and a
 * 1-row image are the smallest cases; the full set of layers is the
 * largest.
 */
static void test_exr_shapes(void) {
  static const int sizes[][2] = {{64, 40}, {1, 1}, {17, 1}, {1, 33}};
  uint64_t s = 0x9E3779B97F4A7C15ull;
  for (size_t k = 0; k < sizeof(sizes) / sizeof(sizes[0]); k++) {
    int w = sizes[k][0], h = sizes[k][1];
    size_t n = (size_t)w * (size_t)h * 3;
    float *a = malloc(n * sizeof(float));
    ASSERT(a != NULL);
    for (size_t i = 0; i < n; i++) {
      s ^= s << 13;
      s ^= s >> 7;
      s ^= s << 17;
      a[i] = (float)((double)(s >> 11) / 9007199254740992.0 - 0.5) * 2e6f;
    }
    const char *path = tpath("noise.exr");
    ibpt_exr_layer_t layers[IBPT_EXR_MAX_LAYERS + 1];
    char names[IBPT_EXR_MAX_LAYERS][24];
    layers[0].name = "";
    layers[0].rgb = a;
    for (int l = 0; l < IBPT_EXR_MAX_LAYERS; l++) {
      snprintf(names[l], sizeof(names[l]), "layer%d.sub", l);
      layers[l + 1].name = names[l];
      layers[l + 1].rgb = a;
    }
    ibpt_diag_t d = {{0}};
    int rc = ibpt_exr_write(path, w, h, layers, IBPT_EXR_MAX_LAYERS + 1, NULL,
                            0, &d);
    if (rc != 0)
      fprintf(stderr, "write %dx%d: %s\n", w, h, d.msg);
    ASSERT_EQ_INT(rc, 0);
    check_layer(path, "", a, w, h);
    check_layer(path, "layer7.sub", a, w, h);
    unlink(path);
    free(a);
  }
}

/* Writes R, G, B (half) and pt.R/G/B (float) with OpenEXRCore directly. */
static void write_half_exr(const char *path, const exr_attr_box2i_t *dw,
                           exr_compression_t comp, const float *rgb) {
  int w = dw->max.x - dw->min.x + 1;
  int h = dw->max.y - dw->min.y + 1;
  exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
  exr_context_t ctx = NULL;
  ASSERT_EQ_INT(exr_start_write(&ctx, path, EXR_WRITE_FILE_DIRECTLY, &init),
                EXR_ERR_SUCCESS);
  int part = -1;
  ASSERT_EQ_INT(exr_add_part(ctx, NULL, EXR_STORAGE_SCANLINE, &part),
                EXR_ERR_SUCCESS);
  exr_attr_v2f_t swc = {.x = 0.f, .y = 0.f};
  ASSERT_EQ_INT(exr_initialize_required_attr(ctx, part, dw, dw, 1.f, &swc, 1.f,
                                             EXR_LINEORDER_INCREASING_Y, comp),
                EXR_ERR_SUCCESS);
  static const char *const names[] = {"R", "G", "B", "pt.R", "pt.G", "pt.B"};
  for (int i = 0; i < 6; i++)
    ASSERT_EQ_INT(exr_add_channel(ctx, part, names[i],
                                  i < 3 ? EXR_PIXEL_HALF : EXR_PIXEL_FLOAT,
                                  EXR_PERCEPTUALLY_LOGARITHMIC, 1, 1),
                  EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(exr_write_header(ctx), EXR_ERR_SUCCESS);
  int32_t lines = 0;
  ASSERT_EQ_INT(exr_get_scanlines_per_chunk(ctx, part, &lines),
                EXR_ERR_SUCCESS);
  exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
  for (int y = dw->min.y; y <= dw->max.y; y += lines) {
    exr_chunk_info_t ci;
    ASSERT_EQ_INT(exr_write_scanline_chunk_info(ctx, part, y, &ci),
                  EXR_ERR_SUCCESS);
    if (y == dw->min.y)
      ASSERT_EQ_INT(exr_encoding_initialize(ctx, part, &ci, &enc),
                    EXR_ERR_SUCCESS);
    else
      ASSERT_EQ_INT(exr_encoding_update(ctx, part, &ci, &enc), EXR_ERR_SUCCESS);
    for (int i = 0; i < enc.channel_count; i++) {
      exr_coding_channel_info_t *c = &enc.channels[i];
      const char *nm = c->channel_name;
      int comp_i = nm[strlen(nm) - 1] == 'R'   ? 0
                   : nm[strlen(nm) - 1] == 'G' ? 1
                                               : 2;
      c->user_bytes_per_element = 4;
      c->user_data_type = EXR_PIXEL_FLOAT;
      c->user_pixel_stride = 12;
      c->user_line_stride = w * 12;
      c->encode_from_ptr =
          (const uint8_t *)(rgb + (size_t)(ci.start_y - dw->min.y) * w * 3 +
                            comp_i);
    }
    if (y == dw->min.y)
      ASSERT_EQ_INT(exr_encoding_choose_default_routines(ctx, part, &enc),
                    EXR_ERR_SUCCESS);
    ASSERT_EQ_INT(exr_encoding_run(ctx, part, &enc), EXR_ERR_SUCCESS);
  }
  ASSERT_EQ_INT(exr_encoding_destroy(ctx, &enc), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(exr_finish(&ctx), EXR_ERR_SUCCESS);
  (void)h;
}

/* Half channels, and a data window that starts at (3, -5), not (0, 0). */
static void test_exr_half_window(void) {
  static const exr_compression_t comps[] = {
      EXR_COMPRESSION_ZIP, EXR_COMPRESSION_NONE, EXR_COMPRESSION_PIZ};
  exr_attr_box2i_t dw = {.min = {.x = 3, .y = -5}, .max = {.x = 7, .y = 14}};
  int w = 5, h = 20;
  float *rgb = malloc(sizeof(float) * (size_t)w * (size_t)h * 3);
  ASSERT(rgb != NULL);
  /* x + 8y + c/4 is exact in half precision for these sizes. */
  for (int y = 0; y < h; y++)
    for (int x = 0; x < w; x++)
      for (int c = 0; c < 3; c++)
        rgb[((size_t)y * (size_t)w + (size_t)x) * 3 + (size_t)c] =
            (float)(x + 8 * y) + 0.25f * (float)c;
  for (size_t k = 0; k < sizeof(comps) / sizeof(comps[0]); k++) {
    const char *path = tpath("half.exr");
    write_half_exr(path, &dw, comps[k], rgb);
    check_layer(path, "", rgb, w, h);
    check_layer(path, "pt", rgb, w, h);
    unlink(path);
  }
  free(rgb);
}

static void test_exr_errors(void) {
  float px[6 * 4 * 3] = {0};
  ibpt_exr_layer_t main_l[] = {{"", px}};
  ibpt_diag_t d = {{0}};
  const char *path = tpath("err.exr");

  /* Bad arguments. */
  ASSERT_EQ_INT(ibpt_exr_write(path, 0, 4, main_l, 1, NULL, 0, &d),
                IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 0, main_l, 1, NULL, 0, &d),
                IBPT_EINVAL);
  ASSERT_EQ_INT(
      ibpt_exr_write(path, IBPT_EXR_MAX_SIDE + 1, 4, main_l, 1, NULL, 0, &d),
      IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, main_l, 0, NULL, 0, &d),
                IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, NULL, 1, NULL, 0, &d), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_exr_write(NULL, 6, 4, main_l, 1, NULL, 0, &d),
                IBPT_EINVAL);
  ibpt_exr_layer_t many[IBPT_EXR_MAX_LAYERS + 2];
  char names[IBPT_EXR_MAX_LAYERS + 2][24];
  for (int i = 0; i < IBPT_EXR_MAX_LAYERS + 2; i++) {
    snprintf(names[i], sizeof(names[i]), "l%d", i);
    many[i].name = names[i];
    many[i].rgb = px;
  }
  ASSERT_EQ_INT(
      ibpt_exr_write(path, 6, 4, many, IBPT_EXR_MAX_LAYERS + 2, NULL, 0, &d),
      IBPT_EINVAL);
  /* MAX_LAYERS + 1 entries pass with the main layer among them, not without. */
  ASSERT_EQ_INT(
      ibpt_exr_write(path, 6, 4, many, IBPT_EXR_MAX_LAYERS + 1, NULL, 0, &d),
      IBPT_EINVAL);
  ASSERT_STR_CONTAINS(d.msg, "named layers");
  static const char *const bad_names[] = {
      ".pt", "pt.", "p..t", "p t", "p/t", "a-name-that-is-far-too-long-xy"};
  for (size_t i = 0; i < sizeof(bad_names) / sizeof(bad_names[0]); i++) {
    ibpt_exr_layer_t l[] = {{bad_names[i], px}};
    ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, l, 1, NULL, 0, &d), IBPT_EINVAL);
    ASSERT_STR_CONTAINS(d.msg, "layer name");
  }
  ibpt_exr_layer_t nullname[] = {{NULL, px}};
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, nullname, 1, NULL, 0, &d),
                IBPT_EINVAL);
  ibpt_exr_layer_t nopix[] = {{"pt", NULL}};
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, nopix, 1, NULL, 0, &d), IBPT_EINVAL);
  ibpt_exr_layer_t dup[] = {{"pt", px}, {"pt", px}};
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, dup, 2, NULL, 0, &d), IBPT_EINVAL);
  ibpt_exr_attr_t reserved[] = {{"compression", 1, 3, NULL, 0, NULL}};
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, main_l, 1, reserved, 1, &d),
                IBPT_EINVAL);
  ibpt_exr_attr_t nostr[] = {{"ibpt.scene", 0, 0, NULL, 0, NULL}};
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, main_l, 1, nostr, 1, &d),
                IBPT_EINVAL);
  ibpt_exr_attr_t dupattr[] = {{"ibpt.a", 1, 1, NULL, 0, NULL}, {"ibpt.a", 1, 2, NULL, 0, NULL}};
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, main_l, 1, dupattr, 2, &d),
                IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_exr_write(path, 6, 4, main_l, 1, NULL, 1, &d),
                IBPT_EINVAL);
  ASSERT(!file_exists(path));

  stderr_capture_begin();

  /* A directory that does not exist: an error naming it, no temp file. */
  const char *nodir = tpath("no-such-dir/out.exr");
  int rc = ibpt_exr_write(nodir, 6, 4, main_l, 1, NULL, 0, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT_STR_CONTAINS(d.msg, "no-such-dir/out.exr");
  char tmp[300];
  tmp_name(tmp, sizeof(tmp), nodir);
  ASSERT(!file_exists(tmp));

  /* The last step fails (a directory is in the way): temp file removed. */
  const char *blocked = tpath("blocked.exr");
  ASSERT_EQ_INT(mkdir(blocked, 0755), 0);
  write_bytes(tpath("blocked.exr/keep"), "x", 1);
  rc = ibpt_exr_write(blocked, 6, 4, main_l, 1, NULL, 0, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT_STR_CONTAINS(d.msg, "blocked.exr");
  tmp_name(tmp, sizeof(tmp), blocked);
  ASSERT(!file_exists(tmp));
  unlink(tpath("blocked.exr/keep"));
  rmdir(blocked);

  /* Files that are not EXR images. */
  int w = 0, h = 0;
  float *rgb = NULL;
  static const unsigned char garbage[] = "this is not an EXR file at all\n";
  const char *gpath = tpath("garbage.exr");
  write_bytes(gpath, garbage, sizeof(garbage));
  rc = ibpt_exr_read_rgb(gpath, "", &w, &h, &rgb, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT(rgb == NULL);
  ASSERT_STR_CONTAINS(d.msg, gpath);
  ASSERT_STR_CONTAINS(d.msg, "EXR_ERR_");
  int iv = 0;
  rc = ibpt_exr_read_attr(gpath, "ibpt.seed", &iv, NULL, 0, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT_STR_CONTAINS(d.msg, gpath);
  write_bytes(gpath, "", 0);
  rc = ibpt_exr_read_rgb(gpath, "", &w, &h, &rgb, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  /* The EXR magic and version followed by garbage. */
  static const unsigned char bad_header[] = {0x76, 0x2f, 0x31, 0x01, 2, 0, 0,
                                             0,    'x',  'y',  'z',  0, 1, 2};
  write_bytes(gpath, bad_header, sizeof(bad_header));
  rc = ibpt_exr_read_rgb(gpath, "", &w, &h, &rgb, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT(rgb == NULL);
  unlink(gpath);
  rc = ibpt_exr_read_rgb(tpath("absent.exr"), "", &w, &h, &rgb, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT_STR_CONTAINS(d.msg, "absent.exr");

  /* A valid file cut short: the header reads, the pixels do not. */
  float big[40 * 40 * 3];
  for (size_t i = 0; i < sizeof(big) / sizeof(big[0]); i++)
    big[i] = (float)(i % 977) * 0.37f;
  ibpt_exr_layer_t bl[] = {{"", big}};
  const char *full = tpath("full.exr");
  ASSERT_EQ_INT(ibpt_exr_write(full, 40, 40, bl, 1, NULL, 0, &d), 0);
  size_t len = 0;
  unsigned char *bytes = read_bytes(full, &len);
  const char *cut = tpath("cut.exr");
  write_bytes(cut, bytes, len / 2);
  rc = ibpt_exr_read_rgb(cut, "", &w, &h, &rgb, &d);
  ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  ASSERT(rgb == NULL);
  ASSERT_STR_CONTAINS(d.msg, "cut.exr");
  /* Flipped bytes inside the compressed pixel data. */
  for (size_t i = len / 2; i < len; i += 7)
    bytes[i] ^= 0x5a;
  write_bytes(cut, bytes, len);
  rc = ibpt_exr_read_rgb(cut, "", &w, &h, &rgb, &d);
  if (rc == 0)
    free(rgb);
  else
    ASSERT_EQ_INT(rc, IBPT_EIMAGE);
  free(bytes);
  unlink(cut);
  unlink(full);

  /* OpenEXRCore said nothing on stderr: every reason went to the diag. */
  ASSERT_EQ_INT(stderr_capture_end(), 0);

  ASSERT_EQ_INT(ibpt_exr_read_rgb(path, NULL, &w, &h, &rgb, &d), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &w, &h, NULL, &d), IBPT_EINVAL);
}

/* The code the PNG writer promises for linear `v` times `scale`. */
static int expected_code(float v, double scale) {
  double x = (double)v * scale;
  if (!(x > 0.0))
    return 0;
  if (x > 1.0)
    x = 1.0;
  double s = x <= 0.0031308 ? 12.92 * x : 1.055 * pow(x, 1.0 / 2.4) - 0.055;
  return (int)floor(s * 255.0 + 0.5);
}

/* Reads an 8-bit RGB PNG with libpng, no transforms; checks its sRGB chunk. */
static unsigned char *read_png(const char *path, int *w, int *h) {
  FILE *fp = fopen(path, "rb");
  ASSERT(fp != NULL);
  png_structp png =
      png_create_read_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
  ASSERT(png != NULL);
  png_infop info = png_create_info_struct(png);
  ASSERT(info != NULL);
  if (setjmp(png_jmpbuf(png))) {
    fprintf(stderr, "libpng failed to read %s\n", path);
    abort();
  }
  png_init_io(png, fp);
  png_read_info(png, info);
  ASSERT_EQ_INT(png_get_bit_depth(png, info), 8);
  ASSERT_EQ_INT(png_get_color_type(png, info), PNG_COLOR_TYPE_RGB);
  ASSERT_EQ_INT(png_get_interlace_type(png, info), PNG_INTERLACE_NONE);
  int intent = -1;
  ASSERT(png_get_sRGB(png, info, &intent) != 0);
  ASSERT_EQ_INT(intent, PNG_sRGB_INTENT_PERCEPTUAL);
  *w = (int)png_get_image_width(png, info);
  *h = (int)png_get_image_height(png, info);
  ASSERT_EQ_INT(png_get_rowbytes(png, info), (size_t)*w * 3);
  unsigned char *px = malloc((size_t)*w * (size_t)*h * 3);
  ASSERT(px != NULL);
  for (int y = 0; y < *h; y++)
    png_read_row(png, px + (size_t)y * (size_t)*w * 3, NULL);
  png_read_end(png, NULL);
  png_destroy_read_struct(&png, &info, NULL);
  fclose(fp);
  return px;
}

static void test_png(void) {
  /* 4x2 pixels: the edge cases of the curve, clamping and NaN. */
  const float v[24] = {0.0f,   0.0031308f, 0.5f,    1.0f,  2.0f,     NAN,
                       -1.0f,  0.25f,      0.18f,   1e-4f, INFINITY, 0.75f,
                       0.001f, 0.0015654f, 0.01f,   0.1f,  0.4f,     0.45f,
                       0.9f,   -INFINITY,  0.0001f, 0.33f, 0.66f,    0.0031f};
  static const float exposures[] = {1.0f, 0.0f, -2.5f};
  const char *path = tpath("out.png");
  for (size_t k = 0; k < sizeof(exposures) / sizeof(exposures[0]); k++) {
    ibpt_diag_t d = {{0}};
    int rc = ibpt_png_write(path, 4, 2, v, exposures[k], &d);
    if (rc != 0)
      fprintf(stderr, "png: %s\n", d.msg);
    ASSERT_EQ_INT(rc, 0);
    char tmp[300];
    tmp_name(tmp, sizeof(tmp), path);
    ASSERT(!file_exists(tmp));
    int w = 0, h = 0;
    unsigned char *px = read_png(path, &w, &h);
    ASSERT_EQ_INT(w, 4);
    ASSERT_EQ_INT(h, 2);
    double scale = exp2((double)exposures[k]);
    for (int i = 0; i < 24; i++) {
      if (px[i] != expected_code(v[i], scale)) {
        fprintf(stderr, "exposure %g sample %d (%g): %d vs %d\n",
                (double)exposures[k], i, (double)v[i], px[i],
                expected_code(v[i], scale));
        ASSERT(0);
      }
    }
    if (exposures[k] == 1.0f) {
      /* Spot checks that do not depend on the formula above. */
      ASSERT_EQ_INT(px[0], 0);    /* 0 */
      ASSERT_EQ_INT(px[2], 255);  /* 0.5 * 2 = 1 */
      ASSERT_EQ_INT(px[3], 255);  /* 1 * 2, clamped */
      ASSERT_EQ_INT(px[5], 0);    /* NaN */
      ASSERT_EQ_INT(px[6], 0);    /* negative */
      ASSERT_EQ_INT(px[10], 255); /* +inf */
      ASSERT_EQ_INT(px[19], 0);   /* -inf */
      ASSERT_EQ_INT(px[13], 10);  /* 2 * 0.0015654: 12.92 x 255 = 10.3 */
      ASSERT_EQ_INT(px[7], 188);  /* 2 * 0.25: 0.73536 * 255 = 187.52 */
    }
    if (exposures[k] == 0.0f) {
      ASSERT_EQ_INT(px[1], 10);  /* the linear segment's end, 10.3 */
      ASSERT_EQ_INT(px[2], 188); /* 0.5 */
      ASSERT_EQ_INT(px[3], 255); /* 1 */
      ASSERT_EQ_INT(px[4], 255); /* 2, clamped */
    }
    free(px);
  }
  unlink(path);

  ibpt_diag_t d = {{0}};
  ASSERT_EQ_INT(ibpt_png_write(path, 0, 2, v, 0.f, &d), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_png_write(path, 4, 2, NULL, 0.f, &d), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_png_write(path, 4, 2, v, NAN, &d), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_png_write(path, 4, 2, v, INFINITY, &d), IBPT_EINVAL);
  ASSERT(!file_exists(path));
  const char *nodir = tpath("no-such-dir/out.png");
  ASSERT_EQ_INT(ibpt_png_write(nodir, 4, 2, v, 0.f, &d), IBPT_EIMAGE);
  ASSERT_STR_CONTAINS(d.msg, "no-such-dir/out.png");
  const char *blocked = tpath("blocked.png");
  ASSERT_EQ_INT(mkdir(blocked, 0755), 0);
  write_bytes(tpath("blocked.png/keep"), "x", 1);
  ASSERT_EQ_INT(ibpt_png_write(blocked, 4, 2, v, 0.f, &d), IBPT_EIMAGE);
  char tmp[300];
  tmp_name(tmp, sizeof(tmp), blocked);
  ASSERT(!file_exists(tmp));
  unlink(tpath("blocked.png/keep"));
  rmdir(blocked);
}

/* ---- Radiance RGBE ---- */

/* Builds an HDR file in memory: header, resolution line, pixel bytes. */
static size_t hdr_build(unsigned char *out, const char *header, const char *res,
                        const unsigned char *pix, size_t npix) {
  size_t n = (size_t)sprintf((char *)out, "%s\n%s\n", header, res);
  memcpy(out + n, pix, npix);
  return n + npix;
}

static void test_hdr(void) {
  unsigned char buf[4096];
  int w, h;
  float *rgb;
  ibpt_diag_t d = {{0}};
  /* Flat, 2x2, top row first: (128,64,32,129) is (1, 0.5, 0.25); e = 0
   * is black; (255,0,0,136) is 255. */
  const unsigned char flat[16] = {128, 64, 32, 129, 0, 0, 0, 0, 255, 0, 0, 136, 1, 2, 3, 128};
  size_t n = hdr_build(buf, "#?RADIANCE\nFORMAT=32-bit_rle_rgbe\nEXPOSURE=1.0\n", "-Y 2 +X 2", flat, 16);
  ASSERT_EQ_INT(ibpt_hdr_decode(buf, n, 100, &w, &h, &rgb, &d), 0);
  ASSERT_EQ_INT(w, 2);
  ASSERT_EQ_INT(h, 2);
  const float want[12] = {1, 0.5f, 0.25f, 0, 0, 0, 255, 0, 0, 1 / 256.f, 2 / 256.f, 3 / 256.f};
  for (int i = 0; i < 12; i++) ASSERT_NEAR(rgb[i], want[i], 1e-7);
  free(rgb);
  /* Bottom row first: the rows swap. */
  n = hdr_build(buf, "#?RGBE\n", "+Y 2 +X 2", flat, 16);
  ASSERT_EQ_INT(ibpt_hdr_decode(buf, n, 100, &w, &h, &rgb, &d), 0);
  ASSERT_NEAR(rgb[0], 255, 0);
  ASSERT_NEAR(rgb[6], 1, 0);
  free(rgb);
  /* Run-length encoded, 8 pixels wide, one row: R a run of 8 x 128, G
   * literals 0..7 (x 16), B a run of 3 then 5 literals, E a run of 129. */
  unsigned char rle[64];
  size_t k = 0;
  const unsigned char head[4] = {2, 2, 0, 8};
  memcpy(rle, head, 4);
  k = 4;
  rle[k++] = 128 + 8;
  rle[k++] = 128;
  rle[k++] = 8;
  for (int i = 0; i < 8; i++) rle[k++] = (unsigned char)(16 * i);
  rle[k++] = 128 + 3;
  rle[k++] = 64;
  rle[k++] = 5;
  for (int i = 0; i < 5; i++) rle[k++] = 32;
  rle[k++] = 128 + 8;
  rle[k++] = 129;
  n = hdr_build(buf, "#?RADIANCE\n", "-Y 1 +X 8", rle, k);
  ASSERT_EQ_INT(ibpt_hdr_decode(buf, n, 100, &w, &h, &rgb, &d), 0);
  ASSERT_EQ_INT(w, 8);
  for (int i = 0; i < 8; i++) {
    ASSERT_NEAR(rgb[3 * i], 1.0, 0);
    ASSERT_NEAR(rgb[3 * i + 1], 16 * i / 128.0, 1e-7);
    ASSERT_NEAR(rgb[3 * i + 2], (i < 3 ? 64 : 32) / 128.0, 1e-7);
  }
  free(rgb);
  /* Refusals, each with its reason and no pixels. */
  unsigned char bad_run[64];
  memcpy(bad_run, rle, k);
  bad_run[4] = 128 + 9; /* a run of 9 in a line of 8 */
  unsigned char zero_lit[64];
  memcpy(zero_lit, rle, k);
  zero_lit[4] = 0;
  const unsigned char old_rle[8] = {1, 1, 1, 3, 0, 0, 0, 0};
  const struct {
    const char *header, *res;
    const unsigned char *pix;
    size_t npix;
    uint64_t cap;
    int rc;
    const char *reason;
  } bad[] = {
      {"P6", "-Y 2 +X 2", flat, 16, 100, IBPT_EIMAGE, "signature"},
      {"#?RADIANCE\nFORMAT=32-bit_rle_xyze\n", "-Y 2 +X 2", flat, 16, 100, IBPT_EIMAGE, "xyze"},
      {"#?RADIANCE\n", "-X 2 +Y 2", flat, 16, 100, IBPT_EIMAGE, "resolution line"},
      {"#?RADIANCE\n", "-Y 0 +X 2", flat, 16, 100, IBPT_EIMAGE, "resolution line"},
      {"#?RADIANCE\n", "-Y 99999999 +X 2", flat, 16, 100, IBPT_EIMAGE, "resolution line"},
      {"#?RADIANCE\n", "-Y 2 +X 2 junk", flat, 16, 100, IBPT_EIMAGE, "resolution line"},
      {"#?RADIANCE\n", "-Y 60000 +X 60000", flat, 16, IBPT_ENV_CAP_TEST, IBPT_ETOOBIG, "exceeds the cap"},
      {"#?RADIANCE\n", "-Y 3 +X 2", flat, 16, 100, IBPT_EIMAGE, "scanline 2: the pixel data end early"},
      {"#?RADIANCE\n", "-Y 1 +X 8", rle, k - 1, 100, IBPT_EIMAGE, "end early"},
      {"#?RADIANCE\n", "-Y 1 +X 8", bad_run, k, 100, IBPT_EIMAGE, "overruns"},
      {"#?RADIANCE\n", "-Y 1 +X 8", zero_lit, k, 100, IBPT_EIMAGE, "zero bytes"},
      {"#?RADIANCE\n", "-Y 1 +X 2", old_rle, 8, 100, IBPT_EIMAGE, "old-style"},
      {"#?RADIANCE\n", "-Y 1 +X 9", rle, k, 100, IBPT_EIMAGE, "width differs"},
  };
  for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
    n = hdr_build(buf, bad[i].header, bad[i].res, bad[i].pix, bad[i].npix);
    rgb = (float *)buf;
    d.msg[0] = 0;
    int rc = ibpt_hdr_decode(buf, n, bad[i].cap, &w, &h, &rgb, &d);
    if (rc != bad[i].rc || !strstr(d.msg, bad[i].reason))
      fprintf(stderr, "hdr case %zu: %d \"%s\"\n", i, rc, d.msg);
    ASSERT_EQ_INT(rc, bad[i].rc);
    ASSERT_STR_CONTAINS(d.msg, bad[i].reason);
    ASSERT(rgb == NULL);
  }
  /* A header that never ends, and no input at all. */
  memset(buf, 'a', sizeof(buf));
  memcpy(buf, "#?RADIANCE\n", 11);
  ASSERT_EQ_INT(ibpt_hdr_decode(buf, sizeof(buf), 100, &w, &h, &rgb, &d), IBPT_EIMAGE);
  ASSERT_EQ_INT(ibpt_hdr_decode(NULL, 0, 100, &w, &h, &rgb, &d), IBPT_EIMAGE);
  /* From a file. */
  n = hdr_build(buf, "#?RADIANCE\n", "-Y 2 +X 2", flat, 16);
  FILE *f = fopen(tpath("t.hdr"), "wb");
  ASSERT(f != NULL);
  ASSERT_EQ_INT(fwrite(buf, 1, n, f), n);
  fclose(f);
  ASSERT_EQ_INT(ibpt_hdr_read_rgb_capped(tpath("t.hdr"), 100, &w, &h, &rgb, &d), 0);
  ASSERT_NEAR(rgb[6], 255, 0);
  free(rgb);
  /* Refused from the file's size alone under a small cap. */
  ASSERT_EQ_INT(ibpt_hdr_read_rgb_capped(tpath("t.hdr"), 0, &w, &h, &rgb, &d), IBPT_ETOOBIG);
  unlink(tpath("t.hdr"));
  ASSERT_EQ_INT(ibpt_hdr_read_rgb_capped(tpath("none.hdr"), 100, &w, &h, &rgb, &d), IBPT_EIO);
}

/* Reads a whole small file into a malloc'ed buffer. */
static char *slurp_file(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  ASSERT(f != NULL);
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  char *b = malloc((size_t)n + 1);
  ASSERT_EQ_INT(fread(b, 1, (size_t)n, f), (size_t)n);
  fclose(f);
  *len = (size_t)n;
  return b;
}

/* In-memory encoding (for HTTP downloads, no temporary file): the same
 * bytes as the file writers, and the byte cap is kept. */
static void test_encode_to_memory(void) {
  enum { W = 37, H = 23 };
  float *rgb = malloc(sizeof(float) * W * H * 3), *pt = malloc(sizeof(float) * W * H * 3);
  for (int i = 0; i < W * H * 3; i++) {
    rgb[i] = (float)((i * 7919) % 1000) / 250.0f;
    pt[i] = rgb[i] * 0.5f;
  }
  ibpt_exr_layer_t layers[] = {{"", rgb}, {"pt", pt}};
  ibpt_exr_attr_t attrs[] = {{"ibpt.spp_pt", 1, 12, NULL, 0, NULL}, {"ibpt.scene", 0, 0, "mem", 0, NULL}};
  ibpt_diag_t d = {{0}};
  const char *path = tpath("mem.exr");
  ASSERT_EQ_INT(ibpt_exr_write(path, W, H, layers, 2, attrs, 2, &d), 0);
  size_t flen;
  char *file = slurp_file(path, &flen);
  ibpt_buf_t out;
  ASSERT_EQ_INT(ibpt_exr_encode(W, H, layers, 2, attrs, 2, (size_t)1 << 30, &out, &d), 0);
  ASSERT_EQ_INT(out.len, flen);
  ASSERT(memcmp(out.base, file, flen) == 0);
  free(out.base);
  ASSERT_EQ_INT(ibpt_exr_encode(W, H, layers, 2, attrs, 2, flen - 1, &out, &d), IBPT_ETOOBIG);
  ASSERT(out.base == NULL);
  ASSERT_EQ_INT(ibpt_exr_encode(0, H, layers, 2, attrs, 2, flen, &out, &d), IBPT_EINVAL);
  free(file);
  unlink(path);

  path = tpath("mem.png");
  ASSERT_EQ_INT(ibpt_png_write(path, W, H, rgb, 0.5f, &d), 0);
  file = slurp_file(path, &flen);
  ASSERT_EQ_INT(ibpt_png_encode(W, H, rgb, 0.5f, (size_t)1 << 30, &out, &d), 0);
  ASSERT_EQ_INT(out.len, flen);
  ASSERT(memcmp(out.base, file, flen) == 0);
  free(out.base);
  ASSERT_EQ_INT(ibpt_png_encode(W, H, rgb, 0.5f, flen - 1, &out, &d), IBPT_ETOOBIG);
  ASSERT(out.base == NULL);
  ASSERT_EQ_INT(ibpt_png_encode(W, H, rgb, NAN, flen, &out, &d), IBPT_EINVAL);
  free(file);
  unlink(path);
  free(rgb);
  free(pt);
}

/*
 * Class: chunks that ZIP cannot shrink. OpenEXRCore's ZIP compressor
 * keeps its zlib bytes when they are exactly as long as the packed pixels,
 * which a reader takes for an uncompressed chunk: the chunk read back as
 * random floats (a farm job's image once came back with its first 16 rows
 * garbage). Nearly incompressible films, from many seeds and two widths,
 * must read back bit for bit, written to memory and to a file. These
 * seeds and sizes hit the case 10 times (checked against the writer
 * without the guard in image/exr.c, which fails here).
 */
static void test_exr_incompressible_chunks(void) {
  uint64_t state = 7;
  int widths[2] = {16, 5}, bad = 0, images = 0;
  for (int wi = 0; wi < 2; wi++) {
    int w = widths[wi], h = 16;
    size_t n = (size_t)w * h * 3;
    float *px = malloc(n * sizeof(float));
    ASSERT(px != NULL);
    for (int k = 1; k <= 64; k++)
      for (int rep = 0; rep < 40; rep++) {
        /* Random bytes, a fraction k/64 of them zero, as finite floats. */
        unsigned char *b = (unsigned char *)px;
        for (size_t i = 0; i < n * 4; i++) {
          state = state * 6364136223846793005ull + 1442695040888963407ull;
          b[i] = (unsigned char)((state >> 32) % 256);
          state = state * 6364136223846793005ull + 1442695040888963407ull;
          if ((uint32_t)(state >> 32) % 64 < (unsigned)k) b[i] = 0;
        }
        for (size_t i = 0; i < n; i++) {
          uint32_t u;
          memcpy(&u, &px[i], 4);
          u &= 0x7fffffffu;
          if (((u >> 23) & 0xffu) == 0xffu) u &= 0xbfffffffu;
          memcpy(&px[i], &u, 4);
        }
        ibpt_exr_layer_t layer = {"", px};
        ibpt_buf_t out;
        ibpt_diag_t d = {{0}};
        ASSERT_EQ_INT(ibpt_exr_encode(w, h, &layer, 1, NULL, 0, (size_t)1 << 24, &out, &d), 0);
        const char *path = tpath("incompressible.exr");
        FILE *f = fopen(path, "wb");
        ASSERT(f != NULL);
        ASSERT(fwrite(out.base, 1, out.len, f) == out.len);
        ASSERT(fclose(f) == 0);
        free(out.base);
        int rw, rh;
        float *back = NULL;
        ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &rw, &rh, &back, &d), 0);
        if (memcmp(back, px, n * sizeof(float)) != 0) bad++;
        free(back);
        if (k % 16 == 0 && rep == 0) {
          ASSERT_EQ_INT(ibpt_exr_write(path, w, h, &layer, 1, NULL, 0, &d), 0);
          ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "", &rw, &rh, &back, &d), 0);
          if (memcmp(back, px, n * sizeof(float)) != 0) bad++;
          free(back);
        }
        images++;
        unlink(path);
      }
    free(px);
  }
  if (bad) fprintf(stderr, "%d of %d nearly incompressible films did not read back bit for bit\n", bad, images);
  ASSERT_EQ_INT(bad, 0);
}

/* Row vector p (x, y, z, 1) times an Imath-order 4x4 matrix. */
static void mul_point(const float m[16], const float p[3], float out[4]) {
  for (int k = 0; k < 4; k++) out[k] = p[0] * m[k] + p[1] * m[4 + k] + p[2] * m[8 + k] + m[12 + k];
}

/*
 * The render EXR schema (ibpt_render_exr_*: what ibpt-render and the farm
 * write): channels, the standard attributes with their types, and camera
 * matrices with OpenEXR's conventions, checked through OpenEXRCore: the
 * camera's target lands at NDC (0.5, 0.5), the film's right edge at u = 1,
 * its top edge at v = 0, and camera space has +z along the view.
 */
static void test_render_exr_schema(void) {
  int w = 8, h = 4;
  size_t n = (size_t)w * h * 3;
  float *rgb = malloc(n * sizeof(float)), *pt = malloc(n * sizeof(float)), *lt = malloc(n * sizeof(float));
  ASSERT(rgb && pt && lt);
  for (size_t i = 0; i < n; i++) {
    pt[i] = (float)i * 0.25f;
    lt[i] = 1.0f + (float)(i % 7);
    rgb[i] = pt[i] + lt[i];
  }
  /* Looking from (1, 2, 3) along -x, up +y: right = forward x up = (0, 0, -1). */
  ibpt_exr_camera_t cam = {{1, 2, 3}, {0, 0, -1}, {0, 1, 0}, {-1, 0, 0}, 0.5f, 0.25f};
  ibpt_render_exr_t r = {.width = w, .height = h, .rgb = rgb, .pt = pt, .lt = lt, .spp_pt = 16, .spp_lt = 48,
                         .technique = "ibpt", .seed = 9, .max_depth = 12, .scene = "box", .job = "17",
                         .job_name = "shot-1", .render_seconds = 2.5, .camera = &cam, .created = 86400};
  ibpt_diag_t d = {{0}};
  const char *path = tpath("render.exr");
  ASSERT_EQ_INT(ibpt_render_exr_write(path, &r, &d), 0);
  float *back;
  int bw, bh;
  ASSERT_EQ_INT(ibpt_exr_read_rgb(path, "lt", &bw, &bh, &back, &d), 0);
  ASSERT(bw == w && bh == h && memcmp(back, lt, n * sizeof(float)) == 0);
  free(back);
  exr_context_t ctx;
  exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
  ASSERT_EQ_INT(exr_start_read(&ctx, path, &init), EXR_ERR_SUCCESS);
  exr_attr_chromaticities_t chroma;
  ASSERT_EQ_INT(exr_attr_get_chromaticities(ctx, 0, "chromaticities", &chroma), EXR_ERR_SUCCESS);
  ASSERT(chroma.red_x == 0.64f && chroma.green_y == 0.6f && chroma.white_x == 0.3127f);
  float secs = 0;
  ASSERT_EQ_INT(exr_attr_get_float(ctx, 0, "ibpt.render_seconds", &secs), EXR_ERR_SUCCESS);
  ASSERT(secs == 2.5f);
  int32_t depth = 0, spp_lt = 0;
  ASSERT_EQ_INT(exr_attr_get_int(ctx, 0, "ibpt.max_depth", &depth), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(exr_attr_get_int(ctx, 0, "ibpt.spp_lt", &spp_lt), EXR_ERR_SUCCESS);
  ASSERT(depth == 12 && spp_lt == 48);
  const char *str = NULL;
  int32_t len = 0;
  ASSERT_EQ_INT(exr_attr_get_string(ctx, 0, "capDate", &len, &str), EXR_ERR_SUCCESS);
  ASSERT(str && !strncmp(str, "1970:01:02 00:00:00", (size_t)len));
  ASSERT_EQ_INT(exr_attr_get_string(ctx, 0, "ibpt.job_name", &len, &str), EXR_ERR_SUCCESS);
  ASSERT(str && !strncmp(str, "shot-1", (size_t)len));
  ASSERT_EQ_INT(exr_attr_get_string(ctx, 0, "software", &len, &str), EXR_ERR_SUCCESS);
  ASSERT(str && !strncmp(str, "ibpt ", 5));
  exr_attr_m44f_t w2c, w2n;
  ASSERT_EQ_INT(exr_attr_get_m44f(ctx, 0, "worldToCamera", &w2c), EXR_ERR_SUCCESS);
  ASSERT_EQ_INT(exr_attr_get_m44f(ctx, 0, "worldToNDC", &w2n), EXR_ERR_SUCCESS);
  exr_finish(&ctx);
  float q[4];
  const float origin[3] = {1, 2, 3}, target[3] = {-3, 2, 3};
  mul_point(w2c.m, origin, q);
  ASSERT(fabsf(q[0]) < 1e-6f && fabsf(q[1]) < 1e-6f && fabsf(q[2]) < 1e-6f && q[3] == 1.0f);
  mul_point(w2c.m, target, q);
  ASSERT(fabsf(q[0]) < 1e-6f && fabsf(q[1]) < 1e-6f && fabsf(q[2] - 4.0f) < 1e-6f);
  /* At distance 4: the film's right edge is 4 * 0.5 along right (-z), its
   * top edge 4 * 0.25 along up. */
  const float pts[3][3] = {{-3, 2, 3}, {-3, 2, 1}, {-3, 3, 3}};
  const float want[3][2] = {{0.5f, 0.5f}, {1.0f, 0.5f}, {0.5f, 0.0f}};
  for (int i = 0; i < 3; i++) {
    mul_point(w2n.m, pts[i], q);
    ASSERT(q[3] > 0);
    ASSERT(fabsf(q[0] / q[3] - want[i][0]) < 1e-5f && fabsf(q[1] / q[3] - want[i][1]) < 1e-5f);
  }
  /* From ibpt-render: no farm attributes. */
  r.job = r.job_name = NULL;
  ASSERT_EQ_INT(ibpt_render_exr_write(path, &r, &d), 0);
  ASSERT_EQ_INT(exr_start_read(&ctx, path, &init), EXR_ERR_SUCCESS);
  ASSERT(exr_attr_get_string(ctx, 0, "ibpt.job", &len, &str) != EXR_ERR_SUCCESS);
  exr_finish(&ctx);
  unlink(path);
  free(rgb);
  free(pt);
  free(lt);
}

int main(void) {
  snprintf(g_dir, sizeof(g_dir), "/tmp/ibpt_test_image.XXXXXX");
  ASSERT(mkdtemp(g_dir) != NULL);

  test_exr_roundtrip();
  printf("ok exr_roundtrip\n");
  test_exr_shapes();
  printf("ok exr_shapes\n");
  test_exr_half_window();
  printf("ok exr_half_window\n");
  test_exr_errors();
  printf("ok exr_errors\n");
  test_png();
  printf("ok png\n");
  test_hdr();
  printf("ok hdr\n");
  test_encode_to_memory();
  printf("ok encode_to_memory\n");
  test_exr_incompressible_chunks();
  printf("ok exr_incompressible_chunks\n");
  test_render_exr_schema();
  printf("ok render_exr_schema\n");

  ASSERT_EQ_INT(rmdir(g_dir), 0);
  return 0;
}
