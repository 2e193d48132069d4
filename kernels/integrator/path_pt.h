/*
 * The PT pass: a path from the thin-lens camera, a BSDF-sampled walk with
 * Russian roulette after rr_depth segments and at most max_depth segments,
 * an explicit connection to a random light point at every non-specular
 * vertex (VE) and implicit light hits (VI: an area light, or the
 * environment when the path escapes). Each contribution is weighted
 * by the power heuristic over the four IBPT strategies (or over VE and VI
 * alone when n_lt is 0), from the one float S the path carries (mis.h).
 */
#ifndef IBPT_INTEGRATOR_PATH_PT_H
#define IBPT_INTEGRATOR_PATH_PT_H

#include "../bsdf/bsdf.h"
#include "../light/light.h"
#include "../util/rng.h"
#include "mis.h"
#include "surface.h"

/* Survival probability is capped below 1 so that paths in lossless
 * enclosures (the furnace) still end; the estimator stays unbiased. */
#define RR_MAX_SURVIVAL 0.95f

/*
 * The weighted radiance of a view path whose segment m leaves x_{m-1}
 * (pending in *pv, or the lens when m is 1) in direction w and escapes to
 * the environment: VI against VE (the environment's density for w) and
 * the light strategies (emission from the disk of the bounding sphere);
 * cos_cam is the cosine of the camera ray (w when m is 1) at the lens.
 */
IBPT_DEVICE vec3 pt_env_hit(const scene_t *sc, float cos_cam, vec3 w, ibpt_u32 m,
                            const mis_vertex_t *pv, float s0, float s_float, float p01,
                            float p_lens, int prev_delta, float c2, vec3 beta) {
  vec3 le = env_radiance(sc, w);
  if (v3_is_black(le)) return le;
  MIS_RECORD_VERTEX(0, (int)m, w, v3_neg(w), v3_neg(w), 0 /* no material */);
  float pl = light_env_pdf(sc, w), e = light_disk_pdf(sc);
  float r_ve = 0.0f, r_l2;
  if (m == 1) {
    /* s0 with G(x0, y) = cos at the lens for a vertex at infinity. */
    float s0e = 1.0f / (p01 * cos_cam);
    r_l2 = mis_sq(pl * s0e) + (p_lens > 0.0f ? mis_sq(pl * e / (p_lens * p01)) : 0.0f);
  } else {
    float pdf_sa, pf;
    float ratio = mis_segment_ratio_dir(pv, w, &pdf_sa, &pf);
    float s_m = m == 2 ? mis_first_float(pv->delta, s0, pf, ratio, p_lens * p01)
                       : mis_cap(s_float * mis_sq(ratio));
    r_ve = prev_delta ? 0.0f : pl / pdf_sa;
    r_l2 = s_m * mis_sq(pl * e);
  }
  float wt = mis_weight(mis_sq(r_ve) + c2 * r_l2);
  MIS_RECORD_WEIGHT(MIS_VI, (int)m, w, v3_neg(w), sc->h->env.light, wt);
  return v3_scale(v3_mul(beta, le), wt);
}

/* Radiance of one camera path through pixel `pixel`, whose PT sample
 * count is `m` times the job's (its multiplier m(p), 1 without a map:
 * the weights count n_pt * m PT samples there); adds the rays it traces
 * to *nrays. The camera is read here, per path, and only a few of its
 * values go on into the bounce loop (registers, issue 11). */
IBPT_DEVICE vec3 pt_trace_path(const scene_t *sc, const ibpt_pass_params_t *pp, ibpt_u32 pixel,
                               float m, rng_t *rng, ibpt_u32 *nrays) {
  camera_t cam_v = camera_load(sc);
  const camera_t *cam = &cam_v;
  ibpt_u32 px = pixel % pp->width, py = pixel / pp->width;
  float fx = (float)px + rng_next(rng), fy = (float)py + rng_next(rng);
  float u1 = rng_next(rng), u2 = rng_next(rng);
  vec3 lens;
  ray_t ray = camera_ray(cam, fx, fy, u1, u2, &lens);
  MIS_RECORD_VERTEX(0, 0, lens, cam->forward, cam->forward, 0 /* no material */);

  /* Squared count ratio (n_LT / n_PT(p))^2 of the light strategies. */
  float c2 = pp->n_pt > 0.0f ? mis_sq(pp->n_lt / (pp->n_pt * m)) : 0.0f;
  float p_lens = mis_lens_pdf(cam);
  /* p->(x0, x1), projected solid angle at the lens. */
  float p01 = mis_camera_pdf_proj(cam, ray.d);
  float cos_cam = v3_dot(ray.d, cam->forward); /* at the lens, for m = 1 */

  vec3 radiance = v3_splat(0.0f);
  vec3 beta = v3_splat(1.0f);
  float s_float = 0.0f; /* S_{m-1} while at vertex x_m, m >= 2 */
  float s0 = 0.0f;      /* 1 / (p->(x0, x1) G(x0, x1)) */
  float prev_pdf = 0.0f; /* solid-angle pdf of sampling x_m from x_{m-1} */
  int prev_delta = 1;
  /* x_{m-1}, waiting for x_m; pv.p is x_{m-1} from m = 1 on (the lens
   * first): rays start lifted off it, distances do not. */
  mis_vertex_t pv = {0};
  pv.p = lens;
  ibpt_u32 max_depth = pp->max_depth;

  for (ibpt_u32 m = 1; m <= max_depth; m++) {
    hit_t hit;
    ++*nrays;
    if (!scene_intersect(sc, ray, 0.0f, 3.0e38f, 0, &hit)) {
      /* Implicit view path (VI) to the environment (k = m). */
      if (sc->h->env.type != IBPT_ENV_NONE)
        radiance = v3_add(radiance, pt_env_hit(sc, cos_cam, ray.d, m, &pv, s0, s_float, p01, p_lens,
                                               prev_delta, c2, beta));
      break;
    }
    surface_t s = surface_at(sc, ray, &hit);
    /* Directions and distances between the vertices themselves (rays
     * start lifted off surfaces), so that both passes and the densities
     * agree on every path. */
    vec3 dp = v3_sub(s.p, pv.p);
    float dist2 = v3_dot(dp, dp);
    vec3 wo = dist2 > 0.0f ? v3_scale(dp, -1.0f / ibpt_sqrt(dist2)) : v3_neg(ray.d);
    float cos_in = ibpt_fabs(v3_dot(s.ng, wo)); /* |cos| at x_m toward x_{m-1} */
    MIS_RECORD_VERTEX(0, (int)m, s.p, s.ng, s.ns, &s.mat);
    if (m == 1) {
      s0 = dist2 / (p01 * cos_cam * cos_in);
    } else {
      /* The segment x_{m-1} -> x_m is known: fold x_{m-1} into S. */
      float pf;
      float ratio = mis_segment_ratio(&pv, s.p, &prev_pdf, &pf);
      if (m == 2)
        s_float = mis_first_float(pv.delta, s0, pf, ratio, p_lens * p01);
      else
        s_float = mis_cap(s_float * mis_sq(ratio));
    }

    /* Implicit view path (VI): x_m happens to lie on a light (k = m). */
    if (s.light != IBPT_NO_INDEX) {
      vec3 le = light_emission(sc, s.light, s.ng, wo, hit.u, hit.v);
      if (!v3_is_black(le)) {
        float pl = light_pdf_area(sc, s.light, hit.u, hit.v);
        float r_ve = prev_delta ? 0.0f : pl * dist2 / (prev_pdf * cos_in);
        float r_l2;
        float pe = light_area_emit_pdf(sc, s.light);
        if (m == 1) /* LE (light point to lens) and LI (emission hits the lens) */
          r_l2 = mis_sq(pl * s0) + (p_lens > 0.0f ? mis_sq(pl * pe / (p_lens * p01)) : 0.0f);
        else
          r_l2 = s_float * mis_sq(pl * pe);
        float w = mis_weight(mis_sq(r_ve) + c2 * r_l2);
        MIS_RECORD_WEIGHT(MIS_VI, (int)m, s.p, s.ng, s.light, w);
        radiance = v3_add(radiance, v3_scale(v3_mul(beta, le), w));
      }
    }
    if (m == max_depth) break;

    const ibpt_material_t *mat = &s.mat;
    /* The draws in their fixed order: the light's three here, the BSDF's
     * three and roulette's after the connection (nothing draws between),
     * so that they are not live through its shadow ray. */
    float ul0 = rng_next(rng), ul1 = rng_next(rng), ul2 = rng_next(rng);
    int delta = bsdf_is_delta(mat);

    /* Explicit view path (VE): connect x_m to a light point y (k = m+1). */
    light_sample_t ls;
    if (!delta && light_sample(sc, s.p, ul0, ul1, ul2, &ls) && !v3_is_black(ls.le)) {
      vec3 wi = ls.w;
      float gl = ls.cos_l / ls.d2; /* the light's part of G; 1 at infinity */
      float pb, pb_rev;
      vec3 f = bsdf_eval(mat, s.ns, s.ng, wo, wi, &pb, &pb_rev);
      if (!v3_is_black(f)) {
        /* The weighted contribution first, the shadow ray last: only c
         * (and the ray's ends) stays live through the traversal. */
        float cos_out = ibpt_fabs(v3_dot(s.ng, wi));
        float eg = ls.emit * cos_out * gl; /* emission density times G(x_m, y) */
        float r_vi = ls.delta ? 0.0f : pb * gl / ls.pdf;
        /* p<-(x_m, x_{m-1}), with the light side toward y. */
        float p_rev = mis_proj(pb_rev, cos_in);
        float r_l2;
        if (m == 1) {
          float li = p_lens > 0.0f ? mis_sq(p_rev / (p_lens * p01)) : 0.0f;
          r_l2 = mis_sq(eg) * (mis_sq(s0) + li);
        } else {
          r_l2 = s_float * mis_sq(p_rev * eg);
        }
        float w = mis_weight(mis_sq(r_vi) + c2 * r_l2);
        vec3 c = v3_scale(v3_mul(f, ls.le), ibpt_fabs(v3_dot(wi, s.ns)) * gl * w / ls.pdf);
        c = v3_mul(beta, c);
        ++*nrays;
        if (ls.infinite ? scene_unoccluded(sc, s.p, s.ng, wi)
                        : scene_visible(sc, s.p, s.ng, ls.p, ls.n)) {
          MIS_RECORD_WEIGHT(MIS_VE, (int)m + 1, ls.infinite ? wi : ls.p, ls.n, ls.light, w);
          radiance = v3_add(radiance, c);
        }
      }
    }

    float ub0 = rng_next(rng), ub1 = rng_next(rng), ub2 = rng_next(rng);
    float urr = rng_next(rng);
    bsdf_sample_t bs;
    if (!bsdf_sample(mat, s.ns, s.ng, wo, ub0, ub1, ub2, 1, &bs)) break;
    pv = mis_vertex(mat, &s, wo, cos_in, &bs);
    beta = v3_mul(beta, bs.weight);
    prev_delta = bs.delta;
    if (m >= pp->rr_depth) {
      float q = ibpt_fmin(RR_MAX_SURVIVAL, v3_max_component(beta));
      if (!(urr < q)) break;
      beta = v3_scale(beta, 1.0f / q);
    }
    ray = surface_spawn(sc, s.p, s.ng, bs.wi);
  }
  return radiance;
}

#endif
