/*
 * Which area lights keep the LT pass's path of one segment (issue 11
 * item 7): the light point connected straight to a lens point (LE of
 * k = 1, one shadow ray and a splat per light path). Beside a PT pass the
 * same paths are the camera rays that hit the light (VI of k = 1); the
 * power heuristic weighs the two by their densities, which for a light
 * smaller than the film favour LE (pVI / pLE is the light's share of the
 * film), but the densities do not see that VI is noise-free inside the
 * light's image (a constant radiance over the whole pixel) and noisy only
 * along its edges, while LE's splats are a Poisson count in every pixel.
 * So, per light, in units of L^2 / n summed over the light's pixels, at
 * the weights' counts n_PT = n_LT (no PT multiplier map):
 *
 *   LE's variance   V_LE = A / (W H p_sel) * integral of J^2 dA,
 *   VI's variance   V_VI = E / 6,
 *
 * with J the pixels per unit light area (W H cos_l / (4 tw th d^2
 * cos0^3) from the lens centre; 0 behind the light, behind the camera
 * or off the film), A the light's area, p_sel its choice probability,
 * E the length in pixels of its image's edges (a pixel crossed by an
 * edge at coverage c has variance c (1 - c), 1/6 on average). With both
 * strategies weighted, the light's pixels have variance
 * (V_LE + r^4 V_VI) / (1 + r^2)^2 at the mean density ratio r = pVI/pLE;
 * that is no lower than VI's alone, V_VI, where
 *
 *   V_LE >= V_VI (1 + 2 r^2):
 *
 * (or where r >= DIRECT_R_MIN: LE's weight is then about 1% and its gain
 * at most 2 / r^2), there LE is dropped from both passes
 * (IBPT_LIGHT_FLAG_NO_DIRECT_LE):
 * one ray and one splat less per light path of that light, and the
 * light's pixels no noisier at equal samples. Any choice keeps the image
 * unbiased, as both passes read the same flag (mis_direct_le); the rule
 * only chooses where the ray is worth its cost. An edge that a light's
 * triangle shares with another untextured light triangle of the same
 * radiance and facing is no edge of the image (a mesh lamp's interior);
 * textured emitters keep LE (their radiance varies within a pixel, which
 * VI does not resolve for free). On cornell-glass (a 44 x 8 pixel lamp
 * at 256 x 256) V_LE is about a tenth of V_VI: LE stays.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

/* Sub-triangles per light triangle (8 x 8) and points per edge of the
 * rule's integrals: a decision, not an estimator, so a coarse grid does;
 * 64 + 48 projections per light. */
#define DIRECT_GRID 8
#define DIRECT_EDGE_STEPS 16
/* Sphere lights: cells in cos(theta) and phi, of equal area. */
#define DIRECT_SPHERE_RINGS 16
#define DIRECT_SPHERE_SECTORS 32
/* Beyond this many area lights the rule is skipped (every light keeps
 * LE, the rule of old): its edge table is 32 bytes per triangle edge
 * (24 MiB here) and its time a few microseconds per light (112
 * projections). */
#define DIRECT_MAX_LIGHTS (1u << 18)
/* Where VI's density is this many times LE's (LE's weight about 1%),
 * LE lowers the light's variance by 2 / r^2 at the most (2%), not worth
 * a ray per light path, even where the variance test above keeps it. */
#define DIRECT_R_MIN 10.0
/* Triangles that may share one edge for it to be interior (see below). */
#define DIRECT_EDGE_FAN 4u

typedef struct {
  double o[3], f[3], r[3], u[3];
  double tw, th, kpix; /* half film extents at unit distance; pixels per unit film area */
  double w, h;
} direct_cam_t;

static double dot3d(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* e1 x e2 of triangle t, the side a one-sided light emits to. */
static void direct_normal(const ibpt_triangle_t *t, double *n) {
  n[0] = (double)t->e1[1] * t->e2[2] - (double)t->e1[2] * t->e2[1];
  n[1] = (double)t->e1[2] * t->e2[0] - (double)t->e1[0] * t->e2[2];
  n[2] = (double)t->e1[0] * t->e2[1] - (double)t->e1[1] * t->e2[0];
}

/* Film position in pixels of point p (1), or 0 behind the camera. */
static int direct_project(const direct_cam_t *c, const double *p, double *px, double *py, double *dz,
                          double *dist2) {
  double d[3] = {p[0] - c->o[0], p[1] - c->o[1], p[2] - c->o[2]};
  double z = dot3d(d, c->f);
  if (!(z > 0)) return 0;
  *px = (dot3d(d, c->r) / z / c->tw + 1.0) * 0.5 * c->w;
  *py = (dot3d(d, c->u) / z / c->th + 1.0) * 0.5 * c->h;
  *dz = z;
  *dist2 = dot3d(d, d);
  return 1;
}

static int direct_in_film(const direct_cam_t *c, double px, double py) {
  return px >= 0 && px <= c->w && py >= 0 && py <= c->h;
}

/* J: pixels per unit light area at p of normal n (unit), 0 where the
 * light does not show there (see the top). */
static double direct_jacobian(const direct_cam_t *c, const double *p, const double *n, int two_sided) {
  double px, py, z, d2;
  if (!direct_project(c, p, &px, &py, &z, &d2) || !direct_in_film(c, px, py)) return 0;
  double dist = sqrt(d2);
  double cos_l = -((p[0] - c->o[0]) * n[0] + (p[1] - c->o[1]) * n[1] + (p[2] - c->o[2]) * n[2]) / dist;
  if (two_sided) cos_l = fabs(cos_l);
  if (!(cos_l > 0)) return 0;
  double cos0 = z / dist;
  return c->kpix * cos_l / (d2 * cos0 * cos0 * cos0);
}

/* Length in pixels of the part of segment a-b that lies in the film. */
static double direct_edge_pixels(const direct_cam_t *c, const double *a, const double *b) {
  double len = 0, qx = 0, qy = 0;
  int have = 0;
  for (int i = 0; i <= DIRECT_EDGE_STEPS; i++) {
    double t = (double)i / DIRECT_EDGE_STEPS, p[3], px, py, z, d2;
    for (int k = 0; k < 3; k++) p[k] = a[k] + t * (b[k] - a[k]);
    int ok = direct_project(c, p, &px, &py, &z, &d2);
    if (ok && have && direct_in_film(c, 0.5 * (px + qx), 0.5 * (py + qy)))
      len += sqrt((px - qx) * (px - qx) + (py - qy) * (py - qy));
    have = ok;
    qx = px;
    qy = py;
  }
  return len;
}

/* One triangle edge in the table that finds the shared ones. */
typedef struct {
  float a[3], b[3]; /* its ends, the smaller first */
  uint32_t light;
  int16_t facing; /* +1 or -1: the side of the triangle the lens centre is on */
  uint16_t edge;  /* 0, 1, 2: from vertex edge to vertex edge + 1 */
} direct_edge_t;

static int cmp_edge(const void *pa, const void *pb) {
  const direct_edge_t *x = pa, *y = pb;
  int c = memcmp(x->a, y->a, sizeof(x->a)); /* a total order; only equality matters */
  if (c == 0) c = memcmp(x->b, y->b, sizeof(x->b));
  if (c == 0) c = x->light < y->light ? -1 : x->light > y->light;
  return c;
}

/* Whether two lights' radiance is continuous across a shared edge. */
static int direct_same(const ibpt_light_t *x, const ibpt_light_t *y, int fx, int fy) {
  return memcmp(x->emission, y->emission, sizeof(x->emission)) == 0 && x->flags == y->flags &&
         fx == fy;
}

int ibpt_scene_direct_le_rule(ibpt_light_t *lights, uint32_t narea, const ibpt_triangle_t *tris,
                              const ibpt_sphere_t *spheres, const ibpt_camera_t *cam) {
  if (narea == 0 || narea > DIRECT_MAX_LIGHTS) return 0;
  direct_cam_t c;
  for (int k = 0; k < 3; k++) {
    c.o[k] = cam->origin[k];
    c.f[k] = cam->forward[k];
    c.r[k] = cam->right[k];
    c.u[k] = cam->up[k];
  }
  c.tw = cam->tan_half_w;
  c.th = cam->tan_half_h;
  c.w = cam->width;
  c.h = cam->height;
  c.kpix = c.w * c.h / (4.0 * c.tw * c.th);
  if (!(c.kpix > 0) || !isfinite(c.kpix)) return 0;

  /* The edges of untextured triangle lights, sorted so that shared ones
   * lie side by side. */
  direct_edge_t *edges = malloc(sizeof(*edges) * 3u * narea);
  uint8_t *shared = calloc(3u * (size_t)narea, 1); /* per light and edge */
  if (!edges || !shared) {
    free(edges);
    free(shared);
    return IBPT_ENOMEM;
  }
  size_t ne = 0;
  for (uint32_t i = 0; i < narea; i++) {
    const ibpt_light_t *l = &lights[i];
    if ((l->prim & IBPT_PRIM_SPHERE_BIT) || l->cells >= 2) continue;
    const ibpt_triangle_t *t = &tris[l->prim];
    float v[3][3];
    double n[3], d[3];
    for (int k = 0; k < 3; k++) {
      v[0][k] = t->v0[k];
      v[1][k] = t->v0[k] + t->e1[k];
      v[2][k] = t->v0[k] + t->e2[k];
      d[k] = c.o[k] - t->v0[k];
    }
    direct_normal(t, n);
    int16_t facing = dot3d(n, d) >= 0 ? 1 : -1;
    for (int e = 0; e < 3; e++) {
      direct_edge_t *x = &edges[ne++];
      const float *p = v[e], *q = v[(e + 1) % 3];
      int swap = memcmp(p, q, sizeof(v[0])) > 0;
      memcpy(x->a, swap ? q : p, sizeof(x->a));
      memcpy(x->b, swap ? p : q, sizeof(x->b));
      x->light = i;
      x->facing = facing;
      x->edge = (uint16_t)e;
    }
  }
  qsort(edges, ne, sizeof(*edges), cmp_edge);
  for (size_t i = 0; i < ne;) {
    size_t j = i + 1;
    while (j < ne && memcmp(edges[j].a, edges[i].a, sizeof(edges[i].a)) == 0 &&
           memcmp(edges[j].b, edges[i].b, sizeof(edges[i].b)) == 0)
      j++;
    /* An edge of a surface joins two triangles; one of many more is
     * counted as an edge of the image (and bounds the pairs tried). */
    for (size_t x = i; x < j && j - i <= DIRECT_EDGE_FAN; x++)
      for (size_t y = i; y < j; y++)
        if (x != y && edges[x].light != edges[y].light &&
            direct_same(&lights[edges[x].light], &lights[edges[y].light], edges[x].facing,
                        edges[y].facing))
          shared[3u * (size_t)edges[x].light + edges[x].edge] = 1;
    i = j;
  }
  free(edges);

  for (uint32_t i = 0; i < narea; i++) {
    ibpt_light_t *l = &lights[i];
    l->flags &= ~IBPT_LIGHT_FLAG_NO_DIRECT_LE;
    if (l->cells >= 2 || !(l->pdf_select > 0) || !(l->area > 0)) continue;
    int two = (l->flags & IBPT_LIGHT_FLAG_TWO_SIDED) != 0;
    double pj = 0, qj = 0, edge = 0; /* integrals of J and J^2 dA; edges in pixels */
    if (l->prim & IBPT_PRIM_SPHERE_BIT) {
      const ibpt_sphere_t *s = &spheres[l->prim & ~IBPT_PRIM_SPHERE_BIT];
      double da = 4.0 * M_PI * (double)s->radius * s->radius /
                  (DIRECT_SPHERE_RINGS * DIRECT_SPHERE_SECTORS);
      for (int a = 0; a < DIRECT_SPHERE_RINGS; a++)
        for (int b = 0; b < DIRECT_SPHERE_SECTORS; b++) {
          double z = 1.0 - 2.0 * (a + 0.5) / DIRECT_SPHERE_RINGS;
          double rr = sqrt(fmax(0.0, 1.0 - z * z)), phi = 2.0 * M_PI * (b + 0.5) / DIRECT_SPHERE_SECTORS;
          double n[3] = {rr * cos(phi), rr * sin(phi), z}, p[3];
          for (int k = 0; k < 3; k++) p[k] = s->center[k] + s->radius * n[k];
          if (s->flip)
            for (int k = 0; k < 3; k++) n[k] = -n[k];
          double j = direct_jacobian(&c, p, n, two);
          pj += j * da;
          qj += j * j * da;
        }
      edge = 2.0 * sqrt(M_PI * pj); /* the perimeter of a disk of that area */
    } else {
      const ibpt_triangle_t *t = &tris[l->prim];
      double v0[3], e1[3], e2[3], n[3];
      for (int k = 0; k < 3; k++) v0[k] = t->v0[k], e1[k] = t->e1[k], e2[k] = t->e2[k];
      direct_normal(t, n);
      double nl = sqrt(dot3d(n, n));
      if (!(nl > 0)) continue;
      for (int k = 0; k < 3; k++) n[k] /= nl;
      double da = 0.5 * nl / (DIRECT_GRID * DIRECT_GRID);
      /* The centroids of the grid's DIRECT_GRID^2 sub-triangles. */
      for (int a = 0; a < DIRECT_GRID; a++)
        for (int b = 0; a + b < DIRECT_GRID; b++)
          for (int up = 0; up < 2; up++) {
            if (up && a + b + 1 >= DIRECT_GRID) continue;
            double off = up ? 2.0 / 3.0 : 1.0 / 3.0;
            double b1 = (a + off) / DIRECT_GRID, b2 = (b + off) / DIRECT_GRID, p[3];
            for (int k = 0; k < 3; k++) p[k] = v0[k] + b1 * e1[k] + b2 * e2[k];
            double j = direct_jacobian(&c, p, n, two);
            pj += j * da;
            qj += j * j * da;
          }
      double d[3] = {c.o[0] - v0[0], c.o[1] - v0[1], c.o[2] - v0[2]};
      if (two || dot3d(n, d) > 0)
        for (int e = 0; e < 3; e++) {
          if (shared[3u * (size_t)i + (size_t)e]) continue;
          double p[3], q[3];
          for (int k = 0; k < 3; k++) {
            double vk[3] = {v0[k], v0[k] + e1[k], v0[k] + e2[k]};
            p[k] = vk[e];
            q[k] = vk[(e + 1) % 3];
          }
          edge += direct_edge_pixels(&c, p, q);
        }
    }
    double scale = (double)l->area / (c.w * c.h * (double)l->pdf_select);
    double v_le = scale * qj;
    double r = pj > 0 ? scale * qj / pj : 0; /* the mean of pVI / pLE over the image */
    if (v_le * 6.0 >= edge * (1.0 + 2.0 * r * r) || r >= DIRECT_R_MIN)
      l->flags |= IBPT_LIGHT_FLAG_NO_DIRECT_LE;
  }
  free(shared);
  return 0;
}

int ibpt_scene_direct_le_env(ibpt_light_t *env_light, uint32_t env_type, const ibpt_camera_t *cam) {
  env_light->flags &= ~IBPT_LIGHT_FLAG_NO_DIRECT_LE;
  /* A map's density can be high where the camera looks (a small sun):
   * it keeps LE. */
  if (env_type != IBPT_ENV_CONSTANT || !(env_light->pdf_select > 0)) return 0;
  /* pVI / pLE = p->(x0, x1) cos0 / (p_sel / (4 pi)), p->(x0, x1) cos0 =
   * 1 / (A cos0^3) with A = 4 tw th, least at the film's centre. */
  double a = 4.0 * (double)cam->tan_half_w * cam->tan_half_h;
  double r = 4.0 * M_PI / (a * (double)env_light->pdf_select);
  if (a > 0 && r >= DIRECT_R_MIN) env_light->flags |= IBPT_LIGHT_FLAG_NO_DIRECT_LE;
  return 0;
}
