#!/usr/bin/env python3
"""Predicted equal-rays ratios of pt over IBPT for any PT:LT split and map
(issue 11), from bench/ratio_split's per-pixel pass variances: per region R
MSE_R = A_R / N_pt + B_R / N_lt, so at a share s of the rays given to the
PT pass, pt's MSE x rays over IBPT's is
    P_R c_ref / (A_R c_pt / s + B_R c_lt / (1 - s))
(c: rays per pixel-sample of each pass, c_ref pt's). Prints, per map, the
ratio by region over a grid of shares, each region's best share, and the
share and ratios each candidate ratio=auto rule picks (rules in RULES).

Also the 8x8 blocks worse than pt at each share (variances, not one
render's errors), and with --check MAP:N_PT:N_LT the predicted MSE per
region of a render of those counts (to set against bench/convergence's
measured MSE less the reference noise).

usage: ratio_split.py [--check S:C:N_PT:N_LT]... OUT [OUT...]
(OUT: files written by bench/ratio_split)
"""
import math
import struct
import sys
from array import array

REGIONS = ["lt", "focus", "caustic", "all", "other"]
CLASSES = ["diffuse", "specular", "caustic"]
SHARE_MIN = 0.1  # the rules' clamp (RATIO_SHARE_MIN)


def read(path):
    with open(path, "rb") as f:
        w, h, nmaps, _ = struct.unpack("<4I", f.read(16))
        n = w * h
        cls = array("B", f.read(n))
        reg = array("B", f.read(n))

        def doubles(k):
            a = array("d")
            a.frombytes(f.read(8 * k))
            return a

        def stats():
            return {"var": doubles(n), "lvar": doubles(n), "mean": doubles(n)}

        pt_rays = doubles(1)[0]
        pt = stats()
        pt["rays"] = pt_rays
        maps = []
        for _ in range(nmaps):
            ms, mc = struct.unpack("<2I", f.read(8))
            rp, rl = doubles(2)
            p, l = stats(), stats()
            p["rays"], l["rays"] = rp, rl
            maps.append({"name": "%d:%d" % (ms, mc), "pt": p, "lt": l})
    return {"w": w, "h": h, "n": n, "cls": cls, "reg": reg, "ref": pt, "maps": maps}


def region_sums(d, m):
    """A_R, B_R, P_R: means over each region of the channel-mean variances."""
    out = {}
    for g, name in enumerate(REGIONS):
        idx = [i for i in range(d["n"]) if d["reg"][i] >> g & 1]
        k = len(idx) or 1
        out[name] = (sum(m["pt"]["var"][i] for i in idx) / k,
                     sum(m["lt"]["var"][i] for i in idx) / k,
                     sum(d["ref"]["var"][i] for i in idx) / k)
    return out


def ratio(a, b, p, cp, cl, cref, s):
    mse_rays = a * cp / s + b * cl / (1 - s)
    return p * cref / mse_rays if mse_rays > 0 else float("inf")


def neyman(a, b, cp, cl):
    x, y = math.sqrt(max(a, 0) * cp), math.sqrt(max(b, 0) * cl)
    s = x / (x + y) if x + y > 0 else 0.5
    return min(max(s, SHARE_MIN), 1 - SHARE_MIN)


def clamp(s):
    return min(max(s, SHARE_MIN), 1 - SHARE_MIN)


# Candidate rules: each maps what a job measures (per-pixel luminance
# variances per sample of each pass, each pass's luminance mean per pixel,
# the map's pixel classes, each pass's cost) to the PT pass's share.
def rule_whole(d, m, cp, cl):
    """ratio=auto today: Neyman on the luminance variance summed over the image."""
    return neyman(sum(m["pt"]["lvar"]), sum(m["lt"]["lvar"]), cp, cl)


def class_terms(d, m):
    """Per class: (A_c, B_c, mean luminance L_c, pixels)."""
    t = []
    for c in range(3):
        idx = [i for i in range(d["n"]) if d["cls"][i] == c]
        if not idx:
            continue
        k = len(idx)
        a = sum(m["pt"]["lvar"][i] for i in idx) / k
        b = sum(m["lt"]["lvar"][i] for i in idx) / k
        L = sum(m["pt"]["mean"][i] + m["lt"]["mean"][i] for i in idx) / k
        t.append((a, b, L, k))
    return t


def rule_class_rel(d, m, cp, cl):
    """Each class's relative MSE (MSE_c / L_c^2) weighed equally: Neyman on
    sum_c A_c / L_c^2 and sum_c B_c / L_c^2."""
    t = class_terms(d, m)
    return neyman(sum(a / L**2 for a, b, L, k in t if L > 0),
                  sum(b / L**2 for a, b, L, k in t if L > 0), cp, cl)


def rule_class_minimax(d, m, cp, cl):
    """The share that minimises the worst class's relative MSE."""
    t = [x for x in class_terms(d, m) if x[2] > 0]
    best = None
    for j in range(1, 1000):
        s = j / 1000
        if s < SHARE_MIN or s > 1 - SHARE_MIN:
            continue
        worst = max((a * cp / s + b * cl / (1 - s)) / L**2 for a, b, L, k in t)
        if best is None or worst < best[0]:
            best = (worst, s)
    return best[1]


def pixel_rel(eps_frac):
    def rule(d, m, cp, cl):
        n = d["n"]
        L = [m["pt"]["mean"][i] + m["lt"]["mean"][i] for i in range(n)]
        mean_l = sum(L) / n
        eps = (eps_frac * mean_l) ** 2
        wa = sum(m["pt"]["lvar"][i] / (L[i] ** 2 + eps) for i in range(n))
        wb = sum(m["lt"]["lvar"][i] / (L[i] ** 2 + eps) for i in range(n))
        return neyman(wa, wb, cp, cl)
    rule.__doc__ = "per-pixel relative MSE, MSE_i / (L_i^2 + (%.2g mean L)^2), summed" % eps_frac
    return rule


def rule_diffuse(d, m, cp, cl):
    """Neyman on the diffuse-first class alone (the pixels both passes render;
    the map is the specular classes' lever)."""
    a, b, L, k = class_terms(d, m)[0]
    return neyman(a, b, cp, cl)


def rule_efficiency(d, m, cp, cl):
    """Each pixel's MSE over the least it could have at this cost (its own
    Neyman share s_i), averaged over the pixels: the Neyman rule weighed by
    1 / (sqrt(a_i c_pt) + sqrt(b_i c_lt))^2, i.e. s from sum s_i^2 and
    sum (1 - s_i)^2."""
    x = y = 0.0
    for i in range(d["n"]):
        u = math.sqrt(m["pt"]["lvar"][i] * cp)
        v = math.sqrt(m["lt"]["lvar"][i] * cl)
        if u + v > 0:
            x += (u / (u + v)) ** 2
            y += (v / (u + v)) ** 2
    return neyman(x, y, 1.0, 1.0)


def tile_efficiency(t):
    def rule(d, m, cp, cl):
        w, h = d["w"], d["h"]
        x = y = 0.0
        for by in range(0, h, t):
            for bx in range(0, w, t):
                a = b = 0.0
                for yy in range(by, min(by + t, h)):
                    for xx in range(bx, min(bx + t, w)):
                        a += m["pt"]["lvar"][yy * w + xx]
                        b += m["lt"]["lvar"][yy * w + xx]
                u, v = math.sqrt(a * cp), math.sqrt(b * cl)
                if u + v > 0:
                    x += (u / (u + v)) ** 2
                    y += (v / (u + v)) ** 2
        return neyman(x, y, 1.0, 1.0)
    rule.__doc__ = "pixel-efficiency over %dx%d tiles" % (t, t)
    return rule


RULES = [("tile-efficiency-8", tile_efficiency(8)), ("tile-efficiency-4", tile_efficiency(4)), ("diffuse-class", rule_diffuse), ("pixel-efficiency", rule_efficiency), ("whole", rule_whole), ("class-rel", rule_class_rel),
         ("class-minimax", rule_class_minimax), ("pixel-rel-0.1", pixel_rel(0.1)),
         ("pixel-rel-1", pixel_rel(1.0))]
GRID = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]


def blocks(d, m):
    """Per full 8x8 block: the means of a_i, b_i and pt's variance."""
    w, h, out = d["w"], d["h"], []
    for by in range(0, h - 7, 8):
        for bx in range(0, w - 7, 8):
            a = b = p = 0.0
            for y in range(by, by + 8):
                for x in range(bx, bx + 8):
                    i = y * w + x
                    a += m["pt"]["var"][i]
                    b += m["lt"]["var"][i]
                    p += d["ref"]["var"][i]
            if p > 0:
                out.append((a / 64, b / 64, p / 64))
    return out


def worse_blocks(bl, cp, cl, cref, s):
    return sum(1 for a, b, p in bl if ratio(a, b, p, cp, cl, cref, s) < 1)


def main():
    args, checks = sys.argv[1:], []
    while args and args[0] == "--check":
        checks.append(args[1].split(":"))
        args = args[2:]
    for path in args:
        d = read(path)
        cref = d["ref"]["rays"]
        print("## %s (%dx%d), pt rays per sample %.3f" % (path, d["w"], d["h"], cref))
        for m in d["maps"]:
            cp, cl = m["pt"]["rays"], m["lt"]["rays"]
            rs = region_sums(d, m)
            print("\n### map %s: rays per sample PT pass %.3f, LT pass %.3f (%.2f pt samples per IBPT sample at 1:1)"
                  % (m["name"], cp, cl, (cp + cl) / cref))
            print("\nper-sample variance (channel mean), PT pass A / LT pass B / pt P:")
            print(", ".join("%s %.4g / %.4g / %.4g" % (r, *rs[r]) for r in REGIONS))
            for c in checks:
                if "%s:%s" % (c[0], c[1]) == m["name"]:
                    npt, nlt = int(c[2]), int(c[3])
                    print("predicted MSE at %d PT + %d LT: " % (npt, nlt) +
                          ", ".join("%s %.4g" % (r, rs[r][0] / npt + rs[r][1] / nlt) for r in REGIONS))
            bl = blocks(d, m)
            print("\n| share of rays to PT | " + " | ".join(REGIONS) + " | 8x8 blocks worse than pt (of %d) |" % len(bl))
            print("|---" * (len(REGIONS) + 2) + "|")
            for s in GRID:
                print("| %.1f | " % s + " | ".join("%.2f" % ratio(*rs[r], cp, cl, cref, s) for r in REGIONS) +
                      " | %d |" % worse_blocks(bl, cp, cl, cref, s))
            best = []
            for r in REGIONS:
                a, b, p = rs[r]
                s = neyman(a, b, cp, cl)
                best.append("%s %.2f at %.2f" % (r, ratio(a, b, p, cp, cl, cref, s), s))
            print("\nbest share per region (clamped to [0.1, 0.9]): " + ", ".join(best))
            # The criteria together: the caustic region's best with the
            # whole image at least 2x pt (issue 11), on a fine grid.
            ok = [(ratio(*rs["caustic"], cp, cl, cref, k / 1000), k / 1000) for k in range(100, 901)
                  if ratio(*rs["all"], cp, cl, cref, k / 1000) >= 2]
            if ok:
                c, s = max(ok)
                print("caustic at its best with the whole image >= 2x: %.2f at share %.3f (whole %.2f, lt %.2f, focus %.2f, blocks worse %d)"
                      % (c, s, ratio(*rs["all"], cp, cl, cref, s), ratio(*rs["lt"], cp, cl, cref, s),
                         ratio(*rs["focus"], cp, cl, cref, s), worse_blocks(bl, cp, cl, cref, s)))
            for name, rule in RULES:
                s = rule(d, m, cp, cl)
                print("rule %s: share %.3f -> " % (name, s) +
                      ", ".join("%s %.2f" % (r, ratio(*rs[r], cp, cl, cref, s)) for r in REGIONS) +
                      ", blocks worse %d" % worse_blocks(bl, cp, cl, cref, s))
        print()


if __name__ == "__main__":
    main()
