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

IBPT_DEVICE int bsdf_is_delta(const ibpt_material_t *m) {
  return m->type == IBPT_MAT_MIRROR || m->type == IBPT_MAT_DIELECTRIC ||
         ((m->type == IBPT_MAT_CONDUCTOR || m->type == IBPT_MAT_PBR) &&
          m->roughness < BSDF_MIN_ROUGHNESS);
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
 * The glTF metallic-roughness material, resolved at a hit (textures
 * applied): reflectance = base colour c, roughness = GGX alpha, metallic
 * m, transmission t, ior. It is the sum of three lobes,
 *
 *   f = m f_metal + (1 - m)(1 - t) f_plastic + (1 - m) t f_glass,
 *
 * f_metal = F_schlick(c) D G / (4 |cos_o cos_i|) (GGX, height-correlated
 * G); f_plastic = c / pi (1 - F_s) + F_s D G / (4 |cos_o cos_i|) with F_s
 * Schlick's at f0 = ((ior - 1) / (ior + 1))^2 for the half vector of wo
 * and wi (the glTF reference "fresnel_mix"); f_glass the rough dielectric
 * of Walter et al. 2007 (as in pbrt-v4, transmission tinted by c). Metal
 * and plastic reflect on both sides (frame turned toward wo), glass has ns
 * pointing outside. Sampling picks a lobe with fixed probabilities
 * (pbr_lobe_probs) and the reported pdfs are the exact mixtures, forward
 * and reverse. A material with no diffuse part and alpha below
 * BSDF_MIN_ROUGHNESS is a delta material (mirror and/or smooth glass);
 * otherwise the resolve floors alpha at BSDF_MIN_ROUGHNESS.
 */
IBPT_DEVICE void pbr_lobe_probs(const ibpt_material_t *m, float *q_refl, float *q_diff,
                                float *q_glass) {
  float plastic = (1.0f - m->metallic) * (1.0f - m->transmission);
  *q_glass = (1.0f - m->metallic) * m->transmission;
  *q_diff = 0.75f * plastic;
  *q_refl = m->metallic + 0.25f * plastic;
}

/* Fresnel of a smooth dielectric of relative index `eta` for a cosine
 * `c` signed against the outside normal (c < 0: from inside). */
IBPT_DEVICE float pbr_fresnel(float c, float eta) {
  float ct;
  return c >= 0.0f ? bsdf_fresnel_dielectric(c, 1.0f, eta, &ct)
                   : bsdf_fresnel_dielectric(-c, eta, 1.0f, &ct);
}

/* Visible-normal density D_w(wm) = G1(w) |w.wm| D(wm) / |w.z|. */
IBPT_DEVICE float pbr_d_vis(vec3 w, vec3 wm, float a) {
  return ggx_g1(w, a) * ibpt_fabs(v3_dot(w, wm)) * ggx_d(wm, a) / ibpt_fabs(w.z);
}

/* The rough dielectric lobe, local to the outside normal (z up): f, and
 * the density of sampling li from lo in `*pdf`. */
IBPT_DEVICE float pbr_glass_eval(vec3 lo, vec3 li, float a, float eta, int radiance, int *transmit,
                                 float *pdf) {
  *pdf = 0.0f;
  *transmit = 0;
  float co = lo.z, ci = li.z;
  if (co == 0.0f || ci == 0.0f) return 0.0f;
  int reflect = co * ci > 0.0f;
  float etap = reflect ? 1.0f : (co > 0.0f ? eta : 1.0f / eta);
  vec3 wm = v3_add(v3_scale(li, etap), lo);
  if (v3_dot(wm, wm) <= 0.0f) return 0.0f;
  wm = v3_normalize(wm);
  if (wm.z < 0.0f) wm = v3_neg(wm);
  float dmi = v3_dot(wm, li), dmo = v3_dot(wm, lo);
  if (dmi * ci < 0.0f || dmo * co < 0.0f) return 0.0f;
  /* Through the interface, F is taken on the outside, where the cosine
   * of the other side is not near the critical angle (there 1 - F is
   * ill-conditioned in float); it is the same value either way, and the
   * swap of wo and wi then gives the same F exactly. */
  float fr = pbr_fresnel(reflect || co > 0.0f ? dmo : dmi, eta);
  float d = ggx_d(wm, a), g = ggx_g2(lo, li, a);
  if (reflect) {
    *pdf = pbr_d_vis(lo, wm, a) / (4.0f * ibpt_fabs(dmo)) * fr;
    return d * g * fr / ibpt_fabs(4.0f * ci * co);
  }
  *transmit = 1;
  float den = dmi + dmo / etap;
  den = den * den;
  if (!(den > 0.0f)) return 0.0f;
  *pdf = pbr_d_vis(lo, wm, a) * ibpt_fabs(dmi) / den * (1.0f - fr);
  float f = d * (1.0f - fr) * g * ibpt_fabs(dmi * dmo / (den * ci * co));
  return radiance ? f / (etap * etap) : f;
}

/* f and the forward density of the PBR material, directions in world
 * space; `radiance` as for bsdf_sample. */
IBPT_DEVICE vec3 pbr_eval_dir(const ibpt_material_t *m, vec3 ns, vec3 ng, vec3 wo, vec3 wi,
                              int radiance, float *pdf) {
  *pdf = 0.0f;
  float on = v3_dot(wo, ng), in = v3_dot(wi, ng);
  int same = on * in > 0.0f;
  if (on * in == 0.0f) return v3_splat(0.0f);
  if ((m->flags & IBPT_PBR_ONE_SIDED) && m->transmission <= 0.0f && (on < 0.0f || in < 0.0f))
    return v3_splat(0.0f);
  float q_refl, q_diff, q_glass;
  pbr_lobe_probs(m, &q_refl, &q_diff, &q_glass);
  float a = m->roughness;
  vec3 c = v3_load(m->reflectance);
  vec3 f = v3_splat(0.0f);
  float p = 0.0f;
  float plastic = (1.0f - m->metallic) * (1.0f - m->transmission);
  if (same) {
    frame_t fr = bsdf_frame(ns, wo);
    vec3 lo = frame_to_local(fr, wo), li = frame_to_local(fr, wi);
    if (li.z > 0.0f && lo.z > 0.0f) {
      vec3 h = v3_normalize(v3_add(lo, li));
      float oh = v3_dot(lo, h);
      float spec = ggx_d(h, a) * ggx_g2(lo, li, a) / (4.0f * lo.z * li.z);
      float f0 = (m->ior - 1.0f) / (m->ior + 1.0f);
      float fs = bsdf_fresnel_schlick(v3_splat(f0 * f0), oh).x;
      vec3 fm = v3_scale(bsdf_fresnel_schlick(c, oh), spec * m->metallic);
      vec3 fp = v3_scale(v3_add(v3_scale(c, IBPT_INV_PI * (1.0f - fs)), v3_splat(fs * spec)),
                         plastic);
      f = v3_add(fm, fp);
      p = q_refl * ggx_pdf(lo, li, a) + q_diff * li.z * IBPT_INV_PI;
    }
  }
  if (q_glass > 0.0f) {
    frame_t fg = frame_from_normal(ns);
    vec3 lo = frame_to_local(fg, wo), li = frame_to_local(fg, wi);
    int transmit;
    float pg;
    float g = pbr_glass_eval(lo, li, a, m->ior, radiance, &transmit, &pg);
    /* The shading and the real surface must agree on the side of wi. */
    if (transmit != !same) g = pg = 0.0f;
    vec3 tint = transmit ? c : v3_splat(1.0f);
    f = v3_add(f, v3_scale(tint, g * q_glass));
    p += q_glass * pg;
  }
  *pdf = p;
  return f;
}

/* Samples the PBR material (see above); same contract as bsdf_sample. */
IBPT_DEVICE int pbr_sample(const ibpt_material_t *m, vec3 ns, vec3 ng, vec3 wo, float u1, float u2,
                           float u3, int radiance, bsdf_sample_t *s) {
  float q_refl, q_diff, q_glass;
  pbr_lobe_probs(m, &q_refl, &q_diff, &q_glass);
  float on = v3_dot(wo, ng);
  if ((m->flags & IBPT_PBR_ONE_SIDED) && m->transmission <= 0.0f && on < 0.0f) return 0;
  vec3 c = v3_load(m->reflectance);
  if (bsdf_is_delta(m)) {
    /* No diffuse part: a smooth mirror (metal) and smooth glass. */
    s->delta = 1;
    if (u3 < q_refl) {
      vec3 n = v3_dot(wo, ns) < 0.0f ? v3_neg(ns) : ns;
      s->wi = v3_sub(v3_scale(n, 2.0f * v3_dot(wo, n)), wo);
      s->weight = v3_scale(bsdf_fresnel_schlick(c, v3_dot(wo, n)), m->metallic / q_refl);
      if (v3_dot(s->wi, ng) * on <= 0.0f) return 0;
      return !v3_is_black(s->weight);
    }
    float uf = q_glass > 0.0f ? ibpt_fmin((u3 - q_refl) / q_glass, 0.99999994f) : 0.0f;
    float cos_o = v3_dot(wo, ns);
    int entering = cos_o > 0.0f;
    float eta_i = entering ? 1.0f : m->ior, eta_t = entering ? m->ior : 1.0f;
    vec3 n = entering ? ns : v3_neg(ns);
    float ci = ibpt_fabs(cos_o), ct;
    float fr = bsdf_fresnel_dielectric(ci, eta_i, eta_t, &ct);
    float k = (1.0f - m->metallic) / q_glass;
    if (uf < fr) {
      s->wi = v3_sub(v3_scale(n, 2.0f * ci), wo);
      s->weight = v3_splat(k);
      return v3_dot(s->wi, ng) * on > 0.0f;
    }
    float eta = eta_i / eta_t;
    s->wi = v3_normalize(v3_sub(v3_scale(n, eta * ci - ct), v3_scale(wo, eta)));
    s->weight = v3_scale(c, k * (radiance ? eta * eta : 1.0f));
    return v3_dot(s->wi, ng) * on < 0.0f && !v3_is_black(s->weight);
  }
  if (u3 < q_refl + q_diff) {
    frame_t fr = bsdf_frame(ns, wo);
    vec3 lo = frame_to_local(fr, wo), li;
    if (u3 < q_refl) {
      vec3 h = ggx_sample_h(lo, m->roughness, u1, u2);
      li = v3_sub(v3_scale(h, 2.0f * v3_dot(lo, h)), lo);
    } else {
      li = sample_cosine_hemisphere(u1, u2);
    }
    if (li.z <= 0.0f) return 0;
    s->wi = frame_to_world(fr, li);
  } else {
    float uf = ibpt_fmin((u3 - q_refl - q_diff) / q_glass, 0.99999994f);
    frame_t fg = frame_from_normal(ns);
    vec3 lo = frame_to_local(fg, wo);
    vec3 lu = lo.z < 0.0f ? v3_neg(lo) : lo;
    vec3 wm = ggx_sample_h(lu, m->roughness, u1, u2);
    float dmo = v3_dot(lo, wm);
    float fr = pbr_fresnel(dmo, m->ior);
    vec3 li;
    if (uf < fr) {
      li = v3_sub(v3_scale(wm, 2.0f * dmo), lo);
      if (li.z * lo.z <= 0.0f) return 0;
    } else {
      /* Refraction through the microfacet wm (pbrt-v4's Refract). */
      float eta = m->ior, cm = dmo;
      vec3 n = wm;
      if (cm < 0.0f) {
        eta = 1.0f / eta;
        cm = -cm;
        n = v3_neg(n);
      }
      float st2 = ibpt_fmax(0.0f, 1.0f - cm * cm) / (eta * eta);
      if (st2 >= 1.0f) return 0;
      float ctt = ibpt_sqrt(1.0f - st2);
      li = v3_add(v3_scale(lo, -1.0f / eta), v3_scale(n, cm / eta - ctt));
      if (li.z * lo.z >= 0.0f) return 0;
    }
    s->wi = frame_to_world(fg, v3_normalize(li));
  }
  float pdf, pdf_rev;
  vec3 f = pbr_eval_dir(m, ns, ng, wo, s->wi, radiance, &pdf);
  (void)pbr_eval_dir(m, ns, ng, s->wi, wo, radiance, &pdf_rev);
  if (!(pdf > 0.0f)) return 0;
  s->delta = 0;
  s->pdf = pdf;
  s->pdf_rev = pdf_rev;
  s->weight = v3_scale(f, ibpt_fabs(v3_dot(s->wi, ns)) / pdf);
  return !v3_is_black(s->weight) && ibpt_isfinite(s->weight.x + s->weight.y + s->weight.z);
}

/*
 * Evaluates f(wo, wi) of a non-delta material (delta lobes give 0) and
 * its densities: `*pdf` for wi given wo, `*pdf_rev` for wo given wi.
 * `radiance` as for bsdf_sample (only rough refraction depends on it).
 */
IBPT_DEVICE vec3 bsdf_eval_mode(const ibpt_material_t *m, vec3 ns, vec3 ng, vec3 wo, vec3 wi,
                                int radiance, float *pdf, float *pdf_rev) {
  *pdf = 0.0f;
  *pdf_rev = 0.0f;
  if (m->type == IBPT_MAT_PBR) {
    if (bsdf_is_delta(m)) return v3_splat(0.0f);
    (void)pbr_eval_dir(m, ns, ng, wi, wo, radiance, pdf_rev);
    return pbr_eval_dir(m, ns, ng, wo, wi, radiance, pdf);
  }
  /* Reflection only: both directions on one side of the real surface. */
  if (v3_dot(wo, ng) * v3_dot(wi, ng) <= 0.0f) return v3_splat(0.0f);
  frame_t fr = bsdf_frame(ns, wo);
  vec3 lo = frame_to_local(fr, wo), li = frame_to_local(fr, wi);
  if (li.z <= 0.0f || lo.z <= 0.0f) return v3_splat(0.0f);
  vec3 r = v3_load(m->reflectance);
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

/* bsdf_eval_mode for a path that carries radiance (the only mode in
 * which the four older materials differ from importance not at all). */
IBPT_DEVICE vec3 bsdf_eval(const ibpt_material_t *m, vec3 ns, vec3 ng, vec3 wo, vec3 wi,
                           float *pdf, float *pdf_rev) {
  return bsdf_eval_mode(m, ns, ng, wo, wi, 1, pdf, pdf_rev);
}

/*
 * Samples wi given wo. Returns 0 when the path ends (absorbed, or a sample
 * that falls below the surface).
 */
IBPT_DEVICE int bsdf_sample(const ibpt_material_t *m, vec3 ns, vec3 ng,
                            vec3 wo, float u1, float u2, float u3, int radiance,
                            bsdf_sample_t *s) {
  vec3 r = v3_load(m->reflectance);
  s->pdf = 0.0f;
  s->pdf_rev = 0.0f;
  s->delta = 0;
  if (m->type == IBPT_MAT_PBR) return pbr_sample(m, ns, ng, wo, u1, u2, u3, radiance, s);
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
