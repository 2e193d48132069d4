/*
 * Agreement of independent estimators on a caustic Cornell box
 * (scenes/cornell-caustic.json, rendered at 64x64), a box lit by point,
 * spot and directional lights and objects under an environment map
 * (punctual-lights.json, env-map.json; pt left out for delta lights, see
 * main): MIS path tracing
 * (pt), light tracing (lt) and IBPT agree tile by tile (8x8 tiles of 8x8
 * pixels, 3 channels) within their combined standard errors, from batch
 * means over independent seeds. Light tracing alone sees specular surfaces
 * only through lens hits (LI), which a 2 cm lens almost never gets: in the
 * tiles where a specular surface is seen directly its estimate is
 * heavy-tailed and its batch standard error meaningless. Such tiles are
 * found by tracing primary rays on the host and left out of the
 * comparisons with lt; a tile takes part in a comparison only where both
 * estimates are decisive (relative standard error below 10%), and the test
 * requires that most tiles do.
 */
#include <stdlib.h>


#include "render_util.h"
#include "test_util.h"

#define BATCHES 32
#define SIZE 64
#define TILE 8
#define NT ((SIZE / TILE) * (SIZE / TILE))
/* Under Student's t with 31 degrees of freedom |z| > 5 has probability
 * about 2e-5, so some 500 comparisons fail by chance about 1% of the time;
 * the seeds are fixed, so the outcome is reproducible. */
#define TOL_SE 5.0
#define DECISIVE 0.10

typedef struct {
  double mean[NT * 3], se[NT * 3];
} tiles_t;

static void render_tiles(ibpt_device_t **devs, int ndev, const ibpt_buf_t *blob,
                         ibpt_technique_t tech, uint32_t spp, uint32_t seed0,
                         uint32_t pt_boost, tiles_t *out) {
  double *data = calloc((size_t)BATCHES * NT * 3, sizeof(double));
  float *rgb = malloc(sizeof(float) * SIZE * SIZE * 3);
  for (int b = 0; b < BATCHES; b++) {
    ibpt_render_result_t r;
    ASSERT_EQ_INT(render_blob_boost(devs, ndev, blob, tech, spp, seed0 + (uint32_t)b, pt_boost, &r), 0);
    ibpt_render_result_image(&r, rgb, NULL, NULL);
    for (int y = 0; y < SIZE; y++)
      for (int x = 0; x < SIZE; x++) {
        int t = (y / TILE) * (SIZE / TILE) + x / TILE;
        for (int c = 0; c < 3; c++)
          data[(size_t)b * NT * 3 + 3 * t + c] += rgb[3 * (y * SIZE + x) + c] / (TILE * TILE);
      }
    ibpt_render_result_free(&r);
  }
  for (int i = 0; i < NT * 3; i++) batch_stats(data, BATCHES, NT * 3, (size_t)i, &out->mean[i], &out->se[i]);
  free(data);
  free(rgb);
}

static int compare(const char *an, const tiles_t *a, const char *bn, const tiles_t *b,
                   const int *skip) {
  int compared = 0, failed = 0;
  double worst = 0;
  for (int i = 0; i < NT * 3; i++) {
    if (skip && skip[i / 3]) continue;
    if (!(a->se[i] < DECISIVE * a->mean[i]) || !(b->se[i] < DECISIVE * b->mean[i])) continue;
    compared++;
    /* A tile that sees only a constant environment directly is exact
     * under pt and ibpt alike (VI with weight 1; no light path connects
     * it beside a PT pass): no error bar, the means must be equal. */
    double se2 = a->se[i] * a->se[i] + b->se[i] * b->se[i];
    double z = se2 > 0 ? (a->mean[i] - b->mean[i]) / sqrt(se2)
                       : (fabs(a->mean[i] - b->mean[i]) < 1e-6 ? 0.0 : 1e9);
    if (fabs(z) > fabs(worst)) worst = z;
    if (!(fabs(z) <= TOL_SE)) {
      failed++;
      fprintf(stderr, "tile %d channel %d: %s %.5f +- %.5f vs %s %.5f +- %.5f (z = %.2f)\n", i / 3,
              i % 3, an, a->mean[i], a->se[i], bn, b->mean[i], b->se[i], z);
    }
  }
  printf("%s vs %s: %d of %d tile-channels decisive and compared, worst z = %.2f\n", an, bn,
         compared, NT * 3, worst);
  ASSERT_EQ_INT(failed, 0);
  return compared;
}

/* Renders the scene with pt, lt and ibpt and compares them pairwise;
 * without `pt_complete`, pt is left out (see main); with `pt_boost` > 1
 * also ibpt with the PT multiplier map of that K against pt and lt. */
static void agree_scene(ibpt_device_t **devs, int ndev, const char *scene, int pt_complete,
                        uint32_t pt_boost) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), scene);
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, SIZE, SIZE, &blob), 0);
  static tiles_t pt, lt, ibpt;
  if (pt_complete) render_tiles(devs, ndev, &blob, IBPT_TECHNIQUE_PT, 16, 100, 0, &pt);
  render_tiles(devs, ndev, &blob, IBPT_TECHNIQUE_LT, 16, 200, 0, &lt);
  render_tiles(devs, ndev, &blob, IBPT_TECHNIQUE_IBPT, 8, 300, 0, &ibpt);
  int specular[NT], nspec = 0;
  specular_tiles(&blob, TILE, specular);
  for (int t = 0; t < NT; t++) nspec += specular[t];
  printf("%s: %d of %d tiles see a specular surface directly\n", scene, nspec, NT);
  /* Most of the image must take part in each comparison. */
  if (pt_complete) ASSERT(compare("pt", &pt, "ibpt", &ibpt, NULL) > NT * 3 * 3 / 4);
  ASSERT(compare("lt", &lt, "ibpt", &ibpt, specular) > NT * 3 / 2);
  if (pt_complete) ASSERT(compare("pt", &pt, "lt", &lt, specular) > NT * 3 / 2);
  if (pt_boost > 1) {
    static tiles_t boosted;
    render_tiles(devs, ndev, &blob, IBPT_TECHNIQUE_IBPT, 8, 400, pt_boost, &boosted);
    if (pt_complete) ASSERT(compare("pt", &pt, "ibpt+map", &boosted, NULL) > NT * 3 * 3 / 4);
    ASSERT(compare("lt", &lt, "ibpt+map", &boosted, specular) > NT * 3 / 2);
  }
  free(blob.base);
}

int main(void) {
  setvbuf(stdout, NULL, _IONBF, 0);
  ibpt_device_t *devs[2];
  int ndev = open_test_devices(devs, 2);
  ASSERT(ndev >= 1);
  /* With the PT multiplier map too (K = 4 where the glass and mirror
   * spheres are seen). */
  agree_scene(devs, ndev, "cornell-caustic.json", 1, 4);
  /* An environment map and punctual lights (point, spot, directional):
   * the estimators of both passes, not only their weights, agree. Path
   * tracing alone has no strategy for caustics of delta lights (light,
   * specular surface, diffuse surface: the connection cannot pass the
   * specular vertex and the light cannot be hit), so with them only lt and
   * ibpt are complete and compared (pt is checked against the analytic
   * irradiance in test_render). */
  agree_scene(devs, ndev, "env-map.json", 1, 0);
  agree_scene(devs, ndev, "punctual-lights.json", 0, 0);
  /* Every kind of light at once: an area light, a point light, a sun and
   * an environment map, chosen among by power. */
  agree_scene(devs, ndev, "mixed-lights.json", 0, 0);
  /* The glTF PBR material in every form (textured plastic and metal,
   * rough glass, a normal map, a cut-out, an emissive quad) under that
   * quad and a spot light: all its lobes are rough, so pt is complete, and
   * the radiance and importance forms of rough refraction, the adjoint
   * correction of normal-mapped shading normals and the cut-outs must give
   * the same image in both passes. */
  agree_scene(devs, ndev, "pbr-mis.json", 1, 0);
  /* A lamp panel seen directly whose path of one segment the compiler
   * leaves to VI (its LE and LI of k = 1 out of both passes' weights)
   * beside a small sphere lamp that keeps it (mis_direct_le): ibpt's
   * weights of the light seen directly still sum to one. */
  agree_scene(devs, ndev, "direct-light.json", 1, 0);
  for (int i = 0; i < ndev; i++) ibpt_device_close(devs[i]);
  printf("test_agreement: all passed\n");
  return 0;
}
