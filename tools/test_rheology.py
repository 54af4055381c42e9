#!/usr/bin/python3
"""The fitting code of tools/rheology.py recovers known parameters from synthetic data drawn
from the Table 1 forms with noise (ctest: test_rheology).

Each scene draws 40 points with 1% Gaussian relative noise from a fixed seed. The claim checked:
each fitted parameter lies within 4 of its reported standard errors of the true value (for a
correct fit and honest errors, a 4-sigma miss has probability ~6e-5 per parameter), and the
standard error itself is small enough to mean something (below 20% of the value).
"""
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import rheology as rh  # noqa: E402

rng = np.random.default_rng(7)
failures = []


def noisy(y):
    return y * (1 + 0.01 * rng.standard_normal(y.shape))


def check(name, result, truth):
    if result is None:
        failures.append(f"{name}: no fit")
        return
    for n, v, e, t in zip(result["names"], result["value"], result["stderr"], truth):
        ok = abs(v - t) <= 4 * e + 1e-9 * abs(t) and e < 0.2 * abs(t)  # + round-off floor
        print(f"{name:15s} {n:8s} true {t:.4g} fitted {v:.4g} +- {e:.2g} {'ok' if ok else 'FAIL'}")
        if not ok:
            failures.append(f"{name}.{n}: {v} +- {e}, true {t}")


# Scene 1: the dry forms over I_c = 1e-3..1 with parameters away from the paper's start values.
i_c = np.logspace(-3, 0, 40)
truth = {"dry_mu": [0.30, 0.70, 0.20], "dry_phi": [0.60, 0.30]}
check("dry_mu", rh.fit("dry_mu", i_c, noisy(rh.dry_mu(i_c, *truth["dry_mu"]))), truth["dry_mu"])
check("dry_phi", rh.fit("dry_phi", i_c, noisy(rh.dry_phi(i_c, *truth["dry_phi"]))),
      truth["dry_phi"])

# Scene 2: the suspension forms over I_v = 1e-5..1 (phi from its own form, as in a real run).
i_v = np.logspace(-5, 0, 40)
phi_v = rh.suspension_phi(i_v, 0.59, 0.9)
check("suspension_mu",
      rh.fit("suspension_mu", np.vstack([i_v, phi_v]),
             noisy(rh.suspension_mu((i_v, phi_v), 0.30, 0.60, 0.02))), [0.30, 0.60, 0.02])
check("suspension_phi", rh.fit("suspension_phi", i_v, noisy(phi_v)), [0.59, 0.9])

# Scene 3: the slurry forms; the data are generated on a grid of (I_c, I_v) with alpha = 0.05,
# and the collapse scan must find that alpha within one step of its grid (0.05 decades).
ic, iv = [g.ravel() for g in np.meshgrid(np.logspace(-2.5, 0, 8), np.r_[1e-6, np.logspace(-4, 0, 4)])]
i_s = iv + 0.05 * ic**2
mu_s, phi_s = noisy(rh.slurry_mu(i_s, 0.3, 1.5, 0.1)), noisy(rh.slurry_phi(i_s, 0.6, 0.5))
check("slurry_mu", rh.fit("slurry_mu", i_s, mu_s), [0.3, 1.5, 0.1])
check("slurry_phi", rh.fit("slurry_phi", i_s, phi_s), [0.6, 0.5])
a_best, _, _ = rh.best_alpha(ic, iv, mu_s, phi_s)
ok = abs(np.log10(a_best / 0.05)) <= 0.051
print(f"best alpha: true 0.05 found {a_best:.4g} {'ok' if ok else 'FAIL'}")
if not ok:
    failures.append(f"alpha {a_best}")

# Scene 4: f(phi) = a (phi_m - phi)^-b with the paper's f_c (multiplicative noise, log-log fit).
phi = np.linspace(0.45, 0.60, 40)
check("f_c", rh.fit_power_law("f_c", phi, noisy(rh.power_law(phi, 1 / 55, 2.6))), [1 / 55, 2.6])

# Scene 5: the whole pipeline on a synthetic results table (writes fits and the four PNGs).
with tempfile.TemporaryDirectory() as tmp:
    # normal_stress: the imposed sigma, which I_v is formed with; sigma: the measured wall
    # stress, here 30% off it, which the stress ratios must not mix in.
    cols = ["case", "status", "I_c", "I_v", "mu_eff", "mu_eff_err", "phi", "phi_err",
            "normal_stress", "sigma", "tau_c", "tau_v", "Z_c", "phi_NR", "F", "T_g"]
    with open(os.path.join(tmp, "results.csv"), "w") as f:
        f.write(",".join(cols) + "\n")
        for k in range(len(ic)):
            m, p = rh.slurry_mu(i_s[k], 0.3, 1.5, 0.1), rh.slurry_phi(i_s[k], 0.6, 0.5)
            tau_v = 200 * iv[k] * rh.power_law(p, 1 / 15, 2)
            row = [f"c{k}", "done", ic[k], iv[k], m, 0.01, p, 0.001, 200, 260, 200 * m - tau_v,
                   tau_v, 4, p - 0.05, 0.1, 1.0]
            f.write(",".join(str(v) for v in row) + "\n")
    d = rh.load(tmp)
    out, i_s2 = rh.analyse(d)
    # Data made with alpha = 0.05 determine it: not on the scan's edge, and the near-best range
    # holds 0.05 to within one step of the scan's grid (0.05 decades, a factor 1.122).
    lo, hi = out["alpha_near_best"]
    print(f"alpha within 5% of the best score: {lo:.3g}..{hi:.3g}, at the edge: "
          f"{out['alpha_at_scan_edge']}")
    if out["alpha_at_scan_edge"] or not (lo <= 0.05 * 1.123 and hi >= 0.05 / 1.123):
        failures.append(f"alpha range {lo}..{hi}, at the edge {out['alpha_at_scan_edge']}")
    rh.figures(tmp, d, out, i_s2)
    for png in ("fig1.png", "fig2.png", "fig3.png", "eq5.png"):
        if not os.path.getsize(os.path.join(tmp, png)) > 10000:
            failures.append(f"{png} missing or empty")
    check("f_v (pipeline)", out["f_v"], [1 / 15, 2])

# Scene 6: the fits use the steady cases only. 40 steady rows of the dry form and 10 rows a
# steady-state test rejected, their mu_eff 1.5x (a layer still dilating): read back from a
# table, the default selection fits the 40 and recovers the parameters; --include-unsteady's
# selection takes all 50.
with tempfile.TemporaryDirectory() as tmp:
    ic6 = np.r_[np.logspace(-3, 0, 40), np.logspace(-2, -1, 10)]
    mu6 = noisy(rh.dry_mu(ic6, *truth["dry_mu"])) * np.r_[np.ones(40), 1.5 * np.ones(10)]
    with open(os.path.join(tmp, "results.csv"), "w") as f:
        f.write("case,status,I_c,I_v,mu_eff,phi,steady\n")
        for k in range(len(ic6)):
            f.write(f"c{k},done,{ic6[k]!r},0,{mu6[k]!r},0.6,{'true' if k < 40 else 'false'}\n")
    d6 = rh.load(tmp)
    use = rh.fitted_cases(d6)
    if use.sum() != 40 or rh.fitted_cases(d6, include_unsteady=True).sum() != 50:
        failures.append(f"fitted_cases: {use.sum()} steady of 50")
    steady = rh.rows(d6, use)
    check("dry_mu (steady)", rh.fit("dry_mu", steady["I_c"], steady["mu_eff"]), truth["dry_mu"])

if failures:
    print("FAILED:", *failures, sep="\n  ")
    sys.exit(1)
print("all fits recovered their parameters")
