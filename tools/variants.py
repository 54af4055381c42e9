#!/usr/bin/python3
"""Model-variant comparison in one command: runs a variants sweep and tabulates each variant
against the reference (the sweep file's first set), case by case.

    /usr/bin/python3 tools/variants.py cases/sweeps/variants.toml --out results/variants

Every set of the sweep file must expand to the same cases (same wall speeds etc.), so case k of
a variant compares with case k of the reference. For mu_eff, phi and Z_c it writes the change
(variant - reference) with its standard error (the two runs' errors in quadrature), and the cost
as the ratio of wall times and of steps. Output: variants.csv and variants.md in --out.
An interrupted run continues where it stopped (the sweep is resumable).
"""
import argparse
import csv
import math
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
QUANTITIES = ["mu_eff", "phi", "Z_c"]


def compare(rows):
    sets = []
    for r in rows:
        if r["set"] not in sets:
            sets.append(r["set"])
    by_set = {s: [r for r in rows if r["set"] == s] for s in sets}
    ref_name = sets[0]
    ref = by_set[ref_name]
    table = []
    for s in sets[1:]:
        if len(by_set[s]) != len(ref):
            sys.exit(f"variants: set {s} has {len(by_set[s])} cases, the reference {len(ref)}")
        for a, b in zip(ref, by_set[s]):
            if a["status"] != "done" or b["status"] != "done":
                table.append({"variant": s, "case": b["case"], "status": "not done"})
                continue
            row = {"variant": s, "case": b["case"], "wall_speed": b["wall_speed"],
                   "status": "done"}
            for q in QUANTITIES:
                va, vb = float(a[q]), float(b[q])
                # An error that could not be formed (too few samples) stays nan: n/a below.
                ea, eb = float(a[q + "_err"]), float(b[q + "_err"])
                row[f"d_{q}"] = vb - va
                row[f"d_{q}_err"] = math.hypot(ea, eb)
                row[f"{q}_ref"] = va
            row["cost_ratio"] = float(b["wall_time_s"]) / float(a["wall_time_s"])
            row["steps_ratio"] = float(b["steps"]) / float(a["steps"])
            table.append(row)
    return ref_name, table


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_file")
    ap.add_argument("--out", required=True)
    ap.add_argument("--jobs", default="0", help="cases at once (default: one per core)")
    ap.add_argument("--build", default=os.path.join(HERE, "..", "build", "release"),
                    help="the build folder with drivers/sweep")
    args = ap.parse_args()
    sweep = os.path.join(args.build, "drivers", "sweep")
    cmd = [sweep, args.sweep_file, "--out", args.out]
    if args.jobs != "0":
        cmd += ["--jobs", args.jobs]
    code = subprocess.call(cmd)
    if code not in (0, 3):  # 3: some case failed; the table says which
        sys.exit(code)
    with open(os.path.join(args.out, "results.csv")) as f:
        rows = list(csv.DictReader(f))
    ref_name, table = compare(rows)
    cols = ["variant", "case", "wall_speed", "status"]
    for q in QUANTITIES:
        cols += [f"{q}_ref", f"d_{q}", f"d_{q}_err"]
    cols += ["cost_ratio", "steps_ratio"]
    with open(os.path.join(args.out, "variants.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in table:
            w.writerow({k: (f"{v:.5g}" if isinstance(v, float) else v) for k, v in r.items()})
    lines = [f"Change against the reference set '{ref_name}' (variant - reference, +- 1 stderr)",
             "", "| variant | u_h (m/s) | d mu_eff | d phi | d Z_c | cost x | steps x |",
             "|---|---|---|---|---|---|---|"]
    for r in table:
        if r["status"] != "done":
            lines.append(f"| {r['variant']} | {r['case']} | not done | | | | |")
            continue
        cells = [f"{r[f'd_{q}']:+.4f} +- "
                 + ("n/a" if math.isnan(r[f"d_{q}_err"]) else f"{r[f'd_{q}_err']:.4f}")
                 for q in QUANTITIES]
        lines.append(f"| {r['variant']} | {float(r['wall_speed']):g} | " + " | ".join(cells)
                     + f" | {r['cost_ratio']:.2f} | {r['steps_ratio']:.2f} |")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(args.out, "variants.md"), "w") as f:
        f.write(text)
    print(text, end="")


if __name__ == "__main__":
    main()
