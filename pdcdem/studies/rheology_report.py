"""The rheology study's report: report.md (a computed summary first), PNG figures and CSVs."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import rheology_criteria as crit
from . import rheology_sources as src
from .rheology import SOFT_GUARD


def _f(v, spec=".3g"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def _pm(m, e, spec=".3f"):
    return f"{_f(m, spec)} ± {_f(e, spec)}"


# ---------------------------------------------------------------------------------- CSVs
def write_csvs(out: Path, plan, results) -> list:
    from .paper import write_csv
    names = []
    rows = []
    for lab, r in sorted(results["runs"].items(), key=lambda kv: (kv[1]["case"].group, kv[1]["case"].inertial)):
        c = r["case"]
        base = [lab, c.setup, c.method, c.points or "", c.mu, c.kappa, c.inertial, "yes" if r["steady"] else "no",
                r.get("steady_start_strain", ""), r["energy_error"]]
        vals = []
        for q in ("inertial", "mu", "phi", "coordination", "coordination_2", "sliding", "antisymmetric_over_p",
                  "pressure", "shear_fraction", "wall_p_ratio", "wall_mu"):
            m, e = r["means"][q] if r["steady"] else ("", "")
            vals += [m, e]
        band = r.get("band") or {}
        vals += [band.get(k, "") for k in ("width", "width_d", "low", "high", "max_rate", "share")]
        rows.append(base + vals)
    head = ["run", "setup", "method", "points", "mu_p", "kappa", "target_I", "steady", "steady_from_strain",
            "energy_balance_relative_error"]
    for q in ("I", "mu", "phi", "Z", "Z_no_rattlers", "sliding_fraction", "antisymmetric_over_P", "P_bulk",
              "bulk_shear_fraction", "top_wall_normal_stress_over_P", "wall_mu"):
        head += [q, q + "_err"]
    head += ["band_width_over_H", "band_width_d", "band_low_y_over_H", "band_high_y_over_H", "band_max_rate",
             "band_share_of_velocity_change"]
    write_csv(out / "rheology_points.csv", head, rows)
    names.append("rheology_points.csv")
    fits = []
    for g, s in results["series"].items():
        if s["fit_mu"] is not None:
            f = s["fit_mu"]
            fits.append((g, "mu(I) = mu_s + (mu_2 - mu_s)/(I_0/I + 1)", "mu_s", f["mu_s"], f.error("mu_s"), f.chi2, f.dof,
                         "yes" if f.bounded else "no"))
            fits.append((g, "", "mu_2", f["mu_2"], f.error("mu_2"), "", "", ""))
            fits.append((g, "", "I_0", f["I_0"], f.error("I_0"), "", "", ""))
        if s["fit_phi"] is not None:
            f = s["fit_phi"]
            fits.append((g, f"phi(I) = phi_max - a I (I <= {crit.REFERENCE_MAX_I:g})", "phi_max", f["phi_max"],
                         f.error("phi_max"), f.chi2, f.dof, "yes"))
            fits.append((g, "", "a", f["a"], f.error("a"), "", "", ""))
    write_csv(out / "rheology_fits.csv", ("series", "law", "parameter", "value", "standard_error", "chi2", "dof", "bounded"),
              fits)
    names.append("rheology_fits.csv")
    rows = []
    for lab, r in results["runs"].items():
        st = r["settle"]
        if st is None:
            continue
        for start, tests in st.tests.items():
            for q, d in tests.items():
                rows.append((lab, q, start * r["rate"], d.end * r["rate"], d.mean, d.error, d.drift, d.drift_error,
                             "yes" if d.steady else "no"))
    write_csv(out / "rheology_steady.csv", ("run", "quantity", "start_strain", "end_strain", "mean", "standard_error",
                                            "drift", "drift_standard_error", "steady"), rows)
    names.append("rheology_steady.csv")
    rows = []
    for c in results["comparisons"]:
        for q in ("mu", "phi", "coordination", "antisymmetric_over_p"):
            if q in c:
                d = c[q]
                rows.append((c["kind"], c["a"], c["b"], c["inertial"], c["kappa"], q, d["difference"], d["error"],
                             d["relative"], d["verdict"]))
        if "not_steady" in c:
            rows.append((c["kind"], c["a"], c["b"], c["inertial"], c["kappa"], "", "", "", "",
                         "not compared: not steady " + " ".join(c["not_steady"])))
    write_csv(out / "rheology_comparisons.csv", ("comparison", "run_a", "run_b", "target_I", "kappa", "quantity",
                                                 "a_minus_b", "standard_error", "relative", "verdict"), rows)
    names.append("rheology_comparisons.csv")
    rows = []
    for lab, r in results["runs"].items():
        if r["steady"]:
            y, v, h = r["profile"]
            for yy, vv in zip(y, v):
                if np.isfinite(vv):
                    rows.append((lab, r["case"].inertial, yy, yy / h, vv))
    write_csv(out / "rheology_profiles.csv", ("run", "target_I", "y", "y_over_H", "velocity_over_wall_speed_difference"),
              rows)
    names.append("rheology_profiles.csv")
    rows = []
    for lab, r in results["runs"].items():
        w = r["windows"]
        for k in range(len(w["time"])):
            rows.append((lab, w["time"][k], r["strain"][k], *(w[q][k] for q in ("mu", "phi", "pressure", "inertial",
                                                                                  "coordination"))))
    write_csv(out / "rheology_windows.csv", ("run", "time", "strain_after_settling", "mu", "phi", "P_bulk", "I", "Z"),
              rows)
    names.append("rheology_windows.csv")
    return names


# ------------------------------------------------------------------------------- figures
def figures(out: Path, results) -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..analysis.rheology import mu_of_i
    names = []
    series = results["series"]
    ii = np.geomspace(5e-4, 0.5, 200)
    markers = "osD^v<>p*hX"
    for q, label, fname in (("mu", r"$\mu = \tau / P$", "mu_of_I.png"), ("phi", r"$\phi$", "phi_of_I.png"),
                            ("coordination", "Z (contacts per grain)", "Z_of_I.png"),
                            ("antisymmetric_over_p", r"$(\sigma_{xy} - \sigma_{yx}) / 2P$", "antisymmetric_of_I.png")):
        fig, ax = plt.subplots(figsize=(7, 4.8))
        drawn = False
        for k, (g, s) in enumerate(sorted(series.items())):
            if not len(s["steady_labels"]):
                continue
            line = ax.errorbar(s["inertial"], s[q], xerr=s["inertial_err"], yerr=s[q + "_err"], fmt=markers[k % 11],
                               ms=4, capsize=2, label=g, alpha=0.85)
            drawn = True
            colour = line[0].get_color()
            if q == "mu" and s["fit_mu"] is not None:
                f = s["fit_mu"]
                ax.plot(ii, mu_of_i(ii, f["mu_s"], f["mu_2"], f["I_0"]), "-", color=colour, lw=0.8)
            if q == "phi" and s["fit_phi"] is not None:
                f = s["fit_phi"]
                jj = ii[ii <= crit.REFERENCE_MAX_I]
                ax.plot(jj, f["phi_max"] - f["a"] * jj, "-", color=colour, lw=0.8)
        if q in ("mu", "phi"):
            jj = ii[ii <= crit.REFERENCE_MAX_I]
            ref = crit.da_cruz_mu(jj) if q == "mu" else crit.da_cruz_phi(jj)
            ax.plot(jj, ref, "k--", lw=1.2, label="da Cruz et al. 2005 (2D disks, mu_p = 0.4)")
            tol = crit.MU_TOLERANCE * ref if q == "mu" else crit.PHI_TOLERANCE
            ax.fill_between(jj, ref - tol, ref + tol, color="0.85", zorder=0, label="criterion's tolerance")
            if q == "phi":
                kk = ii[ii <= src.GDR_MIDI["phi_at"][0]]
                ax.plot(kk, src.gdr_midi_phi(kk), "k:", lw=1.2,
                        label="GDR MiDi 2004, plane shear (Fig. 2f: 0.85 at I ~ 0, 0.80 at I ~ 0.1)")
        ax.set_xscale("log")
        ax.set_xlabel("inertial number I (measured in the bulk)")
        ax.set_ylabel(label)
        if drawn or q in ("mu", "phi"):
            ax.legend(fontsize=6.5, loc="best")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=130)
        plt.close(fig)
        names.append(fname)
    # velocity profiles: the reference series (walls) and the Lees-Edwards runs, u / V against y / H
    ref = results["reference_group"]
    panels = [(g, sr) for g, sr in sorted(series.items()) if sr["steady_labels"] and
              (g == ref or sr["case"].setup == "lees_edwards")]
    if panels:
        fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.8), squeeze=False)
        cmap = plt.get_cmap("viridis")
        for ax, (g, sr) in zip(axes[0], panels):
            labs = sr["steady_labels"]
            for k, lab in enumerate(labs):
                r = results["runs"][lab]
                y, v, h = r["profile"]
                ok = np.isfinite(v) & (y >= 0) & (y <= h)
                band = r.get("band") or {}
                ax.plot(v[ok], y[ok] / h, "-o", ms=2.5, color=cmap(k / max(1, len(labs) - 1)),
                        label=f"I = {r['means']['inertial'][0]:.2g} (band {_f(band.get('width'), '.2f')} H)")
            ax.plot([-0.5, 0.5], [0, 1], "k:", lw=1, label="uniform shear")
            walls = sr["case"].setup == "plane_shear"
            ax.set_xlabel("u_x / (V_top - V_bottom)" if walls else "u_x / (gamma_dot L_y)")
            ax.set_ylabel("y / H (wall lines at 0 and 1)" if walls else "y / L_y")
            ax.set_title(g, fontsize=8)
            ax.legend(fontsize=6.5)
            ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "velocity_profiles.png", dpi=130)
        plt.close(fig)
        names.append("velocity_profiles.png")
    # the steady test of every run: mu and phi against strain, the steady start marked
    runs = results["runs"]
    if runs:
        fig, axes = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True)
        for lab, r in sorted(runs.items()):
            w = r["windows"]
            for ax, q in zip(axes, ("mu", "phi")):
                line, = ax.plot(r["strain"], w[q], "-", lw=0.8, alpha=0.8)
                if r["steady"]:
                    ax.axvline(r["steady_start_strain"], color=line.get_color(), lw=0.5, ls=":")
        axes[0].set_ylabel("bulk mu per window")
        axes[1].set_ylabel("bulk phi per window")
        axes[1].set_xlabel("shear strain (nominal)")
        axes[0].set_title("every run; dotted: its steady start (none: not steady)", fontsize=8)
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "steady_series.png", dpi=130)
        plt.close(fig)
        names.append("steady_series.png")
    return names


# -------------------------------------------------------------------------------- report
def summary_lines(plan, manifest, results) -> list:
    """The plain summary, computed from the verdicts."""
    runs = results["runs"]
    n_done, n_plan = len(runs) + len(results["failed"]), len(plan.cases)
    n_steady = sum(r["steady"] for r in runs.values())
    L = []
    finished = "finished" in manifest
    L.append(f"- **What ran:** {n_done} of the plan's {n_plan} runs ({plan.name})"
             + ("" if finished and n_done == n_plan else "; the study stopped (or is still running) before the rest")
             + (f" in {manifest['elapsed'] / 60:.1f} min elapsed ({manifest.get('parallel', 2)} runs at a time, one "
                f"rank each, on {manifest.get('machine', {}).get('cores')} cores)" if finished and "elapsed" in manifest
                else "")
             + f"; {n_steady} of them reached a statistically steady state, the others are marked and left out"
             + (f"; {len(results['failed'])} of them were stopped by the code's guards (listed below: "
                + ", ".join(sorted(results["failed"])) + ")" if results["failed"] else "") + ".")
    pub = results["published"]
    for q, name in (("mu", "mu(I)"), ("phi", "phi(I)")):
        if q in pub:
            v = pub[q]
            L.append(f"- **{name} against da Cruz et al. (2005), 2D disks, mu_p = 0.4:** {v['verdict']} ({v['why']}; "
                     f"mean relative deviation {_f(100 * v['mean_relative_deviation'], '+.1f')}%).")
    ref_s = results["series"].get(results["reference_group"]) if results["reference_group"] else None
    gdr = (f"; our fit's phi_max = {_pm(ref_s['fit_phi']['phi_max'], ref_s['fit_phi'].error('phi_max'))}"
           if ref_s is not None and ref_s["fit_phi"] is not None else "")
    L.append(f"- **GDR MiDi (2004):** no criterion was fixed for it before the runs (none of its numbers had been "
             f"found), so no verdict: its plane-shear solid fraction is 0.85 at I ~ 0 and 0.80 at I ~ 0.1 "
             f"({src.GDR_MIDI['arxiv']}, Fig. 2f){gdr}; it gives mu_eff(I) in words only (see 'Against published 2D "
             "results').")
    for g, s in sorted(results["series"].items()):
        f = s["fit_mu"]
        if f is not None:
            L.append(f"- **Fit, {g}:** mu_s = {_pm(f['mu_s'], f.error('mu_s'))}, mu_2 = {_pm(f['mu_2'], f.error('mu_2'))}, "
                     f"I_0 = {_pm(f['I_0'], f.error('I_0'), '.3g')}" + ("" if f.bounded else " (I_0 not bounded by the data)")
                     + (f"; phi_max = {_pm(s['fit_phi']['phi_max'], s['fit_phi'].error('phi_max'))}, "
                        f"a = {_pm(s['fit_phi']['a'], s['fit_phi'].error('a'), '.2f')}" if s["fit_phi"] is not None else ""))
    dc = [c for c in results["comparisons"] if c["kind"].startswith("DCDEM") and "mu" in c]
    if dc:
        parts = [f"{c['kind']} at I = {c['inertial']:g}, kappa = {c['kappa']:.0e}: {_f(c['mu']['difference'], '+.3f')} "
                 f"± {_f(c['mu']['error'], '.3f')} ({c['mu']['verdict']})" for c in dc]
        n_diff = sum(c["mu"]["verdict"] == "differs" for c in dc)
        L.append(f"- **DCDEM against DEM, mu at the same I:** {n_diff} of {len(dc)} pairs differ at 95%. "
                 + "; ".join(parts) + ".")
    else:
        L.append("- **DCDEM against DEM:** no pair of steady runs yet.")
    st = [c for c in results["comparisons"] if c["kind"].startswith("kappa") and "mu" in c]
    if st:
        L.append("- **Stiffness:** " + "; ".join(f"{c['kind']} at I = {c['inertial']:g}: mu "
                                               f"{_f(c['mu']['difference'], '+.3f')} ± {_f(c['mu']['error'], '.3f')} "
                                               f"({c['mu']['verdict']})" for c in st) + ".")
    le = [c for c in results["comparisons"] if c["kind"].startswith("Lees-Edwards") and "mu" in c]
    if le:
        L.append(f"- **Without walls (Lees-Edwards at controlled pressure) against the plane shear, mu at the same target "
                 f"I:** {sum(c['mu']['verdict'] == 'differs' for c in le)} of {len(le)} pairs differ at 95%: "
                 + "; ".join(f"I = {c['inertial']:g}: {_f(c['mu']['difference'], '+.3f')} ± {_f(c['mu']['error'], '.3f')} "
                             f"({c['mu']['verdict']})" for c in sorted(le, key=lambda c: c["inertial"])) + ".")
    walled = [r for r in runs.values() if r["steady"] and r["case"].setup == "plane_shear"
              and math.isfinite(r["means"]["wall_p_ratio"][0])]
    if walled:
        ratio = np.array([r["means"]["wall_p_ratio"][0] for r in walled])
        ratio_e = np.array([r["means"]["wall_p_ratio"][1] for r in walled])
        dmu = np.array([r["means"]["wall_mu"][0] - r["means"]["mu"][0] for r in walled])
        w = 1.0 / np.where(ratio_e > 0, ratio_e, np.inf) ** 2
        pooled = (f" (weighted mean {np.sum(w * ratio) / w.sum():.3f} ± {w.sum() ** -0.5:.3f}, from the runs' "
                  "block-average error bars)" if w.sum() > 0 else "")
        L.append(f"- **The walls (rough: the force on their glued grains):** over the {len(walled)} steady plane-shear "
                 f"runs the top wall's mean normal stress is {ratio.min():.3f}-{ratio.max():.3f} of the imposed P{pooled}, and "
                 f"the walls' shear over normal stress minus the bulk mu is {dmu.min():+.3f} to {dmu.max():+.3f} "
                 f"(median {np.median(dmu):+.3f}).")
    if ref_s is not None and ref_s["steady_labels"]:
        parts = []
        for lab in ref_s["steady_labels"]:
            b = runs[lab].get("band") or {}
            parts.append(f"I = {runs[lab]['means']['inertial'][0]:.2g}: {_f(b.get('width'), '.2f')} H "
                         f"({_f(b.get('width_d'), '.0f')} d)")
        L.append("- **Localisation (the band where the local shear rate exceeds half its maximum), "
                 f"{results['reference_group']}:** " + "; ".join(parts) + ".")
    books = {}
    for r in runs.values():
        c = r["case"]
        books.setdefault("DEM" if c.method == "dem" else f"DCDEM Np={c.points}", []).append(r)
    if any(k != "DEM" for k in books):
        parts = []
        for k, rs in sorted(books.items()):
            e = np.array([r["energy_error"] for r in rs], float)
            sides = np.array([r.get("wall_sides_work", float("nan")) for r in rs], float)
            part = f"{k}: {_f(float(np.nanmedian(e)), '+.3f')} (median of {len(rs)})"
            if np.isfinite(sides).any() and k != "DEM":
                part += f", of which the walls' two sides {_f(float(np.nanmedian(sides)), '+.3f')}"
            parts.append(part)
        L.append("- **Energy books (balance error over the energy put in):** " + "; ".join(parts)
                 + ". For DCDEM the pair force is not the gradient of the spring energy the books count, and a "
                 "contact's two sides are not equal and opposite (the ledger's definition, docs/output.md); the part "
                 "of the error that goes through the walls' two sides is measured per run (see 'Energy books'), the "
                 "rest is in the grain-grain contacts.")
    if manifest.get("unavailable"):
        L.append(f"- **Not run:** {', '.join(manifest['unavailable'])}: when their turn came the code had no Lees-Edwards "
                 "barostat (no scene key domain.barostat_pressure), so whether the walls set the answer is not tested.")
    elif not any(r["case"].setup == "lees_edwards" for r in runs.values()):
        L.append("- **Lees-Edwards at controlled pressure:** not yet run, so whether the walls set the answer is not "
                 "tested here.")
    return L


def ref_s_ok(results) -> bool:
    g = results.get("reference_group")
    return g is not None and len(results["series"][g]["steady_labels"]) > 0


def write(out: Path, plan, manifest, results):
    out.mkdir(parents=True, exist_ok=True)
    csvs = write_csvs(out, plan, results)
    figs = figures(out, results)
    runs = results["runs"]
    m = manifest.get("machine", {})
    cr = manifest.get("criteria", {})
    L = ["# Rheology of dense 2D flows: mu(I), phi(I), Z(I), DEM against DCDEM", ""]
    L.append(f"Generated by `{manifest.get('command', 'python -m pdcdem study rheology')}` (started {manifest.get('started')}"
             + (f", finished {manifest['finished']}" if "finished" in manifest else ", not finished: a partial report")
             + ").")
    L.append("")
    L.append("## Summary")
    L.append("")
    L += summary_lines(plan, manifest, results)
    L.append("")
    L.append("## Set-up")
    L.append("")
    L.append(f"- **Plan:** {plan.line}")
    L.append("- **Plane shear at controlled pressure** (`dense_plane_shear`, docs/model.md §5 and §13): periodic in x, "
             "rough walls of glued grains (the grains' mean radius, deep pockets), the bottom wall fixed in y, the top "
             "wall free in y under the load P (mass one layer of grains, critical damping); the walls slide at "
             "±V/2. V = gamma_dot H with gamma_dot = I sqrt(P/rho)/d for the target I and H the expected distance "
             "of the wall lines; every result is plotted against the I measured in the bulk.")
    L.append("- **Lees-Edwards at controlled pressure** (`dense_lees_edwards`, docs/model.md §14): no walls, the cell "
             "height follows P_yy = P (the barostat), the imposed rate gamma_dot = I sqrt(P/rho)/d, the start compressed "
             "without friction to 0.80. The stress recorder's bins follow the cell's height (bin k spans "
             "[k, k+1] L_y(t)/n, each sample over its own bin area, docs/output.md), so P, tau and phi are the "
             "pack's; its I is the imposed rate (the cell's mean shear rate, exactly) at the bins' mean P.")
    L.append("- **Grains:** disks, radii uniform in [0.8, 1.2] × 1 cm (±20%, as the published 2D studies: monodisperse "
             "disks crystallise under shear, a ±20% spread keeps the pack amorphous), areal density 1000 kg/m², "
             "e_n = 0.8, k_t = k_n 2(1-nu)/(2-nu) with nu = 0.3.")
    L.append("- **Stiffness:** the paper's k_n = 0.5 MN/m in every run; the stiffness number kappa = k_n / P (2D: both "
             "N/m; the mean overlap is about d / kappa) is set by the pressure: kappa = 10³ (P = 500 N/m, the rigid "
             "limit's threshold) for the sweeps, 10⁴ (P = 50 N/m) to check that the rigid limit holds, 10² "
             f"(P = 5 kN/m) to see where it does not (with the overlap guard at {SOFT_GUARD:g} R instead of 0.2 R: "
             "the wall's landing and the strong chains press single contacts past 0.2 R at this stiffness).")
    L.append("- **Friction:** mu_p = 0.4 (the usual published value, da Cruz et al.) and 0.5 (the paper's).")
    L.append(f"- **DCDEM:** Np = 30 and 90, `dcdem.candidate_radius = '{'ds_plus_overlap'}'` (set explicitly: 'ds' "
             "collapses in dense packs, docs/model.md §12).")
    L.append(f"- **Bulk:** the bins at least {crit.BULK_DIAMETERS:g} mean diameters from both wall lines. mu = tau/P and "
             "P from the stress recorder (kinetic + contact, docs/output.md), phi from the profiles with walls and from "
             "the stress recorder's bins (which follow the cell) with Lees-Edwards (overlaps counted twice, negligible "
             "at kappa >= 10²), Z per grain with wall contacts, the antisymmetric part (sigma_xy - sigma_yx)/2 over P. "
             "The walls: the top wall's mean normal stress over the imposed P and the walls' |tau| / sigma_n (their "
             "mu), from the force of the free grains on the glued ones.")
    L.append("")
    L.append("## Steady state: detected, not assumed")
    L.append("")
    L.append(f"Per run, the bulk mu, phi and P and the cell's solid fraction (grain area over the area between the wall lines) of each averaging window ({plan.window:g} strain) are tested from candidate "
             f"starts every {plan.start_step:g} strain after the settling time (the top wall pressing the loose start): a start is steady when the drift of each across the window to "
             f"the end (a line through {crit.STEADY_BLOCKS} block averages) is within its 95% interval of zero (Student's t, "
             f"`pdcdem/analysis/steady.py`), for windows of at least {plan.min_window:g} strain. The earliest such start "
             "is the steady start; the means and error bars are the block averages from there. A run with no steady "
             "start is marked and enters no mean, fit or verdict. 'Energy books': the run's energy ledger's final "
             "balance error relative to the energy put in (docs/output.md).")
    L.append("")
    L.append("| run | target I | steady | from strain | measured I | mu | phi | Z | P (N/m) | bulk shear share | "
             "top wall sigma_n / P | wall mu | energy books | wall time (s) |")
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for lab, r in sorted(runs.items(), key=lambda kv: (kv[1]["case"].group, kv[1]["case"].inertial)):
        wall = manifest["runs"].get(lab, {}).get("wall", float("nan"))
        if r["steady"]:
            mm = r["means"]
            L.append(f"| {lab} | {r['case'].inertial:g} | yes | {r['steady_start_strain']:.2g} | "
                     f"{_pm(*mm['inertial'], '.3g')} | {_pm(*mm['mu'])} | {_pm(*mm['phi'])} | "
                     f"{_pm(*mm['coordination'], '.2f')} | {_pm(*mm['pressure'], '.0f')} | {_pm(*mm['shear_fraction'], '.2f')} | "
                     f"{_pm(*mm['wall_p_ratio'], '.3f')} | {_pm(*mm['wall_mu'])} | "
                     f"{_f(r['energy_error'], '+.1e')} | {wall:.0f} |")
        else:
            L.append(f"| {lab} | {r['case'].inertial:g} | **no** | - | - | - | - | - | - | - | - | - | "
                     f"{_f(r['energy_error'], '+.1e')} | {wall:.0f} |")
    for lab, f in sorted(results["failed"].items()):
        wall = manifest["runs"].get(lab, {}).get("wall", float("nan"))
        L.append(f"| {lab} | {f['case'].inertial:g} | **failed**: {f['why']} | - | - | - | - | - | - | - | - | - | - | "
                 f"{wall:.0f} |")
    L.append("")
    L.append("![steady series](steady_series.png)")
    L.append("")
    L.append("## mu(I), phi(I), Z(I)")
    L.append("")
    L.append("Fits (weighted least squares on the steady points, `pdcdem/analysis/rheology.py`; errors scaled by the "
             "reduced chi² when it exceeds 1):")
    L.append("")
    L.append("| series | steady points | mu_s | mu_2 | I_0 | chi²/dof | phi_max | a |")
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for g, s in sorted(results["series"].items()):
        f, p = s["fit_mu"], s["fit_phi"]
        L.append(f"| {g} | {len(s['steady_labels'])} of {len(s['labels'])} | "
                 + (f"{_pm(f['mu_s'], f.error('mu_s'))} | {_pm(f['mu_2'], f.error('mu_2'))} | "
                    f"{_pm(f['I_0'], f.error('I_0'), '.3g')}{'' if f.bounded else ' (unbounded)'} | "
                    f"{_f(f.chi2, '.3g')}/{f.dof} | " if f is not None else "- | - | - | - | ")
                 + (f"{_pm(p['phi_max'], p.error('phi_max'))} | {_pm(p['a'], p.error('a'), '.2f')} |"
                    if p is not None else "- | - |"))
    L.append("")
    for fig in ("mu_of_I.png", "phi_of_I.png", "Z_of_I.png"):
        if fig in figs:
            L.append(f"![{fig}]({fig})")
            L.append("")
    L.append("## Velocity profiles and localisation")
    L.append("")
    L.append("The bulk shear share is the bulk's shear rate times the wall-line distance over the wall speed "
             "difference: 1 for uniform shear, below 1 when part of the velocity jump sits in the wall layers "
             "(localisation, expected at small I), above 1 when the walls slip less than the bulk shears. The band: "
             "from the steady mean profile u/V against y/H (the bins between the wall lines; with Lees-Edwards u over "
             "gamma_dot L_y against y/L_y), the local rate s = d(u/V)/d(y/H) (1 for uniform shear), and the bins "
             "where s exceeds half its maximum; its width is the sum of their widths (`shear_band`, "
             "`pdcdem/analysis/rheology.py`). A width near 1 H is shear across the whole cell; a narrow band is "
             "localisation, at the height it names.")
    L.append("")
    L.append("| run | measured I | band width (H) | band width (d) | band from-to (y/H) | max s | share of the velocity change in the band | bulk shear share |")
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for lab, r in sorted(runs.items(), key=lambda kv: (kv[1]["case"].group, kv[1]["case"].inertial)):
        if not r["steady"] or r["case"].method != "dem" or r["case"].kappa != 1e3:
            continue
        b = r.get("band") or {}
        L.append(f"| {lab} | {r['means']['inertial'][0]:.3g} | {_f(b.get('width'), '.2f')} | {_f(b.get('width_d'), '.0f')} | "
                 f"{_f(b.get('low'), '.2f')}-{_f(b.get('high'), '.2f')} | {_f(b.get('max_rate'), '.2f')} | "
                 f"{_f(b.get('share'), '.2f')} | {_pm(*r['means']['shear_fraction'], '.2f')} |")
    L.append("")
    if "velocity_profiles.png" in figs:
        L.append("![velocity profiles](velocity_profiles.png)")
        L.append("")
    L.append("## Against published 2D results")
    L.append("")
    ref = crit.REFERENCES["da_cruz_2005"]
    L.append(f"- **{ref['cite']}** ({src.DA_CRUZ['arxiv']}): mu = {ref['mu_min']} + {ref['b']} I, phi = "
             f"{ref['phi_max']} - {ref['a']} I (I <= {ref['max_i']}), the criteria's numbers. Where each comes from, "
             f"read in {src.ARCHIVE}: mu from {src.DA_CRUZ['mu']}; phi from {src.DA_CRUZ['phi']}; {src.DA_CRUZ['thin']}. "
             f"(The criteria file's own note on the source, written before that archive was found: {ref['source']}.)")
    L.append(f"  Their set-up: {ref['setup']}. Ours: the plane shear above, mu_p = 0.4, kappa = 10³, a cell of "
             f"{plan.grains} grains, {plan.length_x / 0.02:.0f} d long.")
    L.append(f"  **Their I is not ours:** {src.DA_CRUZ['inertial']}. The criteria compare at our I as written before "
             "the runs; the comparison at their I is below the verdicts, for information only.")
    L.append(f"- **GDR MiDi, On dense granular flows, Eur. Phys. J. E 14, 341 (2004)** ({src.GDR_MIDI['arxiv']}), read "
             f"in the same archive: phi from {src.GDR_MIDI['phi']}; mu from {src.GDR_MIDI['mu']}. Not known from the "
             f"excerpts: {src.GDR_MIDI['unknown']}. No criterion was fixed for it before the runs, so it gets no "
             "verdict; its phi line is drawn on the phi(I) figure. (Sources " + src.SEARCHED + ".)")
    L.append("")
    L.append(f"Criteria (`pdcdem/studies/rheology_criteria.py`, fixed before the runs; last changed by commit "
             f"{cr.get('commit', '?')} {cr.get('time', '')}"
             + (", **changed in the working tree since**" if cr.get("uncommitted") else "") + "): at every steady "
             f"point of the mu_p = 0.4, kappa = 10³ DEM plane shear with I <= {crit.REFERENCE_MAX_I:g}, mu within "
             f"{crit.MU_TOLERANCE:.0%} of the law and phi within {crit.PHI_TOLERANCE:g}, each widened by twice the "
             f"point's error bar; 'agrees' when at least {crit.AGREE_SHARE:.0%} of at least {crit.MIN_POINTS} points do.")
    L.append("")
    L.append("| quantity | verdict | why | points (I: ours vs law) |")
    L.append("| --- | --- | --- | --- |")
    for q, v in results["published"].items():
        pts = "; ".join(f"{i:.3g}: {a:.3f} vs {b:.3f}{'' if w else ' ✗'}" for i, a, b, w in
                        zip(v["i"], v["value"], v["reference"], v["within"]))
        L.append(f"| {q} | {v['verdict']} | {v['why']} | {pts or '-'} |")
    L.append("")
    if ref_s_ok(results):
        from .rheology import MEAN_R, R_MAX, R_MIN
        fac = src.da_cruz_i_factor(MEAN_R, R_MIN, R_MAX)
        s_ = results["series"][results["reference_group"]]
        keep = np.isfinite(s_["inertial"]) & (s_["inertial"] * fac <= crit.REFERENCE_MAX_I)
        if keep.any():
            pts = "; ".join(f"{i:.3g} (theirs {i * fac:.3g}): mu {m:.3f} vs {crit.da_cruz_mu(i * fac):.3f}, "
                            f"phi {p:.3f} vs {crit.da_cruz_phi(i * fac):.3f}"
                            for i, m, p in zip(s_["inertial"][keep], s_["mu"][keep], s_["phi"][keep]))
            L.append(f"At their I (ours times {fac:.3f}, for our radii), for information (not a verdict): {pts}.")
            L.append("")
    L.append("## DEM against DCDEM, stiffness, set-ups")
    L.append("")
    L.append(f"Differences of steady means at the same target I, a - b, with error bars sqrt(e_a² + e_b²) from the block "
             f"averages; 'differs' when |a - b| > {crit.DIFFER_Z} error bars. The pairs share the target I; the last "
             f"column says how far their measured I differ (a Δmu may partly follow a ΔI).")
    L.append("")
    L.append("| comparison | target I | kappa | Δmu | Δphi | ΔZ | Δ(antisymmetric/P) | ΔI (measured) |")
    L.append("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for c in sorted(results["comparisons"], key=lambda c: (c["kind"], c["kappa"], c["inertial"])):
        if "mu" in c:
            cells = [f"{_f(c[q]['difference'], '+.3f')} ± {_f(c[q]['error'], '.3f')} ({c[q]['verdict']})"
                     for q in ("mu", "phi", "coordination", "antisymmetric_over_p")]
            cells.append(f"{_f(c['measured_inertial']['difference'], '+.2g')} ± {_f(c['measured_inertial']['error'], '.2g')}")
        else:
            cells = ["not compared: " + ", ".join(c["not_steady"]) + " not steady"] + ["-"] * 4
        L.append(f"| {c['kind']} | {c['inertial']:g} | {c['kappa']:.0e} | " + " | ".join(cells) + " |")
    L.append("")
    if "antisymmetric_of_I.png" in figs:
        L.append("The stress's antisymmetric part (the couples of DCDEM's distributed contacts; zero for DEM in the "
                 "mean, up to the grains' angular acceleration):")
        L.append("")
        L.append("![antisymmetric part](antisymmetric_of_I.png)")
        L.append("")
    L.append("## Energy books")
    L.append("")
    L.append("Per run, the energy ledger's final balance error over the energy put in (docs/output.md), and the walls' "
             "x forces after the settling time, summed, over their mean magnitude (the force on the glued grains: "
             "zero within the flow's momentum change when each contact's two sides are equal and opposite). The books "
             "count the walls' work from the force on the glued grains and the spring energy as the DCDEM points' "
             "alpha-weighted mean (the ledger's definition); for DCDEM neither closes the books (docs/output.md). "
             "The walls' two sides: the free grains receive the force of their own side of each wall contact, which "
             "for DCDEM is not minus the glued grains' side; the work the books miss through that, "
             "(F_glued - F_free side) . v_wall integrated over the run (the mean over the stress samples times the "
             "duration), is given over the same energy scale as the balance error, so the two columns compare "
             "directly (files without the free side: '-').")
    L.append("")
    L.append("| method | runs | balance error / energy in (min, median, max) | walls' two-side work / energy in (min, median, max) | walls' x-force sum / mean magnitude (min, median, max) |")
    L.append("| --- | --- | --- | --- | --- |")
    by = {}
    for lab, r in runs.items():
        c = r["case"]
        by.setdefault("DEM" if c.method == "dem" else f"DCDEM Np={c.points}", []).append(r)
    for k, rs in sorted(by.items()):
        e = np.array([r["energy_error"] for r in rs], float)
        w = np.array([r.get("wall_x_imbalance", float("nan")) for r in rs], float)
        w = w[np.isfinite(w)]
        sides = np.array([r.get("wall_sides_work", float("nan")) for r in rs], float)
        sides = sides[np.isfinite(sides)]
        fmt = lambda a, spec: (f"{np.min(a):{spec}}, {np.median(a):{spec}}, {np.max(a):{spec}}"  # noqa: E731
                               if len(a) else "-")
        L.append(f"| {k} | {len(rs)} | {fmt(e[np.isfinite(e)], '+.3f')} | {fmt(sides, '+.3f')} | {fmt(w, '+.3f')} |")
    L.append("")
    L.append("## Compute")
    L.append("")
    from .rheology import planned_cpu, planned_wall
    L.append(f"- Planned (measured per-step costs, `STEP_CPU` in `pdcdem/studies/rheology.py`): "
             f"{sum(planned_cpu(plan, c) for c in plan.cases):.0f} CPU s for the plan's {len(plan.cases)} runs, "
             f"{planned_wall(plan) / 60:.0f} min on 2 quiet cores.")
    walls = [e["wall"] for e in manifest["runs"].values()]
    L.append(f"- {len(walls)} runs, {sum(walls):.0f} s of wall time summed over runs, "
             f"{manifest.get('parallel', 2)} at a time, one rank each; elapsed {manifest.get('elapsed', float('nan')):.0f} s. "
             f"Machine: {m.get('cores')} cores, {m.get('cpu')}, load average {_f(m.get('load_average'), '.1f')} at the "
             f"start (a run's own processes excluded: other work may have shared the cores after it), commit {m.get('commit')}.")
    done = [c for c in plan.cases if c.label in manifest["runs"]]
    planned_done = sum(planned_cpu(plan, c) for c in done)
    if planned_done > 0 and walls:
        ratio = sum(manifest["runs"][c.label]["wall"] for c in done) / planned_done
        L.append(f"- Measured against planned: these runs took {ratio:.1f}x their planned CPU time in wall time (one "
                 f"rank each, {manifest.get('parallel', 2)} at a time, on the shared machine); at that rate the whole "
                 f"plan would take about {planned_wall(plan) * ratio / 60:.0f} min on 2 cores"
                 + (" (an estimate: the study was not run to its end)" if "finished" not in manifest
                    or len(done) < len(plan.cases) else "") + ".")
    missing = [c.label for c in plan.cases if c.label not in manifest["runs"]]
    if missing:
        L.append(f"- **Not run** ({len(missing)} of the plan's {len(plan.cases)}): " + ", ".join(missing) + ".")
    L.append("- Every run's command line is in `rheology_commands.txt`; the numbers in the CSVs: "
             + ", ".join(f"`{c}`" for c in csvs) + ".")
    L.append("")
    (out / "rheology_commands.txt").write_text("".join(f"{lab}: {e['command']}\n" for lab, e in manifest["runs"].items()))
    path = out / "report.md"
    path.write_text("\n".join(L) + "\n")
    n_steady = sum(r["steady"] for r in runs.values())
    summary = f"{len(runs)} runs, {n_steady} steady" + "".join(
        f"; {q}: {v['verdict']}" for q, v in results["published"].items())
    return path, summary
