/*
 * PT:LT split rules of --ratio (ibpt-render) from each technique's
 * measured variance and cost. Pure functions, no I/O.
 */
#ifndef IBPT_RATIO_H
#define IBPT_RATIO_H

#include <stddef.h>

/* The side of the square tiles of the tile rule, in pixels: the unit
 * whose noise a viewer sees as one patch (the 8x8 blocks of
 * bench/convergence.c), and 64 pixels' variances per tile, so that a
 * tile's estimate from the pilot's few chunks spreads little (a pixel's
 * alone, from 3 chunks, has a relative error near 0.8). */
#define IBPT_RATIO_TILE 8u

/* ibpt_render_opts_t.ratio_rule with ratio_auto: the image rule
 * (--ratio auto, ibpt_ratio_share_image over the summed variances) or the
 * tile rule (--ratio tiles, ibpt_ratio_share_tiles). */
#define IBPT_RATIO_RULE_IMAGE 0
#define IBPT_RATIO_RULE_TILES 1

/*
 * The tile rule (ibpt-render --ratio tiles): the PT pass's share s of the
 * device time that minimises the mean over the tiles b of MSE_b(s) /
 * MSE_b(s_b), each tile's error over the least it could have at the same
 * cost, its own split s_b = u_b / (u_b + w_b), u_b = sqrt(v_pt[b] c_pt),
 * w_b = sqrt(v_lt[b] c_lt). With MSE_b(s) proportional to u_b^2 / s +
 * w_b^2 / (1 - s) and MSE_b(s_b) to (u_b + w_b)^2, the minimum is at
 *   s = sqrt(X) / (sqrt(X) + sqrt(Y)),  X = sum_b s_b^2, Y = sum_b (1 - s_b)^2,
 * so each tile counts once, whatever its brightness: the few pixels of
 * the highest variance (a light seen through glass, which only PT
 * renders and the PT map serves) no longer choose the split for the
 * whole image, as they do under the image rule (sqrt(V_pt c_pt) : sqrt(V_lt
 * c_lt) over the summed variances). v_pt, v_lt: per-sample variances summed
 * over each of `ntiles` tiles (>= 0); c_pt, c_lt > 0: costs per sample.
 * Tiles without variance (black) are left out; 0.5 when none is left.
 * Unclamped: the caller clamps.
 */
double ibpt_ratio_share_tiles(const double *v_pt, const double *v_lt, size_t ntiles, double c_pt,
                              double c_lt);

/* The image rule (--ratio auto): sqrt(v_pt c_pt) / (sqrt(v_pt c_pt) +
 * sqrt(v_lt c_lt)) for variances summed over the image, 0.5 when both
 * are 0. Unclamped. */
double ibpt_ratio_share_image(double v_pt, double v_lt, double c_pt, double c_lt);

#endif
