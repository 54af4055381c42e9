#!/usr/bin/python3
"""Run time against error: dt from t_c/10 to t_c/200, float and double, each lubrication integrator.

    /usr/bin/python3 tools/time_vs_error.py [--out out/time_vs_error]
                                            [--parts dry,lubricated,far] [--jobs 1]

A. Binary collisions with collide (cases/head_on.toml: two glass beads, R = 0.6 and 0.5 mm,
   head-on at 0.5 m/s):
   the error in the restitution of a collision asked at e = 0.8, and the energy error of an
   elastic one (e = 1), against steps per simulated second (1/dt).
B. Short shear-cell runs (500 dry spheres, 8 x 8 mm, sigma = 200 Pa, u_h = 0.3 m/s, 6 strain
   units): mu_eff and phi against the double run at t_c/200, with their standard errors, against
   the measured cost per simulated second (compression and shear, 1 thread). Every run is
   averaged over the same strain window, from 0.5 to its end (window_means).
Writes table.csv, table.md and time_vs_error.png into --out.
C. Lubricated (part "lubricated"), with each lubrication integrator (explicit Verlet, backward
   Euler), float and double, dt = t_c/10 .. t_c/200 given as dt (force_dt = true: the explicit
   runs above their stability limit are tried, not refused):
   - the wet rebound of the two beads (eta = 0.01 Pa s, from 1.5 mm apart until out of range
     again) against the double explicit run at t_c/1000;
   - short shear-cell runs as in B at eta = 1 Pa s, where the explicit lubrication limit
     (2 m*/sum c, printed by shear_cell) falls inside the dt range: mu_eff and phi against the
     double explicit run at t_c/200, and the cost; a run that fails (blows up) is marked so.
   Writes lubricated.csv, lubricated.md and lubricated.png into --out.
D. The far field (part "far"; shear_cell's far_field_every K: lubrication beyond far_field_gap
   held for K steps): from one prepared, sheared packing per viscosity (FAR_VISCOSITIES; 500
   spheres as in B, double, the default dt), K = 1, 2, 4, 8, 16 and auto (far_field_every = 0)
   as new runs of FAR_STRAIN (shear_cell --from, force_dt = true: a K above the hold's limit is
   tried, not refused), with the far field in one shell beyond gap_min and beyond contact
   (FAR_GAPS), and in four shells beyond contact (far_field_shells = 4, the default: K is the first
   shell's, the wider ones held longer): mu_eff and phi against K = 1 from the same state, K dt
   against the hold's limit (as shear_cell prints it; with shells the largest over them), and the
   cost per simulated second of the shear alone.
   Writes far_field.csv, far_field.md and far_field.png into --out.
"""
import argparse
import concurrent.futures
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


WET_VISCOSITY = 0.01  # Pa s: the wet rebound (Stokes number ~ 30: e_wet ~ 0.6)
WET_START = 2.61e-3  # m: bead 2's centre, 1.5 mm from contact (gap_max 1.25 mm)
WET_DURATION = 1.2e-2  # s: approach and rebound until out of range again
SHEAR_VISCOSITY = 1.0  # Pa s: the explicit limit (~t_c/22) inside the dt range


def scene_text(dt, duration, precision, e, integrator=None):
    """cases/head_on.toml with this run's dt, duration, precision and restitution; with an
    integrator, lubricated (the wet rebound: eta = WET_VISCOSITY, bead 2 at WET_START)."""
    text = open(HEAD_ON).read()
    subs = [("dt", repr(dt)), ("duration", repr(duration)), ("output_interval", repr(duration)),
            ("restitution", repr(e))]
    if integrator:
        subs.append(("kind", f'"lubricated"\n[lubrication]\nviscosity = {WET_VISCOSITY}\n'
                             f'gap_max = 1.25e-3\nintegrator = "{integrator}"'))
    for key, value in subs:
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, count=1, flags=re.M)
        if n != 1:
            sys.exit(f"time_vs_error: {HEAD_ON} has no '{key} =' line")
    if integrator:
        text, n = re.subn(r"^position = \[1\.11e-3, 0\.0, 0\.0\]$",
                          f"position = [{WET_START}, 0.0, 0.0]", text, count=1, flags=re.M)
        if n != 1:
            sys.exit(f"time_vs_error: {HEAD_ON} has no second bead at 1.11e-3 m")
    return text.replace("[run]\n", f'[run]\nprecision = "{precision}"\n', 1)


def hertz_contact_time(v):
    """Hertz t_c = 2.9432 (m*^2 / (R* E*^2 v))^(1/5) for the two beads at relative speed v."""
    rho, e_star = 2650, 1e7 / (2 * (1 - 0.3**2))
    m1, m2 = rho * 4 / 3 * math.pi * 6e-4**3, rho * 4 / 3 * math.pi * 5e-4**3
    m, r = m1 * m2 / (m1 + m2), 6e-4 * 5e-4 / 11e-4
    return 2.9432 * (m * m / (r * e_star * e_star * v)) ** 0.2, m1, m2


def collision(build, out, frac, precision, e, integrator=None):
    t_c, m1, m2 = hertz_contact_time(0.5)
    dt = frac * t_c
    case = os.path.join(out, f"collide_{precision}_{frac}_{e}" + (f"_wet_{integrator}"
                                                                   if integrator else ""))
    os.makedirs(case, exist_ok=True)
    with open(os.path.join(case, "scene.toml"), "w") as f:
        f.write(scene_text(dt, WET_DURATION if integrator else 4 * t_c, precision, e, integrator))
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


TRANSIENT = 0.5  # strain never averaged (shear_cell's transient_strain and window_means)
SHEAR_BASE = ["particles=500", "length_x=0.008", "length_y=0.008", "plots=false", "wall_speed=0.3",
              f"transient_strain={TRANSIENT}"]
# Dry flow is chaotic: runs at different dt decorrelate, and only a long window resolves their
# difference. The lubricated one (C) is overdamped: its runs stay correlated, 1.5 strain suffice.
DRY_STRAIN, LUBRICATED_STRAIN = 6.0, 1.5


def shear(build, out, frac, precision, integrator=None, t_c=None):
    """A short shear run (B; with an integrator, C at SHEAR_VISCOSITY and dt = frac t_c).
    Returns (summary, cost in wall s per simulated s), or (None, error text) if it failed."""
    tag = f"_lub_{integrator}" if integrator else ""
    case = os.path.join(out, f"shear_{precision}_{frac}{tag}" + ("" if integrator else "_long"))
    cmd = [os.path.join(build, "drivers", "shear_cell"), "--out", case]
    sets = SHEAR_BASE + [f"precision={precision}",
                         f"shear_strain={LUBRICATED_STRAIN if integrator else DRY_STRAIN}"]
    if integrator:
        sets += ["model=lubricated", f"viscosity={SHEAR_VISCOSITY}",
                 f"lubrication_integrator={integrator}", f"dt={frac * t_c!r}", "force_dt=true"]
    else:
        sets += [f"dt_fraction={frac}"]
    for s in sets:
        cmd += ["--set", s]
    return run_shear_cell(cmd, case)  # its cost: compression and shear together


def run_shear_cell(cmd, case, start=0.0):
    """Runs shear_cell (`cmd`, writing into `case`) on 1 thread unless its result is there:
    (summary with window means, cost in wall s per simulated s from time `start`), or (None, the
    stop line) for a run that blew up."""
    # A run that blew up (shear_cell stops it: "stopped: ... has left the cell") is a result and
    # kept as such; any other failure is an error of this study. Delete --out to run afresh.
    failed = case + ".failed"
    if os.path.exists(failed):
        return None, open(failed).read()
    if not os.path.exists(os.path.join(case, "summary.json")):
        r = subprocess.run(cmd, capture_output=True, text=True,
                           env=dict(os.environ, OMP_NUM_THREADS="1"))
        if os.path.isdir(case):
            with open(os.path.join(case, "shear_cell.log"), "w") as f:
                f.write(r.stdout)
        if r.returncode != 0:
            lines = (r.stderr + r.stdout).strip().splitlines()
            stop = [l for l in lines if "stopped:" in l]
            if not stop:
                sys.exit(f"time_vs_error: {' '.join(cmd)} failed: " + "\n".join(lines[-5:]))
            with open(failed, "w") as f:
                f.write(stop[-1])
            return None, stop[-1]
    s = json.load(open(os.path.join(case, "summary.json")))
    s.update(window_means(os.path.join(case, "timeseries.csv")))
    return s, s["wall_time_s"] / (s["final"]["time"] - start)


BLOCKS = 5


def window_means(timeseries):
    """mu_eff and phi averaged over one strain window for every run, strain >= TRANSIENT to the
    end (shear_cell's summary averages from where its steady-state test says, which differs
    between runs and moved some averages by 17%), with the standard error of BLOCKS block
    means."""
    rows = [r for r in csv.DictReader(open(timeseries)) if float(r["strain"]) >= TRANSIENT]
    n = len(rows) // BLOCKS  # samples per block; the last len % BLOCKS are left out of both
    if n < 2:
        sys.exit(f"time_vs_error: {timeseries}: {len(rows)} samples past strain {TRANSIENT}; "
                 f"allowed: at least {2 * BLOCKS}")
    out = {}
    for q in ("mu_eff", "phi"):
        v = [float(r[q]) for r in rows[:n * BLOCKS]]
        blocks = [sum(v[k * n:(k + 1) * n]) / n for k in range(BLOCKS)]
        mean = sum(v) / len(v)
        var = sum((b - sum(blocks) / BLOCKS) ** 2 for b in blocks) / (BLOCKS - 1)
        out[q] = {"mean": mean, "stderr": math.sqrt(var / BLOCKS)}
    return out


def lubricated_contact_time(build, out):
    """t_c of the part-C shear scene, as shear_cell prints it (its --check)."""
    cmd = [os.path.join(build, "drivers", "shear_cell"), "--check", "--out",
           os.path.join(out, "check_lub")]
    for s in SHEAR_BASE + ["model=lubricated", f"viscosity={SHEAR_VISCOSITY}",
                           f"shear_strain={LUBRICATED_STRAIN}"]:
        cmd += ["--set", s]
    text = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    t_c = float(re.search(r"\(t_c = ([0-9.eE+-]+) s", text).group(1))
    limit = float(re.search(r"2 m\*/sum\(c\) = ([0-9.eE+-]+) s", text).group(1))
    return t_c, limit


def write_csv(path, rows):
    cols = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("test", "precision",
                                                                          "dt_over_tc"), k))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)


def changes(s, ref):
    """mu_eff and phi of run s (window_means), their errors and their changes against ref."""
    row = {}
    for q in ("mu_eff", "phi"):
        row[q] = s[q]["mean"]
        row[q + "_err"] = s[q]["stderr"] or 0.0
        row[q + "_rel_change"] = (s[q]["mean"] - ref[q]["mean"]) / ref[q]["mean"]
    return row


def shear_cells(r):
    """The mu_eff, phi and cost cells of a shear row of the markdown tables."""
    return (f"{r['mu_eff']:.4f} +- {r['mu_eff_err']:.4f} ({100 * r['mu_eff_rel_change']:+.1f}%) | "
            f"{r['phi']:.4f} +- {r['phi_err']:.4f} ({100 * r['phi_rel_change']:+.2f}%) | "
            f"{r['cost_s_per_sim_s']:.1f} |")


def write_md(path, md):
    with open(path, "w") as f:
        f.write("\n".join(md) + "\n")
    print("\n".join(md))


def figure():
    """Two panels side by side (matplotlib, without a display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(1, 2, figsize=(11, 4.2))


def error_against_cost(ax, rows, marker, tag, **style):
    """|change| of mu_eff (solid) and phi (faint) in % against the cost, for shear rows (no
    error bars: the runs share their start and stay correlated, so their differences are far
    below each run's time-series standard error)."""
    cost = [r["cost_s_per_sim_s"] for r in rows]
    for q, alpha in (("mu_eff", 1.0), ("phi", 0.4)):
        ax.semilogy(cost, [max(100 * abs(r[q + "_rel_change"]), 1e-3) for r in rows], marker,
                    alpha=alpha, label=f"|d {q}|, {tag}", **style)
    ax.set_xscale("log")
    ax.set_xlabel("wall seconds per simulated second (1 thread)")


INTEGRATORS = ("explicit", "implicit")


def lubricated_part(args):
    """Part C: the wet rebound and the eta = 1 Pa s shear cell, per integrator."""
    rows = []
    e_ref, _, _ = collision(args.build, args.out, 0.001, "double", 0.8, "explicit")
    for integrator in INTEGRATORS:
        for precision in ("double", "float"):
            for frac in FRACTIONS:
                e_wet, _, dt = collision(args.build, args.out, frac, precision, 0.8, integrator)
                rows.append({"test": "wet_collision", "integrator": integrator,
                             "precision": precision, "dt_over_tc": frac, "dt_s": dt,
                             "wet_restitution": e_wet,
                             "wet_restitution_error": abs(e_wet - e_ref) / e_ref,
                             "steps_per_sim_s": 1 / dt})
    t_c, limit = lubricated_contact_time(args.build, args.out)
    runs = [(f, p, i) for i in INTEGRATORS for p in ("double", "float") for f in FRACTIONS]
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        done = list(pool.map(lambda r: shear(args.build, args.out, r[0], r[1], r[2], t_c), runs))
    ref = done[runs.index((0.005, "double", "explicit"))][0]
    if ref is None:
        sys.exit("time_vs_error: the reference run (double, explicit, t_c/200) failed")
    for (frac, precision, integrator), (s, cost) in zip(runs, done):
        row = {"test": "lubricated_shear", "integrator": integrator, "precision": precision,
               "dt_over_tc": frac, "dt_s": frac * t_c, "explicit_limit_s": limit}
        if s is None:
            row["failed"] = cost
        else:
            row["cost_s_per_sim_s"] = cost
            row.update(changes(s, ref))
        rows.append(row)
    write_csv(os.path.join(args.out, "lubricated.csv"), rows)
    md = [f"Wet rebound (eta = {WET_VISCOSITY} Pa s), against double explicit at t_c/1000 "
          f"(e_wet = {e_ref:.5f}):", "",
          "| integrator | precision | dt / t_c | e_wet | error |", "|---|---|---|---|---|"]
    for r in rows:
        if r["test"] == "wet_collision":
            md.append(f"| {r['integrator']} | {r['precision']} | 1/{round(1 / r['dt_over_tc'])} | "
                      f"{r['wet_restitution']:.5f} | {r['wet_restitution_error']:.2e} |")
    md += ["", f"Shear cell at eta = {SHEAR_VISCOSITY} Pa s (t_c = {t_c:.3g} s; explicit limit "
           f"2 m*/sum c = {limit:.3g} s = t_c/{t_c / limit:.0f}), against double explicit at "
           f"t_c/200 (mu_eff = {ref['mu_eff']['mean']:.4f}, phi = {ref['phi']['mean']:.4f}):", "",
           "| integrator | precision | dt / t_c | mu_eff (change) | phi (change) | "
           "cost (s per simulated s) |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["test"] != "lubricated_shear":
            continue
        head = f"| {r['integrator']} | {r['precision']} | 1/{round(1 / r['dt_over_tc'])} |"
        if "failed" in r:
            md.append(f"{head} failed: {r['failed'][:90]} | | |")
        else:
            md.append(f"{head} {shear_cells(r)}")
    write_md(os.path.join(args.out, "lubricated.md"), md)
    fig, axs = figure()
    styles = {("explicit", "double"): "o-", ("explicit", "float"): "s--",
              ("implicit", "double"): "^-", ("implicit", "float"): "v--"}
    colors = dict(zip(styles, ("C0", "C1", "C2", "C3")))
    for (integrator, precision), mk in styles.items():
        color = colors[(integrator, precision)]
        c = [r for r in rows if r["test"] == "wet_collision" and r["integrator"] == integrator
             and r["precision"] == precision]
        axs[0].loglog([r["steps_per_sim_s"] for r in c],
                      [max(r["wet_restitution_error"], 1e-12) for r in c], mk, color=color,
                      label=f"{integrator}, {precision}")
        sh = [r for r in rows if r["test"] == "lubricated_shear" and "failed" not in r
              and r["integrator"] == integrator and r["precision"] == precision]
        error_against_cost(axs[1], sh, mk, f"{integrator}, {precision}", color=color)
    axs[0].set_xlabel("steps per simulated second (1/dt)")
    axs[0].set_ylabel("relative error in e_wet")
    axs[0].set_title(f"wet rebound, eta = {WET_VISCOSITY} Pa s (dt = t_c/10 .. t_c/200)")
    axs[0].legend(fontsize=7)
    axs[1].set_ylabel("% change against double explicit, t_c/200")
    axs[1].set_title(f"shear cell, 500 spheres, eta = {SHEAR_VISCOSITY} Pa s "
                     "(failed runs left out)", fontsize=10)
    axs[1].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "lubricated.png"), dpi=110)
    print(f"time_vs_error: lubricated.csv, lubricated.md, lubricated.png in {args.out}")


# Pa s: the dt is contact-limited at all four, the hold's limit (auto's K) falls from 8 to 1.
FAR_VISCOSITIES = (0.03, 0.1, 0.3, 1.0)
FAR_EVERY = (1, 2, 4, 8, 16, 0)  # 0: auto (shear_cell picks K; its summary says which)
FAR_STRAIN = 3.0  # of each run from the prepared state (averaged from TRANSIENT on)
# far_field_gap: gap_min, or 0 m (the default: every pair not in contact is far).
FAR_GAPS = {"gap_min": "gap_min", "0": "contact"}
# far_field_shells: one (as above), and four beyond contact (the default).
FAR_SHELLS = 4
# The noise floor: K = 1 again with dt larger by this factor. Flow decorrelates runs that differ in
# the last bits (chaos, strongest in the near-dry flow at small eta), so a change of K smaller than
# this run's change from K = 1 is not resolved by the window.
NUDGE = 1 + 1e-6


def far_run(args, eta, every, gap, nudge=False, shells=1):
    """One run of part D: (summary with window means, cost, K dt / limit), or (None, the stop
    line, K dt / limit); the ratio (the largest over the shells) is None where no far field
    ran."""
    prep = os.path.join(args.out, f"far_prep_{eta}")
    case = os.path.join(args.out, f"far_{eta}_{every or 'auto'}" +
                        ("" if gap == "gap_min" else f"_gap{gap}") + ("_nudged" if nudge else "") +
                        ("" if shells == 1 else f"_shells{shells}"))
    cmd = [os.path.join(args.build, "drivers", "shear_cell"), "--from", prep, "--out", case]
    sets = [f"far_field_every={every}", f"far_field_gap={gap}", f"far_field_shells={shells}",
            f"shear_strain={FAR_STRAIN}", "transient_strain=0", "force_dt=true"]
    state = json.load(open(os.path.join(prep, "summary.json")))
    if nudge:
        sets.append(f"dt={state['dt'] * NUDGE!r}")
    for s in sets:
        cmd += ["--set", s]
    # The cost of the shear from the state.
    s, cost_or_stop = run_shear_cell(cmd, case, state["final"]["time"])
    # shear_cell prints the hold and its limit before it steps, so a run that blew up has them.
    log = os.path.join(case, "shear_cell.log")
    held = re.findall(r"held for \d+ steps \((\S+) s; the limit is (\S+) s\)",
                      open(log).read()) if os.path.exists(log) else []
    ratio = max(float(h) / float(limit) for h, limit in held) if held else None
    return s, cost_or_stop, ratio


def far_part(args):
    """Part D: the far field's hold K against its error and cost, per viscosity."""
    base = SHEAR_BASE[:-1] + ["transient_strain=0", "model=lubricated"]
    for eta in FAR_VISCOSITIES:  # the prepared states: compressed, then sheared by one strain
        prep = os.path.join(args.out, f"far_prep_{eta}")
        if not os.path.exists(os.path.join(prep, "checkpoint.bin")):
            cmd = [os.path.join(args.build, "drivers", "shear_cell"), "--out", prep]
            for s in base + [f"viscosity={eta}", "shear_strain=1", "far_field_every=1"]:
                cmd += ["--set", s]
            subprocess.run(cmd, check=True, capture_output=True,
                           env=dict(os.environ, OMP_NUM_THREADS="1"))
    # K = 1 has no far field: one reference per viscosity, and its nudged twin.
    runs = [(eta, k, g, False, 1) for eta in FAR_VISCOSITIES for g in FAR_GAPS for k in FAR_EVERY
            if k != 1 or g == "gap_min"]
    runs += [(eta, k, "0", False, FAR_SHELLS) for eta in FAR_VISCOSITIES for k in FAR_EVERY
             if k != 1]
    runs = sorted(runs + [(eta, 1, "gap_min", True, 1) for eta in FAR_VISCOSITIES],
                  key=lambda r: FAR_VISCOSITIES.index(r[0]))
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        done = list(pool.map(lambda r: far_run(args, *r), runs))
    rows, refs = [], {}
    for (eta, every, gap, nudge, shells), (s, cost, ratio) in zip(runs, done):
        if every == 1 and not nudge:
            if s is None:
                sys.exit(f"time_vs_error: the reference run (eta = {eta}, K = 1) failed")
            refs[eta] = s
        row = {"test": "far_field", "viscosity": eta, "far_field_every": every,
               "far_from": FAR_GAPS[gap], "shells": shells, "auto": every == 0, "nudged": nudge}
        if ratio is not None:
            row["hold_over_limit"] = ratio
        if s is None:
            row["failed"] = cost
        else:
            row["far_field_every"] = s["far_field_every"]  # auto's pick (the first shell's)
            # Each shell's hold and gap, as the run took them.
            row["holds"] = "/".join(str(h["every"]) for h in s["far_field"]) or "1"
            row["shell_gaps_mm"] = "/".join(f"{h['gap_m'] * 1e3:.3g}" for h in s["far_field"])
            row["dt_s"] = s["dt"]
            row["cost_s_per_sim_s"] = cost
            row.update(changes(s, refs[eta]))
        if row["far_field_every"] == 1:
            row["far_from"] = "none"  # no far field ran (K = 1, or auto's pick)
        rows.append(row)
    write_csv(os.path.join(args.out, "far_field.csv"), rows)
    md = ["| eta (Pa s) | far beyond | shells | K | holds (shell gaps, mm) | K dt / limit | dt (s) | "
          "mu_eff (change vs K = 1) | phi (change) | cost (s per simulated s) |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        k = f"auto: {r['far_field_every']}" if r["auto"] else r["far_field_every"]
        if r["nudged"]:
            k = f"1, dt x (1 + {NUDGE - 1:.0e})"
        ratio = f"{r['hold_over_limit']:.2f}" if "hold_over_limit" in r else ""
        holds = f"{r['holds']} ({r['shell_gaps_mm']})" if r.get("shell_gaps_mm") else ""
        head = (f"| {r['viscosity']} | {r['far_from']} | {r['shells']} | {k} | {holds} | "
                f"{ratio} |")
        if "failed" in r:
            md.append(f"{head} | failed: {r['failed'][:90]} | | |")
        else:
            md.append(f"{head} {r['dt_s']:.3g} | {shear_cells(r)}")
    write_md(os.path.join(args.out, "far_field.md"), md)
    fig, axs = figure()
    styles = [(eta, g, n, mk) for eta, m in zip(FAR_VISCOSITIES, ("o", "s", "^", "v"))
              for g, n, mk in zip(list(FAR_GAPS.values()) + ["contact"], (1, 1, FAR_SHELLS),
                                  (m + "-", m + ":", m + "--"))]
    for eta, far_from, shells, mk in styles:
        sh = [r for r in rows if r["viscosity"] == eta and "failed" not in r and
              not r["auto"] and not r["nudged"] and
              (r["far_field_every"] == 1 and r["shells"] == 1 or
               r["far_from"] == far_from and r["shells"] == shells)]
        k = [r["far_field_every"] for r in sh]
        cost = [r["cost_s_per_sim_s"] for r in sh]
        tag = f"eta = {eta} Pa s, far beyond {far_from}" + (f", {shells} shells" if shells > 1 else "")
        axs[0].plot(k, [c / cost[0] for c in cost], mk, label=tag)
        error_against_cost(axs[1], sh, mk, tag)
    axs[0].set_xscale("log", base=2)
    axs[0].set_xlabel("far_field_every K")
    axs[0].set_ylabel("cost against K = 1")
    axs[0].set_title("shear cell, 500 spheres: cost of the shear")
    axs[0].legend(fontsize=7)
    axs[1].set_ylabel("% change against K = 1 from the same state")
    axs[1].set_title("error against cost (K = 1..16; failed runs left out)", fontsize=10)
    axs[1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "far_field.png"), dpi=110)
    print(f"time_vs_error: far_field.csv, far_field.md, far_field.png in {args.out}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "time_vs_error"))
    ap.add_argument("--build", default=os.path.join(ROOT, "build", "release"))
    ap.add_argument("--parts", default="dry,lubricated,far",
                    help="dry (A, B: table, time_vs_error.png), lubricated (C), far (D)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="shear runs of parts C and D at once (each on 1 thread; costs then "
                         "shared)")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    parts = set(args.parts.split(","))
    if not parts <= {"dry", "lubricated", "far"}:
        sys.exit(f"time_vs_error: --parts {args.parts}: allowed: dry, lubricated, far")
    if "far" in parts:
        far_part(args)
    if "lubricated" in parts:
        lubricated_part(args)
    if "dry" in parts:
        dry_part(args)


def dry_part(args):
    """Parts A and B: the dry collisions and shear runs."""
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
            row.update(changes(s, ref))
            rows.append(row)
    write_csv(os.path.join(args.out, "table.csv"), rows)
    md = ["| precision | dt / t_c | restitution error | elastic energy error |", "|---|---|---|---|"]
    for r in rows:
        if r["test"] == "collision":
            md.append(f"| {r['precision']} | 1/{round(1 / r['dt_over_tc'])} | "
                      f"{r['restitution_error']:.2e} | {r['elastic_energy_error']:.2e} |")
    md += ["", "| precision | dt / t_c | mu_eff (change vs double t_c/200) | phi (change) | "
           "cost (s per simulated s) |", "|---|---|---|---|---|"]
    for r in rows:
        if r["test"] == "shear":
            md.append(f"| {r['precision']} | 1/{round(1 / r['dt_over_tc'])} | {shear_cells(r)}")
    write_md(os.path.join(args.out, "table.md"), md)
    fig, axs = figure()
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
