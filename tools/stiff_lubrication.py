#!/usr/bin/python3
"""Stiff lubrication: the dt each lubrication integrator tolerates at high viscosity, its error in
mu_eff and phi against a small-dt reference, and its cost, all from one prepared sheared state.

    /usr/bin/python3 tools/stiff_lubrication.py --state DIR [--strain 0.3]
                                                [--out results/stiff_lubrication]

DIR is a shear_cell run (in its shear phase) at the viscosity to study, e.g. eta = 10 Pa s:

    build/release/drivers/shear_cell cases/stiff_lubrication.toml --out out/stiff_state

Each run is `shear_cell --from DIR` with one integrator and dt, sheared for --strain from the same
state; mu_eff and phi are the means over its samples (the same strain window for all), against
explicit Verlet at the smallest dt. (At eta = 10 Pa s the flow is viscous and its trajectories do
not diverge within 0.3 strain: the two smallest explicit dt agree to 1e-6 in mu_eff, so the
differences are the schemes' time-step bias, not chaos.) A run the watchdog stops (overlap,
kinetic energy, non-finite state, a particle out of the cell) did not tolerate its dt. Writes stiff_lubrication.csv, .md and
.png (|error| against the cost per simulated second) in --out.
"""
import argparse
import csv
import json
import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# (integrator, dt in s). Explicit: 1.5e-7 (the reference), 3e-7 (near the default 2.6e-7 s, half
# the limit 5.3e-7 s that shear_cell prints), 6.1e-7 and 1.2e-6 (the default and the limit it
# printed before the contact-slip mode was counted), 2.4e-6 (forced). Implicit: 0.02, 0.05, 0.1
# and 0.2 t_c (the contact limit) at t_c = 1.25e-4 s of the quick cell.
RUNS = [("explicit", 1.5e-7), ("explicit", 3e-7), ("explicit", 6.1e-7), ("explicit", 1.2e-6),
        ("explicit", 2.4e-6), ("implicit", 2.51e-6), ("implicit", 6.3e-6),
        ("implicit", 1.25e-5), ("implicit", 2.5e-5)]


def mean_column(path, name):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    values = [float(r[name]) for r in rows]
    return sum(values) / len(values) if values else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--state", required=True, help="shear_cell run directory (shear phase)")
    ap.add_argument("--strain", type=float, default=0.3)
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "stiff_lubrication"))
    ap.add_argument("--build", default=os.path.join(ROOT, "build", "release"))
    args = ap.parse_args()
    exe = os.path.join(args.build, "drivers", "shear_cell")
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for scheme, dt in RUNS:
        run_dir = os.path.join(args.out, "runs", f"{scheme}_{dt:.3g}")
        cmd = [exe, "--from", args.state, "--out", run_dir, "--set", f"dt={dt}", "--set",
               f"lubrication_integrator={scheme}", "--set", f"shear_strain={args.strain}",
               "--set", "transient_strain=0", "--set", "force_dt=true", "--set", "plots=false",
               "--set", "sample_strain=0.01", "--set", "snapshot_strain=100"]
        print(f"stiff_lubrication: {scheme} dt = {dt:.3g} s ...", flush=True)
        r = subprocess.run(cmd, capture_output=True, text=True)
        log = r.stdout + r.stderr
        row = {"integrator": scheme, "dt_s": dt, "status": "done" if r.returncode == 0 else
               "stopped", "mu_eff": "", "phi": "", "steps": "", "wall_s": "",
               "wall_s_per_simulated_s": "", "iterations": "", "message": ""}
        it = re.findall(r"implicit lubrication: (\d+) iterations", log)
        row["iterations"] = it[-1] if it else ""
        if r.returncode == 0:
            s = json.load(open(os.path.join(run_dir, "summary.json")))
            ts = os.path.join(run_dir, "timeseries.csv")
            row["mu_eff"] = mean_column(ts, "mu_eff")
            row["phi"] = mean_column(ts, "phi")
            start = re.search(r"new run from the state at step (\d+), t = ([\d.eE+-]+) s", log)
            steps = s["steps"] - int(start.group(1))
            simulated = s["final"]["time"] - float(start.group(2))
            row["steps"] = steps
            row["wall_s"] = s["wall_time_s"]
            row["wall_s_per_simulated_s"] = s["wall_time_s"] / simulated
        else:
            stop = [ln for ln in log.splitlines() if "stopped" in ln or "error" in ln]
            row["message"] = stop[-1] if stop else f"exit {r.returncode}"
        rows.append(row)
    ref = rows[0]
    if ref["status"] != "done":
        sys.exit("stiff_lubrication: the reference run did not finish: " + ref["message"])
    for row in rows:
        if row["status"] == "done":
            row["d_mu_eff"] = row["mu_eff"] - ref["mu_eff"]
            row["d_phi"] = row["phi"] - ref["phi"]
        else:
            row["d_mu_eff"] = row["d_phi"] = ""
    keys = ["integrator", "dt_s", "status", "mu_eff", "d_mu_eff", "phi", "d_phi", "steps",
            "iterations", "wall_s", "wall_s_per_simulated_s", "message"]
    with open(os.path.join(args.out, "stiff_lubrication.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for row in rows:
            w.writerow({k: row[k] for k in keys})

    def fmt(v, spec):
        return format(v, spec) if isinstance(v, (int, float)) else (v or "-")

    with open(os.path.join(args.out, "stiff_lubrication.md"), "w") as f:
        f.write(f"From the state in `{args.state}`, {args.strain} strain per run; reference: "
                f"explicit at dt = {ref['dt_s']:.3g} s (mu_eff {ref['mu_eff']:.4f}, phi "
                f"{ref['phi']:.5f}).\n\n")
        f.write("| integrator | dt (s) | status | mu_eff | d mu_eff | phi | d phi | CG iterations "
                "| wall s per simulated s |\n|---|---|---|---|---|---|---|---|---|\n")
        for r in rows:
            f.write(f"| {r['integrator']} | {r['dt_s']:.3g} | {r['status']} | "
                    f"{fmt(r['mu_eff'], '.4f')} | {fmt(r['d_mu_eff'], '+.4f')} | "
                    f"{fmt(r['phi'], '.5f')} | {fmt(r['d_phi'], '+.5f')} | "
                    f"{r['iterations'] or '-'} | {fmt(r['wall_s_per_simulated_s'], '.0f')} |\n")
        for r in rows:
            if r["message"]:
                f.write(f"\n{r['integrator']} dt = {r['dt_s']:.3g} s: {r['message']}\n")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for ax, key, label in ((axes[0], "d_mu_eff", "|d mu_eff|"), (axes[1], "d_phi", "|d phi|")):
            for scheme, marker in (("explicit", "o"), ("implicit", "s")):
                pts = [(r["wall_s_per_simulated_s"], abs(r[key]), r["dt_s"]) for r in rows[1:]
                       if r["integrator"] == scheme and r["status"] == "done"]
                if pts:
                    ax.loglog([p[0] for p in pts], [max(p[1], 1e-6) for p in pts], marker + "-",
                              label=scheme)
                    for c, e, dt in pts:
                        ax.annotate(f"{dt:.2g}", (c, max(e, 1e-6)), fontsize=7)
            ax.set_xlabel("wall s per simulated s")
            ax.set_ylabel(label + " vs reference")
            ax.legend()
        fig.suptitle("Stiff lubrication: error against cost (labels: dt in s)")
        fig.tight_layout()
        fig.savefig(os.path.join(args.out, "stiff_lubrication.png"), dpi=120)
    except ImportError:
        print("stiff_lubrication: matplotlib missing: no PNG")
    print(open(os.path.join(args.out, "stiff_lubrication.md")).read())


if __name__ == "__main__":
    main()
