/*
 * The judge of the one-float MIS: the PT and LT passes are compiled here
 * as host C with recording hooks; for every contribution they weight, the
 * whole path is rebuilt from its recorded vertices and the four densities
 * pVI, pVE, pLE, pLI are computed from scratch, in double precision, from
 * the formulas in ../shared/ibpt-notes.md (area measure, delta vertices
 * with p-> = p<- = 1, impossible strategies at 0, Russian roulette left
 * out). The kernel's incremental weight must agree to 1e-4 relative, the
 * generating strategy must have a positive density, and the reference
 * weights of each path sum to 1.
 */
#define IBPT_MIS_RECORD 1
#include "integrator/path_lt.h"
#include "integrator/path_pt.h"
#include "render_util.h"
#include "test_util.h"

#define MAX_VERTS 80

typedef struct {
  vec3 p, ng, ns;
  ibpt_material_t mat; /* resolved at the vertex (PBR textures applied) */
} vtx_t;

static vtx_t g_side[2][MAX_VERTS];
static const scene_t *g_sc;
static const camera_t *g_cam;
static double g_n_pt, g_n_lt;
static long g_checked[4], g_failed, g_by_type[IBPT_LIGHT_TYPES];
/* Weights judged on paths through a PBR vertex, by what it is. */
static long g_pbr_paths, g_pbr_glass, g_pbr_metal, g_pbr_boundary;
static int g_pbr_boundary_ok;
static double g_worst;
/* The per-pixel PT multiplier map (NULL: none), the pixel of the PT path
 * being traced and the pixel an LT weight about to be recorded counts. */
static const uint8_t *g_map;
static uint32_t g_pt_pixel, g_lt_pixel;
static long g_pixel_checked, g_pixel_edge;
/* The path being judged: X[0..k], whether X[k] is a light at infinity
 * (then X[k].p is the unit direction toward it); see reference_densities. */
static int g_k, g_inf;

void mis_record_pixel(ibpt_u32 pixel) { g_lt_pixel = pixel; }

/* The PT count multiplier of pixel p. */
static double map_at(uint32_t p) { return g_map ? g_map[p] : 1.0; }

/* The pixel a path X[0] X[1] ... lands on, from the vertices alone,
 * against the one whose count the kernel used (`used`): the same, but for
 * film points within a thousandth of a pixel of a pixel's edge (float
 * rounding may put those on either side; counted). So both passes weigh a
 * path with the count of one pixel, and its weights sum to 1. */
static void check_pixel(const vtx_t *X, int k, uint32_t used) {
  if (!g_map) return;
  vec3 w = k == 1 && g_inf ? X[1].p : v3_normalize(v3_sub(X[1].p, X[0].p));
  float fx, fy;
  if (!camera_film_coords(g_cam, X[0].p, w, &fx, &fy)) {
    g_pixel_edge++;
    return;
  }
  uint32_t p = (uint32_t)fy * g_cam->width + (uint32_t)fx;
  g_pixel_checked++;
  if (p == used) return;
  double ex = fx - floor(fx), ey = fy - floor(fy);
  if (fmin(fmin(ex, 1 - ex), fmin(ey, 1 - ey)) < 1e-3) {
    g_pixel_edge++;
    return;
  }
  if (g_failed < 10)
    fprintf(stderr, "weight counted pixel %u, the path lands on %u (%.4f, %.4f)\n", used, p, fx,
            fy);
  g_failed++;
}
/* Weights judged on paths ending on a textured emitter, and those whose
 * light point lies within float rounding of a cell's edge (there the
 * kernel's float barycentrics and the reference's double ones may name
 * neighbouring cells of different densities; counted, must stay rare). */
static long g_textured, g_cell_edge;
/* Weights judged on paths that leave an area light by its back face, by
 * strategy (two-sided emitters only; a one-sided light's back face
 * emitting is a failure). */
static long g_back[4];
/* Weights judged on paths of one segment: VI of lights left to VI (no
 * LE of one segment beside a PT pass), LE, and LE of lights left to VI
 * (light tracing alone). */
static long g_direct_vi, g_direct_le, g_direct_le_left;
/* Set while paths are traced only to count their rays (no judging). */
static int g_quiet;

void mis_record_vertex(int side, int index, vec3 p, vec3 ng, vec3 ns, const ibpt_material_t *mat) {
  if (index >= MAX_VERTS) return;
  vtx_t v = {p, ng, ns, {{0, 0, 0}, 0, 0, 0, 0, 0, IBPT_NO_INDEX, 0, {0, 0}}};
  if (mat) v.mat = *mat;
  g_side[side][index] = v;
}

/* The light of the path being judged. */
static const ibpt_light_t *g_light;

/* Unit direction from X[i] to X[j] (neighbours). */
static vec3 seg_dir(const vtx_t *X, int i, int j) {
  if (g_inf && j == g_k) return X[g_k].p;
  if (g_inf && i == g_k) return v3_neg(X[g_k].p);
  return v3_normalize(v3_sub(X[j].p, X[i].p));
}

/* |cos| at X[i] toward X[j]; 1 at a light without a surface. */
static double seg_cos(const vtx_t *X, int i, int j) {
  if (i == g_k && (g_inf || g_light->type != IBPT_LIGHT_AREA)) return 1.0;
  return fabs((double)v3_dot(X[i].ng, seg_dir(X, i, j)));
}

static double seg_dist2(const vtx_t *X, int i, int j) {
  if (g_inf && (i == g_k || j == g_k)) return 1.0;
  vec3 d = v3_sub(X[i].p, X[j].p);
  return (double)v3_dot(d, d);
}

/* At a delta vertex X[i], p<-(X[i], X[i-1]) / p->(X[i], X[i+1]) per unit
 * projected solid angle (geometric normal), in double: the Jacobian of
 * the specular map X[i-1] -> X[i+1] (1 for a reflection; for a refraction
 * about the shading normal, étendue: (eta_prev / eta_next)^2 cos_prev /
 * cos_next against ns) times |cos_next| / |cos_prev| against ng. */
static double delta_ratio(const vtx_t *X, int i) {
  vec3 a = seg_dir(X, i, i - 1), b = seg_dir(X, i, i + 1);
  vec3 ng = X[i].ng, ns = X[i].ns;
  double ga = v3_dot(a, ng), gb = v3_dot(b, ng);
  double r = fabs(gb) / fabs(ga);
  if (ga * gb < 0) {
    double sa = v3_dot(a, ns), sb = v3_dot(b, ns), ior = X[i].mat.ior;
    double ea = sa > 0 ? 1.0 : ior, eb = sb > 0 ? 1.0 : ior;
    r *= (ea * ea) / (eb * eb) * fabs(sa) / fabs(sb);
  }
  return r;
}

/* Projected-solid-angle density at X[i] (1 <= i <= k-1) of sampling
 * toward X[j] given the other neighbour X[o]; at a delta vertex 1 toward
 * the light (j > i) and delta_ratio toward the lens (j < i), so that
 * each of the four densities carries the deltas' ratio once. */
static double bsdf_proj(const vtx_t *X, int i, int o, int j, int *delta) {
  const ibpt_material_t *m = &X[i].mat;
  *delta = bsdf_is_delta(m);
  if (*delta) return j > i ? 1.0 : delta_ratio(X, i);
  vec3 wo = seg_dir(X, i, o);
  vec3 wi = seg_dir(X, i, j);
  float pdf, pdf_rev;
  bsdf_eval(m, X[i].ns, X[i].ng, wo, wi, &pdf, &pdf_rev);
  return (double)pdf / seg_cos(X, i, j);
}

/*
 * The density per unit area of point p on area light l, from scratch:
 * its barycentrics in double, its cell (the numbering of emitter.h: row
 * j from 2nj - j^2, upright 2i, inverted 2i + 1) and the cell's share of
 * the light's CDF. Sets *edge when p lies within 3e-5 (cells) of a cell's edge.
 */
static int ref_cell(const ibpt_light_t *l, vec3 p, int *edge) {
  const ibpt_triangle_t *t = &scene_triangles(g_sc)[l->prim];
  double d[3] = {(double)p.x - t->v0[0], (double)p.y - t->v0[1], (double)p.z - t->v0[2]};
  double a11 = 0, a12 = 0, a22 = 0, r1 = 0, r2 = 0;
  for (int c = 0; c < 3; c++) {
    a11 += (double)t->e1[c] * t->e1[c];
    a12 += (double)t->e1[c] * t->e2[c];
    a22 += (double)t->e2[c] * t->e2[c];
    r1 += d[c] * t->e1[c];
    r2 += d[c] * t->e2[c];
  }
  double det = a11 * a22 - a12 * a12;
  double b1 = (r1 * a22 - r2 * a12) / det, b2 = (r2 * a11 - r1 * a12) / det;
  int n = (int)l->cells;
  double x = b1 * n, y = b2 * n;
  int j = (int)floor(y), i = (int)floor(x);
  if (j < 0) j = 0;
  if (j > n - 1) j = n - 1;
  if (i < 0) i = 0;
  if (i > n - 1 - j) i = n - 1 - j;
  double fx = x - i, fy = y - j;
  int flip = fx + fy > 1 && i + j + 2 <= n;
  /* The triangle's own edges are no cell boundary, but a point on one of
   * them can still lie on a boundary between two cells along it (near a
   * cell corner there): each family of cell edges counts unless the point
   * is on the triangle's edge of that family. */
  double mx = x < 3e-5 ? 1 : fmin(fabs(fx), fabs(1 - fx));
  double my = y < 3e-5 ? 1 : fmin(fabs(fy), fabs(1 - fy));
  double md = n - x - y < 3e-5 ? 1 : fabs(fx + fy - 1);
  *edge = fmin(mx, fmin(my, md)) < 3e-5;
  return 2 * n * j - j * j + 2 * i + flip;
}

static double ref_area_pdf(const ibpt_light_t *l, vec3 p, int *edge) {
  *edge = 0;
  double uniform = (double)l->pdf_select / l->area;
  if (l->cells < 2) return uniform;
  int n = (int)l->cells, idx = ref_cell(l, p, edge);
  const float *cdf = scene_light_dist(g_sc) + l->dist;
  return uniform * ((double)cdf[idx + 1] - cdf[idx]) * n * n;
}

/* The four path densities of X[0..k] (X[0] on the lens, X[k] on light). */
static void reference_densities(const vtx_t *X, int k, ibpt_u32 light, double p[4], int *edge) {
  *edge = 0;
  double r = g_cam->radius;
  double p_lens = r > 0 ? 1.0 / (M_PI * r * r) : 1.0; /* pinhole: a common factor */
  const ibpt_light_t *l = &scene_lights(g_sc)[light];
  g_k = k;
  g_light = l;
  g_inf = l->type == IBPT_LIGHT_DIRECTIONAL || l->type == IBPT_LIGHT_ENV;
  int delta_pos = l->type == IBPT_LIGHT_POINT || l->type == IBPT_LIGHT_SPOT ||
                  l->type == IBPT_LIGHT_DIRECTIONAL;
  /* The light endpoint's density, and the emission density toward X[k-1]
   * (projected solid angle; per unit disk area at infinity). */
  double p_light, p_emit;
  double rb = g_sc->h->bound_radius;
  if (l->type == IBPT_LIGHT_AREA) {
    p_light = ref_area_pdf(l, X[k].p, edge);
    /* Cosine-weighted on one face, or on either with probability 1/2. */
    p_emit = (l->flags & IBPT_LIGHT_FLAG_TWO_SIDED) ? 1.0 / (2.0 * M_PI) : 1.0 / M_PI;
  } else if (l->type == IBPT_LIGHT_ENV) {
    p_light = (double)l->pdf_select * env_pdf(g_sc, X[k].p);
    p_emit = 1.0 / (M_PI * rb * rb);
  } else if (l->type == IBPT_LIGHT_DIRECTIONAL) {
    p_light = l->pdf_select;
    p_emit = 1.0 / (M_PI * rb * rb);
  } else {
    p_light = l->pdf_select;
    double cos_outer = l->type == IBPT_LIGHT_SPOT ? l->cos_outer : -1.0;
    vec3 w = seg_dir(X, k, k - 1);
    double inside = l->type == IBPT_LIGHT_POINT || v3_dot(w, v3_load(l->dir)) > l->cos_outer;
    p_emit = inside ? 1.0 / (2 * M_PI * (1.0 - cos_outer)) : 0.0;
  }
  double G[MAX_VERTS];
  for (int i = 0; i < k; i++) {
    double c0 = i == 0 ? (double)v3_dot(seg_dir(X, 0, 1), g_cam->forward) : seg_cos(X, i, i + 1);
    G[i] = c0 * seg_cos(X, i + 1, i) / seg_dist2(X, i, i + 1);
  }
  /* fwd = pL0 * prod_{i=1}^{k-1} a->_i and rev = pLight * prod_{i=1}^{k-1}
   * a<-_i, with a->_i = p->(X[i-1], X[i]) G and a<-_i = p<-(X[i+1], X[i]) G. */
  int d, delta_1 = 0, delta_km1 = 0;
  vec3 dir01 = seg_dir(X, 0, 1);
  double ct = (double)v3_dot(dir01, g_cam->forward);
  double area = 4.0 * g_cam->tan_w * g_cam->tan_h;
  double pcam = 1.0 / (area * ct * ct * ct * ct);
  double fwd = p_lens, rev = p_light;
  for (int i = 1; i <= k - 1; i++) {
    double pf = i == 1 ? pcam : bsdf_proj(X, i - 1, i - 2, i, &d);
    fwd *= pf * G[i - 1];
    double pr = i + 1 == k ? p_emit : bsdf_proj(X, i + 1, i + 2, i, &d);
    rev *= pr * G[i];
  }
  double a_k = (k == 1 ? pcam : bsdf_proj(X, k - 1, k - 2, k, &d)) * G[k - 1];
  double a_0 = (k == 1 ? p_emit : bsdf_proj(X, 1, 2, 0, &d)) * G[0];
  if (k >= 2) {
    delta_km1 = bsdf_is_delta(&X[k - 1].mat);
    delta_1 = bsdf_is_delta(&X[1].mat);
  }
  /* Delta lights cannot be hit (no VI) and are not seen directly (no
   * strategy makes their paths of one segment). */
  p[MIS_VI] = delta_pos ? 0.0 : fwd * a_k;
  p[MIS_VE] = (k >= 2 && !delta_km1) ? fwd * p_light : 0.0;
  /* A light the compiler left to VI has no LE of one segment beside a PT
   * pass (mis_direct_le). */
  int direct = !(l->flags & IBPT_LIGHT_FLAG_NO_DIRECT_LE) || !(g_n_pt > 0);
  p[MIS_LE] = (k == 1 ? !delta_pos && direct : !delta_1) ? rev * p_lens : 0.0;
  p[MIS_LI] = r > 0 && !(k == 1 && delta_pos) ? rev * a_0 : 0.0;
}

void mis_record_weight(int strategy, int k, vec3 endpoint, vec3 endpoint_n, ibpt_u32 light,
                       float w) {
  if (k + 1 > MAX_VERTS || g_quiet) return;
  vtx_t X[MAX_VERTS];
  if (strategy == MIS_VI || strategy == MIS_VE) {
    for (int i = 0; i <= k; i++) X[i] = g_side[0][i];
    if (strategy == MIS_VE) X[k] = (vtx_t){endpoint, endpoint_n, endpoint_n, {{0, 0, 0}, 0, 0, 0, 0, 0, IBPT_NO_INDEX, 0, {0, 0}}};
  } else {
    /* Light-side vertices v0..v_{k-1}: X[i] = v_{k-i}; X[0] the lens. */
    for (int i = 1; i <= k; i++) X[i] = g_side[1][k - i];
    X[0] = (vtx_t){endpoint, endpoint_n, endpoint_n, {{0, 0, 0}, 0, 0, 0, 0, 0, IBPT_NO_INDEX, 0, {0, 0}}};
  }
  double p[4];
  int edge;
  reference_densities(X, k, light, p, &edge);
  g_by_type[scene_lights(g_sc)[light].type]++;
  if (k == 1 && (scene_lights(g_sc)[light].flags & IBPT_LIGHT_FLAG_NO_DIRECT_LE) && strategy == MIS_VI)
    g_direct_vi++;
  if (k == 1 && strategy == MIS_LE) {
    g_direct_le++;
    g_direct_le_left += (scene_lights(g_sc)[light].flags & IBPT_LIGHT_FLAG_NO_DIRECT_LE) != 0;
  }
  if (scene_lights(g_sc)[light].cells >= 2) g_textured++;
  if (scene_lights(g_sc)[light].type == IBPT_LIGHT_AREA &&
      (double)v3_dot(X[k].ng, v3_sub(X[k - 1].p, X[k].p)) < 0) {
    if (!(scene_lights(g_sc)[light].flags & IBPT_LIGHT_FLAG_TWO_SIDED)) {
      if (g_failed < 10)
        fprintf(stderr, "strategy %d, k %d: light %u is one-sided, the path leaves its back\n",
                strategy, k, light);
      g_failed++;
      return;
    }
    g_back[strategy]++;
  }
  if (edge) {
    g_cell_edge++;
    return;
  }
  int pbr = 0, glass = 0, metal = 0;
  for (int i = 1; i < k; i++)
    if (X[i].mat.type == IBPT_MAT_PBR) {
      pbr = 1;
      glass |= X[i].mat.transmission > 0;
      metal |= X[i].mat.metallic > 0.5f;
    }
  g_pbr_paths += pbr;
  g_pbr_glass += glass;
  g_pbr_metal += metal;
  /* The PT count of the path's pixel: the one traced (PT) or the one the
   * splat lands on (LT, checked against the vertices). */
  int lt = strategy == MIS_LE || strategy == MIS_LI;
  check_pixel(X, k, lt ? g_lt_pixel : g_pt_pixel);
  double npt = g_n_pt * IBPT_MIS_PT_STRATA * map_at(lt ? g_lt_pixel : g_pt_pixel);
  double n[4] = {npt, npt, g_n_lt, g_n_lt};
  double sum = 0;
  for (int s = 0; s < 4; s++) sum += (n[s] * p[s]) * (n[s] * p[s]);
  double ref = (n[strategy] * p[strategy]) * (n[strategy] * p[strategy]) / sum;
  g_checked[strategy]++;
  if (!(p[strategy] > 0) && g_pbr_boundary_ok && pbr) {
    /* Rays start lifted off surfaces, so a segment's direction differs
     * from the sampled one by a few ulps; at the edge of a rough
     * refraction lobe (the microfacet normal on the wrong side, or past
     * the critical angle) the segment's density can be exactly 0 where the
     * sampled one was not, and the kernel keeps the sampled one. Such
     * measure-zero edge events are counted, and must stay rare. */
    g_pbr_boundary++;
    return;
  }
  if (!(p[strategy] > 0)) {
    g_failed++;
    fprintf(stderr, "strategy %d, k %d: the generating strategy has density %g\n", strategy, k,
            p[strategy]);
    return;
  }
  double rel = fabs((double)w - ref) / ref;
  if (rel > g_worst) g_worst = rel;
  if (!(rel <= 1e-4)) {
    if (g_failed < 10)
      fprintf(stderr, "strategy %d, k %d: kernel weight %.7g, reference %.7g (VI %g VE %g LE %g LI %g)\n",
              strategy, k, w, ref, p[0], p[1], p[2], p[3]);
    g_failed++;
  }
}

/* Traces `paths` PT and LT paths (LT only when n_lt > 0) of the scene at
 * 48x48, with the lens radius set to `aperture` when it is >= 0. */
/* Map kinds for check_scene_map(): none, the renderer's own (specular
 * first hits get K = 4, those that show a caustic 4K), a pseudo-random
 * one with every value 1..4K. */
enum { MAP_NONE, MAP_SPECULAR, MAP_RANDOM };

static void check_scene_map(const char *path, uint32_t paths, float n_pt, float n_lt, float aperture,
                            long min_li, long min_le, int map_kind) {
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 48, 48, &blob), 0);
  if (aperture >= 0) ((ibpt_scene_header_t *)blob.base)->camera.aperture_radius = aperture;
  uint8_t map[48 * 48] = {0};
  uint32_t boost = map_kind == MAP_NONE ? 1 : 4;
  long boosted = 0;
  if (map_kind == MAP_SPECULAR) {
    ibpt_diag_t diag = {{0}};
    ASSERT_EQ_INT(ibpt_pt_map_compute(blob.base, blob.len, boost, map, &diag), 0);
  }
  /* The renderer's map holds K and the caustic class's multiplier; the
   * random one every value up to the latter. */
  uint32_t top = ibpt_pt_map_multiplier(boost, IBPT_PT_CLASS_CAUSTIC);
  long at_top = 0;
  for (uint32_t i = 0; i < 48 * 48; i++) {
    if (map_kind == MAP_RANDOM) map[i] = (uint8_t)(1 + (rng_mix64(i + 12345) >> 40) % top);
    if (map_kind != MAP_NONE) ASSERT(map[i] >= 1 && map[i] <= top);
    boosted += map_kind != MAP_NONE && map[i] > 1;
    at_top += map_kind != MAP_NONE && map[i] == top;
  }
  if (map_kind != MAP_NONE) {
    ASSERT(boosted > 0);
    printf("map: %ld pixels above 1, %ld at %u\n", boosted, at_top, top);
  }
  g_map = map_kind == MAP_NONE ? NULL : map;
  g_pixel_checked = g_pixel_edge = 0;
  scene_t sc = scene_view((const unsigned char *)blob.base);
  camera_t cam = camera_load(&sc);
  g_sc = &sc;
  g_cam = &cam;
  g_n_pt = n_pt;
  g_n_lt = n_lt;
  memset(g_checked, 0, sizeof(g_checked));
  memset(g_by_type, 0, sizeof(g_by_type));
  g_failed = 0;
  g_pbr_paths = g_pbr_glass = g_pbr_metal = g_pbr_boundary = 0;
  g_textured = g_cell_edge = 0;
  memset(g_back, 0, sizeof(g_back));
  g_direct_vi = g_direct_le = g_direct_le_left = 0;
  g_worst = 0;
  ibpt_pass_params_t pp = {0};
  pp.seed = 77;
  pp.width = cam.width;
  pp.height = cam.height;
  pp.max_depth = 12;
  pp.rr_depth = 3;
  pp.n_pt = n_pt;
  pp.n_lt = n_lt;
  pp.pt_boost = boost;
  float *film = calloc((size_t)pp.width * pp.height * 4, sizeof(float));
  uint32_t nrays = 0;
  for (uint32_t i = 0; i < paths; i++) {
    uint32_t pixel = i % (pp.width * pp.height);
    g_pt_pixel = pixel;
    rng_t rng = rng_init(pp.seed, IBPT_TECH_PT, i / (pp.width * pp.height), pixel);
    if (n_pt > 0) pt_trace_path(&sc, &pp, pixel, (float)map_at(pixel), &rng, &nrays);
    if (n_lt > 0) {
      rng = rng_init_pass(pp.seed, IBPT_TECH_LT, i / (pp.width * pp.height), pixel,
                          pp.width * pp.height);
      lt_trace_path(&sc, &pp, map, &rng, film, &nrays);
    }
  }
  printf("%s (n_pt %g, n_lt %g, lens radius %g): checked VI %ld, VE %ld, LE %ld, LI %ld weights; "
         "worst relative error %.2g\n",
         path, n_pt, n_lt, (double)cam.radius, g_checked[0], g_checked[1], g_checked[2], g_checked[3], g_worst);
  printf("  by light: area %ld, point %ld, spot %ld, directional %ld, environment %ld\n",
         g_by_type[IBPT_LIGHT_AREA], g_by_type[IBPT_LIGHT_POINT], g_by_type[IBPT_LIGHT_SPOT],
         g_by_type[IBPT_LIGHT_DIRECTIONAL], g_by_type[IBPT_LIGHT_ENV]);
  if (g_back[0] + g_back[1] + g_back[2] + g_back[3])
    printf("  leaving a two-sided emitter's back face: VI %ld, VE %ld, LE %ld, LI %ld weights\n",
           g_back[0], g_back[1], g_back[2], g_back[3]);
  if (g_textured)
    printf("  on textured emitters: %ld weights, %ld at a cell's edge\n", g_textured, g_cell_edge);
  ASSERT(g_cell_edge * 100 <= g_textured + 100);
  if (g_pbr_paths)
    printf("  through PBR vertices: %ld weights (%ld through glass, %ld through metal), %ld at a "
           "lobe's edge\n", g_pbr_paths, g_pbr_glass, g_pbr_metal, g_pbr_boundary);
  if (map_kind != MAP_NONE)
    printf("  PT multiplier map (%s, K = %u): %ld of %d pixels boosted; LT pixels checked %ld, "
           "%ld at a pixel's edge\n", map_kind == MAP_SPECULAR ? "specular first hits" : "random",
           boost, boosted, 48 * 48, g_pixel_checked, g_pixel_edge);
  ASSERT(g_pixel_edge * 1000 <= g_pixel_checked + 1000);
  ASSERT(g_pbr_boundary * 10000 <= g_pbr_paths + 20000);
  ASSERT_EQ_INT(g_failed, 0);
  /* Every kind of light in the scene was judged, and VI wherever a light
   * can be hit. */
  int hittable = 0;
  for (uint32_t i = 0; i < sc.h->num_lights; i++) {
    ibpt_u32 t = scene_lights(&sc)[i].type;
    ASSERT(g_by_type[t] > 50);
    hittable |= !light_type_delta(t);
  }
  if (n_pt > 0) ASSERT(g_checked[MIS_VE] > 50);
  if (n_pt > 0 && hittable) ASSERT(g_checked[MIS_VI] > 50);
  if (n_lt > 0) ASSERT(g_checked[MIS_LE] >= min_le);
  if (n_lt > 0 && cam.radius >= 0.2f) ASSERT(g_checked[MIS_LI] >= min_li);
  free(film);
  free(blob.base);
  g_map = NULL;
}

static void check_scene_li(const char *path, uint32_t paths, float n_pt, float n_lt, float aperture,
                           long min_li) {
  check_scene_map(path, paths, n_pt, n_lt, aperture, min_li, 51, MAP_NONE);
}

/* check_scene_li() demanding the 20 lens hits a wide aperture gives a
 * closed scene with area lights. */
static void check_scene(const char *path, uint32_t paths, float n_pt, float n_lt, float aperture) {
  check_scene_li(path, paths, n_pt, n_lt, aperture, 21);
}

/*
 * The environment map's distribution on its own: the density integrates
 * to 1 over the sphere, sampled directions report the density env_pdf()
 * gives them, their histogram over the texels follows it (a chi-square
 * statistic per degree of freedom near 1), and a texel centre's direction
 * looks up that texel times the strength.
 */
static void check_env_map(void) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/env-map.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 16, 16, &blob), 0);
  scene_t sc = scene_view((const unsigned char *)blob.base);
  IBPT_GLOBAL const ibpt_env_t *e = &sc.h->env;
  ASSERT_EQ_INT(e->type, IBPT_ENV_MAP);
  uint32_t w = e->width, h = e->height;
  /* The integral, with a grid finer than the texels. */
  double integral = 0;
  int gu = 8 * (int)w, gv = 8 * (int)h;
  for (int j = 0; j < gv; j++)
    for (int i = 0; i < gu; i++) {
      float u = (i + 0.5f) / gu, v = (j + 0.5f) / gv;
      vec3 d = env_uv_to_dir(e, u, v);
      integral += env_pdf(&sc, d) * 2 * M_PI * M_PI * sin(M_PI * v) / ((double)gu * gv);
    }
  printf("environment map %ux%u: the density integrates to %.6f\n", w, h, integral);
  ASSERT_NEAR(integral, 1.0, 2e-3);
  /* Sampling: reported density, histogram. */
  uint32_t n = 2000000;
  double *count = calloc((size_t)w * h, sizeof(double));
  rng_t rng = rng_init(5, 0, 0, 0);
  double worst = 0;
  uint32_t at_pole = 0;
  for (uint32_t k = 0; k < n; k++) {
    vec3 d;
    float pdf = env_sample(&sc, rng_next(&rng), rng_next(&rng), &d);
    /* Only a direction that rounds onto a pole (sin theta = 0 in float)
     * has no density: the kernels then skip the sample. */
    if (!(pdf > 0)) {
      ASSERT(fabs(d.y) > 0.9999f);
      at_pole++;
      continue;
    }
    double rel = fabs(pdf - env_pdf(&sc, d)) / pdf;
    if (rel > worst) worst = rel;
    float u, v;
    ibpt_u32 i, j;
    env_dir_to_uv(e, d, &u, &v);
    env_texel(e, u, v, &i, &j);
    count[j * w + i] += 1;
  }
  ASSERT(worst < 1e-5);
  ASSERT(at_pole < n / 100000);
  double chi2 = 0;
  int dof = 0;
  for (uint32_t j = 0; j < h; j++)
    for (uint32_t i = 0; i < w; i++) {
      double p = env_texel_pdf(&sc, i, j) / ((double)w * h) * n;
      if (p < 20) continue;
      chi2 += (count[j * w + i] - p) * (count[j * w + i] - p) / p;
      dof++;
    }
  printf("  sampling: %d texels, chi-square per degree of freedom %.3f, %u of %u samples at a pole\n",
         dof, chi2 / dof, at_pole, n);
  ASSERT(dof > 100);
  ASSERT(chi2 / dof < 1.5);
  /* A texel centre looks up its texel. */
  for (uint32_t j = 1; j < h; j += 5)
    for (uint32_t i = 0; i < w; i += 7) {
      vec3 d = env_uv_to_dir(e, (i + 0.5f) / w, (j + 0.5f) / h);
      vec3 l = env_radiance(&sc, d);
      ASSERT_NEAR(l.y, scene_env_data(&sc)[3 * (j * w + i) + 1] * e->radiance[1], 1e-6);
    }
  /* The mapping is Blender's seen y-up (measured with Blender 3.4: the
   * centre column along +x_b, u = 1/4 along +y_b = -z, u = 3/4 along
   * -y_b = +z, the top row straight up), here without rotation. */
  ibpt_env_t plain = *e;
  plain.cos_rot = 1;
  plain.sin_rot = 0;
  const struct {
    vec3 d;
    float u, v;
  } known[] = {{{1, 0, 0}, 0.5f, 0.5f}, {{0, 0, -1}, 0.25f, 0.5f}, {{0, 0, 1}, 0.75f, 0.5f},
               {{0.70710678f, 0.70710678f, 0}, 0.5f, 0.25f}};
  for (int k = 0; k < 4; k++) {
    float u, v;
    env_dir_to_uv(&plain, known[k].d, &u, &v);
    ASSERT_NEAR(u, known[k].u, 1e-6);
    ASSERT_NEAR(v, known[k].v, 1e-6);
    vec3 back = env_uv_to_dir(&plain, u, v);
    ASSERT_NEAR(v3_dot(back, known[k].d), 1.0, 1e-6);
  }
  /* The rotation turns the map counter-clockwise seen from above: a
   * feature along +x appears along -z after 90 degrees. */
  plain.cos_rot = 0;
  plain.sin_rot = 1;
  {
    float u, v;
    env_dir_to_uv(&plain, v3(0, 0, -1), &u, &v);
    ASSERT_NEAR(u, 0.5, 1e-6);
  }
  free(count);
  free(blob.base);
}

/*
 * The textured emitters' distribution on its own (kernels/light/emitter.h),
 * for every textured light of a scene: its density integrates to 1 over
 * its triangle (at the centroids of a subdivision four times finer than
 * its cells, exact for a density constant per cell), every sampled point
 * reports the density ref_area_pdf() finds for it, and the points'
 * histogram over the cells follows the CDF (chi-square per degree of
 * freedom near 1). Returns the number of textured lights.
 */
static int check_emitter_sampling(const scene_t *sc) {
  g_sc = sc;
  int textured = 0;
  for (uint32_t li = 0; li < sc->h->num_lights; li++) {
    const ibpt_light_t *l = &scene_lights(sc)[li];
    if (l->cells < 2 || !(l->pdf_select > 0)) continue;
    textured++;
    uint32_t n = l->cells, g = 4 * n, nc = n * n;
    double integral = 0;
    for (uint32_t j = 0; j < g; j++)
      for (uint32_t i = 0; i + j < g; i++) {
        integral += light_pdf_area(sc, li, (i + 1.0f / 3) / g, (j + 1.0f / 3) / g);
        if (i + j + 2 <= g) integral += light_pdf_area(sc, li, (i + 2.0f / 3) / g, (j + 2.0f / 3) / g);
      }
    integral *= (double)l->area / ((double)g * g) / l->pdf_select;
    ASSERT_NEAR(integral, 1.0, 1e-4);
    uint32_t ns = 200000;
    double *count = calloc(nc, sizeof(double));
    rng_t rng = rng_init(11, 0, li, 0);
    double worst = 0;
    long edges = 0;
    for (uint32_t k = 0; k < ns; k++) {
      vec3 p, nrm, rad;
      float pdf;
      light_area_point(sc, li, rng_next(&rng), rng_next(&rng), &p, &nrm, &rad, &pdf);
      int edge;
      int c = ref_cell(l, p, &edge);
      double ref = ref_area_pdf(l, p, &edge);
      if (edge) {
        edges++;
        continue;
      }
      ASSERT(c >= 0 && c < (int)nc);
      count[c] += 1;
      double rel = fabs(pdf - ref) / ref;
      if (rel > worst) worst = rel;
    }
    ASSERT(worst < 1e-5);
    ASSERT(edges * 100 < ns);
    double chi2 = 0;
    int dof = 0;
    const float *cdf = scene_light_dist(sc) + l->dist;
    for (uint32_t c = 0; c < nc; c++) {
      double e = ((double)cdf[c + 1] - cdf[c]) * (ns - edges);
      if (e < 20) continue;
      chi2 += (count[c] - e) * (count[c] - e) / e;
      dof++;
    }
    printf("textured emitter %u (%ux%u cells): density integrates to %.6f; %u samples, "
           "chi-square per degree of freedom %.3f over %d cells\n",
           li, n, n, integral, ns, chi2 / dof, dof);
    /* The statistic per degree of freedom has mean 1 and deviation
     * sqrt(2 / dof): four deviations. */
    ASSERT(dof >= 4);
    ASSERT(chi2 / dof < 1 + 4 * sqrt(2.0 / dof));
    free(count);
  }
  return textured;
}

/*
 * scenes/emissive-texture.json: a quad lamp whose 2x1 clamped texture is
 * bright (luminance Y0) in texel 0 and black in texel 1, so that its
 * bilinear emission along s is Y0 up to s = 1/4, a ramp to 0 at s = 3/4
 * and 0 beyond: half the power lies below s = 1/4, half in the ramp, none
 * beyond. The whole light sampler (light choice by power, then cells)
 * must follow: the share of emitted rays from s > 3/4 is only the cells'
 * floors and the cells straddling s = 3/4, and the two regions get about
 * half each (the piecewise-constant cells approximate the ramp).
 */
static void check_emitter_shares(void) {
  char path[1024];
  snprintf(path, sizeof(path), "%s/scenes/emissive-texture.json", test_source_dir());
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 16, 16, &blob), 0);
  scene_t sc = scene_view((const unsigned char *)blob.base);
  ASSERT_EQ_INT(check_emitter_sampling(&sc), 2);
  uint32_t ns = 400000, bins[3] = {0, 0, 0};
  rng_t rng = rng_init(13, 0, 0, 0);
  for (uint32_t k = 0; k < ns; k++) {
    light_sample_t ls;
    float u[5];
    for (int i = 0; i < 5; i++) u[i] = rng_next(&rng);
    ASSERT(light_sample_emit(&sc, u[0], u[1], u[2], u[3], u[4], &ls));
    /* The lamp: origin (-0.3, 1, -0.15), edge_u (0.6, 0, 0). */
    double sx = (ls.p.x + 0.3) / 0.6;
    bins[sx < 0.25 ? 0 : sx < 0.75 ? 1 : 2]++;
  }
  printf("emissive-texture: rays from s < 1/4 %.4f, 1/4..3/4 %.4f, beyond %.4f (power 1/2, 1/2, 0)\n",
         bins[0] / (double)ns, bins[1] / (double)ns, bins[2] / (double)ns);
  ASSERT(bins[2] < 0.03 * ns);
  ASSERT(fabs(bins[0] / (double)ns - 0.5) < 0.05);
  free(blob.base);
}

/*
 * scenes/two-sided-mis.json's emitters: a two-sided quad lamp, a
 * one-sided one of the same radiance, a two-sided textured PBR panel and
 * a two-sided inside-out sphere. The untextured lights' power (their
 * choice probability times the total) is pi A Y(L) on one face and twice
 * that on two; and the rays a two-sided light emits leave its back face
 * half of the time (within 5 standard errors), its front face otherwise,
 * each reporting the density 1 / (2 pi) per unit projected solid angle.
 */
static void check_two_sided_emitters(const char *path) {
  ibpt_buf_t blob;
  ASSERT_EQ_INT(load_blob(path, 16, 16, &blob), 0);
  scene_t sc = scene_view((const unsigned char *)blob.base);
  int two = 0, one = 0, textured_two = 0;
  for (uint32_t i = 0; i < sc.h->num_lights; i++) {
    const ibpt_light_t *l = &scene_lights(&sc)[i];
    if (l->type != IBPT_LIGHT_AREA) continue;
    int ts = (l->flags & IBPT_LIGHT_FLAG_TWO_SIDED) != 0;
    two += ts;
    one += !ts;
    if (l->cells) {
      textured_two += ts;
      continue;
    }
    double y = v3_luminance(v3_load(l->emission));
    double want = (ts ? 2.0 : 1.0) * M_PI * l->area * y;
    double got = (double)l->pdf_select * sc.h->total_power;
    ASSERT_NEAR(got, want, 1e-5 * want);
  }
  /* Two triangles per quad, one sphere. */
  ASSERT_EQ_INT(two, 5);
  ASSERT_EQ_INT(one, 2);
  ASSERT_EQ_INT(textured_two, 2);
  rng_t rng = rng_init(5, 0, 0, 0);
  long n_two = 0, back = 0;
  for (int i = 0; i < 40000; i++) {
    float u[5];
    light_sample_t ls;
    for (int j = 0; j < 5; j++) u[j] = rng_next(&rng);
    if (!light_sample_emit(&sc, u[0], u[1], u[2], u[3], u[4], &ls)) continue;
    const ibpt_light_t *l = &scene_lights(&sc)[ls.light];
    if (!(l->flags & IBPT_LIGHT_FLAG_TWO_SIDED)) {
      ASSERT(v3_dot(ls.n, ls.w) > 0);
      ASSERT_NEAR(ls.emit, 1.0 / M_PI, 1e-6);
      continue;
    }
    ASSERT_NEAR(ls.emit, 0.5 / M_PI, 1e-6);
    n_two++;
    back += v3_dot(ls.n, ls.w) < 0;
  }
  double share = back / (double)n_two, se = sqrt(0.25 / (double)n_two);
  printf("two-sided emitters: %ld of %ld emitted rays leave the back face (%.4f, 1/2 +- %.4f)\n",
         back, n_two, share, se);
  ASSERT(n_two > 10000);
  ASSERT(fabs(share - 0.5) < 5 * se);
  free(blob.base);
}

/*
 * The density ratio at a delta vertex against the LT pass's own sampling
 * of it (issue 11): with a shading normal, the specular map about ns
 * changes solid angle and the cosines against ng differ, so the ratio
 * p(v -> back) / p(v -> next) is not 1 but exactly what the LT pass's
 * adjoint correction |w_l.ns| |wi.ng| / (|w_l.ng| |wi.ns|) (path_lt.h)
 * says about that vertex, times (eta_light / eta_camera)^2 through a
 * refraction; and the PT pass's ratio (the other orientation) is its
 * inverse. Counting it as 1 gave light paths through a smooth-shaded
 * glass mesh the weight of their own fireflies. Mirror and glass, shading
 * normals tilted up to ~27 degrees, fixed seed.
 */
static void check_delta_jacobian(void) {
  uint32_t state = 12345u;
  long checked[2] = {0, 0};
  double worst = 0;
  for (int mt = 0; mt < 2; mt++) {
    ibpt_material_t m = {0};
    m.type = mt == 0 ? IBPT_MAT_DIELECTRIC : IBPT_MAT_MIRROR;
    m.ior = 1.5f;
    for (int c = 0; c < 3; c++) m.reflectance[c] = 1.0f;
    for (int t = 0; t < 20000; t++) {
      float u[7];
      for (int j = 0; j < 7; j++) {
        state = state * 1664525u + 1013904223u;
        u[j] = (float)(state >> 8) / 16777216.0f;
      }
      vec3 ng = v3(0, 0, 1);
      vec3 ns = v3_normalize(v3(0.5f * (u[0] - 0.5f) * 2, 0.5f * (u[1] - 0.5f) * 2, 1));
      float z = 2 * u[2] - 1, ph = 2 * (float)M_PI * u[3], rr = sqrtf(fmaxf(0, 1 - z * z));
      vec3 w_l = v3(rr * cosf(ph), rr * sinf(ph), z);
      if (fabsf(w_l.z) < 0.05f || fabsf(v3_dot(w_l, ns)) < 0.05f ||
          v3_dot(w_l, ng) * v3_dot(w_l, ns) <= 0)
        continue;
      bsdf_sample_t bs;
      if (!bsdf_sample(&m, ns, ng, w_l, u[4], u[5], u[6], 0, &bs) || !bs.delta) continue;
      float cos_in = fabsf(v3_dot(w_l, ng)), cos_next = fabsf(v3_dot(bs.wi, ng));
      if (cos_next < 0.05f || fabsf(v3_dot(bs.wi, ns)) < 0.05f) continue;
      double corr = fabs((double)v3_dot(w_l, ns)) * cos_next /
                    (cos_in * fabs((double)v3_dot(bs.wi, ns)));
      int refr = v3_dot(w_l, ng) * v3_dot(bs.wi, ng) < 0;
      double el = v3_dot(w_l, ns) > 0 ? 1.0 : m.ior, ec = v3_dot(bs.wi, ns) > 0 ? 1.0 : m.ior;
      double want = corr * (refr ? (el * el) / (ec * ec) : 1.0);
      /* The LT pass's vertex: back toward the light, next toward the lens. */
      surface_t sf;
      sf.p = v3_splat(0);
      sf.ng = ng;
      sf.ns = ns;
      mis_vertex_t lt = mis_vertex(&m, &sf, w_l, cos_in, &bs);
      bsdf_sample_t back = bs;
      mis_vertex_t pt = mis_vertex(&m, &sf, bs.wi, cos_next, &back);
      float pdf_sa, pf;
      double r_lt = mis_segment_ratio_dir(&lt, bs.wi, &pdf_sa, &pf);
      double r_pt = mis_segment_ratio_dir(&pt, w_l, &pdf_sa, &pf);
      double e = fmax(fabs(r_lt / want - 1), fabs(r_lt * r_pt - 1));
      if (e > worst) worst = e;
      if (e > 1e-4)
        fprintf(stderr, "delta %s: ratio %g, adjoint correction %g (want %g), product %g\n",
                refr ? "refraction" : "reflection", r_lt, corr, want, r_lt * r_pt);
      ASSERT(e <= 1e-4);
      checked[refr]++;
    }
  }
  printf("delta vertices with shading normals: %ld reflections, %ld refractions; density ratio "
         "against the adjoint correction, worst relative error %.2g\n", checked[0], checked[1],
         worst);
  ASSERT(checked[0] > 1000 && checked[1] > 1000);
}

/*
 * scenes/direct-light.json: a lamp panel that fills a tenth of the film,
 * whose path of one segment the compiler leaves to VI (its two
 * triangles), beside a small bright sphere lamp that keeps it. The
 * weights of both are judged (check_scene); here the rays: every light
 * path traced with the blob's flags and with them cleared (the rule
 * before) makes the same draws, and differs only in the one-segment
 * shadow ray of the panel's paths, which it no longer traces. Counted,
 * deterministic.
 */
static void check_direct_rays(const char *path) {
  ibpt_buf_t blob, before;
  ASSERT_EQ_INT(load_blob(path, 48, 48, &blob), 0);
  ASSERT_EQ_INT(load_blob(path, 48, 48, &before), 0);
  scene_t sc = scene_view((const unsigned char *)blob.base);
  scene_t sb = scene_view((const unsigned char *)before.base);
  ibpt_light_t *lb = (ibpt_light_t *)(before.base + sb.h->off_lights);
  int left = 0, kept = 0;
  for (uint32_t i = 0; i < sc.h->num_lights; i++) {
    int f = (scene_lights(&sc)[i].flags & IBPT_LIGHT_FLAG_NO_DIRECT_LE) != 0;
    left += f;
    kept += !f && scene_lights(&sc)[i].type == IBPT_LIGHT_AREA;
    lb[i].flags &= ~IBPT_LIGHT_FLAG_NO_DIRECT_LE;
  }
  ASSERT_EQ_INT(left, 2); /* the panel's triangles */
  ASSERT_EQ_INT(kept, 1); /* the sphere */
  ibpt_pass_params_t pp = {0};
  pp.seed = 5;
  pp.width = pp.height = 48;
  pp.max_depth = 12;
  pp.rr_depth = 3;
  pp.n_pt = pp.n_lt = 1;
  uint32_t n = pp.width * pp.height, paths = 4 * n;
  float *film = calloc((size_t)n * 4, sizeof(float));
  long rays[2] = {0, 0}, saved = 0, panel = 0;
  g_quiet = 1;
  for (uint32_t i = 0; i < paths; i++) {
    uint32_t start[2];
    for (int b = 0; b < 2; b++) {
      const scene_t *s = b ? &sb : &sc;
      rng_t rng = rng_init_pass(pp.seed, IBPT_TECH_LT, i / n, i % n, n);
      ibpt_u32 nr = 0;
      lt_path_t P;
      int live = lt_path_start(s, &pp, NULL, rng, film, &P, &nr);
      start[b] = nr;
      while (live) live = lt_path_bounce(s, &pp, NULL, film, &P, &nr);
      rays[b] += nr;
      if (b == 0 && live == 0 && (scene_lights(&sc)[P.light].flags & IBPT_LIGHT_FLAG_NO_DIRECT_LE)) {
        panel++;
        ASSERT_EQ_INT(start[0], 0);
      }
    }
    saved += (long)start[1] - (long)start[0];
  }
  g_quiet = 0;
  /* The same paths but for the panel's one-segment rays. */
  ASSERT_EQ_INT(rays[1] - rays[0], saved);
  printf("%s: %d lights left to VI, %d kept; rays per LT sample %.4f before, %.4f after "
         "(%ld one-segment rays saved, %ld of %u paths from the panel)\n",
         path, left, kept, (double)rays[1] / paths, (double)rays[0] / paths, saved, panel, paths);
  /* The panel is a third of the power, seen whole: about a third of
   * the light paths lose their ray. */
  ASSERT(saved * 5 > (long)paths && saved <= panel);
  free(film);
  free(blob.base);
  free(before.base);
}

int main(void) {
  setvbuf(stdout, NULL, _IONBF, 0);
  check_delta_jacobian();
  check_env_map();
  check_emitter_shares();
  char path[1024];
  const char *own[] = {"cornell-caustic.json", "furnace.json", "pinhole-furnace.json", "demo.json"};
  for (int i = 0; i < 4; i++) {
    snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), own[i]);
    check_scene(path, 60000, 1, 1, -1);
    /* Light tracing alone (n_pt 0): the LT weights without view
     * strategies. */
    check_scene_map(path, 20000, 0, 1, -1, 21, 51, MAP_NONE);
  }
  /* A light left to VI without its LE of one segment beside one that
   * keeps it: both judged (a wide lens for LI of one segment too), and
   * their rays counted. */
  snprintf(path, sizeof(path), "%s/scenes/direct-light.json", test_source_dir());
  check_scene(path, 60000, 1, 1, -1);
  ASSERT(g_direct_vi > 500 && g_direct_le > 500);
  /* Light tracing alone keeps every light's path of one segment. */
  check_scene_map(path, 20000, 0, 1, -1, 21, 51, MAP_NONE);
  ASSERT(g_direct_le_left > 500);
  check_scene(path, 30000, 1, 2, 0.3f);
  ASSERT(g_direct_vi > 200 && g_direct_le > 200);
  check_direct_rays(path);
  /* Punctual lights and the environment (constant and map), and an area
   * light, a point light, a sun and a map in one scene. */
  const char *lights[] = {"point-light.json", "spot-light.json", "sun.json",
                          "punctual-lights.json", "env-furnace.json", "env-map.json",
                          "mixed-lights.json"};
  for (int i = 0; i < 7; i++) {
    snprintf(path, sizeof(path), "%s/scenes/%s", test_source_dir(), lights[i]);
    check_scene(path, 40000, 1, 1, -1);
    /* Lens hits from far lights are rarer (the disk of a light at
     * infinity covers the whole scene); some must still be judged. */
    check_scene_li(path, 20000, 1, 2, 0.3f, 5);
  }
  /* The glTF PBR material: textured plastic, textured metal, rough
   * glass, a normal map, an alpha cut-out and an emissive PBR quad, under
   * that quad and a spot light. */
  snprintf(path, sizeof(path), "%s/scenes/pbr-mis.json", test_source_dir());
  g_pbr_boundary_ok = 1;
  check_scene(path, 60000, 1, 1, -1);
  ASSERT(g_pbr_paths > 1000 && g_pbr_glass > 100 && g_pbr_metal > 100);
  check_scene(path, 30000, 1, 2, 0.3f);
  ASSERT(g_pbr_paths > 1000 && g_pbr_glass > 100 && g_pbr_metal > 100);
  /* Textured emitters (a mirrored, rotated 8x4 texture on the lamp and a
   * 2x1 one on a wall panel) in the same box. */
  snprintf(path, sizeof(path), "%s/scenes/emissive-mis.json", test_source_dir());
  check_scene(path, 60000, 1, 1, -1);
  ASSERT(g_textured > 2000);
  check_scene(path, 30000, 1, 2, 0.3f);
  ASSERT(g_textured > 1000);
  {
    ibpt_buf_t blob;
    ASSERT_EQ_INT(load_blob(path, 16, 16, &blob), 0);
    scene_t sc = scene_view((const unsigned char *)blob.base);
    ASSERT_EQ_INT(check_emitter_sampling(&sc), 4);
    free(blob.base);
  }
  g_pbr_boundary_ok = 0;
  /* Two-sided emitters (a quad lamp, a textured PBR panel, an inside-out
   * sphere) beside a one-sided lamp: every strategy judged on paths that
   * leave a back face, with the emission density 1 / (2 pi). */
  snprintf(path, sizeof(path), "%s/scenes/two-sided-mis.json", test_source_dir());
  check_two_sided_emitters(path);
  check_scene(path, 60000, 1, 1, -1);
  ASSERT(g_back[MIS_VI] > 500 && g_back[MIS_VE] > 500 && g_back[MIS_LE] > 500);
  check_scene(path, 30000, 1, 2, 0.3f);
  ASSERT(g_back[MIS_LI] > 20 && g_back[MIS_VE] > 500);
  g_pbr_boundary_ok = 0;
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  /* A wide aperture makes lens hits (LI) common. */
  check_scene(path, 60000, 1, 1, 0.3f);
  check_scene(path, 30000, 1, 3, 0.3f);
  check_scene(path, 30000, 1, 0, -1);
  check_scene(path, 30000, 1, 1, 0.0f);
  const char *shared[] = {"cornell-glass.json", "glasses.json"};
  for (int i = 0; i < 2; i++) {
    snprintf(path, sizeof(path), "%s/scenes/%s", test_shared_dir(), shared[i]);
    FILE *f = fopen(path, "r");
    if (!f) {
      printf("%s not found: shared scenes not checked here\n", path);
      continue;
    }
    fclose(f);
    check_scene(path, 60000, 1, 1, -1);
    check_scene(path, 30000, 1, 1, 0.3f);
    /* The per-pixel PT multiplier map: a PT path and an LT splat at pixel
     * p count n_pt * m(p) PT samples; with the renderer's map (specular
     * first hits) and a random one, a wide lens for lens hits, 1:3. */
    check_scene_map(path, 60000, 1, 1, -1, 0, 51, MAP_SPECULAR);
    check_scene_map(path, 30000, 1, 3, 0.3f, 21, 51, MAP_RANDOM);
  }
  snprintf(path, sizeof(path), "%s/scenes/cornell-caustic.json", test_source_dir());
  check_scene_map(path, 60000, 1, 1, 0.3f, 21, 51, MAP_RANDOM);
  check_scene_map(path, 60000, 1, 1, -1, 0, 51, MAP_SPECULAR);
  /* A caustic seen through glass: the map's caustic class (4K). */
  snprintf(path, sizeof(path), "%s/scenes/hidden-caustic.json", test_source_dir());
  check_scene_map(path, 60000, 1, 1, 0.3f, 0, 51, MAP_SPECULAR);
  printf("test_mis: all passed\n");
  return 0;
}
