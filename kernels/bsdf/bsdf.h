/*
 * The four materials of ibpt-scene/1: Lambertian diffuse, perfect mirror,
 * smooth dielectric (Fresnel, refraction, total internal reflection) and a
 * GGX microfacet conductor with Schlick's Fresnel. All scatter on both
 * sides.
 *
 * Conventions: `wo` points away from the surface toward where the path
 * came from, `wi` toward where it goes next; both are unit vectors in world
 * space. `ns` is the shading normal, `ng` the geometric normal. Every pdf
 * here is per unit solid angle. `pdf_rev` is the density of sampling `wo`
 * when the roles are swapped (the path traced the other way), which the
 * bidirectional MIS needs. A delta lobe reports pdf = pdf_rev = 0 and sets
 * `delta`: its densities cancel in every MIS ratio.
 *
 * `radiance` is 1 when the path carries radiance (camera paths) and 0 when
 * it carries importance (light paths): refraction scales radiance by
 * 1/eta^2 but not importance.
 */
#ifndef IBPT_BSDF_BSDF_H
#define IBPT_BSDF_BSDF_H

#include "../shared/ibpt_types.h"
#include "../sample/sampling.h"
#include "../util/math.h"

/* Below this GGX alpha a conductor is treated as a perfect mirror: the
 * microfacet pdf would overflow float and the lobe is a delta for any
 * practical purpose. */
#define BSDF_MIN_ROUGHNESS 1e-3f

typedef struct {
  vec3 wi;
  vec3 weight; /* f * |cos(wi, ns)| / pdf, or the delta lobe's factor */
  float pdf;
  float pdf_rev;
  int delta;
} bsdf_sample_t;

IBPT_DEVICE int bsdf_is_delta(IBPT_GLOBAL const ibpt_material_t *m) {
  return m->type == IBPT_MAT_MIRROR || m->type == IBPT_MAT_DIELECTRIC ||
         (m->type == IBPT_MAT_CONDUCTOR && m->roughness < BSDF_MIN_ROUGHNESS);
}

/* Unpolarised Fresnel reflectance of a smooth dielectric; `cos_i` on the
 * side of the incident medium with index `eta_i`. Returns 1 on total
 * internal reflection and the refracted cosine in `cos_t`. */
IBPT_DEVICE float bsdf_fresnel_dielectric(float cos_i, float eta_i, float eta_t,
                                          float *cos_t) {
  float sin_i2 = ibpt_fmax(0.0f, 1.0f - cos_i * cos_i);
  float eta = eta_i / eta_t;
  float sin_t2 = eta * eta * sin_i2;
  if (sin_t2 >= 1.0f) {
    *cos_t = 0.0f;
    return 1.0f;
  }
  float ct = ibpt_sqrt(ibpt_fmax(0.0f, 1.0f - sin_t2));
  *cos_t = ct;
  float rs = (eta_i * cos_i - eta_t * ct) / (eta_i * cos_i + eta_t * ct);
  float rp = (eta_t * cos_i - eta_i * ct) / (eta_t * cos_i + eta_i * ct);
  return 0.5f * (rs * rs + rp * rp);
}

IBPT_DEVICE vec3 bsdf_fresnel_schlick(vec3 f0, float cos_h) {
  float m = ibpt_clamp(1.0f - cos_h, 0.0f, 1.0f);
  float m5 = m * m * m * m * m;
  return v3_add(f0, v3_scale(v3_sub(v3_splat(1.0f), f0), m5));
}

/* GGX normal distribution D(h) for a local half vector h (z up). */
IBPT_DEVICE float ggx_d(vec3 h, float alpha) {
  if (h.z <= 0.0f) return 0.0f;
  float a2 = alpha * alpha;
  float c2 = h.z * h.z;
  float d = c2 * (a2 - 1.0f) + 1.0f;
  return a2 / (IBPT_PI * d * d);
}

/* Smith Lambda for GGX, and the masking term G1 = 1 / (1 + Lambda). */
IBPT_DEVICE float ggx_lambda(vec3 w, float alpha) {
  float c2 = w.z * w.z;
  if (c2 <= 0.0f) return 0.0f;
  float t2 = ibpt_fmax(0.0f, 1.0f - c2) / c2;
  return 0.5f * (-1.0f + ibpt_sqrt(1.0f + alpha * alpha * t2));
}
IBPT_DEVICE float ggx_g1(vec3 w, float alpha) { return 1.0f / (1.0f + ggx_lambda(w, alpha)); }
/* Height-correlated masking-shadowing. */
IBPT_DEVICE float ggx_g2(vec3 wo, vec3 wi, float alpha) {
  return 1.0f / (1.0f + ggx_lambda(wo, alpha) + ggx_lambda(wi, alpha));
}

/* Density of the visible-normal sampling of wi from wo (local, z up):
 * D_wo(h) / (4 |wo.h|), with D_wo(h) = G1(wo) max(0, wo.h) D(h) / wo.z. */
IBPT_DEVICE float ggx_pdf(vec3 wo, vec3 wi, float alpha) {
  if (wo.z <= 0.0f || wi.z <= 0.0f) return 0.0f;
  vec3 h = v3_normalize(v3_add(wo, wi));
  float oh = v3_dot(wo, h);
  if (oh <= 0.0f) return 0.0f;
  float dv = ggx_g1(wo, alpha) * oh * ggx_d(h, alpha) / wo.z;
  return dv / (4.0f * oh);
}

/* Visible-normal sampling of GGX (Heitz 2018); wo local with z > 0. */
IBPT_DEVICE vec3 ggx_sample_h(vec3 wo, float alpha, float u1, float u2) {
  vec3 vh = v3_normalize(v3(alpha * wo.x, alpha * wo.y, wo.z));
  float len2 = vh.x * vh.x + vh.y * vh.y;
  vec3 t1 = len2 > 0.0f ? v3_scale(v3(-vh.y, vh.x, 0.0f), 1.0f / ibpt_sqrt(len2))
                        : v3(1.0f, 0.0f, 0.0f);
  vec3 t2 = v3_cross(vh, t1);
  float r = ibpt_sqrt(u1);
  float phi = 2.0f * IBPT_PI * u2;
  float p1 = r * ibpt_cos(phi), p2 = r * ibpt_sin(phi);
  float s = 0.5f * (1.0f + vh.z);
  p2 = (1.0f - s) * ibpt_sqrt(ibpt_fmax(0.0f, 1.0f - p1 * p1)) + s * p2;
  vec3 nh = v3_add(v3_add(v3_scale(t1, p1), v3_scale(t2, p2)),
                   v3_scale(vh, ibpt_sqrt(ibpt_fmax(0.0f, 1.0f - p1 * p1 - p2 * p2))));
  return v3_normalize(v3(alpha * nh.x, alpha * nh.y, ibpt_fmax(1e-6f, nh.z)));
}

/* The shading frame turned toward wo, so that local wo.z >= 0. */
IBPT_DEVICE frame_t bsdf_frame(vec3 ns, vec3 wo) {
  return frame_from_normal(v3_dot(wo, ns) < 0.0f ? v3_neg(ns) : ns);
}

/*
 * Evaluates f(wo, wi) of a non-delta material (delta lobes give 0) and
 * its densities: `*pdf` for wi given wo, `*pdf_rev` for wo given wi.
 */
IBPT_DEVICE vec3 bsdf_eval(IBPT_GLOBAL const ibpt_material_t *m, vec3 ns, vec3 ng,
                           vec3 wo, vec3 wi, float *pdf, float *pdf_rev) {
  *pdf = 0.0f;
  *pdf_rev = 0.0f;
  /* Reflection only: both directions on one side of the real surface. */
  if (v3_dot(wo, ng) * v3_dot(wi, ng) <= 0.0f) return v3_splat(0.0f);
  frame_t fr = bsdf_frame(ns, wo);
  vec3 lo = frame_to_local(fr, wo), li = frame_to_local(fr, wi);
  if (li.z <= 0.0f || lo.z <= 0.0f) return v3_splat(0.0f);
  vec3 r = v3_gload(m->reflectance);
  if (m->type == IBPT_MAT_DIFFUSE) {
    *pdf = li.z * IBPT_INV_PI;
    *pdf_rev = lo.z * IBPT_INV_PI;
    return v3_scale(r, IBPT_INV_PI);
  }
  if (m->type == IBPT_MAT_CONDUCTOR && m->roughness >= BSDF_MIN_ROUGHNESS) {
    float a = m->roughness;
    vec3 h = v3_normalize(v3_add(lo, li));
    float d = ggx_d(h, a);
    float g = ggx_g2(lo, li, a);
    vec3 f = bsdf_fresnel_schlick(r, v3_dot(lo, h));
    *pdf = ggx_pdf(lo, li, a);
    *pdf_rev = ggx_pdf(li, lo, a);
    return v3_scale(f, d * g / (4.0f * lo.z * li.z));
  }
  return v3_splat(0.0f);
}

/*
 * Samples wi given wo. Returns 0 when the path ends (absorbed, or a sample
 * that falls below the surface).
 */
IBPT_DEVICE int bsdf_sample(IBPT_GLOBAL const ibpt_material_t *m, vec3 ns, vec3 ng,
                            vec3 wo, float u1, float u2, float u3, int radiance,
                            bsdf_sample_t *s) {
  vec3 r = v3_gload(m->reflectance);
  s->pdf = 0.0f;
  s->pdf_rev = 0.0f;
  s->delta = 0;
  if (m->type == IBPT_MAT_DIELECTRIC) {
    /* The interface: ns points outside; entering when wo is outside. */
    float cos_o = v3_dot(wo, ns);
    int entering = cos_o > 0.0f;
    float eta_i = entering ? 1.0f : m->ior;
    float eta_t = entering ? m->ior : 1.0f;
    vec3 n = entering ? ns : v3_neg(ns);
    float ci = ibpt_fabs(cos_o), ct;
    float fr = bsdf_fresnel_dielectric(ci, eta_i, eta_t, &ct);
    s->delta = 1;
    if (u3 < fr) {
      s->wi = v3_sub(v3_scale(n, 2.0f * ci), wo);
      s->weight = v3_splat(1.0f);
    } else {
      float eta = eta_i / eta_t;
      s->wi = v3_normalize(v3_sub(v3_scale(n, eta * ci - ct), v3_scale(wo, eta)));
      s->weight = v3_splat(radiance ? eta * eta : 1.0f);
      /* A refracted direction must cross the real surface. */
      if (v3_dot(s->wi, ng) * v3_dot(wo, ng) >= 0.0f) return 0;
      return 1;
    }
    if (v3_dot(s->wi, ng) * v3_dot(wo, ng) <= 0.0f) return 0;
    return 1;
  }
  if (bsdf_is_delta(m)) {
    /* Mirror, or a conductor too smooth to be anything else. */
    vec3 n = v3_dot(wo, ns) < 0.0f ? v3_neg(ns) : ns;
    s->wi = v3_sub(v3_scale(n, 2.0f * v3_dot(wo, n)), wo);
    s->weight = m->type == IBPT_MAT_CONDUCTOR ? bsdf_fresnel_schlick(r, v3_dot(wo, n)) : r;
    s->delta = 1;
    if (v3_dot(s->wi, ng) * v3_dot(wo, ng) <= 0.0f) return 0;
    return !v3_is_black(s->weight);
  }
  frame_t fr = bsdf_frame(ns, wo);
  vec3 lo = frame_to_local(fr, wo);
  vec3 li;
  if (m->type == IBPT_MAT_DIFFUSE) {
    li = sample_cosine_hemisphere(u1, u2);
  } else {
    vec3 h = ggx_sample_h(lo, m->roughness, u1, u2);
    li = v3_sub(v3_scale(h, 2.0f * v3_dot(lo, h)), lo);
  }
  (void)u3;
  if (li.z <= 0.0f) return 0;
  s->wi = frame_to_world(fr, li);
  float pdf, pdf_rev;
  vec3 f = bsdf_eval(m, ns, ng, wo, s->wi, &pdf, &pdf_rev);
  if (!(pdf > 0.0f)) return 0;
  s->pdf = pdf;
  s->pdf_rev = pdf_rev;
  s->weight = v3_scale(f, ibpt_fabs(v3_dot(s->wi, ns)) / pdf);
  return !v3_is_black(s->weight);
}

#endif
