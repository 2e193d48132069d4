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
 * the light strategies (emission from the disk of the bounding sphere;
 * of one segment, LE only where mis_direct_le keeps it, for the job's
 * PT count n_pt); cos_cam is the cosine of the camera ray (w when m is
 * 1) at the lens.
 */
IBPT_DEVICE vec3 pt_env_hit(const scene_t *sc, float cos_cam, vec3 w, ibpt_u32 m,
                            const mis_vertex_t *pv, float s0, float s_float, float p01,
                            float p_lens, int prev_delta, float c2, float n_pt, vec3 beta) {
  vec3 le = env_radiance(sc, w);
  if (v3_is_black(le)) return le;
  MIS_RECORD_VERTEX(0, (int)m, w, v3_neg(w), v3_neg(w), 0 /* no material */);
  float pl = light_env_pdf(sc, w), e = light_disk_pdf(sc);
  float r_ve = 0.0f, r_l2;
  if (m == 1) {
    /* s0 with G(x0, y) = cos at the lens for a vertex at infinity. */
    float s0e = 1.0f / (p01 * cos_cam);
    r_l2 = (mis_direct_le(sc, sc->h->env.light, n_pt) ? mis_sq(pl * s0e) : 0.0f) +
           (p_lens > 0.0f ? mis_sq(pl * e / (p_lens * p01)) : 0.0f);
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
  return v3_scale(v3_mul(beta, le), MIS_KEEP(MIS_VI) ? wt : 0.0f);
}

/*
 * One camera path between two bounces: what the bounce loop carries from
 * vertex x_m to x_{m+1}. A path is started by pt_path_start and advanced
 * one vertex at a time by pt_path_bounce, so that a kernel can start a
 * work-item's next path as soon as its current one ends (path
 * regeneration, issue 11) or trace each path to its end (pt_trace_path);
 * both run the same draws and float operations per path.
 */
typedef struct {
  rng_t rng;
  ray_t ray;            /* the ray of segment m, from x_{m-1} */
  vec3 radiance, beta;
  /* x_{m-1}, waiting for x_m; pv.p is x_{m-1} from m = 1 on (the lens
   * first): rays start lifted off it, distances do not. */
  mis_vertex_t pv;
  float s_float;        /* S_{m-1} while at vertex x_m, m >= 2 */
  float s0;             /* 1 / (p->(x0, x1) G(x0, x1)) */
  float prev_pdf;       /* solid-angle pdf of sampling x_m from x_{m-1} */
  float c2;             /* squared count ratio (n_LT / n_PT(p))^2 */
  float p_lens;         /* the lens's area density */
  float p01;            /* p->(x0, x1), projected solid angle at the lens */
  float cos_cam;        /* the camera ray's cosine at the lens, for m = 1 */
  ibpt_u32 m;           /* the segment the next bounce traces, 1 .. max_depth */
  int prev_delta;
} pt_path_t;

/* Starts the camera path of draws `rng` through pixel `pixel`, whose PT
 * sample count is `m` times the job's (its multiplier m(p), 1 without a
 * map: the weights count n_pt * m PT samples there). The camera is read
 * here, per path, and only a few of its values go on into the bounce
 * loop (registers, issue 11). */
IBPT_DEVICE_INLINE void pt_path_start(const scene_t *sc, const ibpt_pass_params_t *pp,
                                      ibpt_u32 pixel, float m, rng_t rng, pt_path_t *P) {
  camera_t cam_v = camera_load(sc);
  const camera_t *cam = &cam_v;
  P->rng = rng;
  ibpt_u32 px = pixel % pp->width, py = pixel / pp->width;
  float fx = (float)px + rng_next(&P->rng), fy = (float)py + rng_next(&P->rng);
  float u1 = rng_next(&P->rng), u2 = rng_next(&P->rng);
  vec3 lens;
  P->ray = camera_ray(cam, fx, fy, u1, u2, &lens);
  MIS_RECORD_VERTEX(0, 0, lens, cam->forward, cam->forward, 0 /* no material */);
  P->c2 = pp->n_pt > 0.0f ? mis_sq(pp->n_lt / (pp->n_pt * m * (float)IBPT_MIS_PT_STRATA)) : 0.0f;
  P->p_lens = mis_lens_pdf(cam);
  P->p01 = mis_camera_pdf_proj(cam, P->ray.d);
  P->cos_cam = v3_dot(P->ray.d, cam->forward);
  P->radiance = v3_splat(0.0f);
  P->beta = v3_splat(1.0f);
  P->s_float = 0.0f;
  P->s0 = 0.0f;
  P->prev_pdf = 0.0f;
  P->prev_delta = 1;
  mis_vertex_t pv0 = {0};
  P->pv = pv0;
  P->pv.p = lens;
  P->m = 1;
}

/*
 * One bounce of path P: traces segment m (closest hit), adds VI at x_m
 * (or the environment when the segment escapes) and VE from x_m (a shadow
 * ray) to P->radiance, samples the BSDF and roulette. Returns 1 while the
 * path goes on (P holds segment m + 1), 0 once it has ended (P->radiance
 * is its radiance). Adds the rays it traces to *nrays.
 */
IBPT_DEVICE_INLINE int pt_path_bounce(const scene_t *sc, const ibpt_pass_params_t *pp,
                                      pt_path_t *P, ibpt_u32 *nrays) {
  ibpt_u32 m = P->m, max_depth = pp->max_depth;
  if (m > max_depth) return 0;
  hit_t hit;
  ++*nrays;
  if (!scene_intersect(sc, P->ray, 0.0f, 3.0e38f, 0, &hit)) {
    /* Implicit view path (VI) to the environment (k = m). */
    if (sc->h->env.type != IBPT_ENV_NONE)
      P->radiance = v3_add(P->radiance, pt_env_hit(sc, P->cos_cam, P->ray.d, m, &P->pv, P->s0,
                                                   P->s_float, P->p01, P->p_lens, P->prev_delta,
                                                   P->c2, pp->n_pt, P->beta));
    return 0;
  }
  surface_t s = surface_at(sc, P->ray, &hit);
  /* Directions and distances between the vertices themselves (rays
   * start lifted off surfaces), so that both passes and the densities
   * agree on every path. */
  vec3 dp = v3_sub(s.p, P->pv.p);
  float dist2 = v3_dot(dp, dp);
  vec3 wo = dist2 > 0.0f ? v3_scale(dp, -1.0f / ibpt_sqrt(dist2)) : v3_neg(P->ray.d);
  float cos_in = ibpt_fabs(v3_dot(s.ng, wo)); /* |cos| at x_m toward x_{m-1} */
  MIS_RECORD_VERTEX(0, (int)m, s.p, s.ng, s.ns, &s.mat);
  if (m == 1) {
    P->s0 = dist2 / (P->p01 * P->cos_cam * cos_in);
  } else {
    /* The segment x_{m-1} -> x_m is known: fold x_{m-1} into S. */
    float pf;
    float ratio = mis_segment_ratio(&P->pv, s.p, &P->prev_pdf, &pf);
    if (m == 2)
      P->s_float = mis_first_float(P->pv.delta, P->s0, pf, ratio, P->p_lens * P->p01);
    else
      P->s_float = mis_cap(P->s_float * mis_sq(ratio));
  }
  float c2 = P->c2, p_lens = P->p_lens, p01 = P->p01, s0 = P->s0, s_float = P->s_float;

  /* Implicit view path (VI): x_m happens to lie on a light (k = m). */
  if (s.light != IBPT_NO_INDEX) {
    vec3 le = light_emission(sc, s.light, s.ng, wo, hit.u, hit.v);
    if (!v3_is_black(le)) {
      float pl = light_pdf_area(sc, s.light, hit.u, hit.v);
      float r_ve = P->prev_delta ? 0.0f : pl * dist2 / (P->prev_pdf * cos_in);
      float r_l2;
      float pe = light_area_emit_pdf(sc, s.light);
      if (m == 1) /* LE (light point to lens; mis_direct_le) and LI (emission hits the lens) */
        r_l2 = (mis_direct_le(sc, s.light, pp->n_pt) ? mis_sq(pl * s0) : 0.0f) +
               (p_lens > 0.0f ? mis_sq(pl * pe / (p_lens * p01)) : 0.0f);
      else
        r_l2 = s_float * mis_sq(pl * pe);
      float w = mis_weight(mis_sq(r_ve) + c2 * r_l2);
      MIS_RECORD_WEIGHT(MIS_VI, (int)m, s.p, s.ng, s.light, w);
      if (MIS_KEEP(MIS_VI)) P->radiance = v3_add(P->radiance, v3_scale(v3_mul(P->beta, le), w));
    }
  }
  if (m == max_depth) return 0;

  const ibpt_material_t *mat = &s.mat;
  /* The draws in their fixed order: the light's three here, the BSDF's
   * three and roulette's after the connection (nothing draws between),
   * so that they are not live through its shadow ray. */
  rng_t *rng = &P->rng;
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
      c = v3_mul(P->beta, c);
      ++*nrays;
      if (ls.infinite ? scene_unoccluded(sc, s.p, s.ng, wi)
                      : scene_visible(sc, s.p, s.ng, ls.p, ls.n)) {
        MIS_RECORD_WEIGHT(MIS_VE, (int)m + 1, ls.infinite ? wi : ls.p, ls.n, ls.light, w);
        if (MIS_KEEP(MIS_VE)) P->radiance = v3_add(P->radiance, c);
      }
    }
  }

  float ub0 = rng_next(rng), ub1 = rng_next(rng), ub2 = rng_next(rng);
  float urr = rng_next(rng);
  bsdf_sample_t bs;
  if (!bsdf_sample(mat, s.ns, s.ng, wo, ub0, ub1, ub2, 1, &bs)) return 0;
  P->pv = mis_vertex(mat, &s, wo, cos_in, &bs);
  P->beta = v3_mul(P->beta, bs.weight);
  P->prev_delta = bs.delta;
  if (m >= pp->rr_depth) {
    float q = ibpt_fmin(RR_MAX_SURVIVAL, v3_max_component(P->beta));
    if (!(urr < q)) return 0;
    P->beta = v3_scale(P->beta, 1.0f / q);
  }
  P->ray = surface_spawn(sc, s.p, s.ng, bs.wi);
  P->m = m + 1;
  return 1;
}

/* Radiance of one camera path through pixel `pixel` of multiplier `m`
 * (pt_path_start), traced to its end; adds the rays it traces to *nrays. */
IBPT_DEVICE vec3 pt_trace_path(const scene_t *sc, const ibpt_pass_params_t *pp, ibpt_u32 pixel,
                               float m, rng_t *rng, ibpt_u32 *nrays) {
  pt_path_t P;
  pt_path_start(sc, pp, pixel, m, *rng, &P);
  while (pt_path_bounce(sc, pp, &P, nrays)) {
  }
  *rng = P.rng;
  return P.radiance;
}

#endif
