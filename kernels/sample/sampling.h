/*
 * Warping uniform numbers onto disks, hemispheres and spheres, with the
 * densities each warp produces.
 */
#ifndef IBPT_SAMPLE_SAMPLING_H
#define IBPT_SAMPLE_SAMPLING_H

#include "../util/math.h"

/* sin t and cos t for |t| <= pi/4, by the minimax polynomials of
 * Cephes' sinf/cosf (within 2 ulp there). The library's sin and cos
 * call a general argument reduction first (PoCL: __pocl_argReductionS,
 * 7-8% of both passes' time on cornell-glass), which the concentric map
 * never needs: its angle is an octant's, known from its branch. */
IBPT_DEVICE void sample_sincos_octant(float t, float *s, float *c) {
  float z = t * t;
  *s = t + t * z * (-1.6666654611e-1f + z * (8.3321608736e-3f + z * -1.9515295891e-4f));
  *c = 1.0f - 0.5f * z +
       z * z * (4.166664568298827e-2f + z * (-1.388731625493765e-3f + z * 2.443315711809948e-5f));
}

/* Concentric map of [0,1)^2 onto the unit disk (Shirley and Chiu 1997);
 * uniform by area, density 1/pi. The angle is phi = (pi/4)(b/a) in the
 * first branch and pi/2 - (pi/4)(a/b) in the second, so both need sin
 * and cos only within an octant (cos(pi/2 - t) = sin t). */
IBPT_DEVICE vec3 sample_disk_concentric(float u1, float u2) {
  float a = 2.0f * u1 - 1.0f, b = 2.0f * u2 - 1.0f;
  if (a == 0.0f && b == 0.0f) return v3(0.0f, 0.0f, 0.0f);
  int first = a * a > b * b;
  float r = first ? a : b;
  float st, ct;
  sample_sincos_octant((IBPT_PI / 4.0f) * (first ? b / a : a / b), &st, &ct);
  return first ? v3(r * ct, r * st, 0.0f) : v3(r * st, r * ct, 0.0f);
}

/* Cosine-weighted direction about +z; density cos(theta)/pi per solid
 * angle. */
IBPT_DEVICE vec3 sample_cosine_hemisphere(float u1, float u2) {
  vec3 d = sample_disk_concentric(u1, u2);
  float z = ibpt_sqrt(ibpt_fmax(0.0f, 1.0f - d.x * d.x - d.y * d.y));
  return v3(d.x, d.y, z);
}

/* Uniform direction on the unit sphere; density 1/(4 pi). */
IBPT_DEVICE vec3 sample_uniform_sphere(float u1, float u2) {
  float z = 1.0f - 2.0f * u1;
  float r = ibpt_sqrt(ibpt_fmax(0.0f, 1.0f - z * z));
  float phi = 2.0f * IBPT_PI * u2;
  return v3(r * ibpt_cos(phi), r * ibpt_sin(phi), z);
}

/* Uniform point on a triangle as barycentrics (b1, b2); density 1/area. */
IBPT_DEVICE void sample_triangle(float u1, float u2, float *b1, float *b2) {
  float su = ibpt_sqrt(u1);
  *b1 = 1.0f - su;
  *b2 = u2 * su;
}

/* The power heuristic with exponent 2, from squared pdf ratios. */
IBPT_DEVICE float mis_power(float pdf_this, float pdf_other) {
  float a = pdf_this * pdf_this, b = pdf_other * pdf_other;
  return a + b > 0.0f ? a / (a + b) : 0.0f;
}

#endif
