/*
 * The PT pass: a path from the thin-lens camera, a BSDF-sampled walk with
 * Russian roulette after rr_depth segments and at most max_depth segments,
 * an explicit connection to a random light point at every non-specular
 * vertex (VE) and implicit light hits (VI), weighted by the power
 * heuristic. The state per path is a fixed handful of registers whatever
 * its length.
 */
#ifndef IBPT_INTEGRATOR_PATH_PT_H
#define IBPT_INTEGRATOR_PATH_PT_H

#include "../bsdf/bsdf.h"
#include "../camera/camera.h"
#include "../light/light.h"
#include "../util/rng.h"
#include "surface.h"

/* Survival probability is capped below 1 so that paths in lossless
 * enclosures (the furnace) still end; the estimator stays unbiased. */
#define PT_RR_MAX_SURVIVAL 0.95f

/* Radiance of one camera path through pixel `pixel`. */
IBPT_DEVICE vec3 pt_trace_path(const scene_t *sc, const camera_t *cam,
                               const ibpt_pass_params_t *pp, ibpt_u32 pixel, rng_t *rng) {
  ibpt_u32 px = pixel % pp->width, py = pixel / pp->width;
  float fx = (float)px + rng_next(rng), fy = (float)py + rng_next(rng);
  float u1 = rng_next(rng), u2 = rng_next(rng);
  vec3 lens;
  ray_t ray = camera_ray(cam, fx, fy, u1, u2, &lens);

  vec3 radiance = v3_splat(0.0f);
  vec3 beta = v3_splat(1.0f);
  /* Solid-angle pdf of the last BSDF sample; delta when the last vertex
   * cannot be connected to a light (the lens, or a specular vertex). */
  float prev_pdf = 0.0f;
  int prev_delta = 1;
  ibpt_u32 max_depth = pp->max_depth;

  for (ibpt_u32 depth = 1; depth <= max_depth; depth++) {
    hit_t hit;
    if (!scene_intersect(sc, ray, 0.0f, 3.0e38f, 0, &hit)) break;
    surface_t s = surface_at(sc, ray, &hit);
    vec3 wo = v3_neg(ray.d);

    /* Implicit view path (VI): this vertex happens to lie on a light. */
    if (s.light != IBPT_NO_INDEX) {
      vec3 le = light_emission(sc, s.light, s.ng, wo);
      if (!v3_is_black(le)) {
        float w = 1.0f;
        if (!prev_delta) {
          float cos_l = ibpt_fabs(v3_dot(s.ng, wo));
          float pl = light_pdf_area(sc, s.light) * hit.t * hit.t / cos_l;
          w = mis_power(prev_pdf, pl);
        }
        radiance = v3_add(radiance, v3_scale(v3_mul(beta, le), w));
      }
    }
    if (depth == max_depth) break;

    IBPT_GLOBAL const ibpt_material_t *m = &sc->materials[s.material];
    float ul0 = rng_next(rng), ul1 = rng_next(rng), ul2 = rng_next(rng);
    float ub0 = rng_next(rng), ub1 = rng_next(rng), ub2 = rng_next(rng);
    float urr = rng_next(rng);

    /* Explicit view path (VE): connect to a random light point. */
    light_sample_t ls;
    if (!bsdf_is_delta(m) && light_sample(sc, ul0, ul1, ul2, &ls)) {
      vec3 d = v3_sub(ls.p, s.p);
      float dist2 = v3_dot(d, d);
      vec3 wi = v3_scale(d, 1.0f / ibpt_sqrt(dist2));
      float cos_l = -v3_dot(ls.n, wi);
      if (cos_l > 0.0f && dist2 > 0.0f) {
        float pb, pbr;
        vec3 f = bsdf_eval(m, s.ns, s.ng, wo, wi, &pb, &pbr);
        if (!v3_is_black(f) && scene_visible(sc, s.p, s.ng, ls.p, ls.n)) {
          float pl = ls.pdf_a * dist2 / cos_l;
          float w = mis_power(pl, pb);
          vec3 c = v3_scale(v3_mul(f, ls.le), ibpt_fabs(v3_dot(wi, s.ns)) * w / pl);
          radiance = v3_add(radiance, v3_mul(beta, c));
        }
      }
    }

    bsdf_sample_t bs;
    if (!bsdf_sample(m, s.ns, s.ng, wo, ub0, ub1, ub2, 1, &bs)) break;
    beta = v3_mul(beta, bs.weight);
    prev_pdf = bs.pdf;
    prev_delta = bs.delta;
    if (depth >= pp->rr_depth) {
      float q = ibpt_fmin(PT_RR_MAX_SURVIVAL, v3_max_component(beta));
      if (!(urr < q)) break;
      beta = v3_scale(beta, 1.0f / q);
    }
    ray = surface_spawn(sc, s.p, s.ng, bs.wi);
  }
  return radiance;
}

#endif
