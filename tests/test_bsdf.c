/*
 * Tests of kernels/bsdf/bsdf.h compiled as host C11, with a fixed seed:
 *
 * - chi-square goodness of fit of bsdf_sample's directions against
 *   bsdf_eval's pdf (after pbrt-v4's Chi2Test), for diffuse and for the GGX
 *   conductor at several roughnesses and incident angles, in the canonical
 *   frame, in a tilted frame and with wo on the back side; the absorbed
 *   fraction against 1 - (integral of the pdf); the pdf's integral itself;
 * - bsdf_sample's pdf and weight against bsdf_eval for every sample;
 * - pdf_rev against the swapped pdf, and reciprocity of f;
 * - the delta lobes (mirror, smooth conductor, dielectric): directions,
 *   Fresnel-proportional choice, Snell's law, total internal reflection,
 *   radiance/importance weights, and bsdf_eval/bsdf_is_delta on them;
 * - white-furnace energy checks, and bsdf_fresnel_dielectric at known
 *   angles;
 * - the concentric disk map (sampling.h, lens, emission and cosine
 *   sampling), whose octant sine and cosine are polynomials: its points
 *   against the map in double precision with libm's sin and cos.
 */
#include <float.h>
#include <stdint.h>
#include <time.h>

#include "bsdf/bsdf.h"
#include "pbr_ref.h"
#include "test_util.h"

/*
 * Sizes. pbrt-v4 uses 1e6 samples on an 80 x 160 grid; a sanitized or
 * unoptimized build uses 2e5 samples on a 40 x 80 grid so that the test
 * stays within about a minute and a half there.
 */
#if defined(__SANITIZE_ADDRESS__) || !defined(__OPTIMIZE__)
#define TEST_QUICK 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(undefined_behavior_sanitizer)
#define TEST_QUICK 1
#endif
#endif
#ifdef TEST_QUICK
#define CHI2_SAMPLES 200000
#define CHI2_THETA_RES 40
#else
#define CHI2_SAMPLES 1000000
#define CHI2_THETA_RES 80
#endif
#define CHI2_PHI_RES (2 * CHI2_THETA_RES)
#define CHI2_BINS (CHI2_THETA_RES * CHI2_PHI_RES)
/* Bins expected to hold fewer samples are pooled (the chi-square
 * approximation needs about 5 per cell). */
#define CHI2_MIN_EXPECTED 5.0
/* Family-wise significance of all chi-square tests together (Sidak). */
#define CHI2_ALPHA 0.01

/* ---- A small reproducible random number generator ---- */

typedef struct {
  uint64_t s;
} rng_t;

/* splitmix64 (Steele, Lea and Flood 2014). */
static uint64_t rng_next(rng_t *r) {
  uint64_t z = (r->s += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}
/* Uniform in [0, 1): the top 24 bits, so every value is an exact float. */
static float rng_float(rng_t *r) { return (float)(rng_next(r) >> 40) * 0x1p-24f; }

/* Uniform direction on the sphere, in double for the test's own use. */
static vec3 rng_direction(rng_t *r) {
  double z = 1.0 - 2.0 * ((double)(rng_next(r) >> 11) * 0x1p-53);
  double phi = 2.0 * M_PI * ((double)(rng_next(r) >> 11) * 0x1p-53);
  double s = sqrt(fmax(0.0, 1.0 - z * z));
  return v3((float)(s * cos(phi)), (float)(s * sin(phi)), (float)z);
}

/* ---- Helpers ---- */

static ibpt_material_t make_material(ibpt_u32 type, float r0, float r1, float r2, float ior,
                                     float roughness) {
  ibpt_material_t m;
  memset(&m, 0, sizeof m);
  m.reflectance[0] = r0;
  m.reflectance[1] = r1;
  m.reflectance[2] = r2;
  m.type = type;
  m.ior = ior;
  m.roughness = roughness;
  return m;
}

static double dot3(vec3 a, vec3 b) {
  return (double)a.x * b.x + (double)a.y * b.y + (double)a.z * b.z;
}

/* |a - b| <= rel * max(|a|, |b|), with a floor for values near zero. */
static int close_rel(double a, double b, double rel) {
  return fabs(a - b) <= rel * fmax(fabs(a), fabs(b)) + 1e-30;
}
#define ASSERT_REL(a, b, rel)                                                         \
  do {                                                                                \
    double ra_ = (double)(a), rb_ = (double)(b);                                      \
    if (!close_rel(ra_, rb_, (rel))) {                                                \
      fprintf(stderr, "%s:%d: %s ~= %s (rel %g) failed: %.9g vs %.9g\n", __FILE__,     \
              __LINE__, #a, #b, (double)(rel), ra_, rb_);                             \
      abort();                                                                        \
    }                                                                                 \
  } while (0)
#define ASSERT_VEC_NEAR(a, b, tol)    \
  do {                                \
    vec3 va_ = (a), vb_ = (b);        \
    ASSERT_NEAR(va_.x, vb_.x, (tol)); \
    ASSERT_NEAR(va_.y, vb_.y, (tol)); \
    ASSERT_NEAR(va_.z, vb_.z, (tol)); \
  } while (0)

/*
 * The test's own orthonormal basis around a unit pole, built by
 * Gram-Schmidt from a fixed helper axis: deliberately a different
 * construction from frame_from_normal(), so that the grids below do not
 * share the code under test.
 */
typedef struct {
  double t[3], b[3], n[3];
} basis_t;

static basis_t basis_around(vec3 pole) {
  basis_t B;
  double n[3] = {pole.x, pole.y, pole.z};
  double ln = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  for (int i = 0; i < 3; i++) n[i] /= ln;
  double a[3] = {0.0, 0.0, 0.0};
  a[fabs(n[0]) < 0.9 ? 0 : 1] = 1.0;
  double d = a[0] * n[0] + a[1] * n[1] + a[2] * n[2];
  double t[3] = {a[0] - d * n[0], a[1] - d * n[1], a[2] - d * n[2]};
  double lt = sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]);
  for (int i = 0; i < 3; i++) t[i] /= lt;
  double b[3] = {n[1] * t[2] - n[2] * t[1], n[2] * t[0] - n[0] * t[2],
                 n[0] * t[1] - n[1] * t[0]};
  memcpy(B.t, t, sizeof t);
  memcpy(B.b, b, sizeof b);
  memcpy(B.n, n, sizeof n);
  return B;
}

/* The unit vector with polar cosine `c` and azimuth `phi` in basis B. */
static vec3 basis_dir(const basis_t *B, double c, double phi) {
  double s = sqrt(fmax(0.0, 1.0 - c * c));
  double x = s * cos(phi), y = s * sin(phi);
  double v[3];
  for (int i = 0; i < 3; i++) v[i] = x * B->t[i] + y * B->b[i] + c * B->n[i];
  double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  return v3((float)(v[0] / l), (float)(v[1] / l), (float)(v[2] / l));
}

/* ---- The regularized upper incomplete gamma function Q(a, x) ---- */

/* Iteration cap: the series and the continued fraction need O(sqrt(a))
 * terms, and a reaches dof / 2 ~ 6400 here. */
#define GAMMA_ITMAX 1000000
#define GAMMA_EPS 1e-15
#define GAMMA_FPMIN 1e-300

/* P(a, x) by its series, for x < a + 1 (Numerical Recipes' gser). */
static double gamma_p_series(double a, double x) {
  double ap = a, del = 1.0 / a, sum = del;
  for (int n = 0; n < GAMMA_ITMAX; n++) {
    ap += 1.0;
    del *= x / ap;
    sum += del;
    if (fabs(del) < fabs(sum) * GAMMA_EPS) break;
  }
  return sum * exp(-x + a * log(x) - lgamma(a));
}

/* Q(a, x) by its continued fraction (modified Lentz), for x >= a + 1
 * (Numerical Recipes' gcf). */
static double gamma_q_cf(double a, double x) {
  double b = x + 1.0 - a, c = 1.0 / GAMMA_FPMIN, d = 1.0 / b, h = d;
  for (int i = 1; i < GAMMA_ITMAX; i++) {
    double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (fabs(d) < GAMMA_FPMIN) d = GAMMA_FPMIN;
    c = b + an / c;
    if (fabs(c) < GAMMA_FPMIN) c = GAMMA_FPMIN;
    d = 1.0 / d;
    double del = d * c;
    h *= del;
    if (fabs(del - 1.0) < GAMMA_EPS) break;
  }
  return exp(-x + a * log(x) - lgamma(a)) * h;
}

/* Q(a, x) = Gamma(a, x) / Gamma(a); the chi-square p-value of statistic
 * chi2 with k degrees of freedom is Q(k / 2, chi2 / 2). */
static double gamma_q(double a, double x) {
  if (x <= 0.0) return 1.0;
  if (x < a + 1.0) return 1.0 - gamma_p_series(a, x);
  return gamma_q_cf(a, x);
}

static double chi2_pvalue(double chi2, int dof) { return gamma_q(0.5 * dof, 0.5 * chi2); }

static void test_gamma_q(void) {
  /* Q(1, x) = exp(-x); Q(1/2, x) = erfc(sqrt(x)); for large dof the
   * statistic's median is about dof (1 - 2 / (9 dof))^3. */
  const double xs[] = {0.01, 0.5, 1.0, 2.0, 5.0, 20.0};
  for (int i = 0; i < 6; i++) {
    ASSERT_REL(gamma_q(1.0, xs[i]), exp(-xs[i]), 1e-10);
    ASSERT_REL(gamma_q(0.5, xs[i]), erfc(sqrt(xs[i])), 1e-10);
  }
  /* Q(3, x) = exp(-x) (1 + x + x^2 / 2). */
  for (int i = 0; i < 6; i++)
    ASSERT_REL(gamma_q(3.0, xs[i]), exp(-xs[i]) * (1.0 + xs[i] + 0.5 * xs[i] * xs[i]), 1e-10);
  const int dofs[] = {100, 1000, 12000};
  for (int i = 0; i < 3; i++) {
    double k = dofs[i], med = k * pow(1.0 - 2.0 / (9.0 * k), 3.0);
    ASSERT_NEAR(chi2_pvalue(med, dofs[i]), 0.5, 2e-3);
    ASSERT(chi2_pvalue(k + 6.0 * sqrt(2.0 * k), dofs[i]) < 1e-5);
    ASSERT(chi2_pvalue(k - 6.0 * sqrt(2.0 * k), dofs[i]) > 1.0 - 1e-5);
  }
  printf("gamma_q: matches closed forms\n");
}

/* ---- Chi-square tests of the non-delta lobes ---- */

typedef struct {
  char name[64];
  ibpt_material_t m;      /* sampled */
  ibpt_material_t m_eval; /* whose pdf gives the expected counts: m, except
                             in the negative control */
  vec3 n;                 /* shading normal == geometric normal */
  vec3 pole; /* pole of the grid: n, or -n when wo is on the back side */
  vec3 wo;
} chi2_case_t;

typedef struct {
  double e, o;
} cell_t;

static int cell_cmp(const void *a, const void *b) {
  double x = ((const cell_t *)a)->e, y = ((const cell_t *)b)->e;
  return x < y ? -1 : (x > y ? 1 : 0);
}

/*
 * Pearson's statistic with pbrt-v4's pooling: cells sorted by expected
 * count, those below CHI2_MIN_EXPECTED pooled into one. Returns the
 * statistic and the degrees of freedom; a sample in a cell of zero
 * expected count (beyond pbrt's 1e-5 allowance for rounding) fails.
 */
static double chi2_statistic(cell_t *cells, int n, double samples, int *dof_out) {
  qsort(cells, (size_t)n, sizeof *cells, cell_cmp);
  double pooled_o = 0.0, pooled_e = 0.0, chi2 = 0.0;
  int dof = 0;
  for (int i = 0; i < n; i++) {
    if (cells[i].e == 0.0) {
      if (cells[i].o > samples * 1e-5) {
        fprintf(stderr, "chi2: %g samples in a bin of zero expected count\n", cells[i].o);
        abort();
      }
    } else if (cells[i].e < CHI2_MIN_EXPECTED ||
               (pooled_e > 0.0 && pooled_e < CHI2_MIN_EXPECTED)) {
      pooled_o += cells[i].o;
      pooled_e += cells[i].e;
    } else {
      double d = cells[i].o - cells[i].e;
      chi2 += d * d / cells[i].e;
      dof++;
    }
  }
  if (pooled_e > 0.0 || pooled_o > 0.0) {
    double d = pooled_o - pooled_e;
    chi2 += d * d / pooled_e;
    dof++;
  }
  /* No parameter is fitted, so only the total is a constraint. */
  *dof_out = dof - 1;
  return chi2;
}

static double g_expected[CHI2_BINS];
static double g_observed[CHI2_BINS];
static cell_t g_cells[CHI2_BINS];
/* cos(i pi / CHI2_THETA_RES): the theta edges of the bins, decreasing;
 * binning and integration use the same values. */
static double g_cos_edge[CHI2_THETA_RES + 1];

static void chi2_init_edges(void) {
  for (int i = 0; i <= CHI2_THETA_RES; i++) g_cos_edge[i] = cos(i * (M_PI / CHI2_THETA_RES));
  g_cos_edge[0] = 1.0;
  g_cos_edge[CHI2_THETA_RES] = -1.0;
}

/* The bin of direction w in the grid around basis B. */
static int chi2_bin(const basis_t *B, vec3 w) {
  double x = w.x * B->t[0] + w.y * B->t[1] + w.z * B->t[2];
  double y = w.x * B->b[0] + w.y * B->b[1] + w.z * B->b[2];
  double z = w.x * B->n[0] + w.y * B->n[1] + w.z * B->n[2];
  z /= sqrt(x * x + y * y + z * z);
  /* The last edge index lo with g_cos_edge[lo] >= z. */
  int lo = 0, hi = CHI2_THETA_RES;
  while (hi - lo > 1) {
    int mid = (lo + hi) / 2;
    if (g_cos_edge[mid] >= z)
      lo = mid;
    else
      hi = mid;
  }
  double p = atan2(y, x);
  if (p < 0.0) p += 2.0 * M_PI;
  int pj = (int)(p * (CHI2_PHI_RES / (2.0 * M_PI)));
  if (pj >= CHI2_PHI_RES) pj = CHI2_PHI_RES - 1;
  return lo * CHI2_PHI_RES + pj;
}

/*
 * Gauss-Legendre nodes and weights on [0, 1] (Numerical Recipes' gauleg:
 * Newton's method on the Legendre polynomial from Chebyshev guesses).
 */
static void gauss_legendre(int n, double *x, double *w) {
  for (int i = 0; i < (n + 1) / 2; i++) {
    double z = cos(M_PI * (i + 0.75) / (n + 0.5)), pp = 1.0, z1;
    do {
      double p1 = 1.0, p2 = 0.0;
      for (int j = 0; j < n; j++) {
        double p3 = p2;
        p2 = p1;
        p1 = ((2.0 * j + 1.0) * z * p2 - j * p3) / (j + 1);
      }
      pp = n * (z * p1 - p2) / (z * z - 1.0);
      z1 = z;
      z = z1 - p1 / pp;
    } while (fabs(z - z1) > 1e-15);
    x[i] = 0.5 * (1.0 - z);
    x[n - 1 - i] = 0.5 * (1.0 + z);
    w[i] = w[n - 1 - i] = 1.0 / ((1.0 - z * z) * pp * pp);
  }
}

/*
 * Adaptive cubature of the pdf over one bin in (cos theta, phi), which is
 * the solid-angle measure. A cell's 4 x 4 Gauss-Legendre estimate is
 * compared with the sum over its four quadrants, and quadrants are split
 * further until the two agree to CHI2_REL_TOL of the cell's mass plus
 * CHI2_ABS_TOL per bin (prorated by area).
 *
 * A fixed midpoint sub-grid is not accurate enough for the absorbed-
 * fraction check: on the 80 x 160 grid the 8 x 8 midpoint rule gives
 * 0.99710 for alpha 0.05 at normal incidence (exact: 1 / (1 + alpha^2) =
 * 0.997506, a gap eight times the binomial noise of the absorbed
 * fraction) and 0.97955 at cos(theta_o) = 0.05 (0.96861 by an 8000 x 8000
 * brute-force grid). That grazing lobe is only about 0.005 rad wide:
 * h = normalize(wo + wi) moves by alpha when wi moves by about
 * 2 alpha cos(theta_o). This cubature matches both to 1e-5.
 */
#define CHI2_GL_POINTS 4
/* The float pdf itself is noisy at about 5e-5 relative near the alpha 0.05
 * peak (1 - h.z^2 cancels there), so a tighter relative tolerance would
 * only chase rounding. */
#define CHI2_REL_TOL 1e-4
#define CHI2_ABS_TOL 1e-9
/* 2^6 splits of a bin's side (6e-4 rad on the full grid) resolve the
 * narrowest lobe, and the cap bounds the work if the tolerance is never
 * met. */
#define CHI2_MAX_DEPTH 6

typedef struct {
  const chi2_case_t *c;
  basis_t B;
  double gx[CHI2_GL_POINTS], gw[CHI2_GL_POINTS];
  long evals;
} integrator_t;

static double cell_rule(integrator_t *I, double c_lo, double c_hi, double p_lo, double p_hi) {
  double sum = 0.0;
  for (int a = 0; a < CHI2_GL_POINTS; a++) {
    double ct = c_lo + I->gx[a] * (c_hi - c_lo);
    for (int b = 0; b < CHI2_GL_POINTS; b++) {
      vec3 wi = basis_dir(&I->B, ct, p_lo + I->gx[b] * (p_hi - p_lo));
      float pdf, pdf_rev;
      (void)bsdf_eval(&I->c->m_eval, I->c->n, I->c->n, I->c->wo, wi, &pdf, &pdf_rev);
      ASSERT(pdf >= 0.0f && ibpt_isfinite(pdf));
      sum += I->gw[a] * I->gw[b] * pdf;
    }
  }
  I->evals += CHI2_GL_POINTS * CHI2_GL_POINTS;
  return sum * (c_hi - c_lo) * (p_hi - p_lo);
}

/* `whole` is the cell's own estimate; `frac` its share of the bin. */
static double cell_adapt(integrator_t *I, double c_lo, double c_hi, double p_lo, double p_hi,
                         double whole, double frac, int depth) {
  double cm = 0.5 * (c_lo + c_hi), pm = 0.5 * (p_lo + p_hi);
  double q[4] = {cell_rule(I, c_lo, cm, p_lo, pm), cell_rule(I, cm, c_hi, p_lo, pm),
                 cell_rule(I, c_lo, cm, pm, p_hi), cell_rule(I, cm, c_hi, pm, p_hi)};
  double fine = q[0] + q[1] + q[2] + q[3];
  if (depth >= CHI2_MAX_DEPTH ||
      fabs(fine - whole) <= CHI2_REL_TOL * fabs(fine) + CHI2_ABS_TOL * frac)
    return fine;
  return cell_adapt(I, c_lo, cm, p_lo, pm, q[0], 0.25 * frac, depth + 1) +
         cell_adapt(I, cm, c_hi, p_lo, pm, q[1], 0.25 * frac, depth + 1) +
         cell_adapt(I, c_lo, cm, pm, p_hi, q[2], 0.25 * frac, depth + 1) +
         cell_adapt(I, cm, c_hi, pm, p_hi, q[3], 0.25 * frac, depth + 1);
}

/* Integral of the pdf of `c` over every bin, into g_expected (as a
 * probability); returns the integral over the whole sphere. */
static double chi2_integrate(const chi2_case_t *c, const basis_t *B, long *evals) {
  const double dphi = 2.0 * M_PI / CHI2_PHI_RES;
  integrator_t I;
  I.c = c;
  I.B = *B;
  I.evals = 0;
  gauss_legendre(CHI2_GL_POINTS, I.gx, I.gw);
  double total = 0.0;
  for (int i = 0; i < CHI2_THETA_RES; i++) {
    /* cos theta decreases with theta: the bin is [c1, c0]. */
    double c0 = g_cos_edge[i], c1 = g_cos_edge[i + 1];
    for (int j = 0; j < CHI2_PHI_RES; j++) {
      double p_lo = j * dphi, p_hi = (j + 1) * dphi;
      double whole = cell_rule(&I, c1, c0, p_lo, p_hi);
      double v = cell_adapt(&I, c1, c0, p_lo, p_hi, whole, 1.0, 0);
      g_expected[i * CHI2_PHI_RES + j] = v;
      total += v;
    }
  }
  *evals = I.evals;
  return total;
}

/* Samples `c`, checks every sample against bsdf_eval and fills
 * g_observed; returns the number of absorbed samples. */
static long chi2_sample(const chi2_case_t *c, const basis_t *B, rng_t *rng) {
  long absorbed = 0;
  memset(g_observed, 0, sizeof g_observed);
  for (long k = 0; k < CHI2_SAMPLES; k++) {
    float u1 = rng_float(rng), u2 = rng_float(rng), u3 = rng_float(rng);
    bsdf_sample_t s;
    if (!bsdf_sample(&c->m, c->n, c->n, c->wo, u1, u2, u3, 1, &s)) {
      absorbed++;
      continue;
    }
    ASSERT_EQ_INT(s.delta, 0);
    ASSERT_NEAR(dot3(s.wi, s.wi), 1.0, 1e-5);
    float pdf, pdf_rev;
    vec3 f = bsdf_eval(&c->m, c->n, c->n, c->wo, s.wi, &pdf, &pdf_rev);
    ASSERT(pdf > 0.0f);
    ASSERT_REL(s.pdf, pdf, 1e-3);
    ASSERT_REL(s.pdf_rev, pdf_rev, 1e-3);
    /* weight = f |cos(wi, ns)| / pdf. The kernel's float dot product has
     * an absolute error of a few 1e-8, which near the horizon is a large
     * relative error; the tolerance says so. */
    double cos_i = fabs(dot3(s.wi, c->n)), cw = cos_i / pdf;
    double wtol = 1e-5 + 4e-7 / cos_i;
    ASSERT_REL(s.weight.x, f.x * cw, wtol);
    ASSERT_REL(s.weight.y, f.y * cw, wtol);
    ASSERT_REL(s.weight.z, f.z * cw, wtol);
    g_observed[chi2_bin(B, s.wi)] += 1.0;
  }
  return absorbed;
}

/* Runs one chi-square test and prints it; returns the p-value, the pdf's
 * integral and the absorbed fraction. */
static double chi2_run(const chi2_case_t *c, rng_t *rng, double *integral_out,
                       double *q_obs_out) {
  basis_t B = basis_around(c->pole);
  long evals;
  double integral = chi2_integrate(c, &B, &evals);
  long absorbed = chi2_sample(c, &B, rng);
  const double N = CHI2_SAMPLES;
  for (int i = 0; i < CHI2_BINS; i++) {
    g_cells[i].e = g_expected[i] * N;
    g_cells[i].o = g_observed[i];
  }
  int dof;
  if (getenv("IBPT_TEST_VERBOSE")) fprintf(stderr, "chi2 case %s\n", c->name);
  double chi2 = chi2_statistic(g_cells, CHI2_BINS, N, &dof);
  ASSERT(dof >= 1);
  double p = chi2_pvalue(chi2, dof);
  double q_obs = absorbed / N;
  printf("  %-28s chi2 %9.1f dof %5d p %.4f  int(pdf) %.5f absorbed %.5f (%.1f evals/bin)\n",
         c->name, chi2, dof, p, integral, q_obs, (double)evals / CHI2_BINS);
  fflush(stdout);
  *integral_out = integral;
  *q_obs_out = q_obs;
  return p;
}

static void run_chi2_case(const chi2_case_t *c, double significance, rng_t *rng,
                          double *min_p) {
  double integral, q_obs;
  double p = chi2_run(c, rng, &integral, &q_obs);
  const double N = CHI2_SAMPLES;
  /* The absorbed fraction is binomial with probability 1 - integral. */
  double q = fmax(0.0, 1.0 - integral);
  double q_sigma = sqrt(fmax(q, 1.0 / N) * (1.0 - q) / N);
  if (p < *min_p) *min_p = p;
  if (p < significance) {
    fprintf(stderr, "chi2: %s rejected: p = %g < %g\n", c->name, p, significance);
    abort();
  }
  /* The pdf integrates to at most 1; a Lambertian lobe to exactly 1. */
  ASSERT(integral <= 1.0 + 1e-2);
  if (c->m.type == IBPT_MAT_DIFFUSE) {
    ASSERT_NEAR(integral, 1.0, 1e-2);
    /* Only a point on the rim of the concentric disk (u1 or u2 exactly 0,
     * probability about 2^-23) can put a cosine sample on the horizon. */
    ASSERT(q_obs <= 1e-5);
  } else {
    /* At normal incidence the visible normals are distributed as D(h) h.z
     * and wi stays above the horizon exactly when theta_h < pi / 4, whose
     * GGX probability is tan^2 / (alpha^2 + tan^2) = 1 / (1 + alpha^2). */
    if (c->m.type == IBPT_MAT_CONDUCTOR && dot3(c->wo, c->pole) > 1.0 - 1e-6) {
      double a = c->m.roughness;
      ASSERT_NEAR(integral, 1.0 / (1.0 + a * a), 3e-5);
    }
    /* 4 sigma of the binomial, plus 3e-5 for the quadrature (it agrees
     * with a brute-force 8000 x 8000 midpoint grid to 1e-5). */
    ASSERT_NEAR(q_obs, q, 4.0 * q_sigma + 3e-5);
  }
}

/* sample_disk_concentric against Shirley and Chiu's map evaluated in
 * double precision on a 1024 x 1024 grid plus the octant edges (b = +-a,
 * where the branches meet): every point within 4e-7 of it (a few float
 * ulp at radius 1) and inside the unit disk to float rounding. */
static void test_disk_concentric(void) {
  double worst = 0.0, worst_r = 0.0;
  const int n = 1024;
  for (int i = 0; i <= n; i++)
    for (int j = 0; j <= n + 1; j++) {
      float u1 = (float)i / (float)n, u2 = j <= n ? (float)j / (float)n : 1.0f - u1;
      if (u1 >= 1.0f) u1 = 0x1.fffffep-1f;
      if (u2 >= 1.0f) u2 = 0x1.fffffep-1f;
      vec3 d = sample_disk_concentric(u1, u2);
      double a = 2.0 * (double)u1 - 1.0, b = 2.0 * (double)u2 - 1.0, x = 0.0, y = 0.0;
      if (a != 0.0 || b != 0.0) {
        double r = a * a > b * b ? a : b;
        double phi = a * a > b * b ? (M_PI / 4.0) * (b / a) : M_PI / 2.0 - (M_PI / 4.0) * (a / b);
        x = r * cos(phi);
        y = r * sin(phi);
      }
      double e = fmax(fabs((double)d.x - x), fabs((double)d.y - y));
      if (e > worst) worst = e;
      double rr = sqrt((double)d.x * d.x + (double)d.y * d.y);
      if (rr > worst_r) worst_r = rr;
      ASSERT(d.z == 0.0f);
    }
  printf("disk_concentric: max error %.3g, max radius 1 + %.3g\n", worst, worst_r - 1.0);
  ASSERT(worst <= 4e-7);
  ASSERT(worst_r <= 1.0 + 4e-7);
}

static void test_chi2(rng_t *rng) {
  static chi2_case_t cases[128];
  int nc = 0;
  const float cos_os[] = {1.0f, 0.7f, 0.3f, 0.05f};
  const float roughs[] = {0.05f, 0.2f, 0.5f, 1.0f};
  /* The canonical frame; a tilted normal with n.z < 0 (the other branch
   * of frame_from_normal); and wo on the back side of the canonical
   * normal (both-sided scattering flips the frame; the same code for
   * every material), there for three materials at two angles only, to
   * keep the run time under 20 s.
   *
   * The grid's pole is the normal on wo's side, in the test's own basis:
   * then the horizon, where the GGX pdf drops to 0 discontinuously, lies
   * on a bin edge. A grid about world z would cut bins along the tilted
   * horizon and need far finer cubature there. */
  const vec3 tilted = v3_normalize(v3(0.35f, -0.5f, -0.79f));
  struct {
    const char *name;
    vec3 n;
    float side;
  } frames[3] = {{"z", {0.0f, 0.0f, 1.0f}, 1.0f},
                 {"tilted", tilted, 1.0f},
                 {"back", {0.0f, 0.0f, 1.0f}, -1.0f}};
  for (int f = 0; f < 3; f++) {
    vec3 pole = v3_scale(frames[f].n, frames[f].side);
    basis_t B = basis_around(pole);
    for (int mi = 0; mi < 5; mi++) {
      for (int k = 0; k < 4; k++) {
        if (frames[f].side < 0.0f && (k == 0 || k == 2 || mi == 2 || mi == 4)) continue;
        chi2_case_t *c = &cases[nc++];
        if (mi == 0) {
          c->m = make_material(IBPT_MAT_DIFFUSE, 0.8f, 0.5f, 0.3f, 1.0f, 0.0f);
          snprintf(c->name, sizeof c->name, "diffuse %s cos %.2f", frames[f].name, cos_os[k]);
        } else {
          c->m = make_material(IBPT_MAT_CONDUCTOR, 0.9f, 0.6f, 0.3f, 1.0f, roughs[mi - 1]);
          snprintf(c->name, sizeof c->name, "ggx %.2f %s cos %.2f", roughs[mi - 1],
                   frames[f].name, cos_os[k]);
        }
        c->m_eval = c->m;
        c->n = frames[f].n;
        c->pole = pole;
        /* An azimuth off the grid's axes. */
        c->wo = basis_dir(&B, cos_os[k], 0.7);
      }
    }
  }
  chi2_init_edges();
  double significance = 1.0 - pow(1.0 - CHI2_ALPHA, 1.0 / nc);
  printf("chi2: %d cases, %d samples, %d x %d bins, per-test significance %.3g\n", nc,
         CHI2_SAMPLES, CHI2_THETA_RES, CHI2_PHI_RES, significance);
  double min_p = 1.0;
  for (int i = 0; i < nc; i++) run_chi2_case(&cases[i], significance, rng, &min_p);
  printf("chi2: all %d cases accepted (smallest p %.4f)\n", nc, min_p);

  /* Negative control: the test has the power to tell alpha 0.20 from
   * 0.22, so that the acceptances above mean something. */
  chi2_case_t ctrl = cases[9]; /* ggx 0.20 z cos 0.70 */
  ASSERT(ctrl.m.roughness == 0.2f && ctrl.n.z == 1.0f);
  ctrl.m_eval.roughness = 0.22f;
  snprintf(ctrl.name, sizeof ctrl.name, "control: 0.20 vs pdf of 0.22");
  double integral, q_obs;
  double p = chi2_run(&ctrl, rng, &integral, &q_obs);
  ASSERT(p < significance);
  printf("chi2: the control is rejected\n");
}

/* A resolved PBR material (what surface_resolve_pbr hands the BSDF). */
static ibpt_material_t make_pbr(float r0, float r1, float r2, float metallic, float alpha,
                                float transmission, float ior) {
  ibpt_material_t m = make_material(IBPT_MAT_PBR, r0, r1, r2, ior, alpha);
  m.metallic = metallic;
  m.transmission = transmission;
  m.pbr = 0;
  return m;
}

/* The PBR lobe mixture: plastic, metal, their blend, rough glass from
 * outside and inside, and all three lobes at once. */
static void test_chi2_pbr(rng_t *rng) {
  static chi2_case_t cases[16];
  int nc = 0;
  struct {
    const char *name;
    float metallic, alpha, transmission, cos_o, side;
  } set[] = {{"pbr plastic a 1", 0.0f, 1.0f, 0.0f, 0.7f, 1.0f},
             {"pbr plastic a 0.1", 0.0f, 0.1f, 0.0f, 0.3f, 1.0f},
             {"pbr metal a 0.3", 1.0f, 0.3f, 0.0f, 0.7f, 1.0f},
             {"pbr m 0.5 a 0.25", 0.5f, 0.25f, 0.0f, 0.5f, 1.0f},
             {"pbr glass a 0.3 out", 0.0f, 0.3f, 1.0f, 0.7f, 1.0f},
             {"pbr glass a 0.5 in", 0.0f, 0.5f, 1.0f, 0.8f, -1.0f},
             {"pbr glass a 0.2 in grazing", 0.0f, 0.2f, 1.0f, 0.3f, -1.0f},
             {"pbr mix m .2 t .5 a .4", 0.2f, 0.4f, 0.5f, 0.6f, 1.0f}};
  for (size_t i = 0; i < sizeof(set) / sizeof(set[0]); i++) {
    chi2_case_t *c = &cases[nc++];
    c->m = make_pbr(0.9f, 0.7f, 0.5f, set[i].metallic, set[i].alpha, set[i].transmission, 1.5f);
    c->m_eval = c->m;
    c->n = v3(0.0f, 0.0f, 1.0f);
    c->pole = v3_scale(c->n, set[i].side);
    basis_t B = basis_around(c->pole);
    c->wo = basis_dir(&B, set[i].cos_o, 0.7);
    snprintf(c->name, sizeof c->name, "%s", set[i].name);
  }
  chi2_init_edges();
  double significance = 1.0 - pow(1.0 - CHI2_ALPHA, 1.0 / nc);
  double min_p = 1.0;
  for (int i = 0; i < nc; i++) run_chi2_case(&cases[i], significance, rng, &min_p);
  printf("chi2 pbr: all %d cases accepted (smallest p %.4f)\n", nc, min_p);
  /* Negative control: a pdf that forgets the glass lobe's reflection. */
  chi2_case_t ctrl = cases[7];
  ctrl.m_eval.transmission = 0.4f;
  snprintf(ctrl.name, sizeof ctrl.name, "control: t 0.5 vs pdf of t 0.4");
  double integral, q_obs;
  ASSERT(chi2_run(&ctrl, rng, &integral, &q_obs) < significance);
  printf("chi2 pbr: the control is rejected\n");
}

/* pdf_rev is the pdf with the roles swapped, and f is the adjoint of
 * itself with the modes swapped (f_radiance(wo, wi) = f_importance(wi,
 * wo)), for every lobe, both sides, bent shading normals. */
static void test_pbr_reciprocity(rng_t *rng) {
  const ibpt_material_t mats[] = {make_pbr(0.8f, 0.5f, 0.3f, 0.0f, 1.0f, 0.0f, 1.5f),
                                  make_pbr(0.8f, 0.5f, 0.3f, 0.6f, 0.2f, 0.0f, 1.5f),
                                  make_pbr(0.8f, 0.5f, 0.3f, 0.0f, 0.3f, 1.0f, 1.5f),
                                  make_pbr(0.8f, 0.5f, 0.3f, 0.1f, 0.5f, 0.6f, 1.33f)};
  int nonzero = 0, transmit = 0, total = 0;
  for (int mi = 0; mi < 4; mi++) {
    for (int k = 0; k < 40000; k++) {
      vec3 ng = rng_direction(rng);
      vec3 ns = ng;
      if (k & 1) ns = v3_normalize(v3_madd(ng, rng_direction(rng), 0.3f));
      vec3 wo = rng_direction(rng), wi = rng_direction(rng);
      float pdf, pdf_rev, pdf_s, pdf_rev_s;
      vec3 f = bsdf_eval_mode(&mats[mi], ns, ng, wo, wi, 1, &pdf, &pdf_rev);
      vec3 fs = bsdf_eval_mode(&mats[mi], ns, ng, wi, wo, 0, &pdf_s, &pdf_rev_s);
      /* Refraction near grazing (|cos| < 0.1 on either side: the other
       * side then lies near the critical angle) computes cos_t and 1 - F
       * where float is ill-conditioned: 2e-2 relative there, 1e-3
       * elsewhere, and an absolute floor far below any value that counts. */
      int refr = v3_dot(wo, ng) * v3_dot(wi, ng) < 0.0f;
      double gr = fmin(fabs(v3_dot(wo, ns)), fabs(v3_dot(wi, ns)));
      double rel = refr && gr < 0.1 ? 2e-2 : 1e-3;
      ASSERT_NEAR(pdf_rev, pdf_s, rel * fmax(pdf_rev, pdf_s) + 1e-6);
      ASSERT_NEAR(pdf, pdf_rev_s, rel * fmax(pdf, pdf_rev_s) + 1e-6);
      ASSERT_NEAR(f.x, fs.x, rel * fmax(f.x, fs.x) + 1e-6);
      ASSERT_NEAR(f.z, fs.z, rel * fmax(f.z, fs.z) + 1e-6);
      ASSERT(pdf >= 0.0f && pdf_rev >= 0.0f && ibpt_isfinite(pdf));
      ASSERT_EQ_INT(pdf > 0.0f, !v3_is_black(f));
      nonzero += pdf > 0.0f;
      transmit += pdf > 0.0f && v3_dot(wo, ng) * v3_dot(wi, ng) < 0.0f;
      total++;
    }
  }
  /* Half the pairs can reflect; refraction needs a generalized half
   * vector on the right side, about a tenth of the glass pairs. */
  ASSERT(nonzero > total / 4 && transmit > total / 40);
  printf("pbr pdf_rev and adjoint: %d pairs, %d nonzero (%d refracting), all agree\n", total,
         nonzero, transmit);
}

/* White plastic (metallic 0, roughness 1): the sampled albedo equals the
 * independent quadrature of pbr_ref.h; the glass and metal lobes lose no
 * more than they should (<= 1 in importance mode). */
static void test_pbr_energy(rng_t *rng) {
  const int N = 400000;
  const vec3 n = v3(0.0f, 0.0f, 1.0f);
  basis_t B = basis_around(n);
  const float cos_os[] = {1.0f, 0.6f, 0.2f};
  for (int k = 0; k < 3; k++) {
    ibpt_material_t m = make_pbr(1.0f, 1.0f, 1.0f, 0.0f, 1.0f, 0.0f, 1.5f);
    vec3 wo = basis_dir(&B, cos_os[k], 0.3);
    double sum = 0.0, sum2 = 0.0;
    for (int i = 0; i < N; i++) {
      bsdf_sample_t s;
      double w = 0.0;
      if (bsdf_sample(&m, n, n, wo, rng_float(rng), rng_float(rng), rng_float(rng), 1, &s))
        w = s.weight.x;
      sum += w;
      sum2 += w * w;
    }
    double mean = sum / N, se = sqrt(fmax(0.0, sum2 / N - mean * mean) / (N - 1));
    double ref = pbr_ref_albedo(cos_os[k], 1.0, 1.5, 16);
    printf("  pbr plastic furnace cos %.2f: albedo %.5f +- %.5f, quadrature %.5f\n", cos_os[k],
           mean, se, ref);
    ASSERT_NEAR(mean, ref, 4.0 * se + 1e-4);
  }
  const ibpt_material_t others[] = {make_pbr(1.0f, 1.0f, 1.0f, 1.0f, 0.3f, 0.0f, 1.5f),
                                    make_pbr(1.0f, 1.0f, 1.0f, 0.0f, 0.3f, 1.0f, 1.5f),
                                    make_pbr(1.0f, 1.0f, 1.0f, 0.0f, 0.0f, 1.0f, 1.5f)};
  for (int mi = 0; mi < 3; mi++) {
    for (int side = 0; side < 2; side++) {
      vec3 wo = basis_dir(&B, side ? -0.5f : 0.5f, 0.3);
      double sum = 0.0;
      for (int i = 0; i < N / 4; i++) {
        bsdf_sample_t s;
        if (bsdf_sample(&others[mi], n, n, wo, rng_float(rng), rng_float(rng), rng_float(rng), 0,
                        &s))
          sum += s.weight.x;
      }
      double mean = sum / (N / 4);
      printf("  pbr furnace %d side %d (importance): albedo %.5f\n", mi, side, mean);
      ASSERT(mean <= 1.0 + 1e-2);
      /* Importance weights carry power: smooth glass loses nothing,
       * rough surfaces lose to single-scattering masking (most from
       * inside, beyond the critical angle). */
      ASSERT(mean > (mi == 2 ? 0.99 : 0.6));
    }
  }
  ASSERT_EQ_INT(bsdf_is_delta(&others[2]), 1);
  ASSERT_EQ_INT(bsdf_is_delta(&others[1]), 0);
  printf("pbr energy: plastic albedo matches the quadrature\n");
}

/* ---- pdf_rev and reciprocity ---- */

static void test_pdf_rev_reciprocity(rng_t *rng) {
  const float roughs[] = {0.05f, 0.2f, 0.5f, 1.0f};
  int nonzero = 0, total = 0;
  for (int mi = 0; mi < 5; mi++) {
    ibpt_material_t m =
        mi == 0 ? make_material(IBPT_MAT_DIFFUSE, 0.8f, 0.5f, 0.3f, 1.0f, 0.0f)
                : make_material(IBPT_MAT_CONDUCTOR, 0.9f, 0.6f, 0.3f, 1.0f, roughs[mi - 1]);
    for (int k = 0; k < 40000; k++) {
      vec3 ng = rng_direction(rng);
      /* Half the pairs with a shading normal bent away from ng. */
      vec3 ns = ng;
      if (k & 1) ns = v3_normalize(v3_madd(ng, rng_direction(rng), 0.4f));
      vec3 wo = rng_direction(rng), wi = rng_direction(rng);
      /* Bias toward the specular direction so the sharp lobes are hit. */
      if (k % 4 >= 2) {
        vec3 r = v3_sub(v3_scale(ns, 2.0f * v3_dot(wo, ns)), wo);
        wi = v3_normalize(v3_madd(r, wi, 0.15f));
      }
      float pdf, pdf_rev, pdf_s, pdf_rev_s;
      vec3 f = bsdf_eval(&m, ns, ng, wo, wi, &pdf, &pdf_rev);
      vec3 fs = bsdf_eval(&m, ns, ng, wi, wo, &pdf_s, &pdf_rev_s);
      ASSERT_REL(pdf_rev, pdf_s, 1e-4);
      ASSERT_REL(pdf, pdf_rev_s, 1e-4);
      ASSERT_REL(f.x, fs.x, 1e-4);
      ASSERT_REL(f.y, fs.y, 1e-4);
      ASSERT_REL(f.z, fs.z, 1e-4);
      ASSERT(pdf >= 0.0f && pdf_rev >= 0.0f);
      /* f and pdf vanish together. */
      ASSERT_EQ_INT(pdf > 0.0f, !v3_is_black(f));
      nonzero += pdf > 0.0f;
      total++;
    }
  }
  /* Enough of the pairs land where the lobes are nonzero. */
  ASSERT(nonzero > total / 5);
  printf("pdf_rev and reciprocity: %d pairs, %d nonzero, all agree\n", total, nonzero);
}

/* ---- Delta lobes ---- */

/* Reference Fresnel reflectance in double (Hecht). */
static double fresnel_ref(double cos_i, double eta_i, double eta_t) {
  double sin_t = eta_i / eta_t * sqrt(fmax(0.0, 1.0 - cos_i * cos_i));
  if (sin_t >= 1.0) return 1.0;
  double cos_t = sqrt(1.0 - sin_t * sin_t);
  double rs = (eta_i * cos_i - eta_t * cos_t) / (eta_i * cos_i + eta_t * cos_t);
  double rp = (eta_t * cos_i - eta_i * cos_t) / (eta_t * cos_i + eta_i * cos_t);
  return 0.5 * (rs * rs + rp * rp);
}

static double sin_between(vec3 w, vec3 n) {
  vec3 c = v3_cross(w, n);
  return sqrt(dot3(c, c));
}

static void check_eval_zero(const ibpt_material_t *m, vec3 n, vec3 wo, vec3 wi) {
  float pdf = -1.0f, pdf_rev = -1.0f;
  vec3 f = bsdf_eval(m, n, n, wo, wi, &pdf, &pdf_rev);
  ASSERT(v3_is_black(f));
  ASSERT(pdf == 0.0f && pdf_rev == 0.0f);
}

static void test_is_delta(void) {
  ibpt_material_t d = make_material(IBPT_MAT_DIFFUSE, 0.5f, 0.5f, 0.5f, 1.0f, 0.0f);
  ibpt_material_t mi = make_material(IBPT_MAT_MIRROR, 0.5f, 0.5f, 0.5f, 1.0f, 0.0f);
  ibpt_material_t di = make_material(IBPT_MAT_DIELECTRIC, 1.0f, 1.0f, 1.0f, 1.5f, 0.0f);
  ASSERT_EQ_INT(bsdf_is_delta(&d), 0);
  ASSERT_EQ_INT(bsdf_is_delta(&mi), 1);
  ASSERT_EQ_INT(bsdf_is_delta(&di), 1);
  const float r_delta[] = {0.0f, 1e-5f, 0.5f * BSDF_MIN_ROUGHNESS,
                           nextafterf(BSDF_MIN_ROUGHNESS, 0.0f)};
  const float r_rough[] = {BSDF_MIN_ROUGHNESS, 0.01f, 0.5f, 1.0f};
  for (int i = 0; i < 4; i++) {
    ibpt_material_t c = make_material(IBPT_MAT_CONDUCTOR, 0.5f, 0.5f, 0.5f, 1.0f, r_delta[i]);
    ASSERT_EQ_INT(bsdf_is_delta(&c), 1);
    c.roughness = r_rough[i];
    ASSERT_EQ_INT(bsdf_is_delta(&c), 0);
  }
  printf("bsdf_is_delta: correct for every type\n");
}

/* Mirror and smooth conductor: exact reflection about the normal on the
 * side of wo, weight = reflectance (mirror) or Schlick (conductor). */
static void test_mirror(rng_t *rng) {
  ibpt_material_t mats[3] = {
      make_material(IBPT_MAT_MIRROR, 0.9f, 0.5f, 0.2f, 1.0f, 0.0f),
      make_material(IBPT_MAT_CONDUCTOR, 0.9f, 0.5f, 0.2f, 1.0f, 0.0f),
      make_material(IBPT_MAT_CONDUCTOR, 0.9f, 0.5f, 0.2f, 1.0f, 5e-4f)};
  for (int mi = 0; mi < 3; mi++) {
    for (int k = 0; k < 20000; k++) {
      vec3 n = rng_direction(rng), wo = rng_direction(rng);
      double c = dot3(wo, n);
      if (fabs(c) < 1e-3) continue;
      bsdf_sample_t s;
      int ok = bsdf_sample(&mats[mi], n, n, wo, rng_float(rng), rng_float(rng),
                           rng_float(rng), k & 1, &s);
      ASSERT_EQ_INT(ok, 1);
      ASSERT_EQ_INT(s.delta, 1);
      ASSERT(s.pdf == 0.0f && s.pdf_rev == 0.0f);
      /* wi = 2 (wo.n) n - wo, independent of the side. */
      vec3 r = v3(2.0f * (float)c * n.x - wo.x, 2.0f * (float)c * n.y - wo.y,
                  2.0f * (float)c * n.z - wo.z);
      ASSERT_VEC_NEAR(s.wi, r, 2e-6);
      vec3 rf = v3_gload(mats[mi].reflectance);
      if (mats[mi].type == IBPT_MAT_MIRROR) {
        ASSERT_VEC_NEAR(s.weight, rf, 0.0);
      } else {
        double m5 = pow(1.0 - fabs(c), 5.0);
        ASSERT_NEAR(s.weight.x, rf.x + (1.0 - rf.x) * m5, 1e-5);
        ASSERT_NEAR(s.weight.y, rf.y + (1.0 - rf.y) * m5, 1e-5);
        ASSERT_NEAR(s.weight.z, rf.z + (1.0 - rf.z) * m5, 1e-5);
      }
      check_eval_zero(&mats[mi], n, wo, s.wi);
      check_eval_zero(&mats[mi], n, wo, rng_direction(rng));
    }
  }
  printf("mirror and smooth conductor: exact reflection and weights\n");
}

/*
 * Smooth dielectric (ior 1.5) from outside and inside: reflection is chosen
 * with probability F (binomial within 4 sigma); refraction obeys Snell's
 * law in the plane of incidence with weight (eta_i / eta_t)^2 for radiance
 * and 1 for importance; beyond the critical angle it always reflects.
 */
static void test_dielectric(rng_t *rng) {
  const float ior = 1.5f;
  ibpt_material_t m = make_material(IBPT_MAT_DIELECTRIC, 1.0f, 1.0f, 1.0f, ior, 0.0f);
  const float cos_os[] = {1.0f, 0.9f, 0.7f, 0.3f, 0.05f};
  const vec3 normals[2] = {{0.0f, 0.0f, 1.0f}, v3_normalize(v3(-0.6f, 0.2f, 0.77f))};
  const int N = 100000;
  double cos_crit = sqrt(1.0 - 1.0 / (1.5 * 1.5));
  for (int ni = 0; ni < 2; ni++) {
    vec3 n = normals[ni];
    basis_t B = basis_around(n);
    for (int inside = 0; inside < 2; inside++) {
      double eta_i = inside ? ior : 1.0, eta_t = inside ? 1.0 : ior;
      for (int k = 0; k < 5; k++) {
        /* wo on the side of the incident medium: outside is along n. */
        vec3 wo = basis_dir(&B, inside ? -cos_os[k] : cos_os[k], 1.1);
        vec3 nf = inside ? v3_neg(n) : n; /* normal on the side of wo */
        double ci = dot3(wo, nf);
        double F = fresnel_ref(ci, eta_i, eta_t);
        int tir = inside && ci < cos_crit;
        ASSERT_EQ_INT(F == 1.0, tir);
        long refl = 0;
        for (int s_i = 0; s_i < N; s_i++) {
          int radiance = s_i & 1;
          bsdf_sample_t s;
          /* The last sample checks the largest u3 below 1. */
          float u3 = s_i == N - 1 ? nextafterf(1.0f, 0.0f) : rng_float(rng);
          ASSERT_EQ_INT(bsdf_sample(&m, n, n, wo, rng_float(rng), rng_float(rng), u3,
                                    radiance, &s),
                        1);
          ASSERT_EQ_INT(s.delta, 1);
          ASSERT(s.pdf == 0.0f && s.pdf_rev == 0.0f);
          ASSERT_NEAR(dot3(s.wi, s.wi), 1.0, 1e-5);
          double co = dot3(s.wi, nf);
          if (co > 0.0) {
            refl++;
            vec3 r = v3_sub(v3_scale(nf, 2.0f * (float)ci), wo);
            ASSERT_VEC_NEAR(s.wi, r, 2e-6);
            ASSERT_VEC_NEAR(s.weight, v3_splat(1.0f), 0.0);
          } else {
            ASSERT(!tir);
            /* Snell: eta_i sin_i = eta_t sin_t, in the plane of
             * incidence. */
            double si = sin_between(wo, nf), st = sin_between(s.wi, nf);
            ASSERT_NEAR(eta_i * si, eta_t * st, 2e-6);
            ASSERT_NEAR(dot3(v3_cross(wo, nf), s.wi), 0.0, 2e-6);
            /* The tangential parts point opposite ways. */
            if (si > 1e-3) {
              vec3 tw = v3_sub(wo, v3_scale(nf, (float)ci));
              vec3 tt = v3_sub(s.wi, v3_scale(nf, (float)co));
              ASSERT(dot3(tw, tt) < 0.0);
            }
            double w = radiance ? (eta_i / eta_t) * (eta_i / eta_t) : 1.0;
            ASSERT_NEAR(s.weight.x, w, 1e-6 * w);
            ASSERT_NEAR(s.weight.y, w, 1e-6 * w);
            ASSERT_NEAR(s.weight.z, w, 1e-6 * w);
          }
          if (s_i < 100) {
            check_eval_zero(&m, n, wo, s.wi);
            check_eval_zero(&m, n, wo, rng_direction(rng));
          }
        }
        double sigma = sqrt(N * F * (1.0 - F));
        printf("  dielectric %s %-6s cos %.2f: F %.5f, reflected %.5f (%ld of %d)%s\n",
               ni ? "tilted" : "z", inside ? "inside" : "out", cos_os[k], F, (double)refl / N,
               refl, N, tir ? " TIR" : "");
        if (tir)
          ASSERT_EQ_INT(refl, N);
        else
          ASSERT_NEAR((double)refl, N * F, 4.0 * sigma + 1.0);
      }
    }
  }
  printf("dielectric: Fresnel choice, Snell's law, TIR and weights hold\n");
}

/* ---- Energy (white furnace) ---- */

static void test_energy(rng_t *rng) {
  const float cos_os[] = {1.0f, 0.7f, 0.3f, 0.05f};
  const float roughs[] = {0.05f, 0.2f, 0.5f, 1.0f};
  const int N = 200000;
  const vec3 n = v3(0.0f, 0.0f, 1.0f);
  basis_t B = basis_around(n);
  for (int mi = 0; mi < 5; mi++) {
    ibpt_material_t m =
        mi == 0 ? make_material(IBPT_MAT_DIFFUSE, 1.0f, 1.0f, 1.0f, 1.0f, 0.0f)
                : make_material(IBPT_MAT_CONDUCTOR, 1.0f, 1.0f, 1.0f, 1.0f, roughs[mi - 1]);
    for (int k = 0; k < 4; k++) {
      vec3 wo = basis_dir(&B, cos_os[k], 0.3);
      double sum = 0.0, sum2 = 0.0;
      for (int i = 0; i < N; i++) {
        bsdf_sample_t s;
        double w = 0.0;
        if (bsdf_sample(&m, n, n, wo, rng_float(rng), rng_float(rng), rng_float(rng), 1, &s)) {
          w = s.weight.x;
          ASSERT(s.weight.x == s.weight.y && s.weight.y == s.weight.z);
        }
        sum += w;
        sum2 += w * w;
      }
      double mean = sum / N, var = fmax(0.0, sum2 / N - mean * mean);
      double se = sqrt(var / (N - 1));
      printf("  furnace %s %.2f cos %.2f: albedo %.5f +- %.5f\n", mi ? "ggx" : "diffuse",
             mi ? roughs[mi - 1] : 0.0f, cos_os[k], mean, se);
      if (mi == 0)
        ASSERT_NEAR(mean, 1.0, 4.0 * se + 1e-6);
      else
        ASSERT(mean <= 1.0 + 4.0 * se + 1e-6);
    }
  }
  printf("energy: diffuse albedo 1, conductor albedo <= 1\n");
}

/* ---- Fresnel at known angles ---- */

static void test_fresnel(void) {
  float ct;
  /* Normal incidence: ((n - 1) / (n + 1))^2 = 0.04 from either side. */
  ASSERT_NEAR(bsdf_fresnel_dielectric(1.0f, 1.0f, 1.5f, &ct), 0.04, 1e-6);
  ASSERT_NEAR(ct, 1.0, 1e-6);
  ASSERT_NEAR(bsdf_fresnel_dielectric(1.0f, 1.5f, 1.0f, &ct), 0.04, 1e-6);
  /* Brewster's angle tan(theta_B) = eta_t / eta_i: rp = 0, so F = rs^2 / 2
   * with rs = -sin(theta_i - theta_t), and theta_i + theta_t = pi / 2. */
  for (int inside = 0; inside < 2; inside++) {
    double eta_i = inside ? 1.5 : 1.0, eta_t = inside ? 1.0 : 1.5;
    double tb = atan(eta_t / eta_i), tt = M_PI / 2.0 - tb;
    double rs = -sin(tb - tt);
    float F = bsdf_fresnel_dielectric((float)cos(tb), (float)eta_i, (float)eta_t, &ct);
    ASSERT_NEAR(F, 0.5 * rs * rs, 1e-6);
    ASSERT_NEAR(ct, cos(tt), 1e-6);
  }
  /* Grazing incidence reflects everything; beyond the critical angle
   * (sin = 1 / 1.5) from inside too, with cos_t = 0. */
  ASSERT_NEAR(bsdf_fresnel_dielectric(0.0f, 1.0f, 1.5f, &ct), 1.0, 1e-6);
  ASSERT_NEAR(bsdf_fresnel_dielectric(0.7f, 1.5f, 1.0f, &ct), 1.0, 0.0);
  ASSERT_NEAR(ct, 0.0, 0.0);
  /* Against the double-precision reference, with Snell's cos_t. */
  for (int i = 0; i <= 100; i++) {
    double ci = i / 100.0;
    for (int inside = 0; inside < 2; inside++) {
      double eta_i = inside ? 1.5 : 1.0, eta_t = inside ? 1.0 : 1.5;
      float F = bsdf_fresnel_dielectric((float)ci, (float)eta_i, (float)eta_t, &ct);
      ASSERT_NEAR(F, fresnel_ref(ci, eta_i, eta_t), 2e-6);
      double st = eta_i / eta_t * sqrt(1.0 - ci * ci);
      ASSERT_NEAR(ct, st < 1.0 ? sqrt(1.0 - st * st) : 0.0, 2e-6);
    }
  }
  printf("fresnel: 0.04 at normal incidence, rs^2/2 at Brewster's angle, TIR\n");
}

static double seconds(clock_t a, clock_t b) { return (double)(b - a) / CLOCKS_PER_SEC; }

int main(void) {
  rng_t rng = {0x1b873593a5a5a5a5ull};
  clock_t t0 = clock();
  test_gamma_q();
  test_disk_concentric();
  test_fresnel();
  test_is_delta();
  test_mirror(&rng);
  test_dielectric(&rng);
  test_pdf_rev_reciprocity(&rng);
  test_energy(&rng);
  clock_t t1 = clock();
  test_chi2(&rng);
  test_pbr_reciprocity(&rng);
  test_pbr_energy(&rng);
  test_chi2_pbr(&rng);
  clock_t t2 = clock();
  printf("time: %.1f s other tests, %.1f s chi-square\n", seconds(t0, t1), seconds(t1, t2));
  printf("test_bsdf: all passed\n");
  return 0;
}
