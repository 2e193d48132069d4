#!/usr/bin/env python3
# Region means with standard errors for renderer comparisons
# (bench/run_gltf_mitsuba.sh): each renderer gives K images of the same
# scene with independent seeds; per region of an R x C grid the script
# prints each renderer's mean luminance (Rec. 709 weights, as
# bench/exr_regions) over the K images, its standard error (the spread of
# the K per-image means / sqrt(K)), and for every renderer after the first
# the ratio to the first with its standard error (first-order propagation)
# and z = (b - a) / sqrt(se_a^2 + se_b^2).
#
#   python tools/region_stats.py [--grid RxC] [--dark T] NAME=a1.exr,a2.exr,... NAME=b1.exr,... ...
#
# Regions whose first mean is below T (default 1e-3) print no ratio.
# Reads EXRs through Mitsuba's Bitmap (the venv of bench/run_gltf_mitsuba.sh).
import math, sys
import numpy as np
import mitsuba as mi

mi.set_variant("scalar_rgb")


def lum(path):
    """The luminance of the image's root layer (ibpt's EXRs also hold the
    passes as layers pt and lt)."""
    root = dict(mi.Bitmap(path).split())["<root>"]
    a = np.array(root.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False))
    return 0.2126 * a[..., 0] + 0.7152 * a[..., 1] + 0.0722 * a[..., 2]


def regions(img, R, C):
    h, w = img.shape
    out = [[img[r * h // R : (r + 1) * h // R, c * w // C : (c + 1) * w // C].mean() for c in range(C)] for r in range(R)]
    return np.array(out + [[img.mean()] * C])


def main():
    a = sys.argv[1:]
    R, C, dark = 3, 4, 1e-3
    sets = []
    i = 0
    while i < len(a):
        if a[i] == "--grid":
            R, C = map(int, a[i + 1].lower().split("x"))
            i += 2
        elif a[i] == "--dark":
            dark = float(a[i + 1])
            i += 2
        else:
            name, _, files = a[i].partition("=")
            sets.append((name, files.split(",")))
            i += 1
    if len(sets) < 2 or any(len(f) < 2 for _, f in sets):
        raise SystemExit("need two or more NAME=a.exr,b.exr,... sets of two or more images each")
    stats = []
    for name, files in sets:
        m = np.array([regions(lum(f), R, C) for f in files])
        stats.append((name, len(files), m.mean(axis=0), m.std(axis=0, ddof=1) / math.sqrt(len(files))))
    head = "| region | " + " | ".join(f"{n} (K={k}) mean ± se" for n, k, _, _ in stats)
    head += "".join(f" | {n} / {stats[0][0]} | z" for n, _, _, _ in stats[1:]) + " |"
    print(head)
    print("|" + "---|" * (1 + len(stats) + 2 * (len(stats) - 1)))
    rows = [(f"r{r}c{c}", r, c) for r in range(R) for c in range(C)] + [("whole image", R, 0)]
    for label, r, c in rows:
        m0, s0 = stats[0][2][r, c], stats[0][3][r, c]
        line = f"| {label} | " + " | ".join(f"{m[r, c]:.5g} ± {s[r, c]:.2g}" for _, _, m, s in stats)
        for _, _, m, s in stats[1:]:
            if m0 < dark:
                line += " | (dark) | "
                continue
            q = m[r, c] / m0
            qs = q * math.sqrt((s[r, c] / max(m[r, c], 1e-30)) ** 2 + (s0 / m0) ** 2)
            z = (m[r, c] - m0) / math.sqrt(s[r, c] ** 2 + s0 ** 2) if s[r, c] + s0 > 0 else float("inf")
            line += f" | {q:.4f} ± {qs:.4f} | {z:+.1f}"
        print(line + " |")


if __name__ == "__main__":
    main()
