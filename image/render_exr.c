/*
 * The EXR of a render: one schema for `ibpt-render` and the farm's images
 * (include/ibpt/image.h says what it holds). Both programs fill an
 * ibpt_render_exr_t; the layers, the attribute list and the camera
 * matrices are made here only.
 */
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "ibpt/image.h"

/* Rec.709 / sRGB primaries and the D65 white point (CIE xy). */
static const float k_rec709[8] = {0.6400f, 0.3300f, 0.3000f, 0.6000f, 0.1500f, 0.0600f, 0.3127f, 0.3290f};

void ibpt_render_exr_matrices(const ibpt_exr_camera_t *c, float w2c[16], float w2n[16]) {
  /* Camera space: x = right.(p - o), y = up.(p - o), z = forward.(p - o).
   * Imath stores points as row vectors (p' = p M), so the camera axes are
   * the columns of the upper 3x3 and the translation is the last row. */
  const float *axis[3] = {c->right, c->up, c->forward};
  memset(w2c, 0, 16 * sizeof(float));
  for (int col = 0; col < 3; col++) {
    float t = 0;
    for (int row = 0; row < 3; row++) {
      w2c[row * 4 + col] = axis[col][row];
      t += axis[col][row] * c->origin[row];
    }
    w2c[12 + col] = -t;
  }
  w2c[15] = 1;
  /* NDC from camera space: u = 0.5 (x / (z tan_w) + 1), v = 0.5 (1 - y /
   * (z tan_h)), as homogeneous (X, Y, Z, W) = (x / (2 tan_w) + z / 2,
   * -y / (2 tan_h) + z / 2, z, z). */
  float p[16] = {0};
  p[0] = 0.5f / c->tan_half_w;
  p[5] = -0.5f / c->tan_half_h;
  p[8] = 0.5f;
  p[9] = 0.5f;
  p[10] = 1.0f;
  p[11] = 1.0f;
  for (int r = 0; r < 4; r++)
    for (int k = 0; k < 4; k++) {
      float s = 0;
      for (int m = 0; m < 4; m++) s += w2c[r * 4 + m] * p[m * 4 + k];
      w2n[r * 4 + k] = s;
    }
}

/* The layers and attributes of one render EXR. */
typedef struct {
  ibpt_exr_layer_t layers[3];
  int num_layers;
  ibpt_exr_attr_t attrs[20];
  int num_attrs;
  char software[64], cap_date[32], seconds[32];
  float w2c[16], w2n[16];
} schema_t;

static int fill(const ibpt_render_exr_t *r, schema_t *s, ibpt_diag_t *diag) {
  if (!r || !r->rgb || !r->technique)
    return ibpt_diag_set(diag, IBPT_EINVAL, "render EXR: no image or no technique");
  if (r->spp_pt > INT32_MAX || r->spp_lt > INT32_MAX)
    return ibpt_diag_set(diag, IBPT_EINVAL, "render EXR: sample counts beyond an EXR int");
  memset(s, 0, sizeof(*s));
  s->layers[s->num_layers++] = (ibpt_exr_layer_t){"", r->rgb};
  if (r->pt) s->layers[s->num_layers++] = (ibpt_exr_layer_t){"pt", r->pt};
  if (r->lt) s->layers[s->num_layers++] = (ibpt_exr_layer_t){"lt", r->lt};
  snprintf(s->software, sizeof(s->software), "ibpt %s", IBPT_VERSION);
  time_t t = r->created ? (time_t)r->created : time(NULL);
  struct tm tm;
  gmtime_r(&t, &tm);
  strftime(s->cap_date, sizeof(s->cap_date), "%Y:%m:%d %H:%M:%S", &tm);
  ibpt_exr_attr_t *a = s->attrs;
  int n = 0;
  a[n++] = (ibpt_exr_attr_t){.key = "chromaticities", .kind = IBPT_EXR_ATTR_CHROMATICITIES, .mval = k_rec709};
  a[n++] = (ibpt_exr_attr_t){.key = "software", .kind = IBPT_EXR_ATTR_STRING, .sval = s->software};
  a[n++] = (ibpt_exr_attr_t){.key = "capDate", .kind = IBPT_EXR_ATTR_STRING, .sval = s->cap_date};
  a[n++] = (ibpt_exr_attr_t){.key = "utcOffset", .kind = IBPT_EXR_ATTR_FLOAT, .fval = 0.0f};
  if (r->camera) {
    ibpt_render_exr_matrices(r->camera, s->w2c, s->w2n);
    a[n++] = (ibpt_exr_attr_t){.key = "worldToCamera", .kind = IBPT_EXR_ATTR_M44F, .mval = s->w2c};
    a[n++] = (ibpt_exr_attr_t){.key = "worldToNDC", .kind = IBPT_EXR_ATTR_M44F, .mval = s->w2n};
  }
  a[n++] = (ibpt_exr_attr_t){.key = "ibpt.spp_pt", .kind = IBPT_EXR_ATTR_INT, .ival = (int)r->spp_pt};
  a[n++] = (ibpt_exr_attr_t){.key = "ibpt.spp_lt", .kind = IBPT_EXR_ATTR_INT, .ival = (int)r->spp_lt};
  a[n++] = (ibpt_exr_attr_t){.key = "ibpt.technique", .kind = IBPT_EXR_ATTR_STRING, .sval = r->technique};
  a[n++] = (ibpt_exr_attr_t){.key = "ibpt.seed", .kind = IBPT_EXR_ATTR_INT, .ival = (int)r->seed};
  a[n++] = (ibpt_exr_attr_t){.key = "ibpt.max_depth", .kind = IBPT_EXR_ATTR_INT, .ival = (int)r->max_depth};
  if (r->pt_boost)
    a[n++] = (ibpt_exr_attr_t){.key = "ibpt.pt_boost", .kind = IBPT_EXR_ATTR_INT, .ival = (int)r->pt_boost};
  a[n++] = (ibpt_exr_attr_t){.key = "ibpt.scene", .kind = IBPT_EXR_ATTR_STRING, .sval = r->scene ? r->scene : ""};
  a[n++] = (ibpt_exr_attr_t){
      .key = "ibpt.render_seconds", .kind = IBPT_EXR_ATTR_FLOAT, .fval = (float)r->render_seconds};
  a[n++] = (ibpt_exr_attr_t){.key = "ibpt.version", .kind = IBPT_EXR_ATTR_STRING, .sval = IBPT_VERSION};
  if (r->job) a[n++] = (ibpt_exr_attr_t){.key = "ibpt.job", .kind = IBPT_EXR_ATTR_STRING, .sval = r->job};
  if (r->job_name)
    a[n++] = (ibpt_exr_attr_t){.key = "ibpt.job_name", .kind = IBPT_EXR_ATTR_STRING, .sval = r->job_name};
  if (r->has_frame) a[n++] = (ibpt_exr_attr_t){.key = "ibpt.frame", .kind = IBPT_EXR_ATTR_INT, .ival = r->frame};
  s->num_attrs = n;
  return 0;
}

int ibpt_render_exr_encode(const ibpt_render_exr_t *r, size_t max_bytes, ibpt_buf_t *out, ibpt_diag_t *diag) {
  schema_t s;
  out->base = NULL;
  out->len = 0;
  int err = fill(r, &s, diag);
  if (err) return err;
  return ibpt_exr_encode(r->width, r->height, s.layers, s.num_layers, s.attrs, s.num_attrs, max_bytes, out, diag);
}

int ibpt_render_exr_write(const char *path, const ibpt_render_exr_t *r, ibpt_diag_t *diag) {
  schema_t s;
  int err = fill(r, &s, diag);
  if (err) return err;
  return ibpt_exr_write(path, r->width, r->height, s.layers, s.num_layers, s.attrs, s.num_attrs, diag);
}
