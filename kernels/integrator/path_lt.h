/*
 * The LT pass: a path from a light (chosen in proportion to power; an
 * area light's point by area and direction cosine-weighted, a point
 * light's direction uniform, a spot's uniform in its cone, a light at
 * infinity's direction by luminance and origin on the disk of the
 * bounding sphere; light.h), a BSDF-sampled walk carrying
 * importance with the adjoint shading-normal correction, an explicit
 * connection to a random lens point at every non-specular vertex (LE,
 * splatted to the pixel it lands on), and lens hits by chance when the
 * aperture is finite (LI). Weights come from the one float T (mis.h).
 * Each splat is divided by the W*H light paths of a pass.
 */
#ifndef IBPT_INTEGRATOR_PATH_LT_H
#define IBPT_INTEGRATOR_PATH_LT_H

#include "../film/film.h"
#include "path_pt.h"

/* Where a lens-bound ray crosses the lens disk (the plane through the
 * camera origin facing `forward`, radius r), at distance t < tmax. */
IBPT_DEVICE int lt_hit_lens(const camera_t *c, ray_t r, float tmax, float *t_out) {
  float denom = v3_dot(r.d, c->forward);
  if (denom >= 0.0f) return 0; /* the lens is hit from the scene side only */
  float t = v3_dot(v3_sub(c->origin, r.o), c->forward) / denom;
  if (!(t > 0.0f && t < tmax)) return 0;
  vec3 q = v3_sub(v3_madd(r.o, r.d, t), c->origin);
  if (v3_dot(q, q) > c->radius * c->radius) return 0;
  *t_out = t;
  return 1;
}

/*
 * The factor m(p)^2 by which a splat at film point (fx, fy), inside the
 * film, scales the squared count ratio of its view strategies: pixel p
 * takes m(p) PT paths per PT sample (pmap, used when pt_boost > 1), so
 * the PT density of a path through it counts m(p) times.
 */
IBPT_DEVICE float lt_pixel_count2(const ibpt_pass_params_t *pp, IBPT_GLOBAL const ibpt_u8 *pmap,
                                  float fx, float fy) {
  ibpt_u32 pixel = (ibpt_u32)fy * pp->width + (ibpt_u32)fx;
  MIS_RECORD_PIXEL(pixel);
  if (pp->pt_boost <= 1u) return 1.0f;
  float m = (float)pmap[pixel];
  return m * m;
}

/*
 * One light path between two bounces: what the bounce loop carries from
 * v_n to v_{n+1} (see pt_path_t: lt_path_start, then lt_path_bounce until
 * it returns 0, the same draws and float operations per path whether a
 * kernel regenerates paths or traces each to its end).
 */
typedef struct {
  rng_t rng;
  ray_t ray; /* the ray leaving v_n */
  vec3 beta;
  /* v_n, waiting for the vertex its ray reaches; pv.p is v_n from n = 0
   * on (the light point first): rays start lifted off it, distances do
   * not. */
  mis_vertex_t pv;
  vec3 l_n;         /* the light sample's normal (ls.n) */
  float l_pdf, l_emit;
  ibpt_u32 light;
  int l_delta, l_infinite;
  /* Russian roulette compares the throughput with the one the path
   * started with (it carries power, not a fraction in [0, 1]). */
  float beta_scale;
  float t_float;    /* T_{n-1} while the ray leaves v_n, n >= 2 */
  float t0;         /* 1 / (p<-(v0, v1) G(v0, v1)) */
  /* pLight p<-(v0, v1); 0 for delta lights, which no view path hits. */
  float end_scale;
  float c2;         /* squared count ratio (n_PT / n_LT)^2 */
  float p_lens;
  ibpt_u32 n;       /* the ray leaves v_n; n = 0 is the light */
} lt_path_t;

/* 1 / (W*H): a splat's share, a pass being W*H light paths. */
IBPT_DEVICE float lt_inv_paths(const ibpt_pass_params_t *pp) {
  return 1.0f / ((float)pp->width * (float)pp->height);
}

/* Starts the light path of draws `rng`: samples the light and its ray,
 * and splats the path of one segment (LE, k = 1: the light point itself
 * connected to a lens point, with its shadow ray; where mis_direct_le
 * keeps it) into `film`. Returns 0
 * when no path leaves the light (nothing to bounce). The camera is read
 * where a connection or a lens hit needs it, not carried through the path
 * (registers, issue 11). */
IBPT_DEVICE_INLINE int lt_path_start(const scene_t *sc, const ibpt_pass_params_t *pp,
                                     IBPT_GLOBAL const ibpt_u8 *pmap, rng_t rng,
                                     IBPT_GLOBAL float *film, lt_path_t *P, ibpt_u32 *nrays) {
  P->rng = rng;
  rng_t *r = &P->rng;
  float ul0 = rng_next(r), ul1 = rng_next(r), ul2 = rng_next(r);
  float ud0 = rng_next(r), ud1 = rng_next(r);
  light_sample_t ls;
  if (!light_sample_emit(sc, ul0, ul1, ul2, ud0, ud1, &ls)) return 0;
  /* A light at infinity is recorded by its direction (toward it). */
  MIS_RECORD_VERTEX(1, 0, ls.infinite ? v3_neg(ls.w) : ls.p, ls.n, ls.n, 0 /* no material */);
  vec3 wl = ls.w;

  /* Squared count ratio (n_PT / n_LT)^2 of the view strategies. */
  float c2 = pp->n_lt > 0.0f ? mis_sq(pp->n_pt * (float)IBPT_MIS_PT_STRATA / pp->n_lt) : 0.0f;
  camera_t lcam = camera_load(sc);
  float p_lens = mis_lens_pdf(&lcam);
  P->c2 = c2;
  P->p_lens = p_lens;
  /* What leaves along the ray over both densities: for an area light,
   * emitted power per unit projected solid angle over the pdfs. */
  P->beta = v3_scale(ls.le, 1.0f / (ls.pdf * ls.emit));
  P->beta_scale = 1.0f / v3_max_component(P->beta);
  P->t_float = 0.0f;
  P->t0 = 0.0f;
  P->end_scale = ls.delta ? 0.0f : ls.pdf * ls.emit;
  P->l_n = ls.n;
  P->l_pdf = ls.pdf;
  P->l_emit = ls.emit;
  P->light = ls.light;
  P->l_delta = ls.delta;
  P->l_infinite = ls.infinite;
  mis_vertex_t pv0 = {0};
  P->pv = pv0;
  P->pv.p = ls.p;
  P->n = 0;
  if (ls.infinite) {
    /* The disk lies outside the scene: no lift. */
    P->ray.o = ls.p;
    P->ray.d = wl;
  } else {
    P->ray = surface_spawn(sc, ls.p, ls.n, wl);
  }

  /* Explicit light path of one segment (LE, k = 1): the light point itself
   * connected to a lens point, the only way light tracing sees a light
   * directly through a pinhole. Delta lights are not seen directly (their
   * image would be a Dirac on the film, which view paths cannot make;
   * Blender does not show them either), so they have no paths of one
   * segment at all. */
  if (!ls.delta) {
    const camera_t *cam = &lcam;
    float uq0 = rng_next(r), uq1 = rng_next(r);
    vec3 x0 = camera_sample_lens(cam, uq0, uq1);
    vec3 to_scene, le = ls.le;
    float d2 = 1.0f, cos_l = 1.0f, emit = ls.emit;
    if (ls.infinite) {
      to_scene = v3_neg(wl);
    } else {
      vec3 d = v3_sub(ls.p, x0);
      d2 = v3_dot(d, d);
      to_scene = v3_scale(d, 1.0f / ibpt_sqrt(d2));
      le = light_eval_finite(sc, ls.light, ls.n, ls.rad, v3_neg(to_scene), &emit, &cos_l);
    }
    float fx, fy;
    /* A light left to VI (mis_direct_le) is culled as if seen from its
     * back: no ray, no splat; the lens point's draws stay, so the rest of
     * the path is the same (a select, not a branch: as a branch it cost
     * nvptx a second traversal stack, 608 B). */
    cos_l = mis_direct_le(sc, ls.light, pp->n_pt) ? cos_l : 0.0f;
    if (d2 > 0.0f && cos_l > 0.0f && !v3_is_black(le) &&
        camera_film_coords(cam, x0, to_scene, &fx, &fy) &&
        (++*nrays, ls.infinite ? scene_unoccluded(sc, x0, cam->forward, to_scene)
                               : scene_visible(sc, ls.p, ls.n, x0, cam->forward))) {
      float cos0 = v3_dot(to_scene, cam->forward);
      float gl = cos_l / d2;
      float g = cos0 * gl; /* G(x0, x1), x1 on the light */
      float r_vi = mis_camera_pdf_proj(cam, to_scene) * g / ls.pdf;
      float r_li = p_lens > 0.0f ? emit * g / p_lens : 0.0f;
      float w = mis_weight(mis_sq(r_li) + c2 * lt_pixel_count2(pp, pmap, fx, fy) * mis_sq(r_vi));
      MIS_RECORD_WEIGHT(MIS_LE, 1, x0, cam->forward, ls.light, w);
      float scale = gl / (ls.pdf * camera_pixel_area(cam) * cos0 * cos0 * cos0) * w *
                    lt_inv_paths(pp);
      if (MIS_KEEP(MIS_LE)) film_splat(film, pp->width, fx, fy, v3_scale(le, scale));
    }
  }
  return 1;
}

/*
 * One bounce of light path P: traces the ray leaving v_n (closest hit),
 * splats a lens hit (LI), and at v_{n+1} the lens connection (LE, a
 * shadow ray), then samples the BSDF and roulette. Returns 1 while the
 * path goes on (P's ray leaves v_{n+1}), 0 once it has ended. Adds the
 * rays it traces to *nrays.
 */
IBPT_DEVICE_INLINE int lt_path_bounce(const scene_t *sc, const ibpt_pass_params_t *pp,
                                      IBPT_GLOBAL const ibpt_u8 *pmap, IBPT_GLOBAL float *film,
                                      lt_path_t *P, ibpt_u32 *nrays) {
  ibpt_u32 n = P->n, max_depth = pp->max_depth;
  float c2 = P->c2, p_lens = P->p_lens;
  camera_t lcam;
  hit_t hit;
  ++*nrays;
  int got = scene_intersect(sc, P->ray, 0.0f, 3.0e38f, 0, &hit);

  /* Implicit light path (LI): the ray hits the lens (k = n + 1). */
  float tl;
  /* Delta lights have no paths of one segment (see above). */
  if (p_lens > 0.0f && n + 1 <= max_depth && !(n == 0 && P->l_delta) &&
      lt_hit_lens((lcam = camera_load(sc), &lcam), P->ray, got ? hit.t : 3.0e38f, &tl)) {
    const camera_t *cam = &lcam;
    vec3 x0 = v3_madd(P->ray.o, P->ray.d, tl);
    vec3 dl = v3_sub(x0, P->pv.p);
    float dl2 = v3_dot(dl, dl);
    vec3 to_scene =
        n == 0 && P->l_infinite ? v3_neg(P->ray.d) : v3_scale(dl, -1.0f / ibpt_sqrt(dl2));
    float fx, fy;
    if (camera_film_coords(cam, x0, to_scene, &fx, &fy)) {
      float cos0 = v3_dot(to_scene, cam->forward);
      float p01 = mis_camera_pdf_proj(cam, to_scene);
      float r_le, r_v2;
      if (n == 0) {
        /* G(x0, x1), x1 on the (area) light: cos0 alone at infinity. */
        float g = P->l_infinite
                      ? cos0
                      : cos0 * light_area_cos(sc, P->light, P->l_n, v3_neg(to_scene)) / dl2;
        r_le = mis_direct_le(sc, P->light, pp->n_pt) ? p_lens / (P->l_emit * g) : 0.0f;
        r_v2 = mis_sq(p_lens * p01 / (P->l_pdf * P->l_emit));
      } else {
        float pdf_sa, pf;
        float ratio = mis_segment_ratio(&P->pv, x0, &pdf_sa, &pf);
        float t_n = n == 1 ? mis_first_float(P->pv.delta, P->t0, pf, ratio, P->end_scale)
                           : mis_cap(P->t_float * mis_sq(ratio));
        float a0 = pdf_sa * cos0 / dl2; /* area density of x0 from v_n */
        r_le = P->pv.delta ? 0.0f : p_lens / a0;
        r_v2 = t_n * mis_sq(p01 * p_lens);
      }
      float w = mis_weight(mis_sq(r_le) + c2 * lt_pixel_count2(pp, pmap, fx, fy) * r_v2);
      MIS_RECORD_WEIGHT(MIS_LI, (int)n + 1, x0, cam->forward, P->light, w);
      /* We = 1 / (pi r^2 A_pix cos^4) for film points in the pixel. */
      float we = p_lens / (camera_pixel_area(cam) * cos0 * cos0 * cos0 * cos0);
      if (MIS_KEEP(MIS_LI))
        film_splat(film, pp->width, fx, fy, v3_scale(P->beta, we * w * lt_inv_paths(pp)));
    }
  }
  if (!got) return 0;
  /* v_{n+1} is useful only while a path through it fits max_depth. */
  if (n + 2 > max_depth) return 0;
  surface_t s = surface_at(sc, P->ray, &hit);
  /* Directions and distances between the vertices themselves, as in
   * the PT pass. */
  vec3 dp = v3_sub(s.p, P->pv.p);
  float dist2 = v3_dot(dp, dp);
  vec3 w_l = dist2 > 0.0f && !(n == 0 && P->l_infinite) ? v3_scale(dp, -1.0f / ibpt_sqrt(dist2))
                                                         : v3_neg(P->ray.d);
  float cos_in = ibpt_fabs(v3_dot(s.ng, w_l));
  MIS_RECORD_VERTEX(1, (int)n + 1, s.p, s.ng, s.ns, &s.mat);
  if (n == 0) {
    if (P->l_infinite) {
      P->t0 = 1.0f / (P->l_emit * cos_in);
    } else {
      float cos_light = scene_lights(sc)[P->light].type == IBPT_LIGHT_AREA
                            ? light_area_cos(sc, P->light, P->l_n, v3_neg(w_l))
                            : 1.0f;
      P->t0 = dist2 / (P->l_emit * cos_light * cos_in);
    }
  } else {
    /* The segment v_n -> v_{n+1} is known: fold v_n into T. */
    float pdf_sa, pf;
    float ratio = mis_segment_ratio(&P->pv, s.p, &pdf_sa, &pf);
    P->t_float = n == 1 ? mis_first_float(P->pv.delta, P->t0, pf, ratio, P->end_scale)
                        : mis_cap(P->t_float * mis_sq(ratio));
  }
  float t0 = P->t0, t_float = P->t_float, end_scale = P->end_scale;
  const ibpt_material_t *mat = &s.mat;
  int delta = bsdf_is_delta(mat);
  /* The draws in their fixed order: the lens point's two here, the
   * BSDF's three and roulette's after the connection (nothing draws
   * between), so that they are not live through its shadow ray. */
  rng_t *rng = &P->rng;
  float ulens0 = rng_next(rng), ulens1 = rng_next(rng);

  /* Explicit light path (LE): connect v = v_{n+1} to a lens point. */
  if (!delta) {
    lcam = camera_load(sc);
    const camera_t *cam = &lcam;
    vec3 x0 = camera_sample_lens(cam, ulens0, ulens1);
    vec3 d = v3_sub(s.p, x0);
    float d2 = v3_dot(d, d);
    vec3 to_scene = v3_scale(d, 1.0f / ibpt_sqrt(d2));
    vec3 w_c = v3_neg(to_scene);
    float fx, fy;
    if (d2 > 0.0f && camera_film_coords(cam, x0, to_scene, &fx, &fy)) {
      film_prefetch(film, pp->width, fx, fy);
      float pf, pf_rev;
      /* wo toward the camera, wi toward the light: pf = p->(v, v_prev)
       * (solid angle), pf_rev = density of sampling toward the lens. */
      vec3 f = bsdf_eval(mat, s.ns, s.ng, w_c, w_l, &pf, &pf_rev);
      if (!v3_is_black(f)) {
        /* The splat first, the shadow ray last: only the splat and the
         * ray's ends stay live through the traversal. */
        float cos0 = v3_dot(to_scene, cam->forward);
        float cos_v = ibpt_fabs(v3_dot(s.ng, w_c));
        float p01 = mis_camera_pdf_proj(cam, to_scene);
        float g = cos0 * cos_v / d2; /* G(x0, v) */
        float p_fwd = mis_proj(pf, cos_in); /* p->(v, v_prev) */
        float r_v2;
        if (n == 0)
          r_v2 = mis_sq(p01 * g) *
                 (mis_sq(t0) + (end_scale > 0.0f ? mis_sq(p_fwd / end_scale) : 0.0f));
        else
          r_v2 = t_float * mis_sq(p_fwd * p01 * g);
        float r_li = p_lens > 0.0f ? pf_rev * cos0 / (d2 * p_lens) : 0.0f;
        float w = mis_weight(mis_sq(r_li) + c2 * lt_pixel_count2(pp, pmap, fx, fy) * r_v2);
        /* beta f |w_l.ns| |w_c.ng| / |w_l.ng| * We G / p_lens, the lens
         * area cancelling: 1 / (d^2 A_pix cos0^3). */
        float adj = ibpt_fabs(v3_dot(w_l, s.ns)) * cos_v / cos_in;
        float scale = adj / (d2 * camera_pixel_area(cam) * cos0 * cos0 * cos0) * w *
                      lt_inv_paths(pp);
        vec3 splat = v3_scale(v3_mul(P->beta, f), scale);
        ++*nrays;
        if (scene_visible(sc, s.p, s.ng, x0, cam->forward)) {
          MIS_RECORD_WEIGHT(MIS_LE, (int)n + 2, x0, cam->forward, P->light, w);
          if (MIS_KEEP(MIS_LE)) film_splat(film, pp->width, fx, fy, splat);
        }
      }
    }
  }

  float ub0 = rng_next(rng), ub1 = rng_next(rng), ub2 = rng_next(rng);
  float urr = rng_next(rng);
  bsdf_sample_t bs;
  if (!bsdf_sample(mat, s.ns, s.ng, w_l, ub0, ub1, ub2, 0, &bs)) return 0;
  float cos_next = ibpt_fabs(v3_dot(s.ng, bs.wi));
  P->pv = mis_vertex(mat, &s, w_l, cos_in, &bs);
  /* Adjoint BSDF with shading normals (Veach 1997, 5.3). */
  float corr = cos_next > 0.0f && cos_in > 0.0f
                   ? ibpt_fabs(v3_dot(w_l, s.ns)) * cos_next /
                         (cos_in * ibpt_fabs(v3_dot(bs.wi, s.ns)))
                   : 0.0f;
  P->beta = v3_scale(v3_mul(P->beta, bs.weight), corr);
  if (n + 1 >= pp->rr_depth) {
    float q = ibpt_fmin(RR_MAX_SURVIVAL, v3_max_component(P->beta) * P->beta_scale);
    if (!(urr < q)) return 0;
    P->beta = v3_scale(P->beta, 1.0f / q);
  }
  P->ray = surface_spawn(sc, s.p, s.ng, bs.wi);
  P->n = n + 1;
  return 1;
}

/* Traces one light path to its end and splats its contributions into
 * `film`; the weights of a splat count the PT multiplier of its pixel
 * (pmap, see lt_pixel_count2); adds the rays it traces to *nrays. */
IBPT_DEVICE void lt_trace_path(const scene_t *sc, const ibpt_pass_params_t *pp,
                               IBPT_GLOBAL const ibpt_u8 *pmap, rng_t *rng,
                               IBPT_GLOBAL float *film, ibpt_u32 *nrays) {
  lt_path_t P;
  if (lt_path_start(sc, pp, pmap, *rng, film, &P, nrays))
    while (lt_path_bounce(sc, pp, pmap, film, &P, nrays)) {
    }
  *rng = P.rng;
}

#endif
