/*
 * Compares two EXR images by region means (a 3 x 4 grid and the whole
 * image) and prints a Markdown table: ibpt's RGB, the reference's and the
 * ratio of their luminances. Used by bench/run_gltf_compare.sh (ibpt
 * against Cycles on the same glTF file). --grid RxC picks another grid
 * (1..64 each way).
 *   exr_regions [--grid RxC] IBPT.exr REFERENCE.exr
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ibpt/image.h"


static void region_mean(const float *rgb, int w, int x0, int x1, int y0, int y1, double out[3]) {
  double s[3] = {0, 0, 0};
  for (int y = y0; y < y1; y++)
    for (int x = x0; x < x1; x++)
      for (int c = 0; c < 3; c++) s[c] += rgb[((size_t)y * (size_t)w + (size_t)x) * 3 + (size_t)c];
  double n = (double)(x1 - x0) * (double)(y1 - y0);
  for (int c = 0; c < 3; c++) out[c] = n > 0 ? s[c] / n : 0.0;
}

static void row(const char *name, const double a[3], const double b[3]) {
  double la = 0.2126 * a[0] + 0.7152 * a[1] + 0.0722 * a[2], lb = 0.2126 * b[0] + 0.7152 * b[1] + 0.0722 * b[2];
  printf("| %s | %.4f %.4f %.4f | %.4f %.4f %.4f | ", name, a[0], a[1], a[2], b[0], b[1], b[2]);
  if (lb > 1e-3) printf("%.3f |\n", la / lb);
  else printf("(dark) |\n");
}

int main(int argc, char **argv) {
  int GRID_Y = 3, GRID_X = 4;
  if (argc == 5 && strcmp(argv[1], "--grid") == 0) {
    if (sscanf(argv[2], "%dx%d", &GRID_Y, &GRID_X) != 2 || GRID_Y < 1 || GRID_X < 1 || GRID_Y > 64 ||
        GRID_X > 64) {
      fprintf(stderr, "exr_regions: --grid %s: want RxC, 1..64 each\n", argv[2]);
      return 2;
    }
    argv += 2;
    argc -= 2;
  }
  if (argc != 3) {
    fprintf(stderr, "usage: exr_regions [--grid RxC] IBPT.exr REFERENCE.exr\n");
    return 2;
  }
  int w[2], h[2];
  float *img[2];
  for (int i = 0; i < 2; i++) {
    ibpt_diag_t d = {{0}};
    if (ibpt_exr_read_rgb(argv[1 + i], "", &w[i], &h[i], &img[i], &d) != 0) {
      fprintf(stderr, "%s: %s\n", argv[1 + i], d.msg);
      return 1;
    }
  }
  if (w[0] != w[1] || h[0] != h[1]) {
    fprintf(stderr, "sizes differ: %dx%d and %dx%d\n", w[0], h[0], w[1], h[1]);
    return 1;
  }
  printf("| region (row, column of a %dx%d grid) | ibpt mean RGB | Cycles mean RGB | ibpt / Cycles (luminance) |\n"
         "|---|---|---|---|\n", GRID_Y, GRID_X);
  char name[32];
  double a[3], b[3];
  for (int j = 0; j < GRID_Y; j++)
    for (int i = 0; i < GRID_X; i++) {
      int x0 = i * w[0] / GRID_X, x1 = (i + 1) * w[0] / GRID_X, y0 = j * h[0] / GRID_Y, y1 = (j + 1) * h[0] / GRID_Y;
      region_mean(img[0], w[0], x0, x1, y0, y1, a);
      region_mean(img[1], w[0], x0, x1, y0, y1, b);
      snprintf(name, sizeof(name), "r%dc%d", j, i);
      row(name, a, b);
    }
  region_mean(img[0], w[0], 0, w[0], 0, h[0], a);
  region_mean(img[1], w[0], 0, w[0], 0, h[0], b);
  row("whole image", a, b);
  free(img[0]);
  free(img[1]);
  return 0;
}
