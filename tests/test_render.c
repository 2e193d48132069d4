/*
 * Whole-render tests on PoCL (two CPU devices, made by POCL_DEVICES):
 *  - the furnace renders to 1.0 in every channel, over the image and tile
 *    by tile, within a stated number of standard errors (batch means over
 *    independent seeds);
 *  - the same seed on the same devices gives the same image, bit for bit;
 *  - one device and two devices give the same image (the RNG is keyed by
 *    sample index, so only the merge order differs);
 *  - launch sizes (work-items per launch, hence lanes per pixel and
 *    samples per work-item) and chunking across devices change the image
 *    only by float rounding, and a repeated configuration gives the same
 *    bits (test_launch_size_independence).
 */
#include <stdlib.h>

#include "ibpt/scene.h"
#include "ibpt/device.h"
#include "ibpt/ratio.h"
#include "camera/camera.h"
#include "integrator/surface.h"
#include "ratio_ref.h"
#include "render_util.h"
#include "pbr_ref.h"
#include "test_util.h"

/* Tolerance for statistical checks, in standard errors. With B batches
 * the statistic follows Student's t with B-1 degrees of freedom; at 32
 * batches |t| > 4.5 has probability about 1e-4 per check, so the dozens of
 * checks below fail by chance well under 1% of the time (and the seeds are
 * fixed, so a pass is reproducible). */
#define TOL_SE 4.5
#define BATCHES 32

/* Renders BATCHES batches of a furnace; every 16x16 tile and the whole
 * image must be 1.0 within TOL_SE standard errors, with a standard error
 * below max_tile_se (a quarter of it for the image). For light tracing
 * alone, tiles that see a specular surface directly are left out (see
 * specular_tiles) and the image mean is taken over the others. */
static void test_furnace_boost(ibpt_device_t **devs, int ndev, ibpt_technique_t tech,
                               const char *scene, uint32_t spp_per_batch, double max_tile_se,
                               uint32_t pt_boost) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), scene);
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 0, 0, &blob), 0);
  const ibpt_scene_header_t *h = (const void *)blob.base;
  uint32_t w = h->camera.width, hh = h->camera.height;
  /* Tiles of 16x16 pixels; per batch and channel, the mean of each tile
   * and of the whole image. */
  uint32_t tiles_x = (w + 15) / 16, tiles_y = (hh + 15) / 16;
  uint32_t ntiles = tiles_x * tiles_y;
  double *tile = calloc((size_t)BATCHES * (ntiles + 1) * 3, sizeof(double));
  float *rgb = malloc(sizeof(float) * w * hh * 3);
  int *skip = calloc(ntiles, sizeof(int));
  uint32_t kept = ntiles;
  if (tech == IBPT_TECHNIQUE_LT) {
    specular_tiles(&blob, 16, skip);
    for (uint32_t t = 0; t < ntiles; t++) kept -= skip[t] ? 1u : 0u;
    printf("furnace %s lt: %u of %u tiles see only non-specular surfaces\n", scene, kept, ntiles);
    ASSERT(kept >= ntiles / 3);
  }
  double kept_pixels = 0;
  for (int b = 0; b < BATCHES; b++) {
    ibpt_render_result_t r;
    ASSERT_EQ_INT(render_blob_boost(devs, ndev, &blob, tech, spp_per_batch, 1000 + (uint32_t)b,
                                    pt_boost, &r), 0);
    ibpt_render_result_image(&r, rgb, NULL, NULL);
    ASSERT_EQ_INT(r.dropped, 0);
    double *bt = tile + (size_t)b * (ntiles + 1) * 3;
    for (uint32_t y = 0; y < hh; y++)
      for (uint32_t x = 0; x < w; x++) {
        uint32_t t = (y / 16) * tiles_x + x / 16;
        if (b == 0 && !skip[t]) kept_pixels += 1;
        for (int c = 0; c < 3; c++) {
          double v = rgb[3 * ((size_t)y * w + x) + c];
          bt[3 * t + c] += v;
          if (!skip[t]) bt[3 * ntiles + c] += v;
        }
      }
    for (uint32_t t = 0; t < ntiles; t++) {
      uint32_t tx = t % tiles_x, ty = t / tiles_x;
      uint32_t pw = (tx + 1) * 16 > w ? w - tx * 16 : 16, ph = (ty + 1) * 16 > hh ? hh - ty * 16 : 16;
      for (int c = 0; c < 3; c++) bt[3 * t + c] /= (double)(pw * ph);
    }
    for (int c = 0; c < 3; c++) bt[3 * ntiles + c] /= kept_pixels;
    ibpt_render_result_free(&r);
  }
  double worst = 0;
  for (uint32_t t = 0; t <= ntiles; t++)
    for (int c = 0; c < 3; c++) {
      if (t < ntiles && skip[t]) continue;
      double mean, se;
      batch_stats(tile, BATCHES, (ntiles + 1) * 3, 3 * t + c, &mean, &se);
      /* A tile that sees only a constant environment directly is exactly
       * 1 in every batch under pt (VI with weight 1): no error bar. */
      double z = se > 0 ? (mean - 1.0) / se : (fabs(mean - 1.0) < 1e-6 ? 0.0 : 1e9);
      if (fabs(z) > fabs(worst)) worst = z;
      if (t == ntiles || t == 0)
        printf("furnace %s %s channel %d: image mean %.5f +- %.5f (z = %.2f)\n", scene,
               tech == IBPT_TECHNIQUE_PT ? "pt" : tech == IBPT_TECHNIQUE_LT ? "lt" : "ibpt", c, mean,
               se, z);
      if (!(fabs(z) <= TOL_SE))
        fprintf(stderr, "tile %u channel %d: %.5f +- %.5f is %.2f standard errors from 1\n", t, c,
                mean, se, z);
      ASSERT(fabs(z) <= TOL_SE);
      /* The check must be decisive: a tile's error bar is small. */
      if (!(se < (t == ntiles ? max_tile_se / 4 : max_tile_se)))
        fprintf(stderr, "tile %u channel %d: standard error %.4f too large\n", t, c, se);
      ASSERT(se < (t == ntiles ? max_tile_se / 4 : max_tile_se));
    }
  printf("furnace %s%s: %u tiles x 3 channels within %.1f standard errors (worst %.2f)\n", scene,
         pt_boost > 1 ? " with the PT multiplier map" : "", kept, TOL_SE, worst);
  free(tile);
  free(rgb);
  free(skip);
  free(blob.base);
}

static void test_furnace(ibpt_device_t **devs, int ndev, ibpt_technique_t tech,
                         const char *scene, uint32_t spp_per_batch, double max_tile_se) {
  test_furnace_boost(devs, ndev, tech, scene, spp_per_batch, max_tile_se, 0);
}

/* Blender's spot falloff, written out again from its definition for the
 * analytic test: cos(theta) times a smoothstep over (1 - cos(outer)) *
 * blend in cosine above cos(outer), with blend = 1 - inner / outer (its
 * glTF importer); Cycles 3.4 renders a spot so (tools/blender_lights.py). */
static double spot_reference(double cos_theta, double outer_deg, double inner_deg) {
  double co = cos(outer_deg * M_PI / 180.0);
  double smooth = (1.0 - co) * (1.0 - inner_deg / outer_deg);
  double t = cos_theta - co;
  if (t <= 0) return 0;
  if (t >= smooth) return cos_theta;
  double x = t / smooth;
  return cos_theta * x * x * (3 - 2 * x);
}

/* A punctual light over the plane y = 0 of albedo 0.5, seen from above:
 * the radiance at x is albedo / pi * I f(w) cos / r^2 (f the spot
 * falloff, 1 for a point light), or albedo / pi * E cos under a
 * directional light, averaged over each pixel's footprint. */
typedef struct {
  const char *scene;
  double pos[3], intensity[3], axis[3];
  double outer, inner; /* spot half-angles in degrees; outer 0: a point light, < 0: directional
                        * (intensity the irradiance, axis the direction) */
  double (*radiance)(const double x[3], int c); /* another light: the plane's radiance at x */
} punctual_case_t;

/* The sRGB decoding curve, in double (IEC 61966-2-1). */
static double srgb_decode(int code) {
  double c = code / 255.0;
  return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4);
}

/*
 * scenes/emissive-texture.json: the lamp, origin (-0.3, 1, -0.15), edges
 * (0.6, 0, 0) and (0, 0, 0.3), facing down, emits 20 (1, 0.8, 0.6) times
 * its 2x1 clamped sRGB texture, texel 0 = (255, 128, 64), texel 1 black:
 * bilinearly, T0 for s <= 1/4, a linear ramp to 0 at s = 3/4, 0 beyond,
 * the same for every t. The plane's radiance at x is
 * 0.5 / pi * int L(s) cos cos' / r^2 dA = 0.5 / pi * 0.18 * int L(s) h^2 / r^4 ds dt
 * (h = 1 the lamp's height), here by 12-point Gauss-Legendre on s in
 * [0, 1/4] and [1/4, 3/4] (the integrand is smooth on each) times t in
 * [0, 1]: converged far below the test's error bars.
 */
static double emissive_texture_radiance(const double x[3], int c) {
  static const double gx[6] = {0.1252334085114689, 0.3678314989981802, 0.5873179542866175,
                               0.7699026741943047, 0.9041172563704749, 0.9815606342467192};
  static const double gw[6] = {0.2491470458134028, 0.2334925365383548, 0.2031674267230659,
                               0.1600783285433462, 0.1069393259953184, 0.0471753363865118};
  const double factor[3] = {20.0, 16.0, 12.0};
  double t0 = c == 0 ? 1.0 : srgb_decode(c == 1 ? 128 : 64);
  const double seg[2][2] = {{0, 0.25}, {0.25, 0.75}};
  double sum = 0;
  for (int g = 0; g < 2; g++)
    for (int a = 0; a < 12; a++) {
      double ua = a < 6 ? -gx[5 - a] : gx[a - 6], wa = a < 6 ? gw[5 - a] : gw[a - 6];
      double sv = seg[g][0] + (seg[g][1] - seg[g][0]) * 0.5 * (ua + 1);
      double le = factor[c] * t0 * (g == 0 ? 1.0 : (0.75 - sv) / 0.5);
      for (int b = 0; b < 12; b++) {
        double ub = b < 6 ? -gx[5 - b] : gx[b - 6], wb = b < 6 ? gw[5 - b] : gw[b - 6];
        double tv = 0.5 * (ub + 1);
        double px = -0.3 + 0.6 * sv, pz = -0.15 + 0.3 * tv;
        double dx = px - x[0], dz = pz - x[2];
        double r2 = dx * dx + 1.0 + dz * dz;
        sum += wa * wb * 0.25 * (seg[g][1] - seg[g][0]) * le / (r2 * r2);
      }
    }
  return 0.5 / M_PI * 0.18 * sum;
}

static double punctual_radiance(const punctual_case_t *pc, const double x[3], int c) {
  if (pc->radiance) return pc->radiance(x, c);
  if (pc->outer < 0) { /* directional: E cos, the same everywhere */
    double al = sqrt(pc->axis[0] * pc->axis[0] + pc->axis[1] * pc->axis[1] + pc->axis[2] * pc->axis[2]);
    return 0.5 / M_PI * pc->intensity[c] * (-pc->axis[1] / al);
  }
  double d[3] = {x[0] - pc->pos[0], x[1] - pc->pos[1], x[2] - pc->pos[2]};
  double r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2], r = sqrt(r2);
  double f = 1;
  if (pc->outer > 0) {
    double al = sqrt(pc->axis[0] * pc->axis[0] + pc->axis[1] * pc->axis[1] + pc->axis[2] * pc->axis[2]);
    double ct = (d[0] * pc->axis[0] + d[1] * pc->axis[1] + d[2] * pc->axis[2]) / (r * al);
    f = spot_reference(ct, pc->outer, pc->inner);
  }
  double cos_plane = pc->pos[1] / r;
  return 0.5 / M_PI * pc->intensity[c] * f * cos_plane / r2;
}

/* Loads and compiles the scene at `path` (width/height 0 keep the scene's)
 * into `*blob` (the caller frees blob->base) and returns its camera. */
static camera_t load_camera(const char *path, uint32_t width, uint32_t height, ibpt_buf_t *blob) {
  ASSERT_EQ_INT(load_blob(path, width, height, blob), 0);
  scene_t sc = scene_view((const unsigned char *)blob->base);
  return camera_load(&sc);
}

/* Renders BATCHES batches (seeds seed0, seed0 + 1, ...) and returns the
 * mean of every 4x4-pixel tile per batch and channel, [batch][tile][c],
 * malloc'ed. */
static double *render_tiles4(ibpt_device_t **devs, int ndev, ibpt_buf_t *blob,
                             ibpt_technique_t tech, uint32_t spp, uint32_t seed0) {
  const ibpt_scene_header_t *h = (const void *)blob->base;
  uint32_t w = h->camera.width, hh = h->camera.height, tiles_x = w / 4, ntiles = tiles_x * (hh / 4);
  double *tile = calloc((size_t)BATCHES * ntiles * 3, sizeof(double));
  float *rgb = malloc(sizeof(float) * w * hh * 3);
  ASSERT(tile && rgb);
  for (int b = 0; b < BATCHES; b++) {
    ibpt_render_result_t r;
    ASSERT_EQ_INT(render_blob(devs, ndev, blob, tech, spp, seed0 + (uint32_t)b, &r), 0);
    ibpt_render_result_image(&r, rgb, NULL, NULL);
    ASSERT_EQ_INT(r.dropped, 0);
    for (uint32_t y = 0; y < hh / 4 * 4; y++)
      for (uint32_t x = 0; x < tiles_x * 4; x++)
        for (int c = 0; c < 3; c++)
          tile[((size_t)b * ntiles + (y / 4) * tiles_x + x / 4) * 3 + c] +=
              rgb[3 * ((size_t)y * w + x) + c] / 16.0;
    ibpt_render_result_free(&r);
  }
  free(rgb);
  return tile;
}

/*
 * Renders BATCHES batches and compares every 4x4-pixel tile, per channel,
 * with the analytic radiance averaged over the tile (8x8 film points per
 * pixel through the pinhole): within TOL_SE standard errors, each error
 * bar below 3% of the tile's value (or 0.003 where it is dark).
 */
static void test_punctual(ibpt_device_t **devs, int ndev, ibpt_technique_t tech,
                          const punctual_case_t *pc, uint32_t spp_per_batch) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), pc->scene);
  ibpt_buf_t blob;
  camera_t cam = load_camera(path, 0, 0, &blob);
  uint32_t w = cam.width, hh = cam.height, tiles_x = w / 4, ntiles = tiles_x * (hh / 4);
  double *expect = calloc((size_t)ntiles * 3, sizeof(double));
  for (uint32_t y = 0; y < hh; y++)
    for (uint32_t x = 0; x < w; x++)
      for (int sy = 0; sy < 8; sy++)
        for (int sx = 0; sx < 8; sx++) {
          vec3 d = camera_film_dir(&cam, x + (sx + 0.5f) / 8, y + (sy + 0.5f) / 8);
          double t = -(double)cam.origin.y / d.y;
          double q[3] = {cam.origin.x + t * d.x, 0.0, cam.origin.z + t * d.z};
          for (int c = 0; c < 3; c++)
            expect[3 * ((y / 4) * tiles_x + x / 4) + c] += punctual_radiance(pc, q, c) / (64.0 * 16.0);
        }
  double *tile = render_tiles4(devs, ndev, &blob, tech, spp_per_batch, 7000);
  const char *tn = tech == IBPT_TECHNIQUE_PT ? "pt" : tech == IBPT_TECHNIQUE_LT ? "lt" : "ibpt";
  double worst = 0, lit = 0;
  for (uint32_t t = 0; t < ntiles * 3; t++) {
    double mean, se;
    batch_stats(tile, BATCHES, (size_t)ntiles * 3, t, &mean, &se);
    double e = expect[t];
    if (e > 1e-3) lit++;
    if (!(se < 0.03 * e + 0.003))
      fprintf(stderr, "%s %s: tile %u channel %u: standard error %.5f too large for %.5f\n",
              pc->scene, tn, t / 3, t % 3, se, e);
    ASSERT(se < 0.03 * e + 0.003);
    /* Under a directional light pt has no variance at all (one VE of
     * weight 1 per path): the value must then be the analytic one to float
     * precision. */
    double z = se > 0 ? (mean - e) / se : (fabs(mean - e) <= 1e-5 * e ? 0 : 1e9);
    if (getenv("IBPT_TEST_VERBOSE") && fabs(z) > 2.5)
      printf("  tile %u channel %u: %.5f +- %.5f, analytic %.5f (z = %.2f)\n", t / 3, t % 3, mean, se, e, z);
    if (fabs(z) > fabs(worst)) worst = z;
    if (!(fabs(z) <= TOL_SE))
      fprintf(stderr, "%s %s: tile %u channel %u: %.5f +- %.5f, analytic %.5f (z = %.2f)\n",
              pc->scene, tn, t / 3, t % 3, mean, se, e, z);
    ASSERT(fabs(z) <= TOL_SE);
  }
  /* The test must see light: most tiles are lit. */
  ASSERT(lit > ntiles);
  printf("%s %s: %u tiles x 3 channels match the analytic irradiance within %.1f standard errors "
         "(worst %.2f)\n", pc->scene, tn, ntiles, TOL_SE, worst);
  free(expect);
  free(tile);
  free(blob.base);
}

/*
 * The PBR plate under a constant white environment, seen from above
 * through a pinhole (scenes/pbr-*.json: a 3x3 plane at y = 0, the view
 * spanning x, z in [-1, 1]): every 4x4 tile, per channel, must equal
 * base_mean A_d(cos) + A_s(cos) averaged over the tile, with A_d and A_s
 * the diffuse and specular albedos of the white plastic from the
 * independent quadrature of pbr_ref.h (tabulated in cos and interpolated),
 * within TOL_SE standard errors, each below 2% of the value (5% for light
 * tracing alone, which the sky lights through LE only). A single
 * bounce sees only the sky, so this is the whole radiance. With
 * `base_at`, the base colour where the pixel's ray meets the plate, at
 * (x, 0, z), is base_at(x, z) in place of base_mean; a tile where it
 * returns NaN anywhere is not compared.
 */
static void test_pbr_plate(ibpt_device_t **devs, int ndev, ibpt_technique_t tech,
                           const char *scene, double base_mean, double (*base_at)(double x, double z),
                           uint32_t spp_per_batch) {
  enum { NT = 257 };
  static double ad[NT], as[NT];
  if (ad[NT - 1] == 0)
    for (int i = 0; i < NT; i++) {
      double c = fmax(1e-3, (double)i / (NT - 1));
      ad[i] = pbr_ref_albedo_part(c, 1.0, 1.5, 8, 1);
      as[i] = pbr_ref_albedo_part(c, 1.0, 1.5, 8, 2);
    }
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), scene);
  ibpt_buf_t blob;
  camera_t cam = load_camera(path, 0, 0, &blob);
  uint32_t w = cam.width, hh = cam.height, tiles_x = w / 4, ntiles = tiles_x * (hh / 4);
  double *expect = calloc(ntiles, sizeof(double));
  for (uint32_t y = 0; y < hh; y++)
    for (uint32_t x = 0; x < w; x++)
      for (int sy = 0; sy < 8; sy++)
        for (int sx = 0; sx < 8; sx++) {
          vec3 d = v3_normalize(camera_film_dir(&cam, x + (sx + 0.5f) / 8, y + (sy + 0.5f) / 8));
          double c = fabs((double)d.y), f = c * (NT - 1);
          int i = (int)f;
          if (i >= NT - 1) i = NT - 2;
          double a = f - i, base = base_mean;
          if (base_at) {
            double t = -(double)cam.origin.y / d.y;
            base = base_at(cam.origin.x + t * d.x, cam.origin.z + t * d.z);
          }
          double v = base * ((1 - a) * ad[i] + a * ad[i + 1]) + (1 - a) * as[i] + a * as[i + 1];
          expect[(y / 4) * tiles_x + x / 4] += v / (64.0 * 16.0);
        }
  double *tile = render_tiles4(devs, ndev, &blob, tech, spp_per_batch, 9000);
  const char *tn = tech == IBPT_TECHNIQUE_PT ? "pt" : tech == IBPT_TECHNIQUE_LT ? "lt" : "ibpt";
  double worst = 0, sum = 0, sum_e = 0;
  uint32_t compared = 0;
  for (uint32_t t = 0; t < ntiles * 3; t++) {
    double mean, se, e = expect[t / 3];
    if (isnan(e)) continue;
    compared++;
    batch_stats(tile, BATCHES, (size_t)ntiles * 3, t, &mean, &se);
    sum += mean;
    sum_e += e;
    double z = (mean - e) / se;
    if (fabs(z) > fabs(worst)) worst = z;
    double max_se = (tech == IBPT_TECHNIQUE_LT ? 0.05 : 0.02) * e;
    if (!(fabs(z) <= TOL_SE) || !(se < max_se))
      fprintf(stderr, "%s %s: tile %u channel %u: %.5f +- %.5f, reference %.5f (z = %.2f)\n",
              scene, tn, t / 3, t % 3, mean, se, e, z);
    ASSERT(se < max_se);
    ASSERT(fabs(z) <= TOL_SE);
  }
  printf("%s %s: image mean %.5f, reference %.5f; %u tiles x 3 channels within %.1f standard "
         "errors (worst %.2f)\n", scene, tn, sum / compared, sum_e / compared, compared / 3, TOL_SE, worst);
  free(expect);
  free(tile);
  free(blob.base);
}

/*
 * A Blender-exported normal map (tests/data/gltf/normalmap*.glb,
 * tools/make_gltf_normalmap.py): a diffuse PBR plane (base 0.8, roughness
 * 1) seen straight down under a sun of irradiance 3 from (0, 1, -1) / sqrt 2,
 * its map's quadrants tilted to +X, +Y (up the image), -Y and flat. With
 * the exporter's tangents and with tangents derived from the UVs, every
 * 4x4 tile away from the quadrant borders and the plate's wrapped edge
 * must equal E f cos of the quadrant's known shading normal (the
 * independent plastic reference of pbr_ref.h) within TOL_SE standard
 * errors plus 1%: a flipped bitangent puts +Y's light on -Y (4x off).
 */
static void test_normal_map(ibpt_device_t **devs, int ndev, const char *model) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/tests/data/gltf/%s", test_source_dir(), model);
  ibpt_buf_t blob;
  camera_t cam = load_camera(path, 64, 64, &blob);
  uint32_t w = cam.width, hh = cam.height, tiles_x = w / 4, ntiles = tiles_x * (hh / 4);
  const double sun[3] = {0, M_SQRT1_2, -M_SQRT1_2}, irradiance = 3.0;
  double *expect = calloc(ntiles, sizeof(double));
  ASSERT(expect);
  for (uint32_t y = 0; y < hh; y++)
    for (uint32_t x = 0; x < w; x++)
      for (int sy = 0; sy < 8; sy++)
        for (int sx = 0; sx < 8; sx++) {
          vec3 d = v3_normalize(camera_film_dir(&cam, x + (sx + 0.5f) / 8, y + (sy + 0.5f) / 8));
          double t = -(double)cam.origin.y / d.y, px = cam.origin.x + t * d.x, pz = cam.origin.z + t * d.z;
          double v = NAN;
          /* Quadrants as the image shows the map: x < 0 left, z < 0 top
           * (Blender's +y); bilinear texels blur 0.25 m around borders. */
          if (fabs(px) > 0.3 && fabs(pz) > 0.3 && fabs(px) < 0.7 && fabs(pz) < 0.7) {
            double tn[3] = {0, 0, 1}, n[3];
            if (px < 0 && pz < 0) tn[0] = 0.6, tn[2] = 0.8;
            else if (px > 0 && pz < 0) tn[1] = 0.6, tn[2] = 0.8;
            else if (px < 0) tn[1] = -0.6, tn[2] = 0.8;
            /* As Blender stored it (bytes of c / 2 + 1 / 2, rounded), then
             * tangent x along +x, y up the image (-z), z out (+y). */
            for (int i = 0; i < 3; i++) tn[i] = 2.0 * floor((tn[i] * 0.5 + 0.5) * 255.0 + 0.5) / 255.0 - 1.0;
            double tl = sqrt(tn[0] * tn[0] + tn[1] * tn[1] + tn[2] * tn[2]);
            n[0] = tn[0] / tl, n[1] = tn[2] / tl, n[2] = -tn[1] / tl;
            /* A frame around n: only the dot products matter. */
            double a[3] = {0, 0, 1};
            double b1[3] = {a[1] * n[2] - a[2] * n[1], a[2] * n[0] - a[0] * n[2], a[0] * n[1] - a[1] * n[0]};
            double l = sqrt(b1[0] * b1[0] + b1[1] * b1[1] + b1[2] * b1[2]);
            for (int i = 0; i < 3; i++) b1[i] /= l;
            double b2[3] = {n[1] * b1[2] - n[2] * b1[1], n[2] * b1[0] - n[0] * b1[2], n[0] * b1[1] - n[1] * b1[0]};
            double o[3] = {-d.x, -d.y, -d.z}, lo[3], li[3];
            const double *f[3] = {b1, b2, n};
            for (int i = 0; i < 3; i++) {
              lo[i] = o[0] * f[i][0] + o[1] * f[i][1] + o[2] * f[i][2];
              li[i] = sun[0] * f[i][0] + sun[1] * f[i][1] + sun[2] * f[i][2];
            }
            v = irradiance * (0.8 * pbr_ref_f_cos(lo, li, 1.0, 1.5, 1) + pbr_ref_f_cos(lo, li, 1.0, 1.5, 2));
          }
          expect[(y / 4) * tiles_x + x / 4] += v / (64.0 * 16.0);
        }
  double *tile = render_tiles4(devs, ndev, &blob, IBPT_TECHNIQUE_PT, 2, 11000);
  double worst = 0;
  uint32_t compared = 0;
  for (uint32_t t = 0; t < ntiles * 3; t++) {
    double mean, se, e = expect[t / 3];
    if (isnan(e)) continue;
    compared++;
    batch_stats(tile, BATCHES, (size_t)ntiles * 3, t, &mean, &se);
    double err = fabs(mean - e) / (TOL_SE * se + 0.01 * e);
    if (err > worst) worst = err;
    if (!(err <= 1.0))
      fprintf(stderr, "%s: tile %u channel %u: %.5f +- %.5f, reference %.5f\n", model, t / 3, t % 3, mean, se, e);
    ASSERT(err <= 1.0);
  }
  /* 16 x 16 tiles, at least 2 x 2 of each quadrant away from its borders. */
  ASSERT(compared >= 16 * 3);
  printf("%s pt: %u tiles x 3 channels of the four normal-map quadrants match the reference (worst %.2f of "
         "the tolerance)\n", model, compared / 3, worst);
  free(expect);
  free(tile);
  free(blob.base);
}

/*
 * KHR_texture_transform as Blender wrote it (tests/data/gltf/
 * texture-transform.glb): an 8 x 8 texture of four colour quadrants (red,
 * green at the bottom, blue, yellow at the top, as Blender's rows go) seen
 * through a Mapping node of location (0.2, 0.1), rotation 30 degrees and
 * scale (1.5, 0.8). For UVs over the plate, the compiled material's lookup
 * (the kernels' own code on the host) must give the quadrant that
 * Blender's node picks in Blender's UV space (v up; T R S with R the
 * counter-clockwise rotation there; nearest texel, repeat), wherever the
 * point is over 0.6 texel from a colour edge (bilinear blending): the
 * spec's GLSL listing (glTF issue 1563) turns the texture the other way.
 */
static void test_texture_transform(void) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/tests/data/gltf/texture-transform.glb", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 16, 16, &blob), 0);
  scene_t sc = scene_view((const unsigned char *)blob.base);
  ASSERT(sc.h->num_pbr >= 1);
  IBPT_GLOBAL const ibpt_texref_t *ref = &scene_pbr(&sc)[0].tex[IBPT_TEXSLOT_BASE];
  ASSERT(ref->texture != IBPT_NO_INDEX);
  const double c = cos(M_PI / 6), sn = sin(M_PI / 6), N = 8;
  int checked = 0, seen[4] = {0, 0, 0, 0};
  for (int a = 0; a <= 40; a++)
    for (int b = 0; b <= 40; b++) {
      double u = a / 40.0, vb = b / 40.0; /* Blender's UV */
      double x = 0.2 + c * 1.5 * u - sn * 0.8 * vb, y = 0.1 + sn * 1.5 * u + c * 0.8 * vb;
      double tx = (x - floor(x)) * N, ty = (y - floor(y)) * N;
      double ex = fmin(fabs(tx - 4), fmin(tx, N - tx)), ey = fmin(fabs(ty - 4), fmin(ty, N - ty));
      if (ex < 0.6 || ey < 0.6) continue;
      int want = (ty >= 4) * 2 + (tx >= 4); /* 0 red, 1 green, 2 blue, 3 yellow */
      float al;
      vec3 got = tex_lookup(&sc, ref, (float)u, (float)(1.0 - vb), &al);
      int r = got.x > 0.3f, g = got.y > 0.3f, bl = got.z > 0.3f;
      int is = r && g && !bl ? 3 : r && !g && !bl ? 0 : !r && g && !bl ? 1 : !r && !g && bl ? 2 : -1;
      if (is != want)
        fprintf(stderr, "texture-transform.glb: uv (%.3f, %.3f): colour (%.3f %.3f %.3f), Blender's quadrant %d\n", u,
                1.0 - vb, got.x, got.y, got.z, want);
      ASSERT_EQ_INT(is, want);
      seen[want]++;
      checked++;
    }
  ASSERT(checked > 400 && seen[0] && seen[1] && seen[2] && seen[3]);
  printf("texture-transform.glb: %d UVs show the quadrant Blender's Mapping node picks (offset, 30 degrees, "
         "scale 1.5 x 0.8)\n", checked);
  free(blob.base);
}

/* sRGB byte to linear. */
static double srgb_linear(double b) {
  double c = b / 255.0;
  return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4);
}

/*
 * The base colour of scenes/pbr-textured-obj.json at (x, 0, z): the OBJ
 * quad spans x, z in [-1.5, 1.5] with u = (x + 1.5) / 3 and OBJ's v (up
 * in the image) = (1.5 - z) / 3, so the image row from the top is
 * (z + 1.5) / 3 of its height. scenes/textures/quadrants.png holds sRGB
 * greys 255 (top left), 64 (top right), 188 (bottom left), 137 (bottom
 * right) in 32x32-texel quadrants of a 64x64 image. NaN within two texels
 * of a quadrant border, where the bilinear lookup blends them.
 */
static double quadrant_base(double x, double z) {
  double u = (x + 1.5) / 3.0, row = (z + 1.5) / 3.0, band = 2.0 / 64.0;
  if (fabs(u - 0.5) < band || fabs(row - 0.5) < band) return NAN;
  static const double bytes[2][2] = {{255, 64}, {188, 137}}; /* [top/bottom][left/right] */
  return srgb_linear(bytes[row < 0.5 ? 0 : 1][u < 0.5 ? 0 : 1]);
}

/* test_determinism's renders: PT, 32 spp in chunks of 8, so that two
 * devices share them (a render this small is one chunk by default). */
static int render_det(ibpt_device_t **devs, int ndev, const ibpt_buf_t *blob, uint32_t seed,
                      ibpt_render_result_t *r) {
  ibpt_render_opts_t o = {0};
  o.technique = IBPT_TECHNIQUE_PT;
  o.spp = 32;
  o.seed = seed;
  o.rr_depth_override = UINT32_MAX;
  o.chunk_spp = 8;
  ibpt_diag_t diag = {{0}};
  return ibpt_render_local(devs, ndev, blob->base, blob->len, &o, r, &diag);
}

static void test_determinism(ibpt_device_t **devs, int ndev) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 64, 64, &blob), 0);
  ibpt_render_result_t a, b, c, other;
  ASSERT_EQ_INT(render_det(devs, 1, &blob, 5, &a), 0);
  ASSERT_EQ_INT(render_det(devs, 1, &blob, 5, &b), 0);
  size_t n = (size_t)a.width * a.height * 3;
  ASSERT(memcmp(a.pt_sum, b.pt_sum, n * sizeof(double)) == 0);
  printf("determinism: same seed, same device: identical sums\n");
  ASSERT_EQ_INT(render_det(devs, 1, &blob, 6, &other), 0);
  ASSERT(memcmp(a.pt_sum, other.pt_sum, n * sizeof(double)) != 0);
  ASSERT(ndev >= 2);
  ASSERT_EQ_INT(render_det(devs, 2, &blob, 5, &c), 0);
  ASSERT_EQ_INT(c.spp_pt, 32);
  double max_rel = 0;
  for (size_t i = 0; i < n; i++) {
    double d = fabs(a.pt_sum[i] - c.pt_sum[i]) / (fabs(a.pt_sum[i]) + 1e-12);
    if (d > max_rel) max_rel = d;
  }
  printf("one vs two devices: largest relative difference %.3g\n", max_rel);
  /* Only the order of double-precision additions differs. */
  ASSERT(max_rel < 1e-12);
  ibpt_render_result_free(&a);
  ibpt_render_result_free(&b);
  ibpt_render_result_free(&c);
  ibpt_render_result_free(&other);
  free(blob.base);
}

/* Pass launches of one PT render of `spp` at the blob's size on `ndev`
 * devices, with the default chunks and launch sizes. */
static size_t render_launches(ibpt_device_t **devs, int ndev, const ibpt_buf_t *blob,
                              uint32_t spp) {
  enum { SPANS = 64 };
  ibpt_busy_span_t spans[2][SPANS];
  size_t count[2] = {0, 0};
  for (int i = 0; i < ndev; i++) ibpt_device_record_spans(devs[i], spans[i], SPANS, &count[i]);
  ibpt_render_result_t r;
  ASSERT_EQ_INT(render_blob(devs, ndev, blob, IBPT_TECHNIQUE_PT, spp, 3, &r), 0);
  ASSERT_EQ_INT(r.spp_pt, spp);
  ibpt_render_result_free(&r);
  for (int i = 0; i < ndev; i++) {
    ibpt_device_record_spans(devs[i], NULL, 0, NULL);
    for (size_t k = 0; k < count[i]; k++) ASSERT(spans[i][k].end_ns > spans[i][k].start_ns);
  }
  return count[0] + count[1];
}

/*
 * Issue 11, work not tied to pixels: a small sample-limited render is not
 * cut into chunks of fewer paths than about one device launch (2^18).
 * 64x64 at 16 spp (65536 paths) is one chunk, one launch of the default
 * size, on one or two devices; it was four chunks of 16384 paths, each
 * paying its fixed costs (clearing, reduction, readback, merge, the
 * device thread's wake-up) and on a GPU each a launch far below what
 * the device wants in flight. A larger render still splits: 128x128 at
 * 32 spp (2^19 paths) is two chunks of 2^18, one launch each.
 */
static void test_small_render_chunks(ibpt_device_t **devs, int ndev) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t small, big;
  ASSERT_EQ_INT(load_blob(path, 64, 64, &small), 0);
  ASSERT_EQ_INT(load_blob(path, 128, 128, &big), 0);
  uint32_t lanes, steps;
  ibpt_device_launch_shape(devs[0], 64 * 64, 16, &lanes, &steps);
  /* The default launch takes the whole 16 spp at once. */
  ASSERT((uint64_t)lanes * steps >= 16);
  size_t one = render_launches(devs, 1, &small, 16);
  printf("small render: 64x64 at 16 spp, one device: %zu launch(es)\n", one);
  ASSERT_EQ_INT(one, 1);
  if (ndev >= 2) {
    size_t two = render_launches(devs, 2, &small, 16);
    printf("small render: 64x64 at 16 spp, two devices: %zu launch(es)\n", two);
    ASSERT_EQ_INT(two, 1);
  }
  ibpt_device_launch_shape(devs[0], 128 * 128, 16, &lanes, &steps);
  ASSERT((uint64_t)lanes * steps >= 16);
  size_t split = render_launches(devs, 1, &big, 32);
  printf("render of 2^19 paths: 128x128 at 32 spp: %zu launches\n", split);
  ASSERT_EQ_INT(split, 2);
  free(small.base);
  free(big.base);
}

/* Per-pixel tolerance of test_launch_size_independence, relative to the
 * pixel's sum plus 1% of the image's largest (so nearly black pixels are
 * not judged on their own ulps): two groupings of the same non-negative
 * float samples differ by at most about (terms added in float) * 2^-24
 * of the sum. PT adds 32 samples per pixel in float on the device (1e-5
 * is ~170 ulps; measured 3e-7); an LT pixel adds many more splats with
 * float atomics in any order (1e-4; measured 3e-6). */
#define LAUNCH_TOL_PT 1e-5
#define LAUNCH_TOL_LT 1e-4

static double max_pixel_diff(const double *a, const double *b, size_t n, double *peak) {
  double m = 0, top = 0;
  for (size_t i = 0; i < n; i++) top = fmax(top, fabs(a[i]));
  for (size_t i = 0; i < n; i++) {
    double d = fabs(a[i] - b[i]) / (fabs(a[i]) + 1e-2 * top);
    if (d > m) m = d;
  }
  *peak = top;
  return m;
}

/* Renders with the given launch size on every device (0: the default)
 * and chunk (samples per pixel a device takes at a time), and the PT
 * multiplier map's K (0: none). */
static void render_shaped_boost(ibpt_device_t **devs, int ndev, const ibpt_buf_t *blob,
                                ibpt_technique_t tech, uint32_t items, uint32_t chunk,
                                uint32_t pt_boost, ibpt_render_result_t *r) {
  for (int i = 0; i < ndev; i++) ibpt_device_set_launch_items(devs[i], items);
  ibpt_render_opts_t o = {0};
  o.technique = tech;
  o.spp = 32;
  o.seed = 11;
  o.rr_depth_override = UINT32_MAX;
  o.chunk_spp = chunk;
  o.pt_boost = pt_boost;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_render_local(devs, ndev, blob->base, blob->len, &o, r, &diag), 0);
  ASSERT_EQ_INT(r->spp_pt, tech == IBPT_TECHNIQUE_LT ? 0 : 32);
  ASSERT_EQ_INT(r->spp_lt, tech == IBPT_TECHNIQUE_PT ? 0 : 32);
  for (int i = 0; i < ndev; i++) ibpt_device_set_launch_items(devs[i], 0);
}

static void render_shaped(ibpt_device_t **devs, int ndev, const ibpt_buf_t *blob,
                          ibpt_technique_t tech, uint32_t items, uint32_t chunk,
                          ibpt_render_result_t *r) {
  render_shaped_boost(devs, ndev, blob, tech, items, chunk, 0, r);
}

static void test_launch_size_independence(ibpt_device_t **devs, int ndev) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 32, 32, &blob), 0);
  /* Launch sizes: one lane per pixel; 5 lanes (a stride that does not
   * divide the 32 samples); 32 lanes (one sample per work-item, the same
   * float order as one lane); fewer items asked than pixels (one lane).
   * With chunks of 32 one device takes everything; with chunks of 8 the
   * two devices share the samples. */
  struct {
    uint32_t items, chunk;
    int devs;
  } shapes[] = {{1024, 32, 1}, {5 * 1024, 32, 1}, {32 * 1024, 32, 1}, {300, 32, 1}, {3 * 1024, 8, 2}};
  const ibpt_technique_t techs[2] = {IBPT_TECHNIQUE_PT, IBPT_TECHNIQUE_LT};
  for (int t = 0; t < 2; t++) {
    ibpt_render_result_t base, again;
    render_shaped(devs, 1, &blob, techs[t], shapes[0].items, 32, &base);
    uint32_t lanes, steps;
    ibpt_device_launch_shape(devs[0], 32 * 32, 32, &lanes, &steps);
    size_t n = (size_t)base.width * base.height * 3;
    const double *bs = t == 0 ? base.pt_sum : base.lt_sum;
    for (size_t k = 1; k < sizeof(shapes) / sizeof(shapes[0]); k++) {
      if (shapes[k].devs > ndev) continue;
      ibpt_render_result_t r;
      render_shaped(devs, shapes[k].devs, &blob, techs[t], shapes[k].items, shapes[k].chunk, &r);
      ibpt_device_set_launch_items(devs[0], shapes[k].items);
      ibpt_device_launch_shape(devs[0], 32 * 32, shapes[k].chunk, &lanes, &steps);
      ibpt_device_set_launch_items(devs[0], 0);
      double peak;
      double d = max_pixel_diff(bs, t == 0 ? r.pt_sum : r.lt_sum, n, &peak);
      printf("launch size %s: %u items (%u lanes), chunk %u, %d device(s): largest pixel "
             "difference %.3g of the pixel\n", t == 0 ? "pt" : "lt", shapes[k].items, lanes,
             shapes[k].chunk, shapes[k].devs, d);
      ASSERT(peak > 0);
      ASSERT(d < (t == 0 ? LAUNCH_TOL_PT : LAUNCH_TOL_LT));
      /* Lanes really changed the grouping somewhere (else the test
       * proves nothing): the sums are not all the same bits. */
      if (k == 1 && t == 0) ASSERT(memcmp(bs, r.pt_sum, n * sizeof(double)) != 0);
      ibpt_render_result_free(&r);
    }
    ibpt_render_result_free(&base);
    /* The same configuration twice: the same bits for PT (fixed lane
     * order, no atomics); LT splats with float atomics, whose order the
     * device's threads decide, so rounding only. */
    render_shaped(devs, 1, &blob, techs[t], shapes[2].items, 32, &base);
    render_shaped(devs, 1, &blob, techs[t], shapes[2].items, 32, &again);
    if (t == 0) {
      ASSERT(memcmp(base.pt_sum, again.pt_sum, n * sizeof(double)) == 0);
      printf("launch size pt: the same configuration gives the same bits\n");
    } else {
      double peak;
      ASSERT(max_pixel_diff(base.lt_sum, again.lt_sum, n, &peak) < LAUNCH_TOL_LT);
    }
    ibpt_render_result_free(&base);
    ibpt_render_result_free(&again);
  }
  free(blob.base);
}

/*
 * The map's pixel classes (ibpt_pt_map_classify): the multipliers of each
 * class; on hidden-caustic (a caustic seen only through a glass sphere)
 * some specular-first pixels are of the caustic class, brighter than the
 * other specular-first pixels on average and with over twice their
 * variance per PT path (the class finds the caustic, not just glass); on `cornell`
 * (the caustic scene's blob with every material made diffuse) none is
 * specular. `blob` is cornell-caustic at 32x32.
 */
static void test_pt_map_classes(const ibpt_buf_t *cornell) {
  ASSERT_EQ_INT(ibpt_pt_map_multiplier(1, IBPT_PT_CLASS_CAUSTIC), 1);
  ASSERT_EQ_INT(ibpt_pt_map_multiplier(4, IBPT_PT_CLASS_DIFFUSE), 1);
  ASSERT_EQ_INT(ibpt_pt_map_multiplier(4, IBPT_PT_CLASS_SPECULAR), 4);
  ASSERT_EQ_INT(ibpt_pt_map_multiplier(4, IBPT_PT_CLASS_CAUSTIC), 4 * IBPT_PT_CAUSTIC_FACTOR);
  ASSERT_EQ_INT(ibpt_pt_map_multiplier(IBPT_PT_BOOST_MAX, IBPT_PT_CLASS_CAUSTIC), IBPT_PT_MAP_MAX);
  ASSERT(IBPT_PT_MAP_MAX <= 255); /* one byte per pixel */
  ibpt_diag_t diag = {{0}};
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/hidden-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  enum { S = 48 };
  ASSERT_EQ_INT(load_blob(path, S, S, &blob), 0);
  uint8_t cls[S * S], again[S * S];
  ASSERT_EQ_INT(ibpt_pt_map_classify(blob.base, blob.len, cls, &diag), 0);
  ASSERT_EQ_INT(ibpt_pt_map_classify(blob.base, blob.len, again, &diag), 0);
  ASSERT(memcmp(cls, again, sizeof(cls)) == 0);
  /* The same classes on 1 host thread and on 5 (rows shared out as they
   * come: a row lost or taken twice shows as 0xff or a mismatch). */
  for (int nt = 1; nt <= 5; nt += 4) {
    memset(again, 0xff, sizeof(again));
    ASSERT_EQ_INT(ibpt_pt_map_classify_threads(blob.base, blob.len, again, nt, &diag), 0);
    ASSERT(memcmp(cls, again, sizeof(cls)) == 0);
  }
  /* The specular-first pixels are those of the first-hit test. */
  scene_t sc = scene_view((const unsigned char *)blob.base);
  camera_t cam = camera_load(&sc);
  uint32_t n[3] = {0, 0, 0};
  for (uint32_t i = 0; i < S * S; i++) {
    ray_t r;
    r.o = cam.origin;
    r.d = v3_normalize(camera_film_dir(&cam, (float)(i % S) + 0.5f, (float)(i / S) + 0.5f));
    hit_t h;
    int spec = 0;
    if (scene_intersect(&sc, r, 0.0f, 3.0e38f, 0, &h)) {
      surface_t s = surface_at(&sc, r, &h);
      spec = bsdf_is_delta(&s.mat);
    }
    ASSERT_EQ_INT(cls[i] != IBPT_PT_CLASS_DIFFUSE, spec);
    n[cls[i]]++;
  }
  printf("pt map classes, hidden-caustic %dx%d: diffuse %u, specular %u, caustic %u\n", S, S, n[0],
         n[1], n[2]);
  ASSERT(n[IBPT_PT_CLASS_CAUSTIC] >= 4);
  ASSERT(n[IBPT_PT_CLASS_SPECULAR] >= 4);
  /* Mean luminance and variance per path of each class, from two
   * independent PT renders (no map: pt) of 32 samples. */
  ibpt_render_result_t r[2];
  ibpt_device_t *dev = NULL;
  ASSERT_EQ_INT(ibpt_device_open(0, &dev, &diag), 0);
  for (int k = 0; k < 2; k++)
    ASSERT_EQ_INT(render_blob_boost(&dev, 1, &blob, IBPT_TECHNIQUE_PT, 32, 5 + (uint32_t)k, 0, &r[k]), 0);
  double mean[3] = {0, 0, 0}, var[3] = {0, 0, 0};
  for (uint32_t i = 0; i < S * S; i++) {
    double l[2];
    for (int k = 0; k < 2; k++)
      l[k] = (0.2126 * r[k].pt_sum[3 * i] + 0.7152 * r[k].pt_sum[3 * i + 1] +
              0.0722 * r[k].pt_sum[3 * i + 2]) / 32.0;
    mean[cls[i]] += (l[0] + l[1]) / (2.0 * n[cls[i]]);
    var[cls[i]] += (l[0] - l[1]) * (l[0] - l[1]) / 2 * 32 / n[cls[i]];
  }
  printf("pt map classes: mean luminance specular %.3g, caustic %.3g; variance per path %.3g, %.3g\n",
         mean[1], mean[2], var[1], var[2]);
  ASSERT(mean[IBPT_PT_CLASS_CAUSTIC] > 1.3 * mean[IBPT_PT_CLASS_SPECULAR]);
  ASSERT(var[IBPT_PT_CLASS_CAUSTIC] > 2 * var[IBPT_PT_CLASS_SPECULAR]);
  for (int k = 0; k < 2; k++) ibpt_render_result_free(&r[k]);
  ibpt_device_close(dev);
  free(blob.base);
  /* Nothing specular: all diffuse. */
  ibpt_buf_t plain = {malloc(cornell->len), cornell->len};
  memcpy(plain.base, cornell->base, cornell->len);
  const ibpt_scene_header_t *hd = (const void *)plain.base;
  ibpt_material_t *mats = (ibpt_material_t *)(plain.base + hd->off_materials);
  for (uint32_t m = 0; m < hd->num_materials; m++) mats[m].type = IBPT_MAT_DIFFUSE;
  uint8_t c32[32 * 32];
  ASSERT_EQ_INT(ibpt_pt_map_classify(plain.base, plain.len, c32, &diag), 0);
  for (uint32_t i = 0; i < 32 * 32; i++) ASSERT_EQ_INT(c32[i], IBPT_PT_CLASS_DIFFUSE);
  free(plain.base);
}

/*
 * The per-pixel PT multiplier map (issue 11): the map is a deterministic
 * function of the scene, K where a specular surface is seen first; a run
 * without it is refused; with it, a pixel of multiplier 1 keeps the same
 * PT bits as without (its paths and weights are unchanged) while boosted
 * pixels change; the same configuration gives the same PT bits, one vs
 * two devices and other launch sizes and chunks (sample ranges merged in
 * other groupings) only rounding. Unbiasedness: the furnaces in main and
 * test_agreement.
 */
static void test_pt_map(ibpt_device_t **devs, int ndev) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 32, 32, &blob), 0);
  const uint32_t K = 4, np = 32 * 32;
  uint8_t map[32 * 32], again[32 * 32];
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, K, map, &diag), 0);
  ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, K, again, &diag), 0);
  ASSERT(memcmp(map, again, np) == 0);
  uint8_t cls[32 * 32];
  ASSERT_EQ_INT(ibpt_pt_map_classify(blob.base, blob.len, cls, &diag), 0);
  uint32_t boosted = 0;
  for (uint32_t i = 0; i < np; i++) {
    ASSERT(cls[i] <= IBPT_PT_CLASS_CAUSTIC);
    ASSERT_EQ_INT(map[i], ibpt_pt_map_multiplier(K, cls[i]));
    boosted += map[i] > 1;
  }
  printf("pt map: %u of %u pixels see a specular surface first (K = %u)\n", boosted, np, K);
  ASSERT(boosted > np / 50 && boosted < np / 2);
  test_pt_map_classes(&blob);
  ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, 1, again, &diag), 0);
  for (uint32_t i = 0; i < np; i++) ASSERT_EQ_INT(again[i], 1);
  ASSERT(ibpt_pt_map_compute(blob.base, blob.len, IBPT_PT_BOOST_MAX + 1, again, &diag) != 0);
  /* A boosted pass without its map is refused. */
  ASSERT_EQ_INT(ibpt_device_set_scene(devs[0], blob.base, blob.len, &diag), 0);
  ibpt_pass_params_t pp = {0};
  pp.width = pp.height = 32;
  pp.sample_count = 1;
  pp.max_depth = 4;
  pp.n_pt = pp.n_lt = 1;
  pp.pt_boost = K;
  float *film = malloc(np * 4 * sizeof(float));
  uint64_t rays;
  ASSERT_EQ_INT(ibpt_device_run_pass(devs[0], IBPT_TECH_PT, &pp, film, &rays, &diag), IBPT_EINVAL);
  map[0] = (uint8_t)(ibpt_pt_map_multiplier(K, IBPT_PT_CLASS_CAUSTIC) + 1);
  ASSERT_EQ_INT(ibpt_device_set_pt_map(devs[0], map, K, &diag), IBPT_EINVAL);
  ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, K, map, &diag), 0);
  free(film);

  ibpt_render_result_t off, on, on2, two;
  /* Chunks of 8 spp, so that two devices share the samples below. */
  render_shaped_boost(devs, 1, &blob, IBPT_TECHNIQUE_IBPT, 0, 8, 0, &off);
  render_shaped_boost(devs, 1, &blob, IBPT_TECHNIQUE_IBPT, 0, 8, K, &on);
  render_shaped_boost(devs, 1, &blob, IBPT_TECHNIQUE_IBPT, 0, 8, K, &on2);
  ASSERT_EQ_INT(on.spp_pt, 32);
  ASSERT_EQ_INT(on.spp_lt, 32);
  size_t n = (size_t)np * 3;
  ASSERT(memcmp(on.pt_sum, on2.pt_sum, n * sizeof(double)) == 0);
  /* The PT pass's work order with the map (ibpt_pt_map_order: pixels by
   * falling m, in pixel order within one m) moves pixels between
   * work-items, never paths between pixels' sums: in pixel order
   * ($IBPT_PT_ORDER=0) the same PT bits. */
  uint32_t order[32 * 32];
  uint8_t seen[32 * 32] = {0};
  ibpt_pt_map_order(map, np, order);
  for (uint32_t k = 0; k < np; k++) {
    ASSERT(order[k] < np && !seen[order[k]]);
    seen[order[k]] = 1;
    if (k > 0) {
      ASSERT(map[order[k - 1]] >= map[order[k]]);
      if (map[order[k - 1]] == map[order[k]]) ASSERT(order[k - 1] < order[k]);
    }
  }
  ASSERT(map[order[0]] > 1 && map[order[np - 1]] == 1);
  {
    ibpt_render_result_t plain;
    setenv("IBPT_PT_ORDER", "0", 1);
    render_shaped_boost(devs, 1, &blob, IBPT_TECHNIQUE_IBPT, 0, 8, K, &plain);
    unsetenv("IBPT_PT_ORDER");
    ASSERT(memcmp(on.pt_sum, plain.pt_sum, n * sizeof(double)) == 0);
    ibpt_render_result_free(&plain);
  }
  uint32_t same = 0, changed = 0;
  for (uint32_t i = 0; i < np; i++) {
    int eq = memcmp(on.pt_sum + 3 * i, off.pt_sum + 3 * i, 3 * sizeof(double)) == 0;
    if (map[i] == 1) {
      ASSERT(eq);
      same++;
    } else {
      changed += !eq;
    }
  }
  printf("pt map: %u unboosted pixels keep their PT bits, %u of %u boosted ones change\n", same,
         changed, boosted);
  ASSERT(changed > boosted * 9 / 10);
  if (ndev >= 2) {
    /* Chunks of 8 (as above): the two devices share the samples. */
    render_shaped_boost(devs, 2, &blob, IBPT_TECHNIQUE_IBPT, 0, 8, K, &two);
    double peak;
    double dpt = max_pixel_diff(on.pt_sum, two.pt_sum, n, &peak);
    double dlt = max_pixel_diff(on.lt_sum, two.lt_sum, n, &peak);
    printf("pt map: one vs two devices: largest pixel difference pt %.3g, lt %.3g\n", dpt, dlt);
    ASSERT(dpt < 1e-12);
    ASSERT(dlt < LAUNCH_TOL_LT);
    ibpt_render_result_free(&two);
  }
  /* Other launch sizes and chunks: only rounding. */
  const uint32_t items[2] = {5 * 1024, 300}, chunk[2] = {32, 8};
  for (int k = 0; k < 2; k++) {
    ibpt_render_result_t r;
    render_shaped_boost(devs, k == 1 ? ndev : 1, &blob, IBPT_TECHNIQUE_IBPT, items[k], chunk[k], K, &r);
    double peak;
    double dpt = max_pixel_diff(on.pt_sum, r.pt_sum, n, &peak);
    double dlt = max_pixel_diff(on.lt_sum, r.lt_sum, n, &peak);
    printf("pt map: %u items, chunk %u: largest pixel difference pt %.3g, lt %.3g\n", items[k],
           chunk[k], dpt, dlt);
    ASSERT(dpt < LAUNCH_TOL_PT);
    ASSERT(dlt < LAUNCH_TOL_LT);
    ibpt_render_result_free(&r);
  }
  ibpt_render_result_free(&off);
  ibpt_render_result_free(&on);
  ibpt_render_result_free(&on2);
  free(blob.base);
}

/* IBPT's weights at a pixel that sees a mirror or glass first (issue 11):
 * LE cannot pass the delta vertex x1 and LI's density there is a few 1e-5
 * of the PT strategies' (the lens area against the film's), so the PT
 * pass keeps the weight of those paths. Its m(p) paths per sample are
 * keyed s m + i, the keys of pt's first m S samples at the same seed:
 * the same paths, each weighted at most as much as in pt. So IBPT's PT
 * layer there is pt's image at m S samples (the same error, from the same
 * fireflies) up to the LT share of the weights, and the LT layer is that
 * small share. A density at the delta vertex, the lens or the map's
 * counts that gave LI (or anything but VE/VI) weight there would move
 * both sums by far more than SPEC_SHARE_MAX, and show as IBPT-only
 * variance at these pixels. Interior pixels only (all eight neighbours
 * specular-first too), so that no diffuse surface shares the pixel. */
#define SPEC_SHARE_MAX 1e-3
static void test_specular_first(ibpt_device_t **devs, int ndev) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  const uint32_t W = 32, K = 4, S = 4, np = W * W;
  ASSERT_EQ_INT(load_blob(path, W, W, &blob), 0);
  uint8_t map[32 * 32];
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, K, map, &diag), 0);
  ibpt_render_result_t ib, pt[2];
  ASSERT_EQ_INT(render_blob_boost(devs, ndev, &blob, IBPT_TECHNIQUE_IBPT, S, 11, K, &ib), 0);
  const uint32_t mult[2] = {ibpt_pt_map_multiplier(K, IBPT_PT_CLASS_SPECULAR),
                            ibpt_pt_map_multiplier(K, IBPT_PT_CLASS_CAUSTIC)};
  for (int k = 0; k < 2; k++)
    ASSERT_EQ_INT(render_blob_boost(devs, ndev, &blob, IBPT_TECHNIQUE_PT, mult[k] * S, 11, 0,
                                    &pt[k]), 0);
  double sum_pt = 0, sum_ib = 0, sum_lt = 0, worst = 0;
  uint32_t pixels = 0;
  for (uint32_t y = 1; y + 1 < W; y++)
    for (uint32_t x = 1; x + 1 < W; x++) {
      uint32_t i = y * W + x;
      int interior = 1;
      for (int dy = -1; dy <= 1; dy++)
        for (int dx = -1; dx <= 1; dx++) interior &= map[i + (uint32_t)(dy * (int)W + dx)] > 1;
      if (!interior) continue;
      int k = map[i] == mult[0] ? 0 : 1;
      ASSERT_EQ_INT(map[i], mult[k]);
      pixels++;
      for (int c = 0; c < 3; c++) {
        double a = pt[k].pt_sum[3 * i + c] / (double)pt[k].spp_pt;
        double b = ib.pt_sum[3 * i + c] / (double)ib.spp_pt;
        double l = ib.lt_sum[3 * i + c] / (double)ib.spp_lt;
        /* The same paths, each weighted at most as in pt (float sums in
         * another order: 1e-5). */
        ASSERT(b <= a * (1 + 1e-5) + 1e-9);
        if (a > 0 && 1 - b / a > worst) worst = 1 - b / a;
        sum_pt += a;
        sum_ib += b;
        sum_lt += l;
      }
    }
  printf("specular first: %u interior pixels (m = %u, %u): IBPT PT layer / pt at m S samples %.6f "
         "(largest pixel drop %.3g), LT layer / pt %.3g\n", pixels, mult[0], mult[1],
         sum_ib / sum_pt, worst, sum_lt / sum_pt);
  ASSERT(pixels >= np / 20);
  ASSERT(sum_pt > 0);
  ASSERT(sum_ib >= (1 - SPEC_SHARE_MAX) * sum_pt);
  ASSERT(worst <= 10 * SPEC_SHARE_MAX);
  ASSERT(sum_lt <= SPEC_SHARE_MAX * sum_pt);
  ibpt_render_result_free(&ib);
  for (int k = 0; k < 2; k++) ibpt_render_result_free(&pt[k]);
  free(blob.base);
}

/* The tile rule (ibpt_ratio_share_tiles) on synthetic per-tile variances
 * and costs: (a) identical tiles give the image rule's share; (b) on
 * random tiles (black ones, PT-only and LT-only ones among them) the
 * share is the minimum of its objective, the mean over tiles of MSE_b(s) /
 * MSE_b(s_b), against a grid of 10^4 shares; (c) each tile counts once:
 * scaling one tile's variances by 10^6 leaves the share as it was, and
 * one PT-only firefly tile among 99 tiles at 0.3 does not move it past
 * 0.35, where the image rule on the summed variances goes above 0.9. */
static double tile_objective(const double *vp, const double *vl, int n, double cp, double cl, double s) {
  double f = 0;
  for (int b = 0; b < n; b++) {
    double u = sqrt(vp[b] * cp), w = sqrt(vl[b] * cl);
    if (u + w > 0) f += (u * u / s + w * w / (1 - s)) / ((u + w) * (u + w));
  }
  return f;
}

static void test_ratio_rule_tiles(void) {
  enum { N = 100 };
  double vp[N], vl[N], cp = 2.3e-3, cl = 1.1e-3;
  for (int b = 0; b < N; b++) {
    vp[b] = 0.7;
    vl[b] = 3.1;
  }
  double s = ibpt_ratio_share_tiles(vp, vl, N, cp, cl), want = ibpt_ratio_share_image(0.7, 3.1, cp, cl);
  printf("ratio tiles: identical tiles %.6f, the image rule %.6f\n", s, want);
  ASSERT_NEAR(s, want, 1e-12);
  uint64_t rng = 12345;
  for (int b = 0; b < N; b++) {
    rng = rng * 6364136223846793005ull + 1442695040888963407ull;
    double x = (double)(rng >> 11) / 9007199254740992.0;
    rng = rng * 6364136223846793005ull + 1442695040888963407ull;
    double y = (double)(rng >> 11) / 9007199254740992.0;
    vp[b] = pow(10.0, 6 * x - 3);
    vl[b] = pow(10.0, 6 * y - 3);
    if (b % 17 == 0) vl[b] = 0; /* PT only */
    if (b % 23 == 0) vp[b] = 0; /* LT only */
    if (b == 50) vp[b] = vl[b] = 0; /* black */
  }
  s = ibpt_ratio_share_tiles(vp, vl, N, cp, cl);
  double fs = tile_objective(vp, vl, N, cp, cl, s), best = 1e300, at = 0;
  for (int k = 1; k < 10000; k++) {
    double f = tile_objective(vp, vl, N, cp, cl, k / 1e4);
    if (f < best) {
      best = f;
      at = k / 1e4;
    }
  }
  printf("ratio tiles: random tiles %.4f (objective %.9g), the grid's least %.4f (%.9g)\n", s, fs, at, best);
  ASSERT(fs <= best * (1 + 1e-12));
  ASSERT(fabs(s - at) <= 1e-4);
  vp[7] *= 1e6;
  vl[7] *= 1e6;
  double s2 = ibpt_ratio_share_tiles(vp, vl, N, cp, cl);
  printf("ratio tiles: one tile 10^6 x brighter in variance %.6f (was %.6f)\n", s2, s);
  ASSERT_NEAR(s2, s, 1e-12);
  double sum_p = 0, sum_l = 0;
  for (int b = 0; b < N; b++) {
    /* 99 tiles whose own split is 0.3, one PT-only firefly tile */
    double u = 0.3, w = 0.7;
    vp[b] = b ? u * u / cp : 1e4 / cp;
    vl[b] = b ? w * w / cl : 0;
    sum_p += vp[b];
    sum_l += vl[b];
  }
  s = ibpt_ratio_share_tiles(vp, vl, N, cp, cl);
  want = ibpt_ratio_share_image(sum_p, sum_l, cp, cl);
  printf("ratio tiles: 99 tiles at 0.3 and a PT-only firefly tile: %.4f; the image rule %.4f\n", s, want);
  ASSERT(s > 0.3 && s < 0.35);
  ASSERT(want > 0.9);
  /* no variance at all: 1:1 */
  for (int b = 0; b < N; b++) vp[b] = vl[b] = 0;
  ASSERT_NEAR(ibpt_ratio_share_tiles(vp, vl, N, cp, cl), 0.5, 0);
}

/* --ratio auto (and --ratio tiles, `rule`): the split follows the
 * measured variance and cost, the MIS weights stay at 1:1, so the image
 * is still unbiased (its mean within TOL_SE over BATCHES independent
 * renders of the 1:1 reference's), every render spends exactly 2N passes,
 * and the split moved off 1:1. */
static void test_ratio_auto_unbiased(ibpt_device_t **devs, int ndev, int rule) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 32, 32, &blob), 0);
  /* The reference: the same scene at 1:1, many samples. */
  ibpt_render_result_t ref;
  ASSERT_EQ_INT(render_blob(devs, ndev, &blob, IBPT_TECHNIQUE_IBPT, 2048, 77, &ref), 0);
  size_t n = (size_t)ref.width * ref.height * 3;
  float *img = malloc(n * sizeof(float));
  ibpt_render_result_image(&ref, img, NULL, NULL);
  double ref_mean = 0;
  for (size_t i = 0; i < n; i++) ref_mean += img[i] / (double)n;
  double batch[BATCHES], moved = 0;
  for (int b = 0; b < BATCHES; b++) {
    ibpt_render_opts_t o = {0};
    o.technique = IBPT_TECHNIQUE_IBPT;
    o.spp = 16;
    o.seed = 3000 + (uint32_t)b;
    o.rr_depth_override = UINT32_MAX;
    o.chunk_spp = 1;
    o.ratio_auto = 1;
    o.ratio_rule = rule;
    ibpt_render_result_t r;
    ibpt_diag_t diag = {{0}};
    ASSERT_EQ_INT(ibpt_render_local(devs, ndev, blob.base, blob.len, &o, &r, &diag), 0);
    ASSERT_EQ_INT(r.spp_pt + r.spp_lt, 32);
    ASSERT(r.spp_pt >= 1 && r.spp_lt >= 1);
    ASSERT(r.share_pt >= 0.1 && r.share_pt <= 0.9);
    moved = fmax(moved, fabs(r.share_pt - 0.5));
    ibpt_render_result_image(&r, img, NULL, NULL);
    batch[b] = 0;
    for (size_t i = 0; i < n; i++) batch[b] += img[i] / (double)n;
    ibpt_render_result_free(&r);
  }
  double mean, se;
  batch_stats(batch, BATCHES, 1, 0, &mean, &se);
  /* The 1:1 reference has 2048 spp against 16: its own error is small
   * next to se, but add it anyway (an eighth of a batch's, as spread). */
  double z = (mean - ref_mean) / (se * sqrt(1.0 + 1.0 / 128));
  printf("ratio %s: image mean %.5f +- %.5f against 1:1 %.5f (z = %.2f); split moved by up "
         "to %.2f from 0.5\n", rule == IBPT_RATIO_RULE_TILES ? "tiles" : "auto", mean, se, ref_mean, z, moved);
  ASSERT(fabs(z) <= TOL_SE);
  ASSERT(se < 0.02 * ref_mean);
  ASSERT(moved > 0.01);
  free(img);
  ibpt_render_result_free(&ref);
  free(blob.base);
}

/* --ratio auto on a short sample-limited render with the default chunks
 * (what ibpt-render --ratio auto --spp 64 does): the split is chosen
 * whatever the devices' relative speeds. Before the pilot, launches were
 * keyed by device time from the first chunk on, so on a machine where PT
 * cost 1.8x LT the cheaper technique took the launches, PT never merged
 * the chunks the variance needs, and the render stayed at 1:1 (CI's
 * failure of test_farm's offline comparison). Each technique's pilot
 * chunks are now counted 1:1, so both techniques merge the chunks on any
 * machine; the share is then the rule's on an independent, machine-free
 * estimate of the variances and the costs this render measured (within
 * RATIO_TOL_SE standard errors: no fixed distance from 1:1, which the
 * costs of another machine can bring the rule to), with exactly 2N
 * passes. */
static void test_ratio_auto_short(ibpt_device_t **devs, int ndev) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 64, 64, &blob), 0);
  ibpt_render_opts_t o = {0};
  ratio_progress_t rp = {{0, 0}, {0, 0}, {0, 0}};
  o.technique = IBPT_TECHNIQUE_IBPT;
  o.spp = 64;
  o.seed = 11;
  o.rr_depth_override = UINT32_MAX;
  /* The multiplier map's largest K makes a PT pass several times an LT
   * pass here, the case where the time-keyed launches starved PT. */
  o.pt_boost = IBPT_PT_BOOST_MAX;
  o.ratio_auto = 1;
  o.on_progress = ratio_on_progress;
  o.user = &rp;
  ibpt_render_result_t r;
  ibpt_diag_t diag = {{0}};
  ASSERT_EQ_INT(ibpt_render_local(devs, ndev, blob.base, blob.len, &o, &r, &diag), 0);
  printf("ratio auto, 64 spp with the default chunks: PT share %.3f, %llu PT + %llu LT spp\n", r.share_pt,
         (unsigned long long)r.spp_pt, (unsigned long long)r.spp_lt);
  ASSERT_EQ_INT((int)(r.spp_pt + r.spp_lt), 128);
  /* The independent variances, on device 0 with the same map. */
  uint8_t *map = malloc(64 * 64);
  ASSERT(map != NULL);
  ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, IBPT_PT_BOOST_MAX, map, &diag), 0);
  ASSERT_EQ_INT(ibpt_device_set_pt_map(devs[0], map, IBPT_PT_BOOST_MAX, &diag), 0);
  free(map);
  ratio_ref_t ref;
  ratio_reference(devs[0], &blob, o.seed, IBPT_PT_BOOST_MAX, &ref);
  ratio_check_offline(&ref, &rp, r.share_pt, "ratio auto, 64 spp");
  ibpt_render_result_free(&r);
  free(blob.base);
}

int main(void) {
  setvbuf(stdout, NULL, _IONBF, 0);
  ibpt_device_t *devs[2];
  int ndev = open_test_devices(devs, 2);
  ASSERT(ndev >= 1);
  /* IBPT_TEST_ONLY=ratio_auto: the --ratio auto checks alone (their runs
   * with IBPT_FAULT_SLOW_PASS, a machine where one technique is slower). */
  const char *only = getenv("IBPT_TEST_ONLY");
  if (only && !strcmp(only, "ratio_auto")) {
    test_ratio_rule_tiles();
    test_ratio_auto_unbiased(devs, ndev, IBPT_RATIO_RULE_IMAGE);
    test_ratio_auto_unbiased(devs, ndev, IBPT_RATIO_RULE_TILES);
    test_ratio_auto_short(devs, ndev);
    for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
    printf("test_render: the ratio auto checks passed\n");
    return 0;
  }
  /* IBPT_TEST_ONLY=pt_map: the multiplier map's checks alone. */
  if (only && !strcmp(only, "pt_map")) {
    test_pt_map(devs, ndev);
    for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
    printf("test_render: the pt map checks passed\n");
    return 0;
  }
  test_ratio_rule_tiles();
  test_texture_transform();
  test_determinism(devs, ndev);
  test_small_render_chunks(devs, ndev);
  test_launch_size_independence(devs, ndev);
  test_pt_map(devs, ndev);
  test_specular_first(devs, ndev);
  test_ratio_auto_unbiased(devs, ndev, IBPT_RATIO_RULE_IMAGE);
  test_ratio_auto_unbiased(devs, ndev, IBPT_RATIO_RULE_TILES);
  test_ratio_auto_short(devs, ndev);
  test_furnace(devs, ndev, IBPT_TECHNIQUE_PT, "furnace.json", 4, 0.05);
  test_furnace(devs, ndev, IBPT_TECHNIQUE_PT, "pinhole-furnace.json", 4, 0.05);
  test_furnace(devs, ndev, IBPT_TECHNIQUE_LT, "furnace.json", 16, 0.05);
  test_furnace(devs, ndev, IBPT_TECHNIQUE_IBPT, "furnace.json", 4, 0.05);
  test_furnace(devs, ndev, IBPT_TECHNIQUE_IBPT, "pinhole-furnace.json", 4, 0.05);
  /* With the PT multiplier map: 4 PT paths per sample where the mirror
   * and glass spheres are seen, weighted in both passes. */
  test_furnace_boost(devs, ndev, IBPT_TECHNIQUE_IBPT, "furnace.json", 4, 0.05, 4);
  test_furnace_boost(devs, ndev, IBPT_TECHNIQUE_IBPT, "pinhole-furnace.json", 4, 0.05, 4);
  /* Lights at infinity: a white scene inside a constant environment of
   * radiance 1 is 1 everywhere. */
  test_furnace(devs, ndev, IBPT_TECHNIQUE_PT, "env-furnace.json", 4, 0.05);
  test_furnace(devs, ndev, IBPT_TECHNIQUE_LT, "env-furnace.json", 16, 0.05);
  test_furnace(devs, ndev, IBPT_TECHNIQUE_IBPT, "env-furnace.json", 4, 0.05);
  /* The PBR plastic at metallic 0, roughness 1, white base: its albedo;
   * with a flat normal map: the same; with a checker base colour (texels
   * 1 and sRGB 64/255 = 0.0513 linear): the texture's mean times the
   * diffuse lighting plus the specular part. */
  const double checker_mean = 0.5 * (1.0 + 0.05126946);
  ibpt_technique_t pbr_techs[3] = {IBPT_TECHNIQUE_PT, IBPT_TECHNIQUE_LT, IBPT_TECHNIQUE_IBPT};
  for (int t = 0; t < 3; t++) {
    /* Light tracing reaches the camera only by LE from a sky-lit plate:
     * far more passes for an error bar of a few percent. */
    uint32_t spp = pbr_techs[t] == IBPT_TECHNIQUE_LT ? 40 : 2;
    test_pbr_plate(devs, ndev, pbr_techs[t], "pbr-furnace.json", 1.0, NULL, spp);
    test_pbr_plate(devs, ndev, pbr_techs[t], "pbr-normal-flat.json", 1.0, NULL, spp);
    /* The checker varies within a pixel: more samples for the same bar. */
    test_pbr_plate(devs, ndev, pbr_techs[t], "pbr-textured.json", checker_mean, NULL,
                   pbr_techs[t] == IBPT_TECHNIQUE_LT ? 2 * spp : 4 * spp);
  }
  /* Normal maps of a Blender export, with and without its tangents. */
  test_normal_map(devs, ndev, "normalmap.glb");
  test_normal_map(devs, ndev, "normalmap-notan.glb");
  /* An OBJ quad with texture coordinates ("vt") and a texture of four
   * grey quadrants: each where the OBJ's UVs put it (issue 10). */
  test_pbr_plate(devs, ndev, IBPT_TECHNIQUE_IBPT, "pbr-textured-obj.json", 0, quadrant_base, 2);
  /* Delta lights against the analytic irradiance (the inputs of
   * scenes/point-light.json and scenes/spot-light.json). */
  const punctual_case_t point = {"point-light.json", {0.3, 1, -0.2}, {2, 1.5, 1}, {0, 0, 0}, 0, 0, NULL};
  const punctual_case_t spot = {"spot-light.json", {0, 1.2, 0}, {3, 3, 3}, {0.2, -1, 0}, 40, 20, NULL};
  const punctual_case_t sun = {"sun.json", {0, 0, 0}, {1.5, 1.2, 1.0}, {0.4, -1, 0.3}, -1, 0, NULL};
  /* A textured area light: its texture modulates what every strategy
   * sees, and its sampling distribution is the density both passes use. */
  const punctual_case_t textured = {"emissive-texture.json", {0, 0, 0}, {0, 0, 0}, {0, 0, 0}, 0, 0,
                                    emissive_texture_radiance};
  /* The same lamp turned over and two-sided (emissive_two_sided, glTF's
   * doubleSided): its back face lights the plane with the same radiance,
   * sampled by the same cells, in every strategy. */
  const punctual_case_t two_sided = {"emissive-two-sided.json", {0, 0, 0}, {0, 0, 0}, {0, 0, 0}, 0, 0,
                                     emissive_texture_radiance};
  const ibpt_technique_t techs[3] = {IBPT_TECHNIQUE_PT, IBPT_TECHNIQUE_LT, IBPT_TECHNIQUE_IBPT};
  for (int t = 0; t < 3; t++) {
    test_punctual(devs, ndev, techs[t], &point, 8);
    test_punctual(devs, ndev, techs[t], &spot, 8);
    /* Light paths from the sun start anywhere on the bounding sphere's
     * disk, most of which the plane's 32x32 pixels do not see: more. */
    test_punctual(devs, ndev, techs[t], &sun, 32);
    test_punctual(devs, ndev, techs[t], &textured, techs[t] == IBPT_TECHNIQUE_LT ? 40 : 8);
    test_punctual(devs, ndev, techs[t], &two_sided, techs[t] == IBPT_TECHNIQUE_LT ? 40 : 8);
  }
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
  printf("test_render: all passed\n");
  return 0;
}
