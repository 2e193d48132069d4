#!/usr/bin/env python3
"""Plots the convergence benchmark's CSV files: squared error against
samples per pixel and against seconds, PT and IBPT, caustic regions and the
whole image. usage: plot_convergence.py OUT.png NAME=FILE.csv..."""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def load(path):
    rows = {"pt": [], "ibpt": []}
    with open(path) as f:
        for r in csv.DictReader(f):
            rows.setdefault(r["technique"], []).append(r)
    return rows


def main():
    out = sys.argv[1]
    sets = [a.split("=", 1) for a in sys.argv[2:]]
    fig, axes = plt.subplots(len(sets), 2, figsize=(11, 4.2 * len(sets)), squeeze=False)
    for row, (name, path) in enumerate(sets):
        data = load(path)
        for col, xkey in enumerate(["spp", "seconds"]):
            ax = axes[row][col]
            for tech, colour in (("pt", "tab:blue"), ("ibpt", "tab:red")):
                rs = data[tech]
                x = [float(r[xkey]) for r in rs]
                ax.loglog(x, [float(r["mse_caustic"]) for r in rs], "-o", color=colour,
                          label=f"{tech.upper()} caustic regions")
                ax.loglog(x, [float(r["mse_all"]) for r in rs], "--s", color=colour, alpha=0.6,
                          label=f"{tech.upper()} whole image")
                if rs and "mse_focus" in rs[0] and float(rs[0]["mse_focus"]) > 0:
                    ax.loglog(x, [float(r["mse_focus"]) for r in rs], ":^", color=colour,
                              alpha=0.8, label=f"{tech.upper()} focus seen through glass")
            ax.set_xlabel("samples per pixel (IBPT: PT + LT)" if xkey == "spp" else "seconds")
            ax.set_ylabel("mean squared error")
            ax.set_title(f"{name}: error vs {'samples' if xkey == 'spp' else 'time'}")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
