/* PT:LT split rules (include/ibpt/ratio.h). */
#include "ibpt/ratio.h"

#include <math.h>

double ibpt_ratio_share_image(double v_pt, double v_lt, double c_pt, double c_lt) {
  double u = sqrt(v_pt > 0 ? v_pt * c_pt : 0), w = sqrt(v_lt > 0 ? v_lt * c_lt : 0);
  return u + w > 0 ? u / (u + w) : 0.5;
}

double ibpt_ratio_share_tiles(const double *v_pt, const double *v_lt, size_t ntiles, double c_pt,
                              double c_lt) {
  double x = 0, y = 0;
  for (size_t b = 0; b < ntiles; b++) {
    double u = sqrt(v_pt[b] > 0 ? v_pt[b] * c_pt : 0), w = sqrt(v_lt[b] > 0 ? v_lt[b] * c_lt : 0);
    if (!(u + w > 0)) continue;
    double s = u / (u + w);
    x += s * s;
    y += (1 - s) * (1 - s);
  }
  return ibpt_ratio_share_image(x, y, 1.0, 1.0);
}
