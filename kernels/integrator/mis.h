/*
 * Densities shared by the PT and LT passes for the one-float MIS over four
 * strategies (VI, VE, LE, LI); see ../shared/ibpt-notes.md and the README.
 *
 * Notation: a path x0 x1 ... xk runs from the lens (x0) to a light (xk).
 * p->(xi, xj) and p<-(xi, xj) are densities at xi of sampling the direction
 * toward xj, per unit projected solid angle (solid-angle pdf divided by
 * |cos| at xi against the geometric normal), as the camera-side and the
 * light-side walk would sample it. G is the geometric term with geometric
 * normals. Delta vertices have p-> = p<- = 1: their densities cancel in
 * every ratio, and only the strategies that cannot make them are zeroed.
 *
 * Lights other than area lights enter through two densities (light.h):
 * the endpoint's (pLight) and the emission's toward the next vertex (p_e,
 * per unit area of the bounding sphere's disk for lights at infinity,
 * where G(x, light) is the cosine at x alone); delta lights have no VI
 * and no paths of one segment.
 *
 * The PT pass carries S = (pLE/pVE)^2 (1 + (pLI/pLE)^2) in the form
 * S_m = S_{m-1} (p<-(xm, xm-1) / p->(xm, xm+1))^2, the LT pass the mirror
 * float T. Russian roulette stays out of every density, so both passes
 * agree on every path's weights.
 */
#ifndef IBPT_INTEGRATOR_MIS_H
#define IBPT_INTEGRATOR_MIS_H

#include "../bsdf/bsdf.h"
#include "../camera/camera.h"
#include "surface.h"

/* Caps the running float below float overflow, so that inf * 0 never
 * turns a weight into NaN on very long glossy paths; a path whose ratio
 * reaches this has a weight below 1e-35 under the other pass anyway. */
#define MIS_FLOAT_MAX 1.0e35f

/* Benchmarks only (-DIBPT_MIS_PT_STRATA=G through $IBPT_KERNEL_DEFINES):
 * the power heuristic counts each PT sample G times in both passes (1,
 * the default: its real count). A PT sample is one path per pixel, an LT
 * pass W*H paths anywhere, so at a pixel where pLE ~ pVE the LE splats
 * are a Poisson count of mean ~pLE/pVE whose relative variance
 * (pVE/pLE) the densities do not see, while VE's may be near 0 (smooth
 * direct light); G > 1 moves such paths to VE and leaves the
 * LT-carried caustics (pLE >> pVE) to LE. Any G keeps the weights
 * summing to one (bench/results/convergence-blocks-vm.md). */
#ifndef IBPT_MIS_PT_STRATA
#define IBPT_MIS_PT_STRATA 1
#endif

IBPT_DEVICE float mis_sq(float x) { return x * x; }

IBPT_DEVICE float mis_cap(float x) { return x < MIS_FLOAT_MAX ? x : MIS_FLOAT_MAX; }

/* Camera density p->(x0, x1) per unit projected solid angle for a
 * direction leaving the lens, film-wide: 1 / (A cos^4), A the film area at
 * unit distance. */
IBPT_DEVICE float mis_camera_pdf_proj(const camera_t *c, vec3 dir) {
  float ct = v3_dot(dir, c->forward);
  if (ct <= 0.0f) return 0.0f;
  float area = 4.0f * c->tan_w * c->tan_h;
  return 1.0f / (area * ct * ct * ct * ct);
}

/* Lens density per unit area, 1 / (pi r^2); 0 for a pinhole (whose lens
 * cannot be hit, so it has no LI strategy). */
IBPT_DEVICE float mis_lens_pdf(const camera_t *c) {
  return c->radius > 0.0f ? 1.0f / (IBPT_PI * c->radius * c->radius) : 0.0f;
}

/* A solid-angle pdf as a projected-solid-angle one, against |cos|. */
IBPT_DEVICE float mis_proj(float pdf_sa, float abs_cos) {
  return abs_cos > 0.0f ? pdf_sa / abs_cos : 0.0f;
}

/*
 * Whether the path of one segment from light `light` that light tracing
 * makes, the light point connected to a lens point (LE of k = 1), is a
 * strategy: not where the compiler left the light to the PT pass's
 * implicit hits (IBPT_LIGHT_FLAG_NO_DIRECT_LE, scene/direct_le.c), unless
 * the job has no PT pass (n_pt 0: light tracing alone must see the
 * light). Both passes ask it of the same path (PT's VI of k = 1, LT's LE
 * and LI of k = 1), so the weights of its strategies still sum to one.
 */
IBPT_DEVICE int mis_direct_le(const scene_t *sc, ibpt_u32 light, float n_pt) {
#ifdef IBPT_DIRECT_LE_ALWAYS
  /* Benchmarks only (through $IBPT_KERNEL_DEFINES): the rule before,
   * every light keeps it. */
  (void)sc;
  (void)light;
  (void)n_pt;
  return 1;
#else
  return !(n_pt > 0.0f) || !(scene_lights(sc)[light].flags & IBPT_LIGHT_FLAG_NO_DIRECT_LE);
#endif
}

/* The power-heuristic weight 1 / (1 + sum of squared density ratios). */
IBPT_DEVICE float mis_weight(float sum_sq_ratios) { return 1.0f / (1.0f + sum_sq_ratios); }




/*
 * A scattering vertex whose sampled direction is waiting for the next
 * vertex. Rays start lifted off surfaces, so the segment between the two
 * vertices differs a little from the sampled direction; the densities are
 * re-evaluated for the segment itself, so that both passes and the
 * brute-force reference agree on every path to float precision.
 */
typedef struct {
  ibpt_material_t mat; /* resolved at the vertex */
  vec3 p, ng, ns;
  vec3 w_back;    /* unit direction toward the vertex before this one */
  float cos_back; /* |ng . w_back| */
  float pdf, pdf_rev; /* as sampled, solid angle; fallbacks */
  int delta;
} mis_vertex_t;

/* The pending vertex of a surface point after its BSDF sample. */
IBPT_DEVICE mis_vertex_t mis_vertex(const ibpt_material_t *mat, const surface_t *s,
                                    vec3 w_back, float cos_back, const bsdf_sample_t *bs) {
  mis_vertex_t v;
  v.mat = *mat;
  v.p = s->p;
  v.ng = s->ng;
  v.ns = s->ns;
  v.w_back = w_back;
  v.cos_back = cos_back;
  v.pdf = bs->pdf;
  v.pdf_rev = bs->pdf_rev;
  v.delta = bs->delta;
  return v;
}

/*
 * p(v -> back) / p(v -> next) at a delta vertex `v` for the segment in
 * unit direction `w` (next), both per unit projected solid angle against
 * the geometric normal. The two deltas are in different variables: the
 * specular map takes w_back to w, and a delta in w_back is the delta in w
 * times J = dw / dw_back, 1 for a reflection and (eta_back / eta_next)^2
 * |w_back . ns| / |w . ns| for a refraction about the shading normal ns
 * (etendue); so the ratio is J |w . ng| / |w_back . ng|. With ns = ng it
 * is 1 for a mirror and eta^2 (1/eta^2 on the way out, so 1 through a
 * closed glass); with shading normals it is the inverse of the LT pass's
 * adjoint correction at that vertex (Veach 5.3), which is large where the
 * light path's density of these paths is small: counted as 1, the weights
 * gave light paths through a smooth-shaded glass mesh the weight of their
 * own fireflies (issue 11, bench/results/convergence-blocks-vm.md).
 * The same function of the two directions in both passes (the LT pass's
 * ratio is the PT pass's inverse). -DIBPT_MIS_DELTA_UNIT (benchmarks
 * only: the rule before) counts it as 1.
 */
IBPT_DEVICE float mis_delta_ratio(const mis_vertex_t *v, vec3 w) {
#ifdef IBPT_MIS_DELTA_UNIT
  (void)v;
  (void)w;
  return 1.0f;
#else
  float cb = v->cos_back, cn = ibpt_fabs(v3_dot(v->ng, w));
  if (!(cb > 0.0f) || !(cn > 0.0f)) return 1.0f;
  float r = cn / cb;
  if (v3_dot(v->w_back, v->ng) * v3_dot(w, v->ng) < 0.0f) {
    /* A refraction: glass outside on the shading normal's side (bsdf.h). */
    float sb = v3_dot(v->w_back, v->ns), sn = v3_dot(w, v->ns);
    float eb = sb > 0.0f ? 1.0f : v->mat.ior, en = sn > 0.0f ? 1.0f : v->mat.ior;
    if (!(ibpt_fabs(sn) > 0.0f)) return 1.0f;
    r *= (eb * eb) / (en * en) * (ibpt_fabs(sb) / ibpt_fabs(sn));
  }
  return r;
#endif
}

/*
 * For the segment from `v` in unit direction `w`: returns the ratio
 * p(v -> back) / p(v -> next) of projected densities (mis_delta_ratio
 * at a delta vertex), the solid-angle pdf of sampling the segment in `*pdf_sa`, and
 * its projected density (1 at a delta vertex) in `*pf_proj`.
 */
IBPT_DEVICE float mis_segment_ratio_dir(const mis_vertex_t *v, vec3 w, float *pdf_sa,
                                        float *pf_proj) {
  if (v->delta) {
    *pdf_sa = 0.0f;
    *pf_proj = 1.0f;
    return mis_delta_ratio(v, w);
  }
  float pdf, pdf_rev;
  bsdf_eval(&v->mat, v->ns, v->ng, v->w_back, w, &pdf, &pdf_rev);
  if (!(pdf > 0.0f) || !(pdf_rev > 0.0f)) {
    pdf = v->pdf;
    pdf_rev = v->pdf_rev;
  }
  float cos_next = ibpt_fabs(v3_dot(v->ng, w));
  *pdf_sa = pdf;
  *pf_proj = mis_proj(pdf, cos_next);
  return mis_proj(pdf_rev, v->cos_back) / *pf_proj;
}

/* mis_segment_ratio_dir() for the segment from `v` to the point next_p. */
IBPT_DEVICE float mis_segment_ratio(const mis_vertex_t *v, vec3 next_p, float *pdf_sa,
                                    float *pf_proj) {
  return mis_segment_ratio_dir(v, v3_normalize(v3_sub(next_p, v->p)), pdf_sa, pf_proj);
}

/*
 * The running float after the first scattering vertex: the part of the
 * other pass's connection strategy (zero when that vertex is a delta) plus
 * the part of its implicit strategy, whose endpoint density is
 * `end_scale` (0: that strategy does not exist).
 */
IBPT_DEVICE float mis_first_float(int delta, float inv_pg, float pf_proj, float ratio,
                                  float end_scale) {
  float connect = delta ? 0.0f : mis_sq(inv_pg / pf_proj);
  float hit = end_scale > 0.0f ? mis_sq(ratio / end_scale) : 0.0f;
  return mis_cap(connect + hit);
}

/* Strategy names, for the test hooks below and the mask. */
#define MIS_VI 0
#define MIS_VE 1
#define MIS_LE 2
#define MIS_LI 3

/* Benchmarks only (bench/strategy_blocks.c, through $IBPT_KERNEL_DEFINES):
 * -DIBPT_STRATEGY_MASK=B keeps the contributions of the strategies whose
 * bit (1 << MIS_xx) is set in B and drops the others' (their weights are
 * unchanged), so that each strategy's share of the image and of its
 * variance can be rendered apart. A compile-time constant: the default,
 * all four, costs nothing. */
#ifndef IBPT_STRATEGY_MASK
#define IBPT_STRATEGY_MASK 15
#endif
#define MIS_KEEP(strategy) ((IBPT_STRATEGY_MASK >> (strategy)) & 1)

/*
 * Host test builds define IBPT_MIS_RECORD and these functions to capture
 * every path vertex and every weight the passes compute, so that a test
 * can recompute all four densities from scratch. On the device they
 * vanish.
 */
#ifdef IBPT_MIS_RECORD
void mis_record_vertex(int side, int index, vec3 p, vec3 ng, vec3 ns, const ibpt_material_t *mat);
void mis_record_weight(int strategy, int k, vec3 endpoint, vec3 endpoint_n, ibpt_u32 light,
                       float w);
void mis_record_pixel(ibpt_u32 pixel);
#define MIS_RECORD_VERTEX(side, index, p, ng, ns, mat) \
  mis_record_vertex(side, index, p, ng, ns, mat)
#define MIS_RECORD_WEIGHT(strategy, k, endpoint, endpoint_n, light, w) \
  mis_record_weight(strategy, k, endpoint, endpoint_n, light, w)
/* The pixel whose PT count an LT weight about to be recorded uses. */
#define MIS_RECORD_PIXEL(pixel) mis_record_pixel(pixel)
#else
#define MIS_RECORD_PIXEL(pixel) ((void)0)
#define MIS_RECORD_VERTEX(side, index, p, ng, ns, mat) ((void)0)
#define MIS_RECORD_WEIGHT(strategy, k, endpoint, endpoint_n, light, w) ((void)0)
#endif

#endif
