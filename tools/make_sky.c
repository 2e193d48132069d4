/*
 * Writes the small equirectangular sky of scenes/textures/sky.exr (the
 * example of a map environment and the map of the MIS test): a blue
 * gradient above the horizon, a dim brown ground below, and a small sun
 * 100 times brighter than the sky, so that sampling by luminance matters.
 *
 *   make_sky OUT.exr|OUT.hdr [WIDTH HEIGHT]     (default 64 x 32)
 *
 * A name ending in .hdr gives Radiance RGBE (flat scanlines), else EXR.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/image.h"

int main(int argc, char **argv) {
  if (argc != 2 && argc != 4) {
    fprintf(stderr, "usage: make_sky OUT.exr [WIDTH HEIGHT]\n");
    return 2;
  }
  int w = argc == 4 ? atoi(argv[2]) : 64, h = argc == 4 ? atoi(argv[3]) : 32;
  if (w < 2 || h < 2 || w > 4096 || h > 2048) {
    fprintf(stderr, "make_sky: size out of range\n");
    return 2;
  }
  float *rgb = malloc(sizeof(float) * 3 * (size_t)w * (size_t)h);
  if (!rgb) return 1;
  /* Sun at u = 0.3, v = 0.3 (map coordinates of docs/scene-format.md). */
  double su = 0.3, sv = 0.3, pi = 3.14159265358979323846;
  double sd[3] = {sin(pi * sv) * cos(2 * pi * (su - 0.5)), cos(pi * sv),
                  sin(pi * sv) * sin(2 * pi * (su - 0.5))};
  for (int j = 0; j < h; j++)
    for (int i = 0; i < w; i++) {
      double u = (i + 0.5) / w, v = (j + 0.5) / h;
      double d[3] = {sin(pi * v) * cos(2 * pi * (u - 0.5)), cos(pi * v),
                     sin(pi * v) * sin(2 * pi * (u - 0.5))};
      float *p = rgb + 3 * ((size_t)j * w + i);
      if (d[1] > 0) {
        p[0] = (float)(0.3 + 0.3 * (1 - d[1]));
        p[1] = (float)(0.5 + 0.3 * (1 - d[1]));
        p[2] = 1.0f;
      } else {
        p[0] = 0.2f;
        p[1] = 0.15f;
        p[2] = 0.1f;
      }
      double c = d[0] * sd[0] + d[1] * sd[1] + d[2] * sd[2];
      if (c > cos(0.15)) {
        p[0] = 100.0f;
        p[1] = 90.0f;
        p[2] = 70.0f;
      }
    }
  size_t nl = strlen(argv[1]);
  if (nl > 4 && strcmp(argv[1] + nl - 4, ".hdr") == 0) {
    FILE *f = fopen(argv[1], "wb");
    if (!f) return 1;
    fprintf(f, "#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y %d +X %d\n", h, w);
    for (size_t i = 0; i < (size_t)w * h; i++) {
      const float *p = rgb + 3 * i;
      float m = fmaxf(p[0], fmaxf(p[1], p[2]));
      unsigned char e[4] = {0, 0, 0, 0};
      if (m > 1e-32f) {
        int ex;
        float s = frexpf(m, &ex) * 256.0f / m;
        for (int c = 0; c < 3; c++) e[c] = (unsigned char)(p[c] * s);
        e[3] = (unsigned char)(ex + 128);
      }
      fwrite(e, 1, 4, f);
    }
    free(rgb);
    return fclose(f) == 0 ? 0 : 1;
  }
  ibpt_exr_layer_t layer = {"", rgb};
  ibpt_diag_t diag = {{0}};
  int err = ibpt_exr_write(argv[1], w, h, &layer, 1, NULL, 0, &diag);
  free(rgb);
  if (err) {
    fprintf(stderr, "make_sky: %s\n", diag.msg);
    return 1;
  }
  return 0;
}
