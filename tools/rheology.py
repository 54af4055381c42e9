#!/usr/bin/python3
"""Fits and figures of the rheology study from a sweep's results table.

    /usr/bin/python3 tools/rheology.py results/quick [--alpha A] [--include-unsteady]

reads results/quick/results.csv (written by drivers/sweep), fits the forms of the paper's Table 1
(dry mu_eff(I_c), phi(I_c); suspension mu_eff(I_v), phi(I_v); slurry mu_eff(I_s), phi(I_s)),
finds the alpha of I_s = I_v + alpha I_c^2 that collapses the data best, fits f_v(phi) and
f_c(phi) (paper Fig. 2b-c) and compares Eq. 5 with the data. It writes fits.json, fits.md and
PNG figures (fig1.png, fig2.png, fig3.png, eq5.png) into the same folder, with the paper's fit
lines beside ours. The fits use the cases whose run the steady-state test accepted (a run still
dilating or compacting is not on the steady rheology); --include-unsteady fits every finished case.
The figures draw every finished case, the unsteady ones with open symbols.
"""
import argparse
import csv
import json
import math
import os
import sys

import numpy as np
from scipy.optimize import curve_fit

PHI_M = 0.61  # the paper's phi_m in f_v, f_c and Fig. 3d

# ---- Table 1 forms (paper) -----------------------------------------------------------------


def dry_mu(i_c, mu1, mu2, i0):
    return mu1 + (mu2 - mu1) / (1 + i0 / i_c)


def dry_phi(i_c, phi_m, beta):
    return phi_m / (1 + beta * i_c)


def suspension_mu(x, mu1, mu2, i0):
    """x = (I_v, phi): the Boyer et al. form with its I_v + (5/2) phi sqrt(I_v) terms."""
    i_v, phi = x
    return mu1 + (mu2 - mu1) / (1 + i0 / i_v) + i_v + 2.5 * phi * np.sqrt(i_v)


def suspension_phi(i_v, phi_m, beta):
    return phi_m / (1 + beta * np.sqrt(i_v))


def slurry_number(i_c, i_v, alpha):
    """I_s = I_v + alpha I_c^2 (PHYSICS.md)."""
    return i_v + alpha * i_c**2


def slurry_mu(i_s, mu1, mu2, i0):
    return mu1 + (mu2 - mu1) / (1 + np.sqrt(i0 / i_s))


def slurry_phi(i_s, phi_m, beta):
    return phi_m - beta * np.sqrt(i_s)


def power_law(phi, a, b):
    """f(phi) = a (phi_m - phi)^-b, the form of the paper's f_v and f_c."""
    return a * (PHI_M - phi) ** (-b)


PAPER = {  # Table 1 and the Fig. 2 curves
    "dry_mu": [0.27, 0.63, 0.35],
    "dry_phi": [0.61, 0.25],
    "suspension_mu": [0.27, 0.63, 0.05],
    "suspension_phi": [0.61, 0.83],
    "slurry_mu": [0.27, 2.2, 0.25],
    "slurry_phi": [0.61, 0.40],
    "f_v": [1 / 15, 2.0],
    "f_c": [1 / 55, 2.6],
    "alpha": 0.03,
}
NAMES = {
    "dry_mu": ["mu_1c", "mu_2c", "I_co"],
    "dry_phi": ["phi_m", "beta_c"],
    "suspension_mu": ["mu_1v", "mu_2v", "I_vo"],
    "suspension_phi": ["phi_m", "beta_v"],
    "slurry_mu": ["mu_1s", "mu_2s", "I_so"],
    "slurry_phi": ["phi_m", "beta_s1"],
    "f_v": ["a", "b"],
    "f_c": ["a", "b"],
}
FORMS = {
    "dry_mu": dry_mu,
    "dry_phi": dry_phi,
    "suspension_mu": suspension_mu,
    "suspension_phi": suspension_phi,
    "slurry_mu": slurry_mu,
    "slurry_phi": slurry_phi,
    "f_v": power_law,
    "f_c": power_law,
}


def fit(name, x, y, p0=None):
    """Least-squares fit of FORMS[name]; parameters, their standard errors (from the covariance
    scaled by the residual variance) and the RMS residual. None when there are too few points."""
    p0 = PAPER[name] if p0 is None else p0
    n = len(y)
    if n <= len(p0):
        return None
    bounds = (np.zeros(len(p0)), np.full(len(p0), np.inf))  # every parameter is positive
    p, cov = curve_fit(FORMS[name], x, y, p0=p0, bounds=bounds, maxfev=20000)
    resid = y - FORMS[name](x, *p)
    x_max = float(np.max(x[0] if name == "suspension_mu" else x))
    out = {
        "names": NAMES[name],
        "value": [float(v) for v in p],
        "stderr": [float(v) for v in np.sqrt(np.diag(cov))],
        "paper": PAPER[name],
        "points": int(n),
        "rms_residual": float(np.sqrt(np.mean(resid**2))),
        "x_max": x_max,
    }
    # A mu form whose saturation scale I_0 lies far beyond the data has not saturated there:
    # only the initial slope is determined, (mu_2 - mu_1)/I_0 (dry, suspension) or
    # (mu_2 - mu_1)/sqrt(I_0) (slurry), and the fit says so.
    if name.endswith("_mu") and p[2] > 30 * x_max:
        root = name == "slurry_mu"
        out["unsaturated"] = {
            "form": "(mu_2 - mu_1)/sqrt(I_0)" if root else "(mu_2 - mu_1)/I_0",
            "value": float((p[1] - p[0]) / (math.sqrt(p[2]) if root else p[2])),
        }
    return out


def fit_power_law(name, phi, f):
    """f = a (phi_m - phi)^-b fitted as a straight line in log-log, where the data's scatter is
    multiplicative."""
    keep = (phi < PHI_M) & (f > 0) & np.isfinite(f)
    if keep.sum() < 3:
        return None
    x, y = np.log(PHI_M - phi[keep]), np.log(f[keep])
    (slope, icpt), cov = np.polyfit(x, y, 1, cov=True)
    se = np.sqrt(np.diag(cov))
    return {
        "names": NAMES[name],
        "value": [float(math.exp(icpt)), float(-slope)],
        "stderr": [float(math.exp(icpt) * se[1]), float(se[0])],
        "paper": PAPER[name],
        "points": int(keep.sum()),
        "rms_residual": float(np.sqrt(np.mean((y - (icpt + slope * x)) ** 2))),
    }


def best_alpha(i_c, i_v, mu, phi, alphas=None):
    """The alpha for which the slurry forms in I_s = I_v + alpha I_c^2 fit mu_eff and phi best:
    the sum of the two fits' mean squared residuals, each relative to its data's variance."""
    alphas = np.logspace(-3, 0, 61) if alphas is None else alphas
    scores = []
    for a in alphas:
        i_s = slurry_number(i_c, i_v, a)
        score = 0.0
        for name, y in (("slurry_mu", mu), ("slurry_phi", phi)):
            try:
                f = fit(name, i_s, y)
            except RuntimeError:
                f = None
            score += np.inf if f is None else f["rms_residual"] ** 2 / np.var(y)
        scores.append(score)
    scores = np.array(scores)
    return float(alphas[int(np.argmin(scores))]), alphas, scores


# ---- the table ------------------------------------------------------------------------------


def load(folder):
    with open(os.path.join(folder, "results.csv")) as f:
        rows = [r for r in csv.DictReader(f) if r["status"] == "done"]
    if not rows:
        sys.exit(f"rheology: no finished case in {folder}/results.csv")
    cols = {}
    for k in rows[0]:
        try:
            cols[k] = np.array([float(r[k]) for r in rows])
        except ValueError:
            cols[k] = np.array([r[k] for r in rows])
    return cols


def fitted_cases(d, include_unsteady=False):
    """The rows the fits use: the steady ones (a table without a steady column: all)."""
    n = len(d["mu_eff"])
    if include_unsteady or "steady" not in d:
        return np.ones(n, bool)
    return np.asarray(d["steady"]) == "true"


def rows(d, mask):
    return {k: v[mask] for k, v in d.items()}


def analyse(d, alpha=None):
    i_c, i_v, mu, phi = d["I_c"], d["I_v"], d["mu_eff"], d["phi"]
    out = {"cases": int(len(mu))}
    low_v = i_v < 1e-3  # paper: below I_v ~ 1e-3 the flow is dry-like
    low_c = (i_c < 0.1) & (i_v > 0)  # paper: below I_c ~ 0.1 it is suspension-like
    out["dry_mu"] = fit("dry_mu", i_c[low_v], mu[low_v])
    out["dry_phi"] = fit("dry_phi", i_c[low_v], phi[low_v])
    x = np.vstack([i_v[low_c], phi[low_c]])
    out["suspension_mu"] = fit("suspension_mu", x, mu[low_c])
    out["suspension_phi"] = fit("suspension_phi", i_v[low_c], phi[low_c])
    a_best, alphas, scores = best_alpha(i_c, i_v, mu, phi)
    out["alpha_best_collapse"] = a_best
    out["alpha_scan"] = {"alpha": alphas.tolist(), "score": scores.tolist()}
    # How sharply the data pick alpha: the scan's range within 5% of the best score, and whether
    # the best lies on the scan's edge (then the data do not determine it: they lack cases where
    # alpha I_c^2 and I_v compete, i.e. fast flows at small I_v).
    near = alphas[scores <= 1.05 * scores.min()]
    out["alpha_near_best"] = [float(near.min()), float(near.max())]
    out["alpha_at_scan_edge"] = bool(a_best in (alphas[0], alphas[-1]))
    a = a_best if alpha is None else alpha
    out["alpha_used"] = a
    i_s = slurry_number(i_c, i_v, a)
    out["slurry_mu"] = fit("slurry_mu", i_s, mu)
    out["slurry_phi"] = fit("slurry_phi", i_s, phi)
    wet = i_v > 0
    # The imposed sigma, as I_v and I_c are formed with (the measured wall stress fluctuates about
    # it, by tens of percent in a run still dilating): tau_v / (I_v sigma) = tau_v / (eta gamma_dot).
    sigma = d["normal_stress"]
    out["f_v"] = fit_power_law("f_v", phi[wet], d["tau_v"][wet] / (i_v[wet] * sigma[wet]))
    out["f_c"] = fit_power_law("f_c", phi, d["tau_c"] / (i_s * sigma))
    pred = eq5(out, i_c, i_v, phi, a)
    if pred is not None:
        ok = np.isfinite(pred)
        out["eq5"] = {
            "rms_relative_error": float(np.sqrt(np.mean(((pred[ok] - mu[ok]) / mu[ok]) ** 2))),
            "points": int(ok.sum()),
        }
    return out, i_s


def eq5(out, i_c, i_v, phi, alpha):
    """Paper Eq. 5: mu_eff = f_c(phi) alpha I_c^2 + [f_c(phi) + f_v(phi)] I_v, with our f_c, f_v."""
    if out.get("f_c") is None or out.get("f_v") is None:
        return None
    with np.errstate(invalid="ignore"):
        fc = power_law(phi, *out["f_c"]["value"])
        fv = power_law(phi, *out["f_v"]["value"])
    return fc * alpha * i_c**2 + (fc + fv) * i_v


# ---- figures --------------------------------------------------------------------------------

IV_BINS = [  # the paper's Fig. 1 symbol classes of I_v
    (0.5, np.inf, "0.74", "purple"),
    (0.2, 0.5, "0.28", "red"),
    (0.06, 0.2, "0.1", "tomato"),
    (0.01, 0.06, "0.034", "orange"),
    (1e-3, 1e-2, "1e-3..1e-2", "gold"),
    (1e-4, 1e-3, "1e-4..1e-3", "green"),
    (1e-5, 1e-4, "1e-5..1e-4", "lightblue"),
    (0, 1e-5, "<1e-5 (and dry)", "blue"),
]


STEADY = None  # per case: True where the run reached a steady state (set by figures())


def scatter_by_iv(ax, x, y, i_v, yerr=None):
    """Symbols coloured by the paper's I_v classes; open symbols: runs not found steady."""
    steady = np.ones(len(x), bool) if STEADY is None or len(STEADY) != len(x) else STEADY
    for lo, hi, label, color in IV_BINS:
        m = (i_v >= lo) & (i_v < hi) if lo > 0 else i_v < hi
        for st, face in ((True, color), (False, "none")):
            mm = m & (steady == st) & np.isfinite(x)  # x = NaN: no place on a log axis (I_v = 0)
            if mm.any():
                ax.errorbar(x[mm], y[mm], yerr=None if yerr is None else yerr[mm], fmt="o",
                            ms=4, color=color, mfc=face, capsize=2, lw=0.8,
                            label=f"$I_v$ {label}" + ("" if st else " (not steady)"))


def figures(folder, d, out, i_s):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    global STEADY
    i_c, i_v, mu, phi = d["I_c"], d["I_v"], d["mu_eff"], d["phi"]
    mu_err, phi_err = np.nan_to_num(d["mu_eff_err"]), np.nan_to_num(d["phi_err"])
    STEADY = np.asarray(d["steady"]) == "true" if "steady" in d else None

    def lines(ax, name, xs, extra=None):
        args = (xs,) if extra is None else (np.vstack([xs, extra]),)
        ax.plot(xs, FORMS[name](*args, *PAPER[name]), "k--", lw=1, label="paper fit")
        if out.get(name):
            ax.plot(xs, FORMS[name](*args, *out[name]["value"]), "k-", lw=1.2, label="our fit")

    fig, axs = plt.subplots(3, 2, figsize=(10, 12))
    xs = np.logspace(-3.5, 0.3, 200)  # a fallback range when a row has no positive x
    for row, (x, label, mu_name, phi_name) in enumerate(
        [
            (i_c, "$I_c$", "dry_mu", "dry_phi"),
            (i_v, "$I_v$", "suspension_mu", "suspension_phi"),
            (i_s, f"$I_s = I_v + {out['alpha_used']:.3g} I_c^2$", "slurry_mu", "slurry_phi"),
        ]
    ):
        xplot = np.where(x > 0, x, np.nan)
        scatter_by_iv(axs[row, 0], xplot, mu, i_v, mu_err)
        scatter_by_iv(axs[row, 1], xplot, phi, i_v, phi_err)
        pos = x[x > 0]
        grid = np.logspace(np.log10(pos.min()) - 0.5, np.log10(pos.max()) + 0.3, 300) \
            if len(pos) else xs
        phi_line = suspension_phi(grid, *PAPER["suspension_phi"]) if row == 1 else None
        lines(axs[row, 0], mu_name, grid, phi_line)
        lines(axs[row, 1], phi_name, grid)
        axs[row, 1].set_ylim(max(0.3, np.nanmin(phi) - 0.05), 0.65)
        axs[row, 0].set_ylim(0, 1.2 * np.nanmax(mu))
        for c, ylabel in ((0, r"$\mu_{\rm eff}$"), (1, r"$\phi$")):
            axs[row, c].set_xscale("log")
            axs[row, c].set_xlabel(label)
            axs[row, c].set_ylabel(ylabel)
            axs[row, c].set_title(f"({'abcdef'[2 * row + c]})")
    axs[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(folder, "fig1.png"), dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(1, 3, figsize=(15, 4.5))
    scatter_by_iv(axs[0], phi, mu, i_v, mu_err)
    ph = np.linspace(0.40, 0.605, 200)
    b_c, i_co = PAPER["dry_phi"][1], PAPER["dry_mu"][2]
    m1c, m2c = PAPER["dry_mu"][:2]
    m1s, m2s, i_so = PAPER["slurry_mu"]
    b_s = PAPER["slurry_phi"][1]
    axs[0].plot(ph, m1c + (m2c - m1c) / (1 + b_c * i_co * ph / (PHI_M - ph)), "k--", lw=1,
                label="paper line 1 (dry)")
    axs[0].plot(ph, m1s + (m2s - m1s) / (1 + b_s * math.sqrt(i_so) / (PHI_M - ph)), "k-.",
                lw=1, label="paper line 3 (slurry)")
    axs[0].plot(ph, m1s + (m2s - m1s) / (1 + b_s * math.sqrt(i_so) * ph / (PHI_M - ph)), "k-",
                lw=1, label=r"paper line 3 with $\phi$")
    axs[0].set_xlabel(r"$\phi$"), axs[0].set_ylabel(r"$\mu_{\rm eff}$"), axs[0].set_title("(a)")
    axs[0].legend(fontsize=7)
    wet = i_v > 0
    for ax, name, y, m, title, ylabel in (
        (axs[1], "f_v", np.divide(d["tau_v"], i_v * d["normal_stress"],
                                  out=np.full_like(i_v, np.nan), where=wet), wet, "(b)",
         r"$\tau_{v,d} / (I_v \sigma)$"),
        (axs[2], "f_c", d["tau_c"] / (i_s * d["normal_stress"]), np.ones_like(wet), "(c)",
         r"$\tau_{c,d} / (I_s \sigma)$"),
    ):
        with np.errstate(divide="ignore", invalid="ignore"):
            scatter_by_iv(ax, phi[m], y[m], i_v[m])
        ax.plot(ph, power_law(ph, *PAPER[name]), "k--", lw=1, label="paper")
        if out.get(name):
            ax.plot(ph, power_law(ph, *out[name]["value"]), "k-", lw=1.2, label="our fit")
        ax.set_yscale("log"), ax.set_xlabel(r"$\phi$"), ax.set_ylabel(ylabel), ax.set_title(title)
    axs[1].axhline(8, color="gray", ls=":", lw=1, label="8")
    axs[1].legend(fontsize=7)
    inset = axs[2].inset_axes([0.12, 0.55, 0.35, 0.38])
    with np.errstate(divide="ignore", invalid="ignore"):
        inset.plot(phi, d["tau_c"] / (out["alpha_used"] * i_c**2 * d["normal_stress"]), "o",
                   ms=3)
    inset.set_yscale("log")
    inset.set_title(r"$\tau_{c,d}/(\alpha I_c^2\sigma)$", fontsize=7)
    inset.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(os.path.join(folder, "fig2.png"), dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(2, 2, figsize=(10, 8.5))
    scatter_by_iv(axs[0, 0], phi, d["Z_c"], i_v)
    axs[0, 0].set_xlabel(r"$\phi$"), axs[0, 0].set_ylabel("$Z_c$"), axs[0, 0].set_title("(a)")
    axs[0, 0].legend(fontsize=6)
    sc = axs[0, 1].scatter(np.where(wet, i_v, np.nan), d["F"], c=np.log10(i_c), cmap="viridis")
    fig.colorbar(sc, ax=axs[0, 1], label=r"$\log_{10} I_c$")
    axs[0, 1].set_xscale("log"), axs[0, 1].set_xlabel("$I_v$")
    axs[0, 1].set_ylabel(r"$F = (\phi - \phi_{NR})/\phi$"), axs[0, 1].set_title("(b)")
    scatter_by_iv(axs[1, 0], d["phi_NR"], d["Z_c"], i_v)
    pn = np.linspace(0.0, 0.6, 100)
    axs[1, 0].plot(pn, 6.6 * pn, "k-", lw=1, label=r"$6.6\phi_{NR}$")
    pn2 = np.linspace(0.4, 0.6, 50)
    axs[1, 0].plot(pn2, 25.3 * pn2 - 9.5, "k--", lw=1, label=r"$25.3\phi_{NR} - 9.5$")
    axs[1, 0].set_xlabel(r"$\phi_{NR}$"), axs[1, 0].set_ylabel("$Z_c$"), axs[1, 0].set_title("(c)")
    axs[1, 0].legend(fontsize=7)
    scatter_by_iv(axs[1, 1], np.where(phi < PHI_M, PHI_M - phi, np.nan), d["T_g"], i_v)
    axs[1, 1].set_xscale("log"), axs[1, 1].set_yscale("log")
    axs[1, 1].set_xlabel(r"$\phi_m - \phi$"), axs[1, 1].set_ylabel(r"$T_g/(\rho_p\dot\gamma^2 d^2)$")
    axs[1, 1].set_title("(d)")
    fig.tight_layout()
    fig.savefig(os.path.join(folder, "fig3.png"), dpi=110)
    plt.close(fig)

    pred = eq5(out, i_c, i_v, phi, out["alpha_used"])
    if pred is not None:
        fig, ax = plt.subplots(figsize=(5, 5))
        scatter_by_iv(ax, mu, pred, i_v)
        lim = [0.5 * np.nanmin(mu), 1.5 * np.nanmax(mu)]
        ax.plot(lim, lim, "k-", lw=1)
        ax.set_xscale("log"), ax.set_yscale("log")
        ax.set_xlabel(r"measured $\mu_{\rm eff}$"), ax.set_ylabel(r"Eq. 5 $\mu_{\rm eff}$")
        ax.set_title("Eq. 5 with our $f_c$, $f_v$")
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(os.path.join(folder, "eq5.png"), dpi=110)
        plt.close(fig)


def markdown(out):
    left_out = out.get("cases_unsteady_left_out", 0)
    lines = [f"Fitted: {out['cases']} cases" + (f" ({left_out} finished but not found steady left "
                                                 "out; --include-unsteady fits them too)"
                                                 if left_out else "") + ".", "",
             "| fit | parameter | ours | +- | paper |", "|---|---|---|---|---|"]
    for name in ("dry_mu", "dry_phi", "suspension_mu", "suspension_phi", "slurry_mu",
                 "slurry_phi", "f_v", "f_c"):
        f = out.get(name)
        if not f:
            lines.append(f"| {name} | (too few points) | | | |")
            continue
        for n, v, e, p in zip(f["names"], f["value"], f["stderr"], f["paper"]):
            lines.append(f"| {name} ({f['points']} pts) | {n} | {v:.4g} | {e:.2g} | {p:.4g} |")
        if "unsaturated" in f:
            u = f["unsaturated"]
            lines.append(f"| {name} | no saturation within the data (I_0 >> {f['x_max']:.2g}): "
                         f"only {u['form']} is determined | {u['value']:.4g} | | |")
    lines.append(f"| collapse | alpha | {out['alpha_best_collapse']:.3g} | | 0.03 |")
    lo, hi = out["alpha_near_best"]
    lines.append(f"| collapse | alpha within 5% of the best score | {lo:.3g} .. {hi:.3g} | | |")
    if out["alpha_at_scan_edge"]:
        lines.append("| collapse | the best alpha is at the scan's edge: these data do not "
                     "determine it | | | |")
    if "eq5" in out:
        lines.append(f"| Eq. 5 | rms relative error | {out['eq5']['rms_relative_error']:.3g} | | |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="a sweep's output folder (with results.csv)")
    ap.add_argument("--alpha", type=float, help="alpha of I_s for the slurry fits (default: best)")
    ap.add_argument("--include-unsteady", action="store_true",
                    help="fit every finished case, also those whose run was not found steady")
    args = ap.parse_args()
    d = load(args.folder)
    use = fitted_cases(d, args.include_unsteady)
    if not use.any():
        sys.exit(f"rheology: no finished case in {args.folder} was found steady "
                 "(--include-unsteady fits them all)")
    out, _ = analyse(rows(d, use), args.alpha)
    out["cases_unsteady_left_out"] = int((~use).sum())
    i_s = slurry_number(d["I_c"], d["I_v"], out["alpha_used"])
    with open(os.path.join(args.folder, "fits.json"), "w") as f:
        json.dump(out, f, indent=2)
    with open(os.path.join(args.folder, "fits.md"), "w") as f:
        f.write(markdown(out))
    figures(args.folder, d, out, i_s)
    print(markdown(out), end="")
    print(f"rheology: fits.json, fits.md, fig1.png, fig2.png, fig3.png, eq5.png in {args.folder}")


if __name__ == "__main__":
    main()
