#!/usr/bin/python3
"""Run time against error: dt from t_c/10 to t_c/200, float and double.

    /usr/bin/python3 tools/time_vs_error.py [--out out/time_vs_error]

A. Binary collisions with collide (cases/head_on.toml: two glass beads, R = 0.6 and 0.5 mm,
   head-on at 0.5 m/s):
   the error in the restitution of a collision asked at e = 0.8, and the energy error of an
   elastic one (e = 1), against steps per simulated second (1/dt).
B. Short shear-cell runs (500 dry spheres, 8 x 8 mm, sigma = 200 Pa, u_h = 0.3 m/s, 1.5 strain
   units): mu_eff and phi against the double run at t_c/200, with their standard errors, against
   the measured cost per simulated second (compression and shear, 1 thread).
Writes table.csv, table.md and time_vs_error.png into --out.
"""
import argparse
import csv
import json
import math
import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
FRACTIONS = [0.1, 0.05, 0.02, 0.01, 0.005]  # dt / t_c

HEAD_ON = os.path.join(ROOT, "cases", "head_on.toml")  # the two beads, 0.5 m/s head-on


def scene_text(dt, duration, precision, e):
    """cases/head_on.toml with this run's dt, duration, precision and restitution."""
    text = open(HEAD_ON).read()
    for key, value in (("dt", repr(dt)), ("duration", repr(duration)),
                       ("output_interval", repr(duration)), ("restitution", repr(e))):
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)
        if n != 1:
            sys.exit(f"time_vs_error: {HEAD_ON} has no '{key} =' line")
    return text.replace("[run]\n", f'[run]\nprecision = "{precision}"\n', 1)


def hertz_contact_time(v):
    """Hertz t_c = 2.9432 (m*^2 / (R* E*^2 v))^(1/5) for the two beads at relative speed v."""
    rho, e_star = 2650, 1e7 / (2 * (1 - 0.3**2))
    m1, m2 = rho * 4 / 3 * math.pi * 6e-4**3, rho * 4 / 3 * math.pi * 5e-4**3
    m, r = m1 * m2 / (m1 + m2), 6e-4 * 5e-4 / 11e-4
    return 2.9432 * (m * m / (r * e_star * e_star * v)) ** 0.2, m1, m2


def collision(build, out, frac, precision, e):
    t_c, m1, m2 = hertz_contact_time(0.5)
    dt = frac * t_c
    case = os.path.join(out, f"collide_{precision}_{frac}_{e}")
    os.makedirs(case, exist_ok=True)
    with open(os.path.join(case, "scene.toml"), "w") as f:
        f.write(scene_text(dt, 4 * t_c, precision, e))
    subprocess.run([os.path.join(build, "drivers", "collide"), os.path.join(case, "scene.toml"),
                    "--out", os.path.join(case, "out")], check=True, capture_output=True)
    with open(os.path.join(case, "out", "trajectory.csv")) as f:
        rows = list(csv.DictReader(f))
    last = {r["id"]: float(r["vx"]) for r in rows[-2:]}
    v_rel = last["0"] - last["1"]
    restitution = -v_rel / 0.5
    ke0 = 0.5 * (m1 + m2) * 0.25**2
    ke1 = 0.5 * m1 * last["0"] ** 2 + 0.5 * m2 * last["1"] ** 2
    return restitution, abs(ke1 - ke0) / ke0, dt


def shear(build, out, frac, precision):
    case = os.path.join(out, f"shear_{precision}_{frac}")
    cmd = [os.path.join(build, "drivers", "shear_cell"), "--out", case]
    for s in ["particles=500", "length_x=0.008", "length_y=0.008", "plots=false",
              "wall_speed=0.3", "shear_strain=1.5", "transient_strain=0.5",
              f"dt_fraction={frac}", f"precision={precision}"]:
        cmd += ["--set", s]
    if not os.path.exists(os.path.join(case, "summary.json")):
        subprocess.run(cmd, check=True, capture_output=True, env=dict(os.environ,
                                                                      OMP_NUM_THREADS="1"))
    s = json.load(open(os.path.join(case, "summary.json")))
    return s, s["wall_time_s"] / s["final"]["time"]  # compression and shear together


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "time_vs_error"))
    ap.add_argument("--build", default=os.path.join(ROOT, "build", "release"))
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for precision in ("double", "float"):
        for frac in FRACTIONS:
            e_meas, _, dt = collision(args.build, args.out, frac, precision, 0.8)
            _, energy, _ = collision(args.build, args.out, frac, precision, 1.0)
            rows.append({"test": "collision", "precision": precision, "dt_over_tc": frac,
                         "dt_s": dt, "restitution_error": abs(e_meas - 0.8) / 0.8,
                         "elastic_energy_error": energy, "steps_per_sim_s": 1 / dt})
    ref, _ = shear(args.build, args.out, 0.005, "double")
    for precision in ("double", "float"):
        for frac in FRACTIONS:
            s, cost = shear(args.build, args.out, frac, precision)
            row = {"test": "shear", "precision": precision, "dt_over_tc": frac, "dt_s": s["dt"],
                   "cost_s_per_sim_s": cost}
            for q in ("mu_eff", "phi"):
                row[q] = s[q]["mean"]
                row[q + "_err"] = s[q]["stderr"] or 0.0
                row[q + "_rel_change"] = (s[q]["mean"] - ref[q]["mean"]) / ref[q]["mean"]
            rows.append(row)
    cols = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("test", "precision",
                                                                          "dt_over_tc"), k))
    with open(os.path.join(args.out, "table.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    md = ["| precision | dt / t_c | restitution error | elastic energy error |", "|---|---|---|---|"]
    for r in rows:
        if r["test"] == "collision":
            md.append(f"| {r['precision']} | 1/{round(1 / r['dt_over_tc'])} | "
                      f"{r['restitution_error']:.2e} | {r['elastic_energy_error']:.2e} |")
    md += ["", "| precision | dt / t_c | mu_eff (change vs double t_c/200) | phi (change) | "
           "cost (s per simulated s) |", "|---|---|---|---|---|"]
    for r in rows:
        if r["test"] == "shear":
            md.append(f"| {r['precision']} | 1/{round(1 / r['dt_over_tc'])} | {r['mu_eff']:.4f} +- "
                      f"{r['mu_eff_err']:.4f} ({100 * r['mu_eff_rel_change']:+.1f}%) | "
                      f"{r['phi']:.4f} +- {r['phi_err']:.4f} ({100 * r['phi_rel_change']:+.2f}%) | "
                      f"{r['cost_s_per_sim_s']:.1f} |")
    with open(os.path.join(args.out, "table.md"), "w") as f:
        f.write("\n".join(md) + "\n")
    print("\n".join(md))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.2))
    for precision, mk in (("double", "o-"), ("float", "s--")):
        c = [r for r in rows if r["test"] == "collision" and r["precision"] == precision]
        x = [r["steps_per_sim_s"] for r in c]
        axs[0].loglog(x, [max(r["restitution_error"], 1e-12) for r in c], mk,
                      label=f"restitution, {precision}")
        axs[0].loglog(x, [max(r["elastic_energy_error"], 1e-12) for r in c], mk, alpha=0.5,
                      label=f"elastic energy, {precision}")
        sh = [r for r in rows if r["test"] == "shear" and r["precision"] == precision]
        axs[1].errorbar([r["cost_s_per_sim_s"] for r in sh],
                        [100 * abs(r["mu_eff_rel_change"]) for r in sh],
                        yerr=[100 * r["mu_eff_err"] / ref["mu_eff"]["mean"] for r in sh],
                        fmt=mk, capsize=2, label=f"|d mu_eff|, {precision}")
        axs[1].plot([r["cost_s_per_sim_s"] for r in sh],
                    [100 * abs(r["phi_rel_change"]) for r in sh], mk, alpha=0.5,
                    label=f"|d phi|, {precision}")
    axs[0].set_xlabel("steps per simulated second (1/dt)")
    axs[0].set_ylabel("relative error")
    axs[0].set_title("binary collision (dt = t_c/10 .. t_c/200)")
    axs[0].legend(fontsize=7)
    axs[1].set_xscale("log")
    axs[1].set_xlabel("wall seconds per simulated second (1 thread)")
    axs[1].set_ylabel("% change against double, t_c/200")
    axs[1].set_title("shear cell, 500 spheres (error bars: 1 stderr)")
    axs[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "time_vs_error.png"), dpi=110)
    print(f"time_vs_error: table.csv, table.md, time_vs_error.png in {args.out}")


if __name__ == "__main__":
    sys.exit(main())
