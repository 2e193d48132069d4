/*
 * An independent double-precision reference of the glTF PBR material's
 * opaque dielectric part ("plastic": metallic 0, transmission 0, white
 * base), written from the formulas in docs/scene-format.md rather than
 * from the kernel code: GGX D, height-correlated Smith G, Schlick's
 * Fresnel at f0 = ((ior - 1) / (ior + 1))^2, and the diffuse part scaled
 * by 1 - F. Its directional albedo by 2D Gauss-Legendre quadrature is what
 * the furnace tests compare against.
 */
#ifndef IBPT_TESTS_PBR_REF_H
#define IBPT_TESTS_PBR_REF_H

#include <math.h>

/* f cos(theta_i) of the white plastic for unit local directions (z up):
 * `part` 0 all of it, 1 the diffuse part alone (which a base colour
 * scales), 2 the specular part alone. */
static inline double pbr_ref_f_cos(const double wo[3], const double wi[3], double alpha, double ior,
                            int part) {
  if (wo[2] <= 0 || wi[2] <= 0) return 0;
  double h[3] = {wo[0] + wi[0], wo[1] + wi[1], wo[2] + wi[2]};
  double hl = sqrt(h[0] * h[0] + h[1] * h[1] + h[2] * h[2]);
  for (int i = 0; i < 3; i++) h[i] /= hl;
  double oh = wo[0] * h[0] + wo[1] * h[1] + wo[2] * h[2];
  double a2 = alpha * alpha;
  double dd = h[2] * h[2] * (a2 - 1) + 1;
  double D = a2 / (M_PI * dd * dd);
  double lo = 0.5 * (-1 + sqrt(1 + a2 * (1 - wo[2] * wo[2]) / (wo[2] * wo[2])));
  double li = 0.5 * (-1 + sqrt(1 + a2 * (1 - wi[2] * wi[2]) / (wi[2] * wi[2])));
  double G = 1 / (1 + lo + li);
  double f0 = (ior - 1) / (ior + 1);
  f0 *= f0;
  double m = 1 - oh;
  double F = f0 + (1 - f0) * m * m * m * m * m;
  double spec = D * G / (4 * wo[2] * wi[2]);
  return ((part != 2 ? (1 - F) / M_PI : 0) + (part != 1 ? F * spec : 0)) * wi[2];
}

/* The directional albedo for wo at cosine `cos_o`: the integral of
 * f cos over the hemisphere, (cos theta, phi) on a 2D Gauss-Legendre
 * product rule split into `n` x `n` panels of 8 points. */
static inline double pbr_ref_albedo_part(double cos_o, double alpha, double ior, int n, int part) {
  static const double x8[8] = {-0.9602898564975363, -0.7966664774136267, -0.5255324099163290,
                               -0.1834346424956498, 0.1834346424956498,  0.5255324099163290,
                               0.7966664774136267,  0.9602898564975363};
  static const double w8[8] = {0.1012285362903763, 0.2223810344533745, 0.3137066458778873,
                               0.3626837833783620, 0.3626837833783620, 0.3137066458778873,
                               0.2223810344533745, 0.1012285362903763};
  double wo[3] = {sqrt(1 - cos_o * cos_o), 0, cos_o};
  double sum = 0;
  for (int pc = 0; pc < n; pc++)
    for (int pp = 0; pp < n; pp++)
      for (int a = 0; a < 8; a++)
        for (int b = 0; b < 8; b++) {
          double c = (pc + 0.5 * (x8[a] + 1)) / n;
          double phi = 2 * M_PI * (pp + 0.5 * (x8[b] + 1)) / n;
          double s = sqrt(fmax(0, 1 - c * c));
          double wi[3] = {s * cos(phi), s * sin(phi), c};
          sum += w8[a] * w8[b] * 0.25 * pbr_ref_f_cos(wo, wi, alpha, ior, part);
        }
  return sum * (1.0 / n) * (2 * M_PI / n);
}

static inline double pbr_ref_albedo(double cos_o, double alpha, double ior, int n) {
  return pbr_ref_albedo_part(cos_o, alpha, ior, n, 0);
}

#endif
