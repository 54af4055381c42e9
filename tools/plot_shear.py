#!/usr/bin/env python3
"""Figures of one shear-cell run: time series, velocity profile, strong-force network (PNG).

Usage: python3 tools/plot_shear.py OUT_DIR
"""
import csv
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402


def read_csv(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]} if rows else {}


def main(out):
    out = Path(out)
    summary = json.loads((out / "summary.json").read_text())
    ts = read_csv(out / "timeseries.csv")
    if ts:
        fig, ax = plt.subplots(3, 1, figsize=(6, 7), sharex=True)
        ax[0].plot(ts["strain"], [h * 1e3 for h in ts["h"]])
        ax[0].set_ylabel("h (mm)")
        ax[1].plot(ts["strain"], ts["mu_eff"], lw=0.6)
        if summary["mu_eff"]["mean"] is not None:  # null: no sample past the transient
            ax[1].axhline(summary["mu_eff"]["mean"], color="k", ls="--", lw=0.8)
        ax[1].set_ylabel(r"$\mu_{eff}$")
        ax[2].plot(ts["strain"], ts["phi"])
        ax[2].set_ylabel(r"$\phi$ (bulk)")
        ax[2].set_xlabel("shear strain")
        steady_from = summary.get("steady_from_strain") or 0
        for a in ax:
            a.axvline(steady_from, color="grey", lw=0.8)
        fig.suptitle(f"steady = {summary['steady']}, averages from strain {steady_from:.2f}")
        fig.tight_layout()
        fig.savefig(out / "timeseries.png", dpi=120)
        plt.close(fig)
    prof = read_csv(out / "profile.csv")
    if prof:
        fig, ax = plt.subplots(figsize=(4, 5))
        ax.plot(prof["u_x_over_u_h"], prof["z_over_h"], "o-")
        ax.plot([0, 1], [0, 1], "k--", lw=0.8, label="affine")
        ax.set_xlabel(r"$u_x / u_h$")
        ax.set_ylabel(r"$z / h$")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "profile.png", dpi=120)
        plt.close(fig)
    net = read_csv(out / "force_network.csv")
    if net:
        fig, ax = plt.subplots(figsize=(4, 8))
        fmax = max(net["f"])
        for strong, color in ((0, "0.8"), (1, "k")):
            segs = [((xa * 1e3, za * 1e3), (xb * 1e3, zb * 1e3))
                    for xa, za, xb, zb, s in zip(net["x_a"], net["z_a"], net["x_b"], net["z_b"], net["strong"])
                    if int(s) == strong]
            widths = [0.3 + 3 * f / fmax for f, s in zip(net["f"], net["strong"]) if int(s) == strong]
            ax.add_collection(LineCollection(segs, colors=color, linewidths=widths))
        ax.autoscale()
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("z (mm)")
        ax.set_title("contact forces, slice |y - L_y/2| < 1.5 mm\n(black: f >= mean f)", fontsize=9)
        fig.tight_layout()
        fig.savefig(out / "force_network.png", dpi=120)
        plt.close(fig)


if __name__ == "__main__":
    main(sys.argv[1])
